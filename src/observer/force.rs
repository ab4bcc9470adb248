//! The force estimator (eq. 21): the external torque mapped to a force (or wrench) at a frame by
//! least squares through `Jᵀ`, damped near singularities.

use crate::dynamics::{frame_jacobian, Workspace};
use crate::model::Model;
use crate::spatial::symmetric_eigenvalues_3;
use nalgebra::{DMatrix, Matrix3, Vector3};

/// Point force or full wrench.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForceKind {
    /// The 3-D force at the frame origin (world axes): `τ = J_vᵀ·f`.
    Point,
    /// The 6-D wrench `[f; m]` at the frame origin (world axes): `τ = Jᵀ·w`.
    Wrench,
}

/// `f̂ = argmin ‖Jᵀf − τ̂_ext‖² + λ²‖f‖²` at a frame. Allocates in `new` only.
#[derive(Debug, Clone)]
pub struct ForceEstimator {
    frame: usize,
    kind: ForceKind,
    /// Below this smallest singular value of `J` (m for the point force), damping sets in.
    pub sigma_damping: f64,
    jac: DMatrix<f64>,
    out: [f64; 6],
    sigma_min: f64,
}

impl ForceEstimator {
    /// An estimator at frame `frame` (index from [`Model::frame_id`]).
    pub fn new(model: &Model, frame: usize, kind: ForceKind) -> Self {
        Self {
            frame,
            kind,
            sigma_damping: 0.02,
            jac: DMatrix::zeros(6, model.dof()),
            out: [0.0; 6],
            sigma_min: 0.0,
        }
    }

    /// The frame index.
    pub fn frame(&self) -> usize {
        self.frame
    }

    /// Point force or wrench.
    pub fn kind(&self) -> ForceKind {
        self.kind
    }

    /// Estimates the force from the external torque `tau_ext` at configuration `q`.
    /// Returns `[fx, fy, fz, mx, my, mz]` (moments zero for a point force).
    pub fn estimate(
        &mut self,
        model: &Model,
        ws: &mut Workspace,
        q: &[f64],
        tau_ext: &[f64],
    ) -> &[f64; 6] {
        frame_jacobian(model, ws, q, self.frame, &mut self.jac);
        self.solve(model.dof(), tau_ext)
    }

    /// [`Self::estimate`] with the Jacobian of `other`, an estimator of the same model and
    /// frame that has just estimated at this configuration: the same result bit for bit,
    /// without the kinematics (estimators stepped together on one sample,
    /// [`super::Estimator::step_bank`]). Allocates nothing.
    pub fn estimate_with_jacobian_of(
        &mut self,
        other: &ForceEstimator,
        tau_ext: &[f64],
    ) -> &[f64; 6] {
        debug_assert_eq!(self.frame, other.frame, "estimate_with_jacobian_of: frames");
        self.jac.copy_from(&other.jac);
        self.solve(self.jac.ncols(), tau_ext)
    }

    /// The force (or wrench) from the Jacobian in `jac` (`n` joints) and `tau_ext`.
    fn solve(&mut self, n: usize, tau_ext: &[f64]) -> &[f64; 6] {
        self.out = [0.0; 6];
        match self.kind {
            ForceKind::Point => {
                let (a, b) = gram::<3>(&self.jac, tau_ext);
                let (f, smin) = point_force(&a, &b, n, self.sigma_damping);
                self.sigma_min = smin;
                self.out[..3].copy_from_slice(f.as_slice());
            }
            ForceKind::Wrench => {
                let (a, b) = gram::<6>(&self.jac, tau_ext);
                let eig = a.symmetric_eigen();
                let (w, smin) = damped_solve(
                    eig.eigenvalues.as_slice(),
                    |i| eig.eigenvectors.column(i).into_owned(),
                    &b,
                    n,
                    self.sigma_damping,
                );
                self.sigma_min = smin;
                self.out.copy_from_slice(w.as_slice());
            }
        }
        &self.out
    }

    /// Smallest singular value of the Jacobian used (translational rows for a point force) at
    /// the last estimate: the conditioning of the force estimate.
    pub fn sigma_min(&self) -> f64 {
        self.sigma_min
    }

    /// The translational smallest singular value of the last Jacobian, whatever the kind (the
    /// quantity the metrics of interfaces.md exclude samples by).
    pub fn sigma_min_translational(&self) -> f64 {
        translational_sigma_min(&self.jac, self.jac.ncols())
    }

    /// The last Jacobian (6 × dof, world-aligned).
    pub fn jacobian(&self) -> &DMatrix<f64> {
        &self.jac
    }
}

/// The Gram matrix `A = J_R J_Rᵀ` and `b = J_R τ` of the first `R` rows of `J` (the top 3 for
/// the point force), in one pass over the columns of `J` (its storage order): each sum in
/// column order from −0.0, as `Iterator::sum` adds, so the bits are those of one sum per entry;
/// one triangle summed, the other mirrored (the products commute exactly).
fn gram<const R: usize>(
    jac: &DMatrix<f64>,
    tau: &[f64],
) -> (nalgebra::SMatrix<f64, R, R>, nalgebra::SVector<f64, R>) {
    let (mut a, mut b) = ([[-0.0; R]; R], [-0.0; R]);
    for (col, t) in jac.as_slice().chunks_exact(6).zip(tau) {
        for r in 0..R {
            for c in r..R {
                a[r][c] += col[r] * col[c];
            }
            b[r] += col[r] * t;
        }
    }
    let a = nalgebra::SMatrix::<f64, R, R>::from_fn(|r, c| a[r.min(c)][r.max(c)]);
    (a, nalgebra::SVector::<f64, R>::from(b))
}

