//! `quadtune sweep` and `quadtune merge`: a plan cut into any number of
//! shards, each its own process, merges to the same bytes; a killed shard
//! leaves nothing and its rerun writes the same bytes; the engine's
//! environment names the shard; merge refuses a missing, duplicated,
//! foreign or cut-short shard, naming it.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::util::{TestCommand, files_in, repo};

/// Three vehicles x two gain sets x eight draws of the flight suite.
fn evaluate_plan(dir: &Path, draws: usize) -> PathBuf {
    let gains = repo().join("results/flight-gains.json");
    let plan = format!(
        r#"{{
  "schema": "quadtune.sweep/1",
  "name": "eval",
  "kind": "evaluate",
  "scenario": "flight",
  "variants": {{"grid": {{"mass_kg": [1.2, 1.5, 1.6]}}}},
  "evaluate": {{"gains": ["seed", {gains:?}], "draws": {draws}, "cvar": 0.25}}
}}"#
    );
    let path = dir.join(format!("eval-{draws}.json"));
    std::fs::write(&path, plan).unwrap();
    path
}

/// Two vehicles x two seeded restarts of a short roll and yaw tuning.
fn restarts_plan(dir: &Path) -> PathBuf {
    let plan = r#"{
  "schema": "quadtune.sweep/1",
  "name": "fleet",
  "kind": "restarts",
  "scenario": "flight",
  "variants": {"list": [
    {"name": "light", "vehicle": {"mass_kg": 1.2}},
    {"name": "heavy", "vehicle": {"mass_kg": 1.5, "ix_kg_m2": 0.055}}
  ]},
  "tune": {"axis": "roll,yaw", "budget": 300, "seed": 3},
  "restarts": 2
}"#;
    let path = dir.join("restarts.json");
    std::fs::write(&path, plan).unwrap();
    path
}

fn sweep(plan: &Path, shard: &str, out: &Path) {
    let ran = TestCommand::new(&[
        "sweep",
        plan.to_str().unwrap(),
        "--shard",
        shard,
        "--out",
        out.to_str().unwrap(),
    ])
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
}

/// Flies `plan` as `n` shards into `dir`/n/ and merges them there: the
/// merged files' (name, bytes), shard files left out.
fn cut_and_merge(plan: &Path, dir: &Path, n: u64) -> Vec<(String, Vec<u8>)> {
    let out = dir.join(n.to_string());
    std::fs::create_dir(&out).unwrap();
    let shards: Vec<PathBuf> = (0..n)
        .map(|i| {
            let file = out.join(format!("shard-{i}.jsonl"));
            sweep(plan, &format!("{i}/{n}"), &file);
            file
        })
        .collect();
    let mut args = vec!["merge".to_string()];
    args.extend(shards.iter().map(|s| s.to_str().unwrap().to_string()));
    let merged = out.join("merged");
    std::fs::create_dir(&merged).unwrap();
    args.extend([
        "--out".into(),
        merged.join("summary.json").to_str().unwrap().into(),
        "--report".into(),
        merged.join("REPORT.md").to_str().unwrap().into(),
    ]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let ran = TestCommand::new(&args).run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    files_in(&merged)
        .into_iter()
        .map(|f| {
            let bytes = std::fs::read(merged.join(&f)).unwrap();
            (f, bytes)
        })
        .collect()
}

#[test]
fn a_plan_cut_into_1_2_3_or_7_shards_merges_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    for plan in [evaluate_plan(dir.path(), 8), restarts_plan(dir.path())] {
        let root = dir.path().join(plan.file_stem().unwrap());
        std::fs::create_dir(&root).unwrap();
        let whole = cut_and_merge(&plan, &root, 1);
        for n in [2, 3, 7] {
            assert!(
                cut_and_merge(&plan, &root, n) == whole,
                "{}: {n} shards merge to other bytes than one",
                plan.display()
            );
        }
        let summary: serde_json::Value =
            serde_json::from_slice(&whole.iter().find(|(f, _)| f == "summary.json").unwrap().1)
                .unwrap();
        if summary["kind"] == "evaluate" {
            assert_eq!(summary["items"], 48);
            let rows = summary["evaluations"].as_array().unwrap();
            assert_eq!(rows.len(), 6, "3 vehicles x 2 gain sets");
            for r in rows {
                let (mean, cvar, worst) =
                    (r["mean"].as_f64(), r["cvar"].as_f64(), r["worst"].as_f64());
                assert!(mean <= cvar && cvar <= worst, "{r}");
            }
        } else {
            let names: Vec<&str> = whole.iter().map(|(f, _)| f.as_str()).collect();
            assert_eq!(
                names,
                [
                    "REPORT.md",
                    "heavy-gains.json",
                    "light-gains.json",
                    "summary.json"
                ]
            );
            let rows = summary["tunings"].as_array().unwrap();
            assert_eq!(rows[0]["restarts"], 2);
            // The best restart's gain file is the one written, byte for byte.
            let light = &whole
                .iter()
                .find(|(f, _)| f == "light-gains.json")
                .unwrap()
                .1;
            let file: serde_json::Value = serde_json::from_slice(light).unwrap();
            assert_eq!(file["provenance"]["seed"], rows[0]["seed"]);
            assert_eq!(file["provenance"]["scenario"], "sweep fleet, variant light");
        }
    }
}

