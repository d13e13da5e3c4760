//! Spiking neural network engine with sPyNNaker semantics (docs/model.md#neurons-synapses-and-plasticity): current-based
//! LIF neurons (`IF_curr_exp`) advanced per 1 ms tick, excitatory / inhibitory
//! receptors, integer axonal delays through ring buffers, array spike sources and
//! live injectors, static and STDP projections, spike / voltage recording.
//!
//! PyNN-like use:
//! ```
//! use snn::*;
//! let mut net = Network::new();
//! net.spike_array("in", vec![vec![1]]).unwrap();
//! net.population("n", 1, LifParams::STD).unwrap();
//! net.projection("in", "n", Connector::OneToOne, Synapse::fixed(6.0, 1), Receptor::Excitatory).unwrap();
//! net.record("n", true, false).unwrap();
//! net.run(5);
//! assert_eq!(net.spikes("n").unwrap(), vec![vec![2]]);
//! ```
//!
//! Performance: populations are struct-of-arrays; a LIF neuron is touched only
//! while it is away from rest or has input pending (event-driven), unless most of
//! its population is busy, in which case the population is swept densely.
//! Synapses are stored in CSR rows per pre neuron. Nothing is allocated per tick
//! once the buffers have warmed up. Outputs are bit-identical for identical inputs.
//!
//! Tick order: (1) sources emit the spikes scheduled for tick t and LIF neurons
//! integrate the input that arrives at t; (2) the spikes of t are delivered into
//! the ring slots t+d (plastic rows are updated first, then deliver the new
//! weight); (3) post spikes of t enter the STDP histories (the rule sees them at
//! t+1, the dendritic delay). A projection may target a spike source: the input
//! is dropped but its spikes still act as post spikes for STDP (used by replays).
//!
//! Modules: `build` (populations, projections, recording), `step` (injection and
//! the tick update with its kernels), `readout` (spikes, traces, weights, counts);
//! `neuron` (LIF constants) and `stdp` (the plastic rule).

mod build;
mod error;
mod neuron;
mod readout;
mod stdp;
mod step;

pub use error::{BuildError, RunError};
pub use neuron::LifParams;
pub use stdp::StdpParams;

use neuron::Consts;
use std::collections::BTreeMap;
use stdp::Plastic;

/// Largest supported axonal delay, in ticks.
pub const MAX_DELAY: u32 = 4096;

/// Which synaptic current a projection feeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Receptor {
    Excitatory,
    Inhibitory,
}

/// How pre and post neurons are paired.
#[derive(Clone, Debug, PartialEq)]
pub enum Connector {
    OneToOne,
    AllToAll,
    /// (pre, post) pairs; weight and delay from the synapse type
    FromList(Vec<(u32, u32)>),
    /// (pre, post, weight, delay): per-connection weight and delay override the synapse type's
    FromListWd(Vec<(u32, u32, f64, u32)>),
}

/// Synapse type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Synapse {
    Static { weight: f64, delay: u32 },
    Stdp(StdpParams),
}

impl Synapse {
    pub fn fixed(weight: f64, delay: u32) -> Synapse {
        Synapse::Static { weight, delay }
    }
}

/// Handle of a population (index in creation order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PopId(pub usize);
/// Handle of a projection (index in creation order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ProjId(pub usize);

enum Kind {
    Lif(Box<LifState>),
    /// scheduled spikes (array sources and live injectors share this)
    Source {
        live: bool,
        schedule: BTreeMap<u64, Vec<u32>>,
    },
}

struct LifState {
    params: LifParams,
    c: Consts,
    v: Vec<f64>,
    ie: Vec<f64>,
    ii: Vec<f64>,
    refr: Vec<u32>,
    active: Vec<bool>,
    active_list: Vec<u32>,
    /// active_list is out of date (a dense sweep only maintains `active`)
    list_stale: bool,
    /// ring[slot * size + n] = [exc, inh] weight arriving at that tick
    ring: Vec<[f64; 2]>,
    slots: usize,
    touched: Vec<Vec<u32>>,
    dense: Vec<bool>,
}

struct Pop {
    label: String,
    size: u32,
    kind: Kind,
    /// spikes of the tick just simulated, ascending
    spikes: Vec<u32>,
    out_projs: Vec<usize>,
    /// projections whose post side is this population and that are plastic
    plastic_in: Vec<usize>,
    rec_spikes: Option<Vec<(u64, u32)>>,
    rec_v: Option<Vec<f64>>,
    n_spikes: u64,
}

enum Delays {
    Uniform(u32),
    PerSyn(Vec<u32>),
}

struct Proj {
    post: usize,
    receptor: Receptor,
    row_start: Vec<u32>,
    posts: Vec<u32>,
    weights: Vec<f64>,
    delays: Delays,
    plastic: Option<Plastic>,
    /// every pre neuron i has exactly one synapse, onto post neuron i
    one_to_one: bool,
    name: String,
}

/// A spiking network: populations, projections, a tick clock.
pub struct Network {
    pops: Vec<Pop>,
    projs: Vec<Proj>,
    now: u64,
    started: bool,
}

impl Default for Network {
    fn default() -> Self {
        Self::new()
    }
}
