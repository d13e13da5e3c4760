//! The planner's durable record of what a physical robot did: every command is
//! written before it is sent, and its answer once it came.
//!
//! A physical robot cannot be carried back to a checkpoint. After a rewind the
//! planner answers the replayed iterations' commands from what the robot did
//! ([`crate::robotio::BusRobot::rewind_to`]); a restarted planner needs that record
//! too, so it lives in this file, not only in memory. A command written but not
//! answered (the planner died while it was in flight) is sent again by the next
//! life with **its old seq**: robot-link answers a seq it executed from its reply
//! cache, so the robot never does it twice.
//!
//! Format (text, one record per line, one `write` per record):
//!
//! ```text
//! hipponav-robot-log 1 start=X,Y heading=H
//! c SEQ scan                 a scan sent with SEQ
//! c SEQ move H               a move sent with SEQ
//! s SEQ R F L                the scan's readings (free, obstacle, wall, missing)
//! m SEQ                      the move done
//! ```
//!
//! Not synced to disk unless `--robot-log-sync`: it survives a crash of the
//! planner (the page cache keeps it), not a power loss, like the core's journal
//! without `--journal-sync`.
use nav::{Heading, Reading};
use robot::service::Command;
use robot::textlog::{number_field, TaskFile, TextLog};
use std::path::Path;
use vocab::Cell;

pub const MAGIC: &str = "hipponav-robot-log 1";

/// A command the robot carried out, with what it answered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Done {
    Scan([Reading; 3]),
    Move(Heading),
}

/// What a log on disk says the robot did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Loaded {
    /// Every command answered, oldest first.
    pub done: Vec<Done>,
    /// The last command sent and not answered: it may or may not have been carried
    /// out, so it goes again with its seq.
    pub in_flight: Option<(u64, Command)>,
    /// Bytes of a torn last line, dropped (the crash came during its write).
    pub torn_bytes: usize,
}

pub type LogError = robot::textlog::TextLogError;

pub struct RobotLog {
    file: TextLog,
    /// The command written and not answered yet.
    open: Option<u64>,
}

fn task(start: Cell, heading: Heading) -> TaskFile {
    TaskFile {
        what: "robot log",
        magic: MAGIC,
        start,
        heading,
    }
}

impl RobotLog {
    /// A new, empty log for a run from `start` facing `heading` (an earlier file is
    /// replaced: it belongs to an earlier run).
    pub fn create(path: &Path, start: Cell, heading: Heading) -> Result<RobotLog, LogError> {
        Ok(RobotLog {
            file: task(start, heading).create(path)?,
            open: None,
        })
    }

    /// Open the log of a run in progress, to append to it, with what it holds.
    /// Err if it is not a robot log of this task, or a record is malformed.
    pub fn open(
        path: &Path,
        start: Cell,
        heading: Heading,
    ) -> Result<(RobotLog, Loaded), LogError> {
        let (file, mut loaded, torn) = task(start, heading).open(path, parse)?;
        loaded.torn_bytes = torn;
        let open = loaded.in_flight.map(|(seq, _)| seq);
        Ok((RobotLog { file, open }, loaded))
    }

    pub fn path(&self) -> &Path {
        self.file.path()
    }

    /// fsync every record (`--robot-log-sync`).
    pub fn synced(self, on: bool) -> Self {
        RobotLog {
            file: self.file.synced(on),
            ..self
        }
    }

    /// Before `cmd` goes out with `seq`. Only scans and moves are kept (a Reset
    /// tells robot-link where the robot is; it does not move it).
    pub fn sent(&mut self, seq: u64, cmd: Command) -> Result<(), LogError> {
        let what = match cmd {
            Command::Scan => "scan".to_string(),
            Command::Move(d) => format!("move {}", d.name()),
            Command::Reset { .. } => return Ok(()),
        };
        if self.open == Some(seq) {
            // The command of a previous life, sent again: already written.
            return Ok(());
        }
        self.open = Some(seq);
        self.file.append(&format!("c {seq} {what}"))
    }

