//! The view shared between the input side (bus or Zenoh) and the pages: one
//! lock over the [`View`] and the connected pages, so a page registered under it
//! gets a snapshot and then exactly the events after it.
//!
//! A slow page never slows the input side: every page has a bounded queue; when it
//! overflows the queue is emptied and the page gets a fresh snapshot instead
//! (counted as a resync). Spikes are batched, one event per batch interval.
use crate::model::{Input, View};
use serde_json::Value;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// Events queued for one page before it is resynchronised with a snapshot.
pub const CLIENT_QUEUE: usize = 512;

/// What one connected page is waiting to receive.
pub struct Client {
    q: Mutex<ClientQueue>,
    cv: Condvar,
}

#[derive(Default)]
struct ClientQueue {
    events: VecDeque<Arc<str>>,
    resync: bool,
    closed: bool,
}

/// What a page's writer gets next.
pub enum Next {
    Event(Arc<str>),
    /// The page fell behind: send a fresh snapshot.
    Resync,
    /// Nothing within the timeout (send a keep-alive).
    Idle,
    Closed,
}

impl Client {
    fn push(&self, ev: &Arc<str>, stats: &Stats) {
        let mut q = self.q.lock().unwrap_or_else(|e| e.into_inner());
        if q.resync {
            return;
        }
        if q.events.len() >= CLIENT_QUEUE {
            q.events.clear();
            q.resync = true;
            stats.resyncs.fetch_add(1, Ordering::Relaxed);
        } else {
            q.events.push_back(ev.clone());
        }
        self.cv.notify_one();
    }

    /// Waits up to `timeout` for the next thing to send.
    pub fn next(&self, timeout: Duration) -> Next {
        let q = self.q.lock().unwrap_or_else(|e| e.into_inner());
        let (mut q, _) = self
            .cv
            .wait_timeout_while(q, timeout, |q| {
                q.events.is_empty() && !q.resync && !q.closed
            })
            .unwrap_or_else(|e| e.into_inner());
        if q.closed {
            return Next::Closed;
        }
        if q.resync {
            q.resync = false;
            return Next::Resync;
        }
        match q.events.pop_front() {
            Some(e) => Next::Event(e),
            None => Next::Idle,
        }
    }

    fn close(&self) {
        self.q.lock().unwrap_or_else(|e| e.into_inner()).closed = true;
        self.cv.notify_all();
    }
}

/// Counters of the server (also served as `/stats`).
#[derive(Default, Debug)]
pub struct Stats {
    pub inputs: AtomicU64,
    pub events: AtomicU64,
    pub bytes_sent: AtomicU64,
    pub pages: AtomicU64,
    pub snapshots: AtomicU64,
    pub resyncs: AtomicU64,
}

struct Inner {
    view: View,
    clients: Vec<Arc<Client>>,
}

/// The shared view; cheap to clone.
#[derive(Clone)]
pub struct Hub {
    inner: Arc<Mutex<Inner>>,
    pub stats: Arc<Stats>,
    stop: Arc<AtomicBool>,
    /// A recording played with a time slider (`/playback`); None for a live view.
    playback: Option<Arc<crate::playback::Control>>,
}

/// `data: JSON\n\n`, one server-sent event.
pub fn sse(v: &Value) -> String {
    format!("data: {v}\n\n")
}

impl Hub {
    pub fn new(view: View) -> Hub {
        Hub {
            inner: Arc::new(Mutex::new(Inner {
                view,
                clients: Vec::new(),
            })),
            stats: Arc::default(),
            stop: Arc::default(),
            playback: None,
        }
    }

    /// A hub for a recording played under `ctl` (the page gets a time slider).
    pub fn with_playback(mut self, ctl: Arc<crate::playback::Control>) -> Hub {
        self.playback = Some(ctl);
        self
    }

    pub fn playback(&self) -> Option<&Arc<crate::playback::Control>> {
        self.playback.as_ref()
    }

