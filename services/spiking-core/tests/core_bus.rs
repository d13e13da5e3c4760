//! The core's protocol over the in-memory hub: grants, spikes, reached, snapshots.
use brain::{Brain, BrainConfig, Decoder, Layout};
use bus::{Bus, MemHub};
use protocol::{grant_flags, topics, Grant, Population, Reached, SpikeBatch, WeightChunk};
use spiking_core::{Core, Options};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

const T: Duration = Duration::from_secs(20);

struct Planner {
    inject: bus::Publisher<SpikeBatch>,
    grant: bus::Publisher<Grant>,
    spikes: bus::Subscriber<SpikeBatch>,
    reached: bus::Subscriber<Reached>,
    weights: bus::Subscriber<WeightChunk>,
}

impl Planner {
    fn new(bus: &Bus) -> Planner {
        Planner {
            inject: bus.publisher(topics::CORE_INJECT).unwrap(),
            grant: bus.publisher(topics::CORE_GRANT).unwrap(),
            spikes: bus.subscriber(topics::CORE_SPIKES).unwrap(),
            reached: bus.subscriber(topics::CORE_REACHED).unwrap(),
            weights: bus.subscriber(topics::CORE_WEIGHTS).unwrap(),
        }
    }
    fn inject(&self, spikes: &[(u64, u32)]) {
        let mut by_tick: BTreeMap<u64, Vec<u32>> = BTreeMap::new();
        for &(t, n) in spikes {
            by_tick.entry(t).or_default().push(n);
        }
        for (t, ns) in by_tick {
            let mut b = SpikeBatch::new(t, Population::Il);
            b.neurons.extend_from_slice(&ns).unwrap();
            self.inject.send(&b).unwrap();
        }
    }
    /// Grant and collect every spike batch until the matching reached.
    fn grant(&self, seq: u64, until: u64, flags: u32) -> (Reached, Vec<SpikeBatch>) {
        self.grant
            .send(&Grant {
                seq,
                until,
                flags,
                _pad: 0,
            })
            .unwrap();
        let mut got = Vec::new();
        loop {
            bus::wait_any(&[&self.spikes, &self.reached], T).unwrap();
            self.spikes.drain_into(&mut got).unwrap();
            if let Some(r) = self.reached.try_recv().unwrap() {
                // Spikes are published before reached: drain what is left.
                self.spikes.drain_into(&mut got).unwrap();
                assert_eq!(r.seq, seq);
                return (r, got);
            }
        }
    }
}

fn start(w: u32, h: u32) -> (Planner, Arc<AtomicBool>, std::thread::JoinHandle<Core>) {
    let brain = Brain::new(&BrainConfig {
        width: w,
        height: h,
        decoder: Decoder::GateLevel,
    })
    .unwrap();
    start_with(brain, Options::default(), |_| {})
}

/// `before` runs after the topics exist and before the core's loop starts.
fn start_with(
    brain: Brain,
    opts: Options,
    before: impl FnOnce(&Planner),
) -> (Planner, Arc<AtomicBool>, std::thread::JoinHandle<Core>) {
    let hub = MemHub::new();
    let core_bus = Bus::in_memory("t1", &hub);
    let planner = Planner::new(&Bus::in_memory("t1", &hub));
    let mut core = Core::open(&core_bus, brain, opts).unwrap();
    before(&planner);
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let th = std::thread::spawn(move || {
        core.run(&s2).unwrap();
        core
    });
    (planner, stop, th)
}

fn ol_at(batches: &[SpikeBatch], tick: u64) -> Vec<u32> {
    let mut v: Vec<u32> = batches
        .iter()
        .filter(|b| b.tick == tick && b.population == Population::Ol.code())
        .flat_map(|b| b.neurons.as_slice().to_vec())
        .collect();
    v.sort();
    v
}

