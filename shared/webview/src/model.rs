//! What the page shows, kept on the server: the learned map, the robot, the
//! path, progress, statuses, the recent spikes and the outcome. Every input
//! (a bus message, or a Zenoh envelope) updates it and yields the JSON events
//! to push; a (re)connecting page gets [`View::snapshot`] first.
use protocol::{CmdKind, MapUpdate, Pose, Reached, RobotCmd, ServiceState, SpikeBatch, Status};
use serde_json::{json, Value};
use std::collections::{BTreeMap, VecDeque};
use vocab::{CellState, Heading, Population};

/// Spikes kept for a (re)connecting page's raster.
pub const RECENT_SPIKES: usize = 6000;
/// Most spikes in one batch pushed to the page; more in one batch interval are
/// counted as dropped (the raster is a view, the spike files are the record).
pub const BATCH_SPIKES: usize = 4000;
/// Path points kept (a long run's path is decimated to the last ones).
pub const MAX_PATH: usize = 20_000;
/// Problems kept for the page (malformed messages, failures).
pub const MAX_PROBLEMS: usize = 20;

/// Wall-clock milliseconds since the Unix epoch (the page measures its update
/// delay against it: server and browser share the clock on one host).
pub fn now_ms() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64() * 1000.0)
        .unwrap_or(0.0)
}

/// One input of the view, whatever the transport.
#[derive(Clone, Debug)]
pub enum Input {
    Map(MapUpdate),
    Pose(Pose),
    Cmd(RobotCmd),
    Spikes(SpikeBatch),
    Reached(Reached),
    /// A controller checkpoint's JSON (`map/checkpoint`).
    Checkpoint(String),
    Status(Status),
    /// A message that could not be used: topic and what was wrong.
    Bad {
        topic: String,
        error: String,
    },
}

/// The grid: size, start, goal and (if a world file is known) its obstacles.
#[derive(Clone, Debug, PartialEq)]
pub struct GridInfo {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub start: (u32, u32),
    pub goal: (u32, u32),
    /// Obstacle positions of the world (1-based), for the "world obstacles" toggle.
    pub obstacles: Vec<u32>,
}

impl GridInfo {
    pub fn of_world(w: &vocab::World) -> GridInfo {
        GridInfo {
            name: w.name.clone(),
            width: w.width,
            height: w.height,
            start: w.start,
            goal: w.goal,
            obstacles: w.obstacle_positions(),
        }
    }
    fn positions(&self) -> u32 {
        self.width * self.height
    }
    fn json(&self) -> Value {
        json!({
            "name": self.name, "w": self.width, "h": self.height,
            "start": [self.start.0, self.start.1], "goal": [self.goal.0, self.goal.1],
            "obstacles": self.obstacles,
        })
    }
}

#[derive(Clone, Debug, Default)]
struct Svc {
    state: String,
    detail: String,
    pid: u32,
    at_ms: f64,
}

/// The state of the page.
pub struct View {
    robot: String,
    source: String,
    grid: GridInfo,
    /// Learned state per position (1-based) with the seq that set it (highest wins).
    cells: BTreeMap<u32, (u64, u8)>,
    pose: Option<Value>,
    path: VecDeque<[i32; 2]>,
    progress: Value,
    cmd: Option<Value>,
    ppc: Option<Value>,
    tick: u64,
    services: BTreeMap<String, Svc>,
    recent: VecDeque<[u64; 3]>,
    pending: Vec<[u64; 3]>,
    dropped_spikes: u64,
    counts: [u64; 3],
    outcome: Option<Value>,
    problems: VecDeque<String>,
    bad_messages: u64,
    sizes: [u32; 3],
    started_ms: f64,
    /// Output directory and files named by the map-store's `done`.
    pub outputs: Option<(String, Vec<String>)>,
}

fn pop_index(p: Population) -> Option<usize> {
    match p {
        Population::Ol => Some(0),
        Population::Il => Some(1),
        Population::PpcOut => Some(2),
        _ => None,
    }
}

const POP_NAMES: [&str; 3] = ["ol", "il", "ppc"];

fn heading_name(code: u32) -> String {
    Heading::from_code(code).map_or(format!("heading {code}"), |h| h.name().to_string())
}