#[test]
fn a_killed_shard_leaves_nothing_and_its_rerun_writes_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let plan = evaluate_plan(dir.path(), 400);
    let clean = dir.path().join("clean.jsonl");
    sweep(&plan, "1/2", &clean);
    let out = dir.path().join("shard-1.jsonl");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .args(["sweep", plan.to_str().unwrap(), "--shard", "1/2", "--out"])
        .arg(&out)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the shard finished before it could be killed: give it more work"
    );
    child.kill().unwrap(); // SIGKILL: no handler runs
    child.wait().unwrap();
    assert!(!out.exists(), "a killed shard wrote its output");
    sweep(&plan, "1/2", &out);
    assert!(std::fs::read(&out).unwrap() == std::fs::read(&clean).unwrap());
}

#[test]
fn a_shard_takes_its_number_from_the_engine() {
    let dir = tempfile::tempdir().unwrap();
    let plan = evaluate_plan(dir.path(), 2);
    let given = dir.path().join("given.jsonl");
    sweep(&plan, "2/3", &given);
    let engines: [&[(&str, &str)]; 3] = [
        &[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ],
        &[("JOB_COMPLETION_INDEX", "2"), ("QUADTUNE_SHARDS", "3")],
        &[
            ("AWS_BATCH_JOB_ARRAY_INDEX", "2"),
            ("AWS_BATCH_JOB_ARRAY_SIZE", "3"),
        ],
    ];
    for vars in engines {
        let mut cmd = TestCommand::new(&["sweep", plan.to_str().unwrap()]).current_dir(dir.path());
        for (k, v) in vars {
            cmd = cmd.env(k, v);
        }
        let ran = cmd.run();
        assert_eq!(ran.status, 0, "{vars:?}: {}", ran.stderr);
        let written = dir.path().join("eval-shard-2-of-3.jsonl");
        assert!(
            std::fs::read(&written).unwrap() == std::fs::read(&given).unwrap(),
            "{vars:?}"
        );
        std::fs::remove_file(written).unwrap();
    }
    TestCommand::new(&["sweep", plan.to_str().unwrap()])
        .env("JOB_COMPLETION_INDEX", "1")
        .current_dir(dir.path())
        .run()
        .assert_bad_input(&["Kubernetes Indexed Job", "--shards N"]);
}

