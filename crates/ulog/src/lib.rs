//! quadtune-ulog: a reader and a writer of PX4's ULog flight-log format
//! (spec: PX4 docs, "ULog File Format",
//! <https://docs.px4.io/main/en/dev_log/ulog_file_format.html>; where the
//! spec is silent this crate does what pyulog, PX4's reference reader, does).
//!
//! [`Log::read`] parses a whole log held in memory into a [`Log`]: its
//! info, parameters (initial, changed in flight, defaults), message
//! [`Format`]s, one [`Topic`] per subscription (name and `multi_id`) with
//! every sample, dropouts and logged strings. Input is treated as
//! untrusted: no bytes make it panic, every length is bounded by what the
//! file holds, a log cut mid-message reads as far as it is whole
//! ([`Log::truncated`]), and corrupt data is skipped to the next sync
//! marker ([`Log::corrupt`]). A file that is not a ULog, or whose
//! definitions cannot be parsed, is an [`Error`].
//!
//! [`Writer`] builds a log in memory, for tests and tools.
//!
//! ```
//! use quadtune_ulog::{Log, Writer};
//!
//! let mut w = Writer::new(1_000);
//! w.info("sys_name", "PX4");
//! w.param_f32("MC_ROLLRATE_P", 0.15);
//! w.format("vehicle_attitude", "uint64_t timestamp;float[4] q;uint8_t[4] _padding0")?;
//! let id = w.add_topic("vehicle_attitude", 0)?;
//! w.data(id, &[2_000.0, 1.0, 0.0, 0.0, 0.0])?;
//! w.param_change_f32("MC_ROLLRATE_P", 0.2);
//! w.data(id, &[3_000.0, 0.5, 0.5, 0.5, 0.5])?;
//! let bytes = w.finish();
//!
//! let log = Log::read(&bytes)?;
//! assert_eq!(log.info_str("sys_name"), Some("PX4"));
//! let att = log.topic("vehicle_attitude", 0).expect("subscribed");
//! assert_eq!(att.timestamps(), &[2_000, 3_000]);
//! assert_eq!(att.field("q[0]"), Some(vec![1.0, 0.5]));
//! assert_eq!(log.param("MC_ROLLRATE_P"), Some(f64::from(0.15f32)));
//! // The change is stamped with the last data timestamp before it.
//! assert_eq!(log.param_at("MC_ROLLRATE_P", 2_500), Some(f64::from(0.2f32)));
//! # Ok::<(), quadtune_ulog::Error>(())
//! ```

#![deny(missing_docs)]

mod format;
mod read;
mod text;
mod write;

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;

use format::Layout;

pub use format::{MAX_FORMAT_SIZE, MAX_NESTING};
pub use read::read_file_bytes;
pub use write::Writer;

/// The largest file [`Log::read_file`] reads: 2 GiB. A larger one is
/// refused before it is read.
pub const MAX_FILE_BYTES: u64 = 2 * 1024 * 1024 * 1024;

/// The most formats a log may define.
pub const MAX_FORMATS: usize = 10_000;

/// The most subscriptions (distinct topic name and `multi_id`) a log may
/// make: as many as a u16 `msg_id` can tell apart.
pub const MAX_TOPICS: usize = 65_536;

/// How many [`Corruption`]s a [`Log`] keeps; [`Log::corrupt_total`] counts
/// them all.
pub const MAX_CORRUPTIONS_KEPT: usize = 100;

/// The bound on the heap [`Log::read`] takes at its peak (what it keeps
/// and what it drops on the way), per byte of input; the tests measure
/// the peak with a counting allocator.
#[doc(hidden)]
pub const STORED_BYTES_PER_INPUT_BYTE: usize = 24;

/// The part of the bound on [`Log::read`]'s peak heap that any input may
/// use, however small (mostly the flattened layouts of its formats).
#[doc(hidden)]
pub const STORED_BYTES_ALLOWANCE: usize = 2 << 20;

