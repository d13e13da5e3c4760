use super::*;
use crate::manifest::{BinSearch, Manifest};

fn plan(text: &str) -> Plan {
    let m = Manifest::parse(text, Path::new("test.toml")).unwrap();
    m.resolve(Some(Path::new("/tmp")), &BinSearch::default())
        .unwrap()
}

fn run_plan(p: &Plan) -> (Report, Vec<String>) {
    let sink = MemSink::default();
    let opts = Options::new(Arc::new(AtomicBool::new(false)), Box::new(sink.clone()));
    let r = run(p, opts).unwrap();
    (r, sink.lines())
}

fn pos(lines: &[String], needle: &str) -> usize {
    lines
        .iter()
        .position(|l| l.contains(needle))
        .unwrap_or_else(|| panic!("no line with {needle:?} in {lines:#?}"))
}

#[test]
fn starts_in_order_after_readiness_and_ends_with_main() {
    let p = plan(
        r#"
main = "c"
grace_ms = 2000
[process.a]
binary = "sh"
args = ["-c", "echo a-up; sleep 0.2; echo READY; exec sleep 30"]
ready = { kind = "line", pattern = "READY", stream = "stdout" }
[process.b]
binary = "sh"
args = ["-c", "echo b-up; exec sleep 30"]
after = ["a"]
# Ready on its line: with `none`, c could start (and print) before b's echo arrives.
ready = { kind = "line", pattern = "b-up" }
[process.c]
binary = "sh"
args = ["-c", "echo c-up $HIPPONAV_PROCESS $HIPPONAV_ROBOT; exit 0"]
after = ["b"]
"#,
    );
    let (r, lines) = run_plan(&p);
    assert!(r.success, "{lines:#?}");
    assert_eq!(
        r.outcome,
        Some(Outcome::MainExited {
            code: Some(0),
            signal: None
        })
    );
    assert!(pos(&lines, "[a] READY") < pos(&lines, "started b pid"));
    assert!(pos(&lines, "[b] b-up") < pos(&lines, "[c] c-up c r1"));
    // b and a were stopped by SIGTERM (sleep dies of it), dependents first.
    assert!(pos(&lines, "b (pid") < pos(&lines, "a (pid"), "{lines:#?}");
    for name in ["a", "b"] {
        let e = &r.process(name).unwrap().exits[0];
        assert_eq!(
            (e.signal, e.requested),
            (Some(libc::SIGTERM), true),
            "{name}"
        );
    }
    let pids: std::collections::BTreeSet<u32> = r.processes.iter().map(|p| p.pids[0]).collect();
    assert_eq!(pids.len(), 3);
    // wait4's accounting of each exited process: some memory, no absurd CPU.
    for p in &r.processes {
        let e = &p.exits[0];
        assert!(
            e.peak_rss_kb.is_some_and(|kb| kb > 100),
            "{}: {e:?}",
            p.name
        );
        assert!(
            e.cpu_s.is_some_and(|s| (0.0..5.0).contains(&s)),
            "{}: {e:?}",
            p.name
        );
    }
}

#[test]
fn crashed_process_is_restarted_and_sigkill_counts() {
    let dir = tempfile::tempdir().unwrap();
    let marker = dir.path().join("crashed-once");
    let second = dir.path().join("second-up");
    let text = format!(
        r#"
main = "m"
[process.flaky]
binary = "sh"
# First run: kill itself with SIGKILL; second run: stay up.
args = ["-c", "if [ -e {m} ]; then echo second; touch {s}; exec sleep 30; else touch {m}; kill -9 $$; fi"]
restart = {{ policy = "on-failure", max = 2, backoff_ms = 50 }}
[process.m]
binary = "sh"
args = ["-c", "while [ ! -e {s} ]; do sleep 0.02; done; exit 0"]
"#,
        m = marker.display(),
        s = second.display()
    );
    let (r, lines) = run_plan(&plan(&text));
    assert!(r.success, "{lines:#?}");
    let f = r.process("flaky").unwrap();
    assert_eq!(f.restarts, 1, "{lines:#?}");
    assert_eq!(f.pids.len(), 2);
    assert_eq!(f.exits[0].signal, Some(libc::SIGKILL));
    assert!(!f.exits[0].requested);
    assert!(lines.iter().any(|l| l == "[flaky] second"), "{lines:#?}");
    assert!(lines
        .iter()
        .any(|l| l.contains("restarting flaky in 50 ms (restart 1 of at most 2)")));
}

