//! The grid world the emulator and the simulator move in.
//!
//! Loaded from the project's world files (TOML: `name`, `heading`, `grid` with `.`
//! free, `#` obstacle, `S` start, `G` goal; row 0 on top). The authoritative parser
//! is `nav::world`; this is a small compatible reader so the robot crate does not
//! depend on the navigation stack. `GridWorld::new` builds one from parts (e.g. from
//! a `nav::world::World`).
use crate::geometry::Cell;
use protocol::Direction;
use serde::Deserialize;
use std::path::Path;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GridWorld {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub start: Cell,
    pub goal: Cell,
    pub heading: Direction,
    /// Row-major `obstacles[y·W + x]`.
    pub obstacles: Vec<bool>,
}

/// What a cell looks like to the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sight {
    Free,
    Obstacle,
    /// Outside the grid (the arena wall).
    Wall,
}

#[derive(Debug, thiserror::Error)]
#[error("{file}: {msg}")]
pub struct WorldError {
    pub file: String,
    pub msg: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldFile {
    name: Option<String>,
    heading: Option<String>,
    grid: String,
}

pub fn parse_direction(s: &str) -> Option<Direction> {
    match s.trim().to_ascii_lowercase().as_str() {
        "up" => Some(Direction::Up),
        "left" => Some(Direction::Left),
        "down" => Some(Direction::Down),
        "right" => Some(Direction::Right),
        _ => None,
    }
}

pub fn direction_name(d: Direction) -> &'static str {
    match d {
        Direction::Up => "up",
        Direction::Left => "left",
        Direction::Down => "down",
        Direction::Right => "right",
    }
}

impl GridWorld {
    pub fn new(
        name: &str,
        width: u32,
        height: u32,
        obstacles: Vec<bool>,
        start: Cell,
        goal: Cell,
        heading: Direction,
    ) -> Result<GridWorld, String> {
        if width == 0 || height == 0 || obstacles.len() != (width * height) as usize {
            return Err(format!(
                "{width}×{height} grid needs {} obstacle flags, got {}",
                width * height,
                obstacles.len()
            ));
        }
        let w = GridWorld {
            name: name.into(),
            width,
            height,
            start,
            goal,
            heading,
            obstacles,
        };
        for (what, c) in [("start", start), ("goal", goal)] {
            if !w.in_grid(c) {
                return Err(format!("{what} {c:?} is outside the {width}×{height} grid"));
            }
        }
        Ok(w)
    }

    pub fn load(path: &Path) -> Result<GridWorld, WorldError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| WorldError {
            file: file.clone(),
            msg: e.to_string(),
        })?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        GridWorld::parse(&text, &file, &stem)
    }

    pub fn parse(text: &str, file: &str, default_name: &str) -> Result<GridWorld, WorldError> {
        let err = |msg: String| WorldError {
            file: file.into(),
            msg,
        };
        let wf: WorldFile =
            toml::from_str(text).map_err(|e| err(e.to_string().trim_end().into()))?;
        let heading = match &wf.heading {
            None => Direction::Down,
            Some(h) => parse_direction(h).ok_or_else(|| {
                err(format!(
                    "field `heading`: `{h}` is not one of up, left, down, right"
                ))
            })?,
        };
        let rows: Vec<(usize, Vec<char>)> = wf
            .grid
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| (i + 1, l.trim().chars().collect()))
            .collect();
        let width = rows.first().map(|r| r.1.len()).unwrap_or(0);
        if rows.is_empty() || width == 0 {
            return Err(err("field `grid`: the grid is empty".into()));
        }
        let mut obstacles = Vec::with_capacity(width * rows.len());
        let (mut start, mut goal) = (None, None);
        for (y, (line, chars)) in rows.iter().enumerate() {
            if chars.len() != width {
                return Err(err(format!(
                    "grid line {line}: row has {} cells, expected {width} like the first row",
                    chars.len()
                )));
            }
            for (x, ch) in chars.iter().enumerate() {
                let cell = (x as i32, y as i32);
                obstacles.push(*ch == '#');
                let slot = match ch {
                    '.' | '#' => continue,
                    'S' => &mut start,
                    'G' => &mut goal,
                    other => {
                        return Err(err(format!(
                            "grid line {line}, column {}: unknown cell `{other}` (expected `.`, `#`, `S` or `G`)",
                            x + 1
                        )))
                    }
                };
                if slot.is_some() {
                    return Err(err(format!(
                        "grid line {line}, column {}: second `{ch}`",
                        x + 1
                    )));
                }
                *slot = Some(cell);
            }
        }
        let start = start.ok_or_else(|| err("field `grid`: no start (`S`) cell".into()))?;
        let goal = goal.ok_or_else(|| err("field `grid`: no goal (`G`) cell".into()))?;
        let name = wf.name.unwrap_or_else(|| default_name.to_string());
        GridWorld::new(
            &name,
            width as u32,
            rows.len() as u32,
            obstacles,
            start,
            goal,
            heading,
        )
        .map_err(err)
    }

    pub fn in_grid(&self, c: Cell) -> bool {
        c.0 >= 0 && c.1 >= 0 && (c.0 as u32) < self.width && (c.1 as u32) < self.height
    }
    pub fn is_obstacle(&self, c: Cell) -> bool {
        self.in_grid(c) && self.obstacles[(c.1 as u32 * self.width + c.0 as u32) as usize]
    }
    pub fn sight(&self, c: Cell) -> Sight {
        if !self.in_grid(c) {
            Sight::Wall
        } else if self.is_obstacle(c) {
            Sight::Obstacle
        } else {
            Sight::Free
        }
    }
    /// 1-based position `y·W + x + 1` (SPEC §4.1).
    pub fn pos(&self, c: Cell) -> u32 {
        c.1 as u32 * self.width + c.0 as u32 + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub const DEMO: &str =
        "name = \"robotDemo\"\nheading = \"down\"\ngrid = \"\"\"\n..S.\n....\n..#.\nG...\n\"\"\"\n";

    #[test]
    fn parses_the_demo_world() {
        let w = GridWorld::parse(DEMO, "demo.toml", "x").unwrap();
        assert_eq!((w.width, w.height, w.start, w.goal), (4, 4, (2, 0), (0, 3)));
        assert_eq!(w.heading, Direction::Down);
        assert_eq!(w.pos((2, 2)), 11);
        assert_eq!(w.sight((2, 2)), Sight::Obstacle);
        assert_eq!(w.sight((-1, 0)), Sight::Wall);
        assert_eq!(w.sight((3, 3)), Sight::Free);
    }

    #[test]
    fn errors_name_the_file_and_place() {
        let e = GridWorld::parse("grid = \"S.\\n.x\\n\"", "w.toml", "w")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("w.toml: grid line 2, column 2: unknown cell `x`"),
            "{e}"
        );
        let e =
            GridWorld::parse("heading = \"north\"\ngrid = \"S.\\n.G\"", "w.toml", "w").unwrap_err();
        assert!(e.to_string().contains("`north`"), "{e}");
        let e = GridWorld::parse("grid = \"S..\\n.G\"", "w.toml", "w").unwrap_err();
        assert!(e.to_string().contains("row has 2 cells, expected 3"), "{e}");
        assert!(GridWorld::parse("grid = \"...\\n..G\"", "w", "w")
            .unwrap_err()
            .to_string()
            .contains("no start"));
    }
}
