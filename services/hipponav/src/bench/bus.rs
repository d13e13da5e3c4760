//! `hipponav bench bus`: publish → receive latency between two processes.
//!
//! Ping-pong: this process sends a ping, a child process (this binary again,
//! `--role echo-*`) answers with a pong; the round trip is timed here with one
//! clock, so no clock sync is needed. One-way latency is reported as RTT / 2.
//!
//! * iceoryx2: `Grant`-sized messages through `bus::Bus` (loan, send, event
//!   notify; the receiver blocks in `recv_timeout`), exactly the lockstep path.
//! * Zenoh: the bridge's JSON envelope over TCP loopback, peer ↔ client.
use super::floor;
use anyhow::{bail, Context};
use bus::zenoh::{self as bz, Wait, ZenohConfig};
use bus::{Bus, BusConfig};
use protocol::Grant;
use serde::Serialize;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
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
    /// and a shared-memory ping-pong with both sides spinning), iceoryx2 (bus
    /// ping-pong, blocking), iceoryx2-hybrid (spin up to --spin-us, then block),
    /// lockstep and lockstep-hybrid (grant → 4 spike batches + reached, the planner
    /// waiting with `bus::wait_any`), zenoh.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "pipe,spin,iceoryx2,iceoryx2-hybrid,lockstep,lockstep-hybrid,zenoh"
    )]
    transports: Vec<String>,
    /// Spin budget of the hybrid modes, µs (both processes).
    #[arg(long, default_value_t = 50)]
    spin_us: u64,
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
            "echo-ipc" => echo_ipc(peer),
            "echo-lockstep" => echo_lockstep(peer),
            "echo-zenoh" => echo_zenoh(peer),
            "echo-pipe" => floor::echo_pipe(),
            "echo-spin" => floor::echo_spin(peer),
            r => bail!(
                "--role {r}: expected echo-ipc, echo-lockstep, echo-zenoh, echo-pipe or echo-spin"
            ),
        };
    }
    if args.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let hybrid = Duration::from_micros(args.spin_us);
    let mut all = Vec::new();
    for t in &args.transports {
        let f = match t.as_str() {
            "pipe" => figures(
                "floor: pipe ping-pong (blocking)",
                floor::pipe(args.warmup, args.samples)?,
            ),
            "spin" => figures(
                "floor: shared memory, both spinning",
                floor::spin(args.warmup, args.samples)?,
            ),
            "iceoryx2" => bench_ipc(&args, Duration::ZERO)?,
            "iceoryx2-hybrid" => bench_ipc(&args, hybrid)?,
            "lockstep" => bench_lockstep(&args, Duration::ZERO)?,
            "lockstep-hybrid" => bench_lockstep(&args, hybrid)?,
            "zenoh" => bench_zenoh(&args)?,
            other => bail!(
                "--transports: unknown transport {other:?} (expected pipe, spin, iceoryx2, \
                 iceoryx2-hybrid, lockstep, lockstep-hybrid, zenoh)"
            ),
        };
        all.push(f);
    }
    print_table(&mut all);
    if let Some(path) = &args.json {
        let doc = serde_json::json!({ "bench": "bus", "spin_us": args.spin_us, "results": all });
        std::fs::write(path, serde_json::to_string_pretty(&doc)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The goals of the bus work, against the floors measured in the same run:
/// blocking receive within 2× the pipe wake-up, hybrid within 3× the spin floor.
fn print_table(all: &mut [Figures]) {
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
        "{:<40} {:>8} {:>11} {:>11} {:>11} {:>12} {:>9} {:>16}",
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
            "{:<40} {:>8} {:>11.2} {:>11.2} {:>11.1} {:>12.2} {:>9} {:>16}",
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
        // The echo side waits the same way as this side.
        .env("HIPPONAV_BUS_SPIN_US", spin.as_micros().to_string())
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
        ..BusConfig::default()
    }
}

fn mode(spin: Duration) -> String {
    if spin.is_zero() {
        "blocking".into()
    } else {
        format!("hybrid {} µs", spin.as_micros())
    }
}

fn bench_ipc(args: &Args, spin: Duration) -> anyhow::Result<Figures> {
    let robot = format!("bench{}", std::process::id());
    let bus = Bus::iceoryx2_with(&robot, "bench-bus", config(spin))?;
    let tx = bus.publisher_named::<Grant>(&format!("hipponav/{robot}/bench/ping"))?;
    let rx = bus.subscriber_named::<Grant>(&format!("hipponav/{robot}/bench/pong"))?;
    let (mut child, _out) = spawn_echo("echo-ipc", &robot, spin)?;
    if !tx.wait_for_subscribers(1, TIMEOUT) {
        bail!("the echo process did not subscribe");
    }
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
    Ok(figures(
        &format!("iceoryx2 ({}, Grant 24 B)", mode(spin)),
        rtt,
    ))
}

fn echo_ipc(robot: &str) -> anyhow::Result<()> {
    let bus = Bus::iceoryx2_with(robot, "bench-bus-echo", BusConfig::default())?;
    let rx = bus.subscriber_named::<Grant>(&format!("hipponav/{robot}/bench/ping"))?;
    let tx = bus.publisher_named::<Grant>(&format!("hipponav/{robot}/bench/pong"))?;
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

fn bench_zenoh(args: &Args) -> anyhow::Result<Figures> {
    let ep = free_endpoint()?;
    let session = ZenohConfig {
        listen: vec![ep.clone()],
        ..ZenohConfig::default()
    }
    .open()?;
    let tx = session
        .declare_publisher("hipponav/bench/ping")
        .encoding(bz::api::bytes::Encoding::APPLICATION_JSON)
        .wait()
        .map_err(|e| anyhow::anyhow!("zenoh publisher: {e}"))?;
    let rx = session
        .declare_subscriber("hipponav/bench/pong")
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (mut child, _out) = spawn_echo("echo-zenoh", &ep, Duration::ZERO)?;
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
    Ok(figures("zenoh tcp loopback (JSON)", rtt))
}

fn echo_zenoh(ep: &str) -> anyhow::Result<()> {
    let session = ZenohConfig::client_of(ep).open()?;
    let tx = session
        .declare_publisher("hipponav/bench/pong")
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
