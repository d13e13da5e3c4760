//! Planner + spiking-core + map-store + a simulated robot, each on its own thread over
//! the in-memory hub: the multi-service run must give byte-identical result files to
//! the in-process `experiment::run_world`, and the map-store must match the reference.
use brain::{Brain, BrainConfig, Decoder};
use bus::{Bus, MemHub};
use global_planner::planner::{self, Options};
use map_store::service::{MapStore, Options as StoreOptions};
use nav::World;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;
use store::{Store, Sync};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn world_file(name: &str) -> PathBuf {
    repo().join(format!("launch/worlds/{name}.toml"))
}

/// robot-sim's own service logic (robot::service) on a thread.
fn robot(bus: Bus, w: &Path, stop: Arc<AtomicBool>) -> JoinHandle<()> {
    let world = vocab::World::load(w).unwrap();
    std::thread::spawn(move || {
        let cfg = robot::sim::SimConfig {
            move_delay: Duration::ZERO,
            scan_delay: Duration::ZERO,
        };
        let mut core = robot::service::Core::new(robot::service::SimBackend::new(
            robot::sim::SimRobot::new(world, cfg),
        ));
        let opts = robot::service::ServeOptions {
            service: "robot-sim".into(),
            detail: "test".into(),
            heartbeat: Duration::from_secs(1),
        };
        robot::service::serve(&bus, &mut core, &opts, &stop).unwrap();
    })
}

struct System {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    store: JoinHandle<MapStore>,
}

impl System {
    /// Wait for the map-store to finish, then stop the rest.
    fn join(self) -> MapStore {
        let ms = self.store.join().unwrap();
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads {
            t.join().unwrap();
        }
        ms
    }
}

/// The planner on `hub` until the run ends.
fn plan(hub: &MemHub, w: &World, opts: &Options) -> anyhow::Result<planner::Outcome> {
    planner::run(
        &Bus::in_memory("r1", hub),
        nav::Task::from_world(w),
        opts,
        &AtomicBool::new(false),
    )
}

fn start(hub: &MemHub, w: &World, world_file: &Path, db: &Path, out: &Path) -> System {
    let stop = Arc::new(AtomicBool::new(false));
    let brain = Brain::new(&BrainConfig {
        width: w.width,
        height: w.height,
        decoder: Decoder::GateLevel,
    })
    .unwrap();
    // A journal beside the database, so a planner that resumes can rewind the core
    // to its checkpoint (as spiking-core --journal does under the launcher).
    let cfg = BrainConfig {
        width: w.width,
        height: w.height,
        decoder: Decoder::GateLevel,
    };
    let journal = spiking_core::Journal::create(
        &db.with_extension("journal"),
        &spiking_core::journal::header(w.width, w.height, "gate"),
        false,
    )
    .unwrap();
    let mut core = spiking_core::Core::open(&Bus::in_memory("r1", hub), brain, Default::default())
        .unwrap()
        .with_journal(journal, Box::new(move || Ok(Brain::new(&cfg)?)));
    let s = stop.clone();
    let core_t = std::thread::spawn(move || core.run(&s).unwrap());
    let mut ms = MapStore::open(
        &Bus::in_memory("r1", hub),
        Store::open(db, Sync::Normal).unwrap(),
        w.clone(),
        StoreOptions {
            out: out.to_path_buf(),
            decoder: Decoder::GateLevel,
            record_spikes: true,
            exit_when_done: true,
            lockstep: true,
            initial_map: None,
            awaiting_replay: false,
        },
    )
    .unwrap();
    let s = stop.clone();
    let store = std::thread::spawn(move || {
        ms.run(&s).unwrap();
        ms
    });
    let robot_t = robot(Bus::in_memory("r1", hub), world_file, stop.clone());
    System {
        stop,
        threads: vec![core_t, robot_t],
        store,
    }
}

