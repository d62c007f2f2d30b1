//! What identify trusts, tried with logs broken the way real logs break
//! (issue 41's findings, each reproduced on the simulator's x500 log):
//! a non-finite sample, one spectral average, a flipped sign, a NaN
//! parameter, a fast loop with a long delay. Whatever comes out, a
//! trusted axis rests on finite figures and a fit of at least 60 %, and
//! the plant file is one `optimize --plant` reads.

mod common;

use std::sync::OnceLock;

use common::assert_flyable;
use quadtune_identify::{Identification, Refusal, Settings, flight_log, identify};
use quadtune_sim::{Axis, x500_scenario};

/// The x500's system-identification log, all three axes, 10 s each (what
/// `simulate --scenario scenarios/x500.json --ulog x.ulg --excite
/// roll,pitch,yaw` writes).
fn x500_log() -> &'static [u8] {
    static LOG: OnceLock<Vec<u8>> = OnceLock::new();
    LOG.get_or_init(|| {
        flight_log::sysid_log(
            &x500_scenario(),
            &[Axis::Roll, Axis::Pitch, Axis::Yaw],
            10.0,
        )
        .unwrap()
    })
}

fn found(log: &[u8], what: &str) -> Identification {
    identify(log, what, &Settings::default()).unwrap_or_else(|e| panic!("{what}: {e}"))
}

/// Finding 1: one NaN in the roll torque, inside the quarter second a
/// held-out segment's model warms up over, made a NaN fit that was
/// trusted. The sample is now found where the series are read (and said
/// so), no fit runs over it, and roll is fitted as well as without it.
#[test]
fn a_nan_torque_sample_is_cut_out_not_trusted_as_a_perfect_fit() {
    let clean = found(x500_log(), "clean");
    for sample in [2123, 2000, 2200, 2400] {
        let mut log = x500_log().to_vec();
        let at = common::torque_at(&log, sample, 0);
        common::set_f32(&mut log, at, f32::NAN);
        let what = format!("NaN at torque sample {sample}");
        let got = found(&log, &what);
        assert_flyable(&got, &what);
        let roll = &got.plant.axes.roll;
        assert!(roll.trusted, "{what}: {roll:?}");
        assert!(
            got.warnings
                .iter()
                .any(|w| w.contains("vehicle_torque_setpoint.xyz[0]") && w.contains("1 non-finite")),
            "{what}: {:?}",
            got.warnings
        );
        let e0 = clean.plant.axes.roll.effectiveness_rad_s2.unwrap();
        let e = roll.effectiveness_rad_s2.unwrap();
        assert!((e / e0 - 1.0).abs() < 0.05, "{what}: E {e} vs {e0}");
    }
}

/// Finding 2: 1.2 s of yaw doublets logged at 133 Hz made one spectral
/// average, a coherence of 1 by construction, and a trusted yaw 70 % off.
/// Trust now needs data enough for three held-out folds, and the reason
/// says how much more to fly.
#[test]
fn a_short_excitation_is_not_trusted_and_says_how_much_more_to_fly() {
    let s = flight_log::sysid_scenario(&x500_scenario(), &[Axis::Yaw], 1.2, 0.15);
    let log = flight_log::write_log(&s, 0, Some(133.0)).unwrap();
    let got = found(&log, "short yaw");
    assert_flyable(&got, "short yaw");
    let yaw = &got.plant.axes.yaw;
    assert!(!yaw.trusted, "{yaw:?}");
    let why = yaw.reason.as_deref().unwrap();
    assert!(why.contains("s longer"), "{why}");
}

/// Finding 3: the yaw torque logged with its sign flipped gave E < 0,
/// which identify wrote and `optimize --plant` refused. Roll and pitch
/// are trusted as before; yaw is untrusted, its figures in its reason,
/// and the file reads back.
#[test]
fn a_flipped_torque_sign_is_an_untrusted_axis_in_a_file_that_reads_back() {
    let mut log = x500_log().to_vec();
    common::negate_torque(&mut log, 2);
    let got = found(&log, "negated yaw");
    assert_flyable(&got, "negated yaw");
    let a = &got.plant.axes;
    assert!(a.roll.trusted && a.pitch.trusted, "{a:?}");
    assert!(!a.yaw.trusted);
    assert_eq!(a.yaw.effectiveness_rad_s2, None, "{:?}", a.yaw);
    let why = a.yaw.reason.as_deref().unwrap();
    assert!(
        why.contains("E <= 0") && why.contains("effectiveness_rad_s2"),
        "{why}"
    );
}

