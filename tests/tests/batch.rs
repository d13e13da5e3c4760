//! `hipponav batch` (docs/batch.md): generated worlds run in parallel, one CSV and
//! one JSON row per world, a summary and a plot; each row agrees with a single
//! `hipponav run` of the same world file.
use std::process::{Command, Stdio};
use system_tests::{bin, read_json, repo, text};

fn hipponav(args: &[&str]) -> std::process::Output {
    Command::new(bin("hipponav"))
        .args(args)
        .current_dir(repo())
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .output()
        .expect("spawning hipponav")
}

#[test]
fn batch_of_generated_worlds_matches_single_runs() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("b");
    let o = hipponav(&[
        "batch",
        "--generate",
        "6",
        "--size",
        "6x6..12x12",
        "--density",
        "20",
        "--seed",
        "3",
        "--jobs",
        "2",
        "--planner",
        "paper,wavefront",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout:\n{so}\nstderr:\n{se}");
    // Progress on stderr, one line per finished world; the summary table on stdout.
    assert_eq!(
        se.lines().filter(|l| l.contains("/12]")).count(),
        12,
        "{se}"
    );
    assert!(so.starts_with("planner   worlds reached"), "{so}");
    for p in ["paper ", "wavefront "] {
        assert!(
            so.lines().any(|l| l.starts_with(p) && l.contains(" 6 ")),
            "{so}"
        );
    }

    let csv = std::fs::read_to_string(out.join("batch.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 13, "{csv}");
    assert!(lines[0].starts_with(
        "world,file,planner,width,height,outcome,iterations,ticks,path_length,shortest"
    ));
    let jsonl = std::fs::read_to_string(out.join("batch.jsonl")).unwrap();
    let rows: Vec<serde_json::Value> = jsonl
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 12);
    let png = std::fs::read(out.join("path_vs_shortest.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let summary = read_json(&out.join("summary.json"));
    assert!(summary["planners"]["paper"]["worlds"] == 6);
    assert!(summary["planners"]["wavefront"]["worlds"] == 6);

    let mut sizes = std::collections::BTreeSet::new();
    for (row, line) in rows.iter().zip(&lines[1..]) {
        let name = row["world"].as_str().unwrap();
        assert!(
            line.starts_with(&format!("{name},")),
            "CSV and JSON rows in the same order"
        );
        let planner = row["planner"].as_str().unwrap();
        sizes.insert(row["width"].as_u64().unwrap());
        let shortest = row["shortest"]
            .as_u64()
            .expect("generated worlds are solvable");
        if row["outcome"] == "reached" {
            assert!(row["path_length"].as_u64().unwrap() >= shortest, "{row}");
        }
        // The same world on its own.
        let file = row["file"].as_str().unwrap();
        let single = d.path().join(format!("single-{planner}-{name}"));
        let o = hipponav(&[
            "run",
            "--world",
            file,
            "--planner",
            planner,
            "--out",
            single.to_str().unwrap(),
            "-q",
            "--no-spikes",
        ]);
        let s = read_json(&single.join("summary.json"));
        let outcome = if s["goal_reached"] == true {
            "reached"
        } else if s["unachievable"] == true {
            "unachievable"
        } else {
            "failed"
        };
        assert_eq!(row["outcome"], outcome, "{name}: {:?}", text(&o));
        assert_eq!(row["iterations"], s["iterations"], "{name}");
        assert_eq!(row["ticks"], s["ticks"], "{name}");
    }
    assert_eq!(rows.iter().filter(|r| r["planner"] == "paper").count(), 6);
    assert_eq!(sizes.len(), 6, "sizes spread over 6x6..12x12: {sizes:?}");
    // The wavefront planner reaches the goal on every (solvable) generated world.
    assert!(rows
        .iter()
        .filter(|r| r["planner"] == "wavefront")
        .all(|r| r["outcome"] == "reached"));
}

#[test]
fn batch_refuses_bad_input_naming_it() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("b");
    let o = hipponav(&[
        "batch",
        "--generate",
        "2",
        "--size",
        "16x16..6x6",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(78));
    assert!(
        text(&o).1.contains("--size: `16x16..6x6`"),
        "{:?}",
        text(&o)
    );
    let bad = d.path().join("bad.toml");
    std::fs::write(&bad, "grid = \"\"\"\nS.x\n..G\n\"\"\"\n").unwrap();
    let o = hipponav(&[
        "batch",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(78));
    assert!(
        text(&o).1.contains("bad.toml: line 2, column 3"),
        "{:?}",
        text(&o)
    );
}
