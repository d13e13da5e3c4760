//! docs/experiments.md#the-three-experiments robotDemo closed loop through the robot protocol: the navigation
//! controller (`nav`, physical-robot `Sensing::Scan` host rules, paper quirks) and
//! the spiking core (`brain`) in this process, the robot played by the robot-emu
//! binary on 127.0.0.1, reached over UDP by `robot::link::RobotLink`. The swept
//! map must equal reference/robotDemo/final_map.txt, and the simulated robot
//! (robot-sim's grid robot) must give the same map.
use nav::{Config, Controller, CoreIo, Heading, NavError, Reading, RobotIo, Sensing, Task, World};
use robot::link::{LinkConfig, RobotLink};
use robot::sim::{SimConfig, SimRobot};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;
use system_tests::{bin, free_udp_addr, spawn_listening, Proc};

/// The physical robot as the controller sees it: scans relative to the robot's own
/// body, moves as one byte each.
struct UdpRobot {
    link: RobotLink,
    scans: u32,
    moves: u32,
}

impl RobotIo for UdpRobot {
    fn scan(&mut self) -> Result<[Reading; 3], NavError> {
        self.scans += 1;
        let r = self
            .link
            .scan()
            .map_err(|e| NavError::Robot(e.to_string()))?;
        Ok(r.map(|b| match b {
            robot::wire::SensorByte::Free => Reading::Free,
            robot::wire::SensorByte::Obstacle => Reading::Obstacle,
        }))
    }
    fn step(&mut self, d: Heading) -> Result<(), NavError> {
        self.moves += 1;
        self.link
            .send_move(d, &mut || {})
            .map_err(|e| NavError::Robot(e.to_string()))
    }
}

fn demo_path() -> PathBuf {
    system_tests::repo_root().join("launch/worlds/robotDemo.toml")
}

fn reference_map() -> Vec<u8> {
    let p = system_tests::reference_file("robotDemo", "final_map.txt");
    let rows: Vec<Vec<u8>> = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    rows.concat()
}

/// Run the controller with the real spiking core; the summary or the robot error,
/// and the swept map either way (what the memory holds when the run ended).
fn try_navigate(
    world: &World,
    robot: &mut dyn RobotIo,
) -> (Result<nav::Summary, NavError>, Vec<u8>) {
    let mut brain =
        experiment::core::BrainCore::new(world.width, world.height, brain::Decoder::GateLevel)
            .unwrap();
    let cfg = Config {
        sensing: Sensing::Scan,
        ..Config::default()
    };
    let mut ctl = Controller::new(Task::from_world(world), cfg);
    let s = ctl.run(
        &mut brain as &mut dyn CoreIo,
        robot,
        &mut nav::controller::NoObserver,
    );
    let (map, _) = experiment::core::sweep(
        world.width,
        world.height,
        brain::Decoder::GateLevel,
        &brain.ca3_weights(),
    )
    .unwrap();
    (s, map)
}

fn navigate(world: &World, robot: &mut dyn RobotIo) -> (bool, Vec<u8>, Vec<u32>) {
    let (s, map) = try_navigate(world, robot);
    let s = s.unwrap();
    (s.goal_reached, map, s.path)
}

/// No cell of a (possibly partial) map contradicts the world: obstacles only where
/// the world has one, path/free states only on free cells.
fn assert_map_truthful(world: &World, map: &[u8]) {
    for (i, &k) in map.iter().enumerate() {
        let c = ((i as u32) % world.width, (i as u32) / world.width);
        let obstacle = world.is_obstacle(c);
        match k {
            0 => {}
            6 => assert!(
                obstacle,
                "position {} mapped as obstacle but is free; map {map:?}",
                i + 1
            ),
            _ => assert!(
                !obstacle,
                "position {} mapped as state {k} but is an obstacle; map {map:?}",
                i + 1
            ),
        }
    }
}

/// robot-emu on 127.0.0.1 sending readings to `host`; returns the process and its address.
fn start_emu(host: SocketAddr, extra: &[&str]) -> (Proc, SocketAddr) {
    spawn_listening(
        Command::new(bin("robot-emu"))
            .args([
                "--world",
                demo_path().to_str().unwrap(),
                "--listen",
                "127.0.0.1:0",
            ])
            .args(["--reply-to", &host.to_string(), "--move-delay-ms", "10"])
            .args(extra)
            .stderr(Stdio::null()),
    )
}

/// The demo through robot-emu (with `emu_args`) and the link client in-process.
fn demo_over_udp(
    emu_args: &[&str],
) -> (
    Result<nav::Summary, NavError>,
    Vec<u8>,
    robot::link::Health,
    UdpRobot,
) {
    let world = World::load(&demo_path()).unwrap();
    let host = free_udp_addr();
    let (emu, addr) = start_emu(host, emu_args);
    let link = RobotLink::open(LinkConfig {
        robot: addr,
        bind: host,
        move_time: Duration::from_millis(30),
        scan_timeout: Duration::from_millis(300),
        settle: Duration::from_millis(80),
        ..LinkConfig::default()
    })
    .unwrap();
    let mut udp = UdpRobot {
        link,
        scans: 0,
        moves: 0,
    };
    let (s, map) = try_navigate(&world, &mut udp);
    drop(emu);
    let h = udp.link.health().clone();
    (s, map, h, udp)
}

