//! iceoryx2 backend: one publish-subscribe service per topic for the data; the
//! wake-ups go through futex doorbells on hipponav's sleepers board.
//!
//! * `send` loans a sample in shared memory, writes the message into it, sends
//!   the offset, then, if a receiver of the topic sleeps, rings the topic's
//!   doorbell; receivers block in futex_waitv on their topics' doorbells, so a
//!   wake-up costs one syscall each side, not a polling period, and timeouts
//!   have µs resolution. (iceoryx2's event service did the same with unix
//!   datagrams: a second service per topic and twice the wake-up cost.)
//! * Safe overflow is off: a subscriber's full buffer makes the publisher retry
//!   (spin, then yield/sleep adaptively) up to `send_timeout`, after which the
//!   message is delivered to the others and `send` reports `BufferFull`. Nothing
//!   is dropped silently.
//! * Dead nodes (SIGKILLed processes) are cleaned up when a node is created, when
//!   a service is opened (iceoryx2 defaults), and again before `send` gives up.
use crate::futex::{self, Watch};
use crate::lane::Lane;
use crate::sleepers::{self, Slot};
use crate::{BusConfig, BusError, Message};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::SendError;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::publish_subscribe as ps;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Thread-safe flavour: ports are `Send + Sync`, so services may move them into
/// threads; the cost is an uncontended mutex per operation.
pub(crate) type Svc = ipc_threadsafe::Service;

#[derive(Clone)]
pub(crate) struct IpcNode {
    node: Arc<Mutex<Node<Svc>>>,
    sleepers: Arc<sleepers::Board>,
    prefix: Option<String>,
    pub(crate) name: String,
}

impl IpcNode {
    pub(crate) fn new(node_name: &str, cfg: &BusConfig) -> Result<Self, BusError> {
        // Logging of iceoryx2 itself: warnings and errors only unless IOX2_LOG_LEVEL says otherwise.
        set_log_level_from_env_or(LogLevel::Warn);
        if cfg.poll.is_some() {
            OBSERVER.store(true, Ordering::Relaxed);
        }
        let name = NodeName::new(node_name).map_err(|e| BusError::InvalidName {
            name: node_name.to_string(),
            detail: format!("not a valid iceoryx2 node name: {e:?}"),
        })?;
        // Not Config::global_config(): it looks for a config file and warns on stderr when
        // there is none; hipponav configures iceoryx2 through BusConfig only.
        let mut config = Config::default();
        // iceoryx2 keeps its static service and node files under /tmp/iceoryx2 by
        // default; on a disk-backed /tmp every create/open/fsync of them costs tens
        // of µs and a process start opens ~100 of them. tmpfs makes it cheap
        // (docs/NOTES.md, "bus latency"). HIPPONAV_BUS_ROOT overrides (e.g. to meet
        // iceoryx2's own tools at /tmp/iceoryx2/).
        let root = std::env::var("HIPPONAV_BUS_ROOT")
            .ok()
            .filter(|r| !r.trim().is_empty())
            .unwrap_or_else(|| ROOT.to_string());
        let root = if root.ends_with('/') {
            root
        } else {
            format!("{root}/")
        };
        config
            .global
            .set_root_path(
                &Path::new(root.as_bytes()).map_err(|e| BusError::InvalidName {
                    name: root.clone(),
                    detail: format!("HIPPONAV_BUS_ROOT: not a valid path: {e:?}"),
                })?,
            );
        if let Some(prefix) = &cfg.prefix {
            config.global.prefix =
                FileName::new(prefix.as_bytes()).map_err(|e| BusError::InvalidName {
                    name: prefix.clone(),
                    detail: format!("not a valid iceoryx2 prefix (a file name): {e:?}"),
                })?;
        }
        // iceoryx2 would also look for dead nodes when a node is created or dropped
        // and whenever a service is opened: each look reads every node's details
        // file and formats the whole config (most of a port's set-up cost, see
        // docs/NOTES.md). One look at node creation (below) covers a restarted
        // process's dead predecessor; a send blocked by a dead reader looks again.
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config.global.service.cleanup_dead_nodes_on_open = false;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            // Services do their own signal handling (signal-hook); iceoryx2 must not install handlers.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| BusError::Node(format!("creating iceoryx2 node {node_name:?}: {e:?}")))?;
        let c = node.try_cleanup_dead_nodes();
        if c.cleanups > 0 || c.failed_cleanups > 0 {
            tracing::info!(
                cleaned = c.cleanups,
                failed = c.failed_cleanups,
                "iceoryx2: removed resources of dead nodes"
            );
        }
        Ok(Self {
            node: Arc::new(Mutex::new(node)),
            sleepers: sleepers::Board::open(cfg.prefix.as_deref())?,
            prefix: cfg.prefix.clone(),
            name: node_name.to_string(),
        })
    }

