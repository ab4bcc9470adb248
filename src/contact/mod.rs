//! Collision handling from the external-torque residual, after Haddadin, De Luca &
//! Albu-Schäffer, *Robot Collisions: A Survey on Detection, Isolation, and Identification*
//! (IEEE T-RO 2017): per tick, from `τ̂_ext`, `q`, `q̇` only (never the simulator's truth),
//!
//! 1. **detect** ([`thresholds`]): a joint's residual above its contact or collision level,
//!    levels that grow with the joint's velocity and acceleration where the data calls for it;
//! 2. **classify**: `collision` = 1 (contact level crossed) or 2 (collision level);
//! 3. **isolate**: the most distal body whose joints carry the residual, by a χ² test on the
//!    normalised residual of the joints downstream of each candidate (they see no torque from a
//!    contact upstream of them);
//! 4. **identify** ([`localize`]): the point on that body's collision surface (or a child's) and
//!    the force there, in the friction cone, that best explain `τ̂_ext`, filtered over time by
//!    a contact particle filter or a warm-started descent, with a report of how many distinct
//!    points explain the torques as well.
//!
//! Entry point: [`ContactPipeline::new`] then [`ContactPipeline::step`] once per sample; it
//! allocates nothing per tick once its thresholds are known.

pub mod localize;
pub mod surface;
pub mod thresholds;

use crate::dynamics::{forward_kinematics, Workspace};
use crate::model::Model;
use localize::{JointRows, LocalizeConfig, Localizer, WrenchFit};
use nalgebra::Vector3;
use surface::LinkSurface;
use thresholds::{CalibrateConfig, JointSeries, Thresholds};

pub use localize::FilterKind;

/// A point force `f` (world) at `p` (world) on `body` as joint torques `J_pᵀ f`, at `q`
/// (for tests, benchmarks and synthetic logs). `rows` and `ws` are scratch for `model`.
pub fn point_force_torques(
    model: &Model,
    ws: &mut Workspace,
    rows: &mut JointRows,
    q: &[f64],
    body: usize,
    p: &Vector3<f64>,
    f: &Vector3<f64>,
    out: &mut [f64],
) {
    forward_kinematics(model, ws, q);
    rows.update(model, ws);
    rows.torques(body, p, f, out);
}

/// Force of [`bench_push`] (N).
pub const BENCH_PUSH_N: f64 = 20.0;

/// The contact that `sensorless bench` times as `contacts_step` and `benches/profile.rs`
/// profiles as path `contacts` (one definition, so that the two measure the same tick): a
/// pipeline over `model`'s link surfaces (default sampling, constant thresholds: σ 0.02,
/// contact 0.1, collision 0.3 N m; default settings) and, for each joint position of `qs`, the
/// torques `J_pᵀ f` of [`BENCH_PUSH_N`] newtons into the middle surface sample of the most
/// distal body with collision geometry, along its inward normal, fixed in the body's frame (a
/// probe pressing on the moving surface), concatenated (`n` per sample). For benchmarks, not
/// a scenario. `None` when the model has no collision geometry or its meshes cannot be read.
pub fn bench_push<'a>(
    model: &Model,
    qs: impl IntoIterator<Item = &'a [f64]>,
) -> Option<(ContactPipeline, Vec<f64>)> {
    use surface::{robot_surfaces, DEFAULT_MAX_SAMPLES, DEFAULT_SPACING};
    let geo = crate::geometry::RobotGeometry::build(model, &Default::default()).ok()?;
    let surfaces = robot_surfaces(model, &geo, DEFAULT_SPACING, DEFAULT_MAX_SAMPLES);
    let last = surfaces.last()?;
    let (body, sp) = (last.body, last.samples[last.samples.len() / 2]);
    let n = model.dof();
    let mut ws = Workspace::new(model);
    let mut rows = JointRows::new(model);
    let mut taus = Vec::new();
    for q in qs {
        forward_kinematics(model, &mut ws, q);
        let x = *ws.world_from_body(body);
        let p = x.rot * sp.point + x.trans;
        let f = x.rot * (-sp.normal * BENCH_PUSH_N);
        let start = taus.len();
        taus.resize(start + n, 0.0);
        point_force_torques(
            model,
            &mut ws,
            &mut rows,
            q,
            body,
            &p,
            &f,
            &mut taus[start..],
        );
    }
    let th = Thresholds::constant(&model.coord_names(), 0.02, 0.1, 0.3);
    let pipe = ContactPipeline::new(model, surfaces, Some(th), ContactConfig::default());
    Some((pipe, taus))
}

