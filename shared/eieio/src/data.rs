//! EIEIO data messages.
//!
//! Header: one little-endian 16-bit word; low byte = element count, high byte =
//! flags `P F D T type(2) tag(2)` from bit 7 down:
//! P = a 16-bit key prefix follows, F = prefix applies to the upper half-word
//! (else OR-ed into the lower), D = a payload prefix ("payload base") follows
//! (16 bits for 16-bit types, 32 bits for 32-bit types), T = payloads are
//! timestamps. `P = 0, F = 1` is not a data header: it marks a command.
//! Then `count` elements: key (2 or 4 bytes) and, for the payload types, a payload
//! of the same width.
use crate::error::{rd_u16, rd_u32, rd_u8, EncodeError, ParseError};
use serde::{Deserialize, Serialize};

/// Element layout of a data message (encoded value, as in the header's type field).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum EieioType {
    #[serde(rename = "KEY_16_BIT")]
    Key16 = 0,
    #[serde(rename = "KEY_PAYLOAD_16_BIT")]
    KeyPayload16 = 1,
    #[serde(rename = "KEY_32_BIT")]
    Key32 = 2,
    #[serde(rename = "KEY_PAYLOAD_32_BIT")]
    KeyPayload32 = 3,
}

impl EieioType {
    pub fn from_code(c: u8) -> EieioType {
        match c & 3 {
            0 => EieioType::Key16,
            1 => EieioType::KeyPayload16,
            2 => EieioType::Key32,
            _ => EieioType::KeyPayload32,
        }
    }
    /// Bytes per key (and per payload, for payload types).
    pub fn key_bytes(self) -> usize {
        match self {
            EieioType::Key16 | EieioType::KeyPayload16 => 2,
            EieioType::Key32 | EieioType::KeyPayload32 => 4,
        }
    }
    pub fn has_payload(self) -> bool {
        matches!(self, EieioType::KeyPayload16 | EieioType::KeyPayload32)
    }
    pub fn element_bytes(self) -> usize {
        self.key_bytes() * if self.has_payload() { 2 } else { 1 }
    }
    pub fn max_value(self) -> u32 {
        if self.key_bytes() == 2 {
            0xFFFF
        } else {
            u32::MAX
        }
    }
}

/// Where a key prefix goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum PrefixType {
    /// OR-ed into the key as it is.
    LowerHalfWord = 0,
    /// Shifted left 16 and OR-ed into the key.
    UpperHalfWord = 1,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct DataHeader {
    pub eieio_type: EieioType,
    /// 0..=3
    pub tag: u8,
    pub prefix: Option<u16>,
    pub prefix_type: PrefixType,
    /// Payload prefix: the payload of every element (OR-ed into element payloads).
    pub payload_base: Option<u32>,
    /// Payloads (or the payload base) are timestamps.
    pub is_time: bool,
    pub count: u8,
}

impl DataHeader {
    pub fn new(eieio_type: EieioType) -> DataHeader {
        DataHeader {
            eieio_type,
            tag: 0,
            prefix: None,
            prefix_type: PrefixType::LowerHalfWord,
            payload_base: None,
            is_time: false,
            count: 0,
        }
    }

    /// Header size in bytes (2, + 2 for a prefix, + key width for a payload base).
    pub fn size(&self) -> usize {
        2 + if self.prefix.is_some() { 2 } else { 0 }
            + if self.payload_base.is_some() {
                self.eieio_type.key_bytes()
            } else {
                0
            }
    }

