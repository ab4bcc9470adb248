//! Physically consistent identification (`identify --physical`): every fitted body's
//! pseudo-inertia `J = [[Σ, h], [hᵀ, m]]` (`Σ = ½ tr(I)·1 − I`, `I` about the body origin) kept
//! positive semi-definite — the LMI of Wensing, Kim & Slotine (RA-L 2017), which implies m ≥ 0,
//! a positive semi-definite rotational inertia and the triangle inequalities. The least squares'
//! quadratic cost (in the scaled parameters z) `f = ½ zᵀ H z − gᵀ z` under these LMIs is a convex
//! problem (a semi-definite program), solved by [`solve`]: the unconstrained optimum when it is
//! strictly feasible, else the log-det barrier interior-point method of [`super::interior`],
//! which reaches optima on the cone's boundary (rank-deficient pseudo-inertias).
//!
//! A fitted mass (the `masses` map) is kept positive (a scaled body is physical exactly then);
//! other parameters with a lower bound (friction, armature) keep it.
//!
//! # Why not log-Cholesky alone
//! The log-Cholesky parametrisation of Rucker & Wensing (2022), `J = U·Uᵀ` with U upper
//! triangular, diagonal `exp(ξ_0..3)` and off-diagonal `ξ_4..9`, makes every ξ ∈ R¹⁰ a physical
//! body, and [`solve_lm`] minimises f over ξ by Levenberg–Marquardt. But where the data want a
//! body on the boundary of the cone (on the real Panda log every one of the seven links), ξ heads
//! to −∞ and the Jacobian vanishes with `exp(ξ)`: the damping climbs (μ to 1e8–1e11) and it stops
//! far from the optimum, wherever the ill-conditioned null directions of the inertial regressor
//! left it. It approaches the cost by continuation, a ridge toward the start
//! `λ·‖z − z₀‖²/2`, `λ` from 1e-2 to 1e-7 of the normal matrix's mean diagonal
//! ([`CONTINUATION_RIDGES`]), then none, each stage from the last one's optimum (and plain
//! Levenberg–Marquardt from the start, the lower cost of the two kept), and still stopped 2.6e-3
//! of the start's excess cost short on a point-mass body seen through a rank-6 regressor
//! (README, "Friction models, physical fits, uncertainty"). It is kept as the fallback should
//! the interior-point method fail numerically.

use super::interior::{self, Constraint};
use crate::dynamics::params::ThetaKind;
use crate::spatial::PARAMS_PER_BODY;
use nalgebra::{DMatrix, DVector, Matrix4};

/// The 10-vector `[m, hx, hy, hz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]` of a pseudo-inertia.
pub(super) fn params_of(j: &Matrix4<f64>) -> [f64; PARAMS_PER_BODY] {
    let tr = j[(0, 0)] + j[(1, 1)] + j[(2, 2)];
    [
        j[(3, 3)],
        j[(0, 3)],
        j[(1, 3)],
        j[(2, 3)],
        tr - j[(0, 0)],
        -j[(0, 1)],
        tr - j[(1, 1)],
        -j[(0, 2)],
        -j[(1, 2)],
        tr - j[(2, 2)],
    ]
}

/// The pseudo-inertia of a 10-vector.
pub(crate) fn pseudo_inertia(p: &[f64]) -> Matrix4<f64> {
    let (ixx, iyy, izz) = (p[4], p[6], p[9]);
    let half = 0.5 * (ixx + iyy + izz);
    Matrix4::new(
        half - ixx,
        -p[5],
        -p[7],
        p[1],
        -p[5],
        half - iyy,
        -p[8],
        p[2],
        -p[7],
        -p[8],
        half - izz,
        p[3],
        p[1],
        p[2],
        p[3],
        p[0],
    )
}

/// Position of ξ_4..9 in U (row, column).
const OFF_DIAG: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

