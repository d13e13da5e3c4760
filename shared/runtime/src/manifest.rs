//! Launch manifests (`launch/*.toml`): which processes make up a run, how they are
//! started, in what order, and how they are supervised. The format is documented
//! in `launch/README.md`.
//!
//! Loading is two steps: [`Manifest::load`] parses the file (and [`Manifest::set`]
//! applies `--set KEY=VALUE` overrides), then [`Manifest::resolve`] checks it as a
//! whole and produces a [`Plan`]: the active processes in start order, every `{var}`
//! substituted, every binary resolved to a path. Every error names the file, the
//! key and what was expected.
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A manifest error: which file, which key, what is wrong / expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {key}: {message}")]
pub struct ManifestError {
    pub file: String,
    pub key: String,
    pub message: String,
}

/// Clock mode handed to the services (`{clock}`, docs/architecture.md#clock-protocol).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    Lockstep,
    Realtime,
}

impl Clock {
    pub fn as_str(self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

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
    /// forwarded into the local bus. Off: remote peers can only watch.
    #[serde(default)]
    pub allow_remote_commands: bool,
}

impl Default for Zenoh {
    fn default() -> Self {
        Zenoh {
            listen: default_listen(),
            connect: Vec::new(),
            allow_remote_commands: false,
        }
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

/// The ROS name rules (docs/ros2.md), checked before anything starts.
fn check_ros2(m: &Manifest) -> Result<(), ManifestError> {
    let r = &m.ros2;
    if !r.enabled {
        return Ok(());
    }
    if r.domain_id > 232 {
        return Err(m.err(
            "ros2.domain_id",
            format!(
                "{}: expected 0..=232 (the ROS_DOMAIN_ID range)",
                r.domain_id
            ),
        ));
    }
    let token_ok = |t: &str| {
        t.chars().next().is_some_and(|c| !c.is_ascii_digit())
            && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    };
    let p = r.prefix.trim().trim_matches('/');
    if p.is_empty() || !p.split('/').all(token_ok) {
        return Err(m.err(
            "ros2.prefix",
            format!("{:?}: expected ROS name parts of a-z, A-Z, 0-9, '_' (not starting with a digit), e.g. \"hipponav\"", r.prefix),
        ));
    }
    if !token_ok(&m.robot_id) {
        return Err(m.err(
            "robot_id",
            format!("{:?}: ROS 2 topics are /<prefix>/<robot_id>/...: use a-z, A-Z, 0-9, '_' (no '-') with ros2.enabled", m.robot_id),
        ));
    }
    let ep = r.router.trim();
    let ok = ep.split_once('/').is_some_and(|(proto, addr)| {
        !proto.is_empty()
            && addr
                .rsplit_once(':')
                .is_some_and(|(h, port)| !h.is_empty() && port.parse::<u16>().is_ok())
    });
    if !ok {
        return Err(m.err(
            "ros2.router",
            format!(
                "{:?}: expected a Zenoh endpoint PROTO/HOST:PORT, e.g. tcp/localhost:7447",
                r.router
            ),
        ));
    }
    Ok(())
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
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ReadyDef {
    /// Ready once started.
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

impl Default for ReadyDef {
    fn default() -> Self {
        ReadyDef::None
    }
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

/// Where binaries are looked up: `dirs` first (e.g. the directory of the running
/// `hipponav`, i.e. the same cargo target dir), then `PATH`.
#[derive(Debug, Clone, Default)]
pub struct BinSearch {
    pub dirs: Vec<PathBuf>,
    /// Skip the existence check (for `--dry-run` listings and tests).
    pub allow_missing: bool,
}

impl BinSearch {
    /// The directory of the current executable, then `HIPPONAV_BIN_DIR` if set.
    pub fn next_to_current_exe() -> Self {
        let mut dirs = Vec::new();
        if let Ok(d) = std::env::var("HIPPONAV_BIN_DIR") {
            dirs.push(PathBuf::from(d));
        }
        if let Some(d) = std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
        {
            dirs.push(d);
        }
        BinSearch {
            dirs,
            allow_missing: false,
        }
    }

    /// Resolve `binary`: a name with a `/` is a path (relative to the current
    /// directory); a bare name is searched in `dirs`, then in `PATH`.
    pub fn find(&self, binary: &str) -> Result<PathBuf, String> {
        if binary.contains('/') {
            let p = PathBuf::from(binary);
            return if is_executable(&p) || self.allow_missing {
                Ok(p)
            } else {
                Err(format!(
                    "binary {binary:?} does not exist or is not executable"
                ))
            };
        }
        let path_dirs: Vec<PathBuf> = std::env::var_os("PATH")
            .map(|p| std::env::split_paths(&p).collect())
            .unwrap_or_default();
        for d in self.dirs.iter().chain(path_dirs.iter()) {
            let p = d.join(binary);
            if is_executable(&p) {
                return Ok(p);
            }
        }
        if self.allow_missing {
            return Ok(PathBuf::from(binary));
        }
        let searched: Vec<String> = self.dirs.iter().map(|d| d.display().to_string()).collect();
        Err(format!(
            "binary {binary:?} not found in {} or PATH (build it: `cargo build --bin {binary}`)",
            if searched.is_empty() {
                "(no directories)".to_string()
            } else {
                searched.join(", ")
            }
        ))
    }
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p)
        .map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        .unwrap_or(false)
}

impl Manifest {
    /// Read and parse a manifest file, with the manifests it `extends`.
    pub fn load(path: &Path) -> Result<Manifest, ManifestError> {
        let merged = load_value(path, &mut Vec::new())?;
        let mut m: Manifest = merged
            .try_into()
            .map_err(|e: toml::de::Error| ManifestError {
                file: path.display().to_string(),
                key: "(merged with extends)".into(),
                message: e.message().to_string(),
            })?;
        m.path = path.to_path_buf();
        Ok(m)
    }

    /// Parse manifest text; `path` is used for errors and `{manifest_dir}`.
    /// `extends` is not followed here (use [`Manifest::load`]).
    pub fn parse(text: &str, path: &Path) -> Result<Manifest, ManifestError> {
        let mut m: Manifest = toml::from_str(text).map_err(|e| syntax_error(text, path, &e))?;
        m.path = path.to_path_buf();
        Ok(m)
    }

    fn err(&self, key: impl Into<String>, message: impl Into<String>) -> ManifestError {
        ManifestError {
            file: self.path.display().to_string(),
            key: key.into(),
            message: message.into(),
        }
    }

    /// Apply one `KEY=VALUE` override (`--set`). Keys:
    /// a role name or `roles.ROLE` (which process fills it), a variable name or
    /// `vars.NAME` (the qualified form may add a new one), `robot_id`, `clock`, `out`,
    /// `main`, `grace_ms`, `zenoh.listen` / `zenoh.connect` (comma-separated),
    /// `zenoh.allow_remote_commands`, `process.NAME.disabled`, `process.NAME.optional`,
    /// `process.NAME.binary`.
    /// A bare name is looked up as a role first, then as a variable.
    pub fn set(&mut self, assignment: &str) -> Result<(), ManifestError> {
        let bad = |m: &Manifest, msg: String| m.err(format!("--set {assignment}"), msg);
        let Some((key, value)) = assignment.split_once('=') else {
            return Err(bad(self, "expected KEY=VALUE".into()));
        };
        let (key, value) = (key.trim(), value.trim().to_string());
        let list = |v: &str| -> Vec<String> {
            v.split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect()
        };
        let bool_of = |m: &Manifest, v: &str| -> Result<bool, ManifestError> {
            match v {
                "true" | "1" | "yes" => Ok(true),
                "false" | "0" | "no" => Ok(false),
                _ => Err(bad(m, format!("expected true or false, got {v:?}"))),
            }
        };
        match key {
            "robot_id" => self.robot_id = value,
            "clock" => {
                self.clock = match value.as_str() {
                    "lockstep" => Clock::Lockstep,
                    "realtime" => Clock::Realtime,
                    _ => {
                        return Err(bad(
                            self,
                            format!("expected lockstep or realtime, got {value:?}"),
                        ))
                    }
                }
            }
            "out" => self.out = value,
            "main" => self.main = Some(value),
            "grace_ms" => {
                self.grace_ms = value
                    .parse()
                    .map_err(|_| bad(self, format!("expected milliseconds, got {value:?}")))?
            }
            "watchdog_ms" => {
                self.watchdog_ms = value
                    .parse()
                    .map_err(|_| bad(self, format!("expected milliseconds, got {value:?}")))?
            }
            "zenoh.listen" => self.zenoh.listen = list(&value),
            "zenoh.connect" => self.zenoh.connect = list(&value),
            "zenoh.allow_remote_commands" => {
                self.zenoh.allow_remote_commands = bool_of(self, &value)?
            }
            "ros2.enabled" => self.ros2.enabled = bool_of(self, &value)?,
            "ros2.domain_id" => {
                self.ros2.domain_id = value.parse().map_err(|_| {
                    bad(self, format!("expected a domain id 0..=232, got {value:?}"))
                })?
            }
            "ros2.router" => self.ros2.router = value,
            "ros2.prefix" => self.ros2.prefix = value,
            _ => {
                if let Some(role) = key.strip_prefix("roles.") {
                    self.roles.insert(role.to_string(), value);
                } else if let Some(var) = key.strip_prefix("vars.") {
                    self.vars.insert(var.to_string(), value);
                    self.set_vars.insert(var.to_string());
                } else if let Some(rest) = key.strip_prefix("process.") {
                    let Some((name, field)) = rest.rsplit_once('.') else {
                        return Err(bad(
                            self,
                            "expected process.NAME.disabled, process.NAME.optional or process.NAME.binary".into(),
                        ));
                    };
                    let flag = match field {
                        "disabled" | "optional" => Some(bool_of(self, &value)?),
                        _ => None,
                    };
                    let Some(p) = self.processes.get_mut(name) else {
                        let known = self
                            .processes
                            .keys()
                            .cloned()
                            .collect::<Vec<_>>()
                            .join(", ");
                        return Err(bad(
                            self,
                            format!("no process {name:?} (processes: {known})"),
                        ));
                    };
                    match (field, flag) {
                        ("disabled", Some(d)) => p.disabled = d,
                        ("optional", Some(o)) => p.optional = o,
                        ("binary", _) => p.binary = Some(value),
                        _ => {
                            return Err(bad(
                                self,
                                format!(
                                    "process field {field:?} cannot be set here (use disabled, optional or binary)"
                                ),
                            ))
                        }
                    }
                } else if self.roles.contains_key(key) {
                    self.roles.insert(key.to_string(), value);
                } else if self.vars.contains_key(key) {
                    self.vars.insert(key.to_string(), value);
                    self.set_vars.insert(key.to_string());
                } else {
                    let roles = self.roles.keys().cloned().collect::<Vec<_>>().join(", ");
                    let vars = self.vars.keys().cloned().collect::<Vec<_>>().join(", ");
                    return Err(bad(
                        self,
                        format!(
                            "unknown key {key:?}: not a role (roles: {roles}) nor a variable (vars: {vars}); \
                             use vars.{key}=... to add a variable"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Check everything and build the plan. `out` overrides the manifest's `out`.
    pub fn resolve(&self, out: Option<&Path>, bins: &BinSearch) -> Result<Plan, ManifestError> {
        vocab::validate_robot_id(&self.robot_id).map_err(|m| self.err("robot_id", m))?;
        let out_dir = match out {
            Some(o) => o.to_path_buf(),
            None => PathBuf::from(&self.out),
        };
        let out_dir = absolute(&out_dir);
        let manifest_dir = absolute(
            self.path
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new(".")),
        );

        // Roles: each names a process declared for that role (or at least declared).
        for (role, proc_name) in &self.roles {
            let Some(p) = self.processes.get(proc_name) else {
                let candidates = self.candidates(role);
                return Err(self.err(
                    format!("roles.{role}"),
                    format!(
                        "no process {proc_name:?} (expected one of: {})",
                        candidates.join(", ")
                    ),
                ));
            };
            if let Some(r) = &p.role {
                if r != role {
                    return Err(self.err(
                        format!("roles.{role}"),
                        format!("process {proc_name:?} fills role {r:?}, not {role:?}"),
                    ));
                }
            }
        }
        for (name, p) in &self.processes {
            if let Some(r) = &p.role {
                if !self.roles.contains_key(r) {
                    return Err(self.err(
                        format!("process.{name}.role"),
                        format!(
                            "unknown role {r:?} (declare it in [roles], e.g. {r} = \"{name}\")"
                        ),
                    ));
                }
            }
            if let Some(w) = &p.with {
                if !self.processes.contains_key(w) {
                    return Err(
                        self.err(format!("process.{name}.with"), format!("no process {w:?}"))
                    );
                }
            }
        }

        // Which processes run.
        let mut active: BTreeSet<&str> = BTreeSet::new();
        // A process with a role runs only if the role names it; others always run.
        let role_filled_by = |name: &str, p: &ProcessDef| -> bool {
            match &p.role {
                Some(r) => self.roles.get(r).map(String::as_str) == Some(name),
                None => true,
            }
        };
        check_ros2(self)?;
        let switched_on = |name: &str, p: &ProcessDef| -> Result<bool, ManifestError> {
            match p.enabled_by.as_deref() {
                None => Ok(true),
                Some("ros2.enabled") => Ok(self.ros2.enabled),
                Some(other) => Err(self.err(
                    format!("process.{name}.enabled_by"),
                    format!("unknown switch {other:?} (expected \"ros2.enabled\")"),
                )),
            }
        };
        for (name, p) in &self.processes {
            if !p.disabled && switched_on(name, p)? && role_filled_by(name, p) {
                active.insert(name);
            }
        }
        // `with` chains: drop companions of inactive processes until stable.
        loop {
            let drop: Vec<&str> = active
                .iter()
                .copied()
                .filter(|n| {
                    self.processes[*n]
                        .with
                        .as_deref()
                        .is_some_and(|w| !active.contains(w))
                })
                .collect();
            if drop.is_empty() {
                break;
            }
            for d in drop {
                active.remove(d);
            }
        }
        if active.is_empty() {
            return Err(self.err(
                "process",
                "no active process (declare [process.NAME] tables)",
            ));
        }

        // Variables: builtins + user vars (which may use builtins and each other).
        let mut vars: BTreeMap<String, String> = BTreeMap::new();
        vars.insert("robot".into(), self.robot_id.clone());
        vars.insert("clock".into(), self.clock.as_str().into());
        vars.insert("out".into(), out_dir.display().to_string());
        vars.insert("manifest_dir".into(), manifest_dir.display().to_string());
        vars.insert("zenoh_listen".into(), self.zenoh.listen.join(","));
        vars.insert("zenoh_connect".into(), self.zenoh.connect.join(","));
        vars.insert(
            "allow_remote_commands".into(),
            self.zenoh.allow_remote_commands.to_string(),
        );
        vars.insert("ros2_domain_id".into(), self.ros2.domain_id.to_string());
        vars.insert("ros2_router".into(), self.ros2.router.trim().to_string());
        vars.insert("ros2_prefix".into(), self.ros2.prefix.trim().to_string());
        // Variables provided by active processes (`process.X.vars`).
        let mut eff = self.clone();
        let mut provided: BTreeMap<&str, &str> = BTreeMap::new();
        for name in &active {
            for (k, v) in &self.processes[*name].vars {
                if let Some(other) = provided.insert(k, name) {
                    return Err(self.err(
                        format!("process.{name}.vars.{k}"),
                        format!("also set by active process {other:?}; only one active process may set a variable"),
                    ));
                }
                if !self.set_vars.contains(k) {
                    eff.vars.insert(k.clone(), v.clone());
                }
            }
        }
        let eff = eff;
        for k in eff.vars.keys() {
            if vars.contains_key(k) {
                return Err(self.err(
                    format!("vars.{k}"),
                    format!("{k:?} is a builtin variable; pick another name"),
                ));
            }
        }
        let builtins = vars.clone();
        for k in eff.vars.keys() {
            let v = eff.var_value(k, &builtins, &mut Vec::new())?;
            vars.insert(k.clone(), v);
        }

        // Main.
        let main = match &self.main {
            None => None,
            Some(m) => {
                let name = self.roles.get(m).cloned().unwrap_or_else(|| m.clone());
                if !self.processes.contains_key(&name) {
                    return Err(self.err("main", format!("no process or role {m:?}")));
                }
                if !active.contains(name.as_str()) {
                    return Err(self.err(
                        "main",
                        format!("process {name:?} is not active in this configuration"),
                    ));
                }
                Some(name)
            }
        };

        // Processes.
        let mut specs: BTreeMap<String, ProcSpec> = BTreeMap::new();
        for name in &active {
            let p = &self.processes[*name];
            let key = |k: &str| format!("process.{name}.{k}");
            let mut after = Vec::new();
            for (i, a) in p.after.iter().enumerate() {
                let target = if let Some(filled) = self.roles.get(a) {
                    filled.clone()
                } else if self.processes.contains_key(a) {
                    a.clone()
                } else {
                    return Err(self.err(
                        format!("{}[{i}]", key("after")),
                        format!(
                            "unknown process or role {a:?} (processes: {}; roles: {})",
                            self.processes
                                .keys()
                                .cloned()
                                .collect::<Vec<_>>()
                                .join(", "),
                            self.roles.keys().cloned().collect::<Vec<_>>().join(", ")
                        ),
                    ));
                };
                if !active.contains(target.as_str()) {
                    return Err(self.err(
                        format!("{}[{i}]", key("after")),
                        format!("{a:?} is not active in this configuration (disabled or not selected by a role)"),
                    ));
                }
                if target == *name {
                    return Err(self.err(
                        format!("{}[{i}]", key("after")),
                        "a process cannot come after itself",
                    ));
                }
                if !after.contains(&target) {
                    after.push(target);
                }
            }
            let args = p
                .args
                .iter()
                .enumerate()
                .map(|(i, a)| {
                    substitute(a, &vars).map_err(|m| self.err(format!("{}[{i}]", key("args")), m))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let env = p
                .env
                .iter()
                .map(|(k, v)| {
                    substitute(v, &vars)
                        .map(|v| (k.clone(), v))
                        .map_err(|m| self.err(format!("{}.{k}", key("env")), m))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let binary = match &p.binary {
                Some(b) => substitute(b, &vars).map_err(|m| self.err(key("binary"), m))?,
                None => name.to_string(),
            };
            let program = bins.find(&binary).map_err(|m| self.err(key("binary"), m))?;
            let ready = self.readiness(name, &p.ready)?;
            let restart = self.restart(name, &p.restart)?;
            let mut claims = Vec::new();
            for (i, raw) in p.claims.iter().enumerate() {
                let k = format!("{}[{i}]", key("claims"));
                let v = substitute(raw, &vars).map_err(|m| self.err(&k, m))?;
                let hint = claim_hint(raw, name);
                for what in v.split(',').map(str::trim).filter(|s| !s.is_empty()) {
                    if !what.contains('/') {
                        return Err(self.err(
                            &k,
                            format!("expected KIND/ADDRESS (tcp/HOST:PORT, udp/HOST:PORT, robot/HOST:PORT, board/IP), got {what:?}"),
                        ));
                    }
                    claims.push(crate::claims::Claim {
                        what: what.to_string(),
                        by: name.to_string(),
                        hint: hint.clone(),
                    });
                }
            }
            let mut inputs = Vec::new();
            for (i, raw) in p.inputs.iter().enumerate() {
                let k = format!("{}[{i}]", key("inputs"));
                let Some((kind, path)) = raw.split_once(':') else {
                    return Err(self.err(
                        &k,
                        format!("expected world:PATH, file:PATH or dir:PATH, got {raw:?}"),
                    ));
                };
                if !matches!(kind, "world" | "file" | "dir") {
                    return Err(self.err(
                        &k,
                        format!("unknown input kind {kind:?} (expected world, file or dir)"),
                    ));
                }
                let path = substitute(path, &vars).map_err(|m| self.err(&k, m))?;
                inputs.push(Input {
                    kind: kind.to_string(),
                    path: PathBuf::from(path),
                    key: k,
                    var: referenced(raw).into_iter().next(),
                });
            }
            specs.insert(
                name.to_string(),
                ProcSpec {
                    name: name.to_string(),
                    role: p.role.clone(),
                    binary,
                    program,
                    args,
                    env,
                    after,
                    ready,
                    restart,
                    optional: p.optional,
                    publishes: p.publishes.clone(),
                    subscribes: p.subscribes.clone(),
                    claims,
                    inputs,
                },
            );
        }
        crate::topology::check(&self.topics, specs.values(), |k, m| self.err(k, m))?;

        // `before` edges: the target waits for this process (when both are active).
        for name in &active {
            for (i, b) in self.processes[*name].before.iter().enumerate() {
                let target = self.roles.get(b).cloned().unwrap_or_else(|| b.clone());
                if !self.processes.contains_key(&target) {
                    return Err(self.err(
                        format!("process.{name}.before[{i}]"),
                        format!("unknown process or role {b:?}"),
                    ));
                }
                if let Some(t) = specs.get_mut(&target) {
                    if !t.after.iter().any(|a| a == name) {
                        t.after.push(name.to_string());
                    }
                }
            }
        }
        let order = self.start_order(&specs)?;
        let processes = order
            .into_iter()
            .map(|n| specs.remove(&n).expect("ordered names come from specs"))
            .collect();
        Ok(Plan {
            manifest: self.path.clone(),
            robot_id: self.robot_id.clone(),
            clock: self.clock,
            out: out_dir,
            processes,
            main,
            grace: Duration::from_millis(self.grace_ms),
            watchdog: (self.watchdog_ms > 0).then(|| Duration::from_millis(self.watchdog_ms)),
            roles: self.roles.clone(),
            zenoh: self.zenoh.clone(),
            vars,
            bus_prefix: None,
        })
    }

    fn candidates(&self, role: &str) -> Vec<String> {
        let c: Vec<String> = self
            .processes
            .iter()
            .filter(|(_, p)| p.role.as_deref() == Some(role))
            .map(|(n, _)| n.clone())
            .collect();
        if c.is_empty() {
            self.processes.keys().cloned().collect()
        } else {
            c
        }
    }

    fn var_value(
        &self,
        k: &str,
        builtins: &BTreeMap<String, String>,
        stack: &mut Vec<String>,
    ) -> Result<String, ManifestError> {
        if let Some(v) = builtins.get(k) {
            return Ok(v.clone());
        }
        if stack.iter().any(|s| s == k) {
            stack.push(k.to_string());
            return Err(self.err(
                format!("vars.{}", stack[0]),
                format!(
                    "variables refer to each other in a cycle: {}",
                    stack.join(" -> ")
                ),
            ));
        }
        let Some(raw) = self.vars.get(k) else {
            return Err(self.err(format!("vars.{k}"), "not declared"));
        };
        stack.push(k.to_string());
        // Resolve every referenced name first, then substitute.
        let mut env = builtins.clone();
        for name in referenced(raw) {
            if builtins.contains_key(&name) {
                continue;
            }
            if self.vars.contains_key(&name) {
                let v = self.var_value(&name, builtins, stack)?;
                env.insert(name, v);
            }
        }
        stack.pop();
        substitute(raw, &env).map_err(|m| self.err(format!("vars.{k}"), m))
    }

    fn readiness(&self, name: &str, r: &ReadyDef) -> Result<Readiness, ManifestError> {
        let ms = Duration::from_millis;
        Ok(match r {
            ReadyDef::None => Readiness::Started,
            ReadyDef::Delay { delay_ms } => Readiness::Delay(ms(*delay_ms)),
            ReadyDef::Status { timeout_ms } => Readiness::Status {
                timeout: ms(*timeout_ms),
            },
            ReadyDef::Line { pattern, .. } if pattern.is_empty() => {
                return Err(self.err(
                    format!("process.{name}.ready.pattern"),
                    "kind = \"line\" needs a non-empty pattern, e.g. pattern = \"READY\"",
                ))
            }
            ReadyDef::Line {
                pattern,
                stream,
                timeout_ms,
            } => Readiness::Line {
                pattern: pattern.clone(),
                stream: match stream {
                    StreamDef::Any => None,
                    StreamDef::Stdout => Some(Stream::Stdout),
                    StreamDef::Stderr => Some(Stream::Stderr),
                },
                timeout: ms(*timeout_ms),
            },
        })
    }

    fn restart(&self, _name: &str, r: &RestartDef) -> Result<Restart, ManifestError> {
        Ok(Restart {
            policy: r.policy,
            max: r.max,
            backoff: Duration::from_millis(r.backoff_ms),
            backoff_max: Duration::from_millis(r.backoff_max_ms.max(r.backoff_ms)),
        })
    }

    /// Topological order (dependencies first; ties in name order, so it is stable).
    fn start_order(
        &self,
        specs: &BTreeMap<String, ProcSpec>,
    ) -> Result<Vec<String>, ManifestError> {
        let mut order: Vec<String> = Vec::new();
        let mut done: BTreeSet<&str> = BTreeSet::new();
        while order.len() < specs.len() {
            let next = specs.values().find(|s| {
                !done.contains(s.name.as_str()) && s.after.iter().all(|a| done.contains(a.as_str()))
            });
            match next {
                Some(s) => {
                    done.insert(&s.name);
                    order.push(s.name.clone());
                }
                None => {
                    let left: Vec<&ProcSpec> = specs
                        .values()
                        .filter(|s| !done.contains(s.name.as_str()))
                        .collect();
                    let cycle = find_cycle(&left);
                    return Err(self.err(
                        format!("process.{}.after", cycle[0]),
                        format!("cycle in `after`: {}", cycle.join(" -> ")),
                    ));
                }
            }
        }
        Ok(order)
    }
}

/// Walk `after` edges among the remaining (all on or leading to a cycle) until a
/// name repeats; return the cycle closed on itself.
fn find_cycle(left: &[&ProcSpec]) -> Vec<String> {
    let by_name: BTreeMap<&str, &ProcSpec> = left.iter().map(|s| (s.name.as_str(), *s)).collect();
    let mut path: Vec<String> = vec![left[0].name.clone()];
    loop {
        let cur = by_name[path.last().expect("non-empty").as_str()];
        let next = cur
            .after
            .iter()
            .find(|a| by_name.contains_key(a.as_str()))
            .expect("stuck processes have a stuck dependency");
        if let Some(i) = path.iter().position(|p| p == next) {
            let mut c = path[i..].to_vec();
            c.push(next.clone());
            return c;
        }
        path.push(next.clone());
    }
}

/// A manifest file as a TOML table, with everything it `extends` merged under it.
/// Each file is also parsed on its own first, so a mistake is reported against
/// the file and line where it is.
fn load_value(path: &Path, stack: &mut Vec<PathBuf>) -> Result<toml::Table, ManifestError> {
    let file_err = |key: &str, message: String| ManifestError {
        file: path.display().to_string(),
        key: key.into(),
        message,
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| file_err("(file)", format!("cannot read: {e}")))?;
    let own = Manifest::parse(&text, path)?;
    let canon = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    if stack.contains(&canon) {
        let chain: Vec<String> = stack.iter().map(|p| p.display().to_string()).collect();
        return Err(file_err(
            "extends",
            format!("cycle: {} -> {}", chain.join(" -> "), canon.display()),
        ));
    }
    stack.push(canon);
    let table: toml::Table = toml::from_str(&text).map_err(|e| syntax_error(&text, path, &e))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut merged = toml::Table::new();
    for (i, base) in own.extends.iter().enumerate() {
        let base_path = dir.join(base);
        if !base_path.is_file() {
            return Err(file_err(
                &format!("extends[{i}]"),
                format!("no manifest at {}", base_path.display()),
            ));
        }
        merge_table(&mut merged, load_value(&base_path, stack)?);
    }
    stack.pop();
    merge_table(&mut merged, table);
    merged.remove("extends");
    Ok(merged)
}

/// `over`'s keys replace `base`'s; tables (not arrays) merge recursively.
fn merge_table(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_table(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A TOML/serde error as a [`ManifestError`] naming the dotted key at the error's
/// position (e.g. `process.map-store.restart.policy`), the line and the problem.
fn syntax_error(text: &str, path: &Path, e: &toml::de::Error) -> ManifestError {
    let at = e.span().map(|r| r.start).unwrap_or(0).min(text.len());
    let line_no = text[..at].matches('\n').count() + 1;
    ManifestError {
        file: path.display().to_string(),
        key: key_at(text, at).unwrap_or_else(|| "(syntax)".into()),
        message: format!("line {line_no}: {}", e.message()),
    }
}

/// The dotted key being defined at byte `at`: the last `[table]` header before it,
/// then the `key =` names of the line (outer to inner inline tables).
fn key_at(text: &str, at: usize) -> Option<String> {
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let header = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && !l.starts_with("[["))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    let mut parts: Vec<String> = header.into_iter().collect();
    // Keys on this line before the error: `a = { b = { c = ` gives a.b.c; a key
    // whose inline table closed before the error position is dropped again.
    let mut depth_keys: Vec<String> = Vec::new();
    let mut word = String::new();
    let mut last_key: Option<String> = None;
    let mut in_str = false;
    for ch in text[line_start..at].chars() {
        match ch {
            '"' => in_str = !in_str,
            _ if in_str => {}
            '=' => {
                let k = word.trim().trim_matches('"').to_string();
                if !k.is_empty() {
                    last_key = Some(k);
                }
                word.clear();
            }
            '{' => {
                if let Some(k) = last_key.take() {
                    depth_keys.push(k);
                }
                word.clear();
            }
            '}' => {
                depth_keys.pop();
                last_key = None;
                word.clear();
            }
            ',' => {
                last_key = None;
                word.clear();
            }
            c => word.push(c),
        }
    }
    parts.extend(depth_keys);
    parts.extend(last_key);
    (!parts.is_empty()).then(|| parts.join("."))
}

fn absolute(p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(p))
            .unwrap_or_else(|_| p.to_path_buf())
    }
}

/// How to avoid a clash on a claim: set the variable it comes from.
fn claim_hint(raw: &str, process: &str) -> String {
    match referenced(raw).first().map(String::as_str) {
        Some("zenoh_listen") => format!(
            "--set zenoh.listen=tcp/127.0.0.1:PORT (or --set process.{process}.disabled=true)"
        ),
        Some("out") => "--out DIR".to_string(),
        Some(v) => format!("--set {v}=..."),
        None => format!("--set process.{process}.disabled=true"),
    }
}

/// Names referenced as `{name}` in `s`.
fn referenced(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = s;
    while let Some(i) = rest.find('{') {
        if rest[i..].starts_with("{{") {
            rest = &rest[i + 2..];
            continue;
        }
        match rest[i + 1..].find('}') {
            Some(j) => {
                out.push(rest[i + 1..i + 1 + j].to_string());
                rest = &rest[i + 2 + j..];
            }
            None => break,
        }
    }
    out
}

/// Replace `{name}` by its value; `{{` and `}}` are literal braces.
pub fn substitute(s: &str, vars: &BTreeMap<String, String>) -> Result<String, String> {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.char_indices().peekable();
    while let Some((i, c)) = chars.next() {
        match c {
            '{' if chars.peek().map(|p| p.1) == Some('{') => {
                chars.next();
                out.push('{');
            }
            '}' if chars.peek().map(|p| p.1) == Some('}') => {
                chars.next();
                out.push('}');
            }
            '{' => {
                let Some(j) = s[i + 1..].find('}') else {
                    return Err(format!(
                        "unclosed '{{' in {s:?} (write {{{{ for a literal brace)"
                    ));
                };
                let name = &s[i + 1..i + 1 + j];
                match vars.get(name) {
                    Some(v) => out.push_str(v),
                    None => {
                        return Err(format!(
                            "unknown variable {{{name}}} in {s:?} (known: {})",
                            vars.keys().cloned().collect::<Vec<_>>().join(", ")
                        ))
                    }
                }
                while let Some((k, _)) = chars.peek() {
                    if *k <= i + 1 + j {
                        chars.next();
                    } else {
                        break;
                    }
                }
            }
            '}' => {
                return Err(format!(
                    "stray '}}' in {s:?} (write }}}} for a literal brace)"
                ))
            }
            c => out.push(c),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bins() -> BinSearch {
        BinSearch {
            dirs: vec![],
            allow_missing: true,
        }
    }

    fn parse(text: &str) -> Manifest {
        Manifest::parse(text, Path::new("launch/test.toml")).unwrap()
    }

    const SIM: &str = r#"
robot_id = "r7"
clock = "lockstep"
out = "out/x"
main = "planner"

[vars]
world = "{manifest_dir}/worlds/w.toml"
store = "{out}/map.db"
sensing = "world"

[roles]
core = "spiking-core"
robot = "robot-sim"

[process.spiking-core]
role = "core"
args = ["--robot", "{robot}", "--clock", "{clock}"]
ready = { kind = "line", pattern = "READY" }

[process.spinnaker-link]
role = "core"
after = ["board-emu"]

[process.board-emu]
with = "spinnaker-link"

[process.robot-sim]
role = "robot"
args = ["--world", "{world}"]

[process.robot-link]
role = "robot"
vars = { sensing = "scan" }

[process.map-store]
args = ["--store", "{store}"]
restart = { policy = "on-failure", max = 2, backoff_ms = 100 }

[process.planner]
binary = "global-planner"
after = ["core", "robot", "map-store"]
"#;

    #[test]
    fn resolves_roles_order_and_variables() {
        let plan = parse(SIM)
            .resolve(Some(Path::new("/tmp/o")), &bins())
            .unwrap();
        let names: Vec<&str> = plan.processes.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["map-store", "robot-sim", "spiking-core", "planner"]);
        let core = plan.process("spiking-core").unwrap();
        assert_eq!(core.args, ["--robot", "r7", "--clock", "lockstep"]);
        assert_eq!(
            core.ready,
            Readiness::Line {
                pattern: "READY".into(),
                stream: None,
                timeout: Duration::from_secs(30)
            }
        );
        assert_eq!(
            plan.process("map-store").unwrap().args,
            ["--store", "/tmp/o/map.db"]
        );
        let world = &plan.process("robot-sim").unwrap().args[1];
        assert!(
            world.ends_with("launch/worlds/w.toml") && world.starts_with('/'),
            "{world}"
        );
        let planner = plan.process("planner").unwrap();
        assert_eq!(planner.binary, "global-planner");
        assert_eq!(planner.after, ["spiking-core", "robot-sim", "map-store"]);
        assert_eq!(plan.main.as_deref(), Some("planner"));
        let r = &plan.process("map-store").unwrap().restart;
        assert_eq!((r.policy, r.max), (RestartPolicy::OnFailure, 2));
        assert_eq!(r.delay(1), Duration::from_millis(100));
        assert_eq!(r.delay(3), Duration::from_millis(400));
    }

    #[test]
    fn set_swaps_a_role_and_brings_companions() {
        let mut m = parse(SIM);
        m.set("core=spinnaker-link").unwrap();
        m.set("robot=robot-link").unwrap();
        m.set("robot_id=r9").unwrap();
        m.set("world=/w.toml").unwrap();
        let plan = m.resolve(None, &bins()).unwrap();
        let names: Vec<&str> = plan.processes.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "board-emu",
                "map-store",
                "robot-link",
                "spinnaker-link",
                "planner"
            ]
        );
        assert_eq!(plan.robot_id, "r9");
        assert_eq!(plan.vars["world"], "/w.toml");
        // robot-link brings its planner rules...
        assert_eq!(plan.vars["sensing"], "scan");
        // ...unless --set says otherwise; robot-sim leaves the default.
        m.set("sensing=other").unwrap();
        assert_eq!(m.resolve(None, &bins()).unwrap().vars["sensing"], "other");
        assert_eq!(
            parse(SIM).resolve(None, &bins()).unwrap().vars["sensing"],
            "world"
        );
    }

    fn err_of(text: &str, sets: &[&str]) -> String {
        let mut m = match Manifest::parse(text, Path::new("launch/test.toml")) {
            Ok(m) => m,
            Err(e) => return e.to_string(),
        };
        for s in sets {
            if let Err(e) = m.set(s) {
                return e.to_string();
            }
        }
        m.resolve(None, &bins()).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_file_key_and_expectation() {
        let e = err_of(SIM, &["core=nonesuch"]);
        assert!(
            e.starts_with("launch/test.toml: roles.core: no process \"nonesuch\""),
            "{e}"
        );
        assert!(e.contains("spiking-core, spinnaker-link"), "{e}");

        let e = err_of(SIM, &["core=robot-sim"]);
        assert!(
            e.contains("roles.core: process \"robot-sim\" fills role \"robot\""),
            "{e}"
        );

        let e = err_of(SIM, &["colour=red"]);
        assert!(
            e.contains("--set colour=red: unknown key \"colour\""),
            "{e}"
        );

        let e = err_of(&SIM.replace("\"{world}\"", "\"{wrld}\""), &[]);
        assert!(
            e.contains("process.robot-sim.args[1]: unknown variable {wrld}"),
            "{e}"
        );
        assert!(e.contains("known: "), "{e}");

        let e = err_of(
            &SIM.replace(
                "after = [\"core\", \"robot\", \"map-store\"]",
                "after = [\"core\", \"mapstore\"]",
            ),
            &[],
        );
        assert!(
            e.contains("process.planner.after[1]: unknown process or role \"mapstore\""),
            "{e}"
        );

        let e = err_of(&SIM.replace("aft", "aftr"), &[]);
        assert!(e.starts_with("launch/test.toml: process."), "{e}");
        assert!(e.contains("unknown field `aftrer`"), "{e}");

        let e = err_of(
            &SIM.replace("policy = \"on-failure\"", "policy = \"sometimes\""),
            &[],
        );
        assert!(
            e.contains("process.map-store.restart.policy: line ")
                && e.contains(
                    "unknown variant `sometimes`, expected one of `never`, `on-failure`, `always`"
                ),
            "{e}"
        );
        let e = err_of(
            &SIM.replace("kind = \"line\", pattern", "kind = \"lines\", pattern"),
            &[],
        );
        assert!(
            e.contains("process.spiking-core.ready.kind: line ")
                && e.contains(
                    "unknown variant `lines`, expected one of `none`, `status`, `line`, `delay`"
                ),
            "{e}"
        );

        let e = err_of(
            &SIM.replace("kind = \"line\", pattern = \"READY\"", "kind = \"line\""),
            &[],
        );
        assert!(
            e.contains("process.spiking-core.ready: line ")
                && e.contains("missing field `pattern`"),
            "{e}"
        );

        let e = err_of(SIM, &["robot_id=a/b"]);
        assert!(e.contains("robot_id: robot id \"a/b\""), "{e}");

        let e = err_of(
            &SIM.replace("clock = \"lockstep\"", "clock = \"fast\""),
            &[],
        );
        assert!(
            e.contains(": clock: line ") && e.contains("lockstep") && e.contains("realtime"),
            "{e}"
        );
    }

    #[test]
    fn extends_merges_tables_and_names_the_file_of_a_mistake() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("base")).unwrap();
        std::fs::write(
            dir.path().join("base/sim.toml"),
            "clock = \"lockstep\"\n[vars]\nworld = \"a.toml\"\nspeed = \"1\"\n\
             [process.a]\nargs = [\"{world}\"]\nready = { kind = \"status\" }\n[process.b]\n",
        )
        .unwrap();
        let top = dir.path().join("six.toml");
        std::fs::write(
            &top,
            "extends = [\"base/sim.toml\"]\n[vars]\nworld = \"b.toml\"\n[process.b]\ndisabled = true\n",
        )
        .unwrap();
        let m = Manifest::load(&top).unwrap();
        assert_eq!(m.vars["world"], "b.toml");
        assert_eq!(m.vars["speed"], "1");
        assert_eq!(
            m.processes["a"].ready,
            ReadyDef::Status { timeout_ms: 30_000 }
        );
        assert!(m.processes["b"].disabled);
        assert_eq!(m.path, top);

        std::fs::write(
            dir.path().join("base/sim.toml"),
            "[process.a]\nrestart = { policy = \"later\" }\n",
        )
        .unwrap();
        let e = Manifest::load(&top).unwrap_err().to_string();
        assert!(
            e.contains("base/sim.toml: process.a.restart.policy: line 2: unknown variant `later`"),
            "{e}"
        );

        std::fs::write(
            dir.path().join("base/sim.toml"),
            "extends = [\"../six.toml\"]\n",
        )
        .unwrap();
        let e = Manifest::load(&top).unwrap_err().to_string();
        assert!(e.contains("extends: cycle: "), "{e}");

        std::fs::write(&top, "extends = [\"nope.toml\"]\n").unwrap();
        let e = Manifest::load(&top).unwrap_err().to_string();
        assert!(e.contains("six.toml: extends[0]: no manifest at "), "{e}");
    }

    #[test]
    fn cycles_are_reported_with_their_path() {
        let text = r#"
[process.a]
after = ["b"]
[process.b]
after = ["c"]
[process.c]
after = ["a"]
[process.d]
"#;
        let e = err_of(text, &[]);
        assert!(e.contains("cycle in `after`: a -> b -> c -> a"), "{e}");
        let e = err_of("[vars]\nx = \"{y}\"\ny = \"{x}\"\n[process.a]\n", &[]);
        assert!(e.contains("cycle: x -> y -> x"), "{e}");
    }

    #[test]
    fn missing_binary_is_named() {
        let m = parse("[process.a]\nbinary = \"no-such-binary-hipponav\"\n");
        let e = m
            .resolve(
                None,
                &BinSearch {
                    dirs: vec!["/nonexistent".into()],
                    allow_missing: false,
                },
            )
            .unwrap_err();
        let e = e.to_string();
        assert!(e.contains("process.a.binary: binary \"no-such-binary-hipponav\" not found in /nonexistent or PATH"), "{e}");
        // Bare names are found on PATH.
        let m = parse("[process.a]\nbinary = \"sh\"\n");
        let plan = m.resolve(None, &BinSearch::default()).unwrap();
        assert!(plan.processes[0].program.is_absolute());
    }

    #[test]
    fn substitution_handles_braces() {
        let mut v = BTreeMap::new();
        v.insert("a".to_string(), "X".to_string());
        assert_eq!(substitute("{a}-{{a}}-{a}", &v).unwrap(), "X-{a}-X");
        assert!(substitute("{a", &v).unwrap_err().contains("unclosed"));
        assert!(substitute("a}", &v).unwrap_err().contains("stray"));
        assert_eq!(substitute("é{a}ü", &v).unwrap(), "éXü");
    }

    #[test]
    fn inactive_dependency_and_main_are_errors() {
        let e = err_of(
            &SIM.replace("[process.planner]", "[process.planner]\n# x")
                .replace("\"map-store\"]", "\"robot-link\"]"),
            &[],
        );
        assert!(
            e.contains("process.planner.after[2]: \"robot-link\" is not active"),
            "{e}"
        );
        let e = err_of(SIM, &["main=robot-link"]);
        assert!(
            e.contains("main: process \"robot-link\" is not active"),
            "{e}"
        );
    }
}
