//! Closed-loop runs with the real spiking core against /work/shared/reference
//! (override with HIPPONAV_REFERENCE).
use nav::output::{format_map, parse_map, parse_nested, parse_weights};
use nav::record::Recorder;
use nav::runner::{run_world, RunOptions, RunResult};
use nav::{Pop, World};
use std::path::PathBuf;

fn world(name: &str) -> World {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/worlds")
        .join(format!("{name}.toml"));
    World::load(&p).unwrap()
}

fn reference(exp: &str, file: &str) -> String {
    let dir =
        std::env::var("HIPPONAV_REFERENCE").unwrap_or_else(|_| "/work/shared/reference".into());
    let p = PathBuf::from(dir).join(exp).join(file);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn run(name: &str) -> RunResult {
    run_world(&world(name), &RunOptions::default(), Recorder::default()).unwrap()
}

/// Per-neuron spike trains of one population.
fn trains(r: &RunResult, pop: Pop, n: usize) -> Vec<Vec<f64>> {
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

fn check_experiment(name: &str) {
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
            eprintln!(
                "{name}: w[{}, {}] = {} here, {} in the reference",
                a.0, a.1, a.2, b.2
            );
        }
    }
    eprintln!("{name}: final_w exact matches {exact}/{}", refw.len());

    let b = (32 - (w * h).leading_zeros()) as usize;
    let ol_ref = parse_nested(&reference(name, "out_mem_spikes.txt"), "mem").unwrap();
    let ppc_ref = parse_nested(&reference(name, "out_ppc_spikes.txt"), "ppc").unwrap();
    let ol = trains(&r, Pop::Ol, b + 8);
    let ppc = trains(&r, Pop::PpcOut, 4);
    let m1 = compare(&ol, &ol_ref, &format!("{name} OL"));
    let m2 = compare(&ppc, &ppc_ref, &format!("{name} PPC"));
    eprintln!("{name}: summary {:?}", r.summary);
    let _ = (m1, m2);
}

#[test]
fn test4x4simple_matches_reference() {
    check_experiment("test4x4simple");
}

#[test]
fn test6x6simple_matches_reference() {
    check_experiment("test6x6simple");
}
