//! Collision handling inside a simulation: the estimator's collision pipeline
//! ([`crate::contact::ContactPipeline`], the one `estimate --contacts` runs) on every tick, the
//! controller's [`Reaction`] on its flag, and the `collision` block of `summary.json`.
//!
//! The pipeline and the reaction see the measured joints and the estimator's `τ̂_ext` only; the
//! truth (the plant's contact) enters only the summary's metrics, after the run.

use super::run::{RunInfo, Tick};
use super::{Scenario, ScenarioError};
use crate::contact::surface::{robot_surfaces, DEFAULT_MAX_SAMPLES, DEFAULT_SPACING};
use crate::contact::thresholds::Thresholds;
use crate::contact::{ContactConfig, ContactPipeline};
use crate::control::reaction::{ContactEstimateInput, Reaction, ReactionKind};
use crate::model::Model;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

/// The reaction on a detected collision (`[reaction]` of a scenario file).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReactionSpec {
    /// `none` (the baseline), `stop`, `retract` or `comply`.
    #[serde(default)]
    pub kind: ReactionKind,
    /// The collision level that triggers it: 1 (contact level crossed) or 2 (collision level).
    #[serde(default = "default_trigger")]
    pub trigger: u8,
    /// Retract: distance to back off (m).
    #[serde(default = "default_distance")]
    pub distance: f64,
    /// Retract: duration of the back-off (s).
    #[serde(default = "default_duration")]
    pub duration: f64,
    /// Thresholds file (`sensorless calibrate --out`), relative to the scenario file; absent:
    /// learnt from the first second of motion, as `estimate --contacts` does.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thresholds: Option<String>,
}

fn default_trigger() -> u8 {
    1
}

fn default_distance() -> f64 {
    0.05
}

fn default_duration() -> f64 {
    0.3
}

impl ReactionSpec {
    /// Range checks: the offending key and why.
    pub(super) fn check(&self) -> Result<(), (&'static str, String)> {
        if !(self.trigger == 1 || self.trigger == 2) {
            return Err((
                "trigger",
                format!("{} must be 1 (contact) or 2 (collision)", self.trigger),
            ));
        }
        if !(self.distance.is_finite() && self.distance >= 0.0 && self.distance <= 1.0) {
            return Err(("distance", format!("{} must be in [0, 1] m", self.distance)));
        }
        if !(self.duration.is_finite() && self.duration >= 0.0) {
            return Err((
                "duration",
                format!("{} must be finite and >= 0 s", self.duration),
            ));
        }
        Ok(())
    }
}

/// The pipeline and the reaction of one run.
pub(super) struct CollisionHandling {
    pipeline: ContactPipeline,
    reaction: Reaction,
    trigger: u8,
}

impl CollisionHandling {
    /// Set up when the scenario has obstacles, a `[reaction]`, or force profiles on a `link`
    /// (contacts whose truth the arm figure draws beside the estimates); `None` otherwise.
    ///
    /// # Errors
    /// Collision geometry that cannot be loaded, an unreadable thresholds file.
    pub(super) fn new(sc: &Scenario, nominal: &Model) -> Result<Option<Self>, ScenarioError> {
        let on_links = sc.force.iter().chain(&sc.forces).any(|f| f.link.is_some());
        if sc.obstacles.is_empty() && sc.reaction.is_none() && !on_links {
            return Ok(None);
        }
        let bad = |field: &str, reason: String| ScenarioError::Invalid {
            path: sc.name.clone(),
            field: field.into(),
            reason,
        };
        let opts = crate::geometry::GeometryOptions {
            packages: crate::geometry::PackagePaths::from_env(Vec::new()),
            ..Default::default()
        };
        let geo = crate::geometry::RobotGeometry::build(nominal, &opts)
            .map_err(|e| bad("robot.urdf", e.to_string()))?;
        let surfaces = robot_surfaces(nominal, &geo, DEFAULT_SPACING, DEFAULT_MAX_SAMPLES);
        let spec = sc.reaction.clone().unwrap_or(ReactionSpec {
            kind: ReactionKind::None,
            trigger: default_trigger(),
            distance: default_distance(),
            duration: default_duration(),
            thresholds: None,
        });
        let thresholds = match &spec.thresholds {
            None => None,
            Some(p) => {
                let path = sc.base_dir.join(p);
                Some(
                    Thresholds::read(&path.display().to_string(), &nominal.coord_names())
                        .map_err(|e| bad("reaction.thresholds", e.to_string()))?,
                )
            }
        };
        Ok(Some(CollisionHandling {
            pipeline: ContactPipeline::new(nominal, surfaces, thresholds, ContactConfig::default()),
            reaction: Reaction::new(nominal, spec.kind, spec.distance, spec.duration),
            trigger: spec.trigger,
        }))
    }

