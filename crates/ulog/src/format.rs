//! Message formats: the text of an 'F' message parsed into a [`Format`],
//! sizes resolved through nested formats (bounded, circularity refused), and
//! the flattened field layout a topic's samples are read with.

use std::collections::{BTreeMap, HashMap};

use crate::text::clip;
use crate::{FieldDef, Format};

/// The largest size a format may have: a data message's payload is
/// addressed by a u16 size, so no sample can be larger.
pub const MAX_FORMAT_SIZE: usize = 65_535;

/// How deep formats may nest: a format of basic fields only is 1 deep.
pub const MAX_NESTING: usize = 16;

/// Field names starting with this are padding: counted in the size, never
/// shown, their bytes ignored (the spec's rule).
pub(crate) const PADDING_PREFIX: &str = "_padding";

/// One of ULog's basic binary types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BasicType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Bool,
    Char,
}

/// `N` bytes from the start of `b`, zero-filled where `b` is shorter, so
/// that decoding can never index out of range.
pub(crate) fn le_bytes<const N: usize>(b: &[u8]) -> [u8; N] {
    let mut out = [0u8; N];
    for (d, s) in out.iter_mut().zip(b) {
        *d = *s;
    }
    out
}

impl BasicType {
    /// The basic type spelled `name`, as in a format or an info key.
    pub(crate) fn from_name(name: &str) -> Option<BasicType> {
        Some(match name {
            "int8_t" => BasicType::I8,
            "uint8_t" => BasicType::U8,
            "int16_t" => BasicType::I16,
            "uint16_t" => BasicType::U16,
            "int32_t" => BasicType::I32,
            "uint32_t" => BasicType::U32,
            "int64_t" => BasicType::I64,
            "uint64_t" => BasicType::U64,
            "float" => BasicType::F32,
            "double" => BasicType::F64,
            "bool" => BasicType::Bool,
            "char" => BasicType::Char,
            _ => return None,
        })
    }

    /// Its size in bytes.
    pub(crate) fn size(self) -> usize {
        match self {
            BasicType::I8 | BasicType::U8 | BasicType::Bool | BasicType::Char => 1,
            BasicType::I16 | BasicType::U16 => 2,
            BasicType::I32 | BasicType::U32 | BasicType::F32 => 4,
            BasicType::I64 | BasicType::U64 | BasicType::F64 => 8,
        }
    }

    /// The value at the start of `b` as f64: bool as 0/1, char as its code.
    /// 64-bit integers above 2^53 round, as any conversion to f64 does.
    pub(crate) fn decode_f64(self, b: &[u8]) -> f64 {
        match self {
            BasicType::I8 => f64::from(i8::from_le_bytes(le_bytes(b))),
            BasicType::U8 | BasicType::Char => f64::from(u8::from_le_bytes(le_bytes(b))),
            BasicType::Bool => f64::from(u8::from(le_bytes::<1>(b)[0] != 0)),
            BasicType::I16 => f64::from(i16::from_le_bytes(le_bytes(b))),
            BasicType::U16 => f64::from(u16::from_le_bytes(le_bytes(b))),
            BasicType::I32 => f64::from(i32::from_le_bytes(le_bytes(b))),
            BasicType::U32 => f64::from(u32::from_le_bytes(le_bytes(b))),
            BasicType::I64 => i64::from_le_bytes(le_bytes(b)) as f64,
            BasicType::U64 => u64::from_le_bytes(le_bytes(b)) as f64,
            BasicType::F32 => f64::from(f32::from_le_bytes(le_bytes(b))),
            BasicType::F64 => f64::from_le_bytes(le_bytes(b)),
        }
    }

