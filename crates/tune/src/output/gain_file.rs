//! Gain files (spec sections 5-6, schema `quadtune.gains/1`): the four loops'
//! gains that quadtune writes and other tools read, with what quadtune
//! records beside them (provenance, score, assessment, convergence), all
//! typed and written and read by serde. `structure` says which controller
//! `axes` holds: `pid` (the default, so files written before the cascade
//! read as they did) or `cascade`. A reader checks `schema`, `structure`
//! and `axes` strictly; an information block that is absent, or not in
//! quadtune's shape (another tool's file), reads as `None` rather than an
//! error.

use std::collections::BTreeMap;
use std::path::Path;

use quadtune_sim::{Axis, CascadeGains, ControlGains, Error, Gains, Structure};
use quadtune_sim::{parse_json, read_text, validated};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::Value;

use crate::analysis::margins::Margins;
use crate::objective::{Param, TuningSettings};
use crate::search::Phase;
use crate::search::convex::ConvexReport;

/// The gain-file schema this version reads and writes.
pub const GAINS_SCHEMA: &str = "quadtune.gains/1";

/// A gain file, whole: `A` is what `axes` holds, read as the gains of
/// `structure` ([`GainFile::from_json`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(rename = "GainFile")]
#[schemars(extend(
    "if" = {"properties": {"structure": {"const": "cascade"}}, "required": ["structure"]},
    "then" = {"properties": {"axes": {"$ref": "#/$defs/CascadeGains"}}},
    "else" = {"properties": {"axes": {"$ref": "#/$defs/Gains"}}}
))]
pub struct GainFile<A = ControlGains> {
    /// Must be `quadtune.gains/1` ([`GAINS_SCHEMA`]).
    #[schemars(extend("const" = "quadtune.gains/1"))]
    pub schema: String,
    /// The controller `axes` is for (default `pid`).
    #[serde(default)]
    pub structure: Structure,
    /// All four loops, of `structure`; unknown fields refused.
    pub axes: A,
    /// The axes this file's producer tuned (the others keep their seed gains).
    #[serde(default)]
    pub tuned: Vec<Axis>,
    /// How the gains were found.
    #[serde(
        default,
        deserialize_with = "lenient",
        skip_serializing_if = "Option::is_none"
    )]
    pub provenance: Option<Provenance>,
    /// The gains scored beside the paper's, on the same cases and draws.
    #[serde(
        default,
        deserialize_with = "lenient",
        skip_serializing_if = "Option::is_none"
    )]
    pub score: Option<ScoreRecord>,
    /// Stability and margins of the gains at hover.
    #[serde(
        default,
        deserialize_with = "lenient",
        skip_serializing_if = "Option::is_none"
    )]
    pub assessment: Option<AssessmentRecord>,
    /// Each tuned axis's search, phase by phase.
    #[serde(
        default,
        deserialize_with = "lenient",
        skip_serializing_if = "Option::is_none"
    )]
    pub convergence: Option<BTreeMap<Axis, Vec<Phase>>>,
}

/// How the gains were found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Provenance {
    /// `quadtune VERSION`.
    pub tool: String,
    /// The search's name (`pso+nm`, `convex`, ...).
    pub method: String,
    /// Seed of its random numbers.
    pub seed: u64,
    /// Where the scenario came from (a path, or a built-in suite's name).
    pub scenario: String,
    /// The scenario's `name`.
    pub scenario_name: String,
    /// Where the seed gains came from.
    pub seed_gains: String,
    /// The plant file the scenario flew (`optimize --plant`), as given,
    /// where the scenario file does not name it itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<String>,
    /// Rollouts the run was allowed.
    pub budget: usize,
    /// Rollouts it flew.
    pub evaluations: usize,
    /// Stopped early on request.
    pub interrupted: bool,
    /// The objective's settings.
    pub settings: TuningSettings,
    /// Parameters held fixed, by name.
    #[serde(with = "fixed_map")]
    #[schemars(with = "BTreeMap<String, f64>")]
    pub fixed: Vec<(Param, f64)>,
    /// Each tuned axis's search.
    pub searches: BTreeMap<Axis, SearchRecord>,
}

