//! Scenario files (TOML): a robot, a plant, a trajectory, a controller, an estimator and what the
//! environment does; [`run`] wires them into a simulation and [`output`] writes what
//! interfaces.md fixes (`log.csv`, `estimator.toml`, `timeseries.csv`, `summary.json`, plots).
//!
//! Entry points: [`Scenario::from_path`], [`Scenario::builtin`], [`Scenario::from_toml`] (with
//! `--set KEY=VALUE` overrides), [`run::run`].
//!
//! The scenario types are plain data (serde, unknown keys rejected); every number a simulation
//! depends on is in the file, so a run is reproducible from it alone.

pub mod any_urdf;
pub mod collision;
pub mod metrics;
pub mod output;
pub mod run;
pub mod sweep;
pub mod trace;

use crate::observer::EstimatorConfig;
use crate::sim::ForceProfile;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a scenario could not be loaded or run.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// Path.
        path: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// The TOML is malformed or a key is unknown or mistyped.
    #[error("{path}: {reason}")]
    Parse {
        /// Path (or built-in name).
        path: String,
        /// What the TOML parser said (it names the key and line).
        reason: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{path}: `{field}`: {reason}")]
    Invalid {
        /// Path.
        path: String,
        /// The key.
        field: String,
        /// Why.
        reason: String,
    },
    /// The scenario's URDF failed to load.
    #[error(transparent)]
    Model(#[from] crate::error::ModelError),
    /// The plant lost tracking or its state blew up (a plant or controller fault: exit 1).
    #[error(
        "{scenario}: the plant lost tracking: joint '{joint}' at t = {t:.3} s: {what}; {hint}"
    )]
    Diverged {
        /// Scenario name.
        scenario: String,
        /// The joint that lost tracking first.
        joint: String,
        /// Time (s).
        t: f64,
        /// What was seen.
        what: String,
        /// Which settings to change.
        hint: String,
    },
    /// Writing outputs failed.
    #[error("{path}: cannot write: {reason}")]
    Write {
        /// Path.
        path: String,
        /// Why.
        reason: String,
    },
}

/// The robot a scenario uses.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// URDF path, relative to the scenario file.
    pub urdf: String,
    /// Frame of the force (tool); absent: the default frame.
    #[serde(default)]
    pub frame: Option<String>,
    /// Joints locked at a position (`lock = { panda_finger_joint1 = 0.0 }`), as `--lock`: each
    /// becomes a fixed joint, and the trajectory has one value per remaining joint.
    #[serde(default)]
    pub lock: BTreeMap<String, f64>,
}

/// How the true plant differs from the URDF.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSpec {
    /// True masses by link name: that body's whole 10-vector scaled to this mass.
    pub masses: BTreeMap<String, f64>,
    /// Viscous friction added to every joint (N m s/rad).
    pub viscous: f64,
    /// Coulomb friction added to every joint (N m).
    pub coulomb: f64,
}

/// Integration and timing.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSpec {
    /// Duration (s).
    pub duration: f64,
    /// Control and logging period (s).
    pub control_dt: f64,
    /// RK4 integration step (s), finer than the control period.
    pub sim_dt: f64,
    /// Largest tracking error `|q − q_ref|` (rad, or m for a prismatic joint) before the run is
    /// stopped as diverged (exit 1, naming the joint).
    #[serde(default = "default_max_tracking_error")]
    pub max_tracking_error: f64,
}

fn default_max_tracking_error() -> f64 {
    0.5
}

/// The measurement model.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// Encoder counts per revolution (0 = ideal).
    pub encoder_counts: f64,
    /// Standard deviation of the measured velocity noise (rad/s).
    pub velocity_noise: f64,
    /// Standard deviation of position noise (rad).
    pub position_noise: f64,
    /// Seed of the noise.
    pub seed: u64,
}

/// A joint-space reference `q_d = offset + amplitude ⊙ sin(ω t + phase)`, or (`file`) the
/// samples of a trajectory CSV (`t, q.<joint>…, dq.<joint>…, ddq.<joint>…`, what `sensorless
/// excite` writes), interpolated linearly and held at its last row after its end.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySpec {
    /// Per-joint amplitude (rad).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub amplitude: Vec<f64>,
    /// Per-joint angular frequency (rad/s).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub omega: Vec<f64>,
    /// Per-joint phase (rad).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub phase: Vec<f64>,
    /// Per-joint offset (rad).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub offset: Vec<f64>,
    /// A trajectory CSV, relative to the scenario file (instead of the sines).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
}

