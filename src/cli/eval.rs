//! `sensorless eval`: the model evaluated at one state, as one JSON object (interfaces.md: the
//! default, for scripts), or with `--summary` as a short table for people.

use super::{emit, matrix_json, parse_joint_vector, print_json, CliError, CliResult, ModelArgs};
use crate::dynamics::{
    coriolis_torques, forward_dynamics, frame_jacobian, frame_jdot_qd, friction_torques,
    gravity_torques, inverse_dynamics, kinetic_energy, mass_matrix, potential_energy,
    torque_regressor, Workspace,
};
use clap::Args;
use nalgebra::{DMatrix, DVector};
use serde_json::json;
use std::fmt::Write as _;

/// Arguments of `eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The URDF file.
    pub urdf: String,
    /// Joint positions, comma-separated, in coordinate order.
    #[arg(long, allow_hyphen_values = true)]
    pub q: String,
    /// Joint velocities (default zeros).
    #[arg(long, allow_hyphen_values = true)]
    pub dq: Option<String>,
    /// Joint accelerations (default zeros).
    #[arg(long, allow_hyphen_values = true)]
    pub ddq: Option<String>,
    /// Joint torques: adds forward dynamics `ddq` to the output.
    #[arg(long, allow_hyphen_values = true)]
    pub tau: Option<String>,
    /// Frame (URDF link) for pose and Jacobian (default: the deepest link).
    #[arg(long)]
    pub frame: Option<String>,
    /// Print a summary for people (per-joint τ, g, c, friction, the mass matrix's diagonal, the
    /// frame's pose, the energies) instead of the JSON object
    #[arg(long, conflicts_with = "json")]
    pub summary: bool,
    /// Print the JSON object (the default; for scripts)
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Six significant digits, for people (the JSON keeps full precision).
pub(super) fn sig(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{v:.5e}")
    } else {
        let digits = if a == 0.0 {
            0
        } else {
            (5 - a.log10().floor() as i32).clamp(0, 9) as usize
        };
        format!("{v:.digits$}")
    }
}

/// The summary `--summary` prints: a table of the per-joint quantities, then the frame and the
/// energies. Every number is also in the JSON, at full precision.
fn summary(out: &serde_json::Value, dof: usize) -> String {
    let text = |v: &serde_json::Value| v.as_str().unwrap_or("").to_string();
    let num = |v: &serde_json::Value| sig(v.as_f64().unwrap_or(f64::NAN));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "robot '{}', {dof} coordinates (SI units: rad or m, N m or N)",
        text(&out["robot"])
    );
    let mut cols = vec![
        "q",
        "dq",
        "ddq_input",
        "tau",
        "gravity",
        "coriolis",
        "friction",
    ];
    if out.get("ddq").is_some() {
        cols.push("ddq");
    }
    let joints: Vec<String> = out["joints"]
        .as_array()
        .map(|a| a.iter().map(text).collect())
        .unwrap_or_default();
    let width = joints.iter().map(|j| j.len()).max().unwrap_or(5).max(5);
    let _ = write!(s, "  {:width$}", "joint");
    for c in &cols {
        let label = if *c == "ddq_input" { "ddq" } else { c };
        let label = if *c == "ddq" { "ddq (from tau)" } else { label };
        let _ = write!(s, " {label:>14}");
    }
    let _ = writeln!(s, " {:>14}", "M[j][j]");
    for (k, j) in joints.iter().enumerate() {
        let _ = write!(s, "  {j:width$}");
        for c in &cols {
            let _ = write!(s, " {:>14}", num(&out[*c][k]));
        }
        let _ = writeln!(s, " {:>14}", num(&out["mass_matrix"][k][k]));
    }
    let f = &out["frame"];
    let p = |i: usize| num(&f["position"][i]);
    let _ = writeln!(
        s,
        "  frame '{}': position [{}, {}, {}] m (world)",
        text(&f["name"]),
        p(0),
        p(1),
        p(2)
    );
    let _ = writeln!(
        s,
        "  kinetic energy {} J, potential energy {} J",
        num(&out["kinetic_energy"]),
        num(&out["potential_energy"])
    );
    let _ = writeln!(
        s,
        "  (the mass matrix, Jacobian, regressor and parameters: `eval` without --summary prints them as JSON)"
    );
    s
}

/// The most matrix entries `eval` prints (about 500 MB of JSON; a 1 500-joint chain).
const MAX_EVAL_ENTRIES: usize = 25_000_000;

