//! URDF → [`Model`]: one strict pass over the XML, one typed reader, then the tree assembly and
//! the mass-matrix checks. Each error names the file, the element (link or joint name, and the
//! line) and what was expected.
//!
//! # Files
//! - `xml.rs`: the strict XML pass (roxmltree; numbers checked against each element's spec,
//!   nesting depth, undeclared prefixes, messages with element paths and lines);
//! - `read.rs`: the typed reader of links, joints, collisions and Drake's extensions;
//! - `tree.rs`: assembly in named steps (links' inertias, tree shape, locks, joints, the
//!   depth-first walk with the fixed-joint merge, physicality, coordinates);
//! - `checks.rs`: the mass-matrix checks, through the real CRBA on the provisional model.
//!
//! # Design notes: the strict pass is the one reader
//! Every value the model is built from is read once, by the strict pass (`read.rs`), from the
//! roxmltree document it has checked; urdf-rs is not on this path. The choice was between that and
//! urdf-rs as the typed reader of what it supports, and urdf-rs 0.10 cannot be that reader here:
//! it drops a token that is not a number and accepts NaN (so every number must be read strictly
//! anyway), has no `quat_xyzw` (URDF 1.1), no one-sided limits (1.2), no Drake extensions and no
//! positions for messages, fails on ignored content it cannot type (a `<texture/>` inside
//! `<material>`: "missing field `filename`", which refused iCub and Romeo), and recurses in its
//! XML layer on nesting depth. Splitting values between two readers by element made two sources
//! for poses (the old whole-text `quat_xyzw` switch); one reader has none. urdf-rs stays the
//! independent check: a test reads every shipped robot with urdf-rs and compares its values with
//! the model's (`urdf_rs_agrees_on_every_shipped_robot`), on documents the strict pass has
//! accepted.
//!
//! # What is read
//! - `<robot name version>` (version `1.0`, `1.1` or `1.2`, optionally with a `.0` third part;
//!   1.1 adds `<origin quat_xyzw>`, 1.2 makes omitted limits unlimited, as urdfdom does; any
//!   other version is refused);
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
//! dynamics can overflow. Elements may nest at most 64 deep inside a `<link>` or `<joint>`.
//!
//! # What is ignored
//! `<visual>` and `<material>` (checked for well-formed numbers only, whatever else they hold:
//! `<texture>` and unknown children included), `<gazebo>`, `<safety_controller>`,
//! `<calibration>`, `<limit effort velocity>`, and elements of other namespaces other than the
//! Drake extensions above. A `drake:joint` (Drake's planar/ball joints) is refused as
//! unsupported, never ignored.
//!
//! # What loads with a warning
//! A robot with no moving joint (dof 0: its frames and masses); a joint whose moving subtree has
//! no mass (the model records it, [`Model::massless_joint`], and forward dynamics refuses it).

mod checks;
mod read;
mod tree;
mod xml;

#[cfg(doc)]
use super::Collision;
use super::{JointKind, Model};
use crate::error::ModelError;
use crate::spatial::Transform;
use nalgebra::{Matrix3, Vector3};
use xml::{declare_prefixes, parsing_options, xml_reason, Ctx};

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

