//! Error types of the library. Every variant names the file and the element (link, joint, row,
//! column, scenario key) at fault, so that a message can be acted on without a debugger.

use thiserror::Error;

/// Why a URDF could not be turned into a [`crate::model::Model`].
#[derive(Debug, Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// Path of the file.
        file: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not well-formed XML.
    #[error("{file}: malformed XML: {reason}")]
    Xml {
        /// Path of the file.
        file: String,
        /// What the XML parser said (with line and column).
        reason: String,
    },
    /// The document is XML but not a URDF the model can be built from (wrong root element, a
    /// xacro file, conflicting attributes).
    #[error("{file}: invalid URDF: {reason}")]
    Urdf {
        /// Path of the file.
        file: String,
        /// What is wrong, naming the element.
        reason: String,
    },
    /// The `<robot>` has no `<link>` at all.
    #[error(
        "{file}: no <link> in <robot>: a URDF needs at least a root link and one moving joint"
    )]
    NoLinks {
        /// Path of the file.
        file: String,
    },
    /// A required attribute is absent or empty.
    #[error("{file}: {element}: missing attribute `{attribute}`")]
    MissingAttribute {
        /// Path of the file.
        file: String,
        /// The element, e.g. `joint 'elbow' <parent> (line 12)`.
        element: String,
        /// The attribute expected.
        attribute: String,
    },
    /// A required child element is absent.
    #[error("{file}: {element}: missing <{child}>")]
    MissingElement {
        /// Path of the file.
        file: String,
        /// The element that lacks it, e.g. `link 'arm' <inertial> (line 7)`.
        element: String,
        /// The child element expected.
        child: String,
    },
    /// A child element that may appear once appears again (which one counts is ambiguous).
    #[error("{file}: {element}: <{child}> appears more than once (again at line {line}); which one holds is ambiguous")]
    DuplicateElement {
        /// Path of the file.
        file: String,
        /// The parent element.
        element: String,
        /// The repeated child element.
        child: String,
        /// Line of the second occurrence.
        line: u32,
    },
    /// A numeric attribute does not hold the expected count of finite numbers.
    #[error("{file}: {element}: attribute `{attribute}` = \"{value}\": expected {expected}")]
    BadNumber {
        /// Path of the file.
        file: String,
        /// The element, e.g. `joint 'elbow' <origin>`.
        element: String,
        /// Attribute name.
        attribute: String,
        /// The raw text.
        value: String,
        /// What was expected, e.g. `3 finite numbers`.
        expected: String,
    },
    /// Two links or two joints share a name.
    #[error("{file}: duplicate {kind} name '{name}'")]
    DuplicateName {
        /// Path of the file.
        file: String,
        /// `link` or `joint`.
        kind: &'static str,
        /// The repeated name.
        name: String,
    },
    /// A joint refers to a link that does not exist.
    #[error("{file}: joint '{joint}': {role} link '{link}' does not exist")]
    UnknownLink {
        /// Path of the file.
        file: String,
        /// Joint name.
        joint: String,
        /// `parent` or `child`.
        role: &'static str,
        /// The missing link.
        link: String,
    },
    /// A link is the child of two joints.
    #[error("{file}: link '{link}' has two parent joints ('{first}' and '{second}')")]
    TwoParents {
        /// Path of the file.
        file: String,
        /// The link.
        link: String,
        /// First joint.
        first: String,
        /// Second joint.
        second: String,
    },
    /// The joints form a closed loop.
    #[error(
        "{file}: kinematic loop {} through joint '{joint}': URDF describes trees only",
        loop_path(links)
    )]
    KinematicLoop {
        /// Path of the file.
        file: String,
        /// A joint on the loop.
        joint: String,
        /// The links of the loop, each the parent of the next (and the last of the first).
        links: Vec<String>,
    },
    /// There is not exactly one root link.
    #[error("{file}: expected exactly one root link, found {}: {}", links.len(), links.join(", "))]
    RootCount {
        /// Path of the file.
        file: String,
        /// The links without a parent joint.
        links: Vec<String>,
    },
    /// A joint type the dynamics does not support (floating, planar).
    #[error("{file}: joint '{joint}': type '{kind}' is not supported (revolute, continuous, prismatic, fixed are)")]
    UnsupportedJoint {
        /// Path of the file.
        file: String,
        /// Joint name.
        joint: String,
        /// The type found.
        kind: String,
    },
    /// A mimic joint whose leader is missing, fixed or itself a mimic follower.
    #[error("{file}: joint '{joint}': <mimic joint='{leader}'>: {reason}")]
    BadMimic {
        /// Path of the file.
        file: String,
        /// The follower.
        joint: String,
        /// The named leader.
        leader: String,
        /// What is wrong.
        reason: String,
    },
    /// A joint axis of zero length.
    #[error("{file}: joint '{joint}': <axis xyz> has zero length")]
    ZeroAxis {
        /// Path of the file.
        file: String,
        /// Joint name.
        joint: String,
    },
    /// Joint limits with lower > upper.
    #[error("{file}: joint '{joint}': <limit> lower {lower} > upper {upper}")]
    BadLimits {
        /// Path of the file.
        file: String,
        /// Joint name.
        joint: String,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// An inertia that is not physical (negative mass, not positive semi-definite, triangle
    /// inequality broken). A warning unless strict mode is on; negative mass is always an error.
    #[error("{file}: link '{link}': <inertial> is not physical: {reason}")]
    InvalidInertia {
        /// Path of the file.
        file: String,
        /// Link name.
        link: String,
        /// Why.
        reason: String,
    },
    /// No independent moving joint.
    #[error("{file}: robot has no moving joint (revolute, continuous or prismatic)")]
    NoMovingJoint {
        /// Path of the file.
        file: String,
    },
    /// A moving joint whose subtree has no inertia about its axis: M(q) would be singular.
    #[error("{file}: joint '{joint}': the links it moves have no mass or inertia about its axis (the mass matrix would be singular)")]
    SingularSubtree {
        /// Path of the file.
        file: String,
        /// Joint name.
        joint: String,
    },
    /// A moving joint whose motion is a combination of the joints before it at every
    /// configuration (e.g. an axis coinciding with an earlier one, nothing massive between):
    /// M(q) would be singular although every subtree has inertia about its own axis.
    #[error("{file}: joint '{joint}': its motion repeats that of the joints before it (e.g. the same axis with no mass between them): the mass matrix would be singular at every configuration")]
    DependentJoint {
        /// Path of the file.
        file: String,
        /// Joint name.
        joint: String,
    },
    /// A build option given by a program (not a file) is out of range: non-finite gravity,
    /// negative Coulomb smoothing.
    #[error("{file}: {reason}")]
    BadOption {
        /// Path of the file being built.
        file: String,
        /// What is wrong.
        reason: String,
    },
    /// `--lock JOINT=VALUE` names a joint that does not exist or is not a moving joint.
    #[error("{file}: --lock {joint}: {reason}")]
    BadLock {
        /// Path of the file.
        file: String,
        /// The joint named.
        joint: String,
        /// Why.
        reason: String,
    },
}

