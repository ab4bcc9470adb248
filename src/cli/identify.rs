//! `sensorless identify`: masses, friction and/or base parameters fitted by regularised least
//! squares over a contact-free window of a joint log ([`crate::observer::identify`]); prints the
//! fit (JSON with `--json`: the file `estimate --fit` reads) and, with `--out`, writes the URDF
//! with the fitted masses (each body's links' whole `<inertial>` scaled) and friction
//! (`<dynamics damping= friction=>`), by editing the original XML text.

use super::{emit, CliError, CliResult, ModelArgs};
use crate::dynamics::params::ThetaKind;
use crate::model::{FrictionModel, Model};
use crate::observer::identify::{
    identify, Delay, Fit, IdentifyOptions, PayloadEstimate, PayloadInertia, PayloadOptions,
};
use crate::spatial::{SpatialInertia, PARAMS_PER_BODY};
use clap::Args;
use nalgebra::{Matrix3, Vector3};
use std::fmt::Write as _;

/// Arguments of `identify`.
#[derive(Args, Debug)]
pub struct IdentifyArgs {
    /// The URDF file (the model whose parameters are fitted).
    #[arg(long)]
    pub urdf: String,
    /// The joint log: CSV (`-` for stdin), or a ROS 2 bag (`.mcap`, `.db3`, the bag's folder).
    #[arg(long)]
    pub log: String,
    /// What to fit: masses, friction, base, inertial or parameter names, comma-separated
    /// (optional with `--payload-at`).
    #[arg(long, value_name = "MAP[,MAP]", required_unless_present = "payload_at")]
    pub params: Option<String>,
    /// Fit an unknown load rigidly attached at this frame (URDF link): mass, centre of mass and,
    /// when the log excites it, rotational inertia, the rest of the model known. `--json` holds
    /// it for `estimate --fit`; the summary prints the `estimate --payload` flags.
    #[arg(long, value_name = "FRAME")]
    pub payload_at: Option<String>,
    /// With `--payload-at`: `auto` (the inertia when identified, else a point mass), `fit`
    /// (always the 10 parameters) or `point-mass`.
    #[arg(long, value_name = "auto|fit|point-mass", requires = "payload_at")]
    pub payload_inertia: Option<String>,
    /// Start of the contact-free window (s; default: the first row).
    #[arg(long, value_name = "T0", allow_hyphen_values = true)]
    pub from: Option<f64>,
    /// End of the window (s, inclusive; default: the last row).
    #[arg(long, value_name = "T1", allow_hyphen_values = true)]
    pub until: Option<f64>,
    /// Write the URDF with the fitted masses and friction here.
    #[arg(long, value_name = "URDF2")]
    pub out: Option<String>,
    /// Print the fit as JSON (the file `estimate --fit` reads), with `tau_ext_sd` measured at
    /// each observer cutoff by running the estimator over the window.
    #[arg(long)]
    pub json: bool,
    /// Cutoff of the zero-phase low-pass applied to the equations (Hz).
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    pub filter_hz: f64,
    /// Relative regularisation toward the URDF's values.
    #[arg(long, default_value_t = 1e-6, allow_negative_numbers = true)]
    pub regularization: f64,
    /// Keep every fitted body physically consistent (pseudo-inertia positive definite); with
    /// `base`, every inertial parameter is fitted (the base parameters follow).
    #[arg(long)]
    pub physical: bool,
    /// Delay of the torque behind q, q̇ (s; negative: the kinematics lag), or `auto` to search
    /// ±20 ms on the held-out error.
    #[arg(long, value_name = "auto|S", allow_hyphen_values = true)]
    pub delay: Option<String>,
    /// The joint friction model, a comma list of terms: `viscous` (`<joint>.fv`), `coulomb`
    /// (`.fc`), `offset` (`.fo`, a constant torque: the sensor's bias), `asymmetric` (`.fcd`:
    /// Coulomb level fc + fcd moving forward, fc − fcd backward), `stribeck` (`.fs`, the
    /// static-friction excess fs·tanh(q̇/ε)·exp(−(q̇/v_s)²), v_s searched on a grid); `all`
    /// for every term; terms joined by `,` or `+`, and `viscous-coulomb` for the default pair
    /// (`viscous-coulomb+offset` = `viscous,coulomb,offset`). Default `viscous,coulomb`.
    /// `--json` carries it to `estimate --fit`.
    #[arg(long, value_name = "TERM[,TERM]")]
    pub friction: Option<String>,
    /// Relative standard deviation of a prior of each fitted mass around its URDF value
    /// (default 0.25 with `--physical`, none without; 0: none).
    #[arg(long, value_name = "REL", allow_negative_numbers = true)]
    pub mass_prior: Option<f64>,
    #[command(flatten)]
    pub input: super::log_input::LogInputArgs,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Runs `identify`.
pub fn run(a: &IdentifyArgs) -> CliResult {
    super::check_outputs(
        &[("--out", a.out.as_deref())],
        &[
            ("--log", Some(a.log.as_str())),
            ("--urdf", Some(a.urdf.as_str())),
        ],
    )?;
    let model = a.model.load(&a.urdf)?;
    let params: Vec<String> = a
        .params
        .as_deref()
        .unwrap_or("")
        .split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect();
    for (flag, v) in [("--from", a.from), ("--until", a.until)] {
        if let Some(t) = v {
            if !t.is_finite() {
                return Err(CliError::Input(format!("{flag} {t}: expected a time in s")));
            }
        }
    }
    if !(a.filter_hz.is_finite() && a.filter_hz > 0.0) {
        return Err(CliError::Input(format!(
            "--filter-hz {}: expected a positive frequency",
            a.filter_hz
        )));
    }
    if !(a.regularization.is_finite() && (0.0..=1e6).contains(&a.regularization)) {
        return Err(CliError::Input(format!(
            "--regularization {}: expected a relative weight in [0, 1e6]",
            a.regularization
        )));
    }
    if let (Some(f), Some(u)) = (a.from, a.until) {
        if u <= f {
            return Err(CliError::Input(format!(
                "--from {f} --until {u}: the window is empty (T1 must be after T0)"
            )));
        }
    }
    let samples = a.input.read_all(&a.log, &model)?;
    let opts = IdentifyOptions {
        params,
        from: a.from,
        until: a.until,
        filter_hz: a.filter_hz,
        regularization: a.regularization,
        physical: a.physical,
        delay: parse_delay(a.delay.as_deref())?,
        chunk_rows: 0,
        friction: a
            .friction
            .as_deref()
            .map(FrictionModel::parse)
            .transpose()
            .map_err(|e| CliError::Input(format!("--friction: {e}")))?,
        mass_prior: a.mass_prior,
        payload: match &a.payload_at {
            Some(frame) => Some(PayloadOptions {
                frame: frame.clone(),
                inertia: match &a.payload_inertia {
                    Some(t) => PayloadInertia::parse(t)
                        .map_err(|e| CliError::Input(format!("--payload-inertia {e}")))?,
                    None => PayloadInertia::Auto,
                },
            }),
            None => None,
        },
    };
    if let Some(p) = a.mass_prior {
        if !(p.is_finite() && p >= 0.0) {
            return Err(CliError::Input(format!(
                "--mass-prior {p}: expected a relative standard deviation >= 0"
            )));
        }
    }
    if opts.friction.is_some_and(|f| !f.is_none()) && a.model.no_friction {
        return Err(CliError::Input(
            "--friction and --no-friction contradict each other".into(),
        ));
    }
    let bar = super::inspect::spinner(format!(
        "identify: fitting over {} rows of {} joints",
        samples.len(),
        model.dof()
    ));
    let fit = identify(&model, &samples, &opts);
    bar.finish_and_clear();
    let fit = fit.map_err(|e| {
        CliError::Input(format!(
            "{}: {e}",
            if a.log == "-" { "<stdin>" } else { &a.log }
        ))
    })?;
    let log_name = if a.log == "-" { "<stdin>" } else { &a.log };
    if let Some(w) = super::fit_checks::conditioning_advice(&fit) {
        note!("warning: {log_name}: {w}");
    }
    if let Some(w) = super::fit_checks::contact_warning(&fit, &model.coord_names()) {
        note!("warning: {log_name}: {w}");
    }
    if let Some(out) = &a.out {
        let text = std::fs::read_to_string(&a.urdf)
            .map_err(|e| CliError::Input(format!("{}: cannot read: {e}", a.urdf)))?;
        let (edited, skipped) = fitted_urdf(&text, &a.urdf, &model, &fit)?;
        for s in &skipped {
            note!("warning: {out}: {s}");
        }
        crate::io::atomic::write(std::path::Path::new(out), edited.as_bytes())
            .map_err(CliError::failure)?;
        note!("identify: wrote {out}");
    }
    if a.json {
        let mut file = fit.to_file(&model);
        calibrate_sd(&model, &mut file, &samples, log_name);
        let v = serde_json::to_value(file).map_err(CliError::failure)?;
        super::print_json(&v)
    } else {
        emit(&summary(&fit));
        Ok(())
    }
}

/// The sd of τ̂_ext at each observer cutoff, measured by running `estimate --fit`'s estimator
/// over the fit's window ([`crate::observer::uncertainty`]); a warning (and the filtered
/// residual's model alone) when it cannot run.
fn calibrate_sd(
    model: &Model,
    file: &mut crate::observer::identify::FitFile,
    samples: &[crate::io::joint_log::Sample],
    log_name: &str,
) {
    let Some(sd) = &file.tau_ext_sd else {
        return;
    };
    let [t0, t1] = file.window;
    let a = samples.partition_point(|s| s.t < t0);
    let b = samples.partition_point(|s| s.t <= t1).max(a);
    let bar = super::inspect::spinner(format!(
        "identify: calibrating tau_ext_sd over {} rows",
        b - a
    ));
    let levels = super::estimate::free_motion_levels(model, file, &samples[a..b]);
    bar.finish_and_clear();
    match levels {
        Ok(levels) => {
            let mut sd = sd.clone();
            sd.by_cutoff = levels;
            file.tau_ext_sd = Some(sd);
        }
        Err(e) => note!(
            "warning: {log_name}: tau_ext_sd is not calibrated per cutoff (the estimator could not run the fit: {e}): its 5 Hz model serves every cutoff"
        ),
    }
}

/// Parses `--delay auto|S`.
fn parse_delay(text: Option<&str>) -> Result<Delay, CliError> {
    let Some(t) = text.map(str::trim) else {
        return Ok(Delay::Fixed(0.0));
    };
    if t.eq_ignore_ascii_case("auto") {
        return Ok(Delay::Auto);
    }
    t.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && v.abs() <= 1.0)
        .map(Delay::Fixed)
        .ok_or_else(|| {
            CliError::Input(format!(
                "--delay {t}: expected 'auto' or a delay in s within ±1"
            ))
        })
}

