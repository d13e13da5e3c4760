//! `hipponav launch` with small `sh` children: start order, readiness, prefixes,
//! restart after SIGKILL, shutdown on Ctrl-C, errors, launch.json, final map.
use std::time::Duration;
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(60);

fn write(dir: &std::path::Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// Dummy "services": a core that says READY, a robot role with two
/// implementations, and a main that writes a final map.
const DUMMY: &str = r#"
robot_id = "t1"
main = "planner"
grace_ms = 2000

[vars]
greeting = "hello-{robot}"

[roles]
core = "core-a"
robot = "sim"

[process.core-a]
role = "core"
binary = "sh"
args = ["-c", "echo core-a starting; sleep 0.2; echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY", stream = "stdout" }

[process.core-b]
role = "core"
binary = "sh"
args = ["-c", "echo core-b up; echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY" }

[process.sim]
role = "robot"
binary = "sh"
args = ["-c", "echo sim $HIPPONAV_ROBOT $HIPPONAV_CLOCK; echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY" }

[process.link]
role = "robot"
binary = "sh"
args = ["-c", "echo link up; echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY" }
after = ["emu"]

[process.emu]
with = "link"
binary = "sh"
args = ["-c", "echo emu up; echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY" }

[process.link.env]
X = "1"

[process.planner]
binary = "sh"
after = ["core", "robot"]
args = ["-c", "echo '{greeting}' >&2; echo '[[0, 5, 4], [6, 3, 2]]' > {out}/final_map.txt; echo planner done"]
"#;

#[test]
fn runs_in_order_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let m = write(dir.path(), "dummy.toml", DUMMY);
    let out = dir.path().join("out");
    let o = launch(&[&m, "--out", out.to_str().unwrap()], LIMIT);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    let at = |s: &str| {
        stdout
            .find(s)
            .unwrap_or_else(|| panic!("{s:?} not in stdout:\n{stdout}"))
    };
    assert!(at("[core-a] READY") < at("started planner pid"));
    assert!(at("[launch] core-a ready") < at("started planner pid"));
    assert!(stdout.contains("[sim] sim t1 lockstep"), "{stdout}");
    assert!(stderr.contains("[planner] hello-t1"), "{stderr}");
    assert!(!stdout.contains("core-b") && !stdout.contains("[link]") && !stdout.contains("[emu]"));
    // The final map, aligned.
    assert!(stdout.contains("  0 | 0 5 4\n  1 | 6 3 2\n"), "{stdout}");
    assert!(stdout.contains("launch.json"), "{stdout}");

    let r = read_json(&out.join("launch.json"));
    assert_eq!(r["success"], true);
    assert_eq!(r["finished"], true);
    assert_eq!(r["outcome"]["kind"], "main-exited");
    assert_eq!(r["outcome"]["code"], 0);
    let names: Vec<&str> = r["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["core-a", "sim", "planner"]);
    let mut pids: Vec<u64> = r["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["pids"][0].as_u64().unwrap())
        .collect();
    pids.sort();
    pids.dedup();
    assert_eq!(pids.len(), 3, "distinct pids: {r:#}");
    // Non-main processes were stopped by the launcher, and are gone.
    for name in ["core-a", "sim"] {
        let p = proc(&r, name);
        assert_eq!(p["exits"][0]["requested"], true, "{name}");
        assert!(
            !alive(p["pids"][0].as_u64().unwrap() as u32),
            "{name} still alive"
        );
    }
}

#[test]
fn set_swaps_roles_and_companions() {
    let dir = tempfile::tempdir().unwrap();
    let m = write(dir.path(), "dummy.toml", DUMMY);
    let out = dir.path().join("out");
    let o = launch(
        &[
            &m,
            "--out",
            out.to_str().unwrap(),
            "--set",
            "core=core-b",
            "--set",
            "robot=link",
            "--set",
            "robot_id=t2",
        ],
        LIMIT,
    );
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(
        stdout.contains("[core-b] core-b up")
            && stdout.contains("[link] link up")
            && stdout.contains("[emu] emu up")
    );
    assert!(
        !stdout.contains("[core-a]") && !stdout.contains("[sim]"),
        "{stdout}"
    );
    assert!(stderr.contains("[planner] hello-t2"), "{stderr}");
    let r = read_json(&out.join("launch.json"));
    assert_eq!(r["roles"]["core"], "core-b");
    assert_eq!(r["robot_id"], "t2");
}

#[test]
fn dry_run_starts_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let m = write(dir.path(), "dummy.toml", DUMMY);
    let out = dir.path().join("out");
    let o = launch(&[&m, "--out", out.to_str().unwrap(), "--dry-run"], LIMIT);
    let (stdout, _) = text(&o);
    assert!(o.status.success());
    let order: Vec<&str> = ["  core-a (role core)", "  sim (role robot)", "  planner"].to_vec();
    let mut last = 0;
    for s in order {
        let i = stdout
            .find(s)
            .unwrap_or_else(|| panic!("{s:?} not in {stdout}"));
        assert!(i >= last, "order: {stdout}");
        last = i;
    }
    assert!(stdout.contains("after   : core-a, sim"), "{stdout}");
    assert!(!out.exists(), "dry run must not create the output dir");
}

#[test]
fn errors_name_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let m = write(dir.path(), "dummy.toml", DUMMY);
    let cases: &[(&[&str], &str)] = &[
        (
            &["--set", "core=core-c"],
            "dummy.toml: roles.core: no process \"core-c\" (expected one of: core-a, core-b)",
        ),
        (
            &["--set", "wrold=x"],
            "--set wrold=x: unknown key \"wrold\"",
        ),
        (
            &["--set", "process.planner.binary=no-such-bin-xyz"],
            "process.planner.binary: binary \"no-such-bin-xyz\" not found",
        ),
    ];
    for (args, want) in cases {
        let mut a = vec![m.as_str()];
        a.extend_from_slice(args);
        let o = launch(&a, LIMIT);
        let (_, stderr) = text(&o);
        assert!(!o.status.success());
        assert!(stderr.contains(want), "want {want:?} in:\n{stderr}");
    }
    let bad = write(dir.path(), "cycle.toml", "[process.a]\nbinary = \"sh\"\nafter = [\"b\"]\n[process.b]\nbinary = \"sh\"\nafter = [\"a\"]\n");
    let o = launch(&[&bad], LIMIT);
    assert!(
        text(&o)
            .1
            .contains("cycle.toml: process.a.after: cycle in `after`: a -> b -> a"),
        "{}",
        text(&o).1
    );
    let o = launch(
        &[&dir.path().join("none.toml").display().to_string()],
        LIMIT,
    );
    assert!(
        text(&o).1.contains("none.toml: (file): cannot read"),
        "{}",
        text(&o).1
    );
}

