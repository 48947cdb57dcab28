"""The coverage ceiling (applenbv.experiment.ceiling): the best few of the control's views, exact
where every subset can be scored and bracketed by the greedy choice where not."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from applenbv._core import LABEL_APPLE, LABEL_OTHER, VoxelMap
from applenbv.experiment.ceiling import best_views, hit_keys, main


def _brute_force(covered: np.ndarray, weights: np.ndarray, moves: int) -> float:
    """The best value of the start row with any ``moves`` other rows, by trying them all."""
    rows = range(1, len(covered))
    return max(
        float(weights @ (covered[0] | covered[list(c)].any(axis=0)))
        for c in itertools.combinations(rows, moves)
    )


def test_the_exact_choice_beats_the_greedy_one_where_greedy_is_short_sighted() -> None:
    # items 0..5, all of weight 1; the start view covers nothing. Greedy takes A (4 items) and
    # then adds 1; B and C together cover all 6.
    a = [1, 1, 1, 1, 0, 0]
    b = [1, 1, 0, 0, 1, 0]
    c = [0, 0, 1, 1, 0, 1]
    covered = np.array([[0] * 6, a, b, c], dtype=bool)
    weights = np.ones(6)
    exact = best_views(covered, weights, 2)
    assert exact.exact
    assert exact.coverage == exact.upper == 6.0
    assert exact.views == (1, 2)  # B and C (candidate indices: A is 0)
    greedy = best_views(covered, weights, 2, exact_max_subsets=0)
    assert not greedy.exact
    assert greedy.views[0] == 0
    assert greedy.coverage == 5.0
    assert greedy.coverage <= 6.0 <= greedy.upper


@pytest.mark.parametrize("seed", range(12))
def test_the_best_is_exact_and_inside_the_greedy_bracket_on_random_covers(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_views, n_items = int(rng.integers(2, 9)), int(rng.integers(1, 40))
    covered = rng.random((1 + n_views, n_items)) < rng.uniform(0.05, 0.5)
    weights = rng.random(n_items)
    for moves in range(1, min(n_views, 4) + 1):
        best = _brute_force(covered, weights, moves)
        exact = best_views(covered, weights, moves)
        assert exact.exact
        assert exact.coverage == pytest.approx(best, abs=1e-12)
        assert len(set(exact.views)) == moves
        chosen = covered[0] | covered[[1 + v for v in exact.views]].any(axis=0)
        assert float(weights @ chosen) == pytest.approx(exact.coverage, abs=1e-12)
        bracket = best_views(covered, weights, moves, exact_max_subsets=0)
        if moves < n_views:
            assert not bracket.exact
        assert bracket.coverage <= best + 1e-12
        assert best <= bracket.upper + 1e-12


def test_no_views_is_the_start_view_and_more_than_all_takes_every_view() -> None:
    covered = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=bool)
    weights = np.array([0.5, 0.25, 0.25])
    assert best_views(covered, weights, 0).coverage == 0.5
    every = best_views(covered, weights, 5)
    assert every.coverage == 1.0
    assert every.views == (0, 1)


@pytest.mark.parametrize(
    ("covered", "weights", "moves", "match"),
    [
        (np.zeros((0, 3), dtype=bool), np.ones(3), 1, "covered"),
        (np.zeros((2, 3), dtype=bool), np.ones(2), 1, "weights"),
        (np.zeros((2, 3), dtype=bool), np.array([1.0, -1.0, 0.0]), 1, "non-negative"),
        (np.zeros((2, 3), dtype=bool), np.array([1.0, np.nan, 0.0]), 1, "finite"),
        (np.zeros((2, 3), dtype=bool), np.ones(3), -1, "moves"),
    ],
)
def test_bad_input_is_named(
    covered: np.ndarray, weights: np.ndarray, moves: int, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        best_views(covered, weights, moves)


@dataclass
class _Scan:
    points_in_world: np.ndarray
    labels: np.ndarray


def test_hit_keys_are_the_maps_keys_of_the_apple_points() -> None:
    # one point per voxel, 5 voxels apart, some on voxel faces and below zero; half are leaves
    rng = np.random.default_rng(3)
    voxel = 0.01
    grid = np.stack(
        np.meshgrid(np.arange(-3, 3), np.arange(-3, 3), np.arange(0, 4), indexing="ij"), axis=-1
    ).reshape(-1, 3)
    offsets = rng.random(grid.shape)
    offsets[::7] = 0.0  # exactly on the lower faces
    points = (grid * 5 + offsets) * voxel + np.array([0.8, 0.0, 0.5])
    labels = np.where(np.arange(len(points)) % 2 == 0, LABEL_APPLE, LABEL_OTHER).astype(np.uint8)
    voxel_map = VoxelMap(voxel)
    voxel_map.insert_scan(points, np.array([0.0, 0.0, 0.5]), labels=labels)
    keys = hit_keys(_Scan(points, labels), voxel)  # type: ignore[arg-type]
    np.testing.assert_array_equal(keys, voxel_map.occupied_keys(LABEL_APPLE))
    assert len(keys) == int(np.count_nonzero(labels == LABEL_APPLE))
    with pytest.raises(ValueError, match="voxel_size_m"):
        hit_keys(_Scan(points, labels), 0.0)  # type: ignore[arg-type]


@pytest.mark.slow
def test_the_seed_scenes_ceiling_rises_with_moves_and_every_view_covers_the_control(
    tmp_path: Path,
) -> None:
    out = tmp_path / "ceiling.json"
    assert main(["--scenes", "seed", "--moves", "1,2", "--json", str(out)]) == 0
    document = json.loads(out.read_text())
    assert document["command"].startswith("python -m applenbv.experiment.ceiling --scenes seed")
    (scene,) = document["scenes"]
    # the hit rule covers every control voxel: the union of the control's views is the control
    assert scene["all_views"] == pytest.approx(1.0, abs=1e-9)
    one, two = scene["choices"]
    assert one["exact"]
    assert two["exact"]
    assert scene["start_view"] <= one["coverage"] <= two["coverage"] <= scene["all_views"] + 1e-12
    assert one["coverage"] > scene["start_view"]  # the seed scene's start misses the back bins
    assert [len(p) for p in scene["chosen_positions_m"]] == [1, 2]
    assert [len(k) for k in scene["chosen_kinds"]] == [1, 2]
    kinds = [k.split(" ")[0] for ks in scene["chosen_kinds"] for k in ks]
    assert set(kinds) <= {"bin", "shell", "plane"}
    assert sum(document["summary"]["best_2_moves"]["kinds"].values()) == 2
    assert 0 < scene["counted_apples"] <= scene["apples"]
    assert document["summary"]["best_2_moves"]["mean"] == two["coverage"]


def test_the_command_line_refuses_bad_numbers(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main(["--scenes", "seed", "--moves", "0", "--json", str(tmp_path / "x.json")])
    with pytest.raises(SystemExit):
        main(["--scenes", "seed", "--workers", "0", "--json", str(tmp_path / "x.json")])
