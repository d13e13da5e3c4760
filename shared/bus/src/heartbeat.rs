//! Liveness heartbeats: a thread that publishes `Status{service, Running,
//! "heartbeat"}` on `hipponav/<robot>/status` at a fixed period, so the launcher's
//! watchdog can tell a hung process (SIGSTOP, a wedged machine) from a busy one.
use crate::{Bus, BusConfig, Publisher};
use protocol::{topics, ServiceState, Status};
use std::sync::Weak;
use std::time::Duration;

/// `Status::detail` of a heartbeat (the launcher neither prints nor counts it as
/// readiness).
pub const DETAIL: &str = "heartbeat";

/// Default period: several beats fit in the shipped manifests' `watchdog_ms`.
pub const PERIOD: Duration = Duration::from_millis(250);

/// Start the heartbeat thread (its own iceoryx2 node). Best effort: a bus problem
/// is logged and ends the thread; the process itself goes on.
pub fn spawn(robot: &str, service: &str, every: Duration) {
    spawn_with(robot, service, every, BusConfig::default())
}

/// [`spawn`] on the bus namespace of `config` (its prefix).
pub fn spawn_with(robot: &str, service: &str, every: Duration, config: BusConfig) {
    let robot = robot.to_string();
    let service = service.to_string();
    let r = std::thread::Builder::new()
        .name("heartbeat".into())
        .spawn(move || {
            let bus = match Bus::iceoryx2_with(&robot, &format!("{service}-heartbeat"), config) {
                Ok(b) => b,
                Err(e) => {
                    tracing::warn!("heartbeat: {e}");
                    return;
                }
            };
            let publisher = match bus.publisher(topics::STATUS) {
                Ok(p) => p,
                Err(e) => {
                    tracing::warn!("heartbeat: {e}");
                    return;
                }
            };
            loop {
                if let Err(e) =
                    publisher.send(&Status::new(&service, ServiceState::Running, DETAIL))
                {
                    tracing::debug!("heartbeat: {e}");
                }
                std::thread::sleep(every);
            }
        });
    if let Err(e) = r {
        tracing::warn!("heartbeat thread: {e}");
    }
}

/// Heartbeats on a status publisher the process already has (no second node, no
/// second port: each costs start-up time and connections to every subscriber).
/// The thread ends when the last strong reference to the publisher is dropped,
/// so the port is closed with the service's own Status publisher.
pub fn spawn_shared(publisher: Weak<Publisher<Status>>, service: &str, every: Duration) {
    let service = service.to_string();
    let r = std::thread::Builder::new()
        .name("heartbeat".into())
        .spawn(move || loop {
            match publisher.upgrade() {
                Some(p) => {
                    if let Err(e) = p.send(&Status::new(&service, ServiceState::Running, DETAIL)) {
                        tracing::debug!("heartbeat: {e}");
                    }
                }
                None => return,
            }
            std::thread::sleep(every);
        });
    if let Err(e) = r {
        tracing::warn!("heartbeat thread: {e}");
    }
}
