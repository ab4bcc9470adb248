//! The joint-torque regressor and its momentum form, parameter maps and base parameters:
//! Y·π = τ on every robot (friction on/off, gravity on/zero); each column of Y is RNEA's change
//! when that parameter alone changes by 1; Y_p·π = M q̇, Y_β·π = β, and d/dt Y_p − Y_β = Y along
//! simulated motion; the masses map of the paper's arm; `ParamMap::apply` against the dense Y·A;
//! the base parameters reproduce τ and number the rank; `project_physical`.

use crate::common::*;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use sensorless::dynamics::params::{
    base_parameter_counts, numerical_rank, project_physical, stacked_regressor, ThetaKind,
};
use sensorless::dynamics::{
    momentum_and_beta, momentum_regressors, torque_regressor, ParamMap, Workspace,
};
use sensorless::model::Model;
use sensorless::spatial::SpatialInertia;

const STATES: usize = 6;

/// Every model, plus the armature arm, plus that arm with every friction term (offset,
/// asymmetric Coulomb, Stribeck) set to non-zero values.
fn models() -> Vec<(String, Model)> {
    let mut v = all_models();
    v.push(("armature_arm".into(), armature_model(true)));
    let all = sensorless::model::FrictionModel::parse("all").unwrap();
    let rich = armature_model(true).with_friction_model(all, Some(0.07));
    let mut pi = rich.params();
    for (i, slot) in rich.layout().friction_range().enumerate() {
        pi[slot] = 0.1 + 0.05 * i as f64 * if i % 3 == 0 { -1.0 } else { 1.0 };
    }
    v.push(("armature_arm_all_friction".into(), rich.with_params(&pi)));
    v
}

