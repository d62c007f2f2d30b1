//! `quadtune bench`: its JSON figures and its refusals.

use crate::util::{TestCommand, repo};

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
    // Metrics only: a rollout 100 times longer needs no more memory. The
    // long one flies 10^6 steps, so keeping even one f64 a step would add
    // 7.8 MiB; the 1 MiB of slack is for what the process's other threads
    // and the allocator touch meanwhile (72 KiB was seen on a CI run).
    if r["memory"].is_object() {
        let short = r["memory"]["short_peak_kib"].as_u64().unwrap();
        let long = r["memory"]["long_peak_kib"].as_u64().unwrap();
        assert_eq!(r["memory"]["long_s"], 1000.0);
        assert!(
            long <= short + 1024,
            "10 s: {short} KiB, 1000 s: {long} KiB"
        );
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
        .assert_io_failure(&["missing.json: cannot read"]);
}
