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
//!
//! # Masses
//! With `--physical`, a scaled body (the `masses` map) is physically consistent exactly when its
//! mass is positive (its pseudo-inertia is the URDF's, scaled), which the fit keeps as `exp(s)`;
//! there is no 0.1 % floor. On a fixed base the masses of the first links barely show in the
//! torques (panda_link1 turns about the vertical), and unconstrained least squares uses them to
//! absorb other model error (on the real Panda it drives panda_link1 and panda_link2 toward 0).
//! A weak Gaussian prior around the URDF value, relative sd [`DEFAULT_MASS_PRIOR`]
//! (`--mass-prior`), counted once per independent sample of the filtered residual, keeps such
//! masses near the URDF while leaving identifiable ones to the data.
//!
//! # Uncertainty
//! Each parameter's standard deviation is `√(σ²·(H⁻¹)_cc)·scale_c` with σ² the weighted
//! residual variance times the residual's correlation length (the low-pass makes neighbouring
//! rows dependent), and the condition number that of the scaled, weighted normal matrix. Per
//! joint, the residual's variance as a function of speed (`c0 + c1·q̇²`,
//! [`crate::observer::uncertainty`]) goes into `--json` for `estimate`'s `tau_ext_sd`.

mod filter;
mod interior;
mod normal;
mod payload;
mod physical;
mod solve;

pub use filter::zero_phase_lowpass;
pub use payload::{PayloadEstimate, PayloadInertia, PayloadOptions, PAYLOAD_INERTIA_SD_RATIO};
pub use physical::{Method as PhysicalMethod, PhysicalSolve};

use crate::dynamics::params::build_param_map;
use crate::dynamics::params::{project_physical, ParamMap, PayloadShape, ThetaKind};
use crate::io::joint_log::Sample;
use crate::model::{FrictionModel, FrictionTerm, Model, Slot};
use crate::observer::uncertainty::ResidualModel;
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
    /// Keep every fitted body physically consistent (`--physical`: a log-det barrier
    /// interior-point method, [`PhysicalSolve`]).
    pub physical: bool,
    /// The delay of τ behind q, q̇ (`--delay`).
    pub delay: Delay,
    /// Rows per chunk of the streaming normal equations (0: automatic; for tests).
    pub chunk_rows: usize,
    /// The joint friction model to fit (`--friction`; `None`: the model's own, viscous +
    /// Coulomb). With [`FrictionTerm::Stribeck`] the Stribeck velocity is searched on a grid
    /// ([`STRIBECK_VELOCITIES`]), the linear terms solved exactly at each.
    pub friction: Option<FrictionModel>,
    /// Relative standard deviation of a Gaussian prior of each fitted mass (`masses` map) around
    /// its URDF value (`--mass-prior`; `None`: [`DEFAULT_MASS_PRIOR`] with `--physical`, none
    /// without; 0: none). Module docs, "Masses".
    pub mass_prior: Option<f64>,
    /// An unknown load rigidly attached at a frame, fitted with the rest of the model known
    /// (`--payload-at`; [`PayloadOptions`]). `params` may then be empty.
    pub payload: Option<PayloadOptions>,
}

/// The default relative prior of a fitted mass with `--physical` (module docs, "Masses").
pub const DEFAULT_MASS_PRIOR: f64 = 0.25;

/// The Stribeck velocities (rad/s or m/s) `identify` tries when the friction model holds
/// [`FrictionTerm::Stribeck`]: the one with the smallest residual is kept.
pub const STRIBECK_VELOCITIES: [f64; 8] = [0.01, 0.02, 0.035, 0.05, 0.075, 0.1, 0.15, 0.25];

/// How far the logged torque lags the logged kinematics: τ logged at `t + S` belongs to the
/// kinematics logged at `t` (`S < 0`: the kinematics lag).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Delay {
    /// A known delay (s); 0 = aligned.
    Fixed(f64),
    /// Searched over ±20 ms (in steps of the median sampling interval): the delay whose fit on
    /// the first 70 % of the window predicts the last 30 % best.
    Auto,
}

/// Half-width of the `--delay auto` search (s).
pub const AUTO_DELAY_SPAN: f64 = 0.020;

