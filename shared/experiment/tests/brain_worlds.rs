//! Closed-loop runs with the real spiking core on other worlds, determinism,
//! checkpoint/resume, sensing modes.
use experiment::core::BrainCore;
use experiment::SimRobotIo;
use experiment::{run_world, Decoder, RunOptions, RunResult};
use nav::controller::Checkpoint;
use nav::mock::MockCore;
use nav::output::{format_map, format_spike_lists, format_spikes_csv, format_weights};
use nav::realtime::Realtime;
use nav::record::Recorder;
use nav::*;
use std::path::PathBuf;
use vocab::state;

fn world(name: &str) -> World {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/worlds")
        .join(format!("{name}.toml"));
    World::load(&p).unwrap()
}

fn run_opts(w: &World, opts: &RunOptions) -> RunResult {
    run_world(w, opts, Recorder::default()).unwrap()
}

/// Every learned state agrees with the world, and so does the swept map.
fn assert_consistent(w: &World, r: &RunResult) {
    for &(p, k, t) in &r.recorder.learns {
        let obst = w.is_obstacle(w.cell(p));
        assert_eq!(
            k == state::OBSTACLE,
            obst,
            "{}: learned state {k} at position {p} (tick {t}) contradicts the world",
            w.name
        );
    }
    for (i, &k) in r.final_map.iter().enumerate() {
        let obst = w.obstacles[i];
        if k != state::UNEXPLORED {
            assert_eq!(
                k == state::OBSTACLE,
                obst,
                "{}: swept state {k} at {}",
                w.name,
                i + 1
            );
        }
    }
    assert_eq!(r.summary.counts.ppc_geometry_mismatches, 0, "{}", w.name);
}

#[test]
fn other_worlds_closed_loop() {
    for (name, reachable) in [
        ("blocked6x6", true),
        ("deadends8x8", true),
        ("unreachable6x6", false),
    ] {
        let w = world(name);
        assert_eq!(w.goal_reachable(), reachable);
        for sensing in [Sensing::World, Sensing::Scan] {
            let opts = RunOptions {
                config: Config {
                    sensing,
                    ..Config::default()
                },
                ..RunOptions::default()
            };
            let r = run_opts(&w, &opts);
            let s = &r.summary;
            eprintln!(
                "{name} {sensing:?}: reached {} reason {:?} iterations {} ticks {}",
                s.goal_reached, s.reason, s.iterations, s.ticks
            );
            assert_eq!(s.goal_reached, reachable, "{name} {sensing:?}: {s:?}");
            assert_eq!(s.unachievable, !reachable);
            assert_consistent(&w, &r);
        }
    }
}

#[test]
fn robot_demo_with_scan_sensing_and_physical_timing() {
    let w = world("robotDemo");
    let opts = RunOptions {
        config: Config {
            sensing: Sensing::Scan,
            timing: Timing::physical(),
            ..Config::default()
        },
        ..RunOptions::default()
    };
    let r = run_opts(&w, &opts);
    assert!(r.summary.goal_reached);
    // docs/experiments.md#reference-data-formats: accurate sensing + host rules give the 4×4 simulated map
    assert_eq!(
        format_map(&r.final_map, 4, 4),
        "[[0, 5, 4, 5], [5, 4, 4, 5], [5, 4, 6, 0], [2, 3, 5, 0]]"
    );
    assert!(
        r.summary.ticks > 50_000,
        "physical waits make it a ~60 s run"
    );
    assert_consistent(&w, &r);
}

#[test]
fn large_world_compact_decoder() {
    let w = world("gen64x64");
    let opts = RunOptions {
        decoder: Decoder::Compact,
        ..RunOptions::default()
    };
    let r = run_world(
        &w,
        &opts,
        Recorder {
            skip_il: true,
            ..Recorder::default()
        },
    )
    .unwrap();
    assert!(r.summary.goal_reached, "{:?}", r.summary.reason);
    assert_consistent(&w, &r);
}

fn outputs(r: &RunResult, b: u32) -> Vec<String> {
    vec![
        format_map(&r.final_map, 6, 6),
        format_weights(&r.weights),
        format_spike_lists(&r.recorder.spikes, Population::Ol, b + 8),
        format_spike_lists(&r.recorder.spikes, Population::PpcOut, 4),
        format_spikes_csv(&r.recorder.spikes),
        serde_json::to_string(&r.summary.path).unwrap(),
    ]
}

#[test]
fn deterministic() {
    let w = world("test6x6simple");
    let a = run_opts(&w, &RunOptions::default());
    let b = run_opts(&w, &RunOptions::default());
    assert_eq!(outputs(&a, 6), outputs(&b, 6));
    assert_eq!(a.summary.ticks, b.summary.ticks);
}

/// Stop after `k` iterations, serialise the checkpoint, drop the controller, resume a
/// new one on the same core and robot: identical to the uninterrupted run.
#[test]
fn resume_from_checkpoint_is_bit_identical() {
    let w = world("test6x6simple");
    let full = run_opts(&w, &RunOptions::default());
    for k in [1u64, 7, 14] {
        let mut core = BrainCore::new(w.width, w.height, Decoder::GateLevel).unwrap();
        let mut robot = SimRobotIo::new(&w);
        let mut rec = Recorder::default();
        let mut c = Controller::new(Task::from_world(&w), Config::default());
        while c.checkpoint().iteration < k || !c.checkpoint().initialised {
            c.step(&mut core, &mut robot, &mut rec).unwrap();
        }
        let json = serde_json::to_string(c.checkpoint()).unwrap();
        drop(c);
        let cp: Checkpoint = serde_json::from_str(&json).unwrap();
        let mut c2 = Controller::resume(Config::default(), cp);
        let s = c2.run(&mut core, &mut robot, &mut rec).unwrap();
        assert_eq!(s.path, full.summary.path);
        assert_eq!(s.ticks, full.summary.ticks);
        assert_eq!(core.ca3_weights(), full.weights, "resume after {k}");
        assert_eq!(rec.spikes, full.recorder.spikes);
    }
}

