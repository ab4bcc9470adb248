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
//! - [`torque_regressor`], [`momentum_regressors`], [`MappedMomentumRegressors`] (the momentum
//!   form times a parameter map) and parameter maps (regressor.rs, params.rs).
//!
//! Notation inside the algorithms (Featherstone's): `s` the joint motion subspace in the body
//! frame, `v`, `a`, `f` body velocity, acceleration and net force, `xp` the pose of a body in its
//! parent (`parent_from_body`), `ic` composite inertias, `ia`/`pa` articulated inertias and bias
//! forces, `u`, `d` ABA's projections. Gravity enters as a base acceleration `−g`.
//! External wrenches `f_ext[i]` act on body `i`, at its frame origin, in its axes.
//!
//! The mass matrix alone runs in the zero-configuration-aligned body frames of
//! `model/aligned.rs` (its output does not depend on the body frames, and there the joint
//! transforms of an axis-aligned arm are planar rotations); everything that takes or returns a
//! body quantity uses the URDF frames.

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
pub use regressor::{
    momentum_regressors, torque_regressor, MappedLayout, MappedMomentumRegressors,
};
pub use rnea::{
    coriolis_torques, friction_torques, gravity_torques, inverse_dynamics, momentum_and_beta,
};

use crate::model::{AlignedBody, AxisKind, Body, FrictionTerm, JointKind, Model};
use crate::spatial::{Force, JointRotation, Motion, SpatialInertia, Transform};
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

/// The basis function of a friction term at velocity `qd` (its regressor column):
/// [`FrictionTerm`] documents each; `eps` the Coulomb smoothing, `vs` the Stribeck velocity.
#[inline]
pub fn friction_basis(term: FrictionTerm, qd: f64, eps: f64, vs: f64) -> f64 {
    match term {
        FrictionTerm::Viscous => qd,
        FrictionTerm::Coulomb => coulomb_sign(qd, eps),
        FrictionTerm::Offset => 1.0,
        FrictionTerm::CoulombAsymmetry => coulomb_sign(qd, eps).abs(),
        FrictionTerm::Stribeck => coulomb_sign(qd, eps) * stribeck_decay(qd, vs),
    }
}

/// `exp(−(q̇/v_s)²)`: 1 at rest, gone once `|q̇| ≫ v_s` (0 for `v_s ≤ 0`).
#[inline]
fn stribeck_decay(qd: f64, vs: f64) -> f64 {
    if vs > 0.0 {
        let r = qd / vs;
        (-r * r).exp()
    } else {
        0.0
    }
}

/// Joint friction of one coordinate: the sum over [`FrictionTerm`]s of coefficient × basis
/// ([`friction_basis`]; terms outside the model's friction model are zero). The tanh is skipped
/// where no term needs it.
#[inline]
pub(crate) fn friction_of(c: &crate::model::Coordinate, qd: f64, eps: f64) -> f64 {
    let e = &c.extra_friction;
    let linear = c.viscous * qd + e.offset;
    if c.coulomb == 0.0 && e.coulomb_asymmetry == 0.0 && e.stribeck == 0.0 {
        return linear;
    }
    let s = coulomb_sign(qd, eps);
    let mut f = linear + c.coulomb * s + e.coulomb_asymmetry * s.abs();
    if e.stribeck != 0.0 {
        f += e.stribeck * s * stribeck_decay(qd, e.stribeck_velocity);
    }
    f
}

/// `IA·S` for an articulated inertia and body `b`'s joint axis: a revolute `S = (0, a)` reads
/// `(hᵀ·a, i·a)`, a prismatic `S = (a, 0)` reads `(m·a, h·a)`; one row or column each for an
/// axis-aligned joint.
#[inline]
pub(crate) fn articulated_times_s(ia: &ArticulatedInertia, b: &Body) -> Force {
    let a = &b.axis;
    let k = match b.axis_kind {
        AxisKind::X => Some((0, a.x)),
        AxisKind::Y => Some((1, a.y)),
        AxisKind::Z => Some((2, a.z)),
        AxisKind::General => None,
    };
    match (b.kind, k) {
        (JointKind::Revolute, Some((k, x))) => {
            Force::new(ia.h.row(k).transpose() * x, ia.i.column(k) * x)
        }
        (JointKind::Prismatic, Some((k, x))) => Force::new(ia.m.column(k) * x, ia.h.column(k) * x),
        (JointKind::Revolute, None) => Force::new(ia.h.tr_mul(a), ia.i * a),
        (JointKind::Prismatic, None) => Force::new(ia.m * a, ia.h * a),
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

/// What a body's torque-regressor rows need (body axes): angular velocity `w`, angular
/// acceleration `dw`, and `alpha = a.lin + w × v.lin` (the classical acceleration of the origin).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct BodyKin {
    pub w: Vector3<f64>,
    pub dw: Vector3<f64>,
    pub alpha: Vector3<f64>,
}

/// Pose of a body's aligned frame in its parent's: the joint motion alone (`model/aligned.rs`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct AlignedPose {
    pub rot: JointRotation,
    pub trans: [f64; 3],
}

