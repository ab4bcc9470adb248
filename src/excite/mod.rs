//! Excitation design: a joint trajectory whose stacked base-parameter regressor is well
//! conditioned, so that identifying the base parameters from it is accurate (what
//! `sensorless excite` writes and `simulate` can track).
//!
//! # The trajectory (Swevers, Ganseman, Tükel, De Schutter & Van Brussel, 1997)
//! Each joint follows a finite Fourier series of `N` harmonics of the base frequency
//! `ω_f = 2π·base_hz`, written for its velocity:
//!
//! ```text
//! q̇_j(t) = Σ_l a_jl·cos(l ω_f t) + b_jl·sin(l ω_f t)
//! q_j(t)  = c_j + Σ_l [a_jl·sin(l ω_f t) + b_jl·(1 − cos(l ω_f t))] / (l ω_f)
//! ```
//!
//! periodic in `T = 1/base_hz`, with `q_j(0) = c_j`. It starts (and, after whole periods, ends)
//! at rest: `q̇(0) = Σ_l a_l = 0` and `q̈(0) = ω_f·Σ_l l·b_l = 0`, which fix the first harmonic
//! (`a_1 = −Σ_{l≥2} a_l`, `b_1 = −Σ_{l≥2} l·b_l`): the free coefficients are `c_j` and the
//! harmonics 2..N.
//!
//! # The criterion and the limits
//! The cost is `log10 cond(W_B)`, `W_B` the torque regressor on the base parameters
//! ([`ParamMap::base`], [`crate::dynamics::torque_regressor`] through [`ParamMap::apply`])
//! stacked over samples of one period — the criterion of Swevers et al. and Gautier & Khalil
//! (1992). Position, velocity and (by option) acceleration limits hold by construction: before
//! each evaluation every joint's harmonics are scaled down until its 1 kHz samples fit and its
//! `c_j` clamped into the interval that keeps the range inside the limits (a repair, so the
//! optimiser searches the feasible set only). Self-collision (shapes on non-adjacent bodies,
//! [`SelfCollision`]) is penalised twice: continuously by how far each pair falls short of a
//! 1 cm clearance ([`SelfCollision::shortfall`], parry's signed distance), so that the search can
//! slide along the boundary instead of stopping at a cliff, and by a penalty that dominates any
//! condition number where shapes overlap. The search is block-coordinate Nelder–Mead with the
//! dimension-adapted coefficients of Gao & Han (2012), restarted from the best point with a fresh
//! simplex; each run's result is checked at every 1 kHz row and searched on with the colliding
//! rows added to the checks. Everything is seeded, so a run is reproducible.

mod optimise;

pub use optimise::{design, Design};

use crate::dynamics::params::{ParamMap, SplitMix};
use crate::dynamics::{forward_kinematics, torque_regressor, Workspace};
use crate::geometry::{RobotGeometry, SelfCollision, ShapePair};
use crate::model::Model;
use nalgebra::{DMatrix, SymmetricEigen};
use std::f64::consts::PI;
use std::path::Path;
use thiserror::Error;

/// Sample rate of the written trajectory and of the limit checks (Hz).
pub const SAMPLE_HZ: f64 = 1000.0;

/// Velocity limit assumed for a joint whose URDF gives none (rad/s or m/s).
pub const DEFAULT_VELOCITY_LIMIT: f64 = 2.0;

/// How the search starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Initial {
    /// A Schroeder-phased multi-sine over the harmonics, fitted into the limits.
    MultiSine,
    /// Coefficients drawn uniformly from the seed, fitted into the limits (a random trajectory).
    Random(u64),
}

