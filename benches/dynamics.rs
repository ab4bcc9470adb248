//! Criterion benches of the hot paths on the UR5 and the 7-DOF Panda (fingers locked), and a peer
//! group running dynibo on the same URDFs in the same process.
//!
//! `cargo bench --features bench --bench dynamics` runs criterion (2 s per path, 20 samples), then prints the
//! ratio `sensorless / dynibo` per path, from interleaved timed batches (the median over 31 pairs
//! of adjacent batches of their ratio), and the ratio to the faster of dynibo and Pinocchio
//! (issue 7's figure rescaled by dynibo's drift, measured in the same interleaved batches).
//! `cargo bench --features bench --bench dynamics -- NONE` skips criterion and prints the ratios alone.
//!
//! The models are built without friction (`--no-friction`): the rigid-body terms alone, what the
//! peers compute. The Panda's fingers are locked at 0 (`--lock panda_finger_joint1=0`) for
//! sensorless, and turned into fixed joints in a temporary copy of the URDF for dynibo, which
//! refuses `<mimic>` joints.

use criterion::{BenchmarkId, Criterion};
use nalgebra::DMatrix;
use sensorless::dynamics::{
    forward_dynamics, frame_jacobian, inverse_dynamics, mass_matrix, momentum_regressors,
    torque_regressor, Workspace,
};
use sensorless::model::{BuildOptions, Model};
use sensorless::observer::adapt::Method;
use sensorless::observer::{Estimator, EstimatorConfig};
use std::hint::black_box;
use std::time::Duration;
#[cfg(not(all(target_os = "linux", target_pointer_width = "64")))]
use std::time::Instant;

/// One robot: our model, dynibo's robot, the state, and the frame of the Jacobian.
struct Case {
    name: &'static str,
    model: Model,
    peer: dynibo::Robot,
    peer_target: dynibo::LinkId,
    frame: usize,
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    tau: Vec<f64>,
}