/// Prior penalty (χ² units) of a point on a child of the isolated body: the child is chosen only
/// when it explains the torques this much better (the 99 % level of a χ² with 2 degrees of
/// freedom, the surface coordinates).
pub const CHILD_PENALTY: f64 = 9.2;

/// Prior penalty (χ² units) of the child the contact is already held on: the isolated body
/// takes the contact back only when the child explains the torques by less than this (the 84 %
/// level of a χ² with 1 degree of freedom, the child's extra joint). With [`CHILD_PENALTY`] to
/// switch to the child this is a hysteresis band: on Panda link 3 the axes of joints 1–3 meet at
/// the shoulder, a push whose line passes near joint 3's axis leaves its torque a few σ, and the
/// isolation test, diluted over joints 3–7, then says link 2 on one sample and link 3 on the
/// next; held, the contact stays on link 3 (one noisy push: 78.5 % of the samples right, 100 %
/// held).
pub const HELD_CHILD_PENALTY: f64 = 2.0;

/// Relative error of the residual in contact (fraction of `‖τ̂_ext‖`, on every joint): the
/// estimator's lag and model error act on the accelerations the contact itself causes, so the
/// joints downstream of a contact carry a residual that grows with the contact's torque, not
/// only the free-motion noise the thresholds measured. Without this term a clean log (a
/// simulator's, free-motion noise near zero) makes the isolation test reject the true link for
/// a residual of 0.1 % of the contact's.
pub const RELATIVE_RESIDUAL_ERROR: f64 = 2e-4;

/// Contact level over the largest residual of the window for the default thresholds (learnt
/// from one second of motion, which rarely shows the fastest motion of the log).
pub const DEFAULT_MARGIN: f64 = 3.0;

/// Least contact level (N m) of the default thresholds: a log whose free-motion residual is a
/// simulator's numerical noise (1e-8 N m) would otherwise get levels that its own later, faster
/// motion crosses; 0.05 N m is what 5 N make at 1 cm from an axis, and a 5 N push on an arm
/// loads its farthest joint upstream with ~1 N m or more.
pub const DEFAULT_MIN_LEVEL: f64 = 0.05;

/// What the pipeline says about one sample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ContactEstimate {
    /// 0 none, 1 contact, 2 collision.
    pub collision: u8,
    /// Moving body judged touched (index into [`Model::bodies`]), `None` when no contact.
    pub body: Option<usize>,
    /// Contact point, world (m).
    pub point: [f64; 3],
    /// Force on the robot at that point, world (N).
    pub force: [f64; 3],
    /// `‖J_pᵀf̂ − τ̂_ext‖ / ‖τ̂_ext‖` at the estimate.
    pub residual: f64,
    /// Number of distinct points (2 cm apart, or on other bodies) that explain the torques as
    /// well as the estimate: 1 when the estimate is unambiguous.
    pub candidates: u32,
    /// Largest distance from the estimate to a point that explains the torques as well (m).
    pub spread: f64,
    /// Largest `‖f − f̂‖ / ‖f̂‖` over the points that explain the torques as well: above
    /// [`localize::FORCE_AMBIGUITY`] the torques do not determine the force
    /// ([`ContactEstimate::force_determined`]).
    pub force_spread: f64,
}

impl ContactEstimate {
    /// Whether the torques determine the force at the point (no equally good point with a
    /// force more than [`localize::FORCE_AMBIGUITY`] away).
    pub fn force_determined(&self) -> bool {
        self.force_spread <= localize::FORCE_AMBIGUITY
    }
}

