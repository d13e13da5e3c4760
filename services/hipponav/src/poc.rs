//! `hipponav poc`: the paper's proofs of concept — the PPC (docs/model.md#ppc / paper §3.1)
//! and a small learn / recall / overwrite demonstration of the memory (docs/model.md#hippocampal-memory).
use anyhow::Context;
use brain::{Brain, BrainConfig, Decoder, Population};
use clap::Subcommand;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Which,
}

#[derive(Subcommand)]
enum Which {
    /// PPC proof of concept: 2 match inputs, 4 commands, opDelay 7, initDelay 9.
    Ppc {
        /// Print {"populations": {...}} with one list of spike ticks per neuron.
        #[arg(long)]
        json: bool,
    },
    /// Memory: reinforced learn, recall, overwrite (forgetting) on a small grid.
    Memory {
        #[arg(long, default_value_t = 4)]
        width: u32,
        #[arg(long, default_value_t = 4)]
        height: u32,
        /// Use the compact decoder instead of the paper's gate-level one.
        #[arg(long)]
        compact: bool,
    },
}

pub fn main(args: Args) -> anyhow::Result<()> {
    match args.which {
        Which::Ppc { json } => ppc(json),
        Which::Memory {
            width,
            height,
            compact,
        } => memory(width, height, compact),
    }
}

fn ppc(json: bool) -> anyhow::Result<()> {
    let (mut net, p) =
        brain::ppc::proof_of_concept().context("building the PPC proof of concept")?;
    net.run(250);
    let pops = [
        ("InitDelay", &p.init_delay),
        ("Delay", &p.delay),
        ("Match", &p.matches),
        ("Inh", &p.inh),
        ("Out", &p.out),
    ];
    let mut parts = Vec::new();
    for (name, label) in pops {
        let s = net.spikes(label)?;
        if json {
            parts.push(format!("{:?}: {}", name, serde_json::to_string(&s)?));
        } else {
            for (i, ticks) in s.iter().enumerate() {
                println!("{name:>9}[{i}]: {ticks:?}");
            }
        }
    }
    if json {
        println!("{{\"populations\": {{{}}}}}", parts.join(", "));
    }
    Ok(())
}

fn memory(width: u32, height: u32, compact: bool) -> anyhow::Result<()> {
    let decoder = if compact {
        Decoder::Compact
    } else {
        Decoder::GateLevel
    };
    let mut b = Brain::new(&BrainConfig {
        width,
        height,
        decoder,
    })?;
    let l = *b.layout();
    let p = (l.positions() / 2).max(1);
    println!(
        "memory {width}x{height} ({decoder:?} decoder): B = {} cue bits, {} neurons, {} synapses",
        l.cue_bits,
        b.network().counts().0,
        b.network().counts().1
    );
    let mut t = 10;
    let steps: [(&str, u8); 3] = [("learn", 5), ("learn", 6), ("learn", 3)];
    for (what, k) in steps {
        let (v, next) = l.reinforced_learn(t, p, k);
        for (tt, n) in v {
            b.inject(tt, n)?;
        }
        b.run_until(next - 1, &mut |_| {});
        println!(
            "t={t:>4}: reinforced {what}(p={p}, {})  -> weights of p: {:?}",
            vocab::CellState::label_of(k),
            weights_of(&b, p)
        );
        t = next;
        for (tt, n) in l.recall(t, p) {
            b.inject(tt, n)?;
        }
        let mut cue = Vec::new();
        let mut cont = Vec::new();
        b.run_until(t + vocab::layout::OP_TICKS - 1, &mut |s| {
            if s.pop == Population::Ol {
                if s.neuron < l.cue_bits {
                    cue.push((s.tick - t, s.neuron));
                } else {
                    cont.push((s.tick - t, s.neuron - l.cue_bits));
                }
            }
        });
        let cue_ids: Vec<u32> = cue.iter().map(|c| c.1).collect();
        let recalled: Vec<String> = cont
            .iter()
            .map(|&(dt, k)| format!("{} (+{dt})", vocab::CellState::label_of(k as u8)))
            .collect();
        println!(
            "t={t:>4}: recall(p={p}) -> cue bits {:?} at +{} = position {}, content: {}",
            cue_ids,
            cue.first().map(|c| c.0).unwrap_or(0),
            l.decode_cue(&cue_ids),
            if recalled.is_empty() {
                "nothing".to_string()
            } else {
                recalled.join(", ")
            }
        );
        t += vocab::layout::OP_TICKS;
    }
    Ok(())
}

fn weights_of(b: &Brain, p: u32) -> Vec<f64> {
    b.ca3_weights()
        .iter()
        .filter(|w| w.0 == p - 1)
        .map(|w| w.2)
        .collect()
}
