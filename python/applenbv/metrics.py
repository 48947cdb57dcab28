"""Ground-truth metrics of an episode: detection, centre/diameter/volume errors and coverage.

Every number an episode reports is defined here, once, and the same words are printed by the
command line and written into ``result.json`` (:data:`METRIC_DEFINITIONS`). The metrics are pure
functions of arrays (the estimates, the map's occupied voxels) and a
:class:`~applenbv.truth.GroundTruth`.

Matching
    Estimated apples are matched one-to-one to true apples by the Hungarian algorithm
    (:func:`scipy.optimize.linear_sum_assignment`) on the distance between the estimated centre
    and the true centroid; a pair farther apart than the gate (3 cm by default) is never a match.

Points of an apple (the one attribution rule)
    Only apple-class voxels of the map count (:meth:`MapSnapshot.of`). An occupied voxel belongs
    to the true apple with the nearest surface sample (``AppleTruth.surface_points``) if that
    sample is within one voxel size of the voxel's point mean (the mean of the hits that fell in
    it); otherwise to none (:func:`attribute_voxels`).
    The same rule attributes the voxels of the episode and of the control scan.

Surface coverage (the one definition)
    The fraction of an apple's surface samples within one voxel size of the centre of an
    occupied voxel attributed to that apple (:func:`surface_coverage`). For the episode's map it
    is ``surface_coverage``; for the control scan's ``control_surface_coverage``. The far side of
    an apple is never visible from a robot in front of the tree: the control sees a median of
    about 0.94 of each apple on the generated scenes, so ``surface_coverage`` is best read
    against ``control_surface_coverage``.

Coverage against the control
    ``control_voxel_recall`` (the headline coverage) is the fraction of the control scan's voxels
    of an apple that the episode also holds occupied: an intersection, never above 1.
    ``coverage_vs_control`` is the seed report's ratio of counts (may exceed 1).

Observable apples
    With a control, an apple whose control surface coverage is below
    :data:`OBSERVABLE_MIN_SURFACE` (0.30) is *unobservable*: even the exhaustive reference sees
    too little of it to size it. It is reported per apple (``observable = false``) and excluded
    from ``recall`` and from every ``<metric>_mean``; an estimate matched to it still counts as a
    correct detection for ``precision``. Without a control every apple counts as observable.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Protocol, TypedDict

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from applenbv._core import LABEL_APPLE, VoxelMap
from applenbv.geometry import FloatArray, IntArray, as_points_n3
from applenbv.truth import AppleTruth, GroundTruth

if TYPE_CHECKING:
    from applenbv.episode import EpisodeResult

__all__ = [
    "APPLE_METRIC_FIELDS",
    "MATCH_GATE_M",
    "MEAN_FIELDS",
    "METRIC_DEFINITIONS",
    "OBSERVABLE_MIN_SURFACE",
    "Z95",
    "AppleMetrics",
    "ControlReference",
    "EpisodeMetrics",
    "MapSnapshot",
    "attribute_voxels",
    "evaluate",
    "evaluate_episode",
    "evaluate_estimates",
    "format_rate",
    "match_apples",
    "mean_metrics",
    "standardised_error",
    "surface_coverage",
]

#: Default gate of the Hungarian matching (m): a pair farther apart is never matched.
MATCH_GATE_M = 0.03


def format_rate(value: float | None, *, what: str = "") -> str:
    """``"0.875"``, or ``"undefined (no estimates)"``-style text for an undefined rate.

    Parameters
    ----------
    value : float or None
        A recall or precision (``None`` when undefined).
    what : str
        What is missing when it is undefined (e.g. ``"no estimates"``); empty for just
        ``"undefined"``.
    """
    if value is None:
        return f"undefined ({what})" if what else "undefined"
    return f"{value:.3f}"


#: Control surface coverage below which an apple is unobservable (excluded from recall/means).
OBSERVABLE_MIN_SURFACE = 0.30

#: Human-readable definition of every reported metric (printed and written to result.json).
METRIC_DEFINITIONS: dict[str, str] = {
    "recall": "matched observable true apples / observable true apples; Hungarian matching on "
    "the distance from estimated centre to true centroid, pairs more than the gate (3 cm) apart "
    "never match; undefined (null) when no true apple is observable",
    "precision": "estimates matched to a true apple (observable or not) / estimates; undefined "
    "(null) when there is no estimate",
    "observable": "whether the control scan saw at least 30 % of the apple's surface "
    "(control_surface_coverage >= 0.30); unobservable apples are excluded from recall and from "
    "every mean; null without a control",
    "center_error_mm": "distance between a matched estimate's centre and the true centroid, mm",
    "diameter_error_mm": "estimated diameter - true caliper diameter (maximum equatorial "
    "diameter), signed, mm",
    "diameter_error_mm_abs": "absolute value of diameter_error_mm, mm (its mean is the MAE)",
    "diameter_in_ci95": "whether the true caliper diameter lies inside the estimate's 95 % "
    "diameter interval (its mean is the interval's coverage; null when missed or no interval)",
    "diameter_ci95_low_m": "lower end of the estimate's 95 % diameter interval, m (null when "
    "missed or no interval)",
    "diameter_ci95_high_m": "upper end of the estimate's 95 % diameter interval, m",
    "diameter_z": "standardised diameter error: (estimated - true caliper diameter) / sigma, with "
    "sigma the 95 % interval's half-width on the side of the truth divided by 1.96; "
    "|z| <= 1.96 exactly when the truth is inside the 95 % interval, and |z| <= z_p when it is "
    "inside that interval scaled to nominal level p (see applenbv.experiment.calibration)",
    "volume_in_ci95": "whether the true volume lies inside the estimate's 95 % volume interval",
    "volume_ci95_low_m3": "lower end of the estimate's 95 % volume interval, m³",
    "volume_ci95_high_m3": "upper end of the estimate's 95 % volume interval, m³",
    "volume_z": "standardised volume error, as diameter_z",
    "volume_error_pct": "100 * (estimated volume / true volume - 1), signed, %",
    "volume_error_pct_abs": "absolute value of volume_error_pct, %",
    "n_points": "occupied voxels attributed to the apple: the nearest true surface sample of "
    "any apple is this apple's and lies within one voxel of the voxel's point mean",
    "n_points_control": "the same in the control scan",
    "coverage_vs_control": "n_points / n_points_control (the seed's coverage; may exceed 1)",
    "control_voxel_recall": "fraction of the control scan's voxels of the apple that this "
    "episode also has occupied (an intersection, at most 1; the headline coverage)",
    "surface_coverage": "fraction of the apple's true surface samples within one voxel of the "
    "centre of an occupied voxel attributed to it (the far side is never visible)",
    "control_surface_coverage": "surface_coverage of the control scan's voxels of the apple",
    "<metric>_mean": "mean over the observable true apples where the metric is defined (errors: "
    "matched apples only); null when no apple defines it",
}


def match_apples(
    estimated_centers: npt.ArrayLike,
    true_centers: npt.ArrayLike,
    *,
    gate_m: float = MATCH_GATE_M,
) -> list[tuple[int, int]]:
    """Match estimated centres to true centroids one-to-one, at most ``gate_m`` apart.

    Parameters
    ----------
    estimated_centers : array_like
        ``(E, 3)`` estimated centres (m).
    true_centers : array_like
        ``(T, 3)`` true centroids (m).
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
    est = as_points_n3(estimated_centers, "estimated_centers")
    true = as_points_n3(true_centers, "true_centers")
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


