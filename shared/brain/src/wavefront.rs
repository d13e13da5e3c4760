//! The spiking wavefront planner network (docs/wavefront.md#the-network): one LIF
//! neuron per grid cell, a synapse from every cell to each of its 4 neighbours with
//! a fixed delay, and an injector that stimulates the goal's neuron. A spike started
//! at the goal spreads as a wave, and a cell's first spike comes `delay` ticks per
//! step of its shortest path to the goal: first-spike times are distances.
//!
//! Gating: a cell may be closed (an obstacle, or unexplored when planning over the
//! known map only). Every synapse *into* a closed cell has weight 0, so the wave
//! never enters it; open cells' incoming synapses have weight 6 (one spike fires
//! the neuron in the tick it arrives). The caller decides what is open — the
//! navigation reads it out of the hippocampal memory.
//!
//! Each neuron fires at most once per wave: its refractory period (2·delay + 1
//! ticks) covers the echo from the neighbours it excited, which arrives 2·delay
//! ticks after its own spike (on a 4-grid, neighbours' distances differ by exactly
//! one). The network is reused from plan to plan; a new wave starts only after the
//! previous one has died out and every neuron is out of its refractory period, so
//! a wave never depends on the ones before.
use crate::BuildError;
use snn::{Connector, LifParams, Network, PopId, ProjId, Receptor, Synapse};

/// Wave parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WaveParams {
    /// Synaptic delay between neighbouring cells, ticks (≥ 1).
    pub delay: u32,
}

impl Default for WaveParams {
    fn default() -> Self {
        WaveParams { delay: 1 }
    }
}

/// Weight of an open cell's incoming synapse: one spike fires a STD-like neuron in
/// the tick it arrives (like the PPC's delay chain, docs/model.md#ppc).
pub const OPEN_WEIGHT: f64 = 6.0;

/// The result of one wave.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WaveRun {
    /// First-spike tick of every cell (row-major index = position − 1) relative to the
    /// goal neuron's spike; `None`: the wave never reached it.
    pub first: Vec<Option<u32>>,
    /// Ticks simulated for this wave (goal stimulus to the tick the wave died out).
    pub ticks: u64,
    /// Spikes of the cell population in this wave.
    pub spikes: u64,
}

/// The wavefront network of a W×H grid.
pub struct Wavefront {
    width: u32,
    height: u32,
    params: WaveParams,
    net: Network,
    cells: PopId,
    stim: PopId,
    lateral: ProjId,
    /// Which cells are open in the current weights.
    open: Vec<bool>,
    /// Synapses into each cell: (pre, post) pairs.
    into: Vec<Vec<u32>>,
    /// Earliest tick the next wave may start (every neuron at rest).
    quiet_at: u64,
}

