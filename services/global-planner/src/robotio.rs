//! [`nav::RobotIo`] over the bus: the robot command client ([`robot::client`]: seq,
//! resend, reply matching), abandoning a command when a process restarts, and where
//! the planner believes the robot is (for rewinds). A restarted simulator is reset
//! to that pose and scan count and given its commands in flight again, without a
//! rewind ([`BusRobot::recover_sim`]).
use crate::peers::{Shared, ROBOT_LINK};
use crate::robotlog::{Done, Loaded, RobotLog};
use bus::{BusError, Subscriber};
use nav::{Heading, NavError, Reading, RobotIo};
use protocol::RobotReply;
use robot::client::{ClientError, RobotClient, Sent, Watch};
use std::time::Duration;
use vocab::Cell;

pub struct BusRobot {
    client: RobotClient,
    /// Where the planner believes the robot's body is (cell, heading).
    pub body: Body,
    peers: Shared,
    /// Wall time spent in scans and moves (request → reply).
    pub in_requests: std::time::Duration,
    /// Moves return once sent ([`RobotIo::step`]); the simulator's, not a
    /// physical robot's (a rewind must know where that one is).
    pub defer_moves: bool,
    /// A move not sent yet ([`BusRobot::prefetch_scan`] or the next command sends
    /// it: the core's grant goes out first).
    unsent: Option<Heading>,
    /// The move sent and not confirmed yet, and its direction.
    pending: Option<(Sent, Heading)>,
    /// Moves sent and confirmed so far.
    sent_moves: u64,
    confirmed_moves: u64,
    /// A scan sent ahead ([`BusRobot::prefetch_scan`]), for the next `scan`.
    prefetched: Option<Sent>,
    /// What the robot did since the newest checkpoint a rewind may go to (every
    /// iteration starts with a scan), so that a rewound physical robot, which
    /// cannot be carried back, is not asked to do it twice.
    done: Vec<Done>,
    /// Scans dropped from the front of `done`.
    done_scans_before: u64,
    /// After a rewind: the commands the replayed iterations will give, answered
    /// from `done` (the robot already carried them out).
    replay: std::collections::VecDeque<Done>,
    /// Scans answered so far in the run (a simulator's world events follow it).
    scans: u64,
    /// Each restarted robot process (simulator or robot-link) brought up to date
    /// without a rewind, for the outcome.
    pub robot_recoveries: Vec<String>,
    /// `done` on disk as well, for a restarted planner (a physical robot).
    log: Option<RobotLog>,
    /// The robot is physical (robot-link): its commands are never abandoned for
    /// another process's restart ([`Restarts`]).
    pub physical: bool,
    /// A physical move given up because robot-link restarted while it was under
    /// way: the robot may or may not have made it.
    uncertain: Option<String>,
    /// A command a previous planner sent and got no answer to (from the log):
    /// [`BusRobot::finish_in_flight`] sends it again with its seq.
    in_flight: Option<(u64, robot::service::Command)>,
}

/// Resets of a restarted simulator in a row, for one command, before giving up.
const MAX_SIM_RESETS: u32 = 5;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Body {
    pub cell: Cell,
    /// The direction of the last move (docs/controller.md#step-1-sense).
    pub heading: Heading,
}

impl Body {
    /// Where a move `dir` takes it: dead reckoning, as robot-link does; off the
    /// top/left edge the cell is kept (the sim refuses such a move, so only a
    /// physical robot gets there).
    fn after(self, dir: Heading) -> Body {
        Body {
            cell: dir.step(self.cell).unwrap_or(self.cell),
            heading: dir,
        }
    }

    /// Where the moves among `done` lead from here.
    fn after_all<'a>(self, done: impl IntoIterator<Item = &'a Done>) -> Body {
        done.into_iter().fold(self, |b, d| match d {
            Done::Move(dir) => b.after(*dir),
            Done::Scan(_) => b,
        })
    }
}

/// A wait for a robot reply also wakes on `status`; a restart noticed there
/// abandons the command (the run rewinds). Not a physical robot's command
/// (`physical`): the robot carries it out whatever else restarted, so its
/// answer is waited for and kept (a rewind then answers it from the log instead
/// of having the robot do it twice); only robot-link's own restart ends it.
struct Restarts<'a> {
    peers: &'a Shared,
    physical: bool,
}