fn regressor(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> DMatrix<f64> {
    let mut y = DMatrix::zeros(model.dof(), model.nparams());
    torque_regressor(model, ws, q, qd, qdd, &mut y);
    y
}

fn col(m: &DMatrix<f64>, k: usize) -> Vec<f64> {
    m.column(k).iter().cloned().collect()
}

fn to_vec(v: &DVector<f64>) -> Vec<f64> {
    v.iter().cloned().collect()
}

#[test]
fn regressor_times_params_is_tau() {
    for (name, base) in models() {
        for friction in [true, false] {
            for gravity in [base.gravity(), Vector3::zeros()] {
                let model = base.with_friction(friction).with_gravity(gravity);
                let what = format!("{name} friction={friction} g={gravity:?}");
                // viscous + Coulomb, or the richer model's terms; none with friction off
                let nf = if friction {
                    base.layout().friction_terms().len() * model.dof()
                } else {
                    0
                };
                assert_eq!(model.layout().friction_terms().len() * model.dof(), nf);
                assert_eq!(
                    model.nparams(),
                    10 * model.nbodies() + nf + model.layout().armature_joints().len(),
                    "{what}: nparams"
                );
                assert_eq!(model.param_names().len(), model.nparams(), "{what}: names");
                let mut ws = Workspace::new(&model);
                let mut rng = rng(41);
                for s in 0..STATES {
                    let (q, qd, qdd) = random_state(&model, &mut rng);
                    let y = regressor(&model, &mut ws, &q, &qd, &qdd);
                    let tau = rnea(&model, &mut ws, &q, &qd, &qdd);
                    let ypi = to_vec(&(&y * model.params()));
                    assert_vec_close(&ypi, &tau, 1e-10, &format!("{what} s{s}: Y·π = τ"));
                }
            }
        }
    }
}

#[test]
fn regressor_columns_are_rnea_differences() {
    for (name, model) in models() {
        let pi = model.params();
        let names = model.param_names();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(42);
        let perturbed: Vec<Model> = (0..model.nparams())
            .map(|k| {
                let mut p = pi.clone();
                p[k] += 1.0;
                model.with_params(&p)
            })
            .collect();
        // with_params(π) is the model itself
        let same = model.with_params(&pi);
        assert_vec_close(same.params().as_slice(), pi.as_slice(), 0.0, &name);
        for s in 0..3 {
            let (q, qd, qdd) = random_state(&model, &mut rng);
            let y = regressor(&model, &mut ws, &q, &qd, &qdd);
            let tau = rnea(&model, &mut ws, &q, &qd, &qdd);
            let tau_same = rnea(&same, &mut ws, &q, &qd, &qdd);
            assert_vec_close(&tau_same, &tau, 1e-13, &format!("{name}: with_params(π)"));
            for (k, pm) in perturbed.iter().enumerate() {
                let tk = rnea(pm, &mut ws, &q, &qd, &qdd);
                let diff: Vec<f64> = tk.iter().zip(&tau).map(|(a, b)| a - b).collect();
                assert_vec_close_scaled(
                    &col(&y, k),
                    &diff,
                    1e-10,
                    max_abs(&tau) + max_abs(&tk),
                    &format!("{name} s{s}: column {k} ({})", names[k]),
                );
            }
        }
    }
}

#[test]
fn friction_and_armature_columns_come_last() {
    let model = armature_model(true);
    let names = model.param_names();
    let nb = model.nbodies();
    assert_eq!(&names[0..3], &["a.m", "a.mx", "a.my"]);
    assert_eq!(names[9], "a.izz");
    let tail: Vec<&str> = names[10 * nb..].iter().map(|s| s.as_str()).collect();
    assert_eq!(
        tail,
        ["ja.fv", "ja.fc", "jb.fv", "jb.fc", "jc.fv", "jc.fc", "ja.ia", "jc.ia"]
    );
    let p = model.params();
    assert_eq!(p[10 * nb], 0.1);
    assert_eq!(p[10 * nb + 1], 0.2);
    assert!((p[10 * nb + 6] - 0.08).abs() < 1e-15);
    let off = model.with_friction(false);
    let tail: Vec<String> = off.param_names()[10 * nb..].to_vec();
    assert_eq!(
        tail,
        ["ja.ia", "jc.ia"],
        "--no-friction drops the friction columns only"
    );
}

#[test]
fn momentum_regressors_give_m_qd_and_beta() {
    for (name, model) in models() {
        let n = model.dof();
        let p_all = model.params();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(43);
        let mut yp = DMatrix::zeros(n, model.nparams());
        let mut yb = DMatrix::zeros(n, model.nparams());
        let (mut p, mut beta) = (vec![0.0; n], vec![0.0; n]);
        for s in 0..STATES {
            let (q, qd, _) = random_state(&model, &mut rng);
            momentum_regressors(&model, &mut ws, &q, &qd, &mut yp, &mut yb);
            momentum_and_beta(&model, &mut ws, &q, &qd, &mut p, &mut beta);
            let m = mass(&model, &mut ws, &q);
            let mq = to_vec(&(&m * dvec(&qd)));
            assert_vec_close(
                &to_vec(&(&yp * &p_all)),
                &mq,
                1e-11,
                &format!("{name} s{s}: Y_p·π = M q̇"),
            );
            assert_vec_close(&p, &mq, 1e-11, &format!("{name} s{s}: p = M q̇"));
            assert_vec_close(
                &to_vec(&(&yb * &p_all)),
                &beta,
                1e-10,
                &format!("{name} s{s}: Y_β·π = β"),
            );
        }
    }
}

#[test]
fn momentum_regressors_differentiate_into_the_torque_regressor() {
    // d/dt Y_p(q, q̇) − Y_β(q, q̇) = Y(q, q̇, q̈) column for column, along RK4 motion with constant τ
    // (so also d/dt(Y_p·π) − Y_β·π = Y·π = τ).
    let h = 1e-6;
    for (name, model) in models() {
        let n = model.dof();
        let np = model.nparams();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(44);
        let mut yp_p = DMatrix::zeros(n, np);
        let mut yp_m = DMatrix::zeros(n, np);
        let mut yb = DMatrix::zeros(n, np);
        let mut scratch = DMatrix::zeros(n, np);
        for s in 0..2 {
            let q0 = random_q(&model, &mut rng);
            let qd0 = random_speeds(n, 0.5, 1.5, &mut rng);
            let tau: Vec<f64> = (0..n).map(|k| 0.3 * (k as f64) - 0.5).collect();
            let traj = rk4_trajectory(&model, &mut ws, &q0, &qd0, &tau, 1e-3, 10);
            for (t, (q, qd)) in traj.iter().enumerate().step_by(5) {
                if qd.iter().any(|v| v.abs() < 0.2) {
                    continue;
                }
                let qdd = fd(&model, &mut ws, q, qd, &tau);
                let y = regressor(&model, &mut ws, q, qd, &qdd);
                let (qp, qdp) = rk4_step(&model, &mut ws, q, qd, &tau, h);
                let (qm, qdm) = rk4_step(&model, &mut ws, q, qd, &tau, -h);
                momentum_regressors(&model, &mut ws, &qp, &qdp, &mut yp_p, &mut scratch);
                momentum_regressors(&model, &mut ws, &qm, &qdm, &mut yp_m, &mut scratch);
                let mut yp0 = DMatrix::zeros(n, np);
                momentum_regressors(&model, &mut ws, q, qd, &mut yp0, &mut yb);
                let lhs = (&yp_p - &yp_m) / (2.0 * h) - &yb;
                let scale = y.abs().max().max(yb.abs().max());
                for k in 0..np {
                    assert_vec_close_scaled(
                        &col(&lhs, k),
                        &col(&y, k),
                        1e-6,
                        scale,
                        &format!("{name} s{s} t{t}: column {k} ({})", model.param_names()[k]),
                    );
                }
                let lhs_tau = to_vec(&(&lhs * model.params()));
                assert_vec_close_scaled(
                    &lhs_tau,
                    &tau,
                    1e-6,
                    scale,
                    &format!("{name} s{s} t{t}: d/dt(Y_p·π) − Y_β·π = τ"),
                );
            }
        }
    }
}

#[test]
fn masses_map_reproduces_tau_on_the_paper_arm() {
    let model = load(&repo("robots/planar_2link.urdf"), true);
    let map = ParamMap::masses(&model);
    assert_eq!(map.names, ["link1.mass", "link2.mass"]);
    assert_eq!(map.kind, [ThetaKind::Mass(0), ThetaKind::Mass(1)]);
    assert_vec_close(map.nominal.as_slice(), &[0.8, 2.3], 1e-15, "nominal masses");
    let n = model.dof();
    let mut ws = Workspace::new(&model);
    let mut rng = rng(45);
    let mut yt = DMatrix::zeros(n, map.len());
    let mut yb = vec![0.0; n];
    for s in 0..STATES {
        let (q, qd, qdd) = random_state(&model, &mut rng);
        let y = regressor(&model, &mut ws, &q, &qd, &qdd);
        map.apply(&y, &mut yt, &mut yb);
        let tau = rnea(&model, &mut ws, &q, &qd, &qdd);
        let theta = dvec(&[0.8, 2.3]);
        let pred: Vec<f64> = (0..n).map(|k| (&yt * &theta)[k] + yb[k]).collect();
        assert_vec_close(&pred, &tau, 1e-10, &format!("s{s}: (Y·A)θ + Y·b = τ"));
        // θ = [1, 3]: the paper's initial estimate is the arm with the whole inertials scaled
        let theta = [1.0, 3.0];
        let mut pi = DVector::zeros(model.nparams());
        map.to_full(&theta, &mut pi);
        let scaled = model.with_params(&pi);
        for (b, &m) in scaled.bodies().iter().zip(&theta) {
            assert_close(b.inertia.mass, m, 1e-15, "scaled mass");
        }
        assert_vec_close(
            scaled.bodies()[1].inertia.com().as_slice(),
            model.bodies()[1].inertia.com().as_slice(),
            1e-14,
            "shape fixed: COM unchanged",
        );
        let tau_s = rnea(&scaled, &mut ws, &q, &qd, &qdd);
        let pred: Vec<f64> = (0..n).map(|k| (&yt * dvec(&theta))[k] + yb[k]).collect();
        assert_vec_close(&pred, &tau_s, 1e-10, &format!("s{s}: masses [1, 3]"));
    }
}

/// The dense `A` of a map.
fn dense_a(map: &ParamMap, np: usize) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(np, map.len());
    for (j, c) in map.columns.iter().enumerate() {
        for &(i, v) in c {
            a[(i, j)] += v;
        }
    }
    a
}

