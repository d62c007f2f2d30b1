//! The robustness/performance front: each axis tuned under a series of Ms
//! limits (MATLAB PID Tuner's robustness slider, done as a measured curve),
//! each point's J_step and J_reg (the tuning objective's parts over its
//! draws) against its Ms, beside the paper gains'. The front file
//! (`quadtune.front/1`) holds every point's gains in a gain file's axis form,
//! so that `report --check` re-scores each claim and checks that, at the
//! paper gains' own Ms, the tuned gains dominate them.

use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use quadtune_sim::{Axis, LoopGains};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::error::Result;
use crate::objective::TuningSettings;
use crate::request::TuningRequest;
use crate::search::Progress;
use crate::suite::AxisScore;

/// The front-file schema this version reads and writes.
pub const FRONT_SCHEMA: &str = "quadtune.front/1";

/// One Ms limit of a front: a number, or the paper gains' own Ms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MsLimit {
    /// This value (> 1).
    Value(f64),
    /// The paper gains' Ms on the axis (worst over the draws).
    Paper,
}

impl FromStr for MsLimit {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "paper" => Ok(MsLimit::Paper),
            v => match v.parse::<f64>() {
                Ok(x) if x.is_finite() && x > 1.0 => Ok(MsLimit::Value(x)),
                _ => Err(format!("expected a number > 1 or paper, got {v:?}")),
            },
        }
    }
}

impl std::fmt::Display for MsLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MsLimit::Value(x) => write!(f, "{x}"),
            MsLimit::Paper => f.write_str("paper"),
        }
    }
}

/// One axis's gains scored for the front.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FrontScore {
    /// J_step over the draws (4b, aggregated).
    pub j_step: f64,
    /// J_reg over the draws (4c, aggregated); 0 on a suite without regulation.
    pub j_reg: f64,
    /// Ms, the worst over the draws' loops.
    pub ms: f64,
    /// The objective's penalties (0 when every limit holds).
    pub penalty: f64,
    /// The loop's gains, a gain file's axis form (a PID or a cascaded loop).
    pub gains: LoopGains,
}

impl FrontScore {
    /// The figures of an [`AxisScore`] of `gains`.
    pub fn of(score: &AxisScore, gains: LoopGains) -> Self {
        Self {
            j_step: score.step_cost,
            j_reg: score.regulation_cost.unwrap_or(0.0),
            ms: score.ms,
            penalty: score.penalty,
            gains,
        }
    }

    /// Lower J_step and lower J_reg than `other`.
    pub fn dominates(&self, other: &FrontScore) -> bool {
        self.j_step < other.j_step && self.j_reg < other.j_reg
    }
}

/// One point of the front.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FrontPoint {
    /// The tuned axis.
    pub axis: Axis,
    /// The limit as asked for: a number, or "paper".
    pub limit: String,
    /// The Ms limit the search held [-].
    pub ms_limit: f64,
    /// The tuned gains' figures.
    #[serde(flatten)]
    pub score: FrontScore,
    /// Rollouts the search flew.
    pub rollouts: usize,
}

/// A whole front.
#[derive(Debug, Clone, PartialEq)]
pub struct Front {
    /// The paper gains' figures per axis on the same cases and draws.
    pub paper: Vec<(Axis, FrontScore)>,
    /// Axis-major, limits in the order asked.
    pub points: Vec<FrontPoint>,
    /// Stopped early on request.
    pub interrupted: bool,
}

/// A request scoring `axis` with the Ms limit `limit` (the template's other
/// settings kept).
fn limited(template: &TuningRequest, axis: Axis, limit: f64) -> TuningRequest {
    let mut r = template.clone();
    r.axes = vec![axis];
    r.settings.max_ms = Some(limit);
    r
}

