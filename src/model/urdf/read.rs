//! The one typed reader: every value the model is built from, read once from the document the
//! strict pass checks (see the design notes in [`super`]).

use super::xml::{check_all_numbers, check_depth, Ctx};
use crate::error::ModelError;
use crate::model::{Collision, CollisionGeometry};
use crate::spatial::Transform;
use nalgebra::Vector3;
use roxmltree::Node;
use std::collections::HashMap;

/// The URDF joint types that the model supports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum UrdfKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

/// `<inertial>` as written: about the COM, in the axes of its origin.
pub(super) struct RawInertial {
    pub(super) origin: Transform,
    pub(super) mass: f64,
    /// `ixx, ixy, ixz, iyy, iyz, izz`.
    pub(super) inertia: [f64; 6],
}

pub(super) struct RawLink {
    pub(super) name: String,
    pub(super) inertial: Option<RawInertial>,
    pub(super) collisions: Vec<Collision>,
}

pub(super) struct RawMimic {
    pub(super) leader: String,
    pub(super) multiplier: f64,
    pub(super) offset: f64,
}

pub(super) struct RawJoint {
    pub(super) name: String,
    pub(super) kind: UrdfKind,
    pub(super) origin: Transform,
    pub(super) parent: String,
    pub(super) child: String,
    /// As written (not normalised).
    pub(super) axis: Vector3<f64>,
    /// `<limit>` present: its lower and upper (`None`: unlimited on that side).
    pub(super) limit: Option<(Option<f64>, Option<f64>)>,
    /// `<limit velocity>` when present, positive and finite.
    pub(super) velocity_limit: Option<f64>,
    pub(super) damping: f64,
    pub(super) friction: f64,
    pub(super) mimic: Option<RawMimic>,
    pub(super) rotor_inertia: Option<f64>,
    pub(super) gear_ratio: Option<f64>,
}

pub(super) struct RawRobot {
    pub(super) name: String,
    pub(super) links: Vec<RawLink>,
    pub(super) joints: Vec<RawJoint>,
    pub(super) warnings: Vec<String>,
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

/// `<robot version>` as (major, minor): `M.N` or `M.N.P` in digits, major 1, minor at most 2 (the
/// versions urdfdom defines: 1.1 adds `quat_xyzw`, 1.2 one-sided limits). `None` otherwise, so
/// that `1.1.0` is read as 1.1 and `one` or `2.0` are refused rather than read as 1.0.
fn parse_version(v: &str) -> Option<(u32, u32)> {
    let parts: Vec<&str> = v.trim().split('.').collect();
    if !(2..=3).contains(&parts.len())
        || parts
            .iter()
            .any(|p| p.is_empty() || !p.bytes().all(|b| b.is_ascii_digit()))
    {
        return None;
    }
    let major: u32 = parts[0].parse().ok()?;
    let minor: u32 = parts[1].parse().ok()?;
    (major == 1 && minor <= 2).then_some((major, minor))
}

/// The document as the model needs it: every check that only needs the text is done here.
pub(super) fn read_robot(ctx: &Ctx) -> Result<RawRobot, ModelError> {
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
    check_depth(ctx, root)?;
    check_all_numbers(ctx, root)?;
    let version = match root.attribute("version") {
        None => (1, 0),
        Some(v) => parse_version(v).ok_or_else(|| ModelError::Urdf {
            file: ctx.file.into(),
            reason: format!(
                "<robot version=\"{v}\"> (line {}): expected a URDF version `1.0`, `1.1` or `1.2` (a third `.0` part is allowed)",
                ctx.line(root)
            ),
        })?,
    };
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
