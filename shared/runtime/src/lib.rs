//! Process-level plumbing shared by every service: logging, shutdown signals,
//! and (in `manifest` / `supervisor`) the launch manifests behind `hipponav launch`.
pub mod logging;
pub mod manifest;
pub mod shutdown;
pub mod supervisor;
