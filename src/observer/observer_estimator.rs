//! The observer estimator (the paper's eq. 15, Fig. 3): what the disturbance observer would see
//! in free motion if the model with parameters θ were the plant.
//!
//! With the DOB written in velocity form, `τ̂_d = Q[τ] − M_n·(s·Q)[q̇]`, the model's prediction of
//! it is `τ̂_d,model = Y_f·θ + y_f0 − M_n·(s·Q)[q̇]` with the **filtered regressor**
//!
//! ```text
//! Y_f  = (s·Q)[Y_p·A] − Q[Y_β·A]        y_f0 = (s·Q)[Y_p·b] − Q[Y_β·b]
//! ```
//!
//! (momentum form: `p = M(q)·q̇ = Y_p·π`, `β = Cᵀq̇ − g − τ_f = Y_β·π`, `π = A·θ + b`, so no `q̈`
//! is ever formed; design.md, step 4). The `M_n` terms of both sides are filtered alike and cancel
//! in the residual `τ̃ = Q[τ] − Y_f·θ − y_f0`, which is what the adapter and the contact gate use.
//!
//! [`ObserverEstimator`] owns the mapped momentum regressors and their three filter banks (`Q[τ]`,
//! `Q[Y_p·A | Y_p·b]`, `Q[Y_β·A | Y_β·b]`) and gives `Y_f`, `y_f0` and [`ObserverEstimator::predict`]
//! (one matrix–vector product). With θ fixed (an empty map) it is the fixed-parameter "DOB +
//! observer estimator" `τ̂_ext = (s·Q)[p] − Q[β] − Q[τ]`; with a first-order `Q` of cutoff
//! `K_O/2π` that is the generalized-momentum observer (unit-tested below).

use super::filter::{FilterOrder, InvalidCutoff, LowPass};
use crate::dynamics::params::ParamMap;
use crate::dynamics::{MappedMomentumRegressors, Workspace};
use crate::model::Model;
use nalgebra::{DMatrix, DVector};

/// The observer estimator of eq. 15. See the [module docs](self). Allocates in `new` only.
#[derive(Debug, Clone)]
pub struct ObserverEstimator {
    n: usize,
    np: usize,
    mapped: MappedMomentumRegressors,
    /// Channels of the filter banks: `[Y_p·A (column-major) | Y_p·b]` and likewise for β, at the
    /// current and at the previous sample (first-order hold between them).
    cur_p: Vec<f64>,
    cur_b: Vec<f64>,
    prev_p: Vec<f64>,
    prev_b: Vec<f64>,
    /// `(s·Q)[·]` of the `p` channels.
    sq_p: Vec<f64>,
    q_tau: LowPass,
    q_p: LowPass,
    q_b: LowPass,
    yf: DMatrix<f64>,
    yf0: Vec<f64>,
}

impl ObserverEstimator {
    /// The observer estimator of `model` adapting θ over `map` (empty: fixed parameters), with
    /// low-pass `Q` of the given cutoff and order.
    ///
    /// # Errors
    /// A cutoff that is not a positive finite frequency.
    pub fn new(
        model: &Model,
        map: &ParamMap,
        cutoff_hz: f64,
        order: FilterOrder,
    ) -> Result<Self, InvalidCutoff> {
        let n = model.dof();
        let np = map.len();
        let chan = n * np + n;
        Ok(Self {
            n,
            np,
            mapped: MappedMomentumRegressors::new(model, map),
            cur_p: vec![0.0; chan],
            cur_b: vec![0.0; chan],
            prev_p: vec![0.0; chan],
            prev_b: vec![0.0; chan],
            sq_p: vec![0.0; chan],
            q_tau: LowPass::new(n, cutoff_hz, order)?,
            q_p: LowPass::new(chan, cutoff_hz, order)?,
            q_b: LowPass::new(chan, cutoff_hz, order)?,
            yf: DMatrix::zeros(n, np),
            yf0: vec![0.0; n],
        })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.n
    }

    /// Number of adapted parameters (columns of `Y_f`).
    pub fn len(&self) -> usize {
        self.np
    }

    /// Whether θ is empty (fixed parameters).
    pub fn is_empty(&self) -> bool {
        self.np == 0
    }

