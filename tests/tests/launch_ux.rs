//! What a user of `hipponav run` / `hipponav launch` sees and relies on:
//! concurrent launches that cannot corrupt each other, the outcome in the last
//! lines with distinct exit codes, quiet output by default with logs in files,
//! pre-flight checks before anything starts, and the same figures from both.
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(240);
const SIX: &str = "launch/sim-6x6.toml";
const FOUR: &str = "launch/sim-4x4.toml";
/// test6x6simple's reference final map (docs/experiments.md#the-three-experiments; the in-process run reproduces it
/// byte for byte, see launch_e2e.rs).
const REF_6X6: &str = "[[0, 5, 4, 3, 6, 0], [0, 0, 5, 4, 3, 6], [0, 0, 6, 3, 3, 7], [0, 0, 5, 4, 6, 7], [0, 0, 5, 4, 3, 6], [0, 0, 0, 6, 3, 2]]";
const NO_BRIDGE: &str = "process.zenoh-bridge.disabled=true";

fn tmp(tag: &str) -> PathBuf {
    tempfile::Builder::new()
        .prefix(&format!("hipponav-ux-{tag}-"))
        .tempdir()
        .unwrap()
        .keep()
}

/// `hipponav ARGS` from the repo root with the user's environment: no bus prefix
/// of the test's own (the launcher must isolate runs by itself), no colour hint.
fn hipponav(args: &[&str]) -> Command {
    let mut c = Command::new(bin("hipponav"));
    c.args(args)
        .current_dir(repo())
        .env_remove("HIPPONAV_BUS_PREFIX")
        .env_remove("NO_COLOR")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

fn launch_args<'a>(manifest: &'a str, out: &'a Path, sets: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["launch", manifest, "--out", out.to_str().unwrap()];
    for s in sets {
        v.push("--set");
        v.push(s);
    }
    v
}