#[test]
fn failure_without_restarts_fails_the_run() {
    let (r, lines) = run_plan(&plan(
        r#"
main = "m"
grace_ms = 500
[process.bad]
binary = "sh"
args = ["-c", "echo oops >&2; exit 3"]
restart = { policy = "on-failure", max = 1, backoff_ms = 10 }
[process.m]
binary = "sh"
args = ["-c", "exec sleep 30"]
"#,
    ));
    assert!(!r.success);
    assert_eq!(
        r.outcome,
        Some(Outcome::ProcessFailed {
            process: "bad".into(),
            why: "exited with code 3 (no restarts left after 1)".into()
        })
    );
    assert_eq!(r.exit_code(), 1);
    assert_eq!(lines.iter().filter(|l| *l == "[bad] oops").count(), 2);
    assert_eq!(r.process("m").unwrap().exits[0].signal, Some(libc::SIGTERM));
}

#[test]
fn optional_failure_does_not_end_the_run() {
    let (r, lines) = run_plan(&plan(
        r#"
main = "m"
[process.bridge]
binary = "sh"
args = ["-c", "exit 2"]
optional = true
[process.m]
binary = "sh"
args = ["-c", "sleep 0.3; echo done"]
"#,
    ));
    assert!(r.success, "{lines:#?}");
    assert_eq!(r.process("bridge").unwrap().state, "failed");
    assert!(lines
        .iter()
        .any(|l| l.contains("bridge failed for good; it is optional")));
    assert!(lines.iter().any(|l| l == "[m] done"));
}

#[test]
fn a_failed_optional_dependency_does_not_hold_up_its_dependents() {
    let (r, lines) = run_plan(&plan(
        r#"
main = "m"
[process.viewer]
binary = "sh"
args = ["-c", "exit 78"]
optional = true
before = ["m"]
ready = { kind = "line", pattern = "READY", timeout_ms = 5000 }
[process.m]
binary = "sh"
args = ["-c", "echo done"]
"#,
    ));
    assert!(r.success, "{lines:#?}");
    assert_eq!(r.process("viewer").unwrap().state, "failed");
    assert!(lines.iter().any(|l| l == "[m] done"), "{lines:#?}");
}

#[test]
fn main_exit_code_decides_and_sigkill_after_grace() {
    let (r, lines) = run_plan(&plan(
        r#"
main = "m"
grace_ms = 300
[process.stubborn]
binary = "sh"
args = ["-c", "trap '' TERM; echo READY; while true; do sleep 0.05; done"]
ready = { kind = "line", pattern = "READY" }
[process.m]
binary = "sh"
args = ["-c", "exit 7"]
after = ["stubborn"]
"#,
    ));
    assert_eq!(
        r.outcome,
        Some(Outcome::MainExited {
            code: Some(7),
            signal: None
        })
    );
    assert_eq!(r.exit_code(), 7);
    let s = r.process("stubborn").unwrap();
    assert!(s.killed_after_grace, "{lines:#?}");
    assert_eq!(s.exits[0].signal, Some(libc::SIGKILL));
}