/// Settings of [`design`].
#[derive(Clone, Debug, PartialEq)]
pub struct ExciteOptions {
    /// Length of the trajectory (s): a whole number of periods `1/base_hz`.
    pub duration: f64,
    /// Harmonics per joint (≥ 2: the first is fixed by the rest conditions).
    pub harmonics: usize,
    /// Base frequency (Hz).
    pub base_hz: f64,
    /// Fraction of each joint's position range (about its middle) and velocity limit used.
    pub limits_scale: f64,
    /// Acceleration limit for every joint (rad/s² or m/s²), if any.
    pub accel_limit: Option<f64>,
    /// Regressor samples per period in the criterion.
    pub samples: usize,
    /// Cost evaluations per Nelder–Mead run (0: no optimisation, the initial guess is returned).
    pub evaluations: usize,
    /// Nelder–Mead runs, each restarted from the best point so far.
    pub restarts: usize,
    /// Seed of the restarts' simplices (and of the base-parameter analysis).
    pub seed: u64,
    /// Where the search starts.
    pub initial: Initial,
}

impl Default for ExciteOptions {
    fn default() -> Self {
        Self {
            duration: 10.0,
            harmonics: 5,
            base_hz: 0.1,
            limits_scale: 0.9,
            accel_limit: None,
            samples: 200,
            evaluations: 3000,
            restarts: 6,
            seed: 1,
            initial: Initial::MultiSine,
        }
    }
}

/// Why no trajectory was designed.
#[derive(Debug, Error)]
pub enum ExciteError {
    /// A setting is wrong (names the flag).
    #[error("{flag}: {reason}")]
    Config {
        /// The flag, e.g. `--duration`.
        flag: String,
        /// Why.
        reason: String,
    },
    /// Even the initial trajectory shrunk 20 times collides (names the pair and the time).
    #[error("no collision-free start: at t = {t:.3} s, link '{a}' meets link '{b}' even with the harmonics shrunk to 1 % (start the robot from another offset, or check its <collision> geometry)")]
    Collision {
        /// Time of the first collision (s).
        t: f64,
        /// Link of the first shape.
        a: String,
        /// Link of the second.
        b: String,
    },
    /// A trajectory file could not be read.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What is wrong (row, column).
        reason: String,
    },
}

fn config(flag: &str, reason: impl Into<String>) -> ExciteError {
    ExciteError::Config {
        flag: flag.into(),
        reason: reason.into(),
    }
}

/// A joint's usable box: position interval and velocity/acceleration bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointBox {
    /// Lowest position.
    pub lower: f64,
    /// Highest position.
    pub upper: f64,
    /// Largest |q̇|.
    pub velocity: f64,
    /// Largest |q̈| (∞ when not limited).
    pub acceleration: f64,
}

/// Each joint's box: the URDF's range shrunk about its middle by `limits_scale` (±π for a joint
/// without limits), its velocity limit scaled (or [`DEFAULT_VELOCITY_LIMIT`]).
pub fn joint_boxes(model: &Model, opts: &ExciteOptions) -> Vec<JointBox> {
    model
        .coords
        .iter()
        .map(|c| {
            let (lo, hi) = match (c.lower, c.upper) {
                (Some(l), Some(u)) if u > l => (l, u),
                _ => (-PI, PI),
            };
            let (mid, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0 * opts.limits_scale);
            JointBox {
                lower: mid - half,
                upper: mid + half,
                velocity: c.velocity_limit.unwrap_or(DEFAULT_VELOCITY_LIMIT) * opts.limits_scale,
                acceleration: opts.accel_limit.unwrap_or(f64::INFINITY),
            }
        })
        .collect()
}

/// A finite Fourier-series trajectory per joint (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct FourierTrajectory {
    /// Base frequency (Hz).
    pub base_hz: f64,
    /// `c_j`: each joint's position at t = 0 (and at every whole period).
    pub offset: Vec<f64>,
    /// `a_jl` (joint j, harmonic l+1): cosine coefficients of q̇.
    pub a: DMatrix<f64>,
    /// `b_jl`: sine coefficients of q̇.
    pub b: DMatrix<f64>,
}

