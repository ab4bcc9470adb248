//! Base parameters: the identifiable combinations of the inertial parameters, and how many there
//! are, from the torque regressor stacked over random states `W` (Gautier's numerical method).
//!
//! `W` is never formed. Its rows arrive one state (`n × p` block) at a time and are folded into
//! the upper-triangular factor `R` of `W = Q·R` by Householder reflections (a streaming QR,
//! Golub & Van Loan §5.2 applied to `[R; Y]`): memory `O(n·p + p²)` instead of
//! `O(states·n·p)`, time `O(states·n·p²)`. Everything downstream reads `R` alone: `W` and `R`
//! share their column norms and their column-pivoted QR (`W·P = Q·Q'·R'` for `R·P = Q'·R'`), so
//! the pivoted QR of `R` picks the same independent columns, rank and combinations as that of
//! `W` would.
//!
//! A block's row `j` (joint `j`) is zero on the columns of the bodies joint `j` does not support,
//! so each reflection only touches the rows that are nonzero in its column.

use super::{random_state, ParamMap, SplitMix, ThetaKind};
use crate::dynamics::{torque_regressor, Workspace};
use crate::model::Model;
use crate::spatial::PARAMS_PER_BODY;
use nalgebra::DMatrix;

/// The largest number of regressor columns (inertial + friction + armature) whose base
/// parameters are computed: `R` then takes at most 18 MB and the factorisation a few seconds.
/// TIAGo-dual (101 joints) has 1 212.
pub const MAX_BASE_COLUMNS: usize = 1500;

/// A model too large for the base-parameter analysis (see [`MAX_BASE_COLUMNS`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "base parameters not computed: the regressor has {columns} columns (10 per moving body plus \
     friction and armature), over the limit of {limit}; the {columns}×{columns} factor alone \
     would take {megabytes} MB"
)]
pub struct BaseTooLarge {
    /// Columns of the regressor with friction on.
    pub columns: usize,
    /// [`MAX_BASE_COLUMNS`].
    pub limit: usize,
    /// Size of the `R` factor it would need.
    pub megabytes: usize,
}

/// The base-parameter analysis of a model: the counts and the map onto the combinations.
#[derive(Debug, Clone)]
pub struct BaseParameters {
    /// Identifiable combinations of the inertial parameters.
    pub inertial: usize,
    /// The same with friction (and armature) columns, friction on.
    pub with_friction: usize,
    /// θ = the inertial base parameters ([`ParamMap::base`]).
    pub map: ParamMap,
}

impl BaseParameters {
    /// Counts and map from one factorisation (what `inspect` prints). The random states are
    /// drawn from `seed`: the result is reproducible.
    ///
    /// # Errors
    /// [`BaseTooLarge`] above [`MAX_BASE_COLUMNS`] columns, before anything large is allocated.
    pub fn compute(model: &Model, seed: u64) -> Result<Self, BaseTooLarge> {
        let f = Factor::new(model, seed)?;
        let map = f.base_map(model);
        Ok(Self {
            inertial: map.len(),
            with_friction: f.rank(f.r.ncols()),
            map,
        })
    }
}

/// The number of identifiable parameter combinations: `(inertial only, with friction)`.
///
/// # Panics
/// Above [`MAX_BASE_COLUMNS`] columns (use [`BaseParameters::compute`] on user models).
pub fn base_parameter_counts(model: &Model, seed: u64) -> (usize, usize) {
    let f = Factor::new(model, seed).unwrap_or_else(|e| panic!("{e}"));
    let nin = PARAMS_PER_BODY * model.nbodies();
    (f.rank(nin), f.rank(f.r.ncols()))
}

impl ParamMap {
    /// The base parameters: the identifiable combinations of the inertial parameters (gravity
    /// in force), from a QR decomposition with column pivoting of the regressor stacked over
    /// random states. θ_B = π₁ + K·π₂ (π₁ the independent columns, K = R₁₁⁻¹R₁₂); the map puts θ_B on
    /// the independent entries and zero on the dependent ones, which gives the same torques.
    /// Friction and armature stay fixed at the model's values.
    ///
    /// # Panics
    /// Above [`MAX_BASE_COLUMNS`] columns (use [`BaseParameters::compute`] on user models).
    pub fn base(model: &Model, seed: u64) -> ParamMap {
        Factor::new(model, seed)
            .unwrap_or_else(|e| panic!("{e}"))
            .base_map(model)
    }
}

