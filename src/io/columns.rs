//! Any CSV layout as a joint log: `--columns 'q=actual_q_{i},dq=actual_qd_{i},tau=target_moment_{i},t=timestamp'`
//! maps a recording's own header onto the joint-log names (interfaces.md), and `--time-unit`
//! scales its time column to seconds, so a UR RTDE recording or a pandas export is read without
//! editing.
//!
//! [`ColumnMap::adapt`] wraps the input in a [`Read`] that rewrites the header line (and, with a
//! time unit other than seconds, the time field of each row) and passes every other byte through,
//! line for line: [`crate::io::joint_log::JointLogReader`] then reads it as any joint log, with
//! its checks and its row numbers unchanged.
//!
//! Patterns: `{i}` is the 0-based joint index in the model's coordinate order, `{name}` the joint
//! name. Keys not given keep the joint-log names (`t`, `q.{name}`, `dq.{name}`, `tau.{name}`).

use crate::io::joint_log::{csv_field, RoundTrip};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read};
use thiserror::Error;

/// Why a `--columns` or `--time-unit` value was refused.
#[derive(Debug, Error, PartialEq)]
pub enum ColumnsError {
    /// An entry is not `KEY=PATTERN`, or names an unknown key.
    #[error("--columns {spec}: '{entry}': {reason}")]
    Entry {
        /// The whole option.
        spec: String,
        /// The entry at fault.
        entry: String,
        /// What was expected.
        reason: String,
    },
    /// An unknown time unit.
    #[error("--time-unit {0}: expected ns, us, ms or s")]
    TimeUnit(String),
}

/// One column-name pattern (`actual_q_{i}`, `{name}_pos`).
#[derive(Clone, Debug, PartialEq)]
pub struct Pattern(pub String);

impl Pattern {
    /// The column name of joint `index` named `name`.
    pub fn expand(&self, index: usize, name: &str) -> String {
        self.0
            .replace("{i}", &index.to_string())
            .replace("{name}", name)
    }
}

/// How a recording's columns map onto the joint log's, and its time unit.
#[derive(Clone, Debug, PartialEq)]
pub struct ColumnMap {
    /// Name of the time column.
    pub t: String,
    /// Pattern of the position columns.
    pub q: Pattern,
    /// Pattern of the velocity columns.
    pub dq: Pattern,
    /// Pattern of the torque columns.
    pub tau: Pattern,
    /// Units of the time column per second (1e9 for `ns`): times are divided by it, which
    /// rounds once (1001000000 ns is exactly the double nearest 1.001 s).
    pub units_per_second: f64,
}

impl Default for ColumnMap {
    fn default() -> Self {
        Self {
            t: "t".into(),
            q: Pattern("q.{name}".into()),
            dq: Pattern("dq.{name}".into()),
            tau: Pattern("tau.{name}".into()),
            units_per_second: 1.0,
        }
    }
}

impl ColumnMap {
    /// Parses `--columns` (`KEY=PATTERN,...`, keys `t`, `q`, `dq`, `tau`; `None` or empty: the
    /// joint-log names) and `--time-unit` (`ns`, `us`, `ms`, `s`; `None`: seconds).
    ///
    /// # Errors
    /// [`ColumnsError`] naming the entry at fault.
    pub fn parse(columns: Option<&str>, time_unit: Option<&str>) -> Result<Self, ColumnsError> {
        let mut map = ColumnMap::default();
        let spec = columns.unwrap_or("");
        let bad = |entry: &str, reason: &str| ColumnsError::Entry {
            spec: spec.to_string(),
            entry: entry.to_string(),
            reason: reason.to_string(),
        };
        let mut seen = Vec::new();
        for entry in spec.split(',').map(str::trim).filter(|e| !e.is_empty()) {
            let (key, pattern) = entry
                .split_once('=')
                .ok_or_else(|| bad(entry, "expected KEY=PATTERN"))?;
            let (key, pattern) = (key.trim(), pattern.trim());
            if pattern.is_empty() {
                return Err(bad(entry, "empty pattern"));
            }
            if seen.contains(&key) {
                return Err(bad(entry, "this key is given twice"));
            }
            seen.push(key);
            let per_joint = pattern.contains("{i}") || pattern.contains("{name}");
            match key {
                "t" => map.t = pattern.to_string(),
                "q" | "dq" | "tau" if !per_joint => {
                    return Err(bad(
                        entry,
                        "a joint column's pattern needs {i} (0-based joint index) or {name} (joint name)",
                    ))
                }
                "q" => map.q = Pattern(pattern.into()),
                "dq" => map.dq = Pattern(pattern.into()),
                "tau" => map.tau = Pattern(pattern.into()),
                _ => return Err(bad(entry, "unknown key: expected t, q, dq or tau")),
            }
        }
        map.units_per_second = match time_unit.map(str::trim) {
            None | Some("s") => 1.0,
            Some("ms") => 1e3,
            Some("us") => 1e6,
            Some("ns") => 1e9,
            Some(other) => return Err(ColumnsError::TimeUnit(other.to_string())),
        };
        Ok(map)
    }

