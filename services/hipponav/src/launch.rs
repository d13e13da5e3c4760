//! `hipponav launch FILE`: start the multi-process runtime described by a launch
//! manifest (`launch/*.toml`, format in `launch/README.md`) and supervise it until
//! the main process finishes. The machinery is in `runtime::{manifest, supervisor,
//! claims}`; this module is the command line around it: overrides, pre-flight
//! checks (also `--dry-run`), isolation from other runs, the output directory,
//! what is printed (quiet / default / verbose), and the outcome with its exit code.
use crate::console;
use crate::outcome::{self, Verdict};
use anyhow::Context;
use runtime::claims::{self, Claim, Held};
use runtime::exit;
use runtime::manifest::{BinSearch, Manifest, Plan, Readiness, RestartPolicy, Stream};
use runtime::supervisor::{
    self, describe_exit, log_level, Options, Outcome, Report, Sink, StatusNote,
};
use std::path::{Path, PathBuf};

/// Start the processes of a launch manifest and supervise them.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  hipponav launch launch/sim-6x6.toml --out /tmp/six
  hipponav launch launch/sim-6x6.toml --set robot=robot-link --out /tmp/swap   # swap the robot role
  hipponav launch launch/sim-4x4.toml --set world=launch/worlds/robotDemo.toml --dry-run

Prints a start line, one line per iteration, warnings and the result; each
process's output goes to <out>/logs/<process>.log (-v also streams it).
Concurrent launches are isolated (own bus namespace); one that needs the same
output directory, local port, robot or board as a running one is refused.

Exit codes: 0 goal reached, 2 goal unachievable, 1 failed, 78 permanent failure
(bad input or configuration, a device that does not answer; also a failed
pre-flight check), 64 usage error, 130 interrupted.
Manifest format: launch/README.md. Writes <out>/launch.json.")]
pub struct Args {
    /// The launch manifest (TOML).
    pub file: PathBuf,
    /// Override a manifest value. KEY is a role (`robot=robot-link`, `core=spinnaker-link`),
    /// a variable (`world=FILE`), `robot_id`, `clock`, `main`, `grace_ms`, `zenoh.listen`
    /// (comma-separated endpoints), `zenoh.allow_remote_commands`, `zenoh.tls.cert|key|ca|mutual`,
    /// `zenoh.users`, `zenoh.roles.viewer|operator` (docs/remote.md), `process.NAME.disabled`,
    /// `process.NAME.optional`, `process.NAME.binary`, or `vars.NAME` / `roles.NAME`. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output directory (default: the manifest's `out`). Created if missing; one run at a time.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run the pre-flight checks and print what would be started, without starting anything.
    #[arg(long)]
    pub dry_run: bool,
    /// Also stream every process's log and the launcher's own steps.
    #[arg(short, long)]
    pub verbose: bool,
    /// Print the result only.
    #[arg(short, long, conflicts_with = "verbose")]
    pub quiet: bool,
    /// iceoryx2 namespace of this run (default: a fresh one per launch, so
    /// concurrent runs never see each other's messages). Two launches with the
    /// same prefix and robot id are refused.
    #[arg(long, env = "HIPPONAV_BUS_PREFIX", value_name = "NAME")]
    pub bus_prefix: Option<String>,
    /// Record every topic of the run into this MCAP file (the manifest's `recorder`
    /// process; docs/recording.md). Inspect with `hipponav record info`, re-run with
    /// `hipponav replay FILE --check`.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// The planner (the manifest variable `planner`): `paper` or `wavefront`
    /// (docs/wavefront.md).
    #[arg(long, value_enum)]
    pub planner: Option<runtime::cli::PlannerArg>,
    /// Start the core from a learned memory (a final_w.txt of the same grid size; the
    /// manifest variable `memory`, docs/wavefront.md#a-shared-map).
    #[arg(long, value_name = "FILE")]
    pub memory: Option<PathBuf>,
}

/// Tag of a launch's own bus domain ([`bus::fresh_prefix`]).
pub(crate) const DOMAIN_TAG: &str = "hn";

