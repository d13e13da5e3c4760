//! Zenoh side: sessions with safe defaults, the JSON envelope, the bridge
//! between local topics and Zenoh key expressions, and a queryable helper.
//!
//! * Key expressions are the topic names: `hipponav/<robot>/core/spikes`.
//! * Payloads are JSON, encoding `application/json`, wrapped in an envelope
//!   carrying the protocol version: `{"v":1,"topic":"core/spikes","msg":{...}}`.
//! * Default session: peer mode, listens on `tcp/127.0.0.1:7447` only, multicast
//!   scouting off. Other endpoints must be asked for explicitly.
//! * TLS, user/password authentication and per-role access: [`secure`]
//!   ([`ZenohConfig::security`], docs/remote.md).
//! * Local → Zenoh for the chosen topics; Zenoh → local only for an explicit
//!   allow-list, and `robot/cmd` only if [`BridgeConfig::allow_robot_cmd`] is set.
//!   Anything else arriving under `hipponav/<robot>/**` is refused (counted and
//!   logged). Remote publications use congestion control `Drop`: a slow network
//!   never back-pressures the local system.
//!
//! ```no_run
//! use bus::{Bus, zenoh::{Bridge, BridgeConfig, ZenohConfig}};
//! # fn main() -> Result<(), bus::BusError> {
//! let bus = Bus::iceoryx2("r1", "zenoh-bridge")?;
//! let cfg = BridgeConfig {
//!     out_topics: vec!["core/spikes".into(), "robot/pose".into(), "map/update".into()],
//!     ..BridgeConfig::new(ZenohConfig::default())
//! };
//! let bridge = Bridge::start(&bus, cfg)?;
//! // ... until asked to stop:
//! bridge.stop();
//! # Ok(())
//! # }
//! ```
use crate::{wait_any, Bus, BusError, Message, Publisher, Subscriber, Waitable};
use protocol::{topics, Topic, PROTOCOL_VERSION};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::sample::Locality;

/// The zenoh crate itself (same version as the bridge), for users that need
/// more of its API without adding their own dependency.
pub use ::zenoh as api;
pub use zenoh::query::Queryable;
pub use zenoh::{Session, Wait};

pub mod secure;
pub use secure::{Security, Tls};

/// Default endpoint of the bridge.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

fn zerr(what: &str, e: impl std::fmt::Display) -> BusError {
    BusError::Zenoh(format!("{what}: {e}"))
}

/// How to open a Zenoh session.
#[derive(Debug, Clone, PartialEq)]
pub struct ZenohConfig {
    /// `peer` (default) or `client`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`, `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// UDP multicast scouting (finds peers on the LAN). Off by default.
    pub multicast_scouting: bool,
    /// TLS, authentication, access rules (default: none, for loopback).
    pub security: Security,
}

impl Default for ZenohConfig {
    /// Peer listening on loopback port 7447 only, no multicast scouting.
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            listen: vec![DEFAULT_ENDPOINT.into()],
            connect: vec![],
            multicast_scouting: false,
            security: Security::default(),
        }
    }
}

impl ZenohConfig {
    /// A client of an existing Zenoh node (e.g. a service reaching the bridge):
    /// listens nowhere.
    pub fn client_of(endpoint: &str) -> Self {
        Self {
            mode: "client".into(),
            listen: vec![],
            connect: vec![endpoint.into()],
            multicast_scouting: false,
            security: Security::default(),
        }
    }

    /// A client of a secured bridge (`tls/HOST:PORT`): verifies the server with
    /// `ca`, presents `cert`/`key` for mutual TLS, and authenticates with the
    /// `user:password` line of `credentials` (docs/remote.md). The remote viewer
    /// (`hipponav view --connect`) and the tests connect this way.
    pub fn secure_client_of(
        endpoint: &str,
        ca: Option<&std::path::Path>,
        cert_and_key: Option<(&std::path::Path, &std::path::Path)>,
        credentials: Option<&std::path::Path>,
    ) -> Self {
        let tls = (ca.is_some() || cert_and_key.is_some()).then(|| Tls {
            ca: ca.map(Into::into),
            cert: cert_and_key.map(|(c, _)| c.into()),
            key: cert_and_key.map(|(_, k)| k.into()),
            // zenoh presents a client certificate only with mTLS on.
            mutual: cert_and_key.is_some(),
        });
        Self {
            security: Security {
                tls,
                credentials_file: credentials.map(Into::into),
                ..Security::default()
            },
            ..Self::client_of(endpoint)
        }
    }