/// A core that logs what the controller asks of it; `lockstep: false` makes the
/// controller grant every operation on its own (as for a paced core).
struct Counted {
    core: BrainCore,
    lockstep: bool,
    injects: Vec<(u64, u32)>,
    grants: Vec<u64>,
}

impl CoreIo for Counted {
    fn inject(&mut self, s: &[(u64, u32)]) -> Result<(), NavError> {
        self.injects.extend_from_slice(s);
        self.core.inject(s)
    }
    fn run_until(&mut self, t: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        self.grants.push(t);
        self.core.run_until(t, sink)
    }
    fn lockstep(&self) -> bool {
        self.lockstep
    }
}

/// Lockstep grants only when spikes are needed (a recall window, the end of a
/// step): a quarter of the round trips, and the same injections, spikes, learns,
/// decisions and weights as one grant per operation.
#[test]
fn coalesced_grants_change_nothing_but_their_number() {
    for name in ["test6x6simple", "deadends8x8"] {
        let w = world(name);
        let run = |lockstep: bool| {
            let mut core = Counted {
                core: BrainCore::new(w.width, w.height, Decoder::GateLevel).unwrap(),
                lockstep,
                injects: vec![],
                grants: vec![],
            };
            let mut rec = Recorder::default();
            let mut robot = SimRobotIo::new(&w);
            let mut c = Controller::new(Task::from_world(&w), Config::default());
            let mut ends = vec![];
            while !c.done() {
                c.step(&mut core, &mut robot, &mut rec).unwrap();
                // After every step the core is exactly at the controller's clock.
                assert_eq!(c.ungranted(), None);
                ends.push(c.checkpoint().tick);
            }
            (c.summary(), rec, core, ends)
        };
        let (sa, ra, ca, ea) = run(false);
        let (sb, rb, cb, eb) = run(true);
        assert!(sa.goal_reached == w.goal_reachable(), "{name}");
        assert_eq!(sa.path, sb.path, "{name}");
        assert_eq!(sa.counts, sb.counts, "{name}");
        assert_eq!(ea, eb, "{name}: step boundaries");
        assert_eq!(ca.injects, cb.injects, "{name}: injections");
        assert_eq!(ra.spikes, rb.spikes, "{name}: spikes");
        assert_eq!(ra.learns, rb.learns, "{name}: learns");
        assert_eq!(ra.moves, rb.moves, "{name}: moves");
        assert_eq!(
            ca.core.ca3_weights(),
            cb.core.ca3_weights(),
            "{name}: weights"
        );
        // Every step ends on a grant in both; within a step lockstep grants once
        // per recall window and once at its end.
        let steps = ea.len();
        assert!(
            cb.grants.len() <= 2 * steps,
            "{name}: {} grants in {steps} steps",
            cb.grants.len()
        );
        assert!(
            ca.grants.len() > 3 * cb.grants.len(),
            "{name}: {} grants per operation, {} coalesced",
            ca.grants.len(),
            cb.grants.len()
        );
        eprintln!(
            "{name}: {} grants per operation, {} coalesced, {steps} steps",
            ca.grants.len(),
            cb.grants.len()
        );
    }
}

#[test]
fn realtime_pacing_gives_the_same_spikes() {
    // a short mock run paced in real time (≈0.2 s) equals the lockstep one
    let w = World::parse("grid = \"S.\\n.G\"", "tiny", "tiny").unwrap();
    let mut a = Recorder::default();
    let mut b = Recorder::default();
    let sa = Controller::new(Task::from_world(&w), Config::default())
        .run(&mut MockCore::new(2, 2), &mut SimRobotIo::new(&w), &mut a)
        .unwrap();
    let mut rt = Realtime::new(MockCore::new(2, 2));
    let sb = Controller::new(Task::from_world(&w), Config::default())
        .run(&mut rt, &mut SimRobotIo::new(&w), &mut b)
        .unwrap();
    assert!(sa.goal_reached);
    assert_eq!(sa.path, sb.path);
    assert_eq!(a.spikes, b.spikes);
    assert!(sb.wall_s >= sb.ticks as f64 / 1000.0 * 0.99);
    // Every tick's start is measured once (ticks 0 .. the clock at the end).
    assert_eq!(rt.lateness.count(), sb.ticks);
}

#[test]
fn corrected_quirks_still_reach_the_goal() {
    for name in ["test4x4simple", "test6x6simple", "blocked6x6"] {
        let w = world(name);
        for sensing in [Sensing::World, Sensing::Scan] {
            let opts = RunOptions {
                config: Config {
                    sensing,
                    quirks: Quirks::Corrected,
                    ..Config::default()
                },
                ..RunOptions::default()
            };
            let r = run_opts(&w, &opts);
            assert!(r.summary.goal_reached, "{name} {sensing:?}");
            assert_consistent(&w, &r);
        }
    }
}
