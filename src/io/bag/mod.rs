//! ROS 2 bags (rosbag2) as joint logs, and the estimate written back as a bag.
//!
//! Entry points: [`BagLog::open`] reads the `sensor_msgs/msg/JointState` messages of a topic
//! from an MCAP file, a sqlite3 `.db3` file, or a bag folder (`metadata.yaml` beside its `.mcap`
//! or `.db3` files), into the same [`Sample`]s a CSV joint log gives; [`EstimateBag`] writes
//! the estimates as `geometry_msgs/msg/WrenchStamped` and `sensor_msgs/msg/JointState` into an
//! MCAP file that Foxglove and PlotJuggler open.
//!
//! # Reading a JointState topic
//! - Joints are matched **by name**, in any order; names the model does not have (a gripper, a
//!   mobile base) are ignored; a model joint missing from a message is an error.
//! - `position` and `effort` are required for every model joint; `velocity` too, or absent
//!   (empty) in every message, in which case q̇ is differentiated from q exactly as for a CSV log
//!   without `dq.` columns.
//! - Time: each message's header stamp; when the first message's stamp is zero (a publisher
//!   that does not stamp), the receive (log) time of every message. Either way `t` = stamp in
//!   ns / 1e9, rounded once (so a bag equals the CSV whose `t` is that stamp in s). Times must
//!   increase strictly in receive order.
//! - Messages are taken in receive-time order; errors name the file, the topic and the message
//!   (1-based, in that order).

mod msgs;
mod storage;
mod write;

pub use msgs::{
    decode, encode, joint_state_definition, wrench_stamped_definition, CdrLayout, Header,
    JointState, LengthCheck, Time, Vector3, Wrench, WrenchStamped, JOINT_STATE, WRENCH_STAMPED,
};
pub use storage::{sniff, Storage, TopicInfo};
pub use write::{EstimateBag, EXTERNAL_TORQUE_TOPIC, WRENCH_TOPIC};

use crate::io::joint_log::Sample;
use std::path::Path;
use thiserror::Error;

/// The topic read when none is given.
pub const DEFAULT_TOPIC: &str = "/joint_states";

/// Why a bag could not be read (or written). Every variant names the file; those about a
/// message name the topic and the message's index (1-based, in receive-time order).
#[derive(Debug, Error)]
pub enum BagError {
    /// The file could not be opened, read or written.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Not a bag at all.
    #[error("{file}: not a ROS 2 bag: {reason}")]
    NotABag {
        /// The file or folder.
        file: String,
        /// Why.
        reason: String,
    },
    /// The MCAP or SQLite layer refused the file.
    #[error("{file}: {reason}")]
    Storage {
        /// The file.
        file: String,
        /// What the storage library said.
        reason: String,
    },
    /// The topic is not in the bag.
    #[error("{file}: no topic '{topic}' in the bag; its sensor_msgs/msg/JointState topics: {found} (choose one with --topic)")]
    NoTopic {
        /// The bag.
        file: String,
        /// The topic asked for.
        topic: String,
        /// The JointState topics found, comma-separated, or a note that there are none.
        found: String,
    },
    /// A message on the topic is of another type, or not CDR.
    #[error("{file}: topic '{topic}', message {index}: type '{found}' (encoding '{encoding}'), expected sensor_msgs/msg/JointState in cdr")]
    WrongType {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
        /// 1-based message index.
        index: usize,
        /// The type found.
        found: String,
        /// The serialization format found.
        encoding: String,
    },
    /// The topic has no message.
    #[error("{file}: topic '{topic}' has no messages")]
    NoMessages {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
    },
    /// A message that does not decode as a JointState, or whose arrays do not fit its names.
    #[error("{file}: topic '{topic}', message {index}: {reason}")]
    BadMessage {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
        /// 1-based message index.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// A model joint that the message does not name.
    #[error("{file}: topic '{topic}', message {index}: no joint '{joint}' among its names {names_and_joints}")]
    MissingJoint {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
        /// 1-based message index.
        index: usize,
        /// The model joint missing.
        joint: String,
        /// `[<the message's names>]; the model's joints: <the coordinates>`.
        names_and_joints: String,
    },
    /// Velocities in some messages and not in others.
    #[error("{file}: topic '{topic}', message {index}: no velocity although message {first} has them: give velocity in every message or in none (then it is differentiated from position)")]
    PartialVelocity {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
        /// 1-based index of the message without velocities.
        index: usize,
        /// 1-based index of a message with velocities.
        first: usize,
    },
    /// A NaN or infinite value.
    #[error("{file}: topic '{topic}', message {index}: {field} of joint '{joint}' is {value}, expected a finite number")]
    NonFinite {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
        /// 1-based message index.
        index: usize,
        /// `position`, `velocity` or `effort`.
        field: &'static str,
        /// The joint.
        joint: String,
        /// The value.
        value: f64,
    },
    /// A stamp missing after stamped messages.
    #[error("{file}: topic '{topic}', message {index}: header stamp is zero although the first message is stamped (stamps are used when the first message has one)")]
    MissingStamp {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
        /// 1-based message index.
        index: usize,
    },
    /// A time that does not increase strictly.
    #[error("{file}: topic '{topic}', message {index}: {source_name} {current} s is not after message {previous_index}'s {previous} s (times must increase strictly in receive order)")]
    TimeNotIncreasing {
        /// The bag.
        file: String,
        /// The topic.
        topic: String,
        /// 1-based message index.
        index: usize,
        /// 1-based index of the message before.
        previous_index: usize,
        /// `header stamp` or `receive time`.
        source_name: &'static str,
        /// Time of the message before, s.
        previous: f64,
        /// Time of this message, s.
        current: f64,
    },
    /// An option that applies to CSV logs only.
    #[error("{file}: {option} applies to CSV logs; a bag's JointState is matched by joint name and its stamps are in ns")]
    CsvOnlyOption {
        /// The bag.
        file: String,
        /// The option, e.g. `--columns`.
        option: &'static str,
    },
    /// Writing the output bag failed.
    #[error("{file}: cannot write the MCAP output: {reason}")]
    Write {
        /// The output file.
        file: String,
        /// Why.
        reason: String,
    },
}

/// Where a bag is: a storage file or a bag folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BagKind {
    /// One `.mcap` or `.db3` file.
    File(Storage),
    /// A folder with `metadata.yaml`.
    Folder,
}

