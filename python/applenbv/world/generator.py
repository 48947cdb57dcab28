"""Deterministic generator of reachable apple canopies in front of the UR5e.

Everything is drawn from ``numpy.random.default_rng(seed)`` in a fixed order, so a seed always gives
the same scene (bit-identical floats) on every machine.

Apples
    Radii uniform in ``radius_range_m``; centres uniform in :data:`APPLE_REGION_M` (x 0.70-0.90,
    y -0.25-0.20, z 0.45-0.78 m — in front of a UR5e at the origin, which faces +x), rejected until

    * every pair keeps a surface gap of at least :data:`MIN_APPLE_GAP_M` (5 mm);
    * every apple is *visible from the front*: for any apple nearer the robot (smaller x), the
      lateral (y, z) distance between the centres is at least that nearer apple's radius, so the
      ray along -x from each apple's front-most point is not blocked by another apple;
    * every apple is *reachable with a standoff*: its centre is within
      ``reach_m + standoff_m`` = 0.80 + 0.25 m of the UR5e shoulder (base + 0.1625 m z), so a
      camera on the line from the apple to the shoulder at 0.25 m from the apple is within the
      arm's 0.80 m working reach. (Measured: IK solves every such view; over 10 seeds with
      leaves and 3 branches, 49 of 50 such views were also reached collision-free by
      ``World.move_camera_to`` -- the other was blocked by a neighbour's 2 cm padding.)

Leaves
    Thin elliptic discs, semi-axis a in 3-5 cm, b = (0.4-0.7)·a, default green. Centres are spread
    over the canopy's frontal rectangle (the y-z bounding box of the apples, padded by 5 cm) and
    in depth from 8 cm in front of the front-most apple surface to the back of the canopy; normals
    face ±x with up to 60° of random tilt. ``leaf_density`` is the *sum of the leaves' projected
    areas onto the y-z plane divided by the frontal rectangle's area* (overlaps count twice, so the
    covered fraction is lower); leaves are added until the sum reaches it. A leaf never cuts
    through an apple (its centre's distance to the apple centre is at least apple radius + a
    whenever the apple centre is closer to the leaf's plane than the apple radius), but leaves may
    hide apples from the camera.

Branches
    Brown cylinders of radius 8-20 mm, each from a point behind the canopy (x 0.92-1.00 m) to a
    point in the canopy volume (x from the mean apple x to 1.0 m), length ≥ 0.15 m, keeping a 1 cm
    gap from every apple.
"""

from __future__ import annotations

import math

import numpy as np

from applenbv.world.scene import Apple, Branch, Leaf, Scene

__all__ = [
    "APPLE_REGION_M",
    "MIN_APPLE_GAP_M",
    "REACH_M",
    "STANDOFF_M",
    "generate_scene",
]

#: Region of generated apple centres: ((x_min, x_max), (y_min, y_max), (z_min, z_max)) in m.
APPLE_REGION_M: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
    (0.70, 0.90),
    (-0.25, 0.20),
    (0.45, 0.78),
)
#: Minimum surface gap between two generated apples (m).
MIN_APPLE_GAP_M = 0.005
#: UR5e working reach from the shoulder used for the reachability rule (m).
REACH_M = 0.80
#: Camera standoff from an apple centre used for the reachability rule (m).
STANDOFF_M = 0.25
_SHOULDER_HEIGHT_M = 0.1625
_MAX_TRIES = 20_000
_BRANCH_GAP_M = 0.01


def _segment_point_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(a + t * ab - p))


