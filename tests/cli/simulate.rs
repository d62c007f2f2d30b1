//! `quadtune simulate`: the built-in and shipped suites, trajectories,
//! gain files, sampled draws and divergence.

use crate::common::{PAPER_GAINS, quadtune_sim_paper};
use crate::util::{TestCommand, files_in, repo};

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
        .assert_io_failure(&["missing.json: cannot read"]);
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
    .assert_io_failure(&["no/such/dir/t.csv: cannot write"]);
    // No partial output anywhere.
    assert_eq!(files_in(d), ["broken.json", "heavy.json", "neg.json"]);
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

/// The rate setpoint (`vehicle_rates_setpoint.roll`) and its times [s]
/// of the log at `path`.
fn roll_rate_setpoint(path: &std::path::Path) -> (Vec<f64>, Vec<f64>) {
    let log = quadtune_ulog::Log::read_file(path).unwrap();
    let topic = log.topic("vehicle_rates_setpoint", 0).unwrap();
    let t0 = topic.timestamps()[0];
    let t = topic
        .timestamps()
        .iter()
        .map(|&us| (us - t0) as f64 * 1e-6)
        .collect();
    (t, topic.field("roll").unwrap())
}

#[test]
fn excite_kind_rate_steps_adds_px4_autotunes_steps_to_the_logged_rate_setpoint() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let x500 = repo().join("scenarios/x500.json").display().to_string();
    // `kind` None: no --excite-kind flag.
    let fly_kind = |kind: Option<&str>, extra: &[&str], out: &str| {
        let mut args = vec![
            "simulate",
            "--scenario",
            &x500,
            "--ulog",
            out,
            "--excite",
            "roll",
            "--excite-s",
            "3",
        ];
        if let Some(kind) = kind {
            args.extend(["--excite-kind", kind]);
        }
        args.extend_from_slice(extra);
        TestCommand::new(&args).current_dir(d).run()
    };
    let fly = |kind: &str, extra: &[&str], out: &str| fly_kind(Some(kind), extra, out);
    let ran = fly("rate_steps", &["--excite-rad-s", "0.5"], "steps.ulg");
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let (t, roll) = roll_rate_setpoint(&d.join("steps.ulg"));
    // The first step, at 2 s (the hover before the excitation), is the
    // whole amplitude: the attitude loop's part moves little in one sample.
    let k = t.iter().position(|&t| t >= 2.0 - 1e-9).unwrap();
    let jump = roll[k] - roll[k - 1];
    assert!((jump - 0.5).abs() < 0.02, "jump {jump} at {}", t[k]);
    assert!(roll[..k].iter().all(|r| r.abs() < 0.05), "hover before");

    // The default kind is today's doublets, byte for byte.
    for (out, kind) in [("default.ulg", None), ("doublets.ulg", Some("doublets"))] {
        let ran = fly_kind(kind, &[], out);
        assert_eq!(ran.status, 0, "{}", ran.stderr);
    }
    assert_eq!(
        std::fs::read(d.join("default.ulg")).unwrap(),
        std::fs::read(d.join("doublets.ulg")).unwrap()
    );

    let ran = fly("chirp", &[], "chirp.ulg");
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let (_, chirp) = roll_rate_setpoint(&d.join("chirp.ulg"));
    let peak = chirp.iter().fold(0.0f64, |m, r| m.max(r.abs()));
    assert!(
        peak > 0.6 && peak < 1.0,
        "PX4's 0.7 rad/s by default: {peak}"
    );

    // A size in the other kind's unit, or out of range, is refused by name.
    fly("chirp", &["--excite-rad", "0.1"], "no.ulg")
        .assert_bad_input(&["--excite-rad sizes doublets; chirp takes --excite-rad-s"]);
    fly("doublets", &["--excite-rad-s", "0.5"], "no.ulg")
        .assert_bad_input(&["--excite-rad-s sizes rate_steps and chirp"]);
    fly("rate_steps", &["--excite-rad-s", "7"], "no.ulg")
        .assert_bad_input(&["cases[0].excitation.amplitude_rad_s: must be in (0, 6] rad/s, got 7"]);
    fly("sweep", &[], "no.ulg").assert_bad_input(&["--excite-kind"]);
    assert!(!d.join("no.ulg").exists());
}
