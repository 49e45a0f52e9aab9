//! Errors of the data crate: each names the file and what was expected.

use std::path::{Path, PathBuf};

/// A dataset file that could not be read or did not hold what was expected.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error(transparent)]
    Schema(#[from] psg4d_core::SchemaError),
    /// An output folder that cannot be claimed (locked, or a link out of it).
    #[error(transparent)]
    Output(#[from] psg4d_core::io::OutputError),
    /// A simulation option or internal step that failed.
    #[error("{0}")]
    Sim(String),
}

impl DataError {
    /// An error about the contents of `path`.
    pub fn invalid(path: &Path, message: impl Into<String>) -> Self {
        DataError::Invalid {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }

    /// An I/O error while touching `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        DataError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = DataError> = std::result::Result<T, E>;
