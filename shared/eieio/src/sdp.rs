//! SDP over UDP and the one SCP request the live link needs (IP tag set).
//!
//! A UDP datagram to/from SCAMP (port 17893) is 2 zero padding bytes, the 8-byte
//! SDP header `flags, tag, dest_port<<5|dest_cpu, src_port<<5|src_cpu, dest_y,
//! dest_x, src_y, src_x`, then the SDP payload. An SCP request's payload is
//! `cmd:u16, seq:u16, arg1..arg3:u32` + data; a response's is `result:u16, seq:u16` + data.
use crate::error::{rd_u16, rd_u32, rd_u8, ParseError};
use std::net::Ipv4Addr;

pub const FLAG_REPLY_NOT_EXPECTED: u8 = 0x07;
pub const FLAG_REPLY_EXPECTED: u8 = 0x87;
/// SCP command "IP tag" and its "set" sub-command (in arg1 bits 16..).
pub const CMD_IPTAG: u16 = 26;
pub const IPTAG_SET: u32 = 1;
/// SCP result "OK".
pub const RC_OK: u16 = 0x80;
/// Size of SCAMP's reply to an IP tag set, padding included (what
/// LiveEventConnection recognises as the OK).
pub const SCP_OK_SIZE: usize = 18;
/// SDP port of the EIEIO injector cores.
pub const INJECT_SDP_PORT: u8 = 1;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SdpHeader {
    pub flags: u8,
    pub tag: u8,
    pub dest_port: u8,
    pub dest_cpu: u8,
    pub src_port: u8,
    pub src_cpu: u8,
    pub dest_x: u8,
    pub dest_y: u8,
    pub src_x: u8,
    pub src_y: u8,
}

impl SdpHeader {
    pub const SIZE: usize = 8;

    /// The header the host uses to inject EIEIO into core (x, y, p): reply not
    /// expected, tag 0, port 1, source all zeros.
    pub fn injection(x: u8, y: u8, p: u8) -> SdpHeader {
        SdpHeader {
            flags: FLAG_REPLY_NOT_EXPECTED,
            dest_port: INJECT_SDP_PORT,
            dest_cpu: p,
            dest_x: x,
            dest_y: y,
            ..Default::default()
        }
    }

    pub fn parse(b: &[u8], off: usize) -> Result<SdpHeader, ParseError> {
        let flags = rd_u8(b, off, "sdp.flags")?;
        let tag = rd_u8(b, off + 1, "sdp.tag")?;
        let pc_d = rd_u8(b, off + 2, "sdp.dest_port_cpu")?;
        let pc_s = rd_u8(b, off + 3, "sdp.src_port_cpu")?;
        Ok(SdpHeader {
            flags,
            tag,
            dest_port: pc_d >> 5,
            dest_cpu: pc_d & 0x1F,
            src_port: pc_s >> 5,
            src_cpu: pc_s & 0x1F,
            dest_y: rd_u8(b, off + 4, "sdp.dest_y")?,
            dest_x: rd_u8(b, off + 5, "sdp.dest_x")?,
            src_y: rd_u8(b, off + 6, "sdp.src_y")?,
            src_x: rd_u8(b, off + 7, "sdp.src_x")?,
        })
    }

    pub fn to_bytes(&self) -> [u8; 8] {
        [
            self.flags,
            self.tag,
            (self.dest_port & 7) << 5 | (self.dest_cpu & 0x1F),
            (self.src_port & 7) << 5 | (self.src_cpu & 0x1F),
            self.dest_y,
            self.dest_x,
            self.src_y,
            self.src_x,
        ]
    }
}

/// A UDP datagram carrying SDP (with the 2 padding bytes); payload borrowed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SdpDatagram<'a> {
    pub header: SdpHeader,
    pub payload: &'a [u8],
}