impl Default for IdentifyOptions {
    fn default() -> Self {
        Self {
            params: Vec::new(),
            from: None,
            until: None,
            filter_hz: 5.0,
            regularization: 1e-6,
            physical: false,
            delay: Delay::Fixed(0.0),
            chunk_rows: 0,
            friction: None,
            mass_prior: None,
            payload: None,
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
    /// Standard deviation of each fitted value (module docs, "Uncertainty").
    pub sd: Vec<f64>,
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
    /// Whether the fit was constrained to physical bodies (`--physical`).
    pub physical: bool,
    /// The delay of τ behind the kinematics used (s).
    pub delay_s: f64,
    /// With `--delay auto`: `[delay s, held-out residual RMS N m]` per candidate.
    pub delay_scores: Vec<[f64; 2]>,
    /// With `--physical`: how the fit was solved (method, iterations, duality gap).
    pub physical_solver: Option<PhysicalSolve>,
    /// The low-pass cutoff the equations went through (Hz).
    pub filter_hz: f64,
    /// The friction model fitted.
    pub friction: FrictionModel,
    /// The Stribeck velocity used (rad/s or m/s; with [`FrictionTerm::Stribeck`] only).
    pub stribeck_velocity: Option<f64>,
    /// With a Stribeck search: `[v_s, residual RMS N m]` per candidate.
    pub stribeck_scores: Vec<[f64; 2]>,
    /// Per joint, the residual variance at the fit as `[c0, c1]` of `c0 + c1·q̇²`
    /// ([`crate::observer::uncertainty`]).
    pub residual_variance: Vec<[f64; 2]>,
    /// The covariance of the fitted values (module docs, "Uncertainty"; `sd` is the root of its
    /// diagonal).
    pub covariance: DMatrix<f64>,
    /// With [`IdentifyOptions::payload`]: the load fitted, in the form `estimate --payload` reads.
    pub payload: Option<PayloadEstimate>,
    /// Stretches of the window whose residual stands far above its level (a contact in the
    /// window?), in time order.
    pub contact_suspects: Vec<ContactSuspect>,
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
    /// Its standard deviation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sd: Option<f64>,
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
    /// Whether every body was kept physically consistent.
    #[serde(default)]
    pub physical: bool,
    /// The delay of τ behind the kinematics (s) the fit used (`estimate --delay`).
    #[serde(default)]
    pub delay_s: f64,
    /// The joint friction model fitted (keywords of `identify --friction`, e.g.
    /// `viscous,coulomb,offset`); absent: the URDF's viscous + Coulomb. `estimate --fit` builds
    /// its model with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<String>,
    /// The Stribeck velocity of the fit (rad/s or m/s), with a Stribeck term.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stribeck_velocity: Option<f64>,
    /// The residual's variance per joint as a function of speed: `estimate --fit` reports
    /// `tau_ext_sd.<joint>` from it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau_ext_sd: Option<ResidualModel>,
    /// A load fitted at a frame (`identify --payload-at`): `estimate --fit` adds it to the model
    /// at that frame (its parameters are not in `params`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload: Option<PayloadEstimate>,
}

impl FitFile {
    /// The model `estimate --fit` runs: `model` with this fit's friction model (the fitted
    /// terms get their slots in π; their values are then set from [`FitFile::params`]).
    ///
    /// # Errors
    /// The `friction` field is not a friction model.
    pub fn model_for(&self, model: &Model) -> Result<Model, String> {
        let Some(text) = &self.friction else {
            return Ok(model.clone());
        };
        let fm = FrictionModel::parse(text).map_err(|e| format!("friction: {e}"))?;
        if fm == model.friction_model() && self.stribeck_velocity.is_none() {
            return Ok(model.clone());
        }
        Ok(model.with_friction_model(fm, self.stribeck_velocity))
    }
}

impl Fit {
    /// The JSON form (`identify --json`).
    pub fn to_file(&self, model: &Model) -> FitFile {
        FitFile {
            params: (0..self.names.len())
                .filter(|&j| !matches!(self.kinds[j], ThetaKind::Payload(_)))
                .map(|j| FitParam {
                    name: self.names[j].clone(),
                    value: self.values[j],
                    nominal: self.nominal[j],
                    sd: self.sd[j].is_finite().then_some(self.sd[j]),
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
            physical: self.physical,
            delay_s: self.delay_s,
            friction: (self.friction != FrictionModel::VISCOUS_COULOMB)
                .then(|| self.friction.keywords()),
            stribeck_velocity: self.stribeck_velocity,
            tau_ext_sd: (!self.residual_variance.is_empty()).then(|| ResidualModel {
                joints: model.coord_names(),
                variance_at_rest: self.residual_variance.iter().map(|c| c[0]).collect(),
                variance_per_speed2: self.residual_variance.iter().map(|c| c[1]).collect(),
                by_cutoff: Vec::new(),
                prediction_factor: crate::observer::uncertainty::prediction_factor(
                    self.names.len(),
                    self.independent_samples(),
                ),
            }),
            payload: self.payload.clone(),
        }
    }
}

fn cfg_err(key: &str, reason: impl Into<String>) -> IdentifyError {
    IdentifyError::Config {
        key: key.to_string(),
        reason: reason.into(),
    }
}

/// Lower bound of a parameter (`None`: unbounded), from its kind and URDF value: the adapter's
/// physical range ([`ThetaKind::bounds`]).
fn lower_bound(kind: ThetaKind, nominal: f64, scale: f64) -> Option<f64> {
    let (lo, _) = kind.bounds(nominal, scale);
    lo.is_finite().then_some(lo)
}

/// Scale of θ entry `c` for the normal matrix and the regularisation: the adapter's
/// ([`ThetaKind::scale`]), except that every friction term (the signed ones too, which the
/// adapter files as unconstrained) gets friction's floor of 0.1.
fn param_scale(model: &Model, map: &ParamMap, c: usize) -> f64 {
    let (kind, nominal) = (map.kind[c], map.nominal[c]);
    match map.columns[c].as_slice() {
        [(i, _)] if matches!(model.layout().slot(*i), Slot::Friction { .. }) => {
            nominal.abs().max(0.1)
        }
        _ => kind.scale(nominal),
    }
}

/// The maps actually fitted: with `--physical`, `base` becomes `inertial` (the base parameters
/// follow from physical bodies; a base combination alone has no physical meaning).
fn fitted_maps(opts: &IdentifyOptions) -> Vec<String> {
    let mut maps: Vec<String> = Vec::new();
    for p in &opts.params {
        let p = if opts.physical && p == "base" {
            "inertial".to_string()
        } else {
            p.clone()
        };
        if !maps.contains(&p) {
            maps.push(p);
        }
    }
    maps
}

/// Fits the parameters `opts.params` of `model` to the rows of `samples` in the window.
/// `samples` without measured velocities are differentiated centrally. With `opts.friction`,
/// the model's friction model is replaced first ([`Model::with_friction_model`]): the fit's
/// `params_full` is in that model's layout ([`Fit::model`]).
///
/// # Errors
/// [`IdentifyError::Config`] for an unknown map or bad option, [`IdentifyError::Window`] when the
/// window holds too few rows for the parameters.
pub fn identify(
    model: &Model,
    samples: &[Sample],
    opts: &IdentifyOptions,
) -> Result<Fit, IdentifyError> {
    let fm = opts.friction.unwrap_or(model.friction_model());
    if !fm.contains(FrictionTerm::Stribeck) {
        let m = model.with_friction_model(fm, None);
        let mut fit = fit_model(&m, samples, opts)?;
        fit.friction = fm;
        return Ok(fit);
    }
    // Stribeck's velocity enters nonlinearly: a grid, the linear terms solved exactly at each
    let mut best: Option<Fit> = None;
    let mut scores = Vec::new();
    for &vs in &STRIBECK_VELOCITIES {
        let m = model.with_friction_model(fm, Some(vs));
        let mut fit = fit_model(&m, samples, opts)?;
        scores.push([vs, fit.rms_residual_nm]);
        fit.friction = fm;
        fit.stribeck_velocity = Some(vs);
        if best
            .as_ref()
            .is_none_or(|b| fit.rms_residual_nm < b.rms_residual_nm)
        {
            best = Some(fit);
        }
    }
    let mut fit = best.expect("the grid is not empty");
    fit.stribeck_scores = scores;
    Ok(fit)
}

impl Fit {
    /// The residual's independent samples over the window: `2·ENBW·T` of the low-pass it went
    /// through (module docs, "Uncertainty").
    pub fn independent_samples(&self) -> f64 {
        2.0 * low_pass_enbw(self.filter_hz) * (self.window[1] - self.window[0])
    }

    /// The model the fit's `params_full` belongs to: `model` with the fitted friction model.
    pub fn model(&self, model: &Model) -> Model {
        model.with_friction_model(self.friction, self.stribeck_velocity)
    }
}

/// [`identify`] on a model whose friction model is the one to fit: with a payload, its fits
/// ([`payload`]), else one.
fn fit_model(
    model: &Model,
    samples: &[Sample],
    opts: &IdentifyOptions,
) -> Result<Fit, IdentifyError> {
    match &opts.payload {
        Some(p) => payload::fit(model, samples, opts, p),
        None => identify_model(model, samples, opts, None),
    }
}

/// One fit of `opts.params` (and of a load of the given shape at a frame) on a model whose
/// friction model is the one to fit.
fn identify_model(
    model: &Model,
    samples: &[Sample],
    opts: &IdentifyOptions,
    payload: Option<(usize, PayloadShape)>,
) -> Result<Fit, IdentifyError> {
    if opts.params.iter().all(|p| p.trim().is_empty()) && payload.is_none() {
        return Err(cfg_err(
            "--params",
            "nothing to fit: give masses, friction, base (comma-separated), or --payload-at",
        ));
    }
    if !(opts.filter_hz.is_finite() && opts.filter_hz > 0.0) {
        return Err(cfg_err("--filter-hz", "must be a positive frequency"));
    }
    if !(opts.regularization.is_finite() && opts.regularization >= 0.0) {
        return Err(cfg_err("--regularization", "must be a number >= 0"));
    }
    if let Delay::Fixed(d) = opts.delay {
        if !(d.is_finite() && d.abs() <= 1.0) {
            return Err(cfg_err(
                "--delay",
                "expected 'auto' or a delay in s within ±1",
            ));
        }
    }
    let maps = fitted_maps(opts);
    let mut map = build_param_map(model, &maps).map_err(|e| cfg_err("--params", e.to_string()))?;
    if let Some((frame, shape)) = payload {
        map.add_payload(model, frame, shape)
            .map_err(|e| cfg_err("--payload-at", e.reason))?;
    }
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
    let m = rows - 1;

    let scale: Vec<f64> = (0..np).map(|c| param_scale(model, &map, c)).collect();
    // delay candidates: the ±20 ms window in steps of the median sampling interval
    let (delays, split) = match opts.delay {
        Delay::Fixed(d) => (vec![d], usize::MAX),
        Delay::Auto => {
            let mut st: Vec<f64> = samples[i0..=i1]
                .windows(2)
                .map(|w| w[1].t - w[0].t)
                .collect();
            st.sort_by(|a, b| a.total_cmp(b));
            let h = st[st.len() / 2].max(1e-4);
            let k = (AUTO_DELAY_SPAN / h).round() as i64;
            let delays = (-k..=k).map(|i| i as f64 * h).collect();
            // fit on the first 70 % of the window, score the delay on the rest
            (delays, (m as f64 * 0.7) as usize)
        }
    };
    let setup = normal::Setup {
        map: &map,
        scale: &scale,
        filter_hz: opts.filter_hz,
        delays: &delays,
        split,
        chunk: opts.chunk_rows,
    };
    let (segs, h_med, chunks) = normal::accumulate(model, samples, i0, i1, &setup);
    let z_nom = DVector::from_fn(np, |c, _| map.nominal[c] / scale[c]);
    let lower: Vec<Option<f64>> = (0..np)
        .map(|c| lower_bound(map.kind[c], map.nominal[c], scale[c]).map(|l| l / scale[c]))
        .collect();
    let lsq = solve::LeastSquares {
        z_nom: &z_nom,
        lower: &lower,
        regularization: opts.regularization,
    };

    // the delay: the one whose fit on the first 70 % predicts the last 30 % best
    let mut delay_scores = Vec::new();
    let d_best = if delays.len() > 1 {
        let (fit, held) = (&segs[0], &segs[1]);
        let mut best = (f64::INFINITY, 0);
        for d in 0..delays.len() {
            let (z, _) = lsq.two_pass(fit, d);
            let e = ((0..n).map(|j| held.rss(d, j, &z)).sum::<f64>() / (n * held.m) as f64).sqrt();
            delay_scores.push([delays[d], e]);
            if e < best.0 {
                best = (e, d);
            }
        }
        best.1
    } else {
        0
    };
    let all = segs[0].plus(&segs[1]);
    let (_, weights) = lsq.two_pass(&all, d_best);
    let (mut hm, mut gv, _) = lsq.weighted(&all, d_best, &weights);
    // the residual is low-passed: about 2·ENBW·T independent samples
    let enbw = low_pass_enbw(opts.filter_hz);
    let correlation = (1.0 / (2.0 * enbw * h_med)).max(1.0);
    // the masses' prior (module docs, "Masses"): weighted rows have unit variance, and
    // `correlation` rows make one independent sample, so a prior of relative sd ρ on θ = z·m₀
    // adds correlation/ρ² to the diagonal
    let prior = opts.mass_prior.unwrap_or(if opts.physical {
        DEFAULT_MASS_PRIOR
    } else {
        0.0
    });
    if prior > 0.0 {
        for c in 0..np {
            if let ThetaKind::Mass(_) = map.kind[c] {
                let lam = correlation / (prior * prior) * (map.nominal[c] / scale[c]).powi(2);
                hm[(c, c)] += lam;
                gv[c] += lam * z_nom[c];
            }
        }
    }
    let (z, bound, physical_solver) = if opts.physical {
        let sol = physical::solve(&hm, &gv, &map.kind, &scale, &z_nom, &lower);
        (sol.z, sol.bound, Some(sol.solve))
    } else {
        let (z, bound) = lsq.active_set(&hm, &gv);
        (z, bound, None)
    };
    // condition of the scaled, weighted normal matrix (weights normalised to a max of 1), and
    // each parameter's standard deviation (module docs, "Uncertainty")
    let unreg = lsq.weighted_unregularized(&all, &weights);
    let wmax = weights.iter().cloned().fold(0.0, f64::max);
    let eig = (&unreg / (wmax * wmax)).symmetric_eigenvalues();
    let (emin, emax) = eig.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    let condition = if emin > 0.0 {
        emax / emin
    } else {
        f64::INFINITY
    };
    let wrss: f64 = (0..n)
        .map(|j| weights[j] * weights[j] * all.rss(d_best, j, &z))
        .sum();
    let dof_resid = ((n * all.m) as f64 - np as f64).max(1.0);
    let sigma2 = wrss / dof_resid * correlation;
    let cov = hm
        .clone()
        .cholesky()
        .map(|c| c.inverse())
        .unwrap_or_else(|| DMatrix::from_element(np, np, f64::NAN));
    let covariance = DMatrix::from_fn(np, np, |a, b| cov[(a, b)] * sigma2 * scale[a] * scale[b]);
    let sd: Vec<f64> = (0..np)
        .map(|c| covariance[(c, c)].max(0.0).sqrt())
        .collect();

    let mut theta = DVector::from_fn(np, |c, _| z[c] * scale[c]);
    let mut constrained: Vec<String> = bound.iter().map(|&c| map.names[c].clone()).collect();
    let mut pi = DVector::zeros(model.nparams());
    map.to_full(theta.as_slice(), &mut pi);
    if !opts.physical {
        project_inertial(&map, &mut theta, &mut pi, &mut constrained);
    }

    // residuals at the fit and at the nominal values (unweighted, per joint)
    let zf = DVector::from_fn(np, |c, _| theta[c] / scale[c]);
    let rms_residual_joint: Vec<f64> = (0..n)
        .map(|j| (all.rss(d_best, j, &zf) / all.m as f64).sqrt())
        .collect();
    let tot = |z: &DVector<f64>| {
        ((0..n).map(|j| all.rss(d_best, j, z)).sum::<f64>() / (n * all.m) as f64).sqrt()
    };
    let residual_variance: Vec<[f64; 2]> = (0..n)
        .map(|j| all.residual_variance_model(d_best, j, &zf))
        .collect();
    let rms_torque_nm = (all.tj[d_best].iter().sum::<f64>() / (n * all.m) as f64).sqrt();
    let contact_suspects =
        contact_suspects(&chunks, d_best, &zf, &residual_variance, rms_torque_nm);
    let win = &samples[i0..=i1];
    Ok(Fit {
        names: map.names.clone(),
        values: theta,
        nominal: map.nominal.clone(),
        sd,
        kinds: map.kind.clone(),
        map: maps,
        descriptions: map.descriptions.clone(),
        condition,
        rms_residual_nm: tot(&zf),
        rms_residual_joint,
        rms_nominal_nm: tot(&z_nom),
        rms_torque_nm,
        window: [win[0].t, win[rows - 1].t],
        rows,
        constrained,
        params_full: pi,
        physical: opts.physical,
        delay_s: delays[d_best],
        delay_scores,
        physical_solver,
        filter_hz: opts.filter_hz,
        friction: model.friction_model(),
        stribeck_velocity: None,
        stribeck_scores: Vec::new(),
        residual_variance,
        covariance,
        payload: None,
        contact_suspects,
    })
}

/// The equivalent noise bandwidth of the zero-phase low-pass at `filter_hz` (Hz):
/// `(3π/8√2)·f_c`.
fn low_pass_enbw(filter_hz: f64) -> f64 {
    3.0 * std::f64::consts::PI / (8.0 * std::f64::consts::SQRT_2) * filter_hz
}

/// A stretch of the window where the fit's residual is far above its own level: most likely a
/// contact (or a collision, or a payload change) inside the identification window, which biases
/// every parameter. Found after the fit from each chunk's own normal equations.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactSuspect {
    /// `[t0, t1]` of the stretch (s).
    pub window: [f64; 2],
    /// The joint (index) whose residual stands out most.
    pub joint: usize,
    /// Its residual RMS there (N m).
    pub rms_nm: f64,
    /// That RMS over what the window's typical stretch gives at the same speeds.
    pub ratio: f64,
}

/// Residual RMS ratio above which a chunk of the window is reported (the residual's heavy tail:
/// model error alone keeps each chunk within a factor of about 2 of its level).
const CONTACT_RATIO: f64 = 3.0;

/// Chunks of the window whose residual (at the fitted `z`, delay `d`) is more than
/// [`CONTACT_RATIO`] times its level on some joint. The level is the residual variance model
/// `c0 + c1·q̇²` of the fit, summed over the chunk's rows, times the median over chunks of the
/// observed / modelled ratio (so a contact that inflates the whole fit's variance still stands
/// out against the median chunk); residuals below 0.5 % of the torque RMS are never reported
/// (an exact model leaves rounding noise whose ratios mean nothing). Needs at least 4 chunks.
fn contact_suspects(
    chunks: &[normal::ChunkSums],
    d: usize,
    z: &DVector<f64>,
    variance: &[[f64; 2]],
    rms_torque_nm: f64,
) -> Vec<ContactSuspect> {
    if chunks.len() < 4 {
        return Vec::new();
    }
    let n = variance.len();
    // ratio[c][j]: observed over modelled residual sum of squares
    let ratio: Vec<Vec<f64>> = chunks
        .iter()
        .map(|c| {
            (0..n)
                .map(|j| {
                    let [c0, c1] = variance[j];
                    let modelled = c0 * c.sums.m as f64 + c1 * c.sums.w1[j];
                    c.sums.rss(d, j, z) / modelled.max(1e-300)
                })
                .collect()
        })
        .collect();
    let median: Vec<f64> = (0..n)
        .map(|j| {
            let mut r: Vec<f64> = ratio.iter().map(|rc| rc[j]).collect();
            r.sort_by(f64::total_cmp);
            r[r.len() / 2]
        })
        .collect();
    let floor = 5e-3 * rms_torque_nm;
    let mut out = Vec::new();
    for (c, rc) in chunks.iter().zip(&ratio) {
        let worst = (0..n)
            .map(|j| {
                let rms = (c.sums.rss(d, j, z) / c.sums.m.max(1) as f64).sqrt();
                (j, (rc[j] / median[j].max(1e-300)).sqrt(), rms)
            })
            .filter(|&(_, r, rms)| r > CONTACT_RATIO && rms > floor)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((joint, ratio, rms_nm)) = worst {
            out.push(ContactSuspect {
                window: c.window,
                joint,
                rms_nm,
                ratio,
            });
        }
    }
    out
}

/// Projects every fully fitted inertial block of π onto the physical set, and θ with it.
fn project_inertial(
    map: &ParamMap,
    theta: &mut DVector<f64>,
    pi: &mut DVector<f64>,
    constrained: &mut Vec<String>,
) {
    for b in map.bodies_with_inertial_entries() {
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
