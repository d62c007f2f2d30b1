//! End-to-end tests of the `quadtune` command line.

mod util;

use util::{TestCommand, files_in, repo};

const PAPER_GAINS: &str = r#"{
  "schema": "quadtune.gains/1",
  "axes": {
    "roll":     {"kp": 1.0, "ki": 0.01, "kd": 1.2, "n": 100.0, "b": 1.0, "c": 1.0},
    "pitch":    {"kp": 1.0, "ki": 0.01, "kd": 1.0, "n": 100.0, "b": 1.0, "c": 1.0},
    "yaw":      {"kp": 0.8, "ki": 0.01, "kd": 1.1, "n": 100.0, "b": 1.0, "c": 1.0},
    "altitude": {"kp": 3.0, "ki": 0.85, "kd": 3.0, "n": 100.0, "b": 1.0, "c": 1.0}
  },
  "tuned": [],
  "provenance": {"tool": "hand", "method": "Table 2"}
}"#;

const METRIC_KEYS: [&str; 10] = [
    "rise_time_s",
    "overshoot_pct",
    "settling_time_s",
    "itae",
    "iae",
    "ise",
    "peak",
    "peak_time_s",
    "steady_state_error",
    "effort",
];

#[test]
fn simulate_runs_the_built_in_paper_suite_from_any_directory() {
    let dir = tempfile::tempdir().unwrap();
    let doc = TestCommand::new(&["simulate", "--json"])
        .current_dir(dir.path())
        .run()
        .json();
    assert_eq!(doc["scenario"]["name"], "paper");
    let cases = doc["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 4);
    // Spec 4b's 4.741, 4.285, 6.243, 11.805, to the nine digits of an
    // independent implementation of spec sections 2-4b in Python (its own
    // plant, RK4, PID, mixer, anti-windup and metrics; none of this code).
    for (case, (axis, expected)) in cases.iter().zip([
        ("roll", 4.74051800),
        ("pitch", 4.28528258),
        ("yaw", 6.24310641),
        ("altitude", 11.8048175),
    ]) {
        let m = &case["axes"][axis];
        for key in METRIC_KEYS {
            assert!(m[key].is_f64(), "{axis} {key}: {m}");
        }
        let cost = m["cost"].as_f64().unwrap();
        assert!((cost - expected).abs() < 1e-7 * expected, "{axis}: {cost}");
    }
    // The suite's cost is the sum over its axes (spec 4b).
    let total = doc["cost"].as_f64().unwrap();
    assert!((total - 27.0737245).abs() < 1e-7 * 27.07, "{total}");
    // Nothing but the document on stdout; nothing written.
    assert!(files_in(dir.path()).is_empty());
}

#[test]
fn simulate_table_shows_each_case_and_the_suite_cost() {
    let ran = TestCommand::new(&["simulate"]).run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    for needle in [
        "roll-step",
        "pitch-step",
        "yaw-step",
        "altitude-step",
        "roll 4.741",
        "altitude 11.805",
    ] {
        assert!(ran.stdout.contains(needle), "{needle}:\n{}", ran.stdout);
    }
}

#[test]
fn out_writes_one_csv_for_one_case_with_the_spec_columns() {
    let dir = tempfile::tempdir().unwrap();
    let ran = TestCommand::new(&["simulate", "--case", "yaw-step", "--out", "traj.csv"])
        .current_dir(dir.path())
        .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert_eq!(files_in(dir.path()), ["traj.csv"]);
    let text = std::fs::read_to_string(dir.path().join("traj.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "t",
        "x",
        "y",
        "z",
        "vx",
        "vy",
        "vz",
        "roll",
        "pitch",
        "yaw",
        "roll_rate",
        "pitch_rate",
        "yaw_rate",
        "omega1",
        "omega2",
        "omega3",
        "omega4",
        "ref_roll",
        "ref_pitch",
        "ref_yaw",
        "ref_altitude",
        "u1",
        "u2",
        "u3",
        "u4",
    ] {
        assert!(header.contains(&col), "{col} missing from {header:?}");
    }
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 10_001); // 10 s at 1 kHz, both ends
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let last = rows.last().unwrap();
    assert_eq!(last[col("t")], 10.0);
    assert_eq!(last[col("ref_yaw")], 0.5);
    assert_eq!(rows[499][col("ref_yaw")], 0.0);
    assert_eq!(rows[500][col("ref_yaw")], 0.5); // the step applies at t0 = 0.5 s
    assert!((last[col("yaw")] - 0.5).abs() < 0.01);
}

#[test]
fn out_with_several_cases_names_each_file_after_its_case() {
    let dir = tempfile::tempdir().unwrap();
    let ran = TestCommand::new(&["simulate", "--out", "run.csv", "--json"])
        .current_dir(dir.path())
        .run();
    ran.json();
    assert_eq!(
        files_in(dir.path()),
        [
            "run-altitude-step.csv",
            "run-pitch-step.csv",
            "run-roll-step.csv",
            "run-yaw-step.csv"
        ]
    );
}

#[test]
fn a_gain_file_replaces_the_seed_gains() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("paper.json"), PAPER_GAINS).unwrap();
    let softer = PAPER_GAINS.replace(
        r#""kp": 1.0, "ki": 0.01, "kd": 1.2"#,
        r#""kp": 0.5, "ki": 0.01, "kd": 1.2"#,
    );
    std::fs::write(dir.path().join("softer.json"), softer).unwrap();
    let cost = |gains: Option<&str>| {
        let mut args = vec!["simulate", "--json", "--case", "roll-step"];
        if let Some(g) = gains {
            args.extend(["--gains", g]);
        }
        TestCommand::new(&args).current_dir(dir.path()).run().json()["cost"]
            .as_f64()
            .unwrap()
    };
    assert_eq!(cost(Some("paper.json")), cost(None));
    assert_ne!(cost(Some("softer.json")), cost(None));
}

