//! The words every hipponav crate shares, defined once.
//!
//! * [`Cell`]: a grid cell `(x, y)`, 0-based, y down; [`Heading`]: the four
//!   allocentric directions with their codes (0 up, 1 left, 2 down, 3 right).
//! * [`CellState`]: what the memory stores about a cell (the content neuron ids) with
//!   one name table; [`state`] holds the same codes as `u8` constants.
//! * [`Population`]: the populations a spike can come from, with their wire codes.
//! * [`Reading`]: one ultrasound reading, with the robot's codes.
//! * [`Layout`]: the grid → IL/OL neuron layout (cue bits, content and search
//!   neurons) and the host-side memory operations as spike lists.
//! * [`world`]: the TOML world-file format and its parser; [`events`]: its
//!   dynamic-world `[[events]]`.
//! * [`validate_robot_id`]: which robot ids are allowed.
//!
//! No transport, engine or I/O beyond reading a world file: any crate may depend on it.
pub mod events;
pub mod heading;
pub mod layout;
pub mod population;
pub mod reading;
pub mod state;
pub mod world;

pub use events::{Becomes, Event};
pub use heading::Heading;
pub use layout::Layout;
pub use population::Population;
pub use reading::Reading;
pub use state::CellState;
pub use world::{Grid, World, WorldError};

/// A grid cell (x, y), 0-based, y growing downwards. Position `p = y·W + x + 1`.
pub type Cell = (u32, u32);

/// Longest robot id.
pub const MAX_ROBOT_ID: usize = 32;

/// Robot ids become part of iceoryx2 service names and Zenoh keys: keep them to
/// characters valid in both.
pub fn validate_robot_id(id: &str) -> Result<(), String> {
    if id.is_empty() || id.len() > MAX_ROBOT_ID {
        return Err(format!(
            "robot id {id:?}: must be 1..={MAX_ROBOT_ID} characters"
        ));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(format!(
            "robot id {id:?}: character {c:?} not allowed (use a-z, A-Z, 0-9, '_', '-')"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_ids() {
        assert!(validate_robot_id("r1-a_b").is_ok());
        assert!(validate_robot_id("a/b").unwrap_err().contains("'/'"));
        assert!(validate_robot_id("").is_err());
        assert!(validate_robot_id(&"x".repeat(33)).is_err());
        assert!(validate_robot_id(&"x".repeat(32)).is_ok());
    }
}
