//! `(sin q, cos q)` of a joint angle, bit for bit the `libm` crate's `sincos`, with its two
//! common cases inlined.
//!
//! Joint angles mostly lie within ±3π/4, where `libm::sincos` evaluates its two polynomial
//! kernels on `q` itself (`|q| ≤ π/4`) or on `q ∓ π/2` reduced in two parts (`π/4 < |q| ≤ 3π/4`).
//! Those two paths are written out here with the same operations in the same order, and
//! therefore give the same bits; every other argument (the neighbourhood of ±π/2, where the
//! reduction cancels, tiny and large angles, NaN) goes to `libm::sincos`. Inlined, the joint
//! loops lose the call (every vector register is caller-saved across it), `rem_pio2`'s call and
//! half of the branches.
//!
//! The kernels and the reduction constants are those of FreeBSD's `k_sin.c`, `k_cos.c` and
//! `e_rem_pio2.c` as the `libm` crate (0.2) has them, under Sun's notice:
//!
//! ```text
//! Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.
//!
//! Developed at SunPro, a Sun Microsystems, Inc. business.
//! Permission to use, copy, modify, and distribute this
//! software is freely granted, provided that this notice
//! is preserved.
//! ```

// The constants are written with FreeBSD's digits, which round to the doubles in its comments.
#![allow(clippy::excessive_precision)]

/// `π/2` to 33 bits, and `π/2` minus it (`e_rem_pio2.c`'s `pio2_1`, `pio2_1t`).
const PIO2_1: f64 = 1.57079632673412561417e+00;
const PIO2_1T: f64 = 6.07710050650619224932e-11;

/// The sine kernel on `[−π/4, π/4]` (`k_sin.c`): `x + y` the argument, `y` its tail.
const S1: f64 = -1.66666666666666324348e-01;
const S2: f64 = 8.33333333332248946124e-03;
const S3: f64 = -1.98412698298579493134e-04;
const S4: f64 = 2.75573137070700676789e-06;
const S5: f64 = -2.50507602534068634195e-08;
const S6: f64 = 1.58969099521155010221e-10;

/// The cosine kernel's (`k_cos.c`).
const C1: f64 = 4.16666666666666019037e-02;
const C2: f64 = -1.38888888888741095749e-03;
const C3: f64 = 2.48015872894767294178e-05;
const C4: f64 = -2.75573143513906633035e-07;
const C5: f64 = 2.08757232129817482790e-09;
const C6: f64 = -1.13596475577881948265e-11;

/// `sin(x + y)`, `|x| ≤ π/4`; `tail` false for `y = 0` (the kernel's `iy = 0` form).
#[inline(always)]
fn k_sin(x: f64, y: f64, tail: bool) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    if tail {
        x - ((z * (0.5 * y - v * r) - y) - v * S1)
    } else {
        x + v * (S1 + z * r)
    }
}

/// `cos(x + y)`, `|x| ≤ π/4`.
#[inline(always)]
fn k_cos(x: f64, y: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + (z * r - x * y))
}

/// `(sin q, cos q)`, the same bits as `libm::sincos(q)`.
#[inline(always)]
pub(crate) fn sin_cos(q: f64) -> (f64, f64) {
    // the high word of |q|, as libm tests it
    let ix = (q.to_bits() >> 32) as u32 & 0x7fff_ffff;
    if (0x3e46_a09e..=0x3fe9_21fb).contains(&ix) {
        // 2^-27·√2 ≤ |q| ≲ π/4: the kernels on q
        (k_sin(q, 0.0, false), k_cos(q, 0.0))
    } else if ix <= 0x4002_d97c && ix > 0x3fe9_21fb && (ix & 0xfffff) != 0x921fb {
        // π/4 ≲ |q| ≲ 3π/4, away from π/2: q ∓ π/2 in two parts (rem_pio2's n = ±1), then the
        // quadrant's swap and signs
        if q >= 0.0 {
            let z = q - PIO2_1;
            let y0 = z - PIO2_1T;
            let y1 = (z - y0) - PIO2_1T;
            (k_cos(y0, y1), -k_sin(y0, y1, true))
        } else {
            let z = q + PIO2_1;
            let y0 = z + PIO2_1T;
            let y1 = (z - y0) + PIO2_1T;
            (-k_cos(y0, y1), k_sin(y0, y1, true))
        }
    } else {
        libm::sincos(q)
    }
}

#[cfg(test)]
mod tests {
    use super::sin_cos;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn same(q: f64) {
        let (s, c) = sin_cos(q);
        let (ls, lc) = libm::sincos(q);
        assert!(
            s.to_bits() == ls.to_bits() && c.to_bits() == lc.to_bits(),
            "{q:e}: ({s:e}, {c:e}) against libm's ({ls:e}, {lc:e})"
        );
    }

    /// Bit for bit `libm::sincos` on a grid over ±4 rad, at random angles, around each edge of
    /// the two inlined paths (π/4, 3π/4, π/2 and the tiny angles, a few thousand ulps either
    /// side), and at the special values.
    #[test]
    fn bit_for_bit_libm() {
        for k in -400_000..=400_000 {
            same(k as f64 * 1e-5);
        }
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        for _ in 0..200_000 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            same((seed >> 11) as f64 / (1u64 << 53) as f64 * 20.0 - 10.0);
        }
        let tiny = 2f64.powi(-27) * std::f64::consts::SQRT_2;
        for edge in [FRAC_PI_4, 3.0 * FRAC_PI_4, FRAC_PI_2, tiny, PI] {
            for sign in [1.0, -1.0] {
                let x = sign * edge;
                let mut up = x;
                let mut down = x;
                for _ in 0..5000 {
                    same(up);
                    same(down);
                    up = f64::from_bits(up.to_bits() + 1);
                    down = f64::from_bits(down.to_bits() - 1);
                }
                // and across the high-word steps the paths are chosen by
                for k in -300..=300 {
                    same(x * (1.0 + k as f64 * 1e-7));
                }
            }
        }
        for q in [
            0.0,
            -0.0,
            1e-300,
            -1e-300,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            same(q);
        }
        assert!(sin_cos(f64::NAN).0.is_nan() && sin_cos(f64::NAN).1.is_nan());
    }
}
