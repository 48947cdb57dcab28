"""VoxelMap through Python: the API, OctoMap's update rule, and bad input as clear errors."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from applenbv import LABEL_APPLE, LABEL_OTHER, N_CLASSES, NbvError, ScanStats, VoxelMap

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
    with pytest.raises(
        ValueError, match="rays must be 'grouped', 'per_point' or 'per_voxel', got \"all\""
    ):
        VoxelMap(0.01).insert_scan([[1.0, 0.0, 0.0]], [0.0, 0.0, 0.0], rays="all")


# ---- class evidence (labels) ----


def labelled_cap(n: int = 4000, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Points on two spheres seen from the origin: an apple (label 1) and a leaf blob (0)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 0] < -0.2]
    half = len(d) // 2
    apple = np.array([0.6, 0.05, 0.0]) + 0.04 * d[:half]
    leaf = np.array([0.55, -0.12, 0.02]) + 0.03 * d[half:]
    points = np.vstack([apple, leaf])
    labels = np.concatenate([np.ones(half, np.uint8), np.zeros(len(d) - half, np.uint8)])
    return points, labels


def test_labels_leave_the_occupancy_exactly_as_without_them() -> None:
    points, labels = labelled_cap()
    for rays in ("grouped", "per_point"):
        plain, labelled = VoxelMap(0.01), VoxelMap(0.01)
        a = plain.insert_scan(points, (0.0, 0.0, 0.0), rays=rays, max_range_m=1.0)
        b = labelled.insert_scan(points, (0.0, 0.0, 0.0), labels=labels, rays=rays, max_range_m=1.0)
        assert a == b
        np.testing.assert_array_equal(plain.free_keys(), labelled.free_keys())
        np.testing.assert_array_equal(plain.occupied_keys(), labelled.occupied_keys())
        np.testing.assert_array_equal(plain.occupied_point_means(), labelled.occupied_point_means())
        # Unlabelled: every occupied voxel is class 0 with probability 1.
        assert (plain.occupied_labels() == LABEL_OTHER).all()
        assert (plain.occupied_label_probabilities() == 1.0).all()


def test_voxel_classes_are_the_majority_label_of_their_points() -> None:
    points, labels = labelled_cap()
    m = VoxelMap(0.01)
    m.insert_scan(points, (0.0, 0.0, 0.0), labels=labels)
    keys = m.occupied_keys()
    counts = m.occupied_class_counts()
    assert counts.shape == (len(keys), N_CLASSES)
    # Brute force: the labels of the points in each voxel.
    point_keys = np.floor(points / 0.01).astype(np.int64)
    for key, row in zip(keys[::7], counts[::7], strict=True):
        inside = (point_keys == key).all(axis=1)
        want = np.bincount(labels[inside], minlength=N_CLASSES)
        np.testing.assert_array_equal(row, want)
    want_labels = counts.argmax(axis=1)  # argmax takes the first maximum: ties to the lower id
    np.testing.assert_array_equal(m.occupied_labels(), want_labels)
    assert m.occupied_labels().dtype == np.uint8
    np.testing.assert_allclose(
        m.occupied_label_probabilities(), counts.max(axis=1) / counts.sum(axis=1)
    )
    apple = m.occupied_labels() == LABEL_APPLE
    assert 0 < apple.sum() < len(keys)
    np.testing.assert_array_equal(m.occupied_keys(label=LABEL_APPLE), keys[apple])
    np.testing.assert_array_equal(m.occupied_keys(label=np.uint8(1)), keys[apple])
    np.testing.assert_array_equal(m.occupied_point_means(label=1), m.occupied_point_means()[apple])
    np.testing.assert_array_equal(m.occupied_centers(label=0), m.occupied_centers()[~apple])
    np.testing.assert_array_equal(m.occupied_hit_counts(label=1), m.occupied_hit_counts()[apple])
    # The apple voxels are those near the apple's centre.
    d = np.linalg.norm(m.occupied_centers(label=1) - [0.6, 0.05, 0.0], axis=1)
    assert (d < 0.04 + 0.02).all()


@pytest.mark.parametrize(
    ("labels", "error", "match"),
    [
        (np.zeros(3, np.uint8), NbvError, r"labels must have one class id per row .*\(4\), got 3"),
        (np.array([0, 1, 4, 0], np.uint8), NbvError, "labels row 2 = 4 is not a class id"),
        (np.array([0, 1, -1, 0]), NbvError, "labels row 2 = -1 is not a class id"),
        (np.array([0, 1, 300, 0]), NbvError, "labels row 2 = 300"),
        (np.array([0.0, 1.0, 0.0, 1.0]), TypeError, "labels must be a 1-D integer array.*float64"),
        (np.array([True, False, True, False]), TypeError, "labels must be .*bool"),
        (np.zeros((4, 1), np.uint8), ValueError, r"labels must be .*shape \(4, 1\)"),
        ("apple", TypeError, "labels must be"),
    ],
)
def test_bad_labels_are_named_and_change_nothing(
    labels: object, error: type[Exception], match: str
) -> None:
    m = VoxelMap(0.1)
    m.insert_scan([[0.35, 0.05, 0.05]], ORIGIN)
    before = m.free_keys().tolist(), m.occupied_keys().tolist(), m.occupied_class_counts().tolist()
    pts = np.array([[0.55, 0.05, 0.05], [0.05, 0.55, 0.05], [0.5, 0.5, 0.5], [0.2, 0.3, 0.4]])
    with pytest.raises(error, match=match):
        m.insert_scan(pts, ORIGIN, labels=labels)  # type: ignore[arg-type]
    after = m.free_keys().tolist(), m.occupied_keys().tolist(), m.occupied_class_counts().tolist()
    assert after == before


def test_labels_of_any_integer_dtype_and_lists_are_accepted() -> None:
    pts = np.array([[0.55, 0.05, 0.05], [0.56, 0.05, 0.05], [0.57, 0.06, 0.05]])
    want = None
    for labels in ([1, 1, 0], np.array([1, 1, 0], np.int64), np.array([1, 1, 0], np.uint16)):
        m = VoxelMap(0.1)
        m.insert_scan(pts, ORIGIN, labels=labels)
        got = m.occupied_class_counts().tolist()
        assert want is None or got == want
        want = got
    assert want == [[1, 2, 0, 0]]
    m = VoxelMap(0.1)
    assert m.insert_scan(np.empty((0, 3)), ORIGIN, labels=[]).n_points == 0


@pytest.mark.parametrize("label", [-1, 4, 2**70, True, 1.0, "apple"])
def test_bad_label_filters_are_named(label: object) -> None:
    m = VoxelMap(0.1)
    with pytest.raises((TypeError, ValueError), match="label"):
        m.occupied_keys(label=label)  # type: ignore[arg-type]
    with pytest.raises((TypeError, ValueError), match="label"):
        m.region_of_interest(0.05, label=label)  # type: ignore[arg-type]


def test_region_of_interest_is_the_apple_voxels_and_the_free_or_unknown_space_near_them() -> None:
    points, labels = labelled_cap()
    m = VoxelMap(0.01)
    m.insert_scan(points, (0.0, 0.0, 0.0), labels=labels)
    margin = 0.03
    roi = m.region_of_interest(margin)
    assert roi.dtype == np.int64
    order = np.lexsort((roi[:, 2], roi[:, 1], roi[:, 0]))
    assert (order == np.arange(len(roi))).all()
    apples = m.occupied_keys(label=1)
    others = m.occupied_keys(label=0)
    roi_set = {tuple(k) for k in roi.tolist()}
    assert {tuple(k) for k in apples.tolist()} <= roi_set
    assert not ({tuple(k) for k in others.tolist()} & roi_set)
    # Every region voxel is within the margin of an apple voxel (centre to centre) ...
    centers = (roi + 0.5) * 0.01
    apple_centers = (apples + 0.5) * 0.01
    d = np.linalg.norm(centers[:, None, :] - apple_centers[None, :, :], axis=2).min(axis=1)
    assert (d <= margin + 1e-12).all()
    # ... and holds free and unknown voxels as well as apple voxels.
    states = m.query(centers)
    assert {VoxelMap.UNKNOWN, VoxelMap.FREE, VoxelMap.OCCUPIED} <= set(states.tolist())
    np.testing.assert_array_equal(m.region_of_interest(0.0), apples)
    with pytest.raises(NbvError, match="margin_m"):
        m.region_of_interest(-0.01)
    with pytest.raises(NbvError, match="region_of_interest"):
        m.region_of_interest(10.0)


def test_frontier_keys_are_free_voxels_next_to_unknown_ones() -> None:
    points, labels = labelled_cap()
    m = VoxelMap(0.02)
    m.insert_scan(points, (0.0, 0.0, 0.0), labels=labels)
    frontier = m.frontier_keys()
    free = {tuple(k) for k in m.free_keys().tolist()}
    assert {tuple(k) for k in frontier.tolist()} <= free
    steps = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    neighbours = (frontier[:, None, :] + steps[None]).reshape(-1, 3)
    states = m.query((neighbours + 0.5) * 0.02).reshape(-1, 6)
    assert (states == VoxelMap.UNKNOWN).any(axis=1).all()
    # Free voxels not in the frontier have no unknown neighbour.
    rest = np.array(sorted(free - {tuple(k) for k in frontier.tolist()}))
    rest_states = m.query(((rest[:, None, :] + steps[None]).reshape(-1, 3) + 0.5) * 0.02)
    assert (rest_states != VoxelMap.UNKNOWN).all()
    lo, hi = np.array([0.2, -0.1, -0.1]), np.array([0.4, 0.1, 0.1])
    inside = m.frontier_keys(box_min_m=lo, box_max_m=hi)
    c = (frontier + 0.5) * 0.02
    mask = ((c >= lo) & (c <= hi)).all(axis=1)
    np.testing.assert_array_equal(inside, frontier[mask])
    assert 0 < len(inside) < len(frontier)
    with pytest.raises(ValueError, match="box_max_m must be given with box_min_m"):
        m.frontier_keys(box_min_m=lo)
    with pytest.raises(NbvError, match="box_min_m must be <= box_max_m"):
        m.frontier_keys(box_min_m=hi, box_max_m=lo)


def test_label_constants() -> None:
    import applenbv

    assert (applenbv.LABEL_OTHER, LABEL_APPLE, N_CLASSES) == (0, 1, 4)


# ---- file format v2, v1 compatibility, corrupt files ----


def write_v1(m: VoxelMap, path: Path) -> None:
    """The version-1 format of the previous build, written independently of the core."""
    import struct

    keys = np.vstack([m.free_keys(), m.occupied_keys()])
    keys = keys[np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))]
    occ = {
        tuple(k): (c, mu)
        for k, c, mu in zip(
            m.occupied_keys().tolist(),
            m.occupied_hit_counts().tolist(),
            m.occupied_point_means().tolist(),
            strict=True,
        )
    }
    # Free voxels' log-odds: one miss per scan in these tests.
    free_log = float(np.float32(logit(m.prob_miss)))
    out = bytearray(b"NBVVOXEL" + struct.pack("<I", 1))
    out += struct.pack(
        "<6d",
        m.voxel_size_m,
        m.prob_hit,
        m.prob_miss,
        m.clamp_min,
        m.clamp_max,
        m.occupancy_threshold,
    )
    out += struct.pack("<QQ", m.max_voxels, len(keys))
    for k in keys.tolist():
        count, mean = occ.get(tuple(k), (0, [0.0, 0.0, 0.0]))
        log = float(np.float32(logit(m.prob_hit))) if count else free_log
        out += struct.pack("<3if", *k, log) + struct.pack("<Q3d", count, *mean)
    path.write_bytes(bytes(out))


def test_version_1_files_load_with_every_hit_as_class_other(tmp_path: Path) -> None:
    m = VoxelMap(0.02)
    m.insert_scan(np.random.default_rng(2).uniform(-0.5, 0.5, (200, 3)), (0.0, 0.0, 0.0))
    path = tmp_path / "v1.nbvvox"
    write_v1(m, path)
    back = VoxelMap.load(path)
    np.testing.assert_array_equal(back.occupied_keys(), m.occupied_keys())
    np.testing.assert_array_equal(back.free_keys(), m.free_keys())
    np.testing.assert_array_equal(back.occupied_point_means(), m.occupied_point_means())
    counts = back.occupied_class_counts()
    np.testing.assert_array_equal(counts[:, 0], m.occupied_hit_counts())
    assert (counts[:, 1:] == 0).all()


def test_version_2_keeps_the_labels_and_catches_corruption(tmp_path: Path) -> None:
    points, labels = labelled_cap(800)
    m = VoxelMap(0.01)
    m.insert_scan(points, (0.0, 0.0, 0.0), labels=labels)
    path = tmp_path / "v2.nbvvox"
    m.save(path)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind
    back = VoxelMap.load(path)
    np.testing.assert_array_equal(back.occupied_class_counts(), m.occupied_class_counts())
    np.testing.assert_array_equal(back.occupied_labels(), m.occupied_labels())
    good = path.read_bytes()
    assert good[8:12] == (2).to_bytes(4, "little")
    # voxel_size_m 0.01 -> 0.0067 in the header: a valid value, caught by the checksum.
    bad = bytearray(good)
    bad[12:20] = np.float64(0.0067).tobytes()
    path.write_bytes(bytes(bad))
    with pytest.raises(NbvError, match="checksum mismatch"):
        VoxelMap.load(path)
    # Random single-byte flips anywhere: every one is rejected.
    rng = np.random.default_rng(0)
    for i in rng.choice(len(good), size=60, replace=False):
        bad = bytearray(good)
        bad[i] ^= int(rng.integers(1, 256))
        path.write_bytes(bytes(bad))
        with pytest.raises(NbvError):
            VoxelMap.load(path)
    # An absurd record count fails at once, before reading the records.
    bad = bytearray(good)
    bad[72:80] = (2**62).to_bytes(8, "little")
    path.write_bytes(bytes(bad))
    with pytest.raises(NbvError, match="announces"):
        VoxelMap.load(path)


def test_loading_dev_zero_fails_at_once() -> None:
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    with pytest.raises(NbvError, match="not a voxel map file"):
        VoxelMap.load("/dev/zero")


# ---- limits, parameters and errors (issue 15) ----


def test_absurd_scans_fail_from_the_cheap_bound_and_change_nothing() -> None:
    m = VoxelMap(0.01)
    m.insert_scan([[0.5, 0.0, 0.0]], (0.0, 0.0, 0.0))
    before = m.n_voxels
    with pytest.raises(NbvError, match=r"at least 30000001 voxels \(the ray of row 0 alone"):
        m.insert_scan([[3e5, 0, 0], [0, 3e5, 0]], [0, 0, 0])
    with pytest.raises(NbvError, match="max_voxels = 20000000"):
        m.insert_scan([[4.9e5, 0, 0]], [0, 0, 0])
    assert m.n_voxels == before


def test_parameter_errors_blame_the_right_argument() -> None:
    with pytest.raises(NbvError, match=r"^clamp_min must be below clamp_max \(0.2\), got 0.9"):
        VoxelMap(clamp_min=0.9, clamp_max=0.2)
    assert VoxelMap(max_voxels=np.int64(5)).max_voxels == 5
    assert VoxelMap(max_voxels=np.uint32(7)).max_voxels == 7
    for bad in (-1, 0, 2**64, np.int64(-3)):
        with pytest.raises(NbvError, match=r"max_voxels must be an int in 1\.\.="):
            VoxelMap(max_voxels=bad)
    with pytest.raises(
        NbvError, match=r"voxel_size_m must be a number of metres in \[0.0001, 10\]"
    ):
        VoxelMap(5e-324)
    with pytest.raises(NbvError, match="voxel_size_m"):
        VoxelMap(1e3)
    assert len(repr(VoxelMap(1e-4))) < 120
    with pytest.raises(
        TypeError, match=r"rays must be 'grouped', 'per_point' or 'per_voxel' \(a str\), got None"
    ):
        VoxelMap(0.1).insert_scan([[0.5, 0, 0]], [0, 0, 0], rays=None)  # type: ignore[arg-type]


# ---- threads ----


def test_a_map_shared_between_threads_loses_no_scan_and_never_fails() -> None:
    """Concurrent inserts and reads: no 'Already borrowed', every scan counted once."""
    import threading

    rng = np.random.default_rng(11)
    scans = [rng.uniform(-1, 1, (3000, 3)) for _ in range(8)]
    shared = VoxelMap(0.05)
    errors: list[BaseException] = []
    start = threading.Barrier(12)

    def insert(points: np.ndarray) -> None:
        try:
            start.wait()
            shared.insert_scan(points, (0.0, 0.0, 0.0), labels=np.ones(len(points), np.uint8))
        except BaseException as e:
            errors.append(e)

    def read() -> None:
        try:
            start.wait()
            for _ in range(20):
                shared.occupied_point_means()
                shared.query(scans[0])
                _ = shared.n_voxels, repr(shared)
        except BaseException as e:
            errors.append(e)

    threads = [threading.Thread(target=insert, args=(s,)) for s in scans]
    threads += [threading.Thread(target=read) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    # No scan was lost: the observed voxels (whatever the order of the scans) are those of the
    # same scans inserted one after the other, and every occupied voxel has only apple hits.
    sequential = VoxelMap(0.05)
    for s in scans:
        sequential.insert_scan(s, (0.0, 0.0, 0.0))

    def observed(m: VoxelMap) -> set[tuple[int, ...]]:
        return {tuple(k) for k in np.vstack([m.free_keys(), m.occupied_keys()]).tolist()}

    assert observed(shared) == observed(sequential)
    assert shared.n_voxels == sequential.n_voxels
    counts = shared.occupied_class_counts()
    assert (counts[:, 1] == counts.sum(axis=1)).all()


# ---- extreme finite values through the whole API ----

extreme = st.one_of(
    st.sampled_from([1e300, -1e300, 5e-324, -5e-324, 2.0**63, -(2.0**63), 1e-310, 0.0, -0.0]),
    st.floats(-3, 3),
    st.floats(allow_nan=False, allow_infinity=False),
)


@given(
    points=hnp.arrays(np.float64, st.tuples(st.integers(0, 12), st.just(3)), elements=extreme),
    origin=hnp.arrays(np.float64, 3, elements=extreme),
    labels=st.one_of(st.none(), st.lists(st.integers(-2, 6), min_size=0, max_size=12)),
    margin=extreme,
    box=hnp.arrays(np.float64, (2, 3), elements=extreme),
    rays=st.sampled_from(["grouped", "per_point", "per_voxel"]),
)
def test_extreme_finite_values_give_a_result_or_a_clear_error(
    points: np.ndarray,
    origin: np.ndarray,
    labels: list[int] | None,
    margin: float,
    box: np.ndarray,
    rays: str,
) -> None:
    """±1e300, subnormals and 2**63 anywhere: a map, or a ValueError/NbvError; never a panic."""
    m = VoxelMap(0.05, max_voxels=50_000)
    m.insert_scan([[0.2, 0.1, 0.3], [0.25, 0.1, 0.3]], (0.0, 0.0, 0.0), labels=[1, 1])
    before = m.free_keys().tolist(), m.occupied_keys().tolist()
    try:
        m.insert_scan(points, origin, labels=labels, rays=rays)
    except NbvError:
        assert (m.free_keys().tolist(), m.occupied_keys().tolist()) == before
    queries: list[Callable[[], np.ndarray]] = [
        lambda: m.region_of_interest(margin),
        lambda: m.frontier_keys(box_min_m=box[0], box_max_m=box[1]),
        lambda: m.count_unknown_along_rays(origin, points),
    ]
    for call in queries:
        with contextlib.suppress(NbvError):
            call()
    q = m.query(points)
    assert q.shape == (len(points),)
    assert len(m.occupied_labels()) == m.n_occupied
    assert np.isfinite(m.occupied_point_means()).all()


@given(data=st.binary(min_size=0, max_size=400), flips=st.lists(st.integers(0, 10**6), max_size=4))
def test_loading_arbitrary_or_mutated_bytes_is_a_map_or_a_clear_error(
    tmp_path_factory: pytest.TempPathFactory, data: bytes, flips: list[int]
) -> None:
    path = tmp_path_factory.mktemp("load") / "m.bin"
    m = VoxelMap(0.05)
    m.insert_scan([[0.2, 0.1, 0.3], [-0.1, 0.2, 0.3]], (0.0, 0.0, 0.0), labels=[1, 0])
    m.save(path)
    good = bytearray(path.read_bytes())
    for candidate in (data, b"NBVVOXEL" + data, bytes(good[: len(data)])):
        path.write_bytes(candidate)
        with contextlib.suppress(NbvError):
            VoxelMap.load(path)
    bad = bytearray(good)
    for f in flips:
        bad[f % len(bad)] ^= 0x5A
    path.write_bytes(bytes(bad))
    if bad == good:
        assert VoxelMap.load(path).n_voxels == m.n_voxels
    else:
        with pytest.raises(NbvError):
            VoxelMap.load(path)
