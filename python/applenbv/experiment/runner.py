"""Running a sweep: one episode per run, metrics after every move, CSV files, resumability.

What one run does (:func:`execute_run`, executed in a worker)
    Build the scene (``generate_scene(N, leaf_density=d)`` for ``generated:N``), fetch its control
    reference (cached; computed in a first phase of the sweep, one task per scene), then run one
    episode with ``max(views)`` moves. The planner is wrapped so that, each time it is asked for
    a view, the episode's current fit input and fitted spheres are kept (references only: nothing
    is copied inside the timed selection). The state after ``k`` reached moves is exactly what an
    episode limited to ``k`` moves ends with (same scans, same map, same fit with the same seed),
    so the metrics of every prefix ``k = 0 .. max(views)`` are computed from one episode. The
    occupied voxel keys of a prefix are recovered from its point means (a mean of hits inside a
    voxel lies inside that voxel: ``key = floor(mean / voxel_size)``); the final prefix uses the
    map itself. The ``random`` planner's own move limit is raised to ``max(views)`` when that is
    larger than its default, so that it does not stop early.

Files written into the output directory
    ``trials.csv``   one row per trial ``(planner, views, scene, leaf_density, seed)`` in
                     :data:`TRIAL_COLUMNS`; failed trials have ``status=error`` and the error text;
    ``curves.csv``   the same columns for every prefix ``views = 0 .. max(views)`` (the
                     coverage-vs-views curves);
    ``apples.csv``   one row per true apple per trial (:data:`APPLE_COLUMNS`);
    ``views.csv``    one row per view request of each run (:data:`VIEW_COLUMNS`), with its timings;
    ``controls.csv`` one row per control reference (scene, density, views, seconds, error);
    ``experiment.json`` the grid, the settings, the command and the versions;
    ``thumbnails/``  the start-pose RGB image of each scene (downscaled PNG).

Order
    The runs are cell-major (every planner of a cell together) and processed in batches of a
    few cells (twice the executor's parallelism, at least 4): the controls of a batch first (one
    task per scene and density, in parallel), then its runs. So complete pairs arrive early in a
    long sweep, and an interrupted sweep has whole cells.

Resumability
    A rerun into the same directory keeps every trial whose row has ``status=ok`` and runs only the
    runs with a trial still missing (a failed trial is retried). Rows are appended as soon as a run
    finishes, so an interrupted sweep loses at most the runs in flight; at the end every file is
    rewritten sorted by its key, so the files do not depend on the completion order. A rerun must
    use the same settings (:meth:`ExperimentSpec.settings`: image size, voxel size, control);
    the grid may grow.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
import numpy.typing as npt

from applenbv.episode import STAGES, Episode, EpisodeResult, WorldLike
from applenbv.experiment.executors import Executor, make_executor
from applenbv.experiment.progress import Progress
from applenbv.experiment.spec import ExperimentSpec, RunSpec, TrialKey, is_generated
from applenbv.metrics import MEAN_FIELDS

if TYPE_CHECKING:
    from applenbv.episode import ViewRecord
    from applenbv.metrics import ControlReference, EpisodeMetrics, MapSnapshot
    from applenbv.planners import Planner, PlannerConfig, PlannerState, ViewRequest
    from applenbv.world.scene import Scene

FloatArray = npt.NDArray[np.float64]
Row = dict[str, Any]

KEY_COLUMNS: tuple[str, ...] = ("planner", "views", "scene", "leaf_density", "seed")
RUN_KEY_COLUMNS: tuple[str, ...] = ("planner", "scene", "leaf_density", "seed")
#: Columns of ``trials.csv`` and ``curves.csv``.
TRIAL_COLUMNS: tuple[str, ...] = (
    *KEY_COLUMNS,
    "status",
    "error",
    "scene_name",
    "max_views",
    "n_moves",
    "n_requests",
    "n_unreachable",
    "stop_reason",
    "n_occupied",
    "n_true",
    "n_estimated",
    "n_matched",
    "n_invented",
    "recall",
    "precision",
    *(f"{name}_mean" for name in MEAN_FIELDS),
    "selection_ms_mean",
    "selection_ms_max",
    *(f"{stage}_ms_total" for stage in STAGES),
    "episode_wall_ms",
    "control_views",
)
#: Columns of ``apples.csv``.
APPLE_COLUMNS: tuple[str, ...] = (
    *KEY_COLUMNS,
    "true_index",
    "true_radius_m",
    "estimate_index",
    "detected",
    "center_error_mm",
    "radius_error_mm",
    "volume_error_pct",
    "volume_error_pct_abs",
    "n_points",
    "n_points_control",
    "coverage_vs_control",
    "control_voxel_recall",
    "surface_coverage",
    "control_surface_coverage",
)
#: Columns of ``views.csv``.
VIEW_COLUMNS: tuple[str, ...] = (
    *RUN_KEY_COLUMNS,
    "index",
    "kind",
    "apple",
    "bin",
    "clamped",
    "reached",
    "reason",
    "n_raw_points",
    "n_points_added",
    "n_occupied",
    "n_spheres",
    *(f"{stage}_ms" for stage in STAGES),
)
#: Columns of ``controls.csv``.
CONTROL_COLUMNS: tuple[str, ...] = (
    "scene",
    "leaf_density",
    "status",
    "error",
    "control_views",
    "cached",
    "seconds",
)
#: Columns whose values depend on the machine's speed (left out of reproducibility checks).
TIMING_COLUMNS: frozenset[str] = frozenset(
    {
        "selection_ms_mean",
        "selection_ms_max",
        "episode_wall_ms",
        *(f"{stage}_ms_total" for stage in STAGES),
        *(f"{stage}_ms" for stage in STAGES),
        "seconds",
        "cached",
    }
)
#: Longest side of a scene thumbnail (px).
THUMBNAIL_MAX_PX = 240


# ---------------------------------------------------------------------------------------------
# One run


def planner_config_for(views: Sequence[int]) -> PlannerConfig:
    """The planner settings of a sweep: the defaults, with ``random`` allowed ``max(views)``."""
    from applenbv.planners import PlannerConfig

    default = PlannerConfig()
    most = max(views) if views else 0
    return default if most <= default.random_moves else replace(default, random_moves=most)


def control_planner_config() -> PlannerConfig:
    """The planner settings of the control references: the defaults, whatever the views.

    Only ``random`` reads ``random_moves``, so the control (and its cache key) does not depend on
    the sweep's view counts: one cached reference per scene serves every sweep and ``applenbv
    run``.
    """
    from applenbv.planners import PlannerConfig

    return PlannerConfig()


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
    from applenbv.episode import with_camera_size
    from applenbv.world import generate_scene, resolve_scene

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


class _SnapshotPlanner:
    """A planner wrapper that keeps the episode state of every ``n_moves`` it is asked at."""

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.name = str(getattr(inner, "name", type(inner).__name__))
        #: ``n_moves -> (points, spheres)`` at the first request made after that many moves.
        self.states: dict[int, tuple[FloatArray, Sequence[Any]]] = {}

    def next_view(self, state: PlannerState) -> ViewRequest | None:
        """Keep a reference to the state, then delegate."""
        self.states.setdefault(state.n_moves, (state.points, state.spheres))
        return self.inner.next_view(state)

    def mark_unreachable(self, view: ViewRequest) -> None:
        """Delegate."""
        self.inner.mark_unreachable(view)


class SnapshotEpisode(Episode):
    """An :class:`applenbv.episode.Episode` whose planner is wrapped by :class:`_SnapshotPlanner`.

    After :meth:`run`, :attr:`states` maps ``n_moves`` to the ``(points, spheres)`` the planner
    was shown after that many reached moves.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._recorder: _SnapshotPlanner | None = None

    def make_planner(self, world: WorldLike) -> Planner:
        """The episode's planner, wrapped to record the states it is asked in."""
        self._recorder = _SnapshotPlanner(super().make_planner(world))
        return self._recorder

    @property
    def states(self) -> dict[int, tuple[FloatArray, Sequence[Any]]]:
        """``n_moves -> (points, spheres)`` (empty before :meth:`run`)."""
        return {} if self._recorder is None else self._recorder.states


