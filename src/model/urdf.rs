//! URDF → [`Model`]: a strict pass over the XML (roxmltree), urdf-rs for the typed links and
//! joints, then the project's own validation and the fixed-joint merge.
//!
//! urdf-rs parses; the project validates. urdf-rs 0.10 is lenient where a wrong number would pass
//! silently (a token that is not a number is dropped, NaN is accepted, a missing `<inertial>`
//! becomes mass 0, a missing `<limit>` becomes `[0, 0]`), its messages name no element, and its XML
//! layer recurses on nesting depth. So the strict pass checks every number, name, element and
//! count first, with roxmltree (no recursion, every node's position kept), and records what urdf-rs
//! cannot say (which elements are present, one-sided limits, Drake's extensions, `quat_xyzw`); then
//! urdf-rs is given the `<link>` and `<joint>` elements only (`overlay_urdf_rs`) and its values
//! are the ones the model is built from. Each error names the file, the element (link or joint
//! name, and the line) and what was expected.
//!
//! # What is read
//! - `<robot name version>` (version 1.1 adds `<origin quat_xyzw>`, 1.2 makes omitted limits
//!   unlimited, as urdfdom does);
//! - `<link name>` with `<inertial>` (`<origin>`, `<mass value>`, `<inertia ixx … izz>`) and
//!   `<collision>` (`<origin>`, `<geometry>` with one `<box size>`, `<cylinder radius length>`,
//!   `<sphere radius>` or `<mesh filename scale>`; recorded as written, see [`Collision`]);
//! - `<joint name type>` of type `revolute`, `continuous`, `prismatic` or `fixed`, with `<origin>`,
//!   `<parent link>`, `<child link>`, `<axis xyz>` (default `1 0 0`, normalised), `<limit lower
//!   upper>`, `<dynamics damping friction>` (the model's `fv`, `fc`), `<mimic joint multiplier
//!   offset>`, and Drake's `rotor_inertia` / `gear_ratio` (in the joint or in a `<transmission>`)
//!   for the armature.
//!
//! Everything numeric anywhere in the file (geometry and colours included) must be finite and
//! have the right count of numbers. The numbers that enter the dynamics (origins, axes, masses,
//! inertias, friction, mimic factors) must be at most 1e9 in magnitude, so that no product in the
//! dynamics can overflow.
//!
//! # What is ignored
//! `<visual>` and `<material>` (checked for well-formed numbers only), `<gazebo>`,
//! `<safety_controller>`, `<calibration>`, `<limit effort velocity>`, and elements of other
//! namespaces other than the Drake extensions above. A `drake:joint` (Drake's planar/ball joints)
//! is refused as unsupported, never ignored.

use super::{
    AxisKind, Body, Collision, CollisionGeometry, Coordinate, Frame, JointKind, LinkInfo, Model,
};
use crate::error::ModelError;
use crate::spatial::{SpatialInertia, Transform};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use roxmltree::Node;
use std::collections::HashMap;

/// Options applied while building a model.
#[derive(Clone, Debug)]
pub struct BuildOptions {
    /// `--lock JOINT=VALUE`: moving joints turned into fixed ones at that position.
    pub locks: Vec<(String, f64)>,
    /// Gravity in the root frame.
    pub gravity: Vector3<f64>,
    /// Joint friction in the dynamics (`false` = `--no-friction`).
    pub friction: bool,
    /// Non-physical inertias are errors instead of warnings (`--strict`).
    pub strict: bool,
    /// Velocity scale ε of the smoothed Coulomb sign `tanh(q̇/ε)`.
    pub coulomb_smoothing: f64,
}

impl Default for BuildOptions {
    fn default() -> Self {
        Self {
            locks: Vec::new(),
            gravity: Vector3::new(0.0, 0.0, -9.81),
            friction: true,
            strict: false,
            coulomb_smoothing: 0.01,
        }
    }
}

/// Largest magnitude accepted for a number that enters the dynamics.
const MAX_MAGNITUDE: f64 = 1e9;

/// Largest coordinate count for which the load checks M(q) at generic configurations.
const MAX_CHECKED_DOF: usize = 500;

/// Most XML nodes a document may have (a bound on memory for hostile input; real robots have a
/// few thousand).
const MAX_NODES: u32 = 5_000_000;

/// What range a numeric attribute must lie in.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Range {
    /// Any finite number (geometry, colours, limits: they never enter the dynamics).
    Finite,
    /// Finite and at most [`MAX_MAGNITUDE`] in magnitude.
    Bounded,
    /// As `Bounded`, and not negative.
    NonNegative,
}

/// Numeric attributes: how many numbers each holds and their range, per element tag.
fn numeric_spec(tag: &str, attr: &str) -> Option<(usize, Range)> {
    use Range::*;
    Some(match (tag, attr) {
        ("origin", "xyz" | "rpy") | ("axis", "xyz") => (3, Bounded),
        ("origin", "quat_xyzw") => (4, Bounded),
        ("box", "size") | ("mesh", "scale") => (3, Finite),
        ("mass", "value")
        | ("inertia", "ixx" | "ixy" | "ixz" | "iyy" | "iyz" | "izz")
        | ("mimic", "multiplier" | "offset") => (1, Bounded),
        ("dynamics", "damping" | "friction") | ("rotor_inertia" | "gear_ratio", "value") => {
            (1, NonNegative)
        }
        ("limit", "lower" | "upper" | "effort" | "velocity")
        | ("limit", "acceleration" | "deceleration" | "jerk")
        | ("cylinder" | "capsule", "radius" | "length")
        | ("sphere", "radius")
        | (
            "safety_controller",
            "soft_lower_limit" | "soft_upper_limit" | "k_position" | "k_velocity",
        )
        | ("calibration", "rising" | "falling") => (1, Finite),
        ("color", "rgba") => (4, Finite),
        _ => return None,
    })
}

/// Parses `n` whitespace-separated numbers in `range`; `None` if the text is not that.
fn parse_numbers(text: &str, n: usize, range: Range) -> Option<Vec<f64>> {
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().ok())
        .collect::<Option<Vec<f64>>>()?;
    let ok = v.len() == n
        && v.iter().all(|x| match range {
            Range::Finite => x.is_finite(),
            Range::Bounded => x.abs() <= MAX_MAGNITUDE,
            Range::NonNegative => (0.0..=MAX_MAGNITUDE).contains(x),
        });
    ok.then_some(v)
}

/// What [`parse_numbers`] expects, in words.
fn expected_numbers(n: usize, range: Range) -> String {
    let count = if n == 1 {
        "one finite number".to_string()
    } else {
        format!("{n} finite numbers separated by spaces")
    };
    match range {
        Range::Finite => count,
        Range::Bounded => format!("{count} (each of magnitude at most {MAX_MAGNITUDE:e})"),
        Range::NonNegative => format!("{count} (not negative, at most {MAX_MAGNITUDE:e})"),
    }
}

/// The document and its file name, for messages that name the element and its line.
struct Ctx<'a, 'input> {
    file: &'a str,
    doc: &'a roxmltree::Document<'input>,
}

/// Whether `node` is one of the named top-level elements that messages are anchored to.
fn is_top(node: Node) -> bool {
    matches!(
        node.tag_name().name(),
        "link" | "joint" | "transmission" | "material" | "gazebo"
    ) && node.parent().is_some_and(|p| p.is_root() || is_robot(p))
}

fn is_robot(node: Node) -> bool {
    node.is_element()
        && node.tag_name().name() == "robot"
        && node.parent().is_some_and(|p| p.is_root())
}

impl Ctx<'_, '_> {
    fn line(&self, node: Node) -> u32 {
        self.doc.text_pos_at(node.range().start).row
    }

