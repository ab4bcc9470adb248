//! Obstacles in the world (`[[obstacles]]` of a scenario: box, sphere, capsule, half-space) that
//! collide with **every** link's collision shapes, through parry, with the penalty
//! spring–damper of [`super::contact`] (`F_n = max(0, K·depth + D·depth_rate)`, Coulomb friction
//! smoothed by `tanh`).
//!
//! The robot's shapes are those of [`crate::geometry`] (the URDF's `<collision>`), with meshes
//! as their **convex hulls**: every pair is then two support maps, so a contact is GJK, and EPA
//! once they overlap (Bergen, *Collision Detection in Interactive 3D Environments*, 2003), or the
//! closed form of a half-space against a support map. On the Panda's collision meshes the hull
//! lies within 0.38 mm of the file's surface (measured in [`crate::geometry`]'s docs).
//!
//! Per query a bounding-sphere test skips the pairs far apart; the GJK simplex and the EPA
//! polytope are kept between calls, so [`Obstacles::apply`] allocates nothing once EPA's buffers
//! have grown to the largest polytope met (the first ticks in contact).
//!
//! Entry points: [`ObstacleSpec`] (plain data, [`ObstacleSpec::check`]), [`Obstacles::new`],
//! [`Obstacles::apply`] (forces into the per-body wrenches of forward dynamics) and
//! [`Obstacles::contacts`] (what the last call found: link, point, force).

use super::contact::{penalty_force, pose_from_rot_pos, to_na, ContactParams};
use crate::dynamics::{frame_velocity, Workspace};
use crate::geometry::{GeometryError, GeometryOptions, MeshMode, RobotGeometry};
use crate::model::Model;
use crate::spatial::{Force, Transform};
use nalgebra::{Matrix3, Rotation3, Vector3};
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query::epa::EPA;
use parry3d_f64::query::gjk::{self, CsoPoint, GJKResult, VoronoiSimplex};
use parry3d_f64::shape::{HalfSpace, SharedShape};
use serde::{Deserialize, Serialize};

/// The kind of an obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleKind {
    /// A box of full side lengths `size` along its own axes.
    Box,
    /// A sphere of `radius`.
    Sphere,
    /// A capsule: the points within `radius` of a segment of `length` along its local z,
    /// centred on `position`.
    Capsule,
    /// The solid below a plane through `position` whose outward normal is the local z axis
    /// (`rpy = [0, 0, 0]`: a floor at `position`'s height).
    HalfSpace,
}

impl ObstacleKind {
    fn name(self) -> &'static str {
        match self {
            ObstacleKind::Box => "box",
            ObstacleKind::Sphere => "sphere",
            ObstacleKind::Capsule => "capsule",
            ObstacleKind::HalfSpace => "half_space",
        }
    }
}

/// Default obstacle stiffness (N/m): a stiff padded surface; with the Panda's lightest
/// effective mass it allows RK4 steps of a few 0.1 ms.
pub const DEFAULT_STIFFNESS: f64 = 1.0e4;

/// Default obstacle damping (N s/m): about 0.1 of critical for 1 kg at [`DEFAULT_STIFFNESS`].
pub const DEFAULT_DAMPING: f64 = 20.0;

fn default_stiffness() -> f64 {
    DEFAULT_STIFFNESS
}

fn default_damping() -> f64 {
    DEFAULT_DAMPING
}

