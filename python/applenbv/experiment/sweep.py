"""A sweep: every run of an :class:`~applenbv.experiment.spec.ExperimentSpec`, with resumability.

Files written into the output directory (columns in :mod:`~applenbv.experiment.tables`)
    ``trials.csv``   one row per trial ``(planner, views, scene, leaf_density, seed)``; failed
                     trials have ``status=error`` and the error text;
    ``curves.csv``   the same columns for every prefix ``views = 0 .. max(views)`` (the
                     coverage-vs-views curves);
    ``apples.csv``   one row per true apple per trial;
    ``views.csv``    one row per view request of each run, with its timings;
    ``controls.csv`` one row per control reference (scene, density, views, seconds, error);
    ``experiment.json`` the grid, the settings, the command and the versions;
    ``thumbnails/``  the start-pose RGB image of each scene (downscaled PNG).

Order
    The runs are cell-major (every planner of a cell together) and grouped in batches of a few
    cells (twice the executor's parallelism, at least 4). Controls (one task per scene and
    density) and runs go to the workers as one stream, each batch's controls one batch ahead of
    its runs: complete pairs arrive early in a long sweep, and no worker idles while another
    finishes a batch's slowest episode (a run whose control is still being computed waits for
    it; :func:`applenbv.control.control_reference` computes each reference once).

Resumability
    A rerun into the same directory keeps every trial whose row has ``status=ok`` and runs only the
    runs with a trial still missing (a failed trial is retried). Rows are appended as soon as a run
    finishes, so an interrupted sweep loses at most the runs in flight; at the end every file is
    rewritten sorted by its key, so the files do not depend on the completion order. A rerun must
    use the same settings (:meth:`ExperimentSpec.settings`: image size, voxel size, control);
    the grid may grow.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TextIO

import numpy as np
import numpy.typing as npt

from applenbv.experiment.executors import Executor, interrupt_once, make_executor
from applenbv.experiment.progress import Progress
from applenbv.experiment.runner import (
    ControlTask,
    RunOutcome,
    error_rows,
    error_text,
    execute_task,
    run_key_values,
)
from applenbv.experiment.spec import ExperimentSpec, RunSpec, TrialKey
from applenbv.experiment.tables import (
    APPLE_COLUMNS,
    CONTROL_COLUMNS,
    KEY_COLUMNS,
    RUN_KEY_COLUMNS,
    TRIAL_COLUMNS,
    VIEW_COLUMNS,
    Row,
    append_rows,
    format_value,
    read_rows,
    run_key,
    sort_key,
    trial_key,
    write_rows,
)

__all__ = ["THUMBNAIL_MAX_PX", "SweepResult", "finished_keys", "run_sweep", "thumbnail_name"]

#: Longest side of a scene thumbnail (px).
THUMBNAIL_MAX_PX = 240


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
            out[name] = version(name)
        except PackageNotFoundError:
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
        """Drop the rows of the runs about to be redone (a failed or incomplete run); a file
        written before some of :data:`~applenbv.experiment.tables.ADDED_COLUMNS` is rewritten
        with them (empty), so that the rows appended next match its header."""
        for path, columns, _ in self.tables():
            if path.is_file():
                rows = read_rows(path, columns)
                write_rows(path, [r for r in rows if run_key(r) not in pending], columns)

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
                rows.sort(key=lambda r, s=sort_columns: sort_key(r, s))  # type: ignore[misc]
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
    files.prepare({run_key(run_key_values(r)) for r in pending})
    progress_stream = stream if stream is not None else sys.stderr
    own_executor = executor is None
    pool = executor if executor is not None else make_executor(workers, ray_address)
    with interrupt_once():
        n_failed = _run_batches(
            spec, pending, runs, pool, files, out, progress_stream, on_outcome, own_executor
        )
    files.finish()
    return SweepResult(
        out_dir=out,
        n_runs=len(runs),
        n_skipped=len(runs) - len(pending),
        n_failed=n_failed,
        seconds=time.perf_counter() - started,
    )


def _run_batches(
    spec: ExperimentSpec,
    pending: Sequence[RunSpec],
    runs: Sequence[RunSpec],
    pool: Executor,
    files: _Files,
    out: Path,
    progress_stream: TextIO,
    on_outcome: Callable[[RunOutcome], None] | None,
    own_executor: bool,
) -> int:
    """Controls and runs of every batch, as one stream of tasks (:func:`_stream`); returns
    the number of failed runs."""
    n_failed = 0
    try:
        progress = Progress(len(pending), progress_stream, unit="runs")
        if len(pending) < len(runs):
            print(
                f"resuming: {len(runs) - len(pending)} of {len(runs)} runs already finished",
                file=progress_stream,
            )
        batches = _batches(pending, max(4, 2 * int(getattr(pool, "parallelism", 1))))
        tasks = _stream(spec, batches)
        controls: list[Row] = []
        for task, outcome in pool.map_unordered(execute_task, tasks):
            if isinstance(task, ControlTask):
                row = _control_row(task, outcome)
                controls.append(row)
                _write_controls(files, controls)
                failed = row["status"] != "ok"
                name = f"control {task.scene} d={task.leaf_density:g}"
                progress.show(name + (" FAILED" if failed else " done"))
                continue
            run = task
            if isinstance(outcome, BaseException):
                outcome = RunOutcome(run=run, error=f"worker failed: {error_text(outcome)}")
            elif not isinstance(outcome, RunOutcome):  # pragma: no cover - execute_task's contract
                raise TypeError(f"a run gave {type(outcome).__name__}, not a RunOutcome")
            files.store(outcome)
            _save_thumbnail(out, run, outcome.start_image)
            n_failed += int(outcome.error is not None)
            progress.step(run.label, failed=outcome.error is not None)
            if on_outcome is not None:
                on_outcome(outcome)
        progress.close()
    except BaseException:
        # Interrupted (Ctrl-C: KeyboardInterrupt) or failed outside a trial: stop the work in
        # flight now instead of waiting for it (the rows already appended stay; a rerun redoes
        # the rest). A caller's executor is terminated too: its tasks belonged to this sweep.
        pool.terminate()
        raise
    finally:
        if own_executor:
            pool.close()  # a no-op after terminate
    return n_failed


def _batches(runs: Sequence[RunSpec], cells_per_batch: int) -> list[list[RunSpec]]:
    """Consecutive groups of runs covering ``cells_per_batch`` (scene, density) pairs each:
    the unit of :func:`_stream`'s order."""
    batches: list[list[RunSpec]] = []
    seen: set[tuple[str, float]] = set()
    for run in runs:
        cell = (run.scene, run.leaf_density)
        if cell not in seen and len(seen) % cells_per_batch == 0:
            batches.append([])
        seen.add(cell)
        batches[-1].append(run)
    return batches


