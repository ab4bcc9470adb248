//! Composite-rigid-body algorithm: the joint-space mass matrix; energies.

use super::{
    check_len, expand, update_local_poses, update_poses, velocity_step, AlignedPose, Workspace,
};
use crate::model::{AlignedBody, AxisKind, JointKind, Model};
use crate::spatial::SpatialInertia;
use nalgebra::{DMatrix, Matrix3, Vector3};

type V3 = [f64; 3];

#[inline(always)]
fn v3(v: &Vector3<f64>) -> V3 {
    [v.x, v.y, v.z]
}

/// `acc += X·ic` for `X` the pose of a child's aligned frame in its parent's
/// ([`SpatialInertia::transformed`], then `add`): the joint rotation (planar for an aligned
/// axis), then the parallel-axis shift written with `h = m·c` (no division by the mass).
#[inline(always)]
fn add_transformed(acc: &mut SpatialInertia, ic: &SpatialInertia, x: &AlignedPose) {
    let p = &x.trans;
    let m = ic.mass;
    let hr = x.rot.apply(&v3(&ic.h));
    let rr = x.rot.conjugate_symmetric(&ic.inertia);
    let mp = [m * p[0], m * p[1], m * p[2]];
    // the shift δ_ab (2 h·p + m p·p) − (h_a p_b + p_a h_b + m p_a p_b) is, with g = h + m p / 2,
    // δ_ab 2 g·p − (g_a p_b + p_a g_b): a third fewer products
    let g = [
        hr[0] + 0.5 * mp[0],
        hr[1] + 0.5 * mp[1],
        hr[2] + 0.5 * mp[2],
    ];
    let d = 2.0 * (g[0] * p[0] + g[1] * p[1] + g[2] * p[2]);
    let sh = |a: usize, b: usize| g[a] * p[b] + p[a] * g[b];
    let xx = rr[(0, 0)] + d - sh(0, 0);
    let yy = rr[(1, 1)] + d - sh(1, 1);
    let zz = rr[(2, 2)] + d - sh(2, 2);
    let xy = rr[(0, 1)] - sh(0, 1);
    let xz = rr[(0, 2)] - sh(0, 2);
    let yz = rr[(1, 2)] - sh(1, 2);
    acc.mass += m;
    acc.h += Vector3::new(hr[0] + mp[0], hr[1] + mp[1], hr[2] + mp[2]);
    acc.inertia += Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz);
}

/// [`Transform::act_force`](crate::spatial::Transform::act_force) for an aligned pose, on plain
/// arrays: `(R·f_lin, R·f_ang + p × R·f_lin)`.
#[inline(always)]
fn act_force(x: &AlignedPose, f: &(V3, V3)) -> (V3, V3) {
    let p = &x.trans;
    let lin = x.rot.apply(&f.0);
    let ra = x.rot.apply(&f.1);
    let ang = [
        ra[0] + p[1] * lin[2] - p[2] * lin[1],
        ra[1] + p[2] * lin[0] - p[0] * lin[2],
        ra[2] + p[0] * lin[1] - p[1] * lin[0],
    ];
    (lin, ang)
}

/// `S·f` for the joint axis of an aligned body (one component for `±e_k`).
#[inline(always)]
fn s_dot(a: &AlignedBody, f: &(V3, V3)) -> f64 {
    match a.axis_kind {
        AxisKind::X => a.axis.x * pick(a.kind, f, 0),
        AxisKind::Y => a.axis.y * pick(a.kind, f, 1),
        AxisKind::Z => a.axis.z * pick(a.kind, f, 2),
        AxisKind::General => (0..3).map(|k| a.axis[k] * pick(a.kind, f, k)).sum(),
    }
}

/// `s_dot(a, act_force(x, f))` with the axis dispatched first, so that each arm computes only
/// the component of the transformed force it reads.
#[inline(always)]
fn s_dot_of_act(a: &AlignedBody, x: &AlignedPose, f: &(V3, V3)) -> f64 {
    match a.axis_kind {
        AxisKind::X => a.axis.x * pick(a.kind, &act_force(x, f), 0),
        AxisKind::Y => a.axis.y * pick(a.kind, &act_force(x, f), 1),
        AxisKind::Z => a.axis.z * pick(a.kind, &act_force(x, f), 2),
        AxisKind::General => s_dot(a, &act_force(x, f)),
    }
}

/// Component `k` of the angular (revolute) or linear (prismatic) part of `f`.
#[inline(always)]
fn pick(kind: JointKind, f: &(V3, V3), k: usize) -> f64 {
    match kind {
        JointKind::Revolute => f.1[k],
        JointKind::Prismatic => f.0[k],
    }
}

