//! URDF → [`Model`]: a strict pass over the raw XML (numbers, names, tree shape), then urdf-rs for
//! the typed elements, then the project's own validation and the fixed-joint merge.
//!
//! urdf-rs 0.10 is lenient (a token that is not a number is dropped, NaN is accepted, a missing
//! `<inertial>` becomes mass 0, a missing `<limit>` becomes `[0, 0]`): the raw pass catches all of
//! that before its types are trusted, and urdf-rs types stop at this file.

use super::{AxisKind, Body, Coordinate, Frame, JointKind, LinkInfo, Model};
use crate::error::ModelError;
use crate::spatial::{SpatialInertia, Transform};
use nalgebra::{Matrix3, Vector3};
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

/// What the raw pass learns beyond urdf-rs: which optional elements are present.
#[derive(Default)]
struct RawJoint {
    has_limit: bool,
    rotor_inertia: Option<f64>,
    gear_ratio: Option<f64>,
}

/// Numeric attributes and how many numbers each holds, per element tag.
fn numeric_arity(tag: &str, attr: &str) -> Option<usize> {
    match (tag, attr) {
        ("origin", "xyz" | "rpy") | ("axis", "xyz") | ("box", "size") | ("mesh", "scale") => {
            Some(3)
        }
        ("mass", "value")
        | ("inertia", "ixx" | "ixy" | "ixz" | "iyy" | "iyz" | "izz")
        | ("limit", "lower" | "upper" | "effort" | "velocity")
        | ("dynamics", "damping" | "friction")
        | ("mimic", "multiplier" | "offset")
        | ("cylinder" | "capsule", "radius" | "length")
        | ("sphere", "radius")
        | (
            "safety_controller",
            "soft_lower_limit" | "soft_upper_limit" | "k_position" | "k_velocity",
        )
        | ("rotor_inertia" | "gear_ratio", "value") => Some(1),
        ("color", "rgba") => Some(4),
        _ => None,
    }
}

fn parse_numbers(text: &str, n: usize) -> Option<Vec<f64>> {
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<Vec<f64>>>()?;
    (v.len() == n).then_some(v)
}

/// The enclosing `<link name>` / `<joint name>` of a node, for messages.
fn owner(node: roxmltree::Node) -> String {
    for a in node.ancestors() {
        let tag = a.tag_name().name();
        if matches!(tag, "link" | "joint" | "transmission" | "material")
            && a.parent().is_some_and(|p| p.tag_name().name() == "robot")
        {
            return format!("{tag} '{}'", a.attribute("name").unwrap_or("?"));
        }
    }
    "robot".to_string()
}

/// Parses the XML, adding declarations for undeclared namespace prefixes (`drake:` without
/// `xmlns:drake` is common and harmless).
fn parse_xml(text: &str, file: &str) -> Result<(String, Vec<String>), ModelError> {
    let mut text = text.to_string();
    let mut added = Vec::new();
    for _ in 0..8 {
        match roxmltree::Document::parse(&text) {
            Ok(_) => return Ok((text, added)),
            Err(roxmltree::Error::UnknownNamespace(prefix, _)) => {
                let Some(pos) = text.find("<robot") else {
                    break;
                };
                let decl = format!(" xmlns:{prefix}=\"urn:sensorless:undeclared:{prefix}\"");
                text.insert_str(pos + "<robot".len(), &decl);
                added.push(prefix);
            }
            Err(e) => {
                return Err(ModelError::Xml {
                    file: file.to_string(),
                    reason: e.to_string(),
                })
            }
        }
    }
    roxmltree::Document::parse(&text).map_err(|e| ModelError::Xml {
        file: file.to_string(),
        reason: e.to_string(),
    })?;
    Ok((text, added))
}

