//! Starting a process: its command, environment, pipes and log file.
use super::*;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

impl Sup<'_> {
    pub(super) fn spawn(&mut self, i: usize) {
        let plan = self.plan;
        let p = &mut self.procs[i];
        let spec = &p.spec;
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args)
            .envs(spec.env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
            .env("HIPPONAV_PROCESS", &spec.name)
            .env("HIPPONAV_ROBOT", &plan.robot_id)
            .env("HIPPONAV_CLOCK", plan.clock.as_str())
            .env("HIPPONAV_OUT", &plan.out)
            .env("HIPPONAV_ZENOH_LISTEN", plan.zenoh.listen.join(","))
            .env("HIPPONAV_ZENOH_CONNECT", plan.zenoh.connect.join(","))
            .env(
                "HIPPONAV_ZENOH_ALLOW_REMOTE_COMMANDS",
                plan.zenoh.allow_remote_commands.to_string(),
            )
            .env("HIPPONAV_RESTART", p.restarts.to_string())
            .envs(
                plan.bus_prefix
                    .iter()
                    .map(|b| ("HIPPONAV_BUS_PREFIX", b.as_str())),
            )
            .stdin(if spec.early {
                Stdio::piped()
            } else {
                Stdio::null()
            })
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            // Own process group: a terminal Ctrl-C reaches only the launcher,
            // which then stops the children in order; and signalling the group
            // also reaches what a child started (e.g. `sh -c`).
            .process_group(0);
        // SAFETY: prctl is async-signal-safe; it only sets a flag on the child.
        // If the launcher dies (even by SIGKILL) the child gets SIGTERM instead
        // of running on as an orphan.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(
                    libc::PR_SET_PDEATHSIG,
                    libc::SIGTERM as libc::c_ulong,
                    0,
                    0,
                    0,
                );
                Ok(())
            });
        }
        if let Some(s) = spec.placement.sched {
            cmd.env(crate::placement::SCHED_ENV, s.to_string());
        }
        if !spec.placement.is_default() {
            // SAFETY: the closure makes two syscalls on the child and allocates
            // nothing (its CPU set was built here, before the fork).
            unsafe {
                cmd.pre_exec(spec.placement.pre_exec());
            }
        }
        if spec.early {
            cmd.env(crate::service::START_GATE_ENV, "stdin");
        }
        // Output goes through pipes into log files: never colour codes.
        cmd.env("NO_COLOR", "1");
        let name = spec.name.clone();
        if p.log.is_none() {
            if let Some(d) = &self.log_dir {
                let path = d.join(format!("{name}.log"));
                match std::fs::File::create(&path) {
                    Ok(f) => p.log = Some((path, f)),
                    Err(e) => tracing::warn!("{}: {e}", path.display()),
                }
            }
        }
        match cmd.spawn() {
            Ok(mut child) => {
                if let Some((_, f)) = p.log.as_mut() {
                    let _ = writeln!(
                        f,
                        "--- {} pid {} (hipponav launch: {})",
                        if p.restarts == 0 {
                            "started".to_string()
                        } else {
                            format!("restart {}", p.restarts)
                        },
                        child.id(),
                        p.spec.program.display()
                    );
                }
                p.gen += 1;
                p.pid = child.id();
                p.pids.push(p.pid);
                p.started = Instant::now();
                p.last_beat = None;
                p.exit = None;
                p.stop_requested = false;
                p.term_sent = None;
                p.kill_sent = false;
                p.open_pipes = 0;
                let (gen, pid) = (p.gen, p.pid);
                p.quiet = Default::default();
                let log = || p.log.as_ref().and_then(|(_, f)| f.try_clone().ok());
                let mut readers = Vec::new();
                if let Some(out) = child.stdout.take() {
                    readers.push((Box::new(out) as Reader, Stream::Stdout, log()));
                }
                if let Some(err) = child.stderr.take() {
                    readers.push((Box::new(err) as Reader, Stream::Stderr, log()));
                }
                for (pipe, stream, log) in readers {
                    p.open_pipes += 1;
                    let to = Lines {
                        idx: i,
                        gen,
                        stream,
                        log,
                        quiet: p.quiet.clone(),
                        tx: self.tx.clone(),
                    };
                    pipe_reader(pipe, to);
                }
                p.gate = child.stdin.take();
                p.child = Some(child);
                p.state = if p.gate.is_some() {
                    State::Gated
                } else {
                    State::Starting
                };
                let restarts = p.restarts;
                let ready = p.spec.ready.clone();
                self.dirty = true;
                let what = if restarts == 0 {
                    "started".to_string()
                } else {
                    format!("restarted (restart {restarts})")
                };
                let gated = self.procs[i].state == State::Gated;
                let placed = &self.procs[i].spec.placement;
                let placed = if placed.is_default() {
                    String::new()
                } else {
                    format!(" ({placed})")
                };
                self.status(format!(
                    "{what} {name} pid {pid}{placed}{}",
                    if gated { " (at its start gate)" } else { "" }
                ));
                if ready == Readiness::Started && !gated {
                    self.mark_ready(i);
                }
            }
            Err(e) => {
                let why = if spec.placement.is_default() {
                    format!("cannot start {}: {e}", spec.program.display())
                } else {
                    format!(
                        "cannot start {} with {}: {e}",
                        spec.program.display(),
                        spec.placement
                    )
                };
                p.state = State::Failed;
                self.dirty = true;
                self.status(format!("{name}: {why}"));
                self.begin_shutdown(Outcome::ProcessFailed { process: name, why });
            }
        }
    }

    /// Open the start gate of a process spawned early: its `after` is ready.
    pub(super) fn release(&mut self, i: usize) {
        let p = &mut self.procs[i];
        if let Some(mut gate) = p.gate.take() {
            // A child that died at the gate fails the write; its exit is handled as
            // any other.
            let _ = gate.write_all(b"go\n");
        }
        p.state = State::Starting;
        // Readiness timeouts count from here.
        p.started = Instant::now();
        self.dirty = true;
        let name = p.spec.name.clone();
        let ready = p.spec.ready.clone();
        self.status(format!("released {name} from its start gate"));
        if ready == Readiness::Started {
            self.mark_ready(i);
        }
    }
}

