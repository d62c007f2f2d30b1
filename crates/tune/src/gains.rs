//! Gain files (spec sections 5-6, schema `quadtune.gains/1`): the four loops'
//! gains that quadtune writes and other tools read. A reader checks `schema`
//! and `axes` strictly and ignores the information blocks it does not use.

use std::path::Path;

use quadtune_sim::error::{parse_json, read_text, validated};
use quadtune_sim::{Axis, Error, Gains};
use serde::Deserialize;

/// The gain-file schema this version reads and writes.
pub const GAINS_SCHEMA: &str = "quadtune.gains/1";

/// What a reader takes from a gain file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct GainFile {
    /// Must be [`GAINS_SCHEMA`].
    pub schema: String,
    /// All four loops; unknown fields refused.
    pub axes: Gains,
    /// The axes this file's producer tuned (the others keep their seed gains).
    #[serde(default)]
    pub tuned: Vec<Axis>,
}

impl GainFile {
    /// Reads, parses and validates a gain file.
    pub fn from_file(path: &Path) -> Result<GainFile, Error> {
        GainFile::from_json(&read_text(path)?, path)
    }

    /// Parses and validates gain-file JSON; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &Path) -> Result<GainFile, Error> {
        let file: GainFile = parse_json(text, origin, GAINS_SCHEMA)?;
        let mut problems = quadtune_sim::Problems::default();
        file.axes.validate("axes", &mut problems);
        validated(file, origin, problems)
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
        assert_eq!(f.axes, Gains::PAPER);
        assert_eq!(f.tuned, vec![Axis::Roll]);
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
}
