//! Errors of the Rust crates as Python exceptions: the caller's or the file's fault is a
//! `ValueError`, the operating system's an `OSError` (its errno subclass, e.g.
//! `FileNotFoundError`, with `filename` set). Every message names the file and, for a
//! malformed file, the byte or streamline.

use fiblet_codec::CodecError;
use fiblet_format::FormatError;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::PyErr;
use std::path::Path;

/// A reader's or writer's error.
pub fn format_error(e: FormatError) -> PyErr {
    match &e {
        FormatError::Io { path, source } => {
            let msg = e.to_string();
            match source.raw_os_error() {
                // OSError(errno, strerror, filename) picks the subclass (FileNotFoundError, ...)
                Some(errno) => {
                    PyOSError::new_err((errno, msg, path.to_string_lossy().into_owned()))
                }
                None => PyOSError::new_err(msg),
            }
        }
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// A codec error about `what` (a file name, or a description of arrays).
pub fn codec_error(what: &Path, e: CodecError) -> PyErr {
    PyValueError::new_err(format!("{}: {e}", what.display()))
}

/// Bad arguments.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}
