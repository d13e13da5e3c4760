//! Network models built on `snn`: sPyBlocks-style gates, the hippocampal memory
//! (DG–CA3–CA1) and the PPC of docs/model.md#the-network, and the combined [`Brain`];
//! [`wavefront`]: the spiking wavefront planner network (docs/wavefront.md).
//!
//! The public API of this crate is what the navigation controller, the spiking
//! core and the SpiNNaker board emulation code against: keep names and signatures
//! stable.

pub mod gates;
pub mod memory;
pub mod ppc;
pub mod replay;
pub mod wavefront;

use snn::{Network, PopId, ProjId};

#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error("grid {width}x{height}: {why}")]
    Grid {
        width: u32,
        height: u32,
        why: String,
    },
    #[error("network: {0}")]
    Net(#[from] snn::BuildError),
}

#[derive(Debug, thiserror::Error)]
pub enum BrainError {
    #[error("inject at tick {tick}: tick is in the past (now = {now})")]
    PastTick { tick: u64, now: u64 },
    #[error("inject: IL neuron {neuron} out of range (IL has {size} neurons)")]
    BadNeuron { neuron: u32, size: u32 },
    #[error("CA3 weight entry {index}: {why}")]
    BadWeight { index: usize, why: String },
}

/// Output decoder of the memory (`--decoder` of every binary, feature `clap`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Decoder {
    /// Gate-level DG decoder (paper-compatible).
    #[default]
    #[cfg_attr(feature = "clap", value(name = "gate"))]
    GateLevel,
    /// Compact threshold decoder (large grids).
    Compact,
}

impl Decoder {
    /// The command-line / journal spelling: `gate` or `compact`.
    pub fn name(self) -> &'static str {
        match self {
            Decoder::GateLevel => "gate",
            Decoder::Compact => "compact",
        }
    }
}

pub use vocab::{Layout, Population};

/// The grid → neuron layout of a grid the brain can be built for (2 ≤ W·H ≤ 2^20).
pub fn layout(width: u32, height: u32) -> Result<Layout, BuildError> {
    let n = width as u64 * height as u64;
    if width == 0 || height == 0 || !(2..=(1 << 20)).contains(&n) {
        return Err(BuildError::Grid {
            width,
            height,
            why: "need 2 <= W*H <= 2^20".into(),
        });
    }
    Ok(Layout::new(width, height))
}

#[derive(Clone, Debug)]
pub struct BrainConfig {
    pub width: u32,
    pub height: u32,
    pub decoder: Decoder,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutSpike {
    pub tick: u64,
    /// Il (echo of injections), Ol or PpcOut.
    pub pop: Population,
    pub neuron: u32,
}

/// Memory (DG–CA3–CA1) + PPC wired as docs/model.md#the-network: PPC match inputs CA3cont 2, 3, 4
/// (goal, step, crossroad), opDelay 30, initDelay 7, 4 commands, searching input IL B+8.
pub struct Brain {
    layout: Layout,
    net: Network,
    il: PopId,
    ol: PopId,
    ppc_out: PopId,
    ca3cue: PopId,
    stdp: ProjId,
    decoder: Decoder,
}

impl Brain {
    pub fn new(cfg: &BrainConfig) -> Result<Brain, BuildError> {
        let layout = layout(cfg.width, cfg.height)?;
        let mut net = Network::new();
        net.injector("IL", layout.il_size())?;
        let mem = memory::build(&mut net, &layout, cfg.decoder, "IL")?;
        let b = layout.cue_bits;
        let ppc = ppc::build(
            &mut net,
            "PPC.",
            ppc::PpcParams::NAV,
            ("IL", layout.search()),
            &[("CA3cont", 2), ("CA3cont", 3), ("CA3cont", 4)],
        )?;
        let _ = b;
        Ok(Brain {
            il: net.pop("IL")?,
            ol: net.pop(&mem.ol)?,
            ppc_out: net.pop(&ppc.out)?,
            ca3cue: net.pop(&mem.ca3cue)?,
            stdp: mem.stdp,
            layout,
            net,
            decoder: cfg.decoder,
        })
    }
    pub fn layout(&self) -> &Layout {
        &self.layout
    }
    /// The next tick to be simulated (starts at 0).
    pub fn now(&self) -> u64 {
        self.net.now()
    }
    /// IL neuron `il_neuron` emits a spike at tick `tick` (tick >= now()).
    pub fn inject(&mut self, tick: u64, il_neuron: u32) -> Result<(), BrainError> {
        let now = self.net.now();
        if tick < now {
            return Err(BrainError::PastTick { tick, now });
        }
        if il_neuron >= self.layout.il_size() {
            return Err(BrainError::BadNeuron {
                neuron: il_neuron,
                size: self.layout.il_size(),
            });
        }
        self.net
            .inject(self.il, tick, il_neuron)
            .map_err(|_| BrainError::BadNeuron {
                neuron: il_neuron,
                size: self.layout.il_size(),
            })
    }
    /// Simulate every tick up to and including `tick`, calling `sink` for each IL
    /// echo, OL and PPC-output spike in tick order (IL, OL, PPC within a tick).
    pub fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(OutSpike)) {
        while self.net.now() <= tick {
            let t = self.net.now();
            self.net.step();
            for (id, pop) in [
                (self.il, Population::Il),
                (self.ol, Population::Ol),
                (self.ppc_out, Population::PpcOut),
            ] {
                for &n in self.net.last_spikes(id) {
                    sink(OutSpike {
                        tick: t,
                        pop,
                        neuron: n,
                    });
                }
            }
        }
    }
    /// CA3cue → CA3cont weights as (cue_index = position−1, content 0..8, w), in final_w.txt order.
    pub fn ca3_weights(&self) -> Vec<(u32, u32, f64)> {
        self.net.weights(self.stdp)
    }
    /// Overwrite CA3 weights (0..=6, stored rounded down to the weight resolution).
    pub fn set_ca3_weights(&mut self, w: &[(u32, u32, f64)]) -> Result<(), BrainError> {
        let n = self.layout.positions();
        for (index, &(c, k, x)) in w.iter().enumerate() {
            let why = if c >= n {
                Some(format!(
                    "cue index {c} out of range (grid has {n} positions)"
                ))
            } else if k >= 8 {
                Some(format!("content index {k} out of range (0..8)"))
            } else if !(0.0..=6.0).contains(&x) {
                Some(format!("weight {x} outside [0, 6]"))
            } else {
                None
            };
            if let Some(why) = why {
                return Err(BrainError::BadWeight { index, why });
            }
        }
        self.net
            .set_weights(self.stdp, w)
            .map_err(|e| BrainError::BadWeight {
                index: 0,
                why: e.to_string(),
            })
    }

    // ---- extras (not part of the contract) ----

    /// The underlying network (read-only), e.g. for counts and spike statistics.
    pub fn network(&self) -> &Network {
        &self.net
    }
    pub fn decoder(&self) -> Decoder {
        self.decoder
    }
    /// CA3cue spikes of the tick just simulated (position − 1).
    pub fn last_ca3cue_spikes(&self) -> &[u32] {
        self.net.last_spikes(self.ca3cue)
    }
    /// Weight resolution of the CA3 plastic projection.
    pub fn ca3_resolution(&self) -> f64 {
        memory::stdp_params(self.layout.positions()).resolution()
    }
}
