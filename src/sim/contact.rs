//! Penalty contact between the robot's tool and a static environment, through parry.
//!
//! With [`super::obstacle`] (and [`crate::geometry`] for the robot's own shapes), the only
//! place the simulator touches parry. parry 0.26+ does its math in glam
//! (`glamx::DVec3`, `DQuat`, `DPose3`), the rest of the crate in nalgebra; both are converted here,
//! at the boundary, and no parry type appears in the public API.
//!
//! Entry points:
//! - [`EnvShape`]: plain-data description of one environment solid (wall, box, sphere);
//! - [`ContactParams`]: stiffness, damping and friction of the penalty model;
//! - [`Environment::new`]: validates the shapes and builds the parry geometry once;
//! - [`Environment::contact_force`]: the force the environment exerts on the tool, with the contact
//!   point, normal and depth, as a [`ContactReport`].
//!
//! # Contact model
//!
//! For every environment shape the tool penetrates by `depth > 0` along the shape's outward
//! normal `n` (world axes), the force **on the robot** is
//!
//! ```text
//! F_n = max(0, K·depth + D·depth_rate),      depth_rate = −v·n
//! F   = F_n·n − μ·F_n·tanh(|v_t| / ε)·v_t/|v_t|,   v_t = v − (v·n)·n
//! ```
//!
//! with `K` the stiffness (the paper's `K_E`, eq. 22), `D` the damping, `μ` the Coulomb
//! coefficient and `ε` the smoothing speed. The clamp means the environment never pulls the tool
//! (a tool leaving faster than the spring relaxes just loses contact). The forces of all shapes are
//! summed. `v` is the velocity of the tool frame origin (for a ball tool, the centre): the tool
//! frame's angular velocity is not taken into account, as if the ball slid without rolling.
//!
//! # Tool shapes
//!
//! A [`ToolShape::Point`] is queried as a parry [`Ball`] of radius zero, which parry's
//! ball–ball, ball–half-space and ball–convex routines handle exactly (they reduce to point
//! projection, with the surface normal taken from the projected feature when the point lies on the
//! surface); a [`ToolShape::Ball`] is a parry [`Ball`] centred at the tool frame origin.
//!
//! # Allocation
//!
//! [`Environment::contact_force`] does not allocate: the tool ball lives on the stack and the
//! queries used (ball against half-space, cuboid or ball) are closed-form.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, SharedShape};
use thiserror::Error;

/// Why an [`Environment`] could not be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ContactError {
    /// One environment shape has a non-finite coordinate, a zero normal or a non-positive size.
    #[error("environment shape #{index} ({kind}): {reason}")]
    InvalidShape {
        /// Position of the shape in the list given to [`Environment::new`].
        index: usize,
        /// `half_space`, `cuboid` or `ball`.
        kind: &'static str,
        /// What is wrong, with the offending value.
        reason: String,
    },
    /// A contact parameter is negative or not finite.
    #[error("contact parameter `{field}` = {value}: must be finite and >= 0")]
    InvalidParam {
        /// Field of [`ContactParams`].
        field: &'static str,
        /// The value given.
        value: f64,
    },
}

/// One solid of the environment, as plain data (world frame, metres, radians). In scenario
/// files: `{ type = "wall" | "cuboid" | "ball", ... }`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum EnvShape {
    /// An infinite wall through `point`. The solid fills the side opposite to `normal`: `normal`
    /// is the outward normal of the wall surface, the direction in which it pushes the tool. It
    /// need not be unit length (it is normalised) but must be nonzero.
    #[serde(rename = "wall")]
    HalfSpace {
        /// A point on the wall surface.
        point: [f64; 3],
        /// Outward normal (from the solid into free space).
        normal: [f64; 3],
    },
    /// A box centred at `center`, of half sizes `half_extents` along its own axes, rotated by
    /// fixed-axis roll–pitch–yaw `rpy` (the URDF convention: `R = Rz(yaw)·Ry(pitch)·Rx(roll)`).
    Cuboid {
        /// Centre of the box.
        center: [f64; 3],
        /// Half sizes along the box axes, all > 0.
        half_extents: [f64; 3],
        /// Orientation as URDF roll, pitch, yaw.
        rpy: [f64; 3],
    },
    /// A solid sphere.
    Ball {
        /// Centre of the sphere.
        center: [f64; 3],
        /// Radius, > 0.
        radius: f64,
    },
}

