//! The options every command that reads a `--log` shares, and the one way they open it
//! ([`crate::io::log_source::LogSource`]): a CSV joint log through `--columns`/`--time-unit`,
//! or a ROS 2 bag's JointState `--topic`.

use super::CliError;
use crate::io::columns::ColumnMap;
use crate::io::joint_log::Sample;
use crate::io::log_source::{LogOptions, LogSource};
use crate::model::Model;
use clap::Args;

/// How to read `--log`.
#[derive(Args, Debug, Clone, Default)]
pub struct LogInputArgs {
    /// With a ROS 2 bag as --log (.mcap, .db3, or the bag's folder): the topic of its
    /// sensor_msgs/msg/JointState messages (default /joint_states).
    #[arg(long, value_name = "NAME")]
    pub topic: Option<String>,
    /// Map the log's own column names onto ours: `KEY=PATTERN,...`, keys t, q, dq, tau;
    /// `{i}` = 0-based joint index, `{name}` = joint name (e.g. `q=actual_q_{i},t=timestamp`).
    #[arg(long, value_name = "KEY=PATTERN,...")]
    pub columns: Option<String>,
    /// Unit of the log's time column: ns, us, ms or s (default s; without it a log whose `t`
    /// is in ms, us or ns is detected from Δq/Δt against `dq` and refused with a hint).
    #[arg(long, value_name = "ns|us|ms|s")]
    pub time_unit: Option<String>,
}

impl LogInputArgs {
    /// The reading options these flags give.
    ///
    /// # Errors
    /// A bad `--columns` or `--time-unit`, as bad input.
    pub fn options(&self) -> Result<LogOptions, CliError> {
        Ok(LogOptions {
            columns: ColumnMap::parse(self.columns.as_deref(), self.time_unit.as_deref())
                .map_err(CliError::input)?,
            time_unit_given: self.time_unit.is_some(),
            topic: self.topic.clone(),
        })
    }

    /// Opens `log` (`-`: stdin) for the coordinates `joints`.
    ///
    /// # Errors
    /// The log's error (naming the file, row or message, column or joint), as bad input.
    pub fn open<S: AsRef<str>>(&self, log: &str, joints: &[S]) -> Result<LogSource, CliError> {
        LogSource::open(log, &self.options()?, joints).map_err(CliError::input)
    }

    /// Reads every row of `log` for `model`'s coordinates.
    ///
    /// # Errors
    /// As [`LogInputArgs::open`].
    pub fn read_all(&self, log: &str, model: &Model) -> Result<Vec<Sample>, CliError> {
        self.open(log, &model.coord_names())?
            .read_all()
            .map_err(CliError::input)
    }
}
