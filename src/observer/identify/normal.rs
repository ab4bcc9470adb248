//! Streaming normal equations of the identification (issue 17, "identification at scale"): the
//! interval equations of [`super`] are formed a chunk of rows at a time, low-passed, and folded
//! into one `N_j = Σ a aᵀ`, `r_j = Σ a y`, `e_j = Σ y²` per joint; the stacked regressor is never
//! held. Memory is `O(chunk · nonzeros per joint row)`, whatever the length of the log.
//!
//! The zero-phase filter is not causal, so each chunk is extended by an overlap on both sides
//! that is filtered and then dropped: the filter's transient decays as `exp(−t·2π·f_c/√2)`, and
//! [`overlap_rows`] rows make it smaller than 1e-9 of the signal (the chunked result equals the
//! whole-log one to that level, tested).
//!
//! Only the entries of a joint's row that can be non-zero are stored and multiplied: joint j's
//! momentum depends only on the bodies it supports (and on its own friction), which for a tree
//! is a small part of θ. The pattern is found from the regressors at random states, and the
//! sums are kept over it (`np_j × np_j` per joint, not `np × np`: on a 30-joint tree with every
//! inertial parameter, about 1 MB instead of 31 MB per set of sums), the chunk's buffers reused.
//!
//! A channel delay only moves the torque: the right-hand side is formed for every candidate delay
//! at once while the regressor columns (the expensive part) are formed once.
//!
//! A chunk's rows are formed, and its joints' sums multiplied, on rayon's threads (issue 17's
//! 2 s target); every sum is bit for bit the one a single thread gives ([`accumulate`]).

use super::filter::zero_phase_lowpass_columns_kept;
use crate::dynamics::params::{random_state, SplitMix};
use crate::dynamics::{
    momentum_regressors, MappedLayout, MappedMomentumRegressors, ParamMap, Workspace,
};
use crate::io::joint_log::Sample;
use crate::model::{Model, Slot};
use nalgebra::{DMatrix, DMatrixView, DVector, DVectorView, Dyn};

/// The normal equations of one segment of the window (the fit part, or the held-out part).
/// Joint j's sums are over its pattern only (the θ columns its rows can touch,
/// [`Segment::pattern`]): `np_j × np_j`, not `np × np`.
#[derive(Clone, Debug)]
pub(super) struct Segment {
    /// Equation rows (intervals) folded in.
    pub m: usize,
    /// Per joint: the θ columns (in scaled parameters) its sums are over.
    pub pattern: Vec<Vec<usize>>,
    /// Per joint: `Σ a aᵀ` over its pattern.
    pub nj: Vec<DMatrix<f64>>,
    /// Per delay, per joint: `Σ a y` over its pattern.
    pub rj: Vec<Vec<DVector<f64>>>,
    /// Per delay, per joint: `Σ y²` (`y` = right-hand side minus the fixed part).
    pub ej: Vec<Vec<f64>>,
    /// Per delay, per joint: `Σ (h·τ/h̄)²`, the filtered torque's own square sum.
    pub tj: Vec<Vec<f64>>,
    /// The same sums weighted by `w = q̇_j²` at each equation row (for the residual's variance
    /// as a function of speed, [`Segment::residual_variance_model`]): `Σ w a aᵀ` per joint.
    pub nw: Vec<DMatrix<f64>>,
    /// Per delay, per joint: `Σ w a y`.
    pub rw: Vec<Vec<DVector<f64>>>,
    /// Per delay, per joint: `Σ w y²`.
    pub ew: Vec<Vec<f64>>,
    /// Per joint: `Σ w`.
    pub w1: Vec<f64>,
    /// Per joint: `Σ w²`.
    pub w2: Vec<f64>,
}

impl Segment {
    fn new(pattern: &[Vec<usize>], nd: usize) -> Self {
        let n = pattern.len();
        let mats: Vec<DMatrix<f64>> = pattern
            .iter()
            .map(|p| DMatrix::zeros(p.len(), p.len()))
            .collect();
        let vecs: Vec<DVector<f64>> = pattern.iter().map(|p| DVector::zeros(p.len())).collect();
        Self {
            m: 0,
            pattern: pattern.to_vec(),
            nj: mats.clone(),
            rj: vec![vecs.clone(); nd],
            ej: vec![vec![0.0; n]; nd],
            tj: vec![vec![0.0; n]; nd],
            nw: mats,
            rw: vec![vecs; nd],
            ew: vec![vec![0.0; n]; nd],
            w1: vec![0.0; n],
            w2: vec![0.0; n],
        }
    }

    /// The sum of two segments (the whole window).
    pub fn plus(&self, other: &Segment) -> Segment {
        let mut s = self.clone();
        s.add(other);
        s
    }

    /// Adds `other`'s sums to these.
    fn add(&mut self, other: &Segment) {
        self.m += other.m;
        for j in 0..self.nj.len() {
            self.nj[j] += &other.nj[j];
            self.nw[j] += &other.nw[j];
            self.w1[j] += other.w1[j];
            self.w2[j] += other.w2[j];
        }
        for d in 0..self.rj.len() {
            for j in 0..self.nj.len() {
                self.rj[d][j] += &other.rj[d][j];
                self.ej[d][j] += other.ej[d][j];
                self.tj[d][j] += other.tj[d][j];
                self.rw[d][j] += &other.rw[d][j];
                self.ew[d][j] += other.ew[d][j];
            }
        }
    }

    /// Bytes held by the sums (for [`CHUNK_SUMS_BUDGET`]).
    fn bytes(&self) -> usize {
        let mats: usize = self.nj.iter().map(|m| 2 * m.len()).sum();
        let vecs: usize = self.rj.iter().flatten().map(|v| 2 * v.len()).sum();
        8 * (mats + vecs + 5 * self.rj.len() * self.nj.len())
    }

