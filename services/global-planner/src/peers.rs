//! Who is alive: the planner watches `status` for the processes it depends on. A new
//! pid for one of them (a Starting / Ready from a process it has not seen, once the run
//! is under way) is a restart: the planner rewinds the run to its last consistent
//! checkpoint (see `planner::rewind`), except for the robot's process, which the
//! robot client brings up to date instead (`robotio::BusRobot`: a simulator is
//! reset to where the robot is, robot-link has its journal), and the map-store,
//! which is given the spikes it missed instead (`planner::run`).
//! Also carries the map-store's Done / Failed.
use bus::{Bus, Subscriber};
use protocol::{topics, ServiceState, Status};
use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;
use std::time::{Duration, Instant};

pub const MAP_STORE: &str = protocol::MAP_STORE;

/// The simulated robot: its whole state is a pose, a scan count and the world
/// file, all of which the planner knows, so a restart needs no rewind.
pub const ROBOT_SIM: &str = "robot-sim";
/// The physical robot's link: its state is the dead-reckoned pose and its reply
/// cache, both in its journal (or told by a Reset), so neither needs a rewind.
pub const ROBOT_LINK: &str = "robot-link";

/// Processes whose restart loses state the run depends on.
pub const WATCHED: [&str; 5] = [
    "spiking-core",
    "spinnaker-link",
    ROBOT_SIM,
    ROBOT_LINK,
    MAP_STORE,
];

/// Processes whose restart loses the network for good in lockstep: a SpiNNaker
/// board keeps no journal to rewind, and a new link cannot take over a running
/// board (it waits for a database notification the board sent only once).
pub const NO_JOURNAL: [&str; 1] = ["spinnaker-link"];

pub type Shared = Rc<RefCell<Peers>>;

pub struct Peers {
    status: Subscriber<Status>,
    /// Last pid and state seen per service.
    seen: HashMap<String, (u32, ServiceState)>,
    /// Restarts noticed and not yet handled by a rewind: (service, new pid).
    pub restarts: Vec<(String, u32)>,
    /// The robot's process (robot-sim or robot-link: [`Peers::robot`]) restarted
    /// (its new pid) and was not brought up to date yet: handled by the robot
    /// client without a rewind, or by a rewind that comes first.
    pub robot_restart: Option<u32>,
    /// Which process serves the robot, as seen on `status`.
    pub robot: &'static str,
    /// The map-store restarted (its new pid) and was not given the spikes it
    /// missed yet: by a replay on `map/replay`, or by a rewind that comes first.
    pub store_restart: Option<u32>,
    /// The map-store restarted since the planner last resent its pending messages.
    pub store_restarted: bool,
    /// The map-store reported Done (outputs written) / Failed.
    pub store_done: Option<String>,
    pub store_failed: Option<String>,
    armed: bool,
}

impl Peers {
    pub fn open(bus: &Bus) -> anyhow::Result<Shared> {
        Ok(Rc::new(RefCell::new(Peers {
            status: bus.subscriber(topics::STATUS)?,
            seen: HashMap::new(),
            restarts: Vec::new(),
            robot_restart: None,
            robot: ROBOT_SIM,
            store_restart: None,
            store_restarted: false,
            store_done: None,
            store_failed: None,
            armed: false,
        })))
    }

