//! Direct lanes: the woken reader of a topic with one publisher gets its
//! messages through a ring in shared memory, not through iceoryx2's
//! publish-subscribe queue.
//!
//! Why: a sample through publish-subscribe (loan, send into the subscriber's
//! queue, receive, release) costs about 0.5 µs per side on the machines
//! hipponav runs on, four to five times what two spinning processes need to
//! hand over a value (`hipponav bench bus`, docs/NOTES.md "the floor inside
//! iceoryx2"). The lockstep grant and its Reached are such hand-overs: one
//! process waits for exactly one other. A lane is a single-producer,
//! single-consumer ring of whole messages: the publisher writes a message and
//! then its slot's sequence word, the reader spins on that word (the line it
//! then reads) and moves its tail; nothing else.
//!
//! Who uses it: topics marked direct ([`protocol::Topic::direct`]). Every
//! publisher of such a topic writes the lane while a reader holds it, then
//! sends through iceoryx2 as usual if anybody else subscribes (observers:
//! map-store, viewer, recorder, bridges), so every observer still gets every
//! message. The reader is the first subscriber woken per message (not a
//! poller) that claims the lane; it has no iceoryx2 subscriber of its own on
//! the topic. A second woken subscriber while the lane is held gets an
//! ordinary queue.
//!
//! Semantics kept from the queues: backpressure (a full ring makes `send`
//! wait up to the send timeout, then fail with `BufferFull`), no history (a
//! new reader starts at the head), wake-ups through the topic's doorbell on
//! the sleepers board. A reader or writer that dies leaves its pid and start
//! time in the file; the next one to come checks it is gone and takes over. A new writer
//! discards what a dead one left unread, as iceoryx2 does when it removes a
//! dead publisher's samples. One writer at a time: a second live publisher
//! cannot reach the reader and its `send` fails saying so.
//!
//! The file: `/dev/shm/<prefix>hipponav_lane_<fnv of the topic>`, removed
//! with the rest of its bus domain.
use crate::shm::SharedFile;
use crate::{BusError, Message};
use std::sync::atomic::{AtomicU64, Ordering};

const MAGIC: u64 = u64::from_le_bytes(*b"HNLANE01");
const TOPIC_MAX: usize = 192;
// Header words, each on its own cache line where both sides write.
const OFF_MAGIC: usize = 0;
const OFF_SLOT: usize = 8;
const OFF_CAP: usize = 16;
const OFF_TYPE: usize = 24;
const OFF_TOPIC_LEN: usize = 32;
const OFF_TOPIC: usize = 64;
const OFF_WRITER: usize = 256;
const OFF_READER: usize = 320;
const OFF_HEAD: usize = 384;
const OFF_TAIL: usize = 448;
/// Messages a new writer declared lost: a reader skips to here.
const OFF_SKIP: usize = 512;
const HEADER: usize = 576;
/// Bytes before a slot's message: the slot's sequence word (its message's
/// number + 1 once written).
const SEQ: usize = 8;

/// Who holds an end, in one word so that one compare-and-swap claims it: the
/// pid (Linux pids are below 2^22), the low 30 bits of the process's start
/// time (so that a pid reused by another process is not taken for the dead
/// holder), and a number unique in the process (two ports are two holders).
fn holder_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    holder(std::process::id(), own_start(), n)
}

fn holder(pid: u32, start: u64, n: u64) -> u64 {
    (u64::from(pid) << 42) | ((start & START_MASK) << 12) | (n & 0xfff)
}

const START_MASK: u64 = (1 << 30) - 1;

fn holder_pid(holder: u64) -> u32 {
    (holder >> 42) as u32
}

fn holder_start(holder: u64) -> u64 {
    (holder >> 12) & START_MASK
}

/// A process's start time in clock ticks after boot (/proc/PID/stat, field
/// 22); `None` if it cannot be read.
fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) may hold spaces and parentheses: count from
    // its closing one. Field 3 is the first after it, field 22 the 20th.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(19)?.parse().ok()
}

fn own_start() -> u64 {
    static START: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *START.get_or_init(|| start_time(std::process::id()).unwrap_or(0))
}

fn alive(holder: u64) -> bool {
    let pid = holder_pid(holder);
    if pid == 0 {
        return false;
    }
    if pid == std::process::id() {
        return holder_start(holder) == own_start() & START_MASK;
    }
    // SAFETY: signal 0 only checks that the process exists.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    if r != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH) {
        return false;
    }
    // It exists: the holder, unless the pid was reused since. Unreadable: alive
    // (waiting for a live holder is slower, taking over from one is wrong).
    start_time(pid).is_none_or(|t| t & START_MASK == holder_start(holder))
}