    fn to_zenoh(&self) -> Result<zenoh::Config, BusError> {
        if self.mode != "peer" && self.mode != "client" {
            return Err(BusError::Zenoh(format!(
                "mode {:?}: expected \"peer\" or \"client\"",
                self.mode
            )));
        }
        let mut c = zenoh::Config::default();
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        let set = |c: &mut zenoh::Config, k: &str, v: String| {
            c.insert_json5(k, &v)
                .map_err(|e| BusError::Zenoh(format!("config {k} = {v}: {e}")))
        };
        set(&mut c, "mode", format!("\"{}\"", self.mode))?;
        set(&mut c, "listen/endpoints", list(&self.listen))?;
        set(&mut c, "connect/endpoints", list(&self.connect))?;
        set(
            &mut c,
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        self.security.apply(&mut c, &self.listen, &self.connect)?;
        Ok(c)
    }

    /// Opens a session (synchronously).
    pub fn open(&self) -> Result<Session, BusError> {
        zenoh::open(self.to_zenoh()?)
            .wait()
            .map_err(|e| zerr(&format!("opening session {self:?}"), e))
    }
}

/// The JSON envelope of every bridged message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope<T> {
    /// [`PROTOCOL_VERSION`].
    pub v: u16,
    /// Topic suffix, e.g. `core/spikes`.
    pub topic: String,
    pub msg: T,
}

/// `{"v":1,"topic":...,"msg":...}` as bytes.
pub fn encode<T: Serialize>(suffix: &str, msg: &T) -> Result<Vec<u8>, BusError> {
    serde_json::to_vec(&Envelope {
        v: PROTOCOL_VERSION,
        topic: suffix.to_string(),
        msg,
    })
    .map_err(|e| BusError::Zenoh(format!("encoding {suffix}: {e}")))
}

/// Parses an envelope, checking version and topic. Errors say what was wrong.
pub fn decode<T: for<'de> Deserialize<'de>>(suffix: &str, payload: &[u8]) -> Result<T, BusError> {
    #[derive(Deserialize)]
    struct Head {
        v: u16,
        topic: String,
    }
    let head: Head = serde_json::from_slice(payload).map_err(|e| {
        BusError::Zenoh(format!("{suffix}: payload is not a hipponav envelope: {e}"))
    })?;
    if head.v != PROTOCOL_VERSION {
        return Err(BusError::Zenoh(format!(
            "{suffix}: protocol version {} in envelope, this side speaks {PROTOCOL_VERSION}",
            head.v
        )));
    }
    if head.topic != suffix {
        return Err(BusError::Zenoh(format!(
            "{suffix}: envelope says topic {:?}",
            head.topic
        )));
    }
    let env: Envelope<T> = serde_json::from_slice(payload)
        .map_err(|e| BusError::Zenoh(format!("{suffix}: bad message: {e}")))?;
    Ok(env.msg)
}

/// Declares a queryable on `key` answering every query with the JSON returned
/// by `answer` (given the query's parameters, e.g. `"cell=3"`), or with a Zenoh
/// error reply carrying the `Err` text. Keep the returned handle alive.
///
/// The map-store serves `hipponav/<robot>/map/current` this way.
pub fn declare_json_queryable<F>(
    session: &Session,
    key: &str,
    answer: F,
) -> Result<Queryable<()>, BusError>
where
    F: Fn(&str) -> Result<serde_json::Value, String> + Send + Sync + 'static,
{
    let reply_key = key.to_string();
    session
        .declare_queryable(key.to_string())
        .callback(move |q| {
            let params = q.parameters().as_str().to_string();
            let r = match answer(&params) {
                Ok(v) => match serde_json::to_vec(&v) {
                    Ok(bytes) => q
                        .reply(reply_key.clone(), bytes)
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait(),
                    Err(e) => q.reply_err(format!("serializing answer: {e}")).wait(),
                },
                Err(e) => q.reply_err(e).wait(),
            };
            if let Err(e) = r {
                tracing::warn!(key = %reply_key, "queryable reply failed: {e}");
            }
        })
        .wait()
        .map_err(|e| zerr(&format!("declaring queryable {key}"), e))
}

