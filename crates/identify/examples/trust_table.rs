//! How often identify trusts a wrong plant or refuses a right one, measured
//! on simulated logs whose plants are known (issue 41, finding 2b).
//!
//! Flies a grid of system-identification flights ([`flight_log::SysidFlight`],
//! roll, pitch and yaw in turn): five vehicles (the x500; `slow` and
//! `uneven` as in `tests/accuracy.rs`, a heavier frame with motors twice
//! as slow and 8 ms, and inertias apart with 30 ms motors and no delay;
//! the x500 behind 20 ms; a lighter frame with faster motors and 12 ms),
//! the three excitation kinds at their default sizes (attitude doublets of
//! 0.15 rad, PX4 autotune's rate steps and a 1-20 Hz log sweep on the rate
//! setpoint, both 0.7 rad/s), loop rates 250, 400 and 1000 Hz, gyro noise
//! none, the x500's (with two seeds) and twice it, and 2, 4, 6, 10 and 20 s
//! of excitation per axis: 900 logs. It runs [`identify`] on each log
//! and compares each axis with the truth, the simulator's own hover
//! linearisation ([`Scenario::rate_plants`]) and its delay line's whole
//! periods, as `tests/accuracy.rs` does.
//!
//! A fit is *good* when E is within 10 % and tau_m + T_d within 20 % of the
//! truth, *bad* when E is off by more than 20 % or tau_m + T_d by more than
//! 40 %; a *false refusal* is a good fit left untrusted, a *false trust* a
//! bad one trusted.
//!
//! ```text
//! cargo run --release -p quadtune-identify --example trust_table [-- OPTIONS]
//!   --quick        a small grid (two vehicles, 4 and 10 s, one seed)
//!   --summary      print only the summary tables, not every row
//!   --csv FILE     also write every row as CSV
//!   --json FILE    also write every row and the summary as JSON
//!   --only TEXT    only the cases whose name holds TEXT ("x500 chirp 400 Hz")
//! ```
//!
//! Progress goes to stderr, the tables (markdown) to stdout.

use std::io::Write;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use quadtune_identify::flight_log::{self, SysidFlight};
use quadtune_identify::{Settings, identify};
use quadtune_sim::{Axis, ExcitationKind, Scenario, x500_scenario};
use rayon::prelude::*;

/// A vehicle of the grid: its name and scenario (its loop rate and gyro
/// noise are the grid's).
fn vehicles(quick: bool) -> Vec<(&'static str, Scenario)> {
    let x500 = x500_scenario();
    // accuracy.rs's slow x500 and uneven frame (their rate and noise
    // are the grid's).
    let slow = flight_log::slow_x500();
    let uneven = flight_log::uneven_frame();
    // The x500 behind 20 ms of delay (a slow ESC protocol and a filter).
    let mut delayed = x500.clone();
    delayed.controller.delay_s = 0.020;
    // A lighter frame with faster motors and 12 ms.
    let mut light = x500.clone();
    light.controller.delay_s = 0.012;
    light.vehicle.ix_kg_m2 *= 0.8;
    light.vehicle.iy_kg_m2 *= 0.8;
    light.vehicle.iz_kg_m2 *= 0.8;
    light.vehicle.scale_motor_time(0.8);
    let all = vec![
        ("x500", x500),
        ("slow", slow),
        ("uneven", uneven),
        ("delay20", delayed),
        ("light", light),
    ];
    if quick {
        all.into_iter().take(2).collect()
    } else {
        all
    }
}

/// One log of the grid.
#[derive(Debug, Clone)]
struct Case {
    vehicle: &'static str,
    scenario: Scenario,
    kind: ExcitationKind,
    rate_hz: f64,
    /// Gyro noise density [rad/s/sqrt(Hz)].
    noise: f64,
    axis_s: f64,
    seed: u64,
}

impl Case {
    fn name(&self) -> String {
        format!(
            "{} {} {} Hz noise {} {} s seed {}",
            self.vehicle, self.kind, self.rate_hz, self.noise, self.axis_s, self.seed
        )
    }
}

/// The seconds of excitation per axis.
fn lengths(quick: bool) -> &'static [f64] {
    if quick {
        &[4.0, 10.0]
    } else {
        &[2.0, 4.0, 6.0, 10.0, 20.0]
    }
}

