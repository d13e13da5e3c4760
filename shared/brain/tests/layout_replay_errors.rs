//! Layout coding, ops schedules, replay input errors and the Python float format.
use brain::{replay, Layout};

#[test]
fn layout_coding() {
    let l = Layout::new(6, 6);
    assert_eq!(l.cue_bits, 6);
    assert_eq!(
        (l.il_size(), l.ol_size(), l.search(), l.content(2)),
        (15, 14, 14, 8)
    );
    assert_eq!(l.cue_neurons(37 - 1), vec![2, 5]);
    assert_eq!(l.decode_cue(&[2, 5, 9]), 36);
    assert_eq!(Layout::new(4, 4).cue_bits, 5);
    assert_eq!(Layout::new(256, 256).cue_bits, 17);
    assert_eq!(Layout::new(2, 2).cue_bits, 3);
    assert!(brain::layout(0, 5).is_err());
    assert!(brain::layout(1, 1).is_err());
}

#[test]
fn ops_schedules() {
    let l = Layout::new(4, 4);
    let v = l.learn(100, 6, 5);
    assert_eq!(
        v,
        vec![
            (100, 1),
            (100, 2),
            (100, 10),
            (101, 1),
            (101, 2),
            (101, 10),
            (102, 1),
            (102, 2),
            (102, 10)
        ]
    );
    assert_eq!(l.recall(7, 6), vec![(7, 1), (7, 2)]);
    let (r, next) = l.reinforced_learn(100, 6, 5);
    assert_eq!(next, 163);
    assert_eq!(&r[9..], &[(133, 1), (133, 2)]);
}

#[test]
fn replay_rejects_bad_input_with_position() {
    let l = Layout::new(4, 4);
    let e = replay::replay_text(&l, "[[1.0, 2.0], [3.0 x]]", "f.txt")
        .unwrap_err()
        .to_string();
    assert!(e.contains("f.txt") && e.contains("byte 18"), "{e}");
    let e = replay::replay_text(&l, "[[1.0]]", "f.txt")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("expected 13 spike lists") && e.contains("found 1"),
        "{e}"
    );
    let mut lists = vec!["[]".to_string(); 13];
    lists[0] = "[10.5]".into();
    let e = replay::replay_text(&l, &format!("[{}]", lists.join(", ")), "f.txt")
        .unwrap_err()
        .to_string();
    assert!(e.contains("OL neuron 0") && e.contains("10.5"), "{e}");
    lists[0] = "[10.0]".into();
    lists[4] = "[10.0]".into(); // bits 0 and 4 -> position 17 > 16
    let e = replay::replay_text(&l, &format!("[{}]", lists.join(", ")), "f.txt")
        .unwrap_err()
        .to_string();
    assert!(e.contains("position 17"), "{e}");
    assert!(replay::parse_spike_lists("[[1.0]] junk", "x").is_err());
    assert_eq!(
        replay::parse_spike_lists(" [ [ ], [1, 2.5] ]\n", "x").unwrap(),
        vec![vec![], vec![1.0, 2.5]]
    );
}

#[test]
fn python_float_repr() {
    for (x, s) in [
        (0.0, "0.0"),
        (6.0, "6.0"),
        (1.69921875, "1.69921875"),
        (1.6953125, "1.6953125"),
        (0.1, "0.1"),
        (3.0517578125e-05, "3.0517578125e-05"),
        (1e16, "1e+16"),
    ] {
        assert_eq!(replay::py_float(x), s);
    }
    assert_eq!(
        replay::format_weights(&[(0, 0, 0.0), (0, 1, 6.0)]),
        "[[0, 0, 0.0], [0, 1, 6.0]]"
    );
}
