//! Recursive Newton–Euler inverse dynamics and the torques derived from it.

use super::{
    check_len, expand, friction_of, propagate, s_dot, update_local_poses, velocity_step, Workspace,
};
use crate::model::Model;
use crate::spatial::{Force, Motion};
use nalgebra::Vector3;

/// Which terms an RNEA pass includes.
#[derive(Clone, Copy)]
pub(crate) struct Terms {
    pub gravity: bool,
    pub friction: bool,
}

/// RNEA core: velocities/accelerations up, forces down, projected on the joints; optional external
/// wrenches (body frame). Friction and armature are added when `terms.friction`.
pub(crate) fn rnea(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    f_ext: Option<&[Force]>,
    terms: Terms,
    tau: &mut [f64],
) {
    update_local_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    expand(model, qdd, &mut ws.qddb);
    let a0 = Motion::new(
        if terms.gravity {
            -model.gravity
        } else {
            Vector3::zeros()
        },
        Vector3::zeros(),
    );
    for (i, b) in model.bodies.iter().enumerate() {
        let (v, a) = propagate(ws, i, b, &a0);
        let inertia = &b.inertia;
        let mut f = inertia
            .mul_motion(&a)
            .add(&v.cross_force(&inertia.mul_motion(&v)));
        if let Some(fe) = f_ext {
            f = f.sub(&fe[i]);
        }
        ws.v[i] = v;
        ws.a[i] = a;
        ws.f[i] = f;
    }
    tau.iter_mut().for_each(|t| *t = 0.0);
    for i in (0..model.nbodies()).rev() {
        let b = &model.bodies[i];
        tau[b.coord] += b.multiplier * s_dot(b, &ws.f[i]);
        if let Some(p) = b.parent {
            let fp = ws.xp[i].act_force(&ws.f[i]);
            ws.f[p] = ws.f[p].add(&fp);
        }
    }
    if terms.friction {
        add_joint_terms(model, qd, qdd, tau);
    }
}

/// Adds friction `fv·q̇ + fc·tanh(q̇/ε)` (when the model has friction on) and armature `I_a·q̈`.
pub(crate) fn add_joint_terms(model: &Model, qd: &[f64], qdd: &[f64], tau: &mut [f64]) {
    for (k, c) in model.coords.iter().enumerate() {
        if model.friction {
            tau[k] += friction_of(c, qd[k], model.coulomb_smoothing);
        }
        if let Some(ia) = c.armature {
            tau[k] += ia * qdd[k];
        }
    }
}

/// Inverse dynamics, Recursive Newton–Euler, O(n):
/// `τ = M(q)q̈ + c(q,q̇) + g(q) + τ_f(q̇) − Σ Jᵢᵀ f_ext,i` (eq. 1 with external wrenches).
///
/// `f_ext[i]` is the wrench acting **on** body `i`, at its frame origin, in its axes.
/// Friction is included when the model has it on; armature always.
///
/// # Panics
/// If a vector's length differs from `model.dof()` (a programming error).
///
/// # Example
/// ```
/// use sensorless::model::{Model, BuildOptions};
/// use sensorless::dynamics::{inverse_dynamics, Workspace};
/// use nalgebra::DVector;
/// let urdf = r#"<robot name="p"><link name="base"/>
///   <link name="arm"><inertial><origin xyz="1 0 0"/><mass value="2"/>
///   <inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>
///   <joint name="j" type="continuous"><parent link="base"/><child link="arm"/><axis xyz="0 -1 0"/></joint>
/// </robot>"#;
/// let model = Model::from_urdf_str(urdf, "p.urdf", &Default::default()).unwrap();
/// let mut ws = Workspace::new(&model);
/// let mut tau = DVector::zeros(1);
/// inverse_dynamics(&model, &mut ws, &[0.0], &[0.0], &[0.0], None, tau.as_mut_slice());
/// // A point mass of 2 kg at 1 m, horizontal: the motor holds m·g·l.
/// assert!((tau[0] - 2.0 * 9.81).abs() < 1e-12);
/// ```
pub fn inverse_dynamics(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    f_ext: Option<&[Force]>,
    tau: &mut [f64],
) {
    check_len(model, q, "inverse_dynamics q");
    check_len(model, qd, "inverse_dynamics qd");
    check_len(model, qdd, "inverse_dynamics qdd");
    if let Some(fe) = f_ext {
        assert_eq!(
            fe.len(),
            model.nbodies(),
            "inverse_dynamics: f_ext needs one wrench per body"
        );
    }
    rnea(
        model,
        ws,
        q,
        qd,
        qdd,
        f_ext,
        Terms {
            gravity: true,
            friction: true,
        },
        tau,
    );
}

