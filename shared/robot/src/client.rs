//! The planner side of the robot topics, the one robot command client: send a
//! `robot/cmd` with a seq, wait for the `robot/reply` with the same seq. Works with
//! robot-link and robot-sim alike; the global-planner and the tests use it.
//!
//! A command whose reply does not come within `timeout` is re-sent with the
//! **same** seq: the services answer a seq they already executed from their
//! cache, so a re-send can never move the robot twice. A [`Watch`] can cut a wait
//! short (the planner abandons a command when a process restarts).
use crate::service::Command;
use bus::{Bus, BusError, Publisher, Subscriber};
use protocol::{topics, Reading, ReplyKind, RobotCmd, RobotReply};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(
        "robot command seq {seq} ({what}): no robot/reply after {attempts} attempt(s) of {timeout:?}: is robot-sim / robot-link running?"
    )]
    NoReply {
        seq: u64,
        what: String,
        attempts: u32,
        timeout: Duration,
    },
    #[error("robot command seq {seq} ({what}) failed: {detail}")]
    Robot {
        seq: u64,
        what: String,
        detail: String,
    },
    #[error("robot command seq {seq}: bad reply: {detail}")]
    BadReply { seq: u64, detail: String },
    #[error("robot command seq {seq} ({what}) abandoned: {why}")]
    Abandoned { seq: u64, what: String, why: String },
}

/// What else a wait for a reply watches.
pub trait Watch {
    /// Block until `replies` has a message or this watch has news, at most `timeout`
    /// (returning early is harmless).
    fn wait(&mut self, replies: &Subscriber<RobotReply>, timeout: Duration)
        -> Result<(), BusError>;
    /// `Some(why)`: give the command up now.
    fn abandon(&mut self) -> Option<String>;
}

/// Wait for the reply only.
pub struct NoWatch;

impl Watch for NoWatch {
    fn wait(
        &mut self,
        replies: &Subscriber<RobotReply>,
        timeout: Duration,
    ) -> Result<(), BusError> {
        bus::wait_any(&[replies], timeout).map(|_| ())
    }
    fn abandon(&mut self) -> Option<String> {
        None
    }
}

/// A reply as the caller sees it: robot errors and undecodable kinds are errors.
fn reply_result(r: RobotReply, seq: u64, what: &str) -> Result<RobotReply, ClientError> {
    match r.kind() {
        Ok(ReplyKind::Error) => Err(ClientError::Robot {
            seq,
            what: what.to_string(),
            detail: r.detail.as_str().into_owned(),
        }),
        Ok(_) => Ok(r),
        Err(e) => Err(ClientError::BadReply {
            seq,
            detail: e.to_string(),
        }),
    }
}

/// A command sent and not answered yet ([`RobotClient::send`]).
pub struct Sent {
    pub seq: u64,
    what: String,
    msg: RobotCmd,
}

impl Sent {
    /// The command sent.
    pub fn command(&self) -> Option<crate::service::Command> {
        crate::service::Command::decode(&self.msg).ok()
    }
}

pub struct RobotClient {
    cmds: Publisher<RobotCmd>,
    replies: Subscriber<RobotReply>,
    next_seq: u64,
    /// Per attempt.
    pub timeout: Duration,
    pub attempts: u32,
    /// Commands sent (not counting re-sends).
    pub requests: u64,
    /// Re-sends after a timeout.
    pub resends: u64,
    /// Seqs sent and not finished; a reply to one of them that arrives while
    /// another is awaited waits in `early` (two commands in flight: a move and
    /// the scan after it).
    open: Vec<u64>,
    early: Vec<RobotReply>,
}

