//! Command-line front of the board side (`spinnaker-link board-emu`): hipponav's
//! network on an emulated SpiNNaker board.
use crate::{BoardConfig, BoardStats, BrainNetwork, EchoNetwork, Pacing};
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// How a SpiNNaker board's time advances: the `--clock` of the board side and of
/// spinnaker-link (which must agree).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BoardClock {
    /// Real time, as a real board: one tick per --tick-us of wall clock (the link
    /// answers Reached(T) once board time ≥ T + slack).
    Realtime,
    /// Advance only when the host grants time: deterministic lockstep (the
    /// emulated board only).
    Granted,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NetArg {
    /// The memory + PPC network (brain crate).
    Brain,
    /// Test network: OL repeats each injected IL neuron 3 ticks later.
    Echo,
}

/// Play a SpiNNaker board + sPyNNaker tool chain: write the database, notify the
/// host, answer SCP IP-tag requests, take EIEIO injections, send EIEIO live output.
#[derive(clap::Args, Debug, Clone)]
pub struct BoardArgs {
    /// Grid width (cells).
    #[arg(long, default_value_t = 4)]
    pub width: u32,
    /// Grid height (cells).
    #[arg(long, default_value_t = 4)]
    pub height: u32,
    /// Take the grid size from this world file (what the host navigates), instead
    /// of --width/--height.
    #[arg(long, conflicts_with_all = ["width", "height"])]
    pub world: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "gate")]
    pub decoder: brain::Decoder,
    #[arg(long, value_enum, default_value_t = NetArg::Brain)]
    pub network: NetArg,
    /// Address of the emulated Ethernet chip (any 127.x.y.z works locally).
    #[arg(long, default_value = "127.0.0.1")]
    pub board_ip: Ipv4Addr,
    /// SCAMP UDP port (sPyNNaker hosts always use 17893).
    #[arg(long, default_value_t = eieio::SCAMP_PORT)]
    pub scamp_port: u16,
    /// Where the host listens for the database notification.
    #[arg(long, default_value = "127.0.0.1:19999")]
    pub notify: SocketAddr,
    /// Database file to write (default: a fresh temporary directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Run time in ms (ticks); 0 = until SIGINT/SIGTERM.
    #[arg(long, default_value_t = 0)]
    pub runtime_ms: u64,
    /// How the board's time advances; the same flag name as the services' --clock
    /// (`--pacing` is the old spelling).
    #[arg(
        long = "clock",
        alias = "pacing",
        value_enum,
        default_value = "realtime"
    )]
    pub pacing: BoardClock,
    /// Real-time pacing: wall-clock length of one tick in µs.
    #[arg(long, default_value_t = 1000)]
    pub tick_us: u64,
    /// Routing key of IL neuron 0 (the original's SpikeInjector virtual key).
    #[arg(long, default_value = "0x70000", value_parser = parse_u32)]
    pub inject_key: u32,
    /// Seconds to wait for the host's database confirmation.
    #[arg(long, default_value_t = 60)]
    pub confirm_timeout_s: u64,
}

fn parse_u32(s: &str) -> Result<u32, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u32::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("{s:?}: not a 32-bit number ({e})"))
}

#[derive(Debug, thiserror::Error)]
pub enum BoardCliError {
    #[error(transparent)]
    Board(#[from] crate::BoardError),
    #[error("building the network: {0}")]
    Build(String),
    #[error("temporary directory: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    World(#[from] vocab::WorldError),
}

/// Run the board side until its run time ends or `stop` is set; `on_started` is
/// called once the host confirmed the database (the board runs).
pub fn run(
    args: &BoardArgs,
    stop: &AtomicBool,
    on_started: &mut dyn FnMut(),
) -> Result<BoardStats, BoardCliError> {
    let (width, height) = match &args.world {
        Some(p) => {
            let w = vocab::World::load(p)?;
            (w.width, w.height)
        }
        None => (args.width, args.height),
    };
    let (tmp, db) = match &args.db {
        Some(p) => (None, p.clone()),
        None => {
            let d = std::env::temp_dir().join(format!("hipponav-board-{}", std::process::id()));
            std::fs::create_dir_all(&d)?;
            let p = d.join("input_output_database.sqlite3");
            (Some(d), p)
        }
    };
    let mut cfg = BoardConfig::new(args.board_ip, args.notify, db);
    cfg.scamp_port = args.scamp_port;
    cfg.runtime_ticks = (args.runtime_ms > 0).then_some(args.runtime_ms);
    cfg.pacing = match args.pacing {
        BoardClock::Realtime => Pacing::RealTime {
            tick: Duration::from_micros(args.tick_us.max(1)),
        },
        BoardClock::Granted => Pacing::Granted,
    };
    cfg.inject_base_key = args.inject_key;
    cfg.confirm_timeout = Duration::from_secs(args.confirm_timeout_s);
    tracing::info!(board = %args.board_ip, notify = %args.notify, db = %cfg.db_path.display(), "board side starting");
    let stats = match args.network {
        NetArg::Echo => crate::run_with(
            &mut EchoNetwork::new(width * height + 9, 3),
            &cfg,
            stop,
            on_started,
        )?,
        NetArg::Brain => {
            let b = brain::Brain::new(&brain::BrainConfig {
                width,
                height,
                decoder: args.decoder,
            })
            .map_err(|e| BoardCliError::Build(e.to_string()))?;
            crate::run_with(&mut BrainNetwork { brain: b }, &cfg, stop, on_started)?
        }
    };
    if let Some(d) = tmp {
        let _ = std::fs::remove_dir_all(d);
    }
    Ok(stats)
}
