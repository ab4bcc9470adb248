//! The joint log (CSV): what `estimate` reads and `simulate` writes as its measured signals.
//!
//! Entry points: [`JointLogReader`] (streaming, row by row, into a reused [`Sample`]; this file),
//! [`LogLayout`] (which column holds what), [`write_header`] and [`write_row`], and [`LogError`].
//!
//! # Format (interfaces.md, binding)
//! A header row, then one row per sample, uniform or not in time: `t`, then `q.<joint>` for every
//! coordinate, `dq.<joint>` for each (optional: all or none), then `tau.<joint>` for each. Row k
//! holds q(t_k), q̇(t_k) and the joint torque commanded over [t_k, t_(k+1)). Columns may come in
//! any order; extra columns are ignored (and not parsed). Fields are trimmed of surrounding
//! spaces; blank lines are skipped; LF and CRLF line ends are both fine; a UTF-8 byte-order mark
//! before the header is ignored.
//!
//! # Errors name the place
//! Every [`LogError`] names the file and, where it applies, the row and the column. **Rows are
//! counted as lines of the file, the header being row 1** (blank lines count, as in an editor);
//! messages also give the 1-based index among the data rows ("row 5 (data row 4)").
//!
//! # Streaming
//! [`JointLogReader::next_into`] returns a row as soon as its line is complete, without waiting for
//! more input, so the same code serves a file and a pipe (`--log -`). On a stream
//! ([`JointLogReader::streamed`]) a last row without its line end is refused: the producer was
//! cut off inside it, and its last number may be a prefix of the one written (`0.12` of `0.125`).

mod error;
mod layout;
mod write;

pub use error::LogError;
pub use layout::LogLayout;
pub use write::{csv_field, csv_record, write_header, write_row, RoundTrip};

use layout::clean_name;
use nalgebra::DVector;
use std::fs::File;
use std::io::{self, Read};
use std::path::Path;

/// One row of a joint log, in coordinate order. Reused from row to row by
/// [`JointLogReader::next_into`].
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// Joint positions q(t).
    pub q: DVector<f64>,
    /// Measured joint velocities q̇(t); meaningful only when `has_dq` (left untouched otherwise).
    pub dq: DVector<f64>,
    /// Whether `dq` holds measured velocities.
    pub has_dq: bool,
    /// Joint torque commanded over [t, t_next).
    pub tau: DVector<f64>,
}

impl Sample {
    /// A zero sample for `dof` coordinates, without velocities.
    pub fn new(dof: usize) -> Self {
        Self {
            t: 0.0,
            q: DVector::zeros(dof),
            dq: DVector::zeros(dof),
            has_dq: false,
            tau: DVector::zeros(dof),
        }
    }

    /// Number of coordinates.
    pub fn dof(&self) -> usize {
        self.q.len()
    }
}

/// Streaming reader of a joint log: one row at a time, into a caller's [`Sample`].
///
/// Validates as it goes (field count, numbers, finiteness, increasing t), so an error names the
/// row where it is, even on a pipe.
///
/// # Example
/// ```
/// use sensorless::io::joint_log::{JointLogReader, Sample};
/// let text = "t,q.a,tau.a,note\n0,0.5,1,start\n0.001,0.6,2,\n";
/// let joints = ["a".to_string()];
/// let mut log = JointLogReader::new("example.csv", text.as_bytes(), &joints).unwrap();
/// let mut s = Sample::new(1);
/// assert!(log.next_into(&mut s).unwrap());
/// assert_eq!((s.t, s.q[0], s.tau[0], s.has_dq), (0.0, 0.5, 1.0, false));
/// assert!(log.next_into(&mut s).unwrap());
/// assert!(!log.next_into(&mut s).unwrap());
/// ```
#[derive(Debug)]
pub struct JointLogReader<R: Read> {
    file: String,
    reader: csv::Reader<LineEnd<R>>,
    layout: LogLayout,
    /// Header names (cleaned as matched), for the column named in an error.
    header: Vec<String>,
    record: csv::StringRecord,
    data_rows: u64,
    prev_t: Option<f64>,
    /// A stream: a last row without a line end is refused as cut.
    streamed: bool,
}

