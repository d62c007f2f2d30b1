//! The reader: header, definitions, data section (with appended data),
//! every length checked against what the file holds.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::Path;
use std::sync::Arc;

use crate::format::{self, BasicType, FormatError, Layout, Sizes, le_bytes, split_array};
use crate::text::{clip, decode, type_name};
use crate::{
    Corruption, DefaultParam, Dropout, Error, Log, LogMessage, MAX_CORRUPTIONS_KEPT,
    MAX_FILE_BYTES, MAX_FORMATS, MAX_TOPICS, ParamChange, ParamValue, Topic, Truncation, Value,
};

/// The file magic: "ULog" and 0x01 0x12 0x35.
pub(crate) const MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];

/// A sync message's payload, which a reader searches for to recover.
pub(crate) const SYNC_MAGIC: [u8; 8] = [0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12];

/// The header's size.
pub(crate) const HEADER_BYTES: usize = 16;

/// The flag-bits message's payload as the spec defines it now; a longer
/// one is read for these and the rest ignored, as the spec says.
pub(crate) const FLAG_BITS_BYTES: usize = 40;

/// Layout memory any file may use, however small; beyond it, layouts may
/// take [`LAYOUT_BYTES_PER_INPUT_BYTE`] per byte of input.
const LAYOUT_ALLOWANCE: usize = 1 << 20;
const LAYOUT_BYTES_PER_INPUT_BYTE: usize = 2;

/// pyulog's test for an implausible header of an unknown message: type 0,
/// size 0, or larger than any message a logger writes but data.
fn implausible(ty: u8, size: usize) -> bool {
    ty == 0 || size == 0 || size > 10_000
}

impl Log {
    /// Parses a whole ULog held in memory.
    ///
    /// A file cut mid-message is read as far as it is whole and sets
    /// [`Log::truncated`]; corrupt data is skipped (see [`Log::corrupt`]).
    /// Bytes that are not a ULog, definitions that cannot be parsed, or an
    /// unknown incompatible flag are an [`Error`].
    pub fn read(bytes: &[u8]) -> Result<Log, Error> {
        Reader::new(bytes).run()
    }

    /// Reads and parses the file at `path`, refusing one over
    /// [`MAX_FILE_BYTES`] without reading it.
    pub fn read_file(path: &Path) -> Result<Log, Error> {
        Log::read(&read_file_bytes(path)?)
    }
}

/// The bytes of the regular file at `path`: a directory, FIFO or device
/// is refused before it is opened ([`Error::NotAFile`]), a file over
/// [`MAX_FILE_BYTES`] before it is read ([`Error::FileTooLarge`]), and the
/// read is bounded again, since the file may grow after the check.
pub fn read_file_bytes(path: &Path) -> Result<Vec<u8>, Error> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let regular = |meta: &std::fs::Metadata| match not_regular(&meta.file_type()) {
        Some(kind) => Err(Error::NotAFile {
            path: path.to_path_buf(),
            kind,
        }),
        None => Ok(()),
    };
    regular(&std::fs::metadata(path).map_err(io)?)?;
    let file = std::fs::File::open(path).map_err(io)?;
    // What was opened, should the path have changed since.
    let meta = file.metadata().map_err(io)?;
    regular(&meta)?;
    let size = meta.len();
    let too_large = |size| Error::FileTooLarge {
        path: path.to_path_buf(),
        size,
        limit: MAX_FILE_BYTES,
    };
    if size > MAX_FILE_BYTES {
        return Err(too_large(size));
    }
    let mut bytes = Vec::with_capacity(usize::try_from(size).unwrap_or(0));
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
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

/// One message: its offset, type and payload, and where the next starts.
struct Msg<'a> {
    offset: usize,
    ty: u8,
    payload: &'a [u8],
    end: usize,
}

/// What is at a position.
enum Next<'a> {
    /// Nothing: the section ends exactly here.
    End,
    /// A message that does not fit before the end.
    Cut {
        offset: usize,
        reason: String,
    },
    Msg(Msg<'a>),
}

