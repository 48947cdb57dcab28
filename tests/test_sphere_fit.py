"""Tests of the Python API of the sphere fitting: `fit_spheres`, `Sphere`, `sphere_labels`."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import applenbv
from applenbv import NbvError, Sphere, fit_spheres, sphere_labels

CENTERS = np.array([[0.0, 0.6, 0.5], [0.0935, 0.6, 0.5], [-0.1, 0.62, 0.55]])
RADII = np.array([0.045, 0.0435, 0.035])  # apples 0 and 1: surfaces 5 mm apart


def visible_cloud(
    seed: int, *, outlier_fraction: float = 0.2, n_per_apple: int = 1500
) -> npt.NDArray[np.float64]:
    """Points on the camera-facing half (y < centre) of each apple, sigma = 1 mm, plus outliers."""
    rng = np.random.default_rng(seed)
    parts = []
    for c, r in zip(CENTERS, RADII, strict=True):
        u = rng.normal(size=(n_per_apple, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        u = u[u[:, 1] < 0.0]
        parts.append(c + u * (r + 0.001 * rng.normal(size=(len(u), 1))))
    points = np.vstack(parts)
    n_out = int(len(points) * outlier_fraction / (1.0 - outlier_fraction))
    lo, hi = CENTERS.min(axis=0) - 0.08, CENTERS.max(axis=0) + 0.08
    points = np.vstack([points, rng.uniform(lo, hi, size=(n_out, 3))])
    return points[rng.permutation(len(points))]


def test_finds_every_apple_accurately_and_invents_none() -> None:
    """Three apples (two 5 mm apart), 20 % outliers: all found within 0.5 mm, nothing invented."""
    points = visible_cloud(1)
    spheres = fit_spheres(points, seed=4)
    assert len(spheres) == 3
    for c, r in zip(CENTERS, RADII, strict=True):
        errors = [float(np.linalg.norm(s.center - c)) for s in spheres]
        best = spheres[int(np.argmin(errors))]
        assert min(errors) < 0.5e-3
        assert abs(best.radius - r) < 0.3e-3
        assert 0.0 < best.rms_m < 0.0015


SEED_CENTERS = np.array(
    [
        [0.0, 0.6, 0.5],
        [0.11, 0.62, 0.52],
        [-0.12, 0.58, 0.47],
        [0.05, 0.63, 0.62],
        [-0.06, 0.61, 0.38],
    ]
)


def voxel_mean_map(seed: int, cap_half_angle_deg: float) -> npt.NDArray[np.float64]:
    """Seed-like map: 5 apples (r = 4.87 cm) seen on a cap around the direction to a camera,
    sigma = 1 mm, reduced to 1 cm voxel means (like VoxelMap.occupied_point_means), 10 %
    outliers."""
    rng = np.random.default_rng(seed)
    camera = np.array([0.0, 0.1, 0.5])
    parts = []
    for c in SEED_CENTERS:
        u = rng.normal(size=(20_000, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        toward = (camera - c) / np.linalg.norm(camera - c)
        u = u[u @ toward > np.cos(np.radians(cap_half_angle_deg))]
        parts.append(c + u * (0.0487 + 0.001 * rng.normal(size=(len(u), 1))))
    dense = np.vstack(parts)
    _, inverse, counts = np.unique(
        np.floor(dense / 0.01).astype(np.int64), axis=0, return_inverse=True, return_counts=True
    )
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), dense)
    means = sums / counts[:, None]
    outliers = rng.uniform([-0.25, 0.45, 0.3], [0.25, 0.75, 0.7], size=(len(means) // 10, 3))
    return np.vstack([means, outliers])


@pytest.mark.parametrize(("cap_half_angle_deg", "max_mean_error_mm"), [(90.0, 0.5), (60.0, 1.5)])
def test_seed_like_voxel_map_halves_and_quarters(
    cap_half_angle_deg: float, max_mean_error_mm: float
) -> None:
    """1 cm voxel means of 5 apples 1.3 cm apart seen on a half (90 deg cap) or a quarter (60 deg
    cap) of their surface, 10 % outliers: all 5 found, none invented, small mean centre error."""
    for seed in range(3):
        spheres = fit_spheres(voxel_mean_map(seed, cap_half_angle_deg), seed=seed)
        assert len(spheres) == 5
        errors = [min(float(np.linalg.norm(s.center - c)) for s in spheres) for c in SEED_CENTERS]
        assert max(errors) < 0.005
        assert np.mean(errors) * 1e3 <= max_mean_error_mm


def test_sphere_attributes_have_the_documented_types() -> None:
    """center is (3,) float64, inlier_indices sorted int64 into the input, repr is readable."""
    points = visible_cloud(2)
    sphere = fit_spheres(points)[0]
    assert isinstance(sphere, Sphere)
    assert sphere.center.shape == (3,)
    assert sphere.center.dtype == np.float64
    assert sphere.inlier_indices.dtype == np.int64
    assert np.all(np.diff(sphere.inlier_indices) > 0)
    assert sphere.inlier_indices.max() < len(points)
    assert sphere.n_inliers == len(sphere.inlier_indices)
    assert repr(sphere).startswith("Sphere(center=[")
    assert f"n_inliers={sphere.n_inliers}" in repr(sphere)
    with pytest.raises(AttributeError):
        sphere.radius = 1.0  # type: ignore[misc]


def test_inliers_lie_on_their_sphere_and_labels_agree() -> None:
    """Every inlier is within the threshold of its sphere; labels mark exactly the inliers."""
    points = visible_cloud(3)
    spheres = fit_spheres(points, inlier_threshold_m=0.002)
    labels = sphere_labels(spheres, len(points))
    assert labels.dtype == np.int64
    assert labels.shape == (len(points),)
    for i, s in enumerate(spheres):
        d = np.linalg.norm(points[s.inlier_indices] - s.center, axis=1) - s.radius
        assert np.all(np.abs(d) <= 0.002 + 1e-12)
        np.testing.assert_array_equal(np.flatnonzero(labels == i), s.inlier_indices)
    assert np.count_nonzero(labels == -1) == len(points) - sum(s.n_inliers for s in spheres)


def test_same_seed_gives_identical_results_and_seeds_differ_only_in_sampling() -> None:
    """Same seed: bit-identical spheres; another seed: the same apples (within 0.1 mm)."""
    points = visible_cloud(4)
    a = fit_spheres(points, seed=123)
    b = fit_spheres(points, seed=123)
    assert [s.center.tobytes() for s in a] == [s.center.tobytes() for s in b]
    assert [s.inlier_indices.tobytes() for s in a] == [s.inlier_indices.tobytes() for s in b]
    c = fit_spheres(points, seed=2**64 - 1)
    assert len(c) == len(a)
    for s in a:
        assert min(float(np.linalg.norm(s.center - t.center)) for t in c) < 1e-4


def test_parameters_change_the_result_as_documented() -> None:
    """max_spheres caps the count, a radius gate excluding the apples finds none, min_inliers
    above every apple's count finds none, and any numeric array-like is accepted as points."""
    points = visible_cloud(5)
    assert len(fit_spheres(points, max_spheres=1)) == 1
    assert fit_spheres(points, radius_range_m=(0.06, 0.08)) == []
    assert fit_spheres(points, min_inliers=len(points)) == []
    as_list = fit_spheres(points.astype(np.float32).tolist(), seed=1)
    assert len(as_list) == 3
    assert len(fit_spheres(points, radius_range_m=np.array([0.02, 0.05]))) == 3


