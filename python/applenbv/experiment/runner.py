"""One run of a sweep: one episode, the metrics after every move, the rows of its trials.

What one run does (:func:`execute_run`, executed in a worker)
    Build the scene (``generate_scene(N, leaf_density=d)`` for ``generated:N``), fetch its control
    reference (cached; computed in a first phase of the sweep, one task per scene, see
    :mod:`~applenbv.experiment.sweep`), then run one episode with ``max(views)`` moves. An
    observer of the episode keeps, after every reached view, the estimates and a snapshot of the
    map's occupied voxels. The state after ``k`` reached moves is exactly what an episode limited
    to ``k`` moves ends with (same scans, same map, same fit with the same seed), so the metrics of
    every prefix ``k = 0 .. max(views)`` come from one episode. The ``random`` planner's own move
    limit (:attr:`~applenbv.planners.RandomConfig.moves`) is raised to ``max(views)`` when that is
    larger than its default, so that it does not stop early.

The control reference of a scene depends on the scene and the voxel size only
(:func:`applenbv.control.control_reference` with the default
:class:`~applenbv.planners.ControlConfig`): one cached reference serves every planner, seed and
view count.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from applenbv.control import control_reference
from applenbv.episode import Episode, EpisodeConfig, EpisodeResult, with_camera_size
from applenbv.experiment.spec import RunSpec, is_generated, planner_config_for
from applenbv.experiment.tables import Row
from applenbv.metrics import (
    MEAN_FIELDS,
    ControlReference,
    EpisodeMetrics,
    MapSnapshot,
    evaluate_estimates,
)
from applenbv.pipeline import AppleEstimate, Estimator
from applenbv.protocols import ScanLike
from applenbv.records import STAGES, ViewRecord
from applenbv.truth import GroundTruth
from applenbv.world.generator import generate_scene
from applenbv.world.scene import Scene
from applenbv.world.specs import resolve_scene

__all__ = [
    "ControlTask",
    "PrefixRecorder",
    "RunOutcome",
    "build_scene",
    "error_rows",
    "error_text",
    "execute_control",
    "execute_run",
    "execute_task",
    "planner_config_for",
    "run_key_values",
]


def build_scene(
    scene: str, leaf_density: float, image_size: tuple[int, int] | None = None
) -> Scene:
    """The scene of a grid cell.

    Parameters
    ----------
    scene : str
        ``seed``, ``generated:N`` or a TOML path.
    leaf_density : float
        For ``generated:N``, the generator's ``leaf_density``; must be 0 for other scenes.
    image_size : tuple of int, optional
        ``(width, height)`` to render instead of the scene camera's size.

    Returns
    -------
    Scene
        The scene, its camera resized if asked.

    Raises
    ------
    ValueError
        If the spec is unknown or a non-generated scene is given a non-zero density.
    """
    if is_generated(scene):
        built = generate_scene(int(scene.removeprefix("generated:")), leaf_density=leaf_density)
    elif leaf_density != 0.0:
        raise ValueError(
            f"leaf_density {leaf_density:g} only applies to generated:N scenes, not {scene!r}"
        )
    else:
        built = resolve_scene(scene)
    if image_size is not None:
        built = with_camera_size(built, int(image_size[0]), int(image_size[1]))
    return built


@dataclass(frozen=True, eq=False)
class Prefix:
    """The estimate after some reached moves: what the metrics of that prefix need."""

    estimates: tuple[AppleEstimate, ...]
    snapshot: MapSnapshot


class PrefixRecorder:
    """An episode observer that keeps the estimate after every reached view.

    After the run, :attr:`prefixes` ``[k]`` is the state after ``k`` reached moves (``[0]``: the
    start scan).
    """

    def __init__(self) -> None:
        self.prefixes: list[Prefix] = []

    def __call__(self, record: ViewRecord, scan: ScanLike | None, estimator: Estimator) -> None:
        """Keep the estimate if the view was reached."""
        del scan
        if not record.reached:
            return
        self.prefixes.append(
            Prefix(
                estimates=tuple(estimator.estimates()),
                snapshot=MapSnapshot.of(estimator.voxel_map),
            )
        )


def _prefix_views(result: EpisodeResult, k: int) -> list[ViewRecord]:
    """The view records up to the ``k``-th reached move (all of them when it never happened)."""
    reached = 0
    for i, view in enumerate(result.views):
        if view.kind == "move" and view.reached:
            reached += 1
            if reached == k:
                return list(result.views[: i + 1])
    return list(result.views) if k > 0 else list(result.views[:1])


def _key_values(run: RunSpec, views: int) -> Row:
    return {
        "planner": run.planner,
        "views": views,
        "scene": run.scene,
        "leaf_density": run.leaf_density,
        "seed": run.seed,
    }


def run_key_values(run: RunSpec) -> Row:
    """The run-key columns of a run's rows."""
    return {
        "planner": run.planner,
        "scene": run.scene,
        "leaf_density": run.leaf_density,
        "seed": run.seed,
    }


