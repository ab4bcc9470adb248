//! What a run writes (interfaces.md, `simulate`): `log.csv`, `estimator.toml`, `timeseries.csv`,
//! `summary.json` with the metrics defined there, and the paper's figures as SVG.

use super::run::Trace;
use super::ScenarioError;
use crate::io::joint_log::{csv_field, csv_record, RoundTrip};
use crate::plot::{plot_figure, plot_panels, png_path, FigureOptions, LineStyle, Panel, Series};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::Path;

/// Samples where the translational Jacobian is worse conditioned than this (m) are left out of
/// the force error (interfaces.md).
pub const SIGMA_EXCLUDE: f64 = 0.1;

fn werr(path: &Path, e: impl std::fmt::Display) -> ScenarioError {
    ScenarioError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

pub(crate) fn write(path: &Path, text: &str) -> Result<(), ScenarioError> {
    crate::io::atomic::write(path, text.as_bytes()).map_err(|e| werr(path, e))
}

/// The force metrics over the window where a force acts.
#[derive(Debug, Clone, Copy)]
pub struct ForceMetrics {
    /// RMS of ‖f̂ − f‖ over kept samples (N).
    pub rmse_n: f64,
    /// Largest ‖f̂ − f‖ over kept samples (N).
    pub max_err_n: f64,
    /// RMS of ‖f‖ over kept samples (N).
    pub rms_force_n: f64,
    /// Window.
    pub window: [f64; 2],
    /// RMS over samples and joints of τ̂_ext − τ_ext (N m).
    pub tau_ext_rmse_nm: f64,
    /// RMS of τ_ext (N m).
    pub tau_ext_rms_nm: f64,
    /// Fraction of samples left out near singularities.
    pub excluded_fraction: f64,
}

/// Computes the force metrics of interfaces.md over `[t0, t1]`.
pub fn force_metrics(tr: &Trace, window: [f64; 2]) -> ForceMetrics {
    let n = tr.joints.len();
    let (mut se, mut sf, mut maxe, mut kept, mut total) = (0.0, 0.0, 0.0f64, 0usize, 0usize);
    let (mut st, mut stt, mut nt) = (0.0, 0.0, 0usize);
    for (k, &t) in tr.t.iter().enumerate() {
        if t < window[0] || t > window[1] {
            continue;
        }
        total += 1;
        for j in 0..n {
            let d = tr.tau_ext_hat[k * n + j] - tr.tau_ext_true[k * n + j];
            st += d * d;
            stt += tr.tau_ext_true[k * n + j].powi(2);
            nt += 1;
        }
        if tr.sigma_min[k] < SIGMA_EXCLUDE {
            continue;
        }
        kept += 1;
        let (a, b) = (tr.f_hat[k], tr.f_true[k]);
        let e2 = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>();
        se += e2;
        sf += (0..3).map(|i| b[i] * b[i]).sum::<f64>();
        maxe = maxe.max(e2.sqrt());
    }
    ForceMetrics {
        rmse_n: if kept > 0 {
            (se / kept as f64).sqrt()
        } else {
            f64::NAN
        },
        max_err_n: maxe,
        rms_force_n: if kept > 0 {
            (sf / kept as f64).sqrt()
        } else {
            f64::NAN
        },
        window,
        tau_ext_rmse_nm: if nt > 0 {
            (st / nt as f64).sqrt()
        } else {
            f64::NAN
        },
        tau_ext_rms_nm: if nt > 0 {
            (stt / nt as f64).sqrt()
        } else {
            f64::NAN
        },
        excluded_fraction: if total > 0 {
            1.0 - kept as f64 / total as f64
        } else {
            0.0
        },
    }
}

/// The first time after which every adapted parameter stays within 2 % of its true value.
pub fn settle_time(tr: &Trace) -> Option<f64> {
    let np = tr.param_names.len();
    if np == 0 {
        return None;
    }
    let mut last_out: Option<usize> = None;
    for k in 0..tr.t.len() {
        let out = (0..np).any(|j| {
            let tv = tr.param_true[j];
            (tr.theta[k * np + j] - tv).abs() > 0.02 * tv.abs()
        });
        if out {
            last_out = Some(k);
        }
    }
    match last_out {
        None => Some(tr.t[0]),
        Some(k) if k + 1 < tr.t.len() => Some(tr.t[k + 1]),
        Some(_) => None,
    }
}

/// Hybrid-task metrics (worst over the force steps).
#[derive(Debug, Clone, Copy)]
pub struct HybridMetrics {
    /// RMS of f − f_ref along the normal over the whole task after the first step (N).
    pub force_rmse_n: f64,
    /// Worst overshoot beyond the new level, % of the step.
    pub overshoot_pct: f64,
    /// Worst 10–90 % rise time (s).
    pub rise_time_s: f64,
    /// Worst mean |f − f_ref| over the last 10 % of a step (N).
    pub steady_error_n: f64,
    /// The same, in % of that step.
    pub steady_error_pct: f64,
    /// RMS tool position error along the motion-controlled directions (m).
    pub position_rmse_m: f64,
}

/// Computes the hybrid metrics from the true contact force.
pub fn hybrid_metrics(tr: &Trace, steps: &[[f64; 2]]) -> Option<HybridMetrics> {
    let nrm = tr.normal?;
    let fref = tr.f_ref.as_ref()?;
    let along = |v: &[f64; 3]| v[0] * nrm[0] + v[1] * nrm[1] + v[2] * nrm[2];
    let t_end = *tr.t.last()?;
    let (mut over, mut rise, mut steady, mut steady_pct) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut prev_level = 0.0;
    for (i, s) in steps.iter().enumerate() {
        let (t0, level) = (s[0], s[1]);
        let t1 = steps.get(i + 1).map(|x| x[0]).unwrap_or(t_end);
        let delta = level - prev_level;
        if delta.abs() < 1e-12 {
            continue;
        }
        let idx: Vec<usize> = (0..tr.t.len())
            .filter(|&k| tr.t[k] >= t0 && tr.t[k] < t1)
            .collect();
        if idx.is_empty() {
            continue;
        }
        let f: Vec<f64> = idx.iter().map(|&k| along(&tr.f_true[k])).collect();
        let rel = |x: f64| (x - prev_level) / delta;
        let t10 = idx
            .iter()
            .zip(&f)
            .find(|(_, &x)| rel(x) >= 0.1)
            .map(|(&k, _)| tr.t[k]);
        let t90 = idx
            .iter()
            .zip(&f)
            .find(|(_, &x)| rel(x) >= 0.9)
            .map(|(&k, _)| tr.t[k]);
        rise = rise.max(match (t10, t90) {
            (Some(a), Some(b)) => b - a,
            _ => f64::INFINITY,
        });
        let peak = f.iter().map(|&x| rel(x)).fold(f64::NEG_INFINITY, f64::max);
        over = over.max(((peak - 1.0) * 100.0).max(0.0));
        let tail = (t1 - 0.1 * (t1 - t0), t1);
        let (mut se, mut ns) = (0.0, 0);
        for (&k, &x) in idx.iter().zip(&f) {
            if tr.t[k] >= tail.0 {
                se += (x - level).abs();
                ns += 1;
            }
        }
        let mean = if ns > 0 { se / ns as f64 } else { f64::NAN };
        steady = steady.max(mean);
        steady_pct = steady_pct.max(100.0 * mean / delta.abs());
        prev_level = level;
    }
    let t_first = steps[0][0];
    let (mut sf, mut nf, mut sp) = (0.0, 0, 0.0);
    for k in 0..tr.t.len() {
        // position error along the motion-controlled directions: remove the normal component
        let d: Vec<f64> = (0..3)
            .map(|i| tr.tool_pos[k][i] - tr.path_ref[k][i])
            .collect();
        let dn = d[0] * nrm[0] + d[1] * nrm[1] + d[2] * nrm[2];
        let tang2 = d.iter().map(|x| x * x).sum::<f64>() - dn * dn;
        sp += tang2.max(0.0);
        if tr.t[k] >= t_first {
            sf += (along(&tr.f_true[k]) - along(&fref[k])).powi(2);
            nf += 1;
        }
    }
    Some(HybridMetrics {
        force_rmse_n: (sf / nf.max(1) as f64).sqrt(),
        overshoot_pct: over,
        rise_time_s: rise,
        steady_error_n: steady,
        steady_error_pct: steady_pct,
        position_rmse_m: (sp / tr.t.len().max(1) as f64).sqrt(),
    })
}

fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// The summary of interfaces.md, plus a few extras (relative errors, energy drift).
pub fn summary(
    tr: &Trace,
    duration: f64,
    hybrid_steps: Option<&[[f64; 2]]>,
    contact_window: Option<[f64; 2]>,
) -> Value {
    let np = tr.param_names.len();
    let last = tr.t.len().saturating_sub(1);
    let params: Vec<Value> = (0..np)
        .map(|j| {
            json!({
                "name": tr.param_names[j],
                "true": num(tr.param_true[j]),
                "initial": num(tr.param_initial[j]),
                "final": num(tr.theta[last * np + j]),
            })
        })
        .collect();
    let mut out = json!({
        "scenario": tr.name,
        "duration_s": duration,
        "dt_s": tr.dt,
        "wall_time_s": tr.wall_time_s,
        "params": params,
        "param_settle_time_s": settle_time(tr).map(num).unwrap_or(Value::Null),
        "joints": tr.joints,
    });
    let window = tr.force_window.or(contact_window);
    if let Some(w) = window {
        let m = force_metrics(tr, w);
        out["force"] = json!({
            "rmse_n": num(m.rmse_n),
            "max_err_n": num(m.max_err_n),
            "window_s": [w[0], w[1]],
            "tau_ext_rmse_nm": num(m.tau_ext_rmse_nm),
            "excluded_fraction": m.excluded_fraction,
            "relative_rmse": num(m.rmse_n / m.rms_force_n),
            "tau_ext_relative_rmse": num(m.tau_ext_rmse_nm / m.tau_ext_rms_nm),
        });
    }
    if let Some(steps) = hybrid_steps {
        if let Some(h) = hybrid_metrics(tr, steps) {
            out["hybrid"] = json!({
                "force_rmse_n": num(h.force_rmse_n),
                "overshoot_pct": num(h.overshoot_pct),
                "rise_time_s": num(h.rise_time_s),
                "steady_error_n": num(h.steady_error_n),
                "steady_error_pct": num(h.steady_error_pct),
                "position_rmse_m": num(h.position_rmse_m),
            });
        }
    }
    if let Some(c) = super::collision::summary(tr) {
        out["collision"] = c;
    }
    if !tr.energy.is_empty() {
        out["energy_j"] = json!({"first": tr.energy[0], "last": tr.energy[tr.energy.len() - 1]});
    }
    out
}

/// `log.csv`: the measured signals in the joint-log format.
pub fn write_log(tr: &Trace, path: &Path) -> Result<(), ScenarioError> {
    let n = tr.joints.len();
    let mut s = String::with_capacity(tr.t.len() * n * 3 * 22);
    let mut fields = vec!["t".to_string()];
    for p in ["q", "dq", "tau"] {
        for j in &tr.joints {
            fields.push(format!("{p}.{j}"));
        }
    }
    s.push_str(&csv_record(&fields));
    for k in 0..tr.t.len() {
        let _ = write!(s, "{}", RoundTrip(tr.t[k]));
        for v in [&tr.q_meas, &tr.dq_meas, &tr.tau] {
            for j in 0..n {
                let _ = write!(s, ",{}", RoundTrip(v[k * n + j]));
            }
        }
        s.push('\n');
    }
    write(path, &s)
}

/// `timeseries.csv`: truth and estimates side by side.
pub fn write_timeseries(tr: &Trace, path: &Path) -> Result<(), ScenarioError> {
    let n = tr.joints.len();
    let np = tr.param_names.len();
    let mut s = String::with_capacity(tr.t.len() * (8 * n + 12 + np) * 22);
    let mut fields = vec!["t".to_string()];
    for j in &tr.joints {
        for p in [
            "q",
            "q_ref",
            "tau",
            "tau_d_hat",
            "tau_d_model",
            "tau_ext_true",
            "tau_ext_hat",
        ] {
            fields.push(format!("{p}.{j}"));
        }
    }
    for p in ["f_true", "f_hat"] {
        for a in ["x", "y", "z"] {
            fields.push(format!("{p}.{a}"));
        }
    }
    if tr.f_ref.is_some() {
        fields.extend(["f_ref.x", "f_ref.y", "f_ref.z"].map(String::from));
    }
    for p in &tr.param_names {
        fields.push(format!("param.{p}"));
    }
    fields.extend(["sigma_min", "contact", "learning"].map(String::from));
    // the plant's truth of where the force acts (empty fields when none acts)
    fields.extend(
        [
            "contact_true_link",
            "contact_true.x",
            "contact_true.y",
            "contact_true.z",
            "contact_true_fx",
            "contact_true_fy",
            "contact_true_fz",
        ]
        .map(String::from),
    );
    // the estimator's collision pipeline, run in the loop (obstacles or a reaction)
    let pipeline = !tr.collision.is_empty();
    if pipeline {
        fields.extend(["collision", "contact_link"].map(String::from));
    }
    s.push_str(&csv_record(&fields));
    for k in 0..tr.t.len() {
        let _ = write!(s, "{}", RoundTrip(tr.t[k]));
        for j in 0..n {
            for v in [
                &tr.q,
                &tr.q_ref,
                &tr.tau,
                &tr.tau_d_hat,
                &tr.tau_d_model,
                &tr.tau_ext_true,
                &tr.tau_ext_hat,
            ] {
                let _ = write!(s, ",{}", RoundTrip(v[k * n + j]));
            }
        }
        for v in [&tr.f_true[k], &tr.f_hat[k]] {
            for a in v {
                let _ = write!(s, ",{}", RoundTrip(*a));
            }
        }
        if let Some(fr) = &tr.f_ref {
            for a in fr[k] {
                let _ = write!(s, ",{}", RoundTrip(a));
            }
        }
        for j in 0..np {
            let _ = write!(s, ",{}", RoundTrip(tr.theta[k * np + j]));
        }
        let _ = write!(
            s,
            ",{},{},{}",
            RoundTrip(tr.sigma_min[k]),
            tr.contact[k] as u8,
            tr.learning[k] as u8
        );
        match tr.contact_true.get(k).copied().flatten() {
            Some(c) => {
                let _ = write!(s, ",{}", csv_field(&tr.frame_names[c.frame]));
                for v in c.point.iter().chain(&c.force) {
                    let _ = write!(s, ",{}", RoundTrip(*v));
                }
            }
            None => s.push_str(",,,,,,,"),
        }
        if pipeline {
            let _ = write!(s, ",{},", tr.collision[k]);
            if let (true, Some(b)) = (tr.collision[k] > 0, tr.contact_body[k]) {
                s.push_str(&csv_field(&tr.body_names[b]));
            }
        }
        s.push('\n');
    }
    write(path, &s)
}

/// `estimator.toml`: the `[estimator]` table that makes `estimate` reproduce the run.
pub fn write_estimator_toml(
    tr: &Trace,
    urdf: &str,
    locks: &std::collections::BTreeMap<String, f64>,
    path: &Path,
) -> Result<(), ScenarioError> {
    #[derive(serde::Serialize)]
    struct File<'a> {
        estimator: &'a crate::observer::EstimatorConfig,
    }
    let body = toml::to_string(&File {
        estimator: &tr.estimator_config,
    })
    .map_err(|e| werr(path, e))?;
    let text = format!(
        "# Estimator settings of scenario '{}': `sensorless estimate --urdf {}{} --log log.csv --config estimator.toml`\n# (run in this folder) reproduces this run's tau_ext_hat and f_hat.\n{body}",
        tr.name,
        urdf,
        locks
            .iter()
            .map(|(k, v)| format!(" --lock {k}={v}"))
            .collect::<String>()
    );
    write(path, &text)
}

