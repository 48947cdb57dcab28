//! Bindings of [`crate::sphere_fit`]: `fit_spheres`, `Sphere`, `sphere_labels`.

use nalgebra::Point3;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyAny, PyBool};

use super::arrays;
use super::errors;
use crate::sphere_fit::{self as core, FitParams, ShapeChoice};

/// A row-major `(rows, cols)` float64 array from a column-major nalgebra matrix.
fn matrix<'py, const R: usize, const C: usize>(
    py: Python<'py>,
    m: &nalgebra::SMatrix<f64, R, C>,
) -> Bound<'py, PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect();
    // Shapes are fixed and rows equal-length: `from_vec2` cannot fail here.
    PyArray2::from_vec2(py, &rows).unwrap_or_else(|_| PyArray2::zeros(py, [R, C], false))
}

/// The spheroid refined from a fitted sphere (immutable).
#[pyclass(frozen, module = "applenbv", name = "Spheroid")]
pub(crate) struct PySpheroid {
    inner: core::Spheroid,
}

#[pymethods]
impl PySpheroid {
    /// Centre as a `(3,)` float64 array.
    #[getter]
    fn center<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let c = self.inner.center;
        vec![c.x, c.y, c.z].into_pyarray(py)
    }

    /// Unit polar axis as a `(3,)` float64 array.
    #[getter]
    fn axis<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let a = self.inner.axis;
        vec![a.x, a.y, a.z].into_pyarray(py)
    }

    /// Equatorial radius in metres.
    #[getter]
    fn equatorial_radius_m(&self) -> f64 {
        self.inner.equatorial_radius_m
    }

    /// Polar radius in metres.
    #[getter]
    fn polar_radius_m(&self) -> f64 {
        self.inner.polar_radius_m
    }

    /// Covariance of `(cx, cy, cz, a, b)`, a `(5, 5)` float64 array in m².
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix(py, &self.inner.covariance)
    }

    fn __repr__(&self) -> String {
        let c = self.inner.center;
        format!(
            "Spheroid(center=[{:.4}, {:.4}, {:.4}], equatorial_radius_m={:.4}, polar_radius_m={:.4})",
            c.x, c.y, c.z, self.inner.equatorial_radius_m, self.inner.polar_radius_m
        )
    }
}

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

    /// Robust residual scale of the inliers (1.4826 MAD), in metres.
    #[getter]
    fn residual_scale_m(&self) -> f64 {
        self.inner.residual_scale_m
    }

    /// Half-width of the sphere's inlier band, in metres.
    #[getter]
    fn band_m(&self) -> f64 {
        self.inner.band_m
    }

    /// Covariance of `(cx, cy, cz, r)`, a `(4, 4)` float64 array in m².
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix(py, &self.inner.covariance)
    }

    /// Share of the sphere's area the inliers cover (0.5 for a half).
    #[getter]
    fn coverage(&self) -> f64 {
        self.inner.coverage
    }

    /// The model that gave the size: `"sphere"` or `"spheroid"`.
    #[getter]
    fn model(&self) -> &'static str {
        self.inner.size.model.name()
    }

    /// Equatorial diameter in metres (as a caliper reads it).
    #[getter]
    fn diameter_m(&self) -> f64 {
        self.inner.size.diameter_m
    }

    /// 95 % interval of the diameter, `(low, high)` in metres.
    #[getter]
    fn diameter_ci95_m(&self) -> (f64, f64) {
        self.inner.size.diameter_ci95_m
    }

    /// Volume in m³.
    #[getter]
    fn volume_m3(&self) -> f64 {
        self.inner.size.volume_m3
    }

    /// 95 % interval of the volume, `(low, high)` in m³.
    #[getter]
    fn volume_ci95_m3(&self) -> (f64, f64) {
        self.inner.size.volume_ci95_m3
    }

    /// The spheroid when it gave the size, else `None`.
    #[getter]
    fn spheroid(&self) -> Option<PySpheroid> {
        self.inner
            .spheroid
            .clone()
            .map(|inner| PySpheroid { inner })
    }

    fn __repr__(&self) -> String {
        let c = self.inner.center;
        format!(
            "Sphere(center=[{:.4}, {:.4}, {:.4}], radius={:.4}, n_inliers={}, rms_m={:.2e}, \
             model={}, diameter_m={:.4})",
            c.x,
            c.y,
            c.z,
            self.inner.radius,
            self.inner.inlier_indices.len(),
            self.inner.rms_m,
            self.inner.size.model.name(),
            self.inner.size.diameter_m,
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
/// `max_spheres=None` (no limit), `model_error_m=0.0003` m, `shape_error_fraction=0.0225`,
/// `shape_model="auto"`, `seed=0`;
/// `None` for any keyword means its default. Rows with NaN or infinite coordinates are an error.
/// Returns a list of `Sphere` with disjoint inlier sets; the same points and seed give identical
/// results. See the stub (`applenbv/_core.pyi`).
#[pyfunction]
#[pyo3(
    signature = (
        points, *, radius_range_m = None, inlier_threshold_m = None, min_inliers = None,
        max_spheres = None, model_error_m = None, shape_error_fraction = None,
        shape_model = None, seed = None
    ),
    text_signature = "(points, *, radius_range_m=(0.025, 0.06), inlier_threshold_m=0.0025, \
                      min_inliers=30, max_spheres=None, model_error_m=0.0003, \
                      shape_error_fraction=0.0225, shape_model='auto', seed=0)"
)]
#[allow(clippy::too_many_arguments)] // one keyword per documented parameter
fn fit_spheres(
    py: Python<'_>,
    points: &Bound<'_, PyAny>,
    radius_range_m: Option<&Bound<'_, PyAny>>,
    inlier_threshold_m: Option<&Bound<'_, PyAny>>,
    min_inliers: Option<&Bound<'_, PyAny>>,
    max_spheres: Option<&Bound<'_, PyAny>>,
    model_error_m: Option<&Bound<'_, PyAny>>,
    shape_error_fraction: Option<&Bound<'_, PyAny>>,
    shape_model: Option<&Bound<'_, PyAny>>,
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
    if let Some(d) = model_error_m.filter(|d| !d.is_none()) {
        params.model_error_m = arrays::scalar(d, "model_error_m")?;
    }
    if let Some(k) = shape_error_fraction.filter(|k| !k.is_none()) {
        params.shape_error_fraction = arrays::scalar(k, "shape_error_fraction")?;
    }
    if let Some(m) = shape_model.filter(|m| !m.is_none()) {
        let name: String = m
            .extract()
            .map_err(|_| PyTypeError::new_err("shape_model must be a str, 'auto' or 'sphere'"))?;
        params.shape = match name.as_str() {
            "auto" => ShapeChoice::Auto,
            "sphere" => ShapeChoice::Sphere,
            other => {
                return Err(PyValueError::new_err(format!(
                    "shape_model must be 'auto' or 'sphere', got '{other}'"
                )))
            }
        };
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
    m.add_class::<PySpheroid>()?;
    m.add_function(wrap_pyfunction!(fit_spheres, m)?)?;
    m.add_function(wrap_pyfunction!(sphere_labels, m)?)?;
    Ok(())
}
