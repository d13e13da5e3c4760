//! Liveness heartbeats: a thread that publishes `Status{service, Running,
//! "heartbeat"}` on `hipponav/<robot>/status` at a fixed period, so the launcher's
//! watchdog can tell a hung process (SIGSTOP, a wedged machine) from a busy one.
use crate::Publisher;
use protocol::{ServiceState, Status};
use std::sync::Weak;
use std::time::Duration;

/// `Status::detail` of a heartbeat (the launcher neither prints nor counts it as
/// readiness).
pub const DETAIL: &str = "heartbeat";

/// Default period: several beats fit in the shipped manifests' `watchdog_ms`.
pub const PERIOD: Duration = Duration::from_millis(250);

/// Start the heartbeat thread on the process's own status publisher (no second
/// node, no second port: each costs start-up time and connections to every
/// status subscriber). Best effort: a send error is logged at debug level.
/// The thread ends when the last strong reference to the publisher is dropped,
/// so the port is closed with the service's own Status publisher.
pub fn spawn(publisher: Weak<Publisher<Status>>, service: &str, every: Duration) {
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
