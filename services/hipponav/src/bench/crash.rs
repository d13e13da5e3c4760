//! `hipponav bench crash` and `hipponav bench realtime`: the cost of crash
//! consistency and the quality of real-time pacing, from real `hipponav launch` runs.
//!
//! * crash: restart cost per process (kill → the planner's next iteration line),
//!   checkpoint size / write time per iteration (any manifest + world), and the
//!   lockstep wall time with checkpoints on vs off.
//! * realtime: tick lateness p50/p99/max, late injections and drift, idle and with
//!   two CPU burners (`yes > /dev/null`), and N runs per world checked against the
//!   reference map.
use anyhow::Context;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

#[derive(clap::Args)]
pub struct CrashArgs {
    /// Manifest for the restart / on-off runs.
    #[arg(long, default_value = "launch/sim-6x6.toml")]
    pub manifest: PathBuf,
    /// Worlds for the checkpoint size / write time rows (run with sim-6x6.toml).
    #[arg(long = "world", default_values = ["launch/worlds/test6x6simple.toml", "launch/worlds/gen64x64.toml"])]
    pub worlds: Vec<PathBuf>,
    /// Runs per on/off variant (median reported).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Scratch directory.
    #[arg(long, default_value = "out/bench-crash")]
    pub out: PathBuf,
    /// Also write the table here (markdown).
    #[arg(long)]
    pub table: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct RealtimeArgs {
    /// (manifest, world) pairs as MANIFEST:WORLD (default: the 4x4, 6x6 and robotDemo worlds).
    #[arg(long = "case")]
    pub cases: Vec<String>,
    /// Real-time runs per case and load.
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    /// Skip the loaded (two `yes > /dev/null`) passes.
    #[arg(long)]
    pub idle_only: bool,
    /// A further loaded pass with spiking-core placed under this policy by the
    /// launcher (`--set process.spiking-core.sched=...`: `other`, `batch`,
    /// `fifo:N`, `rr:N`), if this user may use it; `none` to skip it. The default,
    /// `other`, shows what the core's own real-time policy (`spiking-core
    /// --rt-sched`, on by default where permitted) is worth under load.
    #[arg(long, default_value = "other")]
    pub core_sched: String,
    /// Seconds of each pass of the floor (a bare 1 ms pacing loop, no bus, no
    /// network, at the tick thread's policy); 0 skips it.
    #[arg(long, default_value_t = 10)]
    pub floor_s: u64,
    #[arg(long, default_value = "out/bench-realtime")]
    pub out: PathBuf,
    #[arg(long)]
    pub table: Option<PathBuf>,
}

struct Run {
    ok: bool,
    wall_s: f64,
    stderr: String,
    /// Unix time (s) the signal was sent.
    killed_at: Option<f64>,
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// `hipponav launch` of `manifest` with `sets`; optionally SIGKILL `process` when the
/// planner logs `iteration=N`.
/// The restarts of one launch from its launch.json: "run I: NAME ×N (H hangs,
/// first exit ...)" per restarted process.
fn restarts_why(out: &Path, run: usize) -> Vec<String> {
    let Ok(j) = read_json(&out.join("launch.json")) else {
        return Vec::new();
    };
    let mut v = Vec::new();
    for p in j["processes"].as_array().into_iter().flatten() {
        let n = p["restarts"].as_u64().unwrap_or(0);
        if n == 0 {
            continue;
        }
        let hangs = p["hangs"].as_u64().unwrap_or(0);
        let first = &p["exits"][0];
        let exit = match (first["signal"].as_i64(), first["code"].as_i64()) {
            (Some(sig), _) => format!("signal {sig}"),
            (None, Some(c)) => format!("exit {c}"),
            _ => "?".into(),
        };
        v.push(format!(
            "run {run}: {} ×{n} ({hangs} by the watchdog, first: {exit} at {:.1} s)",
            p["name"].as_str().unwrap_or("?"),
            first["at_s"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    v
}

fn launch(
    manifest: &Path,
    out: &Path,
    sets: &[String],
    kill: Option<(&str, u64)>,
) -> anyhow::Result<Run> {
    let _ = std::fs::remove_dir_all(out);
    let exe = std::env::current_exe()?;
    let mut cmd = Command::new(exe);
    cmd.arg("launch").arg(manifest).arg("--out").arg(out);
    if kill.is_some() {
        // The kill and the cost read the planner's `iteration=` lines, which the
        // launcher relays from a ready process only with -v.
        cmd.arg("-v");
    }
    cmd.args(["--set", "process.zenoh-bridge.disabled=true"]);
    for s in sets {
        cmd.args(["--set", s]);
    }
    let t0 = Instant::now();
    let mut child = cmd
        .env(
            "HIPPONAV_BUS_PREFIX",
            format!(
                "hbc{}{}",
                std::process::id(),
                t0.elapsed().as_nanos() % 100000
            ),
        )
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    let stderr = child.stderr.take().expect("piped");
    let report = out.join("launch.json");
    let kill = kill.map(|(p, it)| (p.to_string(), format!("iteration={it} ")));
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        let mut at = None;
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if let Some((p, pat)) = &kill {
                if at.is_none() && line.contains("[global-planner]") && line.contains(pat.as_str())
                {
                    if let Some(pid) = crate::chaos::last_pid(&report, p) {
                        // SAFETY: kill(2) of a pid of our own launch.
                        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                        at = Some(unix_now());
                    }
                }
            }
            all.push_str(&line);
            all.push('\n');
        }
        (all, at)
    });
    let st = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if t0.elapsed() > Duration::from_secs(600) {
            let _ = child.kill();
            break child.wait()?;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let wall_s = t0.elapsed().as_secs_f64();
    let (stderr, killed_at) = reader.join().unwrap_or_default();
    Ok(Run {
        ok: st.success(),
        wall_s,
        stderr,
        killed_at,
    })
}

/// Seconds since the Unix epoch of a tracing timestamp `2026-12-21T11:52:59.576839Z`
/// (the date is taken as today's: runs do not cross midnight).
fn log_time(line: &str) -> Option<f64> {
    let i = line.find('T')?;
    let t = line.get(i + 1..i + 16)?;
    let h: f64 = t.get(0..2)?.parse().ok()?;
    let m: f64 = t.get(3..5)?.parse().ok()?;
    let s: f64 = t.get(6..15)?.parse().ok()?;
    let now = unix_now();
    let day = (now / 86400.0).floor() * 86400.0;
    Some(day + h * 3600.0 + m * 60.0 + s)
}

/// A late tick the core logged ("a tick started late", spiking-core), and
/// where its time went.
struct LateTick {
    late_us: u64,
    cause: &'static str,
}

/// The worst late tick in a core's log.
fn worst_late_tick(log: &Path) -> Option<LateTick> {
    let text = std::fs::read_to_string(log).ok()?;
    let field = |l: &str, k: &str| -> Option<String> {
        let v = l.split(&format!(" {k}=")).nth(1)?;
        Some(v.split(' ').next()?.trim_matches('"').to_string())
    };
    text.lines()
        .filter(|l| l.contains("a tick started late"))
        .filter_map(|l| {
            let late_us: u64 = field(l, "late_us")?.parse().ok()?;
            let work: u64 = field(l, "prev_work_us")?.parse().ok()?;
            let cause = if 2 * work >= late_us {
                "the previous tick's work"
            } else if field(l, "overrun_in")? == "sleep" {
                "a sleep woken late"
            } else {
                "a poll that lost the CPU"
            };
            Some(LateTick { late_us, cause })
        })
        .max_by_key(|t| t.late_us)
}

/// Kill → the planner's first `iteration=` line after it (the run moving again).
fn restart_cost(r: &Run) -> Option<f64> {
    let k = r.killed_at?;
    r.stderr
        .lines()
        .filter(|l| {
            l.contains("[global-planner]") && l.contains(" iteration=") && l.contains("iteration")
        })
        .filter_map(log_time)
        .find(|&t| t > k + 0.0005)
        .map(|t| t - k)
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

use super::read_json;

pub fn crash(a: CrashArgs) -> anyhow::Result<()> {
    use std::fmt::Write;
    std::fs::create_dir_all(&a.out)?;
    let mut t = String::new();
    // 1. Checkpoint size and write time per iteration.
    let _ = writeln!(
        t,
        "Durable checkpoints (core journal) per iteration, lockstep, {}:\n",
        a.manifest.display()
    );
    let _ = writeln!(t, "| world | iterations | checkpoints | journal bytes | bytes / iteration | write µs mean | write µs max |");
    let _ = writeln!(t, "|---|---|---|---|---|---|---|");
    for w in &a.worlds {
        let out = a.out.join("size");
        let r = launch(
            &a.manifest,
            &out,
            &[format!("world={}", std::fs::canonicalize(w)?.display())],
            None,
        )?;
        if !r.ok {
            anyhow::bail!("{}: launch failed\n{}", w.display(), r.stderr);
        }
        let s = read_json(&out.join("summary.json"))?;
        let c = &s["core_timing"];
        let n = c["checkpoints"].as_u64().unwrap_or(0).max(1);
        let it = s["iterations"].as_u64().unwrap_or(0).max(1);
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {:.0} | {:.1} | {} |",
            w.file_stem().unwrap_or_default().to_string_lossy(),
            it,
            c["checkpoints"],
            c["journal_bytes"],
            c["journal_bytes"].as_u64().unwrap_or(0) as f64 / it as f64,
            c["checkpoint_write_us_total"].as_u64().unwrap_or(0) as f64 / n as f64,
            c["checkpoint_write_us_max"]
        );
        eprintln!("bench crash: {} done", w.display());
    }
    // 2. On vs off.
    // Off: no core journal, no CHECKPOINT grants (the manifest variables of base/sim.toml).
    let off: Vec<String> = vec!["core_journal=none".into(), "checkpoints=off".into()];
    let (mut on_s, mut off_s) = (Vec::new(), Vec::new());
    for i in 0..a.runs {
        for (sets, v) in [(&Vec::new(), &mut on_s), (&off, &mut off_s)] {
            let r = launch(&a.manifest, &a.out.join(format!("onoff{i}")), sets, None)?;
            if !r.ok {
                anyhow::bail!("{}: launch failed\n{}", a.manifest.display(), r.stderr);
            }
            v.push(r.wall_s);
        }
    }
    let (on, offm) = (median(&mut on_s), median(&mut off_s));
    let _ = writeln!(
        t,
        "\nLockstep whole-run wall time (hipponav launch, spawn → exit), median of {}:\n",
        a.runs
    );
    let _ = writeln!(t, "| checkpoints | wall s (median) | min | max |");
    let _ = writeln!(t, "|---|---|---|---|");
    let _ = writeln!(
        t,
        "| on (journal + CHECKPOINT grants) | {on:.3} | {:.3} | {:.3} |",
        on_s[0],
        on_s[on_s.len() - 1]
    );
    let _ = writeln!(
        t,
        "| off | {offm:.3} | {:.3} | {:.3} |",
        off_s[0],
        off_s[off_s.len() - 1]
    );
    let _ = writeln!(
        t,
        "\non/off = {:.3} ({:+.1} %)",
        on / offm,
        100.0 * (on / offm - 1.0)
    );
    // 3. Restart cost per process.
    let _ = writeln!(t, "\nRestart cost (SIGKILL at iteration 8 → the planner's next iteration; restart backoff 200 ms included), median of 3:\n");
    // "measured": runs whose kill fired and whose planner went on afterwards.
    let _ = writeln!(
        t,
        "| process | restart cost s (median) | runs ok | measured |"
    );
    let _ = writeln!(t, "|---|---|---|---|");
    // The planner also with a physical robot (its robot log is read back) and on a
    // board (the rewind is answered from spinnaker-link's history); robot-link
    // reads its journal (no rewind).
    let rows: [(&str, &str, Option<&str>); 7] = [
        ("spiking-core", "spiking-core", None),
        ("robot-sim", "robot-sim", None),
        ("map-store", "map-store", None),
        ("global-planner", "global-planner", None),
        (
            "global-planner, physical robot (robot-link + robot-emu)",
            "global-planner",
            Some("robot=robot-link"),
        ),
        (
            "robot-link (physical robot, emulated; its journal read back)",
            "robot-link",
            Some("robot=robot-link"),
        ),
        (
            "global-planner, SpiNNaker board (spinnaker-link + board-emu)",
            "global-planner",
            Some("core=spinnaker-link"),
        ),
    ];
    for (i_row, (label, p, set)) in rows.into_iter().enumerate() {
        let mut v = Vec::new();
        let mut ok = 0;
        let mut sets = vec!["sim_move_delay_ms=50".to_string()];
        sets.extend(set.map(str::to_string));
        for i in 0..3 {
            let r = launch(
                &a.manifest,
                &a.out.join(format!("restart-{i_row}-{i}")),
                &sets,
                Some((p, 8)),
            )?;
            ok += r.ok as usize;
            if let Some(c) = restart_cost(&r) {
                v.push(c);
            }
        }
        let n = v.len();
        let _ = writeln!(t, "| {label} | {:.3} | {ok}/3 | {n}/3 |", median(&mut v));
        eprintln!("bench crash: restart {label} done");
    }
    println!("{t}");
    if let Some(f) = &a.table {
        std::fs::write(f, &t)?;
    }
    Ok(())
}

/// The floor rows: a bare pacing loop (bench::floor::pacing) idle, idle never
/// sleeping, and under two CPU burners; what the core's rows cannot beat here.
fn floor_table(
    t: &mut String,
    ticks: u64,
    sched: Option<runtime::placement::Sched>,
    idle_only: bool,
) -> anyhow::Result<()> {
    use super::floor::pacing as floor;
    use clock::DEADLINE_SPIN;
    use std::fmt::Write;
    let _ = writeln!(
        t,
        "Floor: a bare 1 ms pacing loop on one thread (no bus, no network, nothing to \
         compute), {ticks} ticks per pass:\n"
    );
    let _ = writeln!(t, "| load | thread | polls the last µs | late p50 µs | late p99 µs | late max µs | ticks ≥ 1 ms late |");
    let _ = writeln!(t, "|---|---|---|---|---|---|---|");
    let mut passes = vec![(0, DEADLINE_SPIN), (0, Duration::from_millis(1))];
    if !idle_only {
        passes.push((2, DEADLINE_SPIN));
    }
    for (load, spin) in passes {
        let mut b = burners(load)?;
        let l = floor(ticks, sched, spin);
        for mut c in b.drain(..) {
            let _ = c.kill();
            let _ = c.wait();
        }
        let l = l.context("the pacing floor")?;
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} | {} | {} |",
            if load == 0 {
                "idle".to_string()
            } else {
                format!("{load} × yes")
            },
            sched
                .map(|s| s.to_string())
                .unwrap_or_else(|| "other".into()),
            spin.as_micros(),
            l.quantile(0.5),
            l.quantile(0.99),
            l.max(),
            l.at_least(1000)
        );
        eprintln!(
            "bench realtime: floor, load {load}, spin {} µs done",
            spin.as_micros()
        );
    }
    let _ = writeln!(t);
    Ok(())
}

fn burners(n: usize) -> anyhow::Result<Vec<Child>> {
    (0..n)
        .map(|_| {
            Command::new("yes")
                .stdout(Stdio::null())
                .spawn()
                .context("starting `yes` (CPU burner)")
        })
        .collect()
}

pub fn realtime(a: RealtimeArgs) -> anyhow::Result<()> {
    use std::fmt::Write;
    std::fs::create_dir_all(&a.out)?;
    let cases: Vec<(String, String)> = if a.cases.is_empty() {
        vec![
            (
                "launch/sim-4x4.toml".into(),
                "launch/worlds/test4x4simple.toml".into(),
            ),
            (
                "launch/sim-6x6.toml".into(),
                "launch/worlds/test6x6simple.toml".into(),
            ),
            (
                "launch/robot-emu-4x4.toml".into(),
                "launch/worlds/robotDemo.toml".into(),
            ),
        ]
    } else {
        a.cases
            .iter()
            .map(|c| {
                let (m, w) = c.split_once(':').unwrap_or((c.as_str(), ""));
                (m.to_string(), w.to_string())
            })
            .collect()
    };
    let mut t = String::new();
    // The tick thread's policy where this user may use it (as spiking-core asks).
    let fifo = runtime::placement::Sched::Fifo(50);
    let rt = runtime::placement::check_sched(fifo)
        .is_ok()
        .then_some(fifo);
    if a.floor_s > 0 {
        floor_table(&mut t, a.floor_s * 1000, rt, a.idle_only)?;
    }
    let _ = writeln!(
        t,
        "Real-time multi-process runs (`--set clock=realtime`), {} per case and load:\n",
        a.runs
    );
    let _ = writeln!(t, "| world | load | tick thread | reference map | self-check ok | late p50 µs | late p99 µs (target < 100, idle) | late max µs | the worst tick's time went to | late injections (total) | drift % (median; target within ±0.1) | ppc fallbacks | restarts (why) |");
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    // (burners, the core's policy, its --rt-spin-us): idle, idle never sleeping,
    // loaded, loaded with the core at `core_sched`.
    let mut loads: Vec<(usize, Option<String>, Option<u64>)> =
        vec![(0, None, None), (0, None, Some(1000))];
    if !a.idle_only {
        loads.push((2, None, None));
        if a.core_sched != "none" {
            let s = runtime::placement::Sched::parse(&a.core_sched)
                .map_err(|e| anyhow::anyhow!("--core-sched {}: {e}", a.core_sched))?;
            match runtime::placement::check_sched(s) {
                Ok(()) => loads.push((2, Some(s.to_string()), None)),
                Err(e) => eprintln!("bench realtime: no pass with the core at {s}: {e}"),
            }
        }
    }
    for (m, w) in &cases {
        // The reference: the lockstep in-process run of the same world.
        let world = std::fs::canonicalize(w).with_context(|| w.clone())?;
        let refdir = a.out.join("reference");
        let _ = std::fs::remove_dir_all(&refdir);
        let st = Command::new(std::env::current_exe()?)
            .args(["run", "--world"])
            .arg(&world)
            .arg("--out")
            .arg(&refdir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()?;
        anyhow::ensure!(
            st.success(),
            "hipponav run --world {} failed",
            world.display()
        );
        let reference = std::fs::read(refdir.join("final_map.txt"))?;
        for (load, sched, spin) in &loads {
            let load = *load;
            let mut b = burners(load)?;
            let (mut ok_map, mut ok_check) = (0, 0);
            let (mut p50, mut p99, mut mx, mut drift) = (Vec::new(), Vec::new(), 0u64, Vec::new());
            let (mut late, mut fallbacks) = (0u64, 0u64);
            let mut policies = std::collections::BTreeSet::new();
            let mut worst: Option<LateTick> = None;
            let mut restarted: Vec<String> = Vec::new();
            // Every launch keeps its directory (logs, launch.json): a restart or a
            // failure in one pass must still be readable after the later ones.
            let pass = match (load, sched, spin) {
                (0, _, None) => "idle".to_string(),
                (0, _, Some(us)) => format!("idle-spin{us}"),
                (n, None, _) => format!("{n}yes"),
                (n, Some(s), _) => format!("{n}yes-{}", s.replace(':', "")),
            };
            let stem = world.file_stem().unwrap_or_default().to_string_lossy();
            for i in 0..a.runs {
                let out = a.out.join(format!("rt-{stem}-{pass}-{i}"));
                let mut sets = vec![
                    "clock=realtime".to_string(),
                    format!("world={}", world.display()),
                ];
                sets.extend(
                    sched
                        .iter()
                        .map(|s| format!("process.spiking-core.sched={s}")),
                );
                sets.extend(spin.iter().map(|us| format!("rt_spin_us={us}")));
                let r = launch(Path::new(m), &out, &sets, None)?;
                restarted.extend(restarts_why(&out, i));
                if !r.ok {
                    eprintln!(
                        "bench realtime: {m} run {i} failed (logs in {}):\n{}",
                        out.join("logs").display(),
                        r.stderr
                            .lines()
                            .rev()
                            .take(5)
                            .collect::<Vec<_>>()
                            .join("\n")
                    );
                    continue;
                }
                if std::fs::read(out.join("final_map.txt")).ok().as_deref() == Some(&reference[..])
                {
                    ok_map += 1;
                }
                let s = read_json(&out.join("summary.json"))?;
                if s["self_check"]["agree"] == true {
                    ok_check += 1;
                }
                let c = &s["core_timing"];
                p50.push(c["late_p50_us"].as_f64().unwrap_or(f64::NAN));
                p99.push(c["late_p99_us"].as_f64().unwrap_or(f64::NAN));
                mx = mx.max(c["late_max_us"].as_u64().unwrap_or(0));
                late += c["late_injections"].as_u64().unwrap_or(0);
                drift.push(c["drift_pct"].as_f64().unwrap_or(f64::NAN));
                fallbacks += s["ppc_fallbacks"].as_u64().unwrap_or(0);
                policies.insert(c["tick_sched"].as_str().unwrap_or("?").to_string());
                if let Some(w) = worst_late_tick(&out.join("logs/spiking-core.log")) {
                    if worst.as_ref().is_none_or(|x| w.late_us > x.late_us) {
                        worst = Some(w);
                    }
                }
            }
            for mut c in b.drain(..) {
                let _ = c.kill();
                let _ = c.wait();
            }
            let (p99m, driftm) = (median(&mut p99), median(&mut drift));
            let verdict = |ok: bool| if ok { "met" } else { "MISSED" };
            let _ = writeln!(
                t,
                "| {} | {} | {} | {ok_map}/{} | {ok_check}/{} | {:.0} | {p99m:.0} {} | {mx} | {} | {late} | {driftm:.3} {} | {fallbacks} | {} |",
                world.file_stem().unwrap_or_default().to_string_lossy(),
                match (load, sched, spin) {
                    (0, _, None) => "idle".to_string(),
                    (0, _, Some(us)) => format!("idle, core polling the last {us} µs"),
                    (_, None, _) => format!("{load} × yes"),
                    (_, Some(s), _) => format!("{load} × yes, core placed at {s}"),
                },
                policies.into_iter().collect::<Vec<_>>().join(", "),
                a.runs,
                a.runs,
                median(&mut p50),
                if load == 0 { verdict(p99m < 100.0) } else { "" },
                match &worst {
                    Some(w) => format!("{} ({} µs)", w.cause, w.late_us),
                    None => "no tick ≥ 1 ms late".into(),
                },
                verdict(driftm.abs() <= 0.1),
                if restarted.is_empty() {
                    "none".to_string()
                } else {
                    restarted.join("; ")
                },
            );
            eprintln!(
                "bench realtime: {m} load {load}{}{} done",
                sched
                    .as_ref()
                    .map(|s| format!(" (core {s})"))
                    .unwrap_or_default(),
                spin.map(|us| format!(" (spin {us} µs)"))
                    .unwrap_or_default()
            );
        }
    }
    println!("{t}");
    if let Some(f) = &a.table {
        std::fs::write(f, &t)?;
    }
    Ok(())
}
