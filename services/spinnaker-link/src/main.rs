//! spinnaker-link: forwards hipponav's core topics to a SpiNNaker board running
//! the network under sPyNNaker (EIEIO live spikes + database notification), so it
//! can replace spiking-core in a launch manifest. `board-emu` plays the board.
use clap::{Args, Parser, Subcommand, ValueEnum};
use spinnaker_link::link::{Clock, LinkConfig};
use std::net::SocketAddr;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ClockArg {
    /// Real board: Reached(T) once board time ≥ T + slack (timestamps / wall clock).
    Realtime,
    /// hipponav's board side only (`board-emu --clock granted`): deterministic lockstep.
    Granted,
}

#[derive(Args, Debug)]
struct RunArgs {
    /// Robot id (topic namespace hipponav/<robot>/...).
    #[arg(long, default_value = "r1", env = "HIPPONAV_ROBOT")]
    robot: String,
    /// Where to listen for the tool chain's database notification.
    #[arg(long, default_value = "0.0.0.0:19999")]
    notify: SocketAddr,
    /// Local address of the live-output socket the IP tag is pointed at.
    #[arg(long, default_value = "0.0.0.0:0")]
    receive: SocketAddr,
    /// Label of the SpikeInjector population (IL) in the database.
    #[arg(long, default_value = eieio::ext::LABEL_IL)]
    il_label: String,
    /// Label of the output layer population.
    #[arg(long, default_value = eieio::ext::LABEL_OL)]
    ol_label: String,
    /// Label of the PPC output population.
    #[arg(long, default_value = eieio::ext::LABEL_PPC)]
    ppc_label: String,
    /// Label (prefix) of the live packet gatherer vertex.
    #[arg(long, default_value = "LiveSpikeReceiver")]
    lpg_label: String,
    /// SCAMP port on the board.
    #[arg(long, default_value_t = eieio::SCAMP_PORT)]
    scamp_port: u16,
    #[arg(long, value_enum, default_value_t = ClockArg::Realtime)]
    clock: ClockArg,
    /// Real-time clock: ticks past T to wait before answering Reached(T).
    #[arg(long, default_value_t = 2)]
    slack_ticks: u64,
    /// Real time: the board answers hipponav's weight-snapshot command (the emulated
    /// board, `board-emu`, does; a real board does not).
    #[arg(long)]
    board_snapshots: bool,
    /// Exit after one run (pause/stop) instead of waiting for a rerun.
    #[arg(long)]
    once: bool,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Play the board + tool chain (hipponav's network on an emulated SpiNNaker board).
    BoardEmu(board::cli::BoardArgs),
}

/// Bridge hipponav's core/* topics to a SpiNNaker board (sPyNNaker live I/O).
#[derive(Parser, Debug)]
#[command(
    name = "spinnaker-link",
    version,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
    #[command(flatten)]
    run: RunArgs,
}

/// SIGINT/SIGTERM stop cleanly; a second one kills (runtime::shutdown).
fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    Ok(runtime::shutdown::flag())
}

fn main() -> std::process::ExitCode {
    let cli = runtime::exit::parse_args::<Cli>();
    runtime::logging::init("spinnaker-link");
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("spinnaker-link: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let stop = stop_flag()?;
    if let Some(Cmd::BoardEmu(a)) = cli.cmd {
        let stats = board::cli::run(&a, &stop)?;
        tracing::info!(?stats, "board emulation finished");
        return Ok(());
    }
    let a = cli.run;
    protocol::validate_robot_id(&a.robot).map_err(anyhow::Error::msg)?;
    let bus = bus::Bus::iceoryx2(&a.robot, "spinnaker-link")?;
    bus::heartbeat::spawn(&a.robot, "spinnaker-link", bus::heartbeat::PERIOD);
    let mut io = spinnaker_link::BusIo::new(&bus)?;
    let cfg = LinkConfig {
        notify_bind: a.notify,
        receive_bind: a.receive,
        lpg_label: a.lpg_label,
        inject_label: a.il_label.clone(),
        outputs: vec![
            (a.il_label, vocab::Population::Il.code()),
            (a.ol_label, vocab::Population::Ol.code()),
            (a.ppc_label, vocab::Population::PpcOut.code()),
        ],
        scamp_port: a.scamp_port,
        clock: match a.clock {
            ClockArg::Realtime => Clock::RealTime {
                slack_ticks: a.slack_ticks,
            },
            ClockArg::Granted => Clock::Granted,
        },
        once: a.once,
        notify_timeout: None::<Duration>,
        board_snapshots: a.board_snapshots,
    };
    let stats = spinnaker_link::link::run(&cfg, &mut io, &stop)?;
    tracing::info!(?stats, "spinnaker-link stopped");
    Ok(())
}
