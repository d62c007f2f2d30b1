//! `quadtune optimize`: tune loops, print the paper and tuned gains side by
//! side, and write the gain file (atomically). Progress goes to stderr as a
//! bar; Ctrl-C stops the search and keeps the best gains so far.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result, anyhow, bail};
use indicatif::ProgressBar;
use quadtune_sim::{Axis, ControlGains, Problems, Structure};
use quadtune_tune::objective::{Aggregate, TuningSettings};
use quadtune_tune::output::report::loop_gains_text;
use quadtune_tune::request::{self, ConvexSettings, Search, SearchPlan, TuningRequest};
use quadtune_tune::search::convex::ConvexLimits;
use quadtune_tune::search::{Method, Progress};
use quadtune_tune::tuning::{self, TuningOutcome};

use crate::{inputs, output};

/// Flags of `quadtune optimize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Loops to tune: roll, pitch, yaw, altitude, a comma list, or all.
    #[arg(long, value_name = "AXIS")]
    axis: String,
    /// Search: nm (Nelder-Mead), pso (particle swarm), pso+nm, cmaes
    /// (IPOP-CMA-ES), cmaes+nm, convex (frequency-domain design, then b and
    /// c) or convex+nm.
    #[arg(long, default_value = "cmaes+nm", value_parser = ["nm", "pso", "pso+nm", "cmaes", "cmaes+nm", "convex", "convex+nm"])]
    method: String,
    /// Convex design: the |S| limit.
    #[arg(long, default_value_t = ConvexLimits::DEFAULT_MS, value_name = "X")]
    ms: f64,
    /// Convex design: the |T| limit.
    #[arg(long, default_value_t = ConvexLimits::DEFAULT_MT, value_name = "X")]
    mt: f64,
    /// Convex design: the |C S| limit (default: each axis's actuator range / 0.01).
    #[arg(long, value_name = "X")]
    mks: Option<f64>,
    /// Scenario file (default: the built-in flight suite, scenarios/flight.json).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Fly the suite on the plant `quadtune identify` found in a log, with
    /// the log's own gains as the baseline (spec 8).
    #[arg(long, value_name = "PLANT.json")]
    plant: Option<PathBuf>,
    /// Seed of the search's random numbers.
    #[arg(long, default_value_t = quadtune_tune::request::DEFAULT_SEED)]
    seed: u64,
    /// Rollouts for the whole run (default: the scenario's, else 8000 per axis and draw).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    budget: Option<u64>,
    /// Gain file to write (default: SCENARIO-gains.json here).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Print the gain file on stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// Robustness limit on Ms, or `none` (default: the scenario's, else 2.0).
    #[arg(long, value_name = "X|none")]
    max_ms: Option<String>,
    /// Lower limit on each tuned loop's phase margin [deg].
    #[arg(long, value_name = "DEG")]
    min_phase_margin: Option<f64>,
    /// Upper limit on each tuned loop's slowest closed-loop time constant
    /// [s] (default: the scenario's, else none).
    #[arg(long, value_name = "S")]
    max_time_constant: Option<f64>,
    /// Lower limit on the damping ratio of each tuned loop's least damped
    /// closed-loop mode (default: the scenario's, else none).
    #[arg(long, value_name = "ZETA")]
    min_damping: Option<f64>,
    /// Upper limit on each tuned loop's motor noise [% of full scale]
    /// (default: the scenario's, else on a suite with gyro noise the
    /// baseline gains' own noise).
    #[arg(long, value_name = "PCT")]
    max_noise: Option<f64>,
    /// How cases and draws combine: mean, worst, mean+worst or cvar:LEVEL.
    #[arg(long, value_name = "AGG")]
    aggregate: Option<String>,
    /// The draws a suite without Monte Carlo draws is tuned on: FRACTION:DRAWS
    /// (+/- FRACTION on m, Ix, Iy, Iz, b, d, tau_m; DRAWS with the nominal
    /// first) or off (default: the scenario's, else 0.05:8).
    #[arg(long, value_name = "F:N|off")]
    neighbourhood: Option<String>,
    /// Hold parameters fixed, e.g. b=1,c=1 (names kp, ki, kd, b, c; for the
    /// cascade outer_p, p, i, d, ff).
    #[arg(long, value_name = "P=V,...")]
    fix: Option<String>,
    /// Write the pictures of each tuned axis (step, motors, Monte Carlo envelope, convergence) here.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Start from this gain file instead of the scenario's seed gains.
    #[arg(long, value_name = "GAINS.json")]
    seed_gains: Option<PathBuf>,
    /// The controller to tune: pid (the paper's one loop per axis) or
    /// cascade (PX4's and ArduPilot's angle P and rate PID). Default: the
    /// seed file's, else the scenario's `controller.structure`.
    #[arg(long, value_parser = ["pid", "cascade"])]
    structure: Option<String>,
}

