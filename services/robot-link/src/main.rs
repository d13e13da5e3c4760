//! robot-link: drives the physical robot over its UDP protocol (docs/protocols.md#robot-udp-protocol) for the
//! bus topics `robot/cmd` → `robot/reply`, `robot/pose`, `robot/health`, `status`.
//! The logic lives in `robot::service` (tested in-process); this is wiring.
use anyhow::Context;
use clap::Parser;
use robot::journal::Journal;
use robot::link::{LinkConfig, RobotLink};
use robot::service::{clock_seq, serve, Core, LinkBackend, ServeOptions};
use runtime::service::{CommonArgs, Service};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use vocab::{Cell, Heading, World};

/// Physical robot link: moves are sent once and "done" after --move-time-ms (the
/// robot never answers them); scans are re-sent after --scan-timeout-ms, up to
/// --scan-attempts in all. A command whose seq was already executed gets the same
/// reply again without touching the robot. A scan that fails completely latches
/// the link into an error state (the pose can no longer be trusted) until a Reset
/// command gives the robot's pose.
#[derive(Parser, Debug)]
#[command(name = "robot-link", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// The robot's command address.
    #[arg(long, default_value = "192.168.4.1:8888")]
    robot_addr: SocketAddr,
    /// Local address for sending commands and receiving readings (the robot sends
    /// them to the host's port 8889).
    #[arg(long, default_value = "0.0.0.0:8889")]
    bind: SocketAddr,
    /// World file giving the start cell and heading of the pose bookkeeping.
    #[arg(long)]
    world: Option<PathBuf>,
    /// Start cell X,Y (overrides the world file's S).
    #[arg(long, value_parser = parse_cell)]
    start: Option<Cell>,
    /// Start heading: up, left, down, right (overrides the world file's).
    #[arg(long)]
    heading: Option<Heading>,
    /// Time a move takes; "move done" is published after it.
    #[arg(long, default_value_t = 3200)]
    move_time_ms: u64,
    /// Per scan attempt: how long to wait for the three readings.
    #[arg(long, default_value_t = 1000)]
    scan_timeout_ms: u64,
    /// Scan attempts in total (1 = never re-send).
    #[arg(long, default_value_t = 3)]
    scan_attempts: u32,
    /// Quiet time that ends a failed scan attempt (late replies are discarded).
    #[arg(long, default_value_t = 200)]
    settle_ms: u64,
    /// Accept readings from any IP, not only the robot's.
    #[arg(long)]
    any_source: bool,
    /// Health / heartbeat period.
    #[arg(long, default_value_t = 1000)]
    heartbeat_ms: u64,
    /// Before serving, send one scan and require an answer within this many ms;
    /// a robot that does not answer is a permanent failure (exit 78), reported
    /// once instead of a run that waits for it. 0: no check.
    #[arg(long, default_value_t = 0, value_name = "MS")]
    probe_ms: u64,
    /// Journal of every command and reply (docs/protocols.md "robot-link journal").
    /// A link restarted within a run reads it back: it answers what it already
    /// did from it, knows the pose without a Reset, and finishes a move it had
    /// put on the wire instead of leaving the planner unsure whether the robot
    /// made it. Replaced when the run starts. `none`: no journal.
    #[arg(long, value_name = "FILE")]
    journal: Option<PathBuf>,
    /// fsync the journal at every record (survives power loss, not only crashes).
    #[arg(long, requires = "journal")]
    journal_sync: bool,
}

fn parse_cell(s: &str) -> Result<Cell, String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}`: expected X,Y"))?;
    let n = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("`{s}`: `{t}` is not a cell coordinate (0, 1, 2, ...)"))
    };
    Ok((n(x)?, n(y)?))
}

const SERVICE: &str = "robot-link";

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main(SERVICE, a.common.clone(), |svc| run(a, svc))
}

fn run(a: Args, svc: &mut Service) -> anyhow::Result<i32> {
    let world = a
        .world
        .as_deref()
        .map(World::load)
        .transpose()
        .map_err(runtime::exit::permanent)?;
    let start = a
        .start
        .or(world.as_ref().map(|w| w.start))
        .context("robot-link: give --world FILE or --start X,Y")?;
    let heading = a
        .heading
        .or(world.as_ref().map(|w| w.heading))
        .unwrap_or(Heading::Down);
    let cfg = LinkConfig {
        robot: a.robot_addr,
        bind: a.bind,
        move_time: Duration::from_millis(a.move_time_ms),
        scan_timeout: Duration::from_millis(a.scan_timeout_ms),
        scan_attempts: a.scan_attempts,
        settle: Duration::from_millis(a.settle_ms),
        check_source: !a.any_source,
    };
    if a.probe_ms > 0 {
        let probe = LinkConfig {
            scan_timeout: Duration::from_millis(a.probe_ms),
            scan_attempts: 1,
            ..cfg.clone()
        };
        let mut link = RobotLink::open(probe)
            .with_context(|| format!("cannot bind {}", a.bind))
            .map_err(runtime::exit::permanent)?;
        if let Err(e) = link.scan() {
            return Err(runtime::exit::permanent(anyhow::anyhow!(
                "robot {} did not answer a scan within {} ms ({e}) — is it powered on, and is this host on its Wi-Fi?",
                a.robot_addr,
                a.probe_ms
            )));
        }
        tracing::info!(robot = %a.robot_addr, "robot answered the probe scan");
    }
    let link = RobotLink::open(cfg).with_context(|| format!("cannot bind {}", a.bind))?;
    let local = link.local_addr()?;
    let bus = svc.bus()?;
    let restart = matches!(
        runtime::service::Start::of_env(),
        runtime::service::Start::Restart(_)
    );
    // Restarted within a run: where the robot is comes from the journal or, without
    // one, from the planner's Reset.
    let backend = if restart {
        LinkBackend::restarted(link, start, heading)
    } else {
        LinkBackend::new(link, start, heading)
    };
    let mut core = match a.journal.as_ref().filter(|p| p.as_os_str() != "none") {
        Some(path) if restart && path.exists() => {
            let (journal, resumed) =
                Journal::open(path, start, heading).map_err(runtime::exit::permanent)?;
            tracing::info!(
                journal = %path.display(),
                commands = resumed.done.len(),
                open = ?resumed.open.map(|o| (o.cmd.seq, o.on_wire_ms.is_some())),
                torn_bytes = resumed.torn_bytes,
                "journal of the previous life read"
            );
            Core::resume(backend, journal.synced(a.journal_sync), resumed)
        }
        Some(path) => Core::new(backend).with_journal(
            Journal::create(path, start, heading)
                .map_err(runtime::exit::permanent)?
                .synced(a.journal_sync),
        ),
        None => Core::new(backend),
    };
    if restart {
        // Numbered past the old process's poses (the map-store drops repeated seqs).
        core = core.poses_after(clock_seq());
    }
    let opts = ServeOptions {
        service: SERVICE.into(),
        detail: format!(
            "robot {} via {local}, start {start:?} facing {heading:?}",
            a.robot_addr
        ),
        heartbeat: Duration::from_millis(a.heartbeat_ms),
    };
    // `serve` announces Status `ready` once its topics are open.
    serve(&bus, &mut core, &opts, &svc.stop())?;
    Ok(runtime::exit::OK)
}
