//! Composite-rigid-body algorithm: the joint-space mass matrix; energies.

use super::{
    check_len, expand, inertia_times_s, s_dot, update_local_poses, update_poses, Workspace,
};
use crate::model::Model;
use crate::spatial::{Force, Motion, SpatialInertia, Transform};
use nalgebra::{DMatrix, Matrix3, Vector3};

type V3 = [f64; 3];

#[inline(always)]
fn v3(v: &Vector3<f64>) -> V3 {
    [v.x, v.y, v.z]
}

/// `a·x + b·y + c·z` component-wise (a column combination).
#[inline(always)]
fn comb(a: &V3, x: f64, b: &V3, y: f64, c: &V3, z: f64) -> V3 {
    [
        a[0] * x + b[0] * y + c[0] * z,
        a[1] * x + b[1] * y + c[1] * z,
        a[2] * x + b[2] * y + c[2] * z,
    ]
}

/// Columns of a rotation matrix.
#[inline(always)]
fn cols(r: &Matrix3<f64>) -> [V3; 3] {
    [
        [r[(0, 0)], r[(1, 0)], r[(2, 0)]],
        [r[(0, 1)], r[(1, 1)], r[(2, 1)]],
        [r[(0, 2)], r[(1, 2)], r[(2, 2)]],
    ]
}

/// `acc += X·ic` for `X = parent_from_child` ([`SpatialInertia::transformed`], then `add`),
/// scalar: `R·I·Rᵀ` as `Σ_k (R·I)_k R_kᵀ` over the six symmetric entries, the parallel-axis
/// shift written with `h = m·c` (no division by the mass).
#[inline(always)]
fn add_transformed(acc: &mut SpatialInertia, ic: &SpatialInertia, x: &Transform) {
    let [c0, c1, c2] = cols(&x.rot);
    let p = v3(&x.trans);
    let m = ic.mass;
    let hr = comb(&c0, ic.h.x, &c1, ic.h.y, &c2, ic.h.z);
    let i = &ic.inertia;
    let (ixx, ixy, ixz, iyy, iyz, izz) = (
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)],
    );
    // columns of R·I
    let u0 = comb(&c0, ixx, &c1, ixy, &c2, ixz);
    let u1 = comb(&c0, ixy, &c1, iyy, &c2, iyz);
    let u2 = comb(&c0, ixz, &c1, iyz, &c2, izz);
    let rr = |a: usize, b: usize| u0[a] * c0[b] + u1[a] * c1[b] + u2[a] * c2[b];
    let d = 2.0 * (hr[0] * p[0] + hr[1] * p[1] + hr[2] * p[2])
        + m * (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    let mp = [m * p[0], m * p[1], m * p[2]];
    let sh = |a: usize, b: usize| hr[a] * p[b] + p[a] * hr[b] + mp[a] * p[b];
    let xx = rr(0, 0) + d - sh(0, 0);
    let yy = rr(1, 1) + d - sh(1, 1);
    let zz = rr(2, 2) + d - sh(2, 2);
    let xy = rr(0, 1) - sh(0, 1);
    let xz = rr(0, 2) - sh(0, 2);
    let yz = rr(1, 2) - sh(1, 2);
    acc.mass += m;
    acc.h += Vector3::new(hr[0] + mp[0], hr[1] + mp[1], hr[2] + mp[2]);
    acc.inertia += Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz);
}

/// [`Transform::act_force`] on plain arrays: `(R·f_lin, R·f_ang + p × R·f_lin)`.
#[inline(always)]
fn act_force(x: &Transform, f: &(V3, V3)) -> (V3, V3) {
    let [c0, c1, c2] = cols(&x.rot);
    let p = v3(&x.trans);
    let (l, a) = f;
    let lin = comb(&c0, l[0], &c1, l[1], &c2, l[2]);
    let ra = comb(&c0, a[0], &c1, a[1], &c2, a[2]);
    let ang = [
        ra[0] + p[1] * lin[2] - p[2] * lin[1],
        ra[1] + p[2] * lin[0] - p[0] * lin[2],
        ra[2] + p[0] * lin[1] - p[1] * lin[0],
    ];
    (lin, ang)
}

/// The joint-space mass matrix `M(q)` by the composite-rigid-body algorithm (Featherstone), both
/// triangles filled, armature on the diagonal.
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
    update_local_poses(model, ws, q);
    let nb = model.nbodies();
    let bodies = &model.bodies[..nb];
    let ic = &mut ws.ic[..nb];
    let xp = &ws.xp[..nb];
    for (c, b) in ic.iter_mut().zip(bodies) {
        *c = b.inertia;
    }
    for i in (0..nb).rev() {
        if let Some(p) = bodies[i].parent {
            let child = ic[i];
            add_transformed(&mut ic[p], &child, &xp[i]);
        }
    }
    let ms = m.as_mut_slice();
    ms.fill(0.0);
    for i in 0..nb {
        let bi = &bodies[i];
        let f0 = inertia_times_s(&ic[i], bi, bi.multiplier);
        let ci = bi.coord;
        ms[ci * n + ci] += bi.multiplier * s_dot(bi, &f0);
        let mut f = (v3(&f0.lin), v3(&f0.ang));
        let mut j = i;
        while let Some(pj) = bodies[j].parent {
            f = act_force(&xp[j], &f);
            j = pj;
            let bj = &bodies[j];
            let ff = Force::new(Vector3::from(f.0), Vector3::from(f.1));
            let val = bj.multiplier * s_dot(bj, &ff);
            ms[ci * n + bj.coord] += val;
            ms[bj.coord * n + ci] += val;
        }
    }
    for (k, c) in model.coords.iter().enumerate() {
        if let Some(ia) = c.armature {
            m[(k, k)] += ia;
        }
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
        let vp = b.parent.map(|p| ws.v[p]).unwrap_or(Motion::ZERO);
        ws.v[i] = ws.xp[i]
            .inv_act_motion(&vp)
            .add(&b.subspace().scale(ws.qdb[i]));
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