fn grid(quick: bool) -> Vec<Case> {
    let x500_noise = x500_scenario().sensors.gyro_noise_rad_s_sqrt_hz;
    let seeds: &[u64] = if quick { &[0] } else { &[0, 1] };
    let mut cases = Vec::new();
    for (vehicle, base) in vehicles(quick) {
        for kind in ExcitationKind::ALL {
            for rate_hz in [250.0, 400.0, 1000.0] {
                for noise in [0.0, x500_noise, 2.0 * x500_noise] {
                    for &axis_s in lengths(quick) {
                        // Without noise every seed flies the same log; a
                        // second seed is flown at the x500's noise.
                        let seeds = if noise == x500_noise {
                            seeds
                        } else {
                            &seeds[..1]
                        };
                        for &seed in seeds {
                            let mut scenario = base.clone();
                            scenario.simulation.control_hz = rate_hz;
                            scenario.sensors.gyro_noise_rad_s_sqrt_hz = noise;
                            cases.push(Case {
                                vehicle,
                                scenario,
                                kind,
                                rate_hz,
                                noise,
                                axis_s,
                                seed,
                            });
                        }
                    }
                }
            }
        }
    }
    cases
}

/// What identify made of one axis of one log.
#[derive(Debug, Clone)]
struct Row {
    case: String,
    kind: ExcitationKind,
    rate_hz: f64,
    axis_s: f64,
    axis: Axis,
    /// E's error [%] (None: not fitted, or the log refused).
    e_err_pct: Option<f64>,
    /// tau_m + T_d's error [%].
    lag_err_pct: Option<f64>,
    trusted: bool,
    reason: String,
    /// Whether the flight itself failed (no log to identify).
    flight_failed: bool,
    /// How long identify took on the log [ms].
    identify_ms: f64,
}

impl Row {
    fn good(&self) -> bool {
        matches!((self.e_err_pct, self.lag_err_pct), (Some(e), Some(l)) if e.abs() <= 10.0 && l.abs() <= 20.0)
    }

    fn bad(&self) -> bool {
        matches!((self.e_err_pct, self.lag_err_pct), (Some(e), Some(l)) if e.abs() > 20.0 || l.abs() > 40.0)
    }
}

const AXES: [Axis; 3] = [Axis::Roll, Axis::Pitch, Axis::Yaw];

/// Time spent flying and identifying, over every thread [us].
static FLYING_US: AtomicUsize = AtomicUsize::new(0);
static IDENTIFYING_US: AtomicUsize = AtomicUsize::new(0);

fn run(case: &Case) -> Vec<Row> {
    let name = case.name();
    let mut flight = SysidFlight::new(&AXES, case.kind);
    flight.axis_s = case.axis_s;
    flight.seed = case.seed;
    let row = |axis, e, lag, trusted, reason: String, failed, identify_ms| Row {
        case: name.clone(),
        kind: case.kind,
        rate_hz: case.rate_hz,
        axis_s: case.axis_s,
        axis,
        e_err_pct: e,
        lag_err_pct: lag,
        trusted,
        reason,
        flight_failed: failed,
        identify_ms,
    };
    let clock = Instant::now();
    let flown = flight_log::sysid_flight_log(&case.scenario, &flight);
    FLYING_US.fetch_add(clock.elapsed().as_micros() as usize, Ordering::Relaxed);
    let log = match flown {
        Ok(log) => log,
        Err(e) => {
            return AXES
                .iter()
                .map(|&a| row(a, None, None, false, format!("flight: {e}"), true, 0.0))
                .collect();
        }
    };
    let clock = Instant::now();
    let identified = identify(&log, "sim.ulg", &Settings::default());
    IDENTIFYING_US.fetch_add(clock.elapsed().as_micros() as usize, Ordering::Relaxed);
    let identify_ms = clock.elapsed().as_secs_f64() * 1e3;
    let found = match identified {
        Ok(found) => found,
        Err(refusal) => {
            return AXES
                .iter()
                .map(|&a| {
                    row(
                        a,
                        None,
                        None,
                        false,
                        format!("refused: {refusal}"),
                        false,
                        identify_ms,
                    )
                })
                .collect();
        }
    };
    let truth = case.scenario.rate_plants();
    let hz = case.scenario.simulation.control_hz;
    let delay = case.scenario.controller.delay_periods(hz) as f64 / hz;
    AXES.iter()
        .enumerate()
        .map(|(i, &axis)| {
            let t = truth[i];
            let Some(got) = found.plant.axes.get(axis) else {
                return row(
                    axis,
                    None,
                    None,
                    false,
                    "no axis".into(),
                    false,
                    identify_ms,
                );
            };
            let e = got
                .effectiveness_rad_s2
                .map(|e| 100.0 * (e / t.effectiveness_rad_s2 - 1.0));
            let lag = match (got.motor_time_constant_s, got.delay_s) {
                (Some(tau), Some(d)) => {
                    Some(100.0 * ((tau + d) / (t.motor_time_constant_s + delay) - 1.0))
                }
                _ => None,
            };
            let reason = got.reason.clone().unwrap_or_default();
            row(axis, e, lag, got.trusted, reason, false, identify_ms)
        })
        .collect()
}

