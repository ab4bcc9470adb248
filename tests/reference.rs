//! The engine against Pinocchio 4.1 (tests/fixtures/reference/*.json, schema in
//! shared/reference/README.md): τ, M, g, c = nle − g, ABA's q̈, the tool frame's placement and
//! world-aligned Jacobian, the joint-torque regressor and the parameters, at every sample, to 1e-9
//! (relative, or absolute below 1); the base-parameter count against the reference rank.
//! And the Panda: loads as it is (8 coordinates, a mimic finger) and as the 7-DOF arm when its
//! finger is locked, with the same arm dynamics at finger position 0.

use crate::common::*;
use nalgebra::DMatrix;
use sensorless::dynamics::params::base_parameter_counts;
use sensorless::dynamics::Workspace;
use sensorless::dynamics::{
    coriolis_torques, frame_jacobian, gravity_torques, momentum_and_beta, torque_regressor,
};
use sensorless::model::{BuildOptions, Model};
use serde_json::Value;

const TOL: f64 = 1e-9;

fn read_json(rel: &str) -> Value {
    let path = repo(rel);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn vec_of(v: &Value, what: &str) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("{what}: not an array"))
        .iter()
        .map(|x| x.as_f64().unwrap_or_else(|| panic!("{what}: not a number")))
        .collect()
}

fn mat_of(v: &Value, what: &str) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .unwrap_or_else(|| panic!("{what}: not an array"))
        .iter()
        .map(|r| vec_of(r, what))
        .collect();
    let nr = rows.len();
    let nc = rows.first().map_or(0, |r| r.len());
    DMatrix::from_fn(nr, nc, |r, c| rows[r][c])
}

/// Loads a reference file and its model (friction off: Pinocchio leaves URDF friction out).
fn reference(name: &str) -> (Value, Model) {
    let json = read_json(&format!("tests/fixtures/reference/{name}.json"));
    let model = load(
        &repo(&format!("tests/fixtures/reference/urdf/{name}.urdf")),
        false,
    );
    (json, model)
}

