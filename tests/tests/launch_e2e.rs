//! `hipponav launch` of the real services (launch/sim-6x6.toml): the multi-process
//! run gives the same files as the in-process `hipponav run`, swapping the robot
//! role gives the same map, and a SIGKILLed planner or map-store is restarted
//! without losing a map update.
use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(180);
const WORLD: &str = "launch/worlds/test6x6simple.toml";
const MANIFEST: &str = "launch/sim-6x6.toml";

/// An output directory that outlives its TempDir guard: shared baselines live
/// for the whole test binary (tests delete their own dirs when they pass).
fn keep_dir(tag: &str) -> PathBuf {
    tempfile::Builder::new()
        .prefix(&format!("hipponav-{tag}-"))
        .tempdir()
        .unwrap()
        .keep()
}

/// Unique iceoryx2 prefix per launch: concurrent tests must not share topics.
fn bus_prefix(tag: &str) -> String {
    format!("hnt{}{tag}", std::process::id())
}

/// The in-process reference run, once per test binary.
fn inproc() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = keep_dir("run");
        run_in_process(WORLD, &out, &[]);
        out
    })
}

struct Launch {
    out: PathBuf,
    stdout: String,
    stderr: String,
    report: serde_json::Value,
    killed: Option<u32>,
}

/// `hipponav launch MANIFEST --out OUT --set ...` under this launch's own bus
/// prefix, stdout and stderr piped.
fn spawn_manifest(manifest: &str, out: &Path, tag: &str, sets: &[&str]) -> Child {
    let mut cmd = Command::new(bin("hipponav"));
    // -v: the kill triggers and checks below read the children's log lines.
    cmd.args(["launch", "-v", manifest, "--out"]).arg(out);
    // The Zenoh bridge runs too, on a port of its own (tests run concurrently).
    let port = system_tests::free_tcp_port();
    let listen = format!("zenoh.listen=tcp/127.0.0.1:{port}");
    for s in [listen.as_str()].iter().chain(sets) {
        cmd.args(["--set", s]);
    }
    cmd.current_dir(repo())
        .env("HIPPONAV_BUS_PREFIX", bus_prefix(tag))
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// `hipponav launch MANIFEST --out DIR --set ...`; with `kill = Some((process,
/// trigger))` the process is SIGKILLed once a stderr line contains `trigger`.
fn launch_run(tag: &str, sets: &[&str], kill: Option<(&str, &str)>) -> Launch {
    let out = keep_dir(tag);
    let mut child = spawn_manifest(MANIFEST, &out, tag, sets);
    let stderr = child.stderr.take().unwrap();
    let report_path = out.join("launch.json");
    let kill = kill.map(|(p, t)| (p.to_string(), t.to_string()));
    let err_thread = std::thread::spawn(move || {
        let mut all = String::new();
        let mut killed = None;
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if let Some((proc_name, trigger)) = &kill {
                if killed.is_none() && line.contains(trigger.as_str()) {
                    let r = read_json(&report_path);
                    let pid = proc(&r, proc_name)["pids"]
                        .as_array()
                        .unwrap()
                        .last()
                        .unwrap()
                        .as_u64()
                        .unwrap() as u32;
                    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                    killed = Some(pid);
                }
            }
            all.push_str(&line);
            all.push('\n');
        }
        (all, killed)
    });
    let o = wait_output(child, LIMIT);
    let (stderr, killed) = err_thread.join().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "launch {tag} failed ({:?})\nstdout:\n{stdout}\nstderr:\n{stderr}",
        o.status
    );
    let report = read_json(&out.join("launch.json"));
    Launch {
        out,
        stdout,
        stderr,
        report,
        killed,
    }
}

/// The plain multi-process run, once per test binary.
fn baseline() -> &'static Launch {
    static L: OnceLock<Launch> = OnceLock::new();
    L.get_or_init(|| launch_run("base", &[], None))
}