#[test]
fn merge_refuses_a_missing_duplicated_foreign_or_cut_short_shard() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let plan = evaluate_plan(d, 2);
    let other = evaluate_plan(d, 3);
    let s = |name: &str| d.join(name).to_str().unwrap().to_string();
    for i in 0..3 {
        sweep(&plan, &format!("{i}/3"), &d.join(format!("s{i}.jsonl")));
    }
    sweep(&other, "1/3", &d.join("foreign.jsonl"));
    let merge = |shards: &[&str]| {
        let mut args = vec!["merge".to_string()];
        args.extend(shards.iter().map(|f| s(f)));
        args.extend(["--out".into(), s("merged.json")]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        TestCommand::new(&args).run()
    };
    merge(&["s0.jsonl", "s2.jsonl"]).assert_bad_input(&["not complete", "items 4..8 (shard 1/3)"]);
    merge(&["s0.jsonl", "s1.jsonl", "s1.jsonl", "s2.jsonl"])
        .assert_bad_input(&["s1.jsonl and", "both hold items 4..8"]);
    merge(&["s0.jsonl", "foreign.jsonl", "s2.jsonl"])
        .assert_bad_input(&["foreign.jsonl: foreign shard"]);
    let text = std::fs::read_to_string(d.join("s1.jsonl")).unwrap();
    let cut: Vec<&str> = text.lines().take(3).collect();
    std::fs::write(d.join("cut.jsonl"), cut.join("\n") + "\n").unwrap();
    merge(&["s0.jsonl", "cut.jsonl", "s2.jsonl"])
        .assert_bad_input(&["cut.jsonl: cut short", "rerun shard 1/3"]);
    // The plan's summary (its variants, gain sets) is in the header of the
    // shard that holds item 0 alone: a header does not grow with the plan.
    let lines: Vec<String> = text.lines().map(String::from).collect();
    let first = std::fs::read_to_string(d.join("s0.jsonl")).unwrap();
    let first: Vec<String> = first.lines().map(String::from).collect();
    assert!(first[0].contains("\"summary\":") && !lines[0].contains("\"summary\""));
    let with_lines = |header: &str, rest: &[String]| {
        std::iter::once(header.to_string())
            .chain(rest.iter().cloned())
            .map(|l| format!("{l}\n"))
            .collect::<String>()
    };
    let summary_at = first[0].find(",\"summary\"").unwrap();
    let bare = format!("{}}}", &first[0][..summary_at]);
    std::fs::write(d.join("bare.jsonl"), with_lines(&bare, &first[1..])).unwrap();
    merge(&["bare.jsonl", "s1.jsonl", "s2.jsonl"])
        .assert_bad_input(&["bare.jsonl: line 1: summary: missing"]);
    let extra = format!(
        "{}{}",
        &lines[0][..lines[0].len() - 1],
        &first[0][summary_at..]
    );
    std::fs::write(d.join("extra.jsonl"), with_lines(&extra, &lines[1..])).unwrap();
    merge(&["s0.jsonl", "extra.jsonl", "s2.jsonl"])
        .assert_bad_input(&["extra.jsonl: line 1: summary: only the shard that holds item 0"]);
    // A shard from somewhere else: a variant named as a path, a record that
    // is not the item its number says.
    let traversal = first[0].replacen("\"name\":\"v0\"", "\"name\":\"../../v0\"", 1);
    assert_ne!(traversal, first[0]);
    std::fs::write(d.join("path.jsonl"), with_lines(&traversal, &first[1..])).unwrap();
    merge(&["path.jsonl", "s1.jsonl", "s2.jsonl"]).assert_bad_input(&[
        "path.jsonl: line 1: summary: variant \"../../v0\" is not a file-name stem",
    ]);
    let moved = lines[1].replacen("\"draw\":0", "\"draw\":1", 1);
    assert_ne!(moved, lines[1]);
    std::fs::write(
        d.join("moved.jsonl"),
        [&lines[0], &moved]
            .into_iter()
            .chain(&lines[2..])
            .map(|l| format!("{l}\n"))
            .collect::<String>(),
    )
    .unwrap();
    merge(&["s0.jsonl", "moved.jsonl", "s2.jsonl"])
        .assert_bad_input(&["moved.jsonl: item 4: its variant"]);
    std::fs::write(d.join("junk.jsonl"), "{\"schema\": \"quadtune.gains/1\"}\n").unwrap();
    merge(&["junk.jsonl"]).assert_bad_input(&["junk.jsonl: line 1: not a shard file"]);
    assert!(
        !d.join("merged.json").exists(),
        "a refused merge wrote output"
    );
    merge(&["s2.jsonl", "s0.jsonl", "s1.jsonl"]);
    assert!(d.join("merged.json").exists(), "shards merge in any order");
}

