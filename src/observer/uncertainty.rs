//! The standard deviation of the estimated external torque, `tau_ext_sd.<joint>` of `estimate`
//! (issue 14, "Uncertainty"): how large a reading of τ̂_ext the fitted model's own error explains,
//! so that a user can tell a 0.5 N m contact from model error and noise (as KUKA's
//! `getForceInaccuracy` does).
//!
//! In free motion every estimated torque is model error plus noise. `identify` fits, per joint,
//! the variance of its residual as a function of the joint's speed, `σ_j² = c0_j + c1_j·q̇_j²`
//! (friction and unmodelled dynamics grow with speed; [`ResidualModel`], carried in the fit
//! JSON), and the estimator reports `σ_j` at each row from the measured q̇ (or q's difference
//! where the log has no q̇). Calibration (3σ exceeded on ≤ 1 % of free-motion samples) is checked
//! on held-out data, not assumed.
//!
//! # The sd at the observer's cutoff
//! The fit's own residual is seen through identify's zero-phase 5 Hz filter; τ̂_ext passes
//! whatever the observer's cutoff lets through, and the sensors' noise rises with it (on the
//! real Panda that residual's 3σ was exceeded on 0.68 % of the held-out rows at 2 Hz but on
//! 20 % at 6.9 Hz and 70 % at 20 Hz). So `identify --json` also runs the causal estimator itself
//! over its own window ([`free_motion_levels`]: the fitted model, `estimate`'s default filter
//! order, a forced cutoff) at each cutoff of a logarithmic grid over [`CALIBRATION_RANGE_HZ`],
//! and fits `c0 + c1·q̇²` to τ̂_ext² there ([`CutoffLevel`]), scaled so that |τ̂_ext| > 3·sd on
//! [`TRAINING_EXCEED_SHARE`] of those rows: a quantile calibration, since model error is not
//! Gaussian. Its tail is bursty (on the real Panda, stretches of 0.2–0.3 s at a motion's start,
//! reversals and stop), so a window holds few independent bursts and the share is small (0.1 %:
//! on the Panda log 0.5 %, 0.2 % and 0.15 % left 2.2 %, 1.2 % and 1.1 % of the held-out rows of
//! its worst joint above 3·sd at 6.9 Hz). The sd is never below the fit's own residual model
//! (identify's 5 Hz filter) as it is expected on unseen rows: times Akaike's final prediction
//! error factor `(1 + p/N)/(1 − p/N)` ([`prediction_factor`]; `p` the fitted parameters, `N` the
//! residual's independent samples, `2·ENBW·T` as identify counts them for its sds). At low
//! cutoffs the estimator's in-sample error understates the model error of unseen motion: on the
//! Panda (p = 64, N = 122, factor 3.20) the stop at the end of the log, which no training row
//! shows, put 4.2 % of panda_joint2's held-out rows above the table's 3·sd at 2 Hz, 1.3 % above
//! the uncorrected floor at 2.32 Hz and 2.5 % at 3.3 Hz (0 % with the factor).
//! `estimate` interpolates the table at its cutoff, linearly in
//! log-cutoff and log-variance ([`ResidualModel::at_cutoff`]); the per-joint mean square of each
//! level is the measured free-motion error that the bandwidth chooser weighs against lag
//! ([`crate::observer::bandwidth`]). Fit files without the table (`by_cutoff`) keep the
//! 5 Hz model at every cutoff.

use super::align::ChannelDelay;
use super::Estimator;
use crate::io::joint_log::Sample;
use serde::{Deserialize, Serialize};

/// The cutoffs `identify` calibrates the sd at: this range (Hz), logarithmically.
pub const CALIBRATION_RANGE_HZ: [f64; 2] = [1.0, 80.0];

/// Points of the calibration grid over [`CALIBRATION_RANGE_HZ`] (a ratio of 1.49 between
/// neighbours).
pub const CALIBRATION_CUTOFFS: usize = 12;

/// The share of the calibration rows on which |τ̂_ext| may exceed 3·sd (module docs).
pub const TRAINING_EXCEED_SHARE: f64 = 0.001;

