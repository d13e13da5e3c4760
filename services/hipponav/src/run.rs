//! `hipponav run`: one navigation experiment in a single process (brain + controller +
//! simulated robot), then the memory sweep; writes the reference-format result files,
//! summary.json, spikes.csv and PNG figures.
use anyhow::Context;
use experiment::{run_world, ClockMode, Decoder, RunOptions, RunResult};
use nav::controller::{IterationReport, Sensing, Timing};
use nav::output::render_grid;
use nav::record::Recorder;
use nav::{Config, World};
use runtime::cli::{Clock, PlannerArg, QuirksArg, SensingArg, TimingArg};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
#[command(after_help = "Examples:
  hipponav run --world launch/worlds/test6x6simple.toml --out /tmp/run6
  hipponav run --world launch/worlds/test4x4simple.toml --out /tmp/rt4 --clock realtime
  hipponav run --world launch/worlds/deadends8x8.toml --out /tmp/w1 --planner wavefront
  hipponav run --world launch/worlds/deadends8x8.toml --out /tmp/w2 --planner wavefront \
      --memory /tmp/w1/final_w.txt

The last line states the outcome. Exit codes: 0 goal reached, 2 goal
unachievable, 1 failed, 78 bad input (world, --out), 64 usage error.")]
pub struct Args {
    /// World file (TOML, see launch/worlds/).
    #[arg(long)]
    pub world: PathBuf,
    /// Output directory (created if missing; checked before the run starts).
    #[arg(long)]
    pub out: PathBuf,
    /// How simulated time advances (the same names as the services' --clock).
    #[arg(long, value_enum, default_value = "lockstep", alias = "mode")]
    pub clock: Clock,
    /// Sensing rules of the controller.
    #[arg(long, value_enum, default_value = "world")]
    pub sensing: SensingArg,
    /// DG decoder of the memory network.
    #[arg(long, value_enum, default_value = "gate")]
    pub decoder: Decoder,
    /// Behave like the original host program, or corrected.
    #[arg(long, value_enum, default_value = "paper")]
    pub quirks: QuirksArg,
    /// Host waits for scans and moves (default depends on --sensing).
    #[arg(long, value_enum)]
    pub timing: Option<TimingArg>,
    /// Which planner decides the moves: the paper's controller, or the spiking
    /// wavefront planner over the memory (docs/wavefront.md).
    #[arg(long, value_enum, default_value = "paper")]
    pub planner: PlannerArg,
    /// Load a learned memory into the core before the run: a final_w.txt of an
    /// earlier run, a map-store database (its latest weight snapshot) or an MCAP
    /// recording (its attached final_w.txt). It must be of the same grid size.
    #[arg(long, value_name = "FILE")]
    pub memory: Option<PathBuf>,
    /// Iteration cap (default 16·W·H + 64); reaching it ends the run "unachievable".
    #[arg(long)]
    pub max_iterations: Option<u64>,
    /// Print the result only (no line per iteration, no map).
    #[arg(short, long)]
    pub quiet: bool,
    /// Do not write spikes.csv / spike lists / PNGs (large grids).
    #[arg(long)]
    pub no_spikes: bool,
    /// Record every message of the run (the topics of the multi-process run) into
    /// this MCAP file (docs/recording.md); lockstep only.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Real-time clock: the run's thread (engine, controller and the pacing of
    /// the 1 ms ticks) asks for this scheduling policy (`fifo:N`, `rr:N`,
    /// `other`), as spiking-core's tick thread does; a policy this user may not
    /// give is a warning and the normal policy. `none`: leave it alone. The
    /// memory sweep after the run goes back to the normal policy.
    #[arg(long, default_value = "fifo:50", value_parser = runtime::placement::RtSched::parse)]
    pub rt_sched: runtime::placement::RtSched,
}

pub fn options(a: &Args) -> RunOptions {
    let sensing = Sensing::from(a.sensing);
    let timing = match a.timing {
        Some(t) => t.into(),
        None if matches!(sensing, Sensing::Scan) => Timing::physical(),
        None => Timing::simulator(),
    };
    RunOptions {
        config: Config {
            sensing,
            quirks: a.quirks.into(),
            timing,
            max_iterations: a.max_iterations,
            planner: a.planner.into(),
            ..Config::default()
        },
        decoder: a.decoder,
        clock: match a.clock {
            Clock::Lockstep => ClockMode::Lockstep,
            Clock::Realtime => ClockMode::Realtime,
        },
        sweep: true,
        memory: None,
    }
}

