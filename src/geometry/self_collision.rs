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
        for (pair, [(ca, ra), (cb, rb)]) in self.pairs.iter().zip(&self.spheres) {
            let ((ga, pa), (gb, pb)) = (world(geometry, ws, pair.a), world(geometry, ws, pair.b));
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

    /// How far the pairs at the poses in `ws` fall short of the clearance `margin` (m): the sum
    /// over pairs of `max(0, margin − d)`, `d` the signed distance (negative when the shapes
    /// overlap: parry's penetration depth). Zero when every pair is `margin` apart; it grows
    /// continuously as shapes approach and overlap, so a search can slide along the boundary
    /// (a pair parry has no query for counts as touching: `margin`). Pairs that overlap are
    /// appended to `hits` (cleared first), as [`SelfCollision::colliding`] would.
    pub fn shortfall(
        &self,
        geometry: &RobotGeometry,
        ws: &Workspace,
        margin: f64,
        hits: &mut Vec<ShapePair>,
    ) -> f64 {
        hits.clear();
        let mut total = 0.0;
        for (pair, [(ca, ra), (cb, rb)]) in self.pairs.iter().zip(&self.spheres) {
            let ((ga, pa), (gb, pb)) = (world(geometry, ws, pair.a), world(geometry, ws, pair.b));
            if (pa.act_point(ca) - pb.act_point(cb)).norm() > ra + rb + margin {
                continue;
            }
            let d = match parry3d_f64::query::contact(
                &to_pose(&pa),
                ga.as_ref(),
                &to_pose(&pb),
                gb.as_ref(),
                margin,
            ) {
                Ok(Some(c)) => c.dist,
                Ok(None) => margin,
                Err(_) => 0.0,
            };
            if d <= 0.0 {
                hits.push(*pair);
            }
            total += (margin - d).max(0.0);
        }
        total
    }
}

/// A shape of a pair and its pose in the world frame at the poses in `ws`.
fn world<'g>(
    geometry: &'g RobotGeometry,
    ws: &Workspace,
    (body, s): (Option<usize>, usize),
) -> (&'g parry3d_f64::shape::SharedShape, Transform) {
    let (shape, body_pose) = match body {
        Some(b) => (&geometry.body(b).shapes()[s], *ws.world_from_body(b)),
        None => (&geometry.base().shapes()[s], Transform::IDENTITY),
    };
    let (g, pose) = shape.parry_shape();
    (g, body_pose.compose(&pose))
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

    /// The clearance shortfall of the UR5 stretched out is the sum of `margin − distance` over
    /// the pairs closer than the margin (parry's distance query), grows without a jump as the
    /// elbow folds towards the shoulder (each step of 0.02 rad changes it by less than 5 cm), is
    /// above the margin once shapes overlap (negative distance), and names the same overlapping
    /// pairs as [`SelfCollision::colliding`].
    #[test]
    fn ur5_shortfall_grows_continuously_into_the_overlap() {
        let model = Model::from_urdf_file("robots/ur5.urdf", &Default::default()).unwrap();
        let geo = RobotGeometry::build(&model, &GeometryOptions::default()).unwrap();
        let checker = SelfCollision::new(&model, &geo);
        let mut ws = Workspace::new(&model);
        let (mut hits, mut reference) = (Vec::new(), Vec::new());
        let margin = 0.01;
        // separated shapes: the sum of margin − parry's distance over the pairs closer than it
        let by_distance = |ws: &Workspace| -> f64 {
            checker
                .pairs()
                .iter()
                .map(|p| {
                    let ((ga, pa), (gb, pb)) = (world(&geo, ws, p.a), world(&geo, ws, p.b));
                    let d = parry3d_f64::query::distance(
                        &to_pose(&pa),
                        ga.as_ref(),
                        &to_pose(&pb),
                        gb.as_ref(),
                    )
                    .unwrap()
                    .distance;
                    (margin - d).max(0.0)
                })
                .sum()
        };
        forward_kinematics(&model, &mut ws, &[0.0; 6]);
        let stretched = checker.shortfall(&geo, &ws, margin, &mut hits);
        assert!(hits.is_empty() && stretched < margin, "{stretched}");
        assert!((stretched - by_distance(&ws)).abs() < 1e-9, "{stretched}");
        let mut last = 0.0;
        let mut overlapped = false;
        for k in 0..=50 {
            let elbow = 2.0 + 0.02 * k as f64;
            forward_kinematics(&model, &mut ws, &[0.0, 0.0, elbow, 0.0, 0.0, 0.0]);
            let s = checker.shortfall(&geo, &ws, margin, &mut hits);
            checker.colliding(&geo, &ws, &mut reference);
            assert_eq!(hits, reference, "elbow {elbow}");
            // the forearm's tip (0.4 m out) moves 8 mm per step: a few pairs' worth of that
            assert!(
                k == 0 || (s - last).abs() < 0.05,
                "elbow {elbow}: {last} -> {s}"
            );
            if !hits.is_empty() {
                assert!(s > margin, "elbow {elbow}: overlap but shortfall {s}");
                overlapped = true;
            }
            last = s;
        }
        assert!(overlapped, "the elbow sweep to 3 rad reaches the shoulder");
    }
}