    /// `z` on joint `j`'s pattern.
    fn gather(&self, j: usize, z: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(self.pattern[j].len(), self.pattern[j].iter().map(|&c| z[c]))
    }

    /// `Σ_j w_j²·N_j`, scattered into the full `np × np`.
    pub fn weighted_normal(&self, np: usize, weights: &[f64]) -> DMatrix<f64> {
        let mut nm = DMatrix::zeros(np, np);
        for (j, w) in weights.iter().enumerate() {
            let (pat, nj, w2) = (&self.pattern[j], &self.nj[j], w * w);
            for (b, &cb) in pat.iter().enumerate() {
                for (a, &ca) in pat.iter().enumerate() {
                    nm[(ca, cb)] += w2 * nj[(a, b)];
                }
            }
        }
        nm
    }

    /// `Σ_j w_j²·r_j` at delay `d`, scattered into the full `np`.
    pub fn weighted_rhs(&self, np: usize, d: usize, weights: &[f64]) -> DVector<f64> {
        let mut g = DVector::zeros(np);
        for (j, w) in weights.iter().enumerate() {
            for (a, &c) in self.pattern[j].iter().enumerate() {
                g[c] += w * w * self.rj[d][j][a];
            }
        }
        g
    }

    /// The residual's variance of joint `j` as a function of its speed, `c0 + c1·q̇_j²`
    /// (N² m², N² m² s²), fitted by least squares to the squared residuals at `z`, delay `d`
    /// (`Σ r²` and `Σ q̇² r²` follow from the accumulated sums without the rows); `c1 ≥ 0`,
    /// `c0 > 0`.
    pub fn residual_variance_model(&self, d: usize, j: usize, z: &DVector<f64>) -> [f64; 2] {
        let m = self.m.max(1) as f64;
        let s0 = self.rss(d, j, z);
        let zj = self.gather(j, z);
        let sw =
            (self.ew[d][j] - 2.0 * self.rw[d][j].dot(&zj) + zj.dot(&(&self.nw[j] * &zj))).max(0.0);
        crate::observer::uncertainty::variance_model(m, self.w1[j], self.w2[j], s0, sw)
    }

    /// Residual sum of squares of joint `j` at scaled parameters `z`, delay `d`.
    pub fn rss(&self, d: usize, j: usize, z: &DVector<f64>) -> f64 {
        let zj = self.gather(j, z);
        (self.ej[d][j] - 2.0 * self.rj[d][j].dot(&zj) + zj.dot(&(&self.nj[j] * &zj))).max(0.0)
    }
}

/// What [`accumulate`] needs besides the model and the rows.
#[derive(Clone, Debug)]
pub(super) struct Setup<'a> {
    /// The parameter map.
    pub map: &'a ParamMap,
    /// Scale of each θ (the equations are in `z = θ / scale`).
    pub scale: &'a [f64],
    /// Cutoff of the zero-phase low-pass (Hz).
    pub filter_hz: f64,
    /// Candidate delays of τ behind the kinematics (s): τ is read at `t + delay`.
    pub delays: &'a [f64],
    /// Equation rows from this one on go to the second segment (`usize::MAX`: none).
    pub split: usize,
    /// Core rows per chunk (0: automatic).
    pub chunk: usize,
}

/// The most memory [`accumulate`] spends on keeping each chunk's own sums (for the contact check
/// of [`super::contact_suspects`]); past it, chunks are only folded into the segments.
pub(super) const CHUNK_SUMS_BUDGET: usize = 128 << 20;

/// One chunk's own normal equations, with the times of its first and last equation rows.
#[derive(Clone, Debug)]
pub(super) struct ChunkSums {
    /// `[t_first, t_last]` (s).
    pub window: [f64; 2],
    /// The chunk's sums.
    pub sums: Segment,
}

/// Rows of overlap that make the zero-phase filter's edge transient negligible (< 1e-9).
pub(super) fn overlap_rows(filter_hz: f64, h: f64) -> usize {
    // 2nd-order Butterworth: envelope exp(−ω_c t / √2); ln(1e9) ≈ 20.7
    let tau = std::f64::consts::SQRT_2 / (2.0 * std::f64::consts::PI * filter_hz);
    ((22.0 * tau / h).ceil() as usize).max(8)
}