/// Each point's budget: `asked`, else the template's budget for one axis
/// (the scenario's budget shared over the axes it measures); set in the
/// template's plan, and returned.
pub fn budget_per_point(template: &mut TuningRequest, asked: Option<usize>) -> usize {
    let measured = crate::suite::measured_axes(&template.scenario).len().max(1);
    let per_point = asked.unwrap_or_else(|| {
        let mut one = template.clone();
        one.axes.truncate(1);
        template
            .settings
            .budget
            .map_or_else(|| one.budget(), |b| b / measured)
    });
    template.plan.budget = Some(per_point);
    per_point
}

/// Scores the paper gains (the scenario's) on `axis` as the front states them.
pub fn paper_score(template: &TuningRequest, axis: Axis) -> FrontScore {
    let request = limited(template, axis, template.settings.max_ms.unwrap_or(2.0));
    let paper = request.scenario.baseline();
    let suite = request.suite();
    FrontScore::of(&suite.score_axis(axis, &paper), paper.axis(axis))
}

/// Re-scores `gains` on `axis` under `ms_limit`: what `report --check`
/// compares with a point's claims (the other loops at the scenario's seed
/// gains of the point's structure: the paper's, or them mapped).
pub fn rescore(
    template: &TuningRequest,
    axis: Axis,
    ms_limit: f64,
    gains: LoopGains,
) -> FrontScore {
    let request = limited(template, axis, ms_limit);
    let all = request
        .scenario
        .seed_gains_of(gains.structure())
        .with_axis(axis, gains)
        .expect("the seed gains of the loop's own structure");
    let suite = request.suite();
    FrontScore::of(&suite.score_axis(axis, &all), gains)
}

/// Tunes each of `axes` alone (the other loops at the paper gains) under each
/// of `limits`, each search with `template`'s method, seed and budget;
/// `done` is told of each point as it is found.
pub fn front(
    template: &TuningRequest,
    axes: &[Axis],
    limits: &[MsLimit],
    progress: Arc<dyn Progress>,
    stop: Arc<AtomicBool>,
    done: &dyn Fn(&FrontPoint),
) -> Result<Front> {
    let mut paper = Vec::new();
    let mut points = Vec::new();
    let mut interrupted = false;
    for &axis in axes {
        let reference = paper_score(template, axis);
        for &limit in limits {
            if stop.load(Ordering::Relaxed) {
                interrupted = true;
                break;
            }
            let ms_limit = match limit {
                MsLimit::Value(x) => x,
                MsLimit::Paper => reference.ms,
            };
            let mut request = limited(template, axis, ms_limit);
            request.seed_gains = request
                .scenario
                .seed_gains_of(template.seed_gains.structure());
            let outcome = crate::tuning::run(&request, progress.clone(), stop.clone())?;
            interrupted |= outcome.interrupted;
            let score = outcome
                .scores
                .iter()
                .find(|s| s.axis == axis)
                .expect("the tuned axis is scored");
            points.push(FrontPoint {
                axis,
                limit: limit.to_string(),
                ms_limit,
                score: FrontScore::of(score, outcome.gains.axis(axis)),
                rollouts: outcome.tunings.iter().map(|t| t.rollouts).sum(),
            });
            done(points.last().expect("just pushed"));
        }
        paper.push((axis, reference));
    }
    Ok(Front {
        paper,
        points,
        interrupted,
    })
}

/// A front file (`quadtune.front/1`), whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FrontFile {
    /// Must be `quadtune.front/1` ([`FRONT_SCHEMA`]).
    #[schemars(extend("const" = "quadtune.front/1"))]
    pub schema: String,
    /// How the front was found.
    pub provenance: FrontProvenance,
    /// The paper gains' figures per axis.
    pub paper: BTreeMap<Axis, FrontScore>,
    /// The points, axis-major.
    pub points: Vec<FrontPoint>,
}

/// How a front was found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FrontProvenance {
    /// `quadtune VERSION`.
    pub tool: String,
    /// The search's name.
    pub method: String,
    /// Seed of its random numbers.
    pub seed: u64,
    /// Where the scenario came from.
    pub scenario: String,
    /// The scenario's `name`.
    pub scenario_name: String,
    /// Rollouts each point's search was allowed.
    pub budget_per_point: usize,
    /// Stopped early on request.
    pub interrupted: bool,
    /// The objective's settings (each point's Ms limit its own).
    pub settings: TuningSettings,
}

