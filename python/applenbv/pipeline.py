"""The per-scan estimation pipeline: perceived scan → map → fit → estimates → next view.

One :class:`Estimator` holds the :class:`applenbv.VoxelMap`, the latest sphere fit and
(optionally) a planner. The episode feeds it the scans of the simulated world; ``applenbv
estimate`` and the ROS node feed it recorded or live scans the same way::

    estimator = Estimator(voxel_size_m=0.01, robot_base=(0, 0, 0), planner=planner)
    for scan in scans:
        estimator.add_scan(scan)
        view = estimator.next_view(camera_position, camera_world_from_camera)
    apples = estimator.estimates()

Classes of points
    Every point of a scan carries a class (``labels``: :data:`~applenbv.LABEL_OTHER` or
    :data:`~applenbv.LABEL_APPLE`). Every point goes into the map with its class, so the map holds
    the whole scene (leaves and branches block the planners' rays and the arm's moves); the fit
    uses the apple-class voxels only (a voxel's class is the majority of its hits).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from applenbv._core import LABEL_APPLE, LABEL_OTHER, Sphere, VoxelMap, bin_counts, fit_spheres
from applenbv.geometry import FloatArray, IntArray
from applenbv.planners.base import Planner, PlannerState, ViewRequest
from applenbv.planners.safety import (
    unknown_canopy_centers,
    unknown_canopy_centers_with_exempt_ends,
)
from applenbv.protocols import PerceivedObstacles, ScanLike

__all__ = [
    "LABEL_APPLE",
    "LABEL_OTHER",
    "AppleEstimate",
    "Estimator",
    "ScanUpdate",
    "apple_estimates",
    "sphere_labels_of",
]

#: Default radius gate of the sphere fitter (m).
DEFAULT_RADIUS_RANGE_M = (0.025, 0.06)
#: Default margin added to every fitted sphere for collision checking (m), the seed's 2 cm.
OBSTACLE_PADDING_M = 0.02


@dataclass(frozen=True, eq=False)
class AppleEstimate:
    """One estimated apple.

    Attributes
    ----------
    center : numpy.ndarray
        ``(3,)`` centre (m): the sphere's, or the spheroid's when that gave the size.
    diameter_m : float
        Estimated (caliper) diameter (m).
    volume_m3 : float
        Estimated volume (m³).
    n_points : int
        Inliers (occupied voxel point means) of the model.
    rms_m : float
        RMS distance of the inliers to the model's surface (m).
    bin_counts : numpy.ndarray
        ``(16,)`` inliers per bin (bins face the robot base).
    model : str
        The shape model that gave the size: ``"sphere"`` or ``"spheroid"`` (the fitter's
        :attr:`applenbv.Sphere.model`).
    diameter_ci_m, volume_ci_m3 : tuple of float or None
        ``(low, high)`` 95 % intervals of the diameter and the volume where the fit provides
        them (:attr:`applenbv.Sphere.diameter_ci95_m`, :attr:`~applenbv.Sphere.volume_ci95_m3`).
    """

    center: FloatArray
    diameter_m: float
    volume_m3: float
    n_points: int
    rms_m: float
    bin_counts: IntArray
    model: str = "sphere"
    diameter_ci_m: tuple[float, float] | None = None
    volume_ci_m3: tuple[float, float] | None = None

    @property
    def radius_m(self) -> float:
        """Half the diameter (m): the radius of a sphere of that diameter."""
        return 0.5 * self.diameter_m

    def to_json(self) -> dict[str, object]:
        """The estimate as a JSON-ready dict (the ``apples`` entries of result.json)."""
        return {
            "center": [float(v) for v in self.center],
            "diameter_m": self.diameter_m,
            "volume_m3": self.volume_m3,
            "model": self.model,
            "diameter_ci_m": None if self.diameter_ci_m is None else list(self.diameter_ci_m),
            "volume_ci_m3": None if self.volume_ci_m3 is None else list(self.volume_ci_m3),
            "n_points": self.n_points,
            "rms_m": self.rms_m,
            "bin_counts": [int(c) for c in self.bin_counts],
        }


def apple_estimates(
    points: FloatArray, spheres: Sequence[Sphere], robot_base: npt.ArrayLike
) -> list[AppleEstimate]:
    """The fitted spheres as apple estimates, with their inlier and bin counts.

    Parameters
    ----------
    points : numpy.ndarray
        ``(N, 3)`` the fitter's input.
    spheres : sequence of Sphere
        Fitted spheres (inlier indices into ``points``).
    robot_base : array_like
        ``(3,)`` robot base; bins face it.

    Returns
    -------
    list of AppleEstimate
        One per sphere, same order, sized by the fit's model (sphere or spheroid) with its
        95 % intervals.
    """
    toward = np.asarray(robot_base, dtype=np.float64).reshape(3)
    out = []
    for sphere in spheres:
        inliers = np.asarray(sphere.inlier_indices, dtype=np.int64)
        spheroid = sphere.spheroid if sphere.model == "spheroid" else None
        center = np.asarray(
            sphere.center if spheroid is None else spheroid.center, dtype=np.float64
        )
        d_low, d_high = sphere.diameter_ci95_m
        v_low, v_high = sphere.volume_ci95_m3
        out.append(
            AppleEstimate(
                center=center,
                diameter_m=float(sphere.diameter_m),
                volume_m3=float(sphere.volume_m3),
                n_points=len(inliers),
                rms_m=float(sphere.rms_m),
                bin_counts=np.asarray(bin_counts(points[inliers], center, toward), dtype=np.int64),
                model=str(sphere.model),
                diameter_ci_m=(float(d_low), float(d_high)),
                volume_ci_m3=(float(v_low), float(v_high)),
            )
        )
    return out


def sphere_labels_of(spheres: Sequence[Sphere], n_points: int) -> IntArray:
    """Per-point sphere index (-1 for outliers; a later sphere wins a shared point)."""
    labels = np.full(n_points, -1, dtype=np.int64)
    for i, sphere in enumerate(spheres):
        labels[np.asarray(sphere.inlier_indices, dtype=np.int64)] = i
    return labels


@dataclass(frozen=True)
class ScanUpdate:
    """What one :meth:`Estimator.add_scan` did.

    Attributes
    ----------
    n_raw_points : int
        Points in the scan (every class).
    n_apple_points : int
        Of them, apple points.
    n_points_added : int
        New occupied voxels (may be negative if misses cleared voxels).
    integration_ms, fitting_ms : float
        Wall time of the map update and of the fit (ms).
    """

    n_raw_points: int
    n_apple_points: int
    n_points_added: int
    integration_ms: float
    fitting_ms: float


class Estimator:
    """The map, the fit and the planner of one scanning session.

    Parameters
    ----------
    voxel_size_m : float
        Voxel size of the map (m), default 0.01.
    radius_range_m : tuple of float
        Radius gate of the sphere fitter (m), default (0.025, 0.06).
    seed : int
        Seed of the fitter (every fit uses it: same scans, same spheres), default 0.
    max_range_m : float or None
        Points farther than this from the sensor are truncated in the map (m); ``None``: none.
    robot_base : array_like
        ``(3,)`` robot base in world (m); the bins of the estimates face it.
    planner : Planner, optional
        The planner asked by :meth:`next_view`.

    Raises
    ------
    ValueError
        If the voxel size is not positive.
    """

    def __init__(
        self,
        voxel_size_m: float = 0.01,
        *,
        radius_range_m: tuple[float, float] = DEFAULT_RADIUS_RANGE_M,
        seed: int = 0,
        max_range_m: float | None = None,
        robot_base: npt.ArrayLike = (0.0, 0.0, 0.0),
        planner: Planner | None = None,
    ) -> None:
        if not voxel_size_m > 0.0:
            raise ValueError(f"voxel_size_m must be positive, got {voxel_size_m}")
        self._map = VoxelMap(voxel_size_m)
        self._radius_range_m = (float(radius_range_m[0]), float(radius_range_m[1]))
        self._seed = int(seed)
        self._max_range_m = max_range_m
        self._robot_base = np.asarray(robot_base, dtype=np.float64).reshape(3)
        self._planner = planner
        self._points: FloatArray = np.zeros((0, 3), dtype=np.float64)
        self._spheres: list[Sphere] = []
        self._n_scans = 0
        # the unseen canopy of the map for each margin asked, kept up to date scan by scan

    @property
    def voxel_map(self) -> VoxelMap:
        """The map (every scan so far)."""
        return self._map

    @property
    def planner(self) -> Planner | None:
        """The planner asked by :meth:`next_view` (``None``: estimation only)."""
        return self._planner

    @property
    def points(self) -> FloatArray:
        """``(N, 3)`` the latest fitter input: the apple-class voxels' point means, by key."""
        return self._points

    @property
    def spheres(self) -> list[Sphere]:
        """The latest fitted spheres (inlier indices into :attr:`points`)."""
        return list(self._spheres)

    @property
    def n_scans(self) -> int:
        """Scans added so far."""
        return self._n_scans

    @property
    def robot_base(self) -> FloatArray:
        """``(3,)`` the robot base the bins face (m)."""
        return self._robot_base.copy()

    def add_scan(self, scan: ScanLike) -> ScanUpdate:
        """Insert a scan into the map and refit.

        Parameters
        ----------
        scan : ScanLike
            Points in world with their classes and the sensor origin (every point enters the
            map; see the module docstring).

        Returns
        -------
        ScanUpdate
            Counts and stage times.

        Raises
        ------
        ValueError
            If the points are not ``(N, 3)``, the origin is not ``(3,)`` or the labels do not
            have one entry per point.
        """
        points = np.ascontiguousarray(scan.points_in_world, dtype=np.float64)
        if points.size == 0:
            points = points.reshape(0, 3)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"scan.points_in_world must have shape (N, 3), got {points.shape}")
        origin = np.asarray(scan.sensor_origin_in_world, dtype=np.float64).reshape(-1)
        if origin.shape != (3,):
            raise ValueError(
                f"scan.sensor_origin_in_world must have shape (3,), got {origin.shape}"
            )
        labels = np.ascontiguousarray(scan.labels).reshape(-1)
        if len(labels) != len(points):
            raise ValueError(
                f"scan.labels must have one entry per point ({len(points)}), got {len(labels)}"
            )
        before = self._map.n_occupied
        start = time.perf_counter()
        self._map.insert_scan(points, origin, labels=labels, max_range_m=self._max_range_m)
        integrated = time.perf_counter()
        self._fit()
        fitted = time.perf_counter()
        self._n_scans += 1
        return ScanUpdate(
            n_raw_points=len(points),
            n_apple_points=int(np.count_nonzero(labels == LABEL_APPLE)),
            n_points_added=self._map.n_occupied - before,
            integration_ms=1000.0 * (integrated - start),
            fitting_ms=1000.0 * (fitted - integrated),
        )

    def _fit(self) -> None:
        self._points = np.ascontiguousarray(
            self._map.occupied_point_means(label=LABEL_APPLE), dtype=np.float64
        )
        self._spheres = list(
            fit_spheres(self._points, radius_range_m=self._radius_range_m, seed=self._seed)
        )

    def estimates(self) -> list[AppleEstimate]:
        """The current apple estimates, in the fitter's order."""
        return apple_estimates(self._points, self._spheres, self._robot_base)

    def point_labels(self) -> IntArray:
        """``(N,)`` sphere index of each point of :attr:`points`, -1 for outliers."""
        return sphere_labels_of(self._spheres, len(self._points))

    def state(
        self, camera_position: npt.ArrayLike, camera_world_from_camera: npt.ArrayLike
    ) -> PlannerState:
        """The planner's view of the estimate with the camera where it is now."""
        return PlannerState(
            points=self._points,
            spheres=list(self._spheres),
            camera_position=np.asarray(camera_position, dtype=np.float64).reshape(3),
            camera_world_from_camera=np.asarray(camera_world_from_camera, dtype=np.float64),
            n_moves=max(self._n_scans - 1, 0),
            voxel_map=self._map,
        )

    def next_view(
        self, camera_position: npt.ArrayLike, camera_world_from_camera: npt.ArrayLike
    ) -> ViewRequest | None:
        """Ask the planner for the next view (``None``: the planner is done).

        ``n_moves`` of the planner's state is the number of scans after the first.

        Raises
        ------
        ValueError
            If the estimator has no planner.
        """
        if self._planner is None:
            raise ValueError("this Estimator has no planner: pass planner= to ask for views")
        return self._planner.next_view(self.state(camera_position, camera_world_from_camera))

    def perceived_obstacles(
        self,
        padding_m: float = OBSTACLE_PADDING_M,
        *,
        unknown_margin_m: float | None = None,
        voxel_padding_m: float = 0.0,
        exempt_ends: tuple[float, FloatArray, float] | None = None,
    ) -> PerceivedObstacles:
        """The obstacles the arm should plan its next move against: what was perceived.

        Parameters
        ----------
        padding_m : float
            Margin added to every fitted sphere's radius (m), default 2 cm (the seed's).
        unknown_margin_m : float or None, keyword-only
            With a margin (m, >= 0), the never-observed cells within this distance of an occupied
            voxel (the unseen canopy, :func:`~applenbv.planners.safety.unknown_canopy_centers`)
            are obstacles too, appended after the occupied voxels (a cell the robot never saw
            next to the tree may hold a branch). ``None`` (default): the occupied voxels only.
        voxel_padding_m : float, keyword-only
            Growth of every voxel cube on each side (m, >= 0), default 0: the obstacles' cube
            edge :attr:`~applenbv.protocols.PerceivedObstacles.voxel_size_m` is the map's voxel
            size plus twice this.
        exempt_ends : (float, (E, 3) array, float) or None, keyword-only
            ``(outer_margin_m, ends, radius_m)``: with ``unknown_margin_m``, also the cells of
            the larger unseen canopy of ``outer_margin_m`` that lie farther than ``radius_m``
            from every point of ``ends``
            (:func:`~applenbv.planners.safety.unknown_canopy_centers_with_exempt_ends`).

        Returns
        -------
        PerceivedObstacles
            Every occupied voxel of the map (then the unseen canopy cells) and every fitted
            sphere, padded; its arrays are read-only.

        Raises
        ------
        ValueError
            If a padding or the margin is negative or not finite.
        """
        if not (np.isfinite(padding_m) and padding_m >= 0.0):
            raise ValueError(f"padding_m must be a non-negative number, got {padding_m}")
        if not (np.isfinite(voxel_padding_m) and voxel_padding_m >= 0.0):
            raise ValueError(
                f"voxel_padding_m must be a non-negative number (m), got {voxel_padding_m}"
            )
        voxels = np.asarray(self._map.occupied_centers(), dtype=np.float64).reshape(-1, 3)
        if unknown_margin_m is not None and exempt_ends is not None:
            outer_margin, ends, radius = exempt_ends
            unknown = unknown_canopy_centers_with_exempt_ends(
                self._map, unknown_margin_m, outer_margin, ends, radius
            )
            voxels = np.ascontiguousarray(np.concatenate([voxels, unknown]))
        elif unknown_margin_m is not None:
            unknown = unknown_canopy_centers(self._map, unknown_margin_m)  # checks the margin
            voxels = np.ascontiguousarray(np.concatenate([voxels, unknown]))
        centres = np.array([s.center for s in self._spheres], dtype=np.float64).reshape(-1, 3)
        radii = np.array([s.radius for s in self._spheres], dtype=np.float64) + padding_m
        for array in (voxels, centres, radii):
            array.flags.writeable = False  # a value: an episode plans several attempts with it
        return PerceivedObstacles(
            voxel_centers_in_world=voxels,
            voxel_size_m=float(self._map.voxel_size_m) + 2.0 * voxel_padding_m,
            sphere_centers_in_world=centres,
            sphere_radii_m=radii,
        )

    def mark_unreachable(self, view: ViewRequest) -> None:
        """Hand an unreachable view back to the planner.

        Raises
        ------
        ValueError
            If the estimator has no planner.
        """
        if self._planner is None:
            raise ValueError("this Estimator has no planner")
        self._planner.mark_unreachable(view)
