//! The zero-phase low-pass that every column of the identification equations goes through.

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

/// [`zero_phase_lowpass`] of every row of the column-major `w`-row matrix `data` (each row one
/// signal over the columns, in time order), all rows at once: the recursion runs across a
/// column's contiguous entries, so the rows' independent filters vectorise instead of waiting on
/// one another. (The reference of [`zero_phase_lowpass_columns_kept`], which the sums use.)
#[cfg(test)]
pub fn zero_phase_lowpass_columns(data: &mut [f64], w: usize, cutoff_hz: f64, dt: f64) {
    let len = data.len() / w.max(1);
    zero_phase_lowpass_columns_kept(data, w, cutoff_hz, dt, 0..len, None);
}

/// [`zero_phase_lowpass_columns`] when only the columns `keep` are wanted, each row `r` of them
/// then multiplied by `scale[r]` (when given): the backward pass stops at `keep.start` (the
/// columns before it are left forward-filtered only, the ones after it filtered and unscaled),
/// and scales the kept columns as it writes them instead of in another pass over the memory.
/// The kept columns are bit for bit those of the whole filter followed by the products (the
/// same operations, the backward recursion of a column needing only the columns after it).
pub fn zero_phase_lowpass_columns_kept(
    data: &mut [f64],
    w: usize,
    cutoff_hz: f64,
    dt: f64,
    keep: std::ops::Range<usize>,
    scale: Option<&[f64]>,
) {
    let len = data.len() / w.max(1);
    let keep = keep.start.min(len)..keep.end.min(len);
    if w == 0 || len < 2 || !(cutoff_hz > 0.0 && dt > 0.0) || cutoff_hz * dt >= 0.45 {
        // no filter: only the products
        if let Some(f) = scale {
            for col in data[w * keep.start..w * keep.end].chunks_exact_mut(w.max(1)) {
                for (v, f) in col.iter_mut().zip(f) {
                    *v *= f;
                }
            }
        }
        return;
    }
    let c = Biquad::butterworth(cutoff_hz, dt);
    let (mut z1, mut z2) = (vec![0.0; w], vec![0.0; w]);
    // steady state of a constant input (unity DC gain)
    let start = |z1: &mut [f64], z2: &mut [f64], col: &[f64]| {
        for ((a, b), &x0) in z1.iter_mut().zip(z2.iter_mut()).zip(col) {
            *b = (c.b2 - c.a2) * x0;
            *a = (c.b1 - c.a1) * x0 + *b;
        }
    };
    let step = |col: &mut [f64], z1: &mut [f64], z2: &mut [f64]| {
        for ((v, a), b) in col.iter_mut().zip(z1.iter_mut()).zip(z2.iter_mut()) {
            let x = *v;
            let y = c.b0 * x + *a;
            *a = c.b1 * x - c.a1 * y + *b;
            *b = c.b2 * x - c.a2 * y;
            *v = y;
        }
    };
    let step_scaled = |col: &mut [f64], z1: &mut [f64], z2: &mut [f64], f: &[f64]| {
        for (((v, a), b), f) in col.iter_mut().zip(z1.iter_mut()).zip(z2.iter_mut()).zip(f) {
            let x = *v;
            let y = c.b0 * x + *a;
            *a = c.b1 * x - c.a1 * y + *b;
            *b = c.b2 * x - c.a2 * y;
            *v = y * f;
        }
    };
    start(&mut z1, &mut z2, &data[..w]);
    for col in data.chunks_exact_mut(w) {
        step(col, &mut z1, &mut z2);
    }
    start(&mut z1, &mut z2, &data[w * (len - 1)..]);
    for (k, col) in data.chunks_exact_mut(w).enumerate().skip(keep.start).rev() {
        match scale {
            Some(f) if k < keep.end => step_scaled(col, &mut z1, &mut z2, f),
            _ => step(col, &mut z1, &mut z2),
        }
    }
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

    #[test]
    fn filtering_rows_at_once_equals_one_signal_at_a_time() {
        let (w, len) = (5, 700);
        let x = nalgebra::DMatrix::from_fn(w, len, |r, k| {
            ((r + 1) as f64 * 0.013 * k as f64).sin() + r as f64
        });
        let mut all = x.clone();
        zero_phase_lowpass_columns(all.as_mut_slice(), w, 7.0, 1e-3);
        for r in 0..w {
            let mut one: Vec<f64> = x.row(r).iter().cloned().collect();
            zero_phase_lowpass(&mut one, 7.0, 1e-3);
            for k in 0..len {
                assert!((one[k] - all[(r, k)]).abs() < 1e-12, "row {r}, column {k}");
            }
        }
    }

    /// The kept columns of the shortened, scaling backward pass are bit for bit the whole
    /// filter's, multiplied afterwards (kept ranges inside, at the ends and empty; the filter
    /// off as well).
    #[test]
    fn kept_columns_are_the_whole_filter_then_scaled_bit_for_bit() {
        let (w, len) = (6, 900);
        let x = nalgebra::DMatrix::from_fn(w, len, |r, k| {
            ((r + 2) as f64 * 0.011 * k as f64).cos() * (1.0 + r as f64)
        });
        let f: Vec<f64> = (0..w).map(|r| 0.3 + r as f64 * 1.7).collect();
        for (cutoff, keep) in [
            (6.0, 100..700),
            (6.0, 0..len),
            (6.0, 850..len),
            (6.0, 300..300),
            (600.0, 100..700),
        ] {
            let mut whole = x.clone();
            zero_phase_lowpass_columns(whole.as_mut_slice(), w, cutoff, 1e-3);
            let mut kept = x.clone();
            zero_phase_lowpass_columns_kept(
                kept.as_mut_slice(),
                w,
                cutoff,
                1e-3,
                keep.clone(),
                Some(&f),
            );
            for k in keep.clone() {
                for r in 0..w {
                    let want = whole[(r, k)] * f[r];
                    assert_eq!(
                        want.to_bits(),
                        kept[(r, k)].to_bits(),
                        "{cutoff} Hz ({r}, {k})"
                    );
                }
            }
            // after the kept columns: filtered, unscaled
            for k in keep.end..len {
                assert_eq!(whole[(0, k)].to_bits(), kept[(0, k)].to_bits());
            }
        }
    }
}
