//! Process-level plumbing shared by every service: the service skeleton
//! ([`service`]: common args, Status lifecycle, exit convention), shared CLI
//! value enums ([`cli`]), logging, shutdown signals,
//! and (in `manifest` / `supervisor`) the launch manifests behind `hipponav launch`.
pub mod claims;
pub mod cli;
pub mod exit;
pub mod logging;
pub mod manifest;
pub mod placement;
pub mod service;
pub mod shutdown;
pub mod supervisor;
pub mod topology;

/// How a service's `main` ends on an error, the same for every service (called by
/// [`service::main`]): the error with its causes to the log and to stderr as
/// `SERVICE: error: ...` (`SERVICE: fatal: ...` for [`exit::fatal`]); exit code
/// [`exit::FATAL`] (4) for a wrong result or lost state, [`exit::PERMANENT`] (78)
/// when restarting cannot help (see [`exit::is_permanent`]), else [`exit::FAILED`] (1).
pub fn fail(service: &str, e: &anyhow::Error) -> ! {
    tracing::error!("{e:#}");
    let what = if exit::is_fatal(e) { "fatal" } else { "error" };
    eprintln!("{service}: {what}: {e:#}");
    std::process::exit(exit::code_of(e))
}

/// The exit code of [`exit::fatal`] errors (the name the supervisor used first).
pub const EXIT_FATAL: i32 = exit::FATAL;