#[test]
fn samples_give_the_same_numbers_on_one_thread_and_two() {
    let scenario = repo().join("scenarios/robust.json");
    let run = |threads: &str| {
        TestCommand::new(&[
            "simulate",
            "--scenario",
            scenario.to_str().unwrap(),
            "--samples",
            "6",
            "--seed",
            "9",
            "--json",
        ])
        .env("RAYON_NUM_THREADS", threads)
        .run()
        .json()
    };
    let one = run("1");
    assert_eq!(one, run("2"));
    assert_eq!(one["cases"][0]["samples"], 6);
}

/// The spread of K draws, checked draw by draw: draw k is the same plant
/// whatever K (common random numbers), so K = 1, 2, 3 give the three costs
/// one at a time (c1 = 2 mean_2 - c0, c2 = 3 mean_3 - c0 - c1), and the
/// median and worst of three must be the middle and the largest of them.
#[test]
fn the_spread_of_three_draws_is_their_median_and_largest() {
    let scenario = repo().join("scenarios/robust.json");
    let spread = |k: &str| {
        let doc = TestCommand::new(&[
            "simulate",
            "--scenario",
            scenario.to_str().unwrap(),
            "--case",
            "roll-step",
            "--samples",
            k,
            "--seed",
            "9",
            "--json",
        ])
        .run()
        .json();
        let c = &doc["cases"][0]["axes"]["roll"]["cost"];
        ["median", "worst", "mean"].map(|key| c[key].as_f64().unwrap())
    };
    let [m1, w1, c0] = spread("1");
    assert!(m1 == c0 && w1 == c0, "one draw: {m1} {w1} {c0}");
    let [m2, w2, mean2] = spread("2");
    let c1 = 2.0 * mean2 - c0;
    assert!(
        (m2 - mean2).abs() < 1e-12,
        "the median of two is their mean"
    );
    assert!((w2 - c0.max(c1)).abs() < 1e-12, "{w2} vs {c0}, {c1}");
    let [m3, w3, mean3] = spread("3");
    let c2 = 3.0 * mean3 - c0 - c1;
    let mut costs = [c0, c1, c2];
    costs.sort_by(f64::total_cmp);
    assert!(costs[2] - costs[0] > 1e-3, "the draws differ: {costs:?}");
    assert!((m3 - costs[1]).abs() < 1e-9, "{m3} vs {costs:?}");
    assert!((w3 - costs[2]).abs() < 1e-9, "{w3} vs {costs:?}");
}

