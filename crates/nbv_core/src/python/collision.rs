//! Bindings of [`crate::kinematics`] and [`crate::collision`]: `ArmModel`, `CollisionWorld`,
//! `ArmCollisionChecker`, `SweptVoxels`, `interpolate_path`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard, PoisonError};

use nalgebra::{Isometry3, Point3};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyAny, PyBool, PyList, PyTuple};

use super::arrays;
use super::errors::{detach, guarded};
use crate::collision::{
    self as core, ArmModel as CoreArm, CollisionWorld as CoreWorld, ContactOther, LinkShape,
    LinkShapeKind, OrientedBox, Rod, SweptVoxels as CoreSwept, WorldSpec,
};
use crate::kinematics::{
    check_joints, isometry_from_rows, ArmKinematics, FRAME_NAMES, N_FRAMES, N_JOINTS,
};

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ARM_FRAME_NAMES", PyTuple::new(m.py(), FRAME_NAMES)?)?;
    m.add_function(wrap_pyfunction!(interpolate_path, m)?)?;
    m.add_class::<ArmModel>()?;
    m.add_class::<CollisionWorld>()?;
    m.add_class::<ArmCollisionChecker>()?;
    m.add_class::<SweptVoxels>()?;
    Ok(())
}

/// Joints `(6,)` from anything array-like, with the argument's name in errors.
fn joints(obj: &Bound<'_, PyAny>, name: &'static str) -> PyResult<[f64; N_JOINTS]> {
    if let Ok(array) = obj.cast::<PyArray1<f64>>() {
        if let Ok(ro) = array.try_readonly() {
            if let Ok(slice) = ro.as_slice() {
                return guarded(|| check_joints(name, slice));
            }
        }
    }
    // a list or tuple of six floats (what a planner's state-validity callback passes) without
    // a NumPy array in between; anything else goes through NumPy as before
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        if let Ok(values) = obj.extract::<[f64; N_JOINTS]>() {
            return guarded(|| check_joints(name, &values));
        }
    }
    let array = arrays::array_1d(obj, name)?;
    let values = array.as_array().to_vec();
    if values.len() != N_JOINTS {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (6,) (one angle per joint, rad), got ({},)",
            values.len()
        )));
    }
    guarded(|| check_joints(name, &values))
}

/// Rows of joints `(K, 6)`.
fn joint_rows(obj: &Bound<'_, PyAny>, name: &'static str) -> PyResult<Vec<[f64; N_JOINTS]>> {
    let array = arrays::array_n_by(obj, name, N_JOINTS)?;
    let view = array.as_array();
    let mut out = Vec::with_capacity(view.nrows());
    for (i, row) in view.rows().into_iter().enumerate() {
        let q: [f64; N_JOINTS] = std::array::from_fn(|j| row[j]);
        if !q.iter().all(|v| v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "{name} must be finite, got row {i} = {q:?}"
            )));
        }
        out.push(q);
    }
    Ok(out)
}

/// A rigid 4x4 transform.
fn transform(obj: &Bound<'_, PyAny>, name: &'static str) -> PyResult<Isometry3<f64>> {
    let array = arrays::array_n_by(obj, name, 4).map_err(|_| {
        PyValueError::new_err(format!("{name} must be a (4, 4) homogeneous transform"))
    })?;
    let view = array.as_array();
    if view.nrows() != 4 {
        return Err(PyValueError::new_err(format!(
            "{name} must be a (4, 4) homogeneous transform, got shape ({}, 4)",
            view.nrows()
        )));
    }
    let rows: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| view[(i, j)]));
    guarded(|| isometry_from_rows(name, &rows))
}

