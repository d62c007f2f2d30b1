//! `quadtune assess`: stability, eigenvalues and loop margins.

use crate::common::{PAPER_GAINS, spec_ms};
use crate::util::TestCommand;

const MARGIN_KEYS: [&str; 9] = [
    "phase_margin_deg",
    "crossover_rad_s",
    "delay_margin_s",
    "gain_margin_upper",
    "gain_margin_upper_freq_rad_s",
    "gain_margin_lower",
    "gain_margin_lower_freq_rad_s",
    "ms",
    "mt",
];

#[test]
fn assess_reports_the_paper_gains_stable_with_their_margins() {
    let doc = TestCommand::new(&["assess", "--json"]).run().json();
    assert_eq!(doc["stable"], true);
    let eig = doc["eigenvalues"].as_array().unwrap();
    assert_eq!(eig.len(), 24);
    assert!(eig.iter().all(|z| z.as_array().unwrap().len() == 2));
    for axis in ["roll", "pitch", "yaw", "altitude"] {
        for key in MARGIN_KEYS {
            assert!(doc["axes"][axis][key].is_f64(), "{axis} {key}");
        }
    }
    // python-control's stability_margins on the spec's roll loop: PM 18.041 deg at 12.1023 rad/s, GM 3.6719.
    let roll = &doc["axes"]["roll"];
    assert!((roll["phase_margin_deg"].as_f64().unwrap() - 18.041).abs() < 1e-3);
    assert!((roll["crossover_rad_s"].as_f64().unwrap() - 12.1023).abs() < 1e-4);
    assert!((roll["gain_margin_upper"].as_f64().unwrap() - 3.6719).abs() < 1e-4);
    // python-control's 1/min|1 + L(jw)|: Ms 3.46018650 at 12.9338 rad/s; the
    // closed form of spec 4b on a dense grid here agrees.
    let python_control = 3.46018650;
    assert!((spec_ms(0.048, 0.15, 1.0, 0.01, 1.2, 100.0) - python_control).abs() < 1e-7);
    assert!((roll["ms"].as_f64().unwrap() - python_control).abs() < 1e-7);
    let sim = TestCommand::new(&["simulate", "--json"]).run().json();
    let ms = sim["axes"]["roll"]["margins"]["ms"].as_f64().unwrap();
    assert!((ms - python_control).abs() < 1e-7, "{ms}");
}

#[test]
fn assess_exits_1_for_unstable_gains_2_for_bad_input_and_3_for_a_missing_file() {
    let dir = tempfile::tempdir().unwrap();
    let unstable = PAPER_GAINS.replace(
        r#""kp": 1.0, "ki": 0.01, "kd": 1.2"#,
        r#""kp": 1.0, "ki": 0.0, "kd": 0.0"#,
    );
    std::fs::write(dir.path().join("p.json"), unstable).unwrap();
    let ran = TestCommand::new(&["assess", "--gains", "p.json", "--json"])
        .current_dir(dir.path())
        .run();
    assert_eq!(ran.status, 1, "{}", ran.stderr);
    let doc: serde_json::Value = serde_json::from_str(&ran.stdout).unwrap();
    assert_eq!(doc["stable"], false);
    assert_eq!(doc["least_damped_mode"]["axis"], "roll");
    let table = TestCommand::new(&["assess", "--gains", "p.json"])
        .current_dir(dir.path())
        .run();
    assert_eq!(table.status, 1);
    assert!(table.stdout.contains("UNSTABLE"), "{}", table.stdout);
    TestCommand::new(&["assess", "--gains", "nope.json"])
        .current_dir(dir.path())
        .run()
        .assert_io_failure(&["nope.json: cannot read"]);
    std::fs::write(
        dir.path().join("bad.json"),
        "{\"schema\": \"quadtune.gains/1\"}",
    )
    .unwrap();
    TestCommand::new(&["assess", "--gains", "bad.json"])
        .current_dir(dir.path())
        .run()
        .assert_bad_input(&["bad.json: missing field `axes`"]);
}