/// The human-readable fit.
fn summary(fit: &Fit) -> String {
    let mut s = String::new();
    let mut maps = fit.map.clone();
    if let Some(p) = &fit.payload {
        maps.push(format!("payload at {}", p.frame));
    }
    let _ = writeln!(
        s,
        "fitted {} parameters ({}) over t = [{}, {}] s ({} rows)",
        fit.names.len(),
        maps.join(", "),
        // rounded for people (`9.999000000000001` otherwise); the JSON keeps full precision
        super::eval::sig(fit.window[0]),
        super::eval::sig(fit.window[1]),
        fit.rows
    );
    let w = fit.names.iter().map(|n| n.len()).max().unwrap_or(4).max(9);
    let _ = writeln!(
        s,
        "  {:<w$}  {:>14}  {:>11}  {:>14}  {:>9}",
        "parameter", "fitted", "sd", "urdf", "change"
    );
    for j in 0..fit.names.len() {
        let (v, n) = (fit.values[j], fit.nominal[j]);
        let change = if n != 0.0 {
            format!("{:+.2} %", 100.0 * (v - n) / n.abs())
        } else {
            "-".to_string()
        };
        let mark = if fit.constrained.contains(&fit.names[j]) {
            "  (on its bound)"
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "  {:<w$}  {:>14.6}  {:>11.3e}  {:>14.6}  {:>9}{mark}",
            fit.names[j], v, fit.sd[j], n, change
        );
    }
    for d in &fit.descriptions {
        let _ = writeln!(s, "  {d}");
    }
    let cond = if fit.condition.is_finite() {
        format!("{:.3e}", fit.condition)
    } else {
        "infinite (some parameters are not identifiable from this window)".to_string()
    };
    let _ = writeln!(s, "condition number (scaled normal matrix): {cond}");
    if let Some(advice) = super::fit_checks::conditioning_advice(fit) {
        let _ = writeln!(s, "  {advice}");
    }
    let _ = writeln!(
        s,
        "sd: from the weighted residual, assumed white before the {} Hz low-pass",
        fit.filter_hz
    );
    let _ = writeln!(s, "friction model: {}", fit.friction.keywords());
    let sd: Vec<String> = fit
        .residual_variance
        .iter()
        .map(|c| format!("sqrt({:.3e} + {:.3e}*dq^2)", c[0], c[1]))
        .collect();
    let _ = writeln!(
        s,
        "residual sd per joint (N m, what estimate --fit reports as tau_ext_sd): {}",
        sd.join(", ")
    );
    if let Some(vs) = fit.stribeck_velocity {
        let grid: Vec<String> = fit
            .stribeck_scores
            .iter()
            .map(|c| format!("{}: {:.4}", c[0], c[1]))
            .collect();
        let _ = writeln!(
            s,
            "Stribeck velocity: {vs} (rad/s or m/s), the smallest residual on the grid (N m RMS per candidate: {})",
            grid.join(", ")
        );
    }
    if let Some(solve) = fit.physical_solver {
        let _ = writeln!(s, "every body physically consistent ({solve})");
    }
    if !fit.delay_scores.is_empty() {
        let best = fit
            .delay_scores
            .iter()
            .map(|d| format!("{:+.1} ms: {:.4}", 1e3 * d[0], d[1]))
            .collect::<Vec<_>>();
        let _ = writeln!(
            s,
            "delay (tau behind q, dq): {:+.1} ms, chosen on the held-out 30 % of the window (N m RMS per candidate: {})",
            1e3 * fit.delay_s,
            best.join(", ")
        );
    } else if fit.delay_s != 0.0 {
        let _ = writeln!(s, "delay (tau behind q, dq): {:+.1} ms", 1e3 * fit.delay_s);
    }
    let _ = writeln!(
        s,
        "torque residual RMS: {:.4} N m at the fit, {:.4} N m with the URDF's values (torque RMS {:.4} N m)",
        fit.rms_residual_nm, fit.rms_nominal_nm, fit.rms_torque_nm
    );
    let per: Vec<String> = fit
        .rms_residual_joint
        .iter()
        .map(|v| format!("{v:.4}"))
        .collect();
    let _ = writeln!(s, "  per joint: {}", per.join(", "));
    if let Some(p) = &fit.payload {
        payload_summary(&mut s, p);
    }
    s
}