fn isometry_to_rows(iso: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = iso.to_homogeneous();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

fn float_item(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<f64> {
    arrays::scalar(obj, what)
}

/// One entry of `shapes`: `(frame, kind, p0, p1, radius_m, (half_x_m, half_y_m))`.
fn link_shape(obj: &Bound<'_, PyAny>, i: usize) -> PyResult<LinkShape> {
    let bad = || {
        PyTypeError::new_err(format!(
            "shapes[{i}] must be a tuple (frame, kind, p0, p1, radius_m, (half_x_m, half_y_m)), \
             got {}",
            obj.repr()
                .map_or_else(|_| "?".to_string(), |r| r.to_string())
        ))
    };
    let tuple = obj.cast::<PyTuple>().map_err(|_| bad())?;
    if tuple.len() != 6 {
        return Err(bad());
    }
    let frame_obj = tuple.get_item(0)?;
    if frame_obj.is_instance_of::<PyBool>() {
        return Err(bad());
    }
    let frame: usize = frame_obj.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "shapes[{i}] frame must be an int in 0..{N_FRAMES}, got {frame_obj}"
        ))
    })?;
    let kind_name: String = tuple.get_item(1)?.extract().map_err(|_| bad())?;
    let p0 = arrays::vector3(&tuple.get_item(2)?, &format!("shapes[{i}] p0"))?;
    let p1 = arrays::vector3(&tuple.get_item(3)?, &format!("shapes[{i}] p1"))?;
    let radius_m = float_item(&tuple.get_item(4)?, &format!("shapes[{i}] radius_m"))?;
    let half_obj = tuple.get_item(5)?;
    let half: (f64, f64) = half_obj.extract().map_err(|_| bad())?;
    let kind = match kind_name.as_str() {
        "capsule" => LinkShapeKind::Capsule,
        "cylinder" => LinkShapeKind::Cylinder,
        "box" => LinkShapeKind::Box {
            half_x_m: half.0,
            half_y_m: half.1,
        },
        other => {
            return Err(PyValueError::new_err(format!(
                "shapes[{i}] kind must be 'capsule', 'cylinder' or 'box', got {other:?}"
            )))
        }
    };
    Ok(LinkShape {
        frame,
        kind,
        p0: Point3::from(p0),
        p1: Point3::from(p1),
        radius_m,
    })
}

/// The arm's kinematics (DH table of the `UR5e`) and collision primitives.
#[pyclass(module = "applenbv", frozen)]
pub(crate) struct ArmModel {
    inner: CoreArm,
}

#[pymethods]
impl ArmModel {
    #[new]
    #[pyo3(signature = (*, world_from_base, tool0_from_camera, shapes, self_link_pairs))]
    fn new(
        world_from_base: &Bound<'_, PyAny>,
        tool0_from_camera: &Bound<'_, PyAny>,
        shapes: &Bound<'_, PyAny>,
        self_link_pairs: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let base = transform(world_from_base, "world_from_base")?;
        let camera = transform(tool0_from_camera, "tool0_from_camera")?;
        let mut parsed = Vec::new();
        for (i, item) in shapes.try_iter()?.enumerate() {
            parsed.push(link_shape(&item?, i)?);
        }
        let mut pairs = Vec::new();
        for (k, item) in self_link_pairs.try_iter()?.enumerate() {
            let item = item?;
            let pair: (usize, usize) = item.extract().map_err(|_| {
                PyValueError::new_err(format!(
                    "self_link_pairs[{k}] must be a pair of frame indices (int, int), got {item}"
                ))
            })?;
            pairs.push(pair);
        }
        let inner = guarded(|| {
            let kin = ArmKinematics::ur5e(base, camera)?;
            CoreArm::new(kin, &parsed, &pairs)
        })?;
        Ok(Self { inner })
    }

    /// Number of collision primitives.
    #[getter]
    fn n_shapes(&self) -> usize {
        self.inner.shapes().len()
    }

    /// The self-collision frame pairs.
    #[getter]
    fn self_link_pairs(&self) -> Vec<(usize, usize)> {
        self.inner.self_link_pairs().to_vec()
    }