/// The sparsity pattern of `Y_p·A` and `Y_β·A`: for each joint, the θ columns that can be
/// non-zero (union over a few random states and the first row).
fn row_pattern(model: &Model, map: &ParamMap, first: &Sample) -> Vec<Vec<usize>> {
    let (n, np, p) = (model.dof(), map.len(), model.nparams());
    let mut ws = Workspace::new(model);
    let (mut yp, mut yb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
    let (mut ypa, mut yba) = (DMatrix::zeros(n, np), DMatrix::zeros(n, np));
    let mut off = vec![0.0; n];
    let mut used = vec![vec![false; np]; n];
    let mut rng = SplitMix(0x1d3a_7c11);
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for probe in 0..4 {
        if probe == 0 {
            q.copy_from_slice(first.q.as_slice());
            qd.iter_mut().for_each(|v| *v = 0.3);
        } else {
            random_state(model, &mut rng, &mut q, &mut qd, &mut qdd);
        }
        momentum_regressors(model, &mut ws, &q, &qd, &mut yp, &mut yb);
        map.apply(&yp, &mut ypa, &mut off);
        map.apply(&yb, &mut yba, &mut off);
        for j in 0..n {
            for c in 0..np {
                used[j][c] |= ypa[(j, c)] != 0.0 || yba[(j, c)] != 0.0;
            }
        }
    }
    // a joint's own friction and armature columns always (a Stribeck basis can vanish at the
    // probes' speeds)
    for (c, col) in map.columns.iter().enumerate() {
        for &(i, _) in col {
            if i >= model.layout().inertial_len() {
                if let Slot::Friction { joint, .. } | Slot::Armature { joint } =
                    model.layout().slot(i)
                {
                    used[joint][c] = true;
                }
            }
        }
    }
    used.iter()
        .map(|u| (0..np).filter(|&c| u[c]).collect())
        .collect()
}

/// Linear interpolation of τ_j at time `t` over all samples (held at the ends).
fn tau_at(samples: &[Sample], t: f64, j: usize) -> f64 {
    let k = samples.partition_point(|s| s.t <= t);
    if k == 0 {
        return samples[0].tau[j];
    }
    if k >= samples.len() {
        return samples[samples.len() - 1].tau[j];
    }
    let (a, b) = (&samples[k - 1], &samples[k]);
    let dt = b.t - a.t;
    if dt <= 0.0 {
        return b.tau[j];
    }
    let u = (t - a.t) / dt;
    a.tau[j] + u * (b.tau[j] - a.tau[j])
}

/// The rayon pool's threads (1 without the `cli` feature, which brings rayon: the library alone
/// sums serially, the same numbers).
fn threads() -> usize {
    #[cfg(feature = "cli")]
    {
        rayon::current_num_threads()
    }
    #[cfg(not(feature = "cli"))]
    {
        1
    }
}

/// The index of the pool thread running this (0 outside the pool, or without `cli`).
fn thread_index() -> usize {
    #[cfg(feature = "cli")]
    {
        rayon::current_thread_index().unwrap_or(0)
    }
    #[cfg(not(feature = "cli"))]
    {
        0
    }
}

/// `f` on every item, on rayon's pool (with `cli`; one after the other without).
fn for_each_parallel<T: Send>(items: Vec<T>, f: impl Fn(T) + Sync + Send) {
    #[cfg(feature = "cli")]
    {
        use rayon::prelude::*;
        items.into_par_iter().for_each(f);
    }
    #[cfg(not(feature = "cli"))]
    {
        items.into_iter().for_each(f);
    }
}

/// The velocity of sample `k`: measured, or the central difference of q over the whole log.
fn velocity(samples: &[Sample], k: usize, out: &mut [f64]) {
    let s = &samples[k];
    if s.has_dq {
        out.copy_from_slice(s.dq.as_slice());
    } else {
        let (a, b) = (k.saturating_sub(1), (k + 1).min(samples.len() - 1));
        let dt = samples[b].t - samples[a].t;
        for (j, v) in out.iter_mut().enumerate() {
            *v = if dt > 0.0 {
                (samples[b].q[j] - samples[a].q[j]) / dt
            } else {
                0.0
            };
        }
    }
}

/// What every thread of [`accumulate`] reads.
struct Ctx<'a> {
    model: &'a Model,
    samples: &'a [Sample],
    i0: usize,
    setup: &'a Setup<'a>,
    pattern: &'a [Vec<usize>],
}

/// One thread's buffers for forming equation rows: the regressors of the sample before the
/// rows it forms are kept (`last`), so that a thread continuing where it stopped forms each
/// row's regressors once.
struct RowFormer {
    ws: Workspace,
    // Y_p·A and Y_β·A formed directly (one wrench per θ entry per body), not Y then ·A, and
    // only each joint's pattern entries: joint j's row of them contiguous (`layout.row(j)`)
    mapped: MappedMomentumRegressors,
    layout: MappedLayout,
    ypa: Vec<f64>,
    yba: Vec<f64>,
    ypb: Vec<f64>,
    ybb: Vec<f64>,
    prev_p: Vec<f64>,
    prev_b: Vec<f64>,
    prev_pb: Vec<f64>,
    prev_bb: Vec<f64>,
    qd: Vec<f64>,
    /// The sample whose regressors are in `prev_*`.
    last: Option<usize>,
}

impl RowFormer {
    fn new(model: &Model, map: &ParamMap, pattern: &[Vec<usize>]) -> Self {
        let n = model.dof();
        let mapped = MappedMomentumRegressors::new(model, map);
        let layout = mapped.row_layout(model, pattern);
        let len = layout.len();
        Self {
            ws: Workspace::new(model),
            mapped,
            layout,
            ypa: vec![0.0; len],
            yba: vec![0.0; len],
            ypb: vec![0.0; n],
            ybb: vec![0.0; n],
            prev_p: vec![0.0; len],
            prev_b: vec![0.0; len],
            prev_pb: vec![0.0; n],
            prev_bb: vec![0.0; n],
            qd: vec![0.0; n],
            last: None,
        }
    }

