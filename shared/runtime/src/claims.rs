//! Things two runs on one host must not share: an output directory, a local
//! port (the Zenoh listen port, a UDP link port), a physical robot or board,
//! an iceoryx2 bus namespace. A run takes an exclusive `flock` on a lock file
//! per thing before anything starts; a second run that wants the same thing is
//! refused with who holds it (pid, output directory) and the flag that avoids
//! the clash. The kernel drops the lock when the holder dies, so a crashed run
//! never leaves a stale lock behind.
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};

/// One exclusive resource of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Claim {
    /// As shown to the user: `tcp/127.0.0.1:7447`, `udp/0.0.0.0:8889`,
    /// `robot/192.168.4.1:8888`, `board/127.0.0.2`, `bus/hn1234/r1`, `out /x/y`.
    pub what: String,
    /// The process that needs it (or `launch`).
    pub by: String,
    /// How to avoid the clash, e.g. `--set zenoh.listen=tcp/127.0.0.1:PORT`.
    pub hint: String,
}

impl Claim {
    /// A local port to bind, if the claim is one: (`tcp` | `udp`, address).
    pub fn local_port(&self) -> Option<(&str, &str)> {
        let (proto, addr) = self.what.split_once('/')?;
        let proto = match proto {
            "tcp" | "tls" | "ws" => "tcp",
            "udp" | "quic" => "udp",
            _ => return None,
        };
        Some((proto, addr))
    }

    /// The lock file's name: one per port regardless of the host part (0.0.0.0:8889
    /// and 127.0.0.1:8889 clash), one per device address otherwise.
    fn lock_name(&self) -> String {
        let key = match self.local_port() {
            Some((proto, addr)) => {
                let port = addr.rsplit_once(':').map(|(_, p)| p).unwrap_or(addr);
                format!("{proto}-port-{port}")
            }
            None => self.what.clone(),
        };
        let clean: String = key
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        format!("{clean}.lock")
    }
}

/// Who holds a lock (from its file): pid and free text (output directory).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holder {
    pub pid: Option<u32>,
    pub note: String,
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.pid {
            Some(p) => write!(f, "pid {p}")?,
            None => write!(f, "another process")?,
        }
        if !self.note.is_empty() {
            write!(f, " ({})", self.note)?;
        }
        Ok(())
    }
}

/// Locks held for the life of the value.
#[derive(Default)]
pub struct Held {
    files: Vec<(File, PathBuf)>,
}

impl Held {
    pub fn paths(&self) -> Vec<PathBuf> {
        self.files.iter().map(|(_, p)| p.clone()).collect()
    }
}

/// Where the per-host lock files live: `$XDG_RUNTIME_DIR/hipponav`, else
/// `/tmp/hipponav-<uid>`.
pub fn lock_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("XDG_RUNTIME_DIR") {
        let d = PathBuf::from(d);
        if d.is_dir() {
            return d.join("hipponav");
        }
    }
    let uid = unsafe { libc::getuid() };
    std::env::temp_dir().join(format!("hipponav-{uid}"))
}

/// Take `path` exclusively (non-blocking) and write `note` into it; a held lock
/// returns who holds it.
pub fn lock_file(path: &Path, note: &str) -> Result<File, LockError> {
    let mut f = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| LockError::Io(format!("opening lock file {}: {e}", path.display())))?;
    let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r != 0 {
        let err = std::io::Error::last_os_error();
        if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
            let mut text = String::new();
            let _ = f.read_to_string(&mut text);
            return Err(LockError::Held(parse_holder(&text)));
        }
        return Err(LockError::Io(format!("locking {}: {err}", path.display())));
    }
    let _ = f.set_len(0);
    let _ = f.rewind();
    let _ = write!(f, "pid={}\n{note}\n", std::process::id());
    let _ = f.flush();
    Ok(f)
}

#[derive(Debug)]
pub enum LockError {
    Held(Holder),
    Io(String),
}

fn parse_holder(text: &str) -> Holder {
    let mut pid = None;
    let mut note = Vec::new();
    for l in text.lines() {
        if let Some(p) = l.strip_prefix("pid=") {
            pid = p.trim().parse().ok();
        } else if !l.trim().is_empty() {
            note.push(l.trim().to_string());
        }
    }
    Holder {
        pid,
        note: note.join(", "),
    }
}

/// The lock file of an output directory (inside it, hidden).
pub const OUT_LOCK: &str = ".hipponav.lock";

/// Take the output directory `out` (which must exist) for this run.
pub fn lock_out(out: &Path, held: &mut Held, note: &str) -> anyhow::Result<()> {
    let path = out.join(OUT_LOCK);
    match lock_file(&path, note) {
        Ok(f) => {
            held.files.push((f, path));
            Ok(())
        }
        Err(LockError::Held(h)) => anyhow::bail!(
            "output directory {} is in use by another run: {h}; wait for it to finish or choose another --out",
            out.display()
        ),
        Err(LockError::Io(m)) => anyhow::bail!("{m}"),
    }
}

