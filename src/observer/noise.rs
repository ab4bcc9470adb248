//! Online estimate of the white noise on a sampled signal, and the cutoff rule built on it.
//!
//! Entry points: [`NoiseEstimator`] (push samples, read σ per channel) and [`default_cutoff`]
//! (σ of the measured joint velocity → the observers' low-pass).
//!
//! # How the noise is measured
//! From the signal itself, causally. Each new sample `x_k` at time `t_k` gives the residual of
//! extrapolating it from the quadratic through the three previous samples, at their actual times:
//!
//! ```text
//! r_k = x_k − Σ_{i=1..3} L_i(t_k)·x_{k−i},    L_i the Lagrange basis of t_{k−1}, t_{k−2}, t_{k−3}
//! ```
//!
//! which is exactly zero for any quadratic in time, whatever the steps, so the signal's own motion
//! hardly enters: on a smooth signal `r_k ≈ h³·x'''`, 1e-9 for a 1 rad/s sine of amplitude 1 at
//! 1 kHz. On uniform steps `L = (3, −3, 1)` and `r_k` is the third difference
//! `x_k − 3·x_{k−1} + 3·x_{k−2} − x_{k−3}`. For white noise of standard deviation σ, `r_k` is
//! Gaussian with standard deviation `σ·√(1 + Σ L_i²)` (√20 on uniform steps), so each residual is
//! divided by that gain before it enters the median. A short stencil was chosen over a wider
//! local polynomial fit because every outlier spoils as many residuals as the stencil has taps:
//! four here.
//!
//! The scale is the running **median** of the normalised `|r_k|` over the last `window`
//! residuals, divided by `Φ⁻¹(3/4)` (the median of `|N(0, 1)|` is `Φ⁻¹(3/4) ≈ 0.6745`): a sample
//! far off (a glitch, a dropped encoder count) moves it by one rank, not by its size. The median
//! is kept exact with a sorted copy of the window, updated by one removal and one insertion per
//! sample into preallocated buffers.
//!
//! # Non-uniform steps (issue 14, fault 1)
//! Logs from other engines jitter (±0.3 ms around 1 ms, rows dropped). The uniform third
//! difference is then no longer exact for a quadratic: its error is of order `ẋ·δt` (the
//! signal's rate times the timing error), which reads an acceleration of 1 rad/s² as 1e-4 rad/s
//! of "noise" on a noise-free velocity and cuts the bandwidth from 80 Hz to below 20 Hz. With
//! the actual times ([`NoiseEstimator::push_at`]) the extrapolation stays exact for quadratics,
//! and a dropped row only widens one stencil.
//!
//! # Limitations
//! - Correlated (coloured) noise is underestimated: the stencil sees only its high-frequency part.
//! - A signal quantised more coarsely than its noise gives residuals that are mostly exactly 0,
//!   hence σ = 0: the honest answer for noise below the resolution.
//! - Non-finite samples spoil the next three residuals; non-finite residuals are skipped.

/// Taps of the third difference (the residual on uniform steps), oldest sample first.
#[cfg(test)]
const STENCIL: [f64; 4] = [-1.0, 3.0, -3.0, 1.0];

/// Samples per residual: the new one and the three it is extrapolated from.
const TAPS: usize = 4;

/// `√(Σ c²)` of [`STENCIL`]: the residual's standard deviation per unit of white-noise σ.
#[cfg(test)]
const STENCIL_NORM: f64 = 4.472_135_954_999_579; // √20

/// `Φ⁻¹(3/4)`: the median of `|N(0, 1)|`.
const MEDIAN_ABS_NORMAL: f64 = 0.674_489_750_196_081_7;

/// Default number of residuals in the running median (about 1 s at 1 kHz).
pub const DEFAULT_WINDOW: usize = 1024;

