//! `hipponav bench run`: wall time of whole experiments vs their biological duration.
//! This file holds the in-process part (brain + controller + simulated robot in one
//! process, lockstep); the multi-process part is added next to it.
use nav::record::Recorder;
use nav::runner::{run_world, Decoder, RunOptions};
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
        "{:<18} {:<22} {:>6} {:>8} {:>9} {:>11} {:>10} {:>10} {:>12}",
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
            "{:<18} {:<22} {:>6} {:>8} {:>9.3} {:>11.2} {:>10.2} {:>10.5} {:>12.0}",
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

pub fn main(a: Args) -> anyhow::Result<()> {
    let rows = in_process(&a)?;
    print_table(&rows);
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&rows)? + "\n")?;
    }
    Ok(())
}
