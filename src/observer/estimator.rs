//! The whole sensorless force estimator of one robot, one control tick at a time.
//!
//! [`Estimator::step`] takes what a controller has, `(t, q, q̇, τ)`, and returns the external
//! torque and force. Inside (design.md, steps 2, 4, 5):
//! - the disturbance observer `τ̂_d = Q[τ] − M_n·(s·Q)[q̇]` (eq. 2, Fig. 1);
//! - the observer estimator `τ̂_d,model = Y_f·θ̂ + y_f0 − M_n·(s·Q)[q̇]` (eq. 15, Fig. 3) with the
//!   filtered regressor `Y_f = (s·Q)[Y_p·A] − Q[Y_β·A]` (momentum form: no `q̈`), adapting θ̂ over
//!   a [`ParamMap`] while no contact acts (eqs. 16–17, or RLS);
//! - `τ̂_ext = τ̂_d,model − τ̂_d` (minus the paper's `τ̂_e` of eq. 20: force acting on the robot) —
//!   or the generalized-momentum observer's residual;
//! - the force at a frame by damped least squares through `Jᵀ` (eq. 21).
//!
//! Everything is allocated in [`Estimator::new`]; `step` allocates nothing.

use super::adapt::{Adapter, ContactDetector, Method};
use super::dob::{DisturbanceObserver, MomentumObserver, TorqueObserver};
use super::filter::{FilterOrder, LowPass};
use super::force::{ForceEstimator, ForceKind};
use super::noise::{default_cutoff, NoiseEstimator};
use crate::dynamics::params::ParamMap;
use crate::dynamics::{mass_matrix, momentum_and_beta, MappedMomentumRegressors, Workspace};
use crate::model::Model;
use crate::spatial::{SpatialInertia, Transform};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use thiserror::Error;

/// Which observer produces `τ̂_ext`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ObserverKind {
    /// The paper's disturbance observer + observer estimator (default).
    #[default]
    Dob,
    /// The generalized-momentum observer (De Luca et al.).
    Momentum,
}

/// When adaptation may run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum LearnUntil {
    /// Adapt for `t < T`, frozen after.
    Time(f64),
    /// `"auto"`: adapt while the contact detector sees no contact.
    Keyword(String),
}

/// Every setting of the estimator: the `[estimator]` table of `estimator.toml` and what the
/// flags of `estimate` set. Defaults work on a 1 kHz log of any arm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// `dob` or `momentum`.
    pub observer: ObserverKind,
    /// Low-pass cutoff (Hz); absent: chosen from the data (velocity noise) during the first
    /// `warmup_samples` samples.
    pub cutoff_hz: Option<f64>,
    /// Filter order 1 or 2; absent: 2 with an automatic cutoff, 1 with a given one.
    pub filter_order: Option<u32>,
    /// Nominal diagonal inertia `M_n` (one per joint); absent: `diag M(q₀)` at the first sample.
    pub nominal_inertia: Option<Vec<f64>>,
    /// Parameter maps to adapt: any of `masses`, `inertial`, `friction`, `base`, or parameter names.
    pub adapt: Vec<String>,
    /// `rls` (default) or `gradient` (the paper's eq. 17).
    pub method: Method,
    /// Gain γ of the normalised gradient law (1/s).
    pub gamma: f64,
    /// RLS forgetting factor per millisecond (1 = none).
    pub forgetting: f64,
    /// Adaptation window: a time, or `"auto"`. Absent with `adapt`: `auto`.
    pub learn_until: Option<LearnUntil>,
    /// Initial values of adapted parameters, by name (e.g. `"link1.mass" = 1.0`).
    pub initial: BTreeMap<String, f64>,
    /// Frame of the force estimate (a URDF link); absent: the default frame.
    pub frame: Option<String>,
    /// Estimate the 6-D wrench instead of the point force.
    pub wrench: bool,
    /// A known load at the frame: `[mass]` or `[mass, cx, cy, cz]` (COM in frame axes).
    pub payload: Option<Vec<f64>>,
    /// Below this smallest singular value of the Jacobian (m), the force solve is damped.
    pub sigma_damping: f64,
    /// Contact detector: residual ratio over its settled level that declares contact.
    pub contact_ratio: f64,
    /// Contact detector: absolute floor of the threshold (N m).
    pub contact_floor: f64,
    /// Contact detector: learning time before it is armed (s); absent: 1 s with RLS, 5 s with
    /// the gradient law (which learns more slowly).
    pub contact_arm_s: Option<f64>,
    /// Samples over which the automatic cutoff is chosen.
    pub warmup_samples: usize,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            observer: ObserverKind::Dob,
            cutoff_hz: None,
            filter_order: None,
            nominal_inertia: None,
            adapt: Vec::new(),
            method: Method::Rls,
            gamma: 30.0,
            forgetting: 1.0,
            learn_until: None,
            initial: BTreeMap::new(),
            frame: None,
            wrench: false,
            payload: None,
            sigma_damping: 0.02,
            contact_ratio: 4.0,
            contact_floor: 0.05,
            contact_arm_s: None,
            warmup_samples: 200,
        }
    }
}

