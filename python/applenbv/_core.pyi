"""Stub of the Rust extension `applenbv._core` (hand-written; checked by mypy.stubtest)."""

from collections.abc import Iterable
from typing import final

import numpy as np
import numpy.typing as npt

__all__ = [
    "NbvError",
    "Sphere",
    "__version__",
    "fit_spheres",
    "sphere_labels",
]

__version__: str

class NbvError(ValueError):
    """Raised for invalid arguments, exceeded limits and malformed files; a ValueError."""

@final
class Sphere:
    """One sphere found by :func:`fit_spheres` (immutable)."""

    @property
    def center(self) -> npt.NDArray[np.float64]:
        """Centre, shape ``(3,)``, in the frame of the fitted points (metres)."""
    @property
    def radius(self) -> float:
        """Radius in metres."""
    @property
    def inlier_indices(self) -> npt.NDArray[np.int64]:
        """Sorted indices of the sphere's inliers into the fitted points, shape ``(M,)``."""
    @property
    def n_inliers(self) -> int:
        """Number of inliers (``len(inlier_indices)``)."""
    @property
    def rms_m(self) -> float:
        """Root-mean-square distance of the inliers to the surface, in metres."""

def fit_spheres(
    points: npt.ArrayLike,
    *,
    radius_range_m: tuple[float, float] | npt.ArrayLike | None = ...,
    inlier_threshold_m: float | None = ...,
    min_inliers: int | None = ...,
    max_spheres: int | None = None,
    seed: int | None = ...,
) -> list[Sphere]:
    """Find every sphere in a point cloud (number unknown, with outliers) by sequential RANSAC.

    Each round draws minimal samples locally (a seed point and three neighbours within
    ``2 * r_max``), solves the exact 4-point sphere, gates its radius, scores inliers, refines the
    best by Levenberg-Marquardt on the geometric residuals ``|p - c| - r`` with inlier
    re-selection, checks the result (inliers span a cap of at least 25 degrees and stand out from
    the shells either side of the band) and removes its inliers. Fitting stops when no sphere with
    ``min_inliers`` inliers is left or ``max_spheres`` were found. ``None`` for any keyword means
    its default.

    Parameters
    ----------
    points
        ``(N, 3)`` points in metres. Any numeric dtype. A row with a NaN or infinite coordinate
        is an error (``NbvError`` naming the row): drop such rows first.
    radius_range_m
        ``(r_min, r_max)`` accepted radii in metres, ``0 < r_min <= r_max``.
        Default ``(0.025, 0.06)``.
    inlier_threshold_m
        Largest distance of an inlier to the surface, in metres, ``> 0``. Default ``0.0025``
        (2.5 sigma of 1 mm depth noise; voxel means of a 1 cm map lie within ~0.3 mm of the
        surface; half the 5 mm gap between neighbouring apples).
    min_inliers
        Fewest inliers of an accepted sphere, ``>= 4``. Default ``30`` (a quarter of a 3 cm apple
        in a 1 cm voxel map is ~28 voxels).
    max_spheres
        Stop after this many spheres, ``>= 1``; ``None`` (default) for no limit.
    seed
        Seed of the random sampling, an int in ``0 .. 2**64``. Default ``0``. The same points and
        seed give identical results for any number of threads.

    Returns
    -------
    list[Sphere]
        In the order found; inlier sets are disjoint. Empty for empty input.

    Raises
    ------
    TypeError
        When an argument has the wrong type (non-numeric arrays, bools or floats for ints).
    ValueError
        When a shape or value is out of range (``NbvError`` for values checked by the core);
        the message names the argument.
    """

def sphere_labels(spheres: Iterable[Sphere], n_points: int) -> npt.NDArray[np.int64]:
    """Per-point labels of a fit: ``labels[i]`` is the index in ``spheres`` of the sphere with
    point ``i`` as an inlier, or ``-1`` for outliers (the first sphere wins if several list it).

    Raises
    ------
    TypeError
        When ``spheres`` holds something other than :class:`Sphere` or ``n_points`` is not an int.
    ValueError
        When ``n_points`` is negative or an inlier index is ``>= n_points``.
    """
