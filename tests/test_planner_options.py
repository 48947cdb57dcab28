"""Planner settings from text (``--planner-option PLANNER:KEY=VALUE``): parsing, typing, errors,
and how a sweep carries them to its runs and records them."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from applenbv.experiment.cli import add_experiment_parser, spec_from_args
from applenbv.experiment.spec import ExperimentSpec, planner_config_for
from applenbv.experiment.tables import VIEW_COLUMNS, read_rows, write_rows
from applenbv.planners import GainConfig, NbvConfig, RandomConfig
from applenbv.planners.options import parse_option, with_options


def test_an_option_splits_at_the_first_colon_and_equals_sign() -> None:
    assert parse_option("nbv:min_bin_fill=0.5") == ("nbv", "min_bin_fill", "0.5")
    assert parse_option(" nbv-gain : rays = 16,12 ") == ("nbv-gain", "rays", "16,12")
    for bad in ("nbv", "nbv:min_bin_fill", ":x=1", "nbv:=1", "nbv:x="):
        with pytest.raises(ValueError, match="expected PLANNER:KEY=VALUE"):
            parse_option(bad)


def test_values_are_read_by_the_fields_type_and_nested_keys_reach_sub_configs() -> None:
    base = NbvConfig()
    config = with_options(
        base,
        [
            ("min_bin_fill", "0.5"),
            ("min_points_per_bin", "40"),
            ("safety.preferred_canopy_margin_m", "0.3"),
            ("safety.unknown_is_obstacle", "true"),
            ("reach.reach_m", "0.75"),
        ],
    )
    assert config.min_bin_fill == 0.5
    assert config.min_points_per_bin == 40
    assert config.safety.preferred_canopy_margin_m == 0.3
    assert config.safety.unknown_is_obstacle is True
    assert config.reach.reach_m == 0.75
    assert base == NbvConfig()  # the config given is not changed
    gain = with_options(GainConfig(), [("rays", "16,12"), ("workspace_min_m", "none")])
    assert gain.rays == (16, 12)
    assert gain.workspace_min_m is None
    assert (
        with_options(NbvConfig(min_bin_fill=0.5), [("min_bin_fill", "None")]).min_bin_fill is None
    )


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("nope", "1", "NbvConfig has no setting 'nope'; its settings: reach, standoff_m"),
        ("safety", "1", "'safety' is a group of settings"),
        ("safety.nope", "1", "MotionSafetyConfig has no setting 'nope'"),
        ("min_bin_fill.x", "1", "'min_bin_fill' is a single setting, not a group"),
        ("min_points_per_bin", "1.5", "'min_points_per_bin': expected an integer"),
        ("min_bin_fill", "lots", "'min_bin_fill': expected a number"),
        ("safety.unknown_is_obstacle", "maybe", "expected true or false"),
        ("safety.canopy_margin_m", "-1", "canopy_margin_m must be a finite distance >= 0"),
    ],
)
def test_a_bad_option_is_refused_naming_it(key: str, value: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        with_options(NbvConfig(), [(key, value)])


def test_a_tuple_option_needs_as_many_values_as_the_field() -> None:
    with pytest.raises(ValueError, match="'rays': expected 2 comma-separated values"):
        with_options(GainConfig(), [("rays", "16")])


def test_a_sweep_checks_its_options_and_gives_each_run_its_planners_own() -> None:
    spec = ExperimentSpec(
        scenes=("seed",),
        planners=("nbv", "random"),
        views=(2, 8),
        planner_options=(("nbv", "min_bin_fill", "0.5"), ("random", "moves", "3")),
    )
    runs = {run.planner: run for run in spec.runs()}
    assert runs["nbv"].planner_options == (("min_bin_fill", "0.5"),)
    assert planner_config_for("nbv", (2, 8), runs["nbv"].planner_options) == NbvConfig(
        min_bin_fill=0.5
    )
    # the sweep's own rule for random (moves = max(views)) comes first, the option wins
    assert planner_config_for("random", (2, 8), runs["random"].planner_options) == RandomConfig(
        moves=3
    )
    assert planner_config_for("nbv", (2, 8)) is None
    assert spec.settings()["planner_options"] == [
        ["nbv", "min_bin_fill", "0.5"],
        ["random", "moves", "3"],
    ]
    assert "planner_options" not in ExperimentSpec(("seed",), ("nbv",), (2,)).settings()
    with pytest.raises(ValueError, match="'nbv-gain' is not one of the planners of this sweep"):
        ExperimentSpec(("seed",), ("nbv",), (2,), planner_options=(("nbv-gain", "rays", "1,1"),))
    with pytest.raises(ValueError, match="nbv:min_bin_fill is given twice"):
        ExperimentSpec(
            ("seed",),
            ("nbv",),
            (2,),
            planner_options=(("nbv", "min_bin_fill", "0.5"), ("nbv", "min_bin_fill", "0.4")),
        )
    with pytest.raises(ValueError, match="NbvConfig has no setting 'rays'"):
        ExperimentSpec(("seed",), ("nbv",), (2,), planner_options=(("nbv", "rays", "1,1"),))


def test_the_command_line_repeats_the_option() -> None:
    parser = argparse.ArgumentParser()
    add_experiment_parser(parser.add_subparsers())
    args = parser.parse_args(
        [
            "experiment",
            "--planners",
            "nbv,nbv-gain",
            "--planner-option",
            "nbv:safety.preferred_canopy_margin_m=0.3",
            "--planner-option",
            "nbv-gain:safety.preferred_canopy_margin_m=0.3",
            "--out",
            "x",
        ]
    )
    spec = spec_from_args(args)
    assert spec.planner_options == (
        ("nbv", "safety.preferred_canopy_margin_m", "0.3"),
        ("nbv-gain", "safety.preferred_canopy_margin_m", "0.3"),
    )
    assert json.loads(json.dumps(spec.settings()))["planner_options"][1][0] == "nbv-gain"


def test_a_views_table_written_before_a_later_column_still_reads(tmp_path: Path) -> None:
    """views.csv files written before ``planning_margin_m`` existed (every committed result of
    2026-12) read with the column empty; a file with a column of no known version does not."""
    old_columns = [c for c in VIEW_COLUMNS if c != "planning_margin_m"]
    path = tmp_path / "views.csv"
    write_rows(path, [dict.fromkeys(old_columns, "1")], old_columns)
    (row,) = read_rows(path, VIEW_COLUMNS)
    assert row["planning_margin_m"] == ""
    assert row["collisions"] == "1"
    write_rows(path, [dict.fromkeys([*old_columns, "mystery"], "1")], [*old_columns, "mystery"])
    with pytest.raises(ValueError, match="written by another version"):
        read_rows(path, VIEW_COLUMNS)
    lacking = [c for c in old_columns if c != "collisions"]  # not a column added later
    write_rows(path, [dict.fromkeys(lacking, "1")], lacking)
    with pytest.raises(ValueError, match="written by another version"):
        read_rows(path, VIEW_COLUMNS)
