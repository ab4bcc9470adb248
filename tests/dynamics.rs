//! Identities the dynamics must satisfy on every robot of `robots/` and on the Panda (free mimic
//! fingers and fingers locked), at seeded random states:
//! M symmetric positive definite and equal to RNEA's response to unit accelerations;
//! FD(RNEA(q̈)) = q̈; Jacobians against finite differences of the forward kinematics (linear and
//! angular rows, every frame); J̇q̇ against finite differences of J; frame_velocity = J q̇;
//! q̇ᵀ(Ṁ − 2C)q̇ = 0; power balance along RK4 trajectories; T = ½ q̇ᵀMq̇; g = ∂V/∂q; external
//! wrenches through J_bodyᵀ; fixed-joint merges and rotated inertial frames; the closed-form
//! 2-link arm; dense forward dynamics with mimic joints; the momentum p = M q̇ and ṗ = τ + β.

use crate::common::*;
use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};
use sensorless::dynamics::{
    coriolis_torques, forward_dynamics, frame_jacobian, frame_jdot_qd, frame_pose, frame_velocity,
    friction_torques, gravity_torques, inverse_dynamics, kinetic_energy, momentum_and_beta,
    potential_energy, Workspace,
};
use sensorless::model::{BuildOptions, Model};
use sensorless::spatial::{Force, Motion, SpatialInertia, Transform};

/// Random states per model and identity.
const STATES: usize = 8;

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn mat_vec(m: &DMatrix<f64>, v: &[f64]) -> Vec<f64> {
    (m * dvec(v)).iter().cloned().collect()
}

#[test]
fn model_list_is_complete() {
    let names: Vec<String> = all_models().into_iter().map(|(n, _)| n).collect();
    for n in [
        "planar_2link",
        "planar_3link",
        "scara_rrpr",
        "ur5",
        "panda",
        "panda_locked",
    ] {
        assert!(names.iter().any(|m| m == n), "{n} missing from {names:?}");
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    for (name, model) in all_models() {
        let mut ws = Workspace::new(&model);
        let mut rng = rng(11);
        for s in 0..STATES {
            let q = random_q(&model, &mut rng);
            let m = mass(&model, &mut ws, &q);
            assert_mat_close(&m, &m.transpose(), 1e-14, &format!("{name} s{s}: M = Mᵀ"));
            assert!(
                m.clone().cholesky().is_some(),
                "{name} s{s}: Cholesky of M fails: {m}"
            );
            let eig = m.clone().symmetric_eigen().eigenvalues;
            let min = eig.iter().cloned().fold(f64::INFINITY, f64::min);
            assert!(min > 0.0, "{name} s{s}: min eigenvalue of M {min:e}");
        }
    }
}

#[test]
fn mass_matrix_columns_are_rnea_of_unit_accelerations() {
    for (name, model) in all_models() {
        let mut ws = Workspace::new(&model);
        let mut rng = rng(12);
        for s in 0..STATES {
            let q = random_q(&model, &mut rng);
            assert_mass_matrix_is_rnea_columns(&model, &mut ws, &q, &format!("{name} s{s}"));
        }
    }
}

/// `M e_k = τ(q, 0, e_k) − τ(q, 0, 0)` for every column `k`; returns `M`.
fn assert_mass_matrix_is_rnea_columns(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    label: &str,
) -> DMatrix<f64> {
    let n = model.dof();
    let zero = vec![0.0; n];
    let m = mass(model, ws, q);
    let t0 = rnea(model, ws, q, &zero, &zero);
    for k in 0..n {
        let tk = rnea(model, ws, q, &zero, &unit(n, k));
        let col: Vec<f64> = tk.iter().zip(&t0).map(|(a, b)| a - b).collect();
        let mk: Vec<f64> = m.column(k).iter().cloned().collect();
        assert_vec_close_scaled(
            &mk,
            &col,
            1e-11,
            max_abs(&t0),
            &format!("{label}: M column {k}"),
        );
    }
    m
}

/// `M = Σ_b J_bᵀ A_b J_b` (plus armature), `J_b` the world-aligned Jacobian of body `b`'s frame
/// origin and `A_b` its spatial inertia about that origin in world axes: the kinetic energy
/// summed body by body, a formula that shares no step with the CRBA's composite inertias and
/// carried forces. Tight (1e-13 of the largest entry): both are exact up to rounding.
#[test]
fn mass_matrix_is_the_sum_of_body_jacobian_energies() {
    for (name, model) in all_models()
        .into_iter()
        .chain([("armature".into(), armature_model(true))])
    {
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(29);
        for s in 0..STATES {
            let q = random_q(&model, &mut rng);
            let m = mass(&model, &mut ws, &q);
            let mut expected = DMatrix::<f64>::zeros(n, n);
            for b in model.bodies() {
                let frame = model.frame_id(&b.name).unwrap();
                let mut j = DMatrix::zeros(6, n);
                // the body's own link: its frame is the body frame
                assert_eq!(model.frames()[frame].placement, Transform::IDENTITY);
                let r = frame_jacobian(&model, &mut ws, &q, frame, &mut j).rot;
                let world = SpatialInertia {
                    mass: b.inertia.mass,
                    h: r * b.inertia.h,
                    inertia: r * b.inertia.inertia * r.transpose(),
                };
                // A_b column by column: the momentum of each unit twist
                let mut a = DMatrix::<f64>::zeros(6, 6);
                for k in 0..6 {
                    let e = unit(6, k);
                    let v = Motion::new(
                        Vector3::new(e[0], e[1], e[2]),
                        Vector3::new(e[3], e[4], e[5]),
                    );
                    let f = world.mul_motion(&v);
                    for r in 0..3 {
                        a[(r, k)] = f.lin[r];
                        a[(r + 3, k)] = f.ang[r];
                    }
                }
                expected += j.transpose() * a * &j;
            }
            for (k, c) in model.coords().iter().enumerate() {
                expected[(k, k)] += c.armature.unwrap_or(0.0);
            }
            let scale = expected.amax();
            assert!(
                (&m - &expected).amax() <= 1e-13 * scale,
                "{name} s{s}: M differs from Σ JᵀAJ by {:e} (largest entry {scale:e})",
                (&m - &expected).amax()
            );
        }
    }
}

#[test]
fn forward_dynamics_inverts_inverse_dynamics() {
    for (name, model) in all_models() {
        let mut ws = Workspace::new(&model);
        let mut rng = rng(13);
        for s in 0..STATES {
            let (q, qd, qdd) = random_state(&model, &mut rng);
            let tau = rnea(&model, &mut ws, &q, &qd, &qdd);
            let back = fd(&model, &mut ws, &q, &qd, &tau);
            assert_vec_close(&back, &qdd, 1e-9, &format!("{name} s{s}: FD(RNEA(q̈))"));
        }
        // and with friction removed
        let model = model.with_friction(false);
        let mut ws = Workspace::new(&model);
        for s in 0..3 {
            let (q, qd, qdd) = random_state(&model, &mut rng);
            let tau = rnea(&model, &mut ws, &q, &qd, &qdd);
            let back = fd(&model, &mut ws, &q, &qd, &tau);
            assert_vec_close(&back, &qdd, 1e-9, &format!("{name} no-friction s{s}"));
        }
    }
}

#[test]
fn forward_dynamics_with_mimic_solves_the_dense_system() {
    // The free Panda has a mimic finger: forward_dynamics takes its dense path.
    let model = load(&panda_file(), true);
    // (the follower has multiplier 1 and offset 0: it is a mimic body because another body owns
    // its coordinate)
    assert!(
        model
            .bodies()
            .iter()
            .enumerate()
            .any(|(i, b)| model.coords()[b.coord].body != i),
        "the Panda has a mimic follower body"
    );
    let n = model.dof();
    let mut ws = Workspace::new(&model);
    let mut rng = rng(14);
    for s in 0..STATES {
        let (q, qd, _) = random_state(&model, &mut rng);
        let tau: Vec<f64> = (0..n).map(|k| (k as f64 - 3.0) * 0.7).collect();
        let m = mass(&model, &mut ws, &q);
        let h = rnea(&model, &mut ws, &q, &qd, &vec![0.0; n]);
        let rhs = dvec(&tau) - dvec(&h);
        let expected = m.clone().lu().solve(&rhs).expect("M invertible");
        let got = fd(&model, &mut ws, &q, &qd, &tau);
        assert_vec_close(
            &got,
            expected.as_slice(),
            1e-9,
            &format!("panda s{s}: FD dense"),
        );
    }
}

/// `vee((A − Aᵀ)/2)`.
fn vee_skew(a: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        a[(2, 1)] - a[(1, 2)],
        a[(0, 2)] - a[(2, 0)],
        a[(1, 0)] - a[(0, 1)],
    ) * 0.5
}

