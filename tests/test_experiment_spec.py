"""The experiment grid, its command line and the CSV plumbing (no simulator)."""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import pytest

from applenbv.experiment.cli import add_experiment_parser, spec_from_args
from applenbv.experiment.progress import Progress, format_duration
from applenbv.experiment.spec import ExperimentSpec, parse_floats, parse_ints, parse_scenes
from applenbv.experiment.tables import (
    ADDED_COLUMNS,
    TRIAL_COLUMNS,
    VIEW_COLUMNS,
    append_rows,
    format_value,
    read_rows,
    write_rows,
)


def test_parse_scenes_expands_ranges_keeps_order_and_drops_duplicates(tmp_path: Path) -> None:
    """``generated:A-B`` is inclusive; a file path is kept; repeats appear once."""
    scene = tmp_path / "tree.toml"
    scene.write_text('name = "t"\n', encoding="utf-8")
    specs = parse_scenes(f"seed, generated:2-4,{scene},generated:3")
    assert specs == ("seed", "generated:2", "generated:3", "generated:4", str(scene))


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "comma-separated"),
        ("seed,,generated:1", "comma-separated"),
        ("generated:5-2", "A <= B"),
        ("generated:x", "not generated:N"),
        ("nowhere.toml", "no such file"),
    ],
)
def test_parse_scenes_rejects_bad_items(text: str, fragment: str) -> None:
    """Each malformed scene list is a ValueError that names the problem."""
    with pytest.raises(ValueError, match=fragment):
        parse_scenes(text)


def test_number_lists() -> None:
    """Lists are sorted and unique; bad items are named in the error."""
    assert parse_ints("3,2,3", "views") == (2, 3)
    assert parse_floats("0.3,0,0.15", "leaf-density") == (0.0, 0.15, 0.3)
    with pytest.raises(ValueError, match=r"views: .* got 'two'"):
        parse_ints("1,two", "views")
    with pytest.raises(ValueError, match=r"views: .* got -1"):
        parse_ints("-1", "views")
    with pytest.raises(ValueError, match=r"leaf-density: .* got 'nan'"):
        parse_floats("nan", "leaf-density")


def test_paired_design_every_planner_on_every_cell_with_the_same_seed() -> None:
    """Every (scene, density, seed) cell has one run per planner with identical seeds; the
    seed scene is only run at density 0 and the skipped pairs are listed."""
    spec = ExperimentSpec(
        scenes=("seed", "generated:0", "generated:1"),
        planners=("nbv", "random", "random-view"),
        views=(3, 2),
        leaf_densities=(0.0, 0.3),
        seed=7,
        repeats=2,
    )
    runs = spec.runs()
    cells = {r.cell for r in runs}
    assert len(cells) == (1 + 2 * 2) * 2
    for cell in cells:
        assert sorted(r.planner for r in runs if r.cell == cell) == ["nbv", "random", "random-view"]
    assert {r.seed for r in runs} == {7, 8}
    assert all(r.views == (2, 3) and r.max_views == 3 for r in runs)
    assert ("seed", 0.3, 7) not in cells
    assert spec.skipped() == [("seed", 0.3)]
    keys = [k for r in runs for k in r.trial_keys()]
    assert len(keys) == len(set(keys)) == 2 * len(runs)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"planners": ("nbv", "best")}, "unknown planner 'best'"),
        ({"planners": ("nbv", "nbv")}, "duplicates"),
        ({"views": ()}, "views"),
        ({"leaf_densities": (4.0,)}, r"leaf_densities: expected numbers in \[0, 3\]"),
        ({"repeats": 0}, "repeats"),
        ({"image_size": (4, 4)}, "image_size"),
        ({"stop": "early"}, "stop: expected one of planner, confident, got 'early'"),
        ({"confident_width_m": 0.0}, "confident_width_m: expected a finite number > 0"),
        ({"confident_width_m": float("nan")}, "confident_width_m"),
        ({"confident_width_m": True}, "confident_width_m"),
    ],
)
def test_bad_grids_are_rejected(kwargs: dict[str, object], fragment: str) -> None:
    """Bad grid values raise ValueError naming the field."""
    base: dict[str, object] = {"scenes": ("seed",), "planners": ("nbv",), "views": (1,)}
    base.update(kwargs)
    with pytest.raises(ValueError, match=fragment):
        ExperimentSpec(**base)  # type: ignore[arg-type]


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="applenbv")
    add_experiment_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_command_line_builds_the_spec() -> None:
    """The issue's example command line gives the grid it describes; --camera small is
    160x120."""
    args = _parse(
        [
            "experiment",
            "--scenes",
            "seed,generated:0-29",
            "--planners",
            "nbv,random,random-view",
            "--views",
            "2,3",
            "--leaf-density",
            "0,0.15,0.3",
            "--seed",
            "5",
            "--out",
            "x",
            "--camera",
            "small",
        ]
    )
    spec = spec_from_args(args)
    assert len(spec.scenes) == 31
    assert spec.planners == ("nbv", "random", "random-view")
    assert spec.views == (2, 3)
    assert spec.leaf_densities == (0.0, 0.15, 0.3)
    assert spec.image_size == (160, 120)
    assert len(spec.runs()) == 3 * (1 + 30 * 3)
    assert args.handler.__name__ == "run_experiment_command"


