//! The collision-handling pipeline (detect, isolate, locate) against the simulator's truth: a
//! point force pushing into a link's collision surface of the Panda (its STL collision meshes)
//! and of the primitive-geometry arm, while the arm moves; the estimator's `τ̂_ext` and the
//! measured `q`, `q̇` are all the pipeline sees.

use crate::common_sim::*;
use nalgebra::Vector3;
use sensorless::contact::surface::{
    robot_surfaces, LinkSurface, DEFAULT_MAX_SAMPLES, DEFAULT_SPACING,
};
use sensorless::contact::{ContactConfig, ContactPipeline, FilterKind};
use sensorless::dynamics::{frame_pose, Workspace};
use sensorless::geometry::{GeometryOptions, RobotGeometry};
use sensorless::model::{BuildOptions, Model};
use sensorless::observer::{Estimator, EstimatorConfig};

/// One push: which link, where (link frame), how hard (world, on the robot).
#[derive(Clone, Debug)]
pub struct Push {
    /// Link name.
    pub link: String,
    /// Point in the link frame.
    pub point: Vector3<f64>,
    /// Force (world, N).
    pub force: Vector3<f64>,
}

/// What the pipeline made of one push.
#[derive(Clone, Debug, Default)]
pub struct PushScore {
    /// Link name.
    pub link: String,
    /// True force crosses 5 N → collision ≥ 1 (s); None: never detected.
    pub delay_s: Option<f64>,
    /// Fraction of samples from 20 ms after detection to the end of the push with the right link.
    pub isolation: f64,
    /// Median ‖p̂ − p‖ over those samples (m).
    pub median_error_m: f64,
    /// RMS ‖f̂ − f‖ / ‖f‖ over those samples.
    pub force_rel_rms: f64,
    /// The same from 100 ms after detection (the observer settled), over the samples where the
    /// pipeline says the torques determine the force (`ContactEstimate::force_determined`).
    pub force_rel_rms_settled: f64,
    /// Fraction of the settled samples on the right link where the force is determined.
    pub force_given: f64,
    /// Samples flagged before the push (false positives).
    pub false_positives: usize,
    /// Median candidate count.
    pub candidates: u32,
    /// Of the samples counted for isolation with the wrong link (or none), the fraction where
    /// the pipeline flagged its estimate ambiguous (more than one candidate).
    pub wrong_flagged: f64,
    /// Median wall time of one pipeline tick while in contact (µs).
    pub step_us: f64,
}

/// Loads a robot with its collision geometry and surface samples.
pub fn robot(urdf: &str, locks: &[(&str, f64)]) -> (Model, RobotGeometry, Vec<LinkSurface>) {
    let opts = BuildOptions {
        locks: locks.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
        ..Default::default()
    };
    let model = Model::from_urdf_file(urdf, &opts).expect("URDF loads");
    let geo = RobotGeometry::build(&model, &GeometryOptions::default()).expect("geometry");
    let surfaces = robot_surfaces(&model, &geo, DEFAULT_SPACING, DEFAULT_MAX_SAMPLES);
    (model, geo, surfaces)
}

/// A push on `link` at a point of its collision surface drawn with seed `pick` (independent of
/// the pipeline's samples), along the inward normal tilted by 0.2 of the normal force (inside
/// a μ = 0.5 cone), of magnitude `newtons`, the arm at the reference pose `q0`.
pub fn push_at(
    model: &Model,
    geo: &RobotGeometry,
    q0: &[f64],
    link: &str,
    pick: u64,
    newtons: f64,
) -> Push {
    use rand::SeedableRng;
    let frame = model.frame_id(link).unwrap();
    let body = model.frames()[frame].body.expect("a moving link");
    let mut rng = rand::rngs::StdRng::seed_from_u64(pick);
    let s = geo
        .body(body)
        .sample_surface(&mut rng)
        .expect("link has geometry");
    let mut ws = Workspace::new(model);
    let pose = frame_pose(model, &mut ws, q0, frame);
    // the link frame is the body frame for a link moved by a joint
    let n = pose.rot * s.normal;
    let t = n.cross(&Vector3::new(0.3, 0.5, 0.8)).normalize();
    Push {
        link: link.to_string(),
        point: s.point,
        force: (-n + t * 0.2) * newtons,
    }
}