fn upper_of(xi: &[f64]) -> Matrix4<f64> {
    let mut u = Matrix4::zeros();
    for i in 0..4 {
        u[(i, i)] = xi[i].exp();
    }
    for (k, &(r, c)) in OFF_DIAG.iter().enumerate() {
        u[(r, c)] = xi[4 + k];
    }
    u
}

/// The 10-vector of log-Cholesky coordinates ξ.
pub(crate) fn params_from_log_cholesky(xi: &[f64]) -> [f64; PARAMS_PER_BODY] {
    let u = upper_of(xi);
    params_of(&(u * u.transpose()))
}

/// `∂π/∂ξ` (10 × 10, column i = derivative along ξ_i).
fn jacobian(xi: &[f64]) -> [[f64; PARAMS_PER_BODY]; PARAMS_PER_BODY] {
    let u = upper_of(xi);
    let mut out = [[0.0; PARAMS_PER_BODY]; PARAMS_PER_BODY];
    for (i, col) in out.iter_mut().enumerate() {
        let mut e = Matrix4::zeros();
        if i < 4 {
            e[(i, i)] = u[(i, i)];
        } else {
            let (r, c) = OFF_DIAG[i - 4];
            e[(r, c)] = 1.0;
        }
        let dj = e * u.transpose() + u * e.transpose();
        *col = params_of(&dj);
    }
    out
}

/// Log-Cholesky coordinates of a body's 10-vector, made strictly physical first (its
/// pseudo-inertia lifted to a smallest eigenvalue of `1e-9·trace`, a massless body given 1 g).
pub(crate) fn log_cholesky_of(p: &[f64]) -> [f64; PARAMS_PER_BODY] {
    let mut j = pseudo_inertia(p);
    if j[(3, 3)] <= 0.0 && j.trace() <= 0.0 {
        j = Matrix4::from_diagonal(&nalgebra::Vector4::new(1e-9, 1e-9, 1e-9, 1e-3));
    }
    let floor = 1e-9 * j.trace().abs().max(1e-12);
    let lmin = j.symmetric_eigenvalues().min();
    if lmin < floor {
        j += Matrix4::identity() * (floor - lmin);
    }
    // J = U Uᵀ with U upper triangular: Cholesky of the index-reversed matrix
    let rev = |m: &Matrix4<f64>| Matrix4::from_fn(|r, c| m[(3 - r, 3 - c)]);
    let l = rev(&j)
        .cholesky()
        .map(|c| c.l())
        .unwrap_or_else(Matrix4::identity);
    let u = rev(&l);
    let mut xi = [0.0; PARAMS_PER_BODY];
    for i in 0..4 {
        xi[i] = u[(i, i)].max(1e-300).ln();
    }
    for (k, &(r, c)) in OFF_DIAG.iter().enumerate() {
        xi[4 + k] = u[(r, c)];
    }
    xi
}

/// How one group of scaled parameters z is reached from the free variables x.
#[derive(Clone, Debug)]
enum Block {
    /// A body's 10 inertial parameters (indices into z, in 10-vector order), from 10 ξ.
    Body([usize; PARAMS_PER_BODY]),
    /// A mass `θ = exp(s)`.
    Mass(usize),
    /// A parameter taken as it is, with an optional lower bound (scaled).
    Plain(usize, Option<f64>),
}

/// How the physical fit reached its result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The unconstrained least squares was strictly feasible: it is the optimum.
    Unconstrained,
    /// The log-det barrier interior-point method (`src/observer/identify/interior.rs`).
    InteriorPoint,
    /// Log-Cholesky + Levenberg–Marquardt with continuation (the fallback when the
    /// interior-point method fails numerically).
    LevenbergMarquardt,
}

/// How the physical fit was solved (what `identify` prints).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhysicalSolve {
    /// The method that gave the result.
    pub method: Method,
    /// Its iterations: Newton steps of the interior-point method, Levenberg–Marquardt
    /// iterations, 0 for the unconstrained optimum.
    pub iterations: usize,
    /// The interior-point method's centerings (values of its barrier parameter t).
    pub centerings: usize,
    /// The interior-point method's final duality gap relative to the start's excess cost over
    /// the unconstrained minimum: a bound on how far the cost is from the optimum.
    pub relative_gap: Option<f64>,
}

