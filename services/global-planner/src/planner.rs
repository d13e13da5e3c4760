//! The planner process logic: handshake, resume, the controller loop, the final
//! snapshot, waiting for the map-store's outputs.
use crate::coreio::BusCore;
use crate::mapsink::{Consistent, MapSink, RestartNoticed};
use crate::peers::Peers;
use crate::robotio::BusRobot;
use anyhow::Context;
use bus::Bus;
use nav::{Controller, NavError, Observer, RobotIo, Task};
use protocol::{topics, ServiceState, Status};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub const SERVICE: &str = "global-planner";

/// The run stopped early (signal or `stop_after`) after committing its checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interrupted {
    pub iteration: u64,
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Under `hipponav launch` a new launch starts a fresh run (the map-store
        // moves the database aside), so only a direct rerun can resume.
        let hint = if std::env::var_os("HIPPONAV_PROCESS").is_some() {
            "the checkpoint is in the map-store database; a new launch starts a fresh run"
        } else {
            "rerun with the same --store to resume"
        };
        write!(f, "interrupted after iteration {}; {hint}", self.iteration)
    }
}

impl std::error::Error for Interrupted {}

#[derive(Clone, Debug)]
pub struct Options {
    pub config: nav::Config,
    /// The map-store database, opened read-only to find a checkpoint to resume from.
    pub store: Option<PathBuf>,
    /// Wait for the map-store (subscribers at start, acks and Done at the end).
    pub use_store: bool,
    pub startup_timeout: Duration,
    pub core_timeout: Duration,
    pub robot_timeout: Duration,
    pub robot_retries: u32,
    pub robot_first_seq: u64,
    pub resend_every: Duration,
    pub final_timeout: Duration,
    /// Stop (as if interrupted) once this many iterations are done: restart tests and
    /// demos of resume.
    pub stop_after: Option<u64>,
    /// Ask the core for a weight snapshot (stored by the map-store, reloaded by a
    /// restarted core with `--restore-db`) every this many iterations; 0 = only at the end.
    pub snapshot_every: u64,
    /// The core runs a real-time clock: it is already ahead when the planner starts,
    /// so a fresh run starts a few ticks after the core's current tick.
    pub realtime: bool,
    /// Real time: injections are scheduled this many ticks ahead of the core's clock,
    /// so delivery jitter below the lead does not change the run.
    pub lead: u64,
    /// Ask the core for a durable checkpoint at every iteration boundary (off: a
    /// restart of the core can only go back to the start; for benchmarks).
    pub checkpoints: bool,
    /// Lockstep: checkpoint grants are sent ahead ([`BusCore::send_grant`]) and
    /// the checkpoint published once the core answered (see [`Held`]).
    pub overlap_checkpoints: bool,
    /// A physical robot: what it does is kept in this file ([`crate::robotlog`]),
    /// so that a restarted planner knows it. Not used with the simulator, which a
    /// rewind resets.
    pub robot_log: Option<PathBuf>,
    /// fsync it at every record.
    pub robot_log_sync: bool,
    /// How this process was started: a restart reads the robot log of its
    /// previous life; a first start replaces it.
    pub start: runtime::service::Start,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            config: nav::Config::default(),
            store: None,
            use_store: true,
            startup_timeout: Duration::from_secs(10),
            core_timeout: Duration::from_secs(10),
            robot_timeout: Duration::from_secs(2),
            robot_retries: 3,
            robot_first_seq: fresh_robot_seq(),
            resend_every: Duration::from_millis(500),
            final_timeout: Duration::from_secs(30),
            stop_after: None,
            snapshot_every: 10,
            realtime: false,
            lead: 50,
            checkpoints: true,
            overlap_checkpoints: true,
            robot_log: None,
            robot_log_sync: false,
            start: runtime::service::Start::Standalone,
        }
    }
}

/// A checkpoint whose grant was sent ahead: published once the core answered
/// that grant (the point is durable) and the robot confirmed the moves made
/// before it, with the map update seq of its iteration boundary.
struct Held {
    seq: u64,
    cp: nav::Checkpoint,
    last_update: u64,
    moves: u64,
}

