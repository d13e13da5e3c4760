//! The launch report (launch.json): what ran, when it was ready, how it ended.
use super::*;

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
    /// Peak resident memory (KiB) and user + system CPU seconds of this pid.
    pub peak_rss_kb: Option<u64>,
    pub cpu_s: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ProcReport {
    pub name: String,
    pub role: Option<String>,
    pub program: String,
    pub args: Vec<String>,
    /// CPUs it was given (`taskset -c` form) and its scheduling policy, if the
    /// manifest set them (`cpus`, `sched`).
    pub cpus: Option<String>,
    pub sched: Option<String>,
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

impl Sup<'_> {
    pub(super) fn report(&self, finished: bool) -> Report {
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
                    cpus: p
                        .spec
                        .placement
                        .cpus
                        .as_deref()
                        .map(crate::placement::format_cpus),
                    sched: p.spec.placement.sched.map(|s| s.to_string()),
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

    pub(super) fn write_report(&self, r: &Report) -> anyhow::Result<()> {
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