impl<'a> SdpDatagram<'a> {
    pub fn parse(b: &'a [u8]) -> Result<SdpDatagram<'a>, ParseError> {
        let pad = rd_u16(b, 0, "sdp.padding")?;
        if pad != 0 {
            return Err(ParseError::BadValue {
                field: "sdp.padding",
                offset: 0,
                value: pad as u64,
                expected: "two zero bytes",
            });
        }
        let header = SdpHeader::parse(b, 2)?;
        Ok(SdpDatagram {
            header,
            payload: &b[10..],
        })
    }

    pub fn encode(header: &SdpHeader, payload: &[u8]) -> Vec<u8> {
        let mut v = Vec::with_capacity(10 + payload.len());
        v.extend_from_slice(&[0, 0]);
        v.extend_from_slice(&header.to_bytes());
        v.extend_from_slice(payload);
        v
    }
}

/// An SCP request inside an SDP datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScpRequest<'a> {
    pub sdp: SdpHeader,
    pub command: u16,
    pub sequence: u16,
    pub args: [u32; 3],
    pub data: &'a [u8],
}

impl<'a> ScpRequest<'a> {
    /// Parse from a whole UDP datagram (padding included).
    pub fn parse(b: &'a [u8]) -> Result<ScpRequest<'a>, ParseError> {
        let d = SdpDatagram::parse(b)?;
        let command = rd_u16(b, 10, "scp.command")?;
        let sequence = rd_u16(b, 12, "scp.sequence")?;
        let args = [
            rd_u32(b, 14, "scp.arg1")?,
            rd_u32(b, 18, "scp.arg2")?,
            rd_u32(b, 22, "scp.arg3")?,
        ];
        Ok(ScpRequest {
            sdp: d.header,
            command,
            sequence,
            args,
            data: &b[26..],
        })
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut p = Vec::with_capacity(16 + self.data.len());
        p.extend_from_slice(&self.command.to_le_bytes());
        p.extend_from_slice(&self.sequence.to_le_bytes());
        for a in self.args {
            p.extend_from_slice(&a.to_le_bytes());
        }
        p.extend_from_slice(self.data);
        SdpDatagram::encode(&self.sdp, &p)
    }

    /// The reply SCAMP sends: SDP addresses swapped, flags "reply not expected",
    /// result, the request's sequence, and one argument word (18 bytes in all).
    pub fn reply(&self, result: u16, arg1: u32) -> Vec<u8> {
        let s = &self.sdp;
        let h = SdpHeader {
            flags: FLAG_REPLY_NOT_EXPECTED,
            tag: s.tag,
            dest_port: s.src_port,
            dest_cpu: s.src_cpu,
            src_port: s.dest_port,
            src_cpu: s.dest_cpu,
            dest_x: s.src_x,
            dest_y: s.src_y,
            src_x: s.dest_x,
            src_y: s.dest_y,
        };
        let mut p = Vec::with_capacity(8);
        p.extend_from_slice(&result.to_le_bytes());
        p.extend_from_slice(&self.sequence.to_le_bytes());
        p.extend_from_slice(&arg1.to_le_bytes());
        SdpDatagram::encode(&h, &p)
    }
}

/// SCP response (whole UDP datagram).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScpResponse<'a> {
    pub sdp: SdpHeader,
    pub result: u16,
    pub sequence: u16,
    pub data: &'a [u8],
}

impl<'a> ScpResponse<'a> {
    pub fn parse(b: &'a [u8]) -> Result<ScpResponse<'a>, ParseError> {
        let d = SdpDatagram::parse(b)?;
        Ok(ScpResponse {
            sdp: d.header,
            result: rd_u16(b, 10, "scp.result")?,
            sequence: rd_u16(b, 12, "scp.sequence")?,
            data: &b[14..],
        })
    }
    pub fn is_ok(&self) -> bool {
        self.result == RC_OK
    }
}

/// What LiveEventConnection takes as the IP-tag OK: 18 bytes, SDP flags 0x07,
/// destination port/cpu byte 0xFF (the reply goes back to port 7 cpu 31).
pub fn looks_like_scp_ok(b: &[u8]) -> bool {
    b.len() == SCP_OK_SIZE && b[2] == FLAG_REPLY_NOT_EXPECTED && b[4] == 0xFF
}

/// "Point IP tag `tag` of Ethernet chip (x, y) at host:port", as spinnman's IPTagSet.
/// With `use_sender` the board ignores host/port and uses the request's sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IpTagSet {
    pub x: u8,
    pub y: u8,
    pub host: Ipv4Addr,
    pub port: u16,
    pub tag: u8,
    pub strip: bool,
    pub use_sender: bool,
    pub sequence: u16,
}

