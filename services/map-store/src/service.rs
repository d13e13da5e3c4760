//! map-store bus glue: commit every map update / checkpoint / pose / weight chunk,
//! acknowledge commits on `map/ack`, and at the end of the run (a terminal
//! checkpoint plus a complete weight snapshot taken at or after it) run the memory
//! sweep and write the result files, then publish `Status Done`.
use bus::{Bus, BusError, Publisher, Subscriber};
use nav::{Spike, World};
use protocol::{
    topics, Checkpoint, MapAck, MapUpdate, Population, Pose, Reached, ServiceState, SpikeBatch,
    Status, WeightChunk,
};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use store::{Snapshot, Store};

pub const SERVICE: &str = protocol::MAP_STORE;

#[derive(Clone, Debug)]
pub struct Options {
    /// Directory for final_map.txt, final_w.txt, summary.json, spike lists.
    pub out: PathBuf,
    pub decoder: brain::Decoder,
    /// Keep the spikes seen on core/spikes for out_mem_spikes.txt etc.
    pub record_spikes: bool,
    /// Return from `run` once the outputs are written.
    pub exit_when_done: bool,
    /// Lockstep: a self-check disagreement fails the run. Real time: it is reported.
    pub lockstep: bool,
    /// The map the core started from (the sweep of a `--memory` it loaded,
    /// docs/wavefront.md#a-shared-map): cells the map log never mentions are expected
    /// to keep it. None: a fresh memory (all unexplored).
    pub initial_map: Option<Vec<u8>>,
    /// Restarted within a run (by the launcher): spike batches the core published
    /// while this store was down come from the planner on `map/replay`. Until the
    /// replay's end, checkpoints are held, not committed or acknowledged, and the
    /// run is not finished: a committed checkpoint must imply its spikes are.
    pub awaiting_replay: bool,
}

/// End-of-run self-check: the memory sweep against the map log (the last
/// acknowledged learned state of every cell).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct SelfCheck {
    pub agree: bool,
    pub mismatches: usize,
    /// (position, swept state, logged state) of every disagreeing cell.
    pub cells: Vec<(u32, u8, u8)>,
}

impl SelfCheck {
    pub fn compare(swept: &[u8], logged: &[u8]) -> SelfCheck {
        let cells: Vec<(u32, u8, u8)> = swept
            .iter()
            .zip(logged)
            .enumerate()
            .filter(|(_, (a, b))| a != b)
            .map(|(i, (&a, &b))| (i as u32 + 1, a, b))
            .collect();
        SelfCheck {
            agree: cells.is_empty() && swept.len() == logged.len(),
            mismatches: cells.len(),
            cells,
        }
    }

    /// "position 11: swept free, map log obstacle; ..."
    pub fn describe(&self) -> String {
        let name = vocab::CellState::name_of;
        self.cells
            .iter()
            .map(|(p, a, b)| format!("position {p}: swept {}, map log {}", name(*a), name(*b)))
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// The self-check failed in lockstep: outputs are written (for inspection) but the run
/// has a wrong map.
#[derive(Debug)]
pub struct SelfCheckFailed(pub String);

impl std::fmt::Display for SelfCheckFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SelfCheckFailed {}

/// What the end of the run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct Finished {
    pub final_map: Vec<u8>,
    pub files: Vec<String>,
    pub snapshot_tick: u64,
}

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    pub updates: u64,
    pub duplicate_updates: u64,
    pub checkpoints: u64,
    pub chunks: u64,
    pub snapshots: u64,
    pub poses: u64,
    pub bad: u64,
    pub spikes: u64,
}

/// Counts the spike batches that arrive against the core's own count of those
/// it published (`Reached::batches`), so that a batch lost for this store fails
/// it instead of leaving a hole in its outputs. A batch is before an answer if
/// its send stamp is (one publisher: the core's tick thread sends both). Off
/// where that cannot be told: a restarted store (its missed batches come from
/// the planner's replay), a restarted core (its count starts again), batches
/// without stamps (a transport that carries none).
#[derive(Debug, Default)]
struct BatchCheck {
    on: bool,
    /// Batches sent before the latest answer judged, and the send stamps of
    /// those received since (in order: one publisher).
    counted: u64,
    since: VecDeque<bus::Stamp>,
    /// The core's count at its latest answer, and answers judged so far.
    core_batches: u64,
    judged: u64,
    /// Answers read, judged after the next full drain of the batches.
    pending: VecDeque<(bus::Stamp, Reached)>,
}

