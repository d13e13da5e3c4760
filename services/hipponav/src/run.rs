//! `hipponav run`: one navigation experiment in a single process (brain + controller +
//! simulated robot), then the memory sweep; writes the reference-format result files,
//! summary.json, spikes.csv and PNG figures.
use anyhow::Context;
use clap::ValueEnum;
use nav::controller::{IterationReport, Quirks, Sensing, Timing};
use nav::output::{render_grid, write_run, RunOutputs};
use nav::record::Recorder;
use experiment::{run_world, ClockMode, Decoder, RunOptions, RunResult};
use nav::{Config, World};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Mode {
    /// The controller grants time; as fast as possible, deterministic.
    Lockstep,
    /// 1 tick per ms, paced by absolute deadlines.
    Realtime,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SensingArg {
    /// Simulator sensing (docs/controller.md#navigation-controller): up, left, down, right skipping behind.
    World,
    /// Physical-robot host rules: right/front/left replies, known obstacles.
    Scan,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum DecoderArg {
    /// Gate-level DG decoder (paper-compatible).
    Gate,
    /// Compact threshold decoder (large grids).
    Compact,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum QuirksArg {
    /// Behave like the original host (default).
    Paper,
    /// Initial m = none; d±1 wrapped modulo 4 in scan sensing.
    Corrected,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum TimingArg {
    /// Scans and moves take no time (default for --sensing world).
    Sim,
    /// Physical-robot waits: 3.8 s per scan, 3.2 s per move (default for --sensing scan).
    Physical,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// World file (TOML, see launch/worlds/).
    #[arg(long)]
    pub world: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: Mode,
    #[arg(long, value_enum, default_value = "world")]
    pub sensing: SensingArg,
    #[arg(long, value_enum, default_value = "gate")]
    pub decoder: DecoderArg,
    #[arg(long, value_enum, default_value = "paper")]
    pub quirks: QuirksArg,
    /// Host waits for scans and moves (default depends on --sensing).
    #[arg(long, value_enum)]
    pub timing: Option<TimingArg>,
    /// Iteration cap (default 16·W·H + 64); reaching it ends the run "unachievable".
    #[arg(long)]
    pub max_iterations: Option<u64>,
    /// Do not print one line per iteration.
    #[arg(long)]
    pub quiet: bool,
    /// Do not write spikes.csv / spike lists / PNGs (large grids).
    #[arg(long)]
    pub no_spikes: bool,
}

pub fn options(a: &Args) -> RunOptions {
    let sensing = match a.sensing {
        SensingArg::World => Sensing::World,
        SensingArg::Scan => Sensing::Scan,
    };
    let timing = match a.timing {
        Some(TimingArg::Sim) => Timing::simulator(),
        Some(TimingArg::Physical) => Timing::physical(),
        None if matches!(sensing, Sensing::Scan) => Timing::physical(),
        None => Timing::simulator(),
    };
    RunOptions {
        config: Config {
            sensing,
            quirks: match a.quirks {
                QuirksArg::Paper => Quirks::Paper,
                QuirksArg::Corrected => Quirks::Corrected,
            },
            timing,
            max_iterations: a.max_iterations,
            ..Config::default()
        },
        decoder: match a.decoder {
            DecoderArg::Gate => Decoder::GateLevel,
            DecoderArg::Compact => Decoder::Compact,
        },
        clock: match a.mode {
            Mode::Lockstep => ClockMode::Lockstep,
            Mode::Realtime => ClockMode::Realtime,
        },
        sweep: true,
    }
}

pub fn progress_line(w: &World, r: &IterationReport) -> String {
    let c = w.cell(r.cell);
    format!(
        "iter {:>4}  tick {:>7}  cell {:>5} ({},{}) facing {:<5}{}  free {:?} obstacles {:?}  → {}  ppc {}",
        r.iteration,
        r.tick_start,
        r.cell,
        c.0,
        c.1,
        r.heading.name(),
        if r.backtracking { " [backtracking]" } else { "" },
        r.free,
        r.obstacles,
        r.decision.label(),
        r.ppc_command.map(|h| h.name()).unwrap_or("-"),
    )
}

/// Write every output of a run into `out`; returns the file names.
pub fn write_outputs(
    world: &World,
    r: &RunResult,
    out: &Path,
    opts: &RunOptions,
    spikes: bool,
) -> anyhow::Result<Vec<String>> {
    let b = vocab::layout::cue_bits(world.positions());
    let empty = [];
    let mut files = write_run(
        out,
        &RunOutputs {
            width: world.width,
            height: world.height,
            cue_bits: b,
            initial_map: &world.initial_map(),
            final_map: &r.final_map,
            weights: &r.weights,
            spikes: if spikes { &r.recorder.spikes } else { &empty },
            summary: &r.summary,
            extra: serde_json::json!({
                "world": world.name,
                "width": world.width,
                "height": world.height,
                "sensing": format!("{:?}", opts.config.sensing),
                "quirks": format!("{:?}", opts.config.quirks),
                "decoder": format!("{:?}", opts.decoder),
                "clock": format!("{:?}", opts.clock),
                "sweep_s": r.sweep_s,
                "spike_counts": {
                    "il": r.recorder.spikes.iter().filter(|s| s.pop == nav::Population::Il).count(),
                    "ol": r.recorder.spikes.iter().filter(|s| s.pop == nav::Population::Ol).count(),
                    "ppc": r.recorder.spikes.iter().filter(|s| s.pop == nav::Population::PpcOut).count(),
                },
            }),
        },
    )?;
    files.extend(write_pngs(world, r, out, spikes)?);
    Ok(files)
}

pub fn main(a: Args) -> anyhow::Result<()> {
    let world = World::load(&a.world)?;
    let opts = options(&a);
    let mut rec = Recorder {
        skip_il: world.positions() > 4096,
        ..Recorder::default()
    };
    if !a.quiet {
        let w = world.clone();
        rec.progress = Some(Box::new(move |r| println!("{}", progress_line(&w, r))));
    }
    println!(
        "world {} ({}×{}), start {} goal {}, heading {}, {:?} sensing, {:?} clock",
        world.name,
        world.width,
        world.height,
        world.pos(world.start),
        world.pos(world.goal),
        world.heading,
        opts.config.sensing,
        opts.clock
    );
    let r =
        run_world(&world, &opts, rec).with_context(|| format!("running {}", a.world.display()))?;
    let s = &r.summary;
    println!("\nfinal map (memory sweep):");
    print!(
        "{}",
        render_grid(&r.final_map, world.width, world.height, &s.path)
    );
    println!(
        "\n{}: {} iterations, {} ticks ({:.1} s biological), wall {:.3} s (+ sweep {:.3} s); path {:?}",
        if s.goal_reached {
            "goal reached".to_string()
        } else {
            format!("unachievable ({:?})", s.reason)
        },
        s.iterations,
        s.ticks,
        s.ticks as f64 / 1000.0,
        s.wall_s,
        r.sweep_s,
        s.path
    );
    if s.counts.ppc_fallbacks > 0 {
        println!(
            "warning: {} moves derived from geometry (no PPC output)",
            s.counts.ppc_fallbacks
        );
    }
    let files = write_outputs(&world, &r, &a.out, &opts, !a.no_spikes)?;
    println!("wrote {}: {}", a.out.display(), files.join(", "));
    Ok(())
}

/// PNG figures: the final map with the path (final_map.png), the whole run's OL/PPC
/// raster (spike_raster.png) and the first iteration's neighbour-recall window
/// (spike_raster_iter1.png, like the paper's "Iter. 1 - Check map" figure).
pub fn write_pngs(
    w: &World,
    r: &RunResult,
    out: &Path,
    spikes: bool,
) -> anyhow::Result<Vec<String>> {
    let mut files = Vec::new();
    let s = &r.summary;
    let title = format!("{} - final map (iter. {})", w.name, s.iterations);
    // the robot's trajectory (path plus backtracking moves)
    let mut traj = vec![w.pos(w.start)];
    traj.extend(r.recorder.moves.iter().map(|m| m.1));
    let png = viz::map_png(
        &r.final_map,
        w.width,
        w.height,
        &traj,
        w.pos(w.start),
        w.pos(w.goal),
        &title,
    )?;
    let p = out.join("final_map.png");
    std::fs::write(&p, png).with_context(|| p.display().to_string())?;
    files.push("final_map.png".to_string());
    if !spikes {
        return Ok(files);
    }
    let b = vocab::layout::cue_bits(w.positions());
    let mut rows = Vec::new();
    for i in 0..b {
        rows.push(viz::RasterRow {
            label: format!("MemCue{i}"),
            colour: [20, 20, 230],
        });
    }
    for k in 0..8 {
        rows.push(viz::RasterRow {
            label: format!("MemCont{k}"),
            colour: [230, 20, 20],
        });
    }
    for k in 0..4 {
        rows.push(viz::RasterRow {
            label: format!("PPC{k}"),
            colour: [20, 150, 20],
        });
    }
    let pts: Vec<(u64, u32)> = r
        .recorder
        .spikes
        .iter()
        .filter_map(|sp| match sp.pop {
            nav::Population::Ol => Some((sp.tick, sp.neuron)),
            nav::Population::PpcOut => Some((sp.tick, b + 8 + sp.neuron)),
            _ => None,
        })
        .collect();
    let end = s.ticks.max(1);
    let png = viz::raster_png(&rows, &pts, 0, end, &format!("{} - output spikes", w.name))?;
    std::fs::write(out.join("spike_raster.png"), png)?;
    files.push("spike_raster.png".to_string());
    if let Some(it) = r.recorder.reports.first() {
        let t0 = it.window_start;
        let win_end = t0 + 120;
        let png = viz::raster_png(&rows, &pts, t0, win_end, "Iter. 1 - check map")?;
        std::fs::write(out.join("spike_raster_iter1.png"), png)?;
        files.push("spike_raster_iter1.png".to_string());
    }
    Ok(files)
}