/// Whether `path` is a bag: a folder with `metadata.yaml`, or a file that starts with MCAP's or
/// SQLite's magic bytes (whatever its name), or one named `.mcap` / `.db3` (so that a broken
/// one is reported as a bag, not as a CSV).
pub fn bag_kind(path: &Path) -> Option<BagKind> {
    if path.is_dir() {
        return path
            .join("metadata.yaml")
            .is_file()
            .then_some(BagKind::Folder);
    }
    if let Some(s) = sniff(path) {
        return Some(BagKind::File(s));
    }
    match path.extension().and_then(|x| x.to_str()) {
        Some(x) if x.eq_ignore_ascii_case("mcap") => Some(BagKind::File(Storage::Mcap)),
        Some(x) if x.eq_ignore_ascii_case("db3") => Some(BagKind::File(Storage::Sqlite3)),
        _ => None,
    }
}

/// A JointState topic read into samples, handed out one by one like a CSV log's rows.
#[derive(Debug)]
pub struct BagLog {
    samples: Vec<Sample>,
    next: usize,
    has_dq: bool,
    time_source: &'static str,
}

impl BagLog {
    /// Reads `topic` (default [`DEFAULT_TOPIC`]) of the bag at `path` for the model coordinates
    /// `joints`.
    ///
    /// # Errors
    /// [`BagError`] naming the file, topic and message at fault.
    pub fn open<S: AsRef<str>>(
        path: &Path,
        kind: BagKind,
        topic: Option<&str>,
        joints: &[S],
    ) -> Result<Self, BagError> {
        let topic = topic.unwrap_or(DEFAULT_TOPIC);
        let contents = match kind {
            BagKind::Folder => storage::read_folder(path, topic)?,
            BagKind::File(s) => storage::read_file(path, s, topic)?,
        };
        convert(&path.display().to_string(), topic, &contents, joints)
    }

    /// Whether the messages carry velocities.
    pub fn has_dq(&self) -> bool {
        self.has_dq
    }

    /// Number of messages (rows).
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there is no message (never, once opened: an empty topic is an error).
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// `header stamp` or `receive time`: where `t` came from.
    pub fn time_source(&self) -> &'static str {
        self.time_source
    }

    /// Rows handed out so far.
    pub fn rows_read(&self) -> u64 {
        self.next as u64
    }

    /// The next row into `sample` (resized if needed): `false` at the end.
    pub fn next_into(&mut self, sample: &mut Sample) -> bool {
        let Some(s) = self.samples.get(self.next) else {
            return false;
        };
        self.next += 1;
        if sample.dof() != s.dof() {
            *sample = Sample::new(s.dof());
        }
        sample.t = s.t;
        sample.q.copy_from(&s.q);
        sample.tau.copy_from(&s.tau);
        sample.has_dq = s.has_dq;
        if s.has_dq {
            sample.dq.copy_from(&s.dq);
        }
        true
    }

    /// Every remaining row.
    pub fn read_all(mut self) -> Vec<Sample> {
        self.samples.split_off(self.next)
    }
}

