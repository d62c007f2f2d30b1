//! The refusals of spec 8 and the reader's limits seen from
//! identification: each refusal names its reason and what to log
//! instead; a log cut short or mangled is identified as far as it goes
//! or refused, never a panic.

mod common;

use std::sync::OnceLock;

use proptest::prelude::*;
use quadtune_identify::{Refusal, Settings, flight_log, identify};
use quadtune_sim::{Axis, x500_scenario};

fn roll_log() -> Vec<u8> {
    static LOG: OnceLock<Vec<u8>> = OnceLock::new();
    LOG.get_or_init(|| flight_log::sysid_log(&x500_scenario(), &[Axis::Roll], 6.0).unwrap())
        .clone()
}

/// How a real log breaks.
#[derive(Debug, Clone)]
enum Mutation {
    /// A rate or torque sample's field set to a value (NaN, +-inf, huge).
    Sample {
        torque: bool,
        at: f64,
        axis: usize,
        value: f32,
    },
    /// A torque axis logged with its sign flipped.
    Flip { axis: usize },
    /// Data messages dropped and others written twice (fractions of the
    /// message list).
    Messages { drop: Vec<f64>, twice: Vec<f64> },
    /// The file cut at a fraction of its length.
    Cut { at: f64 },
    /// A float parameter set to a value.
    Param { name: &'static str, value: f32 },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let value = prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(1e30f32),
        -10.0f32..10.0,
    ];
    prop_oneof![
        (any::<bool>(), 0.0f64..1.0, 0usize..3, value.clone()).prop_map(
            |(torque, at, axis, value)| Mutation::Sample {
                torque,
                at,
                axis,
                value
            }
        ),
        (0usize..3).prop_map(|axis| Mutation::Flip { axis }),
        (
            proptest::collection::vec(0.0f64..1.0, 0..200),
            proptest::collection::vec(0.0f64..1.0, 0..200)
        )
            .prop_map(|(drop, twice)| Mutation::Messages { drop, twice }),
        (0.0f64..1.0).prop_map(|at| Mutation::Cut { at }),
        (
            prop_oneof![
                Just("IMU_GYRO_CUTOFF"),
                Just("IMU_DGYRO_CUTOFF"),
                Just("MC_ROLLRATE_P"),
                Just("MC_ROLLRATE_K"),
                Just("MPC_THR_HOVER"),
            ],
            value
        )
            .prop_map(|(name, value)| Mutation::Param { name, value }),
    ]
}

fn apply(log: &mut Vec<u8>, m: &Mutation) {
    match m {
        Mutation::Sample {
            torque,
            at,
            axis,
            value,
        } => {
            let topic = if *torque {
                "vehicle_torque_setpoint"
            } else {
                "vehicle_angular_velocity"
            };
            let n = common::data_messages(log)
                .iter()
                .filter(|d| d.topic == topic)
                .count();
            if n == 0 {
                return; // cut before the topic's first sample
            }
            let k = ((n as f64 * at) as usize).min(n - 1);
            let off = common::f32_at(log, topic, k, 2, *axis);
            common::set_f32(log, off, *value);
        }
        Mutation::Flip { axis } => common::negate_torque(log, *axis),
        Mutation::Messages { drop, twice } => {
            let n = common::data_messages(log).len();
            if n == 0 {
                return;
            }
            let pick = |v: &[f64]| -> Vec<usize> {
                v.iter()
                    .map(|f| ((n as f64 * f) as usize).min(n - 1))
                    .collect()
            };
            *log = common::rewrite(log, &pick(drop), &pick(twice));
        }
        Mutation::Cut { at } => log.truncate(((log.len() as f64 * at) as usize).max(1)),
        Mutation::Param { name, value } => {
            // MPC_THR_HOVER is not in every log: only where it is.
            let _ = common::set_param(log, name, *value);
        }
    }
}

fn refusal(bytes: &[u8]) -> Refusal {
    match identify(bytes, "test.ulg", &Settings::default()) {
        Ok(found) => panic!("identified: {:?}", found.plant.axes),
        Err(r) => r,
    }
}

#[test]
fn a_log_at_pxs_default_50_hz_is_refused_with_what_to_log() {
    let s = flight_log::sysid_scenario(&x500_scenario(), &[Axis::Roll], 6.0, 0.15);
    let log = flight_log::write_log(&s, 0, Some(50.0)).unwrap();
    let r = refusal(&log);
    assert!(
        matches!(r, Refusal::SlowTopic { rate_hz, .. } if (rate_hz - 50.0).abs() < 0.5),
        "{r}"
    );
    let text = r.to_string();
    assert!(
        text.contains("50 Hz") && text.contains("SDLOG_PROFILE"),
        "{text}"
    );
}

#[test]
fn a_hover_without_excitation_is_refused() {
    let mut s = flight_log::sysid_scenario(&x500_scenario(), &[Axis::Roll], 6.0, 0.15);
    s.cases[0].excitation = None;
    let log = flight_log::write_log(&s, 0, None).unwrap();
    let r = refusal(&log);
    assert!(matches!(r, Refusal::NoExcitation { .. }), "{r}");
    assert!(r.to_string().contains("doublets"), "{r}");
}

