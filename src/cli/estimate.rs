//! `sensorless estimate` (being written).

use super::{CliError, CliResult, ModelArgs};
use clap::Args;

/// Arguments of `estimate`.
#[derive(Args, Debug)]
pub struct EstimateArgs {
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Runs `estimate`.
pub fn run(_a: &EstimateArgs) -> CliResult {
    Err(CliError::Failure("estimate: not implemented yet".into()))
}
