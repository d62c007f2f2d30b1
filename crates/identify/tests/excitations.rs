//! The simulated identification flights' excitations do what they claim:
//! doublets write the logs they wrote before (byte for byte), PX4
//! autotune's rate steps reach the logged rate setpoint with their
//! amplitude and PX4's switching pattern, the chirp sweeps its band, and
//! bad excitation fields are refused by name.

use quadtune_identify::flight_log::{self, SysidFlight};
use quadtune_sim::{Axis, Excitation, ExcitationKind, Scenario, x500_scenario};
use sha2::{Digest, Sha256};

fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The rate setpoint of `field` (roll, pitch or yaw) and its times [s]
/// from the log's first sample.
fn rate_setpoint(log: &[u8], field: &str) -> (Vec<f64>, Vec<f64>) {
    let log = quadtune_ulog::Log::read(log).unwrap();
    let topic = log.topic("vehicle_rates_setpoint", 0).unwrap();
    let t0 = topic.timestamps()[0];
    let t = topic
        .timestamps()
        .iter()
        .map(|&us| (us - t0) as f64 * 1e-6)
        .collect();
    (t, topic.field(field).unwrap())
}

#[test]
fn doublets_write_the_logs_they_wrote_before_the_other_kinds_existed() {
    // Hashes of the logs written at db458ad, before excitation kinds.
    let x500 = x500_scenario();
    let all = flight_log::sysid_log(&x500, &[Axis::Roll, Axis::Pitch, Axis::Yaw], 4.0).unwrap();
    assert_eq!(
        sha256(&all),
        "3d314a7775929b4b8aa144b5886756d8ccbdd86a38cb08de1f2fc50336575fd4"
    );
    let mut s = flight_log::sysid_scenario(&x500, &[Axis::Yaw], 3.0, 0.1);
    s.simulation.control_hz = 1000.0;
    let yaw = flight_log::write_log(&s, 0, Some(250.0)).unwrap();
    assert_eq!(
        sha256(&yaw),
        "770b8e7d2e0c698b1b110badfa74b772a7ebff3d84731c994968134a1901cf91"
    );
    // The same flight through SysidFlight, seed 0, is the same log.
    let mut flight = SysidFlight::new(
        &[Axis::Roll, Axis::Pitch, Axis::Yaw],
        ExcitationKind::Doublets,
    );
    flight.axis_s = 4.0;
    assert_eq!(flight_log::sysid_flight_log(&x500, &flight).unwrap(), all);
}

#[test]
fn a_doublet_excitation_reads_and_writes_as_before() {
    let old = r#"{"axes":["roll"],"start_s":2.0,"axis_s":4.0,"amplitude_rad":0.15}"#;
    let e: Excitation = serde_json::from_str(old).unwrap();
    assert_eq!(e.kind, ExcitationKind::Doublets);
    assert_eq!(serde_json::to_string(&e).unwrap(), old);
}

/// PX4's step signal switches level after 6, then 10, 9, ..., 2, then
/// 6, 5, 4, 3, 2 ticks of 0.1 s, jumping by at least 1 at each switch
/// (the step less its low-pass) and decaying between.
#[test]
fn rate_steps_switch_as_px4_autotune_switches() {
    let tick = Excitation::RATE_STEP_TICK_S;
    let at = |n: usize| Excitation::rate_step((n as f64 + 0.5) * tick);
    let mut switches = Vec::new();
    for n in 1..130 {
        let jump = at(n) - at(n - 1);
        if jump.abs() >= 1.0 - 1e-12 {
            switches.push(n);
        } else {
            assert!(jump.abs() < 0.5, "tick {n}: {jump}");
        }
    }
    let mut expected = Vec::new();
    let mut n = 0;
    for len in [6, 10, 9, 8, 7, 6, 5, 4, 3, 2]
        .into_iter()
        .chain([6, 5, 4, 3, 2].into_iter().cycle().take(25))
    {
        n += len;
        if n < 130 {
            expected.push(n);
        }
    }
    assert_eq!(switches, expected);
    // The first tick is the whole step; then the low-pass (alpha 1/3)
    // takes it away: 1 - (1 - (2/3)^n).
    assert_eq!(at(0), 1.0);
    for k in 1..6 {
        let want = (2.0f64 / 3.0).powi(k as i32);
        assert!(
            (at(k) - want).abs() < 1e-12,
            "tick {k}: {} vs {want}",
            at(k)
        );
    }
    // Constant within a tick.
    assert_eq!(Excitation::rate_step(0.01), Excitation::rate_step(0.099));
}

