//! The planner process logic: handshake, resume, the controller loop, the final
//! snapshot, waiting for the map-store's outputs.
use crate::coreio::BusCore;
use crate::mapsink::MapSink;
use crate::robotio::BusRobot;
use anyhow::Context;
use bus::Bus;
use nav::{Controller, Task};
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
        write!(
            f,
            "interrupted after iteration {}; rerun with the same --store to resume",
            self.iteration
        )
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
        }
    }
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
    /// Turns sent before scans (simulator sensing; see `BusRobot::realign`).
    pub robot_realigns: u64,
    /// What the map-store reported when it finished.
    pub map_store: Option<String>,
}

/// Robot services answer a repeated seq from a cache, so a restarted planner must not
/// reuse the seqs of its previous life: start from the wall clock in µs (a run sends
/// far fewer commands than µs pass before a restart).
pub fn fresh_robot_seq() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(1)
        .max(1)
}

fn status(p: &bus::Publisher<Status>, s: ServiceState, detail: &str) {
    let _ = p.send(&Status::new(SERVICE, s, detail));
}

/// The checkpoint to resume from, if the store holds one for this task.
fn find_checkpoint(
    opts: &Options,
    task: &Task,
) -> anyhow::Result<(Option<nav::Checkpoint>, u64, u64)> {
    let Some(path) = &opts.store else {
        return Ok((None, 1, 1));
    };
    let Some(store) = store::Store::open_read_only(path)? else {
        return Ok((None, 1, 1));
    };
    let next_update = store.max_update_seq()? + 1;
    let next_cp = store.max_checkpoint_seq()? + 1;
    let Some(row) = store.latest_checkpoint()? else {
        return Ok((None, next_update, next_cp));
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
    Ok((Some(cp), next_update.max(row.last_update + 1), next_cp))
}

pub fn run(bus: &Bus, task: Task, opts: &Options, stop: &AtomicBool) -> anyhow::Result<Outcome> {
    let t0 = Instant::now();
    let st = bus.publisher(topics::STATUS)?;
    status(&st, ServiceState::Starting, "opening topics");
    let (resume, first_update, first_cp) = find_checkpoint(opts, &task)?;
    let mut core = BusCore::open(bus, opts.core_timeout)?;
    let mut robot = BusRobot::open(
        bus,
        opts.robot_timeout,
        opts.robot_retries,
        opts.robot_first_seq,
    )?;
    let mut sink = MapSink::open(bus, first_update, first_cp, opts.resend_every)?;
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

    let core_next = core.next_tick()?;
    let resumed_from = resume.as_ref().map(|c| c.iteration);
    robot.realign = opts.config.sensing == nav::Sensing::World;
    let mut ctl = match resume {
        Some(mut cp) => {
            robot.body = crate::robotio::Body {
                cell: (cp.c.0 as i32, cp.c.1 as i32),
                heading: cp.d,
                synced: false,
            };
            tracing::info!(
                iteration = cp.iteration,
                tick = cp.tick,
                core_next,
                "resuming from checkpoint"
            );
            // The core may be ahead (it ran part of the interrupted iteration): continue
            // from its clock. Same final map, not a bit-identical run.
            cp.tick = cp.tick.max(core_next);
            Controller::resume(opts.config.clone(), cp)
        }
        None => {
            let mut config = opts.config.clone();
            if opts.realtime {
                // Leave the core a few ms to receive the first injections in time.
                config.timing.start_tick = config.timing.start_tick.max(core_next + 5);
            }
            let start = config.timing.start_tick;
            if core_next > start.max(1) {
                anyhow::bail!(
                    "spiking-core is at tick {core_next} but there is no checkpoint to resume from \
                     (--store); restart the core for a fresh run"
                );
            }
            robot.body = crate::robotio::Body {
                cell: (task.start.0 as i32, task.start.1 as i32),
                heading: task.heading,
                synced: true,
            };
            Controller::new(task, config)
        }
    };
    status(
        &st,
        ServiceState::Running,
        &format!("from tick {core_next}"),
    );
    while !ctl.done() {
        let it = ctl.checkpoint().iteration;
        if stop.load(Ordering::Relaxed) || opts.stop_after.is_some_and(|n| it >= n) {
            status(
                &st,
                ServiceState::Stopping,
                "interrupted; resume from the last checkpoint",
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
        ctl.step(&mut core, &mut robot, &mut sink).map_err(|e| {
            status(&st, ServiceState::Failed, &e.to_string());
            anyhow::anyhow!(e)
        })?;
        sink.publish_checkpoint(ctl.checkpoint());
        let cp = ctl.checkpoint();
        if opts.snapshot_every > 0
            && cp.iteration > 0
            && cp.iteration % opts.snapshot_every == 0
            && !ctl.done()
        {
            // A grant for a past tick: answered at once, nothing simulated.
            core.grant(
                cp.tick.saturating_sub(1),
                protocol::grant_flags::SNAPSHOT,
                &mut |_| {},
            )
            .map_err(|e| anyhow::anyhow!(e))
            .context("periodic weight snapshot")?;
        }
    }
    let mut summary = ctl.summary();
    let last = ctl.checkpoint().tick.saturating_sub(1);
    core.finish(last)
        .map_err(|e| anyhow::anyhow!(e))
        .context("final snapshot")?;
    if opts.use_store {
        sink.wait_settled(true, opts.final_timeout)?;
    }
    summary.wall_s = t0.elapsed().as_secs_f64();
    let out = Outcome {
        summary,
        resumed_from,
        grants: core.grants,
        spike_batches: core.batches,
        map_updates: sink.next_update - first_update,
        map_resends: sink.resent,
        robot_requests: robot.requests,
        robot_resends: robot.resends,
        robot_realigns: robot.realigns,
        map_store: sink.store_done.clone(),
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
