//! The simulated robot of the in-process run: robot-sim's grid robot
//! ([`robot::sim::SimRobot`]) as the controller's [`RobotIo`], so `hipponav run` and a
//! launch with robot-sim drive the same simulator. Like the firmware it scans right,
//! front, left of its body heading (docs/controller.md#step-1-sense).
use nav::{Heading, NavError, Reading, RobotIo};
use robot::sim::{SimConfig, SimRobot};
use vocab::World;

pub struct SimRobotIo(pub SimRobot);

impl SimRobotIo {
    /// On the world's start cell facing its heading; scans and moves take no time.
    pub fn new(world: &World) -> SimRobotIo {
        SimRobotIo(SimRobot::new(world.clone(), SimConfig::default()))
    }
}

impl RobotIo for SimRobotIo {
    fn scan(&mut self) -> Result<[Reading; 3], NavError> {
        Ok(self.0.scan())
    }
    fn step(&mut self, dir: Heading) -> Result<(), NavError> {
        self.0.step(dir).map_err(NavError::Robot)
    }
}
