//! Identification on logs the simulator writes with known plants (spec 8):
//! every axis trusted, with E within 10 %, tau_m + T_d within 20 % and a
//! held-out fit of at least 60 %, and on roll and pitch T_d within one
//! sample. Yaw's bandwidth sits far below the delay's corner, so its log
//! tells tau_m + T_d but not how it splits (the uneven frame's yaw puts
//! 5 ms of its 30 ms motor lag in T_d): its split is not held to a
//! sample. The truth is the simulator's own hover linearisation of the
//! vehicle ([`Scenario::rate_plants`]) and its delay line's whole periods.

use quadtune_identify::{Settings, flight_log, identify};
use quadtune_sim::{Axis, Scenario, x500_scenario};

/// The x500 as shipped: 400 Hz, 4 ms (two periods), 40 Hz gyro filter.
fn x500() -> Scenario {
    x500_scenario()
}

fn check(name: &str, scenario: &Scenario) {
    let log = flight_log::sysid_log(scenario, &[Axis::Roll, Axis::Pitch, Axis::Yaw], 10.0)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let found =
        identify(&log, name, &Settings::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
    let truth = scenario.rate_plants();
    let hz = scenario.simulation.control_hz;
    let delay = scenario.controller.delay_periods(hz) as f64 / hz;
    for (i, axis) in [Axis::Roll, Axis::Pitch, Axis::Yaw].into_iter().enumerate() {
        let got = found.plant.axes.get(axis).unwrap();
        let t = truth[i];
        eprintln!(
            "{name} {axis}: E {:?} vs {:.2}, tau {:?} vs {:.4}, T_d {:?} vs {delay}, fit {:?}, replay {:?}, trusted {} {:?}, windows {:?}",
            got.effectiveness_rad_s2,
            t.effectiveness_rad_s2,
            got.motor_time_constant_s,
            t.motor_time_constant_s,
            got.delay_s,
            got.fit_pct,
            got.replay_fit_pct,
            got.trusted,
            got.reason,
            got.windows_s
        );
        let e = got.effectiveness_rad_s2.unwrap();
        let tau = got.motor_time_constant_s.unwrap();
        let d = got.delay_s.unwrap();
        assert!(got.trusted, "{name} {axis}: {:?}", got.reason);
        assert!(got.fit_pct.unwrap() >= 60.0, "{name} {axis}");
        assert!(
            (e / t.effectiveness_rad_s2 - 1.0).abs() <= 0.10,
            "{name} {axis}: E {e} vs {}",
            t.effectiveness_rad_s2
        );
        let lag = t.motor_time_constant_s + delay;
        assert!(
            ((tau + d) / lag - 1.0).abs() <= 0.20,
            "{name} {axis}: tau + T_d {} vs {lag}",
            tau + d
        );
        assert!(
            axis == Axis::Yaw || (d - delay).abs() <= 1.0 / hz + 1e-12,
            "{name} {axis}: T_d {d} vs {delay}"
        );
    }
}

#[test]
fn the_x500_at_400_hz_is_identified() {
    check("x500", &x500());
}

#[test]
fn a_slow_x500_at_250_hz_is_identified() {
    check("slow-x500", &flight_log::slow_x500());
}

#[test]
fn an_uneven_frame_without_delay_is_identified() {
    check("uneven", &flight_log::uneven_frame());
}
