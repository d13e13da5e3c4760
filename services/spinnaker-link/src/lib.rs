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

    /// A link for hipponav's board side, one run.
    fn granted() -> LinkConfig {
        LinkConfig {
            clock: Clock::Granted,
            once: true,
            notify_timeout: Some(Duration::from_secs(30)),
            ..Default::default()
        }
    }

    /// The planner's side of the core topics, an emulated board (echo network,
    /// granted clock, `ticks` ticks) and the link between, on threads.
    struct Rig {
        spikes: bus::Subscriber<SpikeBatch>,
        reached: bus::Subscriber<protocol::Reached>,
        inject: bus::Publisher<SpikeBatch>,
        grant: bus::Publisher<Grant>,
        board: std::thread::JoinHandle<Result<board::BoardStats, board::BoardError>>,
        link: std::thread::JoinHandle<Result<crate::link::LinkStats, crate::link::LinkError>>,
        /// Stops the board (one the link gave up on waits for grants).
        stop: Arc<AtomicBool>,
        dir: std::path::PathBuf,
    }

    impl Rig {
        fn new(tag: &str, last_octet: u8, ticks: u64) -> Rig {
            let hub = MemHub::new();
            let planner = Bus::in_memory(tag, &hub);
            let linkbus = Bus::in_memory(tag, &hub);
            let spikes = planner.subscriber(topics::CORE_SPIKES).unwrap();
            let reached = planner.subscriber(topics::CORE_REACHED).unwrap();
            let inject = planner.publisher(topics::CORE_INJECT).unwrap();
            let grant = planner.publisher(topics::CORE_GRANT).unwrap();
            let mut io = BusIo::new(&linkbus).unwrap();
            let dir =
                std::env::temp_dir().join(format!("spinnaker-link-{tag}-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let mut listener = Listener::bind("127.0.0.1:0".parse().unwrap()).unwrap();
            let pid = std::process::id();
            let ip = Ipv4Addr::new(
                127,
                10 + (pid % 200) as u8,
                (pid / 200 % 250) as u8,
                last_octet,
            );
            let mut cfg =
                BoardConfig::new(ip, listener.local_addr().unwrap(), dir.join("db.sqlite3"));
            cfg.pacing = Pacing::Granted;
            cfg.runtime_ticks = Some(ticks);
            let stop = Arc::new(AtomicBool::new(false));
            let s2 = stop.clone();
            let board =
                std::thread::spawn(move || board::run(&mut EchoNetwork::new(13, 3), &cfg, &s2));
            let link = std::thread::spawn(move || {
                crate::link::run_with(&granted(), &mut listener, &mut io, &AtomicBool::new(false))
            });
            Rig {
                spikes,
                reached,
                inject,
                grant,
                board,
                link,
                stop,
                dir,
            }
        }

        fn inject(&self, tick: u64, neurons: &[u32]) {
            let mut batch = SpikeBatch::new(tick, Population::Il);
            batch.neurons.extend_from_slice(neurons).unwrap();
            self.inject.send(&batch).unwrap();
        }

        fn grant(&self, seq: u64, until: u64, flags: u32) -> protocol::Reached {
            self.grant
                .send(&Grant {
                    seq,
                    until,
                    flags,
                    ..Default::default()
                })
                .unwrap();
            let r = self
                .reached
                .recv_timeout(Duration::from_secs(30))
                .unwrap()
                .expect("reached");
            assert_eq!(r.seq, seq, "{r:?}");
            r
        }

        /// (tick, population, neurons) of the spike batches published so far.
        fn spikes(&self) -> Vec<(u64, u32, Vec<u32>)> {
            let mut got = Vec::new();
            while let Ok(Some(s)) = self.spikes.try_recv() {
                got.push((s.tick, s.population, s.neurons.as_slice().to_vec()));
            }
            got
        }
    }

    /// The whole path over the in-memory bus: planner-side publishes inject + grant,
    /// reads spikes + reached produced by the link from the emulated board. Then a
    /// rewind (a restarted planner resuming from a checkpoint): answered from the
    /// link's history, with the board's output of those ticks published again, and
    /// the board going on live after them.
    #[test]
    fn bus_round_trip_through_emulated_board_and_a_rewind_answered_from_the_history() {
        let rig = Rig::new("t1", 77, 100);
        rig.inject(4, &[0, 9]);
        let r = rig.grant(1, 49, 0);
        assert_eq!((r.tick, r.batches), (49, 2));
        let first = rig.spikes();
        assert_eq!(first, vec![(4, 0, vec![0, 9]), (7, 1, vec![0, 9])]);
        // Not forward: the board is at next tick 50.
        let refused = rig.grant(2, 60, protocol::grant_flags::RESTORE);
        assert_eq!(refused.max_late_us, protocol::grant_flags::RESTORE_FAILED);
        assert_eq!(refused.tick, 49);
        let r = rig.grant(3, 3, protocol::grant_flags::RESTORE);
        assert_eq!((r.tick, r.max_late_us), (2, 0), "{r:?}");
        // The replayed run injects the same (in another order) and grants the same
        // ticks: the board's output comes again, and the board is not run.
        rig.inject(4, &[9, 0]);
        assert_eq!(rig.grant(4, 30, 0).tick, 30);
        assert_eq!(rig.grant(5, 49, 0).tick, 49);
        assert_eq!(rig.spikes(), first);
        // Past the board's tick: live again.
        rig.inject(52, &[1]);
        let r = rig.grant(6, 99, 0);
        assert_eq!((r.tick, r.batches), (99, 6));
        assert_eq!(rig.spikes(), vec![(52, 0, vec![1]), (55, 1, vec![1])]);
        rig.board.join().unwrap().unwrap();
        let st = rig.link.join().unwrap().unwrap();
        assert_eq!((st.runs, st.rewinds, st.replayed_batches), (1, 1, 2));
        let _ = std::fs::remove_dir_all(&rig.dir);
    }

    /// A replayed run that injects something else than the board was given cannot
    /// be made good (the board ran with the old input): the link fails, naming the
    /// tick and both injections, instead of answering.
    #[test]
    fn a_rewound_run_that_injects_otherwise_fails_the_link_naming_the_tick() {
        let rig = Rig::new("t3", 79, 60);
        rig.inject(4, &[0, 9]);
        rig.grant(1, 49, 0);
        rig.grant(2, 3, protocol::grant_flags::RESTORE);
        rig.inject(4, &[0, 8]);
        rig.grant
            .send(&Grant {
                seq: 3,
                until: 49,
                ..Default::default()
            })
            .unwrap();
        let e = rig
            .link
            .join()
            .unwrap()
            .expect_err("the link fails")
            .to_string();
        assert!(
            e.contains("rewind to tick 3")
                && e.contains("[0, 8] at tick 4")
                && e.contains("[0, 9] at tick 4"),
            "{e}"
        );
        assert!(
            rig.reached.try_recv().unwrap().is_none(),
            "grant 3 was answered"
        );
        rig.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let _ = rig.board.join();
        let _ = std::fs::remove_dir_all(&rig.dir);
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
            crate::link::run_with(&granted(), &mut listener, &mut io, &l3)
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
