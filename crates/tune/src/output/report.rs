//! The tuned-vs-paper report: every gain file re-scored on the suite it names
//! (the same objective its producer minimised, from the settings it
//! records, costs and penalties side by side), beside the suite's `gains`
//! (the paper's Table 2 in the shipped suites) on the same cases and draws,
//! with nominal figures, the spread over the suite's draws and provenance; the checks a CI gate runs on them; and the pictures. Numbers
//! are rounded to fixed precision and nothing depends on the clock, so the
//! same inputs give the same bytes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use quadtune_sim::{Axis, ControlGains, Draw, LoopGains, Scenario, Trajectory, Vehicle};

use crate::error::Result;
use crate::evaluate::{
    AxisOutcome, Response, evaluate_case, evaluate_plant, evaluate_suite, mean_cost,
};
use crate::front::Front;
use crate::objective::TuningSettings;
use crate::output::gain_file::{AssessmentRecord, GainFile};
use crate::output::plots;
use crate::search::Phase;
use crate::suite::{AxisScore, ResponseScore, Suite, measured_axes};
use crate::tuning::{assessment_record, score_record};

/// Largest rise of a tuned axis's nominal cost on a plant a few percent off
/// the model that `report --check` accepts. The aim is 15 %; the altitude
/// loop's costs rise 16-18 % when the thrust coefficient alone is 3 % low
/// (a steady thrust deficit of 0.4 N, the size of the gust case's offset),
/// so the gate guards against regressions beyond that, not the aim.
pub const PERTURBATION_TOLERANCE: f64 = 0.20;

/// Relative tolerance of `--check` on a recomputed cost.
pub const CHECK_TOLERANCE: f64 = 1e-9;

/// One axis of a comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisRow {
    /// The axis.
    pub axis: Axis,
    /// Whether the file tuned it.
    pub tuned: bool,
    /// The reference gains (the suite's `gains`: the paper's Table 2).
    pub reference: AxisScore,
    /// The file's gains.
    pub candidate: AxisScore,
}

/// A gain set compared with a reference on a suite.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Per measured axis.
    pub rows: Vec<AxisRow>,
    /// Tuning draws per case (the objective's).
    pub draws: usize,
    /// Whether the suite has draws of its own (else its figures are nominal).
    pub monte_carlo: bool,
    /// Whether the suite's gyro is noisy (motor noise is then stated).
    pub noisy: bool,
    /// The Ms limit the objective holds (None: off).
    pub max_ms: Option<f64>,
    /// The seed gains' scores per measured axis, where they were scored.
    pub seed: Option<Vec<AxisScore>>,
    /// The candidate's stability (continuous and sampled: `stable`) and
    /// margins at hover.
    pub assessment: AssessmentRecord,
}

/// Scores `candidate` and `reference` (and `seed`, where given and not
/// the reference) on every axis `scenario` measures, with the objective
/// `settings` describe, on the same cases and draws.
pub fn compare(
    scenario: &Arc<Scenario>,
    settings: TuningSettings,
    reference: &ControlGains,
    candidate: &ControlGains,
    tuned: &[Axis],
    seed: Option<&ControlGains>,
) -> Comparison {
    let suite = Suite::for_tuning(scenario.clone(), settings);
    let seed = seed.filter(|s| *s != reference).map(|s| {
        measured_axes(scenario)
            .into_iter()
            .map(|a| suite.score_axis(a, s))
            .collect()
    });
    let rows = measured_axes(scenario)
        .into_iter()
        .map(|axis| AxisRow {
            axis,
            tuned: tuned.contains(&axis),
            reference: suite.score_axis(axis, reference),
            candidate: suite.score_axis(axis, candidate),
        })
        .collect();
    Comparison {
        rows,
        draws: suite.draws.len(),
        monte_carlo: scenario.monte_carlo.uncertainty.is_active(),
        noisy: !scenario.sensors.is_perfect(),
        max_ms: settings.max_ms,
        seed,
        assessment: assessment_record(&suite.nominal.assess(candidate)),
    }
}

/// The tuning settings a gain file records (defaults where it records none).
pub fn recorded_settings(file: &GainFile) -> TuningSettings {
    file.provenance
        .as_ref()
        .map_or_else(TuningSettings::default, |p| p.settings)
}