fn check_map(model: &Model, map: &ParamMap, what: &str, seed: u64) {
    let n = model.dof();
    let np = model.nparams();
    assert_eq!(map.names.len(), map.columns.len(), "{what}");
    assert_eq!(map.kind.len(), map.len(), "{what}");
    assert_eq!(map.nominal.len(), map.len(), "{what}");
    assert_eq!(map.offset.len(), np, "{what}");
    assert_eq!(map.is_empty(), map.names.is_empty(), "{what}");
    let a = dense_a(map, np);
    let mut ws = Workspace::new(model);
    let mut rng = rng(seed);
    let mut yt = DMatrix::zeros(n, map.len());
    let mut yb = vec![0.0; n];
    for s in 0..3 {
        let (q, qd, qdd) = random_state(model, &mut rng);
        let y = regressor(model, &mut ws, &q, &qd, &qdd);
        map.apply(&y, &mut yt, &mut yb);
        assert_mat_close(&yt, &(&y * &a), 1e-13, &format!("{what} s{s}: Y·A"));
        assert_vec_close(
            &yb,
            &to_vec(&(&y * &map.offset)),
            1e-13,
            &format!("{what} s{s}: Y·b"),
        );
        // θ at the model's values reproduces τ
        let tau = rnea(model, &mut ws, &q, &qd, &qdd);
        let pred: Vec<f64> = (0..n).map(|k| (&yt * &map.nominal)[k] + yb[k]).collect();
        assert_vec_close(
            &pred,
            &tau,
            1e-10,
            &format!("{what} s{s}: τ from the nominal θ"),
        );
    }
    // to_full is A·θ + b
    let theta: Vec<f64> = (0..map.len()).map(|j| 0.5 + 0.1 * j as f64).collect();
    let mut pi = DVector::zeros(np);
    map.to_full(&theta, &mut pi);
    let expected = &a * dvec(&theta) + &map.offset;
    assert_vec_close(
        pi.as_slice(),
        expected.as_slice(),
        1e-14,
        &format!("{what}: to_full"),
    );
}

