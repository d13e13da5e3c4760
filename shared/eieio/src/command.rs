//! EIEIO command messages: a little-endian 16-bit header `0b01` + 14-bit command
//! id, followed by a command-specific payload. The notification handshake uses
//! DATABASE (payload: UTF-8 path of the database, or nothing for the host's
//! confirmation), START_RESUME_NOTIFICATION and STOP_PAUSE_NOTIFICATION.
use crate::error::{rd_u16, ParseError};

/// Command ids (spinnman `EIEIO_COMMAND_IDS`).
pub mod ids {
    pub const DATABASE: u16 = 1;
    pub const EVENT_PADDING: u16 = 2;
    pub const EVENT_STOP: u16 = 3;
    pub const STOP_SENDING_REQUESTS: u16 = 4;
    pub const START_SENDING_REQUESTS: u16 = 5;
    pub const SPINNAKER_REQUEST_BUFFERS: u16 = 6;
    pub const HOST_SEND_SEQUENCED_DATA: u16 = 7;
    pub const SPINNAKER_REQUEST_READ_DATA: u16 = 8;
    pub const HOST_DATA_READ: u16 = 9;
    pub const STOP_PAUSE_NOTIFICATION: u16 = 10;
    pub const START_RESUME_NOTIFICATION: u16 = 11;
    pub const HOST_DATA_READ_ACK: u16 = 12;
}

/// A parsed command message; payloads borrow the datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command<'a> {
    /// Tool chain → host: "the database is at `path`"; host → tool chain
    /// (`path = None`): "read it, ready".
    Database {
        path: Option<&'a str>,
    },
    StartResume,
    PauseStop,
    EventPadding,
    EventStop,
    StopSendingRequests,
    StartSendingRequests,
    /// Any other command id, payload kept raw.
    Other {
        id: u16,
        payload: &'a [u8],
    },
}

impl<'a> Command<'a> {
    pub fn id(&self) -> u16 {
        match self {
            Command::Database { .. } => ids::DATABASE,
            Command::StartResume => ids::START_RESUME_NOTIFICATION,
            Command::PauseStop => ids::STOP_PAUSE_NOTIFICATION,
            Command::EventPadding => ids::EVENT_PADDING,
            Command::EventStop => ids::EVENT_STOP,
            Command::StopSendingRequests => ids::STOP_SENDING_REQUESTS,
            Command::StartSendingRequests => ids::START_SENDING_REQUESTS,
            Command::Other { id, .. } => *id,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Command::Database { .. } => "DATABASE",
            Command::StartResume => "START_RESUME_NOTIFICATION",
            Command::PauseStop => "STOP_PAUSE_NOTIFICATION",
            Command::EventPadding => "EVENT_PADDING",
            Command::EventStop => "EVENT_STOP",
            Command::StopSendingRequests => "STOP_SENDING_REQUESTS",
            Command::StartSendingRequests => "START_SENDING_REQUESTS",
            Command::Other { .. } => "OTHER",
        }
    }

    pub fn parse(buf: &'a [u8]) -> Result<Command<'a>, ParseError> {
        let h = rd_u16(buf, 0, "eieio.command.header")?;
        if h & 0xC000 != 0x4000 {
            return Err(ParseError::BadValue {
                field: "eieio.command.header",
                offset: 0,
                value: h as u64,
                expected: "top bits 0b01 (a command message)",
            });
        }
        let id = h & 0x3FFF;
        let payload = &buf[2..];
        let no_payload = |c: Command<'a>| {
            if payload.is_empty() {
                Ok(c)
            } else {
                Err(ParseError::Trailing {
                    what: "a command without payload",
                    offset: 2,
                    extra: payload.len(),
                })
            }
        };
        match id {
            ids::DATABASE => {
                if payload.is_empty() {
                    return Ok(Command::Database { path: None });
                }
                match std::str::from_utf8(payload) {
                    Ok(p) => Ok(Command::Database { path: Some(p) }),
                    Err(e) => Err(ParseError::BadValue {
                        field: "eieio.command.database_path",
                        offset: 2 + e.valid_up_to(),
                        value: payload[e.valid_up_to()] as u64,
                        expected: "UTF-8 text",
                    }),
                }
            }
            ids::START_RESUME_NOTIFICATION => no_payload(Command::StartResume),
            ids::STOP_PAUSE_NOTIFICATION => no_payload(Command::PauseStop),
            ids::EVENT_PADDING => no_payload(Command::EventPadding),
            ids::EVENT_STOP => no_payload(Command::EventStop),
            ids::STOP_SENDING_REQUESTS => no_payload(Command::StopSendingRequests),
            ids::START_SENDING_REQUESTS => no_payload(Command::StartSendingRequests),
            _ => Ok(Command::Other { id, payload }),
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        let id = self.id() & 0x3FFF;
        let mut out = (0x4000 | id).to_le_bytes().to_vec();
        match self {
            Command::Database { path: Some(p) } => out.extend_from_slice(p.as_bytes()),
            Command::Other { payload, .. } => out.extend_from_slice(payload),
            _ => {}
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        for c in [
            Command::Database {
                path: Some("/tmp/x/input_output_database.sqlite3"),
            },
            Command::Database { path: None },
            Command::StartResume,
            Command::PauseStop,
            Command::EventStop,
            Command::Other {
                id: 6,
                payload: &[1, 2, 3],
            },
        ] {
            let b = c.encode();
            assert_eq!(Command::parse(&b).unwrap(), c);
        }
        assert_eq!(Command::StartResume.encode(), [0x0B, 0x40]);
        assert_eq!(Command::PauseStop.encode(), [0x0A, 0x40]);
        assert_eq!(Command::Database { path: None }.encode(), [0x01, 0x40]);
    }

    #[test]
    fn bad_commands() {
        let e = Command::parse(&[0x01, 0x40, b'a', 0xFF]).unwrap_err();
        assert_eq!(e.offset(), 3);
        assert!(Command::parse(&[0x0B, 0x40, 0]).is_err());
        assert!(Command::parse(&[0x0B, 0x00]).is_err());
        assert!(Command::parse(&[0x0B]).is_err());
    }
}
