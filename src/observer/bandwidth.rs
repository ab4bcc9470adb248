//! The bandwidth chooser: the observers' low-pass cutoff chosen from the data during a warm-up,
//! fanned out to every filter, and the warm-up replayed at the chosen cutoff so that the run is
//! exactly the run with that cutoff given (issue 12).
//!
//! During the first `warmup` samples the noise on the measured velocity is estimated
//! ([`NoiseEstimator`], at the samples' actual times: jittered logs are not read as noisy) and
//! the cutoff follows the noise-only rule of [`default_cutoff`] (provisional estimates). The
//! chooser also fits, per joint, a quadratic in time to the observer estimator's residual (the
//! torque the model does not explain: contact forces, model error) and takes the mean square of
//! its slope as the rate at which the signal changes — less what the torque's own noise puts
//! into that slope. When the warm-up ends the cutoff is the minimum of the predicted error,
//! noise term plus lag term ([`lag_aware_cutoff`], issue 14 fault 3): a fast-changing contact
//! force gets a wider filter than the noise alone would allow. The estimator then restarts from
//! its first sample and replays the recorded warm-up ([`WarmupLog`]) at the final cutoff: from
//! then on every output is bit for bit that of a run with `cutoff_hz` set to the reported value.
//! The warm-up's own outputs were emitted before the choice and stay provisional (a causal
//! estimator cannot know the future).

use super::filter::{FilterOrder, LowPass};
use super::noise::{
    default_cutoff, lag_aware_cutoff, NoiseEstimator, MAX_CUTOFF_HZ, SIGNAL_RATE_PRIOR,
};

/// The share of the joint torques' change that model error is allowed to carry: a residual that
/// changes by less than this fraction of the torque's own change (in rate energy: its square) is
/// read as model error riding on the motion — a URDF's friction, inertia or rotor errors — and
/// adds no lag cost; beyond it, as a signal (a contact force the torques answer).
pub const MODEL_ERROR_SHARE: f64 = 0.3;

/// Significance of the measured slope: a joint's rate counts only beyond this many times what
/// white torque noise alone would put into the fitted slope (a signal-free warm-up keeps the
/// noise-only cutoff).
const RATE_SIGNIFICANCE: f64 = 3.0;

/// Least-squares fit of a quadratic in time to each joint's residual over the warm-up, from
/// running sums (allocates in `new` only).
#[derive(Debug, Clone, Default)]
struct SlopeFit {
    /// Time of the first sample fitted (the origin of the fit's time).
    t0: Option<f64>,
    /// Length of the fitted window (s).
    span: f64,
    /// `Σ tᵃ`, a = 0..4.
    moments: [f64; 5],
    /// Per joint `Σ tᵃ·r`, a = 0..2.
    sums: Vec<[f64; 3]>,
}

impl SlopeFit {
    fn new(n: usize) -> Self {
        Self {
            sums: vec![[0.0; 3]; n],
            ..Self::default()
        }
    }

    fn push(&mut self, t: f64, r: &[f64]) {
        let t0 = *self.t0.get_or_insert(t);
        let x = t - t0;
        self.span = x;
        let mut p = 1.0;
        for m in self.moments.iter_mut() {
            *m += p;
            p *= x;
        }
        for (s, &rj) in self.sums.iter_mut().zip(r) {
            s[0] += rj;
            s[1] += x * rj;
            s[2] += x * x * rj;
        }
    }

    /// The inverse of the normal matrix `[Σ t^(a+b)]` (None: too few samples or degenerate).
    fn inverse_normal(&self) -> Option<nalgebra::Matrix3<f64>> {
        if self.moments[0] < 4.0 || self.span <= 0.0 {
            return None;
        }
        let m = &self.moments;
        // scale time by the span so the matrix is well conditioned
        let s = [1.0, self.span, self.span * self.span];
        let g = nalgebra::Matrix3::from_fn(|a, b| m[a + b] / (s[a] * s[b]));
        let gi = g.try_inverse()?;
        Some(nalgebra::Matrix3::from_fn(|a, b| {
            gi[(a, b)] / (s[a] * s[b])
        }))
    }

