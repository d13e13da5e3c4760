//! `hipponav replay FILE.mcap [--check] [--set KEY=VALUE]` (docs/recording.md#replay):
//! re-run a recorded run in this process — a fresh spiking core and the navigation
//! controller in lockstep, the recorded robot replies standing in for the robot —
//! and compare every regenerated message with the recording: injected and output
//! spikes, robot commands, map updates, weight snapshots, the final map and weights.
//!
//! The in-process controller and core give the same messages as the multi-process
//! run (tests/tests/launch_e2e.rs checks the files; this checks every message), so
//! one replay serves recordings of `hipponav launch` and of `hipponav run`.
use anyhow::{anyhow, bail, Context};
use brain::Decoder;
use experiment::core::{sweep, BrainCore};
use nav::{Config, Controller, CoreIo, Heading, NavError, Observer, Reading, RobotIo, Spike, Task};
use protocol::{
    grant_flags, CmdKind, Grant, MapUpdate, Population, Reached, ReplyKind, RobotCmd, RobotReply,
    SpikeBatch, WeightChunk,
};
use record::Recording;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// The first difference between the replay and the recording.
#[derive(Debug, Clone)]
pub struct Divergence {
    pub topic: &'static str,
    /// The message's own seq, or its MCAP sequence number for messages without one.
    pub seq: u64,
    pub tick: u64,
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "topic {}, seq {}, tick {}: field {}: recorded {}, replay {}",
            self.topic, self.seq, self.tick, self.field, self.recorded, self.replayed
        )
    }
}

/// The recorded streams, in order, without the duplicates a resend adds.
struct Streams {
    /// (tick, population code, neuron, MCAP sequence of the batch)
    spikes: Vec<(u64, u32, u32, u32)>,
    spike_batches: usize,
    /// (tick, neuron, MCAP sequence)
    inject: Vec<(u64, u32, u32)>,
    inject_batches: usize,
    cmds: Vec<RobotCmd>,
    replies: HashMap<u64, RobotReply>,
    updates: Vec<MapUpdate>,
    /// (tick, row-major [cue][content] weights)
    snapshots: Vec<(u64, Vec<f32>, u32)>,
    last_reached: u64,
}

/// Batches of `suffix` as the run's last timeline has them: a rewind (a RESTORE
/// to tick N, `cuts` gives (where it lies in the run's order, N)) supersedes
/// every batch of tick ≥ N sent before it, since the rewound run sends them
/// again. In the run's order ([`Recording::decode_ordered`]): the publishers'
/// send times where the recorder kept them, else the file order.
fn folded_batches(
    r: &Recording,
    suffix: &str,
    cuts: &[(u64, u64)],
) -> anyhow::Result<Vec<(u32, SpikeBatch)>> {
    let mut out: Vec<(u32, SpikeBatch)> = Vec::new();
    let mut next = cuts.iter().peekable();
    for (at, seq, b) in r.decode_ordered::<SpikeBatch>(suffix)? {
        while let Some(&&(_, n)) = next.peek().filter(|(cut, _)| *cut < at) {
            out.retain(|(_, x)| x.tick < n);
            next.next();
        }
        out.push((seq, b));
    }
    // A rewind after the last batch: what it supersedes is gone too.
    for &(_, n) in next {
        out.retain(|(_, x)| x.tick < n);
    }
    Ok(out)
}

/// Robot commands as the run's last timeline has them, each seq once. A Reset
/// is no command of the controller's. To a simulator it also marks a rewind or
/// a restarted robot-sim: it puts the robot back `scans` scans into the run, so
/// the commands from the scan after those on are sent again (with new seqs
/// after a rewind, with theirs after a robot-sim restart) and the earlier copies
/// are dropped. A physical robot is never sent a command twice (a rewind
/// answers them from the planner's log): its Resets only tell robot-link the
/// pose.
fn folded_commands(r: &Recording, physical: bool) -> anyhow::Result<Vec<RobotCmd>> {
    let mut seen = std::collections::HashSet::new();
    let mut cmds: Vec<RobotCmd> = Vec::new();
    // In the order sent: a restarted planner's commands may be received before
    // the last of its predecessor's.
    for (_, _, c) in r.decode_ordered::<RobotCmd>("robot/cmd")? {
        if c.kind == CmdKind::Reset.code() {
            if !physical {
                let mut scans = 0u64;
                let cut = cmds.iter().position(|x| {
                    scans += u64::from(x.kind == CmdKind::Scan.code());
                    scans > u64::from(c.scans)
                });
                if let Some(i) = cut {
                    for x in cmds.drain(i..) {
                        seen.remove(&x.seq);
                    }
                }
            }
            continue;
        }
        if seen.insert(c.seq) {
            cmds.push(c);
        }
    }
    Ok(cmds)
}

