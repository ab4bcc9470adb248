//! The whole sensorless force estimator of one robot, one control tick at a time.
//!
//! [`Estimator::step`] takes what a controller has, `(t, q, q̇, τ)`, and returns the external
//! torque and force. Inside (design.md, steps 2, 4, 5):
//! - the disturbance observer `τ̂_d = Q[τ] − M_n·(s·Q)[q̇]` (eq. 2, Fig. 1);
//! - the observer estimator `τ̂_d,model = Y_f·θ̂ + y_f0 − M_n·(s·Q)[q̇]` (eq. 15, Fig. 3) with the
//!   filtered regressor `Y_f = (s·Q)[Y_p·A] − Q[Y_β·A]` (momentum form: no `q̈`), adapting θ̂ over
//!   a [`crate::dynamics::params::ParamMap`] while no contact acts (eqs. 16–17, or RLS);
//! - `τ̂_ext = τ̂_d,model − τ̂_d` (minus the paper's `τ̂_e` of eq. 20: force acting on the robot) —
//!   or the generalized-momentum observer's residual;
//! - the force at a frame by damped least squares through `Jᵀ` (eq. 21).
//!
//! Everything is allocated in [`Estimator::new`]; `step` allocates nothing.

use super::adapt::{AdaptationGuard, Adapter, ContactDetector, Method};
use super::bandwidth::{BandwidthChooser, WarmupLog};
use super::dob::{DisturbanceObserver, MomentumObserver, TorqueObserver};
use super::filter::FilterOrder;
use super::force::{ForceEstimator, ForceKind};
use super::gate::ContactGate;
use super::observer_estimator::ObserverEstimator;
use crate::dynamics::params::{build_param_map, SelectionError};
use crate::dynamics::Workspace;
use crate::model::Model;
use crate::spatial::Transform;
use nalgebra::{DMatrix, DVector};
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
    /// Parameter maps to adapt: any of `masses`, `inertial`, `friction`, `base`, `armature`, or
    /// parameter names.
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

impl EstimatorConfig {
    /// Checks every setting that needs no model (ranges, finiteness), so a file's bad value is
    /// refused where it is read, naming its key, rather than surfacing later as a non-finite
    /// estimate. [`Estimator::new`] checks these and the model-dependent ones (frame, maps).
    ///
    /// # Errors
    /// [`EstimateError::Config`] naming the first setting at fault.
    pub fn validate(&self) -> Result<(), EstimateError> {
        let finite = |key: &str, v: f64, ok: bool, expected: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(cfg_err(key, format!("{v}: expected {expected}")))
            }
        };
        if let Some(c) = self.cutoff_hz {
            finite("cutoff_hz", c, c > 0.0, "a positive frequency (Hz)")?;
        }
        if let Some(k) = self.filter_order {
            if FilterOrder::from_number(k).is_none() {
                return Err(cfg_err("filter_order", format!("{k}: expected 1 or 2")));
            }
        }
        finite(
            "gamma",
            self.gamma,
            self.gamma >= 0.0,
            "a non-negative gain (1/s)",
        )?;
        finite(
            "forgetting",
            self.forgetting,
            self.forgetting > 0.0 && self.forgetting <= 1.0,
            "a factor in (0, 1]",
        )?;
        finite(
            "sigma_damping",
            self.sigma_damping,
            self.sigma_damping >= 0.0,
            "a non-negative singular value (m)",
        )?;
        finite(
            "contact_ratio",
            self.contact_ratio,
            self.contact_ratio > 0.0,
            "a positive ratio",
        )?;
        finite(
            "contact_floor",
            self.contact_floor,
            self.contact_floor >= 0.0,
            "a non-negative torque (N m)",
        )?;
        if let Some(t) = self.contact_arm_s {
            finite("contact_arm_s", t, t >= 0.0, "a non-negative time (s)")?;
        }
        match &self.learn_until {
            Some(LearnUntil::Time(t)) => finite("learn_until", *t, true, "a time in s or 'auto'")?,
            Some(LearnUntil::Keyword(k)) if k != "auto" => {
                return Err(cfg_err(
                    "learn_until",
                    format!("'{k}': expected a time in s or 'auto'"),
                ))
            }
            _ => {}
        }
        if let Some(p) = &self.payload {
            if !(p.len() == 1 || p.len() == 4) || p.iter().any(|v| !v.is_finite()) || p[0] < 0.0 {
                return Err(cfg_err(
                    "payload",
                    "expected [mass] or [mass, cx, cy, cz], finite, with mass >= 0",
                ));
            }
        }
        if let Some((name, v)) = self.initial.iter().find(|(_, v)| !v.is_finite()) {
            return Err(cfg_err("initial", format!("'{name}' = {v} is not finite")));
        }
        Ok(())
    }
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

