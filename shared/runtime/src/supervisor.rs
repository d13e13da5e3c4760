//! The process supervisor behind `hipponav launch`: starts the processes of a
//! [`Plan`] as separate OS processes in dependency order, waits for each to be
//! ready before starting its dependents, streams their output with a
//! `[name] ` prefix, restarts crashed ones per policy, and shuts everything down
//! (SIGTERM, SIGKILL after the grace period) when the main process finishes, a
//! process fails for good, or the stop flag is raised (Ctrl-C).
//!
//! Everything happens on the calling thread (one loop polling the children and
//! an event channel fed by one reader thread per pipe), so no state is shared.
use crate::manifest::{Plan, ProcSpec, Readiness, RestartPolicy, Stream};
use serde::Serialize;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Where prefixed child output and supervisor status lines go.
pub trait Sink: Send {
    fn line(&mut self, stream: Stream, text: &str);
    /// A line a child printed (default: `[name] text` on the same stream).
    fn child_line(&mut self, process: &str, stream: Stream, text: &str) {
        self.line(stream, &format!("[{process}] {text}"));
    }
    /// A line of the supervisor's own (default: `[launch] text` on stdout).
    fn status_line(&mut self, text: &str) {
        self.line(Stream::Stdout, &format!("[launch] {text}"));
    }
}

/// Child stdout → our stdout, child stderr → our stderr, status → stdout.
pub struct StdSink;

impl Sink for StdSink {
    fn line(&mut self, stream: Stream, text: &str) {
        // A closed stdout (e.g. `| head`) must not kill the supervisor: the
        // children still need an orderly shutdown.
        let _ = match stream {
            Stream::Stdout => writeln!(std::io::stdout().lock(), "{text}"),
            Stream::Stderr => writeln!(std::io::stderr().lock(), "{text}"),
        };
    }
}

/// Collects lines in memory (tests).
#[derive(Clone, Default)]
pub struct MemSink(pub Arc<std::sync::Mutex<Vec<(Stream, String)>>>);

impl Sink for MemSink {
    fn line(&mut self, stream: Stream, text: &str) {
        if let Ok(mut v) = self.0.lock() {
            v.push((stream, text.to_string()));
        }
    }
}

impl MemSink {
    pub fn lines(&self) -> Vec<String> {
        self.0
            .lock()
            .map(|v| v.iter().map(|(_, l)| l.clone()).collect())
            .unwrap_or_default()
    }
}

pub struct Options {
    /// Raised by SIGINT/SIGTERM (see [`crate::shutdown::flag`]) or by a test.
    pub stop: Arc<AtomicBool>,
    pub sink: Box<dyn Sink>,
    /// Keep this file (launch.json) up to date on every state change.
    pub report_path: Option<PathBuf>,
    /// Status messages seen since the last call (the launcher subscribes to the
    /// status topic; `runtime` itself stays free of the bus). Needed by
    /// `ready = { kind = "status" }`; without it such a plan is refused.
    pub status: Option<Box<dyn FnMut() -> Vec<StatusNote>>>,
    /// Write each child's output to `<log_dir>/<name>.log` (created if missing).
    pub log_dir: Option<PathBuf>,
}

impl Options {
    pub fn new(stop: Arc<AtomicBool>, sink: Box<dyn Sink>) -> Self {
        Options {
            stop,
            sink,
            report_path: None,
            status: None,
            log_dir: None,
        }
    }
}

/// Exit codes after which a process is not restarted: the same command would
/// fail the same way (see `crate::exit`).
fn permanent_code(code: Option<i32>) -> bool {
    matches!(
        code,
        Some(crate::exit::PERMANENT) | Some(crate::exit::USAGE) | Some(crate::EXIT_FATAL)
    )
}

/// A line that reports an error: `SERVICE: error: ...` (see [`crate::fail`]) or
/// a tracing ERROR line.
pub fn is_error_line(text: &str) -> bool {
    text.contains(": error: ") || text.starts_with("error: ") || log_level(text) == Some("ERROR")
}