def _trial_row(
    run: RunSpec,
    k: int,
    result: EpisodeResult,
    metrics: EpisodeMetrics,
    n_occupied: int,
    control: ControlReference | None,
) -> Row:
    views = _prefix_views(result, k)
    moves = [v for v in views if v.kind == "move"]
    n_moves = sum(1 for v in moves if v.reached)
    if n_moves >= k and (n_moves < result.n_moves or result.stop_reason == "max_views"):
        stop = "max_views"
    else:
        stop = result.stop_reason
    selections = [v.times.selection_ms for v in moves]
    row: Row = _key_values(run, k)
    row.update(
        status="ok",
        error="",
        scene_name=result.scene.name,
        max_views=run.max_views,
        n_moves=n_moves,
        n_requests=len(moves),
        n_unreachable=sum(1 for v in moves if not v.reached),
        collisions=sum(v.true_collisions for v in moves),
        stop_reason=stop,
        n_occupied=n_occupied,
        n_true=metrics.n_true,
        n_unobservable=metrics.n_unobservable,
        n_estimated=metrics.n_estimated,
        n_matched=metrics.n_matched,
        n_matched_observable=metrics.n_matched_observable,
        n_invented=len(metrics.invented),
        recall=metrics.recall,
        precision=metrics.precision,
        selection_ms_mean=float(np.mean(selections)) if selections else None,
        selection_ms_max=float(np.max(selections)) if selections else None,
        episode_wall_ms=result.wall_ms,
        control_views=None if control is None else control.n_views,
    )
    for name in MEAN_FIELDS:
        row[f"{name}_mean"] = metrics.means.get(f"{name}_mean")
    for stage in STAGES:
        row[f"{stage}_ms_total"] = float(sum(getattr(v.times, f"{stage}_ms") for v in views))
    return row


def _apple_rows(run: RunSpec, k: int, truth: GroundTruth, metrics: EpisodeMetrics) -> list[Row]:
    rows = []
    for apple, true in zip(metrics.apples, truth.apples, strict=True):
        row = _key_values(run, k)
        row.update(
            true_volume_m3=true.volume_m3,
            true_caliper_diameter_m=true.caliper_diameter_m,
            detected=int(apple.estimate_index is not None),
        )
        row.update(apple.to_json())
        rows.append(row)
    return rows


def _view_rows(run: RunSpec, result: EpisodeResult) -> list[Row]:
    rows = []
    for view in result.views:
        row = run_key_values(run)
        row.update(
            index=view.index,
            kind=view.kind,
            apple=view.apple,
            bin=view.bin,
            clamped=int(view.clamped),
            reached=int(view.reached),
            reason=view.reason,
            n_raw_points=view.n_raw_points,
            n_points_added=view.n_points_added,
            n_occupied=view.n_occupied,
            n_spheres=view.n_spheres,
            collisions=view.true_collisions,
            planning_margin_m=view.planning_margin_m,
            planning_ends_exempt_m=view.planning_ends_exempt_m,
        )
        for stage in STAGES:
            row[f"{stage}_ms"] = getattr(view.times, f"{stage}_ms")
        rows.append(row)
    return rows


@dataclass(frozen=True)
class RunOutcome:
    """What a worker returns for one run (picklable; never an exception).

    Attributes
    ----------
    run : RunSpec
        The run.
    error : str or None
        ``None`` on success, else ``"<Type>: <message>"`` (with the last traceback line).
    trial_rows : list of dict
        One row per prefix ``views = 0 .. max_views`` (``curves.csv``); the requested views'
        rows go to ``trials.csv``.
    apple_rows : list of dict
        Per true apple, for the requested views only.
    view_rows : list of dict
        Per view request of the episode.
    start_image : numpy.ndarray or None
        RGB image of the start scan (for the scene thumbnail).
    seconds : float
        Wall time of the run in the worker (s).
    """

    run: RunSpec
    error: str | None
    trial_rows: list[Row] = field(default_factory=list)
    apple_rows: list[Row] = field(default_factory=list)
    view_rows: list[Row] = field(default_factory=list)
    start_image: npt.NDArray[np.uint8] | None = None
    seconds: float = 0.0


