//! [`LogLayout`]: which column of a joint log holds what, found from its header.

use super::LogError;
use std::collections::HashMap;

/// A header name as it is matched: without surrounding blanks, and without the UTF-8 BOM the csv
/// crate leaves at the start of the first one.
pub(super) fn clean_name((i, s): (usize, &str)) -> &str {
    let s = if i == 0 {
        s.trim_start_matches('\u{feff}')
    } else {
        s
    };
    s.trim()
}

/// Where each signal sits in a joint log's rows: 0-based field indices, in coordinate order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogLayout {
    /// Field of `t`.
    pub t: usize,
    /// Field of `q.<joint>` for each coordinate.
    pub q: Vec<usize>,
    /// Field of `dq.<joint>` for each coordinate, when the log has velocities.
    pub dq: Option<Vec<usize>>,
    /// Field of `tau.<joint>` for each coordinate.
    pub tau: Vec<usize>,
    /// Number of fields in the header (every row must have as many).
    pub ncols: usize,
}

impl LogLayout {
    /// Finds the columns of `joints` (the model's coordinates, in order) in a header.
    ///
    /// `header` is any sequence of column names (`&csv::StringRecord`, `["t", "q.a", ...]`).
    ///
    /// # Errors
    /// [`LogError::Empty`] for an empty header, [`LogError::NoHeader`] when the first row holds
    /// numbers, [`LogError::MissingColumn`] for a missing `t`, `q.<joint>` or `tau.<joint>`,
    /// [`LogError::PartialVelocity`] when only some `dq.<joint>` are there,
    /// [`LogError::DuplicateColumn`] when a needed name appears twice.
    pub fn from_header<'h, I, S>(file: &str, header: I, joints: &[S]) -> Result<Self, LogError>
    where
        I: IntoIterator<Item = &'h str>,
        S: AsRef<str>,
    {
        let names: Vec<&str> = header.into_iter().enumerate().map(clean_name).collect();
        if names.iter().all(|s| s.is_empty()) {
            return Err(LogError::Empty {
                file: file.to_string(),
            });
        }
        let mut index: HashMap<&str, usize> = HashMap::with_capacity(names.len());
        let mut dup: HashMap<&str, (usize, usize)> = HashMap::new();
        for (i, &name) in names.iter().enumerate() {
            if let Some(&first) = index.get(name) {
                dup.entry(name).or_insert((first, i));
            } else {
                index.insert(name, i);
            }
        }
        let joint_list = || {
            joints
                .iter()
                .map(|j| j.as_ref())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let find = |column: &str| -> Result<Option<usize>, LogError> {
            if let Some(&(first, second)) = dup.get(column) {
                return Err(LogError::DuplicateColumn {
                    file: file.to_string(),
                    column: column.to_string(),
                    first: first + 1,
                    second: second + 1,
                });
            }
            Ok(index.get(column).copied())
        };
        let require = |column: String| -> Result<usize, LogError> {
            find(&column)?.ok_or_else(|| {
                if column == "t" && names[0].parse::<f64>().is_ok() {
                    LogError::NoHeader {
                        file: file.to_string(),
                        found: names.iter().take(4).copied().collect::<Vec<_>>().join(","),
                    }
                } else {
                    LogError::MissingColumn {
                        file: file.to_string(),
                        column,
                        joints: joint_list(),
                    }
                }
            })
        };
        let t = require("t".to_string())?;
        let q = joints
            .iter()
            .map(|j| require(format!("q.{}", j.as_ref())))
            .collect::<Result<Vec<_>, _>>()?;
        let tau = joints
            .iter()
            .map(|j| require(format!("tau.{}", j.as_ref())))
            .collect::<Result<Vec<_>, _>>()?;
        let dq_found = joints
            .iter()
            .map(|j| {
                let column = format!("dq.{}", j.as_ref());
                find(&column).map(|i| (column, i))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let present = dq_found.iter().find(|(_, i)| i.is_some());
        let missing = dq_found.iter().find(|(_, i)| i.is_none());
        let dq = match (present, missing) {
            (Some((present, _)), Some((column, _))) => {
                return Err(LogError::PartialVelocity {
                    file: file.to_string(),
                    column: column.clone(),
                    present: present.clone(),
                })
            }
            // Also the zero-joint case: nothing to be missing, nothing present.
            (None, _) => None,
            (Some(_), None) => Some(dq_found.iter().filter_map(|(_, i)| *i).collect()),
        };
        Ok(Self {
            t,
            q,
            dq,
            tau,
            ncols: names.len(),
        })
    }

    /// Number of coordinates.
    pub fn dof(&self) -> usize {
        self.q.len()
    }

    /// Whether the log has `dq.<joint>` columns.
    pub fn has_dq(&self) -> bool {
        self.dq.is_some()
    }
}