/// The level of a tracing fmt line (`2026-01-01T00:00:00.000Z  WARN message`).
pub fn log_level(text: &str) -> Option<&'static str> {
    let mut words = text.split_whitespace();
    let first = words.next()?;
    let level = if first.len() > 10 && first.as_bytes()[4] == b'-' {
        words.next()?
    } else {
        first
    };
    ["ERROR", "WARN", "INFO", "DEBUG", "TRACE"]
        .into_iter()
        .find(|l| *l == level)
}
/// `Status::detail` of a liveness heartbeat (see `bus::heartbeat`).
pub const HEARTBEAT: &str = "heartbeat";

/// One Status message as the supervisor needs it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusNote {
    pub service: String,
    pub pid: u32,
    /// `starting`, `ready`, `running`, `done`, `failed`, `stopping`.
    pub state: String,
    pub detail: String,
}

/// How the run ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Outcome {
    /// The main process exited; code 0 is success.
    MainExited {
        code: Option<i32>,
        signal: Option<i32>,
    },
    /// A process failed with no restarts left (or could not be started).
    ProcessFailed { process: String, why: String },
    /// Ctrl-C / SIGTERM to the launcher.
    Interrupted,
    /// No main process declared and every process exited.
    AllExited,
}

#[derive(Debug, Clone, Serialize)]
pub struct ExitRecord {
    pub pid: u32,
    pub code: Option<i32>,
    pub signal: Option<i32>,
    /// Seconds since the launch started.
    pub at_s: f64,
    /// The supervisor had asked it to stop (shutdown, readiness timeout).
    pub requested: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct ProcReport {
    pub name: String,
    pub role: Option<String>,
    pub program: String,
    pub args: Vec<String>,
    /// Every pid it had, in order (restarts add one each).
    pub pids: Vec<u32>,
    pub restarts: u32,
    /// Seconds from launch start until first ready.
    pub ready_s: Option<f64>,
    pub state: String,
    pub exits: Vec<ExitRecord>,
    /// Needed SIGKILL after the grace period at shutdown.
    pub killed_after_grace: bool,
    /// The last error line it printed (see [`is_error_line`]), for the root cause.
    pub last_error: Option<String>,
    /// Its output, if the launcher kept logs (`<out>/logs/<name>.log`).
    pub log: Option<String>,
    /// Killed by the watchdog (silent on the status topic for `watchdog_ms`).
    pub hangs: u32,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub manifest: String,
    pub robot_id: String,
    pub clock: String,
    pub out: String,
    pub main: Option<String>,
    /// The run's iceoryx2 namespace (`HIPPONAV_BUS_PREFIX` of every process).
    pub bus_prefix: Option<String>,
    pub roles: std::collections::BTreeMap<String, String>,
    pub started_unix_ms: u128,
    pub wall_s: f64,
    pub finished: bool,
    pub success: bool,
    pub outcome: Option<Outcome>,
    pub processes: Vec<ProcReport>,
}

impl Report {
    pub fn process(&self, name: &str) -> Option<&ProcReport> {
        self.processes.iter().find(|p| p.name == name)
    }
    /// Exit code for the launcher: the main's code if it failed, 130 if interrupted, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match &self.outcome {
            Some(Outcome::MainExited { code: Some(0), .. }) | Some(Outcome::AllExited) => 0,
            Some(Outcome::MainExited { code: Some(c), .. }) => *c,
            Some(Outcome::Interrupted) => 130,
            _ => 1,
        }
    }
    pub fn describe(&self) -> String {
        match &self.outcome {
            None => "still running".into(),
            Some(Outcome::MainExited { code, signal }) => {
                let main = self.main.as_deref().unwrap_or("main");
                format!("{main} {}", describe_exit(*code, *signal))
            }
            Some(Outcome::ProcessFailed { process, why }) => format!("{process} failed: {why}"),
            Some(Outcome::Interrupted) => "interrupted".into(),
            Some(Outcome::AllExited) => "all processes exited".into(),
        }
    }
}

pub fn describe_exit(code: Option<i32>, signal: Option<i32>) -> String {
    match (code, signal) {
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(s)) => format!("killed by signal {s} ({})", signal_name(s)),
        _ => "exited".into(),
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGTERM => "SIGTERM",
        _ => "signal",
    }
}