/// One axis's search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SearchRecord {
    /// Rollouts it flew.
    pub rollouts: usize,
    /// How each stage and run ended, one line each.
    pub termination: Vec<String>,
    /// Stopped early on request.
    pub interrupted: bool,
    /// The convex design it started from, if any.
    pub convex: Option<ConvexReport>,
    /// Why it was not searched, if it was not (no feasible convex start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<String>,
}

/// The gains scored beside the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ScoreRecord {
    /// Tuning draws per case.
    pub draws: usize,
    /// The sum over the axes of their cost (penalties left out).
    pub cost: f64,
    /// The same for the paper gains.
    pub paper_cost: f64,
    /// The sum of the axes' penalties.
    pub penalty: f64,
    /// The same for the paper gains.
    pub paper_penalty: f64,
    /// Every axis some case measures.
    pub axes: BTreeMap<Axis, AxisScoreRecord>,
}

/// One axis's score, the paper gains' beside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct AxisScoreRecord {
    /// Whether the file tuned this axis.
    pub tuned: bool,
    /// J_step + J_reg over the tuning draws, penalties left out (spec 4d).
    pub cost: f64,
    /// The paper gains' cost.
    pub paper_cost: f64,
    /// cost / paper_cost.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub ratio: f64,
    /// J_step.
    pub step_cost: f64,
    /// The paper gains' J_step.
    pub paper_step_cost: f64,
    /// J_reg, if a case regulates the axis.
    pub regulation_cost: Option<f64>,
    /// The paper gains' J_reg.
    pub paper_regulation_cost: Option<f64>,
    /// Robustness and box penalties, beside the cost.
    pub penalty: f64,
    /// The paper gains' penalties.
    pub paper_penalty: f64,
    /// Ms, the worst over the tuning draws.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub ms: f64,
    /// The paper gains' Ms.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub paper_ms: f64,
    /// Phase margin [deg], the worst over the tuning draws.
    pub phase_margin_deg: Option<f64>,
    /// The paper gains' phase margin.
    pub paper_phase_margin_deg: Option<f64>,
    /// Motor noise [% of full scale] (spec 7f), on a suite with gyro noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_pct: Option<f64>,
    /// The paper gains' motor noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_noise_pct: Option<f64>,
    /// The step case: nominal cost, spread and metrics.
    pub step: Option<ResponseRecord>,
    /// The paper gains' step case.
    pub paper_step: Option<ResponseRecord>,
    /// The regulation case.
    pub regulation: Option<ResponseRecord>,
    /// The paper gains' regulation case.
    pub paper_regulation: Option<ResponseRecord>,
    /// The seed gains' cost, when they are not the paper's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_cost: Option<f64>,
    /// The seed gains' penalties, when they are not the paper's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_penalty: Option<f64>,
}

/// One response of one axis: the nominal rollout's cost and metrics, and the
/// spread of the cost over the suite's own draws (null without them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ResponseRecord {
    /// The nominal vehicle's cost.
    pub nominal: f64,
    /// The median over the suite's draws.
    pub median: Option<f64>,
    /// The worst over them.
    pub worst: Option<f64>,
    /// The nominal metrics, by their spec-6 keys (the step keys, or the
    /// regulation keys), with `missing` reasons.
    pub metrics: Value,
}

/// Stability and margins at hover.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct AssessmentRecord {
    /// Stable in continuous and in sampled time.
    pub stable: bool,
    /// The continuous-time closed loop's verdict.
    pub continuous_stable: bool,
    /// The sampled closed loop's verdict.
    pub discrete_stable: bool,
    /// Each loop's margins.
    pub axes: BTreeMap<Axis, Margins>,
}

