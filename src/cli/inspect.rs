//! `sensorless inspect`: what the model is, in words or JSON.

use super::{print_json, CliResult, ModelArgs};
use crate::dynamics::params::{base_parameter_counts, ParamMap};
use crate::model::{JointKind, Model};
use clap::Args;
use serde_json::json;

/// Arguments of `inspect`.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// The URDF file.
    pub urdf: String,
    /// Print one JSON object instead of the human summary.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Seed of the random states used to count base parameters (fixed: output is reproducible).
const RANK_SEED: u64 = 0x5eed;

fn joint_type(model: &Model, k: usize) -> &'static str {
    let c = &model.coords[k];
    match (c.kind, c.continuous) {
        (JointKind::Prismatic, _) => "prismatic",
        (JointKind::Revolute, true) => "continuous",
        (JointKind::Revolute, false) => "revolute",
    }
}

/// Runs `inspect`.
pub fn run(a: &InspectArgs) -> CliResult {
    let model = a.model.load(&a.urdf)?;
    let (rank, rank_f) = base_parameter_counts(&model, RANK_SEED);
    let frame_parent = |body: Option<usize>| body.map(|b| model.bodies[b].name.clone());
    let mut joints = Vec::new();
    for (bi, b) in model.bodies.iter().enumerate() {
        let c = &model.coords[b.coord];
        let parent = &b.parent_link;
        let mimic = if c.body != bi {
            json!({"joint": c.name, "multiplier": b.multiplier, "offset": b.offset})
        } else {
            serde_json::Value::Null
        };
        let is_leader = mimic.is_null();
        joints.push(json!({
            "name": b.joint_name,
            "type": joint_type(&model, b.coord),
            "parent": parent,
            "child": b.name,
            "axis": [b.axis.x, b.axis.y, b.axis.z],
            "lower": if is_leader { json!(c.lower) } else { json!(c.lower.map(|l| b.multiplier * l + b.offset)) },
            "upper": if is_leader { json!(c.upper) } else { json!(c.upper.map(|u| b.multiplier * u + b.offset)) },
            "mimic": mimic,
            "coordinate": b.coord,
            "damping": if is_leader { json!(c.viscous) } else { serde_json::Value::Null },
            "friction": if is_leader { json!(c.coulomb) } else { serde_json::Value::Null },
            "armature": if is_leader { json!(c.armature) } else { serde_json::Value::Null },
        }));
    }
    let links: Vec<_> = model
        .links
        .iter()
        .map(|l| json!({"name": l.name, "mass": l.mass, "com": [l.com.x, l.com.y, l.com.z]}))
        .collect();
    if a.json {
        let frames: Vec<_> = model.frames.iter().map(|f| f.name.clone()).collect();
        let out = json!({
            "name": model.name,
            "file": a.urdf,
            "dof": model.dof(),
            "coordinates": model.coord_names(),
            "joints": joints,
            "links": links,
            "total_mass": model.total_mass(),
            "frames": frames,
            "frame_bodies": model.frames.iter().map(|f| frame_parent(f.body)).collect::<Vec<_>>(),
            "default_frame": model.frames[model.default_frame()].name,
            "bodies": model.bodies.iter().map(|b| json!({"name": b.name, "mass": b.inertia.mass, "params": b.inertia.to_params()})).collect::<Vec<_>>(),
            "nparams": model.nparams(),
            "base_parameters": {"inertial": rank, "with_friction": rank_f},
            "gravity": [model.gravity.x, model.gravity.y, model.gravity.z],
            "warnings": model.warnings,
        });
        return print_json(&out);
    }
    let mut out = String::new();
    use std::fmt::Write as _;
    let _ = writeln!(out, "robot '{}' from {}", model.name, a.urdf);
    let _ = writeln!(
        out,
        "  {} coordinates, {} moving bodies, {} links, total mass {:.4} kg",
        model.dof(),
        model.nbodies(),
        model.links.len(),
        model.total_mass()
    );
    let _ = writeln!(out, "  coordinates (order of every vector):");
    for (k, c) in model.coords.iter().enumerate() {
        let lim = match (c.lower, c.upper) {
            (Some(l), Some(u)) => format!("[{l}, {u}]"),
            _ => "unlimited".into(),
        };
        let _ = writeln!(
            out,
            "    {k}: {} ({}) limits {lim}, friction fv={} fc={}{}",
            c.name,
            joint_type(&model, k),
            c.viscous,
            c.coulomb,
            c.armature
                .map(|a| format!(", armature {a}"))
                .unwrap_or_default()
        );
    }
    for b in model
        .bodies
        .iter()
        .enumerate()
        .filter(|(i, _)| model.is_follower(*i))
        .map(|(_, b)| b)
    {
        let _ = writeln!(
            out,
            "    mimic: {} = {}·{} + {}",
            b.joint_name, b.multiplier, model.coords[b.coord].name, b.offset
        );
    }
    let _ = writeln!(out, "  moving bodies (fixed links merged in):");
    for b in &model.bodies {
        let c = b.inertia.com();
        let _ = writeln!(
            out,
            "    {}: mass {:.6} kg, COM [{:.6}, {:.6}, {:.6}] m",
            b.name, b.inertia.mass, c.x, c.y, c.z
        );
    }
    let _ = writeln!(
        out,
        "  frames: {}",
        model
            .frames
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        out,
        "  default frame: {}",
        model.frames[model.default_frame()].name
    );
    let _ = writeln!(
        out,
        "  base parameters: {rank} identifiable combinations of {} inertial parameters ({rank_f} with friction)",
        10 * model.nbodies()
    );
    let base = ParamMap::base(&model, RANK_SEED);
    for d in &base.descriptions {
        let _ = writeln!(out, "    {d}");
    }
    if !model.warnings.is_empty() {
        let _ = writeln!(out, "  warnings:");
        for w in &model.warnings {
            let _ = writeln!(out, "    {w}");
        }
    }
    super::emit(&out);
    Ok(())
}