def test_empty_and_tiny_inputs_give_no_spheres() -> None:
    """Empty input (list or (0, 3) array) and fewer than 4 points give []."""
    assert fit_spheres([]) == []
    assert fit_spheres(np.zeros((0, 3))) == []
    assert fit_spheres(np.eye(3)) == []
    assert sphere_labels([], 0).shape == (0,)


def test_degenerate_clouds_give_no_nan_spheres() -> None:
    """Coplanar, collinear and repeated points give no sphere (and no NaN)."""
    rng = np.random.default_rng(0)
    plane = np.column_stack([rng.uniform(-0.1, 0.1, (500, 2)), np.zeros(500)])
    line = np.outer(rng.uniform(-0.1, 0.1, 500), [1.0, 2.0, 3.0])
    same = np.tile([0.1, 0.2, 0.3], (500, 1))
    for points in (plane, line, same):
        assert fit_spheres(points) == []


@pytest.mark.parametrize(
    ("points", "exc", "message"),
    [
        (np.zeros((5, 4)), ValueError, r"points must have shape \(N, 3\), got \(5, 4\)"),
        (np.zeros(6), ValueError, r"points must have shape \(N, 3\), got \(6,\)"),
        ([["a", "b", "c"]], TypeError, "points must be .* numeric dtype"),
        (np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 2.0]]), NbvError, "points row 1 is"),
        (np.array([[np.inf, 0.0, 0.0]]), NbvError, "points row 0 is"),
    ],
)
def test_bad_points_raise_naming_the_argument(
    points: object, exc: type[Exception], message: str
) -> None:
    """Wrong shapes and dtypes, and non-finite rows, raise with a message naming `points`."""
    with pytest.raises(exc, match=message):
        fit_spheres(points)


