//! Identification of one contact: the point on a link's collision surface and the force there,
//! pushing into the surface within a friction cone, that best explain the external torque.
//!
//! **The fit at one point.** A point force `f` at `p` (both in the body's frame) makes the
//! joint torques `τ = S·[f; p×f]`, `S` the `n×6` matrix whose row `c` is joint `c`'s unit twist
//! as a wrench-dual `(o×a, a)` (revolute, `o` a point of the axis, `a` its direction) or
//! `(a, 0)` (prismatic), zero for joints downstream of the body. With the weights `Σ⁻¹`
//! (the residual's noise per joint) the cost
//! `‖τ̂ − S W(p) f‖²_Σ⁻¹`, `W(p) = [1; [p]×]`, is a quadratic in `f` with the 3×3 Hessian
//! `W(p)ᵀ (SᵀΣ⁻¹S) W(p)`: the 6×6 `SᵀΣ⁻¹S` and `SᵀΣ⁻¹τ̂` are formed once per tick and each
//! candidate point costs a few 3×3 products, whatever `n` and the mesh. The unconstrained
//! minimiser is kept when it lies in the cone `‖f_t‖ ≤ μ·(−f·n)`; otherwise the minimum of the
//! convex cost lies on the cone's boundary, searched over its rays (8 directions, then a
//! golden-section refinement), each at its best magnitude.
//!
//! **Over time.** The search runs over the body's surface samples ([`super::surface`]):
//! - [`FilterKind::Particle`]: the Contact Particle Filter (Manuelli & Tedrake, IROS 2016):
//!   particles move to neighbouring samples (a random walk on the surface), are weighted by
//!   `exp(−cost/2)` and resampled; a few are redrawn uniformly each tick so that a moved contact
//!   is found again;
//! - [`FilterKind::Descent`]: an optimiser warm-started from the last estimate: steepest descent
//!   over the neighbour graph from the previous best points.
//!
//!   Both start from an exhaustive evaluation of every sample of the candidate links when the
//!   contact (or its link) is new.
//!
//! **Ambiguity.** Samples whose cost is within 6 of the best (the 95 % level of a χ² with the
//! two surface coordinates), in units of the best fit's reduced χ² when above 1, explain the
//! torques as well as the best; they are
//! grouped into clusters 2 cm apart: their number and the largest distance from the best are
//! reported, so that a caller can see when the torques cannot tell points apart. The particles
//! collapse onto one point, so the exhaustive pass of a new contact also keeps up to
//! [`WITNESSES`] *witnesses*, the best sample of each such cluster, each then following its own
//! minimum (re-evaluated and moved to a better neighbour every tick): while a witness stays
//! within the margin it counts as a candidate, and the largest relative difference of its force
//! from the estimate's is reported (`force_spread`): with three or four joints upstream of the
//! link (5 unknowns: the two surface coordinates and the force) many points explain the
//! torques with different forces, and the force is then reported undetermined rather than wrong.
//!
//! **The point reported** ([`PointReport::Medoid`], the default) is the medoid of the clusters'
//! best points, each weighed by its likelihood: the Bayes estimate under distance loss over the
//! points that explain the torques as well, rather than whichever of them the noise made best.

use super::surface::{LinkSurface, NEIGHBOURS};
use crate::model::{JointKind, Model};
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// The temporal filter of the localization.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FilterKind {
    /// The Contact Particle Filter (random walk on the surface samples, resampling).
    #[default]
    Particle,
    /// Steepest descent over the sample graph, warm-started from the last estimate.
    Descent,
}

/// `SᵀΣ⁻¹S`, `SᵀΣ⁻¹τ̂`, `τ̂ᵀΣ⁻¹τ̂` of one candidate body, in that body's frame.
#[derive(Clone, Copy, Debug, Default)]
pub struct WrenchFit {
    /// Force–force block of `SᵀΣ⁻¹S`.
    pub a: Matrix3<f64>,
    /// Force–moment block.
    pub b: Matrix3<f64>,
    /// Moment–moment block.
    pub c: Matrix3<f64>,
    /// Force part of `SᵀΣ⁻¹τ̂`.
    pub gf: Vector3<f64>,
    /// Moment part.
    pub gm: Vector3<f64>,
    /// `τ̂ᵀΣ⁻¹τ̂`.
    pub tt: f64,
    /// Prior penalty added to every cost on this body (χ² units): the isolated body has 0, a
    /// child a margin, so that a child is chosen only when it explains the torques clearly
    /// better (a point on a child whose line of action meets the child's joint axis explains
    /// whatever a point on the parent does). Like the ambiguity margin it is scaled by the
    /// reduced χ² (when above 1) of the best fit over the candidates, penalty left out and over
    /// the joints some candidate reaches ([`Localizer::set_penalty_basis`]): a child is chosen
    /// when it is clearly better in units of the best fit's own error.
    pub penalty: f64,
    /// World-from-body rotation of the body (compares forces found on different bodies).
    pub rot: Matrix3<f64>,
}

/// The best force at one point and its cost.
#[derive(Clone, Copy, Debug)]
pub struct PointFit {
    /// Weighted squared residual `‖τ̂ − J_pᵀf‖²_Σ⁻¹`.
    pub cost: f64,
    /// Force on the robot (body frame).
    pub force: Vector3<f64>,
}

#[inline]
fn skew(p: &Vector3<f64>) -> Matrix3<f64> {
    crate::spatial::skew(p)
}

impl WrenchFit {
    /// From the 6×6 `H = SᵀΣ⁻¹S` and `g = SᵀΣ⁻¹τ̂`.
    pub fn from_blocks(h: &Matrix6<f64>, g: &Vector6<f64>, tt: f64) -> Self {
        Self {
            a: h.fixed_view::<3, 3>(0, 0).into_owned(),
            b: h.fixed_view::<3, 3>(0, 3).into_owned(),
            c: h.fixed_view::<3, 3>(3, 3).into_owned(),
            gf: g.fixed_rows::<3>(0).into_owned(),
            gm: g.fixed_rows::<3>(3).into_owned(),
            tt,
            penalty: 0.0,
            rot: Matrix3::identity(),
        }
    }

    /// The cost of `f` at `p`.
    #[inline]
    fn cost_of(&self, m: &Matrix3<f64>, bv: &Vector3<f64>, f: &Vector3<f64>) -> f64 {
        self.tt - 2.0 * f.dot(bv) + f.dot(&(m * f))
    }

