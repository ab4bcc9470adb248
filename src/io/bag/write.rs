//! [`EstimateBag`]: the estimates as an MCAP file (ROS 2 profile, CDR messages with their
//! `ros2msg` schemas), so that Foxglove or PlotJuggler plot them beside the recording.

use super::msgs::{
    encode, joint_state_definition, wrench_stamped_definition, Header, JointState, Time, Vector3,
    Wrench, WrenchStamped, JOINT_STATE, WRENCH_STAMPED,
};
use super::BagError;
use std::collections::BTreeMap;
use std::io::Cursor;

/// Topic of the force (and torque) at the frame: `geometry_msgs/msg/WrenchStamped`.
pub const WRENCH_TOPIC: &str = "/sensorless/wrench";
/// Topic of the residual τ̂_ext: `sensor_msgs/msg/JointState`, one effort per coordinate.
pub const EXTERNAL_TORQUE_TOPIC: &str = "/sensorless/tau_ext";

/// An MCAP file being written in memory: one [`WrenchStamped`] on [`WRENCH_TOPIC`] and one
/// [`JointState`] on [`EXTERNAL_TORQUE_TOPIC`] per estimate, both stamped with its `t`.
///
/// The wrench is the one acting on the robot at the frame's origin, **in the frame's axes**
/// (`header.frame_id` = the frame, as ROS reads a WrenchStamped); the caller rotates it there.
pub struct EstimateBag {
    file: String,
    writer: mcap::Writer<Cursor<Vec<u8>>>,
    wrench_channel: u16,
    tau_channel: u16,
    sequence: u32,
    wrench: WrenchStamped,
    tau: JointState,
}

impl std::fmt::Debug for EstimateBag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EstimateBag")
            .field("file", &self.file)
            .field("messages", &(2 * self.sequence))
            .finish()
    }
}

impl EstimateBag {
    /// Starts the file `file` (named in errors; written by the caller from
    /// [`EstimateBag::finish`]'s bytes) for the force frame `frame` and the coordinates
    /// `joints`.
    ///
    /// # Errors
    /// [`BagError::Write`] if the MCAP writer refuses.
    pub fn new<S: AsRef<str>>(file: &str, frame: &str, joints: &[S]) -> Result<Self, BagError> {
        let bad = |e: mcap::McapError| BagError::Write {
            file: file.to_string(),
            reason: e.to_string(),
        };
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .create(Cursor::new(Vec::new()))
            .map_err(bad)?;
        let no_metadata = BTreeMap::new();
        let wrench_schema = writer
            .add_schema(
                WRENCH_STAMPED,
                "ros2msg",
                wrench_stamped_definition().as_bytes(),
            )
            .map_err(bad)?;
        let tau_schema = writer
            .add_schema(JOINT_STATE, "ros2msg", joint_state_definition().as_bytes())
            .map_err(bad)?;
        let wrench_channel = writer
            .add_channel(wrench_schema, WRENCH_TOPIC, "cdr", &no_metadata)
            .map_err(bad)?;
        let tau_channel = writer
            .add_channel(tau_schema, EXTERNAL_TORQUE_TOPIC, "cdr", &no_metadata)
            .map_err(bad)?;
        Ok(Self {
            file: file.to_string(),
            writer,
            wrench_channel,
            tau_channel,
            sequence: 0,
            wrench: WrenchStamped {
                header: Header {
                    stamp: Time::default(),
                    frame_id: frame.to_string(),
                },
                wrench: Wrench::default(),
            },
            tau: JointState {
                name: joints.iter().map(|j| j.as_ref().to_string()).collect(),
                ..Default::default()
            },
        })
    }

    /// Writes the estimate at `t` (s): `force` and `torque` at the frame in its axes, and the
    /// residual `tau_ext` (coordinate order).
    ///
    /// # Errors
    /// [`BagError::Write`].
    pub fn write(
        &mut self,
        t: f64,
        force: [f64; 3],
        torque: [f64; 3],
        tau_ext: &[f64],
    ) -> Result<(), BagError> {
        let stamp = Time::from_seconds(t);
        let log_time = u64::try_from(stamp.nanos()).unwrap_or(0);
        let v = |a: [f64; 3]| Vector3 {
            x: a[0],
            y: a[1],
            z: a[2],
        };
        self.wrench.header.stamp = stamp;
        self.wrench.wrench = Wrench {
            force: v(force),
            torque: v(torque),
        };
        self.tau.header.stamp = stamp;
        self.tau.effort.clear();
        self.tau.effort.extend_from_slice(tau_ext);
        let file = &self.file;
        let bad = |e: String| BagError::Write {
            file: file.clone(),
            reason: e,
        };
        let wrench = encode(&self.wrench).map_err(bad)?;
        let tau = encode(&self.tau).map_err(bad)?;
        for (channel_id, data) in [(self.wrench_channel, wrench), (self.tau_channel, tau)] {
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time,
                publish_time: log_time,
            };
            self.writer
                .write_to_known_channel(&header, &data)
                .map_err(|e| bad(e.to_string()))?;
        }
        self.sequence = self.sequence.wrapping_add(1);
        Ok(())
    }

    /// Ends the file (summary, indexes) and returns its bytes.
    ///
    /// # Errors
    /// [`BagError::Write`].
    pub fn finish(mut self) -> Result<Vec<u8>, BagError> {
        let file = self.file.clone();
        self.writer.finish().map_err(|e| BagError::Write {
            file,
            reason: e.to_string(),
        })?;
        Ok(self.writer.into_inner().into_inner())
    }
}