#[test]
fn readiness_timeout_kills_and_fails() {
    let (r, lines) = run_plan(&plan(
        r#"
main = "m"
[process.silent]
binary = "sh"
args = ["-c", "exec sleep 30"]
ready = { kind = "line", pattern = "READY", timeout_ms = 200 }
[process.m]
binary = "sh"
args = ["-c", "exit 0"]
after = ["silent"]
"#,
    ));
    assert!(!r.success);
    assert!(
        lines
            .iter()
            .any(|l| l.contains("silent not ready after 0.2 s")),
        "{lines:#?}"
    );
    assert_eq!(r.process("m").unwrap().state, "not-started");
    assert!(r.process("m").unwrap().pids.is_empty());
}

#[test]
fn status_readiness_times_out_too() {
    // A service that never announces Status ready is killed after timeout_ms, as
    // a silent `line` one (the timeout used to be parsed but not enforced).
    let p = plan(
        r#"
main = "m"
[process.mute]
binary = "sh"
args = ["-c", "exec sleep 30"]
ready = { kind = "status", timeout_ms = 200 }
[process.m]
binary = "sh"
args = ["-c", "exit 0"]
after = ["mute"]
"#,
    );
    let sink = MemSink::default();
    let mut opts = Options::new(Arc::new(AtomicBool::new(false)), Box::new(sink.clone()));
    // Nothing ever arrives on the status topic.
    opts.status = Some(Box::new(Vec::new));
    let r = run(&p, opts).unwrap();
    let lines = sink.lines();
    assert!(!r.success);
    assert!(
        lines
            .iter()
            .any(|l| l
                .contains("mute not ready after 0.2 s (no Status ready from its pid): killing it")),
        "{lines:#?}"
    );
    assert!(r.process("m").unwrap().pids.is_empty());
}

#[test]
fn status_message_makes_ready() {
    let dir = tempfile::tempdir().unwrap();
    let pidfile = dir.path().join("pid");
    let text = format!(
        r#"
main = "m"
[process.svc]
binary = "sh"
args = ["-c", "echo $$ > {p}.tmp; mv {p}.tmp {p}; exec sleep 30"]
ready = {{ kind = "status", timeout_ms = 20000 }}
[process.m]
binary = "sh"
args = ["-c", "echo main-up"]
after = ["svc"]
"#,
        p = pidfile.display()
    );
    let p = plan(&text);
    let sink = MemSink::default();
    let mut opts = Options::new(Arc::new(AtomicBool::new(false)), Box::new(sink.clone()));
    assert!(run(
        &p,
        Options::new(
            Arc::new(AtomicBool::new(false)),
            Box::new(MemSink::default())
        )
    )
    .is_err());
    let mut polls = 0;
    opts.status = Some(Box::new(move || {
        let Some(pid) = std::fs::read_to_string(&pidfile)
            .ok()
            .and_then(|t| t.trim().parse().ok())
        else {
            return vec![];
        };
        // A stranger's status and a "starting" first: neither makes it ready.
        let mut v = vec![StatusNote {
            service: "x".into(),
            pid: 1,
            state: "ready".into(),
            detail: String::new(),
        }];
        polls += 1;
        let state = if polls > 1 { "ready" } else { "starting" };
        v.push(StatusNote {
            service: "svc".into(),
            pid,
            state: state.into(),
            detail: "topics open".into(),
        });
        v
    }));
    let r = run(&p, opts).unwrap();
    let lines = sink.lines();
    assert!(r.success, "{lines:#?}");
    assert!(pos(&lines, "svc status starting: topics open") < pos(&lines, "svc ready"));
    assert!(pos(&lines, "svc ready") < pos(&lines, "[m] main-up"));
}

#[test]
fn fatal_exit_is_not_restarted() {
    let (r, lines) = run_plan(&plan(&format!(
        r#"
main = "m"
[process.bad]
binary = "sh"
args = ["-c", "exit {}"]
restart = {{ policy = "on-failure", max = 3, backoff_ms = 10 }}
[process.m]
binary = "sh"
args = ["-c", "exec sleep 30"]
"#,
        crate::EXIT_FATAL
    )));
    assert!(!r.success, "{lines:#?}");
    assert_eq!(r.process("bad").unwrap().restarts, 0, "{lines:#?}");
}

