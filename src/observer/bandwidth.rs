//! The bandwidth chooser: the observers' low-pass cutoff chosen from the data during a warm-up,
//! fanned out to every filter, and the warm-up replayed at the chosen cutoff so that the run is
//! exactly the run with that cutoff given (issue 12).
//!
//! During the first `warmup` samples the noise on the measured velocity is estimated
//! ([`NoiseEstimator`], at the samples' actual times: a jittered log is not read as noisy,
//! issue 14 fault 1) and the cutoff follows the rule of [`default_cutoff`] (provisional
//! estimates). When the warm-up ends, the estimator restarts from its first sample and replays the
//! recorded warm-up ([`WarmupLog`]) at the final cutoff: from then on every output is bit for bit
//! that of a run with `cutoff_hz` set to the reported value. The warm-up's own outputs were
//! emitted before the choice and stay provisional (a causal estimator cannot know the future).
//!
//! # Noise against lag (issue 14, fault 3)
//! The rule of [`default_cutoff`] weighs the velocity noise against the lag on a slow force (it
//! was calibrated on the paper's 1 rad/s forces): on a force with fast content it cuts far too
//! low (2.6 Hz where 10–20 Hz halves the error). So before the final replay the warm-up is run
//! once more at the top cutoff [`PROBE_HZ`] (the *probe*), and the final cutoff minimises the
//! predicted error, summed over the joints,
//!
//! ```text
//! E(g) = (A + k²·ḋ²)/g²  +  Σ_bins |1 − Q_g(jω)|²·Ŝ_d(ω)·Δf  +  (dt/4)·σ_v²·‖M‖_F²·g³ + …
//!        (prior lag)   (lag on the signal seen)          (velocity noise through M·s·Q)
//! ```
//!
//! - Noise: white velocity noise of density `σ_v²·dt` through `M·s·Q(s)` (second order:
//!   `∫ ω²|Q|² dω/2π = g³/4`), `M = M(q₀)`, `σ_v` the largest measured (as the rule).
//! - Slow signal: a cubic in time fitted to each joint's probe; where it explains more than
//!   [`SIGNAL_TO_NOISE`] times the noise's power below `2/T` (`T` the probe's span), its
//!   derivative's mean square `ḋ²` adds the lag `k²·ḋ²/g²` (order k) of a force slower than g.
//! - Fast signal: the rest of the probe, Hann-windowed periodogram
//!   (`Ŝ_y`), divided by the probe filter's `|Q_probe|²`; a bin is signal where it stands more
//!   than [`SIGNAL_TO_NOISE`] times above the noise's own spectrum `2·dt·σ_v²·Σ_k M_jk²·ω²`
//!   (a noise-only periodogram bin, exponentially distributed, passes with probability e⁻²⁰),
//!   and its excess `Ŝ_y − Ŝ_n` is the signal's power there. Bins up to twice the probe cutoff.
//!   Measured torque noise `σ_τ` (a torque sensor's) adds `2·dt·σ_τ²` to the noise spectrum and
//!   `(dt/4)·Σσ_τ²·g` to `E`.
//! - Model error: the signal (slow and fast, summed over joints) counts only where its power
//!   exceeds [`SIGNAL_TO_NOISE`] times the model's own error variance: a fit's residual at rest
//!   when known ([`BandwidthChooser::set_model_error`]), else [`URDF_ERROR_SHARE`] of the
//!   measured torque's RMS per joint. On the real Panda the first 0.2 s hold 0.1–0.2 N m of
//!   unmodelled start-up friction, which is no force.
//! - Prior: the lag of a slow force (`1 − Q ≈ k·s/g` for order k: its power falls as `1/g²`),
//!   with `A` the level for which the minimiser of prior + noise is exactly the calibrated rule
//!   (`−2A/g³ + 3B·g² = 0` at the rule's `g`, `B` the noise coefficient):
//!   `A = (3/8)·(2π·10 Hz)⁵·1e-9 rad²/s·‖M‖_F²`.
//!
//! # Measured free-motion error (a `--fit` with the sd's table)
//! A fit made by `identify --json` carries τ̂_ext's own free-motion error measured at each
//! cutoff of a grid (the estimator run over the fit's window: [`crate::observer::uncertainty`]):
//! the noise of both sensors *and* the model's error as this estimator sees them at that cutoff,
//! the residual's spectrum in effect. Given it ([`BandwidthChooser::set_free_motion_error`]),
//! the predicted noise terms `(dt/4)·σ_v²·‖M‖_F²·g³ + (dt/4)·Σσ_τ²·g` are replaced by that
//! measured error (summed over the joints, interpolated in log-cutoff), and even without a
//! signal bin the cutoff minimises the prior's lag plus it instead of taking the rule. On the
//! real Panda the warm-up's velocity noise alone gives the rule's 6.9 Hz, where the torque
//! sensors' noise doubles the error; the measured error moves the choice to 2.3 Hz.
//!
//! With no signal bin (and no measured error) the result is the rule itself; a force with fast content during the
//! warm-up raises the cutoff as far as its lag outweighs the noise. The cutoff is searched on a
//! logarithmic grid over `[MIN_CUTOFF_HZ, MAX_CUTOFF_HZ]`. Limits: only what the warm-up shows
//! counts (a fast force arriving later is served by the prior), and the first
//! ten probe time constants (its start-up) are left out of the spectrum.