    fn lock(&self) -> MutexGuard<'_, Node<Svc>> {
        self.node.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(crate) fn cleanup_dead_nodes(&self) -> (u64, u64) {
        let c = self.lock().try_cleanup_dead_nodes();
        (c.cleanups, c.failed_cleanups)
    }

    fn service_name(topic: &str) -> Result<ServiceName, BusError> {
        ServiceName::new(topic).map_err(|e| BusError::InvalidName {
            name: topic.to_string(),
            detail: format!("not a valid iceoryx2 service name: {e:?}"),
        })
    }

    fn pubsub<T: Message>(
        &self,
        topic: &str,
        cfg: &BusConfig,
    ) -> Result<ps::PortFactory<Svc, T, Stamp>, BusError> {
        let name = Self::service_name(topic)?;
        let node = self.lock();
        let r = node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .user_header::<Stamp>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(cfg.buffer_for::<T>())
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .max_subscribers(cfg.max_subscribers)
            .max_publishers(cfg.max_publishers)
            .max_nodes(cfg.max_nodes)
            .open_or_create();
        r.map_err(|e| map_open_error::<T>(topic, e))
    }
}

fn map_open_error<T: Message>(topic: &str, e: PublishSubscribeOpenOrCreateError) -> BusError {
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(PublishSubscribeOpenError::IncompatibleTypes) => {
            BusError::IncompatibleType {
                topic: topic.to_string(),
                type_name: crate::type_name::<T>(),
                detail: format!(
                    "the existing service was created with another payload type or layout \
                     (this side: size {} align {}); rebuild every service against the same protocol crate",
                    std::mem::size_of::<T>(),
                    std::mem::align_of::<T>()
                ),
            }
        }
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            o @ (PublishSubscribeOpenError::DoesNotSupportRequestedMinBufferSize
            | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfPublishers
            | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfSubscribers
            | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfNodes
            | PublishSubscribeOpenError::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | PublishSubscribeOpenError::IncompatibleOverflowBehavior),
        ) => BusError::Open {
            topic: topic.to_string(),
            detail: format!(
                "{o:?}: the existing service was created with other buffer/port limits; \
                 every process must use the same BusConfig"
            ),
        },
        other => BusError::Open { topic: topic.to_string(), detail: format!("{other:?}") },
    }
}

pub(crate) struct IpcPub<T: Message> {
    // Ports before their factories (fields drop in order).
    publisher: Publisher<Svc, T, Stamp>,
    /// Receivers asleep on this topic: ring only if there are any.
    asleep: Slot,
    /// Its generation on the board (Slot::published).
    generation: u64,
    service: ps::PortFactory<Svc, T, Stamp>,
    node: IpcNode,
    topic: String,
    timeout: Duration,
    linger: Duration,
    connect_wait: Duration,
    /// [`sleepers::mono_ns`] of the last send (0: none) and of the creation.
    last_send: AtomicU64,
    created: u64,
    /// False while a publisher that waits for its older subscribers has not
    /// seen them all connected ([`IpcPub::await_subscribers`]).
    met: std::sync::atomic::AtomicBool,
    /// Queue sends so far while not `met`, and a subscriber's queue length.
    sends: AtomicU64,
    capacity: u64,
    /// A direct topic's lane and this publisher's hold on its writer's end
    /// (0: another live publisher holds it).
    lane: Option<(Lane, AtomicU64)>,
    /// The writer's last look at the lane reader's tail (Lane::has_room).
    seen_tail: AtomicU64,
    /// Rings held back ([`crate::Publisher::hold_rings`]), and whether one is owed.
    hold: std::sync::atomic::AtomicBool,
    owed: std::sync::atomic::AtomicBool,
}

impl<T: Message> Drop for IpcPub<T> {
    fn drop(&mut self) {
        if let Some((lane, me)) = &self.lane {
            lane.release_writer(me.load(Ordering::Relaxed));
        }
        // iceoryx2 reclaims a dropped publisher's samples from subscribers that have
        // not connected to it yet (they connect on their next receive, i.e. µs after
        // the wake-up): give them that moment instead of losing the last messages.
        // Every receive loop here polls at least every RECHECK, so a subscriber is
        // connected `linger` after it or this publisher appeared; only those newer
        // than that, and sent to, are waited for. Their creation time comes from the
        // shared board, since it may be in another process and after the last send.
        let last = self.last_send.load(Ordering::Relaxed);
        if last == 0 {
            return;
        }
        let linger = self.linger.as_nanos() as u64;
        let mut until = self.created + linger;
        let newest = self.asleep.last_subscribed();
        if newest <= last {
            until = until.max(newest + linger);
        }
        let t = sleepers::mono_ns();
        // Subscribers report the publishers they are connected to (their seats on
        // the board): once all are connected to this one, nothing is left to lose.
        if until <= t || self.asleep.all_connected(self.generation) {
            return;
        }
        let all = self.await_connected(until);
        tracing::debug!(
            topic = %self.topic,
            wait_us = (sleepers::mono_ns() - t) / 1000,
            all_connected = all,
            "dropped publisher waited for its subscribers to connect"
        );
    }
}

