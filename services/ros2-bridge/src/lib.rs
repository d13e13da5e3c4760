//! The ROS 2 view of one robot (docs/ros2.md): the learned map as two
//! `nav_msgs/OccupancyGrid`s, the pose as `geometry_msgs/PoseStamped`, the path as
//! `nav_msgs/Path`, `map → <robot>/base_link` on `/tf`, the run status as
//! `std_msgs/String`, all in the rmw_zenoh wire format (the `ros2` crate).
//!
//! Frames: `map` is the robot's metric frame (docs/architecture.md, `robot::geometry`):
//! origin at the centre of cell (0, 0), x along grid x, y up (metric y = −grid
//! y · 0.30 m). The grid's row 0 (top of `final_map.txt`) is therefore the
//! *last* row of `OccupancyGrid.data` (ROS rows grow with y).
use protocol::{MapUpdate, Pose as RobotPose, ServiceState, Status};
use ros2::msg::*;
use ros2::names::{robot_topic, Durability, Qos};
use ros2::node::{Node, Publisher};
use vocab::CellState;

/// Side of a cell, metres (`robot::geometry::CELL_M`).
pub const CELL_M: f64 = 0.30;

/// `OccupancyGrid` value of a cell state on `/…/map` (docs/ros2.md "Value mapping"):
/// unexplored −1 (unknown), obstacle 100, dead end 50 (free but a dead end, shown
/// grey), every other explored state (free, step, crossroad, start, goal) 0.
pub fn occupancy(state: u8) -> i8 {
    match CellState::ALL.get(state as usize) {
        Some(CellState::Unexplored) | None => -1,
        Some(CellState::Obstacle) => 100,
        Some(CellState::DeadEnd) => 50,
        Some(_) => 0,
    }
}

/// The learned map: the world's initial map (start, goal) plus every map update,
/// the highest `seq` per cell winning (as in the map-store).
#[derive(Clone, Debug, PartialEq)]
pub struct MapModel {
    pub width: u32,
    pub height: u32,
    /// Row-major grid states, index = position − 1.
    pub states: Vec<u8>,
    seqs: Vec<Option<u64>>,
}

impl MapModel {
    pub fn new(world: &vocab::World) -> MapModel {
        let states = world.initial_map();
        MapModel {
            width: world.width,
            height: world.height,
            seqs: vec![None; states.len()],
            states,
        }
    }

    /// Applies an update; `Ok(true)` if the map changed, `Err` for a position or
    /// state that does not exist.
    pub fn apply(&mut self, u: &MapUpdate) -> Result<bool, String> {
        let n = self.states.len() as u32;
        if u.position == 0 || u.position > n || u.state as usize >= CellState::ALL.len() {
            return Err(format!(
                "map update seq {}: position {} (expected 1..={n}) state {} (expected 0..=7)",
                u.seq, u.position, u.state
            ));
        }
        let i = (u.position - 1) as usize;
        if self.seqs[i].is_some_and(|s| s >= u.seq) {
            return Ok(false);
        }
        self.seqs[i] = Some(u.seq);
        let changed = self.states[i] != u.state;
        self.states[i] = u.state;
        Ok(changed)
    }

    /// The grid in ROS order (row 0 = bottom = grid row H−1), values by `f`.
    pub fn grid(&self, stamp: Time, f: impl Fn(u8) -> i8) -> OccupancyGrid {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut data = Vec::with_capacity(w * h);
        for r in 0..h {
            let y = h - 1 - r;
            data.extend(self.states[y * w..(y + 1) * w].iter().map(|&s| f(s)));
        }
        let half = CELL_M / 2.0;
        OccupancyGrid {
            header: Header {
                stamp,
                frame_id: "map".into(),
            },
            info: MapMetaData {
                map_load_time: stamp,
                resolution: CELL_M as f32,
                width: self.width,
                height: self.height,
                origin: Pose {
                    position: Point {
                        x: -half,
                        y: -((h as f64 - 1.0) * CELL_M) - half,
                        z: 0.0,
                    },
                    orientation: Quaternion::from_yaw(0.0),
                },
            },
            data,
        }
    }
}

