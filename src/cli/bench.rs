//! `sensorless bench [URDF...] [--json]`: times the hot paths in-process.
//!
//! For each model: the dynamics at one fixed state (within the joint limits) and one whole
//! estimator tick along a periodic, contact-free trajectory. Each path is warmed up, then timed
//! as the median over `--batches` batches of `N` calls, `N` sized so a batch takes about
//! `--batch-ms` milliseconds. Reported: ns per call.
//!
//! Paths (interfaces.md): `rnea`, `crba`, `aba`, `regressor`, `jacobian` (the default frame),
//! `observer_step` (DOB + observer estimator over the masses-only map with RLS + force
//! estimator). Extra keys: `observer_step_gradient_masses`, `observer_step_gradient_inertial`
//! (the full inertial map, gradient law), `observer_step_rls_base` (the base parameters, RLS),
//! `observer_step_fixed` (no adaptation),
//! `observer_step_momentum` (the momentum observer, masses map, RLS), `momentum_regressors`,
//! `momentum_regressors_masses` and `momentum_regressors_inertial` (the momentum form times the
//! masses or inertial map, [`MappedMomentumRegressors`]).

use super::{emit, print_json, CliError, CliResult, ModelArgs};
use crate::dynamics::{
    forward_dynamics, frame_jacobian, inverse_dynamics, mass_matrix, momentum_regressors,
    torque_regressor, MappedMomentumRegressors, ParamMap, Workspace,
};
use crate::model::{BuildOptions, Model};
use crate::observer::adapt::Method;
use crate::observer::{Estimator, EstimatorConfig, ObserverKind};
use clap::Args;
use nalgebra::DMatrix;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Arguments of `bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// URDF files to time (default: every `*.urdf` in `robots/`).
    #[arg(value_name = "URDF")]
    pub urdf: Vec<String>,
    /// Print `{robot_name: {path: ns, ...}, ...}` as JSON.
    #[arg(long)]
    pub json: bool,
    /// Timed batches per path (the median is reported).
    #[arg(long, default_value_t = 31)]
    pub batches: usize,
    /// Target duration of one batch (ms).
    #[arg(long, default_value_t = 2.0)]
    pub batch_ms: f64,
    /// Clock of the timings: `cpu` (this thread's CPU time: what other processes on a busy
    /// machine take does not count; the default on Linux) or `wall`.
    #[arg(long, value_enum, default_value_t = Clock::default())]
    pub clock: Clock,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// The paths every robot reports, in table order.
const PATHS: [&str; 6] = [
    "rnea",
    "crba",
    "aba",
    "regressor",
    "jacobian",
    "observer_step",
];

/// Which clock times the batches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Clock {
    /// The calling thread's CPU time (`CLOCK_THREAD_CPUTIME_ID` on Linux); wall time where the
    /// platform has no thread clock.
    Cpu,
    /// Wall-clock time.
    Wall,
}

impl Default for Clock {
    fn default() -> Self {
        if cfg!(all(target_os = "linux", target_pointer_width = "64")) {
            Clock::Cpu
        } else {
            Clock::Wall
        }
    }
}

/// This thread's CPU time (s), from the `cpu-time` crate (`CLOCK_THREAD_CPUTIME_ID` on Linux);
/// NaN where the platform has none (the stopwatch then falls back to wall time).
pub fn thread_cpu_seconds() -> f64 {
    cpu_time::ThreadTime::try_now().map_or(f64::NAN, |t| t.as_duration().as_secs_f64())
}

/// A running stopwatch on the chosen clock.
#[derive(Clone, Copy)]
struct Stopwatch {
    clock: Clock,
    wall: Instant,
    cpu: f64,
}

impl Stopwatch {
    fn start(clock: Clock) -> Self {
        Self {
            clock,
            wall: Instant::now(),
            cpu: if clock == Clock::Cpu {
                thread_cpu_seconds()
            } else {
                0.0
            },
        }
    }

    /// Seconds since `start` (wall time if the CPU clock is unavailable).
    fn elapsed(&self) -> f64 {
        let wall = self.wall.elapsed().as_secs_f64();
        match self.clock {
            Clock::Wall => wall,
            Clock::Cpu => {
                let c = thread_cpu_seconds() - self.cpu;
                if c.is_finite() {
                    c
                } else {
                    wall
                }
            }
        }
    }
}

/// How one path is timed.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Timing {
    /// Timed batches (the median is reported).
    pub batches: usize,
    /// Target duration of a batch.
    pub batch: Duration,
    /// Clock.
    pub clock: Clock,
}

/// Median ns per call of `f`: warmed up, then `batches` batches of `N` calls, `N` sized so that
/// one batch takes about `batch`.
pub(crate) fn time_ns(timing: Timing, mut f: impl FnMut()) -> f64 {
    let Timing {
        batches,
        batch,
        clock,
    } = timing;
    // warm up and size the batch
    let mut n = 1usize;
    loop {
        let sw = Stopwatch::start(clock);
        for _ in 0..n {
            f();
        }
        let dt = sw.elapsed();
        if dt >= batch.as_secs_f64() / 4.0 || n >= 1 << 30 {
            let per = dt / n as f64;
            n = ((batch.as_secs_f64() / per.max(1e-12)).ceil() as usize).max(1);
            break;
        }
        n *= 2;
    }
    let mut samples: Vec<f64> = (0..batches.max(1))
        .map(|_| {
            let sw = Stopwatch::start(clock);
            for _ in 0..n {
                f();
            }
            sw.elapsed() * 1e9 / n as f64
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

/// A periodic trajectory of `len` samples at `dt` with its exact inverse-dynamics torques (no
/// external force): `(q, q̇, τ)` per sample, flattened.
struct Trajectory {
    n: usize,
    len: usize,
    dt: f64,
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
}

impl Trajectory {
    fn new(model: &Model, len: usize, dt: f64) -> Self {
        let n = model.dof();
        let (q0, _, _) = crate::dynamics::params::interior_state(model);
        let w = std::f64::consts::TAU / (len as f64 * dt);
        let mut ws = Workspace::new(model);
        let (mut q, mut qd, mut tau) = (vec![0.0; n * len], vec![0.0; n * len], vec![0.0; n * len]);
        let mut qdd = vec![0.0; n];
        for k in 0..len {
            let t = k as f64 * dt;
            for j in 0..n {
                let a = 0.3 / (1.0 + j as f64 * 0.2);
                let ph = 0.7 * j as f64;
                let (s, c) = (w * (1.0 + (j % 2) as f64) * t + ph).sin_cos();
                let wj = w * (1.0 + (j % 2) as f64);
                q[k * n + j] = q0[j] + a * s;
                qd[k * n + j] = a * wj * c;
                qdd[j] = -a * wj * wj * s;
            }
            inverse_dynamics(
                model,
                &mut ws,
                &q[k * n..(k + 1) * n],
                &qd[k * n..(k + 1) * n],
                &qdd,
                None,
                &mut tau[k * n..(k + 1) * n],
            );
        }
        Self {
            n,
            len,
            dt,
            q,
            qd,
            tau,
        }
    }

    fn sample(&self, k: u64) -> (f64, &[f64], &[f64], &[f64]) {
        let i = (k % self.len as u64) as usize;
        let r = i * self.n..(i + 1) * self.n;
        (
            k as f64 * self.dt,
            &self.q[r.clone()],
            &self.qd[r.clone()],
            &self.tau[r],
        )
    }
}

/// Times one estimator configuration along `traj`, after 2000 warm-up ticks or 0.5 s of them,
/// whichever comes first (a 100-joint model's base-parameter RLS tick takes ~50 ms: 2000 of them
/// were minutes of warm-up).
fn time_estimator(
    model: &Model,
    cfg: &EstimatorConfig,
    traj: &Trajectory,
    timing: Timing,
) -> Result<f64, CliError> {
    let mut est = Estimator::new(model, cfg).map_err(CliError::failure)?;
    let mut k: u64 = 0;
    let warm_up = Stopwatch::start(timing.clock);
    while k < 2000 && warm_up.elapsed() < 0.5 {
        let (t, q, qd, tau) = traj.sample(k);
        est.step(t, q, Some(qd), tau).map_err(CliError::failure)?;
        k += 1;
    }
    Ok(time_ns(timing, || {
        let (t, q, qd, tau) = traj.sample(k);
        let _ = black_box(
            est.step(t, black_box(q), Some(qd), tau)
                .map(|e| e.wrench[0]),
        );
        k += 1;
    }))
}

/// Every path of one model: `(path, ns)` in report order.
pub(crate) fn bench_model(model: &Model, timing: Timing) -> Result<Vec<(String, f64)>, CliError> {
    let n = model.dof();
    let (q, qd, qdd) = crate::dynamics::params::interior_state(model);
    let mut ws = Workspace::new(model);
    let mut out = vec![0.0; n];
    let mut tau = vec![0.0; n];
    inverse_dynamics(model, &mut ws, &q, &qd, &qdd, None, &mut tau);
    let mut m = DMatrix::zeros(n, n);
    let mut y = DMatrix::zeros(n, model.nparams());
    let mut y2 = DMatrix::zeros(n, model.nparams());
    let mut j = DMatrix::zeros(6, n);
    let frame = model.default_frame();
    let mut res: Vec<(String, f64)> = Vec::new();
    let mut push = |name: &str, ns: f64| res.push((name.to_string(), ns));
    push(
        "rnea",
        time_ns(timing, || {
            inverse_dynamics(
                model,
                &mut ws,
                black_box(&q),
                black_box(&qd),
                black_box(&qdd),
                None,
                &mut out,
            );
            black_box(&out);
        }),
    );
    push(
        "crba",
        time_ns(timing, || {
            mass_matrix(model, &mut ws, black_box(&q), &mut m);
            black_box(&m);
        }),
    );
    push(
        "aba",
        time_ns(timing, || {
            forward_dynamics(
                model,
                &mut ws,
                black_box(&q),
                black_box(&qd),
                black_box(&tau),
                None,
                &mut out,
            );
            black_box(&out);
        }),
    );
    push(
        "regressor",
        time_ns(timing, || {
            torque_regressor(
                model,
                &mut ws,
                black_box(&q),
                black_box(&qd),
                black_box(&qdd),
                &mut y,
            );
            black_box(&y);
        }),
    );
    push(
        "jacobian",
        time_ns(timing, || {
            black_box(frame_jacobian(model, &mut ws, black_box(&q), frame, &mut j));
            black_box(&j);
        }),
    );
    let traj = Trajectory::new(model, 4000, 1e-3);
    let cfg = |adapt: &[&str], method: Method, observer: ObserverKind| EstimatorConfig {
        adapt: adapt.iter().map(|s| s.to_string()).collect(),
        method,
        observer,
        ..EstimatorConfig::default()
    };
    let rls_masses = cfg(&["masses"], Method::Rls, ObserverKind::Dob);
    push(
        "observer_step",
        time_estimator(model, &rls_masses, &traj, timing)?,
    );
    push(
        "observer_step_gradient_masses",
        time_estimator(
            model,
            &cfg(&["masses"], Method::Gradient, ObserverKind::Dob),
            &traj,
            timing,
        )?,
    );
    push(
        "observer_step_gradient_inertial",
        time_estimator(
            model,
            &cfg(&["inertial"], Method::Gradient, ObserverKind::Dob),
            &traj,
            timing,
        )?,
    );
    push(
        "observer_step_rls_base",
        time_estimator(
            model,
            &cfg(&["base"], Method::Rls, ObserverKind::Dob),
            &traj,
            timing,
        )?,
    );
    push(
        "observer_step_fixed",
        time_estimator(
            model,
            &cfg(&[], Method::Rls, ObserverKind::Dob),
            &traj,
            timing,
        )?,
    );
    push(
        "observer_step_momentum",
        time_estimator(
            model,
            &cfg(&["masses"], Method::Rls, ObserverKind::Momentum),
            &traj,
            timing,
        )?,
    );
    push(
        "momentum_regressors",
        time_ns(timing, || {
            momentum_regressors(
                model,
                &mut ws,
                black_box(&q),
                black_box(&qd),
                &mut y,
                &mut y2,
            );
            black_box(&y);
        }),
    );
    for (label, map) in [
        ("momentum_regressors_masses", ParamMap::masses(model)),
        ("momentum_regressors_inertial", ParamMap::inertial(model)),
    ] {
        let p = map.len();
        let mut mapped = MappedMomentumRegressors::new(model, &map);
        let (mut yp, mut yb) = (DMatrix::zeros(n, p), DMatrix::zeros(n, p));
        let (mut yp0, mut yb0) = (vec![0.0; n], vec![0.0; n]);
        push(
            label,
            time_ns(timing, || {
                mapped.compute(
                    model,
                    &mut ws,
                    black_box(&q),
                    black_box(&qd),
                    &mut yp,
                    &mut yp0,
                    &mut yb,
                    &mut yb0,
                );
                black_box(&yp);
            }),
        );
    }
    if let Some(ns) = time_contacts(model, &traj, timing)? {
        res.push(("contacts_step".to_string(), ns));
    }
    Ok(res)
}

/// `contacts_step`: one tick of the collision pipeline ([`crate::contact::ContactPipeline`]) in
/// contact: [`crate::contact::bench_push`]'s push (20 N into a surface point of the most distal
/// body that has collision geometry, the URDF's meshes), the arm moving along `traj`, after the
/// contact was found (the particle filter's steady state). `None` when the URDF has no
/// collision geometry.
fn time_contacts(
    model: &Model,
    traj: &Trajectory,
    timing: Timing,
) -> Result<Option<f64>, CliError> {
    use crate::contact::{bench_push, ContactPipeline};
    let n = model.dof();
    let qs = (0..traj.len).map(|k| traj.sample(k as u64).1);
    let Some((mut pipe, taus)) = bench_push(model, qs) else {
        return Ok(None);
    };
    let mut k: u64 = 0;
    let step = |k: u64, pipe: &mut ContactPipeline| {
        let (t, q, qd, _) = traj.sample(k);
        let i = (k % traj.len as u64) as usize;
        black_box(pipe.step(t, q, qd, &taus[i * n..(i + 1) * n]).collision);
    };
    for _ in 0..200 {
        step(k, &mut pipe);
        k += 1;
    }
    Ok(Some(time_ns(timing, || {
        step(k, &mut pipe);
        k += 1;
    })))
}

/// The URDFs of `robots/` (next to the working directory, else the source tree's), sorted.
fn default_urdfs() -> Result<Vec<String>, CliError> {
    let dirs = [
        std::path::PathBuf::from("robots"),
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots"),
    ];
    for dir in &dirs {
        let Ok(rd) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut files: Vec<String> = rd
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "urdf"))
            .map(|p| p.to_string_lossy().into_owned())
            .collect();
        files.sort();
        if !files.is_empty() {
            return Ok(files);
        }
    }
    Err(CliError::Input(
        "bench: no URDF given and no robots/*.urdf found".into(),
    ))
}

/// One robot's timings: its name, dof, and `(path, ns)` pairs.
type RobotResult = (String, usize, Vec<(String, f64)>);

/// Runs `bench`.
pub fn run(a: &BenchArgs) -> CliResult {
    if !(a.batch_ms.is_finite() && a.batch_ms > 0.0) || a.batches == 0 {
        return Err(CliError::Input(
            "bench: --batches must be >= 1 and --batch-ms positive".into(),
        ));
    }
    let files = if a.urdf.is_empty() {
        default_urdfs()?
    } else {
        a.urdf.clone()
    };
    let timing = Timing {
        batches: a.batches,
        batch: Duration::from_secs_f64(a.batch_ms * 1e-3),
        clock: a.clock,
    };
    let mut results: Vec<RobotResult> = Vec::new();
    let opts = a.model.build_options()?;
    let mut lock_used = vec![false; opts.locks.len()];
    for f in &files {
        // with several URDFs, each `--lock` applies to the files that have that joint
        let model = if files.len() > 1 && !opts.locks.is_empty() {
            let plain = BuildOptions {
                locks: Vec::new(),
                ..opts.clone()
            };
            let free = Model::from_urdf_file(f, &plain).map_err(CliError::input)?;
            let mut o = plain;
            for (k, l) in opts.locks.iter().enumerate() {
                if free.bodies.iter().any(|b| b.joint_name == l.0) {
                    lock_used[k] = true;
                    o.locks.push(l.clone());
                }
            }
            Model::from_urdf_file(f, &o).map_err(CliError::input)?
        } else {
            lock_used.iter_mut().for_each(|u| *u = true);
            a.model.load(f)?
        };
        let mut name = model.name.clone();
        let mut k = 2;
        while results.iter().any(|(n, _, _)| *n == name) {
            name = format!("{}#{k}", model.name);
            k += 1;
        }
        let r = bench_model(&model, timing)?;
        if !a.json {
            note!("bench: {name} ({f}, {} dof) done", model.dof());
        }
        results.push((name, model.dof(), r));
    }
    if let Some(k) = lock_used.iter().position(|u| !u) {
        return Err(CliError::Input(format!(
            "--lock {}: no joint of that name in {}",
            opts.locks[k].0,
            files.join(", ")
        )));
    }
    if a.json {
        let mut obj = serde_json::Map::new();
        for (name, _, r) in &results {
            let mut m = serde_json::Map::new();
            for (p, ns) in r {
                m.insert(p.clone(), serde_json::json!((ns * 10.0).round() / 10.0));
            }
            obj.insert(name.clone(), serde_json::Value::Object(m));
        }
        return print_json(&serde_json::Value::Object(obj));
    }
    emit(&table(&results));
    Ok(())
}

/// The human table: one row per path, one column per robot (ns per call).
fn table(results: &[RobotResult]) -> String {
    let mut rows: Vec<String> = PATHS.iter().map(|s| s.to_string()).collect();
    for (_, _, r) in results {
        for (p, _) in r {
            if !rows.contains(p) {
                rows.push(p.clone());
            }
        }
    }
    let w0 = rows.iter().map(|r| r.len()).max().unwrap_or(4).max(10);
    let heads: Vec<String> = results
        .iter()
        .map(|(n, d, _)| format!("{n} ({d})"))
        .collect();
    let widths: Vec<usize> = heads.iter().map(|h| h.len().max(10)).collect();
    let mut s = format!("{:<w0$}", "ns / call");
    for (h, w) in heads.iter().zip(&widths) {
        s.push_str(&format!("  {h:>w$}"));
    }
    s.push('\n');
    for row in &rows {
        s.push_str(&format!("{row:<w0$}"));
        for ((_, _, r), w) in results.iter().zip(&widths) {
            match r.iter().find(|(p, _)| p == row) {
                Some((_, ns)) => s.push_str(&format!("  {ns:>w$.0}")),
                None => s.push_str(&format!("  {:>w$}", "-")),
            }
        }
        s.push('\n');
    }
    s
}
