//! The core's protocol over the in-memory hub: grants, spikes, reached, snapshots.
use brain::{ops, Brain, BrainConfig, Decoder, Layout};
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
        self.grant.send(&Grant { seq, until, flags, _pad: 0 }).unwrap();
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
    let hub = MemHub::new();
    let core_bus = Bus::in_memory("t1", &hub);
    let planner = Planner::new(&Bus::in_memory("t1", &hub));
    let brain = Brain::new(&BrainConfig { width: w, height: h, decoder: Decoder::GateLevel }).unwrap();
    let mut core = Core::open(&core_bus, brain, Options::default()).unwrap();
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
    let l = Layout::new(6, 6).unwrap();
    // Reinforced learn of free (5) at position 11 from tick 1.
    let (inj, next) = ops::reinforced_learn(&l, 1, 11, 5);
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
    p.inject(&ops::recall(&l, 100, 11));
    let (_, b) = p.grant(2, 130, 0);
    assert_eq!(ol_at(&b, 106), l.cue_neurons(11));
    assert_eq!(ol_at(&b, 107), vec![l.il_content(5)]);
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
    assert_eq!((chunks[0].cues, chunks[0].contents, chunks[0].chunks), (36, 8, 1));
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
    assert_eq!(chunks.iter().map(|c| c.offset).collect::<Vec<_>>(), vec![0, 512, 1024, 1536]);
    let core = th.join().unwrap();
    assert_eq!(core.stats.rejected, 2);
    stop.store(true, Ordering::Relaxed);
}
