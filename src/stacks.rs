//! `quadtune export` and `quadtune import`: cascade gain files to and from
//! the flight stacks' own parameter files (PX4's QGroundControl `.params`,
//! ArduPilot's `.parm`), through `quadtune-px4` and `quadtune-ardupilot`.
//! Values outside a stack's documented range are warned on stderr by name;
//! an import counts on stderr the parameters quadtune does not model.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, anyhow, bail};
use quadtune_sim::{CascadeGains, ControlGains, Scenario, Structure};
use quadtune_tune::output::gain_file::{GAINS_SCHEMA, GainFile};

use crate::{inputs, output};

/// Flags of `quadtune export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// A cascade gain file (`structure: cascade`).
    #[arg(value_name = "GAINS.json")]
    gains: PathBuf,
    /// Which stack's parameter file to write.
    #[arg(long, value_parser = ["px4", "ardupilot"])]
    format: String,
    /// The vehicle's scenario, for its hover thrust (default: the one the
    /// gain file was tuned on, else the built-in flight suite).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Write here (atomically) instead of stdout.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

/// Flags of `quadtune import`.
#[derive(Debug, clap::Args)]
pub struct ImportArgs {
    /// A PX4 `.params` or ArduPilot `.parm` file (a whole vehicle dump will do).
    #[arg(value_name = "FILE")]
    file: PathBuf,
    /// Which stack wrote it.
    #[arg(long, value_parser = ["px4", "ardupilot"])]
    format: String,
    /// The vehicle's scenario (gravity, and what the gain file is scored on).
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// The gain file to write.
    #[arg(long, value_name = "GAINS.json")]
    out: PathBuf,
}

/// The cascade gains of a gain file, or why it has none.
fn cascade_of(path: &Path, file: &GainFile) -> Result<CascadeGains> {
    match file.axes {
        ControlGains::Cascade(g) => Ok(g),
        ControlGains::Pid(_) => bail!(
            "{}: structure pid: one-loop PID gains act on the angle, and PX4 and ArduPilot fly a \
             cascade (angle P, then a rate PID), so they have no parameters to go to; tune the \
             cascade from them and export that: quadtune optimize --axis all --structure cascade \
             --seed-gains {}",
            path.display(),
            path.display()
        ),
    }
}

/// The parameter file of the cascade gain file `file` (read from `path`)
/// in `format` (`px4` or `ardupilot`) for `scenario`'s vehicle, and the
/// range warnings: what `export` writes, and what `report --check` holds
/// the committed exports to.
pub fn export_text(
    path: &Path,
    file: &GainFile,
    scenario: &Scenario,
    format: &str,
) -> Result<(String, Vec<String>)> {
    let gains = cascade_of(path, file)?;
    let vehicle = &scenario.vehicle;
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let comment = format!(
        "quadtune {} export of {name} for {format} (scenario {})",
        env!("CARGO_PKG_VERSION"),
        scenario.name
    );
    let refused = |e: String| anyhow!("{}: {e}", path.display());
    Ok(match format {
        "px4" => {
            let e = quadtune_px4::export(&gains, vehicle, &scenario.controller).map_err(refused)?;
            let text = quadtune_px4::ParamFile::of(&e.params).to_text(&comment);
            (text, e.warnings)
        }
        _ => {
            let e = quadtune_ardupilot::export(&gains, vehicle, &scenario.controller)
                .map_err(refused)?;
            let text = quadtune_ardupilot::ParmFile::of(&e.params).to_text(&comment);
            (text, e.warnings)
        }
    })
}

pub fn run_export(args: &ExportArgs) -> Result<ExitCode> {
    let file = GainFile::from_file(&args.gains)?;
    cascade_of(&args.gains, &file)?;
    let scenario = match &args.scenario {
        Some(p) => Scenario::from_file(p)?,
        None => {
            let named =
                crate::report::gain_file_scenario(&args.gains, &file, inputs::BuiltIn::Flight);
            (*named?.0).clone()
        }
    };
    let (text, warnings) = export_text(&args.gains, &file, &scenario, &args.format)?;
    for w in &warnings {
        eprintln!("quadtune: warning: {w}");
    }
    match &args.out {
        Some(out) => {
            output::write_atomically(out, |w| w.write_all(text.as_bytes()))
                .with_context(|| "writing the parameter file")?;
            println!("wrote {}", out.display());
        }
        None => print!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}

pub fn run_import(args: &ImportArgs) -> Result<ExitCode> {
    let scenario = Scenario::from_file(&args.scenario)?;
    output::check_writable(&args.out)?;
    let text = quadtune_sim::read_text(&args.file)?;
    let path = &args.file;
    let (gains, unmodelled) = match args.format.as_str() {
        "px4" => {
            let f = quadtune_px4::ParamFile::parse(&text, path)?;
            let g = quadtune_px4::import(&f, path, scenario.vehicle.gravity_m_s2)?;
            for w in
                quadtune_px4::import_warnings(&f, path, scenario.controller.yaw_torque_cutoff_hz)
            {
                eprintln!("quadtune: warning: {w}");
            }
            (g, f.unmodelled())
        }
        _ => {
            let f = quadtune_ardupilot::ParmFile::parse(&text, path)?;
            (quadtune_ardupilot::import(&f, path)?, f.unmodelled())
        }
    };
    if unmodelled > 0 {
        eprintln!(
            "quadtune: {}: {unmodelled} parameters quadtune does not model, skipped",
            path.display()
        );
    }
    // The checks a gain file's reader makes, naming the parameter file.
    let file = GainFile {
        schema: GAINS_SCHEMA.into(),
        structure: Structure::Cascade,
        axes: ControlGains::Cascade(gains),
        tuned: Vec::new(),
        provenance: None,
        score: None,
        assessment: None,
        convergence: None,
    }
    .validated(path)?;
    let text = file.to_text();
    output::write_atomically(&args.out, |w| w.write_all(text.as_bytes()))
        .with_context(|| "writing the gain file")?;
    println!("wrote {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
