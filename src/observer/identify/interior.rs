//! A log-det barrier interior-point method for the physically consistent fit (`identify
//! --physical`): minimise the least-squares cost `f(z) = ½ zᵀHz − gᵀz` subject to linear matrix
//! inequalities `J_b(z) ⪰ 0` (each body's 4×4 pseudo-inertia, linear in z: Wensing, Kim &
//! Slotine, RA-L 2017) and lower bounds `z_c ≥ l_c` (friction, armature, a mass's positivity).
//! The problem is convex, and its optimum may lie on the cone's boundary (a rank-deficient
//! pseudo-inertia), which a parametrisation such as log-Cholesky reaches only at infinity.
//!
//! The barrier method of Boyd & Vandenberghe, *Convex Optimization* (2004), §11.3 and §11.6:
//! for an increasing `t`, minimise `t·f(z) + φ(z)` with
//! `φ(z) = −Σ_b log det J_b(z) − Σ_c log(z_c − l_c)` by Newton's method (the centering step),
//! from the previous centre. The barrier's gradient and Hessian are `∂φ/∂z_k = −tr(J⁻¹A_k)` and
//! `∂²φ/∂z_k∂z_l = tr(J⁻¹A_k J⁻¹A_l)` (§11.6, with `A_k = ∂J/∂z_k`), evaluated as `−tr(B_k)` and
//! `⟨B_k, B_l⟩` with `B_k = L⁻¹A_kL⁻ᵀ`, `J = LLᵀ`. The exact centre `z*(t)` gives a dual feasible
//! point, `Z_b = J_b⁻¹/t ⪰ 0`, `ν_c = 1/(t·(z_c − l_c))` (§11.6.2), whose duality gap `m/t`
//! (`m` = 4 per body + 1 per bound, the barrier's degree) bounds `f(z*(t)) − f*`: the method
//! stops when it is below [`GAP_TOLERANCE`] of the start's excess cost over the unconstrained
//! minimum, or when a centering no longer converges (rounding: near the boundary the barrier's
//! Hessian grows as `1/λ_min(J)²` and swamps the cost's), with the last centre reached.
//!
//! The line search is exact and keeps every `J ≻ 0`: along the Newton direction `Δ`, with `μ_i`
//! the eigenvalues of `L⁻¹·ΔJ·L⁻ᵀ` (and `Δz_c/(z_c − l_c)` for a bound), the barrier objective
//! is `ψ(α) = t·(α·∇fᵀΔ + ½α²·ΔᵀHΔ) − Σ ln(1 + α·μ_i)` in closed form, convex on the feasible
//! interval `1 + α·μ_i > 0`, and is minimised there by safeguarded one-dimensional Newton. No
//! cost difference is formed, so the search keeps working when `t·f` dwarfs its changes.

use super::physical::pseudo_inertia;
use crate::spatial::PARAMS_PER_BODY;
use nalgebra::{DMatrix, DVector, Matrix4};

/// The duality gap at which the method stops, relative to the start's excess cost over the
/// unconstrained minimum (a bound on the suboptimality: module docs).
pub(super) const GAP_TOLERANCE: f64 = 1e-10;

/// The factor by which `t` grows between centering steps (Boyd & Vandenberghe §11.3.1: 10–20
/// is typical; the Newton steps per centering grow slowly with it).
const T_FACTOR: f64 = 20.0;

/// The largest number of centering steps (each a Newton minimisation).
const MAX_OUTER: usize = 60;

/// The largest number of Newton steps per centering.
const MAX_NEWTON: usize = 50;

/// A centering ends when `ψ` is within `CENTRED·m` of its minimum (the Newton decrement's
/// estimate `λ²/2`, §9.5.1): an error in the cost of `CENTRED·m/t`, a small fraction of the
/// gap `m/t` the centre certifies.
const CENTRED: f64 = 1e-9;

/// The polish of the last centre: Newton steps until `λ²/2 ≤ POLISHED·m`, at most
/// [`POLISH_STEPS`].
const POLISHED: f64 = 1e-20;

/// The most Newton steps of the polish.
const POLISH_STEPS: usize = 8;

