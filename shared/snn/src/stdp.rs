//! The STDP rule of docs/model.md#neurons-synapses-and-plasticity as sPyNNaker 7 computes it on the board: spike-pair,
//! additive weights, fixed-point traces through an exponential table, updates
//! deferred to pre spikes, dendritic delay 1, s16.15 arithmetic, weights stored
//! rounded down to the synaptic weight resolution.

use std::collections::BTreeMap;

/// Parameters of a plastic (STDP) synapse type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StdpParams {
    pub tau_plus: f64,
    pub tau_minus: f64,
    pub a_plus: f64,
    pub a_minus: f64,
    pub w_min: f64,
    pub w_max: f64,
    /// initial weight of every synapse (from-list connectors may override)
    pub weight: f64,
    /// axonal delay in ticks (the rule itself treats 1 tick as dendritic)
    pub delay: u32,
    /// stored weights have resolution 2^-(15 - weight_shift); see [`StdpParams::shift_for_max_input`]
    pub weight_shift: u32,
}

impl StdpParams {
    /// sPyNNaker's ring-buffer shift for a post neuron whose largest possible
    /// summed input is `max_input`: `ceil(log2(max_input))`, clamped to 0..=15
    /// (15 = unit resolution; beyond it w_max = 6 would no longer be representable).
    pub fn shift_for_max_input(max_input: f64) -> u32 {
        if max_input.is_nan() || max_input <= 1.0 {
            return 0;
        }
        (max_input.log2().ceil() as u32).min(15)
    }
    /// The weight resolution 2^-(15 - weight_shift).
    pub fn resolution(&self) -> f64 {
        (2.0f64).powi(self.weight_shift as i32 - 15)
    }
}

/// E[k] = floor(2048·e^(−k/τ)) until it reaches 0.
pub(crate) fn exp_table(tau: f64) -> Vec<i64> {
    let mut t = Vec::new();
    for k in 0..4096 {
        let e = (2048.0 * (-(k as f64) / tau).exp()).floor() as i64;
        if e <= 0 {
            break;
        }
        t.push(e);
    }
    t
}

const ONE: i64 = 2048; // trace fixed point 1.0
const S1615: f64 = 32768.0;

#[inline]
fn decay(table: &[i64], trace: i64, dt: u64) -> i64 {
    match table.get(dt as usize) {
        Some(&e) => (trace * e) >> 11,
        None => 0,
    }
}

/// State of one plastic projection (rows by pre neuron).
pub(crate) struct Plastic {
    pub shift: u32,
    e_plus: Vec<i64>,
    e_minus: Vec<i64>,
    a_plus: i64,
    a_minus: i64,
    w_min: i64,
    w_max: i64,
    /// stored weights in units of the resolution, per synapse (CSR order)
    pub stored: Vec<i64>,
    /// per pre neuron: last spike tick and trace right after it
    pre_last: Vec<Option<(u64, i64)>>,
    /// per post neuron: (tick, trace after the spike) of its spikes still needed
    post_hist: Vec<Vec<(u64, i64)>>,
    /// how many pre neurons have their last spike at a given tick (for pruning)
    pre_last_count: BTreeMap<u64, u32>,
}

impl Plastic {
    pub fn new(p: &StdpParams, n_pre: u32, n_post: u32, weights: &[f64]) -> Plastic {
        let res = p.resolution();
        let stored = weights.iter().map(|w| (w / res).floor() as i64).collect();
        Plastic {
            shift: p.weight_shift,
            e_plus: exp_table(p.tau_plus),
            e_minus: exp_table(p.tau_minus),
            a_plus: (p.a_plus * S1615).round() as i64,
            a_minus: (p.a_minus * S1615).round() as i64,
            w_min: (p.w_min * S1615).round() as i64,
            w_max: (p.w_max * S1615).round() as i64,
            stored,
            pre_last: vec![None; n_pre as usize],
            post_hist: vec![Vec::new(); n_post as usize],
            pre_last_count: BTreeMap::new(),
        }
    }

    pub fn weight_of(&self, stored: i64) -> f64 {
        stored as f64 * (2.0f64).powi(self.shift as i32 - 15)
    }

    pub fn store(&self, w: f64) -> i64 {
        (w / (2.0f64).powi(self.shift as i32 - 15)).floor() as i64
    }

    pub fn in_range(&self, stored: i64) -> bool {
        let w = stored << self.shift;
        w >= self.w_min && w <= self.w_max
    }

    /// Deferred update of one synapse at a pre spike at `t` (its row's previous
    /// pre spike is `last`). Returns the new stored weight.
    #[inline]
    fn update(&self, last: Option<(u64, i64)>, t: u64, post: usize, stored: i64) -> i64 {
        let mut w = stored << self.shift; // s16.15
        let hist = &self.post_hist[post];
        if let Some((t0, tr0)) = last {
            // post spikes tp with t0-1 < tp <= t-1, seen by the rule at tp+1
            let start = hist.partition_point(|&(tp, _)| tp < t0);
            for &(tp, _) in &hist[start..] {
                if tp + 1 > t {
                    break;
                }
                let dt = tp + 1 - t0;
                if dt as usize >= self.e_plus.len() {
                    break;
                }
                let x = decay(&self.e_plus, tr0, dt);
                w = (w + ((self.a_plus * x) >> 11)).min(self.w_max);
            }
        }
        // depression by the latest post spike tp <= t-1
        if let Some(&(tp, trp)) = hist.iter().rev().find(|&&(tp, _)| tp < t) {
            let dt = t - (tp + 1);
            let y = decay(&self.e_minus, trp, dt);
            w = (w - ((self.a_minus * y) >> 11)).max(self.w_min);
        }
        w >> self.shift
    }

    /// Process a pre spike of neuron `pre` at `t` over its synapses `range`.
    pub fn pre_spike(&mut self, pre: usize, t: u64, range: std::ops::Range<usize>, posts: &[u32]) {
        let last = self.pre_last[pre];
        for s in range {
            let nw = self.update(last, t, posts[s] as usize, self.stored[s]);
            self.stored[s] = nw;
        }
        let trace = match last {
            Some((t0, tr0)) => decay(&self.e_plus, tr0, t - t0) + ONE,
            None => ONE,
        };
        if let Some((t0, _)) = last {
            if let Some(c) = self.pre_last_count.get_mut(&t0) {
                *c -= 1;
                if *c == 0 {
                    self.pre_last_count.remove(&t0);
                }
            }
        }
        *self.pre_last_count.entry(t).or_insert(0) += 1;
        self.pre_last[pre] = Some((t, trace));
    }

    pub fn post_spike(&mut self, post: usize, t: u64) {
        let h = &mut self.post_hist[post];
        let trace = match h.last() {
            Some(&(tp, trp)) => decay(&self.e_minus, trp, t - tp) + ONE,
            None => ONE,
        };
        h.push((t, trace));
    }

    /// Drop post spikes that no pre neuron's next update can see any more: an
    /// entry tp is needed only while some pre neuron's last spike t0 satisfies
    /// tp+1-t0 < table length and t0 <= tp; the latest entry is always kept.
    pub fn prune(&mut self) {
        let len = self.e_plus.len() as u64;
        let counts = &self.pre_last_count;
        for h in &mut self.post_hist {
            if h.len() <= 1 {
                continue;
            }
            let last = h.len() - 1;
            let mut i = 0;
            h.retain(|&(tp, _)| {
                let keep = i == last || {
                    let lo = (tp + 2).saturating_sub(len);
                    counts.range(lo..=tp).next().is_some()
                };
                i += 1;
                keep
            });
        }
    }
}