    /// Per joint: the mean square over the window of the fitted slope, less
    /// [`RATE_SIGNIFICANCE`] times what white noise of the given per-sample standard deviation
    /// would put there; summed over the joints.
    fn rate_energy(&self, noise_sd: &[f64]) -> f64 {
        let Some(gi) = self.inverse_normal() else {
            return 0.0;
        };
        let t = self.span;
        // mean over [0, T] of (b1 + 2·b2·t)² = bᵀ·D·b
        let d = nalgebra::Matrix3::new(0.0, 0.0, 0.0, 0.0, 1.0, t, 0.0, t, 4.0 / 3.0 * t * t);
        // white noise of variance v gives Cov(b) = v·G⁻¹, hence E[bᵀDb] = v·tr(D·G⁻¹)
        let noise_gain = (d * gi).trace();
        let mut total = 0.0;
        for (j, s) in self.sums.iter().enumerate() {
            let b = gi * nalgebra::Vector3::new(s[0], s[1], s[2]);
            let ms = (b.transpose() * d * b)[(0, 0)];
            let sd = noise_sd.get(j).copied().unwrap_or(0.0);
            total += (ms - RATE_SIGNIFICANCE * sd * sd * noise_gain).max(0.0);
        }
        if total.is_finite() {
            total
        } else {
            0.0
        }
    }
}

/// Chooses the cutoff (or keeps a given one). Allocates in `new` only.
#[derive(Debug, Clone)]
pub struct BandwidthChooser {
    auto: bool,
    warmup: usize,
    order: FilterOrder,
    cutoff_hz: f64,
    noise: NoiseEstimator,
    torque_noise: NoiseEstimator,
    fit: SlopeFit,
    torque_fit: SlopeFit,
    seen: usize,
    first_t: f64,
    prev_t: f64,
    last_t: f64,
    ended: bool,
    finished: bool,
    rate_ratio: f64,
    /// `τ₀ + β̂₀` per joint: how far the first sample's torque is from the model's, which the
    /// filters' start (`Q[τ]` at `−β̂₀`, no start-up torque) leaves out of the residual.
    start_mismatch: Vec<f64>,
    /// The free response of `Q` from a unit state at the first sample, at the cutoffs in use:
    /// the start's share of the residual is `start_mismatch · free`.
    free: LowPass,
    corrected: Vec<f64>,
}

impl BandwidthChooser {
    /// A chooser for `n` joints: `cutoff_hz = Some(f)` keeps `f`; `None` chooses it over the first
    /// `warmup` samples (starting from [`MAX_CUTOFF_HZ`]).
    pub fn new(n: usize, cutoff_hz: Option<f64>, order: FilterOrder, warmup: usize) -> Self {
        let auto = cutoff_hz.is_none();
        let channels = if auto { n } else { 0 };
        Self {
            auto,
            warmup,
            order,
            cutoff_hz: cutoff_hz.unwrap_or(MAX_CUTOFF_HZ),
            noise: NoiseEstimator::new(channels),
            torque_noise: NoiseEstimator::new(channels),
            fit: SlopeFit::new(channels),
            torque_fit: SlopeFit::new(channels),
            seen: 0,
            first_t: 0.0,
            prev_t: 0.0,
            last_t: 0.0,
            ended: false,
            finished: !auto,
            rate_ratio: 0.0,
            start_mismatch: vec![0.0; channels],
            free: LowPass::new(1, MAX_CUTOFF_HZ, order).expect("positive cutoff"),
            corrected: vec![0.0; channels],
        }
    }