/// What went wrong reading or writing a log.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be read (distinct from what is wrong inside it).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The path is not a regular file (a directory, a FIFO, a device): it
    /// was not opened, since opening a FIFO waits for a writer.
    #[error("{}: not a regular file but {kind}", path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is: "a directory", "a FIFO", ...
        kind: &'static str,
    },
    /// The file is over [`MAX_FILE_BYTES`]; it was not read.
    #[error("{}: {size} bytes is over the {limit}-byte limit for a ULog file", path.display())]
    FileTooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        size: u64,
        /// [`MAX_FILE_BYTES`].
        limit: u64,
    },
    /// The bytes are not a ULog: too short for a header, or a wrong magic.
    #[error("at byte {offset}: not a ULog file: {reason}")]
    NotULog {
        /// Where the problem is.
        offset: usize,
        /// What was wrong.
        reason: String,
    },
    /// The flag bits set an incompatible flag this reader does not know,
    /// which the spec says a reader must refuse.
    #[error(
        "at byte {offset}: incompatible flag bits {incompat_flags:?} are set; only \
         DATA_APPENDED (bit 0 of the first byte) is known, so the log cannot be read"
    )]
    IncompatibleFlags {
        /// The offset of the flag-bits message.
        offset: usize,
        /// The eight incompatible-flag bytes.
        incompat_flags: [u8; 8],
    },
    /// A format is not valid: bad syntax, an undefined field type, a cycle,
    /// too deep, a zero-size field, or too large.
    #[error("{}format '{format}': {reason}", at(.offset))]
    Format {
        /// The offset of the format's message, when read from a file.
        offset: Option<usize>,
        /// The format's name (cut at 80 characters).
        format: String,
        /// What was wrong.
        reason: String,
    },
    /// A message in the definitions section cannot be parsed.
    #[error("at byte {offset}: {reason}")]
    Definitions {
        /// The offset of the message.
        offset: usize,
        /// What was wrong.
        reason: String,
    },
    /// The [`Writer`] was asked for something a log cannot hold.
    #[error("{reason}")]
    Writer {
        /// What was asked, and why it cannot be written.
        reason: String,
    },
}

/// "at byte N: " where there is an offset.
fn at(offset: &Option<usize>) -> String {
    match offset {
        Some(o) => format!("at byte {o}: "),
        None => String::new(),
    }
}

/// A parsed ULog.
#[derive(Debug, Clone, Default)]
pub struct Log {
    /// The header's file format version.
    pub version: u8,
    /// The header's timestamp: when logging started, in µs.
    pub start_timestamp_us: u64,
    /// The compatible flag bits (bit 0 of the first: default parameters).
    pub compat_flags: [u8; 8],
    /// Whether the incompatible flag DATA_APPENDED is set.
    pub appended_data: bool,
    /// 'I' messages by key name (without its type). Later ones replace
    /// earlier ones, as in pyulog.
    pub info: BTreeMap<String, Value>,
    /// 'M' messages by key name: one value per message that is not a
    /// continuation, each continuation appended to the value before it
    /// (pyulog keeps the pieces as a list of lists; this joins each list).
    pub multi_info: BTreeMap<String, Vec<Value>>,
    /// Parameters as the definitions section sets them.
    pub initial_params: BTreeMap<String, ParamValue>,
    /// Parameter messages in the data section, in file order.
    pub changed_params: Vec<ParamChange>,
    /// 'Q' default-parameter messages, in file order.
    pub default_params: Vec<DefaultParam>,
    /// Every format the definitions define, by name.
    pub formats: BTreeMap<String, Format>,
    /// One per (name, multi_id) subscription, with or without data, in
    /// order of name then multi_id. (pyulog lists only those with data.)
    pub topics: Vec<Topic>,
    /// Dropout marks, in file order.
    pub dropouts: Vec<Dropout>,
    /// Logged strings ('L' and 'C'), in file order.
    pub messages: Vec<LogMessage>,
    /// Where the file ends mid-message, if it does.
    pub truncated: Option<Truncation>,
    /// Corrupt stretches skipped, the first [`MAX_CORRUPTIONS_KEPT`].
    pub corrupt: Vec<Corruption>,
    /// How many corrupt stretches there were in all.
    pub corrupt_total: usize,
}

/// An info value ('I', 'M'), by its key's type.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A signed integer type.
    Int(i64),
    /// An unsigned integer type.
    UInt(u64),
    /// `float` or `double`.
    Float(f64),
    /// `bool`.
    Bool(bool),
    /// `char[N]`: the text, invalid UTF-8 dropped (as pyulog does) and
    /// trailing NULs removed.
    Str(String),
    /// An array of a basic type of two bytes or more, one value per
    /// element.
    Array(Vec<Value>),
    /// An array of `uint8_t`, `int8_t` or `bool`, or a value whose type is
    /// not basic or whose length does not fit its type: the raw bytes
    /// (pyulog keeps every array as bytes).
    Bytes(Vec<u8>),
}

/// A parameter's value: ULog parameters are `int32_t` or `float`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// An `int32_t` parameter.
    Int32(i32),
    /// A `float` parameter.
    Float(f32),
}

impl ParamValue {
    /// The value as f64 (exact for both types).
    pub fn as_f64(&self) -> f64 {
        match *self {
            ParamValue::Int32(v) => f64::from(v),
            ParamValue::Float(v) => f64::from(v),
        }
    }
}