#[test]
fn gains_that_diverge_are_a_scored_result() {
    let dir = tempfile::tempdir().unwrap();
    // No derivative action: P control of a double integrator behind a motor
    // lag is unstable, and the roll grows until the vehicle flips.
    let wild = PAPER_GAINS.replace(
        r#""kp": 1.0, "ki": 0.01, "kd": 1.2"#,
        r#""kp": 1.0, "ki": 0.0, "kd": 0.0"#,
    );
    std::fs::write(dir.path().join("wild.json"), wild).unwrap();
    let doc = TestCommand::new(&[
        "simulate",
        "--json",
        "--case",
        "roll-step",
        "--gains",
        "wild.json",
    ])
    .current_dir(dir.path())
    .run()
    .json();
    let case = &doc["cases"][0];
    assert_eq!(case["status"], "diverged");
    let t_div = case["diverged_at_s"].as_f64().unwrap();
    assert!(t_div > 0.5 && t_div < 10.0, "{t_div}");
    // Spec 4b: J = 1000 + 1000 (1 - (t_div - t0) / T_w).
    let expected = 1000.0 + 1000.0 * (1.0 - (t_div - 0.5) / 9.5);
    assert!(
        (doc["cost"].as_f64().unwrap() - expected).abs() < 1e-9,
        "{doc}"
    );
    let roll = &case["axes"]["roll"];
    assert!(roll["rise_time_s"].is_null());
    assert!(
        roll["missing"]["rise_time_s"]
            .as_str()
            .unwrap()
            .contains("diverged"),
        "{roll}"
    );
}

#[test]
fn bad_input_exits_2_and_names_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("broken.json"), "{ \"schema\": ").unwrap();
    std::fs::write(
        d.join("neg.json"),
        PAPER_GAINS.replace(r#""kd": 3.0"#, r#""kd": -3.0"#),
    )
    .unwrap();
    std::fs::write(
        d.join("heavy.json"),
        quadtune_sim_paper().replace("\"mass_kg\": 1.34", "\"mass_kg\": 13.4"),
    )
    .unwrap();

    TestCommand::new(&["simulate", "--case", "hover"])
        .run()
        .assert_bad_input(&["--case", "\"hover\"", "roll-step"]);
    TestCommand::new(&["simulate", "--scenario", "missing.json"])
        .current_dir(d)
        .run()
        .assert_bad_input(&["missing.json: cannot read"]);
    TestCommand::new(&["simulate", "--scenario", "broken.json"])
        .current_dir(d)
        .run()
        .assert_bad_input(&["broken.json", "line 1"]);
    TestCommand::new(&["simulate", "--scenario", "heavy.json"])
        .current_dir(d)
        .run()
        .assert_bad_input(&["heavy.json: vehicle.omega_max_rad_s: the vehicle cannot hover"]);
    TestCommand::new(&["simulate", "--gains", "neg.json"])
        .current_dir(d)
        .run()
        .assert_bad_input(&["neg.json: axes.altitude.kd: must be >= 0, got -3"]);
    TestCommand::new(&["simulate", "--gains", "broken.json"])
        .current_dir(d)
        .run()
        .assert_bad_input(&["broken.json"]);
    TestCommand::new(&["simulate", "--samples", "2", "--out", "t.csv"])
        .current_dir(d)
        .run()
        .assert_bad_input(&["--out", "--samples"]);
    TestCommand::new(&["simulate", "--samples", "0"])
        .run()
        .assert_bad_input(&["--samples"]);
    TestCommand::new(&["simulate", "--frobnicate"])
        .run()
        .assert_bad_input(&["--frobnicate"]);
    TestCommand::new(&[
        "simulate",
        "--out",
        "no/such/dir/t.csv",
        "--case",
        "roll-step",
    ])
    .current_dir(d)
    .run()
    .assert_bad_input(&["no/such/dir/t.csv: cannot write"]);
    // No partial output anywhere.
    assert_eq!(files_in(d), ["broken.json", "heavy.json", "neg.json"]);
}

