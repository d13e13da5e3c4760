//! The robot's UDP protocol byte for byte (docs/protocols.md#robot-udp-protocol).
//!
//! * host → robot (port 8888): one byte, `1` up, `2` left, `3` down, `4` right
//!   (allocentric moves: turn, then drive one 30 cm cell), `5` scan.
//! * robot → host (port 8889), only after a scan: three one-byte datagrams in the
//!   order right, front, left; `5` free, `6` obstacle.
//! * nothing is sent after a move; the host waits a fixed time (3.2 s).
//!
//! Anything else on the wire is a [`WireError`] naming the byte, the length or the
//! sender, never a panic.
use protocol::{Heading, Reading};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::time::Duration;

/// The robot's command port.
pub const ROBOT_PORT: u16 = 8888;
/// The host port the robot sends scan readings to.
pub const HOST_PORT: u16 = 8889;
/// The robot's address on its own access point.
pub const ROBOT_IP: IpAddr = IpAddr::V4(Ipv4Addr::new(192, 168, 4, 1));
/// The host's address on the robot's access point.
pub const HOST_IP: IpAddr = IpAddr::V4(Ipv4Addr::new(192, 168, 4, 2));
/// How long the original host waits for a move (turn + one cell).
pub const MOVE_TIME: Duration = Duration::from_millis(3200);
/// Readings per scan.
pub const READINGS: usize = 3;

pub fn default_robot_addr() -> SocketAddr {
    SocketAddr::new(ROBOT_IP, ROBOT_PORT)
}

/// A byte the host sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum HostByte {
    Up = 1,
    Left = 2,
    Down = 3,
    Right = 4,
    Scan = 5,
}

impl HostByte {
    pub const ALL: [HostByte; 5] = [
        HostByte::Up,
        HostByte::Left,
        HostByte::Down,
        HostByte::Right,
        HostByte::Scan,
    ];

    /// The move byte for an allocentric direction: the wire numbers directions in
    /// the same order as docs/controller.md#navigation-controller (up, left, down, right), one higher.
    pub fn of_direction(d: Heading) -> HostByte {
        match d {
            Heading::Up => HostByte::Up,
            Heading::Left => HostByte::Left,
            Heading::Down => HostByte::Down,
            Heading::Right => HostByte::Right,
        }
    }
    /// The direction of a move byte (`None` for scan).
    pub fn direction(self) -> Option<Heading> {
        match self {
            HostByte::Up => Some(Heading::Up),
            HostByte::Left => Some(Heading::Left),
            HostByte::Down => Some(Heading::Down),
            HostByte::Right => Some(Heading::Right),
            HostByte::Scan => None,
        }
    }
    pub fn byte(self) -> u8 {
        self as u8
    }
    pub fn encode(self) -> [u8; 1] {
        [self as u8]
    }
    pub fn from_byte(b: u8) -> Result<HostByte, WireError> {
        match b {
            1 => Ok(HostByte::Up),
            2 => Ok(HostByte::Left),
            3 => Ok(HostByte::Down),
            4 => Ok(HostByte::Right),
            5 => Ok(HostByte::Scan),
            _ => Err(WireError::UnknownByte {
                byte: b,
                expected: "a host command: 1 up, 2 left, 3 down, 4 right, 5 scan",
            }),
        }
    }
    /// Decode one received command datagram.
    pub fn decode(datagram: &[u8]) -> Result<HostByte, WireError> {
        match datagram {
            [b] => HostByte::from_byte(*b),
            _ => Err(WireError::WrongLength {
                len: datagram.len(),
            }),
        }
    }
}

/// One scan reading as the robot sends it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum SensorByte {
    Free = 5,
    Obstacle = 6,
}

