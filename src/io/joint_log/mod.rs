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
#[cfg(test)]
mod split_tests;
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
    src: Records<R>,
    layout: LogLayout,
    /// Header names (cleaned as matched), for the column named in an error.
    header: Vec<String>,
    /// What each column holds, for [`read_fields`].
    slots: Vec<Slot>,
    data_rows: u64,
    prev_t: Option<f64>,
    /// A stream: a last row without a line end is refused as cut.
    streamed: bool,
    /// Every column is a number the log's rows need (no extra column): a row read whole in
    /// one pass holds only numbers, commas and its line end ([`Records::numbers`]).
    numbers_only: bool,
    /// Rows taken by [`read_fields`] (tests: that the one pass is the path of ordinary rows).
    #[cfg(test)]
    one_pass: u64,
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
        let mut src = Records::new(reader);
        src.header(file)?;
        let raw = &src.record;
        let layout = LogLayout::from_header(file, raw, joints)?;
        let header = raw
            .iter()
            .enumerate()
            .map(|f| clean_name(f).to_string())
            .collect();
        let slots = Slot::of(&layout);
        let numbers_only = !slots.contains(&Slot::Skip);
        Ok(Self {
            file: file.to_string(),
            src,
            layout,
            header,
            slots,
            numbers_only,
            data_rows: 0,
            prev_t: None,
            streamed: false,
            #[cfg(test)]
            one_pass: 0,
        })
    }

    /// Marks the input as a stream (stdin, a pipe): a last row that ends without a line end is
    /// then [`LogError::CutRow`] instead of a row, since the writer was stopped inside it. (A
    /// file's last line may lack its line end; a stream's row is complete only with it.)
    pub fn streamed(mut self) -> Self {
        self.streamed = true;
        self
    }

    /// Every row through the csv crate, as if each held a quote: the reference the fast path
    /// is tested against.
    #[cfg(test)]
    fn csv_only(mut self) -> Self {
        self.src.csv_only = true;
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
    /// [`Sample::new`] to keep the loop free of allocation: the row buffers are reused, and grow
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
        let n = self.layout.dof();
        if sample.dof() != n || sample.dq.len() != n || sample.tau.len() != n {
            *sample = Sample::new(n);
        }
        if self.numbers_only {
            // the usual row: read in one pass before the checks of `Records::next`
            let io = |source| LogError::Io {
                file: self.file.clone(),
                source,
            };
            if let Some((t, end, line_end)) = self
                .src
                .numbers(&self.slots, sample, self.streamed)
                .map_err(io)?
            {
                if self.prev_t.is_none_or(|previous| t > previous) {
                    self.src.consume_row(end, line_end);
                    self.data_rows += 1;
                    self.accept_one_pass(sample, t);
                    return Ok(true);
                }
            }
        }
        let row = loop {
            let Some(row) = self.src.next(&self.file)? else {
                return if self.data_rows == 0 {
                    Err(LogError::NoDataRows {
                        file: self.file.clone(),
                    })
                } else {
                    Ok(false)
                };
            };
            // a line of blanks (or a lone '\r') is one empty field: skipped as a blank line
            if !row.blank {
                break row;
            }
        };
        self.data_rows += 1;
        let fields = match &row.text {
            Some(text) => {
                let body = &self.src.lines.buf[text.clone()];
                // a streamed row without its line end is refused below
                if row.line_end || !self.streamed {
                    if let Some(t) = read_fields(body, &self.slots, sample) {
                        if self.prev_t.is_none_or(|previous| t > previous) {
                            self.accept_one_pass(sample, t);
                            return Ok(true);
                        }
                    }
                }
                // a row the one pass does not take: split, and read column by column below,
                // which finds the error and names it
                split_commas(body, &mut self.src.ends);
                Fields::Split {
                    text: body,
                    ends: &self.src.ends,
                }
            }
            None => Fields::Record(&self.src.record),
        };
        let at = Place {
            file: &self.file,
            row: row.line,
            data_row: self.data_rows,
            header: &self.header[..],
            fields,
        };
        let found = at.fields.len();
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
                row: at.row,
                data_row: at.data_row,
                expected: self.layout.ncols,
                found,
                detail,
            });
        }
        if self.streamed && !row.line_end {
            return Err(LogError::CutRow {
                file: self.file.clone(),
                row: at.row,
                data_row: at.data_row,
            });
        }
        let t = at.number(self.layout.t)?;
        if let Some(previous) = self.prev_t {
            if t <= previous {
                return Err(LogError::TimeNotIncreasing {
                    file: self.file.clone(),
                    row: at.row,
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

    /// A row that [`read_fields`] took whole, at time `t` (after the previous row's): `sample`
    /// holds its values; the reader's time and counters follow it.
    #[inline(always)]
    fn accept_one_pass(&mut self, sample: &mut Sample, t: f64) {
        sample.has_dq = self.layout.dq.is_some();
        sample.t = t;
        self.prev_t = Some(t);
        #[cfg(test)]
        {
            self.one_pass += 1;
        }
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

/// Bytes asked of the input per read (the buffer grows only for a longer line).
const CHUNK: usize = 1 << 16;

/// The input as lines: a buffer, filled only when it holds no complete line (so a row is
/// returned as soon as its line end arrives, on a pipe as on a file).
#[derive(Debug)]
struct Lines<R> {
    inner: R,
    buf: Vec<u8>,
    /// The first unconsumed byte of `buf`, and the end of what was read into it.
    start: usize,
    filled: usize,
    /// The input has ended.
    eof: bool,
    /// Offset in the input and line number (from 1) of `buf[start]`.
    byte: u64,
    line: u64,
}

impl<R: Read> Lines<R> {
    /// The end (just past its '\n') of the first line end at or after `from` (offsets from
    /// `start`), reading more input only while there is none; at the end of the input without
    /// one, the end of what is left.
    fn line_end(&mut self, mut from: usize) -> io::Result<usize> {
        loop {
            if let Some(i) = memchr::memchr(b'\n', &self.buf[self.start + from..self.filled]) {
                return Ok(from + i + 1);
            }
            from = self.filled - self.start;
            if self.eof {
                return Ok(from);
            }
            self.fill()?;
        }
    }

    /// One read into the buffer, after moving the unconsumed bytes to its front.
    fn fill(&mut self) -> io::Result<()> {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.filled, 0);
            self.filled -= self.start;
            self.start = 0;
        }
        if self.filled == self.buf.len() {
            self.buf.resize(2 * self.buf.len(), 0);
        }
        loop {
            match self.inner.read(&mut self.buf[self.filled..]) {
                Ok(0) => self.eof = true,
                Ok(n) => self.filled += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
            return Ok(());
        }
    }

    /// Consumes `len` bytes holding `lines` line ends.
    fn consume(&mut self, len: usize, lines: u64) {
        self.start += len;
        self.byte += len as u64;
        self.line += lines;
    }
}

/// The records of a joint log as the csv crate (RFC 4180 quoting, `flexible`, records ending at
/// '\n', no trimming) reads them. A line without a quote is handed over as its text, read in
/// one pass ([`read_fields`]) or split at its commas ([`split_commas`]): what the csv crate's
/// state machine would give, at a fraction of its instructions (without a quote, ',' and '\n'
/// are its only special bytes); a line with a quote, or with bytes
/// that are not UTF-8, goes through the csv crate itself, stamped with the position the crate
/// would be at, so its fields and its errors are the crate's own.
#[derive(Debug)]
struct Records<R> {
    lines: Lines<R>,
    /// Field ends of a split line (offsets in its text).
    ends: Vec<usize>,
    /// The fields of the header, and of a row read by the csv crate.
    record: csv::StringRecord,
    /// The csv crate's reader for those, over a copy of their bytes (made at the header).
    csv: Option<csv::Reader<io::Cursor<Vec<u8>>>>,
    /// Where the csv crate would stand: past the last record (not past the empty lines after
    /// it, which it skips only as it reads the next), with the records read so far. Its errors
    /// are stamped with it.
    pos: csv::Position,
    /// Every record through the csv crate (tests).
    #[cfg(test)]
    csv_only: bool,
}

/// One record of [`Records::next`].
struct Row {
    /// Line of the file (header = 1) where it starts.
    line: u64,
    /// Without a quote: its text's range in the line buffer (read in one pass, or split into
    /// `ends`); else the csv crate's fields, in `record`.
    text: Option<std::ops::Range<usize>>,
    /// One field of blanks only.
    blank: bool,
    /// It ended with '\n' (not at the end of the input).
    line_end: bool,
}

impl<R: Read> Records<R> {
    fn new(inner: R) -> Self {
        Self {
            lines: Lines {
                inner,
                buf: vec![0; CHUNK],
                start: 0,
                filled: 0,
                eof: false,
                byte: 0,
                line: 1,
            },
            ends: Vec::new(),
            record: csv::StringRecord::new(),
            csv: None,
            pos: csv::Position::new(),
            #[cfg(test)]
            csv_only: false,
        }
    }

    /// Skips empty lines (the csv crate skips them before a record); the first line's end, or
    /// `None` at the end of the input.
    fn skip_empty(&mut self) -> io::Result<Option<usize>> {
        loop {
            let end = self.lines.line_end(0)?;
            if end == 0 {
                return Ok(None);
            }
            if end > 1 {
                return Ok(Some(end));
            }
            if self.lines.buf[self.lines.start] != b'\n' {
                return Ok(Some(end)); // a one-byte last line
            }
            self.lines.consume(1, 1);
        }
    }

    /// Reads the header into `record` (as `csv::Reader::headers`: empty for an empty input).
    fn header(&mut self, file: &str) -> Result<(), LogError> {
        let io = |source| LogError::Io {
            file: file.to_string(),
            source,
        };
        self.record.clear();
        if let Some(end) = self.skip_empty().map_err(io)? {
            self.through_csv(file, end)?;
        }
        Ok(())
    }

    /// The next line read in one pass ([`read_fields`]) into `sample`, when it is complete
    /// (ends with '\n', or is the last line of a file that is not `streamed`) and every field
    /// is a number that `read_fields` takes: its `t`, its length and whether it ended with
    /// '\n', for [`Records::consume_row`]; else `None`, with only empty lines consumed, and the
    /// line is read by [`Records::next`]. With no extra column, such a line holds only the bytes
    /// of numbers, commas and a final '\r': no quote and all ASCII, so `next`'s checks of both
    /// are not needed for it.
    fn numbers(
        &mut self,
        slots: &[Slot],
        sample: &mut Sample,
        streamed: bool,
    ) -> io::Result<Option<(f64, usize, bool)>> {
        #[cfg(test)]
        if self.csv_only {
            return Ok(None);
        }
        let Some(end) = self.skip_empty()? else {
            return Ok(None);
        };
        let at = self.lines.start;
        let line_end = self.lines.buf[at + end - 1] == b'\n';
        if streamed && !line_end {
            return Ok(None);
        }
        let body = &self.lines.buf[at..at + end - usize::from(line_end)];
        Ok(read_fields(body, slots, sample).map(|t| (t, end, line_end)))
    }

    /// Consumes the line [`Records::numbers`] read, as [`Records::next`] consumes a line.
    fn consume_row(&mut self, end: usize, line_end: bool) {
        self.lines.consume(end, u64::from(line_end));
        self.pos.set_record(self.pos.record() + 1);
        self.pos.set_byte(self.lines.byte).set_line(self.lines.line);
    }

    /// The next record, or `None` at the end of the input.
    fn next(&mut self, file: &str) -> Result<Option<Row>, LogError> {
        let io = |source| LogError::Io {
            file: file.to_string(),
            source,
        };
        let Some(end) = self.skip_empty().map_err(io)? else {
            return Ok(None);
        };
        let line = self.lines.line;
        let at = self.lines.start;
        let line_end = self.lines.buf[at + end - 1] == b'\n';
        let body = &self.lines.buf[at..at + end - usize::from(line_end)];
        let quoted = memchr::memchr(b'"', body).is_some();
        #[cfg(test)]
        let quoted = quoted || self.csv_only;
        // a line of ASCII is UTF-8: the usual line skips the full check
        let utf8 = is_ascii(body) || std::str::from_utf8(body).is_ok();
        if quoted || !utf8 {
            let line_end = self.through_csv(file, end)?;
            let blank = self.record.len() == 1 && self.record[0].trim().is_empty();
            return Ok(Some(Row {
                line,
                text: None,
                blank,
                line_end,
            }));
        }
        // one field of blanks (a line of blanks holds no comma): not a line that starts visibly
        let blank = !body.first().is_some_and(u8::is_ascii_graphic)
            && std::str::from_utf8(body).is_ok_and(|t| t.trim().is_empty());
        let text = at..at + body.len();
        self.lines.consume(end, u64::from(line_end));
        self.pos.set_record(self.pos.record() + 1);
        self.pos.set_byte(self.lines.byte).set_line(self.lines.line);
        Ok(Some(Row {
            line,
            text: Some(text),
            blank,
            line_end,
        }))
    }

    /// Reads the record that starts at the first unconsumed byte (`end` the end of its first
    /// line) through the csv crate into `record`, and consumes it; whether it ended with '\n'.
    ///
    /// The crate is given the record's lines and, unless the input has ended there, one more
    /// byte: a record that takes that byte goes on past those lines (a quoted line end), and is
    /// read again with one more line.
    fn through_csv(&mut self, file: &str, mut end: usize) -> Result<bool, LogError> {
        let rdr = self.csv.get_or_insert_with(|| {
            csv::ReaderBuilder::new()
                .has_headers(false)
                // Field counts are checked by the caller, to name the row and column.
                .flexible(true)
                // No csv-side trimming: fields are trimmed where they are parsed.
                .trim(csv::Trim::None)
                // Records end at '\n' (a '\r' before it is trimmed with the field). With the
                // default CRLF terminator the csv crate ends a record at '\r' and counts the
                // '\n' into the next record, which shifts every row number of a CRLF file by one.
                .terminator(csv::Terminator::Any(b'\n'))
                .from_reader(io::Cursor::new(Vec::new()))
        });
        let lines = &mut self.lines;
        loop {
            let last = lines.eof && lines.start + end == lines.filled;
            let bytes = rdr.get_mut().get_mut();
            bytes.clear();
            bytes.extend_from_slice(&lines.buf[lines.start..lines.start + end]);
            if !last {
                bytes.push(b'x');
            }
            rdr.seek_raw(io::SeekFrom::Start(0), self.pos.clone())
                .map_err(|e| LogError::from_csv(file, e))?;
            rdr.read_record(&mut self.record)
                .map_err(|e| LogError::from_csv(file, e))?;
            let taken = (rdr.position().byte() - self.pos.byte()) as usize;
            if last || taken <= end {
                let newlines = rdr.position().line() - self.pos.line();
                let line_end = lines.buf[lines.start + taken - 1] == b'\n';
                lines.consume(taken, newlines);
                self.pos.set_record(self.pos.record() + 1);
                self.pos.set_byte(lines.byte).set_line(lines.line);
                return Ok(line_end);
            }
            end = lines.line_end(end).map_err(|source| LogError::Io {
                file: file.to_string(),
                source,
            })?;
        }
    }
}

/// Whether `bytes` are all ASCII, eight at a time: 125 instructions a line of the perf log
/// (callgrind), where `str::from_utf8` took 273 and `<[u8]>::is_ascii` 294.
fn is_ascii(bytes: &[u8]) -> bool {
    let (words, rest) = bytes.as_chunks::<8>();
    let high = words.iter().fold(0, |acc, w| acc | u64::from_le_bytes(*w));
    high & 0x8080_8080_8080_8080 == 0 && rest.is_ascii()
}

/// What a column of the log holds: where [`read_fields`] puts its number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    /// An extra column: not parsed.
    Skip,
    T,
    Q(usize),
    Dq(usize),
    Tau(usize),
}

impl Slot {
    /// The slot of every column of `layout`.
    fn of(layout: &LogLayout) -> Vec<Slot> {
        let mut slots = vec![Slot::Skip; layout.ncols];
        slots[layout.t] = Slot::T;
        for (j, &i) in layout.q.iter().enumerate() {
            slots[i] = Slot::Q(j);
        }
        for (j, &i) in layout.tau.iter().enumerate() {
            slots[i] = Slot::Tau(j);
        }
        for (j, &i) in layout.dq.iter().flatten().enumerate() {
            slots[i] = Slot::Dq(j);
        }
        slots
    }
}

/// A line without quotes read in one pass, left to right: each needed field parsed where it
/// starts ([`fast_float2::parse_partial`] stops at the first byte that cannot continue the
/// number, so no search for the comma after it), an extra one skipped to its comma. Returns
/// `t`, with q, q̇ and τ in `sample` (sized for the layout), when every field is what
/// [`Place::number`] accepts without trimming — a finite number that is the whole field —
/// and the line has exactly one field per column; else `None`, and the row is read again
/// column by column, which finds the fault and names it. Both ways give the same bits: a field
/// taken here is the text `Place::number` would parse, and a partial parse that ends at the
/// field's end is the full parse of it (`fast_float2::parse` is `parse_partial` with that
/// check). (Instructions a row of the perf log: README, "Performance".)
fn read_fields(body: &[u8], slots: &[Slot], sample: &mut Sample) -> Option<f64> {
    let mut t = 0.0;
    let mut at = 0;
    // the vectors as slices once: an index into a slice is one comparison
    let q = sample.q.as_mut_slice();
    let dq = sample.dq.as_mut_slice();
    let tau = sample.tau.as_mut_slice();
    for (k, slot) in slots.iter().enumerate() {
        let rest = &body[at..];
        // one call of the number reader whatever the slot
        let dst = match *slot {
            Slot::Skip => None,
            Slot::T => Some(&mut t),
            Slot::Q(j) => Some(q.get_mut(j)?),
            Slot::Dq(j) => Some(dq.get_mut(j)?),
            Slot::Tau(j) => Some(tau.get_mut(j)?),
        };
        at += match dst {
            Some(v) => finite_prefix(rest, v)?,
            None => memchr::memchr(b',', rest).unwrap_or(rest.len()),
        };
        // the field ends at a comma, the last one at the line's end (or at the '\r' of a CRLF
        // one, which `Place::number` trims)
        if k + 1 == slots.len() {
            if !(at == body.len() || at + 1 == body.len() && body[at] == b'\r') {
                return None;
            }
        } else {
            if body.get(at) != Some(&b',') {
                return None;
            }
            at += 1;
        }
    }
    Some(t)
}

/// The finite number at the start of `text` into `v`, and the length of its text.
#[inline]
fn finite_prefix(text: &[u8], v: &mut f64) -> Option<usize> {
    let (x, len) = fast_float2::parse_partial::<f64, _>(text).ok()?;
    *v = x;
    x.is_finite().then_some(len)
}

/// The field ends of a line without quotes into `ends`: the offset of each comma, then the
/// line's length. Eight bytes a step: the bytes of a word that equal ',' are its zero bytes
/// after an xor, found exactly (no carry from one byte into the next) by the high bit of
/// `!(((x & 0x7f…) + 0x7f…) | x | 0x7f…)` (Warren, "Hacker's Delight", 2nd ed., §6-1).
/// (`memchr`'s iterator took more instructions here: its vector search pays its setup at every
/// comma, about every 20 bytes in a log.)
fn split_commas(body: &[u8], ends: &mut Vec<usize>) {
    const LOW7: u64 = u64::from_le_bytes([0x7f; 8]);
    const COMMAS: u64 = u64::from_le_bytes([b','; 8]);
    ends.clear();
    let (words, rest) = body.as_chunks::<8>();
    for (k, w) in words.iter().enumerate() {
        let x = u64::from_le_bytes(*w) ^ COMMAS;
        let mut hits = !(((x & LOW7) + LOW7) | x | LOW7);
        while hits != 0 {
            ends.push(8 * k + (hits.trailing_zeros() / 8) as usize);
            hits &= hits - 1;
        }
    }
    let base = 8 * words.len();
    ends.extend(
        rest.iter()
            .enumerate()
            .filter(|&(_, &b)| b == b',')
            .map(|(i, _)| base + i),
    );
    ends.push(body.len());
}

/// A row's fields: split here, or read by the csv crate.
enum Fields<'a> {
    /// The text of a line without quotes, and where each field ends in it.
    Split {
        text: &'a [u8],
        ends: &'a [usize],
    },
    Record(&'a csv::StringRecord),
}

impl Fields<'_> {
    fn len(&self) -> usize {
        match self {
            Fields::Split { ends, .. } => ends.len(),
            Fields::Record(r) => r.len(),
        }
    }

    /// Field `i` (`i < len()`).
    fn get(&self, i: usize) -> &[u8] {
        match self {
            Fields::Split { text, ends } => {
                let from = if i == 0 { 0 } else { ends[i - 1] + 1 };
                &text[from..ends[i]]
            }
            Fields::Record(r) => r[i].as_bytes(),
        }
    }
}

/// The row being parsed, for error messages.
struct Place<'a> {
    file: &'a str,
    /// The row's line in the file (header = 1).
    row: u64,
    data_row: u64,
    header: &'a [String],
    fields: Fields<'a>,
}

impl Place<'_> {
    /// Field `i` as a finite number.
    fn number(&self, i: usize) -> Result<f64, LogError> {
        let raw = self.fields.get(i);
        // `trim` (Unicode whitespace) only where an end is not a visible ASCII character: the
        // same text, without the scan for the usual field (a split line is UTF-8: checked whole)
        let bare = |b: Option<&u8>| b.is_some_and(u8::is_ascii_graphic);
        let text = if bare(raw.first()) && bare(raw.last()) {
            raw
        } else {
            std::str::from_utf8(raw).map_or(raw, |s| s.trim().as_bytes())
        };
        match parse_f64(text) {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(LogError::NonFinite {
                file: self.file.to_string(),
                row: self.row,
                data_row: self.data_row,
                column: self.header[i].to_string(),
                value: String::from_utf8_lossy(text).into_owned(),
            }),
            Err(_) => Err(LogError::NotANumber {
                file: self.file.to_string(),
                row: self.row,
                data_row: self.data_row,
                column: self.header[i].to_string(),
                value: String::from_utf8_lossy(text).into_owned(),
            }),
        }
    }
}

/// A field's number: what `text.parse::<f64>()` gives (both correctly rounded, the same syntax:
/// the tests compare them), by the `fast-float2` crate (Lemire's algorithm) in about half the
/// instructions per field (callgrind, `estimate`).
#[inline]
fn parse_f64(text: &[u8]) -> Result<f64, ()> {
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
            let ours = parse_f64(t.as_bytes());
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