impl<T: Message> IpcPub<T> {
    pub(crate) fn new(
        node: &IpcNode,
        topic: &str,
        cfg: &BusConfig,
        direct: bool,
    ) -> Result<Self, BusError> {
        let service = node.pubsub::<T>(topic, cfg)?;
        let lane = if direct {
            let lane = Lane::open::<T>(node.prefix.as_deref(), topic, cfg.buffer_for::<T>())?;
            let me = lane.claim_writer().unwrap_or(0);
            Some((lane, AtomicU64::new(me)))
        } else {
            None
        };
        let timeout = cfg.send_timeout;
        let asleep = node.sleepers.slot(topic);
        let create = || {
            let wake = asleep.clone();
            service
                .publisher_builder()
                .max_loaned_samples(2)
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                .set_backpressure_handler(move |info: &BackpressureInfo| {
                    if info.retries == 0 {
                        // A full queue: wake its reader now, even an observer that only
                        // polls every few ms, instead of waiting out its period.
                        wake.ring();
                    }
                    if info.elapsed_time < timeout {
                        BackpressureAction::Retry
                    } else {
                        BackpressureAction::DiscardDataAndFail
                    }
                })
                .create()
        };
        // The slot may still be a dead process's: the look for dead nodes at this
        // node's creation can lose a race with another process cleaning them up
        // (a restart while a peer's send is recovering). Look again, a few times.
        let mut r = create();
        for _ in 0..5 {
            if !matches!(
                r,
                Err(iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers)
            ) {
                break;
            }
            let (cleaned, _) = node.cleanup_dead_nodes();
            tracing::info!(
                topic,
                cleaned,
                "no publisher slot free; looked for dead nodes again"
            );
            std::thread::sleep(Duration::from_millis(10));
            r = create();
        }
        let publisher = r.map_err(|e| BusError::Port {
            topic: topic.to_string(),
            detail: format!("publisher: {e:?}"),
        })?;
        let generation = asleep.published();
        Ok(Self {
            publisher,
            generation,
            asleep,
            service,
            node: node.clone(),
            topic: topic.to_string(),
            timeout,
            linger: cfg.linger,
            connect_wait: cfg.connect_wait,
            last_send: AtomicU64::new(0),
            created: sleepers::mono_ns(),
            met: std::sync::atomic::AtomicBool::new(true),
            sends: AtomicU64::new(0),
            capacity: cfg.buffer_for::<T>() as u64,
            lane,
            seen_tail: AtomicU64::new(0),
            hold: std::sync::atomic::AtomicBool::new(false),
            owed: std::sync::atomic::AtomicBool::new(false),
        })
    }

