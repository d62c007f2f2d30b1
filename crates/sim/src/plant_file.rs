//! The rate plant a flight log identifies (spec 8): per rate axis
//! `omega_dot = E m(t - T_d)`, `tau_m m_dot = u - m`, with `u` the
//! normalised torque setpoint, as `quadtune identify` writes it
//! ([`PlantFile`], schema `quadtune.plant/1`), and how a scenario flies it
//! ([`Scenario::with_plant`]): the trusted axes' E, tau_m and T_d and the
//! log's loop rate and filters in place of what the vehicle's parameters
//! derive, and the log's own gains as the baseline.
//!
//! The simulator keeps its rigid body and its four motors, so the plant is
//! flown by changing what sets each of those numbers: the mass the log's
//! hover thrust holds (it sets the hover speed, and with it E), an axis's inertia
//! sets its E (E is the torque of one unit of normalised torque over the
//! inertia, the torque coming from the suite's rotors and allocation), the
//! motors' time constants set tau_m and the controller's delay sets T_d.
//! The four motors are shared, so tau_m is one number for all axes (the
//! mean of the trusted roll and pitch fits, else yaw's), and the delay is
//! one pipeline (the median of the trusted axes').

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{Axis, CascadeGains, HoverModel, Mixer, Problems, Scenario, Structure};

/// The plant file's `schema`.
pub const PLANT_SCHEMA: &str = "quadtune.plant/1";

/// Most windows an axis names.
pub const MAX_WINDOWS: usize = 1000;

/// Most logged gains a plant file carries.
pub const MAX_LOGGED_GAINS: usize = 1000;

/// What `quadtune identify` found in a log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantFile {
    /// Always [`PLANT_SCHEMA`].
    pub schema: String,
    /// The log it came from.
    pub source: PlantSource,
    /// The rate loop's rate in the log [Hz] (of the logged rate topic).
    pub rate_hz: f64,
    /// The filters the log's parameters name.
    pub filters: LoggedFilters,
    /// The normalised collective thrust that holds the vehicle in hover
    /// (PX4's MPC_THR_HOVER as the log holds it), where it does.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hover_thrust: Option<f64>,
    /// The log's own rate and attitude gains, by PX4 parameter name.
    pub logged_gains: BTreeMap<String, f64>,
    /// `logged_gains` as the cascade quadtune flies (PX4's import of them),
    /// where the log holds every gain PX4's export writes: the baseline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_gains: Option<CascadeGains>,
    /// The identified axes.
    pub axes: RateAxes,
}

/// Where a plant came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantSource {
    /// The log's file name.
    pub file: String,
    /// SHA-256 of its bytes, hex.
    pub sha256: String,
    /// The log's `sys_name` (empty where it has none).
    pub sys_name: String,
    /// The log's `ver_hw` (empty where it has none).
    pub ver_hw: String,
}

/// The filters of the logged rate loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LoggedFilters {
    /// IMU_GYRO_CUTOFF [Hz] (0: none): the logged rate has passed it.
    pub gyro_cutoff_hz: f64,
    /// IMU_DGYRO_CUTOFF [Hz] (0: none): the rate loops' D path.
    pub dgyro_cutoff_hz: f64,
    /// MC_YAW_TQ_CUTOFF [Hz] (0: none), where the log names it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yaw_torque_cutoff_hz: Option<f64>,
}

/// The three rate axes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RateAxes {
    /// Roll.
    pub roll: IdentifiedAxis,
    /// Pitch.
    pub pitch: IdentifiedAxis,
    /// Yaw.
    pub yaw: IdentifiedAxis,
}

impl RateAxes {
    /// The axis `axis` (roll, pitch or yaw; None for altitude).
    pub fn get(&self, axis: Axis) -> Option<&IdentifiedAxis> {
        match axis {
            Axis::Roll => Some(&self.roll),
            Axis::Pitch => Some(&self.pitch),
            Axis::Yaw => Some(&self.yaw),
            Axis::Altitude => None,
        }
    }
}

