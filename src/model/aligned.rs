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
//! to `±e_k` is within 1e-12 only, so the model is not rounded: a URDF that writes π/2 with 11
//! digits (the UR5 of `robots/`) keeps a general axis where such errors add up.

use super::{AxisKind, Body, JointKind};
use crate::spatial::{SpatialInertia, Transform};
use nalgebra::{Matrix3, Vector3};

/// One body in its aligned frame (see the module documentation).
#[derive(Clone, Debug)]
pub(crate) struct AlignedBody {
    /// [`Body::parent`], [`Body::coord`], [`Body::multiplier`], [`Body::offset`] and
    /// [`Body::kind`], copied here so that the mass matrix reads one contiguous array.
    pub parent: Option<usize>,
    pub coord: usize,
    pub multiplier: f64,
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
}

/// The aligned frames of `bodies` (topological order, `parent < i`).
pub(crate) fn align(bodies: &[Body]) -> Vec<AlignedBody> {
    let mut out: Vec<AlignedBody> = Vec::with_capacity(bodies.len());
    for b in bodies {
        let c_parent = b
            .parent
            .map(|p| out[p].frame_from_body)
            .unwrap_or_else(Matrix3::identity);
        let frame_from_body = c_parent * b.parent_from_joint.rot;
        let (axis, axis_kind) = snap(&(frame_from_body * b.axis));
        out.push(AlignedBody {
            parent: b.parent,
            coord: b.coord,
            multiplier: b.multiplier,
            offset: b.offset,
            kind: b.kind,
            frame_from_body,
            axis,
            axis_kind,
            trans: c_parent * b.parent_from_joint.trans,
            inertia: b
                .inertia
                .transformed(&Transform::new(frame_from_body, Vector3::zeros())),
        });
    }
    out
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
    /// placements wrist 2's axis is 1e-11 off a coordinate axis, beyond the snap, and general.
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
                // the axis is the URDF axis carried into the base's axes at q = 0
                let carried = a.frame_from_body * b.axis;
                assert!((carried - a.axis).amax() < 1e-12, "{}", b.joint_name);
                let planar = a.axis_kind != AxisKind::General;
                let expected = match b.joint_name.as_str() {
                    n if n.starts_with("panda_joint") => true,
                    "wrist_2_joint" => false,
                    n if n.starts_with("panda_finger") => false, // the hand is turned by π/4
                    _ => true,
                };
                assert_eq!(planar, expected, "{}: {:?}", b.joint_name, a.axis_kind);
            }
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
