//! Process-level plumbing shared by every service: logging, shutdown signals,
//! and (in `manifest` / `supervisor`) the launch manifests behind `hipponav launch`.
pub mod logging;