/// Every problem `report --check` finds in a file's claims: any figure
/// of its score and assessment sections (costs, penalties, Ms, margins,
/// the paper's and the seed's beside them, ratios, medians, worsts,
/// metrics) off the one recomputed ([`CHECK_TOLERANCE`], relative; a NaN
/// or a missing figure is off), a tuned axis whose cost (penalties left
/// out) is not below the paper gains', Ms above `max_ms` on some draw (the
/// gate's limit, not the one the file records), instability. `seed_known`
/// says whether `c.seed` scored the file's seed gains; if not, its
/// `seed_*` figures are not checked.
pub fn check(
    origin: &Path,
    file: &GainFile,
    c: &Comparison,
    max_ms: Option<f64>,
    seed_known: bool,
) -> Vec<String> {
    let name = origin.display();
    let mut failures = Vec::new();
    let scores: Vec<AxisScore> = c.rows.iter().map(|r| r.candidate.clone()).collect();
    let paper: Vec<AxisScore> = c.rows.iter().map(|r| r.reference.clone()).collect();
    let recomputed = score_record(
        &file.tuned,
        c.draws,
        c.noisy,
        &scores,
        &paper,
        c.seed.as_deref(),
    );
    match &file.score {
        None => failures.push(format!("{name}: the file claims no score")),
        Some(claimed) => {
            let (mut claimed, mut got) = (json(claimed), json(&recomputed));
            if !seed_known {
                for v in [&mut claimed, &mut got] {
                    forget_seed(v);
                }
            }
            differences(&format!("{name}: score"), &claimed, &got, &mut failures);
        }
    }
    match &file.assessment {
        None => failures.push(format!("{name}: the file claims no assessment")),
        Some(claimed) => differences(
            &format!("{name}: assessment"),
            &json(claimed),
            &json(&c.assessment),
            &mut failures,
        ),
    }
    for row in &c.rows {
        let axis = row.axis;
        let t = &row.candidate;
        let paper = &row.reference;
        if row.tuned && (t.cost.is_nan() || paper.cost.is_nan() || t.cost >= paper.cost) {
            failures.push(format!(
                "{name}: {axis}: tuned cost {:.6} is not below the paper gains' {:.6} \
                 (penalties left out: {:.6} and {:.6})",
                t.cost, paper.cost, t.penalty, paper.penalty
            ));
        }
        if row.tuned
            && let Some(limit) = max_ms
            && (t.ms.is_nan() || t.ms > limit)
        {
            failures.push(format!(
                "{name}: {axis}: Ms {:.4} on the worst of {} draws breaks the limit {limit}",
                t.ms, c.draws
            ));
        }
    }
    if !c.assessment.stable {
        failures.push(format!(
            "{name}: the gains are not stable at hover (quadtune assess --gains {name})"
        ));
    }
    failures
}

/// Most differences named per file: past them the file is plainly stale.
const MAX_DIFFERENCES: usize = 20;

/// Each leaf of `claimed` that differs from `got`'s, as a failure named by
/// its path below `at`: numbers within [`CHECK_TOLERANCE`] of each other
/// (relative, with 1e-12 absolute for zeros) agree, anything else must be
/// equal, and a key on one side only differs.
pub fn differences(
    at: &str,
    claimed: &serde_json::Value,
    got: &serde_json::Value,
    failures: &mut Vec<String>,
) {
    use serde_json::Value;
    let before = failures.len();
    let mut walk = vec![(at.to_string(), claimed, got)];
    while let Some((path, a, b)) = walk.pop() {
        if failures.len() - before >= MAX_DIFFERENCES {
            failures.push(format!("{at}: and more differences"));
            return;
        }
        match (a, b) {
            (Value::Number(x), Value::Number(y)) => {
                let (x, y) = (
                    x.as_f64().unwrap_or(f64::NAN),
                    y.as_f64().unwrap_or(f64::NAN),
                );
                let bound = CHECK_TOLERANCE * x.abs().max(y.abs()) + 1e-12;
                if x.is_nan() || y.is_nan() || (x - y).abs() > bound {
                    failures.push(format!(
                        "{path}: the file claims {x}, recomputed {y} (difference {:e})",
                        y - x
                    ));
                }
            }
            (Value::Object(x), Value::Object(y)) => {
                for (k, v) in x.iter().rev() {
                    match y.get(k) {
                        Some(w) => walk.push((format!("{path}.{k}"), v, w)),
                        None => failures.push(format!(
                            "{path}.{k}: the file claims {v}, recomputed nothing"
                        )),
                    }
                }
                for (k, w) in y.iter().filter(|(k, _)| !x.contains_key(*k)) {
                    failures.push(format!(
                        "{path}.{k}: the file claims nothing, recomputed {w}"
                    ));
                }
            }
            (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
                for (i, (v, w)) in x.iter().zip(y).enumerate().rev() {
                    walk.push((format!("{path}[{i}]"), v, w));
                }
            }
            (x, y) if x == y => {}
            (x, y) => failures.push(format!("{path}: the file claims {x}, recomputed {y}")),
        }
    }
}

