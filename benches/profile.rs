//! A driver for profilers: runs one hot path `ITERS` times on one robot, nothing else.
//!
//! ```text
//! cargo bench --bench profile --no-run
//! valgrind --tool=callgrind target/release/deps/profile-HASH PATH ROBOT ITERS
//! ```
//! PATH: `rnea`, `crba`, `aba`, `regressor`, `momentum_regressors`, `jacobian`, `momentum`
//! (`momentum_and_beta`), `observer_step` (masses, RLS), `observer_gradient_inertial`,
//! `observer_fixed`, `observer_rls_base` (base parameters, RLS), `contacts` (one tick of the
//! collision pipeline in contact, `sensorless bench`'s `contacts_step`: needs a URDF with
//! collision geometry); ROBOT: `ur5` or `panda` (fingers locked), `panda_meshes` (the Panda of
//! `robots/panda/` with its collision meshes, fingers locked) or a URDF path. Instruction counts per call are `(Ir(ITERS) − Ir(0)) / ITERS`:
//! deterministic where wall time on a shared machine is not. The estimator paths make the same
//! samples whatever `ITERS` (≤ 5000), so the difference counts the ticks alone. `rnea`, `crba`,
//! `aba`, `regressor` and `jacobian` run at the state `benches/dynamics.rs` times
//! (`params::interior_state`), the other paths at smaller joint angles.

use nalgebra::DMatrix;
use sensorless::dynamics::{
    forward_dynamics, frame_jacobian, inverse_dynamics, mass_matrix, momentum_and_beta,
    momentum_regressors, torque_regressor, Workspace,
};
use sensorless::model::{BuildOptions, Model};
use sensorless::observer::adapt::Method;
use sensorless::observer::{Estimator, EstimatorConfig};
use std::hint::black_box;

/// One estimator input: `(t, q, q̇, τ)`.
type Sample = (f64, Vec<f64>, Vec<f64>, Vec<f64>);

