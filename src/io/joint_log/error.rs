//! [`LogError`]: why a joint log could not be read, naming the file, row and column.

use thiserror::Error;

/// Why a joint log could not be read. Every variant names the file; row numbers count the
/// header as row 1 (`row`), and `data_row` counts the data rows from 1.
#[derive(Debug, Error)]
pub enum LogError {
    /// The file could not be opened or read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file (or `<stdin>`).
        file: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The CSV layer refused the bytes (e.g. invalid UTF-8).
    #[error("{file}: row {row}: malformed CSV: {reason}")]
    Malformed {
        /// The file.
        file: String,
        /// Row (file line, header = 1) where the problem is.
        row: u64,
        /// What the CSV parser said.
        reason: String,
    },
    /// Nothing at all in the file, not even a header.
    #[error("{file}: empty file: expected a header row `t,q.<joint>,...,tau.<joint>,...`")]
    Empty {
        /// The file.
        file: String,
    },
    /// The first row holds numbers, not column names.
    #[error("{file}: row 1: no header: found \"{found}\" where column names `t,q.<joint>,...,tau.<joint>,...` were expected")]
    NoHeader {
        /// The file.
        file: String,
        /// The start of the first row.
        found: String,
    },
    /// A column the joints need is not in the header.
    #[error("{file}: row 1 (header): no column '{column}'; expected 't', 'q.<joint>' and 'tau.<joint>' (and optionally 'dq.<joint>') for the joints {joints}")]
    MissingColumn {
        /// The file.
        file: String,
        /// The column name expected, e.g. `tau.elbow`.
        column: String,
        /// The model's coordinates, comma-separated, in order.
        joints: String,
    },
    /// Some but not all `dq.<joint>` columns are present.
    #[error("{file}: row 1 (header): no column '{column}' although '{present}' is there: give dq.<joint> for every joint or for none")]
    PartialVelocity {
        /// The file.
        file: String,
        /// The first missing velocity column.
        column: String,
        /// A velocity column that is present.
        present: String,
    },
    /// A column the reader needs appears twice in the header.
    #[error("{file}: row 1 (header): column '{column}' appears twice (fields {first} and {second}); which one holds the data is ambiguous")]
    DuplicateColumn {
        /// The file.
        file: String,
        /// The repeated name.
        column: String,
        /// 1-based field index of the first occurrence.
        first: usize,
        /// 1-based field index of the second occurrence.
        second: usize,
    },
    /// A header and no data row.
    #[error("{file}: no data rows after the header")]
    NoDataRows {
        /// The file.
        file: String,
    },
    /// A row with more or fewer fields than the header.
    #[error("{file}: row {row} (data row {data_row}): {found} fields, but the header has {expected} ({detail})")]
    FieldCount {
        /// The file.
        file: String,
        /// Row (file line, header = 1).
        row: u64,
        /// Index among the data rows, from 1.
        data_row: u64,
        /// Fields in the header.
        expected: usize,
        /// Fields in this row.
        found: usize,
        /// Which column is the first missing one, or where the extra fields start.
        detail: String,
    },
    /// A field that does not parse as a number.
    #[error("{file}: row {row} (data row {data_row}), column '{column}': expected a number, found \"{value}\"")]
    NotANumber {
        /// The file.
        file: String,
        /// Row (file line, header = 1).
        row: u64,
        /// Index among the data rows, from 1.
        data_row: u64,
        /// Column name.
        column: String,
        /// The text found.
        value: String,
    },
    /// A NaN or infinite value.
    #[error("{file}: row {row} (data row {data_row}), column '{column}': expected a finite number, found \"{value}\"")]
    NonFinite {
        /// The file.
        file: String,
        /// Row (file line, header = 1).
        row: u64,
        /// Index among the data rows, from 1.
        data_row: u64,
        /// Column name.
        column: String,
        /// The text found.
        value: String,
    },
    /// An option that applies to bags only, given for a CSV log.
    #[error(
        "{file}: {option} applies to ROS 2 bags (.mcap, .db3, a bag folder), not to a CSV log"
    )]
    BagOnlyOption {
        /// The log.
        file: String,
        /// The option, e.g. `--topic`.
        option: &'static str,
    },
    /// A ROS 2 bag that could not be read.
    #[cfg(feature = "ros")]
    #[error(transparent)]
    Bag(#[from] crate::io::bag::BagError),
    /// A stream that ended inside its last row (no line end after it).
    #[error("{file}: row {row} (data row {data_row}): the input ended inside this row, before its line end: the stream was cut (its last number may be a prefix of the one written); the rows before it were used")]
    CutRow {
        /// The file (`<stdin>`).
        file: String,
        /// Row (file line, header = 1).
        row: u64,
        /// Index among the data rows, from 1.
        data_row: u64,
    },
    /// A time that does not increase strictly from the previous row.
    #[error("{file}: row {row} (data row {data_row}), column 't': time {current} is not after the previous row's {previous} (t must increase strictly)")]
    TimeNotIncreasing {
        /// The file.
        file: String,
        /// Row (file line, header = 1).
        row: u64,
        /// Index among the data rows, from 1.
        data_row: u64,
        /// t of the previous data row.
        previous: f64,
        /// t of this row.
        current: f64,
    },
}

impl LogError {
    pub(super) fn from_csv(file: &str, err: csv::Error) -> Self {
        let row = err.position().map_or(0, |p| p.line());
        let reason = err.to_string();
        match err.into_kind() {
            csv::ErrorKind::Io(source) => Self::Io {
                file: file.to_string(),
                source,
            },
            _ => Self::Malformed {
                file: file.to_string(),
                row,
                reason,
            },
        }
    }
}
