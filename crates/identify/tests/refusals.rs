//! The refusals of spec 8 and the reader's limits seen from
//! identification: each refusal names its reason and what to log
//! instead; a log cut short or mangled is identified as far as it goes
//! or refused, never a panic.

use proptest::prelude::*;
use quadtune_identify::{Refusal, Settings, flight_log, identify};
use quadtune_sim::{Axis, x500_scenario};

fn roll_log() -> Vec<u8> {
    flight_log::sysid_log(&x500_scenario(), &[Axis::Roll], 6.0).unwrap()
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
        let _ = identify(&log, "mangled.ulg", &Settings::default());
    }
}
