//! Composite-rigid-body algorithm: the joint-space mass matrix; energies.

use super::{
    check_len, expand, inertia_times_s, s_dot, update_local_poses, update_poses, Workspace,
};
use crate::model::Model;
use crate::spatial::Motion;
use nalgebra::DMatrix;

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
    for (i, b) in model.bodies.iter().enumerate() {
        ws.ic[i] = b.inertia;
    }
    for i in (0..model.nbodies()).rev() {
        if let Some(p) = model.bodies[i].parent {
            let moved = ws.ic[i].transformed(&ws.xp[i]);
            ws.ic[p] = ws.ic[p].add(&moved);
        }
    }
    let ms = m.as_mut_slice();
    ms.fill(0.0);
    for i in 0..model.nbodies() {
        let bi = &model.bodies[i];
        let mut f = inertia_times_s(&ws.ic[i], bi, bi.multiplier);
        let ci = bi.coord;
        ms[ci * n + ci] += bi.multiplier * s_dot(bi, &f);
        let mut j = i;
        while let Some(pj) = model.bodies[j].parent {
            f = ws.xp[j].act_force(&f);
            j = pj;
            let bj = &model.bodies[j];
            let val = bj.multiplier * s_dot(bj, &f);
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