impl BatchCheck {
    fn off(&mut self, why: &str) {
        if self.on {
            tracing::info!(
                why,
                "spike batches no longer counted against the core's count"
            );
        }
        self.on = false;
        self.pending.clear();
        self.since.clear();
    }

    /// A batch sent at `stamp`.
    fn batch(&mut self, stamp: bus::Stamp) {
        if stamp == 0 {
            self.off("batches without send stamps");
        }
        if self.on {
            self.since.push_back(stamp);
        }
    }

    /// After a full drain of the batches: every batch sent before an answer read
    /// before the drain has arrived by now, if it was not lost. A batch received
    /// before its answer was read may have been sent after it, hence the stamps.
    fn settle(&mut self) -> anyhow::Result<()> {
        while let Some((at, r)) = self.pending.pop_front() {
            if !self.on {
                break;
            }
            while self.since.front().is_some_and(|t| *t < at) {
                self.since.pop_front();
                self.counted += 1;
            }
            if r.batches < self.core_batches {
                let why = format!(
                    "the core restarted (its count of batches started again: {} at tick {} seq {} after {})",
                    r.batches, r.tick, r.seq, self.core_batches
                );
                self.off(&why);
                break;
            }
            self.core_batches = r.batches;
            if self.counted > r.batches {
                let why = format!(
                    "{} batches arrived where the core counted {} by tick {} (a second publisher?)",
                    self.counted, r.batches, r.tick
                );
                self.off(&why);
            } else if self.counted < r.batches {
                anyhow::bail!(
                    "core/spikes: {} of the {} spike batches the core had published by tick {} \
                     arrived here; {} lost for this store (a subscriber that did not connect \
                     to the core in time). Exiting: restarted, the store gets what it \
                     missed from the planner's replay",
                    self.counted,
                    r.batches,
                    r.tick,
                    r.batches - self.counted
                );
            } else {
                self.judged += 1;
            }
        }
        Ok(())
    }
}

pub struct MapStore {
    pub store: Store,
    world: World,
    opts: Options,
    updates: Subscriber<MapUpdate>,
    checkpoints: Subscriber<Checkpoint>,
    weights: Subscriber<WeightChunk>,
    poses: Subscriber<Pose>,
    spikes: Option<Subscriber<SpikeBatch>>,
    /// `map/replay` (with `spikes`): the planner's copy of what this store missed.
    replay: Option<Subscriber<SpikeBatch>>,
    /// `core/reached` (with `spikes`), for [`BatchCheck`].
    reached: Option<Subscriber<Reached>>,
    check: BatchCheck,
    /// Waiting for the end of a replay ([`Options::awaiting_replay`]), with the
    /// newest checkpoint held meanwhile and the batches replayed so far.
    awaiting_replay: bool,
    held: Option<Box<Checkpoint>>,
    replayed: u64,
    ack: Publisher<MapAck>,
    status: Publisher<Status>,
    /// Spikes received but not committed yet (committed every poll and before every
    /// checkpoint, so a committed checkpoint implies its spikes are durable).
    recorded: Vec<(u64, u32, u32)>,
    pub stats: Stats,
    pub finished: Option<Finished>,
    pub self_check: Option<SelfCheck>,
    /// Acknowledgements (seq, kind) of the poll's group, sent once it is committed.
    acks: Vec<(u64, u8)>,
}

fn be(e: BusError) -> anyhow::Error {
    anyhow::anyhow!(e)
}

