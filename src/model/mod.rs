//! The robot model: immutable, validated, built once from a URDF.
//!
//! Entry points: [`Model::from_urdf_file`], [`Model::from_urdf_str`] (with [`BuildOptions`] for
//! `--lock`, gravity, friction), then lookups [`Model::frame_id`], [`Model::coord_index`].
//!
//! Structure (spatial_v2 style):
//! - **bodies** are the links moved by a revolute, continuous or prismatic joint (every link fixed
//!   to one of them merged in), in depth-first order from the root with `parent[i] < i`;
//! - **coordinates** are the independent moving joints. A `<mimic>` follower is a body of its own
//!   driven by its leader's coordinate, `q_body = multiplier·q_leader + offset`;
//! - **frames** are every URDF link, each attached to a body (or to the fixed base) by a constant
//!   placement.
//!
//! # Example
//! ```
//! use sensorless::model::{Model, BuildOptions};
//! let urdf = r#"<robot name="pendulum">
//!   <link name="base"/>
//!   <link name="arm"><inertial><origin xyz="0 0 -0.5"/><mass value="2"/>
//!     <inertia ixx="0.1" iyy="0.1" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
//!   <joint name="hinge" type="continuous"><parent link="base"/><child link="arm"/>
//!     <axis xyz="1 0 0"/></joint>
//! </robot>"#;
//! let model = Model::from_urdf_str(urdf, "pendulum.urdf", &BuildOptions::default()).unwrap();
//! assert_eq!(model.dof(), 1);
//! assert_eq!(model.frame_id("arm").unwrap(), 1);
//! assert!((model.bodies()[0].inertia.mass - 2.0).abs() < 1e-12);
//! ```

mod aligned;
mod collision;
pub mod layout;
mod urdf;

pub use layout::{FrictionModel, FrictionTerm, ParamLayout, Slot};

pub(crate) use aligned::AlignedBody;

pub use collision::{Collision, CollisionGeometry};
pub use urdf::BuildOptions;

use crate::error::{ModelError, UnknownName};
use crate::spatial::{Motion, SpatialInertia, Transform};
use nalgebra::{DVector, Vector3};

/// Kind of a moving joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis (URDF `revolute` or `continuous`).
    Revolute,
    /// Translation along the axis.
    Prismatic,
}

/// How a joint's axis lies in its frame: axis-aligned joints take a cheaper path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisKind {
    /// ±x.
    X,
    /// ±y.
    Y,
    /// ±z.
    Z,
    /// Any other unit vector.
    General,
}

/// A moving body: a link moved by a joint, with every link fixed to it merged in.
#[derive(Clone, Debug)]
pub struct Body {
    /// Name of the URDF link (the joint's child).
    pub name: String,
    /// Name of the URDF joint that moves it.
    pub joint_name: String,
    /// Name of that joint's URDF parent link.
    pub parent_link: String,
    /// Parent body (`None`: the fixed base).
    pub parent: Option<usize>,
    /// Pose of the joint frame (= this body's frame at q = 0) in the parent body's frame.
    pub parent_from_joint: Transform,
    /// Joint kind.
    pub kind: JointKind,
    /// Unit joint axis in the body frame.
    pub axis: Vector3<f64>,
    /// Axis classification (for axis-specialised code).
    pub axis_kind: AxisKind,
    /// Inertia about the body frame origin, in body axes (merged).
    pub inertia: SpatialInertia,
    /// Coordinate that drives this body.
    pub coord: usize,
    /// `q_body = multiplier·q[coord] + offset` (1 and 0 unless a mimic follower).
    pub multiplier: f64,
    /// See `multiplier`.
    pub offset: f64,
}

impl Body {
    /// The motion subspace `S` (unit twist of the joint) in the body frame.
    #[inline]
    pub fn subspace(&self) -> Motion {
        match self.kind {
            JointKind::Revolute => Motion::new(Vector3::zeros(), self.axis),
            JointKind::Prismatic => Motion::new(self.axis, Vector3::zeros()),
        }
    }

    /// Whether its coupling to its coordinate is not the identity (`multiplier ≠ 1` or
    /// `offset ≠ 0`). A follower with multiplier 1 and offset 0 is not caught by this: use
    /// [`Model::is_follower`] to know whether a body is a mimic follower.
    pub fn is_mimic(&self) -> bool {
        self.multiplier != 1.0 || self.offset != 0.0
    }
}

