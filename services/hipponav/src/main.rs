//! `hipponav`: the user-facing command. Each subcommand lives in its own module;
//! this file only parses and dispatches.
use clap::{Parser, Subcommand};

mod bench;
mod chaos;
mod export;
mod launch;
mod poc;
mod replay;
mod run;

/// hipponav — spike-based hippocampus + PPC navigation runtime.
#[derive(Parser)]
#[command(name = "hipponav", version, about, long_about = None)]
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
    /// Run one navigation experiment in a single process.
    Run(run::Args),
    /// Start the multi-process runtime from a launch manifest.
    Launch(launch::Args),
    /// Benchmarks that print a table (core speed, bus latency, whole runs).
    Bench(bench::Args),
    /// Export the network for other simulators (PyNN / sPyNNaker).
    Export(export::Args),
    /// Kill matrix: SIGKILL / SIGSTOP every process of a manifest at several points
    /// and compare the outputs with the undisturbed run.
    Chaos(chaos::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    runtime::logging::init("hipponav");
    let res = match cli.cmd {
        Cmd::Poc(a) => poc::main(a),
        Cmd::Replay(a) => replay::main(a),
        Cmd::Run(a) => run::main(a),
        Cmd::Launch(a) => launch::main(a),
        Cmd::Bench(a) => bench::main(a),
        Cmd::Export(a) => export::main(a),
        Cmd::Chaos(a) => chaos::main(a),
    };
    match res {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hipponav: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
