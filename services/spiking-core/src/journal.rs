//! The core's durable state: an append-only journal of every injection the network
//! accepted, with a mark at every checkpoint (iteration boundary).
//!
//! The network is deterministic, so the state at a mark (membranes, synaptic
//! currents, delay lines, STDP traces and weights, the clock) is a pure function of
//! the network configuration and the injections before it: restoring = rebuilding the
//! network and replaying the journal up to the mark. That keeps the per-iteration
//! write to a few hundred bytes (the iteration's injections) instead of a snapshot of
//! every delay line, at the price of a replay on restart (measured by
//! `hipponav bench restart`).
//!
//! Format (text, one record per line):
//!
//! ```text
//! hipponav-core-journal 1 width=6 height=6 decoder=gate
//! i TICK N1 N2 ...      IL neurons injected at TICK (the tick they were applied at)
//! m NOW                 checkpoint: the clock's next tick was NOW
//! ```
//!
//! Injections are written together with the mark that follows them (one write, then a
//! flush; `fsync` with `sync`), so after a crash the file ends at a mark or in a torn
//! last line, which recovery drops (and says so).
use anyhow::{bail, Context};
use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

pub const MAGIC: &str = "hipponav-core-journal 1";

#[derive(Clone, Debug, PartialEq, Eq)]
enum Rec {
    Inject { tick: u64, neurons: Vec<u32> },
    Mark { now: u64 },
}

/// What opening an existing journal found.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Recovery {
    /// The clock at the last mark (0: no mark, the fresh network).
    pub last_mark: u64,
    pub marks: usize,
    /// Injection records after the last mark (an unfinished iteration), dropped.
    pub dropped_records: usize,
    /// Bytes of a torn last line, dropped.
    pub torn_bytes: usize,
}

pub struct Journal {
    path: PathBuf,
    file: File,
    sync: bool,
    recs: Vec<Rec>,
    /// (now, number of records up to and including the mark, file length after it)
    marks: Vec<(u64, usize, u64)>,
    header_len: u64,
    pending: String,
    pending_recs: Vec<Rec>,
    /// Bytes written by marks (for the benchmark).
    pub written: u64,
}

/// The header line for a network.
/// The journal of a run: after a restart (or outside the launcher) an existing
/// journal is opened and replayed into `brain` — it comes back to the last
/// checkpoint, and what was dropped after it is reported; on the first start
/// under the launcher a new journal replaces any earlier one.
pub fn open_for_run(
    path: &Path,
    header: &str,
    sync: bool,
    start: runtime::service::Start,
    brain: &mut brain::Brain,
) -> anyhow::Result<Journal> {
    let resume = start != runtime::service::Start::First;
    if !(resume && path.exists()) {
        if matches!(start, runtime::service::Start::Restart(_)) {
            tracing::warn!(journal = %path.display(), "restarted but no journal: the network starts fresh (a rewind to a later checkpoint will fail)");
        }
        return Journal::create(path, header, sync);
    }
    let t = std::time::Instant::now();
    let (j, rec) = Journal::open(path, header, sync)?;
    j.replay_all(brain)?;
    tracing::info!(
        journal = %path.display(),
        tick = rec.last_mark,
        checkpoints = rec.marks,
        dropped_records = rec.dropped_records,
        torn_bytes = rec.torn_bytes,
        replay_ms = t.elapsed().as_millis() as u64,
        "restored from the journal's last checkpoint"
    );
    if rec.torn_bytes > 0 || rec.dropped_records > 0 {
        eprintln!(
            "spiking-core: {}: recovered from the last good checkpoint (next tick {}); dropped {} record(s) after it and {} byte(s) of a torn last line",
            path.display(),
            rec.last_mark,
            rec.dropped_records,
            rec.torn_bytes
        );
    }
    Ok(j)
}

pub fn header(width: u32, height: u32, decoder: &str) -> String {
    format!("{MAGIC} width={width} height={height} decoder={decoder}")
}

impl Journal {
    /// A new, empty journal (an existing file is replaced).
    pub fn create(path: &Path, header: &str, sync: bool) -> anyhow::Result<Journal> {
        let mut file = File::create(path)
            .with_context(|| format!("creating core journal {}", path.display()))?;
        let h = format!("{header}\n");
        file.write_all(h.as_bytes())
            .with_context(|| format!("writing core journal {}", path.display()))?;
        if sync {
            file.sync_all()
                .with_context(|| format!("syncing core journal {}", path.display()))?;
        }
        Ok(Journal {
            path: path.to_path_buf(),
            file,
            sync,
            recs: Vec::new(),
            marks: Vec::new(),
            header_len: h.len() as u64,
            pending: String::new(),
            pending_recs: Vec::new(),
            written: 0,
        })
    }

