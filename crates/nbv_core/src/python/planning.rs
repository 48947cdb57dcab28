//! Bindings of [`crate::bins`], [`crate::views`] and [`crate::planner`]: bins, views, `NbvPlanner`.
//!
//! Thread model of `NbvPlanner`: the planner lives behind a mutex in the binding, so one object
//! may be shared between Python threads; calls are serialised (a second `next_view` waits for
//! the first). Every method takes the lock with the GIL released, and no lock is ever held while
//! waiting for the GIL, so threads that wait do not block the interpreter and cannot deadlock.

use std::sync::{Mutex, MutexGuard, PoisonError};

use nalgebra::Point3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyAny, PyBool, PyDict, PyString, PyTuple};

use super::arrays;
use super::errors::{detach, guarded};
use super::voxel_map::PyVoxelMap;
use crate::bins::{self, FRONT_BINS};
use crate::planner::{
    NbvPlanner as CorePlanner, OccupancySource, PlannerConfig, SphereObservation, Strategy,
    Workspace,
};
use crate::views::{
    self, ReachLimits, View as CoreView, ViewSettings, DEFAULT_MIN_Z_M, DEFAULT_REACH_M,
    MAX_STANDOFF_M, MIN_STANDOFF_M, UR5E_SHOULDER_HEIGHT_M,
};
use crate::NbvError;

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FRONT_BINS", PyTuple::new(m.py(), FRONT_BINS)?)?;
    m.add("UR5E_SHOULDER_HEIGHT_M", UR5E_SHOULDER_HEIGHT_M)?;
    m.add("DEFAULT_REACH_M", DEFAULT_REACH_M)?;
    m.add("DEFAULT_MIN_Z_M", DEFAULT_MIN_Z_M)?;
    m.add(
        "MAX_CANOPY_REJECTIONS",
        crate::planner::MAX_CANOPY_REJECTIONS,
    )?;
    m.add(
        "WRIST_OFFSETS_M",
        PyTuple::new(m.py(), crate::planner::WRIST_OFFSETS_M)?,
    )?;
    m.add("STANDOFF_RANGE_M", (MIN_STANDOFF_M, MAX_STANDOFF_M))?;
    m.add(
        "STRATEGIES",
        PyTuple::new(m.py(), Strategy::ALL.map(Strategy::name))?,
    )?;
    m.add_function(wrap_pyfunction!(bin_indices, m)?)?;
    m.add_function(wrap_pyfunction!(bin_counts, m)?)?;
    m.add_function(wrap_pyfunction!(bin_direction, m)?)?;
    m.add_function(wrap_pyfunction!(look_at, m)?)?;
    m.add_function(wrap_pyfunction!(view_for_bin, m)?)?;
    m.add_class::<View>()?;
    m.add_class::<Candidates>()?;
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

fn rows_to_numpy<'py>(py: Python<'py>, rows: &[[f64; 3]]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((rows.len(), 3), |(i, j)| rows[i][j]).into_pyarray(py)
}

fn counts_to_numpy<'py>(py: Python<'py>, counts: &[u64]) -> Bound<'py, PyArray1<i64>> {
    counts
        .iter()
        .map(|&c| i64::try_from(c).unwrap_or(i64::MAX))
        .collect::<Vec<_>>()
        .into_pyarray(py)
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "?".to_string(), |n| n.to_string())
}

/// An integer argument: either it fits an `i64`, or its decimal text (for the error message).
enum Int {
    Fits(i64),
    Huge(String),
}

