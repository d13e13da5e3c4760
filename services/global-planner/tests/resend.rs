//! The planner keeps map updates until the map-store acknowledges them, and resends
//! them when the map-store (re)starts; the map-store dedups by seq across restarts.
use bus::{Bus, MemHub};
use global_planner::mapsink::MapSink;
use map_store::service::{MapStore, Options};
use store::{Store, Sync};
use std::path::{Path, PathBuf};
use std::time::Duration;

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
    };
    MapStore::open(
        &Bus::in_memory("r1", hub),
        Store::open(db, Sync::Normal).unwrap(),
        world(),
        opts,
    )
    .unwrap()
}

#[test]
fn unacked_updates_are_resent_after_a_map_store_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("map.db");
    let hub = MemHub::new();
    // A long resend period: only the map-store's (re)start triggers resends here.
    let mut sink =
        MapSink::open(&Bus::in_memory("r1", &hub), 1, 1, Duration::from_secs(3600)).unwrap();

    // No map-store yet: the updates go nowhere, but are kept.
    sink.publish_update(3, 1, 1);
    sink.publish_update(36, 2, 64);
    assert_eq!(sink.unacked(), 2);

    // The map-store starts: its Ready status makes the planner resend.
    let mut ms = store(&hub, &db, dir.path().join("out"));
    sink.pump();
    assert_eq!(sink.resent, 2);
    ms.poll().unwrap();
    sink.pump();
    assert_eq!(sink.unacked(), 0);
    assert_eq!(ms.store.update_count().unwrap(), 2);

    // Normal operation: committed and acknowledged, no resend.
    sink.publish_update(4, 5, 127);
    ms.poll().unwrap();
    sink.pump();
    assert_eq!((sink.unacked(), sink.resent), (0, 2));

    // The map-store dies; updates published meanwhile are lost on the wire.
    drop(ms);
    sink.publish_update(10, 5, 190);
    sink.publish_update(4, 3, 253);
    assert_eq!(sink.unacked(), 2);

    // Restarted on the same file: nothing committed is lost, the rest is resent.
    let mut ms = store(&hub, &db, dir.path().join("out"));
    assert_eq!(ms.store.update_count().unwrap(), 3);
    sink.pump();
    ms.poll().unwrap();
    sink.pump();
    assert_eq!(sink.unacked(), 0);
    assert_eq!(ms.store.update_count().unwrap(), 5);
    let map = ms.store.current_map(6, 6).unwrap();
    assert_eq!((map[2], map[35], map[3], map[9]), (1, 2, 3, 5));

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
    let mut sink = MapSink::open(&Bus::in_memory("r1", &hub), 7, 1, Duration::ZERO).unwrap();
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
