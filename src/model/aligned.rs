//! Zero-configuration-aligned body frames: the kinematic tree re-parametrised for the joint-space
//! algorithms (the mass matrix), whose results do not depend on the body frames.
//!
//! Body `i`'s aligned frame `F_i` has the origin of its URDF frame `B_i` and the axes its parent's
//! aligned frame has at `q = 0`: `v^{F_i} = C_i·v^{B_i}` with `C_i = C_p·R_i`, `R_i` the rotation
//! of the joint placement (`parent_from_joint`) and `C = 1` for the base. The pose of `F_i` in
//! `F_p` is then the joint motion alone, `(Rot(a_i, q), C_p·t_i)` with `a_i = C_i·u_i` the joint
//! axis: the constant rotation of every joint placement has gone into the frames.
//!
//! Arms whose joint axes all lie along the base axes at `q = 0` (the Panda and most industrial
//! arms, whose placements are quarter turns) get `a_i = ±e_k` at every joint. Each
//! joint transform is then a planar rotation: 4 products per 3-vector instead of 9, and a
//! symmetric 3×3 conjugated in a dozen. Other arms get general axes and lose nothing. The snap
//! to `±e_k` is within 1e-12 only, so the model is not rounded.
//!
//! A URDF that writes π/2 with 11 digits (the UR5's: two placements `Ry(1.57079632679)` before
//! wrist 2) leaves a joint axis 1e-11 off `±e_k`, turned about its parent's axis. Such a parent
//! takes its aligned frame at joint angle `β` instead of 0 (`β` ~1e-11, added to its
//! [`AlignedBody::offset`]): its pose in its own parent is then `Rot(a_p, q + β)`, still planar,
//! and in the frame so turned the child's axis is `±e_k` to rounding. Nothing is rounded: the
//! turn is exact, and only the sum `q + β` and the turned frames' products round (1e-16).

use super::{AxisKind, Body, JointKind};
use crate::spatial::{SpatialInertia, Transform};
use nalgebra::{Matrix3, Vector3};

/// One body in its aligned frame (see the module documentation).
#[derive(Clone, Debug)]
pub(crate) struct AlignedBody {
    /// [`Body::parent`], [`Body::coord`], [`Body::multiplier`] and [`Body::kind`], copied here so
    /// that the mass matrix reads one contiguous array.
    pub parent: Option<usize>,
    pub coord: usize,
    pub multiplier: f64,
    /// [`Body::offset`] plus the joint angle `β` at which this frame is taken (0 but for the
    /// parent of a nearly aligned axis, see the module documentation): the frame's joint angle
    /// is `multiplier·q[coord] + offset`.
    pub offset: f64,
    pub kind: JointKind,
    /// `C_i`: the aligned frame's coordinates from the URDF body frame's.
    pub frame_from_body: Matrix3<f64>,
    /// Joint axis `a_i` in `F_i` (and in `F_p`: the joint rotation leaves it fixed), snapped to
    /// `±e_k` when within 1e-12 of it.
    pub axis: Vector3<f64>,
    /// Classification of `axis`.
    pub axis_kind: AxisKind,
    /// Origin of `F_i` in `F_p` at `q = 0`.
    pub trans: Vector3<f64>,
    /// The body's inertia about its origin in `F_i` axes.
    pub inertia: SpatialInertia,
    /// One past the last body of this body's subtree: the bodies are in depth-first pre-order
    /// (parent < child), so the subtree is `i..subtree_end`.
    pub subtree_end: usize,
}

/// The aligned frames of `bodies` (topological order, `parent < i`).
pub(crate) fn align(bodies: &[Body]) -> Vec<AlignedBody> {
    let plain = align_at(bodies, &vec![0.0; bodies.len()]);
    let turns = zero_turns(bodies, &plain);
    if turns.iter().all(|&b| b == 0.0) {
        return plain;
    }
    let turned = align_at(bodies, &turns);
    let general = |a: &[AlignedBody]| {
        a.iter()
            .filter(|b| b.axis_kind == AxisKind::General)
            .count()
    };
    if general(&turned) < general(&plain) {
        turned
    } else {
        plain
    }
}

