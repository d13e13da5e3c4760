//! spiking-core: owns the SNN ([`brain::Brain`]) and its tick clock (docs/architecture.md#processes, docs/architecture.md#clock-protocol).
//!
//! In: `core/inject` (IL spike batches stamped with the tick the injector emits
//! them) and `core/grant`. Out: `core/spikes` (every IL echo / OL / PPC-out spike,
//! one batch per tick and population, split at [`protocol::MAX_SPIKES`]),
//! `core/weights` (snapshots on request), `core/reached`, `status`.
//!
//! * **Lockstep**: a grant `until = T` simulates every tick ≤ T, publishes all their
//!   spikes, then (with [`grant_flags::SNAPSHOT`]) a weight snapshot, then
//!   `reached{seq, tick = T}`. A grant with `T < now` is answered at once with the
//!   last simulated tick, which is how a restarted planner learns the core's time.
//! * **Real-time**: tick k is due at `start + k ms` (absolute deadlines, no drift);
//!   injections are applied at their tick, or at the next simulated tick if they
//!   arrive late (counted). Grants are answered once their tick has passed, and a
//!   `reached{seq: 0}` with the worst lateness goes out every `report_every` ticks.
use anyhow::Context as _;
use brain::{Brain, OutSpike};
use bus::{Bus, BusError, Publisher, Subscriber};
use clock::Lateness;
use protocol::{
    grant_flags, topics, Grant, Population, Reached, ServiceState, SpikeBatch, Status, WeightChunk,
    MAX_SPIKES, WEIGHT_CHUNK,
};
use runtime::placement;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub mod journal;
pub use journal::Journal;

/// Builds the network as it was at the start of the run (a RESTORE rebuilds it and
/// replays the journal).
pub type BrainFactory = Box<dyn Fn() -> anyhow::Result<Brain> + Send>;

pub const SERVICE: &str = "spiking-core";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    Lockstep,
    Realtime,
}

#[derive(Clone, Debug)]
pub struct Options {
    pub clock: Clock,
    /// Real-time: publish a periodic `reached` every this many ticks.
    pub report_every: u64,
    /// Return from `run` after a grant with [`grant_flags::FINISH`] was answered.
    pub exit_on_finish: bool,
    /// Publish the IL echo of injected spikes on `core/spikes`.
    pub echo_il: bool,
    /// Real time: write tick lateness / late injections / drift to this JSON file at
    /// every checkpoint and snapshot grant (the map-store puts it in summary.json).
    pub timing_out: Option<std::path::PathBuf>,
    /// Real time: the tick thread's scheduling policy as set at the start (`other`,
    /// `fifo:50`, ...), reported in core_timing.json.
    pub tick_sched: String,
    /// Real time: how long before a tick the wait stops sleeping and polls
    /// (≥ the tick: it never sleeps).
    pub deadline_spin: Duration,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            clock: Clock::Lockstep,
            report_every: 100,
            exit_on_finish: true,
            echo_il: true,
            timing_out: None,
            tick_sched: "other".into(),
            deadline_spin: clock::DEADLINE_SPIN,
        }
    }
}

/// Counters, reported in the final status and tests.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    pub grants: u64,
    pub injected: u64,
    /// Injections dropped: unknown population, bad neuron, or (lockstep) past tick.
    pub rejected: u64,
    /// Real-time: injections that arrived after their tick and were applied later.
    pub late: u64,
    pub batches: u64,
    pub snapshots: u64,
    /// Real-time: worst lateness of a tick start over the whole run, µs.
    pub max_late_us: u64,
    /// Checkpoints made durable (journal marks) and rewinds done.
    pub checkpoints: u64,
    pub restores: u64,
    pub failed_restores: u64,
    pub checkpoint_write_us_total: u64,
    pub checkpoint_write_us_max: u64,
    /// Lockstep: wall time in grants (injections in → Reached out), and its
    /// parts: applying queued injections, the network simulation, publishing the
    /// spikes, the flags (checkpoint, snapshot, finish) and sending Reached
    /// (a wake-up of the planner if it sleeps).
    pub grant_us_total: u64,
    pub drain_us_total: u64,
    pub simulate_us_total: u64,
    pub publish_us_total: u64,
    pub flags_us_total: u64,
    pub reached_us_total: u64,
    /// This process's blocking receives (filled in when the stats are logged).
    pub bus_waits: bus::WaitStats,
}

