//! A command's outputs: every path checked before work starts, every file written through
//! fiblet-format's one output helper (a temporary file beside the target, mode `0666 & !umask`),
//! committed together once the whole command has succeeded, and removed on an error or on
//! SIGINT / SIGTERM / SIGHUP (exit status 128 + the signal, saying so).

use std::path::Path;

use fiblet_format::output::{self, OutputFile};

use crate::cli_error::CliError;

/// Called once at start: outputs wait for [`finish`], and a signal removes them.
pub fn start() {
    output::defer_commits();
    install_signal_cleanup();
}

/// Commits every output when the command succeeded, removes them all when it did not.
pub fn finish(result: Result<(), CliError>) -> Result<(), CliError> {
    let result = match result {
        Ok(()) => output::commit_deferred().map_err(CliError::environment),
        Err(e) => {
            let _ = output::remove_all();
            Err(e)
        }
    };
    // messages name standard input, not its scratch copy
    let result = result.map_err(|e| {
        let code = e.exit_code();
        let text = crate::stdio::describe(e.to_string());
        match code {
            1 => CliError::usage(text),
            2 => CliError::bad_input(anyhow::anyhow!("{text}")),
            _ => CliError::environment(anyhow::anyhow!("{text}")),
        }
    });
    crate::stdio::remove_scratch();
    result
}

fn install_signal_cleanup() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
        return;
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            // held until exit: no new output file can start
            let (removed, _held) = output::remove_all();
            crate::stdio::remove_scratch();
            let name = match sig {
                SIGINT => "SIGINT",
                SIGTERM => "SIGTERM",
                _ => "SIGHUP",
            };
            eprintln!(
                "\nfiblet: interrupted by {name}: no output written ({removed} unfinished \
                 temporary file{} removed)",
                if removed == 1 { "" } else { "s" }
            );
            std::process::exit(128 + sig);
        }
    });
}

/// Checks, before any work, that every output of a command can be written (`-`, standard
/// output, only as the main output of a command that streams it): not an existing
/// file without `-f`, not a folder, not one of the inputs, in a folder that exists and that
/// we may create files in (a temporary file is made there and removed).
pub fn check(outputs: &[(&str, &Path)], inputs: &[&Path], force: bool) -> Result<(), CliError> {
    for (i, &(role, path)) in outputs.iter().enumerate() {
        if crate::stdio::is_std(path) {
            // standard output: the main output of a command that can stream it
            if role != "output" {
                return Err(CliError::usage(format!(
                    "{role} -: standard output is not supported here; give a file name"
                )));
            }
            continue;
        }
        if outputs[..i].iter().any(|(_, p)| *p == path) {
            return Err(CliError::usage(format!(
                "{role} {}: the same path is given for two outputs",
                path.display()
            )));
        }
        if path.is_dir() {
            return Err(CliError::usage(format!(
                "{role} {} is a folder; give a file name",
                path.display()
            )));
        }
        if path.exists() {
            let same_as_input = inputs.iter().any(|input| {
                matches!((input.canonicalize(), path.canonicalize()), (Ok(a), Ok(b)) if a == b)
            });
            if same_as_input {
                return Err(CliError::usage(format!(
                    "{role} {} is an input; the input is never overwritten",
                    path.display()
                )));
            }
            if !force {
                return Err(CliError::usage(format!(
                    "{role} {} exists; pass -f to overwrite it",
                    path.display()
                )));
            }
        }
        let dir = path
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if !dir.is_dir() {
            return Err(CliError::environment(anyhow::anyhow!(
                "{role} {}: folder {} does not exist",
                path.display(),
                dir.display()
            )));
        }
        match OutputFile::create(path) {
            Ok(probe) => drop(probe),
            Err(fiblet_format::FormatError::Io { source, .. }) => {
                return Err(CliError::environment(anyhow::anyhow!(
                    "{role} {}: cannot create a file in {}: {source}",
                    path.display(),
                    dir.display()
                )))
            }
            Err(e) => return Err(CliError::environment(e)),
        }
    }
    Ok(())
}

/// Writes a whole output from memory (committed with the command's other outputs).
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    output::write_bytes(path, bytes).map_err(CliError::environment)
}