/// A rewind of the run: a RESTORE grant to next tick `tick`, where it lies in
/// the run's order ([`Recording::decode_ordered`]), and where the core's answer
/// to it lies. What the planner sends after the rewind comes after `sent`; what
/// the core publishes before its answer is the old timeline's even when sent
/// after the grant (the core was still busy), so core outputs are cut at
/// `answered`. Without send stamps (older files) both are the grant's place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Rewind {
    pub sent: u64,
    pub answered: u64,
    pub tick: u64,
}

/// The rewinds of a run, in its order.
pub(crate) fn restores(r: &Recording) -> anyhow::Result<Vec<Rewind>> {
    let stamped = r.ordered_by_publish_time();
    let answers = r.decode_ordered::<Reached>("core/reached")?;
    Ok(r.decode_ordered::<Grant>("core/grant")?
        .into_iter()
        .filter(|(_, _, g)| g.flags & grant_flags::RESTORE != 0)
        .map(|(sent, _, g)| {
            // A restarted planner counts its seqs from 1 again: the first answer
            // with the grant's seq after it is the one.
            let answered = answers
                .iter()
                .find(|(at, _, x)| stamped && *at >= sent && x.seq == g.seq)
                .map_or(sent, |(at, _, _)| *at);
            Rewind {
                sent,
                answered,
                tick: g.until,
            }
        })
        .collect())
}

fn streams(r: &Recording) -> anyhow::Result<Streams> {
    let restores = restores(r)?;
    let at_answer: Vec<(u64, u64)> = restores.iter().map(|x| (x.answered, x.tick)).collect();
    let at_grant: Vec<(u64, u64)> = restores.iter().map(|x| (x.sent, x.tick)).collect();
    let batches = folded_batches(r, "core/spikes", &at_answer)?;
    let mut spikes = Vec::new();
    for (seq, b) in &batches {
        for &n in b.neurons.as_slice() {
            spikes.push((b.tick, b.population, n, *seq));
        }
    }
    let inj = folded_batches(r, "core/inject", &at_grant)?;
    let mut inject = Vec::new();
    for (seq, b) in &inj {
        for &n in b.neurons.as_slice() {
            inject.push((b.tick, n, *seq));
        }
    }
    let physical = r
        .meta(record::meta::RUN)
        .and_then(|m| m.get("sensing"))
        .is_some_and(|s| s == "scan");
    let cmds = folded_commands(r, physical)?;
    let mut replies = HashMap::new();
    for (_, _, x) in r.decode_ordered::<RobotReply>("robot/reply")? {
        replies.entry(x.seq).or_insert(x);
    }
    // A rewound run issues its updates again with the same seqs: the last copy
    // of each is the last timeline's.
    let updates: Vec<MapUpdate> = r
        .decode_ordered::<MapUpdate>("map/update")?
        .into_iter()
        .map(|(_, _, u)| (u.seq, u))
        .collect::<BTreeMap<u64, MapUpdate>>()
        .into_values()
        .collect();
    // Snapshots: chunks grouped by snapshot id, complete ones only, once each.
    let mut snaps: BTreeMap<u64, (Vec<f32>, u32, u32, u32)> = BTreeMap::new();
    for (_, seq, c) in r.decode_ordered::<WeightChunk>("core/weights")? {
        let e = snaps.entry(c.snapshot).or_insert_with(|| {
            (
                vec![f32::NAN; (c.cues * c.contents) as usize],
                0,
                c.chunks,
                seq,
            )
        });
        let o = c.offset as usize;
        let w = c.weights.as_slice();
        if o + w.len() <= e.0.len() && e.0[o].is_nan() {
            e.0[o..o + w.len()].copy_from_slice(w);
            e.1 += 1;
        }
    }
    let snapshots = snaps
        .into_iter()
        .filter(|(_, (_, got, n, _))| got == n)
        .map(|(t, (w, _, _, seq))| (t, w, seq))
        .collect();
    let last_reached = r
        .decode::<Reached>("core/reached")?
        .iter()
        .map(|x| x.tick)
        .max()
        .unwrap_or(0);
    Ok(Streams {
        spikes,
        spike_batches: batches.len(),
        inject,
        inject_batches: inj.len(),
        cmds,
        replies,
        updates,
        snapshots,
        last_reached,
    })
}

/// Shared between the core, the robot and the observer of the replay.
struct Check {
    s: Streams,
    spike_pos: usize,
    inject_pos: usize,
    cmd_pos: usize,
    update_pos: usize,
    snap_pos: usize,
    first: Option<Divergence>,
}

impl Check {
    fn diverge(&mut self, d: Divergence) {
        if self.first.is_none() {
            self.first = Some(d);
        }
    }
    fn stop_err(&self) -> NavError {
        NavError::Core(format!(
            "replay diverged: {}",
            self.first
                .as_ref()
                .map(|d| d.to_string())
                .unwrap_or_default()
        ))
    }
}

