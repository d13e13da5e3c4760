//! Firmware emulator: plays the original robot on UDP (docs/protocols.md#robot-udp-protocol).
//!
//! [`Emulator`] is the firmware logic without sockets (deterministic, unit-testable);
//! [`UdpEmulator`] puts it on a UDP socket like the ESP32 bridge.
//!
//! The model: the robot stands in a grid world; everything outside the grid is the
//! arena wall, which the ultrasound reports as an obstacle (code 6). The firmware
//! keeps only its *believed* heading (it has no compass and no position): it starts
//! at down whatever way the robot was put down, and turns by the difference between
//! the commanded direction and that belief. The *physical* pose (cell, heading) is
//! the emulator's ground truth; with the turn logic fixed and the robot put down
//! facing down the two agree.
//!
//! Firmware quirks (docs/protocols.md#robot-udp-protocol, option `quirks`): the turn logic does not wrap modulo 4
//! but turns 90° towards the sign of `target − belief` (codes count counter-clockwise),
//! so facing up a "right" command (3 − 0 > 0) turns left, and up→down or left→right
//! turn 90° instead of 180°.
//!
//! Fault injection ([`Fault`]) for tests: dropped, garbage or late replies, a silent
//! robot, and a restart (the command is lost, the firmware forgets its heading and
//! ignores commands while booting; the robot does not move, it is a physical body).
use crate::geometry;
use crate::wire::{HostByte, SensorByte};
use std::net::{SocketAddr, UdpSocket};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use vocab::{Cell, Heading, Reading, World};

/// An injected fault. Scans and commands are counted from 1 over the emulator's life
/// (every received datagram counts as a command, good or bad).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Fault {
    /// Do not send reply `reply` (0 right, 1 front, 2 left) of scan number `scan`.
    DropReply { scan: u32, reply: usize },
    /// Send `bytes` instead of reply `reply` of scan `scan`.
    Garbage {
        scan: u32,
        reply: usize,
        bytes: Vec<u8>,
    },
    /// Send the replies of scan `scan` only after `delay`.
    Late { scan: u32, delay: Duration },
    /// Ignore `count` commands starting with command number `command`.
    Silent { command: u32, count: u32 },
    /// Reboot on command number `command`: that command is lost, the firmware's
    /// heading belief resets to down, and the next `boot` commands are ignored.
    Restart { command: u32, boot: u32 },
}

impl FromStr for Fault {
    type Err = String;
    /// `drop:SCAN[:REPLY]`, `garbage:SCAN[:REPLY[:BYTE,BYTE..]]`, `late:SCAN:MS`,
    /// `silent:COMMAND:COUNT`, `restart:COMMAND[:BOOT]` (REPLY 0 right, 1 front, 2 left;
    /// defaults REPLY 1, BYTE 0x07, BOOT 0; BYTE decimal or 0x-hex).
    fn from_str(s: &str) -> Result<Fault, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let num = |i: usize, what: &str| -> Result<u32, String> {
            let t = parts
                .get(i)
                .ok_or_else(|| format!("fault `{s}`: missing {what}"))?;
            t.parse::<u32>()
                .map_err(|_| format!("fault `{s}`: {what} `{t}` is not a number"))
        };
        let opt = |i: usize, what: &str, default: u32| -> Result<u32, String> {
            if parts.len() > i {
                num(i, what)
            } else {
                Ok(default)
            }
        };
        let reply = |i: usize| -> Result<usize, String> {
            let r = opt(i, "reply index", 1)?;
            if r > 2 {
                return Err(format!(
                    "fault `{s}`: reply index {r} must be 0 (right), 1 (front) or 2 (left)"
                ));
            }
            Ok(r as usize)
        };
        let max_parts = |n: usize| -> Result<(), String> {
            if parts.len() > n {
                Err(format!("fault `{s}`: too many `:` fields"))
            } else {
                Ok(())
            }
        };
        let f = match parts[0] {
            "drop" => {
                max_parts(3)?;
                Fault::DropReply {
                    scan: num(1, "scan number")?,
                    reply: reply(2)?,
                }
            }
            "garbage" => {
                max_parts(4)?;
                let bytes = match parts.get(3) {
                    None => vec![0x07],
                    Some(t) => t
                        .split(',')
                        .map(|b| {
                            let v = match b.strip_prefix("0x") {
                                Some(h) => u8::from_str_radix(h, 16),
                                None => b.parse::<u8>(),
                            };
                            v.map_err(|_| format!("fault `{s}`: byte `{b}` is not 0..=255"))
                        })
                        .collect::<Result<Vec<u8>, String>>()?,
                };
                Fault::Garbage {
                    scan: num(1, "scan number")?,
                    reply: reply(2)?,
                    bytes,
                }
            }
            "late" => {
                max_parts(3)?;
                Fault::Late {
                    scan: num(1, "scan number")?,
                    delay: Duration::from_millis(num(2, "delay ms")? as u64),
                }
            }
            "silent" => {
                max_parts(3)?;
                Fault::Silent {
                    command: num(1, "command number")?,
                    count: num(2, "count")?,
                }
            }
            "restart" => {
                max_parts(3)?;
                Fault::Restart {
                    command: num(1, "command number")?,
                    boot: opt(2, "boot count", 0)?,
                }
            }
            other => {
                return Err(format!(
                    "fault `{s}`: unknown kind `{other}` (expected drop, garbage, late, silent or restart)"
                ))
            }
        };
        Ok(f)
    }
}

