//! Hippocampal memory behaviour (docs/model.md#hippocampal-memory) through the public `Brain` API.
use brain::{Brain, BrainConfig, Decoder, OutSpike, Population};

fn brain(w: u32, h: u32, d: Decoder) -> Brain {
    Brain::new(&BrainConfig {
        width: w,
        height: h,
        decoder: d,
    })
    .expect("build")
}

fn inject(b: &mut Brain, v: &[(u64, u32)]) {
    for &(t, n) in v {
        b.inject(t, n).expect("inject");
    }
}

/// Run to `until` and return OL spikes as (tick, neuron).
fn run_ol(b: &mut Brain, until: u64) -> Vec<(u64, u32)> {
    let mut v = Vec::new();
    b.run_until(until, &mut |s: OutSpike| {
        if s.pop == Population::Ol {
            v.push((s.tick, s.neuron))
        }
    });
    v
}

fn at(v: &[(u64, u32)], t: u64) -> Vec<u32> {
    v.iter().filter(|x| x.0 == t).map(|x| x.1).collect()
}

fn w(b: &Brain, p: u32, k: u32) -> f64 {
    let ws = b.ca3_weights();
    ws[((p - 1) * 8 + k) as usize].2
}

/// Reinforced learn of (p, k) at `t` with the OL spikes it produces; returns next free tick.
fn reinforced(b: &mut Brain, t: u64, p: u32, k: u32) -> (u64, Vec<(u64, u32)>) {
    let l = *b.layout();
    let (v, next) = l.reinforced_learn(t, p, k as u8);
    inject(b, &v);
    (next, run_ol(b, next - 1))
}

#[test]
fn learn_then_recall_every_position_6x6() {
    let mut b = brain(6, 6, Decoder::GateLevel);
    let l = *b.layout();
    let bits = l.cue_bits;
    let mut t = 10;
    for p in 1..=l.positions() {
        let k = p % 8;
        let (next, ol) = reinforced(&mut b, t, p, k);
        let mut cue = l.cue_neurons(p);
        // learning: OL cue bits and content at t+6
        let mut want = cue.clone();
        want.push(bits + k);
        assert_eq!(at(&ol, t + 6), want, "learn p={p} k={k}");
        // reinforcing recall at t+33: cue at +6, content at +7
        assert_eq!(at(&ol, t + 39), cue, "reinforce p={p}");
        assert_eq!(at(&ol, t + 40), vec![bits + k], "reinforce p={p}");
        assert_eq!(w(&b, p, k), 6.0, "p={p}");
        // a separate recall
        inject(&mut b, &l.recall(next, p));
        let ol = run_ol(&mut b, next + 29);
        cue.sort();
        assert_eq!(at(&ol, next + 6), cue, "recall p={p}");
        assert_eq!(at(&ol, next + 7), vec![bits + k], "recall p={p}");
        assert_eq!(
            ol.len(),
            cue.len() + 1,
            "recall p={p}: extra OL spikes {ol:?}"
        );
        t = next + 30;
    }
    // every stored state still there
    for p in 1..=l.positions() {
        for k in 0..8 {
            assert_eq!(
                w(&b, p, k),
                if k == p % 8 { 6.0 } else { 0.0 },
                "p={p} k={k}"
            );
        }
    }
}

#[test]
fn relearn_overwrites_and_unrelated_weights_stay_6() {
    let mut b = brain(6, 6, Decoder::GateLevel);
    let l = *b.layout();
    let (t, _) = reinforced(&mut b, 10, 7, 5);
    let (t, _) = reinforced(&mut b, t, 8, 6);
    let (t, _) = reinforced(&mut b, t, 7, 3); // overwrite 7: free -> step
    assert_eq!(w(&b, 7, 3), 6.0);
    assert_eq!(
        w(&b, 7, 5),
        0.0,
        "2-tick gap between effective learning spikes leaves 0"
    );
    // many unrelated operations
    let mut t = t;
    for p in [1, 2, 3, 20, 36, 9] {
        t = reinforced(&mut b, t, p, 4).0;
        inject(&mut b, &l.recall(t, p));
        t += 30;
    }
    assert_eq!(w(&b, 8, 6), 6.0);
    assert_eq!(w(&b, 7, 3), 6.0);
    inject(&mut b, &l.recall(t, 7));
    let ol = run_ol(&mut b, t + 30);
    assert_eq!(
        at(&ol, t + 7),
        vec![l.cue_bits + 3],
        "recall returns only the new state"
    );
    assert_eq!(
        ol.iter().filter(|x| x.0 >= t && x.1 >= l.cue_bits).count(),
        1,
        "{ol:?} t={t}"
    );
}

/// Learn (p, k_new) over an old 6.0 with the third learning injection one tick
/// late, so CA3cue's two effective learning spikes are `gap` ticks apart.
fn overwrite_residual(wd: u32, ht: u32, gap: u64) -> f64 {
    let mut b = brain(wd, ht, Decoder::GateLevel);
    let l = *b.layout();
    let (t, _) = reinforced(&mut b, 10, 3, 5);
    assert_eq!(w(&b, 3, 5), 6.0);
    let mut v = l.learn(t, 3, 1);
    if gap == 3 {
        for e in v.iter_mut().filter(|e| e.0 == t + 2) {
            e.0 = t + 3;
        }
    }
    inject(&mut b, &v);
    inject(&mut b, &l.recall(t + 33, 3));
    let _ = run_ol(&mut b, t + 62);
    assert_eq!(w(&b, 3, 1), 6.0, "new state stored");
    w(&b, 3, 5)
}

