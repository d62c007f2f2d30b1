//! The default search judged as issue 27 judges it: by where it lands
//! across seeds, not by one run's numbers. On the paper suite (cheap: its
//! neighbourhood of 8 draws, 2 rollouts a candidate less than the flight
//! suite's gusts), roll and pitch are the same plant (Ix = Iy, the same arm
//! and steps); seeded alike, they must land within 2 % of each other, and
//! one axis's seeds within 2 % of one another.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use quadtune_sim::{Axis, paper_scenario};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::request::{SearchPlan, TuningRequest};
use quadtune_tune::search::Silent;
use quadtune_tune::tuning;

/// Tunes `axes` of the paper suite with its pitch loop seeded as its roll
/// loop, `budget` rollouts a loop, seed `seed`; the tuned axes' objectives
/// (cost plus penalty on the tuning draws).
fn tuned(axes: &[Axis], budget: usize, seed: u64) -> Vec<f64> {
    let mut scenario = paper_scenario();
    assert_eq!(
        scenario.vehicle.ix_kg_m2, scenario.vehicle.iy_kg_m2,
        "the paper's frame is symmetric"
    );
    scenario.gains.pitch = scenario.gains.roll;
    let request = TuningRequest {
        seed_gains: scenario.gains.into(),
        scenario: Arc::new(scenario),
        scenario_source: "built-in".into(),
        axes: axes.to_vec(),
        seed_gains_source: "Table 2, pitch as roll".into(),
        settings: TuningSettings::default(),
        fixed: Vec::new(),
        plan: SearchPlan {
            budget: Some(budget * axes.len()),
            seed,
            ..SearchPlan::default()
        },
    };
    let outcome =
        tuning::run(&request, Arc::new(Silent), Arc::new(AtomicBool::new(false))).unwrap();
    axes.iter()
        .map(|&a| {
            let s = outcome.scores.iter().find(|s| s.axis == a).unwrap();
            s.cost + s.penalty
        })
        .collect()
}

fn spread(v: &[f64]) -> f64 {
    let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &x| {
        (lo.min(x), hi.max(x))
    });
    hi / lo - 1.0
}

#[test]
#[ignore = "issue 27, not met yet: roll 1.973 against pitch 1.746 at 4000 rollouts a loop"]
fn a_symmetric_pair_of_axes_lands_within_two_percent() {
    let j = tuned(&[Axis::Roll, Axis::Pitch], 4000, 7);
    assert!(spread(&j) <= 0.02, "roll {} against pitch {}", j[0], j[1]);
}

#[test]
#[ignore = "issue 27, not met yet: 2.165, 2.218 and 2.168 at 4000 rollouts"]
fn three_seeds_of_one_axis_land_within_two_percent() {
    let j: Vec<f64> = (1..=3).map(|s| tuned(&[Axis::Roll], 4000, s)[0]).collect();
    assert!(spread(&j) <= 0.02, "roll over seeds 1-3: {j:?}");
}