/// Reads an integer (Python or numpy int, anything with `__index__` but a bool).
fn int_value(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Int> {
    let name_of_type = type_name(obj);
    let type_error = || PyTypeError::new_err(format!("{name} must be an int, got {name_of_type}"));
    if obj.is_instance_of::<PyBool>() || matches!(name_of_type.as_str(), "bool" | "bool_") {
        return Err(type_error());
    }
    let index = obj.call_method0("__index__").map_err(|_| type_error())?;
    Ok(match index.extract::<i64>() {
        Ok(v) => Int::Fits(v),
        Err(_) => Int::Huge(index.str()?.to_string()),
    })
}

/// An integer that must fit an `i64`; a larger one is an `NbvError` saying it must be `what`.
fn small_int(obj: &Bound<'_, PyAny>, name: &'static str, what: &str) -> PyResult<i64> {
    match int_value(obj, name)? {
        Int::Fits(v) => Ok(v),
        Int::Huge(text) => {
            Err(NbvError::invalid(name, format!("must be {what}, got {text}")).into())
        }
    }
}

fn bin_arg(obj: &Bound<'_, PyAny>) -> PyResult<usize> {
    match int_value(obj, "bin")? {
        Int::Fits(bin) => guarded(|| bins::check_bin("bin", bin)),
        Int::Huge(text) => Err(NbvError::invalid(
            "bin",
            format!("must be a bin index in 0..=15, got {text}"),
        )
        .into()),
    }
}

/// A non-negative integer below `limit` (an `NbvError` naming `name` otherwise).
fn count_arg(obj: &Bound<'_, PyAny>, name: &'static str, limit: u64) -> PyResult<u64> {
    let value = match int_value(obj, name)? {
        Int::Fits(v) => u64::try_from(v).ok().filter(|&v| v <= limit),
        Int::Huge(_) => None,
    };
    value.ok_or_else(|| {
        let text = obj
            .str()
            .map_or_else(|_| "?".to_string(), |s| s.to_string());
        NbvError::invalid(
            name,
            format!("must be an integer in 0..={limit}, got {text}"),
        )
        .into()
    })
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
    bin: &Bound<'py, PyAny>,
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

fn given<'a, 'py>(obj: Option<&'a Bound<'py, PyAny>>) -> Option<&'a Bound<'py, PyAny>> {
    obj.filter(|o| !o.is_none())
}

fn optional_scalar(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Option<f64>> {
    given(obj).map(|o| arrays::scalar(o, name)).transpose()
}

fn scalar_or(obj: Option<&Bound<'_, PyAny>>, name: &str, default: f64) -> PyResult<f64> {
    Ok(optional_scalar(obj, name)?.unwrap_or(default))
}

fn optional_vector3(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
    default: [f64; 3],
) -> PyResult<[f64; 3]> {
    given(obj).map_or(Ok(default), |o| arrays::vector3(o, name))
}

fn pair(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; 2]> {
    let values = arrays::array_1d(obj, name)?;
    match values.as_slice()? {
        [a, b] => Ok([*a, *b]),
        other => Err(PyValueError::new_err(format!(
            "{name} must be a pair of numbers, got {} values",
            other.len()
        ))),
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
    bin: &Bound<'_, PyAny>,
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
    let reach = scalar_or(reach_m, "reach_m", DEFAULT_REACH_M)?;
    let min_z = scalar_or(min_z_m, "min_z_m", DEFAULT_MIN_Z_M)?;
    let view = guarded(|| {
        let limits = ReachLimits::new(shoulder, reach, min_z)?;
        let settings = ViewSettings::new(toward, standoff, limits)?;
        views::view_for_bin(center, bin, &settings)
    })?;
    Ok(View(view))
}

/// A camera pose: where it is, what it looks at, and what it was made for.
#[pyclass(module = "applenbv", frozen)]
#[derive(Clone, Copy)]
pub(crate) struct View(CoreView);

#[pymethods]
impl View {
    /// Camera position (3,), world frame, metres.
    #[getter]
    fn position<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.0.position.coords.as_slice().to_vec().into_pyarray(py)
    }

    /// The point looked at (3,).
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

    /// The planner's apple id of a bin view, or -1.
    #[getter]
    fn apple(&self) -> i64 {
        self.0.apple.map_or(-1, |a| a as i64)
    }

    /// The bin (0..15) of a bin view, or -1.
    #[getter]
    fn bin(&self) -> i64 {
        self.0.bin.map_or(-1, |b| b as i64)
    }

    /// Whether a reachability clamp moved the position.
    #[getter]
    fn clamped(&self) -> bool {
        self.0.clamped
    }

    /// "bin", "roi" or "frontier".
    #[getter]
    fn kind(&self) -> &'static str {
        self.0.kind.name()
    }

    /// The number the planner's strategy ranked the view by, or None.
    #[getter]
    fn score(&self) -> Option<f64> {
        self.0.score
    }

    /// The expected information under the gain model, or None when it was not computed.
    #[getter]
    fn gain(&self) -> Option<f64> {
        self.0.gain
    }

    fn __repr__(&self) -> String {
        let p = self.0.position;
        let t = self.0.target;
        let number = |v: Option<f64>| v.map_or_else(|| "None".to_string(), |v| format!("{v:.4}"));
        format!(
            "View(kind='{}', apple={}, bin={}, position=({:.4}, {:.4}, {:.4}), \
             target=({:.4}, {:.4}, {:.4}), clamped={}, score={}, gain={})",
            self.0.kind.name(),
            self.apple(),
            self.bin(),
            p.x,
            p.y,
            p.z,
            t.x,
            t.y,
            t.z,
            if self.0.clamped { "True" } else { "False" },
            number(self.0.score),
            number(self.0.gain),
        )
    }
}

/// The candidates of one `NbvPlanner.next_view` call with their scores (for visualisation).
#[pyclass(module = "applenbv", frozen)]
pub(crate) struct Candidates(Vec<CoreView>);

#[pymethods]
impl Candidates {
    /// Camera positions (C, 3), metres.
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rows: Vec<[f64; 3]> = self.0.iter().map(|v| v.position.into()).collect();
        rows_to_numpy(py, &rows)
    }

    /// The points looked at (C, 3), metres.
    #[getter]
    fn targets<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rows: Vec<[f64; 3]> = self.0.iter().map(|v| v.target.into()).collect();
        rows_to_numpy(py, &rows)
    }

    /// Scores (C,) (NaN where a view has none).
    #[getter]
    fn scores<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.0
            .iter()
            .map(|v| v.score.unwrap_or(f64::NAN))
            .collect::<Vec<_>>()
            .into_pyarray(py)
    }

    /// Gains (C,) (NaN where not computed).
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.0
            .iter()
            .map(|v| v.gain.unwrap_or(f64::NAN))
            .collect::<Vec<_>>()
            .into_pyarray(py)
    }

    /// Kinds ("bin", "roi", "frontier"), one per candidate.
    #[getter]
    fn kinds(&self) -> Vec<&'static str> {
        self.0.iter().map(|v| v.kind.name()).collect()
    }

    /// Apple ids (C,) of bin views, -1 for the others.
    #[getter]
    fn apples<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.0
            .iter()
            .map(|v| v.apple.map_or(-1, |a| a as i64))
            .collect::<Vec<_>>()
            .into_pyarray(py)
    }

    /// Bins (C,) of bin views, -1 for the others.
    #[getter]
    fn bins<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.0
            .iter()
            .map(|v| v.bin.map_or(-1, |b| b as i64))
            .collect::<Vec<_>>()
            .into_pyarray(py)
    }

    /// The candidates as `View` objects.
    #[getter]
    fn views(&self) -> Vec<View> {
        self.0.iter().copied().map(View).collect()
    }

    fn __len__(&self) -> usize {
        self.0.len()
    }

    fn __repr__(&self) -> String {
        format!("Candidates(n={})", self.0.len())
    }
}