@pytest.mark.parametrize(
    ("kwargs", "exc", "message"),
    [
        ({"radius_range_m": (0.06, 0.02)}, NbvError, "radius_range_m must be"),
        ({"radius_range_m": (0.0, 0.02)}, NbvError, "radius_range_m must be"),
        ({"radius_range_m": (0.01, 0.02, 0.03)}, ValueError, "radius_range_m must be a pair"),
        ({"radius_range_m": "big"}, TypeError, "radius_range_m must be"),
        ({"inlier_threshold_m": 0.0}, NbvError, "inlier_threshold_m must be a finite number > 0"),
        ({"inlier_threshold_m": float("nan")}, NbvError, "inlier_threshold_m"),
        ({"inlier_threshold_m": "x"}, TypeError, "inlier_threshold_m must be a number"),
        ({"min_inliers": 3}, NbvError, "min_inliers must be >= 4"),
        ({"min_inliers": 30.0}, TypeError, "min_inliers must be an int, got float"),
        ({"min_inliers": True}, TypeError, "min_inliers must be an int, got bool"),
        ({"max_spheres": 0}, NbvError, "max_spheres must be >= 1"),
        ({"max_spheres": -2}, ValueError, "max_spheres must be an int in"),
        ({"seed": -1}, ValueError, "seed must be an int in 0..2"),
        ({"seed": 2**64}, ValueError, "seed must be an int in 0..2"),
        ({"seed": 1.5}, TypeError, "seed must be an int"),
    ],
)
def test_bad_parameters_raise_naming_the_argument(
    kwargs: dict[str, object], exc: type[Exception], message: str
) -> None:
    """Out-of-range or mistyped keywords raise ValueError/TypeError naming the keyword."""
    with pytest.raises(exc, match=message):
        fit_spheres(visible_cloud(6, n_per_apple=200), **kwargs)  # type: ignore[arg-type]


def test_sphere_labels_rejects_bad_arguments() -> None:
    """Non-Sphere items are a TypeError, n_points below an inlier index or negative a ValueError."""
    points = visible_cloud(7)
    spheres = fit_spheres(points)
    with pytest.raises(TypeError, match="item 0 is not one"):
        sphere_labels([object()], 10)  # type: ignore[list-item]
    with pytest.raises(TypeError, match="spheres must be an iterable"):
        sphere_labels(3, 10)  # type: ignore[arg-type]
    with pytest.raises(NbvError, match="spheres sphere 0 has inlier index"):
        sphere_labels(spheres, 5)
    with pytest.raises(ValueError, match="n_points must be an int in"):
        sphere_labels(spheres, -1)
    with pytest.raises(TypeError, match="n_points must be an int"):
        sphere_labels(spheres, 2.0)  # type: ignore[arg-type]


def test_reexported_from_the_package() -> None:
    """The names are part of applenbv's public API."""
    for name in ("fit_spheres", "Sphere", "sphere_labels"):
        assert name in applenbv.__all__


hostile_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@given(
    points=hnp.arrays(
        dtype=st.sampled_from([np.float64, np.float32, np.int64, np.bool_]),
        shape=hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=60),
        elements=None,
    ),
    seed=st.integers(min_value=0, max_value=2**64 - 1),
)
def test_hostile_arrays_raise_only_value_or_type_errors(
    points: npt.NDArray[np.generic], seed: int
) -> None:
    """Any array of any shape/dtype/values gives spheres with finite fields or a clean error."""
    with np.errstate(all="ignore"):
        try:
            spheres = fit_spheres(points, seed=seed)
        except (ValueError, TypeError):
            return
    for s in spheres:
        assert np.all(np.isfinite(s.center))
        assert 0.025 <= s.radius <= 0.06


@given(
    points=hnp.arrays(
        np.float64,
        st.tuples(st.integers(0, 300), st.just(3)),
        elements=st.floats(-0.2, 0.2, allow_nan=False),
    ),
    threshold=st.one_of(hostile_floats, st.integers(-3, 3)),
    min_inliers=st.integers(-5, 50),
)
def test_hostile_parameters_raise_only_value_or_type_errors(
    points: npt.NDArray[np.float64], threshold: float, min_inliers: int
) -> None:
    """Random finite clouds with arbitrary thresholds and counts never crash."""
    try:
        spheres = fit_spheres(points, inlier_threshold_m=threshold, min_inliers=min_inliers)
    except (ValueError, TypeError):
        return
    for s in spheres:
        assert np.all(np.isfinite(s.center))
        assert s.n_inliers >= max(min_inliers, 4)