/// The message at `pos`, if it ends by `limit`.
fn next(bytes: &[u8], pos: usize, limit: usize) -> Next<'_> {
    if pos >= limit {
        return Next::End;
    }
    let avail = limit - pos;
    let Some(head) = bytes.get(pos..pos.saturating_add(3)).filter(|_| avail >= 3) else {
        return Next::Cut {
            offset: pos,
            reason: format!("a message header needs 3 bytes and {avail} are left"),
        };
    };
    let size = usize::from(u16::from_le_bytes(le_bytes(head)));
    let ty = head.get(2).copied().unwrap_or(0);
    let start = pos.saturating_add(3);
    let end = start.saturating_add(size);
    match bytes.get(start..end).filter(|_| end <= limit) {
        Some(payload) => Next::Msg(Msg {
            offset: pos,
            ty,
            payload,
            end,
        }),
        None => Next::Cut {
            offset: pos,
            reason: format!(
                "message {} needs {size} bytes of payload and {} are left",
                type_name(ty),
                avail - 3
            ),
        },
    }
}

/// `key_len`, `type name` and the value, as 'I', 'P' and (after a byte)
/// 'M' and 'Q' carry them.
fn key_value(p: &[u8]) -> Result<(String, String, &[u8]), String> {
    let Some((&key_len, rest)) = p.split_first() else {
        return Err("the message is empty; it needs a key length".into());
    };
    let key_len = usize::from(key_len);
    let (Some(key), Some(value)) = (rest.get(..key_len), rest.get(key_len..)) else {
        return Err(format!(
            "the key length {key_len} runs past the message's {} bytes",
            p.len()
        ));
    };
    let key = decode(key);
    let Some((ty, name)) = key.split_once(' ') else {
        return Err(format!("key '{}' is not 'type name'", clip(&key)));
    };
    if name.is_empty() {
        return Err(format!("key '{}' has an empty name", clip(&key)));
    }
    Ok((ty.to_string(), name.to_string(), value))
}

/// A parameter's name and value from a 'P' payload (or a 'Q' one after
/// its first byte).
fn param(p: &[u8]) -> Result<(String, ParamValue), String> {
    let (ty, name, value) = key_value(p)?;
    let v = match (ty.as_str(), value.len()) {
        ("int32_t", 4) => ParamValue::Int32(i32::from_le_bytes(le_bytes(value))),
        ("float", 4) => ParamValue::Float(f32::from_le_bytes(le_bytes(value))),
        _ => {
            return Err(format!(
                "parameter '{}' has type '{}' and {} value bytes; a parameter is a 4-byte int32_t or float",
                clip(&name),
                clip(&ty),
                value.len()
            ));
        }
    };
    Ok((name, v))
}

/// An info value of type `ty` from its bytes (see [`Value`]).
pub(crate) fn info_value(ty: &str, bytes: &[u8]) -> Value {
    let Ok((base, array_len)) = split_array(ty) else {
        return Value::Bytes(bytes.to_vec());
    };
    let Some(t) = BasicType::from_name(base) else {
        return Value::Bytes(bytes.to_vec());
    };
    if t == BasicType::Char {
        let s = decode(bytes);
        return Value::Str(s.trim_end_matches('\0').to_string());
    }
    let size = t.size();
    if array_len.is_none() && bytes.len() == size {
        return scalar(t, bytes);
    }
    // One-byte arrays stay bytes: as one Value each they would take 32
    // times the file's bytes.
    if size == 1 || !bytes.len().is_multiple_of(size) {
        return Value::Bytes(bytes.to_vec());
    }
    Value::Array(bytes.chunks_exact(size).map(|c| scalar(t, c)).collect())
}

