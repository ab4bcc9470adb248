//! `sensorless check URDF [--samples N] [--json]`: the model's identities ([`crate::check`]) on a
//! user's URDF, one line per check with its worst error and the state where it occurred; exit 1
//! when a check fails.

use super::{emit, CliError, CliResult, ModelArgs};
use crate::check::{check_model, CheckOptions, CheckResult};
use clap::Args;
use std::fmt::Write as _;

/// Arguments of `check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    /// The URDF file to check.
    pub urdf: String,
    /// Random states per check (within the joint limits).
    #[arg(long, default_value_t = 20)]
    pub samples: usize,
    /// Seed of the random states.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the results as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub model: ModelArgs,
}

fn vector(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.4}")).collect();
    format!("[{}]", parts.join(", "))
}

fn line(r: &CheckResult) -> String {
    let mut s = format!(
        "{} {:<30} worst {:.2e} (tolerance {:.0e})  {}",
        if r.passed { "PASS" } else { "FAIL" },
        r.name,
        r.worst_error,
        r.tolerance,
        r.description
    );
    if !r.detail.is_empty() {
        let _ = write!(s, "; {}", r.detail);
    }
    if let Some(st) = &r.state {
        let _ = write!(
            s,
            "; at q = {}, dq = {}, ddq = {}",
            vector(&st.q),
            vector(&st.dq),
            vector(&st.ddq)
        );
    }
    s.push('\n');
    s
}

/// Runs `check`.
pub fn run(a: &CheckArgs) -> CliResult {
    if a.samples == 0 {
        return Err(CliError::Input(
            "--samples 0: expected at least 1 state".to_string(),
        ));
    }
    let model = a.model.load(&a.urdf)?;
    let opts = CheckOptions {
        samples: a.samples,
        seed: a.seed,
    };
    let results = check_model(&model, &opts);
    let failed: Vec<&str> = results
        .iter()
        .filter(|r| !r.passed)
        .map(|r| r.name)
        .collect();
    if a.json {
        super::print_json(&serde_json::json!({
            "urdf": a.urdf,
            "robot": model.name,
            "dof": model.dof(),
            "samples": a.samples,
            "passed": failed.is_empty(),
            "checks": results,
        }))?;
    } else {
        let mut s = format!(
            "check {} ({}, {} joints): {} random states per check\n",
            a.urdf,
            model.name,
            model.dof(),
            a.samples
        );
        for r in &results {
            s.push_str(&line(r));
        }
        emit(&s);
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(CliError::Failure(format!(
            "{}: {} of {} checks failed: {}",
            a.urdf,
            failed.len(),
            results.len(),
            failed.join(", ")
        )))
    }
}
