//! Per-joint thresholds on the external-torque residual, at two levels (contact, collision), and
//! their calibration from a contact-free log.
//!
//! A threshold of joint `j` is `level_j(t) = constant + per_velocity·|q̇_j| + per_acceleration·|q̈_j|`
//! (N m): the model's error grows with motion (friction with velocity, inertia errors with
//! acceleration), so a constant level tight enough for slow motion fires on fast motion and one
//! safe for fast motion is blind at rest. Calibration fits the mean absolute residual
//! `E|r_j| ≈ a + b|q̇_j| + c|q̈_j|` (non-negative least squares), keeps the velocity and
//! acceleration terms only when they make the envelope tighter (the data decides), and scales
//! it so that the contact level sits `margin` above the largest residual of the window; the
//! collision level is `collision_ratio` times the contact level (Franka's two thresholds).
//!
//! **A log that holds a contact** shows it as a heavy tail: samples whose normalised residual
//! exceeds [`TAIL_RATIO`] times its median (for a Gaussian residual the largest of 10⁵ samples
//! is about 6 times the median of its absolute value). Those stretches (±50 ms) are reported
//! and left out, and the fit is repeated, instead of silently raising the thresholds.

use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// A level as a function of the joint's motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Level {
    /// Constant part (N m or N).
    pub constant: f64,
    /// Per rad/s (or m/s) of |q̇| (N m s/rad).
    #[serde(default)]
    pub per_velocity: f64,
    /// Per rad/s² of |q̈| (N m s²/rad).
    #[serde(default)]
    pub per_acceleration: f64,
}

impl Level {
    /// The level at `|q̇| = v`, `|q̈| = a`.
    #[inline]
    pub fn at(&self, v: f64, a: f64) -> f64 {
        self.constant + self.per_velocity * v.abs() + self.per_acceleration * a.abs()
    }

    fn scaled(&self, k: f64) -> Level {
        Level {
            constant: self.constant * k,
            per_velocity: self.per_velocity * k,
            per_acceleration: self.per_acceleration * k,
        }
    }
}

/// The thresholds of one joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointThreshold {
    /// URDF joint name.
    pub name: String,
    /// Scale of the residual in free motion (its mean absolute value, N m): the noise model of
    /// isolation and localization.
    pub scale: Level,
    /// Contact level (`collision = 1` above it).
    pub contact: Level,
    /// Collision level (`collision = 2` above it).
    pub collision: Level,
}

/// The thresholds file (`calibrate --out`, `estimate --contacts --thresholds`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thresholds {
    /// Cutoff of the observers' low-pass the residual was calibrated with (Hz), if known.
    #[serde(default)]
    pub cutoff_hz: Option<f64>,
    /// Cutoff of the low-pass on the differentiated velocity that gives |q̈| (Hz).
    pub acceleration_filter_hz: f64,
    /// Time all joints must stay below the contact level before contact is released (s).
    pub release_s: f64,
    /// One entry per coordinate, in the model's order.
    pub joint: Vec<JointThreshold>,
}

/// Settings of the calibration.
#[derive(Clone, Copy, Debug)]
pub struct CalibrateConfig {
    /// Contact level over the largest normalised residual of the window.
    pub margin: f64,
    /// Collision level over the contact level.
    pub collision_ratio: f64,
    /// Heavy-tail test: a sample is a contact when its normalised residual exceeds this
    /// multiple of the median.
    pub tail_ratio: f64,
    /// Cutoff of the |q̈| low-pass (Hz).
    pub acceleration_filter_hz: f64,
}

/// Heavy-tail ratio (see the module docs).
pub const TAIL_RATIO: f64 = 12.0;

impl Default for CalibrateConfig {
    fn default() -> Self {
        Self {
            margin: 1.5,
            collision_ratio: 3.0,
            tail_ratio: TAIL_RATIO,
            acceleration_filter_hz: 20.0,
        }
    }
}

/// Residual and motion of one joint over the calibration window.
#[derive(Clone, Debug, Default)]
pub struct JointSeries {
    /// |r| (N m).
    pub residual: Vec<f64>,
    /// |q̇|.
    pub velocity: Vec<f64>,
    /// |q̈| (filtered).
    pub acceleration: Vec<f64>,
}

