//! `quadtune optimize`: the gain files it writes, determinism, flags,
//! interruption and the convex method.

use crate::common::{PAPER_GAINS, spec_ms};
use crate::util::{TestCommand, files_in};

#[test]
fn optimize_writes_a_gain_file_that_simulate_reproduces() {
    let dir = tempfile::tempdir().unwrap();
    // 2000 rollouts: at 400 the search holds the limits on the widened
    // draws' loops before it can afford a candidate that meets them, and
    // the least objective it finds (cost 130 with a smaller penalty) costs
    // more than the paper gains, which pay for their Ms 3.3 in penalty.
    let ran = TestCommand::new(&[
        "optimize", "--axis", "roll", "--budget", "2000", "--out", "g.json",
    ])
    .current_dir(dir.path())
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert!(ran.stdout.contains("roll      tuned"), "{}", ran.stdout);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("g.json")).unwrap()).unwrap();
    assert_eq!(file["schema"], "quadtune.gains/1");
    assert_eq!(file["tuned"], serde_json::json!(["roll"]));
    assert!(file["provenance"]["evaluations"].as_u64().unwrap() <= 2000);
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
    let bad: [(&[&str], &[&str]); 7] = [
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
    ];
    for (args, expected) in bad {
        TestCommand::new(args)
            .current_dir(d)
            .run()
            .assert_bad_input(expected);
    }
    // Checked before any work too, as an I/O failure.
    TestCommand::new(&["optimize", "--axis", "roll", "--out", "no/dir/g.json"])
        .current_dir(d)
        .run()
        .assert_io_failure(&["no/dir/g.json: cannot write"]);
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
    // And the file still reads as the gains it held: Table 2's roll cost.
    let doc = TestCommand::new(&[
        "simulate",
        "--gains",
        "g.json",
        "--case",
        "roll-step",
        "--json",
    ])
    .current_dir(dir.path())
    .run()
    .json();
    let cost = doc["cost"].as_f64().unwrap();
    assert!((cost - 4.74051800).abs() < 1e-6, "{cost}");
}

/// A convex design whose limits no start meets is that axis's status, not
/// an error of the run: the seed gains are kept and the file says why.
#[test]
fn a_convex_design_with_no_feasible_start_keeps_the_seed_gains_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let ran = TestCommand::new(&[
        "optimize", "--axis", "roll", "--method", "convex", "--mks", "1e-9", "--budget", "200",
        "--out", "g.json",
    ])
    .current_dir(dir.path())
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("g.json")).unwrap()).unwrap();
    let roll = &file["provenance"]["searches"]["roll"];
    assert_eq!(
        roll["status"], "no feasible start for the convex design",
        "{roll}"
    );
    assert_eq!(roll["rollouts"], 0);
    assert!(
        roll["termination"][0]
            .as_str()
            .unwrap()
            .starts_with("convex: no feasible start"),
        "{roll}"
    );
    assert_eq!(file["axes"]["roll"]["kp"], 1.0, "the seed (Table 2) kept");
}

/// `--structure cascade` tunes the cascade from a one-loop seed file mapped
/// onto it; the file it writes says `cascade`, seeds nothing one-loop, and
/// `assess` and `simulate` read it.
#[test]
fn optimize_tunes_the_cascade_from_a_mapped_pid_seed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("paper.json"), PAPER_GAINS).unwrap();
    let ran = TestCommand::new(&[
        "optimize",
        "--axis",
        "yaw",
        "--structure",
        "cascade",
        "--seed-gains",
        "paper.json",
        "--budget",
        "300",
        "--out",
        "c.json",
    ])
    .current_dir(d)
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert!(
        ran.stdout.contains("(tuned: outer P; rate P / I / D, FF)"),
        "{}",
        ran.stdout
    );
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c.json")).unwrap()).unwrap();
    assert_eq!(file["structure"], "cascade");
    assert_eq!(
        file["provenance"]["seed_gains"],
        "paper.json, mapped onto the cascade"
    );
    // Roll was not tuned: it is the paper's roll PD mapped, outer P = Kp/Kd.
    let roll = &file["axes"]["roll"];
    assert!((roll["outer_p"].as_f64().unwrap() - 1.0 / 1.2).abs() < 1e-12);
    let ran = TestCommand::new(&["assess", "--gains", "c.json"])
        .current_dir(d)
        .run();
    assert!(ran.status == 0 || ran.status == 1, "{}", ran.stderr);
    assert!(ran.stdout.contains("yaw "), "{}", ran.stdout);
    // compare scores the one-loop file and the cascade on the same suite.
    let ran = TestCommand::new(&["compare", "paper.json", "c.json"])
        .current_dir(d)
        .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    assert!(ran.stdout.contains("| yaw | B |"), "{}", ran.stdout);
    // A cascade does not seed a one-loop PID, and the convex design is
    // for one-loop PIDs.
    TestCommand::new(&[
        "optimize",
        "--axis",
        "yaw",
        "--structure",
        "pid",
        "--seed-gains",
        "c.json",
        "--out",
        "x.json",
    ])
    .current_dir(d)
    .run()
    .assert_bad_input(&["--seed-gains: c.json holds cascade gains"]);
    TestCommand::new(&[
        "optimize",
        "--axis",
        "yaw",
        "--seed-gains",
        "c.json",
        "--method",
        "convex",
        "--out",
        "x.json",
    ])
    .current_dir(d)
    .run()
    .assert_bad_input(&["--method: convex designs one-loop PIDs"]);
    assert!(!d.join("x.json").exists());
}