fn quadtune_sim_paper() -> String {
    std::fs::read_to_string(repo().join("scenarios/paper.json")).unwrap()
}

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

/// Ms = max |1 / (1 + L(jw))| of spec 4b's loop L = C P, with
/// P = 1/(J s^2 (tau s + 1)) and C = kp + ki/s + kd N s/(s + N), written out
/// here in plain complex arithmetic: a log grid of 20,000 points a decade
/// over 1e-3 .. 1e4 rad/s, then golden-section search around its largest point.
fn spec_ms(j: f64, tau: f64, kp: f64, ki: f64, kd: f64, n: f64) -> f64 {
    let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
    let inv = |a: (f64, f64)| {
        let d = a.0 * a.0 + a.1 * a.1;
        (a.0 / d, -a.1 / d)
    };
    let sensitivity = |w: f64| {
        // C(jw): N jw / (N + jw) = (N w^2 + j N^2 w) / (N^2 + w^2).
        let d = n * n + w * w;
        let c = (kp + kd * n * w * w / d, -ki / w + kd * n * n * w / d);
        // P(jw) = 1 / (-J w^2 (1 + j tau w)).
        let p = inv((-j * w * w, -j * w * w * tau * w));
        let l = mul(c, p);
        1.0 / ((1.0 + l.0).powi(2) + l.1.powi(2)).sqrt()
    };
    let points = 7 * 20_000;
    let w_at = |k: usize| 10f64.powf(-3.0 + 7.0 * k as f64 / points as f64);
    let best = (0..=points)
        .max_by(|&a, &b| sensitivity(w_at(a)).total_cmp(&sensitivity(w_at(b))))
        .unwrap();
    let (mut lo, mut hi) = (w_at(best.saturating_sub(1)), w_at((best + 1).min(points)));
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..100 {
        let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if sensitivity(a) > sensitivity(b) {
            hi = b
        } else {
            lo = a
        }
    }
    sensitivity(0.5 * (lo + hi))
}

#[test]
fn assess_exits_1_for_unstable_gains_and_2_for_bad_input() {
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
        .assert_bad_input(&["nope.json: cannot read"]);
}

