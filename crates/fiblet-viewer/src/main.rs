//! The `fiblet` command line: MRtrix-style `fiblet VERB IN OUT` over the fiblets libraries.
//!
//! Exit status: 0 success, 1 usage error (bad flags, refused overwrite), 2 bad input (a file
//! that cannot be read as what it claims to be), 3 environment failure (no GPU, I/O error on
//! output).

mod cli_error;

use clap::{Parser, Subcommand};
use cli_error::CliError;

#[derive(Parser)]
#[command(name = "fiblet", version, about = "Read, convert, compress and render massive tractograms")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {}
}

fn main() {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) => {
            let code = if err.use_stderr() { 1 } else { 0 };
            let _ = err.print();
            std::process::exit(code);
        }
    };
    if let Err(err) = run(cli) {
        eprintln!("fiblet: {err}");
        std::process::exit(err.exit_code());
    }
}