#[test]
fn sigkilled_child_is_restarted_and_main_failure_is_the_exit_code() {
    let dir = tempfile::tempdir().unwrap();
    let flag = dir.path().join("go");
    let text_m = format!(
        r#"
main = "main"
[process.worker]
binary = "sh"
args = ["-c", "echo worker $HIPPONAV_RESTART; echo READY; exec sleep 60"]
ready = {{ kind = "line", pattern = "READY" }}
restart = {{ policy = "on-failure", max = 2, backoff_ms = 20 }}
[process.main]
binary = "sh"
after = ["worker"]
args = ["-c", "while [ ! -e {f} ]; do sleep 0.02; done; exit 4"]
"#,
        f = flag.display()
    );
    let m = write(dir.path(), "k.toml", &text_m);
    let out = dir.path().join("out");
    let child = spawn_launch(&[&m, "--out", out.to_str().unwrap()]);
    let report = out.join("launch.json");
    // Kill the worker once it is up, from outside, like a crash.
    let mut first = 0u32;
    wait_for("worker to be ready", LIMIT, || {
        try_read_json(&report)
            .map(|r| {
                let w = proc(&r, "worker").clone();
                if w["ready_s"].is_number() {
                    first = w["pids"][0].as_u64().unwrap() as u32;
                }
                first != 0
            })
            .unwrap_or(false)
    });
    unsafe { libc::kill(first as i32, libc::SIGKILL) };
    wait_for("worker restart", LIMIT, || {
        try_read_json(&report).is_some_and(|r| {
            proc(&r, "worker")["pids"].as_array().unwrap().len() == 2
                && proc(&r, "worker")["state"] == "ready"
        })
    });
    std::fs::write(&flag, "").unwrap();
    let o = wait_output(child, LIMIT);
    let (stdout, stderr) = text(&o);
    // A failed main is a failure (exit 1) whatever its own code; the code is in the words.
    assert_eq!(
        o.status.code(),
        Some(1),
        "stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    assert!(
        stdout.contains("[worker] worker 0") && stdout.contains("[worker] worker 1"),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!(
            "worker (pid {first}) killed by signal 9 (SIGKILL)"
        )),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l == "failed: main exited with code 4"),
        "{stdout}"
    );
    let r = read_json(&report);
    let w = proc(&r, "worker");
    assert_eq!(w["restarts"], 1);
    assert_eq!(w["exits"][0]["signal"], 9);
    assert_eq!(w["exits"][0]["requested"], false);
    assert_eq!(r["success"], false);
}

