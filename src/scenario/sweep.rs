//! Error against bandwidth: replays a run's measured log through the estimator at a range of
//! cutoffs and both filter orders, and measures τ̂_ext against the truth (issue #6: the
//! observers' filter is the noise/bandwidth knob).

use super::metrics::Windowed;
use super::run::{RunInfo, Tick};
use super::ScenarioError;
use crate::model::Model;
use crate::observer::Estimator;
use crate::plot::{plot_figure, FigureOptions, LineStyle, Panel, Series};
use std::fmt::Write as _;
use std::path::Path;

/// Cutoffs swept (Hz).
pub const CUTOFFS_HZ: [f64; 12] = [
    2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 14.0, 20.0, 28.0, 40.0, 56.0, 80.0,
];

/// One point of the sweep.
#[derive(Debug, Clone, Copy)]
pub struct SweepPoint {
    /// Cutoff (Hz).
    pub cutoff_hz: f64,
    /// Filter order.
    pub order: u32,
    /// RMS of τ̂_ext − τ_ext over RMS of τ_ext, over `window`.
    pub relative_error: f64,
}

/// The sweep, run alongside the scenario: one estimator per cutoff and order replays the
/// measured log tick by tick, and the squared errors of τ̂_ext against the truth are summed over
/// the force profiles' window, else the span where the true force acts, else the whole run.
#[derive(Debug)]
pub struct SweepRun {
    runs: Vec<(f64, u32, Estimator)>,
    name: String,
    /// Each run's τ̂_ext at the current tick (`n` per run).
    tau_ext: Vec<f64>,
    /// `(Σ (τ̂_ext − τ_ext)², Σ τ_ext²)` per run, over the window.
    sums: Windowed<Vec<(f64, f64)>>,
    /// The same over `[0, duration]`, when the window is the force's span (which may not come).
    whole: Option<Windowed<Vec<(f64, f64)>>>,
}

impl SweepRun {
    /// The estimators of [`CUTOFFS_HZ`] × both orders, from the run's estimator settings on
    /// `model` (the nominal one).
    ///
    /// # Errors
    /// An estimator setting that does not work.
    pub fn new(info: &RunInfo, model: &Model, duration: f64) -> Result<Self, ScenarioError> {
        let mut runs = Vec::new();
        for order in [1u32, 2] {
            for &hz in &CUTOFFS_HZ {
                let mut cfg = info.estimator_config.clone();
                cfg.cutoff_hz = Some(hz);
                cfg.filter_order = Some(order);
                let est = Estimator::new(model, &cfg).map_err(|e| ScenarioError::Invalid {
                    path: info.name.clone(),
                    field: "estimator".into(),
                    reason: e.to_string(),
                })?;
                runs.push((hz, order, est));
            }
        }
        let zero = vec![(0.0, 0.0); runs.len()];
        Ok(Self {
            name: info.name.clone(),
            tau_ext: vec![0.0; runs.len() * info.joints.len()],
            sums: Windowed::new(info.force_window, zero.clone()),
            whole: info
                .force_window
                .is_none()
                .then(|| Windowed::new(Some([0.0, duration]), zero)),
            runs,
        })
    }

    /// Replays one tick; `on`: the true force acts at it.
    ///
    /// # Errors
    /// The estimator refusing the tick.
    pub fn add(&mut self, k: &Tick, on: bool) -> Result<(), ScenarioError> {
        let n = k.tau_ext_true.len();
        for (i, (_, _, est)) in self.runs.iter_mut().enumerate() {
            let e = est
                .step(k.t, k.q_meas, Some(k.dq_meas), k.tau)
                .map_err(|e| ScenarioError::Invalid {
                    path: self.name.clone(),
                    field: "log".into(),
                    reason: e.to_string(),
                })?;
            self.tau_ext[i * n..(i + 1) * n].copy_from_slice(e.tau_ext.as_slice());
        }
        let tau_ext = &self.tau_ext;
        let add = |s: &mut Vec<(f64, f64)>| {
            for (i, sum) in s.iter_mut().enumerate() {
                for (hat, tru) in tau_ext[i * n..(i + 1) * n].iter().zip(k.tau_ext_true) {
                    sum.0 += (hat - tru).powi(2);
                    sum.1 += tru.powi(2);
                }
            }
        };
        self.sums.push(k.t, on, add);
        if let Some(w) = self.whole.as_mut() {
            w.push(k.t, on, add);
        }
        Ok(())
    }

    /// The points, at the end of the run.
    pub fn points(&self) -> Vec<SweepPoint> {
        let sums = match (&self.whole, self.sums.started()) {
            (Some(w), false) => w.value(),
            _ => self.sums.value(),
        };
        self.runs
            .iter()
            .zip(sums)
            .map(|((hz, order, _), (se, st))| SweepPoint {
                cutoff_hz: *hz,
                order: *order,
                relative_error: (se / st.max(1e-300)).sqrt(),
            })
            .collect()
    }
}

/// Writes `cutoff_sweep.csv` and `cutoff_sweep.svg` into `dir`.
///
/// # Errors
/// A file that cannot be written.
pub fn write_sweep(points: &[SweepPoint], name: &str, dir: &Path) -> Result<(), ScenarioError> {
    let mut csv = String::from("cutoff_hz,filter_order,tau_ext_relative_rmse\n");
    for p in points {
        let _ = writeln!(csv, "{},{},{}", p.cutoff_hz, p.order, p.relative_error);
    }
    let path = dir.join("cutoff_sweep.csv");
    crate::io::atomic::write(&path, csv.as_bytes()).map_err(|e| ScenarioError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let xs: Vec<Vec<f64>> = [1, 2]
        .iter()
        .map(|o| {
            points
                .iter()
                .filter(|p| p.order == *o)
                .map(|p| p.cutoff_hz)
                .collect()
        })
        .collect();
    let ys: Vec<Vec<f64>> = [1, 2]
        .iter()
        .map(|o| {
            points
                .iter()
                .filter(|p| p.order == *o)
                .map(|p| 100.0 * p.relative_error)
                .collect()
        })
        .collect();
    let series = vec![
        Series {
            label: "first-order Q".into(),
            x: &xs[0],
            y: &ys[0],
            style: LineStyle::Solid,
            color_index: 0,
        },
        Series {
            label: "second-order binomial Q".into(),
            x: &xs[1],
            y: &ys[1],
            style: LineStyle::Solid,
            color_index: 1,
        },
    ];
    let path = dir.join("cutoff_sweep.svg");
    plot_figure(
        &path,
        &format!("{name}: external-torque error against the observers' cutoff"),
        "cutoff [Hz] (log scale)",
        &[Panel {
            title: "relative RMS error of tau_ext".into(),
            y_label: "error [%]".into(),
            series,
        }],
        &FigureOptions {
            x_log: true,
            ..FigureOptions::default()
        },
    )
    .map_err(|e| ScenarioError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}