#[test]
fn a_rate_steps_flight_logs_its_steps_on_the_rate_setpoint() {
    let mut x500 = x500_scenario();
    x500.simulation.control_hz = 1000.0;
    let mut flight = SysidFlight::new(&[Axis::Roll, Axis::Pitch], ExcitationKind::RateSteps);
    flight.amplitude = 0.5;
    flight.axis_s = 4.0;
    let log = flight_log::sysid_flight_log(&x500, &flight).unwrap();
    for (field, start) in [("roll", 2.0), ("pitch", 6.0)] {
        let (t, sp) = rate_setpoint(&log, field);
        let k = t.iter().position(|&t| t >= start - 1e-9).unwrap();
        let jump = sp[k] - sp[k - 1];
        assert!((jump - 0.5).abs() < 0.01, "{field}: jump {jump}");
        // Each later switch is a jump of the amplitude or more, 0.6 s on.
        let k6 = t.iter().position(|&t| t >= start + 0.6 - 1e-9).unwrap();
        let jump = sp[k6] - sp[k6 - 1];
        assert!(jump < -0.5 && jump > -0.56, "{field}: second jump {jump}");
    }
    // Yaw is not excited: its setpoint stays near the hover's 0.
    let (_, yaw) = rate_setpoint(&log, "yaw");
    assert!(yaw.iter().all(|r| r.abs() < 0.05));
}

/// The chirp's instantaneous frequency, from the zero crossings of the
/// signal, rises as f0 (f1 / f0)^(s / T) from f0 to f1.
#[test]
fn the_chirp_sweeps_its_band_logarithmically() {
    let (f0, f1, duration) = (1.0, 20.0, 10.0);
    let dt = 1e-5;
    let mut crossings = Vec::new();
    let mut last = Excitation::chirp(f0, f1, duration, dt);
    let mut s = 2.0 * dt;
    while s < duration {
        let v = Excitation::chirp(f0, f1, duration, s);
        if (v > 0.0) != (last > 0.0) {
            crossings.push(s);
        }
        last = v;
        s += dt;
    }
    // Between crossings lies half a period, centred on their midpoint.
    let local = |k: usize| {
        let (a, b) = (crossings[k], crossings[k + 1]);
        ((a + b) / 2.0, 0.5 / (b - a))
    };
    let expected = |s: f64| f0 * (f1 / f0).powf(s / duration);
    for k in [
        0,
        crossings.len() / 3,
        crossings.len() / 2,
        crossings.len() - 2,
    ] {
        let (s, f) = local(k);
        let want = expected(s);
        assert!((f / want - 1.0).abs() < 0.05, "at {s} s: {f} Hz vs {want}");
    }
    assert!(local(0).1 < 1.3 && local(crossings.len() - 2).1 > 18.0);
    // Cycles in all: f0 T (r - 1) / ln r.
    let cycles = f0 * duration * (f1 / f0 - 1.0) / (f1 / f0).ln();
    assert!((crossings.len() as f64 / 2.0 - cycles).abs() < 1.0);
}

#[test]
fn a_chirp_flight_logs_its_sweep_on_the_rate_setpoint() {
    let mut x500 = x500_scenario();
    x500.simulation.control_hz = 1000.0;
    let mut flight = SysidFlight::new(&[Axis::Pitch], ExcitationKind::Chirp);
    flight.axis_s = 6.0;
    flight.chirp_hz = Some([2.0, 30.0]);
    let log = flight_log::sysid_flight_log(&x500, &flight).unwrap();
    let (t, sp) = rate_setpoint(&log, "pitch");
    // The logged setpoint is the sweep plus the attitude loop's reply,
    // which is far smaller above a few hertz: in the sweep's last second
    // (about 20 to 30 Hz) it follows the sweep to within 15 % of 0.7 rad/s.
    let e = flight.excitation();
    let (mut err, mut n) = (0.0f64, 0);
    for (&t, &v) in t.iter().zip(&sp) {
        if (7.0..8.0).contains(&t) {
            err = err.max((v - e.rate_offset(Axis::Pitch, t)).abs());
            n += 1;
        }
    }
    assert!(n > 900 && err < 0.15 * 0.7, "{err} over {n} samples");
}

#[test]
fn the_seed_chooses_the_gyro_noise() {
    let x500 = x500_scenario();
    let mut flight = SysidFlight::new(&[Axis::Roll], ExcitationKind::RateSteps);
    flight.axis_s = 1.0;
    let a = flight_log::sysid_flight_log(&x500, &flight).unwrap();
    assert_eq!(a, flight_log::sysid_flight_log(&x500, &flight).unwrap());
    flight.seed = 7;
    assert_ne!(a, flight_log::sysid_flight_log(&x500, &flight).unwrap());
    let mut quiet = x500.clone();
    quiet.sensors.gyro_noise_rad_s_sqrt_hz = 0.0;
    let b = flight_log::sysid_flight_log(&quiet, &flight).unwrap();
    flight.seed = 0;
    assert_eq!(b, flight_log::sysid_flight_log(&quiet, &flight).unwrap());
}