#[test]
fn ctrl_c_stops_every_child() {
    let dir = tempfile::tempdir().unwrap();
    let m = write(
        dir.path(),
        "c.toml",
        r#"
main = "m"
[process.a]
binary = "sh"
args = ["-c", "echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY" }
[process.b]
binary = "sh"
# A child of the child: signalling the process group reaches it too.
args = ["-c", "sleep 60 & echo READY; wait"]
ready = { kind = "line", pattern = "READY" }
after = ["a"]
[process.m]
binary = "sh"
args = ["-c", "echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY" }
after = ["b"]
"#,
    );
    let out = dir.path().join("out");
    let child = spawn_launch(&[&m, "--out", out.to_str().unwrap()]);
    let launcher = child.id();
    let report = out.join("launch.json");
    wait_for("all ready", LIMIT, || {
        try_read_json(&report).is_some_and(|r| {
            r["processes"]
                .as_array()
                .unwrap()
                .iter()
                .all(|p| p["state"] == "ready")
        })
    });
    unsafe { libc::kill(launcher as i32, libc::SIGINT) };
    let o = wait_output(child, LIMIT);
    let (stdout, stderr) = text(&o);
    assert_eq!(
        o.status.code(),
        Some(130),
        "stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    assert!(stdout.contains("stop requested"), "{stdout}");
    let r = read_json(&report);
    assert_eq!(r["outcome"]["kind"], "interrupted");
    for p in r["processes"].as_array().unwrap() {
        assert_eq!(p["exits"][0]["requested"], true, "{p:#}");
        assert!(!alive(p["pids"][0].as_u64().unwrap() as u32));
    }
    // The stop order: dependents first.
    let at = |s: &str| {
        stdout
            .find(s)
            .unwrap_or_else(|| panic!("{s:?} not in {stdout}"))
    };
    assert!(
        at("[launch] m (pid") < at("[launch] b (pid")
            && at("[launch] b (pid") < at("[launch] a (pid"),
        "{stdout}"
    );
}

#[test]
fn children_die_with_a_killed_launcher() {
    let dir = tempfile::tempdir().unwrap();
    let m = write(
        dir.path(),
        "d.toml",
        r#"
main = "m"
[process.a]
binary = "sh"
args = ["-c", "echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY" }
[process.m]
binary = "sh"
args = ["-c", "echo READY; exec sleep 60"]
ready = { kind = "line", pattern = "READY" }
after = ["a"]
"#,
    );
    let out = dir.path().join("out");
    let mut child = spawn_launch(&[&m, "--out", out.to_str().unwrap()]);
    let report = out.join("launch.json");
    let mut pids = Vec::new();
    wait_for("all ready", LIMIT, || {
        let Some(r) = try_read_json(&report) else {
            return false;
        };
        let ps = r["processes"].as_array().unwrap();
        if ps.iter().all(|p| p["state"] == "ready") {
            pids = ps
                .iter()
                .map(|p| p["pids"][0].as_u64().unwrap() as u32)
                .collect();
            true
        } else {
            false
        }
    });
    // SIGKILL: no chance for an orderly shutdown; PR_SET_PDEATHSIG stops the children.
    child.kill().unwrap();
    child.wait().unwrap();
    for pid in pids {
        wait_for(
            &format!("child {pid} to die with the launcher"),
            LIMIT,
            || !alive(pid),
        );
    }
}
