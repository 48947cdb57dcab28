"""Gain selection: the core's ``NbvPlanner("gain")`` against the numpy ``nbv-gain`` scorer.

The workload mirrors the ``gain`` rows of the criterion bench
``crates/nbv_core/benches/selection.rs``: a 1 cm labelled map of the seed scene with leaves (the
five seed apples, 40 leaf discs around them and a backdrop at x = 1.1 m), scanned analytically
(320 x 240 pixels, 62.4 deg, 1 m range) from the start pose and from the views of two front bins,
apple hits labelled ``LABEL_APPLE`` and the rest ``LABEL_OTHER``. The seed apples serve as the
fitted spheres (the section times the selection, not the fit).

* ours: one ``next_view`` of a fresh ``NbvPlanner("gain")`` with every family -- candidate
  generation (bin views, region-of-interest samples, frontier views: every family, as the core's
  ``CandidateSettings::every_family``; the planner's default, the bin views alone, gives too few
  for the target's candidate count), the gain grid and the ray casting through the
  map, in Rust on every core -- with the default 32 x 24 rays and with 16 x 12 (the same
  candidates: the rays do not change the random draws);
* the peer: :func:`applenbv.bench.numpy_gain.select`, the scorer of the numpy ``nbv-gain``
  planner (unobserved fitted-sphere surface samples each view would see), single-threaded, on
  the same cloud, spheres and candidate poses (the ones ours generated, at least
  :data:`MIN_CANDIDATES`).

The two score different models of the gain (rays through the map against sphere samples), so
their choices need not agree; the rows give each one's choice and the rank correlation of the two
scores over the candidates. Goals (issue 11 section 4): ours >= 10x the peer and <= 10 ms.

``applenbv bench`` runs this as its ``gain`` section; on its own::

    python -m applenbv.bench.gain_select [--repeats 15] [--out docs/results/gain_selection.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from applenbv import _core
from applenbv.bench import numpy_gain
from applenbv.bench.config import BenchConfig
from applenbv.bench.harness import (
    Contender,
    Measurement,
    Pairing,
    SectionSpec,
    Workload,
    peer,
    run_section,
    speedup_goal,
)
from applenbv.bench.machine import machine_info
from applenbv.bench.report import print_section

FloatArray = npt.NDArray[np.float64]
LabelArray = npt.NDArray[np.uint8]

SEED_RADIUS_M = 0.0487
SEED_APPLES = np.array(
    [
        (0.800, -0.0749, 0.615),
        (0.747, 0.111, 0.674),
        (0.829, -0.200, 0.724),
        (0.832, 0.069, 0.516),
        (0.874, -0.192, 0.516),
    ]
)
START_POSITION = np.array([0.3, 0.0, 0.75])
SHOULDER = np.array([0.0, 0.0, _core.UR5E_SHOULDER_HEIGHT_M])
#: Targets of the section (issue 11 section 4).
TARGET_MEDIAN_MS = 10.0
TARGET_RATIO = 10.0
MIN_CANDIDATES = 200
#: The candidate families of the section, every one (the core's
#: ``CandidateSettings::every_family``): region-of-interest views per fitted apple and frontier
#: views besides the bin views.
ROI_VIEWS_PER_APPLE = 32
FRONTIER_VIEWS = 24
#: Ray grids of ours, the default first.
RAY_GRIDS: tuple[tuple[int, int], ...] = ((32, 24), (16, 12))
PEER = "numpy nbv-gain scorer"


@dataclass(frozen=True)
class BenchSphere:
    """A fitted sphere as the planner takes it (centre, radius, no inliers)."""

    center: FloatArray
    radius: float
    inlier_indices: npt.NDArray[np.int64]


def _leaves(seed: int = 3, n: int = 40) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Leaf discs around the apples: centres (n, 3), unit normals (n, 3), radii (n,)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([0.65, -0.32, 0.42]), np.array([1.0, 0.22, 0.82])
    centers = lo + rng.random((n, 3)) * (hi - lo)
    normals = rng.uniform(-1.0, 1.0, (n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return centers, normals, rng.uniform(0.02, 0.04, n)


def scan(
    position: FloatArray, target: FloatArray, *, width: int = 320, height: int = 240
) -> tuple[FloatArray, LabelArray]:
    """Points (N, 3) of an analytic depth scan of the leafy seed scene (hits within 1 m) and
    their labels (apple hits ``LABEL_APPLE``, leaves and backdrop ``LABEL_OTHER``)."""
    rotation = _core.look_at(position, target)
    f = (width / 2) / math.tan(math.radians(62.4) / 2)
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = np.stack([(u - width / 2) / f, (v - height / 2) / f, np.ones_like(u)], axis=-1)
    d = d.reshape(-1, 3)
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)) @ rotation.T
    t = np.full(len(d), np.inf)
    apple = np.zeros(len(d), dtype=bool)
    for c in SEED_APPLES:
        oc = position - c
        b = d @ oc
        disc = b * b - (oc @ oc - SEED_RADIUS_M**2)
        hit = -b - np.sqrt(np.maximum(disc, 0.0))
        closer = (disc > 0) & (hit > 0) & (hit < t)
        t = np.where(closer, hit, t)
        apple |= closer
    centers, normals, radii = _leaves()
    for c, n, r in zip(centers, normals, radii, strict=True):
        den = d @ n
        safe = np.where(np.abs(den) > 1e-9, den, 1.0)
        hit = np.where(np.abs(den) > 1e-9, ((c - position) @ n) / safe, np.inf)
        inside = np.linalg.norm(position + d * hit[:, None] - c, axis=1) <= r
        closer = (hit > 0) & inside & (hit < t)
        t = np.where(closer, hit, t)
        apple &= ~closer
    safe_x = np.where(d[:, 0] > 1e-9, d[:, 0], 1.0)
    wall = np.where(d[:, 0] > 1e-9, (1.1 - position[0]) / safe_x, np.inf)
    apple &= ~(wall < t)
    t = np.minimum(t, wall)
    keep = np.isfinite(t) & (t <= 1.0)
    points: FloatArray = position + d[keep] * t[keep, None]
    labels = np.where(apple[keep], _core.LABEL_APPLE, _core.LABEL_OTHER).astype(np.uint8)
    return points, labels


def leafy_map() -> _core.VoxelMap:
    """The 1 cm labelled map after the three scans (module docs)."""
    vmap = _core.VoxelMap(0.01)
    poses = [(START_POSITION, START_POSITION + np.array([1.0, 0.0, 0.0]))]
    for apple, b in ((0, 7), (3, 9)):
        view = _core.view_for_bin(
            SEED_APPLES[apple], b, toward_in_world=np.zeros(3), shoulder_in_world=SHOULDER
        )
        poses.append((view.position, view.target))
    for position, target in poses:
        points, labels = scan(position, target)
        vmap.insert_scan(points, position, labels=labels, max_range_m=1.0)
    return vmap


@dataclass(frozen=True)
class GainJob:
    """The map, its cloud, the spheres and the candidate poses both sides score."""

    voxel_map: Any
    cloud: FloatArray
    spheres: tuple[BenchSphere, ...]
    positions: tuple[FloatArray, ...]
    rotations: tuple[FloatArray, ...]
    kinds: tuple[str, ...]


@dataclass(frozen=True)
class GainChoice:
    """Every candidate's gain, the chosen candidate, and (ours) the time inside the core."""

    gains: FloatArray
    chosen: int
    core_ms: float = math.nan
    stages_ms: Mapping[str, float] | None = None


