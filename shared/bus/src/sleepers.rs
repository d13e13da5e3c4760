//! Who is asleep on a topic: one shared counter per topic, so that a publisher
//! rings the topic's doorbell (a futex wake, futex.rs) only when some receiver
//! is actually blocked in the kernel. Beside it, when the topic last gained a
//! subscriber, which tells a dropped publisher whether to linger (ipc.rs), and
//! the doorbell word itself. A receiver that spins sees the sample in shared
//! memory by itself; waking it anyway was most of the hybrid wait's round trip
//! (docs/NOTES.md, "Bus latency and launch cost").
//!
//! The counters live in one small shared-memory file per bus domain (iceoryx2
//! prefix), indexed by a hash of the topic: two topics sharing a slot only cost
//! an unneeded notify, never a missed one.
//!
//! Ordering (Dekker): a receiver increments its slot, then checks its queue,
//! then sleeps; a publisher delivers the sample, then reads the slot. Both with
//! sequentially consistent operations, so either the publisher sees the
//! sleeper or the receiver sees the sample. A receiver killed while asleep
//! leaves its slot raised: publishers then ring on every send (a syscall that
//! finds nobody: slower, never wrong).
use crate::shm::SharedFile;
use crate::BusError;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;

/// Slots per bus domain. The file holds the sleeper counters (16 KiB), then
/// per slot the CLOCK_MONOTONIC time its newest subscriber was created (32 KiB),
/// then the doorbell futex words receivers sleep on (16 KiB, futex.rs), then
/// what a dropped publisher needs to know whether every subscriber is connected
/// to it: a publisher generation per slot (32 KiB), a count of subscribers
/// without a seat (16 KiB) and [`SEATS`] seats per slot (512 KiB; tmpfs only
/// allocates the pages that are written).
const SLOTS: usize = 4096;
// Each constant is where its region ends (the next one starts).
const COUNTERS: usize = SLOTS * std::mem::size_of::<AtomicU32>();
const STAMPS: usize = COUNTERS + SLOTS * std::mem::size_of::<AtomicU64>();
const BELLS: usize = STAMPS + SLOTS * std::mem::size_of::<AtomicU32>();
const GENS: usize = BELLS + SLOTS * std::mem::size_of::<AtomicU64>();
const UNSEATED: usize = GENS + SLOTS * std::mem::size_of::<AtomicU32>();
const LEN: usize = UNSEATED + SLOTS * SEATS * std::mem::size_of::<AtomicU64>();

/// Subscribers per slot that report their connections (BusConfig's default
/// `max_subscribers`); more are counted as unseated, and a publisher of their
/// slot then lingers its full time.
const SEATS: usize = 16;
/// A taken seat; the low bits are the newest publisher generation its
/// subscriber has connected to.
const TAKEN: u64 = 1 << 63;

pub(crate) struct Board {
    file: SharedFile,
}

impl Board {
    /// The file beside iceoryx2's own files: `/dev/shm/<prefix>hipponav_sleepers`.
    pub(crate) fn path(prefix: Option<&str>) -> PathBuf {
        PathBuf::from(format!(
            "/dev/shm/{}hipponav_sleepers",
            prefix.unwrap_or("iox2_")
        ))
    }

    pub(crate) fn open(prefix: Option<&str>) -> Result<Arc<Self>, BusError> {
        let path = Self::path(prefix);
        let file = SharedFile::open(&path, LEN, true)
            .map_err(|e| BusError::Node(format!("the sleepers board: {e}")))?;
        Ok(Arc::new(Self { file }))
    }

    pub(crate) fn slot(self: &Arc<Self>, topic: &str) -> Slot {
        // FNV-1a: stable across processes and builds (std's hasher is not).
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in topic.bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
        Slot {
            board: self.clone(),
            index: (h % SLOTS as u64) as usize,
        }
    }
}

/// CLOCK_MONOTONIC in ns: one clock for every process of the host, unlike
/// `Instant`, whose value cannot be shared.
pub(crate) fn mono_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec to write; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[derive(Clone)]
pub(crate) struct Slot {
    board: Arc<Board>,
    index: usize,
}

impl Slot {
    /// The atomic of type `A` at byte `offset` of the board.
    fn at<A>(&self, offset: usize) -> &A {
        debug_assert!(offset + std::mem::size_of::<A>() <= LEN);
        debug_assert!(offset.is_multiple_of(std::mem::align_of::<A>()));
        // SAFETY: every caller passes a region start (each a multiple of 8) plus
        // an index < SLOTS (and seat < SEATS) times the element size, so the
        // element lies in the page-aligned mapping of LEN bytes, aligned; the
        // mapping lives as long as the board this slot holds, and is only ever
        // accessed through atomics.
        unsafe { &*self.board.file.ptr().add(offset).cast::<A>() }
    }

    fn counter(&self) -> &AtomicU32 {
        self.at(self.index * 4)
    }

    fn stamp(&self) -> &AtomicU64 {
        self.at(COUNTERS + self.index * 8)
    }

    /// The topic's doorbell word (futex.rs).
    pub(crate) fn bell(&self) -> &AtomicU32 {
        self.at(STAMPS + self.index * 4)
    }

    /// Wakes every receiver asleep on this topic (or on one sharing the slot).
    pub(crate) fn ring(&self) {
        self.bell().fetch_add(1, Ordering::SeqCst);
        crate::futex::wake_all(self.bell(), false);
    }

    fn gen(&self) -> &AtomicU64 {
        self.at(BELLS + self.index * 8)
    }

    fn unseated(&self) -> &AtomicU32 {
        self.at(GENS + self.index * 4)
    }

    fn seat(&self, k: usize) -> &AtomicU64 {
        assert!(k < SEATS);
        self.at(UNSEATED + (self.index * SEATS + k) * 8)
    }

