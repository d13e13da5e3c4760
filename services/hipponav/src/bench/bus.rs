//! `hipponav bench bus`: publish → receive latency between two processes.
//!
//! Ping-pong: this process sends a ping, a child process (this binary again,
//! `--role echo-*`) answers with a pong; the round trip is timed here with one
//! clock, so no clock sync is needed. One-way latency is reported as RTT / 2.
//!
//! * iceoryx2: `Grant`-sized messages through `bus::Bus` (loan, send, futex
//!   doorbell; the receiver blocks in `recv_timeout`), exactly the lockstep path.
//! * Zenoh: the bridge's JSON envelope over TCP loopback, peer ↔ client.
//! * zenoh-tls: the same over `tls/` with mutual TLS, user/password and the role
//!   access rules of docs/remote.md (certificates made on the fly).
//! * zenoh-spikes: throughput of spike-batch envelopes (the `core/spikes` topic),
//!   TCP and TLS, publisher → client subscriber, congestion control Block.
use super::floor;
use anyhow::{bail, Context};
use bus::zenoh::{self as bz, Wait, ZenohConfig};
use bus::{Bus, BusConfig};
use protocol::Grant;
use serde::Serialize;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct Args {
    /// Round trips measured per transport (after a warm-up).
    #[arg(long, default_value_t = 10_000)]
    samples: usize,
    /// Warm-up round trips (not measured).
    #[arg(long, default_value_t = 500)]
    warmup: usize,
    /// Also write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Only these transports: pipe and spin (the floors: a blocking pipe ping-pong
    /// and a shared-memory ping-pong with both sides spinning), iceoryx2-raw and
    /// iceoryx2-raw-local (iceoryx2 used directly, no bus, both sides spinning: the
    /// floor of iceoryx2's own per-sample path, thread-safe and single-threaded
    /// flavours), iceoryx2-blackboard (iceoryx2's blackboard, a value per key
    /// under a sequence lock, no queue: its cheapest path between processes),
    /// iceoryx2 (bus ping-pong, blocking), iceoryx2-hybrid (spin up to --spin-us, then block),
    /// direct and direct-hybrid (the same on topics with a direct lane: the
    /// waiting reader reads a ring in shared memory, no queue), direct-observed-hybrid
    /// (the same with an observer polling both topics every 2 ms, as the
    /// viewer and recorder do: the publishers then also send through iceoryx2),
    /// lockstep and lockstep-hybrid (grant → 4 spike batches + reached, the planner
    /// waiting with `bus::wait_any`), zenoh, zenoh-tls (TLS + auth + access rules),
    /// zenoh-spikes (spike throughput, TCP vs TLS), setup (what a process pays
    /// before its first message: bus node, topic services, ports), copies (bytes
    /// written into the shared-memory sample per message, measured).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "pipe,spin,iceoryx2-raw,iceoryx2-raw-local,iceoryx2-blackboard,iceoryx2,iceoryx2-hybrid,direct,direct-hybrid,direct-observed-hybrid,lockstep,lockstep-hybrid,zenoh,setup,copies"
    )]
    transports: Vec<String>,
    /// Spin budget of the hybrid modes, µs (both processes).
    #[arg(long, default_value_t = 50)]
    spin_us: u64,
    /// Spike batches sent per zenoh-spikes run.
    #[arg(long, default_value_t = 50_000)]
    spikes: usize,
    /// Internal: run as the echo child (echo-ipc, echo-zenoh).
    #[arg(long, hide = true)]
    role: Option<String>,
    /// Internal: robot id (iceoryx2) or endpoint (zenoh) of the parent.
    #[arg(long, hide = true)]
    peer: Option<String>,
}

const TIMEOUT: Duration = Duration::from_secs(10);
const STOP: u64 = u64::MAX;

#[derive(Debug, Serialize)]
struct Figures {
    transport: String,
    /// What this row is held against (`floor × factor`), when a floor was measured.
    target: Option<String>,
    target_p50_us: Option<f64>,
    samples: usize,
    rtt_p50_us: f64,
    rtt_p99_us: f64,
    rtt_max_us: f64,
    one_way_p50_us: f64,
    one_way_p99_us: f64,
}

