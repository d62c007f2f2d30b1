//! The paper suite scored end to end: the paper gains' default costs of spec
//! 4b, and the robust suite's independence of the thread count.

use quadtune_sim::ROBUST_SCENARIO_JSON;
use quadtune_sim::{Axis, Scenario, paper_scenario};
use quadtune_tune::evaluate::{CaseOutcome, Response, axis_cost, draws, evaluate_suite, mean_cost};
use quadtune_tune::metrics::cost::CostWeights;

fn all_cases(s: &Scenario) -> Vec<usize> {
    (0..s.cases.len()).collect()
}

#[test]
fn paper_gains_cost_what_spec_4b_says() {
    let s = paper_scenario();
    let outcomes = evaluate_suite(
        &s,
        &all_cases(&s),
        s.gains,
        &draws(None),
        0,
        &CostWeights::default(),
    );
    // Spec 4b's 4.741, 4.285, 6.243, 11.805, to the nine digits of an
    // independent implementation of spec sections 2-4b in Python (its own
    // plant, RK4, PID, mixer, anti-windup and metrics; none of this code).
    for (axis, expected) in [
        (Axis::Roll, 4.74051800),
        (Axis::Pitch, 4.28528258),
        (Axis::Yaw, 6.24310641),
        (Axis::Altitude, 11.8048175),
    ] {
        let cost = axis_cost(&outcomes, axis).unwrap();
        assert!(
            (cost - expected).abs() < 1e-7 * expected,
            "{axis}: {cost} vs {expected}"
        );
    }
    // Spec section 3: the derivative kick saturates the mixer for ~20 samples.
    let roll = &outcomes[0];
    assert!(
        (15..=25).contains(&roll.report.saturated_samples),
        "{}",
        roll.report.saturated_samples
    );
    // and the paper gains give about 23 % roll and 61 % yaw overshoot.
    let overshoot = |o: &CaseOutcome, a| o.axis(a).unwrap().metrics.overshoot_pct.unwrap();
    assert!((overshoot(&outcomes[0], Axis::Roll) - 23.0).abs() < 1.0);
    assert!((overshoot(&outcomes[2], Axis::Yaw) - 61.0).abs() < 1.0);
}

/// The paper gains on the flight suite's gust cases (spec 4c), nominal:
/// numbers from an independent implementation of spec sections 2-4c in
/// Python (its own RK4, PID, mixer, anti-windup and metrics; none of this
/// code; the step costs are checked to nine digits above).
#[test]
fn paper_gains_regulation_costs_are_what_an_independent_implementation_gives() {
    let s = quadtune_sim::flight_scenario();
    let outcomes = evaluate_suite(
        &s,
        &all_cases(&s),
        s.gains,
        &[quadtune_sim::Draw::Nominal],
        s.monte_carlo.seed,
        &CostWeights::default(),
    );
    for (axis, step, gust) in [
        (Axis::Roll, 4.7405, 19.2926),
        (Axis::Pitch, 4.2853, 19.4417),
        (Axis::Yaw, 6.2431, 9.5137),
        (Axis::Altitude, 11.8048, 15.5001),
    ] {
        let got_step = axis_cost(&outcomes, axis).unwrap();
        let got_gust = mean_cost(&outcomes, axis, Response::Regulation).unwrap();
        assert!(
            (got_step - step).abs() < 1e-4,
            "{axis} step: {got_step} vs {step}"
        );
        assert!(
            (got_gust - gust).abs() < 1e-4,
            "{axis} gust: {got_gust} vs {gust}"
        );
    }
    // Spec 4c: the roll gust tips the paper gains' vehicle by 0.0199 rad
    // (independently 0.019890), and none of the four recovers from the offset.
    let roll = outcomes
        .iter()
        .find_map(|o| o.regulation(Axis::Roll))
        .unwrap()
        .regulation_metrics();
    assert!((roll.peak_deviation.unwrap() - 0.019890).abs() < 1e-6);
    for o in outcomes.iter().flat_map(|o| o.axes.iter()) {
        if o.response == Response::Regulation {
            assert!(
                o.regulation_metrics().recovery_time_s.is_err(),
                "{}",
                o.axis
            );
        }
    }
}

fn robust_outcomes(threads: usize, samples: usize, seed: u64) -> Vec<CaseOutcome> {
    let s = Scenario::from_json(ROBUST_SCENARIO_JSON, "robust.json".as_ref()).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        evaluate_suite(
            &s,
            &all_cases(&s),
            s.gains,
            &draws(Some(samples)),
            seed,
            &CostWeights::default(),
        )
    })
}

#[test]
fn robust_suite_is_the_same_on_one_thread_and_two() {
    let one = robust_outcomes(1, 8, 1);
    let two = robust_outcomes(2, 8, 1);
    assert_eq!(one, two);
    // Draws are per sample index: a larger sample count extends, never reshuffles.
    let more = robust_outcomes(2, 12, 1);
    for c in 0..4 {
        assert_eq!(one[c * 8..c * 8 + 8], more[c * 12..c * 12 + 8]);
    }
    // And the draws do differ, between samples and between seeds.
    assert_ne!(one[0].cost(), one[1].cost());
    assert_ne!(one[0].cost(), robust_outcomes(1, 1, 2)[0].cost());
}
