//! One ultrasound reading of the robot's scan.
use serde::{Deserialize, Serialize};

/// A scan reports three readings: right, front, left of the robot's heading. The
/// codes are the robot's own where it has them (5 free, 6 obstacle).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Reading {
    Free = 5,
    Obstacle = 6,
    /// The neighbour is outside the grid. A simulator knows this; the physical robot
    /// reports the arena wall as an obstacle.
    Wall = 0xFE,
    /// The reading was lost (timeout after retries). The controller treats it as an
    /// obstacle: it never drives into the unknown.
    Missing = 0xFF,
}

impl Reading {
    pub const ALL: [Reading; 4] = [
        Reading::Free,
        Reading::Obstacle,
        Reading::Wall,
        Reading::Missing,
    ];
    pub fn code(self) -> u8 {
        self as u8
    }
    pub fn from_code(c: u8) -> Option<Reading> {
        Reading::ALL.into_iter().find(|r| r.code() == c)
    }
    pub fn is_free(self) -> bool {
        self == Reading::Free
    }
    /// As written in text files (robot logs): free, obstacle, wall, missing.
    pub fn name(self) -> &'static str {
        match self {
            Reading::Free => "free",
            Reading::Obstacle => "obstacle",
            Reading::Wall => "wall",
            Reading::Missing => "missing",
        }
    }
    pub fn parse(s: &str) -> Option<Reading> {
        Reading::ALL.into_iter().find(|r| r.name() == s)
    }
}
