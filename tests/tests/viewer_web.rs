//! The live web view (docs/viewer.md) in a real headless browser: Debian's
//! Chromium driven by Python Playwright (`tests/python/web_viewer.py`).
//!
//! Needs `apt-get install chromium` and
//! `PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 pip install playwright==1.65.2` (.ci/run does both).
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(240);
const INSTALL: &str =
    "apt-get install chromium && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 pip install playwright==1.65.2";
const CHROMIUM: &str = "/usr/bin/chromium";

/// python3 with playwright and the system Chromium, or None (skipped outside CI).
fn browser_peer() -> Option<String> {
    let py = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&py)
        .args(["-c", "import playwright.sync_api"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        skip_missing("python playwright", INSTALL);
        return None;
    }
    if !Path::new(CHROMIUM).exists() {
        skip_missing("chromium", INSTALL);
        return None;
    }
    Some(py)
}

/// Starts the browser script; returns it with a channel of its stdout lines once it
/// printed READY (the browser runs).
fn spawn_browser(py: &str, args: &[String]) -> (Proc, mpsc::Receiver<String>) {
    let mut child = Command::new(py)
        .arg(repo().join("tests/python/web_viewer.py"))
        .args(args)
        .env("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawning web_viewer.py");
    let out = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            println!("[browser] {l}");
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    let t0 = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_secs(1)) {
            Ok(l) if l == "READY" => break,
            Ok(l) if l.starts_with("SKIP") => panic!("{l}: {INSTALL}"),
            Ok(_) => {}
            Err(mpsc::RecvTimeoutError::Timeout) if t0.elapsed() < Duration::from_secs(90) => {}
            Err(e) => panic!("the browser did not start ({e})"),
        }
    }
    (Proc(child), rx)
}

/// Waits for the script to end: its exit code and its lines after READY.
fn finish_browser(mut p: Proc, rx: mpsc::Receiver<String>) -> (Option<i32>, Vec<String>) {
    let code = p.wait(LIMIT);
    let lines: Vec<String> = rx.try_iter().collect();
    (code, lines)
}

fn result_of(lines: &[String]) -> serde_json::Value {
    let l = lines
        .iter()
        .find_map(|l| l.strip_prefix("RESULT "))
        .unwrap_or_else(|| panic!("no RESULT line: {lines:#?}"));
    serde_json::from_str(l).unwrap()
}

fn spawn_run(out: &Path, extra: &[String]) -> Child {
    sim6x6_launch(out, "hnv")
        .args(extra)
        .spawn()
        .expect("spawning hipponav launch")
}

fn set(kv: String) -> [String; 2] {
    ["--set".into(), kv]
}

