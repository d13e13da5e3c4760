//! iceoryx2 backend: threads, processes, crashes.
//!
//! Child processes are this test binary re-invoked on one `#[ignore]`d test
//! (`child`) with `BUS_TEST_ROLE` set; they print `READY` once their ports exist.
use bus::{Bus, BusConfig, BusError};
use protocol::{topics, Grant, Population, Reached, ServiceState, SpikeBatch, Status, Topic};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

const LONG: Duration = Duration::from_secs(10);

/// Topics served by queues only, for the tests of the queues' own behaviour
/// (core/grant and core/reached give their woken reader a direct lane).
const QUEUED_GRANTS: Topic<Grant> = Topic::new("test/grants");
const QUEUED_REACHED: Topic<Reached> = Topic::new("test/reached");

fn unique_robot(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}{}{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A bus of a fresh robot id whose waits block at once (no spinning): for the
/// tests of who gets woken.
fn blocking_bus(tag: &str, node: &str) -> Bus {
    let cfg = BusConfig {
        spin: Duration::ZERO,
        ..config()
    };
    Bus::iceoryx2_with(&unique_robot(tag), node, cfg).unwrap()
}

fn config() -> BusConfig {
    // A fixed prefix: each run also cleans up dead nodes left by crashed earlier runs
    // (robot ids carry the pid, so concurrent runs do not meet).
    BusConfig {
        prefix: Some("hnbustest_".into()),
        ..BusConfig::default()
    }
}

fn spawn_child(
    role: &str,
    robot: &str,
    prefix: &str,
) -> (Child, BufReader<std::process::ChildStdout>) {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "child",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("BUS_TEST_ROLE", role)
        .env("BUS_TEST_ROBOT", robot)
        .env("HIPPONAV_BUS_PREFIX", prefix)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn child test process");
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        let n = out.read_line(&mut line).unwrap();
        assert!(n > 0, "child {role} exited before READY");
        // The harness prints "test child ... " on the same line.
        if line.trim_end().ends_with("READY") {
            break;
        }
    }
    (child, out)
}

/// Child entry point (not a test on its own).
#[test]
#[ignore]
fn child() {
    let Ok(role) = std::env::var("BUS_TEST_ROLE") else {
        return;
    };
    let robot = std::env::var("BUS_TEST_ROBOT").unwrap();
    let mut cfg = BusConfig::default(); // prefix from HIPPONAV_BUS_PREFIX
    if role == "holder" {
        cfg.max_publishers = 1;
    }
    if role == "observer" {
        cfg.poll = Some(Duration::from_millis(2));
    }
    let bus = Bus::iceoryx2_with(&robot, &format!("child-{role}"), cfg).unwrap();
    match role.as_str() {
        // Works through 100 queued batches, 20 µs of CPU each, and prints how
        // often it yielded: an observer (polling bus) gives way, a loop process not.
        "observer" | "worker" => {
            let spikes = bus.subscriber(topics::CORE_SPIKES).unwrap();
            println!("READY");
            let mut got = 0;
            while got < 100 {
                if spikes.recv_timeout(LONG).unwrap().is_none() {
                    panic!("no spikes");
                }
                got += 1;
                let t = std::time::Instant::now();
                while t.elapsed() < Duration::from_micros(20) {
                    std::hint::spin_loop();
                }
            }
            println!("YIELDS {}", bus::wait_stats().courtesy_yields);
        }
        // Lockstep core stand-in: per grant, 3 spike batches then Reached.
        "echo" => {
            let grants = bus.subscriber(topics::CORE_GRANT).unwrap();
            let spikes = bus.publisher(topics::CORE_SPIKES).unwrap();
            let reached = bus.publisher(topics::CORE_REACHED).unwrap();
            println!("READY");
            let mut batches = 0;
            loop {
                let Some(g) = grants.recv_timeout(LONG).unwrap() else {
                    panic!("no grant")
                };
                if g.until == u64::MAX {
                    return;
                }
                for k in 0..3u32 {
                    let mut b = SpikeBatch::new(g.until, Population::Ol);
                    b.neurons.extend_from_slice(&[k, g.seq as u32]).unwrap();
                    spikes.send(&b).unwrap();
                    batches += 1;
                }
                reached
                    .send(&Reached {
                        seq: g.seq,
                        tick: g.until,
                        batches,
                        max_late_us: 0,
                    })
                    .unwrap();
            }
        }
        // Takes core/grant's direct lane and never reads it, until killed.
        "lane-reader" => {
            let grants = bus.subscriber(topics::CORE_GRANT).unwrap();
            // Not direct: exits before READY, which fails the parent.
            assert!(grants.is_direct(), "the child did not get the lane");
            println!("READY");
            std::thread::sleep(Duration::from_secs(120));
        }
        // Writes 3 grants into core/grant's lane, then waits to be killed.
        "lane-writer" => {
            let grants = bus.publisher(topics::CORE_GRANT).unwrap();
            for seq in 1..=3 {
                grants
                    .send(&Grant {
                        seq,
                        ..Default::default()
                    })
                    .unwrap();
            }
            println!("READY");
            std::thread::sleep(Duration::from_secs(120));
        }
        // Holds the only publisher slot of `status` and a never-drained subscriber, until killed.
        "holder" => {
            let _p = bus.publisher(topics::STATUS).unwrap();
            let _s = bus.subscriber(topics::CORE_SPIKES).unwrap();
            println!("READY");
            std::thread::sleep(Duration::from_secs(120));
        }
        r => panic!("unknown role {r}"),
    }
}

