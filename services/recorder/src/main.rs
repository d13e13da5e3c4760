//! recorder: writes every topic of one robot's bus into an MCAP file
//! (docs/recording.md). Only subscribes: in lockstep the run's outputs are the same
//! with or without it. One thread drains the bus (so no publisher ever waits on a
//! full queue of ours), another serializes and writes; chunks are finished at least
//! every --flush-ms, so a SIGKILLed recorder leaves a file readable up to there.
use anyhow::Context;
use bus::{wait_any, Bus, BusError, Message, Subscriber, Waitable};
use clap::Parser;
use protocol::{topics, ServiceState, Topic};
use runtime::service::{CommonArgs, Service};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Record every hipponav topic of a robot into an MCAP file.
#[derive(Parser, Debug)]
#[command(name = "recorder", version, about, long_about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// The MCAP file to write (replaced if it exists).
    #[arg(long)]
    file: PathBuf,
    /// The world file, stored in the recording (the replay needs no other copy).
    #[arg(long)]
    world: Option<PathBuf>,
    /// JSON object of metadata records (name -> {key: value}) to store, written by
    /// `hipponav launch --record` (the resolved manifest, the command line).
    #[arg(long)]
    meta: Option<PathBuf>,
    /// At the end, attach the run's result files from this directory (final_map.txt,
    /// final_w.txt, summary.json) if this run wrote them: `hipponav replay --check`
    /// compares its own with them.
    #[arg(long, value_name = "DIR")]
    attach_outputs: Option<PathBuf>,
    /// Finish the current chunk at least this often (what a SIGKILL can lose).
    #[arg(long, default_value_t = 1000)]
    flush_ms: u64,
}

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main("recorder", a.common.clone(), |svc| run(a, svc))
}

/// One received message: topic index, receive time, publish time, JSON.
type Item = (usize, u64, u64, Vec<u8>);

/// Turns the bus's send stamps (monotonic clock) into MCAP publish times (ns
/// since the Unix epoch) with one offset taken at the start, so they keep the
/// stamps' order whatever the wall clock does during the run.
#[derive(Clone, Copy)]
struct Clock {
    epoch_minus_mono: i128,
}

impl Clock {
    fn now() -> Self {
        Self {
            epoch_minus_mono: i128::from(record::now_ns()) - i128::from(bus::stamp_now()),
        }
    }
    fn publish_time(&self, stamp: bus::Stamp, received: u64) -> u64 {
        if stamp == 0 {
            return received;
        }
        (i128::from(stamp) + self.epoch_minus_mono).max(0) as u64
    }
}

trait Tap: Send {
    /// Moves everything waiting into `tx`; returns how many.
    fn drain(&self, idx: usize, clock: Clock, tx: &mpsc::Sender<Item>) -> Result<usize, BusError>;
    fn waitable(&self) -> &dyn Waitable;
}

struct Sub<T: Message>(Subscriber<T>);

impl<T: Message> Tap for Sub<T> {
    fn drain(&self, idx: usize, clock: Clock, tx: &mpsc::Sender<Item>) -> Result<usize, BusError> {
        let mut n = 0;
        loop {
            // Serialize where the message lies (checkpoints are 60 KiB of fixed
            // capacity; their JSON is only the used part).
            let got = self
                .0
                .try_recv_stamped_with(|m, stamp| (stamp, serde_json::to_vec(m)))?;
            match got {
                Some((stamp, Ok(data))) => {
                    n += 1;
                    let now = record::now_ns();
                    let _ = tx.send((idx, now, clock.publish_time(stamp, now), data));
                }
                Some((_, Err(e))) => {
                    tracing::warn!(topic = self.0.topic(), "cannot serialize: {e}")
                }
                None => return Ok(n),
            }
        }
    }
    fn waitable(&self) -> &dyn Waitable {
        &self.0
    }
}

