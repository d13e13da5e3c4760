//! Exit codes shared by `hipponav` and every service, so the launcher can tell
//! an outcome from a failure and a permanent failure from a transient one.
//! Documented for users in README.md and `hipponav --help`.

/// The goal was reached / the command did what was asked.
pub const OK: i32 = 0;
/// A failure that may go away on a retry (a crash, a timeout, a lost peer).
pub const FAILED: i32 = 1;
/// The run finished and the goal is unachievable: a result, not a failure.
pub const UNACHIEVABLE: i32 = 2;
/// Stopped early on request (`--stop-after-iterations`, a signal) with its state
/// committed: rerunning the same command resumes.
pub const STOPPED: i32 = 3;
/// Bad command line (BSD `EX_USAGE`).
pub const USAGE: i32 = 64;
/// Bad input or configuration, or a device that does not answer: restarting the
/// same command will fail the same way, so the launcher does not (BSD `EX_CONFIG`).
pub const PERMANENT: i32 = 78;
/// The result was found wrong or the state lost for good (a self-check
/// disagreement, a checkpoint that cannot be restored): the launcher does not
/// restart it, since a restart would repeat the same outcome.
pub const FATAL: i32 = 4;
/// Stopped by Ctrl-C / SIGTERM (128 + SIGINT).
pub const INTERRUPTED: i32 = 130;

/// An error that restarting will not cure (missing or malformed file, a robot
/// that does not answer). Displays exactly as the error it wraps.
#[derive(Debug)]
pub struct Permanent(pub anyhow::Error);

impl std::fmt::Display for Permanent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl std::error::Error for Permanent {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

/// A wrong result or lost state (see [`FATAL`]). Displays as the error it wraps.
#[derive(Debug)]
pub struct Fatal(pub anyhow::Error);

impl std::fmt::Display for Fatal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl std::error::Error for Fatal {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

/// Mark an error as fatal (see [`FATAL`]).
pub fn fatal(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(Fatal(e.into()))
}

/// Is this error marked fatal ([`fatal`])?
pub fn is_fatal(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.is::<Fatal>())
}

/// Mark an error as permanent (see [`PERMANENT`]).
pub fn permanent(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(Permanent(e.into()))
}

/// Is this error permanent: marked so, or a file that is missing or unreadable?
pub fn is_permanent(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.is::<Permanent>()
            || c.downcast_ref::<std::io::Error>().is_some_and(|io| {
                matches!(
                    io.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::PermissionDenied
                )
            })
    })
}

/// The exit code for an error: [`FATAL`], [`PERMANENT`] or [`FAILED`].
pub fn code_of(e: &anyhow::Error) -> i32 {
    if is_fatal(e) {
        FATAL
    } else if is_permanent(e) {
        PERMANENT
    } else {
        FAILED
    }
}

/// Parse the command line like `clap::Parser::parse`, but a usage error exits
/// with [`USAGE`] (64) instead of clap's 2, which means "unachievable" here.
pub fn parse_args<T: clap::Parser>() -> T {
    match T::try_parse() {
        Ok(t) => t,
        Err(e) => {
            let _ = e.print();
            let code = if e.use_stderr() { USAGE } else { OK };
            std::process::exit(code)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permanent_is_seen_through_context_and_displays_unchanged() {
        let e = permanent(anyhow::anyhow!("world x.toml: no S"));
        let e = e.context("loading the task");
        assert!(is_permanent(&e));
        assert_eq!(format!("{e:#}"), "loading the task: world x.toml: no S");
        let io = anyhow::Error::new(std::io::Error::from(std::io::ErrorKind::NotFound));
        assert_eq!(code_of(&io), PERMANENT);
        assert_eq!(code_of(&anyhow::anyhow!("timeout")), FAILED);
        let f = fatal(anyhow::anyhow!("sweep disagrees")).context("map-store");
        assert_eq!(code_of(&f), FATAL);
        assert_eq!(format!("{f:#}"), "map-store: sweep disagrees");
    }
}
