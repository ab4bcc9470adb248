//! A run's metrics (interfaces.md, `summary.json`) as running sums over its ticks, and the
//! bounded copy of the series its figures draw: nothing here grows with the run's duration
//! beyond [`MAX_PLOT_SAMPLES`] ticks.

use super::run::{RunInfo, Tick, Trace};
use super::sweep::SweepRun;
use super::ScenarioError;
use crate::model::Model;

/// Samples where the translational Jacobian is worse conditioned than this (m) are left out of
/// the force error (interfaces.md).
pub const SIGMA_EXCLUDE: f64 = 0.1;

/// Most ticks the figures keep: a longer run keeps every k-th tick (and its last). The figures
/// decimate further to draw ([`crate::plot::MAX_POINTS`]); this bounds what is held in memory
/// (the built-in scenarios, ≤ 12 001 ticks, keep every tick).
pub const MAX_PLOT_SAMPLES: usize = 20_000;

/// Whether a force acts (any component non-zero).
pub(super) fn force_on(f: &[f64; 3]) -> bool {
    f.iter().any(|v| *v != 0.0)
}

/// Sums over a window of ticks: a fixed `[t0, t1]`, or — when it is known only once the run
/// ended — the span from the first to the last tick where the true force acts (the sums are
/// kept up to the latest such tick).
#[derive(Debug, Clone)]
pub(crate) struct Windowed<T: Clone> {
    fixed: Option<[f64; 2]>,
    started: bool,
    running: T,
    committed: T,
}

impl<T: Clone> Windowed<T> {
    /// Sums over `fixed`, or over the force's span when `None`, starting from `zero`.
    pub(crate) fn new(fixed: Option<[f64; 2]>, zero: T) -> Self {
        Self {
            fixed,
            started: false,
            running: zero.clone(),
            committed: zero,
        }
    }

    /// Adds tick `t` (through `add`) if it is in the window; `on`: the true force acts at it.
    pub(crate) fn push(&mut self, t: f64, on: bool, add: impl FnOnce(&mut T)) {
        match self.fixed {
            Some(w) => {
                if t >= w[0] && t <= w[1] {
                    add(&mut self.running);
                }
            }
            None => {
                self.started |= on;
                if self.started {
                    add(&mut self.running);
                    if on {
                        // same length: no allocation
                        self.committed.clone_from(&self.running);
                    }
                }
            }
        }
    }

    /// Whether the force's span has begun (always `false` for a fixed window).
    pub(crate) fn started(&self) -> bool {
        self.started
    }

    /// The sums over the window.
    pub(crate) fn value(&self) -> &T {
        if self.fixed.is_some() {
            &self.running
        } else {
            &self.committed
        }
    }
}

/// The force metrics over the window where a force acts.
#[derive(Debug, Clone, Copy)]
pub struct ForceMetrics {
    /// RMS of ‖f̂ − f‖ over kept samples (N).
    pub rmse_n: f64,
    /// Largest ‖f̂ − f‖ over kept samples (N).
    pub max_err_n: f64,
    /// RMS of ‖f‖ over kept samples (N).
    pub rms_force_n: f64,
    /// Window.
    pub window: [f64; 2],
    /// RMS over samples and joints of τ̂_ext − τ_ext (N m).
    pub tau_ext_rmse_nm: f64,
    /// RMS of τ_ext (N m).
    pub tau_ext_rms_nm: f64,
    /// Fraction of samples left out near singularities.
    pub excluded_fraction: f64,
}

/// The running sums of [`ForceMetrics`].
#[derive(Debug, Clone, Copy, Default)]
struct ForceSums {
    se: f64,
    sf: f64,
    maxe: f64,
    kept: usize,
    total: usize,
    st: f64,
    stt: f64,
    nt: usize,
}

impl ForceSums {
    fn add(&mut self, k: &Tick) {
        self.add_parts(
            k.tau_ext_hat,
            k.tau_ext_true,
            k.f_hat,
            k.f_true,
            k.sigma_min,
        );
    }