/// A parameter changed in flight.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamChange {
    /// The largest data timestamp seen before the change (the header's
    /// timestamp if none): the message has no time of its own, and this is
    /// how pyulog stamps it.
    pub timestamp_us: u64,
    /// The parameter.
    pub name: String,
    /// Its new value.
    pub value: ParamValue,
}

/// A default value of a parameter ('Q').
#[derive(Debug, Clone, PartialEq)]
pub struct DefaultParam {
    /// Which defaults this is: bit 0 the system-wide default, bit 1 the
    /// current configuration's (e.g. the airframe's).
    pub default_types: u8,
    /// The parameter.
    pub name: String,
    /// The default.
    pub value: ParamValue,
}

/// A dropout mark: logged messages were lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dropout {
    /// The largest data timestamp seen before the mark (as pyulog stamps
    /// it; the message has none of its own).
    pub timestamp_us: u64,
    /// How long messages were lost for, in ms.
    pub duration_ms: u16,
}

/// A logged string ('L', or 'C' with a tag).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogMessage {
    /// When it was logged, in µs.
    pub timestamp_us: u64,
    /// Its level, as the kernel's: b'0' emergency … b'7' debug.
    pub level: u8,
    /// The tag of a tagged ('C') message.
    pub tag: Option<u16>,
    /// The text, invalid UTF-8 dropped.
    pub text: String,
}

/// A message format ('F').
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Format {
    /// Its name.
    pub name: String,
    /// Its fields, in order, padding included.
    pub fields: Vec<FieldDef>,
    /// Its size in bytes, nested formats and padding included.
    pub size: usize,
}

/// One field of a [`Format`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldDef {
    /// A basic type (`float`, `uint64_t`, …) or the name of a format.
    pub type_name: String,
    /// The field's name; `_padding…` names are padding.
    pub name: String,
    /// The length, for an array.
    pub array_len: Option<usize>,
}

/// Where a log ends mid-message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Truncation {
    /// The offset of the cut message.
    pub offset: usize,
    /// What was cut.
    pub reason: String,
}

/// A corrupt stretch of the data section, skipped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Corruption {
    /// Where it starts.
    pub offset: usize,
    /// How many bytes were skipped.
    pub skipped_bytes: usize,
    /// What was wrong, and what the reader did.
    pub reason: String,
}

/// The samples of one subscription: a topic name and its `multi_id`.
#[derive(Clone)]
pub struct Topic {
    /// The topic (and its format's) name.
    pub name: String,
    /// Which instance of the topic.
    pub multi_id: u8,
    /// The flattened fields, shared by every topic of the same format.
    layout: Arc<Layout>,
    /// The samples, `layout.row_size` bytes each.
    rows: Vec<u8>,
    /// Each sample's timestamp (also in `rows`; kept apart to be a slice).
    timestamps: Vec<u64>,
}

impl fmt::Debug for Topic {
    // The samples are megabytes: a summary, not the bytes.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Topic")
            .field("name", &self.name)
            .field("multi_id", &self.multi_id)
            .field("samples", &self.len())
            .field("fields", &self.layout.fields.len())
            .finish()
    }
}

impl Topic {
    /// The number of samples.
    pub fn len(&self) -> usize {
        self.timestamps.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.timestamps.is_empty()
    }

    /// Each sample's `timestamp` field, in µs.
    pub fn timestamps(&self) -> &[u64] {
        &self.timestamps
    }

    /// The flattened field names, as pyulog names them (`xyz[0]`,
    /// `nested.field`, `arr[1].x`), in its order, padding excluded and
    /// `timestamp` included.
    pub fn field_names(&self) -> impl Iterator<Item = &str> {
        self.layout.fields.iter().map(|f| self.layout.name(f))
    }

    /// Whether `name` is one of [`Topic::field_names`].
    pub fn has_field(&self, name: &str) -> bool {
        self.find(name).is_some()
    }

    /// Every sample of the flattened scalar field `name`, as f64 (bool as
    /// 0/1, char as its code; 64-bit integers above 2^53 round).
    pub fn field(&self, name: &str) -> Option<Vec<f64>> {
        let f = self.find(name)?;
        let size = self.layout.row_size;
        if size == 0 {
            return Some(Vec::new());
        }
        Some(
            self.rows
                .chunks_exact(size)
                .map(|row| {
                    f.ty.decode_f64(row.get(usize::from(f.offset)..).unwrap_or(&[]))
                })
                .collect(),
        )
    }

