"""``applenbv experiment``: the sweep subcommand.

``applenbv.cli`` registers it with two lines::

    from applenbv.experiment.cli import add_experiment_parser
    SUBCOMMANDS.append(add_experiment_parser)

Example::

    applenbv experiment --scenes seed,generated:0-29 --planners nbv,random,random-view \\
        --views 2,3 --leaf-density 0,0.15,0.3 --seed 0 --out sweeps/main --workers 2

Exit status: 0 when every trial succeeded, 1 when some failed (their rows say why; the files and
the report are written anyway), 2 for a bad command line or value.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import applenbv._argtypes as argtypes
from applenbv._argtypes import UsageError
from applenbv.experiment import run_experiment
from applenbv.experiment.spec import (
    DEFAULT_CONFIDENT_WIDTH_M,
    STOP_RULES,
    ExperimentSpec,
    parse_floats,
    parse_ints,
    parse_scenes,
)
from applenbv.planners.options import parse_option

__all__ = ["CAMERA_PRESETS", "add_experiment_parser", "run_experiment_command", "spec_from_args"]

#: ``--camera`` presets: image sizes (same field of view as the scene's camera).
CAMERA_PRESETS: dict[str, tuple[int, int] | None] = {
    "scene": None,
    "small": (160, 120),
    "medium": (320, 240),
}


def add_experiment_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``experiment`` subcommand to an ``argparse`` subparsers object.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From :meth:`argparse.ArgumentParser.add_subparsers`.

    Returns
    -------
    argparse.ArgumentParser
        The sub-parser (its ``handler`` default is :func:`run_experiment_command`).
    """
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "experiment",
        help="run a sweep of trials and write CSVs, figures and report.html",
        description="Run every planner on every scene, leaf density and seed (a paired design), "
        "report the metrics after each move, and write trials.csv, apples.csv, curves.csv, "
        "views.csv, figures/*.png and a self-contained report.html into --out. A rerun into the "
        "same --out skips the trials already finished.",
    )
    parser.add_argument(
        "--scenes",
        default="seed",
        help="comma-separated: seed, generated:N, generated:A-B, FILE.toml (default seed)",
    )
    parser.add_argument(
        "--planners",
        default="nbv,random,random-view",
        help="comma-separated planner names (default nbv,random,random-view)",
    )
    parser.add_argument(
        "--views",
        default="3",
        help="comma-separated move counts reported; one episode of max(views) moves per cell "
        "gives all of them (default 3)",
    )
    parser.add_argument(
        "--leaf-density",
        default="0",
        help="comma-separated leaf densities of generated scenes; seed/TOML scenes run at 0 only "
        "(default 0)",
    )
    parser.add_argument(
        "--seed", type=argtypes.non_negative_int, default=0, help="base seed (default 0)"
    )
    parser.add_argument(
        "--repeats",
        type=argtypes.positive_int,
        default=1,
        help="seeds per cell: seed..seed+R-1 (1)",
    )
    parser.add_argument(
        "--stop",
        choices=STOP_RULES,
        default="planner",
        help="stop rule of every episode: planner (default; max(views) moves unless the planner "
        "stops) or confident (also stop once every detected apple's 95 %% diameter interval is "
        "narrower than --confident-width-mm)",
    )
    parser.add_argument(
        "--confident-width-mm",
        type=argtypes.positive_float,
        default=1000.0 * DEFAULT_CONFIDENT_WIDTH_M,
        help="diameter-interval width of --stop confident, mm (default %(default)g)",
    )
    parser.add_argument(
        "--planner-option",
        action="append",
        default=[],
        metavar="PLANNER:KEY=VALUE",
        help="set one setting of a planner's config in every run of that planner, e.g. "
        "nbv:min_bin_fill=0.5 or nbv:safety.canopy_margin_m=0.2 (dotted keys reach nested "
        "settings); repeatable; recorded in experiment.json",
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--workers",
        type=argtypes.positive_int,
        default=None,
        help="local processes (default: CPU count)",
    )
    parser.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run on Ray: 'auto' (running cluster) or an address (pip install applenbv[ray])",
    )
    size = parser.add_mutually_exclusive_group()
    size.add_argument(
        "--image-size",
        type=argtypes.image_size,
        default=None,
        help="render WIDTHxHEIGHT (same FOV)",
    )
    size.add_argument(
        "--camera",
        choices=sorted(CAMERA_PRESETS),
        default=None,
        help="image size preset: small = 160x120 (fast sweeps), medium = 320x240, scene = the "
        "scene's camera (default)",
    )
    parser.add_argument(
        "--voxel-size",
        type=argtypes.positive_float,
        default=0.01,
        help="voxel size in m (default 0.01)",
    )
    parser.add_argument(
        "--cache-dir", default=None, help="control cache directory (default ~/.cache/applenbv)"
    )
    parser.add_argument(
        "--no-control", action="store_true", help="skip the control (no coverage vs control)"
    )
    parser.add_argument("--no-report", action="store_true", help="write the CSVs only")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a failure")
    parser.set_defaults(handler=run_experiment_command)
    return parser


def spec_from_args(args: argparse.Namespace) -> ExperimentSpec:
    """The :class:`ExperimentSpec` of parsed arguments.

    Raises
    ------
    ValueError
        On a bad list, an unknown planner or scene.
    """
    image_size = args.image_size
    if image_size is None and args.camera is not None:
        image_size = CAMERA_PRESETS[args.camera]
    planners = tuple(p.strip() for p in str(args.planners).split(",") if p.strip())
    return ExperimentSpec(
        scenes=parse_scenes(args.scenes),
        planners=planners,
        views=parse_ints(args.views, "views"),
        leaf_densities=parse_floats(args.leaf_density, "leaf-density"),
        seed=args.seed,
        repeats=args.repeats,
        image_size=image_size,
        voxel_size_m=args.voxel_size,
        use_control=not args.no_control,
        cache_dir=args.cache_dir,
        stop=args.stop,
        confident_width_m=args.confident_width_mm / 1000.0,
        planner_options=tuple(parse_option(text) for text in args.planner_option),
    )


def run_experiment_command(args: argparse.Namespace) -> int:
    """Run ``applenbv experiment`` from parsed arguments; return the exit status.

    Bad values raise :class:`applenbv._argtypes.UsageError` (one line, exit 2 in
    ``applenbv.cli``).
    """
    try:
        spec = spec_from_args(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    argv: Sequence[str] = getattr(args, "argv", None) or sys.argv[1:]
    command = shlex.join(["applenbv", *argv])
    for scene, density in spec.skipped():
        print(
            f"note: {scene} is not a generated scene; it runs at leaf density 0 only "
            f"(skipped at {density:g})",
            file=sys.stderr,
        )
    try:
        result = run_experiment(
            spec,
            args.out,
            workers=args.workers,
            ray_address=args.ray,
            command=command,
            report=not args.no_report,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    sweep = result.sweep
    print(
        f"{sweep.n_runs} runs ({sweep.n_skipped} already done, {sweep.n_failed} failed) in "
        f"{sweep.seconds:.0f} s; wrote {sweep.out_dir}/trials.csv"
        + (f" and {result.report}" if result.report is not None else ""),
        file=sys.stderr,
    )
    return 1 if sweep.n_failed else 0