/// The cutoffs of the calibration grid (Hz), ascending.
pub fn calibration_cutoffs() -> impl Iterator<Item = f64> {
    let [lo, hi] = CALIBRATION_RANGE_HZ;
    (0..CALIBRATION_CUTOFFS)
        .map(move |i| lo * (hi / lo).powf(i as f64 / (CALIBRATION_CUTOFFS - 1) as f64))
}

/// The least-squares fit of `e² ≈ c0 + c1·w` (`w = q̇²`) from the sums over `m` rows: `w1 = Σw`,
/// `w2 = Σw²`, `s0 = Σe²`, `sw = Σw·e²`. Both coefficients stay ≥ 0: where the fit gives a
/// negative slope the variance is constant (the mean), where it gives a negative level the whole
/// variance grows with speed above a floor of 1 % of the mean.
pub fn variance_model(m: f64, w1: f64, w2: f64, s0: f64, sw: f64) -> [f64; 2] {
    let m = m.max(1.0);
    let det = m * w2 - w1 * w1;
    let mean = s0 / m;
    if det > 1e-12 * m * w2.max(1e-300) {
        let c1 = (m * sw - w1 * s0) / det;
        let c0 = (w2 * s0 - w1 * sw) / det;
        if c1 >= 0.0 && c0 > 0.0 {
            return [c0, c1];
        }
        if c1 >= 0.0 {
            // the whole variance grows with speed: keep a floor of 1 % of the mean
            return [
                0.01 * mean,
                ((s0 - 0.01 * mean * m) / w1.max(1e-300)).max(0.0),
            ];
        }
    }
    [mean.max(1e-300), 0.0]
}

/// The residual variance model of a fit, per joint (the JSON field `tau_ext_sd` of
/// `identify --json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResidualModel {
    /// The coordinates, in order.
    pub joints: Vec<String>,
    /// `c0` per joint: the variance at rest (N² m² or N²), of the fit's filtered residual.
    pub variance_at_rest: Vec<f64>,
    /// `c1` per joint: the variance's growth with the squared speed (N² m² s² / rad², ...).
    pub variance_per_speed2: Vec<f64>,
    /// The model of τ̂_ext itself at each observer cutoff, ascending (module docs); empty in
    /// fit files written before it: the filtered residual's model then serves every cutoff.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub by_cutoff: Vec<CutoffLevel>,
    /// How much larger the residual's variance is on unseen rows than on the fit's own: Akaike's
    /// final prediction error factor `(1 + p/N)/(1 − p/N)`, `p` the fitted parameters, `N` the
    /// residual's independent samples (module docs); 1 in fit files written before it.
    #[serde(default = "unit_factor")]
    pub prediction_factor: f64,
}

fn unit_factor() -> f64 {
    1.0
}

/// Akaike's final prediction error factor `(1 + p/N)/(1 − p/N)` for `p` parameters fitted to
/// `N` independent samples, `p/N` capped at 0.8 (a factor of 9: a fit with more parameters
/// than that is not worth an sd).
pub fn prediction_factor(p: usize, independent_samples: f64) -> f64 {
    let r = (p as f64 / independent_samples.max(1.0)).min(0.8);
    (1.0 + r) / (1.0 - r)
}

/// The free-motion error of the estimator at one cutoff, measured on the fit's own window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CutoffLevel {
    /// The observers' cutoff (Hz).
    pub cutoff_hz: f64,
    /// `c0` per joint of τ̂_ext's variance (quantile-scaled, module docs).
    pub variance_at_rest: Vec<f64>,
    /// `c1` per joint.
    pub variance_per_speed2: Vec<f64>,
    /// The mean square of τ̂_ext per joint over the calibration rows (N² m²).
    pub mean_square: Vec<f64>,
}

/// Where `hz` falls on the `len` ascending cutoffs `cutoff(i)`: `(i, k, w)` with the value
/// `(1 − w)·v_i + w·v_k`, `w` linear in log-cutoff, clamped to the ends.
fn bracket(len: usize, cutoff: impl Fn(usize) -> f64, hz: f64) -> (usize, usize, f64) {
    if len == 0 || hz.is_nan() || hz <= cutoff(0) {
        return (0, 0, 0.0);
    }
    let last = len - 1;
    if hz >= cutoff(last) {
        return (last, last, 0.0);
    }
    let k = (1..len).find(|&k| cutoff(k) > hz).unwrap_or(last);
    let (a, b) = (cutoff(k - 1), cutoff(k));
    (k - 1, k, (hz / a).ln() / (b / a).ln())
}