/// Settings of the pipeline.
#[derive(Clone, Copy, Debug)]
pub struct ContactConfig {
    /// Localization settings.
    pub localize: LocalizeConfig,
    /// Significance of the isolation test (probability of declaring a downstream joint loaded
    /// by noise alone).
    pub isolation_alpha: f64,
    /// Duration of motion used for the default thresholds when none are given (s).
    pub default_window_s: f64,
    /// Joint speed above which the arm counts as moving (rad/s), for the default thresholds.
    pub moving_speed: f64,
}

impl Default for ContactConfig {
    fn default() -> Self {
        Self {
            localize: LocalizeConfig::default(),
            isolation_alpha: 1e-3,
            default_window_s: 1.0,
            moving_speed: 1e-2,
        }
    }
}

/// `|q̈|` as the thresholds read it: the backward difference of `q̇`, low-passed (first order,
/// exact discretisation for any step) at the thresholds' `acceleration_filter_hz`. `calibrate`
/// and `estimate --contacts` both use this one filter, so that levels fitted on it mean the
/// same thing when applied.
#[derive(Clone, Debug)]
pub struct AccelerationFilter {
    cutoff_hz: f64,
    prev_dq: Vec<f64>,
    prev_t: Option<f64>,
    ddq: Vec<f64>,
}

impl AccelerationFilter {
    /// For `n` joints, cutoff `cutoff_hz`.
    pub fn new(n: usize, cutoff_hz: f64) -> Self {
        Self {
            cutoff_hz,
            prev_dq: vec![0.0; n],
            prev_t: None,
            ddq: vec![0.0; n],
        }
    }

    /// Sets the cutoff (Hz).
    pub fn set_cutoff(&mut self, hz: f64) {
        self.cutoff_hz = hz;
    }

    /// Feeds one sample; returns the filtered `q̈`.
    pub fn update(&mut self, t: f64, dq: &[f64]) -> &[f64] {
        if let Some(p) = self.prev_t {
            let dt = t - p;
            if dt > 0.0 {
                let alpha = 1.0 - (-2.0 * std::f64::consts::PI * self.cutoff_hz * dt).exp();
                for j in 0..dq.len() {
                    let raw = (dq[j] - self.prev_dq[j]) / dt;
                    self.ddq[j] += alpha * (raw - self.ddq[j]);
                }
            }
        }
        self.prev_dq.copy_from_slice(dq);
        self.prev_t = Some(t);
        &self.ddq
    }
}

/// Thresholds being learnt from the log's first second of motion.
#[derive(Debug)]
struct AutoCalibration {
    t: Vec<f64>,
    series: Vec<JointSeries>,
    start: Option<f64>,
}

/// Upper quantile of χ²(k) by the Wilson–Hilferty approximation (relative error below 1 % for
/// k ≥ 1 at the tails used here), `z` the standard normal quantile.
fn chi2_quantile(k: usize, z: f64) -> f64 {
    if k == 0 {
        return 0.0;
    }
    let k = k as f64;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

/// Standard normal upper quantile for a small `alpha` (Acklam's rational approximation of the
/// tail, good to 1e-9).
fn normal_upper_quantile(alpha: f64) -> f64 {
    let p = alpha.clamp(1e-300, 0.5);
    let c = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    let d = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let q = (-2.0 * p.ln()).sqrt();
    -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5])
        / ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)
}

/// The collision-handling pipeline of one robot. See the [module docs](self).
#[derive(Debug)]
pub struct ContactPipeline {
    model: Model,
    ws: Workspace,
    rows: JointRows,
    cfg: ContactConfig,
    thresholds: Option<Thresholds>,
    auto: Option<AutoCalibration>,
    surfaces: Vec<LinkSurface>,
    slot_of_body: Vec<Option<u16>>,
    /// Per body: whether each coordinate is upstream of it.
    upstream: Vec<Vec<bool>>,
    upstream_count: Vec<usize>,
    children: Vec<Vec<usize>>,
    chi2: Vec<f64>,
    fits: Vec<WrenchFit>,
    localizer: Localizer,
    candidates: Vec<u16>,
    inv_var: Vec<f64>,
    torque: Vec<f64>,
    accel: AccelerationFilter,
    prev_t: Option<f64>,
    in_contact: bool,
    below_for: f64,
    out: ContactEstimate,
    just_armed: bool,
    auto_report: Option<thresholds::CalibrationReport>,
    /// Per joint, the contact and collision levels of the last tick (0 before arming).
    levels: Vec<[f64; 2]>,
    /// Body of the last estimate while the contact lasts.
    held: Option<usize>,
}