/// One constraint, in the scaled parameters z.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Constraint {
    /// A body's pseudo-inertia `J(z) ⪰ 0`: its 10-vector `[m, h, I]` (the order of
    /// [`crate::spatial::SpatialInertia::to_params`]) is `p_k = z[cols[k]]·scale[k]`.
    Body {
        /// Indices into z of the 10 parameters.
        cols: [usize; PARAMS_PER_BODY],
        /// The unscaled parameter per unit of z.
        scale: [f64; PARAMS_PER_BODY],
    },
    /// `z[col] ≥ lower`.
    Lower {
        /// Index into z.
        col: usize,
        /// The bound (scaled).
        lower: f64,
    },
}

impl Constraint {
    /// The barrier's degree: the size of the matrix (4) or 1.
    fn degree(&self) -> f64 {
        match self {
            Constraint::Body { .. } => 4.0,
            Constraint::Lower { .. } => 1.0,
        }
    }
}

/// A constraint's dual variable at the end.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(not(test), allow(dead_code))]
pub(super) enum Dual {
    /// `Z = J⁻¹/t ⪰ 0`, the multiplier of a body's LMI.
    Body(Matrix4<f64>),
    /// `ν = 1/(t·(z_c − l))`, the multiplier of a bound.
    Lower(f64),
}

/// The outcome of [`minimise`].
#[derive(Clone, Debug)]
pub(super) struct Outcome {
    /// The last centre: strictly feasible.
    pub z: DVector<f64>,
    /// Newton steps taken, over all centerings.
    pub newton_steps: usize,
    /// Centering steps (values of t).
    pub centerings: usize,
    /// The duality gap `m/t` at the end (`f(z) − f* ≤ m/t` up to the centering's accuracy)
    /// relative to the start's excess cost over the unconstrained minimum.
    pub relative_gap: f64,
    /// Per constraint, its dual variable (read by the tests' KKT checks).
    #[cfg_attr(not(test), allow(dead_code))]
    pub duals: Vec<Dual>,
}

/// Why [`minimise`] could not run.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Failure {
    /// The start is not strictly feasible.
    InfeasibleStart,
    /// A Newton system could not be solved or a value was not finite.
    Numerical,
}

/// The pseudo-inertia of a body constraint at z.
pub(super) fn body_matrix(
    z: &DVector<f64>,
    cols: &[usize; PARAMS_PER_BODY],
    scale: &[f64; PARAMS_PER_BODY],
) -> Matrix4<f64> {
    let p: [f64; PARAMS_PER_BODY] = std::array::from_fn(|k| z[cols[k]] * scale[k]);
    pseudo_inertia(&p)
}

/// `∂J/∂p_k`: the pseudo-inertia of the k-th unit 10-vector (J is linear in p).
fn basis() -> [Matrix4<f64>; PARAMS_PER_BODY] {
    std::array::from_fn(|k| {
        let mut e = [0.0; PARAMS_PER_BODY];
        e[k] = 1.0;
        pseudo_inertia(&e)
    })
}

/// Lower Cholesky factor of a symmetric matrix, if positive definite.
fn cholesky4(j: &Matrix4<f64>) -> Option<Matrix4<f64>> {
    j.cholesky().map(|c| c.l())
}

/// `L⁻¹·A·L⁻ᵀ` for lower triangular L.
fn congruence(l: &Matrix4<f64>, a: &Matrix4<f64>) -> Matrix4<f64> {
    let x = l.solve_lower_triangular(a).unwrap_or_else(Matrix4::zeros);
    let y = l
        .solve_lower_triangular(&x.transpose())
        .unwrap_or_else(Matrix4::zeros);
    // symmetric up to rounding: symmetrise
    (y + y.transpose()) * 0.5
}

/// Whether z is strictly feasible.
pub(super) fn strictly_feasible(z: &DVector<f64>, constraints: &[Constraint]) -> bool {
    constraints.iter().all(|c| match c {
        Constraint::Body { cols, scale } => cholesky4(&body_matrix(z, cols, scale)).is_some(),
        Constraint::Lower { col, lower } => z[*col] > *lower,
    })
}