pub struct Core {
    brain: Brain,
    opts: Options,
    injects: Subscriber<SpikeBatch>,
    grants: Subscriber<Grant>,
    spikes: Publisher<SpikeBatch>,
    reached: Publisher<Reached>,
    weights: Publisher<WeightChunk>,
    status: Publisher<Status>,
    out: Vec<OutSpike>,
    pub stats: Stats,
    running: bool,
    finished: bool,
    journal: Option<Journal>,
    factory: Option<BrainFactory>,
    /// Real time: the time base was reset (a RESTORE moved the clock).
    rebase: bool,
    /// Real time: lateness of the tick starts, µs.
    late_us: Lateness,
    /// The clock and injection count at the last CHECKPOINT grant: without a journal a
    /// RESTORE to exactly that point (nothing injected since) is still exact.
    last_checkpoint: Option<(u64, u64)>,
    /// Writes core_timing.json (None: no --timing-out).
    timing_file: Option<TimingFile>,
    /// When core_timing.json was last written, or the core started (checkpoints
    /// refresh it at most once per TIMING_EVERY; the finish always).
    timing_written: Option<Instant>,
    /// core_timing.json is to be rewritten once the current grant is answered.
    timing_due: bool,
    rt_started: Option<(Instant, u64)>,
    wall_ms_before: f64,
    ticks_before: u64,
    /// Lockstep: injections received for ticks after the grant being served, in
    /// arrival order. A planner that does not wait for a checkpoint grant's answer
    /// sends the next step's injections meanwhile; they are applied after the
    /// checkpoint, so that it covers exactly the injections before its tick.
    early: Vec<SpikeBatch>,
}

/// Real-time pacing figures (docs/architecture.md#clock-protocol): how late ticks started, how many injections
/// missed their tick, and how far the clock drifted from the wall.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Timing {
    pub ticks: u64,
    pub late_p50_us: u64,
    pub late_p99_us: u64,
    pub late_max_us: u64,
    /// Injected spikes applied after their tick.
    pub late_injections: u64,
    /// Wall time minus simulated time, ms (positive: the clock fell behind).
    pub drift_ms: f64,
    pub drift_pct: f64,
    /// Durable checkpoints (journal marks): how many, bytes written, write time.
    pub checkpoints: u64,
    pub journal_bytes: u64,
    pub checkpoint_write_us_total: u64,
    pub checkpoint_write_us_max: u64,
    pub restores: u64,
    /// Real time: the tick thread's scheduling policy (`other`, `fifo:50`, ...).
    pub tick_sched: String,
    /// Real time: the last µs before each tick polled, not slept (--rt-spin-us).
    pub tick_spin_us: u64,
}

/// Real time: a tick this late (µs) is logged with where the time went: the
/// first of each [`LATE_WARN_EVERY`], and within it one twice as late as the
/// last logged (so the worst is logged within 2×, in at most ~20 lines a
/// second). A warning per late tick would slow a core that fell behind so much
/// that it never caught up (seen: 17 s behind on a loaded machine at the normal
/// policy).
const LATE_WARN_US: u64 = 1000;
const LATE_WARN_EVERY: Duration = Duration::from_secs(1);

