//! `sensorless simulate` (being written).

use super::{CliError, CliResult, ModelArgs};
use clap::Args;

/// Arguments of `simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Runs `simulate`.
pub fn run(_a: &SimulateArgs) -> CliResult {
    Err(CliError::Failure("simulate: not implemented yet".into()))
}
