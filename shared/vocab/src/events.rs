//! Dynamic worlds: `[[events]]` in a world file change a cell while the robot runs
//! (docs/wavefront.md#dynamic-worlds).
//!
//! ```toml
//! [[events]]
//! iteration = 12        # in effect from the planner's 12th iteration (the robot's 12th scan)
//! cell = [3, 2]         # x, y (0-based, y down)
//! becomes = "obstacle"  # or "free"
//! ```
//! The simulated robot counts its scans: the controller scans exactly once per
//! iteration (either planner), so "iteration N" is "before the N-th scan is answered".
use crate::world::WorldError;
use crate::{Cell, Grid};
use serde::{Deserialize, Serialize};

/// What a cell becomes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Becomes {
    Obstacle,
    Free,
}

impl Becomes {
    pub fn name(self) -> &'static str {
        match self {
            Becomes::Obstacle => "obstacle",
            Becomes::Free => "free",
        }
    }
}

/// One world event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Event {
    /// 1-based iteration from which the change is in effect.
    pub iteration: u64,
    pub cell: Cell,
    pub becomes: Becomes,
}

/// Parse and check the `[[events]]` tables of a world file against its grid, start
/// and goal. Errors name the event index and the field.
pub(crate) fn parse_events(
    tables: &[toml::Table],
    file: &str,
    grid: Grid,
    start: Cell,
    goal: Cell,
) -> Result<Vec<Event>, WorldError> {
    let mut out = Vec::with_capacity(tables.len());
    for (index, t) in tables.iter().enumerate() {
        let err = |field: &str, msg: String| WorldError::Event {
            file: file.into(),
            index,
            field: field.into(),
            msg,
        };
        if let Some(k) = t
            .keys()
            .find(|k| !matches!(k.as_str(), "iteration" | "cell" | "becomes"))
        {
            let hint = if k == "tick" {
                " (events are keyed by iteration: the simulated robot counts its scans, one per iteration)"
            } else {
                ""
            };
            return Err(err(
                k,
                format!("unknown field; expected `iteration`, `cell`, `becomes`{hint}"),
            ));
        }
        let get = |f: &str| t.get(f).ok_or_else(|| err(f, "missing".into()));
        let iteration = match get("iteration")? {
            toml::Value::Integer(n) if *n >= 1 => *n as u64,
            v => {
                return Err(err(
                    "iteration",
                    format!("`{v}` is not an iteration number (an integer >= 1)"),
                ))
            }
        };
        let cell = match get("cell")? {
            toml::Value::Array(a) => match a.as_slice() {
                [toml::Value::Integer(x), toml::Value::Integer(y)] if *x >= 0 && *y >= 0 => {
                    (*x as u64, *y as u64)
                }
                _ => {
                    return Err(err(
                        "cell",
                        format!(
                            "`{}` is not [x, y] with two integers >= 0",
                            toml::Value::Array(a.clone())
                        ),
                    ))
                }
            },
            v => return Err(err("cell", format!("`{v}` is not [x, y]"))),
        };
        if cell.0 >= grid.width as u64 || cell.1 >= grid.height as u64 {
            return Err(err(
                "cell",
                format!(
                    "({}, {}) is outside the {}×{} grid",
                    cell.0, cell.1, grid.width, grid.height
                ),
            ));
        }
        let cell = (cell.0 as u32, cell.1 as u32);
        for (what, c) in [("start", start), ("goal", goal)] {
            if cell == c {
                return Err(err(
                    "cell",
                    format!(
                        "({}, {}) is the {what} cell; events may not change it",
                        c.0, c.1
                    ),
                ));
            }
        }
        let becomes = match get("becomes")? {
            toml::Value::String(s) if s == "obstacle" => Becomes::Obstacle,
            toml::Value::String(s) if s == "free" => Becomes::Free,
            v => {
                return Err(err(
                    "becomes",
                    format!("`{v}` is not a kind of event (expected \"obstacle\" or \"free\")"),
                ))
            }
        };
        out.push(Event {
            iteration,
            cell,
            becomes,
        });
    }
    // Stable: events of the same iteration apply in file order.
    out.sort_by_key(|e| e.iteration);
    Ok(out)
}

/// The `[[events]]` tables in world-file syntax.
pub(crate) fn events_toml(events: &[Event]) -> String {
    let mut s = String::new();
    for e in events {
        s.push_str(&format!(
            "\n[[events]]\niteration = {}\ncell = [{}, {}]\nbecomes = \"{}\"\n",
            e.iteration,
            e.cell.0,
            e.cell.1,
            e.becomes.name()
        ));
    }
    s
}
