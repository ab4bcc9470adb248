//! Composite-rigid-body algorithm: the joint-space mass matrix; energies.

use super::{
    aligned_sin_cos, check_len, expand, update_local_poses, update_poses, velocity_step,
    AlignedPose, Workspace,
};
use crate::model::{AlignedBody, AxisKind, JointKind, Model};
use crate::spatial::{Force, JointRotation, Motion, SpatialInertia};
use nalgebra::{DMatrix, Matrix3, Vector3};

type V3 = [f64; 3];

#[inline(always)]
fn v3(v: &Vector3<f64>) -> V3 {
    [v.x, v.y, v.z]
}

/// `base + X·ic` for `X` the pose of a child's aligned frame in its parent's
/// ([`SpatialInertia::transformed`], then `add`): the joint rotation (planar for an aligned
/// axis), then the parallel-axis shift written with `h = m·c` (no division by the mass).
#[inline(always)]
fn add_transformed(base: &SpatialInertia, ic: &SpatialInertia, x: &AlignedPose) -> SpatialInertia {
    let p = &x.trans;
    let m = ic.mass;
    let hr = x.rot.apply(&v3(&ic.h));
    let rr = x.rot.conjugate_symmetric(&ic.inertia);
    let mp = [m * p[0], m * p[1], m * p[2]];
    // the shift δ_ab (2 h·p + m p·p) − (h_a p_b + p_a h_b + m p_a p_b) is, with g = h + m p / 2,
    // δ_ab 2 g·p − (g_a p_b + p_a g_b): a third fewer products; on the diagonal the `a` terms
    // cancel, 2 (g_b p_b + g_c p_c)
    let g = [
        hr[0] + 0.5 * mp[0],
        hr[1] + 0.5 * mp[1],
        hr[2] + 0.5 * mp[2],
    ];
    let gp = [g[0] * p[0], g[1] * p[1], g[2] * p[2]];
    let sh = |a: usize, b: usize| g[a] * p[b] + p[a] * g[b];
    let xx = rr[(0, 0)] + 2.0 * (gp[1] + gp[2]);
    let yy = rr[(1, 1)] + 2.0 * (gp[0] + gp[2]);
    let zz = rr[(2, 2)] + 2.0 * (gp[0] + gp[1]);
    let xy = rr[(0, 1)] - sh(0, 1);
    let xz = rr[(0, 2)] - sh(0, 2);
    let yz = rr[(1, 2)] - sh(1, 2);
    SpatialInertia {
        mass: base.mass + m,
        h: base.h + Vector3::new(hr[0] + mp[0], hr[1] + mp[1], hr[2] + mp[2]),
        // both inertias are symmetric: six sums, not nine
        inertia: {
            let b = &base.inertia;
            let (bxy, bxz, byz) = (b[(0, 1)] + xy, b[(0, 2)] + xz, b[(1, 2)] + yz);
            Matrix3::new(
                b[(0, 0)] + xx,
                bxy,
                bxz,
                bxy,
                b[(1, 1)] + yy,
                byz,
                bxz,
                byz,
                b[(2, 2)] + zz,
            )
        },
    }
}

/// The joint motion `S·x` of an aligned body as `(linear, angular)`.
#[inline(always)]
fn subspace(a: &AlignedBody, x: f64) -> (V3, V3) {
    let s = v3(&(a.axis * x));
    match a.kind {
        JointKind::Revolute => ([0.0; 3], s),
        JointKind::Prismatic => (s, [0.0; 3]),
    }
}

