//! quadtune-identify: a vehicle's rate plants from its flight log (spec 8).
//! [`identify`] reads a PX4 ULog ([`quadtune_ulog`]), finds where each of
//! roll, pitch and yaw is excited in flight ([`windows`]), fits
//! `omega_dot = E m(t - T_d)`, `tau_m m_dot = u - m` with the logged gyro
//! filter modelled ([`model`], [`fit`]), judges the fit on held-out data,
//! replays the log's own rate loop on the fitted plant against the log
//! ([`replay`]), and returns the plant file that `optimize --plant` flies
//! ([`quadtune_sim::PlantFile`]), or a [`Refusal`] that says why not and
//! what to log instead. [`flight_log`] writes the logs a simulated flight
//! would, through the ULog writer: known plants to hold the fit to.
//!
//! ```
//! use quadtune_identify::{flight_log, identify, Settings};
//! use quadtune_sim::Axis;
//!
//! let x500 = quadtune_sim::x500_scenario();
//! let log = flight_log::sysid_log(&x500, &[Axis::Roll], 10.0).unwrap();
//! let found = identify(&log, "sim.ulg", &Settings { axes: vec![Axis::Roll] }).unwrap();
//! let roll = &found.plant.axes.roll;
//! assert!(roll.trusted, "{roll:?}");
//! ```

#![deny(missing_docs)]

pub mod fit;
pub mod flight_log;
pub mod frf;
pub mod model;
pub mod plot;
pub mod replay;
pub mod series;
pub mod windows;

use std::collections::BTreeMap;

use quadtune_sim::{
    Axis, CascadeGains, IdentifiedAxis, LoggedFilters, PlantFile, PlantSource, RateAxes,
};
use quadtune_ulog::Log;
use sha2::{Digest, Sha256};

use crate::fit::AxisFit;
use crate::model::GyroFilter;
use crate::series::{LOG_ADVICE, Series};

/// An axis is trusted when every cross-validation fit's held-out fit is
/// at least this [%] ...
pub const TRUSTED_FIT_PCT: f64 = 60.0;

/// ... its windows last at least this long in all [s], so that each of
/// the three folds holds a stretch of excitation of its own ...
pub const MIN_EXCITED_S: f64 = 5.0;

/// ... and the cross-validation fits, each on two thirds of the data,
/// agree with the reported one: E within this fraction of its E ...
pub const FOLD_E_BAND: f64 = 0.10;

/// ... and tau_m + T_d within this fraction of its tau_m + T_d.
pub const FOLD_LAG_BAND: f64 = 0.20;

/// Why a log cannot be identified: one line, with what to log instead.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Refusal {
    /// Not a ULog, or its definitions cannot be read.
    #[error("not a readable ULog ({0}); give the .ulg file the flight controller wrote")]
    Unreadable(quadtune_ulog::Error),
    /// A topic identification needs is not in the log.
    #[error("the log has no {what}; {LOG_ADVICE}")]
    MissingTopic {
        /// What is missing.
        what: &'static str,
    },
    /// A topic is logged too slowly to see a rate loop.
    #[error(
        "{topic} is logged at {rate_hz:.0} Hz, below the 100 Hz a rate loop needs (PX4's default profile logs it at 50 Hz); {LOG_ADVICE}"
    )]
    SlowTopic {
        /// The topic.
        topic: String,
        /// Its rate [Hz].
        rate_hz: f64,
    },
    /// Timestamps that do not advance.
    #[error(
        "{topic}'s timestamps do not advance (its median period is under 10 us); the log is corrupt: log the flight again"
    )]
    Timestamps {
        /// The topic.
        topic: String,
    },
    /// More samples than identification reads.
    #[error(
        "{topic} has {samples} samples, more than the {} read; cut the log to the flight",
        series::MAX_SAMPLES
    )]
    TooLong {
        /// The topic.
        topic: String,
        /// Its samples.
        samples: usize,
    },
    /// A parameter the plant file records is not a number, or out of
    /// its range.
    #[error("the log's parameter {name} is {value}, {why}; set it and log the flight again")]
    BadParameter {
        /// The parameter.
        name: String,
        /// Its logged value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// What identification found would not make a plant file that
    /// `optimize --plant` reads (a bug, not the log's fault: reported
    /// rather than written).
    #[error("the plant file would be invalid: {0}")]
    Invalid(String),
    /// No axis is excited in flight for long enough.
    #[error(
        "no excited, airborne window of at least {} s on roll, pitch or yaw{detail}; fly rate or attitude doublets (or PX4's system-identification mode) for 10 s or more per axis, with the log at the loop rate",
        windows::MIN_WINDOW_S
    )]
    NoExcitation {
        /// What the log did have, in a phrase.
        detail: String,
    },
}