fn col(tr: &Trace, v: &[f64], n: usize, j: usize) -> Vec<f64> {
    (0..tr.t.len()).map(|k| v[k * n + j]).collect()
}

/// The paper's figures for this run: Fig. 6 (parameters), Fig. 7 (DOB vs observer estimator),
/// Fig. 8 (force), Fig. 9 (force response), as applicable. Returns the files written.
pub fn write_plots(tr: &Trace, dir: &Path) -> Result<Vec<String>, ScenarioError> {
    let n = tr.joints.len();
    let np = tr.param_names.len();
    let mut files = Vec::new();
    let perr = |p: &Path, e: crate::plot::PlotError| werr(p, e);
    if np > 0 {
        let truths: Vec<Vec<f64>> = (0..np)
            .map(|j| vec![tr.param_true[j]; tr.t.len()])
            .collect();
        let ests: Vec<Vec<f64>> = (0..np).map(|j| col(tr, &tr.theta, np, j)).collect();
        let mut series = Vec::new();
        for j in 0..np {
            series.push(Series {
                label: format!("{} true", tr.param_names[j]),
                x: &tr.t,
                y: &truths[j],
                style: LineStyle::Wide,
                color_index: j,
            });
            series.push(Series {
                label: format!("{} estimate", tr.param_names[j]),
                x: &tr.t,
                y: &ests[j],
                style: LineStyle::Solid,
                color_index: j,
            });
        }
        let p = dir.join("fig6_parameters.svg");
        plot_panels(
            &p,
            "Fig. 6: parameter estimation of the observer estimator",
            "time t [s]",
            &[Panel {
                title: "adapted parameters".into(),
                y_label: parameter_axis_label(&tr.param_names),
                series,
            }],
        )
        .map_err(|e| perr(&p, e))?;
        files.push(p.display().to_string());
        files.push(png_path(&p).display().to_string());
    }
    {
        let dob: Vec<Vec<f64>> = (0..n).map(|j| col(tr, &tr.tau_d_hat, n, j)).collect();
        let mdl: Vec<Vec<f64>> = (0..n).map(|j| col(tr, &tr.tau_d_model, n, j)).collect();
        let panels: Vec<Panel> = (0..n)
            .map(|j| Panel {
                title: joint_title(&tr.joints[j]),
                y_label: "torque [N m]".into(),
                series: vec![
                    Series {
                        label: "DOB output τ̂_d".into(),
                        x: &tr.t,
                        y: &dob[j],
                        style: LineStyle::Dotted,
                        color_index: 0,
                    },
                    Series {
                        label: "observer estimator τ̂_d,model".into(),
                        x: &tr.t,
                        y: &mdl[j],
                        style: LineStyle::Solid,
                        color_index: 1,
                    },
                ],
            })
            .collect();
        let p = dir.join("fig7_observer.svg");
        plot_panels(
            &p,
            "Fig. 7: outputs of the disturbance observer and the observer estimator",
            "time t [s]",
            &panels,
        )
        .map_err(|e| perr(&p, e))?;
        files.push(p.display().to_string());
        files.push(png_path(&p).display().to_string());
    }
    let has_force = tr.f_true.iter().any(|f| f.iter().any(|v| *v != 0.0));
    if has_force {
        let axes: Vec<usize> = (0..3)
            .filter(|&a| {
                tr.f_true.iter().any(|f| f[a] != 0.0) || tr.f_hat.iter().any(|f| f[a].abs() > 1e-3)
            })
            .collect();
        let ft: Vec<Vec<f64>> = (0..3)
            .map(|a| tr.f_true.iter().map(|f| f[a]).collect())
            .collect();
        let fh: Vec<Vec<f64>> = (0..3)
            .map(|a| tr.f_hat.iter().map(|f| f[a]).collect())
            .collect();
        let names = ["x", "y", "z"];
        let panels: Vec<Panel> = axes
            .iter()
            .map(|&a| Panel {
                title: format!("force along world {}", names[a]),
                y_label: format!("f_{} [N]", names[a]),
                series: vec![
                    Series {
                        label: "true force".into(),
                        x: &tr.t,
                        y: &ft[a],
                        style: LineStyle::Wide,
                        color_index: 0,
                    },
                    Series {
                        label: "estimated force".into(),
                        x: &tr.t,
                        y: &fh[a],
                        style: LineStyle::Solid,
                        color_index: 1,
                    },
                ],
            })
            .collect();
        let p = dir.join("fig8_force.svg");
        plot_figure(
            &p,
            "Fig. 8: force estimation by the force estimator (on the robot, world axes)",
            "time t [s]",
            &panels,
            &FigureOptions {
                x_range: force_window(tr),
                ..FigureOptions::default()
            },
        )
        .map_err(|e| perr(&p, e))?;
        files.push(p.display().to_string());
        files.push(png_path(&p).display().to_string());
    }
    if let (Some(fr), Some(nrm)) = (&tr.f_ref, tr.normal) {
        let along = |v: &[f64; 3]| v[0] * nrm[0] + v[1] * nrm[1] + v[2] * nrm[2];
        let r: Vec<f64> = fr.iter().map(along).collect();
        let f: Vec<f64> = tr.f_true.iter().map(along).collect();
        let fh: Vec<f64> = tr.f_hat.iter().map(along).collect();
        let p = dir.join("fig9_force_response.svg");
        plot_panels(
            &p,
            "Fig. 9: force response of the hybrid controller, without a force sensor",
            "time t [s]",
            &[Panel {
                title: "contact force along the wall normal".into(),
                y_label: "force [N]".into(),
                series: vec![
                    Series {
                        label: "desired force".into(),
                        x: &tr.t,
                        y: &r,
                        style: LineStyle::Dotted,
                        color_index: 0,
                    },
                    Series {
                        label: "actual force".into(),
                        x: &tr.t,
                        y: &f,
                        style: LineStyle::Wide,
                        color_index: 1,
                    },
                    Series {
                        label: "estimated force (fed back)".into(),
                        x: &tr.t,
                        y: &fh,
                        style: LineStyle::Dashed,
                        color_index: 2,
                    },
                ],
            }],
        )
        .map_err(|e| perr(&p, e))?;
        files.push(p.display().to_string());
        files.push(png_path(&p).display().to_string());
    }
    Ok(files)
}