fn same_file(a: &Path, b: &Path, name: &str) {
    let x = std::fs::read(a.join(name)).unwrap_or_else(|e| panic!("{}/{name}: {e}", a.display()));
    let y = std::fs::read(b.join(name)).unwrap_or_else(|e| panic!("{}/{name}: {e}", b.display()));
    assert!(
        x == y,
        "{name} differs:\n{}: {}\n{}: {}",
        a.display(),
        String::from_utf8_lossy(&x),
        b.display(),
        String::from_utf8_lossy(&y)
    );
}

fn updates(out: &Path) -> Vec<(u64, u64, u32, u8)> {
    let store = store::Store::open_read_only(&out.join("map.db"))
        .unwrap()
        .expect("map.db exists");
    store.updates().unwrap()
}

fn current_map(out: &Path) -> Vec<u8> {
    let store = store::Store::open_read_only(&out.join("map.db"))
        .unwrap()
        .expect("map.db exists");
    store.current_map(6, 6).unwrap()
}

/// Every update committed, seqs 1..=n without a gap, and the same learned
/// (position, state) pairs and current map as the undisturbed run.
fn nothing_lost(l: &Launch) {
    let base = updates(&baseline().out);
    let got = updates(&l.out);
    let seqs: Vec<u64> = got.iter().map(|u| u.0).collect();
    assert_eq!(
        seqs,
        (1..=got.len() as u64).collect::<Vec<_>>(),
        "update seqs must be 1..=n without gaps"
    );
    let pairs = |v: &[(u64, u64, u32, u8)]| v.iter().map(|u| (u.2, u.3)).collect::<BTreeSet<_>>();
    assert_eq!(
        pairs(&got),
        pairs(&base),
        "learned (position, state) pairs differ from the undisturbed run"
    );
    assert!(got.len() >= base.len());
    assert_eq!(current_map(&l.out), current_map(&baseline().out));
}

/// The process names in a `launch.json` report.
fn process_names(report: &serde_json::Value) -> BTreeSet<&str> {
    report["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect()
}

fn pids(r: &serde_json::Value) -> Vec<u32> {
    r["processes"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|p| {
            p["pids"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as u32)
        })
        .collect()
}

#[test]
fn multi_process_run_equals_in_process_run() {
    let l = baseline();
    // Every output file, byte for byte.
    for f in nav::output::RESULT_FILES {
        same_file(inproc(), &l.out, f);
    }
    let (a, b) = (
        read_json(&inproc().join("summary.json")),
        read_json(&l.out.join("summary.json")),
    );
    for k in [
        "goal_reached",
        "unachievable",
        "iterations",
        "path",
        "ticks",
        "final_cell",
        "learns",
        "recalls",
        "moves",
    ] {
        assert_eq!(a[k], b[k], "summary.json {k}");
    }
    assert_eq!(b["self_check"]["agree"], true, "{:#}", b["self_check"]);
    // One simulator (robot::sim) in both runs, scanning relative to its body like the
    // firmware: through the world's dead end robot-sim needs no realigning turn, the
    // planner sends exactly one command per scan and per move.
    assert!(
        a["dead_ends"].as_u64().unwrap() >= 1,
        "the world has a dead end"
    );
    let p = read_json(&l.out.join("planner_summary.json"));
    assert!(p.get("robot_realigns").is_none(), "{p:#}");
    // The planner waited for the core's Reached on the topic's direct lane
    // (the viewer, an observer, read a queue beside it), and the core for the
    // planner's grants (its exit line logs its stats). Unless turned off.
    let lanes = std::env::var("HIPPONAV_BUS_DIRECT").map_or(true, |v| v.trim() != "0");
    let core_log = std::fs::read_to_string(l.out.join("logs/spiking-core.log")).unwrap();
    let n = u64::from(lanes);
    assert_eq!(p["phases"]["bus_waits"]["direct_readers"], n, "{p:#}");
    assert!(
        core_log.contains(&format!("direct_readers: {n}")),
        "the core's direct readers are not {n}: {core_log}"
    );
    assert_eq!(
        p["robot_requests"].as_u64().unwrap(),
        a["scans"].as_u64().unwrap() + a["moves"].as_u64().unwrap(),
        "{p:#}"
    );
    // One OS process per service, each with its own pid.
    let r = &l.report;
    assert_eq!(r["success"], true);
    let names: BTreeSet<&str> = r["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        BTreeSet::from([
            "global-planner",
            "map-store",
            "robot-sim",
            "spiking-core",
            "viewer",
            "zenoh-bridge"
        ])
    );
    let p = pids(r);
    assert_eq!(
        p.iter().collect::<BTreeSet<_>>().len(),
        6,
        "distinct pids: {p:?}"
    );
    assert!(!p.contains(&std::process::id()));
    // The map-store holds one update per learn of the in-process run.
    let summary = read_json(&inproc().join("summary.json"));
    assert_eq!(
        updates(&l.out).len() as u64,
        summary["learns"].as_u64().unwrap()
    );
    // The launcher shows the final map and where the outputs are.
    assert!(l.stdout.contains("  0 | 0 5 4 3 6 0\n"), "{}", l.stdout);
    assert!(l
        .stdout
        .contains(&format!("outputs in {}", l.out.display())));
    assert!(
        l.stderr.contains("[global-planner] "),
        "prefixed child logs"
    );
}