impl Wavefront {
    pub fn new(width: u32, height: u32, params: WaveParams) -> Result<Wavefront, BuildError> {
        // The same grid limits as every other brain network.
        let n = crate::layout(width, height)?.positions();
        if params.delay == 0 || params.delay > 1000 {
            return Err(BuildError::Grid {
                width,
                height,
                why: format!("wave delay {} must be 1..=1000 ticks", params.delay),
            });
        }
        let mut net = Network::new();
        let stim = net.injector("Wave.Goal", n)?;
        let cell_params = LifParams {
            tau_refrac: (2 * params.delay + 1) as f64,
            ..LifParams::STD
        };
        let cells = net.population("Wave.Cell", n, cell_params)?;
        net.projection(
            "Wave.Goal",
            "Wave.Cell",
            Connector::OneToOne,
            Synapse::fixed(OPEN_WEIGHT, 1),
            Receptor::Excitatory,
        )?;
        let mut conns = Vec::with_capacity(4 * n as usize);
        let mut into = vec![Vec::new(); n as usize];
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                let mut nb = |j: u32| {
                    conns.push((i, j, 0.0, params.delay));
                    into[j as usize].push(i);
                };
                if y > 0 {
                    nb(i - width);
                }
                if x > 0 {
                    nb(i - 1);
                }
                if y + 1 < height {
                    nb(i + width);
                }
                if x + 1 < width {
                    nb(i + 1);
                }
            }
        }
        let lateral = net.projection(
            "Wave.Cell",
            "Wave.Cell",
            Connector::FromListWd(conns),
            Synapse::fixed(0.0, params.delay),
            Receptor::Excitatory,
        )?;
        Ok(Wavefront {
            width,
            height,
            params,
            net,
            cells,
            stim,
            lateral,
            open: vec![false; n as usize],
            into,
            quiet_at: 0,
        })
    }

    pub fn params(&self) -> WaveParams {
        self.params
    }
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    /// The underlying network (counts, statistics).
    pub fn network(&self) -> &Network {
        &self.net
    }

    /// Open or close cells: synapses into a cell get weight 6 (open) or 0 (closed).
    fn gate(&mut self, open: &[bool]) -> Result<(), String> {
        let mut w = Vec::new();
        for (j, (&want, have)) in open.iter().zip(self.open.iter_mut()).enumerate() {
            if want != *have {
                let x = if want { OPEN_WEIGHT } else { 0.0 };
                w.extend(self.into[j].iter().map(|&i| (i, j as u32, x)));
                *have = want;
            }
        }
        self.net
            .set_weights(self.lateral, &w)
            .map_err(|e| e.to_string())
    }

    /// One wave from cell index `goal` (position − 1) over the cells with `open[i]`.
    /// The goal's neuron is stimulated whether or not it is open.
    pub fn wave(&mut self, goal: u32, open: &[bool]) -> Result<WaveRun, String> {
        let n = (self.width * self.height) as usize;
        if open.len() != n {
            return Err(format!(
                "gating has {} cells, the {}×{} wave network needs {n}",
                open.len(),
                self.width,
                self.height
            ));
        }
        if goal as usize >= n {
            return Err(format!(
                "goal cell index {goal} outside the grid ({n} cells)"
            ));
        }
        self.gate(open)?;
        let t0 = self.net.now().max(self.quiet_at);
        while self.net.now() < t0 {
            self.net.step();
        }
        self.net
            .inject(self.stim, t0, goal)
            .map_err(|e| e.to_string())?;
        let d = self.params.delay as u64;
        // The goal fires one tick after its stimulus; cells at distance k fire k·delay
        // ticks later. Nothing can be pending once `delay` ticks passed without a spike.
        let limit = t0 + 2 + d * (n as u64 + 1);
        let mut first = vec![None; n];
        let mut last_spike = t0 + 1;
        let mut spikes = 0u64;
        let origin = t0 + 1;
        loop {
            let t = self.net.now();
            self.net.step();
            let sp = self.net.last_spikes(self.cells);
            if !sp.is_empty() {
                last_spike = t;
                for &c in sp {
                    spikes += 1;
                    let slot = &mut first[c as usize];
                    if slot.is_none() {
                        *slot = Some((t - origin) as u32);
                    }
                }
            }
            if (t > origin && t >= last_spike + d) || t >= limit {
                break;
            }
        }
        self.quiet_at = last_spike + 2 * d + 3;
        Ok(WaveRun {
            first,
            ticks: self.net.now() - t0,
            spikes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bfs(w: u32, h: u32, goal: u32, open: &[bool]) -> Vec<Option<u32>> {
        let n = (w * h) as usize;
        let mut d = vec![None; n];
        d[goal as usize] = Some(0);
        let mut q = std::collections::VecDeque::from([goal]);
        while let Some(i) = q.pop_front() {
            let (x, y) = (i % w, i / w);
            let mut nbs = Vec::new();
            if y > 0 {
                nbs.push(i - w);
            }
            if x > 0 {
                nbs.push(i - 1);
            }
            if y + 1 < h {
                nbs.push(i + w);
            }
            if x + 1 < w {
                nbs.push(i + 1);
            }
            for j in nbs {
                if open[j as usize] && d[j as usize].is_none() {
                    d[j as usize] = Some(d[i as usize].unwrap() + 1);
                    q.push_back(j);
                }
            }
        }
        d
    }

    #[test]
    fn first_spikes_are_bfs_distances_times_delay() {
        let mut s = 0x1234_5678_9abc_def1u64;
        let mut rnd = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for delay in [1u32, 3] {
            for (w, h) in [(2, 3), (7, 5), (16, 16), (9, 1 + 1)] {
                let mut net = Wavefront::new(w, h, WaveParams { delay }).unwrap();
                // Several waves on one network: each independent of the previous.
                for _ in 0..6 {
                    let n = (w * h) as usize;
                    let open: Vec<bool> = (0..n).map(|_| rnd() % 100 >= 30).collect();
                    let goal = (rnd() % n as u64) as u32;
                    let r = net.wave(goal, &open).unwrap();
                    let want = bfs(w, h, goal, &open);
                    let got: Vec<Option<u32>> = r
                        .first
                        .iter()
                        .map(|f| {
                            f.map(|t| {
                                assert_eq!(t % delay, 0);
                                t / delay
                            })
                        })
                        .collect();
                    assert_eq!(got, want, "{w}x{h} delay {delay} goal {goal}");
                    // Each reached neuron fired exactly once.
                    assert_eq!(r.spikes, want.iter().flatten().count() as u64);
                }
            }
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(Wavefront::new(1, 1, WaveParams::default()).is_err());
        assert!(Wavefront::new(4, 4, WaveParams { delay: 0 }).is_err());
        let mut net = Wavefront::new(4, 4, WaveParams::default()).unwrap();
        assert!(net.wave(16, &[true; 16]).unwrap_err().contains("outside"));
        assert!(net.wave(0, &[true; 15]).unwrap_err().contains("needs 16"));
    }
}
