//! The navigation controller (global planner), docs/controller.md#navigation-controller, in lockstep with the core
//! (docs/architecture.md#clock-protocol). It talks to the spiking core only through injected spikes and observed
//! output spikes ([`CoreIo`]) and to the robot through [`RobotIo`].
//!
//! Paper-compatible behaviour is the default ([`Quirks::Paper`]);
//! [`Quirks::Corrected`] changes exactly two things, both marked in the code:
//! the initial "last chosen free cell" m is none instead of cell (0,0), and in
//! [`Sensing::Scan`] the right/left replies use directions d−1 / d+1 wrapped modulo 4.
//!
//! This file holds the controller and its public face; `types` the data it works
//! on (configuration, task, checkpoint, reports, the I/O traits); `steps` the
//! algorithm, one method per step of docs/controller.md.
mod steps;
mod types;
mod wave;

use std::collections::HashSet;
pub use types::*;
use vocab::{state, Layout};
pub use vocab::{Population, Reading};

pub struct Controller {
    cfg: Config,
    layout: Layout,
    st: Checkpoint,
    on_path: HashSet<u32>,
    known_obst: HashSet<u32>,
    /// The wavefront network (only with [`Planner::Wavefront`]; see [`Controller::with_wave`]).
    wave: Option<Box<dyn WaveIo>>,
    /// The core has been asked to simulate every tick before this one; `st.tick`
    /// may be ahead in lockstep (see `simulate_until`).
    granted: u64,
    /// The open recall window: spikes from its first tick on are collected.
    window: Option<Window>,
}

/// Spikes of a neighbour-recall window.
#[derive(Default)]
pub(crate) struct Window {
    /// First tick of the window; spikes before it belong to earlier steps granted
    /// in the same round trip.
    from: u64,
    ol: Vec<(u64, u32)>,
    ppc: Vec<(u64, u32)>,
}

impl Window {
    fn starting(tick: u64) -> Window {
        Window {
            from: tick,
            ..Window::default()
        }
    }

    fn take(&mut self, s: &Spike) {
        if s.tick < self.from {
            return;
        }
        match s.pop {
            Population::Ol => self.ol.push((s.tick, s.neuron)),
            Population::PpcOut => self.ppc.push((s.tick, s.neuron)),
            _ => {}
        }
    }
}

impl Controller {
    pub fn new(task: Task, cfg: Config) -> Controller {
        let m = match cfg.quirks {
            // Quirk of the original: m starts as cell (0,0), so (0,0) is never learned
            // as a neighbour until another cell is picked.
            Quirks::Paper => Some((0, 0)),
            Quirks::Corrected => None,
        };
        let st = Checkpoint {
            task,
            iteration: 0,
            tick: cfg.timing.start_tick,
            c: task.start,
            l: Some(task.start),
            d: task.heading,
            body: task.heading,
            path: vec![task.pos(task.start)],
            backtracking: false,
            next_found: false,
            goal_next: false,
            crossroad_next: false,
            finish: false,
            unachievable: None,
            n: None,
            m,
            repeats: 0,
            known_obstacles: Vec::new(),
            counts: Counts::default(),
            initialised: false,
            wave: None,
        };
        Controller::resume(cfg, st)
    }

    /// Continue from a checkpoint (e.g. after a planner restart). The core must be at
    /// the checkpoint's tick with the weights it had then.
    pub fn resume(cfg: Config, cp: Checkpoint) -> Controller {
        let layout = Layout::new(cp.task.width, cp.task.height);
        Controller {
            on_path: cp.path.iter().copied().collect(),
            known_obst: cp.known_obstacles.iter().copied().collect(),
            cfg,
            layout,
            granted: cp.tick,
            st: cp,
            wave: None,
            window: None,
        }
    }

    /// Give the wavefront planner its network ([`Planner::Wavefront`] needs one; the
    /// network holds no run state, so a resumed controller may get a fresh one).
    pub fn with_wave(mut self, wave: Box<dyn WaveIo>) -> Controller {
        self.wave = Some(wave);
        self
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }
    pub fn checkpoint(&self) -> &Checkpoint {
        &self.st
    }
    pub fn layout(&self) -> Layout {
        self.layout
    }
    pub fn done(&self) -> bool {
        self.st.finish || self.st.unachievable.is_some()
    }
    fn max_iterations(&self) -> u64 {
        self.cfg
            .max_iterations
            .unwrap_or(16 * self.layout.positions() as u64 + 64)
    }

