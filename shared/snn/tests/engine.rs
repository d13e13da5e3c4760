//! Per-tick arithmetic of the engine against hand-computed values (docs/model.md#neurons-synapses-and-plasticity),
//! delays, refractoriness, STDP, build errors, determinism.
use snn::*;

/// One STD neuron driven by `inputs` = (tick, weight, delay, receptor); returns spikes and v trace.
fn drive(
    params: LifParams,
    inputs: &[(u64, f64, u32, Receptor)],
    ticks: u64,
) -> (Vec<u64>, Vec<f64>) {
    let mut net = Network::new();
    net.population("n", 1, params).unwrap();
    for (i, &(t, w, d, r)) in inputs.iter().enumerate() {
        let l = format!("s{i}");
        net.spike_array(&l, vec![vec![t]]).unwrap();
        net.projection(&l, "n", Connector::OneToOne, Synapse::fixed(w, d), r)
            .unwrap();
    }
    net.record("n", true, true).unwrap();
    net.run(ticks);
    let v = net
        .v_trace("n")
        .unwrap()
        .into_iter()
        .map(|r| r[0])
        .collect();
    (net.spikes("n").unwrap()[0].clone(), v)
}

const E: Receptor = Receptor::Excitatory;
const I: Receptor = Receptor::Inhibitory;

#[test]
fn weight6_fires_std_in_the_tick_it_arrives() {
    assert_eq!(drive(LifParams::STD, &[(1, 6.0, 1, E)], 10).0, vec![2]);
    assert_eq!(drive(LifParams::STD, &[(1, 6.0, 5, E)], 10).0, vec![6]);
    assert_eq!(drive(LifParams::OUT, &[(0, 6.0, 2, E)], 10).0, vec![2]);
}

#[test]
fn weight_2_5_alone_does_not_fire_two_coincident_do() {
    let (s, v) = drive(LifParams::STD, &[(1, 2.5, 1, E)], 10);
    assert!(s.is_empty());
    // hand computed: I = 2.5·0.3·(1−e^(−1/0.3)) = 0.723247..., α = I·(3/0.27) − 60,
    // v = α − e^(−1/3)(α + 60) = −60 + 8.03608·0.283469 = −57.72203...
    let i = 2.5 * 0.3 * (1.0 - (-1.0f64 / 0.3).exp());
    let want = -60.0 + i * (3.0 / 0.27) * (1.0 - (-1.0f64 / 3.0).exp());
    assert!((v[2] - want).abs() < 1e-12, "{} vs {want}", v[2]);
    assert!((v[2] - -57.7220).abs() < 1e-3, "{}", v[2]);
    assert_eq!(
        drive(LifParams::STD, &[(1, 2.5, 1, E), (1, 2.5, 1, E)], 10).0,
        vec![2]
    );
    // excitation and inhibition of equal weight cancel
    assert!(drive(LifParams::STD, &[(1, 6.0, 1, E), (1, 6.0, 1, I)], 10)
        .0
        .is_empty());
}

#[test]
fn match_lead_margins_from_spec() {
    // 2.5 at tick 1, 2.5 again k ticks later: membrane at the second arrival
    for (lead, v_want, fires) in [(3u64, -56.84, true), (4, -57.09, false)] {
        let (s, v) = drive(LifParams::STD, &[(1, 2.5, 1, E), (1 + lead, 2.5, 1, E)], 12);
        let t = 2 + lead as usize;
        if fires {
            assert_eq!(s, vec![t as u64]);
        } else {
            assert!(s.is_empty());
            assert!((v[t] - v_want).abs() < 0.005, "lead {lead}: {}", v[t]);
        }
    }
    // the firing case: recompute the membrane without threshold by raising it
    let p = LifParams {
        v_thresh: 0.0,
        ..LifParams::STD
    };
    let (_, v) = drive(p, &[(1, 2.5, 1, E), (4, 2.5, 1, E)], 8);
    assert!((v[5] - -56.84).abs() < 0.005, "{}", v[5]);
}

#[test]
fn refractory_swallows_next_tick_input() {
    let w = 6.0;
    assert_eq!(
        drive(LifParams::STD, &[(1, w, 1, E), (2, w, 1, E)], 10).0,
        vec![2]
    );
    assert_eq!(
        drive(
            LifParams::STD,
            &[(1, w, 1, E), (2, w, 1, E), (3, w, 1, E)],
            10
        )
        .0,
        vec![2, 4]
    );
    // GATE has no refractory period: fires every tick it gets weight 1
    assert_eq!(
        drive(LifParams::GATE, &[(1, 1.0, 1, E), (2, 1.0, 1, E)], 10).0,
        vec![2, 3]
    );
    assert!(drive(LifParams::GATE, &[(1, 0.8, 1, E)], 10).0.is_empty());
}

