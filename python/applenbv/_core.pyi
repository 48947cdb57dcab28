"""Stub of the Rust extension `applenbv._core` (hand-written; checked by mypy.stubtest)."""

import os
from typing import ClassVar, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "NbvError",
    "ScanStats",
    "VoxelMap",
    "__version__",
]

__version__: str

class NbvError(ValueError):
    """Raised for invalid arguments, exceeded limits and malformed files; a ValueError."""

@final
class ScanStats:
    """What one `VoxelMap.insert_scan` did (immutable).

    Attributes
    ----------
    n_points : int
        Rows in the input, skipped ones included.
    n_skipped_nonfinite : int
        Rows skipped because a coordinate was NaN or infinite.
    n_truncated : int
        Rays cut at `max_range_m` (their endpoints got no hit).
    n_hit_voxels : int
        Distinct voxels that received a hit update.
    n_miss_voxels : int
        Distinct voxels that received a miss update (disjoint from the hit voxels).
    """

    @property
    def n_points(self) -> int: ...
    @property
    def n_skipped_nonfinite(self) -> int: ...
    @property
    def n_truncated(self) -> int: ...
    @property
    def n_hit_voxels(self) -> int: ...
    @property
    def n_miss_voxels(self) -> int: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __ne__(self, value: object, /) -> bool: ...

@final
class VoxelMap:
    """Probabilistic occupancy map on a sparse voxel grid, updated like OctoMap.

    A point ``p`` lies in the voxel with key ``floor(p / voxel_size_m)``; each observed voxel
    holds the log-odds of being occupied. `insert_scan` casts a ray from the sensor origin to
    every endpoint (3-D DDA): voxels before the endpoint voxel get one miss, endpoint voxels one
    hit, each voxel at most one update per scan (a voxel both hit and passed gets the hit only),
    log-odds clamped to ``[logit(clamp_min), logit(clamp_max)]``. A voxel is occupied when its
    probability is above `occupancy_threshold`. Occupied voxels also keep the number and mean
    of the raw endpoints that fell in them.

    Parameters
    ----------
    voxel_size_m : float, default 0.01
        Voxel edge length in metres, finite and > 0.
    prob_hit : float, default 0.7
        Probability of a hit update, in (0.5, 1).
    prob_miss : float, default 0.4
        Probability of a miss update, in (0, 0.5).
    clamp_min, clamp_max : float, default 0.1192, 0.971
        Clamping bounds of the probability, in (0, 1).
    occupancy_threshold : float, default 0.5
        Occupied above this; must lie strictly between `clamp_min` and `clamp_max`.
    max_voxels : int, default 50_000_000
        Most voxels the map may hold; an insert that would exceed it raises `NbvError` and
        leaves the map unchanged.

    Raises
    ------
    NbvError
        (a ValueError) for a parameter out of range, naming it.
    TypeError
        For a parameter that is not a number (an int for `max_voxels`).
    """

    UNKNOWN: ClassVar[int]
    FREE: ClassVar[int]
    OCCUPIED: ClassVar[int]

    def __new__(
        cls,
        voxel_size_m: float | None = None,
        *,
        prob_hit: float | None = None,
        prob_miss: float | None = None,
        clamp_min: float | None = None,
        clamp_max: float | None = None,
        occupancy_threshold: float | None = None,
        max_voxels: int | None = None,
    ) -> VoxelMap: ...
    def insert_scan(
        self,
        points_in_world: ArrayLike,
        sensor_origin_in_world: ArrayLike,
        *,
        max_range_m: float | None = None,
    ) -> ScanStats:
        """Integrate one scan (endpoints (N, 3) and the sensor origin (3,), world frame, metres).

        Rows with a NaN or infinite coordinate are skipped and counted in
        `ScanStats.n_skipped_nonfinite`. With `max_range_m`, rays longer than it are cut at that
        range: their voxels up to the cut point are marked free and no endpoint is marked.

        Raises
        ------
        NbvError
            For a non-finite origin, ``max_range_m <= 0``/NaN, a point outside the key range
            (``|coordinate| / voxel_size_m > 2**30``) or more voxels than `max_voxels`; the map is
            then unchanged.
        TypeError / ValueError
            For arrays of the wrong dtype / shape.
        """
    def occupied_keys(self) -> NDArray[np.int64]:
        """Keys of the occupied voxels, (K, 3) int64, sorted lexicographically."""
    def free_keys(self) -> NDArray[np.int64]:
        """Keys of the free voxels, (F, 3) int64, sorted lexicographically."""
    def occupied_centers(self) -> NDArray[np.float64]:
        """Centres ``(key + 0.5) * voxel_size_m`` of the occupied voxels, (K, 3), key order."""
    def occupied_point_means(self) -> NDArray[np.float64]:
        """Mean of the raw endpoints in each occupied voxel, (K, 3), key order."""
    def occupied_hit_counts(self) -> NDArray[np.int64]:
        """Number of raw endpoints (over all scans) in each occupied voxel, (K,), key order."""
    def query(self, points_in_world: ArrayLike) -> NDArray[np.int8]:
        """State of the voxel containing each point: `UNKNOWN`, `FREE` or `OCCUPIED`, (N,) int8.

        Points with a non-finite coordinate or outside the key range are `UNKNOWN`.
        """
    def count_unknown_along_rays(
        self, origin: ArrayLike, endpoints: ArrayLike
    ) -> NDArray[np.int64]:
        """Never-observed voxels on each ray from `origin` to an endpoint, (N,) int64.

        Counts every voxel the DDA visits from the origin's voxel to the endpoint's voxel, both
        included. Raises `NbvError` for non-finite or out-of-range points.
        """
    def clear(self) -> None:
        """Remove every voxel; the parameters stay."""
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the map to a binary file (magic ``NBVVOXEL``, version 1, little-endian)."""
    @staticmethod
    def load(path: str | os.PathLike[str]) -> VoxelMap:
        """Read a map written by `save`; `NbvError` naming the file for a corrupt file."""
    @property
    def n_voxels(self) -> int:
        """Number of observed voxels."""
    @property
    def n_occupied(self) -> int:
        """Number of occupied voxels."""
    @property
    def n_free(self) -> int:
        """Number of free (observed, not occupied) voxels."""
    @property
    def memory_bytes(self) -> int:
        """Estimated memory of the map in bytes."""
    @property
    def voxel_size_m(self) -> float:
        """Voxel edge length in metres."""
    @property
    def prob_hit(self) -> float:
        """Probability of a hit update."""
    @property
    def prob_miss(self) -> float:
        """Probability of a miss update."""
    @property
    def clamp_min(self) -> float:
        """Lower clamping bound of the probability."""
    @property
    def clamp_max(self) -> float:
        """Upper clamping bound of the probability."""
    @property
    def occupancy_threshold(self) -> float:
        """Probability above which a voxel is occupied."""
    @property
    def max_voxels(self) -> int:
        """Most voxels the map may hold."""
    def __len__(self) -> int: ...