type Shared = std::rc::Rc<std::cell::RefCell<Check>>;

fn pop_name(code: u32) -> String {
    Population::from_code(code)
        .map(|p| format!("{p:?}"))
        .unwrap_or_else(|| code.to_string())
}

/// The core: a fresh brain whose injections, output spikes and weights are
/// compared with the recording as they happen.
struct ReplayCore {
    brain: BrainCore,
    chk: Shared,
    cues: u32,
}

impl ReplayCore {
    fn compare_spikes(&mut self, out: &[Spike]) {
        // In the order the core service publishes them (protocol::output_batches).
        let mut ordered: Vec<Spike> = Vec::with_capacity(out.len());
        let _ = protocol::output_batches(
            out,
            |s| (s.tick, s.pop, s.neuron),
            |tick, pop, neurons| {
                ordered.extend(neurons.iter().map(|&neuron| Spike { tick, pop, neuron }));
                Ok::<(), std::convert::Infallible>(())
            },
        );
        let mut c = self.chk.borrow_mut();
        for s in ordered {
            let k = c.spike_pos;
            match c.s.spikes.get(k).copied() {
                None => {
                    c.diverge(Divergence {
                        topic: "core/spikes",
                        seq: 0,
                        tick: s.tick,
                        field: "(message)".into(),
                        recorded: "no more spikes".into(),
                        replayed: format!("{:?} neuron {} at tick {}", s.pop, s.neuron, s.tick),
                    });
                    return;
                }
                Some((tick, pop, n, seq)) => {
                    let (field, rec, rep) = if tick != s.tick {
                        ("tick", tick.to_string(), s.tick.to_string())
                    } else if pop != s.pop.code() {
                        ("population", pop_name(pop), format!("{:?}", s.pop))
                    } else if n != s.neuron {
                        ("neurons[]", n.to_string(), s.neuron.to_string())
                    } else {
                        c.spike_pos += 1;
                        continue;
                    };
                    c.diverge(Divergence {
                        topic: "core/spikes",
                        seq: seq as u64,
                        tick,
                        field: field.into(),
                        recorded: rec,
                        replayed: rep,
                    });
                    return;
                }
            }
        }
    }

    /// Recorded snapshots taken at `tick`.
    fn compare_snapshots(&mut self, now: u64) {
        let w = self.brain.ca3_weights();
        let mut c = self.chk.borrow_mut();
        while c.snap_pos < c.s.snapshots.len() && c.s.snapshots[c.snap_pos].0 <= now {
            let (tick, rec, seq) = c.s.snapshots[c.snap_pos].clone();
            c.snap_pos += 1;
            if tick != now {
                c.diverge(Divergence {
                    topic: "core/weights",
                    seq: seq as u64,
                    tick,
                    field: "snapshot".into(),
                    recorded: format!("a snapshot at tick {tick}"),
                    replayed: format!("no stop at that tick (ran to {now})"),
                });
                return;
            }
            let mut flat = vec![0f32; rec.len()];
            for &(cue, k, x) in &w {
                if cue < self.cues && k < 8 {
                    flat[(cue * 8 + k) as usize] = x as f32;
                }
            }
            if let Some(i) = (0..rec.len()).find(|&i| rec[i].to_bits() != flat[i].to_bits()) {
                c.diverge(Divergence {
                    topic: "core/weights",
                    seq: seq as u64,
                    tick,
                    field: format!("weights[{i}] (cue {}, content {})", i / 8, i % 8),
                    recorded: rec[i].to_string(),
                    replayed: flat[i].to_string(),
                });
                return;
            }
        }
    }
}

impl CoreIo for ReplayCore {
    fn lockstep(&self) -> bool {
        true
    }
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError> {
        {
            let mut c = self.chk.borrow_mut();
            for &(t, n) in spikes {
                let k = c.inject_pos;
                match c.s.inject.get(k).copied() {
                    Some((rt, rn, _)) if rt == t && rn == n => c.inject_pos += 1,
                    other => {
                        let (seq, rec) = match other {
                            Some((rt, rn, seq)) => {
                                (seq as u64, format!("neuron {rn} at tick {rt}"))
                            }
                            None => (0, "no more injections".into()),
                        };
                        c.diverge(Divergence {
                            topic: "core/inject",
                            seq,
                            tick: t,
                            field: "tick/neurons[]".into(),
                            recorded: rec,
                            replayed: format!("neuron {n} at tick {t}"),
                        });
                        return Err(c.stop_err());
                    }
                }
            }
        }
        self.brain.inject(spikes)
    }

    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        let mut out = Vec::new();
        self.brain.run_until(tick, &mut |s| out.push(s))?;
        self.compare_spikes(&out);
        self.compare_snapshots(tick);
        if self.chk.borrow().first.is_some() {
            return Err(self.chk.borrow().stop_err());
        }
        for s in out {
            sink(s);
        }
        Ok(())
    }
}

