//! Grid worlds: the TOML world-file format, parsing with precise errors, and a
//! deterministic maze generator for large grids.
//!
//! ```toml
//! name = "test6x6simple"
//! heading = "down"          # up | left | down | right
//! grid = """
//! ..S.#.
//! .....#
//! """
//! ```
//! `.` free, `#` obstacle, `S` start, `G` goal. Several robots (docs/fleet.md): an
//! optional `[starts]` table names the start cell of each further robot by its robot
//! id, `r2 = [15, 0]` (x, y); robot r1 starts on `S` unless the table names it too.
//! Row 0 is y = 0 (top); the position of
//! cell (x, y) is `p = y·W + x + 1` (docs/model.md#sizes-and-coding), see [`Grid`].
use crate::events::{events_toml, parse_events, Becomes, Event};
use crate::{Cell, Heading, Reading};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum WorldError {
    #[error("{file}: {msg}")]
    Toml { file: String, msg: String },
    #[error("{file}: line {line}, column {col}: {msg}")]
    Grid {
        file: String,
        line: usize,
        col: usize,
        msg: String,
    },
    #[error("{file}: field `{field}`: {msg}")]
    Field {
        file: String,
        field: String,
        msg: String,
    },
    #[error("{file}: {e}")]
    Io { file: String, e: String },
    /// A `[[events]]` entry (index 0-based, as `events[i]`).
    #[error("{file}: events[{index}].{field}: {msg}")]
    Event {
        file: String,
        index: usize,
        field: String,
        msg: String,
    },
}

/// The geometry of a W×H grid: positions, cells, neighbours.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Grid {
    pub width: u32,
    pub height: u32,
}

impl Grid {
    pub fn positions(&self) -> u32 {
        self.width * self.height
    }
    /// 1-based position of a cell.
    pub fn pos(&self, c: Cell) -> u32 {
        c.1 * self.width + c.0 + 1
    }
    /// Cell of a 1-based position (position 0 decodes as (W−1, 0) like the original's
    /// `(p−1) mod W, (p−1) div W` with Python's floor semantics; docs/controller.md#navigation-controller).
    pub fn cell(&self, p: u32) -> Cell {
        if p == 0 {
            return (self.width - 1, 0);
        }
        ((p - 1) % self.width, (p - 1) / self.width)
    }
    pub fn contains(&self, c: Cell) -> bool {
        c.0 < self.width && c.1 < self.height
    }
    pub fn in_grid(&self, x: i64, y: i64) -> bool {
        x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64
    }
    /// The neighbour of `c` in direction `d`, `None` outside the grid.
    pub fn neighbour(&self, c: Cell, d: Heading) -> Option<Cell> {
        d.step(c).filter(|&q| self.contains(q))
    }
    /// Manhattan distance.
    pub fn manhattan(a: Cell, b: Cell) -> u64 {
        (a.0 as i64 - b.0 as i64).unsigned_abs() + (a.1 as i64 - b.1 as i64).unsigned_abs()
    }
}

/// A grid world.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct World {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub start: Cell,
    pub goal: Cell,
    pub heading: Heading,
    /// Row-major, `obstacles[y*W + x]`.
    pub obstacles: Vec<bool>,
    /// Dynamic-world events (`[[events]]`), by iteration (docs/wavefront.md#dynamic-worlds).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<Event>,
    /// Start cells of named robots (`[starts]`, docs/fleet.md), in robot-id order; empty
    /// for a one-robot world. [`World::for_robot`] picks one.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub starts: Vec<(String, Cell)>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldFile {
    name: Option<String>,
    heading: Option<String>,
    grid: String,
    #[serde(default)]
    events: Vec<toml::Table>,
    starts: Option<toml::Table>,
}

/// Largest side accepted (the brain supports up to 256×256).
pub const MAX_SIDE: u32 = 256;