/// Runs `eval`.
pub fn run(a: &EvalArgs) -> CliResult {
    let model = a.model.load(&a.urdf)?;
    let n = model.dof();
    let q = parse_joint_vector(Some(&a.q), "--q", &model)?;
    let dq = parse_joint_vector(a.dq.as_deref(), "--dq", &model)?;
    let ddq = parse_joint_vector(a.ddq.as_deref(), "--ddq", &model)?;
    let frame = match &a.frame {
        Some(f) => model
            .frame_id(f)
            .map_err(|e| CliError::Input(format!("--frame: {e}")))?,
        None => model.default_frame(),
    };
    // the output holds M (n×n), the regressor (n×nparams) and J (6×n) as JSON numbers
    let entries = n * n + n * model.nparams() + 6 * n;
    if entries > MAX_EVAL_ENTRIES {
        return Err(CliError::Input(format!(
            "eval: a {n}-joint model gives a {n}×{n} mass matrix and a {n}×{} regressor, \
             {entries} numbers in all, over the limit of {MAX_EVAL_ENTRIES} that eval prints \
             (use the library, or lock joints with --lock)",
            model.nparams()
        )));
    }
    let mut ws = Workspace::new(&model);
    let mut tau = DVector::zeros(n);
    inverse_dynamics(&model, &mut ws, &q, &dq, &ddq, None, tau.as_mut_slice());
    let mut m = DMatrix::zeros(n, n);
    mass_matrix(&model, &mut ws, &q, &mut m);
    let mut g = DVector::zeros(n);
    gravity_torques(&model, &mut ws, &q, g.as_mut_slice());
    let mut c = DVector::zeros(n);
    coriolis_torques(&model, &mut ws, &q, &dq, c.as_mut_slice());
    let mut tf = DVector::zeros(n);
    friction_torques(&model, &dq, tf.as_mut_slice());
    let mut j = DMatrix::zeros(6, n);
    let pose = frame_jacobian(&model, &mut ws, &q, frame, &mut j);
    let jdqd = frame_jdot_qd(&model, &mut ws, &q, &dq, frame);
    let mut y = DMatrix::zeros(n, model.nparams());
    torque_regressor(&model, &mut ws, &q, &dq, &ddq, &mut y);
    // overflowing inputs (`--dq 1e200`) give infinite or NaN results: refuse them, naming the
    // input of largest magnitude, rather than print `null`
    let mut results: Vec<(&str, &[f64])> = vec![
        ("tau", tau.as_slice()),
        ("mass_matrix", m.as_slice()),
        ("gravity", g.as_slice()),
        ("coriolis", c.as_slice()),
        ("friction", tf.as_slice()),
        ("jacobian", j.as_slice()),
    ];
    let mut qdd = DVector::zeros(n);
    let tau_in = match &a.tau {
        Some(t) => {
            let tau_in = parse_joint_vector(Some(t), "--tau", &model)?;
            if let Some(j) = model.massless_joint() {
                return Err(CliError::Input(format!(
                    "{}: --tau: forward dynamics is undefined: joint '{j}' moves no mass (the mass matrix is singular)",
                    a.urdf
                )));
            }
            forward_dynamics(&model, &mut ws, &q, &dq, &tau_in, None, qdd.as_mut_slice());
            results.push(("ddq", qdd.as_slice()));
            Some(tau_in)
        }
        None => None,
    };
    if let Some((what, _)) = results
        .iter()
        .find(|(_, v)| v.iter().any(|x| !x.is_finite()))
    {
        let big = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let mut inputs = vec![("--q", big(&q)), ("--dq", big(&dq)), ("--ddq", big(&ddq))];
        if let Some(t) = &tau_in {
            inputs.push(("--tau", big(t)));
        }
        let (flag, size) =
            inputs
                .iter()
                .copied()
                .fold(("--q", -1.0), |a, b| if b.1 > a.1 { b } else { a });
        return Err(CliError::Input(format!(
            "eval: {what} is not finite at this state (it overflows): {flag} has |value| {size:e}; give values of physical size"
        )));
    }
    let params = model.params();
    let rot = DMatrix::from_fn(3, 3, |r, c| pose.rot[(r, c)]);
    let mut out = json!({
        "robot": model.name,
        "joints": model.coord_names(),
        "q": q, "dq": dq, "ddq_input": ddq,
        "tau": tau.as_slice(),
        "mass_matrix": matrix_json(&m),
        "gravity": g.as_slice(),
        "coriolis": c.as_slice(),
        "friction": tf.as_slice(),
        "frame": {
            "name": model.frames[frame].name,
            "position": [pose.trans.x, pose.trans.y, pose.trans.z],
            "rotation": matrix_json(&rot),
        },
        "jacobian": matrix_json(&j),
        "jdot_qd": [jdqd.lin.x, jdqd.lin.y, jdqd.lin.z, jdqd.ang.x, jdqd.ang.y, jdqd.ang.z],
        "kinetic_energy": kinetic_energy(&model, &mut ws, &q, &dq),
        "potential_energy": potential_energy(&model, &mut ws, &q),
        "regressor": matrix_json(&y),
        "params": params.as_slice(),
        "param_names": model.param_names(),
    });
    if tau_in.is_some() {
        out["ddq"] = json!(qdd.as_slice());
    }
    if a.summary {
        emit(&summary(&out, n));
        return Ok(());
    }
    print_json(&out)
}