def snapshot_from_points(points: FloatArray, voxel_size_m: float) -> MapSnapshot:
    """The occupied voxels of a map rebuilt from their point means (see the module docstring).

    Parameters
    ----------
    points : numpy.ndarray
        ``(K, 3)`` point means of the occupied voxels (m), in key order.
    voxel_size_m : float
        Voxel size (m).

    Returns
    -------
    MapSnapshot
        Keys ``floor(points / voxel_size_m)``, centres ``(key + 0.5) * voxel_size_m``.
    """
    from applenbv.metrics import MapSnapshot

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    keys = np.floor(pts / voxel_size_m).astype(np.int64)
    return MapSnapshot(
        keys=keys,
        centers=(keys.astype(np.float64) + 0.5) * voxel_size_m,
        point_means=pts,
        voxel_size_m=voxel_size_m,
    )


def _evaluate_prefix(
    scene: Scene,
    centers: FloatArray,
    radii: FloatArray,
    snapshot: MapSnapshot,
    control: ControlReference | None,
) -> EpisodeMetrics:
    from applenbv.metrics import evaluate

    return evaluate(
        centers.reshape(-1, 3),
        radii.reshape(-1),
        np.array([a.center for a in scene.apples], dtype=np.float64).reshape(-1, 3),
        np.array([a.radius for a in scene.apples], dtype=np.float64),
        snapshot,
        control=control,
    )