fn figures(transport: &str, mut rtt: Vec<Duration>) -> Figures {
    rtt.sort();
    let q = |p: f64| {
        let i = ((p * rtt.len() as f64).ceil() as usize).clamp(1, rtt.len()) - 1;
        rtt[i].as_secs_f64() * 1e6
    };
    Figures {
        transport: transport.into(),
        target: None,
        target_p50_us: None,
        samples: rtt.len(),
        rtt_p50_us: q(0.50),
        rtt_p99_us: q(0.99),
        rtt_max_us: q(1.0),
        one_way_p50_us: q(0.50) / 2.0,
        one_way_p99_us: q(0.99) / 2.0,
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if let Some(role) = &args.role {
        let peer = args
            .peer
            .as_deref()
            .context("--peer is required with --role")?;
        return match role.as_str() {
            "echo-ipc" => echo_ipc(peer, false),
            "echo-ipc-direct" => echo_ipc(peer, true),
            "echo-lockstep" => echo_lockstep(peer),
            "echo-zenoh" => echo_zenoh(peer),
            "echo-pipe" => floor::echo_pipe(),
            "echo-spin" => floor::echo_spin(peer),
            "echo-raw" => floor::echo_iceoryx2_raw(peer),
            "echo-board" => floor::echo_iceoryx2_blackboard(peer),
            "sink-spikes" => sink_spikes(peer),
            r => bail!(
                "--role {r}: expected echo-ipc, echo-lockstep, echo-zenoh, echo-pipe, echo-spin, echo-raw or sink-spikes"
            ),
        };
    }
    if args.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let r = measure(args);
    if DOMAIN.get().is_some_and(|d| d.own) {
        let _ = bus::remove_domain(domain());
    }
    r
}

fn measure(args: Args) -> anyhow::Result<()> {
    let hybrid = Duration::from_micros(args.spin_us);
    let mut all = Vec::new();
    let mut rates = Vec::new();
    let mut setup = None;
    let mut copies = None;
    for t in &args.transports {
        let f = match t.as_str() {
            "setup" => {
                setup = Some(bench_setup()?);
                continue;
            }
            "copies" => {
                copies = Some(super::copies::rows());
                continue;
            }
            "pipe" => figures(
                "floor: pipe ping-pong (blocking)",
                floor::pipe(args.warmup, args.samples)?,
            ),
            "spin" => figures(
                "floor: shared memory, both spinning",
                floor::spin(args.warmup, args.samples)?,
            ),
            "iceoryx2-raw" => figures(
                "iceoryx2 itself, no bus (both spinning)",
                floor::iceoryx2_raw(args.warmup, args.samples, false)?,
            ),
            "iceoryx2-raw-local" => figures(
                "iceoryx2 itself, single-threaded flavour",
                floor::iceoryx2_raw(args.warmup, args.samples, true)?,
            ),
            "iceoryx2-blackboard" => figures(
                "iceoryx2 blackboard, no queue (both spinning)",
                floor::iceoryx2_blackboard(args.warmup, args.samples)?,
            ),
            "iceoryx2" => bench_ipc(&args, Duration::ZERO, Lanes::Queues)?,
            "iceoryx2-hybrid" => bench_ipc(&args, hybrid, Lanes::Queues)?,
            "direct" => bench_ipc(&args, Duration::ZERO, Lanes::Direct)?,
            "direct-hybrid" => bench_ipc(&args, hybrid, Lanes::Direct)?,
            "direct-observed-hybrid" => bench_ipc(&args, hybrid, Lanes::Observed)?,
            "lockstep" => bench_lockstep(&args, Duration::ZERO)?,
            "lockstep-hybrid" => bench_lockstep(&args, hybrid)?,
            "zenoh" => bench_zenoh(&args, None)?,
            "zenoh-tls" => {
                let lab = Lab::new()?;
                bench_zenoh(&args, Some(&lab))?
            }
            "zenoh-spikes" => {
                rates.push(bench_spikes(&args, None)?);
                let lab = Lab::new()?;
                rates.push(bench_spikes(&args, Some(&lab))?);
                continue;
            }
            other => bail!(
                "--transports: unknown transport {other:?} (expected pipe, spin, iceoryx2-raw, \
                 iceoryx2-raw-local, iceoryx2-blackboard, iceoryx2, iceoryx2-hybrid, direct, direct-hybrid, direct-observed-hybrid, lockstep, lockstep-hybrid, zenoh, zenoh-tls, zenoh-spikes, setup, copies)"
            ),
        };
        all.push(f);
    }
    print_table(&mut all);
    if !rates.is_empty() {
        println!(
            "\n{:<34} {:>8} {:>12} {:>12} {:>10}",
            "spike throughput (2 processes)", "batches", "msgs/s", "MB/s", "received"
        );
        for r in &rates {
            println!(
                "{:<34} {:>8} {:>12.0} {:>12.2} {:>10}",
                r.transport, r.sent, r.msgs_per_s, r.mb_per_s, r.received
            );
        }
    }
    if let Some(s) = &setup {
        println!(
            "\n{:<58} {:>10} {:>10}",
            "setup cost (one process, 20 times each)", "p50 µs", "max µs"
        );
        for (what, p50, max) in s {
            println!("{what:<58} {p50:>10.0} {max:>10.0}");
        }
    }
    if let Some(c) = &copies {
        println!(
            "\n{:<34} {:>10} {:>22}",
            "bytes into the sample per message", "send(&m)", "send_in_place (measured)"
        );
        for (what, size, written) in c {
            println!("{what:<34} {size:>10} {written:>22}");
        }
    }
    if let Some(path) = &args.json {
        let copies: Vec<_> = copies
            .iter()
            .flatten()
            .map(|(w, s, n)| serde_json::json!({"message": w, "size_of": s, "written_in_place": n}))
            .collect();
        let setup: Vec<_> = setup
            .iter()
            .flatten()
            .map(|(w, p50, max)| serde_json::json!({"what": w, "p50_us": p50, "max_us": max}))
            .collect();
        let doc = serde_json::json!({ "bench": "bus", "spin_us": args.spin_us, "results": all, "throughput": rates, "setup": setup, "copies": copies });
        std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The goals of the bus work, against the floors measured in the same run:
/// blocking receive within 2× the pipe wake-up, hybrid within 3× the spin floor.
fn print_table(all: &mut [Figures]) {
    if all.is_empty() {
        return;
    }
    let floor = |name: &str| {
        all.iter()
            .find(|f| f.transport.starts_with(name))
            .map(|f| f.rtt_p50_us)
    };
    let (pipe, spin) = (floor("floor: pipe"), floor("floor: shared"));
    for f in all.iter_mut() {
        let (label, floor, factor) = if f.transport.starts_with("iceoryx2 (blocking") {
            ("2× pipe", pipe, 2.0)
        } else if f.transport.starts_with("iceoryx2 (hybrid") {
            ("3× spin", spin, 3.0)
        } else {
            continue;
        };
        if let Some(fl) = floor {
            f.target = Some(label.into());
            f.target_p50_us = Some(fl * factor);
        }
    }
    println!(
        "{:<58} {:>8} {:>11} {:>11} {:>11} {:>12} {:>9} {:>16}",
        "transport (2 processes)",
        "samples",
        "rtt p50 µs",
        "rtt p99 µs",
        "rtt max µs",
        "1-way p50 µs",
        "target",
        "target p50 µs"
    );
    for f in all.iter() {
        let (t, tp) = match (&f.target, f.target_p50_us) {
            (Some(t), Some(v)) => {
                let verdict = if f.rtt_p50_us <= v { "met" } else { "MISSED" };
                (t.clone(), format!("{v:.2} {verdict}"))
            }
            _ => ("-".into(), "-".into()),
        };
        println!(
            "{:<58} {:>8} {:>11.2} {:>11.2} {:>11.1} {:>12.2} {:>9} {:>16}",
            f.transport,
            f.samples,
            f.rtt_p50_us,
            f.rtt_p99_us,
            f.rtt_max_us,
            f.one_way_p50_us,
            t,
            tp
        );
    }
}

fn spawn_echo(
    role: &str,
    peer: &str,
    spin: Duration,
) -> anyhow::Result<(Child, BufReader<std::process::ChildStdout>)> {
    let exe = std::env::current_exe().context("locating the hipponav executable")?;
    let mut child = Command::new(exe)
        .args(["bench", "bus", "--role", role, "--peer", peer])
        // The echo side waits the same way as this side, in the same domain.
        .env("HIPPONAV_BUS_SPIN_US", spin.as_micros().to_string())
        .env("HIPPONAV_BUS_PREFIX", domain())
        .stdout(Stdio::piped())
        .spawn()
        .context("spawning the echo process")?;
    let mut out = BufReader::new(child.stdout.take().context("child stdout")?);
    let mut line = String::new();
    loop {
        line.clear();
        if out.read_line(&mut line)? == 0 {
            let st = child.wait()?;
            bail!("echo process ({role}) exited before READY: {st}");
        }
        if line.trim() == "READY" {
            return Ok((child, out));
        }
    }
}

fn ping(seq: u64) -> Grant {
    Grant {
        seq,
        until: seq,
        ..Default::default()
    }
}

fn config(spin: Duration) -> BusConfig {
    BusConfig {
        spin,
        prefix: Some(domain().to_string()),
        ..BusConfig::default()
    }
}

/// The bench's own bus domain, shared with its echo processes and removed at
/// the end (its direct lanes and iceoryx2 files are per topic, and the
/// topics are per run).
fn domain() -> &'static str {
    &DOMAIN
        .get_or_init(|| match std::env::var("HIPPONAV_BUS_PREFIX") {
            Ok(p) if !p.is_empty() => Domain {
                prefix: p,
                own: false,
            },
            _ => Domain {
                prefix: bus::fresh_prefix("hnbenchbus"),
                own: true,
            },
        })
        .prefix
}

/// [`domain`]: the prefix, and whether the bench made it (and so removes it).
struct Domain {
    prefix: String,
    own: bool,
}

static DOMAIN: std::sync::OnceLock<Domain> = std::sync::OnceLock::new();

fn mode(spin: Duration) -> String {
    if spin.is_zero() {
        "blocking".into()
    } else {
        format!("hybrid {} µs", spin.as_micros())
    }
}

/// How the ping-pong topics deliver.
#[derive(Clone, Copy, PartialEq)]
enum Lanes {
    /// A queue per subscriber (iceoryx2 publish-subscribe).
    Queues,
    /// Direct lanes for the two waiting readers, nobody else.
    Direct,
    /// Direct lanes plus an observer thread polling both topics' queues.
    Observed,
}

fn bench_ipc(args: &Args, spin: Duration, lanes: Lanes) -> anyhow::Result<Figures> {
    let robot = format!("bench{}{}", std::process::id(), lanes as u8);
    let direct = lanes != Lanes::Queues;
    let bus = Bus::iceoryx2_with(&robot, "bench-bus", config(spin))?;
    let ping_topic = format!("hipponav/{robot}/bench/ping");
    let pong_topic = format!("hipponav/{robot}/bench/pong");
    let tx = bus.publisher_as::<Grant>(&ping_topic, direct)?;
    let rx = bus.subscriber_as::<Grant>(&pong_topic, direct)?;
    if direct != rx.is_direct() {
        bail!("the pong subscriber did not get the direct lane");
    }
    let observer = (lanes == Lanes::Observed)
        .then(|| -> anyhow::Result<_> {
            let obs = Bus::iceoryx2_with(
                &robot,
                "bench-bus-observer",
                BusConfig {
                    poll: Some(bus::OBSERVER_POLL),
                    ..config(spin)
                },
            )?;
            let a = obs.subscriber_as::<Grant>(&ping_topic, true)?;
            let b = obs.subscriber_as::<Grant>(&pong_topic, true)?;
            Ok((a, b))
        })
        .transpose()?;
    let echo = if direct {
        "echo-ipc-direct"
    } else {
        "echo-ipc"
    };
    let (mut child, _out) = spawn_echo(echo, &robot, spin)?;
    if !tx.wait_for_subscribers(1 + usize::from(observer.is_some()), TIMEOUT) {
        bail!("the echo process did not subscribe");
    }
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let watcher = observer
            .as_ref()
            .map(|(a, b)| s.spawn(|| observe(a, b, &stop)));
        let r = ping_pong(args, &tx, &rx, &mut child, spin, lanes);
        stop.store(true, Ordering::Relaxed);
        if let Some(w) = watcher {
            let seen = w
                .join()
                .map_err(|_| anyhow::anyhow!("the observer thread panicked"))??;
            if seen == 0 {
                bail!("the observer got nothing");
            }
        }
        r
    })
}