impl AlignedPose {
    /// At joint angle `q` of the aligned body `a`, `(s, c)` its sine and cosine for a revolute
    /// joint ([`aligned_sin_cos`]).
    #[inline]
    pub(crate) fn at(a: &AlignedBody, q: f64, (s, c): (f64, f64)) -> AlignedPose {
        let t = &a.trans;
        match a.kind {
            JointKind::Revolute => {
                // about −e_k by q is about +e_k by −q
                let rot = match a.axis_kind {
                    AxisKind::X => JointRotation::X { c, s: s * a.axis.x },
                    AxisKind::Y => JointRotation::Y { c, s: s * a.axis.y },
                    AxisKind::Z => JointRotation::Z { c, s: s * a.axis.z },
                    AxisKind::General => {
                        JointRotation::General(Transform::rotation_about_sin_cos(&a.axis, s, c))
                    }
                };
                AlignedPose {
                    rot,
                    trans: [t.x, t.y, t.z],
                }
            }
            JointKind::Prismatic => AlignedPose {
                rot: JointRotation::Identity,
                trans: [t.x + a.axis.x * q, t.y + a.axis.y * q, t.z + a.axis.z * q],
            },
        }
    }
}

/// `w ∘ X(q)`: the world pose `w` of a body's parent aligned frame carried across the joint of
/// the aligned body `a` at joint angle `q`, written into `out` (the world pose of `a`'s aligned
/// frame; in place, where a returned pose went through two stack copies).
/// The joint is dispatched once: an axis-aligned revolute joint mixes two columns of `w.rot`
/// ([`JointRotation::right_mul`], 12 products instead of building a rotation and a 27-product
/// composition), a prismatic one only moves the origin. The sine and cosine are taken here, not
/// ahead in one loop as the mass matrix does ([`aligned_sin_cos`]): that was 11 % slower here
/// (UR5, timed).
#[inline(always)]
pub(crate) fn carry_world_pose(w: &Transform, a: &AlignedBody, q: f64, out: &mut Transform) {
    match a.kind {
        JointKind::Revolute => {
            // about −e_k by q is about +e_k by −q
            let (s, c) = sin_cos(q);
            out.rot = match a.axis_kind {
                AxisKind::X => JointRotation::X { c, s: s * a.axis.x }.right_mul(&w.rot),
                AxisKind::Y => JointRotation::Y { c, s: s * a.axis.y }.right_mul(&w.rot),
                AxisKind::Z => JointRotation::Z { c, s: s * a.axis.z }.right_mul(&w.rot),
                AxisKind::General => w.rot * Transform::rotation_about_sin_cos(&a.axis, s, c),
            };
            out.trans = w.act_point(&a.trans);
        }
        JointKind::Prismatic => {
            out.rot = w.rot;
            out.trans = w.act_point(&(a.trans + a.axis * q));
        }
    }
}

