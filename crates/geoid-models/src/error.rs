//! One error type for the models crate. Errors about files name the file; errors about weights
//! name the tensor and both shapes, so a user can tell a wrong checkpoint from a corrupt one.

use std::path::{Path, PathBuf};

/// Errors of the models crate.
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
    /// A file (config, weights, noise) was read but its content is not what is needed.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong and, where possible, how to fix it.
        message: String,
    },
    /// A model could not be found where it was asked for.
    #[error("{0}")]
    NotFound(String),
    /// An invalid setting or inputs that do not fit together.
    #[error("{0}")]
    Input(String),
    /// libtorch refused an operation (device, memory, shapes).
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// An error of the core crate (image and prediction files).
    #[error(transparent)]
    Core(#[from] geoid_core::Error),
}

/// Result alias of the models crate.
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
}
