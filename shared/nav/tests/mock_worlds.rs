//! Controller logic against the functional mock core (no neurons).
use nav::controller::{Decision, IterationReport};
use nav::mock::MockCore;
use nav::sim::SimRobot;
use nav::*;
use std::path::PathBuf;

fn world(name: &str) -> World {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/worlds")
        .join(format!("{name}.toml"));
    World::load(&p).unwrap()
}

#[derive(Default)]
struct Rec {
    reports: Vec<IterationReport>,
    learns: Vec<(u32, u8, u64)>,
}
impl Observer for Rec {
    fn learn(&mut self, p: u32, k: u8, t: u64) {
        self.learns.push((p, k, t));
    }
    fn iteration(&mut self, r: &IterationReport, _cp: &Checkpoint) {
        self.reports.push(r.clone());
    }
}

fn run(w: &World, cfg: Config) -> (Summary, Rec, MockCore) {
    let mut core = MockCore::new(w.width, w.height);
    let mut robot = SimRobot::new(w);
    let mut rec = Rec::default();
    let mut c = Controller::new(Task::from_world(w), cfg);
    let s = c.run(&mut core, &mut robot, &mut rec).unwrap();
    (s, rec, core)
}

#[test]
fn six_by_six_path_matches_paper() {
    let w = world("test6x6simple");
    let (s, rec, core) = run(&w, Config::default());
    for r in &rec.reports {
        eprintln!("{:?}", r);
    }
    assert!(s.goal_reached);
    assert_eq!(&s.path[..7], &[3, 4, 10, 11, 17, 18, 24]);
    assert!(rec.reports.iter().any(|r| r.decision == Decision::DeadEnd));
    let mut m = vec![0u8; 36];
    for (p, k) in &core.map {
        m[*p as usize - 1] = *k;
    }
    eprintln!("{m:?}");
    assert_eq!(
        m,
        vec![
            0, 5, 4, 3, 6, 0, 0, 0, 5, 4, 3, 6, 0, 0, 6, 3, 3, 7, 0, 0, 5, 4, 6, 7, 0, 0, 5, 4, 3,
            6, 0, 0, 0, 6, 3, 2
        ]
    );
}

#[test]
fn four_by_four_map_matches_reference() {
    let w = world("test4x4simple");
    let (s, _rec, core) = run(&w, Config::default());
    assert!(s.goal_reached);
    let mut m = vec![0u8; 16];
    for (p, k) in &core.map {
        m[*p as usize - 1] = *k;
    }
    assert_eq!(m, vec![0, 5, 4, 5, 5, 4, 4, 5, 5, 4, 6, 0, 2, 3, 5, 0]);
}

#[test]
fn other_worlds() {
    for name in ["blocked6x6", "unreachable6x6", "deadends8x8", "robotDemo"] {
        let w = world(name);
        for sensing in [Sensing::World, Sensing::Scan] {
            let cfg = Config {
                sensing,
                ..Config::default()
            };
            let (s, rec, _core) = run(&w, cfg);
            eprintln!(
                "{name} {sensing:?}: reached {} unach {:?} iters {} path {:?}",
                s.goal_reached, s.reason, s.iterations, s.path
            );
            let _ = rec;
        }
    }
}