impl Watch for Restarts<'_> {
    fn wait(
        &mut self,
        replies: &Subscriber<RobotReply>,
        timeout: Duration,
    ) -> Result<(), BusError> {
        let p = self.peers.borrow();
        bus::wait_any(&[replies, p.subscriber()], timeout).map(|_| ())
    }
    fn abandon(&mut self) -> Option<String> {
        let mut p = self.peers.borrow_mut();
        p.poll();
        if p.pending() && !self.physical {
            return Some("a process restarted".to_string());
        }
        // Its reply will never come: BusRobot brings the new process up to date
        // and sends the command again.
        p.robot_restart
            .map(|pid| format!("{} restarted (pid {pid})", p.robot))
    }
}

/// A refusal of a robot process that restarted and waits to be told the pose.
fn refused_as_restarted(detail: &str) -> bool {
    detail.starts_with(robot::service::AWAITING_RESET)
        || detail.starts_with(robot::service::LINK_AWAITING_RESET)
}

fn robot_err(e: impl std::fmt::Display) -> NavError {
    NavError::Robot(e.to_string())
}

impl BusRobot {
    /// `first_seq`: robot services cache replies by seq, so a restarted planner must
    /// not reuse the seqs of its previous life (see `main`: derived from the clock).
    pub fn open(
        bus: &bus::Bus,
        timeout: Duration,
        retries: u32,
        first_seq: u64,
        peers: Shared,
    ) -> anyhow::Result<BusRobot> {
        let mut client = RobotClient::new(bus, first_seq)?;
        client.timeout = timeout;
        client.attempts = retries + 1;
        Ok(BusRobot {
            client,
            body: Body {
                cell: (0, 0),
                heading: Heading::Down,
            },
            peers,
            in_requests: std::time::Duration::ZERO,
            defer_moves: false,
            unsent: None,
            pending: None,
            sent_moves: 0,
            confirmed_moves: 0,
            prefetched: None,
            done: Vec::new(),
            done_scans_before: 0,
            replay: Default::default(),
            scans: 0,
            robot_recoveries: Vec::new(),
            log: None,
            in_flight: None,
            physical: false,
            uncertain: None,
        })
    }

