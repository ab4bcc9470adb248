//! Offline identification: masses, friction, base parameters (any [`ParamMap`]) fitted by
//! regularised weighted least squares over a contact-free window of a joint log — what
//! `sensorless identify` runs, and what `estimate --fit` starts from.
//!
//! Entry points: [`identify`] (samples → [`Fit`]), [`FitFile`] (the JSON of `identify --json`),
//! [`zero_phase_lowpass`].
//!
//! # The equations fitted
//! Offline, nothing has to be causal, and no acceleration has to be formed. Over each sampling
//! interval `[t_k, t_(k+1))` (the torque `τ_k` held, as the joint-log format says) the momentum
//! form of the dynamics (design.md, step 4), `ṗ = τ + β + τ_ext` with `p = Y_p·π` and
//! `β = Y_β·π`, integrates to
//!
//! ```text
//! (Y_p(k+1) − Y_p(k))·π − h_k·(Y_β(k) + Y_β(k+1))/2·π = h_k·τ_k          (τ_ext = 0)
//! ```
//!
//! (trapezoidal rule for `∫β`, O(h³)). It is linear in π, needs only q and q̇, and holds for
//! non-uniform steps. Velocity noise enters `Y_p` directly, so every column of it (and the
//! right-hand side) is low-passed by the same **zero-phase** filter (a second-order Butterworth run
//! forward and backward, 5 Hz by default): a linear filter applied to every column keeps the
//! equation exact while averaging the noise out. Then, with the map `π = A·θ + b`,
//!
//! ```text
//! min_θ ‖W·(Φ·A·θ + Φ·b − T)‖² + λ·‖S⁻¹(θ − θ_nominal)‖²
//! ```
//!
//! `S` the parameter scales (so that the normal matrix is dimensionless and its condition number
//! means something), `W` one weight per joint (the inverse of that joint's residual RMS after a
//! first unweighted pass, bounded to a ratio of 100), `λ = regularization · trace(N)/p`. Estimates
//! are kept physical: masses above 0.1 % of their URDF value and friction and armature ≥ 0 by an
//! active set (a parameter that comes out below its bound is fixed there and the rest re-solved);
//! full inertial blocks by [`project_physical`].

use super::estimator::build_param_map;
use crate::dynamics::params::{project_physical, ParamMap, ThetaKind};
use crate::dynamics::{momentum_regressors, Workspace};
use crate::io::joint_log::Sample;
use crate::model::Model;
use crate::spatial::PARAMS_PER_BODY;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Settings of [`identify`].
#[derive(Clone, Debug, PartialEq)]
pub struct IdentifyOptions {
    /// Parameter maps to fit: `masses`, `friction`, `base`, `inertial` or parameter names.
    pub params: Vec<String>,
    /// Start of the window (s); `None`: the first row.
    pub from: Option<f64>,
    /// End of the window (s, inclusive); `None`: the last row.
    pub until: Option<f64>,
    /// Cutoff of the zero-phase low-pass (Hz). Default 5.
    pub filter_hz: f64,
    /// Relative regularisation toward the URDF's values (`λ = regularization · trace(N)/p`).
    /// Default 1e-6.
    pub regularization: f64,
}

impl Default for IdentifyOptions {
    fn default() -> Self {
        Self {
            params: Vec::new(),
            from: None,
            until: None,
            filter_hz: 5.0,
            regularization: 1e-6,
        }
    }
}

/// Why [`identify`] could not fit.
#[derive(Debug, Error)]
pub enum IdentifyError {
    /// A setting is wrong (names the option).
    #[error("{key}: {reason}")]
    Config {
        /// The option, e.g. `--params`.
        key: String,
        /// Why.
        reason: String,
    },
    /// The window holds too few rows.
    #[error("window [{from}, {until}] s holds {rows} rows of the log: {reason}")]
    Window {
        /// Start asked for.
        from: f64,
        /// End asked for.
        until: f64,
        /// Rows found.
        rows: usize,
        /// What is needed.
        reason: String,
    },
}