/// Why the estimator refused a setting or a sample.
#[derive(Debug, Error)]
pub enum EstimateError {
    /// A setting is wrong.
    #[error("estimator setting `{key}`: {reason}")]
    Config {
        /// The setting.
        key: String,
        /// Why.
        reason: String,
    },
    /// A sample holds a NaN or infinity.
    #[error("sample {sample} (t = {t}): {what} is not finite")]
    NonFinite {
        /// Sample index (0-based).
        sample: u64,
        /// Its time.
        t: f64,
        /// Which signal.
        what: &'static str,
    },
    /// The sample is finite but so large that the estimate overflowed.
    #[error("sample {sample} (t = {t}): the estimate is not finite (inputs too large for the model: check units)")]
    Overflow {
        /// Sample index (0-based).
        sample: u64,
        /// Its time.
        t: f64,
    },
    /// Time did not increase.
    #[error("sample {sample}: t = {t} does not increase (previous {prev})")]
    Time {
        /// Sample index (0-based).
        sample: u64,
        /// Its time.
        t: f64,
        /// Previous time.
        prev: f64,
    },
}

/// What one tick produces.
#[derive(Clone, Debug)]
pub struct Estimates {
    /// Time of the sample.
    pub t: f64,
    /// External torque acting on the robot, per joint (N m).
    pub tau_ext: DVector<f64>,
    /// Disturbance-observer output `τ̂_d`.
    pub tau_d_hat: DVector<f64>,
    /// Observer-estimator output `τ̂_d,model`.
    pub tau_d_model: DVector<f64>,
    /// Force `[fx, fy, fz]` and moment `[mx, my, mz]` (zero for a point force) at the frame,
    /// world axes, acting on the robot.
    pub wrench: [f64; 6],
    /// Smallest singular value of the frame Jacobian used for the force.
    pub sigma_min: f64,
    /// Adapted parameters θ̂ (names in [`Estimator::param_names`]).
    pub theta: DVector<f64>,
    /// Whether the contact detector sees a contact.
    pub contact: bool,
    /// Whether the parameters adapted on this tick.
    pub learning: bool,
    /// Cutoff of the observers' low-pass (Hz).
    pub cutoff_hz: f64,
}

const SNAPSHOT_EVERY_S: f64 = 0.01;
const SNAPSHOTS: usize = 16;

/// The estimator of one robot. See the [module docs](self).
#[derive(Debug)]
pub struct Estimator {
    model: Model,
    ws: Workspace,
    cfg: EstimatorConfig,
    n: usize,
    np: usize,
    adapter: Adapter,
    mapped: MappedMomentumRegressors,
    phi_p: DMatrix<f64>,
    phi_b: DMatrix<f64>,
    cur_p: Vec<f64>,
    cur_b: Vec<f64>,
    prev_p: Vec<f64>,
    prev_b: Vec<f64>,
    sq_p: Vec<f64>,
    q_tau: LowPass,
    q_p: LowPass,
    q_b: LowPass,
    dob: DisturbanceObserver,
    momentum: MomentumObserver,
    force: ForceEstimator,
    yf: DMatrix<f64>,
    yf0: Vec<f64>,
    resid: Vec<f64>,
    phat: Vec<f64>,
    bhat: Vec<f64>,
    detector: ContactDetector,
    snap_theta: Vec<DVector<f64>>,
    snap_p: Vec<DMatrix<f64>>,
    snap_head: usize,
    snap_count: usize,
    since_snap: f64,
    noise: NoiseEstimator,
    auto_cutoff: bool,
    order: FilterOrder,
    cutoff_hz: f64,
    prev_t: f64,
    prev_tau: Vec<f64>,
    prev_q: Vec<f64>,
    qd_buf: Vec<f64>,
    mn_scratch: Vec<f64>,
    samples: u64,
    t0: f64,
    out: Estimates,
    learn_auto: bool,
    learn_until_t: f64,
}