def _every_family(seed: int, rays: tuple[int, int] = (32, 24)) -> _core.NbvPlanner:
    """A fresh ``NbvPlanner("gain")`` with every candidate family (module docstring)."""
    return _core.NbvPlanner(
        "gain",
        seed=seed,
        rays=rays,
        roi_views_per_apple=ROI_VIEWS_PER_APPLE,
        frontier_views=FRONTIER_VIEWS,
    )


def _ours(job: GainJob, rays: tuple[int, int], seed: int) -> GainChoice:
    planner = _every_family(seed, rays)
    planner.next_view(job.voxel_map, job.cloud, list(job.spheres))
    gains = np.asarray(planner.last_candidates.gains, dtype=np.float64)
    chosen = int(np.nanargmax(gains)) if np.isfinite(gains).any() else -1
    stages = planner.last_gain_stages_ms
    return GainChoice(gains, chosen, float(planner.last_selection_ms), stages)


def _peer(job: GainJob) -> GainChoice:
    centers = np.array([s.center for s in job.spheres])
    radii = np.array([s.radius for s in job.spheres])
    best, gains = numpy_gain.select(job.cloud, centers, radii, job.positions, job.rotations)
    return GainChoice(np.asarray(gains, dtype=np.float64), best)


def _score(workload: Workload, choice: Any) -> dict[str, object]:
    job: GainJob = workload.data
    kind = job.kinds[choice.chosen] if 0 <= choice.chosen < len(job.kinds) else "none"
    out: dict[str, object] = {"chosen": f"#{choice.chosen} ({kind})"}
    if math.isfinite(choice.core_ms):
        out["core_ms"] = choice.core_ms
    for stage, ms in (choice.stages_ms or {}).items():
        out[f"core_{stage}"] = float(ms)
    return out


def _ranks(x: FloatArray) -> FloatArray:
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x), dtype=np.float64)
    ranks[order] = np.arange(len(x), dtype=np.float64)
    return ranks


