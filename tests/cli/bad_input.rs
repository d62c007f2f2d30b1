//! Bad input across commands: exit 2 naming the file, field or flag.

use crate::common::{PAPER_GAINS, quadtune_sim_paper};
use crate::util::TestCommand;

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
    let cases: [(&[&str], &[&str]); 7] = [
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
    ];
    for (args, expected) in cases {
        TestCommand::new(args)
            .current_dir(d)
            .run()
            .assert_bad_input(expected);
    }
}

/// A PI seed has no cascade counterpart (outer P = kp/kd): `--structure
/// cascade` on it is refused by its field, where it once built a search box
/// with lo > hi and panicked (issue 28, item 7); a scenario whose own
/// structure is the cascade is refused by the reader.
#[test]
fn a_pi_seed_for_the_cascade_is_refused_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let paper = quadtune_sim_paper();
    let pi = paper.replacen("\"kd\": 1.2", "\"kd\": 0", 1);
    assert_ne!(pi, paper);
    std::fs::write(dir.path().join("pi.json"), &pi).unwrap();
    let refused = |extra: &[&str], said: &str| {
        let mut args = vec![
            "optimize",
            "--axis",
            "roll",
            "--structure",
            "cascade",
            "--scenario",
            "pi.json",
            "--budget",
            "50",
        ];
        args.extend_from_slice(extra);
        TestCommand::new(&args)
            .current_dir(dir.path())
            .run()
            .assert_bad_input(&[said]);
    };
    refused(
        &[],
        "--structure cascade: the scenario's gains.roll: the cascade's outer P is kp/kd = 1/0, which needs kp > 0 and kd > 0",
    );
    let pi_gains = r#"{"schema": "quadtune.gains/1", "axes": {
        "roll": {"kp": 1, "ki": 0.1, "kd": 0}, "pitch": {"kp": 1, "ki": 0, "kd": 1},
        "yaw": {"kp": 1, "ki": 0, "kd": 1}, "altitude": {"kp": 1, "ki": 0, "kd": 1}}}"#;
    std::fs::write(dir.path().join("pi-gains.json"), pi_gains).unwrap();
    refused(
        &["--seed-gains", "pi-gains.json"],
        "--seed-gains: pi-gains.json: axes.roll: the cascade's outer P is kp/kd = 1/0",
    );
    let cascade = pi.replacen(
        "\"controller\": {",
        "\"controller\": {\"structure\": \"cascade\",",
        1,
    );
    assert_ne!(cascade, pi);
    std::fs::write(dir.path().join("pi-cascade.json"), cascade).unwrap();
    TestCommand::new(&["simulate", "--scenario", "pi-cascade.json"])
        .current_dir(dir.path())
        .run()
        .assert_bad_input(&["pi-cascade.json: gains.roll: the cascade's outer P is kp/kd = 1/0"]);
}

/// An input that is no regular file, or is too large, is bad input (exit
/// 2): a directory, a FIFO (refused, not waited on) or a file over the
/// input limit, as a scenario or as the plant a scenario names, each
/// refusal naming the scenario, the field and why.
#[test]
fn an_input_that_is_no_regular_file_or_too_large_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir(d.join("adir.json")).unwrap();
    std::fs::File::create(d.join("big.json"))
        .unwrap()
        .set_len(quadtune_sim::MAX_INPUT_BYTES + 1)
        .unwrap();
    let fifo = d.join("fifo.json");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let paper = quadtune_sim_paper();
    for plant in ["adir.json", "big.json", "fifo.json"] {
        std::fs::write(
            d.join(format!("names-{plant}")),
            paper.replacen(
                "\"cases\": [",
                &format!("\"plant\": \"{plant}\", \"cases\": ["),
                1,
            ),
        )
        .unwrap();
    }
    let too_large = format!(
        "{} bytes, over the {}-byte limit for an input file",
        quadtune_sim::MAX_INPUT_BYTES + 1,
        quadtune_sim::MAX_INPUT_BYTES
    );
    let cases: [(&[&str], &[&str]); 5] = [
        (
            &["simulate", "--scenario", "adir.json"],
            &["adir.json: not a regular file but a directory"],
        ),
        (
            &["simulate", "--scenario", "names-adir.json"],
            &[
                "names-adir.json: plant: ",
                "adir.json: not a regular file but a directory",
            ],
        ),
        (
            &["simulate", "--scenario", "names-big.json"],
            &["names-big.json: plant: ", &too_large],
        ),
        (
            &["simulate", "--scenario", "fifo.json"],
            &["fifo.json: not a regular file but a FIFO"],
        ),
        (
            &["simulate", "--scenario", "names-fifo.json"],
            &[
                "names-fifo.json: plant: ",
                "fifo.json: not a regular file but a FIFO",
            ],
        ),
    ];
    for (args, expected) in cases {
        // A writer waits at the FIFO throughout: a command that opened it
        // would read it empty and fail otherwise, never hang; one that
        // refuses it leaves the writer to be let go by a read-write open,
        // which never waits.
        let writer = {
            let fifo = fifo.clone();
            std::thread::spawn(move || drop(std::fs::OpenOptions::new().write(true).open(fifo)))
        };
        let ran = TestCommand::new(args).current_dir(d).run();
        // Held until the writer is through: it may not have begun to wait yet.
        let let_go = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&fifo)
            .unwrap();
        writer.join().unwrap();
        drop(let_go);
        ran.assert_bad_input(expected);
    }
}

/// A file that cannot be read or written is an I/O failure, exit 3 (an
/// array-job engine retries it), not bad input (exit 2, never retried).
#[test]
fn an_io_failure_exits_3_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("names-missing.json"),
        quadtune_sim_paper().replacen(
            "\"cases\": [",
            "\"plant\": \"missing-plant.json\", \"cases\": [",
            1,
        ),
    )
    .unwrap();
    let cases: [(&[&str], &[&str]); 4] = [
        (
            &["simulate", "--scenario", "names-missing.json"],
            &[
                "names-missing.json: plant: ",
                "missing-plant.json: cannot read",
            ],
        ),
        (
            &["report", "--dir", "nowhere"],
            &["nowhere: cannot read the directory"],
        ),
        (
            &["simulate", "--scenario", "missing.json"],
            &["missing.json: cannot read"],
        ),
        (
            &["merge", "missing.jsonl", "--out", "summary.json"],
            &["missing.jsonl: cannot read"],
        ),
    ];
    for (args, expected) in cases {
        TestCommand::new(args)
            .current_dir(d)
            .run()
            .assert_io_failure(expected);
    }
    // Writing into a directory that is a file.
    std::fs::write(d.join("afile"), "").unwrap();
    TestCommand::new(&[
        "optimize",
        "--axis",
        "roll",
        "--budget",
        "40",
        "--out",
        "afile/g.json",
    ])
    .current_dir(d)
    .run()
    .assert_io_failure(&["afile/g.json"]);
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