/// The shape of the tool, attached at the origin of the tool frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ToolShape {
    /// A point at the tool frame origin.
    Point,
    /// A sphere centred at the tool frame origin. A negative or non-finite radius is treated as
    /// zero (a [`ToolShape::Point`]); use [`ToolShape::validate`] to reject it instead.
    Ball {
        /// Radius in metres.
        radius: f64,
    },
}

impl ToolShape {
    /// Checks that a ball radius is finite and non-negative.
    ///
    /// # Errors
    ///
    /// [`ContactError::InvalidParam`] with field `tool.radius` otherwise.
    pub fn validate(&self) -> Result<(), ContactError> {
        match *self {
            ToolShape::Point => Ok(()),
            ToolShape::Ball { radius } => check_param("tool.radius", radius),
        }
    }

    /// The radius used in the queries: 0 for a point, and for a radius that is not a finite
    /// non-negative number (so that bad input never reaches parry).
    fn radius(&self) -> f64 {
        match *self {
            ToolShape::Point => 0.0,
            ToolShape::Ball { radius } if radius.is_finite() && radius > 0.0 => radius,
            ToolShape::Ball { .. } => 0.0,
        }
    }
}

/// Parameters of the penalty contact model (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactParams {
    /// Normal stiffness `K` in N/m: the paper's environment stiffness `K_E` (eq. 22).
    pub stiffness: f64,
    /// Normal damping `D` in N·s/m, acting on the penetration rate.
    pub damping: f64,
    /// Coulomb friction coefficient `μ`; 0 makes the contact frictionless.
    pub friction: f64,
    /// Tangential speed `ε` in m/s of the `tanh(|v_t|/ε)` smoothing of Coulomb's sign function:
    /// below about `ε` friction fades out linearly, which keeps the ODE non-stiff at sticking.
    /// 0 means the unsmoothed sign function.
    pub friction_smoothing: f64,
}

impl ContactParams {
    /// Checks every field is finite and non-negative.
    ///
    /// # Errors
    ///
    /// [`ContactError::InvalidParam`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ContactError> {
        check_param("stiffness", self.stiffness)?;
        check_param("damping", self.damping)?;
        check_param("friction", self.friction)?;
        check_param("friction_smoothing", self.friction_smoothing)
    }
}

fn check_param(field: &'static str, value: f64) -> Result<(), ContactError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ContactError::InvalidParam { field, value })
    }
}

/// What [`Environment::contact_force`] found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactReport {
    /// Whether the tool penetrates at least one shape (`depth > 0`).
    pub in_contact: bool,
    /// Total force of the environment **on the robot tool**, world axes, N (normal + friction,
    /// summed over all shapes). Zero when not in contact.
    pub force: Vector3<f64>,
    /// Contact point on the tool surface, world frame (the deepest contact when several shapes
    /// are touched; the tool frame origin when not in contact).
    pub point: Vector3<f64>,
    /// Outward unit normal of the environment surface at the deepest contact, world axes (zero
    /// when not in contact).
    pub normal: Vector3<f64>,
    /// Penetration depth of the deepest contact, m, `>= 0`.
    pub depth: f64,
}

impl ContactReport {
    /// The report for a tool touching nothing.
    fn free(tool_pos: &Vector3<f64>) -> Self {
        ContactReport {
            in_contact: false,
            force: Vector3::zeros(),
            point: *tool_pos,
            normal: Vector3::zeros(),
            depth: 0.0,
        }
    }
}

/// A static environment: a set of solids with one penalty contact model.
#[derive(Debug, Clone)]
pub struct Environment {
    /// World pose and parry geometry of each solid, built once in [`Environment::new`].
    shapes: Vec<(Pose, SharedShape)>,
    params: ContactParams,
}