impl std::fmt::Display for PhysicalSolve {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.method {
            Method::Unconstrained => write!(f, "the unconstrained optimum is physical"),
            Method::InteriorPoint => write!(
                f,
                "log-det barrier interior point, {} Newton steps over {} centerings, duality gap {:.1e} of the start's excess cost",
                self.iterations,
                self.centerings,
                self.relative_gap.unwrap_or(f64::NAN)
            ),
            Method::LevenbergMarquardt => write!(
                f,
                "log-Cholesky, {} Levenberg-Marquardt iterations",
                self.iterations
            ),
        }
    }
}

/// The outcome of [`solve`].
#[derive(Clone, Debug)]
pub(super) struct Solution {
    /// Scaled parameters at the optimum.
    pub z: DVector<f64>,
    /// Indices held on their lower bound.
    pub bound: Vec<usize>,
    /// How it was reached (method, iterations, gap).
    pub solve: PhysicalSolve,
}

/// Groups the parameters: full bodies (all 10 inertial entries fitted), masses, the rest.
fn blocks_of(kinds: &[ThetaKind], lower: &[Option<f64>]) -> Vec<Block> {
    let np = kinds.len();
    let mut blocks = Vec::new();
    let mut body_cols: std::collections::BTreeMap<usize, [Option<usize>; PARAMS_PER_BODY]> =
        Default::default();
    for (c, k) in kinds.iter().enumerate() {
        if let ThetaKind::Inertial(b, i) = *k {
            body_cols.entry(b).or_insert([None; PARAMS_PER_BODY])[i] = Some(c);
        }
    }
    let mut in_body = vec![false; np];
    for cols in body_cols.values() {
        if cols.iter().all(|c| c.is_some()) {
            let idx = cols.map(|c| c.expect("checked"));
            idx.iter().for_each(|&c| in_body[c] = true);
            blocks.push(Block::Body(idx));
        }
    }
    for c in 0..np {
        if in_body[c] {
            continue;
        }
        blocks.push(match kinds[c] {
            ThetaKind::Mass(_) => Block::Mass(c),
            _ => Block::Plain(c, lower[c]),
        });
    }
    blocks
}

/// Minimises `½ zᵀHz − gᵀz` over the physical set: every full body's pseudo-inertia positive
/// semi-definite, masses positive, the lower bounds of plain parameters. `kinds` and `scale`
/// describe z; `z0` is the starting point (the URDF's values); `lower` the scaled lower bounds
/// of plain parameters.
///
/// The unconstrained optimum when it is strictly feasible (then it is the optimum), else the
/// interior-point method of [`super::interior`] from z0 made strictly feasible; bounds whose
/// slack ends below [`BOUND_SNAP`] are then set onto their bound (the cost changes by about the
/// final duality gap) and reported. Log-Cholesky + Levenberg–Marquardt ([`solve_lm`]) only if
/// the interior-point method fails numerically.
pub(super) fn solve(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinds: &[ThetaKind],
    scale: &[f64],
    z0: &DVector<f64>,
    lower: &[Option<f64>],
) -> Solution {
    let blocks = blocks_of(kinds, lower);
    let constraints: Vec<Constraint> = blocks
        .iter()
        .filter_map(|b| match b {
            Block::Body(idx) => Some(Constraint::Body {
                cols: *idx,
                scale: idx.map(|c| scale[c]),
            }),
            Block::Mass(c) => Some(Constraint::Lower {
                col: *c,
                lower: 0.0,
            }),
            Block::Plain(c, lb) => lb.map(|l| Constraint::Lower { col: *c, lower: l }),
        })
        .collect();
    let (f_unc, z_unc) = interior::unconstrained(h, g);
    if let Some(z) = z_unc.filter(|z| interior::strictly_feasible(z, &constraints)) {
        return Solution {
            z,
            bound: Vec::new(),
            solve: PhysicalSolve {
                method: Method::Unconstrained,
                iterations: 0,
                centerings: 0,
                relative_gap: None,
            },
        };
    }
    let start = strictly_feasible_start(z0, &constraints);
    match interior::minimise(h, g, &constraints, &start, f_unc) {
        Ok(out) => {
            let mut z = out.z;
            let mut bound = Vec::new();
            for c in &constraints {
                match c {
                    Constraint::Lower { col, lower } => {
                        let is_mass = matches!(kinds[*col], ThetaKind::Mass(_));
                        if !is_mass && z[*col] - lower <= BOUND_SNAP * lower.abs().max(1.0) {
                            z[*col] = *lower;
                            bound.push(*col);
                        }
                    }
                    Constraint::Body { cols, scale } => {
                        // inside the cone by the line search; the last guard against rounding
                        let j = interior::body_matrix(&z, cols, scale);
                        if j.symmetric_eigenvalues().min() < 0.0 {
                            let p = params_of(&clamp_psd(&j));
                            for (k, &c) in cols.iter().enumerate() {
                                z[c] = p[k] / scale[k];
                            }
                        }
                    }
                }
            }
            bound.sort_unstable();
            Solution {
                z,
                bound,
                solve: PhysicalSolve {
                    method: Method::InteriorPoint,
                    iterations: out.newton_steps,
                    centerings: out.centerings,
                    relative_gap: Some(out.relative_gap),
                },
            }
        }
        Err(_) => solve_lm(h, g, kinds, scale, z0, lower),
    }
}