impl FrontFile {
    /// Parses a front file; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &std::path::Path) -> Result<FrontFile> {
        let file: FrontFile = quadtune_sim::parse_json(text, origin, FRONT_SCHEMA)?;
        Ok(file)
    }

    /// The file as it is written: pretty JSON and a newline.
    pub fn to_text(&self) -> String {
        serde_json::to_string_pretty(self).expect("a front file serialises") + "\n"
    }
}

impl Front {
    /// The front file: schema, provenance, the paper gains' figures per axis
    /// and the points.
    pub fn to_file(&self, template: &TuningRequest, budget_per_point: usize) -> FrontFile {
        FrontFile {
            schema: FRONT_SCHEMA.into(),
            provenance: FrontProvenance {
                tool: concat!("quadtune ", env!("CARGO_PKG_VERSION")).into(),
                method: template.plan.search.method().name().into(),
                seed: template.plan.seed,
                scenario: template.scenario_source.clone(),
                scenario_name: template.scenario.name.clone(),
                budget_per_point,
                interrupted: self.interrupted,
                settings: template.settings,
            },
            paper: self.paper.iter().cloned().collect(),
            points: self.points.clone(),
        }
    }

    /// The paper figures and points of a front file.
    pub fn of_file(file: &FrontFile) -> Front {
        Front {
            paper: file.paper.iter().map(|(a, s)| (*a, s.clone())).collect(),
            points: file.points.clone(),
            interrupted: file.provenance.interrupted,
        }
    }

    /// The paper gains' figures on `axis`.
    pub fn paper(&self, axis: Axis) -> Option<&FrontScore> {
        self.paper.iter().find(|(a, _)| *a == axis).map(|(_, s)| s)
    }

    /// The axes the front covers, in axis order.
    pub fn axes(&self) -> Vec<Axis> {
        Axis::ALL
            .into_iter()
            .filter(|a| self.points.iter().any(|p| p.axis == *a))
            .collect()
    }
}

/// Every problem `report --check` finds in a front: a claim (J_step, J_reg,
/// Ms) off its recomputed value, a point that breaks its Ms limit, or, at
/// the paper gains' own Ms, a point that does not dominate the paper gains.
pub fn check(name: &str, front: &Front, template: &TuningRequest, tolerance: f64) -> Vec<String> {
    let mut failures = Vec::new();
    let off = |claim: f64, got: f64| (got - claim).abs() > tolerance * claim.abs().max(1.0);
    for p in &front.points {
        let got = rescore(template, p.axis, p.ms_limit, p.score.gains);
        for (what, claim, value) in [
            ("j_step", p.score.j_step, got.j_step),
            ("j_reg", p.score.j_reg, got.j_reg),
            ("ms", p.score.ms, got.ms),
        ] {
            if off(claim, value) {
                failures.push(format!(
                    "{name}: {} at Ms limit {}: claims {what} {claim}, recomputed {value}",
                    p.axis, p.limit
                ));
            }
        }
        // NaN (no answer) breaks the limit too.
        if got.ms.is_nan() || got.ms > p.ms_limit {
            failures.push(format!(
                "{name}: {} at Ms limit {}: Ms {:.4} breaks it",
                p.axis, p.limit, got.ms
            ));
        }
        if p.limit == MsLimit::Paper.to_string() {
            let paper = rescore(
                template,
                p.axis,
                p.ms_limit,
                LoopGains::Pid(*template.scenario.gains.axis(p.axis)),
            );
            if !got.dominates(&paper) {
                failures.push(format!(
                    "{name}: {} at the paper gains' own Ms {:.4}: J_step {:.4}, J_reg {:.4} do not both beat the paper's {:.4}, {:.4}",
                    p.axis, p.ms_limit, got.j_step, got.j_reg, paper.j_step, paper.j_reg
                ));
            }
        }
    }
    failures
}