    /// Best force at `p` (outward normal `n`, friction coefficient `mu`), body frame.
    #[inline]
    pub fn fit(&self, p: &Vector3<f64>, n: &Vector3<f64>, mu: f64) -> PointFit {
        let s = skew(p);
        let bs = self.b * s;
        let m = self.a + bs + bs.transpose() + s.transpose() * self.c * s;
        let bv = self.gf - s * self.gm;
        let ridge = 1e-12 * (m.trace().abs() + 1e-300);
        let mr = m + Matrix3::from_diagonal_element(ridge);
        let free = mr.cholesky().map(|ch| ch.solve(&bv));
        if let Some(f) = free {
            if in_cone(&f, n, mu) {
                return PointFit {
                    cost: self.cost_of(&m, &bv, &f),
                    force: f,
                };
            }
        }
        // the constrained minimum lies on the cone's boundary (or at 0): search its rays
        // d(θ) = −n·c + (cos θ·t₁ + sin θ·t₂)·μc, each at its best magnitude, over θ. With
        // d = U v, v = (1, cos θ, sin θ), U = [−n·c, t₁·μc, t₂·μc], the best magnitude
        // max(0, dᵀb / dᵀMd) along d lowers the cost from τ̂ᵀΣ⁻¹τ̂ by (dᵀb)² / dᵀMd when dᵀb > 0
        // (else 0, at f = 0): with G = UᵀMU and a = Uᵀb, formed once, a ray costs two small
        // products (the value depends on d's direction only: the cone's axis −n is v = e₁).
        let (t1, t2) = tangents(n);
        let c = 1.0 / (1.0 + mu * mu).sqrt();
        let u = Matrix3::from_columns(&[-n * c, t1 * (mu * c), t2 * (mu * c)]);
        let g = u.tr_mul(&(m * u));
        let a = u.tr_mul(&bv);
        let gain = |v: &Vector3<f64>| {
            let num = a.dot(v);
            let den = v.dot(&(g * v));
            if num > 0.0 && den > 0.0 {
                num * num / den
            } else {
                0.0
            }
        };
        let ray = |th: f64| {
            let (s, c) = th.sin_cos();
            Vector3::new(1.0, c, s)
        };
        let mut best_v = Vector3::x();
        let mut best_gain = gain(&best_v);
        // the 8 rays θ = kπ/4, (cos θ, sin θ) written out
        const RAYS: usize = 8;
        let step = std::f64::consts::TAU / RAYS as f64;
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let rays = [
            (1.0, 0.0),
            (h, h),
            (0.0, 1.0),
            (-h, h),
            (-1.0, 0.0),
            (-h, -h),
            (0.0, -1.0),
            (h, -h),
        ];
        let mut best_th = 0.0;
        let mut ray_gain = f64::NEG_INFINITY;
        for (k, &(ck, sk)) in rays.iter().enumerate() {
            let gk = gain(&Vector3::new(1.0, ck, sk));
            if gk > ray_gain {
                ray_gain = gk;
                best_th = k as f64 * step;
            }
        }
        // golden-section refinement over the bracket around the best ray
        let (mut lo, mut hi) = (best_th - step, best_th + step);
        let gr = 0.618_033_988_749_895;
        let mut x1 = hi - gr * (hi - lo);
        let mut x2 = lo + gr * (hi - lo);
        let mut f1 = gain(&ray(x1));
        let mut f2 = gain(&ray(x2));
        for _ in 0..8 {
            if f1 > f2 {
                hi = x2;
                x2 = x1;
                f2 = f1;
                x1 = hi - gr * (hi - lo);
                f1 = gain(&ray(x1));
            } else {
                lo = x1;
                x1 = x2;
                f1 = f2;
                x2 = lo + gr * (hi - lo);
                f2 = gain(&ray(x2));
            }
        }
        let v = ray(0.5 * (lo + hi));
        let gv = gain(&v);
        if gv > best_gain {
            (best_gain, best_v) = (gv, v);
        }
        if best_gain <= 0.0 {
            return PointFit {
                cost: self.tt,
                force: Vector3::zeros(),
            };
        }
        let force = u * best_v * (a.dot(&best_v) / best_v.dot(&(g * best_v)));
        PointFit {
            cost: self.tt - best_gain,
            force,
        }
    }
}

impl WrenchFit {
    /// How far the force at `p` (outward normal `n`) can move from the fit `pf` at `p` while its
    /// cost stays within `delta` of `pf.cost` and it stays in the friction cone, relative to
    /// `‖pf.force‖`. Along a unit eigenvector `u` of the cost's Hessian `M` (eigenvalue `λ`) the
    /// cost is `pf.cost + 2s·uᵀ(M f̂ − b) + s²λ`: the weakest `u` gives the widest interval of
    /// `s`, which the cone then cuts (the force keeps pushing into the surface). When `M` is
    /// rank-deficient the interval is open up to the cone: on Panda link 3 the axes of joints
    /// 1–3 meet at the shoulder, a force along the line from the shoulder to the point makes no
    /// torque at all, and at any point of the link the torques fix the force only up to that
    /// component (`tests/contact_pipeline.rs` checks this rank).
    pub fn force_range(
        &self,
        p: &Vector3<f64>,
        n: &Vector3<f64>,
        mu: f64,
        pf: &PointFit,
        delta: f64,
    ) -> f64 {
        let fnorm = pf.force.norm();
        if fnorm < 1e-12 {
            return 0.0;
        }
        let s = skew(p);
        let bs = self.b * s;
        let m = self.a + bs + bs.transpose() + s.transpose() * self.c * s;
        let bv = self.gf - s * self.gm;
        let eig = m.symmetric_eigen();
        let k = eig.eigenvalues.imin();
        let u: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
        let lam = eig.eigenvalues[k];
        let g = u.dot(&(m * pf.force - bv));
        // beyond 10 × ‖f̂‖ the force is undetermined whatever the exact bound
        let cap = 10.0 * fnorm;
        let (lo, hi) = if lam > 1e-12 * m.trace().abs() {
            let r = (g * g + lam * delta).sqrt();
            ((-g - r) / lam, (-g + r) / lam)
        } else if g > 0.0 {
            (-cap, delta / (2.0 * g))
        } else if g < 0.0 {
            (delta / (2.0 * g), cap)
        } else {
            (-cap, cap)
        };
        let (lo, hi) = (lo.max(-cap), hi.min(cap));
        if lo.abs().max(hi.abs()) <= FORCE_AMBIGUITY * fnorm {
            return lo.abs().max(hi.abs()) / fnorm; // the cone only narrows it
        }
        // the cone cuts the interval: it is convex and holds f̂, bisect each side's boundary
        let tol = 1e-9 * fnorm;
        let inside = |x: f64| {
            let f = pf.force + u * x;
            let fn_ = -f.dot(n);
            fn_ >= -tol && (f + n * fn_).norm() <= mu * fn_ + tol
        };
        if !inside(0.0) {
            return lo.abs().max(hi.abs()) / fnorm;
        }
        let edge = |end: f64| {
            if inside(end) {
                return end;
            }
            let (mut a, mut b) = (0.0, end);
            for _ in 0..24 {
                let mid = 0.5 * (a + b);
                if inside(mid) {
                    a = mid;
                } else {
                    b = mid;
                }
            }
            a
        };
        edge(lo).abs().max(edge(hi).abs()) / fnorm
    }
}

