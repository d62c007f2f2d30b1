//! `quadtune front`: the Ms-limited front and its pictures.

use crate::util::TestCommand;

#[test]
fn front_writes_its_points_and_a_picture_per_axis() {
    let dir = tempfile::tempdir().unwrap();
    let ran = TestCommand::new(&[
        "front", "--axis", "yaw", "--ms", "2.5", "--budget", "160", "--out", "f.json",
    ])
    .current_dir(dir.path())
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("f.json")).unwrap()).unwrap();
    assert_eq!(doc["schema"], "quadtune.front/1");
    let points = doc["points"].as_array().unwrap();
    assert_eq!(points.len(), 1);
    let p = &points[0];
    assert_eq!(
        (p["axis"].as_str(), p["limit"].as_str()),
        (Some("yaw"), Some("2.5"))
    );
    for key in ["ms_limit", "j_step", "j_reg", "ms", "penalty"] {
        assert!(p[key].is_f64(), "{key}: {p}");
    }
    for key in ["kp", "ki", "kd", "n", "b", "c"] {
        assert!(p["gains"][key].is_f64(), "{key}: {p}");
    }
    assert!(doc["paper"]["yaw"]["ms"].as_f64().unwrap() > 2.25);
    let svg = std::fs::read_to_string(dir.path().join("front-yaw.svg")).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..60.min(svg.len())]);
    assert!(
        ran.stdout.contains("| yaw | paper gains |"),
        "{}",
        ran.stdout
    );
}

/// `--structure cascade`: each point is a tuned cascaded loop, scored
/// beside the paper's one-loop PID, and `report --check` re-scores it.
#[test]
fn a_cascade_front_holds_cascaded_loops_that_report_rescores() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ran = TestCommand::new(&[
        "front",
        "--axis",
        "yaw",
        "--structure",
        "cascade",
        "--ms",
        "2.0",
        "--budget",
        "160",
        "--out",
        "f.json",
    ])
    .current_dir(d)
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("f.json")).unwrap()).unwrap();
    let p = &doc["points"][0];
    for key in [
        "outer_p",
        "rate_max",
        "p",
        "i",
        "d",
        "k",
        "ff",
        "int_lim",
        "d_cutoff_hz",
    ] {
        assert!(p["gains"][key].is_f64(), "{key}: {p}");
    }
    assert!(doc["paper"]["yaw"]["gains"]["kp"].is_f64());
    assert!(p["ms"].as_f64().unwrap() <= 2.0, "{p}");
    let ran = TestCommand::new(&["report", "--check", "--dir", "."])
        .current_dir(d)
        .run();
    // REPORT.md does not exist yet, so the check fails on that alone.
    assert_eq!(ran.status, 1, "{}", ran.stderr);
    assert!(ran.stderr.contains("REPORT.md: stale"), "{}", ran.stderr);
    let claims: Vec<&str> = ran
        .stderr
        .lines()
        .filter(|l| l.contains("recomputed") || l.contains("breaks"))
        .collect();
    assert!(claims.is_empty(), "{claims:?}");
}
