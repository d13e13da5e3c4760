//! `hipponav bench run`: wall time of whole experiments vs their biological duration.
//! Two modes side by side: in-process (brain + controller + simulated robot in one
//! process, lockstep) and multi-process (`hipponav launch` of a manifest: separate
//! OS processes over iceoryx2, lockstep), so the cost of the runtime is visible.
use experiment::{run_world, Decoder, RunOptions};
use nav::record::Recorder;
use nav::World;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// World files to run (default: launch/worlds/test6x6simple.toml).
    #[arg(long = "world")]
    pub worlds: Vec<PathBuf>,
    /// Runs per world (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
    /// Use the compact DG decoder.
    #[arg(long)]
    pub compact: bool,
    /// Manifests to time as multi-process runs (default: launch/sim-6x6.toml when no
    /// --world is given). Each run is a full `hipponav launch` with the Zenoh bridge off.
    #[arg(long = "manifest")]
    pub manifests: Vec<PathBuf>,
    /// Skip the multi-process runs.
    #[arg(long)]
    pub no_launch: bool,
    /// Also time every manifest with `hipponav launch --record` (the recorder
    /// writing every topic into an MCAP file) in the same rounds, and print what
    /// the recording costs the loop and the command.
    #[arg(long)]
    pub record: bool,
    /// Also write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One row of the in-process table.