    fn add_parts(
        &mut self,
        tau_ext_hat: &[f64],
        tau_ext_true: &[f64],
        f_hat: [f64; 3],
        f_true: [f64; 3],
        sigma_min: f64,
    ) {
        self.total += 1;
        for (hat, tru) in tau_ext_hat.iter().zip(tau_ext_true) {
            let d = hat - tru;
            self.st += d * d;
            self.stt += tru.powi(2);
            self.nt += 1;
        }
        if sigma_min < SIGMA_EXCLUDE {
            return;
        }
        self.kept += 1;
        let (a, b) = (f_hat, f_true);
        let e2 = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>();
        self.se += e2;
        self.sf += (0..3).map(|i| b[i] * b[i]).sum::<f64>();
        self.maxe = self.maxe.max(e2.sqrt());
    }

    /// The metrics of interfaces.md over `window`.
    fn metrics(&self, window: [f64; 2]) -> ForceMetrics {
        let rms = |s: f64, n: usize| {
            if n > 0 {
                (s / n as f64).sqrt()
            } else {
                f64::NAN
            }
        };
        ForceMetrics {
            rmse_n: rms(self.se, self.kept),
            max_err_n: self.maxe,
            rms_force_n: rms(self.sf, self.kept),
            window,
            tau_ext_rmse_nm: rms(self.st, self.nt),
            tau_ext_rms_nm: rms(self.stt, self.nt),
            excluded_fraction: if self.total > 0 {
                1.0 - self.kept as f64 / self.total as f64
            } else {
                0.0
            },
        }
    }
}

/// The force metrics of interfaces.md over `window`, from an in-memory [`Trace`] (the same sums
/// `simulate` keeps as it runs).
pub fn force_metrics(tr: &Trace, window: [f64; 2]) -> ForceMetrics {
    let n = tr.info.joints.len();
    let mut s = ForceSums::default();
    for (k, &t) in tr.t.iter().enumerate() {
        if t >= window[0] && t <= window[1] {
            let r = k * n..(k + 1) * n;
            s.add_parts(
                &tr.tau_ext_hat[r.clone()],
                &tr.tau_ext_true[r],
                tr.f_hat[k],
                tr.f_true[k],
                tr.sigma_min[k],
            );
        }
    }
    s.metrics(window)
}

/// Hybrid-task metrics (worst over the force steps).
#[derive(Debug, Clone, Copy)]
pub struct HybridMetrics {
    /// RMS of f − f_ref along the normal over the whole task after the first step (N).
    pub force_rmse_n: f64,
    /// Worst overshoot beyond the new level, % of the step.
    pub overshoot_pct: f64,
    /// Worst 10–90 % rise time (s).
    pub rise_time_s: f64,
    /// Worst mean |f − f_ref| over the last 10 % of a step (N).
    pub steady_error_n: f64,
    /// The same, in % of that step.
    pub steady_error_pct: f64,
    /// RMS tool position error along the motion-controlled directions (m).
    pub position_rmse_m: f64,
}

/// One force step of the hybrid task, scored as the ticks of `[t0, t1)` come.
#[derive(Debug, Clone)]
struct StepScore {
    t0: f64,
    t1: f64,
    level: f64,
    prev_level: f64,
    delta: f64,
    t10: Option<f64>,
    t90: Option<f64>,
    peak: f64,
    tail_sum: f64,
    tail_n: usize,
}

/// The running form of [`HybridMetrics`], from the true contact force.
#[derive(Debug, Clone)]
struct HybridScore {
    normal: [f64; 3],
    t_first: f64,
    steps: Vec<StepScore>,
    sf: f64,
    nf: usize,
    sp: f64,
    ticks: usize,
}

