//! The cascade against the paper's loop it generalises. With I = 0, FF = 0,
//! K = 1, no derivative filter and no rate limit, a PD mapped over
//! (outer P = Kp/Kd, rate P = Kd / authority) is the one-loop PD with b = 1,
//! c = 0 and its derivative on the measured rate (the N -> infinity limit
//! of the paper's filter): u = Kd (Kp/Kd e - y') = Kp e - Kd y'. The two
//! rollouts must agree to 1e-9 on every case of the paper suite, mixer
//! saturation and all.

use quadtune_sim::*;

/// The paper's gains as PDs on the measured rate.
fn one_loop() -> Gains {
    quadtune_sim::testing::measured_rate_pd(&Gains::PAPER)
}

/// The same PDs as cascades on `vehicle`.
fn mapped(g: &Gains, vehicle: &Vehicle) -> CascadeGains {
    CascadeGains::mapped_pid(g, vehicle)
}

#[test]
fn a_mapped_pd_cascade_flies_the_one_loop_pd_to_1e_9() {
    let mut scenario = paper_scenario();
    // A 4 N m roll knock for 50 ms at 2 s: the rate it leaves asks for more
    // than the 3.6 N m the mixer has, so the mixer saturates.
    scenario.cases[0].disturbances = vec![Disturbance {
        kind: DisturbanceKind::Torque,
        axis: DisturbanceAxis::Roll,
        start_s: 2.0,
        duration_s: Some(0.05),
        magnitude: 4.0,
    }];
    let gains = one_loop();
    let cascade = mapped(&gains, &scenario.vehicle);
    let mut saturated = 0;
    for case in 0..scenario.cases.len() {
        let spec = RolloutSpec::new(&scenario, case, gains, Draw::Nominal, 0);
        let (mut pd, mut cc) = (Trajectory::default(), Trajectory::default());
        let rp = run(&spec, &mut pd);
        let rc = run(
            &RolloutSpec::new(&scenario, case, cascade, Draw::Nominal, 0),
            &mut cc,
        );
        assert_eq!(rp.status, RolloutStatus::Completed, "{}", spec.case.name);
        assert_eq!(rc.status, rp.status);
        assert_eq!(rc.saturated_samples, rp.saturated_samples);
        saturated += rp.saturated_samples;
        let mut worst: f64 = 0.0;
        for (a, b) in pd.rows.iter().zip(&cc.rows) {
            for (x, y) in a.state.iter().zip(&b.state) {
                worst = worst.max((x - y).abs() / y.abs().max(1.0));
            }
        }
        assert_eq!(pd.rows.len(), cc.rows.len());
        assert!(worst < 1e-9, "{}: {worst:e}", spec.case.name);
    }
    assert!(saturated > 0, "the mixer saturates somewhere");
}

/// The cascade's own parts move the response as they should: integral action
/// removes a held torque's offset that the PD leaves, and a rate limit slows
/// the step.
#[test]
fn integral_action_and_the_rate_limit_act() {
    let mut scenario = paper_scenario();
    let roll_step = 0;
    scenario.cases[roll_step].disturbances = vec![Disturbance {
        kind: DisturbanceKind::Torque,
        axis: DisturbanceAxis::Roll,
        start_s: 1.0,
        duration_s: None,
        magnitude: 0.05,
    }];
    let base = mapped(&one_loop(), &scenario.vehicle);
    let end_error = |c: CascadeGains| {
        let spec = RolloutSpec::new(&scenario, roll_step, c, Draw::Nominal, 0);
        let mut t = Trajectory::default();
        run(&spec, &mut t);
        let last = t.rows.last().unwrap();
        (last.state[idx::PHI] - 0.2).abs()
    };
    let pd = end_error(base);
    // A PD holds the torque with a steady error: 0.05 N m / Kp = 0.05 rad.
    assert!((pd - 0.05).abs() < 5e-3, "{pd}");
    let mut pid = base;
    pid.roll.i = 0.5;
    assert!(end_error(pid) < 0.1 * pd, "{} vs {pd}", end_error(pid));
    // A 0.5 rad/s limit: 0.2 rad takes at least 0.4 s, so at 0.6 s (0.1 s
    // after the step) the roll is below 0.05 rad.
    let mut limited = base;
    limited.roll.rate_max = 0.5;
    let spec = RolloutSpec::new(&scenario, roll_step, limited, Draw::Nominal, 0);
    let mut t = Trajectory::default();
    run(&spec, &mut t);
    let at = t.rows.iter().find(|r| r.t >= 0.6).unwrap();
    assert!(at.state[idx::PHI] <= 0.05 + 1e-9, "{}", at.state[idx::PHI]);
}