use super::filter::FilterOrder;
use super::noise::{default_cutoff, NoiseEstimator, MAX_CUTOFF_HZ, MIN_CUTOFF_HZ};
use nalgebra::DMatrix;

/// Cutoff of the probe replay (Hz): the warm-up run at the top bandwidth, whose τ̂_ext shows
/// the disturbance's own spectrum (module docs).
pub const PROBE_HZ: f64 = MAX_CUTOFF_HZ;

/// A probe bin counts as signal when its power stands this many times above the noise's.
pub const SIGNAL_TO_NOISE: f64 = 20.0;

/// `σ_v²·dt` (rad²/s) and cutoff (Hz) of [`default_cutoff`]'s calibration point.
const RULE_SIGMA2_DT: f64 = 1e-9;
const RULE_HZ: f64 = 10.0;

/// Without a fit, the model's error is taken as this share of the measured torque's RMS (the
/// real Panda's URDF leaves 0.41 N m of 10.3 N m, 4 %: the log's README).
pub const URDF_ERROR_SHARE: f64 = 0.05;

/// Points of the logarithmic search grid over the cutoff range.
const GRID: usize = 400;

/// Chooses the cutoff (or keeps a given one). Allocates in `new` only.
#[derive(Debug, Clone)]
pub struct BandwidthChooser {
    n: usize,
    auto: bool,
    warmup: usize,
    order: FilterOrder,
    cutoff_hz: f64,
    noise: NoiseEstimator,
    /// The noise on the measured torque (a sensor's, e.g. the Panda's joint torque sensors).
    torque_noise: NoiseEstimator,
    seen: usize,
    first_t: f64,
    last_t: f64,
    ended: bool,
    /// `M(q₀)` (set by the estimator at the first sample; n×n when choosing).
    inertia: DMatrix<f64>,
    /// The probe's times and τ̂_ext (sample-major), up to `warmup` samples.
    probe_t: Vec<f64>,
    probe: Vec<f64>,
    /// Per periodogram bin, the signal power summed over joints (scratch of [`Self::choose`]).
    signal: Vec<f64>,
    /// Per joint, the signal power of one joint's probe (scratch).
    joint_signal: Vec<f64>,
    /// Per joint, the model's own error variance (zero unless given).
    model_error: Vec<f64>,
    /// Per joint, the sum of the squared measured torques over the warm-up.
    torque_rms: Vec<f64>,
    /// A fit's measured free-motion error: cutoffs (Hz, ascending) and the mean square of
    /// τ̂_ext summed over the joints there (N² m²); empty unless given.
    free_motion_hz: Vec<f64>,
    free_motion_error: Vec<f64>,
}

