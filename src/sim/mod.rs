//! The simulated "true" plant: forward dynamics (ABA) integrated by RK4 at a step finer than the
//! control tick, with external force profiles and environment contact (parry), and a sensor
//! model. This is the only module that knows the truth; observers and controllers never see it.
//!
//! Entry points: [`Simulator::new`], [`Simulator::advance`] (one control tick, torque held),
//! [`Sensor::measure`], [`ForceProfile`].

pub mod contact;
pub mod obstacle;

use crate::dynamics::{
    forward_dynamics, forward_kinematics, frame_jacobian, frame_velocity, kinetic_energy,
    potential_energy, Workspace,
};
use crate::model::Model;
use crate::spatial::Force;
use contact::{ContactReport, Environment, ToolShape};
use nalgebra::{DMatrix, DVector, Vector3};
use obstacle::Obstacles;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// A force applied over a time window: `f(t) = offset + amplitude ⊙ sin(ω t + φ)` (world axes,
/// acting on the robot), zero outside `[start, end)`; at the simulator's frame origin, or with
/// `link` at `point` (link frame, m) on that link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceProfile {
    /// Start time (s).
    pub start: f64,
    /// End time (s).
    pub end: f64,
    /// Constant part (N).
    #[serde(default)]
    pub offset: [f64; 3],
    /// Amplitude of the sine per axis (N).
    #[serde(default)]
    pub amplitude: [f64; 3],
    /// Angular frequency (rad/s).
    #[serde(default)]
    pub omega: f64,
    /// Phase (rad).
    #[serde(default)]
    pub phase: f64,
    /// The URDF link the force acts on (absent: the scenario's frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<String>,
    /// Point of application in that link's frame (m).
    #[serde(default)]
    pub point: [f64; 3],
}

impl ForceProfile {
    /// The force at time `t`.
    pub fn at(&self, t: f64) -> Vector3<f64> {
        if t < self.start || t >= self.end {
            return Vector3::zeros();
        }
        let s = (self.omega * t + self.phase).sin();
        Vector3::new(
            self.offset[0] + self.amplitude[0] * s,
            self.offset[1] + self.amplitude[1] * s,
            self.offset[2] + self.amplitude[2] * s,
        )
    }
}

/// What the plant did over one control tick, at its end.
#[derive(Clone, Debug, Default)]
pub struct StepReport {
    /// True external torque at the end of the tick (N m), `Jᵀ·f` at the point of application.
    pub tau_ext: DVector<f64>,
    /// True external force at the simulator's frame (world, on the robot): the environment's
    /// contact there, the force profiles acting at that frame (no `link`, or the frame's own) and
    /// obstacle contacts on the frame's link: what `f_hat` estimates (`f_true.*` of
    /// `timeseries.csv`). Forces elsewhere on the arm are in `tau_ext` and `truth` only.
    pub force: Vector3<f64>,
    /// The contact at the end of the tick.
    pub contact: ContactReport,
    /// The plant's contact truth: the frame (URDF link) of the acting force, the world point it
    /// acts at and the force (world, on the robot); `None` when no force acts. Of several
    /// (environment at the tool, profiles, obstacles on any link) the largest force.
    pub truth: Option<ContactTruth>,
}

/// Where the plant's external force acts (the simulator's truth, for scoring estimates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactTruth {
    /// Frame index of the link touched.
    pub frame: usize,
    /// Point of application, world (m).
    pub point: Vector3<f64>,
    /// Force on the robot there, world (N).
    pub force: Vector3<f64>,
}

/// A force profile resolved onto the model: the frame of its link and the point in that frame.
#[derive(Clone, Debug)]
struct ActiveProfile {
    profile: ForceProfile,
    frame: usize,
    point: Vector3<f64>,
}

/// The plant. Owns the true model and its state.
#[derive(Debug)]
pub struct Simulator {
    model: Model,
    ws: Workspace,
    /// Time (s).
    pub t: f64,
    /// Joint positions.
    pub q: DVector<f64>,
    /// Joint velocities.
    pub qd: DVector<f64>,
    /// Integration step (s).
    pub dt: f64,
    frame: usize,
    profiles: Vec<ActiveProfile>,
    env: Option<(Environment, ToolShape)>,
    obstacles: Option<Obstacles>,
    k: [DVector<f64>; 4],
    kq: [DVector<f64>; 4],
    qs: DVector<f64>,
    qds: DVector<f64>,
    qdd: DVector<f64>,
    f_ext: Vec<Force>,
    jac: DMatrix<f64>,
    jac_point: DMatrix<f64>,
    report: StepReport,
}

