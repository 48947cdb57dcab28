//! Bindings of [`crate::bins`], [`crate::views`] and [`crate::planner`]: bins, views, `NbvPlanner`.

use nalgebra::Point3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyAny, PyTuple};

use super::arrays;
use super::errors::{detach, guarded};
use crate::bins::{self, FRONT_BINS};
use crate::planner::{NbvPlanner as CorePlanner, PlannerConfig, SphereObservation};
use crate::views::{self, ReachLimits, View as CoreView, ViewSettings};
use crate::NbvError;

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FRONT_BINS", PyTuple::new(m.py(), FRONT_BINS)?)?;
    m.add_function(wrap_pyfunction!(bin_indices, m)?)?;
    m.add_function(wrap_pyfunction!(bin_counts, m)?)?;
    m.add_function(wrap_pyfunction!(bin_direction, m)?)?;
    m.add_function(wrap_pyfunction!(look_at, m)?)?;
    m.add_function(wrap_pyfunction!(view_for_bin, m)?)?;
    m.add_class::<View>()?;
    m.add_class::<NbvPlanner>()?;
    Ok(())
}

fn to_points(array: &PyReadonlyArray2<'_, f64>) -> Vec<Point3<f64>> {
    array
        .as_array()
        .rows()
        .into_iter()
        .map(|row| Point3::new(row[0], row[1], row[2]))
        .collect()
}

fn matrix3_to_numpy<'py>(py: Python<'py>, m: &nalgebra::Matrix3<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((3, 3), |(i, j)| m[(i, j)]).into_pyarray(py)
}

fn counts_to_numpy<'py>(py: Python<'py>, counts: &[u64]) -> Bound<'py, PyArray1<i64>> {
    counts
        .iter()
        .map(|&c| i64::try_from(c).unwrap_or(i64::MAX))
        .collect::<Vec<_>>()
        .into_pyarray(py)
}

/// Default reach of the camera from the shoulder (`UR5e` 0.85 m less a margin), metres.
const DEFAULT_REACH_M: f64 = 0.80;
/// Default lowest camera height, metres.
const DEFAULT_MIN_Z_M: f64 = 0.2;

fn bin_arg(bin: i64) -> PyResult<usize> {
    guarded(|| bins::check_bin("bin", bin))
}

/// The bin (0..15) of every point around the apple at `center`.
#[pyfunction]
fn bin_indices<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    center: &Bound<'py, PyAny>,
    toward_in_world: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let points = to_points(&arrays::points_n3(points, "points")?);
    let center = arrays::vector3(center, "center")?;
    let toward = arrays::vector3(toward_in_world, "toward_in_world")?;
    let indices = detach(py, || bins::bin_indices(&points, center, toward))?;
    Ok(indices
        .into_iter()
        .map(|b| b as i64)
        .collect::<Vec<_>>()
        .into_pyarray(py))
}

/// The number of points in each of the 16 bins around the apple at `center`.
#[pyfunction]
fn bin_counts<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    center: &Bound<'py, PyAny>,
    toward_in_world: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let points = to_points(&arrays::points_n3(points, "points")?);
    let center = arrays::vector3(center, "center")?;
    let toward = arrays::vector3(toward_in_world, "toward_in_world")?;
    let counts = detach(py, || bins::bin_counts(&points, center, toward))?;
    Ok(counts_to_numpy(py, &counts))
}

/// The centre direction of `bin` (unit vector, world frame).
#[pyfunction]
fn bin_direction<'py>(
    py: Python<'py>,
    bin: i64,
    center: &Bound<'py, PyAny>,
    toward_in_world: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let bin = bin_arg(bin)?;
    let center = arrays::vector3(center, "center")?;
    let toward = arrays::vector3(toward_in_world, "toward_in_world")?;
    let v = guarded(|| bins::bin_direction(bin, center, toward))?;
    Ok(vec![v.x, v.y, v.z].into_pyarray(py))
}

/// The `world_from_camera` rotation of a camera at `position` looking at `target`.
#[pyfunction]
fn look_at<'py>(
    py: Python<'py>,
    position: &Bound<'py, PyAny>,
    target: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let position = arrays::vector3(position, "position")?;
    let target = arrays::vector3(target, "target")?;
    let rotation = guarded(|| views::look_at(position, target))?;
    Ok(matrix3_to_numpy(py, rotation.matrix()))
}

