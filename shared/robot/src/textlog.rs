//! An append-only file of text records: a header line naming the format and the
//! task, then one record per line, each written with one `write`. A crash can
//! only tear the last line; reopening drops it, so the next record starts on a
//! line of its own. The planner's robot log and robot-link's journal are both
//! such files (what each record means is theirs).
//!
//! Not synced to disk unless asked ([`TextLog::synced`]): a record survives a
//! crash of the process that wrote it (the page cache keeps it), not a power
//! loss.
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum TextLogError {
    #[error("{what} {file}: {e}")]
    Io {
        what: &'static str,
        file: String,
        e: std::io::Error,
    },
    #[error("{what} {file}, line {line}: {msg}")]
    Bad {
        what: &'static str,
        file: String,
        line: usize,
        msg: String,
    },
}

pub struct TextLog {
    what: &'static str,
    path: PathBuf,
    file: File,
    sync: bool,
}

impl TextLog {
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// fsync every record once written (`on`): it then survives a power loss too.
    pub fn synced(mut self, on: bool) -> Self {
        self.sync = on;
        self
    }

    /// Append one record (a line without its newline) in one write.
    pub fn append(&mut self, record: &str) -> Result<(), TextLogError> {
        let mut r = self.file.write_all(format!("{record}\n").as_bytes());
        if self.sync && r.is_ok() {
            r = self.file.sync_data();
        }
        r.map_err(|e| TextLogError::Io {
            what: self.what,
            file: self.path.display().to_string(),
            e,
        })
    }
}

/// A file of the format `magic` for the task of a robot that starts at `start`
/// facing `heading`: its header names both, so a file of another task is told
/// apart from one of this run. `what` names the file in errors ("robot log").
pub struct TaskFile {
    pub what: &'static str,
    pub magic: &'static str,
    pub start: vocab::Cell,
    pub heading: vocab::Heading,
}

impl TaskFile {
    /// Its first line.
    pub fn header(&self) -> String {
        format!(
            "{} start={},{} heading={}",
            self.magic,
            self.start.0,
            self.start.1,
            self.heading.name()
        )
    }

    fn io(&self, path: &Path) -> impl Fn(std::io::Error) -> TextLogError {
        let (what, file) = (self.what, path.display().to_string());
        move |e| TextLogError::Io {
            what,
            file: file.clone(),
            e,
        }
    }

    /// A new file with only the header (an earlier one belongs to an earlier run).
    pub fn create(&self, path: &Path) -> Result<TextLog, TextLogError> {
        let io = self.io(path);
        let mut file = File::create(path).map_err(&io)?;
        file.write_all(format!("{}\n", self.header()).as_bytes())
            .map_err(&io)?;
        Ok(TextLog {
            what: self.what,
            path: path.to_path_buf(),
            file,
            sync: false,
        })
    }

    /// Open the file of a run in progress to append to it. Its records ((line
    /// number, text) after the header) are read by `parse` (Err: the line and
    /// what is wrong with it); also returned: the bytes of a torn last line,
    /// dropped. Err if the first line is not this task's header (one with the
    /// same `magic` is of another task) or the file is not text.
    pub fn open<T>(
        &self,
        path: &Path,
        parse: impl FnOnce(&[(usize, String)]) -> Result<T, (usize, String)>,
    ) -> Result<(TextLog, T, usize), TextLogError> {
        let (what, header) = (self.what, self.header());
        let io = self.io(path);
        let bad = |line, msg| bad(what, path, line, msg);
        let bytes = std::fs::read(path).map_err(&io)?;
        let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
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
            Some((_, h)) if h == header => {}
            Some((_, h)) if h.starts_with(self.magic) => {
                return Err(bad(
                    1,
                    format!("the {what} is of another task: {h:?}, this run is {header:?}"),
                ))
            }
            Some((_, h)) => {
                return Err(bad(
                    1,
                    format!("expected the header {header:?}, found {h:?}"),
                ))
            }
            None => return Err(bad(1, format!("empty: expected the header {header:?}"))),
        }
        let records: Vec<(usize, String)> = lines.map(|(n, l)| (n, l.to_string())).collect();
        let t = parse(&records).map_err(|(line, msg)| bad(line, msg))?;
        let mut file = OpenOptions::new().write(true).open(path).map_err(&io)?;
        // Drop a torn last line so that the next record starts on a line of its own.
        file.set_len(complete as u64).map_err(&io)?;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0)).map_err(&io)?;
        let log = TextLog {
            what,
            path: path.to_path_buf(),
            file,
            sync: false,
        };
        Ok((log, t, bytes.len() - complete))
    }
}

/// A malformed record of `path`'s line `line`.
fn bad(what: &'static str, path: &Path, line: usize, msg: String) -> TextLogError {
    TextLogError::Bad {
        what,
        file: path.display().to_string(),
        line,
        msg,
    }
}

/// The number in field `i` (0-based) of a record split on spaces.
pub fn number_field(fields: &[&str], i: usize, what: &str, line: &str) -> Result<u64, String> {
    fields
        .get(i)
        .and_then(|s| s.parse::<u64>().ok())
        .ok_or_else(|| format!("expected {what} (a number) in field {}: {line:?}", i + 1))
}