/// The ROS pose of a robot pose message (metric frame = `map`).
pub fn pose_stamped(p: &RobotPose, stamp: Time) -> PoseStamped {
    PoseStamped {
        header: Header {
            stamp,
            frame_id: "map".into(),
        },
        pose: Pose {
            position: Point {
                x: p.x,
                y: p.y,
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(p.theta),
        },
    }
}

/// The publishers of one robot.
pub struct RobotTopics {
    pub map: Publisher<OccupancyGrid>,
    pub map_states: Publisher<OccupancyGrid>,
    pub pose: Publisher<PoseStamped>,
    pub path: Publisher<Path>,
    pub tf: Publisher<TFMessage>,
    pub status: Publisher<StringMsg>,
    base_link: String,
    poses: Vec<PoseStamped>,
}

/// Depth of the volatile topics (what a default rclcpp publisher uses).
const DEPTH: usize = 10;

impl RobotTopics {
    /// Declares the publishers under `/<prefix>/<robot>/`. The maps are
    /// TRANSIENT_LOCAL depth 1 (a late viewer gets the current map); the rest volatile.
    pub fn declare(node: &mut Node, prefix: &str, robot: &str) -> ros2::Result<RobotTopics> {
        let latched = Qos {
            durability: Durability::TransientLocal,
            depth: 1,
        };
        let volatile = Qos {
            durability: Durability::Volatile,
            depth: DEPTH,
        };
        let t = |leaf| robot_topic(prefix, robot, leaf);
        Ok(RobotTopics {
            map: node.publisher(&t("map"), latched)?,
            map_states: node.publisher(&t("map_states"), latched)?,
            pose: node.publisher(&t("pose"), volatile)?,
            path: node.publisher(&t("path"), volatile)?,
            tf: node.publisher(
                "/tf",
                Qos {
                    depth: 100,
                    ..volatile
                },
            )?,
            status: node.publisher(&t("status"), volatile)?,
            base_link: format!("{robot}/base_link"),
            poses: Vec::new(),
        })
    }

    /// Every publisher's (data key, liveliness token), for logs and tests.
    pub fn keys(&self) -> Vec<(&str, &str)> {
        vec![
            (self.map.key(), self.map.token()),
            (self.map_states.key(), self.map_states.token()),
            (self.pose.key(), self.pose.token()),
            (self.path.key(), self.path.token()),
            (self.tf.key(), self.tf.token()),
            (self.status.key(), self.status.token()),
        ]
    }

    /// Publishes both grids of the map.
    pub fn publish_map(&self, m: &MapModel, stamp: Time) -> ros2::Result<()> {
        self.map.publish(&m.grid(stamp, occupancy))?;
        self.map_states.publish(&m.grid(stamp, |s| s as i8))
    }

    /// Publishes pose, the path so far and the transform.
    pub fn publish_pose(&mut self, p: &RobotPose, stamp: Time) -> ros2::Result<()> {
        let ps = pose_stamped(p, stamp);
        self.pose.publish(&ps)?;
        self.poses.push(ps.clone());
        self.path.publish(&Path {
            header: ps.header.clone(),
            poses: self.poses.clone(),
        })?;
        let o = ps.pose.orientation;
        self.tf.publish(&TFMessage {
            transforms: vec![TransformStamped {
                header: ps.header.clone(),
                child_frame_id: self.base_link.clone(),
                transform: Transform {
                    translation: Vector3 {
                        x: ps.pose.position.x,
                        y: ps.pose.position.y,
                        z: 0.0,
                    },
                    rotation: o,
                },
            }],
        })
    }

    /// Publishes a service's status line (`<service> <state>[: detail]`);
    /// heartbeats are not published.
    pub fn publish_status(&self, s: &Status) -> ros2::Result<bool> {
        let detail = s.detail.as_str();
        if detail == bus::heartbeat::DETAIL {
            return Ok(false);
        }
        let state = match s.state() {
            Ok(st) => format!("{st:?}").to_lowercase(),
            Err(_) => format!("state {}", s.state),
        };
        let mut data = format!("{} {state}", s.service.as_str());
        if !detail.is_empty() {
            data.push_str(": ");
            data.push_str(&detail);
        }
        self.status.publish(&StringMsg { data })?;
        Ok(true)
    }
}

/// Is this the final state of a service (for the stats)?
pub fn is_final(s: &Status) -> bool {
    matches!(s.state(), Ok(ServiceState::Done | ServiceState::Failed))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> vocab::World {
        vocab::World::parse_grid("S.#\n..G\n", "t.toml").unwrap()
    }

    #[test]
    fn value_mapping() {
        let want = [-1, 0, 0, 0, 0, 0, 100, 50];
        for (s, w) in want.iter().enumerate() {
            assert_eq!(occupancy(s as u8), *w, "state {s}");
        }
        assert_eq!(occupancy(9), -1);
    }

    #[test]
    fn grid_rows_are_flipped_and_origin_is_the_lower_left_corner() {
        let mut m = MapModel::new(&world());
        let up = |seq, position, state| MapUpdate {
            seq,
            tick: 0,
            position,
            state,
            _pad: [0; 3],
        };
        assert_eq!(m.apply(&up(1, 3, 6)), Ok(true));
        // An older seq for the same cell loses.
        assert_eq!(m.apply(&up(0, 3, 5)), Ok(false));
        assert!(m.apply(&up(2, 7, 5)).is_err());
        let g = m.grid(Time::default(), occupancy);
        // grid row 1 (bottom) first: `..G`, then row 0: `S.#`.
        assert_eq!(g.data, vec![-1, -1, 0, 0, -1, 100]);
        assert_eq!((g.info.width, g.info.height), (3, 2));
        // Cell (0, 1) centre is at metric (0, -0.3): the origin is half a cell below/left.
        assert!((g.info.origin.position.x + 0.15).abs() < 1e-12);
        assert!((g.info.origin.position.y + 0.45).abs() < 1e-12);
    }
}
