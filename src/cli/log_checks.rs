//! Checks of a joint log's time column as `estimate` streams it: a log whose `t` is in ms (us,
//! ns) although read as s, detected from Δq/Δt against `dq` (`--time-unit` converts it, and
//! when given the unit is not second-guessed), and a `--cutoff-hz` at or above the log's
//! Nyquist frequency.

use super::CliError;
use crate::io::joint_log::Sample;

/// Units a mistaken `t` may be in: name and units per second.
const UNITS: [(&str, f64); 3] = [("ms", 1e3), ("us", 1e6), ("ns", 1e9)];

/// Rows over which Δq/Δt is compared with `dq`.
const UNIT_ROWS: u64 = 200;

/// Watches the first rows of a log.
#[derive(Debug)]
pub struct LogChecks {
    log: String,
    /// `--time-unit` given: the unit is the user's word, not checked.
    unit_given: bool,
    cutoff_hz: Option<f64>,
    rows: u64,
    prev: Option<(f64, Vec<f64>, Vec<f64>)>,
    /// Σ|Δq| and Σ|½(q̇_k + q̇_{k−1})·Δt| over the rows seen.
    moved: f64,
    predicted: f64,
}

impl LogChecks {
    /// Checks for `log` (its `t` already in s; `unit_given`: by `--time-unit`) and a fixed
    /// `cutoff_hz`.
    pub fn new(log: &str, unit_given: bool, cutoff_hz: Option<f64>) -> Self {
        Self {
            log: log.to_string(),
            unit_given,
            cutoff_hz,
            rows: 0,
            prev: None,
            moved: 0.0,
            predicted: 0.0,
        }
    }

    /// Checks one row; call once per row, in order.
    ///
    /// # Errors
    /// A cutoff at or above the Nyquist frequency of the first step, or (unit not given) a `t`
    /// that Δq/Δt shows to be in ms, us or ns.
    pub fn observe(&mut self, s: &Sample) -> Result<(), CliError> {
        self.rows += 1;
        if let Some((t0, q0, dq0)) = &self.prev {
            let dt = s.t - t0;
            if self.rows == 2 {
                if let Some(c) = self.cutoff_hz {
                    // rounded for the message: 0.5 / 0.001 is 500.00000000000006
                    let nyquist = (0.5 / dt * 1e6).round() / 1e6;
                    if c >= nyquist {
                        return Err(CliError::Input(format!(
                            "--cutoff-hz {c}: at or above the Nyquist frequency {nyquist} Hz of {} (rows every {} s, {} Hz): choose a cutoff below {nyquist} Hz",
                            self.log,
                            dt,
                            (1.0 / dt * 1e6).round() / 1e6
                        )));
                    }
                }
            }
            if s.has_dq && !self.unit_given && self.rows <= UNIT_ROWS {
                for j in 0..s.dof() {
                    self.moved += (s.q[j] - q0[j]).abs();
                    self.predicted += (0.5 * (s.dq[j] + dq0[j]) * dt).abs();
                }
                if self.rows == UNIT_ROWS {
                    self.verdict()?;
                }
            }
        }
        match &mut self.prev {
            Some((t, q, dq)) => {
                *t = s.t;
                q.copy_from_slice(s.q.as_slice());
                dq.copy_from_slice(s.dq.as_slice());
            }
            None => self.prev = Some((s.t, s.q.as_slice().to_vec(), s.dq.as_slice().to_vec())),
        }
        Ok(())
    }

    /// At the end of a short log: the unit verdict on what was seen.
    ///
    /// # Errors
    /// As [`LogChecks::observe`].
    pub fn finish(&mut self) -> Result<(), CliError> {
        if !self.unit_given && self.rows < UNIT_ROWS && self.rows > 10 {
            self.verdict()?;
        }
        Ok(())
    }

    /// Δq against ∫q̇ dt: with `t` in ms read as s, Δt is 1000× too long and ∫q̇ dt 1000× Δq.
    fn verdict(&self) -> Result<(), CliError> {
        if self.moved <= 1e-9 || self.predicted <= 0.0 {
            return Ok(());
        }
        let ratio = self.predicted / self.moved;
        for (unit, k) in UNITS {
            if ratio > k / 4.0 && ratio < k * 4.0 {
                return Err(CliError::Input(format!(
                    "{}: column 't' looks like {} rather than s: over the first {} rows the dq columns integrate to {ratio:.3e} times the change of q (Δq/Δt disagrees with dq by ~{k:e}x); pass --time-unit {} (or --time-unit s to read t as seconds anyway)",
                    self.log, unit, self.rows, unit
                )));
            }
        }
        Ok(())
    }
}
