//! The link client against the firmware emulator on 127.0.0.1 ephemeral ports,
//! with injected faults. Every wait is bounded by the link's own timeouts.
use protocol::{Heading, Reading, ReplyKind};
use robot::emu::{EmuConfig, EmuHandle, Emulator, ReplyTo, UdpEmulator};
use robot::journal::Journal;
use robot::link::{LinkConfig, LinkError, RobotLink};
use robot::service::{Backend, Command, Core, LinkBackend};
use robot::wire::SensorByte::{self, Free, Obstacle};
use std::net::UdpSocket;
use std::time::Duration;
use vocab::World;

const DEMO: &str =
    "name = \"robotDemo\"\nheading = \"down\"\ngrid = \"\"\"\n..S.\n....\n..#.\nG...\n\"\"\"\n";

fn world() -> World {
    World::parse(DEMO, "demo", "demo").unwrap()
}

fn emu(faults: &[&str]) -> EmuHandle {
    let cfg = EmuConfig {
        move_delay: Duration::from_millis(5),
        quirks: false,
        faults: faults.iter().map(|f| f.parse().unwrap()).collect(),
    };
    UdpEmulator::bind(
        "127.0.0.1:0".parse().unwrap(),
        ReplyTo::Sender,
        Emulator::new(world(), cfg),
    )
    .unwrap()
    .spawn()
    .unwrap()
}

fn link(e: &EmuHandle) -> RobotLink {
    RobotLink::open(LinkConfig {
        robot: e.addr,
        bind: "127.0.0.1:0".parse().unwrap(),
        move_time: Duration::from_millis(20),
        scan_timeout: Duration::from_millis(150),
        scan_attempts: 3,
        settle: Duration::from_millis(60),
        check_source: true,
    })
    .unwrap()
}

#[test]
fn scans_and_moves_match_the_world() {
    let e = emu(&[]);
    let mut l = link(&e);
    // (2,0) facing down: right (1,0), front (2,1), left (3,0) all free.
    assert_eq!(l.scan().unwrap(), [Free, Free, Free]);
    l.send_move(Heading::Down, &mut || {}).unwrap();
    assert_eq!(l.scan().unwrap(), [Free, Obstacle, Free]);
    l.send_move(Heading::Left, &mut || {}).unwrap();
    // (1,1) facing left: right = up (1,0) free, front (0,1) free, left = down (1,2) free.
    assert_eq!(l.scan().unwrap(), [Free, Free, Free]);
    l.send_move(Heading::Left, &mut || {}).unwrap();
    // (0,1) facing left: right (0,0) free, front = wall → obstacle, left (0,2) free.
    assert_eq!(l.scan().unwrap(), [Free, Obstacle, Free]);
    assert_eq!(e.pose(), ((0, 1), Heading::Left));
    let h = l.health().clone();
    assert_eq!(
        (
            h.requests,
            h.scans,
            h.moves,
            h.timeouts,
            h.retries,
            h.bad_datagrams
        ),
        (7, 4, 3, 0, 0, 0)
    );
    assert!(h.max_rtt >= h.last_rtt && h.last_rtt > Duration::ZERO);
    assert_eq!(e.stats().commands, 7);
}

#[test]
fn fixed_reply_address_like_the_firmware() {
    // The firmware sends readings to a fixed host address, not to the sender.
    let l0 = RobotLink::open(LinkConfig {
        robot: "127.0.0.1:9".parse().unwrap(),
        bind: "127.0.0.1:0".parse().unwrap(),
        ..LinkConfig::default()
    })
    .unwrap();
    let host = l0.local_addr().unwrap();
    let e = UdpEmulator::bind(
        "127.0.0.1:0".parse().unwrap(),
        ReplyTo::Fixed(host),
        Emulator::new(world(), EmuConfig::default()),
    )
    .unwrap()
    .spawn()
    .unwrap();
    drop(l0);
    let mut l = RobotLink::open(LinkConfig {
        robot: e.addr,
        bind: host,
        scan_timeout: Duration::from_millis(300),
        ..LinkConfig::default()
    })
    .unwrap();
    assert_eq!(l.scan().unwrap(), [Free, Free, Free]);
}

