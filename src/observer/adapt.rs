//! Parameter adaptation of the observer estimator (eqs. 16–17) and the contact gate.
//!
//! Both laws work on the filtered regressor `Y_f` (n × p, θ's columns) and the prediction error
//! `τ̃ = Q[τ] − Y_f·θ − y_f0` (design.md, step 4):
//! - **gradient** (the paper's eq. 17 with its sign corrected, design.md): descent on
//!   `J = ½‖τ̃‖²`, `θ̇ = +Γ·Y_fᵀ·τ̃`, normalised per parameter, `Γⱼ = γ/⟨‖Y_f,j‖²⟩` (a running
//!   mean over 0.5 s), so that one `γ` (1/s) gives the same rate on any robot and for any units;
//!   each step is clamped to 2 % of the parameter's scale so it cannot diverge;
//! - **recursive least squares**, one joint row at a time (no matrix inverse), with forgetting.

use crate::dynamics::params::{project_physical, ParamMap, ThetaKind};
use crate::spatial::PARAMS_PER_BODY;
use nalgebra::{DMatrix, DVector};

/// `out = A·x` for a column-major `A` (`out.len()` rows, `x.len()` columns), as a sum of scaled
/// columns.
#[inline(always)]
fn axpy_columns(a: &[f64], x: &[f64], out: &mut [f64]) {
    out.fill(0.0);
    for (col, xj) in a.chunks_exact(out.len()).zip(x) {
        // a joint's regressor row is zero for the parameters of the bodies it does not carry
        if *xj == 0.0 {
            continue;
        }
        for (o, c) in out.iter_mut().zip(col) {
            *o += c * xj;
        }
    }
}

/// `Σ x_i²` summed as nalgebra's `norm_squared` sums it (so the gradient law's numbers are the
/// ones it gave through nalgebra): eight interleaved partial sums over the blocks of eight,
/// added as `(s0 + s4) + (s1 + s5) + (s2 + s6) + (s3 + s7)` into the running total, then the
/// remaining entries one by one (nalgebra 0.35, `base/blas.rs`, `dotx`).
#[cfg(test)]
fn norm_squared(x: &[f64]) -> f64 {
    let blocks = x.chunks_exact(8);
    let rest = blocks.remainder();
    let mut acc = [0.0; 8];
    for b in blocks {
        for t in 0..8 {
            acc[t] += b[t] * b[t];
        }
    }
    let mut res = 0.0;
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for v in rest {
        res += v * v;
    }
    res
}

/// Lanes of the vector unit the covariance's columns are stored in whole multiples of (AVX2:
/// four `f64`): the storage of `P` has [`padded`]`(p)` rows, those beyond `p` zero, so that the
/// rank-one updates of its columns run in whole vectors with no scalar tail (`p = 43`, the
/// Panda's base parameters, would leave 3 of every 43 entries to scalar code).
const LANES: usize = 4;

/// `np` rounded up to whole [`LANES`].
fn padded(np: usize) -> usize {
    np.div_ceil(LANES) * LANES
}

/// Lanes `i0..i0 + B` (rows `4·i0..4·(i0 + B)`) of every column of the covariance update
/// `P −= w·wᵀ`, and of `out = P_new·x` summed over the columns `lo..hi` in order. Row-block by
/// row-block rather than column by column, so that a block's `w` and `out` stay in registers
/// across the columns (loaded and stored once, not once per column). The columns outside
/// `lo..hi` (where `x_j = 0`) are only updated.
#[inline(always)]
fn update_lanes<const B: usize>(
    cols: &mut [[f64; LANES]],
    i0: usize,
    w: &[f64],
    x: &[f64],
    (lo, hi): (usize, usize),
    out: &mut [[f64; LANES]],
) {
    let lanes = w.len() / LANES;
    let np = x.len();
    let wl: [[f64; LANES]; B] =
        std::array::from_fn(|b| std::array::from_fn(|l| w[LANES * (i0 + b) + l]));
    let (head, rest) = cols[..np * lanes].split_at_mut(lo * lanes);
    let (mid, tail) = rest.split_at_mut((hi - lo) * lanes);
    update_only(head, lanes, i0, &wl, &w[..lo]);
    let mut acc = [[0.0; LANES]; B];
    for ((col, &wj), &xj) in mid.chunks_exact_mut(lanes).zip(&w[lo..hi]).zip(&x[lo..hi]) {
        for ((c, wl), acc) in col[i0..i0 + B].iter_mut().zip(&wl).zip(acc.iter_mut()) {
            let mut v = *c;
            for l in 0..LANES {
                v[l] -= wl[l] * wj;
                acc[l] += v[l] * xj;
            }
            *c = v;
        }
    }
    update_only(tail, lanes, i0, &wl, &w[hi..np]);
    out[i0..i0 + B].copy_from_slice(&acc);
}

/// Lanes `i0..i0 + B` of `P −= w·wᵀ` over the columns of `cols` (`lanes` lanes each), `wl` the
/// block's `w`, `w` the columns' multipliers: [`update_lanes`] where `x_j = 0`.
#[inline(always)]
fn update_only<const B: usize>(
    cols: &mut [[f64; LANES]],
    lanes: usize,
    i0: usize,
    wl: &[[f64; LANES]; B],
    w: &[f64],
) {
    for (col, &wj) in cols.chunks_exact_mut(lanes).zip(w) {
        for (c, wl) in col[i0..i0 + B].iter_mut().zip(wl) {
            let mut v = *c;
            for l in 0..LANES {
                v[l] -= wl[l] * wj;
            }
            *c = v;
        }
    }
}

/// Most lanes one pass over the columns of `P` carries ([`update_lanes`]): 4 lanes of `w`, 4
/// sums and the 2 broadcasts fit the 16 AVX2 registers.
const MAX_BLOCK: usize = 4;

