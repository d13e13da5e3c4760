//! One ROS 2 node on a Zenoh session: its `NN` liveliness token, publishers with
//! `MP` tokens, the attachment on every sample, and a publication cache for
//! TRANSIENT_LOCAL topics.
//!
//! The session is a Zenoh *client* of the ROS 2 router (`rmw_zenohd`, by default
//! `tcp/localhost:7447`): it never listens, so it cannot take the router's port,
//! and it fails at start, saying so, when no router answers.
use crate::msg::{unix_ns, RosMessage};
use crate::names::{self, Durability, NodeName, Qos};
use crate::wire;
use crate::{Result, Ros2Error};
use std::marker::PhantomData;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::Duration;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::{CongestionControl, Reliability};
use zenoh::{Session, Wait};
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

/// Period of the heartbeat a RELIABLE + TRANSIENT_LOCAL publisher sends so
/// subscribers detect lost samples (rmw_zenoh uses the same 500 ms, sporadic).
const MISS_DETECTION_HEARTBEAT: Duration = Duration::from_millis(500);

/// How long opening the session waits for the router.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

fn zerr(what: impl Into<String>, e: impl std::fmt::Display) -> Ros2Error {
    Ros2Error::Zenoh {
        what: what.into(),
        msg: e.to_string(),
    }
}

/// Where and as whom to join the ROS 2 graph.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeConfig {
    pub domain: u32,
    /// Zenoh endpoint of the ROS 2 router, e.g. `tcp/localhost:7447`.
    pub router: String,
    /// Node namespace (`/` for the root).
    pub namespace: String,
    pub name: String,
}

/// A ROS 2 node. Drop it (or the process) and its tokens disappear from the graph.
pub struct Node {
    session: Session,
    name: NodeName,
    _token: LivelinessToken,
    next_entity: u32,
}

impl Node {
    /// Connects to the router and announces the node.
    pub fn open(cfg: &NodeConfig) -> Result<Node> {
        names::validate_domain_id(cfg.domain)?;
        names::validate_token("node name", &cfg.name)?;
        if cfg.namespace != "/" {
            names::normalize_prefix(&cfg.namespace)?;
        }
        if !cfg.router.contains('/') {
            return Err(Ros2Error::Config {
                field: "router",
                msg: format!(
                    "{:?}: expected a Zenoh endpoint such as tcp/localhost:7447",
                    cfg.router
                ),
            });
        }
        let mut c = zenoh::Config::default();
        let set = |c: &mut zenoh::Config, k: &str, v: String| {
            c.insert_json5(k, &v)
                .map_err(|e| zerr(format!("zenoh config {k} = {v}"), e))
        };
        set(&mut c, "mode", "\"client\"".into())?;
        set(&mut c, "connect/endpoints", format!("[{:?}]", cfg.router))?;
        set(&mut c, "listen/endpoints", "[]".into())?;
        set(&mut c, "scouting/multicast/enabled", "false".into())?;
        set(
            &mut c,
            "connect/timeout_ms",
            CONNECT_TIMEOUT.as_millis().to_string(),
        )?;
        set(&mut c, "connect/exit_on_failure", "true".into())?;
        let session = zenoh::open(c).wait().map_err(|e| {
            zerr(
                format!(
                    "cannot reach the ROS 2 router at {} (is `ros2 run rmw_zenoh_cpp rmw_zenohd` running there?)",
                    cfg.router
                ),
                e,
            )
        })?;
        let name = NodeName {
            domain: cfg.domain,
            zid: session.zid().to_string(),
            node_id: 0,
            namespace: cfg.namespace.clone(),
            name: cfg.name.clone(),
        };
        let token = session
            .liveliness()
            .declare_token(name.node_token())
            .wait()
            .map_err(|e| zerr(format!("declaring node token {}", name.node_token()), e))?;
        Ok(Node {
            session,
            name,
            _token: token,
            next_entity: 1,
        })
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    pub fn name(&self) -> &NodeName {
        &self.name
    }

    /// A publisher of `T` on the fully qualified `topic` (e.g. `/hipponav/r1/map`).
    pub fn publisher<T: RosMessage>(&mut self, topic: &str, qos: Qos) -> Result<Publisher<T>> {
        for t in topic.trim_matches('/').split('/') {
            names::validate_token("topic", t)?;
        }
        let dds = T::dds_name();
        let key = names::topic_keyexpr(self.name.domain, topic, &dds, T::HASH);
        let id = self.next_entity;
        self.next_entity += 1;
        let token_key = self.name.publisher_token(id, topic, &dds, T::HASH, &qos);
        let mut b = self
            .session
            .declare_publisher(key.clone())
            .reliability(Reliability::Reliable)
            .congestion_control(CongestionControl::Drop)
            .advanced();
        if qos.durability == Durability::TransientLocal {
            b = b
                .cache(CacheConfig::default().max_samples(qos.depth))
                .publisher_detection()
                .sample_miss_detection(
                    MissDetectionConfig::default().sporadic_heartbeat(MISS_DETECTION_HEARTBEAT),
                );
        }
        let publisher = b
            .wait()
            .map_err(|e| zerr(format!("declaring publisher {key}"), e))?;
        let token = self
            .session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(|e| zerr(format!("declaring publisher token {token_key}"), e))?;
        Ok(Publisher {
            publisher,
            _token: token,
            gid: wire::gid_of_token(&token_key),
            key,
            token_key,
            seq: AtomicI64::new(1),
            _t: PhantomData,
        })
    }
}

/// A ROS 2 publisher of `T`.
pub struct Publisher<T> {
    publisher: AdvancedPublisher<'static>,
    _token: LivelinessToken,
    gid: [u8; 16],
    key: String,
    token_key: String,
    /// Next sequence number (rmw_zenoh starts at 1).
    seq: AtomicI64,
    _t: PhantomData<fn(T)>,
}

impl<T: RosMessage> Publisher<T> {
    /// CDR-encodes `msg` and puts it with the attachment.
    pub fn publish(&self, msg: &T) -> Result<()> {
        let payload = wire::cdr_le(T::TYPE, msg)?;
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        let att = wire::attachment(seq, unix_ns(), &self.gid);
        self.publisher
            .put(payload)
            .attachment(att)
            .wait()
            .map_err(|e| zerr(format!("put on {}", self.key), e))
    }

    /// The data key expression.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The `MP` liveliness token key expression.
    pub fn token(&self) -> &str {
        &self.token_key
    }

    pub fn gid(&self) -> [u8; 16] {
        self.gid
    }
}
