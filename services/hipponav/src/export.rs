//! `hipponav export pynn`: the exact network as a PyNN script for sPyNNaker
//! (SpikeInjector IL with virtual key 0x70000, live output of IL, OL, PPC_out),
//! runnable under NEST (or any PyNN backend) with a demo input schedule.
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// Write a PyNN script of the network for a world (sPyNNaker live I/O, or NEST with a demo schedule).
    Pynn(PynnArgs),
}

#[derive(clap::Args)]
struct PynnArgs {
    /// World file (TOML: name, heading, grid of . # S G).
    #[arg(long)]
    world: PathBuf,
    /// Output script (default: stdout).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Default run time of the live script in ms.
    #[arg(long, default_value_t = 5000)]
    runtime_ms: u64,
}

const TEMPLATE: &str = include_str!("export_pynn.py.in");

/// The script text for `world`.
pub fn pynn_script(world: &nav::World, runtime_ms: u64) -> anyhow::Result<String> {
    let l = brain::layout(world.width, world.height).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (sp, gp) = (world.pos(world.start), world.pos(world.goal));
    // Demo: reinforced learn start (1) and goal (2), then recall both with the PPC search.
    let (mut spikes, t) = l.reinforced_learn(1, sp, 1);
    let (s2, t) = l.reinforced_learn(t, gp, 2);
    spikes.extend(s2);
    spikes.push((t, l.search()));
    spikes.extend(l.recall(t, gp));
    spikes.extend(l.recall(t + 30, sp));
    let end = t + 200;
    let demo = format!(
        "[{}]",
        spikes
            .iter()
            .map(|(t, i)| format!("({t}, {i})"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let obstacles = world.obstacle_positions();
    Ok(TEMPLATE
        .replace("@NAME@", &world.name)
        .replace("@W@", &world.width.to_string())
        .replace("@H@", &world.height.to_string())
        .replace("@START@", &format!("{:?}", world.start))
        .replace("@GOAL@", &format!("{:?}", world.goal))
        .replace("@START_P@", &sp.to_string())
        .replace("@GOAL_P@", &gp.to_string())
        .replace("@HEADING@", world.heading.name())
        .replace("@OBSTACLES@", &format!("{obstacles:?}"))
        .replace("@DEMO@", &demo)
        .replace("@DEMO_END@", &end.to_string())
        .replace("@RUNTIME@", &runtime_ms.to_string()))
}

pub fn main(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Pynn(a) => {
            let w = nav::World::load(&a.world)?;
            let s = pynn_script(&w, a.runtime_ms)?;
            match &a.out {
                Some(p) => {
                    std::fs::write(p, s).with_context(|| format!("writing {}", p.display()))?
                }
                None => print!("{s}"),
            }
            Ok(())
        }
    }
}