/// `P −= w·wᵀ` over the columns of `p` (column-major, `padded` rows each), and `out = P_new·x`
/// summed column by column from zero, in the same pass over `P` (the next row's `Pφ`).
///
/// The sums are `axpy_columns`'s (the columns in order, the products of the columns where
/// `x_j = 0` skipped) but for the zero `x_j` between the first and the last non-zero one, whose
/// products are added rather than skipped: each is a ±0 (`P` is finite), and a sum started from
/// +0 is never −0, so adding one changes no bit; every entry of `P` gets `c − w_i·w_j` as before.
#[inline(always)]
fn update_columns(p: &mut [f64], w: &[f64], x: &[f64], out: &mut [f64]) {
    let lanes = w.len() / LANES;
    let (cols, out) = (p.as_chunks_mut::<LANES>().0, out.as_chunks_mut::<LANES>().0);
    // the columns whose products can be non-zero: from the first to the last non-zero x_j
    // (with one or two lanes, as the masses map has, the search costs more than it saves)
    let range = if lanes <= 2 {
        (0, x.len())
    } else {
        let lo = x.iter().position(|v| *v != 0.0).unwrap_or(x.len());
        (lo, x.iter().rposition(|v| *v != 0.0).map_or(lo, |i| i + 1))
    };
    // blocks of 4 lanes (16 rows), then the 1 to 3 left in one block (one pass over the
    // columns, not two: the Panda's 11 lanes of base parameters in 3 passes)
    let mut i0 = 0;
    while i0 + MAX_BLOCK <= lanes {
        update_lanes::<MAX_BLOCK>(cols, i0, w, x, range, out);
        i0 += MAX_BLOCK;
    }
    match lanes - i0 {
        3 => update_lanes::<3>(cols, i0, w, x, range, out),
        2 => update_lanes::<2>(cols, i0, w, x, range, out),
        1 => update_lanes::<1>(cols, i0, w, x, range, out),
        _ => {}
    }
}

/// `each(i, Σ_c Y[i, c]·k[c])` for the rows `i` from `from` to `n` of `Y` (`n` rows,
/// column-major), each sum over the columns in order from +0: by blocks of 4, 2 and 1 rows
/// walked by columns, a block's rows contiguous in each column (one vector of four), rather than
/// column by column over each column's non-zero rows (whose loop overhead, with 1 to 6 rows a
/// column on a 7-joint arm, cost more than the products).
#[inline(always)]
fn later_rows(y: &[f64], n: usize, from: usize, k: &[f64], mut each: impl FnMut(usize, f64)) {
    let mut j0 = from;
    while j0 < n {
        let left = n - j0;
        if left >= 4 {
            rows_block::<4>(y, n, j0, k, &mut each);
            j0 += 4;
        } else if left >= 2 {
            rows_block::<2>(y, n, j0, k, &mut each);
            j0 += 2;
        } else {
            rows_block::<1>(y, n, j0, k, &mut each);
            j0 += 1;
        }
    }
}

/// Rows `j0..j0 + B` of [`later_rows`].
#[inline(always)]
fn rows_block<const B: usize>(
    y: &[f64],
    n: usize,
    j0: usize,
    k: &[f64],
    each: &mut impl FnMut(usize, f64),
) {
    let mut acc = [0.0; B];
    for (col, &kc) in y.chunks_exact(n).zip(k) {
        let col: &[f64; B] = col[j0..j0 + B].try_into().expect("a block of B rows");
        for (a, &v) in acc.iter_mut().zip(col) {
            *a += v * kc;
        }
    }
    for (i, a) in acc.into_iter().enumerate() {
        each(j0 + i, a);
    }
}

/// The state and scratch one RLS step works on, borrowed from the [`Adapter`].
struct RlsRows<'a> {
    /// `Y_f` (n × p, column-major).
    yf: &'a [f64],
    /// The covariance (p × p, symmetric), column-major with [`padded`]`(p)` rows per column
    /// (the rows beyond `p` zero).
    p: &'a mut [f64],
    theta: &'a mut [f64],
    /// A row of Y_f (`p`), its `Pφ` and the covariance's update vector (`padded(p)`, zero
    /// beyond `p`).
    phi: &'a mut [f64],
    pphi: &'a mut [f64],
    w: &'a mut [f64],
}

impl RlsRows<'_> {
    /// The `n` rows of `Y_f` one after the other (recursive least squares, one scalar measurement
    /// at a time), `resid` the errors at θ: row `r`'s error is brought to the θ of the rows before
    /// it as θ moves and read at its turn (the rows before `r` are not updated further; the
    /// caller recomputes the errors at the next sample); `noise(r)` is row `r`'s variance.
    ///
    /// On an x86-64 CPU with AVX2 (detected at run time) the same loops are compiled for it: four
    /// entries per instruction instead of two, each entry's multiplications and additions the
    /// same and in the same order (element-wise; no fused multiply–add, no reassociation), so the
    /// same numbers bit for bit.
    fn run(self, n: usize, resid: &mut [f64], noise: impl Fn(usize) -> f64) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            unsafe { self.run_avx2(n, resid, noise) };
            return;
        }
        self.run_portable(n, resid, noise);
    }

    /// [`run`](Self::run) compiled for AVX2.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(self, n: usize, resid: &mut [f64], noise: impl Fn(usize) -> f64) {
        self.run_portable(n, resid, noise);
    }

    /// [`run`](Self::run) for any CPU (inlined into [`run_avx2`](Self::run_avx2), which
    /// compiles it for AVX2).
    ///
    /// A joint's row of `Y_f` is zero on the parameters of the bodies it does not carry, so
    /// the products with those entries are skipped (`φᵀPφ` over the non-zero `φ_j`, the
    /// covariance's `P·φ` over the columns from the first to the last non-zero `φ_j`): each sum
    /// starts from +0 and a skipped term is a ±0, which leaves every such sum's bits as they
    /// were. `Y_f·Pφ` is formed for the rows still to come only, by blocks of rows
    /// ([`later_rows`]).
    #[inline(always)]
    fn run_portable(self, n: usize, resid: &mut [f64], noise: impl Fn(usize) -> f64) {
        let Self {
            yf: yfs,
            p,
            theta,
            phi,
            pphi,
            w,
        } = self;
        let np = theta.len();
        let load_row = |r: usize, phi: &mut [f64]| {
            for (k, x) in phi.iter_mut().enumerate() {
                *x = yfs[r + k * n];
            }
        };
        // φ = row 0 of Y_f, Pφ; each later row's Pφ is formed in the pass that updates P
        load_row(0, phi);
        axpy_columns(p, phi, pphi);
        for r in 0..n {
            // k = Pφ/(σ² + φᵀPφ)
            let mut quad = 0.0;
            for (a, b) in phi.iter().zip(pphi.iter()) {
                if *a != 0.0 {
                    quad += a * b;
                }
            }
            let inv = 1.0 / (noise(r) + quad);
            let gain = resid[r] * inv;
            for (t, k) in theta.iter_mut().zip(pphi.iter()) {
                *t += k * gain;
            }
            // the error of every later row at the new θ: τ̃ −= Y_f·(θ_new − θ_old)
            // (the rows after r only, over every column: a product with a structural zero
            // is a ±0, which a sum started from +0 ignores)
            later_rows(yfs, n, r + 1, &pphi[..np], |i, d| resid[i] -= d * gain);
            // P −= PφφᵀP/denom as w·wᵀ, w = Pφ/√denom: every entry gets the product
            // w_i·w_j, so P stays exactly symmetric. In the same pass over P, the next
            // row's Pφ from the updated columns (the sum `axpy_columns` forms, in its
            // order: the same numbers with half the passes over P)
            let scale = inv.sqrt();
            for (wi, k) in w.iter_mut().zip(pphi.iter()) {
                *wi = k * scale;
            }
            if r + 1 < n {
                load_row(r + 1, phi);
            } else {
                phi.fill(0.0);
            }
            update_columns(p, w, phi, pphi);
        }
    }
}