impl MapStore {
    pub fn open(
        bus: &Bus,
        mut store: Store,
        world: World,
        opts: Options,
    ) -> anyhow::Result<MapStore> {
        store.bind_world(&world.name, world.width, world.height)?;
        let status = bus.publisher(topics::STATUS).map_err(be)?;
        let _ = status.send(&Status::new(
            SERVICE,
            ServiceState::Starting,
            "opening topics",
        ));
        // The planner starts beside this process and begins the run once map/update
        // and map/checkpoint have a subscriber: open everything else before them,
        // or the first spikes, weights and poses would go by unrecorded.
        let (spikes, replay, reached) = if opts.record_spikes {
            (
                Some(bus.subscriber(topics::CORE_SPIKES).map_err(be)?),
                Some(bus.subscriber(topics::MAP_REPLAY).map_err(be)?),
                Some(bus.subscriber(topics::CORE_REACHED).map_err(be)?),
            )
        } else {
            (None, None, None)
        };
        let awaiting_replay = opts.awaiting_replay && opts.record_spikes;
        let check = BatchCheck {
            on: opts.record_spikes && !opts.awaiting_replay,
            ..BatchCheck::default()
        };
        let weights = bus.subscriber(topics::CORE_WEIGHTS).map_err(be)?;
        let poses = bus.subscriber(topics::ROBOT_POSE).map_err(be)?;
        let checkpoints = bus.subscriber(topics::MAP_CHECKPOINT).map_err(be)?;
        let ms = MapStore {
            spikes,
            replay,
            reached,
            check,
            awaiting_replay,
            held: None,
            replayed: 0,
            weights,
            poses,
            checkpoints,
            updates: bus.subscriber(topics::MAP_UPDATE).map_err(be)?,
            ack: bus.publisher(topics::MAP_ACK).map_err(be)?,
            status,
            store,
            world,
            opts,
            recorded: Vec::new(),
            stats: Stats::default(),
            finished: None,
            self_check: None,
            acks: Vec::new(),
        };
        // Ready tells a running planner to resend whatever we have not acknowledged.
        let detail = format!(
            "{}: {} updates committed",
            ms.store.path().display(),
            ms.store.update_count()?
        );
        let _ = ms
            .status
            .send(&Status::new(SERVICE, ServiceState::Ready, &detail));
        Ok(ms)
    }

    fn send_ack(&self, seq: u64, kind: u8) -> anyhow::Result<()> {
        self.ack
            .send(&MapAck {
                seq,
                kind,
                _pad: [0; 7],
            })
            .map_err(be)
    }

    /// Handle everything queued now. Returns the number of messages handled.
    ///
    /// What is queued is committed in one transaction and acknowledged after it:
    /// one WAL commit per poll, where one per message made the store the busiest
    /// process of a run (its bursts delayed the robot and the core on a small
    /// machine).
    pub fn poll(&mut self) -> anyhow::Result<usize> {
        self.store.begin_group()?;
        let r = self.poll_queued().and_then(|x| {
            self.store.commit_group()?;
            Ok(x)
        });
        let (n, check_finish) = match r {
            Ok(x) => x,
            Err(e) => {
                // Nothing of this poll is durable: unacknowledged, so the planner resends.
                self.store.rollback_group();
                self.acks.clear();
                return Err(e);
            }
        };
        for (seq, kind) in std::mem::take(&mut self.acks) {
            self.send_ack(seq, kind)?;
        }
        if check_finish && self.finished.is_none() {
            self.try_finish()?;
        }
        Ok(n)
    }

    /// Acknowledge a write once the poll's group is committed.
    fn ack(&mut self, seq: u64, kind: u8) {
        self.acks.push((seq, kind));
    }

    /// [`MapStore::poll`]'s work inside its group: (messages handled, whether the
    /// run may be finished).
    fn poll_queued(&mut self) -> anyhow::Result<(usize, bool)> {
        let mut check_finish = false;
        let mut n = self.drain_replay(&mut check_finish)?;
        n += self.drain_spikes()?;
        n += self.drain_updates()?;
        while let Some(c) = self.checkpoints.try_recv().map_err(be)? {
            n += 1;
            // Every spike, map update and pose up to the checkpoint was published
            // before it: commit them first, so a restarted store that has this
            // checkpoint has them too (and the last checkpoint never finishes the
            // run ahead of the last update still queued).
            n += self.drain_spikes()?;
            n += self.drain_updates()?;
            n += self.drain_poses()?;
            if self.awaiting_replay {
                // Its spikes may be in the replay still to come.
                if self.held.as_ref().is_none_or(|h| h.seq <= c.seq) {
                    self.held = Some(Box::new(c));
                }
                continue;
            }
            self.commit_checkpoint(&c)?;
            check_finish = true;
        }
        if self.awaiting_replay {
            n += self.drain_replay(&mut check_finish)?;
        }
        n += self.drain_poses()?;
        while let Some(c) = self.weights.try_recv().map_err(be)? {
            n += 1;
            self.stats.chunks += 1;
            match self.store.add_weight_chunk(&c) {
                Ok(Some(s)) => {
                    self.stats.snapshots += 1;
                    tracing::info!(
                        snapshot = s.snapshot,
                        tick = s.tick,
                        "weight snapshot complete"
                    );
                    check_finish = true;
                }
                Ok(None) => {}
                Err(e) => {
                    self.stats.bad += 1;
                    tracing::warn!(error = %e, "core/weights chunk dropped");
                }
            }
        }
        if check_finish && self.finished.is_none() {
            // What arrived meanwhile, before the run may be finished.
            n += self.drain_spikes()? + self.drain_updates()? + self.drain_poses()?;
        }
        Ok((n, check_finish))
    }