#[test]
fn robot_role_swap_gives_the_same_result() {
    let port = || free_udp_addr().port();
    let (emu, link) = (
        format!("emu_addr=127.0.0.1:{}", port()),
        format!("link_bind=127.0.0.1:{}", port()),
    );
    let l = launch_run("swap", &["robot=robot-link", &emu, &link], None);
    for f in ["final_map.txt", "final_w.txt"] {
        same_file(inproc(), &l.out, f);
    }
    let names = process_names(&l.report);
    assert!(
        names.contains("robot-link") && names.contains("robot-emu") && !names.contains("robot-sim"),
        "{names:?}"
    );
    assert_eq!(l.report["roles"]["robot"], "robot-link");
    let _ = std::fs::remove_dir_all(&l.out);
}

#[test]
fn core_role_swap_gives_the_same_result() {
    let port = free_udp_addr().port();
    let notify = format!("notify=127.0.0.1:{port}");
    let board = format!(
        "board_ip=127.0.{}.{}",
        201 + std::process::id() % 50,
        2 + std::process::id() % 250
    );
    let l = launch_run("core", &["core=spinnaker-link", &notify, &board], None);
    for f in ["final_map.txt", "final_w.txt"] {
        same_file(inproc(), &l.out, f);
    }
    let names = process_names(&l.report);
    assert!(
        names.contains("spinnaker-link")
            && names.contains("board-emu")
            && !names.contains("spiking-core")
    );
    let _ = std::fs::remove_dir_all(&l.out);
}

/// Moves take 100 ms of wall clock so that "after iteration 8" is mid-run.
const SLOW: &str = "sim_move_delay_ms=100";

#[test]
fn sigkilled_planner_is_restarted_and_the_run_completes() {
    let l = launch_run("kplan", &[SLOW], Some(("global-planner", "iteration=8 ")));
    let killed = l.killed.expect("trigger line seen");
    let p = proc(&l.report, "global-planner");
    assert_eq!(p["restarts"], 1, "{}", l.stdout);
    assert_eq!(p["exits"][0]["signal"], 9);
    assert_eq!(p["pids"][0], killed);
    assert_ne!(p["pids"][1], killed);
    assert!(
        l.stderr.contains("resuming from checkpoint"),
        "the restarted planner resumes"
    );
    // Every output file (spike records included), not only the map.
    for f in nav::output::RESULT_FILES {
        same_file(inproc(), &l.out, f);
    }
    nothing_lost(&l);
    let _ = std::fs::remove_dir_all(&l.out);
}

