//! robot-link's journal: what the link did with every command, on disk, so that
//! a restarted link knows what its previous life did.
//!
//! The robot's protocol has no sequence numbers and no acknowledgement of a move
//! (docs/protocols.md "Robot UDP protocol"), so only the link can know whether a
//! move's byte went out. A link that dies during a move used to leave that
//! unknown: the planner could neither send the move again (the robot might drive
//! two cells) nor take it as done (it might never have been sent). The journal
//! writes the command before it is executed and a mark once a move's byte was
//! handed to the socket, so the next life can tell:
//!
//! * command and mark: the robot got the byte; the move is done once the move time
//!   since the mark has passed, and the planner's resend of that seq is answered
//!   then, without a second byte;
//! * command without a mark: the link died between the two writes, around the
//!   send (microseconds): nobody knows, and the link says so;
//! * no command: it never reached the robot; it runs when the planner resends it.
//!
//! Every reply is written too, so the next life answers a seq the previous one
//! carried out from the journal (its reply cache), and its dead reckoning is the
//! previous life's: the start pose, the moves and the Resets.
//!
//! Records are not fsynced unless asked (`--journal-sync`). Format
//! ([`crate::textlog`]; codes as in the bus messages `RobotCmd` / `RobotReply`,
//! docs/protocols.md "Bus messages"):
//!
//! ```text
//! hipponav-link-journal 1 start=X,Y heading=H
//! c SEQ KIND DIRECTION X Y SCANS     a command, before it is executed
//! w SEQ UNIX_MS                      a move's byte handed to the socket
//! r SEQ KIND R F L DETAIL…           its reply (detail to the end of the line)
//! ```
use crate::textlog::{number_field, TaskFile, TextLog, TextLogError};
use protocol::{CmdKind, FixedStr, RobotCmd, RobotReply};
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use vocab::{Cell, Heading};

pub const MAGIC: &str = "hipponav-link-journal 1";

fn task(start: Cell, heading: Heading) -> TaskFile {
    TaskFile {
        what: "robot-link journal",
        magic: MAGIC,
        start,
        heading,
    }
}

/// The last command of a previous life, without a reply.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Open {
    pub cmd: RobotCmd,
    /// When its byte was handed to the socket (ms since the Unix epoch), if the
    /// mark was written.
    pub on_wire_ms: Option<u64>,
}

/// What a journal on disk holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Resumed {
    /// Every command with its reply, oldest first.
    pub done: Vec<(RobotCmd, RobotReply)>,
    pub open: Option<Open>,
    pub torn_bytes: usize,
}

pub struct Journal {
    file: TextLog,
}

pub fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// How much of a move of `move_time` whose byte went out at `on_wire_ms` is
/// left now (wall clock, so bounded by the move time either way).
pub fn move_left(on_wire_ms: u64, move_time: Duration) -> Duration {
    let gone = Duration::from_millis(now_ms().saturating_sub(on_wire_ms));
    move_time.saturating_sub(gone)
}

impl Journal {
    /// A new journal for a link whose robot starts at `start` facing `heading` (an
    /// earlier file belongs to an earlier run and is replaced).
    pub fn create(path: &Path, start: Cell, heading: Heading) -> Result<Journal, TextLogError> {
        Ok(Journal {
            file: task(start, heading).create(path)?,
        })
    }

    /// Open the journal of a previous life of this link, to go on writing it.
    pub fn open(
        path: &Path,
        start: Cell,
        heading: Heading,
    ) -> Result<(Journal, Resumed), TextLogError> {
        let (file, mut r, torn) = task(start, heading).open(path, parse)?;
        r.torn_bytes = torn;
        Ok((Journal { file }, r))
    }

    pub fn path(&self) -> &Path {
        self.file.path()
    }

    /// fsync every record ([`TextLog::synced`]).
    pub fn synced(self, on: bool) -> Self {
        Journal {
            file: self.file.synced(on),
        }
    }

    /// Before `cmd` is executed.
    pub fn command(&mut self, c: &RobotCmd) -> Result<(), TextLogError> {
        self.file.append(&format!(
            "c {} {} {} {} {} {}",
            c.seq, c.kind, c.direction, c.x, c.y, c.scans
        ))
    }

    /// A move's byte was handed to the socket.
    pub fn on_wire(&mut self, seq: u64) -> Result<(), TextLogError> {
        self.file.append(&format!("w {seq} {}", now_ms()))
    }

    pub fn reply(&mut self, r: &RobotReply) -> Result<(), TextLogError> {
        let detail = r.detail.as_str().replace(['\n', '\r'], " ");
        self.file.append(&format!(
            "r {} {} {} {} {} {detail}",
            r.seq, r.kind, r.readings[0], r.readings[1], r.readings[2]
        ))
    }
}