/// The counts of one group of rows.
#[derive(Debug, Default, Clone, serde::Serialize)]
struct Counts {
    rows: usize,
    good: usize,
    bad: usize,
    trusted: usize,
    false_refusals: usize,
    false_trusts: usize,
    /// Rows with no figures (the log refused, or the axis not fitted).
    unfitted: usize,
    flights_failed: usize,
}

impl Counts {
    fn add(&mut self, r: &Row) {
        if r.flight_failed {
            self.flights_failed += 1;
            return;
        }
        self.rows += 1;
        self.good += usize::from(r.good());
        self.bad += usize::from(r.bad());
        self.trusted += usize::from(r.trusted);
        self.false_refusals += usize::from(r.good() && !r.trusted);
        self.false_trusts += usize::from(r.bad() && r.trusted);
        let unfitted = r.e_err_pct.is_none() || r.lag_err_pct.is_none();
        self.unfitted += usize::from(unfitted);
    }

    fn markdown_row(&self, group: &str) -> String {
        let pct = |n: usize, of: usize| {
            if of == 0 {
                "-".to_string()
            } else {
                format!("{n} ({:.0} %)", 100.0 * n as f64 / of as f64)
            }
        };
        format!(
            "| {group} | {} | {} | {} | {} | {} | {} | {} | {} |",
            self.rows,
            self.good,
            self.bad,
            self.trusted,
            pct(self.false_refusals, self.good),
            pct(self.false_trusts, self.bad),
            self.unfitted,
            self.flights_failed
        )
    }
}