fn scalar(t: BasicType, b: &[u8]) -> Value {
    match t {
        BasicType::I8 => Value::Int(i8::from_le_bytes(le_bytes(b)).into()),
        BasicType::I16 => Value::Int(i16::from_le_bytes(le_bytes(b)).into()),
        BasicType::I32 => Value::Int(i32::from_le_bytes(le_bytes(b)).into()),
        BasicType::I64 => Value::Int(i64::from_le_bytes(le_bytes(b))),
        BasicType::U8 => Value::UInt(u8::from_le_bytes(le_bytes(b)).into()),
        BasicType::U16 => Value::UInt(u16::from_le_bytes(le_bytes(b)).into()),
        BasicType::U32 => Value::UInt(u32::from_le_bytes(le_bytes(b)).into()),
        BasicType::U64 => Value::UInt(u64::from_le_bytes(le_bytes(b))),
        BasicType::F32 => Value::Float(f32::from_le_bytes(le_bytes(b)).into()),
        BasicType::F64 => Value::Float(f64::from_le_bytes(le_bytes(b))),
        BasicType::Bool => Value::Bool(le_bytes::<1>(b)[0] != 0),
        BasicType::Char => Value::Str(decode(b).trim_end_matches('\0').to_string()),
    }
}

/// No subscription for a msg_id.
const NO_TOPIC: u32 = u32::MAX;

struct Reader<'a> {
    bytes: &'a [u8],
    log: Log,
    /// Each format's message offset, for errors.
    format_offsets: HashMap<String, usize>,
    sizes: Sizes,
    /// Layouts by format name, built at a format's first subscription
    /// (and the error, for a format that cannot be subscribed).
    layouts: HashMap<String, Result<Arc<Layout>, FormatError>>,
    /// What layouts may still take.
    layout_budget: usize,
    /// Topic index by (name, multi_id).
    topic_index: HashMap<(String, u8), usize>,
    /// Topic index by msg_id ([`NO_TOPIC`] for none); 65536 entries once
    /// the data section starts.
    subscriptions: Vec<u32>,
    /// The largest data timestamp so far (the header's to begin with):
    /// what pyulog stamps parameter changes and dropouts with.
    last_timestamp: u64,
    /// 'M' values as raw bytes, joined per set, decoded at the end so that
    /// a character split between two pieces survives.
    multi_raw: BTreeMap<String, (String, Vec<Vec<u8>>)>,
    /// The flag bits' offsets of appended data.
    appended_offsets: [u64; 3],
}

