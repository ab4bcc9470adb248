//! The split path of [`JointLogReader`] (lines without a quote, split at their commas) against
//! the csv crate: the reader as it was before that path (every row through `csv::Reader`, kept
//! here as the reference) and the reader with every row sent through the csv crate
//! (`csv_only`), on hand-made corners and on generated logs (proptest), read whole and in small
//! pieces. Values are compared bit for bit, errors by their message.

use super::*;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

/// The reader before the split path, verbatim but for its documentation: `csv::Reader` over
/// the whole input, rows placed from the crate's positions.
mod reference {
    use super::super::layout::clean_name;
    use super::super::{parse_f64, LogError, LogLayout, Sample};
    use std::io::{self, Read};

    pub struct CsvReader<R: Read> {
        file: String,
        reader: csv::Reader<LineEnd<R>>,
        layout: LogLayout,
        header: Vec<String>,
        record: csv::StringRecord,
        data_rows: u64,
        prev_t: Option<f64>,
        pub streamed: bool,
    }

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

    impl<R: Read> CsvReader<R> {
        pub fn new(file: &str, reader: R, joints: &[String]) -> Result<Self, LogError> {
            let mut reader = csv::ReaderBuilder::new()
                .has_headers(true)
                .flexible(true)
                .trim(csv::Trim::None)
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
    }

    struct Place<'a> {
        file: &'a str,
        start_line: u64,
        end_line: u64,
        data_row: u64,
        header: &'a [String],
        record: &'a csv::StringRecord,
    }

    impl Place<'_> {
        fn row(&self) -> u64 {
            let embedded: u64 = self
                .record
                .iter()
                .map(|f| f.bytes().filter(|&b| b == b'\n').count() as u64)
                .sum();
            self.start_line
                .max(self.end_line.saturating_sub(1 + embedded))
        }

        fn number(&self, i: usize) -> Result<f64, LogError> {
            let raw = &self.record[i];
            let bare = |b: Option<&u8>| b.is_some_and(u8::is_ascii_graphic);
            let text = if bare(raw.as_bytes().first()) && bare(raw.as_bytes().last()) {
                raw
            } else {
                raw.trim()
            };
            match parse_f64(text.as_bytes()) {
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
}

/// Input handed out at most `piece` bytes per read (a pipe's short reads).
struct Pieces<'a> {
    bytes: &'a [u8],
    piece: usize,
}

impl Read for Pieces<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.piece.min(buf.len()).min(self.bytes.len());
        buf[..n].copy_from_slice(&self.bytes[..n]);
        self.bytes = &self.bytes[n..];
        Ok(n)
    }
}

/// What a reader gives, row by row, up to its end or its first error: each row's bits (`t`, q,
/// dq when present, τ, and whether dq is there), or the error's message.
type Outcome = Vec<Result<Vec<u64>, String>>;

fn bits(s: &Sample) -> Vec<u64> {
    let dq: &[f64] = if s.has_dq { s.dq.as_slice() } else { &[] };
    std::iter::once(s.t)
        .chain(s.q.iter().copied())
        .chain(dq.iter().copied())
        .chain(s.tau.iter().copied())
        .map(f64::to_bits)
        .chain([u64::from(s.has_dq)])
        .collect()
}

fn drain(mut next: impl FnMut(&mut Sample) -> Result<bool, LogError>) -> Outcome {
    let mut s = Sample::new(2);
    let mut out = Vec::new();
    loop {
        match next(&mut s) {
            Ok(true) => out.push(Ok(bits(&s))),
            Ok(false) => return out,
            Err(e) => {
                out.push(Err(e.to_string()));
                return out;
            }
        }
    }
}

fn joints() -> Vec<String> {
    vec!["shoulder".to_string(), "elbow".to_string()]
}

/// The reference's outcome on `text`.
fn reference(text: &[u8], streamed: bool) -> Outcome {
    match reference::CsvReader::new("log.csv", text, &joints()) {
        Ok(mut r) => {
            r.streamed = streamed;
            drain(|s| r.next_into(s))
        }
        Err(e) => vec![Err(e.to_string())],
    }
}

/// This reader's outcome on `text`, given `piece` bytes per read, through the csv crate only
/// or not.
fn ours(text: &[u8], streamed: bool, piece: usize, csv_only: bool) -> Outcome {
    let input = Pieces { bytes: text, piece };
    match JointLogReader::new("log.csv", input, &joints()) {
        Ok(r) => {
            let r = if csv_only { r.csv_only() } else { r };
            let mut r = if streamed { r.streamed() } else { r };
            drain(|s| r.next_into(s))
        }
        Err(e) => vec![Err(e.to_string())],
    }
}

