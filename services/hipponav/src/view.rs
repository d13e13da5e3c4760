//! `hipponav view --connect tcp/HOST:PORT`: the live web view of a run on
//! another machine, fed from the run's Zenoh bridge (JSON envelopes under
//! `hipponav/<robot>/...`) instead of the local bus. Same page as the `viewer`
//! service (the `webview` crate); read-only: nothing is published to Zenoh.
//! `hipponav view --file RUN.mcap`: the same page played from a recording.
use anyhow::Context;
use bus::zenoh::ZenohConfig;
use std::path::PathBuf;
use std::time::Duration;
use webview::{sources::ZenohSource, GridInfo, Hub, Server, View};

/// Watch a run in the browser: live from another machine (through its zenoh-bridge),
/// or afterwards from a recording.
#[derive(clap::Args)]
#[command(
    after_help = "Examples (the run's bridge must listen beyond loopback, e.g.
--set zenoh.listen=tcp/0.0.0.0:7447; iteration and decision need map/checkpoint bridged):
  hipponav view --connect tcp/nuc.local:7447 --world launch/worlds/test6x6simple.toml
  hipponav launch launch/sim-6x6.toml --record /tmp/six.mcap
  hipponav view --file /tmp/six.mcap --speed 0.01     # 100× slower than it ran
then open http://127.0.0.1:8080/ (Ctrl-C ends it)."
)]
pub struct Args {
    /// Zenoh endpoint of the run's bridge, e.g. tcp/192.168.1.20:7447.
    #[arg(long, value_name = "ENDPOINT", required_unless_present = "file")]
    pub connect: Option<String>,
    /// Play a recording (`hipponav launch --record`, `hipponav run --record`)
    /// instead of following a live run. The page stays up after the end.
    #[arg(long, value_name = "RUN.mcap", conflicts_with = "connect")]
    pub file: Option<PathBuf>,
    /// With --file: playback speed against the recorded wall clock (0.5 = half
    /// speed; 0 = all at once) [default: 1].
    #[arg(long)]
    pub speed: Option<f64>,
    /// The run's world file (grid size, start, goal, obstacles); a recording
    /// carries its own.
    #[arg(long, required_unless_present = "file")]
    pub world: Option<PathBuf>,
    /// Robot id of the run (default: r1; with --file, the recording's robot).
    #[arg(long)]
    pub robot: Option<String>,
    /// HOST:PORT to serve the page on.
    #[arg(long, default_value = webview::DEFAULT_LISTEN)]
    pub listen: String,
    /// Give up if the endpoint does not answer within this many seconds.
    #[arg(long, default_value_t = 10.0)]
    pub connect_timeout_s: f64,
    /// Interval of the spike batches sent to the pages, ms.
    #[arg(long, default_value_t = webview::DEFAULT_BATCH_MS)]
    pub batch_ms: u64,
}

pub fn main(a: Args) -> anyhow::Result<i32> {
    if let Some(r) = &a.robot {
        vocab::validate_robot_id(r)
            .map_err(|e| runtime::exit::permanent(anyhow::anyhow!("--robot {r:?}: {e}")))?;
    }
    if let Some(f) = &a.file {
        return play_file(&a, f);
    }
    if a.speed.is_some() {
        return Err(runtime::exit::permanent(anyhow::anyhow!(
            "--speed paces a recording (--file); a live view follows the run as it goes"
        )));
    }
    let robot = a.robot.as_deref().unwrap_or("r1");
    let (Some(connect), Some(world)) = (&a.connect, &a.world) else {
        unreachable!("clap requires --connect and --world without --file");
    };
    let world = vocab::World::load(world).map_err(runtime::exit::permanent)?;
    let server = Server::bind(&a.listen).map_err(runtime::exit::permanent)?;
    let session = open(
        connect,
        Duration::from_secs_f64(a.connect_timeout_s.max(0.1)),
    )
    .map_err(runtime::exit::permanent)?;
    let hub = Hub::new(View::new(
        robot,
        &format!("zenoh {connect}"),
        GridInfo::of_world(&world),
    ));
    let _src =
        ZenohSource::start(session, robot, hub.clone()).context("subscribing the run's topics")?;
    hub.spawn_batcher(Duration::from_millis(a.batch_ms.max(10)))?;
    let url = server.url();
    server.spawn(hub.clone())?;
    println!("live view of robot {robot} via {connect}: {url} (Ctrl-C ends it)");
    serve_until_stopped(&hub);
    Ok(runtime::exit::OK)
}

fn serve_until_stopped(hub: &Hub) {
    let stop = runtime::shutdown::flag();
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        runtime::shutdown::sleep(Duration::from_millis(200));
    }
    hub.stop();
}

