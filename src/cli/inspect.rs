//! `sensorless inspect`: what the model is, in words or JSON.

use super::{print_json, CliResult, ModelArgs};
use crate::dynamics::params::BaseParameters;
use crate::geometry::PackagePaths;
use crate::model::{Collision, CollisionGeometry, JointKind, Model};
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

/// One `<collision>` as `inspect` shows it: as written, and for a mesh the file it resolves to
/// and whether that file is there (listing never fails on a missing mesh: geometry does).
struct CollisionListing<'a> {
    c: &'a Collision,
    xyz: [f64; 3],
    rpy: [f64; 3],
    /// Mesh: resolved path, or why it did not resolve; and whether the file exists.
    mesh: Option<(Result<String, String>, bool)>,
}

impl<'a> CollisionListing<'a> {
    fn new(model: &Model, c: &'a Collision, packages: &PackagePaths) -> Self {
        let (r, p, y) = c.origin.rotation().euler_angles();
        let mesh = match &c.geometry {
            CollisionGeometry::Mesh { filename, .. } => {
                let dir = std::path::Path::new(&model.file)
                    .parent()
                    .unwrap_or(std::path::Path::new(""));
                let path = packages.resolve(filename, dir);
                let found = path.as_ref().is_ok_and(|p| p.is_file());
                Some((path.map(|p| p.display().to_string()), found))
            }
            _ => None,
        };
        Self {
            c,
            xyz: c.origin.trans.into(),
            rpy: [r, p, y],
            mesh,
        }
    }

    fn json(&self) -> serde_json::Value {
        let mut v = json!({
            "name": self.c.name,
            "type": self.c.geometry.kind(),
            "xyz": self.xyz,
            "rpy": self.rpy,
            "line": self.c.line,
        });
        match &self.c.geometry {
            CollisionGeometry::Box { size } => v["size"] = json!([size.x, size.y, size.z]),
            CollisionGeometry::Cylinder { radius, length } => {
                v["radius"] = json!(radius);
                v["length"] = json!(length);
            }
            CollisionGeometry::Sphere { radius } => v["radius"] = json!(radius),
            CollisionGeometry::Mesh { filename, scale } => {
                v["filename"] = json!(filename);
                v["scale"] = json!([scale.x, scale.y, scale.z]);
            }
        }
        if let Some((path, found)) = &self.mesh {
            match path {
                Ok(p) => v["path"] = json!(p),
                Err(e) => v["unresolved"] = json!(e),
            }
            v["found"] = json!(found);
        }
        v
    }

    fn line(&self) -> String {
        let [x, y, z] = self.xyz;
        let [r, p, w] = self.rpy;
        let mut s = format!(
            "{} {} at xyz [{x}, {y}, {z}] rpy [{r}, {p}, {w}]",
            self.c.geometry.kind(),
            self.c.geometry.describe()
        );
        match &self.mesh {
            Some((Ok(path), true)) => s += &format!(" ({path})"),
            Some((Ok(path), false)) => s += &format!(" (missing: {path})"),
            Some((Err(e), _)) => s += &format!(" (unresolved: {e})"),
            None => {}
        }
        s
    }
}

/// A spinner on stderr naming the long step `what` and its elapsed time, drawn only when stderr
/// is a terminal (indicatif hides it otherwise, so logs and pipes get no control characters).
/// Finish it with `finish_and_clear`.
pub(super) fn spinner(what: String) -> indicatif::ProgressBar {
    let bar =
        indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
    if let Ok(style) = indicatif::ProgressStyle::with_template("{spinner} {msg} ({elapsed})") {
        bar.set_style(style);
    }
    bar.set_message(what);
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    bar
}

/// Runs `inspect`.
pub fn run(a: &InspectArgs) -> CliResult {
    let model = a.model.load_any(&a.urdf)?;
    // refused (with the reason printed) above the size guard: the rest of the summary stands.
    // TIAGo-dual (101 DOF, 1010 inertial parameters) takes 2.5 s of CPU here: say what runs
    let bar = spinner(format!(
        "inspect: base parameters of {} joints",
        model.dof()
    ));
    let base = BaseParameters::compute(&model, RANK_SEED);
    bar.finish_and_clear();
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
    let packages = a.model.package_paths()?;
    let shapes: Vec<Vec<CollisionListing>> = model
        .links
        .iter()
        .map(|l| {
            l.collisions
                .iter()
                .map(|c| CollisionListing::new(&model, c, &packages))
                .collect()
        })
        .collect();
    let links: Vec<_> = model
        .links
        .iter()
        .zip(&shapes)
        .map(|(l, s)| {
            json!({"name": l.name, "mass": l.mass, "com": [l.com.x, l.com.y, l.com.z],
            "collisions": s.iter().map(CollisionListing::json).collect::<Vec<_>>()})
        })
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
            "base_parameters": match &base {
                Ok(b) => json!({"inertial": b.inertial, "with_friction": b.with_friction}),
                Err(e) => json!({"inertial": null, "with_friction": null, "not_computed": e.to_string()}),
            },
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
    if shapes.iter().any(|s| !s.is_empty()) {
        let _ = writeln!(out, "  collision shapes (link frame):");
        for (l, s) in model.links.iter().zip(&shapes) {
            for c in s {
                let _ = writeln!(out, "    {}: {}", l.name, c.line());
            }
        }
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
    match &base {
        Ok(b) => {
            let _ = writeln!(
                out,
                "  base parameters: {} identifiable combinations of {} inertial parameters ({} with friction)",
                b.inertial,
                model.layout().inertial_len(),
                b.with_friction
            );
            for d in &b.map.descriptions {
                let _ = writeln!(out, "    {d}");
            }
        }
        Err(e) => {
            let _ = writeln!(out, "  {e}");
        }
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