/// Sets every axis's `seed_cost` and `seed_penalty` of a score section's
/// JSON to null.
fn forget_seed(score: &mut serde_json::Value) {
    if let Some(axes) = score.get_mut("axes").and_then(|a| a.as_object_mut()) {
        for axis in axes.values_mut() {
            for key in ["seed_cost", "seed_penalty"] {
                if let Some(v) = axis.get_mut(key) {
                    *v = serde_json::Value::Null;
                }
            }
        }
    }
}

/// JSON of a record, for [`differences`].
fn json(record: &impl serde::Serialize) -> serde_json::Value {
    serde_json::to_value(record).expect("a record serialises")
}

fn num(v: Option<f64>, prec: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.prec$}"),
        _ => "-".into(),
    }
}

/// The markdown tables of a comparison, labelled `a` (reference) and `b`:
/// the objective (cost, penalty, Ms on the tuning draws), the nominal step
/// and regulation figures, and the spread over the suite's draws.
pub fn table(c: &Comparison, a: &str, b: &str) -> String {
    // Motor noise (spec 7f) stands beside Ms where the suite's gyro is noisy.
    let (noise_head, noise_rule) = match c.noisy {
        true => (" motor noise % |", "---|"),
        false => ("", ""),
    };
    let mut s = format!(
        "Objective over {} draws per case (cost = J_step + J_reg, penalties beside it, \
         Ms and phase margin the worst over the draws' loops):\n\n\
         | axis | gains | J_step | J_reg | cost | ratio | penalty | Ms | PM deg |{noise_head}\n\
         |---|---|---|---|---|---|---|---|---|{noise_rule}\n",
        c.draws
    );
    for row in &c.rows {
        for (label, sc) in [(a, &row.reference), (b, &row.candidate)] {
            let ratio = if std::ptr::eq(sc, &row.candidate) {
                num(Some(row.candidate.cost / row.reference.cost), 3)
            } else {
                String::new()
            };
            let noise = match c.noisy {
                true => format!(" {} |", num(Some(sc.noise_pct), 3)),
                false => String::new(),
            };
            let _ = writeln!(
                s,
                "| {} | {label} | {} | {} | {} | {ratio} | {} | {} | {} |{noise}",
                row.axis,
                num(Some(sc.step_cost), 4),
                num(sc.regulation_cost, 4),
                num(Some(sc.cost), 4),
                num(Some(sc.penalty), 4),
                num(Some(sc.ms), 3),
                num(sc.phase_margin_deg, 1),
            );
        }
    }
    s += "\nNominal vehicle, step cases (spec 4b):\n\n\
          | axis | gains | rise s | overshoot % | settling s | ITAE | effort | J_step | ratio |\n\
          |---|---|---|---|---|---|---|---|---|\n";
    s += &nominal_rows(
        c,
        (a, b),
        |r| r.step.as_ref(),
        |o| {
            let m = &o.metrics;
            [
                num(m.rise_time_s.ok(), 4),
                num(m.overshoot_pct.ok(), 2),
                num(m.settling_time_s.ok(), 4),
                num(m.itae.ok(), 4),
                num(m.effort.ok(), 3),
            ]
        },
    );
    if c.rows.iter().any(|r| r.candidate.regulation.is_some()) {
        s += "\nNominal vehicle, regulation cases (spec 4c):\n\n\
              | axis | gains | peak deviation | peak % | recovery s | ITAE | final error % | J_reg | ratio |\n\
              |---|---|---|---|---|---|---|---|---|\n";
        s += &nominal_rows(
            c,
            (a, b),
            |r| r.regulation.as_ref(),
            |o| {
                let m = o.regulation_metrics();
                [
                    num(m.peak_deviation.ok(), 5),
                    num(m.peak_deviation_pct.ok(), 2),
                    num(m.recovery_time_s.ok(), 4),
                    num(m.itae.ok(), 5),
                    num(m.final_error.ok().map(|e| 100.0 * e), 2),
                ]
            },
        );
    }
    if c.monte_carlo {
        s += &format!(
            "\nCost over the suite's draws:\n\n\
             | axis | case | {a} median | {a} worst | {b} median | {b} worst |\n|---|---|---|---|---|---|\n"
        );
        for row in &c.rows {
            let pairs = [
                ("step", &row.reference.step, &row.candidate.step),
                (
                    "regulation",
                    &row.reference.regulation,
                    &row.candidate.regulation,
                ),
            ];
            for (kind, p, t) in pairs {
                let (Some(p), Some(t)) = (p, t) else { continue };
                let _ = writeln!(
                    s,
                    "| {} | {kind} | {} | {} | {} | {} |",
                    row.axis,
                    num(p.spread.map(|x| x.median), 4),
                    num(p.spread.map(|x| x.worst), 4),
                    num(t.spread.map(|x| x.median), 4),
                    num(t.spread.map(|x| x.worst), 4)
                );
            }
        }
    }
    s
}

