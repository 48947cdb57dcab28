//! Bindings of [`crate::voxel_map`]: `VoxelMap` and `ScanStats`, and the class ids.
//!
//! # Threads
//! A `VoxelMap` may be shared between Python threads: the map sits behind a read-write lock,
//! so calls that change it (`insert_scan`, `clear`) run one at a time and readers wait for
//! them (readers run side by side). The lock is only ever taken with the GIL released (inside
//! [`detach`]) and released before the GIL is taken back, so it cannot deadlock with the GIL.
//! Other core code that reads a map passed from Python (the planner) borrows it through
//! [`PyVoxelMap::read`] under the same rule.

use std::path::PathBuf;
use std::sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyAny, PyBool, PyString};

use super::arrays::{points_n3, scalar, vector3};
use super::errors::{detach, guarded};
use crate::voxel_map::{self as core, Label, RayMode, VoxelMapParams, N_CLASSES};
use crate::NbvError as CoreError;

/// What one `VoxelMap.insert_scan` did.
#[pyclass(name = "ScanStats", module = "applenbv", frozen, eq, get_all)]
#[allow(clippy::struct_field_names)] // the `n_` names are the Python API
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct PyScanStats {
    /// Rows in the input, skipped ones included.
    n_points: u64,
    /// Rows skipped because a coordinate was NaN or infinite.
    n_skipped_nonfinite: u64,
    /// Rays cut at the maximum range.
    n_truncated: u64,
    /// Distinct voxels that received a hit.
    n_hit_voxels: u64,
    /// Distinct voxels that received a miss.
    n_miss_voxels: u64,
}

#[pymethods]
impl PyScanStats {
    fn __repr__(&self) -> String {
        format!(
            "ScanStats(n_points={}, n_skipped_nonfinite={}, n_truncated={}, n_hit_voxels={}, \
             n_miss_voxels={})",
            self.n_points,
            self.n_skipped_nonfinite,
            self.n_truncated,
            self.n_hit_voxels,
            self.n_miss_voxels
        )
    }
}

impl From<core::ScanStats> for PyScanStats {
    fn from(s: core::ScanStats) -> Self {
        Self {
            n_points: s.n_points,
            n_skipped_nonfinite: s.n_skipped_nonfinite,
            n_truncated: s.n_truncated,
            n_hit_voxels: s.n_hit_voxels,
            n_miss_voxels: s.n_miss_voxels,
        }
    }
}

/// Probabilistic occupancy map on a sparse voxel grid, updated like `OctoMap`, with class
/// evidence per voxel. Safe to share between threads (see the module docs).
#[pyclass(name = "VoxelMap", module = "applenbv", frozen)]
pub(crate) struct PyVoxelMap {
    inner: RwLock<core::VoxelMap>,
    /// A copy of the parameters (they never change), read without the lock.
    params: VoxelMapParams,
}

impl PyVoxelMap {
    fn from_map(map: core::VoxelMap) -> Self {
        Self {
            params: *map.params(),
            inner: RwLock::new(map),
        }
    }

    /// The map, for reading. Take it only with the GIL released (inside `detach`) and drop it
    /// before the GIL is taken back. A panic in an earlier call (a bug, reported as
    /// `RuntimeError`) happens before a map changes, so a poisoned lock still holds a valid map.
    pub(crate) fn read(&self) -> RwLockReadGuard<'_, core::VoxelMap> {
        self.inner.read().unwrap_or_else(PoisonError::into_inner)
    }

    fn write(&self) -> RwLockWriteGuard<'_, core::VoxelMap> {
        self.inner.write().unwrap_or_else(PoisonError::into_inner)
    }
}

fn rows(array: &numpy::PyReadonlyArray2<'_, f64>) -> PyResult<Vec<[f64; 3]>> {
    let flat = array.as_slice()?;
    Ok(flat
        .chunks_exact(3)
        .map(|c| match *c {
            [x, y, z] => [x, y, z],
            _ => [f64::NAN; 3],
        })
        .collect())
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "?".to_string(), |n| n.to_string())
}