/// What to identify and how.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The axes to fit (roll, pitch, yaw).
    pub axes: Vec<Axis>,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            axes: vec![Axis::Roll, Axis::Pitch, Axis::Yaw],
        }
    }
}

/// One axis's fit, with what the report draws.
#[derive(Debug, Clone)]
pub struct AxisReport {
    /// The axis.
    pub axis: Axis,
    /// The fit, where there were windows.
    pub fit: Option<AxisFit>,
    /// The replay's rate, per window: (sample, rate).
    pub replay: Vec<Vec<(usize, f64)>>,
    /// The frequency response from the logged torque to the logged rate.
    pub frf: Option<frf::Frf>,
}

/// What [`identify`] found.
#[derive(Debug, Clone)]
pub struct Identification {
    /// The plant file.
    pub plant: PlantFile,
    /// The series it was fitted to.
    pub series: Series,
    /// Each asked axis's fit and traces.
    pub axes: Vec<AxisReport>,
    /// What was read around: a truncated end, corrupt stretches, filter
    /// or gain parameters changed in flight.
    pub warnings: Vec<String>,
}

/// A value the log holds as an f32, as the shortest decimal that is that
/// f32 (0.15, not 0.15000000596).
fn logged_f32(v: f64) -> f64 {
    (v as f32).to_string().parse().unwrap_or(v)
}

/// The PX4 parameters the log's own loop is read from.
fn logged_gains(log: &Log) -> BTreeMap<String, f64> {
    // PARAMS holds the filters' cutoffs too.
    quadtune_px4::PARAMS
        .iter()
        .filter_map(|d| Some((d.name.to_string(), logged_f32(log.param(d.name)?))))
        .collect()
}

/// The normalised thrust that holds the vehicle: the median of PX4's
/// hover-thrust estimator where it logged valid estimates
/// (`hover_thrust_estimate`), else MPC_THR_HOVER; None outside (0, 1).
fn hover_thrust(log: &Log) -> Option<f64> {
    let estimated = log
        .topics_named("hover_thrust_estimate")
        .find(|t| t.has_field("hover_thrust"))
        .and_then(|t| {
            let h = t.field("hover_thrust")?;
            let valid = t.field("valid").unwrap_or_else(|| vec![1.0; h.len()]);
            let mut v: Vec<f64> = h
                .iter()
                .zip(&valid)
                .filter(|(h, ok)| **ok != 0.0 && h.is_finite())
                .map(|(h, _)| *h)
                .collect();
            if v.is_empty() {
                return None;
            }
            let mid = v.len() / 2;
            Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
        });
    estimated
        .or_else(|| log.param("MPC_THR_HOVER"))
        .filter(|h| *h > 0.0 && *h < 1.0)
        .map(logged_f32)
}

/// The log's gains as quadtune's cascade, where it has every one.
fn baseline(gains: &BTreeMap<String, f64>) -> Option<CascadeGains> {
    let rows: Vec<(&str, f64)> = gains.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let file = quadtune_px4::ParamFile::of(&rows);
    let g = quadtune_px4::import(&file, std::path::Path::new("log"), 9.80665).ok()?;
    let mut p = quadtune_sim::Problems::default();
    g.validate("baseline", &mut p);
    p.0.is_empty().then_some(g)
}