#[test]
fn dropped_reply_is_retried() {
    for reply in 0..3 {
        let e = emu(&[&format!("drop:1:{reply}")]);
        let mut l = link(&e);
        assert_eq!(l.scan().unwrap(), [Free, Free, Free]);
        let h = l.health();
        assert_eq!(
            (h.timeouts, h.retries, h.failed_scans),
            (1, 1, 0),
            "reply {reply}"
        );
        assert_eq!(e.stats().scans, 2);
    }
}

#[test]
fn garbage_byte_invalidates_the_attempt() {
    for f in ["garbage:1:0", "garbage:1:1:0x00", "garbage:1:2:5,6"] {
        let e = emu(&[f]);
        let mut l = link(&e);
        // Scan 1 is bad; the retry (scan 2) succeeds with the true readings.
        match l.scan() {
            Ok(r) => assert_eq!(r, [Free, Free, Free], "{f}"),
            Err(err) => panic!("{f}: {err}"),
        }
        assert_eq!(l.health().bad_datagrams, 1, "{f}");
        assert_eq!(l.health().retries, 1, "{f}");
    }
}

#[test]
fn silent_robot_is_a_clear_error() {
    let e = emu(&["silent:1:1000"]);
    let mut l = link(&e);
    let err = l.scan().unwrap_err();
    assert!(
        matches!(err, LinkError::ScanFailed { attempts: 3, .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("scan failed after 3 attempt(s)")
            && msg.contains("0 of 3 readings within 150 ms"),
        "{msg}"
    );
    assert_eq!(
        (
            l.health().timeouts,
            l.health().retries,
            l.health().failed_scans
        ),
        (3, 2, 1)
    );
}

#[test]
fn late_replies_are_discarded_not_mixed() {
    // Scan 1's replies come 180 ms late (after the 150 ms timeout, inside the quiet time).
    let e = emu(&["late:1:180"]);
    let mut l = link(&e);
    l.send_move(Heading::Down, &mut || {}).unwrap(); // so the true readings differ from "all free"
    assert_eq!(l.scan().unwrap(), [Free, Obstacle, Free]);
    assert!(l.health().stale >= 1, "{:?}", l.health());
    // Much later than the quiet time: the retry sees old and new replies interleaved
    // and discards the attempt; it must never return a wrong order.
    let e = emu(&["late:1:400"]);
    let mut l = link(&e);
    l.send_move(Heading::Down, &mut || {}).unwrap();
    if let Ok(r) = l.scan() {
        assert_eq!(r, [Free, Obstacle, Free]);
    }
    assert_eq!(l.scan().unwrap(), [Free, Obstacle, Free]);
}

#[test]
fn foreign_datagrams_are_ignored() {
    let e = emu(&[]);
    let mut l = link(&e);
    let me = l.local_addr().unwrap();
    // A datagram from another address (port differs, IP same): accepted by IP check,
    // so use the link's IP check with a different robot IP to see the rejection.
    let stranger = UdpSocket::bind("127.0.0.2:0")
        .or_else(|_| UdpSocket::bind("127.0.0.1:0"))
        .unwrap();
    if stranger.local_addr().unwrap().ip() != e.addr.ip() {
        stranger
            .send_to(&[SensorByte::Obstacle.byte()], me)
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(l.scan().unwrap(), [Free, Free, Free]);
        assert_eq!(l.health().bad_datagrams, 1);
    }
}

#[test]
fn restart_mid_run_faults_the_link_until_reset() {
    // Commands: 1 scan, 2 move down, 3 move right (lost: restart), 4..6 booting.
    let e = emu(&["restart:3:3"]);
    let mut core = Core::new(LinkBackend::new(link(&e), (2, 0), Heading::Down));
    let mut seq = 0;
    let mut send = |core: &mut Core<LinkBackend>, c: Command| {
        seq += 1;
        core.handle(&c.encode(seq))
    };
    let r = send(&mut core, Command::Scan);
    assert_eq!(r.reply.readings().unwrap(), [Reading::Free; 3]);
    assert_eq!(
        send(&mut core, Command::Move(Heading::Down))
            .reply
            .kind()
            .unwrap(),
        ReplyKind::MoveDone
    );
    // The robot reboots on this move: it is lost, but the link cannot know yet.
    assert_eq!(
        send(&mut core, Command::Move(Heading::Right))
            .reply
            .kind()
            .unwrap(),
        ReplyKind::MoveDone
    );
    // The scan meets the booting robot: all attempts fail → an error, no readings.
    let r = send(&mut core, Command::Scan);
    assert_eq!(r.reply.kind().unwrap(), ReplyKind::Error);
    assert_eq!(r.reply.readings().unwrap(), [Reading::Missing; 3]);
    assert!(
        r.reply.detail.as_str().contains("scan failed"),
        "{:?}",
        r.reply.detail
    );
    // Now the pose is untrusted: even a scan that would succeed is refused.
    let r = send(&mut core, Command::Scan);
    assert_eq!(r.reply.kind().unwrap(), ReplyKind::Error);
    assert!(
        r.reply.detail.as_str().contains("send Reset"),
        "{:?}",
        r.reply.detail
    );
    assert_eq!(e.stats().restarts, 1);
    // The operator says where the robot is; the link resumes with true readings.
    let r = send(
        &mut core,
        Command::Reset {
            cell: (2, 1),
            heading: Heading::Down,
            scans: 0,
        },
    );
    assert_eq!(r.reply.kind().unwrap(), ReplyKind::MoveDone);
    let r = send(&mut core, Command::Scan);
    assert_eq!(
        r.reply.readings().unwrap(),
        [Reading::Free, Reading::Obstacle, Reading::Free]
    );
    assert_eq!(e.pose(), ((2, 1), Heading::Down));
}

#[test]
fn duplicate_seq_never_moves_twice() {
    let e = emu(&[]);
    let mut core = Core::new(LinkBackend::new(link(&e), (2, 0), Heading::Down));
    let mv = Command::Move(Heading::Down).encode(7);
    let first = core.handle(&mv);
    assert!(first.executed);
    assert_eq!(first.pose.map(|p| (p.cell_x, p.cell_y)), Some((2, 1)));
    // The planner restarted and re-sent seq 7.
    let again = core.handle(&mv);
    assert!(!again.executed);
    assert_eq!(again.reply, first.reply);
    assert_eq!(again.pose, None);
    assert_eq!(e.stats().moves, 1);
    assert_eq!(e.pose(), ((2, 1), Heading::Down));
    // The same seq for a different command is refused, not executed.
    let other = core.handle(&Command::Move(Heading::Left).encode(7));
    assert_eq!(other.reply.kind().unwrap(), ReplyKind::Error);
    assert_eq!(e.stats().moves, 1);
    let scan = core.handle(&Command::Scan.encode(8));
    assert_eq!(
        scan.reply.readings().unwrap(),
        [Reading::Free, Reading::Obstacle, Reading::Free]
    );
    assert_eq!(core.handle(&Command::Scan.encode(8)).reply, scan.reply);
    assert_eq!(e.stats().scans, 1);
}

fn journal_path(name: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("link-emu-{}-{name}.journal", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

/// robot-link killed during a move, after the byte went out: the next life's
/// journal has the move marked on the wire. It answers the planner's resend of
/// that seq as done once the move time since the mark has passed, without a
/// second byte; its pose is where the move led; and what the old life answered
/// is answered again from the journal.
#[test]
fn a_restarted_link_finishes_the_move_its_journal_has_on_the_wire() {
    let e = emu(&[]);
    let path = journal_path("onwire");
    let slow = |e: &EmuHandle| {
        RobotLink::open(LinkConfig {
            move_time: Duration::from_millis(400),
            ..link(e).config().clone()
        })
        .unwrap()
    };
    let j = Journal::create(&path, (2, 0), Heading::Down).unwrap();
    let mut core = Core::new(LinkBackend::new(link(&e), (2, 0), Heading::Down)).with_journal(j);
    let scan = Command::Scan.encode(1);
    let first = core.handle(&scan);
    assert!(
        core.handle(&Command::Move(Heading::Down).encode(2))
            .executed
    );
    drop(core);
    // The third command, a move left, as the dying process left it: journaled,
    // its byte on the wire (sent here by hand), no reply.
    let left = Command::Move(Heading::Left).encode(3);
    let (mut j, _) = Journal::open(&path, (2, 0), Heading::Down).unwrap();
    j.command(&left).unwrap();
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .send_to(&[2], e.addr)
        .unwrap();
    j.on_wire(3).unwrap();
    drop(j);
    std::thread::sleep(Duration::from_millis(100));
    let (j, resumed) = Journal::open(&path, (2, 0), Heading::Down).unwrap();
    let mut core = Core::resume(
        LinkBackend::restarted(slow(&e), (2, 0), Heading::Down),
        j,
        resumed,
    );
    // Known without a Reset: the journal's moves, the one under way included.
    assert_eq!(core.backend().pose(), ((1, 1), Heading::Left));
    assert!(core.known_pose_msg().is_some());
    let t = std::time::Instant::now();
    let h = core.handle(&left);
    let waited = t.elapsed();
    assert_eq!(h.reply.kind().unwrap(), ReplyKind::MoveDone);
    assert!(
        waited >= Duration::from_millis(200) && waited < Duration::from_millis(400),
        "waited out the rest of a 400 ms move 100 ms in: {waited:?}"
    );
    assert_eq!(
        e.stats().moves,
        1 + 1,
        "one move by the old life, one by hand: none by the new life"
    );
    // The old life's scan, sent again: its reply, from the journal.
    let again = core.handle(&scan);
    assert!(!again.executed);
    assert_eq!(again.reply, first.reply);
    assert_eq!(e.stats().scans, 1);
    // (1,1) facing left: right = up (1,0) free, front (0,1) free, left = down (1,2) free.
    let r = core.handle(&Command::Scan.encode(4));
    assert_eq!(r.reply.readings().unwrap(), [Reading::Free; 3]);
    drop(core);
    // Every record is back in a third life, the finished move included.
    let (_, resumed) = Journal::open(&path, (2, 0), Heading::Down).unwrap();
    assert_eq!((resumed.done.len(), resumed.open), (4, None));
    let _ = std::fs::remove_file(&path);
}

/// A move journaled without its mark: the link died around the send, and
/// nobody knows whether the robot got the byte. The next life says so for that
/// seq and refuses everything but a Reset.
#[test]
fn a_move_journaled_but_not_marked_on_the_wire_leaves_the_pose_unknown() {
    let e = emu(&[]);
    let path = journal_path("unsure");
    let mut j = Journal::create(&path, (2, 0), Heading::Down).unwrap();
    let mv = Command::Move(Heading::Down).encode(5);
    j.command(&mv).unwrap();
    drop(j);
    let (j, resumed) = Journal::open(&path, (2, 0), Heading::Down).unwrap();
    let mut core = Core::resume(
        LinkBackend::restarted(link(&e), (2, 0), Heading::Down),
        j,
        resumed,
    );
    assert!(core.known_pose_msg().is_none());
    let r = core.handle(&mv);
    assert_eq!(r.reply.kind().unwrap(), ReplyKind::Error);
    assert!(
        r.reply
            .detail
            .as_str()
            .contains("may or may not have got it"),
        "{:?}",
        r.reply.detail
    );
    let r = core.handle(&Command::Scan.encode(6));
    assert_eq!(r.reply.kind().unwrap(), ReplyKind::Error);
    assert_eq!(e.stats().commands, 0);
    let _ = std::fs::remove_file(&path);
}

/// Restarted without a journal: every command but a Reset is refused, and the
/// refusal is not kept, so the same seq runs once the Reset came.
#[test]
fn a_link_restarted_without_a_journal_refuses_until_a_reset_and_keeps_no_refusal() {
    let e = emu(&[]);
    let mut core = Core::new(LinkBackend::restarted(link(&e), (0, 0), Heading::Down));
    let scan = Command::Scan.encode(9);
    let r = core.handle(&scan);
    assert!(!r.executed);
    assert!(
        r.reply
            .detail
            .as_str()
            .starts_with(robot::service::LINK_AWAITING_RESET),
        "{:?}",
        r.reply.detail
    );
    let reset = Command::Reset {
        cell: (2, 0),
        heading: Heading::Down,
        scans: 0,
    };
    assert!(core.handle(&reset.encode(10)).executed);
    let r = core.handle(&scan);
    assert!(r.executed);
    assert_eq!(r.reply.readings().unwrap(), [Reading::Free; 3]);
}