/// An observer as a launch has them: drains both topics every poll period
/// until `stop`; how many messages it got.
fn observe(
    a: &bus::Subscriber<Grant>,
    b: &bus::Subscriber<Grant>,
    stop: &AtomicBool,
) -> Result<usize, bus::BusError> {
    let (mut got, mut seen) = (Vec::new(), 0);
    while !stop.load(Ordering::Relaxed) {
        bus::wait_any(&[a, b], bus::OBSERVER_POLL)?;
        got.clear();
        seen += a.drain_into(&mut got)? + b.drain_into(&mut got)?;
    }
    Ok(seen)
}

fn ping_pong(
    args: &Args,
    tx: &bus::Publisher<Grant>,
    rx: &bus::Subscriber<Grant>,
    child: &mut Child,
    spin: Duration,
    lanes: Lanes,
) -> anyhow::Result<Figures> {
    let mut rtt = Vec::with_capacity(args.samples);
    for i in 0..(args.warmup + args.samples) as u64 {
        let t0 = Instant::now();
        tx.send(&ping(i))?;
        match rx.recv_timeout(TIMEOUT)? {
            Some(p) if p.seq == i => {}
            Some(p) => bail!("iceoryx2: pong {} for ping {i}", p.seq),
            None => bail!("iceoryx2: no pong for ping {i}"),
        }
        if i as usize >= args.warmup {
            rtt.push(t0.elapsed());
        }
    }
    tx.send(&ping(STOP))?;
    child.wait()?;
    let how = match lanes {
        Lanes::Queues => "",
        Lanes::Direct => ", direct lane",
        Lanes::Observed => ", direct lane + observer",
    };
    Ok(figures(
        &format!("iceoryx2 ({}{how}, Grant 24 B)", mode(spin)),
        rtt,
    ))
}