impl FourierTrajectory {
    /// Position, velocity and acceleration at `t`.
    pub fn eval(&self, t: f64, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]) {
        let w = 2.0 * PI * self.base_hz;
        for j in 0..self.offset.len() {
            let (mut p, mut v, mut acc) = (self.offset[j], 0.0, 0.0);
            for l in 0..self.a.ncols() {
                let wl = w * (l + 1) as f64;
                let (s, c) = (wl * t).sin_cos();
                let (a, b) = (self.a[(j, l)], self.b[(j, l)]);
                p += (a * s + b * (1.0 - c)) / wl;
                v += a * c + b * s;
                acc += wl * (b * c - a * s);
            }
            q[j] = p;
            qd[j] = v;
            qdd[j] = acc;
        }
    }

    /// Samples at `rate` Hz over `[0, duration]` (both ends included): `(t, q, q̇, q̈)` rows.
    pub fn sample(&self, duration: f64, rate: f64) -> SampledTrajectory {
        let n = self.offset.len();
        let rows = (duration * rate).round() as usize + 1;
        let mut out = SampledTrajectory {
            t: Vec::with_capacity(rows),
            q: Vec::with_capacity(rows * n),
            qd: Vec::with_capacity(rows * n),
            qdd: Vec::with_capacity(rows * n),
            n,
        };
        let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for k in 0..rows {
            let t = k as f64 / rate;
            self.eval(t, &mut q, &mut qd, &mut qdd);
            out.t.push(t);
            out.q.extend_from_slice(&q);
            out.qd.extend_from_slice(&qd);
            out.qdd.extend_from_slice(&qdd);
        }
        out
    }
}

/// A trajectory as samples (what `excite` writes and a scenario's `[trajectory] file` reads):
/// row-major `q`, `q̇`, `q̈`, `n` values per row.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledTrajectory {
    /// Times (s), increasing.
    pub t: Vec<f64>,
    /// Positions, `n` per row.
    pub q: Vec<f64>,
    /// Velocities.
    pub qd: Vec<f64>,
    /// Accelerations.
    pub qdd: Vec<f64>,
    /// Joints.
    pub n: usize,
}