def _control_surface(
    scene: Scene, control: ControlReference | None, voxel_size_m: float
) -> list[float | None]:
    """Fraction of each true apple's surface that the control scan saw."""
    from applenbv.metrics import surface_coverage

    if control is None:
        return [None] * len(scene.apples)
    out: list[float | None] = []
    for apple, keys in zip(scene.apples, control.apple_keys, strict=True):
        centers = (np.asarray(keys, dtype=np.float64).reshape(-1, 3) + 0.5) * voxel_size_m
        out.append(surface_coverage(centers, apple.center, apple.radius, voxel_size_m=voxel_size_m))
    return out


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


def _run_key_values(run: RunSpec) -> Row:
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
        stop_reason=stop,
        n_occupied=n_occupied,
        n_true=metrics.n_true,
        n_estimated=metrics.n_estimated,
        n_matched=metrics.n_matched,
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


def _apple_rows(
    run: RunSpec,
    k: int,
    scene: Scene,
    metrics: EpisodeMetrics,
    control_surface: Sequence[float | None],
) -> list[Row]:
    rows = []
    for apple, truth, seen in zip(metrics.apples, scene.apples, control_surface, strict=True):
        row = _key_values(run, k)
        row.update(
            true_index=apple.true_index,
            true_radius_m=truth.radius,
            estimate_index=apple.estimate_index,
            detected=int(apple.estimate_index is not None),
            center_error_mm=apple.center_error_mm,
            radius_error_mm=apple.radius_error_mm,
            volume_error_pct=apple.volume_error_pct,
            volume_error_pct_abs=apple.volume_error_pct_abs,
            n_points=apple.n_points,
            n_points_control=apple.n_points_control,
            coverage_vs_control=apple.coverage_vs_control,
            control_voxel_recall=apple.control_voxel_recall,
            surface_coverage=apple.surface_coverage,
            control_surface_coverage=seen,
        )
        rows.append(row)
    return rows


