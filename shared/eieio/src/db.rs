//! The tool chain's "input/output database" (SQLite), the schema of
//! spinnfrontendcommon's `db.sql`: the board side writes it, the host reads the
//! same rows the reference `DatabaseReader` reads (through the same views).
use rusqlite::{params, Connection, OpenFlags, OptionalExtension};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum DbError {
    #[error("database {path}: {source}")]
    Sql {
        path: PathBuf,
        source: rusqlite::Error,
    },
    #[error("database {path}: {what}")]
    Content { path: PathBuf, what: String },
}

/// Tables and views of db.sql (same names and columns; the host side only
/// depends on the views).
const SCHEMA: &str = r#"
PRAGMA foreign_keys = ON;
CREATE TABLE IF NOT EXISTS configuration_parameters(parameter_id TEXT, value REAL, PRIMARY KEY (parameter_id));
CREATE TABLE IF NOT EXISTS proxy_configuration(kind TEXT NOT NULL, name TEXT NOT NULL, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS Machine_layout(machine_id INTEGER PRIMARY KEY AUTOINCREMENT, x_dimension INTEGER, y_dimension INTEGER);
CREATE TABLE IF NOT EXISTS Machine_chip(no_processors INTEGER, chip_x INTEGER, chip_y INTEGER, machine_id INTEGER,
    ip_address INTEGER, nearest_ethernet_x INTEGER, nearest_ethernet_y INTEGER,
    PRIMARY KEY (chip_x, chip_y, machine_id), FOREIGN KEY (machine_id) REFERENCES Machine_layout(machine_id));
CREATE TABLE IF NOT EXISTS Application_vertices(vertex_id INTEGER PRIMARY KEY AUTOINCREMENT, vertex_label TEXT);
CREATE TABLE IF NOT EXISTS Machine_vertices(vertex_id INTEGER PRIMARY KEY AUTOINCREMENT, label TEXT);
CREATE TABLE IF NOT EXISTS graph_mapper_vertex(application_vertex_id INTEGER, machine_vertex_id INTEGER,
    PRIMARY KEY (application_vertex_id, machine_vertex_id),
    FOREIGN KEY (machine_vertex_id) REFERENCES Machine_vertices(vertex_id),
    FOREIGN KEY (application_vertex_id) REFERENCES Application_vertices(vertex_id));
CREATE TABLE IF NOT EXISTS Placements(vertex_id INTEGER PRIMARY KEY, machine_id INTEGER, chip_x INTEGER, chip_y INTEGER, chip_p INTEGER,
    FOREIGN KEY (vertex_id) REFERENCES Machine_vertices(vertex_id),
    FOREIGN KEY (chip_x, chip_y, machine_id) REFERENCES Machine_chip(chip_x, chip_y, machine_id));
CREATE TABLE IF NOT EXISTS m_vertex_to_lpg_vertex(pre_vertex_id INTEGER, partition_id TEXT, post_vertex_id INTEGER,
    PRIMARY KEY (pre_vertex_id, partition_id, post_vertex_id)
    FOREIGN KEY (pre_vertex_id) REFERENCES Machine_vertices(vertex_id),
    FOREIGN KEY (post_vertex_id) REFERENCES Machine_vertices(vertex_id));
CREATE TABLE IF NOT EXISTS IP_tags(vertex_id INTEGER, tag INTEGER, board_address TEXT, ip_address TEXT, port INTEGER, strip_sdp BOOLEAN,
    PRIMARY KEY (vertex_id, tag, board_address, ip_address, port, strip_sdp),
    FOREIGN KEY (vertex_id) REFERENCES Machine_vertices(vertex_id));
CREATE TABLE IF NOT EXISTS event_to_atom_mapping(vertex_id INTEGER, atom_id INTEGER, event_id INTEGER PRIMARY KEY,
    FOREIGN KEY (vertex_id) REFERENCES Machine_vertices(vertex_id));
CREATE VIEW IF NOT EXISTS label_event_atom_view AS SELECT
    e_to_a.atom_id AS atom, e_to_a.event_id AS event, app_vtx.vertex_label AS label
  FROM event_to_atom_mapping AS e_to_a
  JOIN Machine_vertices as machine_vertices ON e_to_a.vertex_id == machine_vertices.vertex_id
  JOIN graph_mapper_vertex as mapper ON machine_vertices.vertex_id == mapper.machine_vertex_id
  JOIN Application_vertices AS app_vtx ON mapper.application_vertex_id == app_vtx.vertex_id;
CREATE VIEW IF NOT EXISTS app_output_tag_view AS SELECT
    IP_tags.ip_address AS ip_address, IP_tags.port AS port, IP_tags.strip_sdp AS strip_sdp,
    IP_tags.board_address AS board_address, IP_tags.tag AS tag,
    pre_app_vertices.vertex_label AS pre_vertex_label, lpg_vertices.label AS post_vertex_label,
    lpg_placements.chip_x AS chip_x, lpg_placements.chip_y AS chip_y
  FROM m_vertex_to_lpg_vertex
  JOIN IP_Tags ON m_vertex_to_lpg_vertex.post_vertex_id = IP_tags.vertex_id
  JOIN Machine_vertices AS lpg_vertices ON m_vertex_to_lpg_vertex.post_vertex_id = lpg_vertices.vertex_id
  JOIN graph_mapper_vertex AS pre_mapper ON m_vertex_to_lpg_vertex.pre_vertex_id = pre_mapper.machine_vertex_id
  JOIN Application_vertices AS pre_app_vertices ON pre_mapper.application_vertex_id = pre_app_vertices.vertex_id
  JOIN Placements AS lpg_placements ON lpg_placements.vertex_id = lpg_vertices.vertex_id;
CREATE VIEW IF NOT EXISTS application_vertex_placements AS SELECT
    Placements.chip_x AS x, Placements.chip_y AS y, Placements.chip_p AS p, Application_vertices.vertex_label AS vertex_label
  FROM Placements
  JOIN graph_mapper_vertex ON Placements.vertex_id = graph_mapper_vertex.machine_vertex_id
  JOIN Application_vertices ON graph_mapper_vertex.application_vertex_id = Application_vertices.vertex_id;
CREATE VIEW IF NOT EXISTS chip_eth_info AS SELECT
    chip.chip_x AS x, chip.chip_y AS y, eth_chip.chip_x AS eth_x, eth_chip.chip_y AS eth_y, eth_chip.ip_address AS eth_ip_address
  FROM Machine_chip AS chip
  JOIN Machine_chip AS eth_chip ON chip.nearest_ethernet_x = eth_chip.chip_x AND chip.nearest_ethernet_y = eth_chip.chip_y;
"#;

/// One population as the board side places it.
#[derive(Debug, Clone, PartialEq)]
pub struct DbPopulation {
    pub label: String,
    pub atoms: u32,
    /// Routing key of atom 0; atom i has key base_key + i.
    pub base_key: u32,
    pub x: u8,
    pub y: u8,
    pub p: u8,
    /// Recorded by the live packet gatherer (live output).
    pub live_output: bool,
}

/// The live packet gatherer and its IP tag.
#[derive(Debug, Clone, PartialEq)]
pub struct DbLpg {
    /// Machine vertex label; hosts match it by prefix (sPyNNaker: "LiveSpikeReceiver").
    pub label: String,
    pub x: u8,
    pub y: u8,
    pub p: u8,
    pub tag: u8,
    /// Where the tag initially points (the host re-points it with SCP).
    pub host: String,
    pub port: u16,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DbSpec {
    /// Run time in ms (the reference reader requires a value).
    pub runtime_ms: f64,
    /// Machine time step in µs (1000 = 1 ms ticks).
    pub machine_time_step_us: f64,
    /// IP address of the Ethernet chip (0, 0).
    pub board_ip: String,
    pub populations: Vec<DbPopulation>,
    pub lpg: DbLpg,
}

fn sql(path: &Path) -> impl Fn(rusqlite::Error) -> DbError + '_ {
    move |source| DbError::Sql {
        path: path.to_path_buf(),
        source,
    }
}

/// Write the database (replacing any file at `path`).
pub fn write(path: &Path, spec: &DbSpec) -> Result<(), DbError> {
    let e = sql(path);
    if path.exists() {
        std::fs::remove_file(path).map_err(|io| DbError::Content {
            path: path.into(),
            what: format!("cannot replace: {io}"),
        })?;
    }
    let mut c = Connection::open(path).map_err(&e)?;
    c.execute_batch(SCHEMA).map_err(&e)?;
    let t = c.transaction().map_err(&e)?;
    for (k, v) in [
        ("runtime", spec.runtime_ms),
        ("machine_time_step", spec.machine_time_step_us),
    ] {
        t.execute(
            "INSERT INTO configuration_parameters(parameter_id, value) VALUES (?1, ?2)",
            params![k, v],
        )
        .map_err(&e)?;
    }
    let mut chips: Vec<(u8, u8)> = spec.populations.iter().map(|p| (p.x, p.y)).collect();
    chips.push((spec.lpg.x, spec.lpg.y));
    chips.push((0, 0));
    chips.sort();
    chips.dedup();
    let (mx, my) = chips.iter().fold((1u32, 1u32), |(a, b), &(x, y)| {
        (a.max(x as u32 + 1), b.max(y as u32 + 1))
    });
    t.execute(
        "INSERT INTO Machine_layout(machine_id, x_dimension, y_dimension) VALUES (0, ?1, ?2)",
        params![mx, my],
    )
    .map_err(&e)?;
    for (x, y) in chips {
        let ip: Option<&str> = if (x, y) == (0, 0) {
            Some(&spec.board_ip)
        } else {
            None
        };
        t.execute(
            "INSERT INTO Machine_chip(no_processors, chip_x, chip_y, machine_id, ip_address, nearest_ethernet_x, nearest_ethernet_y)
             VALUES (18, ?1, ?2, 0, ?3, 0, 0)",
            params![x, y, ip],
        )
        .map_err(&e)?;
    }
    let vertex = |app: &str, mach: &str, x: u8, y: u8, p: u8| -> Result<i64, DbError> {
        t.execute(
            "INSERT INTO Application_vertices(vertex_label) VALUES (?1)",
            params![app],
        )
        .map_err(&e)?;
        let a = t.last_insert_rowid();
        t.execute(
            "INSERT INTO Machine_vertices(label) VALUES (?1)",
            params![mach],
        )
        .map_err(&e)?;
        let m = t.last_insert_rowid();
        t.execute("INSERT INTO graph_mapper_vertex(application_vertex_id, machine_vertex_id) VALUES (?1, ?2)", params![a, m]).map_err(&e)?;
        t.execute("INSERT INTO Placements(vertex_id, machine_id, chip_x, chip_y, chip_p) VALUES (?1, 0, ?2, ?3, ?4)", params![m, x, y, p])
            .map_err(&e)?;
        Ok(m)
    };
    let l = &spec.lpg;
    let lpg = vertex(&l.label, &l.label, l.x, l.y, l.p)?;
    let mut pops = Vec::new();
    for p in &spec.populations {
        let mach = format!("{}:0:{}", p.label, p.atoms.saturating_sub(1));
        pops.push((vertex(&p.label, &mach, p.x, p.y, p.p)?, p));
    }
    t.execute(
        "INSERT INTO IP_tags(vertex_id, tag, board_address, ip_address, port, strip_sdp) VALUES (?1, ?2, ?3, ?4, ?5, 1)",
        params![lpg, l.tag, spec.board_ip, l.host, l.port],
    )
    .map_err(&e)?;
    for (m, p) in pops {
        for a in 0..p.atoms {
            t.execute(
                "INSERT INTO event_to_atom_mapping(vertex_id, atom_id, event_id) VALUES (?1, ?2, ?3)",
                params![m, a, p.base_key as i64 + a as i64],
            )
            .map_err(&e)?;
        }
        if p.live_output {
            t.execute(
                "INSERT INTO m_vertex_to_lpg_vertex(pre_vertex_id, partition_id, post_vertex_id) VALUES (?1, 'SPIKE', ?2)",
                params![m, lpg],
            )
            .map_err(&e)?;
        }
    }
    t.commit().map_err(&e)?;
    Ok(())
}

/// Live-output details of one population (`DatabaseReader.get_live_output_details`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveOutput {
    pub ip_address: String,
    pub port: u16,
    pub strip_sdp: bool,
    pub board_address: String,
    pub tag: u8,
    pub chip_x: u8,
    pub chip_y: u8,
}

