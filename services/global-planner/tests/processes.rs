//! End to end with real processes over iceoryx2: spiking-core, map-store, robot-sim
//! and global-planner binaries from the workspace target dir. The final map must equal
//! the reference, and both result files must be byte-identical to the in-process run.
//!
//! Needs the four binaries built (`cargo build -p hipponav-spiking-core -p hipponav-map-store -p hipponav-robot-sim
//! -p hipponav-global-planner`); a missing one fails the test with that build line.
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn bin_dir() -> PathBuf {
    // target/<profile>/deps/<test-exe> → target/<profile>
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Proc {
    name: &'static str,
    child: Child,
}

impl Drop for Proc {
    fn drop(&mut self) {
        // Only our own children, by handle.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn spawn(name: &'static str, args: &[&str], prefix: &str, dir: &Path) -> Proc {
    let child = Command::new(bin_dir().join(name))
        .args(args)
        .current_dir(dir)
        .env("HIPPONAV_BUS_PREFIX", prefix)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::from(
            std::fs::File::create(dir.join(format!("{name}.err"))).unwrap(),
        ))
        .spawn()
        .unwrap_or_else(|e| panic!("spawning {name}: {e}"));
    Proc { name, child }
}

/// The run's status topic, watched from before the first spawn (the bus keeps no
/// history).
struct Watch {
    _bus: bus::Bus,
    sub: bus::Subscriber<protocol::Status>,
}

fn watch(robot: &str, prefix: &str) -> Watch {
    let cfg = bus::BusConfig {
        prefix: Some(prefix.to_string()),
        ..bus::BusConfig::default()
    };
    let bus = bus::Bus::iceoryx2_with(robot, "test-watch", cfg).unwrap();
    let sub = bus.subscriber(protocol::topics::STATUS).unwrap();
    Watch { _bus: bus, sub }
}

/// Wait for the process's Status `ready` (services announce it once their topics
/// are open, as `hipponav launch` waits for it); returns its stdout.
fn ready(p: &mut Proc, w: &Watch) -> BufReader<std::process::ChildStdout> {
    let t0 = Instant::now();
    let pid = p.child.id();
    loop {
        while let Some(s) = w.sub.try_recv().unwrap() {
            if s.pid == pid && matches!(s.state(), Ok(protocol::ServiceState::Ready)) {
                return BufReader::new(p.child.stdout.take().unwrap());
            }
        }
        if let Some(st) = p.child.try_wait().unwrap() {
            panic!("{} exited before its Status ready: {st}", p.name);
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{}: no Status ready in 60 s",
            p.name
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The planner's stdout (its summary JSON at the end).
fn stdout_of(p: &mut Proc) -> BufReader<std::process::ChildStdout> {
    BufReader::new(p.child.stdout.take().unwrap())
}

fn wait_exit(p: &mut Proc, timeout: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = p.child.try_wait().unwrap() {
            return s;
        }
        assert!(
            t0.elapsed() < timeout,
            "{} did not exit within {timeout:?}",
            p.name
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn four_processes_over_iceoryx2_match_the_reference() {
    for b in ["spiking-core", "map-store", "robot-sim", "global-planner"] {
        if !bin_dir().join(b).exists() {
            // A test that passes without its processes would check nothing.
            panic!(
                "{} not built: run `cargo build -p hipponav-spiking-core -p hipponav-map-store -p hipponav-robot-sim -p hipponav-global-planner` first",
                bin_dir().join(b).display()
            );
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let prefix = format!("gpe2e{}x", std::process::id());
    let wf = repo().join("launch/worlds/test6x6simple.toml");
    let w = wf.to_str().unwrap();
    let robot = "e2e";
    let watch = watch(robot, &prefix);
    let t0 = Instant::now();
    let mut core = spawn(
        "spiking-core",
        &["--robot", robot, "--world", w],
        &prefix,
        d,
    );
    let _c = ready(&mut core, &watch);
    let mut store = spawn(
        "map-store",
        &[
            "--robot", robot, "--world", w, "--db", "map.db", "--out", "out",
        ],
        &prefix,
        d,
    );
    let _s = ready(&mut store, &watch);
    let _sim = spawn("robot-sim", &["--robot", robot, "--world", w], &prefix, d);
    let mut planner = spawn(
        "global-planner",
        &["--robot", robot, "--world", w, "--store", "map.db"],
        &prefix,
        d,
    );
    let mut out = stdout_of(&mut planner);
    let status = wait_exit(&mut planner, Duration::from_secs(60));
    let mut js = String::new();
    out.read_to_string(&mut js).unwrap();
    let err = std::fs::read_to_string(d.join("global-planner.err")).unwrap_or_default();
    assert!(status.success(), "planner failed: {status}\n{err}");
    // Core and map-store finish by themselves after the FINISH grant / outputs.
    assert!(wait_exit(&mut store, Duration::from_secs(30)).success());
    assert!(wait_exit(&mut core, Duration::from_secs(30)).success());
    let wall = t0.elapsed();
    let summary: serde_json::Value = serde_json::from_str(&js).unwrap();
    assert_eq!(summary["goal_reached"], true, "{js}");

    let got_map = std::fs::read_to_string(d.join("out/final_map.txt")).unwrap();
    let reference =
        std::fs::read_to_string(repo().join("tests/data/reference/test6x6simple/final_map.txt"))
            .unwrap();
    assert_eq!(got_map, reference);
    let world = nav::World::load(&wf).unwrap();
    let r = experiment::run_world(
        &world,
        &experiment::RunOptions::default(),
        nav::record::Recorder::default(),
    )
    .unwrap();
    assert_eq!(
        got_map,
        nav::output::format_map(&r.final_map, world.width, world.height)
    );
    assert_eq!(
        std::fs::read_to_string(d.join("out/final_w.txt")).unwrap(),
        nav::output::format_weights(&r.weights)
    );
    eprintln!(
        "4-process 6x6 run: {:.3} s wall from first spawn; planner {} s",
        wall.as_secs_f64(),
        summary["wall_s"]
    );
}

#[test]
fn planner_process_restart_resumes_from_the_store() {
    for b in ["spiking-core", "map-store", "robot-sim", "global-planner"] {
        if !bin_dir().join(b).exists() {
            panic!(
                "{} not built: run `cargo build -p hipponav-spiking-core -p hipponav-map-store -p hipponav-robot-sim -p hipponav-global-planner` first",
                bin_dir().join(b).display()
            );
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let prefix = format!("gpres{}x", std::process::id());
    let wf = repo().join("launch/worlds/test6x6simple.toml");
    let w = wf.to_str().unwrap();
    let robot = "res";
    let watch = watch(robot, &prefix);
    // The core keeps a journal: a planner that comes back rewinds it to the
    // checkpoint it resumes from.
    let mut core = spawn(
        "spiking-core",
        &["--robot", robot, "--world", w, "--journal", "core.journal"],
        &prefix,
        d,
    );
    let _c = ready(&mut core, &watch);
    let mut store = spawn(
        "map-store",
        &[
            "--robot",
            robot,
            "--world",
            w,
            "--db",
            "map.db",
            "--out",
            "out",
            "--no-spikes",
        ],
        &prefix,
        d,
    );
    let _s = ready(&mut store, &watch);
    let _sim = spawn("robot-sim", &["--robot", robot, "--world", w], &prefix, d);
    // First life: stops after 12 iterations with its checkpoint committed (exit 3).
    let args = ["--robot", robot, "--world", w, "--store", "map.db"];
    let mut first: Vec<&str> = args.to_vec();
    first.extend(["--stop-after-iterations", "12"]);
    let mut p1 = spawn("global-planner", &first, &prefix, d);
    assert_eq!(wait_exit(&mut p1, Duration::from_secs(60)).code(), Some(3));
    // Second life: resumes from iteration 12 and finishes.
    let mut p2 = spawn("global-planner", &args, &prefix, d);
    let mut out = stdout_of(&mut p2);
    let status = wait_exit(&mut p2, Duration::from_secs(60));
    let mut js = String::new();
    out.read_to_string(&mut js).unwrap();
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(d.join("global-planner.err")).unwrap_or_default()
    );
    let summary: serde_json::Value = serde_json::from_str(&js).unwrap();
    assert_eq!(summary["resumed_from"], 12);
    assert_eq!(summary["goal_reached"], true);
    assert!(wait_exit(&mut store, Duration::from_secs(30)).success());
    assert!(wait_exit(&mut core, Duration::from_secs(30)).success());
    let got_map = std::fs::read_to_string(d.join("out/final_map.txt")).unwrap();
    let reference =
        std::fs::read_to_string(repo().join("tests/data/reference/test6x6simple/final_map.txt"))
            .unwrap();
    assert_eq!(got_map, reference);
}
