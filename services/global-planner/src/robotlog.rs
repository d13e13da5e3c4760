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
//! Not synced to disk: it survives a crash of the planner (the page cache keeps
//! it), not a power loss, like the core's journal without `--journal-sync`.
use nav::{Heading, Reading};
use robot::service::Command;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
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

#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("robot log {file}: {e}")]
    Io { file: String, e: std::io::Error },
    #[error("robot log {file}, line {line}: {what}")]
    Bad {
        file: String,
        line: usize,
        what: String,
    },
}

pub struct RobotLog {
    path: PathBuf,
    file: File,
    /// The command written and not answered yet.
    open: Option<u64>,
}

fn header(start: Cell, heading: Heading) -> String {
    format!(
        "{MAGIC} start={},{} heading={}",
        start.0,
        start.1,
        heading.name()
    )
}

fn reading_name(r: Reading) -> &'static str {
    match r {
        Reading::Free => "free",
        Reading::Obstacle => "obstacle",
        Reading::Wall => "wall",
        Reading::Missing => "missing",
    }
}

fn parse_reading(s: &str) -> Option<Reading> {
    Reading::ALL.into_iter().find(|&r| reading_name(r) == s)
}

impl RobotLog {
    /// A new, empty log for a run from `start` facing `heading` (an earlier file is
    /// replaced: it belongs to an earlier run).
    pub fn create(path: &Path, start: Cell, heading: Heading) -> Result<RobotLog, LogError> {
        let io = |e| LogError::Io {
            file: path.display().to_string(),
            e,
        };
        let mut file = File::create(path).map_err(io)?;
        file.write_all(format!("{}\n", header(start, heading)).as_bytes())
            .map_err(io)?;
        Ok(RobotLog {
            path: path.to_path_buf(),
            file,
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
        let file_name = path.display().to_string();
        let io = |e| LogError::Io {
            file: file_name.clone(),
            e,
        };
        let bytes = std::fs::read(path).map_err(io)?;
        let (loaded, keep) = parse(&bytes, &file_name, &header(start, heading))?;
        let mut file = OpenOptions::new().write(true).open(path).map_err(io)?;
        // Drop a torn last line so that the next record starts on a line of its own.
        file.set_len(keep as u64).map_err(io)?;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0)).map_err(io)?;
        let open = loaded.in_flight.map(|(seq, _)| seq);
        Ok((
            RobotLog {
                path: path.to_path_buf(),
                file,
                open,
            },
            loaded,
        ))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write(&mut self, line: String) -> Result<(), LogError> {
        self.file
            .write_all(line.as_bytes())
            .map_err(|e| LogError::Io {
                file: self.path.display().to_string(),
                e,
            })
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
        self.write(format!("c {seq} {what}\n"))
    }

    /// `seq` was answered with `done`.
    pub fn answered(&mut self, seq: u64, done: Done) -> Result<(), LogError> {
        self.open = None;
        match done {
            Done::Scan(r) => self.write(format!(
                "s {seq} {} {} {}\n",
                reading_name(r[0]),
                reading_name(r[1]),
                reading_name(r[2])
            )),
            Done::Move(_) => self.write(format!("m {seq}\n")),
        }
    }
}

/// The records of a log and the length of its complete lines.
fn parse(bytes: &[u8], file: &str, want_header: &str) -> Result<(Loaded, usize), LogError> {
    let bad = |line: usize, what: String| LogError::Bad {
        file: file.to_string(),
        line,
        what,
    };
    let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let mut loaded = Loaded {
        torn_bytes: bytes.len() - complete,
        ..Loaded::default()
    };
    let text = std::str::from_utf8(&bytes[..complete]).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        bad(line, format!("not UTF-8 text (byte {})", e.valid_up_to()))
    })?;
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    match lines.next() {
        Some((_, h)) if h == want_header => {}
        Some((_, h)) if h.starts_with(MAGIC) => {
            return Err(bad(
                1,
                format!("the log is of another task: {h:?}, this run is {want_header:?}"),
            ))
        }
        Some((_, h)) => {
            return Err(bad(
                1,
                format!("expected the header {want_header:?}, found {h:?}"),
            ))
        }
        None => {
            return Err(bad(
                1,
                format!("empty: expected the header {want_header:?}"),
            ))
        }
    }
    // The command written last and not answered: (seq, command, its line).
    let mut open: Option<(u64, Command, usize)> = None;
    for (n, l) in lines {
        let f: Vec<&str> = l.split(' ').collect();
        let seq = |i: usize| -> Result<u64, LogError> {
            f.get(i).and_then(|s| s.parse::<u64>().ok()).ok_or_else(|| {
                bad(
                    n,
                    format!("expected a seq (a number) in field {}: {l:?}", i + 1),
                )
            })
        };
        match f[0] {
            "c" => {
                let s = seq(1)?;
                let cmd = match (f.get(2).copied(), f.get(3).copied(), f.len()) {
                    (Some("scan"), None, 3) => Command::Scan,
                    (Some("move"), Some(d), 4) => {
                        Command::Move(Heading::parse(d).ok_or_else(|| {
                            bad(
                                n,
                                format!(
                                    "expected a direction (up, down, left, right), found {d:?}"
                                ),
                            )
                        })?)
                    }
                    _ => {
                        return Err(bad(
                            n,
                            format!("expected \"c SEQ scan\" or \"c SEQ move DIR\", found {l:?}"),
                        ))
                    }
                };
                if let Some((o, _, at)) = open {
                    return Err(bad(
                        n,
                        format!("command seq {s} sent while seq {o} (line {at}) had no answer"),
                    ));
                }
                open = Some((s, cmd, n));
            }
            "s" | "m" => {
                let s = seq(1)?;
                let done = if f[0] == "s" {
                    if f.len() != 5 {
                        return Err(bad(n, format!("expected \"s SEQ R F L\", found {l:?}")));
                    }
                    let mut r = [Reading::Missing; 3];
                    for (k, slot) in r.iter_mut().enumerate() {
                        *slot = parse_reading(f[2 + k]).ok_or_else(|| {
                            bad(
                                n,
                                format!(
                                    "expected a reading (free, obstacle, wall, missing) in field {}, found {:?}",
                                    3 + k,
                                    f[2 + k]
                                ),
                            )
                        })?;
                    }
                    Done::Scan(r)
                } else {
                    if f.len() != 2 {
                        return Err(bad(n, format!("expected \"m SEQ\", found {l:?}")));
                    }
                    Done::Move(Heading::Down)
                };
                let done = match (open.take(), done) {
                    (Some((o, Command::Scan, _)), d @ Done::Scan(_)) if o == s => d,
                    (Some((o, Command::Move(dir), _)), Done::Move(_)) if o == s => Done::Move(dir),
                    (Some((o, cmd, at)), _) => {
                        return Err(bad(
                            n,
                            format!(
                                "an answer to seq {s} where seq {o} ({}, line {at}) was awaited",
                                robot::service::describe(cmd)
                            ),
                        ))
                    }
                    (None, _) => {
                        return Err(bad(
                            n,
                            format!("an answer to seq {s}, which was never sent"),
                        ))
                    }
                };
                loaded.done.push(done);
            }
            other => {
                return Err(bad(
                    n,
                    format!("expected a record kind c, s or m, found {other:?}"),
                ))
            }
        }
    }
    loaded.in_flight = open.map(|(s, c, _)| (s, c));
    Ok((loaded, complete))
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let h = header((3, 0), Heading::Down);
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
        assert!(e.contains("line 1: the log is of another task"), "{e}");
        std::fs::write(&p, "hello\n").unwrap();
        let e = RobotLog::open(&p, (2, 0), Heading::Down)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("line 1: expected the header"), "{e}");
        let _ = std::fs::remove_file(&p);
    }
}