/// The thread that replaces core_timing.json. A write and rename takes ~0.3 ms
/// and at times 3 ms (seen in real-time runs): on the tick thread that started
/// the next ticks as late. It runs at the normal policy, whatever the core's.
struct TimingFile {
    tx: Option<mpsc::SyncSender<(Timing, Option<mpsc::SyncSender<()>>)>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TimingFile {
    fn spawn(path: PathBuf) -> anyhow::Result<TimingFile> {
        let (tx, rx) = mpsc::sync_channel::<(Timing, Option<mpsc::SyncSender<()>>)>(1);
        let thread = std::thread::Builder::new()
            .name("core-timing".into())
            .spawn(move || {
                // Threads inherit the creator's policy: file writes are not real-time work.
                let _ = placement::set_this_thread(placement::Sched::Other);
                for (t, done) in rx {
                    write_timing_file(&path, &t);
                    if let Some(d) = done {
                        let _ = d.send(());
                    }
                }
            })
            .context("starting the core_timing.json writer thread")?;
        Ok(TimingFile {
            tx: Some(tx),
            thread: Some(thread),
        })
    }

    fn write(&self, t: Timing, wait: bool) {
        let Some(tx) = &self.tx else { return };
        if wait {
            let (done, on_disk) = mpsc::sync_channel(1);
            if tx.send((t, Some(done))).is_ok() {
                let _ = on_disk.recv();
            }
        } else {
            // Full: a write is under way; the next refresh (≤ TIMING_EVERY) or the
            // finish carries newer figures.
            let _ = tx.try_send((t, None));
        }
    }
}

impl Drop for TimingFile {
    /// The last write finishes before the core goes (no .tmp file left behind).
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn write_timing_file(f: &Path, t: &Timing) {
    let tmp = f.with_extension("json.tmp");
    let r = serde_json::to_string_pretty(t)
        .map_err(anyhow::Error::from)
        .and_then(|j| std::fs::write(&tmp, j + "\n").map_err(anyhow::Error::from))
        .and_then(|_| std::fs::rename(&tmp, f).map_err(anyhow::Error::from));
    if let Err(e) = r {
        tracing::warn!(file = %f.display(), "timing not written: {e}");
    }
}

/// Longest a checkpoint leaves core_timing.json unrefreshed.
const TIMING_EVERY: Duration = Duration::from_secs(1);

fn bus_err(e: BusError) -> anyhow::Error {
    anyhow::anyhow!(e)
}

impl Core {
    /// Open every topic (subscribers first, so nothing sent after this returns is lost).
    pub fn open(bus: &Bus, brain: Brain, opts: Options) -> anyhow::Result<Core> {
        let status = bus.publisher(topics::STATUS).map_err(bus_err)?;
        let _ = status.send(&Status::new(
            SERVICE,
            ServiceState::Starting,
            "opening topics",
        ));
        let timing_file = match &opts.timing_out {
            Some(f) => Some(TimingFile::spawn(f.clone())?),
            None => None,
        };
        let core = Core {
            injects: bus.subscriber(topics::CORE_INJECT).map_err(bus_err)?,
            grants: bus.subscriber(topics::CORE_GRANT).map_err(bus_err)?,
            // A restarted core replays a journal: its first spikes are a burst.
            spikes: bus
                .publisher(topics::CORE_SPIKES)
                .map_err(bus_err)?
                .bursting(),
            reached: bus.publisher(topics::CORE_REACHED).map_err(bus_err)?,
            weights: bus
                .publisher(topics::CORE_WEIGHTS)
                .map_err(bus_err)?
                .bursting(),
            status,
            brain,
            opts,
            out: Vec::with_capacity(4096),
            stats: Stats::default(),
            running: false,
            finished: false,
            journal: None,
            factory: None,
            rebase: false,
            late_us: Lateness::default(),
            last_checkpoint: None,
            timing_file,
            timing_written: Some(Instant::now()),
            timing_due: false,
            rt_started: None,
            wall_ms_before: 0.0,
            ticks_before: 0,
            early: Vec::new(),
        };
        let l = core.brain.layout();
        let detail = format!(
            "{}x{} grid, {:?} clock, now {}",
            l.width,
            l.height,
            core.opts.clock,
            core.brain.now()
        );
        let _ = core
            .status
            .send(&Status::new(SERVICE, ServiceState::Ready, &detail));
        Ok(core)
    }

    /// Make checkpoints durable in `journal` (already replayed into the brain) and
    /// rebuild the network with `factory` on a RESTORE.
    pub fn with_journal(mut self, journal: Journal, factory: BrainFactory) -> Core {
        self.journal = Some(journal);
        self.factory = Some(factory);
        self
    }

    pub fn journal(&self) -> Option<&Journal> {
        self.journal.as_ref()
    }

    pub fn brain(&self) -> &Brain {
        &self.brain
    }

    pub fn finished(&self) -> bool {
        self.finished
    }

    /// The last simulated tick (0 before anything ran).
    fn last_tick(&self) -> u64 {
        self.brain.now().saturating_sub(1)
    }

    /// Apply every queued injection. Lockstep: a spike for a past tick is rejected;
    /// real-time: it is applied at the next tick and counted late.
    pub fn drain_injects(&mut self) -> anyhow::Result<usize> {
        self.drain_injects_until(u64::MAX)
    }

    /// [`Core::drain_injects`] for the ticks up to `until`; later ones wait in
    /// `early` for a grant that covers them.
    fn drain_injects_until(&mut self, until: u64) -> anyhow::Result<usize> {
        let mut n = 0;
        if !self.early.is_empty() {
            for b in std::mem::take(&mut self.early) {
                if b.tick <= until {
                    n += 1;
                    self.apply_inject(&b);
                } else {
                    self.early.push(b);
                }
            }
        }
        while let Some(b) = self.injects.try_recv().map_err(bus_err)? {
            if b.tick > until {
                self.early.push(b);
                continue;
            }
            n += 1;
            self.apply_inject(&b);
        }
        Ok(n)
    }