/// The sampled closed loop, as the rollout flies the cascade: a mapped PD
/// has the sampled one-loop PD's modes (the states that feed nothing
/// aside), and a loop it calls unstable never settles in the nonlinear
/// rollout while one it calls stable does.
#[test]
fn the_sampled_cascade_loop_has_the_pds_modes_and_predicts_the_rollout() {
    let scenario = paper_scenario();
    let v = scenario.vehicle;
    let model = HoverModel::at_hover(&v, &v);
    let ts = scenario.simulation.control_period_s();
    let pd = one_loop();
    let cascade = mapped(&pd, &v);
    let unit = authority(&v);
    let live = |m: &nalgebra::DMatrix<f64>, idle: &[f64]| {
        let mut l: Vec<nalgebra::Complex<f64>> = eigenvalues(m)
            .unwrap()
            .into_iter()
            // Modes that feed nothing sit at 0 and 1 (integrators without
            // gain, the uncontrolled positions), split by round-off to about
            // sqrt(eps) where they repeat.
            .filter(|z| z.norm() > 1e-6 && (z - 1.0).norm() > 1e-6)
            .filter(|z| {
                idle.iter()
                    .all(|&i| (z.re - i).abs() > 1e-6 || z.im.abs() > 1e-6)
            })
            .collect();
        l.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        l
    };
    // The PID's idle filter modes sit at 1 - ts N/(1 + N ts).
    let d = 100.0 / (1.0 + 100.0 * ts);
    let one = live(&model.sampled_closed_loop(&pd, ts), &[1.0 - ts * d]);
    // The cascade's idle derivative filters (D = 0) sit at 1 - alpha.
    let alpha = cascade.roll.derivative_alpha(ts);
    let two = live(
        &model.sampled_cascade_closed_loop(&cascade, &unit, ts),
        &[1.0 - alpha],
    );
    assert_eq!(one.len(), two.len(), "{one:?}\nvs {two:?}");
    for (a, b) in one.iter().zip(&two) {
        assert!((a - b).norm() < 1e-9, "{a} vs {b}");
    }
    // Stiffer and stiffer rate loops: the largest |z| against what the
    // roll step does.
    for (k, stable) in [(1.0, true), (200.0, false)] {
        let mut c = cascade;
        c.roll.k = k;
        let rho = live(&model.sampled_cascade_closed_loop(&c, &unit, ts), &[])
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        assert_eq!(rho < 1.0 + 1e-9, stable, "K {k}: spectral radius {rho}");
        // The mixer's limits keep an unstable loop bounded (a limit cycle,
        // not a flip), so the test is whether the step settles: the roll
        // over the last two seconds within 1 mrad of its target, or not.
        let spec = RolloutSpec::new(&scenario, 0, c, Draw::Nominal, 0);
        let mut t = Trajectory::default();
        run(&spec, &mut t);
        let tail = t
            .rows
            .iter()
            .filter(|r| r.t >= 8.0)
            .map(|r| (r.state[idx::PHI] - 0.2).abs())
            .fold(0.0, f64::max);
        assert_eq!(tail < 1e-3, stable, "K {k}: the last 2 s stray {tail} rad");
    }
}