    /// A publisher of this topic now exists (registered with iceoryx2). Returns
    /// its generation: a subscriber that has seen it and received since is
    /// connected to the publisher.
    pub(crate) fn published(&self) -> u64 {
        self.gen().fetch_add(1, Ordering::SeqCst) + 1
    }

    /// The newest publisher generation of the slot. Load it before a receive:
    /// the receive then connects to every publisher up to it.
    pub(crate) fn generation(&self) -> u64 {
        self.gen().load(Ordering::SeqCst)
    }

    /// Seat a new subscriber, connected to the publishers up to generation `g`
    /// (loaded before it was created: creating a subscriber connects it). `None`:
    /// all seats are taken; it is counted as unseated.
    pub(crate) fn take_seat(&self, g: u64) -> Option<usize> {
        for k in 0..SEATS {
            if self
                .seat(k)
                .compare_exchange(0, TAKEN | g, Ordering::SeqCst, Ordering::SeqCst)
                .is_ok()
            {
                return Some(k);
            }
        }
        self.unseated().fetch_add(1, Ordering::SeqCst);
        None
    }

    /// The subscriber in seat `k` has received after seeing generation `g`.
    pub(crate) fn connected(&self, k: usize, g: u64) {
        self.seat(k).fetch_max(TAKEN | g, Ordering::SeqCst);
    }

    /// The subscriber leaves (dropped).
    pub(crate) fn leave_seat(&self, seat: Option<usize>) {
        match seat {
            Some(k) => self.seat(k).store(0, Ordering::SeqCst),
            None => {
                let _ = self
                    .unseated()
                    .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |v| v.checked_sub(1));
            }
        }
    }

    /// Does every subscriber of the slot have a seat (so that
    /// [`Slot::all_connected`] can tell)?
    pub(crate) fn all_seated(&self) -> bool {
        self.unseated().load(Ordering::SeqCst) == 0
    }

    /// Is every subscriber of the slot connected to the publisher of generation
    /// `g`? False while one has no seat (it cannot tell).
    pub(crate) fn all_connected(&self, g: u64) -> bool {
        self.unseated().load(Ordering::SeqCst) == 0
            && (0..SEATS).all(|k| {
                let v = self.seat(k).load(Ordering::SeqCst);
                v == 0 || v & !TAKEN >= g
            })
    }

    /// A subscriber of this topic was just created (in any process).
    pub(crate) fn subscribed(&self) {
        self.stamp().fetch_max(mono_ns(), Ordering::SeqCst);
    }

    /// When the newest subscriber of this topic (or of one sharing the slot) was
    /// created, in [`mono_ns`]; 0 if never.
    pub(crate) fn last_subscribed(&self) -> u64 {
        self.stamp().load(Ordering::SeqCst)
    }

    /// A receiver is about to sleep. Check the queue again after this.
    pub(crate) fn enter(&self) {
        self.counter().fetch_add(1, Ordering::SeqCst);
    }

    /// The receiver is awake again.
    pub(crate) fn leave(&self) {
        // Saturating: a slot reset by hand (or a wrapped one) must not underflow.
        let _ = self
            .counter()
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |v| v.checked_sub(1));
    }

    /// After a delivery: does anyone need a wake-up?
    pub(crate) fn anyone_asleep(&self) -> bool {
        std::sync::atomic::fence(Ordering::SeqCst);
        self.counter().load(Ordering::SeqCst) > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Bus, BusConfig};
    use protocol::{topics, Grant};
    use std::time::{Duration, Instant};

    /// A receiver blocked in the kernel is announced on its topic's slot (so a
    /// send notifies it), a spinning or idle one is not, and the announcement
    /// ends with the wait.
    #[test]
    fn blocked_receiver_is_announced_and_woken() {
        let robot = format!("sl{}", std::process::id());
        let cfg = BusConfig {
            prefix: Some("hnbustest_".into()),
            spin: Duration::ZERO,
            ..BusConfig::default()
        };
        let bus = Bus::iceoryx2_with(&robot, "sleepers", cfg).unwrap();
        let tx = bus.publisher(topics::CORE_GRANT).unwrap();
        let rx = bus.subscriber(topics::CORE_GRANT).unwrap();
        let slot = Board::open(Some("hnbustest_"))
            .unwrap()
            .slot(&bus.topic_name(topics::CORE_GRANT));
        assert!(!slot.anyone_asleep(), "nobody waits yet");
        std::thread::scope(|s| {
            let got = s.spawn(|| rx.recv_timeout(Duration::from_secs(60)).unwrap());
            let t = Instant::now();
            while !slot.anyone_asleep() {
                assert!(
                    t.elapsed() < Duration::from_secs(30),
                    "receiver never slept"
                );
                std::thread::yield_now();
            }
            let rung = slot.bell().load(Ordering::SeqCst);
            tx.send(&Grant {
                seq: 7,
                ..Default::default()
            })
            .unwrap();
            // The send rang the doorbell the receiver sleeps on.
            assert_ne!(slot.bell().load(Ordering::SeqCst), rung);
            assert_eq!(got.join().unwrap().map(|g| g.seq), Some(7));
        });
        assert!(!slot.anyone_asleep(), "the wait ended");
        // Nobody asleep: a send rings nothing (a spinning receiver costs no syscall).
        let quiet = slot.bell().load(Ordering::SeqCst);
        tx.send(&Grant::default()).unwrap();
        assert_eq!(slot.bell().load(Ordering::SeqCst), quiet);
        // Leaving more often than entering saturates at zero.
        slot.leave();
        assert!(!slot.anyone_asleep());
        slot.enter();
        assert!(slot.anyone_asleep());
        slot.leave();
    }
}
