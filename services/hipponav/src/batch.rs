//! `hipponav batch`: many worlds in parallel (in-process runs, one thread each, up
//! to --jobs at once), one CSV and one JSON row per world, a summary table and a
//! PNG plot of path length against the shortest path (docs/batch.md).
use anyhow::Context;
use experiment::{run_world, RunOptions};
use nav::record::Recorder;
use nav::{Config, World};
use runtime::cli::PlannerArg;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:
  hipponav batch launch/worlds/test6x6simple.toml launch/worlds/deadends8x8.toml --out /tmp/b
  hipponav batch --generate 20 --size 6x6..16x16 --density 20 --seed 1 --jobs 2 --out /tmp/b

Writes DIR/batch.csv, DIR/batch.jsonl (one row per world), DIR/summary.json,
DIR/path_vs_shortest.png, and DIR/worlds/*.toml for generated worlds (each can be
re-run with `hipponav run --world`). Exit code 0 when every world ran (reached or
unachievable is a result), 1 when a run failed.")]
pub struct Args {
    /// World files to run.
    pub worlds: Vec<PathBuf>,
    /// Also generate N random worlds (vocab::World::generate: start top-left, goal
    /// bottom-right, re-drawn until solvable).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub generate: u32,
    /// Sizes of generated worlds: WxH, or WxH..WxH for sizes spread evenly over
    /// that range (world i of N gets the i-th step, squares stay square).
    #[arg(long, default_value = "8x8")]
    pub size: String,
    /// Obstacle density of generated worlds, percent.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(0..=60))]
    pub density: u32,
    /// Seed of the first generated world (world i uses seed + 1000·i).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Planners (comma-separated or repeated): `paper` (the paper's controller,
    /// docs/controller.md), `wavefront` (the spiking wavefront planner,
    /// docs/wavefront.md). Every world runs once per planner.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "paper")]
    pub planner: Vec<PlannerArg>,
    /// Worlds run at once (threads).
    #[arg(long, short = 'j', default_value_t = 2)]
    pub jobs: usize,
    /// Iteration cap per world (default 16·W·H + 64).
    #[arg(long)]
    pub max_iterations: Option<u64>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// No progress line on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// The name of a planner in rows and the plot legend.
pub fn planner_name(p: PlannerArg) -> &'static str {
    match p {
        PlannerArg::Paper => "paper",
        PlannerArg::Wavefront => "wavefront",
    }
}

/// One world's result.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Row {
    pub world: String,
    /// The world file (given or generated).
    pub file: String,
    pub planner: &'static str,
    pub width: u32,
    pub height: u32,
    /// `reached`, `unachievable` or `failed`.
    pub outcome: &'static str,
    pub iterations: u64,
    pub ticks: u64,
    /// Moves the robot made (forward and backtracking): the length of its walk.
    pub path_length: u64,
    /// Breadth-first shortest start → goal path on the true world; None: no path.
    pub shortest: Option<u64>,
    /// Cells the final memory knows (state ≠ 0).
    pub known_cells: u64,
    pub wall_s: f64,
    /// Why a run failed (empty otherwise).
    pub error: String,
}

/// Breadth-first distance from start to goal through free cells; None if unreachable.
pub fn shortest_path(w: &World) -> Option<u64> {
    let n = w.positions() as usize;
    let mut dist = vec![u64::MAX; n];
    let idx = |c: (u32, u32)| (c.1 * w.width + c.0) as usize;
    let mut q = std::collections::VecDeque::new();
    dist[idx(w.start)] = 0;
    q.push_back(w.start);
    while let Some(c) = q.pop_front() {
        if c == w.goal {
            return Some(dist[idx(c)]);
        }
        for d in vocab::Heading::ALL {
            if let Some(nb) = w.neighbour(c, d) {
                if !w.is_obstacle(nb) && dist[idx(nb)] == u64::MAX {
                    dist[idx(nb)] = dist[idx(c)] + 1;
                    q.push_back(nb);
                }
            }
        }
    }
    None
}

/// `WxH` or `WxH..WxH`.
pub fn parse_sizes(s: &str) -> anyhow::Result<((u32, u32), (u32, u32))> {
    let one = |t: &str| -> anyhow::Result<(u32, u32)> {
        let (w, h) = t
            .trim()
            .split_once(['x', 'X', '×'])
            .with_context(|| format!("--size: `{t}` is not WxH (e.g. 16x16)"))?;
        let p = |v: &str| {
            v.trim()
                .parse::<u32>()
                .ok()
                .filter(|n| (2..=vocab::world::MAX_SIDE).contains(n))
                .with_context(|| {
                    format!(
                        "--size: `{v}` in `{t}` is not a side 2..={}",
                        vocab::world::MAX_SIDE
                    )
                })
        };
        Ok((p(w)?, p(h)?))
    };
    match s.split_once("..") {
        Some((a, b)) => {
            let (a, b) = (one(a)?, one(b)?);
            anyhow::ensure!(
                a.0 <= b.0 && a.1 <= b.1,
                "--size: `{s}`: the first size must not be larger than the second"
            );
            Ok((a, b))
        }
        None => {
            let a = one(s)?;
            Ok((a, a))
        }
    }
}

/// The `i`-th of `n` generated worlds.
pub fn generated(
    i: u32,
    n: u32,
    sizes: ((u32, u32), (u32, u32)),
    density: u32,
    seed: u64,
) -> World {
    let ((w0, h0), (w1, h1)) = sizes;
    let lerp = |a: u32, b: u32| {
        if n <= 1 {
            a
        } else {
            a + ((b - a) as u64 * i as u64 / (n - 1) as u64) as u32
        }
    };
    // Seeds 1000 apart: the generator re-draws an unsolvable world with seed + 1,
    // which must not land on the next world's seed.
    World::generate(lerp(w0, w1), lerp(h0, h1), density, seed + 1000 * i as u64)
}

fn run_one(world: &World, file: &str, planner: PlannerArg, max_iterations: Option<u64>) -> Row {
    let opts = RunOptions {
        config: Config {
            max_iterations,
            planner: planner.into(),
            ..Config::default()
        },
        ..RunOptions::default()
    };
    let rec = Recorder {
        skip_il: true,
        ..Recorder::default()
    };
    let t = std::time::Instant::now();
    let r = run_world(world, &opts, rec);
    let wall_s = t.elapsed().as_secs_f64();
    let mut row = Row {
        world: world.name.clone(),
        file: file.to_string(),
        planner: planner_name(planner),
        width: world.width,
        height: world.height,
        outcome: "failed",
        iterations: 0,
        ticks: 0,
        path_length: 0,
        shortest: shortest_path(world),
        known_cells: 0,
        wall_s,
        error: String::new(),
    };
    match r {
        Ok(r) => {
            let s = &r.summary;
            row.outcome = if s.goal_reached {
                "reached"
            } else if s.unachievable {
                "unachievable"
            } else {
                "failed"
            };
            row.iterations = s.iterations;
            row.ticks = s.ticks;
            row.path_length = r.recorder.moves.len() as u64;
            row.known_cells = experiment::fleet::known(&r.final_map) as u64;
        }
        Err(e) => row.error = e.to_string(),
    }
    row
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

pub const CSV_HEADER: &str = "world,file,planner,width,height,outcome,iterations,ticks,path_length,shortest,known_cells,wall_s,error";

pub fn csv_row(r: &Row) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{:.3},{}",
        csv_field(&r.world),
        csv_field(&r.file),
        r.planner,
        r.width,
        r.height,
        r.outcome,
        r.iterations,
        r.ticks,
        r.path_length,
        r.shortest.map(|s| s.to_string()).unwrap_or_default(),
        r.known_cells,
        r.wall_s,
        csv_field(&r.error)
    )
}

/// Median and 90th percentile (nearest rank) of `v`.
pub fn median_p90(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let rank = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
    let med = if s.len() % 2 == 1 {
        s[s.len() / 2]
    } else {
        (s[s.len() / 2 - 1] + s[s.len() / 2]) / 2.0
    };
    (med, rank(0.9))
}

/// The summary per planner: counts and median / p90 of the reached worlds.
pub fn summary(rows: &[Row]) -> (String, serde_json::Value) {
    let mut planners: Vec<&str> = rows.iter().map(|r| r.planner).collect();
    planners.dedup();
    let mut table = String::from(
        "planner   worlds reached unachievable failed | iterations med p90 | ticks med p90 | path/shortest med p90 | wall s med p90\n",
    );
    let mut js = serde_json::Map::new();
    for p in planners {
        let of: Vec<&Row> = rows.iter().filter(|r| r.planner == p).collect();
        let n = |o: &str| of.iter().filter(|r| r.outcome == o).count();
        let reached: Vec<&&Row> = of.iter().filter(|r| r.outcome == "reached").collect();
        let col =
            |f: &dyn Fn(&Row) -> f64| median_p90(&reached.iter().map(|r| f(r)).collect::<Vec<_>>());
        let it = col(&|r| r.iterations as f64);
        let ti = col(&|r| r.ticks as f64);
        let ratio = col(&|r| r.path_length as f64 / r.shortest.unwrap_or(1).max(1) as f64);
        let wall = col(&|r| r.wall_s);
        table.push_str(&format!(
            "{p:<9} {:>6} {:>7} {:>12} {:>6} | {:>10.0} {:>5.0} | {:>9.0} {:>7.0} | {:>17.2} {:>5.2} | {:>8.2} {:>5.2}\n",
            of.len(),
            n("reached"),
            n("unachievable"),
            n("failed"),
            it.0,
            it.1,
            ti.0,
            ti.1,
            ratio.0,
            ratio.1,
            wall.0,
            wall.1
        ));
        js.insert(
            p.to_string(),
            serde_json::json!({
                "worlds": of.len(), "reached": n("reached"),
                "unachievable": n("unachievable"), "failed": n("failed"),
                "iterations_median": it.0, "iterations_p90": it.1,
                "ticks_median": ti.0, "ticks_p90": ti.1,
                "path_over_shortest_median": ratio.0, "path_over_shortest_p90": ratio.1,
                "wall_s_median": wall.0, "wall_s_p90": wall.1,
            }),
        );
    }
    (table, serde_json::Value::Object(js))
}

pub fn plot(rows: &[Row]) -> anyhow::Result<Vec<u8>> {
    let mut planners: Vec<&str> = rows.iter().map(|r| r.planner).collect();
    planners.dedup();
    let pts: Vec<(&str, Vec<(f64, f64)>)> = planners
        .iter()
        .map(|p| {
            (
                *p,
                rows.iter()
                    .filter(|r| r.planner == *p && r.outcome == "reached")
                    .filter_map(|r| Some((r.shortest? as f64, r.path_length as f64)))
                    .collect(),
            )
        })
        .collect();
    let series: Vec<viz::Series> = pts
        .iter()
        .map(|(name, points)| viz::Series { name, points })
        .collect();
    Ok(viz::scatter_png(
        &series,
        "path length vs shortest path (worlds reached)",
        "shortest path (moves, BFS on the world)",
        "robot path (moves)",
        true,
    )?)
}

pub fn main(a: Args) -> anyhow::Result<i32> {
    let sizes = parse_sizes(&a.size).map_err(runtime::exit::permanent)?;
    if a.worlds.is_empty() && a.generate == 0 {
        return Err(runtime::exit::permanent(anyhow::anyhow!(
            "nothing to run: give world files and/or --generate N"
        )));
    }
    let mut jobs: Vec<(World, String)> = Vec::new();
    for p in &a.worlds {
        let w = World::load(p).map_err(runtime::exit::permanent)?;
        jobs.push((w, p.display().to_string()));
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating {}", a.out.display()))
        .map_err(runtime::exit::permanent)?;
    if a.generate > 0 {
        let dir = a.out.join("worlds");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for i in 0..a.generate {
            let w = generated(i, a.generate, sizes, a.density, a.seed);
            let f = dir.join(format!("{}.toml", w.name));
            std::fs::write(&f, w.to_toml()).with_context(|| format!("writing {}", f.display()))?;
            jobs.push((w, f.display().to_string()));
        }
    }
    let mut planners: Vec<PlannerArg> = Vec::new();
    for p in &a.planner {
        if !planners.contains(p) {
            planners.push(*p);
        }
    }
    let rows = run_all(&jobs, &planners, a.jobs, a.max_iterations, !a.quiet);
    write_outputs(&a.out, &rows)?;
    let (table, _) = summary(&rows);
    print!("{table}");
    println!(
        "outputs in {}: batch.csv batch.jsonl summary.json path_vs_shortest.png",
        a.out.display()
    );
    let failed: Vec<&Row> = rows.iter().filter(|r| r.outcome == "failed").collect();
    for r in &failed {
        eprintln!("hipponav batch: {} failed: {}", r.file, r.error);
    }
    Ok(if failed.is_empty() { 0 } else { 1 })
}

/// Run every world with every planner, `jobs` at a time; rows planner by planner,
/// each in the order of `worlds`.
pub fn run_all(
    worlds: &[(World, String)],
    planners: &[PlannerArg],
    jobs: usize,
    max_iterations: Option<u64>,
    progress: bool,
) -> Vec<Row> {
    let next = Arc::new(AtomicUsize::new(0));
    let done = Arc::new(AtomicUsize::new(0));
    let n = worlds.len() * planners.len();
    let rows: Arc<Mutex<Vec<Option<Row>>>> = Arc::new(Mutex::new(vec![None; n]));
    let t0 = std::time::Instant::now();
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, n.max(1)) {
            let (next, done, rows) = (next.clone(), done.clone(), rows.clone());
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n {
                    break;
                }
                let (w, f) = &worlds[i % worlds.len()];
                let row = run_one(w, f, planners[i / worlds.len()], max_iterations);
                let k = done.fetch_add(1, Ordering::SeqCst) + 1;
                if progress {
                    eprintln!(
                        "[{k:>4}/{n}] {:>5.1}% {:>7.1} s  {} {}: {} in {} iterations, path {} (shortest {})",
                        100.0 * k as f64 / n as f64,
                        t0.elapsed().as_secs_f64(),
                        row.planner,
                        row.world,
                        row.outcome,
                        row.iterations,
                        row.path_length,
                        row.shortest.map(|s| s.to_string()).unwrap_or("-".into())
                    );
                }
                rows.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(row);
            });
        }
    });
    let v = std::mem::take(&mut *rows.lock().unwrap_or_else(|e| e.into_inner()));
    v.into_iter().flatten().collect()
}

pub fn write_outputs(out: &Path, rows: &[Row]) -> anyhow::Result<()> {
    let mut csv = String::from(CSV_HEADER);
    csv.push('\n');
    let mut jsonl = String::new();
    for r in rows {
        csv.push_str(&csv_row(r));
        csv.push('\n');
        jsonl.push_str(&serde_json::to_string(r)?);
        jsonl.push('\n');
    }
    let w = |name: &str, bytes: &[u8]| {
        let p = out.join(name);
        std::fs::write(&p, bytes).with_context(|| format!("writing {}", p.display()))
    };
    w("batch.csv", csv.as_bytes())?;
    w("batch.jsonl", jsonl.as_bytes())?;
    let (table, js) = summary(rows);
    w(
        "summary.json",
        serde_json::to_string_pretty(&serde_json::json!({ "planners": js, "table": table }))?
            .as_bytes(),
    )?;
    w("path_vs_shortest.png", &plot(rows)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_percentiles() {
        assert_eq!(parse_sizes("6x6..16x16").unwrap(), ((6, 6), (16, 16)));
        assert_eq!(parse_sizes("8x4").unwrap(), ((8, 4), (8, 4)));
        assert!(parse_sizes("16x16..6x6").is_err());
        assert!(parse_sizes("1x4").unwrap_err().to_string().contains("`1`"));
        assert!(parse_sizes("abc").is_err());
        assert_eq!(median_p90(&[3.0, 1.0, 2.0]), (2.0, 3.0));
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(median_p90(&v), (5.5, 9.0));
        let g = generated(2, 3, ((6, 6), (16, 16)), 20, 5);
        assert_eq!((g.width, g.height), (16, 16));
        assert_eq!(generated(0, 3, ((6, 6), (16, 16)), 20, 5).width, 6);
    }

    #[test]
    fn shortest_path_is_bfs() {
        let w = World::parse("grid = \"\"\"\nS#.\n.#.\n..G\n\"\"\"", "w", "w").unwrap();
        assert_eq!(shortest_path(&w), Some(4));
        let w = World::parse("grid = \"\"\"\nS#.\n##.\n..G\n\"\"\"", "w", "w").unwrap();
        assert_eq!(shortest_path(&w), None);
    }
}
