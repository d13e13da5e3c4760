//! Grid cell + heading ↔ metric 2-D pose, and the cells the sensor sees.
//!
//! Frames: the grid has x to the right and y *down* (row 0 on top, docs/model.md#sizes-and-coding).
//! The metric frame is the usual right-handed robotics frame: origin at the
//! centre of cell (0, 0), x along grid x, y *up* (so metric y = −grid y · 0.30 m),
//! θ counter-clockwise from +x. Headings are then θ = 0 right, π/2 up, π left,
//! −π/2 down, and the docs/controller.md#navigation-controller direction codes (0 up, 1 left, 2 down, 3 right)
//! are counter-clockwise quarter turns starting at up: θ = (code + 1)·π/2.
//!
//! Right / front / left are computed by rotating the heading by −90°, 0°, +90°
//! (not by a lookup table), so the geometry and the controller's (docs/controller.md) "d−1, d, d+1" agree by
//! construction and the tests check it.
use nalgebra::{Isometry2, Point2, UnitComplex, Vector2};
use protocol::{Heading, Pose};
use std::f64::consts::FRAC_PI_2;

/// Side of one grid cell (the robot drives one 30 cm cell per move).
pub const CELL_M: f64 = 0.30;

pub use vocab::Cell;

/// Heading angle θ of an allocentric direction in the metric frame.
pub fn heading_angle(d: Heading) -> f64 {
    let a = (d.code() as f64 + 1.0) * FRAC_PI_2;
    UnitComplex::new(a).angle() // normalised to (−π, π]
}

/// The direction nearest to an angle (any real θ).
pub fn direction_of_angle(theta: f64) -> Heading {
    let quarter = (theta / FRAC_PI_2).round() as i64; // 0 right, 1 up, 2 left, 3 down
    let code = (quarter - 1).rem_euclid(4) as u32;
    Heading::from_code(code).expect("rem_euclid(4) is a valid direction code")
}

/// Rotate a direction by `quarter_turns` × 90° counter-clockwise (negative = clockwise).
pub fn rotate(d: Heading, quarter_turns: i32) -> Heading {
    let r = UnitComplex::new(heading_angle(d)) * UnitComplex::new(quarter_turns as f64 * FRAC_PI_2);
    direction_of_angle(r.angle())
}

/// The grid step (dx, dy) of one move in direction `d` (y down), from the angle.
pub fn grid_delta(d: Heading) -> (i64, i64) {
    let v = UnitComplex::new(heading_angle(d)) * Vector2::x();
    (v.x.round() as i64, -(v.y.round() as i64))
}

/// The directions the three scan readings look at, in wire order: right, front, left.
pub fn sensor_directions(heading: Heading) -> [Heading; 3] {
    [rotate(heading, -1), heading, rotate(heading, 1)]
}

/// The cells the three scan readings describe, in wire order: right, front, left
/// (`None` left of or above the grid).
pub fn sensor_cells(c: Cell, heading: Heading) -> [Option<Cell>; 3] {
    sensor_directions(heading).map(|d| d.step(c))
}

/// Metric pose of a cell centre with a heading.
pub fn cell_pose(c: Cell, heading: Heading) -> Isometry2<f64> {
    Isometry2::new(
        Vector2::new(c.0 as f64 * CELL_M, -(c.1 as f64) * CELL_M),
        heading_angle(heading),
    )
}

/// The grid coordinates (signed: a pose may be off the grid) and heading nearest to
/// a metric pose.
pub fn pose_cell(p: &Isometry2<f64>) -> ((i64, i64), Heading) {
    let t = p.translation.vector;
    let cell = (
        (t.x / CELL_M).round() as i64,
        (-t.y / CELL_M).round() as i64,
    );
    (cell, direction_of_angle(p.rotation.angle()))
}

/// The metric position of a point given in cell units (for viewers).
pub fn cell_point(x: f64, y: f64) -> Point2<f64> {
    Point2::new(x * CELL_M, -y * CELL_M)
}

/// The `robot/pose` message for a cell and heading.
pub fn pose_msg(seq: u64, c: Cell, heading: Heading) -> Pose {
    let iso = cell_pose(c, heading);
    Pose {
        seq,
        cell_x: c.0 as i32,
        cell_y: c.1 as i32,
        heading: heading.code(),
        _pad: [0; 7],
        x: iso.translation.vector.x,
        y: iso.translation.vector.y,
        theta: iso.rotation.angle(),
    }
}