    fn find(&self, name: &str) -> Option<&format::FlatField> {
        self.layout
            .fields
            .iter()
            .find(|f| self.layout.name(f) == name)
    }
}

impl Log {
    /// The subscription `name` instance `multi_id`.
    pub fn topic(&self, name: &str, multi_id: u8) -> Option<&Topic> {
        self.topics
            .iter()
            .find(|t| t.name == name && t.multi_id == multi_id)
    }

    /// Every instance of topic `name`, by multi_id.
    pub fn topics_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Topic> {
        self.topics.iter().filter(move |t| t.name == name)
    }

    /// The initial value of parameter `name`.
    pub fn param(&self, name: &str) -> Option<f64> {
        self.initial_params.get(name).map(ParamValue::as_f64)
    }

    /// The value of parameter `name` at `timestamp_us`: the last change
    /// stamped at or before it, else the initial value.
    pub fn param_at(&self, name: &str, timestamp_us: u64) -> Option<f64> {
        self.changed_params
            .iter()
            .rfind(|c| c.name == name && c.timestamp_us <= timestamp_us)
            .map(|c| c.value.as_f64())
            .or_else(|| self.param(name))
    }

    /// The info value `key` if it is text (e.g. "sys_name", "ver_hw").
    pub fn info_str(&self, key: &str) -> Option<&str> {
        match self.info.get(key)? {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The bytes this log holds on the heap and inline, counted from the
    /// capacities of what it keeps. Whatever the input, this is at most
    /// [`STORED_BYTES_PER_INPUT_BYTE`] per byte read plus
    /// [`STORED_BYTES_ALLOWANCE`] (the worst cases are formats of one-letter
    /// fields and info arrays of int16_t; a real log takes about 1.1 to 1.5
    /// bytes per byte). An estimate: the tests bound the heap measured.
    #[doc(hidden)]
    pub fn stored_bytes(&self) -> usize {
        use std::mem::size_of;
        // A B-tree entry's share of its node, roughly.
        const NODE: usize = 16;
        let mut n = size_of::<Log>();
        for (k, v) in &self.info {
            n += k.capacity() + value_bytes(v) + NODE;
        }
        for (k, vs) in &self.multi_info {
            n += k.capacity() + vs.capacity() * size_of::<Value>() + NODE + size_of::<Vec<Value>>();
            n += vs
                .iter()
                .map(|v| value_bytes(v) - size_of::<Value>())
                .sum::<usize>();
        }
        for k in self.initial_params.keys() {
            n += k.capacity() + size_of::<String>() + size_of::<ParamValue>() + NODE;
        }
        n += self.changed_params.capacity() * size_of::<ParamChange>();
        n += self
            .changed_params
            .iter()
            .map(|c| c.name.capacity())
            .sum::<usize>();
        n += self.default_params.capacity() * size_of::<DefaultParam>();
        n += self
            .default_params
            .iter()
            .map(|c| c.name.capacity())
            .sum::<usize>();
        for (k, f) in &self.formats {
            n += k.capacity() + size_of::<String>() + size_of::<Format>() + NODE;
            n += f.name.capacity() + f.fields.capacity() * size_of::<FieldDef>();
            n += f
                .fields
                .iter()
                .map(|d| d.type_name.capacity() + d.name.capacity())
                .sum::<usize>();
        }
        n += self.topics.capacity() * size_of::<Topic>();
        let mut layouts = std::collections::HashSet::new();
        for t in &self.topics {
            n += t.name.capacity() + t.rows.capacity() + t.timestamps.capacity() * 8;
            // Topics of one format share its layout: count it once.
            if layouts.insert(Arc::as_ptr(&t.layout)) {
                n += t.layout.stored_bytes();
            }
        }
        n += self.dropouts.capacity() * size_of::<Dropout>();
        n += self.messages.capacity() * size_of::<LogMessage>();
        n += self
            .messages
            .iter()
            .map(|m| m.text.capacity())
            .sum::<usize>();
        if let Some(t) = &self.truncated {
            n += t.reason.capacity();
        }
        n += self.corrupt.capacity() * size_of::<Corruption>();
        n += self
            .corrupt
            .iter()
            .map(|c| c.reason.capacity())
            .sum::<usize>();
        n
    }
}

/// The bytes a [`Value`] holds, itself included.
fn value_bytes(v: &Value) -> usize {
    std::mem::size_of::<Value>()
        + match v {
            Value::Str(s) => s.capacity(),
            Value::Bytes(b) => b.capacity(),
            Value::Array(a) => {
                (a.capacity() - a.len()) * std::mem::size_of::<Value>()
                    + a.iter().map(value_bytes).sum::<usize>()
            }
            _ => 0,
        }
}
