//! The 4×4 experiment (docs/experiments.md#the-three-experiments test4x4simple) closed-loop through the SpiNNaker
//! path: nav's controller → spinnaker_link::link (EIEIO injection in SDP, SCP IP tag, live
//! output, database handshake on loopback UDP) → the emulated board running
//! brain::Brain in granted (lockstep) pacing. The memory sweep of the board's final
//! weights must equal reference/test4x4simple/final_map.txt.
use board::{BoardConfig, BrainNetwork, Pacing};
use eieio::notify::Listener;
use nav::controller::{Config, Controller, CoreIo, NavError, NoObserver, Population, Spike, Task};
use spinnaker_link::link::{self, Clock, LinkConfig};
use std::net::Ipv4Addr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use spinnaker_link::chan::{channel_io, LinkEvent as Ev};

/// The controller's side of the link: injections and grants out, spikes + reached in.
struct LinkCore {
    inject: mpsc::Sender<(u64, Vec<u32>)>,
    grant: mpsc::Sender<(u64, u64)>,
    out: mpsc::Receiver<Ev>,
    seq: u64,
}

impl CoreIo for LinkCore {
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError> {
        let mut by_tick = std::collections::BTreeMap::<u64, Vec<u32>>::new();
        for &(t, n) in spikes {
            by_tick.entry(t).or_default().push(n);
        }
        for (t, ns) in by_tick {
            self.inject
                .send((t, ns))
                .map_err(|e| NavError::Core(e.to_string()))?;
        }
        Ok(())
    }
    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        self.seq += 1;
        self.grant
            .send((self.seq, tick))
            .map_err(|e| NavError::Core(e.to_string()))?;
        loop {
            match self.out.recv_timeout(Duration::from_secs(30)) {
                Ok(Ev::Spikes(t, p, ns)) => {
                    let pop = Population::from_code(p).unwrap_or(Population::PpcOut);
                    for n in ns {
                        sink(Spike {
                            tick: t,
                            pop,
                            neuron: n,
                        });
                    }
                }
                Ok(Ev::Reached(s, _)) if s == self.seq => return Ok(()),
                Ok(Ev::Reached(..)) => {}
                Err(e) => {
                    return Err(NavError::Core(format!(
                        "link: no reached for grant {} (tick {tick}): {e}",
                        self.seq
                    )))
                }
            }
        }
    }
}

#[test]
fn test4x4simple_through_spinnaker_link_and_board_side() {
    let world =
        nav::World::load(&system_tests::repo_root().join("launch/worlds/test4x4simple.toml"))
            .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut listener = Listener::bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let pid = std::process::id();
    let ip = Ipv4Addr::new(127, 10 + (pid % 200) as u8, (pid / 200 % 250) as u8, 44);
    let mut cfg = BoardConfig::new(
        ip,
        listener.local_addr().unwrap(),
        dir.path().join("input_output_database.sqlite3"),
    );
    cfg.pacing = Pacing::Granted;
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let (w, h) = (world.width, world.height);
    let board = std::thread::spawn(move || {
        let brain = brain::Brain::new(&brain::BrainConfig {
            width: w,
            height: h,
            decoder: brain::Decoder::GateLevel,
        })
        .unwrap();
        let mut net = BrainNetwork { brain };
        let stats = board::run(&mut net, &cfg, &s2).unwrap();
        (stats, net.brain.ca3_weights())
    });
    let (mut io, ends) = channel_io();
    let (it, gt, or) = (ends.inject, ends.grant, ends.events);
    let lstop = Arc::new(AtomicBool::new(false));
    let l2 = lstop.clone();
    let linkt = std::thread::spawn(move || {
        let c = LinkConfig {
            clock: Clock::Granted,
            once: true,
            notify_timeout: Some(Duration::from_secs(30)),
            ..Default::default()
        };
        link::run_with(&c, &mut listener, &mut io, &l2)
    });
    let mut core = LinkCore {
        inject: it,
        grant: gt,
        out: or,
        seq: 0,
    };
    let mut robot = experiment::SimRobotIo::new(&world);
    let summary = Controller::new(Task::from_world(&world), Config::default())
        .run(&mut core, &mut robot, &mut NoObserver)
        .unwrap();
    assert!(summary.goal_reached, "{summary:?}");
    stop.store(true, Ordering::Relaxed);
    let (stats, weights) = board.join().unwrap();
    assert_eq!(stats.bad_datagrams, 0);
    let ls = linkt.join().unwrap().unwrap();
    assert_eq!(ls.unknown_keys + ls.bad_datagrams, 0);
    let (map, _) = experiment::core::sweep(w, h, brain::Decoder::GateLevel, &weights).unwrap();
    let rows: Vec<Vec<u8>> = map.chunks(w as usize).map(|r| r.to_vec()).collect();
    let reference = std::fs::read_to_string(system_tests::reference_file(
        "test4x4simple",
        "final_map.txt",
    ))
    .unwrap();
    let want: Vec<Vec<u8>> = serde_json::from_str(reference.trim()).unwrap();
    assert_eq!(rows, want, "final map through the SpiNNaker path");
    println!("link stats: {ls:?}\nboard stats: {stats:?}");
    let _ = lstop;
}