def _control_for(run: RunSpec, scene: Scene) -> ControlReference | None:
    if not run.use_control:
        return None
    reference, _cached = control_reference(
        scene, voxel_size_m=run.voxel_size_m, cache_dir=run.cache_dir
    )
    return reference


def execute_run(run: RunSpec) -> RunOutcome:
    """Run one episode of the sweep and compute the rows of its trials (see the module docs).

    Parameters
    ----------
    run : RunSpec
        The run.

    Returns
    -------
    RunOutcome
        The rows, or the error (this function does not raise: a failing trial is a row).
    """
    start = time.perf_counter()
    try:
        return _execute(run, start)
    except Exception as exc:
        return RunOutcome(run=run, error=error_text(exc), seconds=time.perf_counter() - start)


def _execute(run: RunSpec, start: float) -> RunOutcome:
    scene = build_scene(run.scene, run.leaf_density, run.image_size)
    control = _control_for(run, scene)
    config = EpisodeConfig(
        max_views=run.max_views,
        seed=run.seed,
        voxel_size_m=run.voxel_size_m,
        keep_images=True,
        planner_config=planner_config_for(run.planner, run.views, run.planner_options),
        stop="confident" if run.stop == "confident" else "planner",
        confident_width_m=run.confident_width_m,
    )
    recorder = PrefixRecorder()
    result = Episode(scene, run.planner, config=config).run(observer=recorder)
    truth = result.ground_truth
    trial_rows: list[Row] = []
    apple_rows: list[Row] = []
    for k in range(run.max_views + 1):
        prefix = recorder.prefixes[min(k, len(recorder.prefixes) - 1)]
        metrics = evaluate_estimates(prefix.estimates, truth, prefix.snapshot, control=control)
        n_occupied = len(prefix.snapshot.keys)
        trial_rows.append(_trial_row(run, k, result, metrics, n_occupied, control))
        if k in run.views:
            apple_rows.extend(_apple_rows(run, k, truth, metrics))
    return RunOutcome(
        run=run,
        error=None,
        trial_rows=trial_rows,
        apple_rows=apple_rows,
        view_rows=_view_rows(run, result),
        start_image=result.images[0] if result.images else None,
        seconds=time.perf_counter() - start,
    )


def error_text(exc: BaseException) -> str:
    """``Type: message`` plus the innermost frame, on one line."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    message = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {message}{where}"


def error_rows(run: RunSpec, error: str) -> list[Row]:
    """The ``trials.csv`` rows of a failed run (one per requested view count)."""
    rows = []
    for views in run.views:
        row = _key_values(run, views)
        row.update(status="error", error=error, max_views=run.max_views)
        rows.append(row)
    return rows


@dataclass(frozen=True)
class ControlTask:
    """The control reference of one (scene, leaf density), computed before the trials."""

    scene: str
    leaf_density: float
    image_size: tuple[int, int] | None
    voxel_size_m: float
    cache_dir: str | None


def execute_control(task: ControlTask) -> Row:
    """Compute (or load) a control reference; the row of ``controls.csv`` (never raises)."""
    start = time.perf_counter()
    row: Row = {"scene": task.scene, "leaf_density": task.leaf_density}
    try:
        scene = build_scene(task.scene, task.leaf_density, task.image_size)
        reference, cached = control_reference(
            scene, voxel_size_m=task.voxel_size_m, cache_dir=task.cache_dir
        )
        row.update(status="ok", error="", control_views=reference.n_views, cached=int(cached))
    except Exception as exc:
        row.update(status="error", error=error_text(exc))
    row["seconds"] = time.perf_counter() - start
    return row


def execute_task(task: ControlTask | RunSpec) -> Row | RunOutcome:
    """One task of a sweep's stream (the sweep hands controls and runs to the same workers):
    :func:`execute_control` for a :class:`ControlTask`, :func:`execute_run` for a run."""
    if isinstance(task, ControlTask):
        return execute_control(task)
    return execute_run(task)
