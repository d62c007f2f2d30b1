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
