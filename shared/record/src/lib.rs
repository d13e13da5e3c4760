//! MCAP recordings of hipponav runs (docs/recording.md).
//!
//! * [`Writer`]: one channel per topic (`hipponav/<robot>/<suffix>`), one JSON Schema
//!   per message type ([`schema`]), messages as JSON. Chunks are LZ4-compressed and
//!   finished at least every [`Writer::flush`], so a writer killed mid-run leaves a
//!   file readable up to its last finished chunk.
//! * [`Recording::open`]: reads a whole file by walking its records (not its index),
//!   so a file without summary (a killed recorder) reads too; every problem names the
//!   byte offset.
use serde::{de::DeserializeOwned, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

pub mod schema;
pub use schema::{schema_of, topic_schemas, TopicSchema};

/// MCAP header profile of hipponav recordings.
pub const PROFILE: &str = "hipponav";
pub const SCHEMA_ENCODING: &str = "jsonschema";
pub const MESSAGE_ENCODING: &str = "json";
/// Metadata record names written by the recorder and `hipponav run --record`.
pub mod meta {
    /// versions, robot id, command line, who wrote the file
    pub const HIPPONAV: &str = "hipponav";
    /// the world file: `path` and its `toml` text
    pub const WORLD: &str = "world";
    /// the launch manifest as resolved (`resolved`: JSON of the processes), or the
    /// in-process run's options
    pub const MANIFEST: &str = "manifest";
    /// the controller/core options the replay needs (sensing, timing, quirks, decoder)
    pub const RUN: &str = "run";
    /// Key of [`HIPPONAV`]: what orders messages across topics. `publish_time`
    /// (the recorder's, from the bus's send stamps): a message's publish time
    /// is when its publisher sent it, on one clock for every process. Absent
    /// (older files): only the file order, the recorder's receive order, which
    /// drains one topic after another.
    pub const ORDER: &str = "order";
    pub const ORDER_PUBLISH_TIME: &str = "publish_time";
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {detail}")]
    Io { path: String, detail: String },
    #[error("{path}: not an MCAP file: it starts with {found}, expected the MCAP magic 89 4D 43 41 50 30 0D 0A")]
    NotMcap { path: String, found: String },
    #[error("{path}: byte {offset}: {detail}")]
    Corrupt {
        path: String,
        offset: u64,
        detail: String,
    },
    #[error("{path}: {detail}")]
    Content { path: String, detail: String },
    #[error("writing the recording: {0}")]
    Write(String),
}

fn werr(e: impl std::fmt::Display) -> RecordError {
    RecordError::Write(e.to_string())
}

/// Nanoseconds since the Unix epoch (MCAP log / publish time).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Writes a recording.
pub struct Writer {
    w: mcap::Writer<BufWriter<std::fs::File>>,
    /// suffix → (channel id, next sequence)
    channels: HashMap<&'static str, (u16, u32)>,
    pub messages: u64,
}

impl Writer {
    /// Creates `path` with every topic's schema and channel for `robot`, and the
    /// metadata records `meta` (name → key/value map).
    pub fn create(
        path: &Path,
        robot: &str,
        meta: &[(String, BTreeMap<String, String>)],
    ) -> Result<Writer, RecordError> {
        let f = std::fs::File::create(path).map_err(|e| RecordError::Io {
            path: path.display().to_string(),
            detail: format!("cannot create: {e}"),
        })?;
        let opts = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("hipponav {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Lz4))
            // Small chunks: a killed recorder loses at most one chunk.
            .chunk_size(Some(256 * 1024));
        let mut w = opts.create(BufWriter::new(f)).map_err(werr)?;
        let mut channels = HashMap::new();
        for t in topic_schemas() {
            let sid = w
                .add_schema(
                    &t.type_name,
                    SCHEMA_ENCODING,
                    t.schema.to_string().as_bytes(),
                )
                .map_err(werr)?;
            let mut md = BTreeMap::new();
            md.insert("suffix".to_string(), t.suffix.to_string());
            md.insert("robot".to_string(), robot.to_string());
            let cid = w
                .add_channel(
                    sid,
                    &format!("hipponav/{robot}/{}", t.suffix),
                    MESSAGE_ENCODING,
                    &md,
                )
                .map_err(werr)?;
            channels.insert(t.suffix, (cid, 0u32));
        }
        for (name, m) in meta {
            w.write_metadata(&mcap::records::Metadata {
                name: name.clone(),
                metadata: m.clone(),
            })
            .map_err(werr)?;
        }
        Ok(Writer {
            w,
            channels,
            messages: 0,
        })
    }

    /// Writes `msg` on topic `suffix` (log and publish time `time_ns`).
    pub fn write<T: Serialize>(
        &mut self,
        suffix: &str,
        time_ns: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        let data = serde_json::to_vec(msg).map_err(werr)?;
        self.write_json(suffix, time_ns, &data)
    }

    /// Writes an already serialized message (log and publish time `time_ns`).
    pub fn write_json(
        &mut self,
        suffix: &str,
        time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        self.write_json_at(suffix, time_ns, time_ns, data)
    }

    /// Writes an already serialized message received at `log_time` that its
    /// publisher sent at `publish_time` (both ns since the Unix epoch).
    pub fn write_json_at(
        &mut self,
        suffix: &str,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let (id, seq) = self
            .channels
            .get_mut(suffix)
            .ok_or_else(|| RecordError::Write(format!("unknown topic {suffix:?}")))?;
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: *id,
            sequence: *seq,
            log_time,
            publish_time,
        };
        self.w.write_to_known_channel(&header, data).map_err(werr)?;
        self.messages += 1;
        Ok(())
    }

    pub fn write_metadata(
        &mut self,
        name: &str,
        m: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: name.into(),
                metadata: m,
            })
            .map_err(werr)
    }

    /// Stores a file (e.g. the run's final_map.txt) as an attachment.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<(), RecordError> {
        let t = now_ns();
        self.w
            .attach(&mcap::Attachment {
                log_time: t,
                create_time: t,
                name: name.into(),
                media_type: media_type.into(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(werr)
    }

    /// Finishes the current chunk and hands it to the OS: everything written so far
    /// survives the writer being killed.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.w.flush().map_err(werr)
    }

    /// Writes the summary and footer.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        self.w.finish().map_err(werr)?;
        let n = self.messages;
        drop(self.w.into_inner());
        Ok(n)
    }
}

