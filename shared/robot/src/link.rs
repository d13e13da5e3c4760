//! Blocking UDP client for the physical robot (docs/protocols.md#robot-udp-protocol).
//!
//! One socket, bound to the host's reply port (8889), sends commands to the robot
//! (8888) and receives the scan readings. The protocol has no sequence numbers and
//! no acknowledgements, which decides the policy:
//!
//! * **Moves are never re-sent**: there is no ack, so a re-send could drive two
//!   cells. A move is "done" when `move_time` has passed (3.2 s on the real robot).
//! * **Scans are re-sent** after `scan_timeout` if fewer than three readings came,
//!   or if the robot sent something that is not a reading (then the order of the
//!   three can no longer be trusted). Before every send the socket is drained, and
//!   after a failed attempt the link waits until the robot has been quiet for
//!   `settle`, so late replies of an earlier attempt are discarded instead of
//!   being taken for the next scan's. On a retried attempt the link also lingers
//!   `settle` after the third reading: a fourth datagram means old and new replies
//!   were interleaved, and the attempt is discarded.
//! * Datagrams from any address other than the robot's IP are counted and ignored.
//!
//! Every failure is a [`LinkError`]; every wait is bounded.
use crate::wire::{self, HostByte, SensorByte, WireError};
use protocol::{Heading, LinkHealth};
use std::io::ErrorKind;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct LinkConfig {
    /// The robot's command address (default 192.168.4.1:8888).
    pub robot: SocketAddr,
    /// Where the host listens for readings (default 0.0.0.0:8889; port 0 = ephemeral).
    pub bind: SocketAddr,
    /// How long a move takes (no reply comes; default 3.2 s).
    pub move_time: Duration,
    /// Per attempt: how long to wait for all three readings.
    pub scan_timeout: Duration,
    /// Scan attempts in total (1 = no retry).
    pub scan_attempts: u32,
    /// Quiet time that ends a failed attempt, and the linger after a retried one.
    pub settle: Duration,
    /// Accept readings only from the robot's IP.
    pub check_source: bool,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            robot: wire::default_robot_addr(),
            bind: SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), wire::HOST_PORT),
            move_time: wire::MOVE_TIME,
            scan_timeout: Duration::from_millis(1000),
            scan_attempts: 3,
            settle: Duration::from_millis(200),
            check_source: true,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("robot link socket: {0}")]
    Io(#[from] std::io::Error),
    #[error("scan failed after {attempts} attempt(s) to {robot}: {last}")]
    ScanFailed {
        attempts: u32,
        robot: SocketAddr,
        last: String,
    },
}

/// Counters of the link's health (published as `protocol::LinkHealth`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Health {
    /// Commands handled (moves + scans, not counting re-sends).
    pub requests: u64,
    pub moves: u64,
    pub scans: u64,
    /// Scan attempts that did not get three readings in time.
    pub timeouts: u64,
    /// Scan re-sends.
    pub retries: u64,
    /// Datagrams that were not a reading from the robot (length, byte, sender).
    pub bad_datagrams: u64,
    /// Well-formed readings discarded as belonging to an earlier attempt or a move.
    pub stale: u64,
    pub failed_scans: u64,
    pub last_rtt: Duration,
    pub max_rtt: Duration,
}

impl Health {
    pub fn message(&self, seq: u64) -> LinkHealth {
        LinkHealth {
            seq,
            last_rtt_us: self.last_rtt.as_micros() as u64,
            max_rtt_us: self.max_rtt.as_micros() as u64,
            requests: self.requests,
            timeouts: self.timeouts,
            retries: self.retries,
            bad_datagrams: self.bad_datagrams,
        }
    }
}

pub struct RobotLink {
    socket: UdpSocket,
    cfg: LinkConfig,
    health: Health,
}

enum Got {
    Reading(SensorByte),
    /// From the robot but not a reading.
    Garbage(WireError),
    /// Not from the robot: ignored.
    Foreign,
    Nothing,
}

