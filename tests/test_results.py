"""Result files: the PLY reads back, result.json is complete and strict, the PNGs are images."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from applenbv.episode import EpisodeConfig, EpisodeResult
from applenbv.geometry import fibonacci_directions, sphere_volume
from applenbv.metrics import MapSnapshot, evaluate
from applenbv.pipeline import AppleEstimate
from applenbv.records import StageTimes, ViewRecord
from applenbv.results import (
    result_document,
    write_json,
    write_ply,
)
from applenbv.viz.colors import APPLE_COLORS, OUTLIER_COLOR
from applenbv.world.scene import seed_scene
from applenbv.world.truth import scene_truth

PLY_TYPES = {"float": "<f4", "uchar": "u1", "int": "<i4", "double": "<f8"}


def read_ply(path: Path) -> tuple[dict[str, str], np.ndarray]:
    """A minimal binary-little-endian PLY reader: the header lines and the vertex records."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[0] == "ply"
    assert header[1] == "format binary_little_endian 1.0"
    count = next(int(line.split()[2]) for line in header if line.startswith("element vertex"))
    props = [line.split()[1:] for line in header if line.startswith("property")]
    dtype = np.dtype([(name, PLY_TYPES[kind]) for kind, name in props])
    assert len(data) - end == count * dtype.itemsize
    return {"count": str(count)}, np.frombuffer(data[end:], dtype=dtype)


