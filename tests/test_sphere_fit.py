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
    assert sphere.covariance.shape == (4, 4)
    assert sphere.covariance.dtype == np.float64
    np.testing.assert_allclose(sphere.covariance, sphere.covariance.T, rtol=1e-9, atol=1e-18)
    assert np.all(np.linalg.eigvalsh(sphere.covariance) > 0.0)
    assert sphere.model in ("sphere", "spheroid")
    lo, hi = sphere.diameter_ci95_m
    assert lo < sphere.diameter_m < hi
    vlo, vhi = sphere.volume_ci95_m3
    assert vlo < sphere.volume_m3 < vhi
    assert 0.3 < sphere.coverage < 0.7  # the camera-facing half
    assert sphere.residual_scale_m > 0.0
    with pytest.raises(AttributeError):
        sphere.radius = 1.0  # type: ignore[misc]


def test_inliers_lie_on_their_sphere_and_labels_agree() -> None:
    """Every inlier is within the sphere's band (the threshold, widened up to twice it for noisier
    points); labels mark exactly the inliers."""
    points = visible_cloud(3)
    spheres = fit_spheres(points, inlier_threshold_m=0.002)
    labels = sphere_labels(spheres, len(points))
    assert labels.dtype == np.int64
    assert labels.shape == (len(points),)
    for i, s in enumerate(spheres):
        d = np.linalg.norm(points[s.inlier_indices] - s.center, axis=1) - s.radius
        assert 0.002 <= s.band_m <= 0.004
        assert np.all(np.abs(d) <= s.band_m * (1.0 + 1e-9) + 1e-12)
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
        ({"model_error_m": -1e-3}, NbvError, "model_error_m must be a finite number >= 0"),
        ({"model_error_m": float("inf")}, NbvError, "model_error_m must be a finite"),
        ({"model_error_m": "x"}, TypeError, "model_error_m must be a number"),
        (
            {"shape_error_fraction": -0.01},
            NbvError,
            r"shape_error_fraction must be a finite number in \[0, 1\), got -0.01",
        ),
        ({"shape_error_fraction": 1.0}, NbvError, "shape_error_fraction must be a finite"),
        ({"shape_error_fraction": float("nan")}, NbvError, "shape_error_fraction"),
        ({"shape_error_fraction": "x"}, TypeError, "shape_error_fraction must be a number"),
        ({"shape_model": "box"}, ValueError, "shape_model must be 'auto' or 'sphere', got 'box'"),
        ({"shape_model": 3}, TypeError, "shape_model must be a str"),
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
    assert isinstance(applenbv._core.Spheroid, type)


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


def test_far_points_and_huge_scales_give_a_clean_result() -> None:
    """Issue 15 §2: one point at 1e18 m, or every point times 1e300, is no index panic: the
    apples are still found in the first case and nothing is in the second."""
    points = visible_cloud(8, outlier_fraction=0.0)
    far = np.vstack([points, [[1e18, 0.0, 0.0]]])
    spheres = fit_spheres(far, seed=1)
    assert len(spheres) == 3
    assert all(len(points) not in s.inlier_indices for s in spheres)
    assert fit_spheres(points * 1e300) == []
    assert fit_spheres(points * 1e-300) == []