    /// Changes the cutoff of every filter bank, keeping the states.
    ///
    /// # Errors
    /// A cutoff that is not a positive finite frequency.
    pub fn set_cutoff_hz(&mut self, hz: f64) -> Result<(), InvalidCutoff> {
        self.q_tau.set_cutoff_hz(hz)?;
        self.q_p.set_cutoff_hz(hz)?;
        self.q_b.set_cutoff_hz(hz)
    }

    /// The model side at a new sample: `Y_p·A`, `Y_p·b`, `Y_β·A`, `Y_β·b` at `(q, q̇)` (or `p`,
    /// `β` themselves when nothing adapts), from the recursion (one wrench per θ per body).
    pub fn load(&mut self, model: &Model, ws: &mut Workspace, q: &[f64], qd: &[f64]) {
        let (n, np) = (self.n, self.np);
        if np == 0 {
            let (p, b) = (&mut self.cur_p[..n], &mut self.cur_b[..n]);
            crate::dynamics::momentum_and_beta(model, ws, q, qd, p, b);
            return;
        }
        // straight into the channels: nothing else writes them, so the row-sparse form's
        // reset of the entries that can be non-zero is enough (the same values bit for bit)
        let (pa, p0) = self.cur_p.split_at_mut(n * np);
        let (ba, b0) = self.cur_b.split_at_mut(n * np);
        self.mapped
            .compute_into(model, ws, q, qd, pa, p0, ba, b0, true);
    }

    /// The model side [`load`](Self::load)ed into `other`, an observer estimator of the same
    /// model and map (at any cutoff), copied: what `load` at the same `(q, q̇)` gives, bit for
    /// bit, without the dynamics (several cutoffs over one log share one evaluation,
    /// [`super::Estimator::step_bank`]). Allocates nothing.
    ///
    /// # Panics
    /// If the two differ in joints or parameters (a programming error).
    pub fn load_from(&mut self, other: &ObserverEstimator) {
        self.cur_p.copy_from_slice(&other.cur_p);
        self.cur_b.copy_from_slice(&other.cur_b);
    }

    /// The model side given directly as the momentum `p` and `β` of a fixed-parameter model
    /// (only when θ is empty): for signals computed elsewhere.
    ///
    /// # Panics
    /// If θ is not empty or a length is not `dof` (programming errors).
    pub fn load_momentum(&mut self, p: &[f64], beta: &[f64]) {
        assert!(self.np == 0, "load_momentum: only with fixed parameters");
        self.cur_p.copy_from_slice(p);
        self.cur_b.copy_from_slice(beta);
    }

    /// `p̂ = Y_p·A·θ + Y_p·b` and `β̂ = Y_β·A·θ + Y_β·b` at the loaded sample.
    pub fn momentum(&self, theta: &DVector<f64>, p: &mut [f64], beta: &mut [f64]) {
        let (n, np) = (self.n, self.np);
        let th = theta.as_slice();
        affine_rows(&self.cur_p[..n * np], &self.cur_p[n * np..], th, |j, v| {
            p[j] = v
        });
        affine_rows(&self.cur_b[..n * np], &self.cur_b[n * np..], th, |j, v| {
            beta[j] = v
        });
    }

    /// Starts at the loaded (first) sample as if the motion had been balanced before it: the
    /// regressor banks in their steady state and `Q[τ]` at the model's `−β̂(θ)`, so that the
    /// start-up transient is neither an external torque nor learnt into θ (the momentum observer
    /// starts the same way, `r = 0`). `scratch` (length `dof`) receives `−β̂`.
    pub fn start(&mut self, theta: &DVector<f64>, p_hat: &mut [f64], beta_hat: &mut [f64]) {
        self.q_p.reset_to(&self.cur_p);
        self.q_b.reset_to(&self.cur_b);
        self.q_p.derivative_output_into(&self.cur_p, &mut self.sq_p);
        self.momentum(theta, p_hat, beta_hat);
        for b in beta_hat.iter_mut() {
            *b = -*b;
        }
        self.q_tau.reset_to(beta_hat);
        for b in beta_hat.iter_mut() {
            *b = -*b;
        }
        self.form_regressor();
        self.end_sample();
    }