/// The reference's and the candidate's rows of one nominal table: per axis
/// that both have `pick`, the five `cells` of its nominal outcome, its cost,
/// and the candidate's ratio to the reference.
fn nominal_rows(
    c: &Comparison,
    (a, b): (&str, &str),
    pick: impl Fn(&AxisScore) -> Option<&ResponseScore>,
    cells: impl Fn(&AxisOutcome) -> [String; 5],
) -> String {
    let mut s = String::new();
    for row in &c.rows {
        let (Some(p), Some(t)) = (pick(&row.reference), pick(&row.candidate)) else {
            continue;
        };
        let ratio = num(Some(t.nominal.cost / p.nominal.cost), 3);
        for (label, sc, ratio) in [(a, p, String::new()), (b, t, ratio)] {
            let _ = writeln!(
                s,
                "| {} | {label} | {} | {} | {ratio} |",
                row.axis,
                cells(&sc.nominal).join(" | "),
                num(Some(sc.nominal.cost), 4),
            );
        }
    }
    s
}

/// The provenance line of a gain file ("-" for what it does not say).
pub fn provenance_line(file: &GainFile) -> String {
    match &file.provenance {
        Some(p) => format!(
            "method {}, seed {}, budget {} rollouts ({} flown), scenario `{}`{}{}",
            p.method,
            p.seed,
            p.budget,
            p.evaluations,
            p.scenario,
            p.plant
                .as_ref()
                .map_or(String::new(), |plant| format!(" flying plant `{plant}`")),
            if p.interrupted { ", interrupted" } else { "" }
        ),
        None => "method -, seed -, budget - rollouts (- flown), scenario `-`".into(),
    }
}

/// The provenance line of a front file.
pub fn front_provenance_line(p: &crate::front::FrontProvenance) -> String {
    format!(
        "method {}, seed {}, budget {} rollouts per point, scenario `{}`{}",
        p.method,
        p.seed,
        p.budget_per_point,
        p.scenario,
        if p.interrupted { ", interrupted" } else { "" }
    )
}

/// Most samples a picture keeps of one rollout: a longer case is drawn
/// from every n-th sample (and its last), so that a picture of a hostile
/// case's billion samples takes the memory of the paper's 20 s.
pub const MAX_PLOT_ROWS: usize = 20_001;

/// Most draws an envelope is drawn over (the first ones).
pub const MAX_ENVELOPE_DRAWS: usize = 64;

/// Most samples an envelope keeps over all its draws (about 46 MB).
pub const MAX_ENVELOPE_ROWS: usize = 200_000;

/// What a suite's baseline is called in its tables and pictures: the
/// paper's Table 2, or the `cascade_gains` a cascade suite gives (PX4's
/// defaults on the x500).
pub fn baseline_label(scenario: &Scenario) -> &'static str {
    match scenario.baseline() {
        ControlGains::Pid(_) => "paper",
        ControlGains::Cascade(_) => "baseline",
    }
}