    fn watch<'a>(&self, peers: &'a Shared) -> Restarts<'a> {
        Restarts {
            peers,
            physical: self.physical,
        }
    }

    /// Keep what the robot does in `log` from now on.
    pub fn keep_log(&mut self, log: RobotLog) {
        self.log = Some(log);
    }

    /// A restarted planner: what a previous life's log says the robot did since
    /// `start` (the task's start). The body is where its moves lead; a rewind
    /// answers the replayed commands from it ([`BusRobot::rewind_to`]).
    pub fn resume_log(&mut self, log: RobotLog, loaded: Loaded, start: Body) {
        let body = start.after_all(&loaded.done);
        tracing::info!(
            log = %log.path().display(),
            commands = loaded.done.len(),
            in_flight = ?loaded.in_flight,
            torn_bytes = loaded.torn_bytes,
            cell = ?body.cell,
            "robot log of the previous planner read"
        );
        self.body = body;
        self.done = loaded.done;
        self.done_scans_before = 0;
        self.in_flight = loaded.in_flight;
        self.log = Some(log);
    }

    /// Did a previous life's log say the robot did anything? (After
    /// [`BusRobot::finish_in_flight`], which adds its command to `done`.)
    pub fn has_history(&self) -> bool {
        !self.done.is_empty()
    }

    /// The robot carried out `seq`: kept for rewinds, and in the log.
    fn did(&mut self, seq: u64, d: Done) -> Result<(), NavError> {
        self.done.push(d);
        match &mut self.log {
            Some(log) => log.answered(seq, d).map_err(robot_err),
            None => Ok(()),
        }
    }

    /// The command a previous planner left in flight (sent, no answer logged):
    /// send it again with its old seq and wait for the answer. robot-link answers
    /// a seq it carried out from its reply cache, so the robot does it once
    /// either way, and afterwards it is where the log says. Before any rewind:
    /// the replay answers it from the log like the rest, and robot-link is told
    /// the cell it is really in, not the one before a move it made.
    pub fn finish_in_flight(&mut self) -> Result<(), NavError> {
        let Some((seq, cmd)) = self.in_flight.take() else {
            return Ok(());
        };
        let what = robot::service::describe(cmd);
        tracing::info!(seq, cmd = %what, "sending again, with its seq, the command the previous planner left in flight");
        let sent = self.client.send_with_seq(seq, cmd).map_err(robot_err)?;
        let done = match cmd {
            robot::service::Command::Scan => {
                Done::Scan(self.finish_with(&sent, RobotClient::finish_scan)?)
            }
            robot::service::Command::Move(dir) => {
                self.finish_with(&sent, RobotClient::finish_step)?;
                self.body = self.body.after(dir);
                Done::Move(dir)
            }
            robot::service::Command::Reset { .. } => {
                return Err(robot_err(format!("{what}: a robot log keeps no Reset")))
            }
        };
        self.did(seq, done)
    }

    /// Did `e` come from a restart of the robot's process that this client
    /// handles (no rewind pending, or a physical robot's, which no rewind
    /// waits for)? A wait abandoned for it, or the new process refusing a command
    /// that reached it before its Reset.
    fn robot_restarted(&self, e: &ClientError) -> bool {
        let p = self.peers.borrow();
        (self.physical || !p.pending())
            && match e {
                ClientError::Abandoned { .. } => p.robot_restart.is_some(),
                ClientError::Robot { detail, .. } => refused_as_restarted(detail),
                _ => false,
            }
    }

    /// Wait for the restarted robot process to be ready and take its restart;
    /// Err if a restart that needs a rewind came meanwhile (the rewind resets a
    /// simulator).
    fn await_robot(&mut self) -> Result<u32, NavError> {
        let mut p = self.peers.borrow_mut();
        match p.wait_robot_ready(self.client.timeout).map_err(robot_err)? {
            Some(pid) => {
                p.robot_restart = None;
                Ok(pid)
            }
            None => Err(NavError::Robot("a process restarted".into())),
        }
    }

    /// Reset the simulator to `body` after `scans` scans; a restart of it
    /// meanwhile is waited for and reset as well.
    fn reset_sim(&mut self) -> Result<(), NavError> {
        let Body { cell, heading } = self.body;
        let scans = u32::try_from(self.scans).map_err(|_| {
            robot_err(format!(
                "reset after {} scans: more than a RobotCmd carries",
                self.scans
            ))
        })?;
        for _ in 0..MAX_SIM_RESETS {
            let peers = self.peers.clone();
            match self
                .client
                .reset_watching(cell, heading, scans, &mut self.watch(&peers))
            {
                Ok(()) => return Ok(()),
                Err(e) if self.robot_restarted(&e) => {
                    self.await_robot()?;
                }
                Err(e) => return Err(robot_err(format!("reset to {cell:?} {heading}: {e}"))),
            }
        }
        Err(robot_err(format!(
            "{} restarted {MAX_SIM_RESETS} times during its reset",
            crate::peers::ROBOT_SIM
        )))
    }

    /// robot-sim restarted: put the new process where the old one was (the body
    /// the confirmed moves lead to, the scans answered) and send it every command
    /// in flight again, oldest first, with their seqs. The simulator is a function
    /// of world, pose and scan count, so its answers are the ones the old process
    /// gave or would have given: the run goes on as if nothing happened, without a
    /// rewind (which a SpiNNaker board could not do). `current`: the command whose
    /// wait found the restart (already taken out of `pending` / `prefetched`).
    fn recover_sim(&mut self, current: Option<&Sent>) -> Result<(), NavError> {
        let pid = self.await_robot()?;
        self.reset_sim()?;
        let mut inflight: Vec<&Sent> = current
            .into_iter()
            .chain(self.pending.as_ref().map(|(s, _)| s))
            .chain(self.prefetched.as_ref())
            .collect();
        inflight.sort_by_key(|s| s.seq);
        inflight.dedup_by_key(|s| s.seq);
        for s in &inflight {
            self.client.resend(s).map_err(robot_err)?;
        }
        let msg = format!(
            "{} restarted (pid {pid}): reset to cell {:?} facing {} after {} scans, {} command(s) in flight sent again; no rewind",
            crate::peers::ROBOT_SIM,
            self.body.cell,
            self.body.heading,
            self.scans,
            inflight.len()
        );
        tracing::warn!("{msg}");
        self.robot_recoveries.push(msg);
        Ok(())
    }

    /// robot-link restarted, or refused `current` as restarted (`refused`). A link
    /// with its journal knows the pose and what its previous life did; one
    /// without is told the pose by a Reset. The command in flight goes again with
    /// its seq: a journaled link answers it from the journal (a move whose byte had
    /// gone out is waited out, not driven again) or carries it out if it never
    /// reached the robot. No rewind: nothing the run computed was lost. A move in
    /// flight to a link without a journal cannot be settled (whether the old
    /// process sent it is unknown), and the run fails saying so.
    fn recover_link(&mut self, current: Option<&Sent>, refused: bool) -> Result<(), NavError> {
        let moving = current.and_then(|s| match s.command() {
            Some(robot::service::Command::Move(d)) => Some((d, s.seq)),
            _ => None,
        });
        if let (Some((d, seq)), true) = (moving, refused) {
            return Err(robot_err(format!(
                "{ROBOT_LINK} restarted without a journal while the move {} (seq {seq}) was under way: \
                 the robot may or may not have made it (the protocol has no acknowledgement), so where it is is not known",
                d.name()
            )));
        }
        let pid = self.await_robot()?;
        if moving.is_none() {
            // A journaled link knows the pose already; this changes nothing then.
            self.tell_link(self.body).map_err(robot_err)?;
        }
        if let Some(s) = current {
            self.client.resend(s).map_err(robot_err)?;
        }
        let msg = format!(
            "{ROBOT_LINK} restarted (pid {pid}): {} command in flight sent again with its seq; no rewind",
            if current.is_some() { "its" } else { "no" },
        );
        tracing::warn!("{msg}");
        self.robot_recoveries.push(msg);
        Ok(())
    }

    /// The robot's process restarted or refused `current` as restarted.
    fn recover_robot(&mut self, current: Option<&Sent>, refused: bool) -> Result<(), NavError> {
        if self.physical {
            self.recover_link(current, refused)
        } else {
            self.recover_sim(current)
        }
    }

    /// Before a new command: bring a restarted robot process up to date first.
    fn recover_if_restarted(&mut self) -> Result<(), NavError> {
        let restarted = {
            let mut p = self.peers.borrow_mut();
            p.poll();
            (self.physical || !p.pending()) && p.robot_restart.is_some()
        };
        if restarted {
            // The recovery waits for replies: its commands must ring.
            self.client.hold_rings(false);
            self.recover_robot(None, false)?;
        }
        Ok(())
    }

    /// A command's reply by `finish` (one of the client's finish_*), through
    /// restarts of robot-sim ([`BusRobot::recover_sim`]).
    fn finish_with<R>(
        &mut self,
        sent: &Sent,
        finish: impl Fn(&mut RobotClient, &Sent, &mut dyn Watch) -> Result<R, ClientError>,
    ) -> Result<R, NavError> {
        for _ in 0..MAX_SIM_RESETS {
            let peers = self.peers.clone();
            let mut watch = self.watch(&peers);
            match finish(&mut self.client, sent, &mut watch) {
                Err(e) if self.robot_restarted(&e) => {
                    let refused = matches!(e, ClientError::Robot { .. });
                    self.recover_robot(Some(sent), refused)?
                }
                r => return r.map_err(robot_err),
            }
        }
        Err(robot_err(format!(
            "{} restarted {MAX_SIM_RESETS} times during one command",
            crate::peers::ROBOT_SIM
        )))
    }

    /// Send a new command (a restarted simulator is reset first).
    fn send(&mut self, cmd: robot::service::Command) -> Result<Sent, NavError> {
        self.recover_if_restarted()?;
        if let Some(log) = &mut self.log {
            // Written before it goes: a planner that dies now leaves it in flight.
            log.sent(self.client.next_seq(), cmd).map_err(robot_err)?;
        }
        let t = std::time::Instant::now();
        let sent = self.client.send(cmd);
        self.in_requests += t.elapsed();
        sent.map_err(robot_err)
    }

    /// A checkpoint after `scans` scans is the oldest a rewind may go to now:
    /// forget what the robot did before it.
    pub fn forget_before(&mut self, scans: u64) {
        if let Some(i) = self.nth_scan(scans) {
            self.done.drain(..i);
            self.done_scans_before = scans;
        }
    }

    /// Index in `done` of the scan that followed the first `scans` scans (the end
    /// of `done` if none followed); None if `done` does not reach back that far.
    fn nth_scan(&self, scans: u64) -> Option<usize> {
        let k = scans.checked_sub(self.done_scans_before)?;
        let mut seen = 0;
        for (i, d) in self.done.iter().enumerate() {
            if matches!(d, Done::Scan(_)) {
                if seen == k {
                    return Some(i);
                }
                seen += 1;
            }
        }
        (seen == k).then_some(self.done.len())
    }

    /// The next command of a replay after a rewind, if one is under way; Err if
    /// the replayed run asks for something else than what the robot did.
    fn replayed(
        &mut self,
        want: impl FnOnce() -> String,
        matches: impl Fn(&Done) -> bool,
    ) -> Result<Option<Done>, NavError> {
        let Some(d) = self.replay.pop_front() else {
            return Ok(None);
        };
        if !matches(&d) {
            self.replay.clear();
            return Err(NavError::Robot(format!(
                "after the rewind the run asked for {} where the robot had done {d:?}: \
                 the replay left the path the physical robot took",
                want()
            )));
        }
        self.done.push(d);
        Ok(Some(d))
    }

    /// Moves sent so far (a checkpoint needs those before it confirmed).
    pub fn moves_sent(&self) -> u64 {
        self.sent_moves
    }
    pub fn moves_confirmed(&self) -> u64 {
        self.confirmed_moves
    }

    /// Commands sent (not counting re-sends).
    pub fn requests(&self) -> u64 {
        self.client.requests
    }
    /// Re-sends after a timeout.
    pub fn resends(&self) -> u64 {
        self.client.resends
    }

    /// Put the robot at `cell` with its body facing `heading`, `scans` scans into the
    /// run (a rewind). Simulator: a Reset, which also brings its world events back to
    /// that count. The physical robot cannot be carried back: its commands since
    /// the checkpoint are answered from the log while the replay repeats them; Err
    /// unless they lead from `cell` to where it is.
    pub fn rewind_to(&mut self, cell: Cell, heading: Heading, scans: u64) -> Result<(), String> {
        self.scans = scans;
        if self.physical {
            if let Some(m) = self.uncertain.take() {
                return Err(format!(
                    "{ROBOT_LINK} restarted while {m} was under way: the robot may or may not \
                     have made it (the protocol has no acknowledgement), so where it is is not known"
                ));
            }
            // A replay cut short by this rewind: the robot did the rest too.
            let rest = std::mem::take(&mut self.replay);
            self.body = self.body.after_all(&rest);
            self.done.extend(rest);
            // What the robot did since the checkpoint is replayed, not done again:
            // it must lead from the checkpoint's cell to where the robot is.
            let Some(from) = self.nth_scan(scans) else {
                // No record back to there (a restarted planner without its robot
                // log): only if it never moved.
                if self.body.cell != cell {
                    return Err(format!(
                        "the robot is at cell {:?} but the checkpoint has it at {:?}: a physical robot cannot be moved back automatically",
                        self.body.cell, cell
                    ));
                }
                self.body.heading = heading;
                // The log starts again here.
                self.done.clear();
                self.done_scans_before = scans;
                return self.tell_link(self.body);
            };
            let end = Body { cell, heading }.after_all(&self.done[from..]).cell;
            if end != self.body.cell {
                return Err(format!(
                    "the robot is at cell {:?} but the checkpoint has it at {:?} and its moves since lead to {end:?}: a physical robot cannot be moved back automatically",
                    self.body.cell, cell
                ));
            }
            self.replay = self.done.drain(from..).collect();
            tracing::info!(
                commands = self.replay.len(),
                "rewind: the robot's commands since the checkpoint are answered from its log"
            );
            let at = self.body;
            self.body = Body { cell, heading };
            return self.tell_link(at);
        }
        // The reset puts the simulator where it belongs whatever a pending move
        // did; that move's reply, if any, is ignored (another seq).
        self.unsent = None;
        if let Some((s, _)) = self.pending.take() {
            self.client.forget(&s);
        }
        self.confirmed_moves = self.sent_moves;
        self.drop_prefetched();
        self.body = Body { cell, heading };
        self.reset_sim().map_err(|e| e.to_string())
    }

    /// A rewind with a physical robot: tell robot-link where the robot is (its
    /// dead reckoning). A restarted link starts from the world's start cell and
    /// refuses commands until told; a running one already knows, and the Reset
    /// changes nothing.
    fn tell_link(&mut self, at: Body) -> Result<(), String> {
        let peers = self.peers.clone();
        self.client
            .reset_watching(at.cell, at.heading, 0, &mut self.watch(&peers))
            .map_err(|e| {
                format!(
                    "telling robot-link the robot is at {:?} {}: {e}",
                    at.cell, at.heading
                )
            })
    }

    /// The next command is a scan (the planner knows: every step starts with
    /// one): send it now, so that the simulator answers while the core is busy.
    /// Only where moves are deferred (the simulator in lockstep); a physical
    /// robot scans when asked.
    pub fn prefetch_scan(&mut self) -> Result<(), NavError> {
        if !self.defer_moves || self.prefetched.is_some() {
            return Ok(());
        }
        // The move and the scan: one wake-up of the simulator for both.
        self.client.hold_rings(true);
        let r = self.send_unsent().and_then(|()| {
            self.prefetched = Some(self.send(robot::service::Command::Scan)?);
            Ok(())
        });
        self.client.hold_rings(false);
        r
    }

    fn send_unsent(&mut self) -> Result<(), NavError> {
        let Some(dir) = self.unsent.take() else {
            return Ok(());
        };
        self.pending = Some((self.send(robot::service::Command::Move(dir))?, dir));
        Ok(())
    }

    fn drop_prefetched(&mut self) {
        if let Some(s) = self.prefetched.take() {
            self.client.forget(&s);
        }
    }

    pub fn wait_for_robot(&self, timeout: Duration) -> bool {
        self.client.wait_for_robot(timeout)
    }

    fn moved(&mut self, dir: Heading) {
        self.confirmed_moves = self.sent_moves;
        self.body = self.body.after(dir);
    }
}

