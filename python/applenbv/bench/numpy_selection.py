"""Next-view selection in numpy: the reference the core's :class:`applenbv.NbvPlanner` is timed
against (moved here from ``benches/bench_selection.py``; that script now wraps it).

It does what the planner does (issue 3): match spheres to known apples (centre distance below the
radius, greedy by distance), count inlier points per hemisphere-octant bin, take the least-filled
unvisited front bin over all apples (ties by apple, then bin), place the view (seed standoff rule:
the distance to the robot base; both reach clamps), skip a view another fitted apple blocks.

:func:`seed_map` is the synthetic seed-sized map of the selection bench (5 seed apples, 400
points each on the half facing the robot base, +-1 mm radial noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Radius of the seed apples (m).
SEED_RADIUS_M = 0.0487
#: Centres of the seed apples (m), world frame, robot base at the origin.
SEED_APPLES = np.array(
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
FRONT = np.array((0, 1, 6, 7, 8, 9, 14, 15))
_MARGIN = 1e-9


@dataclass(frozen=True)
class SimpleSphere:
    """A fitted sphere as the planners take it (duck type of :class:`applenbv.Sphere`).

    Attributes
    ----------
    center : numpy.ndarray
        ``(3,)`` centre (m).
    radius : float
        Radius (m).
    inlier_indices : numpy.ndarray
        ``(M,)`` indices of its points in the cloud.
    """

    center: FloatArray
    radius: float
    inlier_indices: IntArray


def seed_map(points_per_apple: int = 400, seed: int = 7) -> tuple[FloatArray, list[SimpleSphere]]:
    """The selection bench's seed-sized map: points and the true spheres with their inliers.

    Parameters
    ----------
    points_per_apple : int
        Points per apple on the half facing the robot base.
    seed : int
        Noise seed.

    Returns
    -------
    (numpy.ndarray, list of SimpleSphere)
        ``(5 * points_per_apple, 3)`` points and one sphere per apple.
    """
    rng = np.random.default_rng(seed)
    chunks, spheres, start = [], [], 0
    for c in SEED_APPLES:
        toward = -c * np.array([1.0, 1.0, 0.0])
        toward /= np.linalg.norm(toward)
        got: list[FloatArray] = []
        while sum(len(g) for g in got) < points_per_apple:
            d = rng.normal(size=(points_per_apple, 3))
            got.append(d[d @ toward >= 0])
        d = np.concatenate(got)[:points_per_apple]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = SEED_RADIUS_M + rng.uniform(-0.001, 0.001, size=(points_per_apple, 1))
        chunks.append(c + d * r)
        spheres.append(SimpleSphere(c, SEED_RADIUS_M, np.arange(start, start + points_per_apple)))
        start += points_per_apple
    return np.concatenate(chunks), spheres


def _frame(c: FloatArray) -> tuple[FloatArray, FloatArray]:
    u = (TOWARD - c) * np.array([1.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.array([-u[1], u[0], 0.0])


def bins_of(points: FloatArray, c: FloatArray) -> IntArray:
    """Hemisphere-octant bin (0..15) of each point around centre ``c`` (robot base at origin)."""
    u, w = _frame(c)
    d = points - c
    phi = np.mod(np.arctan2(d @ w, d @ u), 2 * np.pi)
    sector = np.minimum(np.floor(phi / (np.pi / 4)).astype(np.int64), 7)
    bins: IntArray = sector + 8 * (d[:, 2] < 0)
    return bins


def _direction(c: FloatArray, b: int) -> FloatArray:
    u, w = _frame(c)
    az = (b % 8 + 0.5) * np.pi / 4
    el = np.pi / 4 if b < 8 else -np.pi / 4
    out: FloatArray = math.cos(el) * (math.cos(az) * u + math.sin(az) * w) + math.sin(
        el
    ) * np.array([0, 0, 1.0])
    return out


def _feasible(p: FloatArray) -> bool:
    return bool(p[2] >= MIN_Z_M and np.linalg.norm(p - SHOULDER) <= REACH_M)


def _clamp(c: FloatArray, v: FloatArray, d: float) -> FloatArray:
    desired: FloatArray = c + d * v
    if _feasible(desired):
        return desired
    reach, min_z = REACH_M - _MARGIN, MIN_Z_M + _MARGIN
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
            out: FloatArray = c + hi * v
            return out
    off = desired - SHOULDER
    on_ball: FloatArray = (
        SHOULDER + off * (reach / np.linalg.norm(off)) if np.linalg.norm(off) > reach else desired
    )
    if on_ball[2] >= min_z:
        return on_ball
    on_plane = np.array([desired[0], desired[1], max(desired[2], min_z)])
    if np.linalg.norm(on_plane - SHOULDER) <= reach:
        return on_plane
    rho = math.sqrt(max(reach * reach - (min_z - SHOULDER[2]) ** 2, 0.0))
    h = (desired - SHOULDER) * np.array([1.0, 1.0, 0.0])
    h /= np.linalg.norm(h)
    return np.array([SHOULDER[0] + rho * h[0], SHOULDER[1] + rho * h[1], min_z])


def _segment_hits(p: FloatArray, q: FloatArray, centers: FloatArray, radii: FloatArray) -> bool:
    if len(centers) == 0:
        return False
    d = q - p
    t = np.clip(((centers - p) @ d) / (d @ d), 0.0, 1.0)
    closest = p + t[:, None] * d
    return bool((np.linalg.norm(closest - centers, axis=1) <= radii).any())


class NumpyPlanner:
    """The planner's selection rule in numpy (robot base at the origin, seed reach model)."""

    def __init__(self) -> None:
        self.centers = np.zeros((0, 3))
        self.radii = np.zeros(0)
        self.counts = np.zeros((0, 16), np.int64)
        self.visited: set[tuple[int, int]] = set()

    def next_view(
        self, points: FloatArray, spheres: list[SimpleSphere]
    ) -> tuple[int, int, FloatArray] | None:
        """Choose the next view.

        Parameters
        ----------
        points : numpy.ndarray
            ``(N, 3)`` the cloud the spheres were fitted to.
        spheres : list of SimpleSphere
            Fitted spheres with inlier indices into ``points``.

        Returns
        -------
        (apple, bin, position) or None
            The chosen apple identity, bin and camera position; ``None`` when done.
        """
        if not spheres:
            return None
        sc = np.array([s.center for s in spheres])
        sr = np.array([s.radius for s in spheres])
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
        for a_id, bin_id in zip(apple[keep][order], b[keep][order], strict=True):
            c, r = self.centers[a_id], self.radii[a_id]
            v = _direction(c, int(bin_id))
            pos = _clamp(c, v, float(np.linalg.norm(TOWARD - c)))
            others = ids[ids != a_id]
            if np.linalg.norm(pos - c) <= r or _segment_hits(
                pos, c + r * v, self.centers[others], self.radii[others]
            ):
                continue
            self.visited.add((int(a_id), int(bin_id)))
            return int(a_id), int(bin_id), pos
        return None
