//! The bandwidth chooser: the observers' low-pass cutoff chosen from the data during a warm-up,
//! fanned out to every filter, and the warm-up replayed at the chosen cutoff so that the run is
//! exactly the run with that cutoff given (issue 12).
//!
//! During the first `warmup` samples the noise on the measured velocity is estimated
//! ([`NoiseEstimator`], at the samples' actual times: a jittered log is not read as noisy,
//! issue 14 fault 1) and the cutoff follows the rule of [`default_cutoff`] (provisional
//! estimates). When the warm-up ends, the estimator restarts from its first sample and replays the
//! recorded warm-up ([`WarmupLog`]) at the final cutoff: from then on every output is bit for bit
//! that of a run with `cutoff_hz` set to the reported value. The warm-up's own outputs were
//! emitted before the choice and stay provisional (a causal estimator cannot know the future).

use super::filter::FilterOrder;
use super::noise::{default_cutoff, NoiseEstimator, MAX_CUTOFF_HZ};

/// Chooses the cutoff (or keeps a given one). Allocates in `new` only.
#[derive(Debug, Clone)]
pub struct BandwidthChooser {
    auto: bool,
    warmup: usize,
    order: FilterOrder,
    cutoff_hz: f64,
    noise: NoiseEstimator,
    seen: usize,
    first_t: f64,
    last_t: f64,
    ended: bool,
}

impl BandwidthChooser {
    /// A chooser for `n` joints: `cutoff_hz = Some(f)` keeps `f`; `None` chooses it over the first
    /// `warmup` samples (starting from [`MAX_CUTOFF_HZ`]).
    pub fn new(n: usize, cutoff_hz: Option<f64>, order: FilterOrder, warmup: usize) -> Self {
        let auto = cutoff_hz.is_none();
        Self {
            auto,
            warmup,
            order,
            cutoff_hz: cutoff_hz.unwrap_or(MAX_CUTOFF_HZ),
            noise: NoiseEstimator::new(if auto { n } else { 0 }),
            seen: 0,
            first_t: 0.0,
            last_t: 0.0,
            ended: false,
        }
    }

    /// Whether the cutoff is chosen from the data.
    pub fn is_auto(&self) -> bool {
        self.auto
    }

    /// Number of warm-up samples.
    pub fn warmup(&self) -> usize {
        self.warmup
    }

    /// Whether the next sample is still part of the warm-up.
    pub fn choosing(&self) -> bool {
        self.auto && self.seen < self.warmup
    }

    /// Whether the last sample completed the warm-up (true once: the call clears it).
    pub fn take_chosen(&mut self) -> bool {
        std::mem::take(&mut self.ended)
    }

    /// The mean sampling step of the warm-up so far (s; 0 before the second sample).
    pub fn mean_step(&self) -> f64 {
        if self.seen < 2 {
            0.0
        } else {
            (self.last_t - self.first_t) / (self.seen - 1) as f64
        }
    }

    /// Feeds one warm-up sample: its time and measured velocity. Returns the new cutoff when it
    /// changed.
    pub fn update(&mut self, t: f64, qd: &[f64]) -> Option<f64> {
        if !self.choosing() {
            return None;
        }
        if self.seen == 0 {
            self.first_t = t;
        }
        self.last_t = t;
        self.seen += 1;
        self.ended = self.seen == self.warmup;
        // the noise is only needed to choose the bandwidth (a running median: not free)
        self.noise.push_at(t, qd);
        if self.seen < 2 {
            return None;
        }
        // the mean step, not the last one: a jittered or dropped row must not move the cutoff
        let (hz, _) = default_cutoff(self.noise.sigma_max(), self.mean_step());
        if (hz - self.cutoff_hz).abs() < 1e-12 {
            return None;
        }
        self.cutoff_hz = hz;
        Some(hz)
    }

    /// The cutoff in use (Hz).
    pub fn cutoff_hz(&self) -> f64 {
        self.cutoff_hz
    }