    /// `v` in this type's little-endian bytes, appended to `out`. Integers
    /// take Rust's `as` conversion: toward zero, saturating, NaN as 0; bool
    /// is 1 for any non-zero value.
    pub(crate) fn encode_f64(self, v: f64, out: &mut Vec<u8>) {
        match self {
            BasicType::I8 => out.extend_from_slice(&(v as i8).to_le_bytes()),
            BasicType::U8 | BasicType::Char => out.extend_from_slice(&(v as u8).to_le_bytes()),
            BasicType::Bool => out.push(u8::from(v != 0.0)),
            BasicType::I16 => out.extend_from_slice(&(v as i16).to_le_bytes()),
            BasicType::U16 => out.extend_from_slice(&(v as u16).to_le_bytes()),
            BasicType::I32 => out.extend_from_slice(&(v as i32).to_le_bytes()),
            BasicType::U32 => out.extend_from_slice(&(v as u32).to_le_bytes()),
            BasicType::I64 => out.extend_from_slice(&(v as i64).to_le_bytes()),
            BasicType::U64 => out.extend_from_slice(&(v as u64).to_le_bytes()),
            BasicType::F32 => out.extend_from_slice(&(v as f32).to_le_bytes()),
            BasicType::F64 => out.extend_from_slice(&v.to_le_bytes()),
        }
    }
}

/// What is wrong with a format, before the reader adds where it was.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FormatError {
    /// The format's name, whole: the reader looks its offset up by it, and
    /// clips it when it makes an [`crate::Error`] of this.
    pub format: String,
    /// What was wrong.
    pub reason: String,
}

impl FormatError {
    pub(crate) fn new(format: &str, reason: impl Into<String>) -> FormatError {
        FormatError {
            format: format.to_string(),
            reason: reason.into(),
        }
    }
}

/// A type string `T` or `T[N]` split into `T` and `N`; `None` for the
/// length when it is not an array. Errors say what was wrong with it.
pub(crate) fn split_array(type_str: &str) -> Result<(&str, Option<usize>), String> {
    let Some(open) = type_str.find('[') else {
        return Ok((type_str, None));
    };
    let base = type_str.get(..open).unwrap_or("");
    let rest = type_str.get(open + 1..).unwrap_or("");
    let Some(digits) = rest.strip_suffix(']') else {
        return Err(format!("type '{}' has no closing ']'", clip(type_str)));
    };
    if digits.is_empty() || !digits.bytes().all(|c| c.is_ascii_digit()) {
        return Err(format!(
            "type '{}': array length '{}' is not a number",
            clip(type_str),
            clip(digits)
        ));
    }
    // Refused before parsing so that no length, however many digits, can
    // overflow: no array can be longer than a format can be large.
    let too_long = || {
        format!(
            "type '{}': array length {} is over {MAX_FORMAT_SIZE}, the largest a format can be",
            clip(type_str),
            clip(digits)
        )
    };
    let trimmed = digits.trim_start_matches('0');
    if trimmed.len() > 6 {
        return Err(too_long());
    }
    let n: usize = digits.parse().map_err(|_| too_long())?;
    if n > MAX_FORMAT_SIZE {
        return Err(too_long());
    }
    Ok((base, Some(n)))
}

/// One field, `type name` or `type[N] name`.
pub(crate) fn parse_field(text: &str) -> Result<FieldDef, String> {
    let Some((type_str, name)) = text.split_once(' ') else {
        return Err(format!(
            "field '{}' is not 'type name' (no space)",
            clip(text)
        ));
    };
    if name.is_empty() || name.contains(' ') {
        return Err(format!(
            "field '{}' is not 'type name' (its name is empty or has a space)",
            clip(text)
        ));
    }
    let (base, array_len) = split_array(type_str)?;
    if base.is_empty() {
        return Err(format!("field '{}' has an empty type", clip(name)));
    }
    Ok(FieldDef {
        type_name: base.to_string(),
        name: name.to_string(),
        array_len,
    })
}

/// A format's fields from `field;field;...` (empty pieces skipped, so a
/// trailing ';' is fine); its size is left 0, for [`Sizes`] to fill in.
pub(crate) fn parse_fields(name: &str, fields: &str) -> Result<Format, FormatError> {
    if name.is_empty() {
        return Err(FormatError::new(name, "the format's name is empty"));
    }
    if BasicType::from_name(name).is_some() {
        return Err(FormatError::new(
            name,
            "a format cannot be named as a basic type",
        ));
    }
    if name.contains([':', ';', '[', ']', ' ']) {
        return Err(FormatError::new(
            name,
            "a format name cannot contain ':', ';', '[', ']' or a space",
        ));
    }
    let mut defs = Vec::new();
    for piece in fields.split(';').filter(|p| !p.is_empty()) {
        defs.push(parse_field(piece).map_err(|reason| FormatError::new(name, reason))?);
    }
    if defs.is_empty() {
        return Err(FormatError::new(name, "the format has no fields"));
    }
    Ok(Format {
        name: name.to_string(),
        fields: defs,
        size: 0,
    })
}

