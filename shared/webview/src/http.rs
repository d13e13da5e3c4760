//! A small read-only HTTP/1.1 server on `std::net` (GET only, one thread per
//! connection, at most [`MAX_CONNECTIONS`]): the embedded page, `/events`
//! (server-sent events), `/state` (the snapshot), `/stats`, and `/out/NAME` (an
//! output file the map-store reported, when the viewer runs on the same host).
//!
//! Hand-written instead of a crate: the server needs five GET routes and one
//! streaming response, about 200 lines; no async runtime or HTTP stack is pulled
//! into the build for that.
use crate::hub::{Hub, Next};
use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

pub const INDEX_HTML: &str = include_str!("assets/index.html");
pub const APP_JS: &str = include_str!("assets/app.js");
pub const STYLE_CSS: &str = include_str!("assets/style.css");

/// Connections served at once; more are answered 503.
pub const MAX_CONNECTIONS: usize = 64;
/// A page that does not take a write within this long is dropped (it reconnects
/// and gets a snapshot).
const WRITE_TIMEOUT: Duration = Duration::from_secs(5);
/// SSE comment sent when nothing happened for this long (keeps proxies and the
/// browser's connection alive; lets a dead connection be noticed).
const KEEPALIVE: Duration = Duration::from_secs(10);

/// A bound listener, not yet serving.
pub struct Server {
    listener: TcpListener,
    addr: SocketAddr,
}

