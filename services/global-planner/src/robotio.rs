//! [`nav::RobotIo`] over the bus: the robot command client ([`robot::client`]: seq,
//! resend, reply matching), abandoning a command when a process restarts, and where
//! the planner believes the robot is (for rewinds).
use crate::peers::Shared;
use bus::{BusError, Subscriber};
use nav::{Heading, NavError, Reading, RobotIo};
use protocol::RobotReply;
use robot::client::{RobotClient, Sent, Watch};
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
}

/// A command the robot carried out, with what it answered.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Done {
    Scan([Reading; 3]),
    Move(Heading),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Body {
    pub cell: Cell,
    /// The direction of the last move (docs/controller.md#step-1-sense).
    pub heading: Heading,
}

/// A wait for a robot reply also wakes on `status`; a restart noticed there
/// abandons the command (the run rewinds).
struct Restarts<'a>(&'a Shared);

impl Watch for Restarts<'_> {
    fn wait(
        &mut self,
        replies: &Subscriber<RobotReply>,
        timeout: Duration,
    ) -> Result<(), BusError> {
        let p = self.0.borrow();
        bus::wait_any(&[replies, p.subscriber()], timeout).map(|_| ())
    }
    fn abandon(&mut self) -> Option<String> {
        let restarted = self.0.borrow_mut().poll() || self.0.borrow().pending();
        restarted.then(|| "a process restarted".to_string())
    }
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
        })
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
    pub fn rewind_to(
        &mut self,
        cell: Cell,
        heading: Heading,
        scans: u64,
        physical: bool,
    ) -> Result<(), String> {
        if physical {
            // A replay cut short by this rewind: the robot did the rest too.
            for d in std::mem::take(&mut self.replay) {
                if let Done::Move(dir) = d {
                    self.body.cell = dir.step(self.body.cell).unwrap_or(self.body.cell);
                    self.body.heading = dir;
                }
                self.done.push(d);
            }
            // What the robot did since the checkpoint is replayed, not done again:
            // it must lead from the checkpoint's cell to where the robot is.
            let Some(from) = self.nth_scan(scans) else {
                // No log back to there (a restarted planner): only if it never moved.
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
                return Ok(());
            };
            let mut end = cell;
            for d in &self.done[from..] {
                if let Done::Move(dir) = d {
                    end = dir.step(end).unwrap_or(end);
                }
            }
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
            self.body = Body { cell, heading };
            return Ok(());
        }
        // The reset puts the simulator where it belongs whatever a pending move
        // did; that move's reply, if any, is ignored (another seq).
        self.unsent = None;
        if let Some((s, _)) = self.pending.take() {
            self.client.forget(&s);
        }
        self.confirmed_moves = self.sent_moves;
        self.drop_prefetched();
        let scans = u32::try_from(scans)
            .map_err(|_| format!("reset after {scans} scans: more than a RobotCmd carries"))?;
        let peers = self.peers.clone();
        self.client
            .reset_watching(cell, heading, scans, &mut Restarts(&peers))
            .map_err(|e| format!("reset to {cell:?} {heading}: {e}"))?;
        self.body = Body { cell, heading };
        Ok(())
    }

    /// The next command is a scan (the planner knows: every step starts with
    /// one): send it now, so that the simulator answers while the core is busy.
    /// Only where moves are deferred (the simulator in lockstep); a physical
    /// robot scans when asked.
    pub fn prefetch_scan(&mut self) -> Result<(), NavError> {
        if !self.defer_moves || self.prefetched.is_some() {
            return Ok(());
        }
        self.send_unsent()?;
        let t = std::time::Instant::now();
        let sent = self.client.send(robot::service::Command::Scan);
        self.in_requests += t.elapsed();
        self.prefetched = Some(sent.map_err(robot_err)?);
        Ok(())
    }

    fn send_unsent(&mut self) -> Result<(), NavError> {
        let Some(dir) = self.unsent.take() else {
            return Ok(());
        };
        let t = std::time::Instant::now();
        let sent = self.client.send(robot::service::Command::Move(dir));
        self.in_requests += t.elapsed();
        self.pending = Some((sent.map_err(robot_err)?, dir));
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

    /// Dead reckoning, as robot-link does; off the top/left edge the cell is kept
    /// (the sim refuses such a move, so only a physical robot gets here).
    fn moved(&mut self, dir: Heading) {
        self.confirmed_moves = self.sent_moves;
        if let Some(c) = dir.step(self.body.cell) {
            self.body.cell = c;
        }
        self.body.heading = dir;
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
            return Ok(r.map(reading));
        }
        self.settle()?;
        let peers = self.peers.clone();
        let t = std::time::Instant::now();
        let r = match self.prefetched.take() {
            Some(s) => self.client.finish_scan(&s, &mut Restarts(&peers)),
            None => self.client.scan_watching(&mut Restarts(&peers)),
        };
        self.in_requests += t.elapsed();
        let r = r.map_err(robot_err)?;
        if !self.defer_moves {
            self.done.push(Done::Scan(r));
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
        let t = std::time::Instant::now();
        let peers = self.peers.clone();
        let r = self.client.step_watching(dir, &mut Restarts(&peers));
        self.in_requests += t.elapsed();
        r.map_err(robot_err)?;
        self.moved(dir);
        self.done.push(Done::Move(dir));
        Ok(())
    }

    fn settle(&mut self) -> Result<(), NavError> {
        self.send_unsent()?;
        let Some((sent, dir)) = self.pending.take() else {
            return Ok(());
        };
        let peers = self.peers.clone();
        let t = std::time::Instant::now();
        let r = self.client.finish_step(&sent, &mut Restarts(&peers));
        self.in_requests += t.elapsed();
        r.map_err(robot_err)?;
        self.moved(dir);
        Ok(())
    }
}