def _check_voxel_size(voxel_size_m: float) -> None:
    if not voxel_size_m > 0.0:
        raise ValueError(f"voxel_size_m must be positive, got {voxel_size_m}")


def attribute_voxels(
    point_means: npt.ArrayLike, truth: GroundTruth, *, voxel_size_m: float
) -> IntArray:
    """Attribute each occupied voxel to the true apple whose surface it lies on.

    Parameters
    ----------
    point_means : array_like
        ``(K, 3)`` point means of the occupied voxels (m).
    truth : GroundTruth
        The true apples.
    voxel_size_m : float
        The map's voxel size: a voxel belongs to the apple of the nearest surface sample when
        that sample is at most this far from the voxel's point mean.

    Returns
    -------
    numpy.ndarray
        ``(K,)`` int64 apple index per voxel, -1 for a voxel on no apple's surface.

    Raises
    ------
    ValueError
        If the points are not ``(K, 3)`` or ``voxel_size_m`` is not positive.
    """
    points = as_points_n3(point_means, "point_means")
    _check_voxel_size(voxel_size_m)
    labels = np.full(len(points), -1, dtype=np.int64)
    if len(points) == 0 or len(truth) == 0:
        return labels
    samples = np.vstack([a.surface_points for a in truth.apples])
    owner = np.concatenate(
        [np.full(len(a.surface_points), i, dtype=np.int64) for i, a in enumerate(truth.apples)]
    )
    distance, nearest = cKDTree(samples).query(
        points, k=1, distance_upper_bound=voxel_size_m * (1.0 + 1e-9)
    )
    within = np.isfinite(distance)
    labels[within] = owner[nearest[within]]
    return labels


