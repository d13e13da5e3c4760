//! What the controller works on: configuration, the task, the checkpoint (its whole
//! state), iteration reports, observers and the I/O traits to the core and the robot.
use serde::{Deserialize, Serialize};
use vocab::{Cell, Grid, Heading, Population, Reading, World};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Spike {
    pub tick: u64,
    pub pop: Population,
    pub neuron: u32,
}

/// `(tick, neuron)` of the spikes of one population, in order (what the figures plot).
pub fn spikes_of(spikes: &[Spike], pop: Population) -> Vec<(u64, u32)> {
    spikes
        .iter()
        .filter(|sp| sp.pop == pop)
        .map(|sp| (sp.tick, sp.neuron))
        .collect()
}

#[derive(Debug, thiserror::Error)]
pub enum NavError {
    #[error("spiking core: {0}")]
    Core(String),
    #[error("robot: {0}")]
    Robot(String),
    #[error(transparent)]
    World(#[from] vocab::WorldError),
    #[error("{path}: {msg}")]
    Io { path: String, msg: String },
    #[error("checkpoint: {0}")]
    Checkpoint(String),
}

/// The spiking core as the controller sees it.
pub trait CoreIo {
    /// Queue IL spikes `(tick, il_neuron)`; every tick is ≥ the core's next tick.
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError>;
    /// Simulate up to and including `tick`, delivering every output spike in tick order.
    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError>;
    /// Real time: the earliest tick an injection sent now is sure to arrive before
    /// (the core's clock plus a lead). The controller starts each operation no earlier,
    /// so delivery jitter below the lead does not change the run. None (lockstep):
    /// time only moves when granted.
    fn earliest(&mut self) -> Option<u64> {
        None
    }
    /// Lockstep: the core's time moves only when granted, so the controller may
    /// grant several steps at once (the same injections, ticks and spikes, fewer
    /// round trips). False for a paced core: there the robot must not run ahead of
    /// the brain.
    fn lockstep(&self) -> bool {
        false
    }
}

/// The robot as the controller sees it, the firmware's contract
/// (docs/controller.md#step-1-sense): it scans relative to its own body and turns only
/// by moving.
pub trait RobotIo {
    /// Readings right, front, left of the robot's **body** heading: the direction of
    /// its last move (the world's heading before the first move or after a reset). The
    /// controller tracks that heading itself ([`Checkpoint::body`]).
    fn scan(&mut self) -> Result<[Reading; 3], NavError>;
    /// Turn to the allocentric direction `dir` and move one cell. May return once
    /// the move is sent: its outcome is then known by [`RobotIo::settle`] (or the
    /// next command), so the robot moves while the controller goes on.
    fn step(&mut self, dir: Heading) -> Result<(), NavError>;
    /// Wait until every command sent is confirmed; a failed move is reported here
    /// at the latest. [`Controller::step`] ends with it; a caller of
    /// [`Controller::step_deferred`] calls it before publishing the checkpoint.
    fn settle(&mut self) -> Result<(), NavError> {
        Ok(())
    }
}

/// A scan by allocentric direction (indexed by [`Heading::code`]): right, front, left
/// of `body` are `body − 1`, `body`, `body + 1` (mod 4); behind the body is `None`
/// (the robot has no sensor there).
pub fn scan_by_direction(body: Heading, readings: [Reading; 3]) -> [Option<Reading>; 4] {
    let mut by = [None; 4];
    for (j, r) in readings.into_iter().enumerate() {
        by[body.turned(j as i32 - 1).code() as usize] = Some(r);
    }
    by
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Sensing {
    /// docs/controller.md#navigation-controller simulator sensing: up, left, down, right skipping behind; obstacle
    /// knowledge comes from the robot's scan readings.
    #[default]
    World,
    /// docs/controller.md#navigation-controller physical-robot host rules: replies right, front, left; known obstacles.
    Scan,
}

/// Which algorithm decides the moves (docs/wavefront.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Planner {
    /// The paper's controller: neighbour recalls + PPC, two iterations per cell.
    #[default]
    Paper,
    /// The spiking wavefront planner over the memory's known map ([`WaveIo`]).
    Wavefront,
}

/// One wave of the spiking wavefront network as the wavefront planner sees it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Wave {
    /// Per cell (position − 1): the first-spike time of its neuron after the goal's,
    /// in neighbour steps (ticks / synaptic delay); `None`: the wave never got there.
    pub steps: Vec<Option<u32>>,
    /// Ticks the wave network simulated for this wave.
    pub ticks: u64,
}

