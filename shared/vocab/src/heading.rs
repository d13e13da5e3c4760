//! Allocentric headings (directions) and their codes.
use crate::Cell;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Allocentric direction. The discriminant is the code used everywhere: the PPC
/// command neuron, the controller's `d`, the `robot/cmd` direction field. Codes grow
/// counter-clockwise (up, left, down, right), so `d + 1` is a quarter turn left.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum Heading {
    Up = 0,
    Left = 1,
    Down = 2,
    Right = 3,
}

impl Heading {
    pub const ALL: [Heading; 4] = [Heading::Up, Heading::Left, Heading::Down, Heading::Right];

    /// The heading of a code (`None` unless 0..=3).
    pub fn from_code(c: u32) -> Option<Heading> {
        Heading::ALL.get(c as usize).copied()
    }
    pub fn code(self) -> u8 {
        self as u8
    }
    /// (dx, dy) with y growing downwards.
    pub fn delta(self) -> (i64, i64) {
        match self {
            Heading::Up => (0, -1),
            Heading::Left => (-1, 0),
            Heading::Down => (0, 1),
            Heading::Right => (1, 0),
        }
    }
    /// Turned by `quarter_turns` × 90° counter-clockwise (negative: clockwise).
    pub fn turned(self, quarter_turns: i32) -> Heading {
        Heading::ALL[(self as i32 + quarter_turns).rem_euclid(4) as usize]
    }
    pub fn reverse(self) -> Heading {
        self.turned(2)
    }
    /// The cell one step from `c` in this direction (`None` left of x = 0 or above
    /// y = 0; the caller checks the far edges against its grid).
    pub fn step(self, c: Cell) -> Option<Cell> {
        let (dx, dy) = self.delta();
        let x = u32::try_from(c.0 as i64 + dx).ok()?;
        let y = u32::try_from(c.1 as i64 + dy).ok()?;
        Some((x, y))
    }
    pub fn name(self) -> &'static str {
        match self {
            Heading::Up => "up",
            Heading::Left => "left",
            Heading::Down => "down",
            Heading::Right => "right",
        }
    }
    /// Case-insensitive name (surrounding spaces ignored).
    pub fn parse(s: &str) -> Option<Heading> {
        let s = s.trim();
        Heading::ALL
            .into_iter()
            .find(|h| h.name().eq_ignore_ascii_case(s))
    }
}

impl fmt::Display for Heading {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Heading {
    type Err = String;
    fn from_str(s: &str) -> Result<Heading, String> {
        Heading::parse(s).ok_or_else(|| format!("`{s}` is not one of up, left, down, right"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Heading::*;

    #[test]
    fn codes_turns_and_steps() {
        for h in Heading::ALL {
            assert_eq!(Heading::from_code(h.code() as u32), Some(h));
            assert_eq!(h.turned(4), h);
            assert_eq!(h.turned(1).turned(-1), h);
            assert_eq!(h.reverse().reverse(), h);
            assert_eq!(h.name().parse::<Heading>(), Ok(h));
        }
        assert_eq!(Heading::from_code(4), None);
        assert_eq!(Up.turned(1), Left);
        assert_eq!(Up.turned(-1), Right);
        assert_eq!(Left.reverse(), Right);
        assert_eq!(Up.step((3, 0)), None);
        assert_eq!(Left.step((0, 2)), None);
        assert_eq!(Down.step((3, 0)), Some((3, 1)));
        assert_eq!(Heading::parse(" DOWN "), Some(Down));
        assert!("north".parse::<Heading>().unwrap_err().contains("north"));
    }
}
