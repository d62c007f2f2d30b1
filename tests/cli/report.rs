//! `quadtune report`: the committed results, `--check` and regeneration.

use crate::util::{TestCommand, repo};

/// A copy of results/ (with its exports) and scenarios/ in a scratch directory.
fn results_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["results", "results/export", "scenarios"] {
        std::fs::create_dir_all(dir.path().join(sub)).unwrap();
        for entry in std::fs::read_dir(repo().join(sub)).unwrap() {
            let p = entry.unwrap().path();
            if p.is_file() {
                std::fs::copy(&p, dir.path().join(sub).join(p.file_name().unwrap())).unwrap();
            }
        }
    }
    dir
}

#[test]
fn report_check_passes_on_the_committed_results_and_names_an_edited_number() {
    let dir = results_copy();
    let d = dir.path();
    let ran = TestCommand::new(&["report", "--check"])
        .current_dir(d)
        .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert!(ran.stdout.contains("| roll | tuned |"), "{}", ran.stdout);
    // Edit the claimed roll cost of the paper file by hand.
    let path = d.join("results/paper-gains.json");
    let original = std::fs::read_to_string(&path).unwrap();
    let mut doc: serde_json::Value = serde_json::from_str(&original).unwrap();
    let claimed = doc["score"]["axes"]["roll"]["cost"].as_f64().unwrap();
    doc["score"]["axes"]["roll"]["cost"] = serde_json::json!(claimed * 0.9);
    std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    let ran = TestCommand::new(&["report", "--check"])
        .current_dir(d)
        .run();
    assert_eq!(ran.status, 1, "{}", ran.stderr);
    assert!(
        ran.stderr
            .contains("results/paper-gains.json: roll: the file claims cost"),
        "{}",
        ran.stderr
    );
    // A gain edited by hand: the recomputed cost no longer matches its claim.
    let mut doc: serde_json::Value = serde_json::from_str(&original).unwrap();
    doc["axes"]["yaw"]["kd"] = serde_json::json!(doc["axes"]["yaw"]["kd"].as_f64().unwrap() * 1.5);
    std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    let ran = TestCommand::new(&["report", "--check"])
        .current_dir(d)
        .run();
    assert_eq!(ran.status, 1);
    assert!(
        ran.stderr.contains("results/paper-gains.json: yaw:"),
        "{}",
        ran.stderr
    );
    std::fs::write(&path, &original).unwrap();
    assert_eq!(
        TestCommand::new(&["report", "--check"])
            .current_dir(d)
            .run()
            .status,
        0
    );
}

/// The committed results are sized for their readers: a gain file (24
/// numbers a tool reads, with its scores and a thinned log) within 64 KB,
/// each picture within 40 KB, the whole of results/ within 1.5 MB besides
/// the fleet's gain files (one per airframe of `scenarios/fleet.json`, 50,
/// each within the 64 KB).
#[test]
fn committed_results_are_sized_for_their_readers() {
    let mut total = 0;
    let mut fleet_gain_files = 0;
    let mut walk = vec![repo().join("results")];
    while let Some(dir) = walk.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk.push(path);
                continue;
            }
            let size = std::fs::metadata(&path).unwrap().len();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if dir.ends_with("results/fleet") && name.ends_with("-gains.json") {
                fleet_gain_files += 1;
            } else {
                total += size;
            }
            let limit = if name.ends_with("-gains.json") {
                64 << 10
            } else if name.ends_with(".svg") {
                40 << 10
            } else {
                u64::MAX
            };
            assert!(size <= limit, "{}: {size} bytes", path.display());
        }
    }
    assert!(
        fleet_gain_files <= 50,
        "{fleet_gain_files} fleet gain files"
    );
    assert!(
        total < 1_500_000,
        "results/ holds {total} bytes besides the fleet's gain files"
    );
}

#[test]
fn report_regenerates_byte_identically() {
    let dir = results_copy();
    let d = dir.path();
    let before = std::fs::read(d.join("results/REPORT.md")).unwrap();
    let ran = TestCommand::new(&["report"]).current_dir(d).run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert_eq!(std::fs::read(d.join("results/REPORT.md")).unwrap(), before);
    for ext in ["params", "parm"] {
        let name = format!("results/export/flight-cascade-gains.{ext}");
        assert_eq!(
            std::fs::read(d.join(&name)).unwrap(),
            std::fs::read(repo().join(&name)).unwrap(),
            "{name}"
        );
    }
    for entry in std::fs::read_dir(repo().join("results/plots")).unwrap() {
        let p = entry.unwrap().path();
        let fresh = std::fs::read(d.join("results/plots").join(p.file_name().unwrap())).unwrap();
        assert!(
            fresh == std::fs::read(&p).unwrap(),
            "{} differs",
            p.display()
        );
    }
}

#[test]
fn report_skips_json_that_is_neither_gains_nor_front() {
    let dir = results_copy();
    let d = dir.path();
    std::fs::copy(
        repo().join("scenarios/paper.json"),
        d.join("results/scenario.json"),
    )
    .unwrap();
    let ran = TestCommand::new(&["report", "--check"])
        .current_dir(d)
        .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert!(
        ran.stderr
            .contains("skipping results/scenario.json: not a gain or front file"),
        "{}",
        ran.stderr
    );
}

/// A committed export that no longer matches its gain file fails the check,
/// named; so does a cascade that the PID tuned on its suite beats by more
/// than 10 % on an axis.
#[test]
fn report_check_names_a_stale_export_and_a_cascade_worse_than_the_pid() {
    let dir = results_copy();
    let d = dir.path();
    let parm = d.join("results/export/flight-cascade-gains.parm");
    let text = std::fs::read_to_string(&parm).unwrap();
    std::fs::write(
        &parm,
        text.replacen("ATC_RAT_RLL_P,0.", "ATC_RAT_RLL_P,0.1", 1),
    )
    .unwrap();
    let path = d.join("results/flight-gains.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    // A PID file claiming a tenth of its yaw cost (its own check fails too).
    let yaw = &mut v["score"]["axes"]["yaw"]["cost"];
    let claimed = yaw.as_f64().unwrap() / 10.0;
    *yaw = claimed.into();
    std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let ran = TestCommand::new(&["report", "--check"])
        .current_dir(d)
        .run();
    assert_eq!(ran.status, 1, "{}", ran.stderr);
    for expected in [
        "results/export/flight-cascade-gains.parm: stale".to_string(),
        "flight-cascade-gains.json: yaw: the cascade's cost".to_string(),
        format!("x the one-loop PID's {claimed:.4}"),
    ] {
        assert!(ran.stderr.contains(&expected), "{expected}: {}", ran.stderr);
    }
}
