//! The logic of the robot-link and robot-sim services, shared and bus-agnostic.
//!
//! [`Core`] turns `robot/cmd` messages into `robot/reply` (same seq) and
//! `robot/pose`, over a [`Backend`]: [`LinkBackend`] (the physical robot over UDP)
//! or [`SimBackend`] (a simulated grid robot). [`serve`] runs a core on the bus.
//!
//! Idempotency: every executed command's reply is kept by seq. A command whose seq
//! was already executed (a restarted planner re-sending what was not acknowledged)
//! gets the kept reply again and is **not** executed a second time (never a second
//! physical move). The same seq with a different command is refused with an error.
use crate::geometry;
use crate::journal::{self, Journal, Resumed};
use crate::link::{Health, LinkError, RobotLink};
use crate::sim::SimRobot;
use bus::{Bus, BusError};
use protocol::{
    topics, CmdKind, FixedStr, Heading, LinkHealth, Pose, Reading, ReplyKind, RobotCmd, RobotReply,
    ServiceState, Status,
};
use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use vocab::Cell;

/// A decoded command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    Move(Heading),
    Scan,
    /// Put the robot (simulator) / tell the link where the robot was put (physical).
    /// `scans`: how many scans the robot has made at that pose (the checkpoint's
    /// count); a simulator brings its world events back to it.
    Reset {
        cell: Cell,
        heading: Heading,
        scans: u32,
    },
}

impl Command {
    pub fn decode(c: &RobotCmd) -> Result<Command, protocol::DecodeError> {
        Ok(match c.kind()? {
            CmdKind::Move => Command::Move(c.direction()?),
            CmdKind::Scan => Command::Scan,
            CmdKind::Reset => {
                let coord = |v: i32, field| {
                    u32::try_from(v).map_err(|_| protocol::DecodeError {
                        message: "RobotCmd",
                        field,
                        value: v as u64,
                        expected: "a cell coordinate >= 0",
                    })
                };
                Command::Reset {
                    cell: (coord(c.x, "x")?, coord(c.y, "y")?),
                    heading: c.direction()?,
                    scans: c.scans,
                }
            }
        })
    }
    pub fn encode(self, seq: u64) -> RobotCmd {
        let (kind, direction, x, y, scans) = match self {
            Command::Move(d) => (CmdKind::Move, d, 0, 0, 0),
            Command::Scan => (CmdKind::Scan, Heading::Up, 0, 0, 0),
            Command::Reset {
                cell,
                heading,
                scans,
            } => (CmdKind::Reset, heading, cell.0 as i32, cell.1 as i32, scans),
        };
        RobotCmd {
            seq,
            kind: kind.code(),
            direction: direction.code(),
            _pad: [0; 2],
            x,
            y,
            scans,
            _pad2: [0; 4],
        }
    }
}

/// What a backend did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    MoveDone,
    /// Right, front, left.
    Scan([Reading; 3]),
    Reset,
}

/// A robot the service drives.
pub trait Backend {
    /// Carry `cmd` out. `on_wire` runs once a physical move's byte went out (a
    /// journal marks it); a simulator never calls it.
    fn execute(&mut self, cmd: Command, on_wire: &mut dyn FnMut()) -> Result<Outcome, String>;
    fn pose(&self) -> (Cell, Heading);
    /// A command a previous life of this process carried out with `reply` (its
    /// journal): take on what it did to the pose, without touching the robot.
    fn restore(&mut self, _cmd: Command, _reply: &RobotReply) {}
    /// Wait for the end of a move a previous life put on the wire at `on_wire_ms`
    /// (ms since the Unix epoch): the robot may still be driving it.
    fn await_move(&mut self, _on_wire_ms: u64) {}
    /// The pose is no longer known (`why`): refuse all but a Reset.
    fn lose_pose(&mut self, _why: String) {}
    /// Started again with a journal: the pose comes from it, not from a Reset.
    fn resumed(&mut self) {}
    /// Why `cmd` cannot be executed now, if so: refused without being executed or
    /// kept for duplicates, so the same seq runs once the backend is ready.
    fn not_ready(&self, _cmd: &Command) -> Option<String> {
        None
    }
    /// False while [`Backend::pose`] is a placeholder (a restarted simulator before
    /// its Reset): no pose is published then.
    fn pose_known(&self) -> bool {
        true
    }
    /// Link health (physical link only).
    fn health(&self) -> Option<&Health> {
        None
    }
}

