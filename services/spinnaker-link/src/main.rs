//! spinnaker-link: forwards hipponav's core topics to a SpiNNaker board running
//! the network under sPyNNaker (EIEIO live spikes + database notification), so it
//! can replace spiking-core in a launch manifest. `board-emu` plays the board.
use board::cli::BoardClock;
use clap::{Args, Parser, Subcommand};
use runtime::service::{CommonArgs, Service};
use spinnaker_link::link::{Clock, LinkConfig};
use std::net::SocketAddr;
use std::time::Duration;

const SERVICE: &str = "spinnaker-link";

#[derive(Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    common: CommonArgs,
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
    /// The board's clock: `realtime` for a real board; `granted` (deterministic
    /// lockstep) only against the emulated board (`board-emu --clock granted`).
    #[arg(long, value_enum, default_value = "realtime")]
    clock: BoardClock,
    /// Real-time clock: ticks past T to wait before answering Reached(T).
    #[arg(long, default_value_t = 2)]
    slack_ticks: u64,
    /// Real time: the board answers hipponav's weight-snapshot command (the emulated
    /// board, `board-emu`, does; a real board does not).
    #[arg(long)]
    board_snapshots: bool,
    /// Granted clock: keep this many ticks of the board's output and of the
    /// injections it was given, so that a rewind of the planner within them (a
    /// restarted planner resuming from its checkpoint) is answered from them and
    /// the board goes on where it was. Older rewinds are refused.
    #[arg(long, default_value_t = 1_000_000)]
    history_ticks: u64,
    /// Exit after one run (pause/stop) instead of waiting for a rerun.
    #[arg(long)]
    once: bool,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Play the board + tool chain (hipponav's network on an emulated SpiNNaker
    /// board); Status `ready` once the host confirmed the database.
    BoardEmu(BoardEmuArgs),
}

#[derive(Args, Debug)]
struct BoardEmuArgs {
    #[command(flatten)]
    common: CommonArgs,
    #[command(flatten)]
    board: board::cli::BoardArgs,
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

fn main() {
    match runtime::exit::parse_args::<Cli>() {
        Cli {
            cmd: Some(Cmd::BoardEmu(a)),
            ..
        } => runtime::service::main("board-emu", a.common.clone(), |svc| board_emu(a, svc)),
        Cli { run, .. } => {
            runtime::service::main(SERVICE, run.common.clone(), |svc| link(run, svc))
        }
    }
}

fn board_emu(a: BoardEmuArgs, svc: &mut Service) -> anyhow::Result<i32> {
    svc.bus()?;
    let stop = svc.stop();
    let stats = board::cli::run(&a.board, &stop, &mut || svc.ready("board running"))?;
    tracing::info!(?stats, "board emulation finished");
    Ok(runtime::exit::OK)
}

fn link(a: RunArgs, svc: &mut Service) -> anyhow::Result<i32> {
    let bus = svc.bus()?;
    // Status `ready` (listening for the database notification) comes from BusIo.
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
            BoardClock::Realtime => Clock::RealTime {
                slack_ticks: a.slack_ticks,
            },
            BoardClock::Granted => Clock::Granted,
        },
        once: a.once,
        notify_timeout: None::<Duration>,
        board_snapshots: a.board_snapshots,
        history_ticks: a.history_ticks,
    };
    let stats = spinnaker_link::link::run(&cfg, &mut io, &svc.stop())?;
    tracing::info!(?stats, "spinnaker-link stopped");
    Ok(runtime::exit::OK)
}