    /// A direct topic: hands `msg` to the lane's reader, if one holds the lane,
    /// waiting for room like a full queue (see lane.rs).
    fn lane_send(&self, msg: &T) -> Result<(), BusError> {
        let Some((lane, me)) = &self.lane else {
            return Ok(());
        };
        if !lane.reader_held() {
            return Ok(());
        }
        if me.load(Ordering::Relaxed) == 0 {
            // The holder may have gone since this publisher was created.
            match lane.claim_writer() {
                Some(id) => me.store(id, Ordering::Relaxed),
                None => {
                    let pid = lane.other_writer(None).unwrap_or(0);
                    return Err(BusError::Send {
                        topic: self.topic.clone(),
                        detail: format!(
                            "a direct topic has one publisher, and process {pid} is it: \
                             its reader reads only that one's lane"
                        ),
                    });
                }
            }
        }
        let t = Instant::now();
        let mut rang = false;
        let mut spins = 0u32;
        while !lane.has_room(&self.seen_tail) {
            if lane.drop_dead_reader() {
                tracing::warn!(topic = %self.topic, "direct lane: its reader died; dropped it");
                return Ok(());
            }
            if !rang {
                // A full ring: wake its reader now.
                self.asleep.ring();
                rang = true;
            }
            if t.elapsed() >= self.timeout {
                return Err(BusError::BufferFull {
                    topic: self.topic.clone(),
                    waited: self.timeout,
                    detail: "the direct lane's reader did not take its messages".into(),
                });
            }
            spins += 1;
            if spins < 64 {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(50));
            }
        }
        lane.push(msg);
        Ok(())
    }

    /// After a delivery: rings the topic's doorbell if a receiver sleeps on
    /// it. Spinning receivers find the message without it (sleepers.rs).
    fn wake_sleepers(&self) {
        if self.hold.load(Ordering::Relaxed) {
            self.owed.store(true, Ordering::Relaxed);
            return;
        }
        if self.asleep.anyone_asleep() {
            self.asleep.ring();
        }
    }

    /// See [`crate::Publisher::hold_rings`].
    pub(crate) fn hold_rings(&self, hold: bool) {
        self.hold.store(hold, Ordering::Relaxed);
        if !hold && self.owed.swap(false, Ordering::Relaxed) {
            self.wake_sleepers();
        }
    }

    /// Does the queue path have anyone to deliver to? Direct topics skip it when
    /// the lane's reader is the only one.
    fn queue_needed(&self) -> bool {
        self.lane.is_none() || self.service.dynamic_config().number_of_subscribers() > 0
    }

    /// Ring (sleepers connect when woken), then wait until every subscriber
    /// reports this publisher's generation on the board, or [`sleepers::mono_ns`]
    /// reaches `until`. Whether they all did.
    fn await_connected(&self, until: u64) -> bool {
        self.asleep.ring();
        loop {
            if self.asleep.all_connected(self.generation) {
                return true;
            }
            let now = sleepers::mono_ns();
            if now >= until {
                return false;
            }
            std::thread::sleep(Duration::from_micros(100).min(Duration::from_nanos(until - now)));
        }
    }

    /// See [`crate::Publisher::bursting`].
    pub(crate) fn await_older_subscribers(&mut self) {
        *self.met.get_mut() = false;
    }

    /// Before every queue send of a publisher that asked for it, until all its
    /// subscribers are connected. A subscriber older than this publisher
    /// connects to it on its next receive, and until then iceoryx2 applies no
    /// backpressure for it: once its queue is full, the samples it has not
    /// taken are dropped for it, silently. A restarted spiking-core replaying
    /// hundreds of spike batches before a starved map-store looked again lost
    /// the map-store all of them (docs/NOTES.md, "Seventh round"). So the first
    /// send waits, ringing once, until every subscriber reports this generation
    /// on the board, at most `connect_wait` (every receive loop looks at least
    /// every RECHECK). Should one still not have connected (a background
    /// observer starved on a loaded host: it lost the one batch that overflowed
    /// its queue, in a chaos run under 2 × `yes`), the send that would overflow
    /// its queue waits for it like a full queue, up to the send timeout, and a
    /// subscriber that never comes is reported once. Not when a subscriber has
    /// no seat on the board (it cannot tell).
    pub(crate) fn await_subscribers(&self) {
        if self.met.load(Ordering::Relaxed) {
            return;
        }
        let sent = self.sends.fetch_add(1, Ordering::Relaxed);
        if !self.asleep.all_seated() || self.asleep.all_connected(self.generation) {
            self.met.store(true, Ordering::Relaxed);
            return;
        }
        let first = sent == 0;
        if !first && sent < self.capacity {
            // Room left in the queue of one that has not looked yet.
            return;
        }
        let t = sleepers::mono_ns();
        let wait = if first {
            self.connect_wait
        } else {
            self.timeout
        };
        let all = self.await_connected(t + wait.as_nanos() as u64);
        let waited_us = (sleepers::mono_ns() - t) / 1000;
        if first {
            tracing::debug!(
                topic = %self.topic,
                all_connected = all,
                waited_us,
                "first send waited for the subscribers to connect"
            );
        } else if !all {
            tracing::warn!(
                topic = %self.topic,
                waited_us,
                queue = self.capacity,
                "a subscriber older than this publisher has not looked at its queue: \
                 what does not fit in it is lost for it (or it died)"
            );
        }
        if all || !first {
            self.met.store(true, Ordering::Relaxed);
        }
    }

    pub(crate) fn subscribers(&self) -> usize {
        let lane = self.lane.as_ref().is_some_and(|(l, _)| l.has_reader());
        self.service.dynamic_config().number_of_subscribers() + usize::from(lane)
    }

    /// Returns how many subscribers got it.
    fn send_once(&self, msg: &T) -> Result<usize, SendError> {
        let mut s = self.publisher.loan_uninit()?;
        *s.user_header_mut() = sleepers::mono_ns();
        s.write_payload(*msg).send()
    }

    /// Did iceoryx2 drop the sample for every subscriber? It reports success with
    /// no recipient when a subscriber's queue is full and that subscriber has not
    /// connected to this publisher yet (it does on its next receive): the guard
    /// of a blocking send against a reader that may never come. Nobody got the
    /// message, so sending it again duplicates nothing.
    fn nobody_took(&self, delivered: usize) -> bool {
        delivered == 0 && self.service.dynamic_config().number_of_subscribers() > 0
    }

    fn finish(
        &self,
        r: Result<(), SendError>,
        retry: impl FnOnce() -> Result<(), SendError>,
    ) -> Result<(), BusError> {
        let r = match r {
            Err(SendError::UnableToDeliver) => {
                // Maybe the full buffer belongs to a dead process: clean up and try once more.
                let (cleaned, _) = self.node.cleanup_dead_nodes();
                if cleaned > 0 {
                    tracing::warn!(topic = %self.topic, cleaned, "send blocked by dead node(s); cleaned up, retrying");
                    retry()
                } else {
                    Err(SendError::UnableToDeliver)
                }
            }
            r => r,
        };
        self.last_send.store(sleepers::mono_ns(), Ordering::Relaxed);
        // Ring even after a partial delivery: the others did get the message.
        self.wake_sleepers();
        match r {
            Ok(()) => Ok(()),
            Err(SendError::UnableToDeliver) => Err(BusError::BufferFull {
                topic: self.topic.clone(),
                waited: self.timeout,
                detail: "a subscriber's buffer stayed full (delivered to the others)".into(),
            }),
            Err(e) => Err(BusError::Send {
                topic: self.topic.clone(),
                detail: format!("{e:?}"),
            }),
        }
    }

    pub(crate) fn send_in_place<R, E>(
        &self,
        f: impl FnOnce(&mut T) -> Result<R, E>,
    ) -> Result<Result<R, E>, BusError> {
        if self.lane.is_some() {
            // Direct topics carry small messages to two places: built once here.
            // SAFETY: `Message` types are valid for any bit pattern (crate docs).
            let mut m: T = unsafe { std::mem::MaybeUninit::zeroed().assume_init() };
            return match f(&mut m) {
                Ok(r) => self.send(&m).map(|()| Ok(r)),
                Err(e) => Ok(Err(e)),
            };
        }
        self.await_subscribers();
        let s = self.publisher.loan_uninit().map_err(|e| BusError::Send {
            topic: self.topic.clone(),
            detail: format!("loan: {e:?}"),
        })?;
        // SAFETY: the sample lies in an iceoryx2 data segment, memory mapped from a
        // shared-memory file that the kernel zero-fills and that only ever holds
        // whole messages of this type afterwards, so every byte is initialized;
        // `Message` types are valid for any bit pattern (crate docs).
        let mut s = unsafe { s.assume_init() };
        let r = match f(s.payload_mut()) {
            Ok(r) => r,
            // Dropping an unsent sample returns it to the publisher.
            Err(e) => return Ok(Err(e)),
        };
        *s.user_header_mut() = sleepers::mono_ns();
        // Built in place, it cannot be sent again: a drop for every subscriber
        // (see nobody_took) is reported as a full buffer.
        let sent = match s.send() {
            Ok(n) if self.nobody_took(n) => Err(SendError::UnableToDeliver),
            r => r.map(|_| ()),
        };
        self.finish(sent, || Err(SendError::UnableToDeliver))
            .map(|()| Ok(r))
    }

    pub(crate) fn send(&self, msg: &T) -> Result<(), BusError> {
        // The lane first: its reader is the one waiting (lane.rs). Like a full
        // queue, a lane that fails does not keep the message from the others.
        let lane = self.lane_send(msg);
        let queue = if self.queue_needed() {
            self.queue_send(msg)
        } else {
            // Nobody to linger for (Drop): only the doorbell.
            self.wake_sleepers();
            Ok(())
        };
        lane.and(queue)
    }

    fn queue_send(&self, msg: &T) -> Result<(), BusError> {
        self.await_subscribers();
        let t = Instant::now();
        let r = loop {
            match self.send_once(msg) {
                // Wake the readers (one that connects can take it) and retry, up to
                // the send timeout; then it is a full buffer like any other.
                Ok(n) if self.nobody_took(n) => {
                    if t.elapsed() >= self.timeout {
                        break Err(SendError::UnableToDeliver);
                    }
                    self.asleep.ring();
                    std::thread::sleep(Duration::from_micros(50));
                }
                r => break r.map(|_| ()),
            }
        };
        self.finish(r, || self.send_once(msg).map(|_| ()))
    }
}