    /// Parse the header at the start of `buf`; returns it and its size.
    pub fn parse(buf: &[u8]) -> Result<(DataHeader, usize), ParseError> {
        let count = rd_u8(buf, 0, "eieio.data.count")?;
        let flags = rd_u8(buf, 1, "eieio.data.flags")?;
        let p = flags & 0x80 != 0;
        let f = flags & 0x40 != 0;
        if !p && f {
            return Err(ParseError::BadValue {
                field: "eieio.data.flags",
                offset: 1,
                value: flags as u64,
                expected: "a data header (P=0, F=1 marks a command message)",
            });
        }
        let eieio_type = EieioType::from_code((flags >> 2) & 3);
        let mut h = DataHeader {
            eieio_type,
            tag: flags & 3,
            prefix: None,
            prefix_type: if f {
                PrefixType::UpperHalfWord
            } else {
                PrefixType::LowerHalfWord
            },
            payload_base: None,
            is_time: flags & 0x10 != 0,
            count,
        };
        let mut off = 2;
        if p {
            h.prefix = Some(rd_u16(buf, off, "eieio.data.prefix")?);
            off += 2;
        }
        if flags & 0x20 != 0 {
            h.payload_base = Some(if eieio_type.key_bytes() == 2 {
                rd_u16(buf, off, "eieio.data.payload_prefix")? as u32
            } else {
                rd_u32(buf, off, "eieio.data.payload_prefix")?
            });
            off += eieio_type.key_bytes();
        }
        Ok((h, off))
    }

    /// Append the header bytes to `out`. A payload base wider than a 16-bit type allows is an error.
    pub fn write(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        if self.tag > 3 {
            return Err(EncodeError {
                field: "tag",
                value: self.tag as u64,
                limit: "2 bits (0..=3)",
            });
        }
        let mut flags = (self.eieio_type as u8) << 2 | self.tag;
        if self.prefix.is_some() {
            flags |= 0x80 | (self.prefix_type as u8) << 6;
        }
        if self.payload_base.is_some() {
            flags |= 0x20;
        }
        if self.is_time {
            flags |= 0x10;
        }
        out.push(self.count);
        out.push(flags);
        if let Some(p) = self.prefix {
            out.extend_from_slice(&p.to_le_bytes());
        }
        if let Some(b) = self.payload_base {
            if self.eieio_type.key_bytes() == 2 {
                let b16 = u16::try_from(b).map_err(|_| EncodeError {
                    field: "payload_base",
                    value: b as u64,
                    limit: "16 bits for a 16-bit message type",
                })?;
                out.extend_from_slice(&b16.to_le_bytes());
            } else {
                out.extend_from_slice(&b.to_le_bytes());
            }
        }
        Ok(())
    }
}

/// One element as the receiver sees it: key with the prefix applied, payload
/// from the element OR-ed with the payload base (or the base alone).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Element {
    pub key: u32,
    pub payload: Option<u32>,
}

/// A parsed data message borrowing the datagram: elements are decoded lazily
/// from `elements` on iteration, nothing is copied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DataMessage<'a> {
    pub header: DataHeader,
    elements: &'a [u8],
}

impl<'a> DataMessage<'a> {
    /// Parse a whole datagram. The element area must be exactly `count` elements.
    pub fn parse(buf: &'a [u8]) -> Result<DataMessage<'a>, ParseError> {
        let (header, off) = DataHeader::parse(buf)?;
        let need = header.count as usize * header.eieio_type.element_bytes();
        let Some(elements) = buf.get(off..off + need) else {
            return Err(ParseError::Truncated {
                field: "eieio.data.elements",
                offset: off,
                need,
                len: buf.len(),
            });
        };
        if buf.len() > off + need {
            return Err(ParseError::Trailing {
                what: "the EIEIO data elements announced by count",
                offset: off + need,
                extra: buf.len() - off - need,
            });
        }
        Ok(DataMessage { header, elements })
    }

    pub fn len(&self) -> usize {
        self.header.count as usize
    }
    pub fn is_empty(&self) -> bool {
        self.header.count == 0
    }
    /// The raw element bytes (zero-copy).
    pub fn element_bytes(&self) -> &'a [u8] {
        self.elements
    }

    /// Raw (key, payload) of element `i` as on the wire, before prefix / base.
    pub fn raw(&self, i: usize) -> Option<(u32, Option<u32>)> {
        let t = self.header.eieio_type;
        let s = self
            .elements
            .get(i * t.element_bytes()..(i + 1) * t.element_bytes())?;
        let kb = t.key_bytes();
        let rd = |b: &[u8]| {
            if kb == 2 {
                u16::from_le_bytes([b[0], b[1]]) as u32
            } else {
                u32::from_le_bytes([b[0], b[1], b[2], b[3]])
            }
        };
        let key = rd(&s[..kb]);
        let payload = if t.has_payload() {
            Some(rd(&s[kb..2 * kb]))
        } else {
            None
        };
        Some((key, payload))
    }

