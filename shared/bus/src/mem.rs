//! In-process broker with the same semantics as the iceoryx2 backend: one
//! bounded queue per subscriber, publishers block while any queue is full
//! (up to `send_timeout`, then [`BusError::BufferFull`]), a subscriber sees
//! only messages sent after it was created.
//!
//! One mutex and one condvar per hub: unit tests do not need more, and a single
//! condvar makes waiting on several subscribers ([`crate::wait_any`]) trivial.
use crate::{BusError, Message};
use std::any::{Any, TypeId};
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// In-process broker shared by every [`crate::Bus::in_memory`] of a test.
/// Cheap to clone (a handle).
#[derive(Clone, Default)]
pub struct MemHub {
    inner: Arc<HubInner>,
}

impl std::fmt::Debug for MemHub {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("MemHub")
    }
}

#[derive(Default)]
struct HubInner {
    state: Mutex<HubState>,
    cv: Condvar,
}

#[derive(Default)]
pub(crate) struct HubState {
    topics: HashMap<String, Slot>,
    next_id: u64,
}

struct Slot {
    type_id: TypeId,
    type_name: &'static str,
    /// `Queues<T>` of the slot's type.
    queues: Box<dyn Any + Send>,
}

struct Queues<T> {
    by_sub: HashMap<u64, (VecDeque<(crate::Stamp, T)>, usize)>,
}

impl MemHub {
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> MutexGuard<'_, HubState> {
        // A panic in another test thread must not cascade: the state stays consistent
        // (every mutation is a single push/pop/insert).
        self.inner.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn same(&self, o: &MemHub) -> bool {
        Arc::ptr_eq(&self.inner, &o.inner)
    }
}

fn queues<'a, T: Message>(
    st: &'a mut HubState,
    topic: &str,
) -> Result<&'a mut Queues<T>, BusError> {
    let slot = st.topics.entry(topic.to_string()).or_insert_with(|| Slot {
        type_id: TypeId::of::<T>(),
        type_name: std::any::type_name::<T>(),
        queues: Box::new(Queues::<T> {
            by_sub: HashMap::new(),
        }),
    });
    if slot.type_id != TypeId::of::<T>() {
        return Err(BusError::IncompatibleType {
            topic: topic.to_string(),
            type_name: std::any::type_name::<T>().to_string(),
            detail: format!("the topic carries {}", slot.type_name),
        });
    }
    Ok(slot
        .queues
        .downcast_mut::<Queues<T>>()
        .expect("type id checked above"))
}

pub(crate) struct MemPub<T> {
    hub: MemHub,
    topic: String,
    timeout: Duration,
    _t: std::marker::PhantomData<fn(T)>,
}

impl<T: Message> MemPub<T> {
    pub(crate) fn new(hub: &MemHub, topic: &str, timeout: Duration) -> Result<Self, BusError> {
        queues::<T>(&mut hub.lock(), topic)?;
        Ok(Self {
            hub: hub.clone(),
            topic: topic.to_string(),
            timeout,
            _t: Default::default(),
        })
    }

    pub(crate) fn subscribers(&self) -> usize {
        queues::<T>(&mut self.hub.lock(), &self.topic)
            .map(|q| q.by_sub.len())
            .unwrap_or(0)
    }