impl SampledTrajectory {
    /// Rows.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether it has no row.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The reference at `t`, linearly interpolated between rows; the first row before the
    /// start, the last after the end (with q̇ = q̈ = 0: the trajectory ends at rest).
    pub fn eval(&self, t: f64, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]) {
        let n = self.n;
        let last = self.t.len() - 1;
        if t >= self.t[last] {
            q.copy_from_slice(&self.q[last * n..(last + 1) * n]);
            qd.fill(0.0);
            qdd.fill(0.0);
            return;
        }
        let k = self.t.partition_point(|&x| x <= t).saturating_sub(1);
        let span = self.t[k + 1] - self.t[k];
        let s = if span > 0.0 {
            ((t - self.t[k]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let lerp = |v: &[f64], j: usize| v[k * n + j] * (1.0 - s) + v[(k + 1) * n + j] * s;
        for j in 0..n {
            q[j] = lerp(&self.q, j);
            qd[j] = lerp(&self.qd, j);
            qdd[j] = lerp(&self.qdd, j);
        }
    }

    /// The CSV text: header `t,q.<j>…,dq.<j>…,ddq.<j>…`, one row per sample.
    pub fn to_csv(&self, joints: &[String]) -> String {
        use std::fmt::Write as _;
        let mut s = String::with_capacity(self.len() * (1 + 3 * self.n) * 20);
        s.push('t');
        for prefix in ["q", "dq", "ddq"] {
            for j in joints {
                let _ = write!(s, ",{prefix}.{j}");
            }
        }
        s.push('\n');
        for k in 0..self.len() {
            let _ = write!(s, "{}", self.t[k]);
            for v in [&self.q, &self.qd, &self.qdd] {
                for x in &v[k * self.n..(k + 1) * self.n] {
                    let _ = write!(s, ",{x}");
                }
            }
            s.push('\n');
        }
        s
    }

    /// Reads a trajectory CSV (`excite`'s columns, any column order, extra columns ignored) for
    /// the joints `joints`.
    ///
    /// # Errors
    /// [`ExciteError::File`] naming the file and the missing column, or the row and column of a
    /// value that is not a finite number, or times that do not increase.
    pub fn read(path: &Path, joints: &[String]) -> Result<SampledTrajectory, ExciteError> {
        let err = |reason: String| ExciteError::File {
            path: path.display().to_string(),
            reason,
        };
        let mut rd = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_path(path)
            .map_err(|e| err(format!("cannot read: {e}")))?;
        let header = rd.headers().map_err(|e| err(e.to_string()))?.clone();
        let col = |name: &str| {
            header.iter().position(|h| h == name).ok_or_else(|| {
                err(format!(
                    "no column '{name}' (excite writes t, q.<joint>, dq.<joint>, ddq.<joint>)"
                ))
            })
        };
        let tc = col("t")?;
        let mut cols = Vec::with_capacity(3 * joints.len());
        for prefix in ["q", "dq", "ddq"] {
            for j in joints {
                cols.push(col(&format!("{prefix}.{j}"))?);
            }
        }
        let n = joints.len();
        let mut out = SampledTrajectory {
            t: Vec::new(),
            q: Vec::new(),
            qd: Vec::new(),
            qdd: Vec::new(),
            n,
        };
        for (r, rec) in rd.records().enumerate() {
            let row = r + 2;
            let rec = rec.map_err(|e| err(format!("row {row}: {e}")))?;
            let num = |c: usize| -> Result<f64, ExciteError> {
                let text = rec.get(c).unwrap_or("");
                match text.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(v),
                    _ => Err(err(format!(
                        "row {row}, column '{}': '{text}' is not a finite number",
                        &header[c]
                    ))),
                }
            };
            let t = num(tc)?;
            if out.t.last().is_some_and(|&p| t <= p) {
                return Err(err(format!("row {row}: t = {t} does not increase")));
            }
            out.t.push(t);
            for (k, &c) in cols.iter().enumerate() {
                let v = num(c)?;
                match k / n.max(1) {
                    0 => out.q.push(v),
                    1 => out.qd.push(v),
                    _ => out.qdd.push(v),
                }
            }
        }
        if out.t.len() < 2 {
            return Err(err("needs at least two rows".into()));
        }
        Ok(out)
    }
}

/// The stacked base-parameter regressor's condition number over a set of states, and the
/// buffers to compute it without allocating per state.
struct Conditioning {
    map: ParamMap,
    ws: Workspace,
    y: DMatrix<f64>,
    y_base: DMatrix<f64>,
    y_offset: Vec<f64>,
    gram: DMatrix<f64>,
}

impl Conditioning {
    fn new(model: &Model, map: ParamMap) -> Self {
        let (n, p, b) = (model.dof(), model.nparams(), map.len());
        Self {
            ws: Workspace::new(model),
            y: DMatrix::zeros(n, p),
            y_base: DMatrix::zeros(n, b),
            y_offset: vec![0.0; n],
            gram: DMatrix::zeros(b, b),
            map,
        }
    }

    fn clear(&mut self) {
        self.gram.fill(0.0);
    }

    /// Adds the rows of one state to `W_Bᵀ·W_B`.
    fn add(&mut self, model: &Model, q: &[f64], qd: &[f64], qdd: &[f64]) {
        torque_regressor(model, &mut self.ws, q, qd, qdd, &mut self.y);
        self.map
            .apply(&self.y, &mut self.y_base, &mut self.y_offset);
        self.gram.gemm_tr(1.0, &self.y_base, &self.y_base, 1.0);
    }

    /// `cond(W_B) = sqrt(λ_max/λ_min)` of the Gram matrix (∞ when singular).
    fn condition(&self) -> f64 {
        let eig = SymmetricEigen::new(self.gram.clone()).eigenvalues;
        let (lo, hi) = eig.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &e| {
            (lo.min(e), hi.max(e))
        });
        if lo > 0.0 && hi > 0.0 {
            (hi / lo).sqrt()
        } else {
            f64::INFINITY
        }
    }
}