/// Slack (scaled, relative to max(1, |bound|)) below which an interior-point result is set onto
/// its lower bound.
const BOUND_SNAP: f64 = 1e-8;

/// A symmetric matrix with its negative eigenvalues set to zero: the nearest PSD matrix in the
/// Frobenius norm (Higham 1988).
fn clamp_psd(j: &Matrix4<f64>) -> Matrix4<f64> {
    let e = j.symmetric_eigen();
    e.eigenvectors
        * Matrix4::from_diagonal(&e.eigenvalues.map(|x| x.max(0.0)))
        * e.eigenvectors.transpose()
}

/// z0 moved strictly inside every constraint: each body's pseudo-inertia lifted to a smallest
/// eigenvalue of 1e-3 of its trace (a body without mass and trace given 1 kg's worth of the
/// default below), each bound's slack to at least 1e-2 (scaled units).
fn strictly_feasible_start(z0: &DVector<f64>, constraints: &[Constraint]) -> DVector<f64> {
    let mut z = z0.clone();
    for c in constraints {
        match c {
            Constraint::Body { cols, scale } => {
                let mut j = interior::body_matrix(&z, cols, scale);
                if j.trace() <= 0.0 || !j.trace().is_finite() {
                    // a unit mass at the origin with a small inertia
                    j = Matrix4::from_diagonal(&nalgebra::Vector4::new(1e-3, 1e-3, 1e-3, 1.0));
                }
                let floor = 1e-3 * j.trace();
                let lmin = j.symmetric_eigenvalues().min();
                if lmin < floor {
                    j += Matrix4::identity() * (floor - lmin);
                }
                let p = params_of(&j);
                for (k, &col) in cols.iter().enumerate() {
                    z[col] = p[k] / scale[k];
                }
            }
            Constraint::Lower { col, lower } => {
                let min = lower + 1e-2 * lower.abs().max(1.0);
                if z[*col] < min || z[*col].is_nan() {
                    z[*col] = min;
                }
            }
        }
    }
    z
}

