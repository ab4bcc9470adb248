//! The contact gate (design.md, step 4): decides whether the residual shows a contact, and keeps
//! what adaptation learnt before it was seen from staying in θ.
//!
//! A fast law (RLS settles in milliseconds) would learn a contact's first milliseconds into θ
//! before any detector could see it. So the gate's residual is computed with a **delayed**
//! parameter snapshot (the oldest of a ring taken every [`SNAPSHOT_EVERY_S`] while learning, i.e.
//! about [`SNAPSHOTS`]·10 ms old), fed to a [`ContactDetector`]; at the onset of a contact the
//! adapter is restored to that snapshot.

use super::adapt::{Adapter, ContactDetector};
use nalgebra::{DMatrix, DVector};

/// Time between parameter snapshots while learning (s).
pub const SNAPSHOT_EVERY_S: f64 = 0.01;
/// Number of snapshots in the ring (the delay is about `SNAPSHOTS · SNAPSHOT_EVERY_S`).
pub const SNAPSHOTS: usize = 16;

/// What the gate decided on one tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct GateState {
    /// A contact is declared.
    pub contact: bool,
    /// It was declared on this tick (the onset).
    pub onset: bool,
}

/// Detector + snapshot ring + restore. Allocates in `new` only.
#[derive(Debug, Clone)]
pub struct ContactGate {
    detector: ContactDetector,
    fresh: ContactDetector,
    theta: Vec<DVector<f64>>,
    cov: Vec<DMatrix<f64>>,
    head: usize,
    count: usize,
    since: f64,
}

impl ContactGate {
    /// A gate around `detector`, its ring filled with the starting `theta0` and covariance `p0`.
    pub fn new(detector: ContactDetector, theta0: &DVector<f64>, p0: &DMatrix<f64>) -> Self {
        Self {
            fresh: detector.clone(),
            detector,
            theta: vec![theta0.clone(); SNAPSHOTS],
            cov: vec![p0.clone(); SNAPSHOTS],
            head: 0,
            count: 0,
            since: 0.0,
        }
    }

    /// Back to the state of [`new`](Self::new) with `theta0`, `p0`. Allocates nothing.
    pub fn reset(&mut self, theta0: &DVector<f64>, p0: &DMatrix<f64>) {
        self.detector.clone_from(&self.fresh);
        for (t, c) in self.theta.iter_mut().zip(self.cov.iter_mut()) {
            t.copy_from(theta0);
            c.copy_from(p0);
        }
        self.head = 0;
        self.count = 0;
        self.since = 0.0;
    }

    fn oldest(&self) -> usize {
        if self.count < SNAPSHOTS {
            0
        } else {
            self.head
        }
    }

    /// The delayed parameters the gate's residual is computed with.
    pub fn reference_theta(&self) -> &DVector<f64> {
        &self.theta[self.oldest()]
    }

    /// Feeds `‖τ̃‖` at [`reference_theta`](Self::reference_theta) over a step of `h` seconds
    /// (`first`: the first sample, never a contact).
    pub fn update(&mut self, h: f64, first: bool, residual_norm: f64) -> GateState {
        let was = self.detector.in_contact();
        let contact = if first {
            false
        } else {
            self.detector.update(h, residual_norm)
        };
        GateState {
            contact,
            onset: contact && !was,
        }
    }

    /// Undoes what the adapter learnt since the delayed snapshot.
    pub fn restore(&self, adapter: &mut Adapter) {
        let o = self.oldest();
        adapter.restore(&self.theta[o], &self.cov[o]);
    }

    /// After a learning step of `h` seconds: takes a snapshot when one is due.
    pub fn record(&mut self, h: f64, adapter: &Adapter) {
        self.since += h;
        if self.since >= SNAPSHOT_EVERY_S {
            self.since = 0.0;
            self.theta[self.head].copy_from(&adapter.theta);
            // the gradient law never changes the covariance: every snapshot of it is still the
            // starting one (the copy would be 5 040 numbers every 10 ms on the Panda's
            // inertial map, for nothing)
            if adapter.uses_covariance() {
                self.cov[self.head].copy_from(adapter.covariance());
            }
            self.head = (self.head + 1) % SNAPSHOTS;
            self.count = (self.count + 1).min(SNAPSHOTS);
        }
    }

    /// Whether a contact is declared.
    pub fn in_contact(&self) -> bool {
        self.detector.in_contact()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::params::ParamMap;
    use crate::model::{BuildOptions, Model};
    use crate::observer::adapt::Method;

    fn adapter() -> Adapter {
        let urdf = r#"<robot name="p"><link name="base"/>
          <link name="arm"><inertial><origin xyz="0 0 -0.5"/><mass value="2"/>
            <inertia ixx="0.1" iyy="0.1" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
          <joint name="hinge" type="continuous"><parent link="base"/><child link="arm"/>
            <axis xyz="1 0 0"/></joint></robot>"#;
        let model = Model::from_urdf_str(urdf, "p.urdf", &BuildOptions::default()).unwrap();
        let map = ParamMap::masses(&model);
        let theta0 = map.nominal.clone();
        Adapter::new(map, theta0, 1, Method::Rls, 30.0, 1.0)
    }

    /// A residual step after the arming time is a contact onset; the restore brings back the
    /// parameters of the delayed snapshot, not the latest ones.
    #[test]
    fn onset_restores_the_delayed_snapshot() {
        let mut ad = adapter();
        let theta0 = ad.theta.clone();
        let mut gate = ContactGate::new(
            ContactDetector::new(4.0, 0.05, 0.1),
            &theta0,
            ad.covariance(),
        );
        let h = 1e-3;
        assert!(
            !gate.update(h, true, 10.0).contact,
            "never at the first sample"
        );
        let mut onset_at = None;
        for k in 1..1000 {
            // θ drifts while learning: the ring keeps older values
            ad.theta[0] = 2.0 + k as f64 * 1e-3;
            gate.record(h, &ad);
            let r = if k >= 600 { 5.0 } else { 0.01 };
            let s = gate.update(h, false, r);
            if s.onset {
                onset_at = Some(k);
                break;
            }
            assert!(!s.contact);
        }
        let k = onset_at.expect("a 500× residual step is a contact");
        assert!((600..620).contains(&k), "onset at {k}");
        let delayed = gate.reference_theta()[0];
        // about SNAPSHOTS · 10 ms behind the latest value
        let lag = ad.theta[0] - delayed;
        assert!((0.14..0.19).contains(&lag), "snapshot lag {lag}");
        gate.restore(&mut ad);
        assert_eq!(ad.theta[0], delayed);
        assert!(gate.in_contact());
        // reset: the ring holds θ0 again and the detector starts over
        gate.reset(&theta0, ad.covariance());
        assert_eq!(gate.reference_theta(), &theta0);
        assert!(!gate.in_contact());
    }

    /// Before the detector is armed, nothing is a contact, however large.
    #[test]
    fn unarmed_gate_declares_nothing() {
        let ad = adapter();
        let mut gate = ContactGate::new(
            ContactDetector::new(4.0, 0.05, 1.0),
            &ad.theta,
            ad.covariance(),
        );
        gate.update(1e-3, true, 0.0);
        for _ in 0..900 {
            assert!(!gate.update(1e-3, false, 100.0).contact);
        }
    }
}
