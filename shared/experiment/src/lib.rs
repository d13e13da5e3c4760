//! One navigation experiment in one process, and the pieces that need the engine:
//!
//! * [`core::BrainCore`]: the spiking core (`brain`) as the controller's `CoreIo`;
//!   [`core::sweep`]: the memory sweep (docs/model.md#memory-sweep) on a fresh brain.
//! * [`runner::run_world`]: brain + controller + simulated robot, then the sweep.
//!
//! `nav` (the controller) knows only the vocabulary; this crate joins it to `brain`.
pub mod core;
pub mod outputs;
pub mod runner;

pub use brain::Decoder;
pub use runner::{run_world, ClockMode, RunOptions, RunResult};