    /// Run to the end (goal or unachievable).
    pub fn run(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
    ) -> Result<Summary, NavError> {
        let t0 = std::time::Instant::now();
        while !self.done() {
            self.step(core, robot, obs)?;
        }
        let mut s = self.summary();
        s.wall_s = t0.elapsed().as_secs_f64();
        Ok(s)
    }

    pub fn summary(&self) -> Summary {
        let st = &self.st;
        Summary {
            goal_reached: st.finish && st.c == st.task.goal,
            unachievable: st.unachievable.is_some(),
            reason: st.unachievable.clone(),
            iterations: st.iteration,
            path: st.path.clone(),
            ticks: st.tick,
            wall_s: 0.0,
            final_cell: st.task.pos(st.c),
            counts: st.counts.clone(),
        }
    }

    /// One unit of work: the start/goal learns first, then one docs/controller.md#navigation-controller iteration.
    /// On return the core has simulated up to the checkpoint's tick.
    pub fn step(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
    ) -> Result<(), NavError> {
        self.step_deferred(core, robot, obs)?;
        self.flush(core, obs)?;
        robot.settle()
    }

    /// [`Controller::step`], except that in lockstep the step's last ticks may be
    /// left to grant ([`Controller::ungranted`]) and the last move to confirm
    /// ([`RobotIo::settle`]): a caller that grants them itself, in the same round
    /// trip as its checkpoint, saves one, and the robot moves meanwhile.
    pub fn step_deferred(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
    ) -> Result<(), NavError> {
        if self.done() {
            return Ok(());
        }
        if self.cfg.planner == Planner::Wavefront {
            return self.wave_step(core, robot, obs);
        }
        if !self.st.initialised {
            let task = self.st.task;
            self.learn(core, obs, task.pos(task.start), state::START)?;
            self.learn(core, obs, task.pos(task.goal), state::GOAL)?;
            self.st.initialised = true;
            return Ok(());
        }
        self.iteration(core, robot, obs)
    }

    /// The last tick the core still has to simulate for the controller's clock to
    /// hold, if any (lockstep, after [`Controller::step_deferred`]).
    pub fn ungranted(&self) -> Option<u64> {
        (self.st.tick > self.granted).then(|| self.st.tick - 1)
    }

    /// The caller had the core simulate through [`Controller::ungranted`] and gave
    /// the spikes to the observer.
    pub fn granted(&mut self) {
        self.granted = self.granted.max(self.st.tick);
    }

    /// Grant what the clock is ahead of the core by, in one `run_until`: every spike
    /// goes to the observer, and those of an open recall window into it too.
    pub fn flush(&mut self, core: &mut dyn CoreIo, obs: &mut dyn Observer) -> Result<(), NavError> {
        if let Some(last) = self.ungranted() {
            let win = &mut self.window;
            core.run_until(last, &mut |s: Spike| {
                obs.spike(&s);
                if let Some(w) = win.as_mut() {
                    w.take(&s);
                }
            })?;
            self.granted = self.st.tick;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vocab::Heading;
    use Reading::{Free, Obstacle, Wall};

    #[test]
    fn scan_maps_right_front_left_of_the_body() {
        let r = [Free, Obstacle, Wall]; // right, front, left
        let at = |body| scan_by_direction(body, r);
        // Codes: up 0, left 1, down 2, right 3; right/front/left = body −1, body, body +1.
        assert_eq!(
            at(Heading::Down),
            [None, Some(Free), Some(Obstacle), Some(Wall)]
        );
        assert_eq!(
            at(Heading::Up),
            [Some(Obstacle), Some(Wall), None, Some(Free)]
        );
        assert_eq!(
            at(Heading::Left),
            [Some(Free), Some(Obstacle), Some(Wall), None]
        );
        assert_eq!(
            at(Heading::Right),
            [Some(Wall), None, Some(Free), Some(Obstacle)]
        );
        // Nothing behind the body, and the front is the body's own direction.
        for h in Heading::ALL {
            assert_eq!(at(h)[h.reverse().code() as usize], None);
            assert_eq!(at(h)[h.code() as usize], Some(Obstacle));
        }
    }
}
