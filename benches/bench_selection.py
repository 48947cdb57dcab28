"""Next-view selection on a seed-sized map: applenbv.NbvPlanner vs the same selection in numpy.

The map mirrors crates/nbv_core/benches/selection.rs: the 5 seed apples (r = 0.0487 m), 400
points each on the half facing the robot base (origin), with +-1 mm radial noise. One selection =
match spheres to apples, count inlier points per bin, pick the least-filled unvisited front bin,
compute its clamped view and check its line of sight against the other apples. Both sides start
from a fresh planner every repetition and must pick the same bin and camera position. Fitting
(`fit_spheres`) is not part of this branch; the lead adds it to the timed pipeline later.

Run: python benches/bench_selection.py [--repeats N]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

import applenbv

RADIUS = 0.0487
APPLES = np.array(
    [
        (0.800, -0.0749, 0.615),
        (0.747, 0.111, 0.674),
        (0.829, -0.200, 0.724),
        (0.832, 0.069, 0.516),
        (0.874, -0.192, 0.516),
    ]
)
TOWARD = np.zeros(3)
SHOULDER = np.array([0.0, 0.0, 0.1625])
REACH_M = 0.8
MIN_Z_M = 0.2
MIN_POINTS = 100
FRONT = np.array(applenbv.FRONT_BINS)
MARGIN = 1e-9


@dataclass(frozen=True)
class Sphere:
    center: npt.NDArray[np.float64]
    radius: float
    inlier_indices: npt.NDArray[np.int64]


def seed_map(points_per_apple: int = 400, seed: int = 7) -> tuple[np.ndarray, list[Sphere]]:
    rng = np.random.default_rng(seed)
    chunks, spheres, start = [], [], 0
    for c in APPLES:
        toward = -c * [1, 1, 0]
        toward /= np.linalg.norm(toward)
        got: list[np.ndarray] = []
        while sum(len(g) for g in got) < points_per_apple:
            d = rng.normal(size=(points_per_apple, 3))
            got.append(d[d @ toward >= 0])
        d = np.concatenate(got)[:points_per_apple]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = RADIUS + rng.uniform(-0.001, 0.001, size=(points_per_apple, 1))
        chunks.append(c + d * r)
        spheres.append(Sphere(c, RADIUS, np.arange(start, start + points_per_apple)))
        start += points_per_apple
    return np.concatenate(chunks), spheres


# ---- the same selection in numpy -------------------------------------------------------------


def frame(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = (TOWARD - c) * [1, 1, 0]
    u /= np.linalg.norm(u)
    return u, np.array([-u[1], u[0], 0.0])


def bins_of(points: np.ndarray, c: np.ndarray) -> np.ndarray:
    u, w = frame(c)
    d = points - c
    phi = np.mod(np.arctan2(d @ w, d @ u), 2 * np.pi)
    sector = np.minimum(np.floor(phi / (np.pi / 4)).astype(np.int64), 7)
    bins: np.ndarray = sector + 8 * (d[:, 2] < 0)
    return bins


def direction(c: np.ndarray, b: int) -> np.ndarray:
    u, w = frame(c)
    az = (b % 8 + 0.5) * np.pi / 4
    el = np.pi / 4 if b < 8 else -np.pi / 4
    return math.cos(el) * (math.cos(az) * u + math.sin(az) * w) + math.sin(el) * np.array(
        [0, 0, 1.0]
    )


def feasible(p: np.ndarray) -> bool:
    return bool(p[2] >= MIN_Z_M and np.linalg.norm(p - SHOULDER) <= REACH_M)


def clamp(c: np.ndarray, v: np.ndarray, d: float) -> np.ndarray:
    desired = c + d * v
    if feasible(desired):
        return desired
    reach, min_z = REACH_M - MARGIN, MIN_Z_M + MARGIN
    lo, hi = 0.0, d
    if v[2] > 0:
        lo = max(lo, (min_z - c[2]) / v[2])
    elif v[2] < 0:
        hi = min(hi, (min_z - c[2]) / v[2])
    a = c - SHOULDER
    b = float(v @ a)
    disc = b * b - (float(a @ a) - reach * reach)
    if disc >= 0:
        lo, hi = max(lo, -b - math.sqrt(disc)), min(hi, -b + math.sqrt(disc))
        if hi > 0 and hi >= lo:
            return c + hi * v
    off = desired - SHOULDER
    on_ball = (
        SHOULDER + off * (reach / np.linalg.norm(off)) if np.linalg.norm(off) > reach else desired
    )
    if on_ball[2] >= min_z:
        return on_ball
    on_plane = np.array([desired[0], desired[1], max(desired[2], min_z)])
    if np.linalg.norm(on_plane - SHOULDER) <= reach:
        return on_plane
    rho = math.sqrt(max(reach * reach - (min_z - SHOULDER[2]) ** 2, 0.0))
    h = (desired - SHOULDER) * [1, 1, 0]
    h /= np.linalg.norm(h)
    return np.array([SHOULDER[0] + rho * h[0], SHOULDER[1] + rho * h[1], min_z])


def segment_hits(p: np.ndarray, q: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> bool:
    if len(centers) == 0:
        return False
    d = q - p
    t = np.clip(((centers - p) @ d) / (d @ d), 0.0, 1.0)
    closest = p + t[:, None] * d
    return bool((np.linalg.norm(closest - centers, axis=1) <= radii).any())


class NumpyPlanner:
    def __init__(self) -> None:
        self.centers = np.zeros((0, 3))
        self.radii = np.zeros(0)
        self.counts = np.zeros((0, 16), np.int64)
        self.visited: set[tuple[int, int]] = set()

    def next_view(
        self, points: np.ndarray, spheres: list[Sphere]
    ) -> tuple[int, int, np.ndarray] | None:
        sc = np.array([s.center for s in spheres])
        sr = np.array([s.radius for s in spheres])
        # greedy matching by distance (ties by sphere, then apple)
        ids = np.full(len(spheres), -1)
        if len(self.centers):
            dist = np.linalg.norm(sc[:, None, :] - self.centers[None, :, :], axis=2)
            i, a = np.nonzero(dist < self.radii[None, :])
            taken: set[int] = set()
            for k in np.lexsort((a, i, dist[i, a])):
                if ids[i[k]] < 0 and a[k] not in taken:
                    ids[i[k]] = a[k]
                    taken.add(int(a[k]))
        for k in range(len(spheres)):
            counts = np.bincount(bins_of(points[spheres[k].inlier_indices], sc[k]), minlength=16)
            if ids[k] < 0:
                ids[k] = len(self.centers)
                self.centers = np.vstack([self.centers, sc[k]])
                self.radii = np.append(self.radii, sr[k])
                self.counts = np.vstack([self.counts, counts])
            else:
                self.centers[ids[k]], self.radii[ids[k]], self.counts[ids[k]] = sc[k], sr[k], counts
        n = len(self.centers)
        apple = np.repeat(np.arange(n), len(FRONT))
        b = np.tile(FRONT, n)
        cnt = self.counts[apple, b]
        keep = (cnt < MIN_POINTS) & np.array(
            [(int(x), int(y)) not in self.visited for x, y in zip(apple, b, strict=True)],
            dtype=np.bool_,
        )
        order = np.lexsort((b[keep], apple[keep], cnt[keep]))
        fitted = ids
        for a_id, bin_id in zip(apple[keep][order], b[keep][order], strict=True):
            c, r = self.centers[a_id], self.radii[a_id]
            v = direction(c, int(bin_id))
            pos = clamp(c, v, float(np.linalg.norm(TOWARD - c)))
            others = fitted[fitted != a_id]
            if np.linalg.norm(pos - c) <= r or segment_hits(
                pos, c + r * v, self.centers[others], self.radii[others]
            ):
                continue
            self.visited.add((int(a_id), int(bin_id)))
            return int(a_id), int(bin_id), pos
        return None


def median_ms(f, repeats: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args()
    points, spheres = seed_map()

    rust = applenbv.NbvPlanner(
        toward_in_world=TOWARD, shoulder_in_world=SHOULDER, reach_m=REACH_M, min_z_m=MIN_Z_M
    )
    view = rust.next_view(points, spheres)
    ref = NumpyPlanner().next_view(points, spheres)
    assert view is not None
    assert ref is not None
    agree = (view.apple, view.bin) == ref[:2] and np.allclose(view.position, ref[2], atol=1e-9)
    print(
        f"seed map: {len(points)} points, {len(spheres)} apples; first view apple {view.apple} "
        f"bin {view.bin} clamped={view.clamped}; numpy agrees: {agree}"
    )

    inner: list[float] = []

    def run_rust() -> None:
        planner = applenbv.NbvPlanner(
            toward_in_world=TOWARD, shoulder_in_world=SHOULDER, reach_m=REACH_M, min_z_m=MIN_Z_M
        )
        planner.next_view(points, spheres)
        inner.append(planner.last_selection_ms)

    def run_numpy() -> None:
        NumpyPlanner().next_view(points, spheres)

    for f in (run_rust, run_numpy):  # warm-up
        median_ms(f, 10)
    inner.clear()
    t_rust = median_ms(run_rust, args.repeats)
    t_numpy = median_ms(run_numpy, args.repeats)
    t_inner = statistics.median(inner)
    print(f"applenbv.NbvPlanner.next_view (Python call) median {t_rust:.4f} ms")
    print(f"  selection inside Rust (last_selection_ms)  median {t_inner:.4f} ms")
    print(f"numpy selection                              median {t_numpy:.4f} ms")
    print(f"ratio numpy / applenbv (Python call): {t_numpy / t_rust:.1f}x")
    print(f"ratio numpy / applenbv (inside Rust): {t_numpy / t_inner:.1f}x")
    if not agree:
        raise SystemExit("numpy and applenbv chose different views")


if __name__ == "__main__":
    main()
