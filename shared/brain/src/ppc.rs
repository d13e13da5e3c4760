//! Posterior parietal cortex (docs/model.md#ppc): a delay chain that opens one time window
//! per command and Match neurons that fire when a match input and the window's
//! Delay spike arrive close enough together.

use snn::{BuildError, Connector, LifParams, Network, Receptor, Synapse};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PpcParams {
    pub num_commands: u32,
    pub op_delay: u32,
    pub init_delay: u32,
}

impl PpcParams {
    /// The navigation app's PPC: 4 commands, opDelay 30, initDelay 7.
    pub const NAV: PpcParams = PpcParams {
        num_commands: 4,
        op_delay: 30,
        init_delay: 7,
    };
}

/// Population labels of a built PPC.
#[derive(Clone, Debug)]
pub struct Ppc {
    pub init_delay: String,
    pub delay: String,
    pub matches: String,
    pub inh: String,
    pub out: String,
}

/// Build a PPC whose populations are named `{prefix}InitDelay`, `{prefix}Delay`,
/// `{prefix}Match`, `{prefix}Inh`, `{prefix}Out`. `search` is the searching input
/// neuron, `match_inputs` the neurons whose spikes mean "this command is possible".
pub fn build(
    net: &mut Network,
    prefix: &str,
    p: PpcParams,
    search: (&str, u32),
    match_inputs: &[(&str, u32)],
) -> Result<Ppc, BuildError> {
    let n = p.num_commands;
    if n == 0 {
        return Err(BuildError::BadPopulation {
            label: format!("{prefix}Delay"),
            why: "numCommands must be >= 1".into(),
        });
    }
    let l = |s: &str| format!("{prefix}{s}");
    let ppc = Ppc {
        init_delay: l("InitDelay"),
        delay: l("Delay"),
        matches: l("Match"),
        inh: l("Inh"),
        out: l("Out"),
    };
    net.population(&ppc.init_delay, 1, LifParams::STD)?;
    net.population(&ppc.delay, n, LifParams::STD)?;
    net.population(&ppc.matches, n, LifParams::STD)?;
    net.population(&ppc.inh, 1, LifParams::STD)?;
    net.population(&ppc.out, n, LifParams::OUT)?;
    let e = Receptor::Excitatory;
    let list = |v: Vec<(u32, u32)>| Connector::FromList(v);
    net.projection(
        search.0,
        &ppc.init_delay,
        list(vec![(search.1, 0)]),
        Synapse::fixed(6.0, 1),
        e,
    )?;
    net.projection(
        &ppc.init_delay,
        &ppc.delay,
        list(vec![(0, 0)]),
        Synapse::fixed(6.0, p.init_delay),
        e,
    )?;
    if n > 1 {
        net.projection(
            &ppc.delay,
            &ppc.delay,
            list((0..n - 1).map(|i| (i, i + 1)).collect()),
            Synapse::fixed(6.0, p.op_delay),
            e,
        )?;
    }
    net.projection(
        &ppc.delay,
        &ppc.matches,
        Connector::OneToOne,
        Synapse::fixed(2.5, 1),
        e,
    )?;
    // match inputs, grouped by source population
    let mut groups: Vec<(&str, Vec<(u32, u32)>)> = Vec::new();
    for &(pop, i) in match_inputs {
        let g = match groups.iter_mut().find(|g| g.0 == pop) {
            Some(g) => g,
            None => {
                groups.push((pop, Vec::new()));
                groups.last_mut().expect("just pushed")
            }
        };
        g.1.extend((0..n).map(|m| (i, m)));
    }
    for (pop, v) in groups {
        net.projection(pop, &ppc.matches, list(v), Synapse::fixed(2.5, 1), e)?;
    }
    net.projection(
        &ppc.matches,
        &ppc.out,
        Connector::OneToOne,
        Synapse::fixed(6.0, 1),
        e,
    )?;
    net.projection(
        &ppc.delay,
        &ppc.inh,
        list(vec![(n - 1, 0)]),
        Synapse::fixed(6.0, 1),
        e,
    )?;
    net.projection(
        &ppc.inh,
        &ppc.matches,
        Connector::AllToAll,
        Synapse::fixed(6.0, 1),
        Receptor::Inhibitory,
    )?;
    Ok(ppc)
}

/// The proof of concept of docs/model.md#ppc / paper §3.1: 2 match inputs, 4 commands,
/// opDelay 7, initDelay 9, searching spikes at 1, 51, 101, 151, match input 0 at
/// 11 and 68, match input 1 at 125 and 182. Returns the network (recording the
/// five PPC populations) and the population labels.
pub fn proof_of_concept() -> Result<(Network, Ppc), BuildError> {
    let mut net = Network::new();
    net.spike_array("Search", vec![vec![1, 51, 101, 151]])?;
    net.spike_array("MatchIn", vec![vec![11, 68], vec![125, 182]])?;
    let p = PpcParams {
        num_commands: 4,
        op_delay: 7,
        init_delay: 9,
    };
    let ppc = build(
        &mut net,
        "",
        p,
        ("Search", 0),
        &[("MatchIn", 0), ("MatchIn", 1)],
    )?;
    for l in [
        &ppc.init_delay,
        &ppc.delay,
        &ppc.matches,
        &ppc.inh,
        &ppc.out,
    ] {
        net.record(l, true, false)?;
    }
    Ok((net, ppc))
}