/// The spiking wavefront network (docs/wavefront.md#the-network): a wave from the
/// goal cell through the open cells. The planner decides what is open from the
/// memory's recall; the network knows nothing of robots.
pub trait WaveIo {
    /// `goal` and the indices of `open` are position − 1.
    fn wave(&mut self, goal: u32, open: &[bool]) -> Result<Wave, NavError>;
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Quirks {
    #[default]
    Paper,
    Corrected,
}

/// Host-side waits, in ticks (= ms).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Timing {
    /// Tick of the first operation.
    pub start_tick: u64,
    /// Wait after the sensing learns.
    pub sense_wait: u64,
    /// Recall slot length in the neighbour window (= PPC opDelay).
    pub slot: u64,
    /// Wait after a scan command (physical robot: 3.2 s command wait + 3 × 200 ms).
    pub scan_wait: u64,
    /// Wait after a move command (physical robot: 3.2 s).
    pub move_wait: u64,
}

impl Timing {
    /// Simulated robot: scans and moves take no time.
    pub fn simulator() -> Timing {
        Timing {
            start_tick: 1,
            sense_wait: 15,
            slot: 30,
            scan_wait: 0,
            move_wait: 0,
        }
    }
    /// Physical robot host waits (matches the gaps in reference/robotDemo spikes).
    pub fn physical() -> Timing {
        Timing {
            scan_wait: 3800,
            move_wait: 3200,
            ..Timing::simulator()
        }
    }
}

impl Default for Timing {
    fn default() -> Timing {
        Timing::simulator()
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Config {
    pub sensing: Sensing,
    pub quirks: Quirks,
    pub timing: Timing,
    /// docs/controller.md#navigation-controller repeats limit.
    pub repeats_limit: u32,
    /// Hard cap on iterations (None: 16·W·H + 64); reaching it is "unachievable".
    pub max_iterations: Option<u64>,
    /// The paper's controller (default) or the wavefront planner.
    #[serde(default)]
    pub planner: Planner,
}

impl Default for Config {
    fn default() -> Config {
        Config {
            sensing: Sensing::World,
            quirks: Quirks::Paper,
            timing: Timing::simulator(),
            repeats_limit: 3,
            max_iterations: None,
            planner: Planner::Paper,
        }
    }
}

/// What the controller knows about the task: geometry, start, goal, initial heading.
/// It never sees the world's obstacles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Task {
    pub width: u32,
    pub height: u32,
    pub start: Cell,
    pub goal: Cell,
    pub heading: Heading,
}

impl Task {
    pub fn from_world(w: &World) -> Task {
        Task {
            width: w.width,
            height: w.height,
            start: w.start,
            goal: w.goal,
            heading: w.heading,
        }
    }
    pub fn grid(&self) -> Grid {
        Grid {
            width: self.width,
            height: self.height,
        }
    }
    pub fn pos(&self, c: Cell) -> u32 {
        self.grid().pos(c)
    }
    pub fn cell(&self, p: u32) -> Cell {
        self.grid().cell(p)
    }
    pub fn neighbour(&self, c: Cell, d: Heading) -> Option<Cell> {
        self.grid().neighbour(c, d)
    }
    pub(crate) fn manhattan(&self, a: Cell) -> u64 {
        Grid::manhattan(a, self.goal)
    }
}

/// Counters reported in the summary.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub learns: u64,
    pub recalls: u64,
    pub scans: u64,
    pub moves: u64,
    pub backtrack_moves: u64,
    pub dead_ends: u64,
    /// Windows that closed without PPC output where a move was needed (move derived
    /// from geometry instead; the original host would wait forever).
    pub ppc_fallbacks: u64,
    /// PPC command disagreeing with the geometry of c → n (the PPC command is used).
    pub ppc_geometry_mismatches: u64,
    /// Wavefront planner: waves run (plans and replans).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub waves: u64,
    /// Wavefront planner: ticks the wave network simulated, all waves.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub wave_ticks: u64,
    /// Wavefront planner: moves into a cell no scan had covered that the robot refused
    /// (learned as obstacle, then replanned).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub bumps: u64,
}

fn is_zero(x: &u64) -> bool {
    *x == 0
}

/// Why the run ended unachievable.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Unachievable {
    /// docs/controller.md#navigation-controller: `repeats` reached the limit.
    Repeats,
    /// The hipponav iteration cap was reached.
    IterationCap(u64),
    /// A move was needed but neither the PPC nor the geometry gave one.
    Stuck(String),
    /// Wavefront planner: the wave from the goal does not reach the robot even through
    /// the unexplored cells: the known obstacles cut it off.
    NoPath,
}

