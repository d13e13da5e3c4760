//! The planner's side of the durable map: every learn becomes a `map/update`, every
//! iteration boundary a `map/checkpoint`; both are kept until the map-store's
//! `map/ack` and resent (after `resend_every`, or at once when the map-store
//! announces a (re)start on `status`). A restarted map-store is also given the
//! core's spike batches it missed, on `map/replay` ([`MapSink::replay_due`]).
use crate::peers::Shared;
use bus::{Bus, Publisher, Subscriber};
use nav::controller::IterationReport;
use nav::{Heading, Observer};
use protocol::{topics, Checkpoint, MapAck, MapUpdate, SpikeBatch};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

pub use crate::peers::MAP_STORE;

/// A checkpoint the run can rewind to: the controller state, its message seq and the
/// last map update before it.
#[derive(Clone, Debug)]
pub struct Consistent {
    pub seq: u64,
    pub last_update: u64,
    pub cp: nav::Checkpoint,
}

/// Waiting was cut short: a process restarted, and the run must rewind or give a
/// restarted map-store what it missed.
#[derive(Debug)]
pub struct RestartNoticed;

impl std::fmt::Display for RestartNoticed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a process restarted")
    }
}

impl std::error::Error for RestartNoticed {}

pub struct MapSink {
    upd: Publisher<MapUpdate>,
    cp: Publisher<Checkpoint>,
    /// To a restarted map-store: the spike batches it missed ([`MapSink::replay_due`]).
    pub replay: Publisher<SpikeBatch>,
    acks: Subscriber<MapAck>,
    peers: Shared,
    pub next_update: u64,
    pub next_checkpoint: u64,
    unacked: BTreeMap<u64, MapUpdate>,
    /// Only the newest checkpoint matters; boxed: 60 KiB.
    pending_cp: Option<PendingCp>,
    last_send: Instant,
    pub resend_every: Duration,
    pub resent: u64,
    pub acked: u64,
    /// The map-store reported Done (outputs written).
    pub store_done: Option<String>,
    /// The map-store reported Failed.
    pub store_failed: Option<String>,
    pub iterations: Vec<IterationReport>,
    /// Checkpoints published and not superseded by a newer acknowledged one.
    published: BTreeMap<u64, Consistent>,
    /// The newest checkpoint the map-store acknowledged (its spikes and updates are
    /// committed with it): where a rewind goes.
    acked_cp: Option<Consistent>,
    /// The map-store restarted and misses the spikes published while it was down:
    /// the planner sends them on `map/replay` once it is ready. A restarted store
    /// acknowledges no checkpoint before the replay's end, so acks stay proof that
    /// the spikes before a checkpoint are stored.
    pub replay_due: bool,
}

impl MapSink {
    pub fn open(
        bus: &Bus,
        first_update: u64,
        first_checkpoint: u64,
        resend_every: Duration,
        peers: Shared,
    ) -> anyhow::Result<MapSink> {
        Ok(MapSink {
            acks: bus.subscriber(topics::MAP_ACK)?,
            peers,
            upd: bus.publisher(topics::MAP_UPDATE)?,
            cp: bus.publisher(topics::MAP_CHECKPOINT)?,
            replay: bus.publisher(topics::MAP_REPLAY)?,
            next_update: first_update.max(1),
            next_checkpoint: first_checkpoint.max(1),
            unacked: BTreeMap::new(),
            pending_cp: None,
            last_send: Instant::now(),
            resend_every,
            resent: 0,
            acked: 0,
            store_done: None,
            store_failed: None,
            iterations: Vec::new(),
            published: BTreeMap::new(),
            acked_cp: None,
            replay_due: false,
        })
    }

    /// The checkpoint a rewind goes to (None: the start of the run).
    pub fn rewind_target(&self) -> Option<Consistent> {
        self.acked_cp.clone()
    }

    /// Scans made before the checkpoint a rewind goes to (0: the start).
    pub fn rewind_target_scans(&self) -> u64 {
        self.acked_cp.as_ref().map_or(0, |c| c.cp.counts.scans)
    }

    /// The tick of the checkpoint a rewind goes to (0: the start): every spike
    /// before it is committed by the map-store.
    pub fn rewind_target_tick(&self) -> u64 {
        self.acked_cp.as_ref().map_or(0, |c| c.cp.tick)
    }

