//! `quadtune front`: tune each axis under a series of Ms limits and write the
//! robustness/performance front (JSON, and an SVG per axis). Progress goes
//! to stderr; Ctrl-C stops after the current search and writes the points
//! found so far, marked interrupted.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::{Context, Result, anyhow};
use indicatif::ProgressBar;
use quadtune_sim::Axis;
use quadtune_tune::front::{self, MsLimit};
use quadtune_tune::request::{ConvexSettings, Search, TuningRequest};
use quadtune_tune::search::{Method, Progress};

use crate::{inputs, output};

/// Flags of `quadtune front`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Loops to tune: roll, pitch, yaw, altitude, a comma list, or all.
    #[arg(long, value_name = "AXIS")]
    axis: String,
    /// The Ms limits, a comma list of numbers > 1 and `paper` (the paper
    /// gains' own Ms on each axis, the worst over the draws).
    #[arg(long, default_value = "1.4,1.6,2.0,2.5,paper", value_name = "LIST")]
    ms: String,
    /// Scenario file (default: the built-in flight suite, scenarios/flight.json).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// The front file to write.
    #[arg(long, default_value = "front.json", value_name = "FILE")]
    out: PathBuf,
    /// Where the SVG of each axis goes, as front-AXIS.svg (default: beside --out).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Search: nm, pso, pso+nm, cmaes or cmaes+nm.
    #[arg(long, default_value = "cmaes+nm", value_parser = ["nm", "pso", "pso+nm", "cmaes", "cmaes+nm"])]
    method: String,
    /// Seed of the searches' random numbers.
    #[arg(long, default_value_t = quadtune_tune::request::DEFAULT_SEED)]
    seed: u64,
    /// Rollouts of each point's search (default: the scenario's budget per
    /// axis, else 8000 per draw).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    budget: Option<u64>,
    /// The controller to tune: pid or cascade (default: the scenario's
    /// `controller.structure`).
    #[arg(long, value_parser = ["pid", "cascade"])]
    structure: Option<String>,
}

/// A bar over all points: finished points' rollouts plus the current one's.
struct Bar {
    bar: ProgressBar,
    finished: AtomicUsize,
}

impl Progress for Bar {
    fn update(&self, axis: Axis, rollouts: usize, best: f64) {
        self.bar
            .set_position((self.finished.load(Ordering::Relaxed) + rollouts) as u64);
        self.bar.set_message(format!("{axis} best {best:.3}"));
    }
}

pub fn run(args: &Args, stop: Arc<AtomicBool>) -> Result<ExitCode> {
    let axes = crate::optimize::parse_axes(&args.axis)?;
    let limits: Vec<MsLimit> = args
        .ms
        .split(',')
        .map(|s| s.parse().map_err(|e| anyhow!("--ms: {e}")))
        .collect::<Result<_>>()?;
    let loaded = inputs::scenario_or(args.scenario.as_deref(), inputs::BuiltIn::Flight)?;
    let settings = loaded.tuning_settings()?;
    let scenario = Arc::new(loaded.scenario);
    let mut template = TuningRequest::defaults(scenario.clone(), &loaded.source, settings);
    template.axes = axes.clone();
    (template.seed_gains, template.seed_gains_source) =
        inputs::seed_gains(None, args.structure.as_deref(), &scenario)?;
    template.plan.search = Search::of(
        Method::from_name(&args.method).expect("clap checked the method"),
        ConvexSettings::default(),
    );
    template.plan.seed = args.seed;
    crate::optimize::refuse(&template.problems())?;
    let plot_dir = match &args.plot {
        Some(d) => d.clone(),
        None => args
            .out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), PathBuf::from),
    };
    output::check_writable(&args.out)?;
    output::check_writable(&plot_dir.join("probe"))?;

    let per_point = front::budget_per_point(&mut template, args.budget.map(|b| b as usize));

    let total = per_point * axes.len() * limits.len();
    let bar = output::rollout_bar(total);
    let progress = Arc::new(Bar {
        bar: bar.clone(),
        finished: AtomicUsize::new(0),
    });
    let counter = progress.clone();
    let result = front::front(&template, &axes, &limits, progress, stop, &|p| {
        counter.finished.fetch_add(per_point, Ordering::Relaxed);
        bar.println(format!(
            "{} at Ms <= {} ({:.3}): J_step {:.4}, J_reg {:.4}, Ms {:.3}",
            p.axis, p.limit, p.ms_limit, p.score.j_step, p.score.j_reg, p.score.ms
        ));
    })
    .map_err(|e| anyhow!("front: {e}"))?;
    bar.finish_and_clear();

    let text = result.to_file(&template, per_point).to_text();
    output::write_atomically(&args.out, |w| w.write_all(text.as_bytes()))
        .with_context(|| "writing the front file")?;
    for (name, svg) in
        quadtune_tune::output::report::front_pictures(&result).map_err(|e| anyhow!(e))?
    {
        output::write_atomically(&plot_dir.join(name), |w| w.write_all(svg.as_bytes()))?;
    }
    print!("{}", quadtune_tune::output::report::front_table(&result));
    println!("wrote {}", args.out.display());
    if result.interrupted {
        eprintln!(
            "quadtune: interrupted: {} holds the points found so far",
            args.out.display()
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}
