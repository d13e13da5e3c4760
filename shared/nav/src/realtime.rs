//! Real-time pacing of any [`CoreIo`] (docs/architecture.md#clock-protocol): tick k is simulated no earlier than
//! `start + k ms` (absolute deadlines, so lateness never accumulates into drift).
use crate::controller::{CoreIo, NavError, Spike};
use std::time::{Duration, Instant};

pub struct Realtime<C> {
    pub inner: C,
    start: Instant,
    next: u64,
    /// Lateness of every tick start, µs.
    pub lateness: clock::Lateness,
}

impl<C: CoreIo> Realtime<C> {
    pub fn new(inner: C) -> Realtime<C> {
        Realtime {
            inner,
            start: Instant::now(),
            next: 0,
            lateness: clock::Lateness::default(),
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
            clock::sleep_until(due, clock::DEADLINE_SPIN);
            self.lateness.record(due.elapsed().as_micros() as u64);
            self.inner.run_until(self.next, sink)?;
            self.next += 1;
        }
        Ok(())
    }
}
