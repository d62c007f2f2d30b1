//! `quadtune compare`: two gain files side by side.

use crate::util::{TestCommand, files_in, repo};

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
