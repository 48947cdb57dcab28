//! Bindings of [`crate::sphere_fit`]: `fit_spheres`, `Sphere`, `sphere_labels`.

use nalgebra::Point3;
use numpy::{IntoPyArray, PyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyAny, PyBool};

use super::arrays;
use super::errors;
use crate::sphere_fit::{self as core, FitParams};

/// One fitted sphere (immutable).
#[pyclass(frozen, module = "applenbv", name = "Sphere")]
pub(crate) struct PySphere {
    inner: core::Sphere,
}

#[pymethods]
impl PySphere {
    /// Centre as a `(3,)` float64 array.
    #[getter]
    fn center<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let c = self.inner.center;
        vec![c.x, c.y, c.z].into_pyarray(py)
    }

    /// Radius in metres.
    #[getter]
    fn radius(&self) -> f64 {
        self.inner.radius
    }

    /// Sorted int64 indices of the inliers into the fitted points.
    #[getter]
    fn inlier_indices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.inner
            .inlier_indices
            .iter()
            .map(|&i| i as i64)
            .collect::<Vec<i64>>()
            .into_pyarray(py)
    }

    /// Number of inliers.
    #[getter]
    fn n_inliers(&self) -> usize {
        self.inner.inlier_indices.len()
    }

    /// RMS distance of the inliers to the surface, in metres.
    #[getter]
    fn rms_m(&self) -> f64 {
        self.inner.rms_m
    }

    fn __repr__(&self) -> String {
        let c = self.inner.center;
        format!(
            "Sphere(center=[{:.4}, {:.4}, {:.4}], radius={:.4}, n_inliers={}, rms_m={:.2e})",
            c.x,
            c.y,
            c.z,
            self.inner.radius,
            self.inner.inlier_indices.len(),
            self.inner.rms_m
        )
    }
}

/// A non-negative Python int (numpy integers too); bools and other types are a `TypeError`.
fn non_negative_int(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<u64> {
    let type_error = || {
        let type_name = obj
            .get_type()
            .name()
            .map_or_else(|_| "?".to_string(), |n| n.to_string());
        PyTypeError::new_err(format!("{name} must be an int, got {type_name}"))
    };
    if obj.is_instance_of::<PyBool>() {
        return Err(type_error());
    }
    let index = obj.call_method0("__index__").map_err(|_| type_error())?;
    if let Ok(value) = index.extract::<u64>() {
        return Ok(value);
    }
    Err(PyValueError::new_err(format!(
        "{name} must be an int in 0..2**64, got {}",
        index.str()?
    )))
}

fn usize_arg(obj: &Bound<'_, PyAny>, name: &'static str) -> PyResult<usize> {
    let value = non_negative_int(obj, name)?;
    usize::try_from(value)
        .map_err(|_| PyValueError::new_err(format!("{name} is too large, got {value}")))
}

/// Find every sphere in a point cloud (number unknown, with outliers) by sequential RANSAC.
///
/// Defaults: `radius_range_m=(0.025, 0.06)` m, `inlier_threshold_m=0.0025` m, `min_inliers=30`,
/// `max_spheres=None` (no limit), `seed=0`; `None` for any keyword means its default. Rows with
/// NaN or infinite coordinates are an error. Returns a list of `Sphere` with disjoint inlier sets;
/// the same points and seed give identical results. See the stub (`applenbv/_core.pyi`).
#[pyfunction]
#[pyo3(
    signature = (
        points, *, radius_range_m = None, inlier_threshold_m = None, min_inliers = None,
        max_spheres = None, seed = None
    ),
    text_signature = "(points, *, radius_range_m=(0.025, 0.06), inlier_threshold_m=0.0025, \
                      min_inliers=30, max_spheres=None, seed=0)"
)]
fn fit_spheres(
    py: Python<'_>,
    points: &Bound<'_, PyAny>,
    radius_range_m: Option<&Bound<'_, PyAny>>,
    inlier_threshold_m: Option<&Bound<'_, PyAny>>,
    min_inliers: Option<&Bound<'_, PyAny>>,
    max_spheres: Option<&Bound<'_, PyAny>>,
    seed: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<PySphere>> {
    let points = arrays::points_n3(points, "points")?;
    let mut params = FitParams::default();
    if let Some(range) = radius_range_m {
        let range = arrays::array_1d(range, "radius_range_m")?;
        let range = range.as_slice()?;
        let [lo, hi] = range else {
            return Err(PyValueError::new_err(format!(
                "radius_range_m must be a pair (r_min, r_max), got {} values",
                range.len()
            )));
        };
        params.radius_range_m = (*lo, *hi);
    }
    if let Some(t) = inlier_threshold_m {
        params.inlier_threshold_m = arrays::scalar(t, "inlier_threshold_m")?;
    }
    if let Some(m) = min_inliers {
        params.min_inliers = usize_arg(m, "min_inliers")?;
    }
    if let Some(m) = max_spheres.filter(|m| !m.is_none()) {
        params.max_spheres = Some(usize_arg(m, "max_spheres")?);
    }
    let seed = seed.map_or(Ok(0), |s| non_negative_int(s, "seed"))?;
    let n = points.shape()[0];
    let flat = points.as_slice()?;
    let pts: Vec<Point3<f64>> = flat
        .chunks_exact(3)
        .map(|c| Point3::new(c[0], c[1], c[2]))
        .collect();
    debug_assert_eq!(pts.len(), n);
    let spheres = errors::detach(py, || core::fit_spheres(&pts, &params, seed))?;
    Ok(spheres
        .into_iter()
        .map(|inner| PySphere { inner })
        .collect())
}

/// Per-point labels of a fit: `labels[i]` is the index in `spheres` of the sphere with point `i`
/// as an inlier, or -1 for outliers (the first sphere wins if several list it).
#[pyfunction]
#[pyo3(signature = (spheres, n_points))]
fn sphere_labels<'py>(
    py: Python<'py>,
    spheres: &Bound<'py, PyAny>,
    n_points: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let n_points = usize_arg(n_points, "n_points")?;
    let mut list = Vec::new();
    for (i, item) in spheres
        .try_iter()
        .map_err(|_| PyTypeError::new_err("spheres must be an iterable of Sphere"))?
        .enumerate()
    {
        let item = item?;
        let sphere = item.cast::<PySphere>().map_err(|_| {
            PyTypeError::new_err(format!(
                "spheres must hold Sphere objects (from fit_spheres); item {i} is not one"
            ))
        })?;
        list.push(sphere.get().inner.clone());
    }
    let labels = errors::guarded(|| core::sphere_labels(&list, n_points))?;
    Ok(labels.into_pyarray(py))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySphere>()?;
    m.add_function(wrap_pyfunction!(fit_spheres, m)?)?;
    m.add_function(wrap_pyfunction!(sphere_labels, m)?)?;
    Ok(())
}