/// One step of the normalised gradient law over the state it changes, borrowed from the
/// [`Adapter`].
///
/// Per parameter `j`: the running mean `e_j` of `‖Y_f,j‖²` (time constant 0.5 s, started at the
/// first value), `g_j = Y_f,jᵀ·τ̃`, the step `h·γ·g_j/(e_j + 10⁻⁶·max e + 10⁻³⁰⁰)` clamped to
/// ±2 % of the parameter's scale. Every parameter's numbers are those of the column-by-column
/// loop it replaces (`‖Y_f,j‖²` summed as nalgebra's `norm_squared`; `g_j` as
/// `Iterator::sum` of the products in row order; unit-tested bit for bit), but formed four
/// parameters at a time, one vector per row of their four columns ([`column_sums`]; 70
/// parameters on the Panda's inertial map, 7 rows each: the column loop spent more on its loop
/// than on its sums).
struct GradientLaw<'a> {
    /// `Y_f` (n × p, column-major).
    yf: &'a [f64],
    resid: &'a [f64],
    excitation: &'a mut [f64],
    scale: &'a [f64],
    theta: &'a mut [f64],
    /// `‖Y_f,j‖²` and `g` (p each).
    scratch: &'a mut [f64],
}

/// `sq[c..c + L] = ‖Y_f,j‖²` (summed as nalgebra's `norm_squared` sums it: eight partial sums over the
/// blocks of eight rows, added pairwise into the total from +0, then the remaining rows one by
/// one) and `g[c..c + L] = Y_f,jᵀ·τ̃` (the products in row order from −0, as `Iterator::sum`
/// adds them) for the `L` columns from `c` of `Y_f` (`n` rows, column-major): row `r` of the `L`
/// columns is one vector, every lane its column's sums in their order.
#[inline(always)]
fn column_sums<const L: usize>(
    yf: &[f64],
    n: usize,
    c: usize,
    resid: &[f64],
    sq: &mut [f64],
    g: &mut [f64],
) {
    let cols: [&[f64]; L] = std::array::from_fn(|l| &yf[(c + l) * n..(c + l + 1) * n]);
    let resid = &resid[..n];
    let row = |r: usize| -> [f64; L] { std::array::from_fn(|l| cols[l][r]) };
    let blocks = n / 8;
    let mut s = [0.0; L];
    let mut gs = [-0.0; L];
    if blocks > 0 {
        let mut part = [[0.0; L]; 8];
        for r in 0..8 * blocks {
            let v = row(r);
            let (p, e) = (&mut part[r % 8], resid[r]);
            for l in 0..L {
                p[l] += v[l] * v[l];
                gs[l] += v[l] * e;
            }
        }
        for t in 0..4 {
            for l in 0..L {
                s[l] += part[t][l] + part[t + 4][l];
            }
        }
    }
    for (r, &e) in resid.iter().enumerate().skip(8 * blocks) {
        let v = row(r);
        for l in 0..L {
            s[l] += v[l] * v[l];
            gs[l] += v[l] * e;
        }
    }
    sq[c..c + L].copy_from_slice(&s);
    g[c..c + L].copy_from_slice(&gs);
}

impl GradientLaw<'_> {
    /// The scratch length for `np` parameters.
    fn scratch_len(np: usize) -> usize {
        2 * np
    }

    /// Runs the step (`n` rows, over `h` seconds, rate `gamma`).
    fn run(self, n: usize, h: f64, gamma: f64) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            unsafe { self.run_avx2(n, h, gamma) };
            return;
        }
        self.run_portable(n, h, gamma);
    }

    /// [`run`](Self::run) compiled for AVX2 (element-wise operations only, no fused
    /// multiply–add: the portable build's numbers bit for bit).
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(self, n: usize, h: f64, gamma: f64) {
        self.run_portable(n, h, gamma);
    }

    /// [`run`](Self::run) for any CPU (inlined into [`run_avx2`](Self::run_avx2)).
    #[inline(always)]
    fn run_portable(self, n: usize, h: f64, gamma: f64) {
        let Self {
            yf,
            resid,
            excitation,
            scale,
            theta,
            scratch,
        } = self;
        let np = theta.len();
        let (sq, g) = scratch.split_at_mut(np);
        // four columns at a time: row r of the four in one vector
        let mut c = 0;
        while c + 4 <= np {
            column_sums::<4>(yf, n, c, resid, sq, g);
            c += 4;
        }
        while c < np {
            column_sums::<1>(yf, n, c, resid, sq, g);
            c += 1;
        }
        let a = (-h / 0.5).exp();
        let mut dmax: f64 = 0.0;
        for (e, &c2) in excitation.iter_mut().zip(&*sq) {
            *e = if *e == 0.0 {
                c2
            } else {
                a * *e + (1.0 - a) * c2
            };
            dmax = dmax.max(*e);
        }
        let rate = h * gamma;
        let floor = 1e-6 * dmax;
        let steps = theta.iter_mut().zip(&*g).zip(&*excitation).zip(scale);
        for (((t, &gj), &e), &s) in steps {
            let d = rate * gj / (e + floor + 1e-300);
            // `f64::clamp` (the scale is positive)
            let (lo, hi) = (-0.02 * s, 0.02 * s);
            *t += if d < lo {
                lo
            } else if d > hi {
                hi
            } else {
                d
            };
        }
    }
}

/// Adaptation law.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Recursive least squares (fast: settles in milliseconds on clean data).
    Rls,
    /// The paper's gradient law (eq. 17), normalised.
    Gradient,
}

