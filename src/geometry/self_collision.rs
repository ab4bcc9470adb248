//! Self-collision of the robot: which pairs of collision shapes on different, non-adjacent
//! bodies intersect at a configuration (what `excite` keeps its trajectories free of).
//!
//! Bodies joined by a joint (a body and its parent, the first bodies and the fixed base) touch by
//! design at the joint and are excepted, as MoveIt's adjacency rule does. A bounding-sphere test
//! in the world frame discards the far pairs before parry's exact test (GJK on convex shapes).

use super::RobotGeometry;
use crate::dynamics::Workspace;
use crate::model::Model;
use crate::spatial::Transform;
use nalgebra::{UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};

/// Two shapes that may collide: `(body, shape index)` each, `body = None` for the fixed base.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShapePair {
    /// First shape: its body (`None`: the base) and index in that body's shapes.
    pub a: (Option<usize>, usize),
    /// Second shape.
    pub b: (Option<usize>, usize),
}

/// The self-collision checker of one robot: the shape pairs to test and their bounding spheres.
#[derive(Clone, Debug)]
pub struct SelfCollision {
    pairs: Vec<ShapePair>,
    /// Per pair, each shape's bounding sphere in parry's frame of the shape: `(centre, radius)`.
    spheres: Vec<[(Vector3<f64>, f64); 2]>,
}

fn to_pose(t: &Transform) -> Pose {
    let rot = nalgebra::Rotation3::from_matrix_unchecked(t.rot);
    let q = UnitQuaternion::from_rotation_matrix(&rot);
    Pose::from_parts(
        Vector::new(t.trans.x, t.trans.y, t.trans.z),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

impl SelfCollision {
    /// Every pair of shapes on two different bodies (the base counting as one) that are not
    /// joined by a joint.
    pub fn new(model: &Model, geometry: &RobotGeometry) -> SelfCollision {
        let mut owners: Vec<(Option<usize>, usize)> = (0..geometry.base().shapes().len())
            .map(|s| (None, s))
            .collect();
        for (b, g) in geometry.bodies().iter().enumerate() {
            owners.extend((0..g.shapes().len()).map(|s| (Some(b), s)));
        }
        let parent = |b: Option<usize>| b.and_then(|i| model.bodies[i].parent);
        let adjacent = |x: Option<usize>, y: Option<usize>| {
            x == y || (x.is_some() && parent(x) == y) || (y.is_some() && parent(y) == x)
        };
        let sphere = |(body, s): (Option<usize>, usize)| {
            let shape = match body {
                Some(b) => &geometry.body(b).shapes()[s],
                None => &geometry.base().shapes()[s],
            };
            let bs = shape.parry_shape().0.compute_local_bounding_sphere();
            (
                Vector3::new(bs.center.x, bs.center.y, bs.center.z),
                bs.radius,
            )
        };
        let (mut pairs, mut spheres) = (Vec::new(), Vec::new());
        for (i, &a) in owners.iter().enumerate() {
            for &b in &owners[i + 1..] {
                if !adjacent(a.0, b.0) {
                    pairs.push(ShapePair { a, b });
                    spheres.push([sphere(a), sphere(b)]);
                }
            }
        }
        SelfCollision { pairs, spheres }
    }

    /// The pairs tested.
    pub fn pairs(&self) -> &[ShapePair] {
        &self.pairs
    }

    /// The pairs that intersect at the poses in `ws` (after
    /// [`crate::dynamics::forward_kinematics`]), appended to `hits` (cleared first).
    pub fn colliding(&self, geometry: &RobotGeometry, ws: &Workspace, hits: &mut Vec<ShapePair>) {
        hits.clear();
        let world = |(body, s): (Option<usize>, usize)| {
            let (shape, body_pose) = match body {
                Some(b) => (&geometry.body(b).shapes()[s], *ws.world_from_body(b)),
                None => (&geometry.base().shapes()[s], Transform::IDENTITY),
            };
            let (g, pose) = shape.parry_shape();
            (g, body_pose.compose(&pose))
        };
        for (pair, [(ca, ra), (cb, rb)]) in self.pairs.iter().zip(&self.spheres) {
            let (ga, pa) = world(pair.a);
            let (gb, pb) = world(pair.b);
            if (pa.act_point(ca) - pb.act_point(cb)).norm() > ra + rb {
                continue;
            }
            let hit = parry3d_f64::query::intersection_test(
                &to_pose(&pa),
                ga.as_ref(),
                &to_pose(&pb),
                gb.as_ref(),
            )
            .map(|r| r.intersecting)
            // a pair parry has no test for counts as touching: the trajectory must avoid it
            .unwrap_or(true);
            if hit {
                hits.push(*pair);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::forward_kinematics;
    use crate::geometry::GeometryOptions;

    /// The UR5 (cylinders): stretched out at q = 0 nothing touches; with the elbow folded to
    /// 3 rad the forearm's tip comes back within 4 cm of the shoulder's axis and meets the
    /// shoulder link (not adjacent to it); the upper arm and forearm, adjacent, never count.
    #[test]
    fn ur5_folded_elbow_meets_the_shoulder_and_stretched_arm_is_free() {
        let model = Model::from_urdf_file("robots/ur5.urdf", &Default::default()).unwrap();
        let geo = RobotGeometry::build(&model, &GeometryOptions::default()).unwrap();
        let checker = SelfCollision::new(&model, &geo);
        let link = |(b, s): (Option<usize>, usize)| match b {
            Some(b) => geo.body(b).shapes()[s].link().to_string(),
            None => geo.base().shapes()[s].link().to_string(),
        };
        for p in checker.pairs() {
            let names = [link(p.a), link(p.b)];
            assert!(
                !(names.contains(&"upper_arm_link".to_string())
                    && names.contains(&"forearm_link".to_string())),
                "adjacent pair tested: {names:?}"
            );
        }
        let mut ws = Workspace::new(&model);
        let mut hits = Vec::new();
        forward_kinematics(&model, &mut ws, &[0.0; 6]);
        checker.colliding(&geo, &ws, &mut hits);
        assert!(hits.is_empty(), "{hits:?}");
        forward_kinematics(&model, &mut ws, &[0.0, 0.0, 3.0, 0.0, 0.0, 0.0]);
        checker.colliding(&geo, &ws, &mut hits);
        let names: Vec<[String; 2]> = hits.iter().map(|p| [link(p.a), link(p.b)]).collect();
        assert!(
            names.iter().any(|n| n.contains(&"forearm_link".to_string())
                && n.contains(&"shoulder_link".to_string())),
            "{names:?}"
        );
    }
}
