//! Typed publish/subscribe for hipponav: iceoryx2 shared memory between local
//! processes, an in-memory broker for unit tests, and a Zenoh bridge ([`zenoh`])
//! for remote peers.
//!
//! # Usage
//!
//! ```
//! use bus::{Bus, MemHub};
//! use protocol::{topics, Grant, Reached};
//! use std::time::Duration;
//!
//! # fn main() -> Result<(), bus::BusError> {
//! // Unit tests: an in-process hub. Services use `Bus::iceoryx2("r1", "spiking-core")?`
//! // instead; the rest of the code is the same.
//! let hub = MemHub::new();
//! let planner = Bus::in_memory("r1", &hub);
//! let core = Bus::in_memory("r1", &hub);
//!
//! // Create subscribers before the peer publishes: a subscriber only sees
//! // messages sent after it exists (no history).
//! let grants = core.subscriber(topics::CORE_GRANT)?;
//! let reached = planner.subscriber(topics::CORE_REACHED)?;
//! let grant_pub = planner.publisher(topics::CORE_GRANT)?;
//! let reached_pub = core.publisher(topics::CORE_REACHED)?;
//!
//! grant_pub.send(&Grant { seq: 1, until: 63, ..Default::default() })?;
//! let g = grants.recv_timeout(Duration::from_secs(1))?.expect("grant");
//! reached_pub.send(&Reached { seq: g.seq, tick: g.until, ..Default::default() })?;
//! assert_eq!(reached.recv_timeout(Duration::from_secs(1))?.map(|r| r.tick), Some(63));
//!
//! // Planner side of a lockstep grant: wait on spikes *and* reached, drain the
//! // spikes at every wake-up (so the core never blocks on a full queue), and once
//! // more after Reached (every spike ≤ T was queued before it).
//! let spikes = planner.subscriber(topics::CORE_SPIKES)?;
//! let mut got = Vec::new();
//! grant_pub.send(&Grant { seq: 2, until: 126, ..Default::default() })?;
//! # let g = grants.recv_timeout(Duration::from_secs(1))?.expect("grant");
//! # reached_pub.send(&Reached { seq: g.seq, tick: g.until, ..Default::default() })?;
//! let r = loop {
//!     if !bus::wait_any(&[&spikes, &reached], Duration::from_secs(5))? {
//!         panic!("core did not answer"); // a real planner reports an error
//!     }
//!     if let Some(r) = reached.try_recv()? {
//!         spikes.drain_into(&mut got)?;
//!         break r;
//!     }
//!     spikes.drain_into(&mut got)?;
//! };
//! assert_eq!(r.tick, 126);
//! # Ok(())
//! # }
//! ```
//!
//! # Semantics (both backends)
//!
//! * Topic names are `protocol::Topic::name(robot)` = `hipponav/<robot>/<suffix>`,
//!   used as iceoryx2 service name and Zenoh key expression.
//! * Every subscriber has its own bounded queue, sized by [`BusConfig::buffer_for`]
//!   (≈ 128 KiB per subscriber, 16..=512 messages). When a queue is full the
//!   publisher **blocks** (up to [`BusConfig::send_timeout`]) instead of dropping:
//!   the lockstep protocol (all spikes ≤ T, then Reached) must not lose anything.
//!   After the timeout the message is still delivered to every other subscriber
//!   and `send` returns [`BusError::BufferFull`]. A consumer that waits on one topic
//!   while its peer publishes a lot on another (the planner: spikes + reached) must
//!   drain both, e.g. with [`wait_any`].
//! * No history: a subscriber receives what is sent after it was created; use
//!   [`Publisher::wait_for_subscribers`] or a Status handshake at start-up.
//! * A publisher should outlive the reception of its messages: iceoryx2 takes
//!   back the samples of a dropped publisher from subscribers that have not yet
//!   connected to it (they connect on their next receive). Dropping a publisher
//!   therefore waits until [`BusConfig::linger`] (50 ms) after its own creation
//!   and after the newest subscriber it sent to was created (stamped on the
//!   shared board, so one in another process counts too); a subscriber that
//!   polls less often than that can miss the last messages of a publisher that
//!   goes away. A subscriber that left needs no wait.
//! * Observers ([`BusConfig::poll`], `Subscriber::polled`) are not woken per
//!   message: a blocked wait looks at their queues every period instead, so a
//!   publisher pays no wake-up for them and their process is not scheduled per
//!   spike batch.
//! * `recv_timeout` / [`wait_any`] spin on the queue for [`BusConfig::spin`]
//!   (hybrid wait), then block (futex_waitv) on each topic's doorbell, a futex
//!   word on the shared sleepers board that a publisher rings only when a
//!   receiver sleeps: a message wakes the receiver without a polling period.
//!   Timeouts have µs resolution, ending ~70 µs late by default (timer slack),
//!   ~25 µs after [`precise_timeouts`]. `hipponav bench bus` measures both modes
//!   against a pipe and a spinning shared-memory ping-pong.
//! * Direct topics ([`protocol::Topic::direct`]: `core/grant`, `core/reached`):
//!   the first woken (not polled) subscriber reads a direct lane, a ring in
//!   shared memory that the topic's one publisher writes before it sends
//!   through iceoryx2 to the other subscribers (none: no iceoryx2 send). A
//!   round trip between two spinning processes then costs about what
//!   iceoryx2's blackboard does, not what a publish-subscribe sample does.
//!   Same backpressure, no history, same doorbells; a second live publisher's
//!   `send` fails while a reader holds the lane ([`BusConfig::direct_lanes`]).
//! * Every process of one system must use the same [`BusConfig`] limits:
//!   iceoryx2 fixes buffer sizes and port counts when the first process creates a
//!   topic, and a later process asking for more gets a clear [`BusError::Open`].
//! * A topic opened with another message type or layout fails with
//!   [`BusError::IncompatibleType`] (iceoryx2 compares type name, size and
//!   alignment; protocol type names carry the protocol version).
//! * Crashed (SIGKILLed) peers: iceoryx2 resources of dead nodes are removed
//!   when a node is created, when a topic is opened, and when a send is blocked
//!   by a full buffer, so a restarted service reopens its topics.
//! * Garbage from a misbehaving peer: messages are copied out of shared memory as
//!   plain data. Every [`Message`] type must be valid for any bit pattern (only
//!   integers, floats and arrays of them; no `bool`, Rust `enum`, `char` or
//!   references). The protocol types are: codes travel as raw integers decoded
//!   with `TryFrom` (error names the field), `FixedVec`/`FixedStr` clamp a corrupt
//!   length and show invalid UTF-8 lossily. So a receiver never crashes on them.
//! * iceoryx2 does not install signal handlers here (services use their own).
//! * Ports are `Send + Sync` (iceoryx2's thread-safe service flavour), [`Bus`] is
//!   `Clone + Send + Sync`.
use serde::{de::DeserializeOwned, Serialize};
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// This process's blocking receives on iceoryx2 so far: how many found their
/// message while spinning, how many slept in the kernel, and the time slept;
/// and how many of its subscribers took a direct lane; for an observer, how
/// often it gave way to the loop processes ([`BusConfig::poll`]). What a hybrid
/// wait's spin budget buys, measured (the planner and the core report it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct WaitStats {
    pub spin_hits: u64,
    pub sleeps: u64,
    pub slept_us: u64,
    pub direct_readers: u64,
    pub courtesy_yields: u64,
}

