//! `quadtune assess`: is a gain set stable at hover, and by how much? The
//! closed-loop eigenvalues (continuous and sampled), the slowest and
//! least-damped modes, and each axis's margins. Exit status 1 when unstable.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use quadtune_sim::Axis;
use quadtune_tune::analysis::assess::margins_table;
use quadtune_tune::analysis::assess::{Assessment, LoopModel, Mode, state_name};

use crate::inputs;

/// Flags of `quadtune assess`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Gain file to assess (default: the scenario's seed gains).
    #[arg(long, value_name = "GAINS.json")]
    gains: Option<PathBuf>,
    /// Scenario whose vehicle and control rate to use (default: the built-in paper suite).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Print one JSON document on stdout instead of the report.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<ExitCode> {
    let loaded = inputs::scenario(args.scenario.as_deref())?;
    let (gains, gains_source) = inputs::gains(args.gains.as_ref(), &loaded.scenario)?;
    let assessment = LoopModel::new(&loaded.scenario).assess(gains);
    if args.json {
        let mut doc = assessment.to_json();
        doc["gains"] = gains_source.into();
        doc["scenario"] = loaded.source.into();
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        print!(
            "{}",
            report(
                &assessment,
                &gains_source,
                &loaded.source,
                loaded.scenario.simulation.control_hz
            )
        );
    }
    Ok(if assessment.is_stable() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(crate::exit::VERDICT)
    })
}

fn report(a: &Assessment, gains: &str, scenario: &str, control_hz: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "gains: {gains}, vehicle of {scenario}, linearised at hover\n"
    );
    let verdict = |ok: bool| if ok { "stable" } else { "UNSTABLE" };
    let _ = writeln!(
        s,
        "verdict: {}\n  continuous time: {} ({} controlled eigenvalues, largest real part {:.4} 1/s)\n  sampled at {control_hz} Hz: {} (spectral radius {:.6})",
        verdict(a.is_stable()).to_uppercase(),
        verdict(a.stable),
        a.modes.len(),
        a.modes.first().map_or(f64::NAN, |m| m.eigenvalue.re),
        verdict(a.discrete_stable),
        a.discrete_spectral_radius,
    );
    if !a.uncontrolled.is_empty() {
        let names: Vec<String> = a
            .uncontrolled
            .iter()
            .map(|(st, _)| state_name(*st))
            .collect();
        let _ = writeln!(
            s,
            "  not in any loop: {} (eigenvalues {}; the loops do not control position)",
            names.join(", "),
            a.uncontrolled
                .iter()
                .map(|(_, l)| format!("{}", l.re))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let _ = writeln!(s, "\n{}", margins_table(&a.margins, &Axis::ALL));
    let _ = writeln!(s, "modes per axis:");
    for axis in Axis::ALL {
        if let (Some(slow), Some(light)) = (a.slowest(Some(axis)), a.least_damped(Some(axis))) {
            let _ = writeln!(
                s,
                "  {:<9} slowest {}   least damped {}",
                axis.name(),
                mode(slow),
                mode(light)
            );
        }
    }
    let _ = writeln!(s, "\neigenvalues (continuous, 1/s):");
    for m in a.modes.iter().filter(|m| m.eigenvalue.im >= 0.0) {
        let l = m.eigenvalue;
        let im = if l.im > 0.0 {
            format!(" +/- {:.4}j", l.im)
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "  {:>12.4}{im:<16} {:<9} zeta {:>7.4}  tau {:>9.4} s",
            l.re,
            m.axis.name(),
            m.damping_ratio,
            m.time_constant_s
        );
    }
    s
}

fn mode(m: &Mode) -> String {
    let l = m.eigenvalue;
    format!(
        "{:.4}{:+.4}j (tau {:.3} s, zeta {:.3})",
        l.re,
        l.im.abs(),
        m.time_constant_s,
        m.damping_ratio
    )
}
