//! Loading what a command reads: the scenario (a file, or a built-in suite:
//! the paper's for `simulate`, `assess` and `bench`, the flight suite for
//! `optimize` and `front`) and the gains (a gain file, or the scenario's
//! seed gains).

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use quadtune_sim::{
    CascadeGains, ControlGains, Scenario, Structure, flight_scenario, paper_scenario,
};
use quadtune_tune::output::gain_file::GainFile;

/// A scenario and where it came from.
pub struct LoadedScenario {
    /// The scenario, validated.
    pub scenario: Scenario,
    /// `built-in paper suite` or the file's path, for output and provenance.
    pub source: String,
    /// The file, or the built-in suite's path in the repository: what error
    /// messages about the scenario name.
    pub origin: PathBuf,
}

impl LoadedScenario {
    /// The scenario's `tuning` block (defaults where absent), validated.
    pub fn tuning_settings(&self) -> Result<quadtune_tune::objective::TuningSettings> {
        Ok(quadtune_tune::objective::TuningSettings::of(
            &self.scenario,
            &self.origin,
        )?)
    }
}

/// A suite compiled into the binary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BuiltIn {
    /// `scenarios/paper.json`: the paper's experiment.
    Paper,
    /// `scenarios/flight.json`: the flight objective of spec 4d.
    Flight,
}

impl BuiltIn {
    /// The suite.
    pub fn scenario(self) -> Scenario {
        match self {
            BuiltIn::Paper => paper_scenario(),
            BuiltIn::Flight => flight_scenario(),
        }
    }

    /// How provenance names it.
    pub fn source(self) -> &'static str {
        match self {
            BuiltIn::Paper => "built-in paper suite",
            BuiltIn::Flight => "built-in flight suite",
        }
    }

    /// Its file in the repository.
    pub fn path(self) -> &'static str {
        match self {
            BuiltIn::Paper => "scenarios/paper.json",
            BuiltIn::Flight => "scenarios/flight.json",
        }
    }

    /// The built-in suite a provenance string names, if any.
    pub fn named(source: &str) -> Option<BuiltIn> {
        [BuiltIn::Paper, BuiltIn::Flight]
            .into_iter()
            .find(|b| b.source() == source)
    }
}

/// The scenario at `path`, or the built-in paper suite.
pub fn scenario(path: Option<&Path>) -> Result<LoadedScenario> {
    scenario_or(path, BuiltIn::Paper)
}

/// The scenario at `path`, or the built-in suite `default`.
pub fn scenario_or(path: Option<&Path>, default: BuiltIn) -> Result<LoadedScenario> {
    Ok(match path {
        Some(p) => LoadedScenario {
            scenario: Scenario::from_file(p)?,
            source: p.display().to_string(),
            origin: p.to_path_buf(),
        },
        None => LoadedScenario {
            scenario: default.scenario(),
            source: default.source().to_string(),
            origin: PathBuf::from(default.path()),
        },
    })
}

/// `loaded` flying the plant file `plant` (`--plant`), if one is given:
/// the scenario's vehicle with the identified axes, and the log's gains
/// as seed and baseline. On a scenario whose file names a plant of its
/// own, this one's trusted axes, filters and gains replace that one's.
pub fn with_plant(loaded: LoadedScenario, plant: Option<&Path>) -> Result<LoadedScenario> {
    let Some(plant) = plant else {
        return Ok(loaded);
    };
    let scenario = loaded.scenario.flying_plant_at(plant, &loaded.origin)?;
    Ok(LoadedScenario { scenario, ..loaded })
}

/// The gains of a gain file, or the scenario's seed gains (of its
/// `controller.structure`); and a label.
pub fn gains(path: Option<&PathBuf>, scenario: &Scenario) -> Result<(ControlGains, String)> {
    seed_gains(path, None, scenario)
}

/// The seed gains of `optimize` and `front`: of the structure `asked`
/// (`--structure`), else the seed file's, else the scenario's. A one-loop
/// seed file seeds the cascade mapped ([`CascadeGains::mapped_pid`]); a
/// cascade cannot seed a one-loop PID.
pub fn seed_gains(
    path: Option<&PathBuf>,
    asked: Option<&str>,
    scenario: &Scenario,
) -> Result<(ControlGains, String)> {
    let asked = asked.map(|s| Structure::from_name(s).expect("clap checked the structure"));
    // A one-loop PID without P or D has no cascade counterpart.
    let refuse = |unmappable: Vec<(quadtune_sim::Axis, String)>,
                  flag: &str,
                  field: &str|
     -> Result<()> {
        let lines: Vec<String> = unmappable
            .into_iter()
            .map(|(axis, why)| {
                format!(
                    "{flag}: {field}.{}: {why}; seed the cascade with cascade gains, or tune the pid structure",
                    axis.name()
                )
            })
            .collect();
        if lines.is_empty() {
            Ok(())
        } else {
            bail!("{}", lines.join("\n"))
        }
    };
    let Some(p) = path else {
        let structure = asked.unwrap_or(scenario.controller.structure);
        refuse(
            scenario.unmappable_seed(structure),
            "--structure cascade",
            "the scenario's gains",
        )?;
        let label = match structure == scenario.controller.structure {
            true => "the scenario's seed gains".to_string(),
            false => format!("the scenario's seed gains of the {structure}"),
        };
        return Ok((scenario.seed_gains_of(structure), label));
    };
    let file = GainFile::from_file(p)?.axes;
    let label = p.display().to_string();
    Ok(match (file, asked.unwrap_or(file.structure())) {
        (ControlGains::Pid(g), Structure::Cascade) => {
            refuse(
                CascadeGains::unmappable(&g),
                "--seed-gains",
                &format!("{label}: axes"),
            )?;
            (
                ControlGains::Cascade(CascadeGains::mapped_pid(&g, &scenario.vehicle)),
                format!("{label}, mapped onto the cascade"),
            )
        }
        (ControlGains::Cascade(_), Structure::Pid) => bail!(
            "--seed-gains: {label} holds cascade gains, which do not seed a one-loop PID; seed it from a pid gain file, or tune the cascade (--structure cascade)"
        ),
        (g, _) => (g, label),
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