def test_a_cap_cut_in_two_by_a_branch_is_one_sphere() -> None:
    """The camera-facing half of an apple with a 2 cm strip across it removed (two disjoint caps),
    sigma = 1 mm: one sphere within 1 mm of the truth."""
    rng = np.random.default_rng(5)
    c, r = np.array([0.0, 0.6, 0.5]), 0.04
    u = rng.normal(size=(6000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u = u[(u[:, 1] < 0.0) & (np.abs(u[:, 0] * r) > 0.01)]
    points = c + u * (r + 0.001 * rng.normal(size=(len(u), 1)))
    spheres = fit_spheres(points, seed=2)
    assert len(spheres) == 1
    assert np.linalg.norm(spheres[0].center - c) < 1e-3
    assert abs(spheres[0].radius - r) < 1e-3


def test_half_cylinder_branch_gives_no_sphere() -> None:
    """Issue 15 §8: half of a 4 cm-radius cylinder (3000 points) gives no sphere (11 before)."""
    rng = np.random.default_rng(3)
    phi = rng.uniform(-np.pi / 2, np.pi / 2, 3000)
    s = rng.uniform(-0.15, 0.15, 3000)
    points = np.column_stack([s, 0.6 - 0.04 * np.cos(phi), 0.5 + 0.04 * np.sin(phi)])
    assert fit_spheres(points) == []


def test_oblate_apple_seen_all_round_reports_the_spheroid() -> None:
    """An oblate apple (a = 4 cm, b = 3.4 cm) sampled all round: the spheroid model gives the
    caliper diameter 2a and the volume within 1 %, with intervals that contain them."""
    rng = np.random.default_rng(11)
    a, b = 0.04, 0.034
    u = rng.normal(size=(3000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    rho = 1.0 / np.sqrt((u[:, 0] ** 2 + u[:, 1] ** 2) / a**2 + u[:, 2] ** 2 / b**2)
    c = np.array([0.1, 0.5, 0.6])
    points = c + u * (rho + 0.0005 * rng.normal(size=len(u)))[:, None]
    sphere = fit_spheres(points, seed=0)[0]
    assert sphere.model == "spheroid"
    spheroid = sphere.spheroid
    assert spheroid is not None
    assert abs(spheroid.equatorial_radius_m - a) < 3e-4
    assert abs(spheroid.polar_radius_m - b) < 3e-4
    assert abs(abs(float(spheroid.axis[2])) - 1.0) < 1e-3
    assert spheroid.covariance.shape == (5, 5)
    true_volume = 4.0 / 3.0 * np.pi * a * a * b
    assert abs(sphere.volume_m3 / true_volume - 1.0) < 0.01
    assert sphere.diameter_ci95_m[0] <= 2 * a <= sphere.diameter_ci95_m[1]
    assert sphere.volume_ci95_m3[0] <= true_volume <= sphere.volume_ci95_m3[1]
    as_sphere = fit_spheres(points, seed=0, shape_model="sphere")[0]
    assert as_sphere.model == "sphere"
    assert as_sphere.spheroid is None
    assert abs(as_sphere.diameter_m - 2 * a) > abs(sphere.diameter_m - 2 * a)


extreme_floats = st.one_of(
    st.sampled_from(
        [
            1e300,
            -1e300,
            5e-324,
            -5e-324,
            2.2250738585072014e-308,
            1.7976931348623157e308,
            -1.7976931348623157e308,
            2.0**63,
            0.0,
        ]
    ),
    st.floats(allow_nan=False, allow_infinity=False, width=64),
)


@given(
    base=st.integers(0, 2**32 - 1),
    n_extreme=st.integers(1, 5),
    values=st.lists(extreme_floats, min_size=15, max_size=15),
    scale=st.sampled_from([1.0, 1e300, 1e-300, 5e-324, 1e150]),
)
def test_extreme_finite_values_give_a_sane_result_or_a_clear_error(
    base: int, n_extreme: int, values: list[float], scale: float
) -> None:
    """Issue 15: apple clouds with a few rows of extreme finite values (±1e300, subnormals, 2^63,
    f64::MAX), or scaled by extreme factors: no panic; finite, gated spheres whose inliers are
    real rows, or an NbvError naming ``points``."""
    points = visible_cloud(base, outlier_fraction=0.1, n_per_apple=300) * scale
    rows = np.array(values[: 3 * n_extreme], dtype=np.float64).reshape(n_extreme, 3)
    cloud = np.vstack([points, rows])
    with np.errstate(all="ignore"):
        finite = bool(np.all(np.isfinite(cloud)))
    if not finite:
        with pytest.raises(NbvError, match="points row"):
            fit_spheres(cloud, seed=base)
        return
    spheres = fit_spheres(cloud, seed=base)
    for s in spheres:
        assert np.all(np.isfinite(s.center))
        assert 0.025 <= s.radius <= 0.06
        assert s.inlier_indices.max() < len(cloud)
        lo, hi = s.diameter_ci95_m
        assert lo <= s.diameter_m <= hi


def test_shape_error_widens_the_diameter_interval_by_kappa_times_the_diameter() -> None:
    """The default caliper shape error (2.25 % of the diameter) widens the diameter interval to
    hypot(model sigma, 0.0225 D) per 1.96, keeps the estimate and the volume interval, and
    shape_error_fraction=0 gives the model's own interval."""
    rng = np.random.default_rng(5)
    dirs = rng.normal(size=(600, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs = dirs[dirs[:, 2] > 0.0]
    points = np.array([0.1, 0.2, 0.6]) + 0.04 * dirs + rng.normal(0, 5e-4, size=dirs.shape)
    (plain,) = fit_spheres(points, shape_model="sphere", shape_error_fraction=0.0)
    (shaped,) = fit_spheres(points, shape_model="sphere")
    assert shaped.diameter_m == plain.diameter_m
    assert shaped.volume_ci95_m3 == plain.volume_ci95_m3
    half_plain = 0.5 * (plain.diameter_ci95_m[1] - plain.diameter_ci95_m[0])
    half_shaped = 0.5 * (shaped.diameter_ci95_m[1] - shaped.diameter_ci95_m[0])
    q = half_plain / (2.0 * np.sqrt(plain.covariance[3, 3]))  # the t quantile used
    expected = q * np.hypot(2.0 * np.sqrt(plain.covariance[3, 3]), 0.0225 * plain.diameter_m)
    assert half_shaped == pytest.approx(expected, rel=1e-9)
