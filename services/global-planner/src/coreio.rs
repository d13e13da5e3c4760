//! [`nav::CoreIo`] over the bus: injections become `core/inject` batches, `run_until(T)`
//! becomes `Grant{T}` followed by collecting `core/spikes` until `core/reached`.
use crate::peers::Shared;
use bus::{Bus, Publisher, Subscriber};
use nav::{CoreIo, NavError, Spike};
use protocol::{grant_flags, topics, Grant, Population, Reached, SpikeBatch, MAX_SPIKES};
use std::time::{Duration, Instant};

pub struct BusCore {
    inject: Publisher<SpikeBatch>,
    grant: Publisher<Grant>,
    spikes: Subscriber<SpikeBatch>,
    reached: Subscriber<Reached>,
    seq: u64,
    /// How long one grant may take before the core counts as gone.
    pub timeout: Duration,
    pub grants: u64,
    pub batches: u64,
    buf: Vec<SpikeBatch>,
    peers: Shared,
    pub restores: u64,
    /// Real time: schedule injections this many ticks ahead of the core's clock.
    pub lead: Option<u64>,
    /// The newest core tick heard of (any `reached`) and when.
    heard: Option<(u64, Instant)>,
    /// Wall time spent in grants: sent → the core's Reached (its simulation plus
    /// the bus both ways); for a grant sent ahead ([`BusCore::send_grant`]), the
    /// wait for its answer.
    pub in_grants: Duration,
    /// Grants sent ahead and not answered yet (seq, until), oldest first (the
    /// core serves grants in order).
    ahead: std::collections::VecDeque<(u64, u64)>,
    /// Answers to grants sent ahead, not yet taken ([`BusCore::answered`]).
    answered: Vec<u64>,
    /// Every spike batch received since the newest checkpoint the map-store
    /// acknowledged ([`BusCore::forget_spikes_before`]): what a restarted store
    /// missed is in here ([`BusCore::replay`]).
    log: Vec<SpikeBatch>,
    /// Keep `log` (a map-store is in the run): without one it would only grow.
    pub keep_log: bool,
}

/// How often a grant's wait drains the spike queue at the latest (the queue
/// holds thousands of batches; the core publishes at most a few per tick).
const SPIKE_POLL: Duration = Duration::from_millis(1);

fn core_err(e: impl std::fmt::Display) -> NavError {
    NavError::Core(e.to_string())
}