impl Server {
    /// Binds `addr` (`HOST:PORT`). The error says what to do about a busy port.
    pub fn bind(addr: &str) -> anyhow::Result<Server> {
        let listener = TcpListener::bind(addr).map_err(|e| {
            if e.kind() == std::io::ErrorKind::AddrInUse {
                anyhow::anyhow!(
                    "cannot serve the page on {addr}: the port is in use by another program; \
                     choose another with --listen HOST:PORT (in a launch: --set viewer_listen=127.0.0.1:PORT)"
                )
            } else {
                anyhow::anyhow!("cannot serve the page on {addr}: {e}")
            }
        })?;
        let addr = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        Ok(Server { listener, addr })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's URL.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// Serves until `hub.stop()`.
    pub fn spawn(self, hub: Hub) -> std::io::Result<std::thread::JoinHandle<()>> {
        std::thread::Builder::new()
            .name("webview-http".into())
            .spawn(move || self.accept_loop(hub))
    }

    fn accept_loop(self, hub: Hub) {
        let live = Arc::new(AtomicUsize::new(0));
        while !hub.stopped() {
            match self.listener.accept() {
                Ok((s, _)) => {
                    let _ = s.set_nonblocking(false);
                    if live.load(Ordering::Relaxed) >= MAX_CONNECTIONS {
                        let mut s = s;
                        let _ = respond(
                            &mut s,
                            "503 Service Unavailable",
                            "text/plain",
                            b"too many pages open\n",
                        );
                        continue;
                    }
                    live.fetch_add(1, Ordering::Relaxed);
                    let (h, l) = (hub.clone(), live.clone());
                    let r = std::thread::Builder::new()
                        .name("webview-conn".into())
                        .spawn(move || {
                            if let Err(e) = handle(s, &h) {
                                tracing::debug!("page connection: {e}");
                            }
                            l.fetch_sub(1, Ordering::Relaxed);
                        });
                    if let Err(e) = r {
                        live.fetch_sub(1, Ordering::Relaxed);
                        tracing::warn!("cannot start a connection thread: {e}");
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => {
                    tracing::warn!("accept: {e}");
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        }
    }
}

fn respond(s: &mut TcpStream, status: &str, ctype: &str, body: &[u8]) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes())?;
    s.write_all(body)?;
    s.flush()
}

/// Reads the request line and headers (at most 8 KiB); returns method and path.
fn read_request(s: &TcpStream) -> std::io::Result<Option<(String, String)>> {
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    let mut r = BufReader::new(s.try_clone()?);
    let mut first = String::new();
    let mut total = 0usize;
    if r.read_line(&mut first)? == 0 {
        return Ok(None);
    }
    loop {
        let mut line = String::new();
        let n = r.read_line(&mut line)?;
        total += n;
        if n == 0 || line == "\r\n" || line == "\n" || total > 8192 {
            break;
        }
    }
    let mut parts = first.split_whitespace();
    let (Some(m), Some(p)) = (parts.next(), parts.next()) else {
        return Ok(None);
    };
    Ok(Some((m.to_string(), p.to_string())))
}

fn handle(mut s: TcpStream, hub: &Hub) -> std::io::Result<()> {
    s.set_write_timeout(Some(WRITE_TIMEOUT))?;
    let Some((method, target)) = read_request(&s)? else {
        return respond(&mut s, "400 Bad Request", "text/plain", b"bad request\n");
    };
    let path = target.split('?').next().unwrap_or("/");
    // The run is read-only; only a recording's player takes orders (POST).
    if method == "POST" && path.starts_with("/playback/") {
        return playback_order(&mut s, hub, &target);
    }
    if method != "GET" && method != "HEAD" {
        return respond(
            &mut s,
            "405 Method Not Allowed",
            "text/plain",
            b"read-only: GET only (POST only to /playback/ of a recording)\n",
        );
    }
    match path {
        "/" | "/index.html" => respond(
            &mut s,
            "200 OK",
            "text/html; charset=utf-8",
            INDEX_HTML.as_bytes(),
        ),
        "/app.js" => respond(
            &mut s,
            "200 OK",
            "text/javascript; charset=utf-8",
            APP_JS.as_bytes(),
        ),
        "/style.css" => respond(
            &mut s,
            "200 OK",
            "text/css; charset=utf-8",
            STYLE_CSS.as_bytes(),
        ),
        "/favicon.ico" => respond(&mut s, "204 No Content", "text/plain", b""),
        "/state" => respond(
            &mut s,
            "200 OK",
            "application/json",
            hub.snapshot().to_string().as_bytes(),
        ),
        "/stats" => {
            let st = &hub.stats;
            let v = serde_json::json!({
                "inputs": st.inputs.load(Ordering::Relaxed),
                "events": st.events.load(Ordering::Relaxed),
                "bytes_sent": st.bytes_sent.load(Ordering::Relaxed),
                "pages_total": st.pages.load(Ordering::Relaxed),
                "pages_open": hub.pages(),
                "snapshots": st.snapshots.load(Ordering::Relaxed),
                "resyncs": st.resyncs.load(Ordering::Relaxed),
            });
            respond(
                &mut s,
                "200 OK",
                "application/json",
                v.to_string().as_bytes(),
            )
        }
        "/events" => events(s, hub),
        "/playback" => match hub.playback() {
            Some(c) => respond(
                &mut s,
                "200 OK",
                "application/json",
                c.status().to_string().as_bytes(),
            ),
            // A live view: nothing to play (not a 404, which a browser logs as an error).
            None => respond(&mut s, "204 No Content", "text/plain", b""),
        },
        p if p.starts_with("/out/") => output_file(&mut s, hub, &p["/out/".len()..]),
        _ => respond(&mut s, "404 Not Found", "text/plain", b"not found\n"),
    }
}

/// `POST /playback/pause`, `/playback/play`, `/playback/seek?t=MS` (ms after the
/// recording's first message).
fn playback_order(s: &mut TcpStream, hub: &Hub, target: &str) -> std::io::Result<()> {
    let Some(c) = hub.playback() else {
        return respond(
            s,
            "404 Not Found",
            "text/plain",
            b"a live view: no playback\n",
        );
    };
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    match path {
        "/playback/pause" => c.set_paused(true),
        "/playback/play" => c.set_paused(false),
        "/playback/seek" => {
            let t = query
                .split('&')
                .find_map(|kv| kv.strip_prefix("t="))
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|t| t.is_finite());
            let Some(t) = t else {
                return respond(
                    s,
                    "400 Bad Request",
                    "text/plain",
                    b"seek: expected ?t=MS, milliseconds after the recording's start\n",
                );
            };
            c.seek(t);
        }
        _ => {
            return respond(
                s,
                "404 Not Found",
                "text/plain",
                b"expected /playback/pause, /playback/play or /playback/seek?t=MS\n",
            )
        }
    }
    respond(
        s,
        "200 OK",
        "application/json",
        c.status().to_string().as_bytes(),
    )
}

/// An output file by name, only one the map-store's `done` listed, read from its
/// directory (the viewer on the run's host; a remote viewer has no such files).
fn output_file(s: &mut TcpStream, hub: &Hub, name: &str) -> std::io::Result<()> {
    let file = hub.with_view(|v| {
        v.outputs.as_ref().and_then(|(dir, files)| {
            files
                .iter()
                .find(|f| f.as_str() == name && !name.contains('/') && !name.contains(".."))
                .map(|f| std::path::Path::new(dir).join(f))
        })
    });
    let Some(path) = file else {
        return respond(
            s,
            "404 Not Found",
            "text/plain",
            b"not an output file of this run\n",
        );
    };
    match std::fs::read(&path) {
        Ok(b) => {
            let ctype = if name.ends_with(".png") {
                "image/png"
            } else if name.ends_with(".json") {
                "application/json"
            } else {
                "text/plain; charset=utf-8"
            };
            respond(s, "200 OK", ctype, &b)
        }
        Err(e) => respond(
            s,
            "404 Not Found",
            "text/plain",
            format!(
                "{}: {e} (is the viewer on the run's host?)\n",
                path.display()
            )
            .as_bytes(),
        ),
    }
}

fn events(mut s: TcpStream, hub: &Hub) -> std::io::Result<()> {
    s.write_all(
        b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n\
          Connection: keep-alive\r\nX-Accel-Buffering: no\r\n\r\nretry: 1000\n\n",
    )?;
    let _ = s.set_nodelay(true);
    let (snap, client) = hub.subscribe();
    let r = (|| -> std::io::Result<()> {
        send(&mut s, hub, snap.as_bytes())?;
        loop {
            match client.next(KEEPALIVE) {
                Next::Event(e) => send(&mut s, hub, e.as_bytes())?,
                Next::Resync => {
                    let snap = hub.resnapshot();
                    send(&mut s, hub, snap.as_bytes())?
                }
                Next::Idle => send(&mut s, hub, b": keep-alive\n\n")?,
                Next::Closed => return Ok(()),
            }
        }
    })();
    hub.unsubscribe(&client);
    r
}

fn send(s: &mut TcpStream, hub: &Hub, b: &[u8]) -> std::io::Result<()> {
    s.write_all(b)?;
    hub.stats
        .bytes_sent
        .fetch_add(b.len() as u64, Ordering::Relaxed);
    Ok(())
}