def generate_scene(
    seed: int,
    *,
    n_apples: int = 5,
    radius_range_m: tuple[float, float] = (0.035, 0.05),
    leaf_density: float = 0.0,
    n_branches: int = 0,
) -> Scene:
    """Generate a reachable canopy (rules in the module docstring).

    Parameters
    ----------
    seed
        Seed of ``numpy.random.default_rng``; same seed and arguments → identical scene.
    n_apples
        Number of apples, 1..30.
    radius_range_m
        ``(min, max)`` apple radius in m, 0.01 ≤ min ≤ max ≤ 0.08.
    leaf_density
        Sum of projected leaf areas over the canopy's frontal area, 0..3 (0 = no leaves).
    n_branches
        Number of branches, 0..10.

    Returns
    -------
    Scene
        Named ``"generated-<seed>"``, robot base at the origin, default camera.

    Raises
    ------
    ValueError
        On an argument out of range, or if the apples cannot be placed under the rules (too many
        or too large for the region).
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if isinstance(n_apples, bool) or not isinstance(n_apples, int) or not 1 <= n_apples <= 30:
        raise ValueError(f"n_apples must be an int in 1..30, got {n_apples!r}")
    if isinstance(n_branches, bool) or not isinstance(n_branches, int) or not 0 <= n_branches <= 10:
        raise ValueError(f"n_branches must be an int in 0..10, got {n_branches!r}")
    try:
        r_min, r_max = (float(radius_range_m[0]), float(radius_range_m[1]))
    except (TypeError, IndexError, ValueError):
        raise ValueError(
            f"radius_range_m must be a (min, max) pair of floats, got {radius_range_m!r}"
        ) from None
    if len(radius_range_m) != 2 or not 0.01 <= r_min <= r_max <= 0.08:
        raise ValueError(
            f"radius_range_m must satisfy 0.01 <= min <= max <= 0.08 m, got {radius_range_m!r}"
        )
    if not (isinstance(leaf_density, int | float) and 0.0 <= float(leaf_density) <= 3.0):
        raise ValueError(f"leaf_density must be a number in [0, 3], got {leaf_density!r}")

    rng = np.random.default_rng(int(seed))
    shoulder = np.array([0.0, 0.0, _SHOULDER_HEIGHT_M])
    lo = np.array([r[0] for r in APPLE_REGION_M])
    hi = np.array([r[1] for r in APPLE_REGION_M])

    centers: list[np.ndarray] = []
    radii: list[float] = []
    tries = 0
    while len(centers) < n_apples:
        tries += 1
        if tries > _MAX_TRIES:
            raise ValueError(
                f"could not place {n_apples} apples of radius {radius_range_m} m in the region "
                f"{APPLE_REGION_M} under the gap/visibility rules; use fewer or smaller apples"
            )
        r = float(rng.uniform(r_min, r_max))
        c = rng.uniform(lo, hi)
        if np.linalg.norm(c - shoulder) > REACH_M + STANDOFF_M:
            continue
        ok = True
        for cj, rj in zip(centers, radii, strict=True):
            if np.linalg.norm(c - cj) < r + rj + MIN_APPLE_GAP_M:
                ok = False
                break
            lateral = float(np.linalg.norm(c[1:] - cj[1:]))
            nearer_radius = rj if cj[0] < c[0] else r
            if lateral < nearer_radius:
                ok = False
                break
        if ok:
            centers.append(c)
            radii.append(r)

    apples = tuple(
        Apple(center=(float(c[0]), float(c[1]), float(c[2])), radius=r)
        for c, r in zip(centers, radii, strict=True)
    )
    centers_arr = np.array(centers)
    radii_arr = np.array(radii)

    leaves: list[Leaf] = []
    if leaf_density > 0.0:
        y_lo = float(np.min(centers_arr[:, 1] - radii_arr)) - 0.05
        y_hi = float(np.max(centers_arr[:, 1] + radii_arr)) + 0.05
        z_lo = float(np.min(centers_arr[:, 2] - radii_arr)) - 0.05
        z_hi = float(np.max(centers_arr[:, 2] + radii_arr)) + 0.05
        x_lo = float(np.min(centers_arr[:, 0] - radii_arr)) - 0.08
        x_hi = float(np.max(centers_arr[:, 0] + radii_arr))
        target = float(leaf_density) * (y_hi - y_lo) * (z_hi - z_lo)
        covered = 0.0
        tries = 0
        while covered < target and tries < _MAX_TRIES:
            tries += 1
            a = float(rng.uniform(0.03, 0.05))
            b = a * float(rng.uniform(0.4, 0.7))
            center = np.array(
                [rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi), rng.uniform(z_lo, z_hi)]
            )
            tilt = float(rng.uniform(0.0, math.radians(60.0)))
            azimuth = float(rng.uniform(0.0, 2.0 * math.pi))
            facing = -1.0 if rng.random() < 0.5 else 1.0
            normal = np.array(
                [
                    facing * math.cos(tilt),
                    math.sin(tilt) * math.cos(azimuth),
                    math.sin(tilt) * math.sin(azimuth),
                ]
            )
            spin = float(rng.uniform(0.0, math.pi))
            # major axis: rotate a vector perpendicular to the normal by `spin` about it
            ref = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
            u = np.cross(normal, ref)
            u /= np.linalg.norm(u)
            v = np.cross(normal, u)
            major = math.cos(spin) * u + math.sin(spin) * v
            cuts_apple = False
            for c, r in zip(centers_arr, radii_arr, strict=True):
                plane_dist = abs(float(np.dot(c - center, normal)))
                if plane_dist < r and float(np.linalg.norm(c - center)) < r + a:
                    cuts_apple = True
                    break
            if cuts_apple:
                continue
            leaves.append(
                Leaf(
                    center=(float(center[0]), float(center[1]), float(center[2])),
                    normal=(float(normal[0]), float(normal[1]), float(normal[2])),
                    major_axis=(float(major[0]), float(major[1]), float(major[2])),
                    semi_axes=(a, b),
                )
            )
            covered += math.pi * a * b * abs(float(normal[0]))

    branches: list[Branch] = []
    tries = 0
    x_mid = float(np.mean(centers_arr[:, 0]))
    y_span = (float(np.min(centers_arr[:, 1])) - 0.1, float(np.max(centers_arr[:, 1])) + 0.1)
    z_span = (float(np.min(centers_arr[:, 2])) - 0.1, float(np.max(centers_arr[:, 2])) + 0.1)
    while len(branches) < n_branches and tries < _MAX_TRIES:
        tries += 1
        radius = float(rng.uniform(0.008, 0.02))
        start = np.array([rng.uniform(0.92, 1.0), rng.uniform(*y_span), rng.uniform(*z_span)])
        end = np.array([rng.uniform(x_mid, 1.0), rng.uniform(*y_span), rng.uniform(*z_span)])
        if np.linalg.norm(end - start) < 0.15:
            continue
        if any(
            _segment_point_distance(start, end, c) < r + radius + _BRANCH_GAP_M
            for c, r in zip(centers_arr, radii_arr, strict=True)
        ):
            continue
        branches.append(
            Branch(
                start=(float(start[0]), float(start[1]), float(start[2])),
                end=(float(end[0]), float(end[1]), float(end[2])),
                radius=radius,
            )
        )
    if len(branches) < n_branches:
        raise ValueError(
            f"could not place {n_branches} branches clear of the apples; use fewer branches"
        )

    return Scene(
        name=f"generated-{int(seed)}",
        apples=apples,
        leaves=tuple(leaves),
        branches=tuple(branches),
    )
