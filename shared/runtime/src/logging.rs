//! One tracing setup for every binary: `RUST_LOG` filters (default `info`),
//! logs go to stderr so stdout stays free for data (JSON, maps).
use std::io::IsTerminal;

/// Colour codes only on a terminal and only without `NO_COLOR` (a log file or a
/// pipe gets plain text).
pub fn colour(stream_is_terminal: bool) -> bool {
    stream_is_terminal && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

pub fn init(service: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(colour(std::io::stderr().is_terminal()))
        .with_target(false)
        .try_init();
    tracing::debug!(service, "logging initialised");
}
