//! STDP replay of the reference runs reproduces final_w.txt exactly (docs/experiments.md#reference-data-formats).
use brain::{replay, Layout};
use std::path::PathBuf;

fn reference(exp: &str, file: &str) -> String {
    let p: PathBuf = [
        env!("CARGO_MANIFEST_DIR"),
        "../../tests/data/reference",
        exp,
        file,
    ]
    .iter()
    .collect();
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn check(exp: &str, w: u32, h: u32) {
    let l = Layout::new(w, h);
    let got = replay::replay_text(&l, &reference(exp, "out_mem_spikes.txt"), exp).unwrap();
    let want_text = reference(exp, "final_w.txt");
    let want = replay::parse_weights(&want_text, "final_w.txt").unwrap();
    assert_eq!(got.len(), want.len());
    let mut bad = Vec::new();
    for (g, x) in got.iter().zip(&want) {
        assert_eq!((g.0, g.1), (x.0, x.1));
        if g.2.to_bits() != x.2.to_bits() {
            bad.push((g.0, g.1, g.2, x.2));
        }
    }
    assert!(
        bad.is_empty(),
        "{exp}: {} mismatches (cue, content, got, want): {bad:?}",
        bad.len()
    );
    assert_eq!(
        replay::format_weights(&got),
        want_text.trim_end(),
        "{exp}: text format"
    );
}

#[test]
fn replay_test4x4simple() {
    check("test4x4simple", 4, 4);
}
#[test]
fn replay_test6x6simple() {
    check("test6x6simple", 6, 6);
}
#[test]
fn replay_robot_demo() {
    check("robotDemo", 4, 4);
}