    /// Advances the filter banks by `h`: `tau_held` acted over the step, the model side at its end
    /// was [`load`](Self::load)ed. Forms `Y_f` and `y_f0`. Allocates nothing.
    pub fn update(&mut self, h: f64, tau_held: &[f64]) {
        self.q_tau.step_zoh(h, tau_held);
        self.q_p.step_foh(h, &self.prev_p, &self.cur_p);
        self.q_b.step_foh(h, &self.prev_b, &self.cur_b);
        self.q_p.derivative_output_into(&self.cur_p, &mut self.sq_p);
        self.form_regressor();
        self.end_sample();
    }

    /// `Y_f = (s·Q)[Y_p·A] − Q[Y_β·A]`, `y_f0` likewise.
    fn form_regressor(&mut self) {
        let (n, np) = (self.n, self.np);
        let qb = self.q_b.output();
        for (y, (s, b)) in self
            .yf
            .as_mut_slice()
            .iter_mut()
            .zip(self.sq_p.iter().zip(qb))
        {
            *y = s - b;
        }
        for j in 0..n {
            self.yf0[j] = self.sq_p[n * np + j] - qb[n * np + j];
        }
    }

    fn end_sample(&mut self) {
        self.prev_p.copy_from_slice(&self.cur_p);
        self.prev_b.copy_from_slice(&self.cur_b);
    }

    /// The filtered regressor `Y_f` (`dof × len`).
    pub fn regressor(&self) -> &DMatrix<f64> {
        &self.yf
    }

    /// The fixed part `y_f0` (what θ does not cover).
    pub fn offset(&self) -> &[f64] {
        &self.yf0
    }

    /// The filtered torque `Q[τ]`.
    pub fn filtered_torque(&self) -> &[f64] {
        self.q_tau.output()
    }

    /// Eq. 15 without its `M_n` term: `Y_f·θ + y_f0`, one matrix–vector product.
    pub fn predict(&self, theta: &DVector<f64>, out: &mut [f64]) {
        affine_rows(self.yf.as_slice(), &self.yf0, theta.as_slice(), |j, m| {
            out[j] = m
        });
    }

    /// The prediction error `τ̃ = Q[τ] − Y_f·θ − y_f0` (eqs. 16–17's error signal).
    pub fn residual(&self, theta: &DVector<f64>, out: &mut [f64]) {
        self.predict(theta, out);
        for (o, qt) in out.iter_mut().zip(self.q_tau.output()) {
            *o = qt - *o;
        }
    }

    /// `‖τ̃‖` at parameters `theta`, without a buffer.
    pub fn residual_norm(&self, theta: &DVector<f64>) -> f64 {
        let qt = self.q_tau.output();
        let mut rn = 0.0;
        affine_rows(self.yf.as_slice(), &self.yf0, theta.as_slice(), |j, m| {
            let e = qt[j] - m;
            rn += e * e;
        });
        rn.sqrt()
    }

    /// `(‖τ̃(a)‖, ‖τ̃(b)‖)`: two [`residual_norm`](Self::residual_norm)s in one pass over `Y_f`
    /// (the same numbers, bit for bit).
    pub fn residual_norms(&self, a: &DVector<f64>, b: &DVector<f64>) -> (f64, f64) {
        let qt = self.q_tau.output();
        let mut rn = [0.0; 2];
        let thetas = [a.as_slice(), b.as_slice()];
        affine_rows_many(self.yf.as_slice(), &self.yf0, thetas, |j, m| {
            for (r, m) in rn.iter_mut().zip(m) {
                let e = qt[j] - m;
                *r += e * e;
            }
        });
        (rn[0].sqrt(), rn[1].sqrt())
    }

    /// [`residual`](Self::residual) at `theta` into `out` and
    /// [`residual_norms`](Self::residual_norms) at `a` and `b`, in one pass over `Y_f` (the
    /// same numbers, bit for bit: each row's three sums are the ones the separate passes form).
    pub fn residual_and_norms(
        &self,
        theta: &DVector<f64>,
        a: &DVector<f64>,
        b: &DVector<f64>,
        out: &mut [f64],
    ) -> (f64, f64) {
        let qt = self.q_tau.output();
        let mut rn = [0.0; 2];
        let thetas = [theta.as_slice(), a.as_slice(), b.as_slice()];
        affine_rows_many(self.yf.as_slice(), &self.yf0, thetas, |j, [m, ma, mb]| {
            out[j] = qt[j] - m;
            for (r, m) in rn.iter_mut().zip([ma, mb]) {
                let e = qt[j] - m;
                *r += e * e;
            }
        });
        (rn[0].sqrt(), rn[1].sqrt())
    }
}