/// Every way of reading `text` gives the reference's outcome.
fn agree(text: &[u8]) {
    for streamed in [false, true] {
        let want = reference(text, streamed);
        for piece in [usize::MAX, 1, 7, 64] {
            for csv_only in [false, true] {
                let got = ours(text, streamed, piece, csv_only);
                assert_eq!(
                    got,
                    want,
                    "{:?} (streamed {streamed}, {piece} bytes per read, csv only {csv_only})",
                    String::from_utf8_lossy(text)
                );
            }
        }
    }
}

/// The word-at-a-time comma search finds exactly the commas, whatever the bytes around them
/// (those that differ from ',' by one bit, or by the high bit alone, included), at every
/// offset from a word's start.
#[test]
fn commas_are_found_exactly() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let alphabet = [
        b',',
        b',' ^ 0x80,
        b',' ^ 1,
        b',' + 1,
        0,
        0xff,
        b'1',
        b'.',
        0x7f,
        0x80,
    ];
    let mut ends = Vec::new();
    for len in 0..80 {
        for _ in 0..200 {
            let body: Vec<u8> = (0..len)
                .map(|_| match rng.random_range(0..3) {
                    0 => rng.random::<u8>(),
                    _ => alphabet[rng.random_range(0..alphabet.len())],
                })
                .collect();
            split_commas(&body, &mut ends);
            let want: Vec<usize> = (0..len).filter(|&i| body[i] == b',').chain([len]).collect();
            assert_eq!(ends, want, "{body:?}");
        }
    }
}

/// The word-at-a-time ASCII test is std's, with a high bit at every offset of lines of every
/// length.
#[test]
fn ascii_is_found_exactly() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    for len in 0..70 {
        let line: Vec<u8> = (0..len).map(|_| rng.random_range(0..0x80u8)).collect();
        assert!(is_ascii(&line));
        for i in 0..len {
            let mut bad = line.clone();
            bad[i] |= 0x80;
            assert!(!is_ascii(&bad), "{len} {i}");
        }
    }
}

const HEADER: &str = "t,q.shoulder,q.elbow,tau.shoulder,tau.elbow";