#[test]
fn overwrite_gap3_leaves_resolution_rounded_residual() {
    assert_eq!(overwrite_residual(6, 6, 3), 1.6953125);
    assert_eq!(overwrite_residual(4, 4, 3), 1.69921875);
    assert_eq!(overwrite_residual(6, 6, 2), 0.0);
    assert_eq!(overwrite_residual(4, 4, 2), 0.0);
}

#[test]
fn learn_alone_leaves_weight_near_zero_recall_stores_it() {
    let mut b = brain(4, 4, Decoder::GateLevel);
    let l = *b.layout();
    inject(&mut b, &l.learn(10, 6, 2));
    run_ol(&mut b, 40);
    assert_eq!(w(&b, 6, 2), 0.0);
    inject(&mut b, &l.recall(43, 6));
    run_ol(&mut b, 70);
    assert_eq!(w(&b, 6, 2), 6.0);
}

/// CA3cue spikes (tick, cue index) under a schedule touching every position.
fn ca3cue_trace(wd: u32, ht: u32, d: Decoder) -> Vec<(u64, u32)> {
    let mut b = brain(wd, ht, d);
    let l = *b.layout();
    let mut t = 5;
    for p in 1..=l.positions() {
        inject(&mut b, &l.learn(t, p, (p % 8) as u8));
        inject(&mut b, &l.recall(t + 33, p));
        t += 40;
    }
    let mut out = Vec::new();
    while b.now() <= t + 10 {
        let now = b.now();
        b.run_until(now, &mut |_| {});
        out.extend(b.last_ca3cue_spikes().iter().map(|&c| (now, c)));
    }
    out
}

#[test]
fn gate_level_and_compact_give_identical_ca3cue_spikes() {
    for (w, h) in [(2, 2), (4, 4), (6, 6), (5, 7), (8, 8), (11, 3)] {
        let g = ca3cue_trace(w, h, Decoder::GateLevel);
        let c = ca3cue_trace(w, h, Decoder::Compact);
        assert!(!g.is_empty());
        assert_eq!(g, c, "{w}x{h}");
        // each learn gives CA3cue at t+4 and t+6, the recall at t+37
        let n = w * h;
        assert_eq!(g.len() as u32, 3 * n, "{w}x{h}");
    }
}

#[test]
fn compact_large_grid_recall() {
    let mut b = brain(256, 256, Decoder::Compact);
    let l = *b.layout();
    let mut t = 5;
    for p in [1, 2, 255, 256, 257, 4096, 65535, 65536, 40000] {
        let (next, _) = reinforced(&mut b, t, p, 5);
        inject(&mut b, &l.recall(next, p));
        let ol = run_ol(&mut b, next + 29);
        assert_eq!(at(&ol, next + 6), l.cue_neurons(p), "p={p}");
        assert_eq!(at(&ol, next + 7), vec![l.cue_bits + 5], "p={p}");
        t = next + 30;
    }
}

#[test]
fn brain_builds_gate_level_64x64() {
    let mut b = brain(64, 64, Decoder::GateLevel);
    let l = *b.layout();
    let (next, _) = reinforced(&mut b, 5, 4000, 6);
    inject(&mut b, &l.recall(next, 4000));
    let ol = run_ol(&mut b, next + 10);
    assert_eq!(at(&ol, next + 7), vec![l.cue_bits + 6]);
}

#[test]
fn inject_errors_name_the_value() {
    let mut b = brain(4, 4, Decoder::GateLevel);
    b.run_until(10, &mut |_| {});
    let e = b.inject(3, 0).unwrap_err().to_string();
    assert!(e.contains("tick 3") && e.contains("now = 11"), "{e}");
    let e = b.inject(20, 99).unwrap_err().to_string();
    assert!(e.contains("99"), "{e}");
    assert!(Brain::new(&BrainConfig {
        width: 1,
        height: 1,
        decoder: Decoder::GateLevel
    })
    .is_err());
    let e = b.set_ca3_weights(&[(0, 9, 1.0)]).unwrap_err().to_string();
    assert!(e.contains("content index 9"), "{e}");
}

#[test]
fn ppc_in_brain_outputs_command_for_goal_neighbour() {
    // goal learned at p; search + recall of p in command slot 2 -> PPC output 2
    let mut b = brain(4, 4, Decoder::GateLevel);
    let l = *b.layout();
    let (t, _) = reinforced(&mut b, 10, 9, 2);
    b.inject(t, l.search()).unwrap();
    inject(&mut b, &l.recall(t + 60, 9));
    let mut outs = Vec::new();
    b.run_until(t + 150, &mut |s| {
        if s.pop == Population::PpcOut {
            outs.push((s.tick - t, s.neuron))
        }
    });
    // search at t: Delay k at t+9+30k; content reaches Match 3 ticks earlier
    assert_eq!(outs, vec![(70, 2)]);
}

#[test]
fn brain_is_deterministic() {
    let run = |d: Decoder| {
        let mut b = brain(6, 6, d);
        let l = *b.layout();
        let mut t = 3;
        let mut out = Vec::new();
        for p in [4, 9, 4, 30, 9] {
            let (v, next) = l.reinforced_learn(t, p, ((p % 3) + 2) as u8);
            inject(&mut b, &v);
            b.inject(next, l.search()).unwrap();
            for s in 0..4 {
                inject(&mut b, &l.recall(next + 30 * s, [4, 9, 30, 7][s as usize]));
            }
            t = next + 130;
            b.run_until(t - 1, &mut |s| out.push(s));
        }
        let w: Vec<u64> = b.ca3_weights().iter().map(|x| x.2.to_bits()).collect();
        (out, w)
    };
    let a = run(Decoder::GateLevel);
    assert!(a.0.iter().any(|s| s.pop == Population::PpcOut));
    assert_eq!(a, run(Decoder::GateLevel));
    assert_eq!(a, run(Decoder::Compact));
}