def surface_coverage(
    surface_points: npt.ArrayLike, voxel_centers: npt.ArrayLike, *, voxel_size_m: float
) -> float:
    """Fraction of an apple's surface samples within one voxel of one of its voxels' centres.

    Parameters
    ----------
    surface_points : array_like
        ``(M, 3)`` the apple's true surface samples (m).
    voxel_centers : array_like
        ``(K, 3)`` centres of the occupied voxels attributed to the apple (m).
    voxel_size_m : float
        Voxel size (m), also the distance within which a sample counts as observed.

    Returns
    -------
    float
        Covered fraction in ``[0, 1]``; 0 without voxels.

    Raises
    ------
    ValueError
        If an array is not ``(N, 3)`` or there are no surface samples.
    """
    samples = as_points_n3(surface_points, "surface_points")
    centers = as_points_n3(voxel_centers, "voxel_centers")
    _check_voxel_size(voxel_size_m)
    if len(samples) == 0:
        raise ValueError("surface_points must hold at least one point")
    if len(centers) == 0:
        return 0.0
    distance, _ = cKDTree(centers).query(
        samples, k=1, distance_upper_bound=voxel_size_m * (1.0 + 1e-9)
    )
    return float(np.mean(np.isfinite(distance)))


@dataclass(frozen=True, eq=False)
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
    def of(cls, voxel_map: VoxelMap, *, label: int | None = LABEL_APPLE) -> MapSnapshot:
        """The occupied voxels of class ``label`` of a :class:`applenbv.VoxelMap`.

        The default is the apple class: the coverage of an apple counts the voxels the estimate
        could use (a leaf voxel touching an apple is not its surface); ``None`` takes every
        occupied voxel.
        """
        return cls(
            keys=np.asarray(voxel_map.occupied_keys(label), dtype=np.int64).reshape(-1, 3),
            centers=np.asarray(voxel_map.occupied_centers(label), dtype=np.float64).reshape(-1, 3),
            point_means=np.asarray(voxel_map.occupied_point_means(label), dtype=np.float64).reshape(
                -1, 3
            ),
            voxel_size_m=float(voxel_map.voxel_size_m),
        )

    def apple_keys(self, truth: GroundTruth) -> tuple[IntArray, ...]:
        """Per true apple, the ``(K_i, 3)`` keys of the voxels attributed to it."""
        labels = attribute_voxels(self.point_means, truth, voxel_size_m=self.voxel_size_m)
        return tuple(self.keys[labels == i] for i in range(len(truth)))


@dataclass(frozen=True, eq=False)
class ControlReference:
    """What the control scan saw of each true apple (the denominator of the coverage).

    Attributes
    ----------
    apple_keys : tuple of numpy.ndarray
        Per true apple, the ``(K_i, 3)`` int64 keys of the occupied voxels attributed to it.
    n_views : int
        Views the control reached.
    key : str
        Hash of the scene, voxel size and control settings this reference belongs to.
    voxel_size_m : float
        Voxel size of the control's map (m).
    """

    apple_keys: tuple[IntArray, ...]
    n_views: int
    key: str
    voxel_size_m: float

    @property
    def n_points(self) -> list[int]:
        """Points (attributed occupied voxels) of each true apple in the control scan."""
        return [len(k) for k in self.apple_keys]

    def surface_coverage(self, truth: GroundTruth) -> list[float]:
        """:func:`surface_coverage` of each apple's control voxels (``control_surface_coverage``).

        Raises
        ------
        ValueError
            If the truth has a different number of apples.
        """
        if len(truth) != len(self.apple_keys):
            raise ValueError(f"control has {len(self.apple_keys)} apples, truth has {len(truth)}")
        return [
            surface_coverage(
                apple.surface_points,
                (np.asarray(keys, dtype=np.float64).reshape(-1, 3) + 0.5) * self.voxel_size_m,
                voxel_size_m=self.voxel_size_m,
            )
            for apple, keys in zip(truth.apples, self.apple_keys, strict=True)
        ]


