//! Runs a scenario: plant, sensor, controller and estimator wired tick by tick (the only place
//! where truth and estimates meet), handing each tick to a [`Recorder`] as it is made (memory
//! does not grow with the run's duration).

use super::collision::CollisionHandling;
use super::{ControllerKind, Scenario, ScenarioError};
use crate::control::{
    ik_velocity, inverse_kinematics, ComputedTorqueController, HybridForceController,
    SerdController,
};
use crate::dynamics::params::{build_param_map, ParamMap};
use crate::dynamics::{frame_jacobian, mass_matrix, Workspace};
use crate::model::{FrictionTerm, Model};
use crate::observer::filter::FilterOrder;
use crate::observer::{Estimator, EstimatorConfig};
use crate::sim::contact::{ContactParams, Environment, ToolShape};
use crate::sim::obstacle::Obstacles;
use crate::sim::{Sensor, Simulator};
use nalgebra::{DMatrix, Vector3};

pub use super::trace::{ContactTruthRow, Recorder, RunInfo, Tick, Trace};

fn invalid(sc: &Scenario, field: &str, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        path: sc.name.clone(),
        field: field.into(),
        reason: reason.into(),
    }
}

/// The true plant's model: the URDF (with its friction) and the scenario's overrides.
fn plant_model(sc: &Scenario, nominal: &Model) -> Result<Model, ScenarioError> {
    let m = nominal.with_friction(true);
    let mut pi = m.params();
    for (link, mass) in &sc.plant.masses {
        let b = m
            .bodies
            .iter()
            .position(|b| &b.name == link)
            .ok_or_else(|| {
                invalid(
                    sc,
                    &format!("plant.masses.{link}"),
                    "no moving body of that name",
                )
            })?;
        let m0 = m.bodies[b].inertia.mass;
        if !(m0 > 0.0 && *mass > 0.0) {
            return Err(invalid(
                sc,
                &format!("plant.masses.{link}"),
                "masses must be positive",
            ));
        }
        for slot in m.layout().body(b) {
            pi[slot] *= mass / m0;
        }
    }
    let layout = m.layout();
    for k in 0..m.dof() {
        for (term, add) in [
            (FrictionTerm::Viscous, sc.plant.viscous),
            (FrictionTerm::Coulomb, sc.plant.coulomb),
        ] {
            if let Some(slot) = layout.friction(k, term) {
                pi[slot] += add;
            }
        }
    }
    Ok(m.with_params(&pi))
}

/// Runs the scenario keeping every tick in memory (a [`Trace`]); `progress` is called with the
/// fraction done.
///
/// # Errors
/// As [`record`].
pub fn run(sc: &Scenario, progress: impl FnMut(f64)) -> Result<Trace, ScenarioError> {
    let mut tr = Trace::default();
    tr.info = record(sc, &mut tr, progress)?;
    Ok(tr)
}