/// `R` of the stacked regressor of the model with friction on (inertial columns first), and the
/// number of rows it stands for.
struct Factor {
    r: DMatrix<f64>,
    rows: usize,
}

impl Factor {
    fn new(model: &Model, seed: u64) -> Result<Self, BaseTooLarge> {
        let model = model.with_friction(true);
        let (n, p) = (model.dof(), model.nparams());
        if p > MAX_BASE_COLUMNS {
            return Err(BaseTooLarge {
                columns: p,
                limit: MAX_BASE_COLUMNS,
                megabytes: (p * p * 8).div_ceil(1 << 20),
            });
        }
        let states = states(n, p);
        let mut ws = Workspace::new(&model);
        let mut rng = SplitMix(seed);
        let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut y = DMatrix::zeros(n, p);
        let mut r = DMatrix::zeros(p, p);
        let mut rows_nz = Vec::with_capacity(n);
        for _ in 0..states {
            random_state(&model, &mut rng, &mut q, &mut qd, &mut qdd);
            torque_regressor(&model, &mut ws, &q, &qd, &qdd, &mut y);
            fold_rows(&mut r, &mut y, &mut rows_nz);
        }
        Ok(Self {
            r,
            rows: states * n,
        })
    }

    /// QR with column pivoting of the first `cols` columns of `W` (they are
    /// `Q·R[..cols, ..cols]`): its numerical rank, the column order, and the factor. The rank
    /// counts the pivots `|r_kk| > |r_00| · max(rows, cols) · ε`, numpy's tolerance for singular
    /// values with the first pivot (the largest column norm) in place of `σ_max`: on the
    /// regressors of the robots tested the dependent pivots sit at 1e-15 of the first and the
    /// independent ones far above, so the counts match Pinocchio's. (nalgebra's SVD of the square
    /// `R` does not converge in minutes on TIAGo, and its `col_piv_qr` pivots on the largest
    /// entry rather than the largest column norm, which does not reveal the rank.)
    fn pivoted(&self, cols: usize) -> (usize, Vec<usize>, DMatrix<f64>) {
        if cols == 0 {
            return (0, Vec::new(), DMatrix::zeros(0, 0));
        }
        let (r, perm) = pivoted_qr(self.r.view((0, 0), (cols, cols)).into_owned());
        let tol = r[(0, 0)].abs() * (self.rows.max(cols) as f64) * f64::EPSILON;
        let rank = (0..cols).take_while(|&k| r[(k, k)].abs() > tol).count();
        (rank, perm, r)
    }

    fn rank(&self, cols: usize) -> usize {
        self.pivoted(cols).0
    }

    fn base_map(&self, model: &Model) -> ParamMap {
        let nin = PARAMS_PER_BODY * model.nbodies();
        let (rank, perm, r) = self.pivoted(nin);
        let r11 = r.view((0, 0), (rank, rank)).into_owned();
        let r12 = r.view((0, rank), (rank, nin - rank)).into_owned();
        let k = r11
            .solve_upper_triangular(&r12)
            .unwrap_or_else(|| DMatrix::zeros(rank, nin - rank));
        let names = model.param_names();
        let pi = model.params();
        let mut entries = Vec::new();
        let mut descriptions = Vec::new();
        for b in 0..rank {
            let i = perm[b];
            let mut text = format!("base.{b} = {}", names[i]);
            let mut nominal = pi[i];
            for d in 0..(nin - rank) {
                let c = k[(b, d)];
                let j = perm[rank + d];
                nominal += c * pi[j];
                // The text shows 6 decimals (m, m²): a coefficient that would print as 0.000000
                // is the round-off of placements written with few digits (rpy 1.5708 for π/2),
                // left out of the text but kept in the nominal value.
                if c.abs() >= 5e-7 {
                    text.push_str(&format!(
                        " {} {:.6}·{}",
                        if c < 0.0 { "-" } else { "+" },
                        c.abs(),
                        names[j]
                    ));
                }
            }
            descriptions.push(text);
            entries.push((
                format!("base.{b}"),
                vec![(i, 1.0)],
                ThetaKind::Base,
                nominal,
            ));
        }
        let mut map = ParamMap::from_selection(
            model,
            entries
                .iter()
                .map(|(n, c, k, _)| (n.clone(), c.clone(), *k))
                .collect(),
        );
        // dependent inertial parameters are folded into the base ones: zero them in b
        for d in rank..nin {
            map.offset[perm[d]] = 0.0;
        }
        for (j, e) in entries.iter().enumerate() {
            map.nominal[j] = e.3;
        }
        map.descriptions = descriptions;
        map
    }
}

