//! Error types of the core crate.

use std::path::PathBuf;

/// A malformed run-length encoding or an operation on mismatched masks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RleError {
    #[error("run lengths cover {found} pixels, expected {expected} for a {height}x{width} mask")]
    WrongTotal {
        height: u32,
        width: u32,
        expected: u64,
        found: u64,
    },
    #[error("invalid character {found:?} at offset {offset} (expected '0'..='o')")]
    BadChar { offset: usize, found: char },
    #[error("string ends inside a value at offset {offset}")]
    Truncated { offset: usize },
    #[error("value too large at offset {offset}")]
    Overflow { offset: usize },
    #[error("run {index} decodes to {value}, expected a length in 0..=4294967295")]
    NegativeRun { index: usize, value: i64 },
    #[error("bitmap holds {found} values, expected {height}x{width}")]
    BitmapSize {
        height: u32,
        width: u32,
        found: usize,
    },
    #[error("masks differ in size: {left:?} vs {right:?}")]
    SizeMismatch { left: [u32; 2], right: [u32; 2] },
}

/// Two masks of different kinds (pixels vs points) or sizes were compared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MaskError {
    #[error(transparent)]
    Rle(#[from] RleError),
    #[error("cannot compare a pixel mask with a point mask")]
    KindMismatch,
}

/// A failure to read or write a scene-graph file.
#[derive(Debug, thiserror::Error)]
pub enum SchemaError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: at {field}: {message}")]
    Parse {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("{path}: {count} problem(s):\n{list}")]
    Invalid {
        path: PathBuf,
        count: usize,
        list: String,
    },
}