/// The csv reader's input, remembering its last byte and whether it has ended: the csv crate
/// returns a last row without a line end as complete, so only here can a cut row be told apart.
#[derive(Debug)]
struct LineEnd<R> {
    inner: R,
    last: Option<u8>,
    ended: bool,
}

impl<R: Read> Read for LineEnd<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        if n > 0 {
            self.last = Some(buf[n - 1]);
        } else if !buf.is_empty() {
            self.ended = true;
        }
        Ok(n)
    }
}

impl JointLogReader<File> {
    /// Opens the log at `path` for the coordinates `joints` and reads its header.
    ///
    /// # Errors
    /// [`LogError::Io`] if the file cannot be opened; header errors as [`JointLogReader::new`].
    pub fn open<S: AsRef<str>>(path: &Path, joints: &[S]) -> Result<Self, LogError> {
        let file = path.display().to_string();
        let f = File::open(path).map_err(|source| LogError::Io {
            file: file.clone(),
            source,
        })?;
        Self::new(&file, f, joints)
    }
}

impl<R: Read> JointLogReader<R> {
    /// Reads the header from `reader` (a file, `std::io::stdin()`, a byte slice) and finds the
    /// columns of `joints`, the model's coordinates in order. `file` names the source in errors
    /// (e.g. `<stdin>`).
    ///
    /// # Errors
    /// [`LogError::Io`] / [`LogError::Malformed`] when the header cannot be read, and the header
    /// errors of [`LogLayout::from_header`].
    pub fn new<S: AsRef<str>>(file: &str, reader: R, joints: &[S]) -> Result<Self, LogError> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            // Field counts are checked here, to name the row and column in the error.
            .flexible(true)
            // No csv-side trimming: it allocates a new record per row. Fields are trimmed where
            // they are parsed instead.
            .trim(csv::Trim::None)
            // Records end at '\n' (a '\r' before it is trimmed away). With the default CRLF
            // terminator the csv crate ends a record at '\r' and counts the '\n' into the next
            // record, which shifts every row number of a CRLF file by one.
            .terminator(csv::Terminator::Any(b'\n'))
            .from_reader(LineEnd {
                inner: reader,
                last: None,
                ended: false,
            });
        let raw = reader.headers().map_err(|e| LogError::from_csv(file, e))?;
        let layout = LogLayout::from_header(file, raw, joints)?;
        let header = raw
            .iter()
            .enumerate()
            .map(|f| clean_name(f).to_string())
            .collect();
        Ok(Self {
            file: file.to_string(),
            reader,
            layout,
            header,
            record: csv::StringRecord::new(),
            data_rows: 0,
            prev_t: None,
            streamed: false,
        })
    }

    /// Marks the input as a stream (stdin, a pipe): a last row that ends without a line end is
    /// then [`LogError::CutRow`] instead of a row, since the writer was stopped inside it. (A
    /// file's last line may lack its line end; a stream's row is complete only with it.)
    pub fn streamed(mut self) -> Self {
        self.streamed = true;
        self
    }

    /// The columns found in the header.
    pub fn layout(&self) -> &LogLayout {
        &self.layout
    }

    /// Whether the log has measured velocities (`dq.<joint>` columns).
    pub fn has_dq(&self) -> bool {
        self.layout.has_dq()
    }

    /// Number of data rows read so far.
    pub fn rows_read(&self) -> u64 {
        self.data_rows
    }

    /// Reads the next row into `sample`: `Ok(true)` with a row, `Ok(false)` at the end.
    ///
    /// `sample` is resized if its size is not the log's coordinate count (so pass one from
    /// [`Sample::new`] to keep the loop free of allocation: the row buffer is reused, and grows
    /// only when a row is longer than every one before). `sample.has_dq` is set from the
    /// header. On an error the sample's contents are unspecified.
    ///
    /// # Errors
    /// [`LogError::NoDataRows`] at the end of a log without any data row;
    /// [`LogError::FieldCount`], [`LogError::NotANumber`], [`LogError::NonFinite`],
    /// [`LogError::TimeNotIncreasing`] for a bad row; [`LogError::CutRow`] for a streamed last row
    /// without its line end; [`LogError::Io`] / [`LogError::Malformed`]
    /// when the input fails.
    pub fn next_into(&mut self, sample: &mut Sample) -> Result<bool, LogError> {
        loop {
            let more = self
                .reader
                .read_record(&mut self.record)
                .map_err(|e| LogError::from_csv(&self.file, e))?;
            if !more {
                return if self.data_rows == 0 {
                    Err(LogError::NoDataRows {
                        file: self.file.clone(),
                    })
                } else {
                    Ok(false)
                };
            }
            // The csv crate skips empty lines itself; a line of blanks (or a lone '\r') reaches
            // here as one empty field and is skipped alike.
            if !(self.record.len() == 1 && self.record[0].trim().is_empty()) {
                break;
            }
        }
        self.data_rows += 1;
        let n = self.layout.dof();
        if sample.dof() != n || sample.dq.len() != n || sample.tau.len() != n {
            *sample = Sample::new(n);
        }
        let at = Place {
            file: &self.file,
            start_line: self.record.position().map_or(0, |p| p.line()),
            end_line: self.reader.position().line(),
            data_row: self.data_rows,
            header: &self.header[..],
            record: &self.record,
        };
        let found = self.record.len();
        if found != self.layout.ncols {
            let detail = if found < self.layout.ncols {
                format!("first missing column: '{}'", &self.header[found])
            } else {
                format!(
                    "extra fields after column '{}'",
                    &self.header[self.layout.ncols - 1]
                )
            };
            return Err(LogError::FieldCount {
                file: self.file.clone(),
                row: at.row(),
                data_row: at.data_row,
                expected: self.layout.ncols,
                found,
                detail,
            });
        }
        let input = self.reader.get_ref();
        if self.streamed && input.ended && input.last != Some(b'\n') {
            // the csv crate reads its input only once its buffer is used up, so a record
            // returned after the end of input is the last one, and it had no line end
            return Err(LogError::CutRow {
                file: self.file.clone(),
                row: at.row(),
                data_row: at.data_row,
            });
        }
        let t = at.number(self.layout.t)?;
        if let Some(previous) = self.prev_t {
            if t <= previous {
                return Err(LogError::TimeNotIncreasing {
                    file: self.file.clone(),
                    row: at.row(),
                    data_row: at.data_row,
                    previous,
                    current: t,
                });
            }
        }
        for (v, &i) in sample.q.iter_mut().zip(&self.layout.q) {
            *v = at.number(i)?;
        }
        for (v, &i) in sample.tau.iter_mut().zip(&self.layout.tau) {
            *v = at.number(i)?;
        }
        sample.has_dq = false;
        if let Some(dq) = &self.layout.dq {
            for (v, &i) in sample.dq.iter_mut().zip(dq) {
                *v = at.number(i)?;
            }
            sample.has_dq = true;
        }
        sample.t = t;
        self.prev_t = Some(t);
        Ok(true)
    }

    /// Reads every remaining row (for the commands that need the whole log, like `identify`).
    ///
    /// # Errors
    /// As [`JointLogReader::next_into`].
    pub fn read_all(mut self) -> Result<Vec<Sample>, LogError> {
        let mut rows = Vec::new();
        let mut s = Sample::new(self.layout.dof());
        while self.next_into(&mut s)? {
            rows.push(s.clone());
        }
        Ok(rows)
    }
}