    /// At the first sample: the torque `tau` and the model's `β̂` (so that `τ₀ + β̂₀` is the
    /// torque the model does not explain then, which the observers start without).
    pub fn set_start(&mut self, tau: &[f64], beta_hat: &[f64]) {
        if !self.recording() {
            return;
        }
        for ((m, t), b) in self.start_mismatch.iter_mut().zip(tau).zip(beta_hat) {
            *m = t + b;
        }
        self.free.reset_to(&[1.0]);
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

    /// Whether the residual of the current sample is still wanted (the warm-up's first pass,
    /// until [`finish`](Self::finish)).
    pub fn recording(&self) -> bool {
        !self.finished
    }

    /// Whether the last sample completed the warm-up (true once: the call clears it); then call
    /// [`finish`](Self::finish).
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
    /// provisional (noise-only) cutoff when it changed.
    pub fn update(&mut self, t: f64, qd: &[f64], tau: &[f64]) -> Option<f64> {
        if !self.choosing() {
            return None;
        }
        if self.seen == 0 {
            self.first_t = t;
            self.prev_t = t;
        }
        self.last_t = t;
        self.seen += 1;
        self.ended = self.seen == self.warmup;
        // the noise is only needed to choose the bandwidth (a running median: not free)
        self.noise.push_at(t, qd);
        self.torque_noise.push_at(t, tau);
        if self.seen < 2 {
            return None;
        }
        let h = t - self.prev_t;
        self.prev_t = t;
        // the mean step, not the last one: a jittered or dropped row must not move the cutoff
        let (hz, _) = default_cutoff(self.noise.sigma_max(), self.mean_step());
        let changed = (hz - self.cutoff_hz).abs() >= 1e-12;
        if changed {
            self.cutoff_hz = hz;
            // a valid cutoff (the rule returns one within its clamps)
            let _ = self.free.set_cutoff_hz(hz);
        }
        // the observers step over [t_prev, t] at this cutoff: so does the free response
        self.free.step_zoh(h, &[0.0]);
        changed.then_some(hz)
    }

    /// Feeds the observer estimator's residual `τ̃` (torque the model does not explain) and the
    /// torque `tau` at a warm-up sample of time `t`, for the lag term.
    pub fn record_residual(&mut self, t: f64, resid: &[f64], tau: &[f64]) {
        if !self.recording() {
            return;
        }
        // the residual as if the observers had started from the measured torque: a constant
        // model error is then a constant, not a rise over the filter's settling time
        let free = self.free.output()[0];
        for ((c, r), m) in self
            .corrected
            .iter_mut()
            .zip(resid)
            .zip(&self.start_mismatch)
        {
            *c = r + m * free;
        }
        self.fit.push(t, &self.corrected);
        self.torque_fit.push(t, tau);
    }

    /// Ends the warm-up: the cutoff that minimises noise term + lag term
    /// ([`lag_aware_cutoff`]) for the nominal inertia `m_n` (one per joint). Returns it.
    pub fn finish(&mut self, m_n: &[f64]) -> f64 {
        if self.finished {
            return self.cutoff_hz;
        }
        self.finished = true;
        let noise = self.torque_noise.sigma();
        let share2 = MODEL_ERROR_SHARE * MODEL_ERROR_SHARE;
        let rate =
            (self.fit.rate_energy(noise) - share2 * self.torque_fit.rate_energy(noise)).max(0.0);
        let inertia2: f64 = m_n.iter().map(|m| m * m).sum();
        self.rate_ratio = if inertia2 > 0.0 {
            rate / (SIGNAL_RATE_PRIOR * inertia2)
        } else {
            0.0
        };
        let (hz, _) = lag_aware_cutoff(self.noise.sigma_max(), self.mean_step(), self.rate_ratio);
        self.cutoff_hz = hz;
        hz
    }

    /// The measured signal rate over the prior's (`rate_ratio` of [`lag_aware_cutoff`]; 0 until
    /// [`finish`](Self::finish)).
    pub fn rate_ratio(&self) -> f64 {
        self.rate_ratio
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
    use crate::observer::noise::SIGNAL_RATE_PRIOR;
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
        assert!(!c.recording());
        assert_eq!(c.finish(&[1.0, 1.0]), 25.0);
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
            c.update(t, &[t.sin() + noise.sample(&mut rng)], &[0.0]);
            if c.take_chosen() {
                ends += 1;
                // a signal-free residual: the lag term adds nothing
                c.finish(&[1.0]);
            }
            assert_eq!(c.choosing(), k + 1 < w);
        }
        assert_eq!(ends, 1, "the end of the warm-up is seen once");
        let expect = default_cutoff(c.sigma_max(), 1e-3).0;
        assert!((c.mean_step() - 1e-3).abs() < 1e-15);
        assert_eq!(c.cutoff_hz(), expect);
        assert!((c.cutoff_hz() - 10.0).abs() < 1.5, "{}", c.cutoff_hz());
    }

