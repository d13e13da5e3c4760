//! robot-sim and robot-link service logic on the in-memory bus.
use bus::{Bus, MemHub};
use protocol::{topics, Heading, Reading, ReplyKind, ServiceState};
use robot::emu::{EmuConfig, Emulator, ReplyTo, UdpEmulator};
use robot::link::{LinkConfig, RobotLink};
use robot::service::{serve, Backend, Command, Core, LinkBackend, ServeOptions, SimBackend};
use robot::sim::{SimConfig, SimRobot};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use vocab::World;

const DEMO: &str = "grid = \"\"\"\n..S.\n....\n..#.\nG...\n\"\"\"\n";
const T: Duration = Duration::from_secs(5);

fn run_script<B: Backend + Send + 'static>(
    backend: B,
    service: &str,
) -> Vec<(u64, u8, [u8; 3], String)> {
    let hub = MemHub::new();
    let planner = Bus::in_memory("r1", &hub);
    let replies = planner.subscriber(topics::ROBOT_REPLY).unwrap();
    let poses = planner.subscriber(topics::ROBOT_POSE).unwrap();
    let status = planner.subscriber(topics::STATUS).unwrap();
    let cmds = planner.publisher(topics::ROBOT_CMD).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let svc_bus = Bus::in_memory("r1", &hub);
    let (s2, name) = (stop.clone(), service.to_string());
    let th = std::thread::spawn(move || {
        let mut core = Core::new(backend);
        let opts = ServeOptions {
            service: name,
            detail: "test".into(),
            heartbeat: Duration::from_millis(50),
        };
        serve(&svc_bus, &mut core, &opts, &s2).unwrap();
        core.executed
    });
    assert!(cmds.wait_for_subscribers(1, T));
    let st = status.recv_timeout(T).unwrap().expect("ready status");
    assert_eq!(st.state().unwrap(), ServiceState::Ready);
    assert_eq!(st.service.as_str(), service);
    let p0 = poses.recv_timeout(T).unwrap().expect("initial pose");
    assert_eq!(
        (p0.cell_x, p0.cell_y, p0.heading),
        (2, 0, Heading::Down.code())
    );
    let script = [
        Command::Scan.encode(1),
        Command::Move(Heading::Down).encode(2),
        Command::Move(Heading::Down).encode(2), // re-sent by a restarted planner
        Command::Scan.encode(3),
        Command::Move(Heading::Down).encode(4), // into the obstacle (sim refuses)
        Command::Scan.encode(3),                // duplicate again
    ];
    let mut out = Vec::new();
    for c in script {
        cmds.send(&c).unwrap();
        let r = replies.recv_timeout(T).unwrap().expect("reply");
        assert_eq!(r.seq, c.seq);
        out.push((r.seq, r.kind, r.readings, r.detail.as_str().into_owned()));
    }
    // One pose per executed move that changed it: (2,1).
    let p = loop {
        let p = poses.recv_timeout(T).unwrap().expect("pose after move");
        if p.seq != p0.seq {
            break p;
        }
        assert_eq!(
            (p.cell_x, p.cell_y),
            (p0.cell_x, p0.cell_y),
            "heartbeat repeats the pose"
        );
    };
    assert_eq!(p.seq, p0.seq + 1);
    assert_eq!((p.cell_x, p.cell_y), (2, 1));
    assert!((p.y + 0.3).abs() < 1e-9 && (p.x - 0.6).abs() < 1e-9);
    stop.store(true, Ordering::SeqCst);
    let executed = th.join().unwrap();
    assert_eq!(executed, 4);
    let done = loop {
        let s = status.recv_timeout(T).unwrap().expect("done status");
        if s.state().unwrap() != ServiceState::Ready {
            break s;
        }
    };
    assert_eq!(done.state().unwrap(), ServiceState::Done);
    out
}

#[test]
fn robot_sim_service_is_idempotent_by_seq() {
    let w = World::parse(DEMO, "demo", "demo").unwrap();
    let out = run_script(
        SimBackend::new(SimRobot::new(w, SimConfig::default())),
        "robot-sim",
    );
    let free = Reading::Free.code();
    assert_eq!(out[0].1, ReplyKind::Scan.code());
    assert_eq!(out[0].2, [free; 3]);
    assert_eq!(out[1].1, ReplyKind::MoveDone.code());
    assert_eq!(out[2], out[1]);
    assert_eq!(out[3].2, [free, Reading::Obstacle.code(), free]);
    assert_eq!(out[4].1, ReplyKind::Error.code());
    assert!(out[4].3.contains("blocked by an obstacle"), "{}", out[4].3);
    assert_eq!(out[5], out[3]);
}

