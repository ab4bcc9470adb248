//! `sensorless check`: the identities the project's own tests prove, run on any model a user
//! points at, so that a URDF the tests never saw is checked as ours are.
//!
//! Each check compares two independent computations over `samples` random states (within the
//! joint limits) and reports its worst relative error, `|a − b|_max / max(1, |b|_max)`, and the
//! state where it occurred:
//! - [`REGRESSOR_VS_PARAM_FD`]: each column of `Y(q,q̇,q̈)` equals the central difference of RNEA
//!   in that parameter (RNEA is linear in π, so the difference is exact up to rounding);
//! - [`REGRESSOR_TIMES_PARAMS`]: `Y·π = τ` (RNEA with the model's own parameters);
//! - [`MOMENTUM_VS_TIME_FD`]: the momentum form `Y = d/dt Y_p − Y_β` (the identity the observer
//!   estimator rests on, design.md step 4), `d/dt` by central differences in time along a smooth
//!   motion through the sampled state;
//! - [`MASS_MATRIX_SPD`]: `M(q)` symmetric and positive definite (Cholesky);
//! - [`MASS_MATRIX_VS_RNEA`]: column i of `M(q)` equals `RNEA(q, 0, e_i) − RNEA(q, 0, 0)`;
//! - [`ABA_INVERTS_RNEA`]: `ABA(q, q̇, RNEA(q, q̇, q̈)) = q̈`;
//! - [`JACOBIAN_VS_KINEMATICS_FD`]: every frame's Jacobian equals central differences of its
//!   pose in q (position, and the rotation's `R(q+h)R(q−h)ᵀ` for the angular rows).

use crate::dynamics::{
    forward_dynamics, frame_jacobian, frame_pose, inverse_dynamics, mass_matrix,
    momentum_regressors, torque_regressor, Workspace,
};
use crate::model::{JointKind, Model};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use serde::Serialize;

/// Check name: regressor columns against finite differences of RNEA in the parameters.
pub const REGRESSOR_VS_PARAM_FD: &str = "regressor_vs_param_fd";
/// Check name: `Y·π = τ`.
pub const REGRESSOR_TIMES_PARAMS: &str = "regressor_times_params";
/// Check name: momentum form against finite differences in time.
pub const MOMENTUM_VS_TIME_FD: &str = "momentum_regressor_vs_time_fd";
/// Check name: M symmetric positive definite.
pub const MASS_MATRIX_SPD: &str = "mass_matrix_spd";
/// Check name: M against RNEA's columns.
pub const MASS_MATRIX_VS_RNEA: &str = "mass_matrix_vs_rnea";
/// Check name: ABA∘RNEA = id.
pub const ABA_INVERTS_RNEA: &str = "aba_inverts_rnea";
/// Check name: Jacobians against finite differences of the kinematics.
pub const JACOBIAN_VS_KINEMATICS_FD: &str = "jacobian_vs_kinematics_fd";

/// Settings of [`check_model`].
#[derive(Clone, Debug)]
pub struct CheckOptions {
    /// Random states per check.
    pub samples: usize,
    /// Seed of the states (the same seed, the same states).
    pub seed: u64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            samples: 20,
            seed: 1,
        }
    }
}

/// A state of the robot, as the checks sample it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct State {
    /// Joint positions.
    pub q: Vec<f64>,
    /// Joint velocities.
    pub dq: Vec<f64>,
    /// Joint accelerations.
    pub ddq: Vec<f64>,
}

/// The outcome of one check.
#[derive(Clone, Debug, Serialize)]
pub struct CheckResult {
    /// Machine name of the check (one of the constants of this module).
    pub name: &'static str,
    /// What it compares, in words.
    pub description: &'static str,
    /// Worst relative error over the samples.
    pub worst_error: f64,
    /// The largest error accepted.
    pub tolerance: f64,
    /// Whether the check passed.
    pub passed: bool,
    /// The state of the worst error (or of the failure).
    pub state: Option<State>,
    /// More about the worst case (the column, frame or eigenvalue at fault).
    pub detail: String,
}

/// A joint-torque regressor: `(model, workspace, q, q̇, q̈, Y)`, as [`torque_regressor`].
pub type RegressorFn = fn(&Model, &mut Workspace, &[f64], &[f64], &[f64], &mut DMatrix<f64>);

