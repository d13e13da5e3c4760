//! The two floors `bench bus` compares the bus with, measured between the same
//! two kinds of processes (this binary and a child of it):
//!
//! * **pipe**: 8 bytes each way over a pair of pipes, both sides blocked in
//!   `read`: the cheapest kernel wake-up of a sleeping process.
//! * **spin**: two 64-bit counters on separate cache lines of a shared-memory
//!   mapping, both sides spinning: the cost of moving a cache line between cores.
//! * **iceoryx2, used directly** (`iceoryx2-raw`, `iceoryx2-raw-local`): two
//!   publish-subscribe services, both sides spinning on `receive`, without
//!   hipponav's bus around it (no sleepers board, no seats, no send retries):
//!   what iceoryx2's own per-sample path costs (loan, send, receive, release),
//!   for its thread-safe flavour (the bus's) and its single-threaded one.
//! * **iceoryx2's blackboard** (`iceoryx2-blackboard`): two blackboards, one
//!   written by each side, both sides spinning on the other's entry: a value
//!   under a sequence lock, no queue, no sample to release.
//!
//! And the floor `bench realtime` compares the core's tick lateness with:
//!
//! * **pacing**: a bare 1 ms pacing loop on one thread, nothing else in it.
use anyhow::{bail, Context};
use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

pub const STOP: u64 = u64::MAX;

/// A bare 1 ms pacing loop (the core's wait, [`clock::sleep_until`]) run for `ticks` ticks on a thread of its own at
/// `sched`, polling the last `spin` before each tick: the floor a paced service
/// cannot beat on this machine (what is left is the kernel's and the
/// hypervisor's). Lateness of each tick start, µs.
pub fn pacing(
    ticks: u64,
    sched: Option<runtime::placement::Sched>,
    spin: Duration,
) -> std::io::Result<clock::Lateness> {
    std::thread::spawn(move || {
        if let Some(s) = sched {
            runtime::placement::set_this_thread(s)?;
        }
        let mut l = clock::Lateness::default();
        let start = Instant::now();
        for k in 1..=ticks {
            let due = start + Duration::from_millis(k);
            clock::sleep_until(due, spin);
            l.record(due.elapsed().as_micros() as u64);
        }
        Ok(l)
    })
    .join()
    .map_err(|_| std::io::Error::other("the pacing floor's thread panicked"))?
}

fn exe() -> anyhow::Result<std::path::PathBuf> {
    std::env::current_exe().context("locating the hipponav executable")
}