    /// `(P, 2, 3)` for each primitive the (min, max) corners of a box holding it on every row
    /// of `interpolate_path(waypoints, max_step_rad)`, grown by `margin_m`.
    #[pyo3(signature = (waypoints, max_step_rad, *, margin_m = None))]
    fn part_boxes_on_path<'py>(
        &self,
        py: Python<'py>,
        waypoints: &Bound<'py, PyAny>,
        max_step_rad: &Bound<'py, PyAny>,
        margin_m: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let rows = joint_rows(waypoints, "waypoints")?;
        let step = arrays::scalar(max_step_rad, "max_step_rad")?;
        let margin = margin_m.map_or(Ok(0.0), |m| arrays::scalar(m, "margin_m"))?;
        let boxes = detach(py, || self.inner.part_boxes_on_path(&rows, step, margin))?;
        let out = Array3::from_shape_fn((boxes.len(), 2, 3), |(p, k, a)| {
            if k == 0 {
                boxes[p].0[a]
            } else {
                boxes[p].1[a]
            }
        });
        Ok(out.into_pyarray(py))
    }

    /// `(9, 4, 4)` world poses of the frames at joints `q` (order of `ARM_FRAME_NAMES`).
    fn frames<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = joints(q, "q")?;
        let frames = self.inner.kinematics().frames(&q);
        let out = Array3::from_shape_fn((N_FRAMES, 4, 4), |(f, i, j)| {
            isometry_to_rows(&frames[f])[i][j]
        });
        Ok(out.into_pyarray(py))
    }

    /// `(4, 4)` camera pose (`OpenCV` optical frame) in the world at joints `q`.
    fn world_from_camera<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = joints(q, "q")?;
        let rows = isometry_to_rows(&self.inner.kinematics().world_from_camera(&q));
        Ok(Array2::from_shape_fn((4, 4), |(i, j)| rows[i][j]).into_pyarray(py))
    }

    /// Damped-least-squares iterations bringing the camera to `world_from_camera_target`.
    #[pyo3(signature = (world_from_camera_target, q0, *, max_iterations=100, damping=0.02, max_step_rad=0.5))]
    fn dls_polish<'py>(
        &self,
        py: Python<'py>,
        world_from_camera_target: &Bound<'py, PyAny>,
        q0: &Bound<'py, PyAny>,
        max_iterations: usize,
        damping: f64,
        max_step_rad: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let target = transform(world_from_camera_target, "world_from_camera_target")?;
        let q0 = joints(q0, "q0")?;
        for (name, value) in [("damping", damping), ("max_step_rad", max_step_rad)] {
            if !value.is_finite() || value <= 0.0 {
                return Err(PyValueError::new_err(format!(
                    "{name} must be a finite number > 0, got {value}"
                )));
            }
        }
        let q = detach(py, || {
            Ok(self.inner.kinematics().dls_polish(
                &target,
                &q0,
                max_iterations,
                damping,
                max_step_rad,
            ))
        })?;
        Ok(Array1::from(q.to_vec()).into_pyarray(py))
    }

    /// `(K, 6)` closed-form IK solutions (K <= 8) for the camera pose (`UR` arms).
    fn analytic_ik<'py>(
        &self,
        py: Python<'py>,
        world_from_camera_target: &Bound<'py, PyAny>,
        q_ref: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let target = transform(world_from_camera_target, "world_from_camera_target")?;
        let q_ref = joints(q_ref, "q_ref")?;
        let sols = detach(py, || {
            Ok(self.inner.kinematics().analytic_ik(&target, &q_ref))
        })?;
        let out = Array2::from_shape_fn((sols.len(), N_JOINTS), |(i, j)| sols[i][j]);
        Ok(out.into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!(
            "ArmModel(n_shapes={}, n_self_link_pairs={})",
            self.inner.shapes().len(),
            self.inner.self_link_pairs().len()
        )
    }
}

fn optional_points(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Vec<Point3<f64>>> {
    let Some(obj) = obj else {
        return Ok(Vec::new());
    };
    let array = arrays::points_n3(obj, name)?;
    Ok(array
        .as_array()
        .rows()
        .into_iter()
        .map(|r| Point3::new(r[0], r[1], r[2]))
        .collect())
}

fn optional_radii(obj: Option<&Bound<'_, PyAny>>, name: &str, n: usize) -> PyResult<Vec<f64>> {
    let values = match obj {
        Some(obj) => arrays::array_1d(obj, name)?.as_array().to_vec(),
        None => Vec::new(),
    };
    if values.len() != n {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape ({n},) (one radius per row), got ({},)",
            values.len()
        )));
    }
    Ok(values)
}