/// The process entry of `name` in `<out>/launch.json`, once it has exited.
fn exited(out: &Path, name: &str) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(out.join("launch.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["processes"]
        .as_array()?
        .iter()
        .find(|p| p["name"] == name)
        .filter(|p| p["exits"].as_array().is_some_and(|e| !e.is_empty()))
        .cloned()
}

fn print_figures(r: &serde_json::Value, how: &str) {
    println!(
        "viewer figures ({how}): map update -> page painted p50 {} ms, p99 {} ms, max {} ms over {} updates; \
         {} intermediate map states seen; page data {} bytes in {} s ({} B/s); server {}",
        r["delay_ms_p50"], r["delay_ms_p99"], r["delay_ms_max"], r["delays"],
        r["states_seen"], r["page_bytes"], r["seconds_open"], r["page_rate_bytes_per_s"], r["server"]
    );
}

#[test]
fn page_follows_a_live_run_and_a_late_browser_sees_the_final_map() {
    let Some(py) = browser_peer() else { return };
    let out = tempfile::tempdir().unwrap();
    let out = out.path();
    let port = free_tcp_port();
    let url = format!("http://127.0.0.1:{port}/");
    let final_map = out.join("final_map.txt").display().to_string();
    let (live, rx) = spawn_browser(
        &py,
        &[
            "--url".into(),
            url.clone(),
            "--final-map".into(),
            final_map.clone(),
            "--screenshot".into(),
            out.join("viewer.png").display().to_string(),
            "--mode".into(),
            "live".into(),
        ],
    );
    let mut args = Vec::new();
    args.extend(set(format!("viewer_listen=127.0.0.1:{port}")));
    args.extend(set(format!(
        "zenoh.listen=tcp/127.0.0.1:{}",
        free_tcp_port()
    )));
    // Slow moves: the run lasts ~15 s, so the page (slow to load while the other
    // tests of this file run) sees it happen; 300 ms was too short under load.
    args.extend(set("sim_move_delay_ms=800".into()));
    // The page stays up after the run's end until this test stops the viewer.
    args.extend(set("viewer_linger_s=120".into()));
    args.extend(set("grace_ms=130000".into()));
    let run = spawn_run(out, &args);
    let (code, lines) = finish_browser(live, rx);
    assert_eq!(code, Some(0), "live browser checks failed: {lines:#?}");
    let r = result_of(&lines);
    print_figures(&r, "local bus, sim-6x6, sim_move_delay_ms=800");

    // The run is over (the planner exited); the viewer lingers.
    let t0 = Instant::now();
    while exited(out, "global-planner").is_none() {
        assert!(t0.elapsed() < LIMIT, "the planner did not exit");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        exited(out, "viewer").is_none(),
        "the viewer must still serve"
    );
    let (late, rx) = spawn_browser(
        &py,
        &[
            "--url".into(),
            url,
            "--final-map".into(),
            final_map,
            "--screenshot".into(),
            out.join("viewer_late.png").display().to_string(),
            "--mode".into(),
            "late".into(),
        ],
    );
    let (code, lines) = finish_browser(late, rx);
    assert_eq!(code, Some(0), "late browser checks failed: {lines:#?}");

    // End the linger: the viewer is already stopping, a second SIGTERM ends it.
    let report = read_json(&out.join("launch.json"));
    let pid = report["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "viewer")
        .and_then(|p| p["pids"].as_array()?.last()?.as_i64())
        .expect("viewer pid");
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    let o = wait_output(run, LIMIT);
    let (lout, lerr) = text(&o);
    assert!(o.status.success(), "launch failed:\n{lout}\n{lerr}");
    assert!(
        lout.contains(&format!("live view: http://127.0.0.1:{port}/")),
        "{lout}"
    );
    assert!(lout.contains("goal reached"), "{lout}");
    for f in ["viewer.png", "viewer_late.png"] {
        let png = std::fs::read(out.join(f)).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{f}");
    }
}

#[test]
fn a_busy_port_is_reported_and_the_run_goes_on() {
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = busy.local_addr().unwrap().port();
    let out = tempfile::tempdir().unwrap();
    let mut args = Vec::new();
    args.extend(set(format!("viewer_listen=127.0.0.1:{port}")));
    args.extend(set(format!(
        "zenoh.listen=tcp/127.0.0.1:{}",
        free_tcp_port()
    )));
    let o = wait_output(spawn_run(out.path(), &args), LIMIT);
    let (lout, lerr) = text(&o);
    assert!(o.status.success(), "the run must go on:\n{lout}\n{lerr}");
    assert!(lout.contains("goal reached"), "{lout}");
    let all = format!("{lout}\n{lerr}");
    assert!(
        all.contains(&format!(
            "cannot serve the page on 127.0.0.1:{port}: the port is in use"
        )),
        "{all}"
    );
    let report = read_json(&out.path().join("launch.json"));
    let v = report["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "viewer")
        .unwrap()
        .clone();
    assert_eq!(v["state"], "failed", "{v}");
    // Permanent (78): not restarted.
    assert_eq!(v["restarts"], 0, "{v}");
    assert!(out.path().join("final_map.txt").is_file());
    drop(busy);
}

fn log_file(p: &Path) -> Stdio {
    Stdio::from(std::fs::File::create(p).unwrap())
}

/// `hipponav view --connect ENDPOINT` serving on `127.0.0.1:port`, output in `log`.
fn spawn_view(endpoint: &str, port: u16, log: &Path) -> Proc {
    Proc(
        Command::new(bin("hipponav"))
            .args(["view", "--connect", endpoint, "--world"])
            .arg(repo().join("launch/worlds/test6x6simple.toml"))
            .args(["--listen", &format!("127.0.0.1:{port}")])
            .args(["--connect-timeout-s", "120"])
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(log_file(log))
            .stderr(log_file(&log.with_extension("err")))
            .spawn()
            .expect("spawning hipponav view"),
    )
}

/// GET `path` from the page server; the body, or None if it does not answer.
fn http_get(port: u16, path: &str) -> Option<String> {
    http(port, "GET", path).map(|(_, body)| body)
}

/// (status line, body) of one request.
fn http(port: u16, method: &str, path: &str) -> Option<(String, String)> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: localhost\r\nContent-Length: 0\r\n\r\n"
    )
    .ok()?;
    let mut b = String::new();
    s.read_to_string(&mut b).ok()?;
    let (head, body) = b.split_once("\r\n\r\n")?;
    Some((head.lines().next()?.to_string(), body.to_string()))
}

fn state(port: u16) -> Option<serde_json::Value> {
    serde_json::from_str(&http_get(port, "/state")?).ok()
}

/// What a remote-view run leaves to check.
struct RemoteView {
    browser: Option<i32>,
    lines: Vec<String>,
    launch: std::process::Output,
    log: String,
    view: Proc,
}

impl RemoteView {
    /// SIGTERM to the view: it must exit cleanly.
    fn stop_view(&mut self) {
        let code = self.view.terminate(Duration::from_secs(10));
        assert_eq!(code, Some(0), "{}", self.log);
    }
}

/// A sim-6x6 launch with its bridge on a free port and `hipponav view --connect`
/// checked in the browser against the run's final map. `join_after`: None starts
/// the view first (it retries until the bridge listens); Some(d) starts it `d`
/// into the run.
fn remote_view_run(py: &str, out: &Path, join_after: Option<Duration>, shot: &str) -> RemoteView {
    let (zport, vport) = (free_tcp_port(), free_tcp_port());
    let endpoint = format!("tcp/127.0.0.1:{zport}");
    let mut args = Vec::new();
    args.extend(set(format!("zenoh.listen={endpoint}")));
    args.extend(set(format!("viewer_listen=127.0.0.1:{}", free_tcp_port())));
    args.extend(set("sim_move_delay_ms=800".into()));
    let start_view = || spawn_view(&endpoint, vport, &out.join("view.log"));
    let (view, run) = match join_after {
        None => {
            let view = start_view();
            (view, spawn_run(out, &args))
        }
        Some(d) => {
            let run = spawn_run(out, &args);
            std::thread::sleep(d);
            (start_view(), run)
        }
    };
    let (live, rx) = spawn_browser(
        py,
        &[
            "--url".into(),
            format!("http://127.0.0.1:{vport}/"),
            "--final-map".into(),
            out.join("final_map.txt").display().to_string(),
            "--screenshot".into(),
            out.join(shot).display().to_string(),
        ],
    );
    let (browser, lines) = finish_browser(live, rx);
    let launch = wait_output(run, LIMIT);
    let log = std::fs::read_to_string(out.join("view.log")).unwrap_or_default()
        + &std::fs::read_to_string(out.join("view.err")).unwrap_or_default();
    let (lout, lerr) = text(&launch);
    assert_eq!(
        browser,
        Some(0),
        "remote browser checks failed: {lines:#?}\nview:\n{log}\nlaunch:\n{lout}\n{lerr}"
    );
    assert!(launch.status.success(), "launch failed:\n{lout}\n{lerr}");
    RemoteView {
        browser,
        lines,
        launch,
        log,
        view,
    }
}

#[test]
fn remote_view_follows_a_run_through_zenoh() {
    let Some(py) = browser_peer() else { return };
    let out = tempfile::tempdir().unwrap();
    // The view first: it retries until the run's bridge listens, and the bridge is
    // ready before the planner starts, so no map update is missed.
    let mut r = remote_view_run(&py, out.path(), None, "viewer_remote.png");
    assert_eq!(r.browser, Some(0));
    print_figures(
        &result_of(&r.lines),
        "hipponav view --connect, Zenoh, sim-6x6",
    );
    assert!(r.launch.status.success());
    assert!(r.log.contains("live view of robot r1 via"), "{}", r.log);
    r.stop_view();
}

/// A remote view that connects seconds into a run still shows every cell: the
/// bridge answers its `map/latest` query with what was forwarded before it
/// joined (Zenoh itself keeps no history), and the live updates follow.
#[test]
fn a_late_remote_view_gets_the_map_so_far() {
    let Some(py) = browser_peer() else { return };
    let out = tempfile::tempdir().unwrap();
    // The first scans and map updates happen within the first second; moves take
    // 0.8 s each, so the run is far from over when the view joins.
    let mut r = remote_view_run(
        &py,
        out.path(),
        Some(Duration::from_secs(3)),
        "viewer_late.png",
    );
    let line = r
        .log
        .lines()
        .find(|l| l.contains("map so far from the bridge"))
        .unwrap_or_else(|| panic!("the view never got the map so far:\n{}", r.log));
    assert!(
        !line.contains("cells=0"),
        "joined before any update: {line}"
    );
    r.stop_view();
}

#[test]
fn remote_view_bad_input_is_a_clear_message_not_a_crash() {
    let world = repo().join("launch/worlds/test6x6simple.toml");
    let view = |args: &[&str]| {
        let o = Command::new(bin("hipponav"))
            .arg("view")
            .args(args)
            .arg("--world")
            .arg(&world)
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // Nothing listens there.
    let dead = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let (code, err) = view(&[
        "--connect",
        &dead,
        "--listen",
        "127.0.0.1:0",
        "--connect-timeout-s",
        "1",
    ]);
    assert_eq!(code, Some(78), "{err}");
    assert!(
        err.contains(&format!(
            "cannot reach the run's Zenoh bridge at {dead} within 1 s"
        )),
        "{err}"
    );
    // Not an endpoint.
    let (code, err) = view(&["--connect", "127.0.0.1:7447", "--listen", "127.0.0.1:0"]);
    assert_eq!(code, Some(78), "{err}");
    assert!(
        err.contains("expected a Zenoh endpoint like tcp/HOST:PORT"),
        "{err}"
    );
    // The page's port is taken.
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let bport = busy.local_addr().unwrap().port();
    let (code, err) = view(&[
        "--connect",
        &dead,
        "--listen",
        &format!("127.0.0.1:{bport}"),
    ]);
    assert_eq!(code, Some(78), "{err}");
    assert!(err.contains("the port is in use"), "{err}");

    // Malformed messages from a (fake) bridge: reported on the page, the view goes on.
    use bus::zenoh::{encode, Wait, ZenohConfig};
    let zport = free_tcp_port();
    let ep = format!("tcp/127.0.0.1:{zport}");
    let bridge = ZenohConfig {
        mode: "peer".into(),
        listen: vec![ep.clone()],
        connect: vec![],
        multicast_scouting: false,
        ..ZenohConfig::default()
    }
    .open()
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let vport = free_tcp_port();
    let mut v = spawn_view(&ep, vport, &dir.path().join("view.log"));
    let put = |b: Vec<u8>| bridge.put("hipponav/r1/map/update", b).wait().unwrap();
    let update = |seq: u64, position: u32, state: u8| {
        encode(
            "map/update",
            &protocol::MapUpdate {
                seq,
                tick: 0,
                position,
                state,
                _pad: [0; 3],
            },
        )
        .unwrap()
    };
    // Wait until the view is connected: a valid update shows.
    let t0 = Instant::now();
    loop {
        put(update(1, 2, 5));
        if state(vport).is_some_and(|s| s["states"][1] == 5) {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the view never got an update"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // A live view has no player (nothing to play), and takes no orders.
    for (method, path, want) in [
        ("GET", "/playback", "204"),
        ("POST", "/playback/seek?t=0", "404"),
    ] {
        let (status, _) = http(vport, method, path).unwrap();
        assert!(status.contains(want), "{method} {path}: {status}");
    }
    put(b"{not json".to_vec());
    put(br#"{"v":9,"topic":"map/update","msg":{}}"#.to_vec());
    put(update(2, 99, 5));
    let t0 = Instant::now();
    let s = loop {
        let s = state(vport).expect("the view must keep serving");
        if s["bad_messages"].as_u64().unwrap_or(0) >= 3 {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "problems not reported: {s}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let problems = s["problems"].to_string();
    for want in [
        "not a hipponav envelope",
        "protocol version 9",
        "expected 1..=36",
    ] {
        assert!(problems.contains(want), "{want}: {problems}");
    }
    put(update(3, 3, 6));
    let t0 = Instant::now();
    while !state(vport).is_some_and(|s| s["states"][2] == 6) {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no update after the bad ones"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(v.0.try_wait().unwrap().is_none(), "the view must not exit");
    assert_eq!(v.terminate(Duration::from_secs(10)), Some(0));
    drop(busy);
}

/// `hipponav view --file`: a recorded run played back onto the same page. The
/// page ends on the run's final map, and bad arguments are clear errors.
#[test]
fn a_recording_plays_back_to_the_runs_final_map() {
    let dir = tempfile::tempdir().unwrap();
    let (out, mcap) = (dir.path().join("run"), dir.path().join("run.mcap"));
    run_in_process(
        "launch/worlds/test6x6simple.toml",
        &out,
        &["--record".as_ref(), mcap.as_os_str()],
    );
    let want: Vec<u64> = serde_json::from_str::<Vec<Vec<u64>>>(
        &std::fs::read_to_string(out.join("final_map.txt")).unwrap(),
    )
    .unwrap()
    .concat();
    let port = free_tcp_port();
    let log = dir.path().join("view.log");
    let mut view = Proc(
        Command::new(bin("hipponav"))
            .arg("view")
            .arg("--file")
            .arg(&mcap)
            .args(["--speed", "0", "--listen", &format!("127.0.0.1:{port}")])
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(log_file(&log))
            .stderr(log_file(&log.with_extension("err")))
            .spawn()
            .unwrap(),
    );
    let deadline = Instant::now() + LIMIT;
    let got = loop {
        if let Some(s) = state(port) {
            let states: Vec<u64> = s["states"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect();
            if states == want {
                break s;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the page never showed the final map; last state: {:?}",
            state(port)
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(
        got["source"]
            .as_str()
            .is_some_and(|s| s.starts_with("recording ")),
        "{got:#}"
    );
    // The time slider: paused and back at the start the map is the run's first
    // state, not its last; at the end it is the final map again.
    let explored = |s: &serde_json::Value| {
        s["states"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|v| v.as_u64() != Some(0))
            .count()
    };
    let playback = |method: &str, path: &str| {
        let (status, body) = http(port, method, path).expect("an answer");
        assert!(status.contains("200"), "{method} {path}: {status} {body}");
        serde_json::from_str::<serde_json::Value>(&body).unwrap()
    };
    let p = playback("GET", "/playback");
    let duration = p["duration_ms"].as_f64().unwrap();
    assert!(duration > 0.0 && p["ended"] == true, "{p}");
    playback("POST", "/playback/pause");
    let p = playback("POST", "/playback/seek?t=0");
    assert_eq!(
        (p["paused"].clone(), p["at_ms"].as_f64()),
        (true.into(), Some(0.0)),
        "{p}"
    );
    let wait_for = |what: &str, f: &dyn Fn(&serde_json::Value) -> bool| {
        let deadline = Instant::now() + LIMIT;
        loop {
            let s = state(port).expect("state");
            if f(&s) {
                return s;
            }
            assert!(Instant::now() < deadline, "{what}: {s:#}");
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let start = wait_for("the map at the start", &|s| explored(s) < explored(&got));
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(
        state(port).unwrap()["states"],
        start["states"],
        "paused: the map stays"
    );
    playback("POST", &format!("/playback/seek?t={duration}"));
    wait_for("the final map again", &|s| s["states"] == got["states"]);
    let (status, _) = http(port, "POST", "/playback/seek?t=soon").unwrap();
    assert!(status.contains("400"), "{status}");
    let (status, _) = http(port, "POST", "/state").unwrap();
    assert!(status.contains("405"), "{status}");
    // The same in a real browser: the slider, dragged and released.
    playback("POST", "/playback/play");
    if let Some(py) = browser_peer() {
        let shot = out.join("playback_start.png");
        let (b, rx) = spawn_browser(
            &py,
            &[
                "--mode".into(),
                "playback".into(),
                "--url".into(),
                format!("http://127.0.0.1:{port}/"),
                "--final-map".into(),
                out.join("final_map.txt").display().to_string(),
                "--screenshot".into(),
                shot.display().to_string(),
            ],
        );
        let (code, lines) = finish_browser(b, rx);
        assert_eq!(code, Some(0), "{lines:#?}");
    }
    assert_eq!(view.terminate(Duration::from_secs(10)), Some(0));
    let printed = std::fs::read_to_string(&log).unwrap();
    assert!(printed.contains("played "), "{printed}");

    let err = |args: &[&str]| {
        let o = Command::new(bin("hipponav"))
            .arg("view")
            .args(args)
            .args(["--listen", "127.0.0.1:0"])
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let missing = dir.path().join("nope.mcap");
    let (code, e) = err(&["--file", missing.to_str().unwrap()]);
    assert_eq!(code, Some(78), "{e}");
    assert!(e.contains("nope.mcap") && e.contains("cannot read"), "{e}");
    let (code, e) = err(&["--file", mcap.to_str().unwrap(), "--speed=-1"]);
    assert_eq!(code, Some(78), "{e}");
    assert!(e.contains("--speed -1"), "{e}");
    // Not a recording: the file and what was wrong are named.
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap file").unwrap();
    let (code, e) = err(&["--file", garbage.to_str().unwrap()]);
    assert_eq!(code, Some(78), "{e}");
    assert!(e.contains("garbage.mcap"), "{e}");
}