/// Pipe ping-pong: parent → child stdin, child stdout → parent.
pub fn pipe(warmup: usize, samples: usize) -> anyhow::Result<Vec<Duration>> {
    let mut child = Command::new(exe()?)
        .args(["bench", "bus", "--role", "echo-pipe", "--peer", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .context("spawning the pipe echo process")?;
    let mut tx = child.stdin.take().context("child stdin")?;
    let mut rx = child.stdout.take().context("child stdout")?;
    let mut rtt = Vec::with_capacity(samples);
    let mut buf = [0u8; 8];
    for i in 0..(warmup + samples) as u64 {
        let t0 = Instant::now();
        tx.write_all(&i.to_le_bytes())?;
        rx.read_exact(&mut buf)
            .context("pipe echo process stopped answering")?;
        if u64::from_le_bytes(buf) != i {
            bail!("pipe: pong {} for ping {i}", u64::from_le_bytes(buf));
        }
        if i as usize >= warmup {
            rtt.push(t0.elapsed());
        }
    }
    tx.write_all(&STOP.to_le_bytes())?;
    drop(tx);
    child.wait()?;
    Ok(rtt)
}

pub fn echo_pipe() -> anyhow::Result<()> {
    let mut rx = std::io::stdin().lock();
    let mut tx = std::io::stdout().lock();
    let mut buf = [0u8; 8];
    loop {
        if rx.read_exact(&mut buf).is_err() {
            return Ok(()); // parent gone
        }
        if u64::from_le_bytes(buf) == STOP {
            return Ok(());
        }
        tx.write_all(&buf)?;
        tx.flush()?;
    }
}

/// Two counters 128 bytes apart (no false sharing, even with adjacent-line prefetch).
const PING: usize = 0;
const PONG: usize = 16;
const MAP_LEN: usize = 4096;

/// A shared-memory file in /dev/shm, mapped read-write; the owner removes it.
struct Shm {
    file: bus::shm::SharedFile,
    path: std::path::PathBuf,
    owner: bool,
}

impl Shm {
    fn open(path: &std::path::Path, create: bool) -> anyhow::Result<Self> {
        if create {
            // A fresh file: a leftover of an earlier run must not hold counters.
            let _ = std::fs::remove_file(path);
        }
        Ok(Self {
            file: bus::shm::SharedFile::open(path, MAP_LEN, create)?,
            path: path.to_path_buf(),
            owner: create,
        })
    }

    fn at(&self, i: usize) -> &AtomicU64 {
        assert!(i < MAP_LEN / 8);
        // SAFETY: i < MAP_LEN / 8, the mapping is page-aligned and lives as long as self;
        // AtomicU64 has the layout of u64 and the file starts zeroed.
        unsafe { &*self.file.ptr().cast::<AtomicU64>().add(i) }
    }
}

impl Drop for Shm {
    fn drop(&mut self) {
        if self.owner {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

fn spin_until(a: &AtomicU64, want: u64, give_up: Instant) -> bool {
    let mut n = 0u32;
    loop {
        if a.load(Ordering::Acquire) == want {
            return true;
        }
        n = n.wrapping_add(1);
        if n.is_multiple_of(4096) && Instant::now() > give_up {
            return false;
        }
        std::hint::spin_loop();
    }
}

/// Shared-memory ping-pong with both sides spinning.
pub fn spin(warmup: usize, samples: usize) -> anyhow::Result<Vec<Duration>> {
    let path = std::path::PathBuf::from(format!(
        "/dev/shm/hipponav-bench-spin-{}",
        std::process::id()
    ));
    let shm = Shm::open(&path, true)?;
    let mut child = Command::new(exe()?)
        .args(["bench", "bus", "--role", "echo-spin", "--peer"])
        .arg(&path)
        .spawn()
        .context("spawning the spin echo process")?;
    let (ping, pong) = (shm.at(PING), shm.at(PONG));
    // Value 0 is the initial content: start at 1; the child answers each with the same value.
    let give_up = |d| Instant::now() + d;
    if !spin_until(pong, STOP - 1, give_up(Duration::from_secs(10))) {
        let _ = child.kill();
        bail!("spin echo process did not start");
    }
    let mut rtt = Vec::with_capacity(samples);
    for i in 1..=(warmup + samples) as u64 {
        let t0 = Instant::now();
        ping.store(i, Ordering::Release);
        if !spin_until(pong, i, give_up(Duration::from_secs(10))) {
            let _ = child.kill();
            bail!("spin: no pong for ping {i}");
        }
        if i as usize > warmup {
            rtt.push(t0.elapsed());
        }
    }
    ping.store(STOP, Ordering::Release);
    child.wait()?;
    Ok(rtt)
}

pub fn echo_spin(path: &str) -> anyhow::Result<()> {
    let shm = Shm::open(std::path::Path::new(path), false)?;
    let (ping, pong) = (shm.at(PING), shm.at(PONG));
    pong.store(STOP - 1, Ordering::Release); // ready
                                             // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    let mut last = 0;
    let mut n = 0u32;
    loop {
        let v = ping.load(Ordering::Acquire);
        if v == STOP {
            return Ok(());
        }
        if v != last {
            last = v;
            pong.store(v, Ordering::Release);
            continue;
        }
        n = n.wrapping_add(1);
        // SAFETY: as above. A parent that died without STOP must not leave us spinning.
        if n.is_multiple_of(1 << 20) && unsafe { libc::getppid() } != parent {
            bail!("spin echo: the benchmark process is gone");
        }
        std::hint::spin_loop();
    }
}

/// The message of the raw iceoryx2 ping-pong: 24 bytes, the size of a Grant.
type Raw = [u64; 3];

fn raw_node<S: iceoryx2::service::Service>(
    prefix: &str,
) -> anyhow::Result<iceoryx2::node::Node<S>> {
    use iceoryx2::prelude::*;
    set_log_level_from_env_or(LogLevel::Warn);
    let mut config = Config::default();
    // The bus's own root (tmpfs) and a namespace of this benchmark alone.
    config.global.set_root_path(
        &Path::new(bus::IPC_ROOT.as_bytes()).map_err(|e| anyhow::anyhow!("root path: {e:?}"))?,
    );
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| anyhow::anyhow!("prefix {prefix}: {e:?}"))?;
    NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|e| anyhow::anyhow!("iceoryx2 node: {e:?}"))
}

type RawPorts<S> = (
    iceoryx2::port::publisher::Publisher<S, Raw, ()>,
    iceoryx2::port::subscriber::Subscriber<S, Raw, ()>,
);

/// Publisher on `tx`, subscriber on `rx` (services "bench/raw/ping|pong").
fn raw_ports<S: iceoryx2::service::Service>(
    node: &iceoryx2::node::Node<S>,
    tx: &str,
    rx: &str,
) -> anyhow::Result<RawPorts<S>> {
    use iceoryx2::prelude::*;
    let open = |name: &str| {
        let n = ServiceName::new(&format!("bench/raw/{name}"))
            .map_err(|e| anyhow::anyhow!("service name: {e:?}"))?;
        node.service_builder(&n)
            .publish_subscribe::<Raw>()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("service bench/raw/{name}: {e:?}"))
    };
    let p = open(tx)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("publisher: {e:?}"))?;
    let s = open(rx)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("subscriber: {e:?}"))?;
    Ok((p, s))
}