    /// The filter order.
    pub fn order(&self) -> FilterOrder {
        self.order
    }

    /// The velocity noise measured so far (largest over joints).
    pub fn sigma_max(&self) -> f64 {
        self.noise.sigma_max()
    }
}

/// The samples of the warm-up, kept to be replayed at the chosen cutoff. Allocates in `new` only.
#[derive(Debug, Clone, Default)]
pub struct WarmupLog {
    n: usize,
    t: Vec<f64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
}

impl WarmupLog {
    /// Room for `samples` samples of `n` joints.
    pub fn new(n: usize, samples: usize) -> Self {
        Self {
            n,
            t: Vec::with_capacity(samples),
            q: Vec::with_capacity(samples * n),
            qd: Vec::with_capacity(samples * n),
            tau: Vec::with_capacity(samples * n),
        }
    }

    /// Records a sample (within the capacity of `new`: no allocation).
    pub fn push(&mut self, t: f64, q: &[f64], qd: &[f64], tau: &[f64]) {
        if self.t.len() == self.t.capacity() {
            return;
        }
        self.t.push(t);
        self.q.extend_from_slice(q);
        self.qd.extend_from_slice(qd);
        self.tau.extend_from_slice(tau);
    }

    /// Number of samples held.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether no sample is held.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Sample `i`: `(t, q, q̇, τ)`.
    pub fn get(&self, i: usize) -> (f64, &[f64], &[f64], &[f64]) {
        let r = i * self.n..(i + 1) * self.n;
        (
            self.t[i],
            &self.q[r.clone()],
            &self.qd[r.clone()],
            &self.tau[r],
        )
    }

    /// Forgets every sample, keeping the buffers.
    pub fn clear(&mut self) {
        self.t.clear();
        self.q.clear();
        self.qd.clear();
        self.tau.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn a_given_cutoff_is_kept() {
        let mut c = BandwidthChooser::new(2, Some(25.0), FilterOrder::Second, 200);
        assert!(!c.choosing() && !c.is_auto());
        assert_eq!(c.update(1e-3, &[1.0, 2.0]), None);
        assert_eq!(c.cutoff_hz(), 25.0);
        assert!(!c.take_chosen());
    }

    /// Noisy velocity (1e-3 rad/s at 1 kHz): the chooser ends where the rule puts that noise, and
    /// reports the end of the warm-up exactly once.
    #[test]
    fn warm_up_ends_at_the_rule_for_the_measured_noise() {
        let mut rng = StdRng::seed_from_u64(4);
        let noise = Normal::new(0.0, 1e-3).unwrap();
        let w = 500;
        let mut c = BandwidthChooser::new(1, None, FilterOrder::Second, w);
        let mut ends = 0;
        for k in 0..2 * w {
            let t = k as f64 * 1e-3;
            c.update(t, &[t.sin() + noise.sample(&mut rng)]);
            ends += usize::from(c.take_chosen());
            assert_eq!(c.choosing(), k + 1 < w);
        }
        assert_eq!(ends, 1, "the end of the warm-up is seen once");
        let expect = default_cutoff(c.sigma_max(), 1e-3).0;
        assert!((c.mean_step() - 1e-3).abs() < 1e-15);
        assert_eq!(c.cutoff_hz(), expect);
        assert!((c.cutoff_hz() - 10.0).abs() < 1.5, "{}", c.cutoff_hz());
    }

    #[test]
    fn the_log_replays_what_it_recorded() {
        let mut log = WarmupLog::new(2, 3);
        for k in 0..5 {
            let x = k as f64;
            log.push(x, &[x, -x], &[2.0 * x, 0.0], &[1.0, x * x]);
        }
        assert_eq!(log.len(), 3, "no growth beyond the capacity");
        let (t, q, qd, tau) = log.get(2);
        assert_eq!(
            (t, q, qd, tau),
            (2.0, &[2.0, -2.0][..], &[4.0, 0.0][..], &[1.0, 4.0][..])
        );
        log.clear();
        assert!(log.is_empty());
    }
}
