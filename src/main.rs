//! The `quadtune` command: glue between the command line and the libraries.
//! Flags are parsed here, the work is done by quadtune-sim and quadtune-tune.
//! Every error is bad input (a file, a field, a flag) and exits with status 2.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};

mod assess;
mod bench;
mod front;
mod identify;
mod inputs;
mod optimize;
mod output;
mod report;
mod serve;
mod simulate;
mod stacks;
mod sweep;

/// PID auto-tuning for quadcopters: simulate, assess and optimise the roll,
/// pitch, yaw and altitude loops of the paper's quadrotor or your own.
#[derive(Debug, Parser)]
#[command(name = "quadtune", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fly a scenario's cases and print each stepped axis's metrics and cost.
    Simulate(simulate::Args),
    /// Tune loops and write a gain file (Ctrl-C stops and keeps the best so far).
    Optimize(optimize::Args),
    /// Tune each axis under a series of Ms limits: the robustness/performance front (JSON and SVG).
    Front(front::Args),
    /// Re-score every gain file of a directory against the paper gains: REPORT.md and plots (--check: CI gate).
    Report(report::ReportArgs),
    /// Two gain files side by side on one suite.
    Compare(report::CompareArgs),
    /// Linearise at hover: closed-loop eigenvalues, modes and margins per axis (exit 1 if unstable).
    Assess(assess::Args),
    /// Throughput of the simulator and the tuner on a scenario (--json for machines).
    Bench(bench::Args),
    /// Write a cascade gain file as PX4 (.params) or ArduPilot (.parm) parameters.
    Export(stacks::ExportArgs),
    /// Read a PX4 or ArduPilot parameter file back into a cascade gain file.
    Import(stacks::ImportArgs),
    /// Identify the rate plants of a PX4 flight log (.ulg): the plant file optimize --plant flies.
    Identify(identify::Args),
    /// Fly one shard of a sweep plan (index from --shard or the array-job engine) and write it as JSON lines.
    Sweep(sweep::SweepArgs),
    /// Check a sweep's shard files (one plan, each item once) and merge them: summary and gain files.
    Merge(sweep::MergeArgs),
    /// Serve tuning jobs over HTTP (JSON API under /v1, a page at /), kept in SQLite across restarts.
    Serve(serve::Args),
    /// Print the JSON Schema of a file contract (the committed copies are in schemas/).
    Schema(SchemaArgs),
}

/// Flags of `quadtune schema`.
#[derive(Debug, clap::Args)]
struct SchemaArgs {
    /// Which contract.
    #[arg(value_parser = ["gains", "scenario", "front", "plant", "sweep", "sweep-result"])]
    kind: String,
}

/// Prints one schema on stdout.
fn schema(args: &SchemaArgs) -> anyhow::Result<ExitCode> {
    let file = format!("quadtune.{}-1.schema.json", args.kind);
    let (_, text) = quadtune_tune::output::schemas()
        .into_iter()
        .chain(quadtune_sweep::schemas())
        .find(|(name, _)| *name == file)
        .expect("clap checked the kind");
    print!("{text}");
    Ok(ExitCode::SUCCESS)
}

/// Set by the first Ctrl-C: searches stop at their next iteration and keep the
/// best so far. A second Ctrl-C exits at once; every output is written through
/// a temporary file and a rename, so nothing is left half-written.
fn interrupt_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let seen = flag.clone();
    let installed = ctrlc::set_handler(move || {
        if seen.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\nquadtune: stopping after this iteration (Ctrl-C again to quit now)");
    });
    if let Err(e) = installed {
        eprintln!("quadtune: warning: Ctrl-C will not save the best gains: {e}");
    }
    flag
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(&args),
        Command::Assess(args) => assess::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Report(args) => report::run_report(&args),
        Command::Compare(args) => report::run_compare(&args),
        Command::Optimize(args) => optimize::run(&args, interrupt_flag()),
        Command::Front(args) => front::run(&args, interrupt_flag()),
        Command::Export(args) => stacks::run_export(&args),
        Command::Import(args) => stacks::run_import(&args),
        Command::Identify(args) => identify::run(&args),
        Command::Sweep(args) => sweep::run_sweep(&args),
        Command::Merge(args) => sweep::run_merge(&args),
        Command::Serve(args) => serve::run(&args),
        Command::Schema(args) => schema(&args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("quadtune: error: {err:#}");
            ExitCode::from(exit::of(&err))
        }
    }
}

/// The exit codes (docs/commands.md, "Exit codes"): an array-job engine
/// retries 3 and not 2.
pub(crate) mod exit {
    /// A check failed, or `assess` found the gains unstable.
    pub const VERDICT: u8 = 1;
    /// Bad input: a flag, a file's contents, a request; a retry fails alike.
    pub const BAD_INPUT: u8 = 2;
    /// A file that cannot be read or written, an address that cannot be
    /// bound, the job store: the machine's state, worth a retry.
    pub const IO: u8 = 3;
    /// The search or plotting machinery failed: a bug to report.
    pub const INTERNAL: u8 = 4;

    /// The code of `err`, from the first cause in its chain that says.
    pub fn of(err: &anyhow::Error) -> u8 {
        for cause in err.chain() {
            if let Some(e) = cause.downcast_ref::<quadtune_sim::Error>() {
                return input(e);
            }
            if let Some(e) = cause.downcast_ref::<quadtune_tune::Error>() {
                use quadtune_tune::Error as E;
                match e {
                    E::Input(e) => return input(e),
                    E::Search(_) | E::Plot(_) => return INTERNAL,
                    E::Invalid(_) | E::Content(_) => return BAD_INPUT,
                    // Said of an axis or a file: the cause is next in the chain.
                    _ => continue,
                }
            }
            if let Some(e) = cause.downcast_ref::<quadtune_service::StartError>() {
                return match e {
                    quadtune_service::StartError::Exposed(_)
                    | quadtune_service::StartError::Named(_) => BAD_INPUT,
                    _ => IO,
                };
            }
            if let Some(e) = cause.downcast_ref::<quadtune_sweep::MergeError>() {
                return match e {
                    quadtune_sweep::MergeError::Read { .. } => IO,
                    _ => BAD_INPUT,
                };
            }
            if cause.is::<std::io::Error>() {
                return IO;
            }
        }
        BAD_INPUT
    }

    fn input(e: &quadtune_sim::Error) -> u8 {
        match e {
            quadtune_sim::Error::Io { .. } => IO,
            _ => BAD_INPUT,
        }
    }
}