#[test]
fn robot_demo_over_udp_reproduces_the_reference_map() {
    let world = World::load(&demo_path()).unwrap();
    let gw = world.clone();

    let (s, map, h, udp) = demo_over_udp(&[]);
    let s = s.unwrap();
    eprintln!(
        "robotDemo over UDP: path {:?}, {} scans, {} moves, health {h:?}",
        s.path, udp.scans, udp.moves
    );
    assert!(s.goal_reached, "goal not reached; path {:?}", s.path);
    assert_eq!(
        map,
        reference_map(),
        "swept map differs from reference/robotDemo/final_map.txt"
    );
    assert_eq!((h.timeouts, h.retries, h.bad_datagrams), (0, 0, 0));

    // The simulated grid robot (robot-sim) gives the same map and path.
    let mut sim = experiment::SimRobotIo(SimRobot::new(gw, SimConfig::default()));
    let (reached2, map2, path2) = navigate(&world, &mut sim);
    assert!(reached2);
    assert_eq!(map2, map);
    assert_eq!(path2, s.path);
}

#[test]
fn robot_demo_with_firmware_quirks_is_unchanged() {
    // docs/protocols.md#robot-udp-protocol: the demo run exercises none of the firmware's turn quirks.
    let (s, map, _, _) = demo_over_udp(&["--quirks"]);
    assert!(s.unwrap().goal_reached);
    assert_eq!(map, reference_map());
}

#[test]
fn robot_demo_survives_lost_garbage_and_late_replies() {
    let (s, map, h, _) = demo_over_udp(&[
        "--fault",
        "drop:2:0",
        "--fault",
        "garbage:4:1",
        "--fault",
        "late:6:350",
        "--fault",
        "drop:8:2",
    ]);
    let s = s.unwrap();
    eprintln!("robotDemo with faults: health {h:?}");
    assert!(s.goal_reached);
    assert_eq!(map, reference_map());
    assert!(
        h.retries >= 4 && h.bad_datagrams == 1 && h.failed_scans == 0,
        "{h:?}"
    );
}

#[test]
fn robot_demo_restart_mid_run_is_a_clear_error_and_no_wrong_cell() {
    let world = World::load(&demo_path()).unwrap();
    // The firmware reboots on command 6 and ignores the next 5 (booting).
    let (s, map, h, _) = demo_over_udp(&["--fault", "restart:6:5"]);
    let e = s
        .expect_err("the run must stop on the lost robot")
        .to_string();
    assert!(e.contains("scan failed after 3 attempt(s)"), "{e}");
    assert_eq!(h.failed_scans, 1);
    assert_map_truthful(&world, &map);
    // A restart during the first scan with a quick boot: the retry succeeds and the
    // run completes (the robot faces down, which is what the firmware believes after boot).
    let (s, map, h, _) = demo_over_udp(&["--fault", "restart:1:0"]);
    assert!(s.unwrap().goal_reached);
    assert_eq!(map, reference_map());
    assert_eq!((h.retries, h.failed_scans), (1, 0));
}

/// The planner side over the bus: robot/cmd → robot-link (binary, iceoryx2) → UDP →
/// robot-emu (binary).
struct BusRobot(robot::client::RobotClient);

impl RobotIo for BusRobot {
    fn scan(&mut self) -> Result<[Reading; 3], NavError> {
        let r = self.0.scan().map_err(|e| NavError::Robot(e.to_string()))?;
        r.iter()
            .map(|x| match x {
                protocol::Reading::Free => Ok(Reading::Free),
                protocol::Reading::Obstacle => Ok(Reading::Obstacle),
                protocol::Reading::Wall => Ok(Reading::Wall),
                protocol::Reading::Missing => Err(NavError::Robot("reading missing".into())),
            })
            .collect::<Result<Vec<_>, _>>()
            .map(|v| [v[0], v[1], v[2]])
    }
    fn step(&mut self, d: Heading) -> Result<(), NavError> {
        self.0.step(d).map_err(|e| NavError::Robot(e.to_string()))
    }
}

fn bus_demo(emu_args: &[&str]) -> (Result<nav::Summary, NavError>, Vec<u8>) {
    let world = World::load(&demo_path()).unwrap();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    let (robot_id, prefix) = (
        format!("demo{nanos}"),
        format!("rtd{}x{nanos}", std::process::id()),
    );
    let host = free_udp_addr();
    let (_emu, addr) = start_emu(host, emu_args);
    let cfg = bus::BusConfig {
        prefix: Some(prefix.clone()),
        ..Default::default()
    };
    let b = bus::Bus::iceoryx2_with(&robot_id, "demo-planner", cfg).unwrap();
    let mut client = robot::client::RobotClient::new(&b, 1).unwrap();
    client.timeout = Duration::from_secs(5);
    let _link = Proc(
        Command::new(bin("robot-link"))
            .args([
                "--robot",
                &robot_id,
                "--world",
                demo_path().to_str().unwrap(),
                "--robot-addr",
                &addr.to_string(),
            ])
            .args([
                "--bind",
                &host.to_string(),
                "--move-time-ms",
                "30",
                "--scan-timeout-ms",
                "300",
                "--settle-ms",
                "80",
            ])
            .env("HIPPONAV_BUS_PREFIX", &prefix)
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    assert!(
        client.wait_for_robot(Duration::from_secs(10)),
        "robot-link did not subscribe to robot/cmd"
    );
    let mut r = BusRobot(client);
    try_navigate(&world, &mut r)
}

#[test]
fn robot_demo_via_robot_link_on_the_bus() {
    let (s, map) = bus_demo(&[]);
    let s = s.unwrap();
    assert!(s.goal_reached);
    assert_eq!(map, reference_map());
    // A restart mid-run: robot-link answers with an error (and stays faulted), the
    // planner stops, and the map holds nothing false.
    let (s, map) = bus_demo(&["--fault", "restart:6:5"]);
    let e = s.expect_err("must fail").to_string();
    assert!(e.contains("scan failed"), "{e}");
    assert_map_truthful(&World::load(&demo_path()).unwrap(), &map);
}
