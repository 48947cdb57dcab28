"""Map integration: :meth:`applenbv.VoxelMap.insert_scan` against OctoMap's ``insertPointCloud``.

Both maps are built from scratch on every repeat and get the same scans, the same voxel size and
the same maximum range, in two parities (each side given the same option, issue 14 section 1):

* ``exact``: ours ``rays="per_point"`` against OctoMap ``discretize=False`` (one ray per point);
* ``fast``: ours ``rays="grouped"`` (one ray per quarter-voxel group of endpoints) against
  OctoMap ``discretize=True`` (one ray per endpoint voxel);
* ``fast-same``: ours ``rays="per_voxel"`` (OctoMap's discretize rule: one ray per endpoint
  voxel, to its centre) against OctoMap ``discretize=True``: the fast parity with the same rays
  on both sides.

Two more rows per workload: ``mixed``, our fast mode against OctoMap's exact one (what earlier
READMEs quoted; an extra, not a parity), and ``labelled``, our fast mode with the scans' labels
(``insert_scan(..., labels=...)``, the labelled map) against the same without labels (goal:
within 15 %). Agreement is the intersection over union of the occupied voxel sets and of the free
voxel sets (OctoMap's pruned leaves expanded to voxels of the map's size), each parity against
OctoMap in the same mode; the fast rows also give each side's free-set IoU against OctoMap's exact
map (how far each fast rule moves the free space from the exact one).

Memory per known voxel: ours is ``VoxelMap.memory_bytes / n_voxels`` (the map's own estimate of
its storage: voxel records with hit counts per class and endpoint sums, and the hash index),
OctoMap's is ``OcTree.memoryUsage()`` (its own estimate: every node, inner ones included, and the
children arrays) over the voxels it knows at the map's resolution once pruned leaves are expanded
(pruning counts in its favour).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from applenbv import _core
from applenbv.bench.config import BenchConfig
from applenbv.bench.harness import (
    Contender,
    Measurement,
    Pairing,
    SectionSpec,
    Workload,
    peer,
    slowdown_goal,
    speedup_goal,
)
from applenbv.bench.scans import PointScan

IntArray = npt.NDArray[np.int64]

_BITS = 21
_OFFSET = 1 << (_BITS - 1)

#: Parity goal (issue 14 section 2): >= 10x wall, >= 5x CPU, >= 99 % occupied and free IoU.
PARITY_GOAL = speedup_goal(
    10.0, min_cpu=5.0, at_least={"iou_occupied_pct": 99.0, "iou_free_pct": 99.0}
)
#: Labelled integration within 15 % of the unlabelled one, with the same occupancy.
LABELLED_GOAL = slowdown_goal(1.15, at_least={"iou_occupied_pct": 100.0, "iou_free_pct": 100.0})

OURS_EXACT = "VoxelMap per_point"
OURS_FAST = "VoxelMap grouped"
OURS_FAST_SAME = "VoxelMap per_voxel"
OURS_LABELLED = "VoxelMap grouped, labelled"
OCTOMAP_EXACT = "OctoMap discretize=False"
OCTOMAP_FAST = "OctoMap discretize=True"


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


@dataclass(frozen=True)
class MapJob:
    """What one integration workload inserts.

    Attributes
    ----------
    scans : sequence of PointScan
        Inserted in order into one fresh map.
    voxel_size_m : float
        Map resolution (m).
    max_range_m : float or None
        Maximum ray length (m); None for unlimited.
    """

    scans: Sequence[PointScan]
    voxel_size_m: float
    max_range_m: float | None


def insert_voxel_map(job: MapJob, rays: str = "grouped", *, labelled: bool = False) -> Any:
    """A new :class:`applenbv.VoxelMap` with the job's scans inserted (``rays``, labels)."""
    vm = _core.VoxelMap(job.voxel_size_m)
    for scan in job.scans:
        vm.insert_scan(
            scan.points_in_world,
            scan.sensor_origin_in_world,
            labels=scan.labels if labelled else None,
            max_range_m=job.max_range_m,
            rays=rays,
        )
    return vm


def insert_octomap(job: MapJob, octomap: ModuleType, *, discretize: bool = False) -> Any:
    """A new ``octomap.OcTree`` with the job's scans inserted by ``insertPointCloud``."""
    tree = octomap.OcTree(job.voxel_size_m)
    for scan in job.scans:
        tree.insertPointCloud(
            scan.points_in_world,
            scan.sensor_origin_in_world,
            maxrange=-1.0 if job.max_range_m is None else job.max_range_m,
            discretize=discretize,
        )
    return tree


def score_map(workload: Workload, output: Any) -> dict[str, object]:
    """Known voxels and bytes per known voxel of either map (private: the packed key sets)."""
    job: MapJob = workload.data
    if isinstance(output, _core.VoxelMap):
        occ, free = pack_keys(output.occupied_keys()), pack_keys(output.free_keys())
        memory = int(output.memory_bytes)
        n_nodes = None
    else:
        occ, free = octomap_key_sets(output, job.voxel_size_m)
        memory = int(output.memoryUsage())
        n_nodes = int(output.size())
    known = len(occ) + len(free)
    return {
        "n_known": known,
        "n_occupied": len(occ),
        "memory_bytes": memory,
        "bytes_per_voxel": memory / max(known, 1),
        "n_tree_nodes": n_nodes,
        "_occ": occ,
        "_free": free,
    }


