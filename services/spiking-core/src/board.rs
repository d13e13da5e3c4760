//! `spiking-core board`: run the network on an emulated SpiNNaker board instead of
//! behind the bus, speaking sPyNNaker's live I/O (database notification, SCP IP tag,
//! EIEIO injection and live output) so sPyNNaker-style host scripts — or
//! `spinnaker-link` — can drive it. The implementation is the `board` crate.

pub use board::cli::BoardArgs;

pub fn run(args: BoardArgs) -> anyhow::Result<()> {
    // SIGINT/SIGTERM stop cleanly; a second one kills (runtime::shutdown).
    let stop = runtime::shutdown::flag();
    let stats = board::cli::run(&args, &stop)?;
    tracing::info!(?stats, "board side finished");
    Ok(())
}
