//! Controllers that see what a real controller sees (measured `q`, `q̇`, their own commands, the
//! estimated force), on the nominal model only.
//!
//! Entry points:
//! - [`ComputedTorqueController`]: inverse-dynamics PD on the nominal model (the default of every
//!   scenario: it works on any arm, the loop is the same double integrator on every joint whatever
//!   the inertia);
//! - [`SerdController`]: joint PD on the simple equivalent robot dynamics made by a disturbance
//!   observer (eq. 10, Fig. 2): `u = M_n·(q̈_r + K_d·ė + K_p·e) + τ̂_d`;
//! - [`inverse_kinematics`]: damped-least-squares position IK for Cartesian references;
//! - [`HybridForceController`]: the hybrid position/force law of Fig. 5 in the on-robot sign
//!   (design.md, step 6): a PI on `f_ref − f̂` along the force-controlled direction gives `δf`,
//!   `δx = −S·C_E·δf`, and the position controller tracks the displaced reference;
//! - [`reaction::Reaction`]: stop, retract or comply once a collision is detected.

pub mod reaction;

use crate::dynamics::{frame_jacobian, inverse_dynamics, Workspace};
use crate::model::Model;
use crate::observer::filter::{FilterOrder, InvalidCutoff};
use crate::observer::DisturbanceObserver;
use nalgebra::{DMatrix, Matrix3, Vector3};

/// Computed torque (inverse-dynamics PD) on the nominal model:
/// `u = M(q)·(q̈_r + K_d·ė + K_p·e) + c(q,q̇) + g(q) + τ_f(q̇)`, one RNEA call (Siciliano et al.,
/// *Robotics: Modelling, Planning and Control*, §8.5.2). With the model right, every joint is the
/// double integrator `ë + K_d ė + K_p e = 0` whatever `M(q)`: one `omega` fits every arm, where a
/// constant diagonal `M_n` (the SERD of Fig. 2) must be tuned to each arm's inertia coupling.
#[derive(Debug, Clone)]
pub struct ComputedTorqueController {
    kp: f64,
    kd: f64,
    ws: Workspace,
    qdd_cmd: Vec<f64>,
    u: Vec<f64>,
}

impl ComputedTorqueController {
    /// A controller for `model` with every joint's error loop at natural frequency `omega`
    /// (rad/s), critically damped: `K_p = ω²`, `K_d = 2ω`.
    pub fn new(model: &Model, omega: f64) -> Self {
        let n = model.dof();
        Self {
            kp: omega * omega,
            kd: 2.0 * omega,
            ws: Workspace::new(model),
            qdd_cmd: vec![0.0; n],
            u: vec![0.0; n],
        }
    }

    /// One control tick on the measured state and the reference; `model` is the nominal model
    /// the controller was made for. Returns the command. Allocates nothing.
    pub fn update(
        &mut self,
        model: &Model,
        q: &[f64],
        qd: &[f64],
        q_ref: &[f64],
        qd_ref: &[f64],
        qdd_ref: &[f64],
    ) -> &[f64] {
        for k in 0..self.u.len() {
            let e = q_ref[k] - q[k];
            let ed = qd_ref[k] - qd[k];
            self.qdd_cmd[k] = qdd_ref[k] + self.kd * ed + self.kp * e;
        }
        inverse_dynamics(model, &mut self.ws, q, qd, &self.qdd_cmd, None, &mut self.u);
        &self.u
    }

    /// The last command.
    pub fn last(&self) -> &[f64] {
        &self.u
    }
}

/// Joint PD + disturbance observer (the paper's Fig. 2).
#[derive(Debug, Clone)]
pub struct SerdController {
    m_n: Vec<f64>,
    kp: f64,
    kd: f64,
    dob: DisturbanceObserver,
    started: bool,
    u: Vec<f64>,
}

impl SerdController {
    /// A controller with nominal inertia `m_n`, the double-integrator loop placed at natural
    /// frequency `omega` (rad/s, critically damped: `K_p = ω²`, `K_d = 2ω`), and a DOB of the
    /// given cutoff and order.
    ///
    /// # Errors
    /// An invalid DOB cutoff.
    pub fn new(
        m_n: &[f64],
        omega: f64,
        dob_cutoff_hz: f64,
        order: FilterOrder,
    ) -> Result<Self, InvalidCutoff> {
        Ok(Self {
            m_n: m_n.to_vec(),
            kp: omega * omega,
            kd: 2.0 * omega,
            dob: DisturbanceObserver::new(m_n, dob_cutoff_hz, order)?,
            started: false,
            u: vec![0.0; m_n.len()],
        })
    }

