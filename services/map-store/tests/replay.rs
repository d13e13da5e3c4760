//! A map-store restarted within a run holds its checkpoints until the planner has
//! replayed the core's spike batches it missed (`map/replay`): a committed and
//! acknowledged checkpoint must imply its spikes are stored, or a rewind or the
//! end of the run would build on a store with holes.
use bus::{Bus, MemHub};
use map_store::service::{MapStore, Options};
use protocol::{topics, Checkpoint, MapAck, Population, SpikeBatch};
use std::path::Path;
use store::{Store, Sync};

fn store(hub: &MemHub, db: &Path, out: &Path, restarted: bool) -> MapStore {
    let f = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch/worlds/test6x6simple.toml");
    let opts = Options {
        out: out.to_path_buf(),
        decoder: brain::Decoder::GateLevel,
        record_spikes: true,
        exit_when_done: true,
        lockstep: true,
        initial_map: None,
        awaiting_replay: restarted,
    };
    MapStore::open(
        &Bus::in_memory("r1", hub),
        Store::open(db, Sync::Normal).unwrap(),
        nav::World::load(&f).unwrap(),
        opts,
    )
    .unwrap()
}

/// A map-store on an in-memory bus, and that bus for the test's own ports.
struct Rig {
    bus: Bus,
    ms: MapStore,
    _dir: tempfile::TempDir,
}

fn rig(restarted: bool) -> Rig {
    let dir = tempfile::tempdir().unwrap();
    let hub = MemHub::new();
    let ms = store(&hub, &dir.path().join("map.db"), dir.path(), restarted);
    Rig {
        bus: Bus::in_memory("r1", &hub),
        ms,
        _dir: dir,
    }
}

fn checkpoint(seq: u64, tick: u64) -> Checkpoint {
    let mut c = Checkpoint {
        seq,
        iteration: seq,
        tick,
        last_update: 0,
        json: Default::default(),
    };
    c.json.set("{}").unwrap();
    c
}

fn batch(tick: u64, neuron: u32) -> SpikeBatch {
    let mut b = SpikeBatch::new(tick, Population::Ol);
    b.neurons.push(neuron).unwrap();
    b
}

fn acks(sub: &bus::Subscriber<MapAck>) -> Vec<(u64, u8)> {
    let mut v = Vec::new();
    while let Some(a) = sub.try_recv().unwrap() {
        v.push((a.seq, a.kind));
    }
    v
}

#[test]
fn a_restarted_store_acknowledges_no_checkpoint_before_the_replay_of_its_spikes() {
    let Rig { bus, mut ms, _dir } = rig(true);
    let cps = bus.publisher(topics::MAP_CHECKPOINT).unwrap();
    let live = bus.publisher(topics::CORE_SPIKES).unwrap();
    let replay = bus.publisher(topics::MAP_REPLAY).unwrap();
    let ack = bus.subscriber(topics::MAP_ACK).unwrap();

    // Spikes at ticks 10 and 20 went by while it was down; tick 30 arrives live.
    live.send(&batch(30, 3)).unwrap();
    cps.send(&checkpoint(4, 31)).unwrap();
    ms.poll().unwrap();
    assert!(
        acks(&ack).is_empty(),
        "held: its spikes may still be in the replay"
    );
    assert!(ms.store.latest_checkpoint().unwrap().is_none());

    // The replay: what it missed (and a duplicate of what it has), then the end.
    for b in [batch(10, 1), batch(20, 2), batch(30, 3)] {
        replay.send(&b).unwrap();
    }
    replay.send(&SpikeBatch::replay_end(3)).unwrap();
    ms.poll().unwrap();
    assert_eq!(acks(&ack), vec![(4, 2)]);
    assert_eq!(ms.store.latest_checkpoint().unwrap().unwrap().seq, 4);
    let ol = Population::Ol.code();
    assert_eq!(
        ms.store.spikes().unwrap(),
        vec![(10, ol, 1), (20, ol, 2), (30, ol, 3)]
    );
    // From now on checkpoints are acknowledged as they come.
    cps.send(&checkpoint(5, 41)).unwrap();
    ms.poll().unwrap();
    assert_eq!(acks(&ack), vec![(5, 2)]);
}

#[test]
fn a_replay_that_lost_batches_fails_the_store_naming_what_is_lost() {
    let Rig { bus, mut ms, _dir } = rig(true);
    let replay = bus.publisher(topics::MAP_REPLAY).unwrap();
    replay.send(&batch(10, 1)).unwrap();
    replay.send(&SpikeBatch::replay_end(2)).unwrap();
    let e = ms.poll().unwrap_err().to_string();
    assert!(
        e.contains("map/replay") && e.contains("sent 2") && e.contains("1 arrived"),
        "{e}"
    );
}

#[test]
fn a_store_on_its_first_start_does_not_wait_for_a_replay() {
    let Rig { bus, mut ms, _dir } = rig(false);
    let cps = bus.publisher(topics::MAP_CHECKPOINT).unwrap();
    let ack = bus.subscriber(topics::MAP_ACK).unwrap();
    cps.send(&checkpoint(1, 5)).unwrap();
    ms.poll().unwrap();
    assert_eq!(acks(&ack), vec![(1, 2)]);
}

fn reached(batches: u64, tick: u64) -> protocol::Reached {
    protocol::Reached {
        seq: 1,
        tick,
        batches,
        max_late_us: 0,
    }
}

/// A store counts the batches that reach it against the core's own count: one
/// lost for it (a subscriber that did not connect in time) fails it, naming the
/// counts, instead of leaving a hole in spikes.csv; an exact count passes, and
/// a restarted store (whose missed batches come from the replay) does not count.
#[test]
fn a_spike_batch_lost_for_the_store_fails_it_instead_of_a_hole_in_its_outputs() {
    for (restarted, sent, counted, fails) in [
        (false, 3, 3, false),
        (false, 3, 4, true),
        (true, 3, 4, false),
    ] {
        let Rig { bus, mut ms, _dir } = rig(restarted);
        let live = bus.publisher(topics::CORE_SPIKES).unwrap();
        let answers = bus.publisher(topics::CORE_REACHED).unwrap();
        for t in 0..sent {
            live.send(&batch(t, 1)).unwrap();
        }
        answers.send(&reached(counted, 10)).unwrap();
        // Sent after the answer: not the answer's.
        live.send(&batch(11, 1)).unwrap();
        let r = ms.poll();
        match (fails, r) {
            (false, Ok(_)) => {}
            (true, Err(e)) => {
                let e = e.to_string();
                assert!(e.contains("3 of the 4 spike batches"), "{e}");
                assert!(e.contains("by tick 10"), "{e}");
            }
            (f, r) => panic!(
                "restarted {restarted}, {sent} sent, {counted} counted: fails {f}, got {r:?}"
            ),
        }
        // The next answer, after the batch sent behind the first one.
        if !fails {
            answers.send(&reached(counted + 1, 12)).unwrap();
            assert!(ms.poll().is_ok(), "restarted {restarted}");
        }
    }
}