enum Event {
    Line {
        idx: usize,
        gen: u32,
        stream: Stream,
        text: String,
    },
    Eof {
        idx: usize,
        gen: u32,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Not started yet (dependencies not ready).
    Waiting,
    /// Running, not ready yet.
    Starting,
    Ready,
    /// Crashed; restart at the instant.
    Backoff(Instant),
    /// Exited and will not be restarted (fine).
    Exited,
    /// Exited and will not be restarted (run failed or shutting down).
    Failed,
    /// Never started because the run ended first.
    NotStarted,
}

impl State {
    fn label(self) -> &'static str {
        match self {
            State::Waiting => "waiting",
            State::Starting => "starting",
            State::Ready => "ready",
            State::Backoff(_) => "restarting",
            State::Exited => "exited",
            State::Failed => "failed",
            State::NotStarted => "not-started",
        }
    }
}

struct Proc {
    spec: ProcSpec,
    state: State,
    child: Option<Child>,
    pid: u32,
    gen: u32,
    started: Instant,
    /// Pipes still open of the current instance.
    open_pipes: u8,
    /// try_wait saw the exit; finalized once the pipes drain (so the last lines
    /// are printed before "exited") or after a short wait.
    exit: Option<(ExitStatus, Instant)>,
    /// We asked it to stop (SIGTERM at shutdown, SIGKILL at readiness timeout).
    stop_requested: bool,
    term_sent: Option<Instant>,
    kill_sent: bool,
    restarts: u32,
    pids: Vec<u32>,
    exits: Vec<ExitRecord>,
    ready_s: Option<f64>,
    killed_after_grace: bool,
    /// Was ready at least once (a dependency that exited cleanly after being
    /// ready, e.g. a setup job, still counts as satisfied).
    ever_ready: bool,
    last_error: Option<String>,
    /// `<log_dir>/<name>.log`, opened at the first start, appended across restarts.
    log: Option<(PathBuf, std::fs::File)>,
    /// Last status message (heartbeat or other) from the current instance.
    last_beat: Option<Instant>,
    hangs: u32,
}

struct Sup<'a> {
    plan: &'a Plan,
    procs: Vec<Proc>,
    t0: Instant,
    started_unix_ms: u128,
    sink: Box<dyn Sink>,
    tx: Sender<Event>,
    outcome: Option<Outcome>,
    report_path: Option<PathBuf>,
    dirty: bool,
    status: Option<Box<dyn FnMut() -> Vec<StatusNote>>>,
    /// Last state shown per pid (print changes only, not heartbeats).
    shown_status: std::collections::HashMap<u32, String>,
    log_dir: Option<PathBuf>,
}

/// Run the plan to the end. Errors are only for the supervisor itself (e.g. the
/// report file cannot be written); failures of the run are in the report.
pub fn run(plan: &Plan, opts: Options) -> anyhow::Result<Report> {
    if opts.status.is_none() {
        if let Some(p) = plan
            .processes
            .iter()
            .find(|p| matches!(p.ready, Readiness::Status { .. }))
        {
            anyhow::bail!(
                "process {}: ready = {{ kind = \"status\" }} needs the status topic, which this launcher cannot watch",
                p.name
            );
        }
    }
    let (tx, rx) = mpsc::channel();
    let now = Instant::now();
    let procs = plan
        .processes
        .iter()
        .map(|spec| Proc {
            spec: spec.clone(),
            state: State::Waiting,
            child: None,
            pid: 0,
            gen: 0,
            started: now,
            open_pipes: 0,
            exit: None,
            stop_requested: false,
            term_sent: None,
            kill_sent: false,
            restarts: 0,
            pids: Vec::new(),
            exits: Vec::new(),
            ready_s: None,
            killed_after_grace: false,
            ever_ready: false,
            last_error: None,
            log: None,
            last_beat: None,
            hangs: 0,
        })
        .collect();
    let mut sup = Sup {
        plan,
        procs,
        t0: now,
        started_unix_ms: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_millis())
            .unwrap_or(0),
        sink: opts.sink,
        tx,
        outcome: None,
        report_path: opts.report_path,
        dirty: true,
        status: opts.status,
        shown_status: Default::default(),
        log_dir: opts.log_dir,
    };
    if let Some(d) = &sup.log_dir {
        use anyhow::Context;
        std::fs::create_dir_all(d)
            .with_context(|| format!("creating log directory {}", d.display()))?;
    }
    sup.main_loop(&rx, &opts.stop);
    let report = sup.report(true);
    sup.write_report(&report)?;
    Ok(report)
}