    /// Open an existing journal for a network with this `header`. Errors name the file
    /// and what is wrong (another network size, garbage at line L / byte B); a torn
    /// last line and records after the last mark are dropped (see [`Recovery`]).
    pub fn open(path: &Path, header: &str, sync: bool) -> anyhow::Result<(Journal, Recovery)> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("reading core journal {}", path.display()))?;
        let file_name = path.display().to_string();
        let mut rec = Recovery::default();
        // A torn last line: everything after the last newline.
        let complete = match bytes.iter().rposition(|&b| b == b'\n') {
            Some(i) => i + 1,
            None => 0,
        };
        rec.torn_bytes = bytes.len() - complete;
        let text = std::str::from_utf8(&bytes[..complete]).map_err(|e| {
            anyhow::anyhow!(
                "{file_name}: not a core journal: invalid UTF-8 at byte {}",
                e.valid_up_to()
            )
        })?;
        let mut lines = text.split_inclusive('\n');
        let Some(first) = lines.next() else {
            bail!(
                "{file_name}: empty or truncated core journal (no header line; expected {MAGIC:?})"
            );
        };
        let first_line = first.trim_end();
        if !first_line.starts_with(MAGIC) {
            bail!(
                "{file_name}: not a core journal (line 1 is {:?}, expected {MAGIC:?} ...)",
                first_line.chars().take(60).collect::<String>()
            );
        }
        if first_line != header {
            bail!(
                "{file_name}: journal of another network: {:?}, this core is {:?} \
                 (use the journal of this run, or start a new run)",
                first_line,
                header
            );
        }
        let header_len = first.len() as u64;
        let mut recs = Vec::new();
        let mut marks = Vec::new();
        let mut offset = header_len;
        let mut last_mark_now = 0u64;
        for (i, line) in lines.enumerate() {
            let lineno = i + 2;
            let bad = |what: &str| {
                anyhow::anyhow!(
                    "{file_name}: line {lineno} (byte {offset}): {what}: {:?}",
                    line.trim_end().chars().take(60).collect::<String>()
                )
            };
            let mut it = line.split_ascii_whitespace();
            let r = match it.next() {
                Some("i") => {
                    let tick: u64 = it
                        .next()
                        .and_then(|t| t.parse().ok())
                        .ok_or_else(|| bad("expected `i TICK NEURON...`"))?;
                    let neurons = it
                        .map(|n| n.parse::<u32>())
                        .collect::<Result<Vec<_>, _>>()
                        .map_err(|_| bad("expected neuron numbers"))?;
                    if tick < last_mark_now {
                        return Err(bad(&format!(
                            "injection at tick {tick} before the mark at {last_mark_now}"
                        )));
                    }
                    Rec::Inject { tick, neurons }
                }
                Some("m") => {
                    let now: u64 = it
                        .next()
                        .and_then(|t| t.parse().ok())
                        .ok_or_else(|| bad("expected `m NOW`"))?;
                    if now < last_mark_now {
                        return Err(bad(&format!(
                            "mark {now} goes back before the mark at {last_mark_now}"
                        )));
                    }
                    last_mark_now = now;
                    Rec::Mark { now }
                }
                _ => return Err(bad("not a journal record (expected `i ...` or `m ...`)")),
            };
            offset += line.len() as u64;
            let is_mark = matches!(r, Rec::Mark { .. });
            recs.push(r);
            if is_mark {
                marks.push((last_mark_now, recs.len(), offset));
            }
        }
        let keep = marks.last().map(|m| m.1).unwrap_or(0);
        let len = marks.last().map(|m| m.2).unwrap_or(header_len);
        rec.dropped_records = recs.len() - keep;
        recs.truncate(keep);
        rec.marks = marks.len();
        rec.last_mark = last_mark_now;
        let file = OpenOptions::new()
            .write(true)
            .open(path)
            .with_context(|| format!("opening core journal {}", path.display()))?;
        file.set_len(len)
            .with_context(|| format!("truncating core journal {}", path.display()))?;
        let mut j = Journal {
            path: path.to_path_buf(),
            file,
            sync,
            recs,
            marks,
            header_len,
            pending: String::new(),
            pending_recs: Vec::new(),
            written: 0,
        };
        use std::io::Seek;
        j.file
            .seek(std::io::SeekFrom::End(0))
            .with_context(|| format!("seeking core journal {}", path.display()))?;
        Ok((j, rec))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Remember injected neurons (applied at `tick`); written with the next mark.
    pub fn inject(&mut self, tick: u64, neurons: &[u32]) {
        if neurons.is_empty() {
            return;
        }
        let _ = write!(self.pending, "i {tick}");
        for n in neurons {
            let _ = write!(self.pending, " {n}");
        }
        self.pending.push('\n');
        self.pending_recs.push(Rec::Inject {
            tick,
            neurons: neurons.to_vec(),
        });
    }

    /// Injections received since the last mark.
    pub fn dirty(&self) -> bool {
        !self.pending_recs.is_empty()
    }

    /// A checkpoint: the clock's next tick is `now`. Durable when this returns.
    pub fn mark(&mut self, now: u64) -> anyhow::Result<usize> {
        if self.marks.last().is_some_and(|m| m.0 == now) && self.pending_recs.is_empty() {
            return Ok(0);
        }
        let _ = writeln!(self.pending, "m {now}");
        let n = self.pending.len();
        self.file
            .write_all(self.pending.as_bytes())
            .with_context(|| format!("writing core journal {}", self.path.display()))?;
        if self.sync {
            self.file
                .sync_data()
                .with_context(|| format!("syncing core journal {}", self.path.display()))?;
        }
        self.pending.clear();
        self.recs.append(&mut self.pending_recs);
        self.recs.push(Rec::Mark { now });
        let end = self.marks.last().map(|m| m.2).unwrap_or(self.header_len) + n as u64;
        self.marks.push((now, self.recs.len(), end));
        self.written += n as u64;
        Ok(n)
    }

    /// Clocks of the marks, oldest first.
    pub fn marks(&self) -> Vec<u64> {
        self.marks.iter().map(|m| m.0).collect()
    }

    pub fn has_mark(&self, now: u64) -> bool {
        now == 0 || self.marks.iter().any(|m| m.0 == now)
    }

    /// Rebuild the state at the (last) mark with clock `now` into `brain` (a fresh
    /// network), and drop everything after it, in memory and in the file.
    pub fn rewind(&mut self, now: u64, brain: &mut brain::Brain) -> anyhow::Result<()> {
        let (keep, len) = if now == 0 {
            (0, self.header_len)
        } else {
            let Some(m) = self.marks.iter().rev().find(|m| m.0 == now) else {
                bail!(
                    "{}: no checkpoint with next tick {now} (marks: {:?})",
                    self.path.display(),
                    self.marks()
                );
            };
            (m.1, m.2)
        };
        replay(&self.recs[..keep], brain)
            .with_context(|| format!("replaying core journal {}", self.path.display()))?;
        self.recs.truncate(keep);
        self.marks.retain(|m| m.1 <= keep);
        self.pending.clear();
        self.pending_recs.clear();
        self.file
            .set_len(len)
            .with_context(|| format!("truncating core journal {}", self.path.display()))?;
        use std::io::Seek;
        self.file
            .seek(std::io::SeekFrom::End(0))
            .with_context(|| format!("seeking core journal {}", self.path.display()))?;
        Ok(())
    }

    /// Replay every complete mark into a fresh `brain` (after [`Journal::open`]).
    pub fn replay_all(&self, brain: &mut brain::Brain) -> anyhow::Result<()> {
        replay(&self.recs, brain)
            .with_context(|| format!("replaying core journal {}", self.path.display()))
    }
}

