"""The ``applenbv`` command line.

``applenbv run`` runs one episode and writes its results; more subcommands (``experiment``,
``bench``) register themselves in :data:`SUBCOMMANDS` the same way ``run`` does.

Exit status: 0 on success, 2 for a bad command line, scene or value (one line on stderr, no
traceback), 1 when the run itself fails (one line on stderr; ``--debug`` shows the traceback).
The shared pieces (:class:`~applenbv._argtypes.UsageError`, the parser class, the argument types)
live in :mod:`applenbv._argtypes`.

The modules that load the simulator (the episode, the control, the result files, the scenes) are
imported inside the commands that use them: PyBullet prints a banner on stderr when it is
imported, and a bad command line must still be exactly one line on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as dt
import os
import re
import shlex
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

import applenbv._argtypes as argtypes
from applenbv._argtypes import EXIT_FAILURE, EXIT_USAGE, UsageError, prepare_out_dir
from applenbv._argtypes import ArgumentParser as _Parser
from applenbv.bench.cli import add_bench_parser
from applenbv.episode import DEFAULT_CONFIDENT_WIDTH_M
from applenbv.experiment.cli import add_experiment_parser
from applenbv.io.commands import add_estimate_parser, add_ros_parser, add_run_arguments
from applenbv.metrics import (
    METRIC_DEFINITIONS,
    ControlReference,
    EpisodeMetrics,
    evaluate_episode,
    format_rate,
)
from applenbv.planners import planner_names
from applenbv.records import ViewRecord

if TYPE_CHECKING:
    from applenbv.episode import EpisodeConfig, EpisodeResult, ViewObserver
    from applenbv.pipeline import Estimator
    from applenbv.protocols import ScanLike
    from applenbv.world.scene import Scene

__all__ = [
    "EXIT_FAILURE",
    "EXIT_INTERRUPTED",
    "EXIT_USAGE",
    "SUBCOMMANDS",
    "UsageError",
    "build_parser",
    "main",
]


def _add_run(subparsers: argparse._SubParsersAction[_Parser]) -> None:
    run = subparsers.add_parser(
        "run",
        help="run one NBV episode and write its results",
        description="Run one episode: scan, fit, plan, move until the planner stops or --views "
        "moves were made; print a live per-view table, the per-apple metrics against the ground "
        "truth and a summary; write result.json, points.ply, the map and PNGs to --out.",
    )
    run.add_argument(
        "--scene",
        default="seed",
        help="seed | generated:SEED | suite:NAME/I | FILE.toml (default seed)",
    )
    run.add_argument(
        "--sensor",
        default=None,
        metavar="SENSOR",
        help="depth sensor model, overriding the scene's [camera] sensor: ideal (exact depth), "
        "d435 or d405 (stereo noise, quantisation, flying pixels, dropout); the scene's own "
        "overrides of single parameters are kept",
    )
    run.add_argument(
        "--planner", default="nbv", choices=planner_names(), help="view planner (default nbv)"
    )
    run.add_argument(
        "--views",
        type=argtypes.non_negative_int,
        default=None,
        help="moves after the start scan (default: until the planner stops)",
    )
    run.add_argument(
        "--stop",
        choices=("planner", "confident"),
        default="planner",
        help="also stop as soon as every detected apple's 95 %% diameter interval is narrower "
        "than --confident-width-mm (confident), or only when the planner stops (default)",
    )
    run.add_argument(
        "--confident-width-mm",
        type=argtypes.positive_float,
        default=DEFAULT_CONFIDENT_WIDTH_M * 1000.0,
        help="diameter-interval width of --stop confident, mm (default %(default)g; the fit's "
        "caliper shape term keeps a 75 mm apple's interval wider than about 6.6 mm)",
    )
    run.add_argument(
        "--seed", type=argtypes.non_negative_int, default=0, help="random seed (default 0)"
    )
    run.add_argument(
        "--out", type=Path, default=None, help="output directory (default ./applenbv-out/<time>/)"
    )
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="clear a non-empty --out first (without it a non-empty --out is refused)",
    )
    run.add_argument("--gui", action="store_true", help="open the PyBullet GUI (needs a display)")
    run.add_argument(
        "--voxel-size",
        type=argtypes.positive_float,
        default=0.01,
        help="voxel size in m (default 0.01)",
    )
    run.add_argument(
        "--image-size",
        type=argtypes.image_size,
        default=None,
        help="render WIDTHxHEIGHT images instead of the scene's camera size (same FOV)",
    )
    run.add_argument(
        "--no-control",
        action="store_true",
        help="skip the control scan (coverage_vs_control is then null)",
    )
    run.add_argument(
        "--cache-dir", type=Path, default=None, help="control cache (default ~/.cache/applenbv)"
    )
    run.add_argument("--no-images", action="store_true", help="do not write the PNGs")
    run.add_argument("--quiet", action="store_true", help="print only the summary")
    run.add_argument("--debug", action="store_true", help="show the traceback of a failure")
    add_run_arguments(run)
    run.set_defaults(handler=cmd_run)


def _add_experiment(subparsers: argparse._SubParsersAction[_Parser]) -> None:
    add_experiment_parser(subparsers)


def _add_bench(subparsers: argparse._SubParsersAction[_Parser]) -> None:
    add_bench_parser(subparsers)


def _add_estimate(subparsers: argparse._SubParsersAction[_Parser]) -> None:
    add_estimate_parser(subparsers)


def _add_ros(subparsers: argparse._SubParsersAction[_Parser]) -> None:
    add_ros_parser(subparsers)


#: Functions that add a subcommand to the parser (each sets ``handler`` -- or ``func`` -- on its
#: sub-parser to a function of the parsed arguments that returns the exit status).
SUBCOMMANDS: list[Callable[[argparse._SubParsersAction[_Parser]], None]] = [
    _add_run,
    _add_experiment,
    _add_bench,
    _add_estimate,
    _add_ros,
]


def build_parser() -> _Parser:
    """The ``applenbv`` argument parser with every subcommand."""
    parser = _Parser(
        prog="applenbv",
        description="Next-best-view planning for finding and sizing apples (simulated UR5e).",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


#: Exit status after SIGINT (Ctrl-C): 128 + the signal number, as a shell reports it.
EXIT_INTERRUPTED = 128 + int(signal.SIGINT)


def _multiprocessing_exit() -> None:
    util = sys.modules.get("multiprocessing.util")
    exit_function = getattr(util, "_exit_function", None)
    if callable(exit_function):
        with contextlib.suppress(Exception):
            exit_function()


def _ignore_sigint() -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``applenbv`` console script.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status.
    """
    parser = build_parser()
    arguments = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(arguments)
    args.argv = arguments
    if args.command is None:
        parser.print_help()
        return 0
    handler = getattr(args, "handler", None) or getattr(args, "func", None)
    if handler is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        status: int = handler(args)
    except UsageError as exc:
        print(f"applenbv {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        # The clean-up is done (the handlers terminate their workers and write what finished);
        # a second Ctrl-C while the line is printed must not turn it into a traceback.
        with _sigint_ignored():
            print(f"applenbv {args.command}: interrupted", file=sys.stderr)
        if argv is None:
            # The console script ends here. The handlers have terminated and joined their worker
            # processes; exit now, without the interpreter's exit-time joins (of a process pool's
            # manager thread, of child processes), which could otherwise wait forever for a pool
            # that an interrupt caught mid-operation (issue 15, "Hang"). Nothing is left to
            # write: every output file is closed (written atomically or appended row by row).
            # multiprocessing's own exit handler does run (it releases the pool's semaphores,
            # else the resource tracker warns about leaks; its join of child processes returns at
            # once, the workers being gone).
            _ignore_sigint()
            _multiprocessing_exit()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(EXIT_INTERRUPTED)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if getattr(args, "debug", False):
            raise
        print(
            f"applenbv {args.command}: error: {type(exc).__name__}: {exc} (--debug for details)",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    return status


# ---------------------------------------------------------------------------------------------
# applenbv run


def _load_scene(args: argparse.Namespace) -> Scene:
    from applenbv.episode import with_camera_size  # loads PyBullet (see the module docstring)
    from applenbv.world.camera import with_sensor
    from applenbv.world.specs import resolve_scene

    try:
        scene = resolve_scene(args.scene)
        if args.sensor is not None:
            scene = dataclasses.replace(scene, camera=with_sensor(scene.camera, args.sensor))
        if args.image_size is not None:
            scene = with_camera_size(scene, *args.image_size)
    except (ValueError, OSError) as exc:
        raise UsageError(str(exc).splitlines()[0] if str(exc) else repr(exc)) from None
    return scene


_GENERATED_SPEC = re.compile(r"generated:\d+")
_SUITE_SPEC = re.compile(r"suite:[A-Za-z0-9_-]+/\d+")


def precheck_scene_spec(spec: str) -> None:
    """Reject a malformed ``--scene`` before the simulator is imported (a fast, one-line error).

    Only the form is checked here (``seed``, ``generated:SEED``, ``suite:NAME/I`` or an existing
    file); the scene itself (a suite's name and index, a TOML file's content) is checked when
    it is loaded, by :func:`applenbv.world.specs.resolve_scene`.

    Raises
    ------
    UsageError
        If ``spec`` has none of the accepted forms.
    """
    if spec == "seed" or _GENERATED_SPEC.fullmatch(spec) or _SUITE_SPEC.fullmatch(spec):
        return
    if spec.startswith("generated:"):
        raise UsageError(
            f"scene spec {spec!r}: expected 'generated:SEED' with an integer SEED >= 0, "
            f"got {spec.removeprefix('generated:')!r}"
        )
    if spec.startswith("suite:"):
        raise UsageError(f"scene spec {spec!r}: expected 'suite:NAME/I' with an integer I")
    if not os.path.isfile(spec):
        raise UsageError(
            f"scene spec {spec!r}: not 'seed', 'generated:SEED' or 'suite:NAME/I', and no such file"
        )


def _out_dir(args: argparse.Namespace) -> Path:
    if args.out is not None:
        out: Path = args.out
        return out
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%d-%H%M%S")
    base = Path("applenbv-out") / stamp
    candidate, n = base, 1
    while candidate.exists():
        candidate = base.with_name(f"{stamp}-{n}")
        n += 1
    return candidate


@dataclass
class ProgressTable:
    """Prints one row per view as it completes."""

    stream: TextIO
    enabled: bool = True
    header_printed: bool = False

    HEADER = (
        f"{'view':>4} {'kind':<5} {'apple':>5} {'bin':>3} {'reached':<24} {'raw pts':>8} "
        f"{'+voxels':>8} {'voxels':>7} {'spheres':>7} {'select ms':>9} {'obst ms':>7} "
        f"{'ik ms':>7} {'motion ms':>9} {'contact ms':>10}"
    )

    def __call__(self, view: ViewRecord) -> None:
        """Print the row of ``view``."""
        if not self.enabled:
            return
        if not self.header_printed:
            print(self.HEADER, file=self.stream)
            self.header_printed = True
        reached = "yes" if view.reached else f"no: {view.reason}"[:24]
        t = view.times
        print(
            f"{view.index:>4} {view.kind:<5} {_opt(view.apple):>5} {_opt(view.bin):>3} "
            f"{reached:<24} {view.n_raw_points:>8} {view.n_points_added:>8} {view.n_occupied:>7} "
            f"{view.n_spheres:>7} {t.selection_ms:>9.2f} {t.obstacles_ms:>7.1f} {t.ik_ms:>7.1f} "
            f"{t.motion_ms:>9.1f} {t.contacts_ms:>10.1f}",
            file=self.stream,
            flush=True,
        )


@dataclass
class _ControlProgress:
    """One short line every 10 control views (the control takes a while the first time)."""

    stream: TextIO
    reached: int = 0

    def __call__(self, view: ViewRecord) -> None:
        self.reached += int(view.reached)
        if view.index % 10 == 0:
            print(
                f"  control: {view.index + 1} views asked, {self.reached} reached",
                file=self.stream,
                flush=True,
            )


def _opt(value: int | None) -> str:
    return "-" if value is None else str(value)


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _control(args: argparse.Namespace, scene: Scene, stream: TextIO) -> ControlReference | None:
    """The control reference (cached), unless disabled or the planner is the control itself.

    The reference depends on the scene and the voxel size only (its own seed is in
    :class:`~applenbv.planners.ControlConfig`): ``--seed`` does not recompute it.
    """
    from applenbv.control import control_reference, default_cache_dir  # loads PyBullet

    if args.no_control or args.planner == "control":
        return None
    cache = args.cache_dir if args.cache_dir is not None else default_cache_dir()
    if not args.quiet:
        print(f"control reference (cache {cache}) ...", file=stream, flush=True)
    reference, cached = control_reference(
        scene,
        voxel_size_m=args.voxel_size,
        cache_dir=cache,
        on_view=None if args.quiet else _ControlProgress(stream),
    )
    if not args.quiet:
        how = "from cache" if cached else "computed"
        print(
            f"control reference {how}: {reference.n_views} views, points per apple "
            f"{reference.n_points}",
            file=stream,
            flush=True,
        )
    return reference


class IncrementalWriter:
    """Keeps a run's output folder valid after every view: a partial result until it finishes.

    Used as the episode observer of ``applenbv run``. After each view it (re)writes, each file
    atomically (temporary name, then :func:`os.replace`): ``result.json`` with ``"complete":
    false`` and ``"stop_reason": "interrupted"`` (what the folder means if the run ends here),
    ``points.ply``, ``map.bin`` and the new ``views/view_NNN.png``. :meth:`write_partial` adds
    the metrics of the views so far (after Ctrl-C); the finished run overwrites every file with
    the complete result.

    Parameters
    ----------
    out : Path
        The output folder (exists, checked by :func:`prepare_out_dir`).
    scene : Scene
        The scene of the run.
    planner : str
        Planner name.
    config : EpisodeConfig
        The run's settings.
    command : str
        The command line.
    images : bool
        Write the view PNGs.
    """

    def __init__(
        self,
        out: Path,
        scene: Scene,
        planner: str,
        config: EpisodeConfig,
        *,
        command: str,
        images: bool,
    ) -> None:
        from applenbv.world.truth import scene_truth

        self.out = out
        self.scene = scene
        self.planner = planner
        self.config = config
        self.command = command
        self.images = images
        self.truth = scene_truth(scene)
        self.started = time.perf_counter()
        self.views: list[ViewRecord] = []
        self.latest: EpisodeResult | None = None

    def __call__(self, record: ViewRecord, scan: ScanLike | None, estimator: Estimator) -> None:
        """Record one view and rewrite the partial result."""
        from applenbv.episode import EpisodeResult
        from applenbv.results import replace_atomically, result_document, write_json, write_ply

        self.views.append(record)
        if self.images and scan is not None:
            from matplotlib.image import imsave

            rgb = np.asarray(scan.frame.rgb, dtype=np.uint8)
            (self.out / "views").mkdir(exist_ok=True)
            # Named by the view's index, as the captioned images of the finished run are (an
            # unreachable view has no image), so those replace these one for one.
            replace_atomically(
                self.out / "views" / f"view_{record.index:03d}.png",
                lambda path: imsave(path, rgb, format="png"),
            )
        partial = EpisodeResult(
            scene=self.scene,
            planner=self.planner,
            config=self.config,
            views=tuple(self.views),
            apples=tuple(estimator.estimates()),
            points=estimator.points,
            labels=estimator.point_labels(),
            voxel_map=estimator.voxel_map,
            images=(),
            stop_reason="interrupted",
            wall_ms=1000.0 * (time.perf_counter() - self.started),
            ground_truth=self.truth,
        )
        self.latest = partial
        replace_atomically(
            self.out / "points.ply", lambda path: write_ply(path, partial.points, partial.labels)
        )
        replace_atomically(self.out / "map.bin", partial.voxel_map.save)
        write_json(
            self.out / "result.json",
            result_document(partial, None, command=self.command, complete=False),
        )

    def write_partial(self, control: ControlReference | None) -> EpisodeResult | None:
        """Rewrite ``result.json`` of the views so far with their metrics; the partial result."""
        from applenbv.results import result_document, write_json

        partial = self.latest
        if partial is None:
            return None
        metrics = evaluate_episode(partial, control=control)
        write_json(
            self.out / "result.json",
            result_document(partial, metrics, command=self.command, complete=False),
        )
        return partial


def _combine(*observers: ViewObserver | None) -> ViewObserver:
    def observe(record: ViewRecord, scan: ScanLike | None, estimator: Estimator) -> None:
        for observer in observers:
            if observer is not None:
                observer(record, scan, estimator)

    return observe


def cmd_run(args: argparse.Namespace, stream: TextIO | None = None) -> int:
    """``applenbv run``: one episode, printed and written to the output directory.

    Checked before anything is simulated (one line, exit 2): the display for ``--gui``, the form
    of ``--scene`` (before the simulator is even imported), ``--out`` (see
    :func:`prepare_out_dir`) and the scene itself. The output folder holds a valid result after
    every view (:class:`IncrementalWriter`); Ctrl-C ends the run with that partial result
    (``"complete": false``, ``"stop_reason": "interrupted"``, with its metrics) and exit 130.
    """
    out_stream = stream or sys.stdout
    if args.gui and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("--gui needs a display (DISPLAY/WAYLAND_DISPLAY is not set)")
    precheck_scene_spec(args.scene)
    out = _out_dir(args)
    prepare_out_dir(out, overwrite=bool(getattr(args, "overwrite", False)))

    from applenbv.control import reference_from_result  # loads PyBullet
    from applenbv.episode import EpisodeConfig, run_episode
    from applenbv.io.run_hooks import RunHooks
    from applenbv.results import write_outputs

    scene = _load_scene(args)
    command = shlex.join(["applenbv", *args.argv])
    config = EpisodeConfig(max_views=args.views, seed=args.seed, voxel_size_m=args.voxel_size)
    writer = IncrementalWriter(
        out, scene, args.planner, config, command=command, images=not args.no_images
    )
    control: ControlReference | None = None
    try:
        control = _control(args, scene, out_stream)
        if not args.quiet:
            print(
                f"episode: scene {scene.name} ({len(scene.apples)} apples), planner "
                f"{args.planner}, views "
                f"{'until the planner stops' if args.views is None else args.views}, "
                f"seed {args.seed}",
                file=out_stream,
            )
        hooks = RunHooks.from_args(args, scene, out)
        result = None
        try:
            result = run_episode(
                scene,
                args.planner,
                max_views=args.views,
                seed=args.seed,
                voxel_size_m=args.voxel_size,
                gui=args.gui,
                on_view=ProgressTable(out_stream, enabled=not args.quiet),
                observer=_combine(writer, hooks.observer),
                stop=args.stop,
                confident_width_m=args.confident_width_mm / 1000.0,
            )
        finally:
            hook_paths = hooks.close(result)
    except KeyboardInterrupt:
        with _sigint_ignored():
            partial = writer.write_partial(control)
            what = (
                f"partial result of {len(partial.views)} views in {out / 'result.json'}"
                if partial is not None
                else "no view finished, nothing written"
            )
            print(f"applenbv run: interrupted; {what}", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    if args.planner == "control" and not args.no_control:
        control = reference_from_result(result, key="this-run")
    metrics = evaluate_episode(result, control=control)
    paths = write_outputs(out, result, metrics, command=command, images=not args.no_images)
    paths.update(hook_paths)
    print_report(result, metrics, out_stream)
    print(f"wrote {', '.join(str(p) for p in paths.values())}", file=out_stream)
    return 0


def print_report(result: EpisodeResult, metrics: EpisodeMetrics, stream: TextIO) -> None:
    """Print the per-apple table, the summary and the definitions of the numbers."""
    print("\nper true apple:", file=stream)
    print(
        f"{'apple':>5} {'est':>4} {'obs':>3} {'centre mm':>9} {'diam mm':>8} {'volume %':>9} "
        f"{'points':>6} {'ctrl pts':>8} {'recall':>6} {'surface':>7} {'ctrl sfc':>8}",
        file=stream,
    )
    for a in metrics.apples:
        observable = "-" if a.observable is None else ("yes" if a.observable else "no")
        print(
            f"{a.true_index:>5} {_opt(a.estimate_index):>4} {observable:>3} "
            f"{_fmt(a.center_error_mm, '.2f'):>9} {_fmt(a.diameter_error_mm, '+.2f'):>8} "
            f"{_fmt(a.volume_error_pct, '+.2f'):>9} {a.n_points:>6} {_opt(a.n_points_control):>8} "
            f"{_fmt(a.control_voxel_recall, '.3f'):>6} {a.surface_coverage:>7.3f} "
            f"{_fmt(a.control_surface_coverage, '.3f'):>8}",
            file=stream,
        )
    m = metrics.means
    selections = [v.times.selection_ms for v in result.views if v.kind == "move"]
    print(
        f"\nsummary: {metrics.n_matched_observable}/{metrics.n_true - metrics.n_unobservable} "
        f"observable apples found (recall "
        f"{format_rate(metrics.recall, what='no observable apples')}; "
        f"{metrics.n_unobservable} unobservable), {len(metrics.invented)} invented "
        f"(precision {format_rate(metrics.precision, what='no estimates')}); "
        f"{result.n_moves} moves, "
        f"{sum(1 for v in result.views if not v.reached)} unreachable; stop: {result.stop_reason}",
        file=stream,
    )
    print(
        f"  centre error mean {_fmt(m.get('center_error_mm_mean'), '.2f')} mm, "
        f"|volume error| mean {_fmt(m.get('volume_error_pct_abs_mean'), '.2f')} %, "
        f"diameter error mean {_fmt(m.get('diameter_error_mm_mean'), '+.2f')} mm",
        file=stream,
    )
    print(
        f"  control voxel recall mean {_fmt(m.get('control_voxel_recall_mean'), '.3f')}, "
        f"surface coverage mean {_fmt(m.get('surface_coverage_mean'), '.3f')}; "
        f"selection ms mean {_fmt(_mean(selections), '.2f')} max {_fmt(_max(selections), '.2f')}; "
        f"wall {result.wall_ms / 1000.0:.1f} s",
        file=stream,
    )
    print("\ndefinitions:", file=stream)
    for name, text in METRIC_DEFINITIONS.items():
        print(f"  {name}: {text}", file=stream)


def _mean(values: Sequence[float]) -> float | None:
    return sum(values) / len(values) if values else None


def _max(values: Sequence[float]) -> float | None:
    return max(values) if values else None


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
