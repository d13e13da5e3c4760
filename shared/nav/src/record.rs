//! An [`Observer`] that records everything a run produces, with an optional
//! per-iteration progress callback.
use crate::controller::{Checkpoint, IterationReport, Observer, Spike};
use vocab::Heading;

#[derive(Default)]
pub struct Recorder {
    pub spikes: Vec<Spike>,
    /// (position, state, tick) of every reinforced learn.
    pub learns: Vec<(u32, u8, u64)>,
    pub moves: Vec<(u32, u32, Heading, u64)>,
    pub reports: Vec<IterationReport>,
    pub last_checkpoint: Option<Checkpoint>,
    /// Drop IL echo spikes (they are the injections; large on big grids).
    pub skip_il: bool,
    #[allow(clippy::type_complexity)]
    pub progress: Option<Box<dyn FnMut(&IterationReport)>>,
}

impl Recorder {
    /// The host's belief: the last state learned per position (0 if never).
    pub fn learned_map(&self, positions: u32) -> Vec<u8> {
        let mut m = vec![0u8; positions as usize];
        for &(p, k, _) in &self.learns {
            if let Some(c) = m.get_mut(p as usize - 1) {
                *c = k;
            }
        }
        m
    }
}

impl Observer for Recorder {
    fn spike(&mut self, s: &Spike) {
        if !(self.skip_il && s.pop == vocab::Population::Il) {
            self.spikes.push(*s);
        }
    }
    fn learn(&mut self, p: u32, k: u8, tick: u64) {
        self.learns.push((p, k, tick));
    }
    fn moved(&mut self, from: u32, to: u32, dir: Heading, tick: u64) {
        self.moves.push((from, to, dir, tick));
    }
    fn iteration(&mut self, r: &IterationReport, cp: &Checkpoint) {
        if let Some(f) = self.progress.as_mut() {
            f(r);
        }
        self.reports.push(r.clone());
        self.last_checkpoint = Some(cp.clone());
    }
}