/// The robot: the recorded replies, handed out for the commands the replay sends
/// (which must be the recorded ones).
struct RecordedRobot {
    chk: Shared,
    /// The tick the controller is at (for messages; the robot has no clock).
    tick: std::rc::Rc<std::cell::Cell<u64>>,
}

impl RecordedRobot {
    fn next(&mut self, kind: CmdKind, dir: Option<Heading>) -> Result<RobotReply, NavError> {
        let mut c = self.chk.borrow_mut();
        let tick = self.tick.get();
        let want = match dir {
            Some(d) => format!("{kind:?} {}", d.name()),
            None => format!("{kind:?}"),
        };
        let Some(cmd) = c.s.cmds.get(c.cmd_pos).copied() else {
            c.diverge(Divergence {
                topic: "robot/cmd",
                seq: 0,
                tick,
                field: "(message)".into(),
                recorded: "no more commands".into(),
                replayed: want,
            });
            return Err(c.stop_err());
        };
        c.cmd_pos += 1;
        let rec_dir = Heading::from_code(cmd.direction as u32);
        let same_kind = cmd.kind == kind.code();
        let same_dir = dir.is_none() || rec_dir == dir;
        if !same_kind || !same_dir {
            let rec = match CmdKind::try_from(cmd.kind) {
                Ok(CmdKind::Move) => format!("Move {}", rec_dir.map(|h| h.name()).unwrap_or("?")),
                Ok(k) => format!("{k:?}"),
                Err(e) => e.to_string(),
            };
            c.diverge(Divergence {
                topic: "robot/cmd",
                seq: cmd.seq,
                tick,
                field: if same_kind { "direction" } else { "kind" }.into(),
                recorded: rec,
                replayed: want,
            });
            return Err(c.stop_err());
        }
        match c.s.replies.get(&cmd.seq) {
            Some(r) => Ok(*r),
            None => Err(NavError::Robot(format!(
                "the recording has no robot/reply for robot/cmd seq {} (the run ended there?)",
                cmd.seq
            ))),
        }
    }
}

fn reply_error(r: &RobotReply) -> NavError {
    NavError::Robot(format!(
        "recorded reply seq {}: {}",
        r.seq,
        r.detail.as_str()
    ))
}

impl RobotIo for RecordedRobot {
    fn scan(&mut self) -> Result<[Reading; 3], NavError> {
        let r = self.next(CmdKind::Scan, None)?;
        if r.kind != ReplyKind::Scan.code() {
            return Err(reply_error(&r));
        }
        let readings = r
            .readings()
            .map_err(|e| NavError::Robot(format!("recorded reply seq {}: {e}", r.seq)))?;
        // As the planner's BusRobot: a lost reading counts as an obstacle.
        Ok(readings.map(|x| match x {
            Reading::Missing => Reading::Obstacle,
            x => x,
        }))
    }
    fn step(&mut self, dir: Heading) -> Result<(), NavError> {
        let r = self.next(CmdKind::Move, Some(dir))?;
        if r.kind != ReplyKind::MoveDone.code() {
            return Err(reply_error(&r));
        }
        Ok(())
    }
}

/// Map updates compared as the controller learns.
struct Obs {
    chk: Shared,
    tick: std::rc::Rc<std::cell::Cell<u64>>,
}

impl Observer for Obs {
    fn learn(&mut self, p: u32, k: u8, tick: u64) {
        self.tick.set(tick);
        let mut c = self.chk.borrow_mut();
        match c.s.updates.get(c.update_pos).copied() {
            Some(u) if u.position == p && u.state == k && u.tick == tick => c.update_pos += 1,
            Some(u) => {
                let (field, rec, rep) = if u.tick != tick {
                    ("tick", u.tick.to_string(), tick.to_string())
                } else if u.position != p {
                    ("position", u.position.to_string(), p.to_string())
                } else {
                    ("state", u.state.to_string(), k.to_string())
                };
                c.diverge(Divergence {
                    topic: "map/update",
                    seq: u.seq,
                    tick: u.tick,
                    field: field.into(),
                    recorded: rec,
                    replayed: rep,
                })
            }
            None => c.diverge(Divergence {
                topic: "map/update",
                seq: 0,
                tick,
                field: "(message)".into(),
                recorded: "no more map updates".into(),
                replayed: format!("state {k} at position {p}"),
            }),
        }
    }
    fn moved(&mut self, _from: u32, _to: u32, _dir: Heading, tick: u64) {
        self.tick.set(tick);
    }
    fn iteration(&mut self, r: &nav::controller::IterationReport, _cp: &nav::Checkpoint) {
        self.tick.set(r.tick_end);
    }
}