#[test]
fn learn_then_recall_gives_cue_and_content() {
    let (p, stop, th) = start(6, 6);
    let l = Layout::new(6, 6);
    // Reinforced learn of free (5) at position 11 from tick 1.
    let (inj, next) = l.reinforced_learn(1, 11, 5);
    p.inject(&inj);
    let (r, b) = p.grant(1, next - 1, 0);
    assert_eq!(r.tick, next - 1);
    assert_eq!(r.batches as usize, b.len());
    // IL echo of the first learn tick.
    let il1: Vec<u32> = b
        .iter()
        .filter(|x| x.tick == 1 && x.population == Population::Il.code())
        .flat_map(|x| x.neurons.as_slice().to_vec())
        .collect();
    assert_eq!(il1.len(), l.cue_neurons(11).len() + 1);
    // Batches come in tick order.
    assert!(b.windows(2).all(|w| w[0].tick <= w[1].tick));
    // A plain recall at tick 100: OL cue bits at 106, content 5 at 107.
    p.inject(&l.recall(100, 11));
    let (_, b) = p.grant(2, 130, 0);
    assert_eq!(ol_at(&b, 106), l.cue_neurons(11));
    assert_eq!(ol_at(&b, 107), vec![l.content(5)]);
    stop.store(true, Ordering::Relaxed);
    th.join().unwrap();
}

#[test]
fn past_grant_answers_at_once_and_snapshot_precedes_reached() {
    let (p, stop, th) = start(6, 6);
    let (r, b) = p.grant(1, 40, 0);
    assert_eq!(r.tick, 40);
    assert!(b.is_empty(), "no input, no spikes");
    // A grant in the past (a restarted planner asking the time) changes nothing.
    let (r, _) = p.grant(2, 0, 0);
    assert_eq!((r.seq, r.tick), (2, 40));
    // Snapshot + finish: all chunks are there when reached arrives.
    let (r, _) = p.grant(3, 40, grant_flags::SNAPSHOT | grant_flags::FINISH);
    assert_eq!(r.tick, 40);
    let mut chunks = Vec::new();
    p.weights.drain_into(&mut chunks).unwrap();
    assert_eq!(chunks.len(), 1, "36x8 = 288 weights fit one chunk");
    assert_eq!(
        (chunks[0].cues, chunks[0].contents, chunks[0].chunks),
        (36, 8, 1)
    );
    assert_eq!(chunks[0].weights.len(), 288);
    assert_eq!(chunks[0].tick, 40);
    // FINISH ends the loop by itself.
    let core = th.join().unwrap();
    assert!(core.finished());
    assert_eq!(core.stats.grants, 3);
    stop.store(true, Ordering::Relaxed);
}

#[test]
fn big_grid_snapshot_is_chunked_and_bad_injections_are_counted() {
    let (p, stop, th) = start(16, 16);
    // Population Ol cannot be injected; neuron 999 does not exist.
    let mut bad = SpikeBatch::new(5, Population::Ol);
    bad.neurons.push(1).unwrap();
    p.inject.send(&bad).unwrap();
    p.inject(&[(5, 999)]);
    let (_, _) = p.grant(1, 10, grant_flags::SNAPSHOT | grant_flags::FINISH);
    let mut chunks = Vec::new();
    p.weights.drain_into(&mut chunks).unwrap();
    assert_eq!(chunks.len(), 4, "256x8 = 2048 weights = 4 chunks of 512");
    assert_eq!(
        chunks.iter().map(|c| c.offset).collect::<Vec<_>>(),
        vec![0, 512, 1024, 1536]
    );
    let core = th.join().unwrap();
    assert_eq!(core.stats.rejected, 2);
    stop.store(true, Ordering::Relaxed);
}