/// The implementations a check exercises: the library's own, replaceable in tests so that a
/// broken one is shown to fail.
#[derive(Clone, Copy)]
pub struct Implementations {
    /// The joint-torque regressor (as [`torque_regressor`]).
    pub regressor: RegressorFn,
}

impl std::fmt::Debug for Implementations {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Implementations")
    }
}

impl Default for Implementations {
    fn default() -> Self {
        Self {
            regressor: torque_regressor,
        }
    }
}

/// Runs every check on `model` with the library's implementations.
pub fn check_model(model: &Model, opts: &CheckOptions) -> Vec<CheckResult> {
    check_model_with(model, opts, &Implementations::default())
}

/// Runs every check on `model` with the given implementations (see [`Implementations`]).
pub fn check_model_with(
    model: &Model,
    opts: &CheckOptions,
    imp: &Implementations,
) -> Vec<CheckResult> {
    let states = sample_states(model, opts);
    let mut ws = Workspace::new(model);
    vec![
        regressor_vs_param_fd(model, &mut ws, &states, imp),
        regressor_times_params(model, &mut ws, &states, imp),
        momentum_vs_time_fd(model, &mut ws, &states, imp),
        mass_matrix_spd(model, &mut ws, &states),
        mass_matrix_vs_rnea(model, &mut ws, &states),
        aba_inverts_rnea(model, &mut ws, &states),
        jacobian_vs_kinematics_fd(model, &mut ws, &states),
    ]
}

/// Random states: q uniform within the joint limits (±π, or ±1 m, where unlimited), q̇ in ±1.5,
/// q̈ in ±3 per unit.
pub fn sample_states(model: &Model, opts: &CheckOptions) -> Vec<State> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(opts.seed);
    (0..opts.samples.max(1))
        .map(|_| {
            let q = model
                .coords
                .iter()
                .map(|c| {
                    let wide = match c.kind {
                        JointKind::Revolute => std::f64::consts::PI,
                        JointKind::Prismatic => 1.0,
                    };
                    let lo = c.lower.unwrap_or(-wide).max(-1e3);
                    let hi = c.upper.unwrap_or(wide).min(1e3);
                    if hi > lo {
                        rng.random_range(lo..=hi)
                    } else {
                        lo
                    }
                })
                .collect();
            let n = model.dof();
            State {
                q,
                dq: (0..n).map(|_| rng.random_range(-1.5..=1.5)).collect(),
                ddq: (0..n).map(|_| rng.random_range(-3.0..=3.0)).collect(),
            }
        })
        .collect()
}

/// The running worst of a check.
struct Worst {
    error: f64,
    state: Option<State>,
    detail: String,
}

impl Worst {
    fn new() -> Self {
        Self {
            error: 0.0,
            state: None,
            detail: String::new(),
        }
    }

    /// Records `error` at `state` if it is the worst so far (a NaN is the worst of all).
    fn see(&mut self, error: f64, state: &State, detail: impl FnOnce() -> String) {
        if error.is_nan() && !self.error.is_nan() || error > self.error || self.state.is_none() {
            self.error = error;
            self.state = Some(state.clone());
            self.detail = detail();
        }
    }

    fn finish(self, name: &'static str, description: &'static str, tolerance: f64) -> CheckResult {
        CheckResult {
            name,
            description,
            passed: self.error <= tolerance,
            worst_error: self.error,
            tolerance,
            state: self.state,
            detail: self.detail,
        }
    }
}

/// `|a − b|_max / max(1, |b|_max)` over two equally long sequences, and the index of the worst.
fn relative_error<'a>(
    a: impl IntoIterator<Item = &'a f64>,
    b: impl IntoIterator<Item = &'a f64> + Clone,
) -> (f64, usize) {
    let scale = b.clone().into_iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    let mut worst = (0.0, 0);
    for (i, (x, y)) in a.into_iter().zip(b).enumerate() {
        let e = (x - y).abs() / scale;
        if e.is_nan() || e > worst.0 {
            worst = (e, i);
            if e.is_nan() {
                break;
            }
        }
    }
    worst
}

