//! Real-time pacing of any [`CoreIo`] (docs/architecture.md#clock-protocol): tick k is simulated no earlier than
//! `start + k ms` (absolute deadlines, so lateness never accumulates into drift).
use crate::controller::{CoreIo, NavError, Spike};
use std::time::{Duration, Instant};

pub struct Realtime<C> {
    pub inner: C,
    start: Instant,
    next: u64,
    /// Ticks that started more than 1 ms late.
    pub late_ticks: u64,
    pub max_lateness: Duration,
}

impl<C: CoreIo> Realtime<C> {
    pub fn new(inner: C) -> Realtime<C> {
        Realtime {
            inner,
            start: Instant::now(),
            next: 0,
            late_ticks: 0,
            max_lateness: Duration::ZERO,
        }
    }
}

impl<C: CoreIo> CoreIo for Realtime<C> {
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError> {
        self.inner.inject(spikes)
    }
    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        while self.next <= tick {
            let due = self.start + Duration::from_millis(self.next);
            let now = Instant::now();
            if now < due {
                std::thread::sleep(due - now);
            } else {
                let late = now - due;
                if late > Duration::from_millis(1) {
                    self.late_ticks += 1;
                }
                self.max_lateness = self.max_lateness.max(late);
            }
            self.inner.run_until(self.next, sink)?;
            self.next += 1;
        }
        Ok(())
    }
}
