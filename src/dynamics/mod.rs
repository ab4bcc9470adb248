//! Rigid-body dynamics: every algorithm is a free function over
//! `(&Model, &mut Workspace, inputs…, outputs)`, runs the passes it needs itself (no hidden call
//! order) and allocates nothing.
//!
//! Entry points:
//! - [`forward_kinematics`], [`frame_pose`], [`frame_jacobian`], [`frame_jdot_qd`] (kinematics.rs);
//! - [`inverse_dynamics`] (RNEA, with friction, armature and external body wrenches),
//!   [`gravity_torques`], [`coriolis_torques`], [`friction_torques`], [`momentum_and_beta`]
//!   (rnea.rs);
//! - [`mass_matrix`] (CRBA), [`kinetic_energy`], [`potential_energy`] (crba.rs);
//! - [`forward_dynamics`] (ABA, O(n)) (aba.rs);
//! - [`torque_regressor`], [`momentum_regressors`] and parameter maps (regressor.rs, params.rs).
//!
//! Notation inside the algorithms (Featherstone's): `s` the joint motion subspace in the body
//! frame, `v`, `a`, `f` body velocity, acceleration and net force, `xp` the pose of a body in its
//! parent (`parent_from_body`), `ic` composite inertias, `ia`/`pa` articulated inertias and bias
//! forces, `u`, `d` ABA's projections. Gravity enters as a base acceleration `−g`.
//! External wrenches `f_ext[i]` act on body `i`, at its frame origin, in its axes.

mod aba;
mod crba;
mod kinematics;
pub mod params;
mod regressor;
mod rnea;

pub use aba::forward_dynamics;
pub use crba::{kinetic_energy, mass_matrix, potential_energy};
pub use kinematics::{
    forward_kinematics, frame_jacobian, frame_jdot_qd, frame_pose, frame_velocity,
};
pub use params::ParamMap;
pub use regressor::{momentum_regressors, torque_regressor};
pub use rnea::{
    coriolis_torques, friction_torques, gravity_torques, inverse_dynamics, momentum_and_beta,
};

use crate::model::{JointKind, Model};
use crate::spatial::{Force, Motion, SpatialInertia, Transform, PARAMS_PER_BODY};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// The smoothed Coulomb sign `tanh(q̇/ε)` used by the friction model and its regressor column:
/// smooth (so that integrators and observers see no switching discontinuity) and within 1 % of
/// `sign(q̇)` once `|q̇| > 2.65·ε`.
#[inline]
pub fn coulomb_sign(qd: f64, eps: f64) -> f64 {
    if eps > 0.0 {
        (qd / eps).tanh()
    } else {
        qd.signum()
    }
}

/// Articulated-body inertia as three 3×3 blocks, `f.lin = m·v.lin + hᵀ·v.ang`,
/// `f.ang = h·v.lin + i·v.ang` (a rigid inertia has `m = mass·1`, `h = S(m·c)`).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ArticulatedInertia {
    pub m: Matrix3<f64>,
    pub h: Matrix3<f64>,
    pub i: Matrix3<f64>,
}

/// Preallocated scratch for one model. Build once with [`Workspace::new`]; every algorithm takes
/// `&mut Workspace`. Holds scratch only: nothing in it is an input of a later call.
#[derive(Clone, Debug)]
pub struct Workspace {
    /// Per body: pose in its parent body (`parent_from_body`) at the last configuration.
    pub(crate) xp: Vec<Transform>,
    /// Per body: pose in the world (`world_from_body`).
    pub(crate) xw: Vec<Transform>,
    pub(crate) v: Vec<Motion>,
    pub(crate) a: Vec<Motion>,
    pub(crate) f: Vec<Force>,
    /// Per body: the joint's own position, velocity, acceleration (mimic expanded).
    pub(crate) qb: Vec<f64>,
    pub(crate) qdb: Vec<f64>,
    pub(crate) qddb: Vec<f64>,
    pub(crate) ic: Vec<SpatialInertia>,
    pub(crate) ia: Vec<ArticulatedInertia>,
    pub(crate) pa: Vec<Force>,
    pub(crate) u: Vec<Force>,
    pub(crate) d: Vec<f64>,
    pub(crate) uu: Vec<f64>,
    pub(crate) c: Vec<Motion>,
    /// Regressor scratch: per body 10 force columns (body regressor), and two more sets for the
    /// momentum form.
    pub(crate) yb: Vec<[Force; PARAMS_PER_BODY]>,
    pub(crate) yb2: Vec<[Force; PARAMS_PER_BODY]>,
    /// Joint-space scratch.
    pub(crate) mass: DMatrix<f64>,
    pub(crate) tmp: DVector<f64>,
    pub(crate) tmp2: DVector<f64>,
}