impl BandwidthChooser {
    /// A chooser for `n` joints: `cutoff_hz = Some(f)` keeps `f`; `None` chooses it over the first
    /// `warmup` samples (starting from [`MAX_CUTOFF_HZ`]).
    pub fn new(n: usize, cutoff_hz: Option<f64>, order: FilterOrder, warmup: usize) -> Self {
        let auto = cutoff_hz.is_none();
        let (m, w) = if auto { (n, warmup) } else { (0, 0) };
        Self {
            n,
            auto,
            warmup,
            order,
            cutoff_hz: cutoff_hz.unwrap_or(MAX_CUTOFF_HZ),
            noise: NoiseEstimator::new(m),
            torque_noise: NoiseEstimator::new(m),
            seen: 0,
            first_t: 0.0,
            last_t: 0.0,
            ended: false,
            inertia: DMatrix::zeros(m, m),
            probe_t: Vec::with_capacity(w),
            probe: Vec::with_capacity(w * m),
            signal: vec![0.0; w / 2 + 1],
            joint_signal: vec![0.0; w / 2 + 1],
            model_error: vec![0.0; m],
            torque_rms: vec![0.0; m],
            free_motion_hz: Vec::new(),
            free_motion_error: Vec::new(),
        }
    }

    /// The model's own error variance per joint (N² m²): a joint's probe counts as signal only
    /// where its power exceeds [`SIGNAL_TO_NOISE`] times it (module docs).
    pub fn set_model_error(&mut self, variance: &[f64]) {
        if variance.len() == self.model_error.len() {
            self.model_error.copy_from_slice(variance);
        }
    }

    /// A fit's free-motion error of τ̂_ext measured at each cutoff (Hz, ascending; the mean
    /// square summed over the joints, N² m²: [`crate::observer::uncertainty::CutoffLevel`]):
    /// it replaces the predicted noise terms of the choice (module docs, "Measured free-motion
    /// error"). Ignored unless both lists have the same length, at least 2.
    pub fn set_free_motion_error(&mut self, cutoffs_hz: &[f64], mean_square: &[f64]) {
        if cutoffs_hz.len() == mean_square.len() && cutoffs_hz.len() >= 2 && self.auto {
            self.free_motion_hz = cutoffs_hz.to_vec();
            self.free_motion_error = mean_square.to_vec();
        }
    }

    /// The measured free-motion error at `g` (rad/s), when a fit gave it.
    fn measured_error(&self, g: f64) -> Option<f64> {
        (!self.free_motion_hz.is_empty()).then(|| {
            crate::observer::uncertainty::interpolate_in_log_cutoff(
                &self.free_motion_hz,
                &self.free_motion_error,
                g / std::f64::consts::TAU,
            )
        })
    }

    /// The prior's level `A` (module docs), from `M(q₀)`.
    fn prior(&self) -> f64 {
        let mf2: f64 = self.inertia.iter().map(|m| m * m).sum();
        3.0 / 8.0 * (std::f64::consts::TAU * RULE_HZ).powi(5) * RULE_SIGMA2_DT * mf2
    }

    /// With a fit's measured free-motion error and no signal in the probe: the cutoff (Hz)
    /// minimising the prior's lag plus that error.
    fn measured_cutoff(&self) -> Option<f64> {
        if self.free_motion_hz.is_empty() || self.inertia.nrows() != self.n {
            return None;
        }
        let prior = self.prior();
        grid_minimum(|g| prior / (g * g) + self.measured_error(g).unwrap_or(0.0))
    }

    /// `M(q₀)`, for the estimator to fill at the first sample (empty unless choosing).
    pub fn inertia_mut(&mut self) -> &mut DMatrix<f64> {
        &mut self.inertia
    }

    /// Records one probe sample: its time and τ̂_ext at [`PROBE_HZ`] (within the warm-up's
    /// length: no allocation).
    pub fn record_probe(&mut self, t: f64, tau_ext: &[f64]) {
        if self.probe_t.len() < self.probe_t.capacity() && tau_ext.len() == self.n {
            self.probe_t.push(t);
            self.probe.extend_from_slice(tau_ext);
        }
    }

    /// The final cutoff from the probe (module docs, "Noise against lag"): sets it, forgets the
    /// probe and returns it. Allocates nothing.
    pub fn choose(&mut self) -> f64 {
        let dt = self.mean_step();
        let sigma = self.noise.sigma_max();
        let rule = default_cutoff(sigma, dt).0;
        let hz = self
            .lag_aware_cutoff(dt, sigma)
            .or_else(|| self.measured_cutoff())
            .unwrap_or(rule);
        self.probe_t.clear();
        self.probe.clear();
        self.cutoff_hz = hz;
        hz
    }

