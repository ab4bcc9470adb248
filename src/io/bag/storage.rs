//! The two rosbag2 storage formats, read down to the raw messages of one topic: MCAP (the
//! `mcap` crate; chunks compressed with zstd or lz4 are fine) and sqlite3 (`.db3`, through
//! `rusqlite`, opened read-only), and a bag folder (`metadata.yaml` beside one or more of
//! those files, e.g. a split recording).

use super::BagError;
use std::path::Path;

/// A topic of a bag: its name, message type and serialization format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name, e.g. `/joint_states`.
    pub name: String,
    /// Message type, e.g. `sensor_msgs/msg/JointState` (empty when the file does not say).
    pub msg_type: String,
    /// Serialization format (`cdr` for ROS 2).
    pub encoding: String,
}

/// One message of the topic read, as stored.
#[derive(Debug, Clone)]
pub struct RawMessage {
    /// Receive (log) time, ns.
    pub log_time: i64,
    /// Index into [`Contents::channels`]: the type and encoding of this message.
    pub channel: usize,
    /// The serialized message.
    pub data: Vec<u8>,
}

/// What a bag holds: every topic (to name them in an error), and the messages of one topic in
/// receive-time order.
#[derive(Debug, Default)]
pub struct Contents {
    /// Every topic found, once per (name, type, encoding).
    pub topics: Vec<TopicInfo>,
    /// The channels the messages of [`Contents::messages`] refer to.
    pub channels: Vec<TopicInfo>,
    /// The messages of the topic asked for, sorted by receive time (stable: equal times keep
    /// their order in the file).
    pub messages: Vec<RawMessage>,
}

impl Contents {
    fn topic(&mut self, info: TopicInfo) {
        if !self.topics.contains(&info) {
            self.topics.push(info);
        }
    }

    fn channel(&mut self, info: TopicInfo) -> usize {
        match self.channels.iter().position(|c| *c == info) {
            Some(i) => i,
            None => {
                self.channels.push(info);
                self.channels.len() - 1
            }
        }
    }
}

/// The storage format of a file, from its first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Storage {
    /// MCAP (`\x89MCAP0\r\n`).
    Mcap,
    /// SQLite 3 (`SQLite format 3\0`): rosbag2's `.db3`.
    Sqlite3,
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// The storage of the file at `path` from its magic bytes, `None` when it is neither (or
/// cannot be read: the caller's own open reports that).
pub fn sniff(path: &Path) -> Option<Storage> {
    use std::io::Read;
    let mut head = [0u8; 16];
    let mut f = std::fs::File::open(path).ok()?;
    let mut n = 0;
    while n < head.len() {
        match f.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(_) => return None,
        }
    }
    let head = &head[..n];
    if head.starts_with(MCAP_MAGIC) {
        Some(Storage::Mcap)
    } else if head.starts_with(SQLITE_MAGIC) {
        Some(Storage::Sqlite3)
    } else {
        None
    }
}

/// Reads the messages of `topic` from one storage file.
pub fn read_file(path: &Path, storage: Storage, topic: &str) -> Result<Contents, BagError> {
    let mut c = Contents::default();
    match storage {
        Storage::Mcap => read_mcap(path, topic, &mut c)?,
        Storage::Sqlite3 => read_db3(path, topic, &mut c)?,
    }
    c.messages.sort_by_key(|m| m.log_time);
    Ok(c)
}

