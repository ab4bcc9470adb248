//! Property tests over random robots: trees and chains of 1–30 joints of mixed types
//! (revolute, continuous, prismatic, fixed), random axes (axis-aligned and general), random
//! origins with rpy, random physical inertias. Every robot is generated as URDF **text** and goes
//! through the real parser.
//!
//! Identities checked: the RNEA/ABA round trip `FD(q, q̇, RNEA(q, q̇, q̈)) = q̈`; M(q) symmetric
//! positive definite and equal to RNEA's columns; `Y(q, q̇, q̈)·π = τ`; the frame Jacobian against
//! central finite differences of the frame pose; a link split in two by a fixed joint (its inertia
//! shared between the halves, some children moved to the new half) gives the same M, τ and frame
//! poses as the merged link; and continuous joints are 2π-periodic over many turns, with
//! `Model::wrap_angles` changing nothing in the dynamics.

use nalgebra::{DMatrix, Matrix3, Rotation3};
use proptest::prelude::*;
use sensorless::dynamics::{
    forward_dynamics, frame_jacobian, frame_pose, inverse_dynamics, mass_matrix, torque_regressor,
    Workspace,
};
use sensorless::model::{BuildOptions, JointKind, Model};
use sensorless::spatial::Transform;
use std::fmt::Write as _;

const MAX_JOINTS: usize = 30;

/// One joint of a generated robot and the link it moves.
#[derive(Clone, Debug)]
struct JointSpec {
    /// Where the parent link is chosen among the links before (0..1), unless a chain.
    parent_sel: f64,
    /// 0 revolute, 1 continuous, 2 prismatic, 3 fixed.
    kind: u8,
    /// 0, 1, 2: ±x, ±y, ±z; 3: the general direction `dir`.
    axis_sel: u8,
    negative_axis: bool,
    dir: [f64; 3],
    xyz: [f64; 3],
    rpy: [f64; 3],
    mass: f64,
    com: [f64; 3],
    /// Box dimensions: the inertia of a solid box, always physical.
    dims: [f64; 3],
    inertial_rpy: [f64; 3],
    damping: f64,
    friction: f64,
}

#[derive(Clone, Debug)]
struct RobotSpec {
    chain: bool,
    joints: Vec<JointSpec>,
}

fn v3(lo: f64, hi: f64) -> impl Strategy<Value = [f64; 3]> {
    [lo..hi, lo..hi, lo..hi]
}

fn joint_spec() -> impl Strategy<Value = JointSpec> {
    (
        (0.0..1.0f64, 0u8..4, 0u8..4, any::<bool>(), v3(-1.0, 1.0)),
        (v3(-0.4, 0.4), v3(-3.1, 3.1)),
        (0.2..5.0f64, v3(-0.2, 0.2), v3(0.02, 0.4), v3(-3.1, 3.1)),
        (0.0..1.0f64, 0.0..0.5f64),
    )
        .prop_map(
            |(
                (parent_sel, kind, axis_sel, negative_axis, dir),
                (xyz, rpy),
                (mass, com, dims, inertial_rpy),
                (damping, friction),
            )| JointSpec {
                parent_sel,
                kind,
                axis_sel,
                negative_axis,
                dir,
                xyz,
                rpy,
                mass,
                com,
                dims,
                inertial_rpy,
                damping,
                friction,
            },
        )
}

fn robot_spec() -> impl Strategy<Value = RobotSpec> {
    (
        any::<bool>(),
        any::<bool>(),
        prop::collection::vec(joint_spec(), 1..=MAX_JOINTS),
    )
        .prop_map(|(chain, quarter_turns, mut joints)| {
            // at least one moving joint: the first one never is fixed
            if joints[0].kind == 3 {
                joints[0].kind = 0;
            }
            if quarter_turns {
                // placements turned by multiples of π/2, as industrial arms are: every joint
                // axis then lies along a base axis at q = 0, and the mass matrix takes its
                // planar-rotation path (model/aligned.rs)
                let quarter = std::f64::consts::FRAC_PI_2;
                for j in &mut joints {
                    j.rpy = j.rpy.map(|a| (a / quarter).round() * quarter);
                }
            }
            RobotSpec { chain, joints }
        })
}

