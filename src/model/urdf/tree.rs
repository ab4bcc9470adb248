//! Tree assembly: from the links and joints as read to the model's bodies, frames and
//! coordinates, in named steps (each one a function below, called in this order by
//! [`assemble`]):
//!
//! 1. [`link_inertias`]: each link's spatial inertia about its frame (negative mass refused);
//! 2. [`connect`]: parent and child of every joint, the single root, loops named;
//! 3. [`check_locks`] and [`joint_data`]: `--lock`, kinds, unit axes, limits, mimic leaders;
//! 4. [`walk`]: depth-first from the root, moving joints become bodies (`parent[i] < i`), fixed
//!    and locked ones merge their child into the body they hang on, every link becomes a frame;
//! 5. [`physical_checks`]: the inertias that move with a body are checked physical (a link fixed
//!    to the world never enters the dynamics and is not warned about);
//! 6. [`coordinates`]: one per moving joint that is not a mimic follower, followers bound to
//!    their leader's.

use super::read::{RawJoint, RawRobot, UrdfKind};
use super::{joint_motion, BuildOptions};
use crate::error::ModelError;
use crate::model::{aligned, Body, Coordinate, Frame, JointKind, LinkInfo, Model};
use crate::spatial::{SpatialInertia, Transform};
use nalgebra::{Matrix3, Vector3};
use std::collections::HashMap;

/// Builds the model from what was read; the mass-matrix checks are [`super::checks`]'.
pub(super) fn assemble(
    robot: RawRobot,
    file: &str,
    opts: &BuildOptions,
) -> Result<Model, ModelError> {
    let mut warnings = robot.warnings.clone();
    if robot.links.is_empty() {
        return Err(ModelError::NoLinks { file: file.into() });
    }
    let (links, inertias) = link_inertias(&robot, file)?;
    let tree = connect(&robot, file)?;
    check_locks(&robot, opts, file, &mut warnings)?;
    let jdata = joint_data(&robot, opts, file, &mut warnings)?;
    let (mut bodies, body_of_joint, frames) = walk(&robot, &tree, &jdata, &inertias, file)?;
    physical_checks(&links, &inertias, &frames, file, opts, &mut warnings)?;
    let coords = coordinates(
        &robot,
        &jdata,
        &mut bodies,
        &body_of_joint,
        file,
        &mut warnings,
    )?;
    Ok(Model {
        name: robot.name,
        file: file.to_string(),
        layout: Model::layout_of(bodies.len(), &coords, opts.friction),
        aligned: aligned::align(&bodies),
        bodies,
        coords,
        frames,
        links,
        gravity: opts.gravity,
        friction: opts.friction,
        coulomb_smoothing: opts.coulomb_smoothing,
        warnings,
        massless_joint: None,
    })
}

/// A link's inertia as read, with what is wrong with it if it is not physical.
pub(super) struct LinkInertia {
    spatial: SpatialInertia,
    not_physical: Option<String>,
}

/// Step 1: each link's spatial inertia about its own frame.
fn link_inertias(
    robot: &RawRobot,
    file: &str,
) -> Result<(Vec<LinkInfo>, Vec<LinkInertia>), ModelError> {
    let mut links = Vec::with_capacity(robot.links.len());
    let mut inertias = Vec::with_capacity(robot.links.len());
    for l in &robot.links {
        let (mass, com, spatial, not_physical) = match &l.inertial {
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
                (
                    m,
                    o.trans,
                    SpatialInertia::from_com(m, &o.trans, &i_com),
                    check.err(),
                )
            }
            None => (0.0, Vector3::zeros(), SpatialInertia::ZERO, None),
        };
        links.push(LinkInfo {
            name: l.name.clone(),
            mass,
            com,
            collisions: l.collisions.clone(),
        });
        inertias.push(LinkInertia {
            spatial,
            not_physical,
        });
    }
    Ok((links, inertias))
}