/// Where a service's start-up goes before its first message: every row is a
/// step a real service takes (a node, then a publish-subscribe service
/// per topic it creates or opens, then its ports), and a process that
/// only execs and exits for comparison.
fn bench_setup() -> anyhow::Result<Vec<(String, f64, f64)>> {
    const N: usize = 20;
    let mut rows: Vec<(String, Vec<Duration>)> = [
        "spawn → exit of a process (`true`)",
        "bus node (iceoryx2 node, dead-node cleanup)",
        "publisher, new topic (creates its service)",
        "subscriber, same topic (opens its service)",
        "publisher, existing topic, second node",
        "drop: subscriber (connected to 2 publishers)",
        "drop: publisher (its subscriber dropped before)",
        "drop: the last publisher (removes the service)",
        "drop: bus node",
    ]
    .iter()
    .map(|w| (w.to_string(), Vec::new()))
    .collect();
    let prefix = format!("hnsetup{}_", std::process::id());
    let cfg = BusConfig {
        prefix: Some(prefix.clone()),
        ..BusConfig::default()
    };
    // Runs `f`, adding its time to row `k`.
    fn timed<R>(rows: &mut [(String, Vec<Duration>)], k: usize, f: impl FnOnce() -> R) -> R {
        let t = Instant::now();
        let r = f();
        rows[k].1.push(t.elapsed());
        r
    }
    for i in 0..N {
        timed(&mut rows, 0, || Command::new("true").status()).context("running `true`")?;
        let a = timed(&mut rows, 1, || {
            Bus::iceoryx2_with("setup", &format!("setup-a{i}"), cfg.clone())
        })?;
        let topic = format!("hipponav/setup/bench/t{i}");
        let p = timed(&mut rows, 2, || a.publisher_named::<Grant>(&topic))?;
        let b = Bus::iceoryx2_with("setup", &format!("setup-b{i}"), cfg.clone())?;
        let s = timed(&mut rows, 3, || b.subscriber_named::<Grant>(&topic))?;
        let p2 = timed(&mut rows, 4, || b.publisher_named::<Grant>(&topic))?;
        // Connected: the subscriber has received from both publishers, as at the
        // end of a run.
        p.send(&Grant::default())?;
        p2.send(&Grant::default())?;
        while s.try_recv()?.is_some() {}
        timed(&mut rows, 5, || drop(s));
        timed(&mut rows, 6, || drop(p2));
        timed(&mut rows, 7, || drop(p));
        timed(&mut rows, 8, || drop(a));
        drop(b);
    }
    // Its own domain: leave nothing behind (leftovers slow every later node).
    let _ = bus::remove_domain(&prefix);
    Ok(rows
        .into_iter()
        .map(|(w, mut v)| {
            v.sort();
            let us = |d: Duration| d.as_secs_f64() * 1e6;
            (w, us(v[v.len() / 2]), us(v[v.len() - 1]))
        })
        .collect())
}

