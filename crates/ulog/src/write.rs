//! The writer: a log built in memory, definitions before data whatever
//! the order of calls.

use std::collections::BTreeMap;

use crate::format::{self, FormatError, Layout, Sizes};
use crate::read::{FLAG_BITS_BYTES, MAGIC, SYNC_MAGIC};
use crate::text::{clip, truncate_at_char};
use crate::{Error, Format, MAX_FORMATS, ParamValue};

/// The largest payload a message can have.
const MAX_PAYLOAD: usize = u16::MAX as usize;

/// Builds a ULog in memory: [`Writer::finish`] returns the file's bytes.
///
/// Definitions (formats, info, initial and default parameters) are kept
/// apart from the data section and written before it, whatever the order
/// of the calls. The data section (subscriptions, samples, parameter
/// changes, dropouts, logged strings) is written in call order. Readers
/// take the data section to begin at the first subscription or logged
/// string, so a [`Writer::param_change_f32`] before either is written as
/// an initial value, and a [`Writer::dropout`] before either is lost on
/// reading.
#[derive(Debug, Clone)]
pub struct Writer {
    start_timestamp_us: u64,
    definitions: Vec<u8>,
    data: Vec<u8>,
    formats: BTreeMap<String, Format>,
    sizes: Sizes,
    topics: Vec<WriterTopic>,
    /// Whether a subscription or logged string has been written, which
    /// starts the data section for a reader.
    data_started: bool,
    /// Whether a default parameter was written (a compat flag says so).
    has_defaults: bool,
}

#[derive(Debug, Clone)]
struct WriterTopic {
    name: String,
    multi_id: u8,
    layout: Layout,
}

/// Appends one message; the payload must fit (callers make it).
fn push_message(out: &mut Vec<u8>, ty: u8, payload: &[u8]) {
    let size = u16::try_from(payload.len()).unwrap_or(u16::MAX);
    out.extend_from_slice(&size.to_le_bytes());
    out.push(ty);
    out.extend_from_slice(payload.get(..usize::from(size)).unwrap_or(payload));
}

/// `key_len`, the key and the value, after `prefix`; the value is cut to
/// fit the message.
///
/// # Panics
/// If the key (type, a space and name) is over 255 bytes: a u8 holds its
/// length, and a name that long is a caller's mistake, not data.
fn key_value_payload(prefix: &[u8], key: &str, value: &[u8]) -> Vec<u8> {
    let key_len = u8::try_from(key.len()).unwrap_or_else(|_| {
        panic!(
            "ULog key '{}' is {} bytes; a key (type and name) is at most 255",
            clip(key),
            key.len()
        )
    });
    let room = MAX_PAYLOAD - prefix.len() - 1 - key.len();
    let value = value.get(..room.min(value.len())).unwrap_or(value);
    let mut p = Vec::with_capacity(prefix.len() + 1 + key.len() + value.len());
    p.extend_from_slice(prefix);
    p.push(key_len);
    p.extend_from_slice(key.as_bytes());
    p.extend_from_slice(value);
    p
}

/// A parameter's key and value bytes.
fn param_key_value(name: &str, value: ParamValue) -> (String, [u8; 4]) {
    match value {
        ParamValue::Int32(v) => (format!("int32_t {name}"), v.to_le_bytes()),
        ParamValue::Float(v) => (format!("float {name}"), v.to_le_bytes()),
    }
}

/// A `char[N]` key and value, the value cut to fit beside the key.
fn text_key_value(prefix_len: usize, key: &str, value: &str) -> (String, String) {
    let full = format!("char[{}] {key}", value.len());
    let room = MAX_PAYLOAD.saturating_sub(prefix_len + 1 + full.len());
    let value = truncate_at_char(value, room);
    (format!("char[{}] {key}", value.len()), value.to_string())
}

fn format_error(e: FormatError) -> Error {
    Error::Format {
        offset: None,
        format: clip(&e.format).into_owned(),
        reason: e.reason,
    }
}

impl Writer {
    /// A log whose header says logging started at `start_timestamp_us`.
    pub fn new(start_timestamp_us: u64) -> Writer {
        Writer {
            start_timestamp_us,
            definitions: Vec::new(),
            data: Vec::new(),
            formats: BTreeMap::new(),
            sizes: Sizes::default(),
            topics: Vec::new(),
            data_started: false,
            has_defaults: false,
        }
    }

    /// A `char[N]` info message `key` = `value` (a value too long for a
    /// message is cut, at a character boundary).
    ///
    /// # Panics
    /// If `key` is too long for a ULog key (about 245 bytes).
    pub fn info(&mut self, key: &str, value: &str) {
        let (k, v) = text_key_value(0, key, value);
        let p = key_value_payload(&[], &k, v.as_bytes());
        push_message(&mut self.definitions, b'I', &p);
    }