/// Spins on `receive` until a message arrives or `give_up`.
fn raw_recv<S: iceoryx2::service::Service>(
    sub: &iceoryx2::port::subscriber::Subscriber<S, Raw, ()>,
    give_up: Instant,
) -> anyhow::Result<Option<Raw>> {
    let mut n = 0u32;
    loop {
        if let Some(s) = sub
            .receive()
            .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
        {
            return Ok(Some(*s));
        }
        n = n.wrapping_add(1);
        if n.is_multiple_of(1024) && Instant::now() > give_up {
            return Ok(None);
        }
        std::hint::spin_loop();
    }
}

/// iceoryx2 ping-pong without the bus, both sides spinning; `local`: the
/// single-threaded flavour (`ipc::Service`) instead of the bus's thread-safe one.
pub fn iceoryx2_raw(warmup: usize, samples: usize, local: bool) -> anyhow::Result<Vec<Duration>> {
    let prefix = format!("hnraw{}_", std::process::id());
    let r = if local {
        raw_pingpong::<iceoryx2::service::ipc::Service>(&prefix, warmup, samples, "local")
    } else {
        raw_pingpong::<iceoryx2::service::ipc_threadsafe::Service>(
            &prefix,
            warmup,
            samples,
            "threadsafe",
        )
    };
    let _ = bus::remove_domain(&prefix);
    r
}

fn raw_pingpong<S: iceoryx2::service::Service>(
    prefix: &str,
    warmup: usize,
    samples: usize,
    flavour: &str,
) -> anyhow::Result<Vec<Duration>> {
    let node = raw_node::<S>(prefix)?;
    let (ping, pong) = raw_ports(&node, "ping", "pong")?;
    let mut child = Command::new(exe()?)
        .args(["bench", "bus", "--role", "echo-raw", "--peer"])
        .arg(format!("{prefix}:{flavour}"))
        .spawn()
        .context("spawning the raw iceoryx2 echo process")?;
    let give_up = || Instant::now() + Duration::from_secs(10);
    // The child says it is there with one pong (its subscriber exists by then).
    if raw_recv(&pong, give_up())?.is_none() {
        let _ = child.kill();
        bail!("raw iceoryx2 echo process did not start");
    }
    let mut rtt = Vec::with_capacity(samples);
    for i in 0..(warmup + samples) as u64 {
        let t0 = Instant::now();
        ping.send_copy([i, 0, 0])
            .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        match raw_recv(&pong, give_up())? {
            Some(m) if m[0] == i => {}
            other => {
                let _ = child.kill();
                bail!("raw iceoryx2: pong {other:?} for ping {i}");
            }
        }
        if i as usize >= warmup {
            rtt.push(t0.elapsed());
        }
    }
    let _ = ping.send_copy([STOP, 0, 0]);
    child.wait()?;
    Ok(rtt)
}

/// The echo side of [`iceoryx2_raw`]; `peer` is `PREFIX:FLAVOUR`.
pub fn echo_iceoryx2_raw(peer: &str) -> anyhow::Result<()> {
    let (prefix, flavour) = peer
        .rsplit_once(':')
        .context("--peer PREFIX:threadsafe|local")?;
    match flavour {
        "local" => raw_echo::<iceoryx2::service::ipc::Service>(prefix),
        _ => raw_echo::<iceoryx2::service::ipc_threadsafe::Service>(prefix),
    }
}

fn raw_echo<S: iceoryx2::service::Service>(prefix: &str) -> anyhow::Result<()> {
    let node = raw_node::<S>(prefix)?;
    let (pong, ping) = raw_ports(&node, "pong", "ping")?;
    pong.send_copy([STOP - 1, 0, 0])
        .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
    loop {
        let Some(m) = raw_recv(&ping, Instant::now() + Duration::from_secs(30))? else {
            bail!("raw iceoryx2 echo: no ping for 30 s");
        };
        if m[0] == STOP {
            return Ok(());
        }
        pong.send_copy(m)
            .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
    }
}

/// iceoryx2's blackboard (one writer, a value per key read under a sequence
/// lock): a ping-pong of two blackboards, both sides spinning on the entry. The
/// cheapest path iceoryx2 offers between processes, for comparison with its
/// publish-subscribe path (which a bus with queues, several subscribers and
/// back-pressure needs).
pub fn iceoryx2_blackboard(warmup: usize, samples: usize) -> anyhow::Result<Vec<Duration>> {
    let prefix = format!("hnbb{}_", std::process::id());
    let r = blackboard_pingpong(&prefix, warmup, samples);
    let _ = bus::remove_domain(&prefix);
    r
}