fn cfg_err(key: &str, reason: impl Into<String>) -> EstimateError {
    EstimateError::Config {
        key: key.to_string(),
        reason: reason.into(),
    }
}

/// Builds the parameter map a list of names describes (`masses`, `inertial`, `friction`, `base`,
/// or individual parameter names).
pub fn build_param_map(model: &Model, names: &[String]) -> Result<ParamMap, EstimateError> {
    let mut maps = Vec::new();
    let mut singles: Vec<&str> = Vec::new();
    for n in names {
        match n.as_str() {
            "masses" => maps.push(ParamMap::masses(model)),
            "inertial" => maps.push(ParamMap::inertial(model)),
            "friction" => {
                if !model.friction {
                    return Err(cfg_err(
                        "adapt",
                        "friction cannot be adapted with --no-friction",
                    ));
                }
                maps.push(ParamMap::friction(model))
            }
            "base" => maps.push(ParamMap::base(model, 0x5eed)),
            "" => {}
            other => singles.push(other),
        }
    }
    if !singles.is_empty() {
        maps.push(ParamMap::subset(model, &singles).map_err(|e| cfg_err("adapt", e.to_string()))?);
    }
    // reject overlaps (e.g. masses and inertial) with a message rather than a panic
    let mut used = vec![false; model.nparams()];
    for m in &maps {
        for col in &m.columns {
            for &(i, _) in col {
                if used[i] {
                    return Err(cfg_err(
                        "adapt",
                        format!(
                            "parameter {} is adapted by two maps",
                            model.param_names()[i]
                        ),
                    ));
                }
                used[i] = true;
            }
        }
    }
    Ok(ParamMap::combine(model, &maps))
}

/// The model with a known payload added at a frame: `[m]` or `[m, cx, cy, cz]` (frame axes).
pub fn with_payload(model: &Model, frame: usize, payload: &[f64]) -> Result<Model, EstimateError> {
    if !(payload.len() == 1 || payload.len() == 4)
        || payload.iter().any(|v| !v.is_finite())
        || payload[0] < 0.0
    {
        return Err(cfg_err(
            "payload",
            "expected MASS or MASS,CX,CY,CZ (finite, mass >= 0)",
        ));
    }
    let com = if payload.len() == 4 {
        Vector3::new(payload[1], payload[2], payload[3])
    } else {
        Vector3::zeros()
    };
    let f = &model.frames[frame];
    let Some(b) = f.body else {
        return Err(cfg_err(
            "payload",
            format!("frame '{}' is fixed to the base", f.name),
        ));
    };
    let load =
        SpatialInertia::from_com(payload[0], &com, &Matrix3::zeros()).transformed(&f.placement);
    let mut pi = model.params();
    let cur = SpatialInertia::from_params(&pi.as_slice()[10 * b..10 * b + 10]).add(&load);
    pi.as_mut_slice()[10 * b..10 * b + 10].copy_from_slice(&cur.to_params());
    Ok(model.with_params(&pi))
}