pub fn main(args: Args) -> anyhow::Result<i32> {
    let t_main = std::time::Instant::now();
    console::set_level(args.quiet, args.verbose as u8);
    let mut manifest = Manifest::load(&args.file).map_err(exit::permanent)?;
    for s in &args.set {
        if let Err(e) = manifest.set(s) {
            console::error(&format!("hipponav launch: error: {e}"));
            return Ok(exit::USAGE);
        }
    }
    if let Some(f) = &args.record {
        crate::record::enable_in_manifest(&mut manifest, f).map_err(exit::permanent)?;
    }
    if let Some(p) = args.planner {
        let name = match p {
            runtime::cli::PlannerArg::Paper => "paper",
            runtime::cli::PlannerArg::Wavefront => "wavefront",
        };
        manifest
            .set(&format!("vars.planner={name}"))
            .map_err(exit::permanent)?;
    }
    if let Some(f) = &args.memory {
        if !f.is_file() {
            return Err(exit::permanent(anyhow::anyhow!(
                "--memory {}: no such file",
                f.display()
            )));
        }
        let abs = std::fs::canonicalize(f).unwrap_or_else(|_| f.clone());
        manifest
            .set(&format!("vars.memory={}", abs.display()))
            .map_err(exit::permanent)?;
    }
    let mut bins = BinSearch::next_to_current_exe();
    bins.allow_missing = args.dry_run;
    let mut plan = manifest
        .resolve(args.out.as_deref(), &bins)
        .map_err(exit::permanent)?;
    let fresh_domain = args.bus_prefix.as_deref().is_none_or(|s| s.is_empty());
    plan.bus_prefix = Some(match args.bus_prefix.as_deref().filter(|s| !s.is_empty()) {
        Some(p) => p.to_string(),
        None => bus::fresh_prefix(DOMAIN_TAG),
    });
    let claims = run_claims(&plan);

    if args.dry_run {
        print_plan(&plan, &bins);
        print_exposure(&plan);
        let problems = preflight(&plan, &claims, true);
        if problems.is_empty() {
            println!("pre-flight: ok (inputs parse, --out usable, ports and devices free)");
            return Ok(exit::OK);
        }
        for p in &problems {
            println!("pre-flight: {p}");
        }
        return Ok(exit::PERMANENT);
    }
    let problems = preflight(&plan, &claims, false);
    if !problems.is_empty() {
        return Err(exit::permanent(anyhow::anyhow!(
            "pre-flight check failed, nothing was started:\n  {}",
            problems.join("\n  ")
        )));
    }
    warn_if_exposed(&plan);
    std::fs::create_dir_all(&plan.out)
        .with_context(|| format!("creating output directory {}", plan.out.display()))
        .map_err(exit::permanent)?;
    // Isolation: this run owns its output directory and every claim until it ends.
    let note = format!(
        "hipponav launch {} --out {}",
        plan.manifest.display(),
        plan.out.display()
    );
    let mut held = Held::default();
    claims::lock_out(&plan.out, &mut held, &note).map_err(exit::permanent)?;
    claims::take(&claims, &mut held, &note).map_err(exit::permanent)?;

    if args.record.is_some() {
        crate::record::write_launch_meta(&plan).map_err(exit::permanent)?;
    }
    let report_path = plan.out.join("launch.json");
    let log_dir = plan.out.join("logs");
    console::info(&format!(
        "hipponav launch {}: robot {}, {} clock, out {} (logs in logs/, bus {})",
        plan.manifest.display(),
        plan.robot_id,
        plan.clock.as_str(),
        plan.out.display(),
        plan.bus_prefix.as_deref().unwrap_or("-"),
    ));
    if let Some(url) = viewer_url(&plan) {
        console::info(&format!("live view: {url} (docs/viewer.md)"));
    }
    let mut opts = Options::new(runtime::shutdown::flag(), Box::<ConsoleSink>::default());
    opts.report_path = Some(report_path.clone());
    opts.log_dir = Some(log_dir);
    // Watch the status topic (before any child starts: the bus has no history)
    // and the planner's checkpoints (one progress line per iteration). Only
    // `ready = { kind = "status" }` needs the bus; otherwise a problem is a warning.
    let needs_status = plan
        .processes
        .iter()
        .any(|p| matches!(p.ready, Readiness::Status { .. }));
    match bus_probe(&plan) {
        Ok(probe) => opts.status = Some(probe),
        Err(e) if needs_status => {
            return Err(e.context("watching the status topic for `ready = { kind = \"status\" }`"))
        }
        Err(e) => console::warn(&format!("warning: not watching the status topic: {e:#}")),
    }
    // Where the command's time goes beside the processes' own (launch.json wall_s).
    let setup_us = t_main.elapsed().as_micros() as u64;
    let report = supervisor::run(&plan, opts)?;
    let run_us = t_main.elapsed().as_micros() as u64 - setup_us;
    drop(held);
    let gone = |s: &str| matches!(s, "exited" | "failed" | "not-started");
    if fresh_domain && report.processes.iter().all(|p| gone(&p.state)) {
        // Our own namespace, every process gone: leave nothing behind.
        if let Some(p) = &plan.bus_prefix {
            match bus::remove_domain(p) {
                Ok(n) => tracing::debug!(prefix = %p, removed = n, "bus domain removed"),
                Err(e) => tracing::debug!(prefix = %p, "removing the bus domain: {e}"),
            }
        }
    }
    // Domains of launches (and fleets) killed before they could remove theirs.
    let tags = [DOMAIN_TAG, crate::fleet::DOMAIN_TAG];
    match bus::sweep_dead_domains(&tags, std::time::Duration::from_secs(60)) {
        Ok(v) if !v.is_empty() => {
            tracing::debug!(domains = ?v, "dead launches' bus domains removed")
        }
        Ok(_) => {}
        Err(e) => tracing::debug!("sweeping dead launches' bus domains: {e}"),
    }
    let verdict = verdict(&plan, &report);
    print_summary(&plan, &report, &report_path, &verdict);
    tracing::debug!(
        setup_us,
        run_us,
        end_us = t_main.elapsed().as_micros() as u64 - setup_us - run_us,
        "launcher phases (manifest to first spawn, supervision, cleanup and summary)"
    );
    Ok(verdict.exit_code())
}

