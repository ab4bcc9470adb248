//! What a run hands out: [`RunInfo`] (what the run is, whatever its length), one [`Tick`] at a
//! time to a [`Recorder`], and [`Trace`], the recorder that keeps every tick in memory (tests and
//! short runs; `simulate` streams to disk instead).

use super::ScenarioError;
use crate::observer::EstimatorConfig;

/// What a run is, whatever its length: names, truths and settings, and, once it ended, its wall
/// time and the reaction's start. The per-tick records go to a [`Recorder`] as the run goes.
#[derive(Debug, Default, Clone)]
pub struct RunInfo {
    /// Scenario name.
    pub name: String,
    /// Coordinate names.
    pub joints: Vec<String>,
    /// Adapted parameter names.
    pub param_names: Vec<String>,
    /// True values of the adapted parameters (plant).
    pub param_true: Vec<f64>,
    /// Initial values of the adapted parameters.
    pub param_initial: Vec<f64>,
    /// Control period (s).
    pub dt: f64,
    /// Number of control ticks the run records (`t = k·dt`, `k = 0..ticks`).
    pub ticks: usize,
    /// Force-controlled direction (hybrid task).
    pub normal: Option<[f64; 3]>,
    /// Force window `[start, end)` where a force acts by profile.
    pub force_window: Option<[f64; 2]>,
    /// The estimator settings that reproduce the estimates from `log.csv`.
    pub estimator_config: EstimatorConfig,
    /// Frame (URDF link) names, for the contact truth's frame indices.
    pub frame_names: Vec<String>,
    /// Moving body names.
    pub body_names: Vec<String>,
    /// Whether the collision pipeline runs in the loop (obstacles, a `[reaction]`, or force
    /// profiles on a `link`).
    pub has_pipeline: bool,
    /// With the pipeline: the nominal model and its link surfaces, to draw the arm figure.
    pub arm: Option<(
        crate::model::Model,
        Vec<crate::contact::surface::LinkSurface>,
    )>,
    /// Whether the scenario has obstacles.
    pub has_obstacles: bool,
    /// The reaction's kind (`none` without one).
    pub reaction_kind: String,
    /// When the reaction started (s).
    pub reaction_start_s: Option<f64>,
    /// Distance between the links and the obstacles at the end (m; negative: overlapping).
    pub final_obstacle_distance: Option<f64>,
    /// Wall-clock time of the run (s).
    pub wall_time_s: f64,
    /// The URDF's warnings (non-physical inertias, missing limits), for the caller to show.
    pub warnings: Vec<String>,
}

impl RunInfo {
    /// The time of tick `k`, as the run computes it.
    pub fn tick_time(&self, k: usize) -> f64 {
        k as f64 * self.dt
    }
}

/// One control tick, borrowed from the run's buffers (nothing is copied or allocated): joint
/// quantities have one value per joint, `theta` one per adapted parameter.
#[derive(Debug, Clone, Copy)]
pub struct Tick<'a> {
    /// Tick index.
    pub k: usize,
    /// Time (s).
    pub t: f64,
    /// True joint positions.
    pub q: &'a [f64],
    /// Measured positions (the log).
    pub q_meas: &'a [f64],
    /// Measured velocities (the log).
    pub dq_meas: &'a [f64],
    /// Joint reference.
    pub q_ref: &'a [f64],
    /// Commanded torque.
    pub tau: &'a [f64],
    /// DOB output τ̂_d (estimator's).
    pub tau_d_hat: &'a [f64],
    /// Observer-estimator output τ̂_d,model.
    pub tau_d_model: &'a [f64],
    /// True external torque.
    pub tau_ext_true: &'a [f64],
    /// Estimated external torque.
    pub tau_ext_hat: &'a [f64],
    /// True force at the frame (world).
    pub f_true: [f64; 3],
    /// Estimated force at the frame.
    pub f_hat: [f64; 3],
    /// Force reference (hybrid task), along the normal times the normal.
    pub f_ref: Option<[f64; 3]>,
    /// Adapted parameters.
    pub theta: &'a [f64],
    /// Smallest singular value of the frame's translational Jacobian (true configuration).
    pub sigma_min: f64,
    /// Contact detector output.
    pub contact: bool,
    /// Whether the estimator learnt on the tick.
    pub learning: bool,
    /// The plant's contact truth: where the external force acts (`None`: no force).
    pub contact_true: Option<ContactTruthRow>,
    /// The collision pipeline's level and isolated body (index into [`RunInfo::body_names`]),
    /// when it runs.
    pub collision: Option<(u8, Option<usize>)>,
    /// The collision pipeline's whole estimate (point, force), when it runs.
    pub located: Option<&'a crate::contact::ContactEstimate>,
    /// Tool position (true).
    pub tool_pos: [f64; 3],
    /// Path reference (hybrid task), before the force displacement.
    pub path_ref: [f64; 3],
    /// Energy (J), every 10th tick.
    pub energy: Option<f64>,
}