pub fn wait_stats() -> WaitStats {
    use std::sync::atomic::Ordering::Relaxed;
    WaitStats {
        spin_hits: ipc::SPIN_HITS.load(Relaxed),
        sleeps: ipc::SLEEPS.load(Relaxed),
        slept_us: ipc::SLEEP_NS.load(Relaxed) / 1000,
        direct_readers: ipc::DIRECT_READERS.load(Relaxed),
        courtesy_yields: ipc::COURTESY_YIELDS.load(Relaxed),
    }
}

pub mod heartbeat;
mod ipc;
pub use futex::stop_waits;
pub use ipc::Stamp;
pub use ipc::ROOT as IPC_ROOT;
mod futex;
mod lane;
mod mem;
pub mod shm;
mod sleepers;
pub mod trace;
pub mod zenoh;

pub use mem::MemHub;
pub use protocol::Topic;

/// The host's monotonic clock in ns: the clock of [`Stamp`]s.
pub fn stamp_now() -> Stamp {
    sleepers::mono_ns()
}

/// A payload that can travel on the bus. Blanket-implemented; see the crate docs
/// for the "any bit pattern is valid" requirement.
pub trait Message:
    Copy
    + Debug
    + Send
    + Sync
    + Serialize
    + DeserializeOwned
    + iceoryx2::prelude::ZeroCopySend
    + 'static
{
}
impl<T> Message for T where
    T: Copy
        + Debug
        + Send
        + Sync
        + Serialize
        + DeserializeOwned
        + iceoryx2::prelude::ZeroCopySend
        + 'static
{
}

/// iceoryx2 type name of `T` (e.g. `hipponav.v1.SpikeBatch`).
pub fn type_name<T: Message>() -> String {
    // SAFETY: only reads the name; the layout guarantee is the type's own business.
    unsafe { <T as iceoryx2::prelude::ZeroCopySend>::type_name() }.to_string()
}