/// A panel title for joint `name`: the name itself when it already says "joint" (`joint1`,
/// `panda_joint1`), else `joint <name>`.
fn joint_title(name: &str) -> String {
    if name.to_lowercase().contains("joint") {
        name.to_string()
    } else {
        format!("joint {name}")
    }
}

/// The y label of Fig. 6 from the adapted parameters' names: their quantities and units.
fn parameter_axis_label(names: &[String]) -> String {
    let unit = |n: &str| match n.rsplit('.').next().unwrap_or("") {
        "mass" => ("mass", "kg"),
        "fv" => ("viscous friction", "N m s/rad"),
        "fc" => ("Coulomb friction", "N m"),
        "armature" => ("armature", "kg m²"),
        "mx" | "my" | "mz" => ("first moment", "kg m"),
        "ixx" | "ixy" | "iyy" | "ixz" | "iyz" | "izz" => ("inertia", "kg m²"),
        _ => ("base parameter", "SI"),
    };
    let mut kinds: Vec<(&str, &str)> = Vec::new();
    for n in names {
        let k = unit(n);
        if !kinds.contains(&k) {
            kinds.push(k);
        }
    }
    match kinds.as_slice() {
        [(q, u)] => format!("{q} [{u}]"),
        _ => format!(
            "value [{}]",
            kinds.iter().map(|(_, u)| *u).collect::<Vec<_>>().join("; ")
        ),
    }
}

/// The x window of Fig. 8: while the external force acts (the paper's 6–12 s on `paper-force`),
/// so that the learning transient before it does not set the y range; `None` when the force
/// lasts the whole run.
fn force_window(tr: &Trace) -> Option<(f64, f64)> {
    let on = |k: usize| tr.f_true[k].iter().any(|v| *v != 0.0);
    let first = (0..tr.t.len()).find(|&k| on(k))?;
    let last = (0..tr.t.len()).rev().find(|&k| on(k))?;
    let (t0, t1) = (*tr.t.first()?, *tr.t.last()?);
    let (a, b) = (tr.t[first], tr.t[last]);
    (b > a && (a > t0 || b < t1)).then_some((a, b))
}