/// `a -> b -> a` for a loop of links.
fn loop_path(links: &[String]) -> String {
    match links.first() {
        None => "(links unknown)".to_string(),
        Some(first) => format!("{} -> {first}", links.join(" -> ")),
    }
}

/// A lookup by name that failed (frame, joint, parameter).
#[derive(Debug, Error)]
#[error("unknown {kind} '{name}' (known: {known})")]
pub struct UnknownName {
    /// What was looked up: `frame`, `joint`, `parameter`.
    pub kind: &'static str,
    /// The name given.
    pub name: String,
    /// The names that exist, comma-separated (possibly shortened).
    pub known: String,
}

impl UnknownName {
    /// Builds the error, listing at most 12 of the known names.
    pub fn new<'a>(kind: &'static str, name: &str, known: impl Iterator<Item = &'a str>) -> Self {
        let all: Vec<&str> = known.collect();
        let mut list = all.iter().take(12).copied().collect::<Vec<_>>().join(", ");
        if all.len() > 12 {
            list.push_str(&format!(", ... ({} in all)", all.len()));
        }
        Self {
            kind,
            name: name.to_string(),
            known: list,
        }
    }
}

/// Levenshtein distance between two short names (for "did you mean").
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// The candidate closest to `name` by [`edit_distance`], if it is close enough to be the name
/// meant (at most a third of its length, and at least 1, apart); the first of equals.
pub fn closest<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .map(|c| (edit_distance(name, c), c))
        .filter(|&(d, _)| d <= limit)
        .min_by_key(|&(d, _)| d)
        .map(|(_, c)| c)
}
