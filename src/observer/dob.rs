//! The per-joint disturbance observer (the paper's Fig. 1, eq. 2) and the generalized-momentum
//! observer (De Luca et al.) behind [`TorqueObserver`]. The DOB with the observer estimator at
//! fixed parameters is [`super::observer_estimator::ObserverEstimator`] (with an empty map).

use super::filter::{FilterOrder, InvalidCutoff, LowPass};

/// An observer of joint torques that a real controller can run: fed the torque held over the
/// last step, the generalized momentum `p = M(q)q̇` and `β = Cᵀq̇ − g − τ_f` at the new sample,
/// it returns its estimate of the external torque. Never needs `q̈`.
pub trait TorqueObserver {
    /// Starts at rest in the steady state of the first sample (no external torque assumed).
    fn reset(&mut self, tau: &[f64], p: &[f64], beta: &[f64]);
    /// Advances by `h` seconds: `tau_held` acted over the step, `p`, `beta` at its end.
    fn update(&mut self, h: f64, tau_held: &[f64], p: &[f64], beta: &[f64]);
    /// The external-torque estimate at the last sample (acting on the robot).
    fn tau_ext(&self) -> &[f64];
}

/// The paper's disturbance observer on every joint: `τ̂_d = Q(s)·(τ − M_n·s·q̇)` (eq. 2), in the
/// velocity form `τ̂_d = Q[τ] − M_n·(s·Q)[q̇]` so that no `q̈` is formed. `Q[τ]` is integrated
/// exactly for the zero-order-held torque; `(s·Q)[q̇]` treats `q̇` as linear between samples.
#[derive(Debug, Clone)]
pub struct DisturbanceObserver {
    m_n: Vec<f64>,
    q_tau: LowPass,
    q_vel: LowPass,
    prev_v: Vec<f64>,
    scratch: Vec<f64>,
    out: Vec<f64>,
}

impl DisturbanceObserver {
    /// A DOB with nominal diagonal inertia `m_n` (one per joint) and low-pass `Q` of the given
    /// cutoff and order.
    ///
    /// # Errors
    /// A cutoff that is not a positive finite frequency.
    pub fn new(m_n: &[f64], cutoff_hz: f64, order: FilterOrder) -> Result<Self, InvalidCutoff> {
        let n = m_n.len();
        Ok(Self {
            m_n: m_n.to_vec(),
            q_tau: LowPass::new(n, cutoff_hz, order)?,
            q_vel: LowPass::new(n, cutoff_hz, order)?,
            prev_v: vec![0.0; n],
            scratch: vec![0.0; n],
            out: vec![0.0; n],
        })
    }

    /// Sets the nominal inertia `M_n` (e.g. `diag M(q₀)` at the first sample); call
    /// [`reset`](Self::reset) after. Allocates nothing.
    ///
    /// # Panics
    /// If `m_n` does not have one entry per joint (a programming error).
    pub fn set_nominal_inertia(&mut self, m_n: &[f64]) {
        self.m_n.copy_from_slice(m_n);
    }

    /// Changes the cutoff, keeping the filter states.
    ///
    /// # Errors
    /// A cutoff that is not a positive finite frequency.
    pub fn set_cutoff_hz(&mut self, cutoff_hz: f64) -> Result<(), InvalidCutoff> {
        self.q_tau.set_cutoff_hz(cutoff_hz)?;
        self.q_vel.set_cutoff_hz(cutoff_hz)
    }

    /// Starts in the steady state of torque `tau` and velocity `qd`.
    pub fn reset(&mut self, tau: &[f64], qd: &[f64]) {
        for k in 0..self.m_n.len() {
            self.prev_v[k] = self.m_n[k] * qd[k];
        }
        self.q_tau.reset_to(tau);
        self.q_vel.reset_to(&self.prev_v);
        self.out.copy_from_slice(tau);
    }

    /// Starts with the filtered torque `Q[τ]` at `q_tau` (e.g. the model's `−β` when the motion
    /// before the first sample is unknown) and velocity `qd`.
    pub fn reset_filtered(&mut self, q_tau: &[f64], qd: &[f64]) {
        self.reset(q_tau, qd);
    }