#[derive(Clone, Debug, Default)]
pub struct EmuConfig {
    /// How long a move keeps the robot busy (it handles nothing else meanwhile).
    pub move_delay: Duration,
    /// Model the firmware's non-wrapping turn logic.
    pub quirks: bool,
    pub faults: Vec<Fault>,
}

/// What the emulator does in answer to one datagram.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Response {
    /// Datagrams to send to the host, in order.
    pub replies: Vec<Vec<u8>>,
    /// Wait this long before sending the replies.
    pub reply_delay: Duration,
    /// Busy (driving) for this long after the replies.
    pub busy: Duration,
}

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct EmuStats {
    pub commands: u32,
    pub scans: u32,
    pub moves: u32,
    /// Moves into an obstacle or the wall (the robot stayed).
    pub bumps: u32,
    pub bad_datagrams: u32,
    /// Commands ignored while silent or booting.
    pub ignored: u32,
    pub restarts: u32,
}

/// The message of robot-emu's last log line, which carries its [`EmuStats`].
pub const STOPPED: &str = "robot-emu stopped";

/// (moves, bumps) from the last [`STOPPED`] line of a robot-emu log, if it has
/// one: what the emulated robot did, for comparing a disturbed run with an
/// undisturbed one (a move driven twice shows here even where the outputs do
/// not).
pub fn logged_motion(log: &str) -> Option<(u64, u64)> {
    let stats = log.lines().rev().find(|l| l.contains(STOPPED))?;
    let field = |name: &str| -> Option<u64> {
        let i = stats.find(&format!("{name}: "))? + name.len() + 2;
        stats[i..]
            .split(|c: char| !c.is_ascii_digit())
            .next()?
            .parse()
            .ok()
    };
    Some((field("moves")?, field("bumps")?))
}

pub struct Emulator {
    world: World,
    cell: Cell,
    heading: Heading,
    believed: Heading,
    cfg: EmuConfig,
    deaf_until: u32,
    stats: EmuStats,
}

/// The firmware's heading after power-on (docs/protocols.md#robot-udp-protocol).
pub const FIRMWARE_START_HEADING: Heading = Heading::Down;

impl Emulator {
    /// A robot standing on the world's start cell, physically facing the world's heading.
    pub fn new(world: World, cfg: EmuConfig) -> Emulator {
        Emulator {
            cell: world.start,
            heading: world.heading,
            believed: FIRMWARE_START_HEADING,
            world,
            cfg,
            deaf_until: 0,
            stats: EmuStats::default(),
        }
    }
    /// Physical pose (ground truth).
    pub fn pose(&self) -> (Cell, Heading) {
        (self.cell, self.heading)
    }
    /// The firmware's believed heading.
    pub fn believed_heading(&self) -> Heading {
        self.believed
    }
    pub fn stats(&self) -> &EmuStats {
        &self.stats
    }
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The three reading bytes the sensor would give now (right, front, left).
    pub fn readings(&self) -> [SensorByte; 3] {
        geometry::sensor_directions(self.heading).map(|d| match self.world.sight(self.cell, d) {
            Reading::Free => SensorByte::Free,
            // The ultrasound sees the arena wall like any obstacle.
            _ => SensorByte::Obstacle,
        })
    }