/// Running, outlier-robust estimate of white noise on each channel of a sampled signal.
///
/// # Example
/// ```
/// use sensorless::observer::noise::NoiseEstimator;
/// let mut est = NoiseEstimator::new(1);
/// // A clean parabola: the third difference annihilates it, so no noise is seen.
/// for k in 0..100 {
///     let t = k as f64 * 1e-3;
///     est.push(&[1.0 + 2.0 * t - 3.0 * t * t]);
/// }
/// assert!(est.sigma()[0] < 1e-9);
/// ```
#[derive(Debug, Clone)]
pub struct NoiseEstimator {
    channels: usize,
    window: usize,
    /// Last [`TAPS`] samples per channel, channel-major ring (`samples_seen` tells the
    /// position).
    history: Vec<f64>,
    /// Their times (shared by the channels), same ring positions.
    times: [f64; TAPS],
    samples_seen: u64,
    /// `|r|` per channel in arrival order, channel-major ring of `window` entries each.
    ring: Vec<f64>,
    /// The same values, sorted, per channel (first `len[c]` entries of each block).
    sorted: Vec<f64>,
    /// Number of residuals held per channel (≤ window).
    len: Vec<usize>,
    /// Next write position in each channel's ring.
    head: Vec<usize>,
    sigma: Vec<f64>,
}

impl NoiseEstimator {
    /// An estimator for `channels` signals with the default window ([`DEFAULT_WINDOW`] residuals).
    pub fn new(channels: usize) -> Self {
        Self::with_window(channels, DEFAULT_WINDOW)
    }

