//! `hipponav`: the user-facing command. Each subcommand lives in its own module;
//! this file only parses and dispatches.
use clap::{Parser, Subcommand};

mod batch;
mod bench;
mod certs;
mod chaos;
#[macro_use]
mod console;
mod export;
mod fleet;
mod launch;
mod outcome;
mod poc;
mod record;
mod replay;
mod replay_run;
mod run;
mod run_record;
mod view;

/// hipponav — spike-based hippocampus + PPC navigation runtime.
#[derive(Parser)]
#[command(
    name = "hipponav",
    version,
    about,
    long_about = None,
    after_help = "Exit codes (run, launch): 0 goal reached, 2 goal unachievable, 1 failed,
78 permanent failure (bad input or configuration, nothing answers), 64 usage error,
130 interrupted."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Proofs of concept of the paper's networks (PPC, memory).
    Poc(poc::Args),
    /// Replay recorded spike trains through the engine (e.g. the STDP fidelity check).
    Replay(replay::Args),
    /// Inspect an MCAP recording of a run (`record info FILE.mcap`).
    Record(record::Args),
    /// Run one navigation experiment in a single process.
    Run(run::Args),
    /// Start the multi-process runtime from a launch manifest.
    Launch(launch::Args),
    /// Many worlds in parallel: one CSV/JSON row per world, summary table, plot.
    Batch(batch::Args),
    /// Several robots in one world (each its own processes), then their joint memory.
    Fleet(fleet::Args),
    /// Merge robots' learned memories (run directories) into one joint memory.
    Merge(fleet::MergeArgs),
    /// Benchmarks that print a table (core speed, bus latency, whole runs).
    Bench(bench::Args),
    /// Export the network for other simulators (PyNN / sPyNNaker).
    Export(export::Args),
    /// A lab CA, server and client certificates for TLS on the Zenoh bridge.
    Certs(certs::Args),
    /// Kill matrix: SIGKILL / SIGSTOP every process of a manifest at several points
    /// and compare the outputs with the undisturbed run.
    Chaos(chaos::Args),
    /// Watch a run from another machine in the browser, through its Zenoh bridge.
    View(view::Args),
}

fn main() -> std::process::ExitCode {
    let cli = runtime::exit::parse_args::<Cli>();
    runtime::logging::init("hipponav");
    if !matches!(cli.cmd, Cmd::Run(_) | Cmd::Launch(_) | Cmd::Fleet(_)) {
        // Plain printing commands: a closed pipe (`| head`) ends them quietly, as
        // for any Unix filter. `run` and `launch` print through `console`, which
        // stops printing but lets the run (and its children) finish properly.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let res = match cli.cmd {
        Cmd::Poc(a) => poc::main(a).map(|()| 0),
        Cmd::Replay(a) => replay::main(a).map(|()| 0),
        Cmd::Record(a) => record::main(a).map(|()| 0),
        Cmd::Run(a) => run::main(a),
        Cmd::Launch(a) => launch::main(a),
        Cmd::Batch(a) => batch::main(a),
        Cmd::Fleet(a) => fleet::main(a),
        Cmd::Merge(a) => fleet::merge_main(a),
        Cmd::Bench(a) => bench::main(a).map(|()| 0),
        Cmd::Export(a) => export::main(a).map(|()| 0),
        Cmd::Certs(a) => certs::main(a).map(|()| 0),
        Cmd::Chaos(a) => chaos::main(a).map(|()| 0),
        Cmd::View(a) => view::main(a),
    };
    let code = match res {
        Ok(code) => code,
        Err(e) => {
            console::error(&format!("hipponav: error: {e:#}"));
            runtime::exit::code_of(&e)
        }
    };
    std::process::ExitCode::from(code.clamp(0, 255) as u8)
}
