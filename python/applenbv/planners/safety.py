"""Never-observed space around the tree: the canopy box of a map and what lies unknown in it.

The rule of :class:`applenbv.planners.base.MotionSafetyConfig`, in two places: the arm's
perceived collision world holds the unknown cells of the canopy box as obstacles
(:func:`unknown_canopy_centers`, used by :meth:`applenbv.pipeline.Estimator.perceived_obstacles`),
and the core planners do not offer a view whose camera or wrist would stand in one
(:func:`view_in_unknown_canopy`, used by :class:`applenbv.planners.core.CoreStrategyPlanner`), so
that a move is not planned only to be refused.
"""

from __future__ import annotations

import numpy as np

from applenbv._core import VoxelMap
from applenbv.geometry import FloatArray

__all__ = ["WRIST_OFFSETS_M", "canopy_box_keys", "unknown_canopy_centers", "view_in_unknown_canopy"]

#: Distances (m) behind the camera, along its optical axis, of the points a view checks besides
#: the camera itself: about where the UR5e's wrist 3 and wrist 2 stand behind the camera.
WRIST_OFFSETS_M = (0.06, 0.12)


def canopy_box_keys(voxel_map: VoxelMap, margin_m: float) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lo, hi)`` inclusive voxel keys of the canopy box: the box of the occupied voxels (any
    class) grown by ``margin_m`` (rounded up to whole cells) on every side; None for a map
    without occupied voxels.

    Raises
    ------
    ValueError
        If ``margin_m`` is negative or not finite.
    """
    if isinstance(margin_m, bool) or not (np.isfinite(margin_m) and margin_m >= 0.0):
        raise ValueError(f"margin_m must be a finite distance >= 0 (m), got {margin_m!r}")
    keys = np.asarray(voxel_map.occupied_keys(), dtype=np.int64).reshape(-1, 3)
    if len(keys) == 0:
        return None
    grow = int(np.ceil(margin_m / float(voxel_map.voxel_size_m) - 1e-9))
    return keys.min(axis=0) - grow, keys.max(axis=0) + grow


def view_in_unknown_canopy(
    voxel_map: VoxelMap,
    position: FloatArray,
    world_from_camera: FloatArray,
    margin_m: float,
) -> bool:
    """Whether a view's camera, or a point :data:`WRIST_OFFSETS_M` behind it on its optical
    axis, lies in a never-observed cell of the canopy box (:func:`canopy_box_keys`).

    Raises
    ------
    ValueError
        If ``margin_m`` is negative or not finite.
    """
    box = canopy_box_keys(voxel_map, margin_m)
    if box is None:
        return False
    camera = np.asarray(position, dtype=np.float64).reshape(3)
    axis = np.asarray(world_from_camera, dtype=np.float64).reshape(3, 3)[:, 2]
    points = np.array([camera] + [camera - d * axis for d in WRIST_OFFSETS_M])
    keys = np.floor(points / float(voxel_map.voxel_size_m)).astype(np.int64)
    inside = np.all((keys >= box[0]) & (keys <= box[1]), axis=1)
    states = np.asarray(voxel_map.query(points))
    return bool(np.any(inside & (states == VoxelMap.UNKNOWN)))


#: Cells of the canopy box queried per batch by :func:`unknown_canopy_centers` (bounds memory).
_CANOPY_BATCH_CELLS = 1 << 21


def unknown_canopy_centers(voxel_map: VoxelMap, margin_m: float) -> FloatArray:
    """Centres of the never-observed cells inside the canopy box of ``voxel_map``.

    The canopy box is :func:`canopy_box_keys`. Every cell of that box whose
    state is :attr:`applenbv.VoxelMap.UNKNOWN` is returned, in key order (x slowest); free and
    occupied cells are not. An empty map has no canopy: ``(0, 3)``.

    Parameters
    ----------
    voxel_map : VoxelMap
        The map.
    margin_m : float
        Growth of the box (m), finite and >= 0.

    Returns
    -------
    numpy.ndarray
        ``(U, 3)`` cell centres ``(key + 0.5) * voxel_size_m`` (m).

    Raises
    ------
    ValueError
        If ``margin_m`` is negative or not finite.
    """
    box = canopy_box_keys(voxel_map, margin_m)
    if box is None:
        return np.zeros((0, 3), dtype=np.float64)
    size = float(voxel_map.voxel_size_m)
    lo, hi = box
    ys = np.arange(lo[1], hi[1] + 1, dtype=np.int64)
    zs = np.arange(lo[2], hi[2] + 1, dtype=np.int64)
    yz = np.stack(np.meshgrid(ys, zs, indexing="ij"), axis=-1).reshape(-1, 2)
    per_batch = max(1, _CANOPY_BATCH_CELLS // len(yz))
    out: list[FloatArray] = []
    for x0 in range(int(lo[0]), int(hi[0]) + 1, per_batch):
        xs = np.arange(x0, min(x0 + per_batch, int(hi[0]) + 1), dtype=np.int64)
        cells = np.concatenate([np.repeat(xs, len(yz))[:, None], np.tile(yz, (len(xs), 1))], axis=1)
        centres = (cells + 0.5) * size
        states = np.asarray(voxel_map.query(centres))
        out.append(centres[states == VoxelMap.UNKNOWN])
    return np.ascontiguousarray(np.concatenate(out), dtype=np.float64)