/// Everything that can go wrong on the bus; every variant names the topic or
/// object involved.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    #[error("invalid robot id: {0}")]
    InvalidRobotId(String),
    #[error("invalid name {name:?}: {detail}")]
    InvalidName { name: String, detail: String },
    #[error("iceoryx2 node: {0}")]
    Node(String),
    #[error("topic {topic}: message type {type_name} does not match: {detail}")]
    IncompatibleType {
        topic: String,
        type_name: String,
        detail: String,
    },
    #[error("topic {topic}: cannot open: {detail}")]
    Open { topic: String, detail: String },
    #[error("topic {topic}: cannot create port: {detail}")]
    Port { topic: String, detail: String },
    #[error("topic {topic}: send failed: {detail}")]
    Send { topic: String, detail: String },
    #[error("topic {topic}: a subscriber did not drain its buffer within {waited:?}: {detail}")]
    BufferFull {
        topic: String,
        waited: Duration,
        detail: String,
    },
    #[error("topic {topic}: receive failed: {detail}")]
    Receive { topic: String, detail: String },
    #[error("unsupported: {0}")]
    Unsupported(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Limits and behaviour shared by all processes of one system.
#[derive(Debug, Clone, PartialEq)]
pub struct BusConfig {
    /// Memory budget of one subscriber queue; the capacity in messages is this
    /// divided by the message size, clamped to `min_buffer..=max_buffer`.
    pub buffer_bytes: usize,
    pub min_buffer: usize,
    pub max_buffer: usize,
    /// Most subscribers / publishers / processes per topic.
    pub max_subscribers: usize,
    pub max_publishers: usize,
    pub max_nodes: usize,
    /// How long `send` blocks on a full subscriber queue before reporting
    /// [`BusError::BufferFull`].
    pub send_timeout: Duration,
    /// How long dropping an iceoryx2 publisher waits after its last send, so that
    /// subscribers woken by it can still connect and fetch the last messages
    /// (iceoryx2 reclaims a dropped publisher's samples otherwise).
    pub linger: Duration,
    /// How long a publisher's first send waits for the subscribers older than it
    /// to connect (they do on their next receive; until then a burst longer than
    /// a queue would be lost for them).
    pub connect_wait: Duration,
    /// iceoryx2 resource prefix (isolates test runs on one host). Default: the
    /// `HIPPONAV_BUS_PREFIX` environment variable, else iceoryx2's default.
    pub prefix: Option<String>,
    /// Hybrid wait: how long a blocking receive (`recv_timeout`, [`wait_any`])
    /// spins on its queue before it sleeps in the kernel. A spinning receiver
    /// sees a message in well under a µs, a sleeping one only after the kernel
    /// wakes it (tens of µs on a virtual machine with idle cores); the price is a
    /// core kept busy for up to this long per wait. Default: the
    /// `HIPPONAV_BUS_SPIN_US` environment variable, else [`DEFAULT_SPIN`].
    pub spin: Duration,
    /// Observers: a blocked receive looks at its queues this often instead of
    /// asking publishers for a wake-up (`None`: woken by every message). A
    /// publisher then pays no wake-up syscall for this receiver and its process is
    /// not scheduled once per message; the price is up to this much latency.
    /// Set for map-store, viewer, recorder and bridges (`Service::observer_bus`).
    /// Such a process also gives way while it works through a backlog: every
    /// 50 µs a receive yields the CPU, so a loop process spinning beside it (at
    /// SCHED_IDLE in a launch, the observer runs only when picked) gets it back
    /// at once instead of at the next scheduler tick.
    pub poll: Option<Duration>,
    /// Whether a woken subscriber of a direct topic takes its lane
    /// ([`Bus::publisher_as`], lane.rs in this crate). Publishers always serve a
    /// lane that has a reader, so processes may differ in this. Default: on,
    /// unless the `HIPPONAV_BUS_DIRECT` environment variable is `0` (to
    /// compare, or to rule the lanes out).
    pub direct_lanes: bool,
}

/// [`BusConfig::poll`] of the observer processes: far below anything a viewer
/// or a store must react to, far above the ~20 µs spacing of spike batches.
pub const OBSERVER_POLL: Duration = Duration::from_millis(2);

/// Spin budget of a blocking receive unless configured: covers the reply time
/// of a peer that answers at once (a lockstep grant over a few ticks, a robot
/// simulator), not the ms-long waits of the real-time clock. See docs/NOTES.md
/// ("bus latency") for the measurements behind it.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(DEFAULT_SPIN_US);
const DEFAULT_SPIN_US: u64 = 100;

/// The spin budget from `HIPPONAV_BUS_SPIN_US` (µs), else [`DEFAULT_SPIN`].
pub fn spin_from_env() -> Result<Duration, String> {
    match std::env::var("HIPPONAV_BUS_SPIN_US") {
        Ok(v) if !v.trim().is_empty() => v
            .trim()
            .parse::<u64>()
            .map(Duration::from_micros)
            .map_err(|e| format!("HIPPONAV_BUS_SPIN_US={v:?}: expected whole microseconds ({e})")),
        _ => Ok(DEFAULT_SPIN),
    }
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            buffer_bytes: 1 << 17,
            min_buffer: 16,
            max_buffer: 512,
            // The status topic has the most ports: every service's status
            // publisher (its heartbeats share it), the bridge's, and watchers (planner, launcher,
            // bridge): 8 was too few for a launch with the Zenoh bridge, 16 for one
            // with the viewer and spinnaker-link + board-emu.
            max_subscribers: 16,
            max_publishers: 32,
            max_nodes: 32,
            // Longer than the launcher's watchdog (3 s in the shipped manifests): a
            // subscriber that hangs with a full queue is killed and cleaned up
            // before its publisher gives up. At 2 s a SIGSTOPped map-store made
            // spiking-core fail the run (chaos, docs/NOTES.md "Restarts beyond sim-6x6").
            send_timeout: Duration::from_secs(5),
            linger: Duration::from_millis(50),
            connect_wait: Duration::from_millis(50),
            prefix: std::env::var("HIPPONAV_BUS_PREFIX")
                .ok()
                .filter(|s| !s.is_empty()),
            // A malformed value is reported by the services' CLI (CommonArgs), which
            // parses the same variable; here it must not stop a test or a tool.
            spin: spin_from_env().unwrap_or(DEFAULT_SPIN),
            poll: None,
            direct_lanes: std::env::var("HIPPONAV_BUS_DIRECT").map_or(true, |v| v.trim() != "0"),
        }
    }
}