/// The row being parsed, for error messages.
struct Place<'a> {
    file: &'a str,
    /// Line where the csv reader started reading the record: before any blank lines it skipped.
    start_line: u64,
    /// Line where it stopped: after the record's '\n', if it had one.
    end_line: u64,
    data_row: u64,
    header: &'a [String],
    record: &'a csv::StringRecord,
}

impl Place<'_> {
    /// The record's line in the file (header = 1), computed only for an error message.
    ///
    /// The csv crate stamps a record with the line where its read began, before the blank
    /// lines it skips; the line where the read ended is one past the record's last line when
    /// it ends with '\n'. So the record started at `end − 1 − (newlines inside quoted fields)`,
    /// and never before `start`. (One corner stays one line early: blank lines right before a
    /// last row that has no final newline.)
    fn row(&self) -> u64 {
        let embedded: u64 = self
            .record
            .iter()
            .map(|f| f.bytes().filter(|&b| b == b'\n').count() as u64)
            .sum();
        self.start_line
            .max(self.end_line.saturating_sub(1 + embedded))
    }

    /// Field `i` as a finite number.
    fn number(&self, i: usize) -> Result<f64, LogError> {
        let raw = &self.record[i];
        // `trim` (Unicode whitespace) only where an end is not a visible ASCII character: the
        // same text, without the scan for the usual field
        let bare = |b: Option<&u8>| b.is_some_and(u8::is_ascii_graphic);
        let text = if bare(raw.as_bytes().first()) && bare(raw.as_bytes().last()) {
            raw
        } else {
            raw.trim()
        };
        match parse_f64(text) {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(LogError::NonFinite {
                file: self.file.to_string(),
                row: self.row(),
                data_row: self.data_row,
                column: self.header[i].to_string(),
                value: text.to_string(),
            }),
            Err(_) => Err(LogError::NotANumber {
                file: self.file.to_string(),
                row: self.row(),
                data_row: self.data_row,
                column: self.header[i].to_string(),
                value: text.to_string(),
            }),
        }
    }
}