@dataclass(frozen=True)
class AppleMetrics:
    """Metrics of one true apple (``None`` where a value is undefined, e.g. no match).

    Attributes
    ----------
    true_index : int
        Index of the apple in the scene.
    estimate_index : int or None
        Index of the matched estimate, ``None`` when missed.
    observable : bool or None
        Whether the control saw at least :data:`OBSERVABLE_MIN_SURFACE` of it (``None``
        without a control).
    center_error_mm, diameter_error_mm, diameter_error_mm_abs : float or None
        Errors of the matched estimate (see :data:`METRIC_DEFINITIONS`).
    volume_error_pct, volume_error_pct_abs : float or None
        Volume errors of the matched estimate.
    diameter_in_ci95 : bool or None
        Whether the true caliper diameter lies inside the estimate's 95 % diameter interval
        (``None`` when missed or the estimate has no interval).
    diameter_ci95_low_m, diameter_ci95_high_m : float or None
        The matched estimate's 95 % diameter interval (m).
    diameter_z : float or None
        Standardised diameter error (see :func:`standardised_error`).
    volume_in_ci95 : bool or None
        Whether the true volume lies inside the estimate's 95 % volume interval.
    volume_ci95_low_m3, volume_ci95_high_m3 : float or None
        The matched estimate's 95 % volume interval (m³).
    volume_z : float or None
        Standardised volume error (see :func:`standardised_error`).
    n_points : int
        Occupied voxels attributed to this apple in the episode's map.
    n_points_control : int or None
        The same in the control scan, ``None`` without a control.
    coverage_vs_control, control_voxel_recall : float or None
        Coverage against the control, ``None`` without a control or when the control saw nothing.
    surface_coverage : float
        Fraction of the true surface within one voxel of the apple's occupied voxels.
    control_surface_coverage : float or None
        The same for the control scan, ``None`` without a control.
    """

    true_index: int
    estimate_index: int | None
    observable: bool | None
    center_error_mm: float | None
    diameter_error_mm: float | None
    diameter_error_mm_abs: float | None
    diameter_in_ci95: bool | None
    diameter_ci95_low_m: float | None
    diameter_ci95_high_m: float | None
    diameter_z: float | None
    volume_in_ci95: bool | None
    volume_ci95_low_m3: float | None
    volume_ci95_high_m3: float | None
    volume_z: float | None
    volume_error_pct: float | None
    volume_error_pct_abs: float | None
    n_points: int
    n_points_control: int | None
    coverage_vs_control: float | None
    control_voxel_recall: float | None
    surface_coverage: float
    control_surface_coverage: float | None

    def to_json(self) -> dict[str, object]:
        """The metrics as a JSON-ready dict (keys: :data:`APPLE_METRIC_FIELDS`)."""
        return asdict(self)


#: The per-apple fields, in order: result.json's ``per_apple`` entries and apples.csv columns.
APPLE_METRIC_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(AppleMetrics))

#: Per-apple fields averaged into ``<metric>_mean`` (over observable apples).
MEAN_FIELDS: tuple[str, ...] = (
    "center_error_mm",
    "diameter_error_mm",
    "diameter_error_mm_abs",
    "diameter_in_ci95",
    "volume_error_pct",
    "volume_error_pct_abs",
    "control_voxel_recall",
    "coverage_vs_control",
    "surface_coverage",
    "control_surface_coverage",
    "n_points",
)


@dataclass(frozen=True)
class EpisodeMetrics:
    """All ground-truth metrics of one episode.

    Attributes
    ----------
    apples : tuple of AppleMetrics
        One entry per true apple, in scene order.
    n_true, n_unobservable, n_estimated : int
        True apples, of them unobservable, estimates.
    n_matched : int
        Estimates matched to a true apple (observable or not; behind precision).
    n_matched_observable : int
        Observable true apples that were matched (behind recall).
    recall, precision : float or None
        Detection recall (over observable apples) and precision (over estimates); ``None``
        (undefined, ``null`` in result.json) when there is no observable apple / no estimate --
        the precision of nothing is not 1.
    invented : tuple of int
        Indices of estimates that matched no true apple.
    means : dict
        ``<metric>_mean`` for every name in :data:`MEAN_FIELDS`.
    """

    apples: tuple[AppleMetrics, ...]
    n_true: int
    n_unobservable: int
    n_estimated: int
    n_matched: int
    n_matched_observable: int
    recall: float | None
    precision: float | None
    invented: tuple[int, ...]
    means: Mapping[str, float | None] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        """The metrics as a JSON-ready dict (per apple and ``<metric>_mean``)."""
        out: dict[str, object] = {
            "recall": self.recall,
            "precision": self.precision,
            "n_true": self.n_true,
            "n_unobservable": self.n_unobservable,
            "n_estimated": self.n_estimated,
            "n_matched": self.n_matched,
            "n_matched_observable": self.n_matched_observable,
            "invented": list(self.invented),
            "per_apple": [a.to_json() for a in self.apples],
        }
        out.update(self.means)
        return out