    /// Forms the equation rows `a..b` of the window (row k from samples k and k + 1) into
    /// `cols` (per joint, the rows' channel columns, row `a` first): the pattern's θ entries,
    /// the fixed part, then h·τ per delay.
    fn form(&mut self, cx: &Ctx, a: usize, b: usize, cols: &mut [&mut [f64]]) {
        if a == b {
            return;
        }
        let (win, setup) = (&cx.samples[cx.i0..], cx.setup);
        let from = if self.last == Some(a) { a + 1 } else { a };
        for r in from..=b {
            let s = &win[r];
            velocity(cx.samples, cx.i0 + r, &mut self.qd);
            self.mapped.compute_rows(
                cx.model,
                &mut self.ws,
                s.q.as_slice(),
                &self.qd,
                &self.layout,
                &mut self.ypa,
                &mut self.ypb,
                &mut self.yba,
                &mut self.ybb,
            );
            if r > a {
                let k = r - 1;
                let h = s.t - win[k].t;
                for (j, pat) in cx.pattern.iter().enumerate() {
                    let rows = pat.len() + 1 + setup.delays.len();
                    let col = &mut cols[j][rows * (k - a)..rows * (k - a + 1)];
                    // the joint's pattern entries, in order
                    let at = self.layout.row(j);
                    let (cp, pp) = (&self.ypa[at.clone()], &self.prev_p[at.clone()]);
                    let (cb, pb) = (&self.yba[at.clone()], &self.prev_b[at]);
                    for (v, (((c, p), pb), cb)) in
                        col.iter_mut().zip(cp.iter().zip(pp).zip(pb).zip(cb))
                    {
                        *v = (c - p) - 0.5 * h * (pb + cb);
                    }
                    col[pat.len()] =
                        (self.ypb[j] - self.prev_pb[j]) - 0.5 * h * (self.prev_bb[j] + self.ybb[j]);
                    for (d, &delay) in setup.delays.iter().enumerate() {
                        let tau = if delay == 0.0 {
                            win[k].tau[j]
                        } else {
                            tau_at(cx.samples, win[k].t + delay, j)
                        };
                        col[pat.len() + 1 + d] = h * tau;
                    }
                }
            }
            std::mem::swap(&mut self.prev_p, &mut self.ypa);
            std::mem::swap(&mut self.prev_b, &mut self.yba);
            std::mem::swap(&mut self.prev_pb, &mut self.ypb);
            std::mem::swap(&mut self.prev_bb, &mut self.ybb);
        }
        self.last = Some(b);
    }
}

/// One joint's sums over one chunk (a [`Segment`]'s entries of that joint).
struct JointSums {
    nj: DMatrix<f64>,
    nw: DMatrix<f64>,
    rj: Vec<DVector<f64>>,
    rw: Vec<DVector<f64>>,
    ej: Vec<f64>,
    tj: Vec<f64>,
    ew: Vec<f64>,
    w1: f64,
    w2: f64,
}

impl JointSums {
    fn new(np_j: usize, nd: usize) -> Self {
        Self {
            nj: DMatrix::zeros(np_j, np_j),
            nw: DMatrix::zeros(np_j, np_j),
            rj: vec![DVector::zeros(np_j); nd],
            rw: vec![DVector::zeros(np_j); nd],
            ej: vec![0.0; nd],
            tj: vec![0.0; nd],
            ew: vec![0.0; nd],
            w1: 0.0,
            w2: 0.0,
        }
    }

    /// Sets every sum to zero.
    fn clear(&mut self) {
        self.nj.fill(0.0);
        self.nw.fill(0.0);
        self.rj.iter_mut().for_each(|v| v.fill(0.0));
        self.rw.iter_mut().for_each(|v| v.fill(0.0));
        self.ej.fill(0.0);
        self.tj.fill(0.0);
        self.ew.fill(0.0);
        (self.w1, self.w2) = (0.0, 0.0);
    }

    /// Writes these sums as joint `j`'s of `sg`.
    fn store(&self, sg: &mut Segment, j: usize) {
        sg.nj[j].copy_from(&self.nj);
        sg.nw[j].copy_from(&self.nw);
        (sg.w1[j], sg.w2[j]) = (self.w1, self.w2);
        for d in 0..self.rj.len() {
            sg.rj[d][j].copy_from(&self.rj[d]);
            sg.rw[d][j].copy_from(&self.rw[d]);
            (sg.ej[d][j], sg.tj[d][j], sg.ew[d][j]) = (self.ej[d], self.tj[d], self.ew[d]);
        }
    }

    /// Folds the `kl` core columns `k0..k0 + kl` of joint `j`'s channels `ch` (`rows` per
    /// equation row, `len` of them filled) into these sums: filtered, the core multiplied by
    /// `factors`, then `Σ a aᵀ`, `Σ w a aᵀ` (`w` the speed weights of the core rows) and every
    /// delay's right-hand-side sums. `aw_buf`, `y_buf`: scratch.
    #[allow(clippy::too_many_arguments)]
    fn fold(
        &mut self,
        ch: &mut [f64],
        rows: usize,
        (k0, kl): (usize, usize),
        factors: &[f64],
        w: DMatrixView<'_, f64>,
        (filter_hz, h_med): (f64, f64),
        aw_buf: &mut [f64],
        y_buf: &mut [f64],
    ) {
        let nd = self.rj.len();
        let np_j = rows - 1 - nd;
        // filtered, and the core columns multiplied by their factors in the same pass
        zero_phase_lowpass_columns_kept(ch, rows, filter_hz, h_med, k0..k0 + kl, Some(factors));
        let core_cols = &ch[rows * k0..rows * (k0 + kl)];
        // a (np_j × kl) and aᵀ as strided views of the same columns, no copy
        let a = DMatrixView::from_slice_with_strides(core_cols, np_j, kl, 1, rows);
        let at = DMatrixView::from_slice_with_strides(core_cols, kl, np_j, rows, 1);
        let aw = &mut aw_buf[..np_j * kl];
        for (k, col) in aw.chunks_exact_mut(np_j.max(1)).enumerate() {
            let wk = w[k];
            for (v, &x) in col.iter_mut().zip(&core_cols[rows * k..rows * k + np_j]) {
                *v = x * wk;
            }
        }
        let aw = DMatrixView::from_slice_with_strides(aw, np_j, kl, 1, np_j);
        gemm_upper(&mut self.nj, &a, &at);
        // Σ (w a) aᵀ by its upper strips too, the lower triangle mirrored: the full product's
        // two triangles differ by rounding only (gemm_upper's docs)
        gemm_upper(&mut self.nw, &aw, &at);
        self.w1 += w.sum();
        self.w2 += w.norm_squared();
        let core = DMatrixView::from_slice_with_strides(core_cols, rows, kl, 1, rows);
        let off = core.row(np_j);
        // every delay's right-hand side `y_d` (a column of `ys`, kl × nd), and its sums
        let ys = &mut y_buf[..kl * nd];
        for (d, y) in ys.chunks_exact_mut(kl.max(1)).enumerate() {
            let rhs = core.row(np_j + 1 + d);
            for (k, yk) in y.iter_mut().enumerate() {
                *yk = rhs[k] - off[k];
            }
            self.ej[d] += DVectorView::from_slice(y, kl).norm_squared();
            self.ew[d] += y
                .iter()
                .zip(w.iter())
                .map(|(v, wk)| v * v * wk)
                .sum::<f64>();
            self.tj[d] += rhs.norm_squared();
        }
        rhs_products(
            core_cols,
            rows,
            &aw_buf[..np_j * kl],
            ys,
            &mut self.rj,
            &mut self.rw,
        );
    }
}