    /// The minimiser of the predicted error, or `None` where the probe shows no signal (the
    /// rule's answer) or is too short.
    fn lag_aware_cutoff(&mut self, dt: f64, sigma: f64) -> Option<f64> {
        use std::f64::consts::TAU;
        let n = self.n;
        if !(dt > 0.0 && dt.is_finite()) || self.inertia.nrows() != n {
            return None;
        }
        let t0 = *self.probe_t.first()?;
        let settle = 10.0 / (TAU * PROBE_HZ);
        let skip = self.probe_t.iter().position(|t| t - t0 >= settle)?;
        let len = self.probe_t.len() - skip;
        if len < 32 {
            return None;
        }
        let k = f64::from(self.order.number() as u8);
        let mf2: f64 = self.inertia.iter().map(|m| m * m).sum();
        let s2 = sigma * sigma;
        let df = 1.0 / (len as f64 * dt);
        let bins = ((2.0 * PROBE_HZ / df) as usize).min(len / 2);
        let gp = TAU * PROBE_HZ;
        let xs = |i: usize, j: usize| self.probe[(skip + i) * n + j];
        // slow content: a cubic in time fitted to each joint's probe (least squares on
        // x ∈ [−1, 1]); its derivative's mean square is the slow force's ḋ power
        let mi = (len - 1) as f64 / 2.0;
        let x = |i: usize| (i as f64 - mi) / mi;
        let basis = |i: usize| {
            let x = x(i);
            nalgebra::Vector4::new(1.0, x, x * x, x * x * x)
        };
        let normal: nalgebra::Matrix4<f64> =
            (0..len).map(|i| basis(i) * basis(i).transpose()).sum();
        let inv = normal.try_inverse()?;
        // Hann window and its power
        let hann = |i: usize| 0.5 - 0.5 * (TAU * i as f64 / (len - 1) as f64).cos();
        let wpow: f64 = (0..len).map(|i| hann(i).powi(2)).sum();
        let mut total = 0.0;
        let mut slow = 0.0;
        let mut sig = std::mem::take(&mut self.joint_signal);
        self.signal[..=bins].fill(0.0);
        for j in 0..n {
            let rhs: nalgebra::Vector4<f64> = (0..len).map(|i| basis(i) * xs(i, j)).sum();
            let c = inv * rhs;
            let fit = |i: usize| basis(i).dot(&c);
            let explained = (0..len).map(|i| (fit(i) - c[0]).powi(2)).sum::<f64>() / len as f64;
            let row2: f64 = (0..n).map(|c| self.inertia[(j, c)].powi(2)).sum();
            let st2 = self.torque_noise.sigma()[j].powi(2);
            // what the cubic takes of the noise: the noise's power below about 2/T (two-sided
            // density dt·(σ_v²·Σ M²·ω² + σ_τ²), integrated over |f| < 2/T)
            let fp = 2.0 / (len as f64 * dt);
            let slow_noise = dt * (s2 * row2 * TAU * TAU * 2.0 / 3.0 * fp.powi(3) + st2 * 2.0 * fp);
            sig[..=bins].fill(0.0);
            let mut slow_j = 0.0;
            if explained > SIGNAL_TO_NOISE * slow_noise {
                let ddot2 = (0..len)
                    .map(|i| {
                        let x = x(i);
                        (c[1] + 2.0 * c[2] * x + 3.0 * c[3] * x * x) / (mi * dt)
                    })
                    .map(|v| v * v)
                    .sum::<f64>()
                    / len as f64;
                slow_j = k * k * ddot2;
            }
            let mut power = if slow_j > 0.0 { explained } else { 0.0 };
            for b in 1..=bins {
                let (mut re, mut im) = (0.0, 0.0);
                for i in 0..len {
                    let v = (xs(i, j) - fit(i)) * hann(i);
                    let (sn, cs) = (TAU * (b * i) as f64 / len as f64).sin_cos();
                    re += v * cs;
                    im -= v * sn;
                }
                let w = TAU * b as f64 * df;
                let q2 = (gp * gp / (w * w + gp * gp)).powf(k);
                let sy = 2.0 * dt * (re * re + im * im) / wpow / q2;
                let sn = 2.0 * dt * (s2 * row2 * w * w + st2);
                if sy > SIGNAL_TO_NOISE * sn {
                    sig[b] = (sy - sn) * df;
                    power += sig[b];
                }
            }
            if power > 0.0 {
                total += power;
                slow += slow_j;
                for b in 1..=bins {
                    self.signal[b] += sig[b];
                }
            }
        }
        self.joint_signal = sig;
        // what the model's own error explains is no force: the fit's level where known, else
        // a share of the torque the model must explain
        let model_error: f64 = if self.model_error.iter().any(|v| *v > 0.0) {
            self.model_error.iter().sum()
        } else {
            let rms = self.torque_rms.iter().map(|s| s / self.seen.max(1) as f64);
            URDF_ERROR_SHARE.powi(2) * rms.sum::<f64>()
        };
        let any = total > 0.0 && total > SIGNAL_TO_NOISE * model_error;
        if !any {
            return None;
        }
        let prior = self.prior();
        let noise = dt / 4.0 * s2 * mf2;
        let torque_noise = dt / 4.0 * self.torque_noise.sigma().iter().map(|s| s * s).sum::<f64>();
        let cost = |g: f64| {
            let lag: f64 = (1..=bins)
                .map(|b| {
                    let w = TAU * b as f64 * df;
                    let one_minus_q2 = if k > 1.5 {
                        (w.powi(4) + 4.0 * g * g * w * w) / (w * w + g * g).powi(2)
                    } else {
                        w * w / (w * w + g * g)
                    };
                    one_minus_q2 * self.signal[b]
                })
                .sum();
            // a fit's measured free-motion error holds both noises (and the model's error)
            let free = self
                .measured_error(g)
                .unwrap_or(noise * g.powi(3) + torque_noise * g);
            (prior + slow) / (g * g) + lag + free
        };
        grid_minimum(cost)
    }