fn rods(
    starts: Option<&Bound<'_, PyAny>>,
    ends: Option<&Bound<'_, PyAny>>,
    radii: Option<&Bound<'_, PyAny>>,
    prefix: &str,
) -> PyResult<Vec<Rod>> {
    let starts = optional_points(starts, &format!("{prefix}_starts"))?;
    let ends = optional_points(ends, &format!("{prefix}_ends"))?;
    if ends.len() != starts.len() {
        return Err(PyValueError::new_err(format!(
            "{prefix}_ends must have shape ({}, 3) like {prefix}_starts, got ({}, 3)",
            starts.len(),
            ends.len()
        )));
    }
    let radii = optional_radii(radii, &format!("{prefix}_radii"), starts.len())?;
    Ok(starts
        .into_iter()
        .zip(ends)
        .zip(radii)
        .map(|((start, end), radius_m)| Rod {
            start,
            end,
            radius_m,
        })
        .collect())
}

fn oriented_boxes(
    poses: Option<&Bound<'_, PyAny>>,
    half_extents: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<OrientedBox>> {
    let half = optional_points(half_extents, "box_half_extents")?;
    let Some(poses) = poses else {
        if half.is_empty() {
            return Ok(Vec::new());
        }
        return Err(PyValueError::new_err(format!(
            "box_poses must have shape ({}, 4, 4) like box_half_extents, got None",
            half.len()
        )));
    };
    let mut out = Vec::with_capacity(half.len());
    let mut n_poses = 0usize;
    for (i, pose) in poses.try_iter()?.enumerate() {
        n_poses += 1;
        let iso = transform(&pose?, "box_poses")
            .map_err(|e| PyValueError::new_err(format!("box_poses[{i}]: {e}")))?;
        if let Some(h) = half.get(i) {
            out.push(OrientedBox {
                world_from_box: iso,
                half_extents_m: h.coords,
            });
        }
    }
    if n_poses != half.len() {
        return Err(PyValueError::new_err(format!(
            "box_half_extents must have shape ({n_poses}, 3) like box_poses, got ({}, 3)",
            half.len()
        )));
    }
    Ok(out)
}

/// Obstacles for `ArmCollisionChecker`: ground, spheres, capsules, cylinders, voxel cubes.
#[pyclass(module = "applenbv", frozen)]
pub(crate) struct CollisionWorld {
    inner: CoreWorld,
}

#[pymethods]
impl CollisionWorld {
    #[new]
    #[pyo3(signature = (
        *, ground_z_m=None, sphere_centers=None, sphere_radii=None, capsule_starts=None,
        capsule_ends=None, capsule_radii=None, cylinder_starts=None, cylinder_ends=None,
        cylinder_radii=None, box_poses=None, box_half_extents=None, voxel_centers=None,
        voxel_size_m=None
    ))]
    #[allow(clippy::too_many_arguments)] // the keyword-only Python constructor
    fn new(
        py: Python<'_>,
        ground_z_m: Option<&Bound<'_, PyAny>>,
        sphere_centers: Option<&Bound<'_, PyAny>>,
        sphere_radii: Option<&Bound<'_, PyAny>>,
        capsule_starts: Option<&Bound<'_, PyAny>>,
        capsule_ends: Option<&Bound<'_, PyAny>>,
        capsule_radii: Option<&Bound<'_, PyAny>>,
        cylinder_starts: Option<&Bound<'_, PyAny>>,
        cylinder_ends: Option<&Bound<'_, PyAny>>,
        cylinder_radii: Option<&Bound<'_, PyAny>>,
        box_poses: Option<&Bound<'_, PyAny>>,
        box_half_extents: Option<&Bound<'_, PyAny>>,
        voxel_centers: Option<&Bound<'_, PyAny>>,
        voxel_size_m: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let ground = ground_z_m
            .map(|g| arrays::scalar(g, "ground_z_m"))
            .transpose()?;
        let centers = optional_points(sphere_centers, "sphere_centers")?;
        let radii = optional_radii(sphere_radii, "sphere_radii", centers.len())?;
        let spheres: Vec<(Point3<f64>, f64)> = centers.into_iter().zip(radii).collect();
        let capsules = rods(capsule_starts, capsule_ends, capsule_radii, "capsule")?;
        let cylinders = rods(cylinder_starts, cylinder_ends, cylinder_radii, "cylinder")?;
        let boxes = oriented_boxes(box_poses, box_half_extents)?;
        let voxels = optional_points(voxel_centers, "voxel_centers")?;
        let size = voxel_size_m
            .map(|v| arrays::scalar(v, "voxel_size_m"))
            .transpose()?;
        if !voxels.is_empty() && size.is_none() {
            return Err(PyValueError::new_err(
                "voxel_size_m must be given (m, > 0) with voxel_centers",
            ));
        }
        let spec = WorldSpec {
            ground_z_m: ground,
            spheres: &spheres,
            capsules: &capsules,
            cylinders: &cylinders,
            boxes: &boxes,
            voxel_centers: &voxels,
            voxel_size_m: size.unwrap_or(0.0),
        };
        let inner = detach(py, || CoreWorld::new(&spec))?;
        Ok(Self { inner })
    }

    /// Height of the ground plane (m), or None.
    #[getter]
    fn ground_z_m(&self) -> Option<f64> {
        self.inner.ground_z_m()
    }

    /// Number of spheres.
    #[getter]
    fn n_spheres(&self) -> usize {
        self.inner.count(core::ObstacleKind::Sphere)
    }

    /// Number of capsules.
    #[getter]
    fn n_capsules(&self) -> usize {
        self.inner.count(core::ObstacleKind::Capsule)
    }

    /// Number of cylinders.
    #[getter]
    fn n_cylinders(&self) -> usize {
        self.inner.count(core::ObstacleKind::Cylinder)
    }

    /// Number of oriented boxes.
    #[getter]
    fn n_boxes(&self) -> usize {
        self.inner.count(core::ObstacleKind::Box)
    }

    /// Number of voxel cubes.
    #[getter]
    fn n_voxels(&self) -> usize {
        self.inner.count(core::ObstacleKind::Voxel)
    }

    /// Edge of the voxel cubes (m; 0 without voxels).
    #[getter]
    fn voxel_size_m(&self) -> f64 {
        self.inner.voxel_size_m()
    }

    fn __repr__(&self) -> String {
        format!(
            "CollisionWorld(ground_z_m={:?}, n_spheres={}, n_capsules={}, n_cylinders={}, \
             n_boxes={}, n_voxels={})",
            self.inner.ground_z_m(),
            self.n_spheres(),
            self.n_capsules(),
            self.n_cylinders(),
            self.n_boxes(),
            self.n_voxels()
        )
    }
}

