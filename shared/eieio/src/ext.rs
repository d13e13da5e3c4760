//! hipponav's extensions of the live link: EIEIO command ids that only hipponav
//! defines (sPyNNaker never sends them) and the population labels of its network.

/// hipponav extension (granted pacing): "simulate up to and including tick T"
/// (payload u64 LE), host → board in SDP to port 1.
pub const CMD_RUN_UNTIL: u16 = 0x3F01;
/// hipponav extension: "board reached tick T, every spike ≤ T was sent"
/// (payload u64 LE), board → host through the live-output tag.
pub const CMD_REACHED: u16 = 0x3F02;
/// hipponav extension: "send a snapshot of the plastic weights" (payload u64 LE
/// snapshot id), host → board.
pub const CMD_SNAPSHOT: u16 = 0x3F03;
/// hipponav extension, board → host: one chunk of a weight snapshot. Payload:
/// snapshot u64, cues u32, contents u32, offset u32, chunks u32, then f32 LE
/// weights (row-major `[cue][content]`, at most [`SNAPSHOT_CHUNK`]); `chunks = 0`:
/// the network has no plastic weights.
pub const CMD_WEIGHTS: u16 = 0x3F04;
/// Weights per CMD_WEIGHTS datagram (protocol::WEIGHT_CHUNK).
pub const SNAPSHOT_CHUNK: usize = 512;

/// Population labels the board side gives hipponav's network (and the link expects).
pub const LABEL_IL: &str = "IL";
pub const LABEL_OL: &str = "OL";
pub const LABEL_PPC: &str = "PPC_out";