fn echo_ipc(robot: &str, direct: bool) -> anyhow::Result<()> {
    let bus = Bus::iceoryx2_with(robot, "bench-bus-echo", BusConfig::default())?;
    let rx = bus.subscriber_as::<Grant>(&format!("hipponav/{robot}/bench/ping"), direct)?;
    let tx = bus.publisher_as::<Grant>(&format!("hipponav/{robot}/bench/pong"), direct)?;
    if direct != rx.is_direct() {
        bail!("the ping subscriber did not get the direct lane");
    }
    println!("READY");
    loop {
        let Some(p) = rx.recv_timeout(Duration::from_secs(60))? else {
            bail!("no ping for 60 s")
        };
        if p.seq == STOP {
            return Ok(());
        }
        tx.send(&p)?;
    }
}

const LOCKSTEP_BATCHES: u32 = 4;

fn bench_lockstep(args: &Args, spin: Duration) -> anyhow::Result<Figures> {
    use protocol::topics;
    let robot = format!("benchls{}", std::process::id());
    let bus = Bus::iceoryx2_with(&robot, "bench-lockstep", config(spin))?;
    let grant = bus.publisher(topics::CORE_GRANT)?;
    let spikes = bus.subscriber(topics::CORE_SPIKES)?;
    let reached = bus.subscriber(topics::CORE_REACHED)?;
    let (mut child, _out) = spawn_echo("echo-lockstep", &robot, spin)?;
    if !grant.wait_for_subscribers(1, TIMEOUT) {
        bail!("the lockstep echo process did not subscribe");
    }
    let mut rtt = Vec::with_capacity(args.samples);
    let mut batch = Vec::new();
    for i in 0..(args.warmup + args.samples) as u64 {
        let t0 = Instant::now();
        grant.send(&Grant {
            seq: i + 1,
            until: (i + 1) * 63,
            ..Default::default()
        })?;
        batch.clear();
        // The planner's pattern: drain spikes on every wake-up (waiting on reached
        // alone could let a full spike queue block the core), and once reached is
        // in, drain again: every spike ≤ T was queued before it.
        let r = loop {
            if !bus::wait_any(&[&spikes, &reached], TIMEOUT)? {
                bail!("lockstep: no reached for grant {}", i + 1);
            }
            if let Some(r) = reached.try_recv()? {
                spikes.drain_into(&mut batch)?;
                break r;
            }
            spikes.drain_into(&mut batch)?;
        };
        if r.seq != i + 1 || batch.len() != LOCKSTEP_BATCHES as usize {
            bail!(
                "lockstep: grant {} got reached {} with {} batches",
                i + 1,
                r.seq,
                batch.len()
            );
        }
        if i as usize >= args.warmup {
            rtt.push(t0.elapsed());
        }
    }
    grant.send(&Grant {
        seq: STOP,
        until: STOP,
        ..Default::default()
    })?;
    child.wait()?;
    Ok(figures(
        &format!("lockstep grant→4 spikes+reached ({})", mode(spin)),
        rtt,
    ))
}