#[test]
fn ports_are_send_and_sync() {
    fn check<X: Send + Sync>() {}
    check::<Bus>();
    check::<bus::Publisher<SpikeBatch>>();
    check::<bus::Subscriber<SpikeBatch>>();
}

/// A dropped publisher waits for subscribers that are not yet connected to it
/// (iceoryx2 would reclaim its last samples from them), and only for those:
/// subscribers report on the sleepers board whom they are connected to.
#[test]
fn a_dropped_publisher_waits_only_for_unconnected_subscribers() {
    let robot = unique_robot("lg");
    // Its own board, so that no other test's subscriber shares a slot.
    let prefix = format!("hnlinger{}_", std::process::id());
    let cfg = |linger| BusConfig {
        prefix: Some(prefix.clone()),
        linger,
        ..BusConfig::default()
    };
    let a = Bus::iceoryx2_with(&robot, "test-linger-a", cfg(Duration::from_secs(60))).unwrap();
    let b = Bus::iceoryx2_with(&robot, "test-linger-b", cfg(Duration::from_secs(60))).unwrap();
    let sub = b.subscriber(QUEUED_GRANTS).unwrap();
    // Connected: the subscriber received from the publisher.
    let p = a.publisher(QUEUED_GRANTS).unwrap();
    p.send(&grant(1)).unwrap();
    assert_eq!(sub.try_recv().unwrap().map(|g| g.seq), Some(1));
    p.send(&grant(2)).unwrap();
    let t = std::time::Instant::now();
    drop(p);
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "waited out its 60 s linger for a connected subscriber"
    );
    assert_eq!(
        sub.try_recv().unwrap().map(|g| g.seq),
        Some(2),
        "lost in the drop"
    );
    // Not connected: the subscriber has not looked since this publisher appeared.
    let c = Bus::iceoryx2_with(&robot, "test-linger-c", cfg(Duration::from_secs(60))).unwrap();
    let p = c.publisher(QUEUED_GRANTS).unwrap();
    p.send(&grant(3)).unwrap();
    std::thread::scope(|s| {
        let late = s.spawn(|| {
            std::thread::sleep(Duration::from_millis(200));
            sub.try_recv().unwrap().map(|g| g.seq)
        });
        let t = std::time::Instant::now();
        drop(p);
        let waited = t.elapsed();
        assert!(
            waited >= Duration::from_millis(100),
            "did not wait for the unconnected subscriber ({waited:?})"
        );
        assert!(
            waited < Duration::from_secs(30),
            "waited out its linger: {waited:?}"
        );
        assert_eq!(late.join().unwrap(), Some(3));
    });
    drop((sub, a, b, c));
    let _ = std::fs::remove_file(format!("/dev/shm/{prefix}hipponav_sleepers"));
}

#[test]
fn pub_sub_between_threads() {
    let robot = unique_robot("th");
    let bus = Bus::iceoryx2_with(&robot, "test-threads", config()).unwrap();
    let sub = bus.subscriber(topics::CORE_SPIKES).unwrap();
    let bus2 = bus.clone();
    let t = std::thread::spawn(move || {
        let p = bus2.publisher(topics::CORE_SPIKES).unwrap();
        for tick in 0..100u64 {
            let mut b = SpikeBatch::new(tick, Population::Il);
            b.neurons.push(tick as u32 * 2).unwrap();
            p.send(&b).unwrap();
        }
        // Dropping `p` lingers (BusConfig::linger) so the woken subscriber can connect.
    });
    let mut got = Vec::new();
    while got.len() < 100 {
        match sub.recv_timeout(LONG).unwrap() {
            Some(b) => got.push(b),
            None => panic!("timeout after {} batches", got.len()),
        }
    }
    t.join().unwrap();
    for (i, b) in got.iter().enumerate() {
        assert_eq!(b.tick, i as u64);
        assert_eq!(b.neurons.as_slice(), &[i as u32 * 2]);
        assert_eq!(b.population(), Ok(Population::Il));
    }
}

