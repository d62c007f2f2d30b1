//! `quadtune export` and `quadtune import`: a cascade gain file to each
//! stack's parameter file and back flies the same, the one-loop PID is
//! refused, and a bad parameter file exits 2 naming its file, line and
//! parameter.

use std::path::Path;

use serde_json::Value;

use crate::common::PAPER_GAINS;
use crate::util::{Ran, TestCommand, repo};

/// Cascade gains with every term on, K = `k` on the attitude loops.
fn cascade_gains(k: f64) -> String {
    let attitude = |outer_p: f64, p: f64, i: f64, d: f64, ff: f64| {
        format!(
            r#"{{"outer_p": {outer_p}, "rate_max": 3.839724354387525, "p": {p}, "i": {i}, "d": {d}, "k": {k}, "ff": {ff}, "int_lim": 0.3, "d_cutoff_hz": 20.0}}"#
        )
    };
    format!(
        r#"{{
  "schema": "quadtune.gains/1",
  "structure": "cascade",
  "axes": {{
    "roll": {},
    "pitch": {},
    "yaw": {},
    "altitude": {{"outer_p": 1.2, "rate_max": 3.0, "p": 9.5, "i": 1.5, "d": 0.4, "k": 1.0, "ff": 0.0, "int_lim": 9.81, "d_cutoff_hz": 20.0}}
  }},
  "tuned": []
}}"#,
        attitude(3.65, 0.34, 0.083, 0.0099, 0.0003),
        attitude(5.3, 0.45, 0.27, 0.0098, 0.0005),
        attitude(4.99, 0.35, 0.02, 0.0112, 0.33),
    )
}

fn flight() -> String {
    repo().join("scenarios/flight.json").display().to_string()
}

/// Every number of two JSON documents, in the same shape, within `tol`
/// relative; the strings equal but those named in `skip`.
fn assert_close(a: &Value, b: &Value, tol: f64, skip: &[&str], at: &str) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() <= tol * x.abs().max(1.0), "{at}: {x} vs {y}");
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (k, v) in x {
                if !skip.contains(&k.as_str()) {
                    assert_close(v, &y[k], tol, skip, &format!("{at}.{k}"));
                }
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                assert_close(u, v, tol, skip, &format!("{at}[{i}]"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// `quadtune export` or `import` (`verb`) of `file` in `format` on the
/// flight suite, writing `out`, run in `dir`.
fn convert(dir: &Path, verb: &str, file: &str, format: &str, out: &str) -> Ran {
    TestCommand::new(&[
        verb,
        file,
        "--format",
        format,
        "--scenario",
        &flight(),
        "--out",
        out,
    ])
    .current_dir(dir)
    .run()
}

fn simulate(dir: &Path, gains: &str) -> Value {
    TestCommand::new(&[
        "simulate",
        "--scenario",
        &flight(),
        "--gains",
        gains,
        "--json",
    ])
    .current_dir(dir)
    .run()
    .json()
}

/// export, then import, then simulate: the same gains (ArduPilot's with K
/// folded into P, I and D) and every metric of every flight case to 1e-9.
#[test]
fn export_then_import_flies_the_same_to_1e_9() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (format, file, k) in [
        ("px4", "v.params", 1.25),
        ("ardupilot", "v.parm", 1.0),
        ("ardupilot", "k.parm", 1.25),
    ] {
        std::fs::write(d.join("cascade.json"), cascade_gains(k)).unwrap();
        let ran = convert(d, "export", "cascade.json", format, file);
        assert_eq!(ran.status, 0, "{}", ran.stderr);
        // Table 1's hover throttle, 0.162, is below ArduPilot's documented range.
        if format == "ardupilot" {
            assert!(
                ran.stderr
                    .contains("warning: MOT_THST_HOVER = 0.162140185120787"),
                "{}",
                ran.stderr
            );
        }
        let ran = convert(d, "import", file, format, "back.json");
        assert_eq!(ran.status, 0, "{}", ran.stderr);
        let read = |name: &str| -> Value {
            serde_json::from_str(&std::fs::read_to_string(d.join(name)).unwrap()).unwrap()
        };
        let (mut sent, back) = (read("cascade.json"), read("back.json"));
        if format == "ardupilot" {
            for axis in ["roll", "pitch", "yaw"] {
                let g = &mut sent["axes"][axis];
                let k = g["k"].as_f64().unwrap();
                for term in ["p", "i", "d"] {
                    g[term] = (k * g[term].as_f64().unwrap()).into();
                }
                g["k"] = 1.0.into();
            }
        }
        assert_close(&sent["axes"], &back["axes"], 1e-12, &[], format);
        assert_close(
            &simulate(d, "cascade.json"),
            &simulate(d, "back.json"),
            1e-9,
            &["gains"],
            format,
        );
    }
}

#[test]
fn a_one_loop_pid_file_is_refused_with_what_to_run_instead() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("pid.json"), PAPER_GAINS).unwrap();
    for format in ["px4", "ardupilot"] {
        TestCommand::new(&["export", "pid.json", "--format", format, "--out", "x"])
            .current_dir(dir.path())
            .run()
            .assert_bad_input(&[
                "pid.json: structure pid",
                "fly a cascade",
                "quadtune optimize --axis all --structure cascade --seed-gains pid.json",
            ]);
        assert!(!dir.path().join("x").exists());
    }
}

