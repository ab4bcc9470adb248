//! `estimate --contacts`: the collision-handling pipeline ([`crate::contact::ContactPipeline`])
//! run beside the estimator, and its output columns:
//! `collision, contact_link, contact.x, contact.y, contact.z, contact_fx, contact_fy, contact_fz,
//! contact_residual, contact_candidates, contact_spread`. `contact_f*` are empty when equally
//! good points ask for forces more than 10 % apart (too few joints upstream of the link: the
//! torques do not determine the force, [`crate::contact::ContactEstimate::force_determined`]).
//!
//! `estimate` calls [`ContactRun::new`] once, [`ContactRun::header`] for the header and
//! [`ContactRun::row`] per sample; everything else lives here.

use super::{CliError, ModelArgs};
use crate::contact::localize::LocalizeConfig;
use crate::contact::thresholds::Thresholds;
use crate::contact::{ContactConfig, ContactPipeline, FilterKind};
use crate::io::joint_log::{csv_field, RoundTrip};
use crate::model::Model;
use crate::plot_contact::ContactEpisodes;
use clap::ValueEnum;
use std::fmt::Write as _;

/// `--contact-filter`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ContactFilterArg {
    /// Contact particle filter (Manuelli & Tedrake 2016).
    Particle,
    /// Steepest descent over the surface samples, warm-started from the last estimate.
    Descent,
}

/// The pipeline and its per-row state.
#[derive(Debug)]
pub struct ContactRun {
    pipeline: ContactPipeline,
    links: Vec<String>,
    dq: Vec<f64>,
    prev_q: Vec<f64>,
    prev_t: Option<f64>,
    /// What the figures of `--plot` need, kept only when asked for.
    record: Option<Record>,
}

/// Per row, for the figures of `estimate --contacts --plot`.
#[derive(Debug)]
struct Record {
    t: Vec<f64>,
    /// Row-major `|τ̂_ext|`, contact level, collision level per joint.
    residual: Vec<f64>,
    contact: Vec<f64>,
    collision: Vec<f64>,
    /// Onsets of detection (s).
    detections: Vec<f64>,
    /// The contact episodes of the arm figure.
    episodes: ContactEpisodes,
    last_q: Vec<f64>,
    in_contact: bool,
}

impl ContactRun {
    /// Builds the pipeline for `model`: collision geometry from the URDF, thresholds from
    /// `thresholds` (a file) or learnt from the log's first second of motion.
    ///
    /// # Errors
    /// An unreadable or invalid thresholds file, or collision geometry that cannot be loaded.
    pub fn new(
        model: &Model,
        model_args: &ModelArgs,
        thresholds: Option<&str>,
        filter: Option<ContactFilterArg>,
        cutoff_hz: Option<f64>,
        plot: bool,
    ) -> Result<ContactRun, CliError> {
        let names = model.coord_names();
        let th = match thresholds {
            Some(p) => {
                let th = Thresholds::read(p, &names).map_err(CliError::input)?;
                if let (Some(a), Some(b)) = (th.cutoff_hz, cutoff_hz) {
                    if (a - b).abs() > 0.1 * a {
                        eprintln!(
                            "warning: --thresholds {p}: calibrated with the observers' cutoff at {a:.3} Hz, this run uses {b:.3} Hz: the residual's level differs"
                        );
                    }
                }
                Some(th)
            }
            None => {
                eprintln!(
                    "estimate: --contacts without --thresholds: the thresholds are learnt from the log's first second of motion (3 times its largest residual, at least {} N m; no contact is reported before then); `sensorless calibrate` makes them from a contact-free log",
                    crate::contact::DEFAULT_MIN_LEVEL
                );
                None
            }
        };
        let surfaces = load_surfaces(model, model_args)?;
        let mut cfg = ContactConfig::default();
        cfg.localize = LocalizeConfig {
            filter: match filter {
                Some(ContactFilterArg::Descent) => FilterKind::Descent,
                _ => FilterKind::Particle,
            },
            ..cfg.localize
        };
        // quoted once here (a link name with a comma stays one field), not on every row
        let links = model.bodies().iter().map(|b| csv_field(&b.name)).collect();
        let n = model.dof();
        Ok(ContactRun {
            pipeline: ContactPipeline::new(model, surfaces, th, cfg),
            links,
            dq: vec![0.0; n],
            prev_q: vec![0.0; n],
            prev_t: None,
            record: plot.then(|| Record {
                t: Vec::new(),
                residual: Vec::new(),
                contact: Vec::new(),
                collision: Vec::new(),
                detections: Vec::new(),
                episodes: ContactEpisodes::new(n),
                last_q: Vec::new(),
                in_contact: false,
            }),
        })
    }