/// Publish the held checkpoints that are ready, oldest first; `all`: wait for
/// every grant sent ahead first.
fn release(
    held: &mut std::collections::VecDeque<Held>,
    all: bool,
    core: &mut BusCore,
    robot: &mut BusRobot,
    sink: &mut MapSink,
) -> Result<(), NavError> {
    if all {
        core.await_ahead(&mut |s| sink.spike(&s))?;
    }
    while let Some(h) = held.front() {
        if !core.answered(h.seq) {
            break;
        }
        if robot.moves_confirmed() < h.moves {
            robot.settle()?;
        }
        sink.publish_checkpoint_as_of(&h.cp, h.last_update);
        held.pop_front();
    }
    Ok(())
}

#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    #[serde(flatten)]
    pub summary: nav::Summary,
    /// Iteration of the checkpoint this run resumed from.
    pub resumed_from: Option<u64>,
    pub grants: u64,
    pub spike_batches: u64,
    pub map_updates: u64,
    pub map_resends: u64,
    pub robot_requests: u64,
    pub robot_resends: u64,
    /// What the map-store reported when it finished.
    pub map_store: Option<String>,
    pub recovery: Recovery,
    /// Where the wall time went (`wall_s` is their sum).
    pub phases: Phases,
}

/// The planner's wall time in three parts, so the navigation loop can be compared
/// with the in-process run's (`hipponav bench run`).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Phases {
    /// Start → all peers connected, controller built (state `running`).
    pub startup_s: f64,
    /// `running` → the controller's last step (goal reached or unachievable).
    pub loop_s: f64,
    /// Last step → outputs written by the map-store and the core finished.
    pub finish_s: f64,
    /// Of the whole run: in grants (sent → the core's Reached: its simulation
    /// and the bus both ways) and in robot requests (sent → reply).
    pub in_grants_s: f64,
    pub in_robot_s: f64,
    /// This process's blocking receives: found while spinning / slept.
    pub bus_waits: bus::WaitStats,
}

/// Robot services answer a repeated seq from a cache, so a restarted planner must not
/// reuse the seqs of its previous life: start from the wall clock in µs (a run sends
/// far fewer commands than µs pass before a restart).
pub fn fresh_robot_seq() -> u64 {
    robot::service::clock_seq()
}

fn status(p: &bus::Publisher<Status>, s: ServiceState, detail: &str) {
    let _ = p.send(&Status::new(SERVICE, s, detail));
}

/// The run cannot continue with a correct result (state lost, or the map-store's
/// self-check failed): the planner exits with [`runtime::EXIT_FATAL`] so it is not
/// restarted into the same outcome.
#[derive(Debug)]
pub struct Fatal(pub String);

impl std::fmt::Display for Fatal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Fatal {}

/// What the store holds to resume from: the checkpoint (with its seq and last
/// update), the next update / checkpoint seqs, and the robot's last stored cell.
struct Resume {
    at: Option<Consistent>,
    last_pose: Option<vocab::Cell>,
}

/// The checkpoint to resume from, if the store holds one for this task.
fn find_checkpoint(opts: &Options, task: &Task) -> anyhow::Result<Resume> {
    let none = Resume {
        at: None,
        last_pose: None,
    };
    let Some(path) = &opts.store else {
        return Ok(none);
    };
    let Some(store) = store::Store::open_read_only(path)? else {
        return Ok(none);
    };
    // A stored cell is never negative (robot services keep cells in the grid).
    let last_pose = store
        .path_cells()?
        .last()
        .and_then(|&(x, y)| Some((u32::try_from(x).ok()?, u32::try_from(y).ok()?)));
    let Some(row) = store.latest_checkpoint()? else {
        return Ok(Resume {
            at: None,
            last_pose,
        });
    };
    let cp: nav::Checkpoint = serde_json::from_str(&row.json).with_context(|| {
        format!(
            "{}: checkpoint seq {} is not a controller checkpoint",
            path.display(),
            row.seq
        )
    })?;
    if cp.task != *task {
        anyhow::bail!(
            "{}: holds a checkpoint for another task ({:?}); use a fresh --store file",
            path.display(),
            cp.task
        );
    }
    Ok(Resume {
        at: Some(Consistent {
            seq: row.seq,
            last_update: row.last_update,
            cp,
        }),
        last_pose,
    })
}