/// The physical robot: UDP link + dead-reckoned pose.
///
/// The robot knows nothing of cells, so the pose is the link's own bookkeeping,
/// from the start pose and the moves sent. A failed scan means the robot was
/// unreachable for a while — long enough that a move sent around then may have
/// been lost (e.g. a firmware restart), so the pose can no longer be trusted: the
/// backend latches *faulted* and answers every command except Reset with an error
/// until a Reset says where the robot is. That keeps wrong readings out of the map.
pub struct LinkBackend {
    link: RobotLink,
    cell: Cell,
    heading: Heading,
    faulted: Option<String>,
    /// Started again without a journal: refuses all but a Reset, without keeping
    /// the refusal ([`LINK_AWAITING_RESET`]).
    awaiting_reset: bool,
}

/// Start of the detail of the error reply of a link restarted without a journal
/// before a Reset told it the pose ([`LinkBackend::restarted`]).
pub const LINK_AWAITING_RESET: &str =
    "robot-link restarted without a journal: pose unknown until a Reset";

impl LinkBackend {
    pub fn new(link: RobotLink, cell: Cell, heading: Heading) -> LinkBackend {
        LinkBackend {
            link,
            cell,
            heading,
            faulted: None,
            awaiting_reset: false,
        }
    }
    /// A link started again within a run: where the robot is comes from its
    /// journal ([`Core::resume`]) or, without one, from the planner's Reset.
    pub fn restarted(link: RobotLink, cell: Cell, heading: Heading) -> LinkBackend {
        LinkBackend {
            awaiting_reset: true,
            ..LinkBackend::new(link, cell, heading)
        }
    }
    pub fn link(&self) -> &RobotLink {
        &self.link
    }
    pub fn faulted(&self) -> Option<&str> {
        self.faulted.as_deref()
    }
    fn step(&mut self, d: Heading) {
        // Dead reckoning; the link knows no grid. A move off the top or left edge
        // cannot be represented: the robot hit the arena wall.
        match d.step(self.cell) {
            Some(c) => self.cell = c,
            None => {
                tracing::warn!(cell = ?self.cell, dir = %d, "robot link: move off the grid edge; pose kept")
            }
        }
        self.heading = d;
    }
}

impl Backend for LinkBackend {
    fn not_ready(&self, cmd: &Command) -> Option<String> {
        (self.awaiting_reset && !matches!(cmd, Command::Reset { .. })).then(|| {
            format!(
                "{LINK_AWAITING_RESET} (sent by the planner); {} refused",
                describe(*cmd)
            )
        })
    }
    fn execute(&mut self, cmd: Command, on_wire: &mut dyn FnMut()) -> Result<Outcome, String> {
        // The physical robot's world is what it is: only the pose is taken.
        if let Command::Reset { cell, heading, .. } = cmd {
            if let Some(f) = self.faulted.take() {
                tracing::info!(was = %f, "robot link: fault cleared by reset");
            }
            self.awaiting_reset = false;
            self.cell = cell;
            self.heading = heading;
            return Ok(Outcome::Reset);
        }
        if let Some(f) = &self.faulted {
            return Err(format!(
                "link faulted ({f}); send Reset with the robot's pose to resume"
            ));
        }
        let r = match cmd {
            Command::Move(d) => self.link.send_move(d, on_wire).map(|_| {
                self.step(d);
                Outcome::MoveDone
            }),
            Command::Scan => self
                .link
                .scan()
                .map(|r| Outcome::Scan(r.map(|b| b.reading()))),
            Command::Reset { .. } => unreachable!("handled above"),
        };
        r.map_err(|e: LinkError| {
            let msg = e.to_string();
            tracing::error!(error = %msg, "robot link: command failed; pose no longer trusted");
            self.faulted = Some(msg.clone());
            msg
        })
    }
    fn restore(&mut self, cmd: Command, reply: &RobotReply) {
        match (cmd, reply.kind()) {
            (_, Ok(ReplyKind::Error)) => {
                self.faulted = Some(reply.detail.as_str().into_owned());
            }
            (Command::Reset { cell, heading, .. }, _) => {
                self.faulted = None;
                self.cell = cell;
                self.heading = heading;
            }
            (Command::Move(d), _) => self.step(d),
            (Command::Scan, _) => {}
        }
    }
    fn await_move(&mut self, on_wire_ms: u64) {
        let left = crate::journal::move_left(on_wire_ms, self.link.config().move_time);
        tracing::info!(
            left_ms = left.as_millis() as u64,
            "robot link: waiting out the move the previous life sent"
        );
        if let Err(e) = self.link.wait_out(left) {
            tracing::warn!(error = %e, "robot link: waiting out a move");
        }
    }
    fn lose_pose(&mut self, why: String) {
        self.faulted = Some(why);
    }
    fn resumed(&mut self) {
        self.awaiting_reset = false;
    }
    fn pose(&self) -> (Cell, Heading) {
        (self.cell, self.heading)
    }
    /// A faulted link's dead reckoning is not trusted.
    fn pose_known(&self) -> bool {
        self.faulted.is_none() && !self.awaiting_reset
    }
    fn health(&self) -> Option<&Health> {
        Some(self.link.health())
    }
}

