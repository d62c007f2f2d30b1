//! `quadtune simulate`: fly a scenario's cases with some gains, print the
//! metrics and cost of each stepped axis and of each regulation case's axis
//! (a table, or one JSON document), and optionally write the trajectories as
//! CSV.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Result, bail};
use quadtune_sim::Trajectory;
use quadtune_tune::output::plots;
use quadtune_tune::output::simulation::{self, Report};

use crate::{inputs, output};

/// Flags of `quadtune simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario file (default: the built-in paper suite, scenarios/paper.json).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Run only this case.
    #[arg(long, value_name = "NAME")]
    case: Option<String>,
    /// Gain file to fly instead of the scenario's seed gains.
    #[arg(long, value_name = "GAINS.json")]
    gains: Option<PathBuf>,
    /// Write the trajectory CSV here (with several cases, one file each, the case name added).
    #[arg(long, value_name = "TRAJ.csv")]
    out: Option<PathBuf>,
    /// Draw each stepped axis's response (with the reference and its 2 % band) as SVG here
    /// (with several cases or axes, one file each, the case and axis added).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// Print one JSON document on stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// Fly K Monte Carlo draws of each case and print their spread (median, worst).
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    samples: Option<u64>,
    /// Seed of the Monte Carlo draws and sensor noise (default: the scenario's).
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
}

pub fn run(args: &Args) -> Result<ExitCode> {
    if args.samples.is_some() && (args.out.is_some() || args.plot.is_some()) {
        bail!("--out and --plot record one rollout per case and cannot be combined with --samples");
    }
    for path in args.out.iter().chain(&args.plot) {
        output::check_writable(path)?;
    }
    let loaded = inputs::scenario(args.scenario.as_deref())?;
    let scenario = &loaded.scenario;
    let (gains, gains_source) = inputs::gains(args.gains.as_ref(), scenario)?;
    let cases = inputs::cases(scenario, args.case.as_deref())?;
    let seed = args.seed.unwrap_or(scenario.monte_carlo.seed);
    let samples = args.samples.map(|k| k as usize);
    let several = cases.len() > 1;
    let mut write = |c: usize, trajectory: &Trajectory| -> Result<()> {
        let case = &scenario.cases[c];
        if let Some(out) = &args.out {
            let path = trajectory_path(out, &case.name, several);
            output::write_atomically(&path, |w| trajectory.write_csv(w))?;
        }
        if let Some(plot) = &args.plot {
            for step in &case.steps {
                let each = several || case.steps.len() > 1;
                let name = if case.steps.len() > 1 {
                    format!("{}-{}", case.name, step.axis)
                } else {
                    case.name.clone()
                };
                let path = trajectory_path(plot, &name, each);
                let title = format!("{}: {}, {gains_source}", case.name, step.axis);
                let svg = plots::step_response(
                    &title,
                    step.axis,
                    step.value,
                    &[("response", trajectory)],
                )?;
                output::write_atomically(&path, |w| w.write_all(svg.as_bytes()))?;
            }
        }
        Ok(())
    };
    let recording = args.out.is_some() || args.plot.is_some();
    let (outcomes, margins) = simulation::fly(
        scenario,
        &gains,
        &cases,
        samples,
        seed,
        recording.then_some(&mut write as &mut dyn FnMut(usize, &Trajectory) -> Result<()>),
    )?;
    let report = Report {
        margins: &margins,
        scenario,
        scenario_source: &loaded.source,
        gains_source: &gains_source,
        seed,
        samples,
        outcomes: &outcomes,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report.json())?);
    } else {
        print!("{}", report.table());
    }
    Ok(ExitCode::SUCCESS)
}

/// `out` itself for one file; `stem-NAME.ext` beside it for several.
fn trajectory_path(out: &Path, case: &str, several: bool) -> PathBuf {
    if !several {
        return out.to_path_buf();
    }
    let stem = out
        .file_stem()
        .map_or("trajectory".into(), |s| s.to_string_lossy());
    let name = match out.extension() {
        Some(ext) => format!("{stem}-{case}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{case}"),
    };
    out.with_file_name(name)
}