fn optional_scalar(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Option<f64>> {
    match obj {
        Some(obj) if !obj.is_none() => arrays::scalar(obj, name).map(Some),
        _ => Ok(None),
    }
}

fn optional_vector3(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
    default: [f64; 3],
) -> PyResult<[f64; 3]> {
    match obj {
        Some(obj) if !obj.is_none() => arrays::vector3(obj, name),
        _ => Ok(default),
    }
}

/// The view of `bin` of the apple at `center`, clamped to the arm's reach.
#[pyfunction]
#[pyo3(
    signature = (center, bin, *, toward_in_world, shoulder_in_world, standoff_m=None, reach_m=None, min_z_m=None),
    text_signature = "(center, bin, *, toward_in_world, shoulder_in_world, standoff_m=None, reach_m=0.8, min_z_m=0.2)"
)]
#[allow(clippy::too_many_arguments)]
fn view_for_bin(
    center: &Bound<'_, PyAny>,
    bin: i64,
    toward_in_world: &Bound<'_, PyAny>,
    shoulder_in_world: &Bound<'_, PyAny>,
    standoff_m: Option<&Bound<'_, PyAny>>,
    reach_m: Option<&Bound<'_, PyAny>>,
    min_z_m: Option<&Bound<'_, PyAny>>,
) -> PyResult<View> {
    let center = arrays::vector3(center, "center")?;
    let bin = bin_arg(bin)?;
    let toward = arrays::vector3(toward_in_world, "toward_in_world")?;
    let shoulder = arrays::vector3(shoulder_in_world, "shoulder_in_world")?;
    let standoff = optional_scalar(standoff_m, "standoff_m")?;
    let reach = optional_scalar(reach_m, "reach_m")?.unwrap_or(DEFAULT_REACH_M);
    let min_z = optional_scalar(min_z_m, "min_z_m")?.unwrap_or(DEFAULT_MIN_Z_M);
    let view = guarded(|| {
        let limits = ReachLimits::new(shoulder, reach, min_z)?;
        let settings = ViewSettings::new(toward, standoff, limits)?;
        views::view_for_bin(center, bin, &settings)
    })?;
    Ok(View(view))
}

/// A camera pose for looking at one bin of one apple.
#[pyclass(module = "applenbv", frozen)]
pub(crate) struct View(CoreView);

#[pymethods]
impl View {
    /// Camera position (3,), world frame, metres.
    #[getter]
    fn position<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.0.position.coords.as_slice().to_vec().into_pyarray(py)
    }

    /// The point looked at (3,): the apple centre.
    #[getter]
    fn target<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.0.target.coords.as_slice().to_vec().into_pyarray(py)
    }

    /// Camera orientation (3, 3): columns are the camera's x (right), y (down), z (forward) axes.
    #[getter]
    fn world_from_camera<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix3_to_numpy(py, self.0.world_from_camera.matrix())
    }

    /// Camera orientation as a unit quaternion (4,) in (x, y, z, w) order.
    #[getter]
    fn quaternion_xyzw<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.0.quaternion_xyzw().to_vec().into_pyarray(py)
    }

    /// The planner's apple id, or -1 for a view made by `view_for_bin` directly.
    #[getter]
    fn apple(&self) -> i64 {
        self.0.apple.map_or(-1, |a| a as i64)
    }

    /// The bin (0..15) the view is for.
    #[getter]
    fn bin(&self) -> usize {
        self.0.bin
    }

    /// Whether a reachability clamp moved the position.
    #[getter]
    fn clamped(&self) -> bool {
        self.0.clamped
    }

    fn __repr__(&self) -> String {
        let p = self.0.position;
        let t = self.0.target;
        format!(
            "View(apple={}, bin={}, position=({:.4}, {:.4}, {:.4}), target=({:.4}, {:.4}, {:.4}), \
             clamped={})",
            self.apple(),
            self.0.bin,
            p.x,
            p.y,
            p.z,
            t.x,
            t.y,
            t.z,
            if self.0.clamped { "True" } else { "False" }
        )
    }
}

/// Next-best-view planner holding apple identities and visited bins across calls.
#[pyclass(module = "applenbv")]
pub(crate) struct NbvPlanner(CorePlanner);

/// Reads the duck-typed spheres (`.center`, `.radius`, `.inlier_indices`).
/// A sphere read from Python: centre, radius, inlier indices.
type RawSphere = ([f64; 3], f64, Vec<i64>);

fn read_spheres(spheres: &Bound<'_, PyAny>) -> PyResult<Vec<RawSphere>> {
    let iter = spheres.try_iter().map_err(|_| {
        PyTypeError::new_err(format!(
            "spheres must be a sequence of objects with .center, .radius and .inlier_indices, \
             got {}",
            type_name(spheres)
        ))
    })?;
    let mut out = Vec::new();
    for (i, item) in iter.enumerate() {
        let item = item?;
        let attr = |name: &str| {
            item.getattr(name).map_err(|_| {
                PyTypeError::new_err(format!(
                    "spheres[{i}] must have .center, .radius and .inlier_indices attributes \
                     (like applenbv.Sphere), got {} without .{name}",
                    type_name(&item)
                ))
            })
        };
        let center = arrays::vector3(&attr("center")?, &format!("spheres[{i}].center"))?;
        let radius = arrays::scalar(&attr("radius")?, &format!("spheres[{i}].radius"))?;
        let name = format!("spheres[{i}].inlier_indices");
        let raw = arrays::array_1d(&attr("inlier_indices")?, &name)?;
        let indices = raw
            .as_array()
            .iter()
            .map(|&v| {
                if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 {
                    Ok(v as i64)
                } else {
                    Err(PyErr::from(NbvError::invalid(
                        "spheres[i].inlier_indices",
                        format!("(i = {i}) must hold integer row indices, got {v}"),
                    )))
                }
            })
            .collect::<PyResult<Vec<_>>>()?;
        out.push((center, radius, indices));
    }
    Ok(out)
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "?".to_string(), |n| n.to_string())
}