fn fmt3(v: &[f64; 3]) -> String {
    format!("{:?} {:?} {:?}", v[0], v[1], v[2])
}

/// Principal moments of a solid box of mass `m` and dimensions `d`.
fn box_inertia(m: f64, d: &[f64; 3]) -> [f64; 3] {
    let (a, b, c) = (d[0] * d[0], d[1] * d[1], d[2] * d[2]);
    [m * (b + c) / 12.0, m * (a + c) / 12.0, m * (a + b) / 12.0]
}

/// An inertial element: mass, COM origin with rpy, principal moments (off-diagonals zero).
fn inertial_xml(mass: f64, xyz: &[f64; 3], rpy: &[f64; 3], i: &[f64; 3]) -> String {
    format!(
        r#"<inertial><origin xyz="{}" rpy="{}"/><mass value="{mass:?}"/><inertia ixx="{:?}" ixy="0" ixz="0" iyy="{:?}" iyz="0" izz="{:?}"/></inertial>"#,
        fmt3(xyz),
        fmt3(rpy),
        i[0],
        i[1],
        i[2]
    )
}

fn axis_of(j: &JointSpec) -> [f64; 3] {
    let s = if j.negative_axis { -1.0 } else { 1.0 };
    match j.axis_sel {
        0 => [s, 0.0, 0.0],
        1 => [0.0, s, 0.0],
        2 => [0.0, 0.0, s],
        _ => {
            let d = j.dir;
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if n < 0.2 {
                [0.3, -0.5, 0.8]
            } else {
                // not normalised on purpose: the loader normalises
                [d[0] * 1.7, d[1] * 1.7, d[2] * 1.7]
            }
        }
    }
}

fn parent_of(spec: &RobotSpec, k: usize) -> usize {
    if spec.chain {
        k
    } else {
        ((spec.joints[k].parent_sel * (k + 1) as f64) as usize).min(k)
    }
}

const KINDS: [&str; 4] = ["revolute", "continuous", "prismatic", "fixed"];

