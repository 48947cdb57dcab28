"""Benchmark: insert the same ~300k-point depth scan into applenbv.VoxelMap and into OctoMap.

The scan is a synthetic 640x480 depth image (pinhole camera, 62.4 deg horizontal field of view)
of five spheres in front of a tilted plane, ray-cast analytically, rays about 0.3-1 m long. Both
maps are built from scratch for every repeat, at 1 cm and at 5 mm, in the same run; the script
prints the median wall times, the speed-up (OctoMap time / VoxelMap time), the median CPU time
of the process (all threads; less sensitive to other load on a shared machine) and the agreement
of the occupied and free voxel sets (intersection over union).

Usage: ``python benches/bench_voxel_map.py [--quick] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import octomap
from numpy.typing import NDArray

from applenbv import VoxelMap

Array = NDArray[np.float64]

SPHERES = (
    ((0.05, 0.02, 0.45), 0.06),
    ((-0.18, -0.08, 0.6), 0.08),
    ((0.2, 0.12, 0.7), 0.1),
    ((-0.1, 0.18, 0.55), 0.05),
    ((0.12, -0.15, 0.5), 0.045),
)


def depth_scan(
    width: int = 640, height: int = 480, *, origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> tuple[Array, Array]:
    """Ray-cast a pinhole camera at `origin` looking along +z; return (points (N,3), origin)."""
    o = np.asarray(origin, dtype=np.float64)
    fx = (width / 2) / np.tan(np.radians(62.4) / 2)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = np.stack([(u - width / 2) / fx, (v - height / 2) / fx, np.ones_like(u)], axis=-1)
    d = d.reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # A plane tilted about the x axis, about 0.9-1.0 m in front of the camera.
    normal = np.array([0.0, 0.2, -1.0]) / np.linalg.norm([0.0, 0.2, -1.0])
    offset = -0.95
    denom = d @ normal
    t = np.where(denom < -1e-9, (offset - o @ normal) / np.where(denom == 0, 1, denom), np.inf)
    t = np.where(t > 0, t, np.inf)
    for center, radius in SPHERES:
        oc = o - np.asarray(center)
        b = d @ oc
        disc = b * b - (oc @ oc - radius * radius)
        ts = -b - np.sqrt(np.maximum(disc, 0.0))
        t = np.where((disc > 0) & (ts > 0) & (ts < t), ts, t)
    keep = np.isfinite(t)
    return o + d[keep] * t[keep, None], o


def octomap_keys(tree: octomap.OcTree, res: float) -> tuple[set[tuple[int, int, int]], ...]:
    """Occupied and free voxel keys (floor(coord/res)) of an OctoMap, pruned leaves expanded."""
    occ: set[tuple[int, int, int]] = set()
    free: set[tuple[int, int, int]] = set()
    for leaf in tree.begin_leafs():
        size = leaf.getSize()
        n = round(size / res)
        lo = np.floor((np.asarray(leaf.getCoordinate()) - size / 2) / res + 0.5).astype(int)
        target = occ if tree.isNodeOccupied(leaf) else free
        for i in range(n):
            for j in range(n):
                for k in range(n):
                    target.add((lo[0] + i, lo[1] + j, lo[2] + k))
    return occ, free


def iou(a: set[tuple[int, int, int]], b: set[tuple[int, int, int]]) -> float:
    return len(a & b) / max(1, len(a | b))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="160x120 scan, 3 repeats")
    parser.add_argument("--repeats", type=int, default=None, help="repeats per measurement")
    args = parser.parse_args()
    width, height = (160, 120) if args.quick else (640, 480)
    repeats = args.repeats or (3 if args.quick else 5)
    points, origin = depth_scan(width, height)
    lengths = np.linalg.norm(points - origin, axis=1)
    print(
        f"scan: {len(points)} points, ray length {lengths.min():.2f}-{lengths.max():.2f} m, "
        f"{repeats} repeats"
    )
    for res in (0.01, 0.005):
        ours: list[float] = []
        theirs: list[float] = []
        ours_cpu: list[float] = []
        theirs_cpu: list[float] = []
        for _ in range(repeats):
            vm = VoxelMap(res)
            c0, t0 = time.process_time(), time.perf_counter()
            vm.insert_scan(points, origin)
            ours.append(time.perf_counter() - t0)
            ours_cpu.append(time.process_time() - c0)
            tree = octomap.OcTree(res)
            c0, t0 = time.process_time(), time.perf_counter()
            tree.insertPointCloud(points, origin)
            theirs.append(time.perf_counter() - t0)
            theirs_cpu.append(time.process_time() - c0)
        t_ours, t_theirs = statistics.median(ours), statistics.median(theirs)
        occ, free = octomap_keys(tree, res)
        ours_occ = {tuple(k) for k in vm.occupied_keys().tolist()}
        ours_free = {tuple(k) for k in vm.free_keys().tolist()}
        print(
            f"{res * 1000:.0f} mm: VoxelMap {t_ours * 1000:8.1f} ms | "
            f"OctoMap {t_theirs * 1000:8.1f} ms | speed-up (OctoMap / VoxelMap) "
            f"{t_theirs / t_ours:5.1f}x | voxels {vm.n_voxels} | IoU occupied "
            f"{iou(ours_occ, occ):.4f} free {iou(ours_free, free):.4f}"
        )
        c_ours, c_theirs = statistics.median(ours_cpu), statistics.median(theirs_cpu)
        print(
            f"      CPU time (all threads): VoxelMap {c_ours * 1000:8.1f} ms | "
            f"OctoMap {c_theirs * 1000:8.1f} ms | ratio {c_theirs / c_ours:5.1f}x"
        )


if __name__ == "__main__":
    main()