#[test]
fn jacobian_matches_finite_differences_of_kinematics() {
    let h = 1e-6;
    for (name, model) in all_models() {
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(15);
        let frames: Vec<usize> = (0..model.frames().len()).collect();
        assert!(frames.contains(&model.default_frame()));
        for s in 0..4 {
            let q = random_q(&model, &mut rng);
            for &f in &frames {
                let j = jacobian(&model, &mut ws, &q, f);
                let mut fdj = DMatrix::zeros(6, n);
                for k in 0..n {
                    let p = frame_pose(&model, &mut ws, &axpy(&q, h, &unit(n, k)), f);
                    let m = frame_pose(&model, &mut ws, &axpy(&q, -h, &unit(n, k)), f);
                    let lin = (p.trans - m.trans) / (2.0 * h);
                    let ang = vee_skew(&(p.rot * m.rot.transpose())) / (2.0 * h);
                    for r in 0..3 {
                        fdj[(r, k)] = lin[r];
                        fdj[(r + 3, k)] = ang[r];
                    }
                }
                assert_mat_close(
                    &j,
                    &fdj,
                    1e-6,
                    &format!("{name} s{s}: J of frame {}", model.frames()[f].name),
                );
            }
        }
    }
}

#[test]
fn jdot_qd_matches_finite_differences_of_the_jacobian() {
    let h = 1e-6;
    for (name, model) in all_models() {
        let mut ws = Workspace::new(&model);
        let mut rng = rng(16);
        for s in 0..4 {
            let (q, qd, _) = random_state(&model, &mut rng);
            for f in 0..model.frames().len() {
                let jp = jacobian(&model, &mut ws, &axpy(&q, h, &qd), f);
                let jm = jacobian(&model, &mut ws, &axpy(&q, -h, &qd), f);
                let expected = mat_vec(&((jp - jm) / (2.0 * h)), &qd);
                let a = frame_jdot_qd(&model, &mut ws, &q, &qd, f);
                let got = [a.lin.x, a.lin.y, a.lin.z, a.ang.x, a.ang.y, a.ang.z];
                assert_vec_close(
                    &got,
                    &expected,
                    1e-6,
                    &format!("{name} s{s}: J̇q̇ of frame {}", model.frames()[f].name),
                );
            }
        }
    }
}