/// The tree's shape: per link its parent joint and child joints, per joint its child link.
pub(super) struct Tree {
    parent_joint: Vec<Option<usize>>,
    children: Vec<Vec<usize>>,
    joint_child: Vec<usize>,
    joint_parent: Vec<usize>,
    root: usize,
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

impl Tree {
    fn loop_error(&self, robot: &RawRobot, file: &str, start: usize) -> ModelError {
        let parent_link = |l: usize| self.parent_joint[l].map(|j| self.joint_parent[j]);
        let cycle = find_loop(start, &parent_link);
        let joint = cycle
            .first()
            .and_then(|&l| self.parent_joint[l])
            .map(|j| robot.joints[j].name.clone())
            .unwrap_or_default();
        ModelError::KinematicLoop {
            file: file.into(),
            joint,
            links: cycle.iter().map(|&l| robot.links[l].name.clone()).collect(),
        }
    }
}

/// Step 2: joints' links exist, every link has at most one parent, there is one root.
fn connect(robot: &RawRobot, file: &str) -> Result<Tree, ModelError> {
    let link_index: HashMap<&str, usize> = robot
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();
    let nl = robot.links.len();
    let mut parent_joint: Vec<Option<usize>> = vec![None; nl];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); nl];
    let mut joint_child = Vec::with_capacity(robot.joints.len());
    let mut joint_parent = Vec::with_capacity(robot.joints.len());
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
        joint_parent.push(p);
    }
    let mut tree = Tree {
        parent_joint,
        children,
        joint_child,
        joint_parent,
        root: 0,
    };
    let roots: Vec<usize> = (0..nl)
        .filter(|&l| tree.parent_joint[l].is_none())
        .collect();
    match roots[..] {
        [] => Err(tree.loop_error(robot, file, 0)),
        [root] => {
            tree.root = root;
            Ok(tree)
        }
        _ => Err(ModelError::RootCount {
            file: file.into(),
            links: roots.iter().map(|&l| robot.links[l].name.clone()).collect(),
        }),
    }
}