/// Between two positive values, geometric (variances grow as powers of the cutoff); else
/// linear.
fn blend(a: f64, b: f64, w: f64) -> f64 {
    if a > 0.0 && b > 0.0 {
        a.powf(1.0 - w) * b.powf(w)
    } else {
        a + (b - a) * w
    }
}

/// `values` (one per entry of the ascending `cutoffs`) at `hz`: linear in log-cutoff and
/// log-value, clamped to the ends.
pub fn interpolate_in_log_cutoff(cutoffs: &[f64], values: &[f64], hz: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let (i, k, w) = bracket(cutoffs.len().min(values.len()), |i| cutoffs[i], hz);
    blend(values[i], values[k], w)
}

impl ResidualModel {
    /// Checks the model against the estimator's coordinates.
    ///
    /// # Errors
    /// A message naming the mismatch (joint names, lengths, a negative or non-finite entry, a
    /// cutoff table out of order).
    pub fn check(&self, joints: &[String]) -> Result<(), String> {
        if self.joints != joints {
            return Err(format!(
                "tau_ext_sd: fitted for joints [{}], the model has [{}]",
                self.joints.join(", "),
                joints.join(", ")
            ));
        }
        let n = joints.len();
        let ok = |v: &f64| v.is_finite() && *v >= 0.0;
        let lists = |c0: &[f64], c1: &[f64], what: &str| {
            if c0.len() != n || c1.len() != n {
                return Err(format!("tau_ext_sd{what}: expected {n} entries per list"));
            }
            if !c0.iter().all(ok) || !c1.iter().all(ok) {
                return Err(format!(
                    "tau_ext_sd{what}: variances must be finite and >= 0"
                ));
            }
            Ok(())
        };
        lists(&self.variance_at_rest, &self.variance_per_speed2, "")?;
        if !(self.prediction_factor.is_finite() && self.prediction_factor >= 1.0) {
            return Err(format!(
                "tau_ext_sd: prediction_factor {} must be a finite number >= 1",
                self.prediction_factor
            ));
        }
        let mut prev = 0.0;
        for (i, l) in self.by_cutoff.iter().enumerate() {
            let what = format!(".by_cutoff[{i}]");
            if !(l.cutoff_hz.is_finite() && l.cutoff_hz > prev) {
                return Err(format!(
                    "tau_ext_sd{what}: cutoff_hz {} must be positive and above the previous entry's",
                    l.cutoff_hz
                ));
            }
            prev = l.cutoff_hz;
            lists(&l.variance_at_rest, &l.variance_per_speed2, &what)?;
            lists(&l.mean_square, &l.mean_square, &what)?;
        }
        Ok(())
    }

    /// `c0` and `c1` per joint at the observer cutoff `hz` (module docs; the filtered
    /// residual's model without a table). Allocates nothing.
    pub fn at_cutoff(&self, hz: f64, c0: &mut [f64], c1: &mut [f64]) {
        if self.by_cutoff.is_empty() {
            c0.copy_from_slice(&self.variance_at_rest);
            c1.copy_from_slice(&self.variance_per_speed2);
            return;
        }
        let table = &self.by_cutoff;
        let (i, k, w) = bracket(table.len(), |i| table[i].cutoff_hz, hz);
        let (a, b) = (&self.by_cutoff[i], &self.by_cutoff[k]);
        for j in 0..c0.len() {
            c0[j] = blend(a.variance_at_rest[j], b.variance_at_rest[j], w);
            c1[j] = blend(a.variance_per_speed2[j], b.variance_per_speed2[j], w);
        }
    }

    /// The measured free-motion error per cutoff: the cutoffs (Hz) and the mean square of τ̂_ext
    /// summed over the joints (N² m²); empty without a table.
    pub fn free_motion_error(&self) -> (Vec<f64>, Vec<f64>) {
        self.by_cutoff
            .iter()
            .map(|l| (l.cutoff_hz, l.mean_square.iter().sum::<f64>()))
            .unzip()
    }
}

