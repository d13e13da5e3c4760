//! The resolved plan the supervisor runs: processes in start order with their
//! readiness, restart policy, claims and inputs.
use super::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stream {
    Stdout,
    Stderr,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Readiness {
    /// Ready as soon as it is started.
    Started,
    /// Ready when a line containing `pattern` appears on `stream` (None: either).
    Line {
        pattern: String,
        stream: Option<Stream>,
        timeout: Duration,
    },
    /// Ready after a fixed delay (for programs that say nothing).
    Delay(Duration),
    /// Ready when it publishes a `Status` with state ready or running and its own
    /// pid (the launcher watches the status topic; see `supervisor::StatusNote`).
    Status { timeout: Duration },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    OnFailure,
    Always,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Restart {
    pub policy: RestartPolicy,
    pub max: u32,
    pub backoff: Duration,
    pub backoff_max: Duration,
}

impl Restart {
    /// Delay before restart number `n` (1-based).
    pub fn delay(&self, n: u32) -> Duration {
        let factor = 1u32.checked_shl(n.saturating_sub(1)).unwrap_or(u32::MAX);
        self.backoff.saturating_mul(factor).min(self.backoff_max)
    }
}

/// A process ready to start.
#[derive(Debug, Clone)]
pub struct ProcSpec {
    pub name: String,
    /// The role it fills, if any.
    pub role: Option<String>,
    /// The binary as written.
    pub binary: String,
    /// Where it was found.
    pub program: PathBuf,
    pub args: Vec<String>,
    pub env: Vec<(String, String)>,
    /// Names of processes (resolved from roles) that must be ready first.
    pub after: Vec<String>,
    /// Spawned at once, released from its start gate when `after` is ready
    /// ([`crate::manifest::schema::ProcessDef::early`]).
    pub early: bool,
    /// SCHED_IDLE once ready ([`crate::manifest::schema::ProcessDef::background`]).
    pub background: bool,
    /// CPUs and scheduling policy, applied before exec ([`crate::placement`]).
    pub placement: crate::placement::Placement,
    pub ready: Readiness,
    pub restart: Restart,
    pub optional: bool,
    pub publishes: Vec<String>,
    pub subscribes: Vec<String>,
    /// Exclusive host resources (see [`ProcessDef::claims`]).
    pub claims: Vec<crate::claims::Claim>,
    /// Files to check before start (see [`ProcessDef::inputs`]).
    pub inputs: Vec<Input>,
}

/// A file a process needs, checked by the launcher before anything starts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Input {
    /// `world`, `file` or `dir`.
    pub kind: String,
    pub path: PathBuf,
    /// Where it came from, e.g. `process.robot-sim.inputs[0]` (set with `--set world=...`).
    pub key: String,
    /// The variable that gave the path, if any (for the hint: `--set world=FILE`).
    pub var: Option<String>,
}

/// A checked manifest: what the supervisor runs.
#[derive(Debug, Clone)]
pub struct Plan {
    pub manifest: PathBuf,
    pub robot_id: String,
    pub clock: Clock,
    pub out: PathBuf,
    /// In start order (every process after its dependencies).
    pub processes: Vec<ProcSpec>,
    /// Name of the main process.
    pub main: Option<String>,
    pub grace: Duration,
    /// See [`Manifest::watchdog_ms`].
    pub watchdog: Option<Duration>,
    pub roles: BTreeMap<String, String>,
    pub zenoh: Zenoh,
    /// The bridge's TLS, users and roles (checked), paths resolved.
    pub security: bus::zenoh::Security,
    /// All variables after substitution (builtins included), for `--dry-run`.
    pub vars: BTreeMap<String, String>,
    /// iceoryx2 namespace of this run, handed to every child as
    /// `HIPPONAV_BUS_PREFIX` (None: the children inherit the launcher's environment).
    /// The launcher picks one per run so concurrent runs never share topics.
    pub bus_prefix: Option<String>,
}

impl Plan {
    pub fn process(&self, name: &str) -> Option<&ProcSpec> {
        self.processes.iter().find(|p| p.name == name)
    }
}
