//! Physics invariants of the simulator, each against an independent number:
//! hover, the sign conventions, the mixer inversion, eq. 1, the linear closed
//! loop near hover, and RK4's order.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use quadtune_sim::*;
use quadtune_sim::{ReferenceStep, SensorNoise};

fn paper_case(name: &str) -> (Scenario, usize) {
    let s = paper_scenario();
    let i = s.cases.iter().position(|c| c.name == name).unwrap();
    (s, i)
}

fn fly(scenario: &Scenario, case: usize) -> (RolloutReport, Trajectory) {
    let spec = RolloutSpec::new(scenario, case, scenario.gains, Draw::Nominal, 0);
    let mut tr = Trajectory::default();
    let report = run(&spec, &mut tr);
    (report, tr)
}

/// The paper scenario with one case that steps nothing for `duration_s`.
fn hover_scenario(vehicle: Vehicle, duration_s: f64) -> Scenario {
    let mut s = paper_scenario();
    s.vehicle = vehicle;
    s.cases.truncate(1);
    s.cases[0].name = "hover".into();
    s.cases[0].steps.clear();
    s.cases[0].duration_s = duration_s;
    s
}

#[test]
fn hover_holds_for_ten_seconds_at_omega_0() {
    let s = hover_scenario(Vehicle::PAPER, 10.0);
    let (report, tr) = fly(&s, 0);
    assert_eq!(report.status, RolloutStatus::Completed);
    assert_eq!(tr.rows.len(), 10_001);
    for row in &tr.rows {
        let drift =
            (row.state[idx::X].powi(2) + row.state[idx::Y].powi(2) + row.state[idx::Z].powi(2))
                .sqrt();
        assert!(drift < 1e-9, "drift {drift} m at t = {}", row.t);
        for i in 0..4 {
            // sqrt(1.34 * 9.81 / (4 * 3.1e-6)) = 1029.62 rad/s.
            assert!((row.state[idx::OMEGA + i] - 1029.62).abs() < 0.01);
        }
    }
}

#[test]
fn a_positive_roll_step_moves_y_negative() {
    let (s, i) = paper_case("roll-step");
    let (_, tr) = fly(&s, i);
    let end = tr.rows.last().unwrap();
    assert!(end.state[idx::Y] < -1.0, "y = {}", end.state[idx::Y]);
    assert!(end.state[idx::X].abs() < 1e-6 * end.state[idx::Y].abs());
}

#[test]
fn a_positive_pitch_step_moves_x_positive() {
    let (s, i) = paper_case("pitch-step");
    let (_, tr) = fly(&s, i);
    let end = tr.rows.last().unwrap();
    assert!(end.state[idx::X] > 1.0, "x = {}", end.state[idx::X]);
    assert!(end.state[idx::Y].abs() < 1e-6 * end.state[idx::X]);
}

#[test]
fn a_yaw_step_leaves_x_and_y_at_hover() {
    let (s, i) = paper_case("yaw-step");
    let (_, tr) = fly(&s, i);
    let end = tr.rows.last().unwrap();
    assert!((end.state[idx::PSI] - 0.5).abs() < 0.05);
    for row in &tr.rows {
        assert!(row.state[idx::X].abs() < 1e-9 && row.state[idx::Y].abs() < 1e-9);
    }
}

