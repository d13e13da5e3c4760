//! `hipponav chaos MANIFEST`: the kill matrix. One undisturbed launch, then one launch
//! per (process × early / middle / late SIGKILL) and one SIGSTOP hang per process,
//! each compared file by file with the undisturbed run. Prints a markdown table and
//! writes it with a JSON copy.
//!
//! Verdicts: `same` (every output file and the outcome fields of summary.json
//! byte-identical, and with an emulated robot its count of moves and bumps), `failed` (the launch failed, saying why: state was lost), and
//! `WRONG` (the launch reported a result — success, or an unachievable goal — with
//! different outputs or another exit code: the one outcome a run must never have).
//! An undisturbed run that ends unachievable (exit code 2) is a result like a
//! reached goal: the disturbed runs must end the same way.
use anyhow::Context;
use serde::Serialize;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Run the kill matrix of a launch manifest against its undisturbed run.
#[derive(clap::Args)]
#[command(after_help = "Example:
  hipponav chaos launch/sim-6x6.toml --set sim_move_delay_ms=20 --out out/chaos
  hipponav chaos launch/sim-6x6.toml --set robot=robot-link --set move_time_ms=600 --delay-ms 300
Writes <out>/chaos.md and <out>/chaos.json; exit code 1 if any row is WRONG
(a success with different outputs).")]
pub struct Args {
    /// The launch manifest.
    pub file: PathBuf,
    /// Passed to every launch (`hipponav launch --set`). Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output directory: one sub-directory per launch, chaos.md, chaos.json.
    #[arg(long, default_value = "out/chaos")]
    pub out: PathBuf,
    /// Only these processes (default: every process of the undisturbed run).
    #[arg(long, value_delimiter = ',')]
    pub processes: Vec<String>,
    /// Skip the SIGSTOP hang rows.
    #[arg(long)]
    pub no_hangs: bool,
    /// Limit per launch.
    #[arg(long, default_value_t = 180)]
    pub timeout_s: u64,
    /// Send the signal this long after the planner logged the iteration, to land
    /// it inside a long operation: with `--set robot=robot-link --set
    /// move_time_ms=600`, `--delay-ms 300` kills in the middle of a move.
    #[arg(long, default_value_t = 0, value_name = "MS")]
    pub delay_ms: u64,
    /// Also record every launch (`--record`) and replay the recording of each
    /// run that ended with a result (`hipponav replay --check`, along the run's
    /// last timeline): every message must be the one a fresh run gives. A
    /// divergence makes the row WRONG.
    #[arg(long)]
    pub replay: bool,
}

/// Files compared byte for byte.
pub const FILES: [&str; 6] = nav::output::RESULT_FILES;

/// summary.json fields that describe the outcome (not timing or counters of the
/// transport, which a restart changes by design).
pub const OUTCOME: [&str; 17] = [
    "goal_reached",
    "unachievable",
    "reason",
    "iterations",
    "path",
    "ticks",
    "final_cell",
    "learns",
    "recalls",
    "scans",
    "moves",
    "backtrack_moves",
    "dead_ends",
    "ppc_fallbacks",
    "ppc_geometry_mismatches",
    "planner_map",
    "swept_map",
];

#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub process: String,
    /// `SIGKILL` or `SIGSTOP`.
    pub action: String,
    /// early / middle / late, and the planner iteration it was triggered at.
    pub point: String,
    pub iteration: u64,
    pub triggered: bool,
    /// The launch ended with a result: goal reached (0) or unachievable (2).
    pub launch_ok: bool,
    /// `hipponav launch`'s exit code (None: killed by a signal).
    pub exit_code: Option<i32>,
    pub restarts: u64,
    pub hangs: u64,
    /// Files (and `summary.json` outcome) that differ from the undisturbed run.
    pub differ: Vec<String>,
    pub verdict: String,
    pub wall_s: f64,
    /// First error line of a failed launch.
    pub error: Option<String>,
    /// With `--replay`: "N messages, 0 differences", or what the replay said.
    pub replay: Option<String>,
}