    /// Whether the cutoff is chosen from the data.
    pub fn is_auto(&self) -> bool {
        self.auto
    }

    /// Number of warm-up samples.
    pub fn warmup(&self) -> usize {
        self.warmup
    }

    /// Whether the next sample is still part of the warm-up.
    pub fn choosing(&self) -> bool {
        self.auto && self.seen < self.warmup
    }

    /// Whether the last sample completed the warm-up (true once: the call clears it).
    pub fn take_chosen(&mut self) -> bool {
        std::mem::take(&mut self.ended)
    }

    /// The mean sampling step of the warm-up so far (s; 0 before the second sample).
    pub fn mean_step(&self) -> f64 {
        if self.seen < 2 {
            0.0
        } else {
            (self.last_t - self.first_t) / (self.seen - 1) as f64
        }
    }

    /// Feeds one warm-up sample: its time, measured velocity and torque. Returns the new
    /// (provisional: the rule's) cutoff when it changed.
    pub fn update(&mut self, t: f64, qd: &[f64], tau: &[f64]) -> Option<f64> {
        if !self.choosing() {
            return None;
        }
        if self.seen == 0 {
            self.first_t = t;
        }
        self.last_t = t;
        self.seen += 1;
        self.ended = self.seen == self.warmup;
        // the noise is only needed to choose the bandwidth (a running median: not free)
        self.noise.push_at(t, qd);
        self.torque_noise.push_at(t, tau);
        for (s, v) in self.torque_rms.iter_mut().zip(tau) {
            *s += v * v;
        }
        if self.seen < 2 {
            return None;
        }
        // the mean step, not the last one: a jittered or dropped row must not move the cutoff
        let (hz, _) = default_cutoff(self.noise.sigma_max(), self.mean_step());
        if (hz - self.cutoff_hz).abs() < 1e-12 {
            return None;
        }
        self.cutoff_hz = hz;
        Some(hz)
    }

    /// The cutoff in use (Hz).
    pub fn cutoff_hz(&self) -> f64 {
        self.cutoff_hz
    }

    /// The filter order.
    pub fn order(&self) -> FilterOrder {
        self.order
    }

    /// The velocity noise measured so far (largest over joints).
    pub fn sigma_max(&self) -> f64 {
        self.noise.sigma_max()
    }
}

/// The minimiser (Hz) of `cost(g)` (`g` in rad/s) on the logarithmic grid over
/// `[MIN_CUTOFF_HZ, MAX_CUTOFF_HZ]`.
fn grid_minimum(cost: impl Fn(f64) -> f64) -> Option<f64> {
    use std::f64::consts::TAU;
    let (lo, hi) = ((TAU * MIN_CUTOFF_HZ).ln(), (TAU * MAX_CUTOFF_HZ).ln());
    let best = (0..GRID)
        .map(|i| (lo + (hi - lo) * i as f64 / (GRID - 1) as f64).exp())
        .map(|g| (g, cost(g)))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    Some(best.0 / TAU)
}

