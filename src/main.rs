//! The `quadtune` command: glue between the command line and the libraries.
//! Flags are parsed here, the work is done by quadtune-sim and quadtune-tune.
//! Every error is bad input (a file, a field, a flag) and exits with status 2.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod assess;
mod inputs;
mod output;
mod simulate;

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
    /// Linearise at hover: closed-loop eigenvalues, modes and margins per axis (exit 1 if unstable).
    Assess(assess::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(&args),
        Command::Assess(args) => assess::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("quadtune: error: {err:#}");
            ExitCode::from(2)
        }
    }
}
