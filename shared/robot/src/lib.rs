//! The original robot's UDP protocol (docs/protocols.md#robot-udp-protocol), link client, firmware emulator,
//! grid simulator, pose geometry, and the logic of the robot-link / robot-sim
//! services (kept here so it is testable in one process).
//!
//! * [`wire`]: the bytes on the wire, with typed decode errors.
//! * [`geometry`]: cell + heading ↔ metric pose, right/front/left cells by rotation.
//! * [`link`]: blocking UDP client for the physical robot (timeouts, retries, health).
//! * [`emu`]: firmware emulator (logic + UDP server), with quirks and fault injection.
//! * [`sim`]: a simulated grid robot (robot-sim).
//!
//! The grid world the emulator and simulator move in is `vocab::World`.
//! * [`service`]: seq-idempotent command handling shared by robot-link and robot-sim.
//! * [`client`]: the planner side of the robot topics (send a command, await its reply).
//! * [`journal`]: robot-link's record of what it did, read back by a restarted link.
//! * [`textlog`]: the line file format under it and the planner's robot log.
pub mod client;
pub mod emu;
pub mod geometry;
pub mod journal;
pub mod link;
pub mod service;
pub mod sim;
pub mod textlog;
pub mod wire;

pub use vocab::{Cell, Heading, Reading, World};