fn parse(lines: &[(usize, String)]) -> Result<Resumed, (usize, String)> {
    let mut out = Resumed::default();
    let mut open: Option<(Open, usize)> = None;
    for (n, l) in lines {
        let (n, l) = (*n, l.as_str());
        let f: Vec<&str> = l.split(' ').collect();
        let num = |i: usize, what: &str| number_field(&f, i, what, l).map_err(|m| (n, m));
        let small = |i: usize, what: &str, max: u64| -> Result<u64, (usize, String)> {
            let v = num(i, what)?;
            if v > max {
                return Err((
                    n,
                    format!("{what} in field {} is {v}, more than {max}", i + 1),
                ));
            }
            Ok(v)
        };
        let int = |i: usize, what: &str| -> Result<i32, (usize, String)> {
            f.get(i).and_then(|s| s.parse::<i32>().ok()).ok_or_else(|| {
                (
                    n,
                    format!("expected {what} (an integer) in field {}: {l:?}", i + 1),
                )
            })
        };
        let seq = num(1, "a seq")?;
        match f[0] {
            "c" if f.len() == 7 => {
                // A scan or Reset left open by a crash runs again when it is sent
                // again; an open move is always answered by the next life first.
                if let Some((o, at)) = open.filter(|(o, _)| matches!(o.cmd.kind(), Ok(CmdKind::Move))) {
                    return Err((
                        n,
                        format!("command seq {seq} while the move seq {} (line {at}) had no reply", o.cmd.seq),
                    ));
                }
                let cmd = RobotCmd {
                    seq,
                    kind: small(2, "a command kind", 255)? as u8,
                    direction: small(3, "a direction code", 255)? as u8,
                    _pad: [0; 2],
                    x: int(4, "x")?,
                    y: int(5, "y")?,
                    scans: small(6, "a scan count", u64::from(u32::MAX))? as u32,
                    _pad2: [0; 4],
                };
                open = Some((
                    Open {
                        cmd,
                        on_wire_ms: None,
                    },
                    n,
                ));
            }
            "w" if f.len() == 3 => match &mut open {
                Some((o, _)) if o.cmd.seq == seq && o.on_wire_ms.is_none() => {
                    o.on_wire_ms = Some(num(2, "a time in ms")?)
                }
                _ => return Err((n, format!("a mark for seq {seq}, which is not the open command"))),
            },
            "r" if f.len() >= 6 => {
                let Some((o, _)) = open.take().filter(|(o, _)| o.cmd.seq == seq) else {
                    return Err((n, format!("a reply to seq {seq}, which is not the open command")));
                };
                let reply = RobotReply {
                    seq,
                    kind: small(2, "a reply kind", 255)? as u8,
                    readings: [
                        small(3, "a reading code", 255)? as u8,
                        small(4, "a reading code", 255)? as u8,
                        small(5, "a reading code", 255)? as u8,
                    ],
                    _pad: [0; 4],
                    detail: FixedStr::truncated(&f[6..].join(" ")),
                };
                out.done.push((o.cmd, reply));
            }
            _ => {
                return Err((
                    n,
                    format!(
                        "expected \"c SEQ KIND DIRECTION X Y SCANS\", \"w SEQ MS\" or \"r SEQ KIND R F L DETAIL\", found {l:?}"
                    ),
                ))
            }
        }
    }
    out.open = open.map(|(o, _)| o);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::Command;

    fn tmp(name: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("link-journal-{}-{name}", std::process::id()));
        let _ = std::fs::remove_file(&p);
        p
    }

    #[test]
    fn a_journal_comes_back_with_its_replies_and_its_move_on_the_wire() {
        let p = tmp("roundtrip");
        // Synced: every record fsynced, the same records.
        let mut j = Journal::create(&p, (2, 0), Heading::Down)
            .unwrap()
            .synced(true);
        let scan = Command::Scan.encode(7);
        j.command(&scan).unwrap();
        let mut r = RobotReply {
            seq: 7,
            kind: protocol::ReplyKind::Scan.code(),
            readings: [5, 6, 6],
            _pad: [0; 4],
            detail: FixedStr::truncated("two words"),
        };
        j.reply(&r).unwrap();
        let mv = Command::Move(Heading::Right).encode(8);
        j.command(&mv).unwrap();
        j.on_wire(8).unwrap();
        drop(j);
        let (mut j, got) = Journal::open(&p, (2, 0), Heading::Down).unwrap();
        assert_eq!(got.done, vec![(scan, r)]);
        let open = got.open.unwrap();
        assert_eq!(open.cmd, mv);
        assert!(open.on_wire_ms.unwrap() <= now_ms());
        r.seq = 8;
        r.detail = FixedStr::truncated("");
        j.reply(&r).unwrap();
        drop(j);
        let (_, got) = Journal::open(&p, (2, 0), Heading::Down).unwrap();
        assert_eq!((got.done.len(), got.open), (2, None));
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn bad_journals_are_refused_naming_the_line() {
        let p = tmp("bad");
        let h = task((0, 0), Heading::Down).header();
        for (body, want) in [
            (
                "w 1 5\n",
                "line 2: a mark for seq 1, which is not the open command",
            ),
            (
                "c 1 1 0 0 0 0\nc 2 1 0 0 0 0\n",
                "line 3: command seq 2 while the move seq 1 (line 2) had no reply",
            ),
            (
                "c 1 1 0 0 0 0\nr 2 1 0 0 0\n",
                "line 3: a reply to seq 2, which is not the open command",
            ),
            (
                "c 1 300 0 0 0 0\n",
                "line 2: a command kind in field 3 is 300, more than 255",
            ),
            (
                "c 1 1 0 a 0 0\n",
                "line 2: expected x (an integer) in field 5",
            ),
            ("q 1\n", "line 2: expected \"c SEQ KIND"),
        ] {
            std::fs::write(&p, format!("{h}\n{body}")).unwrap();
            let e = Journal::open(&p, (0, 0), Heading::Down)
                .err()
                .expect(body)
                .to_string();
            assert!(
                e.contains("robot-link journal") && e.contains(want),
                "{body:?}: {e}"
            );
        }
        let e = Journal::open(&p, (1, 0), Heading::Down)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("line 1: the robot-link journal is of another task"),
            "{e}"
        );
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn what_is_left_of_a_move_is_bounded_by_the_move_time() {
        let t = Duration::from_millis(3200);
        assert_eq!(move_left(now_ms() + 60_000, t), t);
        assert_eq!(move_left(0, t), Duration::ZERO);
        let left = move_left(now_ms() - 1000, t);
        assert!(
            left <= Duration::from_millis(2200) && left >= Duration::from_millis(2000),
            "{left:?}"
        );
    }
}