/// A vehicle's whole parameter dump imports; what quadtune does not model
/// is counted on stderr. Then each kind of bad file exits 2 naming the
/// file, the line and the parameter, and writes nothing.
#[test]
fn a_whole_dump_imports_and_bad_files_name_file_line_and_parameter() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("cascade.json"), cascade_gains(1.0)).unwrap();
    for (format, file) in [("px4", "v.params"), ("ardupilot", "v.parm")] {
        let ran = convert(d, "export", "cascade.json", format, file);
        assert_eq!(ran.status, 0, "{}", ran.stderr);
    }
    let px4 = std::fs::read_to_string(d.join("v.params")).unwrap();
    let parm = std::fs::read_to_string(d.join("v.parm")).unwrap();
    // A vehicle flying PX4's default yaw torque low-pass (2 Hz).
    let mut dump = px4.replacen(
        "\tMC_YAW_TQ_CUTOFF\t0.000000000000000000",
        "\tMC_YAW_TQ_CUTOFF\t2.000000000000000000",
        1,
    );
    assert_ne!(dump, px4);
    let mut parm_dump = parm.clone();
    for i in 0..300 {
        dump += &format!("1\t1\tCAL_ACC{i}_ID\t{i}\t6\n");
        parm_dump += &format!("SERIAL{i}_BAUD,57\n");
    }
    std::fs::write(d.join("dump.params"), dump).unwrap();
    std::fs::write(d.join("dump.parm"), parm_dump).unwrap();
    for (format, file) in [("px4", "dump.params"), ("ardupilot", "dump.parm")] {
        let ran = convert(d, "import", file, format, "g.json");
        assert_eq!(ran.status, 0, "{}", ran.stderr);
        assert!(
            ran.stderr
                .contains(&format!("{file}: 300 parameters quadtune does not model")),
            "{}",
            ran.stderr
        );
        if format == "px4" {
            assert!(
                ran.stderr.contains("dump.params: MC_YAW_TQ_CUTOFF = 2 Hz"),
                "{}",
                ran.stderr
            );
        }
    }

    let line_of = |text: &str, name: &str| {
        1 + text
            .lines()
            .position(|l| l.contains(&format!("\t{name}\t")) || l.starts_with(&format!("{name},")))
            .unwrap()
    };
    let roll_p = line_of(&px4, "MC_ROLLRATE_P");
    let ang_p = line_of(&parm, "ATC_ANG_RLL_P");
    let bad: [(&str, &str, String, Vec<String>); 9] = [
        (
            "px4",
            "missing.params",
            px4.lines()
                .filter(|l| !l.contains("\tMC_ROLL_P\t"))
                .map(|l| format!("{l}\n"))
                .collect(),
            vec!["missing.params: MC_ROLL_P: missing".into()],
        ),
        (
            "px4",
            "nan.params",
            px4.replacen("\tMC_ROLLRATE_P\t0.", "\tMC_ROLLRATE_P\tx0.", 1),
            vec![format!("nan.params:{roll_p}:"), "MC_ROLLRATE_P".into()],
        ),
        (
            "px4",
            "short.params",
            px4.replacen("\tMC_ROLLRATE_P\t", "\tMC_ROLLRATE_P ", 1),
            vec![format!("short.params:{roll_p}:")],
        ),
        (
            "px4",
            "other.params",
            parm.clone(),
            vec![
                "other.params:".into(),
                "ArduPilot .parm file".into(),
                "--format ardupilot".into(),
            ],
        ),
        (
            "ardupilot",
            "missing.parm",
            parm.lines()
                .filter(|l| !l.starts_with("PSC_VELZ_P,"))
                .map(|l| format!("{l}\n"))
                .collect(),
            vec!["missing.parm: PSC_VELZ_P: missing".into()],
        ),
        (
            "ardupilot",
            "nan.parm",
            parm.replacen("ATC_ANG_RLL_P,", "ATC_ANG_RLL_P,fast", 1),
            vec![format!("nan.parm:{ang_p}:"), "ATC_ANG_RLL_P".into()],
        ),
        (
            "ardupilot",
            "three.parm",
            parm.replacen("ATC_ANG_RLL_P,", "ATC_ANG_RLL_P,1,", 1),
            vec![format!("three.parm:{ang_p}:")],
        ),
        (
            "ardupilot",
            "negative.parm",
            parm.replacen("ATC_RAT_RLL_P,", "ATC_RAT_RLL_P,-", 1),
            vec!["negative.parm: axes.roll.p: must be >= 0, got -0.".into()],
        ),
        (
            "ardupilot",
            "other.parm",
            px4.clone(),
            vec![
                "other.parm:".into(),
                "PX4 (QGroundControl) parameter file".into(),
                "--format px4".into(),
            ],
        ),
    ];
    for (format, file, text, expected) in bad {
        std::fs::write(d.join(file), text).unwrap();
        let ran = convert(d, "import", file, format, "bad.json");
        let expected: Vec<&str> = expected.iter().map(String::as_str).collect();
        ran.assert_bad_input(&expected);
        assert!(!d.join("bad.json").exists(), "{file}");
    }
}
