//! `hipponav launch FILE`: start the multi-process runtime described by a launch
//! manifest (`launch/*.toml`, format in `launch/README.md`) and supervise it until
//! the main process finishes. The machinery is in `runtime::{manifest, supervisor}`;
//! this module is the command line around it: overrides, dry run, the output
//! directory, `launch.json`, and the final summary (map, outputs).
use anyhow::Context;
use runtime::manifest::{BinSearch, Manifest, Plan, Readiness, RestartPolicy};
use runtime::supervisor::{self, describe_exit, Options, Report, StatusNote, StdSink};
use std::path::{Path, PathBuf};

/// Start the processes of a launch manifest and supervise them.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  hipponav launch launch/sim-6x6.toml --out out/six
  hipponav launch launch/sim-6x6.toml --set robot=robot-link          # swap the robot role
  hipponav launch launch/sim-4x4.toml --set world=launch/worlds/robotDemo.toml --dry-run
Manifest format: launch/README.md. Writes <out>/launch.json; exit code 0 on success,
the main process's code if it failed, 130 after Ctrl-C.")]
pub struct Args {
    /// The launch manifest (TOML).
    pub file: PathBuf,
    /// Override a manifest value. KEY is a role (`robot=robot-link`, `core=spinnaker-link`),
    /// a variable (`world=FILE`), `robot_id`, `clock`, `main`, `grace_ms`, `zenoh.listen`
    /// (comma-separated endpoints), `zenoh.allow_remote_commands`, `process.NAME.disabled`,
    /// `process.NAME.optional`, `process.NAME.binary`, or `vars.NAME` / `roles.NAME`. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output directory (default: the manifest's `out`). Created if missing.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Check the manifest and print what would be started, without starting anything.
    #[arg(long)]
    pub dry_run: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let mut manifest = Manifest::load(&args.file)?;
    for s in &args.set {
        manifest.set(s)?;
    }
    let mut bins = BinSearch::next_to_current_exe();
    bins.allow_missing = args.dry_run;
    let plan = manifest.resolve(args.out.as_deref(), &bins)?;

    if args.dry_run {
        print_plan(&plan, &bins);
        return Ok(());
    }
    warn_if_exposed(&plan);
    std::fs::create_dir_all(&plan.out)
        .with_context(|| format!("creating output directory {}", plan.out.display()))?;
    let report_path = plan.out.join("launch.json");
    println!(
        "[launch] {} robot {} clock {} out {}",
        plan.manifest.display(),
        plan.robot_id,
        plan.clock.as_str(),
        plan.out.display()
    );
    let mut opts = Options::new(runtime::shutdown::flag(), Box::new(StdSink));
    opts.report_path = Some(report_path.clone());
    // Watch the status topic (before any child starts: the bus has no history).
    // Only `ready = { kind = "status" }` needs it; otherwise a bus problem is
    // just a warning.
    let needs_status = plan
        .processes
        .iter()
        .any(|p| matches!(p.ready, Readiness::Status { .. }));
    match status_probe(&plan.robot_id) {
        Ok(probe) => opts.status = Some(probe),
        Err(e) if needs_status => {
            return Err(e.context("watching the status topic for `ready = { kind = \"status\" }`"))
        }
        Err(e) => tracing::warn!("not watching the status topic: {e:#}"),
    }
    let report = supervisor::run(&plan, opts)?;
    print_summary(&plan, &report, &report_path);
    if report.success {
        Ok(())
    } else {
        // Propagate the main process's exit code (130 for Ctrl-C) rather than a bare 1.
        eprintln!("hipponav: error: run failed: {}", report.describe());
        std::process::exit(report.exit_code().clamp(1, 255));
    }
}

/// A subscriber on `hipponav/<robot>/status`, drained on every call.
fn status_probe(robot: &str) -> anyhow::Result<Box<dyn FnMut() -> Vec<StatusNote>>> {
    let bus = bus::Bus::iceoryx2(robot, "hipponav-launch")?;
    let sub = bus.subscriber(protocol::topics::STATUS)?;
    let mut buf = Vec::new();
    Ok(Box::new(move || {
        // Keep the node alive as long as the subscriber.
        let _ = &bus;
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

/// The bridge listening beyond loopback, or accepting commands, is a deliberate
/// choice: say so loudly.
fn warn_if_exposed(plan: &Plan) {
    for ep in &plan.zenoh.listen {
        let host = ep.split_once('/').map(|(_, a)| a).unwrap_or(ep);
        let loopback =
            host.starts_with("127.") || host.starts_with("[::1]") || host.starts_with("localhost");
        if !loopback {
            tracing::warn!(endpoint = %ep, "zenoh listens beyond loopback: other hosts can see this robot's topics");
        }
    }
    if plan.zenoh.allow_remote_commands {
        tracing::warn!(
            "zenoh.allow_remote_commands = true: remote peers can command the robot and the core"
        );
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
    let roles: Vec<String> = plan.roles.iter().map(|(r, p)| format!("{r}={p}")).collect();
    println!("roles    : {}", roles.join(" "));
    println!(
        "zenoh    : listen {} connect [{}] remote commands {}",
        plan.zenoh.listen.join(","),
        plan.zenoh.connect.join(","),
        if plan.zenoh.allow_remote_commands {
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

fn print_summary(plan: &Plan, report: &Report, report_path: &Path) {
    println!();
    println!(
        "[launch] run {} after {:.2} s: {}",
        if report.success {
            "succeeded"
        } else {
            "FAILED"
        },
        report.wall_s,
        report.describe()
    );
    let w = report
        .processes
        .iter()
        .map(|p| p.name.len())
        .max()
        .unwrap_or(4)
        .max(7);
    println!(
        "  {:<w$}  {:>8}  {:>8}  last exit",
        "process", "pid", "restarts"
    );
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
        println!("  {:<w$}  {:>8}  {:>8}  {last}", p.name, pids, p.restarts);
    }
    let map_path = plan.out.join("final_map.txt");
    match std::fs::read_to_string(&map_path) {
        Ok(text) => {
            println!();
            println!("final map ({}):", map_path.display());
            print!("{}", format_map(&text));
        }
        Err(_) => println!("\n(no final map: {} was not written)", map_path.display()),
    }
    println!();
    println!("outputs in {}:", plan.out.display());
    if let Ok(rd) = std::fs::read_dir(&plan.out) {
        let mut entries: Vec<(String, String)> = rd
            .filter_map(|e| e.ok())
            .map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let what = match e.metadata() {
                    Ok(m) if m.is_dir() => "dir".to_string(),
                    Ok(m) => format!("{} B", m.len()),
                    Err(_) => "?".into(),
                };
                (name, what)
            })
            .collect();
        entries.sort();
        for (name, what) in entries {
            println!("  {name}  ({what})");
        }
    }
    println!("launch log: {}", report_path.display());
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
    fn map_is_aligned() {
        let s = format_map("[[0, 5, 4], [6, 3, 12]]\n");
        let lines: Vec<&str> = s.lines().collect();
        assert_eq!(lines[0], "  y |  0  1  2");
        assert_eq!(lines[2], "  0 |  0  5  4");
        assert_eq!(lines[3], "  1 |  6  3 12");
        assert_eq!(format_map("garbage"), "garbage\n");
    }
}