impl BusCore {
    /// The process serving the core role (spiking-core or spinnaker-link).
    pub fn name(&self) -> &'static str {
        self.peers.borrow().core_name()
    }

    pub fn open(bus: &Bus, timeout: Duration, peers: Shared) -> anyhow::Result<BusCore> {
        Ok(BusCore {
            // Subscribers first: nothing the core answers may be missed.
            // Read in full when Reached arrives; a wake-up per batch only cost the
            // core a notify and this process a reschedule. Polled often enough
            // that the core never waits on a full queue.
            spikes: bus.subscriber(topics::CORE_SPIKES)?.polled(SPIKE_POLL),
            reached: bus.subscriber(topics::CORE_REACHED)?,
            inject: bus.publisher(topics::CORE_INJECT)?,
            grant: bus.publisher(topics::CORE_GRANT)?,
            seq: 0,
            timeout,
            grants: 0,
            batches: 0,
            buf: Vec::with_capacity(256),
            peers,
            restores: 0,
            lead: None,
            heard: None,
            in_grants: Duration::ZERO,
            ahead: Default::default(),
            answered: Vec::new(),
            log: Vec::new(),
            keep_log: true,
        })
    }

    /// Wait until the core subscribes to grants and injections (start-up handshake).
    pub fn wait_for_core(&self, timeout: Duration) -> bool {
        self.grant.wait_for_subscribers(1, timeout) && self.inject.wait_for_subscribers(1, timeout)
    }

    /// Grant up to `until` with `flags`, forwarding every spike to `sink`; returns the
    /// core's Reached.
    pub fn grant(
        &mut self,
        until: u64,
        flags: u32,
        sink: &mut dyn FnMut(Spike),
    ) -> Result<Reached, NavError> {
        let seq = self.send(until, flags)?;
        let _span = tracing::debug_span!("grant", seq, until, flags).entered();
        let sent = Instant::now();
        let r = self.await_reached(seq, until, sent + self.timeout, sink);
        self.in_grants += sent.elapsed();
        r
    }

    fn send(&mut self, until: u64, flags: u32) -> Result<u64, NavError> {
        self.seq += 1;
        let seq = self.seq;
        self.grant
            .send(&Grant {
                seq,
                until,
                flags,
                _pad: 0,
            })
            .map_err(core_err)?;
        self.grants += 1;
        Ok(seq)
    }

    /// Send a grant without waiting for its answer; returns its seq. Its spikes
    /// go to the sink of whichever wait runs when they arrive (the next grant's,
    /// or [`BusCore::await_ahead`]'s); [`BusCore::answered`] tells when it was
    /// answered. The planner overlaps a checkpoint grant with the next step's
    /// robot requests this way (docs/architecture.md#lockstep).
    pub fn send_grant(&mut self, until: u64, flags: u32) -> Result<u64, NavError> {
        let seq = self.send(until, flags)?;
        self.ahead.push_back((seq, until));
        Ok(seq)
    }

    /// Was the grant `seq`, sent ahead, answered? (Taken once.)
    pub fn answered(&mut self, seq: u64) -> bool {
        let before = self.answered.len();
        self.answered.retain(|&s| s != seq);
        self.answered.len() != before
    }

    /// Wait until every grant sent ahead is answered, forwarding spikes to `sink`.
    pub fn await_ahead(&mut self, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        while let Some(&(seq, until)) = self.ahead.back() {
            let t = Instant::now();
            let r = self.await_reached(seq, until, t + self.timeout, sink);
            self.in_grants += t.elapsed();
            r?;
        }
        Ok(())
    }

    /// A Reached for a grant sent ahead: recorded as answered (true).
    fn take_ahead(&mut self, seq: u64) -> bool {
        match self.ahead.iter().position(|&(s, _)| s == seq) {
            Some(i) => {
                self.ahead.remove(i);
                self.answered.push(seq);
                true
            }
            None => false,
        }
    }

    fn await_reached(
        &mut self,
        seq: u64,
        until: u64,
        deadline: Instant,
        sink: &mut dyn FnMut(Spike),
    ) -> Result<Reached, NavError> {
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(NavError::Core(format!(
                    "no core/reached for grant seq {seq} (until tick {until}) within {:?}: is {} running?",
                    self.timeout,
                    self.name()
                )));
            }
            {
                let p = self.peers.borrow();
                bus::wait_any(
                    &[&self.spikes, &self.reached, p.subscriber()],
                    deadline - now,
                )
                .map_err(core_err)?;
            }
            if self.peers.borrow_mut().poll() || self.peers.borrow().pending() {
                // The run rewinds; this grant's answer (if any) is stale from now on.
                return Err(NavError::Core(format!(
                    "grant seq {seq} abandoned: a process restarted"
                )));
            }
            self.forward(sink)?;
            while let Some(r) = self.reached.try_recv().map_err(core_err)? {
                if self.heard.is_none_or(|(t, _)| r.tick >= t) {
                    self.heard = Some((r.tick, Instant::now()));
                }
                let ahead = self.take_ahead(r.seq);
                if r.seq == seq {
                    // Everything ≤ T was published before reached.
                    self.forward(sink)?;
                    return Ok(r);
                }
                if !ahead {
                    tracing::debug!(got = r.seq, want = seq, "stale core/reached ignored");
                }
            }
        }
    }

    /// Move the queued spike batches to `buf` (the next [`BusCore::forward`] hands
    /// them on) and to the log.
    pub fn take_spikes(&mut self) -> Result<(), NavError> {
        let from = self.buf.len();
        self.spikes.drain_into(&mut self.buf).map_err(core_err)?;
        if self.keep_log {
            self.log.extend_from_slice(&self.buf[from..]);
        }
        Ok(())
    }

    /// The map-store acknowledged a checkpoint at `tick`: the spikes before it
    /// are committed, a replay starts there.
    pub fn forget_spikes_before(&mut self, tick: u64) {
        if self.log.first().is_some_and(|b| b.tick < tick) {
            self.log.retain(|b| b.tick >= tick);
        }
    }

    /// Send a restarted map-store every logged spike batch (the queue taken
    /// first: batches the core published before the store subscribed may still
    /// wait there), then the end marker with their count; returns the count.
    pub fn replay(&mut self, to: &Publisher<SpikeBatch>) -> Result<u64, NavError> {
        self.take_spikes()?;
        for b in &self.log {
            to.send(b).map_err(core_err)?;
        }
        let n = self.log.len() as u64;
        to.send(&SpikeBatch::replay_end(n)).map_err(core_err)?;
        Ok(n)
    }

    fn forward(&mut self, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        self.take_spikes()?;
        self.batches += self.buf.len() as u64;
        for b in &self.buf {
            let pop = match b.population() {
                Ok(p @ (Population::Il | Population::Ol | Population::PpcOut)) => p,
                Ok(_) => continue,
                Err(e) => {
                    tracing::warn!(error = %e, "core/spikes: batch dropped");
                    continue;
                }
            };
            for &neuron in b.neurons.as_slice() {
                sink(Spike {
                    tick: b.tick,
                    pop,
                    neuron,
                });
            }
        }
        self.buf.clear();
        Ok(())
    }

    /// The core's next tick to simulate (a grant for tick 0 is answered at once by a
    /// running core; a fresh core simulates tick 0, which holds no input).
    pub fn next_tick(&mut self) -> Result<u64, NavError> {
        let r = self.grant(0, 0, &mut |_| {})?;
        Ok(r.tick + 1)
    }

    /// Rewind the core to its durable state with next tick `next` (0: fresh). Spikes of
    /// abandoned grants still queued are dropped. Resent (new seq) until answered, as a
    /// restarted core may subscribe after the first try. Err(Ok(msg)): the core has no
    /// such state (it is lost); Err(Err(e)): no answer.
    pub fn restore(&mut self, next: u64) -> Result<(), Result<String, NavError>> {
        // Answers to grants sent before the rewind are stale, and so are their spikes:
        // the core publishes everything from `next` on again.
        self.ahead.clear();
        self.answered.clear();
        self.buf.clear();
        self.log.retain(|b| b.tick < next);
        let deadline = Instant::now() + self.timeout;
        loop {
            self.seq += 1;
            let seq = self.seq;
            self.grant
                .send(&Grant {
                    seq,
                    until: next,
                    flags: grant_flags::RESTORE,
                    _pad: 0,
                })
                .map_err(|e| Err(core_err(e)))?;
            self.grants += 1;
            let try_until = (Instant::now() + Duration::from_millis(500)).min(deadline);
            loop {
                let now = Instant::now();
                if now >= try_until {
                    break;
                }
                bus::wait_any(&[&self.spikes, &self.reached], try_until - now)
                    .map_err(|e| Err(core_err(e)))?;
                self.buf.clear();
                self.spikes
                    .drain_into(&mut self.buf)
                    .map_err(|e| Err(core_err(e)))?;
                while let Some(r) = self.reached.try_recv().map_err(|e| Err(core_err(e)))? {
                    if r.seq != seq {
                        continue;
                    }
                    // Spikes published before this answer belong to abandoned grants.
                    self.buf.clear();
                    let _ = self.spikes.drain_into(&mut self.buf);
                    if r.max_late_us == grant_flags::RESTORE_FAILED {
                        return Err(Ok(if crate::peers::NO_JOURNAL.contains(&self.name()) {
                            format!(
                                "spinnaker-link cannot answer a rewind to next tick {next} (the board is at tick {}): \
                                 the board runs in real time, or the tick is outside the link's history \
                                 (--history-ticks); its log says which",
                                r.tick
                            )
                        } else {
                            format!(
                                "the core has no durable state at next tick {next} (it is at tick {})",
                                r.tick
                            )
                        }));
                    }
                    if r.tick != next.saturating_sub(1) {
                        return Err(Ok(format!(
                            "the core answered the rewind to next tick {next} at tick {}",
                            r.tick
                        )));
                    }
                    self.restores += 1;
                    return Ok(());
                }
            }
            if Instant::now() >= deadline {
                return Err(Err(NavError::Core(format!(
                    "no answer to the rewind to tick {next} within {:?}: is {} running?",
                    self.timeout,
                    self.name()
                ))));
            }
        }
    }

    /// Last grant: weight snapshot, then the core may stop.
    pub fn finish(&mut self, last_tick: u64) -> Result<Reached, NavError> {
        self.grant(
            last_tick,
            grant_flags::SNAPSHOT | grant_flags::FINISH,
            &mut |_| {},
        )
    }
}

impl CoreIo for BusCore {
    /// Real time (a lead is set): the core's clock runs by itself.
    fn lockstep(&self) -> bool {
        self.lead.is_none()
    }
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError> {
        // Sorted copy: one batch per tick (operations list ticks in order already).
        let mut v = spikes.to_vec();
        v.sort_by_key(|s| s.0);
        let mut i = 0;
        while i < v.len() {
            let tick = v[i].0;
            let mut b = SpikeBatch::new(tick, Population::Il);
            while i < v.len() && v[i].0 == tick {
                if b.neurons.len() == MAX_SPIKES {
                    self.inject.send(&b).map_err(core_err)?;
                    b.neurons.clear();
                }
                let _ = b.neurons.push(v[i].1);
                i += 1;
            }
            self.inject.send(&b).map_err(core_err)?;
        }
        Ok(())
    }

    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        self.grant(tick, 0, sink).map(|_| ())
    }

    fn earliest(&mut self) -> Option<u64> {
        let lead = self.lead?;
        // The core's clock now, from the last tick heard plus the wall time since.
        let (t, at) = self.heard?;
        Some(t + 1 + at.elapsed().as_millis() as u64 + lead)
    }
}