/// Log-Cholesky + Levenberg–Marquardt with continuation (module docs, "Convergence"): what
/// `--physical` ran before the interior-point method, kept as its fallback.
fn solve_lm(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinds: &[ThetaKind],
    scale: &[f64],
    z0: &DVector<f64>,
    lower: &[Option<f64>],
) -> Solution {
    let np = z0.len();
    let blocks = blocks_of(kinds, lower);
    // the variables x and their starting values
    let mut x = Vec::new();
    for b in &blocks {
        match b {
            Block::Body(idx) => {
                let p: Vec<f64> = idx.iter().map(|&c| z0[c] * scale[c]).collect();
                x.extend_from_slice(&log_cholesky_of(&p));
            }
            Block::Mass(c) => x.push((z0[*c] * scale[*c]).max(1e-9).ln()),
            Block::Plain(c, lb) => x.push(lb.map_or(z0[*c], |l| z0[*c].max(l))),
        }
    }
    let nx = x.len();
    let eval = |x: &[f64], z: &mut DVector<f64>, jac: Option<&mut DMatrix<f64>>| {
        let mut jac = jac;
        if let Some(j) = jac.as_deref_mut() {
            j.fill(0.0);
        }
        let mut o = 0;
        for b in &blocks {
            match b {
                Block::Body(idx) => {
                    let xi = &x[o..o + PARAMS_PER_BODY];
                    let p = params_from_log_cholesky(xi);
                    for (k, &c) in idx.iter().enumerate() {
                        z[c] = p[k] / scale[c];
                    }
                    if let Some(j) = jac.as_deref_mut() {
                        let d = jacobian(xi);
                        for (i, col) in d.iter().enumerate() {
                            for (k, &c) in idx.iter().enumerate() {
                                j[(c, o + i)] = col[k] / scale[c];
                            }
                        }
                    }
                    o += PARAMS_PER_BODY;
                }
                Block::Mass(c) => {
                    let v = x[o].exp();
                    z[*c] = v / scale[*c];
                    if let Some(j) = jac.as_deref_mut() {
                        j[(*c, o)] = v / scale[*c];
                    }
                    o += 1;
                }
                Block::Plain(c, _) => {
                    z[*c] = x[o];
                    if let Some(j) = jac.as_deref_mut() {
                        j[(*c, o)] = 1.0;
                    }
                    o += 1;
                }
            }
        }
    };
    // which x are plain parameters with a bound
    let mut plain_bound = vec![None; nx];
    {
        let mut o = 0;
        for b in &blocks {
            match b {
                Block::Body(_) => o += PARAMS_PER_BODY,
                Block::Mass(_) => o += 1,
                Block::Plain(_, lb) => {
                    plain_bound[o] = *lb;
                    o += 1;
                }
            }
        }
    }
    let mut z = DVector::zeros(np);
    // continuation (module docs, "Convergence"): Levenberg–Marquardt on the cost plus a ridge
    // toward the start, the ridge shrunk stage by stage to none, each stage from the last one's
    // optimum; and, since the ridge holds the start's null directions, which a start far from
    // the data's optimum (a wrong URDF) must leave, also plain LM from the start: the lower
    // cost of the two is kept
    let cost = |x: &[f64], z: &mut DVector<f64>| {
        eval(x, z, None);
        0.5 * z.dot(&(h * &*z)) - g.dot(z)
    };
    let mut direct = x.clone();
    let mut iterations = levenberg_marquardt(&mut direct, h, g, &plain_bound, eval);
    let mean_diag = (0..np).map(|i| h[(i, i)]).sum::<f64>() / np.max(1) as f64;
    for ridge in CONTINUATION_RIDGES.iter().chain(&[0.0]) {
        let lam = ridge * mean_diag;
        let h_stage = h + DMatrix::from_diagonal_element(np, np, lam);
        let g_stage = g + z0 * lam;
        iterations += levenberg_marquardt(&mut x, &h_stage, &g_stage, &plain_bound, eval);
    }
    if cost(&direct, &mut z) < cost(&x, &mut z) {
        x = direct;
    }
    eval(&x, &mut z, None);
    let bound = (0..nx)
        .filter_map(|i| plain_bound[i].filter(|&l| x[i] <= l).map(|_| i))
        .collect::<Vec<_>>();
    // map x indices of bound plain parameters back to z indices
    let mut bound_z = Vec::new();
    let mut o = 0;
    for b in &blocks {
        match b {
            Block::Body(_) => o += PARAMS_PER_BODY,
            Block::Mass(_) => o += 1,
            Block::Plain(c, _) => {
                if bound.contains(&o) {
                    bound_z.push(*c);
                }
                o += 1;
            }
        }
    }
    Solution {
        z,
        bound: bound_z,
        solve: PhysicalSolve {
            method: Method::LevenbergMarquardt,
            iterations,
            centerings: 0,
            relative_gap: None,
        },
    }
}

