//! `hipponav run --record FILE` (docs/recording.md): the in-process run, with every
//! message the multi-process run would put on the bus written to an MCAP file —
//! the same topics, types and batching (grants, reached, injected and output spikes
//! as the core service batches them, robot commands and replies, map updates, the
//! final weight snapshot), so `hipponav replay` treats both alike.
use experiment::core::{sweep, BrainCore};
use experiment::{RunOptions, RunResult, SimRobotIo};
use nav::record::Recorder;
use nav::{CoreIo, Heading, NavError, Observer, Reading, RobotIo, Spike, Task, World};
use protocol::{
    grant_flags, topics, CmdKind, FixedStr, FixedVec, Grant, MapUpdate, Population, Reached,
    ReplyKind, RobotCmd, RobotReply, SpikeBatch, WeightChunk, WEIGHT_CHUNK,
};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::Path;
use std::rc::Rc;

struct Rec {
    w: record::Writer,
    grant_seq: u64,
    cmd_seq: u64,
    update_seq: u64,
    batches: u64,
    last_tick: u64,
    err: Option<record::RecordError>,
}

impl Rec {
    fn put<T: serde::Serialize>(&mut self, suffix: &str, msg: &T) {
        if self.err.is_none() {
            if let Err(e) = self.w.write(suffix, record::now_ns(), msg) {
                self.err = Some(e);
            }
        }
    }
}

type Shared = Rc<RefCell<Rec>>;

struct RecCore {
    inner: BrainCore,
    rec: Shared,
}

impl CoreIo for RecCore {
    fn lockstep(&self) -> bool {
        self.inner.lockstep()
    }
    fn inject(&mut self, spikes: &[(u64, u32)]) -> Result<(), NavError> {
        let mut r = self.rec.borrow_mut();
        let mut i = 0;
        while i < spikes.len() {
            let t = spikes[i].0;
            let mut b = SpikeBatch::new(t, Population::Il);
            while i < spikes.len() && spikes[i].0 == t && !b.neurons.is_full() {
                let _ = b.neurons.push(spikes[i].1);
                i += 1;
            }
            r.put(topics::CORE_INJECT.suffix, &b);
        }
        drop(r);
        self.inner.inject(spikes)
    }

    fn run_until(&mut self, tick: u64, sink: &mut dyn FnMut(Spike)) -> Result<(), NavError> {
        let mut r = self.rec.borrow_mut();
        r.grant_seq += 1;
        let seq = r.grant_seq;
        r.put(
            topics::CORE_GRANT.suffix,
            &Grant {
                seq,
                until: tick,
                ..Default::default()
            },
        );
        let mut out = Vec::new();
        self.inner.run_until(tick, &mut |s| out.push(s))?;
        // The core service's batches, in its order.
        let _ = protocol::output_batches(
            &out,
            |s| (s.tick, s.pop, s.neuron),
            |t, pop, neurons| {
                let mut b = SpikeBatch::new(t, pop);
                b.neurons.extend_from_slice(neurons)?;
                r.put(topics::CORE_SPIKES.suffix, &b);
                r.batches += 1;
                Ok::<(), protocol::CapacityError>(())
            },
        );
        r.last_tick = tick;
        let batches = r.batches;
        r.put(
            topics::CORE_REACHED.suffix,
            &Reached {
                seq,
                tick,
                batches,
                max_late_us: 0,
            },
        );
        drop(r);
        for s in out {
            sink(s);
        }
        Ok(())
    }
}

struct RecRobot {
    inner: SimRobotIo,
    rec: Shared,
}

impl RecRobot {
    fn cmd(&mut self, kind: CmdKind, dir: Heading) -> u64 {
        let mut r = self.rec.borrow_mut();
        r.cmd_seq += 1;
        let seq = r.cmd_seq;
        r.put(
            topics::ROBOT_CMD.suffix,
            &RobotCmd {
                seq,
                kind: kind.code(),
                direction: dir.code(),
                ..Default::default()
            },
        );
        seq
    }
    fn reply(&mut self, seq: u64, kind: ReplyKind, readings: [u8; 3], detail: &str) {
        self.rec.borrow_mut().put(
            topics::ROBOT_REPLY.suffix,
            &RobotReply {
                seq,
                kind: kind.code(),
                readings,
                detail: FixedStr::truncated(detail),
                ..Default::default()
            },
        );
    }
}

