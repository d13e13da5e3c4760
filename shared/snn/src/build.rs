//! Building a network: populations, spike sources, injectors, projections, recording.
use super::*;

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
}