fn fmt_pct(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:+.1}"))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |name: &str| args.iter().any(|a| a == name);
    let value = |name: &str| {
        args.iter().position(|a| a == name).map(|i| {
            args.get(i + 1)
                .cloned()
                .expect("a file name after the flag")
        })
    };
    for a in &args {
        if a.starts_with("--")
            && !["--quick", "--summary", "--csv", "--json", "--only"].contains(&a.as_str())
        {
            eprintln!("trust_table: unknown flag {a}; see the example's doc comment");
            std::process::exit(2);
        }
    }
    let quick = flag("--quick");
    let mut cases = grid(quick);
    if let Some(only) = value("--only") {
        cases.retain(|c| c.name().contains(&only));
    }
    let started = Instant::now();
    let done = AtomicUsize::new(0);
    let total = cases.len();
    eprintln!(
        "trust_table: {total} logs on {} threads",
        rayon::current_num_threads()
    );
    let rows: Vec<Row> = cases
        .par_iter()
        .flat_map_iter(|case| {
            let rows = run(case);
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            if n.is_multiple_of(25) || n == total {
                eprintln!(
                    "trust_table: {n}/{total} logs, {:.0} s",
                    started.elapsed().as_secs_f64()
                );
            }
            rows
        })
        .collect();

    let mut out = std::io::stdout().lock();
    if !flag("--summary") {
        writeln!(
            out,
            "| case | axis | E err % | tau_m+T_d err % | trusted | reason |"
        )
        .unwrap();
        writeln!(out, "|---|---|---|---|---|---|").unwrap();
        for r in &rows {
            writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} |",
                r.case,
                r.axis,
                fmt_pct(r.e_err_pct),
                fmt_pct(r.lag_err_pct),
                if r.trusted { "yes" } else { "no" },
                r.reason.replace('|', "/")
            )
            .unwrap();
        }
        writeln!(out).unwrap();
    }

    // Summaries: roll and pitch (the issue's bar), yaw apart; by kind and by
    // loop rate.
    let mut groups: Vec<(String, Counts)> = Vec::new();
    let mut count = |name: String, keep: &dyn Fn(&Row) -> bool| {
        let mut c = Counts::default();
        rows.iter().filter(|r| keep(r)).for_each(|r| c.add(r));
        groups.push((name, c));
    };
    let rp = |r: &Row| r.axis != Axis::Yaw;
    count("roll+pitch, all".into(), &rp);
    for kind in ExcitationKind::ALL {
        count(format!("roll+pitch, {kind}"), &move |r| {
            rp(r) && r.kind == kind
        });
    }
    for hz in [250.0, 400.0, 1000.0] {
        count(format!("roll+pitch, {hz} Hz"), &move |r| {
            rp(r) && r.rate_hz == hz
        });
    }
    for &s in lengths(quick) {
        count(format!("roll+pitch, {s} s per axis"), &move |r| {
            rp(r) && r.axis_s == s
        });
    }
    count("yaw, all".into(), &|r| r.axis == Axis::Yaw);
    for kind in ExcitationKind::ALL {
        count(format!("yaw, {kind}"), &move |r| {
            r.axis == Axis::Yaw && r.kind == kind
        });
    }
    for &s in lengths(quick) {
        count(format!("yaw, {s} s per axis"), &move |r| {
            r.axis == Axis::Yaw && r.axis_s == s
        });
    }
    writeln!(
        out,
        "Good: |E err| <= 10 % and |tau_m+T_d err| <= 20 %; bad: |E err| > 20 % or \
         |tau_m+T_d err| > 40 %. False refusals are of the good fits, false trusts of the bad.\n"
    )
    .unwrap();
    writeln!(
        out,
        "| group | rows | good | bad | trusted | false refusals | false trusts | unfitted | flights failed |"
    )
    .unwrap();
    writeln!(out, "|---|---|---|---|---|---|---|---|---|").unwrap();
    for (name, c) in &groups {
        writeln!(out, "{}", c.markdown_row(name)).unwrap();
    }
    let trusted_unfitted = rows
        .iter()
        .filter(|r| r.trusted && (r.e_err_pct.is_none() || r.lag_err_pct.is_none()))
        .count();
    if trusted_unfitted > 0 {
        writeln!(out, "\n{trusted_unfitted} trusted axes have no figures.").unwrap();
    }
    eprintln!(
        "trust_table: {total} logs in {:.0} s ({:.0} s flying, {:.0} s identifying, over every thread)",
        started.elapsed().as_secs_f64(),
        FLYING_US.load(Ordering::Relaxed) as f64 * 1e-6,
        IDENTIFYING_US.load(Ordering::Relaxed) as f64 * 1e-6,
    );

    if let Some(path) = value("--csv") {
        let mut text = String::from(
            "case,kind,rate_hz,axis,e_err_pct,lag_err_pct,trusted,good,bad,identify_ms,reason\n",
        );
        for r in &rows {
            let num = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
            text += &format!(
                "{},{},{},{},{},{},{},{},{},{:.0},\"{}\"\n",
                r.case,
                r.kind,
                r.rate_hz,
                r.axis,
                num(r.e_err_pct),
                num(r.lag_err_pct),
                r.trusted,
                r.good(),
                r.bad(),
                r.identify_ms,
                r.reason.replace('"', "'")
            );
        }
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{path}: {e}"));
    }
    if let Some(path) = value("--json") {
        let rows: Vec<_> = rows
            .iter()
            .map(|r| {
                serde_json::json!({
                    "case": r.case, "kind": r.kind.name(), "rate_hz": r.rate_hz,
                    "axis": r.axis.name(), "e_err_pct": r.e_err_pct,
                    "lag_err_pct": r.lag_err_pct, "trusted": r.trusted,
                    "good": r.good(), "bad": r.bad(), "reason": r.reason,
                    "flight_failed": r.flight_failed, "identify_ms": r.identify_ms,
                })
            })
            .collect();
        let summary: serde_json::Map<String, serde_json::Value> = groups
            .iter()
            .map(|(n, c)| (n.clone(), serde_json::to_value(c).unwrap()))
            .collect();
        let doc = serde_json::json!({"rows": rows, "summary": summary});
        std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap())
            .unwrap_or_else(|e| panic!("{path}: {e}"));
    }
}