/// `--axis`'s list.
pub fn parse_axes(s: &str) -> Result<Vec<Axis>> {
    request::parse_axes(s).map_err(|e| anyhow!("--axis: {e}"))
}

/// The flag that sets a request field, for messages in the user's words.
fn flag_of(path: &str) -> &str {
    const FLAGS: [(&str, &str); 15] = [
        ("axes", "--axis"),
        ("fixed", "--fix"),
        ("search.convex.ms", "--ms"),
        ("search.convex.mt", "--mt"),
        ("search.convex.mks", "--mks"),
        ("budget", "--budget"),
        ("tuning.max_ms", "--max-ms"),
        ("tuning.min_phase_margin_deg", "--min-phase-margin"),
        ("tuning.max_time_constant_s", "--max-time-constant"),
        ("tuning.min_damping_ratio", "--min-damping"),
        ("tuning.max_noise_pct", "--max-noise"),
        ("tuning.aggregate", "--aggregate"),
        ("tuning.neighbourhood", "--neighbourhood"),
        ("tuning.budget", "--budget"),
        // After its sub-fields: the first match names the flag.
        ("search", "--method"),
    ];
    FLAGS
        .iter()
        .find(|(field, _)| path == *field || path.starts_with(&format!("{field}.")))
        .map_or(path, |(_, flag)| flag)
}

/// Refuses `problems`, every one, each under the flag that caused it.
pub fn refuse(problems: &Problems) -> Result<()> {
    if problems.is_empty() {
        return Ok(());
    }
    let lines: Vec<String> = problems
        .0
        .iter()
        .map(|p| format!("{}: {}", flag_of(&p.path), p.reason))
        .collect();
    bail!("{}", lines.join("\n"))
}

/// The flags that change a scenario's tuning settings (each `None`: as the
/// scenario has it).
#[derive(Debug, Clone, Copy, Default)]
pub struct SettingFlags<'a> {
    /// `--max-ms`: a number, or `none`.
    pub max_ms: Option<&'a str>,
    /// `--min-phase-margin` [deg].
    pub min_phase_margin: Option<f64>,
    /// `--max-time-constant` [s].
    pub max_time_constant: Option<f64>,
    /// `--min-damping`.
    pub min_damping: Option<f64>,
    /// `--max-noise` [%].
    pub max_noise: Option<f64>,
    /// `--aggregate`.
    pub aggregate: Option<&'a str>,
    /// `--neighbourhood`: `FRACTION:DRAWS`, or `off`.
    pub neighbourhood: Option<&'a str>,
}

/// Applies the flags to the scenario's tuning settings (their ranges are
/// checked with the rest of the request).
pub fn settings(mut s: TuningSettings, flags: &SettingFlags<'_>) -> Result<TuningSettings> {
    if let Some(ms) = flags.max_ms {
        s.max_ms = match ms {
            "none" => None,
            v => Some(
                v.parse::<f64>()
                    .map_err(|_| anyhow!("--max-ms: expected a number > 1 or none, got {v:?}"))?,
            ),
        };
    }
    if let Some(pm) = flags.min_phase_margin {
        s.min_phase_margin_deg = Some(pm);
    }
    if let Some(t) = flags.max_time_constant {
        s.max_time_constant_s = Some(t);
    }
    if let Some(z) = flags.min_damping {
        s.min_damping_ratio = Some(z);
    }
    if let Some(n) = flags.max_noise {
        s.max_noise_pct = Some(n);
    }
    if let Some(n) = flags.neighbourhood {
        s.neighbourhood = match n {
            "off" => None,
            v => Some(v.parse().map_err(|e| anyhow!("--neighbourhood: {e}"))?),
        };
    }
    if let Some(a) = flags.aggregate {
        s.aggregate = a
            .parse::<Aggregate>()
            .map_err(|e| anyhow!("--aggregate: {e}"))?;
    }
    Ok(s)
}

