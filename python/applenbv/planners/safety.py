"""Never-observed space at the tree: the unseen canopy of a map.

The rule of :class:`applenbv.planners.base.MotionSafetyConfig`, in two places: the arm's
perceived collision world holds the unseen canopy cells as obstacles
(:func:`unknown_canopy_centers`, used by :meth:`applenbv.pipeline.Estimator.perceived_obstacles`),
and the core planners do not offer a view whose camera or wrist would stand in one
(:meth:`UnseenCanopy.holds_view`, used by :class:`applenbv.planners.core.CoreStrategyPlanner`), so
that a move is not planned only to be refused.

The **unseen canopy** of a map is every never-observed cell whose centre lies within
``margin_m`` of an occupied voxel's centre (any class): the space right around what was seen of
the tree, where unseen branches, leaves and fruit go on (the **canopy region** is every cell that
close, whatever its state). Observed-free cells are never in it (the space the camera looked
through), and nor is unknown space farther from the tree, such as the arm's own side of the
workspace, which the camera never looks at. (A region of the whole grown box, or of the box less
the cells in front of the tree's near face, caught more unseen branches but refused most views of
``nbv`` whose upper arm or elbow passes in front of the tree.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from applenbv._core import VoxelMap
from applenbv.geometry import FloatArray, IntArray

__all__ = [
    "MAX_CANOPY_CELLS",
    "WRIST_OFFSETS_M",
    "CanopyRegion",
    "CanopyTracker",
    "UnseenCanopy",
    "unknown_canopy_centers",
]

#: Most cells of the grown box of a map's occupied voxels :class:`CanopyRegion` works on
#: (2**26: a 4 m cube at 1 cm; the distance transform takes 8 bytes per cell).
MAX_CANOPY_CELLS = 1 << 26

#: Distances (m) behind the camera, along its optical axis, of the points a view checks besides
#: the camera itself: about where the UR5e's wrist 3 and wrist 2 stand behind the camera.
WRIST_OFFSETS_M = (0.06, 0.12)


def _check_margin(margin_m: float) -> float:
    if isinstance(margin_m, bool) or not (np.isfinite(margin_m) and margin_m >= 0.0):
        raise ValueError(f"margin_m must be a finite distance >= 0 (m), got {margin_m!r}")
    return float(margin_m)


def _grown_box(keys: IntArray, margin: float, size: float) -> tuple[IntArray, tuple[int, ...]]:
    """First key and shape of the box of ``keys`` grown by ``floor(margin / size)`` cells.

    Raises
    ------
    ValueError
        If the box has more than :data:`MAX_CANOPY_CELLS` cells.
    """
    grow = int(np.floor(margin / size + 1e-9))
    lo = keys.min(axis=0) - grow
    dims = tuple(int(d) for d in keys.max(axis=0) + grow - lo + 1)
    n_cells = int(np.prod(dims))
    if n_cells > MAX_CANOPY_CELLS:
        raise ValueError(
            f"the box of the map's occupied voxels grown by margin_m={margin} m has {n_cells} "
            f"cells, more than MAX_CANOPY_CELLS={MAX_CANOPY_CELLS}: give the map the tree "
            "only, larger voxels or a smaller margin"
        )
    return lo, dims


@dataclass(frozen=True, eq=False)
class CanopyRegion:
    """The canopy region of a map (module docs) as a mask over the box of its occupied voxels
    grown by the margin.

    Attributes
    ----------
    key_min : numpy.ndarray
        ``(3,)`` voxel key of the mask's first cell.
    mask : numpy.ndarray
        ``(nx, ny, nz)`` bool, whether each cell of the box is in the region.
    voxel_size_m : float
        The map's voxel size (m).
    """

    key_min: IntArray
    mask: NDArray[np.bool_]
    voxel_size_m: float

    @classmethod
    def of(cls, voxel_map: VoxelMap, margin_m: float) -> CanopyRegion | None:
        """The region of ``voxel_map`` (None without occupied voxels): a Euclidean distance
        transform of the occupied cells over their box grown by the margin.

        Raises
        ------
        ValueError
            If ``margin_m`` is negative or not finite, or the grown box has more than
            :data:`MAX_CANOPY_CELLS` cells.
        """
        margin = _check_margin(margin_m)
        keys = np.asarray(voxel_map.occupied_keys(), dtype=np.int64).reshape(-1, 3)
        if len(keys) == 0:
            return None
        size = float(voxel_map.voxel_size_m)
        lo, dims = _grown_box(keys, margin, size)
        local = keys - lo
        empty = np.ones(dims, dtype=np.bool_)
        empty[local[:, 0], local[:, 1], local[:, 2]] = False
        mask = distance_transform_edt(empty) * size <= margin + 1e-9
        return cls(lo, mask, size)

    def contains_keys(self, keys: IntArray) -> NDArray[np.bool_]:
        """``(N,)`` whether each voxel key ``(N, 3)`` is in the region."""
        k = np.asarray(keys, dtype=np.int64).reshape(-1, 3) - self.key_min
        inside = np.all((k >= 0) & (k < np.array(self.mask.shape)), axis=1)
        out = np.zeros(len(k), dtype=np.bool_)
        kk = k[inside]
        out[inside] = self.mask[kk[:, 0], kk[:, 1], kk[:, 2]]
        return out


class UnseenCanopy:
    """The unseen canopy of a map (module docs) for point queries: a k-d tree of the occupied
    voxels' centres (no grid), for a few points per view.

    Parameters
    ----------
    voxel_map : VoxelMap
        The map (read now; build a new one after the map changes).
    margin_m : float
        Distance from the nearest occupied voxel's centre within which a never-observed cell is
        canopy (m), >= 0.

    Raises
    ------
    ValueError
        If ``margin_m`` is negative or not finite.
    """

    def __init__(self, voxel_map: VoxelMap, margin_m: float) -> None:
        self.margin_m = _check_margin(margin_m)
        self._map = voxel_map
        self._size = float(voxel_map.voxel_size_m)
        occupied = np.asarray(voxel_map.occupied_centers(), dtype=np.float64).reshape(-1, 3)
        self._tree = cKDTree(occupied) if len(occupied) else None

    def contains(self, points: FloatArray) -> NDArray[np.bool_]:
        """``(N,)`` whether the cell of each point ``(N, 3)`` (m) is in the unseen canopy (the
        same cells as :func:`unknown_canopy_centers`)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self._tree is None or len(pts) == 0:
            return np.zeros(len(pts), dtype=np.bool_)
        centres = (np.floor(pts / self._size) + 0.5) * self._size
        distance, _ = self._tree.query(centres, k=1, distance_upper_bound=self.margin_m + 1e-9)
        unknown = np.asarray(self._map.query(centres)) == VoxelMap.UNKNOWN
        inside: NDArray[np.bool_] = np.isfinite(distance) & unknown
        return inside

    def holds_view(self, position: FloatArray, world_from_camera: FloatArray) -> bool:
        """Whether a view's camera, or a point :data:`WRIST_OFFSETS_M` behind it on its optical
        axis, lies in the unseen canopy."""
        camera = np.asarray(position, dtype=np.float64).reshape(3)
        axis = np.asarray(world_from_camera, dtype=np.float64).reshape(3, 3)[:, 2]
        points = np.array([camera] + [camera - d * axis for d in WRIST_OFFSETS_M])
        return bool(np.any(self.contains(points)))


