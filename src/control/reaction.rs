//! The reaction phase of collision handling (Haddadin, De Luca & Albu-Schäffer, *Robot
//! Collisions: A Survey on Detection, Isolation, and Identification*, IEEE T-RO 2017, §VIII):
//! once the estimator's collision pipeline flags a collision, the controller leaves its task
//! for one of three strategies:
//!
//! - [`ReactionKind::Stop`]: brake and hold the pose measured at detection (the survey's
//!   "stop robot": reference frozen, velocity and acceleration references zero);
//! - [`ReactionKind::Retract`]: back off from the obstacle by `distance` metres along the
//!   estimated contact force's line, over `duration` seconds (a minimum-jerk ramp). The
//!   survey writes the direction `−f̂` for the force the robot exerts; in this project's sign
//!   (the force **on the robot**, interfaces.md) it is `+f̂`: the way the obstacle pushes. The
//!   joint motion is `Δq = J_pᵀ(J_p J_pᵀ + λ²)⁻¹·distance·f̂/‖f̂‖`, `J_p` the Jacobian of the
//!   estimated contact point on the isolated link. Without a point estimate (isolated but not
//!   located) it falls back to the survey's joint-space reflex: `Δq ∝ τ̂_ext`, scaled so that
//!   `‖Δq‖·0.5 m = distance`;
//! - [`ReactionKind::Comply`]: gravity compensation with zero stiffness, `u = g(q)` on the
//!   nominal model (the survey's "torque control with gravity compensation"): the arm yields to
//!   the obstacle.
//!
//! The controller sees only the estimator's outputs (the collision level, the isolated body,
//! the contact point and force estimates, `τ̂_ext`) and the measured joints, never the
//! simulator's truth. Entry point: [`Reaction::new`], then per tick [`Reaction::trigger`] once a
//! collision is flagged, and [`Reaction::reference`] / [`Reaction::command`].

use crate::dynamics::{frame_jacobian, gravity_torques, Workspace};
use crate::model::Model;
use nalgebra::{DMatrix, Vector3};
use serde::{Deserialize, Serialize};

/// Which reaction a scenario's controller takes on a detected collision.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReactionKind {
    /// No reaction: the task goes on (the baseline).
    #[default]
    None,
    /// Brake and hold the pose measured at detection.
    Stop,
    /// Back off along the estimated contact force by a distance.
    Retract,
    /// Gravity compensation, zero stiffness.
    Comply,
}

impl ReactionKind {
    /// The name used in scenario files and `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            ReactionKind::None => "none",
            ReactionKind::Stop => "stop",
            ReactionKind::Retract => "retract",
            ReactionKind::Comply => "comply",
        }
    }
}

/// What the estimator says about the contact when the reaction starts (its estimates only).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactEstimateInput {
    /// The isolated moving body (index into [`Model::bodies`]).
    pub body: usize,
    /// The estimated contact point (world, m), when located.
    pub point: Option<Vector3<f64>>,
    /// The estimated force on the robot there (world, N).
    pub force: Vector3<f64>,
}

/// Damping of the retract's least-squares inverse (m): keeps `Δq` bounded near a singular
/// contact Jacobian.
const RETRACT_DAMPING: f64 = 0.05;

/// Lever (m) turning the joint-space reflex's `‖Δq‖` into a distance when the point is unknown.
const REFLEX_LEVER: f64 = 0.5;

/// The reaction state of one run.
#[derive(Debug, Clone)]
pub struct Reaction {
    kind: ReactionKind,
    distance: f64,
    duration: f64,
    started: Option<f64>,
    q_hold: Vec<f64>,
    dq: Vec<f64>,
    ws: Workspace,
    jac: DMatrix<f64>,
    u: Vec<f64>,
    body_frames: Vec<usize>,
}

/// The minimum-jerk ramp `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` on `[0, 1]` and its first two derivatives
/// in `τ`.
fn min_jerk(tau: f64) -> (f64, f64, f64) {
    let x = tau.clamp(0.0, 1.0);
    if tau >= 1.0 {
        return (1.0, 0.0, 0.0);
    }
    let (x2, x3) = (x * x, x * x * x);
    (
        10.0 * x3 - 15.0 * x3 * x + 6.0 * x3 * x2,
        30.0 * x2 - 60.0 * x3 + 30.0 * x2 * x2,
        60.0 * x - 180.0 * x2 + 120.0 * x3,
    )
}

