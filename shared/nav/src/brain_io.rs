//! The real spiking core in-process: [`CoreIo`] for `brain::Brain`, wall-clock pacing
//! for real-time mode, and the docs/model.md#memory-sweep sweep on a fresh brain.
use crate::coding::Coding;
use crate::controller::{CoreIo, NavError, Pop, Spike};
use brain::{Brain, BrainConfig, Decoder, OutPop};
use std::time::{Duration, Instant};

fn pop(p: OutPop) -> Pop {
    match p {
        OutPop::Il => Pop::Il,
        OutPop::Ol => Pop::Ol,
        OutPop::PpcOut => Pop::PpcOut,
    }
}

pub fn new_brain(width: u32, height: u32, decoder: Decoder) -> Result<Brain, NavError> {
    Brain::new(&BrainConfig {
        width,
        height,
        decoder,
    })
    .map_err(|e| NavError::Core(e.to_string()))
}

impl CoreIo for Brain {
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError> {
        for &(t, n) in spikes {
            Brain::inject(self, t, n).map_err(|e| NavError::Core(e.to_string()))?;
        }
        Ok(())
    }
    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        Brain::run_until(self, tick, &mut |s| {
            sink(Spike {
                tick: s.tick,
                pop: pop(s.pop),
                neuron: s.neuron,
            })
        });
        Ok(())
    }
}

/// Real-time pacing (docs/architecture.md#clock-protocol): tick k is simulated no earlier than `start + k ms`
/// (absolute deadlines, so lateness never accumulates into drift).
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

/// docs/model.md#memory-sweep: a fresh brain with the learned CA3 weights, swept position by position.
pub fn sweep(
    width: u32,
    height: u32,
    decoder: Decoder,
    weights: &[(u32, u32, f64)],
) -> Result<(Vec<u8>, Vec<Spike>), NavError> {
    let mut b = new_brain(width, height, decoder)?;
    b.set_ca3_weights(weights)
        .map_err(|e| NavError::Core(e.to_string()))?;
    crate::sweep::sweep_core(&mut b, Coding::new(width, height))
}