/// One joint element, `origin` given as xyz/rpy text.
fn joint_xml(j: &JointSpec, k: usize, parent: &str, xyz: &str, rpy: &str) -> String {
    let kind = KINDS[j.kind as usize];
    let mut s = format!(
        r#"<joint name="j{k}" type="{kind}"><parent link="{parent}"/><child link="l{}"/><origin xyz="{xyz}" rpy="{rpy}"/>"#,
        k + 1
    );
    if j.kind != 3 {
        let _ = write!(s, r#"<axis xyz="{}"/>"#, fmt3(&axis_of(j)));
        let _ = write!(
            s,
            r#"<dynamics damping="{:?}" friction="{:?}"/>"#,
            j.damping, j.friction
        );
    }
    match j.kind {
        0 => s.push_str(r#"<limit lower="-3.2" upper="3.2" effort="100" velocity="5"/>"#),
        2 => s.push_str(r#"<limit lower="-0.6" upper="0.6" effort="100" velocity="1"/>"#),
        _ => {}
    }
    s.push_str("</joint>\n");
    s
}

/// The robot as URDF text: links `l0` (the root, massless) .. `lN`, joints `j0` .. `jN-1`
/// (joint k moves link k+1).
fn to_urdf(spec: &RobotSpec) -> String {
    let mut s =
        String::from("<?xml version=\"1.0\"?>\n<robot name=\"random\">\n<link name=\"l0\"/>\n");
    for (k, j) in spec.joints.iter().enumerate() {
        let i = box_inertia(j.mass, &j.dims);
        let _ = writeln!(
            s,
            r#"<link name="l{}">{}</link>"#,
            k + 1,
            inertial_xml(j.mass, &j.com, &j.inertial_rpy, &i)
        );
    }
    for (k, j) in spec.joints.iter().enumerate() {
        let p = parent_of(spec, k);
        s.push_str(&joint_xml(
            j,
            k,
            &format!("l{p}"),
            &fmt3(&j.xyz),
            &fmt3(&j.rpy),
        ));
    }
    s.push_str("</robot>\n");
    s
}

fn rpy_of(r: &Matrix3<f64>) -> [f64; 3] {
    let (a, b, c) = Rotation3::from_matrix_unchecked(*r).euler_angles();
    [a, b, c]
}

fn xyz_rpy(t: &Transform) -> (String, String) {
    (
        fmt3(&[t.trans.x, t.trans.y, t.trans.z]),
        fmt3(&rpy_of(&t.rot)),
    )
}

/// The same robot with link `l{split}` cut in two: `l{split}` keeps a fraction `f` of its
/// inertial, a new link `extra` fixed to it at `cut` carries the rest (expressed in its own
/// frame), and every child joint of `l{split}` whose index is odd hangs from `extra` instead
/// (its origin re-expressed so that nothing moves).
fn to_urdf_split(spec: &RobotSpec, split: usize, f: f64, cut: &Transform) -> String {
    let cut_inv = cut.inverse();
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<robot name=\"random_split\">\n<link name=\"l0\"/>\n",
    );
    for (k, j) in spec.joints.iter().enumerate() {
        let i = box_inertia(j.mass, &j.dims);
        if k + 1 == split {
            let part = |x: f64| [i[0] * x, i[1] * x, i[2] * x];
            let _ = writeln!(
                s,
                r#"<link name="l{}">{}</link>"#,
                k + 1,
                inertial_xml(j.mass * f, &j.com, &j.inertial_rpy, &part(f))
            );
            // the inertial origin seen from `extra`
            let o = Transform::from_xyz_rpy(j.com, j.inertial_rpy);
            let ob = cut_inv.compose(&o);
            let _ = writeln!(
                s,
                r#"<link name="extra">{}</link>"#,
                inertial_xml(
                    j.mass * (1.0 - f),
                    &[ob.trans.x, ob.trans.y, ob.trans.z],
                    &rpy_of(&ob.rot),
                    &part(1.0 - f)
                )
            );
            let (xyz, rpy) = xyz_rpy(cut);
            let _ = writeln!(
                s,
                r#"<joint name="cut" type="fixed"><parent link="l{}"/><child link="extra"/><origin xyz="{xyz}" rpy="{rpy}"/></joint>"#,
                k + 1
            );
        } else {
            let _ = writeln!(
                s,
                r#"<link name="l{}">{}</link>"#,
                k + 1,
                inertial_xml(j.mass, &j.com, &j.inertial_rpy, &i)
            );
        }
    }
    for (k, j) in spec.joints.iter().enumerate() {
        let p = parent_of(spec, k);
        if p == split && k % 2 == 1 {
            let o = cut_inv.compose(&Transform::from_xyz_rpy(j.xyz, j.rpy));
            let (xyz, rpy) = xyz_rpy(&o);
            s.push_str(&joint_xml(j, k, "extra", &xyz, &rpy));
        } else {
            s.push_str(&joint_xml(
                j,
                k,
                &format!("l{p}"),
                &fmt3(&j.xyz),
                &fmt3(&j.rpy),
            ));
        }
    }
    s.push_str("</robot>\n");
    s
}

fn load(text: &str) -> Model {
    Model::from_urdf_str(text, "random.urdf", &BuildOptions::default())
        .unwrap_or_else(|e| panic!("a generated robot must load: {e}\n{text}"))
}

/// A state for the model: angles in [-π, π], slides in [-0.5, 0.5].
fn state(model: &Model, raw: &[f64], scale: f64) -> Vec<f64> {
    model
        .coords()
        .iter()
        .zip(raw)
        .map(|(c, r)| match c.kind {
            JointKind::Revolute => r * std::f64::consts::PI * scale,
            JointKind::Prismatic => r * 0.5 * scale,
        })
        .collect()
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let d: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    let n: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    d / n.max(1.0)
}

fn raw_state() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-1.0..1.0f64, MAX_JOINTS)
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 64,
        max_shrink_iters: 200,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn rnea_aba_round_trip_and_spd_mass_matrix(
        spec in robot_spec(), rq in raw_state(), rqd in raw_state(), rqdd in raw_state()
    ) {
        let text = to_urdf(&spec);
        let model = load(&text);
        let n = model.dof();
        let (q, qd, qdd) = (state(&model, &rq, 1.0), state(&model, &rqd, 2.0), state(&model, &rqdd, 5.0));
        let mut ws = Workspace::new(&model);
        let mut tau = vec![0.0; n];
        inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, None, &mut tau);
        let mut qdd2 = vec![0.0; n];
        forward_dynamics(&model, &mut ws, &q, &qd, &tau, None, &mut qdd2);
        let e = rel_err(&qdd2, &qdd);
        prop_assert!(e < 1e-8, "FD(RNEA) round trip: rel. error {e:e}, n = {n}\n{text}");

        let mut m = DMatrix::zeros(n, n);
        mass_matrix(&model, &mut ws, &q, &mut m);
        let scale = m.amax();
        prop_assert!((&m - m.transpose()).amax() <= 1e-12 * scale, "M symmetric");
        let eig = m.clone().symmetric_eigen().eigenvalues;
        prop_assert!(eig.min() > 0.0, "M positive definite: {eig}");
        prop_assert!(m.clone().cholesky().is_some());
        // M's columns from RNEA (no velocity, friction off): M e_i = τ(e_i) − τ(0)
        let free = model.with_friction(false);
        let zero = vec![0.0; n];
        let mut t0 = vec![0.0; n];
        inverse_dynamics(&free, &mut ws, &q, &zero, &zero, None, &mut t0);
        for i in 0..n {
            let mut ei = zero.clone();
            ei[i] = 1.0;
            let mut ti = vec![0.0; n];
            inverse_dynamics(&free, &mut ws, &q, &zero, &ei, None, &mut ti);
            for r in 0..n {
                prop_assert!((ti[r] - t0[r] - m[(r, i)]).abs() <= 1e-9 * scale.max(1.0));
            }
        }
    }

    #[test]
    fn regressor_times_params_is_tau(
        spec in robot_spec(), rq in raw_state(), rqd in raw_state(), rqdd in raw_state()
    ) {
        let text = to_urdf(&spec);
        let model = load(&text);
        let n = model.dof();
        let (q, qd, qdd) = (state(&model, &rq, 1.0), state(&model, &rqd, 2.0), state(&model, &rqdd, 5.0));
        let mut ws = Workspace::new(&model);
        let mut tau = vec![0.0; n];
        inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, None, &mut tau);
        let mut y = DMatrix::zeros(n, model.nparams());
        torque_regressor(&model, &mut ws, &q, &qd, &qdd, &mut y);
        let yp = &y * model.params();
        let e = rel_err(yp.as_slice(), &tau);
        prop_assert!(e < 1e-9, "Y·π vs τ: rel. error {e:e}\n{text}");
    }

    #[test]
    fn jacobian_matches_finite_differences(
        spec in robot_spec(), rq in raw_state(), frame_sel in 0.0..1.0f64
    ) {
        let text = to_urdf(&spec);
        let model = load(&text);
        let n = model.dof();
        let q = state(&model, &rq, 1.0);
        let frame = ((frame_sel * model.frames().len() as f64) as usize).min(model.frames().len() - 1);
        let mut ws = Workspace::new(&model);
        let mut j = DMatrix::zeros(6, n);
        frame_jacobian(&model, &mut ws, &q, frame, &mut j);
        let h = 1e-6;
        for c in 0..n {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[c] += h;
            qm[c] -= h;
            let pp = frame_pose(&model, &mut ws, &qp, frame);
            let pm = frame_pose(&model, &mut ws, &qm, frame);
            let v = (pp.trans - pm.trans) / (2.0 * h);
            // angular velocity, world axes: R(q+h)·R(q−h)ᵀ ≈ 1 + [2h·ω]×; its skew part
            // (sin θ·[k]×) is accurate at small angles, where acos-based axis-angle is not
            let dr = pp.rot * pm.rot.transpose();
            let sk = (dr - dr.transpose()) * 0.5;
            let w = nalgebra::Vector3::new(sk[(2, 1)], sk[(0, 2)], sk[(1, 0)]) / (2.0 * h);
            let fd = [v.x, v.y, v.z, w.x, w.y, w.z];
            for r in 0..6 {
                prop_assert!(
                    (j[(r, c)] - fd[r]).abs() < 1e-6 * (1.0 + j.column(c).amax()),
                    "J[{r},{c}] = {} vs finite difference {} (frame {})\n{text}",
                    j[(r, c)], fd[r], model.frames()[frame].name
                );
            }
        }
    }

    #[test]
    fn a_link_split_by_a_fixed_joint_is_the_merged_link(
        spec in robot_spec(), rq in raw_state(), rqd in raw_state(),
        split_sel in 0.0..1.0f64, f in 0.1..0.9f64,
        cut_xyz in v3(-0.3, 0.3), cut_rpy in v3(-3.1, 3.1)
    ) {
        let split = 1 + ((split_sel * spec.joints.len() as f64) as usize).min(spec.joints.len() - 1);
        let cut = Transform::from_xyz_rpy(cut_xyz, cut_rpy);
        let merged = load(&to_urdf(&spec));
        let text = to_urdf_split(&spec, split, f, &cut);
        let parted = load(&text);
        prop_assert_eq!(merged.dof(), parted.dof());
        // the same coordinates; their order may differ (the children moved to `extra` come
        // first among the split link's children): compare through the permutation
        let mut names_a = merged.coord_names();
        let mut names_b = parted.coord_names();
        let perm: Vec<usize> = names_a.iter().map(|c| parted.coord_index(c).unwrap()).collect();
        names_a.sort();
        names_b.sort();
        prop_assert_eq!(names_a, names_b);
        prop_assert_eq!(parted.frames().len(), merged.frames().len() + 1);
        let n = merged.dof();
        let (q, qd) = (state(&merged, &rq, 1.0), state(&merged, &rqd, 2.0));
        let (mut qb, mut qdb) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n {
            qb[perm[i]] = q[i];
            qdb[perm[i]] = qd[i];
        }
        let mut wa = Workspace::new(&merged);
        let mut wb = Workspace::new(&parted);
        let (mut ma, mut mb) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
        mass_matrix(&merged, &mut wa, &q, &mut ma);
        mass_matrix(&parted, &mut wb, &qb, &mut mb);
        let scale = ma.amax().max(1.0);
        for i in 0..n {
            for j in 0..n {
                prop_assert!((ma[(i, j)] - mb[(perm[i], perm[j])]).abs() <= 1e-10 * scale,
                    "M[{i},{j}] merged {} vs split {}\n{text}", ma[(i, j)], mb[(perm[i], perm[j])]);
            }
        }
        let (mut ta, mut tb) = (vec![0.0; n], vec![0.0; n]);
        inverse_dynamics(&merged, &mut wa, &q, &qd, &qd, None, &mut ta);
        inverse_dynamics(&parted, &mut wb, &qb, &qdb, &qdb, None, &mut tb);
        let tb: Vec<f64> = perm.iter().map(|&k| tb[k]).collect();
        prop_assert!(rel_err(&tb, &ta) < 1e-10, "τ merged vs split");
        for (fi, fr) in merged.frames().iter().enumerate() {
            let fj = parted.frame_id(&fr.name).unwrap();
            let a = frame_pose(&merged, &mut wa, &q, fi);
            let b = frame_pose(&parted, &mut wb, &qb, fj);
            prop_assert!((a.trans - b.trans).amax() < 1e-10 && (a.rot - b.rot).amax() < 1e-10,
                "frame {} moved", fr.name);
        }
    }

    #[test]
    fn continuous_joints_are_periodic_over_many_turns(
        spec in robot_spec(), rq in raw_state(), rqd in raw_state(),
        turns in prop::collection::vec(-1000i32..1000, MAX_JOINTS)
    ) {
        let mut spec = spec;
        // make continuous joints common
        for (k, j) in spec.joints.iter_mut().enumerate() {
            if k % 2 == 0 && j.kind != 2 {
                j.kind = 1;
            }
        }
        let model = load(&to_urdf(&spec));
        let n = model.dof();
        let (q, qd) = (state(&model, &rq, 1.0), state(&model, &rqd, 2.0));
        let mut q_turned = q.clone();
        for (k, c) in model.coords().iter().enumerate() {
            if c.continuous {
                q_turned[k] += std::f64::consts::TAU * f64::from(turns[k]);
            }
        }
        let mut q_wrapped = q_turned.clone();
        model.wrap_angles(&mut q_wrapped);
        for (k, c) in model.coords().iter().enumerate() {
            if c.continuous {
                prop_assert!(q_wrapped[k] > -std::f64::consts::PI - 1e-12 && q_wrapped[k] <= std::f64::consts::PI + 1e-12);
                // the same angle (or its twin across the ±π boundary)
                let d = (q_wrapped[k] - q[k]).abs();
                prop_assert!(d < 1e-9 || (d - std::f64::consts::TAU).abs() < 1e-9, "wrapped {} vs {}", q_wrapped[k], q[k]);
            } else {
                prop_assert_eq!(q_wrapped[k], q_turned[k]);
            }
        }
        let mut ws = Workspace::new(&model);
        let mut t = vec![0.0; n];
        inverse_dynamics(&model, &mut ws, &q, &qd, &qd, None, &mut t);
        let mut m = DMatrix::zeros(n, n);
        mass_matrix(&model, &mut ws, &q, &mut m);
        for qq in [&q_turned, &q_wrapped] {
            let mut t2 = vec![0.0; n];
            inverse_dynamics(&model, &mut ws, qq, &qd, &qd, None, &mut t2);
            prop_assert!(rel_err(&t2, &t) < 1e-8, "τ periodic");
            let mut m2 = DMatrix::zeros(n, n);
            mass_matrix(&model, &mut ws, qq, &mut m2);
            prop_assert!((&m2 - &m).amax() < 1e-8 * m.amax().max(1.0), "M periodic");
            let mut qdd = vec![0.0; n];
            forward_dynamics(&model, &mut ws, qq, &qd, &t, None, &mut qdd);
            prop_assert!(rel_err(&qdd, &qd) < 1e-7, "FD periodic");
        }
    }
}

