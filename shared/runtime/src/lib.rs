//! Process-level plumbing shared by every service: logging, shutdown signals,
//! and (in `manifest` / `supervisor`) the launch manifests behind `hipponav launch`.
pub mod logging;
pub mod manifest;
pub mod shutdown;
pub mod supervisor;
pub mod topology;

/// How a service's `main` ends on an error, the same for every service: the error
/// with its causes to the log and to stderr as `SERVICE: error: ...`, exit code 1.
pub fn fail(service: &str, e: &anyhow::Error) -> ! {
    tracing::error!("{e:#}");
    eprintln!("{service}: error: {e:#}");
    std::process::exit(1)
}

/// Exit code of a service that found its result wrong or its state lost for good (a
/// self-check disagreement, a checkpoint that cannot be restored): the supervisor does
/// not restart it, since a restart would repeat the same outcome.
pub const EXIT_FATAL: i32 = 4;

/// Like [`fail`], with [`EXIT_FATAL`].
pub fn fail_fatal(service: &str, e: &anyhow::Error) -> ! {
    tracing::error!("{e:#}");
    eprintln!("{service}: fatal: {e:#}");
    std::process::exit(EXIT_FATAL)
}