    /// Lockstep, between grants: take what is queued off the bus (its buffer stays
    /// free) and leave it for the grant that covers it.
    fn hold_injects(&mut self) -> anyhow::Result<()> {
        while let Some(b) = self.injects.try_recv().map_err(bus_err)? {
            self.early.push(b);
        }
        Ok(())
    }

    fn apply_inject(&mut self, b: &SpikeBatch) {
        match b.population() {
            Ok(Population::Il) => {}
            Ok(p) => {
                tracing::warn!(tick = b.tick, population = ?p, "core/inject: only IL can be injected; batch dropped");
                self.stats.rejected += b.neurons.len() as u64;
                return;
            }
            Err(e) => {
                tracing::warn!(error = %e, "core/inject: batch dropped");
                self.stats.rejected += b.neurons.len() as u64;
                return;
            }
        }
        let mut tick = b.tick;
        if tick < self.brain.now() && self.opts.clock == Clock::Realtime {
            self.stats.late += b.neurons.len() as u64;
            tick = self.brain.now();
        }
        let mut accepted: [u32; MAX_SPIKES] = [0; MAX_SPIKES];
        let mut na = 0;
        for &neuron in b.neurons.as_slice() {
            match self.brain.inject(tick, neuron) {
                Ok(()) => {
                    self.stats.injected += 1;
                    if na < MAX_SPIKES {
                        accepted[na] = neuron;
                        na += 1;
                    }
                }
                Err(e) => {
                    self.stats.rejected += 1;
                    tracing::warn!(error = %e, "core/inject: spike dropped");
                }
            }
        }
        if let Some(j) = &mut self.journal {
            j.inject(tick, &accepted[..na]);
        }
    }

    /// Simulate up to `until` and publish the spikes (no-op if already there).
    fn simulate(&mut self, until: u64) -> anyhow::Result<()> {
        if until < self.brain.now() {
            return Ok(());
        }
        let mut out = std::mem::take(&mut self.out);
        out.clear();
        let t = Instant::now();
        self.brain.run_until(until, &mut |s| out.push(s));
        self.stats.simulate_us_total += t.elapsed().as_micros() as u64;
        let t = Instant::now();
        let r = self.publish_spikes(&out);
        self.stats.publish_us_total += t.elapsed().as_micros() as u64;
        self.out = out;
        r
    }

    /// One batch per (tick, population) in the order Il, Ol, PpcOut, split at 64
    /// (`protocol::output_batches`), each written straight into its loaned sample.
    fn publish_spikes(&mut self, out: &[OutSpike]) -> anyhow::Result<()> {
        let echo_il = self.opts.echo_il;
        let (spikes, stats) = (&self.spikes, &mut self.stats);
        protocol::output_batches(
            out,
            |s| (s.tick, s.pop, s.neuron),
            |tick, pop, neurons| {
                if pop == Population::Il && !echo_il {
                    return Ok(());
                }
                spikes
                    .send_in_place(|b: &mut SpikeBatch| b.fill(tick, pop.code(), neurons))
                    .map_err(bus_err)?
                    .map_err(|e| anyhow::anyhow!("core/spikes batch: {e:?}"))?;
                stats.batches += 1;
                Ok(())
            },
        )
    }

    /// Publish the CA3cue→CA3cont matrix in chunks; id = the tick it was taken at.
    pub fn publish_snapshot(&mut self) -> anyhow::Result<()> {
        let tick = self.last_tick();
        let cues = self.brain.layout().positions();
        let contents = 8u32;
        let mut flat = vec![0f32; (cues * contents) as usize];
        for (c, k, w) in self.brain.ca3_weights() {
            if c < cues && k < contents {
                // Weights are multiples of 2^-n (n ≤ 15) below 2^4: exact in f32.
                flat[(c * contents + k) as usize] = w as f32;
            }
        }
        let chunks = flat.len().div_ceil(WEIGHT_CHUNK) as u32;
        for (j, w) in flat.chunks(WEIGHT_CHUNK).enumerate() {
            self.weights
                .send_in_place(|c: &mut WeightChunk| {
                    c.fill(tick, cues, contents, (j * WEIGHT_CHUNK) as u32, chunks, w)
                })
                .map_err(bus_err)?
                .map_err(|e| anyhow::anyhow!("core/weights chunk: {e:?}"))?;
        }
        self.stats.snapshots += 1;
        Ok(())
    }