/// Folds the interval equations of the window `samples[i0..=i1]` into normal equations: returns
/// the two segments (rows before `setup.split`, rows from it on), the median step `h̄` (s), and
/// each chunk's own sums in time order (empty when they would pass [`CHUNK_SUMS_BUDGET`]).
/// Velocities: measured, or the central difference of q over the whole log.
///
/// Both halves of a chunk's work run on rayon's pool: its rows are formed in one contiguous
/// stretch per thread (each thread forming one sample's regressors more than a single thread
/// would), then each joint's channels are filtered and multiplied into its sums by one thread.
/// Every sum is formed by the same operations in the same order as on one thread, and the chunks
/// are added in time order, so the result is bit for bit the same whatever the number of
/// threads (tested); the memory added is one set of regressors per thread and one scratch
/// column block per thread.
pub(super) fn accumulate(
    model: &Model,
    samples: &[Sample],
    i0: usize,
    i1: usize,
    setup: &Setup,
) -> ([Segment; 2], f64, Vec<ChunkSums>) {
    let (n, nd) = (model.dof(), setup.delays.len());
    let win = &samples[i0..=i1];
    let m = win.len() - 1;
    let mut steps: Vec<f64> = win.windows(2).map(|w| w[1].t - w[0].t).collect();
    steps.sort_by(|a, b| a.total_cmp(b));
    let h_med = steps[m / 2];
    let pattern = row_pattern(model, setup.map, &win[0]);
    let overlap = overlap_rows(setup.filter_hz, h_med);
    let core = if setup.chunk > 0 {
        setup.chunk
    } else {
        (4 * overlap).max(2048)
    };
    let mut segs = [Segment::new(&pattern, nd), Segment::new(&pattern, nd)];
    // each chunk is folded into its own sums first, kept (while the budget lasts) for the
    // contact check, then added to its segment
    let mut chunk = Segment::new(&pattern, nd);
    let keep_chunks = chunk.bytes() * m.div_ceil(core) <= CHUNK_SUMS_BUDGET;
    let mut chunks = Vec::new();

    let cx = Ctx {
        model,
        samples,
        i0,
        setup,
        pattern: &pattern,
    };
    let nthreads = threads().max(1);
    let mut formers: Vec<RowFormer> = (0..nthreads)
        .map(|_| RowFormer::new(model, setup.map, &pattern))
        .collect();
    // per joint, one column per equation row: the pattern's θ entries, the fixed part, then
    // h·τ per delay (a row's channels contiguous: the filter runs across them at once); sized
    // for the longest chunk and reused, each chunk using its first `len` columns
    let max_len = (core + 2 * overlap).min(m);
    let mut chans: Vec<DMatrix<f64>> = pattern
        .iter()
        .map(|pat| DMatrix::zeros(pat.len() + 1 + nd, max_len))
        .collect();
    // The rows a chunk shares with the next (the next one's left overlap and this one's right
    // one) are kept unfiltered here and not formed again: each row's regressors are evaluated
    // once, whatever the overlap.
    let mut carry: Vec<DMatrix<f64>> = pattern
        .iter()
        .map(|pat| DMatrix::zeros(pat.len() + 1 + nd, (2 * overlap).min(max_len)))
        .collect();
    // per joint, the speed weight q̇_j² of each equation row
    let mut speed2 = DMatrix::zeros(n, max_len);
    let mut speed_row = vec![0.0; n];
    // per joint, what the filtered core columns are multiplied by: θ entry c by scale_c/h̄, the
    // right-hand side by 1/h̄ (the equations in scaled parameters, divided by h̄)
    let factors: Vec<Vec<f64>> = pattern
        .iter()
        .map(|pat| {
            let theta = pat.iter().map(|&c| setup.scale[c] / h_med);
            theta
                .chain(std::iter::repeat_n(1.0 / h_med, 1 + nd))
                .collect()
        })
        .collect();
    let mut sums: Vec<JointSums> = pattern
        .iter()
        .map(|pat| JointSums::new(pat.len(), nd))
        .collect();
    // scratch of the sums, one per thread: a joint's core rows weighted by speed, and the
    // right-hand sides
    let max_np = pattern.iter().map(Vec::len).max().unwrap_or(0);
    let scratch: Vec<std::sync::Mutex<(Vec<f64>, Vec<f64>)>> = (0..nthreads)
        .map(|_| {
            let bufs = (vec![0.0; max_np * core.min(m)], vec![0.0; core.min(m) * nd]);
            std::sync::Mutex::new(bufs)
        })
        .collect();
    // the equation rows held in `carry`
    let mut carried = 0..0;
    // chunk boundaries (core rows), never straddling the split
    let mut c0 = 0;
    while c0 < m {
        let mut c1 = (c0 + core).min(m);
        if c0 < setup.split && c1 > setup.split {
            c1 = setup.split;
        }
        let seg = usize::from(c0 >= setup.split);
        let (e0, e1) = (c0.saturating_sub(overlap), (c1 + overlap).min(m));
        let len = e1 - e0;
        // rows [e0, have) from the previous chunk, unfiltered
        let have = if carried.start == e0 { carried.end } else { e0 };
        for (ch, cy) in chans.iter_mut().zip(&carry) {
            let r = ch.nrows();
            ch.as_mut_slice()[..r * (have - e0)].copy_from_slice(&cy.as_slice()[..r * (have - e0)]);
        }
        for r in have..e1 {
            velocity(samples, i0 + r, &mut speed_row);
            for j in 0..n {
                speed2[(j, r - e0)] = speed_row[j] * speed_row[j];
            }
        }
        // rows have..e1, one contiguous stretch per thread; the thread holding sample `have`'s
        // regressors (the last one of the previous chunk) takes the first
        if let Some(p) = formers.iter().position(|f| f.last == Some(have)) {
            formers.swap(0, p);
        }
        let cuts: Vec<usize> = (0..=nthreads)
            .map(|i| have + (e1 - have) * i / nthreads)
            .collect();
        let mut cols: Vec<Vec<&mut [f64]>> = (0..nthreads).map(|_| Vec::with_capacity(n)).collect();
        for ch in chans.iter_mut() {
            let r = ch.nrows();
            let mut rest = &mut ch.as_mut_slice()[r * (have - e0)..r * (e1 - e0)];
            for (i, c) in cols.iter_mut().enumerate() {
                let (part, tail) =
                    std::mem::take(&mut rest).split_at_mut(r * (cuts[i + 1] - cuts[i]));
                c.push(part);
                rest = tail;
            }
        }
        let jobs: Vec<_> = formers.iter_mut().zip(cols).zip(cuts.windows(2)).collect();
        for_each_parallel(jobs, |((f, mut c), ab)| f.form(&cx, ab[0], ab[1], &mut c));
        // keep the rows the next chunk shares before they are filtered
        let next_e0 = c1.saturating_sub(overlap);
        carried = if c1 < m { next_e0..e1 } else { e1..e1 };
        for (ch, cy) in chans.iter().zip(carry.iter_mut()) {
            let r = ch.nrows();
            let (a, b) = (r * (carried.start - e0), r * (carried.end - e0));
            cy.as_mut_slice()[..b - a].copy_from_slice(&ch.as_slice()[a..b]);
        }
        let (k0, kl) = (c0 - e0, c1 - c0);
        let speed = &speed2;
        let jobs: Vec<_> = (0..n).zip(chans.iter_mut()).zip(sums.iter_mut()).collect();
        for_each_parallel(jobs, |((j, ch), js)| {
            let rows = ch.nrows();
            let w = speed.view((j, k0), (1, kl));
            let mut guard = scratch[thread_index() % scratch.len()]
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            let (aw_buf, y_buf) = &mut *guard;
            js.clear();
            js.fold(
                &mut ch.as_mut_slice()[..rows * len],
                rows,
                (k0, kl),
                &factors[j],
                w,
                (setup.filter_hz, h_med),
                aw_buf,
                y_buf,
            );
        });
        chunk.m = kl;
        for (j, js) in sums.iter().enumerate() {
            js.store(&mut chunk, j);
        }
        segs[seg].add(&chunk);
        if keep_chunks {
            chunks.push(ChunkSums {
                window: [win[c0].t, win[c1 - 1].t],
                sums: chunk.clone(),
            });
        }
        c0 = c1;
    }
    (segs, h_med, chunks)
}