def _sets(m: Measurement) -> tuple[IntArray, IntArray]:
    occ, free = m.score["_occ"], m.score["_free"]
    assert isinstance(occ, np.ndarray)
    assert isinstance(free, np.ndarray)
    return occ, free


def agree_maps(
    _workload: Workload,
    ours: Measurement,
    other: Measurement,
    measured: Mapping[str, Measurement],
) -> dict[str, object]:
    """Occupied and free IoU (%) of the two maps' voxel sets.

    Against OctoMap's fast mode, also each side's free IoU against OctoMap's exact map (how far
    each fast rule moves the free space from the exact one), when the exact map was measured.
    """
    (occ_a, free_a), (occ_b, free_b) = _sets(ours), _sets(other)
    out: dict[str, object] = {
        "iou_occupied_pct": 100.0 * iou(occ_a, occ_b),
        "iou_free_pct": 100.0 * iou(free_a, free_b),
    }
    if other.contender.name == OCTOMAP_FAST and OCTOMAP_EXACT in measured:
        _, exact_free = _sets(measured[OCTOMAP_EXACT])
        out["iou_free_ours_vs_exact_pct"] = 100.0 * iou(free_a, exact_free)
        out["iou_free_peer_vs_exact_pct"] = 100.0 * iou(free_b, exact_free)
    return out


def integration_section(
    cfg: BenchConfig, scan_sets: Sequence[tuple[str, Sequence[PointScan], float | None]]
) -> SectionSpec:
    """The integration section over ``scan_sets`` at every configured resolution.

    Parameters
    ----------
    cfg : BenchConfig
        Resolutions.
    scan_sets : sequence of (name, scans, max_range_m)
        The scan sequences (inserted in order into one map) and their maximum range.

    Returns
    -------
    SectionSpec
        Contenders ours exact / fast / fast per voxel / fast labelled and OctoMap exact / fast;
        pairings exact, fast, fast-same, mixed (extra) and labelled.
    """
    workloads = []
    for name, scans, max_range in scan_sets:
        n_points = sum(len(s.points_in_world) for s in scans)
        for res in cfg.resolutions_m:
            workloads.append(
                Workload(
                    f"{name} @ {res * 1000:g} mm",
                    MapJob(tuple(scans), res, max_range),
                    {
                        "scans": name,
                        "n_scans": len(scans),
                        "n_points": n_points,
                        "voxel_mm": res * 1000.0,
                        "max_range_m": max_range,
                    },
                )
            )
    contenders = [
        Contender(OURS_EXACT, lambda job: insert_voxel_map(job, "per_point")),
        Contender(OURS_FAST, lambda job: insert_voxel_map(job, "grouped")),
        Contender(OURS_FAST_SAME, lambda job: insert_voxel_map(job, "per_voxel")),
        Contender(OURS_LABELLED, lambda job: insert_voxel_map(job, "grouped", labelled=True)),
        peer(
            OCTOMAP_EXACT,
            lambda job, octomap: insert_octomap(job, octomap, discretize=False),
            needs=("octomap",),
        ),
        peer(
            OCTOMAP_FAST,
            lambda job, octomap: insert_octomap(job, octomap, discretize=True),
            needs=("octomap",),
        ),
    ]
    pairings = [
        Pairing(OURS_EXACT, OCTOMAP_EXACT, "exact", PARITY_GOAL),
        Pairing(OURS_FAST, OCTOMAP_FAST, "fast", PARITY_GOAL),
        Pairing(
            OURS_FAST_SAME,
            OCTOMAP_FAST,
            "fast-same (ours per_voxel: OctoMap's discretize rule)",
            PARITY_GOAL,
        ),
        Pairing(
            OURS_FAST, OCTOMAP_EXACT, "mixed (extra, not a parity: ours fast vs OctoMap exact)"
        ),
        Pairing(
            OURS_LABELLED, OURS_FAST, "labelled vs unlabelled (both ours, fast)", LABELLED_GOAL
        ),
    ]
    return SectionSpec(
        key="integration",
        title="Map integration: VoxelMap.insert_scan vs OctoMap insertPointCloud, mode for mode",
        workloads=workloads,
        contenders=contenders,
        pairings=pairings,
        score=score_map,
        agree=agree_maps,
        keep_outputs=False,
        workload_columns=[("points", "n_points"), ("voxel mm", "voxel_mm")],
        score_columns=[("B/known voxel", "bytes_per_voxel")],
        agree_columns=[
            ("occ IoU %", "iou_occupied_pct"),
            ("free IoU %", "iou_free_pct"),
            ("ours free IoU vs exact %", "iou_free_ours_vs_exact_pct"),
            ("peer free IoU vs exact %", "iou_free_peer_vs_exact_pct"),
        ],
        notes=[
            "exact = ours rays='per_point' vs OctoMap insertPointCloud(discretize=False); "
            "fast = ours rays='grouped' vs discretize=True; fast-same = ours rays='per_voxel' "
            "(one ray per endpoint voxel, to its centre: OctoMap's discretize rule) vs "
            "discretize=True; mixed is an extra row, not a parity.",
            "speed-up = peer median / ours (wall); CPU x = the same for process CPU time "
            "(ours uses every core, OctoMap one).",
            "B/known voxel: ours VoxelMap.memory_bytes / known voxels; OctoMap memoryUsage() / "
            "known voxels at the map's resolution (pruned leaves expanded).",
            "fast rows: 'free IoU vs exact' is each side's fast free set against OctoMap's exact "
            "map (how far each fast rule moves the free space from the one-ray-per-point rule).",
        ],
    )