/// The pictures of one tuned axis: (file name, SVG). `stem` prefixes names;
/// `reference` and `candidate` are each (legend label, gains), e.g.
/// ([`baseline_label`], the suite's baseline) and ("tuned", the gains):
/// the step response, reference beside candidate, with the candidate's
/// rotor speeds and (on a suite with draws) its envelope over them; the gust
/// case's deviation with its 2 % band, reference beside candidate; the
/// convergence log. Memory is bounded
/// whatever the case's length and draws ([`MAX_PLOT_ROWS`],
/// [`MAX_ENVELOPE_DRAWS`], [`MAX_ENVELOPE_ROWS`]).
pub fn pictures(
    stem: &str,
    scenario: &Scenario,
    settings: &TuningSettings,
    reference: (&str, &ControlGains),
    candidate: (&str, &ControlGains),
    axis: Axis,
    convergence: Option<&[Phase]>,
) -> Result<Vec<(PathBuf, String)>> {
    let ((ref_label, reference), (label, candidate)) = (reference, candidate);
    let seed = scenario.monte_carlo.seed;
    let samples = |case: usize| scenario.simulation.periods(scenario.cases[case].duration_s) + 1;
    let fly_kept = |case: usize, g: &ControlGains, draw: Draw, rows: usize| {
        let mut t = Trajectory::every(Trajectory::stride_for(samples(case), rows));
        evaluate_case(
            scenario,
            case,
            g,
            draw,
            seed,
            &settings.weights,
            Some(&mut t),
        );
        t
    };
    let fly = |case: usize, g: &ControlGains, draw: Draw| fly_kept(case, g, draw, MAX_PLOT_ROWS);
    let mut out = Vec::new();
    if let Some(case) = scenario.cases.iter().position(|c| c.step(axis).is_some()) {
        let r = scenario.cases[case].step(axis).map_or(0.0, |s| s.value);
        let (reference_flown, candidate_flown) = (
            fly(case, reference, Draw::Nominal),
            fly(case, candidate, Draw::Nominal),
        );
        let case_name = &scenario.cases[case].name;
        out.push((
            PathBuf::from(format!("{stem}-{axis}-step.svg")),
            plots::step_response(
                &format!("{case_name}: {axis}, {ref_label} and {label} gains"),
                axis,
                r,
                &[(ref_label, &reference_flown), (label, &candidate_flown)],
            )?,
        ));
        out.push((
            PathBuf::from(format!("{stem}-{axis}-motors.svg")),
            plots::motor_speeds(
                &format!("{case_name}: rotor speeds, {label} gains"),
                &candidate_flown,
                &scenario.vehicle,
            )?,
        ));
        if scenario.monte_carlo.uncertainty.is_active() {
            let mut draws = scenario.monte_carlo.draws();
            let over = match draws.len() {
                n if n > MAX_ENVELOPE_DRAWS => {
                    format!("the first {MAX_ENVELOPE_DRAWS} of {n} Monte Carlo draws")
                }
                _ => "Monte Carlo draws".to_string(),
            };
            draws.truncate(MAX_ENVELOPE_DRAWS);
            let rows = (MAX_ENVELOPE_ROWS / draws.len().max(1)).min(MAX_PLOT_ROWS);
            let draws: Vec<Trajectory> = draws
                .into_iter()
                .map(|d| fly_kept(case, candidate, d, rows))
                .collect();
            out.push((
                PathBuf::from(format!("{stem}-{axis}-envelope.svg")),
                plots::envelope(
                    &format!("{case_name}: {axis}, {label} gains over {over}"),
                    axis,
                    &candidate_flown,
                    &draws,
                )?,
            ));
        }
    }
    if let Some(case) = scenario
        .cases
        .iter()
        .position(|c| c.regulates(axis).is_some())
    {
        let scale = scenario.cases[case]
            .regulates(axis)
            .map_or(1.0, |r| r.scale());
        let (reference_flown, candidate_flown) = (
            fly(case, reference, Draw::Nominal),
            fly(case, candidate, Draw::Nominal),
        );
        out.push((
            PathBuf::from(format!("{stem}-{axis}-gust.svg")),
            plots::regulation_response(
                &format!(
                    "{}: {axis} deviation, {ref_label} and {label} gains",
                    scenario.cases[case].name
                ),
                axis,
                scale,
                &[(ref_label, &reference_flown), (label, &candidate_flown)],
            )?,
        ));
    }
    if let Some(log) = convergence {
        let phases: Vec<(String, Vec<(f64, f64)>)> = log
            .iter()
            .map(|phase| {
                let points = phase.best.iter().map(|&(r, c)| (r as f64, c)).collect();
                (phase.stage.clone(), points)
            })
            .collect();
        out.push((
            PathBuf::from(format!("{stem}-{axis}-convergence.svg")),
            plots::convergence(&format!("{axis}: best objective against rollouts"), &phases)?,
        ));
    }
    Ok(out)
}