/// Identifies the rate plants of the ULog `bytes` (named `file` in the
/// plant file's source).
pub fn identify(bytes: &[u8], file: &str, settings: &Settings) -> Result<Identification, Refusal> {
    let log = Log::read(bytes).map_err(Refusal::Unreadable)?;
    let mut warnings = Vec::new();
    if let Some(t) = &log.truncated {
        warnings.push(format!(
            "the log is cut short at byte {}: {}; read up to there",
            t.offset, t.reason
        ));
    }
    if !log.corrupt.is_empty() {
        warnings.push(format!(
            "{} corrupt stretches skipped, the first at byte {}: {}",
            log.corrupt_total, log.corrupt[0].offset, log.corrupt[0].reason
        ));
    }
    let series = series::read(&log)?;
    warnings.extend(series.non_finite.iter().map(|n| {
        format!(
            "{}: {} non-finite sample{} (the first at {:.3} s); the windows are cut there",
            n.field,
            n.count,
            if n.count == 1 { "" } else { "s" },
            n.first_s
        )
    }));
    let gains = logged_gains(&log);
    check_params(&log, &gains)?;
    let param = |n: &str| log.param(n).unwrap_or(0.0);
    let filters = LoggedFilters {
        gyro_cutoff_hz: param("IMU_GYRO_CUTOFF"),
        dgyro_cutoff_hz: param("IMU_DGYRO_CUTOFF"),
        yaw_torque_cutoff_hz: log.param("MC_YAW_TQ_CUTOFF"),
    };
    for change in &log.changed_params {
        if gains.contains_key(&change.name) {
            warnings.push(format!(
                "{} changed in flight at {:.1} s; the fit and replay use its first value",
                change.name,
                change.timestamp_us as f64 * 1e-6
            ));
        }
    }
    let baseline = baseline(&gains);
    let fs = series.rate_hz;
    let ts = series.ts();
    let mut reports = Vec::new();
    let mut found: [IdentifiedAxis; 3] = std::array::from_fn(|_| IdentifiedAxis {
        effectiveness_rad_s2: None,
        motor_time_constant_s: None,
        delay_s: None,
        fit_pct: None,
        replay_fit_pct: None,
        windows_s: Vec::new(),
        samples: 0,
        trusted: false,
        reason: Some("not asked for".into()),
    });
    let mut any_window = false;
    for &axis in &settings.axes {
        let Some(slot) = Series::slot(axis) else {
            continue;
        };
        let wins = fit::at_most_fit_samples(&windows::windows(&series, slot));
        let gyro = GyroFilter::new(fs, filters.gyro_cutoff_hz);
        let (u, y) = (&series.torque[slot], &series.rate[slot]);
        let out = &mut found[slot];
        out.windows_s = wins
            .iter()
            .map(|&(a, b)| [series.t[a], series.t[b - 1] + ts])
            .collect();
        out.samples = wins.iter().map(|w| w.1 - w.0).sum();
        any_window |= !wins.is_empty();
        let fitted = if wins.is_empty() {
            out.reason = Some(format!(
                "no excited, airborne window of at least {} s",
                windows::MIN_WINDOW_S
            ));
            None
        } else {
            fit::fit_axis(u, y, &wins, fs, gyro)
        };
        let mut replayed = Vec::new();
        let frf = (!wins.is_empty())
            .then(|| frf::estimate(u, y, &wins, fs))
            .flatten();
        if let Some(f) = &fitted {
            out.effectiveness_rad_s2 = Some(f.model.effectiveness);
            out.motor_time_constant_s = Some(f.model.tau_s);
            out.delay_s = Some(f.model.delay as f64 * ts);
            out.fit_pct = f.fit_pct.is_finite().then(|| round(f.fit_pct, 2));
            let excited_s = out.samples as f64 / fs;
            let why = distrust(f, excited_s, ts);
            out.trusted = why.is_none();
            out.reason = why;
            if let (Some(g), Some(sp)) = (&baseline, &series.rate_setpoint) {
                let lp = replay::ReplayLoop {
                    gains: *g.axis(axis),
                    torque_cutoff_hz: match axis {
                        Axis::Yaw => filters.yaw_torque_cutoff_hz.unwrap_or(0.0),
                        _ => 0.0,
                    },
                    gyro_cutoff_hz: filters.gyro_cutoff_hz,
                };
                let (pct, traces) = replay::replay(&f.model, &lp, fs, &sp[slot], y, u, &wins);
                if pct.is_finite() {
                    out.replay_fit_pct = Some(round(pct, 2));
                } else if out.trusted {
                    out.trusted = false;
                    out.reason = Some(
                        "the replay's fit could not be computed (a non-finite sample reached it)"
                            .into(),
                    );
                }
                replayed = traces;
            } else if out.trusted {
                // The replay is part of the evidence, and `optimize --plant`
                // flies the log's gains as its baseline: without them
                // there is neither.
                out.trusted = false;
                out.reason = Some(
                    if baseline.is_none() {
                        "the log does not hold every rate and attitude gain as a valid cascade, so its own loop cannot be replayed on the fit (nor flown as the baseline)"
                    } else {
                        "the log has no rate setpoint (vehicle_rates_setpoint), so its own loop cannot be replayed on the fit"
                    }
                    .into(),
                );
            }
        } else if !wins.is_empty() {
            out.reason = Some("the windows are too short to hold data out".into());
        }
        reports.push(AxisReport {
            axis,
            fit: fitted,
            replay: replayed,
            frf,
        });
    }
    if !any_window {
        let flying = series.airborne.iter().filter(|&&a| a).count();
        let detail = if flying == 0 {
            ": the log says the vehicle never left the ground".to_string()
        } else {
            format!(
                " ({:.1} s airborne of {:.1} s logged)",
                flying as f64 / fs,
                series.t.len() as f64 / fs
            )
        };
        return Err(Refusal::NoExcitation { detail });
    }
    let [roll, pitch, yaw] = found;
    let mut plant = PlantFile {
        schema: quadtune_sim::PLANT_SCHEMA.to_string(),
        source: PlantSource {
            file: file.to_string(),
            sha256: hex(&Sha256::digest(bytes)),
            sys_name: log.info_str("sys_name").unwrap_or("").to_string(),
            ver_hw: log.info_str("ver_hw").unwrap_or("").to_string(),
        },
        rate_hz: round(fs, 3),
        filters,
        hover_thrust: hover_thrust(&log),
        logged_gains: gains,
        baseline_gains: baseline,
        axes: RateAxes { roll, pitch, yaw },
    };
    sanitise(&mut plant)?;
    Ok(Identification {
        plant,
        series,
        axes: reports,
        warnings,
    })
}