impl IpTagSet {
    /// The request LiveEventConnection sends to re-point a live-output tag at itself.
    pub fn to_sender(x: u8, y: u8, tag: u8) -> IpTagSet {
        IpTagSet {
            x,
            y,
            host: Ipv4Addr::UNSPECIFIED,
            port: 0,
            tag,
            strip: true,
            use_sender: true,
            sequence: 0,
        }
    }

    pub fn request(&self) -> ScpRequest<'static> {
        let o = self.host.octets();
        ScpRequest {
            // Source filled as spinnman's `update_for_send(x, y)`: tag 0xFF, port 7, cpu 31.
            sdp: SdpHeader {
                flags: FLAG_REPLY_EXPECTED,
                tag: 0xFF,
                dest_port: 0,
                dest_cpu: 0,
                src_port: 7,
                src_cpu: 31,
                dest_x: self.x,
                dest_y: self.y,
                src_x: self.x,
                src_y: self.y,
            },
            command: CMD_IPTAG,
            sequence: self.sequence,
            args: [
                (self.strip as u32) << 28
                    | (self.use_sender as u32) << 30
                    | IPTAG_SET << 16
                    | self.tag as u32,
                self.port as u32,
                u32::from_le_bytes(o),
            ],
            data: &[],
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        self.request().encode()
    }

    /// Interpret an SCP request as an IP tag set; other commands are a `BadValue`.
    pub fn from_request(r: &ScpRequest<'_>) -> Result<IpTagSet, ParseError> {
        if r.command != CMD_IPTAG {
            return Err(ParseError::BadValue {
                field: "scp.command",
                offset: 10,
                value: r.command as u64,
                expected: "26 (CMD_IPTAG)",
            });
        }
        let a1 = r.args[0];
        if (a1 >> 16) & 0xF != IPTAG_SET {
            return Err(ParseError::BadValue {
                field: "scp.arg1.subcommand",
                offset: 16,
                value: ((a1 >> 16) & 0xF) as u64,
                expected: "1 (set)",
            });
        }
        let port = u16::try_from(r.args[1]).map_err(|_| ParseError::BadValue {
            field: "scp.arg2.port",
            offset: 18,
            value: r.args[1] as u64,
            expected: "a UDP port (< 65536)",
        })?;
        Ok(IpTagSet {
            x: r.sdp.dest_x,
            y: r.sdp.dest_y,
            host: Ipv4Addr::from(r.args[2].to_le_bytes()),
            port,
            tag: (a1 & 0xFF) as u8,
            strip: a1 & (1 << 28) != 0,
            use_sender: a1 & (1 << 30) != 0,
            sequence: r.sequence,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn injection_frame() {
        let v = SdpDatagram::encode(&SdpHeader::injection(0, 0, 3), &[1, 2]);
        assert_eq!(v, [0, 0, 0x07, 0, 0x23, 0, 0, 0, 0, 0, 1, 2]);
        let d = SdpDatagram::parse(&v).unwrap();
        assert_eq!(d.header.dest_cpu, 3);
        assert_eq!(d.header.dest_port, 1);
        assert_eq!(d.payload, &[1, 2]);
    }

    #[test]
    fn iptag_set_and_ok() {
        let t = IpTagSet::to_sender(0, 0, 1);
        let v = t.encode();
        assert_eq!(v.len(), 26);
        assert_eq!(&v[..6], &[0, 0, 0x87, 0xFF, 0x00, 0xFF]);
        let r = ScpRequest::parse(&v).unwrap();
        assert_eq!(IpTagSet::from_request(&r).unwrap(), t);
        let ok = r.reply(RC_OK, 1);
        assert!(looks_like_scp_ok(&ok));
        assert!(ScpResponse::parse(&ok).unwrap().is_ok());
    }

    #[test]
    fn bad_sdp() {
        assert_eq!(SdpDatagram::parse(&[0, 1, 0]).unwrap_err().offset(), 0);
        assert!(matches!(
            SdpDatagram::parse(&[0, 0, 7, 0]),
            Err(ParseError::Truncated { .. })
        ));
        let short = &IpTagSet::to_sender(0, 0, 1).encode()[..20];
        assert_eq!(ScpRequest::parse(short).unwrap_err().offset(), 18);
    }
}
