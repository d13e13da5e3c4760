//! Navigation: world files, the global-planner controller (SPEC §5), the memory sweep
//! (SPEC §6), result writers, and an in-process runner.
pub mod brain_io;
pub mod coding;
pub mod controller;
pub mod mock;
pub mod output;
pub mod record;
pub mod runner;
pub mod sim;
pub mod sweep;
pub mod world;

pub use controller::{
    Checkpoint, Config, Controller, CoreIo, NavError, Observer, Pop, Quirks, Reading, RobotIo,
    Sensing, Spike, Summary, Task, Timing,
};
pub use world::{Heading, World};
