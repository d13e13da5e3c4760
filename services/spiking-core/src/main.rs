//! spiking-core binary: CLI, brain construction / restore, then [`spiking_core::Core::run`].
use anyhow::Context;
use brain::{Brain, BrainConfig, Decoder};
use clap::Parser;
use runtime::cli::Clock as ClockArg;
use runtime::placement::RtSched;
use runtime::service::{CommonArgs, Service};
use spiking_core::{journal, restore_from_db, restore_from_file, Clock, Core, Options};
use std::path::PathBuf;

/// The spiking core: the hippocampal memory + PPC network behind the core/* topics.
///
/// (The emulated SpiNNaker board that runs this network is `spinnaker-link board-emu`.)
#[derive(Parser, Debug)]
#[command(name = "spiking-core", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// World file (TOML); only its size is used.
    #[arg(long, conflicts_with_all = ["width", "height"])]
    world: Option<PathBuf>,
    /// Grid width (instead of --world).
    #[arg(long, requires = "height")]
    width: Option<u32>,
    /// Grid height (instead of --world).
    #[arg(long, requires = "width")]
    height: Option<u32>,
    /// Output decoder of the memory.
    #[arg(long, value_enum, default_value = "gate")]
    decoder: Decoder,
    /// Clock mode.
    #[arg(long, value_enum, default_value = "lockstep")]
    clock: ClockArg,
    /// Real-time mode: publish a periodic core/reached every N ticks.
    #[arg(long, default_value_t = 100)]
    report_every: u64,
    /// Load CA3 weights from a final_w.txt-style file ([[cue, content, w], ...]) of
    /// the same grid size; `none`: no file (a manifest variable set to none).
    #[arg(long, conflicts_with = "restore_db")]
    restore_from: Option<PathBuf>,
    /// Load CA3 weights from the latest complete snapshot in a map-store database
    /// (and continue the clock after the snapshot's tick).
    #[arg(long)]
    restore_db: Option<PathBuf>,
    /// Keep serving after the FINISH grant (default: exit 0 after answering it).
    #[arg(long)]
    stay: bool,
    /// Do not echo injected IL spikes on core/spikes.
    #[arg(long)]
    no_il_echo: bool,
    /// Durable state: journal every accepted injection with a mark at each checkpoint
    /// grant, so a restarted core comes back to its last checkpoint and the planner can
    /// rewind it (RESTORE); `none`: no journal. Under the launcher the first start (HIPPONAV_RESTART=0)
    /// begins a new journal; a restart (or a run outside the launcher) resumes it.
    #[arg(long, conflicts_with = "restore_db")]
    journal: Option<PathBuf>,
    /// Write the core's figures to this JSON file at the finish, and refreshed at a
    /// checkpoint once a second of a longer run: real time tick lateness p50/p99/max,
    /// late injections and drift; checkpoint count, journal bytes and write time (the
    /// map-store copies it into summary.json as `core_timing`).
    #[arg(long)]
    timing_out: Option<PathBuf>,
    /// fsync the journal at every checkpoint (survives power loss, not only crashes).
    #[arg(long, requires = "journal")]
    journal_sync: bool,
    /// Real-time clock: the tick thread's scheduling policy (`fifo:N`, `rr:N`,
    /// `other`), if this user may use it; else a warning and the normal policy.
    /// At the normal policy a busy machine starts the 1 ms ticks milliseconds late
    /// (launch/README.md, "CPUs and scheduling"). `none`: leave the policy alone.
    /// Not applied when the launcher placed the process (its manifest's `sched`).
    #[arg(long, default_value = "fifo:50", value_parser = RtSched::parse)]
    rt_sched: RtSched,
    /// Real-time clock: the last this many µs before a tick are polled (yielding),
    /// not slept. 1000 or more: the tick thread never sleeps and takes a whole
    /// CPU, so no tick waits for a wake-up from idle (on a VM 1 in a few thousand
    /// comes 1–3 ms late). The kernel still preempts a real-time thread that never
    /// sleeps for its CPU's normal tasks, so only with a CPU to spare
    /// (`hipponav bench realtime` measures both ways).
    #[arg(long, default_value_t = 200)]
    rt_spin_us: u64,
}

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main(spiking_core::SERVICE, a.common.clone(), |svc| run(a, svc))
}