/// The simulated grid robot.
pub struct SimBackend {
    robot: SimRobot,
    /// Restarted by the launcher: where the robot is and how far the world's
    /// events are is only known to the planner, so every command but a Reset is
    /// refused until one comes ([`AWAITING_RESET`]). A command resent to the new
    /// process before the planner noticed the restart would otherwise run from the
    /// world's start cell.
    awaiting_reset: bool,
}

/// Start of the detail of the error reply of a restarted simulator that has not
/// been reset yet ([`SimBackend::restarted`]).
pub const AWAITING_RESET: &str = "robot-sim restarted: pose unknown until a Reset";

impl SimBackend {
    pub fn new(robot: SimRobot) -> SimBackend {
        SimBackend {
            robot,
            awaiting_reset: false,
        }
    }
    /// A simulator started again within a run: it refuses commands until a Reset.
    pub fn restarted(robot: SimRobot) -> SimBackend {
        SimBackend {
            robot,
            awaiting_reset: true,
        }
    }
}

impl Backend for SimBackend {
    fn not_ready(&self, cmd: &Command) -> Option<String> {
        (self.awaiting_reset && !matches!(cmd, Command::Reset { .. })).then(|| {
            format!(
                "{AWAITING_RESET} (sent by the planner); {} refused",
                describe(*cmd)
            )
        })
    }
    fn pose_known(&self) -> bool {
        !self.awaiting_reset
    }
    fn execute(&mut self, cmd: Command, _on_wire: &mut dyn FnMut()) -> Result<Outcome, String> {
        match cmd {
            Command::Move(d) => self.robot.step(d).map(|_| Outcome::MoveDone),
            Command::Scan => Ok(Outcome::Scan(self.robot.scan())),
            Command::Reset {
                cell,
                heading,
                scans,
            } => {
                let r = self.robot.reset(cell, heading, u64::from(scans));
                if r.is_ok() {
                    self.awaiting_reset = false;
                }
                r.map(|_| Outcome::Reset)
            }
        }
    }
    fn pose(&self) -> (Cell, Heading) {
        self.robot.pose()
    }
}

/// The result of handling one command.
#[derive(Clone, Debug, PartialEq)]
pub struct Handled {
    pub reply: RobotReply,
    /// False for a duplicate seq answered from the cache (or a refused command).
    pub executed: bool,
    /// The new pose if it changed.
    pub pose: Option<Pose>,
    /// The command executed, to log once the reply is out ([`Executed::log`]).
    pub log: Option<Executed>,
}

/// A command a backend executed, for the log. Logged after the reply is sent: a
/// line is a write that wakes the launcher's log reader, and the planner's round
/// trip must not wait for either.
#[derive(Clone, Debug, PartialEq)]
pub struct Executed {
    pub seq: u64,
    pub cmd: Command,
    pub outcome: Result<Outcome, String>,
    pub ms: u64,
}

impl Executed {
    pub fn log(&self) {
        tracing::info!(seq = self.seq, cmd = ?self.cmd, outcome = ?self.outcome, ms = self.ms, "command");
    }
}

