//! Unity-gain low-pass filters Q(s) for the observers, discretised exactly.
//!
//! Entry point: [`LowPass`], a bank of identical filters, one per channel, of order
//! [`FilterOrder::First`] (`Q = g/(s+g)`) or [`FilterOrder::Second`] (the binomial
//! `Q = (g/(s+g))²`, realised as two first-order stages in cascade).
//!
//! # Why exact discretisation
//! The disturbance observer integrates a zero-order-held torque (design.md, step 2). A bilinear
//! or Euler map of Q would add an error of order `g·h` to every tick and make the result depend on
//! the step. Here the state transition over a step `h` is the matrix exponential of the continuous
//! filter, evaluated in closed form, so for an input that really is held constant
//! ([`LowPass::step_zoh`]) or really is linear between samples ([`LowPass::step_foh`]) the discrete
//! states equal the continuous ones at every sample instant, whatever the (possibly varying) step.
//!
//! # Closed forms
//! With `a = e^{-gh}` and `τ = g·h`, for stage states `y1` (first stage) and `y2` (second stage),
//! input `x0` at the start of the step and `d = x1 − x0` its change over the step (0 for ZOH):
//!
//! ```text
//! y1' = a·y1 + (1 − a)·x0 + r1·d,                 r1 = 1 − (1 − a)/τ
//! y2' = a·y2 + τ·a·y1 + (1 − a − τ·a)·x0 + r2·d,  r2 = 1 − 2/τ + (2/τ + 1)·a
//! ```
//!
//! `1 − a − τ·a` is the unit-step response of `(g/(s+g))²` after `h`, `τ·a` the response of `y2`
//! to a unit initial `y1`, and `r1`, `r2` the responses at `h` of the two stages to the ramp
//! `t/h`. The coefficients cancel catastrophically for small `τ` (`r2` loses `τ³` digits), so
//! below `τ = 1` they are summed from their Taylor series instead (see [`Coefficients`]).

use thiserror::Error;

/// Order of the binomial low-pass `Q(s) = (g/(s+g))^k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterOrder {
    /// `Q(s) = g/(s+g)`.
    First,
    /// `Q(s) = (g/(s+g))²`, two first-order stages in cascade (binomial, no overshoot).
    Second,
}

impl FilterOrder {
    /// The order from its number (`1` or `2`, as `--filter-order` takes it); `None` otherwise.
    pub fn from_number(n: u32) -> Option<Self> {
        match n {
            1 => Some(Self::First),
            2 => Some(Self::Second),
            _ => None,
        }
    }

    /// The order as a number: 1 or 2.
    pub fn number(self) -> u32 {
        match self {
            Self::First => 1,
            Self::Second => 2,
        }
    }
}

/// A cutoff frequency that is not a positive finite number of Hz.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("low-pass cutoff must be a positive finite frequency in Hz, got {hz}")]
pub struct InvalidCutoff {
    /// The value given, in Hz.
    pub hz: f64,
}

/// Discrete-time coefficients of one step `h` at cutoff `g` (see the module docs).
///
/// Kept public so that other exact discretisations (e.g. the momentum observer's integrator)
/// can reuse the same numerically careful closed forms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    /// `e^{-gh}`: decay of each stage's own state.
    pub a: f64,
    /// `1 − a`: first stage, held input.
    pub b1: f64,
    /// `τ·a`: coupling of the first stage's state into the second stage.
    pub c2: f64,
    /// `1 − a − τ·a`: second stage, held input.
    pub b2: f64,
    /// `1 − (1 − a)/τ`: first stage, ramp part (per unit change of the input over the step).
    pub r1: f64,
    /// `1 − 2/τ + (2/τ + 1)·a`: second stage, ramp part.
    pub r2: f64,
}

impl Coefficients {
    /// Below this `τ = g·h` the coefficients come from their Taylor series: the direct formula of
    /// `r2` cancels terms of size `2/τ` to a result of size `τ²/6`, a relative error of about
    /// `12·ε/τ³` (1e-9 already at τ = 0.01); at τ = 1 the cancellation costs only ~20 ε.
    const SERIES_BELOW: f64 = 1.0;

