//! Argument conversion: the one place that turns Python objects into the core's arrays.
//!
//! Anything array-like with a numeric dtype (bool, int, uint, float) is accepted and converted to
//! C-contiguous float64 once; other dtypes are a `TypeError`, wrong shapes a `ValueError`, and both
//! messages name the argument and say what came instead.

use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyAny;

static NUMPY: PyOnceLock<Py<PyModule>> = PyOnceLock::new();

fn numpy_module(py: Python<'_>) -> PyResult<&Bound<'_, PyModule>> {
    NUMPY
        .get_or_try_init(py, || py.import("numpy").map(Bound::unbind))
        .map(|m| m.bind(py))
}

/// `numpy.asarray(obj)` after checking that its dtype is numeric.
fn numeric_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    expected: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let np = numpy_module(obj.py())?;
    let array = np.call_method1("asarray", (obj,)).map_err(|err| {
        PyTypeError::new_err(format!(
            "{name} must be {expected}, could not convert it to an array: {err}"
        ))
    })?;
    let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
        let dtype = array.getattr("dtype")?.str()?.to_string();
        return Err(PyTypeError::new_err(format!(
            "{name} must be {expected} with a numeric dtype, got dtype {dtype}"
        )));
    }
    Ok(array)
}

fn shape_text(array: &Bound<'_, PyAny>) -> PyResult<String> {
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    Ok(match shape.as_slice() {
        [one] => format!("({one},)"),
        dims => format!(
            "({})",
            dims.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })
}

fn to_float64<'py>(array: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let np = numpy_module(array.py())?;
    let kwargs = pyo3::types::PyDict::new(array.py());
    kwargs.set_item("dtype", np.getattr("float64")?)?;
    np.call_method("ascontiguousarray", (array,), Some(&kwargs))
}

/// An `(N, columns)` float64 array (`columns = 3` for points).
pub(crate) fn array_n_by<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    columns: usize,
) -> PyResult<PyReadonlyArray2<'py, f64>> {
    if let Ok(array) = obj.cast::<PyArray2<f64>>() {
        if array.is_c_contiguous() && array.shape()[1] == columns {
            return Ok(array.readonly());
        }
    }
    let expected = format!("an array of shape (N, {columns})");
    let array = numeric_array(obj, name, &expected)?;
    let ndim: usize = array.getattr("ndim")?.extract()?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    // An empty list is a valid empty input.
    let empty_list = ndim == 1 && shape.first() == Some(&0);
    if !empty_list && (ndim != 2 || shape.get(1) != Some(&columns)) {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (N, {columns}), got {}",
            shape_text(&array)?
        )));
    }
    let array = to_float64(&array)?;
    let array = if empty_list {
        array.call_method1("reshape", ((0usize, columns),))?
    } else {
        array
    };
    Ok(array.cast_into::<PyArray2<f64>>()?.readonly())
}

/// An `(N, 3)` float64 array of points.
pub(crate) fn points_n3<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyReadonlyArray2<'py, f64>> {
    array_n_by(obj, name, 3)
}

/// A 1-D float64 array of any length.
pub(crate) fn array_1d<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyReadonlyArray1<'py, f64>> {
    if let Ok(array) = obj.cast::<PyArray1<f64>>() {
        if array.is_c_contiguous() {
            return Ok(array.readonly());
        }
    }
    let array = numeric_array(obj, name, "a 1-D array")?;
    let ndim: usize = array.getattr("ndim")?.extract()?;
    if ndim != 1 {
        return Err(PyValueError::new_err(format!(
            "{name} must be a 1-D array, got shape {}",
            shape_text(&array)?
        )));
    }
    Ok(to_float64(&array)?.cast_into::<PyArray1<f64>>()?.readonly())
}

/// A 3-vector (a point or a direction): anything of shape `(3,)`.
pub(crate) fn vector3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; 3]> {
    let array = numeric_array(obj, name, "a sequence of 3 numbers")?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    if shape != [3] {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (3,), got {}",
            shape_text(&array)?
        )));
    }
    let values: Vec<f64> = to_float64(&array)?.call_method0("tolist")?.extract()?;
    Ok([values[0], values[1], values[2]])
}

/// A finite float (also accepts numpy scalars and ints); `TypeError` for anything else.
pub(crate) fn scalar(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<f64> {
    if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{name} must be a number, got a bool"
        )));
    }
    obj.call_method0("__float__")
        .and_then(|f| f.extract::<f64>())
        .map_err(|_| {
            let type_name = obj
                .get_type()
                .name()
                .map_or_else(|_| "?".to_string(), |n| n.to_string());
            PyTypeError::new_err(format!("{name} must be a number, got {type_name}"))
        })
}