impl RobotLink {
    pub fn open(cfg: LinkConfig) -> Result<RobotLink, LinkError> {
        let socket = UdpSocket::bind(cfg.bind)?;
        tracing::info!(local = %socket.local_addr()?, robot = %cfg.robot, "robot link open");
        Ok(RobotLink {
            socket,
            cfg,
            health: Health::default(),
        })
    }
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }
    pub fn config(&self) -> &LinkConfig {
        &self.cfg
    }
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// Receive one datagram, waiting at most `timeout` (zero = poll).
    fn recv(&mut self, timeout: Duration) -> Result<Got, LinkError> {
        let mut buf = [0u8; 1500];
        if timeout.is_zero() {
            self.socket.set_nonblocking(true)?;
        } else {
            self.socket.set_nonblocking(false)?;
            self.socket.set_read_timeout(Some(timeout))?;
        }
        let r = self.socket.recv_from(&mut buf);
        if timeout.is_zero() {
            self.socket.set_nonblocking(false)?;
        }
        let (n, from) = match r {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock
                        | ErrorKind::TimedOut
                        | ErrorKind::ConnectionRefused
                        | ErrorKind::Interrupted
                ) =>
            {
                return Ok(Got::Nothing)
            }
            Err(e) => return Err(e.into()),
        };
        let robot_ip = self.cfg.check_source.then_some(self.cfg.robot.ip());
        Ok(match SensorByte::decode_from(&buf[..n], from, robot_ip) {
            Ok(r) => Got::Reading(r),
            Err(e @ WireError::UnexpectedSource { .. }) => {
                self.health.bad_datagrams += 1;
                tracing::warn!(error = %e, "robot link: ignoring datagram");
                Got::Foreign
            }
            Err(e) => {
                self.health.bad_datagrams += 1;
                tracing::warn!(error = %e, from = %from, "robot link: bad datagram from the robot");
                Got::Garbage(e)
            }
        })
    }

    /// Discard whatever is queued. Returns how many datagrams.
    fn drain(&mut self) -> Result<u32, LinkError> {
        let mut n = 0;
        loop {
            match self.recv(Duration::ZERO)? {
                Got::Nothing => return Ok(n),
                Got::Reading(_) => {
                    self.health.stale += 1;
                    n += 1
                }
                Got::Garbage(_) | Got::Foreign => n += 1,
            }
        }
    }

    /// Discard everything until the robot has been quiet for `settle` (bounded:
    /// at most `scan_timeout + settle` in all).
    fn quiet(&mut self) -> Result<(), LinkError> {
        let cap = Instant::now() + self.cfg.scan_timeout + self.cfg.settle;
        let mut quiet_until = Instant::now() + self.cfg.settle;
        loop {
            let now = Instant::now();
            let end = quiet_until.min(cap);
            if now >= end {
                return Ok(());
            }
            match self.recv(end - now)? {
                Got::Nothing => {}
                Got::Reading(_) => {
                    self.health.stale += 1;
                    quiet_until = Instant::now() + self.cfg.settle;
                }
                Got::Garbage(_) | Got::Foreign => quiet_until = Instant::now() + self.cfg.settle,
            }
        }
    }

    fn send(&mut self, b: HostByte) -> Result<(), LinkError> {
        self.socket.send_to(&b.encode(), self.cfg.robot)?;
        Ok(())
    }

    /// Send a move and wait the move time (the robot does not answer moves).
    /// `on_wire` runs once the byte was handed to the socket (robot-link's journal
    /// marks it: from then on the robot may be driving).
    pub fn send_move(&mut self, d: Heading, on_wire: &mut dyn FnMut()) -> Result<(), LinkError> {
        self.health.requests += 1;
        self.health.moves += 1;
        self.drain()?;
        self.send(HostByte::of_direction(d))?;
        on_wire();
        self.wait_out(self.cfg.move_time)
    }

    /// Wait `left` of a move: anything arriving while the robot drives is not an
    /// answer to anything.
    pub fn wait_out(&mut self, left: Duration) -> Result<(), LinkError> {
        let end = Instant::now() + left;
        loop {
            let now = Instant::now();
            if now >= end {
                return Ok(());
            }
            if let Got::Reading(_) = self.recv(end - now)? {
                self.health.stale += 1;
            }
        }
    }

    /// Scan: the three readings in wire order right, front, left.
    pub fn scan(&mut self) -> Result<[SensorByte; 3], LinkError> {
        self.health.requests += 1;
        self.health.scans += 1;
        let mut last = String::new();
        for attempt in 1..=self.cfg.scan_attempts.max(1) {
            if attempt > 1 {
                self.health.retries += 1;
                tracing::info!(attempt, reason = %last, "robot link: re-sending scan");
            }
            let stale = self.drain()?;
            if stale > 0 {
                tracing::debug!(stale, "robot link: discarded queued datagrams before scan");
            }
            self.send(HostByte::Scan)?;
            let t0 = Instant::now();
            let deadline = t0 + self.cfg.scan_timeout;
            let mut got: Vec<SensorByte> = Vec::with_capacity(3);
            let mut garbage = None;
            while got.len() < wire::READINGS {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                match self.recv(deadline - now)? {
                    Got::Reading(r) => got.push(r),
                    Got::Garbage(e) => {
                        garbage = Some(e);
                        break;
                    }
                    Got::Foreign | Got::Nothing => {}
                }
            }
            let rtt = t0.elapsed();
            if let Some(e) = garbage {
                last = format!("attempt {attempt}: robot sent {e}");
                self.quiet()?;
                continue;
            }
            if got.len() < wire::READINGS {
                self.health.timeouts += 1;
                last = format!(
                    "attempt {attempt}: {} of 3 readings within {} ms",
                    got.len(),
                    self.cfg.scan_timeout.as_millis()
                );
                self.quiet()?;
                continue;
            }
            if attempt > 1 {
                // After a failed attempt, replies of the earlier scan may still be in
                // flight: a fourth datagram means these three may be interleaved.
                let end = Instant::now() + self.cfg.settle;
                let mut extra = false;
                while Instant::now() < end {
                    match self.recv(end.saturating_duration_since(Instant::now()))? {
                        Got::Reading(_) | Got::Garbage(_) => {
                            extra = true;
                            break;
                        }
                        _ => {}
                    }
                }
                if extra {
                    self.health.stale += 1;
                    last = format!(
                        "attempt {attempt}: more than 3 datagrams (late replies interleaved)"
                    );
                    self.quiet()?;
                    continue;
                }
            }
            self.health.last_rtt = rtt;
            self.health.max_rtt = self.health.max_rtt.max(rtt);
            return Ok([got[0], got[1], got[2]]);
        }
        self.health.failed_scans += 1;
        Err(LinkError::ScanFailed {
            attempts: self.cfg.scan_attempts.max(1),
            robot: self.cfg.robot,
            last,
        })
    }
}
