//! A functional stand-in for the spiking core, at the level of memory operations
//! (no neurons): for controller tests that do not need the real network, and for
//! other crates' planner tests. Timing follows docs/model.md#the-network: a recall at t gives OL cue
//! bits at t+6 and the stored content at t+7; a recall in slot k of a PPC search
//! (t = S + 30k, k < 4) of a goal/step/crossroad cell gives PPC output k at t+10.
//! A learn pattern (cue + content at t, t+1, t+2) stores the content immediately.
use crate::controller::{CoreIo, NavError, Population, Spike};
use std::collections::{BTreeMap, HashMap};
use vocab::Layout;

pub struct MockCore {
    layout: Layout,
    now: u64,
    pending: BTreeMap<u64, Vec<u32>>,
    out: BTreeMap<u64, Vec<(Population, u32)>>,
    /// position → state
    pub map: HashMap<u32, u8>,
    last_search: Option<u64>,
    last_learn: Option<(u64, u32)>,
}

impl MockCore {
    pub fn new(width: u32, height: u32) -> MockCore {
        MockCore {
            layout: Layout::new(width, height),
            now: 0,
            pending: BTreeMap::new(),
            out: BTreeMap::new(),
            map: HashMap::new(),
            last_search: None,
            last_learn: None,
        }
    }
    pub fn now(&self) -> u64 {
        self.now
    }

    fn process(&mut self, t: u64, ids: &[u32]) {
        let b = self.layout.cue_bits;
        let p = self.layout.decode_cue(ids);
        if ids.contains(&self.layout.search()) {
            self.last_search = Some(t);
        }
        let content: Vec<u8> = self.layout.contents(ids).collect();
        if let Some(&k) = content.first() {
            // the 2nd/3rd tick of a learn pattern repeat the first
            if self.last_learn != Some((t.saturating_sub(1), p))
                && self.last_learn != Some((t.saturating_sub(2), p))
            {
                self.map.insert(p, k);
                self.last_learn = Some((t, p));
            }
        } else if p != 0 {
            let mut cue: Vec<(Population, u32)> = self
                .layout
                .cue_neurons(p)
                .into_iter()
                .map(|n| (Population::Ol, n))
                .collect();
            self.out.entry(t + 6).or_default().append(&mut cue);
            if let Some(&k) = self.map.get(&p) {
                self.out
                    .entry(t + 7)
                    .or_default()
                    .push((Population::Ol, b + k as u32));
                if let Some(s) = self.last_search {
                    let dt = t - s;
                    if (2..=4).contains(&k) && dt.is_multiple_of(30) && dt / 30 < 4 {
                        self.out
                            .entry(t + 10)
                            .or_default()
                            .push((Population::PpcOut, (dt / 30) as u32));
                    }
                }
            }
        }
    }
}

impl CoreIo for MockCore {
    fn lockstep(&self) -> bool {
        true
    }
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError> {
        for &(t, n) in spikes {
            if t < self.now {
                return Err(NavError::Core(format!(
                    "injection at tick {t} is in the past (now {})",
                    self.now
                )));
            }
            if n > self.layout.search() {
                return Err(NavError::Core(format!("IL neuron {n} does not exist")));
            }
            self.pending.entry(t).or_default().push(n);
        }
        Ok(())
    }

    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        while self.now <= tick {
            let t = self.now;
            if let Some(ids) = self.pending.remove(&t) {
                for &n in &ids {
                    sink(Spike {
                        tick: t,
                        pop: Population::Il,
                        neuron: n,
                    });
                }
                self.process(t, &ids);
            }
            if let Some(mut v) = self.out.remove(&t) {
                v.sort();
                for (pop, n) in v {
                    sink(Spike {
                        tick: t,
                        pop,
                        neuron: n,
                    });
                }
            }
            self.now += 1;
        }
        Ok(())
    }
}