/// The page of the run's `viewer` process (its `--listen`), if one runs.
fn viewer_url(plan: &Plan) -> Option<String> {
    let p = plan.processes.iter().find(|p| p.binary == "viewer")?;
    let listen = p
        .args
        .windows(2)
        .find(|w| w[0] == "--listen")
        .map_or(webview::DEFAULT_LISTEN.to_string(), |w| w[1].clone());
    Some(format!("http://{listen}/"))
}

/// Everything this run takes exclusively: the processes' claims and its bus
/// namespace for its robot id.
fn run_claims(plan: &Plan) -> Vec<Claim> {
    let mut v: Vec<Claim> = plan
        .processes
        .iter()
        .flat_map(|p| p.claims.iter().cloned())
        .collect();
    if let Some(b) = &plan.bus_prefix {
        v.push(Claim {
            what: format!("bus/{b}/{}", plan.robot_id),
            by: "launch".into(),
            hint: "another --bus-prefix (or leave it unset for a fresh one)".into(),
        });
    }
    v
}

/// Every check that can be made before anything starts; the problems found.
/// `dry`: do not create or keep anything.
fn preflight(plan: &Plan, claims_: &[Claim], dry: bool) -> Vec<String> {
    let mut problems = Vec::new();
    // Inputs, once per file (several processes read the world).
    let mut seen = std::collections::BTreeSet::new();
    for p in &plan.processes {
        for i in &p.inputs {
            if !seen.insert((i.kind.clone(), i.path.clone())) {
                continue;
            }
            let hint = i
                .var
                .as_deref()
                .map(|v| format!(" (set with --set {v}=...)"))
                .unwrap_or_default();
            if let Err(e) = check_input(&i.kind, &i.path) {
                problems.push(format!("{} ({}): {e}{hint}", i.key, p.name));
            }
        }
        if dry && !p.program.is_file() {
            problems.push(format!(
                "{}: binary {} not found (build it: cargo build --release --bin {})",
                p.name,
                p.program.display(),
                p.binary
            ));
        }
    }
    if let Err(e) = check_out_dir(&plan.out) {
        problems.push(e);
    }
    if dry {
        // Try the claims without keeping them (the locks go with `held`).
        let mut held = Held::default();
        if plan.out.is_dir() {
            if let Err(e) = claims::lock_out(&plan.out, &mut held, "hipponav launch --dry-run") {
                problems.push(format!("{e:#}"));
            }
        }
        for c in claims_ {
            if let Err(e) = claims::take(
                std::slice::from_ref(c),
                &mut held,
                "hipponav launch --dry-run",
            ) {
                problems.push(format!("{e:#}"));
            }
        }
    }
    problems
}

/// A world must parse, a file be readable, a directory exist.
pub fn check_input(kind: &str, path: &Path) -> Result<(), String> {
    match kind {
        "world" => nav::World::load(path).map(drop).map_err(|e| e.to_string()),
        "dir" if path.is_dir() => Ok(()),
        "dir" => Err(format!("{} is not a directory", path.display())),
        _ => std::fs::File::open(path)
            .map(drop)
            .map_err(|e| format!("{}: {e}", path.display())),
    }
}