#[test]
fn gate_cancellation() {
    assert_eq!(drive(LifParams::GATE, &[(1, 1.0, 1, E)], 5).0, vec![2]);
    assert!(drive(LifParams::GATE, &[(1, 1.0, 1, E), (1, 1.0, 1, I)], 5)
        .0
        .is_empty());
    // 3 literals against an inhibition of 2: fires; 2 against 2: not
    let three = [
        (1, 1.0, 1, E),
        (1, 1.0, 1, E),
        (1, 1.0, 1, E),
        (1, 2.0, 1, I),
    ];
    assert_eq!(drive(LifParams::GATE, &three, 5).0, vec![2]);
    assert!(drive(LifParams::GATE, &three[1..], 5).0.is_empty());
}

#[test]
fn live_injection_and_latch() {
    let mut net = Network::new();
    let inj = net.injector("il", 2).unwrap();
    net.population("g", 1, LifParams::GATE).unwrap();
    net.projection(
        "il",
        "g",
        Connector::FromList(vec![(1, 0)]),
        Synapse::fixed(1.0, 1),
        E,
    )
    .unwrap();
    net.projection("g", "g", Connector::OneToOne, Synapse::fixed(1.0, 1), E)
        .unwrap();
    net.record("g", true, false).unwrap();
    net.run(3);
    net.inject(inj, 5, 1).unwrap();
    assert!(net.inject(inj, 1, 1).is_err());
    assert!(net.inject(inj, 7, 2).is_err());
    net.run(7);
    // latch: fires every tick after the first spike
    assert_eq!(net.spikes("g").unwrap()[0], vec![6, 7, 8, 9]);
}

fn stdp(shift: u32) -> StdpParams {
    StdpParams {
        tau_plus: 3.0,
        tau_minus: 3.0,
        a_plus: 6.0,
        a_minus: 6.0,
        w_min: 0.0,
        w_max: 6.0,
        weight: 0.0,
        delay: 1,
        weight_shift: shift,
    }
}

/// Pre spikes and post spikes from arrays through one plastic synapse.
fn stdp_weight(pre: Vec<u64>, post: Vec<u64>, w0: f64, shift: u32) -> f64 {
    let mut net = Network::new();
    net.spike_array("pre", vec![pre]).unwrap();
    net.spike_array("post", vec![post]).unwrap();
    let p = net
        .projection(
            "pre",
            "post",
            Connector::OneToOne,
            Synapse::Stdp(StdpParams {
                weight: w0,
                ..stdp(shift)
            }),
            E,
        )
        .unwrap();
    net.run(200);
    net.weights(p)[0].2
}

#[test]
fn stdp_fixed_point_arithmetic() {
    assert_eq!(StdpParams::shift_for_max_input(6.0 + 6.0 * 16.0), 7);
    assert_eq!(StdpParams::shift_for_max_input(6.0 + 6.0 * 36.0), 8);
    // overwrite: w = 6, pre at 10 makes post fire at 11, next pre 2 or 3 ticks after 10
    assert_eq!(stdp_weight(vec![10, 12], vec![11], 6.0, 8), 0.0);
    // 6 − 6·1467/2048 = 1.7021484375, rounded down to 1/128 and 1/256
    assert_eq!(stdp_weight(vec![10, 13], vec![11], 6.0, 8), 1.6953125);
    assert_eq!(stdp_weight(vec![10, 13], vec![11], 6.0, 7), 1.69921875);
    // pre at 10 and 12, post at 10 and 12 (learning): potentiation and depression cancel
    assert_eq!(stdp_weight(vec![10, 12], vec![10, 12], 0.0, 8), 0.0);
    // ... and a later pre (the recall) stores 6
    assert_eq!(stdp_weight(vec![10, 12, 43], vec![10, 12], 0.0, 8), 6.0);
    // pairs 24+ ticks apart do nothing; weight only moves at pre spikes
    assert_eq!(stdp_weight(vec![10, 100], vec![40], 3.0, 8), 3.0);
    assert_eq!(stdp_weight(vec![10], vec![12, 13], 3.0, 8), 3.0);
}

