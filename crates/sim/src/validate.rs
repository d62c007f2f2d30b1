//! Collecting every problem of an input at once, each with the field path it
//! belongs to, so that a user fixes a file in one round instead of many.

use std::fmt;

/// One problem: the field path (`vehicle.mass_kg`, `cases[2].steps[0].time_s`)
/// and the reason.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Dotted field path inside the file.
    pub path: String,
    /// What is wrong, with the offending value.
    pub reason: String,
}

/// The problems found so far, in the order found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Problems(pub Vec<Problem>);

impl Problems {
    /// Records a problem.
    pub fn push(&mut self, path: impl Into<String>, reason: impl Into<String>) {
        self.0.push(Problem {
            path: path.into(),
            reason: reason.into(),
        });
    }

    /// True when nothing was found.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Requires a finite value; returns whether it was.
    pub fn finite(&mut self, path: &str, value: f64) -> bool {
        if value.is_finite() {
            true
        } else {
            self.push(path, format!("must be a finite number, got {value}"));
            false
        }
    }

    /// Requires a finite value > 0.
    pub fn positive(&mut self, path: &str, value: f64) {
        if self.finite(path, value) && value <= 0.0 {
            self.push(path, format!("must be > 0, got {}", Shown(value)));
        }
    }

    /// Requires a finite value >= 0.
    pub fn non_negative(&mut self, path: &str, value: f64) {
        if self.finite(path, value) && value < 0.0 {
            self.push(path, format!("must be >= 0, got {}", Shown(value)));
        }
    }

    /// Requires a finite value in `[lo, hi]`.
    pub fn within(&mut self, path: &str, value: f64, lo: f64, hi: f64) {
        if self.finite(path, value) && !(lo..=hi).contains(&value) {
            self.push(
                path,
                format!("must be in [{lo}, {hi}], got {}", Shown(value)),
            );
        }
    }
}

/// A number as a person reads it in a message: as written for ordinary
/// magnitudes, in exponent form past a million (`1e300`, not 301 digits).
pub struct Shown(pub f64);

impl fmt::Display for Shown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.abs() >= 1e6 {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

impl fmt::Display for Problems {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{}: {}", p.path, p.reason)?;
        }
        Ok(())
    }
}