impl Environment {
    /// Builds the environment from plain shape descriptions.
    ///
    /// An empty list is allowed: it makes an environment nothing can touch.
    ///
    /// # Errors
    ///
    /// - [`ContactError::InvalidShape`] for a non-finite coordinate, a zero half-space normal, or
    ///   a non-positive half extent or radius;
    /// - [`ContactError::InvalidParam`] for a negative or non-finite contact parameter.
    ///
    /// # Example
    ///
    /// ```
    /// use sensorless::nalgebra::{Matrix3, Vector3};
    /// use sensorless::sim::contact::{ContactParams, EnvShape, Environment, ToolShape};
    ///
    /// let params = ContactParams { stiffness: 1e4, damping: 0.0, friction: 0.0, friction_smoothing: 1e-3 };
    /// let wall = EnvShape::HalfSpace { point: [0.0; 3], normal: [0.0, 0.0, 1.0] };
    /// let env = Environment::new(&[wall], params).unwrap();
    /// // A point 1 mm inside the wall z <= 0 is pushed out along +z with K·depth = 10 N.
    /// let r = env.contact_force(
    ///     &ToolShape::Point,
    ///     &Matrix3::identity(),
    ///     &Vector3::new(0.3, 0.0, -1e-3),
    ///     &Vector3::zeros(),
    /// );
    /// assert!(r.in_contact);
    /// assert!((r.force - Vector3::new(0.0, 0.0, 10.0)).norm() < 1e-9);
    /// ```
    pub fn new(shapes: &[EnvShape], params: ContactParams) -> Result<Self, ContactError> {
        params.validate()?;
        let shapes = shapes
            .iter()
            .enumerate()
            .map(|(index, shape)| build_shape(index, shape))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Environment { shapes, params })
    }

    /// The contact parameters.
    pub fn params(&self) -> &ContactParams {
        &self.params
    }

    /// The number of solids.
    pub fn len(&self) -> usize {
        self.shapes.len()
    }

    /// Whether the environment has no solid.
    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }

    /// The force the environment exerts on the tool (see the module docs for the model).
    ///
    /// # Arguments
    ///
    /// - `tool`: the tool geometry, attached at the tool frame origin;
    /// - `tool_rot`, `tool_pos`: the tool frame pose in the world (`world_from_tool`); only the
    ///   position matters for the current (spherical) tool shapes;
    /// - `tool_vel`: world velocity of the tool frame origin, m/s.
    ///
    /// # Returns
    ///
    /// A [`ContactReport`]; non-finite positions or velocities give a no-contact report rather
    /// than a panic or NaN forces. Does not allocate.
    pub fn contact_force(
        &self,
        tool: &ToolShape,
        tool_rot: &Matrix3<f64>,
        tool_pos: &Vector3<f64>,
        tool_vel: &Vector3<f64>,
    ) -> ContactReport {
        let mut report = ContactReport::free(tool_pos);
        if !(tool_pos.iter().all(|x| x.is_finite()) && tool_vel.iter().all(|x| x.is_finite())) {
            return report;
        }
        let ball = Ball::new(tool.radius());
        let tool_pose = pose_from_rot_pos(tool_rot, tool_pos);
        let p = &self.params;
        for (env_pose, env_shape) in &self.shapes {
            // Environment first, so that `normal1` is the environment's outward normal and
            // `point2` lies on the tool. Both come back in world coordinates.
            let Ok(Some(c)) = query::contact(env_pose, env_shape.as_ref(), &tool_pose, &ball, 0.0)
            else {
                continue;
            };
            let depth = -c.dist;
            if depth.is_nan() || depth <= 0.0 {
                continue;
            }
            let n = to_na(c.normal1);
            report.force += penalty_force(p, &n, depth, tool_vel);
            if !report.in_contact || depth > report.depth {
                report.in_contact = true;
                report.depth = depth;
                report.normal = n;
                report.point = to_na(c.point2);
            }
        }
        report
    }
}

/// The penalty force on the robot of one contact (see the module docs): outward unit normal `n`
/// of the environment surface, penetration `depth > 0`, velocity `vel` of the robot's point
/// (world).
pub(crate) fn penalty_force(
    p: &ContactParams,
    n: &Vector3<f64>,
    depth: f64,
    vel: &Vector3<f64>,
) -> Vector3<f64> {
    let depth_rate = -vel.dot(n);
    let f_n = (p.stiffness * depth + p.damping * depth_rate).max(0.0);
    let mut f = n * f_n;
    if p.friction > 0.0 && f_n > 0.0 {
        let v_t = vel - n * vel.dot(n);
        let speed = v_t.norm();
        if speed > 0.0 {
            let scale = if p.friction_smoothing > 0.0 {
                (speed / p.friction_smoothing).tanh()
            } else {
                1.0
            };
            f -= v_t * (p.friction * f_n * scale / speed);
        }
    }
    f
}