/// The aligned frames with body `i`'s taken at joint angle `turns[i]`: `C_i = Rot(a_i, β)ᵀ·C_p·R_i`
/// for a revolute joint (its axis `a_i` is the same in both), so that its pose in its parent's
/// aligned frame is `Rot(a_i, q + β)`.
fn align_at(bodies: &[Body], turns: &[f64]) -> Vec<AlignedBody> {
    let mut out: Vec<AlignedBody> = Vec::with_capacity(bodies.len());
    for (b, &beta) in bodies.iter().zip(turns) {
        let c_parent = b
            .parent
            .map(|p| out[p].frame_from_body)
            .unwrap_or_else(Matrix3::identity);
        let mut frame_from_body = c_parent * b.parent_from_joint.rot;
        let (axis, axis_kind) = snap(&(frame_from_body * b.axis));
        if beta != 0.0 {
            frame_from_body = Transform::rotation_about(&axis, beta).transpose() * frame_from_body;
        }
        out.push(AlignedBody {
            parent: b.parent,
            coord: b.coord,
            multiplier: b.multiplier,
            offset: b.offset + beta,
            kind: b.kind,
            frame_from_body,
            axis,
            axis_kind,
            trans: c_parent * b.parent_from_joint.trans,
            inertia: b
                .inertia
                .transformed(&Transform::new(frame_from_body, Vector3::zeros())),
            subtree_end: out.len() + 1,
        });
    }
    for i in (0..out.len()).rev() {
        if let Some(p) = out[i].parent {
            out[p].subtree_end = out[p].subtree_end.max(out[i].subtree_end);
        }
    }
    out
}

/// Per body, the joint angle `β` at which to take its aligned frame (see the module
/// documentation): nonzero for a revolute body with a coordinate axis `a_p` one of whose
/// children has a general axis within 1e-9 of a coordinate axis `±e_k ⊥ a_p`, off it by a turn
/// about `a_p` alone, `β` that turn, and only where every other axis-aligned joint below it
/// lies along `a_p` (which the turn leaves alone).
fn zero_turns(bodies: &[Body], plain: &[AlignedBody]) -> Vec<f64> {
    const NEAR: f64 = 1e-9;
    let mut turns = vec![0.0; bodies.len()];
    for (i, c) in plain.iter().enumerate() {
        let Some(p) = c.parent else { continue };
        let ap = &plain[p];
        if c.axis_kind != AxisKind::General
            || ap.kind != JointKind::Revolute
            || ap.axis_kind == AxisKind::General
            || turns[p] != 0.0
        {
            continue;
        }
        let a = &c.axis;
        // the axis split along a_p and in the plane of the turn
        let along = a.dot(&ap.axis);
        let across = a - ap.axis * along;
        let Some(k) = (0..3).max_by(|&x, &y| across[x].abs().total_cmp(&across[y].abs())) else {
            continue;
        };
        let target = Vector3::ith(k, across[k].signum());
        if along.abs() >= 1e-12 || (a - target).amax() >= NEAR {
            continue;
        }
        // the turn about a_p that takes the target onto the axis: sin β = a_p · (e × a)
        let beta = ap.axis.dot(&target.cross(a)).atan2(target.dot(a));
        let below = |j: usize| {
            let mut b = bodies[j].parent;
            while let Some(x) = b {
                if x == p {
                    return true;
                }
                b = bodies[x].parent;
            }
            false
        };
        let others_along = (p + 1..bodies.len())
            .filter(|&j| j != i && below(j))
            .all(|j| {
                plain[j].axis_kind == AxisKind::General
                    || plain[j].axis.cross(&ap.axis).amax() < 1e-12
            });
        if others_along {
            turns[p] = beta;
        }
    }
    turns
}

