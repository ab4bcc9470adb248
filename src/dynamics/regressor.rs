//! The joint-torque regressor `Y(q, q̇, q̈)` with `τ = Y·π` (the paper's eq. 14, `W·φ`), and its
//! momentum form `Y_p·π = M(q)q̇`, `Y_β·π = C(q,q̇)ᵀq̇ − g(q) − τ_f(q̇)` that the observers filter.
//!
//! One forward pass computes body velocities and accelerations; then each body's 6×10 block
//! (its wrench as a linear function of its 10 parameters) is carried down to the root, projected
//! on every joint axis it passes (Pinocchio's "walk up the support path", O(n²), optimal for a
//! block-triangular n × 10n output).
//!
//! Parameter layout of π (as [`Model::params`]): per body `m, mx, my, mz, ixx, ixy, iyy, ixz,
//! iyz, izz` (about the body frame origin, body axes), then `fv, fc` per coordinate when friction
//! is on, then `ia` per coordinate with armature.

use super::{check_len, coulomb_sign, expand, update_poses, Workspace};
use crate::model::Model;
use crate::spatial::{skew, Force, Motion, PARAMS_PER_BODY};
use nalgebra::{DMatrix, Vector3};

/// Columns of `I·x` as a linear function of `(ixx, ixy, iyy, ixz, iyz, izz)`.
#[inline]
fn inertia_columns(x: &Vector3<f64>) -> [Vector3<f64>; 6] {
    [
        Vector3::new(x.x, 0.0, 0.0),
        Vector3::new(x.y, x.x, 0.0),
        Vector3::new(0.0, x.y, 0.0),
        Vector3::new(x.z, 0.0, x.x),
        Vector3::new(0.0, x.z, x.y),
        Vector3::new(0.0, 0.0, x.z),
    ]
}

/// Body regressor: `I·a + v ×* (I·v)` as 10 force columns.
#[inline]
fn body_dynamics_columns(v: &Motion, a: &Motion, out: &mut [Force; PARAMS_PER_BODY]) {
    let w = &v.ang;
    let alpha = a.lin + w.cross(&v.lin);
    out[0] = Force::new(alpha, Vector3::zeros());
    let sw = skew(w);
    let kh = skew(&a.ang) + sw * sw;
    let sa = skew(&alpha);
    for k in 0..3 {
        out[1 + k] = Force::new(kh.column(k).into_owned(), -sa.column(k));
    }
    let la = inertia_columns(&a.ang);
    let lw = inertia_columns(w);
    for k in 0..6 {
        out[4 + k] = Force::new(Vector3::zeros(), la[k] + w.cross(&lw[k]));
    }
}

/// Body momentum regressor: `I·v` as 10 force columns.
#[inline]
fn body_momentum_columns(v: &Motion, out: &mut [Force; PARAMS_PER_BODY]) {
    out[0] = Force::new(v.lin, Vector3::zeros());
    let sw = skew(&v.ang);
    let sv = skew(&v.lin);
    for k in 0..3 {
        out[1 + k] = Force::new(sw.column(k).into_owned(), -sv.column(k));
    }
    let lw = inertia_columns(&v.ang);
    for k in 0..6 {
        out[4 + k] = Force::new(Vector3::zeros(), lw[k]);
    }
}

/// Body gravity-wrench regressor: `I·(g_body, 0)` as 10 force columns.
#[inline]
fn body_gravity_columns(g: &Vector3<f64>, out: &mut [Force; PARAMS_PER_BODY]) {
    out[0] = Force::new(*g, Vector3::zeros());
    let sg = skew(g);
    for k in 0..3 {
        out[1 + k] = Force::new(Vector3::zeros(), -sg.column(k));
    }
    for col in out.iter_mut().skip(4) {
        *col = Force::ZERO;
    }
}

fn check_out(model: &Model, y: &DMatrix<f64>, what: &str) {
    assert!(
        y.nrows() == model.dof() && y.ncols() == model.nparams(),
        "{what}: output must be {}x{}, got {}x{}",
        model.dof(),
        model.nparams(),
        y.nrows(),
        y.ncols()
    );
}