/// Runs the scenario, handing each tick to `rec` as it is made; returns what the run was.
/// `progress` is called with the fraction done.
///
/// # Errors
/// A URDF or setting that does not work, naming it; a diverging plant
/// ([`ScenarioError::Diverged`]); what `rec` refuses.
pub fn record(
    sc: &Scenario,
    rec: &mut impl Recorder,
    mut progress: impl FnMut(f64),
) -> Result<RunInfo, ScenarioError> {
    let start_wall = std::time::Instant::now();
    let nominal = sc.load_model()?;
    if nominal.dof() == 0 {
        return Err(invalid(
            sc,
            "robot.urdf",
            format!(
                "{}: the robot has no moving joint: nothing to simulate",
                nominal.file
            ),
        ));
    }
    if let Some(j) = nominal.massless_joint() {
        return Err(invalid(
            sc,
            "robot.urdf",
            format!(
                "{}: joint '{j}' moves no mass (its subtree has no inertia about its axis): the mass matrix is singular and forward dynamics cannot simulate it (`--lock {j}=VALUE` or give its links an <inertial>)",
                nominal.file
            ),
        ));
    }
    let mut warnings = nominal.warnings.clone();
    if sc.controller.kind == ControllerKind::ComputedTorque
        && (sc.controller.dob_cutoff_hz.is_some() || sc.controller.dob_order.is_some())
    {
        warnings.push(format!(
            "{}: controller.dob_cutoff_hz and dob_order apply to controller.kind = \"dob\" only: the default computed-torque controller ignores them",
            sc.name
        ));
    }
    let n = nominal.dof();
    let truth = plant_model(sc, &nominal)?;
    let frame = match &sc.robot.frame {
        Some(f) => nominal
            .frame_id(f)
            .map_err(|e| invalid(sc, "robot.frame", e.to_string()))?,
        None => nominal.default_frame(),
    };
    let mut est_cfg = sc.estimator.clone();
    est_cfg.frame = Some(nominal.frames[frame].name.clone());
    let mut estimator =
        Estimator::new(&nominal, &est_cfg).map_err(|e| invalid(sc, "estimator", e.to_string()))?;
    let dt = sc.sim.control_dt;
    let steps = (sc.sim.duration / dt).round() as usize;

    // references
    let mut ws = Workspace::new(&nominal);
    let mut jac = DMatrix::zeros(6, n);
    let mut q_ref = vec![0.0; n];
    let mut qd_ref = vec![0.0; n];
    let qdd_ref_zero = vec![0.0; n];
    let mut qdd_ref = vec![0.0; n];
    let samples = trajectory_file(sc, &nominal)?;
    let joint_ref = |t: f64, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]| {
        if let Some(s) = &samples {
            s.eval(t, q, qd, qdd);
        } else if let Some(tr) = &sc.trajectory {
            for k in 0..n.min(tr.amplitude.len()) {
                let (s, c) = (tr.omega[k] * t + tr.phase[k]).sin_cos();
                q[k] = tr.offset[k] + tr.amplitude[k] * s;
                qd[k] = tr.amplitude[k] * tr.omega[k] * c;
                qdd[k] = -tr.amplitude[k] * tr.omega[k] * tr.omega[k] * s;
            }
        }
    };
    if samples.is_none() {
        check_trajectory(sc, &nominal)?;
    }
    let hybrid = sc.hybrid.as_ref();
    let path = |t: f64| -> (Vector3<f64>, Vector3<f64>) {
        let h = hybrid.expect("hybrid task");
        let tan = Vector3::from(h.tangent).normalize();
        let s = h.amplitude * (1.0 - (h.omega * t).cos());
        let sd = h.amplitude * h.omega * (h.omega * t).sin();
        (Vector3::from(h.start) + tan * s, tan * sd)
    };
    // initial state
    let (q0, qd0) = if let Some(h) = hybrid {
        let mut q = sc
            .trajectory
            .as_ref()
            .map(|t| t.offset.clone())
            .unwrap_or_else(|| vec![0.3; n]);
        let err = inverse_kinematics(
            &nominal,
            &mut ws,
            frame,
            &Vector3::from(h.start),
            &mut q,
            &mut jac,
            200,
            1e-3,
        );
        if err > 1e-6 {
            return Err(invalid(
                sc,
                "hybrid.start",
                format!("unreachable: IK stops {err:.3e} m away"),
            ));
        }
        (q, vec![0.0; n])
    } else {
        joint_ref(0.0, &mut q_ref, &mut qd_ref, &mut qdd_ref);
        (q_ref.clone(), qd_ref.clone())
    };
    q_ref.copy_from_slice(&q0);

    let env = match &sc.contact {
        None => None,
        Some(c) => {
            let params = ContactParams {
                stiffness: c.stiffness,
                damping: c.damping,
                friction: c.friction,
                friction_smoothing: 1e-3,
            };
            let env = Environment::new(&c.shapes, params)
                .map_err(|e| invalid(sc, "contact", e.to_string()))?;
            let tool = if c.tool_radius > 0.0 {
                ToolShape::Ball {
                    radius: c.tool_radius,
                }
            } else {
                ToolShape::Point
            };
            Some((env, tool))
        }
    };
    let obstacles = if sc.obstacles.is_empty() {
        None
    } else {
        Some(
            Obstacles::new(
                &truth,
                &sc.obstacles,
                crate::geometry::PackagePaths::from_env(Vec::new()),
            )
            .map_err(|e| invalid(sc, "obstacles", e.to_string()))?,
        )
    };
    let sim_dt = integration_step(sc, &truth, &q0, frame, obstacles.as_ref(), &mut warnings)?;
    for (i, p) in sc.force.iter().chain(&sc.forces).enumerate() {
        if let Some(l) = &p.link {
            let key = if sc.force.is_some() && i == 0 {
                "force.link".to_string()
            } else {
                format!("forces[{}].link", i - usize::from(sc.force.is_some()))
            };
            nominal
                .frame_id(l)
                .map_err(|e| invalid(sc, &key, e.to_string()))?;
        }
        if !(p.start.is_finite()
            && p.end.is_finite()
            && p.omega.is_finite()
            && p.phase.is_finite()
            && p.offset
                .iter()
                .chain(&p.amplitude)
                .chain(&p.point)
                .all(|x| x.is_finite()))
        {
            return Err(invalid(
                sc,
                "force",
                "every number of a force profile must be finite",
            ));
        }
    }
    let mut sim = Simulator::new(
        truth.clone(),
        &q0,
        &qd0,
        sim_dt,
        frame,
        sc.force.clone(),
        env,
    );
    for p in &sc.forces {
        sim.add_profile(p.clone())
            .map_err(|e| invalid(sc, "forces", e.to_string()))?;
    }
    if let Some(o) = obstacles {
        sim.set_obstacles(o);
    }
    let mut sensor = Sensor::new(
        sc.sensor.encoder_counts,
        sc.sensor.velocity_noise,
        sc.sensor.position_noise,
        sc.sensor.seed,
    );

    let mut ctrl = JointController::new(sc, &nominal, &q0, &mut ws)?;
    let mut handling = CollisionHandling::new(sc, &nominal)?;
    let mut force_loop = hybrid
        .map(|h| HybridForceController::new(Vector3::from(h.normal), h.stiffness, h.kp, h.ki));

    // parameter truth for the summary
    let names = estimator.param_names().to_vec();
    let (param_true, param_initial) = true_params(&nominal, &truth, &est_cfg, &names)?;

    let mut info = RunInfo {
        name: sc.name.clone(),
        joints: nominal.coord_names(),
        param_names: names.clone(),
        param_true,
        param_initial,
        dt,
        ticks: steps + 1,
        normal: hybrid.map(|h| {
            let v = Vector3::from(h.normal).normalize();
            [v.x, v.y, v.z]
        }),
        force_window: sc
            .force
            .iter()
            .chain(&sc.forces)
            // the force metrics compare with the estimate at the frame: profiles elsewhere on
            // the arm are scored by their τ_ext and the contact truth columns instead
            .filter(|f| {
                f.link
                    .as_deref()
                    .is_none_or(|l| l == nominal.frames[frame].name)
            })
            .map(|f| [f.start, f.end.min(sc.sim.duration)])
            .reduce(|a, b| [a[0].min(b[0]), a[1].max(b[1])]),
        frame_names: nominal.frames.iter().map(|f| f.name.clone()).collect(),
        body_names: nominal.bodies().iter().map(|b| b.name.clone()).collect(),
        has_pipeline: handling.is_some(),
        arm: handling
            .as_ref()
            .map(|h| (nominal.clone(), h.surfaces().to_vec())),
        has_obstacles: !sc.obstacles.is_empty(),
        reaction_kind: sc
            .reaction
            .as_ref()
            .map_or("none", |r| r.kind.name())
            .to_string(),
        estimator_config: est_cfg.clone(),
        warnings,
        ..Default::default()
    };
    rec.start(&info)?;
    let mut q_m = vec![0.0; n];
    let mut u = vec![0.0; n];
    let mut qd_m = vec![0.0; n];
    let mut f_hat_prev = Vector3::zeros();
    let mut truth_ws = Workspace::new(&truth);
    let rank = structural_rank(&truth, frame);
    let mut jac_true = DMatrix::zeros(6, n);
    for k in 0..=steps {
        let t = k as f64 * dt;
        sensor.measure(sim.q.as_slice(), sim.qd.as_slice(), &mut q_m, &mut qd_m);
        let mut f_ref_vec = None;
        let mut path_pt = Vector3::zeros();
        if let (Some(h), Some(fl)) = (hybrid, force_loop.as_mut()) {
            let f_ref = h
                .force_steps
                .iter()
                .rev()
                .find(|s| s[0] <= t)
                .map(|s| s[1])
                .unwrap_or(0.0);
            let (p, v) = path(t);
            path_pt = p;
            let dx = if t >= h.force_steps[0][0] {
                fl.update(dt, f_ref, &f_hat_prev)
            } else {
                Vector3::zeros()
            };
            let target = p + dx;
            inverse_kinematics(
                &nominal, &mut ws, frame, &target, &mut q_ref, &mut jac, 3, 1e-3,
            );
            ik_velocity(&jac, &v, 1e-3, &mut qd_ref);
            qdd_ref.copy_from_slice(&qdd_ref_zero);
            let nrm = fl.normal * f_ref;
            f_ref_vec = Some([nrm.x, nrm.y, nrm.z]);
        } else {
            joint_ref(t, &mut q_ref, &mut qd_ref, &mut qdd_ref);
        }
        // the reaction, once triggered: a stop or retract reference, or the complying command
        let mut complying = false;
        if let Some(h) = handling.as_mut() {
            h.reaction()
                .reference(t, &mut q_ref, &mut qd_ref, &mut qdd_ref);
            if let Some(g) = h.reaction().command(&nominal, &q_m) {
                u.copy_from_slice(g);
                q_ref.copy_from_slice(&q_m);
                complying = true;
            }
        }
        if let Some(fault) =
            tracking_fault(sc, &nominal, t, sim.q.as_slice(), sim.qd.as_slice(), &q_ref)
        {
            return Err(fault);
        }
        if !complying {
            u.copy_from_slice(ctrl.update(&nominal, dt, &q_m, &qd_m, &q_ref, &qd_ref, &qdd_ref));
        }
        let e = estimator
            .step(t, &q_m, Some(&qd_m), &u)
            .map_err(|e| invalid(sc, "estimator", e.to_string()))?;
        let collision = handling
            .as_mut()
            .map(|h| h.step(&nominal, t, &q_m, &qd_m, e.tau_ext.as_slice()));
        f_hat_prev = Vector3::new(e.wrench[0], e.wrench[1], e.wrench[2]);
        let pose = frame_jacobian(
            &truth,
            &mut truth_ws,
            sim.q.as_slice(),
            frame,
            &mut jac_true,
        );
        let energy = (k % 10 == 0).then(|| sim.energy());
        let rep = sim.report();
        rec.record(&Tick {
            k,
            t,
            q: sim.q.as_slice(),
            q_meas: &q_m,
            dq_meas: &qd_m,
            q_ref: &q_ref,
            tau: &u,
            tau_d_hat: e.tau_d_hat.as_slice(),
            tau_d_model: e.tau_d_model.as_slice(),
            tau_ext_true: rep.tau_ext.as_slice(),
            tau_ext_hat: e.tau_ext.as_slice(),
            f_true: [rep.force.x, rep.force.y, rep.force.z],
            f_hat: [e.wrench[0], e.wrench[1], e.wrench[2]],
            f_ref: f_ref_vec,
            theta: e.theta.as_slice(),
            sigma_min: crate::observer::force::translational_sigma_min(&jac_true, rank),
            contact: e.contact,
            learning: e.learning,
            contact_true: rep.truth.map(|c| ContactTruthRow {
                frame: c.frame,
                point: [c.point.x, c.point.y, c.point.z],
                force: [c.force.x, c.force.y, c.force.z],
            }),
            collision,
            located: handling.as_ref().map(|h| h.last()),
            tool_pos: [pose.trans.x, pose.trans.y, pose.trans.z],
            path_ref: [path_pt.x, path_pt.y, path_pt.z],
            energy,
        })?;
        if k < steps {
            sim.advance(&u, dt);
        }
        if k % 500 == 0 {
            progress(k as f64 / steps as f64);
        }
    }
    progress(1.0);
    if let Some(h) = handling.as_mut() {
        info.reaction_start_s = h.reaction().started();
    }
    info.final_obstacle_distance = sim.obstacle_distance();
    info.wall_time_s = start_wall.elapsed().as_secs_f64();
    Ok(info)
}