/// Step 3a: every `--lock` names a moving joint; a value outside its limits is a warning.
fn check_locks(
    robot: &RawRobot,
    opts: &BuildOptions,
    file: &str,
    warnings: &mut Vec<String>,
) -> Result<(), ModelError> {
    for (name, v) in &opts.locks {
        let bad = |reason: &str| ModelError::BadLock {
            file: file.into(),
            joint: name.clone(),
            reason: reason.into(),
        };
        match robot.joints.iter().find(|j| &j.name == name) {
            None => return Err(bad("no joint of that name")),
            Some(j) if j.kind == UrdfKind::Fixed => return Err(bad("the joint is fixed already")),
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
    Ok(())
}

/// A joint as the walk needs it.
pub(super) struct JointData {
    /// `None`: fixed.
    kind: Option<JointKind>,
    continuous: bool,
    /// Unit axis (moving joints).
    axis: Vector3<f64>,
    lock: Option<f64>,
    /// Leader joint, multiplier, offset.
    mimic: Option<(usize, f64, f64)>,
}

/// The leader of joint `j`'s `<mimic>`, checked.
fn mimic_leader(
    robot: &RawRobot,
    joint_by_name: &HashMap<&str, usize>,
    j: &RawJoint,
    file: &str,
) -> Result<Option<(usize, f64, f64)>, ModelError> {
    let Some(m) = &j.mimic else { return Ok(None) };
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
    Ok(Some((leader, m.multiplier, m.offset)))
}

/// Step 3b: kinds, unit axes, limits in order, mimic leaders, locks (a locked leader locks its
/// followers at the corresponding position).
fn joint_data(
    robot: &RawRobot,
    opts: &BuildOptions,
    file: &str,
    warnings: &mut Vec<String>,
) -> Result<Vec<JointData>, ModelError> {
    let lock_of: HashMap<&str, f64> = opts.locks.iter().map(|(n, v)| (n.as_str(), *v)).collect();
    let joint_by_name: HashMap<&str, usize> = robot
        .joints
        .iter()
        .enumerate()
        .map(|(i, j)| (j.name.as_str(), i))
        .collect();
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
        let mimic = if kind.is_some() {
            mimic_leader(robot, &joint_by_name, j, file)?
        } else {
            if let Some(m) = &j.mimic {
                warnings.push(format!(
                    "{file}: joint '{}': <mimic joint='{}'> ignored: the joint is fixed",
                    j.name, m.leader
                ));
            }
            None
        };
        jdata.push(JointData {
            kind,
            continuous,
            axis,
            lock: lock_of.get(j.name.as_str()).copied(),
            mimic,
        });
    }
    for ji in 0..jdata.len() {
        if let Some((leader, mult, off)) = jdata[ji].mimic {
            if let (Some(v), None) = (jdata[leader].lock, jdata[ji].lock) {
                jdata[ji].lock = Some(mult * v + off);
            }
        }
    }
    Ok(jdata)
}

/// What [`walk`] returns: bodies, the body of each moving joint, one frame per link.
type Walked = (Vec<Body>, Vec<Option<usize>>, Vec<Frame>);

/// Step 4: the depth-first walk. Returns the bodies (coordinates not yet bound), the body of
/// each moving joint, and one frame per link (file order).
fn walk(
    robot: &RawRobot,
    tree: &Tree,
    jdata: &[JointData],
    inertias: &[LinkInertia],
    file: &str,
) -> Result<Walked, ModelError> {
    let nl = robot.links.len();
    let mut bodies: Vec<Body> = Vec::new();
    let mut body_of_joint: Vec<Option<usize>> = vec![None; robot.joints.len()];
    let mut frames: Vec<Option<Frame>> = vec![None; nl];
    frames[tree.root] = Some(Frame {
        name: robot.links[tree.root].name.clone(),
        body: None,
        placement: Transform::IDENTITY,
        depth: 0,
    });
    // Stack of joints still to walk: (joint, owning body of its parent link, pose of the parent
    // link in that body's frame, depth of the parent link). A joint is processed when popped and
    // its child's joints are pushed in reverse, so bodies come out in depth-first pre-order with
    // children in file order, and parent[i] < i.
    let mut visited = vec![false; nl];
    visited[tree.root] = true;
    let mut stack: Vec<(usize, Option<usize>, Transform, usize)> = tree.children[tree.root]
        .iter()
        .rev()
        .map(|&ji| (ji, None, Transform::IDENTITY, 0))
        .collect();
    while let Some((ji, body, body_from_link, depth)) = stack.pop() {
        let j = &robot.joints[ji];
        let d = &jdata[ji];
        let child = tree.joint_child[ji];
        if visited[child] {
            return Err(tree.loop_error(robot, file, child));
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
                    axis_kind: aligned::snap(&d.axis).1,
                    inertia: inertias[child].spatial,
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
                    let merged = inertias[child].spatial.transformed(&placement);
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
        for &cj in tree.children[child].iter().rev() {
            stack.push((cj, child_body, child_pose, depth + 1));
        }
    }
    if let Some(l) = visited.iter().position(|v| !v) {
        return Err(tree.loop_error(robot, file, l));
    }
    let frames = frames.into_iter().flatten().collect::<Vec<_>>();
    debug_assert_eq!(frames.len(), nl);
    Ok((bodies, body_of_joint, frames))
}

/// Step 5: a link whose inertia is not physical is a warning (an error with `--strict`) when
/// it moves; a link fixed to the world (a massless `world` root, a base plate) never enters
/// the dynamics and is not reported.
fn physical_checks(
    links: &[LinkInfo],
    inertias: &[LinkInertia],
    frames: &[Frame],
    file: &str,
    opts: &BuildOptions,
    warnings: &mut Vec<String>,
) -> Result<(), ModelError> {
    for ((l, i), f) in links.iter().zip(inertias).zip(frames) {
        let (Some(reason), Some(_)) = (&i.not_physical, f.body) else {
            continue;
        };
        if opts.strict {
            return Err(ModelError::InvalidInertia {
                file: file.into(),
                link: l.name.clone(),
                reason: reason.clone(),
            });
        }
        warnings.push(format!(
            "{file}: link '{}': <inertial> is not physical: {reason}",
            l.name
        ));
    }
    Ok(())
}

/// Step 6: coordinates in body order, and mimic followers bound to their leader's.
fn coordinates(
    robot: &RawRobot,
    jdata: &[JointData],
    bodies: &mut [Body],
    body_of_joint: &[Option<usize>],
    file: &str,
    warnings: &mut Vec<String>,
) -> Result<Vec<Coordinate>, ModelError> {
    let joint_of_body: Vec<usize> = {
        let mut v = vec![0; bodies.len()];
        for (ji, b) in body_of_joint.iter().enumerate() {
            if let Some(b) = b {
                v[*b] = ji;
            }
        }
        v
    };
    let mut coords: Vec<Coordinate> = Vec::new();
    for (b, &ji) in joint_of_body.iter().enumerate() {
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
            extra_friction: Default::default(),
        });
    }
    for (b, &ji) in joint_of_body.iter().enumerate() {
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
    Ok(coords)
}