/// Columns of `a` taken at a time by [`rhs_products`]: a block of them (and of `a·w`) stays in
/// L1 while every delay's sums are updated from it.
const RHS_BLOCK: usize = 16;

/// `r_d += a·y_d` and `w_d += (a·w)·y_d` for every delay `d` (`rj[d]`, `rw[d]`: one joint's), where
/// `a` is the first `np_j` entries of each `rows`-long column of `cols`, `aw` the `np_j × kl`
/// speed-weighted copy, and `ys` the `kl × nd` right-hand sides (column-major).
///
/// The same sums as one `gemv` per delay (`r += a·y` as a sequence of column axpys, nalgebra's
/// `gemv`), in the same order per entry (columns `k = 0, 1, …` in turn, each product added
/// as it is formed), so bit for bit: only the loops are reordered, a block of [`RHS_BLOCK`]
/// columns serving all `nd` delays before the next block is read, instead of `2·nd` passes over
/// the whole of `a` (which on a 30-joint tree is megabytes per joint, read from memory each time).
fn rhs_products(
    cols: &[f64],
    rows: usize,
    aw: &[f64],
    ys: &[f64],
    rj: &mut [DVector<f64>],
    rw: &mut [DVector<f64>],
) {
    let np_j = rj.first().map_or(0, |r| r.len());
    let nd = rj.len();
    if np_j == 0 || nd == 0 {
        return;
    }
    let kl = ys.len() / nd;
    let mut k0 = 0;
    while k0 < kl {
        let k1 = (k0 + RHS_BLOCK).min(kl);
        for d in 0..nd {
            let y = &ys[d * kl + k0..d * kl + k1];
            let r = rj[d].as_mut_slice();
            for (t, &yk) in y.iter().enumerate() {
                let k = k0 + t;
                for (ri, &x) in r.iter_mut().zip(&cols[rows * k..rows * k + np_j]) {
                    *ri += x * yk;
                }
            }
            let r = rw[d].as_mut_slice();
            for (t, &yk) in y.iter().enumerate() {
                let k = k0 + t;
                for (ri, &x) in r.iter_mut().zip(&aw[np_j * k..np_j * (k + 1)]) {
                    *ri += x * yk;
                }
            }
        }
        k0 = k1;
    }
}