/// The payload lines of [`summary`]: the load and the `estimate` flags that apply it.
fn payload_summary(s: &mut String, p: &PayloadEstimate) {
    let _ = writeln!(
        s,
        "payload at {} ({}): mass {:.6} kg (sd {:.2e}), COM [{:.6}, {:.6}, {:.6}] m (sd [{:.2e}, {:.2e}, {:.2e}]) in the frame's axes",
        p.frame,
        p.shape,
        p.mass,
        p.mass_sd,
        p.com[0],
        p.com[1],
        p.com[2],
        p.com_sd[0],
        p.com_sd[1],
        p.com_sd[2]
    );
    if let (Some(i), Some(sd)) = (p.inertia, p.inertia_sd) {
        let v: Vec<String> = i
            .iter()
            .zip(sd)
            .map(|(v, e)| format!("{v:.3e} (sd {e:.1e})"))
            .collect();
        let _ = writeln!(
            s,
            "  inertia about the COM [ixx, ixy, ixz, iyy, iyz, izz] kg m²: {}",
            v.join(", ")
        );
    }
    if let Some(n) = &p.note {
        let _ = writeln!(s, "  point mass: {n}");
    }
    let _ = writeln!(s, "  estimate {}", p.estimate_flags());
    if p.inertia.is_some() {
        // `estimate --payload` takes a point mass (interfaces.md): the inertia rides on --fit
        let _ = writeln!(
            s,
            "  (those flags apply the mass and COM only; `estimate --fit` with `--json` applies the inertia too)"
        );
    }
}

