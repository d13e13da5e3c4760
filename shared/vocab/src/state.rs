//! Cell states: what the memory stores about a cell. The code of a state is the
//! index of its content neuron (IL/OL neuron `B + code`).
use serde::{Deserialize, Serialize};
use std::fmt;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum CellState {
    Unexplored = 0,
    Start = 1,
    Goal = 2,
    /// A step of the robot's path.
    Step = 3,
    Crossroad = 4,
    Free = 5,
    Obstacle = 6,
    DeadEnd = 7,
}

impl CellState {
    pub const ALL: [CellState; 8] = [
        CellState::Unexplored,
        CellState::Start,
        CellState::Goal,
        CellState::Step,
        CellState::Crossroad,
        CellState::Free,
        CellState::Obstacle,
        CellState::DeadEnd,
    ];
    /// The one name table, indexed by code (the serde names too).
    pub const NAMES: [&'static str; 8] = [
        "unexplored",
        "start",
        "goal",
        "step",
        "crossroad",
        "free",
        "obstacle",
        "dead_end",
    ];

    pub fn code(self) -> u8 {
        self as u8
    }
    pub fn from_code(k: u8) -> Option<CellState> {
        CellState::ALL.get(k as usize).copied()
    }
    /// Machine name (`dead_end`): JSON, CSV, logs.
    pub fn name(self) -> &'static str {
        CellState::NAMES[self as usize]
    }
    /// The name for prose and legends (`dead end`).
    pub fn label(self) -> String {
        self.name().replace('_', " ")
    }
    /// Name of a raw code, `"?"` if it is not a state.
    pub fn name_of(k: u8) -> &'static str {
        CellState::from_code(k).map_or("?", CellState::name)
    }
    /// Legend label of a raw code, `"?"` if it is not a state.
    pub fn label_of(k: u8) -> String {
        CellState::from_code(k).map_or("?".into(), CellState::label)
    }
}

impl fmt::Display for CellState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for CellState {
    type Err = String;
    fn from_str(s: &str) -> Result<CellState, String> {
        let t = s.trim().replace(' ', "_").to_ascii_lowercase();
        CellState::ALL
            .into_iter()
            .find(|k| k.name() == t)
            .ok_or_else(|| {
                format!(
                    "`{s}` is not a cell state ({})",
                    CellState::NAMES.join(", ")
                )
            })
    }
}

/// The state codes as `u8` (maps are `Vec<u8>` of codes).
pub const UNEXPLORED: u8 = CellState::Unexplored as u8;
pub const START: u8 = CellState::Start as u8;
pub const GOAL: u8 = CellState::Goal as u8;
pub const STEP: u8 = CellState::Step as u8;
pub const CROSSROAD: u8 = CellState::Crossroad as u8;
pub const FREE: u8 = CellState::Free as u8;
pub const OBSTACLE: u8 = CellState::Obstacle as u8;
pub const DEAD_END: u8 = CellState::DeadEnd as u8;
/// Number of states (content neurons).
pub const COUNT: u32 = 8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_table() {
        for k in CellState::ALL {
            assert_eq!(CellState::from_code(k.code()), Some(k));
            assert_eq!(k.name().parse::<CellState>(), Ok(k));
            assert_eq!(k.label().parse::<CellState>(), Ok(k));
        }
        assert_eq!(CellState::DeadEnd.label(), "dead end");
        assert_eq!(CellState::name_of(9), "?");
        assert_eq!(DEAD_END, 7);
        assert_eq!(COUNT as usize, CellState::ALL.len());
    }
}