    /// `joint 'elbow' <origin> (line 14)`, `link 'l2' <inertial><origin> (line 9)`.
    fn describe(&self, node: Node) -> String {
        let mut tags = Vec::new();
        let mut anchor = String::from("robot");
        for a in node.ancestors().filter(|a| a.is_element()) {
            if is_top(a) {
                anchor = format!(
                    "{} '{}'",
                    a.tag_name().name(),
                    a.attribute("name").unwrap_or("?")
                );
                break;
            }
            if is_robot(a) {
                break;
            }
            tags.push(a.tag_name().name());
        }
        let path: String = tags.iter().rev().map(|t| format!("<{t}>")).collect();
        let sep = if path.is_empty() { "" } else { " " };
        format!("{anchor}{sep}{path} (line {})", self.line(node))
    }

    fn missing_attribute(&self, node: Node, attribute: &str) -> ModelError {
        ModelError::MissingAttribute {
            file: self.file.into(),
            element: self.describe(node),
            attribute: attribute.into(),
        }
    }

    /// The numbers of attribute `attr` of `node`, checked against [`numeric_spec`].
    fn numbers(&self, node: Node, attr: &str) -> Result<Option<Vec<f64>>, ModelError> {
        let Some(text) = node.attribute(attr) else {
            return Ok(None);
        };
        let (n, range) = numeric_spec(node.tag_name().name(), attr).unwrap_or((1, Range::Bounded));
        parse_numbers(text, n, range)
            .map(Some)
            .ok_or_else(|| ModelError::BadNumber {
                file: self.file.into(),
                element: self.describe(node),
                attribute: attr.into(),
                value: text.into(),
                expected: expected_numbers(n, range),
            })
    }

    fn number(&self, node: Node, attr: &str) -> Result<Option<f64>, ModelError> {
        Ok(self.numbers(node, attr)?.map(|v| v[0]))
    }

    fn required_number(&self, node: Node, attr: &str) -> Result<f64, ModelError> {
        self.number(node, attr)?
            .ok_or_else(|| self.missing_attribute(node, attr))
    }

    fn vec3(&self, node: Node, attr: &str) -> Result<Option<Vector3<f64>>, ModelError> {
        Ok(self
            .numbers(node, attr)?
            .map(|v| Vector3::new(v[0], v[1], v[2])))
    }

    /// The one child element `tag` of `node` (`None` if absent; an error if repeated).
    fn child<'a, 'i>(
        &self,
        node: Node<'a, 'i>,
        tag: &str,
    ) -> Result<Option<Node<'a, 'i>>, ModelError> {
        let mut found = node
            .children()
            .filter(|c| c.is_element() && c.tag_name().name() == tag);
        let first = found.next();
        if let Some(second) = found.next() {
            return Err(ModelError::DuplicateElement {
                file: self.file.into(),
                element: self.describe(node),
                child: tag.into(),
                line: self.line(second),
            });
        }
        Ok(first)
    }

    fn required_child<'a, 'i>(
        &self,
        node: Node<'a, 'i>,
        tag: &str,
    ) -> Result<Node<'a, 'i>, ModelError> {
        self.child(node, tag)?
            .ok_or_else(|| ModelError::MissingElement {
                file: self.file.into(),
                element: self.describe(node),
                child: tag.into(),
            })
    }

    /// The non-empty `name` attribute of a link or joint.
    fn name(&self, node: Node) -> Result<String, ModelError> {
        match node.attribute("name").map(str::trim) {
            Some(n) if !n.is_empty() => Ok(n.to_string()),
            _ => Err(ModelError::MissingAttribute {
                file: self.file.into(),
                element: format!("<{}> (line {})", node.tag_name().name(), self.line(node)),
                attribute: "name".into(),
            }),
        }
    }

    /// `<origin xyz rpy>` (or `quat_xyzw` from URDF 1.1 on); identity when absent.
    fn pose(
        &self,
        origin: Option<Node>,
        version: (u32, u32),
        warnings: &mut Vec<String>,
    ) -> Result<Transform, ModelError> {
        let Some(o) = origin else {
            return Ok(Transform::IDENTITY);
        };
        let xyz = self.vec3(o, "xyz")?.unwrap_or_else(Vector3::zeros);
        let rpy = self.vec3(o, "rpy")?;
        let quat = self.numbers(o, "quat_xyzw")?;
        let rot = match (quat, version >= (1, 1)) {
            (Some(q), true) => {
                if rpy.is_some() {
                    return Err(ModelError::Urdf {
                        file: self.file.into(),
                        reason: format!(
                            "{}: both `rpy` and `quat_xyzw` are given: use one of them",
                            self.describe(o)
                        ),
                    });
                }
                let q = Quaternion::new(q[3], q[0], q[1], q[2]);
                if q.norm().is_nan() || q.norm() <= 1e-9 {
                    return Err(ModelError::BadNumber {
                        file: self.file.into(),
                        element: self.describe(o),
                        attribute: "quat_xyzw".into(),
                        value: o.attribute("quat_xyzw").unwrap_or("").into(),
                        expected: "a non-zero quaternion x y z w".into(),
                    });
                }
                UnitQuaternion::from_quaternion(q)
                    .to_rotation_matrix()
                    .into_inner()
            }
            (q, _) => {
                if q.is_some() {
                    warnings.push(format!(
                        "{}: {}: `quat_xyzw` ignored: it needs <robot version=\"1.1\"> or later",
                        self.file,
                        self.describe(o)
                    ));
                }
                let r = rpy.unwrap_or_else(Vector3::zeros);
                Transform::from_xyz_rpy([0.0; 3], [r.x, r.y, r.z]).rot
            }
        };
        Ok(Transform::new(rot, xyz))
    }
}

/// The URDF joint types that the model supports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum UrdfKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

/// `<inertial>` as written: about the COM, in the axes of its origin.
struct RawInertial {
    origin: Transform,
    mass: f64,
    /// `ixx, ixy, ixz, iyy, iyz, izz`.
    inertia: [f64; 6],
}

struct RawLink {
    name: String,
    inertial: Option<RawInertial>,
    collisions: Vec<Collision>,
}

struct RawMimic {
    leader: String,
    multiplier: f64,
    offset: f64,
}

struct RawJoint {
    name: String,
    kind: UrdfKind,
    origin: Transform,
    parent: String,
    child: String,
    /// As written (not normalised).
    axis: Vector3<f64>,
    /// `<limit>` present: its lower and upper (`None`: unlimited on that side).
    limit: Option<(Option<f64>, Option<f64>)>,
    /// `<limit velocity>` when present, positive and finite.
    velocity_limit: Option<f64>,
    damping: f64,
    friction: f64,
    mimic: Option<RawMimic>,
    rotor_inertia: Option<f64>,
    gear_ratio: Option<f64>,
}

struct RawRobot {
    name: String,
    links: Vec<RawLink>,
    joints: Vec<RawJoint>,
    warnings: Vec<String>,
}

/// roxmltree's message with its position spelled out: `... at line 12, column 1`.
fn xml_reason(e: &roxmltree::Error) -> String {
    let p = e.pos();
    let text = e.to_string();
    let short = format!(" at {}:{}", p.row, p.col);
    let head = text.strip_suffix(&short).unwrap_or(&text);
    format!("{head} at line {}, column {}", p.row, p.col)
}

fn parsing_options<'a>() -> roxmltree::ParsingOptions<'a> {
    roxmltree::ParsingOptions {
        nodes_limit: MAX_NODES,
        ..Default::default()
    }
}

