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

use super::{check_len, coulomb_sign, expand, update_local_poses, BodyKin, Workspace};
use crate::model::Model;
use crate::spatial::{Motion, PARAMS_PER_BODY};
use nalgebra::{DMatrix, Vector3};

/// `uᵀ·L(x)`, `L(x)` the 3×6 matrix with `I·x = L(x)·(ixx, ixy, iyy, ixz, iyz, izz)`.
#[inline]
fn inertia_row(u: &Vector3<f64>, x: &Vector3<f64>) -> [f64; 6] {
    [
        u.x * x.x,
        u.x * x.y + u.y * x.x,
        u.y * x.y,
        u.x * x.z + u.z * x.x,
        u.y * x.z + u.z * x.y,
        u.z * x.z,
    ]
}

/// `u · f_k` for the body's 10 regressor wrenches `f_k = ∂(I·a + v ×* (I·v))/∂π_k`, for a motion
/// `u` in body axes (a joint axis carried out to the body): the row of the torque regressor,
/// without forming the wrenches (Pinocchio walks the 10 wrenches down to each joint; carrying the
/// one axis up to the body is 10× fewer transforms).
#[inline]
fn dynamics_row(u: &Motion, k: &BodyKin, out: &mut [f64; PARAMS_PER_BODY]) {
    let (ul, ua) = (&u.lin, &u.ang);
    out[0] = ul.dot(&k.alpha);
    // (S(dw) + S(w)²)ᵀ·ul + alpha × ua
    let h = ul.cross(&k.dw) + k.w * k.w.dot(ul) - ul * k.w.norm_squared() + k.alpha.cross(ua);
    out[1] = h.x;
    out[2] = h.y;
    out[3] = h.z;
    // uaᵀ·L(dw) + (ua × w)ᵀ·L(w)
    let r1 = inertia_row(ua, &k.dw);
    let r2 = inertia_row(&ua.cross(&k.w), &k.w);
    for c in 0..6 {
        out[4 + c] = r1[c] + r2[c];
    }
}

/// `u · f_k` and `u' · f_k + u · g_k` for the body's 10 momentum wrenches `f_k = ∂(I·v)/∂π_k`
/// and gravity wrenches `g_k = ∂(I·(g, 0))/∂π_k` (g in body axes): rows of `Y_p` and `Y_β`.
#[inline]
fn momentum_rows(
    u: &Motion,
    ud: &Motion,
    w: &Vector3<f64>,
    vl: &Vector3<f64>,
    g: &Vector3<f64>,
    yp: &mut [f64; PARAMS_PER_BODY],
    yb: &mut [f64; PARAMS_PER_BODY],
) {
    yp[0] = u.lin.dot(vl);
    yb[0] = ud.lin.dot(vl) + u.lin.dot(g);
    let hp = u.lin.cross(w) + vl.cross(&u.ang);
    let hb = ud.lin.cross(w) + vl.cross(&ud.ang) + g.cross(&u.ang);
    for c in 0..3 {
        yp[1 + c] = hp[c];
        yb[1 + c] = hb[c];
    }
    let rp = inertia_row(&u.ang, w);
    let rb = inertia_row(&ud.ang, w);
    yp[4..].copy_from_slice(&rp);
    yb[4..].copy_from_slice(&rb);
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
    update_local_poses(model, ws, q);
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
        ws.kin[i] = BodyKin {
            w: v.ang,
            vl: v.lin,
            dw: a.ang,
            alpha: a.lin + v.ang.cross(&v.lin),
        };
    }
    y.as_mut_slice().fill(0.0);
    let n = model.dof();
    let ys = y.as_mut_slice();
    let nb = model.nbodies();
    ws.mark.iter_mut().for_each(|m| *m = usize::MAX);
    let mut row = [0.0; PARAMS_PER_BODY];
    // for each joint j, its axis carried out to every body k it supports
    for j in 0..nb {
        let bj = &model.bodies[j];
        let (r, mult) = (bj.coord, bj.multiplier);
        for k in j..nb {
            if k == j {
                ws.sm[j] = bj.subspace();
            } else {
                match model.bodies[k].parent {
                    Some(p) if ws.mark[p] == j => {
                        ws.sm[k] = ws.xp[k].inv_act_motion(&ws.sm[p]);
                    }
                    _ => continue,
                }
            }
            ws.mark[k] = j;
            dynamics_row(&ws.sm[k], &ws.kin[k], &mut row);
            let base = PARAMS_PER_BODY * k * n + r;
            for (c, v) in row.iter().enumerate() {
                ys[base + c * n] += mult * v;
            }
        }
    }
    joint_columns(model, qd, Some(qdd), 1.0, y);
}

