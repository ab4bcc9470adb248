//! `sensorless excite`: an exciting trajectory for identification ([`crate::excite`]): a
//! Fourier series per joint, optimised for the condition number of the base-parameter
//! regressor, within the URDF's limits and free of self-collision; written at 1 kHz.

use super::{emit, CliError, CliResult, ModelArgs};
use crate::excite::{
    collisions, design, joint_boxes, limit_violation, shape_link, ExciteOptions, Initial, SAMPLE_HZ,
};
use crate::geometry::{GeometryOptions, MeshMode, RobotGeometry, SelfCollision};
use clap::{Args, ValueEnum};
use std::path::Path;

/// Where the search starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum InitialArg {
    /// A Schroeder-phased multi-sine fitted into the limits.
    Multisine,
    /// Random coefficients from `--seed`, fitted into the limits.
    Random,
}

/// Arguments of `excite`.
#[derive(Args, Debug)]
pub struct ExciteArgs {
    /// The URDF file.
    #[arg(long)]
    pub urdf: String,
    /// Length of the trajectory (s): a whole number of periods 1/--base-hz.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub duration: f64,
    /// Harmonics of the base frequency per joint (≥ 2).
    #[arg(long, default_value_t = 5)]
    pub harmonics: usize,
    /// Base frequency of the Fourier series (Hz).
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    pub base_hz: f64,
    /// Fraction of each joint's position range (about its middle) and velocity limit to use.
    #[arg(long, default_value_t = 0.9, allow_negative_numbers = true)]
    pub limits_scale: f64,
    /// Acceleration limit for every joint (rad/s²; default: none).
    #[arg(long, value_name = "A", allow_negative_numbers = true)]
    pub accel_limit: Option<f64>,
    /// Cost evaluations per optimiser run (0: write the initial guess).
    #[arg(long, default_value_t = 3000)]
    pub evaluations: usize,
    /// Optimiser runs, each restarted from the best point.
    #[arg(long, default_value_t = 6)]
    pub restarts: usize,
    /// Seed of the restarts (and of `--initial random`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Initial guess.
    #[arg(long, value_enum, default_value_t = InitialArg::Multisine)]
    pub initial: InitialArg,
    /// Skip the self-collision check (no <collision> meshes needed).
    #[arg(long)]
    pub no_collision: bool,
    /// The trajectory CSV to write (`t, q.<joint>…, dq.<joint>…, ddq.<joint>…` at 1 kHz).
    #[arg(long)]
    pub out: String,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Runs `excite`.
pub fn run(a: &ExciteArgs) -> CliResult {
    super::check_outputs(
        &[("--out", Some(a.out.as_str()))],
        &[("--urdf", Some(a.urdf.as_str()))],
    )?;
    let model = a.model.load(&a.urdf)?;
    let opts = ExciteOptions {
        duration: a.duration,
        harmonics: a.harmonics,
        base_hz: a.base_hz,
        limits_scale: a.limits_scale,
        accel_limit: a.accel_limit,
        evaluations: a.evaluations,
        restarts: a.restarts,
        seed: a.seed,
        initial: match a.initial {
            InitialArg::Multisine => Initial::MultiSine,
            InitialArg::Random => Initial::Random(a.seed),
        },
        ..ExciteOptions::default()
    };
    // convex hulls: a conservative and fast stand-in for the meshes (a trajectory free of hull
    // contacts is free of mesh contacts)
    let geometry = if a.no_collision {
        None
    } else {
        let g = RobotGeometry::build(
            &model,
            &GeometryOptions {
                packages: a.model.package_paths()?,
                mesh_mode: MeshMode::ConvexHull,
            },
        )
        .map_err(CliError::input)?;
        Some(g)
    };
    let d = design(&model, geometry.as_ref(), &opts).map_err(|e| match e {
        crate::excite::ExciteError::Collision { .. } => CliError::failure(e),
        e => CliError::input(e),
    })?;
    let samples = d.trajectory.sample(opts.duration, SAMPLE_HZ);
    let joints = model.coord_names();
    crate::io::atomic::write(Path::new(&a.out), samples.to_csv(&joints).as_bytes())
        .map_err(|e| CliError::Failure(format!("--out {}: {e}", a.out)))?;
    // what was written, measured on the written samples
    let boxes = joint_boxes(&model, &opts);
    let [vp, vv, va] = limit_violation(&samples, &boxes);
    let collision_line = match &geometry {
        None => "self-collision: not checked (--no-collision)".to_string(),
        Some(g) => {
            let checker = SelfCollision::new(&model, g);
            let hits = collisions(&model, g, &checker, &samples);
            match hits.first() {
                None => format!(
                    "self-collision: none at any of the {} rows ({} shape pairs of non-adjacent links, convex hulls)",
                    samples.len(),
                    checker.pairs().len()
                ),
                Some((t, p)) => format!(
                    "self-collision: {} rows collide, first at t = {t:.3} s: '{}' meets '{}'",
                    hits.len(),
                    shape_link(g, p.a),
                    shape_link(g, p.b)
                ),
            }
        }
    };
    emit(&format!(
        "excite: {} ({} joints, {} base parameters), {} harmonics of {} Hz, {} s, {} rows -> {}\n\
         condition number of the base regressor: initial {} {:.4e}, optimised {:.4e} (ratio {:.3}, {} evaluations)\n\
         limits (scale {}): worst excess position {:.2e}, velocity {:.2e}, acceleration {:.2e} (0 = within)\n\
         {collision_line}\n",
        model.file,
        model.dof(),
        d.base_parameters,
        opts.harmonics,
        opts.base_hz,
        opts.duration,
        samples.len(),
        a.out,
        match a.initial {
            InitialArg::Multisine => "multi-sine",
            InitialArg::Random => "random",
        },
        d.initial_condition,
        d.condition,
        d.condition / d.initial_condition,
        d.evaluations,
        opts.limits_scale,
        vp,
        vv,
        va,
    ));
    Ok(())
}