    /// The header columns (each with a leading comma).
    pub fn header(&self) -> &'static str {
        ",collision,contact_link,contact.x,contact.y,contact.z,contact_fx,contact_fy,contact_fz,contact_residual,contact_candidates,contact_spread"
    }

    /// Steps the pipeline on one sample and appends its columns to `line` (before the newline).
    pub fn row(
        &mut self,
        line: &mut String,
        t: f64,
        q: &[f64],
        dq: Option<&[f64]>,
        tau_ext: &[f64],
    ) {
        match dq {
            Some(v) => self.dq.copy_from_slice(v),
            None => {
                if let Some(tp) = self.prev_t {
                    let h = t - tp;
                    for j in 0..q.len() {
                        self.dq[j] = (q[j] - self.prev_q[j]) / h;
                    }
                }
            }
        }
        self.prev_q.copy_from_slice(q);
        self.prev_t = Some(t);
        self.pipeline.step(t, q, &self.dq, tau_ext);
        if let Some(r) = self.record.as_mut() {
            r.t.push(t);
            r.residual.extend(tau_ext.iter().map(|v| v.abs()));
            for l in self.pipeline.levels() {
                r.contact.push(l[0]);
                r.collision.push(l[1]);
            }
            r.last_q.clear();
            r.last_q.extend_from_slice(q);
            let c = self.pipeline.last();
            if c.collision > 0 && !r.in_contact {
                r.detections.push(t);
            }
            r.episodes.add(t, q, c, None);
            r.in_contact = c.collision > 0;
        }
        let c = self.pipeline.last();
        let _ = write!(line, ",{}", c.collision);
        match c.body {
            Some(b) if c.collision > 0 => {
                let _ = write!(line, ",{}", self.links[b]);
                if c.candidates > 0 {
                    for v in c.point {
                        let _ = write!(line, ",{}", RoundTrip(v));
                    }
                    // a force the torques do not determine is left empty, not guessed
                    if c.force_determined() {
                        for v in c.force {
                            let _ = write!(line, ",{}", RoundTrip(v));
                        }
                    } else {
                        line.push_str(",,,");
                    }
                    let _ = write!(
                        line,
                        ",{},{},{}",
                        RoundTrip(c.residual),
                        c.candidates,
                        RoundTrip(c.spread)
                    );
                } else {
                    line.push_str(",,,,,,,,,");
                }
            }
            _ => line.push_str(",,,,,,,,,,"),
        }
        if let Some((t_arm, report)) = self.pipeline.take_armed() {
            eprintln!("estimate: contact thresholds learnt from the first second of motion, armed from t = {t_arm:.3} s");
            for (t0, t1, j) in report.excluded {
                eprintln!(
                    "warning: the residual has a heavy tail from t = {t0:.3} s to t = {t1:.3} s (largest on {j}): a contact during the first second of motion? those samples were left out of the thresholds"
                );
            }
        }
    }
}

impl ContactRun {
    /// With `--plot FILE`: writes `FILE`'s stem + `_contact_residual.svg` (the residual per
    /// joint, both thresholds, the detection instants) and `_contact_arm.svg` (the arm at the
    /// last contact, two orthogonal views, the estimated point and force of each contact
    /// episode, [`crate::plot_contact::ContactEpisodes`]). Returns the files written.
    ///
    /// # Errors
    /// A figure that cannot be drawn or written.
    pub fn write_plots(&mut self, model: &Model, plot: &str) -> Result<Vec<String>, CliError> {
        use crate::plot_contact::{arm_figure, link_points, residual_figure};
        let Some(r) = self.record.as_mut() else {
            return Ok(Vec::new());
        };
        r.episodes.close();
        let base = std::path::Path::new(plot);
        let stem = base
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("estimate");
        let dir = base.parent().unwrap_or(std::path::Path::new(""));
        let n = model.dof();
        let names = model.coord_names();
        let col =
            |v: &[f64], j: usize| -> Vec<f64> { v.iter().skip(j).step_by(n).copied().collect() };
        let cols: Vec<[Vec<f64>; 3]> = (0..n)
            .map(|j| {
                [
                    col(&r.residual, j),
                    col(&r.contact, j),
                    col(&r.collision, j),
                ]
            })
            .collect();
        let joints: Vec<crate::plot_contact::JointResidual> = (0..n)
            .map(|j| crate::plot_contact::JointResidual {
                name: &names[j],
                residual: &cols[j][0],
                contact: &cols[j][1],
                collision: &cols[j][2],
            })
            .collect();
        let fail = |e: crate::plot::PlotError| CliError::failure(e.to_string());
        let res_path = dir.join(format!("{stem}_contact_residual.svg"));
        residual_figure(
            &res_path,
            "residual per joint, contact and collision levels, detections",
            &r.t,
            &joints,
            &r.detections,
        )
        .map_err(fail)?;
        let q = r.episodes.pose().unwrap_or(&r.last_q);
        let links = link_points(model, self.pipeline.surfaces(), q);
        let arm_path = dir.join(format!("{stem}_contact_arm.svg"));
        arm_figure(
            &arm_path,
            "estimated contacts (100 ms into each detection) on the collision geometry",
            &links,
            r.episodes.drawn(),
        )
        .map_err(fail)?;
        Ok(vec![
            res_path.display().to_string(),
            arm_path.display().to_string(),
        ])
    }
}

/// The link surfaces of `model` from its URDF's `<collision>` elements.
fn load_surfaces(
    model: &Model,
    model_args: &ModelArgs,
) -> Result<Vec<crate::contact::surface::LinkSurface>, CliError> {
    use crate::contact::surface::{robot_surfaces, DEFAULT_MAX_SAMPLES, DEFAULT_SPACING};
    let opts = crate::geometry::GeometryOptions {
        packages: model_args.package_paths()?,
        ..Default::default()
    };
    let geo = crate::geometry::RobotGeometry::build(model, &opts).map_err(CliError::input)?;
    let surfaces = robot_surfaces(model, &geo, DEFAULT_SPACING, DEFAULT_MAX_SAMPLES);
    if surfaces.is_empty() {
        eprintln!(
            "warning: {}: no <collision> geometry on any moving link: --contacts detects and isolates (contact_link) but cannot locate the point",
            model.file
        );
    }
    Ok(surfaces)
}
