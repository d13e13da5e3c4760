//! `bus::stop_waits`: ends the blocked waits in progress early, the way a
//! SIGTERM does in a service (runtime::shutdown calls it from the handler).
//! Its own test binary: the stop word is process-wide.
use bus::{Bus, BusConfig};
use protocol::{topics, Grant};
use std::time::{Duration, Instant};

#[test]
fn stop_ends_a_blocked_wait_once() {
    let robot = format!("stop{}", std::process::id());
    let cfg = BusConfig {
        prefix: Some("hnbustest_".into()),
        spin: Duration::ZERO,
        ..BusConfig::default()
    };
    let bus = Bus::iceoryx2_with(&robot, "stop", cfg).unwrap();
    let tx = bus.publisher(topics::CORE_GRANT).unwrap();
    let rx = bus.subscriber(topics::CORE_GRANT).unwrap();
    std::thread::scope(|s| {
        let t = Instant::now();
        let h = s.spawn(|| rx.recv_timeout(Duration::from_secs(120)).unwrap());
        std::thread::sleep(Duration::from_millis(200));
        bus::stop_waits();
        // Woken like a timeout: nothing received, long before the 120 s.
        assert_eq!(h.join().unwrap(), None);
        assert!(t.elapsed() < Duration::from_secs(60), "{:?}", t.elapsed());
    });
    // Only once: a later wait (here of a new thread) blocks until a message comes.
    std::thread::scope(|s| {
        let h = s.spawn(|| rx.recv_timeout(Duration::from_secs(120)).unwrap());
        std::thread::sleep(Duration::from_millis(300));
        tx.send(&Grant {
            seq: 3,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(h.join().unwrap().map(|g| g.seq), Some(3));
    });
    // wait_any too.
    std::thread::scope(|s| {
        let h = s.spawn(|| bus::wait_any(&[&rx], Duration::from_secs(120)).unwrap());
        std::thread::sleep(Duration::from_millis(200));
        bus::stop_waits();
        assert!(!h.join().unwrap());
    });
}
