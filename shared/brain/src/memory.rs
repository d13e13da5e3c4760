//! Hippocampal memory with forgetting (docs/model.md#hippocampal-memory): DG decoder → CA3cue, IL content
//! → CA3cont, plastic CA3cue → CA3cont (the map), CA1 encoder and CA3cont → OL.

use crate::gates;
use crate::{Decoder, Layout};
use snn::{BuildError, Connector, LifParams, Network, ProjId, Receptor, StdpParams, Synapse};

/// Labels and handles of a built memory.
#[derive(Clone, Debug)]
pub struct Memory {
    pub il: String,
    pub dg: String,
    pub ca3cue: String,
    pub ca3cont: String,
    pub ca1: String,
    pub ol: String,
    pub stdp: ProjId,
    pub stdp_params: StdpParams,
}

/// STDP of the CA3cue → CA3cont projection for a grid of `positions` cells: the
/// largest input a CA3cont neuron can get is 6 (IL) + 6 per cue, so the weight
/// resolution is 2^-(15-s), s = ceil(log2(6 + 6·W·H)) (1/256 on 4×4, 1/128 on 6×6).
/// Beyond 64×64 (s = 15) s would exceed 15 and 6.0 would stop being representable on the
/// board; we cap s at 15 (unit resolution), which keeps 0 / 6 maps working.
pub fn stdp_params(positions: u32) -> StdpParams {
    StdpParams {
        tau_plus: 3.0,
        tau_minus: 3.0,
        a_plus: 6.0,
        a_minus: 6.0,
        w_min: 0.0,
        w_max: 6.0,
        weight: 0.0,
        delay: 1,
        weight_shift: StdpParams::shift_for_max_input(6.0 + 6.0 * positions as f64),
    }
}

/// Build the memory on top of the input population `il` (cue bits 0..B, content
/// B..B+8). Populations are prefixed by nothing: DG, CA3cue, CA3cont, CA1, OL.
pub fn build(
    net: &mut Network,
    l: &Layout,
    decoder: Decoder,
    il: &str,
) -> Result<Memory, BuildError> {
    let (b, nc) = (l.cue_bits, l.positions());
    let m = Memory {
        il: il.to_string(),
        dg: "DG".into(),
        ca3cue: "CA3cue".into(),
        ca3cont: "CA3cont".into(),
        ca1: "CA1".into(),
        ol: "OL".into(),
        stdp: ProjId(0),
        stdp_params: stdp_params(nc),
    };
    match decoder {
        Decoder::GateLevel => gates::decoder_gate_level(net, &m.dg, il, b, nc)?,
        Decoder::Compact => gates::decoder_compact(net, &m.dg, il, b, nc)?,
    }
    let e = Receptor::Excitatory;
    net.population(&m.ca3cue, nc, LifParams::STD)?;
    net.projection(
        &m.dg,
        &m.ca3cue,
        Connector::OneToOne,
        Synapse::fixed(6.0, 1),
        e,
    )?;
    net.population(&m.ca3cont, 8, LifParams::OUT)?;
    net.projection(
        il,
        &m.ca3cont,
        Connector::FromList((0..8).map(|k| (b + k, k)).collect()),
        Synapse::fixed(6.0, 4),
        e,
    )?;
    let stdp = net.projection(
        &m.ca3cue,
        &m.ca3cont,
        Connector::AllToAll,
        Synapse::Stdp(m.stdp_params),
        e,
    )?;
    gates::encoder(net, &m.ca1, &m.ca3cue, b, nc)?;
    net.population(&m.ol, b + 8, LifParams::OUT)?;
    net.projection(
        &m.ca1,
        &m.ol,
        Connector::FromList((0..b).map(|i| (i, i)).collect()),
        Synapse::fixed(6.0, 1),
        e,
    )?;
    net.projection(
        &m.ca3cont,
        &m.ol,
        Connector::FromList((0..8).map(|k| (k, b + k)).collect()),
        Synapse::fixed(6.0, 2),
        e,
    )?;
    Ok(Memory { stdp, ..m })
}