#[test]
fn frame_velocity_is_jacobian_times_qd() {
    for (name, model) in all_models() {
        let mut ws = Workspace::new(&model);
        let mut rng = rng(17);
        for s in 0..4 {
            let (q, qd, _) = random_state(&model, &mut rng);
            for f in 0..model.frames().len() {
                let j = jacobian(&model, &mut ws, &q, f);
                let expected = mat_vec(&j, &qd);
                let v = frame_velocity(&model, &mut ws, &q, &qd, f);
                let got = [v.lin.x, v.lin.y, v.lin.z, v.ang.x, v.ang.y, v.ang.z];
                assert_vec_close(
                    &got,
                    &expected,
                    1e-12,
                    &format!("{name} s{s}: velocity of frame {}", model.frames()[f].name),
                );
            }
        }
    }
}

#[test]
fn mdot_minus_2c_is_skew_along_qd() {
    let h = 1e-6;
    for (name, model) in all_models() {
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(18);
        for s in 0..STATES {
            let (q, qd, _) = random_state(&model, &mut rng);
            let mp = mass(&model, &mut ws, &axpy(&q, h, &qd));
            let mm = mass(&model, &mut ws, &axpy(&q, -h, &qd));
            let mdot = (mp - mm) / (2.0 * h);
            let lhs = dot(&qd, &mat_vec(&mdot, &qd));
            let mut c = vec![0.0; n];
            coriolis_torques(&model, &mut ws, &q, &qd, &mut c);
            let rhs = 2.0 * dot(&qd, &c);
            let scale = mdot.abs().max() * dot(&qd, &qd);
            assert_vec_close_scaled(
                &[lhs],
                &[rhs],
                1e-6,
                scale,
                &format!("{name} s{s}: q̇ᵀṀq̇ = 2 q̇ᵀc"),
            );
        }
    }
}

#[test]
fn kinetic_energy_is_half_qd_m_qd() {
    for (name, model) in all_models() {
        let mut ws = Workspace::new(&model);
        let mut rng = rng(19);
        for s in 0..STATES {
            let (q, qd, _) = random_state(&model, &mut rng);
            let m = mass(&model, &mut ws, &q);
            let expected = 0.5 * dot(&qd, &mat_vec(&m, &qd));
            let t = kinetic_energy(&model, &mut ws, &q, &qd);
            assert_close(t, expected, 1e-12, &format!("{name} s{s}: kinetic energy"));
        }
    }
}

#[test]
fn gravity_torques_are_the_gradient_of_potential_energy() {
    let h = 1e-6;
    for (name, model) in all_models() {
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(20);
        for s in 0..STATES {
            let q = random_q(&model, &mut rng);
            let mut g = vec![0.0; n];
            gravity_torques(&model, &mut ws, &q, &mut g);
            let grad: Vec<f64> = (0..n)
                .map(|k| {
                    let vp = potential_energy(&model, &mut ws, &axpy(&q, h, &unit(n, k)));
                    let vm = potential_energy(&model, &mut ws, &axpy(&q, -h, &unit(n, k)));
                    (vp - vm) / (2.0 * h)
                })
                .collect();
            assert_vec_close(&g, &grad, 1e-6, &format!("{name} s{s}: g = ∂V/∂q"));
            // and gravity torques are RNEA at rest
            let zero = vec![0.0; n];
            let t = rnea(&model, &mut ws, &q, &zero, &zero);
            assert_vec_close(&g, &t, 1e-12, &format!("{name} s{s}: g = RNEA(q, 0, 0)"));
        }
    }
}

#[test]
fn rnea_terms_add_up() {
    // τ = M q̈ + c + g + τ_f
    for (name, model) in all_models() {
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(21);
        for s in 0..STATES {
            let (q, qd, qdd) = random_state(&model, &mut rng);
            let tau = rnea(&model, &mut ws, &q, &qd, &qdd);
            let m = mass(&model, &mut ws, &q);
            let (mut c, mut g, mut tf) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            coriolis_torques(&model, &mut ws, &q, &qd, &mut c);
            gravity_torques(&model, &mut ws, &q, &mut g);
            friction_torques(&model, &qd, &mut tf);
            let mqdd = mat_vec(&m, &qdd);
            let sum: Vec<f64> = (0..n).map(|k| mqdd[k] + c[k] + g[k] + tf[k]).collect();
            assert_vec_close(
                &tau,
                &sum,
                1e-11,
                &format!("{name} s{s}: τ = Mq̈ + c + g + τ_f"),
            );
        }
    }
}