/// `--memory FILE`: CA3 weights from a final_w.txt, a map-store database or an MCAP
/// recording (its attached final_w.txt), checked against the world's grid size.
pub fn load_memory(f: &Path, world: &World) -> anyhow::Result<Vec<(u32, u32, f64)>> {
    let mut head = [0u8; 16];
    let read = std::fs::File::open(f)
        .and_then(|mut h| std::io::Read::read_exact(&mut h, &mut head))
        .is_ok();
    let is_db = read && &head == b"SQLite format 3\0";
    if read && head.starts_with(b"\x89MCAP") {
        let rec = record::Recording::open(f)?;
        let data = rec.attachments.get("final_w.txt").ok_or_else(|| {
            anyhow::anyhow!(
                "{}: the recording has no final_w.txt attached (it was not finished, or the run wrote no outputs)",
                f.display()
            )
        })?;
        let name = format!("{} (attachment final_w.txt)", f.display());
        let text = String::from_utf8_lossy(data);
        let w = nav::output::parse_weights(&text, &name)?;
        experiment::wave::check_memory(&name, &w, world.width, world.height)
            .map_err(|e| anyhow::anyhow!(e))?;
        return Ok(w);
    }
    if !is_db {
        return experiment::wave::load_memory(f, world.width, world.height)
            .map_err(|e| anyhow::anyhow!(e));
    }
    let store = store::Store::open_read_only(f)?
        .ok_or_else(|| anyhow::anyhow!("{}: no map-store database there", f.display()))?;
    let s = store.latest_snapshot()?.ok_or_else(|| {
        anyhow::anyhow!(
            "{}: the map-store database holds no complete weight snapshot",
            f.display()
        )
    })?;
    let w = s.triples();
    experiment::wave::check_memory(
        &format!("{} (snapshot {})", f.display(), s.snapshot),
        &w,
        world.width,
        world.height,
    )
    .map_err(|e| anyhow::anyhow!(e))?;
    Ok(w)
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

/// The in-process real-time clock's figures in one line (as the launcher's).
fn realtime_line(l: &clock::Lateness, s: &nav::Summary) -> String {
    let drift_ms = s.wall_s * 1000.0 - s.ticks as f64;
    format!(
        "real-time clock: {} ticks, lateness p50 {} µs, p99 {} µs (target < 100), max {} µs, \
         {} ≥ 1 ms late; wall {:+.1} ms from the ticks ({:+.3} %)",
        l.count(),
        l.quantile(0.5),
        l.quantile(0.99),
        l.max(),
        l.at_least(1000),
        drift_ms,
        if s.ticks > 0 {
            100.0 * drift_ms / s.ticks as f64
        } else {
            0.0
        }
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
    let mut traj = vec![world.pos(world.start)];
    traj.extend(r.recorder.moves.iter().map(|m| m.1));
    Ok(experiment::outputs::write(
        out,
        &experiment::outputs::RunRecord {
            world,
            final_map: &r.final_map,
            weights: &r.weights,
            spikes: spikes.then_some(&r.recorder.spikes[..]),
            summary: &r.summary,
            trajectory: &traj,
            iter1_window: r.recorder.reports.first().map(|it| it.window_start),
            extra: serde_json::json!({
                "world": world.name,
                "width": world.width,
                "height": world.height,
                "sensing": format!("{:?}", opts.config.sensing),
                "quirks": format!("{:?}", opts.config.quirks),
                "decoder": format!("{:?}", opts.decoder),
                "clock": format!("{:?}", opts.clock),
                "sweep_s": r.sweep_s,
                "spike_counts": experiment::outputs::spike_counts(&r.recorder.spikes),
            }),
        },
    )?)
}

pub fn main(a: Args) -> anyhow::Result<i32> {
    crate::console::set_level(a.quiet, 0);
    // Pre-flight: the inputs and the output directory, before any simulation.
    let world = World::load(&a.world).map_err(runtime::exit::permanent)?;
    crate::launch::check_out_dir(&a.out)
        .map_err(|e| runtime::exit::permanent(anyhow::anyhow!(e)))?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating output directory {}", a.out.display()))
        .map_err(runtime::exit::permanent)?;
    let mut held = runtime::claims::Held::default();
    runtime::claims::lock_out(
        &a.out,
        &mut held,
        &format!(
            "hipponav run --world {} --out {}",
            a.world.display(),
            a.out.display()
        ),
    )
    .map_err(runtime::exit::permanent)?;
    let mut opts = options(&a);
    if let Some(f) = &a.memory {
        opts.memory = Some(load_memory(f, &world).map_err(runtime::exit::permanent)?);
    }
    let mut rec = Recorder {
        skip_il: world.positions() > 4096,
        ..Recorder::default()
    };
    if !a.quiet {
        let w = world.clone();
        rec.progress = Some(Box::new(move |r| say!("{}", progress_line(&w, r))));
    }
    say!(
        "hipponav run {}: {}×{}, start {} goal {}, heading {}, {} sensing, {} clock, {} planner{}, out {}",
        world.name,
        world.width,
        world.height,
        world.pos(world.start),
        world.pos(world.goal),
        world.heading,
        match opts.config.sensing {
            Sensing::World => "world",
            Sensing::Scan => "scan",
        },
        match opts.clock {
            ClockMode::Lockstep => "lockstep",
            ClockMode::Realtime => "realtime",
        },
        match opts.config.planner {
            nav::Planner::Paper => "paper",
            nav::Planner::Wavefront => "wavefront",
        },
        match &a.memory {
            Some(f) => format!(", memory {}", f.display()),
            None => String::new(),
        },
        a.out.display()
    );
    let realtime = matches!(opts.clock, ClockMode::Realtime);
    // Real time: only the run at the policy asked for, not the CPU-bound sweep.
    let policy = realtime.then(|| a.rt_sched.apply_here());
    let sweep_after = realtime && std::mem::replace(&mut opts.sweep, false);
    let (mut r, recording) = match &a.record {
        None => (
            run_world(&world, &opts, rec)
                .with_context(|| format!("running {}", a.world.display()))?,
            None,
        ),
        Some(f) => {
            let (r, w) = crate::run_record::run(&world, &a.world, &opts, rec, f)
                .with_context(|| format!("running {}", a.world.display()))?;
            (r, Some((w, f)))
        }
    };
    if realtime && a.rt_sched.0.is_some() {
        let _ = runtime::placement::set_this_thread(runtime::placement::Sched::Other);
    }
    if sweep_after {
        let t = std::time::Instant::now();
        r.final_map =
            experiment::core::sweep(world.width, world.height, opts.decoder, &r.weights)?.0;
        r.sweep_s = t.elapsed().as_secs_f64();
    }
    let s = &r.summary;
    say!("\nfinal map (memory sweep):");
    say!(
        "{}",
        render_grid(&r.final_map, world.width, world.height, &s.path).trim_end()
    );
    say!(
        "{} iterations, {} ticks ({:.1} s biological), wall {:.3} s (+ sweep {:.3} s); path {:?}",
        s.iterations,
        s.ticks,
        s.ticks as f64 / 1000.0,
        s.wall_s,
        r.sweep_s,
        s.path
    );
    if let Some(l) = &r.lateness {
        say!(
            "{}, the run's thread at {}",
            realtime_line(l, s),
            policy.as_deref().unwrap_or("other")
        );
    }
    if s.counts.ppc_fallbacks > 0 {
        crate::console::warn(&format!(
            "warning: {} moves derived from geometry (no PPC output)",
            s.counts.ppc_fallbacks
        ));
    }
    let verdict = crate::outcome::from_summary(s);
    let files = write_outputs(&world, &r, &a.out, &opts, !a.no_spikes)?;
    say!("outputs in {}: {}", a.out.display(), files.join(" "));
    if let Some((w, f)) = recording {
        let n = w.finish(&a.out)?;
        say!("recorded {n} messages to {}", f.display());
    }
    for l in verdict.lines() {
        crate::console::result(&l);
    }
    Ok(verdict.exit_code())
}