/// Counters of the crash handling, in the outcome.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Recovery {
    /// Rewinds done (after restarts of other processes, or this planner's own).
    pub rewinds: u64,
    /// Restarts of robot-sim handled without a rewind: the new process was reset
    /// to the robot's pose and scan count and given its commands in flight again.
    pub robot_resets: u64,
    /// Restarts of the map-store handled without a rewind: the new process was
    /// sent the core's spike batches since its last acknowledged checkpoint.
    pub store_replays: u64,
    /// Each rewind: who restarted and where the run went back to; then each
    /// robot reset.
    pub log: Vec<String>,
}

struct Ctx<'a> {
    task: Task,
    opts: &'a Options,
    st: &'a bus::Publisher<Status>,
}

/// Rewind every process to `target` (None: the start of the run): the core to its
/// durable state, the robot to the checkpoint's pose, the map sink's seqs to the
/// checkpoint's, and a fresh controller from the checkpoint. Fatal where state cannot
/// come back.
fn rewind(
    cx: &Ctx,
    target: Option<&Consistent>,
    core: &mut BusCore,
    robot: &mut BusRobot,
    sink: &mut MapSink,
    why: &str,
) -> anyhow::Result<Controller> {
    let (next, iteration, seq) = match target {
        Some(c) => (c.cp.tick, c.cp.iteration, c.seq),
        None => (0, 0, 0),
    };
    let manual = match target {
        Some(c) => format!(
            "a manual resume is possible from checkpoint seq {} (iteration {}, tick {}) in {}",
            c.seq,
            c.cp.iteration,
            c.cp.tick,
            cx.opts
                .store
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "the map-store database".into())
        ),
        None => "no checkpoint was committed yet: start a new run".into(),
    };
    tracing::warn!(why, next, iteration, seq, "rewinding");
    status(
        cx.st,
        ServiceState::Running,
        &format!("rewinding to iteration {iteration} (tick {next}): {why}"),
    );
    match core.restore(next) {
        Ok(()) => {}
        Err(Ok(lost)) => {
            return Err(Fatal(format!(
                "{} lost its state ({why}): {lost}; {manual}",
                core.name()
            ))
            .into())
        }
        Err(Err(e)) => return Err(anyhow::anyhow!(e).context("rewinding the core")),
    }
    // The robot's body as it was at the checkpoint (not the controller's heading d,
    // which differs right after a dead end).
    // With its scan count: a simulator's world events are keyed by it.
    let (cell, heading, scans) = match target {
        Some(c) => (c.cp.c, c.cp.body, c.cp.counts.scans),
        None => (cx.task.start, cx.task.heading, 0),
    };
    if let Err(lost) = robot.rewind_to(cell, heading, scans) {
        return Err(Fatal(format!("robot state lost ({why}): {lost}; {manual}")).into());
    }
    sink.rewind();
    let ctl = match target {
        Some(c) => Controller::resume(cx.opts.config.clone(), c.cp.clone()),
        None => Controller::new(cx.task, cx.opts.config.clone()),
    };
    Ok(experiment::wave::attach(ctl, cx.task)?)
}

/// A physical robot's log ([`crate::robotlog`]): read back when this planner
/// resumes a run (a restart, or a checkpoint outside the launcher), else a new
/// one. True if a previous life's log was read (the robot's body comes from it).
fn open_robot_log(
    opts: &Options,
    task: &Task,
    resuming: bool,
    robot: &mut BusRobot,
) -> anyhow::Result<bool> {
    use crate::robotlog::RobotLog;
    use runtime::service::Start;
    let Some(path) = &opts.robot_log else {
        return Ok(false);
    };
    if !robot.physical {
        return Ok(false);
    }
    let resume = match opts.start {
        Start::First => false,
        Start::Restart(_) => true,
        Start::Standalone => resuming,
    };
    if resume && path.exists() {
        let (log, loaded) = RobotLog::open(path, task.start, task.heading).map_err(|e| {
            Fatal(format!(
                "{e}: the robot's moves since the last checkpoint are not known"
            ))
        })?;
        let start = crate::robotio::Body {
            cell: task.start,
            heading: task.heading,
        };
        robot.resume_log(log.synced(opts.robot_log_sync), loaded, start);
        return Ok(true);
    }
    if resume {
        tracing::warn!(log = %path.display(), "resuming without a robot log: a physical robot that moved since the checkpoint cannot be followed");
    }
    robot.keep_log(RobotLog::create(path, task.start, task.heading)?.synced(opts.robot_log_sync));
    Ok(false)
}