/// An 'F' message's text, `name:field;field;...`.
pub(crate) fn parse_format_text(text: &str) -> Result<Format, FormatError> {
    let Some((name, fields)) = text.split_once(':') else {
        return Err(FormatError::new(
            text,
            "the format has no ':' after its name",
        ));
    };
    parse_fields(name, fields)
}

/// Sizes and nesting depths of formats, resolved once each.
#[derive(Debug, Default, Clone)]
pub(crate) struct Sizes {
    /// Resolved formats: (size in bytes, nesting depth).
    done: HashMap<String, (usize, usize)>,
}

impl Sizes {
    /// The size of the format `name` in `formats`, resolving the formats it
    /// nests. A cycle, an undefined type, a zero-size field, a size over
    /// [`MAX_FORMAT_SIZE`] or nesting over [`MAX_NESTING`] is an error naming
    /// the format whose field is at fault.
    pub(crate) fn resolve(
        &mut self,
        formats: &BTreeMap<String, Format>,
        name: &str,
    ) -> Result<usize, FormatError> {
        let mut visiting = Vec::new();
        self.resolve_inner(formats, name, &mut visiting)
            .map(|(size, _)| size)
    }

    /// The size of `name` if it has been resolved.
    pub(crate) fn size_of(&self, name: &str) -> Option<usize> {
        self.done.get(name).map(|&(size, _)| size)
    }

    fn resolve_inner(
        &mut self,
        formats: &BTreeMap<String, Format>,
        name: &str,
        visiting: &mut Vec<String>,
    ) -> Result<(usize, usize), FormatError> {
        if let Some(&done) = self.done.get(name) {
            return Ok(done);
        }
        let Some(format) = formats.get(name) else {
            // Callers only resolve names they found in `formats`, or the
            // type of a field, which is checked before recursing.
            return Err(FormatError::new(name, "is not defined"));
        };
        visiting.push(name.to_string());
        let mut size = 0usize;
        let mut height = 1usize;
        for field in &format.fields {
            let (elem, elem_height) = if let Some(t) = BasicType::from_name(&field.type_name) {
                (t.size(), 0)
            } else if visiting.contains(&field.type_name) {
                return Err(FormatError::new(
                    name,
                    format!(
                        "field '{}' of type '{}' makes '{}' contain itself (formats cannot be circular)",
                        clip(&field.name),
                        clip(&field.type_name),
                        clip(&field.type_name)
                    ),
                ));
            } else if !formats.contains_key(&field.type_name) {
                return Err(FormatError::new(
                    name,
                    format!("field type '{}' is not defined", clip(&field.type_name)),
                ));
            } else if visiting.len() >= MAX_NESTING {
                return Err(FormatError::new(
                    name,
                    format!(
                        "field '{}' of type '{}' nests formats more than {MAX_NESTING} deep",
                        clip(&field.name),
                        clip(&field.type_name)
                    ),
                ));
            } else {
                self.resolve_inner(formats, &field.type_name, visiting)?
            };
            // Memoised formats are not re-walked, so their depth is
            // checked here too, not only by the length of `visiting`.
            if elem_height >= MAX_NESTING {
                return Err(FormatError::new(
                    name,
                    format!(
                        "field '{}' of type '{}' nests formats more than {MAX_NESTING} deep",
                        clip(&field.name),
                        clip(&field.type_name)
                    ),
                ));
            }
            let count = field.array_len.unwrap_or(1);
            let field_size = elem.checked_mul(count).filter(|s| *s <= MAX_FORMAT_SIZE);
            let Some(field_size) = field_size else {
                return Err(FormatError::new(
                    name,
                    format!(
                        "field '{}' ({} x {elem} bytes) is over {MAX_FORMAT_SIZE} bytes",
                        clip(&field.name),
                        count
                    ),
                ));
            };
            if field_size == 0 {
                return Err(FormatError::new(
                    name,
                    format!("field '{}' has size 0", clip(&field.name)),
                ));
            }
            size = match size.checked_add(field_size) {
                Some(s) if s <= MAX_FORMAT_SIZE => s,
                _ => {
                    return Err(FormatError::new(
                        name,
                        format!(
                            "the format's size is over {MAX_FORMAT_SIZE} bytes at field '{}'",
                            clip(&field.name)
                        ),
                    ));
                }
            };
            height = height.max(elem_height + 1);
        }
        visiting.pop();
        self.done.insert(name.to_string(), (size, height));
        Ok((size, height))
    }
}