fn rnea(model: &Model, ws: &mut Workspace, q: &[f64], dq: &[f64], ddq: &[f64]) -> Vec<f64> {
    let mut tau = vec![0.0; model.dof()];
    inverse_dynamics(model, ws, q, dq, ddq, None, &mut tau);
    tau
}

fn regressor_vs_param_fd(
    model: &Model,
    ws: &mut Workspace,
    states: &[State],
    imp: &Implementations,
) -> CheckResult {
    let (n, np) = (model.dof(), model.nparams());
    let names = model.param_names();
    let pi = model.params();
    // RNEA is linear in π: a central difference is exact up to rounding for any step
    let perturbed: Vec<(Model, Model, f64)> = (0..np)
        .map(|i| {
            let h = 0.5 * pi[i].abs().max(1.0);
            let (mut plus, mut minus) = (pi.clone(), pi.clone());
            plus[i] += h;
            minus[i] -= h;
            (model.with_params(&plus), model.with_params(&minus), h)
        })
        .collect();
    let mut worst = Worst::new();
    let mut y = DMatrix::zeros(n, np);
    for s in states {
        (imp.regressor)(model, ws, &s.q, &s.dq, &s.ddq, &mut y);
        let mut fd = DMatrix::zeros(n, np);
        for (i, (plus, minus, h)) in perturbed.iter().enumerate() {
            let mut wp = Workspace::new(plus);
            let mut wm = Workspace::new(minus);
            let tp = rnea(plus, &mut wp, &s.q, &s.dq, &s.ddq);
            let tm = rnea(minus, &mut wm, &s.q, &s.dq, &s.ddq);
            for k in 0..n {
                fd[(k, i)] = (tp[k] - tm[k]) / (2.0 * h);
            }
        }
        let (e, at) = relative_error(y.iter(), fd.iter());
        worst.see(e, s, || {
            format!(
                "column {} (row {})",
                names.get(at / n.max(1)).map_or("?", String::as_str),
                at % n.max(1)
            )
        });
    }
    worst.finish(
        REGRESSOR_VS_PARAM_FD,
        "regressor columns = central differences of RNEA in each parameter",
        1e-8,
    )
}

fn regressor_times_params(
    model: &Model,
    ws: &mut Workspace,
    states: &[State],
    imp: &Implementations,
) -> CheckResult {
    let (n, np) = (model.dof(), model.nparams());
    let pi = model.params();
    let mut worst = Worst::new();
    let mut y = DMatrix::zeros(n, np);
    for s in states {
        (imp.regressor)(model, ws, &s.q, &s.dq, &s.ddq, &mut y);
        let ypi: DVector<f64> = &y * &pi;
        let tau = rnea(model, ws, &s.q, &s.dq, &s.ddq);
        let (e, at) = relative_error(ypi.iter(), tau.iter());
        worst.see(e, s, || format!("joint {}", model.coords[at].name));
    }
    worst.finish(
        REGRESSOR_TIMES_PARAMS,
        "Y(q, dq, ddq) * params = RNEA(q, dq, ddq)",
        1e-10,
    )
}

fn momentum_vs_time_fd(
    model: &Model,
    ws: &mut Workspace,
    states: &[State],
    imp: &Implementations,
) -> CheckResult {
    let (n, np) = (model.dof(), model.nparams());
    let names = model.param_names();
    let h = 1e-5;
    let mut worst = Worst::new();
    let (mut y, mut yp_plus, mut yp_minus, mut yb, mut scratch) = (
        DMatrix::zeros(n, np),
        DMatrix::zeros(n, np),
        DMatrix::zeros(n, np),
        DMatrix::zeros(n, np),
        DMatrix::zeros(n, np),
    );
    for s in states {
        // q(t) = q + dq sin t + ddq (1 − cos t): through the state at t = 0 with its q̇ and q̈
        let at = |t: f64| -> (Vec<f64>, Vec<f64>) {
            let q = (0..n)
                .map(|k| s.q[k] + s.dq[k] * t.sin() + s.ddq[k] * (1.0 - t.cos()))
                .collect();
            let dq = (0..n)
                .map(|k| s.dq[k] * t.cos() + s.ddq[k] * t.sin())
                .collect();
            (q, dq)
        };
        let (qp, dqp) = at(h);
        let (qm, dqm) = at(-h);
        momentum_regressors(model, ws, &qp, &dqp, &mut yp_plus, &mut scratch);
        momentum_regressors(model, ws, &qm, &dqm, &mut yp_minus, &mut scratch);
        momentum_regressors(model, ws, &s.q, &s.dq, &mut scratch, &mut yb);
        (imp.regressor)(model, ws, &s.q, &s.dq, &s.ddq, &mut y);
        let fd: DMatrix<f64> = (&yp_plus - &yp_minus) / (2.0 * h) - &yb;
        let (e, at) = relative_error(y.iter(), fd.iter());
        worst.see(e, s, || {
            format!(
                "column {} (row {})",
                names.get(at / n.max(1)).map_or("?", String::as_str),
                at % n.max(1)
            )
        });
    }
    worst.finish(
        MOMENTUM_VS_TIME_FD,
        "Y = d/dt Y_p - Y_beta (momentum form), d/dt by central differences along a smooth motion",
        1e-6,
    )
}

