//! The planner keeps map updates until the map-store acknowledges them, and resends
//! them when the map-store (re)starts; the map-store dedups by seq across restarts.
use bus::{Bus, MemHub};
use global_planner::mapsink::MapSink;
use global_planner::peers::Peers;
use map_store::service::{MapStore, Options};
use std::path::{Path, PathBuf};
use std::time::Duration;
use store::{Store, Sync};

fn world() -> nav::World {
    let f = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch/worlds/test6x6simple.toml");
    nav::World::load(&f).unwrap()
}

fn store(hub: &MemHub, db: &Path, out: PathBuf) -> MapStore {
    let opts = Options {
        out,
        decoder: brain::Decoder::GateLevel,
        record_spikes: false,
        exit_when_done: true,
        lockstep: true,
        initial_map: None,
        awaiting_replay: false,
    };
    MapStore::open(
        &Bus::in_memory("r1", hub),
        Store::open(db, Sync::Normal).unwrap(),
        world(),
        opts,
    )
    .unwrap()
}

/// What a map-store restart must not lose: every update it committed. (The spikes it
/// missed are replayed by the planner, which needs a new pid to notice the restart:
/// tests/tests/crash_restart.rs kills a real map-store; the store's side of the
/// replay is in services/map-store/tests/replay.rs.)
#[test]
fn a_restarted_map_store_keeps_what_it_committed_and_dedups_by_seq() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("map.db");
    let hub = MemHub::new();
    let bus = Bus::in_memory("r1", &hub);
    let mut sink = MapSink::open(
        &bus,
        1,
        1,
        Duration::from_secs(3600),
        Peers::open(&bus).unwrap(),
    )
    .unwrap();
    let mut ms = store(&hub, &db, dir.path().join("out"));
    sink.pump(); // its Ready status

    // Normal operation: committed and acknowledged, no resend.
    sink.publish_update(3, 1, 1);
    sink.publish_update(36, 2, 64);
    sink.publish_update(4, 5, 127);
    ms.poll().unwrap();
    sink.pump();
    assert_eq!((sink.unacked(), sink.resent), (0, 0));

    // The map-store dies; updates published meanwhile stay pending.
    drop(ms);
    sink.publish_update(10, 5, 190);
    sink.publish_update(4, 3, 253);
    assert_eq!(sink.unacked(), 2);

    // Restarted on the same file: nothing committed is lost.
    let mut ms = store(&hub, &db, dir.path().join("out"));
    assert_eq!(ms.store.update_count().unwrap(), 3);
    let map = ms.store.current_map(6, 6).unwrap();
    assert_eq!((map[2], map[35], map[3]), (1, 2, 5));

    // A stray duplicate of seq 1 (e.g. a late resend) is acknowledged, not re-applied.
    let hub_pub = Bus::in_memory("r1", &hub)
        .publisher(protocol::topics::MAP_UPDATE)
        .unwrap();
    hub_pub
        .send(&protocol::MapUpdate {
            seq: 1,
            tick: 1,
            position: 3,
            state: 6,
            _pad: [0; 3],
        })
        .unwrap();
    ms.poll().unwrap();
    assert_eq!(ms.stats.duplicate_updates, 1);
    assert_eq!(ms.store.current_map(6, 6).unwrap()[2], 1);
}

#[test]
fn overdue_updates_are_resent_periodically() {
    let dir = tempfile::tempdir().unwrap();
    let hub = MemHub::new();
    // Resend period zero: every pump resends whatever is still unacknowledged, as a
    // planner does when acks are lost or late.
    let bus = Bus::in_memory("r1", &hub);
    let mut sink = MapSink::open(&bus, 7, 1, Duration::ZERO, Peers::open(&bus).unwrap()).unwrap();
    let mut ms = store(&hub, &dir.path().join("m.db"), dir.path().join("out"));
    sink.pump(); // the Ready status (nothing pending yet)
    sink.publish_update(5, 5, 10); // sent, and resent at once (no ack yet)
    sink.publish_update(6, 5, 73);
    assert!(sink.resent >= 2);
    ms.poll().unwrap();
    sink.pump();
    assert_eq!(sink.unacked(), 0);
    // Each seq committed once; the extra copies were duplicates.
    assert_eq!(ms.store.update_count().unwrap(), 2);
    assert_eq!(
        ms.store.max_update_seq().unwrap(),
        8,
        "seqs continue from the first given"
    );
    assert!(ms.stats.duplicate_updates >= 2);
}
