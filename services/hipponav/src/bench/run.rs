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
    /// Also write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One row of the in-process table.
#[derive(Debug, serde::Serialize)]
pub struct Row {
    pub world: String,
    pub mode: &'static str,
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

pub fn in_process(a: &Args) -> anyhow::Result<Vec<Row>> {
    let worlds = if a.worlds.is_empty() {
        vec![PathBuf::from("launch/worlds/test6x6simple.toml")]
    } else {
        a.worlds.clone()
    };
    let opts = RunOptions {
        decoder: if a.compact {
            Decoder::Compact
        } else {
            Decoder::GateLevel
        },
        ..RunOptions::default()
    };
    let mut rows = Vec::new();
    for wp in &worlds {
        let world = World::load(wp)?;
        let (mut walls, mut sweeps) = (Vec::new(), Vec::new());
        let mut last = None;
        for _ in 0..a.repeat.max(1) {
            let r = run_world(
                &world,
                &opts,
                Recorder {
                    skip_il: true,
                    ..Recorder::default()
                },
            )?;
            walls.push(r.summary.wall_s);
            sweeps.push(r.sweep_s);
            last = Some(r.summary);
        }
        let s = last.expect("repeat >= 1");
        let wall_min = walls.iter().cloned().fold(f64::INFINITY, f64::min);
        let wall = median(&mut walls);
        rows.push(Row {
            world: world.name.clone(),
            mode: "in-process lockstep",
            iterations: s.iterations,
            ticks: s.ticks,
            goal_reached: s.goal_reached,
            wall_s_median: wall,
            wall_s_min: wall_min,
            sweep_s_median: median(&mut sweeps),
            ratio: wall / (s.ticks as f64 / 1000.0),
        });
    }
    Ok(rows)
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

/// Times `hipponav launch MANIFEST` as a child process. The wall time is the
/// launcher's own (first spawn to last exit, from launch.json), i.e. it includes
/// process start-up, network build in the core and the final sweep in the map-store.
pub fn multi_process(a: &Args) -> anyhow::Result<Vec<Row>> {
    use anyhow::Context;
    let manifests = if !a.manifests.is_empty() {
        a.manifests.clone()
    } else if a.worlds.is_empty() {
        vec![PathBuf::from("launch/sim-6x6.toml")]
    } else {
        Vec::new()
    };
    let exe = std::env::current_exe().context("locating the hipponav executable")?;
    let mut rows = Vec::new();
    for m in &manifests {
        let (mut walls, mut loops, mut commands) = (Vec::new(), Vec::new(), Vec::new());
        let mut last: Option<serde_json::Value> = None;
        let name = m
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| m.display().to_string());
        for i in 0..a.repeat.max(1) {
            let out =
                std::env::temp_dir().join(format!("hipponav-bench-run-{}-{i}", std::process::id()));
            let _ = std::fs::remove_dir_all(&out);
            let t0 = std::time::Instant::now();
            let st = std::process::Command::new(&exe)
                .arg("launch")
                .arg(m)
                .arg("--out")
                .arg(&out)
                .args(["--set", "process.zenoh-bridge.disabled=true"])
                .env(
                    "HIPPONAV_BUS_PREFIX",
                    format!("bench{}_{i}_", std::process::id()),
                )
                .env("RUST_LOG", "warn")
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .status()
                .with_context(|| format!("running {} launch {}", exe.display(), m.display()))?;
            commands.push(t0.elapsed().as_secs_f64());
            anyhow::ensure!(
                st.success(),
                "launch {} failed ({st}); run it by hand to see why",
                m.display()
            );
            let read = |f: &str| -> anyhow::Result<serde_json::Value> {
                let p = out.join(f);
                let t = std::fs::read_to_string(&p)
                    .with_context(|| format!("reading {}", p.display()))?;
                serde_json::from_str(&t).with_context(|| format!("parsing {}", p.display()))
            };
            let launch = read("launch.json")?;
            walls.push(launch["wall_s"].as_f64().unwrap_or(f64::NAN));
            let planner = read("planner_summary.json")?;
            loops.push(planner["phases"]["loop_s"].as_f64().unwrap_or(f64::NAN));
            last = Some(read("summary.json")?);
            let _ = std::fs::remove_dir_all(&out);
        }
        let s = last.context("repeat >= 1")?;
        let ticks = s["ticks"].as_u64().unwrap_or(0);
        let mut row = |mode: &'static str, v: &mut Vec<f64>| {
            let min = v.iter().cloned().fold(f64::INFINITY, f64::min);
            let med = median(v);
            rows.push(Row {
                world: name.clone(),
                mode,
                iterations: s["iterations"].as_u64().unwrap_or(0),
                ticks,
                goal_reached: s["goal_reached"].as_bool().unwrap_or(false),
                wall_s_median: med,
                wall_s_min: min,
                sweep_s_median: f64::NAN,
                ratio: med / (ticks.max(1) as f64 / 1000.0),
            });
        };
        row("multi-process loop", &mut loops);
        row("launcher (1st spawn→exit)", &mut walls);
        row("command (spawn→exit)", &mut commands);
    }
    Ok(rows)
}

/// The goals of the runtime work: the multi-process navigation loop within 1.5×
/// the in-process one, the whole launch command under 100 ms.
fn print_targets(rows: &[Row]) {
    for r in rows.iter().filter(|r| r.mode == "in-process lockstep") {
        let find = |mode: &str| {
            rows.iter()
                .find(|x| x.mode == mode && x.ticks == r.ticks && x.iterations == r.iterations)
        };
        if let Some(l) = find("multi-process loop") {
            let target = 1.5 * r.wall_s_median;
            println!(
                "target {}: multi-process loop {:.2} ms vs 1.5 × in-process {:.2} ms = {:.2} ms: {}",
                r.world,
                l.wall_s_median * 1e3,
                r.wall_s_median * 1e3,
                target * 1e3,
                if l.wall_s_median <= target { "met" } else { "MISSED" }
            );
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

pub fn main(a: Args) -> anyhow::Result<()> {
    let mut rows = in_process(&a)?;
    if !a.no_launch {
        rows.extend(multi_process(&a)?);
    }
    print_table(&rows);
    print_targets(&rows);
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&rows)? + "\n")?;
    }
    Ok(())
}
