//! The strict XML pass: roxmltree (no recursion, every node's position kept), the numbers of every
//! attribute checked against their element's spec, and messages that name the element and its
//! line (`joint 'elbow' <origin> (line 14)`).

use crate::error::ModelError;
use crate::spatial::Transform;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use roxmltree::Node;

/// Largest magnitude accepted for a number that enters the dynamics.
pub(super) const MAX_MAGNITUDE: f64 = 1e9;

/// Most XML nodes a document may have (a bound on memory for hostile input; real robots have a
/// few thousand).
const MAX_NODES: u32 = 5_000_000;

/// Deepest element nesting accepted inside a `<link>` or `<joint>` (real files nest 4 or 5).
const MAX_DEPTH: usize = 64;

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
pub(super) struct Ctx<'a, 'input> {
    pub file: &'a str,
    pub doc: &'a roxmltree::Document<'input>,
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
    pub(super) fn line(&self, node: Node) -> u32 {
        self.doc.text_pos_at(node.range().start).row
    }

    /// `joint 'elbow' <origin> (line 14)`, `link 'l2' <inertial><origin> (line 9)`.
    pub(super) fn describe(&self, node: Node) -> String {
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

    pub(super) fn missing_attribute(&self, node: Node, attribute: &str) -> ModelError {
        ModelError::MissingAttribute {
            file: self.file.into(),
            element: self.describe(node),
            attribute: attribute.into(),
        }
    }

    /// The numbers of attribute `attr` of `node`, checked against [`numeric_spec`].
    pub(super) fn numbers(&self, node: Node, attr: &str) -> Result<Option<Vec<f64>>, ModelError> {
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

    pub(super) fn number(&self, node: Node, attr: &str) -> Result<Option<f64>, ModelError> {
        Ok(self.numbers(node, attr)?.map(|v| v[0]))
    }

    pub(super) fn required_number(&self, node: Node, attr: &str) -> Result<f64, ModelError> {
        self.number(node, attr)?
            .ok_or_else(|| self.missing_attribute(node, attr))
    }

    pub(super) fn vec3(&self, node: Node, attr: &str) -> Result<Option<Vector3<f64>>, ModelError> {
        Ok(self
            .numbers(node, attr)?
            .map(|v| Vector3::new(v[0], v[1], v[2])))
    }

    /// The one child element `tag` of `node` (`None` if absent; an error if repeated).
    pub(super) fn child<'a, 'i>(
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

    pub(super) fn required_child<'a, 'i>(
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
    pub(super) fn name(&self, node: Node) -> Result<String, ModelError> {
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
    pub(super) fn pose(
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

/// roxmltree's message with its position spelled out: `... at line 12, column 1`.
pub(super) fn xml_reason(e: &roxmltree::Error) -> String {
    let p = e.pos();
    let text = e.to_string();
    let short = format!(" at {}:{}", p.row, p.col);
    let head = text.strip_suffix(&short).unwrap_or(&text);
    format!("{head} at line {}, column {}", p.row, p.col)
}

pub(super) fn parsing_options<'a>() -> roxmltree::ParsingOptions<'a> {
    roxmltree::ParsingOptions {
        nodes_limit: MAX_NODES,
        ..Default::default()
    }
}

/// Parses the XML, adding declarations for undeclared namespace prefixes (`drake:` without
/// `xmlns:drake` is common and harmless).
pub(super) fn declare_prefixes(text: &str, file: &str) -> Result<String, ModelError> {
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
pub(super) fn check_all_numbers(ctx: &Ctx, root: Node) -> Result<(), ModelError> {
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

/// Elements nested more than [`MAX_DEPTH`] levels inside a `<link>` or `<joint>` are refused
/// (elsewhere, e.g. in `<gazebo>`, nesting is ignored with the element). One pass over the
/// document in order, each node's depth from its parent's: linear in its size.
pub(super) fn check_depth(ctx: &Ctx, root: Node) -> Result<(), ModelError> {
    for top in root
        .children()
        .filter(|n| n.is_element() && matches!(n.tag_name().name(), "link" | "joint"))
    {
        // depth of each node below `top`, indexed by position in document order
        let mut depth: Vec<(roxmltree::NodeId, usize)> = vec![(top.id(), 0)];
        for n in top.descendants().skip(1).filter(|n| n.is_element()) {
            let parent = n.parent_element().map(|p| p.id());
            // the parent is on the stack: pop finished siblings' subtrees
            while depth.last().is_some_and(|(id, _)| Some(*id) != parent) {
                depth.pop();
            }
            let d = depth.last().map_or(0, |(_, d)| d + 1);
            if d > MAX_DEPTH {
                return Err(ModelError::Urdf {
                    file: ctx.file.into(),
                    reason: format!(
                        "{} '{}' (line {}): elements nested more than {MAX_DEPTH} levels deep (line {})",
                        top.tag_name().name(),
                        top.attribute("name").unwrap_or("?"),
                        ctx.line(top),
                        ctx.line(n)
                    ),
                });
            }
            depth.push((n.id(), d));
        }
    }
    Ok(())
}