    pub fn element(&self, i: usize) -> Option<Element> {
        let (mut key, mut payload) = self.raw(i)?;
        if let Some(p) = self.header.prefix {
            key |= match self.header.prefix_type {
                PrefixType::UpperHalfWord => (p as u32) << 16,
                PrefixType::LowerHalfWord => p as u32,
            };
        }
        if let Some(b) = self.header.payload_base {
            payload = Some(payload.map_or(b, |x| x | b));
        }
        Some(Element { key, payload })
    }

    pub fn iter(&self) -> impl Iterator<Item = Element> + 'a {
        let m = *self;
        (0..m.len()).filter_map(move |i| m.element(i))
    }
}

/// Builds a data message into a byte vector.
#[derive(Debug, Clone)]
pub struct DataBuilder {
    header: DataHeader,
    elements: Vec<u8>,
}

impl DataBuilder {
    pub fn new(header: DataHeader) -> DataBuilder {
        DataBuilder {
            header: DataHeader { count: 0, ..header },
            elements: Vec::new(),
        }
    }
    /// Plain keys, no prefix, no payload (what the host injects).
    pub fn keys(eieio_type: EieioType) -> DataBuilder {
        DataBuilder::new(DataHeader::new(eieio_type))
    }
    /// The live-packet-gatherer default: 32-bit keys, timestamp as payload prefix.
    pub fn timed_keys(time: u32) -> DataBuilder {
        DataBuilder::new(DataHeader {
            payload_base: Some(time),
            is_time: true,
            ..DataHeader::new(EieioType::Key32)
        })
    }
    pub fn header(&self) -> &DataHeader {
        &self.header
    }
    pub fn len(&self) -> usize {
        self.header.count as usize
    }
    pub fn is_empty(&self) -> bool {
        self.header.count == 0
    }
    /// Bytes the finished message will take.
    pub fn size(&self) -> usize {
        self.header.size() + self.elements.len()
    }
    pub fn is_full(&self) -> bool {
        self.header.count == u8::MAX
            || self.size() + self.header.eieio_type.element_bytes() > crate::UDP_MESSAGE_MAX_SIZE
    }

    fn put(&mut self, v: u32, field: &'static str) -> Result<(), EncodeError> {
        let t = self.header.eieio_type;
        if v > t.max_value() {
            return Err(EncodeError {
                field,
                value: v as u64,
                limit: "16 bits for a 16-bit message type",
            });
        }
        if t.key_bytes() == 2 {
            self.elements.extend_from_slice(&(v as u16).to_le_bytes());
        } else {
            self.elements.extend_from_slice(&v.to_le_bytes());
        }
        Ok(())
    }

    fn bump(&mut self) -> Result<(), EncodeError> {
        if self.header.count == u8::MAX {
            return Err(EncodeError {
                field: "count",
                value: 256,
                limit: "at most 255 elements per message",
            });
        }
        self.header.count += 1;
        Ok(())
    }

    pub fn add_key(&mut self, key: u32) -> Result<(), EncodeError> {
        if self.header.eieio_type.has_payload() {
            return Err(EncodeError {
                field: "payload",
                value: 0,
                limit: "this message type needs a payload per key",
            });
        }
        if self.header.count == u8::MAX {
            return self.bump();
        }
        self.put(key, "key")?;
        self.bump()
    }

    pub fn add_key_payload(&mut self, key: u32, payload: u32) -> Result<(), EncodeError> {
        if !self.header.eieio_type.has_payload() {
            return Err(EncodeError {
                field: "payload",
                value: payload as u64,
                limit: "this message type has no payloads",
            });
        }
        if self.header.count == u8::MAX {
            return self.bump();
        }
        let t = self.header.eieio_type;
        if key > t.max_value() {
            return Err(EncodeError {
                field: "key",
                value: key as u64,
                limit: "16 bits for a 16-bit message type",
            });
        }
        self.put(key, "key")?;
        if let Err(e) = self.put(payload, "payload") {
            self.elements.truncate(self.elements.len() - t.key_bytes());
            return Err(e);
        }
        self.bump()
    }