/// Which joint controller a scenario runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Inverse-dynamics PD on the nominal model ([`crate::control::ComputedTorqueController`]):
    /// the default, it works on any arm.
    #[default]
    ComputedTorque,
    /// The paper's PD on the SERD with a disturbance observer (Fig. 2,
    /// [`crate::control::SerdController`]), `M_n = diag M(q0)`: the paper's scenarios.
    Dob,
}

/// The joint controller.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// `computed_torque` (default) or `dob` (the paper's Fig. 2).
    #[serde(default)]
    pub kind: ControllerKind,
    /// Natural frequency of each joint's error loop (rad/s), critically damped.
    #[serde(default = "default_controller_omega")]
    pub omega: f64,
    /// Cutoff of the controller's disturbance observer (Hz; `kind = "dob"` only, default 20).
    #[serde(default)]
    pub dob_cutoff_hz: Option<f64>,
    /// Its order (1 or 2; `kind = "dob"` only, default 1).
    #[serde(default)]
    pub dob_order: Option<u32>,
}

fn default_controller_omega() -> f64 {
    30.0
}

impl Default for ControllerSpec {
    fn default() -> Self {
        Self {
            kind: ControllerKind::ComputedTorque,
            omega: default_controller_omega(),
            dob_cutoff_hz: None,
            dob_order: None,
        }
    }
}

/// Environment contact (parry), acting on the tool frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactSpec {
    /// Shapes in the world.
    pub shapes: Vec<crate::sim::contact::EnvShape>,
    /// Radius of the ball on the tool (m); 0 = a point.
    pub tool_radius: f64,
    /// Stiffness K_E (N/m), eq. 22.
    pub stiffness: f64,
    /// Damping (N s/m).
    pub damping: f64,
    /// Coulomb friction coefficient.
    #[serde(default)]
    pub friction: f64,
}

/// The hybrid position/force task (Fig. 9): press on a surface of outward normal `normal`
/// following force steps while sliding along `tangent`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HybridSpec {
    /// Outward normal of the surface: the force-controlled direction.
    pub normal: [f64; 3],
    /// Tool start position on the surface (world, m).
    pub start: [f64; 3],
    /// Direction of the sliding motion (world).
    pub tangent: [f64; 3],
    /// Sliding: `s(t) = amplitude·(1 − cos(ω t))` along the tangent (m).
    pub amplitude: f64,
    /// Angular frequency of the slide (rad/s).
    pub omega: f64,
    /// Force reference steps `[time s, force N]` (force along `normal`, on the robot).
    pub force_steps: Vec<[f64; 2]>,
    /// The controller's model of the environment stiffness (C_E = 1/k), N/m.
    pub stiffness: f64,
    /// Force PI: proportional gain.
    pub kp: f64,
    /// Force PI: integral gain (1/s).
    pub ki: f64,
}

/// A whole scenario.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (defaults to the file stem).
    #[serde(default)]
    pub name: String,
    /// One line on what it shows.
    #[serde(default)]
    pub description: String,
    /// Robot.
    pub robot: RobotSpec,
    /// True plant.
    #[serde(default)]
    pub plant: PlantSpec,
    /// Timing.
    pub sim: SimSpec,
    /// Sensors.
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Joint trajectory (ignored by the hybrid task, which plans in Cartesian space).
    pub trajectory: Option<TrajectorySpec>,
    /// Joint controller (default: computed torque at 30 rad/s).
    #[serde(default)]
    pub controller: ControllerSpec,
    /// The sensorless estimator.
    pub estimator: EstimatorConfig,
    /// An external force profile at the frame (or on its `link` at its `point`).
    pub force: Option<ForceProfile>,
    /// More force profiles (`[[forces]]`), each at the frame or on its `link` at its `point`:
    /// e.g. pushes on one link after another.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub forces: Vec<ForceProfile>,
    /// Environment contact.
    pub contact: Option<ContactSpec>,
    /// Obstacles in the world (`[[obstacles]]`: box, sphere, capsule, half-space) that collide
    /// with every link's collision shapes ([`crate::sim::obstacle`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<crate::sim::obstacle::ObstacleSpec>,
    /// The controller's reaction on a collision the estimator's pipeline detects.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reaction: Option<collision::ReactionSpec>,
    /// Hybrid position/force task.
    pub hybrid: Option<HybridSpec>,
    /// Directory the URDF path is relative to (set on load).
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The URDF text of a built-in scenario (its file name and contents), used instead of
    /// reading `robot.urdf` while that key is the built-in's own.
    #[serde(skip)]
    pub embedded_urdf: Option<(&'static str, &'static str)>,
}