impl WrenchFit {
    /// What the surface sampling alone can cost: the cost increase of moving the point `p`
    /// (outward normal `n`, best force `f`) by `h` along the surface in its worst direction,
    /// the force re-fitted (Gauss–Newton: the Schur complement of the force block in the
    /// Hessian over the two tangent coordinates and the force). A sample stands for the surface
    /// within about half a spacing of it, so a point that explains the torques exactly shows,
    /// at the sample nearest to it, a cost up to this much above the best sample's. Where the
    /// torques fix the point only up to a curve (four joints upstream, five unknowns: Panda
    /// link 4) the curve passes between samples, and on a clean log, whose per-joint σ are
    /// tiny, a sample 3 mm off it costs hundreds in χ² units: a margin of the noise alone then
    /// left the curve's other points out, and the pipeline reported one candidate and a force
    /// 480 % off as determined (`contact_pipeline::isolation_over_many_pushes`, clean, link 4).
    pub fn sampling_cost(
        &self,
        p: &Vector3<f64>,
        n: &Vector3<f64>,
        f: &Vector3<f64>,
        h: f64,
    ) -> f64 {
        let s = skew(p);
        let bs = self.b * s;
        let m = self.a + bs + bs.transpose() + s.transpose() * self.c * s;
        let ridge = 1e-12 * (m.trace().abs() + 1e-300);
        let Some(ch) = (m + Matrix3::from_diagonal_element(ridge)).cholesky() else {
            return 0.0;
        };
        // d(W f)/dp along t is (0, t × f): its rows of the Hessian, (t×f)ᵀ c and
        // (t×f)ᵀ (bᵀ + c [p]×) against the force
        let (t1, t2) = tangents(n);
        let v = [t1.cross(f), t2.cross(f)];
        let cross_f = self.b.transpose() + self.c * s;
        let mut g = [[0.0; 2]; 2];
        for i in 0..2 {
            let ri = cross_f.tr_mul(&v[i]);
            let mi = ch.solve(&ri);
            for j in 0..2 {
                let rj = cross_f.tr_mul(&v[j]);
                g[i][j] = v[i].dot(&(self.c * v[j])) - rj.dot(&mi);
            }
        }
        // largest eigenvalue of the symmetric 2×2
        let (a, b, d) = (g[0][0], 0.5 * (g[0][1] + g[1][0]), g[1][1]);
        let lmax = 0.5 * (a + d) + (0.25 * (a - d) * (a - d) + b * b).sqrt();
        (h * h * lmax).max(0.0)
    }
}

/// Whether `f` pushes into the surface (outward normal `n`) within the cone of coefficient `mu`.
#[inline]
fn in_cone(f: &Vector3<f64>, n: &Vector3<f64>, mu: f64) -> bool {
    let fn_ = -f.dot(n);
    if fn_ <= 0.0 {
        return false;
    }
    let ft = f + n * fn_;
    ft.norm() <= mu * fn_
}

/// Two unit tangents completing the unit normal `n`.
#[inline]
fn tangents(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let t1 = n.cross(&a).normalize();
    (t1, n.cross(&t1))
}

/// One particle: a sample of a candidate surface, its cost and best force (body frame).
#[derive(Clone, Copy, Debug, Default)]
struct Particle {
    slot: u16,
    sample: u32,
    cost: f64,
    force: Vector3<f64>,
}

/// Entries of [`EvalMemo`] (a power of two, `1 << MEMO_BITS`): twice the most distinct samples
/// one update evaluates after its first (the descent's 4 walks of 6 steps over 8 neighbours
/// with their starts, 196; the particles' 2 × 48 and 3 redraws with the witnesses' 2 × 12,
/// 123), so that a probe stays short.
const MEMO_BITS: u32 = 9;

/// Longest probe of [`EvalMemo`]: past it a sample is evaluated without being kept.
const MEMO_PROBE: usize = 16;

/// The samples evaluated in one [`Localizer::update`], by surface slot and sample: the particles
/// collapse onto a few samples, and their moves, the redraws and the witnesses' visit the same
/// neighbours, so most evaluations of an update repeat one it made already (the fits, the
/// penalties and the occluded samples, and so every cost, change only between updates). Open
/// addressing with linear probing; an entry is valid when its stamp is the update's, so that
/// forgetting every entry is one increment.
#[derive(Clone, Debug)]
struct EvalMemo {
    stamp: u32,
    stamps: Vec<u32>,
    entries: Vec<Particle>,
}

impl EvalMemo {
    fn new() -> Self {
        Self {
            stamp: 1,
            stamps: vec![0; 1 << MEMO_BITS],
            entries: vec![Particle::default(); 1 << MEMO_BITS],
        }
    }

    /// Forgets every entry.
    fn clear(&mut self) {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.stamps.fill(0);
            self.stamp = 1;
        }
    }

    /// The particle of `(slot, sample)` when kept, else where to keep it (`None`: the probe is
    /// too long).
    #[inline]
    fn find(&self, slot: u16, sample: u32) -> Result<Particle, Option<usize>> {
        let key = (u64::from(slot) << 32) | u64::from(sample);
        let mask = (1usize << MEMO_BITS) - 1;
        let mut i = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - MEMO_BITS)) as usize;
        for _ in 0..MEMO_PROBE {
            if self.stamps[i] != self.stamp {
                return Err(Some(i));
            }
            let e = &self.entries[i];
            if e.slot == slot && e.sample == sample {
                return Ok(*e);
            }
            i = (i + 1) & mask;
        }
        Err(None)
    }

    /// Keeps `p` at the free entry `i` of [`EvalMemo::find`].
    #[inline]
    fn put(&mut self, i: usize, p: Particle) {
        self.stamps[i] = self.stamp;
        self.entries[i] = p;
    }
}

/// What the localization concluded on one tick.
#[derive(Clone, Copy, Debug, Default)]
pub struct Located {
    /// Index into the surfaces the localizer was built with.
    pub slot: usize,
    /// Sample index on that surface.
    pub sample: usize,
    /// Contact point (body frame).
    pub point: Vector3<f64>,
    /// Force on the robot (body frame).
    pub force: Vector3<f64>,
    /// Weighted squared residual of the fit.
    pub cost: f64,
    /// Number of clusters (2 cm apart) of samples that explain the torques as well.
    pub candidates: u32,
    /// Largest distance from the estimate to such a sample (m).
    pub spread: f64,
    /// Largest `‖f − f̂‖ / ‖f̂‖` (world axes) over the distinct points that explain the torques as
    /// well: above [`FORCE_AMBIGUITY`] the torques do not determine the force.
    pub force_spread: f64,
}

/// Relative force spread above which the force counts as undetermined (the 10 % RMS target of
/// the force at the point).
pub const FORCE_AMBIGUITY: f64 = 0.1;

/// Most witnesses kept per contact (distinct points, 2 cm apart, that explained
/// the torques as well as the best at the contact's onset).
pub const WITNESSES: usize = 12;

/// Settings of the localization.
#[derive(Clone, Copy, Debug)]
pub struct LocalizeConfig {
    /// Temporal filter.
    pub filter: FilterKind,
    /// Friction coefficient of the cone.
    pub mu: f64,
    /// Number of particles (also the number of best samples kept for the ambiguity report).
    pub particles: usize,
    /// Descent steps per tick.
    pub descent_steps: usize,
    /// Which of the equally good points is reported.
    pub report: PointReport,
}

/// Which of the points that explain the torques as well as the best is reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PointReport {
    /// The best-cost sample.
    Best,
    /// The medoid of the clusters (2 cm) of equally good points, each weighed by its likelihood
    /// `exp(−Δcost/2)`, the cost in units of the best fit's reduced χ² (as the ambiguity
    /// margin): the Bayes estimate under distance loss. On the Panda push runs of
    /// `contact_pipeline::isolation_over_many_pushes` it lowered link 3's median error with
    /// q̇ noise from 55.2 to 45.5 mm (an unweighted medoid raised it to 66.4 mm).
    #[default]
    Medoid,
}