    /// One tick after the estimator's: the pipeline on the measured joints and `τ̂_ext`, and
    /// the reaction's trigger. Returns the collision level and the isolated body.
    pub(super) fn step(
        &mut self,
        nominal: &Model,
        t: f64,
        q: &[f64],
        dq: &[f64],
        tau_ext: &[f64],
    ) -> (u8, Option<usize>) {
        let est = self.pipeline.step(t, q, dq, tau_ext);
        let (level, body) = (est.collision, est.body);
        if level >= self.trigger && self.reaction.started().is_none() {
            let input = body.map(|b| ContactEstimateInput {
                body: b,
                point: (est.candidates > 0).then(|| Vector3::from(est.point)),
                force: Vector3::from(est.force),
            });
            self.reaction.trigger(nominal, t, q, input, tau_ext);
        }
        (level, body)
    }

    /// What the pipeline said on the last tick.
    pub(super) fn last(&self) -> &crate::contact::ContactEstimate {
        self.pipeline.last()
    }

    /// The pipeline's link surfaces.
    pub(super) fn surfaces(&self) -> &[crate::contact::surface::LinkSurface] {
        self.pipeline.surfaces()
    }

    /// The reaction.
    pub(super) fn reaction(&mut self) -> &mut Reaction {
        &mut self.reaction
    }
}

/// The `collision` block of `summary.json` (see README), accumulated tick by tick.
#[derive(Debug, Clone)]
pub struct CollisionStats {
    /// Ticks seen.
    n: usize,
    /// Control period (s).
    dt: f64,
    /// First tick where the true contact force reaches 5 N, its time and frame.
    onset: Option<(usize, f64, usize)>,
    /// First tick from the onset on that the pipeline flags, and its time.
    detection: Option<(usize, f64)>,
    /// First tick of the largest true contact force: its force, time and frame.
    peak: (f64, f64, Option<usize>),
    /// First time the pipeline flags.
    first_flag: Option<f64>,
    /// Flagged ticks per isolated body, from the detection on.
    counts: Vec<usize>,
    /// ∫ ‖f‖ dt after the detection.
    impulse: f64,
}

impl CollisionStats {
    /// Stats for a run with the collision pipeline and obstacles.
    pub fn new(info: &RunInfo) -> Self {
        Self {
            n: 0,
            dt: info.dt,
            onset: None,
            detection: None,
            peak: (0.0, 0.0, None),
            first_flag: None,
            counts: vec![0; info.body_names.len()],
            impulse: std::iter::empty::<f64>().sum(),
        }
    }

    /// Adds one tick.
    pub fn add(&mut self, k: &Tick) {
        self.n += 1;
        let force = k
            .contact_true
            .map_or(0.0, |c| Vector3::from(c.force).norm());
        let frame = k.contact_true.map(|c| c.frame);
        let (level, body) = k.collision.unwrap_or_default();
        if self.detection.is_some() {
            self.impulse += force * self.dt;
        }
        if self.onset.is_none() && force >= 5.0 {
            self.onset = frame.map(|f| (k.k, k.t, f));
        }
        if self.onset.is_some() && self.detection.is_none() && level >= 1 {
            self.detection = Some((k.k, k.t));
        }
        if force > self.peak.0 {
            self.peak = (force, k.t, frame);
        }
        if self.first_flag.is_none() && level >= 1 {
            self.first_flag = Some(k.t);
        }
        if let (true, true, Some(b)) = (self.detection.is_some(), level >= 1, body) {
            self.counts[b] += 1;
        }
    }

    /// The block; `None` before any tick.
    pub fn summary(&self, info: &RunInfo) -> Option<Value> {
        if self.n == 0 {
            return None;
        }
        let (peak, peak_t, peak_frame) = self.peak;
        let true_link = match self.onset {
            Some((_, _, f)) => Some(f),
            None => peak_frame.filter(|_| peak > 0.0),
        }
        .map(|f| info.frame_names[f].clone());
        // the isolated link: the most frequent over the flagged samples from detection on
        let isolated = self
            .counts
            .iter()
            .enumerate()
            .max_by_key(|(_, c)| **c)
            .filter(|(_, c)| **c > 0)
            .map(|(b, _)| info.body_names[b].clone());
        let t_at = |t: Option<f64>| t.map_or(Value::Null, |t| json!(t));
        Some(json!({
            "true_link": true_link,
            "contact_time_s": t_at(self.onset.map(|o| o.1)),
            "detection_time_s": t_at(self.detection.map(|d| d.1)),
            "detection_delay_s": match (self.onset, self.detection) {
                (Some(a), Some(b)) => json!(b.1 - a.1),
                _ => Value::Null,
            },
            "first_flag_s": t_at(self.first_flag),
            "isolated_link": isolated,
            "peak_force_n": peak,
            "peak_force_time_s": if peak > 0.0 { json!(peak_t) } else { Value::Null },
            "reaction": info.reaction_kind,
            "reaction_start_s": info.reaction_start_s,
            "impulse_after_detection_ns": self.detection.map(|_| self.impulse),
            "final_distance_m": info.final_obstacle_distance,
        }))
    }
}