#[test]
fn lockstep_round_trips_between_processes() {
    let robot = unique_robot("pr");
    let cfg = config();
    let bus = Bus::iceoryx2_with(&robot, "test-planner", cfg.clone()).unwrap();
    let spikes = bus.subscriber(topics::CORE_SPIKES).unwrap();
    let reached = bus.subscriber(topics::CORE_REACHED).unwrap();
    let grant = bus.publisher(topics::CORE_GRANT).unwrap();
    let (mut child, _out) = spawn_child("echo", &robot, cfg.prefix.as_deref().unwrap());
    assert!(grant.wait_for_subscribers(1, LONG));
    let mut total = 0;
    for seq in 1..=200u64 {
        grant
            .send(&Grant {
                seq,
                until: seq * 63,
                ..Default::default()
            })
            .unwrap();
        // Wait on both topics the way the planner does: drain spikes at every
        // wake-up, and once more after Reached.
        let mut batch = Vec::new();
        let r = loop {
            assert!(
                bus::wait_any(&[&spikes, &reached], LONG).unwrap(),
                "no answer to grant {seq}"
            );
            if let Some(r) = reached.try_recv().unwrap() {
                spikes.drain_into(&mut batch).unwrap();
                break r;
            }
            spikes.drain_into(&mut batch).unwrap();
        };
        assert_eq!((r.seq, r.tick), (seq, seq * 63));
        // Every spike ≤ T was published before Reached, so all are here now.
        assert_eq!(batch.len(), 3, "grant {seq}");
        for (k, b) in batch.iter().enumerate() {
            assert_eq!(b.tick, seq * 63);
            assert_eq!(b.neurons.as_slice(), &[k as u32, seq as u32]);
        }
        total += 3;
        assert_eq!(r.batches, total);
    }
    grant
        .send(&Grant {
            seq: 0,
            until: u64::MAX,
            ..Default::default()
        })
        .unwrap();
    assert!(child.wait().unwrap().success());
}

#[test]
fn restart_after_sigkill_reopens_topics() {
    let robot = unique_robot("rs");
    let cfg = BusConfig {
        send_timeout: Duration::from_millis(200),
        ..config()
    };
    let prefix = cfg.prefix.clone().unwrap();
    let bus = Bus::iceoryx2_with(&robot, "test-survivor", cfg.clone()).unwrap();
    let spikes = bus.publisher(topics::CORE_SPIKES).unwrap();

    let (mut child, _out) = spawn_child("holder", &robot, &prefix);
    child.kill().unwrap(); // SIGKILL: no destructor runs
    child.wait().unwrap();

    // The dead subscriber's queue fills up; send must recover (dead-node cleanup), not fail.
    let n = cfg.buffer_for::<SpikeBatch>() + 10;
    for tick in 0..n as u64 {
        spikes.send(&SpikeBatch::new(tick, Population::Ol)).unwrap();
    }

    // A restarted holder gets the single publisher slot of `status` back.
    let (mut child, _out) = spawn_child("holder", &robot, &prefix);
    child.kill().unwrap();
    child.wait().unwrap();
    // And so does this process once the second holder is dead too.
    let one_pub = BusConfig {
        max_publishers: 1,
        ..cfg
    };
    let bus1 = Bus::iceoryx2_with(&robot, "test-restarted", one_pub).unwrap();
    let st = bus1.publisher(topics::STATUS).unwrap();
    let sub = bus1.subscriber(topics::STATUS).unwrap();
    st.send(&Status::new("x", ServiceState::Ready, "ok"))
        .unwrap();
    let got = sub.recv_timeout(LONG).unwrap().unwrap();
    assert_eq!(got.service.as_str(), "x");
    assert_eq!(got.state(), Ok(ServiceState::Ready));
}