fn echo_lockstep(robot: &str) -> anyhow::Result<()> {
    use protocol::{topics, Population, Reached, SpikeBatch};
    let bus = Bus::iceoryx2_with(robot, "bench-lockstep-core", BusConfig::default())?;
    let grants = bus.subscriber(topics::CORE_GRANT)?;
    let spikes = bus.publisher(topics::CORE_SPIKES)?;
    let reached = bus.publisher(topics::CORE_REACHED)?;
    println!("READY");
    let mut batches = 0;
    loop {
        let Some(g) = grants.recv_timeout(Duration::from_secs(60))? else {
            bail!("no grant for 60 s")
        };
        if g.seq == STOP {
            return Ok(());
        }
        for k in 0..LOCKSTEP_BATCHES {
            let mut b = SpikeBatch::new(g.until, Population::Ol);
            b.neurons.extend_from_slice(&[k, k + 10, k + 20])?;
            spikes.send(&b)?;
            batches += 1;
        }
        reached.send(&Reached {
            seq: g.seq,
            tick: g.until,
            batches,
            max_late_us: 0,
        })?;
    }
}

fn free_endpoint() -> anyhow::Result<String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(format!("tcp/127.0.0.1:{}", l.local_addr()?.port()))
}

/// Certificates and users for the zenoh-tls runs, in a fresh temporary directory
/// (removed on drop).
struct Lab {
    dir: PathBuf,
}

impl Lab {
    fn new() -> anyhow::Result<Lab> {
        let dir = std::env::temp_dir().join(format!(
            "hipponav-bench-tls-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos())
        ));
        let _ = std::fs::remove_dir_all(&dir);
        bz::secure::write_lab_certs(&dir, &["localhost".into(), "127.0.0.1".into()], "bench")?;
        std::fs::write(dir.join("users.txt"), "bench:bench-pw\n")?;
        std::fs::write(dir.join("bench.cred"), "bench:bench-pw\n")?;
        Ok(Lab { dir })
    }

    /// The listening side: TLS with client certificates, users, and the role
    /// rules for robot `bench` (the client is an operator: its pongs are puts
    /// on `hipponav/bench/robot/cmd`, the one key a remote may put).
    fn server(&self, ep: &str) -> ZenohConfig {
        let d = &self.dir;
        let mut roles = std::collections::BTreeMap::new();
        roles.insert("operator".to_string(), vec!["bench".to_string()]);
        ZenohConfig {
            listen: vec![ep.to_string()],
            security: bz::Security {
                tls: Some(bz::Tls {
                    cert: Some(d.join("server.pem")),
                    key: Some(d.join("server.key")),
                    ca: Some(d.join("ca.pem")),
                    mutual: true,
                }),
                users_file: Some(d.join("users.txt")),
                roles,
                robot: "bench".into(),
                ..Default::default()
            },
            ..ZenohConfig::default()
        }
    }
}

