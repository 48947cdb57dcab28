"""VoxelMap agrees with OctoMap's `insertPointCloud` on synthetic depth scans.

Scans are ray-cast analytically from a pinhole camera (spheres in front of a tilted plane) at
several sensor poses, at 1 cm and 5 mm, with and without a maximum range. OctoMap prunes eight
equal siblings into one larger leaf, so its leaves are expanded back to full-depth voxels; its key
at depth 16 is ``floor(coord / res) + 2**15``, ours ``floor(coord / res)``, so a leaf of size
``s`` centred at ``c`` covers our keys ``round((c - s/2) / res) + [0, s/res)`` per axis.

Conventions matched (and documented in `applenbv._core`/the Rust module): OctoMap's free cells of
a ray exclude the endpoint voxel, occupied endpoints win over free cells within a scan, and a ray
longer than the max range is cut at that range with the cut point's voxel neither free nor
occupied. OctoMap stores points as float32; the rare voxels where that rounding moves a point
across a voxel boundary are why agreement is measured, not required to be exact.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from applenbv import VoxelMap

octomap = pytest.importorskip("octomap")

Array = NDArray[np.float64]

SPHERES = (
    ((0.05, 0.02, 0.45), 0.06),
    ((-0.18, -0.08, 0.6), 0.08),
    ((0.2, 0.12, 0.7), 0.1),
    ((-0.1, 0.18, 0.55), 0.05),
)


def look_at(origin: Array, target: Array) -> Array:
    """Rotation whose columns are the camera x, y, z axes in the world (z toward target)."""
    z = target - origin
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, -1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def depth_scan(origin: tuple[float, float, float], width: int = 96, height: int = 72) -> Array:
    """Endpoints of a pinhole depth image (62.4 deg hfov) looking at the scene centre."""
    o = np.asarray(origin, dtype=np.float64)
    rot = look_at(o, np.array([0.0, 0.0, 0.6]))
    fx = (width / 2) / np.tan(np.radians(62.4) / 2)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d_cam = np.stack([(u - width / 2) / fx, (v - height / 2) / fx, np.ones_like(u)], -1)
    d = d_cam.reshape(-1, 3) @ rot.T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    normal = np.array([0.0, 0.2, -1.0]) / np.linalg.norm([0.0, 0.2, -1.0])
    denom = d @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(denom < -1e-9, (-0.95 - o @ normal) / denom, np.inf)
    t = np.where(t > 0, t, np.inf)
    for center, radius in SPHERES:
        oc = o - np.asarray(center)
        b = d @ oc
        disc = b * b - (oc @ oc - radius * radius)
        ts = -b - np.sqrt(np.maximum(disc, 0.0))
        t = np.where((disc > 0) & (ts > 0) & (ts < t), ts, t)
    keep = np.isfinite(t)
    return o + d[keep] * t[keep, None]


def pack(keys: NDArray[np.int64]) -> NDArray[np.int64]:
    k = keys.astype(np.int64) + (1 << 20)
    return np.unique((k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2])


def octomap_key_sets(tree: object, res: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Packed occupied and free full-depth keys of an OctoMap tree."""
    rows = [
        (*leaf.getCoordinate(), leaf.getSize(), tree.isNodeOccupied(leaf))  # type: ignore[attr-defined]
        for leaf in tree.begin_leafs()  # type: ignore[attr-defined]
    ]
    a = np.array(rows, dtype=np.float64).reshape(-1, 5)
    out = []
    for occupied in (1.0, 0.0):
        sel = a[a[:, 4] == occupied]
        keys = []
        for size in np.unique(sel[:, 3]):
            s = sel[sel[:, 3] == size]
            n = round(size / res)
            lo = np.floor((s[:, :3] - size / 2) / res + 0.5).astype(np.int64)
            offs = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
            keys.append((lo[:, None, :] + offs[None, :, :]).reshape(-1, 3))
        out.append(pack(np.concatenate(keys)) if keys else np.empty(0, np.int64))
    return out[0], out[1]


def iou(a: NDArray[np.int64], b: NDArray[np.int64]) -> float:
    inter = len(np.intersect1d(a, b, assume_unique=True))
    return inter / max(1, len(a) + len(b) - inter)