/// `ArmModel` checked against a `CollisionWorld` (and itself).
#[pyclass(module = "applenbv", frozen)]
pub(crate) struct ArmCollisionChecker {
    inner: core::CollisionChecker,
    n_checks: AtomicU64,
}

impl ArmCollisionChecker {
    fn count(&self, n: usize) {
        self.n_checks.fetch_add(n as u64, Ordering::Relaxed);
    }
}

type PyContact = (usize, usize, &'static str, i64, f64);

#[pymethods]
impl ArmCollisionChecker {
    #[new]
    #[pyo3(signature = (arm, world, *, self_collision=true))]
    fn new(arm: &ArmModel, world: &CollisionWorld, self_collision: bool) -> Self {
        Self {
            inner: core::CollisionChecker::new(
                arm.inner.clone(),
                world.inner.clone(),
                self_collision,
            ),
            n_checks: AtomicU64::new(0),
        }
    }

    /// Configurations checked so far (single, batch and path checks).
    #[getter]
    fn n_checks(&self) -> u64 {
        self.n_checks.load(Ordering::Relaxed)
    }

    /// Whether self-collision is checked.
    #[getter]
    fn self_collision(&self) -> bool {
        self.inner.self_collision()
    }

    /// Whether joints `q` are free.
    fn is_valid(&self, py: Python<'_>, q: &Bound<'_, PyAny>) -> PyResult<bool> {
        let q = joints(q, "q")?;
        self.count(1);
        detach(py, || Ok(self.inner.is_valid(&q)))
    }

    /// `(N,)` bool: whether each row of `qs` `(N, 6)` is free.
    fn are_valid<'py>(
        &self,
        py: Python<'py>,
        qs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let rows = joint_rows(qs, "qs")?;
        self.count(rows.len());
        let out = detach(py, || Ok(self.inner.are_valid(&rows)))?;
        Ok(out.into_pyarray(py))
    }

    /// Whether the straight path `q0 -> q1` is free at steps of at most `resolution_rad`.
    fn path_is_valid(
        &self,
        py: Python<'_>,
        q0: &Bound<'_, PyAny>,
        q1: &Bound<'_, PyAny>,
        resolution_rad: &Bound<'_, PyAny>,
    ) -> PyResult<bool> {
        let q0 = joints(q0, "q0")?;
        let q1 = joints(q1, "q1")?;
        let resolution = arrays::scalar(resolution_rad, "resolution_rad")?;
        let (valid, n) = detach(py, || {
            let valid = self.inner.path_is_valid(&q0, &q1, resolution)?;
            Ok((valid, core::interpolate(&[q0, q1], resolution)?.len()))
        })?;
        self.count(n);
        Ok(valid)
    }

    /// Whether the motion `q0 -> q1` is free as OMPL's `DiscreteMotionValidator` checks it
    /// with `n_segments` segments (`q1`, then the states between in its bisection order).
    fn motion_is_valid(
        &self,
        py: Python<'_>,
        q0: &Bound<'_, PyAny>,
        q1: &Bound<'_, PyAny>,
        n_segments: u64,
    ) -> PyResult<bool> {
        let q0 = joints(q0, "q0")?;
        let q1 = joints(q1, "q1")?;
        let (valid, n) = detach(py, || self.inner.motion_is_valid(&q0, &q1, n_segments))?;
        self.count(n);
        Ok(valid)
    }

    /// Index of the first colliding row of `interpolate_path(waypoints, max_step_rad)`, or None.
    fn first_invalid_on_path(
        &self,
        py: Python<'_>,
        waypoints: &Bound<'_, PyAny>,
        max_step_rad: &Bound<'_, PyAny>,
    ) -> PyResult<Option<usize>> {
        let rows = joint_rows(waypoints, "waypoints")?;
        let step = arrays::scalar(max_step_rad, "max_step_rad")?;
        let (first, n) = detach(py, || {
            let first = self.inner.first_invalid_on_path(&rows, step)?;
            let n = match first {
                Some(i) => i + 1,
                None => core::interpolate(&rows, step)?.len(),
            };
            Ok((first, n))
        })?;
        self.count(n);
        Ok(first)
    }

    /// The collision at `q` as `(shape, frame, other_kind, other_index, distance_m)`, or None.
    fn first_contact(&self, py: Python<'_>, q: &Bound<'_, PyAny>) -> PyResult<Option<PyContact>> {
        let q = joints(q, "q")?;
        self.count(1);
        let contact = detach(py, || Ok(self.inner.first_contact(&q)))?;
        Ok(contact.map(|c| {
            let (kind, index) = match c.other {
                ContactOther::Ground => ("ground", -1),
                ContactOther::Obstacle { kind, index } => (kind.name(), index as i64),
                ContactOther::Arm { shape, .. } => ("arm", shape as i64),
            };
            (c.shape, c.frame, kind, index, c.distance_m)
        }))
    }

    /// Every obstacle intersected at `q`, as sorted `(kind, index)` pairs.
    fn touched_obstacles(
        &self,
        py: Python<'_>,
        q: &Bound<'_, PyAny>,
    ) -> PyResult<Vec<(&'static str, usize)>> {
        let q = joints(q, "q")?;
        self.count(1);
        let touched = detach(py, || Ok(self.inner.touched_obstacles(&q)))?;
        Ok(touched.into_iter().map(|(k, i)| (k.name(), i)).collect())
    }

    /// The union of `touched_obstacles` over `interpolate_path(waypoints, max_step_rad)`.
    fn touched_obstacles_on_path(
        &self,
        py: Python<'_>,
        waypoints: &Bound<'_, PyAny>,
        max_step_rad: &Bound<'_, PyAny>,
    ) -> PyResult<Vec<(&'static str, usize)>> {
        let rows = joint_rows(waypoints, "waypoints")?;
        let step = arrays::scalar(max_step_rad, "max_step_rad")?;
        let (touched, n) = detach(py, || {
            let n = core::interpolate(&rows, step)?.len();
            Ok((self.inner.touched_obstacles_on_path(&rows, step)?, n))
        })?;
        self.count(n);
        Ok(touched.into_iter().map(|(k, i)| (k.name(), i)).collect())
    }

    /// Smallest signed distance (m) from the arm to anything checked, capped at `max_distance_m`.
    #[pyo3(signature = (q, *, max_distance_m=1.0))]
    fn clearance_m(
        &self,
        py: Python<'_>,
        q: &Bound<'_, PyAny>,
        max_distance_m: f64,
    ) -> PyResult<f64> {
        let q = joints(q, "q")?;
        detach(py, || self.inner.clearance_m(&q, max_distance_m))
    }

    fn __repr__(&self) -> String {
        format!(
            "ArmCollisionChecker(n_shapes={}, self_collision={}, n_checks={})",
            self.inner.arm().shapes().len(),
            self.inner.self_collision(),
            self.n_checks()
        )
    }
}