/// `--out` must be a directory, or creatable: no file in the way, a writable
/// existing ancestor.
pub fn check_out_dir(out: &Path) -> Result<(), String> {
    if out.exists() {
        if !out.is_dir() {
            return Err(format!(
                "--out {} is a file, not a directory: choose a directory (it is created if missing)",
                out.display()
            ));
        }
        return writable(out);
    }
    let mut a = out.parent();
    while let Some(d) = a {
        if d.exists() {
            if !d.is_dir() {
                return Err(format!(
                    "--out {}: {} is a file, so the directory cannot be created",
                    out.display(),
                    d.display()
                ));
            }
            return writable(d);
        }
        a = d.parent();
    }
    Ok(())
}

fn writable(d: &Path) -> Result<(), String> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(d.as_os_str().as_bytes()).map_err(|e| e.to_string())?;
    if unsafe { libc::access(c.as_ptr(), libc::W_OK) } == 0 {
        Ok(())
    } else {
        Err(format!(
            "--out: directory {} is not writable ({})",
            d.display(),
            std::io::Error::last_os_error()
        ))
    }
}

/// Child output and the supervisor's own lines, filtered by verbosity: by
/// default only warnings and errors (child logs are in `<out>/logs/`), with -v
/// everything, with -q nothing.
#[derive(Default)]
struct ConsoleSink {
    /// Per process, the message of the last error shown: a service logs its
    /// error (tracing ERROR) and then prints it (`NAME: error: ...`); show it once.
    last_error: std::collections::HashMap<String, String>,
}

/// The message of a log or error line, without timestamp, level or `NAME: error: `.
fn message_of(text: &str) -> &str {
    let t = text.trim();
    if let Some(level) = log_level(t) {
        if let Some(i) = t.find(level) {
            return t[i + level.len()..].trim();
        }
    }
    match t.find(": error: ") {
        Some(i) => &t[i + ": error: ".len()..],
        None => t,
    }
}

impl Sink for ConsoleSink {
    fn line(&mut self, stream: Stream, text: &str) {
        if console::verbose() {
            console::stream(stream == Stream::Stderr, text);
        }
    }
    fn wants_every_line(&self) -> bool {
        console::verbose()
    }
    fn child_line(&mut self, process: &str, stream: Stream, text: &str) {
        let line = format!("[{process}] {text}");
        if console::verbose() {
            console::stream(stream == Stream::Stderr, &line);
        } else if supervisor::is_notable_line(stream, text) {
            let msg = message_of(text).to_string();
            if supervisor::is_error_line(text) {
                if self.last_error.get(process) == Some(&msg) {
                    return;
                }
                self.last_error.insert(process.to_string(), msg);
            }
            console::warn(&line);
        }
    }
    fn status_line(&mut self, text: &str) {
        let line = format!("[launch] {text}");
        let t = text;
        let notable = t.contains("restart")
            || t.contains("fail")
            || t.contains("not ready")
            || t.contains("still running after")
            || t.contains("cannot")
            || ((t.contains("killed by signal") || t.contains("exited with code"))
                && !t.contains("asked to stop")
                && !t.contains("(goal unachievable)")
                && !t.contains("exited with code 0"));
        if console::verbose() {
            console::stream(false, &line);
        } else if notable {
            console::warn(&line);
        }
    }
}

/// On the run's bus: the status topic (for `ready = { kind = "status" }`) and
/// the planner's checkpoints, one progress line per iteration.
fn bus_probe(plan: &Plan) -> anyhow::Result<Box<dyn FnMut() -> Vec<StatusNote>>> {
    let cfg = bus::BusConfig {
        prefix: plan.bus_prefix.clone(),
        ..bus::BusConfig::default()
    };
    let bus = bus::Bus::iceoryx2_with(&plan.robot_id, "hipponav-launch", cfg)?;
    let sub = bus.subscriber(protocol::topics::STATUS)?;
    let cps = bus.subscriber(protocol::topics::MAP_CHECKPOINT)?;
    let mut buf = Vec::new();
    let mut last_seq = 0u64;
    Ok(Box::new(move || {
        // Keep the node alive as long as the subscribers.
        let _ = &bus;
        loop {
            match cps.try_recv_with(|c| (c.seq, c.json.as_str().into_owned())) {
                Ok(Some((seq, json))) if seq > last_seq => {
                    last_seq = seq;
                    if let Ok(cp) = serde_json::from_str::<nav::Checkpoint>(&json) {
                        console::info(&progress_line(&cp));
                    }
                }
                Ok(Some(_)) => {}
                Ok(None) => break,
                Err(e) => {
                    tracing::debug!("checkpoint topic: {e}");
                    break;
                }
            }
        }
        buf.clear();
        if let Err(e) = sub.drain_into(&mut buf) {
            tracing::debug!("status topic: {e}");
        }
        buf.iter()
            .map(|s| StatusNote {
                service: s.service.as_str().to_string(),
                pid: s.pid,
                state: match s.state() {
                    Ok(st) => format!("{st:?}").to_lowercase(),
                    Err(e) => format!("invalid ({e})"),
                },
                detail: s.detail.as_str().to_string(),
            })
            .collect()
    }))
}

