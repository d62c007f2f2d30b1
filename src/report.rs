//! `quadtune report` and `quadtune compare`: every gain file of a directory
//! re-scored against the paper gains (REPORT.md, pictures, and a CI gate
//! with `--check`), or any two gain files side by side.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use quadtune_sim::{Axis, ControlGains, Gains, Scenario, Structure, Vehicle};
use quadtune_sweep::Plan;
use quadtune_tune::front::{FRONT_SCHEMA, Front, FrontFile};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::output::gain_file::{GAINS_SCHEMA, GainFile};
use quadtune_tune::output::report::{self, Comparison};
use quadtune_tune::request::TuningRequest;

use crate::output;

/// Flags of `quadtune report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// Recompute every file's claims and fail (exit 1) when one is off, a tuned
    /// cost (penalties left out) is not below the paper's, an Ms limit breaks
    /// on some draw, a cost rises over 20 % on a plant a few percent off, the
    /// gains are unstable, a front fails to dominate the paper gains at their
    /// own Ms, a tuned cascade costs more than 1.1 x the one-loop PID tuned
    /// on its suite or breaks Ms 2, its exports in export/ are stale, or
    /// REPORT.md is stale; writes nothing.
    #[arg(long)]
    check: bool,
    /// The directory of gain files; REPORT.md and plots/ are written there.
    #[arg(long, default_value = "results", value_name = "DIR")]
    dir: PathBuf,
    /// The Ms limit the gate holds every tuned axis to (a number > 1, or
    /// none); default each file's suite's own `tuning.max_ms`, never the
    /// limit a file records about itself.
    #[arg(long, value_name = "LIMIT")]
    max_ms: Option<String>,
}

/// The Ms limit `report --check` holds: `--max-ms` (read as `optimize`
/// reads it), else the suite's own.
fn gate_ms(args: &ReportArgs, scenario: &Scenario, path: &Path) -> Result<Option<f64>> {
    let flags = crate::optimize::SettingFlags {
        max_ms: args.max_ms.as_deref(),
        ..Default::default()
    };
    let limit = crate::optimize::settings(TuningSettings::of(scenario, path)?, &flags)?.max_ms;
    if let Some(ms) = limit.filter(|ms| ms.is_nan() || *ms <= 1.0) {
        bail!("--max-ms: expected a number > 1 or none, got {ms}");
    }
    Ok(limit)
}

/// A gain file's comparison on `scenario` (read from `scenario_path`)
/// beside the suite's gains, with its seed's where the scenario holds
/// them, and the failures of its claims against the gate ([`gate_ms`]).
fn claims(
    args: &ReportArgs,
    path: &Path,
    file: &GainFile,
    scenario: &Arc<Scenario>,
    scenario_path: &Path,
) -> Result<(Comparison, Vec<String>)> {
    let seed = seed_of(file, scenario);
    let c = report::compare(
        scenario,
        report::recorded_settings(file),
        &scenario.baseline(),
        &file.axes,
        &file.tuned,
        seed.as_ref(),
    );
    let limit = gate_ms(args, scenario, scenario_path)?;
    let failures = report::check(path, file, &c, limit, seed.is_some());
    Ok((c, failures))
}

/// The seed gains a file names in its provenance, where they are the
/// scenario's own (a seed file's gains are not in the gain file).
fn seed_of(file: &GainFile, scenario: &Scenario) -> Option<ControlGains> {
    let p = file.provenance.as_ref()?;
    p.seed_gains
        .starts_with("the scenario's seed gains")
        .then(|| scenario.seed_gains_of(file.structure))
}

/// Flags of `quadtune compare`.
#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    /// The reference gain file.
    a: PathBuf,
    /// The gain file compared with it.
    b: PathBuf,
    /// The suite (default: the one A names, else the built-in paper suite).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Write the pictures of every stepped axis into this directory.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
}

/// A gain file and where it was read.
struct Loaded {
    path: PathBuf,
    gains: GainFile,
}

fn load(path: &Path) -> Result<Loaded> {
    Ok(Loaded {
        path: path.to_path_buf(),
        gains: GainFile::from_file(path)?,
    })
}

