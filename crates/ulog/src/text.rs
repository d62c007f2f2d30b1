//! Text from a log's bytes, and text about it for messages.

use std::borrow::Cow;

/// `bytes` as UTF-8 with invalid sequences dropped: what pyulog's default
/// (`errors='ignore'`) makes of them, so that names and messages compare
/// with its output.
pub(crate) fn decode(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len());
    let mut rest = bytes;
    loop {
        match std::str::from_utf8(rest) {
            Ok(s) => {
                out.push_str(s);
                return out;
            }
            Err(e) => {
                let valid = e.valid_up_to();
                // The prefix up to `valid` is valid UTF-8 by the error's word.
                if let Some(s) = rest.get(..valid).and_then(|v| std::str::from_utf8(v).ok()) {
                    out.push_str(s);
                }
                // `error_len` is None for a sequence cut by the end: drop it.
                let skip = valid.saturating_add(e.error_len().unwrap_or(rest.len()));
                rest = rest.get(skip..).unwrap_or(&[]);
            }
        }
    }
}

/// The longest a name is quoted in an error or a corruption note: names
/// come from the file, and a 60 kB one should not make a 60 kB message.
const CLIP_CHARS: usize = 80;

/// `s`, cut to [`CLIP_CHARS`] characters with "…" where it was longer.
pub(crate) fn clip(s: &str) -> Cow<'_, str> {
    match s.char_indices().nth(CLIP_CHARS) {
        None => Cow::Borrowed(s),
        Some((at, _)) => Cow::Owned(format!("{}…", s.get(..at).unwrap_or(""))),
    }
}

/// A message type byte for messages: its letter where printable.
pub(crate) fn type_name(t: u8) -> String {
    if t.is_ascii_graphic() {
        format!("'{}'", char::from(t))
    } else {
        format!("0x{t:02x}")
    }
}

/// `s` cut to at most `max` bytes, at a character boundary.
pub(crate) fn truncate_at_char(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while end > 0 && !s.is_char_boundary(end) {
        end -= 1;
    }
    s.get(..end).unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_utf8_is_dropped_like_pyulog_ignore() {
        assert_eq!(decode(b"ab\xffcd"), "abcd");
        assert_eq!(decode(b"\xe2\x82"), "");
        assert_eq!(decode("é€".as_bytes()), "é€");
        assert_eq!(decode(b"x\xe2\x82\xacy\xc3"), "x€y");
    }

    #[test]
    fn clip_cuts_long_names() {
        assert_eq!(clip("short"), "short");
        let long = "x".repeat(200);
        assert_eq!(clip(&long).chars().count(), CLIP_CHARS + 1);
    }

    #[test]
    fn truncation_respects_char_boundaries() {
        assert_eq!(truncate_at_char("aé", 2), "a");
        assert_eq!(truncate_at_char("abc", 5), "abc");
    }
}