/// The adaptive part: θ, its law and its projection.
#[derive(Debug, Clone)]
pub struct Adapter {
    /// The map θ → π.
    pub map: ParamMap,
    /// Current estimate.
    pub theta: DVector<f64>,
    scale: DVector<f64>,
    method: Method,
    gamma: f64,
    forgetting: f64,
    /// The RLS covariance, [`padded`]`(len)` rows (zero beyond `len`) by `len` columns.
    p: DMatrix<f64>,
    p0_trace: f64,
    /// RLS scratch: `Pφ` and the covariance's update vector (`padded(len)`), a row of Y_f
    /// (`len`).
    pphi: DVector<f64>,
    phi: DVector<f64>,
    w: DVector<f64>,
    excitation: DVector<f64>,
    /// Gradient-law scratch ([`GradientLaw::scratch`]; empty under RLS).
    grad_scratch: Vec<f64>,
    pi_scratch: DVector<f64>,
    block: [f64; PARAMS_PER_BODY],
    /// The bodies the map adapts inertial entries of, with their mass floors.
    inertial_bodies: Vec<(usize, f64)>,
    /// `A`'s entries `(index in π, column, coefficient)` in the order `ParamMap::to_full` adds
    /// them (empty without inertial entries): `π = b + A·θ` in one flat loop.
    full_entries: Vec<(usize, usize, f64)>,
    /// Floor of the measurement variance of one joint's torque in RLS ((N m)²).
    pub rls_noise: f64,
    /// Running mean of each joint's squared prediction error: RLS's measurement variance, so
    /// that real logs (model error and noise of tenths of N m) are not fitted as if exact.
    resid_var: DVector<f64>,
}

impl Adapter {
    /// An adapter over `map` for `n` joints, starting from `theta0`.
    pub fn new(
        map: ParamMap,
        theta0: DVector<f64>,
        n: usize,
        method: Method,
        gamma: f64,
        forgetting: f64,
    ) -> Self {
        let np = map.len();
        let scale = DVector::from_fn(np, |j, _| {
            map.kind[j].scale(theta0[j].abs().max(map.nominal[j].abs()))
        });
        let ld = padded(np);
        let mut p = DMatrix::zeros(ld, np);
        for j in 0..np {
            p[(j, j)] = scale[j] * scale[j];
        }
        let p0_trace = trace(&p);
        let nin = map.offset.len();
        Self {
            theta: theta0,
            scale,
            method,
            gamma,
            forgetting,
            p,
            p0_trace,
            pphi: DVector::zeros(ld),
            phi: DVector::zeros(np),
            w: DVector::zeros(ld),
            excitation: DVector::zeros(np),
            grad_scratch: match method {
                Method::Gradient => vec![0.0; GradientLaw::scratch_len(np)],
                Method::Rls => Vec::new(),
            },
            pi_scratch: DVector::zeros(nin),
            block: [0.0; PARAMS_PER_BODY],
            inertial_bodies: inertial_bodies(&map),
            full_entries: full_entries(&map),
            rls_noise: 1e-4,
            resid_var: DVector::zeros(n),
            map,
        }
    }

    /// Number of adapted parameters.
    pub fn len(&self) -> usize {
        self.theta.len()
    }

    /// Whether nothing is adapted.
    pub fn is_empty(&self) -> bool {
        self.theta.is_empty()
    }

    /// Whether the law changes the covariance (RLS; the gradient law leaves it as
    /// [`new`](Self::new) or [`reset`](Self::reset) set it).
    pub fn uses_covariance(&self) -> bool {
        self.method == Method::Rls
    }

    /// The RLS covariance's storage (for snapshots): `len × len`, with its columns padded by
    /// zero rows to a whole number of vector lanes (the rank-one updates run in whole vectors).
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.p
    }

    /// Back to the state of [`new`](Self::new) with `theta0` (covariance, excitation and residual
    /// levels included). Allocates nothing.
    pub fn reset(&mut self, theta0: &DVector<f64>) {
        self.theta.copy_from(theta0);
        self.p.fill(0.0);
        for j in 0..self.scale.len() {
            self.p[(j, j)] = self.scale[j] * self.scale[j];
        }
        self.excitation.fill(0.0);
        self.resid_var.fill(0.0);
    }

    /// Restores θ and the covariance from a snapshot.
    pub fn restore(&mut self, theta: &DVector<f64>, p: &DMatrix<f64>) {
        self.theta.copy_from(theta);
        self.p.copy_from(p);
    }

    /// One adaptation step over `h` seconds. `yf` is `n × p`, `resid` the prediction error
    /// `τ̃` at the current θ (RLS, row by row: each row's error is brought to θ as the rows
    /// before it move it, and used up; on return it is not the error at the new θ). No
    /// allocation.
    pub fn step(&mut self, h: f64, yf: &DMatrix<f64>, resid: &mut [f64]) {
        let np = self.theta.len();
        let n = yf.nrows();
        if np == 0 || n == 0 {
            return;
        }
        match self.method {
            Method::Gradient => {
                // Γ per parameter: γ over a running mean of ‖Y_f,j‖² (Jacobi-preconditioned
                // gradient): every parameter converges at a rate set by γ alone, whatever its
                // units or how weakly the motion excites it.
                let law = GradientLaw {
                    yf: yf.as_slice(),
                    resid,
                    excitation: self.excitation.as_mut_slice(),
                    scale: self.scale.as_slice(),
                    theta: self.theta.as_mut_slice(),
                    scratch: &mut self.grad_scratch,
                };
                law.run(n, h, self.gamma);
            }
            Method::Rls => {
                if self.forgetting < 1.0 {
                    let tr = trace(&self.p);
                    // forgetting without excitation would blow P up: cap its trace at the start's
                    if tr < self.p0_trace {
                        self.p /= self.forgetting.powf(h / 1e-3);
                    }
                }
                let a = (-h / 1.0).exp();
                for r in 0..n {
                    let e2 = resid[r] * resid[r];
                    self.resid_var[r] = if self.resid_var[r] == 0.0 {
                        e2
                    } else {
                        a * self.resid_var[r] + (1.0 - a) * e2
                    };
                }
                // one joint row at a time, as column operations on contiguous slices (that the
                // compiler vectorises), one division per row
                let noise = self.rls_noise;
                let denoms = self.resid_var.as_slice();
                let rows = RlsRows {
                    yf: yf.as_slice(),
                    p: self.p.as_mut_slice(),
                    theta: self.theta.as_mut_slice(),
                    phi: self.phi.as_mut_slice(),
                    pphi: self.pphi.as_mut_slice(),
                    w: self.w.as_mut_slice(),
                };
                rows.run(n, resid, |r| noise.max(denoms[r]));
            }
        }
        self.project();
    }

    /// Keeps θ physical: masses positive, friction and armature non-negative, bodies of the
    /// inertial map physical (mass, PSD inertia about the COM, triangle inequalities).
    pub fn project(&mut self) {
        let np = self.theta.len();
        let mut touched_inertial = false;
        for j in 0..np {
            match self.map.kind[j] {
                kind @ (ThetaKind::Mass(_)
                | ThetaKind::Viscous
                | ThetaKind::Coulomb
                | ThetaKind::Armature
                | ThetaKind::Payload(_)) => {
                    // the physical range (params.rs: one place for scales and bounds)
                    let (lo, hi) = kind.bounds(self.map.nominal[j], self.scale[j]);
                    self.theta[j] = self.theta[j].clamp(lo, hi);
                }
                ThetaKind::Inertial(..) => touched_inertial = true,
                ThetaKind::Base => {}
            }
        }
        if touched_inertial {
            // π = b + A·θ as `ParamMap::to_full` forms it (the same sums in the same order), over
            // the flattened entries rather than the columns' lists
            let (pi, offset) = (self.pi_scratch.as_mut_slice(), self.map.offset.as_slice());
            flat_to_full(&self.full_entries, offset, self.theta.as_slice(), pi);
            let mut changed = false;
            for &(b, floor) in &self.inertial_bodies {
                self.block.copy_from_slice(
                    &self.pi_scratch.as_slice()[PARAMS_PER_BODY * b..PARAMS_PER_BODY * (b + 1)],
                );
                if project_physical(&mut self.block, floor) {
                    self.pi_scratch.as_mut_slice()[PARAMS_PER_BODY * b..PARAMS_PER_BODY * (b + 1)]
                        .copy_from_slice(&self.block);
                    changed = true;
                }
            }
            if changed {
                for j in 0..np {
                    if let ThetaKind::Inertial(b, k) = self.map.kind[j] {
                        self.theta[j] = self.pi_scratch[PARAMS_PER_BODY * b + k];
                    }
                }
            }
        }
    }
}

