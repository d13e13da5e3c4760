//! [`nav::CoreIo`] over the bus: injections become `core/inject` batches, `run_until(T)`
//! becomes `Grant{T}` followed by collecting `core/spikes` until `core/reached`.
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
}

fn core_err(e: impl std::fmt::Display) -> NavError {
    NavError::Core(e.to_string())
}

impl BusCore {
    pub fn open(bus: &Bus, timeout: Duration) -> anyhow::Result<BusCore> {
        Ok(BusCore {
            // Subscribers first: nothing the core answers may be missed.
            spikes: bus.subscriber(topics::CORE_SPIKES)?,
            reached: bus.subscriber(topics::CORE_REACHED)?,
            inject: bus.publisher(topics::CORE_INJECT)?,
            grant: bus.publisher(topics::CORE_GRANT)?,
            seq: 0,
            timeout,
            grants: 0,
            batches: 0,
            buf: Vec::with_capacity(256),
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
        self.seq += 1;
        let seq = self.seq;
        let _span = tracing::debug_span!("grant", seq, until, flags).entered();
        self.grant
            .send(&Grant {
                seq,
                until,
                flags,
                _pad: 0,
            })
            .map_err(core_err)?;
        self.grants += 1;
        let deadline = Instant::now() + self.timeout;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(NavError::Core(format!(
                    "no core/reached for grant seq {seq} (until tick {until}) within {:?}: is spiking-core running?",
                    self.timeout
                )));
            }
            bus::wait_any(&[&self.spikes, &self.reached], deadline - now).map_err(core_err)?;
            self.forward(sink)?;
            while let Some(r) = self.reached.try_recv().map_err(core_err)? {
                if r.seq == seq {
                    // Everything ≤ T was published before reached.
                    self.forward(sink)?;
                    return Ok(r);
                }
                tracing::debug!(got = r.seq, want = seq, "stale core/reached ignored");
            }
        }
    }

    fn forward(&mut self, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        self.buf.clear();
        self.spikes.drain_into(&mut self.buf).map_err(core_err)?;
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
        Ok(())
    }

    /// The core's next tick to simulate (a grant for tick 0 is answered at once by a
    /// running core; a fresh core simulates tick 0, which holds no input).
    pub fn next_tick(&mut self) -> Result<u64, NavError> {
        let r = self.grant(0, 0, &mut |_| {})?;
        Ok(r.tick + 1)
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
}
