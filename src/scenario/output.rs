//! What a run writes (interfaces.md, `simulate`): `log.csv`, `estimator.toml`, `timeseries.csv`,
//! `summary.json` with the metrics defined there, and the paper's figures as SVG.
//!
//! The run streams: [`Outputs`] is the run's [`Recorder`], writing each tick's rows into
//! temporary files in the output folder as it is made (renamed into place once the run
//! succeeded, as every output is), computing the metrics as running sums ([`RunStats`], in [`super::metrics`]) and
//! keeping for the figures a copy decimated to at most
//! [`MAX_PLOT_SAMPLES`](super::metrics::MAX_PLOT_SAMPLES) ticks. Memory does not
//! grow with the run's duration.

use super::metrics::RunStats;
use super::run::{Recorder, RunInfo, Tick};
use super::ScenarioError;
use crate::io::atomic::AtomicFile;
use crate::io::joint_log::{csv_field, csv_record, RoundTrip};
use crate::plot::{plot_figure, plot_panels, png_path, FigureOptions, LineStyle, Panel, Series};
use serde_json::{json, Value};
use std::io::Write as _;
use std::path::Path;

fn werr(path: &Path, e: impl std::fmt::Display) -> ScenarioError {
    ScenarioError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

pub(crate) fn write(path: &Path, text: &str) -> Result<(), ScenarioError> {
    crate::io::atomic::write(path, text.as_bytes()).map_err(|e| werr(path, e))
}

/// The streaming outputs of a run: `log.csv` and `timeseries.csv` written row by row into
/// temporary files in the output folder, and the [`RunStats`]. Dropped without
/// [`Outputs::commit`] (a failed run), the temporary files are removed.
#[allow(missing_debug_implementations)] // holds open files and estimators: nothing to show
pub struct Outputs {
    log: AtomicFile,
    timeseries: AtomicFile,
    line: String,
    /// CSV-quoted frame and body names (quoted once: the rows allocate nothing).
    frames: Vec<String>,
    bodies: Vec<String>,
    pipeline: bool,
    has_f_ref: bool,
    duration: f64,
    stats: RunStats,
}

impl Outputs {
    /// Starts `log.csv` and `timeseries.csv` in `dir` (which must exist); `duration`: the
    /// scenario's.
    ///
    /// # Errors
    /// A temporary file that cannot be created.
    pub fn create(dir: &Path, duration: f64, stats: RunStats) -> Result<Self, ScenarioError> {
        let open = |name: &str| {
            let p = dir.join(name);
            AtomicFile::create(&p).map_err(|e| werr(&p, e))
        };
        Ok(Self {
            log: open("log.csv")?,
            timeseries: open("timeseries.csv")?,
            line: String::with_capacity(1 << 12),
            frames: Vec::new(),
            bodies: Vec::new(),
            pipeline: false,
            has_f_ref: false,
            duration,
            stats,
        })
    }

    /// Renames the files into place; returns the run's stats.
    ///
    /// # Errors
    /// A file whose last bytes or rename fail.
    pub fn commit(self) -> Result<RunStats, ScenarioError> {
        let (lp, tp) = (
            self.log.path().to_string(),
            self.timeseries.path().to_string(),
        );
        self.log.commit().map_err(|e| werr(Path::new(&lp), e))?;
        self.timeseries
            .commit()
            .map_err(|e| werr(Path::new(&tp), e))?;
        Ok(self.stats)
    }

    fn put(file: &mut AtomicFile, text: &str) -> Result<(), ScenarioError> {
        file.write_all(text.as_bytes())
            .map_err(|e| werr(Path::new(file.path()), e))
    }

    /// The header of `log.csv`: the measured signals in the joint-log format.
    fn log_header(info: &RunInfo) -> String {
        let mut fields = vec!["t".to_string()];
        for p in ["q", "dq", "tau"] {
            for j in &info.joints {
                fields.push(format!("{p}.{j}"));
            }
        }
        csv_record(&fields)
    }

    /// The header of `timeseries.csv`: truth and estimates side by side.
    fn timeseries_header(info: &RunInfo) -> String {
        let mut fields = vec!["t".to_string()];
        for j in &info.joints {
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
        if info.normal.is_some() {
            fields.extend(["f_ref.x", "f_ref.y", "f_ref.z"].map(String::from));
        }
        for p in &info.param_names {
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
        // the estimator's collision pipeline, run in the loop (obstacles, a reaction, forces on a link)
        if info.has_pipeline {
            fields.extend(["collision", "contact_link"].map(String::from));
        }
        csv_record(&fields)
    }
}

impl Recorder for Outputs {
    fn start(&mut self, info: &RunInfo) -> Result<(), ScenarioError> {
        self.frames = info.frame_names.iter().map(|f| csv_field(f)).collect();
        self.bodies = info.body_names.iter().map(|b| csv_field(b)).collect();
        self.pipeline = info.has_pipeline;
        self.has_f_ref = info.normal.is_some();
        Self::put(&mut self.log, &Self::log_header(info))?;
        Self::put(&mut self.timeseries, &Self::timeseries_header(info))?;
        self.stats.start(info, self.duration)
    }

    fn record(&mut self, k: &Tick) -> Result<(), ScenarioError> {
        let s = &mut self.line;
        s.clear();
        RoundTrip(k.t).push_to(s);
        for v in [k.q_meas, k.dq_meas, k.tau] {
            for x in v {
                s.push(',');
                RoundTrip(*x).push_to(s);
            }
        }
        s.push('\n');
        Self::put(&mut self.log, s)?;
        s.clear();
        RoundTrip(k.t).push_to(s);
        for j in 0..k.q.len() {
            for v in [
                k.q,
                k.q_ref,
                k.tau,
                k.tau_d_hat,
                k.tau_d_model,
                k.tau_ext_true,
                k.tau_ext_hat,
            ] {
                s.push(',');
                RoundTrip(v[j]).push_to(s);
            }
        }
        for v in [&k.f_true, &k.f_hat] {
            for a in v {
                s.push(',');
                RoundTrip(*a).push_to(s);
            }
        }
        if self.has_f_ref {
            for a in k.f_ref.unwrap_or_default() {
                s.push(',');
                RoundTrip(a).push_to(s);
            }
        }
        for x in k.theta {
            s.push(',');
            RoundTrip(*x).push_to(s);
        }
        s.push(',');
        RoundTrip(k.sigma_min).push_to(s);
        s.push_str(if k.contact { ",1" } else { ",0" });
        s.push_str(if k.learning { ",1" } else { ",0" });
        match k.contact_true {
            Some(c) => {
                s.push(',');
                s.push_str(&self.frames[c.frame]);
                for v in c.point.iter().chain(&c.force) {
                    s.push(',');
                    RoundTrip(*v).push_to(s);
                }
            }
            None => s.push_str(",,,,,,,"),
        }
        if self.pipeline {
            let (level, body) = k.collision.unwrap_or_default();
            let _ = std::fmt::Write::write_fmt(s, format_args!(",{level},"));
            if let (true, Some(b)) = (level > 0, body) {
                s.push_str(&self.bodies[b]);
            }
        }
        s.push('\n');
        Self::put(&mut self.timeseries, s)?;
        self.stats.add(k)
    }
}

fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// The summary of interfaces.md, plus a few extras (relative errors, energy drift).
pub fn summary(info: &RunInfo, st: &RunStats, duration: f64) -> Value {
    let np = info.param_names.len();
    let params: Vec<Value> = (0..np)
        .map(|j| {
            json!({
                "name": info.param_names[j],
                "true": num(info.param_true[j]),
                "initial": num(info.param_initial[j]),
                "final": num(st.theta_last[j]),
            })
        })
        .collect();
    let mut out = json!({
        "scenario": info.name,
        "duration_s": duration,
        "dt_s": info.dt,
        "wall_time_s": info.wall_time_s,
        "params": params,
        "param_settle_time_s": st.settle_time().map(num).unwrap_or(Value::Null),
        "joints": info.joints,
    });
    if let Some(m) = st.force_metrics(info) {
        let w = m.window;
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
    if let Some(h) = st.hybrid_metrics() {
        out["hybrid"] = json!({
            "force_rmse_n": num(h.force_rmse_n),
            "overshoot_pct": num(h.overshoot_pct),
            "rise_time_s": num(h.rise_time_s),
            "steady_error_n": num(h.steady_error_n),
            "steady_error_pct": num(h.steady_error_pct),
            "position_rmse_m": num(h.position_rmse_m),
        });
    }
    if let Some(c) = st.collision.as_ref().and_then(|c| c.summary(info)) {
        out["collision"] = c;
    }
    if let Some([first, last]) = st.energy {
        out["energy_j"] = json!({"first": first, "last": last});
    }
    out
}

/// `estimator.toml`: the `[estimator]` table that makes `estimate` reproduce the run.
pub fn write_estimator_toml(
    info: &RunInfo,
    urdf: &str,
    locks: &std::collections::BTreeMap<String, f64>,
    path: &Path,
) -> Result<(), ScenarioError> {
    #[derive(serde::Serialize)]
    struct File<'a> {
        estimator: &'a crate::observer::EstimatorConfig,
    }
    let body = toml::to_string(&File {
        estimator: &info.estimator_config,
    })
    .map_err(|e| werr(path, e))?;
    let text = format!(
        "# Estimator settings of scenario '{}': `sensorless estimate --urdf {}{} --log log.csv --config estimator.toml`\n# (run in this folder) reproduces this run's tau_ext_hat and f_hat.\n{body}",
        info.name,
        urdf,
        locks
            .iter()
            .map(|(k, v)| format!(" --lock {k}={v}"))
            .collect::<String>()
    );
    write(path, &text)
}

/// The paper's figures for this run: Fig. 6 (parameters), Fig. 7 (DOB vs observer estimator),
/// Fig. 8 (force), Fig. 9 (force response), as applicable, and with the in-loop collision
/// pipeline `contact_arm.svg` (the arm from its collision geometry in two orthogonal views, the
/// true and estimated contact points with their force arrows). Returns the files written.
pub fn write_plots(
    info: &RunInfo,
    st: &RunStats,
    dir: &Path,
) -> Result<Vec<String>, ScenarioError> {
    let pc = &st.plot;
    let n = info.joints.len();
    let np = info.param_names.len();
    let mut files = Vec::new();
    let perr = |p: &Path, e: crate::plot::PlotError| werr(p, e);
    if np > 0 {
        let truths: Vec<Vec<f64>> = (0..np)
            .map(|j| vec![info.param_true[j]; pc.t.len()])
            .collect();
        let ests: Vec<Vec<f64>> = (0..np).map(|j| pc.col(&pc.theta, np, j)).collect();
        let mut series = Vec::new();
        for j in 0..np {
            series.push(Series {
                label: format!("{} true", info.param_names[j]),
                x: &pc.t,
                y: &truths[j],
                style: LineStyle::Wide,
                color_index: j,
            });
            series.push(Series {
                label: format!("{} estimate", info.param_names[j]),
                x: &pc.t,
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
                y_label: parameter_axis_label(&info.param_names),
                series,
            }],
        )
        .map_err(|e| perr(&p, e))?;
        files.push(p.display().to_string());
        files.push(png_path(&p).display().to_string());
    }
    {
        let dob: Vec<Vec<f64>> = (0..n).map(|j| pc.col(&pc.tau_d_hat, n, j)).collect();
        let mdl: Vec<Vec<f64>> = (0..n).map(|j| pc.col(&pc.tau_d_model, n, j)).collect();
        let panels: Vec<Panel> = (0..n)
            .map(|j| Panel {
                title: joint_title(&info.joints[j]),
                y_label: "torque [N m]".into(),
                series: vec![
                    Series {
                        label: "DOB output τ̂_d".into(),
                        x: &pc.t,
                        y: &dob[j],
                        style: LineStyle::Dotted,
                        color_index: 0,
                    },
                    Series {
                        label: "observer estimator τ̂_d,model".into(),
                        x: &pc.t,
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
    if st.force_span.is_some() {
        let axes: Vec<usize> = (0..3).filter(|&a| st.axis_used[a]).collect();
        let ft: Vec<Vec<f64>> = (0..3)
            .map(|a| pc.f_true.iter().map(|f| f[a]).collect())
            .collect();
        let fh: Vec<Vec<f64>> = (0..3)
            .map(|a| pc.f_hat.iter().map(|f| f[a]).collect())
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
                        x: &pc.t,
                        y: &ft[a],
                        style: LineStyle::Wide,
                        color_index: 0,
                    },
                    Series {
                        label: "estimated force".into(),
                        x: &pc.t,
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
                x_range: st.figure_force_window(),
                ..FigureOptions::default()
            },
        )
        .map_err(|e| perr(&p, e))?;
        files.push(p.display().to_string());
        files.push(png_path(&p).display().to_string());
    }
    if let Some(nrm) = info.normal {
        let fr = &pc.f_ref;
        let along = |v: &[f64; 3]| v[0] * nrm[0] + v[1] * nrm[1] + v[2] * nrm[2];
        let r: Vec<f64> = fr.iter().map(along).collect();
        let f: Vec<f64> = pc.f_true.iter().map(along).collect();
        let fh: Vec<f64> = pc.f_hat.iter().map(along).collect();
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
                        x: &pc.t,
                        y: &r,
                        style: LineStyle::Dotted,
                        color_index: 0,
                    },
                    Series {
                        label: "actual force".into(),
                        x: &pc.t,
                        y: &f,
                        style: LineStyle::Wide,
                        color_index: 1,
                    },
                    Series {
                        label: "estimated force (fed back)".into(),
                        x: &pc.t,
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
    if let (Some(episodes), Some((model, surfaces))) = (&st.episodes, &info.arm) {
        // the in-loop pipeline's estimates (it never saw the truth) beside the plant's truth at
        // the same ticks
        let mut episodes = episodes.clone();
        episodes.close();
        if let Some(q) = episodes.pose() {
            let p = dir.join("contact_arm.svg");
            crate::plot_contact::arm_figure(
                &p,
                "true (hollow) and estimated (filled) contacts, 100 ms into each detection",
                &crate::plot_contact::link_points(model, surfaces, q),
                episodes.drawn(),
            )
            .map_err(|e| perr(&p, e))?;
            files.push(p.display().to_string());
        }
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
