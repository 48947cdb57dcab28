"""Sphere-fitting workloads: clouds, the peers and the accuracy score.

Peers of :func:`applenbv.fit_spheres` (issue 3):

(a) :func:`seed_pipeline`, the seed's pipeline reimplemented faithfully: Open3D
    ``cluster_dbscan(eps=0.05, min_points=10)``, then per cluster ``pyransac3d.Sphere().fit``
    with the threshold schedule 0.01, 1e-3, 1e-4, 1e-5, keeping the first fit whose radius passes
    the 0.04-0.06 m gate (the cluster's points are its inliers, as the seed binned them);
(c) :func:`dbscan_lstsq`, Open3D DBSCAN and one algebraic least-squares sphere per cluster (the
    cheapest Python pipeline; no outlier handling);
(b) :func:`numpy_ransac`, a vectorised numpy sequential RANSAC (batched local 4-point solves,
    batched inlier counting, Gauss-Newton refinement with inlier re-selection, removal) - the
    fastest pure-Python design we found.

:func:`apple_cloud` builds the seed-sized cloud (visible side of each apple, 1 mm noise, 1 cm voxel
means, 10 % uniform outliers) for any set of centres; :data:`SEED_LIKE_CENTERS` are the five
apples of ``benches/bench_sphere_fit.py`` and ``crates/nbv_core/benches/sphere_fit.rs``.
"""

from __future__ import annotations

import random
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from applenbv.bench.numpy_selection import SimpleSphere

FloatArray = npt.NDArray[np.float64]

#: Centres of the seed-like synthetic cloud (m).
SEED_LIKE_CENTERS = np.array(
    [
        [0.00, 0.60, 0.50],
        [0.11, 0.62, 0.52],
        [-0.12, 0.58, 0.47],
        [0.05, 0.63, 0.62],
        [-0.06, 0.61, 0.38],
    ]
)
#: Outlier box of the seed-like cloud (m), as in ``crates/nbv_core/benches/sphere_fit.rs``.
SEED_LIKE_OUTLIER_BOX = (np.array([-0.25, 0.45, 0.3]), np.array([0.25, 0.75, 0.7]))
#: Apple radius of the synthetic clouds (m).
RADIUS_M = 0.0487
#: Camera the synthetic apples are seen from (m).
CAMERA = np.array([0.0, 0.1, 0.5])