impl HybridScore {
    /// The steps that are scored: a step changes the level and has ticks in `[t0, t1)`, `t1`
    /// the next step's start or the last tick (computed from the run's tick times up front, so
    /// each step's `prev_level` is the level of the last scored step before it).
    fn new(info: &RunInfo, steps: &[[f64; 2]]) -> Option<Self> {
        let normal = info.normal?;
        let first = steps.first()?;
        let last_k = info.ticks.checked_sub(1)?;
        let t_end = info.tick_time(last_k);
        let has_tick = |t0: f64, t1: f64| {
            // the first tick at or after t0, as the run computes tick times
            let mut k = ((t0 / info.dt).floor().max(1.0) as usize).saturating_sub(1);
            while k <= last_k && info.tick_time(k) < t0 {
                k += 1;
            }
            k <= last_k && info.tick_time(k) >= t0 && info.tick_time(k) < t1
        };
        let mut scored = Vec::new();
        let mut prev_level = 0.0;
        for (i, s) in steps.iter().enumerate() {
            let (t0, level) = (s[0], s[1]);
            let t1 = steps.get(i + 1).map(|x| x[0]).unwrap_or(t_end);
            let delta = level - prev_level;
            if delta.abs() < 1e-12 || !has_tick(t0, t1) {
                continue;
            }
            scored.push(StepScore {
                t0,
                t1,
                level,
                prev_level,
                delta,
                t10: None,
                t90: None,
                peak: f64::NEG_INFINITY,
                tail_sum: 0.0,
                tail_n: 0,
            });
            prev_level = level;
        }
        Some(Self {
            normal,
            t_first: first[0],
            steps: scored,
            sf: 0.0,
            nf: 0,
            sp: 0.0,
            ticks: 0,
        })
    }

    fn along(&self, v: &[f64; 3]) -> f64 {
        let nrm = self.normal;
        v[0] * nrm[0] + v[1] * nrm[1] + v[2] * nrm[2]
    }

    fn add(&mut self, k: &Tick) {
        let t = k.t;
        let x = self.along(&k.f_true);
        for s in &mut self.steps {
            if !(t >= s.t0 && t < s.t1) {
                continue;
            }
            let rel = (x - s.prev_level) / s.delta;
            if s.t10.is_none() && rel >= 0.1 {
                s.t10 = Some(t);
            }
            if s.t90.is_none() && rel >= 0.9 {
                s.t90 = Some(t);
            }
            s.peak = s.peak.max(rel);
            if t >= s.t1 - 0.1 * (s.t1 - s.t0) {
                s.tail_sum += (x - s.level).abs();
                s.tail_n += 1;
            }
        }
        // position error along the motion-controlled directions: remove the normal component
        let nrm = self.normal;
        let d = [0, 1, 2].map(|i| k.tool_pos[i] - k.path_ref[i]);
        let dn = d[0] * nrm[0] + d[1] * nrm[1] + d[2] * nrm[2];
        let tang2 = d.iter().map(|x| x * x).sum::<f64>() - dn * dn;
        self.sp += tang2.max(0.0);
        if t >= self.t_first {
            let f_ref = k.f_ref.unwrap_or_default();
            self.sf += (x - self.along(&f_ref)).powi(2);
            self.nf += 1;
        }
        self.ticks += 1;
    }

    fn metrics(&self) -> Option<HybridMetrics> {
        if self.ticks == 0 {
            return None;
        }
        let (mut over, mut rise, mut steady, mut steady_pct) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for s in &self.steps {
            rise = rise.max(match (s.t10, s.t90) {
                (Some(a), Some(b)) => b - a,
                _ => f64::INFINITY,
            });
            over = over.max(((s.peak - 1.0) * 100.0).max(0.0));
            let mean = if s.tail_n > 0 {
                s.tail_sum / s.tail_n as f64
            } else {
                f64::NAN
            };
            steady = steady.max(mean);
            steady_pct = steady_pct.max(100.0 * mean / s.delta.abs());
        }
        Some(HybridMetrics {
            force_rmse_n: (self.sf / self.nf.max(1) as f64).sqrt(),
            overshoot_pct: over,
            rise_time_s: rise,
            steady_error_n: steady,
            steady_error_pct: steady_pct,
            position_rmse_m: (self.sp / self.ticks.max(1) as f64).sqrt(),
        })
    }
}