/// The URDF text with the fitted masses and friction written in: returns the text and the parts
/// of the fit a URDF cannot hold (base combinations, single inertial parameters).
pub(crate) fn fitted_urdf(
    text: &str,
    file: &str,
    model: &Model,
    fit: &Fit,
) -> Result<(String, Vec<String>), CliError> {
    // declare undeclared namespace prefixes (as the model loader does), remove them at the end
    let mut work = text.to_string();
    let mut added: Vec<(usize, String)> = Vec::new();
    let doc_ok = loop {
        match roxmltree::Document::parse(&work) {
            Ok(_) => break true,
            Err(roxmltree::Error::UnknownNamespace(prefix, _)) if added.len() < 8 => {
                let Some(pos) = work.find("<robot") else {
                    break false;
                };
                let decl = format!(" xmlns:{prefix}=\"urn:sensorless:undeclared:{prefix}\"");
                work.insert_str(pos + "<robot".len(), &decl);
                added.push((pos + "<robot".len(), decl));
            }
            Err(_) => break false,
        }
    };
    if !doc_ok {
        return Err(CliError::Input(format!(
            "{file}: cannot re-read the XML to write the fitted URDF"
        )));
    }
    let doc = roxmltree::Document::parse(&work)
        .map_err(|e| CliError::Input(format!("{file}: cannot re-read the XML: {e}")))?;
    let root = doc.root_element();
    let mut edits: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    let mut skipped = Vec::new();
    let links: Vec<roxmltree::Node> = root.children().filter(|n| n.has_tag_name("link")).collect();
    let joints: Vec<roxmltree::Node> = root
        .children()
        .filter(|n| n.has_tag_name("joint"))
        .collect();
    let mut friction: Vec<(usize, Option<f64>, Option<f64>)> = Vec::new();
    let whole = whole_bodies(fit);
    for &b in &whole {
        write_body_inertial(&work, model, fit, b, &links, &mut edits, &mut skipped);
    }
    for (j, kind) in fit.kinds.iter().enumerate() {
        let v = fit.values[j];
        match *kind {
            ThetaKind::Mass(b) => {
                let nominal = model.bodies[b].inertia.mass;
                if nominal <= 0.0 {
                    continue;
                }
                let factor = v / nominal;
                for f in model.frames.iter().filter(|f| f.body == Some(b)) {
                    let Some(link) = links
                        .iter()
                        .find(|l| l.attribute("name") == Some(f.name.as_str()))
                    else {
                        continue;
                    };
                    let Some(inertial) = link.children().find(|n| n.has_tag_name("inertial"))
                    else {
                        continue;
                    };
                    scale_inertial(&inertial, factor, &mut edits);
                }
            }
            ThetaKind::Viscous | ThetaKind::Coulomb | ThetaKind::Base
                if !(fit.names[j].ends_with(".fv") || fit.names[j].ends_with(".fc")) =>
            {
                if fit.names[j].starts_with("base.") {
                    skipped.push(format!(
                        "{} is a combination of parameters and cannot be written into a URDF: use `identify --json` and `estimate --fit`",
                        fit.names[j]
                    ));
                } else {
                    skipped.push(format!(
                        "{} has no URDF element (only <dynamics damping= friction=>): use `identify --json` and `estimate --fit`",
                        fit.names[j]
                    ));
                }
            }
            ThetaKind::Viscous | ThetaKind::Coulomb | ThetaKind::Base => {
                let Some(coord) = fit.names[j]
                    .rsplit_once('.')
                    .and_then(|(name, _)| model.coord_index(name).ok())
                else {
                    skipped.push(format!("{}: no joint to write it to", fit.names[j]));
                    continue;
                };
                let e = match friction.iter_mut().find(|e| e.0 == coord) {
                    Some(e) => e,
                    None => {
                        friction.push((coord, None, None));
                        friction.last_mut().expect("just pushed")
                    }
                };
                if fit.names[j].ends_with(".fv") {
                    e.1 = Some(v);
                } else {
                    e.2 = Some(v);
                }
            }
            ThetaKind::Inertial(b, _) if whole.contains(&b) => {}
            ThetaKind::Payload(_) => {
                if fit.kinds.iter().position(|k| *k == ThetaKind::Payload(0)) == Some(j) {
                    skipped.push(
                        "the payload is not written into the URDF: use `identify --json` and `estimate --fit`, or `estimate --payload`".into(),
                    );
                }
            }
            ThetaKind::Inertial(..) | ThetaKind::Armature => skipped.push(format!(
                "{} is not written (only masses and friction go into the URDF): use `identify --json` and `estimate --fit`",
                fit.names[j]
            )),
        }
    }
    for (coord, fv, fc) in friction {
        let name = &model.coords[coord].name;
        let Some(joint) = joints
            .iter()
            .find(|n| n.attribute("name") == Some(name.as_str()))
        else {
            skipped.push(format!("joint '{name}' not found in the XML"));
            continue;
        };
        set_dynamics(&work, joint, fv, fc, &mut edits)?;
    }
    edits.sort_by_key(|e| std::cmp::Reverse(e.0.start));
    for w in edits.windows(2) {
        if w[1].0.end > w[0].0.start {
            return Err(CliError::Failure(format!(
                "{file}: overlapping edits while writing the fitted URDF"
            )));
        }
    }
    for (range, new) in edits {
        work.replace_range(range, &new);
    }
    for (pos, decl) in added.iter().rev() {
        if work[*pos..].starts_with(decl.as_str()) {
            work.replace_range(*pos..*pos + decl.len(), "");
        }
    }
    Ok((work, skipped))
}