/// The condition number of the base-parameter regressor stacked over every row of `traj`.
pub fn condition_number(model: &Model, map: &ParamMap, traj: &SampledTrajectory) -> f64 {
    let mut c = Conditioning::new(model, map.clone());
    let n = traj.n;
    for k in 0..traj.len() {
        let r = k * n..(k + 1) * n;
        c.add(model, &traj.q[r.clone()], &traj.qd[r.clone()], &traj.qdd[r]);
    }
    c.condition()
}

/// Self-collisions along a sampled trajectory: `(time, pair)` of each row that collides (the
/// first pair found), in time order.
pub fn collisions(
    model: &Model,
    geometry: &RobotGeometry,
    checker: &SelfCollision,
    traj: &SampledTrajectory,
) -> Vec<(f64, ShapePair)> {
    let mut ws = Workspace::new(model);
    let mut hits = Vec::new();
    let mut out = Vec::new();
    for k in 0..traj.len() {
        forward_kinematics(model, &mut ws, &traj.q[k * traj.n..(k + 1) * traj.n]);
        checker.colliding(geometry, &ws, &mut hits);
        if let Some(p) = hits.first() {
            out.push((traj.t[k], *p));
        }
    }
    out
}

/// The link name of one shape of a pair.
pub fn shape_link(geometry: &RobotGeometry, (body, s): (Option<usize>, usize)) -> String {
    match body {
        Some(b) => geometry.body(b).shapes()[s].link().to_string(),
        None => geometry.base().shapes()[s].link().to_string(),
    }
}

/// Largest violation of the boxes over the rows of `traj`, each relative to its bound:
/// `(position, velocity, acceleration)`, 0 when within.
pub fn limit_violation(traj: &SampledTrajectory, boxes: &[JointBox]) -> [f64; 3] {
    let mut worst = [0.0f64; 3];
    for k in 0..traj.len() {
        for (j, b) in boxes.iter().enumerate() {
            let i = k * traj.n + j;
            let range = (b.upper - b.lower).max(1e-12);
            let q = traj.q[i];
            worst[0] = worst[0].max((b.lower - q).max(q - b.upper) / range);
            worst[1] = worst[1].max((traj.qd[i].abs() - b.velocity) / b.velocity);
            if b.acceleration.is_finite() {
                worst[2] = worst[2].max((traj.qdd[i].abs() - b.acceleration) / b.acceleration);
            }
        }
    }
    worst
}

/// Checks the options against the model.
fn check_options(opts: &ExciteOptions) -> Result<(), ExciteError> {
    if !(opts.base_hz.is_finite() && opts.base_hz > 0.0) {
        return Err(config(
            "--base-hz",
            format!("{} must be a positive number (Hz)", opts.base_hz),
        ));
    }
    if !(opts.duration.is_finite() && opts.duration > 0.0) {
        return Err(config(
            "--duration",
            format!("{} must be a positive number (s)", opts.duration),
        ));
    }
    let periods = opts.duration * opts.base_hz;
    if (periods - periods.round()).abs() > 1e-6 || periods.round() < 1.0 {
        return Err(config(
            "--duration",
            format!(
                "{} s is {periods:.4} periods of --base-hz {}: it must be a whole number of periods (1/base-hz = {} s) to end at rest where it starts",
                opts.duration,
                opts.base_hz,
                1.0 / opts.base_hz
            ),
        ));
    }
    if opts.harmonics < 2 {
        return Err(config(
            "--harmonics",
            format!("{} must be at least 2 (the first harmonic is fixed by starting and ending at rest)", opts.harmonics),
        ));
    }
    if !(opts.limits_scale.is_finite() && opts.limits_scale > 0.0 && opts.limits_scale <= 1.0) {
        return Err(config(
            "--limits-scale",
            format!("{} must be in (0, 1]", opts.limits_scale),
        ));
    }
    if let Some(a) = opts.accel_limit {
        if !(a.is_finite() && a > 0.0) {
            return Err(config(
                "--accel-limit",
                format!("{a} must be a positive number (rad/s²)"),
            ));
        }
    }
    if opts.samples < 2 {
        return Err(config("samples", "at least 2 regressor samples per period"));
    }
    Ok(())
}