    /// `seq` was answered with `done`.
    pub fn answered(&mut self, seq: u64, done: Done) -> Result<(), LogError> {
        self.open = None;
        match done {
            Done::Scan(r) => self.file.append(&format!(
                "s {seq} {} {} {}",
                r[0].name(),
                r[1].name(),
                r[2].name()
            )),
            Done::Move(_) => self.file.append(&format!("m {seq}")),
        }
    }
}

/// The records of a log; Err (line, what is wrong).
fn parse(lines: &[(usize, String)]) -> Result<Loaded, (usize, String)> {
    let mut loaded = Loaded::default();
    // The command written last and not answered: (seq, command, its line).
    let mut open: Option<(u64, Command, usize)> = None;
    for (n, l) in lines {
        let (n, l) = (*n, l.as_str());
        let bad = |what: String| (n, what);
        let f: Vec<&str> = l.split(' ').collect();
        let seq = |i: usize| number_field(&f, i, "a seq", l).map_err(bad);
        match f[0] {
            "c" => {
                let s = seq(1)?;
                let cmd = match (f.get(2).copied(), f.get(3).copied(), f.len()) {
                    (Some("scan"), None, 3) => Command::Scan,
                    (Some("move"), Some(d), 4) => {
                        Command::Move(Heading::parse(d).ok_or_else(|| {
                            bad(format!(
                                "expected a direction (up, down, left, right), found {d:?}"
                            ))
                        })?)
                    }
                    _ => {
                        return Err(bad(format!(
                            "expected \"c SEQ scan\" or \"c SEQ move DIR\", found {l:?}"
                        )))
                    }
                };
                if let Some((o, _, at)) = open {
                    return Err(bad(format!(
                        "command seq {s} sent while seq {o} (line {at}) had no answer"
                    )));
                }
                open = Some((s, cmd, n));
            }
            "s" | "m" => {
                let s = seq(1)?;
                let done = if f[0] == "s" {
                    if f.len() != 5 {
                        return Err(bad(format!("expected \"s SEQ R F L\", found {l:?}")));
                    }
                    let mut r = [Reading::Missing; 3];
                    for (k, slot) in r.iter_mut().enumerate() {
                        *slot = Reading::parse(f[2 + k]).ok_or_else(|| {
                            bad(format!(
                                "expected a reading (free, obstacle, wall, missing) in field {}, found {:?}",
                                3 + k,
                                f[2 + k]
                            ))
                        })?;
                    }
                    Done::Scan(r)
                } else {
                    if f.len() != 2 {
                        return Err(bad(format!("expected \"m SEQ\", found {l:?}")));
                    }
                    Done::Move(Heading::Down)
                };
                let done = match (open.take(), done) {
                    (Some((o, Command::Scan, _)), d @ Done::Scan(_)) if o == s => d,
                    (Some((o, Command::Move(dir), _)), Done::Move(_)) if o == s => Done::Move(dir),
                    (Some((o, cmd, at)), _) => {
                        return Err(bad(format!(
                            "an answer to seq {s} where seq {o} ({}, line {at}) was awaited",
                            robot::service::describe(cmd)
                        )))
                    }
                    (None, _) => {
                        return Err(bad(format!("an answer to seq {s}, which was never sent")))
                    }
                };
                loaded.done.push(done);
            }
            other => {
                return Err(bad(format!(
                    "expected a record kind c, s or m, found {other:?}"
                )))
            }
        }
    }
    loaded.in_flight = open.map(|(s, c, _)| (s, c));
    Ok(loaded)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::OpenOptions;
    use std::io::Write;
    use std::path::PathBuf;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("robotlog-{}-{name}", std::process::id()));
        let _ = std::fs::remove_file(&d);
        d
    }

    const R: [Reading; 3] = [Reading::Free, Reading::Obstacle, Reading::Wall];

    #[test]
    fn a_log_comes_back_with_its_answers_and_its_command_in_flight() {
        let p = tmp("roundtrip");
        let mut log = RobotLog::create(&p, (3, 0), Heading::Down).unwrap();
        log.sent(10, Command::Scan).unwrap();
        log.answered(10, Done::Scan(R)).unwrap();
        log.sent(11, Command::Move(Heading::Right)).unwrap();
        log.answered(11, Done::Move(Heading::Right)).unwrap();
        log.sent(
            12,
            Command::Reset {
                cell: (0, 0),
                heading: Heading::Up,
                scans: 0,
            },
        )
        .unwrap();
        log.sent(13, Command::Move(Heading::Up)).unwrap();
        drop(log);
        let (mut log, l) = RobotLog::open(&p, (3, 0), Heading::Down).unwrap();
        assert_eq!(l.done, vec![Done::Scan(R), Done::Move(Heading::Right)]);
        assert_eq!(l.in_flight, Some((13, Command::Move(Heading::Up))));
        // Sent again by the next life with its seq: not written twice.
        log.sent(13, Command::Move(Heading::Up)).unwrap();
        log.answered(13, Done::Move(Heading::Up)).unwrap();
        drop(log);
        let (_, l) = RobotLog::open(&p, (3, 0), Heading::Down).unwrap();
        assert_eq!(l.done.len(), 3);
        assert_eq!(l.in_flight, None);
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn a_torn_last_line_is_dropped_and_the_next_record_starts_clean() {
        let p = tmp("torn");
        let mut log = RobotLog::create(&p, (1, 1), Heading::Left).unwrap();
        log.sent(5, Command::Scan).unwrap();
        drop(log);
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"s 5 free obst").unwrap();
        drop(f);
        let (mut log, l) = RobotLog::open(&p, (1, 1), Heading::Left).unwrap();
        assert_eq!(l.torn_bytes, 13);
        assert_eq!(l.in_flight, Some((5, Command::Scan)));
        log.answered(5, Done::Scan(R)).unwrap();
        drop(log);
        let (_, l) = RobotLog::open(&p, (1, 1), Heading::Left).unwrap();
        assert_eq!((l.done, l.torn_bytes), (vec![Done::Scan(R)], 0));
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn bad_logs_are_refused_naming_the_line_and_what_was_expected() {
        let p = tmp("bad");
        let h = task((3, 0), Heading::Down).header();
        for (body, want) in [
            ("c 1 scan\nm 1\n", "line 3: an answer to seq 1 where seq 1 (scan, line 2) was awaited"),
            ("c 1 scan\nc 2 scan\n", "line 3: command seq 2 sent while seq 1 (line 2) had no answer"),
            ("s 4 free free free\n", "line 2: an answer to seq 4, which was never sent"),
            ("c x scan\n", "line 2: expected a seq (a number) in field 2"),
            ("c 1 scan\ns 1 free fog free\n", "line 3: expected a reading (free, obstacle, wall, missing) in field 4, found \"fog\""),
            ("c 1 move north\n", "line 2: expected a direction (up, down, left, right), found \"north\""),
            ("x\n", "line 2: expected a record kind c, s or m, found \"x\""),
        ] {
            std::fs::write(&p, format!("{h}\n{body}")).unwrap();
            let e = RobotLog::open(&p, (3, 0), Heading::Down).err().expect(body).to_string();
            assert!(e.contains(&p.display().to_string()) && e.contains(want), "{body:?}: {e}");
        }
        std::fs::write(&p, format!("{h}\n")).unwrap();
        let e = RobotLog::open(&p, (2, 0), Heading::Down)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("line 1: the robot log is of another task"),
            "{e}"
        );
        std::fs::write(&p, "hello\n").unwrap();
        let e = RobotLog::open(&p, (2, 0), Heading::Down)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("line 1: expected the header"), "{e}");
        let _ = std::fs::remove_file(&p);
    }
}