/// Why `name` cannot name an output folder `out/<name>/`, if it cannot: empty, `.` or `..`, a
/// path separator, a drive or root prefix, a control character.
fn bad_name(name: &str) -> Option<&'static str> {
    if name.is_empty() {
        return Some("is empty");
    }
    if name == "." || name == ".." {
        return Some("is a relative folder");
    }
    if name.contains(['/', '\\', ':']) {
        return Some("holds a path separator");
    }
    if name.chars().any(char::is_control) {
        return Some("holds a control character");
    }
    if name.starts_with('.') {
        return Some("starts with a dot (a hidden or relative folder)");
    }
    None
}

/// The built-in scenarios, shipped as TOML under `examples/`.
pub const BUILTINS: [(&str, &str); 3] = [
    ("paper-mass", include_str!("../../examples/paper_mass.toml")),
    (
        "paper-force",
        include_str!("../../examples/paper_force.toml"),
    ),
    (
        "paper-hybrid",
        include_str!("../../examples/paper_hybrid.toml"),
    ),
];

/// The URDFs the built-in scenarios use, embedded as their TOML is: a built-in runs from any
/// folder, the repository moved or absent. `(robot.urdf as the TOML writes it, file text)`.
pub const BUILTIN_URDFS: [(&str, &str); 1] = [(
    "../robots/planar_2link.urdf",
    include_str!("../../robots/planar_2link.urdf"),
)];

/// Applies `KEY=VALUE` (dotted key, TOML value; a bare word is taken as a string) to a table.
fn apply_set(table: &mut toml::Table, set: &str, path: &str) -> Result<(), ScenarioError> {
    let (key, value) = set.split_once('=').ok_or_else(|| ScenarioError::Invalid {
        path: path.into(),
        field: set.into(),
        reason: "--set expects KEY=VALUE".into(),
    })?;
    let value: toml::Value = match format!("v = {}", value.trim()).parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(value.to_string())),
        Err(_) => toml::Value::String(value.trim().to_string()),
    };
    let parts: Vec<&str> = key.trim().split('.').collect();
    let mut cur = table;
    for p in &parts[..parts.len() - 1] {
        let entry = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(ScenarioError::Invalid {
                    path: path.into(),
                    field: key.into(),
                    reason: format!("'{p}' is not a table"),
                })
            }
        };
    }
    cur.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

impl Scenario {
    /// Parses scenario TOML (`path` names it in messages, `base_dir` resolves its URDF path),
    /// applying `--set` overrides first.
    ///
    /// # Errors
    /// [`ScenarioError::Parse`] naming the key, or [`ScenarioError::Invalid`].
    pub fn from_toml(
        text: &str,
        path: &str,
        base_dir: &Path,
        sets: &[String],
    ) -> Result<Scenario, ScenarioError> {
        let mut table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ScenarioError::Parse {
                    path: path.into(),
                    reason: e.to_string(),
                })?;
        for s in sets {
            apply_set(&mut table, s, path)?;
        }
        let mut sc: Scenario =
            table
                .try_into()
                .map_err(|e: toml::de::Error| ScenarioError::Parse {
                    path: path.into(),
                    reason: e.to_string(),
                })?;
        sc.base_dir = base_dir.to_path_buf();
        if sc.name.is_empty() {
            sc.name = Path::new(path)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        sc.validate(path)?;
        Ok(sc)
    }

    /// Loads a scenario file.
    ///
    /// # Errors
    /// I/O, parse and validation errors naming the file and key.
    pub fn from_path(path: &Path, sets: &[String]) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut sc = Self::from_toml(&text, &path.display().to_string(), &base, sets)?;
        if sc.name.is_empty() {
            sc.name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        Ok(sc)
    }

    /// A built-in scenario by name (`paper-mass`, `paper-force`, `paper-hybrid`). Its URDF path
    /// is resolved against the crate's `examples/` directory.
    pub fn builtin(name: &str, sets: &[String]) -> Option<Result<Scenario, ScenarioError>> {
        let (_, text) = BUILTINS.iter().find(|(n, _)| *n == name)?;
        let base = PathBuf::from("examples");
        Some(Self::from_toml(text, name, &base, sets).map(|mut sc| {
            sc.embedded_urdf = BUILTIN_URDFS
                .iter()
                .find(|(p, _)| *p == sc.robot.urdf)
                .map(|(p, t)| (*p, *t));
            sc
        }))
    }

