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
    run_world_inproc(&repo().join(WORLD), out, memory)
}

fn run_world_inproc(world: &Path, out: &Path, memory: Option<&Path>) {
    let mut c = Command::new(bin("hipponav"));
    c.args(["run", "-q", "--planner", "wavefront", "--world"])
        .arg(world)
        .arg("--out")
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
    launch_world(&repo().join(WORLD), out, tag, memory)
}

fn launch_world(
    world: &Path,
    out: &Path,
    tag: &str,
    memory: Option<&Path>,
) -> std::process::Output {
    let mut c = sim6x6_launch(out, tag);
    c.args(["--planner", "wavefront", "-q"])
        .args(["--set", &format!("world={}", world.display())])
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
        assert_eq!(
            x,
            y,
            "{f} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
    let pa = read_json(&a.join("summary.json"));
    let pb = read_json(&b.join("summary.json"));
    for k in [
        "path",
        "iterations",
        "ticks",
        "waves",
        "wave_ticks",
        "learns",
    ] {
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
    assert!(
        o.status.success(),
        "launch failed ({:?}): {:?}",
        o.status,
        text(&o)
    );
    same_files(&run1, &l1);
    let s = read_json(&l1.join("summary.json"));
    assert_eq!(s["goal_reached"], true);
    assert!(s["waves"].as_u64().unwrap() >= 1);

    // Both start from the first run's memory.
    let mem = run1.join("final_w.txt");
    run_inproc(&run2, Some(&mem));
    let o = launch_wave(&l2, "wave2", Some(&mem));
    assert!(
        o.status.success(),
        "launch failed ({:?}): {:?}",
        o.status,
        text(&o)
    );
    same_files(&run2, &l2);
    assert_eq!(read_json(&l2.join("summary.json"))["waves"], 1);

    // The same memory from the launch's map-store database (its final snapshot).
    let run3 = dir.path().join("run3");
    run_inproc(&run3, Some(&l1.join("map.db")));
    same_files(&run2, &run3);

    // ... and from an MCAP recording of the first run (its attached final_w.txt).
    let (rec_run, rec) = (dir.path().join("rec"), dir.path().join("rec.mcap"));
    let o = Command::new(bin("hipponav"))
        .args([
            "run",
            "-q",
            "--planner",
            "wavefront",
            "--world",
            WORLD,
            "--out",
        ])
        .arg(&rec_run)
        .arg("--record")
        .arg(&rec)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run4 = dir.path().join("run4");
    run_inproc(&run4, Some(&rec));
    same_files(&run2, &run4);
}

#[test]
fn launch_with_a_memory_of_another_size_fails_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small");
    let o = Command::new(bin("hipponav"))
        .args([
            "run",
            "-q",
            "--world",
            "launch/worlds/test4x4simple.toml",
            "--out",
        ])
        .arg(&small)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(o.status.success());
    let o = launch_wave(
        &dir.path().join("l"),
        "wavebad",
        Some(&small.join("final_w.txt")),
    );
    assert!(!o.status.success());
    let (so, se) = text(&o);
    let all = format!("{so}{se}");
    assert!(
        all.contains("final_w.txt") && all.contains("another grid size"),
        "{all}"
    );
}

/// robot-sim applies the world's events like the in-process robot: an event that
/// blocks the plan mid-run gives the same replanned run in both.
#[test]
fn events_in_the_multi_process_run() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("dyn.toml");
    std::fs::write(
        &world,
        "name = \"dyn8\"\nheading = \"down\"\ngrid = \"\"\"\nS.......\n........\n...#....\n........\n........\n....#...\n........\n.......G\n\"\"\"\n\
         [[events]]\niteration = 3\ncell = [0, 5]\nbecomes = \"obstacle\"\n\
         [[events]]\niteration = 4\ncell = [1, 7]\nbecomes = \"obstacle\"\n",
    )
    .unwrap();
    let (run, l) = (dir.path().join("run"), dir.path().join("l"));
    run_world_inproc(&world, &run, None);
    let o = launch_world(&world, &l, "wavedyn", None);
    assert!(
        o.status.success(),
        "launch failed ({:?}): {:?}",
        o.status,
        text(&o)
    );
    same_files(&run, &l);
    let s = read_json(&run.join("summary.json"));
    assert!(
        s["waves"].as_u64().unwrap() >= 2,
        "the events forced a replan: {s}"
    );
}

/// `hipponav run` refuses bad input before running: a memory of another size, a
/// world whose event lies outside the grid (exit 78, the item named).
#[test]
fn run_bad_input_names_the_item() {
    let dir = tempfile::tempdir().unwrap();
    let small = dir.path().join("small");
    run_world_inproc(
        &repo().join("launch/worlds/test4x4simple.toml"),
        &small,
        None,
    );
    let o = Command::new(bin("hipponav"))
        .args([
            "run",
            "-q",
            "--planner",
            "wavefront",
            "--world",
            WORLD,
            "--out",
        ])
        .arg(dir.path().join("x"))
        .arg("--memory")
        .arg(small.join("final_w.txt"))
        .current_dir(repo())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(78));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("final_w.txt")
            && e.contains("128 weights for 16 positions")
            && e.contains("8×8 world"),
        "{e}"
    );
    let world = dir.path().join("bad.toml");
    std::fs::write(
        &world,
        "grid = \"\"\"\nS..\n...\n..G\n\"\"\"\n[[events]]\niteration = 2\ncell = [5, 0]\nbecomes = \"obstacle\"\n",
    )
    .unwrap();
    let o = Command::new(bin("hipponav"))
        .args(["run", "-q", "--planner", "wavefront", "--world"])
        .arg(&world)
        .arg("--out")
        .arg(dir.path().join("y"))
        .current_dir(repo())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(78));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad.toml: events[0].cell: (5, 0) is outside the 3×3 grid"),
        "{e}"
    );
}

/// `hipponav batch --planner wavefront`: every generated world reached, one
/// iteration per move, never shorter than the shortest path.
#[test]
fn batch_with_the_wavefront_planner() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b");
    let o = Command::new(bin("hipponav"))
        .args(["batch", "-q", "--generate", "12", "--size", "6x6..12x12"])
        .args(["--planner", "wavefront", "--jobs", "2", "--out"])
        .arg(&out)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = std::fs::read_to_string(out.join("batch.jsonl")).unwrap();
    let rows: Vec<serde_json::Value> = rows
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 12);
    for r in &rows {
        assert_eq!(r["planner"], "wavefront");
        assert_eq!(r["outcome"], "reached", "{r}");
        assert_eq!(r["iterations"], r["path_length"], "{r}");
        assert!(r["path_length"].as_u64() >= r["shortest"].as_u64(), "{r}");
    }
}
