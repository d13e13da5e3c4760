//! Several robots, one memory (docs/fleet.md): the merge of robots' learned CA3
//! weights into one **joint spiking memory** whose sweep gives the union of what
//! they learned.
//!
//! The rule. A memory holds, per cell p, the content neurons whose weight from cue
//! p is strong enough to fire on a recall; the sweep reads a cell as the highest
//! firing state, except that free (5) yields to step (3) or crossroad (4)
//! (docs/model.md#memory-sweep). The joint weights are the element-wise maximum of
//! the robots' weights, so a content neuron fires for p in the joint memory exactly
//! when it fires in at least one robot's memory, and the joint sweep applies the
//! sweep's own rule to the union. On the decoded maps that is [`combine`]: unexplored
//! (0) is no information, otherwise the higher state id wins and free yields to
//! step/crossroad — an obstacle (6) beats free and path states, a dead end (7)
//! beats everything, the goal (2) beats a start (1). [`merge`] checks that the
//! joint memory's sweep equals the cell-by-cell merge of the maps and fails
//! otherwise.
use crate::core::sweep;
use brain::Decoder;
use std::collections::BTreeMap;
use std::path::Path;

/// One robot's learned memory: its swept map and its CA3 weights.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotMemory {
    /// How the robot is named in outputs (its robot id, or its run directory).
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Row-major cell states (final_map.txt).
    pub map: Vec<u8>,
    /// (cue = position − 1, content, w), final_w.txt.
    pub weights: Vec<(u32, u32, f64)>,
}

/// Two robots' states for one cell → the joint state (see the module docs).
pub fn combine(a: u8, b: u8) -> u8 {
    const FREE: u8 = 5;
    let path = |s: u8| s == 3 || s == 4;
    match (a, b) {
        (0, x) | (x, 0) => x,
        (FREE, x) if path(x) => x,
        (x, FREE) if path(x) => x,
        (x, y) => x.max(y),
    }
}

/// A cell the robots disagree on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Conflict {
    /// 1-based position.
    pub position: u32,
    /// (robot name, its state) for every robot that knows the cell.
    pub states: Vec<(String, u8)>,
    /// The joint state.
    pub joint: u8,
}

/// The joint memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub width: u32,
    pub height: u32,
    /// Cell-by-cell [`combine`] of the robots' maps.
    pub map: Vec<u8>,
    /// Element-wise maximum of the robots' weights (final_w.txt order of the first robot).
    pub weights: Vec<(u32, u32, f64)>,
    /// The memory sweep of `weights` on a fresh brain; equal to `map` ([`merge`] checks).
    pub swept: Vec<u8>,
    pub conflicts: Vec<Conflict>,
}

/// Known (non-zero) cells of a map.
pub fn known(map: &[u8]) -> usize {
    map.iter().filter(|&&s| s != 0).count()
}

/// Reads a run directory (`hipponav run`, a launch's map-store, or a merge output):
/// final_map.txt and final_w.txt; `name` names it in outputs.
pub fn load_run(dir: &Path, name: &str) -> Result<RobotMemory, String> {
    let read = |f: &str| {
        let p = dir.join(f);
        std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))
    };
    let mp = dir.join("final_map.txt");
    let (map, width, height) =
        nav::output::parse_map(&read("final_map.txt")?, &mp.display().to_string())
            .map_err(|e| e.to_string())?;
    let wp = dir.join("final_w.txt");
    let weights = nav::output::parse_weights(&read("final_w.txt")?, &wp.display().to_string())
        .map_err(|e| e.to_string())?;
    let n = width * height;
    if let Some((i, &(c, k, _))) = weights
        .iter()
        .enumerate()
        .find(|(_, &(c, k, _))| c >= n || k >= 8)
    {
        return Err(format!(
            "{}: entry #{i} [{c}, {k}, …] is outside the {width}×{height} memory of final_map.txt",
            wp.display()
        ));
    }
    Ok(RobotMemory {
        name: name.to_string(),
        width,
        height,
        map,
        weights,
    })
}