impl Workspace {
    /// Allocates every buffer the algorithms need for `model`.
    pub fn new(model: &Model) -> Self {
        let nb = model.nbodies();
        let n = model.dof();
        Self {
            xp: vec![Transform::IDENTITY; nb],
            xw: vec![Transform::IDENTITY; nb],
            v: vec![Motion::ZERO; nb],
            a: vec![Motion::ZERO; nb],
            f: vec![Force::ZERO; nb],
            qb: vec![0.0; nb],
            qdb: vec![0.0; nb],
            qddb: vec![0.0; nb],
            ic: vec![SpatialInertia::ZERO; nb],
            ia: vec![ArticulatedInertia::default(); nb],
            pa: vec![Force::ZERO; nb],
            u: vec![Force::ZERO; nb],
            d: vec![0.0; nb],
            uu: vec![0.0; nb],
            c: vec![Motion::ZERO; nb],
            yb: vec![[Force::ZERO; PARAMS_PER_BODY]; nb],
            yb2: vec![[Force::ZERO; PARAMS_PER_BODY]; nb],
            mass: DMatrix::zeros(n, n),
            tmp: DVector::zeros(n),
            tmp2: DVector::zeros(n),
        }
    }

    /// Pose of body `i` in the world after the last kinematics pass.
    pub fn world_from_body(&self, i: usize) -> &Transform {
        &self.xw[i]
    }
}

/// Checks the sizes of joint-space inputs (a programming error, not user input).
#[inline]
pub(crate) fn check_len(model: &Model, v: &[f64], what: &str) {
    assert_eq!(
        v.len(),
        model.dof(),
        "{what}: expected {} values, got {}",
        model.dof(),
        v.len()
    );
}

/// The joint's rigid motion by `q` for a body (axis-specialised rotations).
#[inline]
pub(crate) fn joint_rotation(
    kind: JointKind,
    axis_kind: crate::model::AxisKind,
    axis: &Vector3<f64>,
    q: f64,
) -> Transform {
    use crate::model::AxisKind;
    match kind {
        JointKind::Prismatic => Transform::new(Matrix3::identity(), axis * q),
        JointKind::Revolute => {
            let (s0, c) = q.sin_cos();
            let rot = match axis_kind {
                AxisKind::X => {
                    let s = s0 * axis.x.signum();
                    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
                }
                AxisKind::Y => {
                    let s = s0 * axis.y.signum();
                    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
                }
                AxisKind::Z => {
                    let s = s0 * axis.z.signum();
                    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
                }
                AxisKind::General => {
                    let k = crate::spatial::skew(axis);
                    Matrix3::identity() + k * s0 + k * k * (1.0 - c)
                }
            };
            Transform::new(rot, Vector3::zeros())
        }
    }
}

/// Expands coordinates into per-body joint values and computes each body's pose in its parent
/// and in the world. Shared by every algorithm (code, not state).
pub(crate) fn update_poses(model: &Model, ws: &mut Workspace, q: &[f64]) {
    for (i, b) in model.bodies.iter().enumerate() {
        let qi = b.multiplier * q[b.coord] + b.offset;
        ws.qb[i] = qi;
        let jm = joint_rotation(b.kind, b.axis_kind, &b.axis, qi);
        let xp = Transform {
            rot: b.parent_from_joint.rot * jm.rot,
            trans: b.parent_from_joint.trans + b.parent_from_joint.rot * jm.trans,
        };
        ws.xp[i] = xp;
        ws.xw[i] = match b.parent {
            Some(p) => ws.xw[p].compose(&xp),
            None => xp,
        };
    }
}

/// Expands joint velocities (and accelerations) per body.
#[inline]
pub(crate) fn expand(model: &Model, src: &[f64], dst: &mut [f64]) {
    for (i, b) in model.bodies.iter().enumerate() {
        dst[i] = b.multiplier * src[b.coord];
    }
}
