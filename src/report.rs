//! `quadtune report` and `quadtune compare`: every gain file of a directory
//! re-scored against the paper gains (REPORT.md, pictures, and a CI gate
//! with `--check`), or any two gain files side by side.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result, anyhow, bail};
use quadtune_sim::{Axis, Gains, Scenario, paper_scenario};
use quadtune_tune::gains::{GAINS_SCHEMA, GainFile};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::report::{self, Comparison};
use serde_json::Value;

use crate::output;

/// Flags of `quadtune report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// Recompute every file's claims and fail (exit 1) when one is off, a tuned
    /// cost is not below the paper's, the gains are unstable, or REPORT.md is
    /// stale; writes nothing.
    #[arg(long)]
    check: bool,
    /// The directory of gain files; REPORT.md and plots/ are written there.
    #[arg(long, default_value = "results", value_name = "DIR")]
    dir: PathBuf,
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

/// A gain file: its gains (validated) and the whole document.
struct Loaded {
    path: PathBuf,
    gains: GainFile,
    doc: Value,
}

fn load(path: &Path) -> Result<Loaded> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let gains = GainFile::from_json(&text, path)?;
    let doc: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    Ok(Loaded {
        path: path.to_path_buf(),
        gains,
        doc,
    })
}

/// The suite a file names: the built-in paper suite, or a scenario file
/// found as written or relative to the parent of the file's directory.
fn scenario_of(file: &Loaded) -> Result<(Arc<Scenario>, PathBuf)> {
    let named = file
        .doc
        .pointer("/provenance/scenario")
        .and_then(Value::as_str)
        .unwrap_or("built-in paper suite");
    if named.starts_with("built-in") {
        return Ok((
            Arc::new(paper_scenario()),
            PathBuf::from("scenarios/paper.json"),
        ));
    }
    let as_written = PathBuf::from(named);
    let beside = file
        .path
        .parent()
        .and_then(Path::parent)
        .map(|root| root.join(named))
        .unwrap_or_default();
    let path = if as_written.exists() {
        as_written
    } else {
        beside
    };
    let scenario = Scenario::from_file(&path).with_context(|| {
        format!(
            "{}: provenance.scenario names {named:?}",
            file.path.display()
        )
    })?;
    Ok((Arc::new(scenario), path))
}

fn settings_of(file: &Loaded) -> Result<TuningSettings> {
    report::recorded_settings(&file.doc, &file.path).map_err(|e| anyhow!(e))
}

/// The pictures of `axes` into `dir`, written atomically; returns their names.
#[allow(clippy::too_many_arguments)]
fn write_pictures(
    dir: &Path,
    stem: &str,
    scenario: &Scenario,
    settings: &TuningSettings,
    reference: &Gains,
    candidate: &Gains,
    axes: &[Axis],
    doc: Option<&Value>,
    write: bool,
) -> Result<Vec<(Axis, Vec<PathBuf>)>> {
    let mut names = Vec::new();
    for &axis in axes {
        let log = doc.and_then(|d| d.pointer(&format!("/convergence/{axis}")));
        let pics = report::pictures(stem, scenario, settings, reference, candidate, axis, log)
            .map_err(|e| anyhow!(e))?;
        let mut files = Vec::new();
        for (name, svg) in pics {
            if write {
                output::write_atomically(&dir.join(&name), |w| w.write_all(svg.as_bytes()))?;
            }
            files.push(name);
        }
        names.push((axis, files));
    }
    Ok(names)
}

pub fn run_report(args: &ReportArgs) -> Result<ExitCode> {
    let dir = &args.dir;
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the directory", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    if paths.is_empty() {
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
         objective it records, beside the suite's seed gains (the paper's Table 2). Regenerate with \
         `quadtune report`; `quadtune report --check` fails when a file's claims are off. `cost` is \
         spec 4b's step cost, `objective` adds the robustness penalties the tuner minimised \
         (100 (Ms/2 - 1) beyond Ms 2), and `ratio` is tuned cost / paper cost.\n",
    );
    let mut failures = Vec::new();
    for path in &paths {
        let file = load(path)?;
        if file.doc.get("schema").and_then(Value::as_str) != Some(GAINS_SCHEMA) {
            continue;
        }
        let (scenario, _) = scenario_of(&file)?;
        let settings = settings_of(&file)?;
        let c: Comparison = report::compare(
            &scenario,
            settings,
            &scenario.gains,
            &file.gains.axes,
            &file.gains.tuned,
        );
        failures.extend(report::check(path, &file.doc, &c));
        let name = path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let stem = path
            .file_stem()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        md += &format!(
            "\n## {name}\n\nSuite `{}`; {}; joint gains {} at hover.\n\n{}",
            scenario.name,
            report::provenance_line(&file.doc),
            if c.stable { "stable" } else { "UNSTABLE" },
            report::table(&c, "paper", "tuned")
        );
        let pics = write_pictures(
            &plots,
            &stem,
            &scenario,
            &settings,
            &scenario.gains,
            &file.gains.axes,
            &file.gains.tuned,
            Some(&file.doc),
            !args.check,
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
    }
    print!("{md}");
    let report_path = dir.join("REPORT.md");
    if args.check {
        let current = std::fs::read_to_string(&report_path).unwrap_or_default();
        if current != md {
            failures.push(format!(
                "{}: stale; run quadtune report --dir {} and commit it",
                report_path.display(),
                dir.display()
            ));
        }
        if !failures.is_empty() {
            for f in &failures {
                eprintln!("quadtune: check failed: {f}");
            }
            return Ok(ExitCode::from(1));
        }
        eprintln!(
            "quadtune: check passed: {} gain files, every claim recomputed",
            paths.len()
        );
    } else {
        output::write_atomically(&report_path, |w| w.write_all(md.as_bytes()))?;
        for f in &failures {
            eprintln!("quadtune: warning: {f}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

pub fn run_compare(args: &CompareArgs) -> Result<ExitCode> {
    let (a, b) = (load(&args.a)?, load(&args.b)?);
    let (scenario, _) = match &args.scenario {
        Some(p) => (Arc::new(Scenario::from_file(p)?), p.clone()),
        None => scenario_of(&a)?,
    };
    let settings = settings_of(&a)?;
    if let Some(dir) = &args.plot {
        output::check_writable(&dir.join("probe"))?;
    }
    let c = report::compare(
        &scenario,
        settings,
        &a.gains.axes,
        &b.gains.axes,
        &b.gains.tuned,
    );
    let (la, lb) = (args.a.display().to_string(), args.b.display().to_string());
    println!(
        "Suite `{}`: {la} (A) against {lb} (B); B {} at hover.\n",
        scenario.name,
        if c.stable { "stable" } else { "UNSTABLE" }
    );
    print!("{}", report::table(&c, "A", "B"));
    if let Some(dir) = &args.plot {
        let axes: Vec<Axis> = c.rows.iter().map(|r| r.axis).collect();
        let pics = write_pictures(
            dir,
            "compare",
            &scenario,
            &settings,
            &a.gains.axes,
            &b.gains.axes,
            &axes,
            Some(&b.doc),
            true,
        )?;
        for (_, names) in pics {
            for n in names {
                println!("wrote {}", dir.join(n).display());
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