impl GainFile {
    /// Reads, parses and validates a gain file.
    pub fn from_file(path: &Path) -> Result<GainFile, Error> {
        GainFile::from_json(&read_text(path)?, path)
    }

    /// Parses and validates gain-file JSON; `origin` names it in errors.
    /// `axes` is read as the gains of `structure`, so that an error names
    /// the field of the structure the file says it holds.
    pub fn from_json(text: &str, origin: &Path) -> Result<GainFile, Error> {
        let structure = serde_json::from_str::<StructureOnly>(text)
            .map(|s| s.structure)
            .unwrap_or_default();
        let file: GainFile = match structure {
            Structure::Pid => parse_json::<GainFile<Gains>>(text, origin, GAINS_SCHEMA)?
                .with_axes(ControlGains::Pid),
            Structure::Cascade => parse_json::<GainFile<CascadeGains>>(text, origin, GAINS_SCHEMA)?
                .with_axes(ControlGains::Cascade),
        };
        file.validated(origin)
    }

    /// The file if its gains are valid, else every problem with them,
    /// under `axes` and naming `origin` (the file they were read from).
    pub fn validated(self, origin: &Path) -> Result<GainFile, Error> {
        let mut problems = quadtune_sim::Problems::default();
        self.axes.validate("axes", &mut problems);
        validated(self, origin, problems)
    }

    /// The file as it is written: pretty JSON and a newline.
    pub fn to_text(&self) -> String {
        serde_json::to_string_pretty(self).expect("a gain file serialises") + "\n"
    }
}

impl<A> GainFile<A> {
    fn with_axes<B>(self, f: impl FnOnce(A) -> B) -> GainFile<B> {
        GainFile {
            schema: self.schema,
            structure: self.structure,
            axes: f(self.axes),
            tuned: self.tuned,
            provenance: self.provenance,
            score: self.score,
            assessment: self.assessment,
            convergence: self.convergence,
        }
    }
}

/// The one field [`GainFile::from_json`] reads first (a malformed one is
/// left for the full parse to name).
#[derive(Deserialize)]
struct StructureOnly {
    #[serde(default)]
    structure: Structure,
}

/// An information block in quadtune's shape, or `None`.
fn lenient<'de, D: Deserializer<'de>, T: serde::de::DeserializeOwned>(
    d: D,
) -> Result<Option<T>, D::Error> {
    let v = Value::deserialize(d)?;
    Ok(serde_json::from_value(v).ok())
}

/// A number, or NaN where the writer had no finite one (JSON's null).
pub(crate) fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Fixed parameters as a map from name to value, in the order given.
mod fixed_map {
    use serde::ser::SerializeMap;
    use serde::{Deserialize, Deserializer, Serializer};

    use crate::objective::Param;