/// Estimator ticks run before the counted ones (warm-up, cutoff chosen, adaptation on).
const WARM_TICKS: usize = 1000;
/// Most counted estimator ticks (`ITERS`).
const MAX_TICKS: usize = 5000;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 || args.iter().any(|a| a == "--bench") {
        // `cargo bench` runs every bench target: nothing to do without arguments
        return;
    }
    let (path, robot, iters) = (&args[1], &args[2], args[3].parse::<usize>().unwrap());
    let root = env!("CARGO_MANIFEST_DIR");
    let (file, locks) = match robot.as_str() {
        "ur5" => (format!("{root}/robots/ur5.urdf"), vec![]),
        "panda" => (
            format!("{root}/tests/fixtures/reference/urdf/panda.urdf"),
            vec![("panda_finger_joint1".to_string(), 0.0)],
        ),
        // the Panda with its STL collision meshes, as `sensorless bench` times `contacts_step`
        "panda_meshes" => (
            format!("{root}/robots/panda/panda.urdf"),
            vec![("panda_finger_joint1".to_string(), 0.0)],
        ),
        other => (other.to_string(), vec![]),
    };
    let opts = BuildOptions {
        locks,
        ..Default::default()
    };
    let model = Model::from_urdf_file(&file, &opts).unwrap();
    let n = model.dof();
    let q: Vec<f64> = (0..n).map(|i| 0.3 * (0.7 * i as f64 + 0.4).sin()).collect();
    let qd: Vec<f64> = (0..n).map(|i| 0.5 * (0.3 * i as f64).cos()).collect();
    let qdd: Vec<f64> = (0..n).map(|i| 0.4 * (0.9 * i as f64).sin()).collect();
    let mut ws = Workspace::new(&model);
    let mut out = vec![0.0; n];
    let mut out2 = vec![0.0; n];
    let mut m = DMatrix::zeros(n, n);
    let mut y = DMatrix::zeros(n, model.nparams());
    let mut y2 = DMatrix::zeros(n, model.nparams());
    let mut j = DMatrix::zeros(6, n);
    let frame = model.default_frame();
    let observer = |adapt: &[&str], method| {
        let cfg = EstimatorConfig {
            adapt: adapt.iter().map(|s| s.to_string()).collect(),
            method,
            ..Default::default()
        };
        Estimator::new(&model, &cfg).unwrap()
    };
    let mut est = match path.as_str() {
        "observer_step" => Some(observer(&["masses"], Method::Rls)),
        "observer_gradient_inertial" => Some(observer(&["inertial"], Method::Gradient)),
        "observer_fixed" => Some(observer(&[], Method::Rls)),
        "observer_rls_base" => Some(observer(&["base"], Method::Rls)),
        _ => None,
    };
    if path == "contacts" {
        contacts(&model, &q, iters);
        return;
    }
    if let Some(e) = est.as_mut() {
        // samples first, so that only the ticks run in the loop below; always as many, so that
        // their making cancels in `Ir(ITERS) − Ir(0)` and only the ticks are counted
        assert!(iters <= MAX_TICKS, "at most {MAX_TICKS} estimator ticks");
        let mut ws2 = Workspace::new(&model);
        let samples: Vec<Sample> = (0..(WARM_TICKS + MAX_TICKS))
            .map(|k| {
                let t = k as f64 * 1e-3;
                let qk: Vec<f64> = q.iter().map(|x| x + 0.2 * (2.0 * t).sin()).collect();
                let qdk: Vec<f64> = qd.iter().map(|_| 0.4 * (2.0 * t).cos()).collect();
                let qddk: Vec<f64> = qdd.iter().map(|_| -0.8 * (2.0 * t).sin()).collect();
                let mut tau = vec![0.0; n];
                inverse_dynamics(&model, &mut ws2, &qk, &qdk, &qddk, None, &mut tau);
                (t, qk, qdk, tau)
            })
            .collect();
        for (t, qk, qdk, tau) in &samples[..WARM_TICKS + iters] {
            black_box(e.step(*t, qk, Some(qdk), tau).unwrap());
        }
        return;
    }
    // the five paths of `benches/dynamics.rs` get its state: `params::interior_state`, joint
    // angles spread over the limits (most beyond π/4, where `sin_cos` reduces its argument), and
    // for ABA the torques of that state
    let dyn_state = sensorless::dynamics::params::interior_state(&model);
    let mut dyn_tau = vec![0.0; n];
    let (dq, dqd, dqdd) = (&dyn_state.0[..], &dyn_state.1[..], &dyn_state.2[..]);
    inverse_dynamics(&model, &mut ws, dq, dqd, dqdd, None, &mut dyn_tau);
    for _ in 0..iters {
        let (q, qd) = (black_box(&q[..]), black_box(&qd[..]));
        let (dq, dqd, dqdd, dtau) = (
            black_box(dq),
            black_box(dqd),
            black_box(dqdd),
            black_box(&dyn_tau[..]),
        );
        match path.as_str() {
            "rnea" => inverse_dynamics(&model, &mut ws, dq, dqd, dqdd, None, &mut out),
            "crba" => mass_matrix(&model, &mut ws, dq, &mut m),
            "aba" => forward_dynamics(&model, &mut ws, dq, dqd, dtau, None, &mut out),
            "regressor" => torque_regressor(&model, &mut ws, dq, dqd, dqdd, &mut y),
            "momentum_regressors" => momentum_regressors(&model, &mut ws, q, qd, &mut y, &mut y2),
            "momentum" => momentum_and_beta(&model, &mut ws, q, qd, &mut out, &mut out2),
            "jacobian" => {
                black_box(frame_jacobian(&model, &mut ws, dq, frame, &mut j));
            }
            other => panic!("unknown path {other}"),
        }
        black_box((&out, &m, &y, &j));
    }
}

/// `ITERS` ticks of the collision pipeline in contact after `WARM_TICKS` (the contact found,
/// the particle filter in its steady state), as `sensorless bench`'s `contacts_step`: the push
/// of `sensorless::contact::bench_push` (20 N into a surface point of the most distal body with
/// collision geometry) while the arm moves. The torques are made for `WARM_TICKS + MAX_TICKS`
/// samples whatever `ITERS`, so that their making cancels in `Ir(ITERS) − Ir(0)`.
fn contacts(model: &Model, q0: &[f64], iters: usize) {
    assert!(iters <= MAX_TICKS, "at most {MAX_TICKS} contact ticks");
    let n = model.dof();
    let ticks = WARM_TICKS + MAX_TICKS;
    let mut qs = vec![0.0; n * ticks];
    let mut qds = vec![0.0; n * ticks];
    for k in 0..ticks {
        let t = k as f64 * 1e-3;
        for (i, (x, x0)) in qs[k * n..(k + 1) * n].iter_mut().zip(q0).enumerate() {
            *x = x0 + 0.2 * (2.0 * t + i as f64).sin();
        }
        for (i, v) in qds[k * n..(k + 1) * n].iter_mut().enumerate() {
            *v = 0.4 * (2.0 * t + i as f64).cos();
        }
    }
    let (mut pipe, taus) = sensorless::contact::bench_push(model, qs.chunks(n))
        .expect("a URDF with collision geometry");
    for k in 0..WARM_TICKS + iters {
        let r = k * n..(k + 1) * n;
        let t = k as f64 * 1e-3;
        black_box(
            pipe.step(t, &qs[r.clone()], &qds[r.clone()], &taus[r])
                .collision,
        );
    }
}