pub(super) fn signal_group(pid: u32, sig: i32) {
    if pid == 0 {
        return;
    }
    // The child leads its own process group (process_group(0)), so -pid is the
    // group: reaches `sh -c` children too. Fall back to the pid alone.
    unsafe {
        if libc::kill(-(pid as libc::pid_t), sig) != 0 {
            libc::kill(pid as libc::pid_t, sig);
        }
    }
}

/// Scheduling `policy` (SCHED_IDLE for `background` processes once ready,
/// SCHED_OTHER again when they are stopped) for every thread of `pid`; threads
/// it starts later inherit it. Returns how many threads were set.
pub(super) fn set_policy(pid: u32, policy: libc::c_int) -> std::io::Result<usize> {
    let mut n = 0;
    for t in std::fs::read_dir(format!("/proc/{pid}/task"))? {
        let Some(tid) = t?.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        if set_thread_policy(tid, policy) {
            n += 1;
        } else {
            let e = std::io::Error::last_os_error();
            // A thread that ended meanwhile is fine; anything else is reported.
            if e.raw_os_error() != Some(libc::ESRCH) {
                return Err(e);
            }
        }
    }
    Ok(n)
}

/// One thread's scheduling policy (`tid` 0: the calling thread); false with
/// errno set.
fn set_thread_policy(tid: i32, policy: libc::c_int) -> bool {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on a thread id; param outlives the call.
    unsafe { libc::sched_setscheduler(tid, policy, &param) == 0 }
}

/// A child's stdout or stderr.
type Reader = Box<dyn Read + Send>;

/// Where a pipe reader's lines go.
struct Lines {
    idx: usize,
    gen: u32,
    stream: Stream,
    /// The process's log file (a handle of its own, sharing the offset).
    log: Option<std::fs::File>,
    quiet: Arc<AtomicBool>,
    tx: Sender<Event>,
}

/// One thread per pipe. Until the process is ready (or when the sink shows
/// every line) each line goes to the supervisor, which logs it and watches
/// for readiness lines. Once quiet, the thread writes the lines to the log
/// file itself and passes on only notable ones, under SCHED_IDLE: a child's
/// log line no longer wakes the supervisor, which then preempted the writer
/// (the planner logs every iteration; docs/NOTES.md, "Seventh round").
fn pipe_reader(pipe: Reader, mut to: Lines) {
    std::thread::spawn(move || {
        let mut r = BufReader::new(pipe);
        let mut buf = Vec::new();
        let mut idle = false;
        loop {
            buf.clear();
            match r.read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    while buf.last().is_some_and(|b| *b == b'\n' || *b == b'\r') {
                        buf.pop();
                    }
                    let text = String::from_utf8_lossy(&buf).into_owned();
                    let quiet = to.quiet.load(Ordering::Relaxed);
                    if quiet && !idle {
                        idle = true;
                        // On failure the thread just keeps its policy.
                        set_thread_policy(0, libc::SCHED_IDLE);
                    }
                    let logged = quiet && to.log.is_some();
                    if logged {
                        if let Some(f) = to.log.as_mut() {
                            let _ = writeln!(f, "{text}");
                        }
                        if !is_notable_line(to.stream, &text) {
                            continue;
                        }
                    }
                    let line = Event::Line {
                        idx: to.idx,
                        gen: to.gen,
                        stream: to.stream,
                        text,
                        logged,
                    };
                    if to.tx.send(line).is_err() {
                        return;
                    }
                }
            }
        }
        let _ = to.tx.send(Event::Eof {
            idx: to.idx,
            gen: to.gen,
        });
    });
}