proptest! {
    #[test]
    fn mixer_output_gives_back_the_command_when_unclamped(
        u1 in 8.0..20.0f64, u2 in -0.5..0.5f64, u3 in -0.5..0.5f64, u4 in -0.5..0.5f64,
    ) {
        let v = Vehicle::PAPER;
        let out = Mixer::new(&v).mix(&[u1, u2, u3, u4]);
        prop_assert!(!out.clamped);
        // Eqs. 23-26 written out here, independently of the crate's Rotors.
        let w = out.omega_cmd.map(|o| o * o);
        let (b, l, d) = (v.thrust_coeff, v.arm_length_m, v.drag_coeff);
        let back = [
            b * (w[0] + w[1] + w[2] + w[3]),
            b * l * (w[0] - w[1] - w[2] + w[3]),
            b * l * (w[0] + w[1] - w[2] - w[3]),
            d * (w[1] + w[3] - w[0] - w[2]),
        ];
        for (want, got) in [u1, u2, u3, u4].iter().zip(back) {
            prop_assert!((want - got).abs() < 1e-9, "{} vs {}", want, got);
        }
    }

    #[test]
    fn rotation_matrix_is_orthonormal_with_det_one(
        phi in -3.2..3.2f64, theta in -3.2..3.2f64, psi in -3.2..3.2f64,
    ) {
        let r = rotation_matrix(phi, theta, psi);
        prop_assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-12);
        prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn hover_holds_for_any_valid_vehicle(
        mass in 0.2..20.0f64, inertia in 1e-3..1.0f64, arm in 0.05..1.0f64,
        b in 1e-7..1e-4f64, d in 1e-8..1e-4f64, tau in 0.005..0.5f64, margin in 1.05..4.0f64,
    ) {
        let mut v = Vehicle {
            mass_kg: mass, ix_kg_m2: inertia, iy_kg_m2: inertia, iz_kg_m2: 1.8 * inertia,
            arm_length_m: arm, thrust_coeff: b, drag_coeff: d, tau_m_s: tau, ..Vehicle::PAPER
        };
        v.omega_max_rad_s = margin * v.hover_omega_rad_s();
        let s = hover_scenario(v, 2.0);
        prop_assert!(s.problems().is_empty(), "{}", s.problems());
        let (report, tr) = fly(&s, 0);
        prop_assert_eq!(report.status, RolloutStatus::Completed);
        let end = tr.rows.last().unwrap();
        for i in 0..12 {
            prop_assert!(end.state[i].abs() < 1e-9, "state {} = {}", i, end.state[i]);
        }
    }
}

/// phi(t) of the continuous linear closed loop for a roll step of `a` at t0:
/// plant 1/(Ix s^2 (tau_m s + 1)), PID with filter N s/(s+N) and weights b, c,
/// from the matrix exponential of the loop with the reference as a state.
fn linear_roll_response(v: &Vehicle, g: &PidGains, a: f64, times: &[f64]) -> Vec<f64> {
    // States: phi, p, U (delivered torque), integral of e, derivative filter f, r.
    let (ix, tau, n) = (v.ix_kg_m2, v.tau_m_s, g.n);
    // u = Kp (b r - phi) + Ki xi + Kd N (c r - phi - f)
    let u = [
        -g.kp - g.kd * n,
        0.0,
        0.0,
        g.ki,
        -g.kd * n,
        g.kp * g.b + g.kd * n * g.c,
    ];
    let mut m = DMatrix::<f64>::zeros(6, 6);
    m[(0, 1)] = 1.0;
    m[(1, 2)] = 1.0 / ix;
    for j in 0..6 {
        m[(2, j)] = u[j] / tau;
    }
    m[(2, 2)] -= 1.0 / tau;
    m[(3, 0)] = -1.0;
    m[(3, 5)] = 1.0;
    m[(4, 0)] = -n;
    m[(4, 4)] = -n;
    m[(4, 5)] = n * g.c;
    let x0 = DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0, 0.0, a]);
    times.iter().map(|&t| ((&m * t).exp() * &x0)[0]).collect()
}

#[test]
fn a_small_roll_step_follows_the_linear_closed_loop() {
    let (mut s, i) = paper_case("roll-step");
    let a = 1e-3;
    s.cases[i].steps = vec![ReferenceStep {
        axis: Axis::Roll,
        time_s: 0.5,
        value: a,
    }];
    let (_, tr) = fly(&s, i);
    let rows: Vec<_> = tr.rows.iter().filter(|r| r.t >= 0.5).step_by(10).collect();
    let times: Vec<f64> = rows.iter().map(|r| r.t - 0.5).collect();
    let linear = linear_roll_response(&s.vehicle, &s.gains.roll, a, &times);
    let worst = rows
        .iter()
        .zip(&linear)
        .map(|(r, l)| (r.state[idx::PHI] - l).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 0.02 * a,
        "worst deviation {worst:e} rad, 2 % of the step is {:e}",
        0.02 * a
    );
    // And the comparison has teeth: the response is far from flat.
    assert!(linear.iter().cloned().fold(0.0, f64::max) > 0.9 * a);
}

#[test]
fn rk4_error_falls_sixteen_fold_when_dt_halves() {
    let (mut s, i) = paper_case("roll-step");
    s.simulation.control_hz = 200.0;
    s.cases[i].duration_s = 2.0;
    let end_state = |substeps: u32| {
        let mut s = s.clone();
        s.simulation.substeps = substeps;
        fly(&s, i).1.rows.last().unwrap().state
    };
    let (x1, x2, x4) = (end_state(1), end_state(2), end_state(4));
    let diff = |a: &State, b: &State| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (p - q).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let ratio = diff(&x1, &x2) / diff(&x2, &x4);
    assert!((ratio - 16.0).abs() < 2.0, "ratio {ratio}");
}

