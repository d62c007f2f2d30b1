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
    let mut g = Gains::PAPER;
    for axis in Axis::ALL {
        let p = g.axis_mut(axis);
        p.ki = 0.0;
        p.c = 0.0;
        p.derivative = Derivative::MeasuredRate;
    }
    g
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
        let mut spec = RolloutSpec::new(&scenario, case, &scenario.gains, Draw::Nominal, 0);
        spec.gains = gains;
        let (mut pd, mut cc) = (Trajectory::default(), Trajectory::default());
        let rp = run(&spec, &mut pd);
        let rc = run(&spec.with_cascade(cascade), &mut cc);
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
        let spec = RolloutSpec::new(&scenario, roll_step, &scenario.gains, Draw::Nominal, 0)
            .with_cascade(c);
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
    let spec = RolloutSpec::new(&scenario, roll_step, &scenario.gains, Draw::Nominal, 0)
        .with_cascade(limited);
    let mut t = Trajectory::default();
    run(&spec, &mut t);
    let at = t.rows.iter().find(|r| r.t >= 0.6).unwrap();
    assert!(at.state[idx::PHI] <= 0.05 + 1e-9, "{}", at.state[idx::PHI]);
}