/// One flattened scalar field of a topic's row.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FlatField {
    /// Its name: a range of [`Layout::names`] (which the layout budget
    /// keeps under 4 GiB).
    pub name_start: u32,
    pub name_end: u32,
    /// Its byte offset in the row (under [`MAX_FORMAT_SIZE`]).
    pub offset: u16,
    pub ty: BasicType,
}

/// The flattened layout of a subscribed format: every non-padding scalar
/// field, named as pyulog names them, with its offset.
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    /// All the fields' names, one after another, so that a field costs one
    /// [`FlatField`] and its name's bytes, not a String each.
    pub names: String,
    pub fields: Vec<FlatField>,
    /// The bytes kept of each sample: the format's size less its trailing
    /// top-level padding, which the logger may leave out (as pyulog, which
    /// drops those fields from its layout).
    pub row_size: usize,
    /// The format's full size; no data message may be longer.
    pub full_size: usize,
    /// The offset of the `uint64_t timestamp` field.
    pub timestamp_offset: usize,
}

impl Layout {
    /// The bytes this layout holds, for [`crate::Log::stored_bytes`].
    pub(crate) fn stored_bytes(&self) -> usize {
        std::mem::size_of::<Layout>()
            + self.names.capacity()
            + self.fields.capacity() * std::mem::size_of::<FlatField>()
    }

    /// The name of field `f`.
    pub(crate) fn name(&self, f: &FlatField) -> &str {
        self.names
            .get(f.name_start as usize..f.name_end as usize)
            .unwrap_or("")
    }
}

/// The memory one more flattened field costs, with its name.
fn field_cost(name_len: usize) -> usize {
    std::mem::size_of::<FlatField>().saturating_add(name_len)
}

/// The layout of `name`, whose sizes `sizes` has resolved. `budget` is the
/// memory it may take; it is reduced by what the layout takes, and a
/// layout that does not fit is an error, so that a few bytes of formats
/// cannot make the reader build gigabytes of field names.
pub(crate) fn flatten(
    formats: &BTreeMap<String, Format>,
    sizes: &mut Sizes,
    name: &str,
    budget: &mut usize,
) -> Result<Layout, FormatError> {
    let full_size = sizes.resolve(formats, name)?;
    let Some(format) = formats.get(name) else {
        return Err(FormatError::new(name, "is not defined"));
    };
    let mut layout = Layout {
        names: String::new(),
        fields: Vec::new(),
        row_size: full_size,
        full_size,
        timestamp_offset: 0,
    };
    let mut timestamp = None;
    let mut offset = 0usize;
    let mut prefix = String::new();
    for field in &format.fields {
        if field.name == "timestamp" && field.type_name == "uint64_t" && field.array_len.is_none() {
            timestamp = Some(offset);
        }
        offset = flatten_field(
            formats,
            sizes,
            name,
            field,
            offset,
            &mut prefix,
            &mut layout,
            budget,
        )?;
    }
    // Trailing top-level padding is not kept: the logger may omit it.
    for field in format.fields.iter().rev() {
        if !field.name.starts_with(PADDING_PREFIX) {
            break;
        }
        let size = field_size(formats, sizes, field)?;
        layout.row_size = layout.row_size.saturating_sub(size);
    }
    let Some(timestamp) = timestamp else {
        return Err(FormatError::new(
            name,
            "a subscribed format needs a 'uint64_t timestamp' field, and this one has none",
        ));
    };
    layout.timestamp_offset = timestamp;
    layout.names.shrink_to_fit();
    layout.fields.shrink_to_fit();
    Ok(layout)
}

