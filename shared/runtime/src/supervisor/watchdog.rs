//! The hang watchdog: a process silent on the status topic is killed.
use super::*;

impl Sup<'_> {
    /// A process that sent status messages (heartbeats) and then went silent for the
    /// watchdog period is hung (SIGSTOP, a stuck loop): SIGKILL, then the exit is
    /// handled like any crash (restart policy).
    pub(super) fn check_watchdog(&mut self, i: usize, now: Instant) {
        let Some(limit) = self.plan.watchdog else {
            return;
        };
        let p = &self.procs[i];
        if p.child.is_none() || p.exit.is_some() || p.stop_requested || self.outcome.is_some() {
            return;
        }
        let Some(beat) = p.last_beat else { return };
        let silent = now.duration_since(beat);
        if silent < limit {
            return;
        }
        let (name, pid) = (p.spec.name.clone(), p.pid);
        self.status(format!(
            "{name} (pid {pid}) silent for {} ms (watchdog {} ms): hung, killing it",
            silent.as_millis(),
            limit.as_millis()
        ));
        let p = &mut self.procs[i];
        p.last_beat = None;
        p.hangs += 1;
        self.dirty = true;
        signal_group(pid, libc::SIGKILL);
    }
}
