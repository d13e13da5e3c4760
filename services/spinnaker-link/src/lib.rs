//! spinnaker-link: the host side of the live link ([`link`]) and its bus side — core/inject + core/grant in,
//! core/spikes + core/reached out, the same topics as spiking-core.
use bus::{Bus, BusError, Publisher, Subscriber};
pub mod chan;
pub mod link;

use link::LinkIo;
use protocol::{topics, Grant, Population, Reached, ServiceState, SpikeBatch, Status, WeightChunk};

pub struct BusIo {
    inject: Subscriber<SpikeBatch>,
    grant: Subscriber<Grant>,
    spikes: Publisher<SpikeBatch>,
    reached: Publisher<Reached>,
    weights: Publisher<WeightChunk>,
    status: Publisher<Status>,
    /// Injection batches of another population than IL (dropped).
    pub wrong_population: u64,
}

impl BusIo {
    pub fn new(bus: &Bus) -> Result<BusIo, BusError> {
        Ok(BusIo {
            inject: bus.subscriber(topics::CORE_INJECT)?,
            grant: bus.subscriber(topics::CORE_GRANT)?,
            spikes: bus.publisher(topics::CORE_SPIKES)?.bursting(),
            reached: bus.publisher(topics::CORE_REACHED)?,
            weights: bus.publisher(topics::CORE_WEIGHTS)?.bursting(),
            status: bus.publisher(topics::STATUS)?,
            wrong_population: 0,
        })
    }
}

impl LinkIo for BusIo {
    fn poll_inject(&mut self) -> Option<(u64, Vec<u32>)> {
        loop {
            match self.inject.try_recv() {
                Ok(Some(b)) => match b.population() {
                    Ok(Population::Il) => return Some((b.tick, b.neurons.as_slice().to_vec())),
                    other => {
                        self.wrong_population += 1;
                        tracing::warn!(
                            ?other,
                            tick = b.tick,
                            "core/inject: only IL can be injected; batch dropped"
                        );
                    }
                },
                Ok(None) => return None,
                Err(e) => {
                    tracing::warn!("core/inject: {e}");
                    return None;
                }
            }
        }
    }

    fn poll_grant(&mut self) -> Option<(u64, u64, u32)> {
        match self.grant.try_recv() {
            Ok(g) => g.map(|g| (g.seq, g.until, g.flags)),
            Err(e) => {
                tracing::warn!("core/grant: {e}");
                None
            }
        }
    }

    fn spikes(&mut self, tick: u64, population: u32, neurons: &[u32]) {
        match self
            .spikes
            .send_in_place(|b: &mut SpikeBatch| b.fill(tick, population, neurons))
        {
            Ok(Ok(())) => {}
            Ok(Err(_)) => tracing::error!(
                n = neurons.len(),
                "spike batch over capacity (link splits at 64)"
            ),
            Err(e) => tracing::warn!("core/spikes: {e}"),
        }
    }

    fn reached(&mut self, seq: u64, tick: u64, batches: u64, max_late_us: u64) {
        if let Err(e) = self.reached.send(&Reached {
            seq,
            tick,
            batches,
            max_late_us,
        }) {
            tracing::warn!("core/reached: {e}");
        }
    }

    fn weights(
        &mut self,
        snapshot: u64,
        cues: u32,
        contents: u32,
        offset: u32,
        chunks: u32,
        w: &[f32],
    ) {
        match self.weights.send_in_place(|c: &mut WeightChunk| {
            c.fill(snapshot, cues, contents, offset, chunks, w)
        }) {
            Ok(Ok(())) => {}
            Ok(Err(_)) => tracing::error!(n = w.len(), "weight chunk over capacity"),
            Err(e) => tracing::warn!("core/weights: {e}"),
        }
    }

