//! Shutdown: SIGTERM dependents first, SIGKILL after the grace period.
use super::*;

impl Sup<'_> {
    pub(super) fn begin_shutdown(&mut self, outcome: Outcome) {
        if self.outcome.is_some() {
            return;
        }
        self.outcome = Some(outcome);
        self.dirty = true;
        for p in &mut self.procs {
            if matches!(p.state, State::Waiting | State::Backoff(_)) {
                p.state = State::NotStarted;
            }
            // EOF at the gate: a gated process stops without starting its work.
            p.gate = None;
        }
        let running: Vec<String> = self
            .procs
            .iter()
            .filter(|p| p.child.is_some())
            .map(|p| p.spec.name.clone())
            .collect();
        if !running.is_empty() {
            let grace = self.plan.grace.as_secs_f64();
            self.status(format!(
                "stopping {} (SIGTERM, SIGKILL after {grace:.1} s)",
                running.join(", ")
            ));
        }
    }

    pub(super) fn drive_shutdown(&mut self, now: Instant) {
        let grace = self.plan.grace;
        for i in 0..self.procs.len() {
            let p = &self.procs[i];
            if p.child.is_none() || p.exit.is_some() {
                continue;
            }
            if p.term_sent.is_none() {
                // Stop dependents before what they depend on (the planner before
                // the map-store it writes to).
                let name = &p.spec.name;
                let has_live_dependent = self
                    .procs
                    .iter()
                    .any(|q| q.child.is_some() && q.spec.after.iter().any(|a| a == name));
                if !has_live_dependent {
                    let p = &mut self.procs[i];
                    p.stop_requested = true;
                    p.term_sent = Some(now);
                    if p.spec.background {
                        // Its exit (closing the database, dropping ports) must not
                        // wait for a free CPU behind everyone else's.
                        let _ = super::spawn::set_policy(p.pid, libc::SCHED_OTHER);
                    }
                    signal_group(p.pid, libc::SIGTERM);
                }
            } else if let Some(t) = p.term_sent {
                if !p.kill_sent && now.duration_since(t) >= grace {
                    let (name, pid) = (p.spec.name.clone(), p.pid);
                    let p = &mut self.procs[i];
                    p.kill_sent = true;
                    p.killed_after_grace = true;
                    signal_group(pid, libc::SIGKILL);
                    self.status(format!(
                        "{name} (pid {pid}) still running after {:.1} s: SIGKILL",
                        grace.as_secs_f64()
                    ));
                }
            }
        }
    }
}
