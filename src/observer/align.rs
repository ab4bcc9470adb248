//! Causal channel alignment (`estimate --delay S`): real logs carry a lag between the torque and
//! the kinematics (issue 14). With the convention of `identify --delay` — τ logged at `t + S`
//! belongs to the kinematics logged at `t` — each incoming row is re-paired from the past only:
//! for `S > 0` the kinematics are read `S` back (linear interpolation between the two logged rows
//! around `t − S`), for `S < 0` the torque is read `|S|` back. The row keeps its own time stamp,
//! so the estimate of a row is available when the row arrives, `|S|` late.

use crate::io::joint_log::Sample;
use std::collections::VecDeque;

/// Re-pairs τ and (q, q̇) of a stream of rows by a fixed delay, causally.
#[derive(Clone, Debug)]
pub struct ChannelDelay {
    delay: f64,
    /// Past rows, oldest first, covering at least `|delay|` before the newest.
    past: VecDeque<Sample>,
}

impl ChannelDelay {
    /// A delay line for `delay` s (see the module docs for the sign).
    pub fn new(delay: f64) -> Self {
        Self {
            delay,
            past: VecDeque::new(),
        }
    }

    /// The delay (s).
    pub fn delay(&self) -> f64 {
        self.delay
    }

    /// Replaces the delayed channel of `row` (the newest row) by its value `|delay|` earlier,
    /// interpolated over the rows seen so far (held at the first row before it). Allocates only
    /// while the history grows to cover the delay.
    pub fn apply(&mut self, row: &mut Sample) {
        if self.delay == 0.0 {
            return;
        }
        let lag = self.delay.abs();
        // keep the rows needed (the newest at or before t − lag, and all after it), recycling
        // the storage of a dropped row for the new one
        let mut spare = None;
        while self.past.len() >= 2 && self.past[1].t <= row.t - lag {
            spare = self.past.pop_front();
        }
        match spare {
            Some(mut s) if s.q.len() == row.q.len() => {
                s.t = row.t;
                s.q.copy_from(&row.q);
                s.dq.copy_from(&row.dq);
                s.has_dq = row.has_dq;
                s.tau.copy_from(&row.tau);
                self.past.push_back(s);
            }
            _ => self.past.push_back(row.clone()),
        }
        let target = row.t - lag;
        let (a, b) = match self.past.iter().position(|s| s.t > target) {
            Some(0) | None => {
                let i = if self.past.len() == 1 || self.past[0].t > target {
                    0
                } else {
                    self.past.len() - 1
                };
                (i, i)
            }
            Some(i) => (i - 1, i),
        };
        let (sa, sb) = (&self.past[a], &self.past[b]);
        let dt = sb.t - sa.t;
        let u = if a == b || dt <= 0.0 {
            0.0
        } else {
            ((target - sa.t) / dt).clamp(0.0, 1.0)
        };
        let lerp = |x: f64, y: f64| x + u * (y - x);
        if self.delay > 0.0 {
            for j in 0..row.q.len() {
                row.q[j] = lerp(sa.q[j], sb.q[j]);
                if row.has_dq {
                    row.dq[j] = lerp(sa.dq[j], sb.dq[j]);
                }
            }
        } else {
            for j in 0..row.tau.len() {
                row.tau[j] = lerp(sa.tau[j], sb.tau[j]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64) -> Sample {
        let mut s = Sample::new(1);
        s.t = t;
        s.q[0] = 2.0 * t;
        s.dq[0] = 3.0 * t;
        s.has_dq = true;
        s.tau[0] = 5.0 * t;
        s
    }

    #[test]
    fn positive_delay_reads_the_kinematics_back_and_leaves_tau() {
        let mut d = ChannelDelay::new(0.0025);
        for k in 0..50 {
            let t = k as f64 * 1e-3;
            let mut s = row(t);
            d.apply(&mut s);
            let back = (t - 0.0025).max(0.0);
            assert!((s.q[0] - 2.0 * back).abs() < 1e-12, "k {k}: {}", s.q[0]);
            assert!((s.dq[0] - 3.0 * back).abs() < 1e-12);
            assert_eq!(s.tau[0], 5.0 * t);
        }
        assert!(d.past.len() <= 5, "history {}", d.past.len());
    }

    #[test]
    fn negative_delay_reads_tau_back_over_uneven_steps() {
        let mut d = ChannelDelay::new(-0.004);
        let mut t = 0.0;
        for k in 0..60 {
            t += if k % 3 == 0 { 2e-3 } else { 1e-3 };
            let mut s = row(t);
            d.apply(&mut s);
            let back = (t - 0.004).max(2e-3);
            assert!((s.tau[0] - 5.0 * back).abs() < 1e-12, "k {k}");
            assert_eq!(s.q[0], 2.0 * t);
        }
    }
}
