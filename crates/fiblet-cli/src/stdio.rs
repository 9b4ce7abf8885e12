//! `-` as a path: standard input for a `.tck` input, standard output for a `.tck` or PNG
//! output (the formats that can be streamed; the others need to seek or to be a zip, and `-`
//! gets a "not supported" message there).
//!
//! Standard input is copied to a scratch `.tck` in the temporary folder, read like a file
//! (messages call it "standard input"), and removed when the command ends. Standard output is
//! fiblet-format's output helper's target `-`: the finished file is copied there once the
//! whole command has succeeded, so that a failing command writes nothing there either.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::cli_error::CliError;

struct Scratch {
    /// Scratch files to remove when the command ends.
    files: Vec<PathBuf>,
}

static SCRATCH: Mutex<Scratch> = Mutex::new(Scratch { files: Vec::new() });

fn scratch() -> std::sync::MutexGuard<'static, Scratch> {
    SCRATCH.lock().unwrap_or_else(|e| e.into_inner())
}

/// Whether `path` is `-`.
pub fn is_std(path: &Path) -> bool {
    path.as_os_str() == "-"
}

fn scratch_path(what: &str) -> PathBuf {
    let mut s = scratch();
    let p = std::env::temp_dir().join(format!(
        ".fiblet-{what}-{}-{}.tck",
        std::process::id(),
        s.files.len()
    ));
    s.files.push(p.clone());
    p
}

/// An input path: `-` becomes a scratch copy of standard input, which must be a `.tck`.
pub fn input(path: &mut PathBuf) -> Result<(), CliError> {
    if !is_std(path) {
        return Ok(());
    }
    let copy = scratch_path("stdin");
    let mut stdin = std::io::stdin().lock();
    let mut head = [0u8; 13];
    let mut got = 0;
    while got < head.len() {
        let n = stdin
            .read(&mut head[got..])
            .map_err(|e| CliError::bad_input(anyhow::anyhow!("standard input: {e}")))?;
        if n == 0 {
            break;
        }
        got += n;
    }
    if &head[..got] != b"mrtrix tracks" {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "standard input: not a .tck (no `mrtrix tracks` line); only .tck can be read from \
             standard input, other formats need a file"
        )));
    }
    let mut f = std::fs::File::create(&copy)
        .map_err(|e| CliError::environment(anyhow::anyhow!("{}: {e}", copy.display())))?;
    f.write_all(&head[..got])
        .and_then(|_| std::io::copy(&mut stdin, &mut f).map(|_| ()))
        .map_err(|e| {
            CliError::environment(anyhow::anyhow!(
                "copying standard input to {}: {e}",
                copy.display()
            ))
        })?;
    *path = copy;
    Ok(())
}

/// `message` with each scratch copy of standard input named as such.
pub fn describe(message: String) -> String {
    let s = scratch();
    let mut m = message;
    for f in &s.files {
        m = m.replace(&f.display().to_string(), "standard input");
    }
    m
}

/// Removes every scratch file (at the end of the command, or on a signal).
pub fn remove_scratch() {
    let files = std::mem::take(&mut scratch().files);
    for f in files {
        let _ = std::fs::remove_file(f);
    }
}
