//! sPyBlocks-style logic gates built from GATE neurons (docs/model.md#neurons-synapses-and-plasticity, docs/model.md#hippocampal-memory): a gate
//! fires one tick after a weight-1 input, and excitation and inhibition of equal
//! weight cancel. Also the binary → one-hot decoders and the one-hot → binary
//! encoder used by the memory.

use snn::{BuildError, Connector, LifParams, Network, Receptor, Synapse};

/// (pre, post, weight, delay)
type Conns = Vec<(u32, u32, f64, u32)>;

/// A from-list projection (per-connection weight and delay); an empty list adds
/// nothing, so callers need not special-case codes without literals.
fn project(
    net: &mut Network,
    pre: &str,
    post: &str,
    list: Conns,
    receptor: Receptor,
) -> Result<(), BuildError> {
    if !list.is_empty() {
        net.projection(
            pre,
            post,
            Connector::FromListWd(list),
            Synapse::fixed(1.0, 1),
            receptor,
        )?;
    }
    Ok(())
}

fn exc(net: &mut Network, pre: &str, post: &str, list: Conns) -> Result<(), BuildError> {
    project(net, pre, post, list, Receptor::Excitatory)
}

fn inh(net: &mut Network, pre: &str, post: &str, list: Conns) -> Result<(), BuildError> {
    project(net, pre, post, list, Receptor::Inhibitory)
}

/// A constant spike source: a one-spike starter (tick 0) plus a latch neuron that
/// excites itself (weight 1, delay 1) and so fires every tick from tick 1 on.
/// Together the two emit a spike in every tick >= 0.
pub struct ConstantSource {
    pub start: String,
    pub latch: String,
}

impl ConstantSource {
    pub fn build(net: &mut Network, label: &str) -> Result<ConstantSource, BuildError> {
        let start = format!("{label}.start");
        net.spike_array(&start, vec![vec![0]])?;
        net.population(label, 1, LifParams::GATE)?;
        exc(net, &start, label, vec![(0, 0, 1.0, 1)])?;
        exc(net, label, label, vec![(0, 0, 1.0, 1)])?;
        Ok(ConstantSource {
            start,
            latch: label.to_string(),
        })
    }

    /// Drive every neuron of `target` with the constant source (weight 1, delay `delay`).
    pub fn drive(&self, net: &mut Network, target: &str, delay: u32) -> Result<(), BuildError> {
        for src in [&self.start, &self.latch] {
            net.projection(
                src,
                target,
                Connector::AllToAll,
                Synapse::fixed(1.0, delay),
                Receptor::Excitatory,
            )?;
        }
        Ok(())
    }
}

/// `n` NOT gates driven by a constant source (delay 1); input neuron `i` of
/// `input` inhibits gate `i` (delay 1). Gate i fires at t+1 unless input i fired at t.
pub fn not_gates(
    net: &mut Network,
    label: &str,
    cs: &ConstantSource,
    input: &str,
    n: u32,
) -> Result<(), BuildError> {
    net.population(label, n, LifParams::GATE)?;
    cs.drive(net, label, 1)?;
    inh(net, input, label, (0..n).map(|i| (i, i, 1.0, 1)).collect())
}

/// A literal of an AND gate: neuron `idx` of population `pop`, reaching the gate
/// output with delay `delay` (>= 2; the gate's OR neuron sees it one tick earlier).
#[derive(Clone, Debug)]
pub struct Lit {
    pub pop: String,
    pub idx: u32,
    pub delay: u32,
}

/// AND gates, one per entry of `gates`: the output neuron `label[g]` gets every
/// literal with weight 1, and an "any input" OR neuron `label.or[g]` (seeing the
/// literals one tick earlier) inhibits it with weight n−1, so it fires only when
/// all n literals are present.
pub fn and_gates(net: &mut Network, label: &str, gates: &[Vec<Lit>]) -> Result<(), BuildError> {
    let n = gates.len() as u32;
    let or = format!("{label}.or");
    net.population(&or, n, LifParams::GATE)?;
    net.population(label, n, LifParams::GATE)?;
    // group literal connections by source population
    let mut by_src: Vec<(String, Conns, Conns)> = Vec::new();
    for (g, lits) in gates.iter().enumerate() {
        for l in lits {
            if l.delay < 2 {
                return Err(BuildError::BadDelay {
                    proj: format!("{}->{label}", l.pop),
                    delay: l.delay,
                    max: snn::MAX_DELAY,
                });
            }
            let e = match by_src.iter_mut().find(|e| e.0 == l.pop) {
                Some(e) => e,
                None => {
                    by_src.push((l.pop.clone(), Vec::new(), Vec::new()));
                    by_src.last_mut().expect("just pushed")
                }
            };
            e.1.push((l.idx, g as u32, 1.0, l.delay - 1));
            e.2.push((l.idx, g as u32, 1.0, l.delay));
        }
    }
    for (src, to_or, to_and) in by_src {
        exc(net, &src, &or, to_or)?;
        exc(net, &src, label, to_and)?;
    }
    let w: Vec<(u32, u32, f64, u32)> = gates
        .iter()
        .enumerate()
        .map(|(g, l)| (g as u32, g as u32, l.len().saturating_sub(1) as f64, 1))
        .collect();
    inh(net, &or, label, w)
}

