//! Error mapping and the one helper that releases the GIL around core calls.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use crate::NbvError as CoreError;

pyo3::create_exception!(
    applenbv,
    NbvError,
    PyValueError,
    "Raised for invalid arguments, exceeded limits and malformed files; a ValueError."
);

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("NbvError", m.py().get_type::<NbvError>())
}

impl From<CoreError> for PyErr {
    fn from(err: CoreError) -> Self {
        match err {
            CoreError::Io { .. } => PyOSError::new_err(err.to_string()),
            _ => NbvError::new_err(err.to_string()),
        }
    }
}

/// Runs `f` with the GIL released and maps its error, so no call site forgets either.
///
/// A panic inside `f` is a bug in the core; it is caught and raised as `RuntimeError` with a
/// request to report it, rather than as pyo3's `PanicException` (a `BaseException`).
pub(crate) fn detach<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> crate::Result<T> + Send,
{
    match py.detach(|| catch_unwind(AssertUnwindSafe(f))) {
        Ok(result) => result.map_err(PyErr::from),
        Err(panic) => Err(internal_error(panic.as_ref())),
    }
}

/// Runs `f` with the GIL held and maps a panic to `RuntimeError` (for quick calls that touch
/// Python objects).
pub(crate) fn guarded<T, F>(f: F) -> PyResult<T>
where
    F: FnOnce() -> crate::Result<T>,
{
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(result) => result.map_err(PyErr::from),
        Err(panic) => Err(internal_error(panic.as_ref())),
    }
}

fn internal_error(panic: &(dyn std::any::Any + Send)) -> PyErr {
    let what = panic
        .downcast_ref::<&str>()
        .map(ToString::to_string)
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_string());
    PyRuntimeError::new_err(format!(
        "internal error in applenbv's core (a bug, please report it): {what}"
    ))
}