impl Estimator {
    /// Builds the estimator of `model` (the nominal model: the URDF the user trusts).
    ///
    /// # Errors
    /// [`EstimateError::Config`] naming the setting at fault.
    pub fn new(model: &Model, cfg: &EstimatorConfig) -> Result<Estimator, EstimateError> {
        let n = model.dof();
        let frame = match &cfg.frame {
            Some(f) => model
                .frame_id(f)
                .map_err(|e| cfg_err("frame", e.to_string()))?,
            None => model.default_frame(),
        };
        let model = match &cfg.payload {
            Some(p) => with_payload(model, frame, p)?,
            None => model.clone(),
        };
        let map = build_param_map(&model, &cfg.adapt)?;
        let mut theta0 = map.nominal.clone();
        for (name, v) in &cfg.initial {
            let j = map.names.iter().position(|m| m == name).ok_or_else(|| {
                cfg_err(
                    "initial",
                    format!(
                        "'{name}' is not an adapted parameter (adapted: {})",
                        map.names.join(", ")
                    ),
                )
            })?;
            if !v.is_finite() {
                return Err(cfg_err("initial", format!("'{name}' = {v} is not finite")));
            }
            theta0[j] = *v;
        }
        let np = map.len();
        if !(cfg.gamma.is_finite() && cfg.gamma >= 0.0) {
            return Err(cfg_err("gamma", "must be a non-negative number"));
        }
        if !(cfg.forgetting > 0.0 && cfg.forgetting <= 1.0) {
            return Err(cfg_err("forgetting", "must be in (0, 1]"));
        }
        let order = match cfg.filter_order {
            None => {
                if cfg.cutoff_hz.is_some() {
                    FilterOrder::First
                } else {
                    FilterOrder::Second
                }
            }
            Some(k) => FilterOrder::from_number(k)
                .ok_or_else(|| cfg_err("filter_order", "must be 1 or 2"))?,
        };
        let auto_cutoff = cfg.cutoff_hz.is_none();
        let cutoff_hz = cfg.cutoff_hz.unwrap_or(super::noise::MAX_CUTOFF_HZ);
        if !(cutoff_hz.is_finite() && cutoff_hz > 0.0) {
            return Err(cfg_err("cutoff_hz", "must be a positive frequency"));
        }
        if let Some(mn) = &cfg.nominal_inertia {
            if mn.len() != n || mn.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(cfg_err(
                    "nominal_inertia",
                    format!("expected {n} positive numbers"),
                ));
            }
        }
        let (learn_auto, learn_until_t) = match &cfg.learn_until {
            None => (np > 0, f64::INFINITY),
            Some(LearnUntil::Time(t)) => (false, *t),
            Some(LearnUntil::Keyword(k)) if k == "auto" => (true, f64::INFINITY),
            Some(LearnUntil::Keyword(k)) => {
                return Err(cfg_err(
                    "learn_until",
                    format!("'{k}': expected a time in s or 'auto'"),
                ))
            }
        };
        let bad = |e: super::filter::InvalidCutoff| cfg_err("cutoff_hz", e.to_string());
        let chan = n * np + n;
        let kind = if cfg.wrench {
            ForceKind::Wrench
        } else {
            ForceKind::Point
        };
        let mut force = ForceEstimator::new(&model, frame, kind);
        force.sigma_damping = cfg.sigma_damping;
        let ws = Workspace::new(&model);
        let adapter = Adapter::new(
            map,
            theta0.clone(),
            n,
            cfg.method,
            cfg.gamma,
            cfg.forgetting,
        );
        Ok(Estimator {
            n,
            np,
            mapped: MappedMomentumRegressors::new(&model, &adapter.map),
            phi_p: DMatrix::zeros(n, np),
            phi_b: DMatrix::zeros(n, np),
            cur_p: vec![0.0; chan],
            cur_b: vec![0.0; chan],
            prev_p: vec![0.0; chan],
            prev_b: vec![0.0; chan],
            sq_p: vec![0.0; chan],
            q_tau: LowPass::new(n, cutoff_hz, order).map_err(bad)?,
            q_p: LowPass::new(chan, cutoff_hz, order).map_err(bad)?,
            q_b: LowPass::new(chan, cutoff_hz, order).map_err(bad)?,
            dob: DisturbanceObserver::new(&vec![1.0; n], cutoff_hz, order).map_err(bad)?,
            momentum: MomentumObserver::new(n, cutoff_hz),
            force,
            yf: DMatrix::zeros(n, np),
            yf0: vec![0.0; n],
            resid: vec![0.0; n],
            phat: vec![0.0; n],
            bhat: vec![0.0; n],
            detector: ContactDetector::new(
                cfg.contact_ratio,
                cfg.contact_floor,
                cfg.contact_arm_s.unwrap_or(match cfg.method {
                    Method::Rls => 1.0,
                    Method::Gradient => 5.0,
                }),
            ),
            snap_theta: vec![theta0.clone(); SNAPSHOTS],
            snap_p: vec![adapter.covariance().clone(); SNAPSHOTS],
            snap_head: 0,
            snap_count: 0,
            since_snap: 0.0,
            noise: NoiseEstimator::new(n),
            auto_cutoff,
            order,
            cutoff_hz,
            prev_t: 0.0,
            prev_tau: vec![0.0; n],
            prev_q: vec![0.0; n],
            qd_buf: vec![0.0; n],
            mn_scratch: vec![0.0; n],
            samples: 0,
            t0: 0.0,
            out: Estimates {
                t: 0.0,
                tau_ext: DVector::zeros(n),
                tau_d_hat: DVector::zeros(n),
                tau_d_model: DVector::zeros(n),
                wrench: [0.0; 6],
                sigma_min: 0.0,
                theta: theta0,
                contact: false,
                learning: false,
                cutoff_hz,
            },
            adapter,
            learn_auto,
            learn_until_t,
            ws,
            model,
            cfg: cfg.clone(),
        })
    }

    /// Names of the adapted parameters θ.
    pub fn param_names(&self) -> &[String] {
        &self.adapter.map.names
    }

    /// The nominal model the estimator uses (payload included).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The frame of the force estimate.
    pub fn frame(&self) -> usize {
        self.force.frame()
    }

    /// The settings, with what was chosen from the data filled in (cutoff, order, `M_n`): the
    /// configuration that reproduces this run exactly.
    pub fn resolved_config(&self) -> EstimatorConfig {
        let mut c = self.cfg.clone();
        c.cutoff_hz = Some(self.cutoff_hz);
        c.filter_order = Some(self.order.number());
        c.nominal_inertia = Some(self.dob.nominal_inertia().to_vec());
        c
    }

    /// Cutoff in use (Hz) and the velocity noise measured so far (largest over joints).
    pub fn bandwidth(&self) -> (f64, FilterOrder, f64) {
        (self.cutoff_hz, self.order, self.noise.sigma_max())
    }

    /// Whether the automatic cutoff is still being chosen.
    pub fn choosing_cutoff(&self) -> bool {
        self.auto_cutoff && (self.samples as usize) < self.cfg.warmup_samples
    }

    fn set_cutoff(&mut self, hz: f64) {
        if (hz - self.cutoff_hz).abs() < 1e-12 {
            return;
        }
        self.cutoff_hz = hz;
        // cutoff validity was checked in `new` and the rule returns a positive frequency
        let _ = self.q_tau.set_cutoff_hz(hz);
        let _ = self.q_p.set_cutoff_hz(hz);
        let _ = self.q_b.set_cutoff_hz(hz);
        let _ = self.dob.set_cutoff_hz(hz);
        self.momentum.set_cutoff_hz(hz);
    }

    /// Computes `Y_p·A`, `Y_β·A` (or `p`, `β` when nothing adapts) at (q, q̇) into `cur_p`, `cur_b`.
    fn model_side(&mut self, q: &[f64], qd: &[f64]) {
        let n = self.n;
        let np = self.np;
        if np == 0 {
            let (p, b) = (&mut self.cur_p[..n], &mut self.cur_b[..n]);
            momentum_and_beta(&self.model, &mut self.ws, q, qd, p, b);
            return;
        }
        // Y_p·A, Y_p·b, Y_β·A, Y_β·b straight from the recursion (one wrench per θ per body)
        let (p0, b0) = (&mut self.cur_p[n * np..], &mut self.cur_b[n * np..]);
        self.mapped.compute(
            &self.model,
            &mut self.ws,
            q,
            qd,
            &mut self.phi_p,
            p0,
            &mut self.phi_b,
            b0,
        );
        self.cur_p[..n * np].copy_from_slice(self.phi_p.as_slice());
        self.cur_b[..n * np].copy_from_slice(self.phi_b.as_slice());
    }

    /// One tick: the sample `(t, q, q̇, τ)`, `τ` being the torque commanded from `t` on (held
    /// until the next sample). `qd = None` differentiates `q` (backward difference).
    ///
    /// # Errors
    /// Non-finite inputs or a time that does not increase, naming the sample.
    pub fn step(
        &mut self,
        t: f64,
        q: &[f64],
        qd: Option<&[f64]>,
        tau: &[f64],
    ) -> Result<&Estimates, EstimateError> {
        let n = self.n;
        let k = self.samples;
        if !t.is_finite() {
            return Err(EstimateError::NonFinite {
                sample: k,
                t,
                what: "t",
            });
        }
        if q.iter().any(|v| !v.is_finite()) {
            return Err(EstimateError::NonFinite {
                sample: k,
                t,
                what: "q",
            });
        }
        if tau.iter().any(|v| !v.is_finite()) {
            return Err(EstimateError::NonFinite {
                sample: k,
                t,
                what: "tau",
            });
        }
        if let Some(v) = qd {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(EstimateError::NonFinite {
                    sample: k,
                    t,
                    what: "dq",
                });
            }
        }
        if k > 0 && t <= self.prev_t {
            return Err(EstimateError::Time {
                sample: k,
                t,
                prev: self.prev_t,
            });
        }
        let h = t - self.prev_t;
        match qd {
            Some(v) => self.qd_buf.copy_from_slice(v),
            None => {
                for j in 0..n {
                    self.qd_buf[j] = if k == 0 {
                        0.0
                    } else {
                        (q[j] - self.prev_q[j]) / h
                    };
                }
            }
        }
        let qd_now = std::mem::take(&mut self.qd_buf);
        self.model_side(q, &qd_now);
        if self.choosing_cutoff() {
            // the noise is only needed to choose the bandwidth (a running median: not free)
            self.noise.push(&qd_now);
        }
        if k == 0 {
            self.t0 = t;
            let mn = match &self.cfg.nominal_inertia {
                Some(m) => m.clone(),
                None => {
                    let mut m = DMatrix::zeros(n, n);
                    mass_matrix(&self.model, &mut self.ws, q, &mut m);
                    (0..n).map(|i| m[(i, i)]).collect()
                }
            };
            // M_n is fixed from here on (allocation here happens once, at the first sample)
            self.dob = DisturbanceObserver::new(&mn, self.cutoff_hz, self.order)
                .map_err(|e| cfg_err("cutoff_hz", e.to_string()))?;
            self.q_p.reset_to(&self.cur_p);
            self.q_b.reset_to(&self.cur_b);
            self.q_p.derivative_output_into(&self.cur_p, &mut self.sq_p);
            for j in 0..n {
                let (mut p, mut b) = (self.cur_p[n * self.np + j], self.cur_b[n * self.np + j]);
                for c in 0..self.np {
                    p += self.cur_p[c * n + j] * self.adapter.theta[c];
                    b += self.cur_b[c * n + j] * self.adapter.theta[c];
                }
                self.phat[j] = p;
                self.bhat[j] = b;
                self.mn_scratch[j] = -b;
            }
            // Start as the momentum observer does (r = 0): the filtered torque starts at the
            // model's −β̂, as if the motion had been balanced before the first sample, so that
            // the start-up transient is not an external torque (nor learnt into θ).
            self.q_tau.reset_to(&self.mn_scratch);
            self.dob.reset_filtered(&self.mn_scratch, &qd_now);
            self.momentum.reset(tau, &self.phat, &self.bhat);
        } else {
            if self.choosing_cutoff() {
                let (hz, _) = default_cutoff(self.noise.sigma_max(), h);
                self.set_cutoff(hz);
            }
            self.dob.update(h, &self.prev_tau, &qd_now);
            self.q_tau.step_zoh(h, &self.prev_tau);
            self.q_p.step_foh(h, &self.prev_p, &self.cur_p);
            self.q_b.step_foh(h, &self.prev_b, &self.cur_b);
            self.q_p.derivative_output_into(&self.cur_p, &mut self.sq_p);
        }
        // Y_f = (sQ)[Y_p A] − Q[Y_β A], y_f0 likewise
        let np = self.np;
        let qb = self.q_b.output();
        {
            let yf = self.yf.as_mut_slice();
            for i in 0..n * np {
                yf[i] = self.sq_p[i] - qb[i];
            }
        }
        for j in 0..n {
            self.yf0[j] = self.sq_p[n * np + j] - qb[n * np + j];
        }
        // τ̃ = Q[τ] − Y_f θ − y_f0 (the M_n terms cancel exactly: both sides filter them alike)
        let qt = self.q_tau.output();
        for j in 0..n {
            let mut m = self.yf0[j];
            for c in 0..np {
                m += self.yf[(j, c)] * self.adapter.theta[c];
            }
            self.resid[j] = qt[j] - m;
        }
        // contact detector on the residual of the delayed snapshot
        let snap = &self.snap_theta[self.snap_oldest()];
        let mut rn = 0.0;
        for j in 0..n {
            let mut m = self.yf0[j];
            for c in 0..np {
                m += self.yf[(j, c)] * snap[c];
            }
            let e = qt[j] - m;
            rn += e * e;
        }
        let was_contact = self.detector.in_contact();
        let contact = if k == 0 {
            false
        } else {
            self.detector.update(h, rn.sqrt())
        };
        if contact && !was_contact && self.learn_auto && np > 0 {
            // undo what a fast law learnt of the contact before it was seen
            let o = self.snap_oldest();
            self.adapter.restore(&self.snap_theta[o], &self.snap_p[o]);
        }
        // the filters start from an assumed steady state: wait ~8 time constants before learning
        let settled = t - self.t0 > 8.0 / (2.0 * std::f64::consts::PI * self.cutoff_hz);
        let learning =
            np > 0 && k > 0 && settled && t < self.learn_until_t && !(self.learn_auto && contact);
        if learning {
            self.adapter.step(h, &self.yf, &mut self.resid);
            self.since_snap += h;
            if self.since_snap >= SNAPSHOT_EVERY_S {
                self.since_snap = 0.0;
                let head = self.snap_head;
                self.snap_theta[head].copy_from(&self.adapter.theta);
                self.snap_p[head].copy_from(self.adapter.covariance());
                self.snap_head = (head + 1) % SNAPSHOTS;
                self.snap_count = (self.snap_count + 1).min(SNAPSHOTS);
            }
        }
        // outputs: τ̂_d (DOB), τ̂_d,model = Y_f θ + y_f0 − M_n (sQ)[q̇], τ̂_ext
        self.dob.filtered_inertia_torque(&mut self.mn_scratch);
        for j in 0..n {
            let mut m = self.yf0[j];
            for c in 0..np {
                m += self.yf[(j, c)] * self.adapter.theta[c];
            }
            self.out.tau_d_hat[j] = self.dob.output()[j];
            self.out.tau_d_model[j] = m - self.mn_scratch[j];
        }
        match self.cfg.observer {
            ObserverKind::Dob => {
                for j in 0..n {
                    self.out.tau_ext[j] = self.out.tau_d_model[j] - self.out.tau_d_hat[j];
                }
            }
            ObserverKind::Momentum => {
                for j in 0..n {
                    let (mut p, mut b) = (self.cur_p[n * np + j], self.cur_b[n * np + j]);
                    for c in 0..np {
                        p += self.phi_p[(j, c)] * self.adapter.theta[c];
                        b += self.phi_b[(j, c)] * self.adapter.theta[c];
                    }
                    self.phat[j] = p;
                    self.bhat[j] = b;
                }
                if k > 0 {
                    self.momentum
                        .update(h, &self.prev_tau, &self.phat, &self.bhat);
                }
                self.out.tau_ext.copy_from_slice(self.momentum.tau_ext());
            }
        }
        let w = self
            .force
            .estimate(&self.model, &mut self.ws, q, self.out.tau_ext.as_slice());
        self.out.wrench = *w;
        self.out.sigma_min = self.force.sigma_min();
        // never a wrong number quietly: finite inputs can still overflow (1e200 rad/s)
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(self.out.tau_ext.as_slice())
            && finite(&self.out.wrench)
            && finite(self.adapter.theta.as_slice()))
        {
            return Err(EstimateError::Overflow { sample: k, t });
        }
        self.out.theta.copy_from(&self.adapter.theta);
        self.out.contact = contact;
        self.out.learning = learning;
        self.out.cutoff_hz = self.cutoff_hz;
        self.out.t = t;
        // keep this sample for the next step
        self.prev_t = t;
        self.prev_tau.copy_from_slice(tau);
        self.prev_q.copy_from_slice(q);
        self.prev_p.copy_from_slice(&self.cur_p);
        self.prev_b.copy_from_slice(&self.cur_b);
        self.qd_buf = qd_now;
        self.samples += 1;
        Ok(&self.out)
    }

    fn snap_oldest(&self) -> usize {
        if self.snap_count < SNAPSHOTS {
            0
        } else {
            self.snap_head
        }
    }

    /// The smallest singular value of the translational frame Jacobian at the last sample.
    pub fn sigma_min_translational(&self) -> f64 {
        self.force.sigma_min_translational()
    }

    /// Pose of the force frame at the last sample.
    pub fn frame_pose(&mut self, q: &[f64]) -> Transform {
        crate::dynamics::frame_pose(&self.model, &mut self.ws, q, self.force.frame())
    }
}