/// The speed of joint `j` at a row: measured, or q's backward difference from `prev`.
fn speed(j: usize, t: f64, q: &[f64], dq: Option<&[f64]>, prev: &Option<(f64, Vec<f64>)>) -> f64 {
    match (dq, prev) {
        (Some(dq), _) => dq[j],
        (None, Some((t0, q0))) if t > *t0 => (q[j] - q0[j]) / (t - t0),
        _ => 0.0,
    }
}

/// Remembers `(t, q)` as the previous row (allocates on the first row only).
fn remember(prev: &mut Option<(f64, Vec<f64>)>, t: f64, q: &[f64]) {
    match prev {
        Some((t0, q0)) => {
            *t0 = t;
            q0.copy_from_slice(q);
        }
        None => *prev = Some((t, q.to_vec())),
    }
}

/// One level of the table from τ̂_ext and the speeds at the calibration rows (row-major, `n`
/// joints): the variance model fitted to τ̂_ext², then scaled so that |τ̂_ext| > 3·sd on
/// [`TRAINING_EXCEED_SHARE`] of the rows (module docs).
pub fn fit_level(cutoff_hz: f64, n: usize, tau_ext: &[f64], speed: &[f64]) -> CutoffLevel {
    let rows = tau_ext.len() / n.max(1);
    let mut level = CutoffLevel {
        cutoff_hz,
        variance_at_rest: vec![0.0; n],
        variance_per_speed2: vec![0.0; n],
        mean_square: vec![0.0; n],
    };
    let mut ratio = Vec::with_capacity(rows);
    for j in 0..n {
        let (mut w1, mut w2, mut s0, mut sw) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..rows {
            let (e2, w) = (tau_ext[i * n + j].powi(2), speed[i * n + j].powi(2));
            w1 += w;
            w2 += w * w;
            s0 += e2;
            sw += w * e2;
        }
        let [mut c0, mut c1] = variance_model(rows as f64, w1, w2, s0, sw);
        ratio.clear();
        ratio.extend((0..rows).map(|i| {
            let var = c0 + c1 * speed[i * n + j].powi(2);
            tau_ext[i * n + j].abs() / var.max(1e-300).sqrt()
        }));
        // the quantile: the entry a full sort puts at its index (a total order, so the same
        // value), selected in linear time (issue 17: the sort was a sixth of the calibration)
        let at = (((1.0 - TRAINING_EXCEED_SHARE) * rows as f64).ceil() as usize)
            .saturating_sub(1)
            .min(rows.saturating_sub(1));
        let quantile =
            (at < ratio.len()).then(|| *ratio.select_nth_unstable_by(at, f64::total_cmp).1);
        if let Some(r) = quantile {
            let k2 = (r / 3.0).powi(2);
            if k2.is_finite() && k2 > 0.0 {
                c0 *= k2;
                c1 *= k2;
            }
        }
        level.variance_at_rest[j] = c0;
        level.variance_per_speed2[j] = c1;
        level.mean_square[j] = s0 / rows.max(1) as f64;
    }
    level
}

/// The table of [`ResidualModel::by_cutoff`] (module docs): for each cutoff of the calibration
/// grid, `build(cutoff)` makes the estimator (`estimate`'s, with that cutoff forced), which runs
/// over `samples` (the fit's window, τ re-paired by `delay_s` as `estimate --delay` does), and
/// [`fit_level`] fits its τ̂_ext over every row: the estimator starts in the steady state of its
/// first row (no start-up transient), and the start of a motion from rest holds model error
/// that its end will show too. Levels with fewer than 100 rows are left out.
///
/// # Errors
/// What `build` or the estimator reports.
pub fn free_motion_levels(
    samples: &[Sample],
    delay_s: f64,
    mut build: impl FnMut(f64) -> Result<Estimator, String>,
) -> Result<Vec<CutoffLevel>, String> {
    let mut levels = Vec::new();
    for hz in calibration_cutoffs() {
        levels.extend(free_motion_level(samples, delay_s, hz, build(hz)?)?);
    }
    Ok(levels)
}

