//! Whether a contact could physically have been made: the visibility (occlusion) test of a
//! candidate point force.
//!
//! A point force `f` on the robot at `p`, pushing into the surface (`f·n < 0`), comes from an
//! object on the side of `−f`: the object reaches `p` from there, so the ray from `p` along
//! `−f̂` must leave the robot without passing through another link's collision shape (nor
//! through the link's own, away from `p`). The torques alone cannot tell apart two points on
//! the same line of action when the line crosses the axis of the joint between their links
//! (that joint carries nothing); but then one of the two lies *behind* the other along the push,
//! and the object pushing it would have had to go through the other link: that explanation is
//! physically impossible, the other is not.
//!
//! Sources: the Contact Particle Filter (Manuelli & Tedrake, *Localizing External Contact Using
//! Proprioceptive Sensors: The Contact Particle Filter*, IROS 2016) constrains a candidate only
//! by the friction cone (`f` pushing into the surface, `‖f_t‖ ≤ μ f_n`); this adds the
//! geometric condition that the pushing object can be where the cone says it is. In the phases
//! of Haddadin, De Luca & Albu-Schäffer (*Robot Collisions: A Survey on Detection, Isolation,
//! and Identification*, IEEE T-RO 2017) it belongs to isolation: it decides between links the
//! residual cannot separate.
//!
//! The test casts a few rays: the central one along `−f̂` and [`CONE_RAYS`] around it at
//! [`VisibilityConfig::cone_half_angle`] (the fitted force's direction is uncertain), each from
//! [`VisibilityConfig::offset`] off the point (the link's own surface at `p` excluded) to
//! [`VisibilityConfig::reach`] (a link farther along the ray does not forbid the contact: a
//! small object can be wedged in between). A ray is blocked when it *enters* a shape, from
//! outside: collision shapes are envelopes that overlap at the joints, and a point inside a
//! neighbour's envelope is not proof that nothing touches it (with solid shapes, on the Panda,
//! true pushes of links 6 and 7 drawn there were set aside and the link lost). The point is
//! occluded only when **every** ray is blocked: a pusher has no way in. A free ray ends the test, so a
//! visible point costs about one ray cast (parry's BVH culls the shapes the ray misses).

use crate::dynamics::Workspace;
use crate::geometry::{RobotGeometry, Shape};
use crate::model::Model;
use nalgebra::Vector3;

/// Rays around the central one.
pub const CONE_RAYS: usize = 4;

/// Prior penalty (χ² units, scaled as the children's penalties by the best fit's reduced χ²)
/// of a sample found occluded: large against the children's 9.2, so that an occluded point
/// loses to any reachable one that explains the torques about as well, yet finite, so that
/// when every explanation is occluded (geometry that does not match the robot) the best one
/// is still reported.
pub const OCCLUDED_PENALTY: f64 = 100.0;

/// Radius (m) about an occluded sample within which the samples of its surface are set aside
/// with it: the shadow of a link is centimetres wide, the samples 6 mm apart.
pub const EXCLUSION_RADIUS: f64 = 0.015;

/// Most tests of a new estimate per tick (each occluded one is set aside and the filter
/// stepped again).
pub const MAX_ROUNDS: usize = 3;

/// An estimate within [`RECHECK_DISTANCE`] of the last one found visible, its force within
/// `acos(`[`RECHECK_COS`]`)`, is not tested again for this long (s): the links move little in
/// 20 ms, and the test costs a few ray casts.
pub const RECHECK_S: f64 = 0.02;

/// See [`RECHECK_S`] (m).
pub const RECHECK_DISTANCE: f64 = 0.005;

/// See [`RECHECK_S`] (cos 5°).
pub const RECHECK_COS: f64 = 0.996;

/// Settings of the visibility test.
#[derive(Clone, Copy, Debug)]
pub struct VisibilityConfig {
    /// Length of each ray from the point (m): a link farther than this along the push does not
    /// forbid the contact (a small object can be wedged in between).
    pub reach: f64,
    /// Half angle of the cone of rays about `−f̂` (rad).
    pub cone_half_angle: f64,
    /// Where the rays start, off the point along each ray (m): the link's own surface at the
    /// point is not an obstacle.
    pub offset: f64,
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        Self {
            reach: 0.3,
            cone_half_angle: 10f64.to_radians(),
            offset: 2e-3,
        }
    }
}