#[test]
fn restored_weights_are_recalled() {
    let dir = std::env::temp_dir().join(format!("core-restore-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("w.txt");
    // Position 11 (cue index 10) holds crossroad (4), position 3 holds goal (2).
    let mut w = Vec::new();
    for c in 0..36u32 {
        for k in 0..8u32 {
            let v = if (c, k) == (10, 4) || (c, k) == (2, 2) {
                6.0
            } else {
                0.0
            };
            w.push(format!("[{c}, {k}, {v:?}]"));
        }
    }
    std::fs::write(&f, format!("[{}]", w.join(", "))).unwrap();
    let mut brain = Brain::new(&BrainConfig {
        width: 6,
        height: 6,
        decoder: Decoder::GateLevel,
    })
    .unwrap();
    assert_eq!(
        spiking_core::restore_from_file(&mut brain, &f).unwrap(),
        288
    );
    let bad = dir.join("bad.txt");
    std::fs::write(&bad, "[[0, 0]]").unwrap();
    let e = spiking_core::restore_from_file(&mut brain, &bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.txt") && e.contains("triples"), "{e}");
    let (p, stop, th) = start_with(brain, Options::default(), |_| {});
    let l = Layout::new(6, 6);
    let mut inj = l.recall(10, 11);
    inj.extend(l.recall(50, 3));
    p.inject(&inj);
    let (_, b) = p.grant(1, 80, 0);
    assert_eq!(ol_at(&b, 16), l.cue_neurons(11));
    assert_eq!(ol_at(&b, 17), vec![l.content(4)]);
    assert_eq!(ol_at(&b, 57), vec![l.content(2)]);
    stop.store(true, Ordering::Relaxed);
    th.join().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn realtime_clock_applies_injections_at_their_tick_and_reports() {
    let l = Layout::new(6, 6);
    let brain = Brain::new(&BrainConfig {
        width: 6,
        height: 6,
        decoder: Decoder::GateLevel,
    })
    .unwrap();
    let opts = Options {
        clock: spiking_core::Clock::Realtime,
        report_every: 20,
        ..Options::default()
    };
    // Queued before the clock starts, so every spike is on time.
    let (p, stop, th) = start_with(brain, opts, |p| p.inject(&l.reinforced_learn(1, 11, 5).0));
    // The grant is answered once tick 70 has passed (about 70 ms of wall clock).
    p.grant
        .send(&Grant {
            seq: 9,
            until: 70,
            flags: 0,
            _pad: 0,
        })
        .unwrap();
    let mut got = Vec::new();
    let mut periodic = 0;
    let r = loop {
        bus::wait_any(&[&p.spikes, &p.reached], T).unwrap();
        p.spikes.drain_into(&mut got).unwrap();
        match p.reached.try_recv().unwrap() {
            Some(r) if r.seq == 9 => break r,
            Some(r) => {
                assert_eq!(r.seq, 0);
                periodic += 1;
            }
            None => {}
        }
    };
    p.spikes.drain_into(&mut got).unwrap();
    assert!(r.tick >= 70);
    assert!(periodic >= 3, "a periodic reached every 20 ticks");
    // Same network answer as lockstep: recall at 34 → cue bits 40, content 41.
    assert_eq!(ol_at(&got, 40), l.cue_neurons(11));
    assert_eq!(ol_at(&got, 41), vec![l.content(5)]);
    // An injection for a tick already past is applied at the next tick and counted.
    p.inject(&[(5, 0)]);
    p.grant
        .send(&Grant {
            seq: 10,
            until: 0,
            flags: grant_flags::FINISH,
            _pad: 0,
        })
        .unwrap();
    let core = th.join().unwrap();
    assert_eq!(core.stats.late, 1);
    assert!(core.finished());
    stop.store(true, Ordering::Relaxed);
}

#[test]
fn restore_from_map_store_snapshot_continues_the_clock() {
    let dir = std::env::temp_dir().join(format!("core-restore-db-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let db = dir.join("map.db");
    let _ = std::fs::remove_file(&db);
    let mut w = vec![0f32; 36 * 8];
    w[10 * 8 + 3] = 6.0; // position 11 holds step (3)
    {
        let mut s = store::Store::open(&db, store::Sync::Normal).unwrap();
        let chunk = WeightChunk {
            snapshot: 500,
            tick: 500,
            cues: 36,
            contents: 8,
            offset: 0,
            chunks: 1,
            weights: protocol::FixedVec::from_slice(&w).unwrap(),
        };
        assert!(s.add_weight_chunk(&chunk).unwrap().is_some());
    }
    let mut brain = Brain::new(&BrainConfig {
        width: 6,
        height: 6,
        decoder: Decoder::GateLevel,
    })
    .unwrap();
    assert_eq!(
        spiking_core::restore_from_db(&mut brain, &db).unwrap(),
        Some(500)
    );
    assert_eq!(brain.now(), 501);
    // A 4x4 network cannot take a 6x6 snapshot: clear error.
    let mut small = Brain::new(&BrainConfig {
        width: 4,
        height: 4,
        decoder: Decoder::GateLevel,
    })
    .unwrap();
    let e = spiking_core::restore_from_db(&mut small, &db)
        .unwrap_err()
        .to_string();
    assert!(e.contains("36x8") && e.contains("16x8"), "{e}");
    let (p, stop, th) = start_with(brain, Options::default(), |_| {});
    let l = Layout::new(6, 6);
    // A restarted planner asks the time, then recalls.
    let (r, _) = p.grant(1, 0, 0);
    assert_eq!(r.tick, 500);
    p.inject(&l.recall(510, 11));
    let (_, b) = p.grant(2, 530, 0);
    assert_eq!(ol_at(&b, 517), vec![l.content(3)]);
    stop.store(true, Ordering::Relaxed);
    th.join().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

/// One learn, a checkpoint grant, then a recall and a grant over it. `ahead`:
/// the recall is injected before the checkpoint grant is answered (a planner
/// that overlaps it with its next step). Returns the spikes and the journal.
fn checkpoint_then_recall(ahead: bool, journal: &std::path::Path) -> (Vec<SpikeBatch>, String) {
    let cfg = BrainConfig {
        width: 6,
        height: 6,
        decoder: Decoder::GateLevel,
    };
    let j =
        spiking_core::Journal::create(journal, &spiking_core::journal::header(6, 6, "gate"), false)
            .unwrap();
    let hub = MemHub::new();
    let p = Planner::new(&Bus::in_memory("t1", &hub));
    let mut core = Core::open(
        &Bus::in_memory("t1", &hub),
        Brain::new(&cfg).unwrap(),
        Options::default(),
    )
    .unwrap()
    .with_journal(j, Box::new(move || Ok(Brain::new(&cfg)?)));
    let l = Layout::new(6, 6);
    let (inj, next) = l.reinforced_learn(1, 11, 5);
    p.inject(&inj);
    let mark = next + 20;
    let cp = Grant {
        seq: 1,
        until: mark - 1,
        flags: grant_flags::CHECKPOINT,
        _pad: 0,
    };
    let mut got = Vec::new();
    p.grant.send(&cp).unwrap();
    if ahead {
        // Queued before the core looks at the grant.
        p.inject(&l.recall(mark + 5, 11));
    }
    core.handle_grant(cp).unwrap();
    assert_eq!(p.reached.try_recv().unwrap().unwrap().seq, 1);
    if !ahead {
        p.inject(&l.recall(mark + 5, 11));
    }
    core.handle_grant(Grant {
        seq: 2,
        until: mark + 40,
        flags: grant_flags::CHECKPOINT,
        _pad: 0,
    })
    .unwrap();
    p.spikes.drain_into(&mut got).unwrap();
    (got, std::fs::read_to_string(journal).unwrap())
}

#[test]
fn injections_sent_ahead_of_a_checkpoint_grant_come_after_its_mark() {
    let dir = tempfile::tempdir().unwrap();
    let (seq_spikes, seq_journal) = checkpoint_then_recall(false, &dir.path().join("a"));
    let (ahead_spikes, ahead_journal) = checkpoint_then_recall(true, &dir.path().join("b"));
    assert_eq!(ahead_spikes, seq_spikes);
    assert_eq!(ahead_journal, seq_journal);
    // The recall's injection is journaled after the first mark, not before it.
    let lines: Vec<&str> = seq_journal.lines().collect();
    let first_mark = lines.iter().position(|l| l.starts_with("m ")).unwrap();
    let mark: u64 = lines[first_mark][2..].parse().unwrap();
    let tick = |l: &str| -> Option<u64> { l.strip_prefix("i ")?.split(' ').next()?.parse().ok() };
    let after: Vec<usize> = (0..lines.len())
        .filter(|&i| tick(lines[i]).is_some_and(|t| t >= mark))
        .collect();
    assert!(!after.is_empty(), "{seq_journal}");
    assert!(after.iter().all(|&i| i > first_mark), "{seq_journal}");
    // And it was recalled: OL cue and content after the recall tick.
    let l = Layout::new(6, 6);
    assert!(seq_spikes
        .iter()
        .any(|b| b.population == Population::Ol.code()
            && b.neurons.as_slice().contains(&l.content(5))));
}