impl Default for LocalizeConfig {
    fn default() -> Self {
        Self {
            filter: FilterKind::Particle,
            mu: 0.5,
            particles: 48,
            descent_steps: 6,
            report: PointReport::default(),
        }
    }
}

/// Cluster radius of the ambiguity report (m).
const CLUSTER_RADIUS: f64 = 0.02;

/// Cost margin (χ² units) within which a point explains the torques as well as the best: 6,
/// the 95 % level of a χ² with the two surface coordinates, in units of the best fit's reduced
/// χ² `best/ν` when that exceeds 1 (`ν` the residual's degrees of freedom: the joints less
/// the 5 unknowns). The residual of a real (or simulated) observer has a systematic part, its
/// lag and model error, that the per-joint σ do not carry; scaling the noise by the fit's own
/// reduced χ² (the usual rescaling of a least-squares covariance) makes "as well" mean "within
/// the errors the best fit itself shows". On the Panda push scenario this keeps links 4–7
/// unambiguous (1 cluster, forces within 5 %) and shows link 3's 4–6 clusters 5–11 cm apart.
#[inline]
fn ambiguity_margin(best: f64, dof: f64) -> f64 {
    6.0 * (best / dof).max(1.0)
}

/// The localizer over a fixed set of link surfaces. Allocates only in [`Localizer::new`].
#[derive(Debug)]
pub struct Localizer {
    cfg: LocalizeConfig,
    particles: Vec<Particle>,
    next: Vec<Particle>,
    weights: Vec<f64>,
    active: Vec<u16>,
    clusters: Vec<Cluster>,
    /// Every sample's fit of the last exhaustive pass (capacity: [`Localizer::reserve`]).
    all: Vec<Particle>,
    /// Distinct points that explained the torques as well as the best when the contact began,
    /// each following its own local minimum: the particles collapse onto one point, these keep
    /// the ambiguity (and the other minima) in view.
    witnesses: Vec<Particle>,
    /// Degrees of freedom of the fit's residual (joints less the 5 unknowns, at least 1).
    residual_dof: f64,
    /// The factor of the prior penalties: the isolated body's best reduced χ² (at least 1).
    penalty_scale: f64,
    /// Cost of the joints no candidate explains (common to every candidate) and the degrees of
    /// freedom of the rest, for the penalty factor.
    penalty_shared: f64,
    penalty_dof: f64,
    rng: u64,
    /// The samples evaluated in the current [`Localizer::update`].
    memo: EvalMemo,
}

impl Localizer {
    /// A localizer with its buffers.
    pub fn new(cfg: LocalizeConfig) -> Self {
        let k = cfg.particles.max(4);
        // the most a step evaluates: k moves and the redraws, or the descent's walks
        let evals = (k + k / 16 + 1).max(4 * (1 + cfg.descent_steps * NEIGHBOURS));
        Self {
            cfg,
            particles: Vec::with_capacity(k),
            next: Vec::with_capacity(evals),
            weights: Vec::with_capacity(evals),
            active: Vec::with_capacity(64),
            clusters: Vec::with_capacity(k + WITNESSES),
            all: Vec::new(),
            witnesses: Vec::with_capacity(WITNESSES),
            residual_dof: 1.0,
            penalty_scale: 1.0,
            penalty_shared: 0.0,
            penalty_dof: 0.0,
            rng: 0x9E37_79B9_7F4A_7C15,
            memo: EvalMemo::new(),
        }
    }

    /// Sets the number of joints of the model: the fit's residual has `joints − 5` degrees of
    /// freedom (at least 1), which scales the ambiguity margin.
    pub fn set_joints(&mut self, joints: usize) {
        self.residual_dof = joints.saturating_sub(5).max(1) as f64;
    }

    /// Sets the part of every candidate's cost that no candidate can explain (the joints
    /// downstream of all of them) and the degrees of freedom of the rest (`dof` 0: the whole
    /// residual, as [`Localizer::set_joints`]). The prior penalties are scaled by the best fit's
    /// reduced χ² over the rest only: a transient on joints that no candidate reaches is the
    /// same in every candidate's cost, and scaling by it made a child's clear advantage
    /// (4 σ on its extra joint, Panda link 3 under q̇ noise) look like noise.
    pub fn set_penalty_basis(&mut self, shared: f64, dof: f64) {
        self.penalty_shared = shared;
        self.penalty_dof = dof;
    }

    /// The penalties' factor from the best fit's cost without penalty.
    #[inline]
    fn penalty_factor(&self, best_raw: f64) -> f64 {
        if self.penalty_dof > 0.0 && best_raw.is_finite() {
            ((best_raw - self.penalty_shared) / self.penalty_dof).max(1.0)
        } else {
            self.reduced_chi2(best_raw)
        }
    }

    /// Makes room for an exhaustive pass over `samples` surface samples (the total of the
    /// surfaces that can be candidates together), so that no tick allocates.
    pub fn reserve(&mut self, samples: usize) {
        self.all.reserve(samples.saturating_sub(self.all.len()));
    }

    /// The settings.
    pub fn config(&self) -> &LocalizeConfig {
        &self.cfg
    }

    /// Forgets the current contact (the next [`Localizer::update`] searches exhaustively).
    pub fn reset(&mut self) {
        self.particles.clear();
        self.active.clear();
        self.witnesses.clear();
    }

