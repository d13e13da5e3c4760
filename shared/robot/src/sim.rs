//! A simulated grid robot (robot-sim): exact sensing, instant or delayed moves.
//!
//! Unlike the physical robot it knows the grid: a reading outside the grid is
//! `Reading::Wall`, and a move into an obstacle or the wall is refused (the
//! robot stays; the command gets an error) instead of crashing into it.
//!
//! Dynamic worlds (docs/wavefront.md#dynamic-worlds): the world's `[[events]]` are
//! applied by scan count: an event of iteration N is in effect from the N-th scan on
//! (the controller scans once per iteration, either planner).
use crate::geometry;
use std::time::Duration;
use vocab::{Cell, Heading, Reading, World};

#[derive(Clone, Debug, Default)]
pub struct SimConfig {
    /// Real-time mode: how long a move takes (0 = instant, lockstep).
    pub move_delay: Duration,
    /// Real-time mode: how long a scan takes.
    pub scan_delay: Duration,
}

pub struct SimRobot {
    world: World,
    /// The world before any event: a rewind rebuilds `world` from it.
    initial: World,
    cell: Cell,
    heading: Heading,
    cfg: SimConfig,
    pub moves: u64,
    pub scans: u64,
    /// Index of the next world event not yet applied (events are sorted by iteration).
    next_event: usize,
}

