//! The default search judged as issue 27 judges it: by where it lands
//! across seeds, not by one run's numbers. On the paper suite with draws
//! that move I_x and I_y alike, roll and pitch are the same plant on every
//! draw (Ix = Iy, the same arm and steps); seeded alike, they must land
//! within 2 % of each other. The flight suite's roll loop, at the budget
//! `optimize --axis all` gives it, must land within 2 % over three seeds
//! (the paper suite's steps alone are too rugged for that at any budget a
//! test can fly: 6 % over seeds at 12,000 rollouts).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use quadtune_sim::{Axis, MonteCarlo, Uncertainty, flight_scenario, paper_scenario};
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
    // Draws of their own, alike for both axes: I_x and I_y held (drawn
    // apart, they would make each draw's roll and pitch differ), the rest
    // +/-5 % as the tuning neighbourhood draws them.
    scenario.monte_carlo = MonteCarlo {
        samples: 8,
        seed: 1,
        include_nominal: true,
        uncertainty: Uncertainty {
            mass: 0.05,
            iz: 0.05,
            thrust_coeff: 0.05,
            drag_coeff: 0.05,
            tau_m: 0.05,
            ..Uncertainty::default()
        },
        ..MonteCarlo::default()
    };
    let request = TuningRequest {
        seed_gains: scenario.gains.into(),
        scenario: Arc::new(scenario),
        scenario_source: "built-in".into(),
        axes: axes.to_vec(),
        seed_gains_source: "Table 2, pitch as roll".into(),
        plant_source: None,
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
fn a_symmetric_pair_of_axes_lands_within_two_percent() {
    let j = tuned(&[Axis::Roll, Axis::Pitch], 4000, 7);
    assert!(spread(&j) <= 0.02, "roll {} against pitch {}", j[0], j[1]);
}

/// The flight suite's roll loop alone, tuned with `budget` rollouts and
/// seed `seed`: its objective (cost plus penalty on the tuning draws).
fn flight_roll(budget: usize, seed: u64) -> f64 {
    let scenario = flight_scenario();
    let settings = TuningSettings::of(&scenario, Path::new("flight")).unwrap();
    let request = TuningRequest {
        axes: vec![Axis::Roll],
        plan: SearchPlan {
            budget: Some(budget),
            seed,
            ..SearchPlan::default()
        },
        ..TuningRequest::defaults(Arc::new(scenario), "built-in", settings)
    };
    let outcome =
        tuning::run(&request, Arc::new(Silent), Arc::new(AtomicBool::new(false))).unwrap();
    let s = outcome
        .scores
        .iter()
        .find(|s| s.axis == Axis::Roll)
        .unwrap();
    s.cost + s.penalty
}

#[test]
fn three_seeds_of_one_axis_land_within_two_percent() {
    let j: Vec<f64> = (1..=3).map(|s| flight_roll(18_000, s)).collect();
    assert!(spread(&j) <= 0.02, "flight roll over seeds 1-3: {j:?}");
}