fn num(v: f64) -> String {
    format!("{v}")
}

/// Bodies whose 10 inertial parameters were all fitted.
fn whole_bodies(fit: &Fit) -> Vec<usize> {
    let mut count = std::collections::BTreeMap::<usize, usize>::new();
    for k in &fit.kinds {
        if let ThetaKind::Inertial(b, _) = k {
            *count.entry(*b).or_default() += 1;
        }
    }
    count
        .into_iter()
        .filter(|&(_, c)| c == PARAMS_PER_BODY)
        .map(|(b, _)| b)
        .collect()
}

/// Writes body `b`'s fitted inertia as the whole `<inertial>` (mass, COM, inertia about the COM
/// in the link's axes) of the link the body is named after; the other links merged into the body
/// get a zero mass, as the fitted body already holds them.
fn write_body_inertial(
    text: &str,
    model: &Model,
    fit: &Fit,
    b: usize,
    links: &[roxmltree::Node],
    edits: &mut Vec<(std::ops::Range<usize>, String)>,
    skipped: &mut Vec<String>,
) {
    let body = &model.bodies[b];
    let block = &fit.params_full.as_slice()[PARAMS_PER_BODY * b..PARAMS_PER_BODY * (b + 1)];
    let inertia = SpatialInertia::from_params(block);
    for f in model.frames.iter().filter(|f| f.body == Some(b)) {
        let Some(link) = links
            .iter()
            .find(|l| l.attribute("name") == Some(f.name.as_str()))
        else {
            continue;
        };
        let own = f.name == body.name;
        let existing = link.children().find(|n| n.has_tag_name("inertial"));
        let massless = existing.is_none_or(|n| {
            n.children()
                .find(|c| c.has_tag_name("mass"))
                .and_then(|c| c.attribute("value"))
                .and_then(|v| v.trim().parse::<f64>().ok())
                .is_none_or(|m| m == 0.0)
        });
        if !own && massless {
            continue;
        }
        // the body's inertia in this link's frame: p_body = R p_link + t
        let (r, t) = (f.placement.rot, f.placement.trans);
        let (m, c_link, i_link) = if own {
            let c = inertia.com();
            let i_com = inertia.inertia_about_com();
            (
                inertia.mass,
                r.transpose() * (c - t),
                r.transpose() * i_com * r,
            )
        } else {
            skipped.push(format!(
                "link '{}' is merged into body '{}': its mass is set to 0 (the body's fitted inertia is written on '{}')",
                f.name, body.name, body.name
            ));
            (0.0, Vector3::zeros(), Matrix3::zeros())
        };
        let indent = existing
            .map(|n| line_indent(text, n.range().start))
            .unwrap_or_else(|| format!("{}  ", line_indent(text, link.range().start)));
        let inner = format!("{indent}  ");
        let element = format!(
            "<inertial>\n{inner}<origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/>\n{inner}<mass value=\"{}\"/>\n{inner}<inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\n{indent}</inertial>",
            num(c_link.x),
            num(c_link.y),
            num(c_link.z),
            num(m),
            num(i_link[(0, 0)]),
            num(i_link[(0, 1)]),
            num(i_link[(0, 2)]),
            num(i_link[(1, 1)]),
            num(i_link[(1, 2)]),
            num(i_link[(2, 2)]),
        );
        match existing {
            Some(n) => edits.push((n.range(), element)),
            None => {
                let range = link.range();
                let body_text = &text[range.clone()];
                match body_text.rfind("</") {
                    Some(close) => {
                        let at = range.start + close;
                        edits.push((
                            at..at,
                            format!("  {element}\n{}", line_indent(text, range.start)),
                        ));
                    }
                    None => skipped.push(format!(
                        "link '{}' is an empty element: cannot add <inertial>",
                        f.name
                    )),
                }
            }
        }
    }
}