/// `n` OR gates (any weight-1 input fires the gate one tick later).
pub fn or_gates(net: &mut Network, label: &str, n: u32) -> Result<(), BuildError> {
    net.population(label, n, LifParams::GATE)?;
    Ok(())
}

/// Gate-level binary → one-hot decoder (paper default). Input bits are neurons
/// 0..bits of `input`; output neuron c−1 of `label` fires 3 ticks after code c
/// (c = 1..=codes) is presented. NOT gates fire every tick.
pub fn decoder_gate_level(
    net: &mut Network,
    label: &str,
    input: &str,
    bits: u32,
    codes: u32,
) -> Result<(), BuildError> {
    let cs = ConstantSource::build(net, &format!("{label}.const"))?;
    let not = format!("{label}.not");
    not_gates(net, &not, &cs, input, bits)?;
    let gates: Vec<Vec<Lit>> = (1..=codes)
        .map(|c| {
            (0..bits)
                .map(|b| {
                    if (c >> b) & 1 == 1 {
                        Lit {
                            pop: input.to_string(),
                            idx: b,
                            delay: 3,
                        }
                    } else {
                        Lit {
                            pop: not.clone(),
                            idx: b,
                            delay: 2,
                        }
                    }
                })
                .collect()
        })
        .collect();
    and_gates(net, label, &gates)
}

/// Threshold of a stage-1 neuron of the compact decoder: a full match brings
/// 1.0 of weight (≈ −64.9000 mV), a partial one at most 1 − 1/n ≤ 0.94 (≤ −64.906 mV).
const DEC_STAGE1: LifParams = LifParams {
    v_thresh: -64.903,
    ..LifParams::GATE
};
/// Stage-2 neuron: fires on weight 2 (−64.80 mV), not on 1 (−64.90 mV).
const DEC_STAGE2: LifParams = LifParams {
    v_thresh: -64.85,
    ..LifParams::GATE
};

/// Compact binary → one-hot decoder (for large grids), same latency as the
/// gate-level one (output 3 ticks after the input) but nothing fires without input.
///
/// The code is split into a low half (`lo` bits) and a high half. Stage 1 (delay 1)
/// has one threshold neuron per value of each half, excited by the half's set bits
/// (weight 1/n each) and inhibited by its unset bits (weight 1). Stage 2 (delay 2)
/// has one neuron per code, a 2-input AND of its two stage-1 neurons; a code whose
/// half is 0 takes its other half with weight 2 and is vetoed (weight 2, delay 3)
/// by any input bit of the zero half.
pub fn decoder_compact(
    net: &mut Network,
    label: &str,
    input: &str,
    bits: u32,
    codes: u32,
) -> Result<(), BuildError> {
    let lo_bits = bits.div_ceil(2);
    let lo_mask = (1u32 << lo_bits) - 1;
    let max_hi = codes >> lo_bits;
    let lo_n = lo_mask.min(codes); // lo values 1..=lo_n
    let halves = [
        ("lo", 0u32, lo_bits, lo_n),
        ("hi", lo_bits, bits - lo_bits, max_hi),
    ];
    for &(h, first, nb, nv) in &halves {
        if nv == 0 {
            continue;
        }
        let pop = format!("{label}.{h}");
        net.population(&pop, nv, DEC_STAGE1)?;
        let (mut e, mut i) = (Vec::new(), Vec::new());
        for j in 1..=nv {
            let n = j.count_ones() as f64;
            for b in 0..nb {
                if (j >> b) & 1 == 1 {
                    e.push((first + b, j - 1, 1.0 / n, 1));
                } else {
                    i.push((first + b, j - 1, 1.0, 1));
                }
            }
        }
        exc(net, input, &pop, e)?;
        inh(net, input, &pop, i)?;
    }
    net.population(label, codes, DEC_STAGE2)?;
    let (mut from_lo, mut from_hi, mut veto) = (Vec::new(), Vec::new(), Vec::new());
    for c in 1..=codes {
        let (lo, hi) = (c & lo_mask, c >> lo_bits);
        let g = c - 1;
        match (lo, hi) {
            (0, _) => {
                from_hi.push((hi - 1, g, 2.0, 2));
                veto.extend((0..lo_bits).map(|b| (b, g, 2.0, 3)));
            }
            (_, 0) => {
                from_lo.push((lo - 1, g, 2.0, 2));
                veto.extend((lo_bits..bits).map(|b| (b, g, 2.0, 3)));
            }
            _ => {
                from_lo.push((lo - 1, g, 1.0, 2));
                from_hi.push((hi - 1, g, 1.0, 2));
            }
        }
    }
    exc(net, &format!("{label}.lo"), label, from_lo)?;
    exc(net, &format!("{label}.hi"), label, from_hi)?;
    inh(net, input, label, veto)
}

/// One-hot → binary encoder: OR gate b of `label` fires one tick after any
/// one-hot neuron c−1 of `input` whose code c has bit b set.
pub fn encoder(
    net: &mut Network,
    label: &str,
    input: &str,
    bits: u32,
    codes: u32,
) -> Result<(), BuildError> {
    or_gates(net, label, bits)?;
    let mut l = Vec::new();
    for c in 1..=codes {
        for b in 0..bits {
            if (c >> b) & 1 == 1 {
                l.push((c - 1, b, 1.0, 1));
            }
        }
    }
    exc(net, input, label, l)
}