/// The rigid motion of a joint of `kind` about/along the unit `axis` by `q`.
pub(crate) fn joint_motion(kind: JointKind, axis: &Vector3<f64>, q: f64) -> Transform {
    match kind {
        JointKind::Revolute => Transform::new(Transform::rotation_about(axis, q), Vector3::zeros()),
        JointKind::Prismatic => Transform::new(Matrix3::identity(), axis * q),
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

/// Reads, assembles and checks.
pub(super) fn build(text: &str, file: &str, opts: &BuildOptions) -> Result<Model, ModelError> {
    check_options(file, opts)?;
    let text = declare_prefixes(text, file)?;
    let doc = roxmltree::Document::parse_with_options(&text, parsing_options()).map_err(|e| {
        ModelError::Xml {
            file: file.to_string(),
            reason: xml_reason(&e),
        }
    })?;
    let robot = read::read_robot(&Ctx { file, doc: &doc })?;
    let mut model = tree::assemble(robot, file, opts)?;
    checks::apply(&mut model)?;
    Ok(model)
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
        let m = build(
            &chain(checks::MAX_CHECKED_DOF),
            "c.urdf",
            &BuildOptions::default(),
        )
        .unwrap();
        assert!(m.warnings.is_empty(), "{:?}", m.warnings);
        let m = build(
            &chain(checks::MAX_CHECKED_DOF + 1),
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

    /// The strict reader and urdf-rs read the same values from every shipped robot (on the
    /// elements urdf-rs supports): masses, inertias, inertial and joint origins, axes, limits,
    /// damping, friction, mimic factors.
    #[test]
    fn urdf_rs_agrees_on_every_shipped_robot() {
        let root = env!("CARGO_MANIFEST_DIR");
        let mut files = Vec::new();
        for dir in [
            "robots",
            "robots/panda",
            "tests/fixtures/reference/urdf",
            "tests/fixtures/robots",
        ] {
            for e in std::fs::read_dir(format!("{root}/{dir}")).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "urdf") {
                    files.push(p);
                }
            }
        }
        assert!(files.len() >= 10, "{files:?}");
        let close = |a: &Transform, b: &urdf_rs::Pose, what: &str| {
            let t = Transform::from_xyz_rpy(b.xyz.0, b.rpy.0);
            assert!(
                (a.trans - t.trans).amax() < 1e-15 && (a.rot - t.rot).amax() < 1e-15,
                "{what}"
            );
        };
        let mut compared = 0;
        for f in &files {
            let text = std::fs::read_to_string(f).unwrap();
            if text.contains("quat_xyzw") {
                continue; // urdf-rs has no URDF 1.1 quaternions
            }
            let Ok(theirs) = urdf_rs::read_from_string(&text) else {
                continue;
            };
            let file = f.display().to_string();
            let text = declare_prefixes(&text, &file).unwrap();
            let doc = roxmltree::Document::parse_with_options(&text, parsing_options()).unwrap();
            let ours = read::read_robot(&Ctx {
                file: &file,
                doc: &doc,
            })
            .unwrap();
            for l in &ours.links {
                let t = theirs.links.iter().find(|t| t.name == l.name).unwrap();
                let what = format!("{file}: link {}", l.name);
                match &l.inertial {
                    Some(i) => {
                        let ti = &t.inertial.inertia;
                        assert_eq!(i.mass, t.inertial.mass.value, "{what}");
                        assert_eq!(
                            i.inertia,
                            [ti.ixx, ti.ixy, ti.ixz, ti.iyy, ti.iyz, ti.izz],
                            "{what}"
                        );
                        close(&i.origin, &t.inertial.origin, &what);
                    }
                    None => assert_eq!(t.inertial.mass.value, 0.0, "{what}"),
                }
                assert_eq!(l.collisions.len(), t.collision.len(), "{what}");
            }
            for j in &ours.joints {
                let t = theirs.joints.iter().find(|t| t.name == j.name).unwrap();
                let what = format!("{file}: joint {}", j.name);
                close(&j.origin, &t.origin, &what);
                assert_eq!(
                    (&j.parent, &j.child),
                    (&t.parent.link, &t.child.link),
                    "{what}"
                );
                assert_eq!(j.axis, Vector3::from(t.axis.xyz.0), "{what}");
                if let Some((lo, hi)) = j.limit {
                    assert_eq!(
                        (lo.unwrap_or(0.0), hi.unwrap_or(0.0)),
                        (t.limit.lower, t.limit.upper),
                        "{what}"
                    );
                }
                if let Some(d) = &t.dynamics {
                    assert_eq!((j.damping, j.friction), (d.damping, d.friction), "{what}");
                }
                if let (Some(m), Some(tm)) = (&j.mimic, &t.mimic) {
                    assert_eq!(
                        (m.multiplier, m.offset),
                        (tm.multiplier.unwrap_or(1.0), tm.offset.unwrap_or(0.0)),
                        "{what}"
                    );
                }
                compared += 1;
            }
        }
        assert!(compared >= 40, "{compared} joints compared");
    }
}