/// Seq-idempotent command handling over a backend.
pub struct Core<B: Backend> {
    backend: B,
    done: BTreeMap<u64, (RobotCmd, RobotReply)>,
    order: VecDeque<u64>,
    /// Replies kept for duplicates.
    pub cache_size: usize,
    /// Highest seq dropped from the cache: older seqs can no longer be answered.
    evicted: Option<u64>,
    pose_seq: u64,
    last_pose: Option<(Cell, Heading)>,
    pub executed: u64,
    pub duplicates: u64,
    /// Every command and reply on disk as well ([`crate::journal`]).
    journal: Option<Journal>,
    /// Why the journal can no longer be written: commands are refused.
    journal_broken: Option<String>,
    /// A move a previous life put on the wire and did not answer: finished (waited
    /// out) before any command.
    under_way: Option<journal::Open>,
}

fn reply(seq: u64, kind: ReplyKind, readings: [Reading; 3], detail: &str) -> RobotReply {
    RobotReply {
        seq,
        kind: kind.code(),
        readings: readings.map(|r| r.code()),
        _pad: [0; 4],
        detail: FixedStr::truncated(detail),
    }
}

fn error_reply(seq: u64, detail: &str) -> RobotReply {
    reply(seq, ReplyKind::Error, [Reading::Missing; 3], detail)
}

fn same_command(a: &RobotCmd, b: &RobotCmd) -> bool {
    (a.kind, a.direction, a.x, a.y, a.scans) == (b.kind, b.direction, b.x, b.y, b.scans)
}

impl<B: Backend> Core<B> {
    pub fn new(backend: B) -> Core<B> {
        Core {
            backend,
            done: BTreeMap::new(),
            order: VecDeque::new(),
            cache_size: 4096,
            evicted: None,
            pose_seq: 0,
            last_pose: None,
            executed: 0,
            duplicates: 0,
            journal: None,
            journal_broken: None,
            under_way: None,
        }
    }

    /// Write every command and reply to `journal` from now on.
    pub fn with_journal(mut self, journal: Journal) -> Self {
        self.journal = Some(journal);
        self
    }

    /// A process started again with the journal of its previous life: the replies
    /// it gave are kept for duplicates, the pose is where they lead, and its last
    /// command, if unanswered, is settled: a move whose byte went out is waited out
    /// before the next command and then answered as done; a move journaled but
    /// not marked on the wire (the process died around the send) leaves the pose
    /// unknown, and its seq is answered with an error saying so. A scan or Reset
    /// runs again when it is sent again.
    pub fn resume(backend: B, journal: Journal, resumed: Resumed) -> Core<B> {
        let mut core = Core::new(backend).with_journal(journal);
        core.backend.resumed();
        for (cmd, reply) in &resumed.done {
            if let Ok(c) = Command::decode(cmd) {
                core.backend.restore(c, reply);
            }
            core.remember(*cmd, *reply);
        }
        if let Some(open) = resumed.open {
            if let Ok(Command::Move(d)) = Command::decode(&open.cmd) {
                let seq = open.cmd.seq;
                match open.on_wire_ms {
                    Some(_) => {
                        tracing::warn!(seq, dir = %d, "the previous life's move was on the wire: it is finished before the next command");
                        // The robot is driving there.
                        let done = reply(seq, ReplyKind::MoveDone, [Reading::Missing; 3], "");
                        core.backend.restore(Command::Move(d), &done);
                        core.under_way = Some(open);
                    }
                    None => {
                        let why = format!(
                            "robot-link stopped while sending the move {} (seq {seq}): the robot may or may not have got it",
                            d.name()
                        );
                        tracing::error!("{why}");
                        core.backend.lose_pose(why.clone());
                        let r = error_reply(seq, &why);
                        core.journal_write(|j| j.reply(&r));
                        core.remember(open.cmd, r);
                    }
                }
            }
        }
        core
    }

    fn remember(&mut self, cmd: RobotCmd, r: RobotReply) {
        self.done.insert(cmd.seq, (cmd, r));
        self.order.push_back(cmd.seq);
        while self.order.len() > self.cache_size.max(1) {
            if let Some(old) = self.order.pop_front() {
                self.done.remove(&old);
                self.evicted = Some(self.evicted.map_or(old, |e| e.max(old)));
            }
        }
    }