#[pymethods]
impl NbvPlanner {
    #[new]
    #[pyo3(
        signature = (*, toward_in_world=None, shoulder_in_world=None, reach_m=None, min_z_m=None, standoff_m=None, min_points_per_bin=100),
        text_signature = "(*, toward_in_world=None, shoulder_in_world=None, reach_m=0.8, min_z_m=0.2, standoff_m=None, min_points_per_bin=100)"
    )]
    fn new(
        toward_in_world: Option<&Bound<'_, PyAny>>,
        shoulder_in_world: Option<&Bound<'_, PyAny>>,
        reach_m: Option<&Bound<'_, PyAny>>,
        min_z_m: Option<&Bound<'_, PyAny>>,
        standoff_m: Option<&Bound<'_, PyAny>>,
        min_points_per_bin: i64,
    ) -> PyResult<Self> {
        let toward = optional_vector3(toward_in_world, "toward_in_world", [0.0; 3])?;
        let shoulder =
            optional_vector3(shoulder_in_world, "shoulder_in_world", [0.0, 0.0, 0.1625])?;
        let reach = optional_scalar(reach_m, "reach_m")?.unwrap_or(DEFAULT_REACH_M);
        let min_z = optional_scalar(min_z_m, "min_z_m")?.unwrap_or(DEFAULT_MIN_Z_M);
        let standoff = optional_scalar(standoff_m, "standoff_m")?;
        let config = guarded(|| {
            let min_points = u64::try_from(min_points_per_bin).map_err(|_| {
                NbvError::invalid(
                    "min_points_per_bin",
                    format!("must be an integer >= 0, got {min_points_per_bin}"),
                )
            })?;
            PlannerConfig::new(toward, shoulder, reach, min_z, standoff, min_points)
        })?;
        Ok(Self(CorePlanner::new(config)))
    }

    /// The view of the least-filled unvisited front-facing bin over all apples, or None.
    fn next_view(
        &mut self,
        py: Python<'_>,
        points: &Bound<'_, PyAny>,
        spheres: &Bound<'_, PyAny>,
    ) -> PyResult<Option<View>> {
        let points = to_points(&arrays::points_n3(points, "points")?);
        let spheres = read_spheres(spheres)?;
        let planner = &mut self.0;
        let view = detach(py, || {
            let observations: Vec<SphereObservation<'_>> = spheres
                .iter()
                .map(|(center, radius, indices)| SphereObservation {
                    center: *center,
                    radius: *radius,
                    inlier_indices: indices,
                })
                .collect();
            planner.next_view(&points, &observations)
        })?;
        Ok(view.map(View))
    }

    /// Marks `bin` of `apple` visited (e.g. because its view proved unreachable).
    fn mark_visited(&mut self, apple: i64, bin: i64) -> PyResult<()> {
        guarded(|| self.0.mark_visited(apple, bin))
    }

    /// The visited (apple, bin) pairs, sorted.
    #[getter]
    fn visited(&self) -> Vec<(usize, usize)> {
        self.0.visited()
    }

    /// The (apple, bin) candidates the last `next_view` skipped because their line of sight was
    /// blocked, in the order tried.
    #[getter]
    fn last_blocked(&self) -> Vec<(usize, usize)> {
        self.0.last_blocked().to_vec()
    }

    /// The apple id of each sphere of the last `next_view` call.
    #[getter]
    fn last_assignment<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.0
            .last_assignment()
            .iter()
            .map(|&a| a as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py)
    }

    /// Number of known apples.
    #[getter]
    fn n_apples(&self) -> usize {
        self.0.n_apples()
    }

    /// Latest centre of every known apple (A, 3), by id.
    #[getter]
    fn apple_centers<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let centers = self.0.apple_centers();
        Array2::from_shape_fn((centers.len(), 3), |(i, j)| centers[i][j]).into_pyarray(py)
    }

    /// Latest radius of every known apple (A,), by id.
    #[getter]
    fn apple_radii<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.0.apple_radii().into_pyarray(py)
    }

    /// Per-bin point counts (16,) of `apple` from the last call that saw it.
    fn bin_counts<'py>(&self, py: Python<'py>, apple: i64) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let counts = guarded(|| self.0.bin_counts(apple))?;
        Ok(counts_to_numpy(py, &counts))
    }

    /// Wall time of the last `next_view` in milliseconds (measured in Rust).
    #[getter]
    fn last_selection_ms(&self) -> f64 {
        self.0.last_selection_ms()
    }

    /// A bin with at least this many points is considered seen.
    #[getter]
    fn min_points_per_bin(&self) -> u64 {
        self.0.config().min_points_per_bin
    }

    /// Forgets every apple, count and visited bin (the settings stay).
    fn reset(&mut self) {
        self.0.reset();
    }

    fn __repr__(&self) -> String {
        format!(
            "NbvPlanner(n_apples={}, n_visited={}, min_points_per_bin={})",
            self.0.n_apples(),
            self.0.visited().len(),
            self.0.config().min_points_per_bin
        )
    }
}