/// The barrier's gradient and Hessian at z (added into `grad`, `hess`), and per constraint the
/// data of the line search: the Cholesky factor and the congruent basis `B_k` of a body, the
/// slack of a bound. `None` if some constraint is not strictly satisfied.
fn barrier_terms(
    z: &DVector<f64>,
    constraints: &[Constraint],
    e: &[Matrix4<f64>; PARAMS_PER_BODY],
    grad: &mut DVector<f64>,
    hess: &mut DMatrix<f64>,
) -> Option<Vec<LineData>> {
    let mut data = Vec::with_capacity(constraints.len());
    for c in constraints {
        match c {
            Constraint::Body { cols, scale } => {
                let l = cholesky4(&body_matrix(z, cols, scale))?;
                let b: [Matrix4<f64>; PARAMS_PER_BODY] =
                    std::array::from_fn(|k| congruence(&l, &(e[k] * scale[k])));
                for k in 0..PARAMS_PER_BODY {
                    grad[cols[k]] -= b[k].trace();
                    for m in 0..PARAMS_PER_BODY {
                        hess[(cols[k], cols[m])] += b[k].dot(&b[m]);
                    }
                }
                data.push(LineData::Body(Box::new(b)));
            }
            Constraint::Lower { col, lower } => {
                let s = z[*col] - lower;
                if s <= 0.0 || !s.is_finite() {
                    return None;
                }
                grad[*col] -= 1.0 / s;
                hess[(*col, *col)] += 1.0 / (s * s);
                data.push(LineData::Lower(s));
            }
        }
    }
    Some(data)
}

/// What the line search needs of one constraint at the current point.
enum LineData {
    /// `B_k = L⁻¹A_kL⁻ᵀ`.
    Body(Box<[Matrix4<f64>; PARAMS_PER_BODY]>),
    /// The slack `z_c − l`.
    Lower(f64),
}

/// The step along a Newton direction minimising `ψ(α) = t·(α·a + ½α²·b) − Σ ln(1 + α·μ_i)`
/// (module docs) on the interval where every `1 + α·μ_i > 0`: safeguarded Newton on `ψ'`,
/// bracketed. `ψ'(0) < 0` for a descent direction.
fn exact_step(t: f64, a: f64, b: f64, mu: &[f64]) -> f64 {
    let d1 = |al: f64| t * (a + al * b) - mu.iter().map(|m| m / (1.0 + al * m)).sum::<f64>();
    let d2 = |al: f64| t * b + mu.iter().map(|m| (m / (1.0 + al * m)).powi(2)).sum::<f64>();
    let amax = mu
        .iter()
        .filter(|&&m| m < 0.0)
        .map(|m| -1.0 / m)
        .fold(f64::INFINITY, f64::min);
    let (mut lo, mut hi) = (0.0, amax);
    if !hi.is_finite() {
        hi = 1.0;
        while d1(hi) < 0.0 && hi < 1e12 {
            hi *= 2.0;
        }
    }
    // the full Newton step when inside, else halfway to the boundary
    let mut al = if 1.0 < hi { 1.0 } else { 0.5 * hi };
    for _ in 0..200 {
        let g = d1(al);
        if !g.is_finite() {
            hi = al;
            al = 0.5 * (lo + hi);
            continue;
        }
        if g < 0.0 {
            lo = al;
        } else {
            hi = al;
        }
        if g.abs() <= 1e-13 * (t * a).abs() || hi - lo <= 1e-15 * hi {
            break;
        }
        let next = al - g / d2(al);
        al = if next > lo && next < hi {
            next
        } else {
            0.5 * (lo + hi)
        };
    }
    al.min(hi)
}