    /// Whether the map changes nothing (the joint-log names, seconds).
    pub fn is_identity(&self) -> bool {
        *self == ColumnMap::default()
    }

    /// The recording's column name → the joint log's, for the coordinates `joints`.
    pub fn renames<S: AsRef<str>>(&self, joints: &[S]) -> HashMap<String, String> {
        let mut m = HashMap::new();
        m.insert(self.t.clone(), "t".to_string());
        for (i, j) in joints.iter().enumerate() {
            let j = j.as_ref();
            for (p, prefix) in [(&self.q, "q."), (&self.dq, "dq."), (&self.tau, "tau.")] {
                m.insert(p.expand(i, j), format!("{prefix}{j}"));
            }
        }
        m
    }

    /// Wraps `input` so that it reads as a joint log of `joints` (see the module docs).
    pub fn adapt<R: Read, S: AsRef<str>>(&self, input: R, joints: &[S]) -> ColumnAdapter<R> {
        ColumnAdapter {
            input: BufReader::new(input),
            renames: self.renames(joints),
            scale: self.units_per_second,
            t_field: None,
            header_done: false,
            line: Vec::new(),
            out: Vec::new(),
            pos: 0,
        }
    }
}

/// The [`Read`] of [`ColumnMap::adapt`]: one input line in, one output line out.
#[derive(Debug)]
pub struct ColumnAdapter<R: Read> {
    input: BufReader<R>,
    renames: HashMap<String, String>,
    scale: f64,
    t_field: Option<usize>,
    header_done: bool,
    line: Vec<u8>,
    out: Vec<u8>,
    pos: usize,
}

/// Splits a CSV line into fields (quotes honoured), for the header and the rows whose time is
/// rescaled.
fn fields(line: &str) -> Vec<String> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(line.as_bytes());
    r.records()
        .next()
        .and_then(|rec| rec.ok())
        .map(|rec| rec.iter().map(str::to_string).collect())
        .unwrap_or_default()
}

impl<R: Read> ColumnAdapter<R> {
    /// Rewrites `self.line` into `self.out`.
    fn rewrite(&mut self) {
        self.out.clear();
        self.pos = 0;
        let end = self
            .line
            .iter()
            .rposition(|&b| b != b'\n' && b != b'\r')
            .map_or(0, |p| p + 1);
        let (body, eol) = self.line.split_at(end);
        let Ok(text) = std::str::from_utf8(body) else {
            // not UTF-8: passed on for the joint-log reader to report
            self.out.extend_from_slice(&self.line);
            return;
        };
        if !self.header_done {
            if text.trim().is_empty() {
                self.out.extend_from_slice(&self.line);
                return;
            }
            self.header_done = true;
            let names = fields(text);
            self.t_field = names
                .iter()
                .position(|n| n.trim().trim_start_matches('\u{feff}') == "t")
                .or_else(|| {
                    names.iter().position(|n| {
                        self.renames
                            .get(n.trim().trim_start_matches('\u{feff}'))
                            .is_some_and(|ours| ours == "t")
                    })
                });
            let renamed: Vec<String> = names
                .iter()
                .map(|n| {
                    let key = n.trim().trim_start_matches('\u{feff}');
                    csv_field(self.renames.get(key).map_or(n.as_str(), String::as_str))
                })
                .collect();
            self.out.extend_from_slice(renamed.join(",").as_bytes());
            self.out.extend_from_slice(eol);
            return;
        }
        match self.t_field {
            Some(i) if self.scale != 1.0 && !text.trim().is_empty() => {
                let mut f = fields(text);
                if let Some(v) = f.get_mut(i) {
                    // a field that is no number is left for the reader to report
                    if let Ok(x) = v.trim().parse::<f64>() {
                        *v = RoundTrip(x / self.scale).to_string();
                    }
                }
                let row: Vec<String> = f.iter().map(|s| csv_field(s)).collect();
                self.out.extend_from_slice(row.join(",").as_bytes());
                self.out.extend_from_slice(eol);
            }
            _ => self.out.extend_from_slice(&self.line),
        }
    }
}

