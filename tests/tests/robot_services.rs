//! The robot processes as built binaries: robot-emu on real UDP sockets (the
//! Python host of tests/python/robot_protocol_conformance.py and the Rust link
//! client), robot-sim and robot-link on the iceoryx2 bus, their CLIs and their
//! clean exit on SIGTERM. Everything on 127.0.0.1 with ephemeral ports, a unique
//! iceoryx2 prefix per test, and every wait bounded.
use protocol::{topics, Heading, Reading, ReplyKind, RobotReply, ServiceState, Status};
use robot::link::{LinkConfig, RobotLink};
use robot::service::Command as Cmd;
use robot::wire::SensorByte::{Free, Obstacle};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::{bin, run_python, spawn_listening, unique, Proc};

const DEMO: &str =
    "name = \"robotDemo\"\nheading = \"down\"\ngrid = \"\"\"\n..S.\n....\n..#.\nG...\n\"\"\"\n";
const T: Duration = Duration::from_secs(10);

fn world_file(dir: &Path) -> PathBuf {
    let p = dir.join("robotDemo.toml");
    std::fs::write(&p, DEMO).unwrap();
    p
}

/// Start robot-emu on an ephemeral port; returns the process and its address.
fn start_emu(world: &Path, reply_to: &str, extra: &[&str]) -> (Proc, SocketAddr) {
    spawn_listening(
        Command::new(bin("robot-emu"))
            .args([
                "--world",
                world.to_str().unwrap(),
                "--listen",
                "127.0.0.1:0",
                "--reply-to",
                reply_to,
            ])
            .args(extra)
            .stderr(Stdio::null()),
    )
}

#[test]
fn python_host_conformance_against_robot_emu() {
    let dir = tempfile::tempdir().unwrap();
    let Some((out, stdout, stderr)) = run_python(
        "robot_protocol_conformance.py",
        [bin("robot-emu").as_os_str(), dir.path().as_os_str()],
    ) else {
        return;
    };
    println!("{stderr}");
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains(" passed, 0 failed"), "{stdout}");
}

#[test]
fn link_client_against_the_emulator_process_with_faults() {
    let dir = tempfile::tempdir().unwrap();
    let w = world_file(dir.path());
    // Scan 1 loses its front reading, scan 3 has a garbage left reading.
    let (mut emu, addr) = start_emu(
        &w,
        "sender",
        &[
            "--fault",
            "drop:1:1",
            "--fault",
            "garbage:3:2:0x2a",
            "--move-delay-ms",
            "30",
        ],
    );
    let mut link = RobotLink::open(LinkConfig {
        robot: addr,
        bind: "127.0.0.1:0".parse().unwrap(),
        move_time: Duration::from_millis(50),
        scan_timeout: Duration::from_millis(300),
        settle: Duration::from_millis(80),
        ..LinkConfig::default()
    })
    .unwrap();
    assert_eq!(link.scan().unwrap(), [Free, Free, Free]); // scans 1 (dropped) + 2
    link.send_move(Heading::Down, &mut || {}).unwrap();
    assert_eq!(link.scan().unwrap(), [Free, Obstacle, Free]); // scans 3 (garbage) + 4
    let h = link.health();
    assert_eq!(
        (h.timeouts, h.retries, h.bad_datagrams, h.failed_scans),
        (1, 2, 1, 0),
        "{h:?}"
    );
    assert_eq!(emu.terminate(T), Some(0));
}

