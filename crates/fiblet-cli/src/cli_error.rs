//! How a failed command maps to an exit status.

use std::fmt;

/// A command's failure, classified by whose fault it is, which decides the exit status.
#[derive(Debug)]
pub enum CliError {
    /// Bad flags or arguments, or an output that exists without `-f` (exit 1).
    Usage(String),
    /// An input file that cannot be read as what it claims to be (exit 2).
    BadInput(anyhow::Error),
    /// Anything else: no GPU, disk full, I/O errors on outputs (exit 3).
    Environment(anyhow::Error),
}

impl CliError {
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Usage(_) => 1,
            CliError::BadInput(_) => 2,
            CliError::Environment(_) => 3,
        }
    }

    pub fn usage(msg: impl Into<String>) -> Self {
        CliError::Usage(msg.into())
    }

    pub fn bad_input(err: impl Into<anyhow::Error>) -> Self {
        CliError::BadInput(err.into())
    }

    pub fn environment(err: impl Into<anyhow::Error>) -> Self {
        CliError::Environment(err.into())
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::Usage(msg) => write!(f, "{msg}"),
            // the whole context chain on one line, "reading a.tck: byte 120: ...", each cause
            // once: an error whose message already holds its source's (an I/O error naming
            // the file) does not repeat the OS text
            CliError::BadInput(err) | CliError::Environment(err) => {
                let mut text = String::new();
                for cause in err.chain() {
                    let c = cause.to_string();
                    if text.contains(&c) {
                        continue;
                    }
                    if !text.is_empty() {
                        text.push_str(": ");
                    }
                    text.push_str(&c);
                }
                write!(f, "{text}")
            }
        }
    }
}