/// Minimises `½ zᵀHz − gᵀz` subject to `constraints` from the strictly feasible `start`
/// (module docs). `f_unc` is the unconstrained minimum of the cost (or a lower bound of the
/// constrained one): it sets the first `t` and the stopping gap.
pub(super) fn minimise(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    constraints: &[Constraint],
    start: &DVector<f64>,
    f_unc: f64,
) -> Result<Outcome, Failure> {
    if !strictly_feasible(start, constraints) {
        return Err(Failure::InfeasibleStart);
    }
    let e = basis();
    let cost = |z: &DVector<f64>| 0.5 * z.dot(&(h * z)) - g.dot(z);
    let m: f64 = constraints.iter().map(Constraint::degree).sum();
    let mut z = start.clone();
    // the first t: the barrier's gap m/t equal to the start's excess over the lower bound
    let excess = (cost(&z) - f_unc).max(1e-300);
    let mut t = m.max(1.0) / excess;
    let target_gap = GAP_TOLERANCE * excess;
    let (mut newton_steps, mut centerings) = (0, 0);
    // the last centre reached and its t
    let mut centre: Option<(DVector<f64>, f64)> = None;
    for _ in 0..MAX_OUTER {
        centerings += 1;
        let threshold = CENTRED * m.max(1.0);
        let (centred, steps) =
            newton_centre(h, g, constraints, &e, &mut z, t, threshold, MAX_NEWTON)?;
        newton_steps += steps;
        if !centred {
            // rounding stops Newton's method once the barrier's Hessian (∝ 1/λ_min(J)² near
            // the boundary) outgrows the cost's: the last centre is the result
            break;
        }
        centre = Some((z.clone(), t));
        if m / t <= target_gap || m == 0.0 {
            // polish the last centre: Newton's quadratic convergence takes it far below the
            // centering tolerance in a few steps, and the duals' stationarity with it
            let mut polished = z.clone();
            let threshold = POLISHED * m.max(1.0);
            if let Ok((_, steps)) = newton_centre(
                h,
                g,
                constraints,
                &e,
                &mut polished,
                t,
                threshold,
                POLISH_STEPS,
            ) {
                newton_steps += steps;
                centre = Some((polished, t));
            }
            break;
        }
        t *= T_FACTOR;
    }
    if let Some((zc, tc)) = centre {
        z = zc;
        t = tc;
    }
    let duals = constraints
        .iter()
        .map(|c| match c {
            Constraint::Body { cols, scale } => {
                let j = body_matrix(&z, cols, scale);
                let inv = j.try_inverse().unwrap_or_else(Matrix4::zeros);
                Dual::Body((inv + inv.transpose()) * (0.5 / t))
            }
            Constraint::Lower { col, lower } => Dual::Lower(1.0 / (t * (z[*col] - lower))),
        })
        .collect();
    Ok(Outcome {
        z,
        newton_steps,
        centerings,
        relative_gap: m / t / excess,
        duals,
    })
}

/// Newton's method on `ψ = t·f + φ` from z (module docs), until the Newton decrement's `λ²/2`
/// is at most `threshold` (then `true`), a step no longer moves z, or `max_steps`. Returns
/// whether z is centred and the steps taken.
#[allow(clippy::too_many_arguments)]
fn newton_centre(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    constraints: &[Constraint],
    e: &[Matrix4<f64>; PARAMS_PER_BODY],
    z: &mut DVector<f64>,
    t: f64,
    threshold: f64,
    max_steps: usize,
) -> Result<(bool, usize), Failure> {
    let np = g.len();
    let mut steps = 0;
    for _ in 0..max_steps {
        // Newton on ψ = t·f + φ
        let mut grad = (h * &*z - g) * t;
        let mut hess = h * t;
        let data =
            barrier_terms(z, constraints, e, &mut grad, &mut hess).ok_or(Failure::Numerical)?;
        let rhs = -&grad;
        let mut ridge = 0.0;
        let dir = loop {
            let mut k = hess.clone();
            for i in 0..np {
                k[(i, i)] += ridge;
            }
            if let Some(c) = k.cholesky() {
                break c.solve(&rhs);
            }
            let diag = (0..np).map(|i| hess[(i, i)].abs()).fold(0.0, f64::max);
            ridge = if ridge == 0.0 {
                1e-14 * diag.max(1e-300)
            } else {
                ridge * 100.0
            };
            if ridge > diag {
                return Err(Failure::Numerical);
            }
        };
        steps += 1;
        // the Newton decrement λ² = −∇ψᵀΔ ([`CENTRED`])
        let lambda2 = rhs.dot(&dir);
        if !lambda2.is_finite() {
            return Err(Failure::Numerical);
        }
        if lambda2 <= 2.0 * threshold {
            return Ok((true, steps));
        }
        // the line search (module docs)
        let a = (h * &*z - g).dot(&dir);
        let b = dir.dot(&(h * &dir));
        let mut mu = Vec::with_capacity(4 * constraints.len());
        for (c, d) in constraints.iter().zip(&data) {
            match (c, d) {
                (Constraint::Body { cols, .. }, LineData::Body(bk)) => {
                    let mut dj = Matrix4::zeros();
                    for k in 0..PARAMS_PER_BODY {
                        dj += bk[k] * dir[cols[k]];
                    }
                    mu.extend(dj.symmetric_eigenvalues().iter());
                }
                (Constraint::Lower { col, .. }, LineData::Lower(s)) => mu.push(dir[*col] / s),
                _ => unreachable!("data follow the constraints"),
            }
        }
        let mut alpha = exact_step(t, a, b, &mu);
        // rounding at the boundary: step back until the point is strictly feasible
        let mut next = &*z + &dir * alpha;
        let mut tries = 0;
        while !strictly_feasible(&next, constraints) {
            tries += 1;
            if tries > 60 {
                return Err(Failure::Numerical);
            }
            alpha *= 0.5;
            next = &*z + &dir * alpha;
        }
        let moved = (&next - &*z).amax();
        *z = next;
        if moved <= 1e-16 * z.amax() {
            break;
        }
    }
    Ok((false, steps))
}