/// Validates one shape and builds its world pose and parry geometry.
fn build_shape(index: usize, shape: &EnvShape) -> Result<(Pose, SharedShape), ContactError> {
    let bad = |kind: &'static str, reason: String| ContactError::InvalidShape {
        index,
        kind,
        reason,
    };
    let finite = |kind: &'static str, name: &str, v: &[f64]| {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(bad(kind, format!("`{name}` = {v:?} is not finite")))
        }
    };
    match *shape {
        EnvShape::HalfSpace { point, normal } => {
            let kind = "half_space";
            finite(kind, "point", &point)?;
            finite(kind, "normal", &normal)?;
            let n = Vector3::from(normal);
            let len = n.norm();
            // A normal this short has no reliable direction once normalised (and one whose norm
            // overflows would normalise to zero).
            if !(len.is_finite() && len > 1e-12) {
                return Err(bad(kind, format!("`normal` = {normal:?} is zero")));
            }
            // parry's HalfSpace is {x : n·x <= 0} in its local frame, n its *outward* normal —
            // the same convention as `EnvShape`. The pose only translates, so the local normal is
            // the world normal.
            let pose = Pose::from_translation(to_parry(&Vector3::from(point)));
            Ok((pose, SharedShape::halfspace(to_parry(&(n / len)))))
        }
        EnvShape::Cuboid {
            center,
            half_extents,
            rpy,
        } => {
            let kind = "cuboid";
            finite(kind, "center", &center)?;
            finite(kind, "half_extents", &half_extents)?;
            finite(kind, "rpy", &rpy)?;
            if half_extents.iter().any(|&h| h <= 0.0) {
                return Err(bad(
                    kind,
                    format!("`half_extents` = {half_extents:?} must all be > 0"),
                ));
            }
            // nalgebra's from_euler_angles is the URDF fixed-axis XYZ convention.
            let q = UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]);
            let pose = Pose::from_parts(to_parry(&Vector3::from(center)), to_parry_quat(&q));
            let [hx, hy, hz] = half_extents;
            Ok((pose, SharedShape::cuboid(hx, hy, hz)))
        }
        EnvShape::Ball { center, radius } => {
            let kind = "ball";
            finite(kind, "center", &center)?;
            if !(radius.is_finite() && radius > 0.0) {
                return Err(bad(
                    kind,
                    format!("`radius` = {radius} must be finite and > 0"),
                ));
            }
            let pose = Pose::from_translation(to_parry(&Vector3::from(center)));
            Ok((pose, SharedShape::ball(radius)))
        }
    }
}

// --- nalgebra <-> glam (parry) conversion: the only place the two meet. ---