pub(crate) struct IpcSub<T: Message> {
    /// Where its messages come from: its own iceoryx2 queue, or the topic's
    /// direct lane (lane.rs) with this subscriber's hold on the reader's end.
    source: Source<T>,
    asleep: Slot,
    /// Its seat on the board and the newest publisher generation it reported
    /// connected (what a dropped publisher waits for, IpcPub's Drop).
    seat: Option<usize>,
    seen: AtomicU64,
    spin: Duration,
    poll: Option<Duration>,
    topic: String,
}

enum Source<T: Message> {
    // The port before its factory (fields drop in order).
    Queue(
        Subscriber<Svc, T, Stamp>,
        #[allow(dead_code)] ps::PortFactory<Svc, T, Stamp>,
    ),
    Lane(Lane, u64),
}

impl<T: Message> IpcSub<T> {
    pub(crate) fn new(
        node: &IpcNode,
        topic: &str,
        cfg: &BusConfig,
        direct: bool,
    ) -> Result<Self, BusError> {
        let asleep = node.sleepers.slot(topic);
        // The woken reader of a direct topic takes its lane; observers (pollers)
        // and a second woken reader read a queue as on any topic.
        if direct && cfg.direct_lanes && cfg.poll.is_none() {
            let lane = Lane::open::<T>(node.prefix.as_deref(), topic, cfg.buffer_for::<T>())?;
            if let Some(me) = lane.claim_reader() {
                DIRECT_READERS.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(topic, "reads the topic's direct lane");
                return Ok(Self {
                    source: Source::Lane(lane, me),
                    seat: None,
                    seen: AtomicU64::new(0),
                    asleep,
                    spin: cfg.spin,
                    poll: cfg.poll,
                    topic: topic.to_string(),
                });
            }
        }
        let service = node.pubsub::<T>(topic, cfg)?;
        // Stamped before the subscriber exists: a send it can receive comes after
        // the stamp, so a dropped publisher sees it as recent (see IpcPub's Drop).
        asleep.subscribed();
        // Creating a subscriber connects it to every publisher registered so far.
        let generation = asleep.generation();
        let subscriber = service
            .subscriber_builder()
            .buffer_size(cfg.buffer_for::<T>())
            .create()
            .map_err(|e| BusError::Port {
                topic: topic.to_string(),
                detail: format!("subscriber: {e:?}"),
            })?;
        let seat = asleep.take_seat(generation);
        Ok(Self {
            source: Source::Queue(subscriber, service),
            seat,
            seen: AtomicU64::new(generation),
            asleep,
            spin: cfg.spin,
            poll: cfg.poll,
            topic: topic.to_string(),
        })
    }