/// Preallocated scratch for one model. Build once with [`Workspace::new`]; every algorithm takes
/// `&mut Workspace`. Holds scratch only: nothing in it is an input of a later call.
#[derive(Clone, Debug)]
pub struct Workspace {
    /// Per body: pose in its parent body (`parent_from_body`) at the last configuration.
    pub(crate) xp: Vec<Transform>,
    /// Per body: pose in the world (`world_from_body`).
    pub(crate) xw: Vec<Transform>,
    /// Per body: pose of its aligned frame in the world (the frame Jacobian's).
    pub(crate) xwa: Vec<Transform>,
    pub(crate) v: Vec<Motion>,
    pub(crate) a: Vec<Motion>,
    pub(crate) f: Vec<Force>,
    /// Per body: the joint's own position, velocity, acceleration (mimic expanded).
    pub(crate) qb: Vec<f64>,
    pub(crate) qdb: Vec<f64>,
    pub(crate) qddb: Vec<f64>,
    /// Per body: `(sin, cos)` of its aligned frame's joint angle, for a revolute joint
    /// ([`aligned_sin_cos`]).
    pub(crate) sc: Vec<(f64, f64)>,
    pub(crate) ic: Vec<SpatialInertia>,
    pub(crate) ia: Vec<ArticulatedInertia>,
    pub(crate) pa: Vec<Force>,
    pub(crate) u: Vec<Force>,
    pub(crate) d: Vec<f64>,
    pub(crate) uu: Vec<f64>,
    pub(crate) c: Vec<Motion>,
    /// Per body: gravity in body axes (the momentum passes carry it down the tree).
    pub(crate) gb: Vec<Vector3<f64>>,
    /// Regressor scratch: per body its kinematics, a joint axis (and its rate) carried out to it,
    /// and which joint's axis that is.
    pub(crate) kin: Vec<BodyKin>,
    pub(crate) sm: Vec<Motion>,
    pub(crate) sm2: Vec<Motion>,
    pub(crate) mark: Vec<usize>,
    /// Joint-space scratch: the mass matrix of the dense forward dynamics (`dof × dof` for a
    /// model with mimic followers, empty otherwise: 800 MB at 10 000 joints).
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
            xwa: vec![Transform::IDENTITY; nb],
            v: vec![Motion::ZERO; nb],
            a: vec![Motion::ZERO; nb],
            f: vec![Force::ZERO; nb],
            qb: vec![0.0; nb],
            qdb: vec![0.0; nb],
            qddb: vec![0.0; nb],
            sc: vec![(0.0, 1.0); nb],
            ic: vec![SpatialInertia::ZERO; nb],
            ia: vec![ArticulatedInertia::default(); nb],
            pa: vec![Force::ZERO; nb],
            u: vec![Force::ZERO; nb],
            d: vec![0.0; nb],
            uu: vec![0.0; nb],
            c: vec![Motion::ZERO; nb],
            gb: vec![Vector3::zeros(); nb],
            kin: vec![BodyKin::default(); nb],
            sm: vec![Motion::ZERO; nb],
            sm2: vec![Motion::ZERO; nb],
            mark: vec![usize::MAX; nb],
            mass: if aba::needs_dense_solve(model) {
                DMatrix::zeros(n, n)
            } else {
                DMatrix::zeros(0, 0)
            },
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

/// `(sin q, cos q)` of a joint angle: the `libm` crate's (musl's, within 1 ulp), with
/// 40 % fewer instructions than the system library's call (callgrind, Panda mass matrix).
#[inline(always)]
pub(crate) fn sin_cos(q: f64) -> (f64, f64) {
    libm::sincos(q)
}

/// The joint angle of each aligned body of `aligned`, `multiplier·q[coord] + offset`, as its sine
/// and cosine into `sc` (revolute joints; a prismatic one's entry is left alone): one loop ahead
/// of the pass that reads them. They depend neither on each other nor on the pass, and side by
/// side the CPU overlaps them, where inside the pass each waited for the work before it (5 % of
/// the Panda's mass matrix, timed).
#[inline]
pub(crate) fn aligned_sin_cos(aligned: &[AlignedBody], q: &[f64], sc: &mut [(f64, f64)]) {
    for (a, sc) in aligned.iter().zip(sc.iter_mut()) {
        if a.kind == JointKind::Revolute {
            *sc = sin_cos(a.multiplier * q[a.coord] + a.offset);
        }
    }
}

/// Pose of a body in its parent at joint value `q`: `parent_from_joint · joint(q)`, with the
/// joint's rotation applied analytically for an axis-aligned revolute joint (a rotation about
/// ±x, ±y or ±z only mixes two columns of `parent_from_joint.rot`: 12 flops instead of a 3×3
/// product), and a prismatic joint only moving the origin.
#[inline]
pub(crate) fn local_pose(b: &Body, q: f64) -> Transform {
    let f = &b.parent_from_joint;
    match b.kind {
        JointKind::Prismatic => Transform::new(f.rot, f.trans + f.rot * (b.axis * q)),
        JointKind::Revolute => {
            let (s0, c) = sin_cos(q);
            let r = &f.rot;
            let (c0, c1, c2) = (r.column(0), r.column(1), r.column(2));
            let rot = match b.axis_kind {
                AxisKind::X => {
                    // R·Rx(q): columns (F0, c F1 + s F2, −s F1 + c F2)
                    let s = s0 * b.axis.x.signum();
                    Matrix3::from_columns(&[c0.into_owned(), c1 * c + c2 * s, c2 * c - c1 * s])
                }
                AxisKind::Y => {
                    // R·Ry(q): columns (c F0 − s F2, F1, s F0 + c F2)
                    let s = s0 * b.axis.y.signum();
                    Matrix3::from_columns(&[c0 * c - c2 * s, c1.into_owned(), c0 * s + c2 * c])
                }
                AxisKind::Z => {
                    // R·Rz(q): columns (c F0 + s F1, −s F0 + c F1, F2)
                    let s = s0 * b.axis.z.signum();
                    Matrix3::from_columns(&[c0 * c + c1 * s, c1 * c - c0 * s, c2.into_owned()])
                }
                AxisKind::General => r * Transform::rotation_about_sin_cos(&b.axis, s0, c),
            };
            Transform::new(rot, f.trans)
        }
    }
}

/// `S·f`: the joint axis of body `b` (its motion subspace) paired with a wrench in body axes,
/// one product for an axis-aligned joint.
#[inline]
pub(crate) fn s_dot(b: &Body, f: &Force) -> f64 {
    let x = match b.kind {
        JointKind::Revolute => &f.ang,
        JointKind::Prismatic => &f.lin,
    };
    match b.axis_kind {
        AxisKind::X => b.axis.x * x.x,
        AxisKind::Y => b.axis.y * x.y,
        AxisKind::Z => b.axis.z * x.z,
        AxisKind::General => b.axis.dot(x),
    }
}

/// Expands coordinates into per-body joint values and computes each body's pose in its parent
/// (`xp`) only: what the recursive algorithms need. Shared code, not state.
#[inline]
pub(crate) fn update_local_poses(model: &Model, ws: &mut Workspace, q: &[f64]) {
    for ((b, qb), xp) in model
        .bodies
        .iter()
        .zip(ws.qb.iter_mut())
        .zip(ws.xp.iter_mut())
    {
        let qi = b.multiplier * q[b.coord] + b.offset;
        *qb = qi;
        *xp = local_pose(b, qi);
    }
}

/// [`update_local_poses`], then each body's pose in the world (`xw`), for the kinematics.
pub(crate) fn update_poses(model: &Model, ws: &mut Workspace, q: &[f64]) {
    update_local_poses(model, ws, q);
    for (i, b) in model.bodies.iter().enumerate() {
        ws.xw[i] = match b.parent {
            Some(p) => ws.xw[p].compose(&ws.xp[i]),
            None => ws.xp[i],
        };
    }
}

/// Expands joint velocities (and accelerations) per body.
#[inline]
pub(crate) fn expand(model: &Model, src: &[f64], dst: &mut [f64]) {
    for (b, d) in model.bodies.iter().zip(dst.iter_mut()) {
        *d = b.multiplier * src[b.coord];
    }
}

/// The velocity step of every forward pass: body `i`'s spatial velocity from its parent's (zero
/// for a root), `v = Xup·v_parent + S·q̇`, with the per-body joint rates already in `ws.qdb` and the
/// parents' velocities in `ws.v`. Returns `(v, S·q̇)`: the joint's own velocity is what the
/// acceleration's velocity-product term `v ×ₘ S·q̇` needs.
#[inline(always)]
pub(crate) fn velocity_step(ws: &Workspace, i: usize, b: &Body) -> (Motion, Motion) {
    let vj = b.subspace().scale(ws.qdb[i]);
    let v = match b.parent {
        Some(p) => ws.xp[i].inv_act_motion(&ws.v[p]).add(&vj),
        None => vj,
    };
    (v, vj)
}

/// One step of the forward (Newton–Euler) pass: body `i`'s velocity and acceleration from its
/// parent's (`a_root` for a root body: `−g` when gravity is in force), with the per-body joint
/// rates already in `ws.qdb`, `ws.qddb`:
/// `v = Xup·v_p + S q̇` ([`velocity_step`]), `a = Xup·a_p + S q̈ + v ×ₘ S q̇`. Shared by RNEA and
/// the regressor.
#[inline]
pub(crate) fn propagate(ws: &Workspace, i: usize, b: &Body, a_root: &Motion) -> (Motion, Motion) {
    let (v, vj) = velocity_step(ws, i, b);
    let ap = match b.parent {
        Some(p) => ws.a[p],
        None => *a_root,
    };
    let a = ws.xp[i]
        .inv_act_motion(&ap)
        .add(&b.subspace().scale(ws.qddb[i]))
        .add(&v.cross_motion(&vj));
    (v, a)
}