/// The controller state at an iteration boundary; enough to resume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub task: Task,
    /// Iterations completed (0: only the start/goal learns done).
    pub iteration: u64,
    /// Next free tick (the core's `now`).
    pub tick: u64,
    pub c: Cell,
    pub l: Option<Cell>,
    pub d: Heading,
    /// The robot's body heading: the direction of its last move (the task's heading
    /// before the first move). It differs from `d` only right after a dead end, where
    /// the controller turns round without a robot command (docs/controller.md#step-1-sense).
    pub body: Heading,
    pub path: Vec<u32>,
    pub backtracking: bool,
    pub next_found: bool,
    pub goal_next: bool,
    pub crossroad_next: bool,
    pub finish: bool,
    pub unachievable: Option<Unachievable>,
    pub n: Option<Cell>,
    pub m: Option<Cell>,
    pub repeats: u32,
    /// Scan sensing: obstacles known from earlier replies (positions).
    pub known_obstacles: Vec<u32>,
    pub counts: Counts,
    /// Whether the start/goal learns have been done.
    pub initialised: bool,
    /// Wavefront planner state (None with the paper's controller).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wave: Option<WaveState>,
}

/// What the wavefront planner keeps between iterations.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WaveState {
    /// The memory's state of every cell (position − 1): read by a recall sweep of the
    /// memory when the run starts, then updated with every learn the planner makes.
    pub known: Vec<u8>,
    /// The remaining plan: positions from the next cell to the goal.
    pub plan: Vec<u32>,
    /// Whether the current plan uses known cells only (else it crosses unexplored ones).
    pub plan_known_only: bool,
}

/// What an iteration decided.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Decision {
    /// Followed a found next cell (moved forward along the path).
    Advance,
    /// Chose the free cell m as the next step (no move).
    Pick { m: u32 },
    /// No next and no free cell: start backtracking (no move).
    DeadEnd,
    /// Backtracking move.
    Backtrack { ended: bool },
    /// Nothing moved (unachievable or stuck).
    Stop,
    /// Wavefront planner: the robot refused to move into cell `cell`, which no scan
    /// had covered; learned as obstacle.
    Refused { cell: u32 },
}

impl Decision {
    pub fn label(&self) -> String {
        match self {
            Decision::Advance => "advance".into(),
            Decision::Pick { m } => format!("pick {m}"),
            Decision::DeadEnd => "dead end".into(),
            Decision::Backtrack { ended: false } => "backtrack".into(),
            Decision::Backtrack { ended: true } => "backtrack (crossroad, resume)".into(),
            Decision::Stop => "stop".into(),
            Decision::Refused { cell } => format!("refused: {cell} is an obstacle"),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct IterationReport {
    pub iteration: u64,
    /// Position at the start of the iteration.
    pub cell: u32,
    pub heading: Heading,
    pub backtracking: bool,
    /// Decoded from the window.
    pub free: Vec<u32>,
    pub obstacles: Vec<u32>,
    /// Next cell found in this window (goal / step / crossroad recalled).
    pub next: Option<u32>,
    pub ppc_command: Option<Heading>,
    pub decision: Decision,
    /// Position after the iteration.
    pub to: u32,
    pub tick_start: u64,
    /// First tick of the neighbour-recall window (PPC searching spike).
    pub window_start: u64,
    pub tick_end: u64,
}

/// Hooks for map stores, recorders and progress output. All optional.
pub trait Observer {
    fn spike(&mut self, _s: &Spike) {}
    /// A reinforced learn of state `k` at position `p` started at `tick` (a map update).
    fn learn(&mut self, _p: u32, _k: u8, _tick: u64) {}
    fn moved(&mut self, _from: u32, _to: u32, _dir: Heading, _tick: u64) {}
    /// An iteration ended; `cp` is the state to resume from.
    fn iteration(&mut self, _r: &IterationReport, _cp: &Checkpoint) {}
}

/// An observer that does nothing.
pub struct NoObserver;
impl Observer for NoObserver {}

/// Final result of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub goal_reached: bool,
    pub unachievable: bool,
    pub reason: Option<Unachievable>,
    pub iterations: u64,
    pub path: Vec<u32>,
    /// Ticks simulated (= biological ms).
    pub ticks: u64,
    pub wall_s: f64,
    pub final_cell: u32,
    #[serde(flatten)]
    pub counts: Counts,
}