/// What calibration found besides the thresholds.
#[derive(Clone, Debug, Default)]
pub struct CalibrationReport {
    /// Time stretches left out as contacts `[t0, t1]` (s), with the joint that showed them most.
    pub excluded: Vec<(f64, f64, String)>,
    /// Samples used.
    pub samples: usize,
    /// Per joint: which motion terms the data called for (`"constant"`, `"+velocity"`, ...).
    pub terms: Vec<String>,
}

/// Why calibration failed.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// Too few samples.
    #[error("only {0} samples in the calibration window: need at least 100")]
    TooFew(usize),
}

/// Non-negative least squares of `y ≈ X·c` over the subsets of columns (3 columns at most): the
/// best fit with all coefficients ≥ 0, the constant always kept.
fn nnls_envelope(y: &[f64], cols: &[&[f64]]) -> Vec<f64> {
    let m = cols.len();
    let mut best: Option<(f64, Vec<f64>)> = None;
    for mask in 0..(1u32 << m) {
        if mask & 1 == 0 {
            continue;
        }
        let idx: Vec<usize> = (0..m).filter(|k| mask & (1 << k) != 0).collect();
        let p = idx.len();
        let mut ata = nalgebra::DMatrix::<f64>::zeros(p, p);
        let mut atb = nalgebra::DVector::<f64>::zeros(p);
        for s in 0..y.len() {
            for (a, &ia) in idx.iter().enumerate() {
                atb[a] += cols[ia][s] * y[s];
                for (b, &ib) in idx.iter().enumerate() {
                    ata[(a, b)] += cols[ia][s] * cols[ib][s];
                }
            }
        }
        let tr = ata.trace().max(1e-300);
        for a in 0..p {
            ata[(a, a)] += 1e-12 * tr;
        }
        let Some(sol) = ata.cholesky().map(|c| c.solve(&atb)) else {
            continue;
        };
        if sol.iter().any(|v| *v < 0.0) {
            continue;
        }
        let mut c = vec![0.0; m];
        for (a, &ia) in idx.iter().enumerate() {
            c[ia] = sol[a];
        }
        let sse: f64 = (0..y.len())
            .map(|s| {
                let e = y[s] - (0..m).map(|k| c[k] * cols[k][s]).sum::<f64>();
                e * e
            })
            .sum();
        if best.as_ref().is_none_or(|b| sse < b.0) {
            best = Some((sse, c));
        }
    }
    best.map(|b| b.1).unwrap_or_else(|| {
        let mut c = vec![0.0; m];
        c[0] = y.iter().sum::<f64>() / y.len().max(1) as f64;
        c
    })
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    let (_, x, _) = v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    *x
}

/// Fits one joint: the scale model (with the terms the data calls for) on the kept samples.
fn fit_joint(s: &JointSeries, keep: &[bool]) -> (Level, f64, String) {
    let idx: Vec<usize> = (0..s.residual.len()).filter(|&k| keep[k]).collect();
    let y: Vec<f64> = idx.iter().map(|&k| s.residual[k]).collect();
    let one = vec![1.0; idx.len()];
    let v: Vec<f64> = idx.iter().map(|&k| s.velocity[k]).collect();
    let a: Vec<f64> = idx.iter().map(|&k| s.acceleration[k]).collect();
    let floor = 1e-9;
    // candidate models: constant; +velocity; +velocity+acceleration; +acceleration
    let candidates: [(&str, Vec<&[f64]>); 4] = [
        ("constant", vec![&one]),
        ("constant+velocity", vec![&one, &v]),
        ("constant+acceleration", vec![&one, &a]),
        ("constant+velocity+acceleration", vec![&one, &v, &a]),
    ];
    let mut best: Option<(f64, Level, f64, String)> = None;
    for (name, cols) in candidates.iter() {
        let c = nnls_envelope(&y, cols);
        let mut lvl = Level {
            constant: c[0].max(floor),
            per_velocity: 0.0,
            per_acceleration: 0.0,
        };
        for (k, col) in cols.iter().enumerate().skip(1) {
            if std::ptr::eq(*col, v.as_slice()) {
                lvl.per_velocity = c[k];
            } else {
                lvl.per_acceleration = c[k];
            }
        }
        // the envelope: the largest normalised residual, and the mean level it implies
        let zmax = (0..y.len())
            .map(|k| y[k] / lvl.at(v[k], a[k]))
            .fold(0.0, f64::max);
        let mean_level =
            (0..y.len()).map(|k| lvl.at(v[k], a[k])).sum::<f64>() * zmax / y.len() as f64;
        // a richer model must tighten the envelope by 5 % to be kept
        let better = match &best {
            None => true,
            Some(b) => mean_level < 0.95 * b.0,
        };
        if better {
            best = Some((mean_level, lvl, zmax, name.to_string()));
        }
    }
    let b = best.expect("one candidate");
    (b.1, b.2, b.3)
}

