//! Helpers of the `fiblet` binary's integration tests.
#![allow(dead_code)] // each test file uses its own subset
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the built `fiblet` binary with `args`.
pub fn fiblet(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fiblet"))
        .args(args)
        .output()
        .unwrap()
}

/// An empty folder of this process for the test `name`.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fiblet-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