    #[inline]
    fn rand_u64(&mut self) -> u64 {
        // xorshift64*: cheap, allocation-free, reproducible
        let mut x = self.rng;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.rng = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    #[inline]
    fn rand_f64(&mut self) -> f64 {
        (self.rand_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// `max(1, cost/ν)`: the factor of the margins when a fit is worse than its noise says.
    #[inline]
    fn reduced_chi2(&self, cost: f64) -> f64 {
        if cost.is_finite() {
            (cost / self.residual_dof).max(1.0)
        } else {
            1.0
        }
    }

    /// The cost of a sample: its fit's weighted residual plus its surface's prior penalty;
    /// the one of this update when the sample was evaluated already ([`EvalMemo`]).
    #[inline]
    fn eval(
        &mut self,
        surfaces: &[LinkSurface],
        fits: &[WrenchFit],
        slot: u16,
        sample: u32,
    ) -> Particle {
        let free = match self.memo.find(slot, sample) {
            Ok(p) => return p,
            Err(free) => free,
        };
        let p = self.eval_anew(surfaces, fits, slot, sample);
        if let Some(i) = free {
            self.memo.put(i, p);
        }
        p
    }

    /// [`Localizer::eval`] without the memo.
    #[inline]
    fn eval_anew(
        &self,
        surfaces: &[LinkSurface],
        fits: &[WrenchFit],
        slot: u16,
        sample: u32,
    ) -> Particle {
        let s = &surfaces[slot as usize].samples[sample as usize];
        let f = &fits[slot as usize];
        let pf = f.fit(&s.point, &s.normal, self.cfg.mu);
        self.priced(fits, slot, sample, &pf)
    }

    /// The particle of the fit `pf` at a sample: its cost with the surface's prior penalty.
    #[inline]
    fn priced(&self, fits: &[WrenchFit], slot: u16, sample: u32, pf: &PointFit) -> Particle {
        let f = &fits[slot as usize];
        let cost = pf.cost + f.penalty * self.penalty_scale;
        Particle {
            slot,
            sample,
            cost,
            force: pf.force,
        }
    }

    /// The cost of `p` without its surface's prior penalty: how well the point explains the
    /// torques. The penalty decides which body is reported; whether another body's point
    /// explains the torques as well is a question of this cost alone.
    #[inline]
    fn raw_cost(&self, fits: &[WrenchFit], p: &Particle) -> f64 {
        p.cost - fits[p.slot as usize].penalty * self.penalty_scale
    }

    /// Keeps `p` among the `k` best of `self.particles` (sorted by cost, ascending).
    fn keep_best(&mut self, p: Particle, k: usize) {
        let v = &mut self.particles;
        if v.len() == k && p.cost >= v[k - 1].cost {
            return;
        }
        let pos = v.partition_point(|e| e.cost <= p.cost);
        if v.len() == k {
            v.pop();
        }
        v.insert(pos, p);
    }

    /// One tick over the candidate surfaces `slots` (indices into `surfaces`), `fits[slot]` the
    /// torque fit of each surface's body (only the candidates' entries are read). Returns the
    /// estimate, or `None` when there is no candidate.
    pub fn update(
        &mut self,
        surfaces: &[LinkSurface],
        fits: &[WrenchFit],
        slots: &[u16],
    ) -> Option<Located> {
        if slots.is_empty() {
            return None;
        }
        let k = self.cfg.particles.max(4);
        // new fits (or penalties, or occluded samples): every cost is new
        self.memo.clear();
        let same_set = self.active.len() == slots.len()
            && self.active.iter().zip(slots).all(|(a, b)| a == b)
            && !self.particles.is_empty();
        if !same_set {
            self.active.clear();
            self.active.extend_from_slice(slots);
            self.particles.clear();
            self.all.clear();
            // every sample's fit, once; the best fit over the candidates, without penalties,
            // scales the penalties
            self.penalty_scale = 0.0;
            let mut best_raw = f64::INFINITY;
            for &slot in slots {
                let fit = &fits[slot as usize];
                for (i, s) in surfaces[slot as usize].samples.iter().enumerate() {
                    let pf = fit.fit(&s.point, &s.normal, self.cfg.mu);
                    let p = self.priced(fits, slot, i as u32, &pf);
                    best_raw = best_raw.min(p.cost);
                    self.all.push(Particle { cost: pf.cost, ..p });
                }
            }
            self.penalty_scale = self.penalty_factor(best_raw);
            for i in 0..self.all.len() {
                let a = self.all[i];
                let pf = PointFit {
                    cost: a.cost,
                    force: a.force,
                };
                let p = self.priced(fits, a.slot, a.sample, &pf);
                self.keep_best(p, k);
                self.all[i] = p;
            }
            self.choose_witnesses(surfaces, fits);
        } else {
            match self.cfg.filter {
                FilterKind::Particle => self.particle_step(surfaces, fits, slots, k),
                FilterKind::Descent => self.descent_step(surfaces, fits, k),
            }
            self.follow_witnesses(surfaces, fits, k);
        }
        let located = self.report(surfaces, fits);
        // the next tick's penalty factor, from this tick's best fit without its penalty
        let best_raw = self
            .particles
            .iter()
            .map(|p| self.raw_cost(fits, p))
            .fold(f64::INFINITY, f64::min);
        self.penalty_scale = self.penalty_factor(best_raw);
        Some(located)
    }

    /// The witnesses of a new contact: from the exhaustive pass, the best sample of each
    /// cluster (2 cm, per body) of the candidates' samples whose cost without penalty is within
    /// the ambiguity margin of the estimate's. On the children too: a child's points pay the
    /// prior penalty in the filter's weights and drop out of the particles, yet one that
    /// explains the torques as well (a push along the child's joint axis: Panda link 7, pick
    /// 207 of `contact_pipeline::isolation_over_many_pushes`) must stay in view to be counted.
    fn choose_witnesses(&mut self, surfaces: &[LinkSurface], fits: &[WrenchFit]) {
        self.witnesses.clear();
        let Some(best) = self.particles.first().copied() else {
            return;
        };
        let best_raw = self.raw_cost(fits, &best);
        let surf = &surfaces[best.slot as usize];
        let sp = &surf.samples[best.sample as usize];
        let sampling = fits[best.slot as usize].sampling_cost(
            &sp.point,
            &sp.normal,
            &best.force,
            0.5 * surf.spacing,
        );
        let limit = best_raw + ambiguity_margin(best_raw, self.residual_dof) + sampling;
        let scale = self.penalty_scale;
        self.all
            .retain(|p| p.cost - fits[p.slot as usize].penalty * scale <= limit);
        self.all.sort_unstable_by(|a, b| {
            let ra = a.cost - fits[a.slot as usize].penalty * scale;
            let rb = b.cost - fits[b.slot as usize].penalty * scale;
            ra.total_cmp(&rb)
        });
        for i in 0..self.all.len() {
            if self.witnesses.len() == WITNESSES {
                break;
            }
            let p = self.all[i];
            let q = surfaces[p.slot as usize].samples[p.sample as usize].point;
            let near = self.witnesses.iter().any(|w| {
                w.slot == p.slot
                    && (surfaces[w.slot as usize].samples[w.sample as usize].point - q).norm()
                        < CLUSTER_RADIUS
            });
            if !near {
                self.witnesses.push(p);
            }
        }
    }

    /// Each witness re-evaluated at its sample and moved to a random neighbour when that is
    /// better (a descent that keeps its own minimum); one that beats the particles' best by more
    /// than the ambiguity margin joins them (the filter was held in a worse minimum).
    fn follow_witnesses(&mut self, surfaces: &[LinkSurface], fits: &[WrenchFit], k: usize) {
        for i in 0..self.witnesses.len() {
            let w = self.witnesses[i];
            let here = self.eval(surfaces, fits, w.slot, w.sample);
            let nb = &surfaces[w.slot as usize].neighbours[w.sample as usize];
            let s = nb[(self.rand_u64() as usize) % NEIGHBOURS];
            let moved = self.eval(surfaces, fits, w.slot, s);
            self.witnesses[i] = if moved.cost < here.cost { moved } else { here };
        }
        // clearly better only (beyond the ambiguity margin): among equally good points the
        // filter's own estimate stands
        let limit = self.particles.first().map_or(f64::INFINITY, |b| {
            b.cost - ambiguity_margin(b.cost, self.residual_dof)
        });
        for i in 0..self.witnesses.len() {
            let w = self.witnesses[i];
            let better = w.cost < limit;
            let known = self
                .particles
                .iter()
                .any(|e| e.slot == w.slot && e.sample == w.sample);
            if better && !known {
                self.keep_best(w, k);
            }
        }
    }

    /// CPF step: re-evaluate, random walk, weight, resample.
    fn particle_step(
        &mut self,
        surfaces: &[LinkSurface],
        fits: &[WrenchFit],
        slots: &[u16],
        k: usize,
    ) {
        self.next.clear();
        for i in 0..self.particles.len() {
            let p = self.particles[i];
            let nb = &surfaces[p.slot as usize].neighbours[p.sample as usize];
            let here = self.eval(surfaces, fits, p.slot, p.sample);
            // the motion model: stay or move to a neighbour (one or two hops)
            let r = self.rand_u64();
            let mut s = nb[(r as usize) % NEIGHBOURS];
            if (r >> 32) & 1 == 1 {
                s = surfaces[p.slot as usize].neighbours[s as usize]
                    [((r >> 40) as usize) % NEIGHBOURS];
            }
            let moved = self.eval(surfaces, fits, p.slot, s);
            self.next
                .push(if moved.cost < here.cost { moved } else { here });
        }
        // a few uniform redraws: a contact that moved or a wrong start is found again
        let redraws = (k / 16).max(1);
        for _ in 0..redraws {
            let slot = slots[(self.rand_u64() as usize) % slots.len()];
            let ns = surfaces[slot as usize].samples.len() as u64;
            let s = (self.rand_u64() % ns) as u32;
            let p = self.eval(surfaces, fits, slot, s);
            self.next.push(p);
        }
        // weights exp(−(cost − min)/2), systematic resampling back to k
        let cmin = self
            .next
            .iter()
            .map(|p| p.cost)
            .fold(f64::INFINITY, f64::min);
        self.weights.clear();
        let mut total = 0.0;
        for p in &self.next {
            let w = (-(p.cost - cmin) * 0.5).exp();
            total += w;
            self.weights.push(total);
        }
        self.particles.clear();
        let step = total / k as f64;
        let mut u = self.rand_f64() * step;
        let mut j = 0;
        for _ in 0..k {
            while j + 1 < self.next.len() && self.weights[j] < u {
                j += 1;
            }
            self.particles.push(self.next[j]);
            u += step;
        }
        self.particles
            .sort_unstable_by(|a, b| a.cost.total_cmp(&b.cost));
    }

    /// Warm-started descent: each kept point walks downhill over its neighbours.
    fn descent_step(&mut self, surfaces: &[LinkSurface], fits: &[WrenchFit], k: usize) {
        let starts = self.particles.len().min(4);
        self.next.clear();
        for i in 0..starts {
            let mut cur = self.particles[i];
            cur = self.eval(surfaces, fits, cur.slot, cur.sample);
            self.next.push(cur);
            for _ in 0..self.cfg.descent_steps {
                let nb = surfaces[cur.slot as usize].neighbours[cur.sample as usize];
                let mut best = cur;
                for &s in &nb {
                    let p = self.eval(surfaces, fits, cur.slot, s);
                    self.next.push(p);
                    if p.cost < best.cost {
                        best = p;
                    }
                }
                if best.sample == cur.sample {
                    break;
                }
                cur = best;
            }
        }
        self.particles.clear();
        for i in 0..self.next.len() {
            let p = self.next[i];
            if self
                .particles
                .iter()
                .any(|e| e.slot == p.slot && e.sample == p.sample)
            {
                continue;
            }
            self.keep_best(p, k);
        }
    }

    /// The reported point, its force, and the ambiguity of the kept set. "As well" compares
    /// costs without the prior penalties: the penalty says which body to report among equally
    /// good ones, not that a child's equally good point is worse (counted with its penalty, a
    /// point of link 7 that explains the torques exactly as well as link 6's fell outside the
    /// margin, and a push the torques cannot place was reported on link 6 as unambiguous).
    ///
    /// The point reported is the medoid of the clusters of equally good points on the best
    /// point's body ([`medoid`]), not the best sample itself: where the torques fix the point
    /// only up to a curve (Panda link 3: joints 1–3 meet at the shoulder, and every point of a
    /// plane through it explains the moment they see), the best sample is wherever the noise
    /// puts it along the curve, often near an end, while the medoid is the Bayes estimate under
    /// distance loss with the equally good points equally likely. One cluster, or two (a tie,
    /// kept by the better cost), report the best sample as before.
    fn report(&mut self, surfaces: &[LinkSurface], fits: &[WrenchFit]) -> Located {
        let best = self.particles[0];
        let home = best.slot;
        let surf = &surfaces[home as usize];
        let s = &surf.samples[best.sample as usize];
        let fit = &fits[home as usize];
        let mu = self.cfg.mu;
        let pf_best = fit.fit(&s.point, &s.normal, mu);
        let best_raw = self.raw_cost(fits, &best);
        let delta = ambiguity_margin(best_raw, self.residual_dof);
        // "as well" also within what the sampling alone costs ([`WrenchFit::sampling_cost`])
        let as_well =
            delta + fit.sampling_cost(&s.point, &s.normal, &pf_best.force, 0.5 * surf.spacing);
        let limit = best_raw + as_well;
        let scale = self.penalty_scale;
        let raw = |p: &Particle| p.cost - fits[p.slot as usize].penalty * scale;
        let mut amb = Ambiguity {
            clusters: &mut self.clusters,
            home,
            other_bodies: 0,
            seen_slot: [u16::MAX; 8],
        };
        amb.clusters.clear();
        // the particles, then the witnesses: other points that still explain the torques as
        // well (the particles are sorted: the best sample heads the first cluster)
        for p in self.particles.iter().chain(&self.witnesses) {
            let r = raw(p);
            if r <= limit {
                amb.note(surfaces, p, r);
            }
        }
        let other_bodies = amb.other_bodies;
        let clusters = amb.clusters.len();
        // the likelihood of a cluster, exp(−Δcost/2) with the cost in units of the best fit's
        // reduced χ² (as the margin: `delta` is 6 such units)
        let unit = 2.0 * delta / 6.0;
        let sample = match self.cfg.report {
            PointReport::Best => best.sample,
            PointReport::Medoid => self
                .clusters
                .get(medoid(&self.clusters, |c| {
                    (-(c.cost - best_raw).max(0.0) / unit).exp()
                }))
                .map_or(best.sample, |c| c.sample),
        };
        let (sp, pf) = if sample == best.sample {
            (s, pf_best)
        } else {
            let sp = &surf.samples[sample as usize];
            (sp, fit.fit(&sp.point, &sp.normal, mu))
        };
        // the largest distance from the reported point to an equally good point of its body
        let mut spread = 0.0f64;
        for p in self.particles.iter().chain(&self.witnesses) {
            if p.slot == home && raw(p) <= limit {
                let q = surf.samples[p.sample as usize].point;
                spread = spread.max((q - sp.point).norm());
            }
        }
        // at the point itself: the forces within the margin along the fit's weakest direction;
        // then how far the other equally good points' forces are (the best sample's too, when
        // it is not the point reported)
        let f_rep = fit.rot * pf.force;
        let f_scale = f_rep.norm().max(1e-12);
        let mut force_spread = fit.force_range(&sp.point, &sp.normal, mu, &pf, delta);
        if sample != best.sample {
            force_spread = force_spread.max((fit.rot * pf_best.force - f_rep).norm() / f_scale);
        }
        for w in &self.witnesses {
            if raw(w) <= limit {
                let fw = fits[w.slot as usize].rot * w.force;
                force_spread = force_spread.max((fw - f_rep).norm() / f_scale);
            }
        }
        Located {
            slot: home as usize,
            sample: sample as usize,
            point: sp.point,
            force: pf.force,
            cost: pf.cost,
            candidates: clusters.max(1) as u32 + other_bodies,
            spread,
            force_spread,
        }
    }
}

/// One cluster (2 cm) of equally good points of the ambiguity report: its first point, the
/// best of the cluster (particles come sorted, witnesses follow).
#[derive(Clone, Copy, Debug)]
struct Cluster {
    point: Vector3<f64>,
    sample: u32,
    /// Cost without the prior penalty.
    cost: f64,
}

/// The index of the cluster whose point minimises the sum of distances to the others' (the
/// medoid; 0 when empty): the Bayes estimate under distance loss over the equally good points,
/// one per 2 cm cluster, i.e. about uniform along the curve or patch they cover (the torques
/// do not tell them apart, so none is likelier). Restricted to the clusters' own points, it
/// is a point of the surface (a mean of a curved set is not). Ties keep the lower index, the
/// better cost: two clusters, or one, report the best sample. `O(c²)`, `c` ≤ the particles and
/// witnesses.
fn medoid(clusters: &[Cluster], weight: impl Fn(&Cluster) -> f64) -> usize {
    let mut best = (0, f64::INFINITY);
    for (i, a) in clusters.iter().enumerate() {
        let sum: f64 = clusters
            .iter()
            .map(|b| weight(b) * (a.point - b.point).norm())
            .sum();
        // a tie within rounding keeps the earlier (better) cluster
        if sum < best.1 - 1e-9 {
            best = (i, sum);
        }
    }
    best.0
}

/// The ambiguity report being gathered: clusters (2 cm) of equally good points on the best
/// point's body, and the other bodies with such points.
struct Ambiguity<'a> {
    clusters: &'a mut Vec<Cluster>,
    home: u16,
    other_bodies: u32,
    seen_slot: [u16; 8],
}

impl Ambiguity<'_> {
    /// Counts `p`, a point that explains the torques as well as the best: a body of its own when
    /// on another body, else a new cluster when 2 cm from the others.
    fn note(&mut self, surfaces: &[LinkSurface], p: &Particle, raw: f64) {
        if p.slot != self.home {
            if !self.seen_slot.contains(&p.slot) {
                if let Some(e) = self.seen_slot.iter_mut().find(|e| **e == u16::MAX) {
                    *e = p.slot;
                }
                self.other_bodies += 1;
            }
            return;
        }
        let q = surfaces[p.slot as usize].samples[p.sample as usize].point;
        if self.clusters.len() < self.clusters.capacity()
            && !self
                .clusters
                .iter()
                .any(|c| (c.point - q).norm() < CLUSTER_RADIUS)
        {
            self.clusters.push(Cluster {
                point: q,
                sample: p.sample,
                cost: raw,
            });
        }
    }
}

/// Per-tick joint geometry of a model: each body's joint row `(o×a, a)` or `(a, 0)` in world
/// axes, and the chains of bodies to the root. Built once; [`JointRows::update`] per tick.
#[derive(Clone, Debug)]
pub struct JointRows {
    /// Per body: its wrench-dual row, world axes (times the mimic multiplier).
    rows: Vec<Vector6<f64>>,
    /// Per body: coordinate it drives.
    coord: Vec<usize>,
    /// Per body: the bodies from it to the root.
    chain: Vec<Vec<usize>>,
    /// Scratch per coordinate.
    per_coord: Vec<Vector6<f64>>,
}

impl JointRows {
    /// For `model`.
    pub fn new(model: &Model) -> Self {
        let nb = model.nbodies();
        let mut chain = Vec::with_capacity(nb);
        for i in 0..nb {
            let mut c = Vec::new();
            let mut b = Some(i);
            while let Some(j) = b {
                c.push(j);
                b = model.bodies()[j].parent;
            }
            chain.push(c);
        }
        Self {
            rows: vec![Vector6::zeros(); nb],
            coord: model.bodies().iter().map(|b| b.coord).collect(),
            chain,
            per_coord: vec![Vector6::zeros(); model.dof()],
        }
    }