#[test]
fn parameter_maps_apply_as_the_dense_product() {
    for (name, model) in models() {
        let masses = ParamMap::masses(&model);
        let friction = ParamMap::friction(&model);
        let inertial = ParamMap::inertial(&model);
        assert_eq!(inertial.len(), 10 * model.nbodies(), "{name}");
        assert_eq!(
            friction.len(),
            model.layout().friction_terms().len() * model.dof(),
            "{name}"
        );
        assert!(model.layout().friction_terms().len() >= 2, "{name}");
        assert_eq!(
            masses.len(),
            model
                .bodies()
                .iter()
                .filter(|b| b.inertia.mass > 0.0)
                .count(),
            "{name}"
        );
        // nominal θ of the inertial and friction maps give back π exactly
        for (m, what) in [
            (&inertial, "inertial"),
            (&friction, "friction"),
            (&masses, "masses"),
        ] {
            let mut pi = DVector::zeros(model.nparams());
            m.to_full(m.nominal.as_slice(), &mut pi);
            assert_vec_close(
                pi.as_slice(),
                model.params().as_slice(),
                1e-14,
                &format!("{name} {what}: π(θ_nominal)"),
            );
        }
        let combined = ParamMap::combine(&model, &[masses.clone(), friction.clone()]);
        assert_eq!(combined.len(), masses.len() + friction.len());
        let names = model.param_names();
        let subset = ParamMap::subset(&model, &[names[0].as_str(), names[13].as_str()]).unwrap();
        assert_eq!(subset.names, [names[0].clone(), names[13].clone()]);
        for (map, what) in [
            (&masses, "masses"),
            (&friction, "friction"),
            (&inertial, "inertial"),
            (&combined, "masses,friction"),
            (&subset, "subset"),
        ] {
            check_map(&model, map, &format!("{name} {what}"), 46);
        }
        // friction off: the friction map is empty
        let nofric = model.with_friction(false);
        assert!(
            ParamMap::friction(&nofric).is_empty(),
            "{name}: no friction map"
        );
        assert!(ParamMap::subset(&model, &["no_such.param"]).is_err());
    }
}

