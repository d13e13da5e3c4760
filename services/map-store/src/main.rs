//! map-store binary: CLI → [`map_store::service::MapStore::run`].
use clap::Parser;
use map_store::service::{MapStore, Options, SERVICE};
use runtime::cli::Clock;
use runtime::service::{CommonArgs, Service};
use std::path::PathBuf;
use store::{Store, Sync};

/// The map-store: durable map updates, checkpoints, poses and weight snapshots
/// (SQLite, WAL); writes the final map files when the run ends.
#[derive(Parser, Debug)]
#[command(name = "map-store", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// World file (TOML): size, and the initial map for the outputs.
    #[arg(long)]
    world: PathBuf,
    /// Database file (created if missing; reopened after a restart).
    #[arg(long)]
    db: PathBuf,
    /// Output directory for final_map.txt, final_w.txt, summary.json, spike lists.
    #[arg(long)]
    out: PathBuf,
    /// Decoder of the sweep network (must match the core's).
    #[arg(long, value_enum, default_value = "gate")]
    decoder: brain::Decoder,
    /// Durability of each commit: normal (survives process crashes) or full (also
    /// power loss; one fsync per commit).
    #[arg(long, value_enum, default_value = "normal")]
    sync: Sync,
    /// Do not subscribe to core/spikes (no spike lists in the outputs).
    #[arg(long)]
    no_spikes: bool,
    /// Serve the current map as the Zenoh queryable hipponav/<robot>/map/current
    /// (JSON), connecting as a client to this endpoint (e.g. tcp/127.0.0.1:7447, the
    /// zenoh-bridge).
    #[arg(long)]
    zenoh: Option<String>,
    /// With --zenoh: be a peer listening on the endpoint instead of connecting to it.
    #[arg(long, requires = "zenoh")]
    zenoh_listen: bool,
    /// Keep serving after the outputs are written (default: exit 0).
    #[arg(long)]
    stay: bool,
    /// What to do with an existing database: `auto` keeps it after a restart but
    /// moves it aside on the first start under the launcher (HIPPONAV_RESTART=0),
    /// so a new run never resumes or dedups against an earlier run's data; `keep`
    /// always reopens it; `new` always moves it aside.
    #[arg(long, value_enum, default_value = "auto")]
    existing: Existing,
    /// The run's clock: in lockstep a self-check disagreement (memory sweep vs map
    /// log) fails the run; in real time it is reported in summary.json.
    #[arg(long, value_enum, default_value = "lockstep", env = "HIPPONAV_CLOCK")]
    clock: Clock,
    /// The learned memory the core started from (its final_w.txt, as given to
    /// spiking-core --restore-from; `none`: a fresh memory). The self-check expects
    /// the cells the run never learned to keep their state from it.
    #[arg(long)]
    memory: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Existing {
    Auto,
    Keep,
    New,
}

/// Renames `db` (and SQLite's -wal/-shm companions) to `<db>.<unix ms>.prev`.
fn move_aside(db: &std::path::Path) -> anyhow::Result<()> {
    use anyhow::Context;
    if !db.exists() {
        return Ok(());
    }
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0);
    for suffix in ["", "-wal", "-shm"] {
        let from = PathBuf::from(format!("{}{suffix}", db.display()));
        if from.exists() {
            let to = PathBuf::from(format!("{}.{secs}.prev{suffix}", db.display()));
            std::fs::rename(&from, &to)
                .with_context(|| format!("moving {} aside to {}", from.display(), to.display()))?;
        }
    }
    tracing::info!(db = %db.display(), "new run: earlier database moved aside (*.prev)");
    Ok(())
}

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main(SERVICE, a.common.clone(), |svc| {
        run(a, svc).map_err(|e| {
            if e.is::<map_store::service::SelfCheckFailed>() {
                // A restart would write the same wrong map: do not retry.
                runtime::exit::fatal(e)
            } else {
                e
            }
        })
    })
}

fn run(a: Args, svc: &mut Service) -> anyhow::Result<i32> {
    let world = nav::World::load(&a.world).map_err(runtime::exit::permanent)?;
    let first_start = runtime::service::Start::of_env() == runtime::service::Start::First;
    if a.existing == Existing::New || (a.existing == Existing::Auto && first_start) {
        move_aside(&a.db)?;
    }
    let initial_map = match a.memory.as_ref().filter(|p| p.as_os_str() != "none") {
        None => None,
        Some(f) => {
            let w = experiment::wave::load_memory(f, world.width, world.height)
                .map_err(|e| runtime::exit::permanent(anyhow::anyhow!(e)))?;
            Some(experiment::core::sweep(world.width, world.height, a.decoder, &w)?.0)
        }
    };
    let t = std::time::Instant::now();
    let store = Store::open(&a.db, a.sync)?;
    tracing::debug!(us = t.elapsed().as_micros() as u64, "database opened");
    let t = std::time::Instant::now();
    let bus = svc.observer_bus()?;
    tracing::debug!(us = t.elapsed().as_micros() as u64, "bus opened");
    let opts = Options {
        out: a.out.clone(),
        decoder: a.decoder,
        record_spikes: !a.no_spikes,
        exit_when_done: !a.stay,
        lockstep: a.clock == Clock::Lockstep,
        initial_map,
        // Restarted by the launcher: the planner replays what this store missed.
        awaiting_replay: matches!(
            runtime::service::Start::of_env(),
            runtime::service::Start::Restart(_)
        ),
    };
    // The Zenoh queryable first: MapStore::open announces Status `ready`.
    let world_name = world.clone();
    // Held for the life of the process.
    let _zenoh = match &a.zenoh {
        Some(ep) => {
            let cfg = if a.zenoh_listen {
                bus::zenoh::ZenohConfig {
                    listen: vec![ep.clone()],
                    ..Default::default()
                }
            } else {
                bus::zenoh::ZenohConfig::client_of(ep)
            };
            let session = cfg.open()?;
            let q = map_store::service::serve_current_map(
                &session,
                svc.robot(),
                a.db.clone(),
                world_name,
            )?;
            Some((session, q))
        }
        None => None,
    };
    let t = std::time::Instant::now();
    let mut ms = MapStore::open(&bus, store, world, opts)?;
    tracing::debug!(us = t.elapsed().as_micros() as u64, "topics opened");
    ms.run(&svc.stop())?;
    let t = std::time::Instant::now();
    let db_us = ms.close();
    let ports_us = t.elapsed().as_micros() as u64 - db_us;
    tracing::debug!(db_us, ports_us, "closed");
    Ok(runtime::exit::OK)
}