/// The trace of the covariance's `len × len` part (nalgebra's `trace`: the diagonal summed in
/// order from zero).
fn trace(p: &DMatrix<f64>) -> f64 {
    (0..p.ncols()).fold(0.0, |s, j| s + p[(j, j)])
}

/// `A`'s entries of `map` as `(index in π, column, coefficient)`, in `ParamMap::to_full`'s order
/// (columns in order, each column's entries in order); empty when the map has no inertial entry
/// (nothing for [`Adapter::project`] to form `π` for).
fn full_entries(map: &ParamMap) -> Vec<(usize, usize, f64)> {
    if !map
        .kind
        .iter()
        .any(|k| matches!(k, ThetaKind::Inertial(..)))
    {
        return Vec::new();
    }
    let entries = map.columns.iter().enumerate();
    entries
        .flat_map(|(j, col)| col.iter().map(move |&(i, c)| (i, j, c)))
        .collect()
}

/// `π = b + A·θ` over the entries of [`full_entries`]: `ParamMap::to_full`'s operations in its
/// order (`π = b`, then `π_i += c·θ_j` entry by entry), in one flat loop.
fn flat_to_full(entries: &[(usize, usize, f64)], offset: &[f64], theta: &[f64], pi: &mut [f64]) {
    pi.copy_from_slice(offset);
    for &(i, j, c) in entries {
        pi[i] += c * theta[j];
    }
}

/// The bodies of the map's inertial entries, each with its mass floor (a thousandth of its
/// nominal mass, at least 1e-6 kg): what [`Adapter::project`] keeps physical, fixed by the map.
fn inertial_bodies(map: &ParamMap) -> Vec<(usize, f64)> {
    let nominal_mass = |body: usize| {
        let mass = map
            .kind
            .iter()
            .position(|k| *k == ThetaKind::Inertial(body, 0));
        mass.map_or(1.0, |j| map.nominal[j].abs())
    };
    map.bodies_with_inertial_entries()
        .into_iter()
        .map(|b| (b, 1e-3 * nominal_mass(b).max(1e-3)))
        .collect()
}

/// The automatic contact detector (design.md, step 4): a residual computed with a **delayed**
/// parameter snapshot (so that a fast law cannot learn the contact away before it is seen),
/// compared with the level it had settled to.
#[derive(Debug, Clone)]
pub struct ContactDetector {
    /// Ratio of the residual to its settled level that declares contact.
    pub ratio: f64,
    /// Absolute floor of the threshold (N m).
    pub floor: f64,
    /// Time the residual must stay low before contact is released (s).
    pub release_s: f64,
    /// Learning time before the detector is armed (s): with wrong initial parameters the
    /// residual first shows the model error, which must be learnt before a rise can mean contact.
    pub arm_after_s: f64,
    elapsed: f64,
    fast: f64,
    baseline: f64,
    in_contact: bool,
    low_for: f64,
    started: bool,
}

impl ContactDetector {
    /// A detector with the given ratio and floor.
    pub fn new(ratio: f64, floor: f64, arm_after_s: f64) -> Self {
        Self {
            ratio,
            floor,
            release_s: 0.2,
            arm_after_s,
            elapsed: 0.0,
            fast: 0.0,
            baseline: 0.0,
            in_contact: false,
            low_for: 0.0,
            started: false,
        }
    }

    /// Feeds the norm of the delayed-parameter residual; returns whether contact is detected.
    pub fn update(&mut self, h: f64, residual_norm: f64) -> bool {
        if !self.started {
            self.fast = residual_norm;
            self.baseline = residual_norm;
            self.started = true;
        }
        // fast envelope: 10 ms
        let af = (-h / 0.01).exp();
        self.fast = af * self.fast + (1.0 - af) * residual_norm;
        self.elapsed += h;
        if self.elapsed < self.arm_after_s {
            // not armed yet: the level follows the residual both ways while the model is learnt
            let ab = (-h / 0.05).exp();
            self.baseline = ab * self.baseline + (1.0 - ab) * self.fast;
            return false;
        }
        let threshold = self.ratio * self.baseline + self.floor;
        if self.in_contact {
            if self.fast < 0.5 * threshold {
                self.low_for += h;
                if self.low_for >= self.release_s {
                    self.in_contact = false;
                }
            } else {
                self.low_for = 0.0;
            }
        } else if self.fast > threshold {
            self.in_contact = true;
            self.low_for = 0.0;
        } else {
            // settle: follow decreases within 50 ms, increases only over 2 s
            let tau = if self.fast < self.baseline { 0.05 } else { 2.0 };
            let ab = (-h / tau).exp();
            self.baseline = ab * self.baseline + (1.0 - ab) * self.fast;
        }
        self.in_contact
    }

    /// Whether contact is currently declared.
    pub fn in_contact(&self) -> bool {
        self.in_contact
    }
}