    /// Reads the topic's direct lane (not a queue of its own)?
    pub(crate) fn is_direct(&self) -> bool {
        matches!(self.source, Source::Lane(..))
    }

    fn receive_err(&self, e: impl std::fmt::Debug) -> BusError {
        BusError::Receive {
            topic: self.topic.clone(),
            detail: format!("{e:?}"),
        }
    }

    /// The next message, handed to `f` where it lies; `f` is left in place
    /// when there is none.
    fn take<R, F: FnOnce(&T) -> R>(&self, f: &mut Option<F>) -> Result<Option<R>, BusError> {
        if OBSERVER.load(Ordering::Relaxed) {
            courtesy_yield();
        }
        match &self.source {
            Source::Lane(lane, _) => Ok(lane.pop_with(f)),
            Source::Queue(sub, _) => Ok(self
                .receive(sub)?
                .map(|s| f.take().expect("taken once")(s.payload()))),
        }
    }

    /// The queue's next sample.
    fn receive(
        &self,
        sub: &Subscriber<Svc, T, Stamp>,
    ) -> Result<Option<Sample<Svc, T, Stamp>>, BusError> {
        self.connecting(|| sub.receive())
            .map_err(|e| self.receive_err(e))
    }

    /// A receive or look at the queue: iceoryx2 connects the subscriber to new
    /// publishers first, so afterwards it is connected to the generation loaded
    /// before it; reported on the board when it changed.
    fn connecting<R, E>(&self, op: impl FnOnce() -> Result<R, E>) -> Result<R, E> {
        let g = self.asleep.generation();
        let r = op()?;
        if g != self.seen.load(Ordering::Relaxed) {
            self.seen.store(g, Ordering::Relaxed);
            if let Some(k) = self.seat {
                self.asleep.connected(k, g);
            }
        }
        Ok(r)
    }

    pub(crate) fn try_recv_with<R>(&self, f: impl FnOnce(&T) -> R) -> Result<Option<R>, BusError> {
        self.take(&mut Some(f))
    }

    /// [`IpcSub::try_recv_with`], also handing over the publisher's send stamp
    /// (0 from a direct lane, which carries none).
    pub(crate) fn try_recv_stamped_with<R>(
        &self,
        f: impl FnOnce(&T, Stamp) -> R,
    ) -> Result<Option<R>, BusError> {
        match &self.source {
            Source::Lane(..) => self.take(&mut Some(|m: &T| f(m, 0))),
            Source::Queue(sub, _) => {
                if OBSERVER.load(Ordering::Relaxed) {
                    courtesy_yield();
                }
                Ok(self.receive(sub)?.map(|s| f(s.payload(), *s.user_header())))
            }
        }
    }