/// Simulates `duration` s of motion about `q0` with the push on over `[t_on, t_off)` (a 10 ms
/// ramp in), fixed in the link's frame (as `push.force` is at `q0`), noise `dq_noise` (rad/s) on
/// the logged velocity.
pub fn simulate_push(
    model: &Model,
    q0: &[f64],
    push: &Push,
    t_on: f64,
    t_off: f64,
    duration: f64,
    dq_noise: f64,
) -> SimLog {
    let n = model.dof();
    let mut spec = SimSpec::new(
        model.clone(),
        &push.link,
        duration,
        sines_reference(q0.to_vec(), vec![0.15; n], vec![0.9, 1.7]),
    );
    // the push turns with the link (a probe pressing on the moving surface): a force fixed in
    // the world leaves the friction cone as the link turns (on the primitive arm's flange it
    // ends tangential to the surface), and no point force pushing into the surface explains it
    let frame = model.frame_id(&push.link).expect("link");
    let rot = frame_pose(model, &mut Workspace::new(model), q0, frame).rot;
    let f = rot.transpose() * push.force;
    spec.force_in_frame = true;
    spec.force = Box::new(move |t| {
        if t < t_on || t >= t_off {
            return [0.0; 3];
        }
        let s = ((t - t_on) / 0.01).min(1.0);
        [f.x * s, f.y * s, f.z * s]
    });
    spec.point = [push.point.x, push.point.y, push.point.z];
    spec.omega = 20.0;
    let mut log = simulate(&spec);
    if dq_noise > 0.0 {
        crate::cli_contacts::add_velocity_noise(&mut log, dq_noise, 11);
    }
    log
}

/// Runs estimator + pipeline over the log (default thresholds: the first second of motion, as
/// `estimate --contacts` runs it) and scores against the truth.
pub fn score(
    model: &Model,
    surfaces: &[LinkSurface],
    log: &SimLog,
    push: &Push,
    filter: FilterKind,
) -> PushScore {
    let mut est = Estimator::new(model, &EstimatorConfig::default()).unwrap();
    let mut cfg = ContactConfig::default();
    cfg.localize.filter = filter;
    let mut pipe = ContactPipeline::new(model, surfaces.to_vec(), None, cfg);
    let mut sc = PushScore {
        link: push.link.clone(),
        ..Default::default()
    };
    let fmag = push.force.norm();
    let mut t_cross = None;
    let mut t_det = None;
    let (mut right, mut counted) = (0usize, 0usize);
    let (mut wrong, mut flagged) = (0usize, 0usize);
    let mut errs = Vec::new();
    let mut ferr2 = 0.0;
    let (mut ferr2_settled, mut n_given, mut n_settled) = (0.0, 0usize, 0usize);
    let mut cands = Vec::new();
    let mut step_ns = Vec::new();
    for (k, s) in log.samples.iter().enumerate() {
        let e = est
            .step(s.t, s.q.as_slice(), Some(s.dq.as_slice()), s.tau.as_slice())
            .unwrap();
        let tau = e.tau_ext.as_slice().to_vec();
        let t0 = std::time::Instant::now();
        let c = pipe
            .step(s.t, s.q.as_slice(), s.dq.as_slice(), &tau)
            .clone();
        if c.collision > 0 {
            step_ns.push(t0.elapsed().as_nanos() as f64);
        }
        let f = Vector3::from(log.force[k]);
        let on = f.norm() > 0.0;
        if f.norm() >= 5.0 && t_cross.is_none() {
            t_cross = Some(s.t);
        }
        if !on && t_cross.is_none() && c.collision > 0 {
            sc.false_positives += 1;
        }
        if t_cross.is_some() && t_det.is_none() && c.collision > 0 {
            t_det = Some(s.t);
        }
        if let Some(td) = t_det {
            if on && s.t >= td + 0.02 && f.norm() >= 0.99 * fmag {
                counted += 1;
                let name = c.body.map(|b| model.bodies()[b].name.clone());
                if name.as_deref() != Some(push.link.as_str()) {
                    wrong += 1;
                    flagged += usize::from(c.candidates > 1);
                }
                if name.as_deref() == Some(push.link.as_str()) {
                    right += 1;
                    let p = Vector3::from(log.point[k]);
                    errs.push((Vector3::from(c.point) - p).norm());
                    let fe = (Vector3::from(c.force) - f).norm_squared() / (fmag * fmag);
                    ferr2 += fe;
                    if s.t >= td + 0.1 {
                        n_settled += 1;
                        if c.force_determined() {
                            ferr2_settled += fe;
                            n_given += 1;
                        }
                    }
                    cands.push(c.candidates);
                }
            }
        }
    }
    sc.delay_s = t_det.zip(t_cross).map(|(d, c)| d - c);
    sc.isolation = right as f64 / counted.max(1) as f64;
    sc.wrong_flagged = flagged as f64 / wrong.max(1) as f64;
    errs.sort_by(f64::total_cmp);
    sc.median_error_m = errs.get(errs.len() / 2).copied().unwrap_or(f64::NAN);
    sc.force_rel_rms = (ferr2 / right.max(1) as f64).sqrt();
    sc.force_rel_rms_settled = (ferr2_settled / n_given.max(1) as f64).sqrt();
    sc.force_given = n_given as f64 / n_settled.max(1) as f64;
    cands.sort();
    sc.candidates = cands.get(cands.len() / 2).copied().unwrap_or(0);
    sc.step_us = median(&mut step_ns) * 1e-3;
    sc
}

