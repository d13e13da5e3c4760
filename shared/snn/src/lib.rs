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

mod error;
mod neuron;
mod stdp;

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

impl Network {
    pub fn new() -> Network {
        Network {
            pops: Vec::new(),
            projs: Vec::new(),
            now: 0,
            started: false,
        }
    }

    fn add_pop(&mut self, label: &str, size: u32, kind: Kind) -> Result<PopId, BuildError> {
        if self.started {
            return Err(BuildError::AlreadyRunning);
        }
        if self.pops.iter().any(|p| p.label == label) {
            return Err(BuildError::DuplicateLabel(label.to_string()));
        }
        if size == 0 {
            return Err(BuildError::BadPopulation {
                label: label.into(),
                why: "size must be at least 1".into(),
            });
        }
        self.pops.push(Pop {
            label: label.to_string(),
            size,
            kind,
            spikes: Vec::new(),
            out_projs: Vec::new(),
            plastic_in: Vec::new(),
            rec_spikes: None,
            rec_v: None,
            n_spikes: 0,
        });
        Ok(PopId(self.pops.len() - 1))
    }

    /// A population of `size` LIF neurons with parameters `params`.
    pub fn population(
        &mut self,
        label: &str,
        size: u32,
        params: LifParams,
    ) -> Result<PopId, BuildError> {
        params.validate().map_err(|why| BuildError::BadPopulation {
            label: label.into(),
            why,
        })?;
        let n = size as usize;
        let st = LifState {
            params,
            c: Consts::new(&params),
            v: vec![params.v_rest; n],
            ie: vec![0.0; n],
            ii: vec![0.0; n],
            refr: vec![0; n],
            active: vec![false; n],
            active_list: Vec::new(),
            list_stale: false,
            ring: Vec::new(),
            slots: 0,
            touched: Vec::new(),
            dense: Vec::new(),
        };
        let id = self.add_pop(label, size, Kind::Lif(Box::new(st)))?;
        if params.i_offset != 0.0 {
            // a biased neuron is never at rest
            if let Kind::Lif(s) = &mut self.pops[id.0].kind {
                s.active = vec![true; n];
                s.active_list = (0..size).collect();
            }
        }
        Ok(id)
    }

    /// An array spike source: `spikes[i]` are the ticks at which neuron i fires.
    pub fn spike_array(&mut self, label: &str, spikes: Vec<Vec<u64>>) -> Result<PopId, BuildError> {
        let mut schedule: BTreeMap<u64, Vec<u32>> = BTreeMap::new();
        for (i, ts) in spikes.iter().enumerate() {
            for &t in ts {
                schedule.entry(t).or_default().push(i as u32);
            }
        }
        for v in schedule.values_mut() {
            v.sort_unstable();
            v.dedup();
        }
        self.add_pop(
            label,
            spikes.len() as u32,
            Kind::Source {
                live: false,
                schedule,
            },
        )
    }

    /// A live spike injector: spikes are pushed at run time with [`Network::inject`].
    pub fn injector(&mut self, label: &str, size: u32) -> Result<PopId, BuildError> {
        self.add_pop(
            label,
            size,
            Kind::Source {
                live: true,
                schedule: BTreeMap::new(),
            },
        )
    }

    /// Look a population up by label.
    pub fn pop(&self, label: &str) -> Result<PopId, BuildError> {
        self.pops
            .iter()
            .position(|p| p.label == label)
            .map(PopId)
            .ok_or_else(|| BuildError::UnknownPopulation(label.to_string()))
    }

    pub fn size(&self, pop: PopId) -> u32 {
        self.pops[pop.0].size
    }

    pub fn label(&self, pop: PopId) -> &str {
        &self.pops[pop.0].label
    }