    /// One control tick: `h` since the last tick (whose command `self.last()` was held), the
    /// measured state and the reference. Returns the new command. Allocates nothing.
    pub fn update(
        &mut self,
        h: f64,
        q: &[f64],
        qd: &[f64],
        q_ref: &[f64],
        qd_ref: &[f64],
        qdd_ref: &[f64],
    ) -> &[f64] {
        if !self.started {
            self.dob.reset(&self.u, qd);
            self.started = true;
        } else {
            let u_prev = std::mem::take(&mut self.u);
            self.dob.update(h, &u_prev, qd);
            self.u = u_prev;
        }
        let tau_d = self.dob.output();
        for k in 0..self.u.len() {
            let e = q_ref[k] - q[k];
            let ed = qd_ref[k] - qd[k];
            self.u[k] = self.m_n[k] * (qdd_ref[k] + self.kd * ed + self.kp * e) + tau_d[k];
        }
        &self.u
    }

    /// The last command.
    pub fn last(&self) -> &[f64] {
        &self.u
    }

    /// The DOB's last disturbance estimate `τ̂_d`.
    pub fn disturbance(&self) -> &[f64] {
        self.dob.output()
    }
}

/// Damped-least-squares inverse kinematics of a frame origin's position: refines `q` (in place,
/// starting from its value) so that the frame reaches `target` (world), at most `iters` Newton
/// steps with damping `lambda` (m). Returns the remaining position error norm.
pub fn inverse_kinematics(
    model: &Model,
    ws: &mut Workspace,
    frame: usize,
    target: &Vector3<f64>,
    q: &mut [f64],
    jac: &mut DMatrix<f64>,
    iters: usize,
    lambda: f64,
) -> f64 {
    let n = model.dof();
    let mut err = f64::INFINITY;
    for _ in 0..iters {
        let pose = frame_jacobian(model, ws, q, frame, jac);
        let e = target - pose.trans;
        err = e.norm();
        if err < 1e-12 {
            break;
        }
        // dq = Jᵀ (J Jᵀ + λ²)⁻¹ e
        let a: Matrix3<f64> =
            Matrix3::from_fn(|r, c| (0..n).map(|k| jac[(r, k)] * jac[(c, k)]).sum::<f64>())
                + Matrix3::identity() * (lambda * lambda);
        let Some(ch) = a.cholesky() else { break };
        let y = ch.solve(&e);
        for k in 0..n {
            q[k] += (0..3).map(|r| jac[(r, k)] * y[r]).sum::<f64>();
        }
    }
    err
}

/// Velocity-level IK: `q̇ = Jᵀ(JJᵀ + λ²)⁻¹ ẋ` with the Jacobian already in `jac`.
pub fn ik_velocity(jac: &DMatrix<f64>, xd: &Vector3<f64>, lambda: f64, qd: &mut [f64]) {
    let n = jac.ncols();
    let a: Matrix3<f64> =
        Matrix3::from_fn(|r, c| (0..n).map(|k| jac[(r, k)] * jac[(c, k)]).sum::<f64>())
            + Matrix3::identity() * (lambda * lambda);
    let y = a
        .cholesky()
        .map(|c| c.solve(xd))
        .unwrap_or_else(Vector3::zeros);
    for k in 0..n {
        qd[k] = (0..3).map(|r| jac[(r, k)] * y[r]).sum::<f64>();
    }
}

/// The hybrid position/force controller's force loop (Fig. 5, on-robot sign): along the
/// force-controlled unit direction `n` (a wall's outward normal), `δf = K_P·e + K_I·∫e` with
/// `e = f_ref − f̂·n`, and the Cartesian displacement `δx = −n·δf/k` (`C_E = 1/k` the
/// environment's compliance along `n`: pressing deeper raises the force on the robot along +n).
#[derive(Debug, Clone)]
pub struct HybridForceController {
    /// Force-controlled direction (unit, world).
    pub normal: Vector3<f64>,
    /// Environment stiffness along it, N/m (eq. 22's `K_E`).
    pub stiffness: f64,
    /// Proportional gain (dimensionless: N of δf per N of error).
    pub kp: f64,
    /// Integral gain (1/s).
    pub ki: f64,
    integral: f64,
}

impl HybridForceController {
    /// A force loop along `normal` against an environment of stiffness `stiffness`.
    pub fn new(normal: Vector3<f64>, stiffness: f64, kp: f64, ki: f64) -> Self {
        Self {
            normal: normal.normalize(),
            stiffness,
            kp,
            ki,
            integral: 0.0,
        }
    }

    /// One tick: the force reference along `n` (N, on-robot sign) and the estimated force (world,
    /// on the robot). Returns the displacement `δx` to add to the position reference.
    pub fn update(&mut self, h: f64, f_ref: f64, f_hat: &Vector3<f64>) -> Vector3<f64> {
        let e = f_ref - f_hat.dot(&self.normal);
        self.integral += e * h;
        let df = self.kp * e + self.ki * self.integral;
        -self.normal * (df / self.stiffness)
    }

    /// Clears the integral (e.g. before first contact).
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }
}