    /// The previous life's move under way: wait for its end, answer it as done.
    fn finish_under_way(&mut self) {
        let Some(open) = self.under_way.take() else {
            return;
        };
        if let Some(t) = open.on_wire_ms {
            self.backend.await_move(t);
        }
        let r = reply(open.cmd.seq, ReplyKind::MoveDone, [Reading::Missing; 3], "");
        self.journal_write(|j| j.reply(&r));
        self.remember(open.cmd, r);
    }

    fn journal_write(
        &mut self,
        write: impl FnOnce(&mut Journal) -> Result<(), crate::textlog::TextLogError>,
    ) {
        if let Some(Err(e)) = self.journal.as_mut().map(write) {
            self.journal_failed(e);
        }
    }

    fn journal_failed(&mut self, e: crate::textlog::TextLogError) {
        tracing::error!(error = %e, "robot link: the journal cannot be written; further commands are refused");
        self.journal_broken.get_or_insert(e.to_string());
    }
    pub fn backend(&self) -> &B {
        &self.backend
    }
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }
    /// Number this process's poses after `seq`: a service restarted within a run
    /// must not reuse its predecessor's pose seqs, which receivers (the map-store)
    /// take as repeats and drop.
    pub fn poses_after(mut self, seq: u64) -> Self {
        self.pose_seq = seq;
        self
    }
    /// The current pose as a message, unless the backend does not know it yet.
    pub fn known_pose_msg(&mut self) -> Option<Pose> {
        self.backend.pose_known().then(|| self.pose_msg())
    }
    /// The current pose as a message. Its seq grows by one each time the pose
    /// changes (heartbeat repeats carry the same seq, so receivers can dedupe).
    pub fn pose_msg(&mut self) -> Pose {
        let (c, h) = self.backend.pose();
        if self.last_pose != Some((c, h)) {
            self.pose_seq += 1;
            self.last_pose = Some((c, h));
        }
        geometry::pose_msg(self.pose_seq, c, h)
    }

    pub fn handle(&mut self, cmd: &RobotCmd) -> Handled {
        let seq = cmd.seq;
        // Whatever comes next, the robot may still be driving that move.
        self.finish_under_way();
        let refused = |detail: &str| Handled {
            reply: error_reply(seq, detail),
            executed: false,
            pose: None,
            log: None,
        };
        if let Some((old, r)) = self.done.get(&seq) {
            if same_command(old, cmd) {
                self.duplicates += 1;
                tracing::info!(
                    seq,
                    "duplicate command: answering with the kept reply, not executing again"
                );
                return Handled {
                    reply: *r,
                    executed: false,
                    pose: None,
                    log: None,
                };
            }
            let msg = format!(
                "seq {seq} was already used for another command (kind {} direction {}); refused",
                old.kind, old.direction
            );
            tracing::warn!("{msg}");
            return refused(&msg);
        }
        if self.evicted.is_some_and(|e| seq <= e) {
            let msg = format!(
                "seq {seq} is older than the {} kept replies; refused",
                self.cache_size
            );
            tracing::warn!("{msg}");
            return refused(&msg);
        }
        if let Some(why) = Command::decode(cmd)
            .ok()
            .and_then(|c| self.backend.not_ready(&c))
        {
            tracing::warn!(seq, "{why}");
            return refused(&why);
        }
        // Written before it is executed: a next life must know it may have run.
        self.journal_write(|j| j.command(cmd));
        if let Some(why) = &self.journal_broken {
            return refused(&format!("robot-link journal: {why}; refused"));
        }
        let before = self.backend.pose();
        let was_known = self.backend.pose_known();
        let mut log = None;
        let r = match Command::decode(cmd) {
            Err(e) => {
                tracing::warn!(seq, error = %e, "bad command");
                error_reply(seq, &e.to_string())
            }
            Ok(c) => {
                let t0 = Instant::now();
                let journal = &mut self.journal;
                let mut mark = Ok(());
                let out = self.backend.execute(c, &mut || {
                    if let Some(j) = journal.as_mut() {
                        mark = j.on_wire(seq);
                    }
                });
                if let Err(e) = mark {
                    self.journal_failed(e);
                }
                log = Some(Executed {
                    seq,
                    cmd: c,
                    outcome: out.clone(),
                    ms: t0.elapsed().as_millis() as u64,
                });
                match out {
                    Ok(Outcome::MoveDone) => {
                        reply(seq, ReplyKind::MoveDone, [Reading::Missing; 3], "")
                    }
                    Ok(Outcome::Reset) => {
                        reply(seq, ReplyKind::MoveDone, [Reading::Missing; 3], "reset")
                    }
                    Ok(Outcome::Scan(rs)) => reply(seq, ReplyKind::Scan, rs, ""),
                    Err(e) => error_reply(seq, &e),
                }
            }
        };
        self.journal_write(|j| j.reply(&r));
        self.executed += 1;
        self.remember(*cmd, r);
        // A Reset makes a placeholder pose known: published even if unchanged.
        let pose = (self.backend.pose() != before || !was_known)
            .then(|| self.known_pose_msg())
            .flatten();
        Handled {
            reply: r,
            executed: true,
            pose,
            log,
        }
    }

    /// A `robot/health` message, if the backend has a link.
    pub fn health_msg(&self, seq: u64) -> Option<LinkHealth> {
        self.backend.health().map(|h| h.message(seq))
    }
}