/// Calibrates thresholds from per-joint series sampled at times `t` (the estimator's residual
/// over a contact-free window). Stretches that look like contacts (heavy tail) are left out and
/// reported.
///
/// # Errors
/// Fewer than 100 samples.
pub fn calibrate(
    names: &[String],
    t: &[f64],
    series: &[JointSeries],
    cfg: &CalibrateConfig,
    cutoff_hz: Option<f64>,
) -> Result<(Thresholds, CalibrationReport), CalibrateError> {
    let ns = t.len();
    if ns < 100 {
        return Err(CalibrateError::TooFew(ns));
    }
    let mut keep = vec![true; ns];
    let mut report = CalibrationReport::default();
    let mut worst = vec![None::<(usize, f64)>; ns];
    // fit, find the heavy tail against the median, leave it out (±50 ms), fit again
    for _pass in 0..2 {
        let mut any = false;
        let mut flagged = vec![false; ns];
        for (j, s) in series.iter().enumerate() {
            let (lvl, _, _) = fit_joint(s, &keep);
            let zk = |k: usize| s.residual[k] / lvl.at(s.velocity[k], s.acceleration[k]);
            let mut z: Vec<f64> = (0..ns).filter(|&k| keep[k]).map(zk).collect();
            let median = quantile(&mut z, 0.5);
            for k in 0..ns {
                let zv = zk(k);
                if keep[k] && zv > cfg.tail_ratio * median {
                    flagged[k] = true;
                    any = true;
                    if worst[k].is_none_or(|w| zv / median > w.1) {
                        worst[k] = Some((j, zv / median));
                    }
                }
            }
        }
        if !any {
            break;
        }
        for k in 0..ns {
            if flagged[k] {
                let (t0, t1) = (t[k] - 0.05, t[k] + 0.05);
                let lo = t.partition_point(|&x| x < t0);
                let hi = t.partition_point(|&x| x <= t1);
                for kk in lo..hi {
                    keep[kk] = false;
                }
            }
        }
    }
    // the stretches left out, with the joint that stood out most in each
    let mut k = 0;
    while k < ns {
        if keep[k] {
            k += 1;
            continue;
        }
        let start = k;
        let mut joint: Option<(usize, f64)> = None;
        while k < ns && !keep[k] {
            if let Some(w) = worst[k] {
                if joint.is_none_or(|j| w.1 > j.1) {
                    joint = Some(w);
                }
            }
            k += 1;
        }
        let name = joint.map_or_else(String::new, |j| names[j.0].clone());
        report.excluded.push((t[start], t[k - 1], name));
    }
    let kept = keep.iter().filter(|k| **k).count();
    if kept < 100 {
        return Err(CalibrateError::TooFew(kept));
    }
    report.samples = kept;
    let mut joints = Vec::with_capacity(names.len());
    for (j, s) in series.iter().enumerate() {
        let (scale, zmax, terms) = fit_joint(s, &keep);
        let contact = scale.scaled(zmax * cfg.margin);
        joints.push(JointThreshold {
            name: names[j].clone(),
            scale,
            contact,
            collision: contact.scaled(cfg.collision_ratio),
        });
        report.terms.push(terms);
    }
    Ok((
        Thresholds {
            cutoff_hz,
            acceleration_filter_hz: cfg.acceleration_filter_hz,
            release_s: 0.02,
            joint: joints,
        },
        report,
    ))
}

/// Why a thresholds file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ThresholdsError {
    /// Unreadable.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// Path.
        file: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// Not the format.
    #[error("{file}: {reason}")]
    Format {
        /// Path.
        file: String,
        /// What is wrong.
        reason: String,
    },
}