impl World {
    /// Build a world from parts (checks the sizes and that start and goal are in the grid).
    pub fn new(
        name: &str,
        width: u32,
        height: u32,
        obstacles: Vec<bool>,
        start: Cell,
        goal: Cell,
        heading: Heading,
    ) -> Result<World, String> {
        if width == 0 || height == 0 || obstacles.len() != (width * height) as usize {
            return Err(format!(
                "{width}×{height} grid needs {} obstacle flags, got {}",
                width * height,
                obstacles.len()
            ));
        }
        let w = World {
            name: name.into(),
            width,
            height,
            start,
            goal,
            heading,
            obstacles,
            events: Vec::new(),
            starts: Vec::new(),
        };
        for (what, c) in [("start", start), ("goal", goal)] {
            if !w.grid().contains(c) {
                return Err(format!("{what} {c:?} is outside the {width}×{height} grid"));
            }
        }
        Ok(w)
    }

    pub fn load(path: &Path) -> Result<World, WorldError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| WorldError::Io {
            file: file.clone(),
            e: e.to_string(),
        })?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "world".into());
        World::parse(&text, &file, &stem)
    }

    /// Parse a world file's text; `file` names it in errors, `default_name` is used
    /// when the file has no `name`.
    pub fn parse(text: &str, file: &str, default_name: &str) -> Result<World, WorldError> {
        let wf: WorldFile = toml::from_str(text).map_err(|e| WorldError::Toml {
            file: file.into(),
            msg: e.to_string().trim_end().to_string(),
        })?;
        let heading = match &wf.heading {
            None => Heading::Down, // the paper's experiments start facing down
            Some(h) => Heading::parse(h).ok_or_else(|| WorldError::Field {
                file: file.into(),
                field: "heading".into(),
                msg: format!("`{h}` is not one of up, left, down, right"),
            })?,
        };
        // `grid = """` on line L: the block's first row is on line L+1 (TOML trims the
        // newline right after the opening quotes)
        let offset = text
            .lines()
            .position(|l| {
                let t = l.trim_start();
                t.starts_with("grid") && t.contains("\"\"\"")
            })
            .map(|i| i + 1)
            .unwrap_or(0);
        let mut w = World::parse_grid_at(&wf.grid, file, offset)?;
        w.heading = heading;
        w.name = wf.name.unwrap_or_else(|| default_name.to_string());
        w.events = parse_events(&wf.events, file, w.grid(), w.start, w.goal)?;
        if let Some(t) = &wf.starts {
            w.starts = parse_starts(t, file)?;
            w.check_starts().map_err(|(field, msg)| WorldError::Field {
                file: file.into(),
                field,
                msg,
            })?;
        }
        Ok(w)
    }

    /// Parse only the grid text (lines numbered from 1 among non-blank lines of the
    /// string, columns from 1). Leading/trailing whitespace on a line is ignored.
    pub fn parse_grid(grid: &str, file: &str) -> Result<World, WorldError> {
        World::parse_grid_at(grid, file, 0)
    }

    /// As [`World::parse_grid`], with the grid's first line being line `offset + 1` of
    /// the file.
    pub fn parse_grid_at(grid: &str, file: &str, offset: usize) -> Result<World, WorldError> {
        let gerr = |line: usize, col: usize, msg: String| WorldError::Grid {
            file: file.into(),
            line,
            col,
            msg,
        };
        let mut rows: Vec<(usize, Vec<char>)> = Vec::new();
        for (i, raw) in grid.lines().enumerate() {
            let t = raw.trim();
            if t.is_empty() {
                continue;
            }
            rows.push((offset + i + 1, t.chars().collect()));
        }
        if rows.is_empty() {
            return Err(WorldError::Field {
                file: file.into(),
                field: "grid".into(),
                msg: "the grid is empty".into(),
            });
        }
        let width = rows[0].1.len();
        let height = rows.len();
        if width < 2 || height < 2 || width > MAX_SIDE as usize || height > MAX_SIDE as usize {
            return Err(WorldError::Field {
                file: file.into(),
                field: "grid".into(),
                msg: format!("grid is {width}×{height}; each side must be 2..={MAX_SIDE}"),
            });
        }
        let mut obstacles = vec![false; width * height];
        let mut start: Option<(Cell, usize, usize)> = None;
        let mut goal: Option<(Cell, usize, usize)> = None;
        for (y, (line, chars)) in rows.iter().enumerate() {
            if chars.len() != width {
                return Err(gerr(
                    *line,
                    chars.len().min(width) + 1,
                    format!(
                        "row has {} cells, expected {width} like the first row",
                        chars.len()
                    ),
                ));
            }
            for (x, &c) in chars.iter().enumerate() {
                let cell = (x as u32, y as u32);
                match c {
                    '.' => {}
                    '#' => obstacles[y * width + x] = true,
                    'S' | 'G' => {
                        let slot = if c == 'S' { &mut start } else { &mut goal };
                        if let Some((_, l0, c0)) = slot {
                            return Err(gerr(
                                *line,
                                x + 1,
                                format!("second `{c}` (the first is at line {l0}, column {c0})"),
                            ));
                        }
                        *slot = Some((cell, *line, x + 1));
                    }
                    other => {
                        return Err(gerr(
                            *line,
                            x + 1,
                            format!("unknown cell `{other}` (expected `.`, `#`, `S` or `G`)"),
                        ))
                    }
                }
            }
        }
        let missing = |what: &str| WorldError::Field {
            file: file.into(),
            field: "grid".into(),
            msg: format!("no {what} cell in the grid"),
        };
        let start = start.ok_or_else(|| missing("start (`S`)"))?.0;
        let goal = goal.ok_or_else(|| missing("goal (`G`)"))?.0;
        Ok(World {
            name: String::new(),
            width: width as u32,
            height: height as u32,
            start,
            goal,
            heading: Heading::Down,
            obstacles,
            events: Vec::new(),
            starts: Vec::new(),
        })
    }

    pub fn grid(&self) -> Grid {
        Grid {
            width: self.width,
            height: self.height,
        }
    }
    pub fn positions(&self) -> u32 {
        self.grid().positions()
    }
    /// 1-based position of a cell.
    pub fn pos(&self, c: Cell) -> u32 {
        self.grid().pos(c)
    }
    /// Cell of a 1-based position (see [`Grid::cell`]).
    pub fn cell(&self, p: u32) -> Cell {
        self.grid().cell(p)
    }
    pub fn in_grid(&self, x: i64, y: i64) -> bool {
        self.grid().in_grid(x, y)
    }
    pub fn neighbour(&self, c: Cell, d: Heading) -> Option<Cell> {
        self.grid().neighbour(c, d)
    }
    /// What a sensor sees looking from `c` in direction `d`: the wall outside the
    /// grid, else the obstacle flag.
    pub fn sight(&self, c: Cell, d: Heading) -> Reading {
        match self.neighbour(c, d) {
            None => Reading::Wall,
            Some(q) if self.is_obstacle(q) => Reading::Obstacle,
            Some(_) => Reading::Free,
        }
    }
    /// Whether a cell of the grid is an obstacle (cells outside the grid are not).
    pub fn is_obstacle(&self, c: Cell) -> bool {
        self.grid().contains(c) && self.obstacles[(c.1 * self.width + c.0) as usize]
    }
    /// Obstacle positions (1-based), ascending.
    pub fn obstacle_positions(&self) -> Vec<u32> {
        (0..self.positions())
            .filter(|&i| self.obstacles[i as usize])
            .map(|i| i + 1)
            .collect()
    }
    /// The initial map of the reference files: 1 at start, 2 at goal, 0 elsewhere.
    pub fn initial_map(&self) -> Vec<u8> {
        let mut m = vec![0u8; self.positions() as usize];
        m[(self.pos(self.start) - 1) as usize] = 1;
        m[(self.pos(self.goal) - 1) as usize] = 2;
        m
    }
    /// Breadth-first check whether the goal is reachable from the start through free cells.
    pub fn goal_reachable(&self) -> bool {
        let n = self.positions() as usize;
        let mut seen = vec![false; n];
        let mut q = std::collections::VecDeque::new();
        seen[(self.pos(self.start) - 1) as usize] = true;
        q.push_back(self.start);
        while let Some(c) = q.pop_front() {
            if c == self.goal {
                return true;
            }
            for d in Heading::ALL {
                if let Some(nb) = self.neighbour(c, d) {
                    let i = (self.pos(nb) - 1) as usize;
                    if !seen[i] && !self.is_obstacle(nb) {
                        seen[i] = true;
                        q.push_back(nb);
                    }
                }
            }
        }
        false
    }
    /// The grid in world-file syntax.
    pub fn grid_text(&self) -> String {
        let mut s = String::new();
        for y in 0..self.height {
            for x in 0..self.width {
                let c = (x, y);
                s.push(if c == self.start {
                    'S'
                } else if c == self.goal {
                    'G'
                } else if self.is_obstacle(c) {
                    '#'
                } else {
                    '.'
                });
            }
            s.push('\n');
        }
        s
    }
    /// The whole world file.
    pub fn to_toml(&self) -> String {
        let mut s = format!(
            "name = \"{}\"\nheading = \"{}\"\ngrid = \"\"\"\n{}\"\"\"\n",
            self.name,
            self.heading,
            self.grid_text()
        );
        if !self.starts.is_empty() {
            s.push_str("\n[starts]\n");
            for (id, c) in &self.starts {
                s.push_str(&format!("{id} = [{}, {}]\n", c.0, c.1));
            }
        }
        s.push_str(&events_toml(&self.events));
        s
    }

    /// The start cell of robot `robot`: its `[starts]` entry, else `S` (the world's
    /// `start`). Robots not named in a world that names some are refused unless they
    /// are r1 (which owns `S`), so two robots never share a start by accident.
    pub fn start_of(&self, robot: &str) -> Result<Cell, String> {
        if let Some((_, c)) = self.starts.iter().find(|(id, _)| id == robot) {
            return Ok(*c);
        }
        if self.starts.is_empty() || robot == "r1" {
            return Ok(self.start);
        }
        let names: Vec<&str> = std::iter::once("r1")
            .chain(self.starts.iter().map(|(id, _)| id.as_str()))
            .collect();
        Err(format!(
            "world {}: no start for robot {robot} (field `starts` names {})",
            self.name,
            names.join(", ")
        ))
    }

    /// The one-robot world robot `robot` runs in: `start` moved to its start cell,
    /// no `starts` table (what each robot of a fleet is given, docs/fleet.md).
    pub fn for_robot(&self, robot: &str) -> Result<World, String> {
        let mut w = self.clone();
        w.start = self.start_of(robot)?;
        w.starts.clear();
        Ok(w)
    }

    /// The robots a world has starts for, r1 first: r1 (on `S`, unless named) and
    /// every `[starts]` entry.
    pub fn robot_ids(&self) -> Vec<String> {
        let mut ids = Vec::new();
        if !self.starts.iter().any(|(id, _)| id == "r1") {
            ids.push("r1".to_string());
        }
        ids.extend(self.starts.iter().map(|(id, _)| id.clone()));
        ids
    }

    /// Every start must be in the grid, on a free cell, not on the goal and not
    /// shared with another robot's start; the error names the `starts.<id>` field.
    pub fn check_starts(&self) -> Result<(), (String, String)> {
        let (w, h) = (self.width, self.height);
        let mut taken: Vec<(String, Cell)> = Vec::new();
        if !self.starts.iter().any(|(id, _)| id == "r1") {
            taken.push(("r1 (S)".into(), self.start));
        }
        for (id, c) in &self.starts {
            let field = format!("starts.{id}");
            if let Err(e) = crate::validate_robot_id(id) {
                return Err((field, e));
            }
            if !self.grid().contains(*c) {
                return Err((
                    field,
                    format!("({}, {}) is outside the {w}×{h} grid", c.0, c.1),
                ));
            }
            if self.is_obstacle(*c) {
                return Err((field, format!("({}, {}) is an obstacle", c.0, c.1)));
            }
            if *c == self.goal {
                return Err((field, format!("({}, {}) is the goal", c.0, c.1)));
            }
            // A robot's start must stay free (the simulated robot never applies an
            // event to its own start, so the event would silently not happen).
            if self.events.iter().any(|e| e.cell == *c) {
                return Err((
                    field,
                    format!("({}, {}) is changed by an event in [[events]]", c.0, c.1),
                ));
            }
            if let Some((other, _)) = taken.iter().find(|(_, o)| o == c) {
                return Err((
                    field,
                    format!(
                        "({}, {}) is also the start of {other}: starts must not overlap",
                        c.0, c.1
                    ),
                ));
            }
            taken.push((id.clone(), *c));
        }
        Ok(())
    }

    /// Apply one event to the obstacle flags (start and goal are never changed: the
    /// parser refuses events on them).
    pub fn apply(&mut self, e: &Event) {
        if self.grid().contains(e.cell) && e.cell != self.start && e.cell != self.goal {
            let i = (e.cell.1 * self.width + e.cell.0) as usize;
            self.obstacles[i] = e.becomes == Becomes::Obstacle;
        }
    }

    /// The world as it is from iteration `iteration` on (every event with
    /// `e.iteration <= iteration` applied), events kept.
    pub fn at_iteration(&self, iteration: u64) -> World {
        let mut w = self.clone();
        for e in self.events.iter().filter(|e| e.iteration <= iteration) {
            w.apply(e);
        }
        w
    }

    /// Deterministic random world for large-grid tests and benchmarks: start at the
    /// top-left, goal at the bottom-right, each other cell an obstacle with probability
    /// `density_pct`%, re-drawn (next seed) until the goal is reachable. xorshift64*,
    /// so the same arguments give the same world on every platform.
    pub fn generate(width: u32, height: u32, density_pct: u32, seed: u64) -> World {
        let mut seed = seed;
        loop {
            let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
            let mut next = || {
                s ^= s >> 12;
                s ^= s << 25;
                s ^= s >> 27;
                s.wrapping_mul(0x2545_F491_4F6C_DD1D)
            };
            let n = (width * height) as usize;
            let mut obstacles = vec![false; n];
            for o in obstacles.iter_mut() {
                *o = (next() % 100) < density_pct as u64;
            }
            let start = (0, 0);
            let goal = (width - 1, height - 1);
            obstacles[0] = false;
            obstacles[n - 1] = false;
            let w = World {
                name: format!("gen{width}x{height}d{density_pct}s{seed}"),
                width,
                height,
                start,
                goal,
                heading: Heading::Down,
                obstacles,
                events: Vec::new(),
                starts: Vec::new(),
            };
            if w.goal_reachable() {
                return w;
            }
            seed = seed.wrapping_add(1);
        }
    }
}

