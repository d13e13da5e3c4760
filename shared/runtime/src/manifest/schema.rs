//! The manifest file as written (serde): top-level keys, `[zenoh]`,
//! `[process.NAME]` with its `ready` and `restart` tables, and their defaults.
use super::*;

/// Clock mode handed to the services (`{clock}`, docs/architecture.md#clock-protocol).
pub use crate::cli::Clock;

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Manifests this one builds on (paths relative to this file): their tables are
    /// merged first, then this file's keys replace theirs (tables merge key by key,
    /// everything else is replaced). Followed by [`Manifest::load`].
    #[serde(default)]
    pub extends: Vec<String>,
    /// Robot id: namespaces every topic (`hipponav/<robot>/...`).
    #[serde(default = "default_robot_id")]
    pub robot_id: String,
    #[serde(default = "default_clock")]
    pub clock: Clock,
    /// Default output directory (relative to the current directory); `--out` overrides.
    #[serde(default = "default_out")]
    pub out: String,
    /// The process (or role) whose exit ends the run; its exit code decides success.
    #[serde(default)]
    pub main: Option<String>,
    /// SIGTERM → SIGKILL grace period at shutdown, ms.
    #[serde(default = "default_grace_ms")]
    pub grace_ms: u64,
    /// Hang detection: a process that sent heartbeats on the status topic and then
    /// stays silent this long is killed (SIGKILL) and handled by its restart policy.
    /// 0 = off.
    #[serde(default)]
    pub watchdog_ms: u64,
    /// User variables, substituted as `{name}` in args, env and other vars.
    #[serde(default)]
    pub vars: BTreeMap<String, String>,
    #[serde(default)]
    pub zenoh: Zenoh,
    /// ROS 2 mode (docs/ros2.md): processes with `enabled_by = "ros2.enabled"` run
    /// only when it is on.
    #[serde(default)]
    pub ros2: Ros2,
    /// role → the process that fills it.
    #[serde(default)]
    pub roles: BTreeMap<String, String>,
    #[serde(default, rename = "process")]
    pub processes: BTreeMap<String, ProcessDef>,
    /// Rules for the declared topics (see [`crate::topology`]).
    #[serde(default)]
    pub topics: crate::topology::TopicRules,
    /// Where the manifest came from (for errors and `{manifest_dir}`); not in the file.
    #[serde(skip)]
    pub path: PathBuf,
    /// Variables given with `--set` (they win over `process.X.vars`).
    #[serde(skip)]
    pub set_vars: BTreeSet<String>,
}

fn default_robot_id() -> String {
    "r1".into()
}
fn default_clock() -> Clock {
    Clock::Lockstep
}
fn default_out() -> String {
    "out/launch".into()
}
fn default_grace_ms() -> u64 {
    3000
}

/// Zenoh options handed to the bridge (as `{zenoh_listen}` etc. and environment).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Zenoh {
    /// Endpoints the bridge listens on. Loopback only unless changed on purpose.
    #[serde(default = "default_listen")]
    pub listen: Vec<String>,
    /// Endpoints the bridge connects to (e.g. a router).
    #[serde(default)]
    pub connect: Vec<String>,
    /// Whether commands (robot/cmd, core/inject, ...) arriving from Zenoh are
    /// forwarded into the local bus. Off: remote peers can only watch. With
    /// `roles`, commands are accepted exactly when an `operator` role exists
    /// (setting this without one is an error).
    #[serde(default)]
    pub allow_remote_commands: bool,
    /// TLS of the bridge's endpoints (docs/remote.md), for `tls/HOST:PORT`.
    #[serde(default)]
    pub tls: Option<ZenohTls>,
    /// Zenoh user/password file (`user:password` lines): every remote peer must
    /// authenticate. Relative paths: to the manifest's directory.
    #[serde(default)]
    pub users: Option<String>,
    /// Access per role: `viewer = ["alice"]` may subscribe and query the map,
    /// `operator = ["bob"]` may also command the robot; everyone else is denied.
    #[serde(default)]
    pub roles: BTreeMap<String, Vec<String>>,
}

/// `[zenoh.tls]`: PEM files (relative paths: to the manifest's directory).
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ZenohTls {
    /// The bridge's certificate (chain) and its private key.
    #[serde(default)]
    pub cert: Option<String>,
    #[serde(default)]
    pub key: Option<String>,
    /// The CA that signs client certificates (mutual TLS) and remote servers.
    #[serde(default)]
    pub ca: Option<String>,
    /// Mutual TLS: clients must present a certificate signed by `ca`.
    #[serde(default)]
    pub mutual: bool,
}

