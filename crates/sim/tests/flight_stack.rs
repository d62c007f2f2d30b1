//! What a flight stack puts between the loops and the vehicle (spec section
//! 7), each against an independent calculation: the transport delay, the
//! motors' spin-up and spin-down time constants.

use quadtune_sim::*;

/// The paper's roll step (at 0.5 s) with `delay_s` of transport delay.
fn roll_step(delay_s: f64) -> Scenario {
    let mut s = paper_scenario();
    s.cases.retain(|c| c.name == "roll-step");
    s.cases[0].duration_s = 1.0;
    s.controller.delay_s = delay_s;
    s
}

/// The samples of case 0 and the rotor commands the controller gave at each.
fn fly(s: &Scenario) -> (Vec<TrajectoryRow>, Vec<[f64; 4]>) {
    struct Commands(Vec<[f64; 4]>);
    impl Observer for Commands {
        fn observe(&mut self, s: &Sample<'_>) {
            self.0.push(s.control.omega_cmd);
        }
    }
    let spec = RolloutSpec::new(s, 0, s.gains, Draw::Nominal, 0);
    let mut observer = (Trajectory::default(), Commands(Vec::new()));
    let report = run(&spec, &mut observer);
    assert_eq!(report.status, RolloutStatus::Completed);
    (observer.0.rows, observer.1.0)
}

#[test]
fn a_delay_rounds_up_to_whole_control_periods() {
    let c = |delay_s| ControllerSettings {
        delay_s,
        ..ControllerSettings::default()
    };
    // 4 ms at 400 Hz is 1.6 periods: 2. An exact multiple stays itself.
    assert_eq!(c(0.004).delay_periods(400.0), 2);
    assert_eq!(c(0.005).delay_periods(400.0), 2);
    assert_eq!(c(0.003).delay_periods(1000.0), 3);
    assert_eq!(c(0.0).delay_periods(1000.0), 0);
}

#[test]
fn the_plant_flies_the_controllers_commands_exactly_k_samples_late() {
    // Replayed by hand: the nominal plant stepped by RK4 on the recorded
    // commands of sample n - k (hover before the first), which must give
    // the delayed rollout's states bit for bit; with k = 0 the same replay
    // is the undelayed rollout.
    for k in [0usize, 1, 3] {
        let s = roll_step(k as f64 * 1e-3);
        let (rows, commands) = fly(&s);
        let plants = PlantLanes::of(&[&s.vehicle]);
        let omega0 = s.vehicle.hover_omega_rad_s();
        let mut x = Plant::hover_state(omega0).map(|v| Lanes([v]));
        for n in 0..rows.len() - 1 {
            let cmd = if n < k { [omega0; 4] } else { commands[n - k] };
            plants.rk4_step(
                &mut x,
                1e-3,
                &cmd.map(|w| Lanes([w])),
                &External::default().splat(),
            );
            let next = x.map(|v| v.0[0]);
            assert_eq!(next, rows[n + 1].state, "k = {k}, sample {}", n + 1);
        }
    }
}

#[test]
fn a_delay_of_k_periods_holds_the_step_response_back_by_exactly_k_samples() {
    let (plain, _) = fly(&roll_step(0.0));
    let moved = |rows: &[TrajectoryRow]| {
        rows.iter()
            .position(|r| r.state[idx::OMEGA] != rows[0].state[idx::OMEGA])
            .unwrap()
    };
    let start = moved(&plain);
    assert_eq!(
        start, 501,
        "the step at 0.5 s reaches the rotors by the next sample"
    );
    for k in [1usize, 2, 5] {
        let (delayed, _) = fly(&roll_step(k as f64 * 1e-3));
        assert_eq!(moved(&delayed), start + k, "k = {k}");
        // The first sample that moves is the undelayed one, k samples later:
        // the attitude, rates and rotors bit for bit (hover at the paper's
        // rounding drifts the altitude by nanometres in the meantime).
        assert_eq!(
            delayed[start + k].state[idx::PHI..],
            plain[start].state[idx::PHI..],
            "k = {k}"
        );
    }
}

#[test]
fn a_delay_out_of_range_is_refused_by_its_field() {
    for bad in ["-0.001", "0.6"] {
        let text = FLIGHT_SCENARIO_JSON.replacen(
            "\"controller\": {",
            &format!("\"controller\": {{\"delay_s\": {bad}, "),
            1,
        );
        assert_ne!(
            text, FLIGHT_SCENARIO_JSON,
            "the suite has a controller block"
        );
        let err = Scenario::from_json(&text, "x.json".as_ref()).unwrap_err();
        assert!(err.to_string().contains("controller.delay_s"), "{err}");
    }
}

#[test]
fn spin_up_and_spin_down_follow_their_own_time_constants() {
    // Gazebo's x500 motors: 12.5 ms up, 25 ms down. The rotor speed's
    // derivative is (command - speed) / tau, by hand.
    let v = Vehicle {
        tau_up_s: Some(0.0125),
        tau_down_s: Some(0.025),
        ..Vehicle::PAPER
    };
    let plant = Plant::new(&v);
    let x = Plant::hover_state(1000.0);
    let dx = plant.derivative(&x, &[1100.0, 900.0, 1000.0, 1050.0], &External::default());
    let rates = &dx[idx::OMEGA..];
    assert!((rates[0] - 100.0 / 0.0125).abs() < 1e-9, "{rates:?}");
    assert!((rates[1] + 100.0 / 0.025).abs() < 1e-9, "{rates:?}");
    assert_eq!(rates[2], 0.0);
    assert!((rates[3] - 50.0 / 0.0125).abs() < 1e-9, "{rates:?}");
    // Without them, both are tau_m, bit for bit.
    let paper = Plant::new(&Vehicle::PAPER).derivative(
        &x,
        &[1100.0, 900.0, 1000.0, 1000.0],
        &External::default(),
    );
    assert_eq!(paper[idx::OMEGA], (1100.0 - 1000.0) * (1.0 / 0.15));
    assert_eq!(paper[idx::OMEGA + 1], (900.0 - 1000.0) * (1.0 / 0.15));
}

#[test]
fn a_motor_time_uncertainty_scales_spin_up_and_spin_down_alike() {
    let mut v = Vehicle {
        tau_up_s: Some(0.0125),
        tau_down_s: Some(0.025),
        ..Vehicle::PAPER
    };
    v.scale_motor_time(1.1);
    let (up, down) = v.motor_time_constants();
    assert!((up - 0.01375).abs() < 1e-15 && (down - 0.0275).abs() < 1e-15);
    assert!((v.tau_m_s - 0.165).abs() < 1e-15);
}