fn progress_line(cp: &nav::Checkpoint) -> String {
    format!(
        "iter {:>4}  tick {:>7}  at ({},{}) facing {:<5}  path {:>3} cells{}{}",
        cp.iteration,
        cp.tick,
        cp.c.0,
        cp.c.1,
        cp.d.name(),
        cp.path.len(),
        if cp.backtracking {
            "  [backtracking]"
        } else {
            ""
        },
        if cp.finish {
            "  goal"
        } else if cp.unachievable.is_some() {
            "  unachievable"
        } else {
            ""
        }
    )
}

/// The bridge listening beyond loopback, or accepting commands, is a deliberate
/// choice: say so loudly.
fn warn_if_exposed(plan: &Plan) {
    for w in exposure_warnings(plan) {
        console::warn(&w);
    }
}

/// Is the zenoh bridge of this plan using `ep` (an active process has it in its args)?
fn bridged(plan: &Plan, ep: &str) -> bool {
    plan.processes
        .iter()
        .any(|p| p.args.iter().any(|a| a.contains(ep)))
}

/// Warnings about the remote door (docs/remote.md): listening beyond loopback
/// without TLS and authentication, and remote commands.
fn exposure_warnings(plan: &Plan) -> Vec<String> {
    let sec = &plan.security;
    let mut out = Vec::new();
    for ep in &plan.zenoh.listen {
        if bus::zenoh::secure::is_loopback_endpoint(ep) || !bridged(plan, ep) {
            continue;
        }
        let tls = ep.starts_with("tls/") && sec.tls.is_some();
        let auth = sec.users_file.is_some();
        if !(tls && auth) {
            let missing = match (tls, auth) {
                (false, false) => "without TLS and authentication",
                (false, true) => "without TLS",
                _ => "without authentication",
            };
            out.push(format!(
                "warning: zenoh listens on {ep}, beyond loopback {missing}: other hosts can see this robot's topics (docs/remote.md)"
            ));
        }
    }
    if plan.zenoh.remote_commands() {
        out.push(if sec.operators().is_empty() {
            "warning: zenoh.allow_remote_commands = true: remote peers can command the robot and the core".to_string()
        } else {
            format!(
                "warning: remote commands accepted from the operator role ({})",
                sec.operators().join(", ")
            )
        });
    }
    out
}

/// The remote exposure table of `--dry-run`: endpoints, TLS, auth, who may do what.
fn print_exposure(plan: &Plan) {
    let sec = &plan.security;
    println!("remote exposure (zenoh-bridge):");
    let active = plan.zenoh.listen.iter().any(|ep| bridged(plan, ep));
    if !active {
        println!("  (no active process listens on Zenoh)");
        return;
    }
    let tls = sec.tls.clone().unwrap_or_default();
    println!("  {:<28} {:<9} {:<14} auth", "endpoint", "reach", "TLS");
    for ep in &plan.zenoh.listen {
        let reach = if bus::zenoh::secure::is_loopback_endpoint(ep) {
            "loopback"
        } else {
            "network"
        };
        let t = match (ep.starts_with("tls/"), tls.mutual) {
            (true, true) => "on (mutual)",
            (true, false) => "on",
            _ => "off",
        };
        let auth = sec
            .users_file
            .as_ref()
            .map(|f| format!("on (users {})", f.display()))
            .unwrap_or_else(|| "off".into());
        println!("  {ep:<28} {reach:<9} {t:<14} {auth}");
    }
    println!("  {:<28} may", "who");
    for (who, what) in sec.role_lines() {
        println!("  {who:<28} {what}");
    }
    println!(
        "  remote commands (robot/cmd): {}",
        match (plan.zenoh.remote_commands(), sec.operators().is_empty()) {
            (false, _) => "refused".to_string(),
            (true, true) => "accepted from anyone who can connect".to_string(),
            (true, false) => format!("accepted from operators ({})", sec.operators().join(", ")),
        }
    );
    for w in exposure_warnings(plan) {
        println!("  {w}");
    }
}