/// What the replay found.
pub struct Outcome {
    pub divergence: Option<Divergence>,
    /// Messages compared per topic.
    pub compared: BTreeMap<&'static str, usize>,
    /// Result files compared with the recording's attachments.
    pub files: Vec<String>,
    pub summary: Option<nav::Summary>,
    /// Why the replay stopped early, when not at a divergence.
    pub error: Option<String>,
}

/// Options of the recorded run, with `--set` overrides applied.
pub struct RunSetup {
    pub world: nav::World,
    pub config: Config,
    pub decoder: Decoder,
}

fn value_enum<T: clap::ValueEnum>(key: &str, v: &str) -> anyhow::Result<T> {
    T::from_str(v, true).map_err(|e| anyhow!("run metadata / --set {key}={v}: {e}"))
}

/// The world stored in a recording's `world` metadata (the recorder copies the file in).
pub fn recorded_world(r: &Recording) -> anyhow::Result<nav::World> {
    let w = r.meta(record::meta::WORLD).ok_or_else(|| {
        anyhow!(
            "{}: metadata record `world` missing: the recording has no copy of the run's world",
            r.path
        )
    })?;
    let text = w
        .get("toml")
        .ok_or_else(|| anyhow!("{}: metadata world.toml missing", r.path))?;
    let wpath = w.get("path").cloned().unwrap_or_else(|| "world".into());
    let stem = Path::new(&wpath)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "world".into());
    nav::World::parse(
        text,
        &format!("{} (metadata world.toml, recorded from {wpath})", r.path),
        &stem,
    )
    .map_err(|e| anyhow!("the recorded world cannot be built: {e}"))
}

pub fn setup(r: &Recording, sets: &[String]) -> anyhow::Result<RunSetup> {
    let mut run = r
        .meta(record::meta::RUN)
        .cloned()
        .ok_or_else(|| anyhow!("{}: metadata record `run` missing: not a recording of a hipponav run (or of an older hipponav)", r.path))?;
    for s in sets {
        let (k, v) = s
            .split_once('=')
            .ok_or_else(|| anyhow!("--set {s}: expected KEY=VALUE"))?;
        const KEYS: &[&str] = &["decoder", "sensing", "timing", "quirks", "max-iterations"];
        let k = k.trim().replace('_', "-");
        if !KEYS.contains(&k.as_str()) {
            bail!(
                "--set {s}: unknown key {k:?}; expected one of {}",
                KEYS.join(", ")
            );
        }
        run.insert(k, v.trim().to_string());
    }
    let world = recorded_world(r)?;
    let get = |k: &str| run.get(k).map(String::as_str);
    let sensing: runtime::cli::SensingArg =
        value_enum("sensing", get("sensing").unwrap_or("world"))?;
    let timing: runtime::cli::TimingArg =
        value_enum("timing", get("timing").unwrap_or("simulator"))?;
    let quirks: runtime::cli::QuirksArg = value_enum("quirks", get("quirks").unwrap_or("paper"))?;
    let decoder: Decoder = value_enum("decoder", get("decoder").unwrap_or("gate"))?;
    let max_iterations = match get("max-iterations") {
        Some(v) => Some(
            v.parse()
                .map_err(|e| anyhow!("run metadata max-iterations={v}: {e}"))?,
        ),
        None => None,
    };
    if get("clock").is_some_and(|c| c != "lockstep") {
        bail!(
            "{}: metadata run.clock = {:?}: only lockstep runs repeat exactly; a real-time run cannot be replayed bit for bit",
            r.path,
            get("clock").unwrap_or_default()
        );
    }
    Ok(RunSetup {
        world,
        config: Config {
            sensing: sensing.into(),
            quirks: quirks.into(),
            timing: timing.into(),
            max_iterations,
            ..Config::default()
        },
        decoder,
    })
}