/// Merge robots' memories into the joint memory: element-wise maximum of the
/// weights, swept on a fresh brain, checked against the cell-by-cell merge of the
/// maps. Errors name the robot (different grid sizes, a map that is not its own
/// weights' sweep) or the cells where the joint sweep and the merged map differ.
pub fn merge(robots: &[RobotMemory], decoder: Decoder) -> Result<Joint, String> {
    let first = robots.first().ok_or("nothing to merge: no robots given")?;
    let (width, height) = (first.width, first.height);
    for r in robots {
        if (r.width, r.height) != (width, height) {
            return Err(format!(
                "{}: grid is {}×{}, but {} is {width}×{height}: memories of different grids cannot be merged",
                r.name, r.width, r.height, first.name
            ));
        }
        if r.map.len() != (width * height) as usize {
            return Err(format!(
                "{}: map has {} cells, expected {width}×{height}",
                r.name,
                r.map.len()
            ));
        }
    }
    let n = (width * height) as usize;
    let mut map = vec![0u8; n];
    let mut conflicts = Vec::new();
    for (i, cell) in map.iter_mut().enumerate() {
        let states: Vec<(String, u8)> = robots
            .iter()
            .filter(|r| r.map[i] != 0)
            .map(|r| (r.name.clone(), r.map[i]))
            .collect();
        *cell = states.iter().fold(0, |acc, &(_, s)| combine(acc, s));
        if states.iter().any(|&(_, s)| s != states[0].1) {
            conflicts.push(Conflict {
                position: i as u32 + 1,
                states,
                joint: *cell,
            });
        }
    }
    let mut max: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    let mut order: Vec<(u32, u32)> = Vec::new();
    for r in robots {
        for &(c, k, w) in &r.weights {
            let e = max.entry((c, k)).or_insert_with(|| {
                order.push((c, k));
                f64::NEG_INFINITY
            });
            *e = e.max(w);
        }
    }
    let weights: Vec<(u32, u32, f64)> = order.iter().map(|&(c, k)| (c, k, max[&(c, k)])).collect();
    let (swept, _) = sweep(width, height, decoder, &weights).map_err(|e| e.to_string())?;
    let diff: Vec<String> = (0..n)
        .filter(|&i| swept[i] != map[i])
        .take(10)
        .map(|i| format!("position {}: sweep {} merge {}", i + 1, swept[i], map[i]))
        .collect();
    if !diff.is_empty() {
        return Err(format!(
            "the joint memory's sweep differs from the merged maps (were the maps swept from these weights?): {}",
            diff.join("; ")
        ));
    }
    Ok(Joint {
        width,
        height,
        map,
        weights,
        swept,
        conflicts,
    })
}

/// Checks that a robot's map is the sweep of its own weights (a run directory
/// whose files do not belong together is refused before merging).
pub fn check_own_sweep(r: &RobotMemory, decoder: Decoder) -> Result<(), String> {
    let (swept, _) = sweep(r.width, r.height, decoder, &r.weights).map_err(|e| e.to_string())?;
    match (0..swept.len()).find(|&i| swept[i] != r.map[i]) {
        None => Ok(()),
        Some(i) => Err(format!(
            "{}: final_map.txt is not the sweep of final_w.txt (position {}: map {}, sweep {})",
            r.name,
            i + 1,
            r.map[i],
            swept[i]
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combine_is_the_sweep_rule() {
        assert_eq!(combine(0, 5), 5);
        assert_eq!(combine(3, 0), 3);
        assert_eq!(combine(5, 3), 3);
        assert_eq!(combine(4, 5), 4);
        assert_eq!(combine(5, 6), 6);
        assert_eq!(combine(3, 7), 7);
        assert_eq!(combine(1, 3), 3);
        assert_eq!(combine(2, 1), 2);
        // Order-free, so the fold over robots does not depend on their order.
        for a in 0..8 {
            for b in 0..8 {
                assert_eq!(combine(a, b), combine(b, a));
                for c in 0..8 {
                    assert_eq!(combine(combine(a, b), c), combine(a, combine(b, c)));
                }
            }
        }
    }
}
