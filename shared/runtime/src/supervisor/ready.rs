//! Readiness: a line on stdout/stderr, a Status from the pid, a delay, or at
//! once; the readiness timeout; dependencies satisfied.
use super::*;

impl Sup<'_> {
    pub(super) fn event(&mut self, ev: Event) {
        match ev {
            Event::Line {
                idx,
                gen,
                stream,
                text,
                logged,
            } => {
                let p = &mut self.procs[idx];
                if !logged {
                    if let Some((_, f)) = p.log.as_mut() {
                        let _ = writeln!(f, "{text}");
                    }
                }
                if stream == Stream::Stderr && is_error_line(&text) {
                    p.last_error = Some(text.clone());
                }
                self.sink.child_line(&p.spec.name, stream, &text);
                let p = &self.procs[idx];
                if gen == p.gen && p.state == State::Starting {
                    if let Readiness::Line {
                        pattern,
                        stream: want,
                        ..
                    } = &p.spec.ready
                    {
                        if want.is_none_or(|w| w == stream) && text.contains(pattern.as_str()) {
                            self.mark_ready(idx);
                        }
                    }
                }
            }
            Event::Eof { idx, gen } => {
                let p = &mut self.procs[idx];
                if gen == p.gen {
                    p.open_pipes = p.open_pipes.saturating_sub(1);
                }
            }
            // The main loop polls exits right after its events.
            Event::Child => {}
        }
    }

    pub(super) fn poll_status(&mut self) {
        let Some(probe) = self.status.as_mut() else {
            return;
        };
        for note in probe() {
            let Some(i) = self
                .procs
                .iter()
                .position(|p| p.child.is_some() && p.pid == note.pid)
            else {
                continue;
            };
            self.procs[i].last_beat = Some(Instant::now());
            // Heartbeats prove liveness only: not shown, not readiness.
            if note.detail == HEARTBEAT {
                continue;
            }
            if self.shown_status.get(&note.pid) != Some(&note.state) {
                self.shown_status.insert(note.pid, note.state.clone());
                let name = self.procs[i].spec.name.clone();
                self.status(format!("{name} status {}: {}", note.state, note.detail));
            }
            let p = &self.procs[i];
            if p.state == State::Starting
                && matches!(p.spec.ready, Readiness::Status { .. })
                && (note.state == "ready" || note.state == "running")
            {
                self.mark_ready(i);
            }
        }
    }

    pub(super) fn mark_ready(&mut self, i: usize) {
        let t = self.secs();
        let p = &mut self.procs[i];
        p.state = State::Ready;
        p.ever_ready = true;
        let since = p.started.elapsed().as_secs_f64();
        if p.ready_s.is_none() {
            p.ready_s = Some(t);
        }
        let name = p.spec.name.clone();
        let background = p.spec.background.then_some(p.pid);
        if !self.sink.wants_every_line() {
            p.quiet.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        self.dirty = true;
        self.status(format!("{name} ready ({since:.2} s after start)"));
        if let Some(pid) = background {
            match spawn::set_policy(pid, libc::SCHED_IDLE) {
                Ok(n) => tracing::debug!(process = %name, pid, threads = n, "SCHED_IDLE"),
                Err(e) => self.status(format!(
                    "{name}: not put in the background (SCHED_IDLE): {e}"
                )),
            }
        }
    }

    pub(super) fn deps_ready(&self, i: usize) -> bool {
        self.procs[i].spec.after.iter().all(|dep| {
            self.procs
                .iter()
                .find(|p| &p.spec.name == dep)
                .is_some_and(|p| {
                    p.state == State::Ready
                        || (p.state == State::Exited && p.ever_ready)
                        // An optional process that failed for good (a viewer whose
                        // port is busy) must not hold up what starts after it.
                        || (p.state == State::Failed && p.spec.optional)
                })
        })
    }

    pub(super) fn check_ready_timers(&mut self, i: usize, now: Instant) {
        let p = &self.procs[i];
        if p.state != State::Starting || p.exit.is_some() || p.stop_requested {
            return;
        }
        let elapsed = now.duration_since(p.started);
        match p.spec.ready.clone() {
            Readiness::Delay(d) if elapsed >= d => self.mark_ready(i),
            Readiness::Line {
                pattern, timeout, ..
            } if elapsed >= timeout => {
                self.ready_timed_out(i, timeout, &format!("no line containing {pattern:?}"))
            }
            Readiness::Status { timeout } if elapsed >= timeout => {
                self.ready_timed_out(i, timeout, "no Status ready from its pid")
            }
            _ => {}
        }
    }

    pub(super) fn ready_timed_out(&mut self, i: usize, timeout: Duration, what: &str) {
        let name = self.procs[i].spec.name.clone();
        self.status(format!(
            "{name} not ready after {:.1} s ({what}): killing it",
            timeout.as_secs_f64()
        ));
        let p = &mut self.procs[i];
        p.stop_requested = true;
        p.kill_sent = true;
        signal_group(p.pid, libc::SIGKILL);
    }
}