/// Parses the XML, adding declarations for undeclared namespace prefixes (`drake:` without
/// `xmlns:drake` is common and harmless).
fn declare_prefixes(text: &str, file: &str) -> Result<String, ModelError> {
    let xml_error = |e: roxmltree::Error| ModelError::Xml {
        file: file.to_string(),
        reason: xml_reason(&e),
    };
    let mut text = text.to_string();
    for _ in 0..8 {
        match roxmltree::Document::parse_with_options(&text, parsing_options()) {
            Ok(_) => return Ok(text),
            Err(roxmltree::Error::UnknownNamespace(prefix, pos)) => {
                let Some(at) = text.find("<robot") else {
                    return Err(xml_error(roxmltree::Error::UnknownNamespace(prefix, pos)));
                };
                let decl = format!(" xmlns:{prefix}=\"urn:sensorless:undeclared:{prefix}\"");
                text.insert_str(at + "<robot".len(), &decl);
            }
            Err(e) => return Err(xml_error(e)),
        }
    }
    roxmltree::Document::parse_with_options(&text, parsing_options()).map_err(xml_error)?;
    Ok(text)
}

/// Every numeric attribute anywhere in the document, checked before anything is trusted.
fn check_all_numbers(ctx: &Ctx, root: Node) -> Result<(), ModelError> {
    for node in root.descendants().filter(|n| n.is_element()) {
        let tag = node.tag_name().name();
        for attr in node.attributes() {
            if numeric_spec(tag, attr.name()).is_some() {
                ctx.numbers(node, attr.name())?;
            }
        }
    }
    Ok(())
}

fn read_link(
    ctx: &Ctx,
    node: Node,
    version: (u32, u32),
    w: &mut Vec<String>,
) -> Result<RawLink, ModelError> {
    let name = ctx.name(node)?;
    let inertial = match ctx.child(node, "inertial")? {
        None => None,
        Some(i) => {
            let origin = ctx.pose(ctx.child(i, "origin")?, version, w)?;
            let mass = ctx.required_number(ctx.required_child(i, "mass")?, "value")?;
            let t = ctx.required_child(i, "inertia")?;
            let mut inertia = [0.0; 6];
            for (v, a) in inertia
                .iter_mut()
                .zip(["ixx", "ixy", "ixz", "iyy", "iyz", "izz"])
            {
                *v = ctx.required_number(t, a)?;
            }
            Some(RawInertial {
                origin,
                mass,
                inertia,
            })
        }
    };
    let mut collisions = Vec::new();
    for c in node
        .children()
        .filter(|c| c.is_element() && c.tag_name().name() == "collision")
    {
        if let Some(col) = read_collision(ctx, c, version, w)? {
            collisions.push(col);
        }
    }
    Ok(RawLink {
        name,
        inertial,
        collisions,
    })
}

/// One `<collision>`: its origin and the one shape in its `<geometry>`. A shape URDF does not
/// define (e.g. `<capsule>`, a urdfdom extension) is skipped with a warning.
fn read_collision(
    ctx: &Ctx,
    node: Node,
    version: (u32, u32),
    w: &mut Vec<String>,
) -> Result<Option<Collision>, ModelError> {
    let origin = ctx.pose(ctx.child(node, "origin")?, version, w)?;
    let geometry = ctx.required_child(node, "geometry")?;
    let mut shapes = geometry.children().filter(|c| c.is_element());
    let Some(shape) = shapes.next() else {
        return Err(ModelError::MissingElement {
            file: ctx.file.into(),
            element: ctx.describe(geometry),
            child: "box|cylinder|sphere|mesh".into(),
        });
    };
    if let Some(second) = shapes.next() {
        return Err(ModelError::DuplicateElement {
            file: ctx.file.into(),
            element: ctx.describe(geometry),
            child: second.tag_name().name().into(),
            line: ctx.line(second),
        });
    }
    let positive = |attr: &str| -> Result<f64, ModelError> {
        let v = ctx.required_number(shape, attr)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(ModelError::BadNumber {
                file: ctx.file.into(),
                element: ctx.describe(shape),
                attribute: attr.into(),
                value: shape.attribute(attr).unwrap_or("").into(),
                expected: "a positive number".into(),
            })
        }
    };
    let geometry = match shape.tag_name().name() {
        "box" => {
            let size = ctx
                .vec3(shape, "size")?
                .ok_or_else(|| ctx.missing_attribute(shape, "size"))?;
            if size.iter().any(|&v| v <= 0.0) {
                return Err(ModelError::BadNumber {
                    file: ctx.file.into(),
                    element: ctx.describe(shape),
                    attribute: "size".into(),
                    value: shape.attribute("size").unwrap_or("").into(),
                    expected: "3 positive numbers separated by spaces".into(),
                });
            }
            CollisionGeometry::Box { size }
        }
        "cylinder" => CollisionGeometry::Cylinder {
            radius: positive("radius")?,
            length: positive("length")?,
        },
        "sphere" => CollisionGeometry::Sphere {
            radius: positive("radius")?,
        },
        "mesh" => {
            let filename = match shape.attribute("filename").map(str::trim) {
                Some(f) if !f.is_empty() => f.to_string(),
                _ => return Err(ctx.missing_attribute(shape, "filename")),
            };
            let scale = ctx
                .vec3(shape, "scale")?
                .unwrap_or_else(|| Vector3::new(1.0, 1.0, 1.0));
            if scale.iter().any(|&v| v == 0.0) {
                return Err(ModelError::BadNumber {
                    file: ctx.file.into(),
                    element: ctx.describe(shape),
                    attribute: "scale".into(),
                    value: shape.attribute("scale").unwrap_or("").into(),
                    expected: "3 non-zero numbers separated by spaces".into(),
                });
            }
            CollisionGeometry::Mesh { filename, scale }
        }
        other => {
            w.push(format!(
                "{}: {}: <{other}> is not a URDF collision shape: ignored",
                ctx.file,
                ctx.describe(shape)
            ));
            return Ok(None);
        }
    };
    Ok(Some(Collision {
        name: node.attribute("name").map(str::to_string),
        origin,
        geometry,
        line: ctx.line(node),
    }))
}

/// `value` of a Drake extension element (`drake:rotor_inertia value=..`) among `node`'s children.
fn drake_value(ctx: &Ctx, node: Node, tag: &str) -> Result<Option<f64>, ModelError> {
    for c in node
        .descendants()
        .filter(|c| c.is_element() && c.tag_name().name() == tag)
    {
        if let Some(v) = ctx.number(c, "value")? {
            return Ok(Some(v));
        }
    }
    Ok(None)
}