/// Checks d/dt(T + V) = q̇ᵀ(τ − τ_f) at every `check_every`-th state of an RK4 trajectory with
/// constant τ, the derivative by RK4 steps of ±h from that state.
#[test]
fn power_balance_along_simulated_motion() {
    // ±h RK4 steps: the error is O(h²) with a large constant on light distal links (SCARA
    // flange), so h is small; rounding stays ~1e-10 relative.
    let h = 1e-6;
    for (name, model) in all_models() {
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(22);
        for s in 0..3 {
            let q0 = random_q(&model, &mut rng);
            let qd0 = random_speeds(n, 0.5, 1.5, &mut rng);
            let tau: Vec<f64> = (0..n)
                .map(|_| rand::Rng::random_range(&mut rng, -1.0..1.0))
                .collect();
            let traj = rk4_trajectory(&model, &mut ws, &q0, &qd0, &tau, 1e-3, 20);
            let energy = |ws: &mut Workspace, q: &[f64], qd: &[f64]| {
                kinetic_energy(&model, ws, q, qd) + potential_energy(&model, ws, q)
            };
            for (t, (q, qd)) in traj.iter().enumerate().step_by(5) {
                if qd.iter().any(|v| v.abs() < 0.2) {
                    continue; // the smoothed Coulomb term is stiff near zero speed
                }
                let (qp, qdp) = rk4_step(&model, &mut ws, q, qd, &tau, h);
                let (qm, qdm) = rk4_step(&model, &mut ws, q, qd, &tau, -h);
                let de = (energy(&mut ws, &qp, &qdp) - energy(&mut ws, &qm, &qdm)) / (2.0 * h);
                let mut tf = vec![0.0; n];
                friction_torques(&model, qd, &mut tf);
                let power: Vec<f64> = (0..n).map(|k| qd[k] * (tau[k] - tf[k])).collect();
                let p: f64 = power.iter().sum();
                let scale = max_abs(&power) + energy(&mut ws, q, qd).abs() * 1e-3;
                assert_vec_close_scaled(
                    &[de],
                    &[p],
                    1e-6,
                    scale,
                    &format!("{name} s{s} step {t}: d/dt(T+V) = q̇ᵀ(τ − τ_f)"),
                );
            }
        }
    }
}

#[test]
fn power_integrated_over_a_trajectory_equals_energy_change() {
    // The integral form on the friction-free planar 3-link arm and the UR5: E(T) − E(0) equals
    // ∫ q̇ᵀτ dt (Simpson's rule over RK4 samples).
    for file in ["robots/planar_3link.urdf", "robots/ur5.urdf"] {
        let model = load(&repo(file), false);
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(23);
        let q0 = random_q(&model, &mut rng);
        let qd0 = random_speeds(n, 0.2, 1.0, &mut rng);
        let tau: Vec<f64> = (0..n).map(|k| 0.5 - 0.3 * k as f64).collect();
        let dt = 1e-3;
        let steps = 200;
        let traj = rk4_trajectory(&model, &mut ws, &q0, &qd0, &tau, dt, steps);
        let e = |ws: &mut Workspace, (q, qd): &(Vec<f64>, Vec<f64>)| {
            kinetic_energy(&model, ws, q, qd) + potential_energy(&model, ws, q)
        };
        let de = e(&mut ws, &traj[steps]) - e(&mut ws, &traj[0]);
        let pw: Vec<f64> = traj.iter().map(|(_, qd)| dot(qd, &tau)).collect();
        let mut integral = pw[0] + pw[steps];
        for (i, p) in pw.iter().enumerate().take(steps).skip(1) {
            integral += if i % 2 == 1 { 4.0 * p } else { 2.0 * p };
        }
        integral *= dt / 3.0;
        let scale = pw.iter().map(|p| p.abs()).fold(0.0, f64::max) * dt * steps as f64;
        assert_vec_close_scaled(
            &[de],
            &[integral],
            1e-6,
            scale,
            &format!("{file}: ΔE = ∫P dt"),
        );
    }
}

#[test]
fn external_wrench_enters_through_the_body_jacobian_transpose() {
    for (name, model) in all_models() {
        let n = model.dof();
        let nb = model.nbodies();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(24);
        for s in 0..4 {
            let (q, qd, qdd) = random_state(&model, &mut rng);
            let tau0 = rnea(&model, &mut ws, &q, &qd, &qdd);
            let mut all = vec![Force::ZERO; nb];
            let mut jt_total = vec![0.0; n];
            for i in 0..nb {
                let f = Force::new(
                    Vector3::new(
                        rand::Rng::random_range(&mut rng, -5.0..5.0),
                        rand::Rng::random_range(&mut rng, -5.0..5.0),
                        rand::Rng::random_range(&mut rng, -5.0..5.0),
                    ),
                    Vector3::new(
                        rand::Rng::random_range(&mut rng, -1.0..1.0),
                        rand::Rng::random_range(&mut rng, -1.0..1.0),
                        rand::Rng::random_range(&mut rng, -1.0..1.0),
                    ),
                );
                let frame = model.frame_id(&model.bodies()[i].name).unwrap();
                let pose = frame_pose(&model, &mut ws, &q, frame);
                let j = jacobian(&model, &mut ws, &q, frame);
                let fw_lin = pose.rot * f.lin;
                let fw_ang = pose.rot * f.ang;
                let wrench = [fw_lin.x, fw_lin.y, fw_lin.z, fw_ang.x, fw_ang.y, fw_ang.z];
                let jt: Vec<f64> = (j.transpose() * dvec(&wrench)).iter().cloned().collect();
                let mut one = vec![Force::ZERO; nb];
                one[i] = f;
                let mut tau = vec![0.0; n];
                inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, Some(&one), &mut tau);
                let expected: Vec<f64> = (0..n).map(|k| tau0[k] - jt[k]).collect();
                assert_vec_close(
                    &tau,
                    &expected,
                    1e-10,
                    &format!("{name} s{s}: wrench on body {}", model.bodies()[i].name),
                );
                all[i] = f;
                for k in 0..n {
                    jt_total[k] += jt[k];
                }
            }
            let mut tau = vec![0.0; n];
            inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, Some(&all), &mut tau);
            let expected: Vec<f64> = (0..n).map(|k| tau0[k] - jt_total[k]).collect();
            assert_vec_close(
                &tau,
                &expected,
                1e-10,
                &format!("{name} s{s}: all wrenches"),
            );
            // forward dynamics with the same wrenches: q̈ = FD(q, q̇, τ, f) with τ = RNEA(q̈, f)
            let mut back = vec![0.0; n];
            forward_dynamics(&model, &mut ws, &q, &qd, &tau, Some(&all), &mut back);
            assert_vec_close(&back, &qdd, 1e-9, &format!("{name} s{s}: FD with wrenches"));
        }
    }
}

