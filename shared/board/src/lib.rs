//! The board + tool-chain half of the live link, for tests and for running
//! sPyNNaker-style host scripts without a SpiNNaker board (docs/protocols.md#spinnaker-link).
//!
//! [`run`] writes the database, notifies the host, answers SCP IP-tag requests
//! with OK, injects SDP-wrapped EIEIO spikes into a [`Network`], emits its output
//! spikes as EIEIO live output (32-bit keys, timestamp payload prefix — the live
//! packet gatherer's default) through the IP tag, and sends start/resume and
//! pause/stop. Pacing is either real time (one tick per wall-clock period, as the
//! board) or "granted": the board advances only when told, through hipponav's own
//! EIEIO command [`CMD_RUN_UNTIL`] (unknown to real boards; see spinnaker-link).
pub mod cli;

use eieio::command::Command;
use eieio::data::{DataBuilder, DataMessage};
use eieio::db::{self, DbLpg, DbPopulation, DbSpec};
pub use eieio::ext::*;
use eieio::notify::Notifier;
use eieio::sdp::{IpTagSet, ScpRequest, SdpDatagram, CMD_IPTAG, INJECT_SDP_PORT, RC_OK};
use std::collections::BTreeMap;
use std::io;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A population the network exposes on the board.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NetPop {
    pub label: String,
    pub atoms: u32,
    /// Receives live injection (a SpikeInjector).
    pub injectable: bool,
    /// Sent to the host as live output.
    pub live_output: bool,
}

/// What the board simulates.
pub trait Network {
    fn populations(&self) -> Vec<NetPop>;
    /// Next tick to be simulated.
    fn now(&self) -> u64;
    /// Neuron `neuron` of population index `pop` spikes at `tick` (≥ now()).
    fn inject(&mut self, tick: u64, pop: usize, neuron: u32) -> Result<(), String>;
    /// Simulate up to and including `tick`; `sink(tick, pop index, neuron)` per output spike.
    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(u64, usize, u32));
    /// Plastic weights as (cues, contents, row-major weights), if the network has any.
    fn weights(&self) -> Option<(u32, u32, Vec<f32>)> {
        None
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// One tick per `tick` of wall clock.
    RealTime { tick: Duration },
    /// Advance only on [`CMD_RUN_UNTIL`].
    Granted,
}

#[derive(Debug, Clone)]
pub struct BoardConfig {
    /// Address of the emulated Ethernet chip: SCAMP socket binds here (any
    /// 127.x.y.z works on Linux, so tests can each have their own "board").
    pub board_ip: Ipv4Addr,
    pub scamp_port: u16,
    /// Where the host listens for notifications.
    pub host_notify: SocketAddr,
    pub db_path: PathBuf,
    /// Ticks to run (the database's "runtime"); `None` runs until stopped.
    pub runtime_ticks: Option<u64>,
    pub pacing: Pacing,
    /// Routing key of atom 0 of the injectable population (0x70000 in the original).
    pub inject_base_key: u32,
    pub lpg_label: String,
    pub lpg_tag: u8,
    /// Give up if the host has not confirmed the database by then.
    pub confirm_timeout: Duration,
}

