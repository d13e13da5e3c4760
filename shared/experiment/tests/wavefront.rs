//! The spiking wavefront planner (docs/wavefront.md) closed loop on the real
//! spiking core: random worlds, a second run on the first run's memory, dynamic
//! events, bad input.
use experiment::{run_world, Decoder, RunOptions, RunResult};
use nav::controller::Unachievable;
use nav::record::Recorder;
use nav::*;
use std::collections::VecDeque;
use std::path::PathBuf;
use vocab::{state, Grid};

fn kit_world(name: &str) -> World {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/worlds")
        .join(format!("{name}.toml"));
    World::load(&p).unwrap()
}

fn opts(memory: Option<Vec<(u32, u32, f64)>>) -> RunOptions {
    RunOptions {
        config: Config {
            planner: Planner::Wavefront,
            ..Config::default()
        },
        // The fastest core: same memory semantics (tests in brain check the decoders agree).
        decoder: Decoder::Compact,
        memory,
        ..RunOptions::default()
    }
}

fn run(w: &World, memory: Option<Vec<(u32, u32, f64)>>) -> RunResult {
    run_world(
        w,
        &opts(memory),
        Recorder {
            skip_il: true,
            ..Recorder::default()
        },
    )
    .unwrap_or_else(|e| panic!("{}: {e}", w.name))
}

/// Breadth-first shortest path length start → goal over the cells `map` holds as
/// traversable (anything stored but obstacle).
fn bfs_known(w: &World, map: &[u8]) -> Option<usize> {
    let g = w.grid();
    let ok = |c: Cell| {
        let k = map[(g.pos(c) - 1) as usize];
        k != state::UNEXPLORED && k != state::OBSTACLE
    };
    let mut dist = vec![usize::MAX; map.len()];
    dist[(g.pos(w.start) - 1) as usize] = 0;
    let mut q = VecDeque::from([w.start]);
    while let Some(c) = q.pop_front() {
        let d = dist[(g.pos(c) - 1) as usize];
        if c == w.goal {
            return Some(d);
        }
        for h in Heading::ALL {
            if let Some(n) = g.neighbour(c, h) {
                let i = (g.pos(n) - 1) as usize;
                if ok(n) && dist[i] == usize::MAX {
                    dist[i] = d + 1;
                    q.push_back(n);
                }
            }
        }
    }
    None
}

/// The path is a chain of neighbouring free cells from start to goal.
fn assert_valid_path(w: &World, r: &RunResult) {
    let s = &r.summary;
    assert!(s.goal_reached, "{}: {:?}", w.name, s.reason);
    assert_eq!(s.path.first(), Some(&w.pos(w.start)));
    assert_eq!(s.path.last(), Some(&w.pos(w.goal)));
    for p in s.path.windows(2) {
        let (a, b) = (w.cell(p[0]), w.cell(p[1]));
        assert_eq!(Grid::manhattan(a, b), 1, "{}: jump {p:?}", w.name);
    }
}

/// Every learned state agrees with the world (static worlds).
fn assert_learns_true(w: &World, r: &RunResult) {
    for &(p, k, t) in &r.recorder.learns {
        assert_eq!(
            k == state::OBSTACLE,
            w.is_obstacle(w.cell(p)),
            "{}: learned {k} at {p} (tick {t})",
            w.name
        );
    }
}

#[test]
fn kit_worlds_reach_the_goal_or_say_no_path() {
    for name in [
        "test4x4simple",
        "test6x6simple",
        "blocked6x6",
        "deadends8x8",
        "unreachable6x6",
    ] {
        let w = kit_world(name);
        let r = run(&w, None);
        assert_learns_true(&w, &r);
        if w.goal_reachable() {
            assert_valid_path(&w, &r);
        } else {
            assert!(r.summary.unachievable, "{name}");
            assert_eq!(r.summary.reason, Some(Unachievable::NoPath), "{name}");
        }
        // The mirror the planner gated with is what the memory holds: the final sweep
        // agrees with every learn.
        let learned = r.recorder.learned_map(w.positions());
        for (i, (&m, &l)) in r.final_map.iter().zip(&learned).enumerate() {
            if l != 0 {
                assert_eq!(m, l, "{name}: position {}", i + 1);
            }
        }
    }
}

/// The acceptance run of docs/wavefront.md#tests: 200 random solvable worlds of
/// 6×6..16×16; the first run reaches the goal, the second run with the first run's
/// memory follows a breadth-first shortest path of the known map.
#[test]
fn random_worlds_reach_the_goal_and_reuse_the_memory() {
    let t0 = std::time::Instant::now();
    let mut worlds = 0;
    let mut learns_second = 0u64;
    for i in 0..200u64 {
        let side_w = 6 + (i % 11) as u32;
        let side_h = 6 + ((i * 7 + 3) % 11) as u32;
        let density = 10 + (i % 4) as u32 * 8; // 10, 18, 26, 34 %
        let w = World::generate(side_w, side_h, density, 1000 + i);
        assert!(w.goal_reachable());
        let first = run(&w, None);
        assert_valid_path(&w, &first);
        assert_learns_true(&w, &first);
        let known = bfs_known(&w, &first.final_map)
            .unwrap_or_else(|| panic!("{}: the first run left no known path", w.name));
        let second = run(&w, Some(first.weights.clone()));
        assert_valid_path(&w, &second);
        assert_eq!(
            second.summary.path.len() - 1,
            known,
            "{}: second run path {:?} is not a shortest path of the known map",
            w.name,
            second.summary.path
        );
        // Planned over the known map only: one wave, no replans.
        assert_eq!(second.summary.counts.waves, 1, "{}", w.name);
        learns_second += second.recorder.learns.len() as u64;
        worlds += 1;
    }
    assert_eq!(worlds, 200);
    eprintln!(
        "200 worlds × 2 runs in {:.1} s; second runs learned {learns_second} cells in all (cells next to the known path the first run never saw)",
        t0.elapsed().as_secs_f64()
    );
}