/// One obstacle, as plain data (world frame, metres, radians). In a scenario file:
///
/// ```toml
/// [[obstacles]]
/// kind = "box"              # box | sphere | capsule | half_space
/// position = [0.5, 0.3, 0.4]
/// rpy = [0.0, 0.0, 0.3]     # URDF roll-pitch-yaw, R = Rz·Ry·Rx (default 0)
/// size = [0.2, 0.2, 0.4]    # box: full sides; sphere, capsule: radius; capsule: length
/// stiffness = 1e4           # N/m (default 1e4); damping N s/m (default 20); friction (0)
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// What it is.
    pub kind: ObstacleKind,
    /// Centre (box, sphere, capsule) or a point of the surface (half-space), world (m).
    pub position: [f64; 3],
    /// Orientation as URDF roll, pitch, yaw (rad).
    #[serde(default)]
    pub rpy: [f64; 3],
    /// Box: full side lengths (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<[f64; 3]>,
    /// Sphere, capsule: radius (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// Capsule: length of its axis segment (m), the distance between its hemispheres' centres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// Normal stiffness `K` (N/m).
    #[serde(default = "default_stiffness")]
    pub stiffness: f64,
    /// Normal damping `D` (N s/m) on the penetration rate.
    #[serde(default = "default_damping")]
    pub damping: f64,
    /// Coulomb friction coefficient.
    #[serde(default)]
    pub friction: f64,
}

/// Largest stiffness accepted (N/m): beyond it the RK4 step it needs makes a run of a second
/// take more than [`super::stable_step`] can sensibly give.
pub const MAX_STIFFNESS: f64 = 1.0e7;

impl ObstacleSpec {
    /// Range checks. Returns the offending key (`size`, `radius`, ...) and why.
    ///
    /// # Errors
    /// A non-finite number, a missing or non-positive dimension, a dimension the kind does not
    /// use, a stiffness outside `(0, 1e7]`, a negative damping or friction.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let kind = self.kind.name();
        let finite = |key: &'static str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err((key, format!("{v:?} is not finite")))
            }
        };
        finite("position", &self.position)?;
        finite("rpy", &self.rpy)?;
        let positive = |key: &'static str, v: Option<f64>| match v {
            Some(x) if x.is_finite() && x > 0.0 => Ok(()),
            Some(x) => Err((key, format!("{x} must be finite and > 0 (m)"))),
            None => Err((key, format!("a {kind} needs `{key}`"))),
        };
        let unused = |key: &'static str, present: bool| {
            if present {
                Err((key, format!("a {kind} has no `{key}`")))
            } else {
                Ok(())
            }
        };
        match self.kind {
            ObstacleKind::Box => {
                let Some(size) = self.size else {
                    return Err(("size", "a box needs `size` = [x, y, z] (m)".into()));
                };
                if !size.iter().all(|x| x.is_finite() && *x > 0.0) {
                    return Err((
                        "size",
                        format!("{size:?}: every side must be finite and > 0"),
                    ));
                }
                unused("radius", self.radius.is_some())?;
                unused("length", self.length.is_some())?;
            }
            ObstacleKind::Sphere => {
                positive("radius", self.radius)?;
                unused("size", self.size.is_some())?;
                unused("length", self.length.is_some())?;
            }
            ObstacleKind::Capsule => {
                positive("radius", self.radius)?;
                positive("length", self.length)?;
                unused("size", self.size.is_some())?;
            }
            ObstacleKind::HalfSpace => {
                unused("size", self.size.is_some())?;
                unused("radius", self.radius.is_some())?;
                unused("length", self.length.is_some())?;
            }
        }
        if !(self.stiffness.is_finite() && self.stiffness > 0.0 && self.stiffness <= MAX_STIFFNESS)
        {
            return Err((
                "stiffness",
                format!("{} must be in (0, {MAX_STIFFNESS:.0e}] N/m", self.stiffness),
            ));
        }
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err((
                "damping",
                format!("{} must be finite and >= 0", self.damping),
            ));
        }
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err((
                "friction",
                format!("{} must be finite and >= 0", self.friction),
            ));
        }
        Ok(())
    }

    fn params(&self) -> ContactParams {
        ContactParams {
            stiffness: self.stiffness,
            damping: self.damping,
            friction: self.friction,
            friction_smoothing: 1e-3,
        }
    }
}