/// The guard that keeps adaptation from ending worse than no adaptation (issue 14, fault 2).
///
/// Noise in the regressor (errors in variables), model error no parameter explains or a contact
/// learnt before it was seen can drive θ̂ where it predicts worse than the starting θ₀. The guard
/// watches both on the same free-motion stream: the running mean square of the prediction error
/// at θ̂ (before each step: out of sample) and at θ₀, over [`AdaptationGuard::window_s`]. The
/// estimator then uses θ̂ only while its error is not above θ₀'s (with a small hysteresis), θ₀
/// otherwise; in contact or once frozen the last decision holds.
#[derive(Debug, Clone)]
pub struct AdaptationGuard {
    /// Averaging time of the two mean squares (s).
    pub window_s: f64,
    /// Relative margin the adapted error must beat θ₀'s by to be taken back after a rejection.
    pub hysteresis: f64,
    adapted: f64,
    nominal: f64,
    weight: f64,
    use_adapted: bool,
}

impl Default for AdaptationGuard {
    fn default() -> Self {
        Self {
            window_s: 2.0,
            hysteresis: 0.02,
            adapted: 0.0,
            nominal: 0.0,
            weight: 0.0,
            use_adapted: true,
        }
    }
}

impl AdaptationGuard {
    /// Back to the start (θ̂ trusted until the data say otherwise).
    pub fn reset(&mut self) {
        *self = Self {
            window_s: self.window_s,
            hysteresis: self.hysteresis,
            ..Self::default()
        };
    }

    /// One free-motion sample over `h` seconds: `‖τ̃(θ̂)‖²` before the step and `‖τ̃(θ₀)‖²`.
    pub fn observe(&mut self, h: f64, adapted_sq: f64, nominal_sq: f64) {
        if !(adapted_sq.is_finite() && nominal_sq.is_finite()) {
            self.use_adapted = false;
            return;
        }
        let a = (-h / self.window_s).exp();
        self.adapted = a * self.adapted + (1.0 - a) * adapted_sq;
        self.nominal = a * self.nominal + (1.0 - a) * nominal_sq;
        self.weight = a * self.weight + (1.0 - a);
        // some evidence (a fifth of the window's weight, ~0.45 s) before any decision
        if self.weight < 0.2 {
            return;
        }
        self.use_adapted = if self.use_adapted {
            self.adapted <= self.nominal
        } else {
            self.adapted < (1.0 - self.hysteresis) * self.nominal
        };
    }

    /// Whether θ̂ is in use (otherwise θ₀).
    pub fn use_adapted(&self) -> bool {
        self.use_adapted
    }

