//! `quadtune simulate`: fly a scenario's cases with some gains, print the
//! metrics and cost of each stepped axis and of each regulation case's axis
//! (a table, or one JSON document), and optionally write the trajectories as
//! CSV.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Result, bail};
use quadtune_identify::flight_log::SysidFlight;
use quadtune_sim::{ExcitationKind, Trajectory};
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
    /// Seed of the Monte Carlo draws and sensor noise (default: the
    /// scenario's; for --ulog, 0).
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Write the flight as the PX4 log (.ulg) it would leave, instead of
    /// the metrics: one case (`--case`, or `--excite`), the cascade's
    /// baseline gains (spec 8).
    #[arg(long, value_name = "LOG.ulg")]
    ulog: Option<PathBuf>,
    /// Fly a system-identification flight instead of the cases: each of
    /// these axes excited in turn (comma-separated: roll,pitch,yaw).
    #[arg(long, value_delimiter = ',', value_parser = ["roll", "pitch", "yaw"], requires = "ulog")]
    excite: Vec<String>,
    /// What excites them: attitude doublets, PX4 autotune's steps on the
    /// rate setpoint, or a logarithmic sine sweep (1-20 Hz) on the rate
    /// setpoint.
    #[arg(long, value_name = "KIND", default_value = "doublets", value_parser = ["doublets", "rate_steps", "chirp"], requires = "excite")]
    excite_kind: String,
    /// Seconds of excitation per excited axis.
    #[arg(long, value_name = "S", default_value_t = 10.0, requires = "excite")]
    excite_s: f64,
    /// The doublets' size [rad], in (0, 0.5] (default 0.15).
    #[arg(long, value_name = "RAD", requires = "excite")]
    excite_rad: Option<f64>,
    /// The rate steps' or the chirp's size [rad/s], in (0, 6] (default 0.7,
    /// PX4's MC_AT_SYSID_AMP).
    #[arg(long, value_name = "RAD_S", requires = "excite")]
    excite_rad_s: Option<f64>,
    /// Log the topics at this rate [Hz] (default: every control sample;
    /// 50 is PX4's default logging profile).
    #[arg(long, value_name = "HZ", requires = "ulog")]
    log_hz: Option<f64>,
}

/// `simulate --ulog`: one flight, written as a ULog.
fn write_ulog(args: &Args, path: &Path) -> Result<ExitCode> {
    output::check_writable(path)?;
    let loaded = inputs::scenario(args.scenario.as_deref())?;
    let mut scenario = loaded.scenario;
    if let Some(g) = &args.gains {
        let (gains, _) = inputs::gains(Some(g), &scenario)?;
        let quadtune_sim::ControlGains::Cascade(c) = gains else {
            bail!(
                "--ulog: {} holds one-loop PID gains; a log is written for the cascade",
                g.display()
            );
        };
        scenario.cascade_gains = Some(c);
    }
    if let Some(seed) = args.seed {
        scenario.monte_carlo.seed = seed;
    }
    let case = if args.excite.is_empty() {
        let cases = inputs::cases(&scenario, args.case.as_deref())?;
        if cases.len() != 1 {
            bail!("--ulog writes one flight: name the case (--case) or fly --excite");
        }
        cases[0]
    } else {
        if !(args.excite_s.is_finite() && args.excite_s > 0.0 && args.excite_s <= 600.0) {
            bail!("--excite-s: must be in (0, 600] s, got {}", args.excite_s);
        }
        let axes: Vec<quadtune_sim::Axis> = args
            .excite
            .iter()
            .map(|a| quadtune_sim::Axis::from_name(a).expect("clap checked the axis"))
            .collect();
        let kind = ExcitationKind::from_name(&args.excite_kind).expect("clap checked the kind");
        let mut flight = SysidFlight::new(&axes, kind);
        flight.axis_s = args.excite_s;
        match (kind.sets_rate(), args.excite_rad, args.excite_rad_s) {
            (false, _, Some(_)) => {
                bail!("--excite-rad-s sizes rate_steps and chirp; doublets take --excite-rad")
            }
            (true, Some(_), _) => {
                bail!("--excite-rad sizes doublets; {kind} takes --excite-rad-s")
            }
            (_, Some(a), _) | (_, _, Some(a)) => flight.amplitude = a,
            (_, None, None) => {}
        }
        scenario = flight.scenario(&scenario);
        let problems = scenario.problems();
        if !problems.0.is_empty() {
            bail!("--excite: {}", problems);
        }
        0
    };
    if let Some(hz) = args.log_hz
        && !(hz.is_finite() && hz > 0.0 && hz <= scenario.simulation.control_hz)
    {
        bail!(
            "--log-hz: must be in (0, {}] Hz (the loop's rate), got {hz}",
            scenario.simulation.control_hz
        );
    }
    // A log's noise is seeded by --seed, else by 0 as before --seed was
    // read here (the scenario's own seed would change every log's bytes).
    let seed = args.seed.unwrap_or(0);
    let bytes = quadtune_identify::flight_log::write_log_seeded(&scenario, case, args.log_hz, seed)
        .map_err(|e| anyhow::anyhow!("--ulog: {e}"))?;
    output::write_atomically(path, |w| w.write_all(&bytes))?;
    eprintln!(
        "quadtune: wrote {} ({} bytes, case {:?} of {})",
        path.display(),
        bytes.len(),
        scenario.cases[case].name,
        loaded.source
    );
    Ok(ExitCode::SUCCESS)
}

pub fn run(args: &Args) -> Result<ExitCode> {
    if let Some(path) = &args.ulog {
        if args.samples.is_some() || args.out.is_some() || args.plot.is_some() || args.json {
            bail!(
                "--ulog writes one flight's log and cannot be combined with --samples, --out, --plot or --json"
            );
        }
        return write_ulog(args, path);
    }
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