    /// The built-in scenario for any URDF (`simulate --urdf U`, see [`any_urdf`]), with `locks`
    /// applied and `--set` overrides on top. Returns the scenario and its TOML text (overrides
    /// included).
    ///
    /// # Errors
    /// The URDF's errors, a robot without a moving joint, or a bad override.
    pub fn for_urdf(
        urdf: &Path,
        locks: &BTreeMap<String, f64>,
        sets: &[String],
    ) -> Result<(Scenario, String), ScenarioError> {
        let opts = crate::model::BuildOptions {
            locks: locks.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            ..Default::default()
        };
        let file = urdf.display().to_string();
        let model = crate::model::Model::from_urdf_file(&file, &opts)?;
        if model.dof() == 0 {
            return Err(ScenarioError::Invalid {
                path: file,
                field: "robot".into(),
                reason: "the URDF has no moving joint to simulate".into(),
            });
        }
        let abs = std::fs::canonicalize(urdf).unwrap_or_else(|_| urdf.to_path_buf());
        let text = any_urdf::scenario_text(&model, &abs, locks);
        let sc = Self::from_toml(&text, &file, Path::new(""), sets)?;
        // the file written beside the outputs: the generator's comments, then the scenario as
        // run (overrides applied), so that `simulate scenario.toml` repeats the run exactly
        let header: String = text
            .lines()
            .take_while(|l| l.starts_with('#'))
            .map(|l| format!("{l}\n"))
            .collect();
        let body = toml::to_string(&sc).map_err(|e| ScenarioError::Parse {
            path: file.clone(),
            reason: e.to_string(),
        })?;
        Ok((sc, format!("{header}{body}")))
    }

    /// The scenario's URDF loaded with its `robot.lock` joints fixed.
    ///
    /// # Errors
    /// The URDF's own errors (a locked joint that does not exist, a value outside its limits).
    pub fn load_model(&self) -> Result<crate::model::Model, ScenarioError> {
        let opts = crate::model::BuildOptions {
            locks: self
                .robot
                .lock
                .iter()
                .map(|(k, v)| (k.clone(), *v))
                .collect(),
            ..Default::default()
        };
        match self
            .embedded_urdf
            .filter(|(file, _)| *file == self.robot.urdf)
        {
            Some((file, text)) => {
                let name = Path::new(file)
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_default();
                Ok(crate::model::Model::from_urdf_str(
                    text,
                    &format!("{name} (built-in)"),
                    &opts,
                )?)
            }
            None => Ok(crate::model::Model::from_urdf_file(
                &self.urdf_path().display().to_string(),
                &opts,
            )?),
        }
    }

