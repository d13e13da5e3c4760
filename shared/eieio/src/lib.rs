//! SpiNNaker host protocols, byte-compatible with the sPyNNaker tool chain (docs/protocols.md#spinnaker-link).
//!
//! * [`data`]: EIEIO data messages (live spikes), borrowed zero-copy views + builder.
//! * [`command`]: EIEIO command messages (database notification, start/resume, pause/stop, …).
//! * [`sdp`]: SDP framing (2 padding bytes + 8-byte header) and the SCP "IP tag set"
//!   request / OK reply.
//! * [`db`]: the tool chain's SQLite database (schema of `db.sql` in spinnfrontendcommon):
//!   writer for the board side, reader for the host side.
//! * [`notify`]: the database notification handshake, both halves.
//! * [`ext`]: hipponav's own command ids and population labels.
//!
//! The emulated board is the `board` crate; the host logic of the link lives in the
//! spinnaker-link service.
//!
//! The wire format was taken from the reference implementation's documented
//! behaviour (spinnman 7.4); the byte-compatibility tests in
//! `tests/python/spinnaker_eieio_compat.py` check it against that package.
pub mod command;
pub mod data;
pub mod db;
mod error;
pub mod ext;
pub mod notify;
pub mod sdp;

pub use command::Command;
pub use data::{DataBuilder, DataHeader, DataMessage, EieioType, Element, PrefixType};
pub use error::{EncodeError, ParseError};

/// UDP port of SCAMP on the Ethernet chip (SCP and SDP injection).
pub const SCAMP_PORT: u16 = 17893;
/// Default UDP port on which hosts listen for the database notification.
pub const NOTIFY_PORT: u16 = 19999;
/// Largest UDP payload SpiNNaker handles (spinnman's UDP_MESSAGE_MAX_SIZE).
pub const UDP_MESSAGE_MAX_SIZE: usize = 256;

/// Either kind of EIEIO message, dispatched on the top two header bits as the
/// reference host does (`0b01` = command, anything else = data).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message<'a> {
    Data(DataMessage<'a>),
    Command(Command<'a>),
}

impl<'a> Message<'a> {
    pub fn parse(buf: &'a [u8]) -> Result<Message<'a>, ParseError> {
        let h = error::rd_u16(buf, 0, "eieio.header")?;
        if h & 0xC000 == 0x4000 {
            Ok(Message::Command(Command::parse(buf)?))
        } else {
            Ok(Message::Data(DataMessage::parse(buf)?))
        }
    }
}