#[test]
fn build_errors_name_the_offender() {
    let mut net = Network::new();
    net.population("a", 3, LifParams::STD).unwrap();
    net.population("b", 4, LifParams::STD).unwrap();
    let e = net
        .projection("a", "b", Connector::OneToOne, Synapse::fixed(1.0, 1), E)
        .unwrap_err();
    assert!(
        matches!(
            e,
            BuildError::SizeMismatch {
                pre: 3,
                post: 4,
                ..
            }
        ),
        "{e}"
    );
    let e = net
        .projection("a", "b", Connector::AllToAll, Synapse::fixed(1.0, 0), E)
        .unwrap_err();
    assert!(matches!(e, BuildError::BadDelay { delay: 0, .. }), "{e}");
    assert!(e.to_string().contains("a->b"), "{e}");
    let e = net
        .projection("a", "zz", Connector::AllToAll, Synapse::fixed(1.0, 1), E)
        .unwrap_err();
    assert_eq!(e, BuildError::UnknownPopulation("zz".into()));
    let e = net
        .projection("a", "b", Connector::AllToAll, Synapse::fixed(-1.0, 1), E)
        .unwrap_err();
    assert!(matches!(e, BuildError::BadWeight { .. }), "{e}");
    let e = net
        .projection(
            "a",
            "b",
            Connector::AllToAll,
            Synapse::fixed(f64::NAN, 1),
            E,
        )
        .unwrap_err();
    assert!(matches!(e, BuildError::BadWeight { .. }), "{e}");
    let e = net
        .projection(
            "a",
            "b",
            Connector::FromList(vec![(0, 0), (2, 4)]),
            Synapse::fixed(1.0, 1),
            E,
        )
        .unwrap_err();
    assert!(
        matches!(
            e,
            BuildError::IndexOutOfRange {
                entry: 1,
                side: "post",
                index: 4,
                size: 4,
                ..
            }
        ),
        "{e}"
    );
    let e = net
        .projection(
            "a",
            "b",
            Connector::AllToAll,
            Synapse::Stdp(StdpParams {
                weight: 7.0,
                ..stdp(8)
            }),
            E,
        )
        .unwrap_err();
    assert!(matches!(e, BuildError::BadWeight { .. }), "{e}");
    assert_eq!(
        net.population("a", 1, LifParams::STD).unwrap_err(),
        BuildError::DuplicateLabel("a".into())
    );
    let bad = LifParams {
        tau_m: 0.0,
        ..LifParams::STD
    };
    assert!(matches!(
        net.population("c", 1, bad).unwrap_err(),
        BuildError::BadPopulation { .. }
    ));
    assert!(matches!(
        net.population("d", 0, LifParams::STD).unwrap_err(),
        BuildError::BadPopulation { .. }
    ));
    net.run(1);
    assert_eq!(
        net.population("e", 1, LifParams::STD).unwrap_err(),
        BuildError::AlreadyRunning
    );
}

#[test]
fn deterministic_bit_identical() {
    let run = || {
        let mut net = Network::new();
        let spikes: Vec<Vec<u64>> = (0..20u64)
            .map(|i| (0..50).map(|k| (k * 7 + i * 3) % 300).collect())
            .collect();
        net.spike_array("src", spikes).unwrap();
        net.population("x", 30, LifParams::STD).unwrap();
        net.population("y", 10, LifParams::OUT).unwrap();
        let l: Vec<(u32, u32, f64, u32)> = (0..20)
            .flat_map(|i| (0..30).map(move |j| (i, j, ((i * j) % 7) as f64 * 0.4, 1 + (i + j) % 5)))
            .collect();
        net.projection(
            "src",
            "x",
            Connector::FromListWd(l),
            Synapse::fixed(0.0, 1),
            E,
        )
        .unwrap();
        net.projection("x", "x", Connector::AllToAll, Synapse::fixed(0.3, 2), I)
            .unwrap();
        let p = net
            .projection("x", "y", Connector::AllToAll, Synapse::Stdp(stdp(8)), E)
            .unwrap();
        net.projection("src", "y", Connector::AllToAll, Synapse::fixed(0.5, 3), E)
            .unwrap();
        net.record("x", true, true).unwrap();
        net.record("y", true, false).unwrap();
        net.run(400);
        let v: Vec<u64> = net
            .v_trace("x")
            .unwrap()
            .iter()
            .flatten()
            .map(|x| x.to_bits())
            .collect();
        (
            net.spikes("x").unwrap(),
            net.spikes("y").unwrap(),
            v,
            net.weights(p)
                .iter()
                .map(|w| w.2.to_bits())
                .collect::<Vec<_>>(),
        )
    };
    let a = run();
    assert!(a.0.iter().map(|s| s.len()).sum::<usize>() > 10);
    assert_eq!(a, run());
}