#[test]
fn sigkilled_map_store_is_restarted_and_loses_nothing() {
    let l = launch_run("kstore", &[SLOW], Some(("map-store", "iteration=8 ")));
    let killed = l.killed.expect("trigger line seen");
    let p = proc(&l.report, "map-store");
    assert_eq!(p["restarts"], 1, "{}", l.stdout);
    assert_eq!(p["exits"][0]["signal"], 9);
    assert_eq!(p["pids"][0], killed);
    // Every output file (spike records included), not only the map.
    for f in nav::output::RESULT_FILES {
        same_file(inproc(), &l.out, f);
    }
    nothing_lost(&l);
    let _ = std::fs::remove_dir_all(&l.out);
}

/// `hipponav launch M --out DIR --set ...` with a private bus; the launch must succeed.
fn launch_manifest(manifest: &str, tag: &str, sets: &[String]) -> PathBuf {
    let out = keep_dir(tag);
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let child = spawn_manifest(manifest, &out, tag, &sets);
    let o = wait_output(child, LIMIT);
    let (stdout, stderr) = text(&o);
    assert!(
        o.status.success(),
        "{manifest} failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    out
}

#[test]
fn four_by_four_manifests_reproduce_the_reference_maps() {
    let reference = |exp: &str| {
        std::fs::read_to_string(system_tests::reference_file(exp, "final_map.txt")).unwrap()
    };
    let map = |out: &Path| std::fs::read_to_string(out.join("final_map.txt")).unwrap();
    let out = launch_manifest("launch/sim-4x4.toml", "s4", &[]);
    assert_eq!(map(&out).trim(), reference("test4x4simple").trim());
    let _ = std::fs::remove_dir_all(&out);
    // robot-link against the robot's firmware emulator on loopback (docs/experiments.md#reference-data-formats:
    // robotDemo's final map is what accurate sensing gives).
    let port = || free_udp_addr().port();
    let sets = [
        format!("robot_addr=127.0.0.1:{}", port()),
        format!("link_bind=127.0.0.1:{}", port()),
    ];
    let out = launch_manifest("launch/robot-emu-4x4.toml", "e4", &sets);
    assert_eq!(map(&out).trim(), reference("robotDemo").trim());
    let r = read_json(&out.join("launch.json"));
    assert_eq!(r["roles"]["robot"], "robot-link");
    assert!(proc(&r, "robot-emu")["pids"][0].is_u64());
    let _ = std::fs::remove_dir_all(&out);
    // The core role on a (emulated) SpiNNaker board: a private loopback address
    // for the board and a free notification port, so parallel tests do not meet.
    let board_ip = format!(
        "127.0.{}.{}",
        1 + std::process::id() % 200,
        2 + std::process::id() % 250
    );
    let sets = [
        format!("notify=127.0.0.1:{}", port()),
        format!("board_ip={board_ip}"),
    ];
    let out = launch_manifest("launch/spinnaker-4x4.toml", "n4", &sets);
    assert_eq!(map(&out).trim(), reference("test4x4simple").trim());
    let r = read_json(&out.join("launch.json"));
    assert_eq!(r["roles"]["core"], "spinnaker-link");
    assert!(proc(&r, "board-emu")["pids"][0].is_u64());
    let _ = std::fs::remove_dir_all(&out);
}

/// A second launch into the same output directory is a new run: the map-store
/// moves the earlier database aside instead of resuming (or deduplicating
/// against) the finished run, and the planner starts from the beginning.
#[test]
fn relaunch_into_the_same_out_dir_is_a_fresh_run() {
    let out = keep_dir("again");
    for round in 0..2 {
        let tag = format!("again{round}");
        let child = spawn_manifest(MANIFEST, &out, &tag, &[]);
        let o = wait_output(child, LIMIT);
        let (stdout, stderr) = text(&o);
        assert!(
            o.status.success(),
            "round {round} failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
        );
        let report = read_json(&out.join("launch.json"));
        assert_eq!(
            proc(&report, "global-planner")["restarts"].as_u64(),
            Some(0),
            "round {round}: the planner needed restarts\n{stderr}"
        );
        let planner = read_json(&out.join("planner_summary.json"));
        assert!(
            planner["resumed_from"].is_null(),
            "round {round} resumed: {planner}"
        );
        // Exactly this run's updates, numbered from 1 again.
        let seqs: Vec<u64> = updates(&out).iter().map(|u| u.0).collect();
        assert_eq!(seqs, (1..=seqs.len() as u64).collect::<Vec<_>>());
        assert_eq!(seqs.len(), updates(&baseline().out).len());
        same_file(&out, &baseline().out, "final_map.txt");
        same_file(&out, &baseline().out, "final_w.txt");
    }
    let prev = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            let n = e.as_ref().unwrap().file_name();
            let n = n.to_string_lossy();
            n.starts_with("map.db.") && n.ends_with(".prev")
        })
        .count();
    assert_eq!(prev, 1, "the first run's database was not kept aside");
    let _ = std::fs::remove_dir_all(&out);
}