    fn send_reached(&mut self, seq: u64, max_late_us: u64) -> anyhow::Result<()> {
        let r = Reached {
            seq,
            tick: self.last_tick(),
            batches: self.stats.batches,
            max_late_us,
        };
        self.reached.send(&r).map_err(bus_err)
    }

    /// The real-time figures so far.
    pub fn timing(&self) -> Timing {
        let l = &self.late_us;
        let (wall_ms, ticks) = match self.rt_started {
            Some((at, t0)) => (
                self.wall_ms_before + at.elapsed().as_secs_f64() * 1000.0,
                self.ticks_before + self.brain.now().saturating_sub(t0),
            ),
            None => (self.wall_ms_before, self.ticks_before),
        };
        Timing {
            ticks: l.count(),
            late_p50_us: l.quantile(0.5),
            late_p99_us: l.quantile(0.99),
            late_max_us: l.max(),
            late_injections: self.stats.late,
            drift_ms: wall_ms - ticks as f64,
            drift_pct: if ticks > 0 {
                100.0 * (wall_ms - ticks as f64) / ticks as f64
            } else {
                0.0
            },
            checkpoints: self.stats.checkpoints,
            journal_bytes: self.journal.as_ref().map(|j| j.written).unwrap_or(0),
            checkpoint_write_us_total: self.stats.checkpoint_write_us_total,
            checkpoint_write_us_max: self.stats.checkpoint_write_us_max,
            restores: self.stats.restores,
            tick_sched: self.opts.tick_sched.clone(),
            tick_spin_us: self.opts.deadline_spin.as_micros() as u64,
        }
    }

    /// core_timing.json brought up to date: `wait` until it is on disk (the
    /// finish), else handed to its writer (a write still in progress skips this one).
    fn write_timing(&mut self, wait: bool) {
        self.timing_written = Some(Instant::now());
        if let Some(f) = &self.timing_file {
            f.write(self.timing(), wait);
        }
    }

    fn finish_flags(&mut self, g: &Grant) -> anyhow::Result<()> {
        if g.flags & grant_flags::CHECKPOINT != 0 {
            self.last_checkpoint = Some((self.brain.now(), self.stats.injected));
            if let Some(j) = &mut self.journal {
                let t = Instant::now();
                j.mark(self.brain.now())?;
                let us = t.elapsed().as_micros() as u64;
                self.stats.checkpoints += 1;
                self.stats.checkpoint_write_us_total += us;
                self.stats.checkpoint_write_us_max = self.stats.checkpoint_write_us_max.max(us);
            }
        }
        // A write is a file replaced on disk (~0.3 ms): at every checkpoint that
        // was a third of a 6×6 run's grant time, and even after Reached it holds
        // up the next grant, sent a few µs later. So it is refreshed once a
        // TIMING_EVERY of the core's life (a short run writes it at the finish
        // only); what a crash can lose of it is rewritten by the restarted core.
        let due = self
            .timing_written
            .is_none_or(|t| t.elapsed() >= TIMING_EVERY);
        if g.flags & grant_flags::FINISH != 0 {
            // Before the final snapshot: the map-store reads it with that snapshot.
            self.write_timing(true);
        } else if g.flags & grant_flags::CHECKPOINT != 0 && due {
            // After Reached (after_reached): off the planner's critical path.
            self.timing_due = true;
        }
        if g.flags & grant_flags::SNAPSHOT != 0 {
            self.publish_snapshot()?;
        }
        Ok(())
    }