    /// The lag term: a residual that changes fast raises the cutoff by the rule's fifth root; a
    /// residual that is only the torque's white noise (the same noise on τ) leaves the
    /// noise-only cutoff.
    #[test]
    fn a_fast_residual_widens_the_filter_and_noise_does_not() {
        let mut rng = StdRng::seed_from_u64(9);
        let vel = Normal::new(0.0, 1e-2).unwrap();
        let torque = Normal::new(0.0, 0.05).unwrap();
        let w = 200;
        let run = |rate: f64, rng: &mut StdRng| {
            let mut c = BandwidthChooser::new(2, None, FilterOrder::Second, w);
            for k in 0..w {
                let t = k as f64 * 1e-3;
                let tau = [torque.sample(rng), torque.sample(rng)];
                c.update(t, &[vel.sample(rng), vel.sample(rng)], &tau);
                // a ramp at `rate` N m/s on joint 0 plus the torque's noise
                // the torque answers the residual (a contact force the joints hold)
                let r = [rate * t + tau[0], tau[1]];
                c.record_residual(t, &r, &r);
                if c.take_chosen() {
                    return (c.finish(&[0.5, 0.5]), c.rate_ratio(), c.sigma_max());
                }
            }
            unreachable!("the warm-up ends")
        };
        let (quiet, ratio, sigma) = run(0.0, &mut rng);
        assert_eq!(ratio, 0.0, "noise alone is no signal");
        assert_eq!(quiet, default_cutoff(sigma, 1e-3).0);
        let (fast, ratio, sigma) = run(50.0, &mut rng);
        let prior = SIGNAL_RATE_PRIOR * 0.5;
        // measured: (1 − share²)·50² less the noise allowance, within a few per cent
        let expect = (1.0 - MODEL_ERROR_SHARE * MODEL_ERROR_SHARE) * 2500.0;
        assert!((ratio * prior / expect - 1.0).abs() < 0.05, "{ratio}");
        let expect = default_cutoff(sigma, 1e-3).0 * (1.0 + ratio).powf(0.2);
        assert!(
            (fast - expect.min(MAX_CUTOFF_HZ)).abs() < 1e-9,
            "{fast} vs {expect}"
        );
        assert!(fast > 2.0 * quiet, "{fast} vs {quiet}");
    }

    /// A residual that changes ten times slower than the torques (model error riding on the
    /// motion) adds no lag cost: the cutoff stays the noise-only one.
    #[test]
    fn model_error_riding_on_the_motion_is_not_a_signal() {
        let w = 200;
        let mut c = BandwidthChooser::new(1, None, FilterOrder::Second, w);
        for k in 0..w {
            let t = k as f64 * 1e-3;
            let noise = 1e-3 * ((k * 7919 % 1000) as f64 / 500.0 - 1.0);
            c.update(t, &[noise], &[30.0 * t]);
            c.record_residual(t, &[3.0 * t], &[30.0 * t]);
        }
        assert!(c.take_chosen());
        let hz = c.finish(&[1.0]);
        assert_eq!(c.rate_ratio(), 0.0);
        assert_eq!(hz, default_cutoff(c.sigma_max(), 1e-3).0);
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