/// Ridges of the continuation of [`solve`], relative to the mean diagonal of the normal matrix:
/// each stage minimises `½ zᵀ(H + λ·1)z − (g + λ·z₀)ᵀz` from the previous stage's optimum,
/// then the last one the cost itself.
const CONTINUATION_RIDGES: [f64; 6] = [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7];

/// Levenberg–Marquardt on `½ zᵀHz − gᵀz` over the free variables `x` (`eval` maps x to z and,
/// when asked, its Jacobian); plain parameters with a bound are projected onto it and held there
/// while the gradient pushes out. Stops when a step improves the cost by less than 1e-13
/// relatively, when 30 damping increases find no improving step, or after 500 iterations.
/// Returns the iterations made.
fn levenberg_marquardt(
    x: &mut Vec<f64>,
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    plain_bound: &[Option<f64>],
    eval: impl Fn(&[f64], &mut DVector<f64>, Option<&mut DMatrix<f64>>),
) -> usize {
    let (np, nx) = (g.len(), x.len());
    let cost = |z: &DVector<f64>| 0.5 * z.dot(&(h * z)) - g.dot(z);
    let mut z = DVector::zeros(np);
    let mut jac = DMatrix::zeros(np, nx);
    eval(x, &mut z, Some(&mut jac));
    let mut f = cost(&z);
    let mut mu = 1e-3;
    let mut iterations = 0;
    for _ in 0..500 {
        iterations += 1;
        let grad_z = h * &z - g;
        let grad = jac.transpose() * &grad_z;
        let hj = h * &jac;
        let a = jac.transpose() * hj;
        // hold bound parameters whose gradient pushes them further out
        let held: Vec<bool> = (0..nx)
            .map(|i| plain_bound[i].is_some_and(|l| x[i] <= l && grad[i] > 0.0))
            .collect();
        let mut improved = false;
        for _ in 0..30 {
            let mut lhs = a.clone();
            for i in 0..nx {
                lhs[(i, i)] += mu * (a[(i, i)].abs() + 1e-12);
                if held[i] {
                    for k in 0..nx {
                        lhs[(i, k)] = 0.0;
                        lhs[(k, i)] = 0.0;
                    }
                    lhs[(i, i)] = 1.0;
                }
            }
            let rhs = DVector::from_fn(nx, |i, _| if held[i] { 0.0 } else { -grad[i] });
            let Some(step) = lhs.cholesky().map(|c| c.solve(&rhs)) else {
                mu *= 10.0;
                continue;
            };
            let mut xn: Vec<f64> = x.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
            for i in 0..nx {
                if let Some(l) = plain_bound[i] {
                    xn[i] = xn[i].max(l);
                }
            }
            let mut zn = DVector::zeros(np);
            eval(&xn, &mut zn, None);
            let fnew = cost(&zn);
            if fnew.is_finite() && fnew <= f {
                let rel = (f - fnew) / f.abs().max(1e-300);
                *x = xn;
                f = fnew;
                mu = (mu / 3.0).max(1e-12);
                improved = rel > 1e-13;
                break;
            }
            mu *= 4.0;
        }
        if !improved {
            break;
        }
        eval(x, &mut z, Some(&mut jac));
    }
    iterations
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::spatial::SpatialInertia;
    use nalgebra::{Matrix3, Vector3};

    /// A physically consistent body off every principal axis (the tests' reference body; the
    /// interior-point solver's tests use it too).
    pub(in crate::observer::identify) fn body() -> [f64; PARAMS_PER_BODY] {
        let i = Matrix3::new(
            0.03, 0.002, -0.001, 0.002, 0.02, 0.0015, -0.001, 0.0015, 0.025,
        );
        SpatialInertia::from_com(1.7, &Vector3::new(0.05, -0.02, 0.11), &i).to_params()
    }

    #[test]
    fn log_cholesky_round_trip() {
        let p = body();
        let back = params_from_log_cholesky(&log_cholesky_of(&p));
        for k in 0..PARAMS_PER_BODY {
            assert!((back[k] - p[k]).abs() < 1e-9 * p[k].abs().max(1.0), "{k}");
        }
    }

    #[test]
    fn every_log_cholesky_point_is_physical() {
        let mut rng = crate::dynamics::params::SplitMix(7);
        for _ in 0..200 {
            let xi: Vec<f64> = (0..10).map(|_| rng.uniform(-3.0, 3.0)).collect();
            let b = SpatialInertia::from_params(&params_from_log_cholesky(&xi));
            assert!(b.is_physical(1e-9), "{xi:?}");
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let xi = log_cholesky_of(&body());
        let d = jacobian(&xi);
        for i in 0..PARAMS_PER_BODY {
            let eps = 1e-6;
            let (mut a, mut b) = (xi, xi);
            a[i] += eps;
            b[i] -= eps;
            let (pa, pb) = (params_from_log_cholesky(&a), params_from_log_cholesky(&b));
            for k in 0..PARAMS_PER_BODY {
                let fd = (pa[k] - pb[k]) / (2.0 * eps);
                assert!(
                    (fd - d[i][k]).abs() < 1e-7,
                    "ξ{i} π{k}: {fd} vs {}",
                    d[i][k]
                );
            }
        }
    }

    #[test]
    fn a_non_physical_optimum_is_replaced_by_a_physical_one_no_worse_than_the_start() {
        // least squares pulling a body toward a non-physical 10-vector (negative Izz about the COM)
        let target = {
            let mut p = body();
            p[9] = -0.05;
            p
        };
        let np = PARAMS_PER_BODY;
        let h = DMatrix::<f64>::identity(np, np);
        let g = DVector::from_row_slice(&target);
        let kinds: Vec<ThetaKind> = (0..np).map(|k| ThetaKind::Inertial(0, k)).collect();
        let z0 = DVector::from_row_slice(&body());
        let sol = solve(&h, &g, &kinds, &[1.0; 10], &z0, &[None; 10]);
        let b = SpatialInertia::from_params(sol.z.as_slice());
        assert!(
            b.is_physical(1e-9),
            "{:?}: J's eigenvalues {}, {:?}",
            b.physical_check(1e-9),
            pseudo_inertia(sol.z.as_slice()).symmetric_eigenvalues(),
            sol.solve
        );
        let cost = |z: &DVector<f64>| 0.5 * z.dot(z) - g.dot(z);
        assert!(cost(&sol.z) < cost(&z0));
        // a physical target is reached exactly
        let g2 = DVector::from_row_slice(&body()) * 1.1;
        let sol2 = solve(&h, &g2, &kinds, &[1.0; 10], &z0, &[None; 10]);
        assert!(
            (&sol2.z - &g2).norm() < 1e-6 * g2.norm(),
            "{}",
            sol2.solve.iterations
        );
    }

    /// Two bodies and three friction-like parameters ≥ 0 seen through a random full-rank
    /// regressor, the data from `p` (bodies) and `f` (friction).
    fn two_bodies_and_friction(
        p: [[f64; PARAMS_PER_BODY]; 2],
        f: [f64; 3],
    ) -> (DMatrix<f64>, DVector<f64>, Vec<ThetaKind>, Vec<Option<f64>>) {
        let np = 2 * PARAMS_PER_BODY + 3;
        let mut rng = crate::dynamics::params::SplitMix(17);
        let w = DMatrix::from_fn(4 * np, np, |_, _| rng.uniform(-1.0, 1.0));
        let mut truth: Vec<f64> = p.iter().flatten().copied().collect();
        truth.extend_from_slice(&f);
        let y = &w * DVector::from_vec(truth);
        let kinds: Vec<ThetaKind> = (0..np)
            .map(|c| {
                if c < 2 * PARAMS_PER_BODY {
                    ThetaKind::Inertial(c / PARAMS_PER_BODY, c % PARAMS_PER_BODY)
                } else {
                    ThetaKind::Viscous
                }
            })
            .collect();
        let lower = (0..np)
            .map(|c| (c >= 2 * PARAMS_PER_BODY).then_some(0.0))
            .collect();
        (w.transpose() * &w, w.transpose() * y, kinds, lower)
    }

    #[test]
    fn a_strictly_physical_optimum_is_the_unconstrained_least_squares_exactly() {
        let (h, g, kinds, lower) = two_bodies_and_friction([body(), body()], [0.3, 0.1, 0.2]);
        let np = g.len();
        let z0 = DVector::from_element(np, 0.5);
        let sol = solve(&h, &g, &kinds, &[1.0; 23], &z0, &lower);
        assert_eq!(sol.solve.method, Method::Unconstrained);
        // the non-physical fit's own solver (active set, nothing active) gives the same bits
        let lsq = super::super::solve::LeastSquares {
            z_nom: &z0,
            lower: &lower,
            regularization: 0.0,
        };
        let (z_ls, bound) = lsq.active_set(&h, &g);
        assert!(bound.is_empty());
        assert_eq!(sol.z, z_ls);
    }

    #[test]
    fn bodies_and_bounds_end_on_the_boundary_at_a_lower_cost_than_log_cholesky() {
        // one body pulled to a non-physical 10-vector, one physical, a friction term pulled
        // negative: the body ends with a singular pseudo-inertia, the friction on its bound
        let mut bad = body();
        bad[9] = -0.05;
        let (h, g, kinds, lower) = two_bodies_and_friction([bad, body()], [0.3, -0.4, 0.2]);
        let scale = [1.0; 23];
        let mut z0: Vec<f64> = [body(), body()].iter().flatten().copied().collect();
        z0.extend_from_slice(&[0.1, 0.1, 0.1]);
        let z0 = DVector::from_vec(z0);
        let sol = solve(&h, &g, &kinds, &scale, &z0, &lower);
        assert_eq!(sol.solve.method, Method::InteriorPoint);
        let bodies: Vec<Matrix4<f64>> = (0..2)
            .map(|b| pseudo_inertia(&sol.z.as_slice()[10 * b..10 * b + 10]))
            .collect();
        let lmin = |j: &Matrix4<f64>| j.symmetric_eigenvalues().min();
        assert!(lmin(&bodies[0]) >= 0.0 && lmin(&bodies[0]) <= 1e-8 * bodies[0].trace());
        assert!(SpatialInertia::from_params(&sol.z.as_slice()[..10]).is_physical(1e-9));
        assert!(lmin(&bodies[1]) >= 0.0);
        assert_eq!(sol.bound, vec![21]);
        assert_eq!(sol.z[21], 0.0);
        assert!(sol.z[20] > 0.0 && sol.z[22] > 0.0);
        // the fallback, log-Cholesky + LM, ends no lower
        let cost = |z: &DVector<f64>| 0.5 * z.dot(&(&h * z)) - g.dot(z);
        let lm = solve_lm(&h, &g, &kinds, &scale, &z0, &lower);
        let f_unc = super::interior::unconstrained(&h, &g).0;
        eprintln!(
            "excess over the unconstrained minimum: interior point {:.6e} ({} Newton steps), LM {:.6e} ({} iterations)",
            cost(&sol.z) - f_unc,
            sol.solve.iterations,
            cost(&lm.z) - f_unc,
            lm.solve.iterations
        );
        assert!(cost(&sol.z) <= cost(&lm.z) + 1e-12 * cost(&z0).abs());
    }
}
