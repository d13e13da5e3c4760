//! A remote viewer: the Python `eclipse-zenoh` subscriber
//! (`tests/python/zenoh_subscriber.py`) connects to the Zenoh bridge of a running
//! `hipponav launch` on 127.0.0.1 and receives live spikes, poses and map updates.
//!
//! Needs `pip install eclipse-zenoh==1.10.2` (the version matching the Rust zenoh 1.10).
use std::process::{Command, Stdio};
use std::time::Duration;
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(180);
const PIP_LINE: &str = "pip install eclipse-zenoh==1.10.2";

fn python_with_zenoh() -> String {
    system_tests::python_with("zenoh", PIP_LINE)
}

#[test]
fn python_subscriber_sees_spikes_pose_and_map_updates() {
    let py = python_with_zenoh();
    let port = system_tests::free_tcp_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let out = tempfile::tempdir().unwrap();
    let launch = Command::new(bin("hipponav"))
        .args(["launch", "launch/sim-6x6.toml", "--out"])
        .arg(out.path())
        .args(["--set", &format!("zenoh.listen={endpoint}")])
        // Slow moves keep the run going for a few seconds of wall clock, so the
        // viewer joins a live run.
        .args(["--set", "sim_move_delay_ms=300"])
        .env("HIPPONAV_BUS_PREFIX", format!("hnz{}", std::process::id()))
        .env("NO_COLOR", "1")
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let viewer = Command::new(&py)
        .arg(repo().join("tests/python/zenoh_subscriber.py"))
        .args([
            "--connect",
            &endpoint,
            "--robot",
            "r1",
            "--need",
            "core/spikes,robot/pose,map/update",
        ])
        .args(["--timeout", "60", "--quiet"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let v = wait_output(viewer, LIMIT);
    let l = wait_output(launch, LIMIT);
    let (vout, verr) = text(&v);
    let (lout, lerr) = text(&l);
    assert!(
        v.status.success(),
        "viewer failed ({:?})\nviewer stdout:\n{vout}\nviewer stderr:\n{verr}\nlaunch stdout:\n{lout}\nlaunch stderr (tail):\n{}",
        v.status,
        lerr.lines().rev().take(40).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join("\n")
    );
    assert!(l.status.success(), "launch failed\n{lout}\n{lerr}");
    assert!(vout.contains("spikes tick="), "{vout}");
    assert!(vout.contains("pose cell=("), "{vout}");
    assert!(vout.contains("map seq="), "{vout}");
    let line = vout
        .lines()
        .rev()
        .find(|l| l.starts_with("{\"counts\""))
        .unwrap_or_else(|| panic!("no summary line: {vout}"));
    let summary: serde_json::Value = serde_json::from_str(line).unwrap();
    assert!(
        summary["counts"]["core/spikes"].as_u64().unwrap() > 0,
        "{vout}"
    );
    assert_eq!(summary["bad"], 0, "{vout}");
    let report = read_json(&out.path().join("launch.json"));
    assert!(
        proc(&report, "zenoh-bridge")["state"] != "failed",
        "{report:#}"
    );
}