/// `(±e_k, k)` for a unit vector within 1e-12 of a coordinate axis, else the vector and
/// `General`.
pub(super) fn snap(a: &Vector3<f64>) -> (Vector3<f64>, AxisKind) {
    const EPS: f64 = 1e-12;
    for (k, kind) in [AxisKind::X, AxisKind::Y, AxisKind::Z]
        .into_iter()
        .enumerate()
    {
        let off_axis = (0..3).filter(|&j| j != k).all(|j| a[j].abs() < EPS);
        if off_axis && (a[k].abs() - 1.0).abs() < EPS {
            let mut e = Vector3::zeros();
            e[k] = a[k].signum();
            return (e, kind);
        }
    }
    (*a, AxisKind::General)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{BuildOptions, Model};

    /// The Panda's placements are quarter turns written to full precision: in aligned frames
    /// every arm joint's axis is a coordinate axis, and the mass matrix takes its planar path at
    /// each. The UR5 of `robots/` writes π/2 as 1.57079632679 (5e-12 short): after two such
    /// placements wrist 2's axis is 1e-11 off a coordinate axis, beyond the snap, turned about
    /// wrist 1's axis; wrist 1's frame is taken at that turn, and wrist 2's axis is `−e_z`.
    #[test]
    fn quarter_turn_placements_give_coordinate_axes() {
        let root = env!("CARGO_MANIFEST_DIR");
        let load = |file: &str| {
            Model::from_urdf_file(&format!("{root}/{file}"), &BuildOptions::default()).unwrap()
        };
        let panda = load("tests/fixtures/reference/urdf/panda.urdf");
        let ur5 = load("robots/ur5.urdf");
        for model in [&panda, &ur5] {
            for (b, a) in model.bodies().iter().zip(&model.aligned) {
                // the axis is the URDF axis carried into the aligned frame
                let carried = a.frame_from_body * b.axis;
                assert!((carried - a.axis).amax() < 1e-12, "{}", b.joint_name);
                let planar = a.axis_kind != AxisKind::General;
                let expected = match b.joint_name.as_str() {
                    n if n.starts_with("panda_joint") => true,
                    n if n.starts_with("panda_finger") => false, // the hand is turned by π/4
                    _ => true,
                };
                assert_eq!(planar, expected, "{}: {:?}", b.joint_name, a.axis_kind);
            }
        }
    }

    /// Wrist 1's frame taken at its turn changes `M` and the frame Jacobian by rounding only:
    /// against the frames without the turn (wrist 2 general), within 1e-14 of their largest
    /// entries at states over the joint ranges.
    #[test]
    fn the_turned_frame_changes_nothing_but_rounding() {
        use crate::dynamics::{frame_jacobian, mass_matrix, Workspace};
        let root = env!("CARGO_MANIFEST_DIR");
        let turned =
            Model::from_urdf_file(&format!("{root}/robots/ur5.urdf"), &BuildOptions::default())
                .unwrap();
        let w1 = turned
            .bodies
            .iter()
            .position(|b| b.joint_name == "wrist_1_joint")
            .unwrap();
        assert!(turned.aligned[w1].offset.abs() > 1e-12 && turned.aligned[w1].offset.abs() < 1e-10);
        let mut plain = turned.clone();
        plain.aligned = align_at(&plain.bodies, &vec![0.0; plain.bodies.len()]);
        assert_eq!(plain.aligned[w1 + 1].axis_kind, AxisKind::General);
        let n = turned.dof();
        let frame = turned.default_frame();
        let mut ws = Workspace::new(&turned);
        for k in 0..20 {
            let q: Vec<f64> = (0..n)
                .map(|i| 3.0 * (1.3 * (k * n + i) as f64).sin())
                .collect();
            let mut ma = nalgebra::DMatrix::zeros(n, n);
            let mut mb = ma.clone();
            mass_matrix(&turned, &mut ws, &q, &mut ma);
            mass_matrix(&plain, &mut ws, &q, &mut mb);
            assert!((&ma - &mb).amax() <= 1e-14 * mb.amax(), "M at {q:?}");
            let mut ja = nalgebra::DMatrix::zeros(6, n);
            let mut jb = ja.clone();
            let pa = frame_jacobian(&turned, &mut ws, &q, frame, &mut ja);
            let pb = frame_jacobian(&plain, &mut ws, &q, frame, &mut jb);
            assert!((&ja - &jb).amax() <= 1e-14 * jb.amax(), "J at {q:?}");
            assert!((pa.rot - pb.rot).amax() <= 1e-14 && (pa.trans - pb.trans).amax() <= 1e-14);
        }
    }

    #[test]
    fn snaps_only_coordinate_axes() {
        assert_eq!(
            snap(&Vector3::new(6e-17, -1.0, 0.0)),
            (Vector3::new(0.0, -1.0, 0.0), AxisKind::Y)
        );
        let tilted = Vector3::new(0.6, 0.8, 0.0);
        assert_eq!(snap(&tilted), (tilted, AxisKind::General));
        assert_eq!(snap(&Vector3::new(0.0, 0.0, 1.0)).1, AxisKind::Z);
    }
}