    /// The process serving the core role, as seen on `status` (for messages).
    pub fn core_name(&self) -> &'static str {
        ["spinnaker-link", "spiking-core"]
            .into_iter()
            .find(|n| self.seen.contains_key(*n))
            .unwrap_or("spiking-core")
    }

    pub fn subscriber(&self) -> &Subscriber<Status> {
        &self.status
    }

    /// From now on a new process in a WATCHED role is a restart.
    pub fn arm(&mut self) {
        self.poll();
        self.armed = true;
    }

    /// Handle every queued status message. Returns true if a restart that needs a
    /// rewind was noticed (not the robot's: see [`Peers::robot_restart`]).
    pub fn poll(&mut self) -> bool {
        let before = self.restarts.len();
        while let Ok(Some(s)) = self.status.try_recv() {
            let name = s.service.as_str().into_owned();
            let Ok(state) = s.state() else { continue };
            if name == MAP_STORE {
                match state {
                    ServiceState::Done => self.store_done = Some(s.detail.as_str().into_owned()),
                    ServiceState::Failed => {
                        self.store_failed = Some(s.detail.as_str().into_owned())
                    }
                    _ => {}
                }
            }
            if !WATCHED.contains(&name.as_str()) {
                continue;
            }
            let beat = s.detail.as_str() == bus::heartbeat::DETAIL;
            let prev = self.seen.get(&name).copied();
            // A heartbeat proves the process exists, not that its topics are open.
            let state = match (beat, prev) {
                (true, Some((pid, st))) if pid == s.pid => st,
                (true, _) => ServiceState::Starting,
                // A process's status comes from more than one publisher (its
                // skeleton's and its service's), and iceoryx2 orders messages per
                // publisher only: a Starting after its Ready is the older one. Kept,
                // it left a restarted robot-sim "starting" for good, and the planner
                // waited 10 s for it (chaos on dynamic6x6).
                (false, Some((pid, st)))
                    if pid == s.pid
                        && state == ServiceState::Starting
                        && st != ServiceState::Starting =>
                {
                    st
                }
                (false, _) => state,
            };
            if beat && prev.is_none() && self.armed {
                // Unknown until it says more than a heartbeat (a restarted process
                // announces itself with Starting / Ready next).
                continue;
            }
            self.seen.insert(name.clone(), (s.pid, state));
            let new_process = match prev {
                Some((pid, _)) => pid != s.pid,
                None => !beat && matches!(state, ServiceState::Starting | ServiceState::Ready),
            };
            if new_process && (self.armed || prev.is_some()) {
                tracing::warn!(service = %name, pid = s.pid, ?state, "restart noticed");
                if name == MAP_STORE {
                    self.store_restarted = true;
                    self.store_done = None;
                    self.store_failed = None;
                }
                if name == ROBOT_SIM || name == ROBOT_LINK {
                    self.robot = if name == ROBOT_SIM {
                        ROBOT_SIM
                    } else {
                        ROBOT_LINK
                    };
                    self.robot_restart = Some(s.pid);
                } else if name == MAP_STORE {
                    self.store_restart = Some(s.pid);
                } else if !self.restarts.iter().any(|(n, p)| *n == name && *p == s.pid) {
                    self.restarts.push((name, s.pid));
                }
            }
        }
        self.restarts.len() > before
    }

    pub fn pending(&self) -> bool {
        !self.restarts.is_empty()
    }

    /// Has `name` with `pid` reported Ready or Running (its topics are open)?
    fn is_ready(&self, name: &str, pid: u32) -> bool {
        matches!(
            self.seen.get(name),
            Some((p, ServiceState::Ready | ServiceState::Running | ServiceState::Done))
                if *p == pid
        )
    }

    /// The restarted map-store's pid once it is ready (its topics are open), until
    /// taken.
    pub fn store_ready(&self) -> Option<u32> {
        self.store_restart.filter(|&p| self.is_ready(MAP_STORE, p))
    }

    /// Wait until the robot's process restarted and its new one is ready, up to
    /// `timeout`; returns its pid, which stays in [`Peers::robot_restart`] until
    /// taken. Also ends early, with None, when a restart that needs a rewind is
    /// noticed meanwhile and the robot is simulated (the rewind resets it too).
    pub fn wait_robot_ready(&mut self, timeout: Duration) -> anyhow::Result<Option<u32>> {
        let deadline = Instant::now() + timeout;
        loop {
            self.poll();
            // A rewind resets a simulator; robot-link's command in flight is still
            // the robot client's to settle.
            if self.pending() && self.robot == ROBOT_SIM {
                return Ok(None);
            }
            if let Some(pid) = self.robot_restart.filter(|&p| self.is_ready(self.robot, p)) {
                return Ok(Some(pid));
            }
            let now = Instant::now();
            if now >= deadline {
                anyhow::bail!(
                    "{}",
                    match self.robot_restart {
                        Some(pid) => format!(
                            "{} restarted (pid {pid}) but was not ready within {timeout:?}",
                            self.robot
                        ),
                        None => format!(
                            "{} refused a command as restarted, but no restart was seen on status within {timeout:?}",
                            self.robot
                        ),
                    }
                );
            }
            let _ = bus::wait_any(
                &[&self.status],
                (deadline - now).min(Duration::from_millis(50)),
            );
        }
    }

    /// Wait until every restarted process reported Ready or Running (its topics are
    /// open), up to `timeout`. Err names who did not come back.
    pub fn wait_restarted_ready(&mut self, timeout: Duration) -> anyhow::Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            self.poll();
            let sim = self.robot_restart.map(|p| (self.robot.to_string(), p));
            let store = self.store_restart.map(|p| (MAP_STORE.to_string(), p));
            let missing: Vec<String> = self
                .restarts
                .iter()
                .chain(sim.as_ref())
                .chain(store.as_ref())
                .filter(|(n, pid)| !self.is_ready(n, *pid))
                .map(|(n, pid)| format!("{n} (pid {pid})"))
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                anyhow::bail!(
                    "restarted but not ready within {timeout:?}: {}",
                    missing.join(", ")
                );
            }
            let _ = bus::wait_any(
                &[&self.status],
                (deadline - now).min(Duration::from_millis(50)),
            );
        }
    }

    /// The rewind handled these restarts (robot-sim's and the map-store's too: a
    /// rewind resets the robot and publishes everything after its target again).
    pub fn take_restarts(&mut self) -> Vec<(String, u32)> {
        let mut r = std::mem::take(&mut self.restarts);
        r.extend(
            self.robot_restart
                .take()
                .map(|p| (self.robot.to_string(), p)),
        );
        r.extend(
            self.store_restart
                .take()
                .map(|p| (MAP_STORE.to_string(), p)),
        );
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::MemHub;

    /// Peers on an in-memory bus, and a way to publish a process's status.
    fn board() -> (Shared, impl Fn(&str, u32, ServiceState, &str), MemHub) {
        let hub = MemHub::new();
        let bus = Bus::in_memory("r1", &hub);
        let st = bus.publisher(topics::STATUS).unwrap();
        let say = move |name: &str, pid: u32, state, detail: &str| {
            let mut s = Status::new(name, state, detail);
            s.pid = pid;
            st.send(&s).unwrap();
        };
        (Peers::open(&bus).unwrap(), say, hub)
    }

    #[test]
    fn a_restarted_process_whose_starting_arrives_after_its_ready_is_ready() {
        let (peers, say_as, _hub) = board();
        let say = |pid, state, detail: &str| say_as("robot-sim", pid, state, detail);
        say(10, ServiceState::Ready, "first life");
        peers.borrow_mut().arm();
        // The restart's messages, from two publishers, received out of order; then
        // a heartbeat, which carries no state of its own.
        say(11, ServiceState::Ready, "listening");
        say(11, ServiceState::Starting, "opening topics");
        say(11, ServiceState::Running, bus::heartbeat::DETAIL);
        let mut p = peers.borrow_mut();
        // robot-sim's restart is the robot client's to handle, not a rewind.
        assert!(!p.poll());
        assert!(!p.pending());
        assert_eq!(p.robot_restart, Some(11));
        assert_eq!(
            p.wait_robot_ready(Duration::from_millis(200))
                .expect("ready: its Starting was the older message"),
            Some(11)
        );
        p.wait_restarted_ready(Duration::from_millis(200))
            .expect("ready: its Starting was the older message");
        // A Starting from a new pid is still a restart.
        drop(p);
        say(12, ServiceState::Starting, "opening topics");
        peers.borrow_mut().poll();
        assert_eq!(peers.borrow().robot_restart, Some(12));
        let err = peers
            .borrow_mut()
            .wait_restarted_ready(Duration::from_millis(50))
            .unwrap_err();
        assert!(err.to_string().contains("robot-sim (pid 12)"), "{err}");
        // A rewind takes robot-sim's restart with the others (it resets the robot).
        let taken = peers.borrow_mut().take_restarts();
        assert_eq!(taken, vec![("robot-sim".to_string(), 12)]);
        assert_eq!(peers.borrow().robot_restart, None);
    }

    #[test]
    fn a_restarted_core_needs_a_rewind_and_ends_a_wait_for_robot_sim() {
        let (peers, say_as, _hub) = board();
        let say = |name, pid, state| say_as(name, pid, state, "");
        say("spiking-core", 20, ServiceState::Ready);
        say("robot-sim", 10, ServiceState::Ready);
        peers.borrow_mut().arm();
        say("robot-sim", 11, ServiceState::Starting);
        say("spiking-core", 21, ServiceState::Starting);
        let mut p = peers.borrow_mut();
        assert!(p.poll(), "the core's restart needs a rewind");
        assert!(p.pending());
        assert_eq!(p.restarts, vec![("spiking-core".to_string(), 21)]);
        assert_eq!(
            p.wait_robot_ready(Duration::from_secs(5)).unwrap(),
            None,
            "the rewind comes first and resets the robot"
        );
    }
}
