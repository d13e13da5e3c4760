//! One experiment end to end in one process: brain + controller + simulated robot,
//! then the memory sweep.
use crate::core::{sweep, BrainCore};
use crate::robot::SimRobotIo;
use brain::Decoder;
use nav::realtime::Realtime;
use nav::record::Recorder;
use nav::{Config, CoreIo, NavError, Summary, Task};
use vocab::World;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ClockMode {
    #[default]
    Lockstep,
    Realtime,
}

pub struct RunOptions {
    pub config: Config,
    pub decoder: Decoder,
    pub clock: ClockMode,
    /// Skip the final sweep (benchmarks of the loop alone).
    pub sweep: bool,
    /// A learned memory loaded into the core before the run (`--memory`; CA3
    /// weights as in final_w.txt, checked with `wave::check_memory`).
    pub memory: Option<Vec<(u32, u32, f64)>>,
}

impl Default for RunOptions {
    fn default() -> RunOptions {
        RunOptions {
            config: Config::default(),
            decoder: Decoder::GateLevel,
            clock: ClockMode::Lockstep,
            sweep: true,
            memory: None,
        }
    }
}

pub struct RunResult {
    pub summary: Summary,
    /// Swept map (docs/model.md#memory-sweep); empty if the sweep was skipped.
    pub final_map: Vec<u8>,
    pub weights: Vec<(u32, u32, f64)>,
    pub recorder: Recorder,
    /// Wall seconds of the sweep.
    pub sweep_s: f64,
    /// Real-time clock: lateness of the tick starts, µs (None in lockstep).
    pub lateness: Option<clock::Lateness>,
}

/// Run `world`; `rec` collects spikes/reports (pass `Recorder::default()`).
pub fn run_world(
    world: &World,
    opts: &RunOptions,
    mut rec: Recorder,
) -> Result<RunResult, NavError> {
    let mut brain = BrainCore::new(world.width, world.height, opts.decoder)?;
    if let Some(w) = &opts.memory {
        brain
            .0
            .set_ca3_weights(w)
            .map_err(|e| NavError::Core(format!("loading the memory: {e}")))?;
    }
    let mut robot = SimRobotIo::new(world);
    let mut ctl = crate::wave::controller(Task::from_world(world), opts.config.clone())?;
    let (summary, weights, lateness) = match opts.clock {
        ClockMode::Lockstep => {
            let mut b = brain;
            let s = ctl.run(&mut b as &mut dyn CoreIo, &mut robot, &mut rec)?;
            (s, b.ca3_weights(), None)
        }
        ClockMode::Realtime => {
            let mut rt = Realtime::new(brain);
            let s = ctl.run(&mut rt, &mut robot, &mut rec)?;
            (s, rt.inner.ca3_weights(), Some(rt.lateness))
        }
    };
    let t = std::time::Instant::now();
    let final_map = if opts.sweep {
        sweep(world.width, world.height, opts.decoder, &weights)?.0
    } else {
        Vec::new()
    };
    Ok(RunResult {
        summary,
        final_map,
        weights,
        recorder: rec,
        sweep_s: t.elapsed().as_secs_f64(),
        lateness,
    })
}
