//! The process supervisor behind `hipponav launch`: starts the processes of a
//! [`Plan`] as separate OS processes in dependency order, waits for each to be
//! ready before starting its dependents, streams their output with a
//! `[name] ` prefix, restarts crashed ones per policy, and shuts everything down
//! (SIGTERM, SIGKILL after the grace period) when the main process finishes, a
//! process fails for good, or the stop flag is raised (Ctrl-C).
//!
//! Everything happens on the calling thread (one loop polling the children and
//! an event channel fed by one reader thread per pipe), so no state is shared.
//!
//! By concern: `sink` (where output goes), `report` (the launch report),
//! and the loop's parts — `spawn`, `ready`, `restart`, `watchdog`, `stop`.
use crate::manifest::{Plan, ProcSpec, Readiness, RestartPolicy, Stream};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

mod ready;
mod report;
mod restart;
mod sink;
mod spawn;
mod stop;
#[cfg(test)]
mod tests;
mod watchdog;

pub use report::{describe_exit, write_json_atomic, ExitRecord, Outcome, ProcReport, Report};
pub use sink::{is_error_line, is_notable_line, log_level, MemSink, Sink, StdSink};
use spawn::signal_group;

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

enum Event {
    Line {
        idx: usize,
        gen: u32,
        stream: Stream,
        text: String,
        /// Already in the process's log file (written by its reader thread).
        logged: bool,
    },
    Eof {
        idx: usize,
        gen: u32,
    },
    /// SIGCHLD: some child changed state; its exit is reaped at once instead of
    /// at the next poll (up to 10 ms later while the run is under way).
    Child,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Not started yet (dependencies not ready).
    Waiting,
    /// Spawned early (`early = true`), waiting at its start gate for `after`.
    Gated,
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
            State::Gated => "gated",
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
    exit: Option<(ExitStatus, Instant, restart::Usage)>,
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
    /// The write end of a gated process's stdin (State::Gated).
    gate: Option<std::process::ChildStdin>,
    /// Set once the current instance is ready and the sink does not show
    /// every line: its reader threads then log by themselves, in the
    /// background (spawn.rs, `pipe_reader`).
    quiet: std::sync::Arc<std::sync::atomic::AtomicBool>,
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
            gate: None,
            quiet: Default::default(),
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
    let sigchld = child_signals(&sup.tx);
    sup.main_loop(&rx, &opts.stop);
    if let Some(h) = sigchld {
        h.close();
    }
    let report = sup.report(true);
    sup.write_report(&report)?;
    Ok(report)
}

/// Forward SIGCHLD into the event channel (a thread: a handler must not touch
/// the channel). Without it, exits are only seen by polling.
fn child_signals(tx: &Sender<Event>) -> Option<signal_hook::iterator::Handle> {
    let mut signals = match signal_hook::iterator::Signals::new([libc::SIGCHLD]) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!("SIGCHLD not watched, exits are polled: {e}");
            return None;
        }
    };
    let handle = signals.handle();
    let tx = tx.clone();
    let spawned = std::thread::Builder::new()
        .name("sigchld".into())
        .spawn(move || {
            for _ in signals.forever() {
                if tx.send(Event::Child).is_err() {
                    break;
                }
            }
        });
    match spawned {
        Ok(_) => Some(handle),
        Err(e) => {
            tracing::warn!("SIGCHLD not watched, exits are polled: {e}");
            handle.close();
            None
        }
    }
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
            // 1. Output and pipe closures. Readiness (Status) and exits are polled:
            // every ms while something starts or stops, so dependents start and the
            // launch ends without waiting out a poll period; 10 ms while running.
            let busy = self.outcome.is_some()
                || self
                    .procs
                    .iter()
                    .any(|p| matches!(p.state, State::Waiting | State::Gated | State::Starting));
            let period = Duration::from_millis(if busy { 1 } else { 10 });
            match rx.recv_timeout(period) {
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
                // 6. Start what can start; release gated processes whose
                // dependencies are ready.
                for i in 0..self.procs.len() {
                    let early = self.procs[i].spec.early;
                    match self.procs[i].state {
                        State::Waiting if early || self.deps_ready(i) => self.spawn(i),
                        State::Gated if self.deps_ready(i) => self.release(i),
                        _ => {}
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
}