/// An independent joint coordinate.
#[derive(Clone, Debug)]
pub struct Coordinate {
    /// URDF joint name.
    pub name: String,
    /// The body moved directly by this joint (its leader body).
    pub body: usize,
    /// Joint kind.
    pub kind: JointKind,
    /// `continuous` in the URDF (angle wraps, no limits).
    pub continuous: bool,
    /// Lower limit (`None`: unlimited).
    pub lower: Option<f64>,
    /// Upper limit (`None`: unlimited).
    pub upper: Option<f64>,
    /// `<limit velocity>` (rad/s or m/s; `None`: absent or not positive).
    pub velocity_limit: Option<f64>,
    /// Viscous friction `fv` (N m s/rad or N s/m), URDF `<dynamics damping>`.
    pub viscous: f64,
    /// Coulomb friction `fc` (N m or N), URDF `<dynamics friction>`.
    pub coulomb: f64,
    /// Reflected rotor inertia (armature), from `drake:rotor_inertia` × `drake:gear_ratio`².
    pub armature: Option<f64>,
    /// The friction terms beyond viscous and Coulomb (zero unless the model's
    /// [`FrictionModel`] holds them; no URDF element carries them).
    pub extra_friction: ExtraFriction,
}

/// A joint's friction terms beyond viscous and Coulomb ([`FrictionTerm`] gives each basis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExtraFriction {
    /// Constant torque offset `fo` (N m or N; the torque sensor's bias).
    pub offset: f64,
    /// Direction dependence of the Coulomb level `fcd` (N m or N): `fc ± fcd` moving in the
    /// positive / negative direction.
    pub coulomb_asymmetry: f64,
    /// Stribeck excess `fs` (N m or N).
    pub stribeck: f64,
    /// Stribeck velocity `v_s` (rad/s or m/s) of the basis `tanh(q̇/ε)·exp(−(q̇/v_s)²)`.
    pub stribeck_velocity: f64,
}

/// The Stribeck velocity a model starts from (rad/s or m/s): `identify` searches it.
pub const DEFAULT_STRIBECK_VELOCITY: f64 = 0.1;

impl Default for ExtraFriction {
    fn default() -> Self {
        Self {
            offset: 0.0,
            coulomb_asymmetry: 0.0,
            stribeck: 0.0,
            stribeck_velocity: DEFAULT_STRIBECK_VELOCITY,
        }
    }
}

/// A named frame: every URDF link.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Link name.
    pub name: String,
    /// Body it is attached to (`None`: the fixed base).
    pub body: Option<usize>,
    /// Its pose in that body's frame.
    pub placement: Transform,
    /// Number of joints (fixed included) between it and the root link.
    pub depth: usize,
}

/// A URDF link as written (for `inspect`).
#[derive(Clone, Debug)]
pub struct LinkInfo {
    /// Link name.
    pub name: String,
    /// Mass from `<inertial>` (0 when absent).
    pub mass: f64,
    /// Centre of mass in the link frame.
    pub com: Vector3<f64>,
    /// Its `<collision>` elements, in file order (poses in the link frame).
    pub collisions: Vec<Collision>,
}

/// The immutable robot model. See the [module docs](self). Read-only from outside the crate:
/// every field has an accessor; copies with other parameters, friction or gravity come from
/// [`Model::with_params`], [`Model::with_friction`], [`Model::with_gravity`],
/// [`Model::with_payload`], which keep the derived data (aligned bodies, [`ParamLayout`]) in step.
#[derive(Clone, Debug)]
pub struct Model {
    /// `<robot name>`.
    pub(crate) name: String,
    /// File it was read from (for messages).
    pub(crate) file: String,
    /// Moving bodies in topological order (`parent[i] < i`).
    pub(crate) bodies: Vec<Body>,
    /// The same bodies in zero-configuration-aligned frames, for the mass matrix (aligned.rs).
    pub(crate) aligned: Vec<AlignedBody>,
    /// Independent coordinates, depth-first from the root.
    pub(crate) coords: Vec<Coordinate>,
    /// Every URDF link as a frame, in URDF file order.
    pub(crate) frames: Vec<Frame>,
    /// Links as written in the URDF, in file order.
    pub(crate) links: Vec<LinkInfo>,
    /// Gravity in the root frame (m/s²).
    pub(crate) gravity: Vector3<f64>,
    /// Whether joint friction (viscous + Coulomb) is part of the dynamics and of the regressor.
    pub(crate) friction: bool,
    /// Velocity scale of the smoothed Coulomb sign `tanh(q̇/ε)` (rad/s or m/s).
    pub(crate) coulomb_smoothing: f64,
    /// Non-fatal findings (non-physical inertias, missing limits), one line each.
    pub(crate) warnings: Vec<String>,
    /// The layout of π (derived from the bodies, coordinates and friction).
    pub(crate) layout: ParamLayout,
    /// The first joint whose moving subtree has no mass or inertia about its axis (then M(q) is
    /// singular): read with [`Model::massless_joint`].
    pub(crate) massless_joint: Option<String>,
}