fn mass_matrix_spd(model: &Model, ws: &mut Workspace, states: &[State]) -> CheckResult {
    let n = model.dof();
    let mut m = DMatrix::zeros(n, n);
    let mut worst = Worst::new();
    let mut not_pd: Option<(State, f64)> = None;
    let mut lowest = f64::INFINITY;
    for s in states {
        mass_matrix(model, ws, &s.q, &mut m);
        let (e, _) = relative_error(m.iter(), m.transpose().iter());
        let eig = m.clone().symmetric_eigenvalues().min();
        lowest = lowest.min(eig);
        let cholesky_ok = m.clone().cholesky().is_some();
        if (!cholesky_ok || eig.is_nan() || eig <= 0.0) && not_pd.is_none() {
            not_pd = Some((s.clone(), eig));
        }
        worst.see(e, s, || format!("smallest eigenvalue {eig:.3e}"));
    }
    let mut r = worst.finish(
        MASS_MATRIX_SPD,
        "M(q) symmetric (worst |M - M^T|) and positive definite (Cholesky)",
        1e-12,
    );
    match not_pd {
        Some((s, eig)) => {
            r.passed = false;
            r.state = Some(s);
            r.detail = format!("not positive definite: smallest eigenvalue {eig:.3e}");
        }
        None => r.detail = format!("smallest eigenvalue over the samples {lowest:.3e}"),
    }
    r
}

fn mass_matrix_vs_rnea(model: &Model, ws: &mut Workspace, states: &[State]) -> CheckResult {
    let n = model.dof();
    let zeros = vec![0.0; n];
    let mut m = DMatrix::zeros(n, n);
    let mut worst = Worst::new();
    for s in states {
        mass_matrix(model, ws, &s.q, &mut m);
        let bias = rnea(model, ws, &s.q, &zeros, &zeros);
        let mut cols = DMatrix::zeros(n, n);
        for i in 0..n {
            let mut e = zeros.clone();
            e[i] = 1.0;
            let t = rnea(model, ws, &s.q, &zeros, &e);
            for k in 0..n {
                cols[(k, i)] = t[k] - bias[k];
            }
        }
        let (e, at) = relative_error(m.iter(), cols.iter());
        worst.see(e, s, || {
            format!("entry ({}, {})", at % n.max(1), at / n.max(1))
        });
    }
    worst.finish(
        MASS_MATRIX_VS_RNEA,
        "M(q) e_i = RNEA(q, 0, e_i) - RNEA(q, 0, 0)",
        1e-9,
    )
}

fn aba_inverts_rnea(model: &Model, ws: &mut Workspace, states: &[State]) -> CheckResult {
    let n = model.dof();
    let mut worst = Worst::new();
    let mut ddq = vec![0.0; n];
    for s in states {
        let tau = rnea(model, ws, &s.q, &s.dq, &s.ddq);
        forward_dynamics(model, ws, &s.q, &s.dq, &tau, None, &mut ddq);
        let (e, at) = relative_error(ddq.iter(), s.ddq.iter());
        worst.see(e, s, || format!("joint {}", model.coords[at].name));
    }
    worst.finish(ABA_INVERTS_RNEA, "ABA(q, dq, RNEA(q, dq, ddq)) = ddq", 1e-7)
}

/// The vector of the skew part of a near-identity rotation: `sin θ · axis`.
fn vee_skew(r: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5
}