    /// Connect `pre` to `post` (labels). Returns the projection handle.
    pub fn projection(
        &mut self,
        pre: &str,
        post: &str,
        connector: Connector,
        synapse: Synapse,
        receptor: Receptor,
    ) -> Result<ProjId, BuildError> {
        if self.started {
            return Err(BuildError::AlreadyRunning);
        }
        let a = self.pop(pre)?.0;
        let b = self.pop(post)?.0;
        let name = format!("#{} {}->{}", self.projs.len(), pre, post);
        let (n_pre, n_post) = (self.pops[a].size, self.pops[b].size);
        let (dw, dd) = match synapse {
            Synapse::Static { weight, delay } => (weight, delay),
            Synapse::Stdp(p) => (p.weight, p.delay),
        };
        // (pre, post, w, d)
        let mut conns: Vec<(u32, u32, f64, u32)> = match connector {
            Connector::OneToOne => {
                if n_pre != n_post {
                    return Err(BuildError::SizeMismatch {
                        proj: name,
                        pre: n_pre,
                        post: n_post,
                    });
                }
                (0..n_pre).map(|i| (i, i, dw, dd)).collect()
            }
            Connector::AllToAll => {
                let mut v = Vec::with_capacity(n_pre as usize * n_post as usize);
                for i in 0..n_pre {
                    for j in 0..n_post {
                        v.push((i, j, dw, dd));
                    }
                }
                v
            }
            Connector::FromList(l) => l.into_iter().map(|(i, j)| (i, j, dw, dd)).collect(),
            Connector::FromListWd(l) => l,
        };
        let check_w = |w: f64| -> Result<(), BuildError> {
            if !w.is_finite() || w < 0.0 {
                return Err(BuildError::BadWeight {
                    proj: name.clone(),
                    weight: w,
                    why: "weights must be finite and >= 0; the receptor gives the sign".into(),
                });
            }
            Ok(())
        };
        for (e, &(i, j, w, d)) in conns.iter().enumerate() {
            if i >= n_pre {
                return Err(BuildError::IndexOutOfRange {
                    proj: name,
                    entry: e,
                    side: "pre",
                    index: i,
                    size: n_pre,
                });
            }
            if j >= n_post {
                return Err(BuildError::IndexOutOfRange {
                    proj: name,
                    entry: e,
                    side: "post",
                    index: j,
                    size: n_post,
                });
            }
            if !(1..=MAX_DELAY).contains(&d) {
                return Err(BuildError::BadDelay {
                    proj: name,
                    delay: d,
                    max: MAX_DELAY,
                });
            }
            check_w(w)?;
        }
        if let Synapse::Stdp(p) = &synapse {
            let bad = |why: &str| BuildError::BadSynapse {
                proj: name.clone(),
                why: why.into(),
            };
            if !(p.tau_plus > 0.0 && p.tau_minus > 0.0) {
                return Err(bad("STDP time constants must be > 0"));
            }
            if !(p.w_min >= 0.0 && p.w_min <= p.w_max && p.w_max.is_finite()) {
                return Err(bad("STDP needs 0 <= w_min <= w_max < inf"));
            }
            if !(p.a_plus.is_finite()
                && p.a_minus.is_finite()
                && p.a_plus >= 0.0
                && p.a_minus >= 0.0)
            {
                return Err(bad("STDP amplitudes must be finite and >= 0"));
            }
            if p.weight_shift > 15 {
                return Err(bad("weight_shift must be 0..=15"));
            }
            for &(_, _, w, _) in &conns {
                if w < p.w_min || w > p.w_max {
                    return Err(BuildError::BadWeight {
                        proj: name.clone(),
                        weight: w,
                        why: format!("plastic weights must lie in [{}, {}]", p.w_min, p.w_max),
                    });
                }
            }
            if conns.iter().any(|c| c.3 != p.delay) {
                return Err(bad("plastic synapses of one projection share one delay"));
            }
        }
        // CSR by pre, then post, then delay
        conns.sort_by_key(|x| (x.0, x.1, x.3));
        let mut row_start = vec![0u32; n_pre as usize + 1];
        for c in &conns {
            row_start[c.0 as usize + 1] += 1;
        }
        for i in 0..n_pre as usize {
            row_start[i + 1] += row_start[i];
        }
        let posts: Vec<u32> = conns.iter().map(|c| c.1).collect();
        let weights: Vec<f64> = conns.iter().map(|c| c.2).collect();
        let d0 = conns.first().map(|c| c.3).unwrap_or(1);
        let delays = if conns.iter().all(|c| c.3 == d0) {
            Delays::Uniform(d0)
        } else {
            Delays::PerSyn(conns.iter().map(|c| c.3).collect())
        };
        let plastic = match &synapse {
            Synapse::Stdp(p) => Some(Plastic::new(p, n_pre, n_post, &weights)),
            Synapse::Static { .. } => None,
        };
        let one_to_one = n_pre as usize == posts.len()
            && posts
                .iter()
                .enumerate()
                .all(|(i, &j)| j as usize == i && row_start[i + 1] as usize == i + 1);
        let id = self.projs.len();
        self.projs.push(Proj {
            one_to_one,
            post: b,
            receptor,
            row_start,
            posts,
            weights,
            delays,
            plastic,
            name,
        });
        self.pops[a].out_projs.push(id);
        if self.projs[id].plastic.is_some() {
            self.pops[b].plastic_in.push(id);
        }
        Ok(ProjId(id))
    }

