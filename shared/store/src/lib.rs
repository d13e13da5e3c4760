//! The durable map: one SQLite database (WAL journal); every write is one
//! transaction, or a savepoint in a group ([`Store::begin_group`]).
//!
//! Tables: `meta` (world identity), `updates` (every MapUpdate, keyed by seq — a
//! resent update is a no-op), `cells` (decoded current map: last learned state per
//! position), `checkpoints` (planner state at iteration boundaries), `poses` (robot
//! path), `snapshots` / `snapshot_chunks` (CA3 weight snapshots, assembled from
//! WeightChunks), `outputs` (files written at the end).
//!
//! Durability: WAL with `synchronous=NORMAL` survives a crash of any process (what
//! the restart tests exercise); `Sync::Full` also survives power loss at the price of
//! an fsync per commit.
//!
//! Files: the database is `<db>` with its `<db>-wal` (and `<db>-shm`), also after a
//! clean close: the writer does not checkpoint on close (see [`Store::open`]). Copy
//! all three, or fold the WAL in first (`sqlite3 map.db 'PRAGMA wal_checkpoint(TRUNCATE)'`).
use protocol::{Checkpoint, MapUpdate, Pose, WeightChunk};
use rusqlite::{params, Connection, OpenFlags, OptionalExtension};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("map store {path}: {source}")]
    Sql {
        path: String,
        #[source]
        source: rusqlite::Error,
    },
    #[error("map store {path}: {msg}")]
    Bad { path: String, msg: String },
}

pub type Result<T> = std::result::Result<T, StoreError>;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Sync {
    Normal,
    Full,
}

/// A stored controller checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointRow {
    pub seq: u64,
    pub iteration: u64,
    pub tick: u64,
    pub last_update: u64,
    pub json: String,
}

/// A complete weight snapshot, row-major `[cue][content]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    pub snapshot: u64,
    pub tick: u64,
    pub cues: u32,
    pub contents: u32,
    pub weights: Vec<f32>,
}

impl Snapshot {
    /// As (cue, content, w) triples in final_w.txt order.
    pub fn triples(&self) -> Vec<(u32, u32, f64)> {
        let mut v = Vec::with_capacity(self.weights.len());
        for c in 0..self.cues {
            for k in 0..self.contents {
                v.push((c, k, self.weights[(c * self.contents + k) as usize] as f64));
            }
        }
        v
    }
}