/// A seq from the wall clock (µs since the Unix epoch, at least 1): larger than
/// any seq an earlier process of the same run counted up to, so a restarted
/// process starts its seqs there (robot commands, poses).
pub fn clock_seq() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(1)
        .max(1)
}

/// The poses a robot service published last, for a map-store that restarts: it
/// stores poses by seq (a repeat is ignored), so those it missed while it was
/// down, or before it subscribed, are sent again when a new map-store process
/// shows on `status`.
#[derive(Default)]
struct PoseTrail {
    poses: std::collections::VecDeque<protocol::Pose>,
    store_pid: Option<u32>,
}

impl PoseTrail {
    /// Poses kept: far more than a map-store's restart takes (a few hundred ms).
    const KEEP: usize = 1024;

    fn record(&mut self, p: &protocol::Pose) {
        if self.poses.back().is_some_and(|b| b.seq == p.seq) {
            return; // a heartbeat repeat
        }
        self.poses.push_back(*p);
        if self.poses.len() > Self::KEEP {
            self.poses.pop_front();
        }
    }

    /// A status: Some(poses to send again) if it shows a map-store process other
    /// than the one seen before, ready (its subscribers exist from Ready on).
    fn store_seen(&mut self, st: &Status) -> Option<usize> {
        if st.service.as_str() != protocol::MAP_STORE
            || st.state().ok() != Some(ServiceState::Ready)
        {
            return None;
        }
        // The first one too: a pose published before it subscribed (the start
        // pose, as the map-store and the robot start side by side) was lost to it.
        let before = self.store_pid.replace(st.pid);
        (before != Some(st.pid) && !self.poses.is_empty()).then_some(self.poses.len())
    }
}

/// Options of [`serve`].
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// Name on the status topic (`robot-link`, `robot-sim`).
    pub service: String,
    /// Detail of the Ready status (what is driven, from where).
    pub detail: String,
    /// How often to publish health and pose when idle.
    pub heartbeat: Duration,
}

fn warn_send(what: &str, r: Result<(), BusError>) {
    if let Err(e) = r {
        tracing::warn!(error = %e, "publishing {what} failed");
    }
}