/// The robot's collision shapes as obstacles to a pushing object. Built once; no allocation
/// per query.
#[derive(Clone, Debug)]
pub struct Visibility {
    /// Per moving body (index into [`Model::bodies`]), its shapes (body frame).
    bodies: Vec<Vec<Shape>>,
    /// Links fixed to the world (root frame).
    base: Vec<Shape>,
    cfg: VisibilityConfig,
}

impl Visibility {
    /// The obstacles of `model` from its collision geometry `geo`.
    pub fn new(model: &Model, geo: &RobotGeometry, cfg: VisibilityConfig) -> Self {
        Self {
            bodies: (0..model.nbodies())
                .map(|b| geo.body(b).shapes().to_vec())
                .collect(),
            base: geo.base().shapes().to_vec(),
            cfg,
        }
    }

    /// The settings.
    pub fn config(&self) -> &VisibilityConfig {
        &self.cfg
    }

    /// Whether the segment `from + t·dir`, `0 ≤ t ≤ len` (world, `dir` unit), enters any shape
    /// of the robot at the poses of `ws` (after forward kinematics): from outside it, so that
    /// a point inside a neighbour's collision envelope (they overlap at the joints) is not
    /// occluded by that envelope.
    pub fn segment_blocked(
        &self,
        ws: &Workspace,
        from: &Vector3<f64>,
        dir: &Vector3<f64>,
        len: f64,
    ) -> bool {
        for (b, shapes) in self.bodies.iter().enumerate() {
            if shapes.is_empty() {
                continue;
            }
            let x = ws.world_from_body(b);
            let o = x.rot.tr_mul(&(from - x.trans));
            let d = x.rot.tr_mul(dir);
            if shapes.iter().any(|s| s.ray_enters(&o, &d, len)) {
                return true;
            }
        }
        self.base.iter().any(|s| s.ray_enters(from, dir, len))
    }