/// One contact between an obstacle and a link, at the end of an [`Obstacles::apply`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleContact {
    /// Index of the obstacle.
    pub obstacle: usize,
    /// Moving body touched (index into [`Model::bodies`]).
    pub body: usize,
    /// Frame of the URDF link whose `<collision>` is touched.
    pub frame: usize,
    /// Frame of the body's own link (where its Jacobian is taken).
    pub body_frame: usize,
    /// Deepest point of the link's shape in the obstacle, world (m).
    pub point: Vector3<f64>,
    /// Outward unit normal of the obstacle there, world.
    pub normal: Vector3<f64>,
    /// Penetration depth (m), > 0.
    pub depth: f64,
    /// Force on the robot at `point`, world (N).
    pub force: Vector3<f64>,
}

#[derive(Clone)]
struct BuiltObstacle {
    pose: Pose,
    shape: SharedShape,
    params: ContactParams,
    /// Bounding sphere (world); a half-space: its point and outward normal instead.
    center: Vector3<f64>,
    radius: f64,
    normal: Option<Vector3<f64>>,
}

#[derive(Clone)]
struct LinkShape {
    body: usize,
    /// Frame of the link the shape belongs to.
    frame: usize,
    /// Frame of the body itself (its link), for its velocity.
    body_frame: usize,
    /// parry-local → body.
    pose: Transform,
    shape: SharedShape,
    /// Bounding sphere in the body frame.
    center: Vector3<f64>,
    radius: f64,
}

/// The obstacles of a scenario against the robot's collision shapes.
pub struct Obstacles {
    obstacles: Vec<BuiltObstacle>,
    links: Vec<LinkShape>,
    simplex: VoronoiSimplex,
    epa: EPA,
    contacts: Vec<ObstacleContact>,
}

impl std::fmt::Debug for Obstacles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Obstacles")
            .field("obstacles", &self.obstacles.len())
            .field("link_shapes", &self.links.len())
            .finish()
    }
}

fn bounding(shape: &SharedShape) -> (Vector3<f64>, f64) {
    let s = shape.compute_local_bounding_sphere();
    (to_na(s.center()), s.radius())
}