/// Run a core on the bus until `stop` is set: `robot/cmd` in; `robot/reply`,
/// `robot/pose`, `robot/health` (link only) and `status` out.
pub fn serve<B: Backend>(
    bus: &Bus,
    core: &mut Core<B>,
    opts: &ServeOptions,
    stop: &AtomicBool,
) -> Result<(), BusError> {
    let cmds = bus.subscriber(topics::ROBOT_CMD)?;
    let replies = bus.publisher(topics::ROBOT_REPLY)?;
    let poses = bus.publisher(topics::ROBOT_POSE)?;
    let health = bus.publisher(topics::ROBOT_HEALTH)?;
    let status = bus.publisher(topics::STATUS)?;
    let mut health_seq = 0u64;
    let mut publish_health = |core: &Core<B>| {
        if let Some(h) = core.health_msg(health_seq + 1) {
            health_seq += 1;
            warn_send("health", health.send(&h));
        }
    };
    warn_send(
        "status",
        status.send(&Status::new(
            &opts.service,
            ServiceState::Ready,
            &opts.detail,
        )),
    );
    // Looked at once per loop: status is not this service's to wait on.
    let statuses = bus
        .subscriber(topics::STATUS)?
        .polled(Duration::from_millis(100));
    let mut trail = PoseTrail::default();
    let send_pose = |p: &protocol::Pose, trail: &mut PoseTrail| {
        trail.record(p);
        warn_send("pose", poses.send(p));
    };
    if let Some(p) = core.known_pose_msg() {
        send_pose(&p, &mut trail);
    }
    tracing::info!(robot = bus.robot(), detail = %opts.detail, "{} ready", opts.service);
    let mut last_beat = Instant::now();
    let mut recv_errors = 0u32;
    while !stop.load(Ordering::SeqCst) {
        let cmd = match cmds.recv_timeout(Duration::from_millis(100)) {
            Ok(c) => {
                recv_errors = 0;
                c
            }
            // A shutdown signal can interrupt the wait; anything persistent is fatal.
            Err(_) if stop.load(Ordering::SeqCst) => break,
            Err(e) => {
                recv_errors += 1;
                if recv_errors >= 20 {
                    return Err(e);
                }
                tracing::warn!(error = %e, "receiving robot/cmd failed; retrying");
                std::thread::sleep(Duration::from_millis(50));
                continue;
            }
        };
        if let Some(cmd) = cmd {
            // Every queued command is answered before anything else is done: a
            // planner sends a move and the scan after it together.
            let mut logs = Vec::new();
            let mut next = Some(cmd);
            while let Some(cmd) = next {
                let h = core.handle(&cmd);
                warn_send("reply", replies.send(&h.reply));
                if let Some(p) = h.pose {
                    send_pose(&p, &mut trail);
                }
                logs.extend(h.log);
                // A receive error shows again at the next wait.
                next = cmds.try_recv().unwrap_or(None);
            }
            publish_health(core);
            for e in &logs {
                e.log();
            }
        }
        if last_beat.elapsed() >= opts.heartbeat {
            last_beat = Instant::now();
            publish_health(core);
            // Late joiners (viewers) get the pose without waiting for a move.
            if let Some(p) = core.known_pose_msg() {
                send_pose(&p, &mut trail);
            }
        }
        while let Ok(Some(st)) = statuses.try_recv() {
            if let Some(n) = trail.store_seen(&st) {
                tracing::info!(
                    poses = n,
                    pid = st.pid,
                    "map-store (re)started: the poses it may have missed sent again"
                );
                for p in &trail.poses {
                    warn_send("pose", poses.send(p));
                }
            }
        }
    }
    let detail = format!(
        "stopped: {} commands executed, {} duplicates answered",
        core.executed, core.duplicates
    );
    warn_send(
        "status",
        status.send(&Status::new(&opts.service, ServiceState::Done, &detail)),
    );
    tracing::info!("{} {detail}", opts.service);
    Ok(())
}