#[inline(always)]
fn dot3(a: &V3, b: &V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn cross3(a: &V3, b: &V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// One level of the CRBA's force pass: the columns of a subtree (body `i` and its descendants,
/// their forces in `i`'s frame) and where their entries in the parent's row go. `ONCE`: every
/// entry of `M` off the diagonal is reached at most once (no mimic follower shares a
/// coordinate), so it is stored, not added to.
struct Columns<'a, const ONCE: bool> {
    /// The subtree's bodies (for their coordinates) and their column forces.
    bodies: &'a [AlignedBody],
    forces: &'a mut [Force],
    /// `M` (column-major `n × n`) and the parent's coordinate.
    m: &'a mut [f64],
    n: usize,
    parent_coord: usize,
}

impl<const ONCE: bool> Columns<'_, ONCE> {
    /// `M[p, k] = M[k, p] += v_k` for the subtree's columns `k`.
    #[inline(always)]
    fn add(&mut self, k: usize, v: f64) {
        let (n, cp, ck) = (self.n, self.parent_coord, self.bodies[k].coord);
        if ONCE {
            self.m[ck * n + cp] = v;
            self.m[cp * n + ck] = v;
        } else {
            self.m[ck * n + cp] += v;
            self.m[cp * n + ck] += v;
        }
    }

    /// Carries every column force across the joint into the parent's frame,
    /// `(R·f_lin, R·f_ang + t × R·f_lin)` ([`Transform::act_force`](crate::spatial::Transform::act_force)
    /// with `rot` applying `R`), and adds its entry `S_p·f` of the parent `ap`'s row: one
    /// component of the moment for a revolute `S_p = ±e_k`. `rot` and the pairing are closures
    /// so that each kind of rotation and of parent axis gets its own loop, with no dispatch
    /// inside.
    #[inline(always)]
    fn carry(&mut self, rot: impl Fn(&V3) -> V3, t: &V3, ap: &AlignedBody) {
        let x = ap.multiplier;
        match (ap.kind, ap.axis_kind) {
            (JointKind::Revolute, AxisKind::X) => {
                let xa = x * ap.axis.x;
                self.carry_with(rot, t, |_, w| xa * w[0])
            }
            (JointKind::Revolute, AxisKind::Y) => {
                let xa = x * ap.axis.y;
                self.carry_with(rot, t, |_, w| xa * w[1])
            }
            (JointKind::Revolute, AxisKind::Z) => {
                let xa = x * ap.axis.z;
                self.carry_with(rot, t, |_, w| xa * w[2])
            }
            _ => {
                let sp = subspace(ap, x);
                self.carry_with(rot, t, |l, w| dot3(&sp.0, l) + dot3(&sp.1, w))
            }
        }
    }

    #[inline(always)]
    fn carry_with(&mut self, rot: impl Fn(&V3) -> V3, t: &V3, s_dot: impl Fn(&V3, &V3) -> f64) {
        for k in 0..self.forces.len() {
            let f = &self.forces[k];
            let lin = rot(&v3(&f.lin));
            let ra = rot(&v3(&f.ang));
            let tl = cross3(t, &lin);
            let ang = [ra[0] + tl[0], ra[1] + tl[1], ra[2] + tl[2]];
            let v = s_dot(&lin, &ang);
            self.forces[k] = Force::new(lin.into(), ang.into());
            self.add(k, v);
        }
    }

    /// The entries `S_p·(X f)` of a root parent's row, whose columns go no further: the
    /// parent's joint motion is carried into the child's frame once (`X⁻¹ S_p`, power being
    /// frame-independent) and paired with each force where it is.
    /// Returns `X⁻¹ S_p`.
    #[inline(always)]
    fn pair_with_root(&mut self, x: &AlignedPose, sp: &(V3, V3)) -> (V3, V3) {
        // X⁻¹ (v, ω) = (Rᵀ(v − t × ω), Rᵀ ω) (Transform::inv_act_motion)
        let tw = cross3(&x.trans, &sp.1);
        let lin = x
            .rot
            .apply_transpose(&[sp.0[0] - tw[0], sp.0[1] - tw[1], sp.0[2] - tw[2]]);
        let ang = x.rot.apply_transpose(&sp.1);
        for k in 0..self.forces.len() {
            let f = &self.forces[k];
            let v = dot3(&lin, &v3(&f.lin)) + dot3(&ang, &v3(&f.ang));
            self.add(k, v);
        }
        (lin, ang)
    }
}

/// The joint-space mass matrix `M(q)` by the composite-rigid-body algorithm (Featherstone,
/// *Rigid Body Dynamics Algorithms*, §6.2), both triangles filled, armature on the diagonal.
///
/// It runs in the zero-configuration-aligned body frames of `model/aligned.rs` (`M` does not
/// depend on the body frames): there every joint transform of an arm with axis-aligned joints is
/// a planar rotation.
///
/// One pass from the leaves to the root, as Pinocchio's `crba` is organised: at body `i`, whose
/// composite inertia `I_i^c` is complete (every child has added to it), column `i` is the force
/// `F_i = I_i^c S_i` (a column of `I_i^c` for `S_i = ±e_k`); then `I_i^c` is added to the parent's
/// and the forces of `i`'s whole subtree are carried into the parent's frame together, so that
/// the joint's rotation is dispatched once per body, not once per entry. The bodies are in
/// depth-first pre-order (`model/mod.rs`): a subtree is a contiguous range.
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
    let sc = &mut ws.sc[..nb];
    aligned_sin_cos(aligned, q, sc);
    // the composite inertia of a body with children (but a root's, see below) is in ic[i], a
    // leaf's is its own, read from the model
    let ic = &mut ws.ic[..nb];
    let forces = &mut ws.f[..nb];
    let ms = m.as_mut_slice();
    ms.fill(0.0);
    // a body per coordinate: each pair (ancestor, descendant) of coordinates is one pair of
    // bodies, met once in the pass
    if nb == n {
        force_pass::<true>(aligned, q, sc, ic, forces, ms);
    } else {
        force_pass::<false>(aligned, q, sc, ic, forces, ms);
    }
    for (k, c) in model.coords.iter().enumerate() {
        if let Some(ia) = c.armature {
            m[(k, k)] += ia;
        }
    }
}

