//! The controller's algorithm (docs/controller.md): core plumbing, the learns, then
//! one method per step of an iteration — sense, recall, advance / pick free /
//! dead end / backtrack, end of iteration.
use super::*;
use vocab::{Cell, Heading};

impl Controller {
    // ---- core plumbing ----------------------------------------------------------

    /// Move the controller's clock to `until` (excluding): at once, or in lockstep
    /// ([`CoreIo::lockstep`]) with the next [`Controller::flush`], the first moment
    /// a step needs spikes. Either way the core gets the same injections for the
    /// same ticks and produces the same spikes; lockstep just grants several steps
    /// in one round trip (a learn or a wait needs no spike back).
    pub(super) fn simulate_until(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
        until: u64,
    ) -> Result<(), NavError> {
        self.st.tick = self.st.tick.max(until);
        if core.lockstep() {
            return Ok(());
        }
        self.flush(core, obs)
    }

    pub(super) fn wait(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
        ticks: u64,
    ) -> Result<(), NavError> {
        let until = self.st.tick + ticks;
        self.simulate_until(core, obs, until)
    }

    /// Real time: move the schedule to the core's clock plus its lead (see
    /// [`CoreIo::earliest`]); a no-op in lockstep.
    pub(super) fn catch_up(&mut self, core: &mut dyn CoreIo) {
        if let Some(e) = core.earliest() {
            self.st.tick = self.st.tick.max(e);
        }
    }

    /// Reinforced learn (docs/model.md#hippocampal-memory) of state k at position p.
    pub(super) fn learn(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
        p: u32,
        k: u8,
    ) -> Result<(), NavError> {
        self.catch_up(core);
        let t = self.st.tick;
        let (inj, next) = self.layout.reinforced_learn(t, p, k);
        core.inject(&inj)?;
        obs.learn(p, k, t);
        self.st.counts.learns += 1;
        self.simulate_until(core, obs, next)
    }

    pub(super) fn learn_cell(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
        c: Cell,
        k: u8,
    ) -> Result<(), NavError> {
        let p = self.st.task.pos(c);
        self.learn(core, obs, p, k)
    }

    fn in_path(&self, c: Cell) -> bool {
        self.on_path.contains(&self.st.task.pos(c))
    }

    // ---- docs/controller.md#navigation-controller iteration ----------------------------------------------------------

    /// docs/controller.md#step-1-sense: scan, learn the cells around the robot by the
    /// configured rule set, wait.
    fn sense(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
    ) -> Result<(), NavError> {
        let readings = robot.scan()?;
        self.st.counts.scans += 1;
        if self.cfg.timing.scan_wait > 0 {
            self.wait(core, obs, self.cfg.timing.scan_wait)?;
        }
        match self.cfg.sensing {
            Sensing::World => self.sense_world(core, obs, readings)?,
            Sensing::Scan => self.sense_scan(core, obs, readings)?,
        }
        self.wait(core, obs, self.cfg.timing.sense_wait)
    }

    /// Simulator sensing (docs/controller.md#simulator-sensing-world): the three
    /// directions except behind the controller's heading d, in the order up, left,
    /// down, right.
    ///
    /// The readings are relative to the robot's body. The body faces d except right
    /// after a dead end, where d was reversed without a move: then the scan covers
    /// d ± 1 but not d itself, which is behind the body — the cell the robot came
    /// from by its last move, free by odometry (before the first move: not seen).
    /// That happens only while backtracking, when a free cell is not stored, so
    /// skipping it stores what a reading would have.
    fn sense_world(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
        readings: [Reading; 3],
    ) -> Result<(), NavError> {
        let task = self.st.task;
        let (c, d) = (self.st.c, self.st.d);
        let by_dir = scan_by_direction(self.st.body, readings);
        for i in Heading::ALL {
            if i.reverse() == d {
                continue;
            }
            let Some(q) = task.neighbour(c, i) else {
                continue;
            };
            if Some(q) == self.st.m || q == task.goal {
                continue;
            }
            let Some(r) = by_dir[i.code() as usize] else {
                debug_assert!(self.st.backtracking, "body ≠ heading outside a dead end");
                continue;
            };
            if r != Reading::Free {
                self.learn_cell(core, obs, q, state::OBSTACLE)?;
            } else if !self.in_path(q) && !self.st.backtracking {
                self.learn_cell(core, obs, q, state::FREE)?;
            }
        }
        Ok(())
    }