fn read_joint(
    ctx: &Ctx,
    node: Node,
    version: (u32, u32),
    w: &mut Vec<String>,
) -> Result<RawJoint, ModelError> {
    let name = ctx.name(node)?;
    let kind = match node.attribute("type").map(str::trim) {
        Some("revolute") => UrdfKind::Revolute,
        Some("continuous") => UrdfKind::Continuous,
        Some("prismatic") => UrdfKind::Prismatic,
        Some("fixed") => UrdfKind::Fixed,
        Some(other) => {
            return Err(ModelError::UnsupportedJoint {
                file: ctx.file.into(),
                joint: name,
                kind: other.into(),
            })
        }
        None => return Err(ctx.missing_attribute(node, "type")),
    };
    let link_of = |tag: &str| -> Result<String, ModelError> {
        let c = ctx.required_child(node, tag)?;
        match c.attribute("link").map(str::trim) {
            Some(l) if !l.is_empty() => Ok(l.to_string()),
            _ => Err(ctx.missing_attribute(c, "link")),
        }
    };
    let parent = link_of("parent")?;
    let child = link_of("child")?;
    let origin = ctx.pose(ctx.child(node, "origin")?, version, w)?;
    let axis = match ctx.child(node, "axis")? {
        None => Vector3::x(),
        Some(a) => ctx
            .vec3(a, "xyz")?
            .ok_or_else(|| ctx.missing_attribute(a, "xyz"))?,
    };
    let velocity_limit = match ctx.child(node, "limit")? {
        None => None,
        Some(l) => ctx
            .number(l, "velocity")?
            .filter(|v| v.is_finite() && *v > 0.0),
    };
    let limit = match ctx.child(node, "limit")? {
        None => None,
        Some(l) => {
            let lower = ctx.number(l, "lower")?;
            let upper = ctx.number(l, "upper")?;
            if version >= (1, 2) {
                Some((lower, upper))
            } else {
                if lower.is_none()
                    && upper.is_none()
                    && matches!(kind, UrdfKind::Revolute | UrdfKind::Prismatic)
                {
                    w.push(format!(
                        "{}: joint '{name}': <limit> has neither lower nor upper: its range is [0, 0] (the URDF default before version 1.2)",
                        ctx.file
                    ));
                }
                Some((Some(lower.unwrap_or(0.0)), Some(upper.unwrap_or(0.0))))
            }
        }
    };
    let (damping, friction) = match ctx.child(node, "dynamics")? {
        None => (0.0, 0.0),
        Some(d) => (
            ctx.number(d, "damping")?.unwrap_or(0.0),
            ctx.number(d, "friction")?.unwrap_or(0.0),
        ),
    };
    let mimic = match ctx.child(node, "mimic")? {
        None => None,
        Some(m) => Some(RawMimic {
            leader: match m.attribute("joint").map(str::trim) {
                Some(j) if !j.is_empty() => j.to_string(),
                _ => return Err(ctx.missing_attribute(m, "joint")),
            },
            multiplier: ctx.number(m, "multiplier")?.unwrap_or(1.0),
            offset: ctx.number(m, "offset")?.unwrap_or(0.0),
        }),
    };
    Ok(RawJoint {
        name,
        kind,
        origin,
        parent,
        child,
        axis,
        limit,
        velocity_limit,
        damping,
        friction,
        mimic,
        rotor_inertia: drake_value(ctx, node, "rotor_inertia")?,
        gear_ratio: drake_value(ctx, node, "gear_ratio")?,
    })
}

/// The document as the model needs it: every check that only needs the text is done here.
fn read_robot(ctx: &Ctx) -> Result<RawRobot, ModelError> {
    let root = ctx.doc.root_element();
    if root.tag_name().name() != "robot" {
        return Err(ModelError::Urdf {
            file: ctx.file.into(),
            reason: format!(
                "root element is <{}>, expected <robot>",
                root.tag_name().name()
            ),
        });
    }
    if let Some(x) = root.descendants().find(|n| {
        n.is_element()
            && n.tag_name()
                .namespace()
                .is_some_and(|ns| ns.contains("xacro"))
    }) {
        return Err(ModelError::Urdf {
            file: ctx.file.into(),
            reason: format!(
                "this is a xacro file (<xacro:{}> at line {}): expand it to URDF first, e.g. `xacro robot.urdf.xacro > robot.urdf`",
                x.tag_name().name(),
                ctx.line(x)
            ),
        });
    }
    check_all_numbers(ctx, root)?;
    let version = root
        .attribute("version")
        .and_then(|v| {
            let (a, b) = v.trim().split_once('.')?;
            Some((a.parse().ok()?, b.parse().ok()?))
        })
        .unwrap_or((1, 0));
    let ns = root.tag_name().namespace();
    let mut warnings = Vec::new();
    let mut links = Vec::new();
    let mut joints: Vec<RawJoint> = Vec::new();
    let mut link_names: HashMap<String, ()> = HashMap::new();
    let mut joint_names: HashMap<String, usize> = HashMap::new();
    for node in root.children().filter(|n| n.is_element()) {
        let tag = node.tag_name().name();
        let foreign = node.tag_name().namespace() != ns;
        match (tag, foreign) {
            ("link", false) => {
                let l = read_link(ctx, node, version, &mut warnings)?;
                if link_names.insert(l.name.clone(), ()).is_some() {
                    return Err(ModelError::DuplicateName {
                        file: ctx.file.into(),
                        kind: "link",
                        name: l.name,
                    });
                }
                links.push(l);
            }
            ("joint", false) => {
                let j = read_joint(ctx, node, version, &mut warnings)?;
                if joint_names.insert(j.name.clone(), joints.len()).is_some() {
                    return Err(ModelError::DuplicateName {
                        file: ctx.file.into(),
                        kind: "joint",
                        name: j.name,
                    });
                }
                joints.push(j);
            }
            ("joint", true) => {
                // Drake's <drake:joint type="planar|ball|..."> connects links too: never ignore it.
                return Err(ModelError::UnsupportedJoint {
                    file: ctx.file.into(),
                    joint: node.attribute("name").unwrap_or("?").into(),
                    kind: format!(
                        "{}:joint {}",
                        node.lookup_prefix(node.tag_name().namespace().unwrap_or(""))
                            .unwrap_or("?"),
                        node.attribute("type").unwrap_or("?")
                    ),
                });
            }
            _ => {}
        }
    }
    // Drake also puts rotor inertia and gear ratio in <transmission><actuator>.
    for tr in root
        .children()
        .filter(|n| n.is_element() && n.tag_name().name() == "transmission")
    {
        let joint = tr
            .children()
            .find(|c| c.is_element() && c.tag_name().name() == "joint")
            .and_then(|c| c.attribute("name"));
        let Some(&ji) = joint.and_then(|j| joint_names.get(j.trim())) else {
            continue;
        };
        let ri = drake_value(ctx, tr, "rotor_inertia")?;
        let gr = drake_value(ctx, tr, "gear_ratio")?;
        let j = &mut joints[ji];
        j.rotor_inertia = j.rotor_inertia.or(ri);
        j.gear_ratio = j.gear_ratio.or(gr);
    }
    Ok(RawRobot {
        name: root.attribute("name").unwrap_or("").to_string(),
        links,
        joints,
        warnings,
    })
}

/// The rigid motion of a joint of `kind` about/along the unit `axis` by `q`.
pub(crate) fn joint_motion(kind: JointKind, axis: &Vector3<f64>, q: f64) -> Transform {
    match kind {
        JointKind::Revolute => Transform::new(Transform::rotation_about(axis, q), Vector3::zeros()),
        JointKind::Prismatic => Transform::new(Matrix3::identity(), axis * q),
    }
}

fn classify_axis(a: &Vector3<f64>) -> AxisKind {
    let eps = 1e-12;
    if a.y.abs() < eps && a.z.abs() < eps {
        AxisKind::X
    } else if a.x.abs() < eps && a.z.abs() < eps {
        AxisKind::Y
    } else if a.x.abs() < eps && a.y.abs() < eps {
        AxisKind::Z
    } else {
        AxisKind::General
    }
}

/// The options that come from a program rather than a file are checked too.
fn check_options(file: &str, opts: &BuildOptions) -> Result<(), ModelError> {
    let bad = |reason: String| {
        Err(ModelError::BadOption {
            file: file.into(),
            reason,
        })
    };
    if !opts.gravity.iter().all(|g| g.is_finite()) {
        return bad(format!(
            "gravity [{}, {}, {}] is not finite",
            opts.gravity.x, opts.gravity.y, opts.gravity.z
        ));
    }
    if !(opts.coulomb_smoothing >= 0.0 && opts.coulomb_smoothing.is_finite()) {
        return bad(format!(
            "Coulomb smoothing {} is not a finite number >= 0",
            opts.coulomb_smoothing
        ));
    }
    for (name, v) in &opts.locks {
        if !v.is_finite() {
            return Err(ModelError::BadLock {
                file: file.into(),
                joint: name.clone(),
                reason: format!("value {v} is not finite"),
            });
        }
    }
    Ok(())
}