/// Median of `v` (NaN when empty); sorts `v`.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The Panda at a pose away from singularities, its fingers locked.
pub fn panda() -> (Model, RobotGeometry, Vec<LinkSurface>, Vec<f64>) {
    let (m, g, s) = robot(
        &repo("robots/panda/panda.urdf"),
        &[("panda_finger_joint1", 0.0)],
    );
    (m, g, s, vec![0.2, -0.4, 0.1, -2.0, 0.2, 1.8, 0.6])
}

/// What the torques can tell of a push's force, as the pipeline must report it.
#[derive(Clone, Copy, Debug, PartialEq)]
enum ForceSays {
    /// Determined (the full wrench, or enough of it, is seen): given on ≥ 80 % of the settled
    /// samples (right after the observer settles the fit's residual is still large, and so is
    /// the force's range at the point), within 10 % RMS there.
    Determined,
    /// Not determined by the torques (Panda link 3: joints 1–3 meet at the shoulder; the
    /// primitive arm's forearm: 3 joints, 5 unknowns): left undetermined on ≥ 95 % of them
    /// (the error of the few given is printed).
    Undetermined,
    /// Either, by the point (4–5 joints upstream): within 10 % RMS wherever given.
    WhereGiven,
}

/// Pushes of 20 N for 0.5 s on each link, one log each; asserts the figures: no false
/// positive, detection within 25 ms of the force crossing 5 N (noise 1e-3 rad/s on q̇), the
/// right link on 95 % of the samples from 20 ms after detection, the median point error, and
/// the force once the observer settled (100 ms) as `ForceSays` expects.
fn check_pushes(
    model: &Model,
    geo: &RobotGeometry,
    surfaces: &[LinkSurface],
    q0: &[f64],
    pushes: &[(&str, u64, f64, ForceSays)],
) {
    let mut failures = Vec::new();
    for &(link, pick, max_error, says) in pushes {
        let push = push_at(model, geo, q0, link, pick, 20.0);
        let log = simulate_push(model, q0, &push, 1.5, 2.0, 2.05, 1e-3);
        let sc = score(model, surfaces, &log, &push, FilterKind::Particle);
        eprintln!("{sc:?}");
        let mut bad = |ok: bool, what: &str| {
            if !ok {
                failures.push(format!("{}: {what}: {sc:?}", sc.link));
            }
        };
        bad(sc.false_positives == 0, "false positives");
        bad(sc.delay_s.is_some_and(|d| d <= 0.025), "delay");
        bad(sc.isolation >= 0.95, "isolation");
        bad(sc.median_error_m <= max_error, "location");
        let within = sc.force_given == 0.0 || sc.force_rel_rms_settled <= 0.1;
        match says {
            ForceSays::Determined => bad(sc.force_given >= 0.8 && within, "force"),
            ForceSays::Undetermined => bad(sc.force_given <= 0.05, "force said"),
            ForceSays::WhereGiven => bad(within, "force where given"),
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn panda_pushes_on_links_3_to_7_are_isolated_and_located() {
    let (model, geo, surfaces, q0) = panda();
    check_pushes(
        &model,
        &geo,
        &surfaces,
        &q0,
        &[
            ("panda_link3", 3, 0.05, ForceSays::Undetermined),
            ("panda_link4", 4, 0.05, ForceSays::WhereGiven),
            ("panda_link5", 5, 0.02, ForceSays::Determined),
            ("panda_link6", 6, 0.02, ForceSays::Determined),
            ("panda_link7", 7, 0.02, ForceSays::Determined),
        ],
    );
}

#[test]
fn primitive_arm_pushes_are_isolated_and_located() {
    let (model, geo, surfaces) = robot(&repo("robots/primitive_arm.urdf"), &[]);
    let q0 = vec![0.3, 0.5, -0.8, 0.4, 0.6, 0.2];
    check_pushes(
        &model,
        &geo,
        &surfaces,
        &q0,
        &[
            ("forearm", 1, 0.05, ForceSays::Undetermined),
            ("wrist2", 2, 0.02, ForceSays::WhereGiven),
            ("flange", 3, 0.02, ForceSays::Determined),
        ],
    );
}

/// The push of the filters table that was isolated worst (78.5 % particle filter, 88.7 %
/// descent): Panda link 3, its line of action near joint 3's axis, q̇ noise 2e-3 rad/s. Joint 3
/// carries 3–4 σ, which the isolation test (χ² over joints 3–7) takes for noise, so link 2 is
/// isolated on about half the samples and link 3 is a child candidate: the pipeline must stay on
/// link 3 (the held child, and penalties scaled without the joints no candidate reaches), with
/// both filters. The push is cut to the 150 ms where it failed (from 20 to ~75 ms after
/// detection it said `panda_link2`).
#[test]
fn panda_link_3_push_near_joint_3_axis_stays_on_link_3() {
    replay_short_noisy_push("panda_link3", 103, |sc| sc.isolation >= 0.95);
}

/// One 20 N push on the Panda, on from 1.5 s to 1.65 s of a 1.66 s log (q̇ noise 2e-3 rad/s),
/// through both filters: no false positive, detection within 25 ms, and `isolated_enough` of
/// each filter's score.
fn replay_short_noisy_push(link: &str, pick: u64, isolated_enough: impl Fn(&PushScore) -> bool) {
    let (model, geo, surfaces, q0) = panda();
    let push = push_at(&model, &geo, &q0, link, pick, 20.0);
    let log = simulate_push(&model, &q0, &push, 1.5, 1.65, 1.66, 2e-3);
    for filter in [FilterKind::Particle, FilterKind::Descent] {
        let sc = score(&model, &surfaces, &log, &push, filter);
        eprintln!("{filter:?}: {sc:?}");
        assert_eq!(sc.false_positives, 0, "{sc:?}");
        assert!(sc.delay_s.is_some_and(|d| d <= 0.025), "{sc:?}");
        assert!(isolated_enough(&sc), "{filter:?}: {sc:?}");
    }
}

/// Panda link 7, pick 207 of `isolation_over_many_pushes`: the push at about
/// (0.009, 0.003, 0.173) m in link 7's frame presses along joint 7's axis, so joint 7 carries
/// nothing beyond its noise (−0.0006 N m, against ~10 N m on joints 2 and 4): the isolation test
/// says link 6, and a point of link 6 on the same line of action, with the same force, explains
/// the torques as well as the true point. No torque-only method can tell the two links apart,
/// and the parent is the better explanation of a τ₇ in the noise (a parent's point makes it
/// zero wherever it is; a child's only when its line meets the axis): the pipeline may report
/// link 6 but must then say that another link explains the torques as well. Every sample it
/// puts on another link than 7 must be flagged (`contact_candidates` > 1), with both filters.
/// Until this round it said `panda_link6`, 1 candidate, on every sample: the child's equally
/// good point was compared with its prior penalty added. 160 ms of the push, q̇ noise 2e-3.
#[test]
fn panda_link_7_push_along_joint_7_axis_is_right_or_flagged() {
    // right, or every wrong sample flagged ambiguous
    replay_short_noisy_push("panda_link7", 207, |sc| {
        sc.isolation >= 0.95 || sc.wrong_flagged == 1.0
    });
}

/// The particle filter against the warm-started descent on the same pushes: four points per
/// link on Panda links 3–7, 20 N, clean q̇ and q̇ noise 2e-3 rad/s; prints per link and filter
/// the median detection delay, the isolation, the median point error, the median settled force
/// RMS, the median candidate count and the median µs per tick in contact. Long (40 simulated
/// pushes): `cargo test --release --test integration contact_pipeline::filters -- --ignored
/// --nocapture`.
#[test]
#[ignore = "long measurement, see the README's collision section"]
fn filters_compared_on_the_same_pushes() {
    let (model, geo, surfaces, q0) = panda();
    let links = [
        "panda_link3",
        "panda_link4",
        "panda_link5",
        "panda_link6",
        "panda_link7",
    ];
    let filters = [FilterKind::Particle, FilterKind::Descent];
    eprintln!("| q̇ noise | link | filter | delay (median) | isolation (min) | point error (median) | force RMS settled (median) | candidates | µs/tick |");
    eprintln!("|---|---|---|---|---|---|---|---|---|");
    for noise in [0.0, 2e-3] {
        let mut all: Vec<Vec<PushScore>> = vec![Vec::new(); filters.len()];
        for link in links {
            let mut per: Vec<Vec<PushScore>> = vec![Vec::new(); filters.len()];
            for pick in 0..4u64 {
                let push = push_at(&model, &geo, &q0, link, 100 + pick, 20.0);
                let log = simulate_push(&model, &q0, &push, 1.5, 2.0, 2.05, noise);
                for (i, f) in filters.iter().enumerate() {
                    let sc = score(&model, &surfaces, &log, &push, *f);
                    assert_eq!(sc.false_positives, 0, "{sc:?}");
                    per[i].push(sc);
                }
            }
            for (i, f) in filters.iter().enumerate() {
                eprintln!("| {noise:.0e} | {link} | {f:?} | {} |", summary(&per[i]));
                all[i].append(&mut per[i]);
            }
        }
        for (i, f) in filters.iter().enumerate() {
            eprintln!("| {noise:.0e} | all | {f:?} | {} |", summary(&all[i]));
        }
    }
}

/// Isolation and localization over more pushes than the filters table's: 16 points per link on
/// Panda links 3–7 (picks 200–215), 20 N, particle filter, q̇ noise 2e-3 rad/s and clean.
/// Prints per link the pushes isolated on fewer than 95 % of their samples, the worst, and, on
/// the wrong samples, how often the pipeline flagged its estimate as ambiguous (more than one
/// candidate): a push whose line of action crosses the next joint's axis leaves that joint
/// nothing, and the torques cannot tell the two links apart
/// (`line_of_action_through_the_next_axis_what_the_motion_tells`). Then the point error: the
/// median over the pushes of each push's median ‖p̂ − p‖, and the worst push's; and the median
/// candidate count. `cargo test --release --test integration contact_pipeline::isolation_over
/// -- --ignored --nocapture`.
#[test]
#[ignore = "long measurement, see the README's collision section"]
fn isolation_over_many_pushes() {
    let (model, geo, surfaces, q0) = panda();
    for noise in [2e-3, 0.0] {
        let mut rows = Vec::new();
        for link in [
            "panda_link3",
            "panda_link4",
            "panda_link5",
            "panda_link6",
            "panda_link7",
        ] {
            let mut scores = Vec::new();
            for pick in 200..216u64 {
                let push = push_at(&model, &geo, &q0, link, pick, 20.0);
                let log = simulate_push(&model, &q0, &push, 1.5, 2.0, 2.05, noise);
                let sc = score(&model, &surfaces, &log, &push, FilterKind::Particle);
                assert_eq!(sc.false_positives, 0, "{sc:?}");
                if sc.isolation < 0.95 || sc.median_error_m > 0.05 {
                    eprintln!("  pick {pick}: {sc:?}");
                }
                scores.push((pick, sc));
            }
            rows.push(format!("| {link} | {} |", isolation_row(&scores)));
        }
        eprintln!("q̇ noise {noise:.0e} rad/s");
        eprintln!("| link | pushes | below 95 % | worst | wrong samples flagged ambiguous | point error (median) | worst push (median error) | candidates (median) |");
        eprintln!("|---|---|---|---|---|---|---|---|");
        for r in &rows {
            eprintln!("{r}");
        }
    }
}

/// One row of `isolation_over_many_pushes`' table (without the link and the last column).
fn isolation_row(scores: &[(u64, PushScore)]) -> String {
    let below: Vec<&PushScore> = scores
        .iter()
        .map(|(_, s)| s)
        .filter(|s| s.isolation < 0.95)
        .collect();
    let worst = scores
        .iter()
        .map(|(_, s)| s.isolation)
        .fold(f64::INFINITY, f64::min);
    let flagged: Vec<String> = below
        .iter()
        .map(|s| format!("{:.0} %", s.wrong_flagged * 100.0))
        .collect();
    let mut errs: Vec<f64> = scores.iter().map(|(_, s)| s.median_error_m).collect();
    let mut cands: Vec<f64> = scores.iter().map(|(_, s)| s.candidates as f64).collect();
    let (worst_pick, worst_err) = scores
        .iter()
        .map(|(p, s)| (*p, s.median_error_m))
        .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
    format!(
        "{} | {} | {:.1} % | {} | {:.1} mm | {:.1} mm (pick {worst_pick}) | {}",
        scores.len(),
        below.len(),
        worst * 100.0,
        if flagged.is_empty() {
            "—".to_string()
        } else {
            flagged.join(", ")
        },
        median(&mut errs) * 1e3,
        worst_err * 1e3,
        median(&mut cands),
    )
}

/// One table row's cells for `scores`: medians over the pushes (isolation: the worst).
fn summary(scores: &[PushScore]) -> String {
    let col = |f: &dyn Fn(&PushScore) -> f64| {
        let mut v: Vec<f64> = scores.iter().map(f).collect();
        median(&mut v)
    };
    let worst_isolation = scores
        .iter()
        .map(|s| s.isolation)
        .fold(f64::INFINITY, f64::min);
    format!(
        "{:.1} ms | {:.1} % | {:.1} mm | {:.1} % | {} | {:.1}",
        col(&|s| s.delay_s.map_or(f64::NAN, |d| d * 1e3)),
        worst_isolation * 100.0,
        col(&|s| s.median_error_m * 1e3),
        col(&|s| s.force_rel_rms_settled * 100.0),
        col(&|s| s.candidates as f64),
        col(&|s| s.step_us),
    )
}

/// What the torques can tell on Panda link 3. A point force `f` at `p` on a body makes
/// `τ = J_pᵀ f`; with joints 1–3 upstream only three torques carry it, and the axes of joints
/// 1–3 meet at one point `O` (the shoulder, the origin of `panda_link2`): a force along `p − O`
/// makes no torque at all, so at every point of the link `J_pᵀ` has rank 2 and the torques fix
/// the force only up to that component. The fit's force range at the point says so (> 10 %:
/// undetermined), while on link 6 (six joints upstream) the same construction is determined.
#[test]
fn panda_link_3_forces_through_the_shoulder_are_invisible() {
    use sensorless::contact::localize::{JointRows, FORCE_AMBIGUITY};
    use sensorless::contact::point_force_torques;
    let (model, _geo, surfaces, q0) = panda();
    let mut ws = Workspace::new(&model);
    let mut rows = JointRows::new(&model);
    let frame = |name: &str| model.frame_id(name).expect(name);
    let shoulder = frame_pose(&model, &mut ws, &q0, frame("panda_link2")).trans;
    let n = model.dof();
    let mut tau = vec![0.0; n];
    let inv_var = vec![1.0; n];
    for (link, determined) in [("panda_link3", false), ("panda_link6", true)] {
        let body = model.frames()[frame(link)].body.unwrap();
        let surf = surfaces.iter().find(|s| s.body == body).expect("surface");
        let pose = frame_pose(&model, &mut ws, &q0, frame(link));
        let (mut worst_null, mut undetermined) = (0.0f64, 0usize);
        for s in surf.samples.iter().step_by(7) {
            let p = pose.rot * s.point + pose.trans;
            // a force along the lever arm from the shoulder: invisible to joints 1–3 on link 3
            let radial = (p - shoulder).normalize() * 10.0;
            point_force_torques(&model, &mut ws, &mut rows, &q0, body, &p, &radial, &mut tau);
            let t: f64 = tau.iter().map(|v| v * v).sum::<f64>().sqrt();
            worst_null = worst_null.max(t);
            // a push into the surface, tilted inside the cone: what does the fit make of it?
            let nw = pose.rot * s.normal;
            let tilt = nw.cross(&Vector3::new(0.3, 0.5, 0.8)).normalize();
            let f = (-nw + tilt * 0.2) * 20.0;
            point_force_torques(&model, &mut ws, &mut rows, &q0, body, &p, &f, &mut tau);
            let fit = rows.fit(body, &pose.rot, &pose.trans, &tau, &inv_var);
            let pf = fit.fit(&s.point, &s.normal, 0.5);
            let range = fit.force_range(&s.point, &s.normal, 0.5, &pf, 6.0 * 1e-6);
            if range > FORCE_AMBIGUITY {
                undetermined += 1;
            }
        }
        let total = surf.samples.iter().step_by(7).count();
        eprintln!(
            "{link}: |τ| of a 10 N force through the shoulder ≤ {worst_null:.2e} N m; force undetermined at {undetermined} of {total} points"
        );
        if determined {
            assert!(worst_null > 0.1, "{link}: {worst_null}");
            assert_eq!(undetermined, 0, "{link}");
        } else {
            assert!(worst_null < 1e-9, "{link}: {worst_null}");
            assert_eq!(undetermined, total, "{link}");
        }
    }
}

/// Where the torques fix the point only up to a curve, the pipeline reports the medoid of the
/// equally good points, not the best sample. On Panda link 3 the three torques fix the moment
/// about the shoulder `O` (joints 1–3 meet there): every point of the link's surface on the
/// plane through `O` ⊥ that moment, pushing in within the cone, explains them exactly, and the
/// best sample is whichever sample the 6 mm sampling puts nearest that curve, anywhere along
/// it. Exact torques of 20 N pushes at 16 points of link 3 drawn independently of the samples,
/// σ = 0.05 N m per joint, one exhaustive pass each: the reported point's mean and median
/// error must be below those of the best sample (found here by brute force over every sample,
/// independently of the localizer), by 10 % at least. What to expect: for a truth and a best
/// point both uniform along a curve of length `L`, the best is `L/3` off on average and the
/// middle `L/4`: at most 25 % better (measured: 52.4 against 63.6 mm mean, 51.9 against 64.9
/// median). Before the medoid the localizer reported the best sample itself: equal errors,
/// the test fails.
#[test]
fn panda_link_3_reports_the_medoid_of_the_equally_good_points() {
    use sensorless::contact::localize::{JointRows, LocalizeConfig, Localizer, WrenchFit};
    use sensorless::contact::point_force_torques;
    let (model, geo, surfaces, q0) = panda();
    let mut ws = Workspace::new(&model);
    let mut rows = JointRows::new(&model);
    let frame = model.frame_id("panda_link3").unwrap();
    let body = model.frames()[frame].body.unwrap();
    let slot = surfaces.iter().position(|s| s.body == body).unwrap();
    let surf = &surfaces[slot];
    let pose = frame_pose(&model, &mut ws, &q0, frame);
    let n = model.dof();
    let mut tau = vec![0.0; n];
    let inv_var = vec![1.0 / (0.05 * 0.05); n];
    let cfg = LocalizeConfig::default();
    let (mut reported, mut best) = (Vec::new(), Vec::new());
    let mut cands = Vec::new();
    for pick in 300..316u64 {
        let push = push_at(&model, &geo, &q0, "panda_link3", pick, 20.0);
        let p = pose.rot * push.point + pose.trans;
        point_force_torques(
            &model,
            &mut ws,
            &mut rows,
            &q0,
            body,
            &p,
            &push.force,
            &mut tau,
        );
        let mut fits = vec![WrenchFit::default(); surfaces.len()];
        fits[slot] = rows.fit(body, &pose.rot, &pose.trans, &tau, &inv_var);
        let mut loc = Localizer::new(cfg);
        loc.set_joints(n);
        loc.reserve(surf.samples.len());
        let got = loc.update(&surfaces, &fits, &[slot as u16]).unwrap();
        assert_eq!(got.slot, slot);
        let argmin = surf
            .samples
            .iter()
            .min_by(|a, b| {
                let ca = fits[slot].fit(&a.point, &a.normal, cfg.mu).cost;
                let cb = fits[slot].fit(&b.point, &b.normal, cfg.mu).cost;
                ca.total_cmp(&cb)
            })
            .unwrap();
        reported.push((got.point - push.point).norm());
        best.push((argmin.point - push.point).norm());
        cands.push(got.candidates as f64);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (mean_rep, mean_best) = (mean(&reported), mean(&best));
    let (med_rep, med_best) = (median(&mut reported), median(&mut best));
    eprintln!(
        "link 3, 16 points: error mean {:.1} / median {:.1} mm reported, {:.1} / {:.1} mm best sample; candidates median {}",
        mean_rep * 1e3,
        med_rep * 1e3,
        mean_best * 1e3,
        med_best * 1e3,
        median(&mut cands)
    );
    assert!(
        median(&mut cands) >= 3.0,
        "the torques leave a curve: {cands:?}"
    );
    assert!(mean_rep <= 0.9 * mean_best, "{mean_rep} vs {mean_best}");
    assert!(med_rep <= 0.9 * med_best, "{med_rep} vs {med_best}");
}

/// What the arm's motion tells of the pushes of `isolation_over_many_pushes` below 95 % (noisy
/// link 3 pick 209 and link 7 pick 207, clean link 4 pick 203): over the samples scored for
/// isolation, the range of the joint between the true link and the other candidate, that
/// joint's residual in σ, and, from every surface sample of both links (brute force, the
/// per-joint σ as the pipeline forms them), the sum over the samples of the difference of the
/// two links' best costs, each in units of the better one's reduced χ² (`ν` = 2 joints more
/// than the 5 unknowns), the least sum of one *fixed* sample's costs per link (the contact
/// stays put in its link's frame: Manuelli & Tedrake's motion model), and how far each link's
/// best sample travels. `cargo test --release --test integration
/// contact_pipeline::line_of_action -- --ignored --nocapture`.
#[test]
#[ignore = "measurement, see the README's collision section"]
fn line_of_action_through_the_next_axis_what_the_motion_tells() {
    use sensorless::contact::localize::JointRows;
    use sensorless::contact::thresholds::CalibrateConfig;
    use sensorless::contact::{AccelerationFilter, RELATIVE_RESIDUAL_ERROR};
    let (model, geo, surfaces, q0) = panda();
    let n = model.dof();
    // (true link, pick, q̇ noise, the other candidate is the true link's child)
    for (link, pick, noise, other_is_child) in [
        ("panda_link3", 209, 2e-3, false),
        ("panda_link7", 207, 2e-3, false),
        ("panda_link4", 203, 0.0, true),
    ] {
        let push = push_at(&model, &geo, &q0, link, pick, 20.0);
        let log = simulate_push(&model, &q0, &push, 1.5, 2.0, 2.05, noise);
        let truth = model.frames()[model.frame_id(link).unwrap()].body.unwrap();
        let (parent, child) = if other_is_child {
            let c = model.bodies().iter().position(|b| b.parent == Some(truth));
            (truth, c.unwrap())
        } else {
            (model.bodies()[truth].parent.unwrap(), truth)
        };
        let slots = [parent, child].map(|b| surfaces.iter().position(|s| s.body == b).unwrap());
        let joint = model.bodies()[child].coord;
        let mut est = Estimator::new(&model, &EstimatorConfig::default()).unwrap();
        let mut pipe =
            ContactPipeline::new(&model, surfaces.to_vec(), None, ContactConfig::default());
        let mut accel =
            AccelerationFilter::new(n, CalibrateConfig::default().acceleration_filter_hz);
        let mut ws = Workspace::new(&model);
        let mut rows = JointRows::new(&model);
        let mut inv_var = vec![0.0; n];
        let mut fixed = slots.map(|s| vec![0.0; surfaces[s].samples.len()]);
        let mut best_at: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
        let (mut sliding, mut wrong, mut t_det) = (0.0, 0usize, None);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut z = Vec::new();
        for (k, s) in log.samples.iter().enumerate() {
            let e = est
                .step(s.t, s.q.as_slice(), Some(s.dq.as_slice()), s.tau.as_slice())
                .unwrap();
            let tau = e.tau_ext.as_slice().to_vec();
            let ddq = accel.update(s.t, s.dq.as_slice()).to_vec();
            let c = pipe
                .step(s.t, s.q.as_slice(), s.dq.as_slice(), &tau)
                .clone();
            let f = Vector3::from(log.force[k]);
            if f.norm() >= 5.0 && t_det.is_none() && c.collision > 0 {
                t_det = Some(s.t);
            }
            match t_det {
                Some(td) if s.t >= td + 0.02 && f.norm() >= 0.99 * 20.0 => {}
                _ => continue,
            }
            let th = pipe.thresholds().unwrap();
            let floor2 = RELATIVE_RESIDUAL_ERROR.powi(2) * tau.iter().map(|v| v * v).sum::<f64>();
            for j in 0..n {
                let sg = 1.2533 * th.joint[j].scale.at(s.dq[j], ddq[j]);
                inv_var[j] = 1.0 / (sg * sg + floor2);
            }
            sensorless::dynamics::forward_kinematics(&model, &mut ws, s.q.as_slice());
            rows.update(&model, &ws);
            let mut costs: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
            for i in 0..2 {
                let body = surfaces[slots[i]].body;
                let x = *ws.world_from_body(body);
                let fit = rows.fit(body, &x.rot, &x.trans, &tau, &inv_var);
                costs[i] = surfaces[slots[i]]
                    .samples
                    .iter()
                    .map(|p| fit.fit(&p.point, &p.normal, 0.5).cost)
                    .collect();
                let (arg, _) =
                    costs[i]
                        .iter()
                        .enumerate()
                        .fold(
                            (0, f64::INFINITY),
                            |a, (j, &v)| if v < a.1 { (j, v) } else { a },
                        );
                best_at[i].push(arg);
            }
            let best = |i: usize| costs[i].iter().cloned().fold(f64::INFINITY, f64::min);
            let unit = (best(0).min(best(1)) / 2.0).max(1.0);
            for i in 0..2 {
                for (a, c) in fixed[i].iter_mut().zip(&costs[i]) {
                    *a += c / unit;
                }
            }
            sliding += (best(0) - best(1)) / unit;
            wrong += usize::from(c.body != Some(truth));
            z.push(tau[joint] * inv_var[joint].sqrt());
            lo = lo.min(s.q[joint]);
            hi = hi.max(s.q[joint]);
        }
        let least = |v: &[f64]| v.iter().cloned().fold(f64::INFINITY, f64::min);
        let travel = |i: usize| {
            let pts = &surfaces[slots[i]].samples;
            let p0 = pts[best_at[i][0]].point;
            best_at[i]
                .iter()
                .map(|&a| (pts[a].point - p0).norm())
                .fold(0.0, f64::max)
        };
        let m = z.len() as f64;
        let zmean = z.iter().sum::<f64>() / m;
        let zrms = (z.iter().map(|v| v * v).sum::<f64>() / m).sqrt();
        let name = |b: usize| model.bodies()[b].name.clone();
        eprintln!(
            "{link} pick {pick}, q̇ noise {noise:.0e}: {} samples, {wrong} wrong; joint {} moves {:.3} rad; its residual {zmean:.2} σ mean, {zrms:.2} σ RMS; Σ best cost {} − {}: {sliding:.0}; least fixed-sample sum {} {:.0}, {} {:.0}; best sample travels {:.1} mm on {}, {:.1} mm on {}",
            z.len(),
            joint + 1,
            hi - lo,
            name(parent),
            name(child),
            name(parent),
            least(&fixed[0]),
            name(child),
            least(&fixed[1]),
            travel(0) * 1e3,
            name(parent),
            travel(1) * 1e3,
            name(child),
        );
        // what the measurement backs: over the scored samples the joint between the two
        // candidate links turns less than 0.09 rad (measured 0.009, 0.086, 0.039 rad): the motion
        // hardly moves one link against the other, and a contact held fixed in its link
        // cannot tell them apart by moving
        assert!(
            hi - lo < 0.09,
            "{link} pick {pick}: joint {} turns {:.3} rad",
            joint + 1,
            hi - lo
        );
        assert!(!z.is_empty(), "{link} pick {pick}: no sample scored");
        // and that joint carries nothing beyond its noise (measured 1.11, 0.20, 0.00 σ RMS)
        assert!(
            zrms < 3.0,
            "{link} pick {pick}: joint {} at {zrms:.2} σ RMS",
            joint + 1
        );
    }
}