    /// Handle one datagram from the host.
    pub fn handle(&mut self, datagram: &[u8]) -> Response {
        self.stats.commands += 1;
        let n = self.stats.commands;
        if n < self.deaf_until {
            self.stats.ignored += 1;
            tracing::info!(command = n, "emulator: booting, command ignored");
            return Response::default();
        }
        for f in &self.cfg.faults {
            match *f {
                Fault::Silent { command, count }
                    if n >= command && n < command.saturating_add(count) =>
                {
                    self.stats.ignored += 1;
                    tracing::info!(command = n, "emulator fault: silent, command ignored");
                    return Response::default();
                }
                Fault::Restart { command, boot } if n == command => {
                    self.stats.restarts += 1;
                    self.stats.ignored += 1;
                    self.believed = FIRMWARE_START_HEADING;
                    self.deaf_until = n + 1 + boot;
                    tracing::warn!(command = n, boot, "emulator fault: restart, command lost");
                    return Response::default();
                }
                _ => {}
            }
        }
        let cmd = match HostByte::decode(datagram) {
            Ok(c) => c,
            Err(e) => {
                self.stats.bad_datagrams += 1;
                tracing::warn!(error = %e, "emulator: ignoring bad datagram");
                return Response::default();
            }
        };
        match cmd.direction() {
            Some(target) => self.do_move(target),
            None => self.do_scan(),
        }
    }

    fn do_move(&mut self, target: Heading) -> Response {
        self.stats.moves += 1;
        let diff = target.code() as i32 - self.believed.code() as i32;
        let turn = if self.cfg.quirks {
            diff.signum() // 90° towards the sign, never 180°, no wrap
        } else {
            match diff.rem_euclid(4) {
                3 => -1,
                k => k,
            }
        };
        self.heading = geometry::rotate(self.heading, turn);
        self.believed = target;
        let ahead = self.world.neighbour(self.cell, self.heading);
        if let Some(ahead) = ahead.filter(|&q| !self.world.is_obstacle(q)) {
            self.cell = ahead;
        } else {
            self.stats.bumps += 1;
            tracing::warn!(cell = ?self.cell, ahead = ?ahead, "emulator: move blocked, robot stays");
        }
        tracing::debug!(?target, cell = ?self.cell, heading = ?self.heading, "emulator: moved");
        Response {
            busy: self.cfg.move_delay,
            ..Default::default()
        }
    }

    fn do_scan(&mut self) -> Response {
        self.stats.scans += 1;
        let s = self.stats.scans;
        let mut replies: Vec<Option<Vec<u8>>> = self
            .readings()
            .iter()
            .map(|r| Some(r.encode().to_vec()))
            .collect();
        let mut reply_delay = Duration::ZERO;
        for f in &self.cfg.faults {
            match f {
                Fault::DropReply { scan, reply } if *scan == s => replies[*reply] = None,
                Fault::Garbage { scan, reply, bytes } if *scan == s => {
                    replies[*reply] = Some(bytes.clone())
                }
                Fault::Late { scan, delay } if *scan == s => reply_delay = *delay,
                _ => {}
            }
        }
        tracing::debug!(scan = s, cell = ?self.cell, heading = ?self.heading, ?replies, "emulator: scan");
        Response {
            replies: replies.into_iter().flatten().collect(),
            reply_delay,
            busy: Duration::ZERO,
        }
    }
}

/// Where the emulator sends scan readings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReplyTo {
    /// A fixed host address (the firmware's behaviour: host IP, port 8889).
    Fixed(SocketAddr),
    /// Back to the source address of the scan command (handy with ephemeral ports).
    Sender,
}

impl FromStr for ReplyTo {
    type Err = String;
    fn from_str(s: &str) -> Result<ReplyTo, String> {
        if s == "sender" {
            return Ok(ReplyTo::Sender);
        }
        s.parse::<SocketAddr>()
            .map(ReplyTo::Fixed)
            .map_err(|e| format!("reply address `{s}`: {e} (expected IP:PORT or `sender`)"))
    }
}

/// The emulator on a UDP socket.
pub struct UdpEmulator {
    socket: UdpSocket,
    reply_to: ReplyTo,
    emu: Arc<Mutex<Emulator>>,
}

/// A running emulator thread (tests).
pub struct EmuHandle {
    pub addr: SocketAddr,
    stop: Arc<AtomicBool>,
    emu: Arc<Mutex<Emulator>>,
    join: Option<std::thread::JoinHandle<std::io::Result<()>>>,
}

