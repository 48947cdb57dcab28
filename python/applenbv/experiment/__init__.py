"""Experiments: paired sweeps of planners over scenes, statistics, figures and an HTML report.

``applenbv experiment`` (see :mod:`applenbv.experiment.cli`) and :func:`run_experiment` run every
planner on every (scene, leaf density, seed) cell (:mod:`~applenbv.experiment.spec`), in a local
process pool or on Ray (:mod:`~applenbv.experiment.executors`), write one row per trial and per
apple (:mod:`~applenbv.experiment.runner`, :mod:`~applenbv.experiment.sweep`,
:mod:`~applenbv.experiment.tables`), and summarise them (:mod:`~applenbv.experiment.stats`,
:mod:`~applenbv.experiment.figures`, :mod:`~applenbv.experiment.report`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from applenbv.experiment.spec import ExperimentSpec, RunSpec, parse_scenes

if TYPE_CHECKING:
    from applenbv.experiment.sweep import SweepResult

__all__ = [
    "ExperimentResult",
    "ExperimentSpec",
    "RunSpec",
    "parse_scenes",
    "run_experiment",
]


@dataclass(frozen=True)
class ExperimentResult:
    """What :func:`run_experiment` produced.

    Attributes
    ----------
    sweep : SweepResult
        Counts and time of the sweep (:class:`applenbv.experiment.sweep.SweepResult`).
    report : Path or None
        ``report.html`` (``None`` when not asked for).
    """

    sweep: SweepResult
    report: Path | None


def run_experiment(
    spec: ExperimentSpec,
    out_dir: str | os.PathLike[str],
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    command: str | None = None,
    report: bool = True,
    stream: TextIO | None = None,
) -> ExperimentResult:
    """Run (or resume) a sweep, then write ``calibration.json``, its figures and ``report.html``.

    Parameters
    ----------
    spec : ExperimentSpec
        The grid (scenes, planners, views, leaf densities, seeds, image size).
    out_dir : path-like
        Output directory; a sweep already there is resumed (finished trials are skipped).
    workers : int, optional
        Local worker processes (default: the CPU count; 1 runs in this process).
    ray_address : str, optional
        ``"auto"`` or a Ray address: run the trials as Ray tasks instead.
    command : str, optional
        The command line to record in the report.
    report : bool
        Write the figures and ``report.html`` (default True).
    stream : text stream, optional
        Progress output (default stderr).

    Returns
    -------
    ExperimentResult
        The sweep's counts and the report path.

    Examples
    --------
    >>> from applenbv.experiment import ExperimentSpec, run_experiment  # doctest: +SKIP
    >>> spec = ExperimentSpec(scenes=("generated:0", "generated:1"), planners=("nbv", "random"),
    ...                       views=(1, 2), image_size=(160, 120))  # doctest: +SKIP
    >>> run_experiment(spec, "sweep-out", workers=2).report  # doctest: +SKIP
    PosixPath('sweep-out/report.html')
    """
    # Imported here, not above: a sweep loads PyBullet (which prints a banner on stderr), and the
    # grid (`applenbv.experiment.spec`) and the command-line parser must not.
    from applenbv.experiment.report import write_report, write_sweep_calibration
    from applenbv.experiment.sweep import run_sweep

    sweep = run_sweep(
        spec,
        out_dir,
        workers=workers,
        ray_address=ray_address,
        command=command,
        stream=stream,
    )
    write_sweep_calibration(out_dir)
    path = write_report(out_dir, seed=spec.seed) if report else None
    return ExperimentResult(sweep=sweep, report=path)