/// A sphere read from Python: centre, radius, inlier indices.
type RawSphere = ([f64; 3], f64, Vec<i64>);

/// Reads the duck-typed spheres (`.center`, `.radius`, `.inlier_indices`).
fn read_spheres(spheres: &Bound<'_, PyAny>, need_indices: bool) -> PyResult<Vec<RawSphere>> {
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
        let indices = if need_indices {
            let name = format!("spheres[{i}].inlier_indices");
            let raw = arrays::array_1d(&attr("inlier_indices")?, &name)?;
            raw.as_array()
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
                .collect::<PyResult<Vec<_>>>()?
        } else {
            Vec::new()
        };
        out.push((center, radius, indices));
    }
    Ok(out)
}

fn observations(spheres: &[RawSphere]) -> Vec<SphereObservation<'_>> {
    spheres
        .iter()
        .map(|(center, radius, indices)| SphereObservation {
            center: *center,
            radius: *radius,
            inlier_indices: indices,
        })
        .collect()
}

/// The `VoxelMap` of an argument (`None` allowed). Its map is read in place under its read
/// lock, which the callers take with the GIL released (a concurrent `insert_scan` in another
/// thread finishes first; the planner then sees the map after it).
fn map_arg<'a>(obj: &'a Bound<'_, PyAny>) -> PyResult<Option<&'a PyVoxelMap>> {
    if obj.is_none() {
        return Ok(None);
    }
    let map = obj.cast::<PyVoxelMap>().map_err(|_| {
        PyTypeError::new_err(format!(
            "voxel_map must be an applenbv.VoxelMap or None, got {}",
            type_name(obj)
        ))
    })?;
    Ok(Some(map.get()))
}