/// The size of one field (array included), its type already resolved.
fn field_size(
    formats: &BTreeMap<String, Format>,
    sizes: &mut Sizes,
    field: &FieldDef,
) -> Result<usize, FormatError> {
    let elem = match BasicType::from_name(&field.type_name) {
        Some(t) => t.size(),
        None => sizes.resolve(formats, &field.type_name)?,
    };
    // Resolution already bounded every field's size; saturating keeps this
    // panic-free whatever it is handed.
    Ok(elem.saturating_mul(field.array_len.unwrap_or(1)))
}

/// Takes `cost` from `budget`, or refuses the layout of `top`.
fn charge(budget: &mut usize, cost: usize, top: &str) -> Result<(), FormatError> {
    if cost > *budget {
        return Err(FormatError::new(
            top,
            "its flattened fields are over the memory this file allows for layouts",
        ));
    }
    *budget -= cost;
    Ok(())
}

/// Flattens one field at `offset` under `prefix` into `layout`; returns the
/// offset after it. Every field visited is charged to `budget`, padding
/// included, so that the work is bounded as well as what is kept.
#[allow(clippy::too_many_arguments)]
fn flatten_field(
    formats: &BTreeMap<String, Format>,
    sizes: &mut Sizes,
    top: &str,
    field: &FieldDef,
    offset: usize,
    prefix: &mut String,
    layout: &mut Layout,
    budget: &mut usize,
) -> Result<usize, FormatError> {
    let size = field_size(formats, sizes, field)?;
    let end = offset.saturating_add(size);
    if field.name.starts_with(PADDING_PREFIX) {
        // Padding keeps nothing, but visiting it is work: charged as a
        // field without a name, or a nested format's padding, visited once
        // per element, would cost nothing however often it is visited.
        charge(budget, field_cost(0), top)?;
        return Ok(end);
    }
    let basic = BasicType::from_name(&field.type_name);
    let count = field.array_len.unwrap_or(1);
    let elem_size = size.checked_div(count).unwrap_or(0);
    let base_len = prefix.len();
    let mut at = offset;
    for i in 0..count {
        // Every element is charged, nested ones too, before its name is
        // built: the budget bounds the work as well as what is kept.
        let cost = field_cost(base_len.saturating_add(field.name.len()).saturating_add(8));
        if let Err(e) = charge(budget, cost, top) {
            prefix.truncate(base_len);
            return Err(e);
        }
        prefix.truncate(base_len);
        prefix.push_str(&field.name);
        if field.array_len.is_some() {
            prefix.push('[');
            prefix.push_str(&i.to_string());
            prefix.push(']');
        }
        match basic {
            Some(ty) => {
                let name_start = layout.names.len();
                layout.names.push_str(prefix);
                let field = (
                    u32::try_from(name_start),
                    u32::try_from(layout.names.len()),
                    u16::try_from(at),
                );
                let (Ok(name_start), Ok(name_end), Ok(offset)) = field else {
                    prefix.truncate(base_len);
                    return Err(FormatError::new(
                        top,
                        "its flattened fields are over what a layout can address",
                    ));
                };
                layout.fields.push(FlatField {
                    name_start,
                    name_end,
                    offset,
                    ty,
                });
            }
            None => {
                prefix.push('.');
                let Some(nested) = formats.get(&field.type_name) else {
                    prefix.truncate(base_len);
                    return Err(FormatError::new(
                        top,
                        format!("field type '{}' is not defined", clip(&field.type_name)),
                    ));
                };
                let mut inner = at;
                for f in &nested.fields {
                    inner = flatten_field(formats, sizes, top, f, inner, prefix, layout, budget)?;
                }
            }
        }
        at = at.saturating_add(elem_size);
    }
    prefix.truncate(base_len);
    Ok(end)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn formats(texts: &[&str]) -> BTreeMap<String, Format> {
        texts
            .iter()
            .map(|t| {
                let f = parse_format_text(t).unwrap();
                (f.name.clone(), f)
            })
            .collect()
    }

    #[test]
    fn array_types_split_and_bound() {
        assert_eq!(split_array("float"), Ok(("float", None)));
        assert_eq!(split_array("float[3]"), Ok(("float", Some(3))));
        assert_eq!(split_array("float[0065535]"), Ok(("float", Some(65_535))));
        assert!(split_array("float[65536]").is_err());
        assert!(split_array("float[18446744073709551616]").is_err());
        assert!(split_array("float[3").is_err());
        assert!(split_array("float[-1]").is_err());
        assert!(split_array("float[3]x").is_err());
    }

    #[test]
    fn fields_parse_with_a_trailing_semicolon() {
        let f = parse_format_text("a:uint64_t timestamp;float[3] xyz;").unwrap();
        assert_eq!(f.name, "a");
        assert_eq!(f.fields.len(), 2);
        assert_eq!(f.fields[1].type_name, "float");
        assert_eq!(f.fields[1].array_len, Some(3));
        assert!(parse_format_text("a:float  x").is_err(), "two spaces");
        assert!(parse_field("float").is_err());
        assert!(parse_field("[3] x").is_err());
    }

    #[test]
    fn sizes_resolve_through_nesting_in_any_order() {
        let f = formats(&[
            "outer:uint64_t timestamp;inner[2] i;uint8_t[2] _padding0",
            "inner:float x;int8_t y",
        ]);
        let mut sizes = Sizes::default();
        assert_eq!(sizes.resolve(&f, "outer"), Ok(8 + 2 * 5 + 2));
        assert_eq!(sizes.size_of("inner"), Some(5));
    }

    #[test]
    fn flattened_names_offsets_and_row_size() {
        let f = formats(&[
            "outer:uint64_t timestamp;inner[2] i;bool b;uint8_t[3] _padding0",
            "inner:float x;uint8_t[1] _padding0;int16_t[2] y",
        ]);
        let mut sizes = Sizes::default();
        let mut budget = usize::MAX;
        let l = flatten(&f, &mut sizes, "outer", &mut budget).unwrap();
        let names: Vec<(&str, u16)> = l.fields.iter().map(|x| (l.name(x), x.offset)).collect();
        assert_eq!(
            names,
            [
                ("timestamp", 0),
                ("i[0].x", 8),
                ("i[0].y[0]", 13),
                ("i[0].y[1]", 15),
                ("i[1].x", 17),
                ("i[1].y[0]", 22),
                ("i[1].y[1]", 24),
                ("b", 26)
            ]
        );
        assert_eq!(l.full_size, 30);
        assert_eq!(l.row_size, 27, "trailing top-level padding is not kept");
        assert_eq!(l.timestamp_offset, 0);
    }

    #[test]
    fn the_budget_refuses_a_layout_too_large() {
        let f = formats(&["big:uint64_t timestamp;uint8_t[60000] v"]);
        let mut sizes = Sizes::default();
        let mut budget = 1000;
        let e = flatten(&f, &mut sizes, "big", &mut budget).unwrap_err();
        assert!(e.reason.contains("memory"), "{e:?}");
    }

    #[test]
    fn padding_is_charged_to_the_budget() {
        // Padding keeps nothing, but each visit of a padding field is work:
        // 10 elements of 100 padding fields are 1 000 visits.
        let mut pad = String::from("pad:");
        for _ in 0..100 {
            pad.push_str("char _padding;");
        }
        let f = formats(&[&pad, "top:uint64_t timestamp;pad[10] p"]);
        let mut sizes = Sizes::default();
        let mut budget = usize::MAX;
        let l = flatten(&f, &mut sizes, "top", &mut budget).unwrap();
        assert_eq!(l.fields.len(), 1, "only the timestamp is kept");
        let spent = usize::MAX - budget;
        assert!(
            spent >= 1_000 * std::mem::size_of::<FlatField>(),
            "{spent} bytes charged for 1 000 padding fields"
        );
    }

    #[test]
    fn values_convert_both_ways() {
        let mut out = Vec::new();
        BasicType::I16.encode_f64(-7.9, &mut out);
        assert_eq!(BasicType::I16.decode_f64(&out), -7.0);
        out.clear();
        BasicType::U8.encode_f64(300.0, &mut out);
        assert_eq!(out, [255], "saturating");
        assert_eq!(BasicType::Bool.decode_f64(&[5]), 1.0);
        assert_eq!(
            BasicType::F32.decode_f64(&0.1f32.to_le_bytes()),
            f64::from(0.1f32)
        );
        // Short input decodes as if zero-filled, never out of range.
        assert_eq!(BasicType::U64.decode_f64(&[1]), 1.0);
    }
}
