//! `quadtune identify` and `optimize --plant` (spec 8): from a log the
//! simulator writes to a PX4 parameter file that imports back, and the
//! refusals, each exiting 2 with its reason and writing nothing.

use std::path::Path;

use crate::util::{TestCommand, files_in, repo};

fn scenario(name: &str) -> String {
    repo().join("scenarios").join(name).display().to_string()
}

fn fly_log(dir: &Path, extra: &[&str]) {
    let payload = scenario("x500-payload.json");
    let mut args = vec!["simulate", "--scenario", &payload, "--ulog", "flight.ulg"];
    args.extend_from_slice(extra);
    let ran = TestCommand::new(&args).current_dir(dir).run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
}

/// `optimize --scenario x500.json --plant plant.json --axis roll` in `d`.
fn optimize_on(d: &Path, budget: &str, extra: &[&str]) -> crate::util::Ran {
    let x500 = scenario("x500.json");
    let mut args = vec![
        "optimize",
        "--scenario",
        &x500,
        "--plant",
        "plant.json",
        "--axis",
        "roll",
        "--budget",
        budget,
    ];
    args.extend_from_slice(extra);
    TestCommand::new(&args).current_dir(d).run()
}

#[test]
fn a_log_becomes_a_plant_a_tuned_gain_file_and_a_params_file_that_imports_back() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fly_log(
        d,
        &[
            "--excite",
            "roll,pitch",
            "--excite-s",
            "8",
            "--excite-rad",
            "0.1",
        ],
    );
    let ran = TestCommand::new(&[
        "identify",
        "flight.ulg",
        "--out",
        "plant.json",
        "--plot",
        ".",
        "--json",
    ])
    .current_dir(d)
    .run();
    let plant = ran.json();
    assert_eq!(plant["schema"], "quadtune.plant/1");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("plant.json")).unwrap()).unwrap();
    assert_eq!(written, plant, "--out writes what --json prints");
    for axis in ["roll", "pitch"] {
        assert_eq!(
            plant["axes"][axis]["trusted"], true,
            "{axis}: {}",
            plant["axes"][axis]
        );
        assert!(d.join(format!("flight-identify-{axis}.svg")).exists());
    }
    assert_eq!(
        plant["axes"]["yaw"]["trusted"], false,
        "yaw was not excited"
    );
    assert!(plant["baseline_gains"].is_object());
    assert_eq!(plant["logged_gains"]["MC_ROLLRATE_P"], 0.15);

    let ran = optimize_on(d, "600", &["--out", "tuned.json"]);
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let tuned: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("tuned.json")).unwrap()).unwrap();
    assert_eq!(tuned["provenance"]["plant"], "plant.json");
    // The baseline is the log's own gains: PX4's defaults here.
    assert_eq!(tuned["axes"]["pitch"]["p"], 0.15);
    // The log's gains seed the search and are its baseline, so the score
    // compares with them, flown on the identified plant.
    let roll = &tuned["score"]["axes"]["roll"];
    let (cost, logged) = (
        roll["cost"].as_f64().unwrap(),
        roll["paper_cost"].as_f64().unwrap(),
    );
    assert!(cost < logged, "tuned {cost} vs the log's gains {logged}");

    let x500 = scenario("x500.json");
    let ran = TestCommand::new(&[
        "export",
        "tuned.json",
        "--format",
        "px4",
        "--scenario",
        &x500,
        "--out",
        "tuned.params",
    ])
    .current_dir(d)
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let ran = TestCommand::new(&[
        "import",
        "tuned.params",
        "--format",
        "px4",
        "--scenario",
        &x500,
        "--out",
        "back.json",
    ])
    .current_dir(d)
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let back: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("back.json")).unwrap()).unwrap();
    for field in ["outer_p", "p", "i", "d"] {
        let (a, b) = (
            tuned["axes"]["roll"][field].as_f64().unwrap(),
            back["axes"]["roll"][field].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() <= 1e-6 * a.abs().max(1e-3),
            "roll.{field}: {a} vs {b}"
        );
    }
}

#[test]
fn logs_that_cannot_be_identified_exit_2_with_the_reason_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fly_log(
        d,
        &["--excite", "roll", "--excite-s", "4", "--log-hz", "50"],
    );
    let sample = repo()
        .join("tests/data/ulog/sample.ulg")
        .display()
        .to_string();
    std::fs::write(d.join("junk.ulg"), b"this is not a flight log").unwrap();
    for (log, reason) in [
        ("flight.ulg", "logged at 50 Hz"),
        (sample.as_str(), "actuator_controls_0 is logged at 50 Hz"),
        ("junk.ulg", "not a readable ULog"),
    ] {
        let ran = TestCommand::new(&["identify", log, "--out", "plant.json", "--plot", "."])
            .current_dir(d)
            .run();
        ran.assert_bad_input(&["cannot identify", reason]);
        assert!(
            ran.stderr.contains("SDLOG_PROFILE") || reason.contains("ULog"),
            "{}",
            ran.stderr
        );
    }
    let mut files = files_in(d);
    files.sort();
    assert_eq!(files, ["flight.ulg", "junk.ulg"], "nothing written");
    TestCommand::new(&["identify", "missing.ulg"])
        .current_dir(d)
        .run()
        .assert_io_failure(&["missing.ulg: cannot read"]);
}

#[test]
fn optimize_refuses_a_plant_with_no_trusted_axis_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fly_log(d, &["--excite", "roll", "--excite-s", "6"]);
    let ran = TestCommand::new(&["identify", "flight.ulg", "--out", "plant.json"])
        .current_dir(d)
        .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    // A plant file with nothing trusted (identify writes none: below).
    let mut plant: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("plant.json")).unwrap()).unwrap();
    plant["axes"]["roll"]["trusted"] = false.into();
    plant["axes"]["roll"]["reason"] = "a test's".into();
    std::fs::write(d.join("plant.json"), plant.to_string()).unwrap();
    optimize_on(d, "100", &[]).assert_bad_input(&["plant.json", "axes: no axis is trusted"]);
}

/// A log whose every axis is untrusted (1.2 s of yaw: too short for the
/// three folds trust needs) prints its table and why, but writes no
/// plant file: `optimize --plant` would refuse it.
#[test]
fn identify_writes_no_plant_file_with_nothing_trusted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fly_log(d, &["--excite", "yaw", "--excite-s", "1.2"]);
    let ran = TestCommand::new(&["identify", "flight.ulg", "--out", "plant.json"])
        .current_dir(d)
        .run();
    ran.assert_bad_input(&["no axis is trusted", "nothing written to plant.json"]);
    assert!(ran.stdout.contains("s longer"), "{}", ran.stdout);
    assert_eq!(files_in(d), ["flight.ulg"], "nothing written");
}