class CanopyTracker:
    """The canopy region of a map that changes scan by scan, kept up to date.

    For every cell near the map's occupied voxels it keeps how many occupied voxels lie within
    the margin of it (the cells of a ball around each voxel: every offset whose distance
    ``sqrt(dx² + dy² + dz²) · voxel_size_m`` is within ``margin_m + 1e-9``, the test of
    :meth:`CanopyRegion.of` on its Euclidean distance transform). Each call compares the map's
    occupied voxels with those of the previous call and adds or removes the balls of the ones
    that came or went, so a scan that changed a few voxels costs a few balls instead of a
    distance transform of the whole box. The region (the cells with a count, in the same grown
    box) is that of :meth:`CanopyRegion.of`, cell for cell.

    Parameters
    ----------
    margin_m : float
        The canopy margin (m), >= 0.

    Raises
    ------
    ValueError
        If ``margin_m`` is negative or not finite.
    """

    #: Cells of room added on each side when the counts grow to hold more of the map.
    SLACK_CELLS = 16

    def __init__(self, margin_m: float) -> None:
        self.margin_m = _check_margin(margin_m)
        self._size: float | None = None
        self._ball: NDArray[np.signedinteger[Any]] = np.zeros((1, 1, 1), dtype=np.int32)
        self._reach = 0
        self._counts: NDArray[np.signedinteger[Any]] = np.zeros((0, 0, 0), dtype=np.int32)
        self._origin: IntArray = np.zeros(3, dtype=np.int64)
        self._keys: IntArray = np.zeros((0, 3), dtype=np.int64)

    def _start(self, size: float) -> None:
        """Forget everything and take the ball of a map of voxel size ``size``."""
        threshold = self.margin_m + 1e-9

        def within(d2: int) -> bool:  # the test of CanopyRegion.of at a squared cell distance
            return bool(np.sqrt(np.float64(d2)) * size <= threshold)

        limit = int((threshold / size) ** 2)  # then the largest squared distance within
        while limit > 0 and not within(limit):
            limit -= 1
        while within(limit + 1):
            limit += 1
        reach = math.isqrt(limit)
        offsets = np.arange(-reach, reach + 1)
        d2 = offsets[:, None, None] ** 2 + offsets[None, :, None] ** 2 + offsets[None, None, :] ** 2
        self._size, self._reach = size, reach
        inside = d2 <= limit
        # a count is at most the ball's number of cells: 16 bits when that fits (faster stamps)
        fits = int(np.count_nonzero(inside)) <= np.iinfo(np.int16).max
        self._ball = inside.astype(np.int16 if fits else np.int32)
        self._counts = np.zeros((0, 0, 0), dtype=self._ball.dtype)
        self._origin = np.zeros(3, dtype=np.int64)
        self._keys = np.zeros((0, 3), dtype=np.int64)

    def _hold(self, keys: IntArray) -> None:
        """Grow the counts (keeping them) until they hold the ball of every key."""
        low, high = keys.min(axis=0) - self._reach, keys.max(axis=0) + self._reach
        end = self._origin + np.array(self._counts.shape)
        if self._counts.size and np.all(low >= self._origin) and np.all(high < end):
            return
        if self._counts.size:
            low, high = np.minimum(low, self._origin), np.maximum(high, end - 1)
        origin = low - self.SLACK_CELLS
        shape = tuple(int(d) for d in high + self.SLACK_CELLS - origin + 1)
        counts = np.zeros(shape, dtype=self._ball.dtype)
        if self._counts.size:
            at = self._origin - origin
            counts[
                at[0] : at[0] + self._counts.shape[0],
                at[1] : at[1] + self._counts.shape[1],
                at[2] : at[2] + self._counts.shape[2],
            ] = self._counts
        self._counts, self._origin = counts, origin

    def _stamp(self, keys: IntArray, sign: int) -> None:
        ball = self._ball if sign > 0 else -self._ball
        width = 2 * self._reach + 1
        for x, y, z in (keys - self._origin - self._reach).tolist():
            self._counts[x : x + width, y : y + width, z : z + width] += ball

    def _packed(self, keys: IntArray) -> IntArray:
        packed: IntArray = np.ravel_multi_index(tuple((keys - self._origin).T), self._counts.shape)
        return packed

    def region(self, voxel_map: VoxelMap) -> CanopyRegion | None:
        """The canopy region of ``voxel_map`` now (:meth:`CanopyRegion.of`).

        Raises
        ------
        ValueError
            As :meth:`CanopyRegion.of`.
        """
        size = float(voxel_map.voxel_size_m)
        keys = np.asarray(voxel_map.occupied_keys(), dtype=np.int64).reshape(-1, 3)
        if len(keys) == 0:
            self._start(size)
            return None
        lo, dims = _grown_box(keys, self.margin_m, size)
        if size != self._size:
            self._start(size)
        self._hold(keys)
        now = self._packed(keys)
        before = self._packed(self._keys) if len(self._keys) else now[:0]
        added = keys[~np.isin(now, before, assume_unique=True)]
        removed = self._keys[~np.isin(before, now, assume_unique=True)]
        self._stamp(removed, -1)
        self._stamp(added, +1)
        self._keys = keys
        at = lo - self._origin
        counts = self._counts[
            at[0] : at[0] + dims[0], at[1] : at[1] + dims[1], at[2] : at[2] + dims[2]
        ]
        return CanopyRegion(lo, counts > 0, size)

    def unknown_centers(self, voxel_map: VoxelMap) -> FloatArray:
        """:func:`unknown_canopy_centers` of ``voxel_map`` now, from :meth:`region`."""
        return _unknown_centers(voxel_map, self.region(voxel_map))


def _unknown_centers(voxel_map: VoxelMap, region: CanopyRegion | None) -> FloatArray:
    if region is None:
        return np.zeros((0, 3), dtype=np.float64)
    centres = (np.argwhere(region.mask) + region.key_min + 0.5) * region.voxel_size_m
    states = np.asarray(voxel_map.query(centres))
    return np.ascontiguousarray(centres[states == VoxelMap.UNKNOWN], dtype=np.float64)


def unknown_canopy_centers(voxel_map: VoxelMap, margin_m: float) -> FloatArray:
    """Centres ``(key + 0.5) * voxel_size_m`` (m) of every cell of the unseen canopy (module
    docs), ``(U, 3)`` in key order (x slowest); ``(0, 3)`` for a map without occupied voxels.

    Raises
    ------
    ValueError
        As :meth:`CanopyRegion.of`.
    """
    return _unknown_centers(voxel_map, CanopyRegion.of(voxel_map, margin_m))
