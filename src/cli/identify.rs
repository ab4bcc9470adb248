//! `sensorless identify` (being written).

use super::{CliError, CliResult, ModelArgs};
use clap::Args;

/// Arguments of `identify`.
#[derive(Args, Debug)]
pub struct IdentifyArgs {
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Runs `identify`.
pub fn run(_a: &IdentifyArgs) -> CliResult {
    Err(CliError::Failure("identify: not implemented yet".into()))
}