#[test]
fn optimize_writes_a_gain_file_that_simulate_reproduces() {
    let dir = tempfile::tempdir().unwrap();
    let ran = TestCommand::new(&[
        "optimize", "--axis", "roll", "--budget", "400", "--out", "g.json",
    ])
    .current_dir(dir.path())
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert!(ran.stdout.contains("roll      tuned"), "{}", ran.stdout);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("g.json")).unwrap()).unwrap();
    assert_eq!(file["schema"], "quadtune.gains/1");
    assert_eq!(file["tuned"], serde_json::json!(["roll"]));
    assert!(file["provenance"]["evaluations"].as_u64().unwrap() <= 400);
    // The default suite is the flight suite: the objective over its 8 draws,
    // penalties beside it, and the nominal figures of both cases.
    assert_eq!(file["provenance"]["scenario"], "built-in flight suite");
    assert_eq!(file["score"]["draws"], 8);
    let roll = &file["score"]["axes"]["roll"];
    let (claimed, paper) = (
        roll["cost"].as_f64().unwrap(),
        roll["paper_cost"].as_f64().unwrap(),
    );
    assert!(claimed < paper, "{claimed} vs {paper}");
    let sum = roll["step_cost"].as_f64().unwrap() + roll["regulation_cost"].as_f64().unwrap();
    assert!(
        (sum - claimed).abs() < 1e-12 * claimed,
        "{sum} vs {claimed}"
    );
    assert!(roll["penalty"].as_f64().unwrap() >= 0.0);
    let flight = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/flight.json");
    let sim = |case: &str| {
        TestCommand::new(&[
            "simulate",
            "--scenario",
            flight,
            "--gains",
            "g.json",
            "--case",
            case,
            "--json",
        ])
        .current_dir(dir.path())
        .run()
        .json()
    };
    let step = sim("roll-step");
    assert_eq!(
        step["axes"]["roll"]["cost"].as_f64(),
        roll["step"]["nominal"].as_f64()
    );
    let gust = sim("roll-gust");
    assert_eq!(
        gust["axes"]["roll"]["regulation_cost"].as_f64(),
        roll["regulation"]["nominal"].as_f64()
    );
    assert_eq!(
        gust["cases"][0]["axes"]["roll"]["recovery_time_s"],
        roll["regulation"]["metrics"]["recovery_time_s"]
    );
    // The nominal Ms the file states, against spec 4b's closed form of the
    // tuned loop on the flight vehicle (Ix 0.048, tau_m 0.15).
    let g = &file["axes"]["roll"];
    let gain = |k: &str| g[k].as_f64().unwrap();
    let want = spec_ms(0.048, 0.15, gain("kp"), gain("ki"), gain("kd"), gain("n"));
    let stated = file["assessment"]["axes"]["roll"]["ms"].as_f64().unwrap();
    assert!((stated - want).abs() < 1e-6 * want, "{stated} vs {want}");
}

#[test]
fn optimize_gives_the_same_bytes_on_one_thread_and_two() {
    let dir = tempfile::tempdir().unwrap();
    for threads in ["1", "2"] {
        let out = format!("g{threads}.json");
        let ran = TestCommand::new(&[
            "optimize",
            "--axis",
            "yaw,altitude",
            "--budget",
            "300",
            "--seed",
            "3",
            "--out",
            &out,
        ])
        .current_dir(dir.path())
        .env("RAYON_NUM_THREADS", threads)
        .run();
        assert_eq!(ran.status, 0, "{}", ran.stderr);
    }
    let read = |n| std::fs::read(dir.path().join(n)).unwrap();
    assert_eq!(read("g1.json"), read("g2.json"));
}

#[test]
fn optimize_refuses_bad_flags_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bad: [(&[&str], &[&str]); 8] = [
        (&["optimize", "--axis", "heave"], &["--axis", "heave"]),
        (&["optimize", "--axis", "roll", "--method", "ga"], &["ga"]),
        (
            &["optimize", "--axis", "roll", "--fix", "kf=1"],
            &["--fix", "kf"],
        ),
        (
            &["optimize", "--axis", "roll", "--fix", "b=2"],
            &["--fix", "b = 2"],
        ),
        (
            &["optimize", "--axis", "roll", "--max-ms", "0.5"],
            &["--max-ms"],
        ),
        (
            &["optimize", "--axis", "roll", "--aggregate", "median"],
            &["--aggregate"],
        ),
        (
            &["optimize", "--axis", "roll", "--budget", "0"],
            &["--budget"],
        ),
        (
            &["optimize", "--axis", "roll", "--out", "no/dir/g.json"],
            &["no/dir/g.json: cannot write"],
        ),
    ];
    for (args, expected) in bad {
        TestCommand::new(args)
            .current_dir(d)
            .run()
            .assert_bad_input(expected);
    }
    assert!(files_in(d).is_empty(), "{:?}", files_in(d));
}

