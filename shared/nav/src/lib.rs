//! Navigation: world files, the global-planner controller (docs/controller.md#navigation-controller), the memory sweep
//! (docs/model.md#memory-sweep), result writers and an in-process runner.
//!
//! * [`world`]: TOML world files (`launch/worlds/*.toml`), errors with line/column,
//!   [`World::generate`] for large deterministic grids.
//! * [`controller`]: [`Controller`] drives a [`CoreIo`] (injected spikes in, output
//!   spikes out, lockstep grants per operation) and a [`RobotIo`]. [`Observer`] sees
//!   spikes, map updates (`learn`), moves and iteration boundaries with a
//!   serde [`Checkpoint`]; [`Controller::resume`] continues from one. A multi-process
//!   planner implements `CoreIo` over the bus (inject → `core/inject`, `run_until(T)` →
//!   `core/grant` + wait for `core/reached(T)`), `RobotIo` over `robot/cmd` / `robot/reply`.
//! * [`coding`]: IL/OL neuron ids and memory operations (same as `brain::Layout`/`ops`).
//! * [`sweep`]: docs/model.md#memory-sweep decoding; [`brain_io::sweep`] runs it on a fresh brain.
//! * [`output`]: `final_map.txt`, `final_w.txt`, `out_*_spikes.txt` byte-compatible with
//!   the reference files; `summary.json`; `spikes.csv`; a text grid.
//! * [`mock::MockCore`]: an operation-level stand-in for the core (tests).
//! * [`runner::run_world`]: brain + controller + [`sim::SimRobot`] in one process.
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