impl SimRobot {
    /// On the world's start cell, facing the world's heading.
    pub fn new(world: World, cfg: SimConfig) -> SimRobot {
        SimRobot {
            cell: world.start,
            heading: world.heading,
            initial: world.clone(),
            world,
            cfg,
            moves: 0,
            scans: 0,
            next_event: 0,
        }
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    pub fn pose(&self) -> (Cell, Heading) {
        (self.cell, self.heading)
    }

    /// Right, front, left of the current heading.
    pub fn scan(&mut self) -> [Reading; 3] {
        self.scans += 1;
        while let Some(e) = self.world.events.get(self.next_event).copied() {
            if e.iteration > self.scans {
                break;
            }
            tracing::info!(iteration = e.iteration, cell = ?e.cell, becomes = e.becomes.name(), "world event");
            self.world.apply(&e);
            self.next_event += 1;
        }
        if !self.cfg.scan_delay.is_zero() {
            std::thread::sleep(self.cfg.scan_delay);
        }
        geometry::sensor_directions(self.heading).map(|d| self.world.sight(self.cell, d))
    }

    /// Turn to `d` and drive one cell. Refused (robot unchanged) into an obstacle or the wall.
    pub fn step(&mut self, d: Heading) -> Result<(), String> {
        let what = match self.world.sight(self.cell, d) {
            Reading::Free => None,
            Reading::Wall => Some("the wall".to_string()),
            _ => Some(format!(
                "an obstacle at {:?}",
                self.world.neighbour(self.cell, d).unwrap_or(self.cell)
            )),
        };
        if let Some(what) = what {
            return Err(format!(
                "move {} from cell {:?} (position {}) blocked by {what}",
                d.name(),
                self.cell,
                self.world.pos(self.cell),
            ));
        }
        let to = self
            .world
            .neighbour(self.cell, d)
            .expect("a free reading is in the grid");
        if !self.cfg.move_delay.is_zero() {
            std::thread::sleep(self.cfg.move_delay);
        }
        self.cell = to;
        self.heading = d;
        self.moves += 1;
        Ok(())
    }

    /// Put the robot on a free cell with a heading, `scans` scans into the run: the
    /// world is brought back (or forward) to that count, as if those scans had
    /// been made, so a rewound or restarted simulator sees the events again at
    /// the same iterations. Refused (robot and world unchanged) onto an obstacle
    /// or outside the grid.
    pub fn reset(&mut self, cell: Cell, heading: Heading, scans: u64) -> Result<(), String> {
        let mut world = self.initial.clone();
        let due = self
            .initial
            .events
            .iter()
            .take_while(|e| e.iteration <= scans);
        let mut next_event = 0;
        for e in due {
            world.apply(e);
            next_event += 1;
        }
        let what = if !world.grid().contains(cell) {
            "outside"
        } else if world.is_obstacle(cell) {
            "an obstacle"
        } else {
            self.next_event = next_event;
            self.world = world;
            self.scans = scans;
            self.cell = cell;
            self.heading = heading;
            return Ok(());
        };
        Err(format!(
            "reset to cell {cell:?}: it is {what}, not a free cell of the {}×{} grid",
            self.world.width, self.world.height
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_reads_walls_and_refuses_bad_moves() {
        let w = World::parse("grid = \"\"\"\n..S.\n....\n..#.\nG...\n\"\"\"", "d", "d").unwrap();
        let mut s = SimRobot::new(w, SimConfig::default());
        // (2,0) facing down: right (1,0), front (2,1), left (3,0).
        assert_eq!(s.scan(), [Reading::Free; 3]);
        s.step(Heading::Down).unwrap();
        assert_eq!(s.scan(), [Reading::Free, Reading::Obstacle, Reading::Free]);
        let e = s.step(Heading::Down).unwrap_err();
        assert!(e.contains("blocked by an obstacle at (2, 2)"), "{e}");
        s.step(Heading::Right).unwrap();
        assert_eq!(s.scan(), [Reading::Free, Reading::Wall, Reading::Free]);
        assert!(s.step(Heading::Right).unwrap_err().contains("the wall"));
        assert_eq!(s.pose(), ((3, 1), Heading::Right));
        assert!(s.reset((2, 2), Heading::Up, 0).is_err());
        s.reset((0, 0), Heading::Up, 0).unwrap();
        assert_eq!(s.scan(), [Reading::Free, Reading::Wall, Reading::Wall]);
    }

    #[test]
    fn events_apply_from_their_scan_on() {
        let w = World::parse(
            "grid = \"\"\"\nS..\n...\n..G\n\"\"\"\n[[events]]\niteration = 2\ncell = [0, 1]\nbecomes = \"obstacle\"\n[[events]]\niteration = 3\ncell = [0, 1]\nbecomes = \"free\"\n",
            "e",
            "e",
        )
        .unwrap();
        let mut s = SimRobot::new(w, SimConfig::default());
        // (0,0) facing down: right (−1,0) wall, front (0,1), left (1,0).
        assert_eq!(s.scan()[1], Reading::Free);
        assert_eq!(s.scan()[1], Reading::Obstacle);
        assert!(
            s.step(Heading::Down).is_err(),
            "moves see the changed world too"
        );
        assert_eq!(s.scan()[1], Reading::Free);
        s.step(Heading::Down).unwrap();
    }

    #[test]
    fn a_reset_brings_the_world_events_back_to_its_scan_count() {
        let w = World::parse(
            "grid = \"\"\"\nS..\n...\n..G\n\"\"\"\n[[events]]\niteration = 2\ncell = [0, 1]\nbecomes = \"obstacle\"\n[[events]]\niteration = 4\ncell = [0, 1]\nbecomes = \"free\"\n",
            "e",
            "e",
        )
        .unwrap();
        let front = |s: &mut SimRobot| s.scan()[1];
        let mut s = SimRobot::new(w.clone(), SimConfig::default());
        let undisturbed: Vec<Reading> = (0..5).map(|_| front(&mut s)).collect();
        use Reading::{Free, Obstacle};
        assert_eq!(undisturbed, [Free, Obstacle, Obstacle, Free, Free]);
        // Rewound after 1 scan (the world had changed twice since): scans 2..5 again.
        s.reset((0, 0), Heading::Down, 1).unwrap();
        assert_eq!((s.scans, s.world().is_obstacle((0, 1))), (1, false));
        let again: Vec<Reading> = (0..4).map(|_| front(&mut s)).collect();
        assert_eq!(again, undisturbed[1..]);
        // A restarted simulator told it is 2 scans in: the event of scan 2 is in effect.
        let mut fresh = SimRobot::new(w, SimConfig::default());
        fresh.reset((0, 0), Heading::Down, 2).unwrap();
        assert!(fresh.world().is_obstacle((0, 1)));
        assert_eq!(front(&mut fresh), Obstacle);
        assert_eq!(front(&mut fresh), Free);
        // Onto a cell that is an obstacle at that count: refused, nothing changed.
        let e = fresh.reset((0, 1), Heading::Down, 2).unwrap_err();
        assert!(e.contains("an obstacle"), "{e}");
        assert_eq!((fresh.scans, fresh.pose().0), (4, (0, 0)));
    }
}