impl ContactPipeline {
    /// A pipeline over the link surfaces `surfaces` (one per moving body that has collision
    /// geometry), with `thresholds` (or, with `None`, thresholds learnt from the first
    /// `default_window_s` of motion, see [`ContactPipeline::take_armed`]).
    pub fn new(
        model: &Model,
        surfaces: Vec<LinkSurface>,
        thresholds: Option<Thresholds>,
        cfg: ContactConfig,
    ) -> Self {
        let n = model.dof();
        let nb = model.nbodies();
        let mut slot_of_body = vec![None; nb];
        for (s, surf) in surfaces.iter().enumerate() {
            slot_of_body[surf.body] = Some(s as u16);
        }
        let rows = JointRows::new(model);
        let mut upstream = vec![vec![false; n]; nb];
        for (b, up) in upstream.iter_mut().enumerate() {
            for &j in rows.chain(b) {
                up[model.bodies()[j].coord] = true;
            }
        }
        let upstream_count = upstream
            .iter()
            .map(|u| u.iter().filter(|x| **x).count())
            .collect();
        let mut children = vec![Vec::new(); nb];
        for (i, b) in model.bodies().iter().enumerate() {
            if let Some(p) = b.parent {
                children[p].push(i);
            }
        }
        let z = normal_upper_quantile(cfg.isolation_alpha);
        let chi2 = (0..=n).map(|k| chi2_quantile(k, z)).collect();
        let auto = thresholds.is_none().then(|| AutoCalibration {
            t: Vec::with_capacity(4096),
            series: vec![JointSeries::default(); n],
            start: None,
        });
        let nsurf = surfaces.len();
        let mut localizer = Localizer::new(cfg.localize);
        localizer.reserve(surfaces.iter().map(|s| s.samples.len()).sum());
        localizer.set_joints(n);
        let accel_hz = thresholds
            .as_ref()
            .map_or(CalibrateConfig::default().acceleration_filter_hz, |t| {
                t.acceleration_filter_hz
            });
        Self {
            model: model.clone(),
            ws: Workspace::new(model),
            rows,
            cfg,
            thresholds,
            auto,
            surfaces,
            slot_of_body,
            upstream,
            upstream_count,
            children,
            chi2,
            fits: vec![WrenchFit::default(); nsurf],
            localizer,
            candidates: Vec::with_capacity(nsurf),
            inv_var: vec![1.0; n],
            torque: vec![0.0; n],
            accel: AccelerationFilter::new(n, accel_hz),
            prev_t: None,
            in_contact: false,
            below_for: 0.0,
            out: ContactEstimate::default(),
            just_armed: false,
            auto_report: None,
            levels: vec![[0.0; 2]; n],
            held: None,
        }
    }

    /// The thresholds in force (`None` while the default ones are still being learnt).
    pub fn thresholds(&self) -> Option<&Thresholds> {
        self.thresholds.as_ref()
    }

    /// What the last [`ContactPipeline::step`] said.
    pub fn last(&self) -> &ContactEstimate {
        &self.out
    }

    /// Per joint, the contact and collision levels the last [`ContactPipeline::step`] tested
    /// `|τ̂_ext|` against (zeros while the default thresholds are being learnt).
    pub fn levels(&self) -> &[[f64; 2]] {
        &self.levels
    }

    /// The link surfaces.
    pub fn surfaces(&self) -> &[LinkSurface] {
        &self.surfaces
    }