impl View {
    pub fn new(robot: &str, source: &str, grid: GridInfo) -> View {
        let layout = vocab::layout::Layout::new(grid.width, grid.height);
        let mut v = View {
            robot: robot.to_string(),
            source: source.to_string(),
            sizes: [layout.ol_size(), layout.il_size(), 4],
            grid,
            cells: BTreeMap::new(),
            pose: None,
            path: VecDeque::new(),
            progress: json!({}),
            cmd: None,
            ppc: None,
            tick: 0,
            services: BTreeMap::new(),
            recent: VecDeque::new(),
            pending: Vec::new(),
            dropped_spikes: 0,
            counts: [0; 3],
            outcome: None,
            problems: VecDeque::new(),
            bad_messages: 0,
            started_ms: now_ms(),
            outputs: None,
        };
        // Start and goal are known before any learn (as in the map PNG).
        let (s, g) = (v.pos(v.grid.start), v.pos(v.grid.goal));
        v.cells.insert(s, (0, CellState::Start.code()));
        v.cells.insert(g, (0, CellState::Goal.code()));
        v
    }

    fn pos(&self, c: (u32, u32)) -> u32 {
        c.1 * self.grid.width + c.0 + 1
    }

    /// The map as states, row-major (index = position − 1), unexplored = 0.
    pub fn states(&self) -> Vec<u8> {
        let mut m = vec![0u8; self.grid.positions() as usize];
        for (&p, &(_, s)) in &self.cells {
            if let Some(c) = m.get_mut(p as usize - 1) {
                *c = s;
            }
        }
        m
    }

    pub fn outcome(&self) -> Option<&Value> {
        self.outcome.as_ref()
    }

    fn problem(&mut self, text: String) -> Value {
        self.bad_messages += 1;
        if self.problems.len() == MAX_PROBLEMS {
            self.problems.pop_front();
        }
        self.problems.push_back(text.clone());
        json!({"t": "problem", "text": text, "count": self.bad_messages})
    }

    /// Applies an input; the events to push to every page.
    pub fn apply(&mut self, input: Input) -> Vec<Value> {
        let ts = now_ms();
        match input {
            Input::Map(u) => {
                let n = self.grid.positions();
                if u.position == 0 || u.position > n || u.state as usize >= CellState::ALL.len() {
                    let text = format!(
                        "map/update seq {}: position {} (expected 1..={n}), state {} (expected 0..=7): ignored",
                        u.seq, u.position, u.state
                    );
                    tracing::warn!("{text}");
                    return vec![self.problem(text)];
                }
                if self
                    .cells
                    .get(&u.position)
                    .is_some_and(|&(seq, _)| seq > u.seq && seq != 0)
                {
                    return vec![];
                }
                self.cells.insert(u.position, (u.seq, u.state));
                let (x, y) = (
                    (u.position - 1) % self.grid.width,
                    (u.position - 1) / self.grid.width,
                );
                vec![
                    json!({"t": "cell", "x": x, "y": y, "s": u.state, "seq": u.seq, "tick": u.tick, "ts": ts}),
                ]
            }
            Input::Pose(p) => {
                let heading = match p.heading() {
                    Ok(h) => h.name().to_string(),
                    Err(e) => return vec![self.problem(format!("robot/pose: {e}"))],
                };
                let cell = [p.cell_x, p.cell_y];
                let mut out = Vec::new();
                if self.path.back() != Some(&cell) {
                    if self.path.len() == MAX_PATH {
                        self.path.pop_front();
                    }
                    self.path.push_back(cell);
                }
                let v = json!({"x": p.cell_x, "y": p.cell_y, "heading": heading, "seq": p.seq});
                self.pose = Some(v.clone());
                out.push(json!({"t": "pose", "pose": v, "ts": ts}));
                out
            }
            Input::Cmd(c) => {
                let what = match c.kind() {
                    Ok(CmdKind::Move) => format!(
                        "move {}",
                        c.direction().map_or("?".into(), |h| h.name().to_string())
                    ),
                    Ok(CmdKind::Scan) => "scan".into(),
                    Ok(CmdKind::Reset) => format!("reset to ({},{})", c.x, c.y),
                    Err(e) => return vec![self.problem(format!("robot/cmd: {e}"))],
                };
                let v = json!({"seq": c.seq, "what": what});
                self.cmd = Some(v.clone());
                vec![json!({"t": "cmd", "cmd": v})]
            }
            Input::Spikes(b) => {
                let pop = match b.population() {
                    Ok(p) => p,
                    Err(e) => return vec![self.problem(format!("core/spikes: {e}"))],
                };
                let Some(i) = pop_index(pop) else {
                    return vec![];
                };
                self.tick = self.tick.max(b.tick);
                for &n in b.neurons.as_slice() {
                    let s = [b.tick, i as u64, n as u64];
                    self.counts[i] += 1;
                    if self.recent.len() == RECENT_SPIKES {
                        self.recent.pop_front();
                    }
                    self.recent.push_back(s);
                    if self.pending.len() < BATCH_SPIKES {
                        self.pending.push(s);
                    } else {
                        self.dropped_spikes += 1;
                    }
                }
                if pop == Population::PpcOut {
                    if let Some(&n) = b.neurons.as_slice().last() {
                        self.ppc = Some(json!({"tick": b.tick, "command": heading_name(n)}));
                    }
                }
                vec![]
            }
            Input::Reached(r) => {
                self.tick = self.tick.max(r.tick);
                vec![]
            }
            Input::Checkpoint(text) => match serde_json::from_str::<nav::Checkpoint>(&text) {
                Ok(cp) => self.checkpoint(&cp, ts),
                Err(e) => {
                    vec![self.problem(format!("map/checkpoint: not a controller checkpoint: {e}"))]
                }
            },
            Input::Status(s) => self.status(&s, ts),
            Input::Bad { topic, error } => {
                let text = format!("{topic}: {error}");
                if self.bad_messages < 10 || self.bad_messages.is_power_of_two() {
                    tracing::warn!("malformed message ignored: {text}");
                }
                vec![self.problem(text)]
            }
        }
    }