    pub fn finish(&self) -> Result<Vec<u8>, EncodeError> {
        let mut out = Vec::with_capacity(self.size());
        self.header.write(&mut out)?;
        out.extend_from_slice(&self.elements);
        Ok(out)
    }

    /// Start over with the same header settings (reuses the buffer).
    pub fn clear(&mut self) {
        self.header.count = 0;
        self.elements.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key32_two_keys_bytes() {
        let mut b = DataBuilder::keys(EieioType::Key32);
        b.add_key(0x70000).unwrap();
        b.add_key(0x70005).unwrap();
        let v = b.finish().unwrap();
        assert_eq!(v, [2, 0x08, 0x00, 0x00, 0x07, 0x00, 0x05, 0x00, 0x07, 0x00]);
        let m = DataMessage::parse(&v).unwrap();
        let keys: Vec<u32> = m.iter().map(|e| e.key).collect();
        assert_eq!(keys, [0x70000, 0x70005]);
    }

    #[test]
    fn timed_keys_lpg_default() {
        let mut b = DataBuilder::timed_keys(1234);
        b.add_key(0x800).unwrap();
        let v = b.finish().unwrap();
        // flags: D=1 T=1 type=2 → 0b0011_1000
        assert_eq!(&v[..2], &[1, 0x38]);
        assert_eq!(&v[2..6], &1234u32.to_le_bytes());
        let m = DataMessage::parse(&v).unwrap();
        assert_eq!(
            m.element(0),
            Some(Element {
                key: 0x800,
                payload: Some(1234)
            })
        );
        assert!(m.header.is_time);
    }

    #[test]
    fn prefix_upper_and_lower() {
        let mut h = DataHeader::new(EieioType::Key16);
        h.prefix = Some(7);
        h.prefix_type = PrefixType::UpperHalfWord;
        let mut b = DataBuilder::new(h);
        b.add_key(3).unwrap();
        let v = b.finish().unwrap();
        assert_eq!(v, [1, 0xC0, 7, 0, 3, 0]);
        assert_eq!(
            DataMessage::parse(&v).unwrap().element(0).unwrap().key,
            0x70003
        );
        let v2 = [1u8, 0x80, 0x10, 0, 3, 0];
        assert_eq!(
            DataMessage::parse(&v2).unwrap().element(0).unwrap().key,
            0x13
        );
    }

    #[test]
    fn errors_name_fields_and_offsets() {
        assert!(matches!(
            DataMessage::parse(&[]),
            Err(ParseError::Truncated { offset: 0, .. })
        ));
        assert!(matches!(
            DataMessage::parse(&[0, 0x40]),
            Err(ParseError::BadValue { offset: 1, .. })
        ));
        let e = DataMessage::parse(&[2, 0x08, 1, 0, 0, 0]).unwrap_err();
        assert_eq!(
            e,
            ParseError::Truncated {
                field: "eieio.data.elements",
                offset: 2,
                need: 8,
                len: 6
            }
        );
        let e = DataMessage::parse(&[0, 0x08, 1]).unwrap_err();
        assert!(
            matches!(
                e,
                ParseError::Trailing {
                    offset: 2,
                    extra: 1,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("offset 2"));
        let e = DataMessage::parse(&[0, 0xA4, 1, 0, 9]).unwrap_err(); // prefix + 16-bit payload base, cut short
        assert!(
            matches!(
                e,
                ParseError::Truncated {
                    field: "eieio.data.payload_prefix",
                    offset: 4,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn builder_limits() {
        let mut b = DataBuilder::keys(EieioType::Key16);
        assert!(b.add_key(0x10000).is_err());
        assert!(b.add_key_payload(1, 2).is_err());
        for i in 0..255 {
            b.add_key(i).unwrap();
        }
        assert!(b.add_key(1).is_err());
        assert_eq!(b.finish().unwrap().len(), 2 + 510);
    }
}
