//! `fiblet info` (placeholder until its owner lands it; see docs/TEAM.md).

use crate::cli_error::CliError;

#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::usage("`fiblet info` is not built yet"))
}