#[test]
fn split_and_csv_paths_agree_on_corners() {
    let long = format!("0.{}", "3".repeat(800));
    let long_int = format!("1{}", "0".repeat(400));
    let rows = [
        // plain, spaces, exponents, signs, subnormals, very long numbers
        "0,1,2,3,4".to_string(),
        " 0 , 1.5e3 ,-2E-2,+3, 4 ".to_string(),
        "0,4.9e-324,2.2250738585072011e-308,1e-320,-0".to_string(),
        format!("0,{long},{long_int},1e308,1.7976931348623157e308"),
        "0,1e400,2,3,4".to_string(),
        "0,1e-400,2,3,4".to_string(),
        // not numbers, non-finite values as today
        "0,nan,2,3,4".to_string(),
        "0,1,inf,3,4".to_string(),
        "0,1,2,-Infinity,4".to_string(),
        "0,1,2,3,NaN".to_string(),
        "0,1,2,3,abc".to_string(),
        "0,1,,3,4".to_string(),
        "0,1,2,3,4,".to_string(),
        "0,1,2,3,".to_string(),
        "0,1,2".to_string(),
        ",,,,".to_string(),
        "0,1 2,2,3,4".to_string(),
        "0,\u{a0}1\u{a0},2,3,4".to_string(),
        "0,1,2,3,4\u{2003}".to_string(),
        "0,١,2,3,4".to_string(),
        // quotes: whole fields, inside fields, doubled, unclosed, across lines
        "\"0\",1,\"2\",3,4".to_string(),
        "0,\" 1 \",2,3,4".to_string(),
        "0,\"1,5\",2,3,4".to_string(),
        "0,1\"5,2,3,4".to_string(),
        "0,\"1\"\"\",2,3,4".to_string(),
        "0,\"1\"5,2,3,4".to_string(),
        "0,1,2,3,\"4\n\"".to_string(),
        "0,1,2,3,\"4".to_string(),
        "\"\"".to_string(),
        "\"0\n,1\",2,3,4".to_string(),
        // what the one pass stops at: a number followed by more text, blanks or a '\r' before
        // a comma, a cut exponent, infinity spelt out, many digits
        "0,1e5x,2,3,4".to_string(),
        "0,1.5 ,2,3,4".to_string(),
        "0,1\r,2,3,4".to_string(),
        "0,1e,2,3,4".to_string(),
        "0,1e+,2,3,4".to_string(),
        "0,1,infinity,3,4".to_string(),
        "0,1,2,3,4\r\r".to_string(),
        "0,1,2,3,4 \r".to_string(),
        format!("0,0.{},2,3,4", "1".repeat(40)),
        "0,-.5,+5.,1E-3,4e0".to_string(),
    ];
    for row in &rows {
        for end in ["\n", "\r\n", ""] {
            agree(format!("{HEADER}\n{row}{end}").as_bytes());
            agree(format!("{HEADER}{end}0,1,2,3,4{end}{row}{end}0.5,1,2,3,4{end}").as_bytes());
            // after blank lines, lines of blanks and lone '\r' (an empty line right before
            // only a row with its line end, not one whose open quote runs to the end of the
            // input: `a_last_row_after_empty_lines_is_placed_on_its_line`)
            let open_quote = row.matches('"').count() % 2 == 1;
            let gap = if end.is_empty() || open_quote {
                "\n \n"
            } else {
                "\n\n"
            };
            agree(format!("{HEADER}\n\n\n \n\r\n0,1,2,3,4{gap}{row}{end}").as_bytes());
        }
    }
    // headers: quoted names, a BOM, blank lines before, CRLF, extra columns with quotes
    for text in [
        "",
        "\n\n",
        "  \n",
        "t,q.shoulder,q.elbow,tau.shoulder\n0,1,2,3\n",
        "0,1,2,3,4\n",
        "\"t\",\"q.shoulder\",q.elbow,\"tau.shoulder\",tau.elbow\n0,1,2,3,4\n",
        "\u{feff}t,q.shoulder,q.elbow,tau.shoulder,tau.elbow\r\n0,1,2,3,4\r\n",
        "\n\nt,q.shoulder,q.elbow,tau.shoulder,tau.elbow\n0,1,2,3,4\n",
        "t,\"q.shou\nlder\",q.elbow,tau.shoulder,tau.elbow\n0,1,2,3,4\n",
        "t,q.shoulder,q.elbow,tau.shoulder,tau.elbow,\"a, note\"\n0,1,2,3,4,\"x\ny\"\n1,1,2,3,4,\n2,1,2,3,x,\"\"\n",
        "t,q.shoulder,q.elbow,tau.shoulder,tau.elbow,note\n0,1,2,3,4,\"a\n\nb\"\n\n\n1,1,2,3,x,\n",
        "t,q.shoulder,q.elbow,tau.shoulder,tau.elbow\n",
        "t,q.shoulder,q.elbow,tau.shoulder,tau.elbow",
        "t,q.shoulder,q.elbow,tau.shoulder,tau.elbow\n\n \n",
        // columns in another order, extra ones first, between and last (empty or not)
        "note,tau.elbow,q.elbow,t,x,tau.shoulder,q.shoulder\na,4,2,0,,3,1\n,4,2,1,y,3,1\n,4,2,2,y,3,1,\n",
        "q.shoulder,tau.elbow,t,q.elbow,tau.shoulder,x\r\n1,4,0,2,3,\r\n1,4,1,2,3,z\r\n1,4,1,2,3,z\r\n",
    ] {
        agree(text.as_bytes());
    }
    // bytes that are not UTF-8: in a needed column, in an extra one, in the header, quoted
    let mut bad = Vec::new();
    for row in [
        &b"0,1,\xff,3,4"[..],
        b"0,1,2,3,4,\xc3",
        b"0,1,2,3,4,\"\xe2\x82\"",
        b"\xef\xbb\xbf0,1,2,3,4",
    ] {
        bad.clear();
        bad.extend_from_slice(format!("{HEADER},note\n0,1,2,3,4,a\n\n").as_bytes());
        bad.extend_from_slice(row);
        bad.extend_from_slice(b"\n1,1,2,3,4,b\n");
        agree(&bad);
    }
    agree(b"t,q.shoulder,q.el\xffbow,tau.shoulder,tau.elbow\n0,1,2,3,4\n");
}

/// The rows of a log as `simulate` writes it, and with CRLF line ends, columns reordered and
/// an extra column, are read in one pass ([`read_fields`]), with the bits of the reference.
#[test]
fn ordinary_rows_take_the_one_pass() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let mut plain = format!("{HEADER}\n");
    let mut other = String::from("tau.elbow,t,note,q.shoulder,tau.shoulder,q.elbow\r\n");
    for k in 0..500 {
        let v: Vec<String> = (0..4)
            .map(|_| format!("{}", rng.random_range(-5.0..5.0)))
            .collect();
        let t = format!("{}", k as f64 * 1e-3);
        plain.push_str(&format!("{t},{},{},{},{}\n", v[0], v[1], v[2], v[3]));
        let note = if k % 2 == 0 { "" } else { "n" };
        other.push_str(&format!(
            "{},{t},{note},{},{},{}\r\n",
            v[3], v[0], v[2], v[1]
        ));
    }
    for text in [plain, other] {
        let want = reference(text.as_bytes(), false);
        let mut r = JointLogReader::new("log.csv", text.as_bytes(), &joints()).unwrap();
        assert_eq!(drain(|s| r.next_into(s)), want);
        assert_eq!((r.one_pass, want.len()), (500, 500));
    }
}

