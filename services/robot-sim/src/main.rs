//! robot-sim: a simulated grid robot on the same topics as robot-link
//! (`robot/cmd` → `robot/reply`, `robot/pose`, `status`). The logic lives in
//! `robot::service` / `robot::sim` (tested in-process); this is wiring.
use clap::Parser;
use robot::service::{clock_seq, serve, Core, ServeOptions, SimBackend};
use robot::sim::{SimConfig, SimRobot};
use runtime::service::{CommonArgs, Service};
use std::path::PathBuf;
use std::time::Duration;
use vocab::World;

/// Simulated robot: starts on the world's S facing its heading; scans answer
/// right/front/left (free, obstacle, or wall outside the grid); moves into an
/// obstacle or the wall are refused with an error reply. Instant by default
/// (lockstep); give delays for real-time runs. Idempotent by command seq.
#[derive(Parser, Debug)]
#[command(name = "robot-sim", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// World file (TOML: name, heading, grid of . # S G).
    #[arg(long)]
    world: PathBuf,
    /// Real-time mode: time a move takes.
    #[arg(long, default_value_t = 0)]
    move_delay_ms: u64,
    /// Real-time mode: time a scan takes.
    #[arg(long, default_value_t = 0)]
    scan_delay_ms: u64,
    /// Heartbeat period.
    #[arg(long, default_value_t = 1000)]
    heartbeat_ms: u64,
}

const SERVICE: &str = "robot-sim";

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main(SERVICE, a.common.clone(), |svc| run(a, svc))
}

fn run(a: Args, svc: &mut Service) -> anyhow::Result<i32> {
    let world = World::load(&a.world).map_err(runtime::exit::permanent)?;
    let detail = format!(
        "world {} ({}×{}) from {}",
        world.name,
        world.width,
        world.height,
        a.world.display()
    );
    let cfg = SimConfig {
        move_delay: Duration::from_millis(a.move_delay_ms),
        scan_delay: Duration::from_millis(a.scan_delay_ms),
    };
    let bus = svc.bus()?;
    let robot = SimRobot::new(world, cfg);
    // Restarted within a run: the planner says where the robot is (a Reset), and
    // the poses are numbered past the old process's.
    let mut core = match runtime::service::Start::of_env() {
        runtime::service::Start::Restart(_) => {
            Core::new(SimBackend::restarted(robot)).poses_after(clock_seq())
        }
        _ => Core::new(SimBackend::new(robot)),
    };
    let opts = ServeOptions {
        service: SERVICE.into(),
        detail,
        heartbeat: Duration::from_millis(a.heartbeat_ms),
    };
    // `serve` announces Status `ready` once its topics are open.
    serve(&bus, &mut core, &opts, &svc.stop())?;
    Ok(runtime::exit::OK)
}