pub fn describe(cmd: Command) -> String {
    match cmd {
        Command::Move(d) => format!("move {}", d.name()),
        Command::Scan => "scan".into(),
        Command::Reset {
            cell,
            heading,
            scans,
        } => {
            format!(
                "reset to {cell:?} facing {} after {scans} scans",
                heading.name()
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reset_carries_its_scan_count_and_duplicates_must_match_it() {
        let reset = |scans| Command::Reset {
            cell: (2, 3),
            heading: Heading::Left,
            scans,
        };
        let wire = reset(17).encode(9);
        assert_eq!((wire.seq, wire.x, wire.y, wire.scans), (9, 2, 3, 17));
        assert_eq!(Command::decode(&wire).unwrap(), reset(17));
        // The same seq with another count is another command, not a re-send.
        assert!(same_command(&wire, &reset(17).encode(9)));
        assert!(!same_command(&wire, &reset(18).encode(9)));
        // A Zenoh peer from before the field decodes with 0.
        let mut json = serde_json::to_value(wire).unwrap();
        json.as_object_mut().unwrap().remove("scans");
        let old: RobotCmd = serde_json::from_value(json).unwrap();
        assert_eq!(Command::decode(&old).unwrap(), reset(0));
    }

    #[test]
    fn a_restarted_simulator_refuses_commands_until_a_reset_and_keeps_no_refusal() {
        use crate::sim::{SimConfig, SimRobot};
        let w =
            vocab::World::parse("grid = \"\"\"\n..S.\n....\n..#.\nG...\n\"\"\"", "d", "d").unwrap();
        let mut core = Core::new(SimBackend::restarted(SimRobot::new(
            w,
            SimConfig::default(),
        )))
        .poses_after(900);
        // Before its reset it has no pose to publish (a placeholder: the world's S).
        assert!(core.known_pose_msg().is_none());
        // A move resent to the new process before the planner saw the restart: had
        // it run, it would have started from the world's S (2, 0).
        let mv = Command::Move(Heading::Down).encode(5);
        let h = core.handle(&mv);
        assert_eq!(h.reply.kind().unwrap(), ReplyKind::Error);
        assert!(
            h.reply.detail.as_str().starts_with(AWAITING_RESET),
            "{:?}",
            h.reply.detail
        );
        assert!(!h.executed && h.pose.is_none());
        assert_eq!(core.backend().pose(), ((2, 0), Heading::Down));
        let r = core.handle(
            &Command::Reset {
                cell: (1, 1),
                heading: Heading::Right,
                scans: 3,
            }
            .encode(6),
        );
        assert_eq!(r.reply.kind().unwrap(), ReplyKind::MoveDone);
        // Its pose is known now, and published.
        assert_eq!(r.pose.map(|p| (p.cell_x, p.cell_y)), Some((1, 1)));
        // The refusal was not kept: the same seq now runs, from the reset pose.
        let h = core.handle(&mv);
        assert_eq!(h.reply.kind().unwrap(), ReplyKind::MoveDone);
        assert!(h.executed);
        assert_eq!(core.backend().pose(), ((1, 2), Heading::Down));
        // Its poses are numbered after its predecessor's (900 and before).
        assert_eq!(h.pose.map(|p| p.seq), Some(902));
        // A first start needs no reset.
        let w = vocab::World::parse("grid = \"\"\"\n..S.\n...G\n\"\"\"", "d", "d").unwrap();
        let mut first = Core::new(SimBackend::new(SimRobot::new(w, SimConfig::default())));
        assert!(first.handle(&Command::Scan.encode(1)).executed);
    }

    #[test]
    fn a_new_map_store_process_gets_the_recent_poses_again_and_a_repeat_is_kept_once() {
        let mut t = PoseTrail::default();
        let st = |service: &str, pid: u32| {
            let mut s = Status::new(service, ServiceState::Ready, "");
            s.pid = pid;
            s
        };
        t.record(&geometry::pose_msg(1, (0, 0), Heading::Down));
        t.record(&geometry::pose_msg(1, (0, 0), Heading::Down));
        t.record(&geometry::pose_msg(2, (0, 1), Heading::Down));
        assert_eq!(t.poses.len(), 2, "a heartbeat repeat is one pose");
        // The first map-store seen gets them (the start pose went out before it
        // subscribed); the same one again does not.
        assert_eq!(t.store_seen(&st("map-store", 10)), Some(2));
        assert_eq!(t.store_seen(&st("map-store", 10)), None);
        assert_eq!(t.store_seen(&st("robot-sim", 11)), None);
        let mut starting = st("map-store", 12);
        starting.state = ServiceState::Starting.code();
        assert_eq!(t.store_seen(&starting), None, "not subscribed yet");
        // Another process: it missed what came while it was down.
        assert_eq!(t.store_seen(&st("map-store", 12)), Some(2));
        for k in 3..(PoseTrail::KEEP as u64 + 10) {
            t.record(&geometry::pose_msg(k, (0, 1), Heading::Down));
        }
        assert_eq!(t.poses.len(), PoseTrail::KEEP);
        assert_eq!(
            t.poses.back().map(|p| p.seq),
            Some(PoseTrail::KEEP as u64 + 9)
        );
    }
}