/// The progress bar: rollouts done across all axes, each axis's best objective.
struct Bar {
    bar: ProgressBar,
    state: Mutex<[(usize, f64); 4]>,
}

impl Progress for Bar {
    fn update(&self, axis: Axis, rollouts: usize, best: f64) {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        st[axis.index()] = (rollouts, best);
        let done: usize = st.iter().map(|s| s.0).sum();
        let msg: Vec<String> = Axis::ALL
            .iter()
            .filter(|a| st[a.index()].1.is_finite())
            .map(|a| format!("{a} {:.3}", st[a.index()].1))
            .collect();
        self.bar.set_position(done as u64);
        self.bar.set_message(format!("best {}", msg.join(" ")));
    }
}

pub fn run(args: &Args, stop: Arc<AtomicBool>) -> Result<ExitCode> {
    let axes = parse_axes(&args.axis)?;
    let method = Method::from_name(&args.method).expect("clap checked the method");
    let fixed = match &args.fix {
        Some(f) => request::parse_fixed(f).map_err(|e| anyhow!("--fix: {e}"))?,
        None => Vec::new(),
    };
    let loaded = inputs::scenario_or(args.scenario.as_deref(), inputs::BuiltIn::Flight)?;
    let loaded = inputs::with_plant(loaded, args.plant.as_deref())?;
    let settings = settings(
        loaded.tuning_settings()?,
        &SettingFlags {
            max_ms: args.max_ms.as_deref(),
            min_phase_margin: args.min_phase_margin,
            max_time_constant: args.max_time_constant,
            min_damping: args.min_damping,
            max_noise: args.max_noise,
            aggregate: args.aggregate.as_deref(),
            neighbourhood: args.neighbourhood.as_deref(),
        },
    )?;
    let (seed_gains, seed_gains_source) = inputs::seed_gains(
        args.seed_gains.as_ref(),
        args.structure.as_deref(),
        &loaded.scenario,
    )?;
    let convex = ConvexSettings {
        ms: args.ms,
        mt: args.mt,
        mks: args.mks,
    };
    let request = TuningRequest {
        scenario: Arc::new(loaded.scenario.clone()),
        scenario_source: loaded.source.clone(),
        axes,
        seed_gains,
        seed_gains_source,
        plant_source: args.plant.as_ref().map(|p| p.display().to_string()),
        settings,
        fixed,
        plan: SearchPlan {
            search: Search::of(method, convex),
            seed: args.seed,
            budget: args.budget.map(|b| b as usize),
        },
    };
    let mut problems = request.problems();
    if request.plan.search.convex().is_none() {
        // The convex flags are checked even when another search ignores them.
        convex.problems("search.convex", &mut problems);
    }
    refuse(&problems)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}-gains.json", loaded.scenario.name)));
    output::check_writable(&out)?;
    if let Some(dir) = &args.plot {
        output::check_writable(&dir.join("probe"))?;
    }
    let bar = output::rollout_bar(request.budget());
    let progress = Arc::new(Bar {
        bar: bar.clone(),
        state: Mutex::new([(0, f64::INFINITY); 4]),
    });
    let outcome = tuning::run(&request, progress, stop).map_err(|e| anyhow!("optimize: {e}"))?;
    bar.finish_and_clear();

    let file = outcome.gain_file(&request);
    let text = file.to_text();
    output::write_atomically(&out, |w| w.write_all(text.as_bytes()))
        .with_context(|| "writing the gain file")?;
    if let Some(dir) = &args.plot {
        let stem = out
            .file_stem()
            .map_or_else(|| "gains".to_string(), |s| s.to_string_lossy().into_owned());
        for &axis in &request.axes {
            let log = file
                .convergence
                .as_ref()
                .and_then(|c| c.get(&axis))
                .map(Vec::as_slice);
            let pictures = quadtune_tune::output::report::pictures(
                &stem,
                &request.scenario,
                &request.settings,
                (
                    quadtune_tune::output::report::baseline_label(&request.scenario),
                    &request.scenario.baseline(),
                ),
                ("tuned", &outcome.gains),
                axis,
                log,
            )
            .map_err(|e| anyhow!(e))?;
            for (name, svg) in pictures {
                output::write_atomically(&dir.join(name), |w| w.write_all(svg.as_bytes()))?;
            }
        }
    }
    if args.json {
        print!("{text}");
    } else {
        print!("{}", table(&request, &outcome));
        println!("wrote {}", out.display());
    }
    if outcome.interrupted {
        eprintln!(
            "quadtune: interrupted: {} holds the best gains found so far",
            out.display()
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}

fn table(request: &TuningRequest, o: &TuningOutcome) -> String {
    let mut s = format!(
        "{} on {} ({}), seed {}, {} of {} rollouts\n\n",
        request.plan.search.method().name(),
        request.scenario.name,
        request.scenario_source,
        request.plan.seed,
        o.tunings.iter().map(|t| t.rollouts).sum::<usize>(),
        o.budget,
    );
    s += &format!(
        "{:<9} {:<8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>8}   gains kp / ki / kd, b, c{}\n",
        "axis",
        "",
        "J_step",
        "J_reg",
        "cost",
        "penalty",
        "ms",
        "pm_deg",
        "ratio",
        match o.gains.structure() {
            Structure::Pid => "",
            Structure::Cascade => " (tuned: outer P; rate P / I / D, FF)",
        }
    );
    s += &format!(
        "(J_step, J_reg: the nominal vehicle; cost: J_step + J_reg over {} draws, penalties beside it; ms, pm_deg: worst over the draws)\n",
        o.tuning_draws
    );
    let num = |v: Option<f64>| v.map_or(format!("{:>8}", "-"), |x| format!("{x:>8.4}"));
    let paper = request.scenario.baseline();
    // A cascade suite's baseline is its own (PX4's defaults, a log's gains).
    let baseline = match paper {
        ControlGains::Pid(_) => "paper",
        ControlGains::Cascade(_) => "baseline",
    };
    let seed = o.seed_scores.as_deref();
    for (i, (t, p)) in o.scores.iter().zip(&o.paper_scores).enumerate() {
        if !request.axes.contains(&t.axis) {
            continue;
        }
        let mut rows = vec![(baseline, p, paper.axis(t.axis))];
        if let Some(seed) = seed {
            rows.push(("seed", &seed[i], request.seed_gains.axis(t.axis)));
        }
        rows.push(("tuned", t, o.gains.axis(t.axis)));
        for (label, sc, g) in rows {
            let ratio = if label == "tuned" {
                format!("{:>8.3}", t.cost / p.cost)
            } else {
                format!("{:>8}", "")
            };
            s += &format!(
                "{:<9} {label:<8} {} {} {:>8.4} {:>8.4} {:>8.3} {} {ratio}   {}\n",
                t.axis.name(),
                num(sc.step.as_ref().map(|r| r.nominal.cost)),
                num(sc.regulation.as_ref().map(|r| r.nominal.cost)),
                sc.cost,
                sc.penalty,
                sc.ms,
                sc.phase_margin_deg
                    .map_or(format!("{:>7}", "-"), |x| format!("{x:>7.2}")),
                loop_gains_text(&g),
            );
        }
    }
    for t in &o.tunings {
        if let Some(c) = &t.convex {
            s += &format!(
                "\n{} convex design: ki {:.4} under Ms {}, Mt {}, Mks {:.1}; {} iterations, {} clarabel solves, {:.3} s; start = seed x {:.3}; {}",
                t.axis,
                c.ki,
                c.limits.ms,
                c.limits.mt,
                c.limits.mks,
                c.iterations,
                c.solves,
                c.elapsed_s,
                c.start_scale,
                c.termination
            );
        }
    }
    s += &format!(
        "\njoint gains: {}\n",
        if o.assessment.is_stable() {
            "stable (continuous and sampled)"
        } else {
            "UNSTABLE"
        }
    );
    s
}