fn repo(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn case(name: &'static str, urdf: &str, locks: &[(&str, f64)]) -> Case {
    let opts = BuildOptions {
        friction: false,
        // dynibo's standard gravity
        gravity: nalgebra::Vector3::new(0.0, 0.0, -9.80665),
        locks: locks.iter().map(|(j, v)| (j.to_string(), *v)).collect(),
        ..Default::default()
    };
    let model = Model::from_urdf_file(urdf, &opts).expect("bench URDF");
    // dynibo: the locked joints become fixed ones (at 0, where they are locked), no mimic
    let mut text = std::fs::read_to_string(urdf).expect("bench URDF");
    for (j, v) in locks {
        assert_eq!(*v, 0.0, "dynibo copy: locks at 0 only");
        text = fix_joint(&text, &format!("<joint name=\"{j}\""));
    }
    // mimic followers of a locked leader: every remaining joint with a <mimic> is fixed too
    while let Some(pos) = text.find("<mimic") {
        let start = text[..pos].rfind("<joint ").expect("mimic inside a joint");
        let head_end = start + text[start..].find('>').unwrap();
        let head = text[start..head_end].to_string();
        let name_at = head.find("name=\"").unwrap() + 6;
        let name = &head[name_at..name_at + head[name_at..].find('"').unwrap()];
        text = fix_joint(&text, &format!("<joint name=\"{name}\""));
        let pos = text.find("<mimic").unwrap();
        let end = pos + text[pos..].find("/>").unwrap() + 2;
        text.replace_range(pos..end, "");
    }
    let tmp = std::env::temp_dir().join(format!(
        "sensorless-bench-{}-{name}.urdf",
        std::process::id()
    ));
    std::fs::write(&tmp, text).expect("temporary URDF");
    let peer = dynibo::Robot::from_urdf(&tmp).expect("dynibo loads the URDF");
    let _ = std::fs::remove_file(&tmp);
    assert_eq!(peer.joint_count(), model.dof(), "{name}: dof");
    let frame = model.default_frame();
    let peer_target = peer
        .link_id(&model.frames()[frame].name)
        .expect("frame in dynibo");
    let (q, qd, qdd) = sensorless::dynamics::params::interior_state(&model);
    let mut ws = Workspace::new(&model);
    let mut tau = vec![0.0; model.dof()];
    inverse_dynamics(&model, &mut ws, &q, &qd, &qdd, None, &mut tau);
    let mut c = Case {
        name,
        model,
        peer,
        peer_target,
        frame,
        q,
        qd,
        qdd,
        tau,
    };
    // the two libraries agree on the dynamics (same model, same joint order)
    let mut t2 = vec![0.0; c.model.dof()];
    c.peer
        .inverse_dynamics(&c.q, &c.qd, &c.qdd, &[], &mut t2)
        .expect("dynibo rnea");
    for (a, b) in c.tau.iter().zip(&t2) {
        assert!(
            (a - b).abs() <= 1e-8 * (1.0 + b.abs()),
            "{name}: τ {a} vs {b}"
        );
    }
    // … and on the mass matrix and the Jacobian of the same frame (both column-major; dynibo's
    // Jacobian columns are [angular; linear], ours [linear; angular])
    let n = c.model.dof();
    let mut m = DMatrix::zeros(n, n);
    mass_matrix(&c.model, &mut ws, &c.q, &mut m);
    let mut m2 = vec![0.0; n * n];
    c.peer.mass_matrix(&c.q, &mut m2).expect("dynibo crba");
    let mut j = DMatrix::zeros(6, n);
    frame_jacobian(&c.model, &mut ws, &c.q, c.frame, &mut j);
    let mut j2 = vec![0.0; 6 * n];
    c.peer
        .jacobian(&c.q, c.peer_target, &mut j2)
        .expect("dynibo jacobian");
    let j2 = (0..6 * n).map(|k| j2[k - k % 6 + (k % 6 + 3) % 6]);
    for (what, ours, theirs) in [
        ("M", m.as_slice().to_vec(), m2),
        ("J", j.as_slice().to_vec(), j2.collect()),
    ] {
        for (a, b) in ours.iter().zip(&theirs) {
            assert!(
                (a - b).abs() <= 1e-8 * (1.0 + b.abs()),
                "{name}: {what} {a} vs {b}"
            );
        }
    }
    c
}

/// Turns the joint whose tag starts with `head` into a fixed joint.
fn fix_joint(text: &str, head: &str) -> String {
    let start = text.find(head).unwrap_or_else(|| panic!("{head} in URDF"));
    let end = start + text[start..].find('>').unwrap();
    let tag = &text[start..end];
    let ty = tag.find("type=\"").expect("joint type") + 6;
    let ty_end = ty + tag[ty..].find('"').unwrap();
    let mut out = text.to_string();
    out.replace_range(start + ty..start + ty_end, "fixed");
    out
}

fn cases() -> Vec<Case> {
    vec![
        case("ur5", &repo("tests/fixtures/reference/urdf/ur5.urdf"), &[]),
        case(
            "panda",
            &repo("tests/fixtures/reference/urdf/panda.urdf"),
            &[("panda_finger_joint1", 0.0)],
        ),
    ]
}

const PATHS: [&str; 5] = ["rnea", "crba", "aba", "regressor", "jacobian"];

/// Buffers of one library for the paths.
struct Buffers {
    ws: Workspace,
    out: Vec<f64>,
    m: DMatrix<f64>,
    y: DMatrix<f64>,
    y2: DMatrix<f64>,
    j: DMatrix<f64>,
    peer_out: Vec<f64>,
    peer_m: Vec<f64>,
    peer_j: Vec<f64>,
}

impl Buffers {
    fn new(c: &Case) -> Self {
        let n = c.model.dof();
        Self {
            ws: Workspace::new(&c.model),
            out: vec![0.0; n],
            m: DMatrix::zeros(n, n),
            y: DMatrix::zeros(n, c.model.nparams()),
            y2: DMatrix::zeros(n, c.model.nparams()),
            j: DMatrix::zeros(6, n),
            peer_out: vec![0.0; n],
            peer_m: vec![0.0; n * n],
            peer_j: vec![0.0; 6 * n],
        }
    }
}

/// One call of `path` with sensorless.
#[inline]
fn ours(c: &Case, b: &mut Buffers, path: &str) {
    let m = &c.model;
    let (q, qd, qdd) = (
        black_box(&c.q[..]),
        black_box(&c.qd[..]),
        black_box(&c.qdd[..]),
    );
    match path {
        "rnea" => inverse_dynamics(m, &mut b.ws, q, qd, qdd, None, &mut b.out),
        "crba" => mass_matrix(m, &mut b.ws, q, &mut b.m),
        "aba" => forward_dynamics(m, &mut b.ws, q, qd, black_box(&c.tau), None, &mut b.out),
        "regressor" => torque_regressor(m, &mut b.ws, q, qd, qdd, &mut b.y),
        "momentum_regressors" => momentum_regressors(m, &mut b.ws, q, qd, &mut b.y, &mut b.y2),
        "jacobian" => {
            black_box(frame_jacobian(m, &mut b.ws, q, c.frame, &mut b.j));
        }
        _ => unreachable!(),
    }
    // every output, as the peer's below: none of the calls can be dropped as unread
    black_box((&b.out, &b.m, &b.y, &b.y2, &b.j));
}

/// One call of `path` with dynibo (`false` where dynibo has no such path).
#[inline]
fn peer(c: &mut Case, b: &mut Buffers, path: &str) -> bool {
    let (q, qd, qdd) = (
        black_box(&c.q[..]),
        black_box(&c.qd[..]),
        black_box(&c.qdd[..]),
    );
    let r = match path {
        "rnea" => c.peer.inverse_dynamics(q, qd, qdd, &[], &mut b.peer_out),
        "crba" => c.peer.mass_matrix(q, &mut b.peer_m),
        "aba" => c
            .peer
            .forward_dynamics(q, qd, black_box(&c.tau), &[], &mut b.peer_out),
        "jacobian" => c.peer.jacobian(q, c.peer_target, &mut b.peer_j),
        _ => return false,
    };
    r.expect("dynibo call");
    black_box((&b.peer_out, &b.peer_m, &b.peer_j));
    true
}

fn estimator(c: &Case, adapt: &str, method: Method) -> (Estimator, Vec<[Vec<f64>; 3]>) {
    let cfg = EstimatorConfig {
        adapt: vec![adapt.to_string()],
        method,
        ..Default::default()
    };
    let mut est = Estimator::new(&c.model, &cfg).expect("estimator");
    // a periodic contact-free trajectory (1 kHz, 2 s) with its exact torques
    let n = c.model.dof();
    let len = 2000;
    let w = std::f64::consts::TAU / (len as f64 * 1e-3);
    let mut ws = Workspace::new(&c.model);
    let traj: Vec<[Vec<f64>; 3]> = (0..len)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let mut s = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            let mut qdd = vec![0.0; n];
            for j in 0..n {
                let a = 0.3;
                let (sn, cs) = (w * t + 0.7 * j as f64).sin_cos();
                s[0][j] = c.q[j] + a * sn;
                s[1][j] = a * w * cs;
                qdd[j] = -a * w * w * sn;
            }
            let [q, qd, tau] = &mut s;
            inverse_dynamics(&c.model, &mut ws, q, qd, &qdd, None, tau);
            s
        })
        .collect();
    for k in 0..500 {
        let [q, qd, tau] = &traj[k];
        est.step(k as f64 * 1e-3, q, Some(qd), tau).expect("tick");
    }
    (est, traj)
}