/// Take every claim (all or nothing) and check that local ports are free right
/// now. `note` goes into the lock files (who we are, for the refusal message).
pub fn take(claims: &[Claim], held: &mut Held, note: &str) -> anyhow::Result<()> {
    let dir = lock_dir();
    std::fs::create_dir_all(&dir)
        .map_err(|e| anyhow::anyhow!("creating lock directory {}: {e}", dir.display()))?;
    for c in claims {
        let path = dir.join(c.lock_name());
        match lock_file(&path, note) {
            Ok(f) => held.files.push((f, path)),
            Err(LockError::Held(h)) => anyhow::bail!(
                "{} (needed by {}) is taken by another run: {h}; to run both, use {}",
                c.what,
                c.by,
                c.hint
            ),
            Err(LockError::Io(m)) => anyhow::bail!("{m}"),
        }
        if let Some((proto, addr)) = c.local_port() {
            port_free(proto, addr).map_err(|why| {
                anyhow::anyhow!("{} (needed by {}) {why}; use {}", c.what, c.by, c.hint)
            })?;
        }
    }
    Ok(())
}

/// Can we bind `addr` right now? Port 0 (any) always can. The error names the
/// process holding the port when /proc tells.
pub fn port_free(proto: &str, addr: &str) -> Result<(), String> {
    use std::net::ToSocketAddrs;
    let sa = match addr.to_socket_addrs().map(|mut a| a.next()) {
        Ok(Some(sa)) => sa,
        Ok(None) | Err(_) => return Err(format!("is not a HOST:PORT address ({addr:?})")),
    };
    if sa.port() == 0 {
        return Ok(());
    }
    let res = if proto == "tcp" {
        std::net::TcpListener::bind(sa).map(drop)
    } else {
        std::net::UdpSocket::bind(sa).map(drop)
    };
    match res {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => {
            let who = port_holder(proto, sa.port())
                .map(|(pid, name)| format!(" by {name} (pid {pid})"))
                .unwrap_or_default();
            Err(format!("is in use{who}"))
        }
        Err(e) => Err(format!("cannot be bound: {e}")),
    }
}

/// The process (pid, command name) with a socket bound to local `port`, from
/// /proc/net and /proc/*/fd (our own user's processes only).
pub fn port_holder(proto: &str, port: u16) -> Option<(u32, String)> {
    let mut inodes = Vec::new();
    for table in [proto.to_string(), format!("{proto}6")] {
        let Ok(text) = std::fs::read_to_string(format!("/proc/net/{table}")) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() < 10 {
                continue;
            }
            let local_port = f[1]
                .rsplit_once(':')
                .and_then(|(_, p)| u16::from_str_radix(p, 16).ok());
            // tcp: only listeners (state 0A); udp: any bound socket.
            if local_port == Some(port) && (proto != "tcp" || f[3] == "0A") {
                inodes.push(format!("socket:[{}]", f[9]));
            }
        }
    }
    if inodes.is_empty() {
        return None;
    }
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<u32>().ok())
        else {
            continue;
        };
        let Ok(fds) = std::fs::read_dir(entry.path().join("fd")) else {
            continue;
        };
        for fd in fds.flatten() {
            if let Ok(target) = std::fs::read_link(fd.path()) {
                if inodes.iter().any(|i| Path::new(i) == target) {
                    let name = std::fs::read_to_string(entry.path().join("comm"))
                        .map(|s| s.trim().to_string())
                        .unwrap_or_else(|_| "?".into());
                    return Some((pid, name));
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_lock_names_the_holder_and_is_free_after_drop() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.lock");
        let f = lock_file(&p, "out /a").unwrap();
        // flock is per open file description: a second open in this process conflicts too.
        match lock_file(&p, "out /b") {
            Err(LockError::Held(h)) => {
                assert_eq!(h.pid, Some(std::process::id()));
                assert_eq!(h.note, "out /a");
            }
            other => panic!("expected held, got {other:?}"),
        }
        drop(f);
        assert!(lock_file(&p, "out /b").is_ok());
    }

    #[test]
    fn busy_port_is_reported_with_its_pid() {
        // Tests run in parallel: another one may take the ephemeral port between
        // the drop and the second look, so a free port must show in one of a few
        // tries (a check that never saw a dropped port free fails every one).
        let mut freed = Vec::new();
        for _ in 0..5 {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            let port = l.local_addr().unwrap().port();
            let e = port_free("tcp", &format!("127.0.0.1:{port}")).unwrap_err();
            assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
            drop(l);
            match port_free("tcp", &format!("127.0.0.1:{port}")) {
                Ok(()) => {
                    freed.clear();
                    break;
                }
                Err(e) => freed.push(e),
            }
        }
        assert!(
            freed.is_empty(),
            "a dropped listener's port never showed free: {freed:?}"
        );
        assert!(port_free("udp", "nonsense").is_err());
    }

    #[test]
    fn ports_lock_by_number_not_host() {
        let a = Claim {
            what: "udp/0.0.0.0:8889".into(),
            by: "x".into(),
            hint: String::new(),
        };
        let b = Claim {
            what: "udp/127.0.0.1:8889".into(),
            ..a.clone()
        };
        assert_eq!(a.lock_name(), b.lock_name());
        let r = Claim {
            what: "robot/192.168.4.1:8888".into(),
            ..a
        };
        assert_eq!(r.local_port(), None);
        assert_eq!(r.lock_name(), "robot_192_168_4_1_8888.lock");
    }
}