    pub fn serialize<S: Serializer>(v: &[(Param, f64)], s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(v.len()))?;
        for (p, x) in v {
            m.serialize_entry(p.name(), x)?;
        }
        m.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<(Param, f64)>, D::Error> {
        let m = serde_json::Map::deserialize(d)?;
        m.into_iter()
            .map(|(k, v)| {
                let p = Param::from_name(&k)
                    .ok_or_else(|| serde::de::Error::custom(format!("unknown parameter {k:?}")))?;
                let x = v
                    .as_f64()
                    .ok_or_else(|| serde::de::Error::custom(format!("{k}: not a number")))?;
                Ok((p, x))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: &str = r#"{
      "schema": "quadtune.gains/1",
      "axes": {
        "roll":     {"kp": 1.0, "ki": 0.01, "kd": 1.2, "n": 100.0, "b": 1.0, "c": 1.0},
        "pitch":    {"kp": 1.0, "ki": 0.01, "kd": 1.0, "n": 100.0, "b": 1.0, "c": 1.0},
        "yaw":      {"kp": 0.8, "ki": 0.01, "kd": 1.1, "n": 100.0, "b": 1.0, "c": 1.0},
        "altitude": {"kp": 3.0, "ki": 0.85, "kd": 3.0, "n": 100.0, "b": 1.0, "c": 1.0}
      },
      "tuned": ["roll"],
      "provenance": {"tool": "quadtune 0.1.0", "method": "pso+nm"},
      "score": {"cost": 0.42}
    }"#;

    #[test]
    fn the_spec_example_reads_as_table_2() {
        let f = GainFile::from_json(PAPER, Path::new("g.json")).unwrap();
        assert_eq!(f.axes, ControlGains::Pid(Gains::PAPER));
        assert_eq!(f.structure, Structure::Pid);
        assert_eq!(f.tuned, vec![Axis::Roll]);
        // Another tool's information blocks: read as absent, not refused.
        assert!(f.provenance.is_none() && f.score.is_none());
    }

    #[test]
    fn an_unknown_field_inside_an_axis_is_refused_with_its_path() {
        let text = PAPER.replace(r#""kd": 1.2,"#, r#""kd": 1.2, "kf": 3,"#);
        let err = GainFile::from_json(&text, Path::new("g.json"))
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("g.json: axes.roll.kf: unknown field `kf`"),
            "{err}"
        );
    }

    #[test]
    fn negative_gains_and_an_unknown_schema_are_refused() {
        let text = PAPER.replace(r#""kp": 0.8"#, r#""kp": -0.8"#);
        let err = GainFile::from_json(&text, Path::new("g.json"))
            .unwrap_err()
            .to_string();
        assert_eq!(err, "g.json: axes.yaw.kp: must be >= 0, got -0.8");
        let text = PAPER.replace("quadtune.gains/1", "quadtune.gains/2");
        let err = GainFile::from_json(&text, Path::new("g.json"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("schema: expected \"quadtune.gains/1\""),
            "{err}"
        );
    }

    /// A cascade file reads as the cascade's gains, is written back the
    /// same, and is read strictly as what its `structure` says: PID fields
    /// in a cascade file, or cascade fields in a file without `structure`
    /// (a PID file), are refused with their path.
    #[test]
    fn a_cascade_file_reads_by_its_structure() {
        let cascade =
            quadtune_sim::CascadeGains::mapped_pid(&Gains::PAPER, &quadtune_sim::Vehicle::PAPER);
        let file = GainFile {
            schema: GAINS_SCHEMA.into(),
            structure: Structure::Cascade,
            axes: ControlGains::Cascade(cascade),
            tuned: vec![],
            provenance: None,
            score: None,
            assessment: None,
            convergence: None,
        };
        let text = file.to_text();
        assert!(text.contains("\"structure\": \"cascade\""), "{text}");
        let read = GainFile::from_json(&text, Path::new("c.json")).unwrap();
        assert_eq!(read, file);
        let err = |text: &str| {
            GainFile::from_json(text, Path::new("c.json"))
                .unwrap_err()
                .to_string()
        };
        let as_pid = text.replace("\"structure\": \"cascade\",", "");
        assert!(
            err(&as_pid).starts_with("c.json: axes.roll.outer_p: unknown field `outer_p`"),
            "{}",
            err(&as_pid)
        );
        let pid_in_cascade = PAPER.replace("\"axes\"", "\"structure\": \"cascade\", \"axes\"");
        assert!(
            err(&pid_in_cascade).starts_with("c.json: axes.roll.kp: unknown field `kp`"),
            "{}",
            err(&pid_in_cascade)
        );
        let unknown = PAPER.replace("\"axes\"", "\"structure\": \"lqr\", \"axes\"");
        assert!(
            err(&unknown).starts_with("c.json: structure: unknown variant `lqr`"),
            "{}",
            err(&unknown)
        );
        let negative = text.replacen("\"int_lim\": 0.3", "\"int_lim\": -0.3", 1);
        assert_eq!(
            err(&negative),
            "c.json: axes.roll.int_lim: must be >= 0, got -0.3"
        );
    }
}
