//! PPC proof of concept (docs/model.md#ppc): exact spike ticks of all five populations.

#[test]
fn ppc_poc_exact_spikes() {
    let (mut net, ppc) = brain::ppc::proof_of_concept().expect("build");
    net.run(260);
    let sp = |l: &str| net.spikes(l).expect("recorded");
    assert_eq!(sp(&ppc.init_delay), vec![vec![2, 52, 102, 152]]);
    let d: Vec<Vec<u64>> = (0..4u64)
        .map(|i| {
            [0u64, 50, 100, 150]
                .iter()
                .map(|o| 11 + 7 * i + o)
                .collect()
        })
        .collect();
    assert_eq!(sp(&ppc.delay), d);
    assert_eq!(
        sp(&ppc.matches),
        vec![vec![12], vec![69], vec![126], vec![183]]
    );
    assert_eq!(sp(&ppc.out), vec![vec![13], vec![70], vec![127], vec![184]]);
    assert_eq!(sp(&ppc.inh), vec![vec![33, 83, 133, 183]]);
}

#[test]
fn match_fires_with_3_tick_lead_not_4() {
    // Delay input at 20 (arrives 21); match input 3 or 4 ticks earlier.
    for (lead, fires) in [
        (0u64, true),
        (1, true),
        (2, true),
        (3, true),
        (4, false),
        (5, false),
    ] {
        let mut net = snn::Network::new();
        net.spike_array("Search", vec![vec![20 - 1 - 9 - 1 + 1]])
            .unwrap();
        net.spike_array("MatchIn", vec![vec![20 - lead]]).unwrap();
        let p = brain::ppc::PpcParams {
            num_commands: 1,
            op_delay: 7,
            init_delay: 9,
        };
        let ppc = brain::ppc::build(&mut net, "", p, ("Search", 0), &[("MatchIn", 0)]).unwrap();
        net.record(&ppc.delay, true, false).unwrap();
        net.record(&ppc.matches, true, false).unwrap();
        net.run(40);
        assert_eq!(net.spikes(&ppc.delay).unwrap(), vec![vec![20]]);
        let m = net.spikes(&ppc.matches).unwrap();
        assert_eq!(!m[0].is_empty(), fires, "lead {lead}: {m:?}");
    }
}