/// `HIPPONAV_BUS_TRACE`: every process of a launch writes its bus events, the
/// outputs stay those of the untraced run, and `hipponav bench trace --from`
/// pairs each grant, Reached and robot command with its receive.
#[test]
fn a_traced_launch_pairs_every_hand_over_and_changes_no_output() {
    let tag = "trace";
    let out = keep_dir(tag);
    let traces = out.join("traces");
    let mut cmd = Command::new(bin("hipponav"));
    cmd.args(["launch", MANIFEST, "--out"])
        .arg(&out)
        .args(["--set", "process.zenoh-bridge.disabled=true"])
        .current_dir(repo())
        .env("HIPPONAV_BUS_PREFIX", bus_prefix(tag))
        .env("HIPPONAV_BUS_TRACE", &traces)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let o = wait_output(cmd.spawn().unwrap(), LIMIT);
    assert!(
        o.status.success(),
        "traced launch failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in nav::output::RESULT_FILES {
        same_file(inproc(), &out, f);
    }
    let mut nodes: Vec<String> = std::fs::read_dir(&traces)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter_map(|n| {
            n.strip_suffix(".bustrace")
                .map(|s| s.rsplit_once('-').unwrap().0.to_string())
        })
        .collect();
    nodes.sort();
    // The viewer is optional: beside concurrent launches its port may be taken.
    for p in ["global-planner", "spiking-core", "robot-sim", "map-store"] {
        assert!(nodes.iter().any(|n| n == p), "no trace of {p}: {nodes:?}");
    }
    let json = out.join("trace.json");
    let st = Command::new(bin("hipponav"))
        .args(["bench", "trace", "--from"])
        .arg(&traces)
        .arg("--json")
        .arg(&json)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let doc = read_json(&json);
    let p = read_json(&out.join("planner_summary.json"));
    let hop = |topic: &str, from: &str, to: &str| -> u64 {
        doc["rows"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["topic"] == topic && r["from"] == from && r["to"] == to)
            .map(|r| {
                assert!(r["p50_us"].as_f64().unwrap() > 0.0, "{r}");
                r["messages"].as_u64().unwrap()
            })
            .sum()
    };
    // Every grant (the final ones too) received by the core, every Reached by the planner.
    let grants = p["grants"].as_u64().unwrap();
    assert!(grants > 0);
    assert_eq!(
        hop("core/grant", "global-planner", "spiking-core"),
        grants,
        "{doc:#}"
    );
    assert_eq!(
        hop("core/reached", "spiking-core", "global-planner"),
        grants,
        "{doc:#}"
    );
    assert_eq!(
        hop("robot/cmd", "global-planner", "robot-sim"),
        p["robot_requests"].as_u64().unwrap(),
        "{doc:#}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
