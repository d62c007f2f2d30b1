//! Properties that hold for any input: parsing never panics on arbitrary or
//! mutated files, any finite gains (0, 1e-12, 1e6 and everything between)
//! cost what spec 4b gives their outcome, and the metrics shift with time
//! and scale with amplitude as they must.

use std::path::Path;

use proptest::prelude::*;
use quadtune_sim::{
    Axis, Draw, Gains, PAPER_SCENARIO_JSON, PidGains, RolloutStatus, Scenario, paper_scenario,
};
use quadtune_tune::evaluate::evaluate_case;
use quadtune_tune::metrics::cost::{CostWeights, step_cost};
use quadtune_tune::metrics::{StepSpec, step_metrics};
use quadtune_tune::output::gain_file::GainFile;

const GAINS: &str = r#"{"schema": "quadtune.gains/1", "axes": {
  "roll": {"kp": 1.0, "ki": 0.01, "kd": 1.2}, "pitch": {"kp": 1.0, "ki": 0.01, "kd": 1.0},
  "yaw": {"kp": 0.8, "ki": 0.01, "kd": 1.1}, "altitude": {"kp": 3.0, "ki": 0.85, "kd": 3.0}}}"#;

/// Cases per parsing property: 400 in `cargo test`, more for a longer fuzzing
/// run with `QUADTUNE_FUZZ_CASES=N`.
fn fuzz_cases() -> u32 {
    std::env::var("QUADTUNE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(400)
}

/// `text` with the bytes in `cuts` replaced by `with` (a blunt mutation that
/// keeps most of a valid file: the interesting inputs are nearly valid).
fn mutate(text: &str, cuts: &[(usize, u8)]) -> String {
    let mut bytes = text.as_bytes().to_vec();
    for &(at, with) in cuts {
        let i = at % bytes.len();
        bytes[i] = with;
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

fn short_roll_case() -> Scenario {
    let mut s = paper_scenario();
    s.cases.truncate(1);
    s.cases[0].duration_s = 2.0;
    s
}

proptest! {
    #![proptest_config(ProptestConfig { cases: fuzz_cases(), ..ProptestConfig::default() })]

    #[test]
    fn scenario_parsing_never_panics_on_mutated_files(cuts in prop::collection::vec((any::<usize>(), 32u8..127), 1..6)) {
        let text = mutate(PAPER_SCENARIO_JSON, &cuts);
        if let Err(e) = Scenario::from_json(&text, Path::new("fuzz.json")) {
            prop_assert!(e.to_string().starts_with("fuzz.json: "), "{}", e);
        }
    }

    #[test]
    fn scenario_parsing_never_panics_on_arbitrary_text(text in ".{0,200}") {
        prop_assert!(Scenario::from_json(&text, Path::new("fuzz.json")).is_err());
    }

    #[test]
    fn gain_file_parsing_never_panics(cuts in prop::collection::vec((any::<usize>(), 32u8..127), 1..6), text in ".{0,100}") {
        let mutated = mutate(GAINS, &cuts);
        if let Err(e) = GainFile::from_json(&mutated, Path::new("g.json")) {
            prop_assert!(e.to_string().starts_with("g.json: "), "{}", e);
        }
        prop_assert!(GainFile::from_json(&text, Path::new("g.json")).is_err());
    }

    #[test]
    fn metrics_shift_with_time_and_scale_with_amplitude(
        zeta in 0.2..1.5f64, wn in 1.0..20.0f64, shift in 0.0..3.0f64, amplitude in prop::sample::select(vec![-2.0, -0.2, 0.5, 3.0]),
    ) {
        let dt = 1e-3;
        let t: Vec<f64> = (0..=8000).map(|k| k as f64 * dt).collect();
        let unit: Vec<f64> = t.iter().map(|&t| second_order(zeta, wn, t)).collect();
        let u = vec![0.0; t.len()];
        let base = step_metrics(StepSpec { t0: 0.0, y0: 0.0, r: 1.0 }, &t, &unit, &u);
        let shifted_t: Vec<f64> = t.iter().map(|x| x + shift).collect();
        let scaled: Vec<f64> = unit.iter().map(|y| 0.3 + amplitude * y).collect();
        let other = step_metrics(StepSpec { t0: shift, y0: 0.3, r: 0.3 + amplitude }, &shifted_t, &scaled, &u);
        let close = |a: Result<f64, _>, b: Result<f64, _>, tol: f64| match (a, b) {
            (Ok(a), Ok(b)) => (a - b).abs() <= tol * (1.0 + a.abs()),
            (Err(_), Err(_)) => true,
            _ => false,
        };
        prop_assert!(close(base.rise_time_s, other.rise_time_s, 1e-6));
        prop_assert!(close(base.settling_time_s, other.settling_time_s, 1e-6));
        prop_assert!(close(base.overshoot_pct, other.overshoot_pct, 1e-6));
        prop_assert!(close(base.itae.map(|v| v * amplitude.abs()), other.itae, 1e-6));
        prop_assert!(close(base.iae.map(|v| v * amplitude.abs()), other.iae, 1e-6));
    }
}

fn second_order(zeta: f64, wn: f64, t: f64) -> f64 {
    if zeta < 1.0 {
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        1.0 - (-zeta * wn * t).exp() * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin())
    } else {
        // Critically and over-damped: the slower real pole dominates well enough here.
        let p = wn * (zeta - (zeta * zeta - 1.0).max(0.0).sqrt());
        1.0 - (1.0 + p * t) * (-p * t).exp()
    }
}

/// The roll step of [`short_roll_case`] (step at 0.5 s, so T_w = 1.5 s)
/// flown with roll gains `g`: how it ended and its cost.
fn roll_rollout(g: PidGains) -> (RolloutStatus, f64) {
    let s = short_roll_case();
    let gains = Gains { roll: g, ..s.gains };
    let o = evaluate_case(
        &s,
        0,
        gains,
        Draw::Nominal,
        0,
        &CostWeights::default(),
        None,
    );
    let a = o.axis(Axis::Roll).unwrap();
    (
        o.report.status,
        step_cost(&a.metrics, &CostWeights::default()),
    )
}

/// Spec 4b's two regimes, whatever the gains: a rollout that diverged at
/// t_div costs 1000 + 1000 (1 - (t_div - 0.5)/1.5); one that flew to the end
/// kept |roll| <= 90 deg, so every term is bounded (t_r <= 2 T_w, t_s <=
/// 11 T_w, overshoot < 100 (pi/2 / 0.2 - 1) %, ITAE/|A| < T_w^2/2 (pi/2 +
/// 0.2)/0.2): less than 70, far below any diverged cost.
fn check_cost_regime(g: PidGains) -> Result<(), String> {
    let (status, cost) = roll_rollout(g);
    match status {
        RolloutStatus::Completed if cost < 70.0 => Ok(()),
        RolloutStatus::Diverged { t_s, .. }
            if (cost - (1000.0 + 1000.0 * (1.0 - (t_s - 0.5) / 1.5))).abs() < 1e-9 =>
        {
            Ok(())
        }
        other => Err(format!("{g:?}: {other:?} with cost {cost}")),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn any_finite_gains_cost_what_their_outcome_says(
        kp in -12.0..6.0f64, ki in -12.0..6.0f64, kd in -12.0..6.0f64, n in 0.0..6.0f64, b in 0.0..1.0f64, c in 0.0..1.0f64,
    ) {
        let g = PidGains { kp: 10f64.powf(kp), ki: 10f64.powf(ki), kd: 10f64.powf(kd), n: 10f64.powf(n), b, c, ..PidGains::new(0.0, 0.0, 0.0) };
        prop_assert!(check_cost_regime(g).is_ok(), "{}", check_cost_regime(g).unwrap_err());
    }
}

#[test]
fn extreme_gains_are_scored_not_crashed() {
    for (kp, ki, kd) in [
        (1e-12, 1e-12, 1e-12),
        (1e6, 1e6, 1e6),
        (1e6, 0.0, 0.0),
        (0.0, 1e6, 0.0),
        (0.0, 0.0, 1e6),
    ] {
        check_cost_regime(PidGains::new(kp, ki, kd)).unwrap();
    }
}

/// With no roll control the vehicle stays level (nothing else moves it), so
/// the roll step is never followed: spec 4b's fallbacks give t_r = 2 T_w,
/// t_s = T_w (1 + min(10, 1/0.02 - 1)) = 11 T_w, no overshoot, and ITAE/|A|
/// = T_w^2 / 2 (|e| = |A| throughout; the trapezoid is exact), with T_w = 1.5.
#[test]
fn zero_roll_gains_leave_the_vehicle_level_at_the_fallback_cost() {
    let (status, cost) = roll_rollout(PidGains::new(0.0, 0.0, 0.0));
    assert_eq!(status, RolloutStatus::Completed);
    let tw: f64 = 1.5;
    let want = 2.0 * tw + 11.0 * tw + tw * tw / 2.0;
    assert!((cost - want).abs() < 1e-9, "{cost} vs {want}");
}
