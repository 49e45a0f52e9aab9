//! The crate's error type: every failure names the step or the file (and
//! the field) it is about, like `psg4d-data`'s errors.

use std::path::{Path, PathBuf};

/// Everything that can go wrong in `psg4d-model`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A tensor operation failed; `what` is the step ("forward", "loss",
    /// or the file whose tensors were being read or written).
    #[error("{what}: {source}")]
    Tensor {
        what: String,
        #[source]
        source: candle_core::Error,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A JSON file, or one field of it (`field`, e.g. "model"), does not
    /// parse as expected.
    #[error("{}{}: {source}", .path.display(), .field.as_deref().map(|f| format!(": {f}")).unwrap_or_default())]
    Json {
        path: PathBuf,
        field: Option<String>,
        #[source]
        source: serde_json::Error,
    },
    /// A file holds something else than expected; `message` says what was
    /// expected and what was found.
    #[error("{}: {message}", .path.display())]
    Invalid { path: PathBuf, message: String },
    /// A model and the data (or another model) it is used with do not fit
    /// together, e.g. different category counts.
    #[error("{0}")]
    Mismatch(String),
    /// An argument cannot be used (an empty point cloud, a voxel size that
    /// is not positive); the message says what was expected.
    #[error("{0}")]
    Input(String),
    /// Training produced a non-finite loss.
    #[error("epoch {epoch}, {at}: the loss is {loss}; lower the learning rate")]
    Diverged { epoch: usize, at: String, loss: f32 },
    /// Reading a dataset or a video failed.
    #[error(transparent)]
    Data(#[from] psg4d_data::DataError),
    /// Reading or writing a scene graph failed.
    #[error(transparent)]
    Core(#[from] psg4d_core::SchemaError),
    /// An output folder could not be claimed.
    #[error(transparent)]
    Output(#[from] psg4d_core::io::OutputError),
    /// Scoring failed.
    #[error(transparent)]
    Eval(#[from] psg4d_eval::EvalError),
    /// A 3D computation on depth failed (`at`: video and frame).
    #[error("{at}: {source}")]
    Geometry {
        at: String,
        #[source]
        source: psg4d_geometry::CloudError,
    },
}

/// Results of this crate.
pub type Result<T> = std::result::Result<T, ModelError>;

impl ModelError {
    /// A closure for `map_err` on a candle result: the error of step `what`.
    pub fn tensor(what: impl Into<String>) -> impl FnOnce(candle_core::Error) -> ModelError {
        let what = what.into();
        move |source| ModelError::Tensor { what, source }
    }

    /// A closure for `map_err` on an I/O result about `path`.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ModelError + '_ {
        move |source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A closure for `map_err` on a JSON result about `path` (and `field`).
    pub fn json<'a>(
        path: &'a Path,
        field: Option<&'a str>,
    ) -> impl FnOnce(serde_json::Error) -> ModelError + 'a {
        move |source| ModelError::Json {
            path: path.to_path_buf(),
            field: field.map(str::to_string),
            source,
        }
    }

    /// A file that holds something other than expected.
    pub fn invalid(path: &Path, message: impl Into<String>) -> ModelError {
        ModelError::Invalid {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// Reads and parses a JSON file (bounded by `psg4d_core::io::max_json_bytes`).
pub(crate) fn read_json(path: &Path) -> Result<serde_json::Value> {
    let bytes = psg4d_core::io::read_limited(path, psg4d_core::io::max_json_bytes())
        .map_err(ModelError::io(path))?;
    serde_json::from_slice(&bytes).map_err(ModelError::json(path, None))
}

/// Field `field` of a parsed JSON file as a `T` (`T`'s default when absent).
pub(crate) fn field<T: serde::de::DeserializeOwned + Default>(
    path: &Path,
    v: &serde_json::Value,
    field: &str,
) -> Result<T> {
    match v.get(field) {
        Some(x) => serde_json::from_value(x.clone()).map_err(ModelError::json(path, Some(field))),
        None => Ok(T::default()),
    }
}

impl From<psg4d_kernels::sparse::SparseError> for ModelError {
    fn from(e: psg4d_kernels::sparse::SparseError) -> Self {
        ModelError::Input(e.0)
    }
}
