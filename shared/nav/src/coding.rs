//! Position / state coding on the IL and OL populations (docs/model.md#sizes-and-coding) and the host-side
//! memory operations (docs/model.md#hippocampal-memory), as lists of `(tick, il_neuron)` injections.
//! Mirrors `brain::Layout` / `brain::ops` so the controller only needs spikes.
use serde::{Deserialize, Serialize};

/// Cell states, the content neuron ids (docs/model.md#sizes-and-coding).
pub mod state {
    pub const UNEXPLORED: u8 = 0;
    pub const START: u8 = 1;
    pub const GOAL: u8 = 2;
    pub const STEP: u8 = 3;
    pub const CROSSROAD: u8 = 4;
    pub const FREE: u8 = 5;
    pub const OBSTACLE: u8 = 6;
    pub const DEAD_END: u8 = 7;
    pub const NAMES: [&str; 8] = [
        "unexplored",
        "start",
        "goal",
        "step",
        "crossroad",
        "free",
        "obstacle",
        "dead end",
    ];
}

/// Ticks between the start of a reinforced learn and the next operation.
pub const REINFORCED_TICKS: u64 = 63;
/// Offset of the reinforcing recall inside a reinforced learn.
pub const REINFORCE_RECALL: u64 = 33;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Coding {
    pub width: u32,
    pub height: u32,
    /// Number of cue bits B = ceil(log2(W·H + 1)).
    pub cue_bits: u32,
}

impl Coding {
    pub fn new(width: u32, height: u32) -> Coding {
        let n = width * height;
        Coding {
            width,
            height,
            cue_bits: 32 - n.leading_zeros(),
        }
    }
    pub fn positions(&self) -> u32 {
        self.width * self.height
    }
    /// IL neuron of content k (also the OL neuron of content k).
    pub fn content(&self, k: u8) -> u32 {
        self.cue_bits + k as u32
    }
    /// IL neuron of the PPC searching input.
    pub fn search(&self) -> u32 {
        self.cue_bits + 8
    }
    pub fn cue_neurons(&self, p: u32) -> impl Iterator<Item = u32> {
        let b = self.cue_bits;
        (0..b).filter(move |i| p >> i & 1 == 1)
    }
    /// Position from the cue-bit neurons among OL ids (others ignored); 0 if none.
    pub fn decode_cue(&self, ol: &[u32]) -> u32 {
        ol.iter()
            .filter(|&&n| n < self.cue_bits)
            .fold(0, |acc, &n| acc | 1 << n)
    }
    /// Content ids (0..8) among OL ids.
    pub fn contents<'a>(&self, ol: &'a [u32]) -> impl Iterator<Item = u8> + 'a {
        let b = self.cue_bits;
        ol.iter()
            .filter(move |&&n| n >= b && n < b + 8)
            .map(move |&n| (n - b) as u8)
    }
    /// learn(p, k): cue bits + content k at t, t+1, t+2.
    pub fn learn(&self, t: u64, p: u32, k: u8) -> Vec<(u64, u32)> {
        let mut v = Vec::new();
        for dt in 0..3 {
            v.extend(self.cue_neurons(p).map(|n| (t + dt, n)));
            v.push((t + dt, self.content(k)));
        }
        v
    }
    /// recall(p): cue bits at t.
    pub fn recall(&self, t: u64, p: u32) -> Vec<(u64, u32)> {
        self.cue_neurons(p).map(|n| (t, n)).collect()
    }
    /// Reinforced learn at T: learn at T..T+2, recall at T+33; next operation at T+63.
    pub fn reinforced_learn(&self, t: u64, p: u32, k: u8) -> (Vec<(u64, u32)>, u64) {
        let mut v = self.learn(t, p, k);
        v.extend(self.recall(t + REINFORCE_RECALL, p));
        (v, t + REINFORCED_TICKS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn bits() {
        assert_eq!(Coding::new(4, 4).cue_bits, 5);
        assert_eq!(Coding::new(6, 6).cue_bits, 6);
        assert_eq!(Coding::new(256, 256).cue_bits, 17);
        let c = Coding::new(6, 6);
        assert_eq!(c.cue_neurons(11).collect::<Vec<_>>(), vec![0, 1, 3]);
        assert_eq!(c.decode_cue(&[0, 1, 3, 9]), 11);
        assert_eq!(c.search(), 14);
        assert_eq!(c.contents(&[0, 6, 11]).collect::<Vec<_>>(), vec![0, 5]);
    }
}