impl Thresholds {
    /// The same constant levels on every joint (tests and benchmarks).
    pub fn constant(names: &[String], scale: f64, contact: f64, collision: f64) -> Thresholds {
        let lvl = |c| Level {
            constant: c,
            per_velocity: 0.0,
            per_acceleration: 0.0,
        };
        Thresholds {
            cutoff_hz: None,
            acceleration_filter_hz: CalibrateConfig::default().acceleration_filter_hz,
            release_s: 0.02,
            joint: names
                .iter()
                .map(|n| JointThreshold {
                    name: n.clone(),
                    scale: lvl(scale),
                    contact: lvl(contact),
                    collision: lvl(collision),
                })
                .collect(),
        }
    }

    /// Reads a thresholds file for the coordinates `names` (every joint must be present; the
    /// file's order does not matter).
    ///
    /// # Errors
    /// Unreadable file, invalid TOML, a missing joint, a negative or non-finite number.
    pub fn read(path: &str, names: &[String]) -> Result<Thresholds, ThresholdsError> {
        let text = std::fs::read_to_string(path).map_err(|source| ThresholdsError::Io {
            file: path.to_string(),
            source,
        })?;
        let bad = |reason: String| ThresholdsError::Format {
            file: path.to_string(),
            reason,
        };
        let mut th: Thresholds = toml::from_str(&text).map_err(|e| {
            bad(format!(
                "{} (expected the file `sensorless calibrate --out` writes)",
                e.to_string().trim()
            ))
        })?;
        let mut ordered = Vec::with_capacity(names.len());
        for n in names {
            let j = th
                .joint
                .iter()
                .position(|e| &e.name == n)
                .ok_or_else(|| bad(format!("no [[joint]] entry for joint '{n}'")))?;
            ordered.push(th.joint[j].clone());
        }
        for j in &ordered {
            for (what, l) in [
                ("scale", &j.scale),
                ("contact", &j.contact),
                ("collision", &j.collision),
            ] {
                for (k, v) in [
                    ("constant", l.constant),
                    ("per_velocity", l.per_velocity),
                    ("per_acceleration", l.per_acceleration),
                ] {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(bad(format!(
                            "joint '{}': {what}.{k} = {v}: expected a finite number >= 0",
                            j.name
                        )));
                    }
                }
            }
            if !(j.scale.constant > 0.0 && j.contact.constant > 0.0) {
                return Err(bad(format!(
                    "joint '{}': scale.constant and contact.constant must be > 0",
                    j.name
                )));
            }
        }
        if !(th.acceleration_filter_hz.is_finite() && th.acceleration_filter_hz > 0.0) {
            return Err(bad(format!(
                "acceleration_filter_hz = {}: expected > 0",
                th.acceleration_filter_hz
            )));
        }
        if !(th.release_s.is_finite() && th.release_s >= 0.0) {
            return Err(bad(format!("release_s = {}: expected >= 0", th.release_s)));
        }
        th.joint = ordered;
        Ok(th)
    }

    /// The file's text: documented TOML, one `[[joint]]` table per coordinate.
    pub fn to_toml(&self, header: &str) -> String {
        let mut s = String::new();
        for line in header.lines() {
            let _ = writeln!(s, "# {line}");
        }
        s.push_str(
            "#\n\
             # Thresholds of `sensorless estimate --contacts --thresholds FILE`, per joint, on the\n\
             # external-torque residual r = tau_ext_hat (N m, or N for a prismatic joint):\n\
             #   level(t) = constant + per_velocity*|dq| + per_acceleration*|ddq|\n\
             # collision = 1 (contact) when |r| exceeds the `contact` level on any joint,\n\
             #             2 (collision) when it exceeds the `collision` level.\n\
             # `scale` is the residual's mean absolute value in free motion (same form): isolation\n\
             # and localization weight the joints by it. Edit freely; every joint needs an entry.\n\
             # |ddq| is the differentiated velocity, low-passed at acceleration_filter_hz.\n\
             # Contact is released when every joint stays below its contact level for release_s.\n\n",
        );
        if let Some(c) = self.cutoff_hz {
            let _ = writeln!(
                s,
                "# the observers' cutoff when calibrated; estimate warns when it runs with another\ncutoff_hz = {c}"
            );
        }
        let _ = writeln!(
            s,
            "acceleration_filter_hz = {}",
            self.acceleration_filter_hz
        );
        let _ = writeln!(s, "release_s = {}\n", self.release_s);
        let lvl = |l: &Level| {
            format!(
                "{{ constant = {:e}, per_velocity = {:e}, per_acceleration = {:e} }}",
                l.constant, l.per_velocity, l.per_acceleration
            )
        };
        for j in &self.joint {
            let _ = writeln!(s, "[[joint]]");
            let _ = writeln!(s, "name = {:?}", j.name);
            let _ = writeln!(s, "scale = {}", lvl(&j.scale));
            let _ = writeln!(s, "contact = {}", lvl(&j.contact));
            let _ = writeln!(s, "collision = {}\n", lvl(&j.collision));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    fn synthetic(contact: bool) -> (Vec<f64>, Vec<JointSeries>) {
        let mut rng = StdRng::seed_from_u64(3);
        let nd = Normal::new(0.0, 1.0).unwrap();
        let n = 5000;
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
        let mut series = vec![JointSeries::default(); 2];
        for k in 0..n {
            let v = (t[k] * 3.0).sin().abs() * 2.0;
            let a: f64 = rng.random::<f64>() * 0.1;
            // joint 0: noise grows with velocity; joint 1: constant noise
            let mut r0 = nd.sample(&mut rng) * (0.05 + 0.2 * v);
            let r1 = nd.sample(&mut rng) * 0.1;
            if contact && (2.0..2.3).contains(&t[k]) {
                r0 += 8.0;
            }
            series[0].residual.push(r0.abs());
            series[0].velocity.push(v);
            series[0].acceleration.push(a);
            series[1].residual.push(r1.abs());
            series[1].velocity.push(v);
            series[1].acceleration.push(a);
        }
        (t, series)
    }

    #[test]
    fn the_data_decides_the_velocity_term() {
        let (t, s) = synthetic(false);
        let names = vec!["a".to_string(), "b".to_string()];
        let (th, rep) = calibrate(&names, &t, &s, &CalibrateConfig::default(), None).unwrap();
        assert!(rep.excluded.is_empty(), "{:?}", rep.excluded);
        assert!(th.joint[0].contact.per_velocity > 0.0, "{:?}", th.joint[0]);
        assert_eq!(th.joint[1].contact.per_velocity, 0.0, "{:?}", th.joint[1]);
        // no sample of the window is above its contact level
        for (j, js) in s.iter().enumerate() {
            for k in 0..t.len() {
                assert!(
                    js.residual[k] < th.joint[j].contact.at(js.velocity[k], js.acceleration[k])
                );
            }
        }
        // the file reads back
        let p = std::env::temp_dir().join(format!("th-{}.toml", std::process::id()));
        std::fs::write(&p, th.to_toml("test")).unwrap();
        let back = Thresholds::read(p.to_str().unwrap(), &names).unwrap();
        assert_eq!(back.joint.len(), 2);
        assert!((back.joint[0].contact.constant - th.joint[0].contact.constant).abs() < 1e-12);
        let _ = std::fs::remove_file(p);
    }

    #[test]
    fn a_contact_in_the_window_is_reported_not_absorbed() {
        let (t, s) = synthetic(true);
        let names = vec!["a".to_string(), "b".to_string()];
        let (th, rep) = calibrate(&names, &t, &s, &CalibrateConfig::default(), None).unwrap();
        assert_eq!(rep.excluded.len(), 1, "{:?}", rep.excluded);
        let (t0, t1, ref j) = rep.excluded[0];
        assert!(t0 <= 2.0 && (2.29..2.5).contains(&t1), "{t0} {t1}");
        assert_eq!(j, "a");
        let (clean, _) = calibrate(
            &names,
            &synthetic(false).0,
            &synthetic(false).1,
            &CalibrateConfig::default(),
            None,
        )
        .unwrap();
        // thresholds stay near those of the clean log (not raised to the 8 N m bump)
        assert!(th.joint[0].contact.at(1.0, 0.0) < 1.5 * clean.joint[0].contact.at(1.0, 0.0));
    }
}
