//! `sensorless bench` (being written).

use super::{CliError, CliResult, ModelArgs};
use clap::Args;

/// Arguments of `bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Runs `bench`.
pub fn run(_a: &BenchArgs) -> CliResult {
    Err(CliError::Failure("bench: not implemented yet".into()))
}