fn criterion_benches(c: &mut Criterion, cases: &mut [Case]) {
    for case in cases.iter_mut() {
        let mut b = Buffers::new(case);
        for path in PATHS.iter().chain(["momentum_regressors"].iter()) {
            let mut g = c.benchmark_group(format!("{}/{path}", case.name));
            g.bench_function(BenchmarkId::new("sensorless", case.name), |bn| {
                bn.iter(|| ours(case, &mut b, path))
            });
            if peer(case, &mut b, path) {
                g.bench_function(BenchmarkId::new("dynibo", case.name), |bn| {
                    bn.iter(|| peer(case, &mut b, path))
                });
            }
            g.finish();
        }
        for (label, adapt, method) in [
            ("observer_step", "masses", Method::Rls),
            ("observer_step_gradient_masses", "masses", Method::Gradient),
            (
                "observer_step_gradient_inertial",
                "inertial",
                Method::Gradient,
            ),
        ] {
            let (mut est, traj) = estimator(case, adapt, method);
            let mut k = 500usize;
            let mut g = c.benchmark_group(format!("{}/{label}", case.name));
            g.bench_function(BenchmarkId::new("sensorless", case.name), |bn| {
                bn.iter(|| {
                    let [q, qd, tau] = &traj[k % traj.len()];
                    let r = est
                        .step(k as f64 * 1e-3, q, Some(qd), tau)
                        .map(|e| e.wrench[0]);
                    k += 1;
                    black_box(r.ok())
                })
            });
            g.finish();
        }
    }
}

/// This thread's CPU time (s): what other processes on a busy machine take does not count
/// (the one clock of `sensorless bench`, from the `cpu-time` crate).
fn cpu_seconds() -> f64 {
    sensorless::cli::thread_cpu_seconds()
}