/// An integer argument: a Python int or anything with `__index__` (numpy integers), not a bool.
fn index_arg(obj: &Bound<'_, PyAny>, name: &str, expected: &str) -> PyResult<i128> {
    if obj.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{name} must be {expected}, got a bool"
        )));
    }
    let index = obj.call_method0("__index__").map_err(|_| {
        PyTypeError::new_err(format!("{name} must be {expected}, got {}", type_name(obj)))
    })?;
    // Beyond i128 is out of every range we accept.
    Ok(index.extract::<i128>().unwrap_or(i128::MAX))
}

fn max_voxels_arg(obj: &Bound<'_, PyAny>) -> PyResult<u64> {
    let v = index_arg(obj, "max_voxels", "an int")?;
    match u64::try_from(v) {
        Ok(v) if (1..=core::MAX_VOXELS_LIMIT).contains(&v) => Ok(v),
        _ => Err(CoreError::invalid(
            "max_voxels",
            format!(
                "must be an int in 1..={}, got {obj}",
                core::MAX_VOXELS_LIMIT
            ),
        )
        .into()),
    }
}

fn label_arg(obj: Option<&Bound<'_, PyAny>>, name: &'static str) -> PyResult<Option<Label>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let v = index_arg(obj, name, "a class id (an int)")?;
    match u8::try_from(v) {
        Ok(l) if usize::from(l) < N_CLASSES => Ok(Some(l)),
        _ => Err(CoreError::invalid(
            name,
            format!(
                "must be a class id in 0..{} (0 other, 1 apple), got {obj}",
                N_CLASSES - 1
            ),
        )
        .into()),
    }
}

/// The `rays` argument: `"grouped"`, `"per_point"` or `"per_voxel"`; anything else (`None` included) is an
/// error that says what is accepted.
#[derive(Clone, Copy)]
struct Rays(RayMode);

impl FromPyObject<'_, '_> for Rays {
    type Error = PyErr;

    fn extract(obj: pyo3::Borrowed<'_, '_, PyAny>) -> PyResult<Self> {
        let expected = "rays must be 'grouped', 'per_point' or 'per_voxel'";
        let Ok(text) = obj.cast::<PyString>() else {
            return Err(PyTypeError::new_err(format!(
                "{expected} (a str), got {} of type {}",
                obj.repr()
                    .map_or_else(|_| "?".to_string(), |r| r.to_string()),
                type_name(&obj)
            )));
        };
        match text.to_str()? {
            "grouped" => Ok(Self(RayMode::Grouped)),
            "per_point" => Ok(Self(RayMode::PerPoint)),
            "per_voxel" => Ok(Self(RayMode::PerVoxel)),
            other => Err(PyValueError::new_err(format!("{expected}, got {other:?}"))),
        }
    }
}

/// The `labels` argument: `None`, or a 1-D integer array with one class id per point.
fn labels_arg(obj: Option<&Bound<'_, PyAny>>, n_points: usize) -> PyResult<Option<Vec<Label>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let expected = format!(
        "a 1-D integer array (uint8) of class ids in 0..{}, one per point",
        N_CLASSES - 1
    );
    let values: Vec<i64> = if let Ok(a) = obj.cast::<PyArray1<u8>>() {
        a.readonly()
            .as_array()
            .iter()
            .map(|&v| i64::from(v))
            .collect()
    } else {
        let np = obj.py().import("numpy")?;
        let array = np.call_method1("asarray", (obj,)).map_err(|err| {
            PyTypeError::new_err(format!(
                "labels must be {expected}; could not convert: {err}"
            ))
        })?;
        let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
        let ndim: usize = array.getattr("ndim")?.extract()?;
        // An empty list has dtype float64: accept it as no labels for no points.
        let empty: bool = array.getattr("size")?.extract::<usize>()? == 0 && ndim == 1;
        if !empty && !matches!(kind.as_str(), "i" | "u") {
            let dtype = array.getattr("dtype")?.str()?.to_string();
            return Err(PyTypeError::new_err(format!(
                "labels must be {expected}, got dtype {dtype}"
            )));
        }
        if ndim != 1 {
            let shape = array.getattr("shape")?.str()?.to_string();
            return Err(PyValueError::new_err(format!(
                "labels must be {expected}, got shape {shape}"
            )));
        }
        let array = np.call_method1("ascontiguousarray", (array, "int64"))?;
        let array = array.cast_into::<PyArray1<i64>>()?;
        let values = array.readonly().as_slice()?.to_vec();
        values
    };
    if values.len() != n_points {
        return Err(CoreError::invalid(
            "labels",
            format!(
                "must have one class id per row of points_in_world ({n_points}), got {}",
                values.len()
            ),
        )
        .into());
    }
    values
        .iter()
        .enumerate()
        .map(|(row, &v)| {
            u8::try_from(v)
                .ok()
                .filter(|&l| usize::from(l) < N_CLASSES)
                .ok_or_else(|| {
                    CoreError::invalid(
                        "labels",
                        format!(
                            "row {row} = {v} is not a class id; class ids are 0..{} (0 other, \
                             1 apple)",
                            N_CLASSES - 1
                        ),
                    )
                    .into()
                })
        })
        .collect::<PyResult<Vec<Label>>>()
        .map(Some)
}