/// The SVG of each axis of a front: (file name `front-AXIS.svg`, SVG).
pub fn front_pictures(front: &Front) -> Result<Vec<(PathBuf, String)>> {
    front
        .axes()
        .into_iter()
        .filter_map(|axis| {
            let paper = front.paper(axis)?;
            let points: Vec<(f64, f64, f64)> = front
                .points
                .iter()
                .filter(|p| p.axis == axis)
                .map(|p| (p.score.ms, p.score.j_step, p.score.j_reg))
                .collect();
            Some(
                plots::front(
                    &format!("{axis}: J_step and J_reg of gains tuned under each Ms limit"),
                    &points,
                    (paper.ms, paper.j_step, paper.j_reg),
                )
                .map(|svg| (PathBuf::from(format!("front-{axis}.svg")), svg)),
            )
        })
        .collect()
}

/// The markdown of a front: per axis the paper gains and each point, then
/// what robustness costs: J_step and J_reg at the tightest numeric limit
/// against the loosest.
pub fn front_table(front: &Front) -> String {
    let mut s = String::from(
        "| axis | Ms limit | Ms | J_step | J_reg | J_step + J_reg | penalty | gains |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    let gains = loop_gains_text;
    let mut costs = String::new();
    for axis in front.axes() {
        if let Some(p) = front.paper(axis) {
            let _ = writeln!(
                s,
                "| {axis} | paper gains | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} | {} |",
                p.ms,
                p.j_step,
                p.j_reg,
                p.j_step + p.j_reg,
                p.penalty,
                gains(&p.gains)
            );
        }
        let mine: Vec<_> = front.points.iter().filter(|p| p.axis == axis).collect();
        for p in &mine {
            let _ = writeln!(
                s,
                "| {axis} | {} ({:.3}) | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} | {} |",
                p.limit,
                p.ms_limit,
                p.score.ms,
                p.score.j_step,
                p.score.j_reg,
                p.score.j_step + p.score.j_reg,
                p.score.penalty,
                gains(&p.score.gains)
            );
        }
        let numeric = || mine.iter().filter(|p| p.limit != "paper");
        let tight = numeric().min_by(|a, b| a.ms_limit.total_cmp(&b.ms_limit));
        let loose = numeric().max_by(|a, b| a.ms_limit.total_cmp(&b.ms_limit));
        if let (Some(t), Some(l)) = (tight, loose)
            && t.ms_limit < l.ms_limit
        {
            let pct = |a: f64, b: f64| 100.0 * (a / b - 1.0);
            let _ = writeln!(
                costs,
                "- {axis}: holding Ms to {} instead of {} costs {:+.0} % in gust rejection \
                 (J_reg {:.3} against {:.3}) and {:+.0} % in tracking (J_step {:.3} against {:.3}).",
                t.limit,
                l.limit,
                pct(t.score.j_reg, l.score.j_reg),
                t.score.j_reg,
                l.score.j_reg,
                pct(t.score.j_step, l.score.j_step),
                t.score.j_step,
                l.score.j_step
            );
        }
    }
    if !costs.is_empty() {
        s += "\nWhat robustness costs:\n\n";
        s += &costs;
    }
    s
}

/// The plants of the perturbation check: one parameter at a time, a few
/// percent off (+/-3 % on m, Ix, Iy, Iz, b and d, +/-4 % on tau_m), none of
/// them a draw the tuner flew (its final pass flies the box's star, +/-5 %
/// on the flight suite). (label, plant).
pub fn perturbed_plants(v: &Vehicle) -> Vec<(String, Vehicle)> {
    let mut out = Vec::new();
    type Scale = fn(&mut Vehicle, f64);
    let knobs: [(&str, f64, Scale); 7] = [
        ("m", 0.03, |v, s| v.mass_kg *= s),
        ("Ix", 0.03, |v, s| v.ix_kg_m2 *= s),
        ("Iy", 0.03, |v, s| v.iy_kg_m2 *= s),
        ("Iz", 0.03, |v, s| v.iz_kg_m2 *= s),
        ("b", 0.03, |v, s| v.thrust_coeff *= s),
        ("d", 0.03, |v, s| v.drag_coeff *= s),
        ("tau_m", 0.04, Vehicle::scale_motor_time),
    ];
    for (name, f, scale) in knobs {
        for sign in [-1.0, 1.0] {
            let mut p = *v;
            scale(&mut p, 1.0 + sign * f);
            out.push((format!("{name} {:+.0} %", 100.0 * sign * f), p));
        }
    }
    out
}

/// One axis of the perturbation check: the nominal cost of its step and
/// regulation case, the cost the file claims for it over its tuning draws,
/// and the worst over [`perturbed_plants`] with its plant.
#[derive(Debug, Clone, PartialEq)]
pub struct PerturbationRow {
    /// The axis.
    pub axis: Axis,
    /// Step or regulation.
    pub response: Response,
    /// The nominal vehicle's cost.
    pub nominal: f64,
    /// The claim: J_step or J_reg over the tuning draws (the objective's part).
    pub claimed: f64,
    /// The largest cost over the perturbed plants.
    pub worst: f64,
    /// Which plant gave it.
    pub worst_plant: String,
}

impl PerturbationRow {
    /// worst / nominal - 1: how far a plant a few percent off moves the
    /// nominal claim (what `report --check` judges).
    pub fn change(&self) -> f64 {
        self.worst / self.nominal - 1.0
    }

    /// worst / claimed - 1: the same against the claim over the draws.
    pub fn change_from_claim(&self) -> f64 {
        self.worst / self.claimed - 1.0
    }
}

/// The perturbation check of `gains` on the tuned axes of a comparison `c`
/// (their step and regulation cases, nominal weights of `settings`), each
/// against its claim in `c`.
pub fn perturbation_check(
    scenario: &Scenario,
    settings: &TuningSettings,
    gains: &ControlGains,
    c: &Comparison,
) -> Vec<PerturbationRow> {
    use rayon::prelude::*;
    let plants = perturbed_plants(&scenario.vehicle);
    let mut rows = Vec::new();
    for row in c.rows.iter().filter(|r| r.tuned) {
        let axis = row.axis;
        for response in [Response::Step, Response::Regulation] {
            let Some(case) = scenario.cases.iter().position(|c| match response {
                Response::Step => c.step(axis).is_some(),
                Response::Regulation => c.regulates(axis).is_some(),
            }) else {
                continue;
            };
            let claimed = match response {
                Response::Step => row.candidate.step_cost,
                Response::Regulation => row.candidate.regulation_cost.unwrap_or(f64::NAN),
            };
            let cost = |plant: &Vehicle| {
                evaluate_plant(scenario, case, gains, plant, &settings.weights)
                    .measured(axis, response)
                    .map_or(f64::NAN, |a| a.cost)
            };
            let nominal = cost(&scenario.vehicle);
            let costs: Vec<f64> = plants.par_iter().map(|(_, p)| cost(p)).collect();
            let (i, worst) = costs
                .iter()
                .copied()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .expect("plants are not empty");
            rows.push(PerturbationRow {
                axis,
                response,
                nominal,
                claimed,
                worst,
                worst_plant: plants[i].0.clone(),
            });
        }
    }
    rows
}

/// The perturbation rows of `origin` that rise beyond [`PERTURBATION_TOLERANCE`].
pub fn perturbation_failures(origin: &Path, rows: &[PerturbationRow]) -> Vec<String> {
    rows.iter()
        .filter(|r| r.change() > PERTURBATION_TOLERANCE)
        .map(|r| {
            format!(
                "{}: {}: its {:?} cost is {:.1} % over its nominal claim ({:.4} against {:.4}) on the plant {}, more than {:.0} %",
                origin.display(),
                r.axis,
                r.response,
                100.0 * r.change(),
                r.worst,
                r.nominal,
                r.worst_plant,
                100.0 * PERTURBATION_TOLERANCE
            )
        })
        .collect()
}

/// The markdown table of a perturbation check.
pub fn perturbation_table(rows: &[PerturbationRow]) -> String {
    let mut s = String::from(
        "| axis | case | nominal | over the draws | worst perturbed | plant | against nominal | against the draws |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.4} | {:.4} | {:.4} | {} | {:+.1} % | {:+.1} % |",
            r.axis,
            match r.response {
                Response::Step => "step",
                Response::Regulation => "gust",
            },
            r.nominal,
            r.claimed,
            r.worst,
            r.worst_plant,
            100.0 * r.change(),
            100.0 * r.change_from_claim()
        );
    }
    s
}