#[test]
fn six_by_six_matches_in_process_run_and_reference() {
    let wf = world_file("test6x6simple");
    let w = World::load(&wf).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (db, out) = (dir.path().join("map.db"), dir.path().join("out"));
    let hub = MemHub::new();
    let sys = start(&hub, &w, &wf, &db, &out);
    let opts = Options {
        store: Some(db.clone()),
        ..Options::default()
    };
    let outcome = plan(&hub, &w, &opts).unwrap();
    assert!(outcome.summary.goal_reached);
    let ms = sys.join();
    let fin = ms.finished.clone().expect("map-store wrote outputs");
    let reference =
        std::fs::read_to_string(repo().join("tests/data/reference/test6x6simple/final_map.txt"))
            .unwrap();
    let got_map = std::fs::read_to_string(out.join("final_map.txt")).unwrap();
    assert_eq!(got_map, reference);
    // Byte-identical to the in-process run.
    let r = experiment::run_world(
        &w,
        &experiment::RunOptions::default(),
        nav::record::Recorder::default(),
    )
    .unwrap();
    assert_eq!(
        got_map,
        nav::output::format_map(&r.final_map, w.width, w.height)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("final_w.txt")).unwrap(),
        nav::output::format_weights(&r.weights)
    );
    assert_eq!(fin.final_map, r.final_map);
    assert_eq!(outcome.summary.path, r.summary.path);
    assert_eq!(outcome.summary.ticks, r.summary.ticks);
    // Every learn reached the store exactly once.
    assert_eq!(ms.store.update_count().unwrap(), r.summary.counts.learns);
    // Resends (map_resends, robot_resends) are not asserted: they depend on how
    // loaded the machine is (500 ms ack timeout), and are harmless by design.
    // One robot command per scan and per move, not counting re-sends: no turns or
    // resets besides (robot-sim scans relative to its body like the firmware; the
    // controller maps the readings).
    assert!(r.summary.counts.dead_ends >= 1, "the world has a dead end");
    assert_eq!(
        outcome.robot_requests,
        r.summary.counts.scans + r.summary.counts.moves
    );
}

#[test]
fn interrupted_planner_resumes_from_the_map_store_checkpoint() {
    let wf = world_file("test6x6simple");
    let w = World::load(&wf).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (db, out) = (dir.path().join("map.db"), dir.path().join("out"));
    let hub = MemHub::new();
    let sys = start(&hub, &w, &wf, &db, &out);
    let task = nav::Task::from_world(&w);
    let first = Options {
        store: Some(db.clone()),
        stop_after: Some(10),
        ..Options::default()
    };
    let e = planner::run(
        &Bus::in_memory("r1", &hub),
        task,
        &first,
        &AtomicBool::new(false),
    )
    .unwrap_err();
    assert_eq!(
        e.downcast_ref::<planner::Interrupted>(),
        Some(&planner::Interrupted { iteration: 10 })
    );
    // A new planner (fresh process state) on the same store picks up at iteration 10.
    let again = Options {
        store: Some(db.clone()),
        ..Options::default()
    };
    let outcome = planner::run(
        &Bus::in_memory("r1", &hub),
        task,
        &again,
        &AtomicBool::new(false),
    )
    .unwrap();
    assert_eq!(outcome.resumed_from, Some(10));
    assert!(outcome.summary.goal_reached);
    let ms = sys.join();
    // The core was exactly at the checkpoint's tick, so the run is bit-identical.
    let r = experiment::run_world(
        &w,
        &experiment::RunOptions::default(),
        nav::record::Recorder::default(),
    )
    .unwrap();
    assert_eq!(outcome.summary.path, r.summary.path);
    assert_eq!(
        std::fs::read_to_string(out.join("final_map.txt")).unwrap(),
        nav::output::format_map(&r.final_map, w.width, w.height)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("final_w.txt")).unwrap(),
        nav::output::format_weights(&r.weights)
    );
    // Update seqs continued: every learn stored once, no gaps or reuse.
    let ups = ms.store.updates().unwrap();
    assert_eq!(ups.len() as u64, r.summary.counts.learns);
    assert!(ups.iter().enumerate().all(|(i, u)| u.0 == i as u64 + 1));
}