#[derive(Debug, Clone)]
pub struct SchemaInfo {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

#[derive(Debug, Clone)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub schema_id: u16,
    pub encoding: String,
    pub metadata: BTreeMap<String, String>,
}

impl ChannelInfo {
    /// Topic suffix (`core/spikes`): the channel's `suffix` metadata, else the topic
    /// after `hipponav/<robot>/`.
    pub fn suffix(&self) -> &str {
        if let Some(s) = self.metadata.get("suffix") {
            return s;
        }
        protocol::topic_suffix(&self.topic)
    }

    /// The robot of a `hipponav/<robot>/...` topic (None for other topics).
    pub fn robot(&self) -> Option<&str> {
        let mut it = self.topic.splitn(3, '/');
        match (it.next(), it.next()) {
            (Some("hipponav"), Some(r)) => Some(r),
            _ => None,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Message {
    pub channel: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    /// File offset of the record (of its chunk, for a chunked message).
    pub offset: u64,
    pub data: Vec<u8>,
}

/// A whole recording in memory.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub path: String,
    pub size: u64,
    pub profile: String,
    pub library: String,
    pub schemas: BTreeMap<u16, SchemaInfo>,
    pub channels: BTreeMap<u16, ChannelInfo>,
    pub messages: Vec<Message>,
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// name → bytes (the run's output files the recorder attached at its end).
    pub attachments: BTreeMap<String, Vec<u8>>,
    pub chunks: u64,
    /// The footer was read: the writer finished the file.
    pub complete: bool,
    /// Where and why reading stopped early (a killed writer): the messages before
    /// that offset are all there.
    pub truncated: Option<(u64, String)>,
}

const MAGIC: &[u8] = &[0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];

impl Recording {
    pub fn open(path: &Path) -> Result<Recording, RecordError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| RecordError::Io {
            path: p.clone(),
            detail: format!("cannot read: {e}"),
        })?;
        Self::parse(&p, &bytes)
    }

