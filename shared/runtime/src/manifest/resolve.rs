//! [`Manifest::resolve`]: the manifest checked as a whole and turned into a
//! [`Plan`], in named steps — roles, active processes, variables, the main
//! process, one [`ProcSpec`] per active process, the topic rules, start order.
use super::vars::{referenced, substitute};
use super::*;

impl Manifest {
    /// Check everything and build the plan. `out` overrides the manifest's `out`.
    pub fn resolve(&self, out: Option<&Path>, bins: &BinSearch) -> Result<Plan, ManifestError> {
        vocab::validate_robot_id(&self.robot_id).map_err(|m| self.err("robot_id", m))?;
        let out_dir = absolute(&out.map_or_else(|| PathBuf::from(&self.out), Path::to_path_buf));
        let manifest_dir = absolute(
            self.path
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new(".")),
        );
        self.check_roles()?;
        let active = self.active_processes()?;
        let security = self.zenoh_security(&manifest_dir)?;
        let vars = self.variables(&active, &out_dir, &manifest_dir)?;
        let main = self.main_process(&active)?;
        let mut specs: BTreeMap<String, ProcSpec> = BTreeMap::new();
        for name in &active {
            specs.insert(
                name.to_string(),
                self.process_spec(name, &active, &vars, bins)?,
            );
        }
        crate::topology::check(&self.topics, specs.values(), |k, m| self.err(k, m))?;
        self.add_before_edges(&active, &mut specs)?;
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
            security,
            vars,
            bus_prefix: None,
        })
    }

    /// `[zenoh]`'s TLS, users and roles, every file checked (docs/remote.md): a
    /// bad certificate or role entry stops the launch before anything starts.
    fn zenoh_security(&self, manifest_dir: &Path) -> Result<bus::zenoh::Security, ManifestError> {
        let z = &self.zenoh;
        let sec = z.security(&self.robot_id, manifest_dir);
        if z.allow_remote_commands && !z.roles.is_empty() && sec.operators().is_empty() {
            return Err(self.err(
                "zenoh.allow_remote_commands",
                "true but [zenoh.roles] names no operator: with roles, remote commands are \
                 accepted from operators only (add operator = [\"USER\"], drop this flag)",
            ));
        }
        sec.check(&z.listen, &z.connect).map_err(|e| {
            self.err(
                "zenoh",
                e.to_string().trim_start_matches("zenoh: ").to_string(),
            )
        })?;
        Ok(sec)
    }

    /// Every role names a declared process that may fill it; every process's
    /// role is declared and its `with` companion exists.
    fn check_roles(&self) -> Result<(), ManifestError> {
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
        Ok(())
    }

    /// The processes that run: not disabled, selected by their role (if any), and
    /// (for companions) with their `with` process running.
    fn active_processes(&self) -> Result<BTreeSet<&str>, ManifestError> {
        let mut active: BTreeSet<&str> = BTreeSet::new();
        // A process with a role runs only if the role names it; others always run.
        let role_filled_by = |name: &str, p: &ProcessDef| -> bool {
            match &p.role {
                Some(r) => self.roles.get(r).map(String::as_str) == Some(name),
                None => true,
            }
        };
        self.check_ros2()?;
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
        Ok(active)
    }

    /// Builtin variables (`robot`, `clock`, `out`, `manifest_dir`, zenoh settings),
    /// then the manifest's `vars` and those of active processes, resolved.
    fn variables(
        &self,
        active: &BTreeSet<&str>,
        out_dir: &Path,
        manifest_dir: &Path,
    ) -> Result<BTreeMap<String, String>, ManifestError> {
        let mut vars: BTreeMap<String, String> = BTreeMap::new();
        vars.insert("robot".into(), self.robot_id.clone());
        vars.insert("clock".into(), self.clock.as_str().into());
        vars.insert("out".into(), out_dir.display().to_string());
        vars.insert("manifest_dir".into(), manifest_dir.display().to_string());
        vars.insert("zenoh_listen".into(), self.zenoh.listen.join(","));
        vars.insert("zenoh_connect".into(), self.zenoh.connect.join(","));
        vars.insert(
            "allow_remote_commands".into(),
            self.zenoh.remote_commands().to_string(),
        );
        // The remote door (docs/remote.md): file paths and user names, never passwords.
        let sec = self.zenoh.security(&self.robot_id, manifest_dir);
        let tls = sec.tls.clone().unwrap_or_default();
        let path = |p: &Option<PathBuf>| {
            p.as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default()
        };
        vars.insert("zenoh_tls_cert".into(), path(&tls.cert));
        vars.insert("zenoh_tls_key".into(), path(&tls.key));
        vars.insert("zenoh_tls_ca".into(), path(&tls.ca));
        vars.insert("zenoh_mutual_tls".into(), tls.mutual.to_string());
        vars.insert("zenoh_users".into(), path(&sec.users_file));
        let role = |r: &str| sec.roles.get(r).map(|u| u.join(",")).unwrap_or_default();
        vars.insert("zenoh_viewers".into(), role("viewer"));
        vars.insert("zenoh_operators".into(), role("operator"));
        vars.insert("ros2_domain_id".into(), self.ros2.domain_id.to_string());
        vars.insert("ros2_router".into(), self.ros2.router.trim().to_string());
        vars.insert("ros2_prefix".into(), self.ros2.prefix.trim().to_string());
        // Variables provided by active processes (`process.X.vars`).
        let mut eff = self.clone();
        let mut provided: BTreeMap<&str, &str> = BTreeMap::new();
        for name in active {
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
        Ok(vars)
    }

    /// The process named by `main` (a process or a role), which must be active.
    fn main_process(&self, active: &BTreeSet<&str>) -> Result<Option<String>, ManifestError> {
        Ok(match &self.main {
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
        })
    }

    /// The resolved spec of active process `name`: `after` targets, arguments and
    /// environment substituted, binary found, readiness, restart, claims, inputs.
    fn process_spec(
        &self,
        name: &str,
        active: &BTreeSet<&str>,
        vars: &BTreeMap<String, String>,
        bins: &BinSearch,
    ) -> Result<ProcSpec, ManifestError> {
        let p = &self.processes[name];
        let key = |k: &str| format!("process.{name}.{k}");
        let after = self.after_of(name, p, active)?;
        let args = p
            .args
            .iter()
            .enumerate()
            .map(|(i, a)| {
                substitute(a, vars).map_err(|m| self.err(format!("{}[{i}]", key("args")), m))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let env = p
            .env
            .iter()
            .map(|(k, v)| {
                substitute(v, vars)
                    .map(|v| (k.clone(), v))
                    .map_err(|m| self.err(format!("{}.{k}", key("env")), m))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let binary = match &p.binary {
            Some(b) => substitute(b, vars).map_err(|m| self.err(key("binary"), m))?,
            None => name.to_string(),
        };
        let program = bins.find(&binary).map_err(|m| self.err(key("binary"), m))?;
        let ready = self.readiness(name, &p.ready)?;
        let restart = self.restart(name, &p.restart)?;
        let claims = self.claims_of(name, p, vars)?;
        let inputs = self.inputs_of(name, p, vars)?;
        let placement = self.placement_of(name, p, vars)?;
        Ok(ProcSpec {
            name: name.to_string(),
            role: p.role.clone(),
            binary,
            program,
            args,
            env,
            after,
            early: p.early,
            background: p.background,
            placement,
            ready,
            restart,
            optional: p.optional,
            publishes: p.publishes.clone(),
            subscribes: p.subscribes.clone(),
            claims,
            inputs,
        })
    }

    /// `cpus` and `sched` of process `name`: substituted, parsed, and checked
    /// against this machine and user (a CPU the launcher cannot use, a real-time
    /// priority it may not give, are errors here, before anything starts).
    fn placement_of(
        &self,
        name: &str,
        p: &ProcessDef,
        vars: &BTreeMap<String, String>,
    ) -> Result<crate::placement::Placement, ManifestError> {
        use crate::placement::{check_cpus, check_sched, parse_cpus, Placement, Sched};
        let key = |k: &str| format!("process.{name}.{k}");
        let value = |k: &str, v: &Option<String>| -> Result<Option<String>, ManifestError> {
            v.as_ref()
                .map(|v| substitute(v, vars).map_err(|m| self.err(key(k), m)))
                .transpose()
        };
        let cpus = value("cpus", &p.cpus)?
            .map(|v| {
                parse_cpus(&v)
                    .and_then(|c| check_cpus(&c).map(|_| c))
                    .map_err(|m| self.err(key("cpus"), m))
            })
            .transpose()?;
        let sched = value("sched", &p.sched)?
            .map(|v| {
                Sched::parse(&v)
                    .and_then(|s| check_sched(s).map(|_| s))
                    .map_err(|m| self.err(key("sched"), m))
            })
            .transpose()?;
        if sched.is_some() && p.background {
            return Err(self.err(
                key("sched"),
                "set together with `background = true`, which already gives the process its policy (SCHED_IDLE once ready): keep one of the two",
            ));
        }
        Ok(Placement { cpus, sched })
    }

    /// `after` of process `name`: role names replaced by the process filling
    /// the role; every target active and not the process itself.
    fn after_of(
        &self,
        name: &str,
        p: &ProcessDef,
        active: &BTreeSet<&str>,
    ) -> Result<Vec<String>, ManifestError> {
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
            if target == name {
                return Err(self.err(
                    format!("{}[{i}]", key("after")),
                    "a process cannot come after itself",
                ));
            }
            if !after.contains(&target) {
                after.push(target);
            }
        }
        Ok(after)
    }

    /// `claims` of process `name`, substituted and split (`a,b` is two claims).
    fn claims_of(
        &self,
        name: &str,
        p: &ProcessDef,
        vars: &BTreeMap<String, String>,
    ) -> Result<Vec<crate::claims::Claim>, ManifestError> {
        let key = |k: &str| format!("process.{name}.{k}");
        let mut claims = Vec::new();
        for (i, raw) in p.claims.iter().enumerate() {
            let k = format!("{}[{i}]", key("claims"));
            let v = substitute(raw, vars).map_err(|m| self.err(&k, m))?;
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
        Ok(claims)
    }

    /// `inputs` of process `name` (`world:PATH`, `file:PATH`, `dir:PATH`), substituted.
    fn inputs_of(
        &self,
        name: &str,
        p: &ProcessDef,
        vars: &BTreeMap<String, String>,
    ) -> Result<Vec<Input>, ManifestError> {
        let key = |k: &str| format!("process.{name}.{k}");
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
            let path = substitute(path, vars).map_err(|m| self.err(&k, m))?;
            inputs.push(Input {
                kind: kind.to_string(),
                path: PathBuf::from(path),
                key: k,
                var: referenced(raw).into_iter().next(),
            });
        }
        Ok(inputs)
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

    /// `before` edges: the target waits for this process (when both are active).
    fn add_before_edges(
        &self,
        active: &BTreeSet<&str>,
        specs: &mut BTreeMap<String, ProcSpec>,
    ) -> Result<(), ManifestError> {
        for name in active {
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
        Ok(())
    }

    /// The ROS name rules (docs/ros2.md), checked before anything starts.
    fn check_ros2(&self) -> Result<(), ManifestError> {
        let r = &self.ros2;
        if !r.enabled {
            return Ok(());
        }
        if r.domain_id > 232 {
            return Err(self.err(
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
            return Err(self.err(
                "ros2.prefix",
                format!("{:?}: expected ROS name parts of a-z, A-Z, 0-9, '_' (not starting with a digit), e.g. \"hipponav\"", r.prefix),
            ));
        }
        if !token_ok(&self.robot_id) {
            return Err(self.err(
                "robot_id",
                format!("{:?}: ROS 2 topics are /<prefix>/<robot_id>/...: use a-z, A-Z, 0-9, '_' (no '-') with ros2.enabled", self.robot_id),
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
            return Err(self.err(
                "ros2.router",
                format!(
                    "{:?}: expected a Zenoh endpoint PROTO/HOST:PORT, e.g. tcp/localhost:7447",
                    r.router
                ),
            ));
        }
        Ok(())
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

pub(super) fn absolute(p: &Path) -> PathBuf {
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
