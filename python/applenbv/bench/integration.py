"""Map integration: :meth:`applenbv.VoxelMap.insert_scan` against OctoMap's ``insertPointCloud``.

Both maps are built from scratch on every repeat and get the same scans, the same voxel size and
the same maximum range. Agreement is the intersection over union of the occupied voxel sets and of
the free voxel sets (OctoMap's pruned leaves expanded to voxels of the map's size).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from applenbv.bench.config import BenchConfig
from applenbv.bench.peers import core_feature, import_peer
from applenbv.bench.report import Printer, Section, Target
from applenbv.bench.scans import PointScan
from applenbv.bench.timing import cpu_speedup, speedup, time_call

IntArray = npt.NDArray[np.int64]

_BITS = 21
_OFFSET = 1 << (_BITS - 1)


def pack_keys(keys: npt.ArrayLike) -> IntArray:
    """Unique, sorted int64 codes of ``(K, 3)`` integer voxel keys (each within +-2^20)."""
    k = np.asarray(keys, dtype=np.int64).reshape(-1, 3) + _OFFSET
    if k.size and (k.min() < 0 or k.max() >= (1 << _BITS)):
        raise ValueError("voxel keys out of the packable range +-2^20")
    codes: IntArray = (k[:, 0] << (2 * _BITS)) | (k[:, 1] << _BITS) | k[:, 2]
    return np.unique(codes)


def octomap_key_sets(tree: Any, res: float) -> tuple[IntArray, IntArray]:
    """Occupied and free voxel codes (:func:`pack_keys` of ``floor(coord / res)``) of an OcTree.

    Parameters
    ----------
    tree : octomap.OcTree
        The tree.
    res : float
        Its resolution (m).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Packed occupied and free keys, pruned leaves expanded.
    """
    coords, sizes, occupied = [], [], []
    for leaf in tree.begin_leafs():
        coords.append(leaf.getCoordinate())
        sizes.append(leaf.getSize())
        occupied.append(tree.isNodeOccupied(leaf))
    if not coords:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    c = np.asarray(coords, dtype=np.float64)
    s = np.asarray(sizes, dtype=np.float64)
    occ = np.asarray(occupied, dtype=bool)
    n_side = np.rint(s / res).astype(np.int64)
    lo = np.floor((c - s[:, None] / 2) / res + 0.5).astype(np.int64)
    out: list[list[IntArray]] = [[], []]
    for n in np.unique(n_side):
        grid = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
        for flag in (True, False):
            sel = (n_side == n) & (occ == flag)
            if sel.any():
                keys = (lo[sel][:, None, :] + grid[None, :, :]).reshape(-1, 3)
                out[0 if flag else 1].append(pack_keys(keys))
    occ_codes = np.unique(np.concatenate(out[0])) if out[0] else np.zeros(0, np.int64)
    free_codes = np.unique(np.concatenate(out[1])) if out[1] else np.zeros(0, np.int64)
    return occ_codes, free_codes


def iou(a: IntArray, b: IntArray) -> float:
    """Intersection over union of two sorted unique code arrays (1.0 when both are empty)."""
    union = len(np.union1d(a, b))
    return 1.0 if union == 0 else len(np.intersect1d(a, b, assume_unique=True)) / union


def insert_voxel_map(
    voxel_map_cls: Any, scans: Sequence[PointScan], res: float, max_range: float | None
) -> Any:
    """A new ``voxel_map_cls(res)`` with ``scans`` inserted in order (``max_range_m``)."""
    vm = voxel_map_cls(res)
    for scan in scans:
        vm.insert_scan(scan.points_in_world, scan.sensor_origin_in_world, max_range_m=max_range)
    return vm


def insert_octomap(
    octomap: ModuleType, scans: Sequence[PointScan], res: float, max_range: float | None
) -> Any:
    """A new ``octomap.OcTree(res)`` with ``scans`` inserted by ``insertPointCloud`` in order."""
    tree = octomap.OcTree(res)
    for scan in scans:
        tree.insertPointCloud(
            scan.points_in_world,
            scan.sensor_origin_in_world,
            maxrange=-1.0 if max_range is None else max_range,
        )
    return tree


def run_integration(
    cfg: BenchConfig,
    workloads: Sequence[tuple[str, Sequence[PointScan], float | None]],
    out: Printer,
) -> Section:
    """Time both maps on every workload and resolution; check agreement.

    Parameters
    ----------
    cfg : BenchConfig
        Repeats and resolutions.
    workloads : sequence of (name, scans, max_range_m)
        The scan sequences (inserted in order into one map) and the maximum range.
    out : callable
        Progress printer.

    Returns
    -------
    Section
        One row per workload and resolution.
    """
    section = Section(
        "integration",
        "Map integration: VoxelMap.insert_scan vs OctoMap insertPointCloud",
        columns=[
            ("scans", "workload"),
            ("points", "n_points"),
            ("voxel mm", "voxel_mm"),
            ("VoxelMap ms", "ours_ms"),
            ("spread", "ours_spread"),
            ("OctoMap ms", "peer_ms"),
            ("spread", "peer_spread"),
            ("ours/peer", "time_ratio"),
            ("speed-up x", "speedup"),
            ("CPU speed-up x", "cpu_speedup"),
            ("occ IoU %", "iou_occupied_pct"),
            ("free IoU %", "iou_free_pct"),
        ],
    )
    voxel_map_cls, why = core_feature("VoxelMap")
    if voxel_map_cls is None:
        section.status, section.reason = "skipped", why
        return section
    octomap, status = import_peer("octomap")
    if octomap is None:
        section.skip("OctoMap (octomap-python)", status.reason, out)
    for name, scans, max_range in workloads:
        n_points = sum(len(s.points_in_world) for s in scans)
        for res in cfg.resolutions_m:
            vm = insert_voxel_map(
                voxel_map_cls, scans, res, max_range
            )  # warm-up, kept for agreement
            ours = time_call(
                partial(insert_voxel_map, voxel_map_cls, scans, res, max_range),
                repeats=cfg.repeats,
                warmup=max(cfg.warmup - 1, 0),
            )
            row: dict[str, object] = {
                "workload": name,
                "n_scans": len(scans),
                "n_points": n_points,
                "voxel_mm": res * 1000.0,
                "max_range_m": max_range,
                "ours": ours.to_json(),
                "ours_ms": ours.median_ms,
                "ours_spread": ours.spread,
            }
            if octomap is not None:
                tree = insert_octomap(octomap, scans, res, max_range)  # warm-up, for agreement
                peer = time_call(
                    partial(insert_octomap, octomap, scans, res, max_range),
                    repeats=cfg.peer_repeats,
                    warmup=0,
                )
                occ_peer, free_peer = octomap_key_sets(tree, res)
                iou_occ = iou(pack_keys(vm.occupied_keys()), occ_peer)
                free_keys = getattr(vm, "free_keys", None)
                iou_free = iou(pack_keys(free_keys()), free_peer) if free_keys else float("nan")
                ratio = speedup(peer, ours)
                row.update(
                    {
                        "peer": peer.to_json(),
                        "peer_ms": peer.median_ms,
                        "peer_spread": peer.spread,
                        "time_ratio": ours.median_ms / peer.median_ms,
                        "speedup": ratio,
                        "cpu_speedup": cpu_speedup(peer, ours),
                        "iou_occupied_pct": 100.0 * iou_occ,
                        "iou_free_pct": 100.0 * iou_free,
                        "n_occupied": int(vm.n_occupied),
                        "n_voxels": int(vm.n_voxels),
                    }
                )
                agree = min(iou_occ, iou_free if np.isfinite(iou_free) else iou_occ)
                met = ratio >= 10.0 and agree >= 0.99
                detail = _integration_detail(ratio, agree)
                section.targets.append(
                    Target(
                        f"integration {name} {res * 1000:g} mm",
                        ratio,
                        ">= 10x, IoU >= 99%",
                        met,
                        detail,
                    )
                )
            section.rows.append(row)
            out(
                f"  {name} @ {res * 1000:g} mm: VoxelMap {ours.median_ms:.2f} ms"
                + (f", OctoMap {row['peer_ms']:.1f} ms" if "peer_ms" in row else "")
            )
    return section


def _integration_detail(ratio: float, agree: float) -> str:
    parts = [f"{ratio:.1f}x, agreement {100 * agree:.2f}%"]
    if ratio < 10.0:
        parts.append(f"speed-up short by {10.0 / ratio:.2f}x")
    if agree < 0.99:
        parts.append(f"agreement short by {100 * (0.99 - agree):.2f} points")
    return "; ".join(parts)