/// A field's number: what `text.parse::<f64>()` gives (both correctly rounded, the same syntax:
/// the tests compare them), by the `fast-float2` crate (Lemire's algorithm) in about half the
/// instructions per field (callgrind, `estimate`).
#[inline]
fn parse_f64(text: &str) -> Result<f64, ()> {
    fast_float2::parse::<f64, _>(text).map_err(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::cell::RefCell;
    use std::collections::VecDeque;
    use std::rc::Rc;

    fn joints() -> Vec<String> {
        vec!["shoulder".to_string(), "elbow".to_string()]
    }

    fn read(text: &str) -> Result<Vec<Sample>, LogError> {
        JointLogReader::new("log.csv", text.as_bytes(), &joints())?.read_all()
    }

    fn err(text: &str) -> String {
        read(text).unwrap_err().to_string()
    }

    const HEADER: &str = "t,q.shoulder,q.elbow,tau.shoulder,tau.elbow";

    #[test]
    fn round_trip_preserves_every_bit() {
        let mut rows = Vec::new();
        let mut s = Sample::new(2);
        s.has_dq = true;
        // Awkward values: thirds, tiny, huge, negative zero, subnormal, near-integers.
        let values = [
            1.0 / 3.0,
            -2.0 / 3.0,
            1e-300,
            -1.7e300,
            -0.0,
            5e-324,
            0.1 + 0.2,
            123456789.000001,
            -9.999999999999999e-6,
            1e16,
        ];
        for k in 0..values.len() {
            s.t = k as f64 * 1e-3 + 1e-7 / 3.0;
            s.q[0] = values[k];
            s.q[1] = values[(k + 1) % values.len()];
            s.dq[0] = values[(k + 2) % values.len()];
            s.dq[1] = values[(k + 3) % values.len()];
            s.tau[0] = values[(k + 4) % values.len()];
            s.tau[1] = values[(k + 5) % values.len()];
            rows.push(s.clone());
        }
        let mut buf = Vec::new();
        write_header(&mut buf, &joints(), true).unwrap();
        for r in &rows {
            write_row(&mut buf, r).unwrap();
        }
        let text = String::from_utf8(buf).unwrap();
        assert!(text.starts_with("t,q.shoulder,q.elbow,dq.shoulder,dq.elbow,tau.shoulder,"));
        let back = read(&text).unwrap();
        assert_eq!(back.len(), rows.len());
        for (a, b) in rows.iter().zip(&back) {
            assert_eq!(a.t.to_bits(), b.t.to_bits());
            for (x, y) in
                a.q.iter()
                    .chain(&a.dq)
                    .chain(&a.tau)
                    .zip(b.q.iter().chain(&b.dq).chain(&b.tau))
            {
                assert_eq!(x.to_bits(), y.to_bits(), "{x} vs {y}");
            }
            assert!(b.has_dq);
        }
        // Short forms where they are shortest: no 300-digit zeros.
        assert_eq!(RoundTrip(1e-300).to_string(), "1e-300");
        assert_eq!(RoundTrip(0.25).to_string(), "0.25");
        assert_eq!(RoundTrip(-0.0).to_string(), "-0");
    }

    /// `parse_f64` accepts and refuses what std's `parse` does, with the same bits: on the
    /// syntax's corners and on the text of random bit patterns, long and truncated mantissas.
    #[test]
    fn numbers_parse_as_std_parses_them() {
        let same = |t: &str| {
            let std = t.parse::<f64>().map_err(|_| ());
            let ours = parse_f64(t);
            assert_eq!(
                ours.map(f64::to_bits).map_err(|_| ()),
                std.map(f64::to_bits),
                "'{t}'"
            );
        };
        for t in [
            "0",
            "-0",
            "+0",
            "1",
            "+1.5",
            "-.5",
            ".5",
            "5.",
            "1e5",
            "1E5",
            "1e+5",
            "1e-5",
            "1e",
            "1e+",
            "e5",
            ".",
            "-",
            "+",
            "",
            " 1",
            "1 ",
            "1,5",
            "0x10",
            "1_0",
            "inf",
            "-inf",
            "+inf",
            "Infinity",
            "INF",
            "nan",
            "NaN",
            "-nan",
            "infinit",
            "1e400",
            "1e-400",
            "2.4703282292062328e-324",
            "2.4703282292062327e-324",
            "00012",
            "1.2.3",
            "--1",
            "1e5.5",
            "1d5",
            "١",
        ] {
            same(t);
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for _ in 0..30_000 {
            let x = f64::from_bits(rng.random::<u64>());
            for t in [
                format!("{x}"),
                format!("{x:e}"),
                format!("{x:.3e}"),
                format!("{x:.20}"),
            ] {
                same(&t);
            }
            let y = rng.random_range(-10.0..10.0) * 10f64.powi(rng.random_range(-8..8));
            for t in [format!("{y}"), format!("{y:.25}"), format!("{y:.4}")] {
                same(&t);
            }
        }
    }

    #[test]
    fn without_dq_the_header_and_rows_omit_it() {
        let mut buf = Vec::new();
        write_header(&mut buf, &joints(), false).unwrap();
        let mut s = Sample::new(2);
        s.q[1] = 0.5;
        s.tau[0] = -1.25;
        s.dq[0] = 99.0; // not written: has_dq is false
        write_row(&mut buf, &s).unwrap();
        let text = String::from_utf8(buf).unwrap();
        assert_eq!(text, format!("{HEADER}\n0,0,0.5,-1.25,0\n"));
        let back = read(&text).unwrap();
        assert!(!back[0].has_dq);
        assert_eq!(back[0].tau[0], -1.25);
    }

    #[test]
    fn column_order_may_differ_and_extra_columns_are_ignored() {
        let text =
            "note, tau.elbow ,q.elbow,dq.shoulder,t,dq.elbow,q.shoulder,extra,tau.shoulder\n\
                    hello,4,2,5,0.5,6,1,not a number,3\n\
                    ,14,12,15,0.75,16,11,,13\n";
        let rows = read(text).unwrap();
        assert_eq!(rows.len(), 2);
        let r = &rows[0];
        assert_eq!(r.t, 0.5);
        assert_eq!(r.q.as_slice(), &[1.0, 2.0]);
        assert_eq!(r.tau.as_slice(), &[3.0, 4.0]);
        assert!(r.has_dq);
        assert_eq!(r.dq.as_slice(), &[5.0, 6.0]);
        assert_eq!(rows[1].q.as_slice(), &[11.0, 12.0]);
        let layout = JointLogReader::new("x", text.as_bytes(), &joints())
            .unwrap()
            .layout()
            .clone();
        assert_eq!(
            layout,
            LogLayout {
                t: 4,
                q: vec![6, 2],
                dq: Some(vec![3, 5]),
                tau: vec![8, 1],
                ncols: 9
            }
        );
    }

    #[test]
    fn header_errors_name_the_column_and_the_joints() {
        let e = err("t,q.shoulder,tau.shoulder,tau.elbow\n0,1,2,3\n");
        assert!(e.contains("log.csv") && e.contains("'q.elbow'"), "{e}");
        assert!(e.contains("shoulder, elbow"), "{e}");
        let e = err("t,q.shoulder,q.elbow,tau.shoulder\n0,1,2,3\n");
        assert!(e.contains("'tau.elbow'"), "{e}");
        let e = err("time,q.shoulder,q.elbow,tau.shoulder,tau.elbow\n0,1,2,3,4\n");
        assert!(e.contains("no column 't'"), "{e}");
        // Partial velocities: the missing one is named, and one that is there.
        let e = err(&format!("{HEADER},dq.elbow\n0,1,2,3,4,5\n"));
        assert!(
            e.contains("'dq.shoulder'") && e.contains("'dq.elbow'"),
            "{e}"
        );
        assert!(matches!(
            read(&format!("{HEADER},dq.elbow\n0,1,2,3,4,5\n")),
            Err(LogError::PartialVelocity { .. })
        ));
        // A needed column twice.
        let e = err(&format!("{HEADER},q.elbow\n0,1,2,3,4,5\n"));
        assert!(
            e.contains("'q.elbow' appears twice (fields 3 and 6)"),
            "{e}"
        );
        // A repeated column that is not needed is just ignored.
        assert!(read(&format!("{HEADER},x,x\n0,1,2,3,4,5,6\n")).is_ok());
    }

    #[test]
    fn empty_missing_header_and_no_rows() {
        assert!(matches!(read(""), Err(LogError::Empty { .. })));
        assert!(err("").contains("log.csv: empty file"));
        let e = err("0,1,2,3,4\n0.1,1,2,3,4\n");
        assert!(
            e.contains("row 1: no header") && e.contains("\"0,1,2,3\""),
            "{e}"
        );
        let e = err(&format!("{HEADER}\n"));
        assert_eq!(e, "log.csv: no data rows after the header");
        // A BOM before the header does not hide `t`.
        assert_eq!(
            read(&format!("\u{feff}{HEADER}\n0,1,2,3,4\n"))
                .unwrap()
                .len(),
            1
        );
    }

    #[test]
    fn bad_values_name_row_and_column() {
        // Data row 2 is row 3 of the file.
        let e = err(&format!("{HEADER}\n0,1,2,3,4\n0.001,1,abc,3,4\n"));
        assert_eq!(
            e,
            "log.csv: row 3 (data row 2), column 'q.elbow': expected a number, found \"abc\""
        );
        let e = err(&format!("{HEADER}\n0,1,2,3,NaN\n"));
        assert_eq!(
            e,
            "log.csv: row 2 (data row 1), column 'tau.elbow': expected a finite number, found \"NaN\""
        );
        let e = err(&format!("{HEADER}\n0,1,2,3,4\n0.001,inf,2,3,4\n"));
        assert!(
            e.contains("row 3 (data row 2), column 'q.shoulder'") && e.contains("\"inf\""),
            "{e}"
        );
        let e = err(&format!("{HEADER},dq.shoulder,dq.elbow\n0,1,2,3,4,5,\n"));
        assert!(
            e.contains("column 'dq.elbow': expected a number, found \"\""),
            "{e}"
        );
        // Blank lines are skipped but still counted as lines of the file.
        let e = err(&format!("{HEADER}\n0,1,2,3,4\n\n  \n0.002,1,2,x,4\n"));
        assert!(
            e.contains("row 5 (data row 2), column 'tau.shoulder'"),
            "{e}"
        );
        // CRLF line ends, with a blank line too, and a last row without a newline.
        let crlf = format!("{HEADER}\r\n0,1,2,3,4\r\n\r\n0.001,1,2,3,4\r\n0.002,1,2,3,x");
        let e = err(&crlf);
        assert!(e.contains("row 5 (data row 3), column 'tau.elbow'"), "{e}");
        let e = err(&crlf.replace("0.002", "0.001").replace('x', "4"));
        assert!(e.contains("row 5 (data row 3), column 't'"), "{e}");
        // A quoted multi-line text in an extra column shifts the rows below it.
        let e = err(&format!(
            "{HEADER},note\n0,1,2,3,4,\"two\nlines\"\n0.001,1,2,3,x,\n"
        ));
        assert!(e.contains("row 4 (data row 2), column 'tau.elbow'"), "{e}");
    }

    #[test]
    fn short_and_long_rows() {
        let e = err(&format!("{HEADER}\n0,1,2,3,4\n0.001,1,2\n"));
        assert_eq!(
            e,
            "log.csv: row 3 (data row 2): 3 fields, but the header has 5 (first missing column: 'tau.shoulder')"
        );
        let e = err(&format!("{HEADER}\n0,1,2,3,4,5\n"));
        assert_eq!(
            e,
            "log.csv: row 2 (data row 1): 6 fields, but the header has 5 (extra fields after column 'tau.elbow')"
        );
    }

    #[test]
    fn time_must_increase_strictly() {
        let e = err(&format!("{HEADER}\n0,1,2,3,4\n0.5,1,2,3,4\n0.5,1,2,3,4\n"));
        assert_eq!(
            e,
            "log.csv: row 4 (data row 3), column 't': time 0.5 is not after the previous row's 0.5 (t must increase strictly)"
        );
        let e = err(&format!("{HEADER}\n0,1,2,3,4\n-0.1,1,2,3,4\n"));
        assert!(
            e.contains("row 3 (data row 2)")
                && e.contains("time -0.1")
                && e.contains("previous row's 0"),
            "{e}"
        );
        // Non-uniform steps are fine.
        assert_eq!(
            read(&format!(
                "{HEADER}\n0,1,2,3,4\n0.001,1,2,3,4\n0.0035,1,2,3,4\n"
            ))
            .unwrap()
            .len(),
            3
        );
    }

    #[test]
    fn layout_from_plain_names_and_sample_resizing() {
        let l = LogLayout::from_header("h", ["t", "q.a", "tau.a"], &["a"]).unwrap();
        assert_eq!(
            (
                l.t,
                l.q.clone(),
                l.tau.clone(),
                l.has_dq(),
                l.ncols,
                l.dof()
            ),
            (0, vec![1], vec![2], false, 3, 1)
        );
        // A wrongly sized sample is resized, not a panic.
        let mut log = JointLogReader::new("x", "t,q.a,tau.a\n0,1,2\n".as_bytes(), &["a"]).unwrap();
        let mut s = Sample::new(5);
        assert!(log.next_into(&mut s).unwrap());
        assert_eq!((s.dof(), s.q[0], s.tau[0]), (1, 1.0, 2.0));
        assert!(!log.next_into(&mut s).unwrap());
        assert!(!log.next_into(&mut s).unwrap(), "the end stays the end");
        assert_eq!(log.rows_read(), 1);
    }

    #[test]
    fn open_reports_a_missing_file() {
        let e = JointLogReader::open(Path::new("/nonexistent/dir/log.csv"), &joints()).unwrap_err();
        assert!(matches!(e, LogError::Io { .. }));
        assert!(
            e.to_string()
                .starts_with("/nonexistent/dir/log.csv: cannot read"),
            "{e}"
        );
    }

    /// A pipe whose writer side is the test: reads return only what was fed, and reading past it
    /// is an error (what a blocked stdin would be), so the test fails if the reader reads ahead.
    #[derive(Clone, Default)]
    struct Pipe(Rc<RefCell<VecDeque<Vec<u8>>>>);

    impl Pipe {
        fn feed(&self, s: &str) {
            self.0.borrow_mut().push_back(s.as_bytes().to_vec());
        }
    }

    impl Read for Pipe {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let mut q = self.0.borrow_mut();
            let Some(chunk) = q.front_mut() else {
                return Err(std::io::Error::other("read past the data available so far"));
            };
            if chunk.is_empty() {
                // An empty chunk marks the end of the stream.
                return Ok(0);
            }
            let n = chunk.len().min(buf.len());
            buf[..n].copy_from_slice(&chunk[..n]);
            chunk.drain(..n);
            if chunk.is_empty() {
                q.pop_front();
            }
            Ok(n)
        }
    }

    #[test]
    fn rows_come_out_as_soon_as_they_arrive() {
        let pipe = Pipe::default();
        pipe.feed(&format!("{HEADER}\n0,1,2,3,4\n"));
        let mut log = JointLogReader::new("<stdin>", pipe.clone(), &joints()).unwrap();
        let mut s = Sample::new(2);
        assert!(log.next_into(&mut s).unwrap());
        assert_eq!(s.q[0], 1.0);
        // A row delivered in two pieces.
        pipe.feed("0.001,11,");
        pipe.feed("12,13,14\n");
        assert!(log.next_into(&mut s).unwrap());
        assert_eq!((s.t, s.q[1], s.tau[1]), (0.001, 12.0, 14.0));
        pipe.feed("0.002,21,22,23,24\r\n");
        assert!(log.next_into(&mut s).unwrap());
        assert_eq!(s.tau[0], 23.0);
        pipe.feed("");
        assert!(!log.next_into(&mut s).unwrap());
    }
}