impl<R: Read> Read for ColumnAdapter<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.pos == self.out.len() {
            if self.header_done && self.scale == 1.0 {
                // past the header, nothing to rewrite: straight through
                return self.input.read(buf);
            }
            self.line.clear();
            if self.input.read_until(b'\n', &mut self.line)? == 0 {
                return Ok(0);
            }
            self.rewrite();
        }
        let n = buf.len().min(self.out.len() - self.pos);
        buf[..n].copy_from_slice(&self.out[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::joint_log::{JointLogReader, Sample};

    fn joints() -> Vec<String> {
        vec!["shoulder".into(), "elbow".into()]
    }

    fn read(map: &ColumnMap, text: &str) -> Vec<Sample> {
        JointLogReader::new("x.csv", map.adapt(text.as_bytes(), &joints()), &joints())
            .unwrap()
            .read_all()
            .unwrap()
    }

    #[test]
    fn a_ur_style_header_reads_as_the_joint_log() {
        let map = ColumnMap::parse(
            Some("q=actual_q_{i}, dq=actual_qd_{i},tau=target_moment_{i},t=timestamp"),
            None,
        )
        .unwrap();
        let ours = "t,q.shoulder,q.elbow,dq.shoulder,dq.elbow,tau.shoulder,tau.elbow\n\
                    0.5,1,2,3,4,5,6\n0.502,1.5,2.5,3.5,4.5,5.5,6.5\n";
        let theirs = "timestamp,actual_q_0,actual_q_1,actual_qd_0,actual_qd_1,other,target_moment_0,target_moment_1\n\
                      0.5,1,2,3,4,x,5,6\n0.502,1.5,2.5,3.5,4.5,y,5.5,6.5\n";
        assert_eq!(read(&map, theirs), read(&ColumnMap::default(), ours));
    }

    #[test]
    fn names_and_time_units_and_row_numbers_are_kept() {
        let map =
            ColumnMap::parse(Some("q={name}_pos,tau={name}_eff,t=stamp"), Some("ns")).unwrap();
        let text = "stamp,shoulder_pos,elbow_pos,shoulder_eff,elbow_eff\n\
                    1000000000,1,2,3,4\n\n1001000000,1,2,3,4\n1001000000,1,2,3,4\n";
        let mut r =
            JointLogReader::new("x.csv", map.adapt(text.as_bytes(), &joints()), &joints()).unwrap();
        let mut s = Sample::new(2);
        assert!(r.next_into(&mut s).unwrap());
        assert_eq!(s.t, 1.0);
        assert!(r.next_into(&mut s).unwrap());
        assert_eq!(s.t, 1.001);
        let e = r.next_into(&mut s).unwrap_err().to_string();
        assert!(e.contains("row 5") && e.contains("not after"), "{e}");
    }

    #[test]
    fn a_missing_column_is_named_as_the_joint_log_would() {
        let map = ColumnMap::parse(Some("q=pos_{i},tau=eff_{i}"), None).unwrap();
        let text = "t,pos_0,pos_1,eff_0\n0,1,2,3\n";
        let e = JointLogReader::new("x.csv", map.adapt(text.as_bytes(), &joints()), &joints())
            .unwrap_err()
            .to_string();
        assert!(e.contains("tau.elbow"), "{e}");
    }

    #[test]
    fn bad_options_are_named() {
        for (spec, unit, says) in [
            ("q=pos", None, "needs {i}"),
            ("speed=x_{i}", None, "unknown key"),
            ("q", None, "KEY=PATTERN"),
            ("q=a_{i},q=b_{i}", None, "twice"),
            ("", Some("h"), "--time-unit h"),
        ] {
            let e = ColumnMap::parse(Some(spec), unit).unwrap_err().to_string();
            assert!(e.contains(says), "{spec}: {e}");
        }
        assert!(ColumnMap::parse(None, None).unwrap().is_identity());
    }
}
