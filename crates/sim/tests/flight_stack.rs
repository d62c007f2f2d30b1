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

/// A 2 s hover of the paper vehicle, no steps, with the gyro of `sensors`
/// and the low-pass at `cutoff_hz`, flown by a cascade whose rate loops
/// are P only and so weak that the vehicle does not move: its roll output
/// over `A K P` is minus the rate it read.
fn read_rates(sensors: Sensors, cutoff_hz: f64, seed: u64) -> Vec<f64> {
    let mut s = paper_scenario();
    s.cases.truncate(1);
    s.cases[0].steps.clear();
    s.cases[0].duration_s = 2.0;
    s.sensors = sensors;
    s.controller.gyro_cutoff_hz = cutoff_hz;
    let mut g = CascadeGains::mapped_pid(&s.gains, &s.vehicle);
    for axis in Axis::ALL {
        let l = g.axis_mut(axis);
        (l.p, l.i, l.d, l.ff) = (1e-9, 0.0, 0.0, 0.0);
    }
    let spec = RolloutSpec::new(&s, 0, g, Draw::Nominal, seed);
    let mut tr = Trajectory::default();
    run(&spec, &mut tr);
    let unit = authority(&s.vehicle)[0] * g.roll.k * g.roll.p;
    tr.rows.iter().map(|r| -r.loop_output[0] / unit).collect()
}

