//! Host logic of the spinnaker-link service, independent of the bus: it talks to
//! the rest of hipponav through [`LinkIo`] (the service adapts that to its topics).
//!
//! Sequence, as sPyNNaker's LiveEventConnection does it:
//! 1. listen for the database notification (UDP 19999 by default), read the
//!    database: injector population → placement, Ethernet IP, atom → key;
//!    each live-output population → key → atom, IP tag, its Ethernet chip;
//! 2. point each live-output tag at our receive socket with SCP "IP tag set"
//!    (use sender, strip SDP) and wait for the OK; then confirm the database;
//! 3. after start/resume: injection batches go out as 32-bit-key EIEIO in SDP to
//!    `<board IP>:17893` (core of the injector's placement, port 1); live output
//!    becomes spike batches with the tick taken from the packet timestamps;
//! 4. pause/stop ends the run (the link then waits for the next database: reruns).
//!
//! Time. A board runs in real time, so a `Grant{until: T}` cannot hold it back.
//! In [`Clock::RealTime`] the link answers a grant for T once board time ≥ T +
//! `slack` ticks, where board time is the larger of the newest packet timestamp
//! and the wall-clock ticks since start/resume, with `Reached.tick` = board time −
//! slack (≥ T: everything up to there has been delivered); `max_late_us` reports
//! how far the board was already past T when the grant arrived (injections are
//! sent at once and land on the board's current tick, whatever their stamp).
//! Grant flags (weight snapshot, finish) cannot be served live by a board: the
//! weights of a sPyNNaker run are read by its script after the run. In [`Clock::Granted`] (hipponav's board side
//! only) the link forwards grants as `CMD_RUN_UNTIL` — before each injected
//! tick t it first lets the board run to t − 1, so spikes land on their stamped
//! tick — and answers Reached when the board reports `CMD_REACHED`: deterministic
//! lockstep.
use eieio::command::Command;
use eieio::data::{DataBuilder, DataMessage, EieioType};
use eieio::db::{Database, DbError};
use eieio::ext::{CMD_REACHED, CMD_RUN_UNTIL, CMD_SNAPSHOT, CMD_WEIGHTS};
use eieio::notify::{Listener, Notification, NotifyError};
use eieio::sdp::{looks_like_scp_ok, IpTagSet, SdpDatagram, SdpHeader};
use std::collections::{BTreeMap, HashMap};
use std::io;
use std::net::{IpAddr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Grant flag: publish a weight snapshot before Reached.
pub const GRANT_SNAPSHOT: u32 = protocol::grant_flags::SNAPSHOT;
/// Grant flag: rewind to a durable state.
pub const GRANT_RESTORE: u32 = protocol::grant_flags::RESTORE;
/// `max_late_us` of a refused rewind.
pub const RESTORE_FAILED: u64 = protocol::grant_flags::RESTORE_FAILED;
/// Most neurons per published batch (`protocol::MAX_SPIKES`).
pub const MAX_BATCH: usize = 64;

/// The link's view of the bus.
pub trait LinkIo {
    /// Next injection request (tick, IL neuron ids), without blocking.
    fn poll_inject(&mut self) -> Option<(u64, Vec<u32>)>;
    /// Next grant (seq, until, flags — [`GRANT_SNAPSHOT`]), without blocking.
    fn poll_grant(&mut self) -> Option<(u64, u64, u32)>;
    /// One chunk of a weight snapshot (granted clock, hipponav's board side only).
    fn weights(
        &mut self,
        _snapshot: u64,
        _cues: u32,
        _contents: u32,
        _offset: u32,
        _chunks: u32,
        _w: &[f32],
    ) {
    }
    /// Spikes of one population in one tick (≤ MAX_BATCH neurons).
    fn spikes(&mut self, tick: u64, population: u32, neurons: &[u32]);
    fn reached(&mut self, seq: u64, tick: u64, batches: u64, max_late_us: u64);
    /// Lifecycle for logs / status.
    fn state(&mut self, _what: &str) {}
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    RealTime { slack_ticks: u64 },
    Granted,
}

#[derive(Debug, Clone)]
pub struct LinkConfig {
    pub notify_bind: SocketAddr,
    /// Local address of the live-output receive socket (port 0 = any).
    pub receive_bind: SocketAddr,
    pub lpg_label: String,
    pub inject_label: String,
    /// Live-output population labels and the population code to publish them as.
    pub outputs: Vec<(String, u32)>,
    pub scamp_port: u16,
    pub clock: Clock,
    /// Stop after one run (pause/stop) instead of waiting for a rerun.
    pub once: bool,
    /// Give up waiting for the notification after this long.
    pub notify_timeout: Option<Duration>,
    /// Real time: the board answers hipponav's weight-snapshot command (the emulated
    /// board does; a real board does not, and its weights are read after the run).
    pub board_snapshots: bool,
    /// Granted: how many ticks of the board's output (and the injections it was
    /// given) the link keeps, so that a rewind of the planner within them can be
    /// answered from them ([`History`]).
    pub history_ticks: u64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            notify_bind: SocketAddr::from(([0, 0, 0, 0], eieio::NOTIFY_PORT)),
            receive_bind: SocketAddr::from(([0, 0, 0, 0], 0)),
            lpg_label: "LiveSpikeReceiver".into(),
            inject_label: eieio::ext::LABEL_IL.into(),
            outputs: vec![
                (eieio::ext::LABEL_IL.into(), vocab::Population::Il.code()),
                (eieio::ext::LABEL_OL.into(), vocab::Population::Ol.code()),
                (
                    eieio::ext::LABEL_PPC.into(),
                    vocab::Population::PpcOut.code(),
                ),
            ],
            scamp_port: eieio::SCAMP_PORT,
            clock: Clock::RealTime { slack_ticks: 2 },
            board_snapshots: false,
            history_ticks: 1_000_000,
            once: false,
            notify_timeout: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("spinnaker-link: {0}")]
    Io(#[from] io::Error),
    #[error("spinnaker-link: {0}")]
    Notify(#[from] NotifyError),
    #[error("spinnaker-link: {0}")]
    Db(#[from] DbError),
    #[error("spinnaker-link: database {db}: {what}")]
    Config { db: String, what: String },
    #[error("spinnaker-link: no SCP OK from {0} for IP tag {1} after {2} tries")]
    NoTagOk(SocketAddr, u8, u32),
    #[error("spinnaker-link: after the rewind to tick {next}: {what}")]
    Replay { next: u64, what: String },
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub runs: u64,
    pub injected_spikes: u64,
    pub injected_packets: u64,
    pub received_spikes: u64,
    pub batches: u64,
    pub unknown_keys: u64,
    pub bad_datagrams: u64,
    pub reached: u64,
    /// Rewinds answered from the history, and the batches published again.
    pub rewinds: u64,
    pub replayed_batches: u64,
}

/// Resolved from the database.
struct Plan {
    inject_dest: SocketAddr,
    inject_core: (u8, u8, u8),
    inject_keys: BTreeMap<u32, u32>,
    /// key → (population code, atom)
    keys: HashMap<u32, (u32, u32)>,
    /// (board address, tag, chip x, y)
    tags: Vec<(SocketAddr, u8, u8, u8)>,
}

fn resolve(addr: &str, port: u16) -> io::Result<SocketAddr> {
    (addr, port)
        .to_socket_addrs()?
        .find(|a| a.is_ipv4())
        .ok_or_else(|| {
            io::Error::new(
                io::ErrorKind::NotFound,
                format!("no IPv4 address for {addr}"),
            )
        })
}

fn plan(cfg: &LinkConfig, path: &Path) -> Result<Plan, LinkError> {
    let db = Database::open(path)?;
    let bad = |what: String| LinkError::Config {
        db: path.display().to_string(),
        what,
    };
    let places = db.placements(&cfg.inject_label)?;
    let &(x, y, p) = places.first().ok_or_else(|| {
        bad(format!(
            "no placement for injector population {:?}",
            cfg.inject_label
        ))
    })?;
    let ip = db
        .ip_address(x, y)?
        .ok_or_else(|| bad(format!("no Ethernet IP address for chip ({x}, {y})")))?;
    let inject_dest =
        resolve(&ip, cfg.scamp_port).map_err(|e| bad(format!("board address {ip:?}: {e}")))?;
    let inject_keys = db.atom_to_key(&cfg.inject_label)?;
    if inject_keys.is_empty() {
        return Err(bad(format!(
            "no atom → key mapping for {:?}",
            cfg.inject_label
        )));
    }
    let mut keys = HashMap::new();
    let mut tags = Vec::new();
    for (label, code) in &cfg.outputs {
        let Some(lo) = db.live_output(label, &cfg.lpg_label)? else {
            tracing::warn!(
                label,
                "no live output for this population in the database; it will not be published"
            );
            continue;
        };
        if !lo.strip_sdp {
            return Err(bad(format!(
                "live output of {label:?} does not strip SDP headers"
            )));
        }
        let board = resolve(&lo.board_address, cfg.scamp_port)
            .map_err(|e| bad(format!("board address {:?}: {e}", lo.board_address)))?;
        if !tags
            .iter()
            .any(|t: &(SocketAddr, u8, u8, u8)| t.0 == board && t.1 == lo.tag)
        {
            tags.push((board, lo.tag, lo.chip_x, lo.chip_y));
        }
        for (atom, key) in db.atom_to_key(label)? {
            keys.insert(key, (*code, atom));
        }
    }
    Ok(Plan {
        inject_dest,
        inject_core: (x, y, p),
        inject_keys,
        keys,
        tags,
    })
}

struct Running<'a> {
    cfg: &'a LinkConfig,
    plan: Plan,
    send: UdpSocket,
    recv: UdpSocket,
    stats: &'a mut LinkStats,
    start: Instant,
    /// Newest timestamp seen in live output.
    board_tick: Option<u64>,
    /// Granted: the board reported reaching this tick.
    board_reached: Option<u64>,
    /// Granted: highest RUN_UNTIL sent.
    sent_until: Option<u64>,
    grants: Vec<(u64, u64, u64, bool)>, // (seq, until, max_late_us, wants snapshot)
    /// Granted: (snapshot id, chunks received, chunks expected) of the newest snapshot.
    snapshot: Option<(u64, u32, u32)>,
    /// Granted: injections waiting for their tick.
    pending: BTreeMap<u64, Vec<u32>>,
    /// Granted: what the board was given and gave, for rewinds.
    history: History,
    /// Granted: a rewind being answered from `history`.
    catch_up: Option<CatchUp>,
    /// A replay that went wrong: the run cannot go on.
    failed: Option<LinkError>,
    /// Catch-up: grants beyond the board's tick, for when it caught up.
    deferred: Vec<(u64, u64, u32)>,
}

/// Granted: the board's output and the injections it was given, for the last
/// `history_ticks` ticks. A board cannot go back, but it is deterministic: after a
/// rewind to tick N (a restarted planner resuming from a checkpoint) the replayed
/// run gives the same injections and grants as before, so the link answers its
/// grants up to the tick the board was run to from here, and the board goes on
/// from there. The injections are checked against what the board was given.
#[derive(Default)]
struct History {
    /// (tick, population, atoms) in the order they were published.
    batches: std::collections::VecDeque<(u64, u32, Vec<u32>)>,
    /// Injections sent to the board, by tick (sorted).
    injected: BTreeMap<u64, Vec<u32>>,
    /// Every tick ≥ this is kept.
    from: u64,
}

impl History {
    fn trim(&mut self, keep: u64, now: u64) {
        let from = now.saturating_sub(keep);
        if from <= self.from {
            return;
        }
        self.from = from;
        while self.batches.front().is_some_and(|b| b.0 < from) {
            self.batches.pop_front();
        }
        self.injected = self.injected.split_off(&from);
    }
}

/// A rewind to `next` under way: grants up to `end` (the last tick the board was
/// run to) are answered from the history.
struct CatchUp {
    next: u64,
    end: u64,
    /// Ticks below this were published again.
    done: u64,
    /// The replayed run's injections for ticks ≤ `end`, to check.
    injected: BTreeMap<u64, Vec<u32>>,
}

impl Running<'_> {
    fn sdp(&self, payload: &[u8]) -> Vec<u8> {
        let (x, y, p) = self.plan.inject_core;
        SdpDatagram::encode(&SdpHeader::injection(x, y, p), payload)
    }

    fn send_spikes(&mut self, tick: u64, neurons: &[u32]) {
        let mut b = DataBuilder::keys(EieioType::Key32);
        let mut packets = Vec::new();
        for &n in neurons {
            let Some(&k) = self.plan.inject_keys.get(&n) else {
                tracing::warn!(
                    tick,
                    neuron = n,
                    "injection: neuron not in the injector population; dropped"
                );
                continue;
            };
            // LiveEventConnection sends at most 63 full keys per packet.
            if b.len() == 63 {
                packets.extend(b.finish());
                b.clear();
            }
            let _ = b.add_key(k);
            self.stats.injected_spikes += 1;
        }
        if !b.is_empty() {
            packets.extend(b.finish());
        }
        for p in packets {
            let d = self.sdp(&p);
            if let Err(e) = self.send.send_to(&d, self.plan.inject_dest) {
                tracing::warn!("injection to {}: {e}", self.plan.inject_dest);
            } else {
                self.stats.injected_packets += 1;
            }
        }
    }

    fn run_until(&mut self, t: u64) {
        if self.sent_until.is_some_and(|s| s >= t) {
            return;
        }
        let c = Command::Other {
            id: CMD_RUN_UNTIL,
            payload: &t.to_le_bytes(),
        }
        .encode();
        let d = self.sdp(&c);
        if let Err(e) = self.send.send_to(&d, self.plan.inject_dest) {
            tracing::warn!("run-until to {}: {e}", self.plan.inject_dest);
        }
        self.sent_until = Some(t);
    }

    fn now_tick(&self) -> u64 {
        let wall = self.start.elapsed().as_millis() as u64;
        self.board_tick.map_or(wall, |b| b.max(wall))
    }

    fn injection(&mut self, tick: u64, neurons: Vec<u32>) {
        match self.cfg.clock {
            Clock::RealTime { .. } => {
                let now = self.now_tick();
                if tick < now {
                    tracing::debug!(
                        tick,
                        now,
                        "injection stamped for a tick the board has passed"
                    );
                    self.send_spikes(tick, &neurons);
                } else {
                    // A board applies a live spike at the tick it arrives: hold it until
                    // its stamped tick (the planner sends with a lead), as the original
                    // host sent each spike at its time.
                    self.pending.entry(tick).or_default().extend(neurons);
                }
            }
            Clock::Granted => match &mut self.catch_up {
                // The board had this tick already: checked, not given again.
                Some(c) if tick <= c.end => c.injected.entry(tick).or_default().extend(neurons),
                _ => self.pending.entry(tick).or_default().extend(neurons),
            },
        }
    }

    fn request_snapshot(&mut self, id: u64) {
        let c = Command::Other {
            id: CMD_SNAPSHOT,
            payload: &id.to_le_bytes(),
        }
        .encode();
        let d = self.sdp(&c);
        if let Err(e) = self.send.send_to(&d, self.plan.inject_dest) {
            tracing::warn!("snapshot request to {}: {e}", self.plan.inject_dest);
        }
    }

    /// Real time: send the held injections whose tick has come.
    fn send_due(&mut self) -> bool {
        if !matches!(self.cfg.clock, Clock::RealTime { .. }) || self.pending.is_empty() {
            return false;
        }
        let now = self.now_tick();
        let due: Vec<u64> = self.pending.range(..=now).map(|(t, _)| *t).collect();
        for t in &due {
            if let Some(ns) = self.pending.remove(t) {
                self.send_spikes(*t, &ns);
            }
        }
        !due.is_empty()
    }

    /// A rewind to next tick `until`. Granted: answered from the history when it
    /// reaches back that far ([`History`]). Real time, or beyond the history:
    /// refused at once, with the board's tick (run forward instead it would look
    /// like a rewind to the planner).
    fn restore<I: LinkIo + ?Sized>(&mut self, seq: u64, until: u64, io: &mut I) {
        let tick = match self.cfg.clock {
            Clock::RealTime { .. } => self.now_tick(),
            Clock::Granted => self.board_reached.unwrap_or(0),
        };
        if self.cfg.clock == Clock::Granted {
            // The board runs to `end` whatever comes now (it was sent there).
            let end = self.sent_until;
            let board_next = end.map_or(0, |e| e + 1);
            let reason = if until > board_next {
                Some(format!("the board is only at next tick {board_next}"))
            } else if until < self.history.from {
                Some(format!(
                    "the link keeps the board's output from tick {} only (--history-ticks {})",
                    self.history.from, self.cfg.history_ticks
                ))
            } else {
                None
            };
            if reason.is_none() {
                // Injections held for ticks the board has not run: the replayed run
                // sends them again. Grants of before the rewind are stale.
                self.pending.clear();
                self.grants.clear();
                self.deferred.clear();
                self.catch_up = end.filter(|&e| e >= until).map(|end| CatchUp {
                    next: until,
                    end,
                    done: until,
                    injected: BTreeMap::new(),
                });
                self.stats.rewinds += 1;
                tracing::info!(
                    next = until,
                    board_next,
                    "rewind: the grants up to the board's tick are answered from the link's history"
                );
                io.reached(seq, until.saturating_sub(1), self.stats.batches, 0);
                return;
            }
            tracing::warn!(
                next = until,
                tick,
                reason = reason.as_deref(),
                "rewind refused"
            );
        } else {
            tracing::warn!(
                next = until,
                tick,
                "rewind refused: a SpiNNaker board in real time cannot be replayed"
            );
        }
        io.reached(seq, tick, self.stats.batches, RESTORE_FAILED);
    }

    /// Catch-up: publish the history up to `until` again, after checking the
    /// replayed run's injections up to there against what the board was given.
    fn replay_until<I: LinkIo + ?Sized>(&mut self, until: u64, io: &mut I) {
        let Some(c) = &mut self.catch_up else { return };
        let until = until.min(c.end);
        if until < c.done {
            return;
        }
        // Tick by tick, as sorted sets of neurons (a tick without any is empty).
        let at = |m: &BTreeMap<u64, Vec<u32>>, t: u64| {
            let mut v = m.get(&t).cloned().unwrap_or_default();
            v.sort_unstable();
            v
        };
        let given = &self.history.injected;
        let ticks: std::collections::BTreeSet<u64> = given
            .range(c.done..=until)
            .chain(c.injected.range(c.done..=until))
            .map(|(t, _)| *t)
            .collect();
        if let Some((t, a, b)) = ticks
            .into_iter()
            .map(|t| (t, at(given, t), at(&c.injected, t)))
            .find(|(_, a, b)| a != b)
        {
            let what = format!(
                "the replayed run injected {b:?} at tick {t} where the board was given {a:?} at tick {t}: it left the run the board made, which cannot be undone"
            );
            self.failed = Some(LinkError::Replay { next: c.next, what });
            return;
        }
        let mut n = 0;
        for (tick, pop, atoms) in self.history.batches.iter() {
            if *tick >= c.done && *tick <= until {
                io.spikes(*tick, *pop, atoms);
                n += 1;
            }
        }
        self.stats.batches += n;
        self.stats.replayed_batches += n;
        c.done = until + 1;
        if until >= c.end {
            tracing::info!(
                next = c.next,
                end = c.end,
                "rewind caught up with the board: live from here"
            );
            self.catch_up = None;
        }
    }

    fn grant(&mut self, seq: u64, until: u64, flags: u32) {
        if let Some(c) = &self.catch_up {
            if until <= c.end {
                // Answered from the history once the board is there (check_grants);
                // its snapshot, if any, was asked for by the first run.
                self.grants
                    .push((seq, until, 0, flags & GRANT_SNAPSHOT != 0));
                return;
            }
            // Beyond the board's tick: the rest of the history first (it is
            // there once the board reached `end`: check_grants defers this grant).
            self.deferred.push((seq, until, flags));
            return;
        }
        // Snapshots need hipponav's board side (granted clock); a real board runs on.
        let snap = flags & GRANT_SNAPSHOT != 0
            && (self.cfg.clock == Clock::Granted || self.cfg.board_snapshots);
        let late = match self.cfg.clock {
            Clock::RealTime { .. } => {
                let now = self.now_tick();
                if snap {
                    self.request_snapshot(until);
                }
                if now > until {
                    (now - until) * 1000
                } else {
                    0
                }
            }
            Clock::Granted => {
                // Let the board reach t-1 before each injected tick t ≤ until.
                let ticks: Vec<u64> = self.pending.range(..=until).map(|(t, _)| *t).collect();
                for t in ticks {
                    if let Some(ns) = self.pending.remove(&t) {
                        if t > 0 {
                            self.run_until(t - 1);
                        }
                        self.send_spikes(t, &ns);
                        let mut sorted = ns;
                        sorted.sort_unstable();
                        self.history.injected.entry(t).or_default().extend(sorted);
                    }
                }
                self.run_until(until);
                if snap {
                    self.request_snapshot(until);
                }
                0
            }
        };
        self.grants.push((seq, until, late, snap));
    }

    fn check_grants<I: LinkIo + ?Sized>(&mut self, io: &mut I) {
        let done = match self.cfg.clock {
            Clock::RealTime { slack_ticks } => {
                let now = self.now_tick();
                now.checked_sub(slack_ticks)
            }
            Clock::Granted => self.board_reached,
        };
        let Some(done) = done else { return };
        let mut i = 0;
        while i < self.grants.len() {
            let (seq, until, late, snap) = self.grants[i];
            let snap_ok = !snap
                || self
                    .snapshot
                    .is_some_and(|(id, got, want)| id >= until && got >= want);
            if until <= done && snap_ok {
                if self.catch_up.is_some() {
                    self.replay_until(until, io);
                    if self.failed.is_some() {
                        return;
                    }
                }
                let batches = self.stats.batches;
                // Real time: everything up to `done` is delivered, and that is the
                // board's time (a planner asking "where are you?" with a grant for
                // tick 0 learns the board's tick). Granted: exactly the grant.
                let tick = match self.cfg.clock {
                    Clock::RealTime { .. } => done,
                    Clock::Granted => until,
                };
                io.reached(seq, tick, batches, late);
                self.stats.reached += 1;
                self.grants.remove(i);
            } else {
                i += 1;
            }
        }
        if self.deferred.is_empty() || !self.grants.is_empty() {
            return;
        }
        // A grant beyond the board's tick waits: once the board finished what it
        // was sent and the grants before are answered, the rest of the history
        // goes out and the board runs on live.
        if let Some(end) = self.catch_up.as_ref().map(|c| c.end) {
            if done < end {
                return;
            }
            self.replay_until(end, io);
            if self.failed.is_some() {
                return;
            }
        }
        for (seq, until, flags) in std::mem::take(&mut self.deferred) {
            self.grant(seq, until, flags);
        }
    }

    fn datagram<I: LinkIo + ?Sized>(&mut self, b: &[u8], io: &mut I) {
        if looks_like_scp_ok(b) {
            return; // a repeated tag OK
        }
        match eieio::Message::parse(b) {
            Ok(eieio::Message::Data(m)) => self.live(&m, io),
            Ok(eieio::Message::Command(Command::Other {
                id: CMD_REACHED,
                payload,
            })) if payload.len() == 8 => {
                let mut a = [0u8; 8];
                a.copy_from_slice(payload);
                let t = u64::from_le_bytes(a);
                self.board_reached = Some(self.board_reached.map_or(t, |r| r.max(t)));
                // Not past a rewind under way (its start must stay).
                let keep_from = self.catch_up.as_ref().map_or(t, |c| c.done.min(t));
                self.history.trim(self.cfg.history_ticks, keep_from);
            }
            Ok(eieio::Message::Command(Command::Other {
                id: CMD_WEIGHTS,
                payload,
            })) if payload.len() >= 24 => {
                let u32_at = |o: usize| {
                    u32::from_le_bytes([payload[o], payload[o + 1], payload[o + 2], payload[o + 3]])
                };
                let mut a = [0u8; 8];
                a.copy_from_slice(&payload[..8]);
                let id = u64::from_le_bytes(a);
                let (cues, contents, offset, chunks) =
                    (u32_at(8), u32_at(12), u32_at(16), u32_at(20));
                let w: Vec<f32> = payload[24..]
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect();
                let got = match self.snapshot {
                    Some((sid, got, _)) if sid == id => got,
                    _ => 0,
                };
                self.snapshot = Some((id, if chunks == 0 { 0 } else { got + 1 }, chunks));
                if chunks > 0 {
                    io.weights(id, cues, contents, offset, chunks, &w);
                }
            }
            Ok(eieio::Message::Command(_)) => {}
            Err(e) => {
                self.stats.bad_datagrams += 1;
                tracing::warn!(len = b.len(), "live output: malformed datagram: {e}");
            }
        }
    }

    fn live<I: LinkIo + ?Sized>(&mut self, m: &DataMessage<'_>, io: &mut I) {
        let fallback = self.now_tick();
        // (tick, population) → atoms, in packet order.
        let mut groups: BTreeMap<(u64, u32), Vec<u32>> = BTreeMap::new();
        for e in m.iter() {
            let tick = if m.header.is_time {
                e.payload.map_or(fallback, |p| p as u64)
            } else {
                fallback
            };
            match self.plan.keys.get(&e.key) {
                Some(&(pop, atom)) => {
                    groups.entry((tick, pop)).or_default().push(atom);
                    self.stats.received_spikes += 1;
                    self.board_tick = Some(self.board_tick.map_or(tick, |b| b.max(tick)));
                }
                None => {
                    self.stats.unknown_keys += 1;
                    tracing::debug!(key = e.key, "live output: key of no known population");
                }
            }
        }
        for ((tick, pop), atoms) in groups {
            // Catch-up: output of ticks the rewound run has not been answered up to
            // yet goes out in order with the rest of the history (replay_until).
            let hold = self.catch_up.as_ref().is_some_and(|c| tick <= c.end);
            for chunk in atoms.chunks(MAX_BATCH) {
                if self.cfg.clock == Clock::Granted {
                    self.history.batches.push_back((tick, pop, chunk.to_vec()));
                }
                if !hold {
                    io.spikes(tick, pop, chunk);
                    self.stats.batches += 1;
                }
            }
        }
    }
}

/// Point every live-output tag at `recv` and wait for the OKs (3 tries, 1 s apart).
fn set_tags(plan: &Plan, recv: &UdpSocket) -> Result<(), LinkError> {
    let mut buf = [0u8; 512];
    for &(board, tag, x, y) in &plan.tags {
        let req = IpTagSet::to_sender(x, y, tag).encode();
        let mut ok = false;
        for _ in 0..3 {
            recv.send_to(&req, board)?;
            let t0 = Instant::now();
            recv.set_read_timeout(Some(Duration::from_millis(100)))?;
            while t0.elapsed() < Duration::from_secs(1) {
                match recv.recv_from(&mut buf) {
                    Ok((n, _)) if looks_like_scp_ok(&buf[..n]) => {
                        ok = true;
                        break;
                    }
                    Ok(_) => {} // early live output: dropped during setup
                    Err(e)
                        if matches!(
                            e.kind(),
                            io::ErrorKind::WouldBlock
                                | io::ErrorKind::TimedOut
                                | io::ErrorKind::ConnectionRefused
                        ) => {}
                    Err(e) => return Err(e.into()),
                }
            }
            if ok {
                break;
            }
        }
        if !ok {
            return Err(LinkError::NoTagOk(board, tag, 3));
        }
        tracing::info!(%board, tag, "live-output IP tag points at us");
    }
    Ok(())
}

/// Run the link until `stop` (or, with `once`, the end of one run).
pub fn run<I: LinkIo + ?Sized>(
    cfg: &LinkConfig,
    io: &mut I,
    stop: &AtomicBool,
) -> Result<LinkStats, LinkError> {
    let mut listener = Listener::bind(cfg.notify_bind).map_err(|e| {
        io::Error::new(
            e.kind(),
            format!("binding the notification port {}: {e}", cfg.notify_bind),
        )
    })?;
    tracing::info!(addr = %listener.local_addr()?, "waiting for the database notification");
    run_with(cfg, &mut listener, io, stop)
}

/// As [`run`], on an already bound listener (tests bind port 0 and read it back).
pub fn run_with<I: LinkIo + ?Sized>(
    cfg: &LinkConfig,
    listener: &mut Listener,
    io: &mut I,
    stop: &AtomicBool,
) -> Result<LinkStats, LinkError> {
    let mut stats = LinkStats::default();
    let stopped = || stop.load(Ordering::Relaxed);
    loop {
        io.state("waiting for the database notification");
        let (path, from) = match listener.next(cfg.notify_timeout, &stopped) {
            Ok(Notification::Database { path, from }) => (path, from),
            Ok(other) => {
                tracing::warn!(?other, "expected the database notification; ignored");
                continue;
            }
            Err(NotifyError::Stopped(_)) => return Ok(stats),
            Err(e) => return Err(e.into()),
        };
        let Some(path) = path else {
            tracing::warn!(
                "database notification without a path: nothing to read; confirming anyway"
            );
            listener.confirm(from)?;
            continue;
        };
        tracing::info!(db = %path.display(), "reading the database");
        let plan = plan(cfg, &path)?;
        let ip: IpAddr = plan.inject_dest.ip();
        let send = UdpSocket::bind(SocketAddr::new(
            if ip.is_loopback() {
                ip_any_loopback()
            } else {
                [0, 0, 0, 0].into()
            },
            0,
        ))?;
        let recv = UdpSocket::bind(cfg.receive_bind)?;
        set_tags(&plan, &recv)?;
        listener.confirm(from)?;
        io.state("database read; waiting for start");
        // Wait for start/resume (a repeated database notification is re-confirmed).
        loop {
            match listener.next(cfg.notify_timeout, &stopped) {
                Ok(Notification::StartResume) => break,
                Ok(Notification::Database { from, .. }) => listener.confirm(from)?,
                Ok(Notification::PauseStop) => tracing::warn!("pause/stop before start; ignored"),
                Err(NotifyError::Stopped(_)) => return Ok(stats),
                Err(e) => return Err(e.into()),
            }
        }
        stats.runs += 1;
        io.state("running");
        tracing::info!(inject = %plan.inject_dest, core = ?plan.inject_core, "run started");
        // Non-blocking socket + short sleeps when idle: socket timeouts round up to
        // the kernel tick (4 ms), too coarse for 1 ms ticks.
        recv.set_nonblocking(true)?;
        let mut r = Running {
            cfg,
            plan,
            send,
            recv,
            stats: &mut stats,
            start: Instant::now(),
            board_tick: None,
            board_reached: None,
            sent_until: None,
            grants: Vec::new(),
            snapshot: None,
            pending: BTreeMap::new(),
            history: History::default(),
            catch_up: None,
            failed: None,
            deferred: Vec::new(),
        };
        let mut buf = vec![0u8; 65536];
        let mut last_notify_poll = Instant::now();
        let ended = loop {
            if stopped() {
                break false;
            }
            let mut busy = false;
            // Injections before grants: the planner publishes its spikes before the grant.
            while let Some((t, ns)) = io.poll_inject() {
                r.injection(t, ns);
                busy = true;
            }
            while let Some((seq, until, flags)) = io.poll_grant() {
                while let Some((t, ns)) = io.poll_inject() {
                    r.injection(t, ns);
                }
                if flags & GRANT_RESTORE != 0 {
                    r.restore(seq, until, io);
                } else {
                    r.grant(seq, until, flags);
                }
                busy = true;
            }
            loop {
                match r.recv.recv_from(&mut buf) {
                    Ok((n, _)) => {
                        let d = std::mem::take(&mut buf);
                        r.datagram(&d[..n], io);
                        buf = d;
                        busy = true;
                    }
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                    Err(e) => return Err(e.into()),
                }
            }
            busy |= r.send_due();
            r.check_grants(io);
            if let Some(e) = r.failed.take() {
                return Err(e);
            }
            if last_notify_poll.elapsed() >= Duration::from_millis(2) {
                last_notify_poll = Instant::now();
                match listener.try_next()? {
                    Some(Notification::PauseStop) => break true,
                    Some(other) => {
                        tracing::warn!(?other, "unexpected notification while running; ignored")
                    }
                    None => {}
                }
            }
            if !busy {
                std::thread::sleep(Duration::from_micros(100));
            }
        };
        // Drain what is still in flight.
        r.recv.set_nonblocking(false)?;
        r.recv.set_read_timeout(Some(Duration::from_millis(20)))?;
        while let Ok((n, _)) = r.recv.recv_from(&mut buf) {
            let d = std::mem::take(&mut buf);
            r.datagram(&d[..n], io);
            buf = d;
        }
        r.check_grants(io);
        tracing::info!(stats = ?r.stats, "run ended");
        io.state("stopped");
        if !ended || cfg.once {
            return Ok(stats);
        }
    }
}

/// Loopback boards (hipponav's board side) get a loopback sender.
fn ip_any_loopback() -> IpAddr {
    [127, 0, 0, 1].into()
}
