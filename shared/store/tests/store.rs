use protocol::{Checkpoint, FixedStr, FixedVec, MapUpdate, WeightChunk};
use store::{Store, Sync};

fn upd(seq: u64, position: u32, state: u8) -> MapUpdate {
    MapUpdate {
        seq,
        tick: seq * 63,
        position,
        state,
        _pad: [0; 3],
    }
}

#[test]
fn updates_dedup_by_seq_and_survive_reopen() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("map.db");
    {
        let mut s = Store::open(&db, Sync::Normal).unwrap();
        s.bind_world("w", 6, 6).unwrap();
        assert!(s.apply_update(&upd(1, 3, 1)).unwrap());
        assert!(s.apply_update(&upd(2, 36, 2)).unwrap());
        // A resend with the same seq (even with other content) changes nothing.
        assert!(!s.apply_update(&upd(2, 36, 5)).unwrap());
        assert!(s.apply_update(&upd(3, 4, 5)).unwrap());
        assert!(s.apply_update(&upd(4, 4, 3)).unwrap());
        assert_eq!(s.update_count().unwrap(), 4);
    }
    // Reopen: everything committed is there, and resends are still duplicates.
    let mut s = Store::open(&db, Sync::Normal).unwrap();
    s.bind_world("w", 6, 6).unwrap();
    assert!(s.bind_world("other", 6, 6).is_err());
    assert!(!s.apply_update(&upd(3, 4, 5)).unwrap());
    assert_eq!(s.update_count().unwrap(), 4);
    assert_eq!(s.max_update_seq().unwrap(), 4);
    let map = s.current_map(6, 6).unwrap();
    assert_eq!(map[2], 1);
    assert_eq!(map[3], 3, "last learn (seq 4: step) wins over free");
    assert_eq!(map[35], 2);
    assert_eq!(map.iter().filter(|&&x| x != 0).count(), 3);
}

/// A clean close leaves the last commits in the WAL (no checkpoint on close: it
/// cost milliseconds of fsyncs at every launch's end), and whoever opens the
/// database next reads them: a read-only open, a plain SQLite connection, the
/// writer again.
#[test]
fn a_closed_store_keeps_its_wal_and_every_opener_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("map.db");
    {
        let mut s = Store::open(&db, Sync::Normal).unwrap();
        s.bind_world("w", 6, 6).unwrap();
        for i in 1..=40u64 {
            s.apply_update(&upd(i, (i % 36) as u32 + 1, 5)).unwrap();
        }
    }
    let wal = dir.path().join("map.db-wal");
    let len = std::fs::metadata(&wal).map(|m| m.len()).unwrap_or(0);
    assert!(len > 0, "the WAL was folded in and removed on close");
    let ro = Store::open_read_only(&db).unwrap().unwrap();
    assert_eq!(ro.update_count().unwrap(), 40);
    drop(ro);
    let c = rusqlite::Connection::open(&db).unwrap();
    let n: i64 = c
        .query_row("SELECT count(*) FROM updates", [], |r| r.get(0))
        .unwrap();
    assert_eq!(n, 40);
    drop(c);
    let s = Store::open(&db, Sync::Normal).unwrap();
    assert_eq!(s.max_update_seq().unwrap(), 40);
}

#[test]
fn checkpoints_and_read_only_open() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("map.db");
    assert!(Store::open_read_only(&db).unwrap().is_none());
    let mut s = Store::open(&db, Sync::Full).unwrap();
    for it in 1..=3u64 {
        let c = Checkpoint {
            seq: it,
            iteration: it,
            tick: 100 * it,
            last_update: 2 * it,
            json: FixedStr::try_from_str(&format!("{{\"it\":{it}}}")).unwrap(),
        };
        assert!(s.apply_checkpoint(&c).unwrap());
        assert!(!s.apply_checkpoint(&c).unwrap());
    }
    let ro = Store::open_read_only(&db).unwrap().unwrap();
    let c = ro.latest_checkpoint().unwrap().unwrap();
    assert_eq!((c.seq, c.iteration, c.tick, c.last_update), (3, 3, 300, 6));
    assert_eq!(c.json, "{\"it\":3}");
}

