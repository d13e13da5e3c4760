//! robot-emu: plays the original robot's firmware on UDP (docs/protocols.md#robot-udp-protocol) in a grid world,
//! so robot-link (or the original host script) can be tested without the robot.
use anyhow::Context;
use clap::Parser;
use robot::emu::{EmuConfig, Emulator, Fault, ReplyTo, UdpEmulator};
use runtime::service::{CommonArgs, Service};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use vocab::World;

/// Emulate the robot: one-byte commands on --listen (1 up, 2 left, 3 down, 4 right,
/// 5 scan); after a scan three one-byte readings (right, front, left; 5 free,
/// 6 obstacle, the arena wall counts as obstacle) to --reply-to; nothing after a move.
#[derive(Parser, Debug)]
#[command(name = "robot-emu", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Do not open the bus (no Status, no heartbeats): for scripts that run the
    /// emulator alone. Under `hipponav launch` the launcher waits for its Status.
    #[arg(long)]
    no_bus: bool,
    /// World file (TOML: name, heading, grid of . # S G). The robot starts on S
    /// facing `heading`; the firmware itself always believes it faces down.
    #[arg(long)]
    world: PathBuf,
    /// Address the robot listens on (the real robot: 192.168.4.1:8888).
    #[arg(long, default_value = "127.0.0.1:8888")]
    listen: SocketAddr,
    /// Where readings go: IP:PORT (the real robot: the host at port 8889), or
    /// `sender` to answer the scan's source address.
    #[arg(long, default_value = "127.0.0.1:8889")]
    reply_to: ReplyTo,
    /// How long a move keeps the robot busy (the real one needs up to 3200 ms).
    #[arg(long, default_value_t = 0)]
    move_delay_ms: u64,
    /// Model the firmware's non-wrapping turn logic (docs/protocols.md#robot-udp-protocol).
    #[arg(long)]
    quirks: bool,
    /// Inject a fault (repeatable): drop:SCAN[:REPLY], garbage:SCAN[:REPLY[:BYTES]],
    /// late:SCAN:MS, silent:COMMAND:COUNT, restart:COMMAND[:BOOT]. SCAN/COMMAND
    /// count from 1, REPLY 0 right / 1 front / 2 left, BYTES like 0x07,1.
    #[arg(long = "fault")]
    faults: Vec<Fault>,
}

const SERVICE: &str = "robot-emu";

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main(SERVICE, a.common.clone(), |svc| run(a, svc))
}

fn run(args: Args, svc: &mut Service) -> anyhow::Result<i32> {
    // The emulator speaks UDP, not the bus; it opens a bus node only to announce
    // Status like every process the launcher starts (and for its watchdog).
    if !args.no_bus {
        svc.bus()?;
    }
    let world = World::load(&args.world).map_err(runtime::exit::permanent)?;
    let cfg = EmuConfig {
        move_delay: Duration::from_millis(args.move_delay_ms),
        quirks: args.quirks,
        faults: args.faults,
    };
    let emu = Emulator::new(world, cfg);
    let server = UdpEmulator::bind(args.listen, args.reply_to, emu)
        .with_context(|| format!("robot-emu: cannot listen on {}", args.listen))?;
    let addr = server.local_addr()?;
    tracing::info!(%addr, reply_to = ?args.reply_to, world = %args.world.display(), "robot-emu listening");
    // One machine-readable line on stdout for scripts that bind port 0.
    println!("listening {addr}");
    svc.ready(&format!("listening {addr}"));
    server.run(&svc.stop()).context("robot-emu: socket error")?;
    tracing::info!(stats = ?server.stats(), "{}", robot::emu::STOPPED);
    Ok(runtime::exit::OK)
}