/// The strict raw pass. Returns per-joint extras, and the names of links with an `<inertial>`.
fn raw_pass(
    doc: &roxmltree::Document,
    file: &str,
) -> Result<(HashMap<String, RawJoint>, Vec<String>), ModelError> {
    let root = doc.root_element();
    if root.tag_name().name() != "robot" {
        return Err(ModelError::Urdf {
            file: file.to_string(),
            reason: format!(
                "root element is <{}>, expected <robot>",
                root.tag_name().name()
            ),
        });
    }
    for node in root.descendants().filter(|n| n.is_element()) {
        let tag = node.tag_name().name();
        for attr in node.attributes() {
            if let Some(n) = numeric_arity(tag, attr.name()) {
                if parse_numbers(attr.value(), n).is_none() {
                    return Err(ModelError::BadNumber {
                        file: file.to_string(),
                        element: format!("{} <{}>", owner(node), tag),
                        attribute: attr.name().to_string(),
                        value: attr.value().to_string(),
                        expected: if n == 1 {
                            "one finite number".into()
                        } else {
                            format!("{n} finite numbers")
                        },
                    });
                }
            }
        }
    }
    let mut links: HashMap<String, ()> = HashMap::new();
    let mut with_inertial = Vec::new();
    let mut joints: HashMap<String, RawJoint> = HashMap::new();
    for node in root.children().filter(|n| n.is_element()) {
        let name = node.attribute("name").unwrap_or("").to_string();
        match node.tag_name().name() {
            "link" => {
                if links.insert(name.clone(), ()).is_some() {
                    return Err(ModelError::DuplicateName {
                        file: file.into(),
                        kind: "link",
                        name,
                    });
                }
                if node.children().any(|c| c.tag_name().name() == "inertial") {
                    with_inertial.push(name);
                }
            }
            "joint" => {
                let kind = node.attribute("type").unwrap_or("");
                if !matches!(kind, "revolute" | "continuous" | "prismatic" | "fixed") {
                    return Err(ModelError::UnsupportedJoint {
                        file: file.into(),
                        joint: name,
                        kind: kind.to_string(),
                    });
                }
                let mut raw = RawJoint::default();
                for c in node.children().filter(|c| c.is_element()) {
                    let value = c
                        .attribute("value")
                        .and_then(|v| v.trim().parse::<f64>().ok());
                    match c.tag_name().name() {
                        "limit" => raw.has_limit = true,
                        "rotor_inertia" => raw.rotor_inertia = value,
                        "gear_ratio" => raw.gear_ratio = value,
                        _ => {}
                    }
                }
                if joints.insert(name.clone(), raw).is_some() {
                    return Err(ModelError::DuplicateName {
                        file: file.into(),
                        kind: "joint",
                        name,
                    });
                }
            }
            _ => {}
        }
    }
    // Drake also puts rotor inertia and gear ratio in <transmission><actuator>.
    for tr in root
        .children()
        .filter(|n| n.tag_name().name() == "transmission")
    {
        let joint = tr
            .children()
            .find(|c| c.tag_name().name() == "joint")
            .and_then(|c| c.attribute("name"));
        let Some(raw) = joint.and_then(|j| joints.get_mut(j)) else {
            continue;
        };
        for c in tr.descendants().filter(|c| c.is_element()) {
            let value = c
                .attribute("value")
                .and_then(|v| v.trim().parse::<f64>().ok());
            match c.tag_name().name() {
                "rotor_inertia" => raw.rotor_inertia = raw.rotor_inertia.or(value),
                "gear_ratio" => raw.gear_ratio = raw.gear_ratio.or(value),
                _ => {}
            }
        }
    }
    Ok((joints, with_inertial))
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

fn pose(p: &urdf_rs::Pose) -> Transform {
    Transform::from_xyz_rpy(p.xyz.0, p.rpy.0)
}

pub(super) fn build(text: &str, file: &str, opts: &BuildOptions) -> Result<Model, ModelError> {
    let (text, _added) = parse_xml(text, file)?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| ModelError::Xml {
        file: file.to_string(),
        reason: e.to_string(),
    })?;
    let (raw_joints, with_inertial) = raw_pass(&doc, file)?;
    // urdf-rs can panic on odd inputs (package:// paths in some versions): contain it.
    let parsed = std::panic::catch_unwind(|| urdf_rs::read_from_string(&text));
    let robot = match parsed {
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
    let mut warnings = Vec::new();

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
        let has = with_inertial.iter().any(|n| n == &l.name);
        let (mass, com, inertia) = if has {
            let i = &l.inertial.inertia;
            let m = l.inertial.mass.value;
            if m < 0.0 {
                return Err(ModelError::InvalidInertia {
                    file: file.into(),
                    link: l.name.clone(),
                    reason: format!("negative mass {m}"),
                });
            }
            let i_local = Matrix3::new(
                i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
            );
            let o = pose(&l.inertial.origin);
            let i_com = o.rot * i_local * o.rot.transpose();
            if m > 0.0 {
                if let Err(reason) = crate::spatial::physical_check_com(m, &i_com, 1e-9) {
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
            }
            (m, o.trans, SpatialInertia::from_com(m, &o.trans, &i_com))
        } else {
            (0.0, Vector3::zeros(), SpatialInertia::ZERO)
        };
        links.push(LinkInfo {
            name: l.name.clone(),
            mass,
            com,
        });
        link_inertia.push(inertia);
    }

    // ---- joints: existence, single parent, kinds
    let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    for (ji, j) in robot.joints.iter().enumerate() {
        let p = *link_index
            .get(j.parent.link.as_str())
            .ok_or_else(|| ModelError::UnknownLink {
                file: file.into(),
                joint: j.name.clone(),
                role: "parent",
                link: j.parent.link.clone(),
            })?;
        let c = *link_index
            .get(j.child.link.as_str())
            .ok_or_else(|| ModelError::UnknownLink {
                file: file.into(),
                joint: j.name.clone(),
                role: "child",
                link: j.child.link.clone(),
            })?;
        if let Some(first) = parent_joint[c] {
            return Err(ModelError::TwoParents {
                file: file.into(),
                link: j.child.link.clone(),
                first: robot.joints[first].name.clone(),
                second: j.name.clone(),
            });
        }
        parent_joint[c] = Some(ji);
        children[p].push(ji);
    }
    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&l| parent_joint[l].is_none())
        .collect();
    if roots.len() != 1 {
        if roots.is_empty() {
            return Err(ModelError::KinematicLoop {
                file: file.into(),
                joint: robot
                    .joints
                    .first()
                    .map(|j| j.name.clone())
                    .unwrap_or_default(),
            });
        }
        return Err(ModelError::RootCount {
            file: file.into(),
            links: roots.iter().map(|&l| robot.links[l].name.clone()).collect(),
        });
    }
    let root = roots[0];

    // ---- joint kinds, axes, limits, mimic, locks
    let lock_of: HashMap<&str, f64> = opts.locks.iter().map(|(n, v)| (n.as_str(), *v)).collect();
    for (name, _) in &opts.locks {
        match robot.joints.iter().find(|j| &j.name == name) {
            None => {
                return Err(ModelError::BadLock {
                    file: file.into(),
                    joint: name.clone(),
                    reason: "no joint of that name".into(),
                })
            }
            Some(j) if matches!(j.joint_type, urdf_rs::JointType::Fixed) => {
                return Err(ModelError::BadLock {
                    file: file.into(),
                    joint: name.clone(),
                    reason: "the joint is fixed already".into(),
                })
            }
            _ => {}
        }
    }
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
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                Some(JointKind::Revolute)
            }
            urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
            urdf_rs::JointType::Fixed => None,
            ref other => {
                return Err(ModelError::UnsupportedJoint {
                    file: file.into(),
                    joint: j.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                })
            }
        };
        let a = Vector3::from(j.axis.xyz.0);
        let axis = if kind.is_some() {
            let n = a.norm();
            if n < 1e-12 {
                return Err(ModelError::ZeroAxis {
                    file: file.into(),
                    joint: j.name.clone(),
                });
            }
            a / n
        } else {
            a
        };
        let continuous = matches!(j.joint_type, urdf_rs::JointType::Continuous);
        let raw = raw_joints.get(&j.name);
        if kind.is_some()
            && !continuous
            && raw.is_some_and(|r| r.has_limit)
            && j.limit.lower > j.limit.upper
        {
            return Err(ModelError::BadLimits {
                file: file.into(),
                joint: j.name.clone(),
                lower: j.limit.lower,
                upper: j.limit.upper,
            });
        }
        let mimic = match (&j.mimic, kind) {
            (Some(m), Some(_)) => {
                let leader =
                    *joint_by_name
                        .get(m.joint.as_str())
                        .ok_or_else(|| ModelError::BadMimic {
                            file: file.into(),
                            joint: j.name.clone(),
                            leader: m.joint.clone(),
                            reason: "no joint of that name".into(),
                        })?;
                let lj = &robot.joints[leader];
                if matches!(lj.joint_type, urdf_rs::JointType::Fixed) {
                    return Err(ModelError::BadMimic {
                        file: file.into(),
                        joint: j.name.clone(),
                        leader: m.joint.clone(),
                        reason: "the leader is a fixed joint".into(),
                    });
                }
                if lj.mimic.is_some() {
                    return Err(ModelError::BadMimic {
                        file: file.into(),
                        joint: j.name.clone(),
                        leader: m.joint.clone(),
                        reason: "the leader is itself a mimic follower".into(),
                    });
                }
                Some((leader, m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0)))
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
    let mut frames: Vec<Option<Frame>> = vec![None; robot.links.len()];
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
    let mut visited = vec![false; robot.links.len()];
    visited[root] = true;
    let mut stack: Vec<(usize, Option<usize>, Transform, usize)> = children[root]
        .iter()
        .rev()
        .map(|&ji| (ji, None, Transform::IDENTITY, 0))
        .collect();
    while let Some((ji, body, body_from_link, depth)) = stack.pop() {
        let j = &robot.joints[ji];
        let d = &jdata[ji];
        let child = link_index[j.child.link.as_str()];
        if visited[child] {
            return Err(ModelError::KinematicLoop {
                file: file.into(),
                joint: j.name.clone(),
            });
        }
        visited[child] = true;
        let origin = body_from_link.compose(&pose(&j.origin));
        let (child_body, child_pose) = match (d.kind, d.lock) {
            (Some(kind), None) => {
                let b = bodies.len();
                body_of_joint[ji] = Some(b);
                bodies.push(Body {
                    name: j.child.link.clone(),
                    joint_name: j.name.clone(),
                    parent_link: j.parent.link.clone(),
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
            name: j.child.link.clone(),
            body: child_body,
            placement: child_pose,
            depth: depth + 1,
        });
        for &cj in children[child].iter().rev() {
            stack.push((cj, child_body, child_pose, depth + 1));
        }
    }
    if let Some(l) = visited.iter().position(|v| !v) {
        let joint = parent_joint[l]
            .map(|j| robot.joints[j].name.clone())
            .unwrap_or_default();
        return Err(ModelError::KinematicLoop {
            file: file.into(),
            joint,
        });
    }

    // ---- coordinates
    let mut coords: Vec<Coordinate> = Vec::new();
    for b in 0..bodies.len() {
        let ji = joint_by_name[bodies[b].joint_name.as_str()];
        if jdata[ji].mimic.is_some() {
            continue;
        }
        let j = &robot.joints[ji];
        let raw = raw_joints.get(&j.name);
        let has_limit = raw.is_some_and(|r| r.has_limit) && !jdata[ji].continuous;
        if !has_limit && !jdata[ji].continuous {
            warnings.push(format!(
                "{file}: joint '{}': no <limit>: treated as unlimited",
                j.name
            ));
        }
        let (viscous, coulomb) = j
            .dynamics
            .as_ref()
            .map(|d| (d.damping, d.friction))
            .unwrap_or((0.0, 0.0));
        let armature = raw.and_then(|r| {
            r.rotor_inertia
                .map(|ri| ri * r.gear_ratio.unwrap_or(1.0).powi(2))
        });
        bodies[b].coord = coords.len();
        coords.push(Coordinate {
            name: j.name.clone(),
            body: b,
            kind: bodies[b].kind,
            continuous: jdata[ji].continuous,
            lower: has_limit.then_some(j.limit.lower),
            upper: has_limit.then_some(j.limit.upper),
            viscous,
            coulomb,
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
        if about_axis <= 1e-12 * (1.0 + ic.mass) && arm.unwrap_or(0.0) <= 0.0 {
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

    Ok(Model {
        name: robot.name.clone(),
        file: file.to_string(),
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
