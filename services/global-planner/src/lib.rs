//! global-planner: runs the navigation controller ([`nav::Controller`], docs/controller.md#navigation-controller)
//! against the spiking core, the robot and the map-store over the bus.
pub mod coreio;
pub mod mapsink;
pub mod peers;
pub mod planner;
pub mod robotio;
pub mod robotlog;