/// The result of [`identify`].
#[derive(Clone, Debug)]
pub struct Fit {
    /// Names of the fitted parameters θ (as [`ParamMap::names`]).
    pub names: Vec<String>,
    /// Fitted values.
    pub values: DVector<f64>,
    /// The URDF's values (θ at the model's own parameters).
    pub nominal: DVector<f64>,
    /// What each θ is.
    pub kinds: Vec<ThetaKind>,
    /// The maps asked for (`masses`, `friction`, ...), as given.
    pub map: Vec<String>,
    /// For base parameters: each combination written out.
    pub descriptions: Vec<String>,
    /// Condition number of the scaled, weighted normal matrix (∞ if singular).
    pub condition: f64,
    /// RMS over rows and joints of the (filtered) torque residual at the fit (N m).
    pub rms_residual_nm: f64,
    /// The same per joint.
    pub rms_residual_joint: Vec<f64>,
    /// RMS residual with the URDF's values (N m), for comparison.
    pub rms_nominal_nm: f64,
    /// RMS of the (filtered) joint torque itself over the window (N m).
    pub rms_torque_nm: f64,
    /// Times of the first and last rows used.
    pub window: [f64; 2],
    /// Rows (samples) used.
    pub rows: usize,
    /// Parameters that ended on a bound (mass floor, zero friction) or were projected.
    pub constrained: Vec<String>,
    /// The full parameter vector π at the fit (`A·θ + b`, inertial blocks projected).
    pub params_full: DVector<f64>,
}

/// One fitted parameter in the JSON of `identify --json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitParam {
    /// Parameter name (`link2.mass`, `joint1.fv`, `base.3`, ...).
    pub name: String,
    /// Fitted value.
    pub value: f64,
    /// The URDF's value.
    pub nominal: f64,
}

/// The file `identify --json` writes and `estimate --fit` reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitFile {
    /// The fitted parameters.
    pub params: Vec<FitParam>,
    /// The maps fitted (`masses`, `friction`, `base`, or names).
    pub map: Vec<String>,
    /// Condition number of the scaled normal matrix (`null`: singular).
    pub condition: Option<f64>,
    /// RMS torque residual at the fit (N m).
    pub rms_residual_nm: f64,
    /// `[t0, t1]` of the rows used.
    pub window: [f64; 2],
    /// The residual per joint (N m).
    #[serde(default)]
    pub rms_residual_joint_nm: Vec<f64>,
    /// The residual with the URDF's values (N m).
    #[serde(default)]
    pub rms_nominal_nm: Option<f64>,
    /// Rows used.
    #[serde(default)]
    pub rows: Option<usize>,
    /// Parameters that ended on a bound or were projected onto the physical set.
    #[serde(default)]
    pub constrained: Vec<String>,
    /// The base-parameter combinations, written out.
    #[serde(default)]
    pub descriptions: Vec<String>,
    /// The coordinates (joint names) of the model fitted.
    #[serde(default)]
    pub joints: Vec<String>,
}

impl Fit {
    /// The JSON form (`identify --json`).
    pub fn to_file(&self, model: &Model) -> FitFile {
        FitFile {
            params: (0..self.names.len())
                .map(|j| FitParam {
                    name: self.names[j].clone(),
                    value: self.values[j],
                    nominal: self.nominal[j],
                })
                .collect(),
            map: self.map.clone(),
            condition: self.condition.is_finite().then_some(self.condition),
            rms_residual_nm: self.rms_residual_nm,
            window: self.window,
            rms_residual_joint_nm: self.rms_residual_joint.clone(),
            rms_nominal_nm: Some(self.rms_nominal_nm),
            rows: Some(self.rows),
            constrained: self.constrained.clone(),
            descriptions: self.descriptions.clone(),
            joints: model.coord_names(),
        }
    }
}

/// Zero-phase low-pass of a uniformly sampled signal, in place: a second-order Butterworth
/// (bilinear transform, cutoff pre-warped) run forward, then backward, each pass started in the
/// steady state of its first input (so a constant passes unchanged, and the operation is linear).
/// The magnitude response is `1/(1 + (f/f_c)⁴)`, the phase zero. A cutoff at or above 0.45/dt
/// leaves `x` unchanged.
pub fn zero_phase_lowpass(x: &mut [f64], cutoff_hz: f64, dt: f64) {
    if x.len() < 2 || !(cutoff_hz > 0.0 && dt > 0.0) || cutoff_hz * dt >= 0.45 {
        return;
    }
    let c = Biquad::butterworth(cutoff_hz, dt);
    c.run(x.iter_mut());
    c.run(x.iter_mut().rev());
}