    /// `Some(t)` once, on the tick the default thresholds were learnt (t: the end of their
    /// window), with what calibration reported.
    pub fn take_armed(&mut self) -> Option<(f64, thresholds::CalibrationReport)> {
        if !self.just_armed {
            return None;
        }
        self.just_armed = false;
        let t = self.prev_t.unwrap_or(0.0);
        self.auto_report.take().map(|r| (t, r))
    }

    /// One sample: time, joint positions and velocities, the estimator's `τ̂_ext`.
    pub fn step(&mut self, t: f64, q: &[f64], dq: &[f64], tau_ext: &[f64]) -> &ContactEstimate {
        let n = self.model.dof();
        let dt = self.prev_t.map_or(0.0, |p| t - p);
        self.accel.update(t, dq);
        self.prev_t = Some(t);
        self.out = ContactEstimate::default();
        if self.thresholds.is_none() {
            self.learn_default(t, dq, tau_ext);
            return &self.out;
        }
        let th = self.thresholds.as_ref().expect("thresholds");
        let mut level = 0u8;
        let mut below = true;
        let floor2 = RELATIVE_RESIDUAL_ERROR.powi(2) * tau_ext.iter().map(|v| v * v).sum::<f64>();
        for j in 0..n {
            let jt = &th.joint[j];
            let r = tau_ext[j].abs();
            let contact = jt.contact.at(dq[j], self.accel.ddq[j]);
            let collision = jt.collision.at(dq[j], self.accel.ddq[j]);
            self.levels[j] = [contact, collision];
            if r > contact {
                below = false;
                level = level.max(1);
                if r > collision {
                    level = 2;
                }
            }
            // σ of the residual: the mean absolute value of a Gaussian is 0.80 σ
            let s = 1.2533 * jt.scale.at(dq[j], self.accel.ddq[j]);
            self.inv_var[j] = 1.0 / (s * s + floor2);
        }
        if below {
            self.below_for += dt;
        } else {
            self.below_for = 0.0;
        }
        if level == 0 && self.in_contact && self.below_for < th.release_s {
            level = 1;
        }
        self.in_contact = level > 0;
        self.out.collision = level;
        if level == 0 {
            self.localizer.reset();
            self.held = None;
            return &self.out;
        }
        self.isolate_and_locate(q, tau_ext);
        &self.out
    }