impl Reaction {
    /// A reaction of `kind` for `model` (the controller's nominal model); `distance` (m) and
    /// `duration` (s) are the retract's.
    pub fn new(model: &Model, kind: ReactionKind, distance: f64, duration: f64) -> Self {
        let n = model.dof();
        let body_frames = model
            .bodies()
            .iter()
            .map(|b| model.frame_id(&b.name).unwrap_or(0))
            .collect();
        Self {
            kind,
            distance,
            duration,
            started: None,
            q_hold: vec![0.0; n],
            dq: vec![0.0; n],
            ws: Workspace::new(model),
            jac: DMatrix::zeros(6, n),
            u: vec![0.0; n],
            body_frames,
        }
    }

    /// The kind.
    pub fn kind(&self) -> ReactionKind {
        self.kind
    }

    /// When the reaction started (s), if it has.
    pub fn started(&self) -> Option<f64> {
        self.started
    }

    /// The retract's joint displacement `Δq` (zero before a retract starts).
    pub fn retract_motion(&self) -> &[f64] {
        &self.dq
    }

    /// Starts the reaction at `t` (once: later calls do nothing), from the measured `q`, the
    /// estimator's contact estimate and its `τ̂_ext`. Returns whether it started now.
    pub fn trigger(
        &mut self,
        model: &Model,
        t: f64,
        q: &[f64],
        contact: Option<ContactEstimateInput>,
        tau_ext: &[f64],
    ) -> bool {
        if self.started.is_some() || self.kind == ReactionKind::None {
            return false;
        }
        self.started = Some(t);
        self.q_hold.copy_from_slice(q);
        self.dq.fill(0.0);
        if self.kind != ReactionKind::Retract {
            return true;
        }
        let located = contact.and_then(|c| {
            let p = c.point?;
            let norm = c.force.norm();
            (norm > 0.0 && norm.is_finite()).then_some((c.body, p, c.force / norm))
        });
        match located {
            Some((body, p, dir)) => {
                let pose = frame_jacobian(
                    model,
                    &mut self.ws,
                    q,
                    self.body_frames[body],
                    &mut self.jac,
                );
                let r = p - pose.trans;
                let n = model.dof();
                // J_p = J_v + J_ω × r, column by column (rows 0–2 of `jac`)
                for c in 0..n {
                    let w = Vector3::new(self.jac[(3, c)], self.jac[(4, c)], self.jac[(5, c)]);
                    let v = w.cross(&r);
                    for k in 0..3 {
                        self.jac[(k, c)] += v[k];
                    }
                }
                super::ik_velocity(
                    &self.jac,
                    &(dir * self.distance),
                    RETRACT_DAMPING,
                    &mut self.dq,
                );
            }
            None => {
                let norm = tau_ext.iter().map(|x| x * x).sum::<f64>().sqrt();
                if norm > 0.0 && norm.is_finite() {
                    let scale = self.distance / REFLEX_LEVER / norm;
                    for (d, t) in self.dq.iter_mut().zip(tau_ext) {
                        *d = t * scale;
                    }
                }
            }
        }
        true
    }

    /// While a stop or a retract is active, overwrites the joint reference with the reaction's
    /// (hold, or the ramp to `q_hold + Δq`) and returns `true`; otherwise leaves it.
    pub fn reference(
        &self,
        t: f64,
        q_ref: &mut [f64],
        qd_ref: &mut [f64],
        qdd_ref: &mut [f64],
    ) -> bool {
        let Some(t0) = self.started else {
            return false;
        };
        match self.kind {
            ReactionKind::Stop | ReactionKind::Retract => {
                let (s, sd, sdd) = if self.kind == ReactionKind::Retract && self.duration > 0.0 {
                    let (s, sd, sdd) = min_jerk((t - t0) / self.duration);
                    (s, sd / self.duration, sdd / (self.duration * self.duration))
                } else if self.kind == ReactionKind::Retract {
                    (1.0, 0.0, 0.0)
                } else {
                    (0.0, 0.0, 0.0)
                };
                for k in 0..q_ref.len() {
                    q_ref[k] = self.q_hold[k] + self.dq[k] * s;
                    qd_ref[k] = self.dq[k] * sd;
                    qdd_ref[k] = self.dq[k] * sdd;
                }
                true
            }
            ReactionKind::None | ReactionKind::Comply => false,
        }
    }