    fn checkpoint(&mut self, cp: &nav::Checkpoint, ts: f64) -> Vec<Value> {
        let decision = if cp.finish {
            "goal reached".to_string()
        } else if let Some(u) = &cp.unachievable {
            format!("goal unachievable: {u:?}")
        } else if cp.backtracking {
            "backtracking".into()
        } else if cp.next_found {
            "advance along the stored path".into()
        } else if let Some(m) = cp.m {
            format!("step to free cell ({},{})", m.0, m.1)
        } else {
            "explore".into()
        };
        self.progress = json!({
            "iteration": cp.iteration,
            "tick": cp.tick,
            "cell": [cp.c.0, cp.c.1],
            "facing": cp.d.name(),
            "path_len": cp.path.len(),
            "backtracking": cp.backtracking,
            "finish": cp.finish,
            "unachievable": cp.unachievable.is_some(),
            "decision": decision,
        });
        self.tick = self.tick.max(cp.tick);
        let mut out = vec![json!({"t": "progress", "progress": self.progress, "ts": ts})];
        if (cp.finish || cp.unachievable.is_some()) && self.outcome.is_none() {
            let text = if cp.finish {
                format!("goal reached in {} iterations", cp.iteration)
            } else {
                format!("goal unachievable after {} iterations", cp.iteration)
            };
            // Final only once the map-store wrote the outputs (its `done`).
            out.push(json!({"t": "note", "text": format!("{text}; waiting for the map-store's outputs")}));
            self.progress["result"] = json!(text);
        }
        out
    }

    fn status(&mut self, s: &Status, ts: f64) -> Vec<Value> {
        let detail = s.detail.as_str().to_string();
        if detail == bus::heartbeat::DETAIL {
            return vec![];
        }
        let state = match s.state() {
            Ok(st) => format!("{st:?}").to_lowercase(),
            Err(e) => return vec![self.problem(format!("status: {e}"))],
        };
        let name = s.service.as_str().to_string();
        self.services.insert(
            name.clone(),
            Svc {
                state: state.clone(),
                detail: detail.clone(),
                pid: s.pid,
                at_ms: ts,
            },
        );
        let mut out = vec![
            json!({"t": "status", "service": name, "state": state, "detail": detail, "pid": s.pid}),
        ];
        let st = s.state().ok();
        if self.outcome.is_none() {
            if name == "map-store" && st == Some(ServiceState::Done) {
                // "outputs written to DIR: a, b, c"
                let rest = detail
                    .strip_prefix("outputs written to ")
                    .unwrap_or(&detail);
                let (dir, files) = match rest.rsplit_once(": ") {
                    Some((d, f)) => (
                        d.to_string(),
                        f.split(", ")
                            .map(String::from)
                            .filter(|f| !f.is_empty())
                            .collect(),
                    ),
                    None => (rest.to_string(), vec![]),
                };
                self.outputs = Some((dir.clone(), files.clone()));
                // Without checkpoints (a remote view: the bridge does not forward
                // them by default) the result is unknown here, not a failure.
                let text = self.progress["result"]
                    .as_str()
                    .unwrap_or("run finished (the result is in summary.json)")
                    .to_string();
                let ok = self.progress["finish"].as_bool();
                self.set_outcome(
                    json!({"ok": ok, "text": text, "dir": dir, "files": files}),
                    &mut out,
                );
            } else if matches!(name.as_str(), "map-store" | "global-planner")
                && st == Some(ServiceState::Failed)
            {
                let text = format!("failed: {name}: {detail}");
                self.set_outcome(
                    json!({"ok": false, "text": text, "dir": null, "files": []}),
                    &mut out,
                );
            }
        }
        out
    }

    fn set_outcome(&mut self, v: Value, out: &mut Vec<Value>) {
        self.outcome = Some(v.clone());
        out.push(json!({"t": "outcome", "outcome": v}));
    }