/// The samples of the warm-up, kept to be replayed at the chosen cutoff. Allocates in `new` only.
#[derive(Debug, Clone, Default)]
pub struct WarmupLog {
    n: usize,
    t: Vec<f64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
}

impl WarmupLog {
    /// Room for `samples` samples of `n` joints.
    pub fn new(n: usize, samples: usize) -> Self {
        Self {
            n,
            t: Vec::with_capacity(samples),
            q: Vec::with_capacity(samples * n),
            qd: Vec::with_capacity(samples * n),
            tau: Vec::with_capacity(samples * n),
        }
    }

    /// Records a sample (within the capacity of `new`: no allocation).
    pub fn push(&mut self, t: f64, q: &[f64], qd: &[f64], tau: &[f64]) {
        if self.t.len() == self.t.capacity() {
            return;
        }
        self.t.push(t);
        self.q.extend_from_slice(q);
        self.qd.extend_from_slice(qd);
        self.tau.extend_from_slice(tau);
    }

    /// Number of samples held.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether no sample is held.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Sample `i`: `(t, q, q̇, τ)`.
    pub fn get(&self, i: usize) -> (f64, &[f64], &[f64], &[f64]) {
        let r = i * self.n..(i + 1) * self.n;
        (
            self.t[i],
            &self.q[r.clone()],
            &self.qd[r.clone()],
            &self.tau[r],
        )
    }