fn run(args: Args, svc: &mut Service) -> anyhow::Result<i32> {
    let (width, height) = match (&args.world, args.width, args.height) {
        (Some(w), _, _) => {
            let world = vocab::World::load(w).map_err(runtime::exit::permanent)?;
            (world.width, world.height)
        }
        (None, Some(w), Some(h)) => (w, h),
        _ => anyhow::bail!("give --world FILE or --width W --height H"),
    };
    let decoder = args.decoder;
    let t0 = std::time::Instant::now();
    let restore_from = args
        .restore_from
        .clone()
        .filter(|p| p.as_os_str() != "none");
    // The network as it is at the start of the run (rebuilt for a RESTORE).
    let factory = move || -> anyhow::Result<Brain> {
        let mut b = Brain::new(&BrainConfig {
            width,
            height,
            decoder,
        })
        .with_context(|| format!("building the {width}x{height} network"))?;
        if let Some(f) = &restore_from {
            restore_from_file(&mut b, f)?;
        }
        Ok(b)
    };
    let mut brain = factory()?;
    tracing::info!(
        width,
        height,
        ?decoder,
        build_ms = t0.elapsed().as_millis() as u64,
        "network built"
    );
    if let Some(db) = &args.restore_db {
        restore_from_db(&mut brain, db)?;
    }
    // `--journal none` (a manifest variable set to none) means no journal.
    let journal_path = args.journal.clone().filter(|p| p.as_os_str() != "none");
    let journal = match &journal_path {
        None => None,
        Some(path) => {
            let header = journal::header(width, height, decoder.name());
            let start = runtime::service::Start::of_env();
            Some(journal::open_for_run(
                path,
                &header,
                args.journal_sync,
                start,
                &mut brain,
            )?)
        }
    };
    let bus = svc.bus()?;
    let tick_sched = match args.clock {
        ClockArg::Realtime => args.rt_sched.apply_here(),
        ClockArg::Lockstep => "other".into(),
    };
    let opts = Options {
        clock: match args.clock {
            ClockArg::Lockstep => Clock::Lockstep,
            ClockArg::Realtime => Clock::Realtime,
        },
        report_every: args.report_every,
        exit_on_finish: !args.stay,
        echo_il: !args.no_il_echo,
        timing_out: args.timing_out.clone(),
        tick_sched,
        deadline_spin: std::time::Duration::from_micros(args.rt_spin_us),
    };
    let mut core = Core::open(&bus, brain, opts)?;
    if let Some(j) = journal {
        core = core.with_journal(j, Box::new(factory));
    }
    // Core::open announced Status `ready` (every topic open): the launcher waits for it.
    core.run(&svc.stop())?;
    core.stats.bus_waits = bus::wait_stats();
    tracing::info!(?core.stats, "spiking-core exiting");
    Ok(runtime::exit::OK)
}

#[cfg(test)]
mod tests {
    use super::*;
    use runtime::placement::Sched;

    /// The command line with `--rt-sched` as given (None: its default).
    fn parse(rt_sched: Option<&str>) -> Result<Args, clap::Error> {
        let mut argv = vec!["spiking-core", "--width", "4", "--height", "4"];
        argv.extend(rt_sched.map(|v| ["--rt-sched", v]).into_iter().flatten());
        Args::try_parse_from(argv)
    }

    #[test]
    fn the_command_line_parses_with_its_defaults_and_a_chosen_policy() {
        assert_eq!(parse(None).unwrap().rt_sched.0, Some(Sched::Fifo(50)));
        assert_eq!(parse(Some("none")).unwrap().rt_sched.0, None);
        assert_eq!(parse(Some("rr:7")).unwrap().rt_sched.0, Some(Sched::Rr(7)));
        let e = parse(Some("fifo:0")).unwrap_err().to_string();
        assert!(
            e.contains("--rt-sched") && e.contains("from 1 to 99"),
            "{e}"
        );
    }
}