/// One level of [`free_motion_levels`]: `est` (built with `hz` forced) run over `samples`;
/// `None` with fewer than 100 rows. Each cutoff is independent of the others, so a caller may
/// run them in parallel (`identify` does, on rayon's pool).
///
/// # Errors
/// What the estimator reports, naming the row's time.
pub fn free_motion_level(
    samples: &[Sample],
    delay_s: f64,
    hz: f64,
    est: Estimator,
) -> Result<Option<CutoffLevel>, String> {
    // a bank of one: the same pass as several cutoffs' (there is one loop over the rows)
    let speeds = free_motion_speeds(samples, delay_s, est.model().dof());
    let mut level = free_motion_levels_shared(samples, delay_s, &[hz], vec![est], &speeds)?;
    Ok(level.pop().flatten())
}

/// The speed of every joint at every row of [`free_motion_level`] (row-major, `n` per row):
/// what [`fit_level`] weighs the squares by, the same at every cutoff.
pub fn free_motion_speeds(samples: &[Sample], delay_s: f64, n: usize) -> Vec<f64> {
    let Some(first) = samples.first() else {
        return Vec::new();
    };
    let mut delay = ChannelDelay::new(delay_s);
    let mut row = first.clone();
    let mut prev = None;
    let mut speeds = Vec::with_capacity(samples.len() * n);
    for s in samples {
        row.clone_from(s);
        delay.apply(&mut row);
        let (q, dq) = (row.q.as_slice(), row.has_dq.then(|| row.dq.as_slice()));
        speeds.extend((0..n).map(|j| speed(j, row.t, q, dq, &prev)));
        remember(&mut prev, row.t, q);
    }
    speeds
}

/// [`free_motion_level`] at several cutoffs in one pass over the rows: `bank[i]` built with
/// `hz[i]` forced (and otherwise alike), stepped together by [`Estimator::step_bank`], so that
/// each row's dynamics are evaluated once for all of them (issue 17: the dynamics were half of
/// `identify --json`'s calibration on a 30-joint tree); `speeds` from [`free_motion_speeds`].
/// The levels are those of [`free_motion_level`] one cutoff at a time, bit for bit (tested).
/// Memory: one τ̂_ext per row, joint and cutoff.
///
/// # Errors
/// What an estimator reports, naming the row's time.
///
/// # Panics
/// If `bank` and `hz` differ in length, or `speeds` is not the rows' (programming errors).
pub fn free_motion_levels_shared(
    samples: &[Sample],
    delay_s: f64,
    hz: &[f64],
    mut bank: Vec<Estimator>,
    speeds: &[f64],
) -> Result<Vec<Option<CutoffLevel>>, String> {
    assert_eq!(
        bank.len(),
        hz.len(),
        "free_motion_levels_shared: one cutoff per estimator"
    );
    let (Some(first), Some(n)) = (samples.first(), bank.first().map(|e| e.model().dof())) else {
        return Ok(vec![None; hz.len()]);
    };
    assert_eq!(
        speeds.len(),
        samples.len() * n,
        "free_motion_levels_shared: speeds"
    );
    let mut delay = ChannelDelay::new(delay_s);
    let mut row = first.clone();
    let mut taus: Vec<Vec<f64>> = (0..bank.len())
        .map(|_| Vec::with_capacity(samples.len() * n))
        .collect();
    for s in samples {
        row.clone_from(s);
        delay.apply(&mut row);
        let dq = row.has_dq.then(|| row.dq.as_slice());
        Estimator::step_bank(&mut bank, row.t, row.q.as_slice(), dq, row.tau.as_slice())
            .map_err(|e| format!("t = {}: {e}", row.t))?;
        for (est, tau) in bank.iter().zip(taus.iter_mut()) {
            tau.extend_from_slice(est.estimates().tau_ext.as_slice());
        }
    }
    Ok(hz
        .iter()
        .zip(&taus)
        .map(|(&hz, tau)| (tau.len() >= 100 * n).then(|| fit_level(hz, n, tau, speeds)))
        .collect())
}

/// `σ_j(q̇)` at each estimator row: allocation-free once built.
#[derive(Clone, Debug)]
pub struct TauExtSd {
    model: ResidualModel,
    /// The previous row's time and q (for the speed when the log has no q̇).
    prev: Option<(f64, Vec<f64>)>,
    /// The cutoff `c0`, `c1` were interpolated at (NaN before the first row).
    cutoff_hz: f64,
    c0: Vec<f64>,
    c1: Vec<f64>,
    sd: Vec<f64>,
}

