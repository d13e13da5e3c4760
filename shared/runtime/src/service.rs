//! The skeleton every service's `main` is built on (docs/architecture.md#service-skeleton):
//!
//! * [`CommonArgs`]: the arguments every service takes (`#[command(flatten)]`):
//!   robot id, bus prefix, log filter;
//! * [`main`]: logging, the shutdown flag, one exit convention ([`crate::fail`],
//!   the codes of [`crate::exit`]);
//! * [`Service`]: the bus node with liveness heartbeats and the Status lifecycle
//!   guard — `starting` when the bus opens, `ready` when the service says so (the
//!   one readiness signal the launcher waits for, `ready = { kind = "status" }`),
//!   and `stopping` (clean exit) or `failed` (error, panic) when `main` ends.
//!
//! ```no_run
//! #[derive(clap::Parser)]
//! struct Args {
//!     #[command(flatten)]
//!     common: runtime::service::CommonArgs,
//! }
//! fn main() {
//!     let a: Args = runtime::exit::parse_args();
//!     runtime::service::main("demo", a.common.clone(), |svc| {
//!         let _bus = svc.bus()?;
//!         svc.ready("serving");
//!         while !svc.stop_requested() {
//!             runtime::shutdown::sleep(std::time::Duration::from_millis(100));
//!         }
//!         Ok(runtime::exit::OK)
//!     })
//! }
//! ```
use crate::exit;
use bus::{Bus, BusConfig, Publisher};
use protocol::{topics, ServiceState, Status};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Arguments shared by every service, flattened into its own clap struct. Under
/// `hipponav launch` all three come from the environment the launcher sets.
#[derive(clap::Args, Debug, Clone, PartialEq, Eq)]
pub struct CommonArgs {
    /// Robot id: the topic namespace hipponav/<ROBOT>/... (letters, digits, - and _).
    #[arg(long, default_value = "r1", env = "HIPPONAV_ROBOT", value_parser = robot_id)]
    pub robot: String,
    /// iceoryx2 namespace of the run, so runs on one host do not see each other
    /// (`hipponav launch` gives every launch its own).
    #[arg(long, env = "HIPPONAV_BUS_PREFIX", value_name = "PREFIX")]
    pub bus_prefix: Option<String>,
    /// Hybrid wait: µs a blocking receive spins on its queue before it sleeps in
    /// the kernel (0 = always sleep). Spinning answers a peer that replies at once
    /// in about a µs instead of a kernel wake-up (tens of µs); it keeps a core busy
    /// for up to this long per wait. Default: 100 µs for the processes of the
    /// lockstep loop (core, planner, robot), 0 for observers (map-store, viewer,
    /// recorder, bridges), whose spinning would take a core from that loop on a
    /// small machine. Per process in a manifest: `env = { HIPPONAV_BUS_SPIN_US = "0" }`.
    #[arg(long, env = "HIPPONAV_BUS_SPIN_US", value_name = "US")]
    pub bus_spin_us: Option<u64>,
    /// Log filter in `RUST_LOG` syntax (e.g. `warn`, `info,spiking_core=debug`);
    /// logs go to stderr.
    #[arg(
        long = "log",
        env = "RUST_LOG",
        value_name = "FILTER",
        default_value = "info"
    )]
    pub log: String,
}

fn robot_id(s: &str) -> Result<String, String> {
    vocab::validate_robot_id(s).map(|()| s.to_string())
}

impl CommonArgs {
    /// The bus configuration of this process (its prefix; default limits).
    pub fn bus_config(&self) -> BusConfig {
        self.bus_config_spinning(bus::DEFAULT_SPIN)
    }

    /// [`CommonArgs::bus_config`] with the spin budget `default` unless
    /// `--bus-spin-us` / `HIPPONAV_BUS_SPIN_US` sets one.
    pub fn bus_config_spinning(&self, default: std::time::Duration) -> BusConfig {
        BusConfig {
            prefix: self.bus_prefix.clone(),
            spin: self
                .bus_spin_us
                .map(std::time::Duration::from_micros)
                .unwrap_or(default),
            ..BusConfig::default()
        }
    }
}

/// A running service: its name, common arguments, shutdown flag and (once
/// [`Service::bus`] was called) its Status publisher.
pub struct Service {
    name: &'static str,
    common: CommonArgs,
    stop: Arc<AtomicBool>,
    status: Option<Arc<Publisher<Status>>>,
    /// The last lifecycle state published (a final state is published once).
    last: Option<ServiceState>,
}

impl Service {
    fn new(name: &'static str, common: CommonArgs) -> Service {
        Service {
            name,
            common,
            stop: crate::shutdown::flag(),
            status: None,
            last: None,
        }
    }

