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
/// Every length field is first checked against the bytes left in the message
/// ([`CdrLayout::walk`]): the `cdr` crate allocates (and zeroes) a string's claimed length
/// before it reads it, so a corrupt or hostile message claiming a 4 GB string would take 4 GB.
///
/// # Errors
/// The length field at fault (named by its field, e.g. `name[2]`), or the `cdr` crate's error,
/// as text.
pub fn decode<'de, T: Deserialize<'de> + CdrLayout>(data: &[u8]) -> Result<T, String> {
    T::walk(&mut LengthCheck::new(data)?)?;
    // the bound stops a corrupt length field from reading past the message
    cdr::deserialize_from(data, cdr::Bounded(data.len() as u64)).map_err(|e| e.to_string())
}

/// A message type's CDR wire layout, walked by [`decode`] before it allocates anything.
pub trait CdrLayout {
    /// Walks the fields in wire order, checking every length field against the bytes left.
    ///
    /// # Errors
    /// The field whose length (or fixed size) runs past the end of the message.
    fn walk(c: &mut LengthCheck<'_>) -> Result<(), String>;
}

/// A cursor over a CDR message that only checks sizes: alignment as the `cdr` crate reads it
/// (each primitive on a multiple of its size, counted from after the encapsulation header).
#[derive(Debug)]
pub struct LengthCheck<'a> {
    payload: &'a [u8],
    pos: usize,
    little_endian: bool,
}

impl<'a> LengthCheck<'a> {
    /// Reads the encapsulation header (its second byte odd: little-endian).
    ///
    /// # Errors
    /// A message shorter than the header.
    pub fn new(data: &'a [u8]) -> Result<Self, String> {
        if data.len() < 4 {
            return Err(format!(
                "{} bytes: shorter than the 4-byte CDR encapsulation header",
                data.len()
            ));
        }
        Ok(Self {
            payload: &data[4..],
            pos: 0,
            little_endian: data[1] & 1 == 1,
        })
    }

    fn left(&self) -> usize {
        self.payload.len().saturating_sub(self.pos)
    }

    fn take(&mut self, bytes: u64, align: usize, what: &str) -> Result<(), String> {
        let pad = (align - self.pos % align) % align;
        let need = bytes.saturating_add(pad as u64);
        if need > self.left() as u64 {
            return Err(format!(
                "field `{what}` needs {bytes} bytes but only {} are left in the message (a corrupt length field: refused before allocating it)",
                self.left().saturating_sub(pad)
            ));
        }
        self.pos += need as usize;
        Ok(())
    }

    fn length(&mut self, what: &str) -> Result<u64, String> {
        let at = self.pos + (4 - self.pos % 4) % 4;
        self.take(4, 4, &format!("{what} (its length)"))?;
        let b: [u8; 4] = self.payload[at..at + 4].try_into().unwrap_or_default();
        Ok(u64::from(if self.little_endian {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        }))
    }

    /// `bytes` of fixed-size fields aligned to `align` (a struct of primitives).
    ///
    /// # Errors
    /// Fewer bytes left than that.
    pub fn fixed(&mut self, bytes: u64, align: usize, what: &str) -> Result<(), String> {
        self.take(bytes, align, what)
    }

    /// A `string`: its length (counting the terminating NUL), then its bytes.
    ///
    /// # Errors
    /// A length running past the end of the message.
    pub fn string(&mut self, what: &str) -> Result<(), String> {
        let len = self.length(what)?;
        self.take(len, 1, what)
    }

    /// A `string[]`: its count, then each string.
    ///
    /// # Errors
    /// A count or a string length running past the end of the message.
    pub fn strings(&mut self, what: &str) -> Result<(), String> {
        let count = self.length(what)?;
        // each string takes at least its 4-byte length: a count beyond that is refused at once
        if count.saturating_mul(4) > self.left() as u64 {
            return Err(format!(
                "field `{what}` claims {count} strings but only {} bytes are left in the message (a corrupt length field: refused before allocating it)",
                self.left()
            ));
        }
        for k in 0..count {
            self.string(&format!("{what}[{k}]"))?;
        }
        Ok(())
    }

    /// A `float64[]`: its count, then the values (aligned to 8 when there are any).
    ///
    /// # Errors
    /// A count running past the end of the message.
    pub fn f64s(&mut self, what: &str) -> Result<(), String> {
        let count = self.length(what)?;
        if count == 0 {
            return Ok(());
        }
        self.take(count.saturating_mul(8), 8, what)
    }
}

impl CdrLayout for Header {
    fn walk(c: &mut LengthCheck<'_>) -> Result<(), String> {
        c.fixed(8, 4, "header.stamp")?;
        c.string("header.frame_id")
    }
}

impl CdrLayout for JointState {
    fn walk(c: &mut LengthCheck<'_>) -> Result<(), String> {
        Header::walk(c)?;
        c.strings("name")?;
        c.f64s("position")?;
        c.f64s("velocity")?;
        c.f64s("effort")
    }
}

impl CdrLayout for WrenchStamped {
    fn walk(c: &mut LengthCheck<'_>) -> Result<(), String> {
        Header::walk(c)?;
        c.fixed(48, 8, "wrench")
    }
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
        // the length check agrees with the crate on every prefix: none decodes, none passes
        for cut in 0..bytes.len() {
            let prefix = &bytes[..cut];
            let walked = LengthCheck::new(prefix).and_then(|mut c| JointState::walk(&mut c));
            assert!(
                walked.is_err(),
                "a message cut at {cut} bytes passed the walk"
            );
        }
        let w = WrenchStamped {
            header: m.header.clone(),
            wrench: Wrench {
                force: Vector3 {
                    x: 1.0,
                    y: -2.0,
                    z: 3.5,
                },
                torque: Vector3::default(),
            },
        };
        assert_eq!(decode::<WrenchStamped>(&encode(&w).unwrap()).unwrap(), w);
    }

    /// A length field claiming 4 GB is refused by the walk, naming the field, before the `cdr`
    /// crate would allocate it; in either byte order.
    #[test]
    fn a_huge_length_field_is_refused_naming_the_field() {
        let m = JointState {
            name: vec!["a".into(), "b".into()],
            position: vec![1.0, 2.0],
            ..JointState::default()
        };
        let good = encode(&m).unwrap();
        // payload: stamp 8, frame_id length 4 + "\0" 1, pad to 16, name count 4, name[0] length
        let at = 4 + 20;
        assert_eq!(
            &good[at..at + 4],
            &2u32.to_le_bytes(),
            "name[0] is 'a' + NUL"
        );
        let mut bad = good.clone();
        bad[at..at + 4].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
        let e = decode::<JointState>(&bad).unwrap_err();
        assert!(e.contains("`name[0]`") && e.contains("4294967280"), "{e}");
        // the name count, and the position count
        let mut bad = good.clone();
        bad[at - 4..at].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = decode::<JointState>(&bad).unwrap_err();
        assert!(
            e.contains("`name`") && e.contains("4294967295 strings"),
            "{e}"
        );
        // big-endian: the same message with its bytes swapped per field is read the same way
        let mut be = bad.clone();
        be[1] = 0;
        be[12..16].copy_from_slice(&1u32.to_be_bytes()); // frame_id: its NUL only
        be[at - 4..at].copy_from_slice(&2u32.to_be_bytes());
        be[at..at + 4].copy_from_slice(&0x7FFF_FFFFu32.to_be_bytes());
        let e = decode::<JointState>(&be).unwrap_err();
        assert!(e.contains("`name[0]`") && e.contains("2147483647"), "{e}");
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