/// One axis's fit. The numbers are absent where no window was found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IdentifiedAxis {
    /// E [rad/s^2 per unit normalised torque].
    pub effectiveness_rad_s2: Option<f64>,
    /// tau_m [s].
    pub motor_time_constant_s: Option<f64>,
    /// T_d [s], the plant's own, the logged filter's delay modelled apart.
    pub delay_s: Option<f64>,
    /// NRMSE fit [%] of the free-running model on held-out data.
    pub fit_pct: Option<f64>,
    /// NRMSE fit [%] of the model closed by the log's own gains, driven by
    /// the logged rate setpoint, against the logged rate.
    pub replay_fit_pct: Option<f64>,
    /// The excited, airborne windows used, [start, end] in log seconds.
    pub windows_s: Vec<[f64; 2]>,
    /// Samples in the windows.
    pub samples: usize,
    /// `fit_pct >= 60`: the axis is flown with the fit.
    pub trusted: bool,
    /// Why it is not trusted, where it is not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl IdentifiedAxis {
    /// E, tau_m and T_d where the axis is trusted.
    pub fn trusted_fit(&self) -> Option<(f64, f64, f64)> {
        match (
            self.trusted,
            self.effectiveness_rad_s2,
            self.motor_time_constant_s,
            self.delay_s,
        ) {
            (true, Some(e), Some(tau), Some(d)) => Some((e, tau, d)),
            _ => None,
        }
    }
}

impl PlantFile {
    /// Reads and validates a plant file.
    pub fn from_file(path: &Path) -> Result<PlantFile, crate::Error> {
        let text = crate::error::read_text(path)?;
        let plant: PlantFile = crate::error::parse_json(&text, path, PLANT_SCHEMA)?;
        let problems = plant.problems();
        crate::error::validated(plant, path, problems)
    }

    /// Every problem of this file.
    pub fn problems(&self) -> Problems {
        let mut p = Problems::default();
        for (field, s) in [
            ("source.file", &self.source.file),
            ("source.sha256", &self.source.sha256),
            ("source.sys_name", &self.source.sys_name),
            ("source.ver_hw", &self.source.ver_hw),
        ] {
            if s.chars().count() > 1000 {
                p.push(field, "must be at most 1000 characters");
            }
        }
        p.within("rate_hz", self.rate_hz, 1.0, crate::MAX_CONTROL_HZ);
        p.non_negative("filters.gyro_cutoff_hz", self.filters.gyro_cutoff_hz);
        p.non_negative("filters.dgyro_cutoff_hz", self.filters.dgyro_cutoff_hz);
        if let Some(c) = self.filters.yaw_torque_cutoff_hz {
            p.non_negative("filters.yaw_torque_cutoff_hz", c);
        }
        if let Some(h) = self.hover_thrust
            && p.finite("hover_thrust", h)
            && !(h > 0.0 && h < 1.0)
        {
            p.push("hover_thrust", format!("must be in (0, 1), got {h}"));
        }
        if self.logged_gains.len() > MAX_LOGGED_GAINS {
            p.push(
                "logged_gains",
                format!(
                    "at most {MAX_LOGGED_GAINS} gains, got {}",
                    self.logged_gains.len()
                ),
            );
        }
        for (name, v) in self.logged_gains.iter().take(MAX_LOGGED_GAINS) {
            if name.len() > 16 {
                p.push(
                    format!("logged_gains.{}", name.chars().take(40).collect::<String>()),
                    "a PX4 parameter name has at most 16 characters",
                );
            }
            p.finite(&format!("logged_gains.{name}"), *v);
        }
        if let Some(g) = &self.baseline_gains {
            g.validate("baseline_gains", &mut p);
        }
        for axis in [Axis::Roll, Axis::Pitch, Axis::Yaw] {
            let a = self.axes.get(axis).expect("a rate axis");
            let at = |f: &str| format!("axes.{axis}.{f}");
            if let Some(e) = a.effectiveness_rad_s2 {
                p.within(&at("effectiveness_rad_s2"), e, 1e-3, 1e6);
            }
            if let Some(t) = a.motor_time_constant_s {
                p.within(&at("motor_time_constant_s"), t, 1e-4, 2.0);
            }
            if let Some(d) = a.delay_s {
                p.within(&at("delay_s"), d, 0.0, crate::MAX_DELAY_S);
            }
            for (f, v) in [("fit_pct", a.fit_pct), ("replay_fit_pct", a.replay_fit_pct)] {
                if let Some(v) = v
                    && p.finite(&at(f), v)
                    && v > 100.0
                {
                    p.push(at(f), format!("a fit is at most 100 %, got {v}"));
                }
            }
            if a.windows_s.len() > MAX_WINDOWS {
                p.push(at("windows_s"), format!("at most {MAX_WINDOWS} windows"));
            }
            for (j, w) in a.windows_s.iter().take(MAX_WINDOWS).enumerate() {
                if !(w[0].is_finite() && w[1].is_finite() && w[0] < w[1]) {
                    p.push(
                        format!("{}[{j}]", at("windows_s")),
                        "must be [start, end] with start < end",
                    );
                }
            }
            if a.trusted && a.trusted_fit().is_none() {
                p.push(
                    at("trusted"),
                    "a trusted axis needs effectiveness_rad_s2, motor_time_constant_s and delay_s",
                );
            }
            if let Some(r) = &a.reason
                && r.chars().count() > 1000
            {
                p.push(at("reason"), "must be at most 1000 characters");
            }
        }
        p
    }
}