fn with_events(grid: &str, events: &str) -> World {
    World::parse(
        &format!("name = \"dyn\"\nheading = \"down\"\ngrid = \"\"\"\n{grid}\"\"\"\n{events}"),
        "dyn.toml",
        "dyn",
    )
    .unwrap()
}

fn ev(iteration: u64, x: u32, y: u32, becomes: &str) -> String {
    format!("[[events]]\niteration = {iteration}\ncell = [{x}, {y}]\nbecomes = \"{becomes}\"\n")
}

#[test]
fn events_blocking_the_plan_cause_a_replan() {
    // S at (0,0), G at (4,4); the straight plan runs down column 0 then along row 4.
    // At iteration 2 (0,3) closes: the planner learns it when it sees it and goes round.
    let grid = "S....\n.....\n.....\n.....\n....G\n";
    let w = with_events(grid, &ev(2, 0, 3, "obstacle"));
    let r = run(&w, None);
    assert_valid_path(&w, &r);
    assert!(!r.summary.path.contains(&w.pos((0, 3))));
    assert_eq!(
        r.summary.path.len() - 1,
        8,
        "still a shortest path: {:?}",
        r.summary.path
    );
    assert!(r
        .recorder
        .learns
        .iter()
        .any(|&(p, k, _)| p == w.pos((0, 3)) && k == state::OBSTACLE));

    // A wall closes the only corridor mid-run: no path, reported unachievable.
    let grid = "S.#..\n..#..\n.....\n..#..\n..#.G\n";
    let w = with_events(grid, &ev(2, 2, 2, "obstacle"));
    let r = run(&w, None);
    assert!(!r.summary.goal_reached);
    assert_eq!(r.summary.reason, Some(Unachievable::NoPath));

    // A cell that opens later: the wall at (2,2) is closed at first... and the planner
    // finds the door once it is open and seen.
    let grid = "S.#..\n..#..\n..#..\n..#..\n..#.G\n";
    let w = with_events(grid, &ev(1, 2, 4, "free"));
    assert!(!w.goal_reachable(), "closed at the start");
    let r = run(&w, None);
    assert_valid_path(&w, &r);
    assert!(r.summary.path.contains(&w.pos((2, 4))));
}

#[test]
fn memory_of_another_grid_is_an_error() {
    let w6 = kit_world("test6x6simple");
    let first = run(&w6, None);
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("final_w.txt");
    std::fs::write(&f, nav::output::format_weights(&first.weights)).unwrap();
    let w4 = kit_world("test4x4simple");
    let e = experiment::wave::load_memory(&f, w4.width, w4.height).unwrap_err();
    assert!(e.contains("final_w.txt"), "{e}");
    assert!(e.contains("288 weights for 36 positions"), "{e}");
    assert!(e.contains("4×4 world needs 128"), "{e}");
    // The right size loads and reproduces the weights.
    let w = experiment::wave::load_memory(&f, 6, 6).unwrap();
    assert_eq!(w, first.weights);
    std::fs::write(&f, "[[0, 9, 6.0]]").unwrap();
    assert!(experiment::wave::load_memory(&f, 6, 6).is_err());
}

/// What the paper's controller does with events (docs/wavefront.md#dynamic-worlds):
/// an obstacle appearing off its path is avoided; one appearing on the step it has
/// already chosen is not re-sensed, the robot refuses the move and the run fails
/// with a robot error instead of a wrong result.
#[test]
fn paper_controller_with_events() {
    let paper = |w: &World| {
        run_world(
            w,
            &RunOptions {
                decoder: Decoder::Compact,
                ..RunOptions::default()
            },
            Recorder::default(),
        )
    };
    let grid = "S....\n.....\n.....\n.....\n....G\n";
    // Iteration 1 at (0,0) picks (1,0) (down and right tie; right is recalled last).
    let w = with_events(grid, &ev(2, 1, 0, "obstacle"));
    let e = paper(&w)
        .err()
        .expect("the chosen step turned into an obstacle");
    assert!(
        e.to_string().contains("blocked by an obstacle at (1, 0)"),
        "{e}"
    );
    // An obstacle far from its path changes nothing.
    let w = with_events(grid, &ev(2, 0, 4, "obstacle"));
    let r = paper(&w).unwrap();
    assert!(r.summary.goal_reached);
}
