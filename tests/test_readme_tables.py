"""README tables come from committed results files (docs/results), never typed by hand."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from applenbv.experiment.readme import (
    STOP_RULE_COLUMN,
    densities_table,
    entry_sources,
    entry_trials,
    load_manifest,
    paired_table,
    planners_table,
    render_entry,
    render_readme,
    replace_tables,
    stop_table,
)
from applenbv.experiment.tables import TRIAL_COLUMNS, format_value
from experiment_synthetic import synthetic_sweep

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results"


def _trial(planner: str, **values: float) -> dict[str, str]:
    row: dict[str, object] = {"planner": planner, "views": 3, "status": "ok"}
    row.update(values)
    return {c: format_value(row.get(c)) for c in TRIAL_COLUMNS}


def test_planners_table_averages_trials_and_takes_the_slowest_selection() -> None:
    """Two nbv trials and one random trial: means per planner, the max of the selection
    maxima, collisions per 100 moves over all of a planner's moves, nbv first; a 2-move trial
    is left out."""
    trials = [
        _trial("random", recall=1.0, precision=0.5, control_voxel_recall_mean=0.5),
        _trial(
            "nbv",
            recall=1.0,
            precision=1.0,
            control_voxel_recall_mean=0.8,
            surface_coverage_mean=0.7,
            center_error_mm_mean=0.02,
            diameter_error_mm_mean=-0.2,
            diameter_error_mm_abs_mean=0.5,
            diameter_in_ci95_mean=1.0,
            volume_error_pct_abs_mean=1.0,
            collisions=1,
            n_moves=3,
            selection_ms_max=0.4,
        ),
        _trial(
            "nbv",
            recall=0.5,
            precision=1.0,
            control_voxel_recall_mean=0.9,
            surface_coverage_mean=0.8,
            center_error_mm_mean=0.04,
            diameter_error_mm_mean=-0.4,
            diameter_error_mm_abs_mean=1.5,
            diameter_in_ci95_mean=0.5,
            volume_error_pct_abs_mean=2.0,
            collisions=0,
            n_moves=1,
            selection_ms_max=0.9,
        ),
        {**_trial("nbv", recall=0.0), "views": "2"},
    ]
    lines = planners_table(trials, 3).splitlines()
    assert lines[0].startswith("| planner | trials | recall / precision | control voxel recall")
    assert lines[2] == (
        "| `nbv` | 2 | 0.750 / 1.000 | 0.850 | 0.750 | 0.030 mm | -0.300 mm | 1.000 mm | 0.75 "
        "| 1.50 % | 25.00 | 0.90 ms |"
    )
    assert lines[3] == "| `random` | 1 | 1.000 / 0.500 | 0.500 | - | - | - | - | - | - | - | - |"
    assert len(lines) == 4


def test_densities_table_has_one_row_per_density_and_planner_with_a_ci() -> None:
    """The synthetic sweep (3 planners x 2 densities): 6 rows, density-major, nbv first, each
    coverage with a bracketed interval around its mean."""
    data = synthetic_sweep()
    trials = [
        {**r, "control_voxel_recall_mean": r["coverage_vs_control_mean"]} for r in data["trials"]
    ]
    lines = densities_table(trials, 3).splitlines()[2:]
    assert len(lines) == 6
    assert [line.split(" | ")[0] for line in lines[:3]] == [
        "| `nbv`",
        "| `random`",
        "| `random-view`",
    ]
    assert [line.split(" | ")[2] for line in lines] == ["0"] * 3 + ["0.3"] * 3
    for line in lines:
        mean, low, high = map(float, re.findall(r"(\d\.\d+) \[(\d\.\d+), (\d\.\d+)\]", line)[0])
        assert low <= mean <= high


def test_stop_table_compares_each_stop_rule_with_the_planners_own_stop() -> None:
    """Two nbv trials per rule: the confident rule's mean moves and how many fewer than the
    planner stop's (5 of 8 -> 38 % fewer), the stop reasons counted, the errors averaged."""
    trials = [
        {**_trial("nbv", n_moves=8, diameter_error_mm_abs_mean=1.0, recall=1.0), "views": "8"},
        {**_trial("nbv", n_moves=8, diameter_error_mm_abs_mean=1.2, recall=1.0), "views": "8"},
        {**_trial("nbv", n_moves=4, diameter_error_mm_abs_mean=1.1, recall=1.0), "views": "8"},
        {**_trial("nbv", n_moves=6, diameter_error_mm_abs_mean=1.3, recall=0.5), "views": "8"},
    ]
    for row, rule, reason in zip(
        trials,
        ["planner", "planner", "confident < 8.5 mm", "confident < 8.5 mm"],
        ["max_views", "max_views", "confident", "confident"],
        strict=True,
    ):
        row[STOP_RULE_COLUMN] = rule
        row["stop_reason"] = reason
    trials[3]["stop_reason"] = "max_views"
    lines = stop_table(trials, 8).splitlines()
    assert lines[0].startswith("| planner | stop rule | trials | moves (budget 8) | fewer moves")
    assert lines[2] == (
        "| `nbv` | planner | 2 | 8.00 | - | max_views 2 | 1.100 mm | - | - | - | 1.000 |"
    )
    assert lines[3] == (
        "| `nbv` | confident < 8.5 mm | 2 | 5.00 | 38 % | confident 1, max_views 1 | 1.200 mm "
        "| - | - | - | 0.750 |"
    )