/// What the data section does after a message.
enum After {
    /// Go on at the next message.
    Next,
    /// The header is not plausible: search for the sync magic after it.
    Resync(String),
    /// Go on at this offset (after a sync magic found in a skipped
    /// message), noting the corruption.
    Jump(usize, String),
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Reader<'a> {
        Reader {
            bytes,
            log: Log::default(),
            format_offsets: HashMap::new(),
            sizes: Sizes::default(),
            layouts: HashMap::new(),
            // Capped so that a layout's name offsets fit a u32.
            layout_budget: LAYOUT_ALLOWANCE
                .saturating_add(bytes.len().saturating_mul(LAYOUT_BYTES_PER_INPUT_BYTE))
                .min(u32::MAX as usize),
            topic_index: HashMap::new(),
            subscriptions: Vec::new(),
            last_timestamp: 0,
            multi_raw: BTreeMap::new(),
            appended_offsets: [0; 3],
        }
    }

    fn run(mut self) -> Result<Log, Error> {
        self.header()?;
        let data_start = self.definitions()?;
        self.resolve_formats()?;
        if let Some(start) = data_start {
            self.subscriptions = vec![NO_TOPIC; 1 << 16];
            let segments = self.segments(start);
            let last = segments.len().saturating_sub(1);
            for (i, &(from, to)) in segments.iter().enumerate() {
                self.data(from, to, i == last);
            }
        }
        Ok(self.finish())
    }

    fn header(&mut self) -> Result<(), Error> {
        let b = self.bytes;
        let Some(header) = b.get(..HEADER_BYTES) else {
            return Err(Error::NotULog {
                offset: 0,
                reason: format!(
                    "{} bytes is shorter than the {HEADER_BYTES}-byte header",
                    b.len()
                ),
            });
        };
        if header.get(..7) != Some(&MAGIC[..]) {
            return Err(Error::NotULog {
                offset: 0,
                reason: "the file does not start with the ULog magic".into(),
            });
        }
        self.log.version = header.get(7).copied().unwrap_or(0);
        self.log.start_timestamp_us = u64::from_le_bytes(le_bytes(header.get(8..).unwrap_or(&[])));
        self.last_timestamp = self.log.start_timestamp_us;
        Ok(())
    }

    /// Reads the definitions section; returns where the data section
    /// starts, or None if the file ends mid-message first.
    fn definitions(&mut self) -> Result<Option<usize>, Error> {
        let mut pos = HEADER_BYTES;
        let len = self.bytes.len();
        loop {
            let msg = match next(self.bytes, pos, len) {
                Next::End => return Ok(Some(pos)),
                Next::Cut { offset, reason } => {
                    self.log.truncated = Some(Truncation { offset, reason });
                    return Ok(None);
                }
                Next::Msg(m) => m,
            };
            let bad = |reason: String| Error::Definitions {
                offset: msg.offset,
                reason: format!("{} message: {reason}", type_name(msg.ty)),
            };
            match msg.ty {
                // The data section starts at the first subscription or
                // logged string (the spec's rule and pyulog's).
                b'A' | b'L' | b'C' => return Ok(Some(msg.offset)),
                b'B' if msg.offset == HEADER_BYTES => self.flag_bits(&msg)?,
                b'F' => self.format(&msg)?,
                b'I' => {
                    let (ty, name, value) = key_value(msg.payload).map_err(bad)?;
                    self.log.info.insert(name, info_value(&ty, value));
                }
                b'M' => self.multi_info(msg.payload).map_err(bad)?,
                b'P' => {
                    let (name, value) = param(msg.payload).map_err(bad)?;
                    self.log.initial_params.insert(name, value);
                }
                b'Q' => self.default_param(msg.payload).map_err(bad)?,
                ty => {
                    // A flag-bits message elsewhere than first is out of
                    // spec; like any unknown message it is skipped, but
                    // garbage where a header should be cannot be.
                    if implausible(ty, msg.payload.len()) {
                        return Err(Error::Definitions {
                            offset: msg.offset,
                            reason: format!(
                                "a message of type {} and {} bytes is not a ULog message: the definitions are corrupt",
                                type_name(ty),
                                msg.payload.len()
                            ),
                        });
                    }
                }
            }
            pos = msg.end;
        }
    }

    fn flag_bits(&mut self, msg: &Msg<'_>) -> Result<(), Error> {
        let p = msg.payload;
        if p.len() < FLAG_BITS_BYTES {
            return Err(Error::Definitions {
                offset: msg.offset,
                reason: format!(
                    "the flag-bits message has {} bytes; it needs {FLAG_BITS_BYTES}",
                    p.len()
                ),
            });
        }
        self.log.compat_flags = le_bytes(p);
        let incompat: [u8; 8] = le_bytes(p.get(8..).unwrap_or(&[]));
        let unknown = incompat[0] & !1 != 0 || incompat[1..].iter().any(|b| *b != 0);
        if unknown {
            return Err(Error::IncompatibleFlags {
                offset: msg.offset,
                incompat_flags: incompat,
            });
        }
        self.log.appended_data = incompat[0] & 1 != 0;
        for (i, o) in self.appended_offsets.iter_mut().enumerate() {
            let at = 16 + 8 * i;
            *o = u64::from_le_bytes(le_bytes(p.get(at..).unwrap_or(&[])));
        }
        Ok(())
    }

    fn format(&mut self, msg: &Msg<'_>) -> Result<(), Error> {
        let text = decode(msg.payload);
        let f = format::parse_format_text(&text).map_err(|e| Error::Format {
            offset: Some(msg.offset),
            format: clip(&e.format).into_owned(),
            reason: e.reason,
        })?;
        if !self.log.formats.contains_key(&f.name) && self.log.formats.len() >= MAX_FORMATS {
            return Err(Error::Format {
                offset: Some(msg.offset),
                format: clip(&f.name).into_owned(),
                reason: format!("a log may define at most {MAX_FORMATS} formats"),
            });
        }
        // A later definition replaces an earlier one, as in pyulog.
        self.format_offsets.insert(f.name.clone(), msg.offset);
        self.log.formats.insert(f.name.clone(), f);
        Ok(())
    }

    fn multi_info(&mut self, p: &[u8]) -> Result<(), String> {
        let Some((&continued, rest)) = p.split_first() else {
            return Err("the message is empty; it needs is_continued".into());
        };
        let (ty, name, value) = key_value(rest)?;
        match self.multi_raw.get_mut(&name) {
            Some((_, sets)) => match sets.last_mut() {
                Some(last) if continued != 0 => last.extend_from_slice(value),
                _ => sets.push(value.to_vec()),
            },
            None => {
                self.multi_raw.insert(name, (ty, vec![value.to_vec()]));
            }
        }
        Ok(())
    }

    fn default_param(&mut self, p: &[u8]) -> Result<(), String> {
        let Some((&default_types, rest)) = p.split_first() else {
            return Err("the message is empty; it needs default_types".into());
        };
        let (name, value) = param(rest)?;
        self.log.default_params.push(DefaultParam {
            default_types,
            name,
            value,
        });
        Ok(())
    }

    /// Every format's size, through the formats it nests; the first that
    /// is not valid is the error.
    fn resolve_formats(&mut self) -> Result<(), Error> {
        let names: Vec<String> = self.log.formats.keys().cloned().collect();
        for name in &names {
            if let Err(e) = self.sizes.resolve(&self.log.formats, name) {
                return Err(Error::Format {
                    offset: self.format_offsets.get(&e.format).copied(),
                    format: clip(&e.format).into_owned(),
                    reason: e.reason,
                });
            }
        }
        for (name, f) in self.log.formats.iter_mut() {
            f.size = self.sizes.size_of(name).unwrap_or(0);
        }
        Ok(())
    }

    /// The stretches of the data section: from `start` to the first
    /// appended offset, then each appended part (pyulog's reading: a
    /// message that runs past an appended offset was cut by the crash the
    /// appended data records, and is dropped).
    fn segments(&mut self, start: usize) -> Vec<(usize, usize)> {
        let len = self.bytes.len();
        let mut starts = vec![start];
        if self.log.appended_data {
            let offsets = self.appended_offsets;
            for &o in offsets.iter().take_while(|o| **o != 0) {
                let prev = starts.last().copied().unwrap_or(start);
                match usize::try_from(o) {
                    Ok(o) if o > prev && o <= len => starts.push(o),
                    _ => self.corrupt(start, 0, || {
                        format!(
                            "appended-data offset {o} is not after the data section's start ({prev}) and within the file ({len} bytes); ignored"
                        )
                    }),
                }
            }
        }
        let ends = starts.iter().skip(1).copied().chain([len]);
        starts.iter().copied().zip(ends).collect()
    }

    /// Records a corrupt stretch; the reason is made only for those kept.
    fn corrupt(&mut self, offset: usize, skipped_bytes: usize, reason: impl FnOnce() -> String) {
        self.log.corrupt_total = self.log.corrupt_total.saturating_add(1);
        if self.log.corrupt.len() < MAX_CORRUPTIONS_KEPT {
            self.log.corrupt.push(Corruption {
                offset,
                skipped_bytes,
                reason: reason(),
            });
        }
    }

    /// Reads data-section messages from `from` to `to`. A message cut at
    /// `to` is the file's truncation if this is the last stretch.
    fn data(&mut self, from: usize, to: usize, last: bool) {
        let mut pos = from;
        loop {
            let msg = match next(self.bytes, pos, to) {
                Next::End => return,
                Next::Cut { offset, reason } => {
                    if last {
                        self.log.truncated = Some(Truncation { offset, reason });
                    }
                    return;
                }
                Next::Msg(m) => m,
            };
            pos = match self.message(&msg) {
                Ok(After::Next) => msg.end,
                Ok(After::Jump(to_pos, reason)) => {
                    let skipped = to_pos.saturating_sub(msg.offset);
                    self.corrupt(msg.offset, skipped, || reason);
                    to_pos
                }
                Ok(After::Resync(reason)) => {
                    let from_pos = msg.offset.saturating_add(1);
                    match find_sync(self.bytes, from_pos, to) {
                        Some(at) => {
                            let resume = at.saturating_add(SYNC_MAGIC.len());
                            let skipped = resume.saturating_sub(msg.offset);
                            self.corrupt(msg.offset, skipped, || {
                                format!("{reason}; skipped to the next sync magic, at byte {at}")
                            });
                            resume
                        }
                        None => {
                            let skipped = to.saturating_sub(msg.offset);
                            self.corrupt(msg.offset, skipped, || {
                                format!("{reason}; no sync magic follows, so the {skipped} bytes after it are not read")
                            });
                            return;
                        }
                    }
                }
                Err(reason) => {
                    // A known message whose payload is malformed: skipped
                    // by its size, as pyulog skips it.
                    let skipped = msg.end.saturating_sub(msg.offset);
                    let ty = type_name(msg.ty);
                    self.corrupt(msg.offset, skipped, || {
                        format!("{ty} message: {reason}; skipped")
                    });
                    msg.end
                }
            };
        }
    }

    /// Handles one data-section message. An error is a malformed known
    /// message, which is skipped.
    fn message(&mut self, msg: &Msg<'_>) -> Result<After, String> {
        let p = msg.payload;
        match msg.ty {
            b'A' => self.subscribe(p)?,
            b'R' => {
                let [lo, hi] = two(p, "an unsubscription")?;
                let id = usize::from(u16::from_le_bytes([lo, hi]));
                if let Some(s) = self.subscriptions.get_mut(id) {
                    *s = NO_TOPIC;
                }
            }
            b'D' => self.sample(p)?,
            b'L' => {
                if p.len() < 9 {
                    return Err(format!(
                        "{} bytes; a logged string needs at least 9",
                        p.len()
                    ));
                }
                self.log.messages.push(LogMessage {
                    level: p.first().copied().unwrap_or(0),
                    timestamp_us: u64::from_le_bytes(le_bytes(p.get(1..).unwrap_or(&[]))),
                    tag: None,
                    text: decode(p.get(9..).unwrap_or(&[])),
                });
            }
            b'C' => {
                if p.len() < 11 {
                    return Err(format!(
                        "{} bytes; a tagged logged string needs at least 11",
                        p.len()
                    ));
                }
                self.log.messages.push(LogMessage {
                    level: p.first().copied().unwrap_or(0),
                    tag: Some(u16::from_le_bytes(le_bytes(p.get(1..).unwrap_or(&[])))),
                    timestamp_us: u64::from_le_bytes(le_bytes(p.get(3..).unwrap_or(&[]))),
                    text: decode(p.get(11..).unwrap_or(&[])),
                });
            }
            b'O' => {
                let [lo, hi] = two(p, "a dropout")?;
                self.log.dropouts.push(Dropout {
                    timestamp_us: self.last_timestamp,
                    duration_ms: u16::from_le_bytes([lo, hi]),
                });
            }
            // Sync: nothing to keep; its use is to be searched for.
            b'S' => {}
            b'I' => {
                let (ty, name, value) = key_value(p)?;
                self.log.info.insert(name, info_value(&ty, value));
            }
            b'M' => self.multi_info(p)?,
            b'P' => {
                let (name, value) = param(p)?;
                self.log.changed_params.push(ParamChange {
                    timestamp_us: self.last_timestamp,
                    name,
                    value,
                });
            }
            b'Q' => self.default_param(p)?,
            ty => {
                // Unknown here (formats and flag bits belong to the
                // definitions): skipped by size, as the spec asks, unless
                // the header is garbage. Like pyulog, a sync magic inside
                // a skipped message means the stream resumes after it.
                if implausible(ty, p.len()) {
                    return Ok(After::Resync(format!(
                        "a message of type {} and {} bytes is not plausible",
                        type_name(ty),
                        p.len()
                    )));
                }
                if let Some(at) = find_sync(self.bytes, msg.offset.saturating_add(3), msg.end) {
                    return Ok(After::Jump(
                        at.saturating_add(SYNC_MAGIC.len()),
                        format!(
                            "an unknown message of type {} holds a sync magic at byte {at}; resumed after it",
                            type_name(ty)
                        ),
                    ));
                }
            }
        }
        Ok(After::Next)
    }

    fn subscribe(&mut self, p: &[u8]) -> Result<(), String> {
        if p.len() < 3 {
            return Err(format!(
                "{} bytes; a subscription needs at least 3",
                p.len()
            ));
        }
        let multi_id = p.first().copied().unwrap_or(0);
        let msg_id = usize::from(u16::from_le_bytes(le_bytes(p.get(1..).unwrap_or(&[]))));
        let name = decode(p.get(3..).unwrap_or(&[]));
        // Whatever happens below, msg_id no longer means what it did.
        if let Some(s) = self.subscriptions.get_mut(msg_id) {
            *s = NO_TOPIC;
        }
        let layout = self.layout(&name)?;
        let key = (name, multi_id);
        let index = match self.topic_index.get(&key) {
            Some(&i) => i,
            None => {
                if self.log.topics.len() >= MAX_TOPICS {
                    return Err(format!(
                        "subscription to '{}' is over the {MAX_TOPICS} a log may make",
                        clip(&key.0)
                    ));
                }
                let i = self.log.topics.len();
                self.log.topics.push(Topic {
                    name: key.0.clone(),
                    multi_id,
                    layout,
                    rows: Vec::new(),
                    timestamps: Vec::new(),
                });
                self.topic_index.insert(key, i);
                i
            }
        };
        if let Some(s) = self.subscriptions.get_mut(msg_id) {
            *s = u32::try_from(index).unwrap_or(NO_TOPIC);
        }
        Ok(())
    }

    /// The layout of format `name`, built once.
    fn layout(&mut self, name: &str) -> Result<Arc<Layout>, String> {
        if !self.log.formats.contains_key(name) {
            return Err(format!(
                "subscription to '{}', which no format defines",
                clip(name)
            ));
        }
        let result = match self.layouts.get(name) {
            Some(r) => r.clone(),
            None => {
                let r = format::flatten(
                    &self.log.formats,
                    &mut self.sizes,
                    name,
                    &mut self.layout_budget,
                )
                .map(Arc::new);
                self.layouts.insert(name.to_string(), r.clone());
                r
            }
        };
        result.map_err(|e| format!("subscription to format '{}': {}", clip(&e.format), e.reason))
    }

    /// A data message: one sample of its subscription.
    fn sample(&mut self, p: &[u8]) -> Result<(), String> {
        if p.len() < 2 {
            return Err(format!(
                "{} bytes; a data message needs at least 2",
                p.len()
            ));
        }
        let msg_id = u16::from_le_bytes(le_bytes(p));
        let index = self
            .subscriptions
            .get(usize::from(msg_id))
            .copied()
            .unwrap_or(NO_TOPIC);
        let Some(topic) = self.log.topics.get_mut(index as usize) else {
            return Err(format!("msg_id {msg_id} has no subscription"));
        };
        let data = p.get(2..).unwrap_or(&[]);
        let layout = &topic.layout;
        // The logger may leave out trailing padding, so anything from the
        // size without it to the full size is a whole sample.
        let (Some(row), true) = (data.get(..layout.row_size), data.len() <= layout.full_size)
        else {
            return Err(format!(
                "'{}' sample of {} bytes; its format is {} bytes, {} without trailing padding",
                clip(&topic.name),
                data.len(),
                layout.full_size,
                layout.row_size
            ));
        };
        let at = layout.timestamp_offset;
        let t = u64::from_le_bytes(le_bytes(row.get(at..).unwrap_or(&[])));
        topic.rows.extend_from_slice(row);
        topic.timestamps.push(t);
        self.last_timestamp = self.last_timestamp.max(t);
        Ok(())
    }

    fn finish(mut self) -> Log {
        for (name, (ty, sets)) in std::mem::take(&mut self.multi_raw) {
            let values = sets.iter().map(|b| info_value(&ty, b)).collect();
            self.log.multi_info.insert(name, values);
        }
        for t in &mut self.log.topics {
            t.rows.shrink_to_fit();
            t.timestamps.shrink_to_fit();
        }
        self.log
            .topics
            .sort_by(|a, b| (&a.name, a.multi_id).cmp(&(&b.name, b.multi_id)));
        self.log.topics.shrink_to_fit();
        self.log.changed_params.shrink_to_fit();
        self.log.default_params.shrink_to_fit();
        self.log.dropouts.shrink_to_fit();
        self.log.messages.shrink_to_fit();
        self.log
    }
}