/// The suite a file names (`named`): a built-in suite, or a scenario file
/// found as written or relative to the parent of the file's directory.
fn scenario_named(file: &Path, named: &str) -> Result<(Arc<Scenario>, PathBuf)> {
    if let Some(built_in) = crate::inputs::BuiltIn::named(named) {
        return Ok((
            Arc::new(built_in.scenario()),
            PathBuf::from(built_in.path()),
        ));
    }
    let path = found_beside(file, named);
    let scenario = Scenario::from_file(&path)
        .with_context(|| format!("{}: provenance.scenario names {named:?}", file.display()))?;
    Ok((Arc::new(scenario), path))
}

fn scenario_of(file: &Loaded) -> Result<(Arc<Scenario>, PathBuf)> {
    gain_file_scenario(&file.path, &file.gains, crate::inputs::BuiltIn::Paper)
}

/// The scenario the gain file `gains` (read from `path`) names in its
/// provenance, else the built-in suite `default`: what `report` and
/// `compare` score it on (the paper suite) and `export` converts it for
/// (the flight suite).
pub(crate) fn gain_file_scenario(
    path: &Path,
    gains: &GainFile,
    default: crate::inputs::BuiltIn,
) -> Result<(Arc<Scenario>, PathBuf)> {
    let named = gains.provenance.as_ref().map(|p| p.scenario.as_str());
    let (scenario, origin) = scenario_named(path, named.unwrap_or(default.source()))?;
    let Some(plant) = gains.provenance.as_ref().and_then(|p| p.plant.as_deref()) else {
        return Ok((scenario, origin));
    };
    let plant_path = found_beside(path, plant);
    let flown = scenario
        .flying_plant_at(&plant_path, &origin)
        .with_context(|| format!("{}: provenance.plant names {plant:?}", path.display()))?;
    Ok((Arc::new(flown), origin))
}

/// A file a gain file names: as written, else relative to the parent of
/// the gain file's directory (the repository root, for `results/`).
fn found_beside(file: &Path, named: &str) -> PathBuf {
    let as_written = PathBuf::from(named);
    if as_written.exists() {
        return as_written;
    }
    file.parent()
        .and_then(Path::parent)
        .map(|root| root.join(named))
        .unwrap_or(as_written)
}

/// The pictures of `axes` into `dir`, written atomically, or with
/// `check` compared with the files there ([`write_or_check`]); returns
/// their names.
#[allow(clippy::too_many_arguments)]
fn write_pictures(
    dir: &Path,
    stem: &str,
    scenario: &Scenario,
    settings: &TuningSettings,
    reference: (&str, &ControlGains),
    candidate: (&str, &ControlGains),
    axes: &[Axis],
    file: Option<&GainFile>,
    check: bool,
    failures: &mut Vec<String>,
) -> Result<Vec<(Axis, Vec<PathBuf>)>> {
    let results = dir.parent().unwrap_or(dir);
    let mut names = Vec::new();
    for &axis in axes {
        let log = file
            .and_then(|f| f.convergence.as_ref())
            .and_then(|c| c.get(&axis))
            .map(Vec::as_slice);
        let pics = report::pictures(stem, scenario, settings, reference, candidate, axis, log)?;
        let mut files = Vec::new();
        for (name, svg) in pics {
            write_or_check(&dir.join(&name), &svg, check, results, failures)?;
            files.push(name);
        }
        names.push((axis, files));
    }
    Ok(names)
}

/// The subdirectories of `dir` that hold a merged sweep's results (a
/// `summary.json`), in name order.
fn sweep_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the directory", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("summary.json").is_file())
        .collect();
    dirs.sort();
    Ok(dirs)
}