// ---------------------------------------------------------------- URDF construction checks

/// An `<inertial>` element with full precision.
fn inertial(m: f64, c: &Vector3<f64>, rpy: [f64; 3], i: &Matrix3<f64>) -> String {
    format!(
        r#"<inertial><origin xyz="{} {} {}" rpy="{} {} {}"/><mass value="{m}"/><inertia ixx="{}" ixy="{}" ixz="{}" iyy="{}" iyz="{}" izz="{}"/></inertial>"#,
        c.x,
        c.y,
        c.z,
        rpy[0],
        rpy[1],
        rpy[2],
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)]
    )
}

/// The URDF rpy of a rotation matrix (checked by rebuilding it).
fn rpy_of(r: &Matrix3<f64>) -> [f64; 3] {
    let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(*r).euler_angles();
    let back = rpy_matrix(roll, pitch, yaw);
    assert!((back - r).abs().max() < 1e-14, "rpy extraction");
    [roll, pitch, yaw]
}

fn origin(xyz: &Vector3<f64>, rpy: [f64; 3]) -> String {
    format!(
        r#"<origin xyz="{} {} {}" rpy="{} {} {}"/>"#,
        xyz.x, xyz.y, xyz.z, rpy[0], rpy[1], rpy[2]
    )
}

/// Compares M, g and τ of two models with the same coordinates at random states.
fn same_dynamics(a: &Model, b: &Model, what: &str) {
    assert_eq!(a.coord_names(), b.coord_names(), "{what}: coordinates");
    let mut wa = Workspace::new(a);
    let mut wb = Workspace::new(b);
    let mut rng = rng(30);
    for s in 0..STATES {
        let (q, qd, qdd) = random_state(a, &mut rng);
        assert_mat_close(
            &mass(a, &mut wa, &q),
            &mass(b, &mut wb, &q),
            1e-12,
            &format!("{what} s{s}: M"),
        );
        let ta = rnea(a, &mut wa, &q, &qd, &qdd);
        let tb = rnea(b, &mut wb, &q, &qd, &qdd);
        assert_vec_close(&ta, &tb, 1e-12, &format!("{what} s{s}: τ"));
    }
}