fn reading(r: Reading) -> Reading {
    match r {
        // A lost reading: do not drive into the unknown.
        Reading::Missing => {
            tracing::warn!("scan reading missing; treated as obstacle");
            Reading::Obstacle
        }
        r => r,
    }
}

impl RobotIo for BusRobot {
    fn scan(&mut self) -> Result<[Reading; 3], NavError> {
        if let Some(Done::Scan(r)) =
            self.replayed(|| "a scan".into(), |d| matches!(d, Done::Scan(_)))?
        {
            self.scans += 1;
            return Ok(r.map(reading));
        }
        self.settle()?;
        let sent = match self.prefetched.take() {
            Some(s) => s,
            None => self.send(robot::service::Command::Scan)?,
        };
        let t = std::time::Instant::now();
        let r = self.finish_with(&sent, RobotClient::finish_scan);
        self.in_requests += t.elapsed();
        let r = r?;
        self.scans += 1;
        if !self.defer_moves {
            self.did(sent.seq, Done::Scan(r))?;
        }
        Ok(r.map(reading))
    }

    fn step(&mut self, dir: Heading) -> Result<(), NavError> {
        let want = || format!("a move {}", dir.name());
        if self.replayed(want, |d| *d == Done::Move(dir))?.is_some() {
            self.sent_moves += 1;
            self.moved(dir);
            return Ok(());
        }
        // Not the scan it was sent for: its reading is stale after this move.
        self.drop_prefetched();
        self.settle()?;
        self.sent_moves += 1;
        if self.defer_moves {
            self.unsent = Some(dir);
            return Ok(());
        }
        let sent = self.send(robot::service::Command::Move(dir))?;
        let t = std::time::Instant::now();
        let r = self.finish_with(&sent, RobotClient::finish_step);
        self.in_requests += t.elapsed();
        if r.is_err() && self.physical {
            self.uncertain = Some(format!("the move {} (seq {})", dir.name(), sent.seq));
        }
        r?;
        self.moved(dir);
        self.did(sent.seq, Done::Move(dir))?;
        Ok(())
    }

    fn settle(&mut self) -> Result<(), NavError> {
        self.send_unsent()?;
        let Some((sent, dir)) = self.pending.take() else {
            return Ok(());
        };
        let t = std::time::Instant::now();
        let r = self.finish_with(&sent, RobotClient::finish_step);
        self.in_requests += t.elapsed();
        r?;
        self.moved(dir);
        Ok(())
    }
}
