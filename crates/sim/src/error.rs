//! Errors of reading inputs: each names the file, the field path and the reason.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::validate::Problems;

/// What can go wrong reading a scenario or gain file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be read.
    #[error("{}: cannot read: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why (in the message; not a separate source, so it prints once).
        cause: std::io::Error,
    },
    /// Not JSON, or JSON of the wrong shape (a missing, unknown or mistyped field).
    #[error("{}: {}{message}{}", path.display(), field_prefix(field), position(*line, *column))]
    Parse {
        /// The file.
        path: PathBuf,
        /// Field path where parsing stopped, empty at the top level.
        field: String,
        /// What the parser said.
        message: String,
        /// 1-based line (0 when the field was read from an already-parsed value).
        line: usize,
        /// 1-based column (0 likewise).
        column: usize,
    },
    /// A `schema` this version does not know.
    #[error("{}: schema: expected {expected:?}, got {found}", path.display())]
    Schema {
        /// The file.
        path: PathBuf,
        /// What this version reads.
        expected: &'static str,
        /// What the file says (or "no schema field").
        found: String,
    },
    /// Well-formed, but physically impossible or inconsistent.
    #[error("{}", Located { path, problems })]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Every problem found.
        problems: Problems,
    },
}

fn field_prefix(field: &str) -> String {
    if field.is_empty() || field == "." {
        String::new()
    } else {
        format!("{field}: ")
    }
}

fn position(line: usize, column: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(" (line {line}, column {column})")
    }
}

/// Problems, one line each, each prefixed by the file.
struct Located<'a> {
    path: &'a Path,
    problems: &'a Problems,
}

impl fmt::Display for Located<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.problems.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{}: {}: {}", self.path.display(), p.path, p.reason)?;
        }
        Ok(())
    }
}

/// The text of `path`, or an error naming it.
pub fn read_text(path: &Path) -> Result<String, Error> {
    std::fs::read_to_string(path).map_err(|cause| Error::Io {
        path: path.to_path_buf(),
        cause,
    })
}

/// `value` if `problems` is empty, else every problem, located in `origin`.
pub fn validated<T>(value: T, origin: &Path, problems: Problems) -> Result<T, Error> {
    if problems.is_empty() {
        Ok(value)
    } else {
        Err(Error::Invalid {
            path: origin.to_path_buf(),
            problems,
        })
    }
}

/// Parses `text` as JSON of type `T` whose top-level `schema` must equal
/// `schema`, with errors naming `origin` and the field path.
pub fn parse_json<T: DeserializeOwned>(
    text: &str,
    origin: &Path,
    schema: &'static str,
) -> Result<T, Error> {
    let parse_error = |field: String, e: serde_json::Error| Error::Parse {
        path: origin.to_path_buf(),
        field,
        message: strip_position(&e.to_string()),
        line: e.line(),
        column: e.column(),
    };
    // The schema first, so that a file of another version gets one clear message
    // instead of a list of unknown fields.
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| parse_error(String::new(), e))?;
    let found = match value.get("schema") {
        Some(serde_json::Value::String(s)) if s == schema => None,
        Some(serde_json::Value::String(s)) => Some(format!("{s:?}")),
        Some(other) => Some(format!("{other}")),
        None if value.is_object() => Some("no schema field".to_string()),
        None => Some(format!("a JSON {} instead of an object", json_kind(&value))),
    };
    if let Some(found) = found {
        return Err(Error::Schema {
            path: origin.to_path_buf(),
            expected: schema,
            found,
        });
    }
    let mut de = serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(&mut de)
        .map_err(|e| parse_error(e.path().to_string(), e.into_inner()))
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "boolean",
        serde_json::Value::Number(_) => "number",
        serde_json::Value::String(_) => "string",
        serde_json::Value::Array(_) => "array",
        serde_json::Value::Object(_) => "object",
    }
}

/// serde_json appends " at line L column C"; the error shows them its own way.
fn strip_position(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}