#[test]
fn robot_link_service_against_the_emulator() {
    let w = World::parse(DEMO, "demo", "demo").unwrap();
    let emu = UdpEmulator::bind(
        "127.0.0.1:0".parse().unwrap(),
        ReplyTo::Sender,
        Emulator::new(w, EmuConfig::default()),
    )
    .unwrap()
    .spawn()
    .unwrap();
    let link = RobotLink::open(LinkConfig {
        robot: emu.addr,
        bind: "127.0.0.1:0".parse().unwrap(),
        move_time: Duration::from_millis(10),
        scan_timeout: Duration::from_millis(300),
        ..LinkConfig::default()
    })
    .unwrap();
    let out = run_script(LinkBackend::new(link, (2, 0), Heading::Down), "robot-link");
    let (free, obst) = (Reading::Free.code(), Reading::Obstacle.code());
    assert_eq!(out[0].2, [free; 3]);
    assert_eq!(out[2], out[1]);
    assert_eq!(out[3].2, [free, obst, free]);
    // The physical robot cannot refuse: it bumps into the obstacle and stays.
    assert_eq!(out[4].1, ReplyKind::MoveDone.code());
    assert_eq!(out[5], out[3]);
    let st = emu.stats();
    assert_eq!((st.moves, st.scans, st.bumps), (2, 2, 1));
}

/// robot-sim's service over the DEMO world on a thread, on `hub`.
fn serve_demo(hub: &MemHub) -> (Arc<AtomicBool>, std::thread::JoinHandle<()>) {
    let w = World::parse(DEMO, "demo", "demo").unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let svc_bus = Bus::in_memory("r1", hub);
    let s2 = stop.clone();
    let th = std::thread::spawn(move || {
        let mut core = Core::new(SimBackend::new(SimRobot::new(w, SimConfig::default())));
        let opts = ServeOptions {
            service: "robot-sim".into(),
            detail: "test".into(),
            heartbeat: Duration::from_millis(50),
        };
        serve(&svc_bus, &mut core, &opts, &s2).unwrap();
    });
    (stop, th)
}

/// `send` returns at once (the robot executes while the caller works); `finish`
/// gets the outcome, a refused move being an error there, and a reply to an
/// older command is no answer to a newer one.
#[test]
fn a_sent_move_is_confirmed_or_refused_when_finished() {
    use robot::client::{ClientError, NoWatch, RobotClient};
    let hub = MemHub::new();
    let planner = Bus::in_memory("r1", &hub);
    let (stop, th) = serve_demo(&hub);
    let mut c = RobotClient::new(&planner, 1).unwrap();
    c.timeout = T;
    assert!(c.wait_for_robot(T));
    // From (2,0) facing down: (2,1) is free, (2,2) an obstacle.
    let ok = c.send(Command::Move(Heading::Down)).unwrap();
    let refused = c.send(Command::Move(Heading::Down)).unwrap();
    // Both are out; the second's reply must not be taken for the first's.
    c.finish_step(&ok, &mut NoWatch).unwrap();
    match c.finish_step(&refused, &mut NoWatch) {
        Err(ClientError::Robot { seq, detail, .. }) => {
            assert_eq!(seq, refused.seq);
            assert!(detail.contains("blocked by an obstacle"), "{detail}");
        }
        other => panic!("expected the refused move, got {other:?}"),
    }
    // The robot stands where the confirmed move took it.
    assert_eq!(
        c.scan().unwrap(),
        [Reading::Free, Reading::Obstacle, Reading::Free]
    );
    assert_eq!((c.requests, c.resends), (3, 0));
    stop.store(true, Ordering::SeqCst);
    th.join().unwrap();
}

/// Two commands in flight (a move and the scan after it, as the planner sends
/// them): finished in either order, each gets its own reply; one that arrives
/// while the other is awaited is kept, not dropped.
#[test]
fn replies_to_commands_in_flight_are_kept_for_their_finish() {
    use robot::client::{NoWatch, RobotClient};
    let hub = MemHub::new();
    let planner = Bus::in_memory("r1", &hub);
    let (stop, th) = serve_demo(&hub);
    let mut c = RobotClient::new(&planner, 1).unwrap();
    // One attempt: a dropped reply would be a NoReply error, not a re-send.
    c.timeout = Duration::from_secs(2);
    c.attempts = 1;
    assert!(c.wait_for_robot(T));
    // From (2,0) facing down: the move goes to (2,1), the scan is taken there.
    let mv = c.send(Command::Move(Heading::Down)).unwrap();
    let scan = c.send(Command::Scan).unwrap();
    // The scan is awaited first: the move's reply comes before it.
    assert_eq!(
        c.finish_scan(&scan, &mut NoWatch).unwrap(),
        [Reading::Free, Reading::Obstacle, Reading::Free]
    );
    c.finish_step(&mv, &mut NoWatch).unwrap();
    // A forgotten command's reply is not kept.
    let gone = c.send(Command::Scan).unwrap();
    c.forget(&gone);
    assert_eq!(
        c.scan().unwrap(),
        [Reading::Free, Reading::Obstacle, Reading::Free]
    );
    assert_eq!((c.requests, c.resends), (4, 0));
    stop.store(true, Ordering::SeqCst);
    th.join().unwrap();
}
