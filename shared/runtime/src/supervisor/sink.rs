//! Where prefixed child output and the supervisor's own lines go.
use super::*;

/// Where prefixed child output and supervisor status lines go.
pub trait Sink: Send {
    fn line(&mut self, stream: Stream, text: &str);
    /// A line a child printed (default: `[name] text` on the same stream).
    fn child_line(&mut self, process: &str, stream: Stream, text: &str) {
        self.line(stream, &format!("[{process}] {text}"));
    }
    /// A line of the supervisor's own (default: `[launch] text` on stdout).
    fn status_line(&mut self, text: &str) {
        self.line(Stream::Stdout, &format!("[launch] {text}"));
    }
    /// Does [`Sink::child_line`] show every line? If not, it gets only the
    /// [notable](is_notable_line) ones of a ready process, the rest going
    /// straight to its log file.
    fn wants_every_line(&self) -> bool {
        true
    }
}

/// A warning or an error: what a sink that does not show every line shows.
pub fn is_notable_line(stream: Stream, text: &str) -> bool {
    stream == Stream::Stderr
        && (is_error_line(text) || matches!(log_level(text), Some("WARN") | Some("ERROR")))
}

/// Child stdout → our stdout, child stderr → our stderr, status → stdout.
pub struct StdSink;

impl Sink for StdSink {
    fn line(&mut self, stream: Stream, text: &str) {
        // A closed stdout (e.g. `| head`) must not kill the supervisor: the
        // children still need an orderly shutdown.
        let _ = match stream {
            Stream::Stdout => writeln!(std::io::stdout().lock(), "{text}"),
            Stream::Stderr => writeln!(std::io::stderr().lock(), "{text}"),
        };
    }
}

/// Collects lines in memory (tests).
#[derive(Clone, Default)]
pub struct MemSink(pub Arc<std::sync::Mutex<Vec<(Stream, String)>>>);

impl Sink for MemSink {
    fn line(&mut self, stream: Stream, text: &str) {
        if let Ok(mut v) = self.0.lock() {
            v.push((stream, text.to_string()));
        }
    }
}

impl MemSink {
    pub fn lines(&self) -> Vec<String> {
        self.0
            .lock()
            .map(|v| v.iter().map(|(_, l)| l.clone()).collect())
            .unwrap_or_default()
    }
}

/// A line that reports an error: `SERVICE: error: ...` (see [`crate::fail`]) or
/// a tracing ERROR line.
pub fn is_error_line(text: &str) -> bool {
    text.contains(": error: ") || text.starts_with("error: ") || log_level(text) == Some("ERROR")
}

/// The level of a tracing fmt line (`2026-01-01T00:00:00.000Z  WARN message`).
pub fn log_level(text: &str) -> Option<&'static str> {
    let mut words = text.split_whitespace();
    let first = words.next()?;
    let level = if first.len() > 10 && first.as_bytes()[4] == b'-' {
        words.next()?
    } else {
        first
    };
    ["ERROR", "WARN", "INFO", "DEBUG", "TRACE"]
        .into_iter()
        .find(|l| *l == level)
}