/// `each(j, y0[j] + Σ_c Y[j, c]·θ[c])` for every row `j` in order, `Y` column-major with
/// `y0.len()` rows: each row summed as `((y0 + Y[j,0]·θ0) + Y[j,1]·θ1) + …`, the row-by-row
/// product's operations in its order (the same numbers bit for bit), but over blocks of 4 rows
/// and one of the 1 to 3 left, walked by columns, so that `Y` is read contiguously and a block's rows go through
/// the vector unit together (the tick runs three or four of these over the 7 × 70 `Y_f`).
#[inline]
fn affine_rows(y: &[f64], y0: &[f64], theta: &[f64], mut each: impl FnMut(usize, f64)) {
    affine_rows_many(y, y0, [theta], |j, [m]| each(j, m));
}

/// [`affine_rows`] for `K` parameter vectors at once, `each(j, [row j's sum at each θ])`: one
/// pass over `Y` for all, each sum the one [`affine_rows`] forms (the same operations in the
/// same order).
///
/// On an x86-64 CPU with AVX2 (detected at run time) the blocks are compiled for it: a block of
/// four rows in one vector instead of two, each row's multiplications and additions the same and
/// in the same order (element-wise; no fused multiply–add), so the same numbers bit for bit.
#[inline]
fn affine_rows_many<const K: usize>(
    y: &[f64],
    y0: &[f64],
    thetas: [&[f64]; K],
    each: impl FnMut(usize, [f64; K]),
) {
    #[cfg(target_arch = "x86_64")]
    if !thetas[0].is_empty() && std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked on the line above.
        unsafe { affine_rows_many_avx2(y, y0, thetas, each) };
        return;
    }
    affine_rows_many_portable(y, y0, thetas, each);
}

/// [`affine_rows_many`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn affine_rows_many_avx2<const K: usize>(
    y: &[f64],
    y0: &[f64],
    thetas: [&[f64]; K],
    each: impl FnMut(usize, [f64; K]),
) {
    affine_rows_many_portable(y, y0, thetas, each);
}

/// [`affine_rows_many`] for any CPU (inlined into [`affine_rows_many_avx2`], which compiles it
/// for AVX2).
#[inline(always)]
fn affine_rows_many_portable<const K: usize>(
    y: &[f64],
    y0: &[f64],
    thetas: [&[f64]; K],
    mut each: impl FnMut(usize, [f64; K]),
) {
    let n = y0.len();
    let np = thetas.first().map_or(0, |t| t.len());
    debug_assert!(
        thetas.iter().all(|t| t.len() == np),
        "affine_rows: θ lengths"
    );
    debug_assert_eq!(y.len(), n * np, "affine_rows: Y is not n × len(θ)");
    if np == 0 {
        // Nothing adapted (the fixed tick, `estimate` without `--adapt`): the sum is `y0` itself,
        // without the blocks' set-up.
        for (j, &v) in y0.iter().enumerate() {
            each(j, [v; K]);
        }
        return;
    }
    let mut j0 = 0;
    while j0 < n {
        let left = n - j0;
        // blocks of 4 rows, then the 1 to 3 left in one block (7 joints: 2 passes, not 3)
        match left {
            4.. => affine_block::<4, K>(y, y0, thetas, j0, &mut each),
            3 => affine_block::<3, K>(y, y0, thetas, j0, &mut each),
            2 => affine_block::<2, K>(y, y0, thetas, j0, &mut each),
            _ => affine_block::<1, K>(y, y0, thetas, j0, &mut each),
        }
        j0 += left.min(4);
    }
}