fn replay(recs: &[Rec], brain: &mut brain::Brain) -> anyhow::Result<()> {
    for r in recs {
        match r {
            Rec::Inject { tick, neurons } => {
                for &n in neurons {
                    brain
                        .inject(*tick, n)
                        .map_err(|e| anyhow::anyhow!("injection {n} at tick {tick}: {e}"))?;
                }
            }
            Rec::Mark { now } => {
                if *now > 0 {
                    brain.run_until(now - 1, &mut |_| {});
                }
                if brain.now() != *now {
                    bail!("mark {now}: the network is at {}", brain.now());
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use brain::{Brain, BrainConfig, Decoder};

    fn brain() -> Brain {
        Brain::new(&BrainConfig {
            width: 4,
            height: 4,
            decoder: Decoder::GateLevel,
        })
        .unwrap()
    }

    const H: &str = "hipponav-core-journal 1 width=4 height=4 decoder=gate";

    /// A reinforced learn of (p, k) at t, journaled, then run to t+62.
    fn op(b: &mut Brain, j: &mut Journal, t: u64, p: u32, k: u32, out: &mut Vec<(u64, u32)>) {
        let (inj, next) = b.layout().reinforced_learn(t, p, k as u8);
        for (tick, n) in inj {
            b.inject(tick, n).unwrap();
            j.inject(tick, &[n]);
        }
        b.run_until(next - 1, &mut |s| out.push((s.tick, s.neuron)));
    }

    #[test]
    fn reopen_and_rewind_reproduce_the_same_state() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("core.journal");
        let mut b = brain();
        let mut j = Journal::create(&path, H, false).unwrap();
        let mut first = Vec::new();
        op(&mut b, &mut j, 1, 3, 1, &mut first);
        j.mark(b.now()).unwrap();
        let mark = b.now();
        // An iteration after the mark, then a crash (nothing marked).
        let mut after = Vec::new();
        op(&mut b, &mut j, mark, 9, 5, &mut after);
        let w_after = b.ca3_weights();
        drop(j);
        // Reopen: back to the mark, the same iteration gives the same spikes + weights.
        let (mut j2, rec) = Journal::open(&path, H, false).unwrap();
        assert_eq!(rec.last_mark, mark);
        assert_eq!(
            rec.dropped_records, 0,
            "unmarked injections were never written"
        );
        let mut b2 = brain();
        j2.replay_all(&mut b2).unwrap();
        assert_eq!(b2.now(), mark);
        let mut again = Vec::new();
        op(&mut b2, &mut j2, mark, 9, 5, &mut again);
        assert_eq!(again, after);
        assert_eq!(b2.ca3_weights(), w_after);
        // In-process rewind to the mark after more marks.
        j2.mark(b2.now()).unwrap();
        let mut b3 = brain();
        j2.rewind(mark, &mut b3).unwrap();
        assert_eq!(b3.now(), mark);
        assert_eq!(j2.marks(), vec![mark]);
        let mut third = Vec::new();
        op(&mut b3, &mut j2, mark, 9, 5, &mut third);
        assert_eq!(third, after);
        // Rewind to the fresh network, and to a tick that was never a checkpoint.
        let mut b4 = brain();
        j2.rewind(0, &mut b4).unwrap();
        assert_eq!(b4.now(), 0);
        assert!(j2.rewind(12345, &mut brain()).is_err());
    }

    #[test]
    fn torn_tail_is_dropped_and_garbage_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("core.journal");
        let text = format!("{H}\ni 1 3 4\nm 10\ni 12 5\nm 20\ni 30 1\ni 31 2");
        std::fs::write(&path, &text).unwrap();
        let (_, rec) = Journal::open(&path, H, false).unwrap();
        assert_eq!(rec.last_mark, 20);
        assert_eq!(rec.marks, 2);
        assert_eq!(rec.dropped_records, 1, "`i 30 1` after the last mark");
        assert_eq!(rec.torn_bytes, "i 31 2".len());
        // The file now ends at the last mark.
        let now = std::fs::read_to_string(&path).unwrap();
        assert!(now.ends_with("m 20\n"), "{now:?}");

        std::fs::write(&path, format!("{H}\ni 1 3\nxyz\nm 10\n")).unwrap();
        let e = format!("{:#}", Journal::open(&path, H, false).err().unwrap());
        assert!(e.contains("core.journal") && e.contains("line 3"), "{e}");

        std::fs::write(&path, "SQLite format 3\0garbage\n").unwrap();
        let e = format!("{:#}", Journal::open(&path, H, false).err().unwrap());
        assert!(
            e.contains("core.journal") && e.contains("not a core journal"),
            "{e}"
        );

        std::fs::write(&path, "").unwrap();
        let e = format!("{:#}", Journal::open(&path, H, false).err().unwrap());
        assert!(e.contains("empty or truncated"), "{e}");

        let other = "hipponav-core-journal 1 width=6 height=6 decoder=gate";
        std::fs::write(&path, format!("{other}\nm 10\n")).unwrap();
        let e = format!("{:#}", Journal::open(&path, H, false).err().unwrap());
        assert!(
            e.contains("another network") && e.contains("width=6"),
            "{e}"
        );

        std::fs::write(&path, format!("{H}\nm 20\nm 10\n")).unwrap();
        let e = format!("{:#}", Journal::open(&path, H, false).err().unwrap());
        assert!(e.contains("goes back"), "{e}");
    }
}