#[test]
fn weight_snapshot_assembles_from_chunks_in_any_order() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Store::open(&dir.path().join("m.db"), Sync::Normal).unwrap();
    let (cues, contents) = (100u32, 8u32);
    let all: Vec<f32> = (0..cues * contents).map(|x| x as f32 * 0.125).collect();
    let chunks: Vec<WeightChunk> = all
        .chunks(512)
        .enumerate()
        .map(|(j, w)| WeightChunk {
            snapshot: 7,
            tick: 999,
            cues,
            contents,
            offset: (j * 512) as u32,
            chunks: 2,
            weights: FixedVec::from_slice(w).unwrap(),
        })
        .collect();
    assert!(s.add_weight_chunk(&chunks[1]).unwrap().is_none());
    assert!(
        s.add_weight_chunk(&chunks[1]).unwrap().is_none(),
        "duplicate chunk"
    );
    let snap = s.add_weight_chunk(&chunks[0]).unwrap().expect("complete");
    assert_eq!(snap.weights, all);
    let t = snap.triples();
    assert_eq!(t[9], (1, 1, 9.0 * 0.125));
    assert_eq!(s.latest_snapshot().unwrap().unwrap(), snap);
    // A malformed chunk is a clear error, not a panic.
    let mut bad = chunks[0];
    bad.offset = 700;
    let e = s.add_weight_chunk(&bad).unwrap_err().to_string();
    assert!(e.contains("exceeds 100x8"), "{e}");
}

#[test]
fn spikes_are_durable_and_replays_do_not_duplicate_them() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("map.db");
    {
        let mut s = Store::open(&db, Sync::Normal).unwrap();
        assert_eq!(s.add_spikes(&[(5, 1, 3), (5, 0, 2), (4, 2, 1)]).unwrap(), 3);
    }
    let mut s = Store::open(&db, Sync::Normal).unwrap();
    // A replay after a rewind re-emits the same spikes: no duplicates.
    assert_eq!(s.add_spikes(&[(5, 1, 3), (6, 1, 0)]).unwrap(), 1);
    assert_eq!(
        s.spikes().unwrap(),
        vec![(4, 2, 1), (5, 0, 2), (5, 1, 3), (6, 1, 0)],
        "in emission order: tick, population, neuron"
    );
}

#[test]
fn map_log_as_of_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Store::open(&dir.path().join("map.db"), Sync::Normal).unwrap();
    for u in [upd(1, 3, 1), upd(2, 4, 5), upd(3, 4, 3), upd(4, 5, 5)] {
        s.apply_update(&u).unwrap();
    }
    let m = s.map_at(3, 2, 2).unwrap();
    assert_eq!(m, vec![0, 0, 1, 5, 0, 0]);
    let m = s.map_at(3, 2, 4).unwrap();
    assert_eq!(m, vec![0, 0, 1, 3, 5, 0]);
}

#[test]
fn a_checkpoint_resent_with_other_content_replaces_the_old_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Store::open(&dir.path().join("map.db"), Sync::Normal).unwrap();
    let cp = |tick: u64, j: &str| Checkpoint {
        seq: 7,
        iteration: 3,
        tick,
        last_update: 9,
        json: FixedStr::try_from_str(j).unwrap(),
    };
    assert!(s.apply_checkpoint(&cp(100, "{\"a\":1}")).unwrap());
    assert!(!s.apply_checkpoint(&cp(100, "{\"a\":1}")).unwrap());
    assert!(s.apply_checkpoint(&cp(120, "{\"a\":2}")).unwrap());
    let row = s.latest_checkpoint().unwrap().unwrap();
    assert_eq!((row.tick, row.json.as_str()), (120, "{\"a\":2}"));
}