    /// Record spikes (and optionally the membrane voltage every tick) of a population.
    pub fn record(&mut self, label: &str, spikes: bool, v: bool) -> Result<(), BuildError> {
        let id = self.pop(label)?.0;
        let p = &mut self.pops[id];
        if spikes && p.rec_spikes.is_none() {
            p.rec_spikes = Some(Vec::new());
        }
        if v {
            if !matches!(p.kind, Kind::Lif(_)) {
                return Err(BuildError::BadPopulation {
                    label: label.into(),
                    why: "only LIF populations have a membrane voltage to record".into(),
                });
            }
            if p.rec_v.is_none() {
                p.rec_v = Some(Vec::new());
            }
        }
        Ok(())
    }

    /// The next tick to be simulated.
    pub fn now(&self) -> u64 {
        self.now
    }

    /// Push a spike into a live injector (or array source) population at `tick >= now()`.
    /// A neuron spikes at most once per tick: a repeated (tick, neuron) is merged.
    pub fn inject(&mut self, pop: PopId, tick: u64, neuron: u32) -> Result<(), RunError> {
        let now = self.now;
        let p = &mut self.pops[pop.0];
        if neuron >= p.size {
            return Err(RunError::NeuronOutOfRange {
                pop: p.label.clone(),
                neuron,
                size: p.size,
            });
        }
        if tick < now {
            return Err(RunError::PastTick {
                pop: p.label.clone(),
                tick,
                now,
            });
        }
        match &mut p.kind {
            Kind::Source { schedule, .. } => {
                let v = schedule.entry(tick).or_default();
                if let Err(pos) = v.binary_search(&neuron) {
                    v.insert(pos, neuron);
                }
                Ok(())
            }
            Kind::Lif(_) => Err(RunError::NotInjector(p.label.clone())),
        }
    }

    /// True if the population is a live injector.
    pub fn is_injector(&self, pop: PopId) -> bool {
        matches!(self.pops[pop.0].kind, Kind::Source { live: true, .. })
    }

    fn start(&mut self) {
        if self.started {
            return;
        }
        self.started = true;
        let mut max_delay = vec![0u32; self.pops.len()];
        for pr in &self.projs {
            let d = match &pr.delays {
                Delays::Uniform(d) => *d,
                Delays::PerSyn(v) => v.iter().copied().max().unwrap_or(1),
            };
            max_delay[pr.post] = max_delay[pr.post].max(d);
        }
        for (i, p) in self.pops.iter_mut().enumerate() {
            if let Kind::Lif(s) = &mut p.kind {
                let slots = (max_delay[i] as usize + 1).next_power_of_two();
                s.slots = slots;
                s.ring = vec![[0.0; 2]; slots * p.size as usize];
                s.touched = (0..slots).map(|_| Vec::with_capacity(64)).collect();
                s.dense = vec![false; slots];
                s.active_list.reserve(p.size as usize);
            }
            p.spikes.reserve(p.size as usize);
        }
    }

    /// Simulate `ticks` ticks.
    pub fn run(&mut self, ticks: u64) {
        for _ in 0..ticks {
            self.step();
        }
    }