ORIGINS = ((0.0, 0.0, 0.0), (0.25, -0.1, 0.05), (-0.2, 0.15, -0.05))


@pytest.mark.parametrize("rays", ["grouped", "per_point"])
@pytest.mark.parametrize("res", [0.01, 0.005])
@pytest.mark.parametrize("max_range_m", [None, 0.7])
def test_occupied_and_free_sets_and_query_states_agree_with_octomap(
    res: float, max_range_m: float | None, rays: str
) -> None:
    ours = VoxelMap(res)
    tree = octomap.OcTree(res)
    for origin in ORIGINS:
        pts = depth_scan(origin)
        o = np.asarray(origin, dtype=np.float64)
        stats = ours.insert_scan(pts, o, max_range_m=max_range_m, rays=rays)
        tree.insertPointCloud(pts, o, maxrange=-1.0 if max_range_m is None else max_range_m)
        if max_range_m is not None:
            assert stats.n_truncated > 0  # the max-range branch is really exercised
    occ, free = octomap_key_sets(tree, res)
    iou_occ = iou(pack(ours.occupied_keys()), occ)
    iou_free = iou(pack(ours.free_keys()), free)
    assert len(occ) > 1000
    assert len(free) > 10_000
    assert iou_occ >= 0.99, f"occupied IoU {iou_occ:.4f}"
    assert iou_free >= 0.99, f"free IoU {iou_free:.4f}"

    # Random query points in the scanned region: states agree (OctoMap's search returns no
    # node for unknown space).
    rng = np.random.default_rng(5)
    q = rng.uniform([-0.5, -0.4, -0.1], [0.5, 0.4, 1.0], size=(3000, 3))
    # Query some points near surfaces too, where occupied voxels are.
    surface = depth_scan(ORIGINS[0])
    if max_range_m is not None:
        surface = surface[np.linalg.norm(surface - ORIGINS[0], axis=1) < max_range_m]
    q[:1000] = surface[rng.integers(0, len(surface), 1000)] + rng.normal(0, res, (1000, 3))
    mine = ours.query(q)
    theirs = np.empty(len(q), dtype=np.int8)
    for i, p in enumerate(q):
        try:
            node = tree.search(p)
            theirs[i] = VoxelMap.OCCUPIED if tree.isNodeOccupied(node) else VoxelMap.FREE
        except octomap.NullPointerException:
            theirs[i] = VoxelMap.UNKNOWN
    agreement = float((mine == theirs).mean())
    print(
        f"{rays} res {res} max_range {max_range_m}: IoU occupied {iou_occ:.4f} "
        f"free {iou_free:.4f}, query agreement {agreement:.4f}"
    )
    assert agreement >= 0.99, f"query agreement {agreement:.4f}"
    assert {0, 1, 2} <= set(theirs.tolist())


@pytest.mark.parametrize("res", [0.01, 0.005])
@pytest.mark.parametrize("max_range_m", [None, 0.7])
def test_per_voxel_rays_agree_with_octomaps_discretized_insertion(
    res: float, max_range_m: float | None
) -> None:
    """``rays="per_voxel"`` is OctoMap's ``discretize=True`` rule (one ray per endpoint voxel,
    to its centre; cut at the maximum range after discretizing): occupied and free sets agree
    to >= 99 % (the rays to voxel centres from these origins pass exactly through voxel edges
    more often than rays to raw points, where OctoMap's float32 ties decide)."""
    ours = VoxelMap(res)
    tree = octomap.OcTree(res)
    for origin in ORIGINS:
        pts = depth_scan(origin)
        o = np.asarray(origin, dtype=np.float64)
        ours.insert_scan(pts, o, max_range_m=max_range_m, rays="per_voxel")
        tree.insertPointCloud(
            pts, o, maxrange=-1.0 if max_range_m is None else max_range_m, discretize=True
        )
    occ, free = octomap_key_sets(tree, res)
    assert len(free) > 10_000
    iou_occ = iou(pack(ours.occupied_keys()), occ)
    iou_free = iou(pack(ours.free_keys()), free)
    assert iou_occ >= 0.99, f"occupied IoU {iou_occ:.4f}"
    assert iou_free >= 0.99, f"free IoU {iou_free:.4f}"
