//! Playing a recording onto the page with a time slider (`hipponav view --file`):
//! the messages go to the hub at the pace of their log times, and the page can
//! pause, resume and seek. A seek rebuilds the view from the recording's start
//! up to the chosen time (the view is a fold over the messages, so there is no
//! other way back), then goes on paced from there.
use crate::hub::Hub;
use crate::model::View;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// What the page asks of the player, and where it is.
#[derive(Debug, Default)]
struct State {
    /// Where playback is, ns after the first message.
    at_ns: u64,
    paused: bool,
    /// A seek asked for and not done yet (ns after the first message).
    seek: Option<u64>,
    ended: bool,
}

/// Shared by the player and the HTTP server (`/playback`).
#[derive(Debug)]
pub struct Control {
    duration_ns: u64,
    speed: f64,
    state: Mutex<State>,
    changed: Condvar,
}

impl Control {
    pub fn new(duration_ns: u64, speed: f64) -> Control {
        Control {
            duration_ns,
            speed,
            state: Mutex::default(),
            changed: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Go to `at_ms` after the first message (clamped to the recording).
    pub fn seek(&self, at_ms: f64) {
        let ns = (at_ms.max(0.0) * 1e6) as u64;
        self.lock().seek = Some(ns.min(self.duration_ns));
        self.changed.notify_all();
    }

    pub fn set_paused(&self, paused: bool) {
        self.lock().paused = paused;
        self.changed.notify_all();
    }

    /// `{duration_ms, at_ms, paused, ended, speed}` for the page; a seek asked
    /// for is where playback is.
    pub fn status(&self) -> serde_json::Value {
        let s = self.lock();
        serde_json::json!({
            "duration_ms": self.duration_ns as f64 / 1e6,
            "at_ms": s.seek.unwrap_or(s.at_ns) as f64 / 1e6,
            "paused": s.paused,
            "ended": s.ended && s.seek.is_none(),
            "speed": self.speed,
        })
    }
}

/// Feeds `messages` (log time ns, topic suffix, JSON payload; in log-time order)
/// to `hub` under `ctl` until `stop`: paced by log time divided by the speed
/// (0: all at once), pausing and seeking as asked. `fresh` makes the empty view
/// a seek starts from. `on_end(n)` runs each time the end is reached (n = the
/// messages the page got since the start or the last seek). Returns that count.
pub fn play(
    messages: &[(u64, String, Vec<u8>)],
    hub: &Hub,
    ctl: &Control,
    fresh: impl Fn() -> View,
    stop: &AtomicBool,
    mut on_end: impl FnMut(usize),
) -> usize {
    let first = messages.first().map_or(0, |m| m.0);
    let rel = |i: usize| messages[i].0.saturating_sub(first);
    let apply = |i: usize, shown: &mut usize| {
        let (_, suffix, payload) = &messages[i];
        if let Some(input) = crate::sources::decode_recorded(suffix, payload) {
            hub.apply(input);
            *shown += 1;
        }
    };
    let mut i = 0;
    // Pacing: message at `rel` is due at `t0 + (rel - base) / speed`.
    let (mut t0, mut base) = (Instant::now(), 0u64);
    let mut shown = 0usize;
    while !stop.load(Ordering::Relaxed) {
        let mut s = ctl.lock();
        if let Some(to) = s.seek.take() {
            s.ended = false;
            s.at_ns = to;
            drop(s);
            let t = Instant::now();
            hub.reset(fresh());
            shown = 0;
            i = 0;
            while i < messages.len() && rel(i) <= to {
                apply(i, &mut shown);
                i += 1;
            }
            hub.flush_spikes();
            tracing::info!(
                at_ms = to as f64 / 1e6,
                messages = shown,
                rebuild_us = t.elapsed().as_micros() as u64,
                "seek"
            );
            (t0, base) = (Instant::now(), to);
            continue;
        }
        if i >= messages.len() || s.paused {
            if i >= messages.len() && !s.ended {
                s.ended = true;
                s.at_ns = ctl.duration_ns;
                drop(s);
                on_end(shown);
                continue;
            }
            let at = s.at_ns;
            let (s2, _) = ctl
                .changed
                .wait_timeout(s, Duration::from_millis(100))
                .unwrap_or_else(|e| e.into_inner());
            if !s2.paused && s2.seek.is_none() {
                // Resumed (or still at the end): pace from where it stopped.
                (t0, base) = (Instant::now(), at);
            }
            continue;
        }
        drop(s);
        let r = rel(i);
        if ctl.speed > 0.0 {
            let due = Duration::from_secs_f64(r.saturating_sub(base) as f64 / 1e9 / ctl.speed);
            if let Some(left) = due.checked_sub(t0.elapsed()) {
                if !left.is_zero() {
                    // In slices, so that a seek, a pause or `stop` is seen during a gap.
                    let s = ctl.lock();
                    let _ = ctl
                        .changed
                        .wait_timeout(s, left.min(Duration::from_millis(50)));
                    continue;
                }
            }
        }
        apply(i, &mut shown);
        ctl.lock().at_ns = r;
        i += 1;
    }
    shown
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::GridInfo;
    use protocol::MapUpdate;

    fn view() -> View {
        let w = vocab::World::parse_grid("S..\n..G\n", "t.toml").unwrap();
        View::new("r1", "test", GridInfo::of_world(&w))
    }

    /// Map updates at 0, 10, 20, … ms, each marking position k as state 5.
    fn recording(n: u64) -> Vec<(u64, String, Vec<u8>)> {
        (0..n)
            .map(|k| {
                let m = MapUpdate {
                    seq: k + 1,
                    tick: k,
                    position: k as u32,
                    state: 5,
                    _pad: [0; 3],
                };
                (
                    1_000_000_000 + k * 10_000_000,
                    protocol::topics::MAP_UPDATE.suffix.to_string(),
                    serde_json::to_vec(&m).unwrap(),
                )
            })
            .collect()
    }

    fn states(h: &Hub) -> Vec<u64> {
        h.snapshot()["states"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect()
    }

    fn wait_until(what: &str, f: impl Fn() -> bool) {
        let end = Instant::now() + Duration::from_secs(10);
        while !f() {
            assert!(Instant::now() < end, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The page's map after the first `k` messages, applied directly.
    fn after(msgs: &[(u64, String, Vec<u8>)], k: usize) -> Vec<u64> {
        let h = Hub::new(view());
        for (_, suffix, payload) in &msgs[..k] {
            h.apply(crate::sources::decode_recorded(suffix, payload).unwrap());
        }
        states(&h)
    }

    #[test]
    fn a_seek_rebuilds_the_view_up_to_that_time_and_a_pause_holds_it() {
        let msgs = recording(6);
        let (all, first3, first1) = (after(&msgs, 6), after(&msgs, 3), after(&msgs, 1));
        assert!(
            all != first3 && first3 != first1,
            "the updates change the map"
        );
        let hub = Hub::new(view());
        let ctl = std::sync::Arc::new(Control::new(50_000_000, 0.0));
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let ends = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let t = {
            let (hub, ctl, stop, ends) = (hub.clone(), ctl.clone(), stop.clone(), ends.clone());
            let msgs = msgs.clone();
            std::thread::spawn(move || {
                play(&msgs, &hub, &ctl, view, &stop, |_| {
                    ends.fetch_add(1, Ordering::Relaxed);
                })
            })
        };
        // Speed 0: all at once, then the end.
        wait_until("the end", || ends.load(Ordering::Relaxed) == 1);
        assert_eq!(states(&hub), all);
        assert_eq!(ctl.status()["ended"], true);
        // Paused, back to 25 ms: the updates at 0, 10 and 20 ms only, and no more.
        ctl.set_paused(true);
        ctl.seek(25.0);
        wait_until("the paused seek", || states(&hub) == first3);
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(states(&hub), first3, "paused: nothing after the seek point");
        assert_eq!(ctl.status()["at_ms"], 25.0);
        assert_eq!(ctl.status()["ended"], false);
        ctl.set_paused(false);
        wait_until("the end again", || ends.load(Ordering::Relaxed) == 2);
        assert_eq!(states(&hub), all);
        // Before the start is the start: the message at 0 ms is shown there.
        ctl.set_paused(true);
        ctl.seek(-3.0);
        wait_until("the start", || states(&hub) == first1);
        stop.store(true, Ordering::Relaxed);
        t.join().unwrap();
    }

    #[test]
    fn paced_playback_follows_the_log_times_divided_by_the_speed() {
        let msgs = recording(3); // 0, 10, 20 ms
        let hub = Hub::new(view());
        let ctl = Control::new(20_000_000, 0.2); // 20 ms of log → 100 ms
        let stop = AtomicBool::new(false);
        let t0 = Instant::now();
        let mut took = None;
        std::thread::scope(|sc| {
            sc.spawn(|| {
                play(&msgs, &hub, &ctl, view, &stop, |_| {
                    took = Some(t0.elapsed());
                    stop.store(true, Ordering::Relaxed);
                })
            });
        });
        let took = took.expect("reached the end");
        assert!(took >= Duration::from_millis(100), "{took:?}");
        assert_eq!(states(&hub), after(&msgs, 3));
    }
}