/// QR with column pivoting on the largest remaining column norm (Businger & Golub 1965; Golub &
/// Van Loan §5.4.2), by Householder reflections: `a·P = Q·R`. Returns `R` (upper triangular,
/// non-increasing `|r_kk|`) and the column order (`perm[k]` = the column of `a` in place `k`).
fn pivoted_qr(mut a: DMatrix<f64>) -> (DMatrix<f64>, Vec<usize>) {
    let (m, n) = a.shape();
    let mut perm: Vec<usize> = (0..n).collect();
    let col_norm2 = |a: &[f64], j: usize, k: usize| -> f64 {
        a[j * m + k..(j + 1) * m].iter().map(|x| x * x).sum()
    };
    let mut norm2: Vec<f64> = (0..n).map(|j| col_norm2(a.as_slice(), j, 0)).collect();
    // the norm each was last recomputed at: downdated norms are recomputed once they have lost
    // most of it (LAPACK's xGEQP3 guard against cancellation)
    let mut fresh = norm2.clone();
    for k in 0..m.min(n) {
        let (best, best_norm2) =
            (k..n).fold(
                (k, -1.0),
                |b, j| if norm2[j] > b.1 { (j, norm2[j]) } else { b },
            );
        if best_norm2 <= 0.0 {
            break; // the rest is exactly zero
        }
        a.swap_columns(k, best);
        perm.swap(k, best);
        norm2.swap(k, best);
        fresh.swap(k, best);
        let s = a.as_mut_slice();
        let x2 = col_norm2(s, k, k);
        let x0 = s[k * m + k];
        let alpha = -x0.signum() * x2.sqrt();
        let half_uu = alpha * (alpha - x0);
        if !half_uu.is_normal() {
            break;
        }
        let beta = 1.0 / half_uu;
        s[k * m + k] = x0 - alpha; // u = (x0 − α, a[k+1.., k])
        let (head, tail) = s.split_at_mut((k + 1) * m);
        let u = &head[k * m + k..];
        for (jj, col) in tail.chunks_exact_mut(m).enumerate() {
            let j = k + 1 + jj;
            let col = &mut col[k..];
            let dot: f64 = u.iter().zip(col.iter()).map(|(a, b)| a * b).sum();
            let f = beta * dot;
            for (c, ui) in col.iter_mut().zip(u) {
                *c -= f * ui;
            }
            norm2[j] -= col[0] * col[0];
            if norm2[j] <= 1e-3 * fresh[j] {
                norm2[j] = col[1..].iter().map(|x| x * x).sum();
                fresh[j] = norm2[j];
            }
        }
        s[k * m + k] = alpha;
        for x in &mut s[k * m + k + 1..(k + 1) * m] {
            *x = 0.0;
        }
    }
    (a, perm)
}

/// Random states stacked: 200 (as many rows as the rank needs many times over on an arm), fewer
/// on a large tree where 200·n rows would cost `O(200·n·p²)` for no better rank, but always at
/// least `4·p` rows (and 2 000).
fn states(n: usize, p: usize) -> usize {
    let n = n.max(1);
    let wanted = (4 * p).max(2000).div_ceil(n);
    wanted.min(200).max((4 * p).div_ceil(n))
}