    /// The embedded URDF text when the scenario is a built-in on its own robot.
    pub fn embedded_urdf_text(&self) -> Option<&'static str> {
        self.embedded_urdf
            .filter(|(file, _)| *file == self.robot.urdf)
            .map(|(_, t)| t)
    }

    /// The URDF path, resolved.
    pub fn urdf_path(&self) -> PathBuf {
        let p = Path::new(&self.robot.urdf);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    fn validate(&self, path: &str) -> Result<(), ScenarioError> {
        let bad = |field: &str, reason: &str| {
            Err(ScenarioError::Invalid {
                path: path.into(),
                field: field.into(),
                reason: reason.into(),
            })
        };
        if let Some(reason) = bad_name(&self.name) {
            return bad(
                "name",
                &format!(
                    "'{}' {reason}: the output folder is out/<name>/, so a name is a plain file-name component (set `name = \"...\"` in the file)",
                    self.name
                ),
            );
        }
        let s = &self.sim;
        if !(s.duration.is_finite() && s.duration > 0.0) {
            return bad("sim.duration", "must be positive");
        }
        if !(s.control_dt > 0.0 && s.control_dt <= s.duration) {
            return bad(
                "sim.control_dt",
                "must be positive and at most the duration",
            );
        }
        if !(s.sim_dt > 0.0 && s.sim_dt <= s.control_dt) {
            return bad("sim.sim_dt", "must be positive and at most control_dt");
        }
        let ticks = s.duration / s.control_dt;
        if ticks > run::MAX_TICKS {
            return bad(
                "sim.duration",
                &format!(
                    "{} s at control_dt {} s is {ticks:.2e} ticks, above the limit of {:.0e} ticks per run (each tick is a row of log.csv and timeseries.csv, streamed to disk: about 0.5 kB for a 2-joint arm, 1.5 kB for 7 joints, so the limit is 5-15 GB of files and hours of CPU): shorten it or split it",
                    s.duration, s.control_dt, run::MAX_TICKS
                ),
            );
        }
        if !(s.max_tracking_error.is_finite() && s.max_tracking_error > 0.0) {
            return bad("sim.max_tracking_error", "must be positive and finite");
        }
        let c = &self.controller;
        if !(c.omega.is_finite() && c.omega > 0.0) {
            return bad("controller.omega", "must be positive and finite (rad/s)");
        }
        if let Some(f) = c.dob_cutoff_hz {
            if !(f.is_finite() && f > 0.0) {
                return bad(
                    "controller.dob_cutoff_hz",
                    "must be positive and finite (Hz)",
                );
            }
        }
        for (k, v) in &self.robot.lock {
            if !v.is_finite() {
                return bad(&format!("robot.lock.{k}"), "must be a finite number");
            }
        }
        if !(self.sensor.velocity_noise.is_finite() && self.sensor.velocity_noise >= 0.0) {
            return bad("sensor.velocity_noise", "must be finite and >= 0 (rad/s)");
        }
        if !(self.sensor.position_noise.is_finite() && self.sensor.position_noise >= 0.0) {
            return bad("sensor.position_noise", "must be finite and >= 0 (rad)");
        }
        if !(self.sensor.encoder_counts.is_finite() && self.sensor.encoder_counts >= 0.0) {
            return bad("sensor.encoder_counts", "must be finite and >= 0");
        }
        if self.trajectory.is_none() && self.hybrid.is_none() {
            return bad(
                "trajectory",
                "a scenario needs a [trajectory] or a [hybrid] task",
            );
        }
        if let Some(t) = self.trajectory.as_ref().filter(|t| t.file.is_some()) {
            if !(t.amplitude.is_empty()
                && t.omega.is_empty()
                && t.phase.is_empty()
                && t.offset.is_empty())
            {
                return bad(
                    "trajectory.file",
                    "give either a file or amplitude, omega, phase and offset, not both",
                );
            }
            if self.hybrid.is_some() {
                return bad(
                    "trajectory.file",
                    "the hybrid task plans in Cartesian space: a trajectory file has no use there",
                );
            }
        } else if let Some(t) = &self.trajectory {
            let n = t.amplitude.len();
            if t.omega.len() != n || t.phase.len() != n || t.offset.len() != n {
                return bad(
                    "trajectory",
                    "amplitude, omega, phase and offset need one value per joint",
                );
            }
            for (key, v) in [
                ("amplitude", &t.amplitude),
                ("omega", &t.omega),
                ("phase", &t.phase),
                ("offset", &t.offset),
            ] {
                if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                    return bad(
                        &format!("trajectory.{key}[{i}]"),
                        &format!("{} is not a finite number", v[i]),
                    );
                }
            }
        }
        if let Some(h) = &self.hybrid {
            if h.force_steps.is_empty() {
                return bad(
                    "hybrid.force_steps",
                    "needs at least one [time, force] step",
                );
            }
            if !(h.stiffness.is_finite() && h.stiffness > 0.0) {
                return bad("hybrid.stiffness", "must be positive");
            }
            for (key, v) in [("hybrid.normal", h.normal), ("hybrid.tangent", h.tangent)] {
                let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                if !(norm.is_finite() && norm > 1e-9) {
                    return bad(key, "must be a finite nonzero vector");
                }
            }
            let finite = h.start.iter().all(|x| x.is_finite())
                && [h.amplitude, h.omega, h.kp, h.ki]
                    .iter()
                    .all(|x| x.is_finite())
                && h.force_steps.iter().flatten().all(|x| x.is_finite());
            if !finite {
                return bad(
                    "hybrid",
                    "start, amplitude, omega, kp, ki and force_steps must be finite numbers",
                );
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if let Err((key, reason)) = o.check() {
                return bad(&format!("obstacles[{i}].{key}"), &reason);
            }
        }
        if let Some(Err((key, reason))) = self.reaction.as_ref().map(|r| r.check()) {
            return bad(&format!("reaction.{key}"), &reason);
        }
        if let Some(c) = &self.contact {
            if !(c.stiffness.is_finite() && c.stiffness > 0.0) {
                return bad("contact.stiffness", "must be positive and finite");
            }
            if !(c.damping.is_finite() && c.damping >= 0.0) {
                return bad("contact.damping", "must be finite and >= 0");
            }
        }
        if let Err(crate::observer::EstimateError::Config { key, reason }) =
            self.estimator.validate()
        {
            return bad(&format!("estimator.{key}"), &reason);
        }
        Ok(())
    }
}