impl RobotIo for RecRobot {
    fn scan(&mut self) -> Result<[Reading; 3], NavError> {
        let seq = self.cmd(CmdKind::Scan, Heading::Down);
        match self.inner.scan() {
            Ok(r) => {
                self.reply(seq, ReplyKind::Scan, r.map(|x| x.code()), "");
                Ok(r)
            }
            Err(e) => {
                self.reply(seq, ReplyKind::Error, [0; 3], &e.to_string());
                Err(e)
            }
        }
    }
    fn step(&mut self, dir: Heading) -> Result<(), NavError> {
        let seq = self.cmd(CmdKind::Move, dir);
        match self.inner.step(dir) {
            Ok(()) => {
                self.reply(seq, ReplyKind::MoveDone, [0; 3], "");
                Ok(())
            }
            Err(e) => {
                self.reply(seq, ReplyKind::Error, [0; 3], &e.to_string());
                Err(e)
            }
        }
    }
}

struct RecObs {
    inner: Recorder,
    rec: Shared,
}

impl Observer for RecObs {
    fn spike(&mut self, s: &Spike) {
        self.inner.spike(s)
    }
    fn learn(&mut self, p: u32, k: u8, tick: u64) {
        let mut r = self.rec.borrow_mut();
        r.update_seq += 1;
        let seq = r.update_seq;
        r.put(
            topics::MAP_UPDATE.suffix,
            &MapUpdate {
                seq,
                tick,
                position: p,
                state: k,
                ..Default::default()
            },
        );
        drop(r);
        self.inner.learn(p, k, tick)
    }
    fn moved(&mut self, from: u32, to: u32, dir: Heading, tick: u64) {
        self.inner.moved(from, to, dir, tick)
    }
    fn iteration(&mut self, r: &nav::controller::IterationReport, cp: &nav::Checkpoint) {
        self.inner.iteration(r, cp)
    }
}

/// A recording in progress; [`Recording::finish`] after the outputs are written.
pub struct Recording {
    w: record::Writer,
}

impl Recording {
    /// Attaches the run's result files from `out` and closes the file.
    pub fn finish(mut self, out: &Path) -> anyhow::Result<u64> {
        for (name, media) in [
            ("final_map.txt", "text/plain"),
            ("final_w.txt", "text/plain"),
            ("summary.json", "application/json"),
        ] {
            if let Ok(data) = std::fs::read(out.join(name)) {
                self.w.attach(name, media, &data)?;
            }
        }
        Ok(self.w.finish()?)
    }
}

fn metadata(
    world_path: &Path,
    opts: &RunOptions,
) -> anyhow::Result<Vec<(String, BTreeMap<String, String>)>> {
    let cfg = &opts.config;
    let timing = if cfg.timing == nav::Timing::physical() {
        "physical"
    } else if cfg.timing == nav::Timing::simulator() {
        "simulator"
    } else {
        anyhow::bail!(
            "--record: timing {:?} has no name a replay could use",
            cfg.timing
        )
    };
    let mut run = BTreeMap::from([
        ("clock".to_string(), "lockstep".to_string()),
        ("world".into(), world_path.display().to_string()),
        (
            "sensing".into(),
            match cfg.sensing {
                nav::Sensing::World => "world",
                nav::Sensing::Scan => "scan",
            }
            .into(),
        ),
        ("timing".into(), timing.into()),
        (
            "quirks".into(),
            match cfg.quirks {
                nav::Quirks::Paper => "paper",
                nav::Quirks::Corrected => "corrected",
            }
            .into(),
        ),
        ("decoder".into(), opts.decoder.name().into()),
    ]);
    if let Some(m) = cfg.max_iterations {
        run.insert("max-iterations".into(), m.to_string());
    }
    let text = std::fs::read_to_string(world_path)?;
    let cmdline: Vec<String> = std::env::args().collect();
    Ok(vec![
        (
            record::meta::HIPPONAV.into(),
            BTreeMap::from([
                ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
                (
                    "protocol_version".into(),
                    protocol::PROTOCOL_VERSION.to_string(),
                ),
                ("command_line".into(), cmdline.join(" ")),
                ("mode".into(), "run (in process)".into()),
                ("robot".into(), "r1".into()),
            ]),
        ),
        (
            record::meta::WORLD.into(),
            BTreeMap::from([
                ("path".to_string(), world_path.display().to_string()),
                ("toml".into(), text),
            ]),
        ),
        (record::meta::RUN.into(), run),
    ])
}