    pub(crate) fn send(&self, msg: &T) -> Result<(), BusError> {
        let deadline = Instant::now() + self.timeout;
        let mut st = self.hub.lock();
        loop {
            let q = queues::<T>(&mut st, &self.topic)?;
            let stamp = crate::sleepers::mono_ns();
            if q.by_sub.values().all(|(b, cap)| b.len() < *cap) {
                for (b, _) in q.by_sub.values_mut() {
                    b.push_back((stamp, *msg));
                }
                self.hub.inner.cv.notify_all();
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                // Same as iceoryx2 with DiscardDataAndFail: deliver where there is room.
                let mut full = 0;
                for (b, cap) in q.by_sub.values_mut() {
                    if b.len() < *cap {
                        b.push_back((stamp, *msg));
                    } else {
                        full += 1;
                    }
                }
                self.hub.inner.cv.notify_all();
                return Err(BusError::BufferFull {
                    topic: self.topic.clone(),
                    waited: self.timeout,
                    detail: format!("{full} in-memory subscriber(s) did not drain"),
                });
            }
            st = self
                .hub
                .inner
                .cv
                .wait_timeout(st, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }
}

pub(crate) struct MemSub<T: Message> {
    hub: MemHub,
    topic: String,
    id: u64,
    _t: std::marker::PhantomData<fn() -> T>,
}

impl<T: Message> MemSub<T> {
    pub(crate) fn new(hub: &MemHub, topic: &str, capacity: usize) -> Result<Self, BusError> {
        let mut st = hub.lock();
        let id = st.next_id;
        st.next_id += 1;
        queues::<T>(&mut st, topic)?
            .by_sub
            .insert(id, (VecDeque::with_capacity(capacity), capacity));
        Ok(Self {
            hub: hub.clone(),
            topic: topic.to_string(),
            id,
            _t: Default::default(),
        })
    }

    fn pop(&self, st: &mut HubState) -> Result<Option<(crate::Stamp, T)>, BusError> {
        let q = queues::<T>(st, &self.topic)?;
        let m = q.by_sub.get_mut(&self.id).and_then(|(b, _)| b.pop_front());
        if m.is_some() {
            // A publisher may be waiting for room.
            self.hub.inner.cv.notify_all();
        }
        Ok(m)
    }

    pub(crate) fn try_recv(&self) -> Result<Option<T>, BusError> {
        Ok(self.try_recv_stamped()?.map(|(_, m)| m))
    }

    pub(crate) fn try_recv_stamped(&self) -> Result<Option<(crate::Stamp, T)>, BusError> {
        self.pop(&mut self.hub.lock())
    }

    pub(crate) fn recv_timeout(&self, d: Duration) -> Result<Option<T>, BusError> {
        let deadline = Instant::now() + d;
        let mut st = self.hub.lock();
        loop {
            if let Some((_, m)) = self.pop(&mut st)? {
                return Ok(Some(m));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            st = self
                .hub
                .inner
                .cv
                .wait_timeout(st, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    pub(crate) fn pending(&self) -> usize {
        queues::<T>(&mut self.hub.lock(), &self.topic)
            .ok()
            .and_then(|q| q.by_sub.get(&self.id).map(|(b, _)| b.len()))
            .unwrap_or(0)
    }
}

impl<T: Message> Drop for MemSub<T> {
    fn drop(&mut self) {
        let mut st = self.hub.lock();
        if let Some(slot) = st.topics.get_mut(&self.topic) {
            // The type is known to match: only MemSub<T> of the slot's type exists.
            if let Some(q) = slot.queues.downcast_mut::<Queues<T>>() {
                q.by_sub.remove(&self.id);
            }
        }
        self.hub.inner.cv.notify_all();
    }
}

/// Object-safe view of a [`MemSub`] for [`wait_any`].
pub(crate) trait MemPending {
    fn hub(&self) -> &MemHub;
    fn pending_locked(&self, st: &mut HubState) -> bool;
}

impl<T: Message> MemPending for MemSub<T> {
    fn hub(&self) -> &MemHub {
        &self.hub
    }
    fn pending_locked(&self, st: &mut HubState) -> bool {
        queues::<T>(st, &self.topic)
            .ok()
            .and_then(|q| q.by_sub.get(&self.id).map(|(b, _)| !b.is_empty()))
            .unwrap_or(false)
    }
}

/// Waits until one of `subs` (all on the same hub) holds a message.
pub(crate) fn wait_any(subs: &[&dyn MemPending], timeout: Duration) -> Result<bool, BusError> {
    let Some(first) = subs.first() else {
        return Ok(false);
    };
    let hub = first.hub();
    if subs.iter().any(|s| !hub.same(s.hub())) {
        return Err(BusError::Unsupported(
            "wait_any over subscribers of different MemHubs".into(),
        ));
    }
    let deadline = Instant::now() + timeout;
    let mut st = hub.lock();
    loop {
        if subs.iter().any(|s| s.pending_locked(&mut st)) {
            return Ok(true);
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(false);
        }
        st = hub
            .inner
            .cv
            .wait_timeout(st, deadline - now)
            .unwrap_or_else(|e| e.into_inner())
            .0;
    }
}
