//! Process-level plumbing shared by every service: logging, shutdown signals,
//! and (in `manifest` / `supervisor`) the launch manifests behind `hipponav launch`.
pub mod claims;
pub mod exit;
pub mod logging;
pub mod manifest;
pub mod shutdown;
pub mod supervisor;

/// How a service's `main` ends on an error, the same for every service: the error
/// with its causes to the log and to stderr as `SERVICE: error: ...`; exit code
/// [`exit::PERMANENT`] (78) when restarting cannot help (see [`exit::is_permanent`]),
/// else [`exit::FAILED`] (1).
pub fn fail(service: &str, e: &anyhow::Error) -> ! {
    tracing::error!("{e:#}");
    eprintln!("{service}: error: {e:#}");
    std::process::exit(exit::code_of(e))
}