#[derive(Debug, serde::Serialize)]
pub struct Row {
    pub world: String,
    pub mode: String,
    pub iterations: u64,
    pub ticks: u64,
    pub goal_reached: bool,
    pub wall_s_median: f64,
    pub wall_s_min: f64,
    pub sweep_s_median: f64,
    /// wall / biological duration (ticks ms): < 1 is faster than real time.
    pub ratio: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The worlds of the in-process runs.
fn worlds(a: &Args) -> Vec<PathBuf> {
    if a.worlds.is_empty() {
        vec![PathBuf::from("launch/worlds/test6x6simple.toml")]
    } else {
        a.worlds.clone()
    }
}

/// The manifests of the multi-process runs.
fn manifests(a: &Args) -> Vec<PathBuf> {
    if !a.manifests.is_empty() {
        a.manifests.clone()
    } else if a.worlds.is_empty() {
        vec![PathBuf::from("launch/sim-6x6.toml")]
    } else {
        Vec::new()
    }
}

/// One in-process run: wall and sweep time (s) and its summary.
type InRun = (f64, f64, nav::Summary);

fn in_process_once(world: &World, opts: &RunOptions) -> anyhow::Result<InRun> {
    let r = run_world(
        world,
        opts,
        Recorder {
            skip_il: true,
            ..Recorder::default()
        },
    )?;
    Ok((r.summary.wall_s, r.sweep_s, r.summary))
}

/// The in-process run as its own fresh process (`hipponav run --no-spikes`): its
/// loop time from summary.json. It starts cold, as every process of a launch does,
/// while the runs of [`in_process_once`] after the first find this process's
/// caches, page tables and allocator warm (a fresh 6×6 loop takes about twice as
/// long as a warm one on this machine).
fn in_process_fresh(world: &std::path::Path, compact: bool, i: u32) -> anyhow::Result<f64> {
    use anyhow::Context;
    let exe = std::env::current_exe().context("locating the hipponav executable")?;
    let out = std::env::temp_dir().join(format!("hipponav-bench-fresh-{}-{i}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let st = std::process::Command::new(&exe)
        .arg("run")
        .arg("--world")
        .arg(world)
        .arg("--out")
        .arg(&out)
        .args(["--decoder", if compact { "compact" } else { "gate" }])
        .args(["--no-spikes", "-q"])
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .with_context(|| format!("running {} run --world {}", exe.display(), world.display()))?;
    anyhow::ensure!(
        st.success(),
        "hipponav run --world {} failed ({st})",
        world.display()
    );
    let p = out.join("summary.json");
    let v = super::read_json(&p)?;
    let _ = std::fs::remove_dir_all(&out);
    v["wall_s"]
        .as_f64()
        .with_context(|| format!("{}: no wall_s", p.display()))
}

/// A row from the runs' times `v` (s): their median and minimum.
fn row(
    world: &str,
    mode: &str,
    (iterations, ticks, goal_reached): (u64, u64, bool),
    mut v: Vec<f64>,
    sweep_s_median: f64,
) -> Row {
    let wall_s_min = v.iter().cloned().fold(f64::INFINITY, f64::min);
    let wall_s_median = median(&mut v);
    Row {
        world: world.to_string(),
        mode: mode.to_string(),
        iterations,
        ticks,
        goal_reached,
        wall_s_median,
        wall_s_min,
        sweep_s_median,
        ratio: wall_s_median / (ticks.max(1) as f64 / 1000.0),
    }
}

fn in_process_rows(worlds: &[World], runs: &[Vec<InRun>], fresh: &[Vec<f64>]) -> Vec<Row> {
    let mut rows = Vec::new();
    for (j, world) in worlds.iter().enumerate() {
        let Some(s) = runs.last().map(|r| &r[j].2) else {
            continue;
        };
        let what = (s.iterations, s.ticks, s.goal_reached);
        let mut sweeps: Vec<f64> = runs.iter().map(|r| r[j].1).collect();
        rows.push(row(
            &world.name,
            "in-process lockstep",
            what,
            runs.iter().map(|r| r[j].0).collect(),
            median(&mut sweeps),
        ));
        if !fresh.is_empty() {
            rows.push(row(
                &world.name,
                "in-process, fresh process",
                what,
                fresh.iter().map(|r| r[j]).collect(),
                f64::NAN,
            ));
        }
    }
    rows
}

pub fn print_table(rows: &[Row]) {
    println!(
        "{:<18} {:<26} {:>6} {:>8} {:>9} {:>11} {:>10} {:>10} {:>12}",
        "world",
        "mode",
        "iters",
        "ticks",
        "bio (s)",
        "wall (ms)",
        "sweep(ms)",
        "wall/bio",
        "× real time"
    );
    for r in rows {
        println!(
            "{:<18} {:<26} {:>6} {:>8} {:>9.3} {:>11.2} {:>10.2} {:>10.5} {:>12.0}",
            r.world,
            r.mode,
            r.iterations,
            r.ticks,
            r.ticks as f64 / 1000.0,
            r.wall_s_median * 1e3,
            r.sweep_s_median * 1e3,
            r.ratio,
            1.0 / r.ratio
        );
    }
}

/// One `hipponav launch` run: launcher wall, planner loop and whole command
/// time (s), and the map-store's summary.json.
struct LaunchRun {
    wall: f64,
    loop_s: f64,
    command: f64,
    summary: serde_json::Value,
    /// With `--record`: the MCAP file's size.
    recorded_bytes: Option<u64>,
}

/// Times `hipponav launch MANIFEST` as a child process. The wall time is the
/// launcher's own (first spawn to last exit, from launch.json), i.e. it includes
/// process start-up, network build in the core and the final sweep in the map-store.
fn launch_once(m: &std::path::Path, i: u32, record: bool) -> anyhow::Result<LaunchRun> {
    use anyhow::Context;
    let out = std::env::temp_dir().join(format!("hipponav-bench-run-{}-{i}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    // A bus domain per launch, removed afterwards (a launch leaves a domain it
    // was given alone).
    let prefix = format!(
        "bench{}_{i}{}_",
        std::process::id(),
        if record { "r" } else { "" }
    );
    let mcap = out.with_extension("mcap");
    let command = super::quiet_launch(m, &out, &prefix, |c| {
        if record {
            c.arg("--record").arg(&mcap);
        }
    })?
    .as_secs_f64();
    let read = |f: &str| super::read_json(&out.join(f));
    let launch = read("launch.json")?;
    let planner = read("planner_summary.json")?;
    let run = LaunchRun {
        wall: launch["wall_s"].as_f64().unwrap_or(f64::NAN),
        loop_s: planner["phases"]["loop_s"].as_f64().unwrap_or(f64::NAN),
        command,
        summary: read("summary.json")?,
        recorded_bytes: record
            .then(|| std::fs::metadata(&mcap).map(|m| m.len()))
            .transpose()
            .with_context(|| format!("the recording {}", mcap.display()))?,
    };
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_file(&mcap);
    Ok(run)
}

fn launch_rows(manifests: &[PathBuf], runs: &[Vec<LaunchRun>], suffix: &str) -> Vec<Row> {
    let mut rows = Vec::new();
    for (k, m) in manifests.iter().enumerate() {
        let name = m
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| m.display().to_string());
        let Some(s) = runs.last().map(|r| &r[k].summary) else {
            continue;
        };
        let what = (
            s["iterations"].as_u64().unwrap_or(0),
            s["ticks"].as_u64().unwrap_or(0),
            s["goal_reached"].as_bool().unwrap_or(false),
        );
        for (mode, v) in [
            (
                "multi-process loop",
                runs.iter().map(|r| r[k].loop_s).collect(),
            ),
            (
                "launcher (1st spawn→exit)",
                runs.iter().map(|r| r[k].wall).collect(),
            ),
            (
                "command (spawn→exit)",
                runs.iter().map(|r| r[k].command).collect(),
            ),
        ] {
            rows.push(row(&name, &format!("{mode}{suffix}"), what, v, f64::NAN));
        }
    }
    rows
}

/// Per-round ratios of the multi-process loop to each in-process baseline.
struct Paired {
    world: String,
    warm: Vec<f64>,
    fresh: Vec<f64>,
}

/// The goals of the runtime work: the multi-process navigation loop within 1.5×
/// the in-process one, the whole launch command under 100 ms. The loop ratio is
/// the median of per-round ratios: each round runs both modes back to back, so a
/// virtual machine that changes speed between rounds (this one does, by up to 2×)
/// slows both sides of a ratio alike.
/// Both baselines are judged: the warm in-process loop (this process, after its
/// first run) and the fresh one (a new process, cold like the launch's).
fn print_targets(rows: &[Row], paired: &[Paired]) {
    for r in rows.iter().filter(|r| r.mode == "in-process lockstep") {
        let find = |mode: &str| {
            rows.iter()
                .find(|x| x.mode == mode && x.ticks == r.ticks && x.iterations == r.iterations)
        };
        if let (Some(l), Some(p)) = (
            find("multi-process loop"),
            paired.iter().find(|p| p.world == r.world),
        ) {
            let fresh = find("in-process, fresh process");
            for (what, base, ratios) in [
                ("in-process (warm, in this process)", Some(r), &p.warm),
                (
                    "in-process (fresh process, cold like a launch)",
                    fresh,
                    &p.fresh,
                ),
            ] {
                let (Some(base), false) = (base, ratios.is_empty()) else {
                    continue;
                };
                let mut v = ratios.clone();
                let ratio = median(&mut v);
                println!(
                    "target {}: multi-process loop {:.2} ms vs {what} {:.2} ms (medians); \
                     per-round ratio, median of {}: {:.2}× vs 1.5×: {}",
                    r.world,
                    l.wall_s_median * 1e3,
                    base.wall_s_median * 1e3,
                    v.len(),
                    ratio,
                    if ratio <= 1.5 { "met" } else { "MISSED" }
                );
            }
        }
        if let Some(c) = find("command (spawn→exit)") {
            println!(
                "target {}: launch command {:.1} ms vs 100 ms: {}",
                r.world,
                c.wall_s_median * 1e3,
                if c.wall_s_median <= 0.1 {
                    "met"
                } else {
                    "MISSED"
                }
            );
        }
    }
}

/// What `--record` costs: per round, the recorded launch against the plain one run
/// just before it (the same VM phase); medians of those ratios, and the file size.
fn print_recording_cost(manifests: &[PathBuf], plain: &[Vec<LaunchRun>], rec: &[Vec<LaunchRun>]) {
    for (k, m) in manifests.iter().enumerate() {
        let ratio = |f: fn(&LaunchRun) -> f64| {
            let mut v: Vec<f64> = plain
                .iter()
                .zip(rec)
                .map(|(p, r)| f(&r[k]) / f(&p[k]))
                .collect();
            median(&mut v)
        };
        let mut bytes: Vec<f64> = rec
            .iter()
            .filter_map(|r| r[k].recorded_bytes.map(|b| b as f64))
            .collect();
        println!(
            "recording {}: loop {:.2}× and command {:.2}× the unrecorded launch (per-round medians of {}); MCAP file {:.0} KiB",
            m.display(),
            ratio(|r| r.loop_s),
            ratio(|r| r.command),
            rec.len(),
            median(&mut bytes) / 1024.0
        );
    }
}

pub fn main(a: Args) -> anyhow::Result<()> {
    let world_files = worlds(&a);
    let worlds = world_files
        .iter()
        .map(|w| World::load(w))
        .collect::<Result<Vec<_>, _>>()?;
    let manifests = if a.no_launch {
        Vec::new()
    } else {
        manifests(&a)
    };
    let opts = RunOptions {
        decoder: if a.compact {
            Decoder::Compact
        } else {
            Decoder::GateLevel
        },
        ..RunOptions::default()
    };
    let (mut inr, mut fresh, mut mpr, mut rec) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for i in 0..a.repeat.max(1) {
        inr.push(
            worlds
                .iter()
                .map(|w| in_process_once(w, &opts))
                .collect::<anyhow::Result<Vec<_>>>()?,
        );
        if !manifests.is_empty() {
            fresh.push(
                world_files
                    .iter()
                    .map(|w| in_process_fresh(w, a.compact, i))
                    .collect::<anyhow::Result<Vec<_>>>()?,
            );
        }
        mpr.push(
            manifests
                .iter()
                .map(|m| launch_once(m, i, false))
                .collect::<anyhow::Result<Vec<_>>>()?,
        );
        if a.record {
            rec.push(
                manifests
                    .iter()
                    .map(|m| launch_once(m, i, true))
                    .collect::<anyhow::Result<Vec<_>>>()?,
            );
        }
        eprint!("\rbench run: round {}/{}", i + 1, a.repeat.max(1));
    }
    eprintln!();
    let mut rows = in_process_rows(&worlds, &inr, &fresh);
    // A manifest runs the world of the in-process row with the same ticks and
    // iterations (the same experiment): those two are paired per round.
    let mut paired = Vec::new();
    for (j, w) in worlds.iter().enumerate() {
        let s = &inr[0][j].2;
        if let Some(k) = mpr[0].iter().position(|l| {
            l.summary["ticks"].as_u64() == Some(s.ticks)
                && l.summary["iterations"].as_u64() == Some(s.iterations)
        }) {
            let warm = inr
                .iter()
                .zip(&mpr)
                .map(|(a, b)| b[k].loop_s / a[j].0)
                .collect();
            let fresh = fresh
                .iter()
                .zip(&mpr)
                .map(|(a, b)| b[k].loop_s / a[j])
                .collect();
            paired.push(Paired {
                world: w.name.clone(),
                warm,
                fresh,
            });
        }
    }
    rows.extend(launch_rows(&manifests, &mpr, ""));
    if a.record {
        rows.extend(launch_rows(&manifests, &rec, " + record"));
    }
    print_table(&rows);
    print_targets(&rows, &paired);
    if a.record {
        print_recording_cost(&manifests, &mpr, &rec);
    }
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "rows": rows,
            "paired_loop_ratios": paired.iter().map(|p| serde_json::json!({"world": p.world, "ratios": p.warm, "ratios_fresh": p.fresh})).collect::<Vec<_>>(),
        });
        std::fs::write(p, serde_json::to_string_pretty(&doc)? + "\n")?;
    }
    Ok(())
}