#[test]
fn the_same_noise_seed_gives_the_same_rollout_and_another_seed_another() {
    let (mut s, i) = paper_case("roll-step");
    s.cases[i].noise = SensorNoise {
        roll_rad: 0.01,
        ..SensorNoise::default()
    };
    let end = |seed| {
        let spec = RolloutSpec::new(&s, i, s.gains, Draw::Nominal, seed);
        let mut tr = Trajectory::default();
        run(&spec, &mut tr);
        tr.rows.last().unwrap().state
    };
    assert_eq!(end(3), end(3));
    assert_ne!(end(3), end(4));
}

#[test]
fn a_force_pulse_on_a_hovering_vehicle_is_ballistic_in_x() {
    use quadtune_sim::{Disturbance, DisturbanceAxis, DisturbanceKind};
    let mut s = hover_scenario(Vehicle::PAPER, 3.0);
    s.cases[0].disturbances = vec![Disturbance {
        kind: DisturbanceKind::Force,
        axis: DisturbanceAxis::X,
        start_s: 1.0,
        duration_s: Some(0.5),
        magnitude: 1.0,
    }];
    let (_, tr) = fly(&s, 0);
    // x(3) = F/m (d^2/2 + d (3 - 1 - d)) with F = 1 N, d = 0.5 s: attitude is
    // untouched by a force through the centre of mass, and x is not controlled.
    let expected = (0.125 + 0.5 * 1.5) / 1.34;
    let end = tr.rows.last().unwrap();
    assert!(
        (end.state[idx::X] - expected).abs() < 1e-9,
        "{} vs {expected}",
        end.state[idx::X]
    );
    assert!(end.state[idx::PHI].abs() < 1e-12 && end.state[idx::Y].abs() < 1e-12);
}

#[test]
fn gains_that_flip_the_vehicle_are_a_diverged_outcome_not_an_error() {
    let (mut s, i) = paper_case("roll-step");
    // No roll control at all (zero gains), and a held roll torque: nothing
    // resists it, so the vehicle tips over.
    s.gains.roll = PidGains {
        kp: 0.0,
        ki: 0.0,
        kd: 0.0,
        ..s.gains.roll
    };
    s.cases[i].disturbances = vec![quadtune_sim::Disturbance {
        kind: quadtune_sim::DisturbanceKind::Torque,
        axis: quadtune_sim::DisturbanceAxis::Roll,
        start_s: 1.0,
        duration_s: None,
        magnitude: 0.5,
    }];
    let (report, tr) = fly(&s, i);
    // Uncontrolled, phi = T (t - 1)^2 / (2 Ix) passes pi/2 at t = 1 + sqrt(pi Ix / T).
    let expected = 1.0 + (std::f64::consts::PI * 0.048 / 0.5).sqrt();
    match report.status {
        RolloutStatus::Diverged { t_s, reason } => {
            assert_eq!(reason, Divergence::Flipped);
            assert!((t_s - expected).abs() < 0.01, "{t_s} vs {expected}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(tr.rows.len(), report.samples);
}

#[test]
fn tilt_compensation_removes_the_altitude_offset_of_a_held_roll() {
    let (mut s, i) = paper_case("roll-step");
    // PD altitude loop, so that the offset is not integrated away.
    s.gains.altitude.ki = 0.0;
    let end = |tilt_compensation: bool| {
        let mut s = s.clone();
        s.controller.tilt_compensation = tilt_compensation;
        *fly(&s, i).1.rows.last().unwrap()
    };
    // Without it the loop must make up cos(phi) U1 = m g from its own error:
    // z = -m g (1/cos(phi) - 1) / Kp at rest.
    let plain = end(false);
    let phi = plain.state[idx::PHI];
    let expected = -1.34 * 9.81 * (1.0 / phi.cos() - 1.0) / 3.0;
    assert!(
        (plain.state[idx::Z] - expected).abs() < 0.02 * expected.abs(),
        "{} vs {expected}",
        plain.state[idx::Z]
    );
    let compensated = end(true);
    assert!(
        compensated.state[idx::Z].abs() < 0.01 * expected.abs(),
        "{}",
        compensated.state[idx::Z]
    );
}