/// The plan a sweep's summary names: `scenarios/NAME.json` in the nearest
/// directory above `sub` that has it, with the hash the summary records.
fn sweep_plan(sub: &Path, summary: &quadtune_sweep::merge::SweepResult) -> Result<Plan, String> {
    let file = format!("{}.json", summary.plan);
    let mut tried = Vec::new();
    for root in sub.ancestors().skip(1) {
        let path = root.join("scenarios").join(&file);
        if !path.is_file() {
            tried.push(path.display().to_string());
            continue;
        }
        let plan = Plan::from_file(&path).map_err(|e| e.to_string())?;
        if plan.name != summary.plan || plan.hash != summary.plan_hash {
            return Err(format!(
                "{}: plan {:?} with hash {} is not the plan {:?} with hash {} that the summary names",
                path.display(),
                plan.name,
                plan.hash,
                summary.plan,
                summary.plan_hash
            ));
        }
        return Ok(plan);
    }
    Err(format!(
        "no plan {file} found in a scenarios/ directory above it (tried {})",
        tried.join(", ")
    ))
}

/// The gain files of the merged sweep in `sub`, each re-scored on its
/// variant's suite (the plan's scenario with the variant's vehicle, the
/// plan found by the hash the summary records) and checked as a gain
/// file of `dir` is: every claim recomputed, every tuned axis below the
/// paper gains' cost, Ms within the gate, stable. A file the summary does
/// not list, or a vehicle that is not the plan's, fails too. No pictures
/// or perturbation here: the merge's own REPORT.md is the sweep's report.
fn sweep_section(
    args: &ReportArgs,
    dir: &Path,
    sub: &Path,
    failures: &mut Vec<String>,
) -> Result<(String, usize)> {
    use rayon::prelude::*;
    let summary_path = sub.join("summary.json");
    let text = std::fs::read_to_string(&summary_path)
        .with_context(|| format!("{}: cannot read", summary_path.display()))?;
    let summary: quadtune_sweep::merge::SweepResult = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a sweep result", summary_path.display()))?;
    let shown = sub.strip_prefix(dir).unwrap_or(sub).display().to_string();
    let plan = match sweep_plan(sub, &summary) {
        Ok(plan) => plan,
        Err(e) => {
            failures.push(format!("{}: {e}", summary_path.display()));
            return Ok((String::new(), 0));
        }
    };
    let mut listed: Vec<&str> = summary
        .tunings
        .iter()
        .map(|t| t.gain_file.as_str())
        .collect();
    listed.push("summary.json");
    for entry in
        std::fs::read_dir(sub).with_context(|| format!("{}: cannot read", sub.display()))?
    {
        let path = entry?.path();
        let name = file_name(&path);
        if path.extension().is_some_and(|e| e == "json") && !listed.contains(&name.as_str()) {
            failures.push(format!(
                "{}: not a gain file that {} lists",
                path.display(),
                summary_path.display()
            ));
        }
    }
    let checked: Vec<Result<Vec<String>>> = summary
        .tunings
        .par_iter()
        .map(|row| {
            let path = sub.join(&row.gain_file);
            let Some(v) = plan.variants.iter().position(|v| v.name == row.variant) else {
                return Ok(vec![format!(
                    "{}: variant {:?} is not one of plan {:?}",
                    summary_path.display(),
                    row.variant,
                    plan.name
                )]);
            };
            let mut problems = Vec::new();
            if row.vehicle != plan.variants[v].vehicle {
                problems.push(format!(
                    "{}: variant {}'s vehicle is not the plan's",
                    summary_path.display(),
                    row.variant
                ));
            }
            let file = GainFile::from_file(&path)?;
            let source = format!("sweep {}, variant {}", plan.name, row.variant);
            let named = file.provenance.as_ref().map(|p| p.scenario.as_str());
            if named != Some(source.as_str()) {
                problems.push(format!(
                    "{}: provenance.scenario is {named:?}, not {source:?}",
                    path.display()
                ));
            }
            let scenario = Arc::new(plan.scenario_of(v));
            problems.extend(claims(args, &path, &file, &scenario, &summary_path)?.1);
            Ok(problems)
        })
        .collect();
    for problems in checked {
        failures.extend(problems?);
    }
    let section = format!(
        "\n## {shown}/: the gain files of sweep `{}`\n\n\
         Its {} gain files, each re-scored on its variant's suite (plan `{}`'s scenario `{}` with \
         the variant's vehicle, the plan found by the hash its summary records, `{}`): `--check` \
         recomputes every claim, and fails when a tuned axis does not beat the paper gains or \
         breaks the Ms limit, or the gains are unstable. The sweep's own tables are in \
         [{shown}/REPORT.md]({shown}/REPORT.md).\n",
        plan.name,
        summary.tunings.len(),
        plan.name,
        plan.scenario.name,
        &summary.plan_hash[..16.min(summary.plan_hash.len())],
    );
    Ok((section, summary.tunings.len()))
}

