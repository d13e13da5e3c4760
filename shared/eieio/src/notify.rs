//! The database notification handshake (docs/protocols.md#spinnaker-link), both halves.
//!
//! Tool chain → host (UDP, host port 19999 by default): `DATABASE` + UTF-8 path;
//! host → tool chain (to the sender's address): `DATABASE` without payload once
//! it has read the database and is ready; then tool chain → host
//! `START_RESUME_NOTIFICATION` when the run starts and `STOP_PAUSE_NOTIFICATION`
//! when it ends.
use crate::command::Command;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    #[error("notification socket: {0}")]
    Io(#[from] io::Error),
    #[error("timed out after {0:?} waiting for {1}")]
    Timeout(Duration, &'static str),
    #[error("stopped while waiting for {0}")]
    Stopped(&'static str),
}

/// What the host hears from the tool chain.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Notification {
    /// Database ready (None: the tool chain sent no path).
    Database {
        path: Option<PathBuf>,
        from: SocketAddr,
    },
    StartResume,
    PauseStop,
}

/// Host half: listens for notifications.
pub struct Listener {
    sock: UdpSocket,
    /// Datagrams that were not a valid notification (logged, ignored).
    pub bad_datagrams: u64,
}

impl Listener {
    pub fn bind(addr: SocketAddr) -> io::Result<Listener> {
        let sock = UdpSocket::bind(addr)?;
        sock.set_read_timeout(Some(Duration::from_millis(100)))?;
        Ok(Listener {
            sock,
            bad_datagrams: 0,
        })
    }
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// Wait for the next notification; `stop()` is polled every 100 ms.
    pub fn next(
        &mut self,
        timeout: Option<Duration>,
        stop: &dyn Fn() -> bool,
    ) -> Result<Notification, NotifyError> {
        let t0 = Instant::now();
        let mut buf = [0u8; 65536];
        loop {
            if stop() {
                return Err(NotifyError::Stopped("a notification"));
            }
            if let Some(t) = timeout {
                if t0.elapsed() >= t {
                    return Err(NotifyError::Timeout(t, "a notification"));
                }
            }
            let (n, from) = match self.sock.recv_from(&mut buf) {
                Ok(x) => x,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    continue
                }
                Err(e) => return Err(e.into()),
            };
            match Command::parse(&buf[..n]) {
                Ok(Command::Database { path }) => {
                    return Ok(Notification::Database {
                        path: path.map(PathBuf::from),
                        from,
                    });
                }
                Ok(Command::StartResume) => return Ok(Notification::StartResume),
                Ok(Command::PauseStop) => return Ok(Notification::PauseStop),
                Ok(other) => {
                    self.bad_datagrams += 1;
                    tracing::warn!(%from, command = other.name(), "notification port: ignoring unexpected EIEIO command");
                }
                Err(e) => {
                    self.bad_datagrams += 1;
                    tracing::warn!(%from, len = n, "notification port: ignoring malformed datagram: {e}");
                }
            }
        }
    }

    /// Non-blocking: one pending notification, if any (malformed ones are counted and skipped).
    pub fn try_next(&mut self) -> Result<Option<Notification>, NotifyError> {
        self.sock.set_nonblocking(true)?;
        let mut buf = [0u8; 65536];
        let r = loop {
            match self.sock.recv_from(&mut buf) {
                Ok((n, from)) => match Command::parse(&buf[..n]) {
                    Ok(Command::Database { path }) => {
                        break Ok(Some(Notification::Database {
                            path: path.map(PathBuf::from),
                            from,
                        }))
                    }
                    Ok(Command::StartResume) => break Ok(Some(Notification::StartResume)),
                    Ok(Command::PauseStop) => break Ok(Some(Notification::PauseStop)),
                    Ok(other) => {
                        self.bad_datagrams += 1;
                        tracing::warn!(%from, command = other.name(), "notification port: ignoring unexpected EIEIO command");
                    }
                    Err(e) => {
                        self.bad_datagrams += 1;
                        tracing::warn!(%from, len = n, "notification port: ignoring malformed datagram: {e}");
                    }
                },
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break Ok(None),
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                Err(e) => break Err(e.into()),
            }
        };
        self.sock.set_nonblocking(false)?;
        r
    }

    /// Tell the tool chain the database has been read.
    pub fn confirm(&self, to: SocketAddr) -> io::Result<()> {
        self.sock
            .send_to(&Command::Database { path: None }.encode(), to)
            .map(|_| ())
    }
}

/// Tool-chain half: notifies one host.
pub struct Notifier {
    sock: UdpSocket,
    host: SocketAddr,
}

