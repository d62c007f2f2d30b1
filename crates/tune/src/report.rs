//! The tuned-vs-paper report: every gain file re-scored on the suite it names
//! (the same objective its producer minimised, from the settings it
//! records), side by side with the suite's seed gains (the paper's Table 2 in
//! the shipped suites), with its assessment, Monte Carlo spread and
//! provenance; the checks a CI gate runs on them; and the pictures. Numbers
//! are rounded to fixed precision and nothing depends on the clock, so the
//! same inputs give the same bytes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use quadtune_sim::{Axis, Draw, Gains, Scenario, Trajectory};
use serde_json::Value;

use crate::assess::LoopModel;
use crate::evaluate::{Spread, evaluate_case};
use crate::metrics::StepMetrics;
use crate::objective::TuningSettings;
use crate::optimize::Method;
use crate::plots;
use crate::session::TuningRequest;

/// Relative tolerance of `--check` on a recomputed cost.
pub const CHECK_TOLERANCE: f64 = 1e-9;

/// One gain set scored on one axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    /// Aggregated step cost.
    pub cost: f64,
    /// The cost plus the robustness penalties: what a tuner minimises.
    pub objective: f64,
    /// Metrics of the first rollout that steps the axis.
    pub metrics: Option<StepMetrics>,
    /// Spread of the per-rollout costs (cases x draws).
    pub spread: Option<Spread>,
    /// Ms of the loop.
    pub ms: f64,
    /// Phase margin [deg].
    pub phase_margin_deg: Option<f64>,
}

/// One axis of a comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisRow {
    /// The axis.
    pub axis: Axis,
    /// Whether the file tuned it.
    pub tuned: bool,
    /// The reference gains (the suite's seed gains).
    pub reference: Scored,
    /// The file's gains.
    pub candidate: Scored,
}

/// A gain set compared with a reference on a suite.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Per stepped axis.
    pub rows: Vec<AxisRow>,
    /// Rollouts per axis (cases x draws).
    pub draws: usize,
    /// Whether the suite has parameter uncertainty.
    pub monte_carlo: bool,
    /// Whether the candidate is stable at hover (continuous and sampled).
    pub stable: bool,
}

/// Scores `candidate` and `reference` on every axis `scenario` steps, with
/// the objective `settings` describe.
pub fn compare(
    scenario: &Arc<Scenario>,
    settings: TuningSettings,
    reference: &Gains,
    candidate: &Gains,
    tuned: &[Axis],
) -> Comparison {
    let request = TuningRequest {
        scenario: scenario.clone(),
        scenario_source: String::new(),
        axes: tuned.to_vec(),
        seed_gains: *reference,
        seed_gains_source: String::new(),
        settings,
        fixed: Vec::new(),
        method: Method::NelderMead,
        seed: 0,
        budget: None,
        convex_ms: 1.4,
        convex_mt: 1.3,
        convex_mks: None,
    };
    let loops = Arc::new(LoopModel::new(scenario));
    let score = |axis: Axis, gains: &Gains| -> Scored {
        let o = request.objective(axis, gains, &loops);
        let b = o.breakdown_of(gains, 0.0);
        let costs: Vec<f64> = b
            .outcomes
            .iter()
            .filter_map(|c| c.axis(axis))
            .map(|a| a.cost)
            .collect();
        Scored {
            cost: b.step_cost,
            objective: b.total(),
            metrics: b
                .outcomes
                .iter()
                .find_map(|c| c.axis(axis))
                .map(|a| a.metrics.clone()),
            spread: Spread::of(&costs),
            ms: b.ms,
            phase_margin_deg: b.phase_margin_deg,
        }
    };
    let rows = Axis::ALL
        .into_iter()
        .filter(|&a| scenario.cases.iter().any(|c| c.step(a).is_some()))
        .map(|axis| AxisRow {
            axis,
            tuned: tuned.contains(&axis),
            reference: score(axis, reference),
            candidate: score(axis, candidate),
        })
        .collect();
    Comparison {
        rows,
        draws: request.draws().len(),
        monte_carlo: scenario.monte_carlo.uncertainty.is_active(),
        stable: loops.assess(candidate).is_stable(),
    }
}

/// The tuning settings a gain file records (defaults where it records none).
pub fn recorded_settings(file: &Value, origin: &Path) -> Result<TuningSettings, String> {
    match file.pointer("/provenance/settings") {
        None => Ok(TuningSettings::default()),
        Some(v) => serde_json::from_value(v.clone())
            .map_err(|e| format!("{}: provenance.settings: {e}", origin.display())),
    }
}

/// Every problem `report --check` finds in a file's claims.
pub fn check(origin: &Path, file: &Value, c: &Comparison) -> Vec<String> {
    let name = origin.display();
    let mut failures = Vec::new();
    for row in &c.rows {
        let axis = row.axis;
        let claimed = file
            .pointer(&format!("/score/axes/{axis}/cost"))
            .and_then(Value::as_f64);
        match claimed {
            None => failures.push(format!(
                "{name}: {axis}: the file claims no score.axes.{axis}.cost"
            )),
            Some(claim) => {
                let got = row.candidate.cost;
                if (got - claim).abs() > CHECK_TOLERANCE * claim.abs().max(1.0) {
                    failures.push(format!(
                        "{name}: {axis}: the file claims cost {claim}, recomputed {got} (difference {:e})",
                        got - claim
                    ));
                }
            }
        }
        // Judged by what the tuner minimised: the step cost with the
        // robustness limits, which the paper gains break on roll and pitch.
        let better = row.candidate.objective < row.reference.objective;
        if row.tuned && !better {
            failures.push(format!(
                "{name}: {axis}: tuned objective {:.6} (cost {:.6}) is not below the paper gains' {:.6} (cost {:.6})",
                row.candidate.objective, row.candidate.cost, row.reference.objective, row.reference.cost
            ));
        }
    }
    if !c.stable {
        failures.push(format!(
            "{name}: the gains are not stable at hover (quadtune assess --gains {name})"
        ));
    }
    if file.pointer("/assessment/stable").and_then(Value::as_bool) == Some(false) {
        failures.push(format!("{name}: the file's own assessment says unstable"));
    }
    failures
}