pub fn run(bus: &Bus, task: Task, opts: &Options, stop: &AtomicBool) -> anyhow::Result<Outcome> {
    let t0 = Instant::now();
    let st = bus.publisher(topics::STATUS)?;
    status(&st, ServiceState::Starting, "opening topics");
    let resume = find_checkpoint(opts, &task)?;
    let peers = Peers::open(bus)?;
    let mut core = BusCore::open(bus, opts.core_timeout, peers.clone())?;
    core.keep_log = opts.use_store;
    let mut robot = BusRobot::open(
        bus,
        opts.robot_timeout,
        opts.robot_retries,
        opts.robot_first_seq,
        peers.clone(),
    )?;
    // Lockstep with the simulator: a move is confirmed while the core simulates
    // the rest of the step (RobotIo::settle before the checkpoint is published).
    robot.physical = opts.config.sensing == nav::Sensing::Scan;
    robot.defer_moves = !opts.realtime && !robot.physical;
    let logged = open_robot_log(opts, &task, resume.at.is_some(), &mut robot)?;
    let (first_update, first_cp) = match &resume.at {
        Some(c) => (c.last_update + 1, c.seq + 1),
        None => (1, 1),
    };
    let mut sink = MapSink::open(
        bus,
        first_update,
        first_cp,
        opts.resend_every,
        peers.clone(),
    )?;
    // Spawned early by the launcher (`early = true`): every topic is open; begin
    // once the core, robot and map-store are ready.
    match runtime::service::pass_start_gate(stop) {
        Ok(()) => {}
        Err(runtime::service::StartGateError::Stopped) => {
            return Err(Interrupted { iteration: 0 }.into())
        }
        Err(e) => anyhow::bail!(e),
    }
    if !core.wait_for_core(opts.startup_timeout) {
        anyhow::bail!(
            "no spiking-core subscribed to core/grant within {:?}",
            opts.startup_timeout
        );
    }
    if !robot.wait_for_robot(opts.startup_timeout) {
        anyhow::bail!(
            "no robot service subscribed to robot/cmd within {:?}",
            opts.startup_timeout
        );
    }
    if opts.use_store && !sink.wait_for_store(opts.startup_timeout) {
        anyhow::bail!(
            "no map-store subscribed to map/update within {:?}",
            opts.startup_timeout
        );
    }
    status(
        &st,
        ServiceState::Ready,
        "core, robot and map-store connected",
    );
    robot.finish_in_flight()?;
    let cx = Ctx {
        task,
        opts,
        st: &st,
    };
    let mut recovery = Recovery::default();
    let core_next = core.next_tick()?;
    if opts.realtime {
        core.lead = Some(opts.lead);
    }
    let resumed_from = resume.at.as_ref().map(|c| c.cp.iteration);
    let mut ctl = match &resume.at {
        Some(c) if !opts.realtime => {
            tracing::info!(
                iteration = c.cp.iteration,
                tick = c.cp.tick,
                core_next,
                "resuming from checkpoint"
            );
            if !logged {
                robot.body = crate::robotio::Body {
                    cell: resume.last_pose.unwrap_or(c.cp.c),
                    heading: c.cp.body,
                };
            }
            sink.set_acked(c.clone());
            recovery.rewinds += 1;
            recovery.log.push(format!(
                "planner restart: resumed from iteration {}",
                c.cp.iteration
            ));
            // Everyone goes back to the checkpoint: the run continues bit for bit.
            rewind(
                &cx,
                Some(c),
                &mut core,
                &mut robot,
                &mut sink,
                "planner restarted",
            )?
        }
        Some(c) => {
            // Real time: the core's clock cannot go back without a gap; continue from it.
            let mut cp = c.cp.clone();
            if !logged {
                robot.body = crate::robotio::Body {
                    cell: resume.last_pose.unwrap_or(cp.c),
                    heading: cp.body,
                };
            }
            // The robot may have moved on after the checkpoint: put it back.
            if let Err(lost) = robot.rewind_to(cp.c, cp.body, cp.counts.scans) {
                return Err(Fatal(format!("robot state lost (planner restarted): {lost}")).into());
            }
            sink.set_acked(c.clone());
            cp.tick = cp.tick.max(core_next + opts.lead);
            experiment::wave::attach(Controller::resume(opts.config.clone(), cp), task)?
        }
        None => {
            let mut config = opts.config.clone();
            if opts.realtime {
                // The core's clock is already running: start a lead ahead of it, so the
                // first injections arrive before their tick.
                config.timing.start_tick = config.timing.start_tick.max(core_next + opts.lead);
            }
            let start = config.timing.start_tick;
            if !logged {
                robot.body = crate::robotio::Body {
                    cell: task.start,
                    heading: task.heading,
                };
            }
            if core_next > start.max(1) {
                // A planner restarted before its first checkpoint: back to the start.
                tracing::info!(
                    core_next,
                    "core is ahead without a checkpoint: rewinding to the start"
                );
                rewind(
                    &cx,
                    None,
                    &mut core,
                    &mut robot,
                    &mut sink,
                    "planner restarted before its first checkpoint",
                )?
            } else {
                if robot.has_history() {
                    // The robot did something the core has not heard of (a scan
                    // before the first grant): the new run's commands are
                    // answered from the log, not carried out again.
                    if let Err(lost) = robot.rewind_to(task.start, task.heading, 0) {
                        return Err(
                            Fatal(format!("robot state lost (planner restarted): {lost}")).into(),
                        );
                    }
                }
                experiment::wave::attach(Controller::new(task, config), task)?
            }
        }
    };
    peers.borrow_mut().arm();
    // A map-store the launcher restarted before this point was not seen restart,
    // and waits for a replay: it missed nothing (the run starts now, or a rewind
    // above publishes everything after its target again).
    if opts.use_store {
        sink.replay_nothing();
    }
    status(
        &st,
        ServiceState::Running,
        &format!("from tick {core_next}"),
    );
    const MAX_REWINDS: u64 = 50;
    let mut snapshots_requested = false;
    let mut held = std::collections::VecDeque::new();
    let overlap = opts.overlap_checkpoints && nav::CoreIo::lockstep(&core);
    let loop_t0 = Instant::now();
    let startup_s = (loop_t0 - t0).as_secs_f64();
    let mut loop_s = None;
    loop {
        // Restarts noticed anywhere (status): rewind, except for robot-sim (the robot
        // client resets it) and the map-store (given what it missed, below).
        sink.pump();
        robot.forget_before(sink.rewind_target_scans());
        core.forget_spikes_before(sink.rewind_target_tick());
        if sink.replay_due && opts.use_store {
            // The restarted store's subscribers are open once it is ready; spikes the
            // core published before are in the log or still queued here. Until then
            // the run goes on (the log grows).
            let ready = peers.borrow().store_ready();
            if let Some(pid) = ready {
                let n = match core.replay(&sink.replay) {
                    Ok(n) => n,
                    Err(_) if peers.borrow().pending() => continue,
                    Err(e) => return Err(anyhow::anyhow!(e).context("replay to the map-store")),
                };
                peers.borrow_mut().store_restart = None;
                sink.replayed();
                // The final snapshot may have gone by while it was down.
                snapshots_requested = false;
                let msg = format!(
                    "map-store restarted (pid {pid}): sent it the {n} spike batches since tick {} on map/replay; no rewind",
                    sink.rewind_target_tick()
                );
                tracing::warn!("{msg}");
                recovery.store_replays += 1;
                recovery.log.push(msg);
            }
        }
        let pending = peers.borrow().pending();
        if pending {
            if recovery.rewinds >= MAX_REWINDS {
                return Err(Fatal(format!("{MAX_REWINDS} rewinds: giving up")).into());
            }
            peers
                .borrow_mut()
                .wait_restarted_ready(opts.startup_timeout)?;
            let restarts = peers.borrow_mut().take_restarts();
            if let Some((n, pid)) = restarts
                .iter()
                .find(|(n, _)| !opts.realtime && crate::peers::NO_JOURNAL.contains(&n.as_str()))
            {
                return Err(Fatal(format!(
                    "{n} restarted (pid {pid}): the SpiNNaker board's network, weights and clock \
                     are not journaled, so a lockstep run cannot go back to a checkpoint: start it again"
                ))
                .into());
            }
            let who: Vec<String> = restarts
                .into_iter()
                .map(|(n, pid)| format!("{n} (pid {pid})"))
                .collect();
            let why = if who.is_empty() {
                "map-store restarted".to_string()
            } else {
                format!("restarted: {}", who.join(", "))
            };
            let target = sink.rewind_target();
            if opts.realtime {
                tracing::warn!(
                    "real-time run: the rewind is not bit-exact (the clock keeps running)"
                );
            }
            // Not published, so not a rewind target; the core's answers are stale.
            held.clear();
            ctl = rewind(&cx, target.as_ref(), &mut core, &mut robot, &mut sink, &why)?;
            recovery.rewinds += 1;
            recovery.log.push(format!(
                "{why}: rewound to iteration {}",
                target.as_ref().map(|c| c.cp.iteration).unwrap_or(0)
            ));
            snapshots_requested = false;
            continue;
        }
        if !ctl.done() {
            let it = ctl.checkpoint().iteration;
            if stop.load(Ordering::Relaxed) || opts.stop_after.is_some_and(|n| it >= n) {
                if let Err(e) = release(&mut held, true, &mut core, &mut robot, &mut sink) {
                    if peers.borrow().pending() {
                        continue;
                    }
                    return Err(anyhow::anyhow!(e).context("checkpoint"));
                }
                status(
                    &st,
                    ServiceState::Stopping,
                    "interrupted; the last checkpoint is committed",
                );
                // Let the map-store commit the last checkpoint, so a restart resumes from it.
                if opts.use_store {
                    if let Err(e) =
                        sink.wait_settled(false, opts.final_timeout.min(Duration::from_secs(5)))
                    {
                        tracing::warn!("{e:#}");
                    }
                }
                return Err(Interrupted { iteration: it }.into());
            }
            let mut r = ctl.step_deferred(&mut core, &mut robot, &mut sink);
            // With a grant sent ahead below, the checkpoints held so far go out after
            // it: the core simulates while this process serializes them. The last
            // step's checkpoint goes out before the final grants, which the
            // map-store finishes the run on.
            let ahead = overlap && !ctl.done();
            if r.is_ok() && !ahead {
                r = release(&mut held, ctl.done(), &mut core, &mut robot, &mut sink);
            }
            if let Err(e) = r {
                if peers.borrow().pending() {
                    tracing::warn!(error = %e, "step abandoned for a rewind");
                    continue;
                }
                status(&st, ServiceState::Failed, &e.to_string());
                return Err(anyhow::anyhow!(e));
            }
            let cp = ctl.checkpoint().clone();
            // The core makes this point durable before the checkpoint is published, so
            // any committed checkpoint has a core state to rewind to.
            let mut flags = if opts.checkpoints {
                protocol::grant_flags::CHECKPOINT
            } else {
                0
            };
            if opts.snapshot_every > 0
                && cp.iteration > 0
                && cp.iteration % opts.snapshot_every == 0
                && !ctl.done()
            {
                flags |= protocol::grant_flags::SNAPSHOT;
            }
            // One grant for the step's last ticks (lockstep leaves them to this one)
            // and the checkpoint; with nothing left to simulate it is answered at once.
            // Sent ahead, it overlaps the next step's robot requests; the last one is
            // waited for (the map-store finishes on the final checkpoint).
            if ahead && (flags != 0 || ctl.ungranted().is_some()) {
                let r = core
                    .send_grant(cp.tick.saturating_sub(1), flags)
                    .and_then(|seq| {
                        ctl.granted();
                        held.push_back(Held {
                            seq,
                            last_update: sink.last_update(),
                            moves: robot.moves_sent(),
                            cp,
                        });
                        release(&mut held, false, &mut core, &mut robot, &mut sink)?;
                        // Every step starts with a scan; the simulator makes the move and
                        // answers it while the core simulates.
                        robot.prefetch_scan()
                    });
                if let Err(e) = r {
                    if peers.borrow().pending() {
                        continue;
                    }
                    return Err(anyhow::anyhow!(e).context("checkpoint"));
                }
                continue;
            }
            // Checkpoints go out in order.
            if let Err(e) = release(&mut held, true, &mut core, &mut robot, &mut sink) {
                if peers.borrow().pending() {
                    continue;
                }
                return Err(anyhow::anyhow!(e).context("checkpoint"));
            }
            if flags != 0 || ctl.ungranted().is_some() {
                let r = core.grant(cp.tick.saturating_sub(1), flags, &mut |s| sink.spike(&s));
                if let Err(e) = r {
                    if peers.borrow().pending() {
                        continue;
                    }
                    return Err(anyhow::anyhow!(e).context("checkpoint"));
                }
                ctl.granted();
            }
            // The checkpoint has the robot where the last move took it: confirmed first.
            if let Err(e) = robot.settle() {
                if peers.borrow().pending() {
                    continue;
                }
                status(&st, ServiceState::Failed, &e.to_string());
                return Err(anyhow::anyhow!(e));
            }
            sink.publish_checkpoint(&cp);
            continue;
        }
        // The end: a final durable point and weight snapshot; the core stays up until
        // the map-store wrote the outputs (a store restart may need the snapshot again).
        loop_s.get_or_insert_with(|| loop_t0.elapsed().as_secs_f64());
        let last = ctl.checkpoint().tick.saturating_sub(1);
        if !snapshots_requested {
            let flags = protocol::grant_flags::SNAPSHOT | protocol::grant_flags::CHECKPOINT;
            if let Err(e) = core.grant(last, flags, &mut |_| {}) {
                if peers.borrow().pending() {
                    continue;
                }
                return Err(anyhow::anyhow!(e).context("final snapshot"));
            }
            snapshots_requested = true;
        }
        if opts.use_store {
            match sink.wait_settled(true, opts.final_timeout) {
                Ok(()) => {}
                Err(e) if e.downcast_ref::<RestartNoticed>().is_some() => continue,
                Err(e) => {
                    if let Some(f) = &sink.store_failed {
                        return Err(Fatal(format!("map-store failed: {f}")).into());
                    }
                    return Err(e);
                }
            }
        }
        if let Err(e) = core.finish(last) {
            if peers.borrow().pending() {
                // The outputs are written; a core restart now changes nothing.
                tracing::warn!(error = %e, "core restarted after the outputs were written");
            } else {
                return Err(anyhow::anyhow!(e).context("final grant"));
            }
        }
        break;
    }
    recovery.robot_resets = robot.robot_recoveries.len() as u64;
    recovery.log.append(&mut robot.robot_recoveries);
    let mut summary = ctl.summary();
    summary.wall_s = t0.elapsed().as_secs_f64();
    let loop_s = loop_s.unwrap_or_default();
    let phases = Phases {
        startup_s,
        loop_s,
        finish_s: summary.wall_s - startup_s - loop_s,
        in_grants_s: core.in_grants.as_secs_f64(),
        in_robot_s: robot.in_requests.as_secs_f64(),
        bus_waits: bus::wait_stats(),
    };
    let out = Outcome {
        summary,
        resumed_from,
        grants: core.grants,
        spike_batches: core.batches,
        map_updates: sink.next_update - first_update,
        map_resends: sink.resent,
        robot_requests: robot.requests(),
        robot_resends: robot.resends(),
        map_store: sink.store_done.clone(),
        recovery,
        phases,
    };
    let detail = format!(
        "{} after {} iterations, {} ticks, path {:?}",
        if out.summary.goal_reached {
            "goal reached"
        } else {
            "goal unachievable"
        },
        out.summary.iterations,
        out.summary.ticks,
        out.summary.path
    );
    status(&st, ServiceState::Done, &detail);
    Ok(out)
}