    /// Commit a checkpoint and acknowledge it (after the group's commit).
    fn commit_checkpoint(&mut self, c: &Checkpoint) -> anyhow::Result<()> {
        if self.store.apply_checkpoint(c)? {
            self.stats.checkpoints += 1;
        }
        self.ack(c.seq, 2);
        Ok(())
    }

    /// Record every queued batch of a replay; at its end (with as many batches
    /// as it says were sent) the store stops waiting for it and commits the
    /// checkpoint it held (`check_finish` then set). Returns the number of
    /// messages handled.
    fn drain_replay(&mut self, check_finish: &mut bool) -> anyhow::Result<usize> {
        let Some(r) = &self.replay else {
            return Ok(0);
        };
        let mut n = 0;
        while let Some(b) = r.try_recv().map_err(be)? {
            n += 1;
            if b.is_replay_end() {
                if b.tick != self.replayed {
                    anyhow::bail!(
                        "map/replay: the planner sent {} spike batches, {} arrived: spikes published while this store was down are lost",
                        b.tick,
                        self.replayed
                    );
                }
                if self.awaiting_replay {
                    tracing::info!(
                        batches = self.replayed,
                        "replay of the spikes missed while down complete"
                    );
                }
                self.awaiting_replay = false;
                self.replayed = 0;
                continue;
            }
            self.replayed += 1;
            if matches!(
                b.population(),
                Ok(Population::Il | Population::Ol | Population::PpcOut)
            ) {
                for &neuron in b.neurons.as_slice() {
                    self.recorded.push((b.tick, b.population, neuron));
                }
            }
        }
        if !self.recorded.is_empty() {
            self.stats.spikes += self.store.add_spikes(&self.recorded)?;
            self.recorded.clear();
        }
        if !self.awaiting_replay {
            if let Some(c) = self.held.take() {
                self.commit_checkpoint(&c)?;
                *check_finish = true;
            }
        }
        Ok(n)
    }

    /// Apply every queued map update and acknowledge it.
    fn drain_updates(&mut self) -> anyhow::Result<usize> {
        let mut n = 0;
        while let Some(u) = self.updates.try_recv().map_err(be)? {
            n += 1;
            let np = self.world.positions();
            if u.position == 0 || u.position > np || u.state > 7 {
                self.stats.bad += 1;
                tracing::warn!(
                    seq = u.seq,
                    position = u.position,
                    state = u.state,
                    positions = np,
                    "map/update out of range; dropped (not acknowledged)"
                );
                continue;
            }
            if self.store.apply_update(&u)? {
                self.stats.updates += 1;
            } else {
                self.stats.duplicate_updates += 1;
            }
            // Duplicates are acknowledged too: the first ack may have been lost.
            self.ack(u.seq, 1);
        }
        Ok(n)
    }

    /// Record every queued robot pose.
    fn drain_poses(&mut self) -> anyhow::Result<usize> {
        let mut n = 0;
        while let Some(p) = self.poses.try_recv().map_err(be)? {
            n += 1;
            if self.store.apply_pose(&p)? {
                self.stats.poses += 1;
            }
        }
        Ok(n)
    }