fn num(v: Option<f64>, prec: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.prec$}"),
        _ => "-".into(),
    }
}

fn metric(m: &Option<StepMetrics>, f: fn(&StepMetrics) -> Option<f64>) -> Option<f64> {
    m.as_ref().and_then(f)
}

/// The markdown table of a comparison, labelled `a` (reference) and `b`.
pub fn table(c: &Comparison, a: &str, b: &str) -> String {
    let mut s = String::from(
        "| axis | gains | rise s | overshoot % | settling s | ITAE | effort | cost | ratio | objective | Ms | PM deg |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for row in &c.rows {
        for (label, sc) in [(a, &row.reference), (b, &row.candidate)] {
            let ratio = if std::ptr::eq(sc, &row.candidate) {
                num(Some(row.candidate.cost / row.reference.cost), 3)
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "| {} | {label} | {} | {} | {} | {} | {} | {} | {ratio} | {} | {} | {} |",
                row.axis,
                num(metric(&sc.metrics, |m| m.rise_time_s.ok()), 4),
                num(metric(&sc.metrics, |m| m.overshoot_pct.ok()), 2),
                num(metric(&sc.metrics, |m| m.settling_time_s.ok()), 4),
                num(metric(&sc.metrics, |m| m.itae.ok()), 4),
                num(metric(&sc.metrics, |m| m.effort.ok()), 3),
                num(Some(sc.cost), 4),
                num(Some(sc.objective), 4),
                num(Some(sc.ms), 3),
                num(sc.phase_margin_deg, 1),
            );
        }
    }
    if c.monte_carlo {
        let _ = writeln!(s, "\nMonte Carlo cost over {} draws per case:\n", c.draws);
        s += &format!(
            "| axis | {a} median | {a} worst | {b} median | {b} worst |\n|---|---|---|---|---|\n"
        );
        for row in &c.rows {
            let (p, t) = (row.reference.spread, row.candidate.spread);
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} |",
                row.axis,
                num(p.map(|x| x.median), 4),
                num(p.map(|x| x.worst), 4),
                num(t.map(|x| x.median), 4),
                num(t.map(|x| x.worst), 4)
            );
        }
    }
    s
}

/// The provenance line of a gain file.
pub fn provenance_line(file: &Value) -> String {
    let p = |k: &str| {
        file.pointer(&format!("/provenance/{k}"))
            .map_or("-".to_string(), |v| match v {
                Value::String(s) => s.clone(),
                other => other.to_string(),
            })
    };
    format!(
        "method {}, seed {}, budget {} rollouts ({} flown), scenario `{}`{}",
        p("method"),
        p("seed"),
        p("budget"),
        p("evaluations"),
        p("scenario"),
        if file
            .pointer("/provenance/interrupted")
            .and_then(Value::as_bool)
            == Some(true)
        {
            ", interrupted"
        } else {
            ""
        }
    )
}

/// The pictures of one tuned axis: (file name, SVG). `stem` prefixes names.
pub fn pictures(
    stem: &str,
    scenario: &Scenario,
    settings: &TuningSettings,
    reference: &Gains,
    candidate: &Gains,
    axis: Axis,
    convergence: Option<&Value>,
) -> Result<Vec<(PathBuf, String)>, String> {
    let Some(case) = scenario.cases.iter().position(|c| c.step(axis).is_some()) else {
        return Ok(Vec::new());
    };
    let r = scenario.cases[case].step(axis).map_or(0.0, |s| s.value);
    let seed = scenario.monte_carlo.seed;
    let fly = |g: &Gains, draw: Draw| {
        let mut t = Trajectory::default();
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
    let (paper, tuned) = (fly(reference, Draw::Nominal), fly(candidate, Draw::Nominal));
    let case_name = &scenario.cases[case].name;
    let mut out = vec![
        (
            PathBuf::from(format!("{stem}-{axis}-step.svg")),
            plots::step_response(
                &format!("{case_name}: {axis}, paper and tuned gains"),
                axis,
                r,
                &[("paper", &paper), ("tuned", &tuned)],
            )?,
        ),
        (
            PathBuf::from(format!("{stem}-{axis}-motors.svg")),
            plots::motor_speeds(
                &format!("{case_name}: rotor speeds, tuned gains"),
                &tuned,
                &scenario.vehicle,
            )?,
        ),
    ];
    if scenario.monte_carlo.uncertainty.is_active() {
        let draws: Vec<Trajectory> = (0..scenario.monte_carlo.samples)
            .map(|i| fly(candidate, Draw::Sample(i)))
            .collect();
        out.push((
            PathBuf::from(format!("{stem}-{axis}-envelope.svg")),
            plots::envelope(
                &format!("{case_name}: {axis}, tuned gains over Monte Carlo draws"),
                axis,
                &tuned,
                &draws,
            )?,
        ));
    }
    if let Some(log) = convergence.and_then(Value::as_array) {
        let points: Vec<(f64, f64)> = log
            .iter()
            .filter_map(|p| Some((p.get(0)?.as_f64()?, p.get(1)?.as_f64()?)))
            .collect();
        out.push((
            PathBuf::from(format!("{stem}-{axis}-convergence.svg")),
            plots::convergence(&format!("{axis}: best objective against rollouts"), &points)?,
        ));
    }
    Ok(out)
}
