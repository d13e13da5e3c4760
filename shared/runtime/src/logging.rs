//! One tracing setup for every binary: `RUST_LOG` filters (default `info`),
//! logs go to stderr so stdout stays free for data (JSON, maps).
pub fn init(service: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
    tracing::debug!(service, "logging initialised");
}