    /// The two running mean squares `(θ̂, θ₀)` ((N m)²).
    pub fn levels(&self) -> (f64, f64) {
        (self.adapted, self.nominal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (xorshift64*): uniform in [−1, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
            (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// The textbook row-by-row RLS with whole matrices (Ljung & Söderström 1983, §2.2: one
    /// scalar measurement at a time), for comparison: `used[r]` receives the error row `r`
    /// was updated with.
    fn reference(
        p: &mut DMatrix<f64>,
        yf: &DMatrix<f64>,
        noise: &[f64],
        theta: &mut DVector<f64>,
        resid: &mut DVector<f64>,
        used: &mut [f64],
    ) {
        for r in 0..yf.nrows() {
            let phi = yf.row(r).transpose();
            let pphi = &*p * &phi;
            let denom = noise[r] + phi.dot(&pphi);
            let gain = &pphi / denom;
            let e = resid[r];
            used[r] = e;
            *theta += &gain * e;
            *resid -= yf * &gain * e;
            *p -= &pphi * pphi.transpose() / denom;
        }
    }

    /// The RLS pass as it was before the skipped zero products and the padded, row-blocked
    /// covariance updates (every product formed, one column of `P` at a time, `p × p` storage, every row's
    /// error updated): what [`RlsRows::run_portable`] must give bit for bit.
    fn dense_rows(
        yfs: &[f64],
        n: usize,
        p: &mut [f64],
        theta: &mut [f64],
        resid: &mut [f64],
        used: &mut [f64],
        noise: impl Fn(usize) -> f64,
    ) {
        let np = theta.len();
        let (mut phi, mut pphi, mut w) = (vec![0.0; np], vec![0.0; np], vec![0.0; np]);
        let mut row_change = vec![0.0; n];
        let load_row = |r: usize, phi: &mut [f64]| {
            for (k, x) in phi.iter_mut().enumerate() {
                *x = yfs[r + k * n];
            }
        };
        load_row(0, &mut phi);
        axpy_columns(p, &phi, &mut pphi);
        for r in 0..n {
            let quad: f64 = phi.iter().zip(pphi.iter()).map(|(a, b)| a * b).sum();
            let inv = 1.0 / (noise(r) + quad);
            used[r] = resid[r];
            let gain = resid[r] * inv;
            for (t, k) in theta.iter_mut().zip(pphi.iter()) {
                *t += k * gain;
            }
            axpy_columns(yfs, &pphi, &mut row_change);
            for (res, d) in resid.iter_mut().zip(row_change.iter()) {
                *res -= d * gain;
            }
            let scale = inv.sqrt();
            for (wi, k) in w.iter_mut().zip(pphi.iter()) {
                *wi = k * scale;
            }
            if r + 1 < n {
                load_row(r + 1, &mut phi);
            } else {
                phi.fill(0.0);
            }
            pphi.fill(0.0);
            for ((col, wj), xj) in p.chunks_exact_mut(np).zip(w.iter()).zip(phi.iter()) {
                for ((c, wi), o) in col.iter_mut().zip(w.iter()).zip(pphi.iter_mut()) {
                    *c -= wi * wj;
                    if *xj != 0.0 {
                        *o += *c * xj;
                    }
                }
            }
        }
    }

    /// Buffers of one RLS state: P (padded rows), θ, and the scratch.
    struct State {
        p: DMatrix<f64>,
        theta: DVector<f64>,
        scratch: [Vec<f64>; 3],
    }

    impl State {
        fn new(p: &DMatrix<f64>, theta: DVector<f64>) -> Self {
            let np = theta.len();
            let ld = padded(np);
            let mut padded_p = DMatrix::zeros(ld, np);
            padded_p.rows_mut(0, np).copy_from(p);
            let scratch = [vec![0.0; np], vec![0.0; ld], vec![0.0; ld]];
            Self {
                p: padded_p,
                theta,
                scratch,
            }
        }

        fn rows<'a>(&'a mut self, yf: &'a DMatrix<f64>) -> RlsRows<'a> {
            let [phi, pphi, w] = &mut self.scratch;
            RlsRows {
                yf: yf.as_slice(),
                p: self.p.as_mut_slice(),
                theta: self.theta.as_mut_slice(),
                phi,
                pphi,
                w,
            }
        }
    }

    /// The row-block update gives the one-column-at-a-time loop's `P` and `P·x` bit for bit
    /// (lane counts from 0 to 18, so every block of 4 lanes and every remainder; zero
    /// and non-zero `x_j`, leading and trailing runs of zeros, an `x` all zero; padding rows
    /// kept zero).
    #[test]
    fn blocked_update_is_the_column_loop_bit_for_bit() {
        let mut rng = Rng(11);
        for (np, pattern) in (0..72).flat_map(|np| (0..4).map(move |k| (np, k))) {
            let ld = padded(np);
            let p0 = DMatrix::from_fn(np, np, |_, _| rng.next() * 1e2);
            let w: Vec<f64> = (0..ld)
                .map(|i| if i < np { rng.next() } else { 0.0 })
                .collect();
            let zero = |j: usize| match pattern {
                0 => j % 3 == 1,
                // a chain's rows: the parameters of the bodies before the joint are zero
                1 => j < np / 2 || j % 5 == 2,
                2 => j >= np / 3 && !j.is_multiple_of(4),
                _ => true,
            };
            let x: Vec<f64> = (0..np)
                .map(|j| if zero(j) { 0.0 } else { rng.next() })
                .collect();
            let (mut p_dense, mut out_dense) = (p0.clone(), vec![0.0; np]);
            for ((col, wj), xj) in p_dense
                .as_mut_slice()
                .chunks_exact_mut(np.max(1))
                .zip(&w)
                .zip(&x)
            {
                for ((c, wi), o) in col.iter_mut().zip(&w).zip(out_dense.iter_mut()) {
                    *c -= wi * wj;
                    if *xj != 0.0 {
                        *o += *c * xj;
                    }
                }
            }
            let mut p = DMatrix::zeros(ld, np);
            p.rows_mut(0, np).copy_from(&p0);
            let mut out = vec![f64::NAN; ld];
            update_columns(p.as_mut_slice(), &w, &x, &mut out);
            for j in 0..np {
                for i in 0..ld {
                    let want = if i < np { p_dense[(i, j)] } else { 0.0 };
                    assert_eq!(p[(i, j)].to_bits(), want.to_bits(), "np {np}: P[{i}, {j}]");
                }
            }
            for i in 0..ld {
                let want = if i < np { out_dense[i] } else { 0.0 };
                assert_eq!(out[i].to_bits(), want.to_bits(), "np {np}: (P·x)[{i}]");
            }
        }
    }

    /// Over 300 random steps of regressors shaped like a chain's (row r zero on the parameters of
    /// the bodies before joint r, and some entries zero), the adapter's RLS pass gives the dense
    /// pass's P, θ and the error each row was updated with bit for bit, keeps them within 1e-12
    /// (relative to the largest entry of each) of the textbook form and P exactly symmetric, and
    /// its AVX2 build (where the CPU has it) gives the portable build's numbers bit for bit.
    #[test]
    fn rls_rows_equal_the_textbook_form_and_the_portable_build() {
        let (n, np) = (7, 30);
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let p0 = DMatrix::from_fn(np, np, |i, j| if i == j { 1.0 + i as f64 } else { 0.0 });
        let theta0 = DVector::from_fn(np, |_, _| rng.next());
        let truth = DVector::from_fn(np, |_, _| rng.next());
        let mut p_ref = p0.clone();
        let mut th_ref = theta0.clone();
        let mut fast = State::new(&p0, theta0.clone());
        let mut portable = State::new(&p0, theta0.clone());
        let (mut p_dense, mut th_dense) = (p0.clone(), theta0);
        let noise: Vec<f64> = (0..n).map(|r| 0.5 * (1.0 + r as f64)).collect();
        let mut worst: f64 = 0.0;
        for k in 0..300 {
            let yf = DMatrix::from_fn(n, np, |r, j| {
                if j * n / np < r || (k + j) % 11 == 0 {
                    0.0
                } else {
                    rng.next() * (1.0 + j as f64 * 0.1)
                }
            });
            let meas = &yf * &truth + DVector::from_fn(n, |_, _| 0.5 * rng.next());
            let mut e_ref = &meas - &yf * &th_ref;
            let e_before = e_ref.amax();
            let mut e_fast = e_ref.as_slice().to_vec();
            let mut e_port = e_fast.clone();
            let mut e_dense = e_fast.clone();
            let (mut used_ref, mut used_dense) = (vec![0.0; n], vec![0.0; n]);
            reference(
                &mut p_ref,
                &yf,
                &noise,
                &mut th_ref,
                &mut e_ref,
                &mut used_ref,
            );
            fast.rows(&yf).run(n, &mut e_fast, |r| noise[r]);
            portable
                .rows(&yf)
                .run_portable(n, &mut e_port, |r| noise[r]);
            let ps = p_dense.as_mut_slice();
            let th = th_dense.as_mut_slice();
            dense_rows(
                yf.as_slice(),
                n,
                ps,
                th,
                &mut e_dense,
                &mut used_dense,
                |r| noise[r],
            );
            assert_eq!(fast.p, portable.p, "step {k}: P of the two builds");
            assert_eq!(fast.theta, portable.theta, "step {k}: θ of the two builds");
            assert_eq!(e_fast, e_port, "step {k}: errors of the two builds");
            // the skipped products and the blocked updates change no bit: P, θ and the error
            // each row was updated with (a row's error is left as it used it)
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let p_np = fast.p.rows(0, np).into_owned();
            assert_eq!(
                bits(p_np.as_slice()),
                bits(p_dense.as_slice()),
                "step {k}: P"
            );
            assert!(fast
                .p
                .rows(np, fast.p.nrows() - np)
                .iter()
                .all(|v| *v == 0.0));
            assert_eq!(
                bits(fast.theta.as_slice()),
                bits(th_dense.as_slice()),
                "step {k}: θ"
            );
            assert_eq!(bits(&e_fast), bits(&used_dense), "step {k}: errors used");
            let rel = |a: f64, b: f64, size: f64| (a - b).abs() / size;
            let (th_size, p_size) = (th_ref.amax(), p_ref.amax());
            // the errors after the step are differences of numbers of their size before it
            let e_size = e_ref.amax().max(e_before);
            for j in 0..np {
                worst = worst.max(rel(fast.theta[j], th_ref[j], th_size));
                for i in 0..np {
                    worst = worst.max(rel(fast.p[(i, j)], p_ref[(i, j)], p_size));
                    assert_eq!(fast.p[(i, j)], fast.p[(j, i)], "P symmetric");
                }
            }
            for r in 0..n {
                worst = worst.max(rel(e_fast[r], used_ref[r], e_size));
            }
            assert!(worst < 1e-12, "step {k}: relative difference {worst:e}");
        }
        // the steps did learn: θ near the truth the noise allows
        let err = (&fast.theta - &truth).amax();
        assert!(err < 0.05, "θ error {err}");
    }

    /// The gradient law as it was, column by column (`norm_squared`, `Iterator::sum`,
    /// `f64::clamp`): what [`GradientLaw`] must give bit for bit.
    #[allow(clippy::too_many_arguments)]
    fn gradient_columns(
        yf: &[f64],
        n: usize,
        resid: &[f64],
        excitation: &mut [f64],
        scale: &[f64],
        theta: &mut [f64],
        h: f64,
        gamma: f64,
    ) {
        let a = (-h / 0.5).exp();
        let mut dmax: f64 = 0.0;
        let cols = yf.chunks_exact(n);
        for (e, col) in excitation.iter_mut().zip(cols.clone()) {
            let c2 = norm_squared(col);
            *e = if *e == 0.0 {
                c2
            } else {
                a * *e + (1.0 - a) * c2
            };
            dmax = dmax.max(*e);
        }
        let mut steps = vec![0.0; theta.len()];
        for (((step, e), s), col) in steps.iter_mut().zip(&*excitation).zip(scale).zip(cols) {
            let g: f64 = col.iter().zip(resid.iter()).map(|(y, r)| y * r).sum();
            let d = h * gamma * g / (e + 1e-6 * dmax + 1e-300);
            *step = d.clamp(-0.02 * s, 0.02 * s);
        }
        for (t, d) in theta.iter_mut().zip(&steps) {
            *t += d;
        }
    }

    /// The gradient law's four-columns-at-a-time step gives the column loop's θ and excitation
    /// bit for bit: 1 to 12 rows (blocks of eight rows and none), 0 to 13 parameters (whole
    /// blocks of four columns and a tail), zero columns and zero rows, θ entries of ±0, steps
    /// that clamp and steps that do not, over several steps (the first, where the excitation
    /// starts, and later ones), and the AVX2 build the portable one.
    #[test]
    fn gradient_law_is_the_column_loop_bit_for_bit() {
        let mut rng = Rng(0x5eed);
        for (n, np) in (1..=12).flat_map(|n| (0..=13).map(move |np| (n, np))) {
            let scale: Vec<f64> = (0..np).map(|_| 0.1 + rng.next().abs()).collect();
            let mut theta: Vec<f64> = (0..np)
                .map(|j| match j % 5 {
                    0 => 0.0,
                    1 => -0.0,
                    _ => rng.next(),
                })
                .collect();
            let mut exc = vec![0.0; np];
            let (mut theta_ref, mut exc_ref) = (theta.clone(), exc.clone());
            let mut scratch = vec![f64::NAN; GradientLaw::scratch_len(np)];
            for step in 0..6 {
                let yf: Vec<f64> = (0..n * np)
                    .map(|i| {
                        let (r, c) = (i % n, i / n);
                        if c % 4 == 3 || r == step % n || (r + c) % 7 == 0 {
                            0.0
                        } else {
                            rng.next() * 10f64.powi((c % 5) as i32 - 2)
                        }
                    })
                    .collect();
                let resid: Vec<f64> = (0..n).map(|_| rng.next() * 5.0).collect();
                let (h, gamma) = (1e-3 * (1.0 + step as f64), 0.5 + 40.0 * rng.next().abs());
                gradient_columns(
                    &yf,
                    n,
                    &resid,
                    &mut exc_ref,
                    &scale,
                    &mut theta_ref,
                    h,
                    gamma,
                );
                let mut portable = (theta.clone(), exc.clone());
                fn law<'a>(
                    (yf, resid, scale): (&'a [f64], &'a [f64], &'a [f64]),
                    theta: &'a mut [f64],
                    excitation: &'a mut [f64],
                    scratch: &'a mut [f64],
                ) -> GradientLaw<'a> {
                    GradientLaw {
                        yf,
                        resid,
                        excitation,
                        scale,
                        theta,
                        scratch,
                    }
                }
                let inputs = (&yf[..], &resid[..], &scale[..]);
                law(inputs, &mut theta, &mut exc, &mut scratch).run(n, h, gamma);
                law(inputs, &mut portable.0, &mut portable.1, &mut scratch)
                    .run_portable(n, h, gamma);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&theta),
                    bits(&theta_ref),
                    "n {n}, p {np}, step {step}: θ"
                );
                assert_eq!(bits(&exc), bits(&exc_ref), "n {n}, p {np}, step {step}: e");
                assert_eq!(bits(&portable.0), bits(&theta), "n {n}, p {np}: builds");
            }
        }
    }

    /// The flattened `π = b + A·θ` of [`Adapter::project`] is `ParamMap::to_full`'s bit for bit
    /// on a map of inertial entries with other entries after them (friction combined),
    /// θ with ±0 entries and entries of mixed magnitudes; a map without inertial entries needs
    /// none.
    #[test]
    fn flat_full_parameters_are_to_full_bit_for_bit() {
        let model = crate::observer::observer_estimator::tests::two_link();
        let maps = [ParamMap::inertial(&model), ParamMap::friction(&model)];
        let map = ParamMap::combine(&model, &maps);
        assert!(full_entries(&ParamMap::masses(&model)).is_empty());
        assert!(full_entries(&maps[1]).is_empty());
        let mut rng = Rng(3);
        let entries = full_entries(&map);
        for k in 0..50 {
            let theta: Vec<f64> = (0..map.len())
                .map(|j| match (j + k) % 6 {
                    0 => 0.0,
                    1 => -0.0,
                    m => rng.next() * 10f64.powi(m as i32 - 3),
                })
                .collect();
            let mut want = DVector::zeros(map.offset.len());
            map.to_full(&theta, &mut want);
            let mut pi = DVector::from_element(map.offset.len(), f64::NAN);
            flat_to_full(&entries, map.offset.as_slice(), &theta, pi.as_mut_slice());
            let bits = |v: &DVector<f64>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&pi), bits(&want), "draw {k}");
        }
    }

    /// `norm_squared` sums as nalgebra does, bit for bit, at every length around its blocks of
    /// eight.
    #[test]
    fn norm_squared_is_nalgebras() {
        let mut rng = Rng(7);
        for len in 0..40 {
            let x: Vec<f64> = (0..len).map(|_| rng.next() * 1e3).collect();
            let v = DVector::from_column_slice(&x);
            assert_eq!(
                norm_squared(&x).to_bits(),
                v.norm_squared().to_bits(),
                "{len}"
            );
        }
    }
}