#[derive(Clone, Copy, Debug)]
struct Biquad {
    b0: f64,
    b1: f64,
    b2: f64,
    a1: f64,
    a2: f64,
}

impl Biquad {
    fn butterworth(fc: f64, dt: f64) -> Self {
        let k = (std::f64::consts::PI * fc * dt).tan();
        let q = std::f64::consts::FRAC_1_SQRT_2;
        let norm = 1.0 / (1.0 + k / q + k * k);
        let b0 = k * k * norm;
        Self {
            b0,
            b1: 2.0 * b0,
            b2: b0,
            a1: 2.0 * (k * k - 1.0) * norm,
            a2: (1.0 - k / q + k * k) * norm,
        }
    }

    /// Direct form II transposed over the values, in their iteration order.
    fn run<'a>(&self, mut it: impl Iterator<Item = &'a mut f64>) {
        let Some(first) = it.next() else { return };
        let x0 = *first;
        // steady state of a constant input x0 (unity DC gain)
        let mut z2 = (self.b2 - self.a2) * x0;
        let mut z1 = (self.b1 - self.a1) * x0 + z2;
        let mut step = |v: &mut f64| {
            let x = *v;
            let y = self.b0 * x + z1;
            z1 = self.b1 * x - self.a1 * y + z2;
            z2 = self.b2 * x - self.a2 * y;
            *v = y;
        };
        step(first);
        for v in it {
            step(v);
        }
    }
}

fn cfg_err(key: &str, reason: impl Into<String>) -> IdentifyError {
    IdentifyError::Config {
        key: key.to_string(),
        reason: reason.into(),
    }
}

/// Lower bound of a parameter (`None`: unbounded), from its kind and URDF value.
fn lower_bound(kind: ThetaKind, nominal: f64) -> Option<f64> {
    match kind {
        ThetaKind::Mass(_) => Some(1e-3 * nominal.abs().max(1e-6)),
        ThetaKind::Viscous | ThetaKind::Coulomb | ThetaKind::Armature => Some(0.0),
        ThetaKind::Inertial(..) | ThetaKind::Base => None,
    }
}

/// Scale of a parameter for the normal matrix and the regularisation (as the adapter's).
fn param_scale(kind: ThetaKind, nominal: f64) -> f64 {
    let s = nominal.abs();
    match kind {
        ThetaKind::Viscous | ThetaKind::Coulomb => s.max(0.1),
        ThetaKind::Armature => s.max(0.01),
        _ => s.max(1e-3),
    }
}