impl BusConfig {
    /// Queue capacity (messages) of a subscriber of `T`.
    pub fn buffer_for<T>(&self) -> usize {
        let size = std::mem::size_of::<T>().max(1);
        (self.buffer_bytes / size).clamp(
            self.min_buffer.max(1),
            self.max_buffer.max(self.min_buffer.max(1)),
        )
    }
}

/// Which transport a [`Bus`] uses.
#[derive(Clone)]
pub enum Backend {
    Iceoryx2,
    InMemory(MemHub),
}

#[derive(Clone)]
enum Inner {
    Ipc(ipc::IpcNode),
    Mem(MemHub),
}

/// A process's (or test's) handle on the bus, bound to one robot id.
#[derive(Clone)]
pub struct Bus {
    robot: String,
    config: BusConfig,
    inner: Inner,
}

impl Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let backend = match &self.inner {
            Inner::Ipc(n) => format!("iceoryx2 node {:?}", n.name),
            Inner::Mem(_) => "in-memory".to_string(),
        };
        f.debug_struct("Bus")
            .field("robot", &self.robot)
            .field("backend", &backend)
            .finish()
    }
}

impl Bus {
    /// iceoryx2 shared memory with default limits. `node_name` shows in iceoryx2
    /// tools (use the service name).
    pub fn iceoryx2(robot: &str, node_name: &str) -> Result<Bus, BusError> {
        Self::iceoryx2_with(robot, node_name, BusConfig::default())
    }

    pub fn iceoryx2_with(robot: &str, node_name: &str, config: BusConfig) -> Result<Bus, BusError> {
        protocol::validate_robot_id(robot).map_err(BusError::InvalidRobotId)?;
        let node = ipc::IpcNode::new(node_name, &config)?;
        trace::set_node(node_name);
        Ok(Bus {
            robot: robot.to_string(),
            config,
            inner: Inner::Ipc(node),
        })
    }

    /// In-process broker (unit tests). An invalid robot id is reported by the
    /// first `publisher`/`subscriber` call.
    pub fn in_memory(robot: &str, hub: &MemHub) -> Bus {
        Self::in_memory_with(robot, hub, BusConfig::default())
    }

    pub fn in_memory_with(robot: &str, hub: &MemHub, config: BusConfig) -> Bus {
        Bus {
            robot: robot.to_string(),
            config,
            inner: Inner::Mem(hub.clone()),
        }
    }