impl Obstacles {
    /// Builds the obstacles (each already [`ObstacleSpec::check`]ed) against the collision
    /// shapes of every moving body of `model` (meshes as convex hulls; links welded to the
    /// world are left out: they cannot be pushed).
    ///
    /// # Errors
    /// The geometry's errors (a mesh that cannot be read, naming the link and path).
    pub fn new(
        model: &Model,
        specs: &[ObstacleSpec],
        packages: crate::geometry::PackagePaths,
    ) -> Result<Obstacles, GeometryError> {
        let geo = RobotGeometry::build(
            model,
            &GeometryOptions {
                packages,
                mesh_mode: MeshMode::ConvexHull,
            },
        )?;
        let mut links = Vec::new();
        for (b, body) in model.bodies().iter().enumerate() {
            let body_frame = model.frame_id(&body.name).unwrap_or(0);
            for s in geo.body(b).shapes() {
                let (shape, pose) = s.parry();
                let (c, r) = bounding(shape);
                links.push(LinkShape {
                    body: b,
                    frame: model.frame_id(s.link()).unwrap_or(body_frame),
                    body_frame,
                    center: pose.act_point(&c),
                    radius: r,
                    pose,
                    shape: shape.clone(),
                });
            }
        }
        let obstacles: Vec<BuiltObstacle> = specs
            .iter()
            .map(|o| {
                let rot = *Rotation3::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]).matrix();
                let pos = Vector3::from(o.position);
                let pose = pose_from_rot_pos(&rot, &pos);
                let shape = match o.kind {
                    ObstacleKind::Box => {
                        let [x, y, z] = o.size.unwrap_or([1.0; 3]);
                        SharedShape::cuboid(x / 2.0, y / 2.0, z / 2.0)
                    }
                    ObstacleKind::Sphere => SharedShape::ball(o.radius.unwrap_or(1.0)),
                    ObstacleKind::Capsule => SharedShape::capsule_z(
                        o.length.unwrap_or(0.0) / 2.0,
                        o.radius.unwrap_or(1.0),
                    ),
                    ObstacleKind::HalfSpace => SharedShape::halfspace(Vector::Z),
                };
                let (normal, center, radius) = if o.kind == ObstacleKind::HalfSpace {
                    (Some(rot.column(2).into_owned()), pos, f64::INFINITY)
                } else {
                    let (c, r) = bounding(&shape);
                    (None, rot * c + pos, r)
                };
                BuiltObstacle {
                    pose,
                    shape,
                    params: o.params(),
                    center,
                    radius,
                    normal,
                }
            })
            .collect();
        let cap = obstacles.len() * links.len();
        Ok(Obstacles {
            obstacles,
            links,
            simplex: VoronoiSimplex::new(),
            epa: EPA::new(),
            contacts: Vec::with_capacity(cap),
        })
    }

    /// Whether there is no obstacle.
    pub fn is_empty(&self) -> bool {
        self.obstacles.is_empty()
    }

    /// The largest stiffness and damping of the obstacles (`None` without obstacles): what
    /// [`super::stable_step`] checks the RK4 step against.
    pub fn stiffest(&self) -> Option<(f64, f64)> {
        self.obstacles
            .iter()
            .map(|o| (o.params.stiffness, o.params.damping))
            .reduce(|a, b| (a.0.max(b.0), a.1.max(b.1)))
    }

    /// Per link shape: its body, the body's frame and the centre of the shape's bounding
    /// sphere in the body frame (where [`super::stable_step`] takes the effective mass).
    pub fn probe_points(&self) -> impl Iterator<Item = (usize, usize, Vector3<f64>)> + '_ {
        self.links.iter().map(|l| (l.body, l.body_frame, l.center))
    }

    /// The contacts the last [`Obstacles::apply`] found.
    pub fn contacts(&self) -> &[ObstacleContact] {
        &self.contacts
    }

    /// Adds the obstacles' forces to `f_ext` (one wrench per body, body axes, about the body
    /// origin, as [`crate::dynamics::forward_dynamics`] takes them) at the state `(q, q̇)`, whose
    /// body poses are already in `ws` (forward kinematics done), and records the contacts.
    /// Allocates nothing once EPA's buffers have grown.
    pub fn apply(
        &mut self,
        model: &Model,
        ws: &mut Workspace,
        q: &[f64],
        qd: &[f64],
        f_ext: &mut [Force],
    ) {
        self.contacts.clear();
        let mut velocities = false;
        for (li, ls) in self.links.iter().enumerate() {
            let xb = *ws.world_from_body(ls.body);
            let c = xb.act_point(&ls.center);
            if !c.iter().all(|x| x.is_finite()) {
                continue;
            }
            for (oi, ob) in self.obstacles.iter().enumerate() {
                let far = match ob.normal {
                    Some(n) => n.dot(&(c - ob.center)) > ls.radius,
                    None => (c - ob.center).norm() > ls.radius + ob.radius,
                };
                if far {
                    continue;
                }
                let shape_world = xb.compose(&ls.pose);
                let pos2 = pose_from_rot_pos(&shape_world.rot, &shape_world.trans);
                let pos12 = ob.pose.inv_mul(&pos2);
                let Some((p2_1, n1, depth)) =
                    penetration(&pos12, ob, ls, &mut self.simplex, &mut self.epa)
                else {
                    continue;
                };
                let point = to_na(ob.pose.transform_point(p2_1));
                let normal = to_na(ob.pose.rotation * n1);
                if !velocities {
                    // fills every body's velocity in `ws` (its poses are recomputed alike)
                    frame_velocity(model, ws, q, qd, ls.body_frame);
                    velocities = true;
                }
                let v = &ws.v[ls.body];
                let w = xb.rot * v.ang;
                let vel = xb.rot * v.lin + w.cross(&(point - xb.trans));
                let force = penalty_force(&ob.params, &normal, depth, &vel);
                let f_body = xb.rot.transpose() * force;
                let p_body = xb.rot.transpose() * (point - xb.trans);
                let fe = &mut f_ext[ls.body];
                *fe = Force::new(fe.lin + f_body, fe.ang + p_body.cross(&f_body));
                self.contacts.push(ObstacleContact {
                    obstacle: oi,
                    body: ls.body,
                    frame: self.links[li].frame,
                    body_frame: ls.body_frame,
                    point,
                    normal,
                    depth,
                    force,
                });
            }
        }
    }
}