fn lock(planner: &Mutex<CorePlanner>) -> MutexGuard<'_, CorePlanner> {
    // A panic inside the core is a bug that was already reported as RuntimeError; the planner
    // validates before it changes state, so its data is still consistent.
    planner.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Next-best-view planner: apple identities, visited views and candidates across calls, scored
/// by a strategy ("bins", "random", "gain"). Shareable between threads (calls are serialised).
#[pyclass(module = "applenbv", frozen)]
pub(crate) struct NbvPlanner {
    inner: Mutex<CorePlanner>,
}

impl NbvPlanner {
    /// Runs `f` on the planner with the GIL released and the lock held (module docs).
    fn with<T: Send>(&self, py: Python<'_>, f: impl FnOnce(&mut CorePlanner) -> T + Send) -> T {
        let inner = &self.inner;
        py.detach(|| f(&mut lock(inner)))
    }
}

#[pymethods]
impl NbvPlanner {
    #[new]
    #[pyo3(
        signature = (
            strategy = None, *, toward_in_world = None, shoulder_in_world = None, reach_m = None,
            min_z_m = None, standoff_m = None, min_points_per_bin = None, seed = None,
            hfov_rad = None, image_aspect = None, far_m = None, rays = None,
            workspace_min_m = None, workspace_max_m = None, unknown_transmission = None,
            min_visibility = None, roi_margin_m = None, surface_weight = None, roi_weight = None,
            exploration_weight = None, min_gain = None, roi_views_per_apple = None,
            roi_radius_range_m = None, cluster_distance_m = None, frontier_views = None,
            frontier_standoff_m = None, clearance_m = None, visited_distance_m = None,
            max_grid_cells = None, exploration_ray_stride = None, min_bin_fill = None,
            canopy_margin_m = None
        ),
        text_signature = "(strategy='bins', *, toward_in_world=None, shoulder_in_world=None, \
            reach_m=0.8, min_z_m=0.2, standoff_m=None, min_points_per_bin=100, seed=0, \
            hfov_rad=1.0890854532444306, image_aspect=0.75, far_m=1.0, rays=(32, 24), \
            workspace_min_m=None, workspace_max_m=None, unknown_transmission=0.98, \
            min_visibility=0.01, roi_margin_m=0.02, surface_weight=1.0, roi_weight=0.5, \
            exploration_weight=0.001, min_gain=2.0, roi_views_per_apple=0, \
            roi_radius_range_m=(0.25, 0.5), cluster_distance_m=0.1, frontier_views=0, \
            frontier_standoff_m=0.3, clearance_m=0.03, visited_distance_m=0.03, \
            max_grid_cells=134217728, exploration_ray_stride=4, min_bin_fill=None, \
            canopy_margin_m=None)"
    )]
    // One keyword per setting, read in one place: the length is the list of settings.
    #[allow(clippy::too_many_arguments, clippy::too_many_lines)]
    fn new(
        strategy: Option<&Bound<'_, PyAny>>,
        toward_in_world: Option<&Bound<'_, PyAny>>,
        shoulder_in_world: Option<&Bound<'_, PyAny>>,
        reach_m: Option<&Bound<'_, PyAny>>,
        min_z_m: Option<&Bound<'_, PyAny>>,
        standoff_m: Option<&Bound<'_, PyAny>>,
        min_points_per_bin: Option<&Bound<'_, PyAny>>,
        seed: Option<&Bound<'_, PyAny>>,
        hfov_rad: Option<&Bound<'_, PyAny>>,
        image_aspect: Option<&Bound<'_, PyAny>>,
        far_m: Option<&Bound<'_, PyAny>>,
        rays: Option<&Bound<'_, PyAny>>,
        workspace_min_m: Option<&Bound<'_, PyAny>>,
        workspace_max_m: Option<&Bound<'_, PyAny>>,
        unknown_transmission: Option<&Bound<'_, PyAny>>,
        min_visibility: Option<&Bound<'_, PyAny>>,
        roi_margin_m: Option<&Bound<'_, PyAny>>,
        surface_weight: Option<&Bound<'_, PyAny>>,
        roi_weight: Option<&Bound<'_, PyAny>>,
        exploration_weight: Option<&Bound<'_, PyAny>>,
        min_gain: Option<&Bound<'_, PyAny>>,
        roi_views_per_apple: Option<&Bound<'_, PyAny>>,
        roi_radius_range_m: Option<&Bound<'_, PyAny>>,
        cluster_distance_m: Option<&Bound<'_, PyAny>>,
        frontier_views: Option<&Bound<'_, PyAny>>,
        frontier_standoff_m: Option<&Bound<'_, PyAny>>,
        clearance_m: Option<&Bound<'_, PyAny>>,
        visited_distance_m: Option<&Bound<'_, PyAny>>,
        max_grid_cells: Option<&Bound<'_, PyAny>>,
        exploration_ray_stride: Option<&Bound<'_, PyAny>>,
        min_bin_fill: Option<&Bound<'_, PyAny>>,
        canopy_margin_m: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let strategy = match given(strategy) {
            None => Strategy::Bins,
            Some(s) => {
                let name = s.cast::<PyString>().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "strategy must be a str (\"bins\", \"random\" or \"gain\"), got {}",
                        type_name(s)
                    ))
                })?;
                guarded(|| Strategy::from_name(&name.to_string()))?
            }
        };
        let toward = optional_vector3(toward_in_world, "toward_in_world", [0.0; 3])?;
        let shoulder = optional_vector3(
            shoulder_in_world,
            "shoulder_in_world",
            [0.0, 0.0, UR5E_SHOULDER_HEIGHT_M],
        )?;
        let reach = scalar_or(reach_m, "reach_m", DEFAULT_REACH_M)?;
        let min_z = scalar_or(min_z_m, "min_z_m", DEFAULT_MIN_Z_M)?;
        let standoff = optional_scalar(standoff_m, "standoff_m")?;
        let min_points = given(min_points_per_bin).map_or(Ok(100), |o| {
            count_arg(o, "min_points_per_bin", u64::MAX >> 1)
        })?;
        let mut config =
            guarded(|| PlannerConfig::new(toward, shoulder, reach, min_z, standoff, min_points))?;
        config.strategy = strategy;
        config.min_bin_fill = optional_scalar(min_bin_fill, "min_bin_fill")?;
        config.canopy_margin_m = optional_scalar(canopy_margin_m, "canopy_margin_m")?;
        config.seed = given(seed).map_or(Ok(0), |o| count_arg(o, "seed", u64::MAX >> 1))?;
        let c = &mut config.camera;
        c.hfov_rad = scalar_or(hfov_rad, "hfov_rad", c.hfov_rad)?;
        c.image_aspect = scalar_or(image_aspect, "image_aspect", c.image_aspect)?;
        c.far_m = scalar_or(far_m, "far_m", c.far_m)?;
        if let Some(rays) = given(rays) {
            let items: Vec<Bound<'_, PyAny>> = rays
                .try_iter()
                .and_then(Iterator::collect::<PyResult<Vec<_>>>)
                .map_err(|_| {
                    PyTypeError::new_err(format!(
                        "rays must be a pair of ints (rays_x, rays_y), got {}",
                        type_name(rays)
                    ))
                })?;
            let [x, y] = items.as_slice() else {
                return Err(PyValueError::new_err(format!(
                    "rays must be a pair of ints (rays_x, rays_y), got {} values",
                    items.len()
                )));
            };
            c.rays_x = count_arg(x, "rays", 1024)? as usize;
            c.rays_y = count_arg(y, "rays", 1024)? as usize;
        }
        let g = &mut config.gain;
        g.unknown_transmission = scalar_or(
            unknown_transmission,
            "unknown_transmission",
            g.unknown_transmission,
        )?;
        g.min_visibility = scalar_or(min_visibility, "min_visibility", g.min_visibility)?;
        g.roi_margin_m = scalar_or(roi_margin_m, "roi_margin_m", g.roi_margin_m)?;
        g.surface_weight = scalar_or(surface_weight, "surface_weight", g.surface_weight)?;
        g.roi_weight = scalar_or(roi_weight, "roi_weight", g.roi_weight)?;
        g.exploration_weight = scalar_or(
            exploration_weight,
            "exploration_weight",
            g.exploration_weight,
        )?;
        g.min_gain = scalar_or(min_gain, "min_gain", g.min_gain)?;
        if let Some(n) = given(exploration_ray_stride) {
            g.exploration_ray_stride = count_arg(n, "exploration_ray_stride", 64)? as usize;
        }
        if let Some(cells) = given(max_grid_cells) {
            g.max_grid_cells = count_arg(cells, "max_grid_cells", 1 << 40)?;
        }
        let k = &mut config.candidates;
        if let Some(n) = given(roi_views_per_apple) {
            k.roi_views_per_apple = count_arg(n, "roi_views_per_apple", 100_000)? as usize;
        }
        if let Some(range) = given(roi_radius_range_m) {
            let [r0, r1] = pair(range, "roi_radius_range_m")?;
            k.roi_radius_range_m = (r0, r1);
        }
        k.cluster_distance_m = scalar_or(
            cluster_distance_m,
            "cluster_distance_m",
            k.cluster_distance_m,
        )?;
        if let Some(n) = given(frontier_views) {
            k.frontier_views = count_arg(n, "frontier_views", 100_000)? as usize;
        }
        k.frontier_standoff_m = scalar_or(
            frontier_standoff_m,
            "frontier_standoff_m",
            k.frontier_standoff_m,
        )?;
        k.clearance_m = scalar_or(clearance_m, "clearance_m", k.clearance_m)?;
        k.visited_distance_m = scalar_or(
            visited_distance_m,
            "visited_distance_m",
            k.visited_distance_m,
        )?;
        if given(workspace_min_m).is_some() || given(workspace_max_m).is_some() {
            let lo = optional_vector3(workspace_min_m, "workspace_min_m", config.workspace.min())?;
            let hi = optional_vector3(workspace_max_m, "workspace_max_m", config.workspace.max())?;
            config.workspace = guarded(|| Workspace::new(lo, hi))?;
        }
        let planner = guarded(|| CorePlanner::new(config))?;
        Ok(Self {
            inner: Mutex::new(planner),
        })
    }

    /// The next view by the strategy, or None.
    #[pyo3(signature = (voxel_map, points, spheres))]
    fn next_view(
        &self,
        py: Python<'_>,
        voxel_map: &Bound<'_, PyAny>,
        points: &Bound<'_, PyAny>,
        spheres: &Bound<'_, PyAny>,
    ) -> PyResult<Option<View>> {
        let map = map_arg(voxel_map)?;
        let points = to_points(&arrays::points_n3(points, "points")?);
        let spheres = read_spheres(spheres, true)?;
        let inner = &self.inner;
        let view = detach(py, move || {
            let mut planner = lock(inner);
            let guard = map.map(PyVoxelMap::read);
            let source = guard.as_deref().map(|m| m as &dyn OccupancySource);
            planner.next_view(source, &points, &observations(&spheres))
        })?;
        Ok(view.map(View))
    }

    /// The gain of camera poses (positions looking at targets) on the map with `spheres` as the
    /// fitted apples, with the cells seen empty from the recorded scan poses; nothing else of
    /// the planner's state is read, and nothing is changed.
    fn gains_of<'py>(
        &self,
        py: Python<'py>,
        voxel_map: &Bound<'py, PyAny>,
        spheres: &Bound<'py, PyAny>,
        positions: &Bound<'py, PyAny>,
        targets: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let map = map_arg(voxel_map)?.ok_or_else(|| {
            PyTypeError::new_err("voxel_map must be an applenbv.VoxelMap, got None")
        })?;
        let spheres = read_spheres(spheres, false)?;
        let positions = to_points(&arrays::points_n3(positions, "positions")?);
        let targets = to_points(&arrays::points_n3(targets, "targets")?);
        if positions.len() != targets.len() {
            return Err(PyValueError::new_err(format!(
                "positions and targets must have the same number of rows, got {} and {}",
                positions.len(),
                targets.len()
            )));
        }
        let inner = &self.inner;
        let gains = detach(py, move || {
            let poses = positions
                .iter()
                .zip(&targets)
                .map(|(p, t)| Ok((*p, views::look_at((*p).into(), (*t).into())?)))
                .collect::<crate::Result<Vec<_>>>()?;
            let planner = lock(inner);
            let guard = map.read();
            planner.gains_of(&*guard, &observations(&spheres), &poses)
        })?;
        Ok(gains.into_pyarray(py))
    }

    /// Marks a view visited, or `bin` of `apple` (e.g. because the view proved unreachable).
    #[pyo3(signature = (apple, bin = None))]
    fn mark_visited(
        &self,
        py: Python<'_>,
        apple: &Bound<'_, PyAny>,
        bin: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        if let Ok(view) = apple.cast::<View>() {
            if given(bin).is_some() {
                return Err(PyTypeError::new_err(
                    "mark_visited(view) takes no bin; the view says which bin it is for",
                ));
            }
            let view = view.get().0;
            return self
                .with(py, |p| p.mark_view_visited(&view))
                .map_err(PyErr::from);
        }
        let Some(bin) = given(bin) else {
            return Err(PyTypeError::new_err(format!(
                "mark_visited takes a View, or an apple id and a bin; got {} and no bin",
                type_name(apple)
            )));
        };
        let apple = small_int(apple, "apple", "a known apple id")?;
        let bin = small_int(bin, "bin", "a bin index in 0..=15")?;
        self.with(py, |p| p.mark_visited(apple, bin))
            .map_err(PyErr::from)
    }

    /// Records that the map holds a scan from a camera at `position` (3,) with orientation
    /// `world_from_camera` (3, 3) (the optical frame); the "gain" strategy then treats the
    /// never-observed cells that scan's rays crossed without a return as empty. A pose equal
    /// to the last one recorded is not recorded again.
    fn add_scan_pose(
        &self,
        py: Python<'_>,
        position: &Bound<'_, PyAny>,
        world_from_camera: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let position = arrays::vector3(position, "position")?;
        let rows = arrays::array_n_by(world_from_camera, "world_from_camera", 3)?;
        let rows = rows.as_array();
        if rows.nrows() != 3 {
            return Err(PyValueError::new_err(format!(
                "world_from_camera must have shape (3, 3), got ({}, 3)",
                rows.nrows()
            )));
        }
        let m = nalgebra::Matrix3::from_fn(|i, j| rows[[i, j]]);
        self.with(py, |p| p.add_scan_pose(position, &m))
            .map_err(PyErr::from)
    }

    /// Number of poses recorded with `add_scan_pose`.
    #[getter]
    fn n_scan_poses(&self, py: Python<'_>) -> usize {
        self.with(py, |p| p.scan_poses().len())
    }

    /// The visited (apple, bin) pairs, sorted.
    #[getter]
    fn visited(&self, py: Python<'_>) -> Vec<(usize, usize)> {
        self.with(py, |p| p.visited())
    }

    /// Camera positions (V, 3) of every visited view, in visiting order.
    #[getter]
    fn visited_positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rows: Vec<[f64; 3]> = self.with(py, |p| {
            p.visited_positions().iter().map(|v| (*v).into()).collect()
        });
        rows_to_numpy(py, &rows)
    }

    /// The (apple, bin) candidates the last `next_view` skipped because their line of sight was
    /// blocked, in the order tried (strategy "bins").
    #[getter]
    fn last_blocked(&self, py: Python<'_>) -> Vec<(usize, usize)> {
        self.with(py, |p| p.last_blocked().to_vec())
    }

    /// The views the last `next_view` skipped because they lie in the unseen canopy (in the
    /// order met; each marked visited).
    #[getter]
    fn last_canopy_rejections(&self, py: Python<'_>) -> Vec<View> {
        self.with(py, |p| {
            p.last_canopy_rejections()
                .iter()
                .copied()
                .map(View)
                .collect()
        })
    }

    /// The candidates of the last `next_view` with their scores.
    #[getter]
    fn last_candidates(&self, py: Python<'_>) -> Candidates {
        Candidates(self.with(py, |p| p.last_candidates().to_vec()))
    }

    /// The apple id of each sphere of the last `next_view` call.
    #[getter]
    fn last_assignment<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.with(py, |p| {
            p.last_assignment()
                .iter()
                .map(|&a| a as i64)
                .collect::<Vec<_>>()
        })
        .into_pyarray(py)
    }

    /// Number of known apples.
    #[getter]
    fn n_apples(&self, py: Python<'_>) -> usize {
        self.with(py, |p| p.n_apples())
    }

    /// Latest centre of every known apple (A, 3), by id.
    #[getter]
    fn apple_centers<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let centers = self.with(py, |p| p.apple_centers());
        rows_to_numpy(py, &centers)
    }

    /// Latest radius of every known apple (A,), by id.
    #[getter]
    fn apple_radii<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.with(py, |p| p.apple_radii()).into_pyarray(py)
    }

    /// Per-bin point counts (16,) of `apple` from the last call that saw it.
    fn bin_counts<'py>(
        &self,
        py: Python<'py>,
        apple: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let apple = small_int(apple, "apple", "a known apple id")?;
        let counts = self.with(py, |p| p.bin_counts(apple))?;
        Ok(counts_to_numpy(py, &counts))
    }

    /// Wall time of the last `next_view` in milliseconds (measured in Rust).
    #[getter]
    fn last_selection_ms(&self, py: Python<'_>) -> f64 {
        self.with(py, |p| p.last_selection_ms())
    }

    /// Where the time of the last "gain" selection went (`{"grid_ms": .., "score_ms": ..}`), or
    /// None after a call of another strategy.
    #[getter]
    fn last_gain_stages_ms<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(stages) = self.with(py, |p| p.last_gain_stages()) else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("grid_ms", stages.grid_ms)?;
        d.set_item("score_ms", stages.score_ms)?;
        Ok(Some(d))
    }

    /// A bin with at least this many points counts as seen.
    #[getter]
    fn min_points_per_bin(&self, py: Python<'_>) -> u64 {
        self.with(py, |p| p.config().min_points_per_bin)
    }

    /// The fraction of a fully observed bin's voxel means at which a bin counts as seen, or None
    /// (then `min_points_per_bin` decides).
    #[getter]
    fn min_bin_fill(&self, py: Python<'_>) -> Option<f64> {
        self.with(py, |p| p.config().min_bin_fill)
    }

    /// The strategy's name.
    #[getter]
    fn strategy(&self, py: Python<'_>) -> &'static str {
        self.with(py, |p| p.config().strategy.name())
    }

    /// Every setting by its keyword (for records such as result.json).
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.with(py, |p| *p.config());
        let d = PyDict::new(py);
        let limits = c.view.limits;
        d.set_item("strategy", c.strategy.name())?;
        d.set_item("toward_in_world", c.view.toward_in_world)?;
        d.set_item("shoulder_in_world", <[f64; 3]>::from(limits.shoulder()))?;
        d.set_item("reach_m", limits.reach_m())?;
        d.set_item("min_z_m", limits.min_z_m())?;
        d.set_item("standoff_m", c.view.standoff_m)?;
        d.set_item("min_points_per_bin", c.min_points_per_bin)?;
        d.set_item("min_bin_fill", c.min_bin_fill)?;
        d.set_item("canopy_margin_m", c.canopy_margin_m)?;
        d.set_item("seed", c.seed)?;
        d.set_item("hfov_rad", c.camera.hfov_rad)?;
        d.set_item("image_aspect", c.camera.image_aspect)?;
        d.set_item("far_m", c.camera.far_m)?;
        d.set_item("rays", (c.camera.rays_x, c.camera.rays_y))?;
        d.set_item("workspace_min_m", c.workspace.min())?;
        d.set_item("workspace_max_m", c.workspace.max())?;
        let g = c.gain;
        d.set_item("unknown_transmission", g.unknown_transmission)?;
        d.set_item("min_visibility", g.min_visibility)?;
        d.set_item("roi_margin_m", g.roi_margin_m)?;
        d.set_item("surface_weight", g.surface_weight)?;
        d.set_item("roi_weight", g.roi_weight)?;
        d.set_item("exploration_weight", g.exploration_weight)?;
        d.set_item("min_gain", g.min_gain)?;
        d.set_item("max_grid_cells", g.max_grid_cells)?;
        d.set_item("exploration_ray_stride", g.exploration_ray_stride)?;
        let k = c.candidates;
        d.set_item("roi_views_per_apple", k.roi_views_per_apple)?;
        d.set_item("roi_radius_range_m", k.roi_radius_range_m)?;
        d.set_item("cluster_distance_m", k.cluster_distance_m)?;
        d.set_item("frontier_views", k.frontier_views)?;
        d.set_item("frontier_standoff_m", k.frontier_standoff_m)?;
        d.set_item("clearance_m", k.clearance_m)?;
        d.set_item("visited_distance_m", k.visited_distance_m)?;
        Ok(d)
    }

    /// Forgets every apple, count and visited view and re-seeds (the settings stay).
    fn reset(&self, py: Python<'_>) {
        self.with(py, CorePlanner::reset);
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        self.with(py, |p| {
            format!(
                "NbvPlanner(strategy='{}', n_apples={}, n_visited={}, min_points_per_bin={})",
                p.config().strategy.name(),
                p.n_apples(),
                p.visited_positions().len(),
                p.config().min_points_per_bin
            )
        })
    }
}
