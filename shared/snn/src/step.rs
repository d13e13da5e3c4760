//! Running a network: injection, the per-tick update (LIF integration, delivery
//! through the delay rings, STDP) and its kernels.
use super::*;

impl Network {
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