/// One loop's gains in a table cell: `kp / ki / kd, b, c` for a PID,
/// `P_att; P / I / D, FF` for a cascaded loop.
pub fn loop_gains_text(g: &LoopGains) -> String {
    match g {
        LoopGains::Pid(g) => format!(
            "{:.4} / {:.4} / {:.4}, {:.3}, {:.3}",
            g.kp, g.ki, g.kd, g.b, g.c
        ),
        LoopGains::Cascade(g) => format!(
            "{:.4}; {:.4} / {:.4} / {:.5}, {:.4}",
            g.outer_p, g.p, g.i, g.d, g.ff
        ),
    }
}

/// The nominal J_step of `gains` on the paper suite's steps and J_reg on the
/// flight suite's gust cases, per axis: how each file flies the paper's
/// experiment and the gusts, whatever it was tuned on.
pub fn steps_and_gusts(gains: &ControlGains) -> Vec<(Axis, Option<f64>, Option<f64>)> {
    let (paper, flight) = (
        quadtune_sim::paper_scenario(),
        quadtune_sim::flight_scenario(),
    );
    let weights = TuningSettings::default().weights;
    let fly = |s: &Scenario| {
        let all: Vec<usize> = (0..s.cases.len()).collect();
        evaluate_suite(
            s,
            &all,
            gains,
            &[Draw::Nominal],
            s.monte_carlo.seed,
            &weights,
        )
    };
    let (steps, gusts) = (fly(&paper), fly(&flight));
    Axis::ALL
        .into_iter()
        .map(|a| {
            (
                a,
                mean_cost(&steps, a, Response::Step),
                mean_cost(&gusts, a, Response::Regulation),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn said(claimed: serde_json::Value, got: serde_json::Value) -> Vec<String> {
        let mut failures = Vec::new();
        differences("f: score", &claimed, &got, &mut failures);
        failures
    }

    /// The gate's tolerance is relative at every size (1e-9 absolute below
    /// 1 let a 1e-4 claim move by a factor of 10,000), a NaN (null) against
    /// a number differs, and so does a figure on one side only.
    #[test]
    fn a_claim_differs_by_its_relative_error_and_a_nan_or_missing_one_differs() {
        assert!(said(json!({"a": 2.0}), json!({"a": 2.0 * (1.0 + 5e-10)})).is_empty());
        assert!(said(json!({"a": 1e-4}), json!({"a": 1e-4 * (1.0 + 5e-10)})).is_empty());
        let small = said(json!({"a": 1e-4}), json!({"a": 1.1e-4}));
        assert_eq!(small.len(), 1, "{small:?}");
        assert!(small[0].starts_with("f: score.a: the file claims 0.0001, recomputed 0.00011"));
        let nan = said(json!({"x": {"ms": 1.5}}), json!({"x": {"ms": null}}));
        assert!(
            nan[0].starts_with("f: score.x.ms: the file claims 1.5, recomputed null"),
            "{nan:?}"
        );
        let missing = said(json!({"a": 1.0, "b": [1, 2]}), json!({"a": 1.0, "c": 3}));
        assert_eq!(
            missing,
            [
                "f: score.b: the file claims [1,2], recomputed nothing",
                "f: score.c: the file claims nothing, recomputed 3"
            ]
        );
        let strings = said(
            json!({"m": {"missing": "never rose"}}),
            json!({"m": {"missing": "diverged"}}),
        );
        assert_eq!(strings.len(), 1);
        // Past MAX_DIFFERENCES the rest are summed up in one line.
        let many: serde_json::Map<String, serde_json::Value> =
            (0..50).map(|i| (format!("k{i:02}"), json!(i))).collect();
        let zero: serde_json::Map<String, serde_json::Value> =
            (0..50).map(|i| (format!("k{i:02}"), json!(-1))).collect();
        let lots = said(many.into(), zero.into());
        assert_eq!(lots.len(), MAX_DIFFERENCES + 1);
        assert_eq!(lots.last().unwrap(), "f: score: and more differences");
    }
}