fn jacobian_vs_kinematics_fd(model: &Model, ws: &mut Workspace, states: &[State]) -> CheckResult {
    let n = model.dof();
    let h = 1e-6;
    let mut j = DMatrix::zeros(6, n);
    let mut worst = Worst::new();
    for s in states {
        for (f, frame) in model.frames.iter().enumerate() {
            frame_jacobian(model, ws, &s.q, f, &mut j);
            let mut fd = DMatrix::zeros(6, n);
            for i in 0..n {
                let (mut qp, mut qm) = (s.q.clone(), s.q.clone());
                qp[i] += h;
                qm[i] -= h;
                let xp = frame_pose(model, ws, &qp, f);
                let xm = frame_pose(model, ws, &qm, f);
                let v = (xp.trans - xm.trans) / (2.0 * h);
                let w = vee_skew(&(xp.rot * xm.rot.transpose())) / (2.0 * h);
                for r in 0..3 {
                    fd[(r, i)] = v[r];
                    fd[(r + 3, i)] = w[r];
                }
            }
            let (e, at) = relative_error(j.iter(), fd.iter());
            worst.see(e, s, || {
                format!(
                    "frame {}, row {}, joint {}",
                    frame.name,
                    ["vx", "vy", "vz", "wx", "wy", "wz"][at % 6],
                    model.coords[at / 6].name
                )
            });
        }
    }
    worst.finish(
        JACOBIAN_VS_KINEMATICS_FD,
        "frame Jacobians (every frame) = central differences of the frame pose in q",
        1e-6,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::BuildOptions;

    fn robot(name: &str) -> Model {
        let path = format!("{}/robots/{name}.urdf", env!("CARGO_MANIFEST_DIR"));
        Model::from_urdf_file(&path, &BuildOptions::default()).unwrap()
    }

    fn opts() -> CheckOptions {
        CheckOptions {
            samples: 4,
            seed: 7,
        }
    }

    #[test]
    fn every_check_passes_on_the_robots() {
        for name in ["planar_2link", "planar_3link", "scara_rrpr", "ur5"] {
            for r in check_model(&robot(name), &opts()) {
                assert!(r.passed, "{name}: {} failed: {r:?}", r.name);
                assert!(r.worst_error.is_finite() && r.state.is_some());
            }
        }
    }

    /// The column the broken regressor gets wrong: the UR5's forearm mass (the first body's mass
    /// has a zero column, about a vertical axis through it).
    const BROKEN: usize = 20;

    /// A regressor whose column `BROKEN` is off by 1 %: the identities that use it must fail,
    /// and the others pass.
    fn broken_regressor(
        model: &Model,
        ws: &mut Workspace,
        q: &[f64],
        dq: &[f64],
        ddq: &[f64],
        y: &mut DMatrix<f64>,
    ) {
        torque_regressor(model, ws, q, dq, ddq, y);
        for k in 0..y.nrows() {
            y[(k, BROKEN)] *= 1.01;
        }
    }

    #[test]
    fn a_broken_regressor_fails_the_regressor_checks_and_names_the_column() {
        let model = robot("ur5");
        assert_eq!(model.param_names()[BROKEN], "forearm_link.m");
        let imp = Implementations {
            regressor: broken_regressor,
        };
        let results = check_model_with(&model, &opts(), &imp);
        let failed: Vec<&str> = results
            .iter()
            .filter(|r| !r.passed)
            .map(|r| r.name)
            .collect();
        assert_eq!(
            failed,
            [
                REGRESSOR_VS_PARAM_FD,
                REGRESSOR_TIMES_PARAMS,
                MOMENTUM_VS_TIME_FD
            ]
        );
        let first = &results[0];
        assert!(first.detail.contains("forearm_link.m"), "{first:?}");
    }

    #[test]
    fn states_stay_within_the_joint_limits_and_repeat_with_the_seed() {
        let model = robot("scara_rrpr");
        let a = sample_states(&model, &opts());
        assert_eq!(a, sample_states(&model, &opts()));
        for s in &a {
            for (c, q) in model.coords.iter().zip(&s.q) {
                assert!(c.lower.is_none_or(|l| *q >= l) && c.upper.is_none_or(|u| *q <= u));
            }
        }
    }
}
