//! `psg4d` for Python: the extension module `psg4d._psg4d` behind the
//! Python package in `python/psg4d/`.
//!
//! - `psg4d.mask`: pycocotools' `mask` API (same signatures, same bytes and
//!   numbers), on the run lengths (`mask.rs`, over the `maskApi.c` port
//!   `psg4d_core::rle::coco`);
//! - `psg4d.eval`: the evaluation engine that `psg4d eval` runs, returning
//!   its JSON report as Python objects (`eval.rs`);
//! - `psg4d.Dataset` / `psg4d.Video`: every supported layout, frames as numpy
//!   arrays (`data.rs`);
//! - `psg4d.simulate`: the library call behind `psg4d simulate` (`sim.rs`).
//!
//! Errors keep the Rust message and become `psg4d.Psg4dValueError`
//! (a `ValueError`) or `psg4d.Psg4dOSError` (an `OSError`), both
//! subclasses of `psg4d.Psg4dError`.

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

mod data;
mod eval;
mod mask;
mod sim;

static VALUE_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static OS_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();

/// A `psg4d.Psg4dValueError` with `msg`: bad contents or options.
pub(crate) fn value_error(msg: impl Into<String>) -> PyErr {
    raise(&VALUE_ERROR, "Psg4dValueError", msg.into())
}

/// A `psg4d.Psg4dOSError` with `msg`: a file that could not be read or written.
pub(crate) fn os_error(msg: impl Into<String>) -> PyErr {
    raise(&OS_ERROR, "Psg4dOSError", msg.into())
}

fn raise(cell: &PyOnceLock<Py<PyType>>, name: &str, msg: String) -> PyErr {
    Python::attach(|py| match cell.import(py, "psg4d._errors", name) {
        Ok(ty) => PyErr::from_type(ty.clone(), (msg,)),
        // The package's own module is missing (the extension imported on
        // its own): fall back to the built-in class.
        Err(_) if name == "Psg4dOSError" => pyo3::exceptions::PyOSError::new_err(msg),
        Err(_) => pyo3::exceptions::PyValueError::new_err(msg),
    })
}

/// The Python exception for a data-crate error, with its message.
pub(crate) fn data_error(e: psg4d_data::DataError) -> PyErr {
    use psg4d_data::DataError;
    match &e {
        DataError::Io { .. } | DataError::Output(_) => os_error(e.to_string()),
        DataError::Schema(psg4d_core::SchemaError::Io { .. }) => os_error(e.to_string()),
        _ => value_error(e.to_string()),
    }
}

#[pymodule]
fn _psg4d(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    mask::register(m)?;
    eval::register(m)?;
    data::register(m)?;
    sim::register(m)?;
    Ok(())
}
