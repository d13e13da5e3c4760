//! Exits: when a process is restarted (policy, backoff, permanent exit codes),
//! when it ends the run.
use super::*;
use std::os::unix::process::ExitStatusExt;

/// Exit codes after which a process is not restarted: the same command would
/// fail the same way (see `crate::exit`).
fn permanent_code(code: Option<i32>) -> bool {
    matches!(
        code,
        Some(crate::exit::PERMANENT) | Some(crate::exit::USAGE) | Some(crate::EXIT_FATAL)
    )
}

/// What the kernel counted for an exited process (wait4's rusage).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Usage {
    pub peak_rss_kb: Option<u64>,
    pub cpu_s: Option<f64>,
}

/// `try_wait` that also collects the child's peak memory and CPU time: wait4
/// reaps it, so std's `Child` must not be waited on afterwards (it is dropped
/// in `finalize_exit`).
fn reap(child: &mut std::process::Child) -> std::io::Result<Option<(ExitStatus, Usage)>> {
    let mut status: libc::c_int = 0;
    // SAFETY: zeroed rusage is a valid out-parameter.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: waits only for our own child's pid, without blocking; both
    // out-pointers are valid for the call.
    let r = unsafe {
        libc::wait4(
            child.id() as libc::pid_t,
            &mut status,
            libc::WNOHANG,
            &mut ru,
        )
    };
    match r {
        0 => Ok(None),
        r if r > 0 => {
            let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
            let usage = Usage {
                // Linux reports ru_maxrss in KiB.
                peak_rss_kb: Some(ru.ru_maxrss.max(0) as u64),
                cpu_s: Some(tv(ru.ru_utime) + tv(ru.ru_stime)),
            };
            Ok(Some((ExitStatus::from_raw(status), usage)))
        }
        _ => {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() == Some(libc::ECHILD) {
                // Already reaped elsewhere: fall back to std's bookkeeping.
                return child.try_wait().map(|o| o.map(|st| (st, Usage::default())));
            }
            Err(e)
        }
    }
}

impl Sup<'_> {
    pub(super) fn poll_exit(&mut self, i: usize, now: Instant) {
        let p = &mut self.procs[i];
        let Some(child) = p.child.as_mut() else {
            return;
        };
        if p.exit.is_none() {
            match reap(child) {
                Ok(Some((st, usage))) => p.exit = Some((st, now, usage)),
                Ok(None) => return,
                Err(e) => {
                    tracing::warn!(process = %p.spec.name, "wait failed: {e}");
                    return;
                }
            }
        }
        let Some((st, at, usage)) = p.exit else {
            return;
        };
        // Let the pipes drain so the last lines come before "exited"; a
        // grandchild holding the pipe open must not hold us up for long.
        if p.open_pipes > 0 && now.duration_since(at) < Duration::from_millis(300) {
            return;
        }
        self.finalize_exit(i, st, usage);
    }

    pub(super) fn finalize_exit(&mut self, i: usize, st: ExitStatus, usage: Usage) {
        let at_s = self.secs();
        let shutting_down = self.outcome.is_some();
        let is_main = self.is_main(i);
        let p = &mut self.procs[i];
        p.child = None;
        p.gate = None;
        p.exit = None;
        let (code, signal) = (st.code(), st.signal());
        let requested = p.stop_requested;
        p.exits.push(ExitRecord {
            pid: p.pid,
            code,
            signal,
            at_s,
            requested,
            peak_rss_kb: usage.peak_rss_kb,
            cpu_s: usage.cpu_s,
        });
        let name = p.spec.name.clone();
        let pid = p.pid;
        let failed = code != Some(0);
        self.dirty = true;
        let note = if requested {
            " (asked to stop)"
        } else if is_main && code == Some(crate::exit::UNACHIEVABLE) {
            " (goal unachievable)"
        } else {
            ""
        };
        self.status(format!(
            "{name} (pid {pid}) {}{note}",
            describe_exit(code, signal)
        ));
        let p = &mut self.procs[i];
        if shutting_down {
            p.state = if failed && !requested {
                State::Failed
            } else {
                State::Exited
            };
            return;
        }
        // A permanent failure (exit 78 / 64, or EXIT_FATAL: state lost or result
        // wrong) would only repeat itself, and a main that reports the goal
        // unachievable (exit 2) has a result.
        let permanent = permanent_code(code);
        let result = is_main && code == Some(crate::exit::UNACHIEVABLE);
        let wants_restart = !permanent
            && !result
            && match p.spec.restart.policy {
                RestartPolicy::Never => false,
                RestartPolicy::OnFailure => failed,
                // A main that finished fine ends the run; it is not restarted.
                RestartPolicy::Always => failed || !is_main,
            };
        if permanent && p.spec.restart.policy != RestartPolicy::Never {
            self.status(format!(
                "{name} failed permanently (exit {}): not restarting it",
                code.unwrap_or(0)
            ));
        }
        let p = &mut self.procs[i];
        if wants_restart && p.restarts < p.spec.restart.max {
            p.restarts += 1;
            let delay = p.spec.restart.delay(p.restarts);
            p.state = State::Backoff(Instant::now() + delay);
            let (n, max) = (p.restarts, p.spec.restart.max);
            self.status(format!(
                "restarting {name} in {} ms (restart {n} of at most {max})",
                delay.as_millis()
            ));
            return;
        }
        if is_main {
            p.state = if failed { State::Failed } else { State::Exited };
            self.begin_shutdown(Outcome::MainExited { code, signal });
        } else if failed && p.spec.optional {
            p.state = State::Failed;
            self.status(format!(
                "{name} failed for good; it is optional, the run goes on"
            ));
        } else if failed {
            p.state = State::Failed;
            let why = if wants_restart {
                format!(
                    "{} (no restarts left after {})",
                    describe_exit(code, signal),
                    p.restarts
                )
            } else if permanent {
                format!(
                    "{} (permanent failure, not restarted)",
                    describe_exit(code, signal)
                )
            } else {
                describe_exit(code, signal)
            };
            self.begin_shutdown(Outcome::ProcessFailed { process: name, why });
        } else {
            p.state = State::Exited;
        }
    }
}
