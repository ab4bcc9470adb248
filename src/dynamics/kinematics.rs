//! Forward kinematics, frame poses and frame Jacobians.

use super::{carry_world_pose, check_len, expand, update_poses, velocity_step, Workspace};
use crate::model::{AxisKind, JointKind, Model};
use crate::spatial::{Motion, Transform};
use nalgebra::{DMatrix, Vector3};

/// Forward kinematics of every body: after this, [`Workspace::world_from_body`] holds each body's
/// pose in the world (root link) frame.
pub fn forward_kinematics(model: &Model, ws: &mut Workspace, q: &[f64]) {
    check_len(model, q, "forward_kinematics q");
    update_poses(model, ws, q);
}

/// Pose of a frame's body in the world, from poses already in the workspace.
#[inline]
fn frame_world(model: &Model, ws: &Workspace, frame: usize) -> Transform {
    let f = &model.frames[frame];
    match f.body {
        Some(b) => ws.xw[b].compose(&f.placement),
        None => f.placement,
    }
}

/// Pose of frame `frame` (an index from [`Model::frame_id`]) in the world at `q`.
pub fn frame_pose(model: &Model, ws: &mut Workspace, q: &[f64], frame: usize) -> Transform {
    forward_kinematics(model, ws, q);
    frame_world(model, ws, frame)
}

/// Geometric Jacobian of a frame's origin, world-aligned (Pinocchio's `LOCAL_WORLD_ALIGNED`):
/// rows `vx vy vz wx wy wz` in world axes, `v = J(q) q̇` the velocity of the frame origin.
/// Returns the frame's pose.
///
/// It runs in the zero-configuration-aligned body frames of `model/aligned.rs`, as the mass
/// matrix does: carrying a world pose across an axis-aligned joint mixes two columns of the
/// rotation (12 products instead of a 27-product composition), each joint axis in the world is a
/// column of it. The URDF body poses of [`Workspace::world_from_body`] are therefore **not**
/// updated: call [`forward_kinematics`] for those.
///
/// # Panics
/// If `q.len() != dof` or `j` is not `6 × dof` (programming errors).
pub fn frame_jacobian(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    frame: usize,
    j: &mut DMatrix<f64>,
) -> Transform {
    check_len(model, q, "frame_jacobian q");
    assert!(
        j.nrows() == 6 && j.ncols() == model.dof(),
        "frame_jacobian: output must be 6x{}",
        model.dof()
    );
    let js = j.as_mut_slice();
    js.fill(0.0);
    let f = &model.frames[frame];
    let Some(tip) = f.body else {
        return f.placement;
    };
    // world poses of the aligned frames of bodies 0..=tip, which hold every ancestor of the tip
    // (parent < child)
    let aligned = &model.aligned[..=tip];
    let xw = &mut ws.xwa[..=tip];
    for i in 0..=tip {
        let a = &aligned[i];
        let (done, rest) = xw.split_at_mut(i); // parent < i
        let w = a.parent.map_or(&Transform::IDENTITY, |p| &done[p]);
        carry_world_pose(w, a, a.multiplier * q[a.coord] + a.offset, &mut rest[0]);
    }
    // the URDF body frame of the tip from its aligned frame, then the frame's placement
    let xt = &xw[tip];
    let pose =
        Transform::new(xt.rot * aligned[tip].frame_from_body, xt.trans).compose(&f.placement);
    let mut body = Some(tip);
    while let Some(i) = body {
        let a = &aligned[i];
        let x = &xw[i];
        // the joint axis in world axes: one column of the frame's rotation when axis-aligned
        let axis = match a.axis_kind {
            AxisKind::X => x.rot.column(0) * (a.axis.x * a.multiplier),
            AxisKind::Y => x.rot.column(1) * (a.axis.y * a.multiplier),
            AxisKind::Z => x.rot.column(2) * (a.axis.z * a.multiplier),
            AxisKind::General => x.rot * a.axis * a.multiplier,
        };
        let col = &mut js[6 * a.coord..6 * a.coord + 6];
        match a.kind {
            JointKind::Revolute => {
                let lin = axis.cross(&(pose.trans - x.trans));
                for r in 0..3 {
                    col[r] += lin[r];
                    col[r + 3] += axis[r];
                }
            }
            JointKind::Prismatic => {
                for r in 0..3 {
                    col[r] += axis[r];
                }
            }
        }
        body = a.parent;
    }
    pose
}

/// Velocity of a frame origin, world axes: `(v, ω)`, the same as `J(q)·q̇`.
pub fn frame_velocity(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    frame: usize,
) -> Motion {
    check_len(model, qd, "frame_velocity qd");
    forward_kinematics(model, ws, q);
    body_velocities(model, ws, qd);
    let f = &model.frames[frame];
    match f.body {
        None => Motion::ZERO,
        Some(b) => {
            let v = &ws.v[b];
            let r = &f.placement.trans;
            let rot = &ws.xw[b].rot;
            Motion::new(rot * (v.lin + v.ang.cross(r)), rot * v.ang)
        }
    }
}

fn body_velocities(model: &Model, ws: &mut Workspace, qd: &[f64]) {
    expand(model, qd, &mut ws.qdb);
    for (i, b) in model.bodies.iter().enumerate() {
        ws.v[i] = velocity_step(ws, i, b).0;
    }
}

/// `J̇(q, q̇)·q̇` of a frame origin, world-aligned: the frame's classical acceleration
/// `(p̈, ω̇)` when `q̈ = 0` (paper's eq. 13, `p̈ = J̇q̇ + Jq̈`).
pub fn frame_jdot_qd(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    frame: usize,
) -> Motion {
    check_len(model, q, "frame_jdot_qd q");
    check_len(model, qd, "frame_jdot_qd qd");
    update_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    for (i, b) in model.bodies.iter().enumerate() {
        let (v, vj) = velocity_step(ws, i, b);
        let ap = b.parent.map(|p| ws.a[p]).unwrap_or(Motion::ZERO);
        ws.a[i] = ws.xp[i].inv_act_motion(&ap).add(&v.cross_motion(&vj));
        ws.v[i] = v;
    }
    let f = &model.frames[frame];
    let Some(b) = f.body else { return Motion::ZERO };
    let (v, a) = (&ws.v[b], &ws.a[b]);
    let r: Vector3<f64> = f.placement.trans;
    // spatial → classical acceleration of the point r: a_lin + α×r + ω×(v_lin + ω×r)
    let vp = v.lin + v.ang.cross(&r);
    let lin = a.lin + a.ang.cross(&r) + v.ang.cross(&vp);
    let rot = &ws.xw[b].rot;
    Motion::new(rot * lin, rot * a.ang)
}