def test_stop_rule_reaches_every_run_and_the_settings() -> None:
    """--stop confident --confident-width-mm 8.5 gives every run the confident stop at 8.5 mm,
    and is a setting (a resumed sweep must share it); the default is the planner's stop."""
    args = _parse(
        [
            "experiment",
            "--scenes",
            "seed,generated:0-1",
            "--planners",
            "nbv,random",
            "--views",
            "8",
            "--stop",
            "confident",
            "--confident-width-mm",
            "8.5",
            "--out",
            "x",
        ]
    )
    spec = spec_from_args(args)
    assert spec.stop == "confident"
    assert spec.confident_width_m == pytest.approx(0.0085)
    assert {(r.stop, r.confident_width_m) for r in spec.runs()} == {
        ("confident", spec.confident_width_m)
    }
    assert spec.settings()["stop"] == "confident"
    assert spec.settings()["confident_width_m"] == spec.confident_width_m
    default = spec_from_args(_parse(["experiment", "--out", "x"]))
    assert (default.stop, default.confident_width_m) == ("planner", 0.0085)
    assert {r.stop for r in default.runs()} == {"planner"}


def test_command_line_rejects_bad_values(capsys: pytest.CaptureFixture[str]) -> None:
    """Bad flag values stop argparse with status 2; a bad list fails when the spec is built."""
    with pytest.raises(SystemExit) as info:
        _parse(["experiment", "--out", "x", "--workers", "0"])
    assert info.value.code == 2
    assert "expected a positive integer, got '0'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown planner"):
        spec_from_args(_parse(["experiment", "--out", "x", "--planners", "nbv,oracle"]))
    with pytest.raises(SystemExit) as info:
        _parse(["experiment", "--out", "x", "--stop", "never"])
    assert info.value.code == 2
    assert "invalid choice: 'never'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        _parse(["experiment", "--out", "x", "--confident-width-mm", "-1"])
    assert info.value.code == 2


def test_csv_round_trip_is_exact_and_drops_cut_rows(tmp_path: Path) -> None:
    """Floats survive write/read bit for bit (repr); None is empty; a row cut short by an
    interruption is dropped on reading; a file with other columns is refused."""
    path = tmp_path / "t.csv"
    value = 0.1 + 0.2
    write_rows(
        path, [{"planner": "nbv", "views": 2, "recall": value, "error": None}], TRIAL_COLUMNS
    )
    append_rows(path, [{"planner": "random", "views": 3}], TRIAL_COLUMNS)
    with open(path, "a", encoding="utf-8") as handle:
        handle.write("random-view,3,generated:1")
    rows = read_rows(path, TRIAL_COLUMNS)
    assert [r["planner"] for r in rows] == ["nbv", "random"]
    assert float(rows[0]["recall"]) == value
    assert rows[0]["error"] == ""
    assert format_value(float("nan")) == ""
    other = tmp_path / "o.csv"
    other.write_text("a,b\n1,2\n", encoding="utf-8")
    with pytest.raises(ValueError, match="use a new --out"):
        read_rows(other, TRIAL_COLUMNS)


def test_a_table_written_before_the_added_timing_columns_is_still_read(tmp_path: Path) -> None:
    """A file whose header is the current columns less ADDED_COLUMNS (the results committed
    before the obstacles and contacts stages and the views' planning margin and exempt ends)
    reads with those cells empty and every other cell as written; a file missing any other
    column is still refused."""
    assert {
        "obstacles_ms",
        "contacts_ms",
        "obstacles_ms_total",
        "contacts_ms_total",
        "planning_margin_m",
        "planning_ends_exempt_m",
    } == ADDED_COLUMNS
    for columns in (TRIAL_COLUMNS, VIEW_COLUMNS):
        assert ADDED_COLUMNS & set(columns)
        older = [c for c in columns if c not in ADDED_COLUMNS]
        path = tmp_path / "old.csv"
        path.write_text(
            ",".join(older) + "\n" + ",".join(str(i) for i in range(len(older))) + "\n",
            encoding="utf-8",
        )
        (row,) = read_rows(path, columns)
        assert list(row) == list(columns)
        assert [row[c] for c in older] == [str(i) for i in range(len(older))]
        assert all(row[c] == "" for c in ADDED_COLUMNS & set(columns))
        path.write_text(",".join(older[:-1]) + "\n", encoding="utf-8")
        with pytest.raises(ValueError, match="use a new --out"):
            read_rows(path, columns)


def test_progress_line_has_counts_and_eta() -> None:
    """After 2 of 4 items in 10 s the ETA is 10 s; a non-terminal stream gets one line each."""
    now = [100.0]
    stream = io.StringIO()
    progress = Progress(4, stream, unit="runs", clock=lambda: now[0])
    now[0] = 105.0
    progress.step("a")
    now[0] = 110.0
    progress.step("b", failed=True)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2
    assert "2/4 runs (50%)" in lines[1]
    assert "elapsed 10s ETA 10s failed 1" in lines[1]
    assert lines[1].endswith("b FAILED")
    assert format_duration(3725) == "1h02m"
    assert format_duration(187) == "3m07s"


