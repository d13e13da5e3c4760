//! `hipponav replay FILE.mcap [--check]`: re-run a recorded run (see
//! `replay_run`). `hipponav replay stdp`: the STDP fidelity check of docs/experiments.md#reference-data-formats — rebuild the
//! CA3cue / CA3cont trains behind a recorded out_mem_spikes.txt, drive the CA3
//! plastic projection with them and print the final weights (final_w.txt format).
use anyhow::Context;
use brain::replay;
use clap::Subcommand;
use std::path::PathBuf;

#[derive(clap::Args)]
#[command(
    args_conflicts_with_subcommands = true,
    after_help = "Examples:
  hipponav launch launch/sim-6x6.toml --record /tmp/six.mcap
  hipponav replay /tmp/six.mcap --check
  hipponav replay /tmp/six.mcap --set decoder=compact"
)]
pub struct Args {
    #[command(subcommand)]
    which: Option<Which>,
    /// An MCAP recording (`hipponav launch --record`, `hipponav run --record`) to re-run.
    file: Option<PathBuf>,
    #[command(flatten)]
    run: crate::replay_run::ReplayArgs,
}

#[derive(Subcommand)]
enum Which {
    /// Replay recorded OL spikes through the CA3cue -> CA3cont STDP projection.
    Stdp {
        #[arg(long)]
        width: u32,
        #[arg(long)]
        height: u32,
        /// Recorded OL spike trains (out_mem_spikes.txt: one list of ms per OL neuron).
        #[arg(long)]
        ol_spikes: PathBuf,
        /// Write the weights here instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Compare with a final_w.txt and report the entries that differ (exit 1 if any).
        #[arg(long)]
        compare: Option<PathBuf>,
    },
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let Some(which) = args.which else {
        let Some(file) = args.file else {
            anyhow::bail!(
                "replay: give a recording (FILE.mcap) or a subcommand (stdp); see --help"
            );
        };
        return crate::replay_run::main(&file, args.run);
    };
    let Which::Stdp {
        width,
        height,
        ol_spikes,
        out,
        compare,
    } = which;
    let l = brain::layout(width, height)?;
    let what = ol_spikes.display().to_string();
    let text = std::fs::read_to_string(&ol_spikes).with_context(|| format!("reading {what}"))?;
    let w = replay::replay_text(&l, &text, &what)?;
    let s = replay::format_weights(&w);
    match &out {
        Some(p) => std::fs::write(p, &s).with_context(|| format!("writing {}", p.display()))?,
        None => {
            use std::io::Write;
            let mut o = std::io::stdout().lock();
            writeln!(o, "{s}").context("writing stdout")?;
        }
    }
    if let Some(c) = compare {
        let cw = c.display().to_string();
        let want = replay::parse_weights(
            &std::fs::read_to_string(&c).with_context(|| format!("reading {cw}"))?,
            &cw,
        )?;
        if want.len() != w.len() {
            anyhow::bail!("{cw}: {} entries, replay produced {}", want.len(), w.len());
        }
        let diff: Vec<_> = w
            .iter()
            .zip(&want)
            .filter(|(a, b)| a.0 != b.0 || a.1 != b.1 || a.2.to_bits() != b.2.to_bits())
            .collect();
        for (a, b) in &diff {
            eprintln!("differs: replay {a:?}, {cw} {b:?}");
        }
        if !diff.is_empty() {
            anyhow::bail!("{} of {} weights differ from {cw}", diff.len(), w.len());
        }
        eprintln!("all {} weights equal {cw} bit for bit", w.len());
    }
    Ok(())
}