impl Default for Zenoh {
    fn default() -> Self {
        Zenoh {
            listen: default_listen(),
            connect: Vec::new(),
            allow_remote_commands: false,
            tls: None,
            users: None,
            roles: BTreeMap::new(),
        }
    }
}

impl Zenoh {
    /// The bridge's [`bus::zenoh::Security`], relative paths resolved against `dir`.
    pub fn security(&self, robot: &str, dir: &Path) -> bus::zenoh::Security {
        let path = |p: &Option<String>| {
            p.as_deref()
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(|s| dir.join(s))
        };
        bus::zenoh::Security {
            tls: self.tls.as_ref().map(|t| bus::zenoh::Tls {
                cert: path(&t.cert),
                key: path(&t.key),
                ca: path(&t.ca),
                mutual: t.mutual,
            }),
            users_file: path(&self.users),
            credentials_file: None,
            roles: self
                .roles
                .iter()
                .filter(|(_, u)| !u.is_empty())
                .map(|(r, u)| (r.clone(), u.clone()))
                .collect(),
            robot: robot.to_string(),
        }
    }

    /// Are remote commands accepted: an operator role, or (without roles) the flag.
    pub fn remote_commands(&self) -> bool {
        self.allow_remote_commands || self.roles.get("operator").is_some_and(|u| !u.is_empty())
    }
}

/// `[ros2]`: the ROS 2 view of the run (docs/ros2.md), handed to the ROS bridge as
/// `{ros2_domain_id}`, `{ros2_router}`, `{ros2_prefix}`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2 {
    #[serde(default)]
    pub enabled: bool,
    /// ROS_DOMAIN_ID, 0..=232.
    #[serde(default)]
    pub domain_id: u32,
    /// Zenoh endpoint of the ROS 2 router (`rmw_zenohd`), connected to, never listened on.
    #[serde(default = "default_ros2_router")]
    pub router: String,
    /// Topic prefix: `/<prefix>/<robot>/map` ...
    #[serde(default = "default_ros2_prefix")]
    pub prefix: String,
}

impl Default for Ros2 {
    fn default() -> Self {
        Ros2 {
            enabled: false,
            domain_id: 0,
            router: default_ros2_router(),
            prefix: default_ros2_prefix(),
        }
    }
}

fn default_ros2_router() -> String {
    "tcp/localhost:7447".into()
}
fn default_ros2_prefix() -> String {
    "hipponav".into()
}

fn default_listen() -> Vec<String> {
    vec!["tcp/127.0.0.1:7447".into()]
}

