//! ROS 2 over Zenoh, wire-compatible with `rmw_zenoh` (ROS 2 Jazzy and later), so
//! hipponav's map, pose, path and tf appear in a ROS 2 graph with no ROS install
//! and no bridge (docs/ros2.md).
//!
//! * [`msg`]: the standard message types hipponav publishes (`nav_msgs`,
//!   `geometry_msgs`, `tf2_msgs`, `std_msgs`), their DDS names and RIHS01 type hashes.
//! * [`names`]: ROS name validation, topic key expressions
//!   (`<domain>/<topic>/<dds type>/<RIHS01 hash>`), liveliness tokens
//!   (`@ros2_lv/...` with `NN` node and `MP` publisher entries), the QoS string.
//! * [`wire`]: CDR little-endian payloads (the `cdr` crate, with its 4-byte
//!   encapsulation header), the 33-byte per-sample attachment, publisher GIDs.
//! * [`node`]: a Zenoh session acting as one ROS 2 node with publishers; a
//!   TRANSIENT_LOCAL publisher is a zenoh-ext `AdvancedPublisher` with a cache, the
//!   same mechanism rmw_zenoh's own publishers use for late joiners.
pub mod msg;
pub mod names;
pub mod node;
pub mod wire;

/// Everything that can go wrong, each saying what and where.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    /// A configuration value (domain id, prefix, robot id, router) is not valid.
    #[error("{field}: {msg}")]
    Config { field: &'static str, msg: String },
    /// Encoding a message as CDR failed.
    #[error("encoding {what} as CDR: {msg}")]
    Cdr { what: &'static str, msg: String },
    /// A Zenoh operation failed.
    #[error("{what}: {msg}")]
    Zenoh { what: String, msg: String },
}

pub type Result<T> = std::result::Result<T, Ros2Error>;
