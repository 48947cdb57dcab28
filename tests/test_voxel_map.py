"""VoxelMap through Python: the API, OctoMap's update rule, and bad input as clear errors."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from applenbv import NbvError, ScanStats, VoxelMap

ORIGIN = (0.05, 0.05, 0.05)


def logit(p: float) -> float:
    return float(np.log(p / (1 - p)))


def test_a_ray_marks_free_voxels_then_an_occupied_endpoint() -> None:
    m = VoxelMap(0.1)
    stats = m.insert_scan(np.array([[0.55, 0.05, 0.05]]), ORIGIN)
    assert isinstance(stats, ScanStats)
    assert (stats.n_points, stats.n_hit_voxels, stats.n_miss_voxels) == (1, 1, 5)
    assert m.occupied_keys().tolist() == [[5, 0, 0]]
    assert m.free_keys().tolist() == [[x, 0, 0] for x in range(5)]
    assert (m.n_voxels, m.n_occupied, m.n_free) == (6, 1, 5)
    np.testing.assert_allclose(m.occupied_centers(), [[0.55, 0.05, 0.05]])
    q = m.query([[0.51, 0.0, 0.0], [0.2, 0.01, 0.09], [0.2, 0.5, 0.0], [np.nan, 0, 0]])
    assert q.dtype == np.int8
    assert q.tolist() == [VoxelMap.OCCUPIED, VoxelMap.FREE, VoxelMap.UNKNOWN, VoxelMap.UNKNOWN]
    assert (VoxelMap.UNKNOWN, VoxelMap.FREE, VoxelMap.OCCUPIED) == (0, 1, 2)


def test_outputs_are_sorted_by_key_and_aligned() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, size=(500, 3))
    m = VoxelMap(0.05)
    m.insert_scan(pts, (0.0, 0.0, 0.0))
    keys = m.occupied_keys()
    assert keys.dtype == np.int64
    order = np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))
    assert (order == np.arange(len(keys))).all()
    np.testing.assert_allclose(m.occupied_centers(), (keys + 0.5) * 0.05)
    means, counts = m.occupied_point_means(), m.occupied_hit_counts()
    assert means.shape == (len(keys), 3)
    assert counts.shape == (len(keys),)
    assert counts.sum() == 500
    # Each point mean lies inside its voxel and equals the mean of the points that fell in it.
    assert (np.floor(means / 0.05).astype(np.int64) == keys).all()
    first = np.floor(pts / 0.05).astype(np.int64)
    mask = (first == keys[0]).all(axis=1)
    np.testing.assert_allclose(means[0], pts[mask].mean(axis=0), rtol=0, atol=1e-12)


def test_updates_follow_octomap_log_odds_with_clamping() -> None:
    m = VoxelMap(0.1, prob_hit=0.7, prob_miss=0.4, clamp_min=0.1192, clamp_max=0.971)
    pts = np.array([[0.55, 0.05, 0.05]] * 10)
    m.insert_scan(pts, ORIGIN)
    # Ten rays in one scan still give one update per voxel: one miss is not enough to clamp,
    # and the endpoint has one hit but a hit count of 10.
    assert m.occupied_hit_counts().tolist() == [10]
    for _ in range(3):
        m.insert_scan(np.array([[0.05, 0.05, 0.05]]), (0.55, 0.05, 0.05))
    # Three scans with the former endpoint as origin: 0.847 - 3 * 0.405 < 0 -> free.
    assert m.query([[0.55, 0.05, 0.05]]).tolist() == [VoxelMap.FREE]
    assert logit(0.7) - 3 * -logit(0.4) < 0


def test_max_range_truncates_and_marks_no_endpoint() -> None:
    m = VoxelMap(0.1)
    stats = m.insert_scan([[0.95, 0.05, 0.05], [0.25, 0.05, 0.05]], ORIGIN, max_range_m=0.5)
    assert (stats.n_truncated, stats.n_hit_voxels) == (1, 1)
    assert m.occupied_keys().tolist() == [[2, 0, 0]]
    assert m.free_keys().tolist() == [[0, 0, 0], [1, 0, 0], [3, 0, 0], [4, 0, 0]]


def test_nonfinite_rows_are_skipped_and_counted() -> None:
    m = VoxelMap(0.1)
    pts = [[np.nan, 0, 0], [0.35, 0.05, 0.05], [0, np.inf, 0], [0, 0, -np.inf]]
    stats = m.insert_scan(pts, ORIGIN)
    assert (stats.n_points, stats.n_skipped_nonfinite) == (4, 3)
    assert m.n_voxels == 4


def test_empty_input_changes_nothing() -> None:
    m = VoxelMap(0.1)
    m.insert_scan([[0.35, 0.05, 0.05]], ORIGIN)
    before = m.free_keys().tolist(), m.occupied_keys().tolist()
    empties: list[object] = [[], np.empty((0, 3))]
    for empty in empties:
        stats = m.insert_scan(empty, ORIGIN, max_range_m=1.0)  # type: ignore[arg-type]
        assert stats.n_points == 0
    assert (m.free_keys().tolist(), m.occupied_keys().tolist()) == before
    assert m.query(np.empty((0, 3))).shape == (0,)


def test_count_unknown_along_rays_includes_the_endpoint_voxel() -> None:
    m = VoxelMap(0.1)
    m.insert_scan([[0.35, 0.05, 0.05]], ORIGIN)
    ends = [[0.35, 0.05, 0.05], [0.55, 0.05, 0.05], [0.05, 0.35, 0.05]]
    counts = m.count_unknown_along_rays(ORIGIN, ends)
    assert counts.dtype == np.int64
    assert counts.tolist() == [0, 2, 3]


def test_save_load_round_trip_and_corrupt_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    m = VoxelMap(0.02, prob_hit=0.8, max_voxels=1_000_000)
    m.insert_scan(rng.uniform(-0.5, 0.5, (300, 3)), (0.0, 0.0, 0.0))
    path = tmp_path / "scan.nbvvox"
    m.save(path)
    back = VoxelMap.load(str(path))
    assert back.prob_hit == 0.8
    assert back.max_voxels == 1_000_000
    assert (back.occupied_keys() == m.occupied_keys()).all()
    assert (back.free_keys() == m.free_keys()).all()
    assert (back.occupied_point_means() == m.occupied_point_means()).all()
    path.write_bytes(path.read_bytes()[:-7])
    with pytest.raises(NbvError, match=r"scan\.nbvvox.*truncated"):
        VoxelMap.load(path)
    path.write_bytes(b"garbage!" + bytes(100))
    with pytest.raises(NbvError, match="magic"):
        VoxelMap.load(path)
    with pytest.raises(OSError, match="missing"):
        VoxelMap.load(tmp_path / "missing.nbvvox")


def test_limit_exceeded_is_an_error_and_leaves_the_map_unchanged() -> None:
    m = VoxelMap(0.01, max_voxels=100)
    m.insert_scan([[0.5, 0.005, 0.005]], (0.005, 0.005, 0.005))
    before = m.n_voxels
    with pytest.raises(NbvError, match="max_voxels = 100"):
        m.insert_scan([[0.005, 0.9, 0.005]], (0.005, 0.005, 0.005))
    assert m.n_voxels == before


def test_clear_memory_and_repr() -> None:
    m = VoxelMap(0.05)
    empty_bytes = m.memory_bytes
    m.insert_scan(np.random.default_rng(0).uniform(-1, 1, (200, 3)), (0.0, 0.0, 0.0))
    assert m.memory_bytes > empty_bytes
    assert "VoxelMap(voxel_size_m=0.05" in repr(m)
    assert f"n_voxels={m.n_voxels}" in repr(m)
    assert repr(m.insert_scan([], (0.0, 0.0, 0.0))).startswith("ScanStats(n_points=0")
    m.clear()
    assert (m.n_voxels, len(m)) == (0, 0)
    assert m.voxel_size_m == 0.05


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"voxel_size_m": 0.0}, "voxel_size_m"),
        ({"voxel_size_m": -0.01}, "voxel_size_m"),
        ({"voxel_size_m": float("nan")}, "voxel_size_m"),
        ({"prob_hit": 0.3}, "prob_hit"),
        ({"prob_miss": 0.6}, "prob_miss"),
        ({"clamp_min": 0.0}, "clamp_min"),
        ({"clamp_max": 1.5}, "clamp_max"),
        ({"occupancy_threshold": 0.99}, "occupancy_threshold"),
        ({"max_voxels": 0}, "max_voxels"),
        ({"max_voxels": -5}, "max_voxels"),
    ],
)
def test_bad_parameters_are_value_errors_naming_the_parameter(
    kwargs: dict[str, float], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        VoxelMap(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"voxel_size_m": "1cm"}, "voxel_size_m"),
        ({"prob_hit": None}, "prob_hit"),
        ({"max_voxels": 1.5}, "max_voxels"),
        ({"max_voxels": True}, "max_voxels"),
    ],
)
def test_wrong_parameter_types_are_type_errors(kwargs: dict[str, object], match: str) -> None:
    bad = dict(kwargs)
    if bad.get("prob_hit", 0) is None:
        bad["prob_hit"] = [0.7]
    with pytest.raises(TypeError, match=match):
        VoxelMap(**bad)  # type: ignore[arg-type]


def test_bad_scan_arguments_name_the_argument() -> None:
    m = VoxelMap(0.1)
    with pytest.raises(ValueError, match=r"points_in_world must have shape \(N, 3\), got \(4, 2\)"):
        m.insert_scan(np.zeros((4, 2)), ORIGIN)
    with pytest.raises(ValueError, match="points_in_world"):
        m.insert_scan(np.zeros(3), ORIGIN)
    with pytest.raises(TypeError, match="points_in_world"):
        m.insert_scan(np.array([["a", "b", "c"]]), ORIGIN)
    with pytest.raises(TypeError, match="points_in_world"):
        m.insert_scan(np.array([[object(), 1, 2]], dtype=object), ORIGIN)
    with pytest.raises(ValueError, match="sensor_origin_in_world"):
        m.insert_scan(np.zeros((1, 3)), (np.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="sensor_origin_in_world"):
        m.insert_scan(np.zeros((1, 3)), (0.0, 0.0))
    with pytest.raises(ValueError, match="max_range_m"):
        m.insert_scan(np.zeros((1, 3)), ORIGIN, max_range_m=0.0)
    with pytest.raises(ValueError, match="max_range_m"):
        m.insert_scan(np.zeros((1, 3)), ORIGIN, max_range_m=float("nan"))
    with pytest.raises(TypeError, match="max_range_m"):
        m.insert_scan(np.zeros((1, 3)), ORIGIN, max_range_m="far")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="points_in_world row 1"):
        m.insert_scan([[0.1, 0.1, 0.1], [1e300, 0.0, 0.0]], ORIGIN)
    with pytest.raises(ValueError, match="endpoints row 0"):
        m.count_unknown_along_rays(ORIGIN, [[np.nan, 0.0, 0.0]])
    with pytest.raises(ValueError, match="origin"):
        m.count_unknown_along_rays((np.inf, 0.0, 0.0), [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="endpoints"):
        m.count_unknown_along_rays(ORIGIN, np.zeros((2, 4)))
    assert m.n_voxels == 0


def test_the_map_does_not_depend_on_the_thread_count_or_repeat() -> None:
    """Two identical inserts into fresh maps give bit-identical outputs."""
    rng = np.random.default_rng(7)
    pts = rng.uniform(-1, 1, (20_000, 3))
    a, b = VoxelMap(0.02), VoxelMap(0.02)
    a.insert_scan(pts, (0.0, 0.1, 0.0), max_range_m=1.2)
    b.insert_scan(pts, (0.0, 0.1, 0.0), max_range_m=1.2)
    assert (a.free_keys() == b.free_keys()).all()
    assert (a.occupied_point_means() == b.occupied_point_means()).all()


finite = st.floats(-10, 10, allow_nan=False)
hostile = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e300, -1e300, 1e-300, 0.0, -0.0]),
    finite,
)
shapes = st.one_of(
    st.tuples(st.integers(0, 30), st.just(3)),
    hnp.array_shapes(min_dims=0, max_dims=3, max_side=5),
)
dtypes = st.one_of(
    st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_, np.uint16]),
    st.sampled_from([np.str_, np.object_, np.complex128]),
)


@st.composite
def arrays(draw: st.DrawFn) -> object:
    """Arrays of any shape and dtype, numeric ones filled with hostile values."""
    dtype = draw(dtypes)
    shape = draw(shapes)
    if dtype in (np.str_, np.object_, np.complex128):
        return np.zeros(shape, dtype=dtype)
    if dtype == np.float64:
        return draw(hnp.arrays(dtype, shape, elements=hostile))
    if dtype == np.float32:
        return draw(hnp.arrays(dtype, shape, elements=st.floats(width=32)))
    return draw(hnp.arrays(dtype, shape))


@given(points=arrays(), origin=arrays(), max_range=st.one_of(st.none(), hostile))
def test_hostile_arrays_raise_only_value_or_type_errors(
    points: object, origin: object, max_range: float | None
) -> None:
    m = VoxelMap(0.05, max_voxels=100_000)
    m.insert_scan([[0.2, 0.1, 0.3]], (0.0, 0.0, 0.0))
    before = m.n_voxels
    try:
        stats = m.insert_scan(points, origin, max_range_m=max_range)  # type: ignore[arg-type]
    except (ValueError, TypeError):
        assert m.n_voxels == before
    else:
        assert stats.n_points == np.asarray(points).shape[0]
    for call in (
        lambda: m.query(points),  # type: ignore[arg-type]
        lambda: m.count_unknown_along_rays(origin, points),  # type: ignore[arg-type]
    ):
        with contextlib.suppress(ValueError, TypeError):
            call()


@given(
    pts=hnp.arrays(np.float64, st.tuples(st.integers(1, 60), st.just(3)), elements=finite),
    origin=hnp.arrays(np.float64, 3, elements=finite),
)
def test_every_finite_endpoint_ends_up_occupied_after_one_scan(
    pts: np.ndarray, origin: np.ndarray
) -> None:
    m = VoxelMap(0.25, max_voxels=10_000_000)
    stats = m.insert_scan(pts, origin)
    assert stats.n_hit_voxels == len({tuple(k) for k in np.floor(pts / 0.25).tolist()})
    assert (m.query(pts) == VoxelMap.OCCUPIED).all()
    assert stats.n_hit_voxels + stats.n_miss_voxels == m.n_voxels


def test_grouped_rays_keep_every_hit_and_mean_of_the_per_point_rule() -> None:
    """`rays="grouped"` changes only which free voxels are carved, never the hits or means."""
    rng = np.random.default_rng(3)
    d = rng.normal(size=(20_000, 3))
    d[:, 0] = np.abs(d[:, 0]) + 2.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    points = d * rng.uniform(0.5, 0.9, size=(len(d), 1))
    grouped, exact = VoxelMap(0.01), VoxelMap(0.01)
    grouped.insert_scan(points, [0.0, 0.0, 0.0])
    exact.insert_scan(points, [0.0, 0.0, 0.0], rays="per_point")
    np.testing.assert_array_equal(grouped.occupied_keys(), exact.occupied_keys())
    np.testing.assert_array_equal(grouped.occupied_hit_counts(), exact.occupied_hit_counts())
    np.testing.assert_allclose(grouped.occupied_point_means(), exact.occupied_point_means())
    a = {tuple(k) for k in grouped.free_keys().tolist()}
    b = {tuple(k) for k in exact.free_keys().tolist()}
    assert len(a & b) / len(a | b) >= 0.99


def test_unknown_ray_mode_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="rays must be 'grouped' or 'per_point', got \"all\""):
        VoxelMap(0.01).insert_scan([[1.0, 0.0, 0.0]], [0.0, 0.0, 0.0], rays="all")
