"""Benchmark: `applenbv.fit_spheres` against the seed's pipeline and a vectorised numpy RANSAC.

Same run, same cloud: a seed-sized map (5 apples of radius 4.87 cm seen from one side, 1 mm
noise, reduced to 1 cm voxel means, plus 10 % uniform outliers), mirroring
`crates/nbv_core/benches/sphere_fit.rs`. Peers:

(a) the seed's pipeline reimplemented faithfully: Open3D ``cluster_dbscan(eps=0.05,
    min_points=10)``, then per cluster ``pyransac3d.Sphere().fit(points, thresh)`` with the
    threshold schedule 0.01, 1e-3, 1e-4, 1e-5, keeping the first fit whose radius passes the
    0.04-0.06 m gate;
(b) a vectorised numpy sequential RANSAC written for this bench (batched local 4-point solves,
    batched inlier counting, Gauss-Newton refinement with inlier re-selection, removal).

Prints median wall time, the ratio ours/peer, and accuracy (apples found, spheres invented, mean
centre error) side by side. Run: ``python benches/bench_sphere_fit.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

import applenbv

FloatArray = npt.NDArray[np.float64]
Fit = list[tuple[FloatArray, float]]

CENTERS = np.array(
    [
        [0.00, 0.60, 0.50],
        [0.11, 0.62, 0.52],
        [-0.12, 0.58, 0.47],
        [0.05, 0.63, 0.62],
        [-0.06, 0.61, 0.38],
    ]
)
RADIUS_M = 0.0487
CAMERA = np.array([0.0, 0.1, 0.5])


def seed_like_cloud(seed: int, voxel_m: float = 0.01) -> FloatArray:
    """Visible-side samples of the 5 apples with 1 mm noise, voxel means, 10 % outliers."""
    rng = np.random.default_rng(seed)
    parts = []
    for c in CENTERS:
        u = rng.normal(size=(20_000, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        toward = (CAMERA - c) / np.linalg.norm(CAMERA - c)
        u = u[u @ toward > 0.0]
        parts.append(c + u * (RADIUS_M + 0.001 * rng.normal(size=(len(u), 1))))
    dense = np.vstack(parts)
    keys = np.floor(dense / voxel_m).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), dense)
    means = sums / counts[:, None]
    outliers = rng.uniform([-0.25, 0.45, 0.3], [0.25, 0.75, 0.7], size=(len(means) // 10, 3))
    cloud: FloatArray = np.vstack([means, outliers])
    return cloud[rng.permutation(len(cloud))]


def ours(points: FloatArray) -> Fit:
    return [(s.center, s.radius) for s in applenbv.fit_spheres(points, seed=0)]


def seed_pipeline(points: FloatArray) -> Fit:
    """Open3D DBSCAN + pyransac3d per cluster with the seed's threshold schedule and gate."""
    import open3d as o3d
    import pyransac3d  # type: ignore[import-untyped]

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    labels = np.asarray(cloud.cluster_dbscan(eps=0.05, min_points=10))
    out: Fit = []
    for label in range(labels.max() + 1 if len(labels) else 0):
        cluster = points[labels == label]
        for thresh in (0.01, 1e-3, 1e-4, 1e-5):
            center, radius, _ = pyransac3d.Sphere().fit(cluster, thresh=thresh)
            if 0.04 <= radius <= 0.06:
                out.append((np.asarray(center, dtype=np.float64), float(radius)))
                break
    return out


def numpy_ransac(
    points: FloatArray,
    *,
    radius_range_m: tuple[float, float] = (0.025, 0.06),
    threshold_m: float = 0.0025,
    min_inliers: int = 30,
    hypotheses: int = 256,
    seed: int = 0,
) -> Fit:
    """Vectorised sequential RANSAC with local sampling, the same design as ours in numpy."""
    rng = np.random.default_rng(seed)
    r_min, r_max = radius_range_m
    active = np.ones(len(points), dtype=bool)
    out: Fit = []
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
            out.append((c, float(r)))
            active[idx[inl]] = False
            failures = 0
        else:
            failures += 1
    return out


def accuracy(fit: Fit) -> tuple[int, int, float]:
    """(apples found within 1 cm, spheres matching no apple, mean centre error in mm)."""
    used: set[int] = set()
    errors = []
    for c in CENTERS:
        best = None
        for i, (center, _) in enumerate(fit):
            e = float(np.linalg.norm(center - c))
            if i not in used and e < 0.01 and (best is None or e < best[1]):
                best = (i, e)
        if best is not None:
            used.add(best[0])
            errors.append(best[1] * 1e3)
    mean = statistics.fmean(errors) if errors else float("nan")
    return len(errors), len(fit) - len(used), mean


def median_ms(f: Callable[[FloatArray], Fit], points: FloatArray, repeats: int) -> float:
    f(points)  # warm-up (imports, allocations)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(points)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs of the slow peers")
    parser.add_argument("--seed", type=int, default=1, help="seed of the synthetic cloud")
    args = parser.parse_args()
    points = seed_like_cloud(args.seed)
    print(f"cloud: {len(points)} points (5 apples r = {RADIUS_M * 100} cm, 1 cm voxel means)")
    peers: list[tuple[str, Callable[[FloatArray], Fit], int]] = [
        ("applenbv.fit_spheres", ours, max(50, 10 * args.repeats)),
        ("numpy RANSAC (b)", numpy_ransac, 2 * args.repeats),
        ("seed: Open3D DBSCAN + pyransac3d (a)", seed_pipeline, args.repeats),
    ]
    ours_ms = None
    print(
        f"{'pipeline':40} {'median ms':>10} {'ours/peer':>10} {'speed-up':>9} {'found':>6} "
        f"{'invented':>9} {'centre err mm':>14}"
    )
    for name, f, repeats in peers:
        ms = median_ms(f, points, repeats)
        ours_ms = ms if ours_ms is None else ours_ms
        found, invented, err = accuracy(f(points))
        print(
            f"{name:40} {ms:10.3f} {ours_ms / ms:10.4f} {ms / ours_ms:8.1f}x {found:4d}/5 "
            f"{invented:9d} {err:14.3f}"
        )


if __name__ == "__main__":
    main()