/// Rows per strip of [`gemm_upper`].
const UPPER_STRIP: usize = 16;

/// `c += a·bᵀ` (`a` is `p × k`, `bt` = `bᵀ` is `k × p`) for a product known to be symmetric in
/// exact arithmetic, `Σ a aᵀ` or `Σ w a aᵀ`: only the strips of [`UPPER_STRIP`] rows from the
/// diagonal rightwards are multiplied (about 0.6 of the full product's work on the 102 × 102
/// sums of a 30-joint tree's root joints), and the lower triangle is then copied from the upper.
///
/// Each entry is the one the full `gemm` gives: matrixmultiply accumulates every entry over `k`
/// in the same blocks and order whatever the shape of the call (its kernels are the same for
/// every tile, an edge tile computed in a buffer with the same kernel), the strips are kept
/// above nalgebra's small-matrix threshold of 5 (under it, nalgebra multiplies without
/// matrixmultiply: a product that small is done in one call, as before), and for `a = b` the
/// mirrored entry `Σ_k fma(a_pk, a_qk)` is the lower one bit for bit. For `Σ (w a) aᵀ` the
/// lower triangle of a full product differs from the upper by rounding (`(w·a_p)·a_q` against
/// `(w·a_q)·a_p`): the strips give the full product's upper triangle, mirrored (exactly
/// symmetric).
fn gemm_upper(
    c: &mut DMatrix<f64>,
    a: &DMatrixView<'_, f64, Dyn, Dyn>,
    bt: &DMatrixView<'_, f64, Dyn, Dyn>,
) {
    let p = c.nrows();
    if p < 2 * UPPER_STRIP {
        c.gemm(1.0, a, bt, 1.0);
        return;
    }
    let mut i0 = 0;
    while i0 < p {
        // the last strip takes the rest (UPPER_STRIP to 2·UPPER_STRIP − 1 rows)
        let len = if p - i0 >= 2 * UPPER_STRIP {
            UPPER_STRIP
        } else {
            p - i0
        };
        c.view_mut((i0, i0), (len, p - i0)).gemm(
            1.0,
            &a.rows(i0, len),
            &bt.columns(i0, p - i0),
            1.0,
        );
        i0 += len;
    }
    // the lower part: entries below the strips' diagonal blocks
    for q in 0..p {
        for r in (q + 1)..p {
            c[(r, q)] = c[(q, r)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rows × cols` column-major values in [-1, 1) (a fixed SplitMix stream).
    fn noise(rows: usize, cols: usize, seed: u64) -> Vec<f64> {
        let mut rng = SplitMix(seed);
        (0..rows * cols).map(|_| rng.uniform(-1.0, 1.0)).collect()
    }

    /// The strips give every entry of `Σ a aᵀ` bit for bit as one full `gemm`, on shapes
    /// below, at and past the strip threshold, with a column count past matrixmultiply's `k`
    /// block, `a` a strided view of longer columns as in [`accumulate`]; `Σ (w a) aᵀ` is exactly
    /// symmetric, its upper triangle the full product's.
    #[test]
    fn upper_strips_are_the_full_product_bit_for_bit() {
        for (p, k) in [(6, 50), (31, 700), (32, 300), (47, 1100), (102, 2_500)] {
            let rows = p + 3;
            let cols = noise(rows, k, 7 + p as u64);
            let w: Vec<f64> = noise(1, k, 99).iter().map(|v| v * v).collect();
            let a = DMatrixView::from_slice_with_strides(&cols, p, k, 1, rows);
            let at = DMatrixView::from_slice_with_strides(&cols, k, p, rows, 1);
            let aw_buf: Vec<f64> = (0..k)
                .flat_map(|c| (0..p).map(move |r| (r, c)))
                .map(|(r, c)| cols[rows * c + r] * w[c])
                .collect();
            let aw = DMatrixView::from_slice_with_strides(&aw_buf, p, k, 1, p);
            let start = DMatrix::from_fn(p, p, |r, c| ((r * p + c) as f64).sin());
            let start = &start + start.transpose();
            let (mut full, mut strips) = (start.clone(), start.clone());
            full.gemm(1.0, &a, &at, 1.0);
            gemm_upper(&mut strips, &a, &at);
            for r in 0..p {
                for c in 0..p {
                    assert_eq!(
                        full[(r, c)].to_bits(),
                        strips[(r, c)].to_bits(),
                        "{p} × {k}: ({r}, {c})"
                    );
                }
            }
            let (mut full, mut strips) = (start.clone(), start.clone());
            full.gemm(1.0, &aw, &at, 1.0);
            gemm_upper(&mut strips, &aw, &at);
            for r in 0..p {
                for c in r..p {
                    assert_eq!(
                        full[(r, c)].to_bits(),
                        strips[(r, c)].to_bits(),
                        "{p}: ({r}, {c})"
                    );
                    if p >= 2 * UPPER_STRIP {
                        assert_eq!(strips[(c, r)].to_bits(), strips[(r, c)].to_bits());
                    }
                }
            }
        }
    }

    /// Every number of a segment, as bits (to compare sums bit for bit).
    fn bits(s: &Segment) -> Vec<u64> {
        let mats = s.nj.iter().chain(&s.nw).flat_map(|m| m.iter());
        let vecs = s.rj.iter().chain(&s.rw).flatten().flat_map(|v| v.iter());
        let scalars = s.ej.iter().chain(&s.tj).chain(&s.ew).flatten();
        let per_joint = s.w1.iter().chain(&s.w2);
        let all = mats.chain(vecs).chain(scalars).chain(per_joint);
        std::iter::once(s.m as u64)
            .chain(all.map(|v| v.to_bits()))
            .collect()
    }

    /// The chunks' rows are formed in one stretch per thread and the joints' sums spread over
    /// the threads, yet every sum is bit for bit the one thread's, on 2, 3 and 5 threads: a
    /// 4-joint tree (two branches, every inertial parameter and friction, so that the joints'
    /// patterns differ), chunks shorter and longer than the filter's overlap, a split and three
    /// delays, velocities differenced.
    #[cfg(feature = "cli")]
    #[test]
    fn sums_are_bit_for_bit_the_same_on_any_number_of_threads() {
        let link = |name: &str, parent: &str, xyz: &str, axis: &str| {
            format!(
                "<link name=\"{name}\"><inertial><origin xyz=\"0.01 0.005 0.06\"/><mass value=\"0.8\"/>\
                 <inertia ixx=\"0.004\" ixy=\"0.0001\" ixz=\"0\" iyy=\"0.0035\" iyz=\"0.0002\" izz=\"0.002\"/>\
                 </inertial></link><joint name=\"j_{name}\" type=\"revolute\"><parent link=\"{parent}\"/>\
                 <child link=\"{name}\"/><origin xyz=\"{xyz}\"/><axis xyz=\"{axis}\"/>\
                 <limit lower=\"-3\" upper=\"3\" effort=\"100\" velocity=\"5\"/>\
                 <dynamics damping=\"0.05\" friction=\"0.02\"/></joint>"
            )
        };
        let urdf = format!(
            "<robot name=\"tree\"><link name=\"torso\"/>{}{}{}{}</robot>",
            link("a0", "torso", "0.2 0 0.1", "0 0 1"),
            link("a1", "a0", "0 0 0.12", "0 1 0"),
            link("b0", "torso", "-0.2 0 0.1", "0 1 0"),
            link("b1", "b0", "0 0 0.12", "1 0 0"),
        );
        let model =
            Model::from_urdf_str(&urdf, "tree4.urdf", &crate::model::BuildOptions::default())
                .unwrap();
        let n = model.dof();
        let maps = ["inertial".to_string(), "friction".to_string()];
        let map = crate::dynamics::params::build_param_map(&model, &maps).unwrap();
        let mut rng = SplitMix(17);
        let samples: Vec<Sample> = (0..2_400)
            .map(|k| {
                let mut s = Sample::new(n);
                s.t = k as f64 * 1e-3;
                for j in 0..n {
                    s.q[j] = (1.3 * (j + 1) as f64 * s.t + j as f64).sin();
                    s.tau[j] = rng.uniform(-1.0, 1.0);
                }
                s
            })
            .collect();
        let scale: Vec<f64> = (0..map.len()).map(|c| 0.5 + 0.01 * c as f64).collect();
        let delays = [-0.002, 0.0, 0.0015];
        for chunk in [300, 1_300] {
            let setup = Setup {
                map: &map,
                scale: &scale,
                filter_hz: 5.0,
                delays: &delays,
                split: 1_500,
                chunk,
            };
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                pool.install(|| accumulate(&model, &samples, 10, 2_390, &setup))
            };
            let (one, h1, chunks1) = run(1);
            assert!(chunks1.len() >= 2, "{} chunks", chunks1.len());
            assert!(one[0].m > 0 && one[1].m > 0);
            for threads in [2, 3, 5] {
                let (many, h, chunks) = run(threads);
                assert_eq!(h.to_bits(), h1.to_bits());
                for (a, b) in one.iter().zip(&many) {
                    assert!(bits(a) == bits(b), "{chunk}-row chunks, {threads} threads");
                }
                assert_eq!(chunks.len(), chunks1.len());
                for (a, b) in chunks1.iter().zip(&chunks) {
                    assert_eq!(a.window, b.window);
                    assert!(bits(&a.sums) == bits(&b.sums), "{threads} threads: a chunk");
                }
            }
        }
    }

    /// The delays' right-hand-side sums in one blocked pass are one `gemv` per delay, bit for
    /// bit (column counts on and off the block size).
    #[test]
    fn blocked_rhs_sums_are_one_gemv_per_delay_bit_for_bit() {
        for (np_j, nd, kl) in [(5, 1, 40), (40, 3, 35), (102, 41, 1_000)] {
            let rows = np_j + 1 + nd;
            let cols = noise(rows, kl, 3);
            let aw = noise(np_j, kl, 4);
            let ys = noise(kl, nd, 5);
            let init = |d: usize| DVector::from_fn(np_j, |i, _| (i + d) as f64 * 0.1);
            // per delay (one joint's, as accumulate keeps them)
            let mut rj: Vec<DVector<f64>> = (0..nd).map(init).collect();
            let mut rw = rj.clone();
            rhs_products(&cols, rows, &aw, &ys, &mut rj, &mut rw);
            let a = DMatrixView::from_slice_with_strides(&cols, np_j, kl, 1, rows);
            let awm = DMatrixView::from_slice_with_strides(&aw, np_j, kl, 1, np_j);
            for d in 0..nd {
                let y = DVectorView::from_slice(&ys[d * kl..(d + 1) * kl], kl);
                let (mut want_j, mut want_w) = (init(d), init(d));
                want_j.gemv(1.0, &a, &y, 1.0);
                want_w.gemv(1.0, &awm, &y, 1.0);
                for i in 0..np_j {
                    let what = format!("{np_j} × {kl}, delay {d} of {nd}, entry {i}");
                    assert_eq!(want_j[i].to_bits(), rj[d][i].to_bits(), "a·y, {what}");
                    assert_eq!(want_w[i].to_bits(), rw[d][i].to_bits(), "aw·y, {what}");
                }
            }
        }
    }
}