/// The estimator of one robot. See the [module docs](self).
#[derive(Debug)]
pub struct Estimator {
    model: Model,
    ws: Workspace,
    cfg: EstimatorConfig,
    n: usize,
    adapter: Adapter,
    theta0: DVector<f64>,
    observer: ObserverEstimator,
    dob: DisturbanceObserver,
    momentum: MomentumObserver,
    force: ForceEstimator,
    gate: ContactGate,
    guard: AdaptationGuard,
    bandwidth: BandwidthChooser,
    warmup: WarmupLog,
    /// `M(q₀)` when `M_n` is taken from the first sample.
    mass: DMatrix<f64>,
    resid: Vec<f64>,
    pred: Vec<f64>,
    phat: Vec<f64>,
    bhat: Vec<f64>,
    mn_scratch: Vec<f64>,
    prev_t: f64,
    prev_tau: Vec<f64>,
    prev_q: Vec<f64>,
    qd_buf: Vec<f64>,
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

impl From<SelectionError> for EstimateError {
    fn from(e: SelectionError) -> Self {
        cfg_err(e.key, e.reason)
    }
}

/// The external torque on the robot (eq. 20, sign flipped: the paper's `τ̂_e` is the torque the
/// robot exerts): `τ̂_ext = τ̂_d,model − τ̂_d`, the observer estimator's prediction of the
/// disturbance minus the disturbance observer's measurement of it.
pub fn external_torque(tau_d_model: &[f64], tau_d_hat: &[f64], tau_ext: &mut [f64]) {
    for ((e, m), d) in tau_ext.iter_mut().zip(tau_d_model).zip(tau_d_hat) {
        *e = m - d;
    }
}

impl Estimator {
    /// Builds the estimator of `model` (the nominal model: the URDF the user trusts).
    ///
    /// # Errors
    /// [`EstimateError::Config`] naming the setting at fault.
    pub fn new(model: &Model, cfg: &EstimatorConfig) -> Result<Estimator, EstimateError> {
        cfg.validate()?;
        let n = model.dof();
        let frame = match &cfg.frame {
            Some(f) => model
                .frame_id(f)
                .map_err(|e| cfg_err("frame", e.to_string()))?,
            None => model.default_frame(),
        };
        if model.frames()[frame].body.is_none() {
            // welded to the root: its Jacobian is zero, and the force would read 0 whatever acts
            let deepest = &model.frames()[model.default_frame()].name;
            return Err(cfg_err(
                "frame",
                format!(
                    "'{}' is moved by no joint (it is fixed to the root link), so no force on it reaches the joint torques: choose a link a joint moves (default: '{deepest}', the deepest)",
                    model.frames()[frame].name
                ),
            ));
        }
        let mut model = match &cfg.payload {
            Some(p) => model.with_payload(frame, p)?,
            None => model.clone(),
        };
        if cfg.adapt.iter().any(|a| a == "armature") {
            // armature adaptable on any URDF: a zero rotor inertia where none is given
            model = model.with_armature_slots();
        }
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
            theta0[j] = *v;
        }
        // one default order, whether the cutoff is given or chosen (issue 14, fault 4)
        let order = match cfg.filter_order {
            None => FilterOrder::Second,
            Some(k) => FilterOrder::from_number(k)
                .ok_or_else(|| cfg_err("filter_order", "must be 1 or 2"))?,
        };
        let bandwidth = BandwidthChooser::new(n, cfg.cutoff_hz, order, cfg.warmup_samples);
        let cutoff_hz = bandwidth.cutoff_hz();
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
            None => (!map.is_empty(), f64::INFINITY),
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
        let kind = if cfg.wrench {
            ForceKind::Wrench
        } else {
            ForceKind::Point
        };
        let mut force = ForceEstimator::new(&model, frame, kind);
        force.sigma_damping = cfg.sigma_damping;
        let observer = ObserverEstimator::new(&model, &map, cutoff_hz, order).map_err(bad)?;
        let adapter = Adapter::new(
            map,
            theta0.clone(),
            n,
            cfg.method,
            cfg.gamma,
            cfg.forgetting,
        );
        let detector = ContactDetector::new(
            cfg.contact_ratio,
            cfg.contact_floor,
            cfg.contact_arm_s.unwrap_or(match cfg.method {
                Method::Rls => 1.0,
                Method::Gradient => 5.0,
            }),
        );
        let warmup = if bandwidth.is_auto() {
            WarmupLog::new(n, cfg.warmup_samples)
        } else {
            WarmupLog::default()
        };
        Ok(Estimator {
            n,
            observer,
            dob: DisturbanceObserver::new(&vec![1.0; n], cutoff_hz, order).map_err(bad)?,
            momentum: MomentumObserver::new(n, cutoff_hz),
            force,
            gate: ContactGate::new(detector, &theta0, adapter.covariance()),
            guard: AdaptationGuard::default(),
            bandwidth,
            warmup,
            mass: DMatrix::zeros(n, if cfg.nominal_inertia.is_some() { 0 } else { n }),
            resid: vec![0.0; n],
            pred: vec![0.0; n],
            phat: vec![0.0; n],
            bhat: vec![0.0; n],
            mn_scratch: vec![0.0; n],
            prev_t: 0.0,
            prev_tau: vec![0.0; n],
            prev_q: vec![0.0; n],
            qd_buf: vec![0.0; n],
            samples: 0,
            t0: 0.0,
            out: Estimates {
                t: 0.0,
                tau_ext: DVector::zeros(n),
                tau_d_hat: DVector::zeros(n),
                tau_d_model: DVector::zeros(n),
                wrench: [0.0; 6],
                sigma_min: 0.0,
                theta: theta0.clone(),
                contact: false,
                learning: false,
                cutoff_hz,
            },
            theta0,
            adapter,
            learn_auto,
            learn_until_t,
            ws: Workspace::new(&model),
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
        c.cutoff_hz = Some(self.bandwidth.cutoff_hz());
        c.filter_order = Some(self.bandwidth.order().number());
        c.nominal_inertia = Some(self.dob.nominal_inertia().to_vec());
        c
    }

    /// Cutoff in use (Hz), filter order and the velocity noise measured so far (largest over
    /// joints).
    pub fn bandwidth(&self) -> (f64, FilterOrder, f64) {
        let b = &self.bandwidth;
        (b.cutoff_hz(), b.order(), b.sigma_max())
    }

    /// The model's own error variance per joint (N² m², e.g. a fit's residual at rest): what
    /// the bandwidth chooser must not read as a fast force during the warm-up (issue 14,
    /// fault 3, on the real Panda). Call before the first sample.
    pub fn set_model_error(&mut self, variance: &[f64]) {
        self.bandwidth.set_model_error(variance);
    }

    /// A fit's free-motion error of τ̂_ext measured at each cutoff (Hz ascending, mean square
    /// summed over the joints, N² m²: [`super::uncertainty::ResidualModel::free_motion_error`]):
    /// the bandwidth chooser weighs it against the lag instead of the noise it predicts. Call
    /// before the first sample.
    pub fn set_free_motion_error(&mut self, cutoffs_hz: &[f64], mean_square: &[f64]) {
        self.bandwidth
            .set_free_motion_error(cutoffs_hz, mean_square);
    }

    /// Whether the automatic cutoff is still being chosen.
    pub fn choosing_cutoff(&self) -> bool {
        self.bandwidth.choosing()
    }

    /// The cutoff fan-out: every filter of every unit to `hz` (states kept).
    fn apply_cutoff(&mut self, hz: f64) {
        // cutoff validity was checked in `new` and the chooser returns a positive frequency
        let _ = self.observer.set_cutoff_hz(hz);
        let _ = self.dob.set_cutoff_hz(hz);
        self.momentum.set_cutoff_hz(hz);
    }

    /// Rejects a non-finite sample or a time that does not increase.
    fn check_sample(
        &self,
        t: f64,
        q: &[f64],
        qd: Option<&[f64]>,
        tau: &[f64],
    ) -> Result<(), EstimateError> {
        let sample = self.samples;
        let bad = |what| Err(EstimateError::NonFinite { sample, t, what });
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !t.is_finite() {
            return bad("t");
        }
        if !finite(q) {
            return bad("q");
        }
        if !finite(tau) {
            return bad("tau");
        }
        if qd.is_some_and(|v| !finite(v)) {
            return bad("dq");
        }
        if sample > 0 && t <= self.prev_t {
            return Err(EstimateError::Time {
                sample,
                t,
                prev: self.prev_t,
            });
        }
        Ok(())
    }

    /// One tick: the sample `(t, q, q̇, τ)`, `τ` being the torque commanded from `t` on (held
    /// until the next sample). `qd = None` differentiates `q` (backward difference).
    ///
    /// With a data-chosen cutoff, the sample that ends the warm-up also replays the warm-up at
    /// the chosen cutoff ([`super::bandwidth`]): from it on, every estimate is the one a run with
    /// that `cutoff_hz` gives.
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
        self.check_sample(t, q, qd, tau)?;
        self.load_velocity(t, q, qd);
        let k = self.samples;
        if self.bandwidth.choosing() {
            if k == 0 {
                // the inertia that turns velocity noise into torque noise (fault 3)
                let m = self.bandwidth.inertia_mut();
                crate::dynamics::mass_matrix(&self.model, &mut self.ws, q, m);
            }
            self.warmup.push(t, q, &self.qd_buf, tau);
            if let Some(hz) = self.bandwidth.update(t, &self.qd_buf, tau) {
                self.apply_cutoff(hz);
            }
        }
        self.tick(t, q, tau)?;
        if self.bandwidth.take_chosen() {
            // noise against lag: the warm-up at the probe cutoff shows the signal's spectrum
            self.apply_cutoff(super::bandwidth::PROBE_HZ);
            self.replay(true)?;
            let hz = self.bandwidth.choose();
            self.apply_cutoff(hz);
            self.replay(false)?;
        }
        Ok(&self.out)
    }

