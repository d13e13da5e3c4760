//! Planner side of the robot topics: send a `robot/cmd`, wait for the
//! `robot/reply` with the same seq. Works with robot-link and robot-sim alike.
//!
//! A command whose reply does not come within `timeout` is re-sent with the
//! **same** seq: the services answer a seq they already executed from their
//! cache, so a re-send can never move the robot twice.
use crate::service::Command;
use bus::{Bus, BusError, Publisher, Subscriber};
use protocol::{topics, Reading, ReplyKind, RobotCmd, RobotReply};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(
        "robot command seq {seq} ({what}): no reply after {attempts} attempt(s) of {timeout:?}"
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
}

pub struct RobotClient {
    cmds: Publisher<RobotCmd>,
    replies: Subscriber<RobotReply>,
    next_seq: u64,
    /// Per attempt.
    pub timeout: Duration,
    pub attempts: u32,
}

impl RobotClient {
    /// `first_seq`: the first seq to use. A planner resuming from a checkpoint passes
    /// the seq of the command it was waiting for, so the service answers from its cache.
    pub fn new(bus: &Bus, first_seq: u64) -> Result<RobotClient, BusError> {
        Ok(RobotClient {
            replies: bus.subscriber(topics::ROBOT_REPLY)?,
            cmds: bus.publisher(topics::ROBOT_CMD)?,
            next_seq: first_seq.max(1),
            timeout: Duration::from_secs(10),
            attempts: 3,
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
        let seq = self.next_seq;
        self.next_seq += 1;
        let what = crate::service::describe(cmd);
        let msg = cmd.encode(seq);
        for attempt in 1..=self.attempts.max(1) {
            if attempt > 1 {
                tracing::warn!(seq, attempt, "no robot reply; re-sending the same seq");
            }
            self.cmds.send(&msg)?;
            let end = Instant::now() + self.timeout;
            while let Some(left) = end.checked_duration_since(Instant::now()) {
                let Some(r) = self.replies.recv_timeout(left)? else {
                    break;
                };
                if r.seq != seq {
                    tracing::debug!(got = r.seq, want = seq, "ignoring reply to another command");
                    continue;
                }
                return match r.kind() {
                    Ok(ReplyKind::Error) => Err(ClientError::Robot {
                        seq,
                        what,
                        detail: r.detail.as_str().into_owned(),
                    }),
                    Ok(_) => Ok(r),
                    Err(e) => Err(ClientError::BadReply {
                        seq,
                        detail: e.to_string(),
                    }),
                };
            }
        }
        Err(ClientError::NoReply {
            seq,
            what,
            attempts: self.attempts.max(1),
            timeout: self.timeout,
        })
    }

    /// Scan: right, front, left.
    pub fn scan(&mut self) -> Result<[Reading; 3], ClientError> {
        let r = self.call(Command::Scan)?;
        if r.kind().ok() != Some(ReplyKind::Scan) {
            return Err(ClientError::BadReply {
                seq: r.seq,
                detail: format!("kind {} to a scan", r.kind),
            });
        }
        r.readings().map_err(|e| ClientError::BadReply {
            seq: r.seq,
            detail: e.to_string(),
        })
    }

    pub fn step(&mut self, d: protocol::Heading) -> Result<(), ClientError> {
        self.call(Command::Move(d)).map(|_| ())
    }
}