struct Ran {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

fn run(args: &[&str]) -> Ran {
    let o = wait_output(hipponav(args).spawn().unwrap(), LIMIT);
    let (stdout, stderr) = text(&o);
    Ran {
        code: o.status.code(),
        stdout,
        stderr,
    }
}

fn last_line(s: &str) -> &str {
    s.lines().last().unwrap_or("")
}

fn final_map(out: &Path) -> String {
    std::fs::read_to_string(out.join("final_map.txt"))
        .unwrap_or_else(|e| panic!("{}/final_map.txt: {e}", out.display()))
        .trim()
        .to_string()
}

/// Spawn a launch and wait until it printed its start line (it is then past its
/// pre-flight checks and holds its claims).
fn start_launch(args: &[&str]) -> (Child, std::thread::JoinHandle<String>) {
    let mut child = hipponav(args).spawn().unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let t = std::thread::spawn(move || {
        let mut all = String::new();
        let mut sent = false;
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if !sent && line.starts_with("iter ") {
                let _ = tx.send(());
                sent = true;
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    rx.recv_timeout(Duration::from_secs(120))
        .expect("the first launch never printed a progress line");
    (child, t)
}

fn finish(child: Child, t: std::thread::JoinHandle<String>) -> Ran {
    let o = wait_output(child, LIMIT);
    Ran {
        code: o.status.code(),
        stdout: t.join().unwrap(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

// ------------------------------------------------------------------ 1. isolation

/// Two overlapping launches with identical arguments except --out, no bus prefix
/// given: each gets its own bus namespace, both give the reference map.
#[test]
fn overlapping_launches_differing_only_in_out_both_give_the_reference_map() {
    let (a, b) = (tmp("iso-a"), tmp("iso-b"));
    let sets = ["sim_move_delay_ms=50", NO_BRIDGE];
    let (ca, ta) = start_launch(&launch_args(SIX, &a, &sets));
    let rb = run(&launch_args(SIX, &b, &sets));
    let ra = finish(ca, ta);
    for (name, r, out) in [("A", &ra, &a), ("B", &rb, &b)] {
        assert_eq!(
            r.code,
            Some(0),
            "launch {name}\nstdout:\n{}\nstderr:\n{}",
            r.stdout,
            r.stderr
        );
        assert_eq!(final_map(out), REF_6X6, "launch {name}: wrong map");
        assert!(
            last_line(&r.stdout).starts_with("goal reached in "),
            "{}",
            r.stdout
        );
    }
    // Different bus namespaces, picked by the launcher itself.
    let (ja, jb) = (
        read_json(&a.join("launch.json")),
        read_json(&b.join("launch.json")),
    );
    assert!(ja["bus_prefix"].is_string(), "{ja:#}");
    assert_ne!(ja["bus_prefix"], jb["bus_prefix"]);
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

/// A second launch on the same Zenoh port, or into the same output directory, is
/// refused at start naming the clash, the holder's pid and the way out; the first
/// run is not disturbed.
#[test]
fn clashing_launch_is_refused_with_holder_and_flag() {
    let port = system_tests::free_tcp_port();
    let listen = format!("zenoh.listen=tcp/127.0.0.1:{port}");
    let (a, b) = (tmp("clash-a"), tmp("clash-b"));
    // 100 ms moves: A runs for a few seconds while B, C and D are refused.
    let sets = ["sim_move_delay_ms=100", listen.as_str()];
    let (ca, ta) = start_launch(&launch_args(SIX, &a, &sets));
    let pid_a = ca.id();

    let rb = run(&launch_args(SIX, &b, &sets));
    assert_eq!(
        rb.code,
        Some(78),
        "stdout:\n{}\nstderr:\n{}",
        rb.stdout,
        rb.stderr
    );
    for want in [
        format!("tcp/127.0.0.1:{port}"),
        format!("pid {pid_a}"),
        "--set zenoh.listen=".to_string(),
    ] {
        assert!(rb.stderr.contains(&want), "{want:?} not in:\n{}", rb.stderr);
    }
    assert!(
        !b.join("launch.json").exists(),
        "the refused launch started something"
    );

    let rc = run(&launch_args(SIX, &a, &[NO_BRIDGE]));
    assert_eq!(rc.code, Some(78), "stderr:\n{}", rc.stderr);
    assert!(
        rc.stderr.contains("is in use by another run")
            && rc.stderr.contains(&format!("pid {pid_a}")),
        "{}",
        rc.stderr
    );
    assert!(rc.stderr.contains("--out"), "{}", rc.stderr);

    // `hipponav run` into a running launch's directory: refused before simulating.
    let rd = run(&[
        "run",
        "--world",
        "launch/worlds/test6x6simple.toml",
        "--out",
        a.to_str().unwrap(),
    ]);
    assert_eq!(
        rd.code,
        Some(78),
        "stdout:\n{}\nstderr:\n{}",
        rd.stdout,
        rd.stderr
    );
    assert!(rd.stderr.contains(&format!("pid {pid_a}")), "{}", rd.stderr);
    assert!(!rd.stdout.contains("iter "), "it simulated:\n{}", rd.stdout);

    let ra = finish(ca, ta);
    assert_eq!(
        ra.code,
        Some(0),
        "stdout:\n{}\nstderr:\n{}",
        ra.stdout,
        ra.stderr
    );
    assert_eq!(final_map(&a), REF_6X6);
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

// ------------------------------------------------------------ 2. outcome, exit codes

/// A 4×4 world whose goal is walled off.
fn walled_world(dir: &Path) -> PathBuf {
    let p = dir.join("walled4x4.toml");
    std::fs::write(
        &p,
        "name = \"walled4x4\"\nheading = \"down\"\ngrid = \"\"\"\nS...\n....\n..##\n..#G\n\"\"\"\n",
    )
    .unwrap();
    p
}

#[test]
fn exit_codes_tell_reached_unachievable_and_failed_apart() {
    let dir = tmp("codes");
    let world = walled_world(&dir);
    let wset = format!("world={}", world.display());

    // Unachievable: launch and run agree, in words, exit 2.
    let out = dir.join("walled-launch");
    let r = run(&launch_args(FOUR, &out, &[&wset, NO_BRIDGE]));
    assert_eq!(
        r.code,
        Some(2),
        "stdout:\n{}\nstderr:\n{}",
        r.stdout,
        r.stderr
    );
    let last = last_line(&r.stdout);
    assert!(last.starts_with("goal unachievable after "), "{}", r.stdout);
    for debug in ["Some(", "Stuck(", "Repeats", "IterationCap"] {
        assert!(
            !r.stdout.contains(debug),
            "Rust debug text {debug:?}:\n{}",
            r.stdout
        );
    }
    let planner = proc(&read_json(&out.join("launch.json")), "global-planner").clone();
    assert_eq!(
        planner["restarts"], 0,
        "an unachievable goal is not a crash"
    );

    let out = dir.join("walled-run");
    let r = run(&[
        "run",
        "--world",
        world.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        r.code,
        Some(2),
        "stdout:\n{}\nstderr:\n{}",
        r.stdout,
        r.stderr
    );
    assert!(
        last_line(&r.stdout).starts_with("goal unachievable after "),
        "{}",
        r.stdout
    );

    // Reached: exit 0 and the iteration count.
    let out = dir.join("reached");
    let r = run(&[
        "run",
        "--world",
        "launch/worlds/test4x4simple.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(
        last_line(&r.stdout).starts_with("goal reached in "),
        "{}",
        r.stdout
    );

    // Failed: the root cause (process, its error, its log) in the last lines, exit 1.
    let out = dir.join("failed");
    let r = run(&launch_args(
        FOUR,
        &out,
        &[NO_BRIDGE, "db=/proc/no-such-dir/map.db"],
    ));
    assert_eq!(
        r.code,
        Some(1),
        "stdout:\n{}\nstderr:\n{}",
        r.stdout,
        r.stderr
    );
    let tail: Vec<&str> = r.stdout.lines().rev().take(3).collect();
    let tail = tail.into_iter().rev().collect::<Vec<_>>().join("\n");
    assert!(
        tail.contains("failed: map-store exited with code 1"),
        "{}",
        r.stdout
    );
    assert!(tail.contains("cause: map-store: error: "), "{}", r.stdout);
    assert!(tail.contains("logs/map-store.log"), "{}", r.stdout);
    let _ = std::fs::remove_dir_all(&dir);
}

// ------------------------------------------------------------ 3. quiet by default

#[test]
fn quiet_default_and_verbose_output_on_the_6x6_launch() {
    let dir = tmp("quiet");
    // The page on a port of this test's own (concurrent launches would share 8080).
    let viewer = format!("viewer_listen=127.0.0.1:{}", system_tests::free_tcp_port());
    let q = run(&launch_args(SIX, &dir.join("q"), &[NO_BRIDGE, &viewer])
        .into_iter()
        .chain(["-q"])
        .collect::<Vec<_>>());
    assert_eq!(q.code, Some(0), "{}", q.stderr);
    let d = run(&launch_args(SIX, &dir.join("d"), &[NO_BRIDGE, &viewer]));
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    let v = run(&launch_args(SIX, &dir.join("v"), &[NO_BRIDGE, &viewer])
        .into_iter()
        .chain(["-v"])
        .collect::<Vec<_>>());
    assert_eq!(v.code, Some(0), "{}", v.stderr);
    let count = |r: &Ran| (r.stdout.lines().count(), r.stderr.lines().count());
    println!(
        "6x6 launch output lines (stdout, stderr): -q {:?}, default {:?}, -v {:?}",
        count(&q),
        count(&d),
        count(&v)
    );
    // -q: the result only.
    assert_eq!(count(&q), (1, 0), "-q printed:\n{}\n{}", q.stdout, q.stderr);
    assert!(q.stdout.starts_with("goal reached in "));
    // Default: start line, one line per iteration, the map, outputs, result; no logs.
    let lines: Vec<&str> = d.stdout.lines().collect();
    assert!(lines[0].starts_with("hipponav launch "), "{}", d.stdout);
    let summary = read_json(&dir.join("d/summary.json"));
    let iters = summary["iterations"].as_u64().unwrap() as usize;
    let progress = lines.iter().filter(|l| l.starts_with("iter ")).count();
    assert!(
        progress >= iters && progress <= iters + 1,
        "{progress} progress lines for {iters} iterations:\n{}",
        d.stdout
    );
    // + 1: the live view's URL.
    assert!(lines.len() <= progress + 17, "too chatty:\n{}", d.stdout);
    assert!(
        d.stdout.contains("live view: http://127.0.0.1:"),
        "{}",
        d.stdout
    );
    assert!(
        d.stderr.is_empty(),
        "a clean run warns about nothing:\n{}",
        d.stderr
    );
    assert!(!d.stdout.contains("[global-planner]") && !d.stdout.contains("{"));
    assert_eq!(
        last_line(&d.stdout),
        format!(
            "goal reached in {iters} iterations ({:.1} s of simulated time)",
            summary["ticks"].as_f64().unwrap() / 1000.0
        )
    );
    // The child logs are in files, without colour codes.
    let log = std::fs::read_to_string(dir.join("d/logs/global-planner.log")).unwrap();
    assert!(log.contains("run finished"), "{log}");
    assert!(!log.contains('\u{1b}'), "colour codes in the log file");
    assert!(!d.stdout.contains('\u{1b}') && !d.stderr.contains('\u{1b}'));
    // -v streams them.
    assert!(v.stderr.contains("[global-planner] "), "{}", v.stderr);
    assert!(v.stdout.contains("[launch] started "), "{}", v.stdout);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `hipponav run … | head -1` and `hipponav launch … | head -1`: the reader goes
/// away; the command finishes its run quietly (no panic, no 101) with its files.
#[test]
fn broken_pipe_ends_quietly_and_the_run_completes() {
    let dir = tmp("pipe");
    let run_out = dir.join("run");
    let launch_out = dir.join("launch");
    let cases: [Vec<&str>; 2] = [
        vec![
            "run",
            "--world",
            "launch/worlds/test6x6simple.toml",
            "--out",
            run_out.to_str().unwrap(),
        ],
        launch_args(SIX, &launch_out, &[NO_BRIDGE]),
    ];
    for (args, out) in cases.iter().zip([&run_out, &launch_out]) {
        let mut child = hipponav(args).spawn().unwrap();
        let mut first = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        // The reader is dropped here: stdout is a broken pipe from now on.
        let o = wait_output(child, LIMIT);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert_eq!(
            o.status.code(),
            Some(0),
            "{args:?}: {:?}\n{stderr}",
            o.status
        );
        assert_eq!(final_map(out), REF_6X6, "{args:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

// ------------------------------------------------------------ 4. pre-flight

#[test]
fn bad_out_and_missing_world_fail_before_anything_starts() {
    let dir = tmp("pre");
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let f = file.to_str().unwrap();

    // run --out FILE: refused before simulating (nothing written beside it).
    let r = run(&[
        "run",
        "--world",
        "launch/worlds/test6x6simple.toml",
        "--out",
        f,
    ]);
    assert_eq!(r.code, Some(78), "{}", r.stderr);
    assert!(
        r.stderr.contains("is a file, not a directory"),
        "{}",
        r.stderr
    );
    assert!(
        !r.stdout.contains("iter "),
        "it simulated first:\n{}",
        r.stdout
    );

    // launch --out FILE, with and without --dry-run.
    for dry in [true, false] {
        let mut a = launch_args(SIX, &file, &[]);
        if dry {
            a.push("--dry-run");
        }
        let r = run(&a);
        assert_eq!(r.code, Some(78), "dry {dry}: {}{}", r.stdout, r.stderr);
        assert!((r.stdout.clone() + &r.stderr).contains("is a file, not a directory"));
    }

    // A missing world: named with the flag that sets it, in --dry-run too, and
    // nothing started (no launch.json, no logs).
    let out = dir.join("missing");
    for dry in [true, false] {
        let mut a = launch_args(SIX, &out, &["world=launch/worlds/missing.toml"]);
        if dry {
            a.push("--dry-run");
        }
        let r = run(&a);
        let all = r.stdout.clone() + &r.stderr;
        assert_eq!(r.code, Some(78), "dry {dry}: {all}");
        assert!(
            all.contains("missing.toml") && all.contains("--set world="),
            "{all}"
        );
        assert!(!out.join("launch.json").exists() && !out.join("logs").exists());
    }
    // A clean dry run passes its checks.
    let r = run(&[
        "launch",
        SIX,
        "--dry-run",
        "--out",
        dir.join("ok").to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(0), "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("pre-flight: ok"), "{}", r.stdout);
    let _ = std::fs::remove_dir_all(&dir);
}

/// robot-link against an address where nothing answers fails at once, says what
/// to check, and is not restarted.
#[test]
fn robot_that_does_not_answer_fails_fast_with_a_hint() {
    let silent = free_udp_addr();
    let mut c = Command::new(bin("robot-link"));
    c.args([
        "--robot-addr",
        &silent.to_string(),
        "--bind",
        "127.0.0.1:0",
        "--start",
        "0,0",
        "--probe-ms",
        "300",
    ])
    .env("HIPPONAV_BUS_PREFIX", unique("hnprobe"))
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    let o = wait_output(c.spawn().unwrap(), Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(78), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "robot {silent} did not answer a scan within 300 ms"
        )) && stderr.contains("powered on"),
        "{stderr}"
    );

    // The same through launch/robot.toml: reported once, not restarted, exit 78.
    let out = tmp("robot");
    let addr = format!("robot_addr={silent}");
    let r = run(&launch_args(
        "launch/robot.toml",
        &out,
        &[&addr, "link_bind=127.0.0.1:0", "probe_ms=300", NO_BRIDGE],
    ));
    assert_eq!(
        r.code,
        Some(78),
        "stdout:\n{}\nstderr:\n{}",
        r.stdout,
        r.stderr
    );
    assert!(
        r.stdout.contains("failed: robot-link exited with code 78"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("did not answer a scan"), "{}", r.stdout);
    let link = proc(&read_json(&out.join("launch.json")), "robot-link").clone();
    assert_eq!(
        link["pids"].as_array().unwrap().len(),
        1,
        "restarted: {link}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

// ------------------------------------------------------------ 5. pictures

/// `run` and `launch` draw the same final_map.png for test6x6simple, and a launch
/// writes spike rasters too.
#[test]
fn run_and_launch_write_the_same_final_map_png() {
    let dir = tmp("png");
    let (r_out, l_out) = (dir.join("run"), dir.join("launch"));
    let r = run(&[
        "run",
        "--world",
        "launch/worlds/test6x6simple.toml",
        "--out",
        r_out.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let l = run(&launch_args(SIX, &l_out, &[NO_BRIDGE]));
    assert_eq!(l.code, Some(0), "{}", l.stderr);
    let a = std::fs::read(r_out.join("final_map.png")).unwrap();
    let b = std::fs::read(l_out.join("final_map.png")).unwrap();
    assert!(
        a == b,
        "final_map.png differs between run and launch ({} vs {} bytes)",
        a.len(),
        b.len()
    );
    assert!(
        l_out.join("spike_raster.png").is_file(),
        "no raster from the launch"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