impl Obstacles {
    /// The smallest distance between the robot's link shapes and the obstacles at the body
    /// poses in `ws` (m; minus the deepest penetration when they overlap); `None` without
    /// obstacles or link shapes. For summaries: it may allocate.
    pub fn distance(&mut self, ws: &Workspace) -> Option<f64> {
        let mut best: Option<f64> = None;
        for ls in &self.links {
            let x = ws.world_from_body(ls.body).compose(&ls.pose);
            let pos2 = pose_from_rot_pos(&x.rot, &x.trans);
            for ob in &self.obstacles {
                let pos12 = ob.pose.inv_mul(&pos2);
                let d = match penetration(&pos12, ob, ls, &mut self.simplex, &mut self.epa) {
                    Some((_, _, depth)) => -depth,
                    None => parry3d_f64::query::distance(
                        &ob.pose,
                        ob.shape.as_ref(),
                        &pos2,
                        ls.shape.as_ref(),
                    )
                    .map_or(f64::INFINITY, |d| d.distance),
                };
                best = Some(best.map_or(d, |b: f64| b.min(d)));
            }
        }
        best
    }
}

/// The deepest point of the link shape inside the obstacle (obstacle frame), the obstacle's
/// outward normal there (obstacle frame) and the depth, when they overlap.
///
/// A half-space is closed form; a pair with a ball goes through parry's ball routines (point
/// projection: EPA on two round shapes can stall on a flat polytope); other pairs are GJK, then
/// EPA on the simplex GJK ended with, in the buffers kept in `epa`. Should EPA give no
/// penetrating answer where GJK found an overlap, parry's own dispatcher decides.
fn penetration(
    pos12: &Pose,
    ob: &BuiltObstacle,
    ls: &LinkShape,
    simplex: &mut VoronoiSimplex,
    epa: &mut EPA,
) -> Option<(Vector, Vector, f64)> {
    let g2 = ls.shape.as_support_map()?;
    if let Some(hs) = ob.shape.as_shape::<HalfSpace>() {
        let c = parry3d_f64::query::details::contact_halfspace_support_map(pos12, hs, g2, 0.0)?;
        let depth = -c.dist;
        return (depth > 0.0).then(|| (pos12.transform_point(c.point2), c.normal1, depth));
    }
    let dispatcher = || {
        let c = parry3d_f64::query::contact(
            &Pose::IDENTITY,
            ob.shape.as_ref(),
            pos12,
            ls.shape.as_ref(),
            0.0,
        )
        .ok()
        .flatten()?;
        // `query::contact` gives both points in the world of its poses: here frame 1
        let depth = -c.dist;
        (depth > 0.0 && depth.is_finite()).then_some((c.point2, c.normal1, depth))
    };
    if ob.shape.as_ball().is_some() || ls.shape.as_ball().is_some() {
        return dispatcher();
    }
    let g1 = ob.shape.as_support_map()?;
    let dir = pos12.translation.try_normalize().unwrap_or(Vector::X);
    simplex.reset(CsoPoint::from_shapes(pos12, g1, g2, dir));
    match gjk::closest_points(pos12, g1, g2, 0.0, true, simplex) {
        GJKResult::Intersection => {
            let found = epa
                .closest_points(pos12, g1, g2, simplex)
                .and_then(|(p1, p2, n)| {
                    let depth = -(p2 - p1).dot(n);
                    (depth > 0.0 && depth.is_finite()).then_some((p2, n, depth))
                });
            found.or_else(dispatcher)
        }
        GJKResult::ClosestPoints(p1, p2, n) => {
            let depth = -(p2 - p1).dot(n);
            (depth > 0.0 && depth.is_finite()).then_some((p2, n, depth))
        }
        _ => None,
    }
}

