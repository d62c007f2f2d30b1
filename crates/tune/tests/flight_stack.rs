//! The x500 suite and what spec 7 adds to judging gains, each against an
//! independent figure: PX4's defaults settle every step (as PX4 flies the
//! airframe in SITL), the margins see the delay and the sampling, and the
//! motor noise is the gyro's alone.

use quadtune_sim::{Axis, GyroTone, Scenario, Structure, flight_scenario, x500_scenario};
use quadtune_tune::analysis::assess::LoopModel;
use quadtune_tune::analysis::noise::{loop_noise_pct, noise_pct};
use quadtune_tune::evaluate::{draws, evaluate_suite};
use quadtune_tune::metrics::cost::CostWeights;
use quadtune_tune::output::gain_file::GainFile;

#[test]
fn px4s_defaults_settle_every_step_of_the_x500_suite() {
    let s = x500_scenario();
    let gains = s.seed_gains_of(Structure::Cascade);
    let cases: Vec<usize> = (0..s.cases.len()).collect();
    let outcomes = evaluate_suite(&s, &cases, gains, &draws(None), 1, &CostWeights::default());
    for o in &outcomes {
        for a in &o.axes {
            if let Some(step) = s.cases[o.case_index].step(a.axis) {
                let settled = a.metrics.settling_time_s.as_ref();
                assert!(
                    settled.is_ok_and(|t| *t < 10.0 - step.time_s),
                    "{}: {settled:?}",
                    s.cases[o.case_index].name
                );
            }
        }
    }
}

#[test]
fn adding_20_ms_of_delay_raises_the_reported_roll_ms() {
    let s = x500_scenario();
    let gains = s.seed_gains_of(Structure::Cascade);
    let mut late = s.clone();
    late.controller.delay_s += 0.020;
    let (before, after) = (LoopModel::new(&s), LoopModel::new(&late));
    assert!(before.flown() && after.flown());
    let (a, b) = (before.ms(gains, Axis::Roll), after.ms(gains, Axis::Roll));
    assert!(b > 1.5 * a, "roll Ms {a} -> {b}");
}

#[test]
fn the_sampled_loop_without_delay_or_filters_tends_to_the_continuous_one() {
    // The flight suite flagged as a flight stack's (a gyro tone of zero
    // amplitude) but with no delay and no filter: the flown loop is the
    // continuous one as the controller samples it (hold, backward
    // differences, forward-Euler integrator), which tends to the
    // continuous loop as the rate grows: Ms within 2 % at 1 kHz, and at
    // 10 kHz at least five times closer.
    let file = "../../results/flight-cascade-gains.json";
    let gains = GainFile::from_file(file.as_ref()).unwrap().axes;
    let at = |hz: f64| {
        let mut s = flight_scenario();
        s.simulation.control_hz = hz;
        let plain = LoopModel::new(&s);
        s.sensors.gyro_tones.push(GyroTone {
            freq_hz: 50.0,
            amplitude_rad_s: 0.0,
        });
        let flown = LoopModel::new(&s);
        assert!(!plain.flown() && flown.flown());
        Axis::ALL.map(|axis| (plain.ms(gains, axis), flown.ms(gains, axis)))
    };
    let (slow, fast) = (at(1000.0), at(10_000.0));
    for axis in Axis::ALL {
        let (c, d) = slow[axis.index()];
        let (c10, d10) = fast[axis.index()];
        assert!((d / c - 1.0).abs() < 0.02, "{axis}: {c} vs {d} at 1 kHz");
        assert!(
            (d10 / c10 - 1.0).abs() < 0.2 * (d / c - 1.0).abs(),
            "{axis}: {c10} vs {d10} at 10 kHz, {c} vs {d} at 1 kHz"
        );
    }
}

/// A loop's own noise, the one the limit holds, is measured with the
/// other loops at the baseline: the yaw loop's noise does not move when
/// roll and pitch change, though the vehicle's yaw command does (the loops
/// couple through the airframe).
#[test]
fn a_loops_own_noise_does_not_move_with_the_other_loops() {
    let s = x500_scenario();
    let baseline = s.baseline();
    let mut others = s.cascade_gains.expect("the x500 flies PX4's cascade");
    for axis in [Axis::Roll, Axis::Pitch] {
        let g = others.axis_mut(axis);
        g.p *= 1.5;
        g.d *= 0.5;
    }
    let others = quadtune_sim::ControlGains::Cascade(others);
    let own = loop_noise_pct(&s, &baseline, Axis::Yaw);
    assert_eq!(own, noise_pct(&s, &baseline)[Axis::Yaw.index()]);
    assert_eq!(loop_noise_pct(&s, &others, Axis::Yaw), own);
    let coupled = noise_pct(&s, &others)[Axis::Yaw.index()];
    assert!(
        coupled != own,
        "the yaw command's noise moved with roll and pitch: {own} -> {coupled}"
    );
    // Roll's own noise is its own gains' (more P, less D: it moves).
    assert!(loop_noise_pct(&s, &others, Axis::Roll) != loop_noise_pct(&s, &baseline, Axis::Roll));
}