    /// RESTORE `g.until`: back to the durable state whose next tick is `g.until`.
    /// Injections still queued belong to the branch being abandoned and are dropped.
    /// Returns false if there is no such state (answered with RESTORE_FAILED).
    fn restore(&mut self, g: &Grant) -> anyhow::Result<bool> {
        let mut dropped = 0u64;
        for b in std::mem::take(&mut self.early) {
            dropped += b.neurons.len() as u64;
        }
        while let Some(b) = self.injects.try_recv().map_err(bus_err)? {
            dropped += b.neurons.len() as u64;
        }
        let target = g.until;
        let ok = match &self.journal {
            Some(j) => j.has_mark(target),
            None => {
                (target == 0 && self.brain.now() == 0 && self.stats.injected == 0)
                    || (dropped == 0
                        && self.last_checkpoint == Some((target, self.stats.injected))
                        && self.brain.now() == target)
            }
        };
        if !ok {
            self.stats.failed_restores += 1;
            let why = match &self.journal {
                Some(j) => format!(
                    "no durable state with next tick {target} in {} (checkpoints at {:?}); the network is at tick {}",
                    j.path().display(),
                    j.marks(),
                    self.brain.now()
                ),
                None => format!(
                    "no journal (--journal): cannot rewind to tick {target} from tick {}",
                    self.brain.now()
                ),
            };
            tracing::error!("restore failed: {why}");
            let _ = self.status.send(&Status::new(
                SERVICE,
                ServiceState::Running,
                &format!("restore failed: {why}"),
            ));
            return Ok(false);
        }
        let clean = self.brain.now() == target
            && self
                .journal
                .as_ref()
                .is_none_or(|j| !j.dirty() && j.marks().last().copied().unwrap_or(0) == target);
        if !clean {
            let t0 = Instant::now();
            let factory = self
                .factory
                .as_ref()
                .ok_or_else(|| anyhow::anyhow!("RESTORE without a network factory"))?;
            let mut brain = factory()?;
            if let Some(j) = self.journal.as_mut() {
                j.rewind(target, &mut brain)?;
            }
            self.brain = brain;
            tracing::info!(
                target,
                dropped_injections = dropped,
                ms = t0.elapsed().as_millis() as u64,
                "rewound to a checkpoint"
            );
        }
        self.stats.restores += 1;
        self.rebase = true;
        Ok(true)
    }

    fn answer_restore(&mut self, g: &Grant) -> anyhow::Result<()> {
        self.mark_running();
        self.stats.grants += 1;
        let ok = self.restore(g)?;
        let r = Reached {
            seq: g.seq,
            tick: self.last_tick(),
            batches: self.stats.batches,
            max_late_us: if ok { 0 } else { grant_flags::RESTORE_FAILED },
        };
        self.reached.send(&r).map_err(bus_err)
    }

    fn after_reached(&mut self, g: &Grant) {
        if std::mem::take(&mut self.timing_due) {
            self.write_timing(false);
        }
        if g.flags & grant_flags::FINISH != 0 {
            self.finished = true;
            let s = &self.stats;
            let detail = format!(
                "finished at tick {}: {} grants, {} spikes injected, {} rejected, {} late, {} batches, max late {} us",
                self.last_tick(),
                s.grants,
                s.injected,
                s.rejected,
                s.late,
                s.batches,
                s.max_late_us
            );
            tracing::info!("{detail}");
            let _ = self
                .status
                .send(&Status::new(SERVICE, ServiceState::Done, &detail));
        }
    }

    fn mark_running(&mut self) {
        if !self.running {
            self.running = true;
            let _ = self
                .status
                .send(&Status::new(SERVICE, ServiceState::Running, "first grant"));
        }
    }

    /// Lockstep handling of one grant: injections queued before it are applied first.
    pub fn handle_grant(&mut self, g: Grant) -> anyhow::Result<()> {
        let _span =
            tracing::debug_span!("grant", seq = g.seq, until = g.until, flags = g.flags).entered();
        if g.flags & grant_flags::RESTORE != 0 {
            return self.answer_restore(&g);
        }
        self.mark_running();
        self.stats.grants += 1;
        let t = Instant::now();
        // The planner publishes its injections before the grant; they are queued now.
        self.drain_injects_until(g.until)?;
        self.stats.drain_us_total += t.elapsed().as_micros() as u64;
        self.simulate(g.until)?;
        let tf = Instant::now();
        self.finish_flags(&g)?;
        self.stats.flags_us_total += tf.elapsed().as_micros() as u64;
        let tr = Instant::now();
        self.send_reached(g.seq, 0)?;
        self.stats.reached_us_total += tr.elapsed().as_micros() as u64;
        self.stats.grant_us_total += t.elapsed().as_micros() as u64;
        tracing::debug!(
            now = self.brain.now(),
            batches = self.stats.batches,
            "reached"
        );
        self.after_reached(&g);
        Ok(())
    }

    /// Serve until shutdown (or FINISH with `exit_on_finish`).
    pub fn run(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        match self.opts.clock {
            Clock::Lockstep => self.run_lockstep(stop),
            Clock::Realtime => self.run_realtime(stop),
        }
    }

    fn done(&self, stop: &AtomicBool) -> bool {
        stop.load(Ordering::Relaxed) || (self.finished && self.opts.exit_on_finish)
    }