/// The navigation summary this run wrote (the map-store's `summary.json`), if
/// it is from this run (not an earlier run's file in the same directory).
fn this_runs_summary(plan: &Plan, report: &Report) -> Option<nav::Summary> {
    let p = plan.out.join("summary.json");
    if !written_by_this_run(&p, report) {
        return None;
    }
    serde_json::from_str(&std::fs::read_to_string(&p).ok()?).ok()
}

/// The core's real-time figures (its `core_timing.json`) in one line, for
/// runs on the real-time clock.
fn realtime_line(plan: &Plan, report: &Report) -> Option<String> {
    let p = plan.out.join("core_timing.json");
    if report.clock != "realtime" || !written_by_this_run(&p, report) {
        return None;
    }
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).ok()?).ok()?;
    let u = |k: &str| t[k].as_u64().unwrap_or(0);
    let f = |k: &str| t[k].as_f64().unwrap_or(f64::NAN);
    Some(format!(
        "real-time clock: {} ticks, lateness p50 {} µs, p99 {} µs (target < 100), max {} µs, \
         {} late injections, drift {:+.1} ms ({:+.3} % of the ticks); tick thread {}, \
         polling the last {} µs before a tick",
        u("ticks"),
        u("late_p50_us"),
        u("late_p99_us"),
        u("late_max_us"),
        u("late_injections"),
        f("drift_ms"),
        f("drift_pct"),
        t["tick_sched"].as_str().unwrap_or("other"),
        u("tick_spin_us")
    ))
}

/// Was `p` written after this run started (not left by an earlier run)?
fn written_by_this_run(p: &Path, report: &Report) -> bool {
    let ms = std::fs::metadata(p)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_millis());
    // 1 s of slack for file systems with coarse timestamps.
    ms.is_some_and(|ms| ms + 1000 >= report.started_unix_ms)
}

/// The root cause: the process that failed first, how, and its last error line.
fn verdict(plan: &Plan, report: &Report) -> Verdict {
    let failed = |name: &str, how: String| {
        let p = report.process(name);
        let code = p
            .and_then(|p| p.exits.last())
            .and_then(|e| e.code)
            .filter(|c| *c == exit::PERMANENT)
            .unwrap_or(exit::FAILED);
        Verdict::Failed {
            headline: format!("{name} {how}"),
            cause: p.and_then(|p| p.last_error.clone()),
            log: p.and_then(|p| p.log.clone()),
            code,
        }
    };
    match &report.outcome {
        Some(Outcome::Interrupted) => Verdict::Interrupted,
        Some(Outcome::ProcessFailed { process, why }) => failed(process, why.clone()),
        Some(Outcome::MainExited { code, signal }) => {
            let main = report.main.clone().unwrap_or_default();
            let summary = this_runs_summary(plan, report);
            match (code, summary) {
                (Some(0), Some(s)) | (Some(exit::UNACHIEVABLE), Some(s)) => {
                    outcome::from_summary(&s)
                }
                (Some(exit::UNACHIEVABLE), None) => Verdict::Unachievable {
                    why: format!("{main} says so (no summary.json was written)"),
                    iterations: 0,
                },
                (Some(0), None) => Verdict::Finished(format!("{main} exited with code 0")),
                _ => failed(&main, describe_exit(*code, *signal)),
            }
        }
        Some(Outcome::AllExited) => Verdict::Finished("every process exited".into()),
        None => Verdict::Failed {
            headline: "the launcher stopped without an outcome".into(),
            cause: None,
            log: None,
            code: exit::FAILED,
        },
    }
}

