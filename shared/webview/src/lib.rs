//! The live web view of a run (docs/viewer.md): one read-only page showing the
//! learned map, the robot, its path, progress, a spike raster, the processes'
//! status and the outcome, updated live over server-sent events.
//!
//! * [`model`]: what the page shows, built from bus messages ([`model::Input`]).
//! * [`hub`]: the view shared with the pages; bounded per-page queues, batched spikes.
//! * [`http`]: the HTTP/1.1 server and the embedded assets (`include_str!`).
//! * [`sources`]: inputs from the local bus (the `viewer` service) or from Zenoh
//!   (`hipponav view --connect`).
//! * [`playback`]: a recording played onto the page with pause and seek
//!   (`hipponav view --file`).
pub mod http;
pub mod hub;
pub mod model;
pub mod playback;
pub mod sources;

pub use http::Server;
pub use hub::Hub;
pub use model::{GridInfo, Input, View};

/// Default page address: loopback only.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8080";
/// Default interval of the spike batches pushed to the pages, ms.
pub const DEFAULT_BATCH_MS: u64 = 100;