struct Outcome {
    code: Option<i32>,
    stderr: String,
    triggered: bool,
    wall_s: f64,
}

fn bus_prefix(tag: &str) -> String {
    format!("hnc{}{tag}", std::process::id())
}

/// One `hipponav launch`; with `signal = Some((process, sig, iteration))` that process
/// gets `sig` when the planner logs `iteration=N`.
fn launch(
    a: &Args,
    out: &Path,
    tag: &str,
    signal: Option<(&str, i32, u64)>,
) -> anyhow::Result<Outcome> {
    let _ = std::fs::remove_dir_all(out);
    let exe = std::env::current_exe().context("finding the hipponav binary")?;
    let mut cmd = Command::new(exe);
    // -v: the kill trigger reads the planner's log lines.
    cmd.args(["launch", "-v"])
        .arg(&a.file)
        .arg("--out")
        .arg(out);
    if a.replay {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        cmd.arg("--record").arg(out.join("run.mcap"));
    }
    for s in &a.set {
        cmd.args(["--set", s]);
    }
    let t0 = Instant::now();
    let mut child = cmd
        .env("HIPPONAV_BUS_PREFIX", bus_prefix(tag))
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting hipponav launch")?;
    let stderr = child.stderr.take().expect("piped");
    let report = out.join("launch.json");
    let trigger = signal.map(|(p, sig, it)| (p.to_string(), sig, format!("iteration={it} ")));
    let delay = Duration::from_millis(a.delay_ms);
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        let mut fired = false;
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if let Some((p, sig, pat)) = &trigger {
                if !fired && line.contains("[global-planner]") && line.contains(pat.as_str()) {
                    if let Some(pid) = last_pid(&report, p) {
                        let sig = *sig;
                        // Off this thread: the launch's log must go on being read.
                        std::thread::spawn(move || {
                            std::thread::sleep(delay);
                            // SAFETY: plain kill(2) of a pid we just read from our own launch.
                            unsafe { libc::kill(pid as i32, sig) };
                        });
                        fired = true;
                    }
                }
            }
            all.push_str(&line);
            all.push('\n');
        }
        (all, fired)
    });
    let limit = Duration::from_secs(a.timeout_s);
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            break child.wait()?;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let (stderr, triggered) = reader.join().unwrap_or_default();
    Ok(Outcome {
        code: status.code(),
        stderr,
        triggered,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// The newest pid of `process` in a launch report (launch_report.json).
pub fn last_pid(report: &Path, process: &str) -> Option<u32> {
    let t = std::fs::read_to_string(report).ok()?;
    let v: serde_json::Value = serde_json::from_str(&t).ok()?;
    v["processes"]
        .as_array()?
        .iter()
        .find(|p| p["name"] == process)?["pids"]
        .as_array()?
        .last()?
        .as_u64()
        .map(|p| p as u32)
}

fn read_json(p: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

/// What differs between two output directories.
pub fn compare(base: &Path, got: &Path) -> Vec<String> {
    let mut differ = Vec::new();
    for f in FILES {
        let (a, b) = (std::fs::read(base.join(f)), std::fs::read(got.join(f)));
        match (a, b) {
            (Ok(a), Ok(b)) if a == b => {}
            _ => differ.push(f.to_string()),
        }
    }
    let (sa, sb) = (
        read_json(&base.join("summary.json")),
        read_json(&got.join("summary.json")),
    );
    match (sa, sb) {
        (Some(a), Some(b)) => {
            for k in OUTCOME {
                if a.get(k) != b.get(k) {
                    differ.push(format!("summary.json:{k}"));
                }
            }
            if b["self_check"]["agree"] != serde_json::Value::Bool(true) {
                differ.push("summary.json:self_check".into());
            }
        }
        _ => differ.push("summary.json".into()),
    }
    // The emulated firmware's count of what the robot did: a move driven twice
    // can leave the outputs equal (the second one bumps into a wall).
    if let Some(m) = robot_motion(base) {
        match robot_motion(got) {
            Some(g) if g == m => {}
            g => differ.push(format!(
                "robot-emu (moves, bumps) {} (undisturbed {m:?})",
                g.map_or("not logged".to_string(), |g| format!("{g:?}"))
            )),
        }
    }
    differ
}

/// (moves, bumps) from robot-emu's log in a launch's output, if it ran.
fn robot_motion(dir: &Path) -> Option<(u64, u64)> {
    robot::emu::logged_motion(&std::fs::read_to_string(dir.join("logs/robot-emu.log")).ok()?)
}

pub fn main(a: Args) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let base_dir = a.out.join("base");
    eprintln!("chaos: undisturbed run ...");
    let base = launch(&a, &base_dir, "base", None)?;
    if !ended_with_a_result(base.code) {
        anyhow::bail!(
            "the undisturbed run failed (see {}):\n{}",
            base_dir.display(),
            tail(&base.stderr, 20)
        );
    }
    let summary = read_json(&base_dir.join("summary.json"))
        .with_context(|| format!("{}/summary.json", base_dir.display()))?;
    let n = summary["iterations"].as_u64().unwrap_or(0).max(3);
    let report = read_json(&base_dir.join("launch.json"))
        .with_context(|| format!("{}/launch.json", base_dir.display()))?;
    let mut procs: Vec<String> = report["processes"]
        .as_array()
        .map(|v| {
            v.iter()
                .filter_map(|p| p["name"].as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    if !a.processes.is_empty() {
        procs.retain(|p| a.processes.contains(p));
    }
    let points = [
        ("early", (n / 6).max(1)),
        ("middle", n / 2),
        ("late", n - (n / 6).max(1)),
    ];
    let mut rows = Vec::new();
    for p in &procs {
        let mut cases: Vec<(&str, i32, &str, u64)> = points
            .iter()
            .map(|(name, it)| ("SIGKILL", libc::SIGKILL, *name, *it))
            .collect();
        if !a.no_hangs {
            cases.push(("SIGSTOP", libc::SIGSTOP, "middle", n / 2));
        }
        for (action, sig, point, it) in cases {
            let tag = format!("{}{}{}", rows.len(), &action[3..4], &point[..1]);
            let dir = a.out.join(format!("{p}-{action}-{point}"));
            eprintln!("chaos: {p} {action} at {point} (iteration {it}) ...");
            let o = launch(&a, &dir, &tag, Some((p, sig, it)))?;
            let r = read_json(&dir.join("launch.json"));
            let pr = r.as_ref().and_then(|r| {
                r["processes"]
                    .as_array()
                    .and_then(|v| v.iter().find(|x| x["name"] == p.as_str()).cloned())
            });
            let restarts = pr
                .as_ref()
                .and_then(|x| x["restarts"].as_u64())
                .unwrap_or(0);
            let hangs = pr.as_ref().and_then(|x| x["hangs"].as_u64()).unwrap_or(0);
            let ok = ended_with_a_result(o.code);
            let mut differ = Vec::new();
            if ok {
                if o.code != base.code {
                    differ.push(format!(
                        "exit code {:?} (undisturbed {:?})",
                        o.code, base.code
                    ));
                }
                differ.extend(compare(&base_dir, &dir));
            }
            // A killed recorder leaves its file short by design: nothing to replay.
            let replay =
                (a.replay && ok && p != "recorder").then(|| {
                    match crate::replay_run::check(&dir.join("run.mcap")) {
                        Ok(n) => format!("{n} messages, 0 differences"),
                        Err(e) => {
                            if e.starts_with("first divergence") {
                                differ.push(format!("replay: {e}"));
                            }
                            e
                        }
                    }
                });
            let verdict = match (ok, differ.is_empty()) {
                (true, true) => "same",
                (true, false) => "WRONG",
                (false, _) => "failed",
            };
            let error =
                (!ok).then(|| launch_failure(r.as_ref()).unwrap_or_else(|| first_error(&o.stderr)));
            rows.push(Row {
                process: p.clone(),
                action: action.into(),
                point: point.into(),
                iteration: it,
                triggered: o.triggered,
                launch_ok: ok,
                exit_code: o.code,
                restarts,
                hangs,
                differ,
                verdict: verdict.into(),
                wall_s: o.wall_s,
                error,
                replay,
            });
        }
    }
    let md = markdown(&a, &rows, base.wall_s);
    println!("{md}");
    std::fs::write(a.out.join("chaos.md"), &md)?;
    std::fs::write(
        a.out.join("chaos.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "manifest": a.file.display().to_string(),
            "set": a.set,
            "undisturbed_wall_s": base.wall_s,
            "iterations": n,
            "rows": rows,
        }))? + "\n",
    )?;
    let wrong = rows.iter().filter(|r| r.verdict == "WRONG").count();
    if wrong > 0 {
        anyhow::bail!(
            "{wrong} row(s) reported success with outputs different from the undisturbed run"
        );
    }
    Ok(())
}

/// Why the launcher stopped a run, when not because the planner exited (a process
/// it may not restart died): the launch report's outcome.
fn launch_failure(report: Option<&serde_json::Value>) -> Option<String> {
    let o = &report?["outcome"];
    match o["kind"].as_str()? {
        "main-exited" => None,
        kind => Some(format!(
            "launch: {kind}: {} {}",
            o["process"].as_str().unwrap_or(""),
            o["why"].as_str().unwrap_or("")
        )),
    }
}

/// A launch that ended with a result: the goal reached, or found unachievable.
fn ended_with_a_result(code: Option<i32>) -> bool {
    matches!(code, Some(runtime::exit::OK | runtime::exit::UNACHIEVABLE))
}

fn tail(s: &str, n: usize) -> String {
    let v: Vec<&str> = s.lines().collect();
    v[v.len().saturating_sub(n)..].join("\n")
}

fn first_error(stderr: &str) -> String {
    stderr
        .lines()
        .find(|l| l.contains("fatal:") || l.contains("error:"))
        .or_else(|| stderr.lines().last())
        .unwrap_or("")
        .chars()
        .take(200)
        .collect()
}

fn markdown(a: &Args, rows: &[Row], base_s: f64) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Kill matrix of {} ({}{}), undisturbed run {base_s:.2} s\n",
        a.file.display(),
        if a.set.is_empty() {
            "no --set".to_string()
        } else {
            a.set.join(" ")
        },
        if a.delay_ms > 0 {
            format!("; signals {} ms after the iteration starts", a.delay_ms)
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        s,
        "| process | signal | point (iteration) | fired | launch | restarts | hangs | differs | verdict | wall s |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} ({}) | {} | {} | {} | {} | {} | {} | {:.2} |",
            r.process,
            r.action,
            r.point,
            r.iteration,
            if r.triggered { "yes" } else { "no" },
            match (r.launch_ok, r.exit_code) {
                (true, Some(runtime::exit::UNACHIEVABLE)) => "unachievable".to_string(),
                (true, _) => "ok".to_string(),
                (false, Some(c)) => format!("failed ({c})"),
                (false, None) => "failed (signal)".to_string(),
            },
            r.restarts,
            r.hangs,
            if r.differ.is_empty() {
                "-".to_string()
            } else {
                r.differ.join(", ")
            },
            r.verdict,
            r.wall_s
        );
    }
    // A list of rows with what each said.
    let list = |s: &mut String, title: &str, rows: Vec<(&Row, &str)>| {
        if rows.is_empty() {
            return;
        }
        let _ = writeln!(s, "\n{title}:\n");
        for (r, said) in rows {
            let _ = writeln!(s, "* {} {} {}: {said}", r.process, r.action, r.point);
        }
    };
    if a.replay {
        list(
            &mut s,
            "Replays of the recovered runs (`hipponav replay --check`)",
            rows.iter()
                .filter_map(|r| r.replay.as_deref().map(|x| (r, x)))
                .collect(),
        );
    }
    list(
        &mut s,
        "Failed launches (what they said)",
        rows.iter()
            .filter(|r| !r.launch_ok)
            .map(|r| (r, r.error.as_deref().unwrap_or("")))
            .collect(),
    );
    s
}