    /// Physical-robot sensing (docs/controller.md#physical-robot-sensing-scan), the
    /// original host's rules: the replies are taken as directions d − 1, d, d + 1 of
    /// the controller's heading (not wrapped in paper mode). They are only used when
    /// not backtracking, and then the body faces d.
    fn sense_scan(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
        readings: [Reading; 3],
    ) -> Result<(), NavError> {
        let task = self.st.task;
        let (c, d) = (self.st.c, self.st.d);
        for (j, r) in readings.iter().enumerate() {
            let code = d.code() as i64 - 1 + j as i64;
            let dir = match self.cfg.quirks {
                // The original does not wrap d−1 / d+1: −1 and 4 match no
                // direction and the reply lands on the robot's own cell,
                // which is always skipped (it is on the path).
                Quirks::Paper => match code {
                    0..=3 => Heading::from_code(code as u32),
                    _ => None,
                },
                Quirks::Corrected => Heading::from_code(code.rem_euclid(4) as u32),
            };
            let Some(dir) = dir else { continue };
            let Some(q) = task.neighbour(c, dir) else {
                continue;
            };
            let qp = task.pos(q);
            if Some(q) == self.st.m
                || q == task.goal
                || self.in_path(q)
                || self.st.backtracking
                || self.known_obst.contains(&qp)
            {
                continue;
            }
            let k = if *r == Reading::Free {
                state::FREE
            } else {
                state::OBSTACLE
            };
            self.learn(core, obs, qp, k)?;
            if k == state::OBSTACLE {
                self.known_obst.insert(qp);
                self.st.known_obstacles.push(qp);
            }
        }
        Ok(())
    }

    /// Recall the neighbours with the PPC searching; returns the window's spikes.
    fn recall_window(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
    ) -> Result<Window, NavError> {
        let task = self.st.task;
        self.catch_up(core);
        let s = self.st.tick;
        let slot = self.cfg.timing.slot;
        // The whole window is injected up front (the same spikes as slot by slot, and
        // in real time the recalls keep their exact spacing to the search spike).
        let mut inj = vec![(s, self.layout.search())];
        for (k, i) in Heading::ALL.into_iter().enumerate() {
            let t = s + slot * k as u64;
            if let Some(q) = task.neighbour(self.st.c, i) {
                if Some(q) != self.st.l && (self.st.backtracking || !self.in_path(q)) {
                    inj.extend(self.layout.recall(t, task.pos(q)));
                    self.st.counts.recalls += 1;
                }
            }
        }
        core.inject(&inj)?;
        self.window = Some(Window::starting(s));
        for k in 0..4u64 {
            self.simulate_until(core, obs, s + slot * (k + 1))?;
        }
        self.flush(core, obs)?;
        Ok(self.window.take().unwrap_or_default())
    }

    /// Decode a window (docs/controller.md#navigation-controller "Output decoding"): returns (free, obstacles, PPC command).
    fn decode(&mut self, win: &Window) -> (Vec<Cell>, Vec<Cell>, Option<Heading>) {
        let task = self.st.task;
        let (mut free, mut obst) = (Vec::new(), Vec::new());
        let mut last_cue: u32 = 0;
        let mut i = 0;
        while i < win.ol.len() {
            let tick = win.ol[i].0;
            let mut j = i;
            while j < win.ol.len() && win.ol[j].0 == tick {
                j += 1;
            }
            let ids: Vec<u32> = win.ol[i..j].iter().map(|x| x.1).collect();
            let has = |k: u8| self.layout.contents(&ids).any(|c| c == k);
            if has(state::DEAD_END) {
                // ignored
            } else if has(state::OBSTACLE) {
                obst.push(task.cell(last_cue));
            } else if has(state::GOAL) || has(state::STEP) || has(state::CROSSROAD) {
                self.st.n = Some(task.cell(last_cue));
                self.st.next_found = true;
                if has(state::GOAL) {
                    self.st.goal_next = true;
                }
                if has(state::CROSSROAD) {
                    self.st.crossroad_next = true;
                }
            } else if has(state::FREE) {
                free.push(task.cell(last_cue));
            } else {
                last_cue = self.layout.decode_cue(&ids);
            }
            i = j;
        }
        let cmd = win.ppc.iter().map(|x| x.0).max().and_then(|last| {
            let id = win.ppc.iter().filter(|x| x.0 == last).map(|x| x.1).max()?;
            Heading::from_code(id)
        });
        (free, obst, cmd)
    }