impl Notifier {
    /// `bind` is the local address (port 0 for any).
    pub fn new(bind: SocketAddr, host: SocketAddr) -> io::Result<Notifier> {
        let sock = UdpSocket::bind(bind)?;
        sock.set_read_timeout(Some(Duration::from_millis(100)))?;
        Ok(Notifier { sock, host })
    }

    pub fn host(&self) -> SocketAddr {
        self.host
    }

    /// Send the database location and wait for the host's confirmation.
    /// The notification is re-sent every `resend` while no answer comes (a host
    /// may start listening after the board side), up to `timeout`.
    pub fn database(
        &self,
        path: &Path,
        resend: Duration,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<(), NotifyError> {
        let p = path.to_string_lossy();
        let msg = Command::Database { path: Some(&p) }.encode();
        let t0 = Instant::now();
        let mut buf = [0u8; 1024];
        let mut last_send: Option<Instant> = None;
        loop {
            if stop() {
                return Err(NotifyError::Stopped("the database confirmation"));
            }
            if t0.elapsed() >= timeout {
                return Err(NotifyError::Timeout(
                    timeout,
                    "the host's database confirmation",
                ));
            }
            if last_send.is_none_or(|t| t.elapsed() >= resend) {
                // A host not yet listening answers ICMP unreachable: that is not fatal here.
                if let Err(e) = self.sock.send_to(&msg, self.host) {
                    tracing::debug!("database notification to {}: {e}", self.host);
                }
                last_send = Some(Instant::now());
            }
            match self.sock.recv_from(&mut buf) {
                Ok((n, from)) => match Command::parse(&buf[..n]) {
                    Ok(Command::Database { .. }) => return Ok(()),
                    Ok(c) => {
                        tracing::warn!(%from, "expected the database confirmation, got {}", c.name())
                    }
                    Err(e) => tracing::warn!(%from, "expected the database confirmation: {e}"),
                },
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                            | io::ErrorKind::ConnectionRefused
                    ) => {}
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Send the database location once (see [`Notifier::poll_confirmation`]).
    pub fn send_database(&self, path: &Path) -> io::Result<()> {
        let p = path.to_string_lossy();
        match self
            .sock
            .send_to(&Command::Database { path: Some(&p) }.encode(), self.host)
        {
            Ok(_) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(e),
        }
    }

    /// Wait up to `wait` for the host's confirmation.
    pub fn poll_confirmation(&self, wait: Duration) -> io::Result<bool> {
        self.sock
            .set_read_timeout(Some(wait.max(Duration::from_micros(10))))?;
        let mut buf = [0u8; 1024];
        let r = match self.sock.recv_from(&mut buf) {
            Ok((n, from)) => match Command::parse(&buf[..n]) {
                Ok(Command::Database { .. }) => Ok(true),
                Ok(c) => {
                    tracing::warn!(%from, "expected the database confirmation, got {}", c.name());
                    Ok(false)
                }
                Err(e) => {
                    tracing::warn!(%from, "expected the database confirmation: {e}");
                    Ok(false)
                }
            },
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::ConnectionRefused
                ) =>
            {
                Ok(false)
            }
            Err(e) => Err(e),
        };
        self.sock
            .set_read_timeout(Some(Duration::from_millis(100)))?;
        r
    }

    pub fn start_resume(&self) -> io::Result<()> {
        self.sock
            .send_to(&Command::StartResume.encode(), self.host)
            .map(|_| ())
    }
    pub fn pause_stop(&self) -> io::Result<()> {
        self.sock
            .send_to(&Command::PauseStop.encode(), self.host)
            .map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn handshake_on_loopback() {
        let mut l = Listener::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let host = l.local_addr().unwrap();
        let t = std::thread::spawn(move || {
            let n = Notifier::new("127.0.0.1:0".parse().unwrap(), host).unwrap();
            n.database(
                Path::new("/tmp/db.sqlite3"),
                Duration::from_millis(200),
                Duration::from_secs(10),
                &|| false,
            )
            .unwrap();
            n.start_resume().unwrap();
            n.pause_stop().unwrap();
        });
        let never = || false;
        let Notification::Database { path, from } =
            l.next(Some(Duration::from_secs(10)), &never).unwrap()
        else {
            panic!()
        };
        assert_eq!(path.as_deref(), Some(Path::new("/tmp/db.sqlite3")));
        l.confirm(from).unwrap();
        assert_eq!(
            l.next(Some(Duration::from_secs(10)), &never).unwrap(),
            Notification::StartResume
        );
        assert_eq!(
            l.next(Some(Duration::from_secs(10)), &never).unwrap(),
            Notification::PauseStop
        );
        t.join().unwrap();
    }
}