impl TauExtSd {
    /// The estimator side of a fitted [`ResidualModel`].
    pub fn new(model: ResidualModel) -> Self {
        let n = model.joints.len();
        Self {
            model,
            prev: None,
            cutoff_hz: f64::NAN,
            c0: vec![0.0; n],
            c1: vec![0.0; n],
            sd: vec![0.0; n],
        }
    }

    /// The standard deviation of each joint's τ̂_ext at this row (`dq`: measured velocities, or
    /// `None` to difference q), with the observers at `cutoff_hz` (the row's `cutoff_hz`).
    pub fn step(&mut self, t: f64, q: &[f64], dq: Option<&[f64]>, cutoff_hz: f64) -> &[f64] {
        if cutoff_hz != self.cutoff_hz {
            self.model.at_cutoff(cutoff_hz, &mut self.c0, &mut self.c1);
            self.cutoff_hz = cutoff_hz;
        }
        let (base0, base1) = (
            &self.model.variance_at_rest,
            &self.model.variance_per_speed2,
        );
        let k = self.model.prediction_factor;
        for j in 0..self.sd.len() {
            let v2 = speed(j, t, q, dq, &self.prev).powi(2);
            // never below the fit's own residual level on unseen rows (module docs)
            let var = (self.c0[j] + self.c1[j] * v2).max(k * (base0[j] + base1[j] * v2));
            self.sd[j] = var.max(0.0).sqrt();
        }
        remember(&mut self.prev, t, q);
        &self.sd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_joints() -> ResidualModel {
        ResidualModel {
            joints: vec!["a".into(), "b".into()],
            variance_at_rest: vec![0.01, 0.04],
            variance_per_speed2: vec![0.03, 0.0],
            by_cutoff: Vec::new(),
            prediction_factor: 1.0,
        }
    }

    #[test]
    fn sd_grows_with_speed_from_measured_or_differenced_velocity() {
        let m = two_joints();
        assert!(m.check(&["a".into(), "b".into()]).is_ok());
        assert!(m.check(&["a".into()]).is_err());
        let mut sd = TauExtSd::new(m);
        let s = sd.step(0.0, &[0.0, 0.0], Some(&[1.0, 2.0]), 5.0).to_vec();
        assert!((s[0] - 0.2).abs() < 1e-12 && (s[1] - 0.2).abs() < 1e-12);
        // differenced: q moved 0.002 in 1 ms = 2 rad/s
        sd.step(1.0, &[0.0, 0.0], None, 5.0);
        let s = sd.step(1.001, &[0.002, 0.0], None, 5.0);
        assert!((s[0] - (0.01f64 + 0.03 * 4.0).sqrt()).abs() < 1e-9, "{s:?}");
    }

    /// The table is read at the row's cutoff: at a grid point exactly, between two points
    /// geometrically in log-cutoff (a variance growing as f³ is interpolated exactly), clamped
    /// outside, never below the fit's residual model; out-of-order tables are refused.
    #[test]
    fn the_sd_follows_the_cutoff_through_the_table() {
        let mut m = two_joints();
        m.variance_at_rest = vec![1e-4, 0.04];
        m.variance_per_speed2 = vec![0.0, 0.0];
        let level = |hz: f64| CutoffLevel {
            cutoff_hz: hz,
            variance_at_rest: vec![1e-3 * hz.powi(3), 0.02],
            variance_per_speed2: vec![0.0, 0.0],
            mean_square: vec![1e-3 * hz.powi(3), 0.02],
        };
        m.by_cutoff = vec![level(2.0), level(8.0), level(32.0)];
        let names = ["a".to_string(), "b".to_string()];
        assert!(m.check(&names).is_ok());
        let mut sd = TauExtSd::new(m.clone());
        let at = |sd: &mut TauExtSd, hz: f64| sd.step(0.0, &[0.0; 2], Some(&[1.0, 1.0]), hz)[0];
        assert!((at(&mut sd, 8.0) - (8e-3f64 * 64.0).sqrt()).abs() < 1e-12);
        let mid = at(&mut sd, 4.0);
        assert!((mid - (1e-3f64 * 64.0).sqrt()).abs() < 1e-9, "{mid}");
        assert!(
            (at(&mut sd, 1.0) - (8e-3f64).sqrt()).abs() < 1e-12,
            "clamped below"
        );
        assert!(
            (at(&mut sd, 100.0) - (32.768f64).sqrt()).abs() < 1e-9,
            "clamped above"
        );
        // joint b: the table's 0.02 is below the residual model's 0.04, which unseen rows see
        // larger by the prediction factor
        let b = sd.step(0.0, &[0.0; 2], Some(&[1.0, 1.0]), 8.0)[1];
        assert!((b - 0.2).abs() < 1e-12, "{b}");
        let mut twice = m.clone();
        twice.prediction_factor = prediction_factor(1, 3.0);
        assert!((twice.prediction_factor - 2.0).abs() < 1e-12);
        let b = TauExtSd::new(twice).step(0.0, &[0.0; 2], Some(&[1.0, 1.0]), 8.0)[1];
        assert!((b - 0.08f64.sqrt()).abs() < 1e-12, "{b}");
        let (hz, ms) = m.free_motion_error();
        assert_eq!(hz, vec![2.0, 8.0, 32.0]);
        assert!((interpolate_in_log_cutoff(&hz, &ms, 16.0) - (4.096 + 0.02)).abs() < 0.1);
        m.by_cutoff.swap(0, 1);
        assert!(m.check(&names).unwrap_err().contains("by_cutoff[1]"));
    }

    /// A heavy-tailed error (Laplace, whose 3σ is exceeded on 1.4 % of samples, against 0.27 %
    /// for a Gaussian) whose size grows with speed: the level's sd tracks the speed and is
    /// exceeded 3-fold on the share asked for.
    #[test]
    fn a_level_is_scaled_to_its_quantile() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Exp};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let exp = Exp::new(1.0).unwrap();
        let rows = 20_000;
        let (mut tau, mut speed) = (Vec::new(), Vec::new());
        for i in 0..rows {
            let v = (i as f64 * 1e-3).sin() * 2.0;
            let size = (0.01 + 0.04 * v * v).sqrt();
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            tau.push(sign * size * exp.sample(&mut rng) / std::f64::consts::SQRT_2);
            speed.push(v);
        }
        let l = fit_level(3.0, 1, &tau, &speed);
        let sd = |v: f64| (l.variance_at_rest[0] + l.variance_per_speed2[0] * v * v).sqrt();
        let over = (0..rows)
            .filter(|&i| tau[i].abs() > 3.0 * sd(speed[i]))
            .count();
        let share = over as f64 / rows as f64;
        assert!((share - TRAINING_EXCEED_SHARE).abs() < 2e-4, "{share}");
        let ratio = l.variance_per_speed2[0] / l.variance_at_rest[0];
        assert!((ratio - 4.0).abs() < 1.0, "c1/c0 = {ratio}");
        assert!(
            (l.mean_square[0] - 0.01 - 0.04 * 2.0).abs() < 0.01,
            "{:?}",
            l.mean_square
        );
    }

    /// One pass feeding every cutoff ([`free_motion_levels_shared`], [`Estimator::step_bank`])
    /// gives each cutoff's τ̂_ext on every row, and so its level, bit for bit as that cutoff's
    /// own run: fixed parameters with measured velocities, and an adapting map (whose mapped
    /// regressors the bank shares, RLS learning on every row) with differenced ones, a delay in
    /// both. The cutoffs' levels differ, so a bank that shared the filters too would fail.
    #[test]
    fn a_shared_pass_gives_each_cutoff_its_own_run_bit_for_bit() {
        use crate::model::{BuildOptions, Model};
        use crate::observer::EstimatorConfig;
        let link = |name: &str, parent: &str, z: f64, axis: &str| {
            format!(
                "<link name=\"{name}\"><inertial><origin xyz=\"0.02 0.01 0.1\"/><mass value=\"1.2\"/>\
                 <inertia ixx=\"0.01\" ixy=\"0.001\" ixz=\"0\" iyy=\"0.012\" iyz=\"0\" izz=\"0.005\"/>\
                 </inertial></link><joint name=\"j_{name}\" type=\"revolute\"><parent link=\"{parent}\"/>\
                 <child link=\"{name}\"/><origin xyz=\"0 0 {z}\"/><axis xyz=\"{axis}\"/>\
                 <limit lower=\"-3\" upper=\"3\" effort=\"100\" velocity=\"5\"/>\
                 <dynamics damping=\"0.1\" friction=\"0.05\"/></joint>"
            )
        };
        let urdf = format!(
            "<robot name=\"arm\"><link name=\"base\"/>{}{}{}</robot>",
            link("a", "base", 0.1, "0 0 1"),
            link("b", "a", 0.3, "0 1 0"),
            link("c", "b", 0.3, "0 1 0"),
        );
        let model = Model::from_urdf_str(&urdf, "arm.urdf", &BuildOptions::default()).unwrap();
        let n = model.dof();
        let samples = |has_dq: bool| -> Vec<Sample> {
            (0..700)
                .map(|k| {
                    let mut s = Sample::new(n);
                    s.t = k as f64 * 1e-3;
                    s.has_dq = has_dq;
                    for j in 0..n {
                        let w = 2.0 + j as f64;
                        s.q[j] = 0.5 * (w * s.t + j as f64).sin();
                        s.dq[j] = 0.5 * w * (w * s.t + j as f64).cos();
                        s.tau[j] = (3.0 * s.t + j as f64).cos() + 0.1 * ((k * (j + 3)) % 7) as f64;
                    }
                    s
                })
                .collect()
        };
        let hz = [2.0, 7.0, 25.0];
        for (adapt, has_dq) in [(Vec::new(), true), (vec!["masses".to_string()], false)] {
            let rows = samples(has_dq);
            let build = |hz: f64| {
                let cfg = EstimatorConfig {
                    cutoff_hz: Some(hz),
                    adapt: adapt.clone(),
                    ..EstimatorConfig::default()
                };
                Estimator::new(&model, &cfg).unwrap()
            };
            // row by row: the bank's estimates are each estimator's own
            let mut bank: Vec<Estimator> = hz.iter().map(|&h| build(h)).collect();
            let mut own: Vec<Estimator> = hz.iter().map(|&h| build(h)).collect();
            let mut learnt = 0;
            for s in &rows {
                let dq = s.has_dq.then(|| s.dq.as_slice());
                let (q, tau) = (s.q.as_slice(), s.tau.as_slice());
                Estimator::step_bank(&mut bank, s.t, q, dq, tau).unwrap();
                for (b, o) in bank.iter().zip(own.iter_mut()) {
                    let o = o.step(s.t, q, dq, tau).unwrap();
                    let b = b.estimates();
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(b.tau_ext.as_slice()),
                        bits(o.tau_ext.as_slice()),
                        "t {}",
                        s.t
                    );
                    assert_eq!(
                        bits(b.theta.as_slice()),
                        bits(o.theta.as_slice()),
                        "t {}",
                        s.t
                    );
                    assert_eq!(bits(&b.wrench), bits(&o.wrench), "t {}", s.t);
                    assert_eq!(b.sigma_min.to_bits(), o.sigma_min.to_bits(), "t {}", s.t);
                    learnt += usize::from(o.learning);
                }
            }
            assert_eq!(learnt > 0, !adapt.is_empty(), "{adapt:?}: adaptation ran");
            // the levels: one pass against one run per cutoff
            let delay = 0.002;
            let speeds = free_motion_speeds(&rows, delay, n);
            let bank = hz.iter().map(|&h| build(h)).collect();
            let shared = free_motion_levels_shared(&rows, delay, &hz, bank, &speeds).unwrap();
            let mut seen = Vec::new();
            for (i, &h) in hz.iter().enumerate() {
                let one = free_motion_level(&rows, delay, h, build(h))
                    .unwrap()
                    .unwrap();
                let got = shared[i].as_ref().unwrap();
                let bits = |l: &CutoffLevel| {
                    let v = [&l.variance_at_rest, &l.variance_per_speed2, &l.mean_square];
                    (
                        l.cutoff_hz.to_bits(),
                        v.map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()),
                    )
                };
                assert_eq!(bits(got), bits(&one), "{adapt:?}, {h} Hz");
                seen.push(one.mean_square[0]);
            }
            assert!(seen[0] != seen[1] && seen[1] != seen[2], "{seen:?}");
        }
    }
}