/// A payload of exactly two bytes.
fn two(p: &[u8], what: &str) -> Result<[u8; 2], String> {
    match p {
        &[lo, hi] => Ok([lo, hi]),
        _ => Err(format!("{} bytes; {what} has 2", p.len())),
    }
}

/// Where the next sync magic starts in `bytes[from..to]`.
fn find_sync(bytes: &[u8], from: usize, to: usize) -> Option<usize> {
    let hay = bytes.get(from..to.min(bytes.len()))?;
    hay.windows(SYNC_MAGIC.len())
        .position(|w| w == SYNC_MAGIC)
        .map(|i| from.saturating_add(i))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_values_by_type() {
        assert_eq!(info_value("char[4]", b"PX4\0"), Value::Str("PX4".into()));
        assert_eq!(
            info_value("int32_t", &(-3i32).to_le_bytes()),
            Value::Int(-3)
        );
        assert_eq!(info_value("uint32_t", &7u32.to_le_bytes()), Value::UInt(7));
        assert_eq!(
            info_value("float", &1.5f32.to_le_bytes()),
            Value::Float(1.5)
        );
        assert_eq!(info_value("bool", &[1]), Value::Bool(true));
        assert_eq!(
            info_value("uint16_t[2]", &[1, 0, 2, 0]),
            Value::Array(vec![Value::UInt(1), Value::UInt(2)])
        );
        assert_eq!(info_value("uint8_t[2]", &[1, 2]), Value::Bytes(vec![1, 2]));
        // A length that does not fit the type, or a type that is not basic.
        assert_eq!(info_value("int32_t", &[1, 2]), Value::Bytes(vec![1, 2]));
        assert_eq!(info_value("thing", &[9]), Value::Bytes(vec![9]));
    }

    #[test]
    fn messages_are_cut_at_the_limit() {
        let bytes = [5, 0, b'X', 1, 2, 3, 4, 5, 9];
        assert!(matches!(
            next(&bytes, 0, 8),
            Next::Msg(Msg {
                end: 8,
                ty: b'X',
                ..
            })
        ));
        assert!(matches!(next(&bytes, 0, 7), Next::Cut { offset: 0, .. }));
        assert!(matches!(next(&bytes, 8, 9), Next::Cut { offset: 8, .. }));
        assert!(matches!(next(&bytes, 9, 9), Next::End));
    }

    #[test]
    fn key_values_are_bounded_by_the_message() {
        assert!(key_value(&[]).is_err());
        assert!(key_value(&[9, b'a']).is_err());
        assert!(key_value(b"\x05int8_").is_err());
        let (ty, name, value) = key_value(b"\x07float x\x01\x02").unwrap();
        assert_eq!(
            (ty.as_str(), name.as_str(), value),
            ("float", "x", &[1u8, 2][..])
        );
        assert!(param(b"\x07float x\x01\x02").is_err());
        assert_eq!(
            param(b"\x07float x\x00\x00\x80\x3f").unwrap(),
            ("x".to_string(), ParamValue::Float(1.0))
        );
    }

    #[test]
    fn sync_is_found_only_inside_the_range() {
        let mut b = vec![0u8; 20];
        b.extend_from_slice(&SYNC_MAGIC);
        assert_eq!(find_sync(&b, 0, b.len()), Some(20));
        assert_eq!(find_sync(&b, 0, 27), None);
        assert_eq!(find_sync(&b, 21, b.len()), None);
        assert_eq!(find_sync(&b, 100, 10), None);
    }
}