/// The other simulator worlds, including an unreachable goal (reported, not an error).
#[test]
fn other_worlds_match_the_in_process_run() {
    for name in [
        "test4x4simple",
        "unreachable6x6",
        "blocked6x6",
        "deadends8x8",
    ] {
        let wf = world_file(name);
        let w = World::load(&wf).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (db, out) = (dir.path().join("map.db"), dir.path().join("out"));
        let hub = MemHub::new();
        let sys = start(&hub, &w, &wf, &db, &out);
        let opts = Options {
            store: Some(db.clone()),
            ..Options::default()
        };
        let outcome = plan(&hub, &w, &opts).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        let _ms = sys.join();
        let r = experiment::run_world(
            &w,
            &experiment::RunOptions::default(),
            nav::record::Recorder::default(),
        )
        .unwrap();
        assert_eq!(
            outcome.summary.goal_reached, r.summary.goal_reached,
            "{name}"
        );
        assert_eq!(
            outcome.summary.unachievable, r.summary.unachievable,
            "{name}"
        );
        assert_eq!(outcome.summary.path, r.summary.path, "{name}");
        let got = std::fs::read_to_string(out.join("final_map.txt")).unwrap();
        assert_eq!(
            got,
            nav::output::format_map(&r.final_map, w.width, w.height),
            "{name}"
        );
        let got_w = std::fs::read_to_string(out.join("final_w.txt")).unwrap();
        assert_eq!(got_w, nav::output::format_weights(&r.weights), "{name}");
        if name == "test4x4simple" {
            let reference = std::fs::read_to_string(
                repo().join("tests/data/reference/test4x4simple/final_map.txt"),
            )
            .unwrap();
            assert_eq!(got, reference);
        }
    }
}

/// Checkpoint grants sent ahead (the default) and waited for give the same
/// run: the same core journal (every injection on its side of each mark), the
/// same checkpoints in the store (each with the map updates of its own
/// iteration boundary, though published later) and the same outputs.
#[test]
fn checkpoints_sent_ahead_change_nothing_but_the_timing() {
    let wf = world_file("test6x6simple");
    let w = World::load(&wf).unwrap();
    let run = |overlap: bool| {
        let dir = tempfile::tempdir().unwrap();
        let (db, out) = (dir.path().join("map.db"), dir.path().join("out"));
        let hub = MemHub::new();
        let sys = start(&hub, &w, &wf, &db, &out);
        let opts = Options {
            store: Some(db.clone()),
            overlap_checkpoints: overlap,
            ..Options::default()
        };
        let outcome = plan(&hub, &w, &opts).unwrap();
        let ms = sys.join();
        let cps: Vec<_> = (1..=ms.store.max_checkpoint_seq().unwrap())
            .map(|s| {
                let c = ms
                    .store
                    .checkpoint(s)
                    .unwrap()
                    .expect("no gaps in checkpoint seqs");
                (c.iteration, c.tick, c.last_update, c.json)
            })
            .collect();
        let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap();
        let files = [
            "final_map.txt",
            "final_w.txt",
            "out_mem_spikes.txt",
            "out_ppc_spikes.txt",
        ]
        .map(read);
        let journal = std::fs::read_to_string(db.with_extension("journal")).unwrap();
        (
            outcome.summary.path,
            outcome.robot_requests,
            cps,
            files,
            journal,
        )
    };
    let ahead = run(true);
    let waited = run(false);
    assert_eq!(ahead.0, waited.0, "path");
    assert_eq!(
        ahead.1, waited.1,
        "robot requests: no scan sent ahead in vain"
    );
    assert!(ahead.2.len() > 20, "a checkpoint per iteration");
    assert_eq!(ahead.2, waited.2, "checkpoints in the store");
    assert_eq!(ahead.3, waited.3, "outputs");
    assert_eq!(ahead.4, waited.4, "core journal");
}
