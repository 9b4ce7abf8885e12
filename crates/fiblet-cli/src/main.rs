//! The `fiblet` command line: MRtrix-style `fiblet VERB IN OUT` over the fiblets libraries.
//!
//! Exit status: 0 success, 1 usage error (bad flags, refused overwrite), 2 bad input (a file
//! that cannot be read as what it claims to be), 3 environment failure (no GPU, I/O error on
//! output). Outputs are written all together once the command has succeeded, none on an error;
//! on SIGINT, SIGTERM or SIGHUP the unfinished ones are removed and the status is 128 + the
//! signal.

mod args_check;
mod cli_error;
mod cmd_bench_codec;
mod cmd_bench_encode;
mod cmd_bench_render;
mod cmd_bench_shade;
mod cmd_bench_view;
mod cmd_compare;
mod cmd_convert;
mod cmd_convert_fiblet;
mod cmd_extract;
mod cmd_info;
mod cmd_pick;
mod cmd_render;
mod cmd_synth;
mod cmd_view;
mod look;
mod outputs;
mod progress;
mod stdio;

use clap::{Parser, Subcommand};
use cli_error::CliError;

#[derive(Parser)]
#[command(
    name = "fiblet",
    version,
    about = "Read, convert, compress and render massive tractograms"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Describe a tractogram: format, counts, bounding box, step, angles, header.
    Info(cmd_info::Args),
    /// Convert between tck, trk, vtk, trx and fiblet (format chosen by extension).
    Convert(cmd_convert::Args),
    /// Point error between two tractograms of the same topology.
    Compare(cmd_compare::Args),
    /// Make a synthetic brain-like tractogram.
    Synth(cmd_synth::Args),
    /// Render a tractogram headless to a PNG.
    Render(Box<cmd_render::Args>),
    /// The fiber under a pixel of a render: index, length, properties, nearest point.
    Pick(Box<cmd_pick::Args>),
    /// Write the fibers chosen by ids, criteria or cuts to any format.
    Extract(cmd_extract::Args),
    /// The desktop viewer on tractogram files (a headless turntable PNG where no display is).
    View(Box<cmd_view::Args>),
    /// The desktop viewer on the built-in synthetic tractogram.
    Demo(Box<cmd_view::Args>),
    /// Benchmarks (not tests): codec run time against error, GPU frame times.
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Bytes per point, error and throughput of every codec mode and setting.
    Codec(cmd_bench_codec::Args),
    /// Encode throughput of the CPU encoder and of the GPU's code search, per codec mode.
    Encode(cmd_bench_encode::Args),
    /// The paper's rotating-camera protocol: GPU time per frame and culling counters.
    Render(Box<cmd_bench_render::Args>),
    /// GPU time of each shading effect, a restrictive criterion and a cut over the orbit.
    Shade(cmd_bench_shade::Args),
    /// The viewer's window frame (offscreen, egui included) against bench render's frame.
    View(cmd_bench_view::Args),
}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Info(args) => cmd_info::run(args),
        Command::Convert(args) => cmd_convert::run(args),
        Command::Compare(args) => cmd_compare::run(args),
        Command::Synth(args) => cmd_synth::run(args),
        Command::Render(args) => cmd_render::run(*args),
        Command::Pick(args) => cmd_pick::run(*args),
        Command::Extract(args) => cmd_extract::run(args),
        Command::View(args) => cmd_view::run(*args),
        Command::Demo(args) => cmd_view::demo(*args),
        Command::Bench(BenchCommand::Codec(args)) => cmd_bench_codec::run(args),
        Command::Bench(BenchCommand::Encode(args)) => cmd_bench_encode::run(args),
        Command::Bench(BenchCommand::Render(args)) => cmd_bench_render::run(*args),
        Command::Bench(BenchCommand::Shade(args)) => cmd_bench_shade::run(args),
        Command::Bench(BenchCommand::View(args)) => cmd_bench_view::run(args),
    }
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
    outputs::start();
    if let Err(err) = outputs::finish(run(cli)) {
        eprintln!("fiblet: {err}");
        std::process::exit(err.exit_code());
    }
}