#[test]
fn fixed_joint_merge_leaves_the_dynamics_unchanged() {
    // Link A is split into A1 and A2, rigidly joined by a fixed joint with a non-trivial rpy.
    let (m1, c1, r1) = (1.3, Vector3::new(0.1, -0.05, 0.2), [0.2, -0.1, 0.4]);
    let i1 = Matrix3::new(
        0.02, 0.001, -0.002, 0.001, 0.03, 0.0005, -0.002, 0.0005, 0.025,
    );
    let (m2, c2, r2) = (0.7, Vector3::new(0.05, 0.1, -0.03), [-0.3, 0.25, 0.1]);
    let i2 = Matrix3::new(0.01, -0.001, 0.0, -0.001, 0.012, 0.002, 0.0, 0.002, 0.008);
    let (pf, rf) = (Vector3::new(0.25, 0.05, -0.1), [0.5, -0.4, 1.2]);
    let (po, ro) = (Vector3::new(0.1, 0.2, 0.3), [0.1, 0.2, -0.3]);
    let b_inertial = inertial(
        0.9,
        &Vector3::new(0.2, 0.0, 0.01),
        [0.0, 0.0, 0.0],
        &Matrix3::from_diagonal(&Vector3::new(0.002, 0.01, 0.011)),
    );
    // Inertia of A1 ∪ A2 about its COM, in A1's axes, computed here independently.
    let rot_f = rpy_matrix(rf[0], rf[1], rf[2]);
    let i1c = rpy_matrix(r1[0], r1[1], r1[2]) * i1 * rpy_matrix(r1[0], r1[1], r1[2]).transpose();
    let i2c_a2 = rpy_matrix(r2[0], r2[1], r2[2]) * i2 * rpy_matrix(r2[0], r2[1], r2[2]).transpose();
    let i2c = rot_f * i2c_a2 * rot_f.transpose();
    let c2a = rot_f * c2 + pf;
    let m = m1 + m2;
    let c = (c1 * m1 + c2a * m2) / m;
    let ic = i1c + parallel_axis(&(c1 - c)) * m1 + i2c + parallel_axis(&(c2a - c)) * m2;

    let head = r#"<robot name="split"><link name="base"/>"#;
    let j1 = r#"<joint name="j1" type="revolute"><parent link="base"/><child link="A1"/>
        <origin xyz="0 0 0.2" rpy="0.1 0.2 0.3"/><axis xyz="0.3 0.4 0.8"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>"#;
    let fixed = format!(
        r#"<joint name="jf" type="fixed"><parent link="A1"/><child link="A2"/>{}</joint>"#,
        origin(&pf, rf)
    );
    let j2 = |parent: &str, o: String| {
        format!(
            r#"<joint name="j2" type="revolute"><parent link="{parent}"/><child link="B"/>{o}
            <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>"#
        )
    };
    let link = |name: &str, body: String| format!(r#"<link name="{name}">{body}</link>"#);
    let a1 = link("A1", inertial(m1, &c1, r1, &i1));
    let a2 = link("A2", inertial(m2, &c2, r2, &i2));
    let lb = link("B", b_inertial.clone());
    // j2 hangs on A2 (a chain through the fixed joint) ...
    let chain = format!(
        "{head}{a1}{a2}{lb}{j1}{fixed}{}</robot>",
        j2("A2", origin(&po, ro))
    );
    // ... or on A1, with A2 a leaf.
    let leaf = format!(
        "{head}{a1}{a2}{lb}{j1}{fixed}{}</robot>",
        j2("A1", origin(&po, ro))
    );
    // The single-link equivalents.
    let a = link("A1", inertial(m, &c, [0.0; 3], &ic));
    let t_o = rot_f * rpy_matrix(ro[0], ro[1], ro[2]);
    let single_chain = format!(
        "{head}{a}{lb}{j1}{}</robot>",
        j2("A1", origin(&(rot_f * po + pf), rpy_of(&t_o)))
    );
    let single_leaf = format!("{head}{a}{lb}{j1}{}</robot>", j2("A1", origin(&po, ro)));

    let opts = BuildOptions::default();
    for (split, single, what) in [
        (&chain, &single_chain, "chain through the fixed joint"),
        (&leaf, &single_leaf, "fixed leaf link"),
    ] {
        let ms = from_str(split, "split.urdf", &opts);
        let mono = from_str(single, "single.urdf", &opts);
        assert_eq!(ms.nbodies(), 2, "{what}: A2 merged");
        assert_eq!(ms.frames().len(), 4, "{what}: every link is a frame");
        assert_vec_close(
            ms.params().as_slice(),
            mono.params().as_slice(),
            1e-12,
            &format!("{what}: params"),
        );
        same_dynamics(&ms, &mono, what);
        // the frame of B is the same in both
        let mut wa = Workspace::new(&ms);
        let mut wb = Workspace::new(&mono);
        let q = [0.4, -0.7];
        let pa = frame_pose(&ms, &mut wa, &q, ms.frame_id("B").unwrap());
        let pb = frame_pose(&mono, &mut wb, &q, mono.frame_id("B").unwrap());
        assert_vec_close(pa.trans.as_slice(), pb.trans.as_slice(), 1e-12, what);
        assert!(
            (pa.rot - pb.rot).abs().max() < 1e-12,
            "{what}: rotation of B"
        );
        // and the frame of A2 sits where the fixed joint puts it
        let pa2 = frame_pose(&ms, &mut wa, &q, ms.frame_id("A2").unwrap());
        let pa1 = frame_pose(&ms, &mut wa, &q, ms.frame_id("A1").unwrap());
        let exp = pa1.rot * pf + pa1.trans;
        assert_vec_close(pa2.trans.as_slice(), exp.as_slice(), 1e-12, what);
        assert!(
            (pa2.rot - pa1.rot * rot_f).abs().max() < 1e-12,
            "{what}: rotation of A2"
        );
    }
}

#[test]
fn inertial_origin_rpy_rotates_the_tensor() {
    let rpy = [0.3, -0.4, 0.7];
    let diag = Matrix3::from_diagonal(&Vector3::new(0.01, 0.02, 0.025));
    let r = rpy_matrix(rpy[0], rpy[1], rpy[2]);
    let full = r * diag * r.transpose();
    let c = Vector3::new(0.15, -0.02, 0.05);
    let robot = |inert: String| {
        format!(
            r#"<robot name="rot"><link name="base"/><link name="a">{inert}</link>
            <link name="b"><inertial><origin xyz="0.1 0 0"/><mass value="0.5"/>
            <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial></link>
            <joint name="j1" type="continuous"><parent link="base"/><child link="a"/><axis xyz="1 0 0"/></joint>
            <joint name="j2" type="continuous"><parent link="a"/><child link="b"/>
              <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/></joint></robot>"#
        )
    };
    let opts = BuildOptions::default();
    let rotated = from_str(&robot(inertial(1.2, &c, rpy, &diag)), "rotated.urdf", &opts);
    let explicit = from_str(
        &robot(inertial(1.2, &c, [0.0; 3], &full)),
        "explicit.urdf",
        &opts,
    );
    assert_vec_close(
        rotated.params().as_slice(),
        explicit.params().as_slice(),
        1e-12,
        "params",
    );
    // and the 10-vector is what the parallel-axis theorem says
    let io = full + parallel_axis(&c) * 1.2;
    let p = rotated.params();
    let expected = [
        1.2,
        1.2 * c.x,
        1.2 * c.y,
        1.2 * c.z,
        io[(0, 0)],
        io[(0, 1)],
        io[(1, 1)],
        io[(0, 2)],
        io[(1, 2)],
        io[(2, 2)],
    ];
    assert_vec_close(&p.as_slice()[..10], &expected, 1e-12, "10-vector of a");
    same_dynamics(&rotated, &explicit, "rotated inertial frame");
    // a rotation that matters: differs from the unrotated tensor
    let unrotated = from_str(
        &robot(inertial(1.2, &c, [0.0; 3], &diag)),
        "plain.urdf",
        &opts,
    );
    let d = (rotated.params() - unrotated.params()).abs().max();
    assert!(d > 1e-4, "the rpy must change the inertia (diff {d})");
}

#[test]
fn planar_2link_matches_closed_form() {
    // x horizontal, z up, gravity −z, axes (0, −1, 0): positive q lifts the arm from +x to +z, so
    // link 1's COM is at lc·(cos q1, 0, sin q1) and V = Σ m g z.
    let model = load(&repo("robots/planar_2link.urdf"), false);
    let (m1, m2, l1, lc1, lc2) = (0.8, 2.3, 1.0, 0.5, 0.5);
    let (i1, i2) = (0.0666666667, 0.1916666667); // URDF iyy about the COM
    let g0 = 9.81;
    let mut ws = Workspace::new(&model);
    let mut rng = rng(31);
    for s in 0..STATES {
        let (q, qd, qdd) = random_state(&model, &mut rng);
        let (c2, s2) = (q[1].cos(), q[1].sin());
        let m11 = i1 + i2 + m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2);
        let m12 = i2 + m2 * (lc2 * lc2 + l1 * lc2 * c2);
        let m22 = i2 + m2 * lc2 * lc2;
        let m_exp = DMatrix::from_row_slice(2, 2, &[m11, m12, m12, m22]);
        assert_mat_close(
            &mass(&model, &mut ws, &q),
            &m_exp,
            1e-12,
            &format!("s{s}: M"),
        );
        let g1 = (m1 * lc1 + m2 * l1) * g0 * q[0].cos() + m2 * lc2 * g0 * (q[0] + q[1]).cos();
        let g2 = m2 * lc2 * g0 * (q[0] + q[1]).cos();
        let mut g = vec![0.0; 2];
        gravity_torques(&model, &mut ws, &q, &mut g);
        assert_vec_close(&g, &[g1, g2], 1e-12, &format!("s{s}: g"));
        let hh = m2 * l1 * lc2 * s2;
        let c_exp = [
            -hh * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]),
            hh * qd[0] * qd[0],
        ];
        let mut c = vec![0.0; 2];
        coriolis_torques(&model, &mut ws, &q, &qd, &mut c);
        assert_vec_close(&c, &c_exp, 1e-12, &format!("s{s}: c"));
        let tau = rnea(&model, &mut ws, &q, &qd, &qdd);
        let t_exp = [
            m11 * qdd[0] + m12 * qdd[1] + c_exp[0] + g1,
            m12 * qdd[0] + m22 * qdd[1] + c_exp[1] + g2,
        ];
        assert_vec_close(&tau, &t_exp, 1e-12, &format!("s{s}: τ"));
        // the tool at the tip
        let tool = model.frame_id("tool").unwrap();
        let p = frame_pose(&model, &mut ws, &q, tool);
        let exp = [
            l1 * q[0].cos() + (q[0] + q[1]).cos(),
            0.0,
            l1 * q[0].sin() + (q[0] + q[1]).sin(),
        ];
        assert_vec_close(
            p.trans.as_slice(),
            &exp,
            1e-12,
            &format!("s{s}: tool position"),
        );
    }
    // at q = 0 the arm is horizontal along +x: holding it takes the full static moment
    let mut g = vec![0.0; 2];
    gravity_torques(&model, &mut ws, &[0.0, 0.0], &mut g);
    assert_close(
        g[0],
        (0.8 * 0.5 + 2.3 * 1.5) * g0,
        1e-12,
        "g1 at q = 0 (positive: lifts)",
    );
}