impl Drop for Lab {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The child's client session: `ENDPOINT` or `ENDPOINT,CERTDIR` (TLS).
fn client_session(peer: &str) -> anyhow::Result<bz::Session> {
    let cfg = match peer.split_once(',') {
        None => ZenohConfig::client_of(peer),
        Some((ep, dir)) => {
            let d = Path::new(dir);
            ZenohConfig::secure_client_of(
                ep,
                Some(&d.join("ca.pem")),
                Some((&d.join("client.pem"), &d.join("client.key"))),
                Some(&d.join("bench.cred")),
            )
        }
    };
    Ok(cfg.open()?)
}

fn endpoint_for(lab: Option<&Lab>) -> anyhow::Result<(String, String, ZenohConfig)> {
    let ep = free_endpoint()?;
    Ok(match lab {
        None => (
            ep.clone(),
            ep.clone(),
            ZenohConfig {
                listen: vec![ep],
                ..ZenohConfig::default()
            },
        ),
        Some(l) => {
            let ep = ep.replacen("tcp/", "tls/", 1);
            (
                ep.clone(),
                format!("{ep},{}", l.dir.display()),
                l.server(&ep),
            )
        }
    })
}

/// Pong key: in the TLS run the operator's one permitted put (see [`Lab::server`]).
fn pong_key(tls: bool) -> &'static str {
    if tls {
        "hipponav/bench/robot/cmd"
    } else {
        "hipponav/bench/pong"
    }
}

fn bench_zenoh(args: &Args, lab: Option<&Lab>) -> anyhow::Result<Figures> {
    let (_ep, peer, cfg) = endpoint_for(lab)?;
    let session = cfg.open()?;
    let tx = session
        .declare_publisher("hipponav/bench/ping")
        .encoding(bz::api::bytes::Encoding::APPLICATION_JSON)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh publisher: {e}"))?;
    let rx = session
        .declare_subscriber(pong_key(lab.is_some()))
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (mut child, _out) = spawn_echo("echo-zenoh", &peer, Duration::ZERO)?;
    let put = |seq: u64| -> anyhow::Result<()> {
        tx.put(bz::encode("bench/ping", &ping(seq))?)
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh put: {e}"))
    };
    let recv = |timeout: Duration| -> anyhow::Result<Option<u64>> {
        match rx
            .recv_timeout(timeout)
            .map_err(|e| anyhow::anyhow!("zenoh recv: {e}"))?
        {
            Some(s) => Ok(Some(
                bz::decode::<Grant>("bench/pong", &s.payload().to_bytes())?.seq,
            )),
            None => Ok(None),
        }
    };
    // Declarations propagate asynchronously: ping until the first pong comes back.
    let t0 = Instant::now();
    let mut seq = 0u64;
    loop {
        put(seq)?;
        if recv(Duration::from_millis(50))?.is_some() {
            break;
        }
        seq += 1;
        if t0.elapsed() > TIMEOUT {
            bail!("zenoh: the echo process never answered");
        }
    }
    while recv(Duration::from_millis(50))?.is_some() {}
    let mut rtt = Vec::with_capacity(args.samples);
    for i in 0..(args.warmup + args.samples) as u64 {
        let seq = 1_000_000 + i;
        let t0 = Instant::now();
        put(seq)?;
        match recv(TIMEOUT)? {
            Some(s) if s == seq => {}
            Some(s) => bail!("zenoh: pong {s} for ping {seq}"),
            None => bail!("zenoh: no pong for ping {seq}"),
        }
        if i as usize >= args.warmup {
            rtt.push(t0.elapsed());
        }
    }
    put(STOP)?;
    child.wait()?;
    let name = if lab.is_some() {
        "zenoh tls+mtls+auth+acl (JSON)"
    } else {
        "zenoh tcp loopback (JSON)"
    };
    Ok(figures(name, rtt))
}