fn std_dev(v: &[f64]) -> f64 {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn the_gyro_noise_reaches_the_loops_with_its_density_times_root_rate() {
    let sensors = Sensors {
        gyro_noise_rad_s_sqrt_hz: 0.003,
        gyro_tones: Vec::new(),
    };
    // 2001 samples of N(0, (0.003 sqrt(1000))^2): within 5 % (3.2 sigma of
    // the sample standard deviation's spread, 1/sqrt(2 n) = 1.6 %).
    let read = read_rates(sensors.clone(), 0.0, 3);
    let sigma = 0.003 * 1000f64.sqrt();
    assert!(
        (std_dev(&read) / sigma - 1.0).abs() < 0.05,
        "{}",
        std_dev(&read)
    );
    // The same seed reads the same noise; another seed other noise.
    assert_eq!(read, read_rates(sensors.clone(), 0.0, 3));
    assert_ne!(read, read_rates(sensors.clone(), 0.0, 4));
    // Through the 40 Hz Butterworth at 1 kHz, white noise keeps the share
    // of its variance that (1/pi) int_0^pi |H(e^jt)|^2 dt gives, integrated
    // here on the filter's transfer function (not its recursion).
    let f = LowPass2p::new(1000.0, 40.0).unwrap();
    let n = 100_000;
    let share: f64 = (0..n)
        .map(|i| {
            let t = std::f64::consts::PI * (i as f64 + 0.5) / n as f64;
            f.response(t * 1000.0, 1e-3).norm_sqr()
        })
        .sum::<f64>()
        / n as f64;
    let filtered = read_rates(sensors, 40.0, 3);
    let want = sigma * share.sqrt();
    assert!(
        (std_dev(&filtered) / want - 1.0).abs() < 0.1,
        "{} vs {want}",
        std_dev(&filtered)
    );
}

#[test]
fn a_gyro_tone_is_read_at_its_frequency_and_amplitude() {
    // 50 Hz, 0.1 rad/s, no noise and no filter: sample k reads
    // 0.1 sin(2 pi 50 k / 1000).
    let sensors = Sensors {
        gyro_noise_rad_s_sqrt_hz: 0.0,
        gyro_tones: vec![GyroTone {
            freq_hz: 50.0,
            amplitude_rad_s: 0.1,
        }],
    };
    let read = read_rates(sensors, 0.0, 0);
    for (k, r) in read.iter().enumerate().take(200) {
        let want = 0.1 * (std::f64::consts::TAU * 50.0 * k as f64 / 1000.0).sin();
        assert!((r - want).abs() < 1e-6, "sample {k}: {r} vs {want}");
    }
}

#[test]
fn noisy_lanes_of_a_batch_are_each_rollout_alone() {
    let mut s = flight_scenario();
    s.sensors.gyro_noise_rad_s_sqrt_hz = 0.003;
    s.controller.gyro_cutoff_hz = 40.0;
    s.controller.yaw_torque_cutoff_hz = 2.0;
    s.controller.delay_s = 0.004;
    let g = s.seed_gains_of(Structure::Cascade);
    let specs: [RolloutSpec<'_>; 4] =
        std::array::from_fn(|l| RolloutSpec::new(&s, 1, g, Draw::Sample(l), 9));
    let mut batch: [Trajectory; 4] = Default::default();
    run_batch(&specs, &mut batch);
    for (spec, lane) in specs.iter().zip(&batch) {
        let mut alone = Trajectory::default();
        run(spec, &mut alone);
        assert_eq!(alone.rows, lane.rows);
    }
}

#[test]
fn the_yaw_torque_low_pass_filters_the_yaw_output() {
    // The first sample of a yaw step: the output is alpha times the
    // unfiltered one, alpha = Ts / (Ts + 1 / (2 pi 2 Hz)).
    let mut s = paper_scenario();
    s.cases.retain(|c| c.name == "yaw-step");
    s.cases[0].duration_s = 1.0;
    let first_yaw = |s: &Scenario| {
        let g = CascadeGains::mapped_pid(&s.gains, &s.vehicle);
        let mut tr = Trajectory::default();
        run(&RolloutSpec::new(s, 0, g, Draw::Nominal, 0), &mut tr);
        let k = tr.rows.iter().position(|r| r.reference[2] != 0.0).unwrap();
        tr.rows[k].loop_output[2]
    };
    let plain = first_yaw(&s);
    s.controller.yaw_torque_cutoff_hz = 2.0;
    let alpha = 1e-3 / (1e-3 + 1.0 / (2.0 * std::f64::consts::PI * 2.0));
    assert!(plain != 0.0);
    assert!((first_yaw(&s) - alpha * plain).abs() < 1e-15 * plain.abs().max(1.0));
}

#[test]
fn the_mixer_of_the_papers_rotor_list_is_the_papers_mixer_bit_for_bit() {
    // The rotors that eqs. 23-26 describe, given as a list: the general
    // inverse takes the closed form of a symmetric frame, 1 / (4 g), which
    // is eqs. 27-30's arithmetic exactly.
    let paper = Vehicle::PAPER;
    let listed = Vehicle {
        rotors: Some(Rotor::paper(paper.arm_length_m)),
        ..paper
    };
    let (a, b) = (Mixer::new(&paper), Mixer::new(&listed));
    let mut seed = 1u64;
    let mut next = || {
        seed = mix_seed(seed, 1, 2);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for _ in 0..1000 {
        let u = [
            13.0 + 20.0 * next(),
            4.0 * next(),
            4.0 * next(),
            30.0 * next(),
        ];
        let (x, y) = (a.mix(&u), b.mix(&u));
        assert_eq!(x.omega_cmd, y.omega_cmd, "{u:?}");
        assert_eq!(x.clamped, y.clamped);
        // What the clamped commands deliver is the same sum in another
        // order: equal to rounding.
        for (p, q) in x.delivered.iter().zip(y.delivered) {
            assert!((p - q).abs() <= 1e-12 * (1.0 + p.abs()), "{p} vs {q}");
        }
    }
}

#[test]
fn a_rotor_list_gives_the_moments_spec_7a_writes() {
    // Roll -y F, pitch x F, yaw spin (d / b) F, thrust sum F, by hand for
    // the x500's rotors (Gazebo's model.sdf: (+-0.174, +-0.174) m).
    let r = 0.174;
    let rotors = [
        Rotor {
            x_m: r,
            y_m: r,
            spin: 1.0,
        },
        Rotor {
            x_m: -r,
            y_m: -r,
            spin: 1.0,
        },
        Rotor {
            x_m: r,
            y_m: -r,
            spin: -1.0,
        },
        Rotor {
            x_m: -r,
            y_m: r,
            spin: -1.0,
        },
    ];
    let v = Vehicle {
        thrust_coeff: 8.54858e-6,
        drag_coeff: 8.54858e-6 * 0.016,
        rotors: Some(rotors),
        ..Vehicle::PAPER
    };
    let w = [
        700.0f64.powi(2),
        710.0f64.powi(2),
        720.0f64.powi(2),
        730.0f64.powi(2),
    ];
    let f = w.map(|w| 8.54858e-6 * w);
    let u = ForceMap::of(&v).generalised_forces(&w);
    let want = [
        f.iter().sum::<f64>(),
        -r * f[0] + r * f[1] + r * f[2] - r * f[3],
        r * f[0] - r * f[1] + r * f[2] - r * f[3],
        0.016 * (f[0] + f[1] - f[2] - f[3]),
    ];
    for (a, b) in u.iter().zip(want) {
        assert!(
            (a - b).abs() < 1e-12 * b.abs().max(1.0),
            "{u:?} vs {want:?}"
        );
    }
    // The general mixer inverts it.
    let back = ForceMap::of(&v).generalised_forces(&Mixer::new(&v).unclamped(&want));
    for (a, b) in back.iter().zip(want) {
        assert!(
            (a - b).abs() < 1e-9 * b.abs().max(1.0),
            "{back:?} vs {want:?}"
        );
    }
}

#[test]
fn rotors_that_cannot_yaw_are_refused() {
    let mut v = Vehicle::PAPER;
    let mut rotors = Rotor::paper(0.2);
    for r in &mut rotors {
        r.spin = 1.0;
    }
    v.rotors = Some(rotors);
    let mut p = Problems::default();
    v.validate("vehicle", &mut p);
    assert!(p.to_string().contains("vehicle.rotors"), "{p}");
    rotors[0].spin = 0.5;
    v.rotors = Some(rotors);
    let mut p = Problems::default();
    v.validate("vehicle", &mut p);
    assert!(p.to_string().contains("vehicle.rotors[0].spin"), "{p}");
}

#[test]
fn px4s_allocation_holds_hover_and_mixes_normalised_torque() {
    // The x500's allocation on its own motor map: hover at the thrust whose
    // motor command gives sqrt(m g / (4 b)), by hand.
    let v = Vehicle {
        mass_kg: 2.0,
        thrust_coeff: 8.54858e-6,
        drag_coeff: 8.54858e-6 * 0.016,
        omega_max_rad_s: 1000.0,
        gravity_m_s2: 9.80665,
        ..Vehicle::PAPER
    };
    let settings = ControllerSettings {
        structure: Structure::Cascade,
        allocation: Some(Px4Allocation::new(AllocationRotor::GZ_X500).unwrap()),
        motor_map: Some(MotorMap {
            omega_min_rad_s: 150.0,
            omega_max_rad_s: 1000.0,
        }),
        ..ControllerSettings::default()
    };
    let mixer = Mixer::of(&v, &settings, Structure::Cascade);
    assert!(mixer.is_normalised());
    let omega0 = (2.0f64 * 9.80665 / (4.0 * 8.54858e-6)).sqrt();
    let th = mixer.hover_command();
    assert!((th - (omega0 - 150.0) / 850.0).abs() < 1e-12, "{th}");
    let hover = mixer.mix(&[th, 0.0, 0.0, 0.0]);
    for w in hover.omega_cmd {
        assert!((w - omega0).abs() < 1e-9, "{w} vs {omega0}");
    }
    assert!(!hover.clamped);
    // A pure roll command leaves the collective where it was, and the
    // one-loop PID on the same suite keeps its force mixer.
    let rolled = mixer.mix(&[th, 0.1, 0.0, 0.0]);
    let mean: f64 = rolled
        .omega_cmd
        .iter()
        .map(|w| (w - 150.0) / 850.0)
        .sum::<f64>()
        / 4.0;
    assert!((mean - th).abs() < 1e-12);
    assert!(!Mixer::of(&v, &settings, Structure::Pid).is_normalised());
    assert_eq!(
        settings.output_scale(&mixer, &v),
        [1.0, 1.0, 1.0, th / 9.80665]
    );
}

/// The largest |z| [m] of a 3 s hover of the x500 on `plant` with PX4's
/// defaults, and the rollout's rows.
fn hover_on(s: &Scenario, plant: Vehicle) -> (f64, Vec<TrajectoryRow>) {
    let mut s = s.clone();
    s.cases.retain(|c| c.name == "roll-step");
    s.cases[0].steps.clear();
    s.cases[0].duration_s = 3.0;
    let mut spec = RolloutSpec::new(&s, 0, s.seed_gains(), Draw::Nominal, 0);
    spec.plant = plant;
    let mut t = Trajectory::default();
    assert_eq!(run(&spec, &mut t).status, RolloutStatus::Completed);
    let z = t
        .rows
        .iter()
        .map(|r| r.state[idx::Z].abs())
        .fold(0.0, f64::max);
    (z, t.rows)
}

#[test]
fn a_hover_thrust_estimator_starts_a_vehicle_off_its_model_trimmed() {
    let mut with = x500_scenario();
    with.controller.hover_estimator = true;
    let mut without = with.clone();
    without.controller.hover_estimator = false;
    // The nominal vehicle flies exactly as without the estimator.
    let nominal = with.vehicle;
    assert_eq!(hover_on(&with, nominal).1, hover_on(&without, nominal).1);
    // 3 % light with 3 % more thrust per rotor: the nominal feed-forward
    // climbs away (about 6 % of g before the integrator catches it, some
    // centimetres); the estimated one flies as the nominal vehicle does
    // (whose start has a few millimetres of its own: the rotors start
    // alike, PX4's allocation commands them not quite so).
    let mut off = nominal;
    off.mass_kg *= 0.97;
    off.thrust_coeff *= 1.03;
    let (own, _) = hover_on(&with, nominal);
    let (drift, _) = hover_on(&without, off);
    let (held, rows) = hover_on(&with, off);
    assert!(drift > 0.04, "the nominal feed-forward drifted {drift} m");
    assert!(own < 0.1 * drift, "the nominal vehicle drifted {own} m");
    assert!(
        (held / own - 1.0).abs() < 0.02,
        "{held} m against the nominal's {own} m"
    );
    assert_eq!(rows[0].state[idx::OMEGA], off.hover_omega_rad_s());
}

#[test]
fn the_hover_command_on_another_vehicle_carries_it() {
    // The paper's mixer inverts the nominal b: a rotor of b' gives b'/b of
    // the thrust asked, so a vehicle of mass m' hovers at m' g b / b'.
    let s = paper_scenario();
    let mixer = Mixer::of(&s.vehicle, &s.controller, Structure::Pid);
    let own = mixer.hover_command_on(&s.vehicle);
    assert!((own / mixer.hover_command() - 1.0).abs() < 1e-12, "{own}");
    let mut other = s.vehicle;
    other.mass_kg *= 1.04;
    other.thrust_coeff *= 0.98;
    let want = other.mass_kg * other.gravity_m_s2 * s.vehicle.thrust_coeff / other.thrust_coeff;
    let got = mixer.hover_command_on(&other);
    assert!((got / want - 1.0).abs() < 1e-12, "{got} against {want}");
}