fn to_parry(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

pub(super) fn to_na(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

fn to_parry_quat(q: &UnitQuaternion<f64>) -> Rotation {
    // Both store (x, y, z, w) = (i, j, k, scalar).
    Rotation::from_xyzw(q.i, q.j, q.k, q.w)
}

/// A parry pose from a nalgebra rotation matrix and translation. The matrix goes through a
/// nalgebra quaternion (robust, Shepperd-style extraction), so that a slightly non-orthonormal
/// matrix from integration still gives a unit quaternion.
pub(super) fn pose_from_rot_pos(rot: &Matrix3<f64>, pos: &Vector3<f64>) -> Pose {
    let rot = nalgebra::Rotation3::from_matrix_unchecked(*rot);
    let q = UnitQuaternion::from_rotation_matrix(&rot);
    Pose::from_parts(to_parry(pos), to_parry_quat(&q))
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: f64 = 1.0e4;

    fn params(damping: f64, friction: f64) -> ContactParams {
        ContactParams {
            stiffness: K,
            damping,
            friction,
            friction_smoothing: 1e-3,
        }
    }

    fn wall_env(p: ContactParams) -> Environment {
        let wall = EnvShape::HalfSpace {
            point: [0.0, 0.0, 0.0],
            normal: [0.0, 0.0, 1.0],
        };
        Environment::new(&[wall], p).unwrap()
    }

    const BALL: ToolShape = ToolShape::Ball { radius: 0.01 };

    fn query(env: &Environment, tool: &ToolShape, pos: [f64; 3], vel: [f64; 3]) -> ContactReport {
        env.contact_force(
            tool,
            &Matrix3::identity(),
            &Vector3::from(pos),
            &Vector3::from(vel),
        )
    }

    fn assert_vec(a: &Vector3<f64>, b: [f64; 3], tol: f64) {
        let b = Vector3::from(b);
        assert!((a - b).norm() < tol, "{a:?} != {b:?} (tol {tol})");
    }

    #[test]
    fn ball_pressed_into_wall_gives_spring_force_along_normal() {
        let env = wall_env(params(0.0, 0.0));
        // Centre 9 mm above z = 0 with radius 10 mm: 1 mm deep.
        let r = query(&env, &BALL, [0.2, -0.1, 0.009], [0.0; 3]);
        assert!(r.in_contact);
        assert!((r.depth - 1e-3).abs() < 1e-12, "depth {}", r.depth);
        assert_vec(&r.force, [0.0, 0.0, K * 1e-3], 1e-9);
        assert_vec(&r.normal, [0.0, 0.0, 1.0], 1e-12);
        // The deepest point of the ball, on the tool surface.
        assert_vec(&r.point, [0.2, -0.1, -0.001], 1e-12);
    }

    #[test]
    fn tool_above_wall_feels_nothing() {
        let env = wall_env(params(100.0, 0.5));
        let r = query(&env, &BALL, [0.0, 0.0, 0.0101], [0.0, 0.0, -1.0]);
        assert!(!r.in_contact);
        assert_eq!(r.force, Vector3::zeros());
        assert_eq!(r.depth, 0.0);
        let r = query(&env, &ToolShape::Point, [0.0, 0.0, 1e-9], [0.0; 3]);
        assert!(!r.in_contact);
    }

    #[test]
    fn wall_normal_convention_and_offset_point() {
        // A wall x >= 1 (solid on the +x side), outward normal -x, given unnormalised.
        let wall = EnvShape::HalfSpace {
            point: [1.0, 5.0, -3.0],
            normal: [-2.0, 0.0, 0.0],
        };
        let env = Environment::new(&[wall], params(0.0, 0.0)).unwrap();
        let r = query(&env, &ToolShape::Point, [1.002, 0.0, 0.0], [0.0; 3]);
        assert!((r.depth - 0.002).abs() < 1e-12);
        assert_vec(&r.force, [-K * 0.002, 0.0, 0.0], 1e-9);
        assert!(!query(&env, &ToolShape::Point, [0.999, 0.0, 0.0], [0.0; 3]).in_contact);
    }

    #[test]
    fn velocity_into_wall_adds_damping() {
        let d = 50.0;
        let env = wall_env(params(d, 0.0));
        let r = query(&env, &BALL, [0.0, 0.0, 0.009], [0.0, 0.0, -0.1]);
        assert_vec(&r.force, [0.0, 0.0, K * 1e-3 + d * 0.1], 1e-9);
        // Leaving slowly: damping reduces the force but does not reverse it.
        let r = query(&env, &BALL, [0.0, 0.0, 0.009], [0.0, 0.0, 0.1]);
        assert_vec(&r.force, [0.0, 0.0, K * 1e-3 - d * 0.1], 1e-9);
    }

    #[test]
    fn leaving_faster_than_the_spring_never_pulls() {
        let env = wall_env(params(50.0, 0.5));
        // K·depth = 10 N, D·depth_rate = -50 N.
        let r = query(&env, &BALL, [0.0, 0.0, 0.009], [0.3, 0.0, 1.0]);
        assert!(r.in_contact, "still geometrically in contact");
        assert_eq!(r.force, Vector3::zeros());
    }

    #[test]
    fn friction_opposes_sliding_with_coulomb_magnitude() {
        let mu = 0.4;
        let env = wall_env(params(0.0, mu));
        // Sliding at 0.5 m/s >> eps = 1 mm/s along (3, 4)/5.
        let r = query(&env, &BALL, [0.0, 0.0, 0.009], [0.3, 0.4, 0.0]);
        let f_n = K * 1e-3;
        assert!((r.force.z - f_n).abs() < 1e-9);
        let f_t = Vector3::new(r.force.x, r.force.y, 0.0);
        assert!(
            (f_t.norm() - mu * f_n).abs() < 1e-9,
            "|f_t| = {}",
            f_t.norm()
        );
        // Opposite to the motion.
        let dir = -Vector3::new(0.6, 0.8, 0.0);
        assert!((f_t.normalize() - dir).norm() < 1e-12);
        // At rest there is no friction, and near rest it is smoothed, not full.
        let r = query(&env, &BALL, [0.0, 0.0, 0.009], [0.0; 3]);
        assert_vec(&r.force, [0.0, 0.0, f_n], 1e-9);
        let r = query(&env, &BALL, [0.0, 0.0, 0.009], [1e-4, 0.0, 0.0]);
        let expected = mu * f_n * (0.1f64).tanh();
        assert!((r.force.x + expected).abs() < 1e-9);
    }

    #[test]
    fn unsmoothed_friction_is_the_sign_function() {
        let mut p = params(0.0, 0.5);
        p.friction_smoothing = 0.0;
        let env = wall_env(p);
        let r = query(&env, &BALL, [0.0, 0.0, 0.009], [-1e-9, 0.0, 0.0]);
        assert!((r.force.x - 0.5 * K * 1e-3).abs() < 1e-9);
    }

    #[test]
    fn cuboid_normal_and_depth() {
        // A box [−0.5, 0.5] × [−0.1, 0.1] × [−0.2, 0.2] around (1, 0, 0), yawed 90°: in the world
        // its x half extent is 0.1 and its y half extent 0.5.
        let cube = EnvShape::Cuboid {
            center: [1.0, 0.0, 0.0],
            half_extents: [0.5, 0.1, 0.2],
            rpy: [0.0, 0.0, std::f64::consts::FRAC_PI_2],
        };
        let env = Environment::new(&[cube], params(0.0, 0.0)).unwrap();
        // A point 3 mm inside the -x face (at world x = 0.9).
        let r = query(&env, &ToolShape::Point, [0.903, 0.2, 0.0], [0.0; 3]);
        assert!(r.in_contact);
        assert!((r.depth - 0.003).abs() < 1e-9, "depth {}", r.depth);
        assert_vec(&r.normal, [-1.0, 0.0, 0.0], 1e-9);
        assert_vec(&r.force, [-K * 0.003, 0.0, 0.0], 1e-6);
        // A ball touching the top face (world z = 0.2) from above, 2 mm deep.
        let r = query(
            &env,
            &ToolShape::Ball { radius: 0.05 },
            [1.0, 0.3, 0.248],
            [0.0; 3],
        );
        assert!((r.depth - 0.002).abs() < 1e-9, "depth {}", r.depth);
        assert_vec(&r.normal, [0.0, 0.0, 1.0], 1e-9);
        assert_vec(&r.point, [1.0, 0.3, 0.198], 1e-9);
        // Beyond the unrotated x extent but outside the rotated one: free.
        assert!(!query(&env, &ToolShape::Point, [1.3, 0.0, 0.0], [0.0; 3]).in_contact);
    }

    #[test]
    fn cuboid_rotation_has_the_urdf_sense() {
        // A thin slab rolled by +0.5 rad about x: its top normal is Rx(0.5)·z = (0, −sin, cos).
        // A conjugated quaternion in the conversion would give (0, +sin, cos).
        let roll: f64 = 0.5;
        let slab = EnvShape::Cuboid {
            center: [0.0; 3],
            half_extents: [1.0, 1.0, 0.1],
            rpy: [roll, 0.0, 0.0],
        };
        let env = Environment::new(&[slab], params(0.0, 0.0)).unwrap();
        let n = Vector3::new(0.0, -roll.sin(), roll.cos());
        let r = env.contact_force(
            &ToolShape::Point,
            &Matrix3::identity(),
            &(n * 0.098),
            &Vector3::zeros(),
        );
        assert!((r.depth - 0.002).abs() < 1e-9, "depth {}", r.depth);
        assert!((r.normal - n).norm() < 1e-9, "normal {:?}", r.normal);
    }

    #[test]
    fn ball_environment_normal_is_radial() {
        let sphere = EnvShape::Ball {
            center: [0.0, 1.0, 0.0],
            radius: 0.5,
        };
        let env = Environment::new(&[sphere], params(0.0, 0.0)).unwrap();
        // Tool centre at distance 0.52 along (1, 1, 0)/√2, radius 0.03: 10 mm deep.
        let dir = Vector3::new(1.0, 1.0, 0.0).normalize();
        let pos = Vector3::new(0.0, 1.0, 0.0) + dir * 0.52;
        let r = env.contact_force(
            &ToolShape::Ball { radius: 0.03 },
            &Matrix3::identity(),
            &pos,
            &Vector3::zeros(),
        );
        assert!((r.depth - 0.01).abs() < 1e-12);
        assert!((r.normal - dir).norm() < 1e-12);
        assert!((r.force - dir * (K * 0.01)).norm() < 1e-8);
        assert!((r.point - (pos - dir * 0.03)).norm() < 1e-12);
    }

    #[test]
    fn forces_of_several_shapes_add_and_deepest_is_reported() {
        // A corner: floor z <= 0 and wall x <= 0.
        let shapes = [
            EnvShape::HalfSpace {
                point: [0.0; 3],
                normal: [0.0, 0.0, 1.0],
            },
            EnvShape::HalfSpace {
                point: [0.0; 3],
                normal: [1.0, 0.0, 0.0],
            },
        ];
        let env = Environment::new(&shapes, params(0.0, 0.0)).unwrap();
        let r = query(&env, &ToolShape::Point, [-0.002, 0.0, -0.001], [0.0; 3]);
        assert_vec(&r.force, [K * 0.002, 0.0, K * 0.001], 1e-9);
        assert!((r.depth - 0.002).abs() < 1e-12);
        assert_vec(&r.normal, [1.0, 0.0, 0.0], 1e-12);
    }

    #[test]
    fn tool_rotation_does_not_move_a_ball_tool() {
        let env = wall_env(params(0.0, 0.0));
        let rot = *nalgebra::Rotation3::from_euler_angles(0.3, -1.2, 2.0).matrix();
        let r = env.contact_force(
            &BALL,
            &rot,
            &Vector3::new(0.0, 0.0, 0.009),
            &Vector3::zeros(),
        );
        assert_vec(&r.force, [0.0, 0.0, K * 1e-3], 1e-9);
    }

    #[test]
    fn invalid_input_is_rejected_not_panicked_on() {
        let p = params(0.0, 0.0);
        let cases = [
            EnvShape::HalfSpace {
                point: [0.0; 3],
                normal: [0.0; 3],
            },
            EnvShape::HalfSpace {
                point: [f64::NAN, 0.0, 0.0],
                normal: [0.0, 0.0, 1.0],
            },
            EnvShape::HalfSpace {
                point: [0.0; 3],
                normal: [0.0, f64::INFINITY, 1.0],
            },
            EnvShape::Cuboid {
                center: [0.0; 3],
                half_extents: [0.1, 0.0, 0.1],
                rpy: [0.0; 3],
            },
            EnvShape::Cuboid {
                center: [0.0; 3],
                half_extents: [0.1, 0.1, 0.1],
                rpy: [0.0, f64::NAN, 0.0],
            },
            EnvShape::Ball {
                center: [0.0; 3],
                radius: -1.0,
            },
            EnvShape::Ball {
                center: [0.0; 3],
                radius: f64::NAN,
            },
        ];
        for (i, shape) in cases.iter().enumerate() {
            let ok = EnvShape::Ball {
                center: [0.0; 3],
                radius: 1.0,
            };
            match Environment::new(&[ok, *shape], p) {
                Err(ContactError::InvalidShape { index, .. }) => assert_eq!(index, 1, "case {i}"),
                other => panic!("case {i}: expected InvalidShape, got {other:?}"),
            }
        }
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let mut q = p;
            q.damping = bad;
            assert!(matches!(
                Environment::new(&[], q),
                Err(ContactError::InvalidParam {
                    field: "damping",
                    ..
                })
            ));
        }
        assert!(ToolShape::Ball { radius: -0.1 }.validate().is_err());
        assert!(ToolShape::Ball { radius: 0.1 }.validate().is_ok());
        // Non-finite tool states give no contact, and a bad radius acts as a point.
        let env = wall_env(p);
        let r = query(&env, &BALL, [0.0, 0.0, f64::NAN], [0.0; 3]);
        assert!(!r.in_contact);
        let r = query(&env, &BALL, [0.0, 0.0, -0.001], [f64::INFINITY, 0.0, 0.0]);
        assert!(!r.in_contact);
        let r = query(
            &env,
            &ToolShape::Ball { radius: f64::NAN },
            [0.0, 0.0, -0.001],
            [0.0; 3],
        );
        assert!((r.depth - 0.001).abs() < 1e-12);
    }
}