    fn run_lockstep(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        while !self.done(stop) {
            // Bounded wait so a shutdown signal is noticed; wakes at once on a message.
            bus::wait_any(&[&self.grants, &self.injects], Duration::from_millis(200))
                .map_err(bus_err)?;
            self.hold_injects()?;
            while let Some(g) = self.grants.try_recv().map_err(bus_err)? {
                self.handle_grant(g)?;
                if self.done(stop) {
                    break;
                }
            }
        }
        Ok(())
    }

    fn run_realtime(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        // Before the clock starts: the first batch's wait for observers that have
        // not looked at the topic yet (up to the connect wait, 50 ms) made tick
        // 80 start 49 ms late on a loaded host.
        self.spikes.connect_subscribers_now();
        self.weights.connect_subscribers_now();
        let mut start = Instant::now();
        let mut t0 = self.brain.now();
        let mut pending: Vec<Grant> = Vec::new();
        let mut late_window = 0u64;
        let mut next_report = t0 + self.opts.report_every.max(1);
        // The previous tick's work (simulate, answer grants), for the late-tick warning.
        let (mut last_work, mut last_grants) = (Duration::ZERO, 0u32);
        // When this window of late-tick warnings began, the latest logged in it,
        // and late ticks not logged since the last warning.
        let (mut warned, mut warned_late, mut unwarned) = (None::<Instant>, 0u64, 0u64);
        while !self.done(stop) {
            // A RESTORE is answered at once (it moves the clock, so it cannot wait for
            // a tick), and the wall-clock time base restarts at the restored tick.
            if let Some(i) = pending
                .iter()
                .position(|g| g.flags & grant_flags::RESTORE != 0)
            {
                let g = pending.remove(i);
                pending.clear();
                self.answer_restore(&g)?;
            }
            if self.rebase || self.rt_started.is_none() {
                if let Some((at, t)) = self.rt_started {
                    self.wall_ms_before += at.elapsed().as_secs_f64() * 1000.0;
                    self.ticks_before += self.brain.now().saturating_sub(t);
                }
                self.rebase = false;
                start = Instant::now();
                t0 = self.brain.now();
                self.rt_started = Some((start, t0));
                next_report = t0 + self.opts.report_every.max(1);
            }
            let k = self.brain.now();
            let due = start + Duration::from_millis(k - t0);
            // The longest one step of the wait took beyond the sleep it asked for
            // (a late wake-up, or the CPU given to someone else between polls).
            let (mut overrun, mut overrun_in_sleep) = (Duration::ZERO, false);
            loop {
                let now = Instant::now();
                if now >= due {
                    break;
                }
                let left = due - now;
                let spin = self.opts.deadline_spin;
                let asked = if left > spin {
                    // Sleeps on the topic's doorbell (bus futex): wakes early for a message.
                    bus::wait_any(&[&self.grants, &self.injects], left - spin).map_err(bus_err)?;
                    Some(left - spin)
                } else {
                    // The last stretch before the tick is polled, not slept: a kernel
                    // wake-up is tens of µs late on a VM, a yield loop a few µs.
                    std::thread::yield_now();
                    None
                };
                self.drain_injects()?;
                while let Some(g) = self.grants.try_recv().map_err(bus_err)? {
                    pending.push(g);
                }
                let over = now.elapsed().saturating_sub(asked.unwrap_or_default());
                if over > overrun {
                    (overrun, overrun_in_sleep) = (over, asked.is_some());
                }
                if stop.load(Ordering::Relaxed) {
                    return Ok(());
                }
                if pending.iter().any(|g| g.flags & grant_flags::RESTORE != 0) {
                    break;
                }
            }
            self.drain_injects()?;
            while let Some(g) = self.grants.try_recv().map_err(bus_err)? {
                pending.push(g);
            }
            if pending.iter().any(|g| g.flags & grant_flags::RESTORE != 0) {
                continue;
            }
            let now = Instant::now();
            let late = now.saturating_duration_since(due).as_micros() as u64;
            self.late_us.record(late);
            late_window = late_window.max(late);
            self.stats.max_late_us = self.stats.max_late_us.max(late);
            if late >= LATE_WARN_US {
                unwarned += 1;
            }
            let new_window = warned.is_none_or(|t| t.elapsed() >= LATE_WARN_EVERY);
            if late >= LATE_WARN_US && (new_window || late >= 2 * warned_late) {
                if new_window {
                    warned = Some(now);
                }
                warned_late = late;
                // Where the time went: the previous tick's own work, or the
                // wait for this one (a late wake-up, a CPU given to someone else).
                tracing::warn!(
                    tick = k,
                    late_us = late,
                    late_ticks = std::mem::take(&mut unwarned),
                    prev_work_us = last_work.as_micros() as u64,
                    prev_grants = last_grants,
                    wait_overrun_us = overrun.as_micros() as u64,
                    overrun_in = if overrun_in_sleep { "sleep" } else { "poll" },
                    "real time: a tick started late"
                );
            }
            let work = Instant::now();
            self.simulate(k)?;
            last_grants = 0;
            // Grants whose tick has passed are answered now, in arrival order.
            let mut i = 0;
            while i < pending.len() {
                if pending[i].until <= k {
                    let g = pending.remove(i);
                    self.mark_running();
                    self.stats.grants += 1;
                    self.finish_flags(&g)?;
                    self.send_reached(g.seq, late_window)?;
                    self.after_reached(&g);
                    last_grants += 1;
                } else {
                    i += 1;
                }
            }
            if k + 1 >= next_report {
                self.send_reached(0, late_window)?;
                late_window = 0;
                next_report = k + 1 + self.opts.report_every.max(1);
            }
            last_work = work.elapsed();
        }
        Ok(())
    }
}

/// Parse a final_w.txt-style weight list `[[cue, content, w], ...]`.
pub fn parse_weights(text: &str, file: &str) -> anyhow::Result<Vec<(u32, u32, f64)>> {
    let v: Vec<(u32, u32, f64)> = serde_json::from_str(text).map_err(|e| {
        anyhow::anyhow!(
            "{file}: expected a list of [cue_index, content_index, weight] triples: {e}"
        )
    })?;
    Ok(v)
}

/// `--restore-from FILE`: CA3 weights from a final_w.txt-style file.
pub fn restore_from_file(brain: &mut Brain, f: &std::path::Path) -> anyhow::Result<usize> {
    let text =
        std::fs::read_to_string(f).map_err(|e| anyhow::anyhow!("reading {}: {e}", f.display()))?;
    let w = parse_weights(&text, &f.display().to_string())?;
    // A whole memory of this grid, not a part of another one (docs/wavefront.md#a-shared-map).
    let n = brain.layout().positions();
    let cues = w.iter().map(|x| x.0 + 1).max().unwrap_or(0);
    if cues != n || w.len() != 8 * n as usize {
        anyhow::bail!(
            "{}: the memory holds {} weights for {cues} positions; the {}×{} network needs {} ({n} positions × 8 states): it was learned on another grid size",
            f.display(),
            w.len(),
            brain.layout().width,
            brain.layout().height,
            8 * n
        );
    }
    brain
        .set_ca3_weights(&w)
        .map_err(|e| anyhow::anyhow!("{}: restoring CA3 weights: {e}", f.display()))?;
    tracing::info!(file = %f.display(), weights = w.len(), "CA3 weights restored");
    Ok(w.len())
}

/// `--restore-db FILE`: CA3 weights from the newest complete snapshot in a map-store
/// database; the clock continues after the snapshot's tick (idle ticks, no output).
/// Returns the snapshot tick, or None if the database holds no snapshot.
pub fn restore_from_db(brain: &mut Brain, db: &std::path::Path) -> anyhow::Result<Option<u64>> {
    let store = store::Store::open_read_only(db)?
        .ok_or_else(|| anyhow::anyhow!("{}: no map-store database there", db.display()))?;
    let Some(s) = store.latest_snapshot()? else {
        tracing::warn!(db = %db.display(), "no complete weight snapshot; starting from fresh weights");
        return Ok(None);
    };
    if s.cues != brain.layout().positions() || s.contents != 8 {
        anyhow::bail!(
            "{}: snapshot {} is {}x{} weights, the network needs {}x8",
            db.display(),
            s.snapshot,
            s.cues,
            s.contents,
            brain.layout().positions()
        );
    }
    brain
        .set_ca3_weights(&s.triples())
        .map_err(|e| anyhow::anyhow!("{}: restoring snapshot {}: {e}", db.display(), s.snapshot))?;
    if s.tick >= brain.now() {
        brain.run_until(s.tick, &mut |_| {});
    }
    tracing::info!(db = %db.display(), tick = s.tick, "CA3 weights restored from snapshot");
    Ok(Some(s.tick))
}