    /// The sample's velocity into `qd_buf`: measured, or q's backward difference.
    fn load_velocity(&mut self, t: f64, q: &[f64], qd: Option<&[f64]>) {
        let (k, h) = (self.samples, t - self.prev_t);
        match qd {
            Some(v) => self.qd_buf.copy_from_slice(v),
            None => {
                for j in 0..self.n {
                    self.qd_buf[j] = if k == 0 {
                        0.0
                    } else {
                        (q[j] - self.prev_q[j]) / h
                    };
                }
            }
        }
    }

    /// One tick of every estimator of `bank` on the same sample, the estimators built alike
    /// (the same model, map and settings) but for their forced cutoffs: the model side of the
    /// tick (`p` and `β`, or the mapped regressors, at `(q, q̇)`: the dynamics, which no cutoff
    /// changes) is evaluated once, by the first, and copied into the others; each one's filter
    /// banks, gate, adapter and force then run as in [`Estimator::step`], so that every
    /// estimator's estimates ([`Estimator::estimates`]) are bit for bit those of its own `step`
    /// (tested). `identify --json` calibrates `tau_ext_sd` at twelve cutoffs over one pass
    /// this way (issue 17). While any of them is still choosing its cutoff, each steps on its
    /// own. Allocates nothing.
    ///
    /// # Errors
    /// As [`Estimator::step`], from the first estimator that refuses the sample.
    ///
    /// # Panics
    /// If the estimators differ in joints or adapted parameters (a programming error).
    pub fn step_bank(
        bank: &mut [Estimator],
        t: f64,
        q: &[f64],
        qd: Option<&[f64]>,
        tau: &[f64],
    ) -> Result<(), EstimateError> {
        if bank.iter().any(|e| e.bandwidth.choosing()) {
            for e in bank.iter_mut() {
                e.step(t, q, qd, tau)?;
            }
            return Ok(());
        }
        let Some((first, rest)) = bank.split_first_mut() else {
            return Ok(());
        };
        for e in std::iter::once(&mut *first).chain(rest.iter_mut()) {
            e.check_sample(t, q, qd, tau)?;
            e.load_velocity(t, q, qd);
        }
        first
            .observer
            .load(&first.model, &mut first.ws, q, &first.qd_buf);
        for e in rest.iter_mut() {
            e.observer.load_from(&first.observer);
        }
        first.tick_loaded(t, q, tau, None)?;
        for e in rest.iter_mut() {
            // the frame Jacobian too is the first one's (the same model, frame and q)
            e.tick_loaded(t, q, tau, Some(&first.force))?;
        }
        Ok(())
    }