/// `--file`: the page fed from a recording, paced by its log times.
fn play_file(a: &Args, file: &std::path::Path) -> anyhow::Result<i32> {
    let speed = a.speed.unwrap_or(1.0);
    if !(speed >= 0.0 && speed.is_finite()) {
        return Err(runtime::exit::permanent(anyhow::anyhow!(
            "--speed {speed}: expected a factor ≥ 0 (0 = all at once)"
        )));
    }
    let rec = record::Recording::open(file).map_err(runtime::exit::permanent)?;
    if let Some((at, why)) = &rec.truncated {
        eprintln!(
            "{}: cut off at byte {at} ({why}); playing the {} messages before it",
            rec.path,
            rec.messages.len()
        );
    }
    let world = match &a.world {
        Some(w) => vocab::World::load(w).map_err(runtime::exit::permanent)?,
        None => crate::replay_run::recorded_world(&rec).map_err(runtime::exit::permanent)?,
    };
    // A recording may hold several robots' topics (hipponav/<robot>/...): one page each.
    let robot = a
        .robot
        .clone()
        .or_else(|| rec.meta(record::meta::HIPPONAV)?.get("robot").cloned())
        .unwrap_or_else(|| "r1".into());
    // Publish time is the publisher's send time (the receive time in older files):
    // the order the run's topics interleaved.
    let mut order: Vec<&record::Message> = rec.messages.iter().collect();
    order.sort_by_key(|m| m.publish_time);
    let messages: Vec<(u64, String, Vec<u8>)> = order
        .iter()
        .filter_map(|m| {
            let c = rec.channels.get(&m.channel)?;
            if c.robot().is_some_and(|r| r != robot) {
                return None;
            }
            Some((m.publish_time, c.suffix().to_string(), m.data.clone()))
        })
        .collect();
    let duration_ns = match (messages.first(), messages.last()) {
        (Some(a), Some(b)) => b.0 - a.0,
        _ => 0,
    };
    let source = format!("recording {}", file.display());
    let fresh = || View::new(&robot, &source, GridInfo::of_world(&world));
    let ctl = std::sync::Arc::new(webview::playback::Control::new(duration_ns, speed));
    let server = Server::bind(&a.listen).map_err(runtime::exit::permanent)?;
    let hub = Hub::new(fresh()).with_playback(ctl.clone());
    hub.spawn_batcher(Duration::from_millis(a.batch_ms.max(10)))?;
    let url = server.url();
    server.spawn(hub.clone())?;
    println!(
        "view of {} ({} messages, {:.2} s recorded, speed {}): {url} (Ctrl-C ends it; \
         the page has a time slider: pause, play, seek)",
        rec.path,
        messages.len(),
        duration_ns as f64 / 1e9,
        speed
    );
    let stop = runtime::shutdown::flag();
    let mut said = false;
    webview::playback::play(&messages, &hub, &ctl, fresh, &stop, |n| {
        if !said {
            println!("played {n} messages; the page keeps the final state (Ctrl-C ends it)");
            said = true;
        }
    });
    serve_until_stopped(&hub);
    Ok(runtime::exit::OK)
}

/// A Zenoh client of `endpoint`, retried until `timeout` (the run may start after
/// the view); a clear error when nothing answers there.
fn open(endpoint: &str, timeout: Duration) -> anyhow::Result<bus::zenoh::Session> {
    if !endpoint.contains('/') {
        anyhow::bail!("--connect {endpoint:?}: expected a Zenoh endpoint like tcp/HOST:PORT");
    }
    let deadline = std::time::Instant::now() + timeout;
    loop {
        // A refused connection fails at once; a silent host could hang: bound each try.
        let (tx, rx) = std::sync::mpsc::channel();
        let ep = endpoint.to_string();
        std::thread::spawn(move || {
            let _ = tx.send(ZenohConfig::client_of(&ep).open());
        });
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let last = match rx.recv_timeout(left.max(Duration::from_millis(100))) {
            Ok(Ok(s)) => return Ok(s),
            Ok(Err(e)) => e.to_string(),
            Err(_) => "no answer".to_string(),
        };
        if std::time::Instant::now() >= deadline || runtime::shutdown::requested() {
            anyhow::bail!(
                "cannot reach the run's Zenoh bridge at {endpoint} within {:.0} s ({last}); \
                 is the run up, and does its bridge listen there? (e.g. --set zenoh.listen=tcp/0.0.0.0:7447)",
                timeout.as_secs_f64()
            );
        }
        // Short: a refused try costs nothing, and a run's planner starts tens of
        // ms after its bridge listens; a view that connects later misses the
        // first map updates (the bridge keeps no history).
        std::thread::sleep(Duration::from_millis(20));
    }
}
