//! `spiking-core --board`: run the network on an emulated SpiNNaker board instead of
//! behind the bus, speaking sPyNNaker's live I/O (database notification, SCP IP tag,
//! EIEIO injection and live output) so sPyNNaker-style host scripts — or
//! `spinnaker-link` — can drive it. The implementation is `eieio::board`.
//!
//! Wiring (lead): `mod board;` in main.rs and a `--board` mode that calls
//! `board::run(args)` with `#[command(flatten)] board: board::BoardArgs`.
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

pub use eieio::board_cli::BoardArgs;

pub fn run(args: BoardArgs) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let stats = eieio::board_cli::run(&args, &stop)?;
    tracing::info!(?stats, "board side finished");
    Ok(())
}