    /// The bodies from `body` to the root.
    pub fn chain(&self, body: usize) -> &[usize] {
        &self.chain[body]
    }

    /// Recomputes the rows from the body poses of `ws` (after forward kinematics).
    pub fn update(&mut self, model: &Model, ws: &crate::dynamics::Workspace) {
        for (i, b) in model.bodies().iter().enumerate() {
            let x = ws.world_from_body(i);
            let a = x.rot * b.axis * b.multiplier;
            self.rows[i] = match b.kind {
                JointKind::Revolute => {
                    let oa = x.trans.cross(&a);
                    Vector6::new(oa.x, oa.y, oa.z, a.x, a.y, a.z)
                }
                JointKind::Prismatic => Vector6::new(a.x, a.y, a.z, 0.0, 0.0, 0.0),
            };
        }
    }

    /// The torque fit of `body` in its own frame (`rot`, `trans`: its world pose), weights
    /// `inv_var[c]` = 1/σ_c².
    pub fn fit(
        &mut self,
        body: usize,
        rot: &Matrix3<f64>,
        trans: &Vector3<f64>,
        tau: &[f64],
        inv_var: &[f64],
    ) -> WrenchFit {
        for r in self.per_coord.iter_mut() {
            *r = Vector6::zeros();
        }
        for &j in &self.chain[body] {
            self.per_coord[self.coord[j]] += self.rows[j];
        }
        let mut h = Matrix6::zeros();
        let mut g = Vector6::zeros();
        let mut tt = 0.0;
        for c in 0..tau.len() {
            tt += inv_var[c] * tau[c] * tau[c];
            let r = self.per_coord[c];
            if r == Vector6::zeros() {
                continue;
            }
            // world row (s_f, s_m) → body frame: a_b = Rᵀa, (o×a)_b = Rᵀ((o − t)×a)
            //   s_f,b = Rᵀ(s_f − t × s_m), s_m,b = Rᵀ s_m
            let sf = Vector3::new(r[0], r[1], r[2]);
            let sm = Vector3::new(r[3], r[4], r[5]);
            let sfb = rot.tr_mul(&(sf - trans.cross(&sm)));
            let smb = rot.tr_mul(&sm);
            let rb = Vector6::new(sfb.x, sfb.y, sfb.z, smb.x, smb.y, smb.z);
            h += rb * rb.transpose() * inv_var[c];
            g += rb * (tau[c] * inv_var[c]);
        }
        WrenchFit::from_blocks(&h, &g, tt)
    }