/// The full model's continuous cascade loop decouples at hover: its modes
/// are each axis's own cascade loop's (`AxisPlant::cascade_closed_loop`, a
/// separate derivation on the reduced realisation), with every term on
/// (I, D through its filter, FF) and with the filter off.
#[test]
fn the_full_cascade_loop_has_each_axis_loops_modes() {
    let v = paper_scenario().vehicle;
    let model = HoverModel::at_hover(&v, &v);
    let unit = authority(&v);
    let mut full_on = mapped(&Gains::PAPER, &v);
    for axis in Axis::ALL {
        let g = full_on.axis_mut(axis);
        g.d = 0.01 * g.p;
        g.ff = 0.2 * g.p;
        g.k = 1.3;
    }
    let mut filter_off = full_on;
    for axis in Axis::ALL {
        filter_off.axis_mut(axis).d_cutoff_hz = 0.0;
    }
    for gains in [full_on, filter_off] {
        let full = eigenvalues(&model.cascade_closed_loop(&gains, &unit)).unwrap();
        for axis in Axis::ALL {
            let g = gains.axis(axis);
            let own = model
                .axis_plant(axis)
                .cascade_closed_loop(g, unit[axis.index()]);
            // The axis's realisation keeps the three rotor modes it does
            // not excite, at -1/tau_m: in the full loop other axes move them.
            let idle = -1.0 / v.tau_m_s;
            for l in eigenvalues(&own).unwrap() {
                if (l.re - idle).abs() < 1e-6 && l.im.abs() < 1e-6 {
                    continue;
                }
                // Each of the axis's modes is a mode of the full loop.
                let nearest = full
                    .iter()
                    .map(|z| (z - l).norm())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    nearest < 1e-6 * l.norm().max(1.0),
                    "{axis:?}: {l} not in {full:?}"
                );
                assert!(l.re < 0.0, "{axis:?}: {l}");
            }
        }
    }
}

/// A scenario's `controller.structure` picks the seed gains a run flies:
/// the paper's PIDs by default, them mapped onto the cascade for
/// `cascade`, or the scenario's own `cascade_gains`, validated by path.
#[test]
fn a_scenarios_structure_picks_its_seed_gains() {
    let text = PAPER_SCENARIO_JSON;
    let origin = std::path::Path::new("s.json");
    let pid = Scenario::from_json(text, origin).unwrap();
    assert_eq!(pid.controller.structure, Structure::Pid);
    assert_eq!(pid.seed_gains(), ControlGains::Pid(Gains::PAPER));
    let cascade_text = text.replacen(
        "\"controller\": {",
        "\"controller\": {\"structure\": \"cascade\", ",
        1,
    );
    let cascade = Scenario::from_json(&cascade_text, origin).unwrap();
    let mapped = mapped(&Gains::PAPER, &cascade.vehicle);
    assert_eq!(cascade.seed_gains(), ControlGains::Cascade(mapped));
    let mut own = mapped;
    own.roll.p = 0.25;
    let block = format!(
        "\"cascade_gains\": {}, \"controller\": {{",
        serde_json::to_string(&own).unwrap()
    );
    let with_own = cascade_text.replacen("\"controller\": {", &block, 1);
    let s = Scenario::from_json(&with_own, origin).unwrap();
    assert_eq!(s.seed_gains(), ControlGains::Cascade(own));
    assert_eq!(
        s.seed_gains_of(Structure::Pid),
        ControlGains::Pid(Gains::PAPER)
    );
    let negative = with_own.replacen("\"p\":0.25", "\"p\":-0.25", 1);
    let err = Scenario::from_json(&negative, origin)
        .unwrap_err()
        .to_string();
    assert_eq!(err, "s.json: cascade_gains.roll.p: must be >= 0, got -0.25");
}