/// The random generator of the crate (SplitMix64), for the seeded parts.
fn rng(seed: u64) -> SplitMix {
    SplitMix(seed ^ 0x5EED_E7C1_7E00_0000)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planar() -> Model {
        Model::from_urdf_file("robots/planar_2link.urdf", &Default::default()).unwrap()
    }

    /// The designed series starts and ends at rest, its velocity and acceleration are the
    /// derivatives of its position, its samples are within the boxes, and the search does not
    /// end worse than it starts.
    #[test]
    fn design_is_rest_to_rest_within_limits_and_no_worse_than_its_start() {
        let model = planar();
        let opts = ExciteOptions {
            evaluations: 200,
            restarts: 1,
            ..ExciteOptions::default()
        };
        let d = design(&model, None, &opts).unwrap();
        assert!(d.condition.is_finite() && d.condition <= d.initial_condition);
        let tr = &d.trajectory;
        let (mut q, mut qd, mut qdd) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        for t in [0.0, opts.duration] {
            tr.eval(t, &mut q, &mut qd, &mut qdd);
            assert!(
                qd.iter().chain(&qdd).all(|v| v.abs() < 1e-9),
                "t = {t}: {qd:?} {qdd:?}"
            );
        }
        let h = 1e-5;
        let (mut qp, mut qm, mut vp, mut vm) = ([0.0; 2], [0.0; 2], [0.0; 2], [0.0; 2]);
        for t in [0.37, 2.9, 7.3] {
            tr.eval(t, &mut q, &mut qd, &mut qdd);
            tr.eval(t + h, &mut qp, &mut vp, &mut [0.0; 2]);
            tr.eval(t - h, &mut qm, &mut vm, &mut [0.0; 2]);
            for j in 0..2 {
                assert!(((qp[j] - qm[j]) / (2.0 * h) - qd[j]).abs() < 1e-6);
                assert!(((vp[j] - vm[j]) / (2.0 * h) - qdd[j]).abs() < 1e-5);
            }
        }
        let s = tr.sample(opts.duration, SAMPLE_HZ);
        assert_eq!(limit_violation(&s, &joint_boxes(&model, &opts)), [0.0; 3]);
    }

    #[test]
    fn csv_round_trip_and_interpolation() {
        let model = planar();
        let d = design(
            &model,
            None,
            &ExciteOptions {
                evaluations: 0,
                ..ExciteOptions::default()
            },
        )
        .unwrap();
        let s = d.trajectory.sample(10.0, SAMPLE_HZ);
        let dir = std::env::temp_dir().join(format!("sensorless-excite-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.csv");
        std::fs::write(&path, s.to_csv(&model.coord_names())).unwrap();
        let back = SampledTrajectory::read(&path, &model.coord_names()).unwrap();
        assert_eq!(back, s);
        // between rows: within the linear interpolation error of the series (1 ms steps)
        let (mut q, mut qd, mut qdd) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        let (mut qe, mut qde, mut qdde) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        back.eval(3.2105, &mut q, &mut qd, &mut qdd);
        d.trajectory.eval(3.2105, &mut qe, &mut qde, &mut qdde);
        for j in 0..2 {
            assert!((q[j] - qe[j]).abs() < 1e-5 && (qd[j] - qde[j]).abs() < 1e-4);
        }
        let missing = SampledTrajectory::read(&path, &["elbow".to_string()]).unwrap_err();
        assert!(
            missing.to_string().contains("no column 'q.elbow'"),
            "{missing}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