    /// `J_pᵀ f` of a point force (world axes) at `p` (world) on `body`, into `out`.
    pub fn torques(&mut self, body: usize, p: &Vector3<f64>, f: &Vector3<f64>, out: &mut [f64]) {
        out.fill(0.0);
        let m = p.cross(f);
        for &j in &self.chain[body] {
            let r = &self.rows[j];
            out[self.coord[j]] +=
                r[0] * f.x + r[1] * f.y + r[2] * f.z + r[3] * m.x + r[4] * m.y + r[5] * m.z;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use nalgebra::{DMatrix, DVector};

    /// Seeded uniform numbers in [−1, 1) (xorshift64).
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut x = seed;
        move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % 10_000) as f64 / 5_000.0 - 1.0
        }
    }

    /// The fit of torques `tau` seen through the joint map `s` (`τ = S·w`, unit weights).
    fn fit_of(s: &DMatrix<f64>, tau: &DVector<f64>) -> WrenchFit {
        let h = s.transpose() * s;
        let g = s.transpose() * tau;
        WrenchFit::from_blocks(
            &Matrix6::from_iterator(h.iter().cloned()),
            &Vector6::from_iterator(g.iter().cloned()),
            tau.norm_squared(),
        )
    }

    fn random_fit(seed: u64) -> WrenchFit {
        let mut r = uniform(seed);
        let s = DMatrix::from_fn(7, 6, |_, _| r());
        let tau = DVector::from_fn(7, |_, _| r());
        fit_of(&s, &tau)
    }

