//! Why the flight suite's draws move the gust cases' offsets in time. With
//! the offset always 2.5 s after the pulse, a soft roll loop (Kp 0.068, a
//! sixth of the tuned one's) scores best: the integral it builds while the
//! pulse tips it 0.15 rad (spec 4c's failure of a soft loop) cancels the
//! offset that arrives at exactly 3.0 s. Moved a quarter second either way,
//! its regulation cost more than doubles, while a loop that holds the pulse
//! to half that tilt moves smoothly. On draws that move the offset up to
//! +/-0.5 s, the soft loop loses, as it should.

use std::path::Path;
use std::sync::Arc;

use quadtune_sim::{Axis, LoopGains, PidGains, Scenario, flight_scenario};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::request::TuningRequest;

/// The soft pocket 0b50692's search found on roll (seed 1), and the loop
/// the default search finds (seed 1), as their gain files hold them.
fn soft() -> PidGains {
    PidGains {
        kp: 0.0677,
        ki: 0.0525,
        kd: 0.1678,
        b: 0.7601,
        c: 0.8581,
        ..PidGains::new(0.0, 0.0, 0.0)
    }
}

fn firm() -> PidGains {
    PidGains {
        kp: 0.4381,
        ki: 0.3132,
        kd: 0.3165,
        b: 0.7813,
        c: 0.5642,
        ..PidGains::new(0.0, 0.0, 0.0)
    }
}

/// The roll objective (cost plus penalty over the tuning draws) of `g`.
fn objective(scenario: Scenario, g: PidGains) -> f64 {
    let settings = TuningSettings::of(&scenario, Path::new("flight")).unwrap();
    let request = TuningRequest::defaults(Arc::new(scenario), "built-in", settings);
    let suite = request.suite();
    let o = request.objective(Axis::Roll, &request.seed_gains, &suite);
    o.breakdown_of(&o.with_loop(&LoopGains::Pid(g)), 0.0)
        .total()
}

/// The nominal roll-gust cost of `g` with the offset starting at `at` [s].
fn gust_cost(at: f64, g: PidGains) -> f64 {
    let mut s = flight_scenario();
    let case = s.cases.iter().position(|c| c.name == "roll-gust").unwrap();
    s.cases[case].disturbances[1].start_s = at;
    let mut gains = s.gains;
    gains.roll = g;
    let e = quadtune_tune::evaluate::evaluate_plant(
        &s,
        case,
        gains,
        &s.vehicle,
        &TuningSettings::default().weights,
    );
    e.measured(Axis::Roll, quadtune_tune::evaluate::Response::Regulation)
        .unwrap()
        .cost
}

#[test]
fn the_soft_loop_wins_only_while_the_offset_comes_at_exactly_3_s() {
    let (soft_at_3, firm_at_3) = (gust_cost(3.0, soft()), gust_cost(3.0, firm()));
    assert!(
        soft_at_3 < 0.95 * firm_at_3,
        "{soft_at_3} against {firm_at_3}"
    );
    for at in [2.75, 3.25] {
        let (s, f) = (gust_cost(at, soft()), gust_cost(at, firm()));
        assert!(
            s > 2.0 * soft_at_3,
            "soft at {at} s: {s} against {soft_at_3} at 3 s"
        );
        assert!(
            (f / firm_at_3 - 1.0).abs() < 0.1,
            "firm at {at} s: {f} against {firm_at_3}"
        );
    }
}

#[test]
fn on_draws_that_move_the_offset_the_soft_loop_loses() {
    let mut fixed = flight_scenario();
    fixed.monte_carlo.disturbance_timing_s = 0.0;
    let (soft_fixed, firm_fixed) = (objective(fixed.clone(), soft()), objective(fixed, firm()));
    assert!(soft_fixed < firm_fixed, "{soft_fixed} against {firm_fixed}");
    let moved = flight_scenario();
    assert_eq!(moved.monte_carlo.disturbance_timing_s, 0.5);
    let (soft_moved, firm_moved) = (objective(moved.clone(), soft()), objective(moved, firm()));
    assert!(
        soft_moved > 1.5 * firm_moved,
        "{soft_moved} against {firm_moved}"
    );
    // The firm loop's objective barely notices the timing.
    assert!(
        (firm_moved / firm_fixed - 1.0).abs() < 0.02,
        "{firm_moved} against {firm_fixed}"
    );
}