impl EmuHandle {
    pub fn pose(&self) -> (Cell, Heading) {
        self.emu
            .lock()
            .map(|e| e.pose())
            .unwrap_or_else(|p| p.into_inner().pose())
    }
    pub fn stats(&self) -> EmuStats {
        self.emu
            .lock()
            .map(|e| e.stats().clone())
            .unwrap_or_else(|p| p.into_inner().stats().clone())
    }
    pub fn stop(mut self) -> std::io::Result<()> {
        self.stop.store(true, Ordering::SeqCst);
        match self.join.take().map(|j| j.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(std::io::Error::other("emulator thread panicked")),
            None => Ok(()),
        }
    }
}

impl Drop for EmuHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

/// Sleep up to `d`, waking early when `stop` is set. Returns false if stopped.
fn sleep_unless(stop: &AtomicBool, d: Duration) -> bool {
    let end = Instant::now() + d;
    loop {
        if stop.load(Ordering::SeqCst) {
            return false;
        }
        let now = Instant::now();
        if now >= end {
            return true;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(20)));
    }
}

impl UdpEmulator {
    pub fn bind(
        listen: SocketAddr,
        reply_to: ReplyTo,
        emu: Emulator,
    ) -> std::io::Result<UdpEmulator> {
        let socket = UdpSocket::bind(listen)?;
        socket.set_read_timeout(Some(Duration::from_millis(50)))?;
        Ok(UdpEmulator {
            socket,
            reply_to,
            emu: Arc::new(Mutex::new(emu)),
        })
    }
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }
    pub fn stats(&self) -> EmuStats {
        self.emu
            .lock()
            .map(|e| e.stats().clone())
            .unwrap_or_else(|p| p.into_inner().stats().clone())
    }

    /// Serve until `stop` is set. Commands are handled one at a time, like the
    /// firmware's loop: while a move is "driving" further datagrams wait in the socket.
    pub fn run(&self, stop: &AtomicBool) -> std::io::Result<()> {
        let mut buf = [0u8; 1500];
        while !stop.load(Ordering::SeqCst) {
            let (n, from) = match self.socket.recv_from(&mut buf) {
                Ok(x) => x,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    continue
                }
                // ICMP port unreachable from an earlier send shows up here on some OSes.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                // A signal (SIGTERM for shutdown) interrupts the wait: look at `stop`.
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            let resp = match self.emu.lock() {
                Ok(mut e) => e.handle(&buf[..n]),
                Err(p) => p.into_inner().handle(&buf[..n]),
            };
            tracing::debug!(?from, bytes = ?&buf[..n], ?resp, "emulator: datagram");
            if !resp.replies.is_empty() {
                if !sleep_unless(stop, resp.reply_delay) {
                    break;
                }
                let to = match self.reply_to {
                    ReplyTo::Fixed(a) => a,
                    ReplyTo::Sender => from,
                };
                for r in &resp.replies {
                    if let Err(e) = self.socket.send_to(r, to) {
                        tracing::warn!(%to, error = %e, "emulator: reply not sent");
                    }
                }
            }
            if !sleep_unless(stop, resp.busy) {
                break;
            }
        }
        Ok(())
    }

    /// Run on a thread (tests, in-process demos).
    pub fn spawn(self) -> std::io::Result<EmuHandle> {
        let addr = self.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let emu = self.emu.clone();
        let s2 = stop.clone();
        let join = std::thread::Builder::new()
            .name("robot-emu".into())
            .spawn(move || self.run(&s2))?;
        Ok(EmuHandle {
            addr,
            stop,
            emu,
            join: Some(join),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo() -> World {
        // robotDemo (docs/experiments.md#the-three-experiments): 4×4, start (2,0), goal (0,3), obstacle at position 11 = (2,2).
        World::parse(
            "grid = \"\"\"\n..S.\n....\n..#.\nG...\n\"\"\"",
            "demo",
            "demo",
        )
        .unwrap()
    }

    #[test]
    fn scans_and_moves_follow_the_world() {
        let mut e = Emulator::new(demo(), EmuConfig::default());
        // Facing down at (2,0): right = (1,0) free, front (2,1) free, left (3,0) free.
        let r = e.handle(&[5]);
        assert_eq!(r.replies, vec![vec![5], vec![5], vec![5]]);
        // Move down to (2,1): front is now the obstacle (2,2).
        assert!(e.handle(&[3]).replies.is_empty());
        assert_eq!(e.pose(), ((2, 1), Heading::Down));
        assert_eq!(e.handle(&[5]).replies, vec![vec![5], vec![6], vec![5]]);
        // Move right to (3,1), facing right: right (3,2) free, front (4,1) wall → 6, left (3,0) free.
        e.handle(&[4]);
        assert_eq!(e.pose(), ((3, 1), Heading::Right));
        assert_eq!(e.handle(&[5]).replies, vec![vec![5], vec![6], vec![5]]);
        // Moving into the wall: the robot stays.
        e.handle(&[4]);
        assert_eq!(e.pose(), ((3, 1), Heading::Right));
        assert_eq!(e.stats().bumps, 1);
        // Bad datagrams are counted and ignored.
        assert_eq!(e.handle(&[9]), Response::default());
        assert_eq!(e.handle(&[5, 5]), Response::default());
        assert_eq!(e.stats().bad_datagrams, 2);
    }

    #[test]
    fn quirky_turns_do_not_wrap() {
        let mut w = demo();
        w.start = (1, 1);
        let cfg = EmuConfig {
            quirks: true,
            ..Default::default()
        };
        let mut e = Emulator::new(w.clone(), cfg.clone());
        // Belief down(2) → up(0): diff −2 → one clockwise quarter turn: physically facing left.
        e.handle(&[1]);
        assert_eq!(e.pose(), ((0, 1), Heading::Left));
        assert_eq!(e.believed_heading(), Heading::Up);
        // Belief up(0) → right(3): diff +3 → turns left (ccw): from left to down.
        e.handle(&[4]);
        assert_eq!(e.pose(), ((0, 2), Heading::Down));
        // Without quirks the same commands go where they should.
        let mut e = Emulator::new(w, EmuConfig::default());
        e.handle(&[1]);
        assert_eq!(e.pose(), ((1, 0), Heading::Up));
        e.handle(&[4]);
        assert_eq!(e.pose(), ((2, 0), Heading::Right));
    }

    #[test]
    fn faults_apply_to_the_named_scan_or_command() {
        let faults = vec![
            "drop:1:0".parse().unwrap(),
            "garbage:2:2:0x07,1".parse().unwrap(),
            "late:3:40".parse().unwrap(),
            "silent:5:2".parse().unwrap(),
            "restart:8:1".parse().unwrap(),
        ];
        let mut e = Emulator::new(
            demo(),
            EmuConfig {
                faults,
                ..Default::default()
            },
        );
        assert_eq!(e.handle(&[5]).replies, vec![vec![5], vec![5]]); // cmd 1, right dropped
        assert_eq!(e.handle(&[5]).replies, vec![vec![5], vec![5], vec![7, 1]]); // cmd 2
        let r = e.handle(&[5]); // cmd 3
        assert_eq!(r.reply_delay, Duration::from_millis(40));
        assert_eq!(r.replies.len(), 3);
        assert_eq!(e.handle(&[3]).replies.len(), 0); // cmd 4: move down to (2,1)
        assert_eq!(e.handle(&[5]), Response::default()); // cmd 5 silent
        assert_eq!(e.handle(&[5]), Response::default()); // cmd 6 silent
        assert_eq!(e.handle(&[5]).replies.len(), 3); // cmd 7
        assert_eq!(e.handle(&[4]), Response::default()); // cmd 8: restart, move lost
        assert_eq!(e.handle(&[5]), Response::default()); // cmd 9: booting
        assert_eq!(e.handle(&[5]).replies.len(), 3); // cmd 10
        assert_eq!(e.pose(), ((2, 1), Heading::Down));
        assert_eq!(e.stats().restarts, 1);
        assert_eq!(e.stats().ignored, 4);
    }

    #[test]
    fn fault_syntax_errors_are_clear() {
        assert_eq!(
            "restart:4".parse::<Fault>(),
            Ok(Fault::Restart {
                command: 4,
                boot: 0
            })
        );
        assert_eq!(
            "drop:2".parse::<Fault>(),
            Ok(Fault::DropReply { scan: 2, reply: 1 })
        );
        assert!("drop:x"
            .parse::<Fault>()
            .unwrap_err()
            .contains("scan number `x` is not a number"));
        assert!("drop:1:3"
            .parse::<Fault>()
            .unwrap_err()
            .contains("reply index 3"));
        assert!("boom:1"
            .parse::<Fault>()
            .unwrap_err()
            .contains("unknown kind `boom`"));
        assert!("garbage:1:1:300"
            .parse::<Fault>()
            .unwrap_err()
            .contains("byte `300`"));
        assert!("silent:1"
            .parse::<Fault>()
            .unwrap_err()
            .contains("missing count"));
        assert_eq!("sender".parse::<ReplyTo>(), Ok(ReplyTo::Sender));
        assert!("nowhere"
            .parse::<ReplyTo>()
            .unwrap_err()
            .contains("`nowhere`"));
    }
}
