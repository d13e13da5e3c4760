//! One navigation experiment in one process, and the pieces that need the engine:
//!
//! * [`core::BrainCore`]: the spiking core (`brain`) as the controller's `CoreIo`;
//!   [`core::sweep`]: the memory sweep (docs/model.md#memory-sweep) on a fresh brain.
//! * [`runner::run_world`]: brain + controller + simulated robot, then the sweep.
//! * [`wave::BrainWave`]: the spiking wavefront network as the wavefront planner's
//!   `WaveIo`; [`wave::load_memory`]: a learned memory for `--memory`.
//! * [`robot::SimRobotIo`]: robot-sim's grid robot (`robot::sim`) as the controller's
//!   `RobotIo`: the one simulated robot, in process as over the bus.
//! * [`fleet`]: several robots' memories merged into one joint spiking memory.
//!
//! `nav` (the controller) knows only the vocabulary; this crate joins it to `brain`
//! and `robot`.
pub mod core;
pub mod fleet;
pub mod outputs;
pub mod robot;
pub mod runner;
pub mod wave;

pub use brain::Decoder;
pub use robot::SimRobotIo;
pub use runner::{run_world, ClockMode, RunOptions, RunResult};