def apple_cloud(
    centers: FloatArray,
    *,
    seed: int,
    radius_m: float = RADIUS_M,
    camera: FloatArray = CAMERA,
    voxel_m: float = 0.01,
    outlier_fraction: float = 0.1,
    outlier_box: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Visible-side samples of apples with 1 mm noise, reduced to voxel means, plus outliers.

    Parameters
    ----------
    centers : numpy.ndarray
        ``(A, 3)`` apple centres (m).
    seed : int
        Seed of the samples, noise and outliers.
    radius_m : float
        Apple radius (m).
    camera : numpy.ndarray
        ``(3,)`` viewpoint; only the hemisphere facing it is sampled.
    voxel_m : float
        Voxel size of the mean reduction (m), as in the map.
    outlier_fraction : float
        Uniform outliers, as a fraction of the voxel means (rounded down).
    outlier_box : (numpy.ndarray, numpy.ndarray), optional
        ``(lo, hi)`` corners of the outlier box (m); default the apples' bounding box padded by
        the radius and 5 cm.

    Returns
    -------
    numpy.ndarray
        ``(N, 3)`` shuffled cloud.
    """
    rng = np.random.default_rng(seed)
    parts = []
    for c in np.asarray(centers, dtype=np.float64):
        u = rng.normal(size=(20_000, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        toward = (camera - c) / np.linalg.norm(camera - c)
        u = u[u @ toward > 0.0]
        parts.append(c + u * (radius_m + 0.001 * rng.normal(size=(len(u), 1))))
    dense = np.vstack(parts)
    keys = np.floor(dense / voxel_m).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), dense)
    means = sums / counts[:, None]
    if outlier_box is None:
        lo = np.min(centers, axis=0) - radius_m - 0.05
        hi = np.max(centers, axis=0) + radius_m + 0.05
    else:
        lo, hi = (np.asarray(v, dtype=np.float64) for v in outlier_box)
    n_out = int(outlier_fraction * len(means) + 1e-9)
    outliers = rng.uniform(lo, hi, size=(n_out, 3))
    cloud: FloatArray = np.vstack([means, outliers])
    return np.ascontiguousarray(cloud[rng.permutation(len(cloud))])


def seed_like_cloud(seed: int) -> FloatArray:
    """The cloud of ``benches/bench_sphere_fit.py``: 5 apples, 1 cm means, 10 % outliers."""
    return apple_cloud(SEED_LIKE_CENTERS, seed=seed, outlier_box=SEED_LIKE_OUTLIER_BOX)


def grid_centers(n_apples: int, *, spacing_m: float = 0.12) -> FloatArray:
    """``n_apples`` centres on a vertical grid in the plane y = 0.6 m facing :data:`CAMERA`.

    Parameters
    ----------
    n_apples : int
        Number of apples, >= 1.
    spacing_m : float
        Centre spacing (m); 12 cm keeps 4.87 cm apples 2.3 cm apart.

    Returns
    -------
    numpy.ndarray
        ``(n_apples, 3)`` centres, row by row around (0, 0.6, 0.5).
    """
    if n_apples < 1:
        raise ValueError(f"n_apples must be >= 1, got {n_apples}")
    cols = int(np.ceil(np.sqrt(n_apples)))
    idx = np.arange(n_apples)
    x = (idx % cols - (cols - 1) / 2) * spacing_m
    z = 0.5 + (idx // cols - (cols - 1) / 2) * spacing_m
    return np.column_stack([x, np.full(n_apples, 0.6), z])


def ours(fit_spheres: Any, points: FloatArray, *, seed: int = 0) -> list[Any]:
    """:func:`applenbv.fit_spheres` with its documented defaults."""
    return list(fit_spheres(points, seed=seed))


def seed_pipeline(
    o3d: ModuleType, pyransac3d: ModuleType, points: FloatArray, *, seed: int = 0
) -> list[SimpleSphere]:
    """The seed's fitting: Open3D DBSCAN, then pyransac3d per cluster with the threshold schedule.

    Parameters
    ----------
    o3d, pyransac3d : module
        The imported peers.
    points : numpy.ndarray
        ``(N, 3)`` cloud.
    seed : int
        Seed of Python's :mod:`random`, which pyransac3d samples with.

    Returns
    -------
    list of SimpleSphere
        One sphere per cluster whose fit passed the 0.04-0.06 m gate; inliers are the cluster.
    """
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    labels = np.asarray(cloud.cluster_dbscan(eps=0.05, min_points=10))
    out: list[SimpleSphere] = []
    # pyransac3d samples with the global `random` module: seed it so that runs repeat. Its 4x4
    # determinant solver divides by zero on degenerate samples (a numpy warning it ignores).
    random.seed(seed)
    for label in range(int(labels.max()) + 1 if len(labels) else 0):
        members = np.flatnonzero(labels == label).astype(np.int64)
        cluster = points[members]
        for thresh in (0.01, 1e-3, 1e-4, 1e-5):
            with np.errstate(divide="ignore", invalid="ignore"):
                center, radius, _ = pyransac3d.Sphere().fit(cluster, thresh=thresh)
            if 0.04 <= radius <= 0.06:
                out.append(
                    SimpleSphere(np.asarray(center, dtype=np.float64), float(radius), members)
                )
                break
    return out


def dbscan_lstsq(
    o3d: ModuleType,
    points: FloatArray,
    *,
    radius_range_m: tuple[float, float] = (0.025, 0.06),
) -> list[SimpleSphere]:
    """Open3D DBSCAN (the seed's parameters), then one algebraic least-squares sphere per cluster.

    The cheapest Python pipeline we could think of: no RANSAC, so it is fast, but a cluster
    holding two touching apples or outliers gives one wrong sphere.

    Parameters
    ----------
    o3d : module
        The imported Open3D.
    points : numpy.ndarray
        ``(N, 3)`` cloud.
    radius_range_m : tuple of float
        Radius gate (m).

    Returns
    -------
    list of SimpleSphere
        One sphere per cluster whose fit passed the gate; inliers are the cluster.
    """
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    labels = np.asarray(cloud.cluster_dbscan(eps=0.05, min_points=10))
    out: list[SimpleSphere] = []
    for label in range(int(labels.max()) + 1 if len(labels) else 0):
        members = np.flatnonzero(labels == label).astype(np.int64)
        p = points[members]
        a = np.column_stack([2.0 * p, np.ones(len(p))])
        sol, *_ = np.linalg.lstsq(a, np.sum(p * p, axis=1), rcond=None)
        center = sol[:3]
        r2 = float(sol[3] + center @ center)
        if r2 > 0.0 and radius_range_m[0] <= np.sqrt(r2) <= radius_range_m[1]:
            out.append(SimpleSphere(center, float(np.sqrt(r2)), members))
    return out


def numpy_ransac(
    points: FloatArray,
    *,
    radius_range_m: tuple[float, float] = (0.025, 0.06),
    threshold_m: float = 0.0025,
    min_inliers: int = 30,
    hypotheses: int = 256,
    seed: int = 0,
) -> list[SimpleSphere]:
    """Vectorised sequential RANSAC with local sampling (the fastest pure-numpy design we found).

    Parameters
    ----------
    points : numpy.ndarray
        ``(N, 3)`` cloud.
    radius_range_m : tuple of float
        Radius gate (m).
    threshold_m : float
        Inlier distance to the surface (m).
    min_inliers : int
        Smallest accepted sphere.
    hypotheses : int
        4-point hypotheses per round.
    seed : int
        Sampling seed.

    Returns
    -------
    list of SimpleSphere
        The spheres in the order found, with their inliers.
    """
    rng = np.random.default_rng(seed)
    r_min, r_max = radius_range_m
    active = np.ones(len(points), dtype=bool)
    out: list[SimpleSphere] = []
    failures = 0
    while active.sum() >= min_inliers and failures < 2:
        idx = np.flatnonzero(active)
        pts = points[idx]
        seeds = rng.integers(0, len(pts), hypotheses)
        d_seed = np.linalg.norm(pts[None, :, :] - pts[seeds, None, :], axis=2)  # (H, N)
        reach = r_min * (2.0 * r_max / r_min) ** rng.random(hypotheses)
        keys = np.where(d_seed <= reach[:, None], rng.random(d_seed.shape), -1.0)
        keys[np.arange(hypotheses), seeds] = -1.0
        nbrs = np.argsort(-keys, axis=1)[:, :3]  # 3 random neighbours within reach
        ok = np.take_along_axis(keys, nbrs, axis=1).min(axis=1) >= 0.0
        p0 = pts[seeds]
        q = pts[nbrs] - p0[:, None, :]  # (H, 3, 3)
        a = 2.0 * q
        b = np.sum(q * q, axis=2)
        det = np.linalg.det(a)
        norms = np.prod(np.linalg.norm(q, axis=2), axis=1)
        ok &= np.abs(det) > 1e-3 * 8.0 * norms
        a[~ok] = np.eye(3)
        rel = np.linalg.solve(a, b[..., None])[..., 0]
        centers = p0 + rel
        radii = np.linalg.norm(rel, axis=1)
        ok &= (radii >= r_min) & (radii <= r_max)
        if not ok.any():
            failures += 1
            continue
        c_ok, r_ok = centers[ok], radii[ok]
        resid = np.abs(np.linalg.norm(pts[None, :, :] - c_ok[:, None, :], axis=2) - r_ok[:, None])
        counts = (resid <= threshold_m).sum(axis=1)
        best = int(np.argmax(counts))
        if counts[best] < min_inliers:
            failures += 1
            continue
        c, r = c_ok[best], r_ok[best]
        inl = np.abs(np.linalg.norm(pts - c, axis=1) - r) <= threshold_m
        for _ in range(4):  # Gauss-Newton on |p - c| - r, re-selecting inliers
            p = pts[inl]
            for _ in range(10):
                d = p - c
                n = np.linalg.norm(d, axis=1)
                jac = np.column_stack([-d / n[:, None], -np.ones(len(p))])
                step, *_ = np.linalg.lstsq(jac, -(n - r), rcond=None)
                c, r = c + step[:3], r + step[3]
                if np.linalg.norm(step) < 1e-9:
                    break
            inl = np.abs(np.linalg.norm(pts - c, axis=1) - r) <= threshold_m
        if r_min <= r <= r_max and inl.sum() >= min_inliers:
            out.append(SimpleSphere(c, float(r), idx[inl].astype(np.int64)))
            active[idx[inl]] = False
            failures = 0
        else:
            failures += 1
    return out


@dataclass(frozen=True)
class Accuracy:
    """How well a fit recovered the true apples.

    Attributes
    ----------
    found : int
        True apples matched by a sphere within ``gate_m`` (one-to-one, nearest first).
    n_true : int
        True apples.
    invented : int
        Spheres that matched no apple.
    centre_error_mm : float
        Mean centre error of the matched apples (mm); NaN when none matched.
    radius_error_mm : float
        Mean absolute radius error of the matched apples (mm); NaN when none matched.
    """

    found: int
    n_true: int
    invented: int
    centre_error_mm: float
    radius_error_mm: float

    def to_json(self) -> dict[str, float | int]:
        """The score as a JSON-ready dict."""
        return {
            "found": self.found,
            "n_true": self.n_true,
            "invented": self.invented,
            "centre_error_mm": self.centre_error_mm,
            "radius_error_mm": self.radius_error_mm,
        }

    def at_least_as_good_as(self, other: Accuracy) -> bool:
        """Found no fewer, invented no more, centre error no worse (+0.05 mm measurement slack)."""
        if self.found < other.found or self.invented > other.invented:
            return False
        if other.found == 0:
            return True
        return self.centre_error_mm <= other.centre_error_mm + 0.05


def accuracy(
    spheres: Sequence[Any],
    true_centers: FloatArray,
    true_radii: Sequence[float],
    *,
    gate_m: float = 0.01,
) -> Accuracy:
    """Score spheres (anything with ``.center`` and ``.radius``) against the true apples.

    Parameters
    ----------
    spheres : sequence
        The fit.
    true_centers : numpy.ndarray
        ``(A, 3)`` true centres (m).
    true_radii : sequence of float
        ``(A,)`` true radii (m).
    gate_m : float
        Largest centre error of a match (m), default 1 cm.

    Returns
    -------
    Accuracy
        Found, invented and mean errors.
    """
    centers = [np.asarray(s.center, dtype=np.float64) for s in spheres]
    radii = [float(s.radius) for s in spheres]
    used: set[int] = set()
    centre_errors: list[float] = []
    radius_errors: list[float] = []
    for c, r_true in zip(np.asarray(true_centers), true_radii, strict=True):
        best: tuple[int, float] | None = None
        for i, center in enumerate(centers):
            e = float(np.linalg.norm(center - c))
            if i not in used and e < gate_m and (best is None or e < best[1]):
                best = (i, e)
        if best is not None:
            used.add(best[0])
            centre_errors.append(best[1] * 1e3)
            radius_errors.append(abs(radii[best[0]] - float(r_true)) * 1e3)
    nan = float("nan")
    return Accuracy(
        found=len(centre_errors),
        n_true=len(true_centers),
        invented=len(centers) - len(used),
        centre_error_mm=statistics.fmean(centre_errors) if centre_errors else nan,
        radius_error_mm=statistics.fmean(radius_errors) if radius_errors else nan,
    )