#[test]
fn momentum_is_m_qd_and_its_rate_is_tau_plus_beta() {
    // ±h RK4 steps: the error is O(h²) with a large constant on light distal links (SCARA
    // flange), so h is small; rounding stays ~1e-10 relative.
    let h = 1e-6;
    for (name, model) in all_models() {
        let n = model.dof();
        let mut ws = Workspace::new(&model);
        let mut rng = rng(32);
        let (mut p, mut beta) = (vec![0.0; n], vec![0.0; n]);
        for s in 0..3 {
            let q0 = random_q(&model, &mut rng);
            let qd0 = random_speeds(n, 0.5, 1.5, &mut rng);
            let tau: Vec<f64> = (0..n)
                .map(|_| rand::Rng::random_range(&mut rng, -1.0..1.0))
                .collect();
            let traj = rk4_trajectory(&model, &mut ws, &q0, &qd0, &tau, 1e-3, 10);
            for (t, (q, qd)) in traj.iter().enumerate().step_by(5) {
                momentum_and_beta(&model, &mut ws, q, qd, &mut p, &mut beta);
                let m = mass(&model, &mut ws, q);
                let mq = mat_vec(&m, qd);
                assert_vec_close(&p, &mq, 1e-12, &format!("{name} s{s} t{t}: p = M q̇"));
                if qd.iter().any(|v| v.abs() < 0.2) {
                    continue;
                }
                let (qp, qdp) = rk4_step(&model, &mut ws, q, qd, &tau, h);
                let (qm, qdm) = rk4_step(&model, &mut ws, q, qd, &tau, -h);
                let (mut pp, mut pm, mut b2) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
                momentum_and_beta(&model, &mut ws, &qp, &qdp, &mut pp, &mut b2);
                momentum_and_beta(&model, &mut ws, &qm, &qdm, &mut pm, &mut b2);
                let pdot: Vec<f64> = (0..n).map(|k| (pp[k] - pm[k]) / (2.0 * h)).collect();
                let expected: Vec<f64> = (0..n).map(|k| tau[k] + beta[k]).collect();
                let scale = max_abs(&beta) + max_abs(&tau);
                assert_vec_close_scaled(
                    &pdot,
                    &expected,
                    1e-6,
                    scale,
                    &format!("{name} s{s} t{t}: ṗ = τ + β"),
                );
            }
        }
    }
}