    /// The direction to move: the PPC command, or (if none) the geometry of c → n.
    fn move_dir(&mut self, cmd: Option<Heading>) -> Result<Heading, String> {
        let task = self.st.task;
        let c = self.st.c;
        let geo = self.st.n.and_then(|n| {
            Heading::ALL
                .into_iter()
                .find(|&h| task.neighbour(c, h) == Some(n))
        });
        match cmd {
            Some(h) => {
                if geo != Some(h) {
                    self.st.counts.ppc_geometry_mismatches += 1;
                    tracing::warn!(
                        cell = task.pos(c),
                        next = ?self.st.n.map(|n| task.pos(n)),
                        command = %h,
                        "PPC command disagrees with the geometry of c → n; following the PPC"
                    );
                }
                Ok(h)
            }
            None => match geo {
                Some(h) => {
                    self.st.counts.ppc_fallbacks += 1;
                    tracing::warn!(
                        cell = task.pos(c),
                        command = %h,
                        "recall window closed without PPC output; moving by geometry"
                    );
                    Ok(h)
                }
                // Words, not debug text: this reaches the user as the reason.
                None => Err(match self.st.n.map(|n| task.pos(n)) {
                    Some(n) => format!(
                        "no move at cell {}: the PPC gave none and the next cell, {n}, is not a neighbour",
                        task.pos(c)
                    ),
                    None => format!(
                        "no move at cell {}: the PPC gave none and there is no next cell",
                        task.pos(c)
                    ),
                }),
            },
        }
    }

    pub(super) fn do_move(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
        from: Cell,
        dir: Heading,
    ) -> Result<(), NavError> {
        robot.step(dir)?;
        self.st.counts.moves += 1;
        self.st.d = dir;
        self.st.body = dir;
        let task = self.st.task;
        obs.moved(task.pos(from), task.pos(self.st.c), dir, self.st.tick);
        if self.cfg.timing.move_wait > 0 {
            self.wait(core, obs, self.cfg.timing.move_wait)?;
        }
        Ok(())
    }

    fn bump_repeats(&mut self) {
        self.st.repeats += 1;
        if self.st.repeats >= self.cfg.repeats_limit {
            self.st.unachievable = Some(Unachievable::Repeats);
        }
    }

    /// One iteration (docs/controller.md#the-run): sense, recall the neighbours, then
    /// one decision — advance, pick a free cell or dead end when going forward, a
    /// backtracking move when retreating — and the end-of-iteration report.
    pub(super) fn iteration(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
    ) -> Result<(), NavError> {
        let begin = Begin {
            tick: self.st.tick,
            cell: self.st.c,
            heading: self.st.d,
            backtracking: self.st.backtracking,
        };
        self.sense(core, robot, obs)?;
        let window_start = self.st.tick;
        let recalled = self.recall(core, obs)?;
        let decision = if begin.backtracking {
            self.backtrack(core, robot, obs, recalled.cmd)?
        } else if self.st.next_found {
            self.advance(core, robot, obs, recalled.cmd)?
        } else if !recalled.free.is_empty() {
            self.pick_free(core, obs, &recalled.free)?
        } else {
            self.dead_end(core, obs)?
        };
        self.end_iteration(obs, begin, window_start, &recalled, decision);
        Ok(())
    }

    /// docs/controller.md#step-2-recall-the-neighbours: open the window and decode it.
    /// A candidate n found in an earlier iteration is kept if this window finds none.
    fn recall(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
    ) -> Result<Recalled, NavError> {
        let win = self.recall_window(core, obs)?;
        let n_before = self.st.n;
        self.st.n = None;
        let (free, obstacles, cmd) = self.decode(&win);
        let found = self.st.n;
        if found.is_none() {
            self.st.n = n_before;
        }
        Ok(Recalled {
            free,
            obstacles,
            cmd,
            found,
        })
    }

    /// docs/controller.md#step-3-decide-when-not-backtracking, advance: move to the
    /// recalled next cell n and append it to the path.
    fn advance(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
        cmd: Option<Heading>,
    ) -> Result<Decision, NavError> {
        let task = self.st.task;
        self.st.next_found = false;
        let n = self.st.n.expect("next_found sets n");
        let dir = self.move_dir(cmd);
        let from = self.st.c;
        self.st.l = Some(from);
        self.st.c = n;
        self.st.path.push(task.pos(n));
        self.on_path.insert(task.pos(n));
        match dir {
            Ok(dir) => self.do_move(core, robot, obs, from, dir)?,
            // unreachable in practice: n came from a recalled neighbour
            Err(e) => self.st.unachievable = Some(Unachievable::Stuck(e)),
        }
        if self.st.goal_next {
            self.st.finish = true;
        }
        self.st.crossroad_next = false;
        self.st.repeats = 0;
        Ok(Decision::Advance)
    }

