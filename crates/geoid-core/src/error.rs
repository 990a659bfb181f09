//! One error type for the core crate. Every variant that comes from a file names the file, so a
//! user can see which input to fix without a backtrace.

use std::path::{Path, PathBuf};

/// Errors of the core crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused to read or write a file.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// What the operating system said.
        // Not named `source`: the message above already says it, and as the error's source
        // it would be printed a second time in every chain (`error: FILE: X: X`).
        cause: std::io::Error,
    },
    /// A file was read but its content is not what this format requires.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong and, where possible, how to fix it.
        message: String,
    },
    /// Inputs that are each valid but do not fit together, or an invalid setting.
    #[error("{0}")]
    Input(String),
}

/// Result alias of the core crate.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            cause: source,
        }
    }

    /// A content error in `path`.
    pub fn format(path: &Path, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }

    /// An error about inputs that do not fit together.
    pub fn input(message: impl Into<String>) -> Self {
        Error::Input(message.into())
    }
}