def test_ply_round_trip_keeps_points_colours_and_labels(tmp_path: Path) -> None:
    """Written points, per-apple colours and labels are read back exactly (float32 positions)."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (500, 3))
    labels = rng.integers(-1, 12, 500)
    path = tmp_path / "points.ply"
    write_ply(path, points, labels)
    meta, vertices = read_ply(path)
    assert meta["count"] == "500"
    got = np.column_stack([vertices["x"], vertices["y"], vertices["z"]])
    np.testing.assert_allclose(got, points, atol=1e-6)
    np.testing.assert_array_equal(vertices["apple"], labels)
    colors = np.column_stack([vertices["red"], vertices["green"], vertices["blue"]])
    for label, color in zip(labels, colors, strict=True):
        expected = OUTLIER_COLOR if label < 0 else APPLE_COLORS[label % len(APPLE_COLORS)]
        assert tuple(color) == expected
    with pytest.raises(ValueError, match="one entry per point"):
        write_ply(path, points, labels[:-1])


def test_empty_ply_is_valid(tmp_path: Path) -> None:
    """No points still gives a well-formed file with zero vertices."""
    path = tmp_path / "empty.ply"
    write_ply(path, np.zeros((0, 3)), np.zeros(0, dtype=np.int64))
    meta, vertices = read_ply(path)
    assert meta["count"] == "0"
    assert len(vertices) == 0


def _fake_result() -> tuple[EpisodeResult, MapSnapshot]:
    """An episode result built by hand: the seed scene, two views (one failed), two apples."""
    scene = seed_scene()
    true_c = np.array([a.center for a in scene.apples])
    true_r = np.array([a.radius for a in scene.apples])
    dirs = fibonacci_directions(4000)
    pts = np.vstack(
        [c + r * dirs[dirs[:, 0] < 0] for c, r in zip(true_c[:2], true_r[:2], strict=True)]
    )
    labels = np.repeat([0, 1], len(pts) // 2)
    keys = np.floor(pts / 0.01).astype(np.int64)
    snap = MapSnapshot(keys=keys, centers=(keys + 0.5) * 0.01, point_means=pts, voxel_size_m=0.01)
    rot = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    view = ViewRecord(
        index=0,
        kind="start",
        camera_position=np.array([0.3, 0.0, 0.75]),
        camera_world_from_camera=rot,
        camera_target=None,
        apple=None,
        bin=None,
        clamped=False,
        reached=True,
        reason="ok",
        n_raw_points=1234,
        n_points_added=321,
        n_occupied=321,
        n_spheres=2,
        times=StageTimes(render_ms=100.0, perception_ms=5.0, integration_ms=2.0, fitting_ms=1.0),
    )
    failed = ViewRecord(
        index=1,
        kind="move",
        camera_position=np.array([0.3, 0.2, 0.4]),
        camera_world_from_camera=rot,
        camera_target=true_c[0],
        apple=0,
        bin=9,
        clamped=True,
        reached=False,
        reason="ik: unreachable",
        n_raw_points=0,
        n_points_added=0,
        n_occupied=321,
        n_spheres=2,
        times=StageTimes(selection_ms=float("nan"), ik_ms=30.0),
    )
    apples = tuple(
        AppleEstimate(
            center=true_c[i] + 0.001,
            diameter_m=2.0 * (float(true_r[i]) - 0.0005),
            volume_m3=sphere_volume(float(true_r[i]) - 0.0005),
            n_points=len(pts) // 2,
            rms_m=0.0004,
            bin_counts=np.arange(16, dtype=np.int64) + i,
        )
        for i in range(2)
    )
    result = EpisodeResult(
        scene=scene,
        planner="nbv",
        config=EpisodeConfig(max_views=3, seed=5),
        views=(view, failed),
        apples=apples,
        points=pts,
        labels=labels,
        voxel_map=None,  # type: ignore[arg-type]
        images=(np.full((12, 16, 3), 200, dtype=np.uint8), np.zeros((12, 16, 3), dtype=np.uint8)),
        stop_reason="max_views",
        wall_ms=1500.0,
        ground_truth=scene_truth(scene),
    )
    return result, snap


def test_result_json_has_the_documented_schema(tmp_path: Path) -> None:
    """Every field issue 5 names is present with the right shapes; NaN becomes null; strict JSON."""
    result, snap = _fake_result()
    metrics = evaluate(
        np.array([a.center for a in result.apples]),
        np.array([a.diameter_m for a in result.apples]),
        np.array([a.volume_m3 for a in result.apples]),
        result.ground_truth,
        snap,
    )
    doc = result_document(result, metrics, command="applenbv run")
    path = tmp_path / "result.json"
    write_json(path, doc)
    loaded = json.loads(path.read_text())
    assert (loaded["scene"], loaded["planner"], loaded["seed"]) == ("seed", "nbv", 5)
    assert len(loaded["views"]) == 2
    for v in loaded["views"]:
        for key in (
            "camera_position",
            "camera_target",
            "reached",
            "n_points_added",
            "selection_ms",
        ):
            assert key in v
        assert set(v["times"]) == {
            "render_ms",
            "perception_ms",
            "integration_ms",
            "fitting_ms",
            "selection_ms",
            "obstacles_ms",
            "ik_ms",
            "motion_ms",
            "contacts_ms",
        }
    assert loaded["views"][1]["selection_ms"] is None  # NaN -> null
    assert loaded["views"][1]["reason"] == "ik: unreachable"
    assert loaded["views"][0]["camera_target"] is None
    assert len(loaded["apples"]) == 2
    for a in loaded["apples"]:
        assert len(a["center"]) == 3
        assert a["volume_m3"] == pytest.approx(math.pi / 6 * a["diameter_m"] ** 3)
        assert (a["model"], a["diameter_ci_m"], a["volume_ci_m3"]) == ("sphere", None, None)
        assert len(a["bin_counts"]) == 16
    assert len(loaded["ground_truth"]) == 5
    truth = loaded["ground_truth"][0]
    assert truth["caliper_diameter_m"] == pytest.approx(2 * 0.0487)
    assert truth["volume_m3"] == pytest.approx(4 / 3 * math.pi * 0.0487**3)
    m = loaded["metrics"]
    for key in (
        "control_voxel_recall_mean",
        "diameter_error_mm_mean",
        "coverage_vs_control_mean",
        "surface_coverage_mean",
        "center_error_mm_mean",
        "volume_error_pct_abs_mean",
    ):
        assert key in m
    assert m["recall"] == pytest.approx(2 / 5)
    assert m["center_error_mm_mean"] == pytest.approx(math.sqrt(3.0))
    assert len(m["per_apple"]) == 5
    assert "surface_coverage" in loaded["definitions"]
    assert loaded["timing_summary"]["render_ms_total"] == pytest.approx(100.0)
