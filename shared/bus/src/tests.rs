use super::*;
use protocol::{topics, Population, SpikeBatch};
use std::time::Duration;

#[test]
fn in_memory_pub_sub() {
    let hub = MemHub::new();
    let a = Bus::in_memory("r1", &hub);
    let s = a.subscriber(topics::CORE_SPIKES).unwrap();
    let p = a.publisher(topics::CORE_SPIKES).unwrap();
    let mut b = SpikeBatch::new(5, Population::Ol);
    b.neurons.extend_from_slice(&[1, 2]).unwrap();
    p.send(&b).unwrap();
    assert_eq!(s.try_recv().unwrap(), Some(b));
    assert_eq!(s.try_recv().unwrap(), None);
}

#[test]
fn in_memory_fan_out_and_late_subscriber() {
    let hub = MemHub::new();
    let bus = Bus::in_memory("r1", &hub);
    let p = bus.publisher(topics::CORE_REACHED).unwrap();
    let early = bus.subscriber(topics::CORE_REACHED).unwrap();
    let early2 = Bus::in_memory("r1", &hub)
        .subscriber(topics::CORE_REACHED)
        .unwrap();
    p.send(&protocol::Reached {
        seq: 1,
        ..Default::default()
    })
    .unwrap();
    let late = bus.subscriber(topics::CORE_REACHED).unwrap();
    assert_eq!(p.subscriber_count(), 3);
    assert_eq!(early.try_recv().unwrap().map(|r| r.seq), Some(1));
    assert_eq!(early2.try_recv().unwrap().map(|r| r.seq), Some(1));
    assert_eq!(late.try_recv().unwrap(), None, "no history");
    // Another robot id is another topic.
    let other = Bus::in_memory("r2", &hub)
        .subscriber(topics::CORE_REACHED)
        .unwrap();
    p.send(&protocol::Reached {
        seq: 2,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(other.try_recv().unwrap(), None);
    assert_eq!(late.try_recv().unwrap().map(|r| r.seq), Some(2));
}

#[test]
fn in_memory_full_buffer_blocks_then_reports() {
    let hub = MemHub::new();
    let cfg = BusConfig {
        min_buffer: 4,
        max_buffer: 4,
        send_timeout: Duration::from_millis(20),
        ..Default::default()
    };
    let bus = Bus::in_memory_with("r1", &hub, cfg);
    let s = bus.subscriber(topics::MAP_UPDATE).unwrap();
    let p = bus.publisher(topics::MAP_UPDATE).unwrap();
    for seq in 0..4 {
        p.send(&protocol::MapUpdate {
            seq,
            ..Default::default()
        })
        .unwrap();
    }
    let e = p
        .send(&protocol::MapUpdate {
            seq: 4,
            ..Default::default()
        })
        .unwrap_err();
    assert!(
        matches!(&e, BusError::BufferFull { topic, .. } if topic == "hipponav/r1/map/update"),
        "{e:?}"
    );
    // A draining reader unblocks a waiting writer: nothing is lost.
    let t = std::thread::spawn(move || {
        for seq in 5..50 {
            p.send(&protocol::MapUpdate {
                seq,
                ..Default::default()
            })
            .unwrap();
        }
    });
    let mut got = Vec::new();
    while got.len() < 49 - 4 + 4 {
        match s.recv_timeout(Duration::from_secs(10)).unwrap() {
            Some(m) => got.push(m.seq),
            None => panic!("stalled at {got:?}"),
        }
    }
    t.join().unwrap();
    let want: Vec<u64> = (0..4).chain(5..50).collect();
    assert_eq!(got, want);
}

#[test]
fn in_memory_type_mismatch_and_bad_robot() {
    let hub = MemHub::new();
    let bus = Bus::in_memory("r1", &hub);
    let _p = bus.publisher(topics::CORE_GRANT).unwrap();
    let e = bus
        .subscriber_named::<protocol::Reached>("hipponav/r1/core/grant")
        .err()
        .unwrap();
    assert!(matches!(e, BusError::IncompatibleType { .. }), "{e:?}");
    assert!(e.to_string().contains("Grant"), "{e}");
    let e = Bus::in_memory("a/b", &hub)
        .publisher(topics::CORE_GRANT)
        .err()
        .unwrap();
    assert!(matches!(e, BusError::InvalidRobotId(_)), "{e:?}");
}

#[test]
fn in_memory_wait_any_wakes_on_either_topic() {
    let hub = MemHub::new();
    let bus = Bus::in_memory("r1", &hub);
    let spikes = bus.subscriber(topics::CORE_SPIKES).unwrap();
    let reached = bus.subscriber(topics::CORE_REACHED).unwrap();
    assert!(!wait_any(&[&spikes, &reached], Duration::from_millis(1)).unwrap());
    let b2 = bus.clone();
    let t = std::thread::spawn(move || {
        let p = b2.publisher(topics::CORE_REACHED).unwrap();
        p.send(&protocol::Reached {
            seq: 9,
            ..Default::default()
        })
        .unwrap();
    });
    assert!(wait_any(&[&spikes, &reached], Duration::from_secs(10)).unwrap());
    t.join().unwrap();
    assert_eq!(spikes.try_recv().unwrap(), None);
    assert_eq!(reached.try_recv().unwrap().map(|r| r.seq), Some(9));
}

#[test]
fn buffer_sizes_follow_message_size() {
    let c = BusConfig::default();
    assert_eq!(
        c.buffer_for::<SpikeBatch>(),
        (1 << 17) / std::mem::size_of::<SpikeBatch>()
    );
    assert_eq!(
        c.buffer_for::<protocol::Grant>(),
        512,
        "capped at max_buffer"
    );
    assert_eq!(
        c.buffer_for::<protocol::Checkpoint>(),
        16,
        "raised to min_buffer"
    );
}

/// A domain is swept when its owner is gone and its files are old; a live
/// owner's, a fresh one's and names of another form are left alone.
#[test]
fn sweep_removes_only_old_domains_of_dead_processes() {
    use std::time::SystemTime;
    // Above the kernel's largest pid (2^22): never alive.
    let dead = 4_194_999u32;
    let me = std::process::id();
    let tag = format!("hnsweep{me}t");
    let file = |name: &str, age_s: u64| {
        let p = std::path::PathBuf::from("/dev/shm").join(name);
        let f = std::fs::File::create(&p).unwrap();
        f.set_modified(SystemTime::now() - Duration::from_secs(age_s))
            .unwrap();
        p
    };
    let gone = [
        file(&format!("{tag}{dead}x1a_hipponav_sleepers"), 600),
        file(&format!("{tag}{dead}x1a_abc.dynamic"), 300),
    ];
    let kept = [
        // Owner alive (this test).
        file(&format!("{tag}{me}x2b_hipponav_sleepers"), 600),
        // Dead, but one of its files is recent: maybe still shutting down.
        file(&format!("{tag}{}x3c_old", dead - 1), 600),
        file(&format!("{tag}{}x3c_new", dead - 1), 1),
        // Not fresh_prefix's form.
        file(&format!("{tag}{dead}_nohex"), 600),
    ];
    let removed = crate::sweep_dead_domains(&[&tag], Duration::from_secs(60)).unwrap();
    assert_eq!(removed, vec![format!("{tag}{dead}x1a_")]);
    for p in &gone {
        assert!(!p.exists(), "{} should be swept", p.display());
    }
    for p in &kept {
        assert!(p.exists(), "{} should be kept", p.display());
        std::fs::remove_file(p).unwrap();
    }
}