    /// Coefficients of a step of `tau = g·h` (dimensionless, ≥ 0).
    pub fn new(tau: f64) -> Self {
        let a = (-tau).exp();
        // expm1 keeps 1 − a accurate for every τ.
        let b1 = -(-tau).exp_m1();
        let c2 = tau * a;
        if tau < Self::SERIES_BELOW {
            // With p_n = (−τ)^n / n!:
            //   b2 = Σ_{n≥2} (n−1)·p_n
            //   r1 = Σ_{n≥1} −p_n/(n+1)
            //   r2 = Σ_{n≥2} (n−1)·p_n/(n+1)
            // Alternating with terms ≤ 1/n! for τ < 1: 24 terms leave < 1e-23.
            let mut p = 1.0;
            let (mut b2, mut r1, mut r2) = (0.0, 0.0, 0.0);
            for n in 1..=24 {
                let nf = n as f64;
                p *= -tau / nf;
                r1 -= p / (nf + 1.0);
                b2 += (nf - 1.0) * p;
                r2 += (nf - 1.0) * p / (nf + 1.0);
            }
            Self {
                a,
                b1,
                c2,
                b2,
                r1,
                r2,
            }
        } else {
            Self {
                a,
                b1,
                c2,
                b2: b1 - c2,
                r1: 1.0 - b1 / tau,
                r2: 1.0 - 2.0 / tau + (2.0 / tau + 1.0) * a,
            }
        }
    }
}

/// A bank of identical unity-gain low-pass filters, one per channel, with exact discretisation.
///
/// The channels are independent; their count is free (a flattened matrix works as well as a
/// joint vector). All buffers are sized in [`LowPass::new`]: stepping and reading allocate
/// nothing.
///
/// # Example
/// ```
/// use sensorless::observer::filter::{FilterOrder, LowPass};
/// let mut q = LowPass::new(1, 10.0, FilterOrder::First).unwrap();
/// let g = q.cutoff_rad_s();
/// // A unit step held for 50 ms, in steps of uneven length.
/// for h in [0.01, 0.015, 0.025] {
///     q.step_zoh(h, &[1.0]);
/// }
/// let exact = 1.0 - (-g * 0.05).exp();
/// assert!((q.output()[0] - exact).abs() < 1e-14);
/// ```
#[derive(Debug, Clone)]
pub struct LowPass {
    /// Cutoff `g` in rad/s.
    g: f64,
    order: FilterOrder,
    /// First-stage states (the output of a first-order filter).
    y1: Vec<f64>,
    /// Second-stage states (empty for a first-order filter).
    y2: Vec<f64>,
    /// Coefficients of the last two distinct steps `h` (the latest first), reused while `g` is
    /// unchanged. Two, not one: a log's times written in decimal give steps `t_k − t_(k−1)` that
    /// differ in their last bits, two values taking turns over a stretch of rows (UR5 60 s log
    /// of `simulate`: one entry missed on 39 414 of 60 000 steps, two on 16), and a miss costs
    /// an `exp`, an `expm1` and the 24-term series.
    cache: [Option<(f64, Coefficients)>; 2],
}

impl LowPass {
    /// A bank of `channels` filters with cutoff `cutoff_hz` (g = 2π·cutoff_hz rad/s), all states 0.
    ///
    /// # Errors
    /// [`InvalidCutoff`] when `cutoff_hz` is not a positive finite number.
    pub fn new(channels: usize, cutoff_hz: f64, order: FilterOrder) -> Result<Self, InvalidCutoff> {
        let g = Self::rad_s(cutoff_hz)?;
        let stage2 = match order {
            FilterOrder::First => 0,
            FilterOrder::Second => channels,
        };
        Ok(Self {
            g,
            order,
            y1: vec![0.0; channels],
            y2: vec![0.0; stage2],
            cache: [None; 2],
        })
    }

