//! The grid → neuron layout of the memory's input (IL) and output (OL) layers, and
//! the host-side memory operations as lists of `(tick, il_neuron)` injections.
//!
//! Position p (1-based, `p = y·W + x + 1`) is written in binary on the first
//! B = ceil(log2(W·H + 1)) neurons (the cue bits); content neuron k (a
//! [`CellState`](crate::CellState) code) is neuron B + k; IL neuron B + 8 is the
//! PPC's searching input.
use crate::state;
use serde::{Deserialize, Serialize};

/// Length of one memory operation slot in ticks (also the PPC's opDelay).
pub const OP_TICKS: u64 = 30;
/// Offset of the reinforcing recall inside a reinforced learn (after the 3 learn ticks
/// and one slot).
pub const REINFORCE_RECALL: u64 = 3 + OP_TICKS;
/// Ticks between the start of a reinforced learn and the next operation.
pub const REINFORCED_TICKS: u64 = 3 + 2 * OP_TICKS;

/// Number of cue bits for `positions` cells: the bit length of W·H, i.e. the
/// smallest B with 2^B > W·H (position W·H must be writable, 0 means "none").
pub fn cue_bits(positions: u32) -> u32 {
    32 - positions.leading_zeros()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    pub width: u32,
    pub height: u32,
    /// B = ceil(log2(W·H + 1)).
    pub cue_bits: u32,
}

impl Layout {
    pub fn new(width: u32, height: u32) -> Layout {
        Layout {
            width,
            height,
            cue_bits: cue_bits(width.saturating_mul(height)),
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
        self.cue_bits + state::COUNT
    }
    /// IL: cue bits, 8 content neurons, the searching input.
    pub fn il_size(&self) -> u32 {
        self.cue_bits + state::COUNT + 1
    }
    /// OL: cue bits and 8 content neurons.
    pub fn ol_size(&self) -> u32 {
        self.cue_bits + state::COUNT
    }
    /// The cue-bit neurons set for position p, ascending.
    pub fn cue_neurons(&self, p: u32) -> Vec<u32> {
        (0..self.cue_bits).filter(|i| p >> i & 1 == 1).collect()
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
            .filter(move |&&n| n >= b && n < b + state::COUNT)
            .map(move |&n| (n - b) as u8)
    }
    /// learn(p, k): cue bits + content k at t, t+1, t+2.
    pub fn learn(&self, t: u64, p: u32, k: u8) -> Vec<(u64, u32)> {
        let mut v = Vec::new();
        for dt in 0..3 {
            v.extend(self.cue_neurons(p).into_iter().map(|n| (t + dt, n)));
            v.push((t + dt, self.content(k)));
        }
        v
    }
    /// recall(p): cue bits at t.
    pub fn recall(&self, t: u64, p: u32) -> Vec<(u64, u32)> {
        self.cue_neurons(p).into_iter().map(|n| (t, n)).collect()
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
        assert_eq!(Layout::new(4, 4).cue_bits, 5);
        assert_eq!(Layout::new(6, 6).cue_bits, 6);
        assert_eq!(Layout::new(256, 256).cue_bits, 17);
        assert_eq!(cue_bits(1), 1);
        assert_eq!(cue_bits(7), 3);
        assert_eq!(cue_bits(8), 4);
        let c = Layout::new(6, 6);
        assert_eq!(c.cue_neurons(11), vec![0, 1, 3]);
        assert_eq!(c.decode_cue(&[0, 1, 3, 9]), 11);
        assert_eq!(c.search(), 14);
        assert_eq!((c.il_size(), c.ol_size()), (15, 14));
        assert_eq!(c.contents(&[0, 6, 11]).collect::<Vec<_>>(), vec![0, 5]);
    }
}