/// Timings of `f` against `g` (thread CPU time), their batches (~2 ms each) interleaved so that
/// both see the same machine state, in alternating order (neither always runs after the other):
/// the median ns per call of each, and the median over the 31 pairs of adjacent batches of the
/// ratio `f / g`, which cancels what the machine does to both batches of a pair.
fn paired(mut f: impl FnMut(), mut g: impl FnMut()) -> (f64, f64, f64) {
    let size = |h: &mut dyn FnMut()| {
        let mut n = 1usize;
        loop {
            let t0 = cpu_seconds();
            for _ in 0..n {
                h();
            }
            let dt = cpu_seconds() - t0;
            if dt >= 5e-4 {
                return ((2e-3 / (dt / n as f64)) as usize).max(1);
            }
            n *= 2;
        }
    };
    let (nf, ng) = (size(&mut f), size(&mut g));
    let batch = |h: &mut dyn FnMut(), n: usize| {
        let t0 = cpu_seconds();
        for _ in 0..n {
            h();
        }
        (cpu_seconds() - t0) * 1e9 / n as f64
    };
    let (mut a, mut b, mut r) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..31 {
        let (x, y) = if k % 2 == 0 {
            let x = batch(&mut f, nf);
            (x, batch(&mut g, ng))
        } else {
            let y = batch(&mut g, ng);
            (batch(&mut f, nf), y)
        };
        a.push(x);
        b.push(y);
        r.push(x / y);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(&mut a), median(&mut b), median(&mut r))
}

/// The peers' figures of issue 7 (ns/call, measured on a machine of this kind): Pinocchio 4.1
/// (C++, -O3 -march=native) and dynibo 0.5.3, per robot and path. Pinocchio is not in this
/// process: its figure is rescaled by dynibo's drift between that table and this run (the mean
/// drift over the paths dynibo has, for the regressor).
const PEER_TABLE: [(&str, &str, f64, Option<f64>); 10] = [
    ("ur5", "rnea", 1336.0, Some(964.0)),
    ("ur5", "crba", 752.0, Some(908.0)),
    ("ur5", "aba", 2197.0, Some(2726.0)),
    ("ur5", "regressor", 2566.0, None),
    ("ur5", "jacobian", 665.0, Some(422.0)),
    ("panda", "rnea", 1082.0, Some(968.0)),
    ("panda", "crba", 555.0, Some(1260.0)),
    ("panda", "aba", 2975.0, Some(3516.0)),
    ("panda", "regressor", 3068.0, None),
    ("panda", "jacobian", 725.0, Some(491.0)),
];

fn print_ratios(cases: &mut [Case]) {
    println!(
        "\nsensorless vs dynibo 0.5.3 (same process, interleaved batches) and Pinocchio 4.1 \
         (issue 7's figure x dynibo's drift), median thread-CPU ns/call, ratios the median \
         over pairs of adjacent batches:"
    );
    println!(
        "{:<8} {:<10} {:>11} {:>9} {:>7} {:>11} {:>12}",
        "robot", "path", "sensorless", "dynibo", "ratio", "pinocchio*", "vs faster"
    );
    for case in cases.iter_mut() {
        let mut b1 = Buffers::new(case);
        let mut b2 = Buffers::new(case);
        for path in PATHS {
            // the batches interleaved with ours: dynibo's same path, or its RNEA for a path it
            // lacks (the regressor), whose drift since issue 7's table rescales Pinocchio's figure
            // as dynibo's own path does for the others
            let probe = if peer(case, &mut b2, path) {
                path
            } else {
                "rnea"
            };
            let cell = std::cell::RefCell::new(&mut *case);
            let (ns, np, ratio) = paired(
                || ours(&cell.borrow(), &mut b1, path),
                || {
                    peer(&mut cell.borrow_mut(), &mut b2, probe);
                },
            );
            let table = |path: &str| {
                PEER_TABLE
                    .iter()
                    .find(|(r, p, _, _)| *r == case.name && *p == path)
                    .copied()
            };
            let dyn_then = table(probe)
                .and_then(|t| t.3)
                .expect("dynibo's figure in the table");
            // ours / (pin · np / dyn_then), from the paired ratio ours / np
            let vs_pin = table(path).map(|(_, _, pin, _)| ratio * dyn_then / pin);
            let vs_dyn = (probe == path).then_some(ratio);
            // to the faster peer: the larger of the two ratios
            let faster = [vs_dyn, vs_pin].into_iter().flatten().reduce(f64::max);
            let cell = |v: Option<f64>, prec: usize| {
                v.map(|x| format!("{x:.prec$}"))
                    .unwrap_or_else(|| "-".into())
            };
            println!(
                "{:<8} {:<10} {:>11.0} {:>9} {:>7} {:>11} {:>12}",
                case.name,
                path,
                ns,
                cell((probe == path).then_some(np), 0),
                cell(vs_dyn, 2),
                cell(table(path).map(|(_, _, pin, _)| pin * np / dyn_then), 0),
                cell(faster, 2),
            );
        }
    }
}

fn main() {
    let mut cases = cases();
    let bench_mode = std::env::args().any(|a| a == "--bench");
    let mut c = Criterion::default()
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500))
        .sample_size(20)
        .configure_from_args();
    criterion_benches(&mut c, &mut cases);
    c.final_summary();
    if bench_mode {
        print_ratios(&mut cases);
    }
}