#[test]
fn base_parameters_reproduce_tau_and_number_the_rank() {
    for (name, model) in models() {
        let n = model.dof();
        let base = ParamMap::base(&model, 0x5eed);
        let (rank, rank_f) = base_parameter_counts(&model, 0x5eed);
        assert_eq!(base.len(), rank, "{name}: base parameters = rank");
        assert!(rank <= 10 * model.nbodies() && rank_f >= rank, "{name}");
        assert_eq!(
            base.descriptions.len(),
            rank,
            "{name}: one description each"
        );
        assert!(base.kind.iter().all(|k| *k == ThetaKind::Base));
        for (k, nm) in base.names.iter().enumerate() {
            assert_eq!(nm, &format!("base.{k}"));
        }
        let mut ws = Workspace::new(&model);
        let mut rng = rng(47);
        let mut yt = DMatrix::zeros(n, base.len());
        let mut yb = vec![0.0; n];
        for s in 0..STATES {
            let (q, qd, qdd) = random_state(&model, &mut rng);
            let y = regressor(&model, &mut ws, &q, &qd, &qdd);
            base.apply(&y, &mut yt, &mut yb);
            let full = to_vec(&(&y * model.params()));
            let pred: Vec<f64> = (0..n).map(|k| (&yt * &base.nominal)[k] + yb[k]).collect();
            assert_vec_close_scaled(
                &pred,
                &full,
                1e-9,
                max_abs(&full),
                &format!("{name} s{s}: Y·π = Y·A_B·θ_B + Y·b"),
            );
        }
        // the base columns are independent: Y·A_B stacked over other states has full column rank
        let w = stacked_regressor(&model, 99, 0);
        let a = dense_a(&base, model.nparams());
        assert_eq!(
            numerical_rank(&(&w * &a)),
            base.len(),
            "{name}: Y·A_B full rank"
        );
        // and the inertial rank does not depend on the friction setting
        let off = model.with_friction(false);
        assert_eq!(
            base_parameter_counts(&off, 0x5eed).0,
            rank,
            "{name}: friction off"
        );
    }
}

#[test]
fn planar_2link_has_the_reference_base_parameter_count() {
    let model = load(&repo("robots/planar_2link.urdf"), true);
    assert_eq!(base_parameter_counts(&model, 1).0, 6);
    assert_eq!(ParamMap::base(&model, 1).len(), 6);
}

fn is_physical(p: &[f64]) -> bool {
    SpatialInertia::from_params(p).physical_check(1e-9).is_ok()
}

#[test]
fn project_physical_fixes_nonphysical_bodies_only() {
    // the bodies of every robot are physical and are left as they are
    for (name, model) in models() {
        for b in model.bodies() {
            let mut p = b.inertia.to_params();
            let before = p;
            assert!(is_physical(&p), "{name}: body {} is physical", b.name);
            assert!(
                !project_physical(&mut p, 1e-6),
                "{name}: {} unchanged",
                b.name
            );
            assert_eq!(p, before, "{name}: {} bit for bit", b.name);
        }
    }
    // the triangle inequality broken (the nonphysical_inertia fixture: 1, 1, 3)
    let c = Vector3::new(0.2, -0.1, 0.05);
    let bad = SpatialInertia::from_com(
        2.0,
        &c,
        &Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 3.0)),
    );
    let mut p = bad.to_params();
    assert!(!is_physical(&p));
    assert!(project_physical(&mut p, 1e-6), "changed");
    assert!(is_physical(&p), "now physical: {p:?}");
    let fixed = SpatialInertia::from_params(&p);
    assert_close(fixed.mass, 2.0, 1e-12, "mass kept");
    assert_vec_close(fixed.com().as_slice(), c.as_slice(), 1e-12, "COM kept");
    // a projected body stays put under a second projection
    let again = p;
    assert!(!project_physical(&mut p, 1e-6));
    assert_eq!(p, again);
    // a negative inertia eigenvalue
    let neg = SpatialInertia::from_com(
        1.0,
        &c,
        &Matrix3::from_diagonal(&Vector3::new(0.1, -0.05, 0.1)),
    );
    let mut p = neg.to_params();
    assert!(project_physical(&mut p, 1e-6));
    assert!(is_physical(&p), "negative moment fixed: {p:?}");
    // a negative mass
    let mut p = [-1.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.1, 0.0, 0.0, 0.1];
    assert!(project_physical(&mut p, 1e-3));
    assert!(p[0] >= 1e-3, "mass raised to the minimum: {}", p[0]);
    assert!(is_physical(&p), "negative mass fixed: {p:?}");
}