    /// Simulate one tick (the tick `now()`), then advance the clock.
    pub fn step(&mut self) {
        self.start();
        let t = self.now;
        // 1. neurons: sources emit, LIF neurons integrate
        for p in &mut self.pops {
            p.spikes.clear();
            match &mut p.kind {
                Kind::Source { schedule, .. } => {
                    if let Some(v) = schedule.remove(&t) {
                        p.spikes.extend_from_slice(&v);
                    }
                }
                Kind::Lif(s) => update_lif(s, p.size, t, &mut p.spikes),
            }
            p.n_spikes += p.spikes.len() as u64;
            if let Some(r) = &mut p.rec_spikes {
                r.extend(p.spikes.iter().map(|&n| (t, n)));
            }
            if let (Some(r), Kind::Lif(s)) = (&mut p.rec_v, &p.kind) {
                r.extend_from_slice(&s.v);
            }
        }
        // 2. propagate this tick's spikes (plastic rows are updated before delivery)
        for a in 0..self.pops.len() {
            if self.pops[a].spikes.is_empty() {
                continue;
            }
            let spikes = std::mem::take(&mut self.pops[a].spikes);
            for k in 0..self.pops[a].out_projs.len() {
                let pi = self.pops[a].out_projs[k];
                let proj = &mut self.projs[pi];
                let post = &mut self.pops[proj.post];
                deliver(proj, post, &spikes, t);
            }
            self.pops[a].spikes = spikes;
        }
        // 3. post spikes of this tick enter the STDP histories (seen from t+1 on)
        for b in 0..self.pops.len() {
            if self.pops[b].spikes.is_empty() || self.pops[b].plastic_in.is_empty() {
                continue;
            }
            for k in 0..self.pops[b].plastic_in.len() {
                let pi = self.pops[b].plastic_in[k];
                if let Some(pl) = &mut self.projs[pi].plastic {
                    for &n in &self.pops[b].spikes {
                        pl.post_spike(n as usize, t);
                    }
                }
            }
        }
        if t % 4096 == 4095 {
            for pr in &mut self.projs {
                if let Some(pl) = &mut pr.plastic {
                    pl.prune();
                }
            }
        }
        self.now += 1;
    }

    /// Spikes (ascending neuron ids) of a population in the tick just simulated.
    pub fn last_spikes(&self, pop: PopId) -> &[u32] {
        &self.pops[pop.0].spikes
    }

    /// Recorded spikes of a population as one list of ticks per neuron.
    pub fn spikes(&self, label: &str) -> Result<Vec<Vec<u64>>, BuildError> {
        let id = self.pop(label)?.0;
        let p = &self.pops[id];
        let mut out = vec![Vec::new(); p.size as usize];
        if let Some(r) = &p.rec_spikes {
            for &(t, n) in r {
                out[n as usize].push(t);
            }
        }
        Ok(out)
    }

    /// Recorded spikes of a population as (tick, neuron) in tick order.
    pub fn spike_events(&self, label: &str) -> Result<&[(u64, u32)], BuildError> {
        let id = self.pop(label)?.0;
        Ok(self.pops[id].rec_spikes.as_deref().unwrap_or(&[]))
    }

    /// Recorded membrane voltages: one row (all neurons) per simulated tick since recording began.
    pub fn v_trace(&self, label: &str) -> Result<Vec<Vec<f64>>, BuildError> {
        let id = self.pop(label)?.0;
        let p = &self.pops[id];
        let n = p.size as usize;
        Ok(p.rec_v
            .as_ref()
            .map(|r| r.chunks(n).map(|c| c.to_vec()).collect())
            .unwrap_or_default())
    }

    /// Current weights of a projection as [pre, post, w], ordered by pre then post.
    pub fn weights(&self, proj: ProjId) -> Vec<(u32, u32, f64)> {
        let pr = &self.projs[proj.0];
        let mut out = Vec::with_capacity(pr.posts.len());
        for i in 0..pr.row_start.len() - 1 {
            for s in pr.row_start[i] as usize..pr.row_start[i + 1] as usize {
                let w = match &pr.plastic {
                    Some(pl) => pl.weight_of(pl.stored[s]),
                    None => pr.weights[s],
                };
                out.push((i as u32, pr.posts[s], w));
            }
        }
        out
    }

