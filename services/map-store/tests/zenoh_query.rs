//! map/current over Zenoh: a local peer session serves and queries itself (no ports).
use protocol::MapUpdate;
use std::time::Duration;
use store::{Store, Sync};

#[test]
fn current_map_query_answers_json() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("m.db");
    let world = nav::World::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../launch/worlds/test6x6simple.toml"),
    )
    .unwrap();
    let mut s = Store::open(&db, Sync::Normal).unwrap();
    s.apply_update(&MapUpdate {
        seq: 1,
        tick: 1,
        position: 3,
        state: 1,
        _pad: [0; 3],
    })
    .unwrap();
    s.apply_update(&MapUpdate {
        seq: 2,
        tick: 64,
        position: 36,
        state: 2,
        _pad: [0; 3],
    })
    .unwrap();
    let cfg = bus::zenoh::ZenohConfig {
        listen: vec![],
        ..Default::default()
    };
    let session = cfg.open().unwrap();
    let _q = map_store::service::serve_current_map(&session, "zq", db.clone(), world).unwrap();
    let r =
        bus::zenoh::get_json(&session, "hipponav/zq/map/current", Duration::from_secs(5)).unwrap();
    assert_eq!(r.len(), 1);
    let v = r[0].as_ref().unwrap();
    assert_eq!(v["width"], 6);
    assert_eq!(v["cells"][2], 1);
    assert_eq!(v["cells"][35], 2);
    assert_eq!(v["updates"], 2);
    // Committed later: the next query sees it.
    s.apply_update(&MapUpdate {
        seq: 3,
        tick: 127,
        position: 4,
        state: 5,
        _pad: [0; 3],
    })
    .unwrap();
    let r = bus::zenoh::get_json(
        &session,
        "hipponav/zq/map/current?position=4",
        Duration::from_secs(5),
    )
    .unwrap();
    assert_eq!(r[0].as_ref().unwrap()["state"], 5);
    let r = bus::zenoh::get_json(
        &session,
        "hipponav/zq/map/current?position=99",
        Duration::from_secs(5),
    )
    .unwrap();
    assert!(r[0].as_ref().unwrap_err().contains("outside 1..=36"));
}