impl RobotClient {
    /// `first_seq`: the first seq to use. Robot services answer a seq they already
    /// executed from their cache, so a restarted planner must start past the seqs of
    /// its previous life.
    pub fn new(bus: &Bus, first_seq: u64) -> Result<RobotClient, BusError> {
        Ok(RobotClient {
            replies: bus.subscriber(topics::ROBOT_REPLY)?,
            cmds: bus.publisher(topics::ROBOT_CMD)?,
            next_seq: first_seq.max(1),
            timeout: Duration::from_secs(10),
            attempts: 3,
            requests: 0,
            resends: 0,
            open: Vec::new(),
            early: Vec::new(),
        })
    }
    /// Wait until the robot service subscribes to commands.
    pub fn wait_for_robot(&self, timeout: Duration) -> bool {
        self.cmds.wait_for_subscribers(1, timeout)
    }
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Send `cmd` and return its reply (error replies become [`ClientError::Robot`]).
    pub fn call(&mut self, cmd: Command) -> Result<RobotReply, ClientError> {
        self.call_watching(cmd, &mut NoWatch)
    }

    /// [`call`](Self::call), giving up early when `watch` says so.
    pub fn call_watching(
        &mut self,
        cmd: Command,
        watch: &mut dyn Watch,
    ) -> Result<RobotReply, ClientError> {
        let sent = self.send(cmd)?;
        self.finish(&sent, watch)
    }

    /// Send `cmd` (a new seq) without waiting for its reply: [`finish`](Self::finish)
    /// waits (and re-sends). Meanwhile the robot executes while the caller works.
    pub fn send(&mut self, cmd: Command) -> Result<Sent, ClientError> {
        let seq = self.next_seq;
        self.next_seq += 1;
        self.send_with_seq(seq, cmd)
    }

    /// Send `cmd` with a seq of the caller's: a command an earlier client sent and
    /// got no answer to (the service answers it from its cache if it ran it).
    /// With a new seq, use [`send`](Self::send).
    pub fn send_with_seq(&mut self, seq: u64, cmd: Command) -> Result<Sent, ClientError> {
        self.requests += 1;
        let sent = Sent {
            seq,
            what: crate::service::describe(cmd),
            msg: cmd.encode(seq),
        };
        self.cmds.send(&sent.msg)?;
        self.open.push(seq);
        Ok(sent)
    }

    /// Holds back the commands' doorbell (`true`) until released (`false`),
    /// which rings once: the robot service wakes once for a move and the scan
    /// after it ([`bus::Publisher::hold_rings`]). Waiting for a reply while held
    /// would leave the service asleep: release first.
    pub fn hold_rings(&mut self, hold: bool) {
        self.cmds.hold_rings(hold);
    }

    /// Send a command again with its seq, as in flight again: to a restarted robot
    /// service, whose reply cache is empty (not counted as a re-send after a
    /// timeout).
    pub fn resend(&mut self, sent: &Sent) -> Result<(), ClientError> {
        self.cmds.send(&sent.msg)?;
        if !self.open.contains(&sent.seq) {
            self.open.push(sent.seq);
        }
        Ok(())
    }

    /// Give up on a command sent: its reply, if one comes, is ignored.
    pub fn forget(&mut self, sent: &Sent) {
        self.open.retain(|&s| s != sent.seq);
        self.early.retain(|r| r.seq != sent.seq);
    }

    /// Wait for the reply to a [`send`](Self::send); re-sent with the same seq after
    /// each `timeout`, up to `attempts` sends in all. Error replies become
    /// [`ClientError::Robot`].
    pub fn finish(
        &mut self,
        sent: &Sent,
        watch: &mut dyn Watch,
    ) -> Result<RobotReply, ClientError> {
        let r = self.await_reply(sent, watch);
        self.forget(sent);
        r
    }