    pub fn name(&self) -> &'static str {
        self.name
    }

    pub fn robot(&self) -> &str {
        &self.common.robot
    }

    pub fn common(&self) -> &CommonArgs {
        &self.common
    }

    /// The process-wide shutdown flag (SIGINT / SIGTERM, see [`crate::shutdown`]).
    pub fn stop(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Open this service's iceoryx2 node, start its liveness heartbeats (the
    /// launcher's watchdog) and publish `starting`. Call once; the Status
    /// lifecycle is published from this node.
    pub fn bus(&mut self) -> anyhow::Result<Bus> {
        self.bus_spinning(bus::DEFAULT_SPIN)
    }

    /// [`Service::bus`] for a process outside the lockstep loop (it stores,
    /// shows or forwards what others publish): its receives block at once unless
    /// the spin budget is configured. On a 2-core machine an observer spinning
    /// after each of thousands of spike batches halved the loop's speed
    /// (docs/NOTES.md, "Bus latency and launch cost"). It is not woken per
    /// message either: it drains its queues every [`bus::OBSERVER_POLL`].
    pub fn observer_bus(&mut self) -> anyhow::Result<Bus> {
        self.bus_with(BusConfig {
            poll: Some(bus::OBSERVER_POLL),
            ..self.common.bus_config_spinning(std::time::Duration::ZERO)
        })
    }

    fn bus_spinning(&mut self, default_spin: std::time::Duration) -> anyhow::Result<Bus> {
        self.bus_with(self.common.bus_config_spinning(default_spin))
    }

    fn bus_with(&mut self, cfg: BusConfig) -> anyhow::Result<Bus> {
        let bus = Bus::iceoryx2_with(&self.common.robot, self.name, cfg)?;
        let status = Arc::new(bus.publisher(topics::STATUS)?);
        bus::heartbeat::spawn(Arc::downgrade(&status), self.name, bus::heartbeat::PERIOD);
        self.status = Some(status);
        self.publish(ServiceState::Starting, "");
        Ok(bus)
    }

    /// Announce readiness: every topic is open and the service serves. This is
    /// what `ready = { kind = "status" }` in a launch manifest waits for.
    pub fn ready(&mut self, detail: &str) {
        tracing::info!(detail, "ready");
        self.publish(ServiceState::Ready, detail);
    }

    /// Publish a Status of this service (e.g. `stopping` before a long flush).
    pub fn publish(&mut self, state: ServiceState, detail: &str) {
        self.last = Some(state);
        if let Some(p) = &self.status {
            if let Err(e) = p.send(&Status::new(self.name, state, detail)) {
                tracing::warn!("status: {e}");
            }
        }
    }

    /// The final Status of a `main` that returned `res` (see [`main`]).
    fn finish(&mut self, res: &anyhow::Result<i32>) {
        if self.status.is_none() || matches!(self.last, Some(ServiceState::Failed)) {
            return;
        }
        match res {
            // Not `done`: a service's own `done` carries its result (the planner
            // reads the map-store's), which this must not replace.
            Ok(code) => {
                let why = if self.stop_requested() {
                    "stop requested, "
                } else {
                    ""
                };
                self.publish(ServiceState::Stopping, &format!("{why}exit {code}"));
            }
            Err(e) => self.publish(ServiceState::Failed, &format!("{e:#}")),
        }
    }
}

impl Drop for Service {
    /// A panic unwinding out of the service body still tells the launcher.
    fn drop(&mut self) {
        if std::thread::panicking()
            && !matches!(
                self.last,
                Some(ServiceState::Done) | Some(ServiceState::Failed)
            )
        {
            self.publish(ServiceState::Failed, "panicked");
        }
    }
}

/// Run a service body with the one convention of every hipponav service:
/// logging set up from `common.log`, the shutdown flag installed, and the exit —
/// `Ok(code)` exits with `code` ([`exit::OK`], [`exit::UNACHIEVABLE`], ...),
/// `Err(e)` through [`crate::fail`] (code [`exit::FAILED`], [`exit::PERMANENT`]
/// or [`exit::FATAL`] by the error's marker). Either way the last Status
/// (`stopping` with the exit code, or `failed` with the error) is published first.
pub fn main(
    name: &'static str,
    common: CommonArgs,
    body: impl FnOnce(&mut Service) -> anyhow::Result<i32>,
) -> ! {
    crate::logging::init_with(name, &common.log);
    let mut svc = Service::new(name, common);
    let res = body(&mut svc);
    svc.finish(&res);
    drop(svc);
    match res {
        Ok(code) => std::process::exit(code),
        Err(e) => crate::fail(name, &e),
    }
}

/// How this process was started (`HIPPONAV_RESTART`, set by `hipponav launch`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// The first start of this process in a launch: earlier state on disk belongs
    /// to an earlier run.
    First,
    /// Restart `n` (≥ 1) by the launcher: come back from the state on disk.
    Restart(u32),
    /// Not under the launcher (or an unreadable value): state on disk is resumed.
    Standalone,
}

impl Start {
    pub fn of_env() -> Start {
        match std::env::var("HIPPONAV_RESTART")
            .ok()
            .and_then(|r| r.trim().parse::<u32>().ok())
        {
            Some(0) => Start::First,
            Some(n) => Start::Restart(n),
            None => Start::Standalone,
        }
    }
}

