//! global-planner binary: CLI → [`global_planner::planner::run`]; prints the run
//! summary (JSON) on stdout.
use clap::{Parser, ValueEnum};
use global_planner::planner::{self, Options};
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum SensingArg {
    /// Simulator rules (docs/controller.md#navigation-controller step 1).
    World,
    /// Physical-robot host rules (right/front/left replies, known obstacles).
    Scan,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
enum ClockArg {
    Lockstep,
    Realtime,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum QuirksArg {
    Paper,
    Corrected,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum TimingArg {
    /// Scans and moves take no ticks.
    Simulator,
    /// The physical robot's host waits.
    Physical,
}

/// The global planner: the docs/controller.md#navigation-controller navigation controller over the bus.
#[derive(Parser, Debug)]
#[command(name = "global-planner", version)]
struct Args {
    /// Robot id (topic namespace hipponav/<robot>/...).
    #[arg(long, default_value = "r1", env = "HIPPONAV_ROBOT")]
    robot: String,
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
    clock: ClockArg,
    /// Sensing rules of the controller.
    #[arg(long, value_enum, default_value = "world")]
    sensing: SensingArg,
    /// Paper-compatible quirks of the original host, or the corrected behaviour.
    #[arg(long, value_enum, default_value = "paper")]
    quirks: QuirksArg,
    /// Host waits for scans and moves, in ticks.
    #[arg(long, value_enum, default_value = "simulator")]
    timing: TimingArg,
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
    #[arg(long, default_value_t = 20)]
    lead_ticks: u64,
    /// Also write the summary JSON to this file.
    #[arg(long)]
    summary: Option<PathBuf>,
}

fn main() {
    runtime::logging::init(planner::SERVICE);
    match real_main() {
        Ok(()) => {}
        Err(e) if e.downcast_ref::<planner::Interrupted>().is_some() => {
            tracing::warn!("{e}");
            eprintln!("global-planner: {e}");
            std::process::exit(3);
        }
        Err(e) if e.downcast_ref::<planner::Fatal>().is_some() => {
            runtime::fail_fatal(planner::SERVICE, &e)
        }
        Err(e) => runtime::fail(planner::SERVICE, &e),
    }
}

fn real_main() -> anyhow::Result<()> {
    let a = Args::parse();
    let stop = runtime::shutdown::flag();
    let world = nav::World::load(&a.world)?;
    let task = nav::Task::from_world(&world);
    let config = nav::Config {
        sensing: match a.sensing {
            SensingArg::World => nav::Sensing::World,
            SensingArg::Scan => nav::Sensing::Scan,
        },
        quirks: match a.quirks {
            QuirksArg::Paper => nav::Quirks::Paper,
            QuirksArg::Corrected => nav::Quirks::Corrected,
        },
        timing: match a.timing {
            TimingArg::Simulator => nav::Timing::simulator(),
            TimingArg::Physical => nav::Timing::physical(),
        },
        max_iterations: a.max_iterations,
        ..nav::Config::default()
    };
    let opts = Options {
        config,
        store: a.store.clone(),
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
        realtime: a.clock == ClockArg::Realtime,
        lead: a.lead_ticks,
    };
    let bus = bus::Bus::iceoryx2(&a.robot, planner::SERVICE)?;
    bus::heartbeat::spawn(&a.robot, planner::SERVICE, bus::heartbeat::PERIOD);
    println!("READY");
    std::io::stdout().flush()?;
    let out = planner::run(&bus, task, &opts, &stop)?;
    let js = serde_json::to_string_pretty(&out)?;
    println!("{js}");
    if let Some(f) = &a.summary {
        std::fs::write(f, js + "\n").map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?;
    }
    tracing::info!(
        goal_reached = out.summary.goal_reached,
        iterations = out.summary.iterations,
        ticks = out.summary.ticks,
        wall_s = out.summary.wall_s,
        "run finished"
    );
    Ok(())
}
