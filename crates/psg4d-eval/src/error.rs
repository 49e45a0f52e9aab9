//! The crate's error type.

/// A structural problem that stops an evaluation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("video {video}: {message}")]
    Video { video: String, message: String },
    #[error("{0}")]
    Merge(String),
}