/// Scenario JSON of the x500 (or `base`) with `excitation` on a case of
/// its own; the problems' text, or None when it reads.
fn read_with(base: &str, excitation: serde_json::Value) -> Option<String> {
    let mut v: serde_json::Value = serde_json::from_str(base).unwrap();
    v["cases"] = serde_json::json!([{
        "name": "sysid", "duration_s": 10.0, "excitation": excitation
    }]);
    Scenario::from_json(&v.to_string(), std::path::Path::new("s.json"))
        .err()
        .map(|e| e.to_string())
}

#[test]
fn bad_excitation_fields_are_refused_by_name() {
    let x500 = quadtune_sim::X500_SCENARIO_JSON;
    let base = |kind: &str| serde_json::json!({"axes": ["roll"], "start_s": 1.0, "axis_s": 4.0, "kind": kind});
    let with = |kind: &str, f: &dyn Fn(&mut serde_json::Value)| {
        let mut e = base(kind);
        f(&mut e);
        e
    };
    let ok = [
        with("rate_steps", &|e| e["amplitude_rad_s"] = 0.7.into()),
        with("chirp", &|e| e["amplitude_rad_s"] = 6.0.into()),
        with("chirp", &|e| {
            e["amplitude_rad_s"] = 1.0.into();
            e["chirp_hz"] = serde_json::json!([0.5, 200.0]);
        }),
        with("doublets", &|e| e["amplitude_rad"] = 0.1.into()),
    ];
    for e in ok {
        assert_eq!(read_with(x500, e.clone()), None, "{e}");
    }
    let refused: [(serde_json::Value, &str); 9] = [
        (
            base("rate_steps"),
            "cases[0].excitation.amplitude_rad_s: rate_steps needs it",
        ),
        (
            base("doublets"),
            "cases[0].excitation.amplitude_rad: doublets needs it",
        ),
        (
            with("rate_steps", &|e| e["amplitude_rad_s"] = 0.0.into()),
            "cases[0].excitation.amplitude_rad_s: must be in (0, 6] rad/s, got 0",
        ),
        (
            with("chirp", &|e| e["amplitude_rad_s"] = 6.5.into()),
            "cases[0].excitation.amplitude_rad_s: must be in (0, 6] rad/s, got 6.5",
        ),
        (
            with("rate_steps", &|e| {
                e["amplitude_rad_s"] = 0.7.into();
                e["amplitude_rad"] = 0.1.into();
            }),
            "cases[0].excitation.amplitude_rad: rate_steps takes amplitude_rad_s, not amplitude_rad",
        ),
        (
            with("doublets", &|e| {
                e["amplitude_rad"] = 0.1.into();
                e["amplitude_rad_s"] = 0.7.into();
            }),
            "cases[0].excitation.amplitude_rad_s: doublets takes amplitude_rad, not amplitude_rad_s",
        ),
        (
            with("chirp", &|e| {
                e["amplitude_rad_s"] = 0.7.into();
                e["chirp_hz"] = serde_json::json!([20.0, 1.0]);
            }),
            "cases[0].excitation.chirp_hz: must be [from, to] with 0 < from < to <= 200 Hz",
        ),
        (
            with("chirp", &|e| {
                e["amplitude_rad_s"] = 0.7.into();
                e["chirp_hz"] = serde_json::json!([1.0, 250.0]);
            }),
            "cases[0].excitation.chirp_hz: must be [from, to] with 0 < from < to <= 200 Hz (half the loop's rate), got [1, 250]",
        ),
        (
            with("rate_steps", &|e| {
                e["amplitude_rad_s"] = 0.7.into();
                e["chirp_hz"] = serde_json::json!([1.0, 20.0]);
            }),
            "cases[0].excitation.chirp_hz: rate_steps sweeps no band",
        ),
    ];
    for (e, message) in refused {
        let got = read_with(x500, e.clone()).unwrap_or_else(|| panic!("accepted {e}"));
        assert!(got.contains(message), "{e}: {got}");
    }
    let sweep = with("sweep", &|e| e["amplitude_rad_s"] = 0.7.into());
    let got = read_with(x500, sweep).unwrap();
    assert!(got.contains("unknown variant `sweep`"), "{got}");

    // The one-loop PID has no rate setpoint to add to.
    let paper = quadtune_sim::PAPER_SCENARIO_JSON;
    let got = read_with(
        paper,
        with("rate_steps", &|e| e["amplitude_rad_s"] = 0.7.into()),
    )
    .unwrap();
    assert!(
        got.contains("cases[0].excitation.kind: rate_steps adds to the cascade's rate setpoint"),
        "{got}"
    );
}
