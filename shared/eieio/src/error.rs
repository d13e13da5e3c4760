//! Typed parse errors: every rejection names the field and the byte offset in the
//! datagram, so a log line is enough to find the bad byte in a capture.
use std::fmt;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    /// The datagram ended before a field.
    #[error(
        "{field}: needs {need} byte(s) at offset {offset}, but the datagram has only {len} byte(s)"
    )]
    Truncated {
        field: &'static str,
        offset: usize,
        need: usize,
        len: usize,
    },
    /// A field holds a value the format does not allow.
    #[error("{field} at offset {offset}: value {value:#x} is invalid ({expected})")]
    BadValue {
        field: &'static str,
        offset: usize,
        value: u64,
        expected: &'static str,
    },
    /// Bytes left over after a complete message.
    #[error("{extra} unexpected trailing byte(s) at offset {offset} after {what}")]
    Trailing {
        what: &'static str,
        offset: usize,
        extra: usize,
    },
}

impl ParseError {
    /// Byte offset (in the parsed buffer) where the problem was found.
    pub fn offset(&self) -> usize {
        match self {
            ParseError::Truncated { offset, .. }
            | ParseError::BadValue { offset, .. }
            | ParseError::Trailing { offset, .. } => *offset,
        }
    }
    /// Shift the offset when a sub-message was parsed out of a larger buffer.
    pub fn shifted(self, by: usize) -> ParseError {
        match self {
            ParseError::Truncated {
                field,
                offset,
                need,
                len,
            } => ParseError::Truncated {
                field,
                offset: offset + by,
                need,
                len: len + by,
            },
            ParseError::BadValue {
                field,
                offset,
                value,
                expected,
            } => ParseError::BadValue {
                field,
                offset: offset + by,
                value,
                expected,
            },
            ParseError::Trailing {
                what,
                offset,
                extra,
            } => ParseError::Trailing {
                what,
                offset: offset + by,
                extra,
            },
        }
    }
}

/// A value the encoder cannot put on the wire.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct EncodeError {
    pub field: &'static str,
    pub value: u64,
    pub limit: &'static str,
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "cannot encode {} = {:#x}: {}",
            self.field, self.value, self.limit
        )
    }
}

/// Little-endian readers with bounds checks (no panics on short input).
pub(crate) fn rd_u8(b: &[u8], off: usize, field: &'static str) -> Result<u8, ParseError> {
    b.get(off).copied().ok_or(ParseError::Truncated {
        field,
        offset: off,
        need: 1,
        len: b.len(),
    })
}

pub(crate) fn rd_u16(b: &[u8], off: usize, field: &'static str) -> Result<u16, ParseError> {
    match b.get(off..off.saturating_add(2)) {
        Some(s) => Ok(u16::from_le_bytes([s[0], s[1]])),
        None => Err(ParseError::Truncated {
            field,
            offset: off,
            need: 2,
            len: b.len(),
        }),
    }
}

pub(crate) fn rd_u32(b: &[u8], off: usize, field: &'static str) -> Result<u32, ParseError> {
    match b.get(off..off.saturating_add(4)) {
        Some(s) => Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]])),
        None => Err(ParseError::Truncated {
            field,
            offset: off,
            need: 4,
            len: b.len(),
        }),
    }
}
