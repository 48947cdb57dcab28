"""Ground-truth metrics of an episode: detection, centre/radius/volume errors and coverage.

Every number an episode reports is defined here, once, and the same words are printed by the
command line and written into ``result.json`` (:data:`METRIC_DEFINITIONS`).

Matching
    Estimated spheres are matched one-to-one to true apples by the Hungarian algorithm
    (:func:`scipy.optimize.linear_sum_assignment`) on the centre-to-centre distance; a pair farther
    apart than the gate (3 cm by default) is never a match. Detection recall is
    ``matched / true apples`` and precision ``matched / estimated spheres``.

Points of an apple
    The "points" of a true apple are the occupied voxels of the map whose point mean (the mean of
    the hits that fell in the voxel) lies within one voxel size of that apple's true surface,
    ``abs(norm(p - c) - r) <= voxel_size_m`` (the nearest surface wins when several qualify).
    This attribution uses the ground truth only, so coverage does not depend on the fitter.

Coverage against the control
    ``coverage_vs_control`` is the seed report's definition: the apple's points in this episode
    divided by the same apple's points in the control scan (the exhaustive reference, see
    :mod:`applenbv.planners`). It can exceed 1 when the episode saw voxels the control did not.
    ``control_voxel_recall`` is the stricter variant: the fraction of the control's voxel keys of
    that apple that this episode also holds (never above 1).

Surface coverage
    A fixed Fibonacci set of directions (:func:`fibonacci_directions`, 2000 by default) samples the
    true sphere's surface; ``surface_coverage`` is the fraction of those surface points within one
    voxel size of the centre of an occupied voxel of the map. The far side of an apple is never
    visible from a robot in front of the tree, so values near 0.5 to 0.6 are already very good.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

if TYPE_CHECKING:
    from applenbv.episode import EpisodeResult

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Default gate of the Hungarian matching (m): a pair farther apart is never matched.
MATCH_GATE_M = 0.03
#: Default number of Fibonacci directions that sample a true sphere's surface.
N_SURFACE_DIRECTIONS = 2000

#: Human-readable definition of every reported metric (printed and written to result.json).
METRIC_DEFINITIONS: dict[str, str] = {
    "recall": "matched true apples / true apples; Hungarian matching on centre distance, "
    "pairs more than the gate (3 cm) apart never match",
    "precision": "matched estimated spheres / estimated spheres (same matching)",
    "center_error_mm": "distance between a matched estimate's centre and the true centre, mm",
    "radius_error_mm": "estimated radius - true radius (signed), mm",
    "volume_error_pct": "100 * (estimated volume / true volume - 1) (signed), %",
    "volume_error_pct_abs": "absolute value of volume_error_pct, %",
    "n_points": "occupied voxels whose point mean lies within one voxel of the true apple's "
    "surface (nearest apple wins)",
    "coverage_vs_control": "n_points of the apple in this episode / n_points of the same apple "
    "in the control scan (the seed's coverage; may exceed 1)",
    "control_voxel_recall": "fraction of the control scan's voxels of the apple that this "
    "episode also has occupied (at most 1)",
    "surface_coverage": "fraction of a fixed Fibonacci sampling of the true sphere's surface "
    "within one voxel size of an occupied voxel centre (the far side is never visible)",
    "<metric>_mean": "mean over true apples where the metric is defined (errors: matched "
    "apples only); null when no apple defines it",
}


def fibonacci_directions(n: int = N_SURFACE_DIRECTIONS) -> FloatArray:
    """Return ``n`` unit vectors spread evenly over the sphere (the Fibonacci lattice).

    Parameters
    ----------
    n : int
        Number of directions, at least 1.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` unit vectors; the same for the same ``n`` (no randomness).

    Raises
    ------
    ValueError
        If ``n`` is smaller than 1.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    golden_angle = math.pi * (3.0 - math.sqrt(5.0))
    phi = golden_angle * i
    return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])


def match_apples(
    estimated_centers: npt.ArrayLike,
    true_centers: npt.ArrayLike,
    *,
    gate_m: float = MATCH_GATE_M,
) -> list[tuple[int, int]]:
    """Match estimated centres to true centres one-to-one, at most ``gate_m`` apart.

    Parameters
    ----------
    estimated_centers : array_like
        ``(E, 3)`` estimated sphere centres (m).
    true_centers : array_like
        ``(T, 3)`` true apple centres (m).
    gate_m : float
        Largest centre distance of a match (m), default 3 cm.

    Returns
    -------
    list of tuple of int
        ``(true_index, estimated_index)`` pairs, sorted by true index. The assignment minimises
        the total distance over pairs inside the gate (Hungarian algorithm).

    Raises
    ------
    ValueError
        If an array is not ``(N, 3)`` or ``gate_m`` is not positive.
    """
    est = _points_n3(estimated_centers, "estimated_centers")
    true = _points_n3(true_centers, "true_centers")
    if not gate_m > 0.0:
        raise ValueError(f"gate_m must be positive, got {gate_m}")
    if len(est) == 0 or len(true) == 0:
        return []
    distance = np.linalg.norm(true[:, None, :] - est[None, :, :], axis=2)
    # Pairs outside the gate get a cost larger than any sum of gated pairs, so the assignment
    # never trades a gated match for them; they are dropped afterwards.
    big = gate_m * (len(true) + len(est) + 1) * 10.0
    cost = np.where(distance <= gate_m, distance, big)
    rows, cols = linear_sum_assignment(cost)
    pairs = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if distance[r, c] <= gate_m]
    return sorted(pairs)


def attribute_voxels(
    point_means: npt.ArrayLike,
    true_centers: npt.ArrayLike,
    true_radii: npt.ArrayLike,
    *,
    voxel_size_m: float,
) -> IntArray:
    """Attribute each occupied voxel to the true apple whose surface it lies on.

    Parameters
    ----------
    point_means : array_like
        ``(K, 3)`` point means of the occupied voxels (m).
    true_centers : array_like
        ``(T, 3)`` true centres (m).
    true_radii : array_like
        ``(T,)`` true radii (m).
    voxel_size_m : float
        The map's voxel size: a voxel belongs to an apple when its point mean is at most this far
        from the apple's surface.

    Returns
    -------
    numpy.ndarray
        ``(K,)`` int64 apple index per voxel, -1 for a voxel on no apple's surface.

    Raises
    ------
    ValueError
        If the shapes disagree or ``voxel_size_m`` is not positive.
    """
    points = _points_n3(point_means, "point_means")
    centers = _points_n3(true_centers, "true_centers")
    radii = np.asarray(true_radii, dtype=np.float64).reshape(-1)
    if len(radii) != len(centers):
        raise ValueError(
            f"true_radii must have one radius per centre ({len(centers)}), got {len(radii)}"
        )
    if not voxel_size_m > 0.0:
        raise ValueError(f"voxel_size_m must be positive, got {voxel_size_m}")
    labels = np.full(len(points), -1, dtype=np.int64)
    if len(points) == 0 or len(centers) == 0:
        return labels
    gap = np.abs(np.linalg.norm(points[:, None, :] - centers[None, :, :], axis=2) - radii[None, :])
    nearest = np.argmin(gap, axis=1)
    within = gap[np.arange(len(points)), nearest] <= voxel_size_m
    labels[within] = nearest[within]
    return labels


def surface_coverage(
    occupied_centers: npt.ArrayLike,
    center: npt.ArrayLike,
    radius: float,
    *,
    voxel_size_m: float,
    directions: FloatArray | None = None,
    tree: cKDTree | None = None,
) -> float:
    """Fraction of a true sphere's surface within one voxel of an occupied voxel centre.

    Parameters
    ----------
    occupied_centers : array_like
        ``(K, 3)`` centres of the map's occupied voxels (m).
    center : array_like
        ``(3,)`` true centre (m).
    radius : float
        True radius (m).
    voxel_size_m : float
        Voxel size (m), also the distance within which a surface sample counts as observed.
    directions : numpy.ndarray, optional
        ``(D, 3)`` unit directions sampling the sphere; default :func:`fibonacci_directions`.
    tree : scipy.spatial.cKDTree, optional
        A prebuilt tree of ``occupied_centers`` (to share it between apples).

    Returns
    -------
    float
        Covered fraction in ``[0, 1]``; 0 for an empty map.
    """
    occupied = _points_n3(occupied_centers, "occupied_centers")
    dirs = fibonacci_directions() if directions is None else directions
    if len(occupied) == 0:
        return 0.0
    kd = cKDTree(occupied) if tree is None else tree
    samples = np.asarray(center, dtype=np.float64).reshape(1, 3) + float(radius) * dirs
    distance, _ = kd.query(samples, k=1, distance_upper_bound=voxel_size_m * (1.0 + 1e-9))
    return float(np.mean(np.isfinite(distance)))


def sphere_volume(radius: float) -> float:
    """Volume of a sphere of the given radius (m³)."""
    return 4.0 / 3.0 * math.pi * radius**3


@dataclass(frozen=True)
class MapSnapshot:
    """The parts of a voxel map the metrics need (all arrays in the map's sorted-key order).

    Attributes
    ----------
    keys : numpy.ndarray
        ``(K, 3)`` int64 occupied voxel keys.
    centers : numpy.ndarray
        ``(K, 3)`` occupied voxel centres (m).
    point_means : numpy.ndarray
        ``(K, 3)`` mean of the hits in each occupied voxel (m).
    voxel_size_m : float
        Edge length of a voxel (m).
    """

    keys: IntArray
    centers: FloatArray
    point_means: FloatArray
    voxel_size_m: float

    @classmethod
    def of(cls, voxel_map: Any) -> MapSnapshot:
        """The snapshot of an :class:`applenbv.VoxelMap` (anything with its four accessors)."""
        return cls(
            keys=np.asarray(voxel_map.occupied_keys(), dtype=np.int64).reshape(-1, 3),
            centers=np.asarray(voxel_map.occupied_centers(), dtype=np.float64).reshape(-1, 3),
            point_means=np.asarray(voxel_map.occupied_point_means(), dtype=np.float64).reshape(
                -1, 3
            ),
            voxel_size_m=float(voxel_map.voxel_size_m),
        )


@dataclass(frozen=True)
class ControlReference:
    """What the control scan saw of each true apple (the denominator of the coverage).

    Attributes
    ----------
    apple_keys : tuple of numpy.ndarray
        Per true apple, the ``(K_i, 3)`` int64 keys of the occupied voxels attributed to it.
    n_views : int
        Views the control reached.
    key : str
        Hash of the scene, camera and map settings this reference belongs to.
    """

    apple_keys: tuple[IntArray, ...]
    n_views: int
    key: str

    @property
    def n_points(self) -> list[int]:
        """Points (attributed occupied voxels) of each true apple in the control scan."""
        return [len(k) for k in self.apple_keys]


@dataclass(frozen=True)
class AppleMetrics:
    """Metrics of one true apple (``None`` where a value is undefined, e.g. no match).

    Attributes
    ----------
    true_index : int
        Index of the apple in the scene.
    estimate_index : int or None
        Index of the matched estimated sphere, ``None`` when missed.
    center_error_mm, radius_error_mm, volume_error_pct, volume_error_pct_abs : float or None
        Errors of the matched estimate (see :data:`METRIC_DEFINITIONS`).
    n_points : int
        Occupied voxels attributed to this apple in the episode's map.
    n_points_control : int or None
        The same in the control scan, ``None`` without a control.
    coverage_vs_control, control_voxel_recall : float or None
        Coverage against the control, ``None`` without a control or when the control saw nothing.
    surface_coverage : float
        Fraction of the true surface within one voxel of an occupied voxel.
    """

    true_index: int
    estimate_index: int | None
    center_error_mm: float | None
    radius_error_mm: float | None
    volume_error_pct: float | None
    volume_error_pct_abs: float | None
    n_points: int
    n_points_control: int | None
    coverage_vs_control: float | None
    control_voxel_recall: float | None
    surface_coverage: float


#: Per-apple fields averaged into ``<metric>_mean``.
MEAN_FIELDS: tuple[str, ...] = (
    "center_error_mm",
    "radius_error_mm",
    "volume_error_pct",
    "volume_error_pct_abs",
    "coverage_vs_control",
    "control_voxel_recall",
    "surface_coverage",
    "n_points",
)


@dataclass(frozen=True)
class EpisodeMetrics:
    """All ground-truth metrics of one episode.

    Attributes
    ----------
    apples : tuple of AppleMetrics
        One entry per true apple, in scene order.
    n_true, n_estimated, n_matched : int
        Counts behind recall and precision.
    recall, precision : float
        Detection recall and precision (1.0 when there is nothing to detect / nothing estimated).
    invented : tuple of int
        Indices of estimated spheres that matched no true apple.
    means : dict
        ``<metric>_mean`` for every name in :data:`MEAN_FIELDS`.
    """

    apples: tuple[AppleMetrics, ...]
    n_true: int
    n_estimated: int
    n_matched: int
    recall: float
    precision: float
    invented: tuple[int, ...]
    means: Mapping[str, float | None] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        """The metrics as a JSON-ready dict (per apple and ``<metric>_mean``)."""
        out: dict[str, object] = {
            "recall": self.recall,
            "precision": self.precision,
            "n_true": self.n_true,
            "n_estimated": self.n_estimated,
            "n_matched": self.n_matched,
            "invented": list(self.invented),
            "per_apple": [_apple_json(a) for a in self.apples],
        }
        out.update(self.means)
        return out


def evaluate(
    estimated_centers: npt.ArrayLike,
    estimated_radii: npt.ArrayLike,
    true_centers: npt.ArrayLike,
    true_radii: npt.ArrayLike,
    snapshot: MapSnapshot,
    *,
    control: ControlReference | None = None,
    gate_m: float = MATCH_GATE_M,
    n_surface_directions: int = N_SURFACE_DIRECTIONS,
) -> EpisodeMetrics:
    """Compute every ground-truth metric of an episode.

    Parameters
    ----------
    estimated_centers, estimated_radii : array_like
        ``(E, 3)`` and ``(E,)``: the fitted spheres (m).
    true_centers, true_radii : array_like
        ``(T, 3)`` and ``(T,)``: the scene's apples (m).
    snapshot : MapSnapshot
        The episode's final map.
    control : ControlReference, optional
        The control scan of the same scene; without it the coverage fields are ``None``.
    gate_m : float
        Matching gate (m).
    n_surface_directions : int
        Directions sampling each true surface.

    Returns
    -------
    EpisodeMetrics
        Per-apple metrics, recall, precision and means.

    Raises
    ------
    ValueError
        If shapes disagree, or the control has a different number of apples.
    """
    est_c = _points_n3(estimated_centers, "estimated_centers")
    est_r = np.asarray(estimated_radii, dtype=np.float64).reshape(-1)
    true_c = _points_n3(true_centers, "true_centers")
    true_r = np.asarray(true_radii, dtype=np.float64).reshape(-1)
    if len(est_r) != len(est_c):
        raise ValueError(f"estimated_radii needs {len(est_c)} radii, got {len(est_r)}")
    if len(true_r) != len(true_c):
        raise ValueError(f"true_radii needs {len(true_c)} radii, got {len(true_r)}")
    if control is not None and len(control.apple_keys) != len(true_c):
        raise ValueError(
            f"control has {len(control.apple_keys)} apples, the scene has {len(true_c)}"
        )
    pairs = dict(match_apples(est_c, true_c, gate_m=gate_m))
    labels = attribute_voxels(
        snapshot.point_means, true_c, true_r, voxel_size_m=snapshot.voxel_size_m
    )
    tree = cKDTree(snapshot.centers) if len(snapshot.centers) else None
    dirs = fibonacci_directions(n_surface_directions)
    apples = []
    for t in range(len(true_c)):
        est = pairs.get(t)
        errors = _errors(est_c, est_r, true_c[t], float(true_r[t]), est)
        own_keys = snapshot.keys[labels == t]
        coverage = _coverage(own_keys, None if control is None else control.apple_keys[t])
        surf = (
            0.0
            if tree is None
            else surface_coverage(
                snapshot.centers,
                true_c[t],
                float(true_r[t]),
                voxel_size_m=snapshot.voxel_size_m,
                directions=dirs,
                tree=tree,
            )
        )
        apples.append(
            AppleMetrics(
                true_index=t,
                estimate_index=est,
                n_points=len(own_keys),
                surface_coverage=surf,
                **errors,
                **coverage,
            )
        )
    n_matched = len(pairs)
    matched_est = set(pairs.values())
    return EpisodeMetrics(
        apples=tuple(apples),
        n_true=len(true_c),
        n_estimated=len(est_c),
        n_matched=n_matched,
        recall=n_matched / len(true_c) if len(true_c) else 1.0,
        precision=n_matched / len(est_c) if len(est_c) else 1.0,
        invented=tuple(i for i in range(len(est_c)) if i not in matched_est),
        means=mean_metrics(apples),
    )


def evaluate_episode(
    result: EpisodeResult, *, control: ControlReference | None = None
) -> EpisodeMetrics:
    """:func:`evaluate` an episode's final fit and map against its scene's ground truth.

    Parameters
    ----------
    result : EpisodeResult
        A finished episode.
    control : ControlReference, optional
        The scene's control scan (for the coverage metrics).

    Returns
    -------
    EpisodeMetrics
        The metrics.
    """
    apples = result.scene.apples
    return evaluate(
        np.array([a.center for a in result.apples], dtype=np.float64).reshape(-1, 3),
        np.array([a.radius for a in result.apples], dtype=np.float64),
        np.array([a.center for a in apples], dtype=np.float64).reshape(-1, 3),
        np.array([a.radius for a in apples], dtype=np.float64),
        MapSnapshot.of(result.voxel_map),
        control=control,
    )


def mean_metrics(apples: Sequence[AppleMetrics]) -> dict[str, float | None]:
    """``<metric>_mean`` over the apples that define each metric (``None`` if none does)."""
    means: dict[str, float | None] = {}
    for name in MEAN_FIELDS:
        values = [getattr(a, name) for a in apples if getattr(a, name) is not None]
        means[f"{name}_mean"] = float(np.mean(values)) if values else None
    return means


class _Errors(TypedDict):
    center_error_mm: float | None
    radius_error_mm: float | None
    volume_error_pct: float | None
    volume_error_pct_abs: float | None


class _Coverage(TypedDict):
    n_points_control: int | None
    coverage_vs_control: float | None
    control_voxel_recall: float | None


def _errors(
    est_c: FloatArray,
    est_r: FloatArray,
    true_center: FloatArray,
    true_radius: float,
    est: int | None,
) -> _Errors:
    """Centre, radius and volume errors of a matched estimate (all ``None`` when missed)."""
    if est is None:
        return {
            "center_error_mm": None,
            "radius_error_mm": None,
            "volume_error_pct": None,
            "volume_error_pct_abs": None,
        }
    volume_pct = 100.0 * (sphere_volume(float(est_r[est])) / sphere_volume(true_radius) - 1.0)
    return {
        "center_error_mm": 1000.0 * float(np.linalg.norm(est_c[est] - true_center)),
        "radius_error_mm": 1000.0 * (float(est_r[est]) - true_radius),
        "volume_error_pct": volume_pct,
        "volume_error_pct_abs": abs(volume_pct),
    }


def _coverage(own_keys: IntArray, control_keys: IntArray | None) -> _Coverage:
    """Coverage of one apple against its control keys."""
    if control_keys is None:
        return {"n_points_control": None, "coverage_vs_control": None, "control_voxel_recall": None}
    n_control = len(control_keys)
    if n_control == 0:
        return {"n_points_control": 0, "coverage_vs_control": None, "control_voxel_recall": None}
    own = {tuple(k) for k in own_keys.tolist()}
    shared = sum(1 for k in control_keys.tolist() if tuple(k) in own)
    return {
        "n_points_control": n_control,
        "coverage_vs_control": len(own_keys) / n_control,
        "control_voxel_recall": shared / n_control,
    }


def _apple_json(a: AppleMetrics) -> dict[str, object]:
    """One apple's metrics as a JSON-ready dict."""
    return {
        "true_index": a.true_index,
        "estimate_index": a.estimate_index,
        "center_error_mm": a.center_error_mm,
        "radius_error_mm": a.radius_error_mm,
        "volume_error_pct": a.volume_error_pct,
        "volume_error_pct_abs": a.volume_error_pct_abs,
        "n_points": a.n_points,
        "n_points_control": a.n_points_control,
        "coverage_vs_control": a.coverage_vs_control,
        "control_voxel_recall": a.control_voxel_recall,
        "surface_coverage": a.surface_coverage,
    }


def _points_n3(values: npt.ArrayLike, name: str) -> FloatArray:
    """``values`` as a float64 ``(N, 3)`` array; an empty input becomes ``(0, 3)``."""
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        return np.zeros((0, 3), dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return array