def test_stop_entry_reads_one_sweep_per_subdirectory(tmp_path: Path) -> None:
    """A stop entry renders from <directory>/*/trials.csv, each tagged with the stop rule of its
    experiment.json; without any sweep it says which files to make."""
    import json

    from applenbv.experiment.readme import TableEntry
    from applenbv.experiment.tables import write_rows

    entry = TableEntry("s", ("applenbv experiment",), "stop", "stop", 8, "d")
    with pytest.raises(FileNotFoundError, match=r"stop/\*/trials.csv is missing"):
        render_entry(entry, tmp_path)
    fill = {"stop": "planner", "planner_options": [["nbv", "min_bin_fill", "0.5"]]}
    for name, settings, moves in (
        ("fixed", {"stop": "planner"}, 8),
        ("confident", {"stop": "confident", "confident_width_m": 0.0085}, 5),
        ("fill", fill, 4),
    ):
        out = tmp_path / "stop" / name
        out.mkdir(parents=True)
        write_rows(
            out / "trials.csv", [{**_trial("nbv", n_moves=moves), "views": "8"}], TRIAL_COLUMNS
        )
        (out / "experiment.json").write_text(json.dumps({"settings": settings}), "utf-8")
    rows = entry_trials(entry, tmp_path)
    assert sorted(r[STOP_RULE_COLUMN] for r in rows) == [
        "confident < 8.5 mm",
        "planner",
        "planner, min_bin_fill=0.5",
    ]
    block = render_entry(entry, tmp_path)
    assert "| `nbv` | confident < 8.5 mm | 1 | 5.00 | 38 % |" in block
    assert "| `nbv` | planner, min_bin_fill=0.5 | 1 | 4.00 | 50 % |" in block
    assert "3 trials, from `docs/results/stop/*/trials.csv`" in block


def test_margins_table_counts_each_episodes_first_moves_by_the_margin_they_were_planned_with(
    tmp_path: Path,
) -> None:
    """A margins entry renders from <directory>/views.csv: per planner the reached moves up to
    the view count of each episode (failed attempts and the start scan left out), split by the
    canopy margin each was planned with (largest first), with their true contacts."""
    from applenbv.experiment.readme import TableEntry
    from applenbv.experiment.tables import VIEW_COLUMNS, write_rows

    def view(scene: str, index: int, margin: object, hits: int, **extra: object) -> dict[str, str]:
        row: dict[str, object] = {
            "planner": "nbv",
            "scene": scene,
            "leaf_density": 0.0,
            "seed": 0,
            "index": index,
            "kind": "move",
            "reached": 1,
            "collisions": hits,
            "planning_margin_m": margin,
        }
        row.update(extra)
        return {c: format_value(row.get(c)) for c in VIEW_COLUMNS}

    rows = [
        view("a", 0, None, 0, kind="start"),
        view("a", 1, 0.3, 1),
        view("a", 2, 0.15, 0, reached=0),  # a failed attempt
        view("a", 3, 0.15, 2),
        view("a", 4, 0.3, 5),  # the third move: beyond views=2
        view("b", 1, 0.15, 1),
    ]
    (tmp_path / "m").mkdir()
    write_rows(tmp_path / "m" / "views.csv", rows, VIEW_COLUMNS)
    entry = TableEntry("margins", ("applenbv experiment",), "m", "margins", 2, "d")
    block = render_entry(entry, tmp_path)
    assert (
        "| planner | moves | planned at 0.30 m | their true contacts | planned at 0.15 m |" in block
    )
    assert "| `nbv` | 3 | 1 | 1 | 2 | 3 |" in block
    assert "d. Moves from `docs/results/m/views.csv`" in block
    # a move planned with the path's ends exempt is a column of its own, after its margin's
    rows[1] = view("a", 1, 0.3, 1, planning_ends_exempt_m=0.3)
    rows.append(view("b", 2, 0.3, 0))
    write_rows(tmp_path / "m" / "views.csv", rows, VIEW_COLUMNS)
    block = render_entry(entry, tmp_path)
    assert (
        "| planner | moves | planned at 0.30 m | their true contacts | planned at 0.30 m, "
        "0.30 m of the ends exempt | their true contacts | planned at 0.15 m |" in block
    )
    assert "| `nbv` | 4 | 1 | 0 | 1 | 1 | 2 | 3 |" in block