/// The pass of [`mass_matrix`] over the bodies from the leaves up, into `ms` (`M` column-major,
/// zeroed).
#[inline(always)]
fn force_pass<const ONCE: bool>(
    aligned: &[AlignedBody],
    q: &[f64],
    sc: &[(f64, f64)],
    ic: &mut [SpatialInertia],
    forces: &mut [Force],
    ms: &mut [f64],
) {
    let n = q.len();
    for i in (0..aligned.len()).rev() {
        let ai = &aligned[i];
        let (head, tail) = ic.split_at_mut(i); // p < i
        let ici = if ai.parent.is_some() && ai.subtree_end > i + 1 {
            &tail[0]
        } else {
            &ai.inertia
        };
        let (f, diag) = inertia_times_axis(ici, ai, ai.multiplier);
        ms[ai.coord * n + ai.coord] += diag;
        let Some(p) = ai.parent else { continue };
        forces[i] = Force::new(f.0.into(), f.1.into());
        let x = AlignedPose::at(ai, ai.multiplier * q[ai.coord] + ai.offset, sc[i]);
        let sub = i..ai.subtree_end;
        let ap = &aligned[p];
        let mut cols = Columns::<ONCE> {
            bodies: &aligned[sub.clone()],
            forces: &mut forces[sub.clone()],
            m: &mut *ms,
            n,
            parent_coord: ap.coord,
        };
        if ap.parent.is_none() {
            // a root's composite inertia would only give its diagonal entry S_pᵀ I_p^c S_p: the
            // subtree's share is sᵀ I_i^c s with s = X⁻¹ S_p where the subtree is (the root's
            // own share comes at its turn), 50 products instead of the 90 of carrying the
            // whole inertia
            let s = cols.pair_with_root(&x, &subspace(ap, ap.multiplier));
            let s = Motion::new(s.0.into(), s.1.into());
            ms[ap.coord * n + ap.coord] += s.dot(&ici.mul_motion(&s));
            continue;
        }
        // the first of p's children to come (the last in order, whose subtree ends where p's
        // does) starts p's composite inertia from p's own
        let base = if sub.end == ap.subtree_end {
            &ap.inertia
        } else {
            &head[p]
        };
        head[p] = add_transformed(base, ici, &x);
        let t = &x.trans;
        match x.rot {
            JointRotation::Identity => cols.carry(|v| *v, t, ap),
            JointRotation::X { c, s } => cols.carry(|v| JointRotation::X { c, s }.apply(v), t, ap),
            JointRotation::Y { c, s } => cols.carry(|v| JointRotation::Y { c, s }.apply(v), t, ap),
            JointRotation::Z { c, s } => cols.carry(|v| JointRotation::Z { c, s }.apply(v), t, ap),
            JointRotation::General(_) => cols.carry(|v| x.rot.apply(v), t, ap),
        }
    }
}

/// `I·(S·x)` for an aligned body's joint axis `a`: `(a × h, I·a)·x` for a revolute joint,
/// `(m·a, h × a)·x` for a prismatic one, reading one column for `a = ±e_k`; and the diagonal
/// entry `(S·x)ᵀ I (S·x)`, for `a = ±e_k` the column's `k` entry times `a_k·x` (where the
/// column is read, not dispatched again on the axis).
#[inline(always)]
fn inertia_times_axis(i: &SpatialInertia, b: &AlignedBody, x: f64) -> ((V3, V3), f64) {
    let a = &b.axis;
    let h = &i.h;
    match b.kind {
        // for a = ±e_k, a_k·x is exact: the axis and the multiplier in one product per entry
        JointKind::Revolute => match b.axis_kind {
            AxisKind::X => {
                let ax = a.x * x;
                let w = v3(&(i.inertia.column(0) * ax));
                (([0.0, -ax * h.z, ax * h.y], w), ax * w[0])
            }
            AxisKind::Y => {
                let ay = a.y * x;
                let w = v3(&(i.inertia.column(1) * ay));
                (([ay * h.z, 0.0, -ay * h.x], w), ay * w[1])
            }
            AxisKind::Z => {
                let az = a.z * x;
                let w = v3(&(i.inertia.column(2) * az));
                (([-az * h.y, az * h.x, 0.0], w), az * w[2])
            }
            AxisKind::General => {
                let w = i.inertia * a * x;
                ((v3(&(a.cross(h) * x)), v3(&w)), x * a.dot(&w))
            }
        },
        JointKind::Prismatic => {
            let l = a * (i.mass * x);
            ((v3(&l), v3(&(h.cross(a) * x))), x * a.dot(&l))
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
