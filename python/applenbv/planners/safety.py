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

import numpy as np
from numpy.typing import NDArray

from applenbv._core import WRIST_OFFSETS_M, VoxelMap
from applenbv.geometry import FloatArray

__all__ = [
    "MAX_CANOPY_CELLS",
    "WRIST_OFFSETS_M",
    "UnseenCanopy",
    "unknown_canopy_centers",
    "unknown_canopy_centers_with_exempt_ends",
]

#: Most cells of the grown box of a map's occupied voxels :func:`unknown_canopy_centers` works
#: on (2**26: a 4 m cube at 1 cm; the core's distance transform takes 8 bytes per cell).
MAX_CANOPY_CELLS = 1 << 26


def _check_margin(margin_m: float, name: str = "margin_m") -> float:
    if isinstance(margin_m, bool) or not (np.isfinite(margin_m) and margin_m >= 0.0):
        raise ValueError(f"{name} must be a finite distance >= 0 (m), got {margin_m!r}")
    return float(margin_m)


class UnseenCanopy:
    """The unseen canopy of a map (module docs) for point queries
    (:meth:`applenbv.VoxelMap.unknown_near_occupied_at`: a ball search per never-observed cell,
    no grid), for a few points per view.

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

    def contains(self, points: FloatArray) -> NDArray[np.bool_]:
        """``(N,)`` whether the cell of each point ``(N, 3)`` (m) is in the unseen canopy (the
        same cells as :func:`unknown_canopy_centers`)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        inside: NDArray[np.bool_] = np.asarray(
            self._map.unknown_near_occupied_at(pts, self.margin_m), dtype=np.bool_
        )
        return inside

    def holds_view(self, position: FloatArray, world_from_camera: FloatArray) -> bool:
        """Whether a view's camera, or a point :data:`WRIST_OFFSETS_M` (the core's constant)
        behind it on its optical axis, lies in the unseen canopy (the test of
        :class:`applenbv.NbvPlanner`'s ``canopy_margin_m``, for a view it did not make)."""
        camera = np.asarray(position, dtype=np.float64).reshape(3)
        axis = np.asarray(world_from_camera, dtype=np.float64).reshape(3, 3)[:, 2]
        points = np.array([camera] + [camera - d * axis for d in WRIST_OFFSETS_M])
        return bool(np.any(self.contains(points)))


def unknown_canopy_centers(voxel_map: VoxelMap, margin_m: float) -> FloatArray:
    """Centres ``(key + 0.5) * voxel_size_m`` (m) of every cell of the unseen canopy (module
    docs), ``(U, 3)`` in key order (x slowest); ``(0, 3)`` for a map without occupied voxels.

    The core computes the cells (:meth:`applenbv.VoxelMap.unknown_near_occupied`: an exact
    distance transform over the occupied voxels' box grown by the margin, at most
    :data:`MAX_CANOPY_CELLS` cells), so each call costs the box, not the change since the last.

    Raises
    ------
    ValueError
        If ``margin_m`` is negative or not finite, or the grown box has more than
        :data:`MAX_CANOPY_CELLS` cells.
    """
    margin = _check_margin(margin_m)
    keys = np.asarray(voxel_map.unknown_near_occupied(margin), dtype=np.int64).reshape(-1, 3)
    return np.ascontiguousarray((keys + 0.5) * float(voxel_map.voxel_size_m), dtype=np.float64)


def unknown_canopy_centers_with_exempt_ends(
    voxel_map: VoxelMap,
    margin_m: float,
    outer_margin_m: float,
    ends: FloatArray,
    exempt_radius_m: float,
) -> FloatArray:
    """The unseen canopy of ``margin_m`` and the cells of the larger one of ``outer_margin_m``
    that lie farther than ``exempt_radius_m`` from every point of ``ends`` ``(E, 3)`` (m): a
    path's world that keeps the larger margin except around its ends
    (:attr:`applenbv.planners.base.MotionSafetyConfig.ends_exempt_radius_m`). Centres as
    :func:`unknown_canopy_centers`, ``(U, 3)`` in key order, each cell once.

    Raises
    ------
    ValueError
        If a margin or the radius is negative or not finite (naming it), or a canopy is too
        large, as :func:`unknown_canopy_centers`.
    """
    radius = _check_margin(exempt_radius_m, "exempt_radius_m")
    inner = unknown_canopy_centers(voxel_map, margin_m)
    outer = unknown_canopy_centers(voxel_map, outer_margin_m)
    points = np.asarray(ends, dtype=np.float64).reshape(-1, 3)
    keep = np.ones(len(outer), dtype=bool)
    for point in points:
        offset = outer - point
        keep &= np.einsum("ij,ij->i", offset, offset) > radius * radius
    size = float(voxel_map.voxel_size_m)
    keys = np.floor(np.concatenate([inner, outer[keep]]) / size).astype(np.int64)
    unique = np.unique(keys, axis=0)
    return np.ascontiguousarray((unique + 0.5) * size, dtype=np.float64)