/// A process that sent heartbeats and then stops (SIGSTOP) is killed by the
/// watchdog and restarted by its policy.
#[test]
fn watchdog_kills_a_silent_process_and_the_restart_policy_applies() {
    let dir = tempfile::tempdir().unwrap();
    let pidfile = dir.path().join("pid");
    let second = dir.path().join("second");
    let text = format!(
        r#"
main = "m"
watchdog_ms = 300
[process.svc]
binary = "sh"
# First life: stop itself after a while (a hang); second life: stay up.
args = ["-c", "echo $$ > {p}.tmp; mv {p}.tmp {p}; if [ -e {p}.once ]; then touch {s}; exec sleep 30; else touch {p}.once; sleep 0.5; kill -STOP $$; fi"]
restart = {{ policy = "on-failure", max = 2, backoff_ms = 20 }}
[process.m]
binary = "sh"
args = ["-c", "while [ ! -e {s} ]; do sleep 0.02; done; exit 0"]
"#,
        p = pidfile.display(),
        s = second.display()
    );
    let p = plan(&text);
    let sink = MemSink::default();
    let mut opts = Options::new(Arc::new(AtomicBool::new(false)), Box::new(sink.clone()));
    opts.status = Some(Box::new(move || {
        // Heartbeats from whatever pid the process has, unless it is stopped.
        let Some(pid) = std::fs::read_to_string(&pidfile)
            .ok()
            .and_then(|t| t.trim().parse::<u32>().ok())
        else {
            return vec![];
        };
        let stopped = std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .ok()
            .and_then(|s| s.rsplit_once(") ").map(|(_, r)| r.starts_with('T')))
            .unwrap_or(true);
        if stopped {
            return vec![];
        }
        vec![StatusNote {
            service: "svc".into(),
            pid,
            state: "running".into(),
            detail: HEARTBEAT.into(),
        }]
    }));
    let r = run(&p, opts).unwrap();
    let lines = sink.lines();
    assert!(r.success, "{lines:#?}");
    let f = r.process("svc").unwrap();
    assert_eq!(f.hangs, 1, "{lines:#?}");
    assert_eq!(f.restarts, 1, "{lines:#?}");
    assert_eq!(f.exits[0].signal, Some(libc::SIGKILL));
    assert!(
        lines.iter().any(|l| l.contains("hung, killing it")),
        "{lines:#?}"
    );
    assert!(
        !lines.iter().any(|l| l.contains("heartbeat")),
        "heartbeats are not printed: {lines:#?}"
    );
}

#[test]
fn stop_flag_shuts_everything_down() {
    let p = plan(
        r#"
main = "m"
[process.a]
binary = "sh"
args = ["-c", "exec sleep 30"]
[process.m]
binary = "sh"
args = ["-c", "echo READY; exec sleep 30"]
"#,
    );
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let sink = MemSink::default();
    let watcher = sink.clone();
    std::thread::spawn(move || {
        while !watcher.lines().iter().any(|l| l == "[m] READY") {
            std::thread::sleep(Duration::from_millis(5));
        }
        s2.store(true, Ordering::Relaxed);
    });
    let r = run(&p, Options::new(stop, Box::new(sink))).unwrap();
    assert_eq!(r.outcome, Some(Outcome::Interrupted));
    assert_eq!(r.exit_code(), 130);
    assert!(r
        .processes
        .iter()
        .all(|p| p.exits.len() == 1 && p.exits[0].requested));
}