impl Simulator {
    /// A plant of the true `model` starting at `(q0, qd0)`, integrated with step `dt`, with an
    /// optional force profile and environment acting at frame `frame` (a profile naming a `link`
    /// the model does not have acts at `frame`: resolve links with [`Simulator::add_profile`],
    /// which says so).
    pub fn new(
        model: Model,
        q0: &[f64],
        qd0: &[f64],
        dt: f64,
        frame: usize,
        profile: Option<ForceProfile>,
        env: Option<(Environment, ToolShape)>,
    ) -> Self {
        let n = model.dof();
        let nb = model.nbodies();
        let z = DVector::zeros(n);
        let ws = Workspace::new(&model);
        let mut s = Self {
            ws,
            t: 0.0,
            q: DVector::from_column_slice(q0),
            qd: DVector::from_column_slice(qd0),
            dt,
            frame,
            profiles: Vec::new(),
            env,
            obstacles: None,
            k: [z.clone(), z.clone(), z.clone(), z.clone()],
            kq: [z.clone(), z.clone(), z.clone(), z.clone()],
            qs: z.clone(),
            qds: z.clone(),
            qdd: z.clone(),
            f_ext: vec![Force::ZERO; nb],
            jac: DMatrix::zeros(6, n),
            jac_point: DMatrix::zeros(6, n),
            report: StepReport {
                tau_ext: z,
                force: Vector3::zeros(),
                contact: ContactReport::default(),
                truth: None,
            },
            model,
        };
        if let Some(p) = profile {
            let frame = p
                .link
                .as_deref()
                .and_then(|l| s.model.frame_id(l).ok())
                .unwrap_or(frame);
            s.profiles.push(ActiveProfile {
                point: Vector3::from(p.point),
                profile: p,
                frame,
            });
        }
        s.external(0.0, true);
        s
    }

    /// Adds a force profile (on its `link`, or at the simulator's frame).
    ///
    /// # Errors
    /// A `link` the model does not have.
    pub fn add_profile(&mut self, p: ForceProfile) -> Result<(), crate::error::UnknownName> {
        let frame = match &p.link {
            Some(l) => self.model.frame_id(l)?,
            None => self.frame,
        };
        self.profiles.push(ActiveProfile {
            point: Vector3::from(p.point),
            profile: p,
            frame,
        });
        let t = self.t;
        self.external(t, true);
        Ok(())
    }

    /// Sets the obstacles that collide with every link (replacing any set before).
    pub fn set_obstacles(&mut self, obstacles: Obstacles) {
        self.obstacles = Some(obstacles);
        let t = self.t;
        self.external(t, true);
    }

    /// The obstacles' contacts at the end of the last tick (empty without obstacles).
    pub fn obstacle_contacts(&self) -> &[obstacle::ObstacleContact] {
        self.obstacles.as_ref().map_or(&[], |o| o.contacts())
    }

    /// The smallest distance between the links and the obstacles now (m, negative when they
    /// overlap); `None` without obstacles.
    pub fn obstacle_distance(&mut self) -> Option<f64> {
        let obs = self.obstacles.as_mut()?;
        crate::dynamics::forward_kinematics(&self.model, &mut self.ws, self.q.as_slice());
        obs.distance(&self.ws)
    }