/// The swept filter of one arm for voxel cubes of one edge (`crate::collision::SweptVoxels`):
/// remembered paths, and which registered voxel cubes the arm intersected on them.
#[pyclass(module = "applenbv", frozen)]
pub(crate) struct SweptVoxels {
    inner: Mutex<CoreSwept>,
}

impl SweptVoxels {
    /// The filter. Take it only with the GIL released (inside `detach`). A call that fails
    /// leaves it unchanged (its checks come first), so a poisoned lock still holds a valid one.
    fn lock(&self) -> MutexGuard<'_, CoreSwept> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

#[pymethods]
impl SweptVoxels {
    #[new]
    #[pyo3(signature = (arm, cube_m, step_rad, *, box_margin_m))]
    fn new(
        arm: &ArmModel,
        cube_m: &Bound<'_, PyAny>,
        step_rad: &Bound<'_, PyAny>,
        box_margin_m: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let cube = arrays::scalar(cube_m, "cube_m")?;
        let step = arrays::scalar(step_rad, "step_rad")?;
        let margin = arrays::scalar(box_margin_m, "box_margin_m")?;
        let inner = guarded(|| CoreSwept::new(arm.inner.clone(), cube, step, margin))?;
        Ok(Self {
            inner: Mutex::new(inner),
        })
    }