/// Queries `selector` (e.g. `hipponav/r1/map/current` or `...?cell=3`) and
/// returns the JSON of every reply; error replies become `Err` entries.
pub fn get_json(
    session: &Session,
    selector: &str,
    timeout: Duration,
) -> Result<Vec<Result<serde_json::Value, String>>, BusError> {
    let replies = session
        .get(selector.to_string())
        .timeout(timeout)
        .wait()
        .map_err(|e| zerr(&format!("query {selector}"), e))?;
    let mut out = Vec::new();
    while let Ok(r) = replies.recv() {
        out.push(match r.result() {
            Ok(s) => serde_json::from_slice(&s.payload().to_bytes())
                .map_err(|e| format!("reply to {selector} is not JSON: {e}")),
            Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
        });
    }
    Ok(out)
}

/// What the bridge carries.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    pub zenoh: ZenohConfig,
    /// Local topic suffixes republished to Zenoh (`core/spikes`, `robot/pose`, ...).
    pub out_topics: Vec<String>,
    /// Topic suffixes accepted from Zenoh and published locally. Must not
    /// overlap `out_topics` (that would loop).
    pub in_topics: Vec<String>,
    /// `robot/cmd` in `in_topics` is refused unless this is set: remote peers
    /// must not drive the robot by accident.
    pub allow_robot_cmd: bool,
}

impl BridgeConfig {
    /// Every topic out except the big ones (weights, checkpoints), nothing in.
    pub fn new(zenoh: ZenohConfig) -> Self {
        let out_topics = TOPICS
            .iter()
            .map(|r| r.suffix())
            .filter(|s| !matches!(*s, "core/weights" | "map/checkpoint"))
            .map(String::from)
            .collect();
        Self {
            zenoh,
            out_topics,
            in_topics: vec![],
            allow_robot_cmd: false,
        }
    }

    /// Adds `topics` to the inbound allow-list and removes them from `out_topics`.
    pub fn with_in<S: AsRef<str>>(mut self, topics: &[S]) -> Self {
        for t in topics {
            let t = t.as_ref().to_string();
            self.out_topics.retain(|o| *o != t);
            if !self.in_topics.contains(&t) {
                self.in_topics.push(t);
            }
        }
        self
    }
}

/// Every topic suffix the bridge knows (all of `protocol::topics`).
pub fn known_topics() -> Vec<&'static str> {
    TOPICS.iter().map(|r| r.suffix()).collect()
}

/// Counters of a running bridge.
#[derive(Debug, Default)]
pub struct BridgeStats {
    /// Local messages put to Zenoh.
    pub out_msgs: AtomicU64,
    /// Zenoh messages published locally.
    pub in_msgs: AtomicU64,
    /// Zenoh messages under our robot's prefix on a topic not allowed in
    /// (dropped; includes telemetry of the same robot from other bridges).
    pub refused: AtomicU64,
    /// Allowed topic but the payload did not decode (version, topic, JSON).
    pub bad_payloads: AtomicU64,
    /// Errors putting to Zenoh or publishing locally.
    pub errors: AtomicU64,
}

/// A running bridge; stops (and joins its thread) on [`stop`](Bridge::stop) or drop.
pub struct Bridge {
    stats: Arc<BridgeStats>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    _inbound: Option<zenoh::pubsub::Subscriber<()>>,
    _latest: Option<Queryable<()>>,
    session: Session,
}

/// The newest map/update envelope per cell that the bridge forwarded, so a
/// remote view that joins late gets the map so far (`hipponav/<robot>/map/latest`).
type Latest = Arc<std::sync::Mutex<std::collections::BTreeMap<u64, serde_json::Value>>>;

/// The key of the bridge's late-join answer: `{"topic": "map/update",
/// "messages": [envelope, ...]}`, one envelope per cell, newest seq.
pub fn latest_map_key(robot: &str) -> String {
    format!("hipponav/{robot}/map/latest")
}