/// What a JSON file of the results directory is.
enum ResultFile {
    Gains(Box<Loaded>),
    Front(PathBuf, Box<FrontFile>),
}

/// Reads the gain and front files of `dir`, in name order; any other JSON
/// is named on stderr and skipped.
fn result_files(dir: &Path) -> Result<Vec<ResultFile>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the directory", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    let mut files = Vec::new();
    for path in paths {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        match quadtune_tune::output::schema_of(&text).as_deref() {
            Some(GAINS_SCHEMA) => files.push(ResultFile::Gains(Box::new(load(&path)?))),
            Some(FRONT_SCHEMA) => {
                let front = FrontFile::from_json(&text, &path)?;
                files.push(ResultFile::Front(path, Box::new(front)))
            }
            other => eprintln!(
                "quadtune: skipping {}: not a gain or front file (schema {})",
                path.display(),
                other.map_or("missing".to_string(), |s| format!("{s:?}"))
            ),
        }
    }
    Ok(files)
}

pub fn run_report(args: &ReportArgs) -> Result<ExitCode> {
    let dir = &args.dir;
    let files = result_files(dir)?;
    if files.is_empty() {
        bail!("{}: no gain files (*.json) to report on", dir.display());
    }
    let plots = dir.join("plots");
    if !args.check {
        std::fs::create_dir_all(&plots)
            .with_context(|| format!("{}: cannot create", plots.display()))?;
    }
    let mut md = String::from(
        "# quadtune: tuned gains against the paper's\n\n\
         Every gain file in this directory, re-simulated on the suite it names and scored with the \
         objective it records, beside the suite's `gains` (the paper's Table 2) on the same cases and \
         draws. Regenerate with `quadtune report`; `quadtune report --check` fails when a file's \
         claims are off. `cost` is the tuning objective without penalties (spec 4d: J_step + J_reg, \
         the mean over the draws; a suite without draws of its own is tuned on the +/-5 % \
         neighbourhood, and its per-case figures stay nominal); the penalties (Ms beyond its limit, \
         overshoot beyond its limit) stand beside it, never in a comparison; `ratio` is tuned cost / \
         paper cost.\n",
    );
    md += "\n## Every gain file on the paper's steps and the flight gusts\n\n\
           Nominal vehicle: J_step on `scenarios/paper.json` (spec 4b), J_reg on the gust cases of \
           `scenarios/flight.json` (spec 4c). Gains tuned on steps alone are seen here failing gusts.\n\n\
           | gains | roll J_step | roll J_reg | pitch J_step | pitch J_reg | yaw J_step | yaw J_reg | altitude J_step | altitude J_reg |\n\
           |---|---|---|---|---|---|---|---|---|\n";
    let row = |label: &str, g: &ControlGains| {
        let cells: Vec<String> = report::steps_and_gusts(g)
            .into_iter()
            .flat_map(|(_, a, b)| [a, b])
            .map(|v| v.map_or("-".into(), |x| format!("{x:.4}")))
            .collect();
        format!("| {label} | {} |\n", cells.join(" | "))
    };
    md += &row("paper (Table 2)", &Gains::PAPER.into());
    for f in &files {
        // Gains tuned for another vehicle (the x500) do not fly the paper's.
        if let ResultFile::Gains(file) = f
            && scenario_of(file)?.0.vehicle == Vehicle::PAPER
        {
            md += &row(&file_name(&file.path), &file.gains.axes);
        }
    }
    let mut failures = Vec::new();
    md += &cascade_sections(dir, &files, args.check, &mut failures)?;
    md += &baseline_sections(dir, &files, args.check, &mut failures)?;
    for f in &files {
        match f {
            ResultFile::Gains(file) => {
                md += &gains_section(args, file, &plots, &mut failures)?;
            }
            ResultFile::Front(path, front) => {
                md += &front_section(path, front, &plots, args.check, &mut failures)?;
            }
        }
    }
    let mut swept = 0;
    for sub in sweep_dirs(dir)? {
        let (section, n) = sweep_section(args, dir, &sub, &mut failures)?;
        md += &section;
        swept += n;
    }
    print!("{md}");
    write_or_check(&dir.join("REPORT.md"), &md, args.check, dir, &mut failures)?;
    if args.check {
        if !failures.is_empty() {
            for f in &failures {
                eprintln!("quadtune: check failed: {f}");
            }
            return Ok(ExitCode::from(crate::exit::VERDICT));
        }
        eprintln!(
            "quadtune: check passed: {} result files and {swept} of sweeps, every claim recomputed",
            files.len()
        );
    } else {
        for f in &failures {
            eprintln!("quadtune: warning: {f}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes `text` to `path` (atomically), or with `check` adds to
/// `failures` that the committed `path` of the results directory `dir`
/// differs from it.
fn write_or_check(
    path: &Path,
    text: &str,
    check: bool,
    dir: &Path,
    failures: &mut Vec<String>,
) -> Result<()> {
    if !check {
        return output::write_atomically(path, |w| w.write_all(text.as_bytes()));
    }
    if std::fs::read_to_string(path).ok().as_deref() != Some(text) {
        failures.push(format!(
            "{}: stale; run quadtune report --dir {} and commit it",
            path.display(),
            dir.display()
        ));
    }
    Ok(())
}

/// How far a tuned cascade's cost may exceed the one-loop PID's tuned on
/// the same suite, per axis.
const CASCADE_TOLERANCE: f64 = 1.1;
/// The Ms a tuned cascade must hold on every axis.
const CASCADE_MAX_MS: f64 = 2.0;

/// For each cascade gain file: its costs beside the one-loop PID's tuned on
/// the same suite and the paper's (the files' own claims, which their
/// sections recompute), checked against [`CASCADE_TOLERANCE`] and
/// [`CASCADE_MAX_MS`]; and its PX4 and ArduPilot exports, written to (or,
/// with `check`, compared with) `dir/export/STEM.params` and `.parm`.
fn cascade_sections(
    dir: &Path,
    files: &[ResultFile],
    check: bool,
    failures: &mut Vec<String>,
) -> Result<String> {
    let gain_files = || {
        files.iter().filter_map(|f| match f {
            ResultFile::Gains(g) => Some(g.as_ref()),
            ResultFile::Front(..) => None,
        })
    };
    let suite = |f: &Loaded| f.gains.provenance.as_ref().map(|p| p.scenario.clone());
    let mut md = String::new();
    for cascade in gain_files().filter(|f| f.gains.structure == Structure::Cascade) {
        let name = file_name(&cascade.path);
        // A suite whose baseline is a cascade (the x500's PX4 defaults) is
        // compared with that in its own section, not with a one-loop PID.
        if matches!(scenario_of(cascade)?.0.baseline(), ControlGains::Cascade(_)) {
            continue;
        }
        let pid = gain_files().find(|f| {
            f.gains.structure == Structure::Pid && suite(f).is_some() && suite(f) == suite(cascade)
        });
        let (Some(pid), Some(cs)) = (pid, cascade.gains.score.as_ref()) else {
            failures.push(format!(
                "{name}: no one-loop PID gain file tuned on its suite to compare it with"
            ));
            continue;
        };
        let Some(ps) = pid.gains.score.as_ref() else {
            continue;
        };
        let pid_name = file_name(&pid.path);
        md += &format!(
            "\n## The cascade against the one-loop PID: {name}\n\n\
             The flight stacks' cascade (`docs/cascade.md`: angle P, then a rate PID with its \
             derivative on the measured rate's derivative), tuned on suite `{}` inside PX4's \
             documented gain ranges, beside the one-loop PID tuned on the same suite \
             (`{pid_name}`) and the paper's Table 2, each file's objective over its tuning draws \
             (penalties left out; each file's own section below recomputes its numbers). \
             `--check` fails when the cascade costs more than {CASCADE_TOLERANCE} x the PID on an \
             axis, or its Ms passes {CASCADE_MAX_MS}.{}\n\n\
             | axis | paper cost | PID cost | PID Ms | cascade cost | cascade Ms | cascade / PID | cascade gains: outer P; rate P / I / D, FF |\n\
             |---|---|---|---|---|---|---|---|\n",
            cascade
                .gains
                .provenance
                .as_ref()
                .map_or("", |p| p.scenario_name.as_str()),
            extra_limits(&report::recorded_settings(&cascade.gains)),
        );
        for (axis, c) in &cs.axes {
            let Some(p) = ps.axes.get(axis) else { continue };
            let ratio = c.cost / p.cost;
            md += &format!(
                "| {axis} | {:.4} | {:.4} | {:.3} | {:.4} | {:.3} | {ratio:.3} | {} |\n",
                p.paper_cost,
                p.cost,
                p.ms,
                c.cost,
                c.ms,
                report::loop_gains_text(&cascade.gains.axes.axis(*axis)),
            );
            if ratio.is_nan() || ratio > CASCADE_TOLERANCE {
                failures.push(format!(
                    "{name}: {axis}: the cascade's cost {:.4} is {ratio:.3} x the one-loop PID's {:.4} ({pid_name}), more than {CASCADE_TOLERANCE}",
                    c.cost, p.cost
                ));
            }
            if c.ms.is_nan() || c.ms > CASCADE_MAX_MS {
                failures.push(format!(
                    "{name}: {axis}: the cascade's Ms {:.4} is over {CASCADE_MAX_MS}",
                    c.ms
                ));
            }
        }
        md += &exports(dir, cascade, &["px4", "ardupilot"], check, failures)?.0;
    }
    Ok(md)
}

/// The sections of the cascade files tuned on a suite whose baseline is a
/// cascade (the x500 and PX4's defaults): what the tuned loops do against
/// it (each file's own section recomputes the numbers), and the PX4
/// export, which `--check` fails on if it warns.
fn baseline_sections(
    dir: &Path,
    files: &[ResultFile],
    check: bool,
    failures: &mut Vec<String>,
) -> Result<String> {
    let mut md = String::new();
    for f in files {
        let ResultFile::Gains(cascade) = f else {
            continue;
        };
        let (scenario, _) = scenario_of(cascade)?;
        let (ControlGains::Cascade(baseline), Some(score)) =
            (scenario.baseline(), cascade.gains.score.as_ref())
        else {
            continue;
        };
        let name = file_name(&cascade.path);
        let plant = cascade
            .gains
            .provenance
            .as_ref()
            .and_then(|p| p.plant.as_deref());
        let against = match plant {
            Some(p) => format!(
                " flying the plant identified from a flight log (`{p}`, spec 8). Tuned against \
                 the log's own gains"
            ),
            None => ". Tuned against the suite's baseline gains (`cascade_gains`)".to_string(),
        };
        md += &format!(
            "\n## The cascade against its suite's baseline: {name}\n\n\
             Suite `{}` (`{}`){against}, each figure over the tuning draws, penalties left out; \
             motor noise is the RMS of each loop's command over a 5 s hover caused by the gyro \
             alone, in % of full scale (spec 7f), limited by the baseline's own.\n\n\
             | axis | baseline J_step | tuned J_step | baseline J_reg | tuned J_reg | baseline Ms | tuned Ms | baseline noise % | tuned noise % | rate D (baseline; tuned) |\n\
             |---|---|---|---|---|---|---|---|---|---|\n",
            scenario.name,
            cascade
                .gains
                .provenance
                .as_ref()
                .map_or("?", |p| p.scenario.as_str()),
        );
        for (axis, a) in &score.axes {
            let opt = |v: Option<f64>, p: usize| v.map_or("-".into(), |x| format!("{x:.p$}"));
            let d = |g: &quadtune_sim::CascadeGains| g.axis(*axis).d;
            let tuned_d = match &cascade.gains.axes {
                ControlGains::Cascade(g) => d(g),
                ControlGains::Pid(_) => f64::NAN,
            };
            let untuned = if a.tuned { "" } else { " (not tuned)" };
            md += &format!(
                "| {axis}{untuned} | {:.4} | {:.4} | {} | {} | {:.3} | {:.3} | {} | {} | {:.5}; {:.5} |\n",
                a.paper_step_cost,
                a.step_cost,
                opt(a.paper_regulation_cost, 4),
                opt(a.regulation_cost, 4),
                a.paper_ms,
                a.ms,
                opt(a.paper_noise_pct, 3),
                opt(a.noise_pct, 3),
                d(&baseline),
                tuned_d,
            );
        }
        let (list, warnings) = exports(dir, cascade, &["px4"], check, failures)?;
        md += &list;
        failures.extend(
            warnings
                .into_iter()
                .map(|w| format!("{name}: its PX4 export warns: {w}")),
        );
    }
    Ok(md)
}

/// A cascade file's parameter files in `formats` (px4, ardupilot), written
/// to (with `check`, compared with) `dir/export/STEM.params` and `.parm`,
/// as a list with each file's out-of-range values; and those values'
/// warnings, every format's.
fn exports(
    dir: &Path,
    cascade: &Loaded,
    formats: &[&str],
    check: bool,
    failures: &mut Vec<String>,
) -> Result<(String, Vec<String>)> {
    let (scenario, _) = scenario_of(cascade)?;
    let stem = cascade
        .path
        .file_stem()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let exports = dir.join("export");
    if !check {
        std::fs::create_dir_all(&exports)
            .with_context(|| format!("{}: cannot create", exports.display()))?;
    }
    let mut md = String::from(
        "\nIts parameter files (`quadtune export`), and the values outside each stack's \
         documented range:\n\n",
    );
    let mut all = Vec::new();
    for &format in formats {
        let ext = if format == "px4" { "params" } else { "parm" };
        let (text, warnings) =
            crate::stacks::export_text(&cascade.path, &cascade.gains, &scenario, format)?;
        let out = exports.join(format!("{stem}.{ext}"));
        let link = format!("export/{stem}.{ext}");
        write_or_check(&out, &text, check, dir, failures)?;
        md += &format!(
            "- [{link}]({link}): {}\n",
            if warnings.is_empty() {
                "none".to_string()
            } else {
                warnings.join("; ")
            }
        );
        all.extend(warnings);
    }
    Ok((md, all))
}

/// The limits a file was tuned under beyond Ms, as a sentence (or none).
fn extra_limits(s: &TuningSettings) -> String {
    let mut limits = Vec::new();
    if let Some(t) = s.max_time_constant_s {
        limits.push(format!(
            "every loop's slowest mode within a time constant of {t} s"
        ));
    }
    if let Some(z) = s.min_damping_ratio {
        limits.push(format!(
            "its least damped mode at a damping ratio of {z} or more"
        ));
    }
    if let Some(pm) = s.min_phase_margin_deg {
        limits.push(format!("a phase margin of {pm} deg or more"));
    }
    match limits.is_empty() {
        true => String::new(),
        false => format!(" It was tuned with {} as well.", limits.join(", and ")),
    }
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
}

/// A gain file's section of REPORT.md: the comparison on its suite, the
/// perturbation check, the pictures; its check failures go to `failures`.
fn gains_section(
    args: &ReportArgs,
    file: &Loaded,
    plots: &Path,
    failures: &mut Vec<String>,
) -> Result<String> {
    let check = args.check;
    let path = &file.path;
    let (scenario, scenario_path) = scenario_of(file)?;
    let settings = report::recorded_settings(&file.gains);
    let (c, claimed) = claims(args, path, &file.gains, &scenario, &scenario_path)?;
    failures.extend(claimed);
    let name = file_name(path);
    let stem = path
        .file_stem()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let mut md = format!(
        "\n## {name}\n\nSuite `{}`; {}; joint gains {} at hover.\n\n{}",
        scenario.name,
        report::provenance_line(&file.gains),
        if c.assessment.stable {
            "stable"
        } else {
            "UNSTABLE"
        },
        report::table(&c, report::baseline_label(&scenario), "tuned")
    );
    let perturbed = report::perturbation_check(&scenario, &settings, &file.gains.axes, &c);
    md += &format!(
        "\nOn plants a few percent off the model, one parameter at a time (none of them a draw \
         the tuner flew): each tuned axis's worst case cost against its nominal claim \
         (`--check` fails beyond +{:.0} %), and against its claim over the tuning draws:\n\n{}",
        100.0 * report::PERTURBATION_TOLERANCE,
        report::perturbation_table(&perturbed)
    );
    failures.extend(report::perturbation_failures(path, &perturbed));
    let pics = write_pictures(
        plots,
        &stem,
        &scenario,
        &settings,
        (report::baseline_label(&scenario), &scenario.baseline()),
        ("tuned", &file.gains.axes),
        &file.gains.tuned,
        Some(&file.gains),
        check,
        failures,
    )?;
    md += "\nPictures:\n\n";
    for (axis, names) in pics {
        let links: Vec<String> = names
            .iter()
            .map(|n| {
                let label = n
                    .to_string_lossy()
                    .trim_start_matches(&format!("{stem}-{axis}-"))
                    .trim_end_matches(".svg")
                    .to_string();
                format!("[{label}](plots/{})", n.display())
            })
            .collect();
        md += &format!("- {axis}: {}\n", links.join(" · "));
    }
    Ok(md)
}

/// A front file's section of REPORT.md: every point re-scored and checked,
/// the table, what robustness costs, the pictures.
fn front_section(
    path: &Path,
    file: &FrontFile,
    plots: &Path,
    check: bool,
    failures: &mut Vec<String>,
) -> Result<String> {
    let front = Front::of_file(file);
    let (scenario, _) = scenario_named(path, &file.provenance.scenario)?;
    let settings = file.provenance.settings;
    let template = TuningRequest::defaults(scenario.clone(), "", settings);
    failures.extend(quadtune_tune::front::check(
        &path.display().to_string(),
        &front,
        &template,
        report::CHECK_TOLERANCE,
    ));
    let name = file_name(path);
    let mut md = format!(
        "\n## {name}: the robustness/performance front\n\n\
         Each axis tuned alone (the other loops at the paper gains) on suite `{}` under each Ms \
         limit (`paper`: the paper gains' own Ms, the worst over the draws); J_step and J_reg are \
         the objective's parts over the draws. MATLAB PID Tuner's robustness slider, as a measured \
         curve. {}.\n\n{}",
        scenario.name,
        report::front_provenance_line(&file.provenance),
        report::front_table(&front)
    );
    md += "\nPictures:";
    for (picture, svg) in report::front_pictures(&front)? {
        let results = plots.parent().unwrap_or(plots);
        write_or_check(&plots.join(&picture), &svg, check, results, failures)?;
        md += &format!(" [{}](plots/{})", picture.display(), picture.display());
    }
    md += "\n";
    Ok(md)
}

pub fn run_compare(args: &CompareArgs) -> Result<ExitCode> {
    let (a, b) = (load(&args.a)?, load(&args.b)?);
    let (scenario, _) = match &args.scenario {
        Some(p) => (Arc::new(Scenario::from_file(p)?), p.clone()),
        None => scenario_of(&a)?,
    };
    let settings = report::recorded_settings(&a.gains);
    if let Some(dir) = &args.plot {
        output::check_writable(&dir.join("probe"))?;
    }
    let c = report::compare(
        &scenario,
        settings,
        &a.gains.axes,
        &b.gains.axes,
        &b.gains.tuned,
        None,
    );
    let (la, lb) = (args.a.display().to_string(), args.b.display().to_string());
    println!(
        "Suite `{}`: {la} (A) against {lb} (B); B {} at hover.\n",
        scenario.name,
        if c.assessment.stable {
            "stable"
        } else {
            "UNSTABLE"
        }
    );
    print!("{}", report::table(&c, "A", "B"));
    if let Some(dir) = &args.plot {
        let axes: Vec<Axis> = c.rows.iter().map(|r| r.axis).collect();
        let pics = write_pictures(
            dir,
            "compare",
            &scenario,
            &settings,
            ("A", &a.gains.axes),
            ("B", &b.gains.axes),
            &axes,
            Some(&b.gains),
            false,
            &mut Vec::new(),
        )?;
        for (_, names) in pics {
            for n in names {
                println!("wrote {}", dir.join(n).display());
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
