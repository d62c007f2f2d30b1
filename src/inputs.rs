//! Loading what a command reads: the scenario (a file, or the built-in paper
//! suite) and the gains (a gain file, or the scenario's seed gains).

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use quadtune_sim::{Gains, Scenario, paper_scenario};
use quadtune_tune::gains::GainFile;

/// A scenario and where it came from.
pub struct LoadedScenario {
    /// The scenario, validated.
    pub scenario: Scenario,
    /// `built-in paper suite` or the file's path, for output and provenance.
    pub source: String,
}

/// The scenario at `path`, or the built-in paper suite.
pub fn scenario(path: Option<&Path>) -> Result<LoadedScenario> {
    Ok(match path {
        Some(p) => LoadedScenario {
            scenario: Scenario::from_file(p)?,
            source: p.display().to_string(),
        },
        None => LoadedScenario {
            scenario: paper_scenario(),
            source: "built-in paper suite".to_string(),
        },
    })
}

/// The gains of a gain file, or the scenario's seed gains; and a label.
pub fn gains(path: Option<&PathBuf>, scenario: &Scenario) -> Result<(Gains, String)> {
    Ok(match path {
        Some(p) => (GainFile::from_file(p)?.axes, p.display().to_string()),
        None => (scenario.gains, "the scenario's seed gains".to_string()),
    })
}

/// Indices of the cases to run: the one named, or all.
pub fn cases(scenario: &Scenario, name: Option<&str>) -> Result<Vec<usize>> {
    match name {
        None => Ok((0..scenario.cases.len()).collect()),
        Some(name) => match scenario.cases.iter().position(|c| c.name == name) {
            Some(i) => Ok(vec![i]),
            None => {
                let known: Vec<&str> = scenario.cases.iter().map(|c| c.name.as_str()).collect();
                bail!(
                    "--case: no case {name:?} in scenario {:?}; it has {}",
                    scenario.name,
                    known.join(", ")
                )
            }
        },
    }
}
