//! `quadtune bench`: the hot path's throughput on a scenario (the flight
//! suite, `optimize`'s default, unless named), printed as a table or as
//! JSON. Progress goes to stderr.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, anyhow};
use quadtune_tune::bench;
use quadtune_tune::search::Method;

use crate::inputs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario file (default: the built-in flight suite, scenarios/flight.json).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Print the figures as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Rollouts per timing block of the single-rollout figures.
    #[arg(long, default_value_t = 100, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100_000))]
    rollouts: u64,
    /// Threads of the parallel figures (default: every core).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1024))]
    threads: Option<u64>,
    /// Skip the whole tuning run, the longest figure.
    #[arg(long)]
    no_optimize: bool,
    /// The tuning run's draws for a suite without Monte Carlo draws, as
    /// optimize's flag: FRACTION:DRAWS or off (default: the scenario's).
    #[arg(long, value_name = "F:N|off")]
    neighbourhood: Option<String>,
}

/// Duration of the long rollout of the memory figure [s].
const LONG_ROLLOUT_S: f64 = 1000.0;

pub fn run(args: &Args) -> Result<ExitCode> {
    let loaded = inputs::scenario_or(args.scenario.as_deref(), inputs::BuiltIn::Flight)?;
    let scenario = &loaded.scenario;
    // The tuning block is read before anything is timed, so that a bad one
    // fails at once.
    let settings = crate::optimize::settings(
        loaded.tuning_settings()?,
        &crate::optimize::SettingFlags {
            neighbourhood: args.neighbourhood.as_deref(),
            ..Default::default()
        },
    )?;
    let threads = match args.threads {
        Some(t) => t as usize,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    if threads < 2 {
        eprintln!("quadtune: bench: one thread only, so parallel efficiency is 1 by definition");
    }
    let n = args.rollouts as usize;
    let reps = 5;

    note("one rollout: straightforward, fast, and batched");
    let rollout = bench::rollout(scenario, 0, &scenario.gains, n, reps);
    note("one rollout batched, the flight stack's gyro noise, filters and delay on and off");
    let flight_stack = bench::flight_stack(scenario, 0, n, reps);
    note("batches of 64 and 1,024 rollouts on 1 thread and on all");
    let parallel: Vec<_> = [64, 1024]
        .into_iter()
        .map(|k| bench::parallel(scenario, k, threads, if k < 256 { 10 } else { 3 }))
        .collect();
    note("one candidate on every case and draw");
    let candidate = bench::candidate(scenario, 3);
    note("peak memory of a short and a 1,000 s rollout");
    let memory = bench::memory(scenario, 0, LONG_ROLLOUT_S);
    let optimize = if args.no_optimize {
        None
    } else {
        let mut runs = Vec::new();
        for method in [Method::CmaesThenNelderMead, Method::SwarmThenNelderMead] {
            note(&format!(
                "optimize --axis all --method {} at the default budget",
                method.name()
            ));
            runs.push(
                bench::optimize(scenario, &loaded.source, settings, method)
                    .map_err(|e| anyhow!("optimize: {e}"))?,
            );
        }
        Some(runs)
    };
    let report = bench::BenchReport {
        schema: "quadtune.bench/1",
        scenario: scenario.name.clone(),
        instruction_set: bench::instruction_set(),
        threads,
        rollout,
        flight_stack,
        parallel,
        candidate,
        memory,
        optimize,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", table(&report));
    }
    Ok(ExitCode::SUCCESS)
}

fn note(what: &str) {
    eprintln!("quadtune: bench: {what}");
}

fn table(r: &bench::BenchReport) -> String {
    let ro = &r.rollout;
    let mut out = format!(
        "scenario {}, {}, {} threads\n\n",
        r.scenario, r.instruction_set, r.threads
    );
    out += &format!(
        "one rollout ({}, {} steps, metrics only, one core):\n\
         \x20 straightforward  {:8.3} ms\n\
         \x20 fast            {:8.3} ms   x{:.2}\n\
         \x20 fast, {} lanes   {:8.3} ms   x{:.2}   {:.1} ns/step, {:.2e} plant steps/s/core\n\n",
        ro.case,
        ro.steps,
        1e3 * ro.straightforward_s,
        1e3 * ro.fast_s,
        ro.speedup,
        quadtune_tune::evaluate::LANES,
        1e3 * ro.batched_s,
        ro.batched_speedup,
        ro.ns_per_step,
        ro.steps_per_s_per_core,
    );
    let f = &r.flight_stack;
    out += &format!(
        "flight stack ({}, cascade, {} lanes): {:.1} ns/step off, {:.1} ns/step with gyro \
         noise, filters and delay on (x{:.2})\n\n",
        f.case,
        quadtune_tune::evaluate::LANES,
        f.off_ns_per_step,
        f.on_ns_per_step,
        f.ratio
    );
    out += "batch    1 thread   all threads   speed-up   efficiency   rollouts/s\n";
    for p in &r.parallel {
        out += &format!(
            "{:5}   {:8.3} s   {:9.3} s   {:8.2}   {:10.3}   {:10.0}\n",
            p.rollouts, p.one_thread_s, p.parallel_s, p.speedup, p.efficiency, p.rollouts_per_s
        );
    }
    let c = &r.candidate;
    out += &format!(
        "\none candidate, every case and draw: {} rollouts in {:.3} s ({:.0} rollouts/s)\n",
        c.rollouts, c.seconds, c.rollouts_per_s
    );
    if let Some(m) = &r.memory {
        out += &format!(
            "peak memory, metrics only: {} KiB for {} s, {} KiB for {} s\n",
            m.short_peak_kib, m.short_s, m.long_peak_kib, m.long_s
        );
    }
    for o in r.optimize.iter().flatten() {
        out += &format!(
            "\noptimize --axis all ({}, default budget {}): {:.1} s wall, {} rollouts ({:.0}/s), cost {:.4}\n",
            o.method, o.budget, o.seconds, o.rollouts, o.rollouts_per_s, o.cost
        );
        out += "time to quality (best within 1 % of the final objective from then on):\n";
        for a in &o.axes {
            out += &format!(
                "  {:<9} {:6.1} s  ({:6} rollouts into its stage)  objective {:.4}\n",
                a.axis.name(),
                a.seconds,
                a.rollouts,
                a.objective
            );
        }
    }
    out
}