    /// A point force at `p`, pushing into a surface of normal `n` inside a 0.5 cone, seen
    /// through a random `rows × 6` joint map: `τ = S·[f; p × f]` exactly.
    struct PointForce {
        s: DMatrix<f64>,
        p: Vector3<f64>,
        n: Vector3<f64>,
        f: Vector3<f64>,
        tau: DVector<f64>,
    }

    fn point_force(rows: usize, seed: u64) -> PointForce {
        let mut r = uniform(seed);
        let s = DMatrix::from_fn(rows, 6, |_, _| r());
        let p = Vector3::new(0.05, 0.02, -0.1);
        let n = Vector3::new(0.0, 0.6, 0.8);
        let f = -n * 10.0 + Vector3::new(1.0, 0.0, 0.0);
        let m = p.cross(&f);
        let tau = &s * DVector::from_vec(vec![f.x, f.y, f.z, m.x, m.y, m.z]);
        PointForce { s, p, n, f, tau }
    }

    #[test]
    fn fit_minimises_the_cost_within_the_cone() {
        let n = Vector3::new(0.0, 0.0, 1.0);
        for seed in 1..20u64 {
            let w = random_fit(seed * 7919);
            let p = Vector3::new(0.1, -0.05, 0.2);
            let best = w.fit(&p, &n, 0.5);
            assert!(best.force.z <= 1e-12, "pushes into the surface");
            let ft = (best.force.x.powi(2) + best.force.y.powi(2)).sqrt();
            assert!(ft <= 0.5 * -best.force.z + 1e-9);
            // cost from the definition, and no feasible force on a grid does better
            let s = skew(&p);
            let m = w.a + w.b * s + (w.b * s).transpose() + s.transpose() * w.c * s;
            let bv = w.gf - s * w.gm;
            let cost = |f: &Vector3<f64>| w.tt - 2.0 * f.dot(&bv) + f.dot(&(m * f));
            assert!((cost(&best.force) - best.cost).abs() < 1e-9 * (1.0 + best.cost));
            let mut grid_best = f64::INFINITY;
            for i in 0..=20 {
                for j in 0..=20 {
                    for k in 1..=20 {
                        let fz = -(k as f64) * 0.1;
                        let fx = (i as f64 / 10.0 - 1.0) * 0.5 * -fz;
                        let fy = (j as f64 / 10.0 - 1.0) * 0.5 * -fz;
                        let f = Vector3::new(fx, fy, fz);
                        if (fx * fx + fy * fy).sqrt() <= 0.5 * -fz {
                            grid_best = grid_best.min(cost(&f));
                        }
                    }
                }
            }
            grid_best = grid_best.min(w.tt);
            // the ray search is exact to its bracketing: allow 1 % slack
            assert!(
                best.cost <= grid_best + 0.01 * (w.tt - grid_best).abs() + 1e-9,
                "seed {seed}: {} vs grid {grid_best}",
                best.cost
            );
        }
    }

    /// `sampling_cost` against its definition: at a point that explains the torques exactly,
    /// the largest cost, over directions along the surface, of the point moved by `h` with the
    /// force re-fitted (unconstrained: `τᵀΣ⁻¹τ − bᵀM⁻¹b`), by brute force over 360 directions.
    #[test]
    fn sampling_cost_is_the_worst_cost_of_a_point_moved_along_the_surface() {
        for (rows, seed) in [(7usize, 4242u64), (4, 4243)] {
            let PointForce { s, p, n, f, tau } = point_force(rows, seed);
            let fit = fit_of(&s, &tau);
            // small enough for the linearization (the moment p×f is bilinear in the point and
            // the force: the re-fitted force's change enters at second order)
            let h = 1e-6;
            let got = fit.sampling_cost(&p, &n, &f, h);
            // the re-fitted cost from the residual itself (a difference of costs would cancel)
            let refit = |q: &Vector3<f64>| {
                let sq = skew(q);
                let w = DMatrix::from_fn(6, 3, |i, j| {
                    if i < 3 {
                        f64::from(u8::from(i == j))
                    } else {
                        sq[(i - 3, j)]
                    }
                });
                let a = &s * w;
                let fq = a.clone().svd(true, true).solve(&tau, 1e-14).unwrap();
                (&tau - a * fq).norm_squared()
            };
            let (t1, t2) = tangents(&n);
            let moved: Vec<f64> = (0..360)
                .map(|k| {
                    let th = (k as f64).to_radians();
                    refit(&(p + (t1 * th.cos() + t2 * th.sin()) * h))
                })
                .collect();
            let brute = moved.iter().copied().fold(0.0f64, f64::max);
            assert!(
                (got - brute).abs() <= 1e-3 * brute,
                "{rows} joints: {got} vs {brute}"
            );
            // the point exact: four joints fix it only up to a curve, seven do not
            let least = moved.iter().copied().fold(f64::INFINITY, f64::min);
            if rows == 4 {
                assert!(least < 1e-3 * brute, "{least} vs {brute}");
            } else {
                assert!(least > 1e-3 * brute, "{least} vs {brute}");
            }
        }
    }

    /// The medoid over points along a curve (a quarter circle, the best cost at one end as the
    /// sampling may put it): the middle point, whose mean distance to a true point drawn
    /// uniformly from the curve is below the end's; two clusters, one or none: the first.
    #[test]
    fn medoid_of_a_curve_is_its_middle_and_ties_keep_the_best() {
        let arc = |t: f64| Vector3::new(0.1 * t.cos(), 0.1 * t.sin(), 0.0);
        let quarter = std::f64::consts::FRAC_PI_2;
        let clusters: Vec<Cluster> = (0..9u32)
            .map(|i| Cluster {
                point: arc(quarter * f64::from(i) / 8.0),
                sample: i,
                cost: 0.0,
            })
            .collect();
        let m = medoid(&clusters, |_| 1.0);
        assert_eq!(m, 4);
        // expected distance to a true point uniform along the arc, by quadrature
        let expected = |q: &Vector3<f64>| {
            (0..1000)
                .map(|k| (arc(quarter * (k as f64 + 0.5) / 1000.0) - q).norm())
                .sum::<f64>()
                / 1000.0
        };
        let (e_med, e_end) = (expected(&clusters[m].point), expected(&clusters[0].point));
        assert!(e_med < 0.6 * e_end, "{e_med} vs {e_end}");
        assert_eq!(medoid(&clusters[..2], |_| 1.0), 0);
        assert_eq!(medoid(&clusters[3..4], |_| 1.0), 0);
        assert_eq!(medoid(&[], |_| 1.0), 0);
    }

    #[test]
    fn exact_force_inside_the_cone_is_recovered() {
        // S of a generic 7-joint arm: a point force at p gives τ = S W(p) f; the fit at p finds f.
        let PointForce { s, p, n, f, tau } = point_force(7, 12345);
        let fit = fit_of(&s, &tau);
        let got = fit.fit(&p, &n, 0.5);
        assert!((got.force - f).norm() < 1e-8, "{:?} vs {f:?}", got.force);
        assert!(got.cost.abs() < 1e-8);
    }
}