    /// Advances by `h`: `tau_held` was applied over the step, `qd` is measured at its end.
    /// Returns `τ̂_d` at the new sample. Allocates nothing.
    pub fn update(&mut self, h: f64, tau_held: &[f64], qd: &[f64]) -> &[f64] {
        for k in 0..self.m_n.len() {
            self.scratch[k] = self.m_n[k] * qd[k];
        }
        self.q_tau.step_zoh(h, tau_held);
        self.q_vel.step_foh(h, &self.prev_v, &self.scratch);
        self.prev_v.copy_from_slice(&self.scratch);
        self.q_vel
            .derivative_output_into(&self.scratch, &mut self.out);
        for (o, &qt) in self.out.iter_mut().zip(self.q_tau.output()) {
            *o = qt - *o;
        }
        &self.out
    }

    /// `M_n·(s·Q)[q̇]`, the filtered nominal inertia torque (the part both sides share).
    pub fn filtered_inertia_torque(&self, out: &mut [f64]) {
        for (k, (o, &qt)) in out.iter_mut().zip(self.q_tau.output()).enumerate() {
            *o = qt - self.out[k];
        }
    }

    /// The last estimate `τ̂_d`.
    pub fn output(&self) -> &[f64] {
        &self.out
    }

    /// The nominal inertia `M_n`.
    pub fn nominal_inertia(&self) -> &[f64] {
        &self.m_n
    }
}

/// The generalized-momentum observer (De Luca et al.): `r = K_O·(p − p₀ − ∫(τ + β + r) dt)`, so
/// that `r = K_O/(s + K_O)·τ_ext`: a first-order filter of the external torque, needing no `q̈`.
///
/// Discretised exactly: with `w = p − p₀ − ∫(τ + β + r) − p` the state obeys
/// `ẇ = K_O·(u − w)`, `u = −(τ + β)/K_O − p`, a first-order low-pass of `u` — integrated exactly
/// for the held `τ` and for `β`, `p` linear between samples — and `r = K_O·(w + p)`.
#[derive(Debug, Clone)]
pub struct MomentumObserver {
    gain: f64,
    held: LowPass,
    ramp: LowPass,
    u_prev: Vec<f64>,
    u_next: Vec<f64>,
    tau_u: Vec<f64>,
    r: Vec<f64>,
}

impl MomentumObserver {
    /// An observer of `n` joints with gain `K_O = 2π·cutoff_hz` (rad/s).
    ///
    /// # Panics
    /// If the cutoff is not a positive finite frequency (checked by callers that take it from
    /// users).
    pub fn new(n: usize, cutoff_hz: f64) -> Self {
        let lp = LowPass::new(n, cutoff_hz, FilterOrder::First).expect("positive finite cutoff");
        Self {
            gain: 2.0 * std::f64::consts::PI * cutoff_hz,
            held: lp.clone(),
            ramp: lp,
            u_prev: vec![0.0; n],
            u_next: vec![0.0; n],
            tau_u: vec![0.0; n],
            r: vec![0.0; n],
        }
    }

    /// Changes the gain, keeping the state.
    pub fn set_cutoff_hz(&mut self, cutoff_hz: f64) {
        if self.held.set_cutoff_hz(cutoff_hz).is_ok() && self.ramp.set_cutoff_hz(cutoff_hz).is_ok()
        {
            self.gain = 2.0 * std::f64::consts::PI * cutoff_hz;
        }
    }
}

impl TorqueObserver for MomentumObserver {
    fn reset(&mut self, _tau: &[f64], p: &[f64], beta: &[f64]) {
        // r = 0 at the start: w = −p; split between the held-τ part and the β, p part
        for j in 0..self.r.len() {
            self.u_prev[j] = -beta[j] / self.gain - p[j];
            self.tau_u[j] = beta[j] / self.gain;
        }
        self.held.reset_to(&self.tau_u);
        self.ramp.reset_to(&self.u_prev);
        self.r.fill(0.0);
    }

    fn update(&mut self, h: f64, tau_held: &[f64], p: &[f64], beta: &[f64]) {
        // The filter is linear: the held torque and the (linear) β, p parts are filtered
        // separately, each exactly, and their outputs add up to w.
        for j in 0..self.r.len() {
            self.tau_u[j] = -tau_held[j] / self.gain;
            self.u_next[j] = -beta[j] / self.gain - p[j];
        }
        self.held.step_zoh(h, &self.tau_u);
        self.ramp.step_foh(h, &self.u_prev, &self.u_next);
        for j in 0..self.r.len() {
            self.r[j] = self.gain * (self.held.output()[j] + self.ramp.output()[j] + p[j]);
        }
        std::mem::swap(&mut self.u_prev, &mut self.u_next);
    }

    fn tau_ext(&self) -> &[f64] {
        &self.r
    }
}