#[test]
fn a_bad_plan_or_shard_is_refused_with_its_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("bad.json");
    std::fs::write(
        &plan,
        r#"{"schema": "quadtune.sweep/1", "name": "bad", "kind": "evaluate", "scenario": "flight",
            "evaluate": {"gains": ["seed"], "draws": 0, "cvar": 2}}"#,
    )
    .unwrap();
    let p = plan.to_str().unwrap();
    TestCommand::new(&["sweep", p, "--shard", "0/1"])
        .run()
        .assert_bad_input(&[
            "bad.json: evaluate.draws: must be in [1, 10000000], got 0",
            "bad.json: evaluate.cvar",
        ]);
    let good = evaluate_plan(dir.path(), 2);
    let g = good.to_str().unwrap();
    TestCommand::new(&["sweep", g, "--shard", "3/3"])
        .run()
        .assert_bad_input(&["--shard: expected I/N"]);
    TestCommand::new(&["sweep", g])
        .current_dir(dir.path())
        .run()
        .assert_bad_input(&["no shard: give --shard I/N"]);
    let missing = dir.path().join("none/shard.jsonl");
    TestCommand::new(&[
        "sweep",
        g,
        "--shard",
        "0/2",
        "--out",
        missing.to_str().unwrap(),
    ])
    .run()
    .assert_io_failure(&["cannot write: no directory"]);
}

/// `results/fleet/` as merged from `scenarios/fleet.json`: every airframe's
/// tuned gains beat the paper's on its own flight objective, and the first
/// airframe's claimed costs are what its gain file scores on its variant of
/// the suite, recomputed here.
#[test]
fn the_committed_fleet_beats_its_seed_on_every_airframe() {
    use quadtune_tune::output::gain_file::GainFile;
    let dir = repo().join("results/fleet");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let plan = quadtune_sweep::Plan::from_file(&repo().join("scenarios/fleet.json")).unwrap();
    assert_eq!(
        summary["plan_hash"].as_str(),
        Some(plan.hash.as_str()),
        "results/fleet is stale"
    );
    let rows = summary["tunings"].as_array().unwrap();
    assert_eq!(rows.len(), 50);
    for r in rows {
        let (cost, seed) = (
            r["cost"].as_f64().unwrap(),
            r["seed_cost"].as_f64().unwrap(),
        );
        assert!(cost < seed, "{}: {cost} against {seed}", r["variant"]);
        assert_eq!(r["stable"], true, "{}", r["variant"]);
        let file = GainFile::from_file(&dir.join(r["gain_file"].as_str().unwrap())).unwrap();
        assert_eq!(file.tuned.len(), 4);
    }
    let request = plan.request(0, 0).unwrap();
    let file = GainFile::from_file(&dir.join(rows[0]["gain_file"].as_str().unwrap())).unwrap();
    let suite = request.suite();
    let sum = |gains: quadtune_sim::ControlGains| {
        let score = suite.score(gains);
        request
            .axes
            .iter()
            .map(|&a| score.axis(a).unwrap().cost)
            .sum::<f64>()
    };
    let rel = |a: f64, b: f64| (a - b).abs() / b;
    assert!(rel(sum(file.axes), rows[0]["cost"].as_f64().unwrap()) < 1e-12);
    assert!(
        rel(
            sum(request.seed_gains),
            rows[0]["seed_cost"].as_f64().unwrap()
        ) < 1e-12
    );
}

/// A `tune` item is `optimize` with the same flags: the same gains and
/// scores, its gain file differing only in where the scenario came from.
#[test]
fn a_tune_item_tunes_as_optimize_does() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let plan = d.join("one.json");
    std::fs::write(
        &plan,
        r#"{"schema": "quadtune.sweep/1", "name": "one", "kind": "tune", "scenario": "flight",
            "tune": {"axis": "roll", "budget": 300, "seed": 3}}"#,
    )
    .unwrap();
    sweep(&plan, "0/1", &d.join("s.jsonl"));
    let s = |name: &str| d.join(name).to_str().unwrap().to_string();
    let merged = TestCommand::new(&["merge", &s("s.jsonl"), "--out", &s("summary.json")]).run();
    assert_eq!(merged.status, 0, "{}", merged.stderr);
    let ran = TestCommand::new(&[
        "optimize",
        "--axis",
        "roll",
        "--budget",
        "300",
        "--seed",
        "3",
        "--out",
        &s("cli.json"),
    ])
    .run();
    assert_eq!(ran.status, 0, "{}", ran.stderr);
    let read = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join(name)).unwrap()).unwrap()
    };
    let (swept, cli) = (read("one-gains.json"), read("cli.json"));
    for key in ["axes", "score", "assessment", "convergence"] {
        assert_eq!(swept[key], cli[key], "{key}");
    }
    assert_eq!(
        swept["provenance"]["scenario"],
        "sweep one, variant nominal"
    );
    assert_eq!(cli["provenance"]["scenario"], "built-in flight suite");
}