    /// The end of a replay that sent nothing: after a rewind the core publishes
    /// everything after the target again, live. A map-store that restarted
    /// meanwhile waits for this before it acknowledges checkpoints again.
    pub fn replay_nothing(&mut self) {
        if let Err(e) = self.replay.send(&SpikeBatch::replay_end(0)) {
            tracing::warn!(error = %e, "map/replay end not sent");
        }
        self.replay_due = false;
    }

    /// A replay was sent: resend what is unacknowledged after it.
    pub fn replayed(&mut self) {
        self.replay_due = false;
        self.resend_all();
    }

    /// A resumed run: the store's checkpoint counts as acknowledged.
    pub fn set_acked(&mut self, c: Consistent) {
        self.acked_cp = Some(c);
    }

    /// Forget everything after the rewind target: updates and checkpoints are
    /// regenerated, with the same seqs, by the replay.
    pub fn rewind(&mut self) {
        let (last_update, next_cp) = match &self.acked_cp {
            Some(c) => (c.last_update, c.seq + 1),
            None => (0, 1),
        };
        self.unacked.retain(|&seq, _| seq <= last_update);
        if self.pending_cp.as_ref().is_some_and(|c| c.seq >= next_cp) {
            self.pending_cp = None;
        }
        self.published.retain(|&seq, _| seq < next_cp);
        self.next_update = last_update + 1;
        self.next_checkpoint = next_cp;
        self.store_done = None;
        self.store_failed = None;
        self.replay_nothing();
        // The store may have missed what is still unacknowledged.
        self.resend_all();
    }

    pub fn wait_for_store(&self, timeout: Duration) -> bool {
        self.upd.wait_for_subscribers(1, timeout) && self.cp.wait_for_subscribers(1, timeout)
    }

    pub fn unacked(&self) -> usize {
        self.unacked.len() + self.pending_cp.is_some() as usize
    }

    pub fn publish_update(&mut self, position: u32, state: u8, tick: u64) {
        let u = MapUpdate {
            seq: self.next_update,
            tick,
            position,
            state,
            _pad: [0; 3],
        };
        self.next_update += 1;
        if let Err(e) = self.upd.send(&u) {
            // Kept for resend: a lost send is what the ack protocol is for.
            tracing::warn!(error = %e, seq = u.seq, "map/update send failed; will resend");
        }
        self.unacked.insert(u.seq, u);
        self.pump();
    }

    /// Publish the controller state (serialized by nav) as the newest checkpoint.
    pub fn publish_checkpoint(&mut self, cp: &nav::Checkpoint) {
        self.publish_checkpoint_as_of(cp, self.last_update());
    }

    /// The seq of the last map update issued (0: none).
    pub fn last_update(&self) -> u64 {
        self.next_update - 1
    }

    /// [`MapSink::publish_checkpoint`] for a checkpoint taken when `last_update`
    /// was the last update issued (updates issued since belong after it).
    pub fn publish_checkpoint_as_of(&mut self, cp: &nav::Checkpoint, last_update: u64) {
        self.published.insert(
            self.next_checkpoint,
            Consistent {
                seq: self.next_checkpoint,
                last_update,
                cp: cp.clone(),
            },
        );
        let json = match serde_json::to_string(cp) {
            Ok(j) => j,
            Err(e) => {
                tracing::error!(error = %e, "checkpoint not serializable; skipped");
                return;
            }
        };
        if json.len() > protocol::CHECKPOINT_BYTES {
            tracing::warn!(
                bytes = json.len(),
                max = protocol::CHECKPOINT_BYTES,
                "checkpoint too large for one message; skipped (resume falls back to an older one)"
            );
            return;
        }
        let msg = PendingCp {
            seq: self.next_checkpoint,
            iteration: cp.iteration,
            tick: cp.tick,
            last_update,
            json,
        };
        self.next_checkpoint += 1;
        if let Err(e) = self.send_cp(&msg) {
            tracing::warn!(error = %e, seq = msg.seq, "map/checkpoint send failed; will resend");
        }
        self.pending_cp = Some(msg);
        self.pump();
    }

    /// Writes the checkpoint straight into the loaned sample: its JSON, not the
    /// message's whole 60 KiB.
    fn send_cp(&self, c: &PendingCp) -> anyhow::Result<()> {
        self.cp
            .send_in_place(|m: &mut Checkpoint| {
                m.seq = c.seq;
                m.iteration = c.iteration;
                m.tick = c.tick;
                m.last_update = c.last_update;
                m.json.set(&c.json)
            })?
            .map_err(|e| anyhow::anyhow!("checkpoint of {} bytes: {e:?}", c.json.len()))
    }

