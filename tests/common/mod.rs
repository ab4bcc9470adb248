//! Shared helpers of the integration tests: paths, model loading, seeded random states,
//! tolerance checks with messages, thin wrappers over the engine and an RK4 integrator.
//!
//! Every test file uses a subset of these helpers, hence the `dead_code` allowance.
#![allow(dead_code)]

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use sensorless::dynamics::{
    forward_dynamics, frame_jacobian, inverse_dynamics, mass_matrix, Workspace,
};
use sensorless::model::{BuildOptions, Model};
use std::path::PathBuf;

/// Absolute path of a file in the repository.
pub fn repo(rel: &str) -> String {
    let mut p = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    p.push(rel);
    p.to_string_lossy().into_owned()
}

/// The robots shipped in `robots/` (every `*.urdf`, sorted).
pub fn robot_files() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(repo("robots"))
        .expect("robots/ exists")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "urdf"))
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    v.sort();
    assert!(
        v.len() >= 4,
        "expected at least 4 robots in robots/, got {v:?}"
    );
    v
}

/// Path of the Panda fixture (two prismatic fingers, one of them a mimic).
pub fn panda_file() -> String {
    repo("tests/fixtures/reference/urdf/panda.urdf")
}

/// Loads a URDF file with the given friction setting (and default gravity, no locks).
pub fn load(path: &str, friction: bool) -> Model {
    load_with(
        path,
        &BuildOptions {
            friction,
            ..Default::default()
        },
    )
}

/// Loads a URDF file with options, panicking with the error message.
pub fn load_with(path: &str, opts: &BuildOptions) -> Model {
    Model::from_urdf_file(path, opts).unwrap_or_else(|e| panic!("loading {path}: {e}"))
}

/// Builds a model from URDF text.
pub fn from_str(text: &str, name: &str, opts: &BuildOptions) -> Model {
    Model::from_urdf_str(text, name, opts).unwrap_or_else(|e| panic!("building {name}: {e}"))
}

/// Every model the identities are checked on: each robot of `robots/` (friction as written), the
/// Panda with its free fingers (mimic) and the Panda with the fingers locked at 0.
pub fn all_models() -> Vec<(String, Model)> {
    let mut v: Vec<(String, Model)> = robot_files()
        .into_iter()
        .map(|f| {
            let name = PathBuf::from(&f)
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            (name, load(&f, true))
        })
        .collect();
    v.push(("panda".into(), load(&panda_file(), true)));
    v.push((
        "panda_locked".into(),
        load_with(
            &panda_file(),
            &BuildOptions {
                locks: vec![("panda_finger_joint1".into(), 0.0)],
                ..Default::default()
            },
        ),
    ));
    v
}

/// A model with armature on some joints (Drake's rotor inertia × gear ratio²), written here so
/// that the armature terms and regressor column are exercised: a 3-DOF arm (revolute z, revolute
/// general axis, prismatic) with friction.
pub const ARMATURE_URDF: &str = include_str!("../fixtures/armature_arm.urdf");

/// The armature arm as a model (friction as written).
pub fn armature_model(friction: bool) -> Model {
    from_str(
        ARMATURE_URDF,
        "armature_arm.urdf",
        &BuildOptions {
            friction,
            ..Default::default()
        },
    )
}

/// A seeded generator (reproducible test states).
pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// A random state: q uniform within the joint limits (±π where unlimited), q̇ and q̈ in ±2.
pub fn random_state(model: &Model, rng: &mut StdRng) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let q = random_q(model, rng);
    let n = model.dof();
    let qd = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
    let qdd = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
    (q, qd, qdd)
}

/// A random configuration within the joint limits (±π where unlimited).
pub fn random_q(model: &Model, rng: &mut StdRng) -> Vec<f64> {
    model
        .coords()
        .iter()
        .map(|c| {
            let (lo, hi) = match (c.lower, c.upper) {
                (Some(l), Some(u)) if u > l => (l, u),
                _ => (-std::f64::consts::PI, std::f64::consts::PI),
            };
            rng.random_range(lo..hi)
        })
        .collect()
}

/// Random velocities with |q̇ᵢ| in [lo, hi] and a random sign: away from zero, where the smoothed
/// Coulomb friction is stiff.
pub fn random_speeds(n: usize, lo: f64, hi: f64, rng: &mut StdRng) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let s = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            s * rng.random_range(lo..hi)
        })
        .collect()
}

/// `|a − b| ≤ tol·max(1, |b|)`: relative, or absolute below 1.
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0) && a.is_finite() && b.is_finite()
}

/// Asserts [`close`] with a message.
#[track_caller]
pub fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    assert!(
        close(a, b, tol),
        "{what}: got {a:.17e}, expected {b:.17e} (diff {:.3e}, tol {tol:e})",
        (a - b).abs()
    );
}

/// Element-wise [`assert_close`] of two vectors.
#[track_caller]
pub fn assert_vec_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths differ");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            close(*x, *y, tol),
            "{what}[{i}]: got {x:.17e}, expected {y:.17e} (diff {:.3e}, tol {tol:e})\n got {a:?}\n exp {b:?}",
            (x - y).abs()
        );
    }
}

/// Element-wise [`assert_close`] of two matrices.
#[track_caller]
pub fn assert_mat_close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64, what: &str) {
    assert_eq!(a.shape(), b.shape(), "{what}: shapes differ");
    for r in 0..a.nrows() {
        for c in 0..a.ncols() {
            let (x, y) = (a[(r, c)], b[(r, c)]);
            assert!(
                close(x, y, tol),
                "{what}[{r},{c}]: got {x:.17e}, expected {y:.17e} (diff {:.3e}, tol {tol:e})",
                (x - y).abs()
            );
        }
    }
}