fn fnv(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// One topic's lane file, mapped.
pub(crate) struct Lane {
    file: SharedFile,
    cap: u64,
    stride: usize,
    topic: String,
}

impl Lane {
    pub(crate) fn path(prefix: Option<&str>, topic: &str) -> std::path::PathBuf {
        std::path::PathBuf::from(format!(
            "/dev/shm/{}hipponav_lane_{:016x}",
            prefix.unwrap_or("iox2_"),
            fnv(topic)
        ))
    }

    /// Opens (or creates) the lane of `topic` for messages of type `T`, `cap`
    /// of them in flight at most.
    pub(crate) fn open<T: Message>(
        prefix: Option<&str>,
        topic: &str,
        cap: usize,
    ) -> Result<Self, BusError> {
        let path = Self::path(prefix, topic);
        let slot = std::mem::size_of::<T>().max(1);
        // A slot: its sequence word, then the message, on as few cache lines as
        // fit (one for a grant): the reader spins on the word it then reads.
        let stride = (SEQ + slot).div_ceil(64) * 64;
        let cap = cap.max(2);
        let len = HEADER + cap * stride;
        let file = SharedFile::open(&path, len, true).map_err(|e| BusError::Open {
            topic: topic.to_string(),
            detail: format!("direct lane: {e}"),
        })?;
        // The header only through atomics; a slot written only by the writer
        // while outside [tail, head) and read only by the reader while inside
        // it (the ring's protocol below).
        let lane = Self {
            file,
            cap: cap as u64,
            stride,
            topic: topic.to_string(),
        };
        lane.describe::<T>(slot, cap)?;
        Ok(lane)
    }

    fn word(&self, off: usize) -> &AtomicU64 {
        debug_assert!(off + 8 <= HEADER && off.is_multiple_of(8));
        // SAFETY: a header offset inside the page-aligned mapping, 8-aligned; the
        // mapping lives as long as self and the header is only used atomically.
        unsafe { &*self.file.ptr().add(off).cast::<AtomicU64>() }
    }

    /// Writes the layout into a new file, or checks an existing one's: the same
    /// message size, type and topic (a hash collision or another build).
    fn describe<T: Message>(&self, slot: usize, cap: usize) -> Result<(), BusError> {
        let ty = fnv(&crate::type_name::<T>());
        let name = self.topic.as_bytes();
        if name.len() > TOPIC_MAX {
            return Err(BusError::InvalidName {
                name: self.topic.clone(),
                detail: format!("longer than {TOPIC_MAX} bytes, the most a direct lane keeps"),
            });
        }
        let magic = self.word(OFF_MAGIC);
        if magic.load(Ordering::SeqCst) == 0 {
            self.word(OFF_SLOT).store(slot as u64, Ordering::SeqCst);
            self.word(OFF_CAP).store(cap as u64, Ordering::SeqCst);
            self.word(OFF_TYPE).store(ty, Ordering::SeqCst);
            for (i, chunk) in name.chunks(8).enumerate() {
                let mut b = [0u8; 8];
                b[..chunk.len()].copy_from_slice(chunk);
                self.word(OFF_TOPIC + i * 8)
                    .store(u64::from_le_bytes(b), Ordering::SeqCst);
            }
            self.word(OFF_TOPIC_LEN)
                .store(name.len() as u64, Ordering::SeqCst);
            // Racing creators write the same values; the magic says "described".
            magic.store(MAGIC, Ordering::SeqCst);
        }
        let mut stored = Vec::new();
        let n = self.word(OFF_TOPIC_LEN).load(Ordering::SeqCst) as usize;
        for i in 0..n.min(TOPIC_MAX).div_ceil(8) {
            stored.extend_from_slice(
                &self
                    .word(OFF_TOPIC + i * 8)
                    .load(Ordering::SeqCst)
                    .to_le_bytes(),
            );
        }
        stored.truncate(n.min(TOPIC_MAX));
        let found = (
            magic.load(Ordering::SeqCst),
            self.word(OFF_SLOT).load(Ordering::SeqCst),
            self.word(OFF_CAP).load(Ordering::SeqCst),
            self.word(OFF_TYPE).load(Ordering::SeqCst),
        );
        if found.0 != MAGIC || stored != name {
            return Err(BusError::Open {
                topic: self.topic.clone(),
                detail: format!(
                    "direct lane file belongs to another topic or is damaged (magic {:#x}, topic {:?})",
                    found.0,
                    String::from_utf8_lossy(&stored)
                ),
            });
        }
        if found.2 != cap as u64 && (found.1, found.3) == (slot as u64, ty) {
            return Err(BusError::Open {
                topic: self.topic.clone(),
                detail: format!(
                    "the direct lane holds {} messages in flight, this side asks for {cap}: \
                     every process must use the same BusConfig",
                    found.2
                ),
            });
        }
        if (found.1, found.2, found.3) != (slot as u64, cap as u64, ty) {
            return Err(BusError::IncompatibleType {
                topic: self.topic.clone(),
                type_name: crate::type_name::<T>(),
                detail: format!(
                    "the direct lane was created for messages of {} bytes, {} in flight, type hash {:#x} \
                     (this side: {slot} bytes, {cap}, {ty:#x}); rebuild every service against the same protocol crate",
                    found.1, found.2, found.3
                ),
            });
        }
        Ok(())
    }

    fn slot_ptr(&self, seq: u64) -> *mut u8 {
        let i = (seq % self.cap) as usize;
        // SAFETY: i < cap, so the slot lies inside the mapping (len = HEADER + cap × stride).
        unsafe { self.file.ptr().add(HEADER + i * self.stride) }
    }

    /// The sequence word of the slot message `seq` goes to.
    fn slot_seq(&self, seq: u64) -> &AtomicU64 {
        // SAFETY: the slot's first 8 bytes, 64-aligned, inside the mapping; only
        // ever accessed atomically.
        unsafe { &*self.slot_ptr(seq).cast::<AtomicU64>() }
    }

    fn message_ptr(&self, seq: u64) -> *mut u8 {
        // SAFETY: the stride holds SEQ + size_of::<T>() bytes (open).
        unsafe { self.slot_ptr(seq).add(SEQ) }
    }

    /// Takes the end whose holder word is at `off` if nobody alive holds it:
    /// this port's holder id and the one it replaced (0: the end was free).
    fn claim(&self, off: usize) -> Option<(u64, u64)> {
        let me = holder_id();
        let end = self.word(off);
        loop {
            let cur = end.load(Ordering::SeqCst);
            if cur != 0 && alive(cur) {
                return None;
            }
            if end
                .compare_exchange(cur, me, Ordering::SeqCst, Ordering::SeqCst)
                .is_ok()
            {
                return Some((me, cur));
            }
        }
    }

    /// Takes the writer's end if nobody alive holds it: `Some(id)`, or `None`
    /// when another live publisher writes the lane.
    pub(crate) fn claim_writer(&self) -> Option<u64> {
        let (me, before) = self.claim(OFF_WRITER)?;
        // The head word may lag the slots by the one message a writer that
        // died in push had written: the slots say where it is.
        let mut head = self.word(OFF_HEAD).load(Ordering::SeqCst);
        for i in 0..self.cap {
            head = head.max(self.slot_seq(i).load(Ordering::SeqCst));
        }
        self.word(OFF_HEAD).store(head, Ordering::SeqCst);
        if before != 0 {
            // A dead writer's unread messages go, as its iceoryx2 samples would.
            self.word(OFF_SKIP).fetch_max(head, Ordering::SeqCst);
        }
        Some(me)
    }

    /// Does a live publisher other than `me` hold the writer's end?
    pub(crate) fn other_writer(&self, me: Option<u64>) -> Option<u32> {
        let cur = self.word(OFF_WRITER).load(Ordering::SeqCst);
        (cur != 0 && Some(cur) != me && alive(cur)).then_some(holder_pid(cur))
    }

    pub(crate) fn release_writer(&self, me: u64) {
        let _ = self
            .word(OFF_WRITER)
            .compare_exchange(me, 0, Ordering::SeqCst, Ordering::SeqCst);
    }

    /// Takes the reader's end if nobody alive holds it; the reader starts at the
    /// head (no history).
    pub(crate) fn claim_reader(&self) -> Option<u64> {
        let (me, _) = self.claim(OFF_READER)?;
        // Until the tail below, a writer sees the previous reader's (older, so
        // less room: it waits, never overwrites). What is written before the
        // head is read came before this reader.
        let head = self.word(OFF_HEAD).load(Ordering::SeqCst);
        self.word(OFF_TAIL).store(head, Ordering::SeqCst);
        Some(me)
    }

    pub(crate) fn release_reader(&self, me: u64) {
        let _ = self
            .word(OFF_READER)
            .compare_exchange(me, 0, Ordering::SeqCst, Ordering::SeqCst);
    }

    /// Is a live reader holding the lane?
    pub(crate) fn has_reader(&self) -> bool {
        let cur = self.word(OFF_READER).load(Ordering::SeqCst);
        cur != 0 && alive(cur)
    }

    /// A reader holds the lane (its pid may be gone: [`Lane::drop_dead_reader`]).
    pub(crate) fn reader_held(&self) -> bool {
        self.word(OFF_READER).load(Ordering::SeqCst) != 0
    }

    /// Frees the reader's end if its holder is dead; whether it was.
    pub(crate) fn drop_dead_reader(&self) -> bool {
        let r = self.word(OFF_READER);
        let cur = r.load(Ordering::SeqCst);
        cur != 0
            && !alive(cur)
            && r.compare_exchange(cur, 0, Ordering::SeqCst, Ordering::SeqCst)
                .is_ok()
    }

    /// Room for one more message now? `seen_tail` is the writer's last look at
    /// the reader's tail: the reader's cache line is read only when that look
    /// says full (the tail only grows, so an old look errs towards "full").
    pub(crate) fn has_room(&self, seen_tail: &AtomicU64) -> bool {
        let head = self.word(OFF_HEAD).load(Ordering::Relaxed);
        if head.wrapping_sub(seen_tail.load(Ordering::Relaxed)) < self.cap {
            return true;
        }
        let tail = self.word(OFF_TAIL).load(Ordering::Acquire);
        seen_tail.store(tail, Ordering::Relaxed);
        head.wrapping_sub(tail) < self.cap
    }

    /// Writer: copies `msg` into the next slot and publishes it through the
    /// slot's sequence word. The caller has checked [`Lane::has_room`]. Stores
    /// with release only: the caller's look for sleepers (sleepers.rs) fences
    /// before it reads.
    pub(crate) fn push<T: Message>(&self, msg: &T) {
        let head = self.word(OFF_HEAD).load(Ordering::Relaxed);
        // SAFETY: the slot at head is outside [tail, head) (room was checked and
        // only this writer advances head), so the reader does not look at it; it
        // holds size_of::<T>() bytes after its sequence word (open checked the
        // file's slot size).
        unsafe { std::ptr::write_unaligned(self.message_ptr(head).cast::<T>(), *msg) };
        self.slot_seq(head).store(head + 1, Ordering::Release);
        // For claims only (the reader watches the slot): stays in this cache.
        self.word(OFF_HEAD).store(head + 1, Ordering::Release);
    }

    /// Reader: is a message waiting? (SeqCst: after a sleeper's "enter" it is
    /// the second half of the Dekker pair in sleepers.rs.)
    pub(crate) fn pending(&self) -> bool {
        let tail = self.tail();
        self.slot_seq(tail).load(Ordering::SeqCst) > tail
    }

    /// Reader: the next message's number (what [`Lane::arrived`] waits for).
    pub(crate) fn next(&self) -> u64 {
        self.tail()
    }

    /// Reader: has the writer published message `next`? One load, of the line
    /// the message is on: the spinning part of a wait polls this.
    pub(crate) fn arrived(&self, next: u64) -> bool {
        self.slot_seq(next).load(Ordering::Acquire) > next
    }

    fn tail(&self) -> u64 {
        // Only this reader writes the tail (and a new reader's claim).
        let tail = self.word(OFF_TAIL).load(Ordering::Relaxed);
        let skip = self.word(OFF_SKIP).load(Ordering::Acquire);
        if skip > tail {
            self.word(OFF_TAIL).store(skip, Ordering::Release);
            return skip;
        }
        tail
    }

    /// Reader: hands the next message to `f` where it lies, then frees its
    /// slot; `f` stays in place when there is none.
    pub(crate) fn pop_with<T: Message, R, F: FnOnce(&T) -> R>(
        &self,
        f: &mut Option<F>,
    ) -> Option<R> {
        let tail = self.tail();
        if !self.arrived(tail) {
            return None;
        }
        let f = f.take()?;
        let p = self.message_ptr(tail).cast::<T>();
        // SAFETY: the slot at tail is inside [tail, head): written whole before
        // its sequence word said so, and not written again until tail moves past
        // it below. Messages are 8-aligned (slot + SEQ), enough for protocol
        // types (plain integers and arrays); every bit pattern is a valid T
        // (`Message`).
        let r = if p.is_aligned() {
            f(unsafe { &*p })
        } else {
            // SAFETY: as above, read as bytes.
            let m: T = unsafe { std::ptr::read_unaligned(p) };
            f(&m)
        };
        self.word(OFF_TAIL).store(tail + 1, Ordering::Release);
        Some(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::Grant;

    fn lane(tag: &str, cap: usize) -> (String, Lane) {
        let prefix = format!("hnlane{}{tag}_", std::process::id());
        let l = Lane::open::<Grant>(Some(&prefix), &format!("hipponav/t/{tag}"), cap).unwrap();
        (prefix, l)
    }

    fn pop(l: &Lane) -> Option<u64> {
        l.pop_with(&mut Some(|m: &Grant| m.seq))
    }

    fn g(seq: u64) -> Grant {
        Grant {
            seq,
            ..Default::default()
        }
    }

    #[test]
    fn messages_come_out_in_order_and_a_full_ring_has_no_room() {
        let (prefix, w) = lane("order", 4);
        let r = Lane::open::<Grant>(Some(&prefix), "hipponav/t/order", 4).unwrap();
        assert!(w.claim_writer().is_some());
        assert!(r.claim_reader().is_some());
        let seen = AtomicU64::new(0);
        for i in 0..4 {
            assert!(w.has_room(&seen));
            w.push(&g(i));
        }
        assert!(!w.has_room(&seen), "4 in flight fill a ring of 4");
        assert_eq!(pop(&r), Some(0));
        assert!(
            w.has_room(&seen),
            "the writer looks at the tail again when full"
        );
        w.push(&g(4));
        let got: Vec<u64> = std::iter::from_fn(|| pop(&r)).collect();
        assert_eq!(got, vec![1, 2, 3, 4]);
        assert!(!r.pending());
        let _ = crate::remove_domain(&prefix);
    }

    #[test]
    fn one_live_holder_per_end_and_a_new_reader_starts_at_the_head() {
        let (prefix, a) = lane("ends", 8);
        let b = Lane::open::<Grant>(Some(&prefix), "hipponav/t/ends", 8).unwrap();
        let wa = a.claim_writer().unwrap();
        assert!(b.claim_writer().is_none(), "a live writer keeps its end");
        assert_eq!(b.other_writer(None), Some(std::process::id()));
        assert_eq!(a.other_writer(Some(wa)), None);
        a.push(&g(1));
        let rb = b.claim_reader().unwrap();
        assert!(
            !b.pending(),
            "no history: what came before the reader is not its"
        );
        assert!(a.claim_reader().is_none());
        a.push(&g(2));
        assert_eq!(pop(&b), Some(2));
        b.release_reader(rb);
        assert!(!a.has_reader());
        assert!(a.claim_reader().is_some());
        let _ = crate::remove_domain(&prefix);
    }

    #[test]
    fn a_dead_holder_is_replaced_and_a_dead_writers_leftovers_are_dropped() {
        let (prefix, l) = lane("dead", 8);
        // This very process with another start time: the pid reused since
        // the holder died.
        let dead = holder(std::process::id(), own_start() + 1, 1);
        assert!(!alive(dead), "a reused pid is not the holder");
        assert!(alive(holder_id()));
        l.word(OFF_READER).store(dead, Ordering::SeqCst);
        l.word(OFF_WRITER).store(dead, Ordering::SeqCst);
        assert!(l.reader_held() && !l.has_reader());
        assert!(l.drop_dead_reader());
        let r = l.claim_reader().unwrap();
        // The dead writer had written 2 messages the reader never took.
        l.push(&g(1));
        l.push(&g(2));
        assert!(
            l.claim_writer().is_some(),
            "a dead writer's end is taken over"
        );
        assert!(!l.pending(), "its unread messages are gone");
        l.push(&g(3));
        assert_eq!(pop(&l), Some(3));
        l.release_reader(r);
        let _ = crate::remove_domain(&prefix);
    }

    #[test]
    fn a_lane_of_another_type_or_topic_is_refused_by_name() {
        let (prefix, _l) = lane("kind", 8);
        let e = Lane::open::<protocol::Reached>(Some(&prefix), "hipponav/t/kind", 8)
            .err()
            .expect("another type");
        assert!(
            e.to_string()
                .contains("direct lane was created for messages of"),
            "{e}"
        );
        let e = Lane::open::<Grant>(Some(&prefix), "hipponav/t/kind", 16)
            .err()
            .expect("another size");
        assert!(e.to_string().contains("same BusConfig"), "{e}");
        let _ = crate::remove_domain(&prefix);
    }
}