/// The rotation of an obstacle's `rpy` (URDF convention), for tests and plots.
pub fn rpy_matrix(rpy: [f64; 3]) -> Matrix3<f64> {
    *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::forward_kinematics;
    use crate::model::BuildOptions;

    /// A one-link arm whose link carries a sphere of radius 0.05 at (0.5, 0, 0) in its frame.
    const ARM: &str = r#"<robot name="ball_arm">
      <link name="base"/>
      <link name="arm">
        <inertial><origin xyz="0.5 0 0"/><mass value="1"/>
          <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
        <collision><origin xyz="0.5 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
        <collision><origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
          <geometry><cylinder radius="0.02" length="0.4"/></geometry></collision>
      </link>
      <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
    </robot>"#;

    fn arm() -> Model {
        Model::from_urdf_str(ARM, "ball_arm.urdf", &BuildOptions::default()).unwrap()
    }

    fn spec(kind: ObstacleKind, position: [f64; 3]) -> ObstacleSpec {
        ObstacleSpec {
            kind,
            position,
            rpy: [0.0; 3],
            size: None,
            radius: None,
            length: None,
            stiffness: 1e4,
            damping: 0.0,
            friction: 0.0,
        }
    }

    fn apply(model: &Model, obs: &mut Obstacles, q: f64, qd: f64) -> Vec<Force> {
        let mut ws = Workspace::new(model);
        forward_kinematics(model, &mut ws, &[q]);
        let mut f = vec![Force::ZERO; model.nbodies()];
        obs.apply(model, &mut ws, &[q], &[qd], &mut f);
        f
    }

    #[test]
    fn box_face_pushes_the_link_sphere_out_with_k_times_depth() {
        let model = arm();
        // box whose −x face is at x = 0.548: the sphere (reaching x = 0.55) is 2 mm deep
        let mut b = spec(ObstacleKind::Box, [0.648, 0.0, 0.0]);
        b.size = Some([0.2, 0.4, 0.4]);
        let mut obs = Obstacles::new(&model, &[b], Default::default()).unwrap();
        let f = apply(&model, &mut obs, 0.0, 0.0);
        let c = obs.contacts();
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((c[0].depth - 0.002).abs() < 1e-9, "depth {}", c[0].depth);
        assert!((c[0].normal - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-9);
        assert!((c[0].force - Vector3::new(-20.0, 0.0, 0.0)).norm() < 1e-6);
        assert!((c[0].point - Vector3::new(0.55, 0.0, 0.0)).norm() < 1e-9);
        // the wrench about the body origin: force along −x at (0.55, 0, 0) has no moment
        assert!((f[0].lin - Vector3::new(-20.0, 0.0, 0.0)).norm() < 1e-6);
        assert!(f[0].ang.norm() < 1e-6);
    }

    #[test]
    fn rotated_link_and_sphere_obstacle_give_a_radial_force_and_its_moment() {
        let model = arm();
        let q: f64 = 0.7;
        // the link's sphere centre at 0.5·(cos q, sin q, 0); an obstacle sphere touching it
        // from the side +y of the arm (in the arm's frame), 3 mm deep
        let centre = Vector3::new(q.cos(), q.sin(), 0.0) * 0.5;
        let side = Vector3::new(-q.sin(), q.cos(), 0.0);
        let mut s = spec(ObstacleKind::Sphere, (centre + side * 0.147).into());
        s.radius = Some(0.1);
        s.damping = 100.0;
        let mut obs = Obstacles::new(&model, &[s], Default::default()).unwrap();
        // the arm turning at 0.2 rad/s moves the contact point into the obstacle at 0.1 m/s
        let f = apply(&model, &mut obs, q, 0.2);
        let c = obs.contacts();
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((c[0].depth - 0.003).abs() < 1e-6, "depth {}", c[0].depth);
        assert!((c[0].normal + side).norm() < 1e-6);
        let expected = -side * (1e4 * 0.003 + 100.0 * 0.2 * 0.5);
        assert!((c[0].force - expected).norm() < 1e-3, "{:?}", c[0].force);
        // moment about the joint (z): r × f with r = 0.5 along the arm
        let tau = (c[0].point.cross(&c[0].force)).z;
        let body_rot = Rotation3::from_axis_angle(&Vector3::z_axis(), q);
        let m_world = body_rot * f[0].ang;
        assert!((m_world.z - tau).abs() < 1e-6, "{} vs {tau}", m_world.z);
    }

    #[test]
    fn half_space_floor_and_capsule_and_no_contact_when_apart() {
        let model = arm();
        // floor at z = -0.045: the sphere (bottom at -0.05) is 5 mm into it, the cylinder
        // (radius 0.02) is not
        let floor = spec(ObstacleKind::HalfSpace, [0.0, 0.0, -0.045]);
        let mut obs = Obstacles::new(&model, &[floor], Default::default()).unwrap();
        apply(&model, &mut obs, 0.3, 0.0);
        let c = obs.contacts();
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((c[0].depth - 0.005).abs() < 1e-9);
        assert!((c[0].force - Vector3::new(0.0, 0.0, 50.0)).norm() < 1e-6);
        let bottom = Vector3::new(0.3f64.cos(), 0.3f64.sin(), 0.0) * 0.5 - Vector3::z() * 0.05;
        assert!((c[0].point - bottom).norm() < 1e-9, "{:?}", c[0].point);
        // a vertical capsule crossing the cylinder at x = 0.3: 0.02 + 0.01 − 0.025 = 5 mm deep
        let mut cap = spec(ObstacleKind::Capsule, [0.3, 0.025, 0.0]);
        cap.radius = Some(0.01);
        cap.length = Some(0.5);
        let mut obs = Obstacles::new(&model, &[cap.clone()], Default::default()).unwrap();
        apply(&model, &mut obs, 0.0, 0.0);
        let c = obs.contacts();
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((c[0].depth - 0.005).abs() < 1e-6, "depth {}", c[0].depth);
        assert!((c[0].normal - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-6);
        // the cylinder's deepest point: its surface on the capsule's side, y = +0.02
        assert!((c[0].point.y - 0.02).abs() < 1e-6, "{:?}", c[0].point);
        let mut ws = Workspace::new(&model);
        forward_kinematics(&model, &mut ws, &[0.0]);
        assert!((obs.distance(&ws).unwrap() + 0.005).abs() < 1e-6);
        // the arm turned away: nothing, and the distance is the gap
        apply(&model, &mut obs, -1.0, 0.0);
        assert!(obs.contacts().is_empty());
        forward_kinematics(&model, &mut ws, &[-1.0]);
        let d = obs.distance(&ws).unwrap();
        assert!(d > 0.1, "{d}");
    }

    #[test]
    fn checks_name_the_key_at_fault() {
        let mut b = spec(ObstacleKind::Box, [0.0; 3]);
        assert_eq!(b.check().unwrap_err().0, "size");
        b.size = Some([0.1, 0.0, 0.1]);
        assert_eq!(b.check().unwrap_err().0, "size");
        b.size = Some([0.1; 3]);
        assert!(b.check().is_ok());
        b.radius = Some(0.1);
        assert_eq!(b.check().unwrap_err().0, "radius");
        let mut s = spec(ObstacleKind::Sphere, [0.0, f64::NAN, 0.0]);
        s.radius = Some(0.1);
        assert_eq!(s.check().unwrap_err().0, "position");
        s.position = [0.0; 3];
        s.stiffness = -1.0;
        assert_eq!(s.check().unwrap_err().0, "stiffness");
        s.stiffness = 1e4;
        s.damping = f64::INFINITY;
        assert_eq!(s.check().unwrap_err().0, "damping");
        let c = spec(ObstacleKind::Capsule, [0.0; 3]);
        assert_eq!(c.check().unwrap_err().0, "radius");
        assert!(spec(ObstacleKind::HalfSpace, [0.0; 3]).check().is_ok());
    }

    #[test]
    fn rpy_matrix_is_the_urdf_convention() {
        let r = rpy_matrix([0.0, -std::f64::consts::FRAC_PI_2, 0.0]);
        assert!((r.column(2) - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
    }
}