/// Asserts that two vectors agree to `tol` relative to the larger of `scale` and 1 (for sums of
/// terms that may cancel, compare against the size of the terms).
#[track_caller]
pub fn assert_vec_close_scaled(a: &[f64], b: &[f64], tol: f64, scale: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths differ");
    let s = scale.max(1.0);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * s && x.is_finite(),
            "{what}[{i}]: got {x:.17e}, expected {y:.17e} (diff {:.3e}, tol {tol:e} x scale {s:.3e})\n got {a:?}\n exp {b:?}",
            (x - y).abs()
        );
    }
}

/// Largest absolute entry.
pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// `τ = RNEA(q, q̇, q̈)` (friction and armature as the model has them).
pub fn rnea(model: &Model, ws: &mut Workspace, q: &[f64], qd: &[f64], qdd: &[f64]) -> Vec<f64> {
    let mut tau = vec![0.0; model.dof()];
    inverse_dynamics(model, ws, q, qd, qdd, None, &mut tau);
    tau
}

/// `q̈ = FD(q, q̇, τ)`.
pub fn fd(model: &Model, ws: &mut Workspace, q: &[f64], qd: &[f64], tau: &[f64]) -> Vec<f64> {
    let mut qdd = vec![0.0; model.dof()];
    forward_dynamics(model, ws, q, qd, tau, None, &mut qdd);
    qdd
}

/// `M(q)`.
pub fn mass(model: &Model, ws: &mut Workspace, q: &[f64]) -> DMatrix<f64> {
    let n = model.dof();
    let mut m = DMatrix::zeros(n, n);
    mass_matrix(model, ws, q, &mut m);
    m
}

/// The world-aligned Jacobian of a frame.
pub fn jacobian(model: &Model, ws: &mut Workspace, q: &[f64], frame: usize) -> DMatrix<f64> {
    let mut j = DMatrix::zeros(6, model.dof());
    frame_jacobian(model, ws, q, frame, &mut j);
    j
}

/// `a + s·b`.
pub fn axpy(a: &[f64], s: f64, b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x + s * y).collect()
}

/// The unit vector `e_k` of length `n`.
pub fn unit(n: usize, k: usize) -> Vec<f64> {
    let mut e = vec![0.0; n];
    e[k] = 1.0;
    e
}

/// One classical RK4 step of `M q̈ = τ − h(q, q̇)` with constant `τ` (negative `dt` integrates
/// backwards). Returns `(q, q̇)` after the step.
pub fn rk4_step(
    model: &Model,
    ws: &mut Workspace,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
    dt: f64,
) -> (Vec<f64>, Vec<f64>) {
    let k1q = qd.to_vec();
    let k1v = fd(model, ws, q, qd, tau);
    let q2 = axpy(q, dt / 2.0, &k1q);
    let v2 = axpy(qd, dt / 2.0, &k1v);
    let k2q = v2.clone();
    let k2v = fd(model, ws, &q2, &v2, tau);
    let q3 = axpy(q, dt / 2.0, &k2q);
    let v3 = axpy(qd, dt / 2.0, &k2v);
    let k3q = v3.clone();
    let k3v = fd(model, ws, &q3, &v3, tau);
    let q4 = axpy(q, dt, &k3q);
    let v4 = axpy(qd, dt, &k3v);
    let k4q = v4.clone();
    let k4v = fd(model, ws, &q4, &v4, tau);
    let n = q.len();
    let mut qn = vec![0.0; n];
    let mut vn = vec![0.0; n];
    for i in 0..n {
        qn[i] = q[i] + dt / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
        vn[i] = qd[i] + dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
    }
    (qn, vn)
}

/// Integrates `steps` RK4 steps of `dt` with constant `τ`; returns every state including the first.
pub fn rk4_trajectory(
    model: &Model,
    ws: &mut Workspace,
    q0: &[f64],
    qd0: &[f64],
    tau: &[f64],
    dt: f64,
    steps: usize,
) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut out = vec![(q0.to_vec(), qd0.to_vec())];
    for _ in 0..steps {
        let (q, qd) = out.last().unwrap();
        let next = rk4_step(model, ws, q, qd, tau, dt);
        out.push(next);
    }
    out
}

/// `S(v)ᵀS(v) = |v|²·1 − v vᵀ`, written independently of the crate.
pub fn parallel_axis(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::identity() * v.norm_squared() - v * v.transpose()
}

/// `R = Rz(yaw)·Ry(pitch)·Rx(roll)` (URDF rpy), written independently of the crate.
pub fn rpy_matrix(r: f64, p: f64, y: f64) -> Matrix3<f64> {
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    rz * ry * rx
}

/// A `DVector` from a slice.
pub fn dvec(v: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(v)
}

/// Runs the `sensorless` binary with `args` (from the test's working directory).
pub fn run_bin(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_sensorless"))
        .args(args)
        .output()
        .expect("run sensorless")
}

/// Runs the `sensorless` binary with `args`, each `(name, value)` of `env` set in its
/// environment (`None`: removed), e.g. without the caller's `ROS_PACKAGE_PATH`.
pub fn run_bin_env(args: &[&str], env: &[(&str, Option<&str>)]) -> std::process::Output {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_sensorless"));
    c.args(args);
    for (name, value) in env {
        match value {
            Some(v) => c.env(name, v),
            None => c.env_remove(name),
        };
    }
    c.output().expect("run sensorless")
}

/// A run's stderr as text.
pub fn stderr_text(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A path as `&str` for an argument list.
pub fn path_str(p: &std::path::Path) -> &str {
    p.to_str().expect("utf-8 path")
}