def test_paired_table_puts_the_higher_planner_first_and_pairs_trials_by_scene() -> None:
    """Three planners on four scenes: one row per pair, the one with the higher mean control
    voxel recall first, its differences paired by scene (not by row order) and counted by
    sign; a scene only one planner ran is not paired; two leaf densities are an error."""
    values = {
        "nbv": [0.50, 0.60, 0.70, 0.40],
        "nbv-gain": [0.55, 0.66, 0.69, 0.50],
        "random": [0.30, 0.20, 0.40],
    }
    trials = []
    for planner, vals in values.items():
        for scene, v in enumerate(vals):
            row = _trial(planner, control_voxel_recall_mean=v)
            trials.append(
                {**row, "scene": f"suite:orchard/{scene}", "seed": "0", "leaf_density": "0.0"}
            )
    trials.reverse()
    lines = paired_table(trials, 3).splitlines()
    assert lines[0].startswith("| pair | paired trials |")
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]
    assert [r[0] for r in rows] == [
        "`nbv-gain` vs `nbv`",
        "`nbv` vs `random`",
        "`nbv-gain` vs `random`",
    ]
    gain_nbv = rows[0]
    assert gain_nbv[1] == "4"
    assert gain_nbv[2].startswith("+0.050 [")  # (0.05 + 0.06 - 0.01 + 0.10) / 4
    assert gain_nbv[3] == "3 / 1 / 0"
    assert rows[1][1] == "3"
    assert rows[1][3] == "3 / 0 / 0"
    other = {**trials[0], "leaf_density": "0.3"}
    with pytest.raises(ValueError, match="one leaf density"):
        paired_table([*trials, other], 3)


def test_replace_tables_rewrites_only_the_marked_blocks() -> None:
    """Text outside the markers is kept byte for byte; a marker without results or without its
    closing marker is an error that says so."""
    text = (
        "intro\n<!-- table:a -->\nold\n<!-- /table -->\nmiddle\n<!-- table:b -->\n<!-- /table -->\n"
    )
    out = replace_tables(text, {"a": "new a\n", "b": "new b\n"})
    assert out == (
        "intro\n<!-- table:a -->\nnew a\n<!-- /table -->\nmiddle\n<!-- table:b -->\nnew b\n"
        "<!-- /table -->\n"
    )
    with pytest.raises(ValueError, match="without results: b"):
        replace_tables(text, {"a": "x\n"})
    with pytest.raises(ValueError, match="unclosed table marker"):
        replace_tables("<!-- table:a -->\nold\n", {"a": "x\n"})


def test_manifest_errors_name_the_entry_and_the_field(tmp_path: Path) -> None:
    """A runs.toml entry without a field, or with an unknown table kind, is refused by name."""
    path = tmp_path / "runs.toml"
    path.write_text('[x]\ncommands = ["applenbv run"]\ndirectory = "x"\n', encoding="utf-8")
    with pytest.raises(ValueError, match=r"\[x\] lacks description, table, views"):
        load_manifest(path)
    path.write_text(
        '[x]\ncommands = ["applenbv run"]\ndirectory = "x"\ntable = "pie"\nviews = 3\n'
        'description = "d"\n',
        encoding="utf-8",
    )
    with pytest.raises(ValueError, match=r"\[x\].table must be one of planners, densities"):
        load_manifest(path)


def test_every_command_of_the_manifest_is_an_applenbv_command_that_parses() -> None:
    """Each command of docs/results/runs.toml parses with the real command line."""
    import shlex

    from applenbv.cli import build_parser

    parser = build_parser()
    for entry in load_manifest(RESULTS / "runs.toml"):
        for command in entry.commands:
            args = parser.parse_args(shlex.split(command)[1:])
            assert args.command == "experiment"
            base = Path("docs/results") / entry.directory
            if entry.table == "stop":  # one sweep per stop rule, in subdirectories
                assert Path(args.out).parent == base
            else:
                assert Path(args.out) == base


def test_readme_tables_equal_what_the_committed_files_give() -> None:
    """Every README table block equals its rendering from docs/results, and every entry whose
    results are committed has its block in the README."""
    current, fresh = render_readme(README, RESULTS)
    assert current == fresh, "README tables are stale: run `make results` or the render step"
    committed = [
        e.name
        for e in load_manifest(RESULTS / "runs.toml")
        if any(p.is_file() for p in entry_sources(e, RESULTS))
    ]
    marked = re.findall(r"<!-- table:([A-Za-z0-9_-]+) -->", current)
    assert sorted(set(committed) - set(marked)) == []
