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
        })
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
    /// that count. The physical robot cannot be carried back: Err unless it is
    /// already there.
    pub fn rewind_to(
        &mut self,
        cell: Cell,
        heading: Heading,
        scans: u64,
        physical: bool,
    ) -> Result<(), String> {
        if physical {
            if self.body.cell != cell {
                return Err(format!(
                    "the robot is at cell {:?} but the checkpoint has it at {:?}: a physical robot cannot be moved back automatically",
                    self.body.cell, cell
                ));
            }
            self.body.heading = heading;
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
        self.settle()?;
        let peers = self.peers.clone();
        let t = std::time::Instant::now();
        let r = match self.prefetched.take() {
            Some(s) => self.client.finish_scan(&s, &mut Restarts(&peers)),
            None => self.client.scan_watching(&mut Restarts(&peers)),
        };
        self.in_requests += t.elapsed();
        Ok(r.map_err(robot_err)?.map(reading))
    }

    fn step(&mut self, dir: Heading) -> Result<(), NavError> {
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