/// Lines longer than the reader's buffer (it grows), split and quoted.
#[test]
fn lines_longer_than_the_buffer() {
    let note = "n".repeat(3 * CHUNK);
    let text = format!(
        "{HEADER},note\n0,1,2,3,4,{note}\n1,1,2,3,4,\"{note}\n{note}\"\n2,1,2,3,x,{note}\n"
    );
    let want = reference(text.as_bytes(), false);
    assert_eq!(want.len(), 3, "two rows and the error");
    for piece in [usize::MAX, 1000] {
        for csv_only in [false, true] {
            assert_eq!(ours(text.as_bytes(), false, piece, csv_only), want);
        }
    }
}

/// Where the reference's row was one line early, and why this reader's is not: blank lines
/// right before a last row without a line end (the csv crate stamps the record with the line
/// where its read began, before those lines, and ends it without a line end to count from).
#[test]
fn a_last_row_after_empty_lines_is_placed_on_its_line() {
    let text = format!("{HEADER}\n0,1,2,3,4\n\n\n0.5,1,2,3,x");
    let e = ours(text.as_bytes(), false, usize::MAX, false);
    assert_eq!(
        e.last().unwrap().as_ref().unwrap_err(),
        "log.csv: row 5 (data row 2), column 'tau.elbow': expected a number, found \"x\""
    );
    let old = reference(text.as_bytes(), false);
    assert!(old
        .last()
        .unwrap()
        .as_ref()
        .unwrap_err()
        .contains("row 4 (data row 2)"));
}

/// A generated field: numbers written every way a log may hold them, and text that is not one.
fn field() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => any::<u64>().prop_map(|b| format!("{}", f64::from_bits(b))),
        2 => any::<u64>().prop_map(|b| format!("{:e}", f64::from_bits(b))),
        4 => (-1e3f64..1e3).prop_map(|x| format!("{x}")),
        1 => (-1e3f64..1e3, 0usize..30).prop_map(|(x, d)| format!("{x:.d$}")),
        1 => (0u64..(1 << 52)).prop_map(|b| format!("{:e}", f64::from_bits(b))),
        1 => (-1e3f64..1e3).prop_map(|x| format!(" {x}\u{a0}")),
        1 => (-1e3f64..1e3).prop_map(|x| format!("\"{x}\"")),
        1 => prop::sample::select(vec![
            "", " ", "nan", "-inf", "inf", "1e400", "abc", "1,", "\"1,5\"", "\"a\nb\"",
            "\"\"", "1\"", "+.5", "5.", "1e", "0x1", "\r",
        ])
        .prop_map(String::from),
    ]
}

/// A generated log: a header (some extra columns), rows of 3 to 7 fields (5 expected), line
/// ends LF or CRLF, blank lines, increasing or repeated times, with or without a last line end.
fn log() -> impl Strategy<Value = Vec<u8>> {
    let row = (
        0u8..4,
        prop::collection::vec(field(), 2..6),
        prop::sample::select(vec!["\n", "\r\n", "\n\n", "\n \n", "\r\n\r\n"]),
    );
    (
        any::<bool>(),
        prop::collection::vec(row, 0..12),
        any::<bool>(),
    )
        .prop_map(|(note, rows, last_end)| {
            let mut text = String::from(HEADER);
            if note {
                text.push_str(",note");
            }
            text.push('\n');
            let n = rows.len();
            for (k, (t, fields, end)) in rows.into_iter().enumerate() {
                // t: mostly increasing; sometimes repeated or not a number
                match t {
                    0 => text.push_str(&format!("{}", k as f64 * 1e-3)),
                    1 => text.push_str(&format!("{}e-3", k)),
                    2 => text.push_str(&format!("\"{k}\"")),
                    _ => text.push_str(&format!("{}", (k / 2) as f64)),
                }
                for f in fields {
                    text.push(',');
                    text.push_str(&f);
                }
                if k + 1 < n || last_end {
                    // no empty line right before a last row without its line end, where the
                    // reference's row is one line early (`a_last_row_after_empty_lines_…`)
                    let end = if k + 2 == n && !last_end && end.starts_with("\n\n") {
                        "\n"
                    } else {
                        end
                    };
                    text.push_str(end);
                }
            }
            text.into_bytes()
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// On generated logs every way of reading agrees with the reference, row by row and bit
    /// by bit, error for error.
    #[test]
    fn split_and_csv_paths_agree_on_generated_logs(text in log(), piece in 1usize..40) {
        for streamed in [false, true] {
            let want = reference(&text, streamed);
            for (piece, csv_only) in [(usize::MAX, false), (piece, false), (piece, true)] {
                prop_assert_eq!(ours(&text, streamed, piece, csv_only), want.clone());
            }
        }
    }
}