/// The point force from `A = J_v J_vᵀ` and `b = J_v τ`: [`damped_solve`]'s, and its `σ_min`. With
/// three joints or more the rank is 3 by structure and the eigen-sum is `(A + λ²)⁻¹ b`: `σ_min`
/// from the closed-form eigenvalues, then a Cholesky solve (a tenth of the instructions of the
/// iterative eigen-decomposition, which stays for fewer joints and as the fallback).
fn point_force(
    a: &Matrix3<f64>,
    b: &Vector3<f64>,
    dof: usize,
    sigma_d: f64,
) -> (Vector3<f64>, f64) {
    if dof >= 3 {
        let smin = symmetric_eigenvalues_3(a)
            .into_iter()
            .fold(f64::INFINITY, f64::min)
            .max(0.0)
            .sqrt();
        let lam2 = damping(smin, sigma_d);
        if let Some(ch) = (a + Matrix3::identity() * lam2).cholesky() {
            return (ch.solve(b), smin);
        }
    }
    let eig = a.symmetric_eigen();
    damped_solve(
        eig.eigenvalues.as_slice(),
        |i| eig.eigenvectors.column(i).into_owned(),
        b,
        dof,
        sigma_d,
    )
}

/// The damped pseudo-inverse through the eigen-decomposition `J Jᵀ = V diag(s²) Vᵀ`:
/// `f = Σ vᵢ (vᵢ·Jτ)/(sᵢ² + λ²)` over the `min(rows, dof)` largest `sᵢ` (the others are
/// structurally zero: e.g. the out-of-plane direction of a planar arm), `λ² = (1 − (σ/σ_d)²)·σ_d²`
/// when the smallest of them `σ` is below `σ_d`. Returns the solution and `σ`.
fn damped_solve<const R: usize>(
    eigenvalues: &[f64],
    vector: impl Fn(usize) -> nalgebra::SVector<f64, R>,
    jt: &nalgebra::SVector<f64, R>,
    dof: usize,
    sigma_d: f64,
) -> (nalgebra::SVector<f64, R>, f64) {
    let mut order: [usize; 6] = [0, 1, 2, 3, 4, 5];
    let order = &mut order[..R];
    order.sort_by(|&i, &j| eigenvalues[j].total_cmp(&eigenvalues[i]));
    let rank = R.min(dof);
    let smin = eigenvalues[order[rank - 1]].max(0.0).sqrt();
    let lam2 = damping(smin, sigma_d);
    let mut f = nalgebra::SVector::<f64, R>::zeros();
    for &i in order.iter().take(rank) {
        let s2 = eigenvalues[i].max(0.0);
        let den = s2 + lam2;
        if den > 1e-300 {
            let v = vector(i);
            f += v * (v.dot(jt) / den);
        }
    }
    (f, smin)
}

/// The damping `λ² = (1 − (σ/σ_d)²)·σ_d²` below `σ_d` (0 above): it rises smoothly from 0 as the
/// smallest singular value `σ` falls under `σ_d`.
fn damping(smin: f64, sigma_d: f64) -> f64 {
    if smin >= sigma_d {
        0.0
    } else {
        let r = smin / sigma_d;
        (1.0 - r * r) * sigma_d * sigma_d
    }
}

/// Smallest singular value of the translational rows of a Jacobian among the first `rank`
/// (at most 3; a planar arm's out-of-plane direction, zero everywhere, is not a singularity of
/// its motion, so the scenario passes the frame's structural rank). The one place this
/// conditioning figure is computed: the force estimator reports it, the metrics of
/// interfaces.md exclude samples by it.
pub fn translational_sigma_min(j: &DMatrix<f64>, rank: usize) -> f64 {
    let n = j.ncols();
    let a = Matrix3::from_fn(|r, c| (0..n).map(|k| j[(r, k)] * j[(c, k)]).sum::<f64>());
    // the closed form the force estimate uses, so that both report the same figure
    let mut e = symmetric_eigenvalues_3(&a);
    e.sort_by(|x, y| y.total_cmp(x));
    e[rank.clamp(1, 3) - 1].max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed-form point force equals the eigen-sum of the damped pseudo-inverse, above
    /// and below the damping threshold, and falls back to it for fewer than three joints.
    #[test]
    fn point_force_matches_the_eigen_sum() {
        let b = Vector3::new(0.7, -1.3, 2.1);
        for (scale, dof) in [(1.0, 7), (0.01, 6), (1e-4, 3), (1.0, 2)] {
            // J_v = rows of a fixed 3×7 pattern, its last row scaled (a near singularity)
            let j = nalgebra::Matrix3xX::from_fn(dof, |r, c| {
                let x = (0.37 * (r * 7 + c) as f64 + 0.2).sin();
                if r == 2 {
                    x * scale
                } else {
                    x
                }
            });
            let a = &j * j.transpose();
            let (f, smin) = point_force(&a, &b, dof, 0.02);
            let eig = a.symmetric_eigen();
            let (f_ref, smin_ref) = damped_solve(
                eig.eigenvalues.as_slice(),
                |i| eig.eigenvectors.column(i).into_owned(),
                &b,
                dof,
                0.02,
            );
            // both eigen-solvers are accurate to ~1e-16 of the largest eigenvalue: compare σ²
            let lam_max = eig.eigenvalues.amax();
            assert!(
                (smin * smin - smin_ref * smin_ref).abs() < 1e-14 * lam_max,
                "{smin} vs {smin_ref}"
            );
            let tol = 1e-9 * f_ref.norm().max(1.0);
            assert!(
                (f - f_ref).amax() < tol,
                "scale {scale}, dof {dof}: {f} vs {f_ref}"
            );
        }
    }
}