/// Fits the parameters `opts.params` of `model` to the rows of `samples` in the window.
/// `samples` without measured velocities are differentiated centrally.
///
/// # Errors
/// [`IdentifyError::Config`] for an unknown map or bad option, [`IdentifyError::Window`] when the
/// window holds too few rows for the parameters.
pub fn identify(
    model: &Model,
    samples: &[Sample],
    opts: &IdentifyOptions,
) -> Result<Fit, IdentifyError> {
    if opts.params.iter().all(|p| p.trim().is_empty()) {
        return Err(cfg_err(
            "--params",
            "nothing to fit: give masses, friction, base (comma-separated)",
        ));
    }
    if !(opts.filter_hz.is_finite() && opts.filter_hz > 0.0) {
        return Err(cfg_err("--filter-hz", "must be a positive frequency"));
    }
    if !(opts.regularization.is_finite() && opts.regularization >= 0.0) {
        return Err(cfg_err("--regularization", "must be a number >= 0"));
    }
    let map =
        build_param_map(model, &opts.params).map_err(|e| cfg_err("--params", e.to_string()))?;
    let np = map.len();
    if np == 0 {
        return Err(cfg_err(
            "--params",
            "the maps name no parameter of this model",
        ));
    }
    let n = model.dof();
    let from = opts.from.unwrap_or(f64::NEG_INFINITY);
    let until = opts.until.unwrap_or(f64::INFINITY);
    let idx: Vec<usize> = (0..samples.len())
        .filter(|&k| samples[k].t >= from && samples[k].t <= until)
        .collect();
    let rows = idx.len();
    let need = (np / n.max(1) + 2).max(10);
    if rows < need {
        return Err(IdentifyError::Window {
            from,
            until,
            rows,
            reason: format!("at least {need} are needed to fit {np} parameters"),
        });
    }
    let (i0, i1) = (idx[0], idx[rows - 1]);
    let win = &samples[i0..=i1];

    // velocities: measured, or central differences of q over the whole log
    let velocity = |k: usize, out: &mut [f64]| {
        let s = &samples[k];
        if s.has_dq {
            out.copy_from_slice(s.dq.as_slice());
        } else {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(samples.len() - 1));
            let dt = samples[b].t - samples[a].t;
            for j in 0..n {
                out[j] = if dt > 0.0 {
                    (samples[b].q[j] - samples[a].q[j]) / dt
                } else {
                    0.0
                };
            }
        }
    };

    // per sample: Y_p·A | Y_p·b and Y_β·A | Y_β·b, as n × (np + 1)
    let w = np + 1;
    let mut ws = Workspace::new(model);
    let p = model.nparams();
    let (mut yp, mut yb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
    let (mut ypa, mut yba) = (DMatrix::zeros(n, np), DMatrix::zeros(n, np));
    let (mut ypb, mut ybb) = (vec![0.0; n], vec![0.0; n]);
    let mut qd = vec![0.0; n];
    // interval equations, channel-major: channel (j, c) for c in 0..np (θ), np (offset),
    // np + 1 (right-hand side h·τ); sample k's regressors in `cur`, sample k−1's in `prev`
    let m = rows - 1;
    let cw = w + 1;
    let mut ch = vec![0.0; n * cw * m];
    let mut steps = Vec::with_capacity(m);
    let (mut prev_p, mut prev_b) = (vec![0.0; n * w], vec![0.0; n * w]);
    let (mut cur_p, mut cur_b) = (vec![0.0; n * w], vec![0.0; n * w]);
    for (r, s) in win.iter().enumerate() {
        velocity(i0 + r, &mut qd);
        momentum_regressors(model, &mut ws, s.q.as_slice(), &qd, &mut yp, &mut yb);
        map.apply(&yp, &mut ypa, &mut ypb);
        map.apply(&yb, &mut yba, &mut ybb);
        for j in 0..n {
            for c in 0..np {
                cur_p[j * w + c] = ypa[(j, c)];
                cur_b[j * w + c] = yba[(j, c)];
            }
            cur_p[j * w + np] = ypb[j];
            cur_b[j * w + np] = ybb[j];
        }
        if r > 0 {
            let k = r - 1;
            let h = s.t - win[k].t;
            steps.push(h);
            for j in 0..n {
                for c in 0..w {
                    let (i, v) = (j * w + c, &mut ch[(j * cw + c) * m + k]);
                    *v = (cur_p[i] - prev_p[i]) - 0.5 * h * (prev_b[i] + cur_b[i]);
                }
                ch[(j * cw + w) * m + k] = h * win[k].tau[j];
            }
        }
        std::mem::swap(&mut prev_p, &mut cur_p);
        std::mem::swap(&mut prev_b, &mut cur_b);
    }
    steps.sort_by(|a, b| a.total_cmp(b));
    let h_med = steps[m / 2];
    for chan in ch.chunks_mut(m) {
        zero_phase_lowpass(chan, opts.filter_hz, h_med);
        for v in chan.iter_mut() {
            *v /= h_med;
        }
    }
    let col = |j: usize, c: usize| &ch[(j * cw + c) * m..(j * cw + c + 1) * m];

    // normal equations per joint: N_j = Σ a aᵀ, r_j = Σ a (rhs − offset), e_j = Σ (rhs − offset)²
    let scale: Vec<f64> = (0..np)
        .map(|c| param_scale(map.kind[c], map.nominal[c]))
        .collect();
    let mut nj = vec![DMatrix::<f64>::zeros(np, np); n];
    let mut rj = vec![DVector::<f64>::zeros(np); n];
    let mut ej = vec![0.0; n];
    let mut tj = vec![0.0; n];
    let mut a = vec![0.0; np];
    for j in 0..n {
        let (off, rhs) = (col(j, np), col(j, np + 1));
        for k in 0..m {
            for c in 0..np {
                a[c] = col(j, c)[k] * scale[c];
            }
            let y = rhs[k] - off[k];
            let nm = &mut nj[j];
            for c1 in 0..np {
                if a[c1] == 0.0 {
                    continue;
                }
                for c2 in c1..np {
                    nm[(c1, c2)] += a[c1] * a[c2];
                }
                rj[j][c1] += a[c1] * y;
            }
            ej[j] += y * y;
            tj[j] += rhs[k] * rhs[k];
        }
        let nm = &mut nj[j];
        for c1 in 0..np {
            for c2 in 0..c1 {
                nm[(c1, c2)] = nm[(c2, c1)];
            }
        }
    }
    // residual sum of squares of joint j at scaled z: e − 2 rᵀz + zᵀ N z
    let rss = |j: usize, z: &DVector<f64>| -> f64 {
        (ej[j] - 2.0 * rj[j].dot(z) + z.dot(&(&nj[j] * z))).max(0.0)
    };
    let z_nom = DVector::from_fn(np, |c, _| map.nominal[c] / scale[c]);
    let lower: Vec<Option<f64>> = (0..np)
        .map(|c| lower_bound(map.kind[c], map.nominal[c]).map(|l| l / scale[c]))
        .collect();

    let solve = |weights: &[f64]| -> (DVector<f64>, DMatrix<f64>, Vec<usize>) {
        let mut nm = DMatrix::zeros(np, np);
        let mut r = DVector::zeros(np);
        for j in 0..n {
            let w2 = weights[j] * weights[j];
            nm += &nj[j] * w2;
            r += &rj[j] * w2;
        }
        let lam = opts.regularization * nm.trace().max(1e-300) / np as f64;
        let mut fixed: Vec<Option<f64>> = vec![None; np];
        let mut z = z_nom.clone();
        for _ in 0..=np {
            let free: Vec<usize> = (0..np).filter(|&c| fixed[c].is_none()).collect();
            let nf = free.len();
            let mut a = DMatrix::zeros(nf, nf);
            let mut b = DVector::zeros(nf);
            for (i, &ci) in free.iter().enumerate() {
                b[i] = r[ci] + lam * z_nom[ci];
                for (k, &ck) in free.iter().enumerate() {
                    a[(i, k)] = nm[(ci, ck)];
                }
                a[(i, i)] += lam;
                for c in 0..np {
                    if let Some(v) = fixed[c] {
                        b[i] -= nm[(ci, c)] * v;
                    }
                }
            }
            let sol = a
                .clone()
                .cholesky()
                .map(|ch| ch.solve(&b))
                .or_else(|| a.clone().lu().solve(&b))
                .unwrap_or_else(|| DVector::from_fn(nf, |i, _| z_nom[free[i]]));
            for (i, &ci) in free.iter().enumerate() {
                z[ci] = sol[i];
            }
            for c in 0..np {
                if let Some(v) = fixed[c] {
                    z[c] = v;
                }
            }
            let mut violated = false;
            for &ci in &free {
                if let Some(lb) = lower[ci] {
                    if z[ci] < lb {
                        fixed[ci] = Some(lb);
                        violated = true;
                    }
                }
            }
            if !violated {
                break;
            }
        }
        let bound = (0..np).filter(|&c| fixed[c].is_some()).collect();
        (z, nm, bound)
    };

    // pass 1 unweighted; pass 2 weighted by each joint's residual RMS (bounded to a ratio of 100)
    let (z1, _, _) = solve(&vec![1.0; n]);
    let e1: Vec<f64> = (0..n).map(|j| (rss(j, &z1) / m as f64).sqrt()).collect();
    let emax = e1.iter().cloned().fold(0.0, f64::max);
    let weights: Vec<f64> = if emax > 0.0 {
        e1.iter().map(|&e| 1.0 / e.max(emax / 100.0)).collect()
    } else {
        vec![1.0; n]
    };
    let (z, nm, bound) = solve(&weights);
    // condition of the scaled, weighted normal matrix (weights normalised to a max of 1)
    let wmax = weights.iter().cloned().fold(0.0, f64::max);
    let eig = (nm / (wmax * wmax)).symmetric_eigenvalues();
    let (emin, emax_n) = eig.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    let condition = if emin > 0.0 {
        emax_n / emin
    } else {
        f64::INFINITY
    };

    let mut theta = DVector::from_fn(np, |c, _| z[c] * scale[c]);
    let mut constrained: Vec<String> = bound.iter().map(|&c| map.names[c].clone()).collect();
    let mut pi = DVector::zeros(model.nparams());
    map.to_full(theta.as_slice(), &mut pi);
    project_inertial(&map, &mut theta, &mut pi, &mut constrained);

    // residuals at the fit and at the nominal values (unweighted, per joint)
    let zf = DVector::from_fn(np, |c, _| theta[c] / scale[c]);
    let rms_residual_joint: Vec<f64> = (0..n).map(|j| (rss(j, &zf) / m as f64).sqrt()).collect();
    let tot = |z: &DVector<f64>| ((0..n).map(|j| rss(j, z)).sum::<f64>() / (n * m) as f64).sqrt();
    Ok(Fit {
        names: map.names.clone(),
        values: theta,
        nominal: map.nominal.clone(),
        kinds: map.kind.clone(),
        map: opts.params.clone(),
        descriptions: map.descriptions.clone(),
        condition,
        rms_residual_nm: tot(&zf),
        rms_residual_joint,
        rms_nominal_nm: tot(&z_nom),
        rms_torque_nm: (tj.iter().sum::<f64>() / (n * m) as f64).sqrt(),
        window: [win[0].t, win[rows - 1].t],
        rows,
        constrained,
        params_full: pi,
    })
}

