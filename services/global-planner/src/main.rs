//! global-planner binary: CLI → [`global_planner::planner::run`]; prints the run
//! summary (JSON) on stdout.
use clap::{Parser, ValueEnum};
use global_planner::planner::{self, Options};
use runtime::cli::{Clock, PlannerArg, QuirksArg, SensingArg, TimingArg};
use runtime::service::{CommonArgs, Service};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
enum OnOff {
    On,
    Off,
}

/// The global planner: the docs/controller.md#navigation-controller navigation controller over the bus.
#[derive(Parser, Debug)]
#[command(name = "global-planner", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// World file: the task (size, start, goal, heading); obstacles are not used.
    #[arg(long)]
    world: PathBuf,
    /// The map-store database (read-only): resume from its last checkpoint if any.
    #[arg(long)]
    store: Option<PathBuf>,
    /// Run without a map-store (no handshake, no waiting for acks / outputs).
    #[arg(long)]
    no_map_store: bool,
    /// The core's clock mode (realtime: start after the core's current tick).
    #[arg(long, value_enum, default_value = "lockstep", env = "HIPPONAV_CLOCK")]
    clock: Clock,
    /// Sensing rules of the controller.
    #[arg(long, value_enum, default_value = "world")]
    sensing: SensingArg,
    /// Paper-compatible quirks of the original host, or the corrected behaviour.
    #[arg(long, value_enum, default_value = "paper")]
    quirks: QuirksArg,
    /// Host waits for scans and moves, in ticks.
    #[arg(long, value_enum, default_value = "simulator")]
    timing: TimingArg,
    /// Which planner decides the moves: the paper's controller, or the spiking
    /// wavefront planner (its wave network runs in this process; docs/wavefront.md).
    #[arg(long, value_enum, default_value = "paper")]
    planner: PlannerArg,
    /// Iteration cap (default 16·W·H + 64).
    #[arg(long)]
    max_iterations: Option<u64>,
    /// How long to wait for core, robot and map-store at start-up.
    #[arg(long, default_value_t = 10_000)]
    startup_timeout_ms: u64,
    /// How long one grant may take.
    #[arg(long, default_value_t = 10_000)]
    core_timeout_ms: u64,
    /// Robot reply timeout per try.
    #[arg(long, default_value_t = 2_000)]
    robot_timeout_ms: u64,
    /// Robot command resends after a timeout.
    #[arg(long, default_value_t = 3)]
    robot_retries: u32,
    /// Resend unacknowledged map updates after this long.
    #[arg(long, default_value_t = 500)]
    resend_ms: u64,
    /// How long to wait at the end for the map-store's outputs.
    #[arg(long, default_value_t = 30_000)]
    final_timeout_ms: u64,
    /// Stop after this many iterations (exit code 3) with the checkpoint committed:
    /// rerun with the same --store to resume.
    #[arg(long)]
    stop_after_iterations: Option<u64>,
    /// Weight snapshot to the map-store every N iterations (0: only the final one).
    #[arg(long, default_value_t = 10)]
    snapshot_every: u64,
    /// Real time: schedule the first operation this many ticks after the core's clock
    /// (delivery jitter below it does not make injections late).
    #[arg(long, default_value_t = 50)]
    lead_ticks: u64,
    /// Durable core checkpoints at iteration boundaries; `off` only to measure their
    /// cost (a core restart can then only fail).
    #[arg(long, value_enum, default_value = "on")]
    checkpoints: OnOff,
    /// Lockstep: send each checkpoint grant without waiting for its answer, so the
    /// core simulates the step's last ticks while the next step talks to the robot
    /// (the checkpoint is published once answered). `off` only to measure it.
    #[arg(long, value_enum, default_value = "on")]
    overlap_checkpoints: OnOff,
    /// A physical robot (`--sensing scan`): keep what it does in this file, so a
    /// restarted planner knows the moves it made since the last checkpoint and
    /// does not ask for them again (docs/architecture.md "Durability and restarts").
    #[arg(long)]
    robot_log: Option<PathBuf>,
    /// fsync the robot log at every record (survives power loss, not only crashes).
    #[arg(long, requires = "robot_log")]
    robot_log_sync: bool,
    /// Also write the summary JSON to this file.
    #[arg(long)]
    summary: Option<PathBuf>,
}

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main(planner::SERVICE, a.common.clone(), |svc| {
        match run(a, svc) {
            // A result, not a failure: the launcher must not restart the planner for it.
            Ok(false) => Ok(runtime::exit::UNACHIEVABLE),
            Ok(true) => Ok(runtime::exit::OK),
            Err(e) if e.is::<planner::Interrupted>() => {
                tracing::warn!("{e}");
                eprintln!("global-planner: {e}");
                Ok(runtime::exit::STOPPED)
            }
            Err(e) if e.is::<planner::Fatal>() => Err(runtime::exit::fatal(e)),
            Err(e) => Err(e),
        }
    })
}

/// Ok(goal reached?).
fn run(a: Args, svc: &mut Service) -> anyhow::Result<bool> {
    let world = nav::World::load(&a.world).map_err(runtime::exit::permanent)?;
    let task = nav::Task::from_world(&world);
    let config = nav::Config {
        sensing: a.sensing.into(),
        quirks: a.quirks.into(),
        timing: a.timing.into(),
        max_iterations: a.max_iterations,
        planner: a.planner.into(),
        ..nav::Config::default()
    };
    let opts = Options {
        config,
        // A first start in a launch resumes nothing: a database left in the output
        // directory belongs to an earlier run (the map-store starting beside this
        // process resets it), so it must not be read even before that reset.
        store: if runtime::service::Start::of_env() == runtime::service::Start::First {
            None
        } else {
            a.store.clone()
        },
        use_store: !a.no_map_store,
        startup_timeout: Duration::from_millis(a.startup_timeout_ms),
        core_timeout: Duration::from_millis(a.core_timeout_ms),
        robot_timeout: Duration::from_millis(a.robot_timeout_ms),
        robot_retries: a.robot_retries,
        robot_first_seq: planner::fresh_robot_seq(),
        resend_every: Duration::from_millis(a.resend_ms),
        final_timeout: Duration::from_millis(a.final_timeout_ms),
        stop_after: a.stop_after_iterations,
        snapshot_every: a.snapshot_every,
        realtime: a.clock == Clock::Realtime,
        lead: a.lead_ticks,
        checkpoints: a.checkpoints == OnOff::On,
        overlap_checkpoints: a.overlap_checkpoints == OnOff::On,
        robot_log: a.robot_log.clone(),
        robot_log_sync: a.robot_log_sync,
        start: runtime::service::Start::of_env(),
    };
    let bus = svc.bus()?;
    svc.ready("planning");
    let out = planner::run(&bus, task, &opts, &svc.stop())?;
    let js = serde_json::to_string_pretty(&out)?;
    // The JSON goes to the --summary file when there is one, else to stdout.
    if let Some(f) = &a.summary {
        std::fs::write(f, js + "\n").map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?;
        println!("summary written to {}", f.display());
    } else {
        println!("{js}");
    }
    tracing::info!(
        goal_reached = out.summary.goal_reached,
        iterations = out.summary.iterations,
        ticks = out.summary.ticks,
        wall_s = out.summary.wall_s,
        "run finished"
    );
    Ok(out.summary.goal_reached)
}
