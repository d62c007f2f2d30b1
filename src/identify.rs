//! `quadtune identify LOG.ulg`: the rate plants of a PX4 flight log
//! (spec 8, `quadtune_identify`): a table on stdout (or one JSON
//! document), the plant file with `--out`, a picture per axis with
//! `--plot`; a log that cannot be identified is refused (exit 2) with
//! the reason and what to log instead, and nothing is written.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use quadtune_identify::{Identification, Settings, identify, plot};
use quadtune_sim::Axis;

use crate::output;

/// Flags of `quadtune identify`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The PX4 flight log (.ulg).
    log: PathBuf,
    /// Write the plant file here (what `optimize --plant` flies).
    #[arg(long, value_name = "PLANT.json")]
    out: Option<PathBuf>,
    /// Axes to identify, comma-separated (default: roll,pitch,yaw).
    #[arg(long, value_delimiter = ',', value_parser = ["roll", "pitch", "yaw"])]
    axis: Vec<String>,
    /// Write a picture of each axis's fit here (held-out data, frequency response, coherence).
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    /// Print the plant file on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<ExitCode> {
    if let Some(path) = &args.out {
        output::check_writable(path)?;
    }
    if let Some(dir) = &args.plot {
        output::check_writable(&dir.join("probe"))?;
    }
    let axes: Vec<Axis> = if args.axis.is_empty() {
        vec![Axis::Roll, Axis::Pitch, Axis::Yaw]
    } else {
        let mut axes = Vec::new();
        for name in &args.axis {
            let a = Axis::from_name(name).expect("clap checked the axis");
            if !axes.contains(&a) {
                axes.push(a);
            }
        }
        axes
    };
    let bytes = read_log(&args.log)?;
    let name = args
        .log
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    eprintln!(
        "quadtune: identify: {} ({} bytes)",
        args.log.display(),
        bytes.len()
    );
    let found = identify(&bytes, &name, &Settings { axes })
        .map_err(|refusal| anyhow::anyhow!("{}: cannot identify: {refusal}", args.log.display()))?;
    for w in &found.warnings {
        eprintln!("quadtune: warning: {}: {w}", args.log.display());
    }
    let text = serde_json::to_string_pretty(&found.plant).context("plant file")? + "\n";
    if let Some(out) = &args.out {
        // What `optimize --plant` would refuse is not written: a plant
        // with nothing trusted has nothing to fly.
        let p = &found.plant.axes;
        if ![&p.roll, &p.pitch, &p.yaw].iter().any(|a| a.trusted) {
            print!("{}", table(&found));
            bail!(
                "{}: no axis is trusted (the table says why), so there is no plant to fly: nothing written to {}",
                args.log.display(),
                out.display()
            );
        }
        output::write_atomically(out, |w| w.write_all(text.as_bytes()))?;
        eprintln!("quadtune: wrote {}", out.display());
    }
    if let Some(dir) = &args.plot {
        let stem = Path::new(&name)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "log".into());
        for report in found.axes.iter().filter(|a| a.fit.is_some()) {
            let svg = plot::axis_svg(&found, report).map_err(anyhow::Error::msg)?;
            let path = dir.join(format!("{stem}-identify-{}.svg", report.axis));
            output::write_atomically(&path, |w| w.write_all(svg.as_bytes()))?;
            eprintln!("quadtune: wrote {}", path.display());
        }
    }
    if args.json {
        print!("{text}");
    } else {
        print!("{}", table(&found));
    }
    Ok(ExitCode::SUCCESS)
}

/// The log's bytes, refused above the reader's limit before reading
/// ([`quadtune_ulog::read_file_bytes`]).
fn read_log(path: &Path) -> Result<Vec<u8>> {
    match quadtune_ulog::read_file_bytes(path) {
        Ok(bytes) => Ok(bytes),
        Err(quadtune_ulog::Error::FileTooLarge { size, limit, .. }) => bail!(
            "{}: {size} bytes, more than the {limit} a log may have; cut it to the flight",
            path.display()
        ),
        Err(quadtune_ulog::Error::Io { source, .. }) => {
            Err(source).with_context(|| format!("{}: cannot read", path.display()))
        }
        Err(e) => Err(e.into()),
    }
}

/// The table of a person's first look: per axis the windows, the plant
/// and the two fits.
pub fn table(found: &Identification) -> String {
    let p = &found.plant;
    let mut s = format!(
        "log {} ({} {}), {:.0} Hz, topics {}\nfilters: IMU_GYRO_CUTOFF {} Hz, IMU_DGYRO_CUTOFF {} Hz, MC_YAW_TQ_CUTOFF {}\n\n",
        p.source.file,
        if p.source.sys_name.is_empty() {
            "?"
        } else {
            &p.source.sys_name
        },
        if p.source.ver_hw.is_empty() {
            "?"
        } else {
            &p.source.ver_hw
        },
        p.rate_hz,
        found.series.topics.join(", "),
        p.filters.gyro_cutoff_hz,
        p.filters.dgyro_cutoff_hz,
        p.filters
            .yaw_torque_cutoff_hz
            .map_or("not logged".to_string(), |c| format!("{c} Hz")),
    );
    s += &format!(
        "{:<6} {:>8} {:>8} {:>10} {:>9} {:>8} {:>8} {:>8}  {}\n",
        "axis",
        "windows",
        "seconds",
        "E rad/s^2",
        "tau_m ms",
        "T_d ms",
        "fit %",
        "replay %",
        "trusted"
    );
    let ms = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1}", v * 1e3));
    let num = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
    for axis in [Axis::Roll, Axis::Pitch, Axis::Yaw] {
        let a = p.axes.get(axis).expect("a rate axis");
        let seconds = a.windows_s.iter().fold(0.0, |s, w| s + w[1] - w[0]);
        s += &format!(
            "{:<6} {:>8} {:>8.1} {:>10} {:>9} {:>8} {:>8} {:>8}  {}\n",
            axis.name(),
            a.windows_s.len(),
            seconds,
            num(a.effectiveness_rad_s2),
            ms(a.motor_time_constant_s),
            ms(a.delay_s),
            num(a.fit_pct),
            num(a.replay_fit_pct),
            match (&a.reason, a.trusted) {
                (_, true) => "yes".to_string(),
                (Some(r), false) => format!("no: {r}"),
                (None, false) => "no".to_string(),
            }
        );
    }
    if p.baseline_gains.is_none() {
        s += "\nThe log does not hold every gain PX4's export writes: no replay, and no baseline for optimize --plant.\n";
    }
    s
}