/// The links of the loop that `start` is on or below, parent to child.
fn find_loop(start: usize, parent_link: &dyn Fn(usize) -> Option<usize>) -> Vec<usize> {
    let mut seen: HashMap<usize, usize> = HashMap::new();
    let mut path = Vec::new();
    let mut l = start;
    loop {
        if let Some(&at) = seen.get(&l) {
            let mut cycle = path[at..].to_vec();
            cycle.reverse();
            return cycle;
        }
        seen.insert(l, path.len());
        path.push(l);
        match parent_link(l) {
            Some(p) => l = p,
            None => return Vec::new(),
        }
    }
}

/// The first coordinate whose column of M(q) depends on the earlier ones at two generic
/// configurations: M would be singular everywhere (e.g. two coincident axes with nothing massive
/// between them), though every subtree has inertia about its own axis.
fn dependent_coordinate(bodies: &[Body], coords: &[Coordinate]) -> Option<usize> {
    let at = |seed: f64| -> Option<usize> {
        let nb = bodies.len();
        let n = coords.len();
        let q: Vec<f64> = (0..n)
            .map(|k| {
                let s = ((k as f64 + 1.0) * seed).sin();
                match coords[k].kind {
                    JointKind::Revolute => 3.0 * s,
                    JointKind::Prismatic => 0.3 * s,
                }
            })
            .collect();
        let x: Vec<Transform> = bodies
            .iter()
            .map(|b| {
                let qb = b.multiplier * q[b.coord] + b.offset;
                b.parent_from_joint
                    .compose(&joint_motion(b.kind, &b.axis, qb))
            })
            .collect();
        let mut ic: Vec<SpatialInertia> = bodies.iter().map(|b| b.inertia).collect();
        for i in (0..nb).rev() {
            if let Some(p) = bodies[i].parent {
                let moved = ic[i].transformed(&x[i]);
                ic[p] = ic[p].add(&moved);
            }
        }
        let mut m = vec![0.0; n * n];
        for i in 0..nb {
            let mut f = ic[i].mul_motion(&bodies[i].subspace());
            let (ci, mi) = (bodies[i].coord, bodies[i].multiplier);
            let mut j = i;
            loop {
                let (cj, mj) = (bodies[j].coord, bodies[j].multiplier);
                let v = mi * mj * bodies[j].subspace().dot(&f);
                m[ci * n + cj] += v;
                if j != i {
                    m[cj * n + ci] += v;
                }
                let Some(p) = bodies[j].parent else { break };
                f = x[j].act_force(&f);
                j = p;
            }
        }
        for (k, c) in coords.iter().enumerate() {
            m[k * n + k] += c.armature.unwrap_or(0.0).max(0.0);
        }
        // Cholesky, in coordinate order: the first pivot that vanishes against its diagonal.
        for k in 0..n {
            let diag = m[k * n + k];
            let d = diag - (0..k).map(|j| m[k * n + j].powi(2)).sum::<f64>();
            if d.is_nan() || d <= 1e-9 * diag.abs() || d <= 0.0 {
                return Some(k);
            }
            let s = d.sqrt();
            m[k * n + k] = s;
            for r in k + 1..n {
                let v = m[r * n + k] - (0..k).map(|j| m[r * n + j] * m[k * n + j]).sum::<f64>();
                m[r * n + k] = v / s;
            }
        }
        None
    };
    let first = at(0.618_033_988_749_895)?;
    at(1.324_717_957_244_746).map(|_| first)
}

pub(super) fn build(text: &str, file: &str, opts: &BuildOptions) -> Result<Model, ModelError> {
    check_options(file, opts)?;
    let text = declare_prefixes(text, file)?;
    let doc = roxmltree::Document::parse_with_options(&text, parsing_options()).map_err(|e| {
        ModelError::Xml {
            file: file.to_string(),
            reason: xml_reason(&e),
        }
    })?;
    let mut robot = read_robot(&Ctx { file, doc: &doc })?;
    overlay_urdf_rs(&mut robot, &text, &doc, file)?;
    assemble(robot, file, opts)
}