    /// Either backend, e.g. from a CLI flag.
    pub fn new(
        backend: Backend,
        robot: &str,
        node_name: &str,
        config: BusConfig,
    ) -> Result<Bus, BusError> {
        match backend {
            Backend::Iceoryx2 => Self::iceoryx2_with(robot, node_name, config),
            Backend::InMemory(h) => Ok(Self::in_memory_with(robot, &h, config)),
        }
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    pub fn config(&self) -> &BusConfig {
        &self.config
    }

    pub fn is_iceoryx2(&self) -> bool {
        matches!(self.inner, Inner::Ipc(_))
    }

    /// Full topic name for this robot (`hipponav/<robot>/<suffix>`).
    pub fn topic_name<T>(&self, topic: Topic<T>) -> String {
        topic.name(&self.robot)
    }

    fn check(&self) -> Result<(), BusError> {
        protocol::validate_robot_id(&self.robot).map_err(BusError::InvalidRobotId)
    }

    pub fn publisher<T: Message>(&self, topic: Topic<T>) -> Result<Publisher<T>, BusError> {
        self.publisher_as(&topic.name(&self.robot), topic.direct)
    }

    pub fn subscriber<T: Message>(&self, topic: Topic<T>) -> Result<Subscriber<T>, BusError> {
        self.subscriber_as(&topic.name(&self.robot), topic.direct)
    }

    /// Publisher on an arbitrary full topic name (benchmarks, tools).
    pub fn publisher_named<T: Message>(&self, name: &str) -> Result<Publisher<T>, BusError> {
        self.publisher_as(name, false)
    }

    /// Subscriber on an arbitrary full topic name (benchmarks, tools).
    pub fn subscriber_named<T: Message>(&self, name: &str) -> Result<Subscriber<T>, BusError> {
        self.subscriber_as(name, false)
    }

    /// Publisher on a full topic name; `direct`: the topic has one publisher
    /// and one waiting reader, served through a direct lane on iceoryx2
    /// ([`protocol::Topic::direct`]). Every process must agree on it per topic.
    pub fn publisher_as<T: Message>(
        &self,
        name: &str,
        direct: bool,
    ) -> Result<Publisher<T>, BusError> {
        self.check()?;
        let inner = match &self.inner {
            Inner::Ipc(n) => {
                PubInner::Ipc(Box::new(ipc::IpcPub::new(n, name, &self.config, direct)?))
            }
            Inner::Mem(h) => PubInner::Mem(mem::MemPub::new(h, name, self.config.send_timeout)?),
        };
        Ok(Publisher {
            topic: name.to_string(),
            tap: trace::Tap::new(name),
            inner,
        })
    }

    /// Subscriber on a full topic name; see [`Bus::publisher_as`] for `direct`.
    pub fn subscriber_as<T: Message>(
        &self,
        name: &str,
        direct: bool,
    ) -> Result<Subscriber<T>, BusError> {
        self.check()?;
        let inner = match &self.inner {
            Inner::Ipc(n) => {
                SubInner::Ipc(Box::new(ipc::IpcSub::new(n, name, &self.config, direct)?))
            }
            Inner::Mem(h) => {
                SubInner::Mem(mem::MemSub::new(h, name, self.config.buffer_for::<T>())?)
            }
        };
        let tap = trace::Tap::new(name);
        tap.stamp(b'C');
        Ok(Subscriber {
            topic: name.to_string(),
            tap,
            inner,
        })
    }

    /// Removes iceoryx2 resources of dead processes now; returns (cleaned, failed).
    /// Happens automatically at node creation, topic open and blocked sends.
    pub fn cleanup_dead_nodes(&self) -> (u64, u64) {
        match &self.inner {
            Inner::Ipc(n) => n.cleanup_dead_nodes(),
            Inner::Mem(_) => (0, 0),
        }
    }
}

enum PubInner<T: Message> {
    // Boxed: iceoryx2 ports are ~1.5 KB; keeps Publisher cheap to move.
    Ipc(Box<ipc::IpcPub<T>>),
    Mem(mem::MemPub<T>),
}

/// Sends messages of type `T` on one topic.
pub struct Publisher<T: Message> {
    topic: String,
    tap: trace::Tap,
    inner: PubInner<T>,
}

impl<T: Message> Publisher<T> {
    /// Make the first send wait (at most [`BusConfig::connect_wait`]) until every
    /// subscriber older than this publisher has connected to it. Until a
    /// subscriber's next receive iceoryx2 applies no backpressure for it, so a
    /// burst longer than its queue, sent before it looked again, is lost for it:
    /// for publishers whose first messages may be such a burst (a restarted
    /// core's spikes and weight chunks). The in-memory bus has no such gap.
    pub fn bursting(mut self) -> Self {
        if let PubInner::Ipc(p) = &mut self.inner {
            p.await_older_subscribers();
        }
        self
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// A [`bursting`](Self::bursting) publisher's wait for its older
    /// subscribers, done now rather than at the first send: for a sender on a
    /// clock (the real-time core), whose first send must not wait. It counts as
    /// a send for the queue guard (one message's room less, never more).
    pub fn connect_subscribers_now(&self) {
        if let PubInner::Ipc(p) = &self.inner {
            p.await_subscribers();
        }
    }

    /// Copies `msg` into a loaned shared-memory sample and delivers it to every
    /// subscriber (blocking while one's queue is full, see the crate docs).
    pub fn send(&self, msg: &T) -> Result<(), BusError> {
        self.tap.stamp(b'S');
        match &self.inner {
            PubInner::Ipc(p) => p.send(msg),
            PubInner::Mem(p) => p.send(msg),
        }
    }

    /// Builds the message where the subscribers will read it, writing only what
    /// `f` writes: on iceoryx2 `f` gets the loaned shared-memory sample as it is
    /// (bytes of an earlier message, or zeros), not a default. So `f` must set
    /// every field the receivers read, and the length of every `FixedVec` /
    /// `FixedStr` (`clear` then `push`/`extend_from_slice`, or `set`); items past
    /// a length are never read. A spike batch of 3 neurons writes 28 of its 272
    /// bytes, a checkpoint its JSON, not 60 KiB. When `f` fails, nothing is sent
    /// and its error is returned inside `Ok`.
    pub fn send_in_place<R, E>(
        &self,
        f: impl FnOnce(&mut T) -> Result<R, E>,
    ) -> Result<Result<R, E>, BusError>
    where
        T: Default,
    {
        self.tap.stamp(b'S');
        match &self.inner {
            PubInner::Ipc(p) => p.send_in_place(f),
            PubInner::Mem(p) => {
                let mut m = T::default();
                match f(&mut m) {
                    Ok(r) => p.send(&m).map(|()| Ok(r)),
                    Err(e) => Ok(Err(e)),
                }
            }
        }
    }

    /// Holds back the doorbell of the sends that follow (`true`) until it is
    /// released (`false`), which rings once for all of them: a receiver asleep
    /// wakes once and finds them all, instead of waking (and, on a shared CPU,
    /// preempting the sender) per message. The in-memory bus notifies per send
    /// as before. Release it on every path: a held ring leaves a sleeping
    /// receiver to its recheck (50 ms).
    pub fn hold_rings(&self, hold: bool) {
        if let PubInner::Ipc(p) = &self.inner {
            p.hold_rings(hold);
        }
    }

    /// Subscribers currently connected to the topic (all processes).
    pub fn subscriber_count(&self) -> usize {
        match &self.inner {
            PubInner::Ipc(p) => p.subscribers(),
            PubInner::Mem(p) => p.subscribers(),
        }
    }

    /// Waits until at least `n` subscribers exist (start-up handshake); false on timeout.
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.subscriber_count() >= n {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            // Start-up only, not a hot path.
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

enum SubInner<T: Message> {
    Ipc(Box<ipc::IpcSub<T>>),
    Mem(mem::MemSub<T>),
}

/// Receives messages of type `T` from one topic.
pub struct Subscriber<T: Message> {
    topic: String,
    tap: trace::Tap,
    inner: SubInner<T>,
}

impl<T: Message> Subscriber<T> {
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Do not wake this receiver per message: a blocked wait on it looks at the
    /// queue at least every `period` instead ([`BusConfig::poll`] for one
    /// subscriber). For a topic drained beside another that ends the wait (the
    /// planner's spike batches, read in full when the core's Reached arrives):
    /// the publisher then pays no wake-up syscall per message, and its messages
    /// do not end the spinning part of a hybrid wait. The in-memory bus ignores
    /// it (its wake-ups cost no syscall).
    pub fn polled(mut self, period: Duration) -> Self {
        if let SubInner::Ipc(s) = &mut self.inner {
            s.set_poll(Some(period));
        }
        self
    }

    /// The next message, if any, without blocking.
    pub fn try_recv(&self) -> Result<Option<T>, BusError> {
        self.try_recv_with(|m| *m)
    }

    /// The next message, waiting at most `d` (wakes as soon as one arrives).
    pub fn recv_timeout(&self, d: Duration) -> Result<Option<T>, BusError> {
        self.recv_timeout_with(d, |m| *m)
    }

    /// Like [`try_recv`](Self::try_recv) but looks at the message where it lies
    /// (shared memory) instead of copying it out.
    pub fn try_recv_with<R>(&self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, BusError> {
        let r = match &self.inner {
            SubInner::Ipc(s) => s.try_recv_with(f),
            SubInner::Mem(s) => Ok(s.try_recv()?.map(|m| f(&m))),
        };
        self.taken(r)
    }

    /// Like [`try_recv_with`](Self::try_recv_with), also handing `f` the
    /// message's [`Stamp`]: when its publisher sent it, on the host's monotonic
    /// clock, so messages of several topics can be put in the order they were
    /// sent (the recorder does). 0 where the transport carries none (Zenoh, a
    /// direct lane).
    pub fn try_recv_stamped_with<R>(
        &self,
        f: impl FnOnce(&T, Stamp) -> R,
    ) -> Result<Option<R>, BusError> {
        let r = match &self.inner {
            SubInner::Ipc(s) => s.try_recv_stamped_with(f),
            SubInner::Mem(s) => Ok(s.try_recv_stamped()?.map(|(t, m)| f(&m, t))),
        };
        self.taken(r)
    }

    #[inline]
    fn taken<R>(&self, r: Result<Option<R>, BusError>) -> Result<Option<R>, BusError> {
        if let Ok(Some(_)) = &r {
            self.tap.stamp(b'R');
        }
        r
    }

    pub fn recv_timeout_with<R>(
        &self,
        d: Duration,
        f: impl FnOnce(&T) -> R,
    ) -> Result<Option<R>, BusError> {
        self.tap.stamp(b'w');
        let r = match &self.inner {
            SubInner::Ipc(s) => s.recv_timeout_with(d, f),
            SubInner::Mem(s) => Ok(s.recv_timeout(d)?.map(|m| f(&m))),
        };
        self.taken(r)
    }

    /// Appends every message waiting now to `out`; returns how many.
    pub fn drain_into(&self, out: &mut Vec<T>) -> Result<usize, BusError> {
        let mut n = 0;
        while let Some(m) = self.try_recv()? {
            out.push(m);
            n += 1;
        }
        Ok(n)
    }

    /// Does it read its topic's direct lane ([`Bus::publisher_as`]) rather than a
    /// queue of its own? Always false on the in-memory bus.
    pub fn is_direct(&self) -> bool {
        match &self.inner {
            SubInner::Ipc(s) => s.is_direct(),
            SubInner::Mem(_) => false,
        }
    }

    /// True if a message is waiting.
    pub fn has_data(&self) -> Result<bool, BusError> {
        match &self.inner {
            SubInner::Ipc(s) => s.has_data(),
            SubInner::Mem(s) => Ok(s.pending() > 0),
        }
    }
}

/// Something [`wait_any`] can wait on: any [`Subscriber`].
pub trait Waitable: sealed::Sealed {
    #[doc(hidden)]
    fn waiter(&self) -> Waiter<'_>;
}

mod sealed {
    pub trait Sealed {}
    impl<T: crate::Message> Sealed for crate::Subscriber<T> {}
}

#[doc(hidden)]
pub enum Waiter<'a> {
    #[allow(private_interfaces)]
    Ipc(&'a dyn ipc::IpcPending),
    #[allow(private_interfaces)]
    Mem(&'a dyn mem::MemPending),
}

impl<T: Message> Waitable for Subscriber<T> {
    fn waiter(&self) -> Waiter<'_> {
        match &self.inner {
            SubInner::Ipc(s) => Waiter::Ipc(s.as_ref()),
            SubInner::Mem(s) => Waiter::Mem(s),
        }
    }
}

/// A bus namespace (iceoryx2 prefix) of this process alone: `tag`, the pid and
/// a little of the clock (a reused pid does not meet a crashed run's
/// leftovers), ending in `_` so that no other such prefix starts with it and
/// [`remove_domain`] removes exactly its files.
pub fn fresh_prefix(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("{tag}{}x{:x}_", std::process::id(), nanos & 0xfff)
}

/// Removes what a finished bus domain left on disk: iceoryx2's files under
/// /dev/shm and /tmp/iceoryx2 whose names start with `prefix` (its management
/// segment, services and nodes of processes that were killed) and the sleepers
/// board. Call only when no process of the domain runs any more. Leftovers make
/// every later node creation slower: iceoryx2 lists and stats these directories
/// (docs/NOTES.md, "bus latency"). Returns the number of entries removed.
pub fn remove_domain(prefix: &str) -> std::io::Result<usize> {
    if prefix.is_empty() {
        return Ok(0);
    }
    let mut n = 0;
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        n += remove_prefixed(std::path::Path::new(dir), prefix)?;
    }
    Ok(n)
}

/// Removes the bus domains of [`fresh_prefix`]`(tag)` runs, for any of `tags`
/// (one pass over /dev/shm), whose process is gone
/// and whose files directly in /dev/shm are all older than `min_age`: a launcher killed by SIGKILL
/// cannot remove its domain, and its leftovers slow every later node creation on
/// the host (see [`remove_domain`]). Its children die with it (the launcher sets
/// PR_SET_PDEATHSIG), and `min_age` leaves a domain whose owner just died alone
/// while they finish. Returns the prefixes removed.
pub fn sweep_dead_domains(tags: &[&str], min_age: Duration) -> std::io::Result<Vec<String>> {
    let rd = match std::fs::read_dir("/dev/shm") {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(vec![]),
        Err(e) => return Err(e),
    };
    // prefix → (owner pid, newest file time)
    let mut domains: std::collections::BTreeMap<String, (u32, std::time::SystemTime)> =
        Default::default();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some((prefix, pid)) = tags.iter().find_map(|t| fresh_prefix_of(&name, t)) else {
            continue;
        };
        let Ok(t) = e.metadata().and_then(|m| m.modified()) else {
            continue;
        };
        let d = domains
            .entry(prefix.to_string())
            .or_insert((pid, std::time::UNIX_EPOCH));
        d.1 = d.1.max(t);
    }
    let now = std::time::SystemTime::now();
    let mut removed = Vec::new();
    for (prefix, (pid, newest)) in domains {
        let old = now.duration_since(newest).is_ok_and(|a| a >= min_age);
        if old && !process_alive(pid) {
            remove_domain(&prefix)?;
            removed.push(prefix);
        }
    }
    Ok(removed)
}

/// `TAG<pid>x<hex>_` at the start of `name` ([`fresh_prefix`]'s form): the
/// prefix and the pid.
fn fresh_prefix_of<'a>(name: &'a str, tag: &str) -> Option<(&'a str, u32)> {
    let rest = name.strip_prefix(tag)?;
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    let pid: u32 = rest[..digits].parse().ok()?;
    let after = rest[digits..].strip_prefix('x')?;
    let hex = after.bytes().take_while(u8::is_ascii_hexdigit).count();
    if hex == 0 || after.as_bytes().get(hex) != Some(&b'_') {
        return None;
    }
    let len = tag.len() + digits + 1 + hex + 1;
    Some((&name[..len], pid))
}

fn process_alive(pid: u32) -> bool {
    let Ok(p) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if p <= 0 {
        return true; // not a process id: never treat as dead
    }
    // SAFETY: signal 0 only checks that the process exists and may be signalled.
    if unsafe { libc::kill(p, 0) } == 0 {
        return true;
    }
    std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

fn remove_prefixed(dir: &std::path::Path, prefix: &str) -> std::io::Result<usize> {
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut n = 0;
    for e in rd.flatten() {
        let path = e.path();
        let is_dir = e.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if e.file_name().to_string_lossy().starts_with(prefix) {
            let r = if is_dir {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            if r.is_ok() {
                n += 1;
            }
        } else if is_dir {
            n += remove_prefixed(&path, prefix)?;
        }
    }
    Ok(n)
}

/// Lowers the calling thread's timer slack to 1 µs (Linux), so short timeouts
/// of `recv_timeout` / [`wait_any`] end within a few tens of µs instead of
/// ~50-100 µs late. For real-time loops (the core's 1 ms ticks); costs some
/// power, so not applied implicitly.
pub fn precise_timeouts() {
    // SAFETY: PR_SET_TIMERSLACK only changes a per-thread scheduling parameter.
    let r = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1000 as libc::c_ulong, 0, 0, 0) };
    if r != 0 {
        tracing::debug!(
            "PR_SET_TIMERSLACK failed: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// Blocks until one of `subs` has a message (true) or `timeout` passes (false).
/// Does not consume anything: follow with `try_recv` on each. All subscribers
/// must belong to the same backend (and the same [`MemHub`]).
pub fn wait_any(subs: &[&dyn Waitable], timeout: Duration) -> Result<bool, BusError> {
    trace::mark(b'w');
    let r = wait_any_of(subs, timeout);
    trace::mark(b'e');
    r
}

fn wait_any_of(subs: &[&dyn Waitable], timeout: Duration) -> Result<bool, BusError> {
    let mut ipcs = Vec::new();
    let mut mems = Vec::new();
    for s in subs {
        match s.waiter() {
            Waiter::Ipc(i) => ipcs.push(i),
            Waiter::Mem(m) => mems.push(m),
        }
    }
    match (ipcs.is_empty(), mems.is_empty()) {
        (true, true) => Ok(false),
        (false, true) => ipc::wait_any(&ipcs, timeout),
        (true, false) => mem::wait_any(&mems, timeout),
        (false, false) => Err(BusError::Unsupported(
            "wait_any over iceoryx2 and in-memory subscribers at once".into(),
        )),
    }
}

#[cfg(test)]
mod tests;