    /// Overwrite weights of existing synapses ([pre, post, w]); plastic weights are
    /// stored rounded down to the projection's resolution.
    pub fn set_weights(&mut self, proj: ProjId, w: &[(u32, u32, f64)]) -> Result<(), RunError> {
        let pr = self
            .projs
            .get_mut(proj.0)
            .ok_or(RunError::NoSuchProjection(proj.0))?;
        for &(i, j, x) in w {
            let bad = |why: String| RunError::BadWeight {
                proj: proj.0,
                pre: i,
                post: j,
                weight: x,
                why,
            };
            if !x.is_finite() || x < 0.0 {
                return Err(bad("weights must be finite and >= 0".into()));
            }
            if i as usize + 1 >= pr.row_start.len() {
                return Err(RunError::NoSuchSynapse {
                    proj: proj.0,
                    pre: i,
                    post: j,
                });
            }
            let r = pr.row_start[i as usize] as usize..pr.row_start[i as usize + 1] as usize;
            let s = match pr.posts[r.clone()].binary_search(&j) {
                Ok(k) => r.start + k,
                Err(_) => {
                    return Err(RunError::NoSuchSynapse {
                        proj: proj.0,
                        pre: i,
                        post: j,
                    })
                }
            };
            match &mut pr.plastic {
                Some(pl) => {
                    let st = pl.store(x);
                    if !pl.in_range(st) {
                        return Err(bad("outside the STDP weight range".into()));
                    }
                    pl.stored[s] = st;
                }
                None => pr.weights[s] = x,
            }
        }
        Ok(())
    }

    pub fn projection_name(&self, proj: ProjId) -> &str {
        &self.projs[proj.0].name
    }

    /// Total neurons (LIF + sources), total synapses, LIF neurons.
    pub fn counts(&self) -> (u64, u64, u64) {
        let n = self.pops.iter().map(|p| p.size as u64).sum();
        let l = self
            .pops
            .iter()
            .filter(|p| matches!(p.kind, Kind::Lif(_)))
            .map(|p| p.size as u64)
            .sum();
        let s = self.projs.iter().map(|p| p.posts.len() as u64).sum();
        (n, s, l)
    }

    /// Spikes emitted so far by LIF populations (sources excluded).
    pub fn lif_spikes(&self) -> u64 {
        self.pops
            .iter()
            .filter(|p| matches!(p.kind, Kind::Lif(_)))
            .map(|p| p.n_spikes)
            .sum()
    }

    /// Spikes emitted so far by one population.
    pub fn pop_spikes(&self, pop: PopId) -> u64 {
        self.pops[pop.0].n_spikes
    }

    /// Parameters of a LIF population.
    pub fn params(&self, pop: PopId) -> Option<LifParams> {
        match &self.pops[pop.0].kind {
            Kind::Lif(s) => Some(s.params),
            _ => None,
        }
    }
}

/// Advance all neurons of one LIF population by one tick.
#[inline(never)]
fn update_lif(s: &mut LifState, size: u32, t: u64, spikes: &mut Vec<u32>) {
    let slot = (t as usize) & (s.slots - 1);
    let size = size as usize;
    let LifState {
        c,
        v,
        ie,
        ii,
        refr,
        active,
        active_list,
        list_stale,
        ring,
        touched,
        dense,
        ..
    } = s;
    let touched_now = &mut touched[slot];
    if !*list_stale && active_list.is_empty() && touched_now.is_empty() && !dense[slot] {
        return; // nothing pending, everyone at rest
    }
    let c = *c;
    let ring = &mut ring[slot * size..(slot + 1) * size];
    let (v, ie, ii, refr, active) = (
        &mut v[..size],
        &mut ie[..size],
        &mut ii[..size],
        &mut refr[..size],
        &mut active[..size],
    );
    let busy = if *list_stale { size } else { active_list.len() };
    let dense_sweep = dense[slot] || (busy + touched_now.len()) * 8 > size;
    if dense_sweep {
        // Sweep everyone without branching on activity: a neuron exactly at rest
        // with no input stays exactly at rest, so this is bit-identical.
        for n in 0..size {
            let cell = ring[n];
            ring[n] = [0.0; 2];
            let (sp, act) = c.tick(&mut v[n], &mut ie[n], &mut ii[n], &mut refr[n], cell);
            if sp {
                spikes.push(n as u32);
            }
            active[n] = act;
        }
        *list_stale = true;
    } else {
        if *list_stale {
            active_list.clear();
            active_list.extend((0..size as u32).filter(|&n| active[n as usize]));
            *list_stale = false;
        }
        for &n in touched_now.iter() {
            if !active[n as usize] {
                active[n as usize] = true;
                active_list.push(n);
            }
        }
        let mut k = 0;
        while k < active_list.len() {
            let n = active_list[k] as usize;
            let cell = ring[n];
            ring[n] = [0.0; 2];
            let (sp, act) = c.tick(&mut v[n], &mut ie[n], &mut ii[n], &mut refr[n], cell);
            if sp {
                spikes.push(n as u32);
            }
            if act {
                k += 1;
            } else {
                active[n] = false;
                active_list.swap_remove(k);
            }
        }
        spikes.sort_unstable();
    }
    touched_now.clear();
    dense[slot] = false;
}