/// The joint-space mass matrix `M(q)` by the composite-rigid-body algorithm (Featherstone), both
/// triangles filled, armature on the diagonal.
///
/// It runs in the zero-configuration-aligned body frames of `model/aligned.rs` (`M` does not
/// depend on the body frames): there every joint transform of an arm with axis-aligned joints is
/// a planar rotation.
///
/// # Panics
/// If `q.len() != dof` or `m` is not `dof × dof` (programming errors).
pub fn mass_matrix(model: &Model, ws: &mut Workspace, q: &[f64], m: &mut DMatrix<f64>) {
    check_len(model, q, "mass_matrix q");
    let n = model.dof();
    assert!(
        m.nrows() == n && m.ncols() == n,
        "mass_matrix: output must be {n}x{n}"
    );
    let nb = model.nbodies();
    let aligned = &model.aligned[..nb];
    let ic = &mut ws.ic[..nb];
    let xa = &mut ws.xa[..nb];
    for ((x, c), a) in xa.iter_mut().zip(ic.iter_mut()).zip(aligned) {
        *x = AlignedPose::at(a, a.multiplier * q[a.coord] + a.offset);
        *c = a.inertia;
    }
    for i in (0..nb).rev() {
        if let Some(p) = aligned[i].parent {
            let (head, tail) = ic.split_at_mut(i); // p < i
            add_transformed(&mut head[p], &tail[0], &xa[i]);
        }
    }
    let ms = m.as_mut_slice();
    ms.fill(0.0);
    for (i, ai) in aligned.iter().enumerate() {
        let f0 = inertia_times_axis(&ic[i], ai, ai.multiplier);
        let ci = ai.coord;
        ms[ci * n + ci] += ai.multiplier * s_dot(ai, &f0);
        let mut f = f0;
        let mut j = i;
        while let Some(pj) = aligned[j].parent {
            let aj = &aligned[pj];
            let val = if aj.parent.is_some() {
                f = act_force(&xa[j], &f);
                aj.multiplier * s_dot(aj, &f)
            } else {
                // a root: only S·(X f), one component of the force seen from it
                aj.multiplier * s_dot_of_act(aj, &xa[j], &f)
            };
            j = pj;
            ms[ci * n + aj.coord] += val;
            ms[aj.coord * n + ci] += val;
        }
    }
    for (k, c) in model.coords.iter().enumerate() {
        if let Some(ia) = c.armature {
            m[(k, k)] += ia;
        }
    }
}

/// `I·(S·x)` for an aligned body's joint axis `a`: `(a × h, I·a)·x` for a revolute joint,
/// `(m·a, h × a)·x` for a prismatic one, reading one column for `a = ±e_k`.
#[inline(always)]
fn inertia_times_axis(i: &SpatialInertia, b: &AlignedBody, x: f64) -> (V3, V3) {
    let a = &b.axis;
    let h = &i.h;
    match b.kind {
        JointKind::Revolute => {
            let (lin, ang) = match b.axis_kind {
                AxisKind::X => (
                    Vector3::new(0.0, -a.x * h.z, a.x * h.y),
                    i.inertia.column(0) * a.x,
                ),
                AxisKind::Y => (
                    Vector3::new(a.y * h.z, 0.0, -a.y * h.x),
                    i.inertia.column(1) * a.y,
                ),
                AxisKind::Z => (
                    Vector3::new(-a.z * h.y, a.z * h.x, 0.0),
                    i.inertia.column(2) * a.z,
                ),
                AxisKind::General => (a.cross(h), i.inertia * a),
            };
            (v3(&(lin * x)), v3(&(ang * x)))
        }
        JointKind::Prismatic => (v3(&(a * (i.mass * x))), v3(&(h.cross(a) * x))),
    }
}

/// Kinetic energy `½ q̇ᵀ M(q) q̇` (J), from body velocities, including armature.
pub fn kinetic_energy(model: &Model, ws: &mut Workspace, q: &[f64], qd: &[f64]) -> f64 {
    check_len(model, q, "kinetic_energy q");
    check_len(model, qd, "kinetic_energy qd");
    update_local_poses(model, ws, q);
    expand(model, qd, &mut ws.qdb);
    let mut t = 0.0;
    for (i, b) in model.bodies.iter().enumerate() {
        ws.v[i] = velocity_step(ws, i, b).0;
        t += 0.5 * ws.v[i].dot(&b.inertia.mul_motion(&ws.v[i]));
    }
    for (k, c) in model.coords.iter().enumerate() {
        if let Some(ia) = c.armature {
            t += 0.5 * ia * qd[k] * qd[k];
        }
    }
    t
}

/// Gravitational potential energy `−Σ mᵢ g·cᵢ` (J), world origin as reference.
pub fn potential_energy(model: &Model, ws: &mut Workspace, q: &[f64]) -> f64 {
    check_len(model, q, "potential_energy q");
    update_poses(model, ws, q);
    model
        .bodies
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let x = &ws.xw[i];
            // m·c_world = R·h + m·p
            let h_world = x.rot * b.inertia.h + x.trans * b.inertia.mass;
            -model.gravity.dot(&h_world)
        })
        .sum()
}
