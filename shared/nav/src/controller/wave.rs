//! The wavefront planner (docs/wavefront.md#the-planner): the memory holds the map,
//! the spiking wavefront network ([`WaveIo`]) turns it into distances to the goal,
//! the robot steps to the neighbour whose neuron fired first.
//!
//! * Start: a recall sweep of the memory (the map another run may have left in it,
//!   `--memory`) gives the known state of every cell; start and goal are learned
//!   only if the memory does not already hold them.
//! * Each iteration: scan; learn what the scan shows that the memory does not hold
//!   yet (a new cell, or a changed one); replan if there is no plan or a cell of
//!   the plan is now an obstacle; one move.
//! * A plan is a wave over the known traversable cells; if it does not reach the
//!   robot, a second wave over every cell not known as an obstacle (unexplored
//!   cells optimistic: this is how the planner explores). If neither reaches the
//!   robot, the goal is unreachable ([`Unachievable::NoPath`]).
use super::steps::{Begin, Recalled};
use super::*;
use std::collections::BTreeMap;
use vocab::{Cell, Heading};

/// States a robot can stand on: everything the memory stores except obstacle.
fn traversable(k: u8) -> bool {
    k != state::UNEXPLORED && k != state::OBSTACLE
}

impl Controller {
    fn ws(&mut self) -> &mut WaveState {
        self.st.wave.get_or_insert_with(WaveState::default)
    }

    fn known(&self, c: Cell) -> u8 {
        let p = self.st.task.pos(c);
        self.st
            .wave
            .as_ref()
            .and_then(|w| w.known.get(p as usize - 1).copied())
            .unwrap_or(state::UNEXPLORED)
    }

    /// Reinforced learn of `k` at `c`, mirrored into the known map.
    fn wave_learn(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
        c: Cell,
        k: u8,
    ) -> Result<(), NavError> {
        self.learn_cell(core, obs, c, k)?;
        let p = self.st.task.pos(c);
        self.ws().known[p as usize - 1] = k;
        Ok(())
    }

    /// One unit of work of the wavefront planner: the start (sweep + learns), then
    /// one iteration.
    pub(super) fn wave_step(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
    ) -> Result<(), NavError> {
        if self.wave.is_none() {
            return Err(NavError::Core(
                "the wavefront planner has no wave network (Controller::with_wave)".into(),
            ));
        }
        if !self.st.initialised {
            let known = self.recall_sweep(core, obs)?;
            self.st.wave = Some(WaveState {
                known,
                ..WaveState::default()
            });
            let task = self.st.task;
            if self.known(task.start) == state::UNEXPLORED {
                self.wave_learn(core, obs, task.start, state::START)?;
            }
            if self.known(task.goal) != state::GOAL {
                self.wave_learn(core, obs, task.goal, state::GOAL)?;
            }
            self.st.initialised = true;
            return Ok(());
        }
        self.wave_iteration(core, robot, obs)
    }

    /// docs/model.md#memory-sweep on the running memory: recall every position, 10
    /// ticks apart, and decode what it holds.
    fn recall_sweep(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
    ) -> Result<Vec<u8>, NavError> {
        self.catch_up(core);
        let s = self.st.tick;
        self.window = Some(Window::starting(s));
        crate::sweep::sweep_chunks(self.layout, s, |inj, p, hi| {
            core.inject(inj)?;
            self.st.counts.recalls += (hi - p + 1) as u64;
            let end = s + crate::sweep::SWEEP_SPACING * hi as u64;
            self.simulate_until(core, obs, end)
        })?;
        self.flush(core, obs)?;
        let win = self.window.take().unwrap_or_default();
        let mut by_tick: BTreeMap<u64, Vec<u32>> = BTreeMap::new();
        for (t, id) in win.ol {
            by_tick.entry(t).or_default().push(id);
        }
        Ok(crate::sweep::decode_sweep(self.layout, &by_tick))
    }

    /// Scan and learn what differs from the memory; returns (free, obstacles) learned.
    fn wave_sense(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
    ) -> Result<(Vec<Cell>, Vec<Cell>), NavError> {
        let readings = robot.scan()?;
        self.st.counts.scans += 1;
        if self.cfg.timing.scan_wait > 0 {
            self.wait(core, obs, self.cfg.timing.scan_wait)?;
        }
        let task = self.st.task;
        let by_dir = scan_by_direction(self.st.body, readings);
        let (mut free, mut obst) = (Vec::new(), Vec::new());
        for i in Heading::ALL {
            let (Some(q), Some(r)) = (task.neighbour(self.st.c, i), by_dir[i.code() as usize])
            else {
                continue;
            };
            let k = self.known(q);
            if r != Reading::Free {
                if k != state::OBSTACLE {
                    self.wave_learn(core, obs, q, state::OBSTACLE)?;
                    obst.push(q);
                }
            } else if !traversable(k) {
                // The goal is never an obstacle (world files refuse it), so it is
                // always known as goal; every other newly seen free cell is "free".
                self.wave_learn(core, obs, q, state::FREE)?;
                free.push(q);
            }
        }
        self.wait(core, obs, self.cfg.timing.sense_wait)?;
        Ok((free, obst))
    }

