//! Closed-loop runs with the real spiking core against the original runs' result
//! files vendored in `tests/data/reference` (see tests/data/README.md).
use experiment::{run_world, RunOptions, RunResult};
use nav::output::{format_map, parse_map, parse_nested, parse_weights};
use nav::record::Recorder;
use nav::{Population, World};
use std::path::PathBuf;

fn world(name: &str) -> World {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/worlds")
        .join(format!("{name}.toml"));
    World::load(&p).unwrap()
}

fn reference(exp: &str, file: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/reference")
        .join(exp)
        .join(file);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn run(name: &str) -> RunResult {
    run_world(&world(name), &RunOptions::default(), Recorder::default()).unwrap()
}

/// Per-neuron spike trains of one population.
fn trains(r: &RunResult, pop: Population, n: usize) -> Vec<Vec<f64>> {
    let mut v = vec![Vec::new(); n];
    for s in r.recorder.spikes.iter().filter(|s| s.pop == pop) {
        v[s.neuron as usize].push(s.tick as f64);
    }
    v
}

/// Compare spike trains; returns (count mismatches per neuron, mean |Δt|, max |Δt|,
/// drift ratio ref/ours of the last spike).
fn compare(ours: &[Vec<f64>], refs: &[Vec<f64>], label: &str) -> usize {
    assert_eq!(ours.len(), refs.len(), "{label}: neuron count");
    let mut mismatched = 0;
    let (mut sum, mut max, mut n) = (0.0f64, 0.0f64, 0usize);
    let (mut sum_rel, mut max_rel) = (0.0f64, 0.0f64);
    let last_ours = ours.iter().flatten().cloned().fold(0.0, f64::max);
    let last_ref = refs.iter().flatten().cloned().fold(0.0, f64::max);
    let k = last_ref / last_ours;
    for (i, (a, b)) in ours.iter().zip(refs).enumerate() {
        if a.len() != b.len() {
            mismatched += 1;
            eprintln!(
                "{label}: neuron {i}: {} spikes here, {} in the reference",
                a.len(),
                b.len()
            );
            continue;
        }
        for (x, y) in a.iter().zip(b) {
            let d = (x - y).abs();
            sum += d;
            max = max.max(d);
            let dr = (x * k - y).abs();
            sum_rel += dr;
            max_rel = max_rel.max(dr);
            n += 1;
        }
    }
    eprintln!(
        "{label}: {} neurons, {mismatched} with different spike counts; over {n} matched spikes \
         |Δt| mean {:.1} max {:.0}; after scaling by the reference drift ×{k:.4}: mean {:.1} max {:.0}",
        ours.len(),
        sum / n.max(1) as f64,
        max,
        sum_rel / n.max(1) as f64,
        max_rel
    );
    mismatched
}

/// Spike clusters (ticks ≤ `gap` apart) described by (cue position of the first tick,
/// content ids) for OL, or by the set of neurons for PPC.
fn clusters(trains: &[Vec<f64>], gap: f64, cue_bits: Option<u32>) -> Vec<(f64, Vec<u32>)> {
    let mut ev: Vec<(f64, u32)> = trains
        .iter()
        .enumerate()
        .flat_map(|(n, tr)| tr.iter().map(move |&t| (t, n as u32)))
        .collect();
    ev.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mut out: Vec<Vec<(f64, u32)>> = Vec::new();
    for e in ev {
        match out.last_mut() {
            Some(c) if e.0 - c.last().unwrap().0 <= gap => c.push(e),
            _ => out.push(vec![e]),
        }
    }
    out.into_iter()
        .map(|c| {
            let t0 = c[0].0;
            let desc = match cue_bits {
                Some(b) => {
                    let cue = c
                        .iter()
                        .filter(|e| e.1 < b && e.0 == t0)
                        .fold(0, |a, e| a | 1 << e.1);
                    let mut d: Vec<u32> = c
                        .iter()
                        .filter(|e| e.1 >= b)
                        .map(|e| 100 + e.1 - b)
                        .collect();
                    d.sort();
                    d.dedup();
                    d.insert(0, cue);
                    d
                }
                None => {
                    let mut d: Vec<u32> = c.iter().map(|e| e.1).collect();
                    d.sort();
                    d.dedup();
                    d
                }
            };
            (t0, desc)
        })
        .collect()
}

/// Longest common subsequence of two cluster sequences: matched (ours, ref) start ticks.
fn lcs(a: &[(f64, Vec<u32>)], b: &[(f64, Vec<u32>)]) -> Vec<(f64, f64)> {
    let (n, m) = (a.len(), b.len());
    let mut dp = vec![vec![0u32; m + 1]; n + 1];
    for i in (0..n).rev() {
        for j in (0..m).rev() {
            dp[i][j] = if a[i].1 == b[j].1 {
                dp[i + 1][j + 1] + 1
            } else {
                dp[i + 1][j].max(dp[i][j + 1])
            };
        }
    }
    let (mut i, mut j, mut out) = (0, 0, Vec::new());
    while i < n && j < m {
        if a[i].1 == b[j].1 {
            out.push((a[i].0, b[j].0));
            i += 1;
            j += 1;
        } else if dp[i + 1][j] >= dp[i][j + 1] {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}

/// Structural comparison: returns (matched clusters, ours, reference).
fn structure(
    ours: &[Vec<f64>],
    refs: &[Vec<f64>],
    gap: f64,
    cue_bits: Option<u32>,
    label: &str,
) -> (usize, usize, usize) {
    let a = clusters(ours, gap, cue_bits);
    let b = clusters(refs, gap, cue_bits);
    let m = lcs(&a, &b);
    let k = m.iter().map(|p| p.1).sum::<f64>() / m.iter().map(|p| p.0).sum::<f64>();
    let raw = m.iter().map(|p| (p.1 - p.0).abs()).sum::<f64>() / m.len() as f64;
    let dev: Vec<f64> = m.iter().map(|p| (p.1 - p.0 * k).abs()).collect();
    eprintln!(
        "{label}: operations (spike clusters) here {}, reference {}, in the same order {}; \
         start ticks |Δ| mean {raw:.1}; reference runs ×{k:.4} slower; after that scaling |Δ| mean {:.1} max {:.0}",
        a.len(),
        b.len(),
        m.len(),
        dev.iter().sum::<f64>() / dev.len() as f64,
        dev.iter().cloned().fold(0.0, f64::max)
    );
    (m.len(), a.len(), b.len())
}

fn check_experiment(name: &str) -> [(usize, usize, usize); 2] {
    let r = run(name);
    assert!(
        r.summary.goal_reached,
        "{name}: goal not reached: {:?}",
        r.summary
    );
    let (want, w, h) = parse_map(&reference(name, "final_map.txt"), "final_map").unwrap();
    assert_eq!(
        format_map(&r.final_map, w, h),
        reference(name, "final_map.txt"),
        "{name}: final map"
    );
    assert_eq!(r.final_map, want);

    let refw = parse_weights(&reference(name, "final_w.txt"), "final_w").unwrap();
    assert_eq!(r.weights.len(), refw.len());
    let mut exact = 0;
    for (a, b) in r.weights.iter().zip(&refw) {
        assert_eq!((a.0, a.1), (b.0, b.1));
        if a.2 == 6.0 {
            assert!(
                b.2 != 0.0,
                "{name}: weight {a:?} is 6.0 here but 0 in the reference"
            );
        }
        if a.2 == b.2 {
            exact += 1;
        } else {
            // docs/experiments.md#reference-data-formats: where the board saw a 3-tick learning gap (or 3 CA3cue spikes)
            // the old content kept ≈1.70 (or 6.0); the deterministic run leaves 0
            assert_eq!(
                a.2, 0.0,
                "{name}: unexpected weight difference {a:?} vs {b:?}"
            );
            assert!(b.2 == 6.0 || (b.2 - 1.7).abs() < 0.01, "{name}: {b:?}");
            eprintln!(
                "{name}: w[{}, {}] = {} here, {} in the reference",
                a.0, a.1, a.2, b.2
            );
        }
    }
    eprintln!("{name}: final_w exact matches {exact}/{}", refw.len());
    let want_exact = if name == "test4x4simple" { 124 } else { 277 };
    assert_eq!(exact, want_exact, "{name}: exact weight matches");

    let b = vocab::layout::cue_bits(w * h) as usize;
    let ol_ref = parse_nested(&reference(name, "out_mem_spikes.txt"), "mem").unwrap();
    let ppc_ref = parse_nested(&reference(name, "out_ppc_spikes.txt"), "ppc").unwrap();
    let ol = trains(&r, Population::Ol, b + 8);
    let ppc = trains(&r, Population::PpcOut, 4);
    compare(&ol, &ol_ref, &format!("{name} OL"));
    compare(&ppc, &ppc_ref, &format!("{name} PPC"));
    // same neurons fire at all
    for (i, (a, b)) in ol.iter().zip(&ol_ref).enumerate() {
        assert_eq!(
            a.is_empty(),
            b.is_empty(),
            "{name}: OL neuron {i} fires in only one run"
        );
    }
    let s_ol = structure(&ol, &ol_ref, 4.0, Some(b as u32), &format!("{name} OL"));
    let s_ppc = structure(&ppc, &ppc_ref, 2.0, None, &format!("{name} PPC"));
    assert_eq!(r.summary.counts.ppc_fallbacks, 0);
    assert_eq!(r.summary.counts.ppc_geometry_mismatches, 0);
    eprintln!("{name}: summary {:?}", r.summary);
    [s_ol, s_ppc]
}

#[test]
fn test4x4simple_matches_reference() {
    let [ol, ppc] = check_experiment("test4x4simple");
    // 88 OL operations on both sides; the one that differs is a learn where the board
    // saw a 3-tick gap (extra residual content spike)
    assert_eq!((ol.1, ol.2), (88, 88));
    assert!(ol.0 >= 87, "{ol:?}");
    assert_eq!(ppc, (14, 14, 14));
}

#[test]
fn test6x6simple_matches_reference() {
    let [ol, ppc] = check_experiment("test6x6simple");
    // differences are wall-clock artefacts of the recorded run (see the report / docs):
    // residual ≈1.70 contents firing on recall, cue bits split over two ticks
    assert_eq!((ol.1, ol.2), (213, 211));
    assert!(ol.0 >= 196, "{ol:?}");
    assert!(ppc.0 >= 31 && ppc.1 == 32 && ppc.2 == 34, "{ppc:?}");
}

#[test]
fn path_of_the_paper_6x6() {
    let r = run("test6x6simple");
    assert_eq!(&r.summary.path[..7], &[3, 4, 10, 11, 17, 18, 24]);
    assert_eq!(r.summary.counts.dead_ends, 1);
    assert_eq!(*r.summary.path.last().unwrap(), 36);
}

#[test]
fn shipped_worlds_match_reference_initial_maps() {
    for (name, exp) in [
        ("test4x4simple", "test4x4simple"),
        ("test6x6simple", "test6x6simple"),
        ("robotDemo", "robotDemo"),
    ] {
        let w = world(name);
        assert_eq!(
            format_map(&w.initial_map(), w.width, w.height),
            reference(exp, "initial_map.txt")
        );
    }
    assert_eq!(world("test4x4simple").obstacle_positions(), vec![11]);
    assert_eq!(world("robotDemo").obstacle_positions(), vec![11]);
    assert_eq!(
        world("test6x6simple").obstacle_positions(),
        vec![5, 12, 15, 23, 30, 34]
    );
}

/// docs/model.md#memory-sweep, docs/experiments.md#reference-data-formats: sweeping the reference weights gives the reference maps (robotDemo:
/// position 11 reads free — the demo's sensor once missed the obstacle).
#[test]
fn sweep_of_reference_weights() {
    for name in ["test4x4simple", "test6x6simple", "robotDemo"] {
        let w = parse_weights(&reference(name, "final_w.txt"), "final_w").unwrap();
        let (want, width, height) =
            parse_map(&reference(name, "final_map.txt"), "final_map").unwrap();
        for decoder in [experiment::Decoder::GateLevel, experiment::Decoder::Compact] {
            let (m, _) = experiment::core::sweep(width, height, decoder, &w).unwrap();
            if name == "robotDemo" {
                let mut want = want.clone();
                want[10] = 5;
                assert_eq!(m, want, "{name} {decoder:?}");
            } else {
                assert_eq!(m, want, "{name} {decoder:?}");
            }
        }
    }
}
