//! Graceful shutdown on SIGINT / SIGTERM, the same for every service.
//!
//! ```no_run
//! let stop = runtime::shutdown::flag();
//! while !stop.load(std::sync::atomic::Ordering::Relaxed) {
//!     // ... one unit of work, bounded in time ...
//! }
//! // flush, publish a final Status, exit 0
//! ```
//!
//! The first signal only sets the flag (the service finishes its current step and
//! exits cleanly); a second signal while the flag is set terminates the process at
//! once (exit code 128 + signal), so a stuck service can still be stopped with a
//! second Ctrl-C. The launcher sends SIGTERM first and SIGKILL after a grace period.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// The process-wide shutdown flag; installs the SIGINT/SIGTERM handlers on first
/// use. Cheap to call repeatedly (every call returns the same flag).
pub fn flag() -> Arc<AtomicBool> {
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Registered first, so it sees the flag as it was *before* this signal:
            // the first signal passes, the second one exits.
            let r = signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, flag.clone())
                .and_then(|_| signal_hook::flag::register(sig, flag.clone()));
            if let Err(e) = r {
                tracing::warn!(signal = sig, error = %e, "cannot install signal handler; shutdown by signal will be abrupt");
            }
            // Wake a blocked bus wait, so the flag is seen now, not at the end of
            // the wait's slice (up to 200 ms in some loops).
            // SAFETY: bus::stop_waits is async-signal-safe (an atomic add and a
            // futex wake, no allocation or lock).
            let woken = unsafe { signal_hook::low_level::register(sig, bus::stop_waits) };
            if let Err(e) = woken {
                tracing::debug!(signal = sig, error = %e, "no stop wake-up for bus waits");
            }
        }
        flag
    })
    .clone()
}

/// True once SIGINT/SIGTERM arrived (or [`request`] was called).
pub fn requested() -> bool {
    flag().load(Ordering::Relaxed)
}

/// Ask for shutdown from inside the process (e.g. a fatal error in one thread).
pub fn request() {
    flag().store(true, Ordering::Relaxed);
    bus::stop_waits();
}

/// Sleep up to `d`, waking early on shutdown. Returns `true` if the full time
/// elapsed, `false` if shutdown was requested.
pub fn sleep(d: Duration) -> bool {
    let stop = flag();
    let end = Instant::now() + d;
    loop {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let now = Instant::now();
        if now >= end {
            return true;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(20)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigterm_sets_the_flag_without_killing() {
        let f = flag();
        assert!(!f.load(Ordering::Relaxed));
        // Raise SIGTERM at ourselves: the handler must turn it into the flag.
        unsafe { libc::raise(libc::SIGTERM) };
        let t0 = Instant::now();
        while !f.load(Ordering::Relaxed) && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(requested());
        assert!(
            !sleep(Duration::from_secs(10)),
            "sleep must return early once requested"
        );
    }
}
