//! Articulated-body algorithm: forward dynamics in O(n).

use super::rnea::{rnea, Terms};
use super::{
    articulated_times_s, check_len, expand, friction_of, mass_matrix, s_dot, update_local_poses,
    velocity_step, ArticulatedInertia, Workspace,
};
use crate::model::Model;
use crate::spatial::{skew, Force, Motion, SpatialInertia, Transform};
use nalgebra::{DMatrix, Matrix3, Vector3};

impl ArticulatedInertia {
    fn from_rigid(r: &SpatialInertia) -> Self {
        Self {
            m: Matrix3::from_diagonal_element(r.mass),
            h: skew(&r.h),
            i: r.inertia,
        }
    }

    #[inline]
    fn mul_motion(&self, v: &Motion) -> Force {
        Force {
            lin: self.m * v.lin + self.h.tr_mul(&v.ang),
            ang: self.h * v.lin + self.i * v.ang,
        }
    }

    /// Seen from the parent: `X*·I·X⁻¹` for the pose `x` of this body in its parent.
    fn transformed(&self, x: &Transform) -> Self {
        let r = &x.rot;
        let m = r * self.m * r.transpose();
        let h = r * self.h * r.transpose();
        let i = r * self.i * r.transpose();
        let sp = skew(&x.trans);
        let spm = sp * m;
        let hs = h * sp;
        Self {
            m,
            h: h + spm,
            i: i - hs - hs.transpose() - spm * sp,
        }
    }

    fn add(&mut self, o: &Self) {
        self.m += o.m;
        self.h += o.h;
        self.i += o.i;
    }
}

/// Forward dynamics `q̈ = M(q)⁻¹ (τ − c − g − τ_f + Σ Jᵢᵀ f_ext,i)` by the articulated-body
/// algorithm, O(n). `f_ext[i]` acts on body `i` at its origin, in its axes.
///
/// Models with `<mimic>` followers couple several bodies to one coordinate, which ABA's
/// recursion does not express: for them the mass matrix (CRBA) and bias (RNEA) are formed and
/// solved by Cholesky, still without allocation.
///
/// # Panics
/// If a length differs from `model.dof()` (a programming error).
pub fn forward_dynamics(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
    f_ext: Option<&[Force]>,
    qdd: &mut [f64],
) {
    check_len(model, q, "forward_dynamics q");
    check_len(model, qd, "forward_dynamics qd");
    check_len(model, tau, "forward_dynamics tau");
    if needs_dense_solve(model) {
        return forward_dynamics_dense(model, ws, q, qd, tau, f_ext, qdd);
    }
    update_local_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    for (i, b) in model.bodies.iter().enumerate() {
        let (v, vj) = velocity_step(ws, i, b);
        ws.v[i] = v;
        ws.c[i] = v.cross_motion(&vj);
        ws.ia[i] = ArticulatedInertia::from_rigid(&b.inertia);
        let mut pa = v.cross_force(&b.inertia.mul_motion(&v));
        if let Some(fe) = f_ext {
            pa = pa.sub(&fe[i]);
        }
        ws.pa[i] = pa;
    }
    for i in (0..model.nbodies()).rev() {
        let b = &model.bodies[i];
        let k = b.coord;
        let c = &model.coords[k];
        let u = articulated_times_s(&ws.ia[i], b);
        let mut d = s_dot(b, &u);
        if let Some(a) = c.armature {
            d += a;
        }
        let mut tau_k = tau[k];
        if model.friction {
            tau_k -= friction_of(c, qd[k], model.coulomb_smoothing);
        }
        let uu = tau_k - s_dot(b, &ws.pa[i]);
        ws.u[i] = u;
        ws.d[i] = d;
        ws.uu[i] = uu;
        if let Some(p) = b.parent {
            let inv_d = 1.0 / d;
            let mut ia = ws.ia[i];
            ia.m -= u.lin * u.lin.transpose() * inv_d;
            ia.h -= u.ang * u.lin.transpose() * inv_d;
            ia.i -= u.ang * u.ang.transpose() * inv_d;
            let ic = ia.mul_motion(&ws.c[i]);
            let pa = ws.pa[i].add(&ic).add(&u.scale(uu * inv_d));
            let moved = ia.transformed(&ws.xp[i]);
            ws.ia[p].add(&moved);
            let pf = ws.xp[i].act_force(&pa);
            ws.pa[p] = ws.pa[p].add(&pf);
        }
    }
    let a0 = Motion::new(-model.gravity, Vector3::zeros());
    for (i, b) in model.bodies.iter().enumerate() {
        let ap = b.parent.map(|p| ws.a[p]).unwrap_or(a0);
        let a = ws.xp[i].inv_act_motion(&ap).add(&ws.c[i]);
        let u = &ws.u[i];
        let acc = (ws.uu[i] - a.lin.dot(&u.lin) - a.ang.dot(&u.ang)) / ws.d[i];
        qdd[b.coord] = acc;
        ws.a[i] = a.add(&b.subspace().scale(acc));
    }
}

/// Whether the model couples several bodies to one coordinate (mimic followers), which ABA's
/// recursion does not express: forward dynamics then solves `M q̈ = τ − h` densely.
pub(crate) fn needs_dense_solve(model: &Model) -> bool {
    model
        .bodies
        .iter()
        .enumerate()
        .any(|(i, b)| b.is_mimic() || model.coords[b.coord].body != i)
}

/// `M q̈ = τ − h` solved densely (models with mimic joints).
fn forward_dynamics_dense(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
    f_ext: Option<&[Force]>,
    qdd: &mut [f64],
) {
    let n = model.dof();
    let mut m = std::mem::replace(&mut ws.mass, DMatrix::zeros(0, 0));
    mass_matrix(model, ws, q, &mut m);
    let mut zeros = std::mem::take(&mut ws.tmp);
    zeros.as_mut_slice().fill(0.0);
    let mut bias = std::mem::take(&mut ws.tmp2);
    rnea(
        model,
        ws,
        q,
        qd,
        zeros.as_slice(),
        f_ext,
        Terms {
            gravity: true,
            friction: true,
        },
        bias.as_mut_slice(),
    );
    for k in 0..n {
        qdd[k] = tau[k] - bias[k];
    }
    cholesky_solve_in_place(&mut m, qdd);
    ws.mass = m;
    ws.tmp = zeros;
    ws.tmp2 = bias;
}

/// Solves `A x = b` for symmetric positive definite `A` in place (A is overwritten by its
/// Cholesky factor, `b` by `x`). No allocation.
pub(crate) fn cholesky_solve_in_place(a: &mut DMatrix<f64>, b: &mut [f64]) {
    let n = a.nrows();
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        let d = d.max(1e-300).sqrt();
        a[(j, j)] = d;
        for i in (j + 1)..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[(i, k)] * b[k];
        }
        b[i] = s / a[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= a[(k, i)] * b[k];
        }
        b[i] = s / a[(i, i)];
    }
}
