"""How much of the control's coverage a few views can reach at best: the best k of its own views.

``control voxel recall`` measures an episode against the control, an exhaustive scan of about a
hundred views (:mod:`applenbv.control`). This module asks what the best ``k`` of *those* views,
together with the start scan every episode begins with, would reach: a ceiling for planners that
choose views of the same kind (bin views of the apples, views on shells around them), found with
the truth, so that a coverage target can be read against what the scene allows::

    python -m applenbv.experiment.ceiling --scenes suite:orchard --moves 3,6 \\
        --json ceiling.json [--workers 2]

This is a diagnosis (it runs the control, which plans on the truth), not part of any estimate.

What a set of views covers
    Each scan of the control episode is reduced to the keys (``floor(p / voxel_size_m)``, the
    map's rule) of its points of the apple class: the voxels it hit on apples. A set of views
    covers a control voxel of an apple when one of its scans hit it, and its coverage is the
    metric's: the mean over the observable apples (control surface coverage at least
    :data:`~applenbv.metrics.OBSERVABLE_MIN_SURFACE`, with control voxels) of the fraction of the
    apple's control voxels covered. This is optimistic against an episode making the same views:
    an apple-class voxel of its map was hit by an apple point of one of them, while a hit may
    still lose its voxel to the free space of other rays or to the class vote. The start scan is
    always in the set; the union of every control view covers every control voxel (reported as
    ``all_views``, a check of the rule).

The best k views
    The coverage of a union is a weighted set cover: monotone and submodular. Where the subsets
    of ``k`` views number at most ``exact_max_subsets`` (two million; 3 of 120 views are 280 000)
    every one is scored and the best is exact (ties to the first in index order). Otherwise the
    greedy choice (each step the view that adds most) gives the lower end, and the upper end is
    the smallest, over the greedy steps' sets ``S``, of ``f(S)`` plus the ``k`` largest single
    gains over ``S``: no ``k`` views can add more than their single gains add up to, so the best
    lies in between.

Reading it
    The ceiling is for views like the control's, planned on the true world (reachable by the arm
    with the truth known, no unseen-canopy rule): a planner on what it perceived reaches no more
    of them, though a view that is not among them could see more than any that is.
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from applenbv._core import LABEL_APPLE
from applenbv.control import reference_from_result, run_control
from applenbv.experiment.diagnosis import run_in_order, write_document
from applenbv.experiment.spec import parse_scenes
from applenbv.geometry import IntArray
from applenbv.metrics import OBSERVABLE_MIN_SURFACE
from applenbv.pipeline import Estimator
from applenbv.planners.control import ControlConfig
from applenbv.protocols import ScanLike
from applenbv.records import ViewRecord
from applenbv.world.specs import resolve_scene

__all__ = [
    "DEFAULT_EXACT_MAX_SUBSETS",
    "SceneCeiling",
    "ViewChoice",
    "best_views",
    "hit_keys",
    "main",
    "scene_ceiling",
    "view_kind",
]

#: Subsets of ``k`` views scored one by one at most; beyond, the greedy bracket (module docs).
DEFAULT_EXACT_MAX_SUBSETS = 2_000_000


def hit_keys(scan: ScanLike, voxel_size_m: float) -> IntArray:
    """The distinct ``(M, 3)`` voxel keys (``floor(p / voxel_size_m)``) of ``scan``'s points of
    the apple class, sorted."""
    if not voxel_size_m > 0.0:
        raise ValueError(f"voxel_size_m must be positive, got {voxel_size_m}")
    points = np.asarray(scan.points_in_world, dtype=np.float64).reshape(-1, 3)
    apple = np.asarray(scan.labels) == LABEL_APPLE
    keys = np.floor(points[apple] / voxel_size_m).astype(np.int64)
    return np.unique(keys, axis=0).reshape(-1, 3)


@dataclass(frozen=True)
class ViewChoice:
    """The best ``moves`` views found (besides the start scan) and the coverage they reach.

    Attributes
    ----------
    moves : int
        Views chosen besides the start scan.
    coverage : float
        Coverage of the chosen views with the start scan (the lower end of the best).
    upper : float
        No ``moves`` views reach more (equal to ``coverage`` when ``exact``).
    exact : bool
        Whether every subset was scored.
    views : tuple of int
        Indices of the chosen views among the candidates (0 is the first view after the start).
    """

    moves: int
    coverage: float
    upper: float
    exact: bool
    views: tuple[int, ...]


def _check_matrix(covered: NDArray[np.bool_], weights: NDArray[np.float64]) -> None:
    if covered.ndim != 2 or covered.shape[0] < 1:
        raise ValueError(f"covered must have shape (1 + V, K), got {covered.shape}")
    if weights.shape != (covered.shape[1],):
        raise ValueError(f"weights must have shape ({covered.shape[1]},), got {weights.shape}")
    if not np.all(np.isfinite(weights)) or np.any(weights < 0.0):
        raise ValueError("weights must be finite and non-negative")


def best_views(
    covered: NDArray[np.bool_],
    weights: NDArray[np.float64],
    moves: int,
    *,
    exact_max_subsets: int = DEFAULT_EXACT_MAX_SUBSETS,
) -> ViewChoice:
    """The best ``moves`` candidate views to add to the start view (module docs).

    Parameters
    ----------
    covered : numpy.ndarray
        ``(1 + V, K)`` bool: which of the ``K`` weighted items each view covers; row 0 is the
        start view (always taken), rows ``1..V`` the candidates.
    weights : numpy.ndarray
        ``(K,)`` non-negative weight of each item; a set's value is the weight it covers.
    moves : int
        Candidates to choose (at least 0; more than ``V`` takes them all).
    exact_max_subsets : int
        Score every subset when there are at most this many, else bracket the best (greedy).

    Returns
    -------
    ViewChoice
        The chosen candidates (indices into rows ``1..V`` minus one) and the value bracket.
    """
    covered = np.asarray(covered, dtype=bool)
    weights = np.asarray(weights, dtype=np.float64)
    _check_matrix(covered, weights)
    if isinstance(moves, bool) or moves < 0:
        raise ValueError(f"moves must be a non-negative int, got {moves!r}")
    start = covered[0]
    candidates = covered[1:]
    n = len(candidates)

    def value(union: NDArray[np.bool_]) -> float:
        return float(weights @ union)

    if moves >= n:
        union = start | candidates.any(axis=0)
        return ViewChoice(moves, value(union), value(union), True, tuple(range(n)))
    if moves == 0:
        return ViewChoice(0, value(start), value(start), True, ())
    if math.comb(n, moves) <= exact_max_subsets:
        best = -1.0
        best_views_found: tuple[int, ...] = ()
        as_float = candidates.astype(np.float64)
        for prefix in itertools.combinations(range(n), moves - 1):
            union = start | candidates[list(prefix)].any(axis=0)
            first = prefix[-1] + 1 if prefix else 0
            if first >= n:
                continue
            scores = np.maximum(union.astype(np.float64)[None, :], as_float[first:]) @ weights
            i = int(np.argmax(scores))
            if scores[i] > best:
                best, best_views_found = float(scores[i]), (*prefix, first + i)
        return ViewChoice(moves, best, best, True, best_views_found)
    union = start.copy()
    chosen: list[int] = []
    upper = value(start | candidates.any(axis=0))
    as_float = candidates.astype(np.float64)
    for _ in range(moves + 1):
        here = value(union)
        gains = np.maximum(union.astype(np.float64)[None, :], as_float) @ weights - here
        upper = min(upper, here + float(np.sort(gains)[-moves:].sum()))
        if len(chosen) == moves:
            break
        pick = int(np.argmax(gains))
        chosen.append(pick)
        union |= candidates[pick]
    coverage = value(union)
    return ViewChoice(moves, coverage, max(upper, coverage), False, tuple(chosen))


@dataclass(frozen=True)
class SceneCeiling:
    """The ceiling of one scene.

    Attributes
    ----------
    scene : str
        The scene spec.
    control_views : int
        Scans of the control, the start scan included.
    apples : int
        True apples.
    counted_apples : int
        Observable apples with control voxels (the coverage's mean runs over them).
    start_view : float
        Coverage of the start scan alone.
    all_views : float
        Coverage of every control scan (1.0 when the hit rule covers the control's map).
    choices : tuple of ViewChoice
        The best views for each number of moves asked for.
    chosen_positions_m : tuple of tuple of tuple of float
        Camera positions (world, m) of each choice's views, in the order of ``choices``.
    chosen_kinds : tuple of tuple of str
        What each chosen view is in the control's list (:func:`view_kind`), in the same order.
    """

    scene: str
    control_views: int
    apples: int
    counted_apples: int
    start_view: float
    all_views: float
    choices: tuple[ViewChoice, ...]
    chosen_positions_m: tuple[tuple[tuple[float, float, float], ...], ...]
    chosen_kinds: tuple[tuple[str, ...], ...]


def view_kind(record: ViewRecord) -> str:
    """What a control view is: ``"bin B of apple A"`` (a front bin view of true apple ``A``, as
    ``nbv`` builds it), ``"shell"`` (a view on a shell around the apples, aimed at their mean
    centroid) or ``"plane"`` (the start orientation, moved in the start pose's vertical plane);
    ``"start"`` for the start scan."""
    if record.kind == "start":
        return "start"
    if record.bin is not None:
        return f"bin {record.bin} of apple {record.apple}"
    return "shell" if record.camera_target is not None else "plane"


def _encode(keys: IntArray) -> NDArray[np.int64]:
    """One int64 per key (21 bits an axis; map keys are far inside that)."""
    shifted = np.asarray(keys, dtype=np.int64).reshape(-1, 3) + (1 << 20)
    return (shifted[:, 0] << 42) | (shifted[:, 1] << 21) | shifted[:, 2]


def scene_ceiling(
    spec: str,
    moves: Sequence[int],
    *,
    voxel_size_m: float = 0.01,
    config: ControlConfig | None = None,
    exact_max_subsets: int = DEFAULT_EXACT_MAX_SUBSETS,
) -> SceneCeiling:
    """Run the control of ``spec`` and find the best views for each number of ``moves``."""
    scene = resolve_scene(spec)
    scans: list[tuple[IntArray, tuple[float, float, float], str]] = []

    def observe(record: ViewRecord, scan: ScanLike | None, estimator: Estimator) -> None:
        if scan is not None:
            origin = np.asarray(scan.sensor_origin_in_world, dtype=np.float64).reshape(3)
            position = (origin[0], origin[1], origin[2])
            scans.append((hit_keys(scan, voxel_size_m), position, view_kind(record)))

    result = run_control(scene, voxel_size_m=voxel_size_m, config=config, observer=observe)
    reference = reference_from_result(result, "ceiling")
    surface = reference.surface_coverage(result.ground_truth)
    counted = [
        i
        for i, keys in enumerate(reference.apple_keys)
        if len(keys) and surface[i] >= OBSERVABLE_MIN_SURFACE
    ]
    items = [_encode(reference.apple_keys[i]) for i in counted]
    weights = np.concatenate(
        [np.full(len(k), 1.0 / (len(k) * len(counted))) for k in items] or [np.zeros(0)]
    )
    reference_items = np.concatenate(items or [np.zeros(0, dtype=np.int64)])
    covered = np.stack([np.isin(reference_items, _encode(keys)) for keys, _, _ in scans])
    choices = tuple(
        best_views(covered, weights, int(k), exact_max_subsets=exact_max_subsets) for k in moves
    )

    def rounded(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (round(float(p[0]), 4), round(float(p[1]), 4), round(float(p[2]), 4))

    positions = tuple(tuple(rounded(scans[1 + v][1]) for v in c.views) for c in choices)
    return SceneCeiling(
        scene=spec,
        control_views=len(scans),
        apples=len(reference.apple_keys),
        counted_apples=len(counted),
        start_view=float(weights @ covered[0]),
        all_views=float(weights @ covered.any(axis=0)),
        choices=choices,
        chosen_positions_m=positions,
        chosen_kinds=tuple(tuple(scans[1 + v][2] for v in c.views) for c in choices),
    )


def _task(task: tuple[int, str, tuple[int, ...], float]) -> SceneCeiling:
    """One task of :func:`main`: ``(index, scene, moves, voxel_size_m)``."""
    _, scene, moves, voxel_size_m = task
    return scene_ceiling(scene, moves, voxel_size_m=voxel_size_m)


def _progress(task: tuple[int, str, tuple[int, ...], float], result: SceneCeiling) -> str:
    best = ", ".join(f"{c.moves}: {c.coverage:.3f}" for c in result.choices)
    return f"{task[1]}: {result.control_views} views, start {result.start_view:.3f}, best {best}"


def ceiling_summary(scenes: Sequence[SceneCeiling]) -> dict[str, object]:
    """Means over the scenes of the start view's, each choice's and every view's coverage, and
    how many of each choice's views are bin, shell and plane views (:func:`view_kind`)."""
    summary: dict[str, object] = {
        "scenes": len(scenes),
        "start_view_mean": float(np.mean([s.start_view for s in scenes])),
        "all_views_mean": float(np.mean([s.all_views for s in scenes])),
    }
    if scenes:
        for j, choice in enumerate(scenes[0].choices):
            best = [s.choices[j].coverage for s in scenes]
            upper = [s.choices[j].upper for s in scenes]
            summary[f"best_{choice.moves}_moves"] = {
                "mean": float(np.mean(best)),
                "upper_mean": float(np.mean(upper)),
                "min": float(np.min(best)),
                "max": float(np.max(best)),
                "exact_scenes": sum(s.choices[j].exact for s in scenes),
                "kinds": {
                    kind: sum(k.split(" ")[0] == kind for s in scenes for k in s.chosen_kinds[j])
                    for kind in ("bin", "shell", "plane")
                },
            }
    return summary


def _moves(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated ints, got {text!r}") from None
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"every number of moves must be >= 1, got {text!r}")
    return values


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docs)."""
    parser = argparse.ArgumentParser(
        prog="python -m applenbv.experiment.ceiling",
        description="Run the control of each scene and find the best few of its views: the "
        "control voxel recall that views of that kind can reach at best.",
    )
    parser.add_argument("--scenes", required=True, help="scene list, as applenbv experiment's")
    parser.add_argument(
        "--moves", type=_moves, default=(3, 6), help="numbers of moves, e.g. 3,6 (default)"
    )
    parser.add_argument("--voxel-size-m", type=float, default=0.01)
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="scenes at once in local processes (default 1); the report is the same for any",
    )
    parser.add_argument("--json", type=Path, required=True, help="output file")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    if not args.voxel_size_m > 0.0:
        parser.error(f"--voxel-size-m must be positive, got {args.voxel_size_m}")
    try:
        scenes = parse_scenes(args.scenes)
    except ValueError as exc:
        parser.error(str(exc))
    tasks = [(i, s, args.moves, args.voxel_size_m) for i, s in enumerate(scenes)]
    ordered = run_in_order(
        _task, tasks, workers=args.workers, failed="the control of", progress=_progress
    )
    write_document(
        args.json,
        module="applenbv.experiment.ceiling",
        argv=argv,
        what="The control voxel recall that the best few of the control's own views reach "
        "with the start scan (applenbv.experiment.ceiling; a ceiling found with the truth).",
        summary=ceiling_summary(ordered),
        items=("scenes", [asdict(s) for s in ordered]),
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