/// Scales `<mass value>` and every `<inertia>` moment of an `<inertial>` element by `factor`.
fn scale_inertial(
    inertial: &roxmltree::Node,
    factor: f64,
    edits: &mut Vec<(std::ops::Range<usize>, String)>,
) {
    for child in inertial.children().filter(|n| n.is_element()) {
        let names: &[&str] = match child.tag_name().name() {
            "mass" => &["value"],
            "inertia" => &["ixx", "ixy", "ixz", "iyy", "iyz", "izz"],
            _ => continue,
        };
        for attr in child.attributes() {
            if names.contains(&attr.name()) {
                if let Ok(x) = attr.value().trim().parse::<f64>() {
                    edits.push((attr.range_value(), num(x * factor)));
                }
            }
        }
    }
}

/// Sets `damping` (viscous) and `friction` (Coulomb) of a joint's `<dynamics>`, creating the
/// attribute or the element where absent.
fn set_dynamics(
    text: &str,
    joint: &roxmltree::Node,
    fv: Option<f64>,
    fc: Option<f64>,
    edits: &mut Vec<(std::ops::Range<usize>, String)>,
) -> Result<(), CliError> {
    if let Some(dynamics) = joint.children().find(|n| n.has_tag_name("dynamics")) {
        let mut missing = String::new();
        for (name, v) in [("damping", fv), ("friction", fc)] {
            let Some(v) = v else { continue };
            match dynamics.attributes().find(|a| a.name() == name) {
                Some(a) => edits.push((a.range_value(), num(v))),
                None => {
                    let _ = write!(missing, " {name}=\"{}\"", num(v));
                }
            }
        }
        if !missing.is_empty() {
            // after the tag name: `<dynamics` + the new attributes
            let at = dynamics.range().start + "<dynamics".len();
            edits.push((at..at, missing));
        }
        return Ok(());
    }
    let mut attrs = String::new();
    for (name, v) in [("damping", fv), ("friction", fc)] {
        if let Some(v) = v {
            let _ = write!(attrs, " {name}=\"{}\"", num(v));
        }
    }
    let range = joint.range();
    let body = &text[range.clone()];
    let Some(close) = body.rfind("</") else {
        return Err(CliError::Input(format!(
            "joint '{}' is an empty element: cannot add <dynamics>",
            joint.attribute("name").unwrap_or("?")
        )));
    };
    // indent like the joint's last child element, or two spaces deeper than the joint
    let indent = joint
        .children()
        .rfind(|n| n.is_element())
        .map(|c| line_indent(text, c.range().start))
        .unwrap_or_else(|| format!("{}  ", line_indent(text, range.start)));
    let at = range.start + close;
    // put the new element on its own line, before the closing tag's own indentation
    let line_start = text[..at].rfind('\n').map_or(at, |p| p + 1);
    let only_blank = text[line_start..at].chars().all(|c| c == ' ' || c == '\t');
    if only_blank {
        edits.push((
            line_start..line_start,
            format!("{indent}<dynamics{attrs}/>\n"),
        ));
    } else {
        edits.push((at..at, format!("<dynamics{attrs}/>")));
    }
    Ok(())
}

/// The leading blanks of the line holding byte `pos`.
fn line_indent(text: &str, pos: usize) -> String {
    let start = text[..pos].rfind('\n').map_or(0, |p| p + 1);
    text[start..pos]
        .chars()
        .take_while(|c| *c == ' ' || *c == '\t')
        .collect()
}