#[test]
fn clis_explain_their_flags() {
    for (name, flags) in [
        (
            "robot-emu",
            &[
                "--world",
                "--listen",
                "--reply-to",
                "--move-delay-ms",
                "--quirks",
                "--fault",
            ][..],
        ),
        (
            "robot-link",
            &[
                "--robot",
                "--robot-addr",
                "--bind",
                "--world",
                "--start",
                "--heading",
                "--move-time-ms",
                "--scan-timeout-ms",
                "--scan-attempts",
            ][..],
        ),
        (
            "robot-sim",
            &["--robot", "--world", "--move-delay-ms", "--scan-delay-ms"][..],
        ),
    ] {
        let out = Command::new(bin(name)).arg("--help").output().unwrap();
        assert!(out.status.success(), "{name} --help failed");
        let text = String::from_utf8_lossy(&out.stdout);
        for f in flags {
            assert!(text.contains(f), "{name} --help lacks {f}:\n{text}");
        }
    }
    // Bad input is a clear error, not a panic.
    let out = Command::new(bin("robot-emu"))
        .args(["--world", "/nonexistent/w.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/w.toml") && !err.contains("panicked"),
        "{err}"
    );
    let out = Command::new(bin("robot-emu"))
        .args(["--world", "x", "--fault", "boom:1"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown kind `boom`"));
}

struct Planner {
    replies: bus::Subscriber<RobotReply>,
    poses: bus::Subscriber<protocol::Pose>,
    status: bus::Subscriber<Status>,
    cmds: bus::Publisher<protocol::RobotCmd>,
}

impl Planner {
    fn new(robot: &str, prefix: &str) -> Planner {
        let cfg = bus::BusConfig {
            prefix: Some(prefix.into()),
            ..Default::default()
        };
        let b = bus::Bus::iceoryx2_with(robot, "robot-test", cfg).unwrap();
        Planner {
            replies: b.subscriber(topics::ROBOT_REPLY).unwrap(),
            poses: b.subscriber(topics::ROBOT_POSE).unwrap(),
            status: b.subscriber(topics::STATUS).unwrap(),
            cmds: b.publisher(topics::ROBOT_CMD).unwrap(),
        }
    }
    fn wait_state(&self, want: ServiceState) -> Status {
        let end = Instant::now() + T;
        while Instant::now() < end {
            if let Some(s) = self
                .status
                .recv_timeout(Duration::from_millis(100))
                .unwrap()
            {
                if s.state().unwrap() == want {
                    return s;
                }
            }
        }
        panic!("no {want:?} status within {T:?}");
    }
    fn call(&self, seq: u64, c: Cmd) -> RobotReply {
        self.cmds.send(&c.encode(seq)).unwrap();
        let r = self
            .replies
            .recv_timeout(T)
            .unwrap()
            .expect("a reply within 10 s");
        assert_eq!(r.seq, seq);
        r
    }
}

fn script(p: &Planner, moves_refused: bool) {
    let free = Reading::Free;
    assert_eq!(p.call(1, Cmd::Scan).readings().unwrap(), [free; 3]);
    assert_eq!(
        p.call(2, Cmd::Move(Heading::Down)).kind().unwrap(),
        ReplyKind::MoveDone
    );
    // A restarted planner re-sends seq 2: same reply, no second move.
    assert_eq!(
        p.call(2, Cmd::Move(Heading::Down)).kind().unwrap(),
        ReplyKind::MoveDone
    );
    assert_eq!(
        p.call(3, Cmd::Scan).readings().unwrap(),
        [free, Reading::Obstacle, free]
    );
    let r = p.call(4, Cmd::Move(Heading::Left));
    assert_eq!(r.kind().unwrap(), ReplyKind::MoveDone);
    // (1,1) facing left: right = up (1,0) free, front (0,1) free, left = down (1,2) free.
    assert_eq!(p.call(5, Cmd::Scan).readings().unwrap(), [free; 3]);
    if moves_refused {
        let r = p.call(6, Cmd::Move(Heading::Up));
        assert_eq!(r.kind().unwrap(), ReplyKind::MoveDone);
        let r = p.call(7, Cmd::Move(Heading::Up));
        assert_eq!(r.kind().unwrap(), ReplyKind::Error);
        assert!(r.detail.as_str().contains("the wall"), "{:?}", r.detail);
    }
    let mut cells = Vec::new();
    let mut last_seq = 0;
    // Bounded: heartbeats keep poses coming while the service runs.
    let end = Instant::now() + Duration::from_millis(500);
    while let Some(pose) = p
        .poses
        .recv_timeout(end.saturating_duration_since(Instant::now()))
        .unwrap()
    {
        // Heartbeats repeat the pose with the same seq.
        assert!(pose.seq >= last_seq);
        if pose.seq > last_seq {
            cells.push((pose.cell_x, pose.cell_y));
            last_seq = pose.seq;
        }
    }
    let mut want = vec![(2, 0), (2, 1), (1, 1)];
    if moves_refused {
        want.push((1, 0));
    }
    assert_eq!(cells, want, "poses: start, then one per move");
}

#[test]
fn robot_sim_on_iceoryx2() {
    let dir = tempfile::tempdir().unwrap();
    let w = world_file(dir.path());
    let (robot, prefix) = (unique("rts"), unique("rtp"));
    let p = Planner::new(&robot, &prefix);
    let mut sim = Proc(
        Command::new(bin("robot-sim"))
            .args(["--robot", &robot, "--world", w.to_str().unwrap()])
            .env("HIPPONAV_BUS_PREFIX", &prefix)
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let ready = p.wait_state(ServiceState::Ready);
    assert_eq!(ready.service.as_str(), "robot-sim");
    assert!(p.cmds.wait_for_subscribers(1, T));
    script(&p, true);
    assert_eq!(sim.terminate(T), Some(0));
    let done = p.wait_state(ServiceState::Done);
    assert!(
        done.detail
            .as_str()
            .contains("7 commands executed, 1 duplicates"),
        "{:?}",
        done.detail
    );
}

#[test]
fn robot_link_on_iceoryx2_drives_robot_emu() {
    let dir = tempfile::tempdir().unwrap();
    let w = world_file(dir.path());
    let (robot, prefix) = (unique("rtl"), unique("rtq"));
    // robot-link binds first (ephemeral), the emulator replies to the sender.
    let (mut emu, addr) = start_emu(&w, "sender", &["--move-delay-ms", "20"]);
    let p = Planner::new(&robot, &prefix);
    let health = bus::Bus::iceoryx2_with(
        &robot,
        "robot-test-h",
        bus::BusConfig {
            prefix: Some(prefix.clone()),
            ..Default::default()
        },
    )
    .unwrap()
    .subscriber(topics::ROBOT_HEALTH)
    .unwrap();
    let mut link = Proc(
        Command::new(bin("robot-link"))
            .args([
                "--robot",
                &robot,
                "--world",
                w.to_str().unwrap(),
                "--robot-addr",
                &addr.to_string(),
            ])
            .args([
                "--bind",
                "127.0.0.1:0",
                "--move-time-ms",
                "40",
                "--scan-timeout-ms",
                "500",
                "--heartbeat-ms",
                "100",
            ])
            .env("HIPPONAV_BUS_PREFIX", &prefix)
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let ready = p.wait_state(ServiceState::Ready);
    assert_eq!(ready.service.as_str(), "robot-link");
    assert!(p.cmds.wait_for_subscribers(1, T));
    script(&p, false);
    let mut last = None;
    while let Some(h) = health.try_recv().unwrap() {
        last = Some(h);
    }
    let h = last.expect("health messages");
    assert_eq!(
        (h.requests, h.timeouts, h.retries, h.bad_datagrams),
        (5, 0, 0, 0),
        "{h:?}"
    );
    assert!(h.max_rtt_us > 0);
    assert_eq!(link.terminate(T), Some(0));
    p.wait_state(ServiceState::Done);
    assert_eq!(emu.terminate(T), Some(0));
}