    pub fn parse(path: &str, b: &[u8]) -> Result<Recording, RecordError> {
        let corrupt = |offset: u64, detail: String| RecordError::Corrupt {
            path: path.to_string(),
            offset,
            detail,
        };
        if b.len() < MAGIC.len() || &b[..MAGIC.len()] != MAGIC {
            let found: Vec<String> = b.iter().take(8).map(|x| format!("{x:02X}")).collect();
            return Err(RecordError::NotMcap {
                path: path.to_string(),
                found: if found.is_empty() {
                    "nothing (empty file)".into()
                } else {
                    found.join(" ")
                },
            });
        }
        let mut r = Recording {
            path: path.to_string(),
            size: b.len() as u64,
            ..Default::default()
        };
        let mut pos = MAGIC.len();
        let mut first = true;
        loop {
            if pos == b.len() {
                if !r.complete {
                    r.truncated = Some((pos as u64, "the file ends without a footer".into()));
                }
                break;
            }
            if r.complete {
                // After the footer comes only the closing magic.
                if b.len() - pos == MAGIC.len() && &b[pos..] == MAGIC {
                    break;
                }
                if b.len() - pos < MAGIC.len() && MAGIC.starts_with(&b[pos..]) {
                    r.complete = false;
                    r.truncated = Some((pos as u64, "the closing magic is cut off".into()));
                    break;
                }
                return Err(corrupt(
                    pos as u64,
                    "bytes after the footer that are not the closing MCAP magic".into(),
                ));
            }
            if b.len() - pos < 9 {
                r.truncated = Some((pos as u64, "a record header is cut off".into()));
                break;
            }
            let op = b[pos];
            let len = u64::from_le_bytes(b[pos + 1..pos + 9].try_into().unwrap_or([0; 8]));
            let body_start = pos + 9;
            if len > (b.len() - body_start) as u64 {
                r.truncated = Some((
                    pos as u64,
                    format!(
                        "record (opcode 0x{op:02x}) of {len} bytes is cut off after {} bytes",
                        b.len() - body_start
                    ),
                ));
                break;
            }
            let body = &b[body_start..body_start + len as usize];
            let rec = mcap::read::parse_record(op, body)
                .map_err(|e| corrupt(pos as u64, format!("record opcode 0x{op:02x}: {e}")))?;
            if first && !matches!(rec, mcap::records::Record::Header(_)) {
                return Err(corrupt(
                    pos as u64,
                    "the first record is not a Header".into(),
                ));
            }
            first = false;
            r.take(pos as u64, rec, &corrupt)?;
            pos = body_start + len as usize;
        }
        Ok(r)
    }

    fn take(
        &mut self,
        offset: u64,
        rec: mcap::records::Record<'_>,
        corrupt: &dyn Fn(u64, String) -> RecordError,
    ) -> Result<(), RecordError> {
        use mcap::records::Record as R;
        match rec {
            R::Header(h) => {
                self.profile = h.profile;
                self.library = h.library;
            }
            R::Footer(_) => self.complete = true,
            R::Schema { header, data } => {
                self.schemas.insert(
                    header.id,
                    SchemaInfo {
                        id: header.id,
                        name: header.name,
                        encoding: header.encoding,
                        data: data.into_owned(),
                    },
                );
            }
            R::Channel(c) => {
                self.channels.insert(
                    c.id,
                    ChannelInfo {
                        id: c.id,
                        topic: c.topic,
                        schema_id: c.schema_id,
                        encoding: c.message_encoding,
                        metadata: c.metadata,
                    },
                );
            }
            R::Message { header, data } => {
                if !self.channels.contains_key(&header.channel_id) {
                    return Err(corrupt(
                        offset,
                        format!(
                            "message on channel {} before its Channel record",
                            header.channel_id
                        ),
                    ));
                }
                self.messages.push(Message {
                    channel: header.channel_id,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    offset,
                    data: data.into_owned(),
                });
            }
            R::Chunk { header, data } => {
                self.chunks += 1;
                let inner = mcap::read::ChunkReader::new(header, &data)
                    .map_err(|e| corrupt(offset, format!("chunk: {e}")))?;
                for rec in inner {
                    let rec =
                        rec.map_err(|e| corrupt(offset, format!("record in the chunk: {e}")))?;
                    self.take(offset, rec, corrupt)?;
                }
            }
            R::Attachment { header, data, .. } => {
                self.attachments.insert(header.name, data.into_owned());
            }
            R::Metadata(m) => {
                // The summary section repeats nothing of metadata (indexes only).
                self.metadata.push((m.name, m.metadata));
            }
            // Summary, indexes, statistics: everything is recomputed from the data.
            _ => {}
        }
        Ok(())
    }

