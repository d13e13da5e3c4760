//! The grid world the emulator and the simulator move in.
//!
//! Loaded from the project's world files (TOML: `name`, `heading`, `grid` with `.`
//! free, `#` obstacle, `S` start, `G` goal; row 0 on top). The parser is
//! `nav::world`'s; `GridWorld` is the robot's view of a `nav::World` (signed cells,
//! protocol directions, sight of the arena wall). `GridWorld::new` builds one from
//! parts, `GridWorld::from_nav` from a `nav::World`.
use crate::geometry::Cell;
use nav::Heading;
use protocol::Direction;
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

impl WorldError {
    /// The robot's form of a `nav::world` error: the same message, with grid
    /// errors naming their line (of the file when the grid is a `"""` block, as
    /// nav numbers them) and column.
    fn from_nav(file: &str, e: nav::world::WorldError) -> WorldError {
        use nav::world::WorldError as E;
        let msg = match e {
            E::Toml { msg, .. } => msg,
            E::Grid { line, col, msg, .. } => format!("grid line {line}, column {col}: {msg}"),
            E::Field { field, msg, .. } => format!("field `{field}`: {msg}"),
            E::Io { e, .. } => e,
        };
        WorldError {
            file: file.into(),
            msg,
        }
    }
}

/// The protocol direction of a nav heading.
pub fn direction(h: Heading) -> Direction {
    match h {
        Heading::Up => Direction::Up,
        Heading::Left => Direction::Left,
        Heading::Down => Direction::Down,
        Heading::Right => Direction::Right,
    }
}

pub fn parse_direction(s: &str) -> Option<Direction> {
    Heading::parse(s).map(direction)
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
        let w = nav::World::parse(text, file, default_name)
            .map_err(|e| WorldError::from_nav(file, e))?;
        Ok(GridWorld::from_nav(&w))
    }

    /// The robot's view of a (valid) `nav::World`.
    pub fn from_nav(w: &nav::World) -> GridWorld {
        let cell = |c: (u32, u32)| (c.0 as i32, c.1 as i32);
        GridWorld {
            name: w.name.clone(),
            width: w.width,
            height: w.height,
            start: cell(w.start),
            goal: cell(w.goal),
            heading: direction(w.heading),
            obstacles: w.obstacles.clone(),
        }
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
    /// 1-based position `y·W + x + 1` (docs/model.md#sizes-and-coding).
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