/// Deliver the spikes of `proj`'s pre population emitted at tick `t`.
#[inline(never)]
fn deliver(proj: &mut Proj, post: &mut Pop, spikes: &[u32], t: u64) {
    let r = match proj.receptor {
        Receptor::Excitatory => 0,
        Receptor::Inhibitory => 1,
    };
    // plastic rows: deferred STDP update first, then the new weight is delivered
    if let Some(pl) = &mut proj.plastic {
        for &i in spikes {
            let rg = proj.row_start[i as usize] as usize..proj.row_start[i as usize + 1] as usize;
            pl.pre_spike(i as usize, t, rg.clone(), &proj.posts);
            for s in rg {
                proj.weights[s] = pl.weight_of(pl.stored[s]);
            }
        }
    }
    let s = match &mut post.kind {
        Kind::Lif(s) => s,
        // a source ignores input (allowed so recorded trains can drive STDP replays)
        Kind::Source { .. } => return,
    };
    let size = post.size as usize;
    let mask = s.slots - 1;
    let dense_limit = size / 8;
    let LifState {
        ring,
        touched,
        dense,
        ..
    } = &mut **s;
    match &proj.delays {
        Delays::Uniform(d) => {
            let slot = (t as usize + *d as usize) & mask;
            let ring = &mut ring[slot * size..(slot + 1) * size];
            let tl = &mut touched[slot];
            let mut dn = dense[slot];
            let (rs, posts, weights) = (&proj.row_start[..], &proj.posts[..], &proj.weights[..]);
            if proj.one_to_one && dn {
                for &i in spikes {
                    ring[i as usize][r] += weights[i as usize];
                }
                return;
            }
            for &i in spikes {
                let rg = rs[i as usize] as usize..rs[i as usize + 1] as usize;
                let (ps, ws) = (&posts[rg.clone()], &weights[rg]);
                if dn {
                    for (&j, &w) in ps.iter().zip(ws) {
                        ring[j as usize][r] += w;
                    }
                } else {
                    for (&j, &w) in ps.iter().zip(ws) {
                        let cell = &mut ring[j as usize];
                        if !dn && cell[0] == 0.0 && cell[1] == 0.0 {
                            tl.push(j);
                            if tl.len() > dense_limit {
                                dn = true;
                            }
                        }
                        cell[r] += w;
                    }
                }
            }
            dense[slot] = dn;
        }
        Delays::PerSyn(ds) => {
            for &i in spikes {
                let rg =
                    proj.row_start[i as usize] as usize..proj.row_start[i as usize + 1] as usize;
                for s in rg {
                    let slot = (t as usize + ds[s] as usize) & mask;
                    let j = proj.posts[s];
                    let cell = &mut ring[slot * size + j as usize];
                    if !dense[slot] && cell[0] == 0.0 && cell[1] == 0.0 {
                        touched[slot].push(j);
                        if touched[slot].len() > dense_limit {
                            dense[slot] = true;
                        }
                    }
                    cell[r] += proj.weights[s];
                }
            }
        }
    }
}