/// Folds the rows of `y` (`m × p`, destroyed) into the upper-triangular `r` (`p × p`): on
/// return `rᵀr` has grown by `yᵀy`, i.e. `r` is the R factor of `[W; y]` if it was that of `W`.
/// Column `c` is zeroed in `y` by one Householder reflection of `(r[c, c], y[.., c])`, applied
/// only to the rows of `y` that are nonzero in that column (`rows_nz`, scratch).
fn fold_rows(r: &mut DMatrix<f64>, y: &mut DMatrix<f64>, rows_nz: &mut Vec<usize>) {
    let (m, p) = y.shape();
    let ys = y.as_mut_slice();
    for c in 0..p {
        rows_nz.clear();
        let mut norm2 = 0.0;
        for (i, &x) in ys[c * m..(c + 1) * m].iter().enumerate() {
            if x != 0.0 {
                rows_nz.push(i);
                norm2 += x * x;
            }
        }
        if rows_nz.is_empty() {
            continue;
        }
        // reflector H = 1 − β·u·uᵀ with u = (x0 − α, y[.., c]), α = −sign(x0)·‖(x0, y)‖
        let x0 = r[(c, c)];
        let alpha = -x0.signum() * (x0 * x0 + norm2).sqrt();
        let u0 = x0 - alpha;
        let half_uu = alpha * (alpha - x0); // uᵀu = 2α(α − x0)
        if !half_uu.is_normal() {
            // what is left of a dependent column shrinks by ~ε at every block and underflows:
            // it is zero to working precision
            for &i in rows_nz.iter() {
                ys[c * m + i] = 0.0;
            }
            continue;
        }
        let beta = 1.0 / half_uu;
        r[(c, c)] = alpha;
        let (head, tail) = ys.split_at_mut((c + 1) * m);
        let col_c = &mut head[c * m..];
        for (k, col_k) in tail.chunks_exact_mut(m).enumerate() {
            let k = c + 1 + k;
            let mut s = u0 * r[(c, k)];
            for &i in rows_nz.iter() {
                s += col_c[i] * col_k[i];
            }
            if s == 0.0 {
                continue;
            }
            let f = beta * s;
            r[(c, k)] -= f * u0;
            for &i in rows_nz.iter() {
                col_k[i] -= f * col_c[i];
            }
        }
        for &i in rows_nz.iter() {
            col_c[i] = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rᵀr = wᵀw` after folding the blocks of `w` one by one, for blocks with zero rows and
    /// columns (the structure of a regressor) and a nonzero starting `r`.
    #[test]
    fn folding_rows_keeps_the_gram_matrix() {
        let mut rng = SplitMix(3);
        let (m, p) = (5, 9);
        let blocks: Vec<DMatrix<f64>> = (0..4)
            .map(|b| {
                DMatrix::from_fn(m, p, |i, j| {
                    if (i + j + b) % 3 == 0 || j == 4 {
                        0.0
                    } else {
                        rng.uniform(-1.0, 1.0)
                    }
                })
            })
            .collect();
        let mut r = DMatrix::zeros(p, p);
        let mut nz = Vec::new();
        let mut gram = DMatrix::<f64>::zeros(p, p);
        for b in &blocks {
            gram += b.transpose() * b;
            let mut y = b.clone();
            fold_rows(&mut r, &mut y, &mut nz);
            assert!(y.iter().all(|&x| x == 0.0), "block not absorbed");
            let err = (r.transpose() * &r - &gram).abs().max();
            assert!(err < 1e-12, "RᵀR differs from WᵀW by {err:e}");
        }
        for i in 0..p {
            for j in 0..i {
                assert_eq!(r[(i, j)], 0.0, "R not upper triangular at ({i}, {j})");
            }
        }
    }

    /// The streamed factor gives the ranks of the SVD of the stacked regressor itself, on arms
    /// with mimic fingers, prismatic joints and tiny finger masses.
    #[test]
    fn streamed_ranks_equal_the_svd_ranks_of_the_stacked_regressor() {
        let root = env!("CARGO_MANIFEST_DIR");
        for file in [
            "robots/ur5.urdf",
            "robots/scara_rrpr.urdf",
            "tests/fixtures/reference/urdf/panda.urdf",
        ] {
            let model =
                Model::from_urdf_file(&format!("{root}/{file}"), &Default::default()).unwrap();
            let mf = model.with_friction(true);
            let nin = PARAMS_PER_BODY * model.nbodies();
            let w = super::super::stacked_regressor(&mf, 0x5eed, states(mf.dof(), mf.nparams()));
            let f = Factor::new(&model, 0x5eed).unwrap();
            let (rank, _, r) = f.pivoted(nin);
            let diag: Vec<f64> = (0..nin).map(|k| r[(k, k)].abs()).collect();
            assert_eq!(
                (rank, f.rank(mf.nparams())),
                (
                    super::super::numerical_rank(&w.columns(0, nin).into_owned()),
                    super::super::numerical_rank(&w)
                ),
                "{file}: pivots {diag:?}"
            );
        }
    }
}