type Board = iceoryx2::service::ipc::Service;
/// This side's entry to write, the peer's to read, and what keeps them alive.
type BoardPorts = (
    iceoryx2::port::writer::EntryHandleMut<Board, u64, Raw>,
    iceoryx2::port::reader::EntryHandle<Board, u64, Raw>,
    Box<dyn std::any::Any>,
);

/// This side's writer entry on `tx` and reader entry on `rx` (created by the peer).
fn board_ports(
    node: &iceoryx2::node::Node<Board>,
    tx: &str,
    rx: &str,
) -> anyhow::Result<BoardPorts> {
    use iceoryx2::prelude::*;
    let name = |n: &str| {
        ServiceName::new(&format!("bench/board/{n}")).map_err(|e| anyhow::anyhow!("{e:?}"))
    };
    let mine = node
        .service_builder(&name(tx)?)
        .blackboard_creator::<u64>()
        .add::<Raw>(0, [0, 0, 0])
        .create()
        .map_err(|e| anyhow::anyhow!("blackboard bench/board/{tx}: {e:?}"))?;
    let give_up = Instant::now() + Duration::from_secs(10);
    let theirs = loop {
        match node
            .service_builder(&name(rx)?)
            .blackboard_opener::<u64>()
            .open()
        {
            Ok(s) => break s,
            Err(_) if Instant::now() < give_up => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => bail!("blackboard bench/board/{rx}: {e:?}"),
        }
    };
    let writer = mine
        .writer_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("writer: {e:?}"))?;
    let reader = theirs
        .reader_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("reader: {e:?}"))?;
    let w = writer
        .entry::<Raw>(&0)
        .map_err(|e| anyhow::anyhow!("writer entry: {e:?}"))?;
    let r = reader
        .entry::<Raw>(&0)
        .map_err(|e| anyhow::anyhow!("reader entry: {e:?}"))?;
    Ok((w, r, Box::new((mine, theirs, writer, reader))))
}

/// Spin until the entry's value satisfies `done`.
fn board_wait(
    e: &iceoryx2::port::reader::EntryHandle<Board, u64, Raw>,
    done: impl Fn(&Raw) -> bool,
    give_up: Instant,
) -> anyhow::Result<Raw> {
    let mut n = 0u32;
    loop {
        let v = *e.get();
        if done(&v) {
            return Ok(v);
        }
        n = n.wrapping_add(1);
        if n.is_multiple_of(4096) && Instant::now() > give_up {
            bail!("blackboard: no new value within the time limit");
        }
        std::hint::spin_loop();
    }
}

fn blackboard_pingpong(
    prefix: &str,
    warmup: usize,
    samples: usize,
) -> anyhow::Result<Vec<Duration>> {
    let node = raw_node::<Board>(prefix)?;
    let mut child = Command::new(exe()?)
        .args(["bench", "bus", "--role", "echo-board", "--peer", prefix])
        .spawn()
        .context("spawning the blackboard echo process")?;
    let r = (|| {
        let (ping, pong, _keep) = board_ports(&node, "ping", "pong")?;
        let give_up = || Instant::now() + Duration::from_secs(10);
        // The child says it is there.
        board_wait(&pong, |v| v[0] == STOP - 1, give_up())?;
        let mut rtt = Vec::with_capacity(samples);
        for i in 1..=(warmup + samples) as u64 {
            let t0 = Instant::now();
            ping.update_with_copy([i, 0, 0]);
            board_wait(&pong, |v| v[0] == i, give_up())?;
            if i as usize > warmup {
                rtt.push(t0.elapsed());
            }
        }
        ping.update_with_copy([STOP, 0, 0]);
        Ok(rtt)
    })();
    if r.is_err() {
        let _ = child.kill();
    }
    child.wait()?;
    r
}

/// The echo side of [`iceoryx2_blackboard`]; `prefix` is the parent's.
pub fn echo_iceoryx2_blackboard(prefix: &str) -> anyhow::Result<()> {
    let node = raw_node::<Board>(prefix)?;
    let (pong, ping, _keep) = board_ports(&node, "pong", "ping")?;
    pong.update_with_copy([STOP - 1, 0, 0]);
    let mut last = 0;
    loop {
        let v = board_wait(
            &ping,
            |v| v[0] != last && v[0] != 0,
            Instant::now() + Duration::from_secs(30),
        )?;
        if v[0] == STOP {
            return Ok(());
        }
        last = v[0];
        pong.update_with_copy(v);
    }
}