    fn rad_s(hz: f64) -> Result<f64, InvalidCutoff> {
        if hz.is_finite() && hz > 0.0 {
            Ok(2.0 * std::f64::consts::PI * hz)
        } else {
            Err(InvalidCutoff { hz })
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.y1.len()
    }

    /// The filter order.
    pub fn order(&self) -> FilterOrder {
        self.order
    }

    /// Cutoff in Hz.
    pub fn cutoff_hz(&self) -> f64 {
        self.g / (2.0 * std::f64::consts::PI)
    }

    /// Cutoff `g` in rad/s (the pole of each stage is at `s = −g`).
    pub fn cutoff_rad_s(&self) -> f64 {
        self.g
    }

    /// Changes the cutoff, keeping the states (so the output stays continuous).
    ///
    /// # Errors
    /// [`InvalidCutoff`] when `cutoff_hz` is not a positive finite number; the filter is unchanged.
    pub fn set_cutoff_hz(&mut self, cutoff_hz: f64) -> Result<(), InvalidCutoff> {
        self.g = Self::rad_s(cutoff_hz)?;
        self.cache = [None; 2];
        Ok(())
    }

    /// Sets every state to `x`: the steady state of a constant input `x` (output `x`, derivative 0).
    pub fn reset_to(&mut self, x: &[f64]) {
        debug_assert_eq!(x.len(), self.channels(), "LowPass::reset_to: channel count");
        self.y1.copy_from_slice(x);
        if !self.y2.is_empty() {
            self.y2.copy_from_slice(x);
        }
    }

    fn coefficients(&mut self, h: f64) -> Coefficients {
        match self.cache {
            [Some((hc, c)), _] if hc == h => c,
            [_, Some((hc, c))] if hc == h => {
                self.cache.swap(0, 1);
                c
            }
            _ => {
                let c = Coefficients::new(self.g * h);
                self.cache = [Some((h, c)), self.cache[0]];
                c
            }
        }
    }

    /// Advances the states by `h` seconds with the input held at `x` over the step (zero-order
    /// hold): exact for a zero-order-held torque.
    pub fn step_zoh(&mut self, h: f64, x: &[f64]) {
        debug_assert_eq!(x.len(), self.channels(), "LowPass::step_zoh: channel count");
        debug_assert!(h >= 0.0, "LowPass::step_zoh: negative step {h}");
        let c = self.coefficients(h);
        match self.order {
            FilterOrder::First => {
                for (y1, &x) in self.y1.iter_mut().zip(x) {
                    *y1 = c.a * *y1 + c.b1 * x;
                }
            }
            FilterOrder::Second => {
                for ((y1, y2), &x) in self.y1.iter_mut().zip(self.y2.iter_mut()).zip(x) {
                    // y2 first: it needs y1 at the start of the step.
                    *y2 = c.a * *y2 + c.c2 * *y1 + c.b2 * x;
                    *y1 = c.a * *y1 + c.b1 * x;
                }
            }
        }
    }

    /// Advances the states by `h` seconds with the input linear from `x_prev` (at the start of
    /// the step) to `x_next` (at its end): first-order hold, exact for a piecewise-linear input.
    pub fn step_foh(&mut self, h: f64, x_prev: &[f64], x_next: &[f64]) {
        debug_assert_eq!(
            x_prev.len(),
            self.channels(),
            "LowPass::step_foh: channel count"
        );
        debug_assert_eq!(
            x_next.len(),
            self.channels(),
            "LowPass::step_foh: channel count"
        );
        debug_assert!(h >= 0.0, "LowPass::step_foh: negative step {h}");
        let c = self.coefficients(h);
        match self.order {
            FilterOrder::First => {
                for ((y1, &x0), &x1) in self.y1.iter_mut().zip(x_prev).zip(x_next) {
                    *y1 = c.a * *y1 + c.b1 * x0 + c.r1 * (x1 - x0);
                }
            }
            FilterOrder::Second => foh_second(&c, &mut self.y1, &mut self.y2, x_prev, x_next),
        }
    }

    /// The filtered signal `Q[x]`, one value per channel.
    pub fn output(&self) -> &[f64] {
        match self.order {
            FilterOrder::First => &self.y1,
            FilterOrder::Second => &self.y2,
        }
    }

    /// The filtered derivative `(s·Q)[x]` at the current instant, into `out`.
    ///
    /// `s·g/(s+g) = g·(1 − g/(s+g))` gives `g·(x_now − y1)` for the first order, which needs the
    /// input at the current instant `x_now`; `s·(g/(s+g))² = g·Q1·(1 − Q1)` gives `g·(y1 − y2)` for
    /// the second order, which ignores `x_now`. No numeric derivative is taken.
    pub fn derivative_output_into(&self, x_now: &[f64], out: &mut [f64]) {
        debug_assert_eq!(
            out.len(),
            self.channels(),
            "LowPass::derivative_output_into: out"
        );
        let g = self.g;
        match self.order {
            FilterOrder::First => {
                debug_assert_eq!(x_now.len(), self.channels(), "LowPass: x_now");
                for ((o, &x), &y1) in out.iter_mut().zip(x_now).zip(&self.y1) {
                    *o = g * (x - y1);
                }
            }
            FilterOrder::Second => {
                for ((o, &y1), &y2) in out.iter_mut().zip(&self.y1).zip(&self.y2) {
                    *o = g * (y1 - y2);
                }
            }
        }
    }
}

/// The second-order first-order-hold step of [`LowPass::step_foh`] over every channel (the
/// observer estimator's regressor banks: hundreds of channels a tick).
///
/// On an x86-64 CPU with AVX2 (detected at run time) the loop is compiled for it: four channels
/// per instruction instead of two, each channel's arithmetic the same and in the same order
/// (no fused multiply–add), so the same states bit for bit.
fn foh_second(c: &Coefficients, y1: &mut [f64], y2: &mut [f64], x0: &[f64], x1: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked on the line above.
        unsafe { foh_second_avx2(c, y1, y2, x0, x1) };
        return;
    }
    foh_second_portable(c, y1, y2, x0, x1);
}

