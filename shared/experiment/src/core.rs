//! The spiking core in-process: [`BrainCore`] is the controller's [`CoreIo`] over a
//! `brain::Brain`; [`sweep`] reads a map out of learned weights (docs/model.md#memory-sweep).
use brain::{Brain, BrainConfig, Decoder};
use nav::{CoreIo, NavError, Spike};
use vocab::Layout;

/// A brain as the controller's core.
pub struct BrainCore(pub Brain);

fn core_err(e: impl std::fmt::Display) -> NavError {
    NavError::Core(e.to_string())
}

impl BrainCore {
    pub fn new(width: u32, height: u32, decoder: Decoder) -> Result<BrainCore, NavError> {
        Brain::new(&BrainConfig {
            width,
            height,
            decoder,
        })
        .map(BrainCore)
        .map_err(core_err)
    }
    /// CA3cue → CA3cont weights (see `brain::Brain::ca3_weights`).
    pub fn ca3_weights(&self) -> Vec<(u32, u32, f64)> {
        self.0.ca3_weights()
    }
}

impl CoreIo for BrainCore {
    fn lockstep(&self) -> bool {
        true
    }
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError> {
        for &(t, n) in spikes {
            self.0.inject(t, n).map_err(core_err)?;
        }
        Ok(())
    }
    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        self.0.run_until(tick, &mut |s| {
            sink(Spike {
                tick: s.tick,
                pop: s.pop,
                neuron: s.neuron,
            })
        });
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
    let mut b = BrainCore::new(width, height, decoder)?;
    b.0.set_ca3_weights(weights).map_err(core_err)?;
    nav::sweep::sweep_core(&mut b, Layout::new(width, height))
}