pub fn replay(r: &Recording, setup: &RunSetup) -> anyhow::Result<Outcome> {
    let s = streams(r)?;
    let counts = (
        s.spike_batches,
        s.inject_batches,
        s.cmds.len(),
        s.updates.len(),
        s.snapshots.len(),
    );
    let last_reached = s.last_reached;
    let chk: Shared = std::rc::Rc::new(std::cell::RefCell::new(Check {
        s,
        spike_pos: 0,
        inject_pos: 0,
        cmd_pos: 0,
        update_pos: 0,
        snap_pos: 0,
        first: None,
    }));
    let w = &setup.world;
    let tick = std::rc::Rc::new(std::cell::Cell::new(0u64));
    let mut core = ReplayCore {
        brain: BrainCore::new(w.width, w.height, setup.decoder)?,
        chk: chk.clone(),
        cues: w.positions(),
    };
    let mut robot = RecordedRobot {
        chk: chk.clone(),
        tick: tick.clone(),
    };
    let mut obs = Obs {
        chk: chk.clone(),
        tick: tick.clone(),
    };
    let mut ctl = Controller::new(Task::from_world(w), setup.config.clone());
    let res = ctl.run(&mut core, &mut robot, &mut obs);
    let mut out = Outcome {
        divergence: None,
        compared: BTreeMap::new(),
        files: Vec::new(),
        summary: None,
        error: None,
    };
    match res {
        Ok(sm) => out.summary = Some(sm),
        Err(e) if chk.borrow().first.is_some() => drop(e),
        Err(e) => out.error = Some(e.to_string()),
    }
    if out.error.is_none() && chk.borrow().first.is_none() {
        // The planner's final grant may go past the controller's last tick.
        if last_reached > core.brain.0.now().saturating_sub(1) {
            let _ = core.run_until(last_reached, &mut |_| {});
        }
        core.compare_snapshots(u64::MAX);
        finish(&mut core, r, setup, &mut out)?;
    }
    let c = chk.borrow();
    if out.error.is_none() && c.first.is_none() {
        // Everything recorded must have been regenerated.
        let left = [
            ("core/spikes", c.s.spikes.len() - c.spike_pos),
            ("core/inject", c.s.inject.len() - c.inject_pos),
            ("robot/cmd", c.s.cmds.len() - c.cmd_pos),
            ("map/update", c.s.updates.len() - c.update_pos),
        ];
        for (topic, n) in left {
            if n > 0 {
                out.divergence = Some(Divergence {
                    topic,
                    seq: 0,
                    tick: ctl.checkpoint().tick,
                    field: "(message)".into(),
                    recorded: format!("{n} more (spikes / commands / updates)"),
                    replayed: "the run ended".into(),
                });
                break;
            }
        }
    }
    if out.divergence.is_none() {
        out.divergence = c.first.clone();
    }
    out.compared.insert("core/spikes", counts.0);
    out.compared.insert("core/inject", counts.1);
    out.compared.insert("robot/cmd", counts.2);
    out.compared.insert("robot/reply", counts.2);
    out.compared.insert("map/update", counts.3);
    out.compared.insert("core/weights", counts.4);
    Ok(out)
}