def _view_rows(run: RunSpec, result: EpisodeResult) -> list[Row]:
    rows = []
    for view in result.views:
        row = _run_key_values(run)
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
    from applenbv.control import control_reference

    if not run.use_control:
        return None
    reference, _cached = control_reference(
        scene,
        voxel_size_m=run.voxel_size_m,
        seed=run.control_seed,
        planner_config=control_planner_config(),
        cache_dir=run.cache_dir,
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
        return RunOutcome(run=run, error=_error_text(exc), seconds=time.perf_counter() - start)


def _execute(run: RunSpec, start: float) -> RunOutcome:
    from applenbv.episode import EpisodeConfig
    from applenbv.metrics import MapSnapshot

    scene = build_scene(run.scene, run.leaf_density, run.image_size)
    control = _control_for(run, scene)
    config = EpisodeConfig(
        max_views=run.max_views,
        seed=run.seed,
        voxel_size_m=run.voxel_size_m,
        keep_images=True,
        planner=planner_config_for(run.views),
    )
    episode = SnapshotEpisode(scene, run.planner, config=config)
    result = episode.run()
    control_surface = _control_surface(scene, control, run.voxel_size_m)
    trial_rows: list[Row] = []
    apple_rows: list[Row] = []
    states = episode.states
    for k in range(run.max_views + 1):
        if k >= result.n_moves:
            centers = np.array([a.center for a in result.apples], dtype=np.float64)
            radii = np.array([a.radius for a in result.apples], dtype=np.float64)
            snapshot = MapSnapshot.of(result.voxel_map)
        else:
            points, spheres = states[k]
            centers = np.array([s.center for s in spheres], dtype=np.float64)
            radii = np.array([s.radius for s in spheres], dtype=np.float64)
            snapshot = snapshot_from_points(points, run.voxel_size_m)
        metrics = _evaluate_prefix(scene, centers, radii, snapshot, control)
        trial_rows.append(_trial_row(run, k, result, metrics, len(snapshot.keys), control))
        if k in run.views:
            apple_rows.extend(_apple_rows(run, k, scene, metrics, control_surface))
    return RunOutcome(
        run=run,
        error=None,
        trial_rows=trial_rows,
        apple_rows=apple_rows,
        view_rows=_view_rows(run, result),
        start_image=result.images[0] if result.images else None,
        seconds=time.perf_counter() - start,
    )


def _error_text(exc: BaseException) -> str:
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


# ---------------------------------------------------------------------------------------------
# Controls (first phase)


@dataclass(frozen=True)
class ControlTask:
    """The control reference of one (scene, leaf density), computed before the trials."""

    scene: str
    leaf_density: float
    views: tuple[int, ...]
    image_size: tuple[int, int] | None
    voxel_size_m: float
    control_seed: int
    cache_dir: str | None


def execute_control(task: ControlTask) -> Row:
    """Compute (or load) a control reference; the row of ``controls.csv`` (never raises)."""
    from applenbv.control import control_reference

    start = time.perf_counter()
    row: Row = {"scene": task.scene, "leaf_density": task.leaf_density}
    try:
        scene = build_scene(task.scene, task.leaf_density, task.image_size)
        reference, cached = control_reference(
            scene,
            voxel_size_m=task.voxel_size_m,
            seed=task.control_seed,
            planner_config=control_planner_config(),
            cache_dir=task.cache_dir,
        )
        row.update(status="ok", error="", control_views=reference.n_views, cached=int(cached))
    except Exception as exc:
        row.update(status="error", error=_error_text(exc))
    row["seconds"] = time.perf_counter() - start
    return row


# ---------------------------------------------------------------------------------------------
# CSV files


def format_value(value: object) -> str:
    """A CSV cell: ``""`` for None/NaN, ``repr`` for floats (round-trips bit for bit)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float | np.floating):
        number = float(value)
        return "" if math.isnan(number) else repr(number)
    if isinstance(value, int | np.integer):
        return str(int(value))
    return " ".join(str(value).split())


def read_rows(path: Path, columns: Sequence[str]) -> list[dict[str, str]]:
    """The complete rows of a CSV file (rows cut short by an interruption are dropped)."""
    if not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None or list(reader.fieldnames) != list(columns):
            raise ValueError(
                f"{path} has columns {reader.fieldnames}, expected {list(columns)}: it was "
                "written by another version; use a new --out"
            )
        return [row for row in reader if None not in row.values() and None not in row]


def _csv_text(rows: Iterable[Row | dict[str, str]], columns: Sequence[str], header: bool) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header:
        writer.writerow(columns)
    for row in rows:
        writer.writerow([format_value(row.get(c)) for c in columns])
    return buffer.getvalue()


def write_rows(path: Path, rows: Iterable[Row | dict[str, str]], columns: Sequence[str]) -> None:
    """Write a whole CSV file atomically (header and rows)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(_csv_text(rows, columns, header=True), encoding="utf-8")
    os.replace(tmp, path)


def append_rows(path: Path, rows: Sequence[Row], columns: Sequence[str]) -> None:
    """Append rows to a CSV file in one write (the header first if the file is new)."""
    new = not path.is_file()
    with open(path, "a", encoding="utf-8", newline="") as handle:
        handle.write(_csv_text(rows, columns, header=new))
        handle.flush()


def _sort_key(row: dict[str, str], columns: Sequence[str]) -> tuple[object, ...]:
    out: list[object] = []
    for column in columns:
        text = row.get(column, "")
        try:
            out.append((0, float(text), ""))
        except ValueError:
            out.append((1, 0.0, text))
    return tuple(out)


def trial_key(row: dict[str, str]) -> TrialKey:
    """The :data:`TrialKey` of a ``trials.csv`` row."""
    return (
        row["planner"],
        int(row["views"]),
        row["scene"],
        float(row["leaf_density"]),
        int(row["seed"]),
    )


def _run_key(row: dict[str, str] | Row) -> tuple[str, str, float, int]:
    return (
        str(row["planner"]),
        str(row["scene"]),
        float(row["leaf_density"]),
        int(row["seed"]),
    )


# ---------------------------------------------------------------------------------------------
# The sweep


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out_dir : Path
        The output directory.
    n_runs, n_skipped, n_failed : int
        Runs in the grid, runs skipped as already finished, runs that failed now.
    seconds : float
        Wall time of the sweep (s).
    """

    out_dir: Path
    n_runs: int
    n_skipped: int
    n_failed: int
    seconds: float


def versions() -> dict[str, str]:
    """Versions of Python, the platform and the packages behind the numbers."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in ("applenbv", "numpy", "scipy", "matplotlib", "pybullet", "ray"):
        try:
            from importlib.metadata import version

            out[name] = version(name)
        except Exception:
            continue
    return out


def _check_settings(out: Path, spec: ExperimentSpec) -> None:
    path = out / "experiment.json"
    if not path.is_file():
        return
    previous = json.loads(path.read_text(encoding="utf-8")).get("settings")
    if previous is not None and previous != spec.settings():
        raise ValueError(
            f"{out} holds a sweep with settings {previous}, this one has {spec.settings()}; "
            "use a new --out (or the same settings) to resume"
        )


def _write_manifest(out: Path, spec: ExperimentSpec, command: str | None) -> None:
    document = {
        "command": command,
        "settings": spec.settings(),
        "grid": {
            "scenes": list(spec.scenes),
            "planners": list(spec.planners),
            "views": list(spec.views),
            "leaf_densities": list(spec.leaf_densities),
            "seeds": list(spec.seeds),
        },
        "skipped": [
            {"scene": s, "leaf_density": d, "why": "leaf density applies to generated:N only"}
            for s, d in spec.skipped()
        ],
        "versions": versions(),
    }
    (out / "experiment.json").write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")


def thumbnail_name(scene: str, leaf_density: float) -> str:
    """File name of a scene thumbnail in ``thumbnails/``."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in Path(scene).name)
    return f"{safe}_d{leaf_density:g}.png"


def _save_thumbnail(out: Path, run: RunSpec, image: npt.NDArray[np.uint8] | None) -> None:
    if image is None:
        return
    from matplotlib.image import imsave

    path = out / "thumbnails" / thumbnail_name(run.scene, run.leaf_density)
    if path.is_file():
        return
    step = max(1, math.ceil(max(image.shape[:2]) / THUMBNAIL_MAX_PX))
    path.parent.mkdir(parents=True, exist_ok=True)
    imsave(path, np.ascontiguousarray(image[::step, ::step, :3]))


class _Files:
    """The CSV files of an output directory."""

    def __init__(self, out: Path) -> None:
        self.trials = out / "trials.csv"
        self.curves = out / "curves.csv"
        self.apples = out / "apples.csv"
        self.views = out / "views.csv"
        self.controls = out / "controls.csv"

    def tables(self) -> list[tuple[Path, tuple[str, ...], tuple[str, ...]]]:
        """``(path, columns, sort columns)`` of each per-trial table."""
        return [
            (self.trials, TRIAL_COLUMNS, KEY_COLUMNS),
            (self.curves, TRIAL_COLUMNS, KEY_COLUMNS),
            (self.apples, APPLE_COLUMNS, (*KEY_COLUMNS, "true_index")),
            (self.views, VIEW_COLUMNS, (*RUN_KEY_COLUMNS, "index")),
        ]

    def prepare(self, pending: set[tuple[str, str, float, int]]) -> None:
        """Drop the rows of the runs about to be redone (a failed or incomplete run)."""
        for path, columns, _ in self.tables():
            rows = read_rows(path, columns)
            if rows:
                write_rows(path, [r for r in rows if _run_key(r) not in pending], columns)

    def store(self, outcome: RunOutcome) -> None:
        """Append the rows of one finished run."""
        if outcome.error is not None:
            append_rows(self.trials, error_rows(outcome.run, outcome.error), TRIAL_COLUMNS)
            return
        wanted = set(outcome.run.views)
        append_rows(self.curves, outcome.trial_rows, TRIAL_COLUMNS)
        append_rows(self.apples, outcome.apple_rows, APPLE_COLUMNS)
        append_rows(self.views, outcome.view_rows, VIEW_COLUMNS)
        append_rows(
            self.trials, [r for r in outcome.trial_rows if r["views"] in wanted], TRIAL_COLUMNS
        )

    def finish(self) -> None:
        """Rewrite every table sorted by its key."""
        for path, columns, sort_columns in self.tables():
            rows = read_rows(path, columns)
            if path.is_file():
                rows.sort(key=lambda r, s=sort_columns: _sort_key(r, s))  # type: ignore[misc]
                write_rows(path, rows, columns)


def finished_keys(out: Path) -> set[TrialKey]:
    """Keys of the trials of ``out/trials.csv`` that finished without error."""
    return {
        trial_key(r) for r in read_rows(out / "trials.csv", TRIAL_COLUMNS) if r["status"] == "ok"
    }


def run_sweep(
    spec: ExperimentSpec,
    out_dir: str | os.PathLike[str],
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    command: str | None = None,
    stream: TextIO | None = None,
    on_outcome: Callable[[RunOutcome], None] | None = None,
) -> SweepResult:
    """Run (or resume) a sweep and write its CSV files into ``out_dir``.

    Parameters
    ----------
    spec : ExperimentSpec
        The grid.
    out_dir : path-like
        Output directory (created; an existing sweep there is resumed).
    executor : Executor, optional
        Where the runs execute; default :func:`make_executor` from ``workers``/``ray_address``.
    workers : int, optional
        Local worker processes (default: the CPU count); 1 runs in this process.
    ray_address : str, optional
        Run on Ray instead (``"auto"`` or a cluster address).
    command : str, optional
        The command line, recorded in ``experiment.json``.
    stream : text stream, optional
        Progress output (default ``sys.stderr``).
    on_outcome : callable, optional
        Called with each finished run's outcome.

    Returns
    -------
    SweepResult
        Counts and time.

    Raises
    ------
    ValueError
        If ``out_dir`` holds a sweep with different settings.
    """
    started = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, spec)
    _write_manifest(out, spec, command)
    files = _Files(out)
    done = finished_keys(out)
    runs = spec.runs()
    pending = [r for r in runs if not all(k in done for k in r.trial_keys())]
    files.prepare({_run_key(_run_key_values(r)) for r in pending})
    progress_stream = stream if stream is not None else sys.stderr
    own_executor = executor is None
    pool = executor if executor is not None else make_executor(workers, ray_address)
    n_failed = 0
    try:
        progress = Progress(len(pending), progress_stream, unit="runs")
        if len(pending) < len(runs):
            print(
                f"resuming: {len(runs) - len(pending)} of {len(runs)} runs already finished",
                file=progress_stream,
            )
        for batch in _batches(pending, max(4, 2 * int(getattr(pool, "parallelism", 1)))):
            if spec.use_control:
                _controls(spec, batch, pool, files, progress_stream)
            for run, outcome in pool.map_unordered(execute_run, batch):
                if isinstance(outcome, BaseException):
                    outcome = RunOutcome(run=run, error=f"worker failed: {_error_text(outcome)}")
                files.store(outcome)
                _save_thumbnail(out, run, outcome.start_image)
                n_failed += int(outcome.error is not None)
                progress.step(run.label, failed=outcome.error is not None)
                if on_outcome is not None:
                    on_outcome(outcome)
        progress.close()
    finally:
        if own_executor:
            pool.close()
    files.finish()
    return SweepResult(
        out_dir=out,
        n_runs=len(runs),
        n_skipped=len(runs) - len(pending),
        n_failed=n_failed,
        seconds=time.perf_counter() - started,
    )


def _batches(runs: Sequence[RunSpec], cells_per_batch: int) -> list[list[RunSpec]]:
    """Consecutive groups of runs covering ``cells_per_batch`` (scene, density) pairs each.

    A sweep computes the control references of one batch, then runs the batch, so that rows
    (whole pairs: every planner of a cell) arrive from the first minutes of a long sweep instead
    of after every control of the grid.
    """
    batches: list[list[RunSpec]] = []
    seen: set[tuple[str, float]] = set()
    for run in runs:
        cell = (run.scene, run.leaf_density)
        if cell not in seen and len(seen) % cells_per_batch == 0:
            batches.append([])
        seen.add(cell)
        batches[-1].append(run)
    return batches


def _controls(
    spec: ExperimentSpec,
    pending: Sequence[RunSpec],
    pool: Executor,
    files: _Files,
    stream: TextIO,
) -> None:
    """Compute the control reference of every scene of the pending runs, in parallel."""
    cells = sorted({(r.scene, r.leaf_density) for r in pending})
    tasks = [
        ControlTask(
            scene=scene,
            leaf_density=density,
            views=spec.views,
            image_size=spec.image_size,
            voxel_size_m=spec.voxel_size_m,
            control_seed=spec.seed,
            cache_dir=spec.cache_dir,
        )
        for scene, density in cells
    ]
    progress = Progress(len(tasks), stream, unit="controls")
    rows: list[Row] = []
    for task, row in pool.map_unordered(execute_control, tasks):
        if isinstance(row, BaseException):
            row = {
                "scene": task.scene,
                "leaf_density": task.leaf_density,
                "status": "error",
                "error": f"worker failed: {_error_text(row)}",
            }
        rows.append(row)
        progress.step(f"control {task.scene} d={task.leaf_density:g}", failed=row["status"] != "ok")
    progress.close()
    previous = [
        r
        for r in read_rows(files.controls, CONTROL_COLUMNS)
        if (r["scene"], float(r["leaf_density"])) not in set(cells)
    ]
    every = [*previous, *rows]
    every.sort(key=lambda r: _sort_key({k: format_value(v) for k, v in r.items()}, ("scene",)))
    write_rows(files.controls, every, CONTROL_COLUMNS)
