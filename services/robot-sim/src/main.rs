//! robot-sim: a simulated grid robot on the same topics as robot-link
//! (`robot/cmd` → `robot/reply`, `robot/pose`, `status`). The logic lives in
//! `robot::service` / `robot::sim` (tested in-process); this is wiring.
use clap::Parser;
use robot::service::{serve, Core, ServeOptions, SimBackend};
use robot::sim::{SimConfig, SimRobot};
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
    /// Robot id: topics are hipponav/<ID>/...
    #[arg(long, default_value = "r1", env = "HIPPONAV_ROBOT")]
    robot: String,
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

fn main() -> anyhow::Result<()> {
    runtime::logging::init("robot-sim");
    let a = runtime::exit::parse_args::<Args>();
    protocol::validate_robot_id(&a.robot).map_err(anyhow::Error::msg)?;
    let world = World::load(&a.world).map_err(runtime::exit::permanent)?;
    // SIGINT/SIGTERM stop cleanly; a second one kills (runtime::shutdown).
    let stop = runtime::shutdown::flag();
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
    let bus = bus::Bus::iceoryx2(&a.robot, "robot-sim")?;
    bus::heartbeat::spawn(&a.robot, "robot-sim", bus::heartbeat::PERIOD);
    let mut core = Core::new(SimBackend(SimRobot::new(world, cfg)));
    let opts = ServeOptions {
        service: "robot-sim".into(),
        detail,
        heartbeat: Duration::from_millis(a.heartbeat_ms),
    };
    serve(&bus, &mut core, &opts, &stop)?;
    Ok(())
}