/// Why the fit `f` of an axis with `excited_s` of windows is not to be
/// trusted, or None where it is: every figure it rests on finite, E > 0,
/// enough data for three folds, every fold's held-out fit at least
/// [`TRUSTED_FIT_PCT`], tau_m and T_d inside their ranges, and the three
/// cross-validation fits agreeing ([`FOLD_E_BAND`], [`FOLD_LAG_BAND`]).
fn distrust(f: &AxisFit, excited_s: f64, ts: f64) -> Option<String> {
    let lag = |m: &model::RateModel| m.tau_s + m.delay as f64 * ts;
    let mut figures = vec![
        ("E", f.model.effectiveness),
        ("tau_m", f.model.tau_s),
        ("the held-out fit", f.fit_pct),
    ];
    for k in &f.folds {
        figures.push(("a cross-validation fit", k.fit_pct));
        figures.push(("a cross-validation E", k.model.effectiveness));
    }
    if let Some((name, _)) = figures.iter().find(|(_, v)| !v.is_finite()) {
        return Some(format!(
            "{name} could not be computed (a non-finite sample reached it)"
        ));
    }
    if f.model.effectiveness <= 0.0 {
        return Some("the torque does not drive the rate (E <= 0)".into());
    }
    if excited_s < MIN_EXCITED_S {
        return Some(format!(
            "the windows hold {excited_s:.1} s of excitation, short of the {MIN_EXCITED_S} s three held-out folds need: excite the axis {:.1} s longer",
            MIN_EXCITED_S - excited_s
        ));
    }
    if let Some(worst) = f
        .folds
        .iter()
        .min_by(|a, b| a.fit_pct.total_cmp(&b.fit_pct))
        && worst.fit_pct < TRUSTED_FIT_PCT
    {
        return Some(format!(
            "the held-out fit of fold {} is {:.1} %, below {TRUSTED_FIT_PCT} %",
            worst.held_out, worst.fit_pct
        ));
    }
    if f.tau_at_bound {
        return Some(format!(
            "tau_m came out at an end of its range [{}, {}] s",
            fit::TAU_RANGE_S.0,
            fit::TAU_RANGE_S.1
        ));
    }
    if f.delay_at_bound {
        return Some(format!(
            "T_d came out at the longest delay searched, {:.1} ms",
            f.max_delay as f64 * ts * 1e3
        ));
    }
    let (e, l) = (f.model.effectiveness, lag(&f.model));
    for k in &f.folds {
        let (de, dl) = (k.model.effectiveness / e - 1.0, lag(&k.model) / l - 1.0);
        if de.abs() > FOLD_E_BAND || dl.abs() > FOLD_LAG_BAND {
            return Some(format!(
                "the fit is not determined by the data: holding out fold {} gives E {:+.0} % and tau_m + T_d {:+.0} % off the reported fit (at most {:.0} % and {:.0} %); excite the axis longer or harder",
                k.held_out,
                100.0 * de,
                100.0 * dl,
                100.0 * FOLD_E_BAND,
                100.0 * FOLD_LAG_BAND
            ));
        }
    }
    None
}