    fn await_reply(
        &mut self,
        sent: &Sent,
        watch: &mut dyn Watch,
    ) -> Result<RobotReply, ClientError> {
        let (seq, what) = (sent.seq, &sent.what);
        if let Some(i) = self.early.iter().position(|r| r.seq == seq) {
            let r = self.early.remove(i);
            return reply_result(r, seq, what);
        }
        let attempts = self.attempts.max(1);
        for attempt in 1..=attempts {
            if attempt > 1 {
                self.resends += 1;
                tracing::warn!(seq, attempt, %what, "no robot/reply; re-sending the same seq");
                self.cmds.send(&sent.msg)?;
            }
            let end = Instant::now() + self.timeout;
            while let Some(left) = end.checked_duration_since(Instant::now()) {
                if left.is_zero() {
                    break;
                }
                watch.wait(&self.replies, left)?;
                // The answer first: one that came before a restart is the
                // command's outcome (a physical move it reports was made).
                while let Some(r) = self.replies.try_recv()? {
                    if r.seq == seq {
                        return reply_result(r, seq, what);
                    }
                    if self.open.contains(&r.seq) {
                        if !self.early.iter().any(|e| e.seq == r.seq) {
                            self.early.push(r);
                        }
                        continue;
                    }
                    tracing::debug!(got = r.seq, want = seq, "ignoring reply to another command");
                }
                if let Some(why) = watch.abandon() {
                    return Err(ClientError::Abandoned {
                        seq,
                        what: what.clone(),
                        why,
                    });
                }
            }
        }
        Err(ClientError::NoReply {
            seq,
            what: what.clone(),
            attempts,
            timeout: self.timeout,
        })
    }

    /// Scan: right, front, left of the robot's body.
    pub fn scan(&mut self) -> Result<[Reading; 3], ClientError> {
        self.scan_watching(&mut NoWatch)
    }

    pub fn scan_watching(&mut self, watch: &mut dyn Watch) -> Result<[Reading; 3], ClientError> {
        let sent = self.send(Command::Scan)?;
        self.finish_scan(&sent, watch)
    }

    /// [`finish`](Self::finish) for a scan: its readings.
    pub fn finish_scan(
        &mut self,
        sent: &Sent,
        watch: &mut dyn Watch,
    ) -> Result<[Reading; 3], ClientError> {
        let r = self.finish(sent, watch)?;
        expect_kind(&r, ReplyKind::Scan, "scan")?;
        r.readings().map_err(|e| ClientError::BadReply {
            seq: r.seq,
            detail: e.to_string(),
        })
    }

    /// Turn to `d` and move one cell.
    pub fn step(&mut self, d: protocol::Heading) -> Result<(), ClientError> {
        self.step_watching(d, &mut NoWatch)
    }

    pub fn step_watching(
        &mut self,
        d: protocol::Heading,
        watch: &mut dyn Watch,
    ) -> Result<(), ClientError> {
        let sent = self.send(Command::Move(d))?;
        self.finish_step(&sent, watch)
    }

    /// [`finish`](Self::finish) for a move: its reply must be MoveDone.
    pub fn finish_step(&mut self, sent: &Sent, watch: &mut dyn Watch) -> Result<(), ClientError> {
        let r = self.finish(sent, watch)?;
        expect_kind(&r, ReplyKind::MoveDone, "move")
    }

    /// Put the robot (simulator) / tell robot-link where the robot is (physical),
    /// `scans` scans into the run (a simulator's world events follow that count).
    pub fn reset_watching(
        &mut self,
        cell: vocab::Cell,
        heading: protocol::Heading,
        scans: u32,
        watch: &mut dyn Watch,
    ) -> Result<(), ClientError> {
        let r = self.call_watching(
            Command::Reset {
                cell,
                heading,
                scans,
            },
            watch,
        )?;
        expect_kind(&r, ReplyKind::MoveDone, "reset")
    }
}

fn expect_kind(r: &RobotReply, want: ReplyKind, to: &str) -> Result<(), ClientError> {
    if r.kind().ok() == Some(want) {
        Ok(())
    } else {
        Err(ClientError::BadReply {
            seq: r.seq,
            detail: format!("kind {} to a {to}", r.kind),
        })
    }
}