    pub(crate) fn recv_timeout_with<R>(
        &self,
        d: Duration,
        f: impl FnOnce(&T) -> R,
    ) -> Result<Option<R>, BusError> {
        let start = Instant::now();
        let deadline = start + d;
        let mut f = Some(f);
        let mut spun = false;
        if let (Source::Lane(lane, _), None) = (&self.source, self.poll) {
            // The spinning part on a lane: one load per look, no dispatch.
            if let Some(r) = lane.pop_with(&mut f) {
                return Ok(Some(r));
            }
            let next = lane.next();
            let mut spin = Spinner::new(start, self.spin.min(d));
            while spin.go_on() {
                if lane.arrived(next) {
                    SPIN_HITS.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            }
            spun = true;
        }
        loop {
            // Check, then wait: a sample sent after the check rings after the
            // check too, so the wait below cannot miss it.
            if let Some(r) = self.take(&mut f)? {
                return Ok(Some(r));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            if !spun {
                spun = true;
                if spin_for(&[self as &dyn IpcPending], start, self.spin.min(d))? {
                    continue;
                }
            }
            // Waits in slices: should a wake-up ever be lost (a publisher killed
            // between delivery and ring), the queue is checked again soon.
            if sleep_on(&[self as &dyn IpcPending], (deadline - now).min(RECHECK))? == Woke::Stop {
                return Ok(None);
            }
        }
    }

    pub(crate) fn set_poll(&mut self, period: Option<Duration>) {
        self.poll = period;
    }

    pub(crate) fn has_data(&self) -> Result<bool, BusError> {
        match &self.source {
            Source::Lane(lane, _) => Ok(lane.pending()),
            Source::Queue(sub, _) => self
                .connecting(|| sub.has_samples())
                .map_err(|e| self.receive_err(e)),
        }
    }
}

impl<T: Message> Drop for IpcSub<T> {
    fn drop(&mut self) {
        match &self.source {
            Source::Lane(lane, me) => lane.release_reader(*me),
            Source::Queue(..) => self.asleep.leave_seat(self.seat),
        }
    }
}

/// The user header of every iceoryx2 sample: [`sleepers::mono_ns`] when the
/// publisher sent it (CLOCK_MONOTONIC, one clock for every process of the host).
/// Within one publisher, and between messages one caused, later means greater,
/// which no receiver's order across topics can give: a recorder drains one topic
/// after another, and a stamp is what puts a rewind before what it caused.
pub type Stamp = u64;

/// Where iceoryx2's files go unless `HIPPONAV_BUS_ROOT` says otherwise.
pub const ROOT: &str = "/dev/shm/iceoryx2/";

/// Longest a blocked receive sleeps before it looks at its queue again.
const RECHECK: Duration = Duration::from_millis(50);

/// Object-safe view of an [`IpcSub`] for [`wait_any`].
pub(crate) trait IpcPending {
    fn has_data(&self) -> Result<bool, BusError>;
    fn asleep(&self) -> &Slot;
    fn spin(&self) -> Duration;
    fn poll(&self) -> Option<Duration>;
}

impl<T: Message> IpcPending for IpcSub<T> {
    fn has_data(&self) -> Result<bool, BusError> {
        IpcSub::has_data(self)
    }
    fn spin(&self) -> Duration {
        self.spin
    }
    fn poll(&self) -> Option<Duration> {
        self.poll
    }
    fn asleep(&self) -> &Slot {
        &self.asleep
    }
}

pub(crate) fn wait_any(subs: &[&dyn IpcPending], timeout: Duration) -> Result<bool, BusError> {
    let start = Instant::now();
    let deadline = start + timeout;
    let spin = subs.iter().map(|s| s.spin()).max().unwrap_or_default();
    if spin_for(subs, start, spin.min(timeout))? {
        return Ok(true);
    }
    loop {
        for s in subs {
            if s.has_data()? {
                return Ok(true);
            }
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(false);
        }
        if sleep_on(subs, (deadline - now).min(RECHECK))? == Woke::Stop {
            return Ok(false);
        }
    }
}

/// Counts of this process's blocking waits (see [`crate::wait_stats`]).
pub(crate) static SPIN_HITS: AtomicU64 = AtomicU64::new(0);
pub(crate) static SLEEPS: AtomicU64 = AtomicU64::new(0);
pub(crate) static SLEEP_NS: AtomicU64 = AtomicU64::new(0);
/// Subscribers of this process that took a direct lane.
pub(crate) static DIRECT_READERS: AtomicU64 = AtomicU64::new(0);

/// Sleeps on the subscribers' doorbells, announced on their topics' sleeper
/// slots so publishers ring (pollers: not announced, at most their period);
/// returns at once if data arrived meanwhile.
fn sleep_on(subs: &[&dyn IpcPending], timeout: Duration) -> Result<Woke, BusError> {
    let t = Instant::now();
    crate::trace::mark(b'z');
    let r = sleep_on_inner(subs, timeout);
    crate::trace::mark(b'Z');
    RESTED.with(|r| r.set(Some(Instant::now())));
    SLEEPS.fetch_add(1, Ordering::Relaxed);
    SLEEP_NS.fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
    r
}

fn sleep_on_inner(subs: &[&dyn IpcPending], timeout: Duration) -> Result<Woke, BusError> {
    // Pollers are not announced (no wake-up per message): they sleep at most
    // their period and look again.
    let mut timeout = timeout;
    for s in subs {
        match s.poll() {
            Some(p) => timeout = timeout.min(p),
            None => s.asleep().enter(),
        }
    }
    let r = (|| {
        let Ok(stop) = futex::stop_watch() else {
            return Ok(Woke::Stop);
        };
        // The doorbells are read before the last look at the queues: a ring
        // after the read ends the sleep at once (futex.rs). A poller does not
        // watch its topic's bell either: rung for another receiver asleep on
        // that topic, it would wake per message all the same.
        let mut watches: Vec<Watch<'_>> = subs
            .iter()
            .filter(|s| s.poll().is_none())
            .map(|s| {
                let bell = s.asleep().bell();
                Watch {
                    word: bell,
                    seen: bell.load(Ordering::SeqCst),
                    private: false,
                }
            })
            .collect();
        watches.push(stop);
        // A sample delivered before `enter` was not rung for: look once more.
        for s in subs {
            if s.has_data()? {
                return Ok(Woke::Data);
            }
        }
        futex::wait_any(&watches, timeout).map_err(|e| BusError::Receive {
            topic: String::new(),
            detail: format!("futex wait on the topics' doorbells: {e}"),
        })?;
        Ok(match futex::stop_watch() {
            Ok(_) => Woke::Data,
            Err(_) => Woke::Stop,
        })
    })();
    for s in subs {
        if s.poll().is_none() {
            s.asleep().leave();
        }
    }
    r
}

/// The spinning half of a hybrid wait: polls the queues until one has data
/// (true) or `budget` since `start` is used up (false). A spinner is not
/// announced, so nobody rings for what it finds this way.
fn spin_for(subs: &[&dyn IpcPending], start: Instant, budget: Duration) -> Result<bool, BusError> {
    // Polled subscribers are looked at once per period, not per message: a
    // spike batch arriving mid-grant must not end the planner's wait for
    // Reached (each early return is a drain and a new wait, ~4 per grant).
    let woken = |s: &&&dyn IpcPending| s.poll().is_none();
    if budget.is_zero() || !subs.iter().any(|s| woken(&s)) {
        return Ok(false);
    }
    let mut spin = Spinner::new(start, budget);
    while spin.go_on() {
        for s in subs.iter().filter(woken) {
            if s.has_data()? {
                SPIN_HITS.fetch_add(1, Ordering::Relaxed);
                return Ok(true);
            }
        }
    }
    Ok(false)
}

/// The pace of a hybrid wait's spinning part: call [`Spinner::go_on`] between
/// looks until it says the budget is used up.
struct Spinner {
    start: Instant,
    budget: Duration,
    round: u32,
    yielding: bool,
}

impl Spinner {
    fn new(start: Instant, budget: Duration) -> Self {
        Self {
            start,
            budget,
            round: 0,
            yielding: false,
        }
    }

    fn go_on(&mut self) -> bool {
        if self.budget.is_zero() {
            return false;
        }
        if self.round == 0 {
            self.round = 1;
            return true;
        }
        // The clock costs as much as a look at a lane: while purely spinning,
        // read it every 16th round.
        self.round = self.round.wrapping_add(1);
        if !self.yielding && !self.round.is_multiple_of(16) {
            std::hint::spin_loop();
            return true;
        }
        let spent = self.start.elapsed();
        if spent >= self.budget {
            return false;
        }
        if spent < PURE_SPIN {
            std::hint::spin_loop();
        } else {
            self.yielding = true;
            // Past the first µs: give the core to any runnable process (on a small
            // machine that may be the very peer this wait is for).
            std::thread::yield_now();
        }
        true
    }
}

/// This process polls all its subscribers (an observer: `BusConfig::poll`).
static OBSERVER: AtomicBool = AtomicBool::new(false);
pub(crate) static COURTESY_YIELDS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// When this thread last slept or yielded (pollers: [`courtesy_yield`]).
    static RESTED: std::cell::Cell<Option<Instant>> = const { std::cell::Cell::new(None) };
}

/// A poller (an observer, at SCHED_IDLE in a launch) working through a backlog
/// yields every [`OBSERVER_BURST`]: a loop process spinning on the same CPU
/// (hybrid waits yield) otherwise gets the CPU back only at the next scheduler
/// tick, up to 4 ms on a 250 Hz kernel (docs/NOTES.md "Fourteenth round").
fn courtesy_yield() {
    let now = Instant::now();
    RESTED.with(|r| match r.get() {
        Some(t) if now.duration_since(t) < OBSERVER_BURST => {}
        Some(_) => {
            std::thread::yield_now();
            COURTESY_YIELDS.fetch_add(1, Ordering::Relaxed);
            r.set(Some(Instant::now()));
        }
        None => r.set(Some(now)),
    });
}

/// The longest stretch a poller works through messages without yielding.
const OBSERVER_BURST: Duration = Duration::from_micros(50);

/// How long a hybrid wait polls without yielding the CPU.
const PURE_SPIN: Duration = Duration::from_micros(5);

/// Why a blocking wait returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Woke {
    /// A ring, the timeout, or data found before sleeping.
    Data,
    /// The process is asked to stop ([`futex::stop_waits`]): give the caller a chance
    /// to look at its shutdown flag now instead of after its timeout.
    Stop,
}