    /// What the last [`Estimator::step`] (or [`Estimator::step_bank`]) produced.
    pub fn estimates(&self) -> &Estimates {
        &self.out
    }

    /// The block diagram on one sample (q̇ in `qd_buf`): model side → DOB → residual → gate →
    /// adapter → τ̂_ext (eq. 20) → force (eq. 21).
    fn tick(&mut self, t: f64, q: &[f64], tau: &[f64]) -> Result<(), EstimateError> {
        // model side: Y_p·A, Y_β·A (or p, β) at (q, q̇)
        self.observer
            .load(&self.model, &mut self.ws, q, &self.qd_buf);
        self.tick_loaded(t, q, tau, None)
    }

    /// [`Self::tick`] after the model side is loaded (by it, or by [`Self::step_bank`]);
    /// `jacobian_of`: a force estimator whose frame Jacobian at `q` is already formed.
    fn tick_loaded(
        &mut self,
        t: f64,
        q: &[f64],
        tau: &[f64],
        jacobian_of: Option<&ForceEstimator>,
    ) -> Result<(), EstimateError> {
        let (k, h) = (self.samples, t - self.prev_t);
        let qd = std::mem::take(&mut self.qd_buf);
        // DOB (eq. 2, Fig. 1) and the observer estimator's filter banks (eq. 15, Fig. 3)
        if k == 0 {
            self.start(t, q, &qd, tau);
        } else {
            self.dob.update(h, &self.prev_tau, &qd);
            self.observer.update(h, &self.prev_tau);
        }
        // residual τ̃ = Q[τ] − Y_f θ − y_f0 (the M_n terms cancel: both sides filter them alike)
        let adapting = !self.adapter.is_empty();
        // contact gate on the residual of the delayed snapshot, or of θ₀ where that is lower:
        // a push is seen at least as well as without adaptation, whatever θ̂ did (fault 2)
        // without adapted parameters the snapshot is θ₀ (both empty): the same residual;
        // with them, τ̃ and both norms in one pass over Y_f
        let (r_nominal, r_gate) = if adapting {
            self.observer.residual_and_norms(
                &self.adapter.theta,
                &self.theta0,
                self.gate.reference_theta(),
                &mut self.resid,
            )
        } else {
            self.observer.residual(&self.adapter.theta, &mut self.resid);
            let r = self.observer.residual_norm(&self.theta0);
            (r, r)
        };
        let gate = self.gate.update(h, k == 0, r_gate.min(r_nominal));
        if gate.onset && self.learn_auto && adapting {
            // undo what a fast law learnt of the contact before it was seen
            self.gate.restore(&mut self.adapter);
        }
        // adapter (eqs. 16–17 or RLS), once the filters have settled (~8 time constants)
        let settled = t - self.t0 > 8.0 / (2.0 * std::f64::consts::PI * self.bandwidth.cutoff_hz());
        let learning = adapting
            && k > 0
            && settled
            && t < self.learn_until_t
            && !(self.learn_auto && gate.contact);
        if learning {
            // the guard compares θ̂ (out of sample: before its step) with θ₀ on this stream
            let before: f64 = self.resid.iter().map(|r| r * r).sum();
            self.guard.observe(h, before, r_nominal * r_nominal);
            self.adapter
                .step(h, self.observer.regressor(), &mut self.resid);
            self.gate.record(h, &self.adapter);
        }
        let theta = if self.guard.use_adapted() {
            &self.adapter.theta
        } else {
            &self.theta0
        };
        // τ̂_d (DOB), τ̂_d,model = Y_f θ + y_f0 − M_n (sQ)[q̇] (eq. 15), τ̂_ext (eq. 20)
        self.observer.predict(theta, &mut self.pred);
        self.dob.filtered_inertia_torque(&mut self.mn_scratch);
        for j in 0..self.n {
            self.out.tau_d_hat[j] = self.dob.output()[j];
            self.out.tau_d_model[j] = self.pred[j] - self.mn_scratch[j];
        }
        match self.cfg.observer {
            ObserverKind::Dob => external_torque(
                self.out.tau_d_model.as_slice(),
                self.out.tau_d_hat.as_slice(),
                self.out.tau_ext.as_mut_slice(),
            ),
            ObserverKind::Momentum => {
                self.observer
                    .momentum(theta, &mut self.phat, &mut self.bhat);
                if k > 0 {
                    self.momentum
                        .update(h, &self.prev_tau, &self.phat, &self.bhat);
                }
                self.out.tau_ext.copy_from_slice(self.momentum.tau_ext());
            }
        }
        // force at the frame (eq. 21)
        let tau_ext = self.out.tau_ext.as_slice();
        self.out.wrench = match jacobian_of {
            Some(f) => *self.force.estimate_with_jacobian_of(f, tau_ext),
            None => *self.force.estimate(&self.model, &mut self.ws, q, tau_ext),
        };
        self.out.sigma_min = self.force.sigma_min();
        // never a wrong number quietly: finite inputs can still overflow (1e200 rad/s)
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(self.out.tau_ext.as_slice())
            && finite(&self.out.wrench)
            && finite(theta.as_slice()))
        {
            return Err(EstimateError::Overflow { sample: k, t });
        }
        self.out.theta.copy_from(theta);
        (self.out.contact, self.out.learning) = (gate.contact, learning);
        (self.out.cutoff_hz, self.out.t) = (self.bandwidth.cutoff_hz(), t);
        // keep this sample for the next step
        self.prev_t = t;
        self.prev_tau.copy_from_slice(tau);
        self.prev_q.copy_from_slice(q);
        self.qd_buf = qd;
        self.samples += 1;
        Ok(())
    }