/// The joint trajectory against the model: one value per joint, and the reference within each
/// joint's position limits and `<limit velocity>` (a reference the arm may not follow is refused
/// at load, naming the joint, rather than simulated).
fn check_trajectory(sc: &Scenario, model: &Model) -> Result<(), ScenarioError> {
    let Some(tr) = &sc.trajectory else {
        return Ok(());
    };
    let n = model.dof();
    if tr.amplitude.len() != n {
        return Err(invalid(
            sc,
            "trajectory.amplitude",
            format!(
                "expected {n} values (one per joint: {})",
                model.coord_names().join(", ")
            ),
        ));
    }
    if sc.hybrid.is_some() {
        return Ok(()); // the hybrid task plans in Cartesian space; the offset only seeds its IK
    }
    for (j, c) in model.coords.iter().enumerate() {
        let (a, w, o) = (tr.amplitude[j].abs(), tr.omega[j].abs(), tr.offset[j]);
        let unit = if c.kind == crate::model::JointKind::Prismatic {
            "m"
        } else {
            "rad"
        };
        if let Some(lo) = c.lower {
            if o - a < lo - 1e-9 {
                return Err(invalid(
                    sc,
                    &format!("trajectory.offset[{j}]"),
                    format!(
                        "joint '{}': offset - |amplitude| = {:.4} {unit} is below its lower limit {lo}",
                        c.name,
                        o - a
                    ),
                ));
            }
        }
        if let Some(hi) = c.upper {
            if o + a > hi + 1e-9 {
                return Err(invalid(
                    sc,
                    &format!("trajectory.offset[{j}]"),
                    format!(
                        "joint '{}': offset + |amplitude| = {:.4} {unit} is above its upper limit {hi}",
                        c.name,
                        o + a
                    ),
                ));
            }
        }
        if let Some(v) = c.velocity_limit {
            if a * w > v * (1.0 + 1e-9) {
                return Err(invalid(
                    sc,
                    &format!("trajectory.amplitude[{j}]"),
                    format!(
                        "joint '{}': peak speed |amplitude * omega| = {:.4} {unit}/s exceeds its <limit velocity> {v}",
                        c.name,
                        a * w
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The samples of `[trajectory] file`, if given, checked against the joint limits and
/// `<limit velocity>` row by row (naming the joint, row and time at fault).
fn trajectory_file(
    sc: &Scenario,
    model: &Model,
) -> Result<Option<crate::excite::SampledTrajectory>, ScenarioError> {
    let Some(file) = sc.trajectory.as_ref().and_then(|t| t.file.as_ref()) else {
        return Ok(None);
    };
    let path = sc.base_dir.join(file);
    let s = crate::excite::SampledTrajectory::read(&path, &model.coord_names())
        .map_err(|e| invalid(sc, "trajectory.file", e.to_string()))?;
    for (j, c) in model.coords.iter().enumerate() {
        for k in 0..s.len() {
            let (q, qd) = (s.q[k * s.n + j], s.qd[k * s.n + j]);
            let below = c.lower.is_some_and(|lo| q < lo - 1e-9);
            let above = c.upper.is_some_and(|hi| q > hi + 1e-9);
            let fast = c
                .velocity_limit
                .is_some_and(|v| qd.abs() > v * (1.0 + 1e-9));
            if below || above || fast {
                return Err(invalid(
                    sc,
                    "trajectory.file",
                    format!(
                        "{}: row {} (t = {} s): joint '{}' at q = {q:.4}, dq = {qd:.4} is outside its limits [{}, {}], |dq| <= {}",
                        path.display(),
                        k + 2,
                        s.t[k],
                        c.name,
                        c.lower.map_or("-inf".into(), |v| v.to_string()),
                        c.upper.map_or("inf".into(), |v| v.to_string()),
                        c.velocity_limit.map_or("inf".into(), |v| v.to_string()),
                    ),
                ));
            }
        }
    }
    Ok(Some(s))
}

/// Most RK4 steps a run may take (a 7-joint arm takes about a minute of CPU per 1e7).
pub const MAX_RK4_STEPS: f64 = 5e7;

/// Most control ticks a run may record: each is one row of `log.csv` and `timeseries.csv`,
/// streamed to disk (measured: 507 B per tick for the paper's 2-joint arm, 1508 B for the
/// 7-joint Panda), so 1e7 ticks is 5–15 GB of files and hours of CPU; memory does not grow
/// with the run.
pub const MAX_TICKS: f64 = 1e7;

/// The RK4 step: `sim.sim_dt`, or finer where the plant's friction or contact is too stiff for it
/// (with a warning saying so); refuses a run whose step count exceeds [`MAX_RK4_STEPS`].
fn integration_step(
    sc: &Scenario,
    truth: &Model,
    q0: &[f64],
    frame: usize,
    obstacles: Option<&Obstacles>,
    warnings: &mut Vec<String>,
) -> Result<f64, ScenarioError> {
    let contact = sc.contact.as_ref().map(|c| (c.stiffness, c.damping));
    let limit = crate::sim::stable_step(truth, q0, frame, contact, obstacles);
    let mut h = sc.sim.sim_dt;
    if limit.max_step < h {
        let per_tick = (sc.sim.control_dt / limit.max_step).ceil();
        h = sc.sim.control_dt / per_tick;
        warnings.push(format!(
            "{}: sim.sim_dt = {} s is too coarse for the plant's {} (fastest rate {:.3e} 1/s at the start): integrating at {:.3e} s ({per_tick} RK4 steps per tick); set sim.sim_dt <= {:.3e} to silence this",
            sc.name,
            sc.sim.sim_dt,
            limit.cause,
            1.0 / limit.max_step,
            h,
            h
        ));
    }
    let steps = sc.sim.duration / h;
    if steps > MAX_RK4_STEPS {
        // the wall's or, without one, the obstacles'
        let table = if sc.contact.is_some() {
            "contact"
        } else {
            "obstacles"
        };
        let field = match (limit.max_step < sc.sim.sim_dt, limit.cause) {
            (true, "contact stiffness") => format!("{table}.stiffness"),
            (true, "contact damping") => format!("{table}.damping"),
            _ => "sim.sim_dt".to_string(),
        };
        return Err(invalid(
            sc,
            &field,
            format!(
                "{:.2e} RK4 steps ({} s at {h:.3e} s, set by the {}) exceed the limit of {MAX_RK4_STEPS:.0e}: shorten sim.duration, coarsen sim.sim_dt, or soften the {}",
                steps, sc.sim.duration, if h < sc.sim.sim_dt { limit.cause } else { "sim.sim_dt" }, limit.cause
            ),
        ));
    }
    Ok(h)
}

/// The scenario's joint controller, on the nominal model (one per run: the size difference of
/// the variants costs nothing).
#[allow(clippy::large_enum_variant)]
enum JointController {
    ComputedTorque(ComputedTorqueController),
    Dob(SerdController),
}

impl JointController {
    fn new(
        sc: &Scenario,
        nominal: &Model,
        q0: &[f64],
        ws: &mut Workspace,
    ) -> Result<Self, ScenarioError> {
        let c = &sc.controller;
        Ok(match c.kind {
            ControllerKind::ComputedTorque => {
                JointController::ComputedTorque(ComputedTorqueController::new(nominal, c.omega))
            }
            ControllerKind::Dob => {
                // the paper's nominal inertia: M_n = diag M(q0)
                let n = nominal.dof();
                let mut m = DMatrix::zeros(n, n);
                mass_matrix(nominal, ws, q0, &mut m);
                let m_n: Vec<f64> = (0..n).map(|i| m[(i, i)]).collect();
                let order = FilterOrder::from_number(c.dob_order.unwrap_or(1))
                    .ok_or_else(|| invalid(sc, "controller.dob_order", "must be 1 or 2"))?;
                JointController::Dob(
                    SerdController::new(&m_n, c.omega, c.dob_cutoff_hz.unwrap_or(20.0), order)
                        .map_err(|e| invalid(sc, "controller.dob_cutoff_hz", e.to_string()))?,
                )
            }
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn update(
        &mut self,
        nominal: &Model,
        h: f64,
        q: &[f64],
        qd: &[f64],
        q_ref: &[f64],
        qd_ref: &[f64],
        qdd_ref: &[f64],
    ) -> &[f64] {
        match self {
            JointController::ComputedTorque(c) => c.update(nominal, q, qd, q_ref, qd_ref, qdd_ref),
            JointController::Dob(c) => c.update(h, q, qd, q_ref, qd_ref, qdd_ref),
        }
    }
}

/// Divergence detection: a non-finite or exploding plant state, or a joint whose tracking error
/// exceeds `sim.max_tracking_error`, stops the run with what lost tracking, where and when, and
/// which settings to change (a plant or controller fault, not the estimator's).
fn tracking_fault(
    sc: &Scenario,
    model: &Model,
    t: f64,
    q: &[f64],
    qd: &[f64],
    q_ref: &[f64],
) -> Option<ScenarioError> {
    let limit = sc.sim.max_tracking_error;
    let (k, err) = q
        .iter()
        .zip(q_ref)
        .map(|(a, b)| (a - b).abs())
        .enumerate()
        .find(|(k, e)| !e.is_finite() || *e > limit || !qd[*k].is_finite() || qd[*k].abs() > 1e4)?;
    let joint = &model.coords[k].name;
    let what = if err.is_finite() && qd[k].is_finite() && err > limit {
        format!("|q - q_ref| = {err:.3} > sim.max_tracking_error = {limit}")
    } else {
        format!(
            "the plant state exploded (q = {:.3e}, dq = {:.3e})",
            q[k], qd[k]
        )
    };
    let hint = match sc.controller.kind {
        ControllerKind::ComputedTorque => format!(
            "lower the trajectory's amplitude or omega, raise controller.omega (now {}), or shorten sim.control_dt (now {} s)",
            sc.controller.omega, sc.sim.control_dt
        ),
        ControllerKind::Dob => format!(
            "the paper's DOB controller (M_n = diag M(q0)) does not hold this arm: try controller.kind = \"computed_torque\", or lower controller.dob_cutoff_hz (now {}), the trajectory's amplitude or omega, or sim.control_dt (now {} s)",
            sc.controller.dob_cutoff_hz.unwrap_or(20.0), sc.sim.control_dt
        ),
    };
    Some(ScenarioError::Diverged {
        scenario: sc.name.clone(),
        joint: joint.clone(),
        t,
        what,
        hint,
    })
}

/// The number of independent directions a frame's origin can move in (the rank of its
/// translational Jacobian at generic configurations, at most 3): 2 for a planar arm.
pub fn structural_rank(model: &Model, frame: usize) -> usize {
    use rand::{Rng, SeedableRng};
    let n = model.dof();
    let mut ws = Workspace::new(model);
    let mut jac = DMatrix::zeros(6, n);
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut q = vec![0.0; n];
    let mut rank = 0;
    for _ in 0..8 {
        q.iter_mut()
            .for_each(|v| *v = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI));
        frame_jacobian(model, &mut ws, &q, frame, &mut jac);
        let jv = nalgebra::Matrix3xX::from_fn(n, |r, c| jac[(r, c)]);
        let sv = jv.singular_values();
        let top = sv.max();
        rank = rank.max(sv.iter().filter(|s| **s > 1e-9 * top).count());
    }
    rank.clamp(1, 3)
}

/// True and initial values of the adapted parameters.
fn true_params(
    nominal: &Model,
    truth: &Model,
    cfg: &EstimatorConfig,
    names: &[String],
) -> Result<(Vec<f64>, Vec<f64>), ScenarioError> {
    let nominal_map = build_param_map(nominal, &cfg.adapt).map_err(|e| ScenarioError::Invalid {
        path: String::new(),
        field: "estimator.adapt".into(),
        reason: e.to_string(),
    })?;
    // the same map on the true model gives the true θ (masses: the true body masses, …)
    let truth_nf = if nominal.friction {
        truth.clone()
    } else {
        truth.with_friction(false)
    };
    let true_map: ParamMap =
        build_param_map(&truth_nf, &cfg.adapt).map_err(|e| ScenarioError::Invalid {
            path: String::new(),
            field: "estimator.adapt".into(),
            reason: e.to_string(),
        })?;
    let tru: Vec<f64> = names
        .iter()
        .map(|n| {
            true_map
                .names
                .iter()
                .position(|m| m == n)
                .map(|j| true_map.nominal[j])
                .unwrap_or(f64::NAN)
        })
        .collect();
    let init: Vec<f64> = names
        .iter()
        .enumerate()
        .map(|(j, n)| {
            cfg.initial
                .get(n)
                .copied()
                .unwrap_or(nominal_map.nominal[j])
        })
        .collect();
    Ok((tru, init))
}
