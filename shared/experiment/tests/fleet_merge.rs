//! The joint spiking memory of several robots (docs/fleet.md), in process: each
//! robot explores the same world from its own start, the merge assembles one memory
//! whose sweep is the union of their maps under the documented rule.
use experiment::fleet::{check_own_sweep, combine, known, merge, RobotMemory};
use experiment::{run_world, RunOptions};
use nav::record::Recorder;
use vocab::World;

const WORLD: &str = r#"name = "fleet8"
grid = """
S...#...
.##.#.#.
.#......
.#.###.#
...#....
.#...##.
.#.#....
...#...G
"""
[starts]
r2 = [7, 0]
r3 = [0, 7]
"#;

fn robot(w: &World, id: &str) -> RobotMemory {
    let wr = w.for_robot(id).unwrap();
    let r = run_world(&wr, &RunOptions::default(), Recorder::default()).unwrap();
    assert!(r.summary.goal_reached, "{id} did not reach the goal");
    RobotMemory {
        name: id.into(),
        width: w.width,
        height: w.height,
        map: r.final_map,
        weights: r.weights,
    }
}

#[test]
fn joint_memory_sweeps_to_the_union_of_the_robots_maps() {
    let w = World::parse(WORLD, "fleet8.toml", "fleet8").unwrap();
    let robots: Vec<RobotMemory> = w.robot_ids().iter().map(|id| robot(&w, id)).collect();
    for r in &robots {
        check_own_sweep(r, Default::default()).unwrap();
    }
    let j = merge(&robots, Default::default()).unwrap();
    assert_eq!(j.swept, j.map, "the joint memory's sweep is the joint map");
    for i in 0..j.map.len() {
        let want = robots.iter().fold(0, |a, r| combine(a, r.map[i]));
        assert_eq!(j.map[i], want, "position {}", i + 1);
        // Union: a cell any robot knows is known jointly.
        assert_eq!(j.map[i] != 0, robots.iter().any(|r| r.map[i] != 0));
    }
    let most = robots.iter().map(|r| known(&r.map)).max().unwrap();
    assert!(
        known(&j.map) > most,
        "three starts explore more than any one robot"
    );
    // The robots started in different corners: they disagree somewhere (start vs
    // step at least), and the conflicts list says how each was resolved.
    assert!(!j.conflicts.is_empty());
    for c in &j.conflicts {
        assert_eq!(c.joint, j.map[c.position as usize - 1]);
    }
    // Merging one robot gives its own memory back.
    let one = merge(&robots[..1], Default::default()).unwrap();
    assert_eq!(one.map, robots[0].map);
}

#[test]
fn memories_of_different_grids_are_refused_naming_the_robot() {
    let a = RobotMemory {
        name: "runs/a".into(),
        width: 2,
        height: 2,
        map: vec![1, 5, 0, 2],
        weights: vec![],
    };
    let b = RobotMemory {
        name: "runs/b".into(),
        width: 3,
        height: 2,
        map: vec![0; 6],
        weights: vec![],
    };
    let e = merge(&[a, b], Default::default()).unwrap_err();
    assert_eq!(
        e,
        "runs/b: grid is 3×2, but runs/a is 2×2: memories of different grids cannot be merged"
    );
    assert!(merge(&[], Default::default()).is_err());
}