fn echo_zenoh(peer: &str) -> anyhow::Result<()> {
    let session = client_session(peer)?;
    let tx = session
        .declare_publisher(pong_key(peer.contains(',')))
        .encoding(bz::api::bytes::Encoding::APPLICATION_JSON)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let rx = session
        .declare_subscriber("hipponav/bench/ping")
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("READY");
    loop {
        let Some(s) = rx
            .recv_timeout(Duration::from_secs(60))
            .map_err(|e| anyhow::anyhow!("{e}"))?
        else {
            bail!("no ping for 60 s")
        };
        let p: Grant = bz::decode("bench/ping", &s.payload().to_bytes())?;
        if p.seq == STOP {
            return Ok(());
        }
        tx.put(bz::encode("bench/pong", &p)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
}

#[derive(Debug, Serialize)]
struct Rate {
    transport: String,
    sent: usize,
    received: u64,
    msgs_per_s: f64,
    mb_per_s: f64,
}

const SPIKES_KEY: &str = "hipponav/bench/core/spikes";

/// Spike batches (8 neurons, the bridge's JSON envelope) as fast as congestion
/// control Block lets them go; the child counts them and reports count and time
/// between its first and last sample.
fn bench_spikes(args: &Args, lab: Option<&Lab>) -> anyhow::Result<Rate> {
    use protocol::{Population, SpikeBatch};
    let (_ep, peer, cfg) = endpoint_for(lab)?;
    let session = cfg.open()?;
    let tx = session
        .declare_publisher(SPIKES_KEY)
        .encoding(bz::api::bytes::Encoding::APPLICATION_JSON)
        .congestion_control(bz::api::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh publisher: {e}"))?;
    let (mut child, mut out) = spawn_echo("sink-spikes", &peer, Duration::ZERO)?;
    let batch = |tick: u64| -> anyhow::Result<Vec<u8>> {
        let mut b = SpikeBatch::new(tick, Population::PpcOut);
        b.neurons
            .extend_from_slice(&[3, 17, 42, 77, 101, 250, 311, 500])?;
        Ok(bz::encode("core/spikes", &b)?)
    };
    // Until the child's subscription is known here (it prints SEEN on its first sample).
    let t0 = Instant::now();
    let mut line = String::new();
    let (lines_tx, lines_rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        while out.read_line(&mut line).is_ok_and(|n| n > 0) {
            let _ = lines_tx.send(line.trim().to_string());
            line.clear();
        }
    });
    loop {
        tx.put(batch(u64::MAX - 1)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        if let Ok(l) = lines_rx.recv_timeout(Duration::from_millis(50)) {
            if l == "SEEN" {
                break;
            }
        }
        if t0.elapsed() > TIMEOUT {
            bail!("zenoh-spikes: the sink never received a sample");
        }
    }
    let bytes = batch(0)?.len();
    for i in 0..args.spikes as u64 {
        tx.put(batch(i)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    tx.put(batch(STOP)?)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let done = loop {
        let l = lines_rx
            .recv_timeout(Duration::from_secs(30))
            .context("zenoh-spikes: no result from the sink")?;
        if let Some(r) = l.strip_prefix("DONE ") {
            break r.to_string();
        }
    };
    child.wait()?;
    let mut it = done
        .split_whitespace()
        .map(|x| x.parse::<f64>().unwrap_or(0.0));
    let (n, us) = (it.next().unwrap_or(0.0), it.next().unwrap_or(0.0).max(1.0));
    Ok(Rate {
        transport: if lab.is_some() {
            "spikes zenoh tls+mtls+auth+acl".into()
        } else {
            "spikes zenoh tcp".into()
        },
        sent: args.spikes,
        received: n as u64,
        msgs_per_s: n / (us / 1e6),
        mb_per_s: n * bytes as f64 / us,
    })
}

fn sink_spikes(peer: &str) -> anyhow::Result<()> {
    use protocol::SpikeBatch;
    use std::io::Write;
    let session = client_session(peer)?;
    let rx = session
        .declare_subscriber(SPIKES_KEY)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("READY");
    let mut seen = false;
    let mut first = None;
    let mut n = 0u64;
    loop {
        let Some(s) = rx
            .recv_timeout(Duration::from_secs(60))
            .map_err(|e| anyhow::anyhow!("{e}"))?
        else {
            bail!("no spikes for 60 s")
        };
        let b: SpikeBatch = bz::decode("core/spikes", &s.payload().to_bytes())?;
        if !seen {
            seen = true;
            println!("SEEN");
            std::io::stdout().flush()?;
        }
        if b.tick == STOP {
            let us = first.map_or(0, |t: Instant| t.elapsed().as_micros());
            println!("DONE {n} {us}");
            return Ok(());
        }
        if b.tick == u64::MAX - 1 {
            continue;
        }
        first.get_or_insert_with(Instant::now);
        n += 1;
    }
}