/// Finding 3: a NaN in a training segment gave roll E = 0 in the file
/// (in the torque; in the rate, too, it is cut out).
#[test]
fn a_nan_sample_in_a_training_segment_leaves_a_file_that_reads_back() {
    let clean = found(x500_log(), "clean");
    let roll = &clean.plant.axes.roll;
    let t0 = roll.windows_s[0][0];
    for (topic, offset_s) in [
        ("vehicle_torque_setpoint", 0.5),
        ("vehicle_torque_setpoint", 1.0),
        ("vehicle_torque_setpoint", 3.0),
        ("vehicle_angular_velocity", 1.0),
    ] {
        let sample = ((t0 + offset_s) * 400.0) as usize;
        let mut log = x500_log().to_vec();
        let at = common::f32_at(&log, topic, sample, 2, 0);
        common::set_f32(&mut log, at, f32::NAN);
        let what = format!("NaN {topic} {offset_s} s into the roll window");
        let got = found(&log, &what);
        assert_flyable(&got, &what);
        assert!(
            got.plant.axes.roll.trusted,
            "{what}: {:?}",
            got.plant.axes.roll
        );
    }
}

/// Finding 3: a NaN IMU_GYRO_CUTOFF wrote `"gyro_cutoff_hz": null`; a
/// NaN parameter is now a refusal that names it.
#[test]
fn a_nan_parameter_is_a_refusal_naming_it() {
    for name in ["IMU_GYRO_CUTOFF", "IMU_DGYRO_CUTOFF", "MC_ROLLRATE_P"] {
        let mut log = x500_log().to_vec();
        assert!(common::set_param(&mut log, name, f32::NAN), "{name}");
        match identify(&log, "nan.ulg", &Settings::default()) {
            Ok(f) => panic!("{name} NaN identified: {:?}", f.plant.filters),
            Err(r) => {
                assert!(matches!(r, Refusal::BadParameter { .. }), "{r}");
                assert!(r.to_string().contains(name), "{r}");
            }
        }
    }
}

/// Finding 4: the delay search stopped at 64 samples whatever the rate,
/// so a 4 kHz loop with 20 ms of delay gave a trusted pitch at T_d 16.0
/// ms exactly. Every whole delay up to the maximum is searched now, and
/// the frequency response's lowest bin sits below 2 Hz at 4 kHz.
#[test]
fn a_fast_loop_with_a_long_delay_is_fitted_to_its_delay_or_untrusted() {
    let mut s = x500_scenario();
    s.simulation.control_hz = 4000.0;
    s.controller.delay_s = 0.020;
    let s = flight_log::sysid_scenario(&s, &[Axis::Pitch], 10.0, 0.15);
    let log = flight_log::write_log(&s, 0, None).unwrap();
    let got = identify(
        &log,
        "4k",
        &Settings {
            axes: vec![Axis::Pitch],
        },
    )
    .unwrap();
    assert_flyable(&got, "4 kHz");
    let pitch = &got.plant.axes.pitch;
    assert!(pitch.trusted, "{pitch:?}");
    // The truth as accuracy.rs takes it: the hover linearisation's tau_m
    // and the delay line's whole periods.
    let truth = s.rate_plants()[1];
    let (d, tau) = (pitch.delay_s.unwrap(), pitch.motor_time_constant_s.unwrap());
    let lag = truth.motor_time_constant_s + 0.020;
    assert!(
        ((tau + d) / lag - 1.0).abs() <= 0.2,
        "tau_m + T_d {} vs {lag}: {pitch:?}",
        tau + d
    );
    assert!((d - 0.020).abs() <= 2.5e-3, "T_d {d} for 20 ms: {pitch:?}");
    let frf = got.axes[0].frf.as_ref().unwrap();
    assert!(frf.hz[0] < 2.0, "lowest bin {} Hz", frf.hz[0]);
}
