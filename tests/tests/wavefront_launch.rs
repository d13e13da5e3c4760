//! The wavefront planner (docs/wavefront.md) in the multi-process runtime:
//! `hipponav launch --planner wavefront` gives the same map, weights and path as
//! the in-process `hipponav run --planner wavefront`, also when both start from a
//! learned memory (`--memory`); a memory of another grid size fails the launch.
use std::path::Path;
use std::process::Command;
use std::time::Duration;
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(180);
const WORLD: &str = "launch/worlds/deadends8x8.toml";

fn run_inproc(out: &Path, memory: Option<&Path>) {
    let mut c = Command::new(bin("hipponav"));
    c.args(["run", "-q", "--planner", "wavefront", "--world", WORLD, "--out"])
        .arg(out)
        .current_dir(repo());
    if let Some(m) = memory {
        c.arg("--memory").arg(m);
    }
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "hipponav run failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn launch_wave(out: &Path, tag: &str, memory: Option<&Path>) -> std::process::Output {
    let mut c = sim6x6_launch(out, tag);
    c.args(["--planner", "wavefront", "-q"])
        .args(["--set", &format!("world={}", repo().join(WORLD).display())])
        .args(["--set", "process.zenoh-bridge.disabled=true"])
        .args(["--set", "process.viewer.disabled=true"]);
    if let Some(m) = memory {
        c.arg("--memory").arg(m);
    }
    wait_output(c.spawn().unwrap(), LIMIT)
}

fn same_files(a: &Path, b: &Path) {
    for f in ["final_map.txt", "final_w.txt"] {
        let x = std::fs::read_to_string(a.join(f)).unwrap();
        let y = std::fs::read_to_string(b.join(f)).unwrap();
        assert_eq!(x, y, "{f} differs between {} and {}", a.display(), b.display());
    }
    let pa = read_json(&a.join("summary.json"));
    let pb = read_json(&b.join("summary.json"));
    for k in ["path", "iterations", "ticks", "waves", "wave_ticks", "learns"] {
        assert_eq!(pa[k], pb[k], "summary `{k}` differs");
    }
}

#[test]
fn launch_matches_run_fresh_and_with_memory() {
    let dir = tempfile::tempdir().unwrap();
    let (run1, run2) = (dir.path().join("run1"), dir.path().join("run2"));
    let (l1, l2) = (dir.path().join("l1"), dir.path().join("l2"));
    run_inproc(&run1, None);
    let o = launch_wave(&l1, "wave1", None);
    assert!(o.status.success(), "launch failed: {}", text(&o).1);
    same_files(&run1, &l1);
    let s = read_json(&l1.join("summary.json"));
    assert_eq!(s["goal_reached"], true);
    assert!(s["waves"].as_u64().unwrap() >= 1);

    // Both start from the first run's memory.
    let mem = run1.join("final_w.txt");
    run_inproc(&run2, Some(&mem));
    let o = launch_wave(&l2, "wave2", Some(&mem));
    assert!(o.status.success(), "launch failed: {}", text(&o).1);
    same_files(&run2, &l2);
    assert_eq!(read_json(&l2.join("summary.json"))["waves"], 1);
}

#[test]
fn launch_with_a_memory_of_another_size_fails_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small");
    let o = Command::new(bin("hipponav"))
        .args(["run", "-q", "--world", "launch/worlds/test4x4simple.toml", "--out"])
        .arg(&small)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(o.status.success());
    let o = launch_wave(&dir.path().join("l"), "wavebad", Some(&small.join("final_w.txt")));
    assert!(!o.status.success());
    let (so, se) = text(&o);
    let all = format!("{so}{se}");
    assert!(
        all.contains("final_w.txt") && all.contains("another grid size"),
        "{all}"
    );
}
