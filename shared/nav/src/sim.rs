//! A simulated robot in a grid world.
use crate::controller::{NavError, Reading, RobotIo};
use vocab::{Cell, Heading, World};

pub struct SimRobot {
    world: World,
    pub pos: Cell,
    /// Body heading: the last move direction (initially the world's heading).
    pub heading: Heading,
    pub moves: u64,
}

impl SimRobot {
    pub fn new(world: &World) -> SimRobot {
        SimRobot {
            world: world.clone(),
            pos: world.start,
            heading: world.heading,
            moves: 0,
        }
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    fn read(&self, d: Heading) -> Reading {
        match self.world.neighbour(self.pos, d) {
            None => Reading::Wall,
            Some(q) if self.world.is_obstacle(q) => Reading::Obstacle,
            Some(_) => Reading::Free,
        }
    }
}

impl RobotIo for SimRobot {
    fn scan(&mut self, heading: Heading) -> Result<[Reading; 3], NavError> {
        let h = heading.code() as u32;
        let at = |c: u32| self.read(Heading::from_code(c % 4).expect("code < 4"));
        Ok([at(h + 3), at(h), at(h + 1)])
    }

    fn step(&mut self, dir: Heading) -> Result<(), NavError> {
        let p = self.world.pos(self.pos);
        let q = self.world.neighbour(self.pos, dir).ok_or_else(|| {
            NavError::Robot(format!("move {dir} from position {p} leaves the grid"))
        })?;
        if self.world.is_obstacle(q) {
            return Err(NavError::Robot(format!(
                "move {dir} from position {p} hits the obstacle at position {}",
                self.world.pos(q)
            )));
        }
        self.pos = q;
        self.heading = dir;
        self.moves += 1;
        Ok(())
    }
}
