//! Reading a network out: spikes, voltage traces, weights, counts.
use super::*;

impl Network {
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