    /// While complying, the command `u = g(q)` at the measured `q` (nominal model); `None`
    /// otherwise. Allocates nothing.
    pub fn command(&mut self, model: &Model, q: &[f64]) -> Option<&[f64]> {
        if self.kind != ReactionKind::Comply || self.started.is_none() {
            return None;
        }
        gravity_torques(model, &mut self.ws, q, &mut self.u);
        Some(&self.u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::BuildOptions;

    fn planar() -> Model {
        let text = include_str!("../../robots/planar_2link.urdf");
        Model::from_urdf_str(text, "planar_2link.urdf", &BuildOptions::default()).unwrap()
    }

    #[test]
    fn min_jerk_starts_and_ends_at_rest() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0, 0.0));
        assert_eq!(min_jerk(1.5), (1.0, 0.0, 0.0));
        let (s, sd, _) = min_jerk(0.5);
        assert!((s - 0.5).abs() < 1e-12 && (sd - 1.875).abs() < 1e-12);
        // derivatives against finite differences
        let h = 1e-6;
        for x in [0.1, 0.37, 0.8] {
            let (a, ad, add) = min_jerk(x);
            let (b, bd, _) = min_jerk(x + h);
            assert!(((b - a) / h - ad).abs() < 1e-4);
            assert!(((bd - ad) / h - add).abs() < 1e-3);
        }
    }

    #[test]
    fn retract_moves_the_contact_point_along_the_force_by_the_distance() {
        let model = planar();
        let q = [0.4, 0.9];
        let tip = model.bodies().len() - 1;
        let mut ws = Workspace::new(&model);
        let mut jac = DMatrix::zeros(6, 2);
        let frame = model.frame_id(&model.bodies()[tip].name).unwrap();
        let pose = frame_jacobian(&model, &mut ws, &q, frame, &mut jac);
        // a point 0.3 m along link 2 (its x axis), pushed by the environment along world x
        let p = pose.trans + pose.rot * Vector3::new(0.3, 0.0, 0.0);
        let f = Vector3::new(12.0, 0.0, 0.0);
        let mut r = Reaction::new(&model, ReactionKind::Retract, 0.02, 0.2);
        let est = ContactEstimateInput {
            body: tip,
            point: Some(p),
            force: f,
        };
        assert!(r.trigger(&model, 1.0, &q, Some(est), &[0.0, 0.0]));
        assert!(!r.trigger(&model, 1.1, &q, Some(est), &[0.0, 0.0]), "once");
        // at the end of the ramp the point (fixed on link 2) has moved ≈ 2 cm along +x
        let (mut qr, mut qd, mut qdd) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        assert!(r.reference(1.2, &mut qr, &mut qd, &mut qdd));
        assert!(qd.iter().all(|v| v.abs() < 1e-12));
        let moved = frame_jacobian(&model, &mut ws, &qr, frame, &mut jac);
        let p_new = moved.trans + moved.rot * Vector3::new(0.3, 0.0, 0.0);
        let d = p_new - p;
        assert!((d.x - 0.02).abs() < 2e-3, "moved {d:?}");
        assert!(d.z.abs() < 2e-3, "moved {d:?}");
        // half way: half the motion, moving
        r.reference(1.1, &mut qr, &mut qd, &mut qdd);
        for k in 0..2 {
            assert!((qr[k] - q[k] - 0.5 * r.retract_motion()[k]).abs() < 1e-12);
        }
        assert!(qd.iter().any(|v| v.abs() > 1e-3));
    }

    #[test]
    fn stop_holds_and_comply_commands_gravity() {
        let model = planar();
        let q = [0.2, -0.5];
        let mut stop = Reaction::new(&model, ReactionKind::Stop, 0.0, 0.0);
        let (mut qr, mut qd, mut qdd) = ([9.0; 2], [9.0; 2], [9.0; 2]);
        assert!(
            !stop.reference(0.0, &mut qr, &mut qd, &mut qdd),
            "not before the trigger"
        );
        stop.trigger(&model, 0.5, &q, None, &[1.0, 0.0]);
        assert!(stop.reference(0.9, &mut qr, &mut qd, &mut qdd));
        assert_eq!((qr, qd, qdd), (q, [0.0; 2], [0.0; 2]));
        assert!(stop.command(&model, &q).is_none());
        let mut comply = Reaction::new(&model, ReactionKind::Comply, 0.0, 0.0);
        assert!(comply.command(&model, &q).is_none());
        comply.trigger(&model, 0.5, &q, None, &[1.0, 0.0]);
        let mut g = [0.0; 2];
        let mut ws = Workspace::new(&model);
        gravity_torques(&model, &mut ws, &q, &mut g);
        assert_eq!(comply.command(&model, &q).unwrap(), &g);
        assert!(!comply.reference(0.9, &mut qr, &mut qd, &mut qdd));
        let mut none = Reaction::new(&model, ReactionKind::None, 0.0, 0.0);
        assert!(!none.trigger(&model, 0.5, &q, None, &[1.0, 0.0]));
    }

    #[test]
    fn retract_without_a_point_follows_the_residual() {
        let model = planar();
        let mut r = Reaction::new(&model, ReactionKind::Retract, 0.05, 0.1);
        r.trigger(&model, 0.0, &[0.1, 0.2], None, &[3.0, 4.0]);
        let dq = r.retract_motion();
        assert!(
            (dq[0] - 0.06).abs() < 1e-12 && (dq[1] - 0.08).abs() < 1e-12,
            "{dq:?}"
        );
    }
}