#[test]
fn ctrl_c_stops_optimize_and_keeps_the_best_gains_so_far() {
    let dir = tempfile::tempdir().unwrap();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .args([
            "optimize", "--axis", "all", "--budget", "10000000", "--out", "g.json",
        ])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("interrupted"));
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("g.json")).unwrap()).unwrap();
    assert_eq!(file["provenance"]["interrupted"], true);
    let evaluations = file["provenance"]["evaluations"].as_u64().unwrap();
    assert!(evaluations > 0 && evaluations < 10_000_000);
    assert_eq!(files_in(dir.path()), ["g.json"]);
}

#[test]
fn convex_method_designs_within_its_limits_and_records_the_solves() {
    let dir = tempfile::tempdir().unwrap();
    let ran = TestCommand::new(&[
        "optimize", "--axis", "yaw", "--method", "convex", "--ms", "1.5", "--budget", "200",
        "--out", "c.json",
    ])
    .current_dir(dir.path())
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert!(ran.stdout.contains("clarabel solves"), "{}", ran.stdout);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c.json")).unwrap()).unwrap();
    let convex = &file["provenance"]["searches"]["yaw"]["convex"];
    assert!(convex["solves"].as_u64().unwrap() >= 2, "{convex}");
    assert_eq!(convex["limits"]["ms"], 1.5);
    assert_eq!(file["axes"]["yaw"]["ki"], convex["ki"]);
    assert!(file["assessment"]["axes"]["yaw"]["ms"].as_f64().unwrap() <= 1.5);
    assert_eq!(file["provenance"]["method"], "convex");
    TestCommand::new(&[
        "optimize", "--axis", "yaw", "--method", "convex", "--ms", "0.9",
    ])
    .current_dir(dir.path())
    .run()
    .assert_bad_input(&["--ms"]);
}

/// A copy of results/ and scenarios/ in a scratch directory.
fn results_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["results", "scenarios"] {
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
/// each picture within 40 KB, the whole of results/ within 1.5 MB.
#[test]
fn committed_results_are_sized_for_their_readers() {
    let mut total = 0;
    let mut walk = vec![repo().join("results")];
    while let Some(dir) = walk.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk.push(path);
                continue;
            }
            let size = std::fs::metadata(&path).unwrap().len();
            total += size;
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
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
    assert!(total < 1_500_000, "results/ holds {total} bytes");
}

#[test]
fn report_regenerates_byte_identically() {
    let dir = results_copy();
    let d = dir.path();
    let before = std::fs::read(d.join("results/REPORT.md")).unwrap();
    let ran = TestCommand::new(&["report"]).current_dir(d).run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert_eq!(std::fs::read(d.join("results/REPORT.md")).unwrap(), before);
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
fn compare_puts_two_gain_files_side_by_side() {
    let results = repo().join("results");
    let (a, b) = (
        results.join("paper-gains.json"),
        results.join("robust-gains.json"),
    );
    let dir = tempfile::tempdir().unwrap();
    let ran = TestCommand::new(&[
        "compare",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--plot",
        dir.path().to_str().unwrap(),
    ])
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert!(
        ran.stdout.contains("| roll | A |") && ran.stdout.contains("| roll | B |"),
        "{}",
        ran.stdout
    );
    assert!(
        files_in(dir.path())
            .iter()
            .any(|f| f == "compare-roll-step.svg")
    );
}

#[test]
fn kill_9_during_optimize_leaves_the_old_gain_file_intact() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.json");
    std::fs::write(&path, PAPER_GAINS).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .args([
            "optimize", "--axis", "all", "--budget", "10000000", "--out", "g.json",
        ])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1200));
    child.kill().unwrap(); // SIGKILL: no handler runs
    child.wait().unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), PAPER_GAINS);
    assert_eq!(files_in(dir.path()), ["g.json"]);
    // And the file still reads as the gains it held.
    TestCommand::new(&["simulate", "--gains", "g.json", "--case", "roll-step"])
        .current_dir(dir.path())
        .run();
}