    /// A `char[N]` multi-info message; `continued` joins it to the
    /// previous one of the same key.
    ///
    /// # Panics
    /// If `key` is too long for a ULog key (about 245 bytes).
    pub fn multi_info(&mut self, key: &str, value: &str, continued: bool) {
        let (k, v) = text_key_value(1, key, value);
        let p = key_value_payload(&[u8::from(continued)], &k, v.as_bytes());
        push_message(&mut self.definitions, b'M', &p);
    }

    fn param(&mut self, name: &str, value: ParamValue, in_flight: bool) {
        let (key, bytes) = param_key_value(name, value);
        let p = key_value_payload(&[], &key, &bytes);
        let out = if in_flight && self.data_started {
            &mut self.data
        } else {
            &mut self.definitions
        };
        push_message(out, b'P', &p);
    }

    /// An initial `float` parameter, in the definitions.
    ///
    /// # Panics
    /// If `name` is over 249 bytes.
    pub fn param_f32(&mut self, name: &str, value: f32) {
        self.param(name, ParamValue::Float(value), false);
    }

    /// An initial `int32_t` parameter, in the definitions.
    ///
    /// # Panics
    /// If `name` is over 247 bytes.
    pub fn param_i32(&mut self, name: &str, value: i32) {
        self.param(name, ParamValue::Int32(value), false);
    }

    /// A `float` parameter changed in flight, in the data section (a
    /// reader stamps it with the last data timestamp before it).
    ///
    /// # Panics
    /// If `name` is over 249 bytes.
    pub fn param_change_f32(&mut self, name: &str, value: f32) {
        self.param(name, ParamValue::Float(value), true);
    }

    /// An `int32_t` parameter changed in flight.
    ///
    /// # Panics
    /// If `name` is over 247 bytes.
    pub fn param_change_i32(&mut self, name: &str, value: i32) {
        self.param(name, ParamValue::Int32(value), true);
    }

    /// A default value ('Q'): `default_types` bit 0 system-wide, bit 1 the
    /// current configuration's.
    ///
    /// # Panics
    /// If `name` is over 247 bytes.
    pub fn default_param(&mut self, default_types: u8, name: &str, value: ParamValue) {
        let (key, bytes) = param_key_value(name, value);
        let p = key_value_payload(&[default_types], &key, &bytes);
        push_message(&mut self.definitions, b'Q', &p);
        self.has_defaults = true;
    }

    /// Defines format `name` from `fields`, e.g. `"uint64_t timestamp;
    /// float[3] xyz;uint8_t[4] _padding0"`. A nested type must be defined
    /// first; the format is checked as the reader checks one.
    pub fn format(&mut self, name: &str, fields: &str) -> Result<(), Error> {
        let f = format::parse_fields(name, fields).map_err(format_error)?;
        if self.formats.contains_key(name) {
            return Err(format_error(FormatError::new(name, "is already defined")));
        }
        if self.formats.len() >= MAX_FORMATS {
            return Err(format_error(FormatError::new(
                name,
                format!("a log may define at most {MAX_FORMATS} formats"),
            )));
        }
        let mut text = format!("{name}:");
        for d in &f.fields {
            match d.array_len {
                Some(n) => text.push_str(&format!("{}[{n}] {};", d.type_name, d.name)),
                None => text.push_str(&format!("{} {};", d.type_name, d.name)),
            }
        }
        if text.len() > MAX_PAYLOAD {
            return Err(format_error(FormatError::new(
                name,
                format!(
                    "its text is {} bytes; a message holds {MAX_PAYLOAD}",
                    text.len()
                ),
            )));
        }
        self.formats.insert(name.to_string(), f);
        match self.sizes.resolve(&self.formats, name) {
            Ok(size) => {
                if let Some(f) = self.formats.get_mut(name) {
                    f.size = size;
                }
            }
            Err(e) => {
                self.formats.remove(name);
                return Err(format_error(e));
            }
        }
        push_message(&mut self.definitions, b'F', text.as_bytes());
        Ok(())
    }