    /// docs/controller.md#step-3-decide-when-not-backtracking, pick a free cell: the
    /// one closest to the goal (ties: recalled last) becomes m and is stored as step;
    /// the robot does not move.
    fn pick_free(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
        free: &[Cell],
    ) -> Result<Decision, NavError> {
        let task = self.st.task;
        let best = free.iter().map(|&q| task.manhattan(q)).min().unwrap_or(0);
        let m = *free
            .iter()
            .rev()
            .find(|&&q| task.manhattan(q) == best)
            .expect("free is non-empty");
        self.st.m = Some(m);
        self.learn_cell(core, obs, m, state::STEP)?;
        let c = self.st.c;
        if free.len() > 1 {
            self.learn_cell(core, obs, c, state::CROSSROAD)?;
        }
        if self.st.crossroad_next {
            self.st.crossroad_next = false;
            if free.len() == 1 {
                self.learn_cell(core, obs, c, state::STEP)?;
            }
        }
        self.bump_repeats();
        Ok(Decision::Pick { m: task.pos(m) })
    }

    /// docs/controller.md#step-3-decide-when-not-backtracking, dead end: start
    /// backtracking and turn round — the heading only: the original sends the robot
    /// no turn, so its body keeps facing the way it came in.
    fn dead_end(
        &mut self,
        core: &mut dyn CoreIo,
        obs: &mut dyn Observer,
    ) -> Result<Decision, NavError> {
        let c = self.st.c;
        if self.st.crossroad_next {
            self.learn_cell(core, obs, c, state::DEAD_END)?;
            self.st.crossroad_next = false;
        }
        self.st.backtracking = true;
        self.st.d = self.st.d.reverse();
        self.st.repeats = 0;
        self.st.l = None;
        self.st.counts.dead_ends += 1;
        self.bump_repeats();
        Ok(Decision::DeadEnd)
    }

    /// docs/controller.md#step-4-backtracking-move: store the cell left behind as dead
    /// end and move to n (not appended to the path); a recalled crossroad ends the
    /// retreat.
    fn backtrack(
        &mut self,
        core: &mut dyn CoreIo,
        robot: &mut dyn RobotIo,
        obs: &mut dyn Observer,
        cmd: Option<Heading>,
    ) -> Result<Decision, NavError> {
        if self.st.crossroad_next {
            self.st.backtracking = false;
            self.st.next_found = false;
        } else if self.st.next_found {
            self.st.next_found = false;
            self.st.repeats = 0;
        }
        let c = self.st.c;
        self.learn_cell(core, obs, c, state::DEAD_END)?;
        let dir = self.move_dir(cmd);
        Ok(match (dir, self.st.n) {
            (Ok(dir), Some(n)) => {
                self.st.l = Some(c);
                self.st.c = n;
                self.do_move(core, robot, obs, c, dir)?;
                self.st.counts.backtrack_moves += 1;
                self.bump_repeats();
                if !self.st.backtracking {
                    self.st.repeats = 0;
                }
                Decision::Backtrack {
                    ended: !self.st.backtracking,
                }
            }
            (Err(e), _) => {
                self.st.unachievable = Some(Unachievable::Stuck(e));
                Decision::Stop
            }
            (Ok(_), None) => {
                self.st.unachievable =
                    Some(Unachievable::Stuck("backtracking with no next cell".into()));
                Decision::Stop
            }
        })
    }

    /// docs/controller.md#step-5-end-of-the-iteration: count it, apply the iteration
    /// cap, hand the report and the checkpoint to the observer.
    pub(super) fn end_iteration(
        &mut self,
        obs: &mut dyn Observer,
        begin: Begin,
        window_start: u64,
        recalled: &Recalled,
        decision: Decision,
    ) {
        let task = self.st.task;
        self.st.iteration += 1;
        if !self.done() && self.st.iteration >= self.max_iterations() {
            self.st.unachievable = Some(Unachievable::IterationCap(self.st.iteration));
        }
        let report = IterationReport {
            iteration: self.st.iteration,
            cell: task.pos(begin.cell),
            heading: begin.heading,
            backtracking: begin.backtracking,
            free: recalled.free.iter().map(|&q| task.pos(q)).collect(),
            obstacles: recalled.obstacles.iter().map(|&q| task.pos(q)).collect(),
            next: recalled.found.map(|n| task.pos(n)),
            ppc_command: recalled.cmd,
            decision,
            to: task.pos(self.st.c),
            tick_start: begin.tick,
            window_start,
            tick_end: self.st.tick,
        };
        obs.iteration(&report, &self.st);
    }
}

/// The state an iteration starts from (for its report).
#[derive(Clone, Copy)]
pub(super) struct Begin {
    pub(super) tick: u64,
    pub(super) cell: Cell,
    pub(super) heading: Heading,
    pub(super) backtracking: bool,
}

/// What the recall window gave (docs/controller.md#output-decoding).
pub(super) struct Recalled {
    pub(super) free: Vec<Cell>,
    pub(super) obstacles: Vec<Cell>,
    /// The PPC command (the last PPC output spike).
    pub(super) cmd: Option<Heading>,
    /// The next cell found in this window (goal / step / crossroad recalled).
    pub(super) found: Option<Cell>,
}