    /// An estimator whose median runs over the last `window` residuals (at least 1).
    ///
    /// A longer window is steadier and slower to follow a change of noise: on white noise the
    /// relative spread of the estimate is about `1.4/√window` (measured over 300 seeds: 4.5 % at
    /// the default 1024), a little more than the `1.17/√n` of a median of independent values
    /// because neighbouring residuals share samples.
    pub fn with_window(channels: usize, window: usize) -> Self {
        let window = window.max(1);
        Self {
            channels,
            window,
            history: vec![0.0; channels * TAPS],
            times: [0.0; TAPS],
            samples_seen: 0,
            ring: vec![0.0; channels * window],
            sorted: vec![0.0; channels * window],
            len: vec![0; channels],
            head: vec![0; channels],
            sigma: vec![0.0; channels],
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of residuals in the running median.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Number of samples pushed so far.
    pub fn samples_seen(&self) -> u64 {
        self.samples_seen
    }

    /// Number of residuals behind each channel's estimate (0 until the fourth sample).
    pub fn residuals(&self) -> &[usize] {
        &self.len
    }

    /// Adds one sample per channel, one step after the previous one (uniform steps: the
    /// residual is the third difference). Allocates nothing.
    pub fn push(&mut self, x: &[f64]) {
        self.push_at(self.samples_seen as f64, x);
    }

    /// Adds one sample per channel taken at time `t` (increasing; any unit, any spacing): the
    /// residual extrapolates it from the quadratic through the three previous samples at their
    /// own times (module docs). Allocates nothing.
    pub fn push_at(&mut self, t: f64, x: &[f64]) {
        debug_assert_eq!(
            x.len(),
            self.channels,
            "NoiseEstimator::push: channel count"
        );
        let slot = (self.samples_seen % TAPS as u64) as usize;
        self.samples_seen += 1;
        self.times[slot] = t;
        let full = self.samples_seen >= TAPS as u64;
        // Lagrange weights at t of the three previous samples (newest first), and the
        // residual's noise gain √(1 + Σ L²)
        let prev = [(slot + 3) % TAPS, (slot + 2) % TAPS, (slot + 1) % TAPS];
        let mut weights = [0.0; 3];
        let mut gain = 1.0;
        if full {
            let tp = prev.map(|s| self.times[s]);
            for i in 0..3 {
                let (a, b) = ((i + 1) % 3, (i + 2) % 3);
                weights[i] = (t - tp[a]) * (t - tp[b]) / ((tp[i] - tp[a]) * (tp[i] - tp[b]));
            }
            gain = (1.0 + weights.iter().map(|w| w * w).sum::<f64>()).sqrt();
        }
        let norm = 1.0 / (MEDIAN_ABS_NORMAL * gain);
        for (c, &xc) in x.iter().enumerate() {
            let hist = &mut self.history[c * TAPS..(c + 1) * TAPS];
            hist[slot] = xc;
            if !full {
                continue;
            }
            let predicted: f64 = (0..3).map(|i| weights[i] * hist[prev[i]]).sum();
            let r = ((xc - predicted) * norm).abs();
            if !r.is_finite() {
                continue;
            }
            self.insert(c, r);
            let n = self.len[c];
            let s = &self.sorted[c * self.window..c * self.window + n];
            self.sigma[c] = if n % 2 == 1 {
                s[n / 2]
            } else {
                0.5 * (s[n / 2 - 1] + s[n / 2])
            };
        }
    }

    /// Puts `r` into channel `c`'s window, dropping the oldest value once the window is full.
    fn insert(&mut self, c: usize, r: f64) {
        let w = self.window;
        let ring = &mut self.ring[c * w..(c + 1) * w];
        let sorted = &mut self.sorted[c * w..(c + 1) * w];
        let mut n = self.len[c];
        if n == w {
            let old = ring[self.head[c]];
            // Any entry equal to `old` will do: equal values are interchangeable.
            let i = sorted[..n].partition_point(|v| v.total_cmp(&old).is_lt());
            sorted.copy_within(i + 1..n, i);
            n -= 1;
        }
        let j = sorted[..n].partition_point(|v| v.total_cmp(&r).is_lt());
        sorted.copy_within(j..n, j + 1);
        sorted[j] = r;
        ring[self.head[c]] = r;
        self.head[c] = (self.head[c] + 1) % w;
        self.len[c] = n + 1;
    }

    /// The noise standard deviation per channel, in the signal's units (0 until the fourth
    /// sample).
    pub fn sigma(&self) -> &[f64] {
        &self.sigma
    }

    /// The largest per-channel noise (0 with no channel): the one that limits a shared cutoff.
    pub fn sigma_max(&self) -> f64 {
        self.sigma.iter().copied().fold(0.0, f64::max)
    }

    /// Forgets every sample, keeping the buffers.
    pub fn reset(&mut self) {
        self.samples_seen = 0;
        self.len.fill(0);
        self.head.fill(0);
        self.sigma.fill(0.0);
    }
}

/// The cutoff (Hz) where [`default_cutoff`] puts a second-order filter for a velocity noise of
/// 1e-3 rad/s sampled every 1 ms (design.md's measured optimum: ≈ 4.6 % error there).
const CALIBRATION_HZ: f64 = 10.0;
/// `σ²·dt` at the calibration point, rad²/s.
const CALIBRATION_SIGMA2_DT: f64 = 1e-9;
/// Lower clamp, Hz: below it the filter lag (error ≈ ω/g) ruins even slow contact forces.
pub const MIN_CUTOFF_HZ: f64 = 2.0;
/// Upper clamp, Hz: there the lag of the second-order filter is 0.4 % on 1 rad/s forces (at
/// 1 kHz, g·h = 0.5: still well inside the exact discretisation), while model
/// errors and unmodelled dynamics would pass the filter unattenuated.
pub const MAX_CUTOFF_HZ: f64 = 80.0;

/// The observers' default low-pass for a measured-velocity noise `sigma_v` (rad/s or m/s) at a
/// sampling step `dt` (s): returns `(cutoff in Hz, order)`.
///
/// Rule: a second-order binomial filter with
///
/// ```text
/// f = 10 Hz · (σ_v²·dt / 1e-9 rad²/s)^(−1/5),   clamped to [2 Hz, 80 Hz]
/// ```
///
/// (g = 2π·f ≈ 62.8 rad/s at the calibration point σ_v = 1e-3 rad/s, dt = 1 ms).
///
/// Why this shape: the estimate's error from the filter lag falls as `1/g` (≈ ω/g on a force of
/// frequency ω), while the velocity noise that `s·Q` passes grows with the bandwidth: white noise of
/// density `σ²·dt` through `s·g²/(s+g)²` has a standard deviation `∝ √(σ²·dt·g³)`. Minimising
/// `A/g + B·√(σ²·dt)·g^{3/2}` gives `g ∝ (σ²·dt)^{−1/5}`. The constant comes from design.md's
/// measurements: with 1e-3 rad/s of velocity noise at 1 kHz, a second-order filter near 10 Hz was
/// best. The second order is chosen because at the same lag it rolls the noise off faster than the
/// first (4.6 % against 9 % for the best first-order filter in those measurements).
///
/// A zero noise (or zero step) gives the 80 Hz cap; a non-finite input gives the cap too, a
/// choice the caller should avoid by passing a real measurement.
pub fn default_cutoff(sigma_v: f64, dt: f64) -> (f64, super::filter::FilterOrder) {
    let x = sigma_v * sigma_v * dt.abs() / CALIBRATION_SIGMA2_DT;
    let hz = if x > 0.0 && x.is_finite() {
        (CALIBRATION_HZ * x.powf(-0.2)).clamp(MIN_CUTOFF_HZ, MAX_CUTOFF_HZ)
    } else if x.is_infinite() {
        MIN_CUTOFF_HZ
    } else {
        MAX_CUTOFF_HZ
    };
    (hz, super::filter::FilterOrder::Second)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observer::filter::FilterOrder;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn sine(t: f64) -> f64 {
        (1.0 * t).sin()
    }

    #[test]
    fn stencil_constants() {
        let sum_sq: f64 = STENCIL.iter().map(|c| c * c).sum();
        assert!((STENCIL_NORM - sum_sq.sqrt()).abs() < 1e-15);
        // The stencil annihilates 1, t, t² (its moments of order 0..2 vanish), not t³.
        for p in 0..3 {
            let m: f64 = (0..4).map(|i| STENCIL[i] * (i as f64).powi(p)).sum();
            assert_eq!(m, 0.0, "moment {p}");
        }
        let m3: f64 = (0..4).map(|i| STENCIL[i] * (i as f64).powi(3)).sum();
        // Σ c_i·i³ = 6 = 3!: on a cubic the residual is exactly h³·x'''.
        assert_eq!(m3, 6.0);
    }

    #[test]
    fn clean_sine_shows_no_noise() {
        let mut est = NoiseEstimator::new(1);
        for k in 0..5000 {
            est.push(&[sine(k as f64 * 1e-3)]);
        }
        assert!(est.sigma()[0] < 1e-6, "{}", est.sigma()[0]);
        // And the residual is what h³·x''' predicts, not just small: |r| ≤ h³ → σ̂ ≤ h³/(√20·0.67).
        assert!(est.sigma()[0] < 1e-9 / (20f64.sqrt() * MEDIAN_ABS_NORMAL) * 1.01);
    }

    #[test]
    fn white_noise_on_a_sine_is_measured_within_15_percent() {
        let mut rng = StdRng::seed_from_u64(7);
        for &sigma in &[1e-4, 1e-3, 3e-2] {
            let noise = Normal::new(0.0, sigma).unwrap();
            // Two channels with different noise, moving differently: independent estimates.
            let mut est = NoiseEstimator::new(2);
            for k in 0..4000 {
                let t = k as f64 * 1e-3;
                let x = [
                    sine(t) + noise.sample(&mut rng),
                    2.0 * (3.0 * t).cos() + 0.1 * noise.sample(&mut rng),
                ];
                est.push(&x);
            }
            let s = est.sigma();
            assert!((s[0] / sigma - 1.0).abs() < 0.15, "σ = {sigma}: {}", s[0]);
            assert!(
                (s[1] / (0.1 * sigma) - 1.0).abs() < 0.15,
                "σ = {sigma}: {}",
                s[1]
            );
            assert_eq!(est.sigma_max(), s[0]);
        }
    }

    #[test]
    fn outliers_barely_move_the_estimate() {
        // 1 % of the samples are glitches 1000 σ off: a root-mean-square estimate would read
        // ≈ √(1 + 0.01·1000²) σ ≈ 100 σ; the median of |r| moves by a few per cent (each glitch
        // spoils 4 residuals, 4 % in all, which moves the median to the 52nd percentile of the
        // clean ones: +5 %).
        let sigma = 1e-3;
        let mut rng = StdRng::seed_from_u64(11);
        let noise = Normal::new(0.0, sigma).unwrap();
        let mut est = NoiseEstimator::new(1);
        for k in 0..4000 {
            let t = k as f64 * 1e-3;
            let glitch = if k % 100 == 37 { 1000.0 * sigma } else { 0.0 };
            est.push(&[sine(t) + noise.sample(&mut rng) + glitch]);
        }
        let ratio = est.sigma()[0] / sigma;
        assert!((0.9..1.2).contains(&ratio), "{ratio}");
    }

    #[test]
    fn the_window_forgets_old_noise() {
        let mut rng = StdRng::seed_from_u64(3);
        let loud = Normal::new(0.0, 1e-2).unwrap();
        let quiet = Normal::new(0.0, 1e-4).unwrap();
        let mut est = NoiseEstimator::with_window(1, 500);
        for k in 0..2000 {
            est.push(&[loud.sample(&mut rng) + k as f64 * 1e-3]);
        }
        assert!((est.sigma()[0] / 1e-2 - 1.0).abs() < 0.2);
        for k in 0..2000 {
            est.push(&[quiet.sample(&mut rng) + k as f64 * 1e-3]);
        }
        assert!(
            (est.sigma()[0] / 1e-4 - 1.0).abs() < 0.2,
            "{}",
            est.sigma()[0]
        );
        assert_eq!(est.residuals(), &[500]);
    }

    #[test]
    fn running_median_equals_a_sorted_copy() {
        // The incremental sorted window against a brute-force median of the same residuals.
        let mut rng = StdRng::seed_from_u64(5);
        let n = Normal::new(0.0, 1.0).unwrap();
        let w = 37;
        let mut est = NoiseEstimator::with_window(1, w);
        let xs: Vec<f64> = (0..300).map(|_| n.sample(&mut rng)).collect();
        let mut residuals = Vec::new();
        for (k, &x) in xs.iter().enumerate() {
            est.push(&[x]);
            if k >= 3 {
                residuals.push((x - 3.0 * xs[k - 1] + 3.0 * xs[k - 2] - xs[k - 3]).abs());
                let start = residuals.len().saturating_sub(w);
                let mut win = residuals[start..].to_vec();
                win.sort_by(f64::total_cmp);
                let m = win.len();
                let median = if m % 2 == 1 {
                    win[m / 2]
                } else {
                    0.5 * (win[m / 2 - 1] + win[m / 2])
                };
                let expect = median / (20f64.sqrt() * MEDIAN_ABS_NORMAL);
                assert!((est.sigma()[0] - expect).abs() <= 1e-12 * expect, "k = {k}");
            } else {
                assert_eq!(est.sigma()[0], 0.0);
            }
        }
    }

    #[test]
    fn non_finite_samples_are_skipped_and_reset_forgets() {
        let mut est = NoiseEstimator::with_window(1, 8);
        for k in 0..20 {
            let x = if k == 10 { f64::NAN } else { (k % 2) as f64 };
            est.push(&[x]);
        }
        assert!(est.sigma()[0].is_finite());
        est.reset();
        assert_eq!(est.sigma(), &[0.0]);
        assert_eq!(est.samples_seen(), 0);
        assert_eq!(NoiseEstimator::new(0).sigma_max(), 0.0);
    }

    #[test]
    fn cutoff_rule_at_the_calibration_points() {
        // σ = 1e-3 rad/s at 1 kHz: 10 Hz, second order.
        let (hz, order) = default_cutoff(1e-3, 1e-3);
        assert!((hz - 10.0).abs() < 1e-12, "{hz}");
        assert_eq!(order, FilterOrder::Second);
        // g ≈ 62.8 rad/s there, as design.md's rule states it.
        assert!((2.0 * std::f64::consts::PI * hz - 62.8).abs() < 0.05);
        // Ten times less noise: (1e-2)^(−1/5) = 10^(0.4) → 25.12 Hz.
        let (hz, _) = default_cutoff(1e-4, 1e-3);
        assert!((hz - 10.0 * 10f64.powf(0.4)).abs() < 1e-9, "{hz}");
        // Only σ²·dt matters: 4× the noise variance at ¼ the step is the same point.
        assert!((default_cutoff(2e-3, 0.25e-3).0 - 10.0).abs() < 1e-12);
        // Ten times more noise: 10^(−0.4)·10 = 3.98 Hz.
        let (hz, _) = default_cutoff(1e-2, 1e-3);
        assert!((hz - 10.0 * 10f64.powf(-0.4)).abs() < 1e-9, "{hz}");
        // Clamps: very clean data gets the 80 Hz cap, very noisy data the 2 Hz floor.
        assert_eq!(default_cutoff(1e-6, 1e-3).0, MAX_CUTOFF_HZ);
        assert_eq!(default_cutoff(0.0, 1e-3).0, MAX_CUTOFF_HZ);
        assert_eq!(default_cutoff(1.0, 1e-3).0, MIN_CUTOFF_HZ);
        assert_eq!(default_cutoff(f64::INFINITY, 1e-3).0, MIN_CUTOFF_HZ);
        assert_eq!(default_cutoff(f64::NAN, 1e-3).0, MAX_CUTOFF_HZ);
    }

    #[test]
    fn measured_noise_feeds_the_rule() {
        // End to end: a 1 kHz velocity with 1e-3 rad/s of noise lands near the 10 Hz point
        // (σ within 15 % moves the cutoff by at most 15 %^(2/5) ≈ 6 %).
        let mut rng = StdRng::seed_from_u64(21);
        let noise = Normal::new(0.0, 1e-3).unwrap();
        let mut est = NoiseEstimator::new(1);
        for k in 0..3000 {
            est.push(&[(k as f64 * 1e-3).cos() + noise.sample(&mut rng)]);
        }
        let (hz, _) = default_cutoff(est.sigma_max(), 1e-3);
        assert!((hz - 10.0).abs() < 0.7, "{hz}");
    }

    /// Sample times jittered ±0.3 ms around 1 ms with 1 % of rows dropped (issue 14, fault 1):
    /// at the actual times a smooth signal still shows no noise and white noise is measured
    /// within 15 %; the uniform stencil reads the timing error as noise.
    #[test]
    fn jittered_steps_are_not_read_as_noise() {
        let mut rng = StdRng::seed_from_u64(17);
        let jitter = rand_distr::Uniform::new(-0.3e-3, 0.3e-3).unwrap();
        let times: Vec<f64> = (0..5000)
            .filter(|k| k % 100 != 50)
            .map(|k| k as f64 * 1e-3 + jitter.sample(&mut rng))
            .collect();
        // a velocity with accelerations of a few rad/s²
        let v = |t: f64| 2.0 * (1.5 * t).sin() + 0.5 * (4.0 * t).cos();
        let (mut actual, mut uniform) = (NoiseEstimator::new(1), NoiseEstimator::new(1));
        for &t in &times {
            actual.push_at(t, &[v(t)]);
            uniform.push(&[v(t)]);
        }
        assert!(actual.sigma()[0] < 1e-7, "{}", actual.sigma()[0]);
        assert!(uniform.sigma()[0] > 1e-4, "{}", uniform.sigma()[0]);
        let noise = Normal::new(0.0, 1e-3).unwrap();
        let mut est = NoiseEstimator::new(1);
        for &t in &times {
            est.push_at(t, &[v(t) + noise.sample(&mut rng)]);
        }
        assert!(
            (est.sigma()[0] / 1e-3 - 1.0).abs() < 0.15,
            "{}",
            est.sigma()[0]
        );
    }
}