def evaluate(
    estimated_centers: npt.ArrayLike,
    estimated_diameters_m: npt.ArrayLike,
    estimated_volumes_m3: npt.ArrayLike,
    truth: GroundTruth,
    snapshot: MapSnapshot,
    *,
    control: ControlReference | None = None,
    gate_m: float = MATCH_GATE_M,
    estimated_diameter_ci_m: npt.ArrayLike | None = None,
    estimated_volume_ci_m3: npt.ArrayLike | None = None,
) -> EpisodeMetrics:
    """Compute every ground-truth metric of an episode.

    Parameters
    ----------
    estimated_centers, estimated_diameters_m, estimated_volumes_m3 : array_like
        ``(E, 3)``, ``(E,)`` and ``(E,)``: the estimated apples (m, m, m³).
    truth : GroundTruth
        The scene's apples.
    snapshot : MapSnapshot
        The episode's map (every occupied voxel).
    control : ControlReference, optional
        The control scan of the same scene; without it the coverage-vs-control fields are
        ``None`` and every apple counts as observable.
    gate_m : float
        Matching gate (m).
    estimated_diameter_ci_m : array_like, optional
        ``(E, 2)`` 95 % diameter interval (low, high) of each estimate (m; NaN where an
        estimate has none); without it ``diameter_in_ci95`` is ``None``.
    estimated_volume_ci_m3 : array_like, optional
        ``(E, 2)`` 95 % volume interval of each estimate (m³; NaN where none); without it
        ``volume_in_ci95`` is ``None``.

    Returns
    -------
    EpisodeMetrics
        Per-apple metrics, recall, precision and means.

    Raises
    ------
    ValueError
        If shapes disagree, or the control has a different number of apples or voxel size.
    """
    est_c = as_points_n3(estimated_centers, "estimated_centers")
    est_d = np.asarray(estimated_diameters_m, dtype=np.float64).reshape(-1)
    est_v = np.asarray(estimated_volumes_m3, dtype=np.float64).reshape(-1)
    if len(est_d) != len(est_c) or len(est_v) != len(est_c):
        raise ValueError(
            f"estimated_diameters_m and estimated_volumes_m3 need {len(est_c)} values each, "
            f"got {len(est_d)} and {len(est_v)}"
        )
    est_ci = _intervals(estimated_diameter_ci_m, len(est_c), "estimated_diameter_ci_m")
    est_vci = _intervals(estimated_volume_ci_m3, len(est_c), "estimated_volume_ci_m3")
    control_surface: list[float] | None = None
    if control is not None:
        if control.voxel_size_m != snapshot.voxel_size_m:
            raise ValueError(
                f"control voxel size {control.voxel_size_m} m differs from the map's "
                f"{snapshot.voxel_size_m} m"
            )
        control_surface = control.surface_coverage(truth)
    pairs = dict(match_apples(est_c, truth.centroids, gate_m=gate_m))
    own_keys = snapshot.apple_keys(truth)
    apples = []
    for t, apple in enumerate(truth.apples):
        est = pairs.get(t)
        keys = own_keys[t]
        centers = (keys.astype(np.float64) + 0.5) * snapshot.voxel_size_m
        seen = None if control_surface is None else control_surface[t]
        apples.append(
            AppleMetrics(
                true_index=t,
                estimate_index=est,
                observable=None if seen is None else seen >= OBSERVABLE_MIN_SURFACE,
                **_errors(apple, est, est_c, est_d, est_v, est_ci, est_vci),
                n_points=len(keys),
                **_coverage(keys, None if control is None else control.apple_keys[t]),
                surface_coverage=surface_coverage(
                    apple.surface_points, centers, voxel_size_m=snapshot.voxel_size_m
                ),
                control_surface_coverage=seen,
            )
        )
    observable = [a for a in apples if a.observable is not False]
    n_matched_observable = sum(1 for a in observable if a.estimate_index is not None)
    matched_est = set(pairs.values())
    return EpisodeMetrics(
        apples=tuple(apples),
        n_true=len(apples),
        n_unobservable=len(apples) - len(observable),
        n_estimated=len(est_c),
        n_matched=len(pairs),
        n_matched_observable=n_matched_observable,
        recall=n_matched_observable / len(observable) if observable else None,
        precision=len(pairs) / len(est_c) if len(est_c) else None,
        invented=tuple(i for i in range(len(est_c)) if i not in matched_est),
        means=mean_metrics(apples),
    )