fn tap<T: Message>(
    bus: &Bus,
    t: Topic<T>,
    taps: &mut Vec<(&'static str, Box<dyn Tap>)>,
) -> Result<(), BusError> {
    taps.push((t.suffix, Box::new(Sub(bus.subscriber(t)?))));
    Ok(())
}

fn metadata(args: &Args, robot: &str) -> anyhow::Result<Vec<(String, BTreeMap<String, String>)>> {
    let mut out: Vec<(String, BTreeMap<String, String>)> = Vec::new();
    if let Some(m) = &args.meta {
        let text =
            std::fs::read_to_string(m).with_context(|| format!("reading {}", m.display()))?;
        let v: BTreeMap<String, BTreeMap<String, String>> = serde_json::from_str(&text)
            .with_context(|| format!("{}: expected {{name: {{key: string}}}}", m.display()))?;
        out.extend(v);
    }
    if !out.iter().any(|(n, _)| n == record::meta::HIPPONAV) {
        out.push((record::meta::HIPPONAV.into(), BTreeMap::new()));
    }
    for (n, m) in out.iter_mut() {
        if n == record::meta::HIPPONAV {
            m.entry("version".into())
                .or_insert_with(|| env!("CARGO_PKG_VERSION").into());
            m.insert(
                "protocol_version".into(),
                protocol::PROTOCOL_VERSION.to_string(),
            );
            m.insert("robot".into(), robot.into());
            m.insert("recorder".into(), "recorder service".into());
            m.insert(
                record::meta::ORDER.into(),
                record::meta::ORDER_PUBLISH_TIME.into(),
            );
        }
    }
    if let Some(w) = &args.world {
        let text =
            std::fs::read_to_string(w).with_context(|| format!("reading {}", w.display()))?;
        let mut m = BTreeMap::new();
        m.insert("path".into(), w.display().to_string());
        m.insert("toml".into(), text);
        out.push((record::meta::WORLD.into(), m));
    }
    Ok(out)
}

/// The result files of this run (written after `since`) as attachments.
fn attach_outputs(
    w: &mut record::Writer,
    dir: &std::path::Path,
    since: std::time::SystemTime,
) -> anyhow::Result<()> {
    for (name, media) in [
        ("final_map.txt", "text/plain"),
        ("final_w.txt", "text/plain"),
        ("summary.json", "application/json"),
    ] {
        let p = dir.join(name);
        let fresh = std::fs::metadata(&p)
            .and_then(|m| m.modified())
            .is_ok_and(|t| t >= since);
        if !fresh {
            tracing::info!(file = %p.display(), "not attached: not written by this run");
            continue;
        }
        let data = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        w.attach(name, media, &data)?;
    }
    Ok(())
}

fn run(args: Args, svc: &mut Service) -> anyhow::Result<i32> {
    let stop = svc.stop();
    let robot = svc.robot().to_string();
    let meta = metadata(&args, &robot).map_err(runtime::exit::permanent)?;
    let mut writer = record::Writer::create(&args.file, &robot, &meta)
        .map_err(|e| runtime::exit::permanent(anyhow::anyhow!("{e}")))?;
    let bus = svc.observer_bus().context("opening the local bus")?;
    let mut taps = Vec::new();
    // Drained one topic after another, so the file order across topics is not
    // the order things happened: a recorder descheduled between two topics (a
    // background process on a loaded host, for hundreds of ms) writes a rewind's
    // RESTORE before spikes sent long before it. Each message's publish time is
    // its publisher's send stamp instead, which a replay orders by (meta
    // `order = publish_time`, docs/recording.md).
    tap(&bus, topics::CORE_GRANT, &mut taps)?;
    tap(&bus, topics::CORE_REACHED, &mut taps)?;
    tap(&bus, topics::CORE_INJECT, &mut taps)?;
    tap(&bus, topics::CORE_SPIKES, &mut taps)?;
    tap(&bus, topics::CORE_WEIGHTS, &mut taps)?;
    tap(&bus, topics::ROBOT_CMD, &mut taps)?;
    tap(&bus, topics::ROBOT_REPLY, &mut taps)?;
    tap(&bus, topics::ROBOT_POSE, &mut taps)?;
    tap(&bus, topics::ROBOT_HEALTH, &mut taps)?;
    tap(&bus, topics::MAP_UPDATE, &mut taps)?;
    tap(&bus, topics::MAP_CHECKPOINT, &mut taps)?;
    tap(&bus, topics::MAP_ACK, &mut taps)?;
    tap(&bus, topics::STATUS, &mut taps)?;
    let suffixes: Vec<&'static str> = taps.iter().map(|(s, _)| *s).collect();

    let (tx, rx) = mpsc::channel::<Item>();
    let flush_every = Duration::from_millis(args.flush_ms.max(1));
    let file = args.file.display().to_string();
    let attach_dir = args.attach_outputs.clone();
    let started = std::time::SystemTime::now();
    let write_thread = std::thread::Builder::new()
        .name("recorder-write".into())
        .spawn(move || -> anyhow::Result<u64> {
            let mut last_flush = Instant::now();
            loop {
                match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok((i, t, sent, data)) => writer.write_json_at(suffixes[i], t, sent, &data)?,
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    Err(mpsc::RecvTimeoutError::Disconnected) => break,
                }
                if last_flush.elapsed() >= flush_every {
                    writer.flush()?;
                    last_flush = Instant::now();
                }
            }
            if let Some(d) = &attach_dir {
                attach_outputs(&mut writer, d, started)?;
            }
            Ok(writer.finish()?)
        })
        .context("spawning the writer thread")?;

    svc.ready(&format!("recording to {file}"));
    let waitables: Vec<&dyn Waitable> = taps.iter().map(|(_, t)| t.waitable()).collect();
    let clock = Clock::now();
    let drain_all = |tx: &mpsc::Sender<Item>| {
        for (i, (s, t)) in taps.iter().enumerate() {
            if let Err(e) = t.drain(i, clock, tx) {
                tracing::warn!(topic = s, "receive failed: {e}");
            }
        }
    };
    while !stop.load(Ordering::Relaxed) {
        if let Err(e) = wait_any(&waitables, Duration::from_millis(100)) {
            tracing::warn!("wait failed: {e}");
            std::thread::sleep(Duration::from_millis(20));
        }
        drain_all(&tx);
    }
    svc.publish(ServiceState::Stopping, "");
    // What was published before the stop request.
    drain_all(&tx);
    drop(tx);
    let n = write_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the writer thread panicked"))??;
    tracing::info!(messages = n, file = %file, "recording finished");
    svc.publish(ServiceState::Done, &format!("{n} messages in {file}"));
    Ok(runtime::exit::OK)
}
