//! A small helper around the built `quadtune` binary, in the spirit of
//! ripgrep's `tests/util.rs`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// One invocation of `quadtune`, run in a scratch directory.
pub struct TestCommand {
    cmd: Command,
}

/// What an invocation printed and how it exited.
pub struct Ran {
    pub status: i32,
    pub stdout: String,
    pub stderr: String,
}

impl TestCommand {
    pub fn new(args: &[&str]) -> Self {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_quadtune"));
        cmd.args(args);
        Self { cmd }
    }

    pub fn current_dir(mut self, dir: &Path) -> Self {
        self.cmd.current_dir(dir);
        self
    }

    pub fn env(mut self, key: &str, value: &str) -> Self {
        self.cmd.env(key, value);
        self
    }

    pub fn run(mut self) -> Ran {
        let Output {
            status,
            stdout,
            stderr,
        } = self.cmd.output().expect("quadtune runs");
        Ran {
            status: status.code().expect("exited, not killed"),
            stdout: String::from_utf8(stdout).unwrap(),
            stderr: String::from_utf8(stderr).unwrap(),
        }
    }
}

impl Ran {
    /// Asserts success and parses stdout as one JSON document.
    pub fn json(&self) -> serde_json::Value {
        assert_eq!(self.status, 0, "stderr: {}", self.stderr);
        serde_json::from_str(&self.stdout).unwrap_or_else(|e| panic!("{e}: {}", self.stdout))
    }

    /// Asserts a bad-input exit: status 2, no panic, the message on stderr.
    pub fn assert_bad_input(&self, expected: &[&str]) {
        self.assert_exit(2, expected);
    }

    /// Asserts an I/O failure's exit: status 3, no panic, the message on stderr.
    pub fn assert_io_failure(&self, expected: &[&str]) {
        self.assert_exit(3, expected);
    }

    /// Asserts exit status `code`, no panic, and each of `expected` on stderr.
    pub fn assert_exit(&self, code: i32, expected: &[&str]) {
        assert_eq!(
            self.status, code,
            "stdout: {}\nstderr: {}",
            self.stdout, self.stderr
        );
        assert!(!self.stderr.contains("panicked"), "{}", self.stderr);
        for e in expected {
            assert!(
                self.stderr.contains(e),
                "expected {e:?} in stderr:\n{}",
                self.stderr
            );
        }
    }
}

/// The repository's root (for the shipped scenarios).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every file in `dir`, sorted by name.
pub fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}