pub struct Store {
    conn: Connection,
    path: PathBuf,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS updates(seq INTEGER PRIMARY KEY, tick INTEGER NOT NULL,
    position INTEGER NOT NULL, state INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS cells(position INTEGER PRIMARY KEY, state INTEGER NOT NULL,
    seq INTEGER NOT NULL, tick INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS checkpoints(seq INTEGER PRIMARY KEY, iteration INTEGER NOT NULL,
    tick INTEGER NOT NULL, last_update INTEGER NOT NULL, json TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS poses(seq INTEGER PRIMARY KEY, cell_x INTEGER NOT NULL,
    cell_y INTEGER NOT NULL, heading INTEGER NOT NULL, x REAL NOT NULL, y REAL NOT NULL,
    theta REAL NOT NULL);
CREATE TABLE IF NOT EXISTS snapshots(snapshot INTEGER PRIMARY KEY, tick INTEGER NOT NULL,
    cues INTEGER NOT NULL, contents INTEGER NOT NULL, chunks INTEGER NOT NULL,
    weights BLOB);
CREATE TABLE IF NOT EXISTS snapshot_chunks(snapshot INTEGER NOT NULL, offset INTEGER NOT NULL,
    weights BLOB NOT NULL, PRIMARY KEY(snapshot, offset));
CREATE TABLE IF NOT EXISTS outputs(name TEXT PRIMARY KEY, path TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS spikes(tick INTEGER NOT NULL, pop INTEGER NOT NULL,
    neuron INTEGER NOT NULL, PRIMARY KEY(tick, pop, neuron)) WITHOUT ROWID;
";

/// `PRAGMA quick_check` on an existing database: Err naming the file and what SQLite
/// found (not a database, malformed pages, ...).
fn check_integrity(conn: &Connection, path: &str) -> Result<()> {
    let bad = |msg: String| StoreError::Bad {
        path: path.to_string(),
        msg: format!(
            "{msg}; the database is damaged (truncated or not a map-store file): \
             move it aside to start a new run, or restore it from a copy to resume"
        ),
    };
    let r: std::result::Result<Vec<String>, rusqlite::Error> =
        conn.prepare("PRAGMA quick_check").and_then(|mut st| {
            st.query_map([], |r| r.get::<_, String>(0))?
                .collect::<std::result::Result<Vec<_>, _>>()
        });
    match r {
        Ok(v) if v.len() == 1 && v[0] == "ok" => Ok(()),
        Ok(v) => Err(bad(format!("integrity check: {}", v.join("; ")))),
        Err(e) => Err(bad(e.to_string())),
    }
}

fn i(x: u64) -> i64 {
    // SQLite integers are i64; ticks and seqs never get near 2^63.
    x as i64
}

/// One `checkpoints` row, selected as `seq, iteration, tick, last_update, json`.
fn checkpoint_row(r: &rusqlite::Row) -> rusqlite::Result<CheckpointRow> {
    Ok(CheckpointRow {
        seq: r.get::<_, i64>(0)? as u64,
        iteration: r.get::<_, i64>(1)? as u64,
        tick: r.get::<_, i64>(2)? as u64,
        last_update: r.get::<_, i64>(3)? as u64,
        json: r.get(4)?,
    })
}

impl Store {
    /// Open (creating if needed) for writing.
    pub fn open(path: &Path, sync: Sync) -> Result<Store> {
        let p = path.display().to_string();
        let sql = |source| StoreError::Sql {
            path: p.clone(),
            source,
        };
        let existed = path.exists();
        let conn = Connection::open(path).map_err(sql)?;
        if existed {
            // A restarted store must not build on a damaged file: a truncated or
            // garbage database is an error naming the file, never a silent fresh start.
            check_integrity(&conn, &p)?;
        }
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(sql)?;
        let s = match sync {
            Sync::Normal => "NORMAL",
            Sync::Full => "FULL",
        };
        conn.pragma_update(None, "synchronous", s).map_err(sql)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(sql)?;
        // One transaction: one WAL commit instead of one per table (0.6 ms of a
        // new database's 1.3 ms schema on this machine, at every launch's start).
        conn.execute_batch(&format!("BEGIN;{SCHEMA}COMMIT;"))
            .map_err(sql)?;
        // Closing does not fold the WAL into the main file. That checkpoint
        // (fsync the WAL, copy its pages, fsync the file, unlink the WAL) took
        // 4-19 ms at the end of every launch, behind the outputs just written;
        // every later open (a restart, a reader, sqlite3) reads the WAL and folds
        // it in anyway. A crash of any process loses nothing; a power loss may
        // take what `synchronous=NORMAL` allows anyway, the commits since the
        // last checkpoint until the OS writes them back (`Sync::Full` fsyncs
        // every commit).
        conn.set_db_config(
            rusqlite::config::DbConfig::SQLITE_DBCONFIG_NO_CKPT_ON_CLOSE,
            true,
        )
        .map_err(sql)?;
        Ok(Store {
            conn,
            path: path.to_path_buf(),
        })
    }

    /// Open an existing database read-only (the planner looking for a checkpoint).
    /// `Ok(None)` if the file does not exist yet.
    pub fn open_read_only(path: &Path) -> Result<Option<Store>> {
        if !path.exists() {
            return Ok(None);
        }
        let p = path.display().to_string();
        let sql = |source| StoreError::Sql {
            path: p.clone(),
            source,
        };
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sql)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(sql)?;
        // A database created by another version would lack tables: say so clearly.
        let has: i64 = conn
            .query_row(
                "SELECT count(*) FROM sqlite_master WHERE type='table' AND name='checkpoints'",
                [],
                |r| r.get(0),
            )
            .map_err(sql)?;
        if has == 0 {
            let tables: i64 = conn
                .query_row(
                    "SELECT count(*) FROM sqlite_master WHERE type='table'",
                    [],
                    |r| r.get(0),
                )
                .map_err(sql)?;
            if tables == 0 {
                // Created but not written yet (the map-store is starting).
                return Ok(None);
            }
            return Err(StoreError::Bad {
                path: p.clone(),
                msg: "an SQLite database without map-store tables (not a map-store file)".into(),
            });
        }
        Ok(Some(Store {
            conn,
            path: path.to_path_buf(),
        }))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, source: rusqlite::Error) -> StoreError {
        StoreError::Sql {
            path: self.path.display().to_string(),
            source,
        }
    }

    /// Record which world this database belongs to; a database of another world is an
    /// error (a stale file from another run must not be mixed in).
    pub fn bind_world(&mut self, world: &str, width: u32, height: u32) -> Result<()> {
        let id = format!("{world} {width}x{height}");
        let old: Option<String> = self
            .conn
            .query_row("SELECT value FROM meta WHERE key='world'", [], |r| r.get(0))
            .optional()
            .map_err(|e| self.err(e))?;
        match old {
            Some(o) if o != id => Err(StoreError::Bad {
                path: self.path.display().to_string(),
                msg: format!("holds world {o:?}, not {id:?} (use a fresh --db file)"),
            }),
            Some(_) => Ok(()),
            None => {
                self.conn
                    .execute("INSERT INTO meta(key, value) VALUES('world', ?1)", [id])
                    .map_err(|e| self.err(e))?;
                Ok(())
            }
        }
    }

    pub fn world(&self) -> Result<Option<String>> {
        self.conn
            .query_row("SELECT value FROM meta WHERE key='world'", [], |r| r.get(0))
            .optional()
            .map_err(|e| self.err(e))
    }

    /// Group every write until [`Store::commit_group`] into one transaction: one WAL
    /// commit for everything a poll received instead of one per message (each write
    /// is a savepoint inside it, so a failed one is undone alone). Nothing is
    /// durable before the commit, so acknowledge only after it.
    pub fn begin_group(&mut self) -> Result<()> {
        self.conn.execute_batch("BEGIN").map_err(|e| self.err(e))
    }

    /// Commit the group [`Store::begin_group`] opened (a no-op outside one).
    pub fn commit_group(&mut self) -> Result<()> {
        if self.conn.is_autocommit() {
            return Ok(());
        }
        self.conn.execute_batch("COMMIT").map_err(|e| self.err(e))
    }

    /// Undo the open group, if any.
    pub fn rollback_group(&mut self) {
        if !self.conn.is_autocommit() {
            let _ = self.conn.execute_batch("ROLLBACK");
        }
    }

    /// Commit a map update. Returns false if this seq was already stored (a resend).
    pub fn apply_update(&mut self, u: &MapUpdate) -> Result<bool> {
        let tx = self.conn.savepoint().map_err(|e| StoreError::Sql {
            path: self.path.display().to_string(),
            source: e,
        })?;
        // Cached statements: parsing the SQL again on every update, checkpoint and
        // pose was a good part of the map-store's CPU during a run.
        let n = tx
            .prepare_cached(
                "INSERT OR IGNORE INTO updates(seq, tick, position, state) VALUES(?1, ?2, ?3, ?4)",
            )
            .and_then(|mut st| st.execute(params![i(u.seq), i(u.tick), u.position, u.state]))
            .map_err(|e| StoreError::Sql {
                path: self.path.display().to_string(),
                source: e,
            })?;
        if n == 1 {
            // Last learn wins, by seq (updates can only arrive out of order on resend).
            tx.prepare_cached(
                "INSERT INTO cells(position, state, seq, tick) VALUES(?1, ?2, ?3, ?4)
                 ON CONFLICT(position) DO UPDATE SET state=excluded.state, seq=excluded.seq,
                 tick=excluded.tick WHERE excluded.seq > cells.seq",
            )
            .and_then(|mut st| st.execute(params![u.position, u.state, i(u.seq), i(u.tick)]))
            .map_err(|e| StoreError::Sql {
                path: self.path.display().to_string(),
                source: e,
            })?;
        }
        tx.commit().map_err(|e| StoreError::Sql {
            path: self.path.display().to_string(),
            source: e,
        })?;
        Ok(n == 1)
    }

    /// Commit a checkpoint. Returns false if this seq was already stored with the same
    /// content. A seq stored with other content is replaced: after a rewind the planner
    /// re-sends the same seqs, and the newest life of the run is the one that counts.
    pub fn apply_checkpoint(&mut self, c: &Checkpoint) -> Result<bool> {
        let json = c.json.as_str().into_owned();
        let old: Option<(i64, i64, i64, String)> = self
            .conn
            .prepare_cached(
                "SELECT iteration, tick, last_update, json FROM checkpoints WHERE seq=?1",
            )
            .and_then(|mut st| {
                st.query_row([i(c.seq)], |r| {
                    Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?))
                })
            })
            .optional()
            .map_err(|e| self.err(e))?;
        if old.as_ref().is_some_and(|o| {
            o.0 == i(c.iteration) && o.1 == i(c.tick) && o.2 == i(c.last_update) && o.3 == json
        }) {
            return Ok(false);
        }
        self.conn
            .prepare_cached(
                "INSERT OR REPLACE INTO checkpoints(seq, iteration, tick, last_update, json)
                 VALUES(?1, ?2, ?3, ?4, ?5)",
            )
            .and_then(|mut st| {
                st.execute(params![
                    i(c.seq),
                    i(c.iteration),
                    i(c.tick),
                    i(c.last_update),
                    json
                ])
            })
            .map_err(|e| self.err(e))?;
        Ok(true)
    }

    /// Commit output spikes `(tick, population code, neuron)` in one transaction. A
    /// spike already stored (a replay after a rewind re-emits the same ones) is a
    /// no-op. Returns how many were new.
    pub fn add_spikes(&mut self, spikes: &[(u64, u32, u32)]) -> Result<u64> {
        if spikes.is_empty() {
            return Ok(0);
        }
        let path = self.path.display().to_string();
        let sql = |source| StoreError::Sql {
            path: path.clone(),
            source,
        };
        let tx = self.conn.savepoint().map_err(sql)?;
        let mut n = 0u64;
        {
            let mut st = tx
                .prepare_cached(
                    "INSERT OR IGNORE INTO spikes(tick, pop, neuron) VALUES(?1, ?2, ?3)",
                )
                .map_err(sql)?;
            for &(t, p, k) in spikes {
                n += st.execute(params![i(t), p, k]).map_err(sql)? as u64;
            }
        }
        tx.commit().map_err(sql)?;
        Ok(n)
    }

    /// Every stored spike in output order: tick, then population (IL, OL, PPC), then
    /// neuron — the order the core emits them in.
    pub fn spikes(&self) -> Result<Vec<(u64, u32, u32)>> {
        let mut st = self
            .conn
            .prepare("SELECT tick, pop, neuron FROM spikes ORDER BY tick, pop, neuron")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], |r| {
                Ok((r.get::<_, i64>(0)? as u64, r.get(1)?, r.get(2)?))
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| self.err(e))
    }

    /// The checkpoint with this seq, if stored.
    pub fn checkpoint(&self, seq: u64) -> Result<Option<CheckpointRow>> {
        self.conn
            .query_row(
                "SELECT seq, iteration, tick, last_update, json FROM checkpoints WHERE seq=?1",
                [i(seq)],
                checkpoint_row,
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    /// The learned state per position (index = position − 1) from the updates with
    /// seq ≤ `last_update`: the map log as of a checkpoint.
    pub fn map_at(&self, width: u32, height: u32, last_update: u64) -> Result<Vec<u8>> {
        let n = (width * height) as usize;
        let mut map = vec![0u8; n];
        for (seq, _, p, s) in self.updates()? {
            if seq <= last_update && p >= 1 && (p as usize) <= n {
                map[p as usize - 1] = s;
            }
        }
        Ok(map)
    }

    pub fn apply_pose(&mut self, p: &Pose) -> Result<bool> {
        let n = self
            .conn
            .prepare_cached(
                "INSERT OR IGNORE INTO poses(seq, cell_x, cell_y, heading, x, y, theta)
                 VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            )
            .and_then(|mut st| {
                st.execute(params![
                    i(p.seq),
                    p.cell_x,
                    p.cell_y,
                    p.heading,
                    p.x,
                    p.y,
                    p.theta
                ])
            })
            .map_err(|e| self.err(e))?;
        Ok(n == 1)
    }

    /// How many robot poses are stored.
    pub fn pose_count(&self) -> Result<u64> {
        self.conn
            .query_row("SELECT count(*) FROM poses", [], |r| r.get::<_, i64>(0))
            .map(|n| n as u64)
            .map_err(|e| self.err(e))
    }

    /// The robot pose with the highest seq: (seq, cell x, cell y), None if none.
    pub fn last_pose(&self) -> Result<Option<(u64, i32, i32)>> {
        self.conn
            .query_row(
                "SELECT seq, cell_x, cell_y FROM poses ORDER BY seq DESC LIMIT 1",
                [],
                |r| Ok((r.get::<_, i64>(0)? as u64, r.get(1)?, r.get(2)?)),
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    /// Store one chunk; when the snapshot is complete, assemble it (one transaction)
    /// and return it.
    pub fn add_weight_chunk(&mut self, c: &WeightChunk) -> Result<Option<Snapshot>> {
        let total = c.cues as u64 * c.contents as u64;
        let w = c.weights.as_slice();
        if c.chunks == 0 || c.offset as u64 + w.len() as u64 > total {
            return Err(StoreError::Bad {
                path: self.path.display().to_string(),
                msg: format!(
                    "WeightChunk snapshot {}: offset {} + {} weights exceeds {}x{} matrix (chunks {})",
                    c.snapshot,
                    c.offset,
                    w.len(),
                    c.cues,
                    c.contents,
                    c.chunks
                ),
            });
        }
        let path = self.path.display().to_string();
        let sql = |source| StoreError::Sql {
            path: path.clone(),
            source,
        };
        let tx = self.conn.savepoint().map_err(sql)?;
        tx.execute(
            "INSERT OR IGNORE INTO snapshots(snapshot, tick, cues, contents, chunks) VALUES(?1, ?2, ?3, ?4, ?5)",
            params![i(c.snapshot), i(c.tick), c.cues, c.contents, c.chunks],
        )
        .map_err(sql)?;
        let blob: Vec<u8> = w.iter().flat_map(|x| x.to_le_bytes()).collect();
        tx.execute(
            "INSERT OR IGNORE INTO snapshot_chunks(snapshot, offset, weights) VALUES(?1, ?2, ?3)",
            params![i(c.snapshot), c.offset, blob],
        )
        .map_err(sql)?;
        let have: i64 = tx
            .query_row(
                "SELECT count(*) FROM snapshot_chunks WHERE snapshot=?1",
                [i(c.snapshot)],
                |r| r.get(0),
            )
            .map_err(sql)?;
        let done: bool = tx
            .query_row(
                "SELECT weights IS NOT NULL FROM snapshots WHERE snapshot=?1",
                [i(c.snapshot)],
                |r| r.get(0),
            )
            .map_err(sql)?;
        let mut out = None;
        if have as u64 == c.chunks as u64 && !done {
            let mut weights = vec![0f32; total as usize];
            let mut filled = 0usize;
            {
                let mut st = tx
                    .prepare("SELECT offset, weights FROM snapshot_chunks WHERE snapshot=?1")
                    .map_err(sql)?;
                let rows = st
                    .query_map([i(c.snapshot)], |r| {
                        Ok((r.get::<_, u32>(0)?, r.get::<_, Vec<u8>>(1)?))
                    })
                    .map_err(sql)?;
                for row in rows {
                    let (off, b) = row.map_err(sql)?;
                    for (j, q) in b.chunks_exact(4).enumerate() {
                        if let Some(slot) = weights.get_mut(off as usize + j) {
                            *slot = f32::from_le_bytes([q[0], q[1], q[2], q[3]]);
                            filled += 1;
                        }
                    }
                }
            }
            if filled != total as usize {
                return Err(StoreError::Bad {
                    path: self.path.display().to_string(),
                    msg: format!(
                        "snapshot {}: {} chunks cover {filled} of {total} weights",
                        c.snapshot, c.chunks
                    ),
                });
            }
            let blob: Vec<u8> = weights.iter().flat_map(|x| x.to_le_bytes()).collect();
            tx.execute(
                "UPDATE snapshots SET weights=?2 WHERE snapshot=?1",
                params![i(c.snapshot), blob],
            )
            .map_err(sql)?;
            tx.execute(
                "DELETE FROM snapshot_chunks WHERE snapshot=?1",
                [i(c.snapshot)],
            )
            .map_err(sql)?;
            out = Some(Snapshot {
                snapshot: c.snapshot,
                tick: c.tick,
                cues: c.cues,
                contents: c.contents,
                weights,
            });
        }
        tx.commit().map_err(sql)?;
        Ok(out)
    }

    /// The complete snapshot with the highest tick.
    pub fn latest_snapshot(&self) -> Result<Option<Snapshot>> {
        self.conn
            .query_row(
                "SELECT snapshot, tick, cues, contents, weights FROM snapshots
                 WHERE weights IS NOT NULL ORDER BY tick DESC, snapshot DESC LIMIT 1",
                [],
                |r| {
                    let b: Vec<u8> = r.get(4)?;
                    Ok(Snapshot {
                        snapshot: r.get::<_, i64>(0)? as u64,
                        tick: r.get::<_, i64>(1)? as u64,
                        cues: r.get(2)?,
                        contents: r.get(3)?,
                        weights: b
                            .chunks_exact(4)
                            .map(|q| f32::from_le_bytes([q[0], q[1], q[2], q[3]]))
                            .collect(),
                    })
                },
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    pub fn latest_checkpoint(&self) -> Result<Option<CheckpointRow>> {
        self.conn
            .query_row(
                "SELECT seq, iteration, tick, last_update, json FROM checkpoints
                 ORDER BY seq DESC LIMIT 1",
                [],
                checkpoint_row,
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    /// Highest stored MapUpdate seq (0 if none): a resumed planner continues after it.
    pub fn max_update_seq(&self) -> Result<u64> {
        let v: Option<i64> = self
            .conn
            .query_row("SELECT max(seq) FROM updates", [], |r| r.get(0))
            .map_err(|e| self.err(e))?;
        Ok(v.unwrap_or(0) as u64)
    }

    pub fn max_checkpoint_seq(&self) -> Result<u64> {
        let v: Option<i64> = self
            .conn
            .query_row("SELECT max(seq) FROM checkpoints", [], |r| r.get(0))
            .map_err(|e| self.err(e))?;
        Ok(v.unwrap_or(0) as u64)
    }

    pub fn update_count(&self) -> Result<u64> {
        let v: i64 = self
            .conn
            .query_row("SELECT count(*) FROM updates", [], |r| r.get(0))
            .map_err(|e| self.err(e))?;
        Ok(v as u64)
    }

    /// All updates in seq order: (seq, tick, position, state).
    pub fn updates(&self) -> Result<Vec<(u64, u64, u32, u8)>> {
        let mut st = self
            .conn
            .prepare("SELECT seq, tick, position, state FROM updates ORDER BY seq")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)? as u64,
                    r.get::<_, i64>(1)? as u64,
                    r.get(2)?,
                    r.get(3)?,
                ))
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| self.err(e))
    }

    /// The decoded current map, row-major (index = position − 1); unexplored = 0.
    pub fn current_map(&self, width: u32, height: u32) -> Result<Vec<u8>> {
        let n = (width * height) as usize;
        let mut map = vec![0u8; n];
        let mut st = self
            .conn
            .prepare("SELECT position, state FROM cells")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], |r| Ok((r.get::<_, u32>(0)?, r.get::<_, u8>(1)?)))
            .map_err(|e| self.err(e))?;
        for row in rows {
            let (p, s) = row.map_err(|e| self.err(e))?;
            if p >= 1 && (p as usize) <= n {
                map[p as usize - 1] = s;
            }
        }
        Ok(map)
    }

    /// Robot path: the cells of the stored poses in seq order, consecutive repeats dropped.
    pub fn path_cells(&self) -> Result<Vec<(i32, i32)>> {
        let mut st = self
            .conn
            .prepare("SELECT cell_x, cell_y FROM poses ORDER BY seq")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], |r| Ok((r.get::<_, i32>(0)?, r.get::<_, i32>(1)?)))
            .map_err(|e| self.err(e))?;
        let mut v: Vec<(i32, i32)> = Vec::new();
        for row in rows {
            let c = row.map_err(|e| self.err(e))?;
            if v.last() != Some(&c) {
                v.push(c);
            }
        }
        Ok(v)
    }

    pub fn record_output(&mut self, name: &str, path: &Path) -> Result<()> {
        self.conn
            .execute(
                "INSERT OR REPLACE INTO outputs(name, path) VALUES(?1, ?2)",
                params![name, path.display().to_string()],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    pub fn outputs(&self) -> Result<Vec<(String, String)>> {
        let mut st = self
            .conn
            .prepare("SELECT name, path FROM outputs ORDER BY name")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(|e| self.err(e))?;
        rows.collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| self.err(e))
    }
}