def _agree(
    _workload: Workload,
    ours: Measurement,
    other: Measurement,
    _measured: Mapping[str, Measurement],
) -> dict[str, object]:
    """Same chosen candidate, and Spearman's rank correlation of the two gains."""
    a, b = ours.output.gains, other.output.gains
    ok = np.isfinite(a) & np.isfinite(b)
    rho = math.nan
    if ok.sum() >= 3 and np.ptp(a[ok]) > 0 and np.ptp(b[ok]) > 0:
        rho = float(np.corrcoef(_ranks(a[ok]), _ranks(b[ok]))[0, 1])
    return {"same_choice": ours.output.chosen == other.output.chosen, "spearman": rho}


def gain_section(seed: int = 0) -> SectionSpec:
    """The gain section (module docstring)."""
    vmap = leafy_map()
    cloud = np.ascontiguousarray(vmap.occupied_point_means())
    spheres = tuple(BenchSphere(c, SEED_RADIUS_M, np.zeros(0, np.int64)) for c in SEED_APPLES)
    probe = _every_family(seed)
    probe.next_view(vmap, cloud, list(spheres))
    candidates = probe.last_candidates
    if len(candidates) < MIN_CANDIDATES:
        raise RuntimeError(
            f"the gain section needs at least {MIN_CANDIDATES} candidates, got {len(candidates)}"
        )
    job = GainJob(
        vmap,
        cloud,
        spheres,
        tuple(np.asarray(p, dtype=np.float64) for p in candidates.positions),
        tuple(np.asarray(v.world_from_camera, dtype=np.float64) for v in candidates.views),
        tuple(candidates.kinds),
    )
    kinds, counts = np.unique(np.array(job.kinds), return_counts=True)
    by_kind = ", ".join(f"{n} {k}" for k, n in zip(kinds, counts, strict=True))
    workload = Workload(
        f"leafy seed map, 1 cm, {len(job.kinds)} candidates",
        job,
        {"n_candidates": len(job.kinds), "n_voxels": int(vmap.n_voxels)},
    )
    contenders = [
        Contender(f"NbvPlanner('gain') {w}x{h} rays", lambda j, r=(w, h): _ours(j, r, seed))
        for w, h in RAY_GRIDS
    ]
    contenders.append(peer(PEER, _peer))
    goal = speedup_goal(
        TARGET_RATIO,
        at_most={"ours_ms": TARGET_MEDIAN_MS},
        text=f">= {TARGET_RATIO:g}x the numpy scorer, ours <= {TARGET_MEDIAN_MS:g} ms",
    )
    pairings = [Pairing(contenders[0].name, PEER, "default rays", goal)]
    pairings += [Pairing(c.name, PEER, f"{c.name.split()[-2]} rays") for c in contenders[1:-1]]
    return SectionSpec(
        key="gain",
        title="Gain selection: NbvPlanner('gain') vs the numpy nbv-gain scorer, same candidates",
        workloads=[workload],
        contenders=contenders,
        pairings=pairings,
        score=_score,
        agree=_agree,
        workload_columns=[("candidates", "n_candidates")],
        score_columns=[
            ("choice", "chosen"),
            ("core ms", "core_ms"),
            ("grid ms", "core_grid_ms"),
            ("scoring ms", "core_score_ms"),
        ],
        agree_columns=[("same choice", "same_choice"), ("rank corr", "spearman")],
        notes=[
            f"candidates: {by_kind}; ours generates them, the peer scores the same poses.",
            "ours ms is the Python call (candidate generation, gain grid, ray casting); core ms "
            "is NbvPlanner.last_selection_ms (inside Rust), of which grid ms builds the gain "
            "grid and scoring ms casts the rays (last_gain_stages_ms). The two gains are "
            "different models (rays through the map vs fitted-sphere samples): rank corr is "
            "Spearman's over the candidates.",
        ],
    )


def main(argv: list[str] | None = None) -> int:
    """Run the section alone, print it and write it as JSON."""
    parser = argparse.ArgumentParser(
        prog="python -m applenbv.bench.gain_select", description=(__doc__ or "").splitlines()[0]
    )
    parser.add_argument("--repeats", type=int, default=15, help="timed runs of ours (default 15)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("docs/results/gain_selection.json"),
        help="where to write the result (default docs/results/gain_selection.json)",
    )
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    cfg = replace(BenchConfig(), repeats=args.repeats, peer_repeats=max(3, args.repeats // 3))
    section = run_section(gain_section(cfg.seed), cfg, print)
    print_section(section, print)
    result = {
        "command": "python -m applenbv.bench.gain_select"
        + (f" --repeats {args.repeats}" if args.repeats != 15 else ""),
        "machine": machine_info(),
        "section": section.to_json(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(args.out.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
