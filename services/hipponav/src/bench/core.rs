//! `hipponav bench core`: spiking-core speed (memory + PPC) under a navigation-like
//! schedule with the host in the loop, optionally side by side with Brian2.
//!
//! The host runs the core one operation (≤ 30 ticks) at a time and decides from
//! the decoded output: reinforced learns of the sensed neighbours, a 15-tick sense
//! wait, a recall window of 4 × 30 ticks (searching spike + one recall per
//! neighbour, decoded each window), then a move to a neighbour the memory says is
//! free (step / crossroad / dead-end learns as the controller does).
use anyhow::Context;
use brain::{Brain, BrainConfig, Decoder, Population};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Grid side N (N×N); `N:compact` or `N:gate` picks the decoder (default:
    /// gate-level up to 64, compact above). Repeatable.
    #[arg(long = "grid", value_name = "N[:compact|:gate]")]
    grids: Vec<String>,
    /// Simulated ticks (ms) per run.
    #[arg(long, default_value_t = 20_000)]
    ticks: u64,
    /// Minimum runs per grid; short runs are repeated until 1 s of wall time has
    /// been measured (at most 50 runs). The best and the median are reported.
    #[arg(long, default_value_t = 3)]
    repeats: u32,
    /// Also run the Brian2 baseline (cpp_standalone, 1 thread) on the gate-level grids.
    #[arg(long)]
    brian2: bool,
    /// The Brian2 peer script (default: bench/brian2/memory_bench.py of this repo).
    #[arg(long, env = "HIPPONAV_BRIAN2_SCRIPT")]
    brian2_script: Option<PathBuf>,
    /// Python interpreter for Brian2.
    #[arg(long, default_value = "python3")]
    python: String,
    /// Append one JSON object per grid to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// RNG seed of the schedule (obstacles, choices).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Clone, Debug, serde::Serialize)]
struct Row {
    grid: u32,
    decoder: String,
    neurons_lif: u64,
    neurons_total: u64,
    synapses: u64,
    ticks: u64,
    build_s: f64,
    wall_best_s: f64,
    wall_median_s: f64,
    ticks_per_s: f64,
    x_real_time: f64,
    lif_spikes: u64,
    recall_ok: u32,
    recall_total: u32,
    host_ops: u64,
    brian2: Option<serde_json::Value>,
    brian2_ticks_per_s: Option<f64>,
    speedup_vs_brian2: Option<f64>,
}

/// splitmix64: a tiny deterministic RNG for the schedule.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

const START: u32 = 1;
const GOAL: u32 = 2;
const STEP: u32 = 3;
const CROSS: u32 = 4;
const FREE: u32 = 5;
const OBST: u32 = 6;
const DEAD: u32 = 7;

struct Host {
    b: Brain,
    rng: Rng,
    ops: u64,
    recall_ok: u32,
    recall_total: u32,
    truth: std::collections::HashMap<u32, u32>,
}

impl Host {
    /// Run up to `until` (inclusive) and return (tick, OL neuron) spikes.
    fn run(&mut self, until: u64) -> Vec<(u64, u32)> {
        let mut v = Vec::new();
        self.b.run_until(until, &mut |s| {
            if s.pop == Population::Ol {
                v.push((s.tick, s.neuron))
            }
        });
        self.ops += 1;
        v
    }
    fn inject(&mut self, v: &[(u64, u32)]) -> anyhow::Result<()> {
        for &(t, n) in v {
            self.b.inject(t, n)?;
        }
        Ok(())
    }
    /// Content decoded from OL spikes at recall tick + 7 (None if nothing / ambiguous).
    fn decode(&self, ol: &[(u64, u32)], recall_t: u64) -> Option<u32> {
        let bits = self.b.layout().cue_bits;
        let c: Vec<u32> = ol
            .iter()
            .filter(|s| s.0 == recall_t + 7 && s.1 >= bits)
            .map(|s| s.1 - bits)
            .collect();
        (c.len() == 1).then(|| c[0])
    }
    /// Reinforced learn, two host round trips (learn + wait, recall + wait).
    fn learn(&mut self, t: u64, p: u32, k: u32) -> anyhow::Result<u64> {
        let l = *self.b.layout();
        self.inject(&l.learn(t, p, k as u8))?;
        self.run(t + 32);
        let r = t + 3 + vocab::layout::OP_TICKS;
        self.inject(&l.recall(r, p))?;
        let ol = self.run(r + vocab::layout::OP_TICKS - 1);
        self.truth.insert(p, k);
        self.recall_total += 1;
        if self.decode(&ol, r) == Some(k) {
            self.recall_ok += 1;
        }
        Ok(r + vocab::layout::OP_TICKS)
    }
}

fn schedule(h: &mut Host, end: u64) -> anyhow::Result<()> {
    let l = *h.b.layout();
    let (w, hh) = (l.width as i64, l.height as i64);
    let pos = |x: i64, y: i64| (y * w + x + 1) as u32;
    let mut t = 10;
    let start = ((w - 1).min(2), 0i64);
    let goal = (w - 1, hh - 1);
    t = h.learn(t, pos(start.0, start.1), START)?;
    t = h.learn(t, pos(goal.0, goal.1), GOAL)?;
    let (mut c, mut d) = (start, 2usize);
    let dirs = [(0i64, -1i64), (-1, 0), (0, 1), (1, 0)]; // up, left, down, right
    while t + 4 * 63 + 15 + 123 + 2 * 63 < end {
        let mut nbr: Vec<(usize, (i64, i64))> = Vec::new();
        for (i, (dx, dy)) in dirs.iter().enumerate() {
            let (x, y) = (c.0 + dx, c.1 + dy);
            if x >= 0 && x < w && y >= 0 && y < hh && (i + 2) % 4 != d {
                nbr.push((i, (x, y)));
            }
        }
        // 1. sense: learn what the sensors report
        for &(_, q) in &nbr {
            if q == goal {
                continue;
            }
            let k = if h.rng.unit() < 0.25 { OBST } else { FREE };
            t = h.learn(t, pos(q.0, q.1), k)?;
        }
        // sensing wait
        h.run(t + 14);
        t += 15;
        // 2. recall window: searching spike, 4 slots of 30 ticks, decoded per slot
        h.b.inject(t, l.search())?;
        let mut seen = [None; 4];
        for (s, seen_s) in seen.iter_mut().enumerate() {
            let r = t + 3 + 30 * s as u64;
            if let Some(&(_, q)) = nbr.iter().find(|n| n.0 == s) {
                h.inject(&l.recall(r, pos(q.0, q.1)))?;
            }
            let ol = h.run(r + 29);
            if let Some(&(_, q)) = nbr.iter().find(|n| n.0 == s) {
                *seen_s = h.decode(&ol, r);
                if let Some(&k) = h.truth.get(&pos(q.0, q.1)) {
                    h.recall_total += 1;
                    if *seen_s == Some(k) {
                        h.recall_ok += 1;
                    }
                }
            }
        }
        t += 3 + 120;
        // 3. pick from what the memory said, and move
        let free: Vec<(usize, (i64, i64))> = nbr
            .iter()
            .copied()
            .filter(|(s, _)| matches!(seen[*s], Some(FREE) | Some(STEP) | Some(GOAL)))
            .collect();
        if !free.is_empty() {
            let (i, q) = free[(h.rng.next() % free.len() as u64) as usize];
            t = h.learn(t, pos(q.0, q.1), STEP)?;
            if free.len() > 1 {
                t = h.learn(t, pos(c.0, c.1), CROSS)?;
            }
            c = q;
            d = i;
        } else {
            t = h.learn(t, pos(c.0, c.1), DEAD)?;
            d = (d + 2) % 4;
        }
    }
    // idle to the end of the run
    if h.b.now() < end {
        h.run(end - 1);
    }
    Ok(())
}

fn parse_grid(s: &str) -> anyhow::Result<(u32, Decoder)> {
    let (n, d) = match s.split_once(':') {
        Some((n, d)) => (n, Some(d)),
        None => (s, None),
    };
    let n: u32 = n
        .trim()
        .parse()
        .with_context(|| format!("--grid {s:?}: expected N or N:compact / N:gate"))?;
    let d = match d {
        None => {
            if n > 64 {
                Decoder::Compact
            } else {
                Decoder::GateLevel
            }
        }
        Some("compact") => Decoder::Compact,
        Some("gate") | Some("gate-level") => Decoder::GateLevel,
        Some(x) => anyhow::bail!("--grid {s:?}: unknown decoder {x:?} (compact or gate)"),
    };
    Ok((n, d))
}

fn run_one(n: u32, dec: Decoder, a: &Args) -> anyhow::Result<Row> {
    let mut walls = Vec::new();
    let mut row = None;
    let mut total = 0.0;
    while walls.len() < a.repeats.max(1) as usize || (total < 1.0 && walls.len() < 50) {
        let t0 = Instant::now();
        let b = Brain::new(&BrainConfig {
            width: n,
            height: n,
            decoder: dec,
        })?;
        let build = t0.elapsed().as_secs_f64();
        let mut h = Host {
            b,
            rng: Rng(a.seed),
            ops: 0,
            recall_ok: 0,
            recall_total: 0,
            truth: Default::default(),
        };
        let t1 = Instant::now();
        schedule(&mut h, a.ticks)?;
        let wall = t1.elapsed().as_secs_f64();
        walls.push(wall);
        total += wall;
        let (tot, syn, lif) = h.b.network().counts();
        row = Some(Row {
            grid: n,
            decoder: format!("{dec:?}"),
            neurons_lif: lif,
            neurons_total: tot,
            synapses: syn,
            ticks: h.b.now(),
            build_s: build,
            wall_best_s: 0.0,
            wall_median_s: 0.0,
            ticks_per_s: 0.0,
            x_real_time: 0.0,
            lif_spikes: h.b.network().lif_spikes(),
            recall_ok: h.recall_ok,
            recall_total: h.recall_total,
            host_ops: h.ops,
            brian2: None,
            brian2_ticks_per_s: None,
            speedup_vs_brian2: None,
        });
    }
    let mut r = row.context("no run")?;
    walls.sort_by(f64::total_cmp);
    r.wall_best_s = walls[0];
    r.wall_median_s = walls[walls.len() / 2];
    r.ticks_per_s = r.ticks as f64 / r.wall_best_s;
    r.x_real_time = r.ticks_per_s / 1000.0;
    Ok(r)
}

fn brian2_script(a: &Args) -> PathBuf {
    if let Some(p) = &a.brian2_script {
        return p.clone();
    }
    // The repo is two levels above this crate's manifest; a binary copied
    // elsewhere finds the script relative to the working directory instead.
    let in_repo =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/brian2/memory_bench.py");
    if in_repo.exists() {
        in_repo
    } else {
        PathBuf::from("bench/brian2/memory_bench.py")
    }
}

fn brian2(a: &Args, n: u32) -> Result<serde_json::Value, String> {
    let ok = std::process::Command::new(&a.python)
        .args(["-c", "import brian2"])
        .output()
        .map_err(|e| format!("cannot run {}: {e}", a.python))?;
    if !ok.status.success() {
        return Err("not installed".into());
    }
    let script = brian2_script(a);
    if !script.exists() {
        return Err(format!("{} not found", script.display()));
    }
    let tmp = std::env::temp_dir().join(format!("hipponav_b2_{}_{n}.json", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    tracing::info!("running Brian2 baseline for {n}x{n} ({})", script.display());
    let out = std::process::Command::new(&a.python)
        .arg(&script)
        .args([
            "--grid",
            &n.to_string(),
            "--ms",
            &a.ticks.to_string(),
            "--repeats",
            &a.repeats.max(1).to_string(),
        ])
        .arg("--json")
        .arg(&tmp)
        .output()
        .map_err(|e| format!("cannot run {}: {e}", script.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!("failed: {}", err.lines().last().unwrap_or("")));
    }
    let text = std::fs::read_to_string(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    let _ = std::fs::remove_file(&tmp);
    let line = text.lines().last().ok_or("empty JSON")?;
    serde_json::from_str(line).map_err(|e| format!("bad JSON from Brian2: {e}"))
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let grids: Vec<String> = if args.grids.is_empty() {
        vec!["6".into(), "32".into(), "64".into(), "256:compact".into()]
    } else {
        args.grids.clone()
    };
    let mut rows = Vec::new();
    let mut b2notes: Vec<String> = Vec::new();
    for g in &grids {
        let (n, dec) = parse_grid(g)?;
        eprintln!(
            "bench core: {n}x{n} {dec:?}, {} ticks x {} runs ...",
            args.ticks, args.repeats
        );
        let mut r = run_one(n, dec, &args)?;
        if args.brian2 {
            if dec == Decoder::GateLevel {
                match brian2(&args, n) {
                    Ok(v) => {
                        let tps = v.get("ticks_per_s_best").and_then(|x| x.as_f64());
                        r.brian2_ticks_per_s = tps;
                        r.speedup_vs_brian2 = tps.map(|b| r.ticks_per_s / b);
                        r.brian2 = Some(v);
                    }
                    Err(e) => {
                        b2notes.push(format!("{n}x{n}: Brian2 {e}"));
                        r.brian2 = Some(serde_json::json!({ "error": e }));
                    }
                }
            } else {
                r.brian2 = Some(serde_json::json!({ "error": "baseline is gate-level only" }));
            }
        }
        if let Some(p) = &args.json {
            use std::io::Write;
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .with_context(|| format!("opening {}", p.display()))?;
            writeln!(f, "{}", serde_json::to_string(&r)?)?;
        }
        rows.push(r);
    }
    println!(
        "{:>7} {:>8} {:>8} {:>9} {:>7} {:>6} {:>8} {:>10} {:>8} {:>11} {:>8} {:>14} {:>8}",
        "grid",
        "decoder",
        "neurons",
        "synapses",
        "build s",
        "ticks",
        "wall s",
        "ticks/s",
        "x real",
        "LIF spikes",
        "recalls",
        "Brian2 tick/s",
        "ratio"
    );
    for r in &rows {
        let (b2, ratio) = match (&r.brian2, r.brian2_ticks_per_s) {
            (_, Some(b)) => (format!("{b:.0}"), format!("{:.1}x", r.ticks_per_s / b)),
            (Some(v), None) => (
                v.get("error")
                    .and_then(|e| e.as_str())
                    .map(|e| if e.contains("gate-level") { "n/a" } else { e })
                    .unwrap_or("?")
                    .chars()
                    .take(14)
                    .collect(),
                "-".into(),
            ),
            (None, None) => ("-".into(), "-".into()),
        };
        println!(
            "{:>7} {:>8} {:>8} {:>9} {:>7.2} {:>6} {:>8.4} {:>10.0} {:>8.1} {:>11} {:>8} {:>14} {:>8}",
            format!("{}x{}", r.grid, r.grid),
            if r.decoder == "Compact" { "compact" } else { "gate" },
            r.neurons_lif,
            r.synapses,
            r.build_s,
            r.ticks,
            r.wall_best_s,
            r.ticks_per_s,
            r.x_real_time,
            r.lif_spikes,
            format!("{}/{}", r.recall_ok, r.recall_total),
            b2,
            ratio
        );
    }
    println!("(wall = best of {}+ runs, host in the loop; neurons = LIF neurons; recalls = decoded correctly / made)", args.repeats);
    if args.brian2 {
        println!(
            "(Brian2 = bench/brian2/memory_bench.py, cpp_standalone 1 thread, open loop, best run)"
        );
    }
    for n in b2notes {
        println!("note: {n}");
    }
    Ok(())
}