fn check_reference(name: &str) {
    let (r, model) = reference(name);
    let n = model.dof();
    let names: Vec<String> = r["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect();
    assert_eq!(model.coord_names(), names, "{name}: joint order");
    assert_eq!(n, r["nv"].as_u64().unwrap() as usize, "{name}: dof");
    assert_eq!(model.nparams(), 10 * n, "{name}: nparams without friction");

    // parameters
    let params = vec_of(&r["params"], "params");
    assert_vec_close(
        model.params().as_slice(),
        &params,
        TOL,
        &format!("{name}: params"),
    );

    let tool_name = r["tool_frame"]["name"].as_str().unwrap();
    let tool = model.frame_id(tool_name).expect("tool frame exists");
    let mut ws = Workspace::new(&model);
    let samples = r["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 25, "{name}: sample count");
    let mut y = DMatrix::zeros(n, model.nparams());
    let mut j = DMatrix::zeros(6, n);
    for (s, smp) in samples.iter().enumerate() {
        let w = |k: &str| format!("{name} sample {s}: {k}");
        let q = vec_of(&smp["q"], "q");
        let v = vec_of(&smp["v"], "v");
        let a = vec_of(&smp["a"], "a");

        let tau = rnea(&model, &mut ws, &q, &v, &a);
        assert_vec_close(&tau, &vec_of(&smp["tau"], "tau"), TOL, &w("tau"));

        let m = mass(&model, &mut ws, &q);
        assert_mat_close(&m, &mat_of(&smp["M"], "M"), TOL, &w("M"));

        let mut g = vec![0.0; n];
        gravity_torques(&model, &mut ws, &q, &mut g);
        let g_ref = vec_of(&smp["g"], "g");
        assert_vec_close(&g, &g_ref, TOL, &w("g"));

        let mut c = vec![0.0; n];
        coriolis_torques(&model, &mut ws, &q, &v, &mut c);
        let nle = vec_of(&smp["nle"], "nle");
        let c_ref: Vec<f64> = nle.iter().zip(&g_ref).map(|(a, b)| a - b).collect();
        assert_vec_close(&c, &c_ref, TOL, &w("coriolis = nle - g"));

        // the momentum form: p = M v, β = Cᵀv − g with Pinocchio's C (Ṁ = C + Cᵀ)
        let (mut p, mut beta) = (vec![0.0; n], vec![0.0; n]);
        momentum_and_beta(&model, &mut ws, &q, &v, &mut p, &mut beta);
        let c_mat = mat_of(&smp["C"], "C");
        let ctv = c_mat.transpose() * dvec(&v);
        let beta_ref: Vec<f64> = (0..n).map(|k| ctv[k] - g_ref[k]).collect();
        assert_vec_close(&beta, &beta_ref, TOL, &w("beta = Cᵀv − g"));
        let mv = &m * dvec(&v);
        assert_vec_close(&p, mv.as_slice(), TOL, &w("p = M v"));
        let cv = &c_mat * dvec(&v);
        assert_vec_close(cv.as_slice(), &c_ref, TOL, &w("reference C v = nle − g"));

        let tau_r = vec_of(&smp["tau_random"], "tau_random");
        let ddq = fd(&model, &mut ws, &q, &v, &tau_r);
        assert_vec_close(
            &ddq,
            &vec_of(&smp["ddq_aba"], "ddq_aba"),
            TOL,
            &w("ddq_aba"),
        );

        let pose = frame_jacobian(&model, &mut ws, &q, tool, &mut j);
        let pl = &smp["tool_placement"];
        assert_vec_close(
            pose.trans.as_slice(),
            &vec_of(&pl["translation"], "translation"),
            TOL,
            &w("tool translation"),
        );
        let rot = DMatrix::from_fn(3, 3, |r, c| pose.rot[(r, c)]);
        assert_mat_close(
            &rot,
            &mat_of(&pl["rotation"], "rotation"),
            TOL,
            &w("tool rotation"),
        );
        assert_mat_close(
            &j,
            &mat_of(&smp["J_tool_local_world_aligned"], "J"),
            TOL,
            &w("J_tool_local_world_aligned"),
        );

        torque_regressor(&model, &mut ws, &q, &v, &a, &mut y);
        let y_ref = mat_of(&smp["Y"], "Y");
        assert_eq!(y.shape(), y_ref.shape(), "{}", w("Y shape"));
        for col in 0..y.ncols() {
            let got: Vec<f64> = y.column(col).iter().cloned().collect();
            let exp: Vec<f64> = y_ref.column(col).iter().cloned().collect();
            assert_vec_close(
                &got,
                &exp,
                TOL,
                &w(&format!("Y column {col} ({})", model.param_names()[col])),
            );
        }
    }

    let rank = r["base_params"]["rank"].as_u64().unwrap() as usize;
    let (inertial, with_friction) = base_parameter_counts(&model, 0x5eed);
    assert_eq!(inertial, rank, "{name}: base parameter count");
    assert!(
        with_friction >= inertial,
        "{name}: with friction {with_friction} < inertial {inertial}"
    );
}

#[test]
fn planar_2link_matches_pinocchio() {
    check_reference("planar_2link");
}

#[test]
fn ur5_matches_pinocchio() {
    check_reference("ur5");
}

#[test]
fn base_parameter_count_does_not_depend_on_the_seed() {
    for (name, rank) in [("planar_2link", 6), ("ur5", 36)] {
        let (_, model) = reference(name);
        for seed in [1, 42] {
            assert_eq!(
                base_parameter_counts(&model, seed).0,
                rank,
                "{name} seed {seed}"
            );
        }
    }
}

fn panda_locked(friction: bool) -> Model {
    load_with(
        &panda_file(),
        &BuildOptions {
            locks: vec![("panda_finger_joint1".into(), 0.0)],
            friction,
            ..Default::default()
        },
    )
}

#[test]
fn panda_loads_with_a_mimic_finger() {
    let model = load(&panda_file(), true);
    assert_eq!(model.dof(), 8, "7 arm joints and one finger");
    let mut expected: Vec<String> = (1..=7).map(|k| format!("panda_joint{k}")).collect();
    expected.push("panda_finger_joint1".into());
    assert_eq!(model.coord_names(), expected);
    assert_eq!(model.nbodies(), 9, "the mimic finger is a body of its own");
    let follower = model
        .bodies()
        .iter()
        .find(|b| b.joint_name == "panda_finger_joint2")
        .expect("panda_finger_joint2 is a body");
    assert_eq!(
        model.coords()[follower.coord].name,
        "panda_finger_joint1",
        "the follower is driven by its leader"
    );
    assert_eq!(follower.multiplier, 1.0);
    assert_eq!(follower.offset, 0.0);
    assert!(model.coord_index("panda_finger_joint2").is_err());
    assert_eq!(
        model.nparams(),
        90 + 16,
        "9 bodies and friction of 8 joints"
    );
    // every link is a frame
    for f in [
        "panda_link0",
        "panda_link8",
        "panda_hand",
        "panda_leftfinger",
        "panda_rightfinger",
    ] {
        assert!(model.frame_id(f).is_ok(), "frame {f}");
    }
}

#[test]
fn panda_locked_finger_is_the_7dof_arm() {
    let model = panda_locked(true);
    assert_eq!(model.dof(), 7);
    assert_eq!(model.nbodies(), 7, "fingers merged into the hand");
    let expected: Vec<String> = (1..=7).map(|k| format!("panda_joint{k}")).collect();
    assert_eq!(model.coord_names(), expected);
    // all links are still frames, fingers included
    assert!(model.frame_id("panda_leftfinger").is_ok());
    assert!(model.frame_id("panda_rightfinger").is_ok());
}

#[test]
fn panda_locked_at_zero_equals_free_fingers_at_zero() {
    for friction in [false, true] {
        let free = load_with(
            &panda_file(),
            &BuildOptions {
                friction,
                ..Default::default()
            },
        );
        let locked = panda_locked(friction);
        let mut wf = Workspace::new(&free);
        let mut wl = Workspace::new(&locked);
        let mut rng = rng(7);
        for s in 0..10 {
            let (q7, qd7, qdd7) = random_state(&locked, &mut rng);
            let ext = |v: &[f64]| {
                let mut e = v.to_vec();
                e.push(0.0);
                e
            };
            let (q8, qd8, qdd8) = (ext(&q7), ext(&qd7), ext(&qdd7));
            let mf = mass(&free, &mut wf, &q8);
            let ml = mass(&locked, &mut wl, &q7);
            let block = mf.view((0, 0), (7, 7)).into_owned();
            assert_mat_close(&ml, &block, 1e-12, &format!("sample {s}: arm block of M"));

            let tf = rnea(&free, &mut wf, &q8, &qd8, &qdd8);
            let tl = rnea(&locked, &mut wl, &q7, &qd7, &qdd7);
            assert_vec_close(&tl, &tf[..7], 1e-11, &format!("sample {s}: arm torques"));

            for frame in [
                "panda_hand",
                "panda_leftfinger",
                "panda_rightfinger",
                "panda_link8",
            ] {
                let fi = free.frame_id(frame).unwrap();
                let li = locked.frame_id(frame).unwrap();
                let jf = jacobian(&free, &mut wf, &q8, fi);
                let jl = jacobian(&locked, &mut wl, &q7, li);
                assert_mat_close(
                    &jl,
                    &jf.columns(0, 7).into_owned(),
                    1e-12,
                    &format!("sample {s}: Jacobian of {frame}"),
                );
            }
        }
    }
}

#[test]
fn panda_locked_at_nonzero_opening_moves_the_fingers() {
    // Locking at 0.03 must equal the free model at finger position 0.03 (the mimic finger follows).
    let free = load(&panda_file(), false);
    let locked = load_with(
        &panda_file(),
        &BuildOptions {
            locks: vec![("panda_finger_joint1".into(), 0.03)],
            friction: false,
            ..Default::default()
        },
    );
    let mut wf = Workspace::new(&free);
    let mut wl = Workspace::new(&locked);
    let mut rng = rng(8);
    let (mut q7, _, _) = random_state(&locked, &mut rng);
    q7.truncate(7);
    let mut q8 = q7.clone();
    q8.push(0.03);
    let mf = mass(&free, &mut wf, &q8);
    let ml = mass(&locked, &mut wl, &q7);
    assert_mat_close(
        &ml,
        &mf.view((0, 0), (7, 7)).into_owned(),
        1e-12,
        "M at 0.03",
    );
    for frame in ["panda_leftfinger", "panda_rightfinger"] {
        let pf =
            sensorless::dynamics::frame_pose(&free, &mut wf, &q8, free.frame_id(frame).unwrap());
        let pl = sensorless::dynamics::frame_pose(
            &locked,
            &mut wl,
            &q7,
            locked.frame_id(frame).unwrap(),
        );
        assert_vec_close(pl.trans.as_slice(), pf.trans.as_slice(), 1e-12, frame);
    }
}

#[test]
fn panda_arm_fixture_loads_as_7dof() {
    let model = load(&repo("tests/fixtures/reference/urdf/panda_arm.urdf"), true);
    assert_eq!(model.dof(), 7);
    assert_eq!(model.frames()[model.default_frame()].name, "panda_link8");
}