/// The unconstrained minimum of `½ zᵀHz − gᵀz` and its minimiser (`None` for the minimiser when
/// H is singular: the minimum is then taken over H's range, by its eigen-decomposition; −∞ when
/// g leaves the range).
pub(super) fn unconstrained(h: &DMatrix<f64>, g: &DVector<f64>) -> (f64, Option<DVector<f64>>) {
    if let Some(c) = h.clone().cholesky() {
        let z = c.solve(g);
        return (-0.5 * g.dot(&z), Some(z));
    }
    let eig = h.clone().symmetric_eigen();
    let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let mut f = 0.0;
    for (i, &lam) in eig.eigenvalues.iter().enumerate() {
        let proj = eig.eigenvectors.column(i).dot(g);
        if lam > 1e-12 * top {
            f -= 0.5 * proj * proj / lam;
        } else if proj.abs() > 1e-9 * g.norm() {
            return (f64::NEG_INFINITY, None);
        }
    }
    (f, None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::params::SplitMix;
    use crate::observer::identify::physical::tests::body;
    use crate::spatial::SpatialInertia;
    use nalgebra::{Matrix3, SymmetricEigen, Vector3, Vector4};

    fn one_body() -> Vec<Constraint> {
        vec![Constraint::Body {
            cols: std::array::from_fn(|k| k),
            scale: [1.0; PARAMS_PER_BODY],
        }]
    }

    fn cost(h: &DMatrix<f64>, g: &DVector<f64>, z: &DVector<f64>) -> f64 {
        0.5 * z.dot(&(h * z)) - g.dot(z)
    }

    /// `M` with `vec(J(p)) = M·p` (16 × 10): J is linear in p.
    fn vec_map() -> DMatrix<f64> {
        let e = basis();
        DMatrix::from_fn(16, PARAMS_PER_BODY, |r, k| e[k][(r / 4, r % 4)])
    }

    /// A random rank-`r` regressor W (rows × 10).
    fn regressor(rng: &mut SplitMix, rows: usize, r: usize) -> DMatrix<f64> {
        let a = DMatrix::from_fn(rows, r, |_, _| rng.uniform(-1.0, 1.0));
        let b = DMatrix::from_fn(r, PARAMS_PER_BODY, |_, _| rng.uniform(-1.0, 1.0));
        a * b
    }

    /// The KKT conditions of the result, from its dual alone (Boyd & Vandenberghe §5.9.2, §11.6):
    /// Z ⪰ 0; stationarity `Hz − g = A*(Z)`, `A*(Z)_k = ⟨Z, A_k⟩`; complementary slackness
    /// `⟨Z, J⟩`; and the duality gap `f(z) − d(Z)` with the Lagrange dual
    /// `d(Z) = min_z f(z) − ⟨Z, J(z)⟩ = −½ (g + A*Z)ᵀ H⁻¹ (g + A*Z)` (H positive definite), an
    /// independent bound on `f(z) − f*`. Returns (stationarity residual relative to ‖g‖,
    /// ⟨Z, J⟩, f(z) − d(Z)).
    fn kkt(h: &DMatrix<f64>, g: &DVector<f64>, out: &Outcome) -> (f64, f64, f64) {
        let Dual::Body(zd) = &out.duals[0] else {
            panic!("one body")
        };
        assert!(zd.symmetric_eigenvalues().min() >= 0.0, "{zd}");
        let e = basis();
        let adj = DVector::from_fn(PARAMS_PER_BODY, |k, _| zd.dot(&e[k]));
        let grad = h * &out.z - g;
        let j = body_matrix(&out.z, &std::array::from_fn(|k| k), &[1.0; 10]);
        let ga = g + &adj;
        let dual = -0.5 * ga.dot(&h.clone().cholesky().expect("positive definite").solve(&ga));
        (
            (grad - adj).norm() / g.norm(),
            zd.dot(&j),
            cost(h, g, &out.z) - dual,
        )
    }

    #[test]
    fn strictly_feasible_unconstrained_optimum_is_reached() {
        // data from a physical body through a full-rank regressor: the unconstrained optimum is
        // strictly feasible, and the barrier method converges to it
        let mut rng = SplitMix(3);
        let w = regressor(&mut rng, 40, PARAMS_PER_BODY);
        let p = DVector::from_row_slice(&body());
        let (h, g) = (w.transpose() * &w, w.transpose() * (&w * &p));
        let (f_unc, z_unc) = unconstrained(&h, &g);
        let z_unc = z_unc.expect("full rank");
        let start = DVector::from_row_slice(&body()) * 0.5;
        let out = minimise(&h, &g, &one_body(), &start, f_unc).unwrap();
        // the cost within the gap's bound of the optimum, and the point close to it (the
        // barrier's pull, ∝ 1/t, displaces the centre by ~1e-8 of ‖z‖ at this gap)
        let rel = (cost(&h, &g, &out.z) - f_unc) / (cost(&h, &g, &start) - f_unc);
        assert!(rel <= GAP_TOLERANCE, "{rel:e}");
        assert!(
            (&out.z - &z_unc).norm() <= 1e-6 * z_unc.norm(),
            "{} {}",
            (&out.z - &z_unc).norm(),
            out.newton_steps
        );
    }

    #[test]
    fn frobenius_nearest_pseudo_inertia_is_the_eigenvalue_clamp() {
        // with H = MᵀM (M: p ↦ vec J(p)) the cost is ½‖J(z) − J_target‖²_F + const, whose
        // minimiser over the PSD cone is J_target with its negative eigenvalues set to zero
        // (Higham 1988): an independent reference on the boundary
        let m = vec_map();
        let h = m.transpose() * &m;
        let mut rng = SplitMix(11);
        for _ in 0..5 {
            let mut target = pseudo_inertia(&body());
            let v = Vector4::from_fn(|_, _| rng.uniform(-1.0, 1.0)).normalize();
            target -= v * v.transpose() * rng.uniform(0.05, 2.0);
            let eig = SymmetricEigen::new(target);
            assert!(eig.eigenvalues.min() < 0.0);
            let clamped = eig.eigenvectors
                * Matrix4::from_diagonal(&eig.eigenvalues.map(|x| x.max(0.0)))
                * eig.eigenvectors.transpose();
            let tv = DVector::from_fn(16, |r, _| target[(r / 4, r % 4)]);
            let g = m.transpose() * tv;
            let (f_unc, _) = unconstrained(&h, &g);
            let start = DVector::from_row_slice(&body());
            let out = minimise(&h, &g, &one_body(), &start, f_unc).unwrap();
            let j = body_matrix(&out.z, &std::array::from_fn(|k| k), &[1.0; 10]);
            let err = (j - clamped).norm() / clamped.norm();
            assert!(err <= 1e-8, "{err:e}");
            // on the boundary: the smallest eigenvalue ≈ 0 relative to the trace, ≥ 0
            let lmin = j.symmetric_eigenvalues().min();
            assert!(lmin >= 0.0 && lmin <= 1e-8 * j.trace(), "{lmin:e}");
            // KKT: the cost's gradient is the dual's image (normal to the cone's face), with
            // complementary slackness
            let (res, slack, gap) = kkt(&h, &g, &out);
            let excess = cost(&h, &g, &start) - f_unc;
            eprintln!("Frobenius projection: stationarity {res:.2e}, <Z, J> {:.2e}, f - d(Z) {:.2e} of the start's excess", slack / excess, gap / excess);
            // Euclidean stationarity is as good as J⁻¹ (J nearly singular: ~1e-12 of its
            // trace) can be formed; the duality gap below is the sharp certificate (any Z ⪰ 0
            // gives d(Z) ≤ f*)
            assert!(res <= 1e-4, "stationarity {res:e}");
            assert!(slack >= 0.0 && slack <= 1e-9 * excess, "⟨Z, J⟩ = {slack:e}");
            assert!(gap >= 0.0 && gap <= 1e-9 * excess, "f − d = {gap:e}");
        }
    }

    #[test]
    fn point_mass_optimum_through_a_rank_6_regressor_is_reached() {
        // the case log-Cholesky + LM stops 2.6e-3 of the excess short of (README): data from a
        // point mass (rank-1 pseudo-inertia) seen through a rank-6 regressor; the optimal cost
        // is that of the point mass itself (zero residual)
        let mut rng = SplitMix(5);
        for _ in 0..3 {
            let w = regressor(&mut rng, 60, 6);
            let c = Vector3::from_fn(|_, _| rng.uniform(-0.2, 0.2));
            let truth = SpatialInertia::from_com(rng.uniform(0.5, 3.0), &c, &Matrix3::zeros());
            let p = DVector::from_row_slice(&truth.to_params());
            let (h, g) = (w.transpose() * &w, w.transpose() * (&w * &p));
            let f_star = cost(&h, &g, &p);
            let (f_unc, z_unc) = unconstrained(&h, &g);
            assert!(z_unc.is_none(), "rank 6: singular");
            assert!((f_unc - f_star).abs() <= 1e-9 * f_star.abs());
            let start = DVector::from_row_slice(&body());
            let out = minimise(&h, &g, &one_body(), &start, f_unc).unwrap();
            let rel = (cost(&h, &g, &out.z) - f_star) / (cost(&h, &g, &start) - f_star);
            eprintln!(
                "point mass, rank 6: {rel:.3e} of the start's excess cost left, {} Newton steps, {} centerings",
                out.newton_steps, out.centerings
            );
            assert!(rel <= 1e-8, "{rel:e}");
            assert!(strictly_feasible(&out.z, &one_body()));
        }
    }

    #[test]
    fn bounds_end_on_their_face_with_positive_multipliers() {
        // two free scalars z0 ≥ 0 (optimum −1 unconstrained: ends at 0) and z1 ≥ 0 (optimum 2:
        // interior) with a coupling; the constrained optimum in closed form: z0 = 0, z1 solves
        // the remaining row
        let h = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let zu = DVector::from_row_slice(&[-1.0, 2.0]);
        let g = &h * &zu;
        let cons = vec![
            Constraint::Lower { col: 0, lower: 0.0 },
            Constraint::Lower { col: 1, lower: 0.0 },
        ];
        let (f_unc, _) = unconstrained(&h, &g);
        let start = DVector::from_row_slice(&[1.0, 1.0]);
        let out = minimise(&h, &g, &cons, &start, f_unc).unwrap();
        let z1 = g[1] / h[(1, 1)];
        assert!(out.z[0] >= 0.0 && out.z[0] <= 1e-9, "{}", out.z[0]);
        assert!((out.z[1] - z1).abs() <= 1e-9 * z1, "{} vs {z1}", out.z[1]);
        // the multiplier of the active bound is the gradient there; the inactive one's is ~0
        let grad = &h * &out.z - &g;
        let (Dual::Lower(n0), Dual::Lower(n1)) = (&out.duals[0], &out.duals[1]) else {
            panic!()
        };
        assert!((n0 - grad[0]).abs() <= 1e-8 * grad[0].abs() && grad[0] > 0.0);
        assert!(n1.abs() <= 1e-9, "{n1}");
    }

    #[test]
    fn exact_step_minimises_the_line_function() {
        // ψ(α) against a fine grid over its feasible interval
        let (t, a, b) = (3.0, -2.0, 0.7);
        let mu = [0.4, -0.9, 0.1, -0.05];
        let psi = |al: f64| {
            t * (al * a + 0.5 * al * al * b) - mu.iter().map(|m| (1.0 + al * m).ln()).sum::<f64>()
        };
        let al = exact_step(t, a, b, &mu);
        let amax = 1.0 / 0.9;
        assert!(al > 0.0 && al < amax);
        for i in 1..1000 {
            let x = amax * i as f64 / 1000.0;
            assert!(psi(al) <= psi(x) + 1e-12, "{al} vs {x}");
        }
    }
}