/// The generator itself: the URDF it writes has the joint kinds and counts asked for.
#[test]
fn the_generator_writes_what_it_is_asked() {
    let j = JointSpec {
        parent_sel: 0.0,
        kind: 2,
        axis_sel: 3,
        negative_axis: false,
        dir: [0.1, 0.2, 0.3],
        xyz: [0.1, 0.0, 0.0],
        rpy: [0.0, 0.5, 0.0],
        mass: 1.0,
        com: [0.0; 3],
        dims: [0.1, 0.2, 0.3],
        inertial_rpy: [0.0; 3],
        damping: 0.1,
        friction: 0.0,
    };
    let spec = RobotSpec {
        chain: true,
        joints: vec![
            j.clone(),
            JointSpec {
                kind: 3,
                ..j.clone()
            },
            JointSpec { kind: 1, ..j },
        ],
    };
    let m = load(&to_urdf(&spec));
    assert_eq!(m.dof(), 2);
    assert_eq!(m.frames().len(), 4);
    assert_eq!(m.coords()[0].kind, JointKind::Prismatic);
    assert!(m.coords()[1].continuous);
    let split = load(&to_urdf_split(
        &spec,
        1,
        0.5,
        &Transform::from_xyz_rpy([0.1, 0.0, 0.0], [0.0, 0.0, 1.0]),
    ));
    assert_eq!(split.frames().len(), 5);
}