    /// The first metadata record called `name`.
    pub fn meta(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// The channel of topic suffix `suffix`.
    pub fn channel(&self, suffix: &str) -> Option<&ChannelInfo> {
        self.channels.values().find(|c| c.suffix() == suffix)
    }

    /// Checks that every channel carries a known hipponav schema of this protocol
    /// version in JSON, naming the first one that does not.
    pub fn check_schemas(&self) -> Result<(), RecordError> {
        let err = |detail: String| RecordError::Content {
            path: self.path.clone(),
            detail,
        };
        for c in self.channels.values() {
            let s = self.schemas.get(&c.schema_id).ok_or_else(|| {
                err(format!(
                    "channel {} ({}): schema {} missing",
                    c.id, c.topic, c.schema_id
                ))
            })?;
            let want = schema_of(c.suffix()).ok_or_else(|| {
                err(format!(
                    "channel {} ({}): unknown topic {:?}",
                    c.id,
                    c.topic,
                    c.suffix()
                ))
            })?;
            if s.name != want.type_name {
                return Err(err(format!(
                    "channel {} ({}): schema {:?}, this hipponav reads {:?} (protocol version {})",
                    c.id,
                    c.topic,
                    s.name,
                    want.type_name,
                    protocol::PROTOCOL_VERSION
                )));
            }
            if c.encoding != MESSAGE_ENCODING || s.encoding != SCHEMA_ENCODING {
                return Err(err(format!(
                    "channel {} ({}): message encoding {:?} / schema encoding {:?}, expected {MESSAGE_ENCODING:?} / {SCHEMA_ENCODING:?}",
                    c.id, c.topic, c.encoding, s.encoding
                )));
            }
        }
        Ok(())
    }

    /// Every message of topic `suffix`, decoded, in file order.
    pub fn decode<T: DeserializeOwned>(&self, suffix: &str) -> Result<Vec<T>, RecordError> {
        let Some(c) = self.channel(suffix) else {
            return Ok(Vec::new());
        };
        let mut out = Vec::new();
        for m in self.messages.iter().filter(|m| m.channel == c.id) {
            out.push(
                serde_json::from_slice(&m.data).map_err(|e| RecordError::Corrupt {
                    path: self.path.clone(),
                    offset: m.offset,
                    detail: format!("{} message sequence {}: {e}", c.topic, m.sequence),
                })?,
            );
        }
        Ok(out)
    }

    /// Every message of topic `suffix`, decoded, with its place among all the
    /// recording's messages (the recorder's receive order, across topics) and
    /// its MCAP sequence number.
    pub fn decode_indexed<T: DeserializeOwned>(
        &self,
        suffix: &str,
    ) -> Result<Vec<(usize, u32, T)>, RecordError> {
        let places: Vec<(usize, u32)> = match self.channel(suffix) {
            Some(c) => self
                .messages
                .iter()
                .enumerate()
                .filter(|(_, m)| m.channel == c.id)
                .map(|(i, m)| (i, m.sequence))
                .collect(),
            None => Vec::new(),
        };
        Ok(places
            .into_iter()
            .zip(self.decode::<T>(suffix)?)
            .map(|((i, seq), m)| (i, seq, m))
            .collect())
    }

    /// Do publish times order the messages across topics ([`meta::ORDER`])?
    pub fn ordered_by_publish_time(&self) -> bool {
        self.meta(meta::HIPPONAV)
            .and_then(|m| m.get(meta::ORDER))
            .is_some_and(|v| v == meta::ORDER_PUBLISH_TIME)
    }

    /// Every message of topic `suffix`, decoded, in the order they were sent,
    /// each with its place in that order across topics and its MCAP sequence
    /// number. The place is the publish time where the recording has the
    /// publishers' stamps ([`Recording::ordered_by_publish_time`]), else the
    /// place in the file. Two messages of one publisher keep their order.
    pub fn decode_ordered<T: DeserializeOwned>(
        &self,
        suffix: &str,
    ) -> Result<Vec<(u64, u32, T)>, RecordError> {
        let by_time = self.ordered_by_publish_time();
        let mut out: Vec<(u64, u32, T)> = self
            .decode_indexed::<T>(suffix)?
            .into_iter()
            .map(|(i, seq, m)| {
                let at = if by_time {
                    self.messages[i].publish_time
                } else {
                    i as u64
                };
                (at, seq, m)
            })
            .collect();
        // Stable: equal stamps keep the file order.
        out.sort_by_key(|(at, _, _)| *at);
        Ok(out)
    }

    /// Messages per channel id.
    pub fn counts(&self) -> BTreeMap<u16, u64> {
        let mut n = BTreeMap::new();
        for m in &self.messages {
            *n.entry(m.channel).or_insert(0) += 1;
        }
        n
    }

    /// (first, last) log time, ns.
    pub fn span(&self) -> Option<(u64, u64)> {
        let lo = self.messages.iter().map(|m| m.log_time).min()?;
        let hi = self.messages.iter().map(|m| m.log_time).max()?;
        Some((lo, hi))
    }
}

/// A path argument as it will be found later (absolute).
pub fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{topics, Population, RobotReply, SpikeBatch};