fn print_plan(plan: &Plan, bins: &BinSearch) {
    println!("manifest : {}", plan.manifest.display());
    println!("robot id : {}", plan.robot_id);
    println!("clock    : {}", plan.clock.as_str());
    println!("out      : {}", plan.out.display());
    println!(
        "main     : {}",
        plan.main
            .as_deref()
            .unwrap_or("(none: the run ends when all processes exit)")
    );
    println!("grace    : {} ms", plan.grace.as_millis());
    println!(
        "bus      : prefix {} (HIPPONAV_BUS_PREFIX of every process)",
        plan.bus_prefix.as_deref().unwrap_or("(inherited)")
    );
    let roles: Vec<String> = plan.roles.iter().map(|(r, p)| format!("{r}={p}")).collect();
    println!("roles    : {}", roles.join(" "));
    println!(
        "zenoh    : listen {} connect [{}] remote commands {}",
        plan.zenoh.listen.join(","),
        plan.zenoh.connect.join(","),
        if plan.zenoh.remote_commands() {
            "allowed"
        } else {
            "refused"
        }
    );
    println!("vars     :");
    for (k, v) in &plan.vars {
        println!("  {k} = {v}");
    }
    println!("processes (start order):");
    for p in &plan.processes {
        let role = p
            .role
            .as_deref()
            .map(|r| format!(" (role {r})"))
            .unwrap_or_default();
        println!("  {}{role}", p.name);
        let found = bins.dirs.is_empty() || p.program.is_absolute();
        let missing = if found && p.program.exists() {
            ""
        } else {
            "   <-- NOT FOUND (build it first)"
        };
        let cmd: Vec<String> = std::iter::once(p.program.display().to_string())
            .chain(p.args.iter().map(|a| quote(a)))
            .collect();
        println!("    command : {}{missing}", cmd.join(" "));
        if !p.env.is_empty() {
            let env: Vec<String> = p
                .env
                .iter()
                .map(|(k, v)| format!("{k}={}", quote(v)))
                .collect();
            println!("    env     : {}", env.join(" "));
        }
        if !p.after.is_empty() {
            println!("    after   : {}", p.after.join(", "));
        }
        let ready = match &p.ready {
            Readiness::Started => "when started".to_string(),
            Readiness::Delay(d) => format!("{} ms after start", d.as_millis()),
            Readiness::Status { timeout } => {
                format!(
                    "Status ready/running from its pid within {} ms",
                    timeout.as_millis()
                )
            }
            Readiness::Line {
                pattern,
                stream,
                timeout,
            } => format!(
                "line containing {pattern:?} on {} within {} ms",
                match stream {
                    None => "stdout or stderr",
                    Some(runtime::manifest::Stream::Stdout) => "stdout",
                    Some(runtime::manifest::Stream::Stderr) => "stderr",
                },
                timeout.as_millis()
            ),
        };
        println!("    ready   : {ready}");
        if !p.claims.is_empty() {
            let c: Vec<&str> = p.claims.iter().map(|c| c.what.as_str()).collect();
            println!("    claims  : {}", c.join(", "));
        }
        if !p.inputs.is_empty() {
            let c: Vec<String> = p
                .inputs
                .iter()
                .map(|i| format!("{} {}", i.kind, i.path.display()))
                .collect();
            println!("    inputs  : {}", c.join(", "));
        }
        let r = &p.restart;
        let restart = match r.policy {
            RestartPolicy::Never => "never".to_string(),
            RestartPolicy::OnFailure | RestartPolicy::Always => format!(
                "{}, at most {}, backoff {}..{} ms",
                if r.policy == RestartPolicy::Always {
                    "always"
                } else {
                    "on-failure"
                },
                r.max,
                r.backoff.as_millis(),
                r.backoff_max.as_millis()
            ),
        };
        println!(
            "    restart : {restart}{}",
            if p.optional {
                " (optional: its failure does not end the run)"
            } else {
                ""
            }
        );
    }
    let graph = runtime::topology::graph(&plan.processes);
    if !graph.is_empty() {
        println!("topics (publishers -> subscribers, checked):");
        for line in runtime::topology::format(&graph) {
            println!("  {line}");
        }
    }
}