/// `early = true`: spawned at once, beside what it runs after, and held at its
/// start gate (stdin) until that is ready; then it gets the line `go`.
#[test]
fn an_early_process_starts_at_once_and_is_released_when_its_dependencies_are_ready() {
    let p = plan(
        r#"
main = "c"
grace_ms = 2000
[process.a]
binary = "sh"
args = ["-c", "sleep 0.3; echo READY; exec sleep 30"]
ready = { kind = "line", pattern = "READY", stream = "stdout" }
[process.c]
binary = "sh"
args = ["-c", "echo c-up gate=$HIPPONAV_START_GATE; read line; echo c-got $line; exit 0"]
after = ["a"]
early = true
"#,
    );
    let (r, lines) = run_plan(&p);
    assert!(r.success, "{lines:#?}");
    // c runs (and prints) before a is ready, and gets `go` only after.
    assert!(
        pos(&lines, "[c] c-up gate=stdin") < pos(&lines, "[a] READY"),
        "{lines:#?}"
    );
    assert!(pos(&lines, "[a] READY") < pos(&lines, "released c from its start gate"));
    assert!(pos(&lines, "released c") < pos(&lines, "[c] c-got go"));
    assert!(pos(&lines, "(at its start gate)") < pos(&lines, "[a] READY"));
}

/// A run that ends while a process waits at its gate closes the gate: the
/// process reads EOF and exits; nothing waits out the grace period.
#[test]
fn a_gated_process_sees_eof_when_the_run_ends_first() {
    let p = plan(
        r#"
main = "m"
grace_ms = 5000
[process.a]
binary = "sh"
args = ["-c", "exec sleep 30"]
ready = { kind = "line", pattern = "never", timeout_ms = 30000 }
[process.g]
binary = "sh"
args = ["-c", "trap '' TERM; if read line; then echo g-got $line; else echo g-eof; fi"]
after = ["a"]
early = true
[process.m]
binary = "sh"
args = ["-c", "sleep 0.2; exit 0"]
"#,
    );
    let (r, lines) = run_plan(&p);
    assert!(r.success, "{lines:#?}");
    assert!(lines.iter().any(|l| l.contains("[g] g-eof")), "{lines:#?}");
    assert!(!lines.iter().any(|l| l.contains("g-got")), "{lines:#?}");
    assert!(!r.process("g").unwrap().killed_after_grace, "{lines:#?}");
}

/// `background = true`: normal policy while starting, SCHED_IDLE (policy 5 in
/// /proc/PID/stat) once ready, normal again when it is asked to stop, so its
/// shutdown is not starved.
#[test]
fn a_background_process_runs_idle_once_ready_and_stops_at_normal_policy() {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("bg.sh");
    std::fs::write(
        &script,
        r#"pol() { echo "$1 $(cut -d' ' -f41 /proc/$$/stat)"; }
trap 'pol stopping; exit 0' TERM
pol starting
echo READY
sleep 0.3
pol running
while :; do sleep 0.02; done
"#,
    )
    .unwrap();
    let p = plan(&format!(
        r#"
main = "m"
grace_ms = 3000
[process.bg]
binary = "sh"
args = ["{}"]
ready = {{ kind = "line", pattern = "READY", stream = "stdout" }}
background = true
[process.m]
binary = "sh"
args = ["-c", "sleep 0.6; exit 0"]
after = ["bg"]
"#,
        script.display()
    ));
    let (r, lines) = run_plan(&p);
    assert!(r.success, "{lines:#?}");
    let idle = libc::SCHED_IDLE.to_string();
    let other = libc::SCHED_OTHER.to_string();
    pos(&lines, &format!("[bg] starting {other}"));
    pos(&lines, &format!("[bg] running {idle}"));
    pos(&lines, &format!("[bg] stopping {other}"));
    assert!(!r.process("bg").unwrap().killed_after_grace, "{lines:#?}");
}