    /// Edge of the voxel cubes (m).
    #[getter]
    fn cube_m(&self, py: Python<'_>) -> PyResult<f64> {
        detach(py, || Ok(self.lock().cube_m()))
    }

    /// Paths remembered.
    #[getter]
    fn n_paths(&self, py: Python<'_>) -> PyResult<usize> {
        detach(py, || Ok(self.lock().n_paths()))
    }

    /// Distinct voxel centres registered.
    #[getter]
    fn n_voxels(&self, py: Python<'_>) -> PyResult<usize> {
        detach(py, || Ok(self.lock().n_voxels()))
    }

    /// Remember the path `waypoints` `(K, 6)` (rad).
    fn add_path(&self, py: Python<'_>, waypoints: &Bound<'_, PyAny>) -> PyResult<()> {
        let rows = joint_rows(waypoints, "waypoints")?;
        detach(py, || self.lock().add_path(&rows))
    }

    /// `(N,)` bool: whether the arm intersects each voxel cube (centres `(N, 3)`) on a
    /// remembered path or at joints `q`.
    #[pyo3(signature = (voxel_centers, q=None))]
    fn dropped<'py>(
        &self,
        py: Python<'py>,
        voxel_centers: &Bound<'py, PyAny>,
        q: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let centres = optional_points(Some(voxel_centers), "voxel_centers")?;
        let q = q.map(|q| joints(q, "q")).transpose()?;
        let out = detach(py, || self.lock().dropped(&centres, q.as_ref()))?;
        Ok(Array1::from(out).into_pyarray(py))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        detach(py, || {
            let f = self.lock();
            Ok(format!(
                "SweptVoxels(cube_m={}, n_paths={}, n_voxels={})",
                f.cube_m(),
                f.n_paths(),
                f.n_voxels()
            ))
        })
    }
}

/// `waypoints` `(K, 6)` densified so no joint moves more than `max_step_rad` between rows.
#[pyfunction]
fn interpolate_path<'py>(
    py: Python<'py>,
    waypoints: &Bound<'py, PyAny>,
    max_step_rad: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows = joint_rows(waypoints, "waypoints")?;
    let step = arrays::scalar(max_step_rad, "max_step_rad")?;
    let dense = detach(py, || core::interpolate(&rows, step))?;
    let out = Array2::from_shape_fn((dense.len(), N_JOINTS), |(i, j)| dense[i][j]);
    let array = out.into_pyarray(py);
    debug_assert!(array.is_c_contiguous());
    Ok(array)
}
