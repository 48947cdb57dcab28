"""The CSV tables of a sweep: their columns and how rows are written and read back.

One list of fields feeds each table: the per-apple columns of ``apples.csv`` are
:data:`applenbv.metrics.APPLE_METRIC_FIELDS` (the same keys as result.json's ``per_apple``), the
averaged columns of ``trials.csv`` and ``curves.csv`` are :data:`applenbv.metrics.MEAN_FIELDS`
and the timings are :data:`applenbv.records.STAGES`.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from applenbv.experiment.spec import TrialKey
from applenbv.metrics import APPLE_METRIC_FIELDS, MEAN_FIELDS
from applenbv.records import STAGES

__all__ = [
    "ADDED_COLUMNS",
    "APPLE_COLUMNS",
    "CONTROL_COLUMNS",
    "KEY_COLUMNS",
    "RUN_KEY_COLUMNS",
    "TIMING_COLUMNS",
    "TRIAL_COLUMNS",
    "VIEW_COLUMNS",
    "Row",
    "append_rows",
    "format_value",
    "read_rows",
    "run_key",
    "sort_key",
    "trial_key",
    "write_rows",
]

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
    "collisions",
    "stop_reason",
    "n_occupied",
    "n_true",
    "n_unobservable",
    "n_estimated",
    "n_matched",
    "n_matched_observable",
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
#: Columns of ``apples.csv``: the trial key, the truth's size, then every per-apple metric.
APPLE_COLUMNS: tuple[str, ...] = (
    *KEY_COLUMNS,
    "true_volume_m3",
    "true_caliper_diameter_m",
    "detected",
    *APPLE_METRIC_FIELDS,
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
    "collisions",
    "planning_margin_m",
    "planning_ends_exempt_m",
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
#: Columns added to the tables after results were first committed (the ``obstacles`` and
#: ``contacts`` stages of :data:`~applenbv.records.STAGES`, the views' ``planning_margin_m`` and
#: ``planning_ends_exempt_m``):
#: :func:`read_rows` still reads a file without some of them (they read empty), so an older
#: output directory resumes and reports.
ADDED_COLUMNS: frozenset[str] = frozenset(
    {
        *(
            f"{stage}_ms{suffix}"
            for stage in ("obstacles", "contacts")
            for suffix in ("", "_total")
        ),
        "planning_margin_m",
        "planning_ends_exempt_m",
    }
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


def format_value(value: object) -> str:
    """A CSV cell: ``""`` for None/NaN, ``repr`` for floats (round-trips bit for bit)."""
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return str(int(value))
    if isinstance(value, float | np.floating):
        number = float(value)
        return "" if math.isnan(number) else repr(number)
    if isinstance(value, int | np.integer):
        return str(int(value))
    return " ".join(str(value).split())


def read_rows(path: Path, columns: Sequence[str]) -> list[dict[str, str]]:
    """The complete rows of a CSV file (rows cut short by an interruption are dropped).

    A file without some of :data:`ADDED_COLUMNS` (written before they existed) reads with
    those columns empty.

    Raises
    ------
    ValueError
        If the file has other columns (written by another version).
    """
    if not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        found = list(reader.fieldnames or [])
        missing = [c for c in columns if c not in found]
        if not found or [c for c in columns if c in found] != found or set(missing) - ADDED_COLUMNS:
            raise ValueError(
                f"{path} has columns {reader.fieldnames}, expected {list(columns)}: it was "
                "written by another version; use a new --out"
            )
        rows = [row for row in reader if None not in row.values() and None not in row]
    if not missing:
        return rows
    return [{c: row.get(c, "") for c in columns} for row in rows]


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


def _drop_partial_line(path: Path) -> bool:
    """Cut a file back to its last complete line; returns whether anything is left.

    A write that was cut short (a full disk, a killed process) leaves a last line without its
    newline; appending after it would glue the next row onto the fragment.
    """
    with open(path, "rb+") as handle:
        size = handle.seek(0, os.SEEK_END)
        if size == 0:
            return False
        handle.seek(size - 1)
        if handle.read(1) == b"\n":
            return True
        handle.seek(0)
        data = handle.read()
        keep = data.rfind(b"\n") + 1
        handle.truncate(keep)
        return keep > 0


def append_rows(path: Path, rows: Sequence[Row], columns: Sequence[str]) -> None:
    """Append rows to a CSV file in one write (the header first if the file is new or empty).

    A partial last line left by an earlier write that failed part-way (e.g. a full disk) is
    dropped first, so every line stays a complete row; the rows of that write were never
    recorded, so their trials run again on the next resume.
    """
    new = not path.is_file() or not _drop_partial_line(path)
    with open(path, "a", encoding="utf-8", newline="") as handle:
        handle.write(_csv_text(rows, columns, header=new))
        handle.flush()


def sort_key(row: dict[str, str], columns: Sequence[str]) -> tuple[object, ...]:
    """A sort key of a row by ``columns``: numbers numerically, then text."""
    out: list[object] = []
    for column in columns:
        text = row.get(column, "")
        try:
            out.append((0, float(text), ""))
        except ValueError:
            out.append((1, 0.0, text))
    return tuple(out)


def trial_key(row: dict[str, str]) -> TrialKey:
    """The :data:`~applenbv.experiment.spec.TrialKey` of a ``trials.csv`` row."""
    return (
        row["planner"],
        int(row["views"]),
        row["scene"],
        float(row["leaf_density"]),
        int(row["seed"]),
    )


def run_key(row: dict[str, str] | Row) -> tuple[str, str, float, int]:
    """``(planner, scene, leaf_density, seed)`` of a row: the run it belongs to."""
    return (
        str(row["planner"]),
        str(row["scene"]),
        float(row["leaf_density"]),
        int(row["seed"]),
    )