    fn state(&mut self, what: &str) {
        let state = match what {
            "running" => ServiceState::Running,
            "stopped" => ServiceState::Done,
            _ => ServiceState::Ready,
        };
        let _ = self
            .status
            .send(&Status::new("spinnaker-link", state, what));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::{Clock, LinkConfig};
    use board::{BoardConfig, EchoNetwork, Pacing};
    use bus::MemHub;
    use eieio::notify::Listener;
    use std::net::Ipv4Addr;
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    use std::time::Duration;

    /// The whole path over the in-memory bus: planner-side publishes inject + grant,
    /// reads spikes + reached produced by the link from the emulated board.
    #[test]
    fn bus_round_trip_through_emulated_board() {
        let hub = MemHub::new();
        let planner = Bus::in_memory("t1", &hub);
        let linkbus = Bus::in_memory("t1", &hub);
        let spikes = planner.subscriber(topics::CORE_SPIKES).unwrap();
        let reached = planner.subscriber(topics::CORE_REACHED).unwrap();
        let inject = planner.publisher(topics::CORE_INJECT).unwrap();
        let grant = planner.publisher(topics::CORE_GRANT).unwrap();
        let mut io = BusIo::new(&linkbus).unwrap();

        let dir = std::env::temp_dir().join(format!("spinnaker-link-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut listener = Listener::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let pid = std::process::id();
        let ip = Ipv4Addr::new(127, 10 + (pid % 200) as u8, (pid / 200 % 250) as u8, 77);
        let mut cfg = BoardConfig::new(ip, listener.local_addr().unwrap(), dir.join("db.sqlite3"));
        cfg.pacing = Pacing::Granted;
        cfg.runtime_ticks = Some(50);
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        let b = std::thread::spawn(move || board::run(&mut EchoNetwork::new(13, 3), &cfg, &s2));
        let lstop = Arc::new(AtomicBool::new(false));
        let l2 = lstop.clone();
        let mut batch = SpikeBatch::new(4, Population::Il);
        batch.neurons.extend_from_slice(&[0, 9]).unwrap();
        inject.send(&batch).unwrap();
        grant
            .send(&Grant {
                seq: 1,
                until: 49,
                ..Default::default()
            })
            .unwrap();
        // A rewind cannot be served by a board: refused at once, not run forward.
        grant
            .send(&Grant {
                seq: 2,
                until: 5,
                flags: protocol::grant_flags::RESTORE,
                ..Default::default()
            })
            .unwrap();
        let l = std::thread::spawn(move || {
            let c = LinkConfig {
                clock: Clock::Granted,
                once: true,
                notify_timeout: Some(Duration::from_secs(30)),
                ..Default::default()
            };
            crate::link::run_with(&c, &mut listener, &mut io, &l2)
        });
        let refused = reached
            .recv_timeout(Duration::from_secs(30))
            .unwrap()
            .expect("the rewind's answer");
        assert_eq!(refused.seq, 2);
        assert_eq!(refused.max_late_us, protocol::grant_flags::RESTORE_FAILED);
        assert!(refused.tick < 49, "{refused:?}");
        let r = reached
            .recv_timeout(Duration::from_secs(30))
            .unwrap()
            .expect("reached");
        assert_eq!((r.seq, r.tick), (1, 49));
        let mut got = Vec::new();
        while let Ok(Some(s)) = spikes.try_recv() {
            got.push((s.tick, s.population, s.neurons.as_slice().to_vec()));
        }
        assert_eq!(got, vec![(4, 0, vec![0, 9]), (7, 1, vec![0, 9])]);
        assert_eq!(r.batches, 2);
        b.join().unwrap().unwrap();
        let st = l.join().unwrap().unwrap();
        assert_eq!(st.runs, 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A grant with the SNAPSHOT flag: the board side's weights arrive on core/weights
    /// before core/reached (granted clock), here after a reinforced learn on a 2×2 brain.
    #[test]
    fn snapshot_grant_publishes_weights_before_reached() {
        let hub = MemHub::new();
        let planner = Bus::in_memory("t2", &hub);
        let linkbus = Bus::in_memory("t2", &hub);
        let weights = planner.subscriber(topics::CORE_WEIGHTS).unwrap();
        let reached = planner.subscriber(topics::CORE_REACHED).unwrap();
        let inject = planner.publisher(topics::CORE_INJECT).unwrap();
        let grant = planner.publisher(topics::CORE_GRANT).unwrap();
        let mut io = BusIo::new(&linkbus).unwrap();
        let dir = std::env::temp_dir().join(format!("spinnaker-link-snap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut listener = Listener::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let pid = std::process::id();
        let ip = Ipv4Addr::new(127, 10 + (pid % 200) as u8, (pid / 200 % 250) as u8, 78);
        let mut cfg = BoardConfig::new(ip, listener.local_addr().unwrap(), dir.join("db.sqlite3"));
        cfg.pacing = Pacing::Granted;
        cfg.runtime_ticks = Some(200);
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        let b = std::thread::spawn(move || {
            let cfg_b = brain::BrainConfig {
                width: 2,
                height: 2,
                decoder: brain::Decoder::GateLevel,
            };
            let mut net = board::BrainNetwork {
                brain: brain::Brain::new(&cfg_b).unwrap(),
            };
            board::run(&mut net, &cfg, &s2)
        });
        let layout = brain::Layout::new(2, 2);
        let (spikes, _) = layout.reinforced_learn(1, 1, 2);
        let mut by_tick = std::collections::BTreeMap::<u64, Vec<u32>>::new();
        for (t, n) in spikes {
            by_tick.entry(t).or_default().push(n);
        }
        for (t, ns) in by_tick {
            let mut batch = SpikeBatch::new(t, Population::Il);
            batch.neurons.extend_from_slice(&ns).unwrap();
            inject.send(&batch).unwrap();
        }
        grant
            .send(&Grant {
                seq: 1,
                until: 100,
                flags: protocol::grant_flags::SNAPSHOT,
                ..Default::default()
            })
            .unwrap();
        let l2 = Arc::new(AtomicBool::new(false));
        let l3 = l2.clone();
        let l = std::thread::spawn(move || {
            let c = LinkConfig {
                clock: Clock::Granted,
                once: true,
                notify_timeout: Some(Duration::from_secs(30)),
                ..Default::default()
            };
            crate::link::run_with(&c, &mut listener, &mut io, &l3)
        });
        let r = reached
            .recv_timeout(Duration::from_secs(30))
            .unwrap()
            .expect("reached");
        assert_eq!((r.seq, r.tick), (1, 100));
        // Published before reached: already queued.
        let w = weights
            .try_recv()
            .unwrap()
            .expect("weight chunk before reached");
        assert_eq!(
            (w.snapshot, w.cues, w.contents, w.offset, w.chunks),
            (100, 4, 8, 0, 1)
        );
        let ws = w.weights.as_slice();
        assert_eq!(ws.len(), 32);
        assert_eq!(
            ws[2], 6.0,
            "cue 0 (position 1) → content 2 stored by the reinforced learn: {ws:?}"
        );
        assert!(
            ws.iter().enumerate().all(|(i, &x)| i == 2 || x < 1.0),
            "{ws:?}"
        );
        grant
            .send(&Grant {
                seq: 2,
                until: 199,
                ..Default::default()
            })
            .unwrap();
        b.join().unwrap().unwrap();
        l.join().unwrap().unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