impl Bridge {
    pub fn start(bus: &Bus, cfg: BridgeConfig) -> Result<Bridge, BusError> {
        let find = |s: &str| {
            TOPICS
                .iter()
                .copied()
                .find(|r| r.suffix() == s)
                .ok_or_else(|| {
                    BusError::Zenoh(format!(
                        "unknown topic {s:?}; known: {}",
                        known_topics().join(", ")
                    ))
                })
        };
        for s in &cfg.in_topics {
            find(s)?;
            if cfg.out_topics.contains(s) {
                return Err(BusError::Zenoh(format!(
                    "topic {s:?} is both bridged out and in: that would loop"
                )));
            }
            if s == topics::ROBOT_CMD.suffix && !cfg.allow_robot_cmd {
                return Err(BusError::Zenoh(
                    "robot/cmd from Zenoh is refused unless allow_robot_cmd (--allow-robot-cmd) is set".into(),
                ));
            }
        }
        let session = cfg.zenoh.open()?;
        let robot = bus.robot().to_string();
        let stats = Arc::new(BridgeStats::default());

        let latest: Latest = Arc::default();
        let mut outs = Vec::new();
        for s in &cfg.out_topics {
            let latch = (s == topics::MAP_UPDATE.suffix).then(|| latest.clone());
            outs.push(find(s)?.out(bus, &session, latch)?);
        }
        // Zenoh keeps no history: without this a view connecting after the first
        // map updates would never show those cells.
        let latest_q = if cfg
            .out_topics
            .iter()
            .any(|t| t == topics::MAP_UPDATE.suffix)
        {
            let l = latest.clone();
            Some(declare_json_queryable(
                &session,
                &latest_map_key(&robot),
                move |_| {
                    let m = l.lock().unwrap_or_else(|e| e.into_inner());
                    Ok(serde_json::json!({
                        "topic": topics::MAP_UPDATE.suffix,
                        "messages": m.values().cloned().collect::<Vec<_>>(),
                    }))
                },
            )?)
        } else {
            None
        };
        let mut ins = std::collections::HashMap::new();
        for s in &cfg.in_topics {
            ins.insert(s.clone(), find(s)?.inbound(bus)?);
        }

        // One subscriber on the whole robot prefix, remote origin only (our own
        // puts are local): allowed topics are forwarded, the rest refused.
        let prefix = format!("hipponav/{robot}/");
        let st = stats.clone();
        let out_set: std::collections::HashSet<String> = cfg.out_topics.iter().cloned().collect();
        let inbound = session
            .declare_subscriber(format!("hipponav/{robot}/**"))
            .allowed_origin(Locality::Remote)
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let suffix = key.strip_prefix(&prefix).unwrap_or(key);
                match ins.get(suffix) {
                    Some(route) => match route.deliver(&sample.payload().to_bytes()) {
                        Ok(()) => {
                            st.in_msgs.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e @ BusError::Zenoh(_)) => {
                            st.bad_payloads.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!(key, "bad payload from zenoh: {e}");
                        }
                        Err(e) => {
                            st.errors.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!(key, "publishing locally failed: {e}");
                        }
                    },
                    None => {
                        let n = st.refused.fetch_add(1, Ordering::Relaxed);
                        // Telemetry of this robot from another bridge (a topic we bridge
                        // out) is expected; anything else is worth a (rate-limited) warning.
                        if !out_set.contains(suffix) && (n < 10 || n.is_power_of_two()) {
                            tracing::warn!(
                                key,
                                refused = n + 1,
                                "refused message from zenoh: topic not in the allow-list"
                            );
                        }
                    }
                }
            })
            .wait()
            .map_err(|e| zerr("declaring inbound subscriber", e))?;

        let stop = Arc::new(AtomicBool::new(false));
        let thread = if outs.is_empty() {
            None
        } else {
            let (stop2, st) = (stop.clone(), stats.clone());
            Some(
                std::thread::Builder::new()
                    .name("zenoh-bridge-out".into())
                    .spawn(move || pump(outs, stop2, st))
                    .map_err(|e| BusError::Zenoh(format!("spawning bridge thread: {e}")))?,
            )
        };
        tracing::info!(robot = %robot, out = ?cfg.out_topics, r#in = ?cfg.in_topics, "zenoh bridge running");
        Ok(Bridge {
            stats,
            stop,
            thread,
            _inbound: Some(inbound),
            _latest: latest_q,
            session,
        })
    }

    pub fn stats(&self) -> &BridgeStats {
        &self.stats
    }

    /// The bridge's Zenoh session (e.g. to declare a queryable on it).
    pub fn session(&self) -> &Session {
        &self.session
    }

    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(s) = self._inbound.take() {
            let _ = s.undeclare().wait();
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn pump(outs: Vec<Box<dyn OutRoute>>, stop: Arc<AtomicBool>, stats: Arc<BridgeStats>) {
    let waitables: Vec<&dyn Waitable> = outs.iter().map(|o| o.waitable()).collect();
    while !stop.load(Ordering::Relaxed) {
        // Wakes on data, and every 100 ms to look at the stop flag.
        if let Err(e) = wait_any(&waitables, Duration::from_millis(100)) {
            tracing::warn!("bridge wait failed: {e}");
            std::thread::sleep(Duration::from_millis(100));
        }
        for o in &outs {
            o.pump(&stats);
        }
    }
}

trait Route: Sync {
    fn suffix(&self) -> &'static str;
    fn out(
        &self,
        bus: &Bus,
        session: &Session,
        latch: Option<Latest>,
    ) -> Result<Box<dyn OutRoute>, BusError>;
    fn inbound(&self, bus: &Bus) -> Result<Box<dyn InRoute>, BusError>;
}

trait OutRoute: Send {
    /// Forwards everything waiting, counting into `stats`.
    fn pump(&self, stats: &BridgeStats);
    fn waitable(&self) -> &dyn Waitable;
}

trait InRoute: Send + Sync {
    fn deliver(&self, payload: &[u8]) -> Result<(), BusError>;
}

struct R<T>(Topic<T>);

struct Out<T: Message> {
    suffix: &'static str,
    sub: Subscriber<T>,
    publisher: zenoh::pubsub::Publisher<'static>,
    latch: Option<Latest>,
}

struct In<T: Message> {
    suffix: &'static str,
    publisher: Publisher<T>,
}

impl<T: Message> Route for R<T> {
    fn suffix(&self) -> &'static str {
        self.0.suffix
    }
    fn out(
        &self,
        bus: &Bus,
        session: &Session,
        latch: Option<Latest>,
    ) -> Result<Box<dyn OutRoute>, BusError> {
        let key = self.0.name(bus.robot());
        let publisher = session
            .declare_publisher(key.clone())
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| zerr(&format!("declaring publisher {key}"), e))?;
        Ok(Box::new(Out {
            suffix: self.0.suffix,
            sub: bus.subscriber(self.0)?,
            publisher,
            latch,
        }))
    }
    fn inbound(&self, bus: &Bus) -> Result<Box<dyn InRoute>, BusError> {
        Ok(Box::new(In {
            suffix: self.0.suffix,
            publisher: bus.publisher(self.0)?,
        }))
    }
}