impl Model {
    /// Reads and builds a model from a URDF file.
    ///
    /// # Errors
    /// [`ModelError`] naming the file and the element at fault.
    pub fn from_urdf_file(path: &str, opts: &BuildOptions) -> Result<Model, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            file: path.to_string(),
            source,
        })?;
        Self::from_urdf_str(&text, path, opts)
    }

    /// Builds a model from URDF text; `file` names it in messages.
    ///
    /// # Errors
    /// [`ModelError`] naming the file and the element at fault.
    pub fn from_urdf_str(text: &str, file: &str, opts: &BuildOptions) -> Result<Model, ModelError> {
        urdf::build(text, file, opts)
    }

    /// Number of independent coordinates.
    #[inline]
    pub fn dof(&self) -> usize {
        self.coords.len()
    }

    /// The moving bodies in topological order (`parent[i] < i`).
    #[inline]
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// `<robot name>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The file the model was read from (for messages).
    pub fn file(&self) -> &str {
        &self.file
    }

    /// Independent coordinates, depth-first from the root.
    #[inline]
    pub fn coords(&self) -> &[Coordinate] {
        &self.coords
    }

    /// Every URDF link as a frame, in URDF file order.
    #[inline]
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// Links as written in the URDF, in file order.
    pub fn links(&self) -> &[LinkInfo] {
        &self.links
    }

    /// Gravity in the root frame (m/s²).
    #[inline]
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Whether joint friction is part of the dynamics and of the regressor.
    #[inline]
    pub fn has_friction(&self) -> bool {
        self.friction
    }

    /// The friction model of the dynamics and the regressor.
    pub fn friction_model(&self) -> FrictionModel {
        self.layout.friction_model()
    }

    /// Velocity scale of the smoothed Coulomb sign `tanh(q̇/ε)` (rad/s or m/s).
    #[inline]
    pub fn coulomb_smoothing(&self) -> f64 {
        self.coulomb_smoothing
    }

    /// Non-fatal findings of the URDF (non-physical inertias, missing limits), one line each.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The layout of the full parameter vector π.
    #[inline]
    pub fn layout(&self) -> &ParamLayout {
        &self.layout
    }

    /// The layout for these bodies, coordinates and friction switch.
    pub(crate) fn layout_of(nbodies: usize, coords: &[Coordinate], friction: bool) -> ParamLayout {
        let arm: Vec<bool> = coords.iter().map(|c| c.armature.is_some()).collect();
        let fm = if friction {
            FrictionModel::VISCOUS_COULOMB
        } else {
            FrictionModel::NONE
        };
        ParamLayout::new(nbodies, &arm, fm)
    }

    /// Number of moving bodies (≥ dof: mimic followers are bodies too).
    #[inline]
    pub fn nbodies(&self) -> usize {
        self.bodies.len()
    }

    /// Number of parameters of the full parameter vector π ([`ParamLayout::len`]).
    pub fn nparams(&self) -> usize {
        self.layout.len()
    }

    /// The value of joint `c`'s friction term.
    fn friction_value(c: &Coordinate, term: FrictionTerm) -> f64 {
        match term {
            FrictionTerm::Viscous => c.viscous,
            FrictionTerm::Coulomb => c.coulomb,
            FrictionTerm::Offset => c.extra_friction.offset,
            FrictionTerm::CoulombAsymmetry => c.extra_friction.coulomb_asymmetry,
            FrictionTerm::Stribeck => c.extra_friction.stribeck,
        }
    }

    /// The value slot of joint `c`'s friction term.
    fn friction_value_mut(c: &mut Coordinate, term: FrictionTerm) -> &mut f64 {
        match term {
            FrictionTerm::Viscous => &mut c.viscous,
            FrictionTerm::Coulomb => &mut c.coulomb,
            FrictionTerm::Offset => &mut c.extra_friction.offset,
            FrictionTerm::CoulombAsymmetry => &mut c.extra_friction.coulomb_asymmetry,
            FrictionTerm::Stribeck => &mut c.extra_friction.stribeck,
        }
    }

    /// This model with another friction model: the layout of π changes (its friction slots are
    /// those of `friction`), terms outside `friction` are zeroed (so that the dynamics and the
    /// regressor agree), kept terms keep their values. `stribeck_velocity` (when given) sets
    /// every joint's Stribeck velocity.
    pub fn with_friction_model(
        &self,
        friction: FrictionModel,
        stribeck_velocity: Option<f64>,
    ) -> Model {
        let mut m = self.clone();
        m.friction = !friction.is_none();
        for c in m.coords.iter_mut() {
            for term in FrictionTerm::ALL {
                if !friction.contains(term) {
                    *Self::friction_value_mut(c, term) = 0.0;
                }
            }
            if let Some(v) = stribeck_velocity {
                c.extra_friction.stribeck_velocity = v;
            }
        }
        let arm: Vec<bool> = m.coords.iter().map(|c| c.armature.is_some()).collect();
        m.layout = ParamLayout::new(m.bodies.len(), &arm, friction);
        m
    }

    /// The full parameter vector π of this model (layout: [`Model::layout`]).
    pub fn params(&self) -> DVector<f64> {
        let l = &self.layout;
        let mut p = DVector::zeros(l.len());
        for (i, b) in self.bodies.iter().enumerate() {
            p.as_mut_slice()[l.body(i)].copy_from_slice(&b.inertia.to_params());
        }
        for (k, c) in self.coords.iter().enumerate() {
            for (slot, &term) in l.joint_friction(k).zip(l.friction_terms()) {
                p[slot] = Self::friction_value(c, term);
            }
            if let (Some(slot), Some(a)) = (l.armature(k), c.armature) {
                p[slot] = a;
            }
        }
        p
    }

    /// Names of the parameters of π, as interfaces.md fixes them (`link.m`, `joint.fv`, ...).
    pub fn param_names(&self) -> Vec<String> {
        let bodies: Vec<&str> = self.bodies.iter().map(|b| b.name.as_str()).collect();
        let joints: Vec<&str> = self.coords.iter().map(|c| c.name.as_str()).collect();
        self.layout.names(&bodies, &joints)
    }

    /// A copy of this model with parameters π replaced (same layout as [`Model::params`]).
    /// Used to build the "true" plant of a simulation and fitted models.
    ///
    /// # Panics
    /// If `p.len() != self.nparams()` (a programming error).
    pub fn with_params(&self, p: &DVector<f64>) -> Model {
        assert_eq!(
            p.len(),
            self.nparams(),
            "with_params: expected {} parameters",
            self.nparams()
        );
        let mut m = self.clone();
        let l = &self.layout;
        for (i, b) in m.bodies.iter_mut().enumerate() {
            b.inertia = SpatialInertia::from_params(&p.as_slice()[l.body(i)]);
        }
        m.aligned = aligned::align(&m.bodies);
        for (k, c) in m.coords.iter_mut().enumerate() {
            for (slot, &term) in l.joint_friction(k).zip(l.friction_terms()) {
                *Self::friction_value_mut(c, term) = p[slot];
            }
            if let Some(slot) = l.armature(k) {
                c.armature = Some(p[slot]);
            }
        }
        m
    }

    /// The model with a known payload rigidly added at frame `frame`: `[m]`, `[m, cx, cy, cz]`
    /// (COM in frame axes, a point mass) or `[m, cx, cy, cz, ixx, ixy, ixz, iyy, iyz, izz]`
    /// (with its rotational inertia about the COM, frame axes: what `identify --payload-at`
    /// fits).
    ///
    /// # Errors
    /// [`crate::dynamics::params::SelectionError`] (`payload`) for a malformed payload or a frame
    /// fixed to the base.
    pub fn with_payload(
        &self,
        frame: usize,
        payload: &[f64],
    ) -> Result<Model, crate::dynamics::params::SelectionError> {
        let err = |reason: String| crate::dynamics::params::SelectionError {
            key: "payload",
            reason,
        };
        if !matches!(payload.len(), 1 | 4 | 10)
            || payload.iter().any(|v| !v.is_finite())
            || payload[0] < 0.0
        {
            return Err(err(
                "expected MASS, MASS,CX,CY,CZ or those and IXX,IXY,IXZ,IYY,IYZ,IZZ (finite, mass >= 0)".into()
            ));
        }
        let com = if payload.len() >= 4 {
            Vector3::new(payload[1], payload[2], payload[3])
        } else {
            Vector3::zeros()
        };
        let f = &self.frames[frame];
        let Some(b) = f.body else {
            return Err(err(format!("frame '{}' is fixed to the base", f.name)));
        };
        let i_com = match payload {
            [_, _, _, _, xx, xy, xz, yy, yz, zz] => {
                nalgebra::Matrix3::new(*xx, *xy, *xz, *xy, *yy, *yz, *xz, *yz, *zz)
            }
            _ => nalgebra::Matrix3::zeros(),
        };
        let load = SpatialInertia::from_com(payload[0], &com, &i_com).transformed(&f.placement);
        let mut pi = self.params();
        let range = self.layout().body(b);
        let cur = SpatialInertia::from_params(&pi.as_slice()[range.clone()]).add(&load);
        pi.as_mut_slice()[range].copy_from_slice(&cur.to_params());
        Ok(self.with_params(&pi))
    }

    /// A copy with joint friction enabled or removed (`--no-friction`).
    /// Switching friction back on restores the model's friction terms (viscous + Coulomb if it
    /// had none).
    pub fn with_friction(&self, on: bool) -> Model {
        let mut m = self.clone();
        m.friction = on;
        let fm = match (on, self.friction_model()) {
            (false, _) => FrictionModel::NONE,
            (true, f) if f.is_none() => FrictionModel::VISCOUS_COULOMB,
            (true, f) => f,
        };
        let arm: Vec<bool> = m.coords.iter().map(|c| c.armature.is_some()).collect();
        m.layout = ParamLayout::new(m.bodies.len(), &arm, fm);
        m
    }

    /// A copy without armature (reflected rotor inertia) on any joint: π loses the `.ia` slots.
    pub fn without_armature(&self) -> Model {
        let mut m = self.clone();
        for c in m.coords.iter_mut() {
            c.armature = None;
        }
        m.layout = ParamLayout::new(
            m.bodies.len(),
            &vec![false; m.coords.len()],
            self.friction_model(),
        );
        m
    }

    /// A copy in which every coordinate has an armature parameter (`.ia`), 0 where the URDF gave
    /// none: what `--adapt armature` adapts on a URDF without rotor inertias.
    pub fn with_armature_slots(&self) -> Model {
        let mut m = self.clone();
        for c in m.coords.iter_mut() {
            c.armature.get_or_insert(0.0);
        }
        m.layout = Self::layout_of(m.bodies.len(), &m.coords, m.friction);
        m
    }

    /// A copy with another gravity vector.
    pub fn with_gravity(&self, g: Vector3<f64>) -> Model {
        let mut m = self.clone();
        m.gravity = g;
        m
    }

    /// Index of the frame named `name` (a URDF link).
    ///
    /// # Errors
    /// [`UnknownName`] listing the frames.
    pub fn frame_id(&self, name: &str) -> Result<usize, UnknownName> {
        self.frames
            .iter()
            .position(|f| f.name == name)
            .ok_or_else(|| {
                UnknownName::new("frame", name, self.frames.iter().map(|f| f.name.as_str()))
            })
    }

    /// Index of the coordinate of joint `name`.
    ///
    /// # Errors
    /// [`UnknownName`] listing the coordinates.
    pub fn coord_index(&self, name: &str) -> Result<usize, UnknownName> {
        self.coords
            .iter()
            .position(|c| c.name == name)
            .ok_or_else(|| {
                UnknownName::new("joint", name, self.coords.iter().map(|c| c.name.as_str()))
            })
    }

    /// The default frame: the link with the most joints between it and the root, the first in
    /// file order among equals (interfaces.md).
    pub fn default_frame(&self) -> usize {
        let mut best = 0;
        for (i, f) in self.frames.iter().enumerate() {
            if f.depth > self.frames[best].depth {
                best = i;
            }
        }
        best
    }

    /// Whether body `i` is a `<mimic>` follower (driven by another joint's coordinate).
    pub fn is_follower(&self, i: usize) -> bool {
        self.coords[self.bodies[i].coord].body != i
    }

    /// Names of the coordinates, in order.
    pub fn coord_names(&self) -> Vec<String> {
        self.coords.iter().map(|c| c.name.clone()).collect()
    }

    /// Wraps continuous-joint angles into (−π, π]; other coordinates are left as they are.
    /// Dynamics is 2π-periodic in them anyway; this keeps logged angles readable.
    pub fn wrap_angles(&self, q: &mut [f64]) {
        for (c, qi) in self.coords.iter().zip(q.iter_mut()) {
            if c.continuous {
                let w = qi.rem_euclid(std::f64::consts::TAU);
                *qi = if w > std::f64::consts::PI {
                    w - std::f64::consts::TAU
                } else {
                    w
                };
            }
        }
    }

    /// The first joint whose moving subtree has no mass or inertia about its axis, if any (a
    /// massless tool flange or camera pan): M(q) is singular, so forward dynamics (ABA,
    /// `simulate`) is undefined and refuses the model; inverse dynamics, Jacobians, the
    /// regressor and the observers are not affected.
    pub fn massless_joint(&self) -> Option<&str> {
        self.massless_joint.as_deref()
    }

    /// Total mass of every link in the URDF (kg).
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum()
    }
}