/// [`experiment::run_world`] in lockstep, recording into `file`.
pub fn run(
    world: &World,
    world_path: &Path,
    opts: &RunOptions,
    obs: Recorder,
    file: &Path,
) -> anyhow::Result<(RunResult, Recording)> {
    if opts.clock != experiment::ClockMode::Lockstep {
        anyhow::bail!("--record needs --clock lockstep (a real-time run does not replay exactly)");
    }
    let meta = metadata(world_path, opts)?;
    let w = record::Writer::create(file, "r1", &meta).map_err(runtime::exit::permanent)?;
    let rec: Shared = Rc::new(RefCell::new(Rec {
        w,
        grant_seq: 0,
        cmd_seq: 0,
        update_seq: 0,
        batches: 0,
        last_tick: 0,
        err: None,
    }));
    let mut core = RecCore {
        inner: BrainCore::new(world.width, world.height, opts.decoder)?,
        rec: rec.clone(),
    };
    if let Some(w) = &opts.memory {
        core.inner
            .0
            .set_ca3_weights(w)
            .map_err(|e| nav::NavError::Core(format!("loading the memory: {e}")))?;
    }
    let mut robot = RecRobot {
        inner: SimRobotIo::new(world),
        rec: rec.clone(),
    };
    let mut o = RecObs {
        inner: obs,
        rec: rec.clone(),
    };
    let mut ctl = experiment::wave::controller(Task::from_world(world), opts.config.clone())?;
    let summary = ctl.run(&mut core, &mut robot, &mut o)?;
    let weights = core.inner.ca3_weights();
    // The final snapshot, as the core publishes it (row-major [cue][content], f32).
    {
        let mut r = rec.borrow_mut();
        let cues = world.positions();
        let mut flat = vec![0f32; (cues * 8) as usize];
        for &(c, k, x) in &weights {
            if c < cues && k < 8 {
                flat[(c * 8 + k) as usize] = x as f32;
            }
        }
        let tick = r.last_tick;
        let chunks = flat.len().div_ceil(WEIGHT_CHUNK) as u32;
        r.grant_seq += 1;
        let seq = r.grant_seq;
        r.put(
            topics::CORE_GRANT.suffix,
            &Grant {
                seq,
                until: tick,
                flags: grant_flags::SNAPSHOT | grant_flags::FINISH,
                ..Default::default()
            },
        );
        for (j, w) in flat.chunks(WEIGHT_CHUNK).enumerate() {
            let msg = WeightChunk {
                snapshot: tick,
                tick,
                cues,
                contents: 8,
                offset: (j * WEIGHT_CHUNK) as u32,
                chunks,
                weights: FixedVec::from_slice(w).map_err(|e| anyhow::anyhow!("{e}"))?,
            };
            r.put(topics::CORE_WEIGHTS.suffix, &msg);
        }
    }
    let t = std::time::Instant::now();
    let final_map = sweep(world.width, world.height, opts.decoder, &weights)?.0;
    drop(core);
    drop(robot);
    let RecObs {
        inner: recorder,
        rec: obs_rec,
    } = o;
    drop(obs_rec);
    let r = Rc::try_unwrap(rec)
        .map_err(|_| anyhow::anyhow!("recording still shared"))?
        .into_inner();
    if let Some(e) = r.err {
        return Err(e.into());
    }
    Ok((
        RunResult {
            summary,
            final_map,
            weights,
            recorder,
            sweep_s: t.elapsed().as_secs_f64(),
            lateness: None,
        },
        Recording { w: r.w },
    ))
}