def evaluate_episode(
    result: EpisodeResult, *, control: ControlReference | None = None
) -> EpisodeMetrics:
    """:func:`evaluate` an episode's final estimates and map against its ground truth.

    Parameters
    ----------
    result : EpisodeResult
        A finished episode (its ``ground_truth`` is the reference).
    control : ControlReference, optional
        The scene's control scan (for the coverage metrics and observability).

    Returns
    -------
    EpisodeMetrics
        The metrics.
    """
    return evaluate_estimates(
        result.apples, result.ground_truth, MapSnapshot.of(result.voxel_map), control=control
    )


class EstimateLike(Protocol):
    """What :func:`evaluate_estimates` reads of an estimate (:class:`applenbv.AppleEstimate`)."""

    @property
    def center(self) -> FloatArray:
        """``(3,)`` centre (m)."""
        ...

    @property
    def diameter_m(self) -> float:
        """Caliper-style diameter (m)."""
        ...

    @property
    def volume_m3(self) -> float:
        """Volume (m³)."""
        ...

    @property
    def diameter_ci_m(self) -> tuple[float, float] | None:
        """95 % diameter interval (m), if any."""
        ...

    @property
    def volume_ci_m3(self) -> tuple[float, float] | None:
        """95 % volume interval (m³), if any."""
        ...


def evaluate_estimates(
    estimates: Sequence[EstimateLike],
    truth: GroundTruth,
    snapshot: MapSnapshot,
    *,
    control: ControlReference | None = None,
) -> EpisodeMetrics:
    """:func:`evaluate` a list of apple estimates (centres, diameters, volumes, intervals).

    Parameters
    ----------
    estimates : sequence of AppleEstimate
        The estimated apples.
    truth : GroundTruth
        The scene's apples.
    snapshot : MapSnapshot
        The map.
    control : ControlReference, optional
        The control scan (coverage and observability).

    Returns
    -------
    EpisodeMetrics
        The metrics.
    """
    return evaluate(
        np.array([e.center for e in estimates], dtype=np.float64).reshape(-1, 3),
        np.array([e.diameter_m for e in estimates], dtype=np.float64),
        np.array([e.volume_m3 for e in estimates], dtype=np.float64),
        truth,
        snapshot,
        control=control,
        estimated_diameter_ci_m=np.array(
            [
                e.diameter_ci_m if e.diameter_ci_m is not None else (np.nan, np.nan)
                for e in estimates
            ],
            dtype=np.float64,
        ).reshape(-1, 2),
        estimated_volume_ci_m3=np.array(
            [e.volume_ci_m3 if e.volume_ci_m3 is not None else (np.nan, np.nan) for e in estimates],
            dtype=np.float64,
        ).reshape(-1, 2),
    )


def mean_metrics(apples: Sequence[AppleMetrics]) -> dict[str, float | None]:
    """``<metric>_mean`` over the observable apples that define each metric (``None`` if none)."""
    counted = [a for a in apples if a.observable is not False]
    means: dict[str, float | None] = {}
    for name in MEAN_FIELDS:
        values = [getattr(a, name) for a in counted if getattr(a, name) is not None]
        means[f"{name}_mean"] = float(np.mean(values)) if values else None
    return means


class _Errors(TypedDict):
    center_error_mm: float | None
    diameter_error_mm: float | None
    diameter_error_mm_abs: float | None
    diameter_in_ci95: bool | None
    diameter_ci95_low_m: float | None
    diameter_ci95_high_m: float | None
    diameter_z: float | None
    volume_in_ci95: bool | None
    volume_ci95_low_m3: float | None
    volume_ci95_high_m3: float | None
    volume_z: float | None
    volume_error_pct: float | None
    volume_error_pct_abs: float | None


