//! `--set KEY=VALUE` overrides of a loaded manifest.
use super::resolve::absolute;
use super::*;

impl Manifest {
    /// Apply one `KEY=VALUE` override (`--set`). Keys:
    /// a role name or `roles.ROLE` (which process fills it), a variable name or
    /// `vars.NAME` (the qualified form may add a new one), `robot_id`, `clock`, `out`,
    /// `main`, `grace_ms`, `zenoh.listen` / `zenoh.connect` (comma-separated),
    /// `zenoh.allow_remote_commands`, `zenoh.tls.cert` / `.key` / `.ca` (paths relative
    /// to the current directory), `zenoh.tls.mutual`, `zenoh.users`,
    /// `zenoh.roles.viewer` / `zenoh.roles.operator` (comma-separated users),
    /// `process.NAME.disabled`, `process.NAME.optional`, `process.NAME.early`,
    /// `process.NAME.background`, `process.NAME.cpus`, `process.NAME.sched`,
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
            // Paths given here are relative to the current directory.
            "zenoh.tls.cert" | "zenoh.tls.key" | "zenoh.tls.ca" => {
                let p = Some(absolute(Path::new(&value)).display().to_string())
                    .filter(|_| !value.is_empty());
                let t = self.zenoh.tls.get_or_insert_with(Default::default);
                match key {
                    "zenoh.tls.cert" => t.cert = p,
                    "zenoh.tls.key" => t.key = p,
                    _ => t.ca = p,
                }
            }
            "zenoh.tls.mutual" => {
                let m = bool_of(self, &value)?;
                self.zenoh.tls.get_or_insert_with(Default::default).mutual = m;
            }
            "zenoh.users" => {
                self.zenoh.users = Some(absolute(Path::new(&value)).display().to_string())
                    .filter(|_| !value.is_empty())
            }
            "zenoh.roles.viewer" | "zenoh.roles.operator" => {
                let role = key.trim_start_matches("zenoh.roles.").to_string();
                self.zenoh.roles.insert(role, list(&value));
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
                            "expected process.NAME.disabled, process.NAME.optional, process.NAME.early, process.NAME.background, process.NAME.binary, process.NAME.cpus or process.NAME.sched".into(),
                        ));
                    };
                    let flag = match field {
                        "disabled" | "optional" | "early" | "background" => {
                            Some(bool_of(self, &value)?)
                        }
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
                        ("early", Some(e)) => p.early = e,
                        ("background", Some(b)) => p.background = b,
                        ("binary", _) => p.binary = Some(value),
                        ("cpus", _) => p.cpus = Some(value).filter(|v| !v.trim().is_empty()),
                        ("sched", _) => p.sched = Some(value).filter(|v| !v.trim().is_empty()),
                        _ => {
                            return Err(bad(
                                self,
                                format!(
                                    "process field {field:?} cannot be set here (use disabled, optional, early, background, binary, cpus or sched)"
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
}
