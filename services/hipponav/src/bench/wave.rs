//! `hipponav bench wave`: the spiking wavefront planner's cost per plan
//! (docs/wavefront.md#planning-cost): ticks the wave network simulates and wall
//! time, on generated worlds of several sizes.
use brain::wavefront::{WaveParams, Wavefront};
use std::path::PathBuf;
use std::time::Instant;
use vocab::World;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Grid sides to measure (square worlds).
    #[arg(long = "size", default_values_t = [16u32, 64, 256])]
    pub sizes: Vec<u32>,
    /// Obstacle density of the generated worlds, percent.
    #[arg(long, default_value_t = 20)]
    pub density: u32,
    /// Waves per size (the median is reported).
    #[arg(long, default_value_t = 9)]
    pub repeat: u32,
    /// Synaptic delay between neighbouring cells, ticks.
    #[arg(long, default_value_t = 1)]
    pub delay: u32,
    /// Also write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, serde::Serialize)]
struct Row {
    size: String,
    /// What the wave may cross: `known` (every free cell known) or `empty` (nothing
    /// known: the whole grid open, the first plan of an exploration).
    map: &'static str,
    neurons: u64,
    synapses: u64,
    build_ms: f64,
    /// Ticks simulated per wave (goal stimulus until the wave died out).
    ticks: u64,
    /// Ticks until the start cell's neuron fired (the decision latency).
    start_ticks: u32,
    spikes: u64,
    /// First wave, including gating all synapses of the map.
    first_ms: f64,
    /// Median of the repeated waves (gating unchanged).
    median_ms: f64,
}

pub fn main(a: Args) -> anyhow::Result<()> {
    let mut rows = Vec::new();
    for &s in &a.sizes {
        let w = World::generate(s, s, a.density, 7);
        let goal = w.pos(w.goal) - 1;
        let start = (w.pos(w.start) - 1) as usize;
        for (map, open) in [
            (
                "known",
                w.obstacles.iter().map(|&o| !o).collect::<Vec<bool>>(),
            ),
            ("empty", vec![true; w.obstacles.len()]),
        ] {
            let t = Instant::now();
            let mut net = Wavefront::new(s, s, WaveParams { delay: a.delay })?;
            let build_ms = t.elapsed().as_secs_f64() * 1e3;
            let (neurons, synapses, _) = net.network().counts();
            let t = Instant::now();
            let first = net.wave(goal, &open).map_err(anyhow::Error::msg)?;
            let first_ms = t.elapsed().as_secs_f64() * 1e3;
            let mut ms = Vec::new();
            for _ in 0..a.repeat.max(1) {
                let t = Instant::now();
                let r = net.wave(goal, &open).map_err(anyhow::Error::msg)?;
                ms.push(t.elapsed().as_secs_f64() * 1e3);
                anyhow::ensure!(r == first, "waves on the same map differ");
            }
            ms.sort_by(|x, y| x.total_cmp(y));
            rows.push(Row {
                size: format!("{s}x{s}"),
                map,
                neurons,
                synapses,
                build_ms,
                ticks: first.ticks,
                start_ticks: first.first[start].unwrap_or(0),
                spikes: first.spikes,
                first_ms,
                median_ms: ms[ms.len() / 2],
            });
        }
    }
    println!(
        "wavefront planning cost (density {}%, delay {} tick{}, {} waves per row; {} build)",
        a.density,
        a.delay,
        if a.delay == 1 { "" } else { "s" },
        a.repeat,
        if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        }
    );
    println!(
        "{:<9} {:<6} {:>8} {:>9} {:>9} {:>7} {:>8} {:>8} {:>10} {:>10}",
        "grid",
        "map",
        "neurons",
        "synapses",
        "build ms",
        "ticks",
        "to start",
        "spikes",
        "first ms",
        "median ms"
    );
    for r in &rows {
        println!(
            "{:<9} {:<6} {:>8} {:>9} {:>9.1} {:>7} {:>8} {:>8} {:>10.2} {:>10.2}",
            r.size,
            r.map,
            r.neurons,
            r.synapses,
            r.build_ms,
            r.ticks,
            r.start_ticks,
            r.spikes,
            r.first_ms,
            r.median_ms
        );
    }
    if let Some(f) = &a.json {
        std::fs::write(f, serde_json::to_string_pretty(&rows)? + "\n")?;
        println!("written to {}", f.display());
    }
    Ok(())
}