    /// The spikes gathered since the last call, as one `spikes` event.
    pub fn take_spikes(&mut self) -> Option<Value> {
        if self.pending.is_empty() && self.dropped_spikes == 0 {
            return None;
        }
        let s = std::mem::take(&mut self.pending);
        let dropped = std::mem::take(&mut self.dropped_spikes);
        Some(json!({
            "t": "spikes", "spikes": s, "dropped": dropped, "tick": self.tick,
            "counts": self.counts, "ppc": self.ppc,
        }))
    }

    /// Everything a page needs to draw the current state at once.
    pub fn snapshot(&self) -> Value {
        let legend: Vec<Value> = CellState::ALL
            .iter()
            .map(|s| {
                let c = viz::STATE_COLOURS[s.code() as usize];
                json!({"code": s.code(), "name": s.name(), "label": s.label(),
                       "colour": format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])})
            })
            .collect();
        let services: BTreeMap<&String, Value> = self
            .services
            .iter()
            .map(|(k, s)| {
                (
                    k,
                    json!({"state": s.state, "detail": s.detail, "pid": s.pid, "at_ms": s.at_ms}),
                )
            })
            .collect();
        json!({
            "t": "snapshot",
            "ts": now_ms(),
            "robot": self.robot,
            "source": self.source,
            "grid": self.grid.json(),
            "legend": legend,
            "states": self.states(),
            "pose": self.pose,
            "path": self.path,
            "progress": self.progress,
            "cmd": self.cmd,
            "ppc": self.ppc,
            "tick": self.tick,
            "services": services,
            "spikes": self.recent,
            "counts": self.counts,
            "populations": [
                {"name": POP_NAMES[0], "label": "memory output layer (OL)", "size": self.sizes[0]},
                {"name": POP_NAMES[1], "label": "input layer (IL)", "size": self.sizes[1]},
                {"name": POP_NAMES[2], "label": "PPC commands", "size": self.sizes[2]},
            ],
            "outcome": self.outcome,
            "problems": self.problems,
            "bad_messages": self.bad_messages,
            "started_ms": self.started_ms,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view() -> View {
        let w = vocab::World::parse_grid("S.#\n..G\n", "t.toml").unwrap();
        View::new("r1", "test", GridInfo::of_world(&w))
    }

    fn up(seq: u64, position: u32, state: u8) -> Input {
        Input::Map(MapUpdate {
            seq,
            tick: 0,
            position,
            state,
            _pad: [0; 3],
        })
    }

    #[test]
    fn highest_seq_wins_and_bad_positions_are_problems() {
        let mut v = view();
        assert_eq!(v.states(), vec![1, 0, 0, 0, 0, 2]);
        assert_eq!(v.apply(up(5, 2, 5)).len(), 1);
        assert!(v.apply(up(3, 2, 6)).is_empty(), "older seq loses");
        assert_eq!(v.states(), vec![1, 5, 0, 0, 0, 2]);
        let e = v.apply(up(6, 7, 5));
        assert_eq!(e[0]["t"], "problem");
        assert!(e[0]["text"].as_str().unwrap().contains("expected 1..=6"));
        assert_eq!(v.states(), vec![1, 5, 0, 0, 0, 2]);
    }

    #[test]
    fn spikes_are_batched_and_bounded() {
        let mut v = view();
        let mut b = SpikeBatch::new(10, Population::Ol);
        b.neurons.extend_from_slice(&[1, 2, 3]).unwrap();
        for _ in 0..(BATCH_SPIKES / 3 + 10) {
            v.apply(Input::Spikes(b));
        }
        let e = v.take_spikes().unwrap();
        assert_eq!(e["spikes"].as_array().unwrap().len(), BATCH_SPIKES);
        assert!(e["dropped"].as_u64().unwrap() > 0);
        assert!(v.take_spikes().is_none());
        assert_eq!(
            v.snapshot()["spikes"].as_array().unwrap().len(),
            { (BATCH_SPIKES / 3 + 10) * 3 }.min(RECENT_SPIKES)
        );
    }

    #[test]
    fn outcome_from_the_map_store_done() {
        let mut v = view();
        let s = Status::new(
            "map-store",
            ServiceState::Done,
            "outputs written to /tmp/o: final_map.txt, summary.json",
        );
        let e = v.apply(Input::Status(s));
        assert_eq!(e[1]["t"], "outcome");
        assert_eq!(e[1]["outcome"]["dir"], "/tmp/o");
        assert_eq!(e[1]["outcome"]["files"][1], "summary.json");
        let bad = v.apply(Input::Bad {
            topic: "map/update".into(),
            error: "not JSON".into(),
        });
        assert_eq!(bad[0]["t"], "problem");
        assert_eq!(v.snapshot()["problems"][0], "map/update: not JSON");
    }
}