#[test]
fn wrong_message_type_is_a_clear_error() {
    let robot = unique_robot("ty");
    let bus = Bus::iceoryx2_with(&robot, "test-types", config()).unwrap();
    let _p = bus.publisher(topics::CORE_GRANT).unwrap();
    let e = bus
        .subscriber_named::<Reached>(&bus.topic_name(topics::CORE_GRANT))
        .err()
        .unwrap();
    match &e {
        BusError::IncompatibleType {
            topic, type_name, ..
        } => {
            assert_eq!(topic, &format!("hipponav/{robot}/core/grant"));
            assert_eq!(type_name, "hipponav.v1.Reached");
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(e.to_string().contains("core/grant"), "{e}");
}

#[test]
fn different_limits_are_a_clear_error() {
    let robot = unique_robot("lim");
    let bus = Bus::iceoryx2_with(&robot, "test-limits", config()).unwrap();
    let _p = bus.publisher(topics::CORE_GRANT).unwrap();
    let big = BusConfig {
        max_buffer: 100_000,
        buffer_bytes: 1 << 30,
        ..config()
    };
    let bus2 = Bus::iceoryx2_with(&robot, "test-limits2", big).unwrap();
    let e = bus2.subscriber(topics::CORE_GRANT).err().unwrap();
    assert!(matches!(e, BusError::Open { .. }), "{e:?}");
    assert!(e.to_string().contains("same BusConfig"), "{e}");
}

#[test]
fn corrupt_fixed_vec_length_does_not_crash_receiver() {
    let robot = unique_robot("cr");
    let bus = Bus::iceoryx2_with(&robot, "test-corrupt", config()).unwrap();
    let sub = bus.subscriber(topics::CORE_SPIKES).unwrap();
    let p = bus.publisher(topics::CORE_SPIKES).unwrap();
    // A misbehaving peer writes length 1_000_000 and population 99 into shared memory.
    p.send_in_place(|b: &mut SpikeBatch| {
        b.tick = 7;
        b.population = 99;
        b.neurons.clear();
        b.neurons.push(3).unwrap();
        // SAFETY: test-only: overwrite FixedVec's leading u32 length.
        unsafe { *(&mut b.neurons as *mut _ as *mut u32) = 1_000_000 };
        Ok::<(), ()>(())
    })
    .unwrap()
    .unwrap();
    let got = sub.recv_timeout(LONG).unwrap().unwrap();
    assert_eq!(got.tick, 7);
    assert!(!got.neurons.is_valid());
    assert_eq!(got.neurons.len(), protocol::MAX_SPIKES);
    assert!(got.population().is_err());
    // JSON of it stays bounded too.
    assert!(serde_json::to_string(&got).unwrap().len() < 1000);
}

#[test]
fn full_buffer_of_a_live_reader_loses_nothing() {
    let robot = unique_robot("fl");
    let cfg = BusConfig {
        min_buffer: 64,
        max_buffer: 64,
        ..config()
    };
    let bus = Bus::iceoryx2_with(&robot, "test-flood", cfg).unwrap();
    let sub = bus.subscriber(topics::CORE_SPIKES).unwrap();
    let p = bus.publisher(topics::CORE_SPIKES).unwrap();
    // Fill the queue while the reader is away, then keep writing from a thread
    // (blocks until the reader drains): every batch arrives, in order.
    for tick in 0..64u64 {
        p.send(&SpikeBatch::new(tick, Population::Ol)).unwrap();
    }
    let t = std::thread::spawn(move || {
        for tick in 64..1000u64 {
            p.send(&SpikeBatch::new(tick, Population::Ol)).unwrap();
        }
    });
    // The reader has not received yet, so it is not connected to the publisher:
    // iceoryx2 then drops a sample for its full queue instead of blocking, and
    // reports no recipient; the bus sends it again until the reader connects.
    std::thread::sleep(Duration::from_millis(100));
    for tick in 0..1000u64 {
        let b = sub
            .recv_timeout(LONG)
            .unwrap()
            .unwrap_or_else(|| panic!("lost batch {tick}"));
        assert_eq!(b.tick, tick);
    }
    t.join().unwrap();
    assert_eq!(sub.try_recv().unwrap(), None);
}

#[test]
fn big_message_built_in_place_and_read_in_place() {
    let robot = unique_robot("cp");
    let bus = Bus::iceoryx2_with(&robot, "test-checkpoint", config()).unwrap();
    let sub = bus.subscriber(topics::MAP_CHECKPOINT).unwrap();
    let p = bus.publisher(topics::MAP_CHECKPOINT).unwrap();
    let text = "x".repeat(protocol::CHECKPOINT_BYTES);
    let fill = |seq: u64, t: &str| {
        p.send_in_place(|c: &mut protocol::Checkpoint| {
            c.seq = seq;
            c.json.set(t).map(|()| c.json.len())
        })
        .unwrap()
    };
    assert_eq!(fill(3, &text), Ok(protocol::CHECKPOINT_BYTES));
    let (seq, len) = sub
        .recv_timeout_with(LONG, |c| (c.seq, c.json.as_str().len()))
        .unwrap()
        .unwrap();
    assert_eq!((seq, len), (3, protocol::CHECKPOINT_BYTES));
    // Samples are reused: a shorter text written in place over the old bytes reads
    // back exactly (nothing past its length), several times round the pool.
    for seq in 4..12 {
        assert_eq!(fill(seq, "{\"short\":1}"), Ok(11));
        let got = sub
            .recv_timeout_with(LONG, |c| (c.seq, c.json.as_str().into_owned()))
            .unwrap()
            .unwrap();
        assert_eq!(got, (seq, "{\"short\":1}".to_string()));
    }
    // A builder that fails sends nothing.
    let too_long = "y".repeat(protocol::CHECKPOINT_BYTES + 1);
    assert!(fill(99, &too_long).is_err());
    assert_eq!(sub.recv_timeout(Duration::from_millis(50)).unwrap(), None);
}

/// Hybrid wait: a message that arrives while the receiver spins, one that arrives
/// after it went to sleep in the kernel, and a timeout shorter than the spin
/// budget all behave as with a blocking receiver; wait_any spins on every queue.
#[test]
fn hybrid_wait_delivers_in_both_phases_and_honours_timeouts() {
    let robot = unique_robot("hy");
    let cfg = BusConfig {
        spin: Duration::from_millis(20),
        ..config()
    };
    let bus = Bus::iceoryx2_with(&robot, "hybrid", cfg).unwrap();
    let tx = bus.publisher(topics::CORE_GRANT).unwrap();
    let rx = bus.subscriber(topics::CORE_GRANT).unwrap();
    let other = bus.subscriber(topics::CORE_REACHED).unwrap();
    let other_tx = bus.publisher(topics::CORE_REACHED).unwrap();
    let grant = |seq| Grant {
        seq,
        until: seq,
        ..Default::default()
    };
    std::thread::scope(|s| {
        // 1. Sent 5 ms into a 20 ms spin.
        s.spawn(|| {
            std::thread::sleep(Duration::from_millis(5));
            tx.send(&grant(1)).unwrap();
        });
        let t = std::time::Instant::now();
        assert_eq!(rx.recv_timeout(LONG).unwrap().map(|g| g.seq), Some(1));
        assert!(t.elapsed() < LONG);
    });
    std::thread::scope(|s| {
        // 2. Sent 100 ms in: long after the spin ended, the kernel wake-up delivers it.
        s.spawn(|| {
            std::thread::sleep(Duration::from_millis(100));
            tx.send(&grant(2)).unwrap();
        });
        assert_eq!(rx.recv_timeout(LONG).unwrap().map(|g| g.seq), Some(2));
    });
    // 3. A timeout inside the spin budget ends the wait on time, with nothing.
    let t = std::time::Instant::now();
    assert_eq!(rx.recv_timeout(Duration::from_millis(2)).unwrap(), None);
    let waited = t.elapsed();
    assert!(
        waited >= Duration::from_millis(2) && waited < Duration::from_secs(1),
        "{waited:?}"
    );
    // 4. wait_any spins on both queues: the second one's message wakes it.
    std::thread::scope(|s| {
        s.spawn(|| {
            std::thread::sleep(Duration::from_millis(5));
            other_tx
                .send(&Reached {
                    seq: 7,
                    ..Default::default()
                })
                .unwrap();
        });
        assert!(bus::wait_any(&[&rx, &other], LONG).unwrap());
        assert_eq!(other.try_recv().unwrap().map(|r| r.seq), Some(7));
        assert_eq!(rx.try_recv().unwrap(), None);
    });
    // The notifications of messages found while spinning are still queued: the next
    // blocking wait must not report data that is not there.
    assert!(!bus::wait_any(&[&rx, &other], Duration::from_millis(30)).unwrap());
}

/// An observer that polls its queues is not woken by a message sent on a topic
/// where another receiver sleeps (the publisher rings that topic's doorbell for
/// the sleeper): it looks at its period, not once per message.
#[test]
fn a_poller_is_not_woken_by_a_doorbell_rung_for_another_receiver() {
    use std::time::Instant;
    let bus = blocking_bus("po", "poller");
    let tx = bus.publisher(topics::CORE_REACHED).unwrap();
    let sleeper = bus.subscriber(topics::CORE_REACHED).unwrap();
    // Below the bus's 50 ms recheck, which bounds every sleep.
    let period = Duration::from_millis(40);
    let poller = bus.subscriber(topics::CORE_REACHED).unwrap().polled(period);
    // A round counts if the poller was waiting before the send (a loaded machine
    // may start its thread late); under the old doorbell watch every such round
    // ended at the send, 15 ms in.
    for round in 0..5u64 {
        let (start, end, sent) = std::thread::scope(|s| {
            let woke = s.spawn(|| sleeper.recv_timeout(LONG).unwrap().map(|r| r.seq));
            let polled = s.spawn(|| {
                let t = Instant::now();
                let r = poller.recv_timeout(LONG).unwrap();
                assert_eq!(r.map(|r| r.seq), Some(round));
                (t, Instant::now())
            });
            std::thread::sleep(Duration::from_millis(15));
            let sent = Instant::now();
            tx.send(&Reached {
                seq: round,
                ..Default::default()
            })
            .unwrap();
            assert_eq!(woke.join().unwrap(), Some(round));
            let (start, end) = polled.join().unwrap();
            (start, end, sent)
        });
        if start < sent && end - start >= period - Duration::from_millis(5) {
            return;
        }
    }
    panic!("the poller was woken at the send in every round");
}

/// Rings held back (`Publisher::hold_rings`): a receiver asleep on the topic
/// sleeps through the held sends, and the release wakes it once for all of them
/// (the planner sends a move and a scan to a sleeping robot simulator this way).
#[test]
fn held_rings_wake_a_sleeper_once_for_all_the_held_messages() {
    use std::time::Instant;
    let bus = blocking_bus("hr", "held");
    let tx = bus.publisher(QUEUED_GRANTS).unwrap();
    let rx = bus.subscriber(QUEUED_GRANTS).unwrap();
    // Held for 20 ms: well below the bus's 50 ms recheck, which bounds every
    // sleep. A round counts if the receiver was asleep before the first send (a
    // loaded machine may start its thread late).
    for round in 0..5u64 {
        let (start, got, sent, released) = std::thread::scope(|s| {
            let woke = s.spawn(|| {
                let t = Instant::now();
                let a = rx.recv_timeout(LONG).unwrap().map(|g| g.seq);
                let at = Instant::now();
                let b = rx.recv_timeout(LONG).unwrap().map(|g| g.seq);
                (t, at, [a, b])
            });
            std::thread::sleep(Duration::from_millis(15));
            let sent = Instant::now();
            tx.hold_rings(true);
            tx.send(&grant(2 * round)).unwrap();
            tx.send(&grant(2 * round + 1)).unwrap();
            std::thread::sleep(Duration::from_millis(20));
            let released = Instant::now();
            tx.hold_rings(false);
            let (start, at, seqs) = woke.join().unwrap();
            assert_eq!(
                seqs,
                [Some(2 * round), Some(2 * round + 1)],
                "both, in order"
            );
            (start, at, sent, released)
        });
        if start < sent && sent.duration_since(start) >= Duration::from_millis(5) {
            assert!(
                got >= released,
                "woken {:?} after the first held send, before the release at {:?}",
                got - sent,
                released - sent
            );
            return;
        }
    }
    panic!("the receiver never got to sleep before the sends");
}

/// A bursting publisher sends `n` messages to a subscriber created before it,
/// which looks at the topic again only after `late`, and to a fresh one; both
/// must get every message.
fn old_subscriber_gets_the_whole_burst(tag: &str, connect_wait: Duration, late: Duration, n: u64) {
    let robot = unique_robot(tag);
    let cfg = BusConfig {
        min_buffer: 16,
        max_buffer: 16,
        spin: Duration::ZERO,
        connect_wait,
        ..config()
    };
    let bus = Bus::iceoryx2_with(&robot, "burst", cfg).unwrap();
    let old = bus.subscriber(QUEUED_REACHED).unwrap();
    let tx = bus.publisher(QUEUED_REACHED).unwrap().bursting();
    let fresh = bus.subscriber(QUEUED_REACHED).unwrap();
    let take = |s: &bus::Subscriber<Reached>| {
        let mut got = Vec::new();
        while (got.len() as u64) < n {
            match s.recv_timeout(LONG).unwrap() {
                Some(r) => got.push(r.seq),
                None => break,
            }
        }
        got
    };
    std::thread::scope(|s| {
        let f = s.spawn(|| take(&fresh));
        let o = s.spawn(|| {
            // Busy elsewhere for a while before it looks at the topic again.
            std::thread::sleep(late);
            take(&old)
        });
        for seq in 0..n {
            tx.send(&Reached {
                seq,
                ..Default::default()
            })
            .unwrap();
        }
        let want: Vec<u64> = (0..n).collect();
        assert_eq!(f.join().unwrap(), want);
        assert_eq!(o.join().unwrap(), want);
    });
}

/// A subscriber older than a publisher connects to it on its next receive;
/// until then iceoryx2 gives it no backpressure, and a burst longer than its
/// queue, taken by another subscriber meanwhile, was lost for it (a restarted
/// core's replay, a map-store looking again later). A bursting publisher's
/// first send waits for it to connect, so it gets the whole burst.
#[test]
fn an_older_subscriber_gets_a_new_publishers_whole_burst() {
    let wait = BusConfig::default().connect_wait;
    old_subscriber_gets_the_whole_burst("ob", wait, Duration::from_millis(20), 200);
}

/// The same when the old subscriber looks again only well after the first
/// send's wait (a background observer starved on a loaded host): the send that
/// would overflow its queue waits for it like a full queue, instead of dropping
/// one batch for it (a chaos run under 2 × `yes` lost the map-store one).
#[test]
fn a_subscriber_that_looks_again_after_the_connect_wait_still_gets_the_whole_burst() {
    let wait = Duration::from_millis(10);
    old_subscriber_gets_the_whole_burst("ol", wait, wait * 20, 100);
}

/// Every sample carries its send stamp: read topic by topic, the stamps still
/// tell the order the messages were sent in, on both backends.
#[test]
fn send_stamps_order_messages_across_topics() {
    let robot = unique_robot("st");
    let hub = bus::MemHub::new();
    for bus in [
        Bus::iceoryx2_with(&robot, "stamps", config()).unwrap(),
        Bus::in_memory(&robot, &hub),
    ] {
        let grants = bus.subscriber(QUEUED_GRANTS).unwrap();
        let reached = bus.subscriber(QUEUED_REACHED).unwrap();
        let g = bus.publisher(QUEUED_GRANTS).unwrap();
        let r = bus.publisher(QUEUED_REACHED).unwrap();
        let before = bus::stamp_now();
        g.send(&grant(1)).unwrap();
        r.send(&Reached::default()).unwrap();
        g.send(&grant(2)).unwrap();
        let stamp = |s: Option<u64>| s.expect("a message");
        // Drained in the other order: the reply first.
        let tr = stamp(reached.try_recv_stamped_with(|_, t| t).unwrap());
        let tg1 = stamp(grants.try_recv_stamped_with(|_, t| t).unwrap());
        let tg2 = stamp(grants.try_recv_stamped_with(|_, t| t).unwrap());
        assert!(
            before <= tg1 && tg1 < tr && tr < tg2 && tg2 <= bus::stamp_now(),
            "{before} {tg1} {tr} {tg2}"
        );
    }
}

fn grant(seq: u64) -> Grant {
    Grant {
        seq,
        ..Default::default()
    }
}

/// A bus as the observers have it (polled, not woken per message).
fn observer_bus(robot: &str, node: &str, cfg: &BusConfig) -> Bus {
    let cfg = BusConfig {
        poll: Some(bus::OBSERVER_POLL),
        ..cfg.clone()
    };
    Bus::iceoryx2_with(robot, node, cfg).unwrap()
}

/// A direct topic's woken reader in another process takes the lane, an
/// observer keeps its queue and gets every message; the reader killed with a
/// full lane does not block the publisher (it is found dead, not waited out),
/// and the next reader starts at the head.
#[test]
fn a_direct_lane_outlives_a_killed_reader_and_observers_get_everything() {
    let robot = unique_robot("dl");
    let cfg = BusConfig {
        send_timeout: Duration::from_secs(60),
        ..config()
    };
    let prefix = cfg.prefix.clone().unwrap();
    let bus = Bus::iceoryx2_with(&robot, "test-lane", cfg.clone()).unwrap();
    let observer_bus = observer_bus(&robot, "test-lane-observer", &cfg);
    let observer = observer_bus.subscriber(topics::CORE_GRANT).unwrap();
    assert!(!observer.is_direct(), "a poller reads a queue");
    let tx = bus.publisher(topics::CORE_GRANT).unwrap();
    let (mut child, _out) = spawn_child("lane-reader", &robot, &prefix);
    assert!(
        tx.wait_for_subscribers(2, LONG),
        "lane reader and observer count as subscribers"
    );
    let cap = cfg.buffer_for::<Grant>() as u64;
    let mut seen = Vec::new();
    // Fill the child's lane; the observer drains its queue as it goes.
    for seq in 0..cap {
        tx.send(&grant(seq)).unwrap();
        observer.drain_into(&mut seen).unwrap();
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let t = std::time::Instant::now();
    tx.send(&grant(cap)).unwrap();
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "waited out its send timeout for a dead reader"
    );
    let reader = bus.subscriber(topics::CORE_GRANT).unwrap();
    assert!(reader.is_direct(), "the dead reader's end is taken over");
    assert_eq!(
        reader.try_recv().unwrap(),
        None,
        "no history for the new reader"
    );
    tx.send(&grant(cap + 1)).unwrap();
    assert_eq!(
        reader.recv_timeout(LONG).unwrap().map(|g| g.seq),
        Some(cap + 1)
    );
    let t = std::time::Instant::now();
    while seen.len() < cap as usize + 2 && t.elapsed() < LONG {
        observer.drain_into(&mut seen).unwrap();
    }
    let seqs: Vec<u64> = seen.iter().map(|g| g.seq).collect();
    assert_eq!(
        seqs,
        (0..cap + 2).collect::<Vec<_>>(),
        "the observer got every grant in order"
    );
}

/// One publisher per direct topic: a second live one cannot reach the lane's
/// reader, so its send fails naming the first one's pid (the observers still
/// get it); once the first is gone the second takes the lane over. A writer
/// killed with messages left unread leaves nothing behind for the next one.
#[test]
fn a_direct_topic_has_one_live_publisher_and_a_dead_ones_leftovers_go() {
    let robot = unique_robot("dp");
    let cfg = config();
    let prefix = cfg.prefix.clone().unwrap();
    let bus = Bus::iceoryx2_with(&robot, "test-lane-pubs", cfg.clone()).unwrap();
    let observer_bus = observer_bus(&robot, "test-lane-pubs-observer", &cfg);
    let reader = bus.subscriber(topics::CORE_GRANT).unwrap();
    assert!(reader.is_direct());
    let observer = observer_bus.subscriber(topics::CORE_GRANT).unwrap();
    let first = bus.publisher(topics::CORE_GRANT).unwrap();
    let second = bus.publisher(topics::CORE_GRANT).unwrap();
    first.send(&grant(1)).unwrap();
    let e = second.send(&grant(2)).unwrap_err();
    assert!(matches!(e, BusError::Send { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("one publisher") && msg.contains(&std::process::id().to_string()),
        "{msg}"
    );
    assert_eq!(reader.try_recv().unwrap().map(|g| g.seq), Some(1));
    assert_eq!(reader.try_recv().unwrap(), None);
    // Looked at before `first` goes (a dropped publisher's samples are taken
    // back from subscribers that never looked: the crate docs).
    let mut seen = Vec::new();
    observer.drain_into(&mut seen).unwrap();
    drop(first);
    second.send(&grant(3)).unwrap();
    assert_eq!(reader.recv_timeout(LONG).unwrap().map(|g| g.seq), Some(3));
    observer.drain_into(&mut seen).unwrap();
    assert_eq!(
        seen.iter().map(|g| g.seq).collect::<Vec<_>>(),
        vec![1, 2, 3]
    );
    drop(second);
    // Another process writes 3 grants the reader does not take, then dies.
    let (mut child, _out) = spawn_child("lane-writer", &robot, &prefix);
    child.kill().unwrap();
    child.wait().unwrap();
    let next = bus.publisher(topics::CORE_GRANT).unwrap();
    next.send(&grant(99)).unwrap();
    assert_eq!(
        reader.recv_timeout(LONG).unwrap().map(|g| g.seq),
        Some(99),
        "the dead writer's 3 are gone"
    );
    assert_eq!(reader.try_recv().unwrap(), None);
}

/// An observer working through a backlog yields every 50 µs (a loop process
/// spinning on its CPU gets it back at once, not at the next scheduler tick); a
/// process of the loop, on a bus without polling, never does.
#[test]
fn an_observer_gives_way_while_it_works_through_a_backlog() {
    let prefix = format!("hnbusyield{}_", std::process::id());
    for (role, yields) in [("observer", true), ("worker", false)] {
        let robot = unique_robot(&role[..2]);
        let cfg = BusConfig {
            prefix: Some(prefix.clone()),
            ..BusConfig::default()
        };
        let bus = Bus::iceoryx2_with(&robot, "backlog", cfg).unwrap();
        let tx = bus.publisher(topics::CORE_SPIKES).unwrap();
        let (mut child, mut out) = spawn_child(role, &robot, &prefix);
        for t in 0..100u64 {
            tx.send(&SpikeBatch::new(t, Population::Ol)).unwrap();
        }
        let mut line = String::new();
        let n = loop {
            line.clear();
            assert!(out.read_line(&mut line).unwrap() > 0, "{role} exited early");
            if let Some(v) = line.trim_end().rsplit_once("YIELDS ") {
                break v.1.parse::<u64>().unwrap();
            }
        };
        assert!(child.wait().unwrap().success());
        // 100 × 20 µs of work: about 40 stretches of 50 µs.
        if yields {
            assert!(n >= 20, "the observer yielded {n} times");
        } else {
            assert_eq!(n, 0, "a loop process yielded");
        }
    }
    let _ = bus::remove_domain(&prefix);
}