#[test]
fn damaged_databases_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("map.db");
    std::fs::write(
        &db,
        b"this is not an sqlite database, just garbage bytes....",
    )
    .unwrap();
    let e = Store::open(&db, Sync::Normal)
        .err()
        .expect("garbage must not open");
    let msg = e.to_string();
    assert!(msg.contains("map.db"), "{msg}");
    let e = Store::open_read_only(&db)
        .err()
        .expect("garbage must not open read-only");
    assert!(e.to_string().contains("map.db"), "{e}");

    // A real database cut in half.
    let good = dir.path().join("good.db");
    {
        let mut s = Store::open(&good, Sync::Full).unwrap();
        s.bind_world("w", 6, 6).unwrap();
        for i in 1..=500u64 {
            s.apply_update(&upd(i, (i % 36) as u32 + 1, 5)).unwrap();
        }
        s.add_spikes(&(0..5000u64).map(|t| (t, 1, 3)).collect::<Vec<_>>())
            .unwrap();
    }
    // Fold the WAL into the main file, then truncate it.
    {
        let c = rusqlite::Connection::open(&good).unwrap();
        c.execute_batch("PRAGMA wal_checkpoint(TRUNCATE);").unwrap();
    }
    let _ = std::fs::remove_file(dir.path().join("good.db-wal"));
    let _ = std::fs::remove_file(dir.path().join("good.db-shm"));
    let bytes = std::fs::read(&good).unwrap();
    let cut = dir.path().join("cut.db");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = Store::open(&cut, Sync::Normal)
        .err()
        .expect("a truncated database must not open");
    let msg = e.to_string();
    assert!(msg.contains("cut.db") && msg.contains("damaged"), "{msg}");

    // An SQLite file of something else.
    let other = dir.path().join("other.db");
    rusqlite::Connection::open(&other)
        .unwrap()
        .execute_batch("CREATE TABLE t(x);")
        .unwrap();
    let e = Store::open_read_only(&other)
        .err()
        .expect("not a map-store file");
    assert!(e.to_string().contains("other.db"), "{e}");
}

/// A group (what the map-store does per poll) is one transaction: nothing of it
/// is visible to another connection before the commit, a rollback undoes all of
/// it, and a write that fails inside it is undone alone.
#[test]
fn a_group_commits_everything_at_once_or_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("m.db");
    let mut s = Store::open(&db, Sync::Normal).unwrap();
    s.bind_world("w", 6, 6).unwrap();
    let reader = Store::open_read_only(&db)
        .unwrap()
        .expect("the file exists");

    s.begin_group().unwrap();
    assert!(s.apply_update(&upd(1, 3, 1)).unwrap());
    assert!(s.apply_update(&upd(2, 4, 5)).unwrap());
    assert_eq!(s.add_spikes(&[(10, 1, 7), (11, 2, 0)]).unwrap(), 2);
    // A malformed chunk fails inside the group without undoing the rest.
    let bad = WeightChunk {
        snapshot: 1,
        tick: 5,
        cues: 2,
        contents: 8,
        offset: 15,
        chunks: 1,
        weights: FixedVec::from_slice(&[1.0, 2.0]).unwrap(),
    };
    assert!(s.add_weight_chunk(&bad).is_err());
    assert_eq!(s.update_count().unwrap(), 2, "the writer sees its group");
    assert_eq!(
        reader.update_count().unwrap(),
        0,
        "not durable before the commit"
    );
    s.commit_group().unwrap();
    assert_eq!(reader.update_count().unwrap(), 2);
    assert_eq!(reader.spikes().unwrap(), vec![(10, 1, 7), (11, 2, 0)]);
    // Committing outside a group is a no-op.
    s.commit_group().unwrap();

    s.begin_group().unwrap();
    assert!(s.apply_update(&upd(3, 5, 3)).unwrap());
    s.rollback_group();
    assert_eq!(s.update_count().unwrap(), 2);
    drop(s);
    let s = Store::open(&db, Sync::Normal).unwrap();
    assert_eq!(s.update_count().unwrap(), 2);
    assert_eq!(s.current_map(6, 6).unwrap()[3], 5);
}