/// Projects every fully fitted inertial block of π onto the physical set, and θ with it.
fn project_inertial(
    map: &ParamMap,
    theta: &mut DVector<f64>,
    pi: &mut DVector<f64>,
    constrained: &mut Vec<String>,
) {
    let mut bodies: Vec<usize> = map
        .kind
        .iter()
        .filter_map(|k| match k {
            ThetaKind::Inertial(b, _) => Some(*b),
            _ => None,
        })
        .collect();
    bodies.sort_unstable();
    bodies.dedup();
    for b in bodies {
        let block = &mut pi.as_mut_slice()[PARAMS_PER_BODY * b..PARAMS_PER_BODY * (b + 1)];
        if project_physical(block, 1e-6) {
            for (c, k) in map.kind.iter().enumerate() {
                if let ThetaKind::Inertial(bb, kk) = k {
                    if *bb == b {
                        let (i, coef) = map.columns[c][0];
                        debug_assert_eq!(i, PARAMS_PER_BODY * b + kk);
                        theta[c] = pi[i] / coef;
                        constrained.push(map.names[c].clone());
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_phase_keeps_constants_and_slow_sines() {
        let dt = 1e-3;
        let mut c = vec![2.5; 1000];
        zero_phase_lowpass(&mut c, 5.0, dt);
        assert!(c.iter().all(|v| (v - 2.5).abs() < 1e-12));
        let mut s: Vec<f64> = (0..5000).map(|k| (k as f64 * dt).sin()).collect();
        zero_phase_lowpass(&mut s, 5.0, dt);
        // 1 rad/s against 5 Hz: |H| = 1/(1 + (0.159/5)^4) ≈ 1 − 1e-6; no phase lag
        for k in 1000..4000 {
            assert!((s[k] - (k as f64 * dt).sin()).abs() < 1e-4, "k = {k}");
        }
        // 50 Hz is gone
        let mut f: Vec<f64> = (0..5000)
            .map(|k| (2.0 * std::f64::consts::PI * 50.0 * k as f64 * dt).sin())
            .collect();
        zero_phase_lowpass(&mut f, 5.0, dt);
        assert!(f[1000..4000].iter().all(|v| v.abs() < 1e-3));
    }
}