    /// Whether no object could push at `p` (world) with the force `f` (world, on the robot):
    /// every ray of the cone about `−f̂` is blocked within [`VisibilityConfig::reach`]. A zero
    /// force is never occluded (nothing to test).
    pub fn occluded(&self, ws: &Workspace, p: &Vector3<f64>, f: &Vector3<f64>) -> bool {
        let norm = f.norm();
        if norm.is_nan() || norm <= 0.0 || !norm.is_finite() {
            return false;
        }
        let d0 = -f / norm;
        let len = self.cfg.reach - self.cfg.offset;
        if len <= 0.0 {
            return false;
        }
        let ray_free = |d: &Vector3<f64>| {
            let from = p + d * self.cfg.offset;
            !self.segment_blocked(ws, &from, d, len)
        };
        if ray_free(&d0) {
            return false;
        }
        // two unit vectors across the central ray
        let a = if d0.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let t1 = d0.cross(&a).normalize();
        let t2 = d0.cross(&t1);
        let (s, c) = self.cfg.cone_half_angle.sin_cos();
        for k in 0..CONE_RAYS {
            let phi = std::f64::consts::TAU * k as f64 / CONE_RAYS as f64;
            let d = d0 * c + (t1 * phi.cos() + t2 * phi.sin()) * s;
            if ray_free(&d) {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::surface::{robot_surfaces, DEFAULT_MAX_SAMPLES, DEFAULT_SPACING};
    use crate::contact::thresholds::Thresholds;
    use crate::contact::{point_force_torques, ContactConfig, ContactPipeline};
    use crate::dynamics::forward_kinematics;
    use crate::geometry::GeometryOptions;
    use crate::model::BuildOptions;

    fn inertial() -> &'static str {
        r#"<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>"#
    }

    fn joint(name: &str, parent: &str, child: &str, xyz: &str, axis: &str) -> String {
        format!(
            r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>"#
        )
    }

    /// A two-box arm: link `a`, a 0.4 × 0.1 × 0.1 m box along x from its joint, carried by
    /// `joints` revolute joints (links without geometry in between: z, y, y, x, y, z axes with
    /// offsets, so that six of them fix the whole wrench), and link `b`, a 0.1 m cube 0.15 m
    /// above `a`'s top face, on a joint about y at x = 0.3 of `a`.
    fn two_box_arm(joints: usize) -> (Model, RobotGeometry) {
        let spec = [
            ("0 0 0.1", "0 0 1"),
            ("0 0 0.1", "0 1 0"),
            ("0 0 0.3", "0 1 0"),
            ("0.1 0 0", "1 0 0"),
            ("0.1 0 0", "0 1 0"),
            ("0.05 0 0", "0 0 1"),
        ];
        let mut urdf = String::from(r#"<robot name="two_box"><link name="base"/>"#);
        let mut parent = "base".to_string();
        for (k, (xyz, axis)) in spec.iter().take(joints).enumerate() {
            let child = if k + 1 == joints {
                "a".to_string()
            } else {
                format!("l{k}")
            };
            if k + 1 < joints {
                urdf += &format!(r#"<link name="{child}">{}</link>"#, inertial());
            }
            urdf += &joint(&format!("j{k}"), &parent, &child, xyz, axis);
            parent = child;
        }
        urdf += &format!(
            r#"<link name="a">{}<collision><origin xyz="0.2 0 0"/><geometry><box size="0.4 0.1 0.1"/></geometry></collision></link>"#,
            inertial()
        );
        urdf += &format!(
            r#"<link name="b">{}<collision><origin xyz="0 0 0.2"/><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>"#,
            inertial()
        );
        urdf += &joint("jb", "a", "b", "0.3 0 0", "0 1 0");
        urdf += "</robot>";
        let model =
            Model::from_urdf_str(&urdf, "two_box.urdf", &BuildOptions::default()).expect("URDF");
        let geo = RobotGeometry::build(&model, &GeometryOptions::default()).expect("geometry");
        (model, geo)
    }

    fn body(model: &Model, name: &str) -> usize {
        model.frames()[model.frame_id(name).expect(name)]
            .body
            .expect(name)
    }

    #[test]
    fn a_point_under_the_child_is_occluded_from_above_only() {
        // one joint (about z) carries `a`; `b` at q = 0 spans x 0.25–0.35, z 0.15–0.25
        let (model, geo) = two_box_arm(1);
        let vis = Visibility::new(&model, &geo, VisibilityConfig::default());
        let mut ws = Workspace::new(&model);
        forward_kinematics(&model, &mut ws, &vec![0.0; model.dof()]);
        let lift = ws.world_from_body(body(&model, "a")).trans;
        let at = |x: f64, y: f64, z: f64| lift + Vector3::new(x, y, z);
        let down = Vector3::new(0.0, 0.0, -20.0);
        // a's top face under b, pushed down: the pusher would come through b
        assert!(vis.occluded(&ws, &at(0.3, 0.0, 0.05), &down));
        // the same push beside b: free
        assert!(!vis.occluded(&ws, &at(0.1, 0.0, 0.05), &down));
        // b's own top face pushed down: free (its surface at the point is not an obstacle)
        assert!(!vis.occluded(&ws, &at(0.3, 0.0, 0.25), &down));
        // a's side face under b, pushed sideways: free
        assert!(!vis.occluded(&ws, &at(0.3, 0.05, 0.0), &Vector3::new(0.0, -20.0, 0.0)));
        // a's bottom face pushed up: the pusher is below, free
        assert!(!vis.occluded(&ws, &at(0.3, 0.0, -0.05), &Vector3::new(0.0, 0.0, 20.0)));
        // under b but with a reach shorter than the gap (0.1 m): b does not forbid it
        let short = Visibility::new(
            &model,
            &geo,
            VisibilityConfig {
                reach: 0.08,
                ..Default::default()
            },
        );
        assert!(!short.occluded(&ws, &at(0.3, 0.0, 0.05), &down));
        // a zero force is never occluded
        assert!(!vis.occluded(&ws, &at(0.3, 0.0, 0.05), &Vector3::zeros()));
    }

    #[test]
    fn the_cone_lets_a_grazing_point_through() {
        let (model, geo) = two_box_arm(1);
        let vis = Visibility::new(&model, &geo, VisibilityConfig::default());
        let mut ws = Workspace::new(&model);
        forward_kinematics(&model, &mut ws, &vec![0.0; model.dof()]);
        let lift = ws.world_from_body(body(&model, "a")).trans;
        // at the edge of b's shadow: the central ray meets b (x = 0.252 within 0.25–0.35), a
        // ray of the cone tilted away from b passes beside it
        let edge = lift + Vector3::new(0.252, 0.0, 0.05);
        let up = Vector3::z();
        assert!(vis.segment_blocked(&ws, &(edge + up * 2e-3), &up, 0.3));
        assert!(!vis.occluded(&ws, &edge, &(-up * 20.0)));
    }

    /// The two-box arm with six joints carrying `a` (the wrench fixed by the torques) and a
    /// push on `b`'s top face whose line of action crosses `b`'s joint axis: that joint
    /// carries nothing, and the point where the line enters `a`'s top face, under `b`, with the
    /// same force, explains the torques exactly as well. Without the visibility test the
    /// pipeline reports the parent `a` (its children pay a prior penalty), flagged ambiguous;
    /// with it, `b`: an object pushing `a` there would have come through `b`.
    #[test]
    fn the_parents_point_behind_the_child_is_set_aside() {
        let (model, geo) = two_box_arm(6);
        let surfaces = robot_surfaces(&model, &geo, DEFAULT_SPACING, DEFAULT_MAX_SAMPLES);
        let (ia, ib) = (body(&model, "a"), body(&model, "b"));
        let q = [0.3, -0.5, 0.8, 0.4, -0.6, 0.5, 0.2];
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rows = crate::contact::localize::JointRows::new(&model);
        forward_kinematics(&model, &mut ws, &q);
        let xb = *ws.world_from_body(ib);
        // in b's frame: through its joint's origin, 10° off the vertical, into the top face
        let beta = 10f64.to_radians();
        let fb = Vector3::new(0.0, -beta.sin(), -beta.cos()) * 20.0;
        let pb = Vector3::new(0.0, 0.25 * beta.tan(), 0.25);
        let (p, f) = (xb.rot * pb + xb.trans, xb.rot * fb);
        let mut tau = vec![0.0; n];
        point_force_torques(&model, &mut ws, &mut rows, &q, ib, &p, &f, &mut tau);
        let jb = model.bodies()[ib].coord;
        assert!(tau[jb].abs() < 1e-12, "b's joint carries {}", tau[jb]);
        assert!(tau.iter().any(|t| t.abs() > 1.0), "{tau:?}");
        // the line enters a's top face (z = 0.05 in a's frame) under b, with the same force
        let xa = *ws.world_from_body(ia);
        let (pa_dir, pa_o) = (xa.rot.transpose() * f, xa.rot.transpose() * (p - xa.trans));
        let pa = pa_o + pa_dir * ((0.05 - pa_o.z) / pa_dir.z);
        assert!(pa.x > 0.25 && pa.x < 0.35 && pa.y.abs() < 0.05, "{pa:?}");
        let mut tau_a = vec![0.0; n];
        let pa_w = xa.rot * pa + xa.trans;
        point_force_torques(&model, &mut ws, &mut rows, &q, ia, &pa_w, &f, &mut tau_a);
        let gap: f64 = tau.iter().zip(&tau_a).map(|(x, y)| (x - y).abs()).sum();
        assert!(gap < 1e-9, "the two points' torques differ by {gap}");
        let vis = Visibility::new(&model, &geo, VisibilityConfig::default());
        assert!(vis.occluded(&ws, &pa_w, &f));
        assert!(!vis.occluded(&ws, &p, &f));

        let run = |with: bool| {
            let th = Thresholds::constant(&model.coord_names(), 0.02, 0.1, 0.3);
            let mut pipe =
                ContactPipeline::new(&model, surfaces.clone(), Some(th), ContactConfig::default());
            if with {
                pipe = pipe.with_visibility(Visibility::new(
                    &model,
                    &geo,
                    VisibilityConfig::default(),
                ));
            }
            let dq = vec![0.0; n];
            let mut said = Vec::new();
            for k in 0..60 {
                let e = pipe.step(k as f64 * 1e-3, &q, &dq, &tau).clone();
                assert!(e.collision > 0);
                if k >= 20 {
                    said.push(e);
                }
            }
            said
        };
        let without = run(false);
        assert!(
            without
                .iter()
                .all(|e| e.body == Some(ia) && e.candidates > 1),
            "without: {:?}",
            without.last()
        );
        let with = run(true);
        for e in &with {
            assert_eq!(e.body, Some(ib), "{e:?}");
            let err = (Vector3::from(e.point) - p).norm();
            assert!(err < 0.01, "{err} m: {e:?}");
        }
    }
}