class _Coverage(TypedDict):
    n_points_control: int | None
    coverage_vs_control: float | None
    control_voxel_recall: float | None


def _intervals(values: npt.ArrayLike | None, n: int, name: str) -> FloatArray:
    """``(n, 2)`` interval rows (all NaN when ``values`` is ``None``)."""
    if values is None:
        return np.full((n, 2), np.nan)
    out = np.asarray(values, dtype=np.float64).reshape(-1, 2)
    if len(out) != n:
        raise ValueError(f"{name} needs {n} (low, high) rows, got {len(out)}")
    return out


#: Two-sided 95 % quantile of the standard normal (the intervals' nominal level).
Z95 = 1.959963984540054


def standardised_error(estimate: float, truth: float, low: float, high: float) -> float | None:
    """``(estimate - truth) / sigma``, ``sigma`` the 95 % interval's half-width on the truth's side
    divided by :data:`Z95`.

    The intervals need not be symmetric (the volume's is the radius's mapped through ``r³``), so
    the side that faces the truth gives the scale: ``|z| <= 1.96`` exactly when the truth lies in
    ``[low, high]``, and ``|z| <= z_p`` when it lies in the interval whose sides are scaled by
    ``z_p / 1.96`` (the interval at nominal level ``p`` under a normal error).

    Parameters
    ----------
    estimate, truth : float
        The estimate and the true value.
    low, high : float
        The 95 % interval (``low <= estimate <= high``).

    Returns
    -------
    float or None
        ``None`` when the interval is not finite; ``±inf`` when the side facing the truth has
        zero width and the truth is not the estimate.
    """
    if not (math.isfinite(low) and math.isfinite(high)):
        return None
    error = estimate - truth
    half = (high - estimate) if error < 0.0 else (estimate - low)
    if error == 0.0:
        return 0.0
    if half <= 0.0:
        return math.copysign(math.inf, error)
    return error / (half / Z95)


def _errors(
    apple: AppleTruth,
    est: int | None,
    est_c: FloatArray,
    est_d: FloatArray,
    est_v: FloatArray,
    est_ci: FloatArray,
    est_vci: FloatArray,
) -> _Errors:
    """Centre, diameter and volume errors of a matched estimate (all ``None`` when missed)."""
    if est is None:
        return {
            "center_error_mm": None,
            "diameter_error_mm": None,
            "diameter_error_mm_abs": None,
            "diameter_in_ci95": None,
            "diameter_ci95_low_m": None,
            "diameter_ci95_high_m": None,
            "diameter_z": None,
            "volume_in_ci95": None,
            "volume_ci95_low_m3": None,
            "volume_ci95_high_m3": None,
            "volume_z": None,
            "volume_error_pct": None,
            "volume_error_pct_abs": None,
        }
    volume_pct = 100.0 * (float(est_v[est]) / apple.volume_m3 - 1.0)
    diameter_mm = 1000.0 * (float(est_d[est]) - apple.caliper_diameter_m)
    low, high = (float(x) for x in est_ci[est])
    v_low, v_high = (float(x) for x in est_vci[est])
    finite = math.isfinite(low) and math.isfinite(high)
    v_finite = math.isfinite(v_low) and math.isfinite(v_high)
    return {
        "center_error_mm": 1000.0 * float(np.linalg.norm(est_c[est] - apple.centroid)),
        "diameter_error_mm": diameter_mm,
        "diameter_error_mm_abs": abs(diameter_mm),
        "diameter_in_ci95": bool(low <= apple.caliper_diameter_m <= high) if finite else None,
        "diameter_ci95_low_m": low if finite else None,
        "diameter_ci95_high_m": high if finite else None,
        "diameter_z": standardised_error(float(est_d[est]), apple.caliper_diameter_m, low, high),
        "volume_in_ci95": bool(v_low <= apple.volume_m3 <= v_high) if v_finite else None,
        "volume_ci95_low_m3": v_low if v_finite else None,
        "volume_ci95_high_m3": v_high if v_finite else None,
        "volume_z": standardised_error(float(est_v[est]), apple.volume_m3, v_low, v_high),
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
