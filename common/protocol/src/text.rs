//! Text from the wire made safe: names checked, log text escaped and bounded.

use crate::limits;

/// A worker name: 1 to 64 bytes of `[A-Za-z0-9._-]`, so it is safe in a key expression and a log.
pub fn valid_worker_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= limits::MAX_NAME_BYTES
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
}

/// Text from the wire made safe for a log line: at most `max_chars` characters, control and
/// non-ASCII characters escaped, and the original length named when it was cut.
pub fn printable(text: &str, max_chars: usize) -> String {
    let mut out: String = text.chars().take(max_chars).flat_map(char::escape_default).collect();
    if text.chars().nth(max_chars).is_some() {
        out.push_str(&format!("... ({} bytes)", text.len()));
    }
    out
}

/// A failure reason cut to [`limits::MAX_REASON_BYTES`] at a character boundary.
pub fn bounded_reason(mut reason: String) -> String {
    if reason.len() > limits::MAX_REASON_BYTES {
        let mut end = limits::MAX_REASON_BYTES;
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        reason.truncate(end);
    }
    reason
}
