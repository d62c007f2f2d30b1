//! Errors of reading inputs: each names the file, the field path and the reason.

use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::validate::Problems;

/// What can go wrong reading a scenario or gain file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be read.
    #[error("{}{}: cannot read: {cause}", named(.named_by), path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why (in the message; not a separate source, so it prints once).
        cause: std::io::Error,
        /// The file and field that named it, for a file another names.
        named_by: Option<NamedBy>,
    },
    /// Not a regular file (a directory, a FIFO, a device): refused before
    /// it is opened, since opening a FIFO waits for a writer.
    #[error("{}{}: not a regular file but {kind}", named(.named_by), path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is: "a directory", "a FIFO", ...
        kind: &'static str,
        /// The file and field that named it, for a file another names.
        named_by: Option<NamedBy>,
    },
    /// Over [`MAX_INPUT_BYTES`]: refused before it is read, or when it
    /// grows past the limit while being read.
    #[error(
        "{}{}: {size} bytes, over the {limit}-byte limit for an input file",
        named(.named_by),
        path.display()
    )]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size (at least this, when it grew while read).
        size: u64,
        /// [`MAX_INPUT_BYTES`].
        limit: u64,
        /// The file and field that named it, for a file another names.
        named_by: Option<NamedBy>,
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

/// The file and field that name another file, as a scenario's `plant`
/// names a plant file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NamedBy {
    /// The file that names it.
    pub file: PathBuf,
    /// The field that names it.
    pub field: String,
}

/// "FILE: FIELD: " for a file another names, else nothing.
fn named(named_by: &Option<NamedBy>) -> String {
    match named_by {
        Some(n) => format!("{}: {}: ", n.file.display(), n.field),
        None => String::new(),
    }
}

impl Error {
    /// This error of reading a file that `file`'s `field` names, said so:
    /// a failure to read it then names the naming file and field too
    /// (what is wrong inside it already names the file and its own field).
    pub fn named_by(mut self, file: &Path, field: &str) -> Error {
        if let Error::Io { named_by, .. }
        | Error::NotAFile { named_by, .. }
        | Error::TooLarge { named_by, .. } = &mut self
        {
            *named_by = Some(NamedBy {
                file: file.to_path_buf(),
                field: field.to_string(),
            });
        }
        self
    }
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

/// The largest input file read: 16 MiB, hundreds of times the largest a
/// scenario, plant, gain or plan file has reason to be.
pub const MAX_INPUT_BYTES: u64 = 16 << 20;

/// The text of the regular file at `path`, or an error naming it: every
/// input file (scenarios, the plant files they name, gain files, sweep
/// plans) is read by this one function. A directory, FIFO or device is
/// refused before it is opened, a file over [`MAX_INPUT_BYTES`] before it
/// is read, and the read itself is bounded, should the file grow.
pub fn read_text(path: &Path) -> Result<String, Error> {
    let io = |cause| Error::Io {
        path: path.to_path_buf(),
        cause,
        named_by: None,
    };
    let checked = |meta: std::fs::Metadata| {
        let kind = not_regular(&meta.file_type());
        if let Some(kind) = kind {
            return Err(Error::NotAFile {
                path: path.to_path_buf(),
                kind,
                named_by: None,
            });
        }
        too_large(path, meta.len())
    };
    checked(std::fs::metadata(path).map_err(io)?)?;
    let file = std::fs::File::open(path).map_err(io)?;
    // What was opened, should the path have changed since.
    checked(file.metadata().map_err(io)?)?;
    let mut text = String::new();
    file.take(MAX_INPUT_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    too_large(path, text.len() as u64)?;
    Ok(text)
}

fn too_large(path: &Path, size: u64) -> Result<(), Error> {
    if size > MAX_INPUT_BYTES {
        return Err(Error::TooLarge {
            path: path.to_path_buf(),
            size,
            limit: MAX_INPUT_BYTES,
            named_by: None,
        });
    }
    Ok(())
}

/// What a file that is not a regular file is, or `None` for a regular one.
fn not_regular(t: &std::fs::FileType) -> Option<&'static str> {
    if t.is_file() {
        return None;
    }
    if t.is_dir() {
        return Some("a directory");
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return Some("a FIFO");
        }
        if t.is_socket() {
            return Some("a socket");
        }
        if t.is_block_device() || t.is_char_device() {
            return Some("a device");
        }
    }
    Some("another kind of file")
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
