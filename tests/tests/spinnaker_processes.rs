//! The two binaries as real processes: `spinnaker-link` (iceoryx2 bus, granted
//! clock) and `spinnaker-link board-emu` (echo network, granted pacing) on
//! loopback UDP; this test plays the planner on the bus.
use protocol::{topics, Grant, Population, SpikeBatch};
use std::process::{Command, Stdio};
use std::time::Duration;
use system_tests::{bin, free_udp_addr, loopback_ip, unique, Proc};

#[test]
fn link_and_board_emu_processes_over_iceoryx2() {
    let exe = bin("spinnaker-link");
    assert!(
        exe.exists(),
        "{} missing: run `cargo build -p hipponav-spinnaker-link` first",
        exe.display()
    );
    let (robot, prefix) = (format!("sl{}", std::process::id()), unique("slp"));
    let ip = loopback_ip(21);
    let notify = free_udp_addr();
    let cfg = bus::BusConfig {
        prefix: Some(prefix.clone()),
        ..Default::default()
    };
    let planner = bus::Bus::iceoryx2_with(&robot, "spinnaker-test", cfg).unwrap();
    let spikes = planner.subscriber(topics::CORE_SPIKES).unwrap();
    let reached = planner.subscriber(topics::CORE_REACHED).unwrap();
    let inject = planner.publisher(topics::CORE_INJECT).unwrap();
    let grant = planner.publisher(topics::CORE_GRANT).unwrap();

    let mut link = Proc(
        Command::new(&exe)
            .args([
                "--robot",
                &robot,
                "--notify",
                &notify.to_string(),
                "--clock",
                "granted",
                "--once",
            ])
            .env("HIPPONAV_BUS_PREFIX", &prefix)
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    assert!(
        inject.wait_for_subscribers(1, Duration::from_secs(20)),
        "link did not subscribe to core/inject"
    );
    assert!(
        grant.wait_for_subscribers(1, Duration::from_secs(20)),
        "link did not subscribe to core/grant"
    );
    let dir = tempfile::tempdir().unwrap();
    let mut board = Proc(
        Command::new(&exe)
            .args([
                "board-emu",
                "--network",
                "echo",
                "--pacing",
                "granted",
                "--runtime-ms",
                "100",
            ])
            .args(["--board-ip", &ip, "--notify", &notify.to_string()])
            .arg("--db")
            .arg(dir.path().join("input_output_database.sqlite3"))
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut b = SpikeBatch::new(5, Population::Il);
    b.neurons.extend_from_slice(&[1, 2]).unwrap();
    inject.send(&b).unwrap();
    grant
        .send(&Grant {
            seq: 1,
            until: 20,
            ..Default::default()
        })
        .unwrap();
    let r = reached
        .recv_timeout(Duration::from_secs(30))
        .unwrap()
        .expect("reached");
    assert_eq!((r.seq, r.tick), (1, 20));
    let mut got = Vec::new();
    while let Ok(Some(s)) = spikes.try_recv() {
        got.push((s.tick, s.population, s.neurons.as_slice().to_vec()));
    }
    assert_eq!(got, vec![(5, 0, vec![1, 2]), (8, 1, vec![1, 2])]);
    grant
        .send(&Grant {
            seq: 2,
            until: 99,
            ..Default::default()
        })
        .unwrap();
    let r = reached
        .recv_timeout(Duration::from_secs(30))
        .unwrap()
        .expect("reached 2");
    assert_eq!(r.tick, 99);
    assert_eq!(
        board.wait(Duration::from_secs(30)),
        Some(0),
        "board-emu exit"
    );
    assert_eq!(
        link.wait(Duration::from_secs(30)),
        Some(0),
        "spinnaker-link exit after pause/stop (--once)"
    );
}