/// urdf-rs parses the links and joints, and its typed values are the ones the model is built
/// from; the strict pass above has already checked every number, name and element it reads
/// (urdf-rs alone drops bad tokens and accepts NaN). It is given the `<link>` and `<joint>`
/// elements only: what dynamics ignores (`<gazebo>`, `<transmission>`, ...) cannot reach its
/// recursive XML layer, and elements nested implausibly deep inside a link or joint are refused.
fn overlay_urdf_rs(
    robot: &mut RawRobot,
    text: &str,
    doc: &roxmltree::Document,
    file: &str,
) -> Result<(), ModelError> {
    const MAX_DEPTH: usize = 64;
    let root = doc.root_element();
    if !root.children().any(|n| n.is_element()) {
        return Ok(()); // nothing to parse: `assemble` says what is missing
    }
    let mut kept = String::with_capacity(text.len());
    let open_end = root
        .first_child()
        .map(|c| c.range().start)
        .unwrap_or(root.range().end);
    kept.push_str(&text[root.range().start..open_end]);
    for node in root.children().filter(|n| n.is_element()) {
        let tag = node.tag_name().name();
        if (tag == "link" || tag == "joint")
            && node.tag_name().namespace() == root.tag_name().namespace()
        {
            let deepest = node
                .descendants()
                .map(|d| d.ancestors().count())
                .max()
                .unwrap_or(0);
            if deepest > MAX_DEPTH {
                return Err(ModelError::Urdf {
                    file: file.into(),
                    reason: format!(
                        "{tag} '{}' nests elements more than {MAX_DEPTH} levels deep",
                        node.attribute("name").unwrap_or("?")
                    ),
                });
            }
            kept.push_str(&text[node.range()]);
            kept.push('\n');
        }
    }
    kept.push_str("</robot>\n");
    let parsed = match std::panic::catch_unwind(|| urdf_rs::read_from_string(&kept)) {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => {
            return Err(ModelError::Urdf {
                file: file.into(),
                reason: e.to_string(),
            })
        }
        Err(_) => {
            return Err(ModelError::Urdf {
                file: file.into(),
                reason: "urdf-rs failed on this document".into(),
            })
        }
    };
    // quat_xyzw (URDF 1.1) is unknown to urdf-rs: poses written that way keep the strict pass's
    let quaternions = text.contains("quat_xyzw");
    let pose = |p: &urdf_rs::Pose| Transform::from_xyz_rpy(p.xyz.0, p.rpy.0);
    let links: HashMap<&str, &urdf_rs::Link> =
        parsed.links.iter().map(|l| (l.name.as_str(), l)).collect();
    for l in robot.links.iter_mut() {
        let (Some(inertial), Some(ul)) = (l.inertial.as_mut(), links.get(l.name.as_str())) else {
            continue;
        };
        let i = &ul.inertial.inertia;
        inertial.mass = ul.inertial.mass.value;
        inertial.inertia = [i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
        if !quaternions {
            inertial.origin = pose(&ul.inertial.origin);
        }
    }
    let joints: HashMap<&str, &urdf_rs::Joint> =
        parsed.joints.iter().map(|j| (j.name.as_str(), j)).collect();
    for j in robot.joints.iter_mut() {
        let Some(uj) = joints.get(j.name.as_str()) else {
            continue;
        };
        if !quaternions {
            j.origin = pose(&uj.origin);
        }
        j.axis = Vector3::from(uj.axis.xyz.0);
        j.parent = uj.parent.link.trim().to_string();
        j.child = uj.child.link.trim().to_string();
        if let Some((lower, upper)) = j.limit.as_mut() {
            // presence per side comes from the strict pass (URDF 1.2 allows one-sided limits)
            *lower = lower.map(|_| uj.limit.lower);
            *upper = upper.map(|_| uj.limit.upper);
        }
        if let Some(d) = &uj.dynamics {
            j.damping = d.damping;
            j.friction = d.friction;
        }
        if let (Some(m), Some(um)) = (j.mimic.as_mut(), &uj.mimic) {
            m.multiplier = um.multiplier.unwrap_or(1.0);
            m.offset = um.offset.unwrap_or(0.0);
        }
    }
    Ok(())
}

/// Tree shape, kinds, mimic, locks, fixed-joint merge, coordinates and the mass-matrix checks.
fn assemble(robot: RawRobot, file: &str, opts: &BuildOptions) -> Result<Model, ModelError> {
    let mut warnings = robot.warnings;
    if robot.links.is_empty() {
        return Err(ModelError::NoLinks { file: file.into() });
    }

    // ---- links
    let link_index: HashMap<&str, usize> = robot
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();
    let mut link_inertia = Vec::with_capacity(robot.links.len());
    let mut links = Vec::with_capacity(robot.links.len());
    for l in &robot.links {
        let (mass, com, inertia) = match &l.inertial {
            Some(ri) => {
                let [ixx, ixy, ixz, iyy, iyz, izz] = ri.inertia;
                let m = ri.mass;
                if m < 0.0 {
                    return Err(ModelError::InvalidInertia {
                        file: file.into(),
                        link: l.name.clone(),
                        reason: format!("negative mass {m}"),
                    });
                }
                let i_local = Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz);
                let o = &ri.origin;
                let i_com = o.rot * i_local * o.rot.transpose();
                let check = if m > 0.0 {
                    crate::spatial::physical_check_com(m, &i_com, 1e-9)
                } else if i_local.iter().any(|&v| v != 0.0) {
                    Err("mass 0 with a non-zero rotational inertia".to_string())
                } else {
                    Ok(())
                };
                if let Err(reason) = check {
                    if opts.strict {
                        return Err(ModelError::InvalidInertia {
                            file: file.into(),
                            link: l.name.clone(),
                            reason,
                        });
                    }
                    warnings.push(format!(
                        "{file}: link '{}': <inertial> is not physical: {reason}",
                        l.name
                    ));
                }
                (m, o.trans, SpatialInertia::from_com(m, &o.trans, &i_com))
            }
            None => (0.0, Vector3::zeros(), SpatialInertia::ZERO),
        };
        links.push(LinkInfo {
            name: l.name.clone(),
            mass,
            com,
            collisions: l.collisions.clone(),
        });
        link_inertia.push(inertia);
    }

    // ---- joints: existence, single parent
    let nl = robot.links.len();
    let mut parent_joint: Vec<Option<usize>> = vec![None; nl];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); nl];
    let mut joint_child = Vec::with_capacity(robot.joints.len());
    for (ji, j) in robot.joints.iter().enumerate() {
        let unknown = |role: &'static str, link: &str| ModelError::UnknownLink {
            file: file.into(),
            joint: j.name.clone(),
            role,
            link: link.into(),
        };
        let p = *link_index
            .get(j.parent.as_str())
            .ok_or_else(|| unknown("parent", &j.parent))?;
        let c = *link_index
            .get(j.child.as_str())
            .ok_or_else(|| unknown("child", &j.child))?;
        if let Some(first) = parent_joint[c] {
            return Err(ModelError::TwoParents {
                file: file.into(),
                link: j.child.clone(),
                first: robot.joints[first].name.clone(),
                second: j.name.clone(),
            });
        }
        parent_joint[c] = Some(ji);
        children[p].push(ji);
        joint_child.push(c);
    }
    let parent_link =
        |l: usize| parent_joint[l].map(|j| link_index[robot.joints[j].parent.as_str()]);
    let loop_error = |start: usize| {
        let cycle = find_loop(start, &parent_link);
        let joint = cycle
            .first()
            .and_then(|&l| parent_joint[l])
            .map(|j| robot.joints[j].name.clone())
            .unwrap_or_default();
        ModelError::KinematicLoop {
            file: file.into(),
            joint,
            links: cycle.iter().map(|&l| robot.links[l].name.clone()).collect(),
        }
    };
    let roots: Vec<usize> = (0..nl).filter(|&l| parent_joint[l].is_none()).collect();
    if roots.is_empty() {
        return Err(loop_error(0));
    }
    if roots.len() > 1 {
        return Err(ModelError::RootCount {
            file: file.into(),
            links: roots.iter().map(|&l| robot.links[l].name.clone()).collect(),
        });
    }
    let root = roots[0];

    // ---- locks
    let lock_of: HashMap<&str, f64> = opts.locks.iter().map(|(n, v)| (n.as_str(), *v)).collect();
    for (name, v) in &opts.locks {
        match robot.joints.iter().find(|j| &j.name == name) {
            None => {
                return Err(ModelError::BadLock {
                    file: file.into(),
                    joint: name.clone(),
                    reason: "no joint of that name".into(),
                })
            }
            Some(j) if j.kind == UrdfKind::Fixed => {
                return Err(ModelError::BadLock {
                    file: file.into(),
                    joint: name.clone(),
                    reason: "the joint is fixed already".into(),
                })
            }
            Some(j) => {
                if let (UrdfKind::Revolute | UrdfKind::Prismatic, Some((lo, hi))) =
                    (j.kind, j.limit)
                {
                    if lo.is_some_and(|lo| *v < lo) || hi.is_some_and(|hi| *v > hi) {
                        warnings.push(format!(
                            "{file}: --lock {name}={v}: outside the joint's limits [{}, {}]",
                            lo.map_or("-inf".into(), |x| x.to_string()),
                            hi.map_or("inf".into(), |x| x.to_string())
                        ));
                    }
                }
            }
        }
    }

    // ---- joint kinds, axes, limits, mimic
    let joint_by_name: HashMap<&str, usize> = robot
        .joints
        .iter()
        .enumerate()
        .map(|(i, j)| (j.name.as_str(), i))
        .collect();
    struct JointData {
        kind: Option<JointKind>, // None = fixed
        continuous: bool,
        axis: Vector3<f64>,
        lock: Option<f64>,
        mimic: Option<(usize, f64, f64)>,
    }
    let mut jdata = Vec::with_capacity(robot.joints.len());
    for j in &robot.joints {
        let kind = match j.kind {
            UrdfKind::Revolute | UrdfKind::Continuous => Some(JointKind::Revolute),
            UrdfKind::Prismatic => Some(JointKind::Prismatic),
            UrdfKind::Fixed => None,
        };
        let axis = if kind.is_some() {
            let n = j.axis.norm();
            if n.is_nan() || n < 1e-12 {
                return Err(ModelError::ZeroAxis {
                    file: file.into(),
                    joint: j.name.clone(),
                });
            }
            j.axis / n
        } else {
            j.axis
        };
        let continuous = j.kind == UrdfKind::Continuous;
        if let (Some(_), false, Some((Some(lower), Some(upper)))) = (kind, continuous, j.limit) {
            if lower > upper {
                return Err(ModelError::BadLimits {
                    file: file.into(),
                    joint: j.name.clone(),
                    lower,
                    upper,
                });
            }
        }
        let mimic = match (&j.mimic, kind) {
            (Some(m), Some(_)) => {
                let bad = |reason: &str| ModelError::BadMimic {
                    file: file.into(),
                    joint: j.name.clone(),
                    leader: m.leader.clone(),
                    reason: reason.into(),
                };
                let leader = *joint_by_name
                    .get(m.leader.as_str())
                    .ok_or_else(|| bad("no joint of that name"))?;
                let lj = &robot.joints[leader];
                if leader == joint_by_name[j.name.as_str()] {
                    return Err(bad("a joint cannot mimic itself"));
                }
                if lj.kind == UrdfKind::Fixed {
                    return Err(bad("the leader is a fixed joint"));
                }
                if lj.mimic.is_some() {
                    return Err(bad("the leader is itself a mimic follower"));
                }
                Some((leader, m.multiplier, m.offset))
            }
            (Some(m), None) => {
                warnings.push(format!(
                    "{file}: joint '{}': <mimic joint='{}'> ignored: the joint is fixed",
                    j.name, m.leader
                ));
                None
            }
            _ => None,
        };
        jdata.push(JointData {
            kind,
            continuous,
            axis,
            lock: lock_of.get(j.name.as_str()).copied(),
            mimic,
        });
    }
    // A locked leader locks its followers at the corresponding position.
    for ji in 0..jdata.len() {
        if let Some((leader, mult, off)) = jdata[ji].mimic {
            if let Some(v) = jdata[leader].lock {
                if jdata[ji].lock.is_none() {
                    jdata[ji].lock = Some(mult * v + off);
                }
            }
        }
    }

    // ---- depth-first walk from the root: bodies, frames, merges
    let mut bodies: Vec<Body> = Vec::new();
    let mut body_of_joint: Vec<Option<usize>> = vec![None; robot.joints.len()];
    let mut frames: Vec<Option<Frame>> = vec![None; nl];
    frames[root] = Some(Frame {
        name: robot.links[root].name.clone(),
        body: None,
        placement: Transform::IDENTITY,
        depth: 0,
    });
    // Stack of joints still to walk: (joint, owning body of its parent link, pose of the parent
    // link in that body's frame, depth of the parent link). A joint is processed when popped and
    // its child's joints are pushed in reverse, so bodies come out in depth-first pre-order with
    // children in file order, and parent[i] < i.
    let mut visited = vec![false; nl];
    visited[root] = true;
    let mut stack: Vec<(usize, Option<usize>, Transform, usize)> = children[root]
        .iter()
        .rev()
        .map(|&ji| (ji, None, Transform::IDENTITY, 0))
        .collect();
    while let Some((ji, body, body_from_link, depth)) = stack.pop() {
        let j = &robot.joints[ji];
        let d = &jdata[ji];
        let child = joint_child[ji];
        if visited[child] {
            return Err(loop_error(child));
        }
        visited[child] = true;
        let origin = body_from_link.compose(&j.origin);
        let (child_body, child_pose) = match (d.kind, d.lock) {
            (Some(kind), None) => {
                let b = bodies.len();
                body_of_joint[ji] = Some(b);
                bodies.push(Body {
                    name: j.child.clone(),
                    joint_name: j.name.clone(),
                    parent_link: j.parent.clone(),
                    parent: body,
                    parent_from_joint: origin,
                    kind,
                    axis: d.axis,
                    axis_kind: classify_axis(&d.axis),
                    inertia: link_inertia[child],
                    coord: usize::MAX,
                    multiplier: 1.0,
                    offset: 0.0,
                });
                (Some(b), Transform::IDENTITY)
            }
            (kind, lock) => {
                let placement = match (kind, lock) {
                    (Some(k), Some(v)) => origin.compose(&joint_motion(k, &d.axis, v)),
                    _ => origin,
                };
                if let Some(b) = body {
                    let merged = link_inertia[child].transformed(&placement);
                    bodies[b].inertia = bodies[b].inertia.add(&merged);
                }
                (body, placement)
            }
        };
        frames[child] = Some(Frame {
            name: j.child.clone(),
            body: child_body,
            placement: child_pose,
            depth: depth + 1,
        });
        for &cj in children[child].iter().rev() {
            stack.push((cj, child_body, child_pose, depth + 1));
        }
    }
    if let Some(l) = visited.iter().position(|v| !v) {
        return Err(loop_error(l));
    }

    // ---- coordinates
    let mut coords: Vec<Coordinate> = Vec::new();
    for b in 0..bodies.len() {
        let ji = joint_by_name[bodies[b].joint_name.as_str()];
        if jdata[ji].mimic.is_some() {
            continue;
        }
        let j = &robot.joints[ji];
        let continuous = jdata[ji].continuous;
        let (lower, upper) = match (continuous, j.limit) {
            (false, Some((lo, hi))) => (lo, hi),
            (false, None) => {
                warnings.push(format!(
                    "{file}: joint '{}': no <limit>: treated as unlimited",
                    j.name
                ));
                (None, None)
            }
            (true, _) => (None, None),
        };
        let armature = j
            .rotor_inertia
            .map(|ri| ri * j.gear_ratio.unwrap_or(1.0).powi(2));
        bodies[b].coord = coords.len();
        coords.push(Coordinate {
            name: j.name.clone(),
            body: b,
            kind: bodies[b].kind,
            continuous,
            lower,
            upper,
            velocity_limit: j.velocity_limit,
            viscous: j.damping,
            coulomb: j.friction,
            armature,
        });
    }
    for b in 0..bodies.len() {
        let ji = joint_by_name[bodies[b].joint_name.as_str()];
        if let Some((leader, mult, off)) = jdata[ji].mimic {
            let lb = body_of_joint[leader].ok_or_else(|| ModelError::BadMimic {
                file: file.into(),
                joint: bodies[b].joint_name.clone(),
                leader: robot.joints[leader].name.clone(),
                reason: "the leader is not a moving joint of this model".into(),
            })?;
            bodies[b].coord = bodies[lb].coord;
            bodies[b].multiplier = mult;
            bodies[b].offset = off;
        }
    }
    if coords.is_empty() {
        return Err(ModelError::NoMovingJoint { file: file.into() });
    }

    // ---- a joint whose subtree has no inertia about its axis makes M singular
    let mut composite: Vec<SpatialInertia> = bodies.iter().map(|b| b.inertia).collect();
    for i in (0..bodies.len()).rev() {
        let s = bodies[i].subspace();
        let ic = composite[i];
        let about_axis = s.dot(&ic.mul_motion(&s));
        let arm = if bodies[i].is_mimic() {
            None
        } else {
            coords[bodies[i].coord].armature
        };
        if (about_axis.is_nan() || about_axis <= 1e-12 * (1.0 + ic.mass))
            && arm.unwrap_or(0.0) <= 0.0
        {
            return Err(ModelError::SingularSubtree {
                file: file.into(),
                joint: bodies[i].joint_name.clone(),
            });
        }
        if let Some(p) = bodies[i].parent {
            let moved = ic.transformed(&bodies[i].parent_from_joint);
            composite[p] = composite[p].add(&moved);
        }
    }
    // ---- and so does a joint whose motion repeats the joints before it (an O(n³) check on a
    // dense n×n matrix: skipped, with a warning, beyond any real robot's size)
    if coords.len() <= MAX_CHECKED_DOF {
        if let Some(k) = dependent_coordinate(&bodies, &coords) {
            return Err(ModelError::DependentJoint {
                file: file.into(),
                joint: coords[k].name.clone(),
            });
        }
    } else {
        warnings.push(format!(
            "{file}: {} coordinates: the mass matrix was not checked for joints that repeat earlier ones (done up to {MAX_CHECKED_DOF})",
            coords.len()
        ));
    }

    Ok(Model {
        name: robot.name,
        file: file.to_string(),
        layout: Model::layout_of(bodies.len(), &coords, opts.friction),
        aligned: super::aligned::align(&bodies),
        bodies,
        coords,
        frames: frames
            .into_iter()
            .map(|f| f.expect("every link visited"))
            .collect(),
        links,
        gravity: opts.gravity,
        friction: opts.friction,
        coulomb_smoothing: opts.coulomb_smoothing,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ARM: &str = r#"<robot name="arm">
      <link name="base"/>
      <link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
        <inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <link name="l2"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
        <inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
        <origin xyz="1 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
    </robot>"#;

    fn err(text: &str) -> String {
        match build(text, "t.urdf", &BuildOptions::default()) {
            Ok(_) => panic!("accepted: {text}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_arm_loads() {
        let m = build(ARM, "t.urdf", &BuildOptions::default()).unwrap();
        assert_eq!(m.dof(), 2);
        assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    }

    #[test]
    fn element_paths_and_lines_in_number_errors() {
        let e = err(&ARM.replace(
            r#"<origin xyz="0.5 0 0"/><mass value="1"/>"#,
            r#"<origin xyz="inf 0 0"/><mass value="1"/>"#,
        ));
        assert!(e.contains("link 'l1' <inertial><origin> (line 3)"), "{e}");
        let e = err(&ARM.replace(r#"<origin xyz="1 0 0"/>"#, r#"<origin xyz="1e10 0 0"/>"#));
        assert!(e.contains("joint 'j2'") && e.contains("at most"), "{e}");
        let e = err(&ARM.replace(r#"<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="j2""#, r#"<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/><dynamics damping="-1"/></joint>
      <joint name="j2""#));
        assert!(
            e.contains("joint 'j1' <dynamics>") && e.contains("not negative"),
            "{e}"
        );
    }

    #[test]
    fn missing_and_repeated_elements() {
        let e = err(&ARM.replace(r#"<mass value="1"/>"#, ""));
        assert!(e.contains("link 'l1'") && e.contains("<mass>"), "{e}");
        let e = err(&ARM.replace(r#"<parent link="l1"/>"#, ""));
        assert!(e.contains("joint 'j2'") && e.contains("<parent>"), "{e}");
        let e = err(&ARM.replace(r#"<parent link="l1"/>"#, r#"<parent/>"#));
        assert!(e.contains("joint 'j2'") && e.contains("`link`"), "{e}");
        let e = err(&ARM.replace(
            r#"type="revolute"><parent link="l1"/>"#,
            r#"><parent link="l1"/>"#,
        ));
        assert!(e.contains("joint 'j2'") && e.contains("`type`"), "{e}");
        let e = err(&ARM.replace(
            r#"<origin xyz="1 0 0"/>"#,
            r#"<origin xyz="1 0 0"/><origin/>"#,
        ));
        assert!(
            e.contains("joint 'j2'") && e.contains("<origin> appears"),
            "{e}"
        );
        let e = err(&ARM.replace(r#"<link name="l2">"#, r#"<link>"#));
        assert!(e.contains("<link> (line 5)") && e.contains("`name`"), "{e}");
        let e = err(r#"<robot name="empty"/>"#);
        assert!(e.contains("no <link>"), "{e}");
        let e = err(r#"<model name="x"/>"#);
        assert!(e.contains("<robot>"), "{e}");
    }

    #[test]
    fn loops_name_their_links() {
        let e = err(&ARM.replace(r#"<parent link="base"/>"#, r#"<parent link="l2"/>"#));
        assert!(
            e.contains("l1") && e.contains("l2") && e.contains("loop"),
            "{e}"
        );
        let self_loop = ARM.replace(
            r#"<parent link="l1"/><child link="l2"/>"#,
            r#"<parent link="l2"/><child link="l2"/>"#,
        );
        let e = err(&self_loop);
        assert!(e.contains("l2") && e.contains("loop"), "{e}");
    }

    #[test]
    fn coincident_axes_with_nothing_between_are_singular() {
        // j2 on the same axis as j1, l1 massless: both joints turn l2 alike.
        let t = ARM
            .replace(
                r#"<link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
        <inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>"#,
                r#"<link name="l1"/>"#,
            )
            .replace(r#"<origin xyz="1 0 0"/>"#, "");
        let e = err(&t);
        assert!(e.contains("joint 'j2'") && e.contains("singular"), "{e}");
    }

    #[test]
    fn xacro_and_drake_joints_are_named() {
        let e = err(
            r#"<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:property name="a" value="1"/><link name="b"/></robot>"#,
        );
        assert!(e.contains("xacro"), "{e}");
        let e = err(&ARM.replace("</robot>", r#"<drake:joint name="dj" type="planar"><parent link="base"/><child link="l9"/></drake:joint></robot>"#));
        assert!(e.contains("'dj'") && e.contains("planar"), "{e}");
    }

    #[test]
    fn urdf_versions() {
        // 1.2: omitted limits are unlimited on that side
        let t = ARM
            .replace(
                r#"<robot name="arm">"#,
                r#"<robot name="arm" version="1.2">"#,
            )
            .replace(
                r#"lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="j2""#,
                r#"upper="1"/></joint>
      <joint name="j2""#,
            );
        let m = build(&t, "t.urdf", &BuildOptions::default()).unwrap();
        assert_eq!((m.coords[0].lower, m.coords[0].upper), (None, Some(1.0)));
        // 1.1: quat_xyzw
        let q = ARM
            .replace(
                r#"<robot name="arm">"#,
                r#"<robot name="arm" version="1.1">"#,
            )
            .replace(
                r#"<origin xyz="1 0 0"/>"#,
                r#"<origin xyz="1 0 0" quat_xyzw="0 0 0.7071067811865476 0.7071067811865476"/>"#,
            );
        let m = build(&q, "t.urdf", &BuildOptions::default()).unwrap();
        let r = m.bodies[1].parent_from_joint.rot;
        assert!((r[(1, 0)] - 1.0).abs() < 1e-12, "{r}");
        let e = err(&q.replace(r#"quat_xyzw="#, r#"rpy="0 0 0" quat_xyzw="#));
        assert!(e.contains("both"), "{e}");
    }

    #[test]
    fn deep_nesting_does_not_overflow() {
        let n = 100_000;
        let t = ARM.replace(
            "</robot>",
            &format!(
                "<gazebo>{}{}</gazebo></robot>",
                "<x>".repeat(n),
                "</x>".repeat(n)
            ),
        );
        build(&t, "t.urdf", &BuildOptions::default()).unwrap();
    }

    #[test]
    fn very_long_chains_load_and_say_what_was_not_checked() {
        let chain = |n: usize| {
            let mut s = String::from(r#"<robot name="c"><link name="l0"/>"#);
            for k in 1..=n {
                s.push_str(&format!(
                    r#"<link name="l{k}"><inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="j{k}" type="continuous"><parent link="l{}"/><child link="l{k}"/><origin xyz="0.2 0 0"/><axis xyz="0 {} 1"/></joint>"#,
                    k - 1,
                    k % 3
                ));
            }
            s + "</robot>"
        };
        let m = build(&chain(MAX_CHECKED_DOF), "c.urdf", &BuildOptions::default()).unwrap();
        assert!(m.warnings.is_empty(), "{:?}", m.warnings);
        let m = build(
            &chain(MAX_CHECKED_DOF + 1),
            "c.urdf",
            &BuildOptions::default(),
        )
        .unwrap();
        assert!(
            m.warnings.iter().any(|w| w.contains("not checked")),
            "{:?}",
            m.warnings
        );
    }

    #[test]
    fn options_are_checked() {
        let o = BuildOptions {
            gravity: Vector3::new(0.0, f64::NAN, 0.0),
            ..Default::default()
        };
        assert!(build(ARM, "t.urdf", &o).is_err());
        let o = BuildOptions {
            locks: vec![("j1".into(), f64::INFINITY)],
            ..Default::default()
        };
        assert!(build(ARM, "t.urdf", &o)
            .unwrap_err()
            .to_string()
            .contains("j1"));
        let o = BuildOptions {
            locks: vec![("j1".into(), 2.0)],
            ..Default::default()
        };
        let m = build(ARM, "t.urdf", &o).unwrap();
        assert!(
            m.warnings.iter().any(|w| w.contains("outside")),
            "{:?}",
            m.warnings
        );
    }
}
