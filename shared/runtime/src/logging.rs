//! One tracing setup for every binary: `RUST_LOG` filters (default `info`),
//! logs go to stderr so stdout stays free for data (JSON, maps).
use std::io::IsTerminal;

/// Colour codes only on a terminal and only without `NO_COLOR` (a log file or a
/// pipe gets plain text).
pub fn colour(stream_is_terminal: bool) -> bool {
    stream_is_terminal && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

pub fn init(service: &str) {
    let filter = std::env::var("RUST_LOG").unwrap_or_default();
    init_with(service, &filter);
}

/// Like [`init`] with an explicit filter (`RUST_LOG` syntax; empty or invalid:
/// `info`, with a warning for an invalid one).
pub fn init_with(service: &str, filter: &str) {
    use tracing_subscriber::EnvFilter;
    let (filter, bad) = match EnvFilter::try_new(filter) {
        Ok(f) if !filter.trim().is_empty() => (f, None),
        Ok(_) => (EnvFilter::new("info"), None),
        Err(e) => (EnvFilter::new("info"), Some(e)),
    };
    use tracing_subscriber::prelude::*;
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(colour(std::io::stderr().is_terminal()))
        .with_target(false)
        .with_filter(filter);
    // Counts Zenoh access-control refusals (docs/remote.md); listens to one zenoh
    // module only, whatever the filter.
    let _ = tracing_subscriber::registry()
        .with(fmt)
        .with(bus::zenoh::secure::acl_refusal_layer())
        .try_init();
    if let Some(e) = bad {
        tracing::warn!("log filter: {e}; using `info`");
    }
    tracing::debug!(service, "logging initialised");
}