    /// One wave over `open`; counts it.
    fn run_wave(&mut self, open: &[bool]) -> Result<Wave, NavError> {
        let goal = self.st.task.pos(self.st.task.goal) - 1;
        let w = self
            .wave
            .as_mut()
            .expect("checked in wave_step")
            .wave(goal, open)?;
        self.st.counts.waves += 1;
        self.st.counts.wave_ticks += w.ticks;
        Ok(w)
    }

    /// Plan from the current cell: a wave over the known map, else one through the
    /// unexplored cells too. Returns false if neither reaches the robot.
    fn replan(&mut self) -> Result<bool, NavError> {
        let task = self.st.task;
        let c = task.pos(self.st.c) as usize - 1;
        let known = self
            .st
            .wave
            .as_ref()
            .map(|w| w.known.clone())
            .unwrap_or_default();
        let mut open: Vec<bool> = known.iter().map(|&k| traversable(k)).collect();
        let mut w = self.run_wave(&open)?;
        let mut known_only = true;
        if w.steps[c].is_none() {
            open = known.iter().map(|&k| k != state::OBSTACLE).collect();
            w = self.run_wave(&open)?;
            known_only = false;
        }
        if w.steps[c].is_none() {
            return Ok(false);
        }
        // Follow the wave back: from each cell, the neighbour that fired first (ties:
        // up, left, down, right). Its time is one step less, down to the goal's 0.
        let mut plan = Vec::new();
        let mut at = self.st.c;
        while at != task.goal {
            let next = Heading::ALL
                .into_iter()
                .filter_map(|h| task.neighbour(at, h))
                .filter_map(|q| w.steps[task.pos(q) as usize - 1].map(|s| (s, q)))
                .min_by_key(|&(s, _)| s);
            let here = w.steps[task.pos(at) as usize - 1];
            match next {
                Some((s, q)) if here.is_some_and(|h| s < h) => {
                    plan.push(task.pos(q));
                    at = q;
                }
                _ => {
                    return Err(NavError::Core(format!(
                    "wave network: no earlier neighbour at cell {} (first-spike steps {here:?}); \
                         the wave is not a distance field",
                    task.pos(at)
                )))
                }
            }
        }
        let ws = self.ws();
        ws.plan = plan;
        ws.plan_known_only = known_only;
        Ok(true)
    }

    fn wave_iteration(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
    ) -> Result<(), NavError> {
        let task = self.st.task;
        let begin = Begin {
            tick: self.st.tick,
            cell: self.st.c,
            heading: self.st.d,
            backtracking: false,
        };
        let (free, obstacles) = self.wave_sense(core, robot, obs)?;
        let window_start = self.st.tick;
        let blocked = {
            let ws = self.ws();
            ws.plan.is_empty()
                || ws
                    .plan
                    .iter()
                    .any(|&p| ws.known[p as usize - 1] == state::OBSTACLE)
        };
        let mut found = None;
        let decision = if blocked && !self.replan()? {
            self.st.unachievable = Some(Unachievable::NoPath);
            Decision::Stop
        } else {
            let next = task.cell(self.ws().plan[0]);
            found = Some(next);
            let dir = Heading::ALL
                .into_iter()
                .find(|&h| task.neighbour(self.st.c, h) == Some(next))
                .expect("a plan steps to neighbours");
            let unseen = self.known(next) == state::UNEXPLORED;
            let from = self.st.c;
            match robot.step(dir) {
                Ok(()) => {
                    self.st.l = Some(from);
                    self.st.c = next;
                    self.st.n = Some(next);
                    self.st.path.push(task.pos(next));
                    self.ws().plan.remove(0);
                    self.st.counts.moves += 1;
                    self.st.d = dir;
                    self.st.body = dir;
                    obs.moved(task.pos(from), task.pos(next), dir, self.st.tick);
                    if self.cfg.timing.move_wait > 0 {
                        self.wait(core, obs, self.cfg.timing.move_wait)?;
                    }
                    if next == task.goal {
                        self.st.finish = true;
                    }
                    Decision::Advance
                }
                // A cell no scan covered (behind the robot before its first move): the
                // simulated robot refuses to drive into an obstacle. Learn it, replan.
                Err(NavError::Robot(e)) if unseen => {
                    tracing::info!(cell = task.pos(next), error = %e, "unseen cell refused the move; learned as obstacle");
                    self.st.counts.bumps += 1;
                    self.wave_learn(core, obs, next, state::OBSTACLE)?;
                    Decision::Refused {
                        cell: task.pos(next),
                    }
                }
                Err(e) => return Err(e),
            }
        };
        let recalled = Recalled {
            free,
            obstacles,
            cmd: None,
            found,
        };
        self.end_iteration(obs, begin, window_start, &recalled, decision);
        Ok(())
    }
}