#[test]
fn every_kind_of_bad_input_exits_2_with_its_file_field_and_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let paper = quadtune_sim_paper();
    let write = |name: &str, text: &str| std::fs::write(d.join(name), text).unwrap();
    write("empty.json", "");
    write(
        "huge.json",
        &paper.replacen("\"mass_kg\": 1.34", "\"mass_kg\": 1e999", 1),
    );
    write("notjson.json", "mass = 1.34\n");
    write(
        "tuning.json",
        &paper.replacen(
            "\"cases\": [",
            "\"tuning\": {\"max_ms\": 0.5, \"budget\": 0}, \"cases\": [",
            1,
        ),
    );
    write(
        "tuning-field.json",
        &paper.replacen(
            "\"cases\": [",
            "\"tuning\": {\"max_mss\": 2}, \"cases\": [",
            1,
        ),
    );
    write(
        "noaxis.json",
        r#"{"schema": "quadtune.gains/1", "axes": {"roll": {"kp": 1, "ki": 0, "kd": 1}}}"#,
    );
    write("gains-as-scenario.json", PAPER_GAINS);
    std::fs::create_dir(d.join("adir.json")).unwrap();
    let cases: [(&[&str], &[&str]); 9] = [
        (
            &["simulate", "--scenario", "empty.json"],
            &["empty.json", "EOF while parsing", "line 1"],
        ),
        (
            &["simulate", "--scenario", "huge.json"],
            &["huge.json", "number out of range"],
        ),
        (
            &["simulate", "--scenario", "notjson.json"],
            &["notjson.json", "line 1, column 1"],
        ),
        (
            &["optimize", "--axis", "roll", "--scenario", "tuning.json"],
            &[
                "tuning.json: tuning.max_ms: must be > 1",
                "tuning.json: tuning.budget: must be at least 1",
            ],
        ),
        (
            &[
                "optimize",
                "--axis",
                "roll",
                "--scenario",
                "tuning-field.json",
            ],
            &["tuning-field.json: tuning.max_mss", "unknown field"],
        ),
        (
            &["simulate", "--gains", "noaxis.json"],
            &["noaxis.json: axes: missing field `pitch`"],
        ),
        (
            &["simulate", "--scenario", "gains-as-scenario.json"],
            &[
                "gains-as-scenario.json: schema: expected \"quadtune.scenario/1\", got \"quadtune.gains/1\"",
            ],
        ),
        (
            &["simulate", "--scenario", "adir.json"],
            &["adir.json: cannot read"],
        ),
        (
            &["report", "--dir", "nowhere"],
            &["nowhere: cannot read the directory"],
        ),
    ];
    for (args, expected) in cases {
        TestCommand::new(args)
            .current_dir(d)
            .run()
            .assert_bad_input(expected);
    }
}

#[test]
fn bench_prints_its_figures_as_json_on_stdout_only() {
    let robust = repo().join("scenarios/robust.json");
    let ran = TestCommand::new(&[
        "bench",
        "--json",
        "--no-optimize",
        "--rollouts",
        "2",
        "--threads",
        "2",
        "--scenario",
        robust.to_str().unwrap(),
    ])
    .run();
    let r = ran.json();
    assert_eq!(r["schema"], "quadtune.bench/1");
    assert_eq!(r["scenario"], "robust");
    assert!(
        ran.stderr.contains("quadtune: bench:"),
        "progress goes to stderr"
    );
    let positive = |p: &str| {
        let v = r.pointer(p).and_then(|v| v.as_f64());
        assert!(v.is_some_and(|v| v > 0.0 && v.is_finite()), "{p}: {v:?}");
    };
    for p in [
        "/rollout/straightforward_s",
        "/rollout/fast_s",
        "/rollout/batched_s",
        "/rollout/ns_per_step",
        "/parallel/0/efficiency",
        "/parallel/1/rollouts_per_s",
        "/candidate/seconds",
    ] {
        positive(p);
    }
    assert_eq!(r["rollout"]["steps"], 10_001);
    assert_eq!(r["parallel"][0]["rollouts"], 64);
    assert_eq!(r["parallel"][1]["threads"], 2);
    // Every case on every one of the suite's 32 draws.
    let cases = r["candidate"]["rollouts"].as_u64().unwrap();
    assert_eq!(cases % 32, 0);
    assert!(r["optimize"].is_null());
    // Metrics only: a rollout 100 times longer needs no more memory (a few
    // pages of slack for the allocator).
    if r["memory"].is_object() {
        let short = r["memory"]["short_peak_kib"].as_u64().unwrap();
        let long = r["memory"]["long_peak_kib"].as_u64().unwrap();
        assert_eq!(r["memory"]["long_s"], 1000.0);
        assert!(long <= short + 64, "10 s: {short} KiB, 1000 s: {long} KiB");
    }
}

