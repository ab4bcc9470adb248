//! The standard deviation of the estimated external torque, `tau_ext_sd.<joint>` of `estimate`
//! (issue 14, "Uncertainty"): how large a reading of τ̂_ext the fitted model's own error explains,
//! so that a user can tell a 0.5 N m contact from model error and noise (as KUKA's
//! `getForceInaccuracy` does).
//!
//! In free motion every estimated torque is model error plus noise. `identify` fits, per joint,
//! the variance of its residual as a function of the joint's speed, `σ_j² = c0_j + c1_j·q̇_j²`
//! (friction and unmodelled dynamics grow with speed; [`ResidualModel`], carried in the fit
//! JSON), and the estimator reports `σ_j` at each row from the measured q̇ (or q's difference
//! where the log has no q̇). Calibration (3σ exceeded on ≤ 1 % of free-motion samples) is checked
//! on held-out data, not assumed.

use serde::{Deserialize, Serialize};

/// The residual variance model of a fit, per joint (the JSON field `tau_ext_sd` of
/// `identify --json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResidualModel {
    /// The coordinates, in order.
    pub joints: Vec<String>,
    /// `c0` per joint: the variance at rest (N² m² or N²).
    pub variance_at_rest: Vec<f64>,
    /// `c1` per joint: the variance's growth with the squared speed (N² m² s² / rad², ...).
    pub variance_per_speed2: Vec<f64>,
}

impl ResidualModel {
    /// Checks the model against the estimator's coordinates.
    ///
    /// # Errors
    /// A message naming the mismatch (joint names, lengths, a negative or non-finite entry).
    pub fn check(&self, joints: &[String]) -> Result<(), String> {
        if self.joints != joints {
            return Err(format!(
                "tau_ext_sd: fitted for joints [{}], the model has [{}]",
                self.joints.join(", "),
                joints.join(", ")
            ));
        }
        let n = joints.len();
        if self.variance_at_rest.len() != n || self.variance_per_speed2.len() != n {
            return Err(format!("tau_ext_sd: expected {n} entries per list"));
        }
        let ok = |v: &f64| v.is_finite() && *v >= 0.0;
        if !self.variance_at_rest.iter().all(ok) || !self.variance_per_speed2.iter().all(ok) {
            return Err("tau_ext_sd: variances must be finite and >= 0".into());
        }
        Ok(())
    }
}

/// `σ_j(q̇)` at each estimator row: allocation-free once built.
#[derive(Clone, Debug)]
pub struct TauExtSd {
    model: ResidualModel,
    /// The previous row's time and q (for the speed when the log has no q̇).
    prev: Option<(f64, Vec<f64>)>,
    sd: Vec<f64>,
}

impl TauExtSd {
    /// The estimator side of a fitted [`ResidualModel`].
    pub fn new(model: ResidualModel) -> Self {
        let n = model.joints.len();
        Self {
            model,
            prev: None,
            sd: vec![0.0; n],
        }
    }

    /// The standard deviation of each joint's τ̂_ext at this row (`dq`: measured velocities, or
    /// `None` to difference q).
    pub fn step(&mut self, t: f64, q: &[f64], dq: Option<&[f64]>) -> &[f64] {
        let n = self.sd.len();
        for j in 0..n {
            let v = match (dq, &self.prev) {
                (Some(dq), _) => dq[j],
                (None, Some((t0, q0))) if t > *t0 => (q[j] - q0[j]) / (t - t0),
                _ => 0.0,
            };
            let var = self.model.variance_at_rest[j] + self.model.variance_per_speed2[j] * v * v;
            self.sd[j] = var.max(0.0).sqrt();
        }
        match &mut self.prev {
            Some((t0, q0)) => {
                *t0 = t;
                q0.copy_from_slice(q);
            }
            None => self.prev = Some((t, q.to_vec())),
        }
        &self.sd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sd_grows_with_speed_from_measured_or_differenced_velocity() {
        let m = ResidualModel {
            joints: vec!["a".into(), "b".into()],
            variance_at_rest: vec![0.01, 0.04],
            variance_per_speed2: vec![0.03, 0.0],
        };
        assert!(m.check(&["a".into(), "b".into()]).is_ok());
        assert!(m.check(&["a".into()]).is_err());
        let mut sd = TauExtSd::new(m);
        let s = sd.step(0.0, &[0.0, 0.0], Some(&[1.0, 2.0])).to_vec();
        assert!((s[0] - 0.2).abs() < 1e-12 && (s[1] - 0.2).abs() < 1e-12);
        // differenced: q moved 0.002 in 1 ms = 2 rad/s
        sd.step(1.0, &[0.0, 0.0], None);
        let s = sd.step(1.001, &[0.002, 0.0], None);
        assert!((s[0] - (0.01f64 + 0.03 * 4.0).sqrt()).abs() < 1e-9, "{s:?}");
    }
}