/// The ticks the figures draw: every `stride`-th tick and the last (all of them up to
/// [`MAX_PLOT_SAMPLES`]).
#[derive(Debug, Clone, Default)]
pub struct PlotCopy {
    stride: usize,
    last_k: usize,
    /// Times.
    pub t: Vec<f64>,
    /// Adapted parameters (`np` per sample).
    pub theta: Vec<f64>,
    /// DOB output τ̂_d (`n` per sample).
    pub tau_d_hat: Vec<f64>,
    /// Observer-estimator output τ̂_d,model (`n` per sample).
    pub tau_d_model: Vec<f64>,
    /// True force.
    pub f_true: Vec<[f64; 3]>,
    /// Estimated force.
    pub f_hat: Vec<[f64; 3]>,
    /// Force reference (hybrid task).
    pub f_ref: Vec<[f64; 3]>,
}

impl PlotCopy {
    fn new(info: &RunInfo) -> Self {
        let stride = info.ticks.div_ceil(MAX_PLOT_SAMPLES).max(1);
        let cap = info.ticks.div_ceil(stride) + 1;
        let (n, np) = (info.joints.len(), info.param_names.len());
        Self {
            stride,
            last_k: info.ticks.saturating_sub(1),
            t: Vec::with_capacity(cap),
            theta: Vec::with_capacity(cap * np),
            tau_d_hat: Vec::with_capacity(cap * n),
            tau_d_model: Vec::with_capacity(cap * n),
            f_true: Vec::with_capacity(cap),
            f_hat: Vec::with_capacity(cap),
            f_ref: Vec::with_capacity(if info.normal.is_some() { cap } else { 0 }),
        }
    }

    fn add(&mut self, k: &Tick) {
        if !k.k.is_multiple_of(self.stride) && k.k != self.last_k {
            return;
        }
        self.t.push(k.t);
        self.theta.extend_from_slice(k.theta);
        self.tau_d_hat.extend_from_slice(k.tau_d_hat);
        self.tau_d_model.extend_from_slice(k.tau_d_model);
        self.f_true.push(k.f_true);
        self.f_hat.push(k.f_hat);
        if let Some(f) = k.f_ref {
            self.f_ref.push(f);
        }
    }

    /// Column `j` of a series with `width` values per sample.
    pub(super) fn col(&self, v: &[f64], width: usize, j: usize) -> Vec<f64> {
        (0..self.t.len()).map(|s| v[s * width + j]).collect()
    }
}

/// What a run's metrics and figures need, accumulated tick by tick.
#[derive(Debug, Default)]
pub struct RunStats {
    hybrid_steps: Option<Vec<[f64; 2]>>,
    ticks: usize,
    first_t: f64,
    last_t: f64,
    /// First and last time the true force acts (`None`: never).
    pub(super) force_span: Option<[f64; 2]>,
    /// Per axis: whether the true force is ever non-zero, whether the estimate ever exceeds 1 mN.
    pub(super) axis_used: [bool; 3],
    force: Option<Windowed<ForceSums>>,
    /// The time from which every parameter stays within 2 % (`pending`: the last tick was out).
    settle: Option<f64>,
    settle_pending: bool,
    pub(super) theta_last: Vec<f64>,
    param_true: Vec<f64>,
    hybrid: Option<HybridScore>,
    pub(super) collision: Option<super::collision::CollisionStats>,
    pub(super) energy: Option<[f64; 2]>,
    /// The arm figure's contacts (with the in-loop pipeline): estimates and truth.
    pub(super) episodes: Option<crate::plot_contact::ContactEpisodes>,
    /// The figures' copy.
    pub plot: PlotCopy,
    sweep: Option<SweepRun>,
    sweep_model: Option<Model>,
}

impl RunStats {
    /// Stats for a run with the hybrid task's force steps `hybrid_steps`; with `sweep_model`
    /// (the nominal model), also replays the measured log at every cutoff of the sweep as the
    /// run goes ([`super::sweep`]).
    pub fn new(hybrid_steps: Option<&[[f64; 2]]>, sweep_model: Option<Model>) -> Self {
        Self {
            hybrid_steps: hybrid_steps.map(<[_]>::to_vec),
            sweep_model,
            ..Self::default()
        }
    }