impl SensorByte {
    pub fn byte(self) -> u8 {
        self as u8
    }
    pub fn encode(self) -> [u8; 1] {
        [self as u8]
    }
    pub fn from_byte(b: u8) -> Result<SensorByte, WireError> {
        match b {
            5 => Ok(SensorByte::Free),
            6 => Ok(SensorByte::Obstacle),
            _ => Err(WireError::UnknownByte {
                byte: b,
                expected: "a scan reading: 5 free, 6 obstacle",
            }),
        }
    }
    /// Decode one received reading datagram.
    pub fn decode(datagram: &[u8]) -> Result<SensorByte, WireError> {
        match datagram {
            [b] => SensorByte::from_byte(*b),
            _ => Err(WireError::WrongLength {
                len: datagram.len(),
            }),
        }
    }
    /// Decode a reading datagram and check that it came from the robot's IP. The
    /// robot's source port is not checked: the firmware's sending port is not part
    /// of the protocol.
    pub fn decode_from(
        datagram: &[u8],
        from: SocketAddr,
        robot_ip: Option<IpAddr>,
    ) -> Result<SensorByte, WireError> {
        if let Some(ip) = robot_ip {
            if from.ip() != ip {
                return Err(WireError::UnexpectedSource { from, expected: ip });
            }
        }
        SensorByte::decode(datagram)
    }
    pub fn reading(self) -> Reading {
        match self {
            SensorByte::Free => Reading::Free,
            SensorByte::Obstacle => Reading::Obstacle,
        }
    }
}

/// Something on the wire that is not the protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("datagram of {len} bytes: the robot protocol sends exactly one byte per datagram")]
    WrongLength { len: usize },
    #[error("unknown byte 0x{byte:02x} ({byte}): expected {expected}")]
    UnknownByte { byte: u8, expected: &'static str },
    #[error("datagram from {from}: expected the robot at {expected}")]
    UnexpectedSource { from: SocketAddr, expected: IpAddr },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_bytes_are_spec_values() {
        assert_eq!(HostByte::of_direction(Heading::Up).encode(), [1]);
        assert_eq!(HostByte::of_direction(Heading::Left).encode(), [2]);
        assert_eq!(HostByte::of_direction(Heading::Down).encode(), [3]);
        assert_eq!(HostByte::of_direction(Heading::Right).encode(), [4]);
        assert_eq!(HostByte::Scan.encode(), [5]);
        for b in HostByte::ALL {
            assert_eq!(HostByte::decode(&b.encode()), Ok(b));
            if let Some(d) = b.direction() {
                assert_eq!(HostByte::of_direction(d), b);
                assert_eq!(b.byte(), d.code() + 1);
            }
        }
    }

    #[test]
    fn sensor_bytes_are_spec_values() {
        assert_eq!(SensorByte::decode(&[5]), Ok(SensorByte::Free));
        assert_eq!(SensorByte::decode(&[6]), Ok(SensorByte::Obstacle));
        assert_eq!(SensorByte::Free.reading().code(), 5);
        assert_eq!(SensorByte::Obstacle.reading().code(), 6);
    }

    #[test]
    fn bad_datagrams_are_typed_errors() {
        assert_eq!(
            HostByte::decode(&[]),
            Err(WireError::WrongLength { len: 0 })
        );
        assert_eq!(
            HostByte::decode(&[1, 5]),
            Err(WireError::WrongLength { len: 2 })
        );
        let e = HostByte::decode(&[0]).unwrap_err();
        assert!(matches!(e, WireError::UnknownByte { byte: 0, .. }));
        assert!(e.to_string().contains("0x00"), "{e}");
        let e = SensorByte::decode(&[7]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown byte 0x07 (7): expected a scan reading: 5 free, 6 obstacle"
        );
        let from: SocketAddr = "10.0.0.9:4000".parse().unwrap();
        let e = SensorByte::decode_from(&[5], from, Some(ROBOT_IP)).unwrap_err();
        assert_eq!(
            e,
            WireError::UnexpectedSource {
                from,
                expected: ROBOT_IP
            }
        );
        assert_eq!(
            e.to_string(),
            "datagram from 10.0.0.9:4000: expected the robot at 192.168.4.1"
        );
        assert_eq!(
            SensorByte::decode_from(&[6], from, None),
            Ok(SensorByte::Obstacle)
        );
        let robot: SocketAddr = "192.168.4.1:1234".parse().unwrap();
        assert_eq!(
            SensorByte::decode_from(&[5], robot, Some(ROBOT_IP)),
            Ok(SensorByte::Free)
        );
    }
}
