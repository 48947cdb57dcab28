"""The README's result tables, regenerated from committed results files.

Every table of numbers in ``README.md`` sits between ``<!-- table:NAME -->`` and
``<!-- /table -->`` and is rendered from the files in ``docs/results/<directory>/`` that the
commands of ``docs/results/runs.toml`` write (one place for every command). ``make results``
reruns the commands and renders the tables::

    python -m applenbv.experiment.readme run            # rerun every entry's commands
    python -m applenbv.experiment.readme render         # rewrite the README's tables
    python -m applenbv.experiment.readme render --check # exit 1 if the README is stale

Table kinds
    ``planners``   one row per planner at ``views`` moves: recall / precision, control voxel
                   recall, surface coverage, centre error, signed diameter error, diameter MAE,
                   the 95 % diameter interval's coverage of the truth, absolute volume error
                   (means over trials of the per-trial means over observable apples), true
                   collisions per 100 moves (over all trials), slowest selection (max);
    ``densities``  one row per (leaf density, planner) at ``views`` moves: control voxel recall
                   with its 95 % bootstrap CI (:func:`~applenbv.experiment.stats.summarize`,
                   seed 0), recall, centre error, absolute volume error;
    ``stop``       one row per (planner, stop rule) at a budget of ``views`` moves, from one sweep
                   per stop rule in the subdirectories of ``directory`` (their
                   ``experiment.json`` names the rule): moves made (mean) and how many fewer
                   than the planner's own stop at the same budget, how the episodes stopped,
                   diameter MAE, signed diameter error, the 95 % diameter interval's coverage,
                   absolute volume error, recall;
    ``margins``    one row per planner, from ``views.csv``: the moves made up to ``views`` per
                   episode, and for each planning world a move was planned in (largest margin
                   first: the preferred margin, the same with the path's ends exempt, then the
                   fallback) how many of them and the true contacts they had
                   (:class:`~applenbv.planners.base.MotionSafetyConfig`);
    ``paired``     one row per pair of planners at ``views`` moves, the one with the higher mean
                   control voxel recall first: the trials paired on (scene, seed), the mean
                   difference with its 95 % bootstrap interval over the pairs, on how many pairs
                   the first is higher / lower / equal, and the two-sided Wilcoxon signed-rank
                   p-value (:func:`~applenbv.experiment.stats.paired_tests`).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import subprocess
import sys
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from applenbv.experiment.stats import paired_tests, planner_order, summarize, value
from applenbv.experiment.tables import TRIAL_COLUMNS, VIEW_COLUMNS, read_rows

__all__ = [
    "STOP_RULE_COLUMN",
    "TableEntry",
    "entry_sources",
    "entry_trials",
    "load_manifest",
    "main",
    "paired_table",
    "render_entry",
    "render_readme",
    "replace_tables",
    "run_entry",
    "stop_label",
    "stop_table",
]

Rows = Sequence[Mapping[str, str]]

#: ``<!-- table:NAME -->`` ... ``<!-- /table -->`` (the generated block, markers kept).
TABLE_BLOCK = re.compile(r"(<!-- table:([A-Za-z0-9_-]+) -->\n)(.*?)(<!-- /table -->)", re.S)
#: Default locations, relative to the repository root.
README = Path("README.md")
RESULTS = Path("docs/results")


@dataclass(frozen=True)
class TableEntry:
    """One entry of ``runs.toml``: the commands behind one README table.

    Attributes
    ----------
    name : str
        The table's name in the README marker.
    commands : tuple of str
        The commands that write the results (each starts with ``applenbv``).
    directory : str
        Where they write, relative to the results directory.
    table : str
        The table kind (a key of :data:`RENDERERS`: ``planners``, ``densities``, ``stop``,
        ``margins`` or ``paired``).
    views : int
        The move count the table reports.
    description : str
        What was run (scenes, sensor, image size), printed under the table.
    """

    name: str
    commands: tuple[str, ...]
    directory: str
    table: str
    views: int
    description: str


def load_manifest(path: Path) -> list[TableEntry]:
    """The entries of a ``runs.toml``.

    Raises
    ------
    ValueError
        Naming the entry and the field that is missing or wrong.
    """
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    entries = []
    for name, table in data.items():
        if not isinstance(table, dict):
            raise ValueError(f"{path}: [{name}] must be a table")
        missing = {"commands", "directory", "table", "views", "description"} - set(table)
        if missing:
            raise ValueError(f"{path}: [{name}] lacks {', '.join(sorted(missing))}")
        if table["table"] not in RENDERERS:
            raise ValueError(
                f"{path}: [{name}].table must be one of {', '.join(RENDERERS)}, "
                f"got {table['table']!r}"
            )
        commands = tuple(str(c) for c in table["commands"])
        if not commands or any(not c.startswith("applenbv ") for c in commands):
            raise ValueError(f"{path}: [{name}].commands must be applenbv commands")
        entries.append(
            TableEntry(
                name=name,
                commands=commands,
                directory=str(table["directory"]),
                table=str(table["table"]),
                views=int(table["views"]),
                description=str(table["description"]),
            )
        )
    return entries


def _mean(rows: Rows, column: str) -> float:
    values = [value(r, column) for r in rows]
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def _max(rows: Rows, column: str) -> float:
    finite = [v for v in (value(r, column) for r in rows) if math.isfinite(v)]
    return max(finite) if finite else math.nan


def _per_100(rows: Rows, count: str, per: str) -> float:
    """100 x sum of ``count`` / sum of ``per`` over the rows (NaN when ``per`` sums to 0)."""
    total = sum(v for v in (value(r, per) for r in rows) if math.isfinite(v))
    hits = sum(v for v in (value(r, count) for r in rows) if math.isfinite(v))
    return 100.0 * hits / total if total > 0 else math.nan


def _fmt(number: float, spec: str, unit: str = "") -> str:
    return "-" if not math.isfinite(number) else f"{format(number, spec)}{unit}"


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines.extend("| " + " | ".join(r) + " |" for r in rows)
    return "\n".join(lines)


def _ok_at(trials: Rows, views: int) -> list[Mapping[str, str]]:
    return [r for r in trials if r.get("status") == "ok" and int(r["views"]) == views]


def planners_table(trials: Rows, views: int) -> str:
    """The ``planners`` table (see the module docstring) of ``trials.csv`` rows."""
    rows = _ok_at(trials, views)
    out = []
    for planner in planner_order(r["planner"] for r in rows):
        mine = [r for r in rows if r["planner"] == planner]
        out.append(
            [
                f"`{planner}`",
                str(len(mine)),
                f"{_fmt(_mean(mine, 'recall'), '.3f')} / {_fmt(_mean(mine, 'precision'), '.3f')}",
                _fmt(_mean(mine, "control_voxel_recall_mean"), ".3f"),
                _fmt(_mean(mine, "surface_coverage_mean"), ".3f"),
                _fmt(_mean(mine, "center_error_mm_mean"), ".3f", " mm"),
                _fmt(_mean(mine, "diameter_error_mm_mean"), "+.3f", " mm"),
                _fmt(_mean(mine, "diameter_error_mm_abs_mean"), ".3f", " mm"),
                _fmt(_mean(mine, "diameter_in_ci95_mean"), ".2f"),
                _fmt(_mean(mine, "volume_error_pct_abs_mean"), ".2f", " %"),
                _fmt(_per_100(mine, "collisions", "n_moves"), ".2f"),
                _fmt(_max(mine, "selection_ms_max"), ".2f", " ms"),
            ]
        )
    header = (
        "planner",
        "trials",
        "recall / precision",
        "control voxel recall",
        "surface coverage",
        "centre error",
        "diameter error",
        "diameter MAE",
        "95 % interval coverage",
        "abs volume error",
        "true collisions / 100 moves",
        "slowest selection",
    )
    return _markdown(header, out)


def densities_table(trials: Rows, views: int) -> str:
    """The ``densities`` table (see the module docstring) of ``trials.csv`` rows."""
    rows = _ok_at(trials, views)
    summaries = {
        (s.planner, s.leaf_density, s.metric): s
        for s in summarize(
            rows,
            [
                "control_voxel_recall_mean",
                "recall",
                "center_error_mm_mean",
                "volume_error_pct_abs_mean",
            ],
            seed=0,
        )
    }
    out = []
    for planner, density, _ in sorted(
        {k for k in summaries if k[2] == "recall"},
        key=lambda k: (k[1], planner_order(r["planner"] for r in rows).index(k[0])),
    ):
        cov = summaries[(planner, density, "control_voxel_recall_mean")]
        out.append(
            [
                f"`{planner}`",
                str(views),
                f"{density:g}",
                f"{_fmt(cov.mean, '.3f')} [{_fmt(cov.ci_low, '.3f')}, {_fmt(cov.ci_high, '.3f')}]",
                _fmt(summaries[(planner, density, "recall")].mean, ".3f"),
                _fmt(summaries[(planner, density, "center_error_mm_mean")].mean, ".3f", " mm"),
                _fmt(summaries[(planner, density, "volume_error_pct_abs_mean")].mean, ".2f", " %"),
            ]
        )
    header = (
        "planner",
        "views",
        "leaf density",
        "control voxel recall [95 % CI]",
        "recall",
        "centre error",
        "abs volume error",
    )
    return _markdown(header, out)


#: Column that :func:`entry_trials` adds to the rows of a ``stop`` entry: the sweep's stop rule.
STOP_RULE_COLUMN = "stop_rule"


def stop_label(settings: Mapping[str, object]) -> str:
    """``"planner"`` or ``"confident < W mm"`` from a sweep's ``experiment.json`` settings,
    followed by its planner options (``--planner-option``) as ``, KEY=VALUE`` (e.g. the bins'
    fill rule ``planner, min_bin_fill=0.5``, which is a stop rule of the planner's own)."""
    rule = str(settings.get("stop", "planner"))
    label = rule
    if rule == "confident":
        width = settings.get("confident_width_m")
        width_mm = 1000.0 * float(width) if isinstance(width, int | float) else math.nan
        label = f"confident < {width_mm:g} mm"
    options = settings.get("planner_options")
    if isinstance(options, list) and options:
        label += "".join(f", {option[1]}={option[2]}" for option in options)
    return label


def stop_table(trials: Rows, views: int) -> str:
    """The ``stop`` table (see the module docstring) of ``trials.csv`` rows tagged with
    :data:`STOP_RULE_COLUMN`."""
    rows = _ok_at(trials, views)
    out = []
    for planner in planner_order(r["planner"] for r in rows):
        mine = [r for r in rows if r["planner"] == planner]
        rules = sorted({r[STOP_RULE_COLUMN] for r in mine}, key=lambda x: (x != "planner", x))
        fixed = _mean([r for r in mine if r[STOP_RULE_COLUMN] == "planner"], "n_moves")
        for rule in rules:
            these = [r for r in mine if r[STOP_RULE_COLUMN] == rule]
            moves = _mean(these, "n_moves")
            reasons = sorted({r["stop_reason"] for r in these})
            counts = ", ".join(
                f"{reason} {sum(1 for r in these if r['stop_reason'] == reason)}"
                for reason in reasons
            )
            saved = 100.0 * (1.0 - moves / fixed) if fixed > 0 else math.nan
            out.append(
                [
                    f"`{planner}`",
                    rule,
                    str(len(these)),
                    _fmt(moves, ".2f"),
                    "-" if rule == "planner" else _fmt(saved, ".0f", " %"),
                    counts,
                    _fmt(_mean(these, "diameter_error_mm_abs_mean"), ".3f", " mm"),
                    _fmt(_mean(these, "diameter_error_mm_mean"), "+.3f", " mm"),
                    _fmt(_mean(these, "diameter_in_ci95_mean"), ".2f"),
                    _fmt(_mean(these, "volume_error_pct_abs_mean"), ".2f", " %"),
                    _fmt(_mean(these, "recall"), ".3f"),
                ]
            )
    header = (
        "planner",
        "stop rule",
        "trials",
        f"moves (budget {views})",
        "fewer moves",
        "stopped by",
        "diameter MAE",
        "diameter error",
        "95 % interval coverage",
        "abs volume error",
        "recall",
    )
    return _markdown(header, out)


def _planning_world(row: Mapping[str, str]) -> tuple[float, float] | None:
    """``(margin, ends exempt)`` of a move's planning world (exempt -1 when none), or None."""
    if not row["planning_margin_m"]:
        return None
    exempt = row.get("planning_ends_exempt_m") or ""
    return (float(row["planning_margin_m"]), float(exempt) if exempt else -1.0)


def margins_table(views_rows: Rows, views: int) -> str:
    """The ``margins`` table (see the module docstring) of ``views.csv`` rows."""
    moves: dict[str, list[Mapping[str, str]]] = {}
    for planner in planner_order(r["planner"] for r in views_rows):
        episodes: dict[tuple[str, str, str], list[Mapping[str, str]]] = {}
        for r in views_rows:
            if r["planner"] == planner and r["kind"] == "move" and r["reached"] == "1":
                episodes.setdefault((r["scene"], r["leaf_density"], r["seed"]), []).append(r)
        moves[planner] = [
            m
            for rows in episodes.values()
            for m in sorted(rows, key=lambda r: int(r["index"]))[:views]
        ]
    # largest margin first; of one margin, the whole world before the one with exempt ends
    worlds = sorted(
        {w for ms in moves.values() for m in ms if (w := _planning_world(m)) is not None},
        key=lambda w: (-w[0], w[1]),
    )
    out = []
    for planner, mine in moves.items():
        row = [f"`{planner}`", str(len(mine))]
        for world in worlds:
            at = [m for m in mine if _planning_world(m) == world]
            contacts = sum(int(m["collisions"]) for m in at)
            row += [str(len(at)), str(contacts)]
        out.append(row)
    header = ["planner", "moves"]
    for margin, exempt in worlds:
        ends = "" if exempt < 0 else f", {exempt:.2f} m of the ends exempt"
        header += [f"planned at {margin:.2f} m{ends}", "their true contacts"]
    return _markdown(header, out)


#: The metric of the ``paired`` table.
PAIRED_METRIC = "control_voxel_recall_mean"


def paired_table(trials: Rows, views: int) -> str:
    """The ``paired`` table (see the module docstring) of ``trials.csv`` rows.

    Raises
    ------
    ValueError
        If the trials hold more than one leaf density at ``views`` (pairs are within one).
    """
    rows = _ok_at(trials, views)
    densities = {r["leaf_density"] for r in rows}
    if len(densities) > 1:
        raise ValueError(
            f"a paired table compares planners at one leaf density, got {sorted(densities)}"
        )
    planners = planner_order(r["planner"] for r in rows)
    means = {p: _mean([r for r in rows if r["planner"] == p], PAIRED_METRIC) for p in planners}
    tests = {
        (t.reference, t.baseline): t
        for p in planners
        for t in paired_tests(rows, [PAIRED_METRIC], reference=p)
    }
    out = []
    for i, a in enumerate(planners):
        for b in planners[i + 1 :]:
            first, second = (b, a) if means[b] > means[a] else (a, b)
            test = tests[(first, second)]
            out.append(
                [
                    f"`{first}` vs `{second}`",
                    str(test.n_pairs),
                    f"{_fmt(test.mean_difference, '+.3f')} "
                    f"[{_fmt(test.ci_low, '+.3f')}, {_fmt(test.ci_high, '+.3f')}]",
                    f"{test.n_higher} / {test.n_lower} / {test.n_ties}",
                    _fmt(test.p_value, ".2g"),
                ]
            )
    header = (
        "pair",
        "paired trials",
        "control voxel recall, first - second [95 % CI]",
        "first higher / lower / equal",
        "Wilcoxon p",
    )
    return _markdown(header, out)


#: Table kind -> renderer of ``trials.csv`` rows (``views.csv`` rows for the kinds in
#: :data:`VIEW_TABLES`) at a view count.
RENDERERS: dict[str, Callable[[Rows, int], str]] = {
    "planners": planners_table,
    "densities": densities_table,
    "stop": stop_table,
    "margins": margins_table,
    "paired": paired_table,
}
#: Table kinds rendered from ``views.csv`` instead of ``trials.csv``.
VIEW_TABLES = frozenset({"margins"})


def entry_sources(entry: TableEntry, results: Path) -> list[Path]:
    """The files an entry reads: ``<directory>/trials.csv`` (``views.csv`` for a kind of
    :data:`VIEW_TABLES`), or for a ``stop`` entry every ``<directory>/*/trials.csv`` (one
    sweep per stop rule), sorted."""
    base = results / entry.directory
    if entry.table == "stop":
        return sorted(base.glob("*/trials.csv"))
    return [base / ("views.csv" if entry.table in VIEW_TABLES else "trials.csv")]


def entry_trials(entry: TableEntry, results: Path) -> list[dict[str, str]]:
    """The ``trials.csv`` rows of an entry (a ``stop`` entry's tagged with their sweep's stop
    rule in :data:`STOP_RULE_COLUMN`).

    Raises
    ------
    FileNotFoundError
        If a file is missing (run ``make results``).
    """
    sources = entry_sources(entry, results)
    missing = [p for p in sources if not p.is_file()] or (
        [] if sources else [results / entry.directory / "*" / "trials.csv"]
    )
    if missing:
        raise FileNotFoundError(
            f"{missing[0]} is missing: run `make results` (entry [{entry.name}])"
        )
    rows: list[dict[str, str]] = []
    for path in sources:
        if entry.table in VIEW_TABLES:
            rows.extend(read_rows(path, VIEW_COLUMNS))
            continue
        trials = read_rows(path, TRIAL_COLUMNS)
        if entry.table == "stop":
            manifest = path.parent / "experiment.json"
            info = json.loads(manifest.read_text("utf-8")) if manifest.is_file() else {}
            label = stop_label(info.get("settings") or {})
            trials = [{**r, STOP_RULE_COLUMN: label} for r in trials]
        rows.extend(trials)
    return rows


def render_entry(entry: TableEntry, results: Path) -> str:
    """The generated block of one entry: the table and a line naming its source.

    Raises
    ------
    FileNotFoundError
        If the entry's ``trials.csv`` is missing (run ``make results``).
    """
    trials = entry_trials(entry, results)
    table = RENDERERS[entry.table](trials, entry.views)
    file = "views.csv" if entry.table in VIEW_TABLES else "trials.csv"
    shown = f"{RESULTS.as_posix()}/{entry.directory}/" + (
        "*/trials.csv" if entry.table == "stop" else file
    )
    counted = (
        "Moves" if entry.table in VIEW_TABLES else f"{len(_ok_at(trials, entry.views))} trials,"
    )
    source = (
        f"{entry.description}. {counted} from `{shown}`; the commands are "
        f"`[{entry.name}]` in `{RESULTS.as_posix()}/runs.toml` (`make results`)."
    )
    return f"{table}\n\n{source}\n"


def replace_tables(text: str, blocks: Mapping[str, str]) -> str:
    """``text`` with every ``<!-- table:NAME -->`` block replaced by ``blocks[NAME]``.

    Raises
    ------
    ValueError
        If a marker names a table that ``blocks`` lacks, or a marker is not closed.
    """
    names = re.findall(r"<!-- table:([A-Za-z0-9_-]+) -->", text)
    closed = [m.group(2) for m in TABLE_BLOCK.finditer(text)]
    if names != closed:
        raise ValueError(f"unclosed table marker among {names}: every block ends <!-- /table -->")
    unknown = [n for n in names if n not in blocks]
    if unknown:
        raise ValueError(f"README names tables without results: {', '.join(unknown)}")
    return TABLE_BLOCK.sub(lambda m: f"{m.group(1)}{blocks[m.group(2)]}{m.group(4)}", text)


def render_readme(readme: Path, results: Path) -> tuple[str, str]:
    """``(current README text, README with its tables regenerated)``."""
    text = readme.read_text(encoding="utf-8")
    entries = load_manifest(results / "runs.toml")
    names = set(re.findall(r"<!-- table:([A-Za-z0-9_-]+) -->", text))
    blocks = {e.name: render_entry(e, results) for e in entries if e.name in names}
    return text, replace_tables(text, blocks)


def run_entry(entry: TableEntry) -> None:
    """Run an entry's commands (``applenbv`` = this interpreter's ``-m applenbv``).

    Raises
    ------
    subprocess.CalledProcessError
        If a command fails.
    """
    for command in entry.commands:
        argv = shlex.split(command)
        print(f"+ {command}", file=sys.stderr, flush=True)
        subprocess.run([sys.executable, "-m", "applenbv", *argv[1:]], check=True)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m applenbv.experiment.readme {run,render}``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m applenbv.experiment.readme")
    parser.add_argument("--readme", type=Path, default=README)
    parser.add_argument("--results", type=Path, default=RESULTS)
    sub = parser.add_subparsers(dest="action", required=True)
    run = sub.add_parser("run", help="rerun the commands of runs.toml")
    run.add_argument("names", nargs="*", help="entries to run (default: all)")
    render = sub.add_parser("render", help="regenerate the README's tables")
    render.add_argument("--check", action="store_true", help="exit 1 if the README is stale")
    args = parser.parse_args(argv)
    if args.action == "run":
        entries = load_manifest(args.results / "runs.toml")
        unknown = set(args.names) - {e.name for e in entries}
        if unknown:
            parser.error(f"unknown entries: {', '.join(sorted(unknown))}")
        for entry in entries:
            if not args.names or entry.name in args.names:
                run_entry(entry)
        return 0
    current, fresh = render_readme(args.readme, args.results)
    if args.check:
        if current != fresh:
            print(f"{args.readme}: tables differ from {args.results}", file=sys.stderr)
            return 1
        return 0
    args.readme.write_text(fresh, encoding="utf-8")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
