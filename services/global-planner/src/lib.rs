//! global-planner: runs the navigation controller ([`nav::Controller`], SPEC §5)
//! against the spiking core, the robot and the map-store over the bus.
pub mod coreio;
pub mod mapsink;
pub mod peers;
pub mod planner;
pub mod robotio;