    fn sample(dir: &Path) -> PathBuf {
        let p = dir.join("t.mcap");
        let mut md = BTreeMap::new();
        md.insert("k".to_string(), "v".to_string());
        let mut w = Writer::create(&p, "r1", &[("hipponav".into(), md)]).unwrap();
        for t in 0..100u64 {
            let mut b = SpikeBatch::new(t, Population::Ol);
            b.neurons.extend_from_slice(&[1, 2, t as u32]).unwrap();
            w.write(topics::CORE_SPIKES.suffix, 1000 + t, &b).unwrap();
        }
        w.write(topics::ROBOT_REPLY.suffix, 5000, &RobotReply::default())
            .unwrap();
        assert_eq!(w.finish().unwrap(), 101);
        p
    }

    #[test]
    fn round_trip() {
        let d = tempfile::tempdir().unwrap();
        let r = Recording::open(&sample(d.path())).unwrap();
        assert!(r.complete && r.truncated.is_none());
        assert_eq!(r.profile, PROFILE);
        r.check_schemas().unwrap();
        let s: Vec<SpikeBatch> = r.decode("core/spikes").unwrap();
        assert_eq!(s.len(), 100);
        assert_eq!(s[7].neurons.as_slice(), &[1, 2, 7]);
        assert_eq!(r.meta("hipponav").unwrap()["k"], "v");
        assert_eq!(r.span(), Some((1000, 5000)));
        let seqs: Vec<u32> = r
            .messages
            .iter()
            .filter(|m| m.channel == r.channel("core/spikes").unwrap().id)
            .map(|m| m.sequence)
            .collect();
        assert_eq!(seqs, (1..=100).collect::<Vec<_>>());
    }

    #[test]
    fn truncated_file_reads_up_to_the_cut_and_names_the_offset() {
        let d = tempfile::tempdir().unwrap();
        let bytes = std::fs::read(sample(d.path())).unwrap();
        for cut in [bytes.len() - 3, bytes.len() / 2, 20, 9] {
            let r = Recording::parse("x.mcap", &bytes[..cut]).unwrap();
            assert!(!r.complete);
            let (off, why) = r.truncated.clone().unwrap();
            assert!(off as usize <= cut, "{off} {why}");
        }
    }

    #[test]
    fn not_mcap_and_corrupt_are_errors_not_panics() {
        let e = Recording::parse("x.txt", b"hello world")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("not an MCAP file") && e.contains("68 65 6C"),
            "{e}"
        );
        let e = Recording::parse("e", b"").unwrap_err().to_string();
        assert!(e.contains("empty file"), "{e}");
        // Garbage after the magic: a record of an absurd length is a truncation,
        // a record body that does not parse names its offset.
        let d = tempfile::tempdir().unwrap();
        let mut bytes = std::fs::read(sample(d.path())).unwrap();
        // The header record's profile length, made absurd.
        bytes[8 + 9] = 0xff;
        bytes[8 + 10] = 0xff;
        let e = Recording::parse("c.mcap", &bytes).unwrap_err().to_string();
        assert!(e.contains("byte 8"), "{e}");
    }

    #[test]
    fn unknown_schema_version_is_named() {
        let d = tempfile::tempdir().unwrap();
        let mut r = Recording::open(&sample(d.path())).unwrap();
        for s in r.schemas.values_mut() {
            s.name = s.name.replace(".v1.", ".v9.");
        }
        let e = r.check_schemas().unwrap_err().to_string();
        assert!(
            e.contains("hipponav.v9.") && e.contains("protocol version 1"),
            "{e}"
        );
    }
}