impl<T: Message> OutRoute for Out<T> {
    fn pump(&self, stats: &BridgeStats) {
        loop {
            let m = match self.sub.try_recv() {
                Ok(Some(m)) => m,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(topic = self.suffix, "local receive failed: {e}");
                    stats.errors.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            };
            // Count before the put: a remote that sees the message sees the count.
            stats.out_msgs.fetch_add(1, Ordering::Relaxed);
            let r = encode(self.suffix, &m).and_then(|b| {
                if let Some(l) = &self.latch {
                    latch(l, &b);
                }
                self.publisher.put(b).wait().map_err(|e| zerr("put", e))
            });
            if let Err(e) = r {
                stats.out_msgs.fetch_sub(1, Ordering::Relaxed);
                stats.errors.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(topic = self.suffix, "forwarding to zenoh failed: {e}");
            }
        }
    }
    fn waitable(&self) -> &dyn Waitable {
        &self.sub
    }
}

/// Keeps `envelope` if it is the newest (by seq) for its cell (`msg.position`).
fn latch(l: &Latest, envelope: &[u8]) {
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(envelope) else {
        return;
    };
    let (Some(cell), Some(seq)) = (v["msg"]["position"].as_u64(), v["msg"]["seq"].as_u64()) else {
        return;
    };
    let mut m = l.lock().unwrap_or_else(|e| e.into_inner());
    let newer = m
        .get(&cell)
        .and_then(|old| old["msg"]["seq"].as_u64())
        .is_none_or(|old| seq >= old);
    if newer {
        m.insert(cell, v);
    }
}

impl<T: Message> InRoute for In<T> {
    fn deliver(&self, payload: &[u8]) -> Result<(), BusError> {
        let m: T = decode(self.suffix, payload)?;
        self.publisher.send(&m)
    }
}

static TOPICS: &[&dyn Route] = &[
    &R(topics::CORE_INJECT),
    &R(topics::CORE_GRANT),
    &R(topics::CORE_SPIKES),
    &R(topics::CORE_REACHED),
    &R(topics::CORE_WEIGHTS),
    &R(topics::ROBOT_CMD),
    &R(topics::ROBOT_REPLY),
    &R(topics::ROBOT_POSE),
    &R(topics::ROBOT_HEALTH),
    &R(topics::MAP_UPDATE),
    &R(topics::MAP_CHECKPOINT),
    &R(topics::MAP_ACK),
    &R(topics::STATUS),
];