    /// Receive every queued spike batch and commit it (one transaction).
    fn drain_spikes(&mut self) -> anyhow::Result<usize> {
        let mut n = 0;
        // The core's answers first: every batch it sent before one is queued by now.
        if let Some(r) = &self.reached {
            while let Some(x) = r.try_recv_stamped_with(|x, t| (t, *x)).map_err(be)? {
                if x.0 == 0 {
                    // Read from the topic's direct lane: no stamp to order it by.
                    self.check.off("answers without send stamps");
                }
                if self.check.on {
                    self.check.pending.push_back(x);
                }
            }
        }
        if let Some(s) = &self.spikes {
            while let Some((stamp, b)) = s.try_recv_stamped_with(|b, t| (t, *b)).map_err(be)? {
                self.check.batch(stamp);
                n += 1;
                match b.population() {
                    Ok(Population::Il | Population::Ol | Population::PpcOut) => {}
                    _ => continue,
                };
                for &neuron in b.neurons.as_slice() {
                    self.recorded.push((b.tick, b.population, neuron));
                }
            }
        }
        self.check.settle()?;
        if !self.recorded.is_empty() {
            self.stats.spikes += self.store.add_spikes(&self.recorded)?;
            self.recorded.clear();
        }
        Ok(n)
    }

    /// The run is over when the newest checkpoint is terminal and a complete snapshot
    /// was taken at or after its tick.
    fn try_finish(&mut self) -> anyhow::Result<()> {
        if self.awaiting_replay {
            return Ok(());
        }
        let Some(row) = self.store.latest_checkpoint()? else {
            return Ok(());
        };
        let cp: nav::Checkpoint = match serde_json::from_str(&row.json) {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(seq = row.seq, error = %e, "checkpoint JSON is not a controller checkpoint");
                return Ok(());
            }
        };
        if !(cp.finish || cp.unachievable.is_some()) {
            return Ok(());
        }
        let Some(snap) = self.store.latest_snapshot()? else {
            return Ok(());
        };
        if snap.tick + 1 < cp.tick {
            return Ok(());
        }
        match self.write_outputs(&cp, &snap) {
            Ok(f) => {
                let check = self.self_check.clone().unwrap_or(SelfCheck {
                    agree: true,
                    mismatches: 0,
                    cells: vec![],
                });
                if !check.agree && self.opts.lockstep {
                    let detail = format!(
                        "self-check failed: the memory sweep disagrees with the map log in {} cell(s): {} (outputs written to {} for inspection)",
                        check.mismatches,
                        check.describe(),
                        self.opts.out.display()
                    );
                    let _ = self
                        .status
                        .send(&Status::new(SERVICE, ServiceState::Failed, &detail));
                    self.finished = Some(f);
                    return Err(SelfCheckFailed(detail).into());
                }
                if !check.agree {
                    // Real time is not bit-exact (docs/experiments.md#reference-data-formats): reported, not fatal.
                    let msg = format!(
                        "self-check: {} cell(s) disagree (real-time run): {}",
                        check.mismatches,
                        check.describe()
                    );
                    tracing::warn!("{msg}");
                    eprintln!("map-store: {msg}");
                }
                let detail = format!(
                    "outputs written to {}: {}",
                    self.opts.out.display(),
                    f.files.join(", ")
                );
                tracing::info!("{detail}");
                let _ = self
                    .status
                    .send(&Status::new(SERVICE, ServiceState::Done, &detail));
                self.finished = Some(f);
            }
            Err(e) => {
                let _ = self.status.send(&Status::new(
                    SERVICE,
                    ServiceState::Failed,
                    &format!("{e:#}"),
                ));
                return Err(e);
            }
        }
        Ok(())
    }

    fn write_outputs(&mut self, cp: &nav::Checkpoint, snap: &Snapshot) -> anyhow::Result<Finished> {
        let w = &self.world;
        if snap.cues != w.positions() || snap.contents != 8 {
            anyhow::bail!(
                "snapshot {} is {}x{} weights, world {} needs {}x8",
                snap.snapshot,
                snap.cues,
                snap.contents,
                w.name,
                w.positions()
            );
        }
        let weights = snap.triples();
        let t = std::time::Instant::now();
        let (final_map, _) =
            experiment::core::sweep(w.width, w.height, self.opts.decoder, &weights)?;
        let sweep_s = t.elapsed().as_secs_f64();
        let t_read = std::time::Instant::now();
        // The map log as of the terminal checkpoint: what the planner learned and the
        // store acknowledged.
        let row = self.store.latest_checkpoint()?;
        let logged = match &row {
            Some(r) => self.store.map_at(w.width, w.height, r.last_update)?,
            None => self.store.current_map(w.width, w.height)?,
        };
        let mut logged = logged;
        if let Some(init) = &self.opts.initial_map {
            for (l, &i) in logged.iter_mut().zip(init) {
                if *l == vocab::state::UNEXPLORED {
                    *l = i;
                }
            }
        }
        let check = SelfCheck::compare(&final_map, &logged);
        if !check.agree {
            tracing::error!(
                mismatches = check.mismatches,
                cells = %check.describe(),
                "self-check: the memory sweep disagrees with the map log"
            );
        }
        self.self_check = Some(check.clone());
        let spikes: Vec<Spike> = self
            .store
            .spikes()?
            .into_iter()
            .filter_map(|(tick, p, neuron)| {
                let pop = match Population::from_code(p) {
                    Some(p @ (Population::Il | Population::Ol | Population::PpcOut)) => p,
                    _ => return None,
                };
                Some(Spike { tick, pop, neuron })
            })
            .collect();
        let task = cp.task;
        let summary = nav::Summary {
            goal_reached: cp.finish && cp.c == task.goal,
            unachievable: cp.unachievable.is_some(),
            reason: cp.unachievable.clone(),
            iterations: cp.iteration,
            path: cp.path.clone(),
            ticks: cp.tick,
            wall_s: 0.0,
            final_cell: task.pos(cp.c),
            counts: cp.counts.clone(),
        };
        // The robot's stored poses: the whole trajectory, backtracking included.
        let traj: Vec<u32> = std::iter::once(task.pos(task.start))
            .chain(
                self.store
                    .path_cells()?
                    .into_iter()
                    .filter(|c| {
                        c.0 >= 0 && c.1 >= 0 && (c.0 as u32) < w.width && (c.1 as u32) < w.height
                    })
                    .map(|(x, y)| y as u32 * w.width + x as u32 + 1),
            )
            .collect();
        let read_us = t_read.elapsed().as_micros() as u64;
        let t_write = std::time::Instant::now();
        let files = experiment::outputs::write(
            &self.opts.out,
            &experiment::outputs::RunRecord {
                world: w,
                final_map: &final_map,
                weights: &weights,
                spikes: self.opts.record_spikes.then_some(&spikes[..]),
                summary: &summary,
                trajectory: &traj,
                iter1_window: None,
                extra: serde_json::json!({
                    "world": w.name,
                    "width": w.width,
                    "height": w.height,
                    "service": SERVICE,
                    "db": self.store.path().display().to_string(),
                    "snapshot_tick": snap.tick,
                    "sweep_s": sweep_s,
                    "map_updates": self.store.update_count()?,
                    "spikes_recorded": spikes.len(),
                    "current_map": self.store.current_map(w.width, w.height)?,
                    // The planner's own map (its acknowledged learns) beside the sweep.
                    "planner_map": logged,
                    "swept_map": final_map,
                    // The core's figures (spiking-core --timing-out): real-time lateness,
                    // late injections, drift; durable checkpoints written.
                    "core_timing": std::fs::read_to_string(self.opts.out.join("core_timing.json"))
                        .ok()
                        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok()),
                    "self_check": {
                        "agree": check.agree,
                        "mismatches": check.mismatches,
                        "cells": check.cells.iter().map(|(p, s, l)| serde_json::json!({
                            "position": p, "swept": s, "map_log": l,
                        })).collect::<Vec<_>>(),
                        "clock": if self.opts.lockstep { "lockstep" } else { "realtime" },
                    },
                }),
            },
        )?;
        let write_us = t_write.elapsed().as_micros() as u64;
        let t_rec = std::time::Instant::now();
        for f in &files {
            self.store.record_output(f, &self.opts.out.join(f))?;
        }
        tracing::debug!(
            sweep_us = (sweep_s * 1e6) as u64,
            read_us,
            write_us,
            record_us = t_rec.elapsed().as_micros() as u64,
            "outputs timed"
        );
        Ok(Finished {
            final_map,
            files,
            snapshot_tick: snap.tick,
        })
    }

    /// The current decoded map as JSON (what the `map/current` query serves).
    pub fn current_map_json(&self) -> anyhow::Result<serde_json::Value> {
        current_map_json(&self.store, &self.world, "")
    }

    fn wait(&self, d: Duration) -> anyhow::Result<()> {
        match &self.spikes {
            Some(s) => bus::wait_any(
                &[
                    &self.updates,
                    &self.checkpoints,
                    &self.weights,
                    &self.poses,
                    s,
                ],
                d,
            ),
            None => bus::wait_any(
                &[&self.updates, &self.checkpoints, &self.weights, &self.poses],
                d,
            ),
        }
        .map_err(be)?;
        Ok(())
    }

    /// Close the database, then (on return) the ports; the µs the database took.
    pub fn close(self) -> u64 {
        let Self { store, .. } = self;
        let t = std::time::Instant::now();
        drop(store);
        t.elapsed().as_micros() as u64
    }

    pub fn run(&mut self, stop: &AtomicBool) -> anyhow::Result<()> {
        let _ = self
            .status
            .send(&Status::new(SERVICE, ServiceState::Running, "serving"));
        // A store restarted after the last checkpoint and snapshot were committed
        // (killed while writing the outputs) finishes without waiting for a resend.
        if self.finished.is_none() {
            self.try_finish()?;
        }
        while !stop.load(Ordering::Relaxed) {
            self.wait(Duration::from_millis(200))?;
            self.poll()?;
            if self.finished.is_some() && self.opts.exit_when_done {
                break;
            }
        }
        tracing::info!(
            ?self.stats,
            batch_counts_checked = self.check.judged,
            "map-store exiting"
        );
        Ok(())
    }
}