#[test]
fn beta_has_friction_with_the_right_sign() {
    // planar_3link has friction: β(friction on) − β(friction off) = −τ_f(q̇).
    let on = load(&repo("robots/planar_3link.urdf"), true);
    let off = on.with_friction(false);
    assert!(on
        .coords()
        .iter()
        .all(|c| c.viscous > 0.0 && c.coulomb > 0.0));
    let n = on.dof();
    let mut ws = Workspace::new(&on);
    let mut rng = rng(33);
    for s in 0..STATES {
        let (q, qd, _) = random_state(&on, &mut rng);
        let (mut p1, mut b1, mut p0, mut b0, mut tf) = (
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
        );
        momentum_and_beta(&on, &mut ws, &q, &qd, &mut p1, &mut b1);
        momentum_and_beta(&off, &mut ws, &q, &qd, &mut p0, &mut b0);
        friction_torques(&on, &qd, &mut tf);
        let diff: Vec<f64> = (0..n).map(|k| b0[k] - b1[k]).collect();
        assert_vec_close(&diff, &tf, 1e-12, &format!("s{s}: friction in β"));
        assert_vec_close(&p1, &p0, 1e-14, &format!("s{s}: friction not in p"));
        for k in 0..n {
            let expected = on.coords()[k].viscous * qd[k]
                + on.coords()[k].coulomb * (qd[k] / on.coulomb_smoothing()).tanh();
            assert_close(tf[k], expected, 1e-12, &format!("s{s}: τ_f[{k}]"));
        }
    }
}

#[test]
fn armature_adds_to_the_mass_matrix_diagonal() {
    let model = armature_model(true);
    assert_eq!(model.coords()[0].armature, Some(0.0002 * 400.0));
    assert_eq!(model.coords()[1].armature, None);
    assert_eq!(model.coords()[2].armature, Some(0.001 * 25.0));
    let plain = model.without_armature();
    let mut ws = Workspace::new(&model);
    let mut rng = rng(34);
    for s in 0..STATES {
        let (q, qd, qdd) = random_state(&model, &mut rng);
        let mut diff = mass(&model, &mut ws, &q) - mass(&plain, &mut ws, &q);
        diff[(0, 0)] -= 0.08;
        diff[(2, 2)] -= 0.025;
        assert!(
            diff.abs().max() < 1e-14,
            "s{s}: armature on the diagonal only"
        );
        let tau = rnea(&model, &mut ws, &q, &qd, &qdd);
        let back = fd(&model, &mut ws, &q, &qd, &tau);
        assert_vec_close(&back, &qdd, 1e-9, &format!("s{s}: FD(RNEA) with armature"));
        let m = mass(&model, &mut ws, &q);
        let t = kinetic_energy(&model, &mut ws, &q, &qd);
        assert_close(
            t,
            0.5 * dot(&qd, &mat_vec(&m, &qd)),
            1e-12,
            "T with armature",
        );
    }
}

#[test]
fn gravity_vector_is_configurable() {
    let model = load(&repo("robots/ur5.urdf"), false);
    let zero_g = model.with_gravity(Vector3::zeros());
    let flipped = model.with_gravity(Vector3::new(0.0, 0.0, 9.81));
    let mut ws = Workspace::new(&model);
    let mut rng = rng(35);
    let n = model.dof();
    for _ in 0..4 {
        let q = random_q(&model, &mut rng);
        let (mut g, mut g0, mut gf) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        gravity_torques(&model, &mut ws, &q, &mut g);
        gravity_torques(&zero_g, &mut ws, &q, &mut g0);
        gravity_torques(&flipped, &mut ws, &q, &mut gf);
        assert!(max_abs(&g0) == 0.0, "no gravity, no torque");
        let neg: Vec<f64> = g.iter().map(|x| -x).collect();
        assert_vec_close(&gf, &neg, 1e-12, "flipped gravity");
    }
    let opts = BuildOptions {
        gravity: Vector3::new(1.0, 2.0, -3.0),
        ..Default::default()
    };
    let built = load_with(&repo("robots/ur5.urdf"), &opts);
    assert_eq!(built.gravity(), Vector3::new(1.0, 2.0, -3.0));
}

/// `Model::with_params` rebuilds the aligned frames the mass matrix runs in: the mass matrix of a
/// model with other inertias still equals its RNEA columns.
#[test]
fn mass_matrix_follows_with_params() {
    for (name, model) in all_models() {
        // every inertial parameter scaled by 1.7 (a physical inertia stays physical)
        let pi = model.params().map(|x| 1.7 * x);
        let scaled = model.with_params(&pi);
        let mut ws = Workspace::new(&scaled);
        let q = random_q(&scaled, &mut rng(31));
        let m = assert_mass_matrix_is_rnea_columns(
            &scaled,
            &mut ws,
            &q,
            &format!("{name} after with_params"),
        );
        let m0 = mass(&model, &mut Workspace::new(&model), &q);
        // and it did change: M scales with the inertias (armature scaled too)
        assert!(
            (&m - &m0 * 1.7).amax() <= 1e-9 * m.amax(),
            "{name}: M scales by 1.7"
        );
    }
}