/// Decode a `robot/pose` message back to cell + heading (checks the codes).
pub fn pose_of_msg(p: &Pose) -> Result<(Cell, Heading), protocol::DecodeError> {
    let coord = |v: i32, field| {
        u32::try_from(v).map_err(|_| protocol::DecodeError {
            message: "Pose",
            field,
            value: v as u64,
            expected: "a cell coordinate >= 0",
        })
    };
    Ok((
        (coord(p.cell_x, "cell_x")?, coord(p.cell_y, "cell_y")?),
        p.heading()?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use Heading::*;

    #[test]
    fn deltas_match_the_grid_convention() {
        assert_eq!(grid_delta(Up), (0, -1));
        assert_eq!(grid_delta(Left), (-1, 0));
        assert_eq!(grid_delta(Down), (0, 1));
        assert_eq!(grid_delta(Right), (1, 0));
    }

    #[test]
    fn right_front_left_per_heading() {
        // Written out by hand: facing up your right is right, facing down it is left.
        assert_eq!(sensor_directions(Up), [Right, Up, Left]);
        assert_eq!(sensor_directions(Left), [Up, Left, Down]);
        assert_eq!(sensor_directions(Down), [Left, Down, Right]);
        assert_eq!(sensor_directions(Right), [Down, Right, Up]);
        // And they are the controller's (docs/controller.md) d−1, d, d+1 (mod 4).
        for d in Heading::ALL {
            let c = d.code() as i32;
            let want = [c - 1, c, c + 1].map(|k| d.turned(k - c));
            assert_eq!(sensor_directions(d), want);
            assert_eq!(grid_delta(d), d.delta(), "angle and code agree");
        }
        assert_eq!(
            sensor_cells((2, 0), Down),
            [Some((1, 0)), Some((2, 1)), Some((3, 0))]
        );
        assert_eq!(sensor_cells((0, 3), Up), [Some((1, 3)), Some((0, 2)), None]);
    }

    #[test]
    fn rotations_compose() {
        for d in Heading::ALL {
            assert_eq!(rotate(d, 0), d);
            assert_eq!(rotate(d, 4), d);
            assert_eq!(rotate(rotate(d, 1), -1), d);
            assert_eq!(rotate(d, 2).code(), (d.code() + 2) % 4);
            assert_eq!(
                rotate(d, 1).code(),
                (d.code() + 1) % 4,
                "ccw quarter turn = next code"
            );
            for k in -5..5 {
                assert_eq!(rotate(d, k), d.turned(k));
            }
        }
    }

    #[test]
    fn metric_pose_round_trip() {
        assert!((heading_angle(Right) - 0.0).abs() < 1e-12);
        assert!((heading_angle(Up) - FRAC_PI_2).abs() < 1e-12);
        assert!((heading_angle(Down) + FRAC_PI_2).abs() < 1e-12);
        for x in 0..7 {
            for y in 0..9 {
                for d in Heading::ALL {
                    let iso = cell_pose((x, y), d);
                    assert_eq!(pose_cell(&iso), ((x as i64, y as i64), d));
                    let m = pose_msg(7, (x, y), d);
                    assert_eq!(pose_of_msg(&m).unwrap(), ((x, y), d));
                    assert!((m.x - x as f64 * 0.3).abs() < 1e-12);
                    assert!((m.y + y as f64 * 0.3).abs() < 1e-12);
                }
            }
        }
        // Driving forward one cell in the metric frame lands on the grid neighbour.
        for d in Heading::ALL {
            let iso = cell_pose((2, 2), d);
            let ahead = iso * Point2::new(CELL_M, 0.0);
            let moved = Isometry2::new(ahead.coords, iso.rotation.angle());
            let n = d.step((2, 2)).unwrap();
            assert_eq!(pose_cell(&moved).0, (n.0 as i64, n.1 as i64));
        }
        let bad = Pose {
            heading: 9,
            ..Default::default()
        };
        assert!(pose_of_msg(&bad).is_err());
    }
}
