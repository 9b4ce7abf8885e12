//! `fiblet bench render` (placeholder until its owner lands it; see docs/TEAM.md).

use crate::cli_error::CliError;

#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::usage("`fiblet bench render` is not built yet"))
}
