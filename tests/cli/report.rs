//! `quadtune report`: the committed results, `--check` and regeneration.

use crate::util::{TestCommand, repo};

/// A copy of results/ (its exports, pictures and fleet) and scenarios/ in
/// a scratch directory.
fn results_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for sub in [
        "results",
        "results/export",
        "results/plots",
        "results/fleet",
        "scenarios",
    ] {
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

/// Each run recomputes every committed claim (a minute of CI), so this
/// test holds three: the committed results pass, JSON that is neither a
/// gain nor a front file is skipped, and edits are named.
#[test]
fn report_check_passes_on_the_committed_results_and_names_an_edited_number() {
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
    assert!(ran.stdout.contains("| roll | tuned |"), "{}", ran.stdout);
    assert!(
        ran.stderr
            .contains("skipping results/scenario.json: not a gain or front file"),
        "{}",
        ran.stderr
    );
    // Claims edited by hand, a gain edited, a picture, a fleet file, and a
    // file that turns its own Ms limit off: each is named, in one run whose
    // gate holds Ms 1.1 from the command line (issue 28, item 8).
    let edit = |rel: &str, f: &dyn Fn(&mut serde_json::Value)| {
        let path = d.join(rel);
        let mut doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        f(&mut doc);
        std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    };
    let scale =
        |v: &mut serde_json::Value, by: f64| *v = serde_json::json!(v.as_f64().unwrap() * by);
    edit("results/paper-gains.json", &|doc| {
        scale(&mut doc["score"]["axes"]["roll"]["cost"], 0.9);
        scale(&mut doc["axes"]["yaw"]["kd"], 1.5);
    });
    edit("results/flight-gains.json", &|doc| {
        doc["provenance"]["settings"]["max_ms"] = serde_json::Value::Null;
        scale(&mut doc["score"]["axes"]["roll"]["step"]["median"], 1.001);
    });
    edit("results/fleet/v00-gains.json", &|doc| {
        scale(&mut doc["score"]["axes"]["pitch"]["paper_ms"], 1.01);
    });
    let svg = d.join("results/plots/flight-gains-roll-step.svg");
    let picture = std::fs::read(&svg).unwrap();
    std::fs::write(&svg, [picture.as_slice(), b" "].concat()).unwrap();
    let ran = TestCommand::new(&["report", "--check", "--max-ms", "1.1"])
        .current_dir(d)
        .run();
    assert_eq!(ran.status, 1, "{}", ran.stderr);
    for said in [
        "results/paper-gains.json: score.axes.roll.cost: the file claims",
        "results/flight-gains.json: score.axes.roll.step.median: the file claims",
        "results/paper-gains.json: score.axes.yaw.",
        "results/flight-gains.json: roll: Ms ",
        "breaks the limit 1.1",
        "results/fleet/v00-gains.json: score.axes.pitch.paper_ms: the file claims",
        "results/plots/flight-gains-roll-step.svg: stale",
    ] {
        assert!(ran.stderr.contains(said), "{said:?} in {}", ran.stderr);
    }
    // The first run passed on these files as committed: the edits alone
    // failed this one.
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
    // 1.3 MB before the flight-log workflow (issue 30) added its plant,
    // gain file, export and 13 pictures.
    assert!(
        total < 1_700_000,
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