/// Rows `j0..j0 + B` of [`affine_rows_many`].
#[inline(always)]
fn affine_block<const B: usize, const K: usize>(
    y: &[f64],
    y0: &[f64],
    thetas: [&[f64]; K],
    j0: usize,
    each: &mut impl FnMut(usize, [f64; K]),
) {
    let n = y0.len();
    let np = thetas[0].len();
    let thetas = thetas.map(|t| &t[..np]);
    let mut acc = [[0.0; B]; K];
    for a in acc.iter_mut() {
        a.copy_from_slice(&y0[j0..j0 + B]);
    }
    for (c, col) in y.chunks_exact(n).enumerate().take(np) {
        let col: &[f64; B] = col[j0..j0 + B].try_into().expect("a block of B rows");
        for (a, theta) in acc.iter_mut().zip(thetas) {
            let t = theta[c];
            for (a, &v) in a.iter_mut().zip(col) {
                *a += v * t;
            }
        }
    }
    for i in 0..B {
        each(j0 + i, std::array::from_fn(|k| acc[k][i]));
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::dynamics::params::ParamMap;
    use crate::model::{BuildOptions, Model};
    use crate::observer::dob::{MomentumObserver, TorqueObserver};

    /// A planar two-link arm (also used by `adapt`'s tests).
    pub(crate) fn two_link() -> Model {
        let urdf = r#"<robot name="two">
          <link name="base"/>
          <link name="a"><inertial><origin xyz="0 0 -0.3"/><mass value="1.5"/>
            <inertia ixx="0.02" iyy="0.02" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial></link>
          <link name="b"><inertial><origin xyz="0 0 -0.2"/><mass value="0.7"/>
            <inertia ixx="0.01" iyy="0.01" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial></link>
          <joint name="j1" type="continuous"><parent link="base"/><child link="a"/>
            <axis xyz="1 0 0"/></joint>
          <joint name="j2" type="continuous"><parent link="a"/><child link="b"/>
            <origin xyz="0 0 -0.6"/><axis xyz="1 0 0"/></joint>
        </robot>"#;
        Model::from_urdf_str(urdf, "two.urdf", &BuildOptions::default()).unwrap()
    }

    /// The blocked product gives the row-by-row `y0[j] + Σ_c Y[j, c]·θ[c]` bit for bit, over
    /// row counts around the block sizes and column counts from none up, for one θ and for two
    /// at once.
    #[test]
    fn affine_rows_is_the_row_by_row_product_bit_for_bit() {
        for n in 0..11 {
            for np in [0, 1, 3, 8] {
                let f = |i: usize, s: f64| {
                    (s * i as f64 + 0.3).sin() * 1e3f64.powf((s * i as f64).cos())
                };
                let y: Vec<f64> = (0..n * np).map(|i| f(i, 0.7)).collect();
                let y0: Vec<f64> = (0..n).map(|i| f(i, 1.9)).collect();
                let theta: Vec<f64> = (0..np).map(|i| f(i, 2.3)).collect();
                let theta2: Vec<f64> = (0..np).map(|i| f(i, 3.1)).collect();
                let mut got = vec![f64::NAN; n];
                let mut got2 = vec![[f64::NAN; 2]; n];
                affine_rows(&y, &y0, &theta, |j, v| got[j] = v);
                affine_rows_many(&y, &y0, [&theta, &theta2], |j, v| got2[j] = v);
                for j in 0..n {
                    let (mut m, mut m2) = (y0[j], y0[j]);
                    for c in 0..np {
                        m += y[c * n + j] * theta[c];
                        m2 += y[c * n + j] * theta2[c];
                    }
                    assert_eq!(got[j].to_bits(), m.to_bits(), "n {n}, np {np}, row {j}");
                    assert_eq!(got2[j][0].to_bits(), m.to_bits(), "n {n}, np {np}, row {j}");
                    assert_eq!(
                        got2[j][1].to_bits(),
                        m2.to_bits(),
                        "n {n}, np {np}, row {j}"
                    );
                }
            }
        }
    }

    /// Fed `p`, `β` directly (fixed parameters), first order, same cutoff: `predict − Q[τ]` is the
    /// momentum observer's residual to rounding (one core, two faces).
    #[test]
    fn first_order_with_fixed_parameters_is_the_momentum_observer() {
        let model = two_link();
        let empty = ParamMap::combine(&model, &[]);
        let (n, hz, h) = (2, 15.0, 1e-3);
        let mut a = ObserverEstimator::new(&model, &empty, hz, FilterOrder::First).unwrap();
        let mut b = MomentumObserver::new(n, hz);
        let sig = |t: f64| -> ([f64; 2], [f64; 2], [f64; 2]) {
            let tau = [(3.0 * t).sin(), 0.5];
            let beta = [-(2.0 * t).cos(), 0.3 * t];
            let p = [0.2 * t * t, (t).sin()];
            (tau, beta, p)
        };
        let theta = DVector::zeros(0);
        let (tau, beta, p) = sig(0.0);
        let (mut ph, mut bh) = ([0.0; 2], [0.0; 2]);
        a.load_momentum(&p, &beta);
        a.start(&theta, &mut ph, &mut bh);
        b.reset(&tau, &p, &beta);
        let mut tau_prev = tau;
        let mut pred = [0.0; 2];
        for k in 1..1000 {
            let t = k as f64 * h;
            let (tau, beta, p) = sig(t);
            a.load_momentum(&p, &beta);
            a.update(h, &tau_prev);
            b.update(h, &tau_prev, &p, &beta);
            a.predict(&theta, &mut pred);
            for j in 0..n {
                let ext = pred[j] - a.filtered_torque()[j];
                assert!(
                    (ext - b.tau_ext()[j]).abs() < 1e-9,
                    "t {t}: {ext} vs {}",
                    b.tau_ext()[j]
                );
            }
            tau_prev = tau;
        }
    }

    /// With a map, `Y_f·θ + y_f0` at the model's own θ equals the fixed-parameter estimator's
    /// `y_f0` on the same motion (the map only re-expresses π), and the residual is linear in θ.
    #[test]
    fn mapped_prediction_equals_the_fixed_model_and_is_linear_in_theta() {
        let model = two_link();
        let map = ParamMap::masses(&model);
        let empty = ParamMap::combine(&model, &[]);
        let mut ws = Workspace::new(&model);
        let order = FilterOrder::Second;
        let mut mapped = ObserverEstimator::new(&model, &map, 12.0, order).unwrap();
        let mut fixed = ObserverEstimator::new(&model, &empty, 12.0, order).unwrap();
        let theta = map.nominal.clone();
        let none = DVector::zeros(0);
        let h = 1e-3;
        let (mut ph, mut bh) = ([0.0; 2], [0.0; 2]);
        for k in 0..400 {
            let t = k as f64 * h;
            let q = [0.4 * (2.0 * t).sin(), -0.3 * (3.0 * t).cos()];
            let qd = [0.8 * (2.0 * t).cos(), 0.9 * (3.0 * t).sin()];
            let tau = [0.1 * t, -0.2];
            mapped.load(&model, &mut ws, &q, &qd);
            fixed.load(&model, &mut ws, &q, &qd);
            if k == 0 {
                mapped.start(&theta, &mut ph, &mut bh);
                fixed.start(&none, &mut ph, &mut bh);
            } else {
                mapped.update(h, &tau);
                fixed.update(h, &tau);
            }
            let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
            mapped.predict(&theta, &mut a);
            fixed.predict(&none, &mut b);
            for j in 0..2 {
                assert!((a[j] - b[j]).abs() < 1e-9 * (1.0 + b[j].abs()), "k {k}");
            }
            // residual(θ + δ) = residual(θ) − Y_f δ
            let delta = DVector::from_vec(vec![0.3, -0.1]);
            let (mut r0, mut r1) = ([0.0; 2], [0.0; 2]);
            mapped.residual(&theta, &mut r0);
            mapped.residual(&(&theta + &delta), &mut r1);
            let yd = mapped.regressor() * &delta;
            for j in 0..2 {
                assert!((r0[j] - yd[j] - r1[j]).abs() < 1e-9 * (1.0 + r0[j].abs()));
            }
            let norm = (r0[0] * r0[0] + r0[1] * r0[1]).sqrt();
            assert!((mapped.residual_norm(&theta) - norm).abs() <= 1e-12 * (1.0 + norm));
            let other = &theta + &delta;
            let both = mapped.residual_norms(&theta, &other);
            let each = (mapped.residual_norm(&theta), mapped.residual_norm(&other));
            assert_eq!(
                (both.0.to_bits(), both.1.to_bits()),
                (each.0.to_bits(), each.1.to_bits())
            );
            // τ̃ and both norms in one pass: the separate passes' numbers bit for bit
            let mut r2 = [f64::NAN; 2];
            let all = mapped.residual_and_norms(&other, &theta, &other, &mut r2);
            mapped.residual(&other, &mut r1);
            assert_eq!(r2.map(f64::to_bits), r1.map(f64::to_bits), "k {k}: τ̃");
            assert_eq!(
                (all.0.to_bits(), all.1.to_bits()),
                (each.0.to_bits(), each.1.to_bits())
            );
        }
    }
}
