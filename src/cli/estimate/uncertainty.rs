//! `tau_ext_sd.<joint>` in `estimate`: the residual model of a `--fit` file, and the calibration
//! check reported on stderr (issue 14).

use super::EstimateArgs;
use crate::cli::CliError;
use crate::io::joint_log::Sample;
use crate::model::Model;
use crate::observer::identify::FitFile;
use crate::observer::uncertainty::{CutoffLevel, TauExtSd};
use crate::observer::{Estimator, EstimatorConfig};

/// The `tau_ext_sd.<joint>` columns: present when the `--fit` file carries the residual model
/// ([`crate::observer::uncertainty`]). The model's error level at rest also tells the
/// bandwidth chooser what it must not read as a fast force ([`Estimator::set_model_error`]),
/// and its free-motion error per cutoff what each cutoff costs ([`Estimator::set_free_motion_error`]).
pub(super) fn fit_uncertainty(
    a: &EstimateArgs,
    est: &mut Estimator,
) -> Result<Option<TauExtSd>, CliError> {
    let Some(path) = &a.fit else {
        return Ok(None);
    };
    let fit = super::read_fit(path)?;
    let Some(model) = fit.tau_ext_sd else {
        return Ok(None);
    };
    model
        .check(&est.model().coord_names())
        .map_err(|e| CliError::Input(format!("--fit {path}: {e}")))?;
    est.set_model_error(&model.variance_at_rest);
    let (hz, error) = model.free_motion_error();
    est.set_free_motion_error(&hz, &error);
    Ok(Some(TauExtSd::new(model)))
}

/// The most cutoffs one pass of [`free_motion_levels`] serves: each holds τ̂_ext at every row
/// and joint (on a 30-joint tree over 60 000 rows, 14 MB), and with two threads three per pass
/// keep the calibration's memory near that of two single-cutoff runs (issue 17) while each
/// row's dynamics are evaluated 4 times instead of 12.
const CUTOFFS_PER_PASS: usize = 3;

/// The sd's table per cutoff for the fit `file` of `model` (`identify --json`): `estimate
/// --fit`'s own estimator, at each cutoff of the calibration grid forced, run over `samples`
/// (the fit's window) with the fit's delay ([`crate::observer::uncertainty::free_motion_level`]).
/// The cutoffs are split into contiguous groups of at most [`CUTOFFS_PER_PASS`], run in
/// parallel on rayon's pool, each group's estimators stepped together over the rows so that
/// they share each row's dynamics
/// ([`crate::observer::uncertainty::free_motion_levels_shared`]): the table is bit for bit the
/// one of one cutoff after the other, whatever the number of threads.
///
/// # Errors
/// The fit cannot be applied, or the estimator refuses a row (a message).
pub(crate) fn free_motion_levels(
    model: &Model,
    file: &FitFile,
    samples: &[Sample],
) -> Result<Vec<CutoffLevel>, String> {
    use rayon::prelude::*;
    let cutoffs: Vec<f64> = crate::observer::uncertainty::calibration_cutoffs().collect();
    let per_group = cutoffs
        .len()
        .div_ceil(rayon::current_num_threads().max(1))
        .clamp(1, CUTOFFS_PER_PASS);
    let n = model.dof();
    let speeds = crate::observer::uncertainty::free_motion_speeds(samples, file.delay_s, n);
    let build = |hz: f64| {
        let mut cfg = EstimatorConfig {
            cutoff_hz: Some(hz),
            ..EstimatorConfig::default()
        };
        let fitted = super::apply_fit_file(model.clone(), &mut cfg, file, "the fit", false)
            .map_err(|(CliError::Input(e) | CliError::Failure(e))| e)?;
        Estimator::new(&fitted, &cfg).map_err(|e| e.to_string())
    };
    let levels = cutoffs
        .par_chunks(per_group)
        .map(|group| {
            let bank = group
                .iter()
                .map(|&hz| build(hz))
                .collect::<Result<Vec<_>, String>>()?;
            crate::observer::uncertainty::free_motion_levels_shared(
                samples,
                file.delay_s,
                group,
                bank,
                &speeds,
            )
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok(levels.into_iter().flatten().flatten().collect())
}

/// Per joint: rows (from `--rms-from` on) whose |τ̂_ext| exceeds 3·`tau_ext_sd`, and the sd's
/// values (for its median), reported on stderr: the calibration check in free motion.
pub(super) struct ExceedCount {
    rows: usize,
    over: Vec<usize>,
    sds: Vec<Vec<f64>>,
}

impl ExceedCount {
    pub(super) fn new(n: usize) -> Self {
        Self {
            rows: 0,
            over: vec![0; n],
            sds: vec![Vec::new(); n],
        }
    }

    pub(super) fn add(&mut self, tau: &[f64], sd: &[f64]) {
        self.rows += 1;
        for j in 0..self.over.len() {
            self.over[j] += usize::from(tau[j].abs() > 3.0 * sd[j]);
            self.sds[j].push(sd[j]);
        }
    }

    pub(super) fn report(&mut self, t0: f64, joints: &[String]) {
        let parts: Vec<String> = (0..self.over.len())
            .map(|j| {
                let s = &mut self.sds[j];
                s.sort_by(|a, b| a.total_cmp(b));
                let median = s.get(s.len() / 2).copied().unwrap_or(f64::NAN);
                format!(
                    "{} {:.2} % (median sd {:.4})",
                    joints[j],
                    100.0 * self.over[j] as f64 / self.rows.max(1) as f64,
                    median
                )
            })
            .collect();
        note!(
            "estimate: over t >= {t0} ({} rows): |tau_ext| > 3 tau_ext_sd on {}",
            self.rows,
            parts.join(", ")
        );
    }
}