/// Where a run's ticks go as they are made: the output files and running metrics of
/// `simulate` (`output::Outputs`), or an in-memory [`Trace`].
pub trait Recorder {
    /// Called once before the first tick.
    ///
    /// # Errors
    /// Whatever the recorder cannot do (an output that cannot be written); the run stops.
    fn start(&mut self, info: &RunInfo) -> Result<(), ScenarioError>;
    /// Called once per tick, in order; allocates nothing in steady state.
    ///
    /// # Errors
    /// As [`Recorder::start`].
    fn record(&mut self, tick: &Tick) -> Result<(), ScenarioError>;
}

/// Everything a run recorded, kept in memory, one entry per control tick (joint quantities
/// flattened, `n` per tick): for tests and library use on short runs (`simulate` streams its
/// ticks to disk instead).
#[derive(Debug, Default, Clone)]
pub struct Trace {
    /// What the run was.
    pub info: RunInfo,
    /// Time of each tick.
    pub t: Vec<f64>,
    /// True joint positions.
    pub q: Vec<f64>,
    /// Measured positions (the log).
    pub q_meas: Vec<f64>,
    /// Measured velocities.
    pub dq_meas: Vec<f64>,
    /// Commanded torque.
    pub tau: Vec<f64>,
    /// True external torque.
    pub tau_ext_true: Vec<f64>,
    /// Estimated external torque.
    pub tau_ext_hat: Vec<f64>,
    /// True force at the frame (world).
    pub f_true: Vec<[f64; 3]>,
    /// Estimated force at the frame.
    pub f_hat: Vec<[f64; 3]>,
    /// Adapted parameters per tick.
    pub theta: Vec<f64>,
    /// Smallest singular value of the frame's translational Jacobian per tick.
    pub sigma_min: Vec<f64>,
}

impl Recorder for Trace {
    fn start(&mut self, info: &RunInfo) -> Result<(), ScenarioError> {
        self.info = info.clone();
        Ok(())
    }
    fn record(&mut self, k: &Tick) -> Result<(), ScenarioError> {
        self.t.push(k.t);
        self.q.extend_from_slice(k.q);
        self.q_meas.extend_from_slice(k.q_meas);
        self.dq_meas.extend_from_slice(k.dq_meas);
        self.tau.extend_from_slice(k.tau);
        self.tau_ext_true.extend_from_slice(k.tau_ext_true);
        self.tau_ext_hat.extend_from_slice(k.tau_ext_hat);
        self.f_true.push(k.f_true);
        self.f_hat.push(k.f_hat);
        self.theta.extend_from_slice(k.theta);
        self.sigma_min.push(k.sigma_min);
        Ok(())
    }
}

/// One tick of the plant's contact truth: the link frame touched, the world point, the force
/// on the robot (world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactTruthRow {
    /// Frame index (into [`RunInfo::frame_names`]).
    pub frame: usize,
    /// Point of application, world (m).
    pub point: [f64; 3],
    /// Force on the robot, world (N).
    pub force: [f64; 3],
}
