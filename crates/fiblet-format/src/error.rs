//! Errors and warnings, split by whose fault they are.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a file something went wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// A byte offset from the start of the file.
    Byte(u64),
    /// A streamline (0-based), with the byte offset where its record starts when known.
    Streamline { index: u64, byte: Option<u64> },
    /// A member of a container (a TRX zip entry or file in a TRX directory).
    Member(String),
    /// A line of a text file (1-based).
    Line(u64),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Byte(b) => write!(f, "byte {b}"),
            Location::Streamline {
                index,
                byte: Some(b),
            } => {
                write!(f, "streamline {index} (byte {b})")
            }
            Location::Streamline { index, byte: None } => write!(f, "streamline {index}"),
            Location::Member(m) => write!(f, "member {m}"),
            Location::Line(l) => write!(f, "line {l}"),
        }
    }
}

/// Everything that can go wrong reading or writing a tractogram.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    /// The operating system failed us (missing file, permissions, disk full).
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not a valid instance of its format.
    #[error("{}: {at}: {what}", path.display())]
    Format {
        path: PathBuf,
        at: Location,
        what: String,
    },
    /// A count or size in the file is beyond what the file can hold or what we accept.
    #[error("{}: {at}: {what}", path.display())]
    Limits {
        path: PathBuf,
        at: Location,
        what: String,
    },
    /// A valid file that uses a feature we do not read or write.
    #[error("{}: unsupported: {what}", path.display())]
    Unsupported { path: PathBuf, what: String },
    /// The caller asked for something impossible (e.g. a `.trk` without a spatial reference).
    #[error("{}: {what}", path.display())]
    Parameter { path: PathBuf, what: String },
}

impl FormatError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        FormatError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
    pub(crate) fn format(path: &Path, at: Location, what: impl Into<String>) -> Self {
        FormatError::Format {
            path: path.to_path_buf(),
            at,
            what: what.into(),
        }
    }
    pub(crate) fn limits(path: &Path, at: Location, what: impl Into<String>) -> Self {
        FormatError::Limits {
            path: path.to_path_buf(),
            at,
            what: what.into(),
        }
    }
    pub(crate) fn unsupported(path: &Path, what: impl Into<String>) -> Self {
        FormatError::Unsupported {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }
    pub(crate) fn parameter(path: &Path, what: impl Into<String>) -> Self {
        FormatError::Parameter {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }

    /// True when the input file is at fault (format, limits, unsupported), as opposed to the
    /// environment (I/O) or the caller (parameter). The CLI maps this to exit status 2.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            FormatError::Format { .. }
                | FormatError::Limits { .. }
                | FormatError::Unsupported { .. }
        )
    }
}

/// Something a reader tolerated or a writer could not keep; never silent.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Warning {
    pub path: PathBuf,
    pub message: String,
}

impl Warning {
    pub(crate) fn new(path: &Path, message: impl Into<String>) -> Self {
        Warning {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}
