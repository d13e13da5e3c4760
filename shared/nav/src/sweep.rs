//! Memory sweep (docs/model.md#memory-sweep): read the map out of a memory by recalling every position.
use crate::controller::{CoreIo, NavError, Population, Spike};
use std::collections::BTreeMap;
use vocab::{state, Layout};

/// Ticks between consecutive recalls of the sweep.
pub const SWEEP_SPACING: u64 = 10;
/// Tick of the first recall.
pub const SWEEP_START: u64 = 5;

/// Recall positions 1..=W·H on `core` (a fresh memory holding the learned weights)
/// and decode the map. Returns the map (row-major state ids) and the spikes seen.
pub fn sweep_core(
    core: &mut dyn CoreIo,
    layout: Layout,
) -> Result<(Vec<u8>, Vec<Spike>), NavError> {
    let mut spikes = Vec::new();
    let mut by_tick: BTreeMap<u64, Vec<u32>> = BTreeMap::new();
    sweep_chunks(layout, SWEEP_START, |inj, _, hi| {
        core.inject(inj)?;
        let end = SWEEP_START + SWEEP_SPACING * hi as u64 - 1;
        core.run_until(end, &mut |s: Spike| {
            if s.pop == Population::Ol {
                by_tick.entry(s.tick).or_default().push(s.neuron);
            }
            spikes.push(s);
        })
    })?;
    Ok((decode_sweep(layout, &by_tick), spikes))
}

/// The recalls of a sweep whose first recall is at tick `start`, position q at
/// `start + SWEEP_SPACING·(q−1)`, handed to `f(injections, first, last)` in
/// chunks of positions so huge grids do not queue everything at once.
pub fn sweep_chunks(
    layout: Layout,
    start: u64,
    mut f: impl FnMut(&[(u64, u32)], u32, u32) -> Result<(), NavError>,
) -> Result<(), NavError> {
    const CHUNK: u32 = 1024;
    let n = layout.positions();
    let mut p = 1u32;
    while p <= n {
        let hi = (p + CHUNK - 1).min(n);
        let mut inj = Vec::new();
        for q in p..=hi {
            inj.extend(layout.recall(start + SWEEP_SPACING * (q - 1) as u64, q));
        }
        f(&inj, p, hi)?;
        p = hi + 1;
    }
    Ok(())
}

/// docs/model.md#memory-sweep decoding of OL spikes grouped by tick.
pub fn decode_sweep(layout: Layout, by_tick: &BTreeMap<u64, Vec<u32>>) -> Vec<u8> {
    let n = layout.positions();
    let mut map = vec![state::UNEXPLORED; n as usize];
    for (&t, ids) in by_tick {
        let p = layout.decode_cue(ids);
        if p == 0 || p > n {
            continue;
        }
        let Some(next) = by_tick.get(&(t + 1)) else {
            continue;
        };
        let mut fired = [false; 8];
        for k in layout.contents(next) {
            fired[k as usize] = true;
        }
        if fired[state::STEP as usize] || fired[state::CROSSROAD as usize] {
            fired[state::FREE as usize] = false;
        }
        if let Some(k) = (0..8).rev().find(|&k| fired[k]) {
            map[(p - 1) as usize] = k as u8;
        }
    }
    map
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mock::MockCore;
    #[test]
    fn sweep_reads_mock_map() {
        let mut core = MockCore::new(4, 4);
        core.map.insert(3, 4);
        core.map.insert(11, 6);
        core.map.insert(16, 7);
        let (m, _) = sweep_core(&mut core, Layout::new(4, 4)).unwrap();
        let mut want = vec![0u8; 16];
        want[2] = 4;
        want[10] = 6;
        want[15] = 7;
        assert_eq!(m, want);
    }
    #[test]
    fn priority_rule() {
        let c = Layout::new(4, 4);
        let mut bt = BTreeMap::new();
        // position 3 (bits 0,1): step + free → step; position 4: free + obstacle → obstacle
        bt.insert(10, vec![0, 1]);
        bt.insert(11, vec![c.content(3), c.content(5)]);
        bt.insert(20, vec![2]);
        bt.insert(21, vec![c.content(5), c.content(6)]);
        let m = decode_sweep(c, &bt);
        assert_eq!(m[2], 3);
        assert_eq!(m[3], 6);
    }
}