fn box_arg(
    lo: Option<&Bound<'_, PyAny>>,
    hi: Option<&Bound<'_, PyAny>>,
) -> PyResult<Option<([f64; 3], [f64; 3])>> {
    let lo = lo.filter(|o| !o.is_none());
    let hi = hi.filter(|o| !o.is_none());
    match (lo, hi) {
        (None, None) => Ok(None),
        (Some(lo), Some(hi)) => Ok(Some((vector3(lo, "box_min_m")?, vector3(hi, "box_max_m")?))),
        (Some(_), None) => Err(PyValueError::new_err(
            "box_max_m must be given with box_min_m (both or neither), got only box_min_m",
        )),
        (None, Some(_)) => Err(PyValueError::new_err(
            "box_min_m must be given with box_max_m (both or neither), got only box_max_m",
        )),
    }
}

fn keys_array<'py>(
    py: Python<'py>,
    keys: &[core::VoxelKey],
) -> PyResult<Bound<'py, PyArray2<i64>>> {
    let flat: Vec<i64> = keys.iter().flat_map(|k| k.map(i64::from)).collect();
    flat.into_pyarray(py).reshape([keys.len(), 3])
}

fn f64_rows_array(py: Python<'_>, rows: Vec<f64>, n: usize) -> PyResult<Bound<'_, PyArray2<f64>>> {
    rows.into_pyarray(py).reshape([n, 3])
}

#[pymethods]
impl PyVoxelMap {
    /// Voxel state: never observed.
    #[classattr]
    const UNKNOWN: i8 = core::VoxelState::Unknown as i8;
    /// Voxel state: observed, not occupied.
    #[classattr]
    const FREE: i8 = core::VoxelState::Free as i8;
    /// Voxel state: occupancy probability above the threshold.
    #[classattr]
    const OCCUPIED: i8 = core::VoxelState::Occupied as i8;

    #[new]
    #[pyo3(signature = (voxel_size_m = None, *, prob_hit = None, prob_miss = None,
        clamp_min = None, clamp_max = None, occupancy_threshold = None, max_voxels = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        voxel_size_m: Option<&Bound<'_, PyAny>>,
        prob_hit: Option<&Bound<'_, PyAny>>,
        prob_miss: Option<&Bound<'_, PyAny>>,
        clamp_min: Option<&Bound<'_, PyAny>>,
        clamp_max: Option<&Bound<'_, PyAny>>,
        occupancy_threshold: Option<&Bound<'_, PyAny>>,
        max_voxels: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let d = VoxelMapParams::default();
        let f = |obj: Option<&Bound<'_, PyAny>>, name: &str, default: f64| {
            obj.map_or(Ok(default), |o| scalar(o, name))
        };
        let params = VoxelMapParams {
            voxel_size_m: f(voxel_size_m, "voxel_size_m", d.voxel_size_m)?,
            prob_hit: f(prob_hit, "prob_hit", d.prob_hit)?,
            prob_miss: f(prob_miss, "prob_miss", d.prob_miss)?,
            clamp_min: f(clamp_min, "clamp_min", d.clamp_min)?,
            clamp_max: f(clamp_max, "clamp_max", d.clamp_max)?,
            occupancy_threshold: f(
                occupancy_threshold,
                "occupancy_threshold",
                d.occupancy_threshold,
            )?,
            max_voxels: max_voxels.map_or(Ok(d.max_voxels), max_voxels_arg)?,
        };
        let inner = guarded(|| core::VoxelMap::with_params(params))?;
        Ok(Self::from_map(inner))
    }

    /// Integrates one scan and returns what it did.
    #[pyo3(signature = (points_in_world, sensor_origin_in_world, *, labels = None,
        max_range_m = None, rays = Rays(RayMode::Grouped)),
        text_signature = "(self, points_in_world, sensor_origin_in_world, *, labels=None, \
            max_range_m=None, rays='grouped')")]
    fn insert_scan(
        &self,
        py: Python<'_>,
        points_in_world: &Bound<'_, PyAny>,
        sensor_origin_in_world: &Bound<'_, PyAny>,
        labels: Option<&Bound<'_, PyAny>>,
        max_range_m: Option<&Bound<'_, PyAny>>,
        rays: Rays,
    ) -> PyResult<PyScanStats> {
        let mode = rays.0;
        let points = points_n3(points_in_world, "points_in_world")?;
        let origin = vector3(sensor_origin_in_world, "sensor_origin_in_world")?;
        let max_range = match max_range_m {
            Some(obj) if !obj.is_none() => Some(scalar(obj, "max_range_m")?),
            _ => None,
        };
        let n_points = points.shape()[0];
        let labels = labels_arg(labels, n_points)?;
        let points = rows(&points)?;
        detach(py, || {
            self.write()
                .insert_scan_labelled(&points, labels.as_deref(), origin, max_range, mode)
        })
        .map(PyScanStats::from)
    }

    /// Keys of the occupied voxels (of class `label` if given), sorted, shape (K, 3) int64.
    #[pyo3(signature = (label = None))]
    fn occupied_keys<'py>(
        &self,
        py: Python<'py>,
        label: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let label = label_arg(label, "label")?;
        let keys = detach(py, || {
            let map = self.read();
            Ok(match label {
                None => map.occupied_keys(),
                Some(l) => map
                    .occupied_of_class(Some(l))
                    .into_iter()
                    .map(|v| v.key)
                    .collect(),
            })
        })?;
        keys_array(py, &keys)
    }

    /// Keys of the free voxels, sorted, shape (F, 3) int64.
    fn free_keys<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let keys = detach(py, || Ok(self.read().free_keys()))?;
        keys_array(py, &keys)
    }

    /// Centres of the occupied voxels (same order as `occupied_keys`), shape (K, 3).
    #[pyo3(signature = (label = None))]
    fn occupied_centers<'py>(
        &self,
        py: Python<'py>,
        label: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let label = label_arg(label, "label")?;
        let occ = detach(py, || Ok(self.read().occupied_of_class(label)))?;
        let n = occ.len();
        f64_rows_array(py, occ.iter().flat_map(|v| v.center).collect(), n)
    }

    /// Means of the raw endpoints in the occupied voxels (same order), shape (K, 3).
    #[pyo3(signature = (label = None))]
    fn occupied_point_means<'py>(
        &self,
        py: Python<'py>,
        label: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let label = label_arg(label, "label")?;
        let occ = detach(py, || Ok(self.read().occupied_of_class(label)))?;
        let n = occ.len();
        f64_rows_array(py, occ.iter().flat_map(|v| v.point_mean).collect(), n)
    }

    /// Number of raw endpoints in each occupied voxel (same order), shape (K,) int64.
    #[pyo3(signature = (label = None))]
    fn occupied_hit_counts<'py>(
        &self,
        py: Python<'py>,
        label: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let label = label_arg(label, "label")?;
        let occ = detach(py, || Ok(self.read().occupied_of_class(label)))?;
        let counts: Vec<i64> = occ
            .iter()
            .map(|v| i64::try_from(v.hit_count).unwrap_or(i64::MAX))
            .collect();
        Ok(counts.into_pyarray(py))
    }

    /// Class of each occupied voxel (same order as `occupied_keys()`), shape (K,) uint8.
    fn occupied_labels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u8>>> {
        let occ = detach(py, || Ok(self.read().occupied()))?;
        let labels: Vec<u8> = occ.iter().map(|v| v.class).collect();
        Ok(labels.into_pyarray(py))
    }

    /// Probability of the class of each occupied voxel (same order), shape (K,) float64.
    fn occupied_label_probabilities<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let occ = detach(py, || Ok(self.read().occupied()))?;
        let p: Vec<f64> = occ.iter().map(|v| v.class_probability).collect();
        Ok(p.into_pyarray(py))
    }

    /// Hit counts per class of each occupied voxel (same order), shape (K, `N_CLASSES`) int64.
    fn occupied_class_counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let occ = detach(py, || Ok(self.read().occupied()))?;
        let n = occ.len();
        let flat: Vec<i64> = occ
            .iter()
            .flat_map(|v| v.class_counts.map(i64::from))
            .collect();
        flat.into_pyarray(py).reshape([n, N_CLASSES])
    }

    /// Keys of the never-observed cells within `margin_m` of an occupied voxel, sorted.
    fn unknown_near_occupied<'py>(
        &self,
        py: Python<'py>,
        margin_m: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let margin = scalar(margin_m, "margin_m")?;
        let keys = detach(py, || self.read().unknown_near_occupied(margin))?;
        keys_array(py, &keys)
    }

    /// Whether each point's cell is one of `unknown_near_occupied(margin_m)`'s, (N,) bool.
    fn unknown_near_occupied_at<'py>(
        &self,
        py: Python<'py>,
        points_in_world: &Bound<'py, PyAny>,
        margin_m: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let points = points_n3(points_in_world, "points_in_world")?;
        let points = rows(&points)?;
        let margin = scalar(margin_m, "margin_m")?;
        let inside = detach(py, || self.read().unknown_near_occupied_at(&points, margin))?;
        Ok(inside.into_pyarray(py))
    }

    /// Keys of the region of interest around the occupied voxels of class `label`, sorted.
    #[pyo3(signature = (margin_m, *, label = None))]
    fn region_of_interest<'py>(
        &self,
        py: Python<'py>,
        margin_m: &Bound<'py, PyAny>,
        label: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let margin = scalar(margin_m, "margin_m")?;
        let label = label_arg(label, "label")?.unwrap_or(core::LABEL_APPLE);
        let keys = detach(py, || self.read().region_of_interest(label, margin))?;
        keys_array(py, &keys)
    }

    /// Keys of the frontier voxels (free, next to unknown), optionally inside a box, sorted.
    #[pyo3(signature = (*, box_min_m = None, box_max_m = None))]
    fn frontier_keys<'py>(
        &self,
        py: Python<'py>,
        box_min_m: Option<&Bound<'py, PyAny>>,
        box_max_m: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let within = box_arg(box_min_m, box_max_m)?;
        let keys = detach(py, || self.read().frontier_keys(within))?;
        keys_array(py, &keys)
    }

    /// State of the voxel containing each point: UNKNOWN, FREE or OCCUPIED, shape (N,) int8.
    fn query<'py>(
        &self,
        py: Python<'py>,
        points_in_world: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<i8>>> {
        let points = points_n3(points_in_world, "points_in_world")?;
        let points = rows(&points)?;
        let states = detach(py, || {
            Ok(self
                .read()
                .query(&points)
                .into_iter()
                .map(|s| s as i8)
                .collect::<Vec<i8>>())
        })?;
        Ok(states.into_pyarray(py))
    }

    /// Number of never-observed voxels each ray from `origin` to an endpoint passes through.
    fn count_unknown_along_rays<'py>(
        &self,
        py: Python<'py>,
        origin: &Bound<'py, PyAny>,
        endpoints: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let origin = vector3(origin, "origin")?;
        let endpoints = points_n3(endpoints, "endpoints")?;
        let endpoints = rows(&endpoints)?;
        let counts = detach(py, || {
            self.read()
                .count_unknown_along_rays(origin, &endpoints)
                .map(|c| {
                    c.into_iter()
                        .map(|v| i64::try_from(v).unwrap_or(i64::MAX))
                        .collect::<Vec<i64>>()
                })
        })?;
        Ok(counts.into_pyarray(py))
    }

    /// Removes every voxel; the parameters stay.
    fn clear(&self, py: Python<'_>) -> PyResult<()> {
        detach(py, || {
            self.write().clear();
            Ok(())
        })
    }

    /// Saves the map to a binary file (format in the module docs).
    #[allow(clippy::needless_pass_by_value)] // pyo3 extracts an owned PathBuf
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        detach(py, || self.read().save(&path))
    }

    /// Loads a map written by `save`.
    #[staticmethod]
    #[allow(clippy::needless_pass_by_value)] // pyo3 extracts an owned PathBuf
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = detach(py, || core::VoxelMap::load(&path))?;
        Ok(Self::from_map(inner))
    }

    /// Number of observed voxels.
    #[getter]
    fn n_voxels(&self, py: Python<'_>) -> PyResult<usize> {
        detach(py, || Ok(self.read().n_voxels()))
    }

    /// Number of occupied voxels.
    #[getter]
    fn n_occupied(&self, py: Python<'_>) -> PyResult<usize> {
        detach(py, || Ok(self.read().n_occupied()))
    }

    /// Number of free voxels.
    #[getter]
    fn n_free(&self, py: Python<'_>) -> PyResult<usize> {
        detach(py, || Ok(self.read().n_free()))
    }

    /// Estimated memory of the map in bytes.
    #[getter]
    fn memory_bytes(&self, py: Python<'_>) -> PyResult<usize> {
        detach(py, || Ok(self.read().memory_bytes()))
    }

    /// Edge length of a voxel in metres.
    #[getter]
    fn voxel_size_m(&self) -> f64 {
        self.params.voxel_size_m
    }

    /// Occupancy probability of a hit.
    #[getter]
    fn prob_hit(&self) -> f64 {
        self.params.prob_hit
    }

    /// Occupancy probability of a miss.
    #[getter]
    fn prob_miss(&self) -> f64 {
        self.params.prob_miss
    }

    /// Lower clamping bound of the probability.
    #[getter]
    fn clamp_min(&self) -> f64 {
        self.params.clamp_min
    }

    /// Upper clamping bound of the probability.
    #[getter]
    fn clamp_max(&self) -> f64 {
        self.params.clamp_max
    }

    /// Probability above which a voxel is occupied.
    #[getter]
    fn occupancy_threshold(&self) -> f64 {
        self.params.occupancy_threshold
    }

    /// Most voxels the map may hold.
    #[getter]
    fn max_voxels(&self) -> u64 {
        self.params.max_voxels
    }

    fn __len__(&self, py: Python<'_>) -> PyResult<usize> {
        detach(py, || Ok(self.read().n_voxels()))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let (n_voxels, n_occupied, memory) = detach(py, || {
            let map = self.read();
            Ok((map.n_voxels(), map.n_occupied(), map.memory_bytes()))
        })?;
        Ok(format!(
            "VoxelMap(voxel_size_m={}, n_voxels={n_voxels}, n_occupied={n_occupied}, n_free={}, \
             memory_bytes={memory})",
            self.params.voxel_size_m,
            n_voxels - n_occupied,
        ))
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVoxelMap>()?;
    m.add_class::<PyScanStats>()?;
    m.add("LABEL_OTHER", core::LABEL_OTHER)?;
    m.add("LABEL_APPLE", core::LABEL_APPLE)?;
    m.add("N_CLASSES", N_CLASSES)?;
    Ok(())
}