/// Shell-style quoting for display only.
fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=,@+".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn print_summary(plan: &Plan, report: &Report, report_path: &Path, verdict: &Verdict) {
    let failed = matches!(verdict, Verdict::Failed { .. });
    if console::verbose() || failed {
        print_table(report);
    }
    if !console::quiet() {
        let map_path = plan.out.join("final_map.txt");
        if !failed && written_by_this_run(&map_path, report) {
            if let Ok(text) = std::fs::read_to_string(&map_path) {
                console::info("");
                console::info(&format!("final map ({}):", map_path.display()));
                console::info(format_map(&text).trim_end());
            }
        }
        let mut entries: Vec<String> = std::fs::read_dir(&plan.out)
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| !n.starts_with('.'))
                    .map(|n| {
                        if plan.out.join(&n).is_dir() {
                            format!("{n}/")
                        } else {
                            n
                        }
                    })
                    .collect()
            })
            .unwrap_or_default();
        entries.sort();
        console::info(&format!(
            "outputs in {}: {}",
            plan.out.display(),
            entries.join(" ")
        ));
        console::detail(&format!("launch log: {}", report_path.display()));
        console::info(&format!("wall time {:.2} s", report.wall_s));
        if let Some(line) = realtime_line(plan, report) {
            console::info(&line);
        }
        let usage: Vec<String> = report
            .processes
            .iter()
            .filter_map(|p| {
                let kb = p.exits.iter().filter_map(|e| e.peak_rss_kb).max()?;
                let cpu: f64 = p.exits.iter().filter_map(|e| e.cpu_s).sum();
                Some(format!(
                    "{} {:.1} MB {:.2} s",
                    p.name,
                    kb as f64 / 1024.0,
                    cpu
                ))
            })
            .collect();
        if !usage.is_empty() {
            console::detail(&format!("peak memory, CPU: {}", usage.join(", ")));
        }
    }
    for l in verdict.lines() {
        console::result(&l);
    }
}

fn print_table(report: &Report) {
    let w = report
        .processes
        .iter()
        .map(|p| p.name.len())
        .max()
        .unwrap_or(4)
        .max(7);
    let pw = report
        .processes
        .iter()
        .map(|p| {
            p.pids
                .iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(",")
                .len()
        })
        .max()
        .unwrap_or(3)
        .max(4);
    console::result(&format!(
        "  {:<w$}  {:>pw$}  {:>8}  last exit",
        "process", "pid", "restarts"
    ));
    for p in &report.processes {
        let pids: Vec<String> = p.pids.iter().map(u32::to_string).collect();
        let last = match p.exits.last() {
            Some(e) => {
                let mut s = describe_exit(e.code, e.signal);
                if e.requested {
                    s.push_str(" (asked to stop)");
                }
                if p.killed_after_grace {
                    s.push_str(" (needed SIGKILL)");
                }
                s
            }
            None => p.state.clone(),
        };
        let pids = if pids.is_empty() {
            "-".into()
        } else {
            pids.join(",")
        };
        console::result(&format!(
            "  {:<w$}  {:>pw$}  {:>8}  {last}",
            p.name, pids, p.restarts
        ));
    }
}

/// `[[0, 5, 4], [..]]` (row-major H×W, row = y) as an aligned grid with a legend;
/// anything else is shown as it is.
fn format_map(text: &str) -> String {
    let Ok(rows) = serde_json::from_str::<Vec<Vec<i64>>>(text.trim()) else {
        return format!("{}\n", text.trim_end());
    };
    let width = rows
        .iter()
        .flatten()
        .map(|v| v.to_string().len())
        .max()
        .unwrap_or(1);
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0);
    let yw = rows.len().saturating_sub(1).to_string().len().max(1);
    let mut out = String::new();
    out.push_str(&format!("  {:>yw$} |", "y"));
    for x in 0..cols {
        out.push_str(&format!(" {x:>width$}"));
    }
    out.push('\n');
    out.push_str(&format!(
        "  {}-+{}\n",
        "-".repeat(yw),
        "-".repeat(cols * (width + 1))
    ));
    for (y, row) in rows.iter().enumerate() {
        out.push_str(&format!("  {y:>yw$} |"));
        for v in row {
            out.push_str(&format!(" {v:>width$}"));
        }
        out.push('\n');
    }
    let legend: Vec<String> = vocab::CellState::NAMES
        .iter()
        .enumerate()
        .map(|(i, n)| format!("{i} {n}"))
        .collect();
    out.push_str(&format!("  ({})\n", legend.join(", ")));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_and_log_line_give_the_same_message() {
        let log = "2026-12-21T12:11:20.919568Z ERROR map store x.db: cannot open";
        let err = "map-store: error: map store x.db: cannot open";
        assert_eq!(message_of(log), message_of(err));
        assert_eq!(message_of(log), "map store x.db: cannot open");
    }

    #[test]
    fn map_is_aligned() {
        let s = format_map("[[0, 5, 4], [6, 3, 12]]\n");
        let lines: Vec<&str> = s.lines().collect();
        assert_eq!(lines[0], "  y |  0  1  2");
        assert_eq!(lines[2], "  0 |  0  5  4");
        assert_eq!(lines[3], "  1 |  6  3 12");
        assert_eq!(format_map("garbage"), "garbage\n");
    }
}