#[test]
fn pyulogs_bench_log_is_refused() {
    let bytes = std::fs::read("../../tests/data/ulog/sample.ulg").unwrap();
    // Logged by the default profile: actuator_controls_0 at 50 Hz.
    let r = refusal(&bytes);
    assert!(
        matches!(&r, Refusal::SlowTopic { topic, rate_hz } if topic == "actuator_controls_0" && (rate_hz - 50.0).abs() < 1.0),
        "{r}"
    );
}

#[test]
fn junk_is_not_a_ulog() {
    for junk in [
        &b""[..],
        b"ULog",
        b"not a log at all, just text",
        &[0u8; 4096][..],
    ] {
        assert!(matches!(refusal(junk), Refusal::Unreadable(_)));
    }
}

#[test]
fn a_log_without_the_torque_says_which_topic_is_missing() {
    let mut w = quadtune_ulog::Writer::new(0);
    w.format(
        "vehicle_angular_velocity",
        "uint64_t timestamp;float[3] xyz;uint8_t[4] _padding0",
    )
    .unwrap();
    let id = w.add_topic("vehicle_angular_velocity", 0).unwrap();
    for k in 0..1000 {
        w.data(id, &[f64::from(k) * 2500.0, 0.0, 0.0, 0.0]).unwrap();
    }
    let r = refusal(&w.finish());
    assert!(r.to_string().contains("vehicle_torque_setpoint"), "{r}");
    // Issue 41, finding 5: it read "the log has no the torque setpoint".
    let text = r.to_string();
    assert!(
        text.starts_with("the log has no torque setpoint (vehicle_torque_setpoint"),
        "{text}"
    );
    let text = refusal(&quadtune_ulog::Writer::new(0).finish()).to_string();
    assert!(text.starts_with("the log has no body rate ("), "{text}");
}

#[test]
fn timestamps_that_do_not_advance_are_refused_not_divided_by() {
    let mut w = quadtune_ulog::Writer::new(0);
    w.format(
        "vehicle_angular_velocity",
        "uint64_t timestamp;float[3] xyz;uint8_t[4] _padding0",
    )
    .unwrap();
    w.format(
        "vehicle_torque_setpoint",
        "uint64_t timestamp;float[3] xyz;uint8_t[4] _padding0",
    )
    .unwrap();
    let rate = w.add_topic("vehicle_angular_velocity", 0).unwrap();
    let torque = w.add_topic("vehicle_torque_setpoint", 0).unwrap();
    for _ in 0..1000 {
        w.data(rate, &[5000.0, 0.1, 0.0, 0.0]).unwrap();
        w.data(torque, &[5000.0, 0.1, 0.0, 0.0]).unwrap();
    }
    let r = refusal(&w.finish());
    assert!(matches!(r, Refusal::Timestamps { .. }), "{r}");
}

#[test]
fn a_log_cut_short_identifies_what_it_holds() {
    let log = roll_log();
    // Cut in the middle of the doublets: the window that is left is used.
    let cut = &log[..log.len() * 3 / 4];
    let found = identify(cut, "cut.ulg", &Settings::default()).unwrap();
    assert!(
        found.warnings.iter().any(|w| w.contains("cut short")),
        "{:?}",
        found.warnings
    );
    assert!(found.plant.axes.roll.trusted, "{:?}", found.plant.axes.roll);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    /// A real log (the simulator's) cut anywhere, with bytes flipped: a
    /// plant or a refusal, never a panic.
    #[test]
    fn a_mangled_log_is_identified_or_refused(
        cut in 0.0f64..1.0,
        flips in proptest::collection::vec((0.0f64..1.0, any::<u8>()), 0..16),
    ) {
        let mut log = roll_log();
        let len = (log.len() as f64 * cut) as usize;
        log.truncate(len.max(1));
        let n = log.len();
        for (at, byte) in flips {
            log[((n as f64 * at) as usize).min(n - 1)] ^= byte;
        }
        if let Ok(found) = identify(&log, "mangled.ulg", &Settings::default()) {
            common::assert_flyable(&found, "mangled");
        }
    }

    /// The simulator's log broken as real logs break (non-finite and wild
    /// samples, a flipped sign, dropped and duplicated messages, a cut
    /// file, a NaN or wild parameter), one to three ways at once: either
    /// a refusal of one line, or a plant whose trusted axes rest on
    /// finite figures and a fit of at least 60 %, in a file that
    /// `optimize --plant` reads.
    #[test]
    fn a_broken_log_is_refused_or_makes_a_plant_that_flies(
        mutations in proptest::collection::vec(mutation(), 1..4),
    ) {
        let mut log = roll_log();
        for m in &mutations {
            apply(&mut log, m);
        }
        match identify(&log, "broken.ulg", &Settings::default()) {
            Ok(found) => common::assert_flyable(&found, &format!("{mutations:?}")),
            Err(r) => {
                let text = r.to_string();
                prop_assert!(!text.is_empty() && !text.contains('\n'), "{text:?}");
            }
        }
    }
}