/// The final map and weights against the recorded result files.
fn finish(
    core: &mut ReplayCore,
    r: &Recording,
    setup: &RunSetup,
    out: &mut Outcome,
) -> anyhow::Result<()> {
    let w = &setup.world;
    let weights = core.brain.ca3_weights();
    let (map, _) = sweep(w.width, w.height, setup.decoder, &weights).context("memory sweep")?;
    let files = [
        (
            "final_map.txt",
            nav::output::format_map(&map, w.width, w.height),
        ),
        ("final_w.txt", nav::output::format_weights(&weights)),
    ];
    for (name, mine) in files {
        let Some(rec) = r.attachments.get(name) else {
            continue;
        };
        let rec = String::from_utf8_lossy(rec);
        if rec.trim_end() != mine.trim_end() {
            let at = rec
                .bytes()
                .zip(mine.bytes())
                .position(|(a, b)| a != b)
                .unwrap_or(rec.len().min(mine.len()));
            let show = |s: &str| {
                s.get(at.saturating_sub(10)..(at + 20).min(s.len()))
                    .unwrap_or("")
                    .to_string()
            };
            out.divergence.get_or_insert(Divergence {
                topic: "attachment",
                seq: 0,
                tick: core.brain.0.now(),
                field: format!("{name} byte {at}"),
                recorded: format!("{:?}", show(&rec)),
                replayed: format!("{:?}", show(&mine)),
            });
            return Ok(());
        }
        out.files.push(name.to_string());
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct ReplayArgs {
    /// Compare every regenerated message with the recording; exit 1 at the first difference.
    #[arg(long)]
    pub check: bool,
    /// Change the model before replaying (decoder, sensing, timing, quirks,
    /// max-iterations); the replay runs while the recorded robot answers still apply
    /// and says where the paths part.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// A recording that holds a whole run, or a permanent error saying why not.
pub fn open_whole(file: &Path) -> anyhow::Result<Recording> {
    let r = Recording::open(file).map_err(runtime::exit::permanent)?;
    if let Some((off, why)) = &r.truncated {
        return Err(runtime::exit::permanent(anyhow!(
            "{}: truncated at byte {off} ({why}): a replay needs the whole run (`hipponav record info` shows what is there)",
            r.path
        )));
    }
    r.check_schemas().map_err(runtime::exit::permanent)?;
    if r.decode::<protocol::Grant>("core/grant")?.is_empty() {
        return Err(runtime::exit::permanent(anyhow!(
            "{}: no core/grant message: the recording holds no run (it failed before the planner started, or the recorder started late)",
            r.path
        )));
    }
    Ok(r)
}

/// `hipponav replay FILE --check` as a function: Ok(messages compared) when the
/// replay finds every recorded message again; Err(the first divergence, or why
/// it could not replay).
pub fn check(file: &Path) -> Result<usize, String> {
    let r = open_whole(file).map_err(|e| e.to_string())?;
    let setup = setup(&r, &[]).map_err(|e| e.to_string())?;
    let out = replay(&r, &setup).map_err(|e| e.to_string())?;
    if let Some(e) = out.error {
        return Err(format!("replay stopped: {e}"));
    }
    match out.divergence {
        Some(d) => Err(format!("first divergence: {d}")),
        None => Ok(out.compared.values().sum::<usize>() + out.files.len()),
    }
}

pub fn main(file: &Path, a: ReplayArgs) -> anyhow::Result<()> {
    let r = open_whole(file)?;
    let setup = setup(&r, &a.set).map_err(runtime::exit::permanent)?;
    let t0 = std::time::Instant::now();
    let out = replay(&r, &setup)?;
    let wall = t0.elapsed().as_secs_f64();
    let total: usize = out.compared.values().sum::<usize>() + out.files.len();
    let list: Vec<String> = out
        .compared
        .iter()
        .map(|(t, n)| format!("{t} {n}"))
        .collect();
    if let Some(e) = &out.error {
        bail!("replay stopped: {e}");
    }
    if !a.set.is_empty() {
        match &out.divergence {
            Some(d) => println!("with {}: the paths part at {d}", a.set.join(" ")),
            None => println!(
                "with {}: the replay follows the recording to its end ({total} messages)",
                a.set.join(" ")
            ),
        }
        return Ok(());
    }
    match &out.divergence {
        Some(d) if a.check => bail!("replay differs from the recording: first divergence: {d}"),
        Some(d) => println!("replay differs from the recording: first divergence: {d}"),
        None => {
            let s = out.summary.as_ref();
            println!(
                "replay matches the recording: {total} messages compared ({}{}{}), 0 differences; {} iterations, {} ticks, goal {} ({wall:.2} s)",
                list.join(", "),
                if out.files.is_empty() { "" } else { ", " },
                out.files.join(", "),
                s.map(|s| s.iterations).unwrap_or(0),
                s.map(|s| s.ticks).unwrap_or(0),
                if s.is_some_and(|s| s.goal_reached) { "reached" } else { "not reached" },
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::topics;

    fn batch(tick: u64, n: u32) -> SpikeBatch {
        let mut b = SpikeBatch::new(tick, Population::Ol);
        b.neurons.extend_from_slice(&[n]).unwrap();
        b
    }

    fn grant(until: u64, flags: u32) -> Grant {
        Grant {
            seq: until,
            until,
            flags,
            _pad: 0,
        }
    }

    /// A run rewound to tick 5 after reaching 8, and a robot-sim reset after two
    /// scans, as the recorder saw them: the fold leaves the last timeline, each
    /// message once.
    #[test]
    fn a_rewound_stretch_and_a_reset_robot_fold_into_the_last_timeline() {
        let path = std::env::temp_dir().join(format!("fold-{}.mcap", std::process::id()));
        let mut w = record::Writer::create(&path, "r1", &[]).unwrap();
        let mut t = 0u64;
        let mut put =
            |w: &mut record::Writer, suffix: &str, f: &dyn Fn(&mut record::Writer, &str, u64)| {
                t += 1;
                f(w, suffix, t)
            };
        let spikes = topics::CORE_SPIKES.suffix;
        for tick in 1..=8 {
            put(&mut w, spikes, &|w, s, t| {
                w.write(s, t, &batch(tick, 1)).unwrap()
            });
        }
        put(&mut w, topics::CORE_GRANT.suffix, &|w, s, t| {
            w.write(s, t, &grant(5, grant_flags::RESTORE)).unwrap()
        });
        for tick in 5..=9 {
            put(&mut w, spikes, &|w, s, t| {
                w.write(s, t, &batch(tick, 2)).unwrap()
            });
        }
        let cmd = |seq: u64, kind: CmdKind, dir: Heading, scans: u32| RobotCmd {
            seq,
            kind: kind.code(),
            direction: dir.code(),
            scans,
            ..RobotCmd::default()
        };
        let (scan, mv, reset) = (CmdKind::Scan, CmdKind::Move, CmdKind::Reset);
        for c in [
            cmd(1, scan, Heading::Up, 0),
            cmd(2, mv, Heading::Down, 0),
            cmd(3, scan, Heading::Up, 0),
            cmd(4, mv, Heading::Left, 0),
            cmd(5, scan, Heading::Up, 0),
            // robot-sim restarted after 2 scans: put back, scan 5 sent again.
            cmd(6, reset, Heading::Left, 2),
            cmd(5, scan, Heading::Up, 0),
            cmd(7, mv, Heading::Up, 0),
            // A rewind to the checkpoint after 1 scan: its commands again, new seqs.
            cmd(8, reset, Heading::Down, 1),
            cmd(9, scan, Heading::Up, 0),
        ] {
            put(&mut w, topics::ROBOT_CMD.suffix, &|w, s, t| {
                w.write(s, t, &c).unwrap()
            });
        }
        w.finish().unwrap();
        let r = Recording::open(&path).unwrap();
        let restores = restores(&r).unwrap();
        assert_eq!(
            restores,
            vec![Rewind {
                sent: 8,
                answered: 8,
                tick: 5
            }]
        );
        let b = folded_batches(&r, spikes, &[(8, 5)]).unwrap();
        let got: Vec<(u64, u32)> = b
            .iter()
            .map(|(_, x)| (x.tick, x.neurons.as_slice()[0]))
            .collect();
        assert_eq!(
            got,
            vec![
                (1, 1),
                (2, 1),
                (3, 1),
                (4, 1),
                (5, 2),
                (6, 2),
                (7, 2),
                (8, 2),
                (9, 2)
            ]
        );
        let seqs: Vec<u64> = folded_commands(&r, false)
            .unwrap()
            .iter()
            .map(|c| c.seq)
            .collect();
        assert_eq!(seqs, vec![1, 2, 9]);
        // A physical robot's Resets only tell robot-link the pose.
        let seqs: Vec<u64> = folded_commands(&r, true)
            .unwrap()
            .iter()
            .map(|c| c.seq)
            .collect();
        assert_eq!(seqs, vec![1, 2, 3, 4, 5, 7, 9]);
        let _ = std::fs::remove_file(&path);
    }

    /// The recorder drains one topic after another: on a loaded host it wrote a
    /// rewind's RESTORE before spikes the core had sent long before it, and the
    /// rewound run's first spikes before the RESTORE (CI, a chaos row). With the
    /// publishers' send times the fold follows the order things were sent, not
    /// the file's; a batch the busy core sent after the grant but before its
    /// answer is still the old timeline's.
    #[test]
    fn the_fold_follows_send_times_not_the_recorders_drain_order() {
        let path = std::env::temp_dir().join(format!("fold-sent-{}.mcap", std::process::id()));
        let mut meta = BTreeMap::new();
        meta.insert(
            record::meta::ORDER.to_string(),
            record::meta::ORDER_PUBLISH_TIME.to_string(),
        );
        let mut w =
            record::Writer::create(&path, "r1", &[(record::meta::HIPPONAV.into(), meta)]).unwrap();
        let spikes = topics::CORE_SPIKES.suffix;
        let put = |w: &mut record::Writer, suffix: &str, sent: u64, json: Vec<u8>| {
            w.write_json_at(suffix, 1_000, sent, &json).unwrap()
        };
        let b = |tick: u64, n: u32| serde_json::to_vec(&batch(tick, n)).unwrap();
        // The file order: the RESTORE (sent at 100) and two of the rewound run's
        // batches first, then the old timeline, the answer (110), the rest.
        put(
            &mut w,
            topics::CORE_GRANT.suffix,
            100,
            serde_json::to_vec(&grant(5, grant_flags::RESTORE)).unwrap(),
        );
        put(&mut w, spikes, 120, b(5, 2));
        put(&mut w, spikes, 130, b(6, 2));
        for tick in 1..=7 {
            put(&mut w, spikes, tick * 10, b(tick, 1));
        }
        // The core was still on its last grant when the RESTORE came.
        put(&mut w, spikes, 105, b(8, 1));
        let answer = Reached {
            seq: 5,
            tick: 4,
            batches: 8,
            max_late_us: 0,
        };
        put(
            &mut w,
            topics::CORE_REACHED.suffix,
            110,
            serde_json::to_vec(&answer).unwrap(),
        );
        for (i, tick) in (7..=9).enumerate() {
            put(&mut w, spikes, 140 + i as u64, b(tick, 2));
        }
        w.finish().unwrap();
        let r = Recording::open(&path).unwrap();
        assert!(r.ordered_by_publish_time());
        let rw = restores(&r).unwrap();
        assert_eq!(
            rw,
            vec![Rewind {
                sent: 100,
                answered: 110,
                tick: 5
            }]
        );
        let got: Vec<(u64, u32)> = folded_batches(&r, spikes, &[(rw[0].answered, 5)])
            .unwrap()
            .iter()
            .map(|(_, x)| (x.tick, x.neurons.as_slice()[0]))
            .collect();
        let want: Vec<(u64, u32)> = (1..=4)
            .map(|t| (t, 1))
            .chain((5..=9).map(|t| (t, 2)))
            .collect();
        assert_eq!(got, want);
        // The file order alone (an older recording) would have kept old batches
        // and dropped new ones.
        let mut plain = r.clone();
        plain.metadata.clear();
        let old: Vec<(u64, u32)> = folded_batches(&plain, spikes, &[(0, 5)])
            .unwrap()
            .iter()
            .map(|(_, x)| (x.tick, x.neurons.as_slice()[0]))
            .collect();
        assert_ne!(old, want);
        let _ = std::fs::remove_file(&path);
    }
}