    /// Forgets every sample, keeping the buffers.
    pub fn clear(&mut self) {
        self.t.clear();
        self.q.clear();
        self.qd.clear();
        self.tau.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn a_given_cutoff_is_kept() {
        let mut c = BandwidthChooser::new(2, Some(25.0), FilterOrder::Second, 200);
        assert!(!c.choosing() && !c.is_auto());
        assert_eq!(c.update(1e-3, &[1.0, 2.0], &[0.0, 0.0]), None);
        assert_eq!(c.cutoff_hz(), 25.0);
        assert!(!c.take_chosen());
    }

    /// Noisy velocity (1e-3 rad/s at 1 kHz): the chooser ends where the rule puts that noise, and
    /// reports the end of the warm-up exactly once.
    #[test]
    fn warm_up_ends_at_the_rule_for_the_measured_noise() {
        let mut rng = StdRng::seed_from_u64(4);
        let noise = Normal::new(0.0, 1e-3).unwrap();
        let w = 500;
        let mut c = BandwidthChooser::new(1, None, FilterOrder::Second, w);
        let mut ends = 0;
        for k in 0..2 * w {
            let t = k as f64 * 1e-3;
            c.update(t, &[t.sin() + noise.sample(&mut rng)], &[t.cos()]);
            ends += usize::from(c.take_chosen());
            assert_eq!(c.choosing(), k + 1 < w);
        }
        assert_eq!(ends, 1, "the end of the warm-up is seen once");
        let expect = default_cutoff(c.sigma_max(), 1e-3).0;
        assert!((c.mean_step() - 1e-3).abs() < 1e-15);
        assert_eq!(c.cutoff_hz(), expect);
        assert!((c.cutoff_hz() - 10.0).abs() < 1.5, "{}", c.cutoff_hz());
    }

    /// The probe decides: τ̂_ext holding only the velocity noise seen through `s·Q` leaves the
    /// rule's cutoff; a 40 N m force at 1.5 and 6 Hz on top raises it (its lag outweighs the
    /// noise), the more the larger the force, unless the model's own error explains it.
    #[test]
    fn the_probe_raises_the_cutoff_only_for_a_signal() {
        let w = 200;
        let sigma = 3e-2;
        let run = |amp: f64, model_error: f64| {
            let mut rng = StdRng::seed_from_u64(9);
            let noise = Normal::new(0.0, sigma).unwrap();
            let mut c = BandwidthChooser::new(1, None, FilterOrder::Second, w);
            c.inertia_mut()[(0, 0)] = 1.0;
            c.set_model_error(&[model_error]);
            let mut v = vec![0.0; w];
            for (k, vk) in v.iter_mut().enumerate() {
                *vk = noise.sample(&mut rng);
                c.update(k as f64 * 1e-3, &[*vk], &[0.0]);
            }
            // the probe: M·d/dt of the velocity noise, low-passed at the probe cutoff, plus
            // the force
            let mut lp =
                crate::observer::filter::LowPass::new(1, PROBE_HZ, FilterOrder::Second).unwrap();
            for k in 0..w {
                let t = k as f64 * 1e-3;
                let dv = if k == 0 {
                    0.0
                } else {
                    (v[k] - v[k - 1]) / 1e-3
                };
                lp.step_zoh(1e-3, &[dv]);
                let y = lp.output()[0];
                let f = amp
                    * ((std::f64::consts::TAU * 1.5 * t).sin()
                        + 0.5 * (std::f64::consts::TAU * 6.0 * t).sin());
                c.record_probe(t, &[y + f]);
            }
            (c.choose(), default_cutoff(c.sigma_max(), 1e-3).0)
        };
        let (quiet, rule) = run(0.0, 0.0);
        assert_eq!(quiet, rule, "no signal: the rule");
        let (loud, rule) = run(40.0, 0.0);
        assert!(loud > 3.0 * rule, "{loud} vs rule {rule}");
        let (louder, _) = run(400.0, 0.0);
        assert!(louder > loud, "{louder} vs {loud}");
        // a model error of 40 N m RMS (variance 1600) explains the 40 N m force: the rule
        let (explained, rule) = run(40.0, 1600.0);
        assert_eq!(explained, rule);
        // and 1 N m does not
        let (seen, _) = run(40.0, 1.0);
        assert!(seen > 3.0 * rule, "{seen} vs rule {rule}");
    }

    /// With a fit's measured free-motion error, a probe showing no signal no longer gives the
    /// rule: the cutoff minimises the prior's lag `A/g²` plus that error. An error growing as
    /// `a·g^3.15` puts the minimum where `g^5.15 = 2A/(3.15·a)` (5 Hz for the table below); a flat
    /// one costs nothing more at the top cutoff.
    #[test]
    fn a_measured_error_replaces_the_predicted_noise() {
        use std::f64::consts::TAU;
        let w = 200;
        let run = |table: Option<(&[f64], &[f64])>| {
            let mut rng = StdRng::seed_from_u64(9);
            let noise = Normal::new(0.0, 3e-2).unwrap();
            let mut c = BandwidthChooser::new(1, None, FilterOrder::Second, w);
            c.inertia_mut()[(0, 0)] = 1.0;
            if let Some((hz, ms)) = table {
                c.set_free_motion_error(hz, ms);
            }
            for k in 0..w {
                c.update(k as f64 * 1e-3, &[noise.sample(&mut rng)], &[0.0]);
            }
            (c.choose(), default_cutoff(c.sigma_max(), 1e-3).0)
        };
        let (quiet, rule) = run(None);
        assert_eq!(quiet, rule, "no table, no signal: the rule");
        // a·g^3.15 at 1 and 80 Hz, a from the minimum at 5 Hz: 2A/(3.15·a) = (2π·5)^5.15
        let prior = 3.0 / 8.0 * (TAU * RULE_HZ).powi(5) * RULE_SIGMA2_DT;
        let a = 2.0 * prior / 3.15 / (TAU * 5.0).powf(5.15);
        let steep = [a * TAU.powf(3.15), a * (TAU * 80.0).powf(3.15)];
        let (hz, rule) = run(Some((&[1.0, 80.0], &steep)));
        assert!((hz - 5.0).abs() < 0.1, "{hz} (rule {rule})");
        let (flat, _) = run(Some((&[1.0, 80.0], &[0.01, 0.01])));
        assert!((flat - MAX_CUTOFF_HZ).abs() < 1e-9, "{flat}");
    }

    #[test]
    fn the_log_replays_what_it_recorded() {
        let mut log = WarmupLog::new(2, 3);
        for k in 0..5 {
            let x = k as f64;
            log.push(x, &[x, -x], &[2.0 * x, 0.0], &[1.0, x * x]);
        }
        assert_eq!(log.len(), 3, "no growth beyond the capacity");
        let (t, q, qd, tau) = log.get(2);
        assert_eq!(
            (t, q, qd, tau),
            (2.0, &[2.0, -2.0][..], &[4.0, 0.0][..], &[1.0, 4.0][..])
        );
        log.clear();
        assert!(log.is_empty());
    }
}