/// Reads the messages of `topic` from every `.mcap` and `.db3` file of a bag folder (one
/// with `metadata.yaml`), merged in receive-time order.
pub fn read_folder(dir: &Path, topic: &str) -> Result<Contents, BagError> {
    let file = dir.display().to_string();
    if !dir.join("metadata.yaml").is_file() {
        return Err(BagError::NotABag {
            file,
            reason: "a folder without metadata.yaml is not a rosbag2 bag".into(),
        });
    }
    let entries = std::fs::read_dir(dir).map_err(|source| BagError::Io {
        file: file.clone(),
        source,
    })?;
    let mut files: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().is_some_and(|x| {
                    x.eq_ignore_ascii_case("mcap") || x.eq_ignore_ascii_case("db3")
                })
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(BagError::NotABag {
            file,
            reason: "no .mcap or .db3 file beside metadata.yaml (a compressed bag must be decompressed first: `ros2 bag decompress`)".into(),
        });
    }
    let mut all = Contents::default();
    for path in files {
        let storage = match sniff(&path) {
            Some(s) => s,
            None => return Err(BagError::NotABag {
                file: path.display().to_string(),
                reason:
                    "neither MCAP nor SQLite 3 (the file does not start with either's magic bytes)"
                        .into(),
            }),
        };
        let c = read_file(&path, storage, topic)?;
        for t in c.topics {
            all.topic(t);
        }
        for mut m in c.messages {
            m.channel = all.channel(c.channels[m.channel].clone());
            all.messages.push(m);
        }
    }
    all.messages.sort_by_key(|m| m.log_time);
    Ok(all)
}

fn read_mcap(path: &Path, topic: &str, c: &mut Contents) -> Result<(), BagError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| BagError::Io {
        file: file.clone(),
        source,
    })?;
    let bad = |e: mcap::McapError| BagError::Storage {
        file: file.clone(),
        reason: format!("invalid MCAP: {e}"),
    };
    let mut last_channel: Option<(u16, usize)> = None;
    for m in mcap::MessageStream::new(&bytes).map_err(bad)? {
        let m = m.map_err(bad)?;
        let info = TopicInfo {
            name: m.channel.topic.clone(),
            msg_type: m
                .channel
                .schema
                .as_ref()
                .map_or_else(String::new, |s| s.name.clone()),
            encoding: m.channel.message_encoding.clone(),
        };
        if info.name != topic {
            c.topic(info);
            continue;
        }
        let channel = match last_channel {
            Some((id, i)) if id == m.channel.id => i,
            _ => {
                c.topic(info.clone());
                let i = c.channel(info);
                last_channel = Some((m.channel.id, i));
                i
            }
        };
        c.messages.push(RawMessage {
            log_time: i64::try_from(m.log_time).unwrap_or(i64::MAX),
            channel,
            data: m.data.into_owned(),
        });
    }
    Ok(())
}

fn read_db3(path: &Path, topic: &str, c: &mut Contents) -> Result<(), BagError> {
    use rusqlite::{Connection, OpenFlags};
    let file = path.display().to_string();
    let bad = |e: rusqlite::Error| BagError::Storage {
        file: file.clone(),
        reason: format!("cannot read as a rosbag2 sqlite3 bag: {e}"),
    };
    // read-only: an input is never written (no journal, no WAL checkpoint)
    let conn = Connection::open_with_flags(
        path,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(bad)?;
    let mut ids = Vec::new();
    {
        let mut stmt = conn
            .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
            .map_err(bad)?;
        let rows = stmt
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    TopicInfo {
                        name: r.get(1)?,
                        msg_type: r.get(2)?,
                        encoding: r.get(3)?,
                    },
                ))
            })
            .map_err(bad)?;
        for row in rows {
            let (id, info) = row.map_err(bad)?;
            c.topic(info.clone());
            if info.name == topic {
                ids.push((id, c.channel(info)));
            }
        }
    }
    let mut stmt = conn
        .prepare("SELECT timestamp, data FROM messages WHERE topic_id = ?1 ORDER BY timestamp, id")
        .map_err(bad)?;
    for (id, channel) in ids {
        let rows = stmt
            .query_map([id], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, Vec<u8>>(1)?)))
            .map_err(bad)?;
        for row in rows {
            let (log_time, data) = row.map_err(bad)?;
            c.messages.push(RawMessage {
                log_time,
                channel,
                data,
            });
        }
    }
    Ok(())
}