impl Sup<'_> {
    fn status(&mut self, text: String) {
        self.sink.status_line(&text);
    }

    fn secs(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    fn is_main(&self, i: usize) -> bool {
        self.plan.main.as_deref() == Some(self.procs[i].spec.name.as_str())
    }

    fn main_loop(&mut self, rx: &Receiver<Event>, stop: &AtomicBool) {
        loop {
            // 1. Output and pipe closures.
            match rx.recv_timeout(Duration::from_millis(10)) {
                Ok(ev) => self.event(ev),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {}
            }
            while let Ok(ev) = rx.try_recv() {
                self.event(ev);
            }
            self.poll_status();
            // 2. Ctrl-C.
            if stop.load(Ordering::Relaxed) && self.outcome.is_none() {
                self.status("stop requested: shutting down".into());
                self.begin_shutdown(Outcome::Interrupted);
            }
            // 3. Exits.
            let now = Instant::now();
            for i in 0..self.procs.len() {
                self.poll_exit(i, now);
            }
            // 4. Readiness by delay / timeout; hangs.
            for i in 0..self.procs.len() {
                self.check_ready_timers(i, now);
                self.check_watchdog(i, now);
            }
            if self.outcome.is_none() {
                // 5. Restarts due.
                for i in 0..self.procs.len() {
                    if let State::Backoff(at) = self.procs[i].state {
                        if now >= at {
                            self.spawn(i);
                        }
                    }
                }
                // 6. Start what can start.
                for i in 0..self.procs.len() {
                    if self.procs[i].state == State::Waiting && self.deps_ready(i) {
                        self.spawn(i);
                    }
                }
                if self.plan.main.is_none()
                    && self
                        .procs
                        .iter()
                        .all(|p| matches!(p.state, State::Exited | State::Failed))
                {
                    self.outcome = Some(Outcome::AllExited);
                }
            }
            if self.outcome.is_some() {
                // 7. Shutdown: dependents first, then what they depended on.
                self.drive_shutdown(now);
                if self.procs.iter().all(|p| p.child.is_none()) {
                    self.dirty = true;
                    break;
                }
            }
            if self.dirty {
                self.dirty = false;
                let r = self.report(false);
                if let Err(e) = self.write_report(&r) {
                    tracing::warn!("{e:#}");
                }
            }
        }
        // Drain what the last children printed.
        while let Ok(ev) = rx.try_recv() {
            self.event(ev);
        }
    }

    fn event(&mut self, ev: Event) {
        match ev {
            Event::Line {
                idx,
                gen,
                stream,
                text,
            } => {
                let p = &mut self.procs[idx];
                if let Some((_, f)) = p.log.as_mut() {
                    let _ = writeln!(f, "{text}");
                }
                if stream == Stream::Stderr && is_error_line(&text) {
                    p.last_error = Some(text.clone());
                }
                self.sink.child_line(&p.spec.name, stream, &text);
                let p = &self.procs[idx];
                if gen == p.gen && p.state == State::Starting {
                    if let Readiness::Line {
                        pattern,
                        stream: want,
                        ..
                    } = &p.spec.ready
                    {
                        if want.is_none_or(|w| w == stream) && text.contains(pattern.as_str()) {
                            self.mark_ready(idx);
                        }
                    }
                }
            }
            Event::Eof { idx, gen } => {
                let p = &mut self.procs[idx];
                if gen == p.gen {
                    p.open_pipes = p.open_pipes.saturating_sub(1);
                }
            }
        }
    }

    fn poll_status(&mut self) {
        let Some(probe) = self.status.as_mut() else {
            return;
        };
        for note in probe() {
            let Some(i) = self
                .procs
                .iter()
                .position(|p| p.child.is_some() && p.pid == note.pid)
            else {
                continue;
            };
            self.procs[i].last_beat = Some(Instant::now());
            // Heartbeats prove liveness only: not shown, not readiness.
            if note.detail == HEARTBEAT {
                continue;
            }
            if self.shown_status.get(&note.pid) != Some(&note.state) {
                self.shown_status.insert(note.pid, note.state.clone());
                let name = self.procs[i].spec.name.clone();
                self.status(format!("{name} status {}: {}", note.state, note.detail));
            }
            let p = &self.procs[i];
            if p.state == State::Starting
                && matches!(p.spec.ready, Readiness::Status { .. })
                && (note.state == "ready" || note.state == "running")
            {
                self.mark_ready(i);
            }
        }
    }

    fn mark_ready(&mut self, i: usize) {
        let t = self.secs();
        let p = &mut self.procs[i];
        p.state = State::Ready;
        p.ever_ready = true;
        let since = p.started.elapsed().as_secs_f64();
        if p.ready_s.is_none() {
            p.ready_s = Some(t);
        }
        let name = p.spec.name.clone();
        self.dirty = true;
        self.status(format!("{name} ready ({since:.2} s after start)"));
    }

    fn deps_ready(&self, i: usize) -> bool {
        self.procs[i].spec.after.iter().all(|dep| {
            self.procs
                .iter()
                .find(|p| &p.spec.name == dep)
                .is_some_and(|p| {
                    p.state == State::Ready || (p.state == State::Exited && p.ever_ready)
                })
        })
    }

    fn spawn(&mut self, i: usize) {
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
            .stdin(Stdio::null())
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
                if let Some(out) = child.stdout.take() {
                    p.open_pipes += 1;
                    pipe_reader(out, i, gen, Stream::Stdout, self.tx.clone());
                }
                if let Some(err) = child.stderr.take() {
                    p.open_pipes += 1;
                    pipe_reader(err, i, gen, Stream::Stderr, self.tx.clone());
                }
                p.child = Some(child);
                p.state = State::Starting;
                let restarts = p.restarts;
                let ready = p.spec.ready.clone();
                self.dirty = true;
                let what = if restarts == 0 {
                    "started".to_string()
                } else {
                    format!("restarted (restart {restarts})")
                };
                self.status(format!("{what} {name} pid {pid}"));
                if ready == Readiness::Started {
                    self.mark_ready(i);
                }
            }
            Err(e) => {
                let why = format!("cannot start {}: {e}", spec.program.display());
                p.state = State::Failed;
                self.dirty = true;
                self.status(format!("{name}: {why}"));
                self.begin_shutdown(Outcome::ProcessFailed { process: name, why });
            }
        }
    }

    /// A process that sent status messages (heartbeats) and then went silent for the
    /// watchdog period is hung (SIGSTOP, a stuck loop): SIGKILL, then the exit is
    /// handled like any crash (restart policy).
    fn check_watchdog(&mut self, i: usize, now: Instant) {
        let Some(limit) = self.plan.watchdog else {
            return;
        };
        let p = &self.procs[i];
        if p.child.is_none() || p.exit.is_some() || p.stop_requested || self.outcome.is_some() {
            return;
        }
        let Some(beat) = p.last_beat else { return };
        let silent = now.duration_since(beat);
        if silent < limit {
            return;
        }
        let (name, pid) = (p.spec.name.clone(), p.pid);
        self.status(format!(
            "{name} (pid {pid}) silent for {} ms (watchdog {} ms): hung, killing it",
            silent.as_millis(),
            limit.as_millis()
        ));
        let p = &mut self.procs[i];
        p.last_beat = None;
        p.hangs += 1;
        self.dirty = true;
        signal_group(pid, libc::SIGKILL);
    }

    fn check_ready_timers(&mut self, i: usize, now: Instant) {
        let p = &self.procs[i];
        if p.state != State::Starting || p.exit.is_some() || p.stop_requested {
            return;
        }
        let elapsed = now.duration_since(p.started);
        match p.spec.ready.clone() {
            Readiness::Delay(d) if elapsed >= d => self.mark_ready(i),
            Readiness::Line {
                pattern, timeout, ..
            } if elapsed >= timeout => {
                self.ready_timed_out(i, timeout, &format!("no line containing {pattern:?}"))
            }
            Readiness::Status { timeout } if elapsed >= timeout => {
                self.ready_timed_out(i, timeout, "no Status ready from its pid")
            }
            _ => {}
        }
    }

    fn ready_timed_out(&mut self, i: usize, timeout: Duration, what: &str) {
        let name = self.procs[i].spec.name.clone();
        self.status(format!(
            "{name} not ready after {:.1} s ({what}): killing it",
            timeout.as_secs_f64()
        ));
        let p = &mut self.procs[i];
        p.stop_requested = true;
        p.kill_sent = true;
        signal_group(p.pid, libc::SIGKILL);
    }

    fn poll_exit(&mut self, i: usize, now: Instant) {
        let p = &mut self.procs[i];
        let Some(child) = p.child.as_mut() else {
            return;
        };
        if p.exit.is_none() {
            match child.try_wait() {
                Ok(Some(st)) => p.exit = Some((st, now)),
                Ok(None) => return,
                Err(e) => {
                    tracing::warn!(process = %p.spec.name, "wait failed: {e}");
                    return;
                }
            }
        }
        let Some((st, at)) = p.exit else { return };
        // Let the pipes drain so the last lines come before "exited"; a
        // grandchild holding the pipe open must not hold us up for long.
        if p.open_pipes > 0 && now.duration_since(at) < Duration::from_millis(300) {
            return;
        }
        self.finalize_exit(i, st);
    }

    fn finalize_exit(&mut self, i: usize, st: ExitStatus) {
        let at_s = self.secs();
        let shutting_down = self.outcome.is_some();
        let is_main = self.is_main(i);
        let p = &mut self.procs[i];
        p.child = None;
        p.exit = None;
        let (code, signal) = (st.code(), st.signal());
        let requested = p.stop_requested;
        p.exits.push(ExitRecord {
            pid: p.pid,
            code,
            signal,
            at_s,
            requested,
        });
        let name = p.spec.name.clone();
        let pid = p.pid;
        let failed = code != Some(0);
        self.dirty = true;
        let note = if requested {
            " (asked to stop)"
        } else if is_main && code == Some(crate::exit::UNACHIEVABLE) {
            " (goal unachievable)"
        } else {
            ""
        };
        self.status(format!(
            "{name} (pid {pid}) {}{note}",
            describe_exit(code, signal)
        ));
        let p = &mut self.procs[i];
        if shutting_down {
            p.state = if failed && !requested {
                State::Failed
            } else {
                State::Exited
            };
            return;
        }
        // A permanent failure (exit 78 / 64, or EXIT_FATAL: state lost or result
        // wrong) would only repeat itself, and a main that reports the goal
        // unachievable (exit 2) has a result.
        let permanent = permanent_code(code);
        let result = is_main && code == Some(crate::exit::UNACHIEVABLE);
        let wants_restart = !permanent
            && !result
            && match p.spec.restart.policy {
                RestartPolicy::Never => false,
                RestartPolicy::OnFailure => failed,
                // A main that finished fine ends the run; it is not restarted.
                RestartPolicy::Always => failed || !is_main,
            };
        if permanent && p.spec.restart.policy != RestartPolicy::Never {
            self.status(format!(
                "{name} failed permanently (exit {}): not restarting it",
                code.unwrap_or(0)
            ));
        }
        let p = &mut self.procs[i];
        if wants_restart && p.restarts < p.spec.restart.max {
            p.restarts += 1;
            let delay = p.spec.restart.delay(p.restarts);
            p.state = State::Backoff(Instant::now() + delay);
            let (n, max) = (p.restarts, p.spec.restart.max);
            self.status(format!(
                "restarting {name} in {} ms (restart {n} of at most {max})",
                delay.as_millis()
            ));
            return;
        }
        if is_main {
            p.state = if failed { State::Failed } else { State::Exited };
            self.begin_shutdown(Outcome::MainExited { code, signal });
        } else if failed && p.spec.optional {
            p.state = State::Failed;
            self.status(format!(
                "{name} failed for good; it is optional, the run goes on"
            ));
        } else if failed {
            p.state = State::Failed;
            let why = if wants_restart {
                format!(
                    "{} (no restarts left after {})",
                    describe_exit(code, signal),
                    p.restarts
                )
            } else if permanent {
                format!(
                    "{} (permanent failure, not restarted)",
                    describe_exit(code, signal)
                )
            } else {
                describe_exit(code, signal)
            };
            self.begin_shutdown(Outcome::ProcessFailed { process: name, why });
        } else {
            p.state = State::Exited;
        }
    }

    fn begin_shutdown(&mut self, outcome: Outcome) {
        if self.outcome.is_some() {
            return;
        }
        self.outcome = Some(outcome);
        self.dirty = true;
        for p in &mut self.procs {
            if matches!(p.state, State::Waiting | State::Backoff(_)) {
                p.state = State::NotStarted;
            }
        }
        let running: Vec<String> = self
            .procs
            .iter()
            .filter(|p| p.child.is_some())
            .map(|p| p.spec.name.clone())
            .collect();
        if !running.is_empty() {
            let grace = self.plan.grace.as_secs_f64();
            self.status(format!(
                "stopping {} (SIGTERM, SIGKILL after {grace:.1} s)",
                running.join(", ")
            ));
        }
    }

    fn drive_shutdown(&mut self, now: Instant) {
        let grace = self.plan.grace;
        for i in 0..self.procs.len() {
            let p = &self.procs[i];
            if p.child.is_none() || p.exit.is_some() {
                continue;
            }
            if p.term_sent.is_none() {
                // Stop dependents before what they depend on (the planner before
                // the map-store it writes to).
                let name = &p.spec.name;
                let has_live_dependent = self
                    .procs
                    .iter()
                    .any(|q| q.child.is_some() && q.spec.after.iter().any(|a| a == name));
                if !has_live_dependent {
                    let p = &mut self.procs[i];
                    p.stop_requested = true;
                    p.term_sent = Some(now);
                    signal_group(p.pid, libc::SIGTERM);
                }
            } else if let Some(t) = p.term_sent {
                if !p.kill_sent && now.duration_since(t) >= grace {
                    let (name, pid) = (p.spec.name.clone(), p.pid);
                    let p = &mut self.procs[i];
                    p.kill_sent = true;
                    p.killed_after_grace = true;
                    signal_group(pid, libc::SIGKILL);
                    self.status(format!(
                        "{name} (pid {pid}) still running after {:.1} s: SIGKILL",
                        grace.as_secs_f64()
                    ));
                }
            }
        }
    }

    fn report(&self, finished: bool) -> Report {
        let success = finished
            && matches!(
                self.outcome,
                Some(Outcome::MainExited { code: Some(0), .. }) | Some(Outcome::AllExited)
            );
        Report {
            manifest: self.plan.manifest.display().to_string(),
            robot_id: self.plan.robot_id.clone(),
            clock: self.plan.clock.as_str().into(),
            out: self.plan.out.display().to_string(),
            main: self.plan.main.clone(),
            bus_prefix: self.plan.bus_prefix.clone(),
            roles: self.plan.roles.clone(),
            started_unix_ms: self.started_unix_ms,
            wall_s: self.secs(),
            finished,
            success,
            outcome: self.outcome.clone(),
            processes: self
                .procs
                .iter()
                .map(|p| ProcReport {
                    name: p.spec.name.clone(),
                    role: p.spec.role.clone(),
                    program: p.spec.program.display().to_string(),
                    args: p.spec.args.clone(),
                    pids: p.pids.clone(),
                    restarts: p.restarts,
                    ready_s: p.ready_s,
                    state: p.state.label().into(),
                    exits: p.exits.clone(),
                    killed_after_grace: p.killed_after_grace,
                    last_error: p.last_error.clone(),
                    log: p.log.as_ref().map(|(path, _)| path.display().to_string()),
                    hangs: p.hangs,
                })
                .collect(),
        }
    }

    fn write_report(&self, r: &Report) -> anyhow::Result<()> {
        let Some(path) = &self.report_path else {
            return Ok(());
        };
        write_json_atomic(path, r)
    }
}

/// Write JSON via a temporary file and rename, so a reader never sees half a file.
pub fn write_json_atomic(path: &Path, value: &impl Serialize) -> anyhow::Result<()> {
    use anyhow::Context;
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_string_pretty(value).context("serializing launch report")?;
    std::fs::write(&tmp, text + "\n").with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

fn signal_group(pid: u32, sig: i32) {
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

fn pipe_reader(
    pipe: impl Read + Send + 'static,
    idx: usize,
    gen: u32,
    stream: Stream,
    tx: Sender<Event>,
) {
    std::thread::spawn(move || {
        let mut r = BufReader::new(pipe);
        let mut buf = Vec::new();
        loop {
            buf.clear();
            match r.read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    while buf.last().is_some_and(|b| *b == b'\n' || *b == b'\r') {
                        buf.pop();
                    }
                    let text = String::from_utf8_lossy(&buf).into_owned();
                    if tx
                        .send(Event::Line {
                            idx,
                            gen,
                            stream,
                            text,
                        })
                        .is_err()
                    {
                        return;
                    }
                }
            }
        }
        let _ = tx.send(Event::Eof { idx, gen });
    });
}

#[cfg(test)]
mod tests {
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
}
