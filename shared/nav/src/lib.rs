//! Navigation: the global-planner controller (docs/controller.md#navigation-controller), the memory-sweep decoding
//! (docs/model.md#memory-sweep) and the result writers. No engine, no transport: the spiking core and the
//! robot are traits ([`CoreIo`], [`RobotIo`]); `experiment` runs the controller on the
//! in-process brain, `global-planner` over the bus.
//!
//! World files, cells, headings, cell states and the cue-bit layout are the
//! `vocab` crate's.
//!
//! * [`controller`]: [`Controller`] drives a [`CoreIo`] (injected spikes in, output
//!   spikes out, lockstep grants per operation) and a [`RobotIo`]. [`Observer`] sees
//!   spikes, map updates (`learn`), moves and iteration boundaries with a
//!   serde [`Checkpoint`]; [`Controller::resume`] continues from one. A multi-process
//!   planner implements `CoreIo` over the bus (inject → `core/inject`, `run_until(T)` →
//!   `core/grant` + wait for `core/reached(T)`), `RobotIo` over `robot/cmd` / `robot/reply`.
//! * [`sweep`]: docs/model.md#memory-sweep sweep over any `CoreIo` and its decoding.
//! * [`realtime::Realtime`]: wall-clock pacing of a `CoreIo` (real-time mode).
//! * [`output`]: `final_map.txt`, `final_w.txt`, `out_*_spikes.txt` byte-compatible with
//!   the reference files; `summary.json`; `spikes.csv`; a text grid.
//! * [`mock::MockCore`]: an operation-level stand-in for the core (tests).
pub mod controller;
pub mod mock;
pub mod output;
pub mod realtime;
pub mod record;
pub mod sweep;

pub use controller::{
    scan_by_direction, spikes_of, Checkpoint, Config, Controller, CoreIo, NavError, Observer,
    Planner, Population, Quirks, Reading, RobotIo, Sensing, Spike, Summary, Task, Timing, Wave,
    WaveIo,
};
pub use vocab::{Cell, Heading, World};