/// One `[process.NAME]` table.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessDef {
    /// Executable name (looked up next to `hipponav`, then on PATH) or a path. Default: NAME.
    pub binary: Option<String>,
    #[serde(default)]
    pub args: Vec<String>,
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Processes or roles that must be ready before this one starts.
    #[serde(default)]
    pub after: Vec<String>,
    /// Start at once, beside what it runs `after`, behind a start gate: the
    /// process opens its bus ports, then waits for the line `go` on stdin, which
    /// the launcher writes when every `after` process is ready. Its own start-up
    /// (exec, bus node, topics) then overlaps theirs. Only for programs that call
    /// the gate (`runtime::service::pass_start_gate`; the planner does); its
    /// readiness counts from the release.
    #[serde(default)]
    pub early: bool,
    /// Once ready, run under SCHED_IDLE (every thread): the process gets a CPU
    /// whenever the others leave one free and never preempts them. For observers
    /// (map-store, viewer, recorder, bridges), whose bursts otherwise land in the
    /// middle of the core's, the planner's or the robot's work on a small machine;
    /// a backlog only fills their queues (the publishers block on a full one, so
    /// nothing is lost). Start-up keeps the normal policy, so readiness is not
    /// delayed.
    #[serde(default)]
    pub background: bool,
    /// CPUs the process may run on, as `taskset -c` takes them (`"1"`, `"0,2-3"`;
    /// variables allowed). Default: every CPU the launcher may use.
    pub cpus: Option<String>,
    /// Scheduling policy from its start on: `other`, `batch`, `fifo:N` or `rr:N`
    /// (N a real-time priority, 1–99; variables allowed). A real-time policy must
    /// be permitted to the user (root, CAP_SYS_NICE or an rtprio limit), which the
    /// launcher checks before anything starts. Not with `background`.
    pub sched: Option<String>,
    /// This process is a candidate for the role: it runs only if `roles.ROLE` names it.
    pub role: Option<String>,
    /// Variables this process sets while it is active, over `[vars]` (not over
    /// `--set`): e.g. robot-link sets `sensing = "scan"` for the planner, so swapping
    /// the robot role stays a one-line change.
    #[serde(default)]
    pub vars: BTreeMap<String, String>,
    /// Run only together with that process (e.g. an emulator that only the link needs).
    pub with: Option<String>,
    /// Do not start this process at all (handy for `--set process.X.disabled=true`).
    #[serde(default)]
    pub disabled: bool,
    /// Run only when this manifest switch is on; the one switch is `"ros2.enabled"`.
    pub enabled_by: Option<String>,
    /// Processes or roles that start only after this one is ready, if both are
    /// active (the reverse of their `after`; lets an optional add-on such as the
    /// ROS bridge see a run from its first message).
    #[serde(default)]
    pub before: Vec<String>,
    /// Its failure (after restarts) is reported but does not end the run (e.g. a
    /// monitoring bridge).
    #[serde(default)]
    pub optional: bool,
    #[serde(default)]
    pub ready: ReadyDef,
    #[serde(default)]
    pub restart: RestartDef,
    /// Topics (names under `hipponav/<robot>/`) this process publishes, for the
    /// topic check and graph of `--dry-run` (see [`crate::topology`]).
    #[serde(default)]
    pub publishes: Vec<String>,
    /// Topics it subscribes to; `"*"` = any (a bridge).
    #[serde(default)]
    pub subscribes: Vec<String>,
    /// What this process takes exclusively on the host, so a second run that
    /// needs the same is refused at start: `tcp/HOST:PORT`, `udp/HOST:PORT`
    /// (local ports, also checked free), `robot/HOST:PORT`, `board/IP` (devices).
    /// Comma-separated values (e.g. `{zenoh_listen}`) give one claim each.
    #[serde(default)]
    pub claims: Vec<String>,
    /// Files this process reads, checked before anything starts (and in
    /// `--dry-run`): `world:PATH` (must parse as a world), `file:PATH` (must be
    /// readable), `dir:PATH` (must be a directory).
    #[serde(default)]
    pub inputs: Vec<String>,
}

/// `ready = { kind = ..., ... }`: when the process counts as ready (its dependents
/// may start). A bad `kind` or a field the kind does not take is an error naming it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ReadyDef {
    /// Ready once started.
    #[default]
    None,
    /// Ready when it publishes a Status ready/running from its own pid (the one
    /// readiness protocol the hipponav services speak).
    Status {
        #[serde(default = "default_ready_timeout")]
        timeout_ms: u64,
    },
    /// Ready when a line containing `pattern` appears (for foreign programs).
    Line {
        pattern: String,
        #[serde(default)]
        stream: StreamDef,
        #[serde(default = "default_ready_timeout")]
        timeout_ms: u64,
    },
    /// Ready after a fixed delay (for programs that say nothing).
    Delay { delay_ms: u64 },
}

/// Which output stream a `line` readiness watches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StreamDef {
    #[default]
    Any,
    Stdout,
    Stderr,
}

fn default_ready_timeout() -> u64 {
    30_000
}

/// `restart = { ... }`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartDef {
    /// `never`, `on-failure` (non-zero exit or killed by a signal) or `always`.
    #[serde(default = "default_policy")]
    pub policy: RestartPolicy,
    /// Most restarts over the run; then the run fails.
    #[serde(default = "default_max")]
    pub max: u32,
    /// Delay before the first restart; doubles each time up to `backoff_max_ms`.
    #[serde(default = "default_backoff")]
    pub backoff_ms: u64,
    #[serde(default = "default_backoff_max")]
    pub backoff_max_ms: u64,
}

impl Default for RestartDef {
    fn default() -> Self {
        RestartDef {
            policy: default_policy(),
            max: default_max(),
            backoff_ms: default_backoff(),
            backoff_max_ms: default_backoff_max(),
        }
    }
}

fn default_policy() -> RestartPolicy {
    RestartPolicy::Never
}
fn default_max() -> u32 {
    3
}
fn default_backoff() -> u64 {
    200
}
fn default_backoff_max() -> u64 {
    5000
}

// ---------------------------------------------------------------- resolved plan