#[test]
fn motor_noise_is_zero_without_gyro_noise_and_doubles_with_its_density() {
    let s = x500_scenario();
    let gains = s.seed_gains_of(Structure::Cascade);
    // A gyro that adds nothing (a zero tone) flies both hovers: they agree
    // to the bit.
    let mut quiet = s.clone();
    quiet.sensors.gyro_noise_rad_s_sqrt_hz = 0.0;
    quiet.sensors.gyro_tones = vec![GyroTone {
        freq_hz: 50.0,
        amplitude_rad_s: 0.0,
    }];
    assert_eq!(noise_pct(&quiet, &gains), [0.0; 4]);
    let once = noise_pct(&s, &gains);
    let mut twice = s.clone();
    twice.sensors.gyro_noise_rad_s_sqrt_hz *= 2.0;
    let doubled = noise_pct(&twice, &gains);
    for axis in [Axis::Roll, Axis::Pitch, Axis::Yaw] {
        let i = axis.index();
        assert!(once[i] > 0.1, "{axis}: {}", once[i]);
        // The same draws twice as large through loops that stay linear at
        // hover: twice the noise, to the loops' nonlinearity.
        assert!(
            (doubled[i] / once[i] - 2.0).abs() < 0.02,
            "{axis}: {} -> {}",
            once[i],
            doubled[i]
        );
    }
}

#[test]
fn the_x500s_suite_is_read_from_its_file_as_compiled_in() {
    let from_file = Scenario::from_file("../../scenarios/x500.json".as_ref()).unwrap();
    assert_eq!(from_file, x500_scenario());
}

#[test]
fn beat_baseline_adds_100_per_unit_of_each_part_above_the_baselines() {
    // The flight suite's roll loop with its Ki a hundredfold: scored with
    // and without the limit, the penalties differ by exactly
    // 100 (J / J_baseline - 1) for each part above the paper gains' own,
    // those taken from the baseline's separate score.
    use quadtune_tune::objective::TuningSettings;
    use quadtune_tune::suite::Suite;
    let s = std::sync::Arc::new(flight_scenario());
    let mut gains = s.baseline();
    if let quadtune_sim::ControlGains::Pid(g) = &mut gains {
        g.roll.ki = 1.0;
        g.roll.kd = 0.4;
    }
    let free = Suite::for_tuning(s.clone(), TuningSettings::default());
    let held = Suite::for_tuning(
        s.clone(),
        TuningSettings {
            beat_baseline: true,
            ..TuningSettings::default()
        },
    );
    let base = free.score_axis(Axis::Roll, &s.baseline());
    let (a, b) = (
        free.score_axis(Axis::Roll, &gains),
        held.score_axis(Axis::Roll, &gains),
    );
    assert_eq!(a.cost, b.cost);
    let over = |j: f64, jb: f64| 100.0 * (j / jb - 1.0).max(0.0);
    let want = over(a.step_cost, base.step_cost)
        + over(a.regulation_cost.unwrap(), base.regulation_cost.unwrap());
    assert!(want > 0.0, "the candidate is worse on a part");
    assert!(
        (b.penalty - a.penalty - want).abs() < 1e-9,
        "{} - {} vs {want}",
        b.penalty,
        a.penalty
    );
    // The baseline itself is never above itself.
    assert_eq!(
        held.score_axis(Axis::Roll, &s.baseline()).penalty,
        base.penalty
    );
}

#[test]
fn the_flown_loops_state_space_goes_unstable_where_its_frequency_response_says() {
    // Two independent computations of the x500's roll loop as flown: the
    // gain margin of its frequency response (hold, delay, filters) and the
    // eigenvalues of its sampled closed loop. Scaling K (P, I and D; FF is
    // 0) a little below the upper gain margin keeps it stable, a little
    // above makes it unstable.
    let s = x500_scenario();
    let model = LoopModel::new(&s);
    let quadtune_sim::ControlGains::Cascade(base) = s.baseline() else {
        panic!("a cascade baseline");
    };
    let gm = model
        .margins(base, Axis::Roll)
        .gain_margin_upper
        .expect("the roll loop has an upper gain margin");
    assert!(gm > 1.5 && gm < 10.0, "{gm}");
    let scaled = |f: f64| {
        let mut g = base;
        g.roll.k *= f;
        model.assess(g).discrete_stable
    };
    assert!(scaled(1.0));
    assert!(scaled(0.97 * gm), "stable below the gain margin {gm}");
    assert!(!scaled(1.03 * gm), "unstable above the gain margin {gm}");
}

/// Regression: PX4's defaults on the x500 with a payload (slower motors,
/// 6 ms) were "unstable as flown" because the QR iteration stalled on the
/// pitch loop's closed loop (its delay line a chain of zero eigenvalues),
/// though every margin was positive and the rollouts settle. The spectral
/// radius now comes from Gelfand's formula where QR gives up.
#[test]
fn px4s_defaults_on_the_payload_x500_are_stable_as_flown() {
    let s =
        quadtune_sim::Scenario::from_file("../../scenarios/x500-payload.json".as_ref()).unwrap();
    let model = LoopModel::new(&s);
    let quadtune_sim::ControlGains::Cascade(base) = s.baseline() else {
        panic!("a cascade baseline");
    };
    let a = model.assess(base);
    assert!(
        a.discrete_stable && a.stable,
        "{}",
        a.discrete_spectral_radius
    );
    for axis in Axis::ALL {
        let m = model.margins(base, axis);
        assert!(
            m.phase_margin_deg.is_some_and(|pm| pm > 0.0),
            "{axis}: {m:?}"
        );
    }
}