/// `[starts]`: `id = [x, y]` entries, in robot-id order.
fn parse_starts(t: &toml::Table, file: &str) -> Result<Vec<(String, Cell)>, WorldError> {
    let mut out = Vec::new();
    for (id, v) in t {
        let field = format!("starts.{id}");
        let xy = v
            .as_array()
            .filter(|a| a.len() == 2)
            .and_then(|a| Some((a[0].as_integer()?, a[1].as_integer()?)));
        match xy {
            Some((x, y)) if x >= 0 && y >= 0 && x <= u32::MAX as i64 && y <= u32::MAX as i64 => {
                out.push((id.clone(), (x as u32, y as u32)))
            }
            _ => {
                return Err(WorldError::Field {
                    file: file.into(),
                    field,
                    msg: format!("`{v}` is not a cell [x, y] of non-negative integers"),
                })
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIX: &str = "name = \"t\"\nheading = \"down\"\ngrid = \"\"\"\n..S.#.\n.....#\n..#...\n....#.\n.....#\n...#.G\n\"\"\"\n";

    #[test]
    fn parses_6x6() {
        let w = World::parse(SIX, "six.toml", "six").unwrap();
        assert_eq!((w.width, w.height), (6, 6));
        assert_eq!(w.start, (2, 0));
        assert_eq!(w.goal, (5, 5));
        assert_eq!(w.pos(w.start), 3);
        assert_eq!(w.pos(w.goal), 36);
        assert_eq!(w.obstacle_positions(), vec![5, 12, 15, 23, 30, 34]);
        assert_eq!(w.cell(36), (5, 5));
        assert_eq!(w.cell(0), (5, 0));
        let again = World::parse(&w.to_toml(), "x", "x").unwrap();
        assert_eq!(again.obstacles, w.obstacles);
    }

    fn grid_err(grid: &str) -> String {
        let t = format!("grid = \"\"\"\n{grid}\"\"\"\n");
        World::parse(&t, "w.toml", "w").unwrap_err().to_string()
    }

    #[test]
    fn errors_name_line_and_column() {
        assert_eq!(
            grid_err("S..\n..\n..G\n"),
            "w.toml: line 3, column 3: row has 2 cells, expected 3 like the first row"
        );
        assert_eq!(
            grid_err("S.x\n..G\n"),
            "w.toml: line 2, column 3: unknown cell `x` (expected `.`, `#`, `S` or `G`)"
        );
        assert_eq!(
            grid_err("S.S\n..G\n"),
            "w.toml: line 2, column 3: second `S` (the first is at line 2, column 1)"
        );
        assert_eq!(
            grid_err("...\n..G\n"),
            "w.toml: field `grid`: no start (`S`) cell in the grid"
        );
        assert_eq!(
            grid_err("S..\n...\n"),
            "w.toml: field `grid`: no goal (`G`) cell in the grid"
        );
        assert!(grid_err("SG\n").contains("each side must be 2..=256"));
        let e = World::parse("heading = \"north\"\ngrid = \"S.\\n.G\"", "w.toml", "w")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "w.toml: field `heading`: `north` is not one of up, left, down, right"
        );
        let e = World::parse("grid = 3", "w.toml", "w")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("w.toml: "), "{e}");
        let e = World::parse("gird = \"S.\\n.G\"", "w.toml", "w")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gird"), "{e}");
    }

    #[test]
    fn starts_name_each_robot_and_bad_ones_are_refused() {
        let t = |starts: &str| format!("grid = \"\"\"\nS..\n.#.\n..G\n\"\"\"\n[starts]\n{starts}");
        let w = World::parse(&t("r2 = [2, 0]\nr3 = [0, 2]\n"), "w.toml", "w").unwrap();
        assert_eq!(w.robot_ids(), vec!["r1", "r2", "r3"]);
        assert_eq!(w.start_of("r1").unwrap(), (0, 0));
        assert_eq!(w.for_robot("r3").unwrap().start, (0, 2));
        assert!(w.for_robot("r3").unwrap().starts.is_empty());
        let e = w.start_of("r4").unwrap_err();
        assert!(
            e.contains("no start for robot r4") && e.contains("r1, r2, r3"),
            "{e}"
        );
        let again = World::parse(&w.to_toml(), "x", "x").unwrap();
        assert_eq!(again.starts, w.starts);
        let err = |s: &str| World::parse(&t(s), "w.toml", "w").unwrap_err().to_string();
        assert_eq!(
            err("r2 = [0, 0]\n"),
            "w.toml: field `starts.r2`: (0, 0) is also the start of r1 (S): starts must not overlap"
        );
        assert_eq!(
            err("r2 = [2, 0]\nr3 = [2, 0]\n"),
            "w.toml: field `starts.r3`: (2, 0) is also the start of r2: starts must not overlap"
        );
        assert_eq!(
            err("r2 = [3, 0]\n"),
            "w.toml: field `starts.r2`: (3, 0) is outside the 3×3 grid"
        );
        assert_eq!(
            err("r2 = [1, 1]\n"),
            "w.toml: field `starts.r2`: (1, 1) is an obstacle"
        );
        assert_eq!(
            err("r2 = [2, 2]\n"),
            "w.toml: field `starts.r2`: (2, 2) is the goal"
        );
        assert!(err("r2 = [1]\n").contains("field `starts.r2`: `[1]` is not a cell"));
        assert!(err("r2 = [-1, 0]\n").contains("field `starts.r2`"));
        // With events too: both survive to_toml, and a start an event changes is refused.
        let ev = "grid = \"\"\"\nS..\n...\n..G\n\"\"\"\n[[events]]\niteration = 3\ncell = [1, 1]\nbecomes = \"obstacle\"\n";
        let both = World::parse(&format!("{ev}[starts]\nr2 = [2, 0]\n"), "w.toml", "w").unwrap();
        let again = World::parse(&both.to_toml(), "x", "x").unwrap();
        assert_eq!((again.events.len(), again.starts.len()), (1, 1));
        assert_eq!(again.for_robot("r2").unwrap().events, both.events);
        let e = World::parse(&format!("{ev}[starts]\nr2 = [1, 1]\n"), "w.toml", "w")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "w.toml: field `starts.r2`: (1, 1) is changed by an event in [[events]]"
        );
        // No [starts]: every robot starts on S (one-robot worlds unchanged).
        let one = World::parse("grid = \"S.\\n.G\"", "w.toml", "w").unwrap();
        assert_eq!(one.start_of("r7").unwrap(), (0, 0));
        assert!(!one.to_toml().contains("starts"));
    }

    #[test]
    fn generator_is_deterministic_and_reachable() {
        let a = World::generate(64, 64, 25, 7);
        let b = World::generate(64, 64, 25, 7);
        assert_eq!(a, b);
        assert!(a.goal_reachable());
    }

    const EV: &str = "grid = \"\"\"\nS..\n...\n..G\n\"\"\"\n";

    fn ev_err(events: &str) -> String {
        World::parse(&format!("{EV}{events}"), "w.toml", "w")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn events_parse_round_trip_and_apply() {
        let t = format!(
            "{EV}[[events]]\niteration = 4\ncell = [1, 1]\nbecomes = \"obstacle\"\n\n[[events]]\niteration = 2\ncell = [2, 0]\nbecomes = \"obstacle\"\n"
        );
        let w = World::parse(&t, "w.toml", "w").unwrap();
        assert_eq!(w.events.len(), 2);
        assert_eq!(w.events[0].iteration, 2, "sorted by iteration");
        let again = World::parse(&w.to_toml(), "x", "x").unwrap();
        assert_eq!(again.events, w.events);
        assert!(!w.at_iteration(1).is_obstacle((2, 0)));
        assert!(w.at_iteration(2).is_obstacle((2, 0)));
        assert!(!w.at_iteration(3).is_obstacle((1, 1)));
        assert!(w.at_iteration(4).is_obstacle((1, 1)));
    }

    #[test]
    fn event_errors_name_index_and_field() {
        let ok = "[[events]]\niteration = 1\ncell = [1, 1]\nbecomes = \"free\"\n";
        assert_eq!(
            ev_err(&format!(
                "{ok}[[events]]\niteration = 3\ncell = [3, 1]\nbecomes = \"free\"\n"
            )),
            "w.toml: events[1].cell: (3, 1) is outside the 3×3 grid"
        );
        assert_eq!(
            ev_err("[[events]]\niteration = 3\ncell = [0, 0]\nbecomes = \"obstacle\"\n"),
            "w.toml: events[0].cell: (0, 0) is the start cell; events may not change it"
        );
        assert_eq!(
            ev_err("[[events]]\niteration = 3\ncell = [2, 2]\nbecomes = \"obstacle\"\n"),
            "w.toml: events[0].cell: (2, 2) is the goal cell; events may not change it"
        );
        assert_eq!(
            ev_err("[[events]]\niteration = 3\ncell = [1, 2]\nbecomes = \"lava\"\n"),
            "w.toml: events[0].becomes: `\"lava\"` is not a kind of event (expected \"obstacle\" or \"free\")"
        );
        assert_eq!(
            ev_err("[[events]]\ncell = [1, 2]\nbecomes = \"free\"\n"),
            "w.toml: events[0].iteration: missing"
        );
        assert!(
            ev_err("[[events]]\niteration = 0\ncell = [1, 2]\nbecomes = \"free\"\n")
                .starts_with("w.toml: events[0].iteration: `0` is not an iteration number")
        );
        assert!(
            ev_err("[[events]]\ntick = 9\niteration = 1\ncell = [1, 2]\nbecomes = \"free\"\n")
                .starts_with("w.toml: events[0].tick: unknown field")
        );
        assert!(
            ev_err("[[events]]\niteration = 1\ncell = [1]\nbecomes = \"free\"\n")
                .starts_with("w.toml: events[0].cell: `[1]` is not [x, y]")
        );
    }
}