def test_batches_keep_cells_whole_and_in_order() -> None:
    """Runs are batched by (scene, density) cell: every planner of a cell is in one batch,
    each batch has at most the asked number of cells, and the order is kept."""
    from applenbv.experiment.sweep import _batches

    spec = ExperimentSpec(
        scenes=tuple(f"generated:{i}" for i in range(5)),
        planners=("nbv", "random"),
        views=(1,),
        leaf_densities=(0.0, 0.3),
    )
    runs = spec.runs()
    batches = _batches(runs, 4)
    assert [len(b) for b in batches] == [8, 8, 4]
    assert [r for b in batches for r in b] == runs
    for batch in batches:
        assert len({(r.scene, r.leaf_density) for r in batch}) <= 4
    cells = [{(r.scene, r.leaf_density) for r in b} for b in batches]
    assert not (cells[0] & cells[1])
    assert not (cells[1] & cells[2])


def test_the_stream_hands_out_each_control_once_and_a_batch_ahead_of_its_runs() -> None:
    """One stream of tasks: the controls of the first two batches, then the runs of the first,
    the controls of the third, the runs of the second, ...; every run once, in order, after
    the control of its cell; without controls, the runs alone."""
    from applenbv.experiment.runner import ControlTask
    from applenbv.experiment.spec import RunSpec
    from applenbv.experiment.sweep import _batches, _stream

    spec = ExperimentSpec(
        scenes=tuple(f"generated:{i}" for i in range(5)),
        planners=("nbv", "random"),
        views=(1,),
        leaf_densities=(0.0, 0.3),
    )
    batches = _batches(spec.runs(), 4)
    tasks = _stream(spec, batches)
    kinds = ["C" if isinstance(t, ControlTask) else "R" for t in tasks]
    assert "".join(kinds) == "C" * 8 + "R" * 8 + "C" * 2 + "R" * 8 + "R" * 4
    runs = [t for t in tasks if isinstance(t, RunSpec)]
    assert runs == spec.runs()
    controls = [(t.scene, t.leaf_density) for t in tasks if isinstance(t, ControlTask)]
    assert sorted(controls) == sorted({(r.scene, r.leaf_density) for r in runs})
    assert len(set(controls)) == len(controls) == 10
    for i, task in enumerate(tasks):
        if isinstance(task, RunSpec):
            assert (task.scene, task.leaf_density) in controls[: kinds[:i].count("C")]
    no_control = ExperimentSpec(
        scenes=spec.scenes, planners=spec.planners, views=(1,), use_control=False
    )
    assert _stream(no_control, _batches(no_control.runs(), 4)) == no_control.runs()
    assert _stream(spec, []) == []


def test_progress_show_redraws_the_line_without_counting() -> None:
    """``show`` prints the current count with a note (a control finished between two runs)."""
    stream = io.StringIO()
    progress = Progress(2, stream, unit="runs", clock=lambda: 0.0)
    progress.show("control generated:0 d=0 done")
    progress.step("a")
    lines = stream.getvalue().splitlines()
    assert "0/2 runs" in lines[0]
    assert lines[0].endswith("| control generated:0 d=0 done")
    assert "1/2 runs" in lines[1]


def test_a_sweep_lets_random_run_its_views_and_leaves_other_planners_default() -> None:
    """A sweep with 8 views lets ``random`` make 8 moves; every other planner keeps its defaults
    (no config: the control's settings and cache key never see the sweep's views)."""
    from applenbv.experiment.runner import planner_config_for
    from applenbv.planners import RandomConfig

    eight = planner_config_for("random", (2, 8))
    assert isinstance(eight, RandomConfig)
    assert eight.moves == 8
    assert planner_config_for("random", (1, 2)) == RandomConfig()
    assert planner_config_for("nbv", (2, 8)) is None
    assert planner_config_for("control", (2, 8)) is None


def test_control_key_depends_on_scene_voxel_size_and_control_config_only() -> None:
    """The cache key of a control reference changes with the scene, the voxel size and the
    ControlConfig (its own seed included) -- it has no episode seed, planner or view count."""
    import inspect

    from applenbv.control import control_key
    from applenbv.planners import ControlConfig
    from applenbv.world.generator import generate_scene
    from applenbv.world.scene import seed_scene

    base = control_key(seed_scene(), voxel_size_m=0.01, config=ControlConfig())
    assert base == control_key(seed_scene(), voxel_size_m=0.01, config=ControlConfig())
    assert base != control_key(generate_scene(1), voxel_size_m=0.01, config=ControlConfig())
    assert base != control_key(seed_scene(), voxel_size_m=0.005, config=ControlConfig())
    assert base != control_key(seed_scene(), voxel_size_m=0.01, config=ControlConfig(seed=1))
    assert set(inspect.signature(control_key).parameters) == {"scene", "voxel_size_m", "config"}