def _stream(
    spec: ExperimentSpec, batches: Sequence[Sequence[RunSpec]]
) -> list[ControlTask | RunSpec]:
    """The tasks of a sweep in the order they are handed out: the controls of the first two
    batches, the runs of the first, the controls of the third, the runs of the second, and so
    on (each batch's controls one batch ahead of its runs).

    One stream, so that no worker waits for the slowest task of a batch, while the rows of
    the first cells still arrive from the first minutes of a long sweep instead of after every
    control of the grid. A run whose control is still being computed by another worker waits
    for it (:func:`applenbv.control.control_reference` computes each reference once).
    """
    controls = [_control_tasks(spec, batch) if spec.use_control else [] for batch in batches]
    out: list[ControlTask | RunSpec] = list(controls[0]) if controls else []
    for i, batch in enumerate(batches):
        if i + 1 < len(batches):
            out.extend(controls[i + 1])
        out.extend(batch)
    return out


def _control_tasks(spec: ExperimentSpec, runs: Sequence[RunSpec]) -> list[ControlTask]:
    """One control task per (scene, density) of ``runs``, sorted."""
    cells = sorted({(r.scene, r.leaf_density) for r in runs})
    return [
        ControlTask(
            scene=scene,
            leaf_density=density,
            image_size=spec.image_size,
            voxel_size_m=spec.voxel_size_m,
            cache_dir=spec.cache_dir,
        )
        for scene, density in cells
    ]


def _control_row(task: ControlTask, outcome: object) -> Row:
    """The ``controls.csv`` row of a finished control task (an error row if its worker died)."""
    if isinstance(outcome, dict):
        return outcome
    return {
        "scene": task.scene,
        "leaf_density": task.leaf_density,
        "status": "error",
        "error": f"worker failed: {error_text(outcome)}"
        if isinstance(outcome, BaseException)
        else f"worker returned {type(outcome).__name__}",
    }


def _write_controls(files: _Files, rows: Sequence[Row]) -> None:
    """Rewrite ``controls.csv``: the rows of this sweep's controls so far, and the earlier rows
    of every other (scene, density), sorted by scene."""
    cells = {(r["scene"], float(r["leaf_density"])) for r in rows}
    previous = [
        r
        for r in read_rows(files.controls, CONTROL_COLUMNS)
        if (r["scene"], float(r["leaf_density"])) not in cells
    ]
    every = [*previous, *rows]
    every.sort(key=lambda r: sort_key({k: format_value(v) for k, v in r.items()}, ("scene",)))
    write_rows(files.controls, every, CONTROL_COLUMNS)
