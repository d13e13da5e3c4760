//! The planner's side of the durable map: every learn becomes a `map/update`, every
//! iteration boundary a `map/checkpoint`; both are kept until the map-store's
//! `map/ack` and resent (after `resend_every`, or at once when the map-store
//! announces a (re)start on `status`).
use bus::{Bus, Publisher, Subscriber};
use nav::controller::IterationReport;
use nav::{Heading, Observer};
use protocol::{topics, Checkpoint, FixedStr, MapAck, MapUpdate, ServiceState, Status};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

pub const MAP_STORE: &str = "map-store";

pub struct MapSink {
    upd: Publisher<MapUpdate>,
    cp: Publisher<Checkpoint>,
    acks: Subscriber<MapAck>,
    status: Subscriber<Status>,
    pub next_update: u64,
    pub next_checkpoint: u64,
    unacked: BTreeMap<u64, MapUpdate>,
    /// Only the newest checkpoint matters; boxed: 60 KiB.
    pending_cp: Option<Box<Checkpoint>>,
    last_send: Instant,
    pub resend_every: Duration,
    pub resent: u64,
    pub acked: u64,
    /// The map-store reported Done (outputs written).
    pub store_done: Option<String>,
    /// The map-store reported Failed.
    pub store_failed: Option<String>,
    pub iterations: Vec<IterationReport>,
}

impl MapSink {
    pub fn open(
        bus: &Bus,
        first_update: u64,
        first_checkpoint: u64,
        resend_every: Duration,
    ) -> anyhow::Result<MapSink> {
        Ok(MapSink {
            acks: bus.subscriber(topics::MAP_ACK)?,
            status: bus.subscriber(topics::STATUS)?,
            upd: bus.publisher(topics::MAP_UPDATE)?,
            cp: bus.publisher(topics::MAP_CHECKPOINT)?,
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
        })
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
        let json = match serde_json::to_string(cp) {
            Ok(j) => j,
            Err(e) => {
                tracing::error!(error = %e, "checkpoint not serializable; skipped");
                return;
            }
        };
        let json = match FixedStr::try_from_str(&json) {
            Ok(s) => s,
            Err(_) => {
                tracing::warn!(bytes = json.len(), max = protocol::CHECKPOINT_BYTES, "checkpoint too large for one message; skipped (resume falls back to an older one)");
                return;
            }
        };
        let msg = Box::new(Checkpoint {
            seq: self.next_checkpoint,
            iteration: cp.iteration,
            tick: cp.tick,
            last_update: self.next_update - 1,
            json,
        });
        self.next_checkpoint += 1;
        if let Err(e) = self.cp.send(&msg) {
            tracing::warn!(error = %e, seq = msg.seq, "map/checkpoint send failed; will resend");
        }
        self.pending_cp = Some(msg);
        self.pump();
    }

    fn resend_all(&mut self) {
        for u in self.unacked.values() {
            if self.upd.send(u).is_ok() {
                self.resent += 1;
            }
        }
        if let Some(c) = &self.pending_cp {
            if self.cp.send(c).is_ok() {
                self.resent += 1;
            }
        }
        self.last_send = Instant::now();
    }

    /// Handle acks and map-store status; resend what is overdue. Never blocks.
    pub fn pump(&mut self) {
        let mut restart = false;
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
                }
                k => tracing::warn!(kind = k, seq = a.seq, "map/ack of unknown kind ignored"),
            }
        }
        while let Ok(Some(s)) = self.status.try_recv() {
            if s.service.as_str() != MAP_STORE {
                continue;
            }
            match s.state() {
                Ok(ServiceState::Starting | ServiceState::Ready) => restart = true,
                Ok(ServiceState::Done) => self.store_done = Some(s.detail.as_str().into_owned()),
                Ok(ServiceState::Failed) => {
                    self.store_failed = Some(s.detail.as_str().into_owned())
                }
                _ => {}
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
            let _ = bus::wait_any(&[&self.acks, &self.status], wait);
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