/// Gravity torques `g(q)` (RNEA at rest).
pub fn gravity_torques(model: &Model, ws: &mut Workspace, q: &[f64], g: &mut [f64]) {
    check_len(model, q, "gravity_torques q");
    let n = model.dof();
    let mut zeros = std::mem::take(&mut ws.tmp);
    zeros.as_mut_slice().fill(0.0);
    rnea(
        model,
        ws,
        q,
        zeros.as_slice(),
        zeros.as_slice(),
        None,
        Terms {
            gravity: true,
            friction: false,
        },
        g,
    );
    ws.tmp = zeros;
    debug_assert_eq!(g.len(), n);
}

/// Coriolis and centrifugal torques `c(q, q̇)` only (no gravity, no friction).
pub fn coriolis_torques(model: &Model, ws: &mut Workspace, q: &[f64], qd: &[f64], c: &mut [f64]) {
    check_len(model, q, "coriolis_torques q");
    let mut zeros = std::mem::take(&mut ws.tmp);
    zeros.as_mut_slice().fill(0.0);
    rnea(
        model,
        ws,
        q,
        qd,
        zeros.as_slice(),
        None,
        Terms {
            gravity: false,
            friction: false,
        },
        c,
    );
    ws.tmp = zeros;
}

/// Joint friction torques `τ_f(q̇) = fv·q̇ + fc·tanh(q̇/ε)` (zero when the model has friction off).
pub fn friction_torques(model: &Model, qd: &[f64], tf: &mut [f64]) {
    check_len(model, qd, "friction_torques qd");
    for (k, c) in model.coords.iter().enumerate() {
        tf[k] = if model.friction {
            friction_of(c, qd[k], model.coulomb_smoothing)
        } else {
            0.0
        };
    }
}

/// The generalized momentum `p = M(q)q̇` and `β = C(q,q̇)ᵀq̇ − g(q) − τ_f(q̇)`, so that
/// `ṗ = τ + β + τ_ext` (what the momentum observer integrates), both in O(n).
///
/// Derivation: with `H_k` the spatial momentum of body k's subtree and `F_k` the gravity wrench on
/// it, `p_k = S_k·H_k` and `ṗ_k − τ_k = (v_k ×ₘ S_k)·H_k + S_k·F_k − τ_f,k`: the joint axis turns
/// with its body, and the momentum changes by the applied forces.
pub fn momentum_and_beta(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    p: &mut [f64],
    beta: &mut [f64],
) {
    check_len(model, q, "momentum_and_beta q");
    check_len(model, qd, "momentum_and_beta qd");
    update_local_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    for (i, b) in model.bodies.iter().enumerate() {
        ws.v[i] = velocity_step(ws, i, b).0;
        // momentum in f, gravity wrench (gravity in body axes) in pa
        ws.f[i] = b.inertia.mul_motion(&ws.v[i]);
        // gravity in body axes, carried down the tree (no world poses needed)
        let g_body = ws.xp[i].rot.tr_mul(&match b.parent {
            Some(p) => ws.gb[p],
            None => model.gravity,
        });
        ws.gb[i] = g_body;
        ws.pa[i] = b.inertia.mul_motion(&Motion::new(g_body, Vector3::zeros()));
    }
    p.iter_mut().for_each(|x| *x = 0.0);
    beta.iter_mut().for_each(|x| *x = 0.0);
    for i in (0..model.nbodies()).rev() {
        let b = &model.bodies[i];
        let s = b.subspace();
        let sdot = ws.v[i].cross_motion(&s);
        p[b.coord] += b.multiplier * s_dot(b, &ws.f[i]);
        beta[b.coord] += b.multiplier * (sdot.dot(&ws.f[i]) + s_dot(b, &ws.pa[i]));
        if let Some(pi) = b.parent {
            let h = ws.xp[i].act_force(&ws.f[i]);
            let g = ws.xp[i].act_force(&ws.pa[i]);
            ws.f[pi] = ws.f[pi].add(&h);
            ws.pa[pi] = ws.pa[pi].add(&g);
        }
    }
    for (k, c) in model.coords.iter().enumerate() {
        if model.friction {
            beta[k] -= friction_of(c, qd[k], model.coulomb_smoothing);
        }
        if let Some(ia) = c.armature {
            p[k] += ia * qd[k];
        }
    }
}