    /// Subscribes instance `multi_id` of the format `name` (which must
    /// have a `uint64_t timestamp` field); returns its msg_id for
    /// [`Writer::data`].
    pub fn add_topic(&mut self, name: &str, multi_id: u8) -> Result<u16, Error> {
        if !self.formats.contains_key(name) {
            return Err(format_error(FormatError::new(name, "is not defined")));
        }
        if self
            .topics
            .iter()
            .any(|t| t.name == name && t.multi_id == multi_id)
        {
            return Err(Error::Writer {
                reason: format!(
                    "topic '{}' instance {multi_id} is already subscribed",
                    clip(name)
                ),
            });
        }
        let msg_id = u16::try_from(self.topics.len()).map_err(|_| Error::Writer {
            reason: format!(
                "a log can subscribe at most {} topics",
                u16::MAX as usize + 1
            ),
        })?;
        let mut budget = usize::MAX;
        let layout = format::flatten(&self.formats, &mut self.sizes, name, &mut budget)
            .map_err(format_error)?;
        if layout.row_size + 2 > MAX_PAYLOAD || name.len() + 3 > MAX_PAYLOAD {
            return Err(format_error(FormatError::new(
                name,
                format!(
                    "a sample of {} bytes does not fit a data message ({} bytes at most)",
                    layout.row_size,
                    MAX_PAYLOAD - 2
                ),
            )));
        }
        let mut p = vec![multi_id];
        p.extend_from_slice(&msg_id.to_le_bytes());
        p.extend_from_slice(name.as_bytes());
        push_message(&mut self.data, b'A', &p);
        self.data_started = true;
        self.topics.push(WriterTopic {
            name: name.to_string(),
            multi_id,
            layout,
        });
        Ok(msg_id)
    }

    /// One sample of subscription `msg_id`: a value per flattened
    /// non-padding field (the order of [`crate::Topic::field_names`],
    /// `timestamp` included), each converted to its field's type (integers
    /// toward zero, saturating). Trailing padding is left out of the
    /// message, as PX4's logger leaves it out.
    pub fn data(&mut self, msg_id: u16, values: &[f64]) -> Result<(), Error> {
        let Some(topic) = self.topics.get(usize::from(msg_id)) else {
            return Err(Error::Writer {
                reason: format!("msg_id {msg_id} is not subscribed"),
            });
        };
        let layout = &topic.layout;
        if values.len() != layout.fields.len() {
            return Err(Error::Writer {
                reason: format!(
                    "topic '{}' instance {}: {} values given; its format has {} fields (timestamp first)",
                    clip(&topic.name),
                    topic.multi_id,
                    values.len(),
                    layout.fields.len()
                ),
            });
        }
        let mut p = Vec::with_capacity(2 + layout.row_size);
        p.extend_from_slice(&msg_id.to_le_bytes());
        p.resize(2 + layout.row_size, 0);
        let mut encoded = Vec::with_capacity(8);
        for (f, &v) in layout.fields.iter().zip(values) {
            encoded.clear();
            f.ty.encode_f64(v, &mut encoded);
            let at = 2 + usize::from(f.offset);
            if let Some(dst) = p.get_mut(at..at + encoded.len()) {
                dst.copy_from_slice(&encoded);
            }
        }
        push_message(&mut self.data, b'D', &p);
        Ok(())
    }

    /// A dropout mark of `duration_ms` (a reader stamps it with the last
    /// data timestamp before it).
    pub fn dropout(&mut self, duration_ms: u16) {
        push_message(&mut self.data, b'O', &duration_ms.to_le_bytes());
    }

    /// A logged string ('L'); text too long for a message is cut.
    pub fn log_message(&mut self, level: u8, timestamp_us: u64, text: &str) {
        let mut p = vec![level];
        p.extend_from_slice(&timestamp_us.to_le_bytes());
        p.extend_from_slice(truncate_at_char(text, MAX_PAYLOAD - 9).as_bytes());
        push_message(&mut self.data, b'L', &p);
        self.data_started = true;
    }

    /// A tagged logged string ('C'); text too long for a message is cut.
    pub fn log_message_tagged(&mut self, level: u8, tag: u16, timestamp_us: u64, text: &str) {
        let mut p = vec![level];
        p.extend_from_slice(&tag.to_le_bytes());
        p.extend_from_slice(&timestamp_us.to_le_bytes());
        p.extend_from_slice(truncate_at_char(text, MAX_PAYLOAD - 11).as_bytes());
        push_message(&mut self.data, b'C', &p);
        self.data_started = true;
    }

    /// A sync message, which a reader recovering from corruption searches
    /// for.
    pub fn sync(&mut self) {
        push_message(&mut self.data, b'S', &SYNC_MAGIC);
    }

    /// The log's bytes: header (version 1), flag bits (no appended data),
    /// the definitions, then the data section.
    pub fn finish(self) -> Vec<u8> {
        let mut out =
            Vec::with_capacity(16 + 3 + FLAG_BITS_BYTES + self.definitions.len() + self.data.len());
        out.extend_from_slice(&MAGIC);
        out.push(1);
        out.extend_from_slice(&self.start_timestamp_us.to_le_bytes());
        let mut flags = [0u8; FLAG_BITS_BYTES];
        // compat_flags[0] bit 0: the log has default parameters.
        flags[0] = u8::from(self.has_defaults);
        push_message(&mut out, b'B', &flags);
        out.extend_from_slice(&self.definitions);
        out.extend_from_slice(&self.data);
        out
    }
}