    /// Replaces the view (a seek in a recording) and sends every page its snapshot.
    pub fn reset(&self, view: View) {
        let mut g = self.lock();
        g.view = view;
        let snap = g.view.snapshot();
        self.stats.snapshots.fetch_add(1, Ordering::Relaxed);
        Self::broadcast(&mut g, vec![snap], &self.stats);
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn broadcast(inner: &mut Inner, events: Vec<Value>, stats: &Stats) {
        for e in events {
            let text: Arc<str> = sse(&e).into();
            stats.events.fetch_add(1, Ordering::Relaxed);
            for c in &inner.clients {
                c.push(&text, stats);
            }
        }
    }

    /// Applies one input and pushes its events. Never blocks on a page.
    pub fn apply(&self, input: Input) {
        self.stats.inputs.fetch_add(1, Ordering::Relaxed);
        let mut g = self.lock();
        let events = g.view.apply(input);
        Self::broadcast(&mut g, events, &self.stats);
    }

    /// Pushes the spikes gathered since the last call (one event).
    pub fn flush_spikes(&self) {
        let mut g = self.lock();
        if let Some(e) = g.view.take_spikes() {
            Self::broadcast(&mut g, vec![e], &self.stats);
        }
    }

    /// The current snapshot as JSON.
    pub fn snapshot(&self) -> Value {
        self.lock().view.snapshot()
    }

    /// Reads the view (tests, the output-file route).
    pub fn with_view<R>(&self, f: impl FnOnce(&View) -> R) -> R {
        f(&self.lock().view)
    }

    /// A new page: its snapshot and its queue, registered atomically.
    pub fn subscribe(&self) -> (String, Arc<Client>) {
        let mut g = self.lock();
        let snap = sse(&g.view.snapshot());
        let c = Arc::new(Client {
            q: Mutex::default(),
            cv: Condvar::new(),
        });
        g.clients.push(c.clone());
        self.stats.pages.fetch_add(1, Ordering::Relaxed);
        self.stats.snapshots.fetch_add(1, Ordering::Relaxed);
        (snap, c)
    }

    /// A fresh snapshot for a page that fell behind (its queue is already empty).
    pub fn resnapshot(&self) -> String {
        self.stats.snapshots.fetch_add(1, Ordering::Relaxed);
        sse(&self.lock().view.snapshot())
    }

    pub fn unsubscribe(&self, c: &Arc<Client>) {
        self.lock().clients.retain(|x| !Arc::ptr_eq(x, c));
    }

    pub fn pages(&self) -> usize {
        self.lock().clients.len()
    }

    /// Starts the spike batcher: one `spikes` event every `every`.
    pub fn spawn_batcher(&self, every: Duration) -> std::io::Result<std::thread::JoinHandle<()>> {
        let h = self.clone();
        std::thread::Builder::new()
            .name("webview-batch".into())
            .spawn(move || {
                while !h.stop.load(Ordering::Relaxed) {
                    std::thread::sleep(every);
                    h.flush_spikes();
                }
            })
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Stops the batcher and the server, closing every page.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
        for c in self.lock().clients.drain(..) {
            c.close();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{GridInfo, Input, View};
    use protocol::MapUpdate;

    fn hub() -> Hub {
        let w = vocab::World::parse_grid("S..\n..G\n", "t.toml").unwrap();
        Hub::new(View::new("r1", "test", GridInfo::of_world(&w)))
    }

    fn up(seq: u64, position: u32, state: u8) -> Input {
        Input::Map(MapUpdate {
            seq,
            tick: 0,
            position,
            state,
            _pad: [0; 3],
        })
    }

    #[test]
    fn a_page_that_never_reads_costs_the_input_side_nothing_and_is_resynced() {
        let h = hub();
        let (_snap, stalled) = h.subscribe();
        let (_snap, live) = h.subscribe();
        let t = std::time::Instant::now();
        for i in 0..(CLIENT_QUEUE as u64 * 4) {
            h.apply(up(i + 1, 2 + (i % 3) as u32, 5));
            // The live page keeps up.
            assert!(matches!(live.next(Duration::ZERO), Next::Event(_)));
        }
        // Never blocked on the stalled page (generous bound: no waiting at all happens).
        assert!(t.elapsed() < Duration::from_secs(5));
        assert!(matches!(stalled.next(Duration::ZERO), Next::Resync));
        assert_eq!(h.stats.resyncs.load(Ordering::Relaxed), 1);
        // After the resync snapshot it gets the new events again.
        h.apply(up(10_000, 3, 6));
        match stalled.next(Duration::ZERO) {
            Next::Event(e) => assert!(e.contains("\"s\":6"), "{e}"),
            _ => panic!("expected the event after the resync"),
        }
        // The snapshot carries the current map.
        assert_eq!(h.snapshot()["states"][2], 6);
        h.stop();
        assert!(matches!(stalled.next(Duration::ZERO), Next::Closed));
    }
}
