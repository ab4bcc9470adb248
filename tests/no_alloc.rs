//! The hot paths allocate nothing after construction (RigidBodyDynamics.jl's `@allocated == 0`,
//! made a test): a counting global allocator wraps the system one and counts, per thread, the
//! allocations made while a closure runs.
//!
//! Covered: RNEA (with and without external wrenches), the gravity, Coriolis and momentum
//! variants, CRBA, ABA on the UR5 and the dense mimic path on the free Panda, the torque
//! regressor and its momentum form (full, and times a parameter map), frame Jacobian, velocity
//! and `J̇q̇`; one `Estimator::step` tick after warm-up (masses map with RLS, the full inertial
//! map with the gradient law, no adaptation, the momentum observer, the base parameters with RLS
//! and with the gradient law, RLS with forgetting and a payload, friction, armature, one link's
//! mass by name, learning until `auto`, the wrench; the bandwidth chooser with a fit's
//! measured free-motion error, and `tau_ext_sd` read from its table at the row's cutoff); the
//! contact pipeline of `estimate --contacts` (both filters); `Simulator::advance` with a force
//! profile, with a wall and with an obstacle on the Panda's link 6; `simulate`'s per-tick recording
//! (both CSV rows, the running metrics, the cutoff sweep).

use nalgebra::DMatrix;
use sensorless::dynamics::{
    coriolis_torques, forward_dynamics, frame_jacobian, frame_jdot_qd, frame_velocity,
    gravity_torques, inverse_dynamics, mass_matrix, momentum_and_beta, momentum_regressors,
    torque_regressor, MappedMomentumRegressors, ParamMap, Workspace,
};
use sensorless::model::{BuildOptions, Model};
use sensorless::observer::adapt::Method;
use sensorless::observer::{Estimator, EstimatorConfig, ObserverKind};
use sensorless::sim::contact::{ContactParams, EnvShape, Environment, ToolShape};
use sensorless::sim::{ForceProfile, Simulator};
use sensorless::spatial::Force;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ACTIVE: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    // `try_with`: the thread-locals may be gone while a thread shuts down
    let _ = ACTIVE.try_with(|a| {
        if a.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations (alloc, alloc_zeroed, realloc) made on this thread while `f` runs.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    ACTIVE.with(|a| a.set(true));
    f();
    ACTIVE.with(|a| a.set(false));
    COUNT.with(|c| c.get())
}

fn assert_no_alloc(what: &str, f: impl FnOnce()) {
    let n = allocations(f);
    assert_eq!(n, 0, "{what}: {n} allocation(s)");
}

fn repo(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn ur5() -> Model {
    Model::from_urdf_file(&repo("robots/ur5.urdf"), &BuildOptions::default()).unwrap()
}

fn panda(locked: bool) -> Model {
    let opts = BuildOptions {
        locks: if locked {
            vec![("panda_finger_joint1".to_string(), 0.0)]
        } else {
            Vec::new()
        },
        ..Default::default()
    };
    Model::from_urdf_file(&repo("tests/fixtures/reference/urdf/panda.urdf"), &opts).unwrap()
}

fn state(n: usize, k: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let q = (0..n).map(|i| 0.3 * (0.7 * i as f64 + k).sin()).collect();
    let qd = (0..n).map(|i| 0.5 * (0.3 * i as f64 + k).cos()).collect();
    let qdd = (0..n).map(|i| 0.4 * (0.9 * i as f64 - k).sin()).collect();
    (q, qd, qdd)
}

#[test]
fn the_counter_counts() {
    assert!(allocations(|| drop(std::hint::black_box(vec![1u8; 16]))) >= 1);
    assert_eq!(allocations(|| ()), 0);
}

fn dynamics_allocate_nothing(name: &str, model: &Model) {
    let n = model.dof();
    let mut ws = Workspace::new(model);
    let (q, qd, qdd) = state(n, 0.4);
    let mut out = vec![0.0; n];
    let mut out2 = vec![0.0; n];
    let mut m = DMatrix::zeros(n, n);
    let mut y = DMatrix::zeros(n, model.nparams());
    let mut y2 = DMatrix::zeros(n, model.nparams());
    let mut j = DMatrix::zeros(6, n);
    let f_ext = vec![Force::ZERO; model.nbodies()];
    let frame = model.default_frame();
    let tau: Vec<f64> = qdd.iter().map(|a| 3.0 * a).collect();
    // once before counting, so that nothing lazy (e.g. stdout locks) lands in the count
    inverse_dynamics(model, &mut ws, &q, &qd, &qdd, None, &mut out);
    for k in 0..3 {
        let (q, qd, qdd) = state(n, 0.4 + k as f64);
        assert_no_alloc(&format!("{name}: inverse_dynamics"), || {
            inverse_dynamics(model, &mut ws, &q, &qd, &qdd, None, &mut out)
        });
        assert_no_alloc(&format!("{name}: inverse_dynamics with f_ext"), || {
            inverse_dynamics(model, &mut ws, &q, &qd, &qdd, Some(&f_ext), &mut out)
        });
        assert_no_alloc(&format!("{name}: gravity_torques"), || {
            gravity_torques(model, &mut ws, &q, &mut out)
        });
        assert_no_alloc(&format!("{name}: coriolis_torques"), || {
            coriolis_torques(model, &mut ws, &q, &qd, &mut out)
        });
        assert_no_alloc(&format!("{name}: momentum_and_beta"), || {
            momentum_and_beta(model, &mut ws, &q, &qd, &mut out, &mut out2)
        });
        assert_no_alloc(&format!("{name}: mass_matrix"), || {
            mass_matrix(model, &mut ws, &q, &mut m)
        });
        assert_no_alloc(&format!("{name}: forward_dynamics"), || {
            forward_dynamics(model, &mut ws, &q, &qd, &tau, None, &mut out)
        });
        assert_no_alloc(&format!("{name}: forward_dynamics with f_ext"), || {
            forward_dynamics(model, &mut ws, &q, &qd, &tau, Some(&f_ext), &mut out)
        });
        assert_no_alloc(&format!("{name}: torque_regressor"), || {
            torque_regressor(model, &mut ws, &q, &qd, &qdd, &mut y)
        });
        assert_no_alloc(&format!("{name}: momentum_regressors"), || {
            momentum_regressors(model, &mut ws, &q, &qd, &mut y, &mut y2)
        });
        for map in [ParamMap::masses(model), ParamMap::inertial(model)] {
            let p = map.len();
            let mut mapped = MappedMomentumRegressors::new(model, &map);
            let (mut yp, mut yb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
            let (mut yp0, mut yb0) = (vec![0.0; n], vec![0.0; n]);
            assert_no_alloc(
                &format!("{name}: MappedMomentumRegressors::compute"),
                || {
                    mapped.compute(
                        model, &mut ws, &q, &qd, &mut yp, &mut yp0, &mut yb, &mut yb0,
                    )
                },
            );
            assert_no_alloc(&format!("{name}: ParamMap::apply"), || {
                map.apply(&y, &mut yp, &mut yp0)
            });
        }
        assert_no_alloc(&format!("{name}: frame_jacobian"), || {
            frame_jacobian(model, &mut ws, &q, frame, &mut j);
        });
        assert_no_alloc(&format!("{name}: frame_velocity"), || {
            frame_velocity(model, &mut ws, &q, &qd, frame);
        });
        assert_no_alloc(&format!("{name}: frame_jdot_qd"), || {
            frame_jdot_qd(model, &mut ws, &q, &qd, frame);
        });
    }
}

#[test]
fn dynamics_on_the_ur5_allocate_nothing() {
    // ABA path
    dynamics_allocate_nothing("ur5", &ur5());
}

#[test]
fn dynamics_on_the_panda_allocate_nothing() {
    // free fingers: one mimic follower (a body driven by another joint's coordinate), so forward
    // dynamics takes the dense (CRBA + Cholesky) path
    let free = panda(false);
    assert!(free.nbodies() > free.dof());
    dynamics_allocate_nothing("panda (mimic)", &free);
    dynamics_allocate_nothing("panda (locked)", &panda(true));
}

/// A periodic contact-free trajectory sample with its exact torques.
fn sample(model: &Model, ws: &mut Workspace, k: usize) -> (f64, Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = model.dof();
    let t = k as f64 * 1e-3;
    let q: Vec<f64> = (0..n)
        .map(|j| 0.3 * (2.0 * t + 0.7 * j as f64).sin())
        .collect();
    let qd: Vec<f64> = (0..n)
        .map(|j| 0.6 * (2.0 * t + 0.7 * j as f64).cos())
        .collect();
    let qdd: Vec<f64> = (0..n).map(|j| -4.0 * q[j]).collect();
    let mut tau = vec![0.0; n];
    inverse_dynamics(model, ws, &q, &qd, &qdd, None, &mut tau);
    (t, q, qd, tau)
}

fn estimator_allocates_nothing(what: &str, model: &Model, cfg: &EstimatorConfig) {
    let mut est = Estimator::new(model, cfg).unwrap();
    let mut ws = Workspace::new(model);
    let samples: Vec<_> = (0..400).map(|k| sample(model, &mut ws, k)).collect();
    // from the first sample (M_n fixed there), past the automatic-bandwidth window (200
    // samples, then the warm-up replay) and several parameter snapshots
    for (k, (t, q, qd, tau)) in samples.iter().enumerate() {
        assert_no_alloc(&format!("{what}: Estimator::step (tick {k})"), || {
            est.step(*t, q, Some(qd), tau).unwrap();
        });
    }
    // q̇ differentiated from q
    let (t, q, _, tau) = sample(model, &mut ws, 400);
    assert_no_alloc(&format!("{what}: Estimator::step without q̇"), || {
        est.step(t, &q, None, &tau).unwrap();
    });
}

fn configs(model: &Model) -> Vec<(&'static str, EstimatorConfig)> {
    let n = model.dof();
    // one link's mass by its own name (a selection map, not a whole map)
    let one_mass = ParamMap::masses(model).names[1].clone();
    let cfg = |adapt: &[&str], method, observer| EstimatorConfig {
        adapt: adapt.iter().map(|s| s.to_string()).collect(),
        method,
        observer,
        ..Default::default()
    };
    vec![
        (
            "masses, rls",
            cfg(&["masses"], Method::Rls, ObserverKind::Dob),
        ),
        (
            "inertial, gradient",
            cfg(&["inertial"], Method::Gradient, ObserverKind::Dob),
        ),
        ("no adaptation", cfg(&[], Method::Rls, ObserverKind::Dob)),
        (
            "base parameters, rls",
            cfg(&["base"], Method::Rls, ObserverKind::Dob),
        ),
        (
            "momentum observer, masses, rls",
            cfg(&["masses"], Method::Rls, ObserverKind::Momentum),
        ),
        (
            "friction, given M_n, learning until 0.3 s",
            EstimatorConfig {
                nominal_inertia: Some(vec![0.5; n]),
                learn_until: Some(sensorless::observer::LearnUntil::Time(0.3)),
                ..cfg(&["friction"], Method::Rls, ObserverKind::Dob)
            },
        ),
        (
            "fixed cutoff, first order, momentum observer",
            EstimatorConfig {
                cutoff_hz: Some(15.0),
                filter_order: Some(1),
                ..cfg(&[], Method::Rls, ObserverKind::Momentum)
            },
        ),
        (
            "inertial and friction, rls with forgetting, payload",
            EstimatorConfig {
                forgetting: 0.999,
                payload: Some(vec![0.5, 0.0, 0.0, 0.05]),
                ..cfg(&["inertial", "friction"], Method::Rls, ObserverKind::Dob)
            },
        ),
        (
            "base parameters, gradient",
            cfg(&["base"], Method::Gradient, ObserverKind::Dob),
        ),
        (
            "armature, rls, detector armed after 0.1 s, learning until auto",
            EstimatorConfig {
                contact_arm_s: Some(0.1),
                learn_until: Some(sensorless::observer::LearnUntil::Keyword("auto".into())),
                ..cfg(&["armature"], Method::Rls, ObserverKind::Dob)
            },
        ),
        (
            "one link's mass and friction, gradient",
            EstimatorConfig {
                adapt: vec![one_mass, "friction".into()],
                ..cfg(&[], Method::Gradient, ObserverKind::Dob)
            },
        ),
        (
            "fixed cutoff, masses, gradient, wrench",
            EstimatorConfig {
                cutoff_hz: Some(20.0),
                wrench: true,
                ..cfg(&["masses"], Method::Gradient, ObserverKind::Dob)
            },
        ),
    ]
}

#[test]
fn estimator_tick_allocates_nothing_on_the_panda() {
    let model = panda(true);
    for (what, cfg) in configs(&model) {
        estimator_allocates_nothing(&format!("panda, {what}"), &model, &cfg);
    }
}

#[test]
fn estimator_tick_allocates_nothing_on_the_ur5() {
    let model = ur5();
    for (what, cfg) in configs(&model) {
        estimator_allocates_nothing(&format!("ur5, {what}"), &model, &cfg);
    }
}

/// A `--fit` with the sd's table: the bandwidth chooser weighing the fit's measured
/// free-motion error (its choice at the end of the warm-up included), and `tau_ext_sd` read
/// from the table at the row's cutoff, allocate nothing per tick.
#[test]
fn estimator_with_a_measured_error_and_tau_ext_sd_allocate_nothing() {
    use sensorless::observer::uncertainty::{CutoffLevel, ResidualModel, TauExtSd};
    let model = ur5();
    let n = model.dof();
    let mut est = Estimator::new(&model, &EstimatorConfig::default()).unwrap();
    est.set_free_motion_error(&[1.0, 10.0, 80.0], &[0.01, 0.05, 2.0]);
    let level = |hz: f64| CutoffLevel {
        cutoff_hz: hz,
        variance_at_rest: vec![1e-3 * hz; n],
        variance_per_speed2: vec![1e-4; n],
        mean_square: vec![1e-3 * hz; n],
    };
    let mut sd = TauExtSd::new(ResidualModel {
        joints: model.coord_names(),
        variance_at_rest: vec![1e-3; n],
        variance_per_speed2: vec![0.0; n],
        by_cutoff: vec![level(1.0), level(10.0), level(80.0)],
        prediction_factor: 1.5,
    });
    let mut ws = Workspace::new(&model);
    let samples: Vec<_> = (0..400).map(|k| sample(&model, &mut ws, k)).collect();
    // the first row keeps q for the differenced speed
    let (t, q, qd, tau) = &samples[0];
    let hz = est.step(*t, q, Some(qd), tau).unwrap().cutoff_hz;
    sd.step(*t, q, None, hz);
    for (k, (t, q, qd, tau)) in samples.iter().enumerate().skip(1) {
        assert_no_alloc(
            &format!("measured error: Estimator::step (tick {k})"),
            || {
                let hz = est.step(*t, q, Some(qd), tau).unwrap().cutoff_hz;
                sd.step(*t, q, None, hz);
            },
        );
    }
}

#[test]
fn simulator_advance_allocates_nothing() {
    let model = ur5();
    let n = model.dof();
    let frame = model.default_frame();
    let (q0, qd0, _) = state(n, 0.2);
    let profile = ForceProfile {
        start: 0.0,
        end: 1.0,
        offset: [1.0, 0.0, -2.0],
        amplitude: [0.5, 0.5, 0.0],
        omega: 3.0,
        phase: 0.0,
        // at a point on another link: the point-Jacobian path of the truth report
        link: Some("wrist_2_link".into()),
        point: [0.01, 0.02, 0.03],
    };
    let mut sim = Simulator::new(model.clone(), &q0, &qd0, 2.5e-4, frame, Some(profile), None);
    let tau = vec![0.5; n];
    sim.advance(&tau, 1e-3);
    for k in 0..20 {
        assert_no_alloc(
            &format!("Simulator::advance with a force (tick {k})"),
            || {
                sim.advance(&tau, 1e-3);
            },
        );
    }
    // a wall the tool touches: the contact query runs every RK4 stage
    let mut ws = Workspace::new(&model);
    let pose = sensorless::dynamics::frame_pose(&model, &mut ws, &q0, frame);
    let env = Environment::new(
        &[EnvShape::HalfSpace {
            point: [pose.trans.x, pose.trans.y, pose.trans.z + 0.001],
            normal: [0.0, 0.0, 1.0],
        }],
        ContactParams {
            stiffness: 1e4,
            damping: 10.0,
            friction: 0.3,
            friction_smoothing: 0.01,
        },
    )
    .unwrap();
    let mut sim = Simulator::new(
        model,
        &q0,
        &vec![0.0; n],
        2.5e-4,
        frame,
        None,
        Some((env, ToolShape::Ball { radius: 0.01 })),
    );
    sim.advance(&tau, 1e-3);
    assert!(
        sim.report().contact.in_contact,
        "the tool should touch the wall"
    );
    for k in 0..20 {
        assert_no_alloc(&format!("Simulator::advance in contact (tick {k})"), || {
            sim.advance(&tau, 1e-3);
        });
    }
}

/// `Simulator::advance` with a box obstacle pressed by the Panda's link 6 (convex hulls of the
/// collision meshes, GJK + EPA every RK4 stage), once EPA's buffers have grown.
#[test]
fn simulator_with_obstacles_allocates_nothing_on_the_panda() {
    use sensorless::sim::obstacle::{ObstacleKind, ObstacleSpec, Obstacles};
    // the Panda with its STL collision meshes (the fixture has none)
    let opts = BuildOptions {
        locks: vec![("panda_finger_joint1".to_string(), 0.02)],
        ..Default::default()
    };
    let model = Model::from_urdf_file(&repo("robots/panda/panda.urdf"), &opts).unwrap();
    let n = model.dof();
    let q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let frame = model.default_frame();
    // the box's −x face 5 mm behind link 6's front (x = 0.35 at this pose)
    let spec = ObstacleSpec {
        kind: ObstacleKind::Box,
        position: [0.445, 0.0, 0.8],
        rpy: [0.0; 3],
        size: Some([0.2, 0.3, 0.2]),
        radius: None,
        length: None,
        stiffness: 1e4,
        damping: 20.0,
        friction: 0.2,
    };
    let obstacles = Obstacles::new(&model, &[spec], Default::default()).unwrap();
    let mut sim = Simulator::new(model.clone(), &q0, &vec![0.0; n], 2.5e-4, frame, None, None);
    sim.set_obstacles(obstacles);
    let mut ws = Workspace::new(&model);
    let mut tau = vec![0.0; n];
    gravity_torques(&model, &mut ws, &q0, &mut tau);
    tau[1] += 20.0; // the shoulder pushes link 6 into the box
                    // EPA's polytope buffers grow (geometrically) to the largest polytope met, then stay
    for _ in 0..200 {
        sim.advance(&tau, 1e-3);
    }
    assert!(
        !sim.obstacle_contacts().is_empty(),
        "link 6 should press the box"
    );
    for k in 0..100 {
        assert_no_alloc(
            &format!("Simulator::advance against an obstacle (tick {k})"),
            || {
                sim.advance(&tau, 1e-3);
            },
        );
    }
    assert!(!sim.obstacle_contacts().is_empty(), "still pressing");
}

/// The Panda with its collision meshes (finger locked) and the surface samples the contact
/// pipeline searches.
fn panda_with_surfaces() -> (
    Model,
    sensorless::geometry::RobotGeometry,
    Vec<sensorless::contact::surface::LinkSurface>,
) {
    use sensorless::contact::surface::{robot_surfaces, DEFAULT_MAX_SAMPLES, DEFAULT_SPACING};
    let opts = sensorless::model::BuildOptions {
        locks: vec![("panda_finger_joint1".to_string(), 0.0)],
        ..Default::default()
    };
    let model = Model::from_urdf_file(&repo("robots/panda/panda.urdf"), &opts).unwrap();
    let geo = sensorless::geometry::RobotGeometry::build(&model, &Default::default()).unwrap();
    let surfaces = robot_surfaces(&model, &geo, DEFAULT_SPACING, DEFAULT_MAX_SAMPLES);
    (model, geo, surfaces)
}

/// `ContactPipeline::step` in contact (detect, isolate, locate on the Panda's collision meshes),
/// after the contact was first found (that first tick searches every sample into preallocated
/// buffers too, and is checked as well).
#[test]
fn contact_pipeline_allocates_nothing_on_the_panda() {
    use sensorless::contact::localize::JointRows;
    use sensorless::contact::thresholds::Thresholds;
    use sensorless::contact::{point_force_torques, ContactConfig, ContactPipeline, FilterKind};
    let (model, _geo, surfaces) = panda_with_surfaces();
    let last = surfaces.last().unwrap();
    let (body, sp) = (last.body, last.samples[7]);
    let n = model.dof();
    for filter in [FilterKind::Particle, FilterKind::Descent] {
        let mut cfg = ContactConfig::default();
        cfg.localize.filter = filter;
        let th = Thresholds::constant(&model.coord_names(), 0.02, 0.1, 0.3);
        let mut pipe = ContactPipeline::new(&model, surfaces.clone(), Some(th), cfg);
        let mut ws = Workspace::new(&model);
        let mut rows = JointRows::new(&model);
        let mut tau = vec![0.0; n];
        for k in 0..60 {
            let (t, q, qd, _) = sample(&model, &mut ws, k);
            sensorless::dynamics::forward_kinematics(&model, &mut ws, &q);
            let x = *ws.world_from_body(body);
            let p = x.rot * sp.point + x.trans;
            let f = x.rot * (-sp.normal * 20.0);
            point_force_torques(&model, &mut ws, &mut rows, &q, body, &p, &f, &mut tau);
            if k < 10 {
                tau.fill(0.0);
            }
            assert_no_alloc(
                &format!("ContactPipeline::step {filter:?} (tick {k})"),
                || {
                    pipe.step(t, &q, &qd, &tau);
                },
            );
        }
    }
}

/// `simulate`'s per-tick recording (`scenario::output::Outputs`): both CSV rows into their
/// files, the running metrics (force window, settle time, hybrid steps, collision), the
/// figures' copy and the cutoff sweep's 24 estimators, once the row buffer has grown.
#[test]
fn simulate_outputs_record_allocates_nothing() {
    use sensorless::scenario::metrics::RunStats;
    use sensorless::scenario::output::Outputs;
    use sensorless::scenario::run::{ContactTruthRow, Recorder, RunInfo, Tick};
    let model = ur5();
    let n = model.dof();
    let dir = std::env::temp_dir().join(format!(
        "sensorless_no_alloc_outputs_{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let info = RunInfo {
        name: "no-alloc".into(),
        joints: model.coord_names(),
        param_names: vec!["a.mass".into(), "b.mass".into()],
        param_true: vec![1.0, 2.0],
        param_initial: vec![0.5, 1.0],
        dt: 1e-3,
        ticks: 200,
        normal: Some([0.0, 0.0, 1.0]),
        frame_names: model.frames().iter().map(|f| f.name.clone()).collect(),
        body_names: model.bodies().iter().map(|b| b.name.clone()).collect(),
        has_pipeline: true,
        has_obstacles: true,
        ..Default::default()
    };
    let bodies = info.body_names.len();
    let steps = [[0.01, 2.0], [0.1, 5.0]];
    let stats = RunStats::new(Some(&steps), Some(model.clone()));
    let mut out = Outputs::create(&dir, 0.2, stats).unwrap();
    out.start(&info).unwrap();
    let (q, qd, tau) = state(n, 0.1);
    let tau_ext: Vec<f64> = tau.iter().map(|t| 0.1 * t).collect();
    let theta = [1.0, 2.1];
    // the pipeline's estimates: a new episode (another link, or none) on every tick, so that
    // the arm figure's episodes open and close inside the checked ticks
    let located: Vec<sensorless::contact::ContactEstimate> = (0..3)
        .map(|i| sensorless::contact::ContactEstimate {
            collision: (i % 3) as u8,
            body: Some(i % bodies),
            candidates: 1,
            point: [0.1, 0.2, 0.3],
            force: [1.0, 0.0, -2.0],
            ..Default::default()
        })
        .collect();
    let tick = |k: usize| {
        let push = k.is_multiple_of(3);
        let f = [0.0, 0.0, k as f64];
        Tick {
            k,
            t: k as f64 * 1e-3,
            q: &q,
            q_meas: &q,
            dq_meas: &qd,
            q_ref: &q,
            tau: &tau,
            tau_d_hat: &tau_ext,
            tau_d_model: &tau_ext,
            tau_ext_true: &tau_ext,
            tau_ext_hat: &tau,
            f_true: if push { f } else { [0.0; 3] },
            f_hat: [0.1, 0.2, 0.3 * k as f64],
            f_ref: Some([0.0, 0.0, 2.0]),
            theta: &theta,
            sigma_min: 0.2,
            contact: push,
            learning: !push,
            contact_true: push.then_some(ContactTruthRow {
                frame: 1,
                point: [0.1, 0.2, 0.3],
                force: f,
            }),
            collision: Some(((k % 3) as u8, Some(k % bodies))),
            located: Some(&located[k % 3]),
            tool_pos: [0.4, 0.1, 0.3],
            path_ref: [0.4, 0.1, 0.29],
            energy: k.is_multiple_of(10).then_some(1.5),
        }
    };
    for k in 0..60 {
        out.record(&tick(k)).unwrap();
    }
    for k in 60..200 {
        assert_no_alloc(&format!("Outputs::record (tick {k})"), || {
            out.record(&tick(k)).unwrap();
        });
    }
    drop(out); // a run that is not committed leaves nothing
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "temporary files left"
    );
    std::fs::remove_dir(&dir).unwrap();
}

/// The joint log's reading and writing, row by row, once the row buffers have grown: lines
/// split at their commas (LF and CRLF, an extra column, input longer than the reader's
/// buffer), lines with a quote read by the csv crate, and `write_row` into a grown buffer.
#[test]
fn joint_log_rows_allocate_nothing() {
    use sensorless::io::joint_log::{write_row, JointLogReader, Sample};
    let joints = ["a".to_string(), "b".to_string()];
    let mut text = String::from("t,q.a,q.b,dq.a,dq.b,tau.a,tau.b,note\n");
    for k in 0..20_000 {
        let x = k as f64 * 1e-3;
        // the first quoted note the longest: the csv crate's buffers grow there
        let note = match k {
            0 => format!("\"a, b{}\"", "-".repeat(300)),
            _ if k % 7 == 0 => "\"a, b\"".to_string(),
            _ => "x".to_string(),
        };
        let end = if k % 2 == 0 { "\n" } else { "\r\n" };
        text.push_str(&format!(
            "{x},{},{},-{},{:e},{},{},{note}{end}",
            x.sin(),
            x.cos(),
            x / 3.0,
            x * 1e-9,
            1.0 / (1.0 + x),
            x * 7.0
        ));
    }
    let mut log = JointLogReader::new("log.csv", text.as_bytes(), &joints).unwrap();
    let mut s = Sample::new(2);
    let mut out = Vec::with_capacity(1 << 22);
    // the first rows grow the field buffers and the csv crate's record and copy
    for _ in 0..8 {
        assert!(log.next_into(&mut s).unwrap());
        write_row(&mut out, &s).unwrap();
    }
    assert_no_alloc("JointLogReader::next_into and write_row", || {
        while log.next_into(&mut s).unwrap() {
            write_row(&mut out, &s).unwrap();
        }
    });
    assert_eq!(log.rows_read(), 20_000);
}
