//! The doorbells blocked receivers sleep on: Linux futexes on 32-bit words in
//! shared memory (the sleepers board, sleepers.rs) plus one process-wide stop
//! word. A publisher that finds a sleeper on its topic bumps the topic's word
//! and wakes its waiters: one `futex(FUTEX_WAKE)` syscall, where iceoryx2's
//! event service cost a datagram `sendto` per listener, and the receiver a
//! `ppoll` plus a drain (docs/NOTES.md, "Bus latency and launch cost").
//!
//! A waiter reads the words it will sleep on *before* it looks at its queues
//! for the last time; the kernel sleeps only while every word still holds the
//! value read. So a ring after that read ends the wait at once, and a ring
//! before it came after a delivery that the last look saw: nothing is missed.
use std::cell::Cell;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// Counts stop requests ([`stop_waits`]); waiters sleep on it beside their topics.
static STOP: AtomicU32 = AtomicU32::new(0);

thread_local! {
    /// The stop count this thread has answered (None: has not waited yet).
    static SEEN: Cell<Option<u32>> = const { Cell::new(None) };
}

/// Makes every bus wait in progress (and the next wait of every thread that
/// waited before) return early, as a timeout, so a service sees its shutdown
/// flag now instead of at the end of its wait slice. Async-signal-safe (an
/// atomic add and a syscall): call it from a signal handler, e.g.
/// `signal_hook::low_level::register(SIGTERM, bus::stop_waits)`.
pub fn stop_waits() {
    STOP.fetch_add(1, Ordering::SeqCst);
    wake_all(&STOP, true);
}

/// Err if a stop request came that this thread has not answered yet (it is
/// answered now); otherwise the stop word to sleep on beside the topics.
pub(crate) fn stop_watch() -> Result<Watch<'static>, Stopped> {
    let now = STOP.load(Ordering::SeqCst);
    SEEN.with(|s| match s.get() {
        Some(seen) if seen != now => {
            s.set(Some(now));
            Err(Stopped)
        }
        seen => {
            // A thread's first wait: requests before it were for others.
            if seen.is_none() {
                s.set(Some(now));
            }
            Ok(Watch {
                word: &STOP,
                seen: now,
                private: true,
            })
        }
    })
}

/// A stop request arrived ([`stop_waits`]).
pub(crate) struct Stopped;

/// Wakes every thread, in any process, asleep on `word`. `private`: the word
/// lies in this process's own memory (cheaper lookup in the kernel).
pub(crate) fn wake_all(word: &AtomicU32, private: bool) {
    let op = if private {
        libc::FUTEX_WAKE | libc::FUTEX_PRIVATE_FLAG
    } else {
        libc::FUTEX_WAKE
    };
    // SAFETY: FUTEX_WAKE only reads the address as a key; `word` is a live,
    // 4-aligned u32. The result (how many woke) is not needed.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            op,
            i32::MAX,
            std::ptr::null::<libc::timespec>(),
        );
    }
}

/// One word to sleep on and the value it held when the waiter last looked.
pub(crate) struct Watch<'a> {
    pub word: &'a AtomicU32,
    pub seen: u32,
    /// The word is in this process's memory, not in a shared mapping.
    pub private: bool,
}

/// The kernel's `struct futex_waitv`.
#[repr(C)]
struct WaitV {
    val: u64,
    uaddr: u64,
    flags: u32,
    reserved: u32,
}

const FUTEX2_SIZE_U32: u32 = 0x02;
const FUTEX2_PRIVATE: u32 = 128;

/// Sleeps until one of the words changes (or is rung), `timeout` passes or a
/// signal arrives, whichever is first. Spurious returns are possible; callers
/// look at their queues again.
pub(crate) fn wait_any(watches: &[Watch<'_>], timeout: Duration) -> std::io::Result<()> {
    if watches
        .iter()
        .any(|w| w.word.load(Ordering::SeqCst) != w.seen)
    {
        return Ok(());
    }
    let v: Vec<WaitV> = watches
        .iter()
        .map(|w| WaitV {
            val: u64::from(w.seen),
            uaddr: w.word.as_ptr() as u64,
            flags: FUTEX2_SIZE_U32 | if w.private { FUTEX2_PRIVATE } else { 0 },
            reserved: 0,
        })
        .collect();
    // futex_waitv takes an absolute deadline on the clock it is given.
    let end = crate::sleepers::mono_ns().saturating_add(timeout.as_nanos() as u64);
    let ts = libc::timespec {
        tv_sec: (end / 1_000_000_000) as libc::time_t,
        tv_nsec: (end % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `v` is an array of v.len() (≤ 128 checked by the kernel) valid
    // futex_waitv entries whose addresses are live, 4-aligned u32 words; `ts`
    // outlives the call.
    let r = unsafe {
        libc::syscall(
            libc::SYS_futex_waitv,
            v.as_ptr(),
            v.len() as libc::c_uint,
            0 as libc::c_uint,
            &ts as *const libc::timespec,
            libc::CLOCK_MONOTONIC,
        )
    };
    if r >= 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    match e.raw_os_error() {
        // A word changed before sleeping, the deadline passed, or a signal came.
        Some(libc::EAGAIN | libc::ETIMEDOUT | libc::EINTR) => Ok(()),
        // A kernel before 5.16: sleep on the first word only, in short slices, so
        // the others (and the stop word) are seen within a slice.
        Some(libc::ENOSYS) => wait_one(&watches[0], timeout.min(FALLBACK_SLICE)),
        _ => Err(e),
    }
}

/// How long a wait sleeps on its first word alone where futex_waitv is missing.
const FALLBACK_SLICE: Duration = Duration::from_micros(500);

fn wait_one(w: &Watch<'_>, timeout: Duration) -> std::io::Result<()> {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    let op = if w.private {
        libc::FUTEX_WAIT | libc::FUTEX_PRIVATE_FLAG
    } else {
        libc::FUTEX_WAIT
    };
    // SAFETY: a live, 4-aligned u32 word; a relative timeout that outlives the call.
    let r = unsafe {
        libc::syscall(
            libc::SYS_futex,
            w.word.as_ptr(),
            op,
            w.seen,
            &ts as *const libc::timespec,
        )
    };
    if r == 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    match e.raw_os_error() {
        Some(libc::EAGAIN | libc::ETIMEDOUT | libc::EINTR) => Ok(()),
        _ => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn a_ring_ends_the_wait_and_a_stale_value_never_sleeps() {
        static W: AtomicU32 = AtomicU32::new(5);
        // The word moved on since it was read: no sleep at all.
        let t = Instant::now();
        wait_any(
            &[Watch {
                word: &W,
                seen: 4,
                private: true,
            }],
            Duration::from_secs(30),
        )
        .unwrap();
        assert!(t.elapsed() < Duration::from_secs(10));
        std::thread::scope(|s| {
            let h = s.spawn(|| {
                let t = Instant::now();
                wait_any(
                    &[Watch {
                        word: &W,
                        seen: 5,
                        private: true,
                    }],
                    Duration::from_secs(60),
                )
                .unwrap();
                t.elapsed()
            });
            std::thread::sleep(Duration::from_millis(100));
            W.fetch_add(1, Ordering::SeqCst);
            wake_all(&W, true);
            assert!(h.join().unwrap() < Duration::from_secs(30));
        });
        // Nobody rings: the timeout ends it.
        let t = Instant::now();
        wait_any(
            &[Watch {
                word: &W,
                seen: 6,
                private: true,
            }],
            Duration::from_millis(20),
        )
        .unwrap();
        assert!(t.elapsed() >= Duration::from_millis(20));
    }
}