/// The joint-torque regressor: `τ = Y(q, q̇, q̈)·π` exactly, friction and armature included
/// (paper's eq. 14). `y` must be `dof × nparams`.
///
/// # Example
/// ```
/// use sensorless::model::Model;
/// use sensorless::dynamics::{inverse_dynamics, torque_regressor, Workspace};
/// use nalgebra::{DMatrix, DVector};
/// let model = Model::from_urdf_file("robots/planar_2link.urdf", &Default::default()).unwrap();
/// let mut ws = Workspace::new(&model);
/// let (q, qd, qdd) = ([0.3, -0.5], [0.1, 0.2], [0.5, -1.0]);
/// let mut y = DMatrix::zeros(model.dof(), model.nparams());
/// torque_regressor(&model, &mut ws, &q, &qd, &qdd, &mut y);
/// let mut tau = DVector::zeros(2);
/// inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, None, tau.as_mut_slice());
/// assert!((&y * model.params() - tau).norm() < 1e-12);
/// ```
pub fn torque_regressor(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    y: &mut DMatrix<f64>,
) {
    check_len(model, q, "torque_regressor q");
    check_len(model, qd, "torque_regressor qd");
    check_len(model, qdd, "torque_regressor qdd");
    check_out(model, y, "torque_regressor");
    update_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    expand(model, qdd, &mut ws.qddb);
    let a0 = Motion::new(-model.gravity, Vector3::zeros());
    for (i, b) in model.bodies.iter().enumerate() {
        let s = b.subspace();
        let vj = s.scale(ws.qdb[i]);
        let (vp, ap) = match b.parent {
            Some(p) => (ws.v[p], ws.a[p]),
            None => (Motion::ZERO, a0),
        };
        let v = ws.xp[i].inv_act_motion(&vp).add(&vj);
        let a = ws.xp[i]
            .inv_act_motion(&ap)
            .add(&s.scale(ws.qddb[i]))
            .add(&v.cross_motion(&vj));
        ws.v[i] = v;
        ws.a[i] = a;
        body_dynamics_columns(&v, &a, &mut ws.yb[i]);
    }
    y.fill(0.0);
    for i in 0..model.nbodies() {
        let col0 = PARAMS_PER_BODY * i;
        let mut cols = ws.yb[i];
        let mut j = i;
        loop {
            let bj = &model.bodies[j];
            let s = bj.subspace();
            for (k, f) in cols.iter().enumerate() {
                y[(bj.coord, col0 + k)] += bj.multiplier * s.dot(f);
            }
            match bj.parent {
                Some(p) => {
                    for f in cols.iter_mut() {
                        *f = ws.xp[j].act_force(f);
                    }
                    j = p;
                }
                None => break,
            }
        }
    }
    joint_columns(model, qd, Some(qdd), 1.0, y);
}

/// Friction and armature columns: `Y[k, fv] = sign·q̇`, `Y[k, fc] = sign·tanh(q̇/ε)`,
/// `Y[k, ia] = x` with `x` = q̈ (torque regressor) or q̇ (momentum regressor, `qdd = None`).
fn joint_columns(
    model: &Model,
    qd: &[f64],
    qdd: Option<&[f64]>,
    friction_sign: f64,
    y: &mut DMatrix<f64>,
) {
    let mut col = model.friction_offset();
    if model.friction {
        for k in 0..model.dof() {
            if friction_sign != 0.0 {
                y[(k, col)] = friction_sign * qd[k];
                y[(k, col + 1)] = friction_sign * coulomb_sign(qd[k], model.coulomb_smoothing);
            }
            col += 2;
        }
    }
    for (k, c) in model.coords.iter().enumerate() {
        if c.armature.is_some() {
            y[(k, col)] = match qdd {
                Some(a) => a[k],
                None if friction_sign == 0.0 => qd[k],
                None => 0.0,
            };
            col += 1;
        }
    }
}

/// The momentum form of the regressor: `Y_p·π = M(q)q̇` (generalized momentum) and
/// `Y_β·π = C(q,q̇)ᵀq̇ − g(q) − τ_f(q̇)`, so that `Y·π = d/dt(Y_p·π) − Y_β·π` along any motion.
/// Needs no acceleration: this is what lets the observer estimator filter its model side exactly
/// like the disturbance observer (design.md, step 4). Both outputs are `dof × nparams`.
pub fn momentum_regressors(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    yp: &mut DMatrix<f64>,
    ybeta: &mut DMatrix<f64>,
) {
    check_len(model, q, "momentum_regressors q");
    check_len(model, qd, "momentum_regressors qd");
    check_out(model, yp, "momentum_regressors yp");
    check_out(model, ybeta, "momentum_regressors ybeta");
    update_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    for (i, b) in model.bodies.iter().enumerate() {
        let vj = b.subspace().scale(ws.qdb[i]);
        let vp = b.parent.map(|p| ws.v[p]).unwrap_or(Motion::ZERO);
        let v = ws.xp[i].inv_act_motion(&vp).add(&vj);
        ws.v[i] = v;
        body_momentum_columns(&v, &mut ws.yb[i]);
        let g_body = ws.xw[i].rot.transpose() * model.gravity;
        body_gravity_columns(&g_body, &mut ws.yb2[i]);
    }
    yp.fill(0.0);
    ybeta.fill(0.0);
    for i in 0..model.nbodies() {
        let col0 = PARAMS_PER_BODY * i;
        let mut hcols = ws.yb[i];
        let mut gcols = ws.yb2[i];
        let mut j = i;
        loop {
            let bj = &model.bodies[j];
            let s = bj.subspace();
            // the joint axis turns with its body: dS/dt = v_j ×ₘ S_j
            let sdot = ws.v[j].cross_motion(&s);
            for k in 0..PARAMS_PER_BODY {
                yp[(bj.coord, col0 + k)] += bj.multiplier * s.dot(&hcols[k]);
                ybeta[(bj.coord, col0 + k)] +=
                    bj.multiplier * (sdot.dot(&hcols[k]) + s.dot(&gcols[k]));
            }
            match bj.parent {
                Some(p) => {
                    for k in 0..PARAMS_PER_BODY {
                        hcols[k] = ws.xp[j].act_force(&hcols[k]);
                        gcols[k] = ws.xp[j].act_force(&gcols[k]);
                    }
                    j = p;
                }
                None => break,
            }
        }
    }
    joint_columns(model, qd, None, 0.0, yp);
    joint_columns(model, qd, None, -1.0, ybeta);
}