#[test]
fn bench_refuses_bad_flags_and_files() {
    TestCommand::new(&["bench", "--rollouts", "0"])
        .run()
        .assert_bad_input(&["--rollouts"]);
    TestCommand::new(&["bench", "--threads", "0"])
        .run()
        .assert_bad_input(&["--threads"]);
    TestCommand::new(&["bench", "--scenario", "missing.json"])
        .run()
        .assert_bad_input(&["missing.json: cannot read"]);
}

const REGULATION_KEYS: [&str; 8] = [
    "peak_deviation",
    "peak_deviation_pct",
    "peak_time_s",
    "iae",
    "itae",
    "recovery_time_s",
    "final_error",
    "cost",
];

#[test]
fn simulate_reports_a_gust_case_under_its_axis_with_the_regulation_keys() {
    let flight = repo().join("scenarios/flight.json");
    let doc = TestCommand::new(&[
        "simulate",
        "--scenario",
        flight.to_str().unwrap(),
        "--case",
        "pitch-gust",
        "--json",
    ])
    .run()
    .json();
    let m = &doc["cases"][0]["axes"]["pitch"];
    for key in REGULATION_KEYS {
        assert!(m.get(key).is_some(), "{key}: {m}");
    }
    // Spec 4c: the paper gains never recover from the offset.
    assert!(m["recovery_time_s"].is_null());
    assert!(m["missing"]["recovery_time_s"].is_string(), "{m}");
    let cost = m["cost"].as_f64().unwrap();
    assert!((cost - 19.44).abs() < 0.01, "{cost}");
    assert_eq!(doc["axes"]["pitch"]["regulation_cost"], m["cost"]);
    assert!(
        doc["axes"]["pitch"]["cost"].is_null(),
        "no pitch step flown"
    );
    let table = TestCommand::new(&["simulate", "--scenario", flight.to_str().unwrap()]).run();
    assert!(
        table.stdout.contains("regulation (spec 4c"),
        "{}",
        table.stdout
    );
    assert!(table.stdout.contains("pitch-gust"), "{}", table.stdout);
}

#[test]
fn a_bad_neighbourhood_or_ms_list_is_refused_with_the_flag() {
    for (flag, value, says) in [
        (
            "--neighbourhood",
            "0.05",
            "--neighbourhood: expected FRACTION:DRAWS",
        ),
        (
            "--neighbourhood",
            "0.9:8",
            "neighbourhood.fraction: must be in [0.000001, 0.5]",
        ),
        (
            "--neighbourhood",
            "0.05:0",
            "neighbourhood.draws: must be in [1, 10000]",
        ),
    ] {
        let ran = TestCommand::new(&["optimize", "--axis", "roll", flag, value]).run();
        assert_eq!(ran.status, 2, "{flag} {value}");
        assert!(ran.stderr.contains(says), "{flag} {value}: {}", ran.stderr);
    }
    let ran = TestCommand::new(&["front", "--axis", "roll", "--ms", "1.4,0.9"]).run();
    assert_eq!(ran.status, 2);
    assert!(
        ran.stderr
            .contains("--ms: expected a number > 1 or paper, got \"0.9\""),
        "{}",
        ran.stderr
    );
}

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
