//! [`LogSource`]: the one way every command opens its `--log`: a CSV joint log (a file or
//! stdin, through `--columns`/`--time-unit` when given) or, with the `ros` feature, a ROS 2 bag
//! (`.mcap`, `.db3`, or a bag folder; [`crate::io::bag`]). Either way the rows come out as the
//! same [`Sample`]s, checked the same way.

#[cfg(feature = "ros")]
use crate::io::bag::{BagError, BagKind, BagLog};
use crate::io::columns::ColumnMap;
use crate::io::joint_log::{JointLogReader, LogError, Sample};
use std::io::Read;
use std::path::Path;

/// How to read a log besides its path: the CSV column mapping and the bag topic.
#[derive(Debug, Clone, Default)]
pub struct LogOptions {
    /// `--columns` / `--time-unit` (CSV logs only).
    pub columns: ColumnMap,
    /// `--time-unit` was given (CSV logs only; a bag's stamps are in ns).
    pub time_unit_given: bool,
    /// `--topic` (bags only; default [`crate::io::bag::DEFAULT_TOPIC`]).
    pub topic: Option<String>,
}

/// A joint log being read, whatever its format.
pub enum LogSource {
    /// A CSV joint log (a file or `-`, stdin), read row by row as it arrives.
    Csv(Box<JointLogReader<Box<dyn Read>>>),
    /// A ROS 2 bag's JointState topic (read whole when opened).
    #[cfg(feature = "ros")]
    Bag(BagLog),
}

impl std::fmt::Debug for LogSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LogSource::Csv(r) => f
                .debug_struct("Csv")
                .field("layout", r.layout())
                .field("rows_read", &r.rows_read())
                .finish(),
            #[cfg(feature = "ros")]
            LogSource::Bag(b) => b.fmt(f),
        }
    }
}

impl LogSource {
    /// Opens the log at `path` (`-`: stdin, a CSV) for the coordinates `joints`.
    ///
    /// # Errors
    /// [`LogError`] naming the file (and, for a bag, the topic and message) at fault; a
    /// `--topic` given for a CSV log, or `--columns`/`--time-unit` for a bag, is an error too.
    pub fn open<S: AsRef<str>>(
        path: &str,
        options: &LogOptions,
        joints: &[S],
    ) -> Result<Self, LogError> {
        #[cfg(feature = "ros")]
        if path != "-" {
            if let Some(kind) = crate::io::bag::bag_kind(Path::new(path)) {
                return Self::open_bag(path, kind, options, joints);
            }
        }
        if options.topic.is_some() {
            return Err(LogError::BagOnlyOption {
                file: path.to_string(),
                option: "--topic",
            });
        }
        let (name, input): (&str, Box<dyn Read>) = if path == "-" {
            ("<stdin>", Box::new(std::io::stdin().lock()))
        } else {
            let f = std::fs::File::open(Path::new(path)).map_err(|source| LogError::Io {
                file: path.to_string(),
                source,
            })?;
            (path, Box::new(f))
        };
        let input: Box<dyn Read> = if options.columns.is_identity() {
            input
        } else {
            Box::new(options.columns.adapt(input, joints))
        };
        let reader = JointLogReader::new(name, input, joints)?;
        // a stream's last row is complete only with its line end (a file's may lack it)
        let reader = if path == "-" {
            reader.streamed()
        } else {
            reader
        };
        Ok(LogSource::Csv(Box::new(reader)))
    }

    #[cfg(feature = "ros")]
    fn open_bag<S: AsRef<str>>(
        path: &str,
        kind: BagKind,
        options: &LogOptions,
        joints: &[S],
    ) -> Result<Self, LogError> {
        let option = if !options.columns.is_identity() && options.columns.units_per_second == 1.0 {
            Some("--columns")
        } else if options.time_unit_given || options.columns.units_per_second != 1.0 {
            Some("--time-unit")
        } else {
            None
        };
        if let Some(option) = option {
            return Err(BagError::CsvOnlyOption {
                file: path.to_string(),
                option,
            }
            .into());
        }
        Ok(LogSource::Bag(BagLog::open(
            Path::new(path),
            kind,
            options.topic.as_deref(),
            joints,
        )?))
    }

    /// Whether this is a bag (its time is known to be in s; nothing streams).
    pub fn is_bag(&self) -> bool {
        !matches!(self, LogSource::Csv(_))
    }

    /// Whether the log has measured velocities.
    pub fn has_dq(&self) -> bool {
        match self {
            LogSource::Csv(r) => r.has_dq(),
            #[cfg(feature = "ros")]
            LogSource::Bag(b) => b.has_dq(),
        }
    }

    /// Rows read so far.
    pub fn rows_read(&self) -> u64 {
        match self {
            LogSource::Csv(r) => r.rows_read(),
            #[cfg(feature = "ros")]
            LogSource::Bag(b) => b.rows_read(),
        }
    }

    /// The next row into `sample`: `Ok(false)` at the end (see
    /// [`JointLogReader::next_into`]).
    ///
    /// # Errors
    /// A CSV row's [`LogError`].
    pub fn next_into(&mut self, sample: &mut Sample) -> Result<bool, LogError> {
        match self {
            LogSource::Csv(r) => r.next_into(sample),
            #[cfg(feature = "ros")]
            LogSource::Bag(b) => Ok(b.next_into(sample)),
        }
    }

    /// Every remaining row (for the commands that need the whole log).
    ///
    /// # Errors
    /// As [`LogSource::next_into`].
    pub fn read_all(self) -> Result<Vec<Sample>, LogError> {
        match self {
            LogSource::Csv(r) => (*r).read_all(),
            #[cfg(feature = "ros")]
            LogSource::Bag(b) => Ok(b.read_all()),
        }
    }
}
