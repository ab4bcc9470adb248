//! `estimate --log DIR/ --out OUTDIR/`: a folder of logs in parallel (issue 17).

use super::{run, EstimateArgs};
use crate::cli::{CliError, CliResult};
use std::path::Path;

/// `--log DIR/ --out OUTDIR/`: every `*.csv` of `DIR` (sorted by name) through [`run`] with
/// `--out OUTDIR/<stem>.csv` and the other flags as given, the logs in parallel on rayon's pool
/// (`RAYON_NUM_THREADS` sets its size). Each output is the one a run on that log alone writes.
/// A log that fails is named on stderr while the others finish; then the exit is an error.
pub(super) fn run_folder(a: &EstimateArgs) -> CliResult {
    use rayon::prelude::*;
    let dir = Path::new(&a.log);
    let Some(out_dir) = a.out.as_deref().map(Path::new) else {
        return Err(CliError::Input(format!(
            "--log {}: a folder of logs needs --out OUTDIR/ (one output per log)",
            a.log
        )));
    };
    if a.plot.is_some() || a.rms_from.is_some() {
        return Err(CliError::Input(format!(
            "--log {}: --plot and --rms-from take one log, not a folder",
            a.log
        )));
    }
    let entries = std::fs::read_dir(dir)
        .map_err(|e| CliError::Input(format!("--log {}: cannot read the folder: {e}", a.log)))?;
    let mut logs: Vec<std::path::PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv")))
        .collect();
    logs.sort();
    if logs.is_empty() {
        return Err(CliError::Input(format!(
            "--log {}: no *.csv log in the folder",
            a.log
        )));
    }
    if out_dir.exists() && !out_dir.is_dir() {
        return Err(CliError::Input(format!(
            "--out {}: with a folder of logs, --out is a folder",
            out_dir.display()
        )));
    }
    if out_dir.is_dir() && crate::io::atomic::same_file(out_dir, dir) {
        return Err(CliError::Input(format!(
            "--out {}: is the folder of the logs: the outputs would replace them",
            out_dir.display()
        )));
    }
    std::fs::create_dir_all(out_dir).map_err(|e| {
        CliError::Failure(format!("--out {}: cannot create: {e}", out_dir.display()))
    })?;
    let runs: Vec<EstimateArgs> = logs
        .iter()
        .map(|log| {
            let stem = log.file_stem().unwrap_or_default();
            let mut one = a.clone();
            one.log = log.display().to_string();
            one.out = Some(
                out_dir
                    .join(stem)
                    .with_extension("csv")
                    .display()
                    .to_string(),
            );
            one
        })
        .collect();
    let results: Vec<CliResult> = runs.par_iter().map(run).collect();
    let failed: Vec<&str> = runs
        .iter()
        .zip(&results)
        .filter_map(|(one, r)| {
            let e = r.as_ref().err()?;
            let text = match e {
                CliError::Input(t) | CliError::Failure(t) => t,
            };
            note!("estimate: {}: failed: {text}", one.log);
            Some(one.log.as_str())
        })
        .collect();
    if failed.is_empty() {
        return Ok(());
    }
    let any_failure = results
        .iter()
        .any(|r| matches!(r, Err(CliError::Failure(_))));
    let text = format!(
        "{} of {} logs failed: {} (the others were written to {})",
        failed.len(),
        runs.len(),
        failed.join(", "),
        out_dir.display()
    );
    Err(if any_failure {
        CliError::Failure(text)
    } else {
        CliError::Input(text)
    })
}
