//! Scenario files (TOML): a robot, a plant, a trajectory, a controller, an estimator and what the
//! environment does; [`run`] wires them into a simulation and [`output`] writes what
//! interfaces.md fixes (`log.csv`, `estimator.toml`, `timeseries.csv`, `summary.json`, plots).
//!
//! Entry points: [`Scenario::from_path`], [`Scenario::builtin`], [`Scenario::from_toml`] (with
//! `--set KEY=VALUE` overrides), [`run::run`].
//!
//! The scenario types are plain data (serde, unknown keys rejected); every number a simulation
//! depends on is in the file, so a run is reproducible from it alone.

pub mod output;
pub mod run;
pub mod sweep;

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

/// A joint-space reference `q_d = offset + amplitude ⊙ sin(ω t + phase)`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySpec {
    /// Per-joint amplitude (rad).
    pub amplitude: Vec<f64>,
    /// Per-joint angular frequency (rad/s).
    pub omega: Vec<f64>,
    /// Per-joint phase (rad).
    pub phase: Vec<f64>,
    /// Per-joint offset (rad).
    pub offset: Vec<f64>,
}

/// The joint controller on the SERD (Fig. 2).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Natural frequency of each joint's double-integrator loop (rad/s), critically damped.
    pub omega: f64,
    /// Cutoff of the controller's disturbance observer (Hz).
    pub dob_cutoff_hz: f64,
    /// Its order (1 or 2).
    pub dob_order: u32,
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
    /// Joint controller.
    pub controller: ControllerSpec,
    /// The sensorless estimator.
    pub estimator: EstimatorConfig,
    /// An external force profile at the frame.
    pub force: Option<ForceProfile>,
    /// Environment contact.
    pub contact: Option<ContactSpec>,
    /// Hybrid position/force task.
    pub hybrid: Option<HybridSpec>,
    /// Directory the URDF path is relative to (set on load).
    #[serde(skip)]
    pub base_dir: PathBuf,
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
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
        let base = if dir.is_dir() {
            dir
        } else {
            PathBuf::from("examples")
        };
        Some(Self::from_toml(text, name, &base, sets))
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
        if self.trajectory.is_none() && self.hybrid.is_none() {
            return bad(
                "trajectory",
                "a scenario needs a [trajectory] or a [hybrid] task",
            );
        }
        if let Some(t) = &self.trajectory {
            let n = t.amplitude.len();
            if t.omega.len() != n || t.phase.len() != n || t.offset.len() != n {
                return bad(
                    "trajectory",
                    "amplitude, omega, phase and offset need one value per joint",
                );
            }
        }
        if let Some(h) = &self.hybrid {
            if h.force_steps.is_empty() {
                return bad(
                    "hybrid.force_steps",
                    "needs at least one [time, force] step",
                );
            }
            if h.stiffness.is_nan() || h.stiffness <= 0.0 {
                return bad("hybrid.stiffness", "must be positive");
            }
        }
        if let Some(c) = &self.contact {
            if c.stiffness.is_nan() || c.stiffness <= 0.0 {
                return bad("contact.stiffness", "must be positive");
            }
        }
        Ok(())
    }
}
