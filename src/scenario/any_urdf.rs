//! The built-in scenario for any URDF (`simulate --urdf U`): a joint-space excitation within the
//! URDF's position and velocity limits, away from singular configurations, with a 3-D force at
//! the default frame (the deepest link), under the computed-torque controller — `ur5_force`'s
//! recipe made for whatever arm the file describes.
//!
//! Entry point: [`scenario_text`] writes the scenario as TOML (so that a run's `scenario.toml`
//! reproduces it and a user can edit a copy); [`super::Scenario::for_urdf`] parses it.

use crate::dynamics::{frame_jacobian, Workspace};
use crate::model::{JointKind, Model};
use nalgebra::{DMatrix, Matrix3xX, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Largest excitation amplitude of a revolute joint (rad): the motion stays near the chosen
/// well-conditioned configuration.
const MAX_AMPLITUDE_RAD: f64 = 0.3;
/// Largest excitation amplitude of a prismatic joint (m).
const MAX_AMPLITUDE_M: f64 = 0.05;
/// Fraction of the URDF's velocity limit the reference may reach.
const VELOCITY_FRACTION: f64 = 0.5;
/// Candidate configurations searched for the offset (seeded: the scenario is reproducible).
const CANDIDATES: usize = 300;
/// The force's amplitude before projection onto the directions the joints can feel (N).
const FORCE: [f64; 3] = [2.0, -1.5, 3.0];

/// The range a joint's offset is drawn from: its limits shrunk by 20 % at each end, or ±π
/// (±0.5 m) where unlimited.
fn offset_range(model: &Model, j: usize) -> (f64, f64) {
    let c = &model.coords[j];
    let (lo, hi) = match (c.lower, c.upper) {
        (Some(l), Some(u)) if u > l => (l, u),
        _ if c.kind == JointKind::Prismatic => (-0.5, 0.5),
        _ => (-std::f64::consts::PI, std::f64::consts::PI),
    };
    let m = 0.2 * (hi - lo);
    (lo + m, hi - m)
}

/// The scenario TOML for `model` (loaded from `urdf`, with `locks` applied). Deterministic.
pub fn scenario_text(model: &Model, urdf: &Path, locks: &BTreeMap<String, f64>) -> String {
    let n = model.dof();
    let frame = model.default_frame();
    let mut ws = Workspace::new(model);
    let mut jac = DMatrix::zeros(6, n);
    // the offset: the best-conditioned of seeded candidates (smallest singular value of the
    // frame's translational Jacobian, rank min(3, n)), the mid-range configuration first
    let mut rng = StdRng::seed_from_u64(7);
    let rank = super::run::structural_rank(model, frame);
    let mut best = (f64::NEG_INFINITY, vec![0.0; n]);
    let mut q = vec![0.0; n];
    for c in 0..CANDIDATES {
        for (j, v) in q.iter_mut().enumerate() {
            let (lo, hi) = offset_range(model, j);
            *v = if c == 0 {
                0.5 * (lo + hi)
            } else {
                rng.random_range(lo..=hi)
            };
        }
        frame_jacobian(model, &mut ws, &q, frame, &mut jac);
        let s = crate::observer::force::translational_sigma_min(&jac, rank);
        if s > best.0 {
            best = (s, q.clone());
        }
    }
    let offset = best.1;
    let mut amplitude = vec![0.0; n];
    let mut omega = vec![0.0; n];
    let mut phase = vec![0.0; n];
    for j in 0..n {
        let c = &model.coords[j];
        omega[j] = 0.7 + 0.2 * j as f64;
        phase[j] = 0.5 * j as f64;
        let cap = if c.kind == JointKind::Prismatic {
            MAX_AMPLITUDE_M
        } else {
            MAX_AMPLITUDE_RAD
        };
        let room = match (c.lower, c.upper) {
            (Some(l), Some(u)) => 0.9 * (offset[j] - l).min(u - offset[j]),
            _ => f64::INFINITY,
        };
        let speed = c
            .velocity_limit
            .map(|v| VELOCITY_FRACTION * v / omega[j])
            .unwrap_or(f64::INFINITY);
        amplitude[j] = cap.min(room).min(speed).max(0.0);
    }
    // the force: FORCE projected onto the directions the joints feel at the offset (the left
    // singular vectors of the translational Jacobian with a singular value above 1e-6 of the
    // largest): a planar arm gets an in-plane force, a spatial arm the full one
    frame_jacobian(model, &mut ws, &offset, frame, &mut jac);
    let jv = Matrix3xX::from_fn(n, |r, c| jac[(r, c)]);
    let svd = jv.svd(true, false);
    let smax = svd.singular_values.max();
    let mut f = Vector3::zeros();
    let want = Vector3::from(FORCE);
    if let Some(u) = svd.u.as_ref() {
        for (k, s) in svd.singular_values.iter().enumerate() {
            if *s > 1e-6 * smax {
                let dir: Vector3<f64> = u.column(k).into_owned();
                f += dir * dir.dot(&want);
            }
        }
    }
    if f.norm() < 0.2 * want.norm() {
        // the felt directions miss FORCE: push along the best-felt one instead
        if let Some(u) = svd.u.as_ref() {
            let k = svd.singular_values.imax();
            let dir: Vector3<f64> = u.column(k).into_owned();
            f = dir * want.norm();
        }
    }
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{:.6}", x))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let stem = urdf
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "urdf".into());
    let name: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Built-in scenario of `sensorless simulate --urdf {}`: joint-space excitation within the URDF's",
        urdf.display()
    );
    let _ = writeln!(
        t,
        "# limits (amplitude <= {MAX_AMPLITUDE_RAD} rad / {MAX_AMPLITUDE_M} m, speed <= {VELOCITY_FRACTION} x <limit velocity>) about the best-conditioned"
    );
    let _ = writeln!(
        t,
        "# of {CANDIDATES} seeded configurations (sigma_min of the translational Jacobian {:.3} m), and from",
        best.0
    );
    let _ = writeln!(
        t,
        "# t = 2 s a 3-D force at the deepest link; computed-torque control on the URDF."
    );
    let _ = writeln!(t, "name = \"{name}-force\"");
    let _ = writeln!(
        t,
        "description = \"{}: excitation within the limits, 3-D force at {}\"",
        model.name.replace('"', "'"),
        model.frames[frame].name.replace('"', "'")
    );
    let _ = writeln!(t, "\n[robot]");
    let _ = writeln!(t, "urdf = {}", toml_string(&urdf.display().to_string()));
    let _ = writeln!(t, "frame = {}", toml_string(&model.frames[frame].name));
    if !locks.is_empty() {
        let items: Vec<String> = locks
            .iter()
            .map(|(k, v)| format!("{} = {v}", toml_string(k)))
            .collect();
        let _ = writeln!(t, "lock = {{ {} }}", items.join(", "));
    }
    let _ = writeln!(
        t,
        "\n[sim]\nduration = 10.0\ncontrol_dt = 0.001\nsim_dt = 0.0001"
    );
    let _ = writeln!(
        t,
        "\n[trajectory]   # q_d = offset + amplitude * sin(omega t + phase)"
    );
    let _ = writeln!(t, "amplitude = [{}]", list(&amplitude));
    let _ = writeln!(t, "omega = [{}]", list(&omega));
    let _ = writeln!(t, "phase = [{}]", list(&phase));
    let _ = writeln!(t, "offset = [{}]", list(&offset));
    let _ = writeln!(
        t,
        "\n[controller]\nkind = \"computed_torque\"\nomega = 30.0"
    );
    let _ = writeln!(
        t,
        "\n[estimator]\nobserver = \"dob\"\ncutoff_hz = 40.0\nfilter_order = 2\nadapt = []"
    );
    let w = 2.0;
    let _ = writeln!(
        t,
        "\n[force]        # N, world axes, on the robot at the frame; zero at t = 2 s\nstart = 2.0\nend = 10.0\namplitude = [{}]\nomega = {w}\nphase = {}",
        list(&[f.x, f.y, f.z]),
        -2.0 * w
    );
    t
}

/// A TOML basic string.
fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}