/// `map/current` answer: the decoded map (row-major states, index = position − 1), the
/// robot path and counts; with parameters `position=P` only that cell.
pub fn current_map_json(
    store: &Store,
    w: &World,
    params: &str,
) -> anyhow::Result<serde_json::Value> {
    let cells = store.current_map(w.width, w.height)?;
    // One parameter is supported: position=P (that cell only).
    if let Some(kv) = params.split(['&', ';']).find(|s| !s.is_empty()) {
        let Some(("position", v)) = kv.split_once('=') else {
            anyhow::bail!("unknown query parameter {kv:?} (supported: position=P)");
        };
        let p: u32 = v.parse().map_err(|_| {
            anyhow::anyhow!("position={v:?}: expected a number 1..={}", cells.len())
        })?;
        let Some(&st) = (p as usize).checked_sub(1).and_then(|i| cells.get(i)) else {
            anyhow::bail!("position={p}: outside 1..={}", cells.len());
        };
        return Ok(serde_json::json!({
            "position": p,
            "state": st,
            "name": vocab::CellState::name_of(st),
        }));
    }
    Ok(serde_json::json!({
        "world": w.name,
        "width": w.width,
        "height": w.height,
        "cells": cells,
        "path": store.path_cells()?,
        "updates": store.update_count()?,
        "last_checkpoint": store.latest_checkpoint()?.map(|c| serde_json::json!({
            "seq": c.seq, "iteration": c.iteration, "tick": c.tick,
        })),
    }))
}

/// Serve `hipponav/<robot>/map/current` on Zenoh. Each query reads the database
/// through its own read-only connection (the writer is never blocked by a reader in
/// WAL mode). Keep the returned handle alive.
pub fn serve_current_map(
    session: &bus::zenoh::Session,
    robot: &str,
    db: PathBuf,
    world: World,
) -> anyhow::Result<bus::zenoh::Queryable<()>> {
    let key = format!("hipponav/{robot}/map/current");
    let q = bus::zenoh::declare_json_queryable(session, &key, move |params| {
        let store = Store::open_read_only(&db)
            .map_err(|e| e.to_string())?
            .ok_or_else(|| format!("{}: no map yet", db.display()))?;
        current_map_json(&store, &world, params).map_err(|e| format!("{e:#}"))
    })
    .map_err(be)?;
    tracing::info!(%key, "serving the current map on Zenoh");
    Ok(q)
}