impl BoardConfig {
    pub fn new(board_ip: Ipv4Addr, host_notify: SocketAddr, db_path: PathBuf) -> BoardConfig {
        BoardConfig {
            board_ip,
            scamp_port: eieio::SCAMP_PORT,
            host_notify,
            db_path,
            runtime_ticks: None,
            pacing: Pacing::RealTime {
                tick: Duration::from_millis(1),
            },
            inject_base_key: 0x70000,
            lpg_label: "LiveSpikeReceiver".into(),
            lpg_tag: 1,
            confirm_timeout: Duration::from_secs(60),
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BoardStats {
    pub ticks: u64,
    pub injected: u64,
    pub output_spikes: u64,
    pub output_packets: u64,
    /// Output spikes dropped because no host had set the IP tag yet.
    pub dropped_spikes: u64,
    pub tag_sets: u64,
    pub bad_datagrams: u64,
    /// Real time: ticks that started late, and the worst lateness.
    pub late_ticks: u64,
    pub max_late_us: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum BoardError {
    #[error("board side: {0}")]
    Io(#[from] io::Error),
    #[error("board side: {0}")]
    Db(#[from] db::DbError),
    #[error("board side: the host at {0} did not confirm the database within {1:?}")]
    NoConfirmation(SocketAddr, Duration),
    #[error("board side: {0}")]
    Config(String),
}

struct Pop {
    label: String,
    atoms: u32,
    base_key: u32,
    core: u8,
    injectable: bool,
    live: bool,
}

struct Board<'n, N: Network> {
    net: &'n mut N,
    pops: Vec<Pop>,
    sock: UdpSocket,
    tag_dest: Option<SocketAddr>,
    stats: BoardStats,
    /// Granted pacing: the host asked to run up to here.
    run_until: Option<u64>,
    buf: Vec<u8>,
}

/// Key layout: the injector at `inject_base_key`, every other population in its own
/// 64 Ki-key block above it, cores 1.. on chip (0, 0) (the LPG takes the next core).
fn layout(pops: &[NetPop], inject_base: u32) -> Result<Vec<Pop>, BoardError> {
    let mut next = (inject_base >> 16) + 1;
    let mut out = Vec::new();
    for (i, p) in pops.iter().enumerate() {
        if p.atoms > 0x10000 {
            return Err(BoardError::Config(format!(
                "population {} has {} atoms; at most 65536",
                p.label, p.atoms
            )));
        }
        let base_key = if p.injectable {
            inject_base
        } else {
            next += 1;
            (next - 1) << 16
        };
        let core = u8::try_from(i + 1)
            .ok()
            .filter(|c| *c < 17)
            .ok_or_else(|| BoardError::Config("too many populations".into()))?;
        out.push(Pop {
            label: p.label.clone(),
            atoms: p.atoms,
            base_key,
            core,
            injectable: p.injectable,
            live: p.live_output,
        });
    }
    if out.iter().filter(|p| p.injectable).count() > 1 {
        return Err(BoardError::Config(
            "only one injectable population is supported".into(),
        ));
    }
    Ok(out)
}

impl<N: Network> Board<'_, N> {
    /// Handle everything that arrives within `wait`. The socket is non-blocking and
    /// the wait is short sleeps: socket timeouts round up to the kernel tick
    /// (4 ms), far too coarse for 1 ms board ticks.
    fn service(&mut self, wait: Duration) -> io::Result<()> {
        let deadline = Instant::now() + wait;
        self.buf.resize(65536, 0);
        loop {
            loop {
                match self.sock.recv_from(&mut self.buf) {
                    Ok((n, from)) => {
                        let d = std::mem::take(&mut self.buf);
                        self.datagram(&d[..n], from);
                        self.buf = d;
                    }
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                    Err(e) => return Err(e),
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(());
            }
            std::thread::sleep((deadline - now).min(Duration::from_micros(200)));
        }
    }

    fn bad(&mut self, from: SocketAddr, what: &str) {
        self.stats.bad_datagrams += 1;
        tracing::warn!(%from, "board side: ignoring datagram: {what}");
    }

    fn datagram(&mut self, b: &[u8], from: SocketAddr) {
        let sdp = match SdpDatagram::parse(b) {
            Ok(d) => d,
            Err(e) => return self.bad(from, &e.to_string()),
        };
        if sdp.header.dest_port == 0 {
            // SCP to SCAMP.
            let req = match ScpRequest::parse(b) {
                Ok(r) => r,
                Err(e) => return self.bad(from, &e.to_string()),
            };
            if req.command != CMD_IPTAG {
                return self.bad(
                    from,
                    &format!("SCP command {} not emulated (only 26, IP tag)", req.command),
                );
            }
            match IpTagSet::from_request(&req) {
                Ok(t) => {
                    let dest = if t.use_sender {
                        from
                    } else {
                        SocketAddr::V4(SocketAddrV4::new(t.host, t.port))
                    };
                    tracing::info!(tag = t.tag, %dest, "board side: IP tag set");
                    self.tag_dest = Some(dest);
                    self.stats.tag_sets += 1;
                    if let Err(e) = self.sock.send_to(&req.reply(RC_OK, t.tag as u32), from) {
                        tracing::warn!("board side: SCP reply to {from}: {e}");
                    }
                }
                Err(e) => self.bad(from, &e.to_string()),
            }
            return;
        }
        if sdp.header.dest_port != INJECT_SDP_PORT {
            return self.bad(
                from,
                &format!(
                    "SDP port {} (expected 0 SCP or 1 EIEIO)",
                    sdp.header.dest_port
                ),
            );
        }
        match eieio::Message::parse(sdp.payload) {
            Ok(eieio::Message::Data(m)) => self.inject(&m, sdp.header.dest_cpu, from),
            Ok(eieio::Message::Command(Command::Other {
                id: CMD_RUN_UNTIL,
                payload,
            })) if payload.len() == 8 => {
                let mut a = [0u8; 8];
                a.copy_from_slice(payload);
                let t = u64::from_le_bytes(a);
                self.run_until = Some(self.run_until.map_or(t, |r| r.max(t)));
                // Injections that follow must land after t: run now.
                self.advance(t);
            }
            Ok(eieio::Message::Command(Command::Other {
                id: CMD_SNAPSHOT,
                payload,
            })) if payload.len() == 8 => {
                let mut a = [0u8; 8];
                a.copy_from_slice(payload);
                self.snapshot(u64::from_le_bytes(a));
            }
            Ok(eieio::Message::Command(c)) => self.bad(
                from,
                &format!("EIEIO command {} not handled by the injector", c.name()),
            ),
            Err(e) => self.bad(from, &format!("EIEIO in SDP: {}", e.shifted(10))),
        }
    }

    fn inject(&mut self, m: &DataMessage<'_>, core: u8, from: SocketAddr) {
        let tick = self.net.now();
        for e in m.iter() {
            let key = if m.header.eieio_type.key_bytes() == 2 && m.header.prefix.is_none() {
                // 16-bit keys are atom ids; the injector core adds its own key prefix.
                match self.pops.iter().find(|p| p.core == core && p.injectable) {
                    Some(p) => p.base_key | e.key,
                    None => {
                        return self.bad(
                            from,
                            &format!("16-bit keys sent to core {core}, which is no injector"),
                        )
                    }
                }
            } else {
                e.key
            };
            let Some((i, p)) = self
                .pops
                .iter()
                .enumerate()
                .find(|(_, p)| p.injectable && key >= p.base_key && key - p.base_key < p.atoms)
            else {
                self.bad(
                    from,
                    &format!("key {key:#x} belongs to no injectable population"),
                );
                continue;
            };
            let atom = key - p.base_key;
            match self.net.inject(tick, i, atom) {
                Ok(()) => self.stats.injected += 1,
                Err(err) => self.bad(from, &err),
            }
        }
    }

    /// Simulate to `tick` and send the live output.
    fn advance(&mut self, tick: u64) {
        if self.net.now() > tick {
            self.reached(tick);
            return;
        }
        let mut spikes: BTreeMap<u64, Vec<u32>> = BTreeMap::new();
        let pops = &self.pops;
        self.net.run_until(tick, &mut |t, pop, n| {
            if let Some(p) = pops.get(pop) {
                if p.live && n < p.atoms {
                    spikes.entry(t).or_default().push(p.base_key + n);
                }
            }
        });
        self.stats.ticks = tick + 1;
        for (t, keys) in spikes {
            self.send_keys(t, &keys);
        }
        self.reached(tick);
    }

    fn snapshot(&mut self, id: u64) {
        let Some(dest) = self.tag_dest else { return };
        let (cues, contents, w) = self.net.weights().unwrap_or((0, 0, Vec::new()));
        let chunks = w.len().div_ceil(SNAPSHOT_CHUNK) as u32;
        let header = |offset: u32| {
            let mut p = Vec::with_capacity(24 + 4 * SNAPSHOT_CHUNK);
            p.extend_from_slice(&id.to_le_bytes());
            for x in [cues, contents, offset, chunks] {
                p.extend_from_slice(&x.to_le_bytes());
            }
            p
        };
        let send = |p: Vec<u8>| {
            let c = Command::Other {
                id: CMD_WEIGHTS,
                payload: &p,
            };
            if let Err(e) = self.sock.send_to(&c.encode(), dest) {
                tracing::warn!("board side: weights to {dest}: {e}");
            }
        };
        if chunks == 0 {
            send(header(0));
        }
        for (j, part) in w.chunks(SNAPSHOT_CHUNK).enumerate() {
            let mut p = header((j * SNAPSHOT_CHUNK) as u32);
            for x in part {
                p.extend_from_slice(&x.to_le_bytes());
            }
            send(p);
        }
    }

    fn reached(&mut self, tick: u64) {
        if self.run_until.is_some() {
            if let Some(d) = self.tag_dest {
                let c = Command::Other {
                    id: CMD_REACHED,
                    payload: &tick.to_le_bytes(),
                };
                let _ = self.sock.send_to(&c.encode(), d);
            }
        }
    }

    fn send_keys(&mut self, t: u64, keys: &[u32]) {
        self.stats.output_spikes += keys.len() as u64;
        let Some(dest) = self.tag_dest else {
            self.stats.dropped_spikes += keys.len() as u64;
            return;
        };
        // The LPG stamps with the 32-bit time step; past 2^32 ms it wraps, as on the board.
        let mut b = DataBuilder::timed_keys(t as u32);
        for &k in keys {
            if b.is_full() {
                self.flush(&mut b, dest);
            }
            let _ = b.add_key(k);
        }
        self.flush(&mut b, dest);
    }

    fn flush(&mut self, b: &mut DataBuilder, dest: SocketAddr) {
        if b.is_empty() {
            return;
        }
        if let Ok(v) = b.finish() {
            match self.sock.send_to(&v, dest) {
                Ok(_) => self.stats.output_packets += 1,
                Err(e) => tracing::debug!("board side: live output to {dest}: {e}"),
            }
        }
        b.clear();
    }
}

/// Run the board side until the run time is over or `stop` is set.
pub fn run<N: Network>(
    net: &mut N,
    cfg: &BoardConfig,
    stop: &AtomicBool,
) -> Result<BoardStats, BoardError> {
    run_with(net, cfg, stop, &mut || {})
}

/// [`run`], calling `on_started` once the host confirmed the database and the
/// board starts running (the readiness a launcher waits for).
pub fn run_with<N: Network>(
    net: &mut N,
    cfg: &BoardConfig,
    stop: &AtomicBool,
    on_started: &mut dyn FnMut(),
) -> Result<BoardStats, BoardError> {
    let pops = layout(&net.populations(), cfg.inject_base_key)?;
    let lpg_core = pops.len() as u8 + 1;
    let spec = DbSpec {
        runtime_ms: cfg.runtime_ticks.map_or(0.0, |t| t as f64),
        machine_time_step_us: 1000.0,
        board_ip: cfg.board_ip.to_string(),
        populations: pops
            .iter()
            .map(|p| DbPopulation {
                label: p.label.clone(),
                atoms: p.atoms,
                base_key: p.base_key,
                x: 0,
                y: 0,
                p: p.core,
                live_output: p.live,
            })
            .collect(),
        lpg: DbLpg {
            label: cfg.lpg_label.clone(),
            x: 0,
            y: 0,
            p: lpg_core,
            tag: cfg.lpg_tag,
            host: "0.0.0.0".into(),
            port: 0,
        },
    };
    db::write(&cfg.db_path, &spec)?;
    let sock = UdpSocket::bind(SocketAddrV4::new(cfg.board_ip, cfg.scamp_port)).map_err(|e| {
        io::Error::new(
            e.kind(),
            format!(
                "binding the SCAMP socket {}:{}: {e}",
                cfg.board_ip, cfg.scamp_port
            ),
        )
    })?;
    sock.set_nonblocking(true)?;
    let notifier = Notifier::new(
        SocketAddr::V4(SocketAddrV4::new(cfg.board_ip, 0)),
        cfg.host_notify,
    )?;
    let mut b = Board {
        net,
        pops,
        sock,
        tag_dest: None,
        stats: BoardStats::default(),
        run_until: None,
        buf: Vec::new(),
    };

    // Handshake: keep answering SCP (the host sets its tag before confirming).
    tracing::info!(db = %cfg.db_path.display(), host = %cfg.host_notify, "board side: notifying the host");
    let t0 = Instant::now();
    let mut sent: Option<Instant> = None;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(b.stats);
        }
        if t0.elapsed() > cfg.confirm_timeout {
            return Err(BoardError::NoConfirmation(
                cfg.host_notify,
                cfg.confirm_timeout,
            ));
        }
        if sent.is_none_or(|s| s.elapsed() >= Duration::from_secs(2)) {
            notifier.send_database(&cfg.db_path)?;
            sent = Some(Instant::now());
        }
        b.service(Duration::from_millis(5))?;
        if notifier.poll_confirmation(Duration::from_millis(5))? {
            break;
        }
    }
    tracing::info!("board side: database confirmed; starting");
    notifier.start_resume()?;
    on_started();
    let end = cfg.runtime_ticks;
    match cfg.pacing {
        Pacing::RealTime { tick } => {
            let start = Instant::now();
            let mut t = 0u64;
            while end.is_none_or(|e| t < e) && !stop.load(Ordering::Relaxed) {
                let due =
                    start + Duration::from_nanos((tick.as_nanos() as u64).saturating_mul(t + 1));
                let now = Instant::now();
                if now < due {
                    b.service(due - now)?;
                } else {
                    let late = (now - due).as_micros() as u64;
                    if late > 1000 {
                        b.stats.late_ticks += 1;
                    }
                    b.stats.max_late_us = b.stats.max_late_us.max(late);
                    b.service(Duration::ZERO)?;
                }
                b.advance(t);
                t += 1;
            }
        }
        Pacing::Granted => {
            while !stop.load(Ordering::Relaxed) {
                if let (Some(e), Some(r)) = (end, b.run_until) {
                    if r + 1 >= e {
                        break;
                    }
                }
                b.service(Duration::from_millis(20))?;
            }
        }
    }
    // Give the last packets a moment before the stop notification.
    b.service(Duration::from_millis(20))?;
    notifier.pause_stop()?;
    tracing::info!(stats = ?b.stats, "board side: stopped");
    Ok(b.stats)
}

/// Network for tests: one injector (echoed as IL live output at its tick) and an
/// output population "OL" that repeats each injected neuron `delay` ticks later.
pub struct EchoNetwork {
    pub atoms: u32,
    pub delay: u64,
    now: u64,
    injected: BTreeMap<u64, Vec<u32>>,
    echoes: BTreeMap<u64, Vec<u32>>,
}

impl EchoNetwork {
    pub fn new(atoms: u32, delay: u64) -> EchoNetwork {
        EchoNetwork {
            atoms,
            delay,
            now: 0,
            injected: BTreeMap::new(),
            echoes: BTreeMap::new(),
        }
    }
}

impl Network for EchoNetwork {
    fn populations(&self) -> Vec<NetPop> {
        vec![
            NetPop {
                label: LABEL_IL.into(),
                atoms: self.atoms,
                injectable: true,
                live_output: true,
            },
            NetPop {
                label: LABEL_OL.into(),
                atoms: self.atoms,
                injectable: false,
                live_output: true,
            },
        ]
    }
    fn now(&self) -> u64 {
        self.now
    }
    fn inject(&mut self, tick: u64, pop: usize, neuron: u32) -> Result<(), String> {
        if pop != 0 || neuron >= self.atoms || tick < self.now {
            return Err(format!(
                "echo network: cannot inject pop {pop} neuron {neuron} at tick {tick} (now {})",
                self.now
            ));
        }
        self.injected.entry(tick).or_default().push(neuron);
        Ok(())
    }
    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(u64, usize, u32)) {
        while self.now <= tick {
            let t = self.now;
            if let Some(ns) = self.injected.remove(&t) {
                for &n in &ns {
                    sink(t, 0, n);
                }
                self.echoes.entry(t + self.delay).or_default().extend(ns);
            }
            if let Some(ns) = self.echoes.remove(&t) {
                for n in ns {
                    sink(t, 1, n);
                }
            }
            self.now += 1;
        }
    }
}

/// hipponav's own network (memory + PPC) on the emulated board: IL is the
/// injector (echoed as live output, as the original recorded it), OL and the
/// PPC outputs are live output.
pub struct BrainNetwork {
    pub brain: brain::Brain,
}

impl Network for BrainNetwork {
    fn populations(&self) -> Vec<NetPop> {
        let l = self.brain.layout();
        vec![
            NetPop {
                label: LABEL_IL.into(),
                atoms: l.il_size(),
                injectable: true,
                live_output: true,
            },
            NetPop {
                label: LABEL_OL.into(),
                atoms: l.ol_size(),
                injectable: false,
                live_output: true,
            },
            NetPop {
                label: LABEL_PPC.into(),
                atoms: 4,
                injectable: false,
                live_output: true,
            },
        ]
    }
    fn now(&self) -> u64 {
        self.brain.now()
    }
    fn inject(&mut self, tick: u64, pop: usize, neuron: u32) -> Result<(), String> {
        if pop != 0 {
            return Err(format!("population {pop} is not injectable"));
        }
        self.brain.inject(tick, neuron).map_err(|e| e.to_string())
    }
    fn weights(&self) -> Option<(u32, u32, Vec<f32>)> {
        let cues = self.brain.layout().positions();
        let mut flat = vec![0f32; cues as usize * 8];
        for (c, k, w) in self.brain.ca3_weights() {
            if c < cues && k < 8 {
                // Multiples of 2^-n (n ≤ 15) below 2^4: exact in f32.
                flat[(c * 8 + k) as usize] = w as f32;
            }
        }
        Some((cues, 8, flat))
    }
    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(u64, usize, u32)) {
        self.brain.run_until(tick, &mut |s: brain::OutSpike| {
            // The board's population index is the population code (IL 0, OL 1, PPC 2).
            sink(s.tick, s.pop.code() as usize, s.neuron)
        });
    }
}