    fn resend_all(&mut self) {
        for u in self.unacked.values() {
            if self.upd.send(u).is_ok() {
                self.resent += 1;
            }
        }
        if let Some(c) = &self.pending_cp {
            if self.send_cp(c).is_ok() {
                self.resent += 1;
            }
        }
        self.last_send = Instant::now();
    }

    /// Handle acks and map-store status; resend what is overdue. Never blocks.
    pub fn pump(&mut self) {
        // Status first: acks of a restarted store must not count as proof that the
        // spikes before a checkpoint are stored.
        let restart = {
            let mut p = self.peers.borrow_mut();
            p.poll();
            let r = std::mem::take(&mut p.store_restarted);
            if p.store_done.is_some() {
                self.store_done = p.store_done.clone();
            }
            if p.store_failed.is_some() {
                self.store_failed = p.store_failed.clone();
            }
            r
        };
        if restart {
            self.replay_due = true;
            self.store_done = None;
        }
        while let Ok(Some(a)) = self.acks.try_recv() {
            match a.kind {
                1 => {
                    if self.unacked.remove(&a.seq).is_some() {
                        self.acked += 1;
                    }
                }
                2 => {
                    if self.pending_cp.as_ref().is_some_and(|c| c.seq <= a.seq) {
                        self.pending_cp = None;
                        self.acked += 1;
                    }
                    if let Some(c) = self.published.get(&a.seq).cloned() {
                        if self.acked_cp.as_ref().is_none_or(|x| x.seq < c.seq) {
                            self.acked_cp = Some(c);
                        }
                        self.published.retain(|&s, _| s > a.seq);
                    }
                }
                k => tracing::warn!(kind = k, seq = a.seq, "map/ack of unknown kind ignored"),
            }
        }
        if self.unacked() == 0 {
            self.last_send = Instant::now();
            return;
        }
        if restart {
            tracing::info!(
                pending = self.unacked(),
                "map-store (re)started; resending unacknowledged updates"
            );
            self.resend_all();
        } else if self.last_send.elapsed() >= self.resend_every {
            tracing::debug!(
                pending = self.unacked(),
                "resending unacknowledged map updates"
            );
            self.resend_all();
        }
    }

    /// Block until every update/checkpoint is acknowledged and (if `need_done`) the
    /// map-store reported Done; resends while waiting. Err after `timeout`.
    pub fn wait_settled(&mut self, need_done: bool, timeout: Duration) -> anyhow::Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            self.pump();
            if let Some(f) = &self.store_failed {
                anyhow::bail!("map-store failed: {f}");
            }
            // A restarted store is given what it missed once it is ready.
            let replay = self.replay_due && self.peers.borrow().store_ready().is_some();
            if replay || self.peers.borrow().pending() {
                return Err(RestartNoticed.into());
            }
            if self.unacked() == 0 && (!need_done || self.store_done.is_some()) {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                anyhow::bail!(
                    "map-store: {} updates/checkpoints unacknowledged{} after {:?}",
                    self.unacked(),
                    if need_done && self.store_done.is_none() {
                        ", outputs not reported written"
                    } else {
                        ""
                    },
                    timeout
                );
            }
            // Wakes on an ack or status; bounded by the resend period.
            let wait = (deadline - now).min(self.resend_every);
            let p = self.peers.borrow();
            let _ = bus::wait_any(&[&self.acks, p.subscriber()], wait);
        }
    }
}

impl Observer for MapSink {
    fn learn(&mut self, p: u32, k: u8, tick: u64) {
        self.publish_update(p, k, tick);
    }
    fn moved(&mut self, from: u32, to: u32, dir: Heading, tick: u64) {
        tracing::debug!(from, to, %dir, tick, "moved");
    }
    fn iteration(&mut self, r: &IterationReport, _cp: &nav::Checkpoint) {
        tracing::info!(
            iteration = r.iteration,
            cell = r.cell,
            to = r.to,
            decision = %r.decision.label(),
            tick = r.tick_end,
            "iteration"
        );
        self.iterations.push(r.clone());
    }
}

/// The newest checkpoint until the map-store acknowledges it (resent on request).
struct PendingCp {
    seq: u64,
    iteration: u64,
    tick: u64,
    last_update: u64,
    json: String,
}