    pub(super) fn start(&mut self, info: &RunInfo, duration: f64) -> Result<(), ScenarioError> {
        self.force = Some(Windowed::new(info.force_window, ForceSums::default()));
        self.theta_last = vec![0.0; info.param_names.len()];
        self.param_true.clone_from(&info.param_true);
        self.hybrid = self
            .hybrid_steps
            .as_deref()
            .and_then(|s| HybridScore::new(info, s));
        self.collision = (info.has_pipeline && info.has_obstacles)
            .then(|| super::collision::CollisionStats::new(info));
        self.plot = PlotCopy::new(info);
        self.episodes = info
            .has_pipeline
            .then(|| crate::plot_contact::ContactEpisodes::new(info.joints.len()));
        if let Some(model) = self.sweep_model.take() {
            self.sweep = Some(SweepRun::new(info, &model, duration)?);
        }
        Ok(())
    }

    pub(super) fn add(&mut self, k: &Tick) -> Result<(), ScenarioError> {
        if self.ticks == 0 {
            self.first_t = k.t;
        }
        self.ticks += 1;
        self.last_t = k.t;
        let on = force_on(&k.f_true);
        if on {
            let first = self.force_span.map_or(k.t, |s| s[0]);
            self.force_span = Some([first, k.t]);
        }
        for a in 0..3 {
            self.axis_used[a] |= k.f_true[a] != 0.0 || k.f_hat[a].abs() > 1e-3;
        }
        if let Some(f) = self.force.as_mut() {
            f.push(k.t, on, |s| s.add(k));
        }
        let out = k
            .theta
            .iter()
            .zip(&self.param_true)
            .any(|(th, tv)| (th - tv).abs() > 0.02 * tv.abs());
        if out {
            self.settle = None;
            self.settle_pending = true;
        } else if self.settle_pending || self.ticks == 1 {
            self.settle = Some(k.t);
            self.settle_pending = false;
        }
        self.theta_last.copy_from_slice(k.theta);
        if let Some(h) = self.hybrid.as_mut() {
            h.add(k);
        }
        if let Some(c) = self.collision.as_mut() {
            c.add(k);
        }
        if let Some(e) = k.energy {
            self.energy = Some([self.energy.map_or(e, |x| x[0]), e]);
        }
        self.plot.add(k);
        if let (Some(e), Some(est)) = (self.episodes.as_mut(), k.located) {
            e.add(k.t, k.q, est, k.contact_true.map(|c| (c.point, c.force)));
        }
        if let Some(s) = self.sweep.as_mut() {
            s.add(k, on)?;
        }
        Ok(())
    }

    /// The x window of Fig. 8: while the external force acts (the paper's 6–12 s on
    /// `paper-force`), so that the learning transient before it does not set the y range;
    /// `None` when the force lasts the whole run.
    pub(super) fn figure_force_window(&self) -> Option<(f64, f64)> {
        let [a, b] = self.force_span?;
        (self.ticks > 0 && b > a && (a > self.first_t || b < self.last_t)).then_some((a, b))
    }

    /// Where the true force acted, first to last tick (for scenarios whose force comes from
    /// the environment).
    pub fn force_span(&self) -> Option<[f64; 2]> {
        self.force_span
    }

    /// The force metrics of interfaces.md over the profiles' window, or the force's span.
    pub fn force_metrics(&self, info: &RunInfo) -> Option<ForceMetrics> {
        let w = info.force_window.or(self.force_span)?;
        Some(self.force.as_ref()?.value().metrics(w))
    }

    /// The first time after which every adapted parameter stays within 2 % of its true value.
    pub fn settle_time(&self) -> Option<f64> {
        if self.param_true.is_empty() {
            return None;
        }
        self.settle
    }

    /// The hybrid task's metrics.
    pub fn hybrid_metrics(&self) -> Option<HybridMetrics> {
        self.hybrid.as_ref()?.metrics()
    }

    /// The cutoff sweep's points (with `--cutoff-sweep`).
    pub fn sweep_points(&self) -> Option<Vec<super::sweep::SweepPoint>> {
        self.sweep.as_ref().map(SweepRun::points)
    }
}
