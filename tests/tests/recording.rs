//! MCAP recordings (docs/recording.md): `hipponav launch --record` leaves the run's
//! outputs unchanged, the file is standard (the Python `mcap` package decodes every
//! message with the schema stored in it, counts equal `record info`), `hipponav
//! replay --check` reproduces the run bit for bit from the file alone (in another
//! directory, the emulator gone), a SIGKILLed recorder leaves a readable file and an
//! unaffected run, and bad files give clear errors.
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(240);
const INSTALL: &str = "python3 -m pip install -r tests/python/requirements.txt";

fn tmp(tag: &str) -> PathBuf {
    tempfile::Builder::new()
        .prefix(&format!("hipponav-rec-{tag}-"))
        .tempdir()
        .unwrap()
        .keep()
}

/// `hipponav launch MANIFEST --out OUT [--record FILE]`, own bus prefix and Zenoh port.
fn spawn(manifest: &str, out: &Path, tag: &str, record: Option<&Path>) -> std::process::Child {
    spawn_with(manifest, out, tag, record, &[])
}

fn spawn_with(
    manifest: &str,
    out: &Path,
    tag: &str,
    record: Option<&Path>,
    sets: &[&str],
) -> std::process::Child {
    let mut cmd = Command::new(bin("hipponav"));
    cmd.args(["launch", manifest, "--out"]).arg(out);
    for s in sets {
        cmd.args(["--set", s]);
    }
    let port = free_tcp_port();
    cmd.args(["--set", &format!("zenoh.listen=tcp/127.0.0.1:{port}")]);
    // Concurrent tests: no web viewer on the one default port.
    cmd.args(["--set", "process.viewer.disabled=true"]);
    if let Some(f) = record {
        cmd.arg("--record").arg(f);
    }
    cmd.current_dir(repo())
        .env(
            "HIPPONAV_BUS_PREFIX",
            format!("hnr{}{tag}", std::process::id()),
        )
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn launch_ok(manifest: &str, out: &Path, tag: &str, record: Option<&Path>) -> Output {
    let o = wait_output(spawn(manifest, out, tag, record), LIMIT);
    let (so, se) = text(&o);
    assert!(o.status.success(), "launch {tag} failed\n{so}\n{se}");
    o
}

fn hipponav(args: &[&std::ffi::OsStr], dir: &Path) -> Output {
    Command::new(bin("hipponav"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn same(a: &Path, b: &Path, name: &str) {
    let x = std::fs::read(a.join(name)).unwrap();
    let y = std::fs::read(b.join(name)).unwrap();
    assert!(
        x == y,
        "{name} differs between {} and {}",
        a.display(),
        b.display()
    );
}

/// `record info --json FILE` into `INFO.json`; the JSON.
fn info(file: &Path, dir: &Path) -> (PathBuf, serde_json::Value) {
    let o = hipponav(
        &[
            "record".as_ref(),
            "info".as_ref(),
            "--json".as_ref(),
            file.as_os_str(),
        ],
        dir,
    );
    let (so, se) = text(&o);
    assert!(o.status.success(), "record info failed: {se}");
    let p = dir.join(format!(
        "{}.info.json",
        file.file_name().unwrap().to_string_lossy()
    ));
    std::fs::write(&p, &so).unwrap();
    (p, serde_json::from_str(&so).unwrap())
}

/// Record → outputs unchanged → Python reads it → replay --check elsewhere.
fn record_and_replay(manifest: &str, tag: &str) {
    let base = tmp(&format!("{tag}-base"));
    launch_ok(manifest, &base, &format!("{tag}b"), None);
    let out = tmp(tag);
    let file = out.join("run.mcap");
    launch_ok(manifest, &out, tag, Some(&file));
    // The recorder only listens: the run's results are byte-identical.
    for f in ["final_map.txt", "final_w.txt", "initial_map.txt"] {
        same(&base, &out, f);
    }
    // The file alone, in another directory; the run's directory is gone.
    let elsewhere = tmp(&format!("{tag}-replay"));
    let copy = elsewhere.join("copy.mcap");
    std::fs::copy(&file, &copy).unwrap();
    std::fs::remove_dir_all(&out).unwrap();

    let (info_path, js) = info(&copy, &elsewhere);
    assert_eq!(js["complete"], true, "{js}");
    for t in [
        "core/spikes",
        "core/grant",
        "robot/cmd",
        "robot/reply",
        "map/update",
        "core/weights",
    ] {
        let n = js["topics"][format!("hipponav/r1/{t}")]["messages"]
            .as_u64()
            .unwrap_or(0);
        assert!(n > 0, "no {t} messages recorded: {js}");
    }
    run_peer_check(
        "mcap_reader.py",
        [copy.as_os_str(), info_path.as_os_str()],
        INSTALL,
    );

    let o = hipponav(
        &["replay".as_ref(), copy.as_os_str(), "--check".as_ref()],
        &elsewhere,
    );
    let (so, se) = text(&o);
    assert!(o.status.success(), "replay --check failed:\n{so}\n{se}");
    assert!(so.contains("0 differences"), "{so}");
    assert!(
        so.contains("final_map.txt, final_w.txt"),
        "final files not compared: {so}"
    );
    std::fs::remove_dir_all(&base).ok();
    std::fs::remove_dir_all(&elsewhere).ok();
}

#[test]
fn sim_6x6_recording_is_standard_and_replays_bit_for_bit() {
    record_and_replay("launch/sim-6x6.toml", "six");
}

#[test]
fn robot_emu_recording_replays_without_the_emulator() {
    record_and_replay("launch/robot-emu-4x4.toml", "emu");
}

#[test]
fn spinnaker_4x4_recording_replays_without_the_board() {
    record_and_replay("launch/spinnaker-4x4.toml", "spin");
}

/// `hipponav run --record`: the in-process run records the same topics; its
/// replay checks out, and its result files equal the run's.
#[test]
fn in_process_run_recording_replays() {
    let d = tmp("inproc");
    let out = d.join("out");
    let file = d.join("run.mcap");
    let o = hipponav(
        &[
            "run".as_ref(),
            "--world".as_ref(),
            repo().join("launch/worlds/test4x4simple.toml").as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--record".as_ref(),
            file.as_os_str(),
            "-q".as_ref(),
        ],
        &d,
    );
    assert!(o.status.success(), "{:?}", text(&o));
    let (info_path, js) = info(&file, &d);
    assert_eq!(js["complete"], true, "{js}");
    assert_eq!(js["attachments"][0], "final_map.txt", "{js}");
    run_peer_check(
        "mcap_reader.py",
        [file.as_os_str(), info_path.as_os_str()],
        INSTALL,
    );
    let o = hipponav(
        &["replay".as_ref(), file.as_os_str(), "--check".as_ref()],
        &d,
    );
    let (so, se) = text(&o);
    assert!(o.status.success(), "{so}{se}");
    assert!(
        so.contains("0 differences") && so.contains("final_map.txt, final_w.txt"),
        "{so}"
    );
    std::fs::remove_dir_all(&d).ok();
}

/// A changed model against the recorded robot: the replay says where the paths part.
#[test]
fn replay_check_reports_the_first_divergence() {
    let out = tmp("div");
    let file = out.join("run.mcap");
    launch_ok("launch/sim-4x4.toml", &out, "div", Some(&file));
    let o = hipponav(
        &["replay".as_ref(), file.as_os_str(), "--check".as_ref()],
        &out,
    );
    assert!(o.status.success(), "{:?}", text(&o));
    // Another timing: the first injection comes at another tick.
    let o = hipponav(
        &[
            "replay".as_ref(),
            file.as_os_str(),
            "--set".as_ref(),
            "timing=physical".as_ref(),
        ],
        &out,
    );
    let (so, se) = text(&o);
    assert!(o.status.success(), "{so}{se}");
    assert!(so.contains("the paths part at topic "), "{so}");
    assert!(
        so.contains("seq ") && so.contains("tick ") && so.contains("field "),
        "{so}"
    );
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn killed_recorder_leaves_a_readable_file_and_the_run_unaffected() {
    // Slow moves (wall clock only: lockstep outputs do not change) and frequent
    // chunks, so the recorder is killed mid-run with chunks already on disk.
    let sets = ["sim_move_delay_ms=150", "record_flush_ms=100"];
    let base = tmp("killbase");
    let o = wait_output(
        spawn_with("launch/sim-6x6.toml", &base, "kb", None, &sets),
        LIMIT,
    );
    assert!(o.status.success(), "{:?}", text(&o));
    let out = tmp("kill");
    let file = out.join("run.mcap");
    let child = spawn_with("launch/sim-6x6.toml", &out, "kill", Some(&file), &sets);
    // The recorder is the child process whose command line names this file.
    let needle = file.display().to_string();
    let mut pid = None;
    wait_for("the recorder to start", Duration::from_secs(60), || {
        pid = recorder_pid(&needle);
        pid.is_some()
    });
    // Let it write a few chunks.
    wait_for("the recording to grow", Duration::from_secs(60), || {
        std::fs::metadata(&file)
            .map(|m| m.len() > 30_000)
            .unwrap_or(false)
    });
    unsafe { libc::kill(pid.unwrap() as i32, libc::SIGKILL) };
    let o = wait_output(child, LIMIT);
    let (so, se) = text(&o);
    assert!(
        o.status.success(),
        "the run failed after the recorder was killed\n{so}\n{se}"
    );
    for f in ["final_map.txt", "final_w.txt"] {
        same(&base, &out, f);
    }
    let (info_path, js) = info(&file, &out);
    assert_eq!(js["complete"], false, "{js}");
    assert!(js["messages"].as_u64().unwrap() > 0, "{js}");
    run_peer_check(
        "mcap_reader.py",
        [
            file.as_os_str(),
            info_path.as_os_str(),
            "--truncated".as_ref(),
        ],
        INSTALL,
    );
    // A replay refuses it, naming the byte.
    let o = hipponav(
        &["replay".as_ref(), file.as_os_str(), "--check".as_ref()],
        &out,
    );
    let (_, se) = text(&o);
    assert!(!o.status.success());
    assert!(se.contains("truncated at byte"), "{se}");
    std::fs::remove_dir_all(&base).ok();
    std::fs::remove_dir_all(&out).ok();
}

fn recorder_pid(needle: &str) -> Option<u32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_recorder = args.first().is_some_and(|a| a.ends_with("/recorder"));
        if is_recorder && args.iter().any(|a| a == needle) {
            return Some(pid);
        }
    }
    None
}

#[test]
fn bad_files_are_clear_errors() {
    let d = tmp("bad");
    let not = d.join("notes.mcap");
    std::fs::write(&not, "this is not a recording\n").unwrap();
    for args in [vec!["record", "info"], vec!["replay"]] {
        let mut a: Vec<&std::ffi::OsStr> = args.iter().map(|s| s.as_ref()).collect();
        a.push(not.as_os_str());
        let o = hipponav(&a, &d);
        let (_, se) = text(&o);
        assert_eq!(o.status.code(), Some(78), "{args:?}: {se}");
        assert!(
            se.contains("not an MCAP file") && se.contains("74 68 69 73"),
            "{se}"
        );
        assert!(!se.contains("panicked"), "{se}");
    }
    let missing = d.join("missing.mcap");
    let o = hipponav(
        &["record".as_ref(), "info".as_ref(), missing.as_os_str()],
        &d,
    );
    let (_, se) = text(&o);
    assert!(!o.status.success() && se.contains("missing.mcap"), "{se}");
    std::fs::remove_dir_all(&d).ok();
}