/// Decodes the raw messages of one topic into samples of `joints`.
fn convert<S: AsRef<str>>(
    file: &str,
    topic: &str,
    contents: &storage::Contents,
    joints: &[S],
) -> Result<BagLog, BagError> {
    let joints: Vec<&str> = joints.iter().map(|j| j.as_ref()).collect();
    if contents.messages.is_empty() {
        if contents.topics.iter().any(|t| t.name == topic) {
            return Err(BagError::NoMessages {
                file: file.into(),
                topic: topic.into(),
            });
        }
        let found: Vec<&str> = contents
            .topics
            .iter()
            .filter(|t| t.msg_type == JOINT_STATE)
            .map(|t| t.name.as_str())
            .collect();
        let found = if found.is_empty() {
            let all: Vec<String> = contents
                .topics
                .iter()
                .map(|t| format!("{} ({})", t.name, t.msg_type))
                .collect();
            format!(
                "none (topics: {})",
                if all.is_empty() {
                    "none".to_string()
                } else {
                    all.join(", ")
                }
            )
        } else {
            found.join(", ")
        };
        return Err(BagError::NoTopic {
            file: file.into(),
            topic: topic.into(),
            found,
        });
    }
    let n = joints.len();
    let mut samples = Vec::with_capacity(contents.messages.len());
    // where each model joint sits in the message's arrays, kept while the names repeat
    let mut names: Vec<String> = Vec::new();
    let mut slots: Vec<usize> = vec![0; n];
    let mut use_stamps = true;
    let mut first_dq: Option<usize> = None;
    let mut prev_t: Option<(usize, f64, i64)> = None;
    for (k, raw) in contents.messages.iter().enumerate() {
        let index = k + 1;
        let bad = |reason: String| BagError::BadMessage {
            file: file.into(),
            topic: topic.into(),
            index,
            reason,
        };
        let ch = &contents.channels[raw.channel];
        if ch.msg_type != JOINT_STATE || !ch.encoding.eq_ignore_ascii_case("cdr") {
            return Err(BagError::WrongType {
                file: file.into(),
                topic: topic.into(),
                index,
                found: ch.msg_type.clone(),
                encoding: ch.encoding.clone(),
            });
        }
        let msg: JointState = decode(&raw.data)
            .map_err(|e| bad(format!("cannot decode as sensor_msgs/msg/JointState: {e}")))?;
        if msg.name != names {
            for (slot, j) in slots.iter_mut().zip(&joints) {
                *slot =
                    msg.name
                        .iter()
                        .position(|m| m == j)
                        .ok_or_else(|| BagError::MissingJoint {
                            file: file.into(),
                            topic: topic.into(),
                            index,
                            joint: j.to_string(),
                            names_and_joints: format!(
                                "[{}]; the model's joints: {}",
                                msg.name.join(", "),
                                joints.join(", ")
                            ),
                        })?;
            }
            names.clone_from(&msg.name);
        }
        let m = msg.name.len();
        for (field, values, required) in [
            ("position", &msg.position, true),
            ("velocity", &msg.velocity, false),
            ("effort", &msg.effort, true),
        ] {
            if values.len() != m && (required || !values.is_empty()) {
                return Err(bad(format!(
                    "{field} has {} values for {m} joint names{}",
                    values.len(),
                    if field == "effort" {
                        " (the joint torques are needed)"
                    } else {
                        ""
                    }
                )));
            }
        }
        let has_dq = !msg.velocity.is_empty() || m == 0;
        match (first_dq, has_dq) {
            (None, true) if k == 0 => first_dq = Some(index),
            (Some(first), false) => {
                return Err(BagError::PartialVelocity {
                    file: file.into(),
                    topic: topic.into(),
                    index,
                    first,
                })
            }
            (None, true) => {
                return Err(BagError::BadMessage {
                    file: file.into(),
                    topic: topic.into(),
                    index,
                    reason: "has velocities although message 1 has none: give velocity in every message or in none".into(),
                })
            }
            _ => {}
        }
        let stamp = msg.header.stamp.nanos();
        if k == 0 {
            use_stamps = stamp != 0;
        } else if use_stamps && stamp == 0 {
            return Err(BagError::MissingStamp {
                file: file.into(),
                topic: topic.into(),
                index,
            });
        }
        let ns = if use_stamps { stamp } else { raw.log_time };
        let t = ns as f64 / 1e9;
        if let Some((pk, pt, pns)) = prev_t {
            if ns <= pns {
                return Err(BagError::TimeNotIncreasing {
                    file: file.into(),
                    topic: topic.into(),
                    index,
                    previous_index: pk,
                    source_name: if use_stamps {
                        "header stamp"
                    } else {
                        "receive time"
                    },
                    previous: pt,
                    current: t,
                });
            }
        }
        prev_t = Some((index, t, ns));
        let mut s = Sample::new(n);
        s.t = t;
        s.has_dq = first_dq.is_some();
        for (j, &slot) in slots.iter().enumerate() {
            let value = |field: &'static str, v: f64| {
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(BagError::NonFinite {
                        file: file.into(),
                        topic: topic.into(),
                        index,
                        field,
                        joint: joints[j].to_string(),
                        value: v,
                    })
                }
            };
            s.q[j] = value("position", msg.position[slot])?;
            s.tau[j] = value("effort", msg.effort[slot])?;
            if s.has_dq {
                s.dq[j] = value("velocity", msg.velocity[slot])?;
            }
        }
        samples.push(s);
    }
    Ok(BagLog {
        samples,
        next: 0,
        has_dq: first_dq.is_some(),
        time_source: if use_stamps {
            "header stamp"
        } else {
            "receive time"
        },
    })
}