/// The rate plant a scenario's vehicle presents to its cascade, per rate
/// axis, linearised at hover: `omega_dot = E m`, `tau_m m_dot = u - m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RatePlant {
    /// E [rad/s^2 per unit normalised torque].
    pub effectiveness_rad_s2: f64,
    /// tau_m [s]: the motors' lag as the linearisation sees it (the mean
    /// of the spin-up and spin-down rates where they differ).
    pub motor_time_constant_s: f64,
}

impl Scenario {
    /// The mass whose hover the cascade's mixer holds at the normalised
    /// collective `thrust` (PX4's MPC_THR_HOVER): by bisection, the hover
    /// command growing with the mass. Only PX4's allocation maps a
    /// normalised thrust to the rotors; a thrust no mass in [0.01, 1000]
    /// times this vehicle's hovers at is an error.
    pub fn mass_hovering_at(&self, thrust: f64) -> Result<f64, String> {
        let command = |m: f64| {
            let mut v = self.vehicle;
            v.mass_kg = m;
            let mixer = Mixer::of(&v, &self.controller, Structure::Cascade);
            mixer.is_normalised().then(|| mixer.hover_command())
        };
        let m0 = self.vehicle.mass_kg;
        let (mut lo, mut hi) = (0.01 * m0, 1000.0 * m0);
        match (command(lo), command(hi)) {
            (Some(a), Some(b)) if a <= thrust && thrust <= b => {}
            (Some(_), Some(_)) => {
                return Err(format!(
                    "no mass of this vehicle's rotors hovers at a normalised thrust of {thrust}"
                ));
            }
            _ => {
                return Err(
                    "a hover thrust is flown through PX4's allocation (controller.allocation)"
                        .to_string(),
                );
            }
        }
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if command(mid).unwrap_or(f64::NAN) < thrust {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }

    /// The rate plants of roll, pitch and yaw, from the hover linearisation
    /// through the cascade's mixer: s^2 P(s) = E / (tau_m s + 1), read at
    /// 1e-3 and 1 rad/s (the gyroscopic terms off or small, the axes are
    /// apart).
    pub fn rate_plants(&self) -> [RatePlant; 3] {
        let v = &self.vehicle;
        let mixer = Mixer::of(v, &self.controller, Structure::Cascade);
        let scale = self.controller.output_scale(&mixer, v);
        let model = HoverModel::through(v, v, &mixer);
        let (low, mid) = (1e-3, 1.0);
        let (p_low, p_mid) = (model.plant_response(low), model.plant_response(mid));
        [Axis::Roll, Axis::Pitch, Axis::Yaw].map(|axis| {
            let i = axis.index();
            let e = -low * low * p_low[i].re * scale[i];
            let q = -mid * mid * p_mid[i] * scale[i];
            // q = E / (1 + j w tau): tau = -Im(q) / (w Re(q)).
            RatePlant {
                effectiveness_rad_s2: e,
                motor_time_constant_s: -q.im / (mid * q.re),
            }
        })
    }

    /// This scenario flying the identified `plant`: each trusted axis's
    /// inertia scaled so that its E is the fit's (after the mass is set so
    /// that the vehicle hovers at the log's `hover_thrust`), the motors' time
    /// constants scaled so that tau_m is the trusted fits' (roll and pitch,
    /// else yaw), the controller's delay the trusted fits' median T_d, the
    /// loop at the log's rate with its gyro, D-path and yaw-torque filters,
    /// and the log's own gains (`baseline_gains`) as the cascade's seed and
    /// baseline. An axis that is not trusted keeps the vehicle's own.
    /// `origin` names the plant file in the problems.
    pub fn with_plant(&self, plant: &PlantFile) -> Result<Scenario, Problems> {
        let mut p = plant.problems();
        let trusted: Vec<(Axis, (f64, f64, f64))> = [Axis::Roll, Axis::Pitch, Axis::Yaw]
            .into_iter()
            .filter_map(|a| Some((a, plant.axes.get(a)?.trusted_fit()?)))
            .collect();
        if trusted.is_empty() {
            p.push("axes", "no axis is trusted: there is nothing to fly");
        }
        if self.controller.structure != Structure::Cascade {
            p.push(
                "plant",
                "an identified plant is flown by the cascade (controller.structure \"cascade\")",
            );
        }
        if !p.0.is_empty() {
            return Err(p);
        }
        let mut s = self.clone();
        // The mass first: it sets the hover speed, and with it E.
        if let Some(h) = plant.hover_thrust {
            s.vehicle.mass_kg = s.mass_hovering_at(h).map_err(|why| {
                let mut q = Problems::default();
                q.push("hover_thrust", why);
                q
            })?;
        }
        s.simulation.control_hz = plant.rate_hz;
        s.controller.gyro_cutoff_hz = plant.filters.gyro_cutoff_hz;
        if let Some(c) = plant.filters.yaw_torque_cutoff_hz {
            s.controller.yaw_torque_cutoff_hz = c;
        }
        let mut delays: Vec<f64> = trusted.iter().map(|t| t.1.2).collect();
        delays.sort_by(f64::total_cmp);
        s.controller.delay_s = delays[delays.len() / 2];
        let tilt: Vec<f64> = trusted
            .iter()
            .filter(|t| t.0 != Axis::Yaw)
            .map(|t| t.1.1)
            .collect();
        let taus = if tilt.is_empty() {
            trusted.iter().map(|t| t.1.1).collect()
        } else {
            tilt
        };
        let tau = taus.iter().sum::<f64>() / taus.len() as f64;
        let now = s.rate_plants();
        s.vehicle
            .scale_motor_time(tau / now[0].motor_time_constant_s);
        for (axis, (e, _, _)) in &trusted {
            let ratio = now[axis.index()].effectiveness_rad_s2 / e;
            match axis {
                Axis::Roll => s.vehicle.ix_kg_m2 *= ratio,
                Axis::Pitch => s.vehicle.iy_kg_m2 *= ratio,
                _ => s.vehicle.iz_kg_m2 *= ratio,
            }
        }
        if let Some(g) = plant.baseline_gains {
            s.cascade_gains = Some(g);
        } else {
            let mut q = Problems::default();
            q.push(
                "baseline_gains",
                "the log does not hold every rate and attitude gain, so there is no baseline to fly",
            );
            return Err(q);
        }
        s.plant = None;
        s.description = format!(
            "{} Flying the plant identified from {} (sha256 {}).",
            s.description, plant.source.file, plant.source.sha256
        );
        let problems = s.problems();
        if problems.0.is_empty() {
            Ok(s)
        } else {
            Err(problems)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(e: f64, tau: f64, delay: f64, trusted: bool) -> IdentifiedAxis {
        IdentifiedAxis {
            effectiveness_rad_s2: Some(e),
            motor_time_constant_s: Some(tau),
            delay_s: Some(delay),
            fit_pct: Some(if trusted { 90.0 } else { 40.0 }),
            replay_fit_pct: None,
            windows_s: vec![[1.0, 11.0]],
            samples: 4000,
            trusted,
            reason: (!trusted).then(|| "a test's".to_string()),
        }
    }

    fn plant(scenario: &Scenario, hover_thrust: Option<f64>) -> PlantFile {
        let crate::ControlGains::Cascade(g) = scenario.baseline() else {
            panic!("a cascade suite");
        };
        let mut logged = g;
        logged.roll.p = 0.2;
        PlantFile {
            schema: PLANT_SCHEMA.into(),
            source: PlantSource {
                file: "test.ulg".into(),
                sha256: String::new(),
                sys_name: "PX4".into(),
                ver_hw: String::new(),
            },
            rate_hz: 250.0,
            filters: LoggedFilters {
                gyro_cutoff_hz: 30.0,
                dgyro_cutoff_hz: 20.0,
                yaw_torque_cutoff_hz: Some(3.0),
            },
            hover_thrust,
            logged_gains: BTreeMap::new(),
            baseline_gains: Some(logged),
            axes: RateAxes {
                roll: axis(200.0, 0.03, 0.008, true),
                pitch: axis(300.0, 0.034, 0.012, true),
                yaw: axis(40.0, 0.05, 0.02, false),
            },
        }
    }

    /// The scenario flown with a plant presents the plant's E and tau_m
    /// to its loops (its own linearisation, read back), the trusted
    /// delay, the log's rate, filters and gains, and keeps the vehicle's
    /// own yaw where yaw is not trusted.
    #[test]
    fn a_scenario_flying_a_plant_presents_its_rate_plants() {
        let x500 = crate::x500_scenario();
        let flown = x500.with_plant(&plant(&x500, None)).unwrap();
        let p = flown.rate_plants();
        assert!(
            (p[0].effectiveness_rad_s2 / 200.0 - 1.0).abs() < 1e-6,
            "{p:?}"
        );
        assert!(
            (p[1].effectiveness_rad_s2 / 300.0 - 1.0).abs() < 1e-6,
            "{p:?}"
        );
        assert!(
            (p[0].motor_time_constant_s / 0.032 - 1.0).abs() < 1e-6,
            "{p:?}"
        );
        assert_eq!(flown.vehicle.iz_kg_m2, x500.vehicle.iz_kg_m2);
        // The median of two delays is the upper; 12 ms is 3 periods at 250 Hz.
        assert_eq!(flown.controller.delay_s, 0.012);
        assert_eq!(flown.simulation.control_hz, 250.0);
        assert_eq!(flown.controller.gyro_cutoff_hz, 30.0);
        assert_eq!(flown.controller.yaw_torque_cutoff_hz, 3.0);
        let crate::ControlGains::Cascade(g) = flown.baseline() else {
            panic!("a cascade");
        };
        assert_eq!(g.roll.p, 0.2);
        assert_eq!(flown.vehicle.mass_kg, x500.vehicle.mass_kg);
    }

    /// The mass that hovers at a vehicle's own hover command is its mass;
    /// a plant's hover thrust sets the mass before E is matched.
    #[test]
    fn the_hover_thrust_gives_the_mass() {
        let x500 = crate::x500_scenario();
        let own = x500.controller.hover_thrust(&x500.vehicle);
        let m = x500.mass_hovering_at(own).unwrap();
        assert!((m - 2.0).abs() < 1e-9, "{m}");
        let mut heavy = x500.clone();
        heavy.vehicle.mass_kg = 2.4;
        let h = heavy.controller.hover_thrust(&heavy.vehicle);
        let flown = x500.with_plant(&plant(&x500, Some(h))).unwrap();
        assert!((flown.vehicle.mass_kg - 2.4).abs() < 1e-9);
        let p = flown.rate_plants();
        assert!(
            (p[0].effectiveness_rad_s2 / 200.0 - 1.0).abs() < 1e-6,
            "{p:?}"
        );
        assert!(x500.mass_hovering_at(1.5).is_err());
    }

    #[test]
    fn a_plant_with_no_trusted_axis_or_a_bad_number_is_refused_by_field() {
        let x500 = crate::x500_scenario();
        let mut p = plant(&x500, None);
        p.axes.roll.trusted = false;
        p.axes.pitch.trusted = false;
        let err = x500.with_plant(&p).unwrap_err().to_string();
        assert!(err.contains("axes: no axis is trusted"), "{err}");
        let mut p = plant(&x500, Some(1.2));
        p.axes.pitch.effectiveness_rad_s2 = Some(-1.0);
        let err = x500.with_plant(&p).unwrap_err().to_string();
        assert!(err.contains("hover_thrust: must be in (0, 1)"), "{err}");
        assert!(err.contains("axes.pitch.effectiveness_rad_s2"), "{err}");
    }
}
