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
#[inline]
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
/// `P −= w·wᵀ`, and of `out = P_new·x` summed over the columns in order. Row-block by row-block
/// rather than column by column, so that a block's `w` and `out` stay in registers across the
/// columns (loaded and stored once, not once per column).
#[inline(always)]
fn update_lanes<const B: usize>(
    cols: &mut [[f64; LANES]],
    i0: usize,
    w: &[f64],
    x: &[f64],
    out: &mut [[f64; LANES]],
) {
    let lanes = w.len() / LANES;
    let wl: [[f64; LANES]; B] =
        std::array::from_fn(|b| std::array::from_fn(|l| w[LANES * (i0 + b) + l]));
    let mut acc = [[0.0; LANES]; B];
    for ((col, &wj), &xj) in cols.chunks_exact_mut(lanes).zip(w).zip(x) {
        for ((c, wl), acc) in col[i0..i0 + B].iter_mut().zip(&wl).zip(acc.iter_mut()) {
            let mut v = *c;
            for l in 0..LANES {
                v[l] -= wl[l] * wj;
                acc[l] += v[l] * xj;
            }
            *c = v;
        }
    }
    out[i0..i0 + B].copy_from_slice(&acc);
}

/// `P −= w·wᵀ` over the columns of `p` (column-major, `padded` rows each), and `out = P_new·x`
/// summed column by column from zero, in the same pass over `P` (the next row's `Pφ`).
///
/// The sums are `axpy_columns`'s (the columns in order) with the products of the columns where
/// `x_j = 0` added rather than skipped: each is a ±0 (`P` is finite), and a sum started from +0
/// is never −0, so adding one changes no bit; every entry of `P` gets `c − w_i·w_j` as before.
#[inline(always)]
fn update_columns(p: &mut [f64], w: &[f64], x: &[f64], out: &mut [f64]) {
    let lanes = w.len() / LANES;
    let (cols, out) = (p.as_chunks_mut::<LANES>().0, out.as_chunks_mut::<LANES>().0);
    // blocks of 4 lanes (16 rows: 4 of `w`, 4 sums and the 2 broadcasts fit the 16 AVX2
    // registers), then 2, then 1
    let mut i0 = 0;
    while i0 + 4 <= lanes {
        update_lanes::<4>(cols, i0, w, x, out);
        i0 += 4;
    }
    if i0 + 2 <= lanes {
        update_lanes::<2>(cols, i0, w, x, out);
        i0 += 2;
    }
    if i0 < lanes {
        update_lanes::<1>(cols, i0, w, x, out);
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
    /// beyond `p`), `Y_f·Pφ` (`n`).
    phi: &'a mut [f64],
    pphi: &'a mut [f64],
    w: &'a mut [f64],
    row_change: &'a mut [f64],
    /// Per column of `Y_f`, one past its last non-zero row (`p`).
    rows_end: &'a mut [usize],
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
    /// the products with those entries are skipped (`φᵀPφ` over the non-zero `φ_j`, `Y_f·Pφ`
    /// over each column's rows up to its last non-zero one): each sum starts from +0 and a
    /// skipped term is a ±0, which leaves every such sum's bits as they were.
    #[inline(always)]
    fn run_portable(self, n: usize, resid: &mut [f64], noise: impl Fn(usize) -> f64) {
        let Self {
            yf: yfs,
            p,
            theta,
            phi,
            pphi,
            w,
            row_change,
            rows_end,
        } = self;
        let np = theta.len();
        for (end, col) in rows_end.iter_mut().zip(yfs.chunks_exact(n)) {
            *end = col.iter().rposition(|y| *y != 0.0).map_or(0, |i| i + 1);
        }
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
            if r + 1 < n {
                row_change[r + 1..].fill(0.0);
                for ((col, &end), k) in yfs.chunks_exact(n).zip(&*rows_end).zip(&pphi[..np]) {
                    if end > r + 1 && *k != 0.0 {
                        for (o, c) in row_change[r + 1..end].iter_mut().zip(&col[r + 1..end]) {
                            *o += c * k;
                        }
                    }
                }
                for (res, d) in resid[r + 1..].iter_mut().zip(&row_change[r + 1..]) {
                    *res -= d * gain;
                }
            }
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
    /// (`len`), Y_f·Pφ (`dof`), each column's rows (`len`).
    pphi: DVector<f64>,
    phi: DVector<f64>,
    w: DVector<f64>,
    row_change: DVector<f64>,
    rows_end: Vec<usize>,
    excitation: DVector<f64>,
    pi_scratch: DVector<f64>,
    block: [f64; PARAMS_PER_BODY],
    /// The bodies the map adapts inertial entries of, with their mass floors.
    inertial_bodies: Vec<(usize, f64)>,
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
            row_change: DVector::zeros(n),
            rows_end: vec![0; np],
            excitation: DVector::zeros(np),
            pi_scratch: DVector::zeros(nin),
            block: [0.0; PARAMS_PER_BODY],
            inertial_bodies: inertial_bodies(&map),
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
                let a = (-h / 0.5).exp();
                let mut dmax: f64 = 0.0;
                // Y_f column by column (contiguous: column-major)
                // (over slices: the same operations as nalgebra's iterators, which cost many
                // more instructions per entry here)
                let cols = yf.as_slice().chunks_exact(n);
                let excitation = self.excitation.as_mut_slice();
                for (e, col) in excitation.iter_mut().zip(cols.clone()) {
                    let c2 = norm_squared(col);
                    *e = if *e == 0.0 {
                        c2
                    } else {
                        a * *e + (1.0 - a) * c2
                    };
                    dmax = dmax.max(*e);
                }
                let steps = (self.pphi.as_mut_slice().iter_mut())
                    .zip(&*excitation)
                    .zip(self.scale.as_slice());
                for (((step, e), s), col) in steps.zip(cols) {
                    let g: f64 = col.iter().zip(resid.iter()).map(|(y, r)| y * r).sum();
                    let d = h * self.gamma * g / (e + 1e-6 * dmax + 1e-300);
                    *step = d.clamp(-0.02 * s, 0.02 * s);
                }
                for (t, d) in (self.theta.as_mut_slice().iter_mut()).zip(self.pphi.as_slice()) {
                    *t += d;
                }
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
                    row_change: self.row_change.as_mut_slice(),
                    rows_end: &mut self.rows_end,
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
            self.map
                .to_full(self.theta.as_slice(), &mut self.pi_scratch);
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
        scratch: [Vec<f64>; 4],
        rows_end: Vec<usize>,
    }

    impl State {
        fn new(p: &DMatrix<f64>, theta: DVector<f64>, n: usize) -> Self {
            let np = theta.len();
            let ld = padded(np);
            let mut padded_p = DMatrix::zeros(ld, np);
            padded_p.rows_mut(0, np).copy_from(p);
            let scratch = [vec![0.0; np], vec![0.0; ld], vec![0.0; ld], vec![0.0; n]];
            Self {
                p: padded_p,
                theta,
                scratch,
                rows_end: vec![0; np],
            }
        }

        fn rows<'a>(&'a mut self, yf: &'a DMatrix<f64>) -> RlsRows<'a> {
            let [phi, pphi, w, row_change] = &mut self.scratch;
            RlsRows {
                yf: yf.as_slice(),
                p: self.p.as_mut_slice(),
                theta: self.theta.as_mut_slice(),
                phi,
                pphi,
                w,
                row_change,
                rows_end: &mut self.rows_end,
            }
        }
    }

    /// The row-block update gives the one-column-at-a-time loop's `P` and `P·x` bit for bit
    /// (odd and even lane counts, zero and non-zero `x_j`, padding rows kept zero).
    #[test]
    fn blocked_update_is_the_column_loop_bit_for_bit() {
        let mut rng = Rng(11);
        for np in 0..12 {
            let ld = padded(np);
            let p0 = DMatrix::from_fn(np, np, |_, _| rng.next() * 1e2);
            let w: Vec<f64> = (0..ld)
                .map(|i| if i < np { rng.next() } else { 0.0 })
                .collect();
            let x: Vec<f64> = (0..np)
                .map(|j| if j % 3 == 1 { 0.0 } else { rng.next() })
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
        let mut fast = State::new(&p0, theta0.clone(), n);
        let mut portable = State::new(&p0, theta0.clone(), n);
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
