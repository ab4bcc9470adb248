//! The ROS 2 messages a bag holds for us, as serde types for the `cdr` crate (the CDR encoding
//! rosbag2 stores), and their `ros2msg` definitions (what an MCAP schema carries, so that Foxglove
//! and PlotJuggler decode the messages we write).
//!
//! Field order is the wire order: CDR has no field names. The definitions are those of ROS 2
//! Humble (`sensor_msgs/msg/JointState`, `geometry_msgs/msg/WrenchStamped`, and the types they
//! embed), concatenated in the form `ros2 bag record` writes into an MCAP schema.

use serde::{Deserialize, Serialize};

/// `sensor_msgs/msg/JointState`.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
/// `geometry_msgs/msg/WrenchStamped`.
pub const WRENCH_STAMPED: &str = "geometry_msgs/msg/WrenchStamped";

const SEPARATOR: &str =
    "================================================================================\n";

const HEADER_DEFS: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const TIME_DEFS: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

/// The `ros2msg` schema text of `sensor_msgs/msg/JointState`.
pub fn joint_state_definition() -> String {
    format!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n{SEPARATOR}{HEADER_DEFS}{SEPARATOR}{TIME_DEFS}"
    )
}

/// The `ros2msg` schema text of `geometry_msgs/msg/WrenchStamped`.
pub fn wrench_stamped_definition() -> String {
    format!(
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n{SEPARATOR}{HEADER_DEFS}{SEPARATOR}{TIME_DEFS}{SEPARATOR}MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n{SEPARATOR}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    )
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second, in [0, 1e9).
    pub nanosec: u32,
}

impl Time {
    /// The stamp in nanoseconds.
    pub fn nanos(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// The stamp nearest `t` seconds (saturating outside the i32 range of seconds).
    pub fn from_seconds(t: f64) -> Self {
        let ns = (t * 1e9).round();
        let ns = ns.clamp(i32::MIN as f64 * 1e9, i32::MAX as f64 * 1e9) as i64;
        Self {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Time of the measurement.
    pub stamp: Time,
    /// Frame the data is expressed in.
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`: per named joint a position, velocity and effort (any of the
/// three arrays may be empty).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp and frame.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities (rad/s or m/s).
    pub velocity: Vec<f64>,
    /// Efforts (N m or N).
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wrench {
    /// Force (N).
    pub force: Vector3,
    /// Torque (N m).
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct WrenchStamped {
    /// Stamp and the frame whose axes the wrench is expressed in.
    pub header: Header,
    /// Force and torque.
    pub wrench: Wrench,
}

/// Decodes a CDR message (its 4-byte encapsulation header first, either byte order).
///
/// # Errors
/// The `cdr` crate's error, as text.
pub fn decode<'de, T: Deserialize<'de>>(data: &[u8]) -> Result<T, String> {
    // the bound stops a corrupt length field from reading past the message
    cdr::deserialize_from(data, cdr::Bounded(data.len() as u64)).map_err(|e| e.to_string())
}

/// Encodes a message as little-endian CDR with its encapsulation header (what ROS 2 writes).
///
/// # Errors
/// The `cdr` crate's error, as text.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, String> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_state_round_trips_through_cdr() {
        let m = JointState {
            header: Header {
                stamp: Time { sec: 3, nanosec: 5 },
                frame_id: "base".into(),
            },
            name: vec!["a".into(), "elbow".into()],
            position: vec![0.5, -1.25],
            velocity: vec![],
            effort: vec![1e-300, 7.0],
        };
        let bytes = encode(&m).unwrap();
        // little-endian CDR encapsulation, then the stamp's sec = 3
        assert_eq!(&bytes[..8], &[0, 1, 0, 0, 3, 0, 0, 0]);
        assert_eq!(decode::<JointState>(&bytes).unwrap(), m);
        // a truncated message is an error, not a panic
        assert!(decode::<JointState>(&bytes[..bytes.len() - 3]).is_err());
    }

    #[test]
    fn stamps_convert_both_ways() {
        let t = Time::from_seconds(1.001);
        assert_eq!((t.sec, t.nanosec), (1, 1_000_000));
        assert_eq!(t.nanos(), 1_001_000_000);
        let t = Time::from_seconds(-0.25);
        assert_eq!((t.sec, t.nanosec), (-1, 750_000_000));
        assert_eq!(t.nanos(), -250_000_000);
    }
}