/// The parameters the plant file records, each a number in its range, or
/// the refusal that names the first that is not.
fn check_params(log: &Log, gains: &BTreeMap<String, f64>) -> Result<(), Refusal> {
    let bad = |name: &str, value: f64, why| Refusal::BadParameter {
        name: name.to_string(),
        value,
        why,
    };
    for name in ["IMU_GYRO_CUTOFF", "IMU_DGYRO_CUTOFF", "MC_YAW_TQ_CUTOFF"] {
        if let Some(v) = log.param(name)
            && !(v.is_finite() && v >= 0.0)
        {
            return Err(bad(name, v, "a cutoff must be a number >= 0 Hz"));
        }
    }
    if let Some((name, v)) = gains.iter().find(|(_, v)| !v.is_finite()) {
        return Err(bad(name, *v, "a gain must be a number"));
    }
    Ok(())
}

/// Makes `plant` a file that `optimize --plant` reads: an axis whose
/// figures fall outside the plant file's ranges (an E <= 0 of a sign
/// flipped in the log, say) is recorded as untrusted with the figures in
/// its reason, not as a plant; anything else the file's own validation
/// finds is refused.
fn sanitise(plant: &mut PlantFile) -> Result<(), Refusal> {
    let problems = plant.problems();
    for axis in [Axis::Roll, Axis::Pitch, Axis::Yaw] {
        let prefix = format!("axes.{axis}.");
        let bad: Vec<String> = problems
            .0
            .iter()
            .filter_map(|p| {
                let field = p.path.strip_prefix(&prefix)?;
                Some(format!("{field} {}", p.reason))
            })
            .collect();
        if bad.is_empty() {
            continue;
        }
        let a = match axis {
            Axis::Roll => &mut plant.axes.roll,
            Axis::Pitch => &mut plant.axes.pitch,
            _ => &mut plant.axes.yaw,
        };
        let why = a.reason.take();
        a.reason = Some(format!(
            "{}the fit is no plant: {}",
            why.map_or(String::new(), |w| format!("{w}; ")),
            bad.join("; ")
        ));
        a.trusted = false;
        a.effectiveness_rad_s2 = None;
        a.motor_time_constant_s = None;
        a.delay_s = None;
        a.fit_pct = a.fit_pct.filter(|f| f.is_finite() && *f <= 100.0);
        a.replay_fit_pct = a.replay_fit_pct.filter(|f| f.is_finite() && *f <= 100.0);
    }
    // What is left is not an axis's: refused.
    match plant.problems().0.first() {
        None => Ok(()),
        Some(p) => Err(Refusal::Invalid(format!("{}: {}", p.path, p.reason))),
    }
}

fn round(x: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (x * f).round() / f
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
