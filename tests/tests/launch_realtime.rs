//! A real-time launch (`--set clock=realtime`) of the real services: the map is
//! the lockstep run's, and the core's tick thread runs at the real-time policy
//! it asks for where this user may use one (`spiking-core --rt-sched`, default
//! fifo:50), at the policy the manifest gives it otherwise, and says which in
//! core_timing.json and on the launcher's real-time line.
use std::path::Path;
use std::time::Duration;
use system_tests::*;

const WORLD: &str = "launch/worlds/test4x4simple.toml";

fn realtime_launch(out: &Path, tag: &str, sets: &[&str]) -> (String, serde_json::Value) {
    let mut args = vec![
        "launch/sim-4x4.toml",
        "--set",
        "clock=realtime",
        "--set",
        "process.zenoh-bridge.disabled=true",
        "--set",
        "process.viewer.disabled=true",
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    let out_s = out.display().to_string();
    args.extend(["--out", &out_s]);
    let mut cmd = std::process::Command::new(bin("hipponav"));
    cmd.arg("launch")
        .args(&args)
        .env("HIPPONAV_BUS_PREFIX", unique(tag))
        .env("NO_COLOR", "1")
        .current_dir(repo())
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let o = wait_output(cmd.spawn().unwrap(), Duration::from_secs(120));
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    (stdout, read_json(&out.join("core_timing.json")))
}

fn realtime_line(stdout: &str) -> &str {
    stdout
        .lines()
        .find(|l| l.starts_with("real-time clock:"))
        .unwrap_or_else(|| panic!("no real-time line in\n{stdout}"))
}

#[test]
fn the_real_time_core_runs_at_the_policy_it_may_use_and_says_so() {
    let reference = tempfile::tempdir().unwrap();
    run_in_process(WORLD, reference.path(), &[]);
    let want_map = std::fs::read(reference.path().join("final_map.txt")).unwrap();
    let rt = runtime::placement::check_sched(runtime::placement::Sched::Fifo(50)).is_ok();
    let want = if rt { "fifo:50" } else { "other" };

    let dir = tempfile::tempdir().unwrap();
    let own = dir.path().join("own");
    let (stdout, timing) = realtime_launch(&own, "rtown", &[]);
    assert_eq!(timing["tick_sched"], want, "{timing}");
    let line = realtime_line(&stdout);
    assert!(
        line.ends_with(&format!(
            "tick thread {want}, polling the last 200 µs before a tick"
        )),
        "{line}"
    );
    assert_eq!(timing["tick_spin_us"], 200, "{timing}");
    assert!(timing["ticks"].as_u64().unwrap() > 1000, "{timing}");
    assert_eq!(std::fs::read(own.join("final_map.txt")).unwrap(), want_map);

    // A policy from the manifest wins: the launcher sets it before exec, and the
    // core leaves it alone. A tick thread that never sleeps keeps the map too.
    let placed = dir.path().join("placed");
    let (stdout, timing) = realtime_launch(
        &placed,
        "rtplaced",
        &["process.spiking-core.sched=other", "rt_spin_us=1000"],
    );
    assert_eq!(timing["tick_sched"], "other", "{timing}");
    assert_eq!(timing["tick_spin_us"], 1000, "{timing}");
    assert!(realtime_line(&stdout)
        .ends_with("tick thread other, polling the last 1000 µs before a tick"));
    let report = read_json(&placed.join("launch.json"));
    assert_eq!(proc(&report, "spiking-core")["sched"], "other", "{report}");
    assert_eq!(
        std::fs::read(placed.join("final_map.txt")).unwrap(),
        want_map
    );
}
