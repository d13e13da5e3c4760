//! viewer: the live web view of a run (docs/viewer.md). Subscribes the local
//! topics of one robot and serves a read-only page over HTTP with server-sent
//! events. The logic is in the `webview` crate (shared with `hipponav view`).
use anyhow::Context;
use clap::Parser;
use protocol::ServiceState;
use runtime::service::{CommonArgs, Service};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use webview::{sources::BusSource, GridInfo, Hub, Server, View};

/// Serve the live web view of a run on HTTP (read-only).
///
/// Binds 127.0.0.1:8080 by default (loopback only); the page can command nothing.
/// After the stop request it keeps serving --linger-s seconds, so a browser that
/// connects after the run's end still sees the final map.
#[derive(Parser, Debug)]
#[command(name = "viewer", version, about, long_about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// World file (grid size, start, goal, the world's obstacles).
    #[arg(long)]
    world: std::path::PathBuf,
    /// HOST:PORT to serve the page on.
    #[arg(long, default_value = webview::DEFAULT_LISTEN)]
    listen: String,
    /// Seconds to keep serving after the stop request (keep the launcher's
    /// grace_ms above it, or it is killed sooner).
    #[arg(long, default_value_t = 0.0)]
    linger_s: f64,
    /// Interval of the spike batches sent to the pages, ms.
    #[arg(long, default_value_t = webview::DEFAULT_BATCH_MS)]
    batch_ms: u64,
}

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main("viewer", a.common.clone(), |svc| run(a, svc))
}

fn run(a: Args, svc: &mut Service) -> anyhow::Result<i32> {
    let stop = svc.stop();
    let world = vocab::World::load(&a.world).map_err(runtime::exit::permanent)?;
    // A busy port is permanent (exit 78, not restarted); the viewer is optional in
    // the manifests, so the run goes on without it.
    let server = Server::bind(&a.listen).map_err(runtime::exit::permanent)?;
    let bus = svc.observer_bus().context("opening the local bus")?;
    // Subscribe before `ready`: the launcher starts the planner after it, so the
    // page sees every map update.
    let source = BusSource::open(&bus).context("subscribing the run's topics")?;
    let hub = Hub::new(View::new(
        svc.robot(),
        "local bus",
        GridInfo::of_world(&world),
    ));
    let url = server.url();
    hub.spawn_batcher(Duration::from_millis(a.batch_ms.max(10)))?;
    server.spawn(hub.clone())?;
    tracing::info!(%url, "serving the live view");
    svc.ready(&format!("page {url}"));

    source.run(&hub, &stop)?;
    if a.linger_s > 0.0 {
        svc.publish(
            ServiceState::Stopping,
            &format!("still serving {url} for {:.0} s", a.linger_s),
        );
        // The final status messages still arrive while lingering.
        let until = Instant::now() + Duration::from_secs_f64(a.linger_s);
        while Instant::now() < until {
            source.pump(&hub)?;
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let s = &hub.stats;
    tracing::info!(
        inputs = s.inputs.load(Ordering::Relaxed),
        events = s.events.load(Ordering::Relaxed),
        bytes_sent = s.bytes_sent.load(Ordering::Relaxed),
        pages = s.pages.load(Ordering::Relaxed),
        resyncs = s.resyncs.load(Ordering::Relaxed),
        "viewer done"
    );
    hub.stop();
    Ok(runtime::exit::OK)
}