/// Read side, the queries of the reference host.
pub struct Database {
    path: PathBuf,
    conn: Connection,
}

impl Database {
    pub fn open(path: &Path) -> Result<Database, DbError> {
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sql(path))?;
        Ok(Database {
            path: path.to_path_buf(),
            conn,
        })
    }

    fn content(&self, what: String) -> DbError {
        DbError::Content {
            path: self.path.clone(),
            what,
        }
    }

    pub fn config(&self, name: &str) -> Result<Option<f64>, DbError> {
        self.conn
            .query_row(
                "SELECT value FROM configuration_parameters WHERE parameter_id = ?1 LIMIT 1",
                params![name],
                |r| r.get(0),
            )
            .optional()
            .map_err(sql(&self.path))
    }

    /// atom id → routing key of population `label`.
    pub fn atom_to_key(&self, label: &str) -> Result<BTreeMap<u32, u32>, DbError> {
        let e = sql(&self.path);
        let mut st = self
            .conn
            .prepare("SELECT atom, event FROM label_event_atom_view WHERE label = ?1")
            .map_err(&e)?;
        let rows = st
            .query_map(params![label], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?))
            })
            .map_err(&e)?;
        let mut m = BTreeMap::new();
        for row in rows {
            let (a, k) = row.map_err(&e)?;
            let (Ok(a), Ok(k)) = (u32::try_from(a), u32::try_from(k)) else {
                return Err(self.content(format!(
                    "population {label:?}: atom {a} / key {k} out of 32-bit range"
                )));
            };
            m.insert(a, k);
        }
        Ok(m)
    }

    pub fn placements(&self, label: &str) -> Result<Vec<(u8, u8, u8)>, DbError> {
        let e = sql(&self.path);
        let mut st = self
            .conn
            .prepare("SELECT x, y, p FROM application_vertex_placements WHERE vertex_label = ?1")
            .map_err(&e)?;
        let rows = st
            .query_map(params![label], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                ))
            })
            .map_err(&e)?;
        let mut v = Vec::new();
        for row in rows {
            let (x, y, p) = row.map_err(&e)?;
            match (u8::try_from(x), u8::try_from(y), u8::try_from(p)) {
                (Ok(x), Ok(y), Ok(p)) if p < 32 => v.push((x, y, p)),
                _ => {
                    return Err(self.content(format!(
                        "placement of {label:?}: ({x}, {y}, {p}) is not a SpiNNaker core"
                    )))
                }
            }
        }
        Ok(v)
    }

    /// IP address of the Ethernet chip nearest to (x, y) (falls back to chip 0,0 as the reference does).
    pub fn ip_address(&self, x: u8, y: u8) -> Result<Option<String>, DbError> {
        self.conn
            .query_row(
                "SELECT eth_ip_address FROM chip_eth_info WHERE x = ?1 AND y = ?2 OR x = 0 AND y = 0 ORDER BY x DESC LIMIT 1",
                params![x, y],
                |r| r.get::<_, Option<String>>(0),
            )
            .optional()
            .map(|o| o.flatten())
            .map_err(sql(&self.path))
    }

    pub fn live_output(&self, label: &str, lpg_label: &str) -> Result<Option<LiveOutput>, DbError> {
        let e = sql(&self.path);
        let row = self
            .conn
            .query_row(
                "SELECT ip_address, port, strip_sdp, board_address, tag, chip_x, chip_y FROM app_output_tag_view
                 WHERE pre_vertex_label = ?1 AND post_vertex_label LIKE ?2 LIMIT 1",
                params![label, format!("{lpg_label}%")],
                |r| {
                    Ok((
                        r.get::<_, String>(0)?,
                        r.get::<_, i64>(1)?,
                        r.get::<_, bool>(2)?,
                        r.get::<_, String>(3)?,
                        r.get::<_, i64>(4)?,
                        r.get::<_, i64>(5)?,
                        r.get::<_, i64>(6)?,
                    ))
                },
            )
            .optional()
            .map_err(&e)?;
        let Some((ip, port, strip, board, tag, x, y)) = row else {
            return Ok(None);
        };
        match (
            u16::try_from(port),
            u8::try_from(tag),
            u8::try_from(x),
            u8::try_from(y),
        ) {
            (Ok(port), Ok(tag), Ok(chip_x), Ok(chip_y)) => Ok(Some(LiveOutput {
                ip_address: ip,
                port,
                strip_sdp: strip,
                board_address: board,
                tag,
                chip_x,
                chip_y,
            })),
            _ => Err(self.content(format!(
                "live output of {label:?}: port {port} / tag {tag} / chip ({x}, {y}) out of range"
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn spec() -> DbSpec {
        DbSpec {
            runtime_ms: 5000.0,
            machine_time_step_us: 1000.0,
            board_ip: "127.0.0.1".into(),
            populations: vec![
                DbPopulation {
                    label: "IL".into(),
                    atoms: 13,
                    base_key: 0x70000,
                    x: 0,
                    y: 0,
                    p: 1,
                    live_output: true,
                },
                DbPopulation {
                    label: "OL".into(),
                    atoms: 12,
                    base_key: 0x80000,
                    x: 0,
                    y: 1,
                    p: 2,
                    live_output: true,
                },
            ],
            lpg: DbLpg {
                label: "LiveSpikeReceiver".into(),
                x: 0,
                y: 0,
                p: 3,
                tag: 1,
                host: "127.0.0.1".into(),
                port: 0,
            },
        }
    }

    #[test]
    fn write_then_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("input_output_database.sqlite3");
        write(&p, &spec()).unwrap();
        let db = Database::open(&p).unwrap();
        assert_eq!(db.config("runtime").unwrap(), Some(5000.0));
        assert_eq!(db.config("nope").unwrap(), None);
        let m = db.atom_to_key("IL").unwrap();
        assert_eq!(m.len(), 13);
        assert_eq!(m[&12], 0x7000C);
        assert_eq!(db.placements("OL").unwrap(), vec![(0, 1, 2)]);
        assert_eq!(db.ip_address(0, 1).unwrap().as_deref(), Some("127.0.0.1"));
        let lo = db.live_output("OL", "LiveSpikeReceiver").unwrap().unwrap();
        assert_eq!(
            (lo.tag, lo.chip_x, lo.chip_y, lo.strip_sdp),
            (1, 0, 0, true)
        );
        assert_eq!(db.live_output("XX", "LiveSpikeReceiver").unwrap(), None);
        // Rewriting replaces.
        write(&p, &spec()).unwrap();
    }

    #[test]
    fn missing_file_is_an_error_naming_it() {
        let e = Database::open(Path::new("/nonexistent/x.sqlite3"))
            .err()
            .unwrap();
        assert!(e.to_string().contains("/nonexistent/x.sqlite3"));
    }
}