/// [`foh_second`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn foh_second_avx2(
    c: &Coefficients,
    y1: &mut [f64],
    y2: &mut [f64],
    x0: &[f64],
    x1: &[f64],
) {
    foh_second_portable(c, y1, y2, x0, x1);
}

/// [`foh_second`] for any CPU (inlined into [`foh_second_avx2`], which compiles it for AVX2).
#[inline(always)]
fn foh_second_portable(
    c: &Coefficients,
    y1: &mut [f64],
    y2: &mut [f64],
    x_prev: &[f64],
    x_next: &[f64],
) {
    let states = y1.iter_mut().zip(y2.iter_mut());
    for ((y1, y2), (&x0, &x1)) in states.zip(x_prev.iter().zip(x_next)) {
        let d = x1 - x0;
        *y2 = c.a * *y2 + c.c2 * *y1 + c.b2 * x0 + c.r2 * d;
        *y1 = c.a * *y1 + c.b1 * x0 + c.r1 * d;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    /// The second-order FOH step gives the portable build's states bit for bit on the AVX2 path
    /// (where the CPU has it), over channel counts around the vector widths.
    #[test]
    fn foh_step_of_both_builds_is_the_same() {
        let c = Coefficients::new(0.3);
        for len in 0..19 {
            let v = |k: usize, s: f64| {
                (0..len)
                    .map(|i| (s * (i + k) as f64).sin())
                    .collect::<Vec<_>>()
            };
            let (x0, x1) = (v(0, 0.7), v(3, 1.3));
            let (mut a1, mut a2) = (v(1, 0.4), v(2, 0.9));
            let (mut b1, mut b2) = (a1.clone(), a2.clone());
            foh_second(&c, &mut a1, &mut a2, &x0, &x1);
            foh_second_portable(&c, &mut b1, &mut b2, &x0, &x1);
            assert_eq!((a1, a2), (b1, b2), "{len} channels");
        }
    }

    /// The coefficient cache gives each step the coefficients of its own `h`: steps taking turns
    /// among four lengths (the cache holds two) leave the states bit for bit where a bank that
    /// computes every step's coefficients afresh leaves them, both orders, both holds.
    #[test]
    fn cached_coefficients_are_those_of_each_step() {
        for order in [FilterOrder::First, FilterOrder::Second] {
            let mut cached = LowPass::new(2, 40.0, order).unwrap();
            let mut fresh = cached.clone();
            let hs = [1e-3, 1e-3 + 2.2e-18, 1e-3 - 4.4e-19, 2e-3];
            for k in 0..40usize {
                let h = hs[(k * k + k / 3) % hs.len()];
                let (x0, x1) = ([(k as f64).sin(), 0.5], [(k as f64 + 1.0).sin(), -0.25]);
                // a cutoff set again empties the cache
                fresh.set_cutoff_hz(40.0).unwrap();
                if k % 2 == 0 {
                    cached.step_zoh(h, &x0);
                    fresh.step_zoh(h, &x0);
                } else {
                    cached.step_foh(h, &x0, &x1);
                    fresh.step_foh(h, &x0, &x1);
                }
                assert_eq!(cached.y1, fresh.y1, "step {k}");
                assert_eq!(cached.y2, fresh.y2, "step {k}");
            }
        }
    }

    #[test]
    fn coefficients_series_and_direct_forms_agree_at_the_switch() {
        // Both branches are exact mathematically; near τ = 1 neither cancels badly, so they must
        // agree to a few ulps. The direct form evaluated just below the switch is the reference.
        let tau = 0.999_999;
        let s = Coefficients::new(tau);
        let a = (-tau).exp();
        let b1 = 1.0 - a;
        assert!(close(s.b2, b1 - tau * a, 1e-15));
        assert!(close(s.r1, 1.0 - b1 / tau, 1e-15));
        assert!(close(s.r2, 1.0 - 2.0 / tau + (2.0 / tau + 1.0) * a, 1e-14));
    }

    #[test]
    fn small_step_coefficients_match_leading_taylor_terms() {
        // Independent check of the series: leading terms derived by hand from e^{-τ},
        // b2 = τ²/2 − τ³/3 + τ⁴/8, r1 = τ/2 − τ²/6 + τ³/24, r2 = τ²/6 − τ³/12 + τ⁴/40.
        let tau = 1e-5;
        let c = Coefficients::new(tau);
        let t2 = tau * tau;
        assert!(close(c.b2 / t2, 0.5 - tau / 3.0 + t2 / 8.0, 1e-14));
        assert!(close(c.r1 / tau, 0.5 - tau / 6.0 + t2 / 24.0, 1e-14));
        assert!(close(c.r2 / t2, 1.0 / 6.0 - tau / 12.0 + t2 / 40.0, 1e-14));
        // A zero step leaves the states alone.
        let z = Coefficients::new(0.0);
        assert_eq!(
            (z.a, z.b1, z.c2, z.b2, z.r1, z.r2),
            (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn zoh_step_response_first_order_is_exact() {
        let mut q = LowPass::new(2, 7.0, FilterOrder::First).unwrap();
        let g = q.cutoff_rad_s();
        let h = 1e-3;
        for k in 1..=400 {
            q.step_zoh(h, &[1.0, -2.5]);
            let t = k as f64 * h;
            let exact = 1.0 - (-g * t).exp();
            assert!(close(q.output()[0], exact, 1e-12), "t = {t}");
            assert!(close(q.output()[1], -2.5 * exact, 1e-12), "t = {t}");
        }
    }

    #[test]
    fn zoh_step_response_second_order_is_exact() {
        let mut q = LowPass::new(1, 7.0, FilterOrder::Second).unwrap();
        let g = q.cutoff_rad_s();
        let h = 1e-3;
        for k in 1..=400 {
            q.step_zoh(h, &[1.0]);
            let t = k as f64 * h;
            let exact = 1.0 - (1.0 + g * t) * (-g * t).exp();
            assert!(close(q.output()[0], exact, 1e-12), "t = {t}");
        }
    }

    #[test]
    fn zoh_piecewise_constant_input_matches_superposition_of_steps() {
        // Input 1 on [0, 0.03), −0.4 from 0.03 on: the exact output is the sum of shifted step
        // responses. Coarse steps (τ up to ~5) exercise the direct branch of the coefficients.
        let mut q = LowPass::new(1, 25.0, FilterOrder::Second).unwrap();
        let g = q.cutoff_rad_s();
        let s = |t: f64| {
            if t <= 0.0 {
                0.0
            } else {
                1.0 - (1.0 + g * t) * (-g * t).exp()
            }
        };
        let steps = [0.01, 0.02, 0.005, 0.035, 0.002];
        let mut t = 0.0;
        for h in steps {
            let x = if t < 0.03 - 1e-12 { 1.0 } else { -0.4 };
            q.step_zoh(h, &[x]);
            t += h;
            let exact = s(t) - 1.4 * s(t - 0.03);
            assert!(close(q.output()[0], exact, 1e-12), "t = {t}");
        }
    }

    /// Ramp response of (g/(s+g))^k from rest to x(t) = c·t.
    fn ramp_response(order: FilterOrder, g: f64, c: f64, t: f64) -> (f64, f64) {
        let e = (-g * t).exp();
        let y1 = c * (t - (1.0 - e) / g);
        let y2 = c * (t - 2.0 / g + (2.0 / g + t) * e);
        match order {
            FilterOrder::First => (y1, y1),
            FilterOrder::Second => (y1, y2),
        }
    }

    #[test]
    fn foh_ramp_response_is_exact_on_uneven_steps() {
        let c = 3.0;
        for order in [FilterOrder::First, FilterOrder::Second] {
            for hz in [0.5, 20.0, 300.0] {
                let mut q = LowPass::new(1, hz, order).unwrap();
                let g = q.cutoff_rad_s();
                let mut t = 0.0;
                // Steps from 1 µs (series branch, τ ~ 2e-6) to 20 ms (τ up to ~38).
                for (k, h) in [1e-6, 2e-3, 1e-3, 7e-4, 2e-2, 1e-3, 3e-5, 5e-3]
                    .iter()
                    .cycle()
                    .take(200)
                    .enumerate()
                {
                    let x0 = c * t;
                    t += h;
                    q.step_foh(*h, &[x0], &[c * t]);
                    let (_, exact) = ramp_response(order, g, c, t);
                    assert!(
                        close(q.output()[0], exact, 1e-12 * (1.0 + exact.abs())),
                        "{order:?} {hz} Hz step {k} t = {t}: {} vs {exact}",
                        q.output()[0]
                    );
                }
            }
        }
    }

    #[test]
    fn uneven_steps_give_the_uniform_result_at_shared_instants() {
        // A piecewise-linear input sampled every 1 ms, filtered once with uniform steps and once
        // with the same interval split unevenly (the split points lie on the same line segments).
        let x = |t: f64| (2.0 * t).sin() + if t > 0.1 { 0.5 } else { 0.0 };
        for order in [FilterOrder::First, FilterOrder::Second] {
            let mut uniform = LowPass::new(1, 15.0, order).unwrap();
            let mut uneven = LowPass::new(1, 15.0, order).unwrap();
            let h = 1e-3;
            for k in 0..300 {
                let (t0, t1) = (k as f64 * h, (k + 1) as f64 * h);
                let (x0, x1) = (x(t0), x(t1));
                uniform.step_foh(h, &[x0], &[x1]);
                // Split into 0.2 h, 0.7 h, 0.1 h along the same segment.
                let mut s_prev = 0.0;
                for s in [0.2, 0.9, 1.0] {
                    let xa = x0 + (x1 - x0) * s_prev;
                    let xb = x0 + (x1 - x0) * s;
                    uneven.step_foh((s - s_prev) * h, &[xa], &[xb]);
                    s_prev = s;
                }
                assert!(close(uniform.output()[0], uneven.output()[0], 1e-13));
                // ZOH: a held value split over sub-steps equals one step.
                let mut z1 = uniform.clone();
                let mut z2 = uniform.clone();
                z1.step_zoh(h, &[x1]);
                z2.step_zoh(0.3 * h, &[x1]);
                z2.step_zoh(0.7 * h, &[x1]);
                assert!(close(z1.output()[0], z2.output()[0], 1e-13));
            }
        }
    }

    #[test]
    fn derivative_output_of_a_ramp_tends_to_its_slope() {
        let c = -1.7;
        for order in [FilterOrder::First, FilterOrder::Second] {
            let mut q = LowPass::new(1, 10.0, order).unwrap();
            let g = q.cutoff_rad_s();
            let h = 1e-3;
            let mut d = [0.0];
            for k in 0..2000 {
                let (t0, t1) = (k as f64 * h, (k + 1) as f64 * h);
                q.step_foh(h, &[c * t0], &[c * t1]);
                q.derivative_output_into(&[c * t1], &mut d);
                // Exact transient: (sQ)[c t] = c (1 − e^{-gt}) and c (1 − (1 + gt) e^{-gt}).
                let e = (-g * t1).exp();
                let exact = match order {
                    FilterOrder::First => c * (1.0 - e),
                    FilterOrder::Second => c * (1.0 - (1.0 + g * t1) * e),
                };
                assert!(close(d[0], exact, 1e-10), "{order:?} t = {t1}");
            }
            assert!(close(d[0], c, 1e-12), "{order:?}: {} vs slope {c}", d[0]);
        }
    }

    #[test]
    fn derivative_output_of_a_sine_matches_the_frequency_response() {
        // (sQ)[sin ωt] in steady state = Re/Im of jω·Q(jω) e^{jωt}; checks the sign and gain of
        // derivative_output_into independently of the ramp test.
        let w = 5.0;
        let mut q = LowPass::new(1, 3.0, FilterOrder::Second).unwrap();
        let g = q.cutoff_rad_s();
        let h = 1e-4;
        let mut d = [0.0];
        let n = 40_000; // 4 s: transients e^{-gt} ~ 1e-30
        for k in 0..n {
            let (t0, t1) = (k as f64 * h, (k + 1) as f64 * h);
            q.step_foh(h, &[(w * t0).sin()], &[(w * t1).sin()]);
        }
        let t = n as f64 * h;
        q.derivative_output_into(&[(w * t).sin()], &mut d);
        // jω g²/(jω+g)²: magnitude ω g²/(ω²+g²), phase π/2 − 2 atan(ω/g).
        let mag = w * g * g / (w * w + g * g);
        let phase = PI / 2.0 - 2.0 * (w / g).atan();
        let exact = mag * (w * t + phase).sin();
        // FOH of a sine is not exact: interpolation error ~ ω² h² / 8 relative.
        assert!(close(d[0], exact, 1e-6), "{} vs {exact}", d[0]);
    }

    #[test]
    fn reset_sets_steady_state_and_cutoff_change_keeps_states() {
        let mut q = LowPass::new(3, 4.0, FilterOrder::Second).unwrap();
        let x = [1.0, -2.0, 0.5];
        q.reset_to(&x);
        assert_eq!(q.output(), &x);
        let mut d = [9.0; 3];
        q.derivative_output_into(&x, &mut d);
        assert_eq!(d, [0.0; 3]);
        // Holding the input keeps the steady state exactly.
        q.step_zoh(0.01, &x);
        assert_eq!(q.output(), &x);
        q.set_cutoff_hz(40.0).unwrap();
        assert_eq!(q.output(), &x);
        assert!(close(q.cutoff_hz(), 40.0, 1e-12));
        assert!(close(q.cutoff_rad_s(), 80.0 * PI, 1e-12));
    }

    #[test]
    fn invalid_cutoffs_are_errors_not_panics() {
        for hz in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(LowPass::new(1, hz, FilterOrder::First).is_err());
        }
        let mut q = LowPass::new(1, 5.0, FilterOrder::First).unwrap();
        let e = q.set_cutoff_hz(-3.0).unwrap_err();
        assert!(e.to_string().contains("-3"), "{e}");
        assert!(close(q.cutoff_hz(), 5.0, 1e-12));
        assert_eq!(FilterOrder::from_number(2), Some(FilterOrder::Second));
        assert_eq!(FilterOrder::from_number(3), None);
        assert_eq!(FilterOrder::First.number(), 1);
    }

    #[test]
    fn zero_channels_is_allowed() {
        let mut q = LowPass::new(0, 5.0, FilterOrder::Second).unwrap();
        q.step_zoh(1e-3, &[]);
        q.step_foh(1e-3, &[], &[]);
        assert!(q.output().is_empty());
    }
}