    /// Isolation (χ² test on the joints downstream of each body) and localization.
    fn isolate_and_locate(&mut self, q: &[f64], tau_ext: &[f64]) {
        let n = self.model.dof();
        let nb = self.model.nbodies();
        // isolation: among the bodies whose downstream joints look like noise, the one with the
        // fewest joints upstream (the most distal link that carries the residual)
        let mut iso: Option<(usize, f64)> = None;
        for b in 0..nb {
            let mut stat = 0.0;
            let mut dof_down = 0;
            for c in 0..n {
                if !self.upstream[b][c] {
                    stat += tau_ext[c] * tau_ext[c] * self.inv_var[c];
                    dof_down += 1;
                }
            }
            if stat > self.chi2[dof_down] {
                continue;
            }
            let better = match iso {
                None => true,
                Some((i, s)) => {
                    self.upstream_count[b] < self.upstream_count[i]
                        || (self.upstream_count[b] == self.upstream_count[i] && stat < s)
                }
            };
            if better {
                iso = Some((b, stat));
            }
        }
        let Some((iso_body, _)) = iso else {
            return;
        };
        // candidates: the isolated body and its children (a force whose line passes near a
        // child's joint axis leaves that joint's torque in the noise)
        forward_kinematics(&self.model, &mut self.ws, q);
        self.rows.update(&self.model, &self.ws);
        self.candidates.clear();
        let push = |b: usize, penalty: f64, this: &mut Self| {
            if let Some(s) = this.slot_of_body[b] {
                let x = *this.ws.world_from_body(b);
                this.fits[s as usize] = this.rows.fit(b, &x.rot, &x.trans, tau_ext, &this.inv_var);
                this.fits[s as usize].penalty = penalty;
                this.fits[s as usize].rot = x.rot;
                this.candidates.push(s);
            }
        };
        // the child the contact was held on keeps a smaller penalty (hysteresis): it is left
        // only when the isolated body explains the torques about as well (within
        // HELD_CHILD_PENALTY), not lost whenever its extra joint dips back into the noise
        let held_child = self.held.filter(|h| self.children[iso_body].contains(h));
        if let Some(h) = held_child {
            // first: the localizer keeps its witnesses on the first candidate
            push(h, HELD_CHILD_PENALTY, self);
        }
        push(iso_body, 0.0, self);
        for k in 0..self.children[iso_body].len() {
            let c = self.children[iso_body][k];
            if Some(c) != held_child {
                push(c, CHILD_PENALTY, self);
            }
        }
        // the joints downstream of every candidate: no candidate explains them, so their part
        // of the cost is the same for all and says nothing of which one is touched
        let mut shared = 0.0;
        let mut explained = 0usize;
        for c in 0..n {
            let seen = self
                .candidates
                .iter()
                .any(|&s| self.upstream[self.surfaces[s as usize].body][c]);
            if seen {
                explained += 1;
            } else {
                shared += tau_ext[c] * tau_ext[c] * self.inv_var[c];
            }
        }
        self.localizer
            .set_penalty_basis(shared, explained.saturating_sub(5).max(1) as f64);
        let Some(loc) = self
            .localizer
            .update(&self.surfaces, &self.fits, &self.candidates)
        else {
            self.out.body = Some(iso_body);
            return;
        };
        let body = self.surfaces[loc.slot].body;
        let x = *self.ws.world_from_body(body);
        let p: Vector3<f64> = x.rot * loc.point + x.trans;
        let f: Vector3<f64> = x.rot * loc.force;
        self.rows.torques(body, &p, &f, &mut self.torque);
        let mut num = 0.0;
        let mut den = 0.0;
        for j in 0..n {
            num += (self.torque[j] - tau_ext[j]).powi(2);
            den += tau_ext[j].powi(2);
        }
        self.out.body = Some(body);
        self.held = Some(body);
        self.out.point = [p.x, p.y, p.z];
        self.out.force = [f.x, f.y, f.z];
        self.out.residual = if den > 0.0 { (num / den).sqrt() } else { 0.0 };
        self.out.candidates = loc.candidates;
        self.out.spread = loc.spread;
        self.out.force_spread = loc.force_spread;
    }

    /// Collects the first `default_window_s` of motion, then calibrates on it.
    fn learn_default(&mut self, t: f64, dq: &[f64], tau_ext: &[f64]) {
        let moving_speed = self.cfg.moving_speed;
        let window = self.cfg.default_window_s;
        let Some(auto) = self.auto.as_mut() else {
            return;
        };
        if auto.start.is_none() {
            if dq.iter().any(|v| v.abs() > moving_speed) {
                auto.start = Some(t);
            } else {
                return;
            }
        }
        auto.t.push(t);
        for (j, s) in auto.series.iter_mut().enumerate() {
            s.residual.push(tau_ext[j].abs());
            s.velocity.push(dq[j].abs());
            s.acceleration.push(self.accel.ddq[j].abs());
        }
        if t - auto.start.unwrap_or(t) >= window {
            let names = self.model.coord_names();
            match thresholds::calibrate(
                &names,
                &auto.t,
                &auto.series,
                &CalibrateConfig {
                    margin: DEFAULT_MARGIN,
                    ..Default::default()
                },
                None,
            ) {
                Ok((mut th, report)) => {
                    let ratio = CalibrateConfig::default().collision_ratio;
                    for j in &mut th.joint {
                        j.contact.constant = j.contact.constant.max(DEFAULT_MIN_LEVEL);
                        j.collision.constant = j.collision.constant.max(ratio * DEFAULT_MIN_LEVEL);
                    }
                    self.thresholds = Some(th);
                    self.auto_report = Some(report);
                    self.just_armed = true;
                    self.auto = None;
                }
                Err(_) => {
                    // too few samples in the window (a sparse log): keep collecting
                }
            }
        }
    }
}
