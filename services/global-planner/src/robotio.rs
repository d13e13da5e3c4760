//! [`nav::RobotIo`] over the bus: `robot/cmd` with a seq, wait for the `robot/reply`
//! with the same seq; resend on timeout (robot services answer a repeated seq
//! idempotently), fail clearly after the retries.
use crate::peers::Shared;
use bus::{Bus, Publisher, Subscriber};
use nav::{Heading, NavError, Reading, RobotIo};
use protocol::{topics, CmdKind, ReplyKind, RobotCmd, RobotReply};
use std::time::{Duration, Instant};

pub struct BusRobot {
    cmd: Publisher<RobotCmd>,
    reply: Subscriber<RobotReply>,
    seq: u64,
    pub timeout: Duration,
    pub retries: u32,
    pub resends: u64,
    pub requests: u64,
    /// Where the planner believes the robot's body is (cell, heading).
    pub body: Body,
    /// Simulator sensing: before a scan, turn the robot (a Reset to its own cell) when
    /// its body heading differs from the controller's. The controller reverses its
    /// heading at a dead end without a move, and robot-sim scans relative to its body,
    /// while docs/controller.md#navigation-controller simulator sensing (and the in-process run) uses the controller's
    /// heading. Off for physical-robot sensing, which keeps the original's behaviour.
    pub realign: bool,
    pub realigns: u64,
    peers: Shared,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Body {
    pub cell: (i32, i32),
    pub heading: Heading,
    /// False after a resume: the robot's heading is unknown until the first realign.
    pub synced: bool,
}

fn robot_err(e: impl std::fmt::Display) -> NavError {
    NavError::Robot(e.to_string())
}

impl BusRobot {
    /// `first_seq`: robot services cache replies by seq, so a restarted planner must
    /// not reuse the seqs of its previous life (see `main`: derived from the clock).
    pub fn open(
        bus: &Bus,
        timeout: Duration,
        retries: u32,
        first_seq: u64,
        peers: Shared,
    ) -> anyhow::Result<BusRobot> {
        Ok(BusRobot {
            reply: bus.subscriber(topics::ROBOT_REPLY)?,
            cmd: bus.publisher(topics::ROBOT_CMD)?,
            seq: first_seq.saturating_sub(1),
            timeout,
            retries,
            resends: 0,
            requests: 0,
            body: Body {
                cell: (0, 0),
                heading: Heading::Down,
                synced: false,
            },
            realign: false,
            realigns: 0,
            peers,
        })
    }

    /// Put the robot at `cell` facing `heading` (a rewind). Simulator: a Reset. The
    /// physical robot cannot be carried back: Err unless it is already there.
    pub fn rewind_to(
        &mut self,
        cell: (i32, i32),
        heading: Heading,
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
        self.body = Body {
            cell,
            heading,
            synced: false,
        };
        let r = self
            .request(CmdKind::Reset, heading)
            .map_err(|e| format!("reset to {cell:?} {heading}: {e}"))?;
        match r.kind() {
            Ok(ReplyKind::MoveDone) => {
                self.body.synced = true;
                Ok(())
            }
            _ => Err(format!(
                "reset to {cell:?} {heading} refused: {}",
                r.detail.as_str()
            )),
        }
    }

    pub fn wait_for_robot(&self, timeout: Duration) -> bool {
        self.cmd.wait_for_subscribers(1, timeout)
    }

    fn request(&mut self, kind: CmdKind, dir: Heading) -> Result<RobotReply, NavError> {
        self.seq += 1;
        self.requests += 1;
        let (x, y) = self.body.cell;
        let cmd = RobotCmd {
            seq: self.seq,
            kind: kind.code(),
            direction: dir.code(),
            _pad: [0; 2],
            // Reset only (the robot's own cell); ignored otherwise.
            x,
            y,
        };
        for attempt in 0..=self.retries {
            if attempt > 0 {
                self.resends += 1;
                tracing::warn!(seq = cmd.seq, attempt, ?kind, "no robot/reply; resending");
            }
            self.cmd.send(&cmd).map_err(robot_err)?;
            let deadline = Instant::now() + self.timeout;
            loop {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                {
                    let p = self.peers.borrow();
                    bus::wait_any(&[&self.reply, p.subscriber()], deadline - now)
                        .map_err(robot_err)?;
                }
                if self.peers.borrow_mut().poll() || self.peers.borrow().pending() {
                    return Err(NavError::Robot(format!(
                        "{kind:?} seq {} abandoned: a process restarted",
                        cmd.seq
                    )));
                }
                while let Some(r) = self.reply.try_recv().map_err(robot_err)? {
                    if r.seq == cmd.seq {
                        return Ok(r);
                    }
                    tracing::debug!(got = r.seq, want = cmd.seq, "stale robot/reply ignored");
                }
            }
        }
        Err(NavError::Robot(format!(
            "{kind:?} {dir} (seq {}): no robot/reply after {} tries of {:?}: is robot-sim / robot-link running?",
            cmd.seq,
            self.retries + 1,
            self.timeout
        )))
    }
}

fn reading(code: u8) -> Result<Reading, NavError> {
    match Reading::from_code(code) {
        // A lost reading: do not drive into the unknown.
        Some(Reading::Missing) => {
            tracing::warn!("scan reading missing; treated as obstacle");
            Ok(Reading::Obstacle)
        }
        Some(r) => Ok(r),
        None => Err(NavError::Robot(format!("scan reading code {code} unknown"))),
    }
}

impl RobotIo for BusRobot {
    fn scan(&mut self, heading: Heading) -> Result<[Reading; 3], NavError> {
        // The controller's heading travels in `direction`: readings are right, front,
        // left of it (the in-process simulator uses the same).
        if self.realign && (!self.body.synced || self.body.heading != heading) {
            let r = self.request(CmdKind::Reset, heading)?;
            match r.kind().map_err(robot_err)? {
                ReplyKind::MoveDone => {}
                ReplyKind::Error => {
                    return Err(NavError::Robot(format!(
                        "turn to {heading} failed: {}",
                        r.detail.as_str()
                    )))
                }
                k => {
                    return Err(NavError::Robot(format!(
                        "turn to {heading} answered with {k:?}"
                    )))
                }
            }
            self.body.heading = heading;
            self.body.synced = true;
            self.realigns += 1;
        }
        let r = self.request(CmdKind::Scan, heading)?;
        match r.kind().map_err(robot_err)? {
            ReplyKind::Scan => Ok([
                reading(r.readings[0])?,
                reading(r.readings[1])?,
                reading(r.readings[2])?,
            ]),
            ReplyKind::Error => Err(NavError::Robot(format!(
                "scan failed: {}",
                r.detail.as_str()
            ))),
            k => Err(NavError::Robot(format!("scan answered with {k:?}"))),
        }
    }

    fn step(&mut self, dir: Heading) -> Result<(), NavError> {
        let r = self.request(CmdKind::Move, dir)?;
        match r.kind().map_err(robot_err)? {
            ReplyKind::MoveDone => {
                let (dx, dy) = dir.delta();
                self.body.cell.0 += dx as i32;
                self.body.cell.1 += dy as i32;
                self.body.heading = dir;
                Ok(())
            }
            ReplyKind::Error => Err(NavError::Robot(format!(
                "move {dir} failed: {}",
                r.detail.as_str()
            ))),
            k => Err(NavError::Robot(format!("move {dir} answered with {k:?}"))),
        }
    }
}