/// Set by the launcher for a process it spawns early (`early = true`): the
/// process waits at its start gate on stdin ([`pass_start_gate`]).
pub const START_GATE_ENV: &str = "HIPPONAV_START_GATE";

/// Why a start gate did not open.
#[derive(Debug, thiserror::Error)]
pub enum StartGateError {
    #[error("stopped at the start gate")]
    Stopped,
    #[error(
        "the launcher closed the start gate (stdin) without releasing this process: it is stopping"
    )]
    Closed,
    #[error("start gate: expected the line \"go\" on stdin, got {0:?}")]
    Unexpected(String),
    #[error("start gate: reading stdin: {0}")]
    Io(#[from] std::io::Error),
}

/// Under a launcher that spawned this process early, wait until it says that
/// the processes this one runs `after` are ready (the line `go` on stdin). A
/// no-op otherwise, and after the first call. Call it once the ports are open
/// and before the first message that needs those processes.
pub fn pass_start_gate(stop: &AtomicBool) -> Result<(), StartGateError> {
    static PASSED: AtomicBool = AtomicBool::new(false);
    if std::env::var_os(START_GATE_ENV).is_none_or(|v| v != "stdin")
        || PASSED.load(Ordering::Relaxed)
    {
        return Ok(());
    }
    let t = std::time::Instant::now();
    // A thread reads, so that a stop request (SIGTERM) ends the wait too.
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("start-gate".into())
        .spawn(move || {
            let mut line = String::new();
            let r = std::io::stdin().read_line(&mut line).map(|n| (n, line));
            let _ = tx.send(r);
        })?;
    loop {
        use std::sync::mpsc::RecvTimeoutError;
        match rx.recv_timeout(std::time::Duration::from_millis(20)) {
            Ok(Ok((0, _))) | Err(RecvTimeoutError::Disconnected) => {
                return Err(StartGateError::Closed)
            }
            Ok(Ok((_, line))) if line.trim() == "go" => break,
            Ok(Ok((_, line))) => return Err(StartGateError::Unexpected(line)),
            Ok(Err(e)) => return Err(e.into()),
            Err(RecvTimeoutError::Timeout) if stop.load(Ordering::Relaxed) => {
                return Err(StartGateError::Stopped)
            }
            Err(RecvTimeoutError::Timeout) => {}
        }
    }
    PASSED.store(true, Ordering::Relaxed);
    tracing::debug!(
        waited_us = t.elapsed().as_micros() as u64,
        "start gate open"
    );
    Ok(())
}

/// The exit code for a body result, as [`main`] exits (for tests and for
/// commands that cannot exit the process).
pub fn code_of(res: &anyhow::Result<i32>) -> i32 {
    match res {
        Ok(c) => *c,
        Err(e) => exit::code_of(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Args {
        #[command(flatten)]
        common: CommonArgs,
    }

    #[test]
    fn common_args_parse_and_validate_the_robot_id() {
        let a = Args::try_parse_from(["x", "--robot", "r2", "--bus-prefix", "p1", "--log", "warn"])
            .unwrap();
        assert_eq!(a.common.robot, "r2");
        assert_eq!(a.common.bus_config().prefix.as_deref(), Some("p1"));
        assert_eq!(a.common.log, "warn");
        let e = Args::try_parse_from(["x", "--robot", "a/b"]).unwrap_err();
        assert!(e.to_string().contains("'/'"), "{e}");
    }

    #[test]
    fn finish_publishes_stopping_or_failed_once() {
        let hub = bus::MemHub::new();
        let bus = Bus::in_memory("r1", &hub);
        let sub = bus.subscriber(topics::STATUS).unwrap();
        let mut svc = Service::new("t", Args::try_parse_from(["x"]).unwrap().common);
        svc.status = Some(Arc::new(bus.publisher(topics::STATUS).unwrap()));
        svc.publish(ServiceState::Starting, "");
        svc.ready("up");
        svc.finish(&Err(anyhow::anyhow!("disk full")));
        svc.finish(&Ok(0));
        let mut got = Vec::new();
        sub.drain_into(&mut got).unwrap();
        let states: Vec<_> = got.iter().map(|s| s.state().unwrap()).collect();
        assert_eq!(
            states,
            [
                ServiceState::Starting,
                ServiceState::Ready,
                ServiceState::Failed
            ]
        );
        assert_eq!(got[2].detail.as_str(), "disk full");
        let mut ok = Service::new("t", Args::try_parse_from(["x"]).unwrap().common);
        ok.status = Some(Arc::new(bus.publisher(topics::STATUS).unwrap()));
        ok.finish(&Ok(exit::UNACHIEVABLE));
        let s = sub.try_recv().unwrap().unwrap();
        assert_eq!(s.state().unwrap(), ServiceState::Stopping);
        // (another test of this process may have raised SIGTERM: "stop requested, ")
        assert!(
            s.detail.as_str().ends_with("exit 2"),
            "{}",
            s.detail.as_str()
        );
        assert_eq!(
            code_of(&Err(exit::fatal(anyhow::anyhow!("x")))),
            exit::FATAL
        );
    }
}