    /// The true model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Computes the external wrench at time `t` for the state in `qs`, `qds` into `f_ext`
    /// (the frame's body, at its origin, in its axes); with `record`, fills the report.
    fn external(&mut self, t: f64, record: bool) {
        let (q, qd) = if record {
            (&self.q, &self.qd)
        } else {
            (&self.qs, &self.qds)
        };
        self.f_ext.iter_mut().for_each(|f| *f = Force::ZERO);
        let pose = frame_jacobian(
            &self.model,
            &mut self.ws,
            q.as_slice(),
            self.frame,
            &mut self.jac,
        );
        if self.obstacles.is_some() || !self.profiles.is_empty() || self.env.is_some() {
            // the body poses of this state, which the obstacles, the force profiles and the
            // tool's wrench read (the frame Jacobian does not update them)
            forward_kinematics(&self.model, &mut self.ws, q.as_slice());
        }
        let mut contact = ContactReport::default();
        let mut tool_force = Vector3::zeros();
        if let Some((env, tool)) = &self.env {
            let vel = frame_velocity(
                &self.model,
                &mut self.ws,
                q.as_slice(),
                qd.as_slice(),
                self.frame,
            );
            contact = env.contact_force(tool, &pose.rot, &pose.trans, &vel.lin);
            tool_force += contact.force;
        }
        if record {
            self.report.tau_ext.fill(0.0);
            self.report.truth = None;
        }
        if let Some(obs) = self.obstacles.as_mut() {
            // body poses of this state are in `ws` (the forward kinematics above)
            obs.apply(
                &self.model,
                &mut self.ws,
                q.as_slice(),
                qd.as_slice(),
                &mut self.f_ext,
            );
        }
        let mut total = tool_force;
        let mut truth: Option<ContactTruth> = None;
        if contact.in_contact {
            truth = Some(ContactTruth {
                frame: self.frame,
                point: contact.point,
                force: contact.force,
            });
        }
        // profiles: each at its link's point (kinematics of this state are in `ws` from the
        // forward kinematics above)
        for ap in &self.profiles {
            let f = ap.profile.at(t);
            if f == Vector3::zeros() {
                continue;
            }
            if ap.frame == self.frame {
                total += f;
            }
            let fr = &self.model.frames[ap.frame];
            let Some(b) = fr.body else {
                continue; // a link welded to the world: the force does not move the robot
            };
            let world = *self.ws.world_from_body(b);
            // the point in body axes about the body origin, then the wrench there
            let p_body = fr.placement.rot * ap.point + fr.placement.trans;
            let f_body = world.rot.transpose() * f;
            let w = Force::new(f_body, p_body.cross(&f_body));
            self.f_ext[b] = Force::new(self.f_ext[b].lin + w.lin, self.f_ext[b].ang + w.ang);
            if record {
                let p_world = world.rot * p_body + world.trans;
                if truth.is_none_or(|tr| tr.force.norm() < f.norm()) {
                    truth = Some(ContactTruth {
                        frame: ap.frame,
                        point: p_world,
                        force: f,
                    });
                }
                // τ_ext = J_vᵀ f + J_ωᵀ (r × f), r from the link frame origin to the point
                let link_pose = frame_jacobian(
                    &self.model,
                    &mut self.ws,
                    q.as_slice(),
                    ap.frame,
                    &mut self.jac_point,
                );
                let m = (p_world - link_pose.trans).cross(&f);
                for k in 0..self.model.dof() {
                    self.report.tau_ext[k] += (0..3)
                        .map(|r| self.jac_point[(r, k)] * f[r] + self.jac_point[(r + 3, k)] * m[r])
                        .sum::<f64>();
                }
            }
        }
        let fr = &self.model.frames[self.frame];
        if let (Some(b), true) = (fr.body, tool_force != Vector3::zeros()) {
            // the environment's force acts at the frame origin: wrench about the body origin,
            // body axes
            let rot = self.ws.world_from_body(b).rot;
            let f_body = rot.transpose() * tool_force;
            let w = Force::new(f_body, fr.placement.trans.cross(&f_body));
            self.f_ext[b] = Force::new(self.f_ext[b].lin + w.lin, self.f_ext[b].ang + w.ang);
        }
        if let (true, Some(obs)) = (record, self.obstacles.as_ref()) {
            for c in obs.contacts() {
                if c.frame == self.frame {
                    total += c.force;
                }
                if truth.is_none_or(|tr| tr.force.norm() < c.force.norm()) {
                    truth = Some(ContactTruth {
                        frame: c.frame,
                        point: c.point,
                        force: c.force,
                    });
                }
                // τ_ext = J_vᵀ f + J_ωᵀ (r × f) at the body's own frame
                let pose = frame_jacobian(
                    &self.model,
                    &mut self.ws,
                    q.as_slice(),
                    c.body_frame,
                    &mut self.jac_point,
                );
                let m = (c.point - pose.trans).cross(&c.force);
                for k in 0..self.model.dof() {
                    self.report.tau_ext[k] += (0..3)
                        .map(|r| {
                            self.jac_point[(r, k)] * c.force[r] + self.jac_point[(r + 3, k)] * m[r]
                        })
                        .sum::<f64>();
                }
            }
        }
        if record {
            let n = self.model.dof();
            for k in 0..n {
                self.report.tau_ext[k] += (0..3)
                    .map(|r| self.jac[(r, k)] * tool_force[r])
                    .sum::<f64>();
            }
            self.report.force = total;
            self.report.contact = contact;
            self.report.truth = truth;
        }
    }