/// The velocity pass of the momentum form: per body `w`, `vl` and the gravity (body axes, in
/// `kin[i].alpha`) and velocity `v` (in `ws.v`).
fn momentum_pass(model: &Model, ws: &mut Workspace, q: &[f64], qd: &[f64]) {
    update_local_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    for (i, b) in model.bodies.iter().enumerate() {
        let vj = b.subspace().scale(ws.qdb[i]);
        let (vp, gp) = match b.parent {
            Some(p) => (ws.v[p], ws.kin[p].alpha),
            None => (Motion::ZERO, model.gravity),
        };
        let v = ws.xp[i].inv_act_motion(&vp).add(&vj);
        ws.v[i] = v;
        // gravity in body axes, carried down the tree (no world poses needed)
        let g = ws.xp[i].rot.tr_mul(&gp);
        ws.kin[i] = BodyKin {
            w: v.ang,
            vl: v.lin,
            dw: Vector3::zeros(),
            alpha: g,
        };
    }
}

/// Calls `f(j, k, ws)` for every body `k` and every joint `j` that supports it (`k` itself
/// included), with `ws.sm[k]` = joint `j`'s axis `S_j` and `ws.sm2[k]` = its rate
/// `Ṡ_j = v_j ×ₘ S_j` (the axis turns with its body), both carried out to body `k`'s frame. One
/// pass per joint over the bodies after it: O(n²) motion transforms.
#[inline]
fn for_each_support_pair(
    model: &Model,
    ws: &mut Workspace,
    mut f: impl FnMut(usize, usize, &Workspace),
) {
    let nb = model.nbodies();
    ws.mark.iter_mut().for_each(|m| *m = usize::MAX);
    for j in 0..nb {
        let s = model.bodies[j].subspace();
        ws.sm[j] = s;
        ws.sm2[j] = ws.v[j].cross_motion(&s);
        ws.mark[j] = j;
        f(j, j, ws);
        for k in (j + 1)..nb {
            match model.bodies[k].parent {
                Some(p) if ws.mark[p] == j => {
                    ws.sm[k] = ws.xp[k].inv_act_motion(&ws.sm[p]);
                    ws.sm2[k] = ws.xp[k].inv_act_motion(&ws.sm2[p]);
                    ws.mark[k] = j;
                    f(j, k, ws);
                }
                _ => {}
            }
        }
    }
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
    momentum_pass(model, ws, q, qd);
    yp.as_mut_slice().fill(0.0);
    ybeta.as_mut_slice().fill(0.0);
    let n = model.dof();
    let (yps, ybs) = (yp.as_mut_slice(), ybeta.as_mut_slice());
    let (mut rp, mut rb) = ([0.0; PARAMS_PER_BODY], [0.0; PARAMS_PER_BODY]);
    for_each_support_pair(model, ws, |j, k, ws| {
        let (bj, kin) = (&model.bodies[j], &ws.kin[k]);
        // kin.alpha holds the body's gravity (body axes) in the momentum pass
        momentum_rows(
            &ws.sm[k], &ws.sm2[k], &kin.w, &kin.vl, &kin.alpha, &mut rp, &mut rb,
        );
        let base = PARAMS_PER_BODY * k * n + bj.coord;
        for c in 0..PARAMS_PER_BODY {
            yps[base + c * n] += bj.multiplier * rp[c];
            ybs[base + c * n] += bj.multiplier * rb[c];
        }
    });
    joint_columns(model, qd, None, 0.0, yp);
    joint_columns(model, qd, None, -1.0, ybeta);
}