    /// The first sample: `M_n` fixed (given, or `diag M(q₀)`), every filter started in the steady
    /// state of a motion balanced before it (as the momentum observer starts, `r = 0`), so that
    /// the start-up transient is neither an external torque nor learnt into θ.
    fn start(&mut self, t: f64, q: &[f64], qd: &[f64], tau: &[f64]) {
        self.t0 = t;
        match &self.cfg.nominal_inertia {
            Some(m) => self.dob.set_nominal_inertia(m),
            None => {
                crate::dynamics::mass_matrix(&self.model, &mut self.ws, q, &mut self.mass);
                for j in 0..self.n {
                    self.mn_scratch[j] = self.mass[(j, j)];
                }
                self.dob.set_nominal_inertia(&self.mn_scratch);
            }
        }
        let theta = &self.adapter.theta;
        self.observer.start(theta, &mut self.phat, &mut self.bhat);
        for j in 0..self.n {
            self.mn_scratch[j] = -self.bhat[j];
        }
        self.dob.reset_filtered(&self.mn_scratch, qd);
        self.momentum.reset(tau, &self.phat, &self.bhat);
    }

    /// Runs the warm-up again from its first sample at the cutoff in use (states back to those
    /// of `new`): the estimator is then exactly the one built with that cutoff. With `probe`,
    /// each τ̂_ext goes to the chooser and the warm-up is kept for the final replay. Allocates
    /// nothing.
    fn replay(&mut self, probe: bool) -> Result<(), EstimateError> {
        let log = std::mem::take(&mut self.warmup);
        self.adapter.reset(&self.theta0);
        self.gate.reset(&self.theta0, self.adapter.covariance());
        self.guard.reset();
        self.samples = 0;
        self.prev_t = 0.0;
        let mut result = Ok(());
        for i in 0..log.len() {
            let (t, q, qd, tau) = log.get(i);
            self.qd_buf.copy_from_slice(qd);
            result = self.tick(t, q, tau);
            if result.is_err() {
                break;
            }
            if probe {
                self.bandwidth.record_probe(t, self.out.tau_ext.as_slice());
            }
        }
        self.warmup = log;
        if !probe {
            self.warmup.clear();
        }
        result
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