    fn derivative(&mut self, t: f64, tau: &[f64], stage: usize) {
        self.external(t, false);
        forward_dynamics(
            &self.model,
            &mut self.ws,
            self.qs.as_slice(),
            self.qds.as_slice(),
            tau,
            Some(&self.f_ext),
            self.qdd.as_mut_slice(),
        );
        self.kq[stage].copy_from(&self.qds);
        self.k[stage].copy_from(&self.qdd);
    }

    /// Advances by `duration` with the torque `tau` held (RK4 substeps of at most `dt`).
    /// Returns the report at the end. Allocates nothing.
    pub fn advance(&mut self, tau: &[f64], duration: f64) -> &StepReport {
        let steps = (duration / self.dt).round().max(1.0) as usize;
        let h = duration / steps as f64;
        let t_end = self.t + duration;
        for _ in 0..steps {
            let t0 = self.t;
            self.qs.copy_from(&self.q);
            self.qds.copy_from(&self.qd);
            self.derivative(t0, tau, 0);
            for (stage, (c, tc)) in [(0.5, 0.5), (0.5, 0.5), (1.0, 1.0)].iter().enumerate() {
                self.qs.copy_from(&self.q);
                self.qs.axpy(h * c, &self.kq[stage], 1.0);
                self.qds.copy_from(&self.qd);
                self.qds.axpy(h * c, &self.k[stage], 1.0);
                self.derivative(t0 + h * tc, tau, stage + 1);
            }
            for s in 0..4 {
                let w = h / 6.0 * if s == 1 || s == 2 { 2.0 } else { 1.0 };
                self.q.axpy(w, &self.kq[s], 1.0);
                self.qd.axpy(w, &self.k[s], 1.0);
            }
            self.t = t0 + h;
        }
        // land exactly on the tick (no drift of the sum of substeps), so that profiles starting
        // on a tick start on it
        self.t = t_end;
        self.external(self.t, true);
        &self.report
    }

    /// Total mechanical energy `T + V` of the true plant (J).
    pub fn energy(&mut self) -> f64 {
        kinetic_energy(
            &self.model,
            &mut self.ws,
            self.q.as_slice(),
            self.qd.as_slice(),
        ) + potential_energy(&self.model, &mut self.ws, self.q.as_slice())
    }

    /// Kinetic energy of the true plant (J).
    pub fn kinetic(&mut self) -> f64 {
        kinetic_energy(
            &self.model,
            &mut self.ws,
            self.q.as_slice(),
            self.qd.as_slice(),
        )
    }

    /// The last report.
    pub fn report(&self) -> &StepReport {
        &self.report
    }
}

/// The fastest rates the plant's RK4 integrates at a configuration, and the step they allow.
#[derive(Clone, Debug, PartialEq)]
pub struct StepLimit {
    /// Largest step (s) keeping `h·rate ≤ 1` for every rate below (RK4 is stable to
    /// `h·λ ≈ 2.8` on the real and imaginary axes: a factor ~2.8 of margin for the configuration
    /// dependence of `M(q)`).
    pub max_step: f64,
    /// What sets it: `"joint friction"` or `"contact stiffness"`/`"contact damping"`.
    pub cause: &'static str,
}