/// `cpus` and `sched` hold in the child from its first instruction on, for
/// every process it starts too (here `sh` and the `cut` and `grep` it runs), and
/// are in the report. The real-time policy only where this user may use one.
#[test]
fn a_process_runs_on_its_cpus_under_its_policy_from_the_start() {
    use crate::placement::{allowed_cpus, check_sched, Sched};
    let cpu = *allowed_cpus().unwrap().last().unwrap();
    let rt = check_sched(Sched::Fifo(10)).is_ok();
    let (sched, want_policy, want_prio) = if rt {
        ("fifo:10", libc::SCHED_FIFO, 10)
    } else {
        ("batch", libc::SCHED_BATCH, 0)
    };
    let p = plan(&format!(
        r#"
main = "m"
[process.m]
binary = "sh"
args = ["-c", "echo pol $(cut -d' ' -f40,41 /proc/$$/stat); grep Cpus_allowed_list /proc/self/status"]
cpus = "{cpu}"
sched = "{sched}"
"#
    ));
    let (r, lines) = run_plan(&p);
    assert!(r.success, "{lines:#?}");
    pos(&lines, &format!("[m] pol {want_prio} {want_policy}"));
    let allowed = &lines[pos(&lines, "Cpus_allowed_list")];
    assert!(allowed.ends_with(&format!("\t{cpu}")), "{allowed}");
    pos(
        &lines,
        &format!(
            "pid {} (cpus {cpu}, sched {sched})",
            r.process("m").unwrap().pids[0]
        ),
    );
    let m = r.process("m").unwrap();
    assert_eq!(m.cpus.as_deref(), Some(cpu.to_string().as_str()));
    assert_eq!(m.sched.as_deref(), Some(sched));
}

/// A sink that shows only notable lines (the launcher's console without -v).
struct Notable(MemSink);

impl Sink for Notable {
    fn line(&mut self, stream: Stream, text: &str) {
        self.0.line(stream, text)
    }
    fn wants_every_line(&self) -> bool {
        false
    }
}

/// Once a process is ready and the sink does not show every line, its pipe
/// readers write the log file themselves and pass on only warnings and errors:
/// the log is complete and in order, the supervisor sees the notable lines.
#[test]
fn a_ready_process_logs_through_its_readers_and_passes_on_only_notable_lines() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(
        r#"
main = "p"
[process.p]
binary = "sh"
args = ["-c", "echo before; echo READY; sleep 1; i=0; while [ $i -lt 200 ]; do echo line $i >&2; if [ $((i % 50)) -eq 7 ]; then echo \"2026-01-01T00:00:00.000000Z  WARN careful $i\" >&2; fi; i=$((i+1)); done"]
ready = { kind = "line", pattern = "READY", stream = "stdout" }
"#,
    );
    let sink = MemSink::default();
    let mut opts = Options::new(
        Arc::new(AtomicBool::new(false)),
        Box::new(Notable(sink.clone())),
    );
    opts.log_dir = Some(dir.path().to_path_buf());
    let r = run(&p, opts).unwrap();
    let lines = sink.lines();
    assert!(r.success, "{lines:#?}");
    let log = std::fs::read_to_string(dir.path().join("p.log")).unwrap();
    let logged: Vec<&str> = log.lines().filter(|l| !l.starts_with("---")).collect();
    let mut want = vec!["before".to_string(), "READY".to_string()];
    for i in 0..200 {
        want.push(format!("line {i}"));
        if i % 50 == 7 {
            want.push(format!("2026-01-01T00:00:00.000000Z  WARN careful {i}"));
        }
    }
    assert_eq!(logged, want, "{log}");
    // Before readiness every line reached the sink; after it only the warnings.
    let from_p: Vec<&String> = lines.iter().filter(|l| l.starts_with("[p] ")).collect();
    assert!(
        from_p.iter().any(|l| l.as_str() == "[p] READY"),
        "{lines:#?}"
    );
    assert!(
        !from_p.iter().any(|l| l.starts_with("[p] line")),
        "{lines:#?}"
    );
    assert_eq!(
        from_p.iter().filter(|l| l.contains("WARN careful")).count(),
        4,
        "{lines:#?}"
    );
}