/// The step the plant's stiff parts allow at `q`: joint friction (viscous `f_v` plus the smoothed
/// Coulomb slope `f_c/ε`, a damping rate `λ_max(D^½ M⁻¹ D^½)`), a penalty contact of
/// stiffness `k` and damping `d` at `frame`, and the stiffest of the `obstacles` at every link
/// shape (rates `√(k/m)` and `d/m`, `1/m = λ_max(J M⁻¹ Jᵀ)` the lightest effective mass of the
/// frame's origin, or of the centre of each link shape's bounding sphere).
pub fn stable_step(
    model: &Model,
    q: &[f64],
    frame: usize,
    contact: Option<(f64, f64)>,
    obstacles: Option<&Obstacles>,
) -> StepLimit {
    let n = model.dof();
    let mut ws = Workspace::new(model);
    let mut m = DMatrix::zeros(n, n);
    crate::dynamics::mass_matrix(model, &mut ws, q, &mut m);
    let Some(minv) = m.clone().cholesky().map(|c| c.inverse()) else {
        return StepLimit {
            max_step: f64::INFINITY,
            cause: "joint friction",
        };
    };
    let mut best = StepLimit {
        max_step: f64::INFINITY,
        cause: "joint friction",
    };
    if model.friction {
        let d: Vec<f64> = model
            .coords
            .iter()
            .map(|c| {
                (c.viscous + c.coulomb / model.coulomb_smoothing)
                    .max(0.0)
                    .sqrt()
            })
            .collect();
        let a = DMatrix::from_fn(n, n, |r, c| d[r] * minv[(r, c)] * d[c]);
        let rate = a.symmetric_eigenvalues().max();
        if rate > 0.0 {
            best.max_step = 2.0 / rate;
        }
    }
    let mut jac = DMatrix::zeros(6, n);
    // the lightest effective mass's inverse at `offset` (world axes) from `frame`'s origin
    let mut inv_mass = |frame: usize, offset: &Vector3<f64>| {
        frame_jacobian(model, &mut ws, q, frame, &mut jac);
        // J_p = J_v − [offset]× J_ω
        let jv = DMatrix::from_fn(3, n, |r, c| {
            let w = Vector3::new(jac[(3, c)], jac[(4, c)], jac[(5, c)]);
            jac[(r, c)] + w.cross(offset)[r]
        });
        (&jv * &minv * jv.transpose()).symmetric_eigenvalues().max()
    };
    let consider = |k: f64, damping: f64, inv_mass: f64, best: &mut StepLimit| {
        for (rate, cause) in [
            ((k * inv_mass).sqrt() / 2.0, "contact stiffness"),
            (damping * inv_mass / 2.0, "contact damping"),
        ] {
            if rate > 0.0 && 1.0 / rate < best.max_step {
                *best = StepLimit {
                    max_step: 1.0 / rate,
                    cause,
                };
            }
        }
    };
    if let Some((k, damping)) = contact {
        let im = inv_mass(frame, &Vector3::zeros());
        consider(k, damping, im, &mut best);
    }
    if let Some((obs, (k, damping))) = obstacles.and_then(|o| o.stiffest().map(|s| (o, s))) {
        let mut fk = Workspace::new(model);
        crate::dynamics::forward_kinematics(model, &mut fk, q);
        for (body, body_frame, centre) in obs.probe_points() {
            let offset = fk.world_from_body(body).rot * centre;
            let im = inv_mass(body_frame, &offset);
            consider(k, damping, im, &mut best);
        }
    }
    best
}

/// Encoder quantisation and velocity noise, seeded.
#[derive(Debug)]
pub struct Sensor {
    /// Encoder counts per revolution (0 = ideal).
    pub counts_per_rev: f64,
    /// Standard deviation of the measured-velocity noise (rad/s).
    pub velocity_noise: f64,
    /// Standard deviation of position noise (rad), on top of quantisation.
    pub position_noise: f64,
    rng: StdRng,
}

impl Sensor {
    /// A sensor model with a seed.
    pub fn new(counts_per_rev: f64, velocity_noise: f64, position_noise: f64, seed: u64) -> Self {
        Self {
            counts_per_rev,
            velocity_noise,
            position_noise,
            rng: StdRng::seed_from_u64(seed),
        }
    }

    /// The measured `(q, q̇)` of a true state.
    pub fn measure(&mut self, q: &[f64], qd: &[f64], q_out: &mut [f64], qd_out: &mut [f64]) {
        let res = if self.counts_per_rev > 0.0 {
            std::f64::consts::TAU / self.counts_per_rev
        } else {
            0.0
        };
        for k in 0..q.len() {
            let mut v = q[k];
            if self.position_noise > 0.0 {
                v += Normal::new(0.0, self.position_noise)
                    .map(|d| d.sample(&mut self.rng))
                    .unwrap_or(0.0);
            }
            if res > 0.0 {
                v = (v / res).round() * res;
            }
            q_out[k] = v;
            let mut w = qd[k];
            if self.velocity_noise > 0.0 {
                w += Normal::new(0.0, self.velocity_noise)
                    .map(|d| d.sample(&mut self.rng))
                    .unwrap_or(0.0);
            }
            qd_out[k] = w;
        }
    }
}
