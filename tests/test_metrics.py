"""Ground-truth metrics on synthetic data: known errors give known numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from applenbv.metrics import (
    METRIC_DEFINITIONS,
    ControlReference,
    MapSnapshot,
    attribute_voxels,
    evaluate,
    fibonacci_directions,
    match_apples,
    surface_coverage,
)

VOXEL = 0.005


def _shell_snapshot(
    centers: np.ndarray, radii: np.ndarray, *, voxel: float = VOXEL, keep: float = 1.0
) -> MapSnapshot:
    """A map whose occupied voxels hold points sampled densely on the spheres.

    ``keep`` keeps the cap facing -x (direction x component <= -1 + 2 keep), which is the
    fraction ``keep`` of each sphere's surface.
    """
    dirs = fibonacci_directions(40_000)
    pts = []
    for c, r in zip(centers, radii, strict=True):
        side = dirs[dirs[:, 0] <= -1.0 + 2.0 * keep]
        pts.append(c + r * side)
    every = np.vstack(pts)
    keys = np.floor(every / voxel).astype(np.int64)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(uniq), 3))
    np.add.at(sums, inverse, every)
    counts = np.bincount(inverse).astype(np.float64)
    return MapSnapshot(
        keys=uniq,
        centers=(uniq + 0.5) * voxel,
        point_means=sums / counts[:, None],
        voxel_size_m=voxel,
    )


def test_fibonacci_directions_are_unit_evenly_spread_and_fixed() -> None:
    """Unit vectors, mean near the origin, each octant holds about an eighth, deterministic."""
    d = fibonacci_directions(4000)
    assert d.shape == (4000, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert np.linalg.norm(d.mean(axis=0)) < 1e-3
    octant = (d[:, 0] > 0) & (d[:, 1] > 0) & (d[:, 2] > 0)
    assert abs(octant.mean() - 0.125) < 0.01
    np.testing.assert_array_equal(d, fibonacci_directions(4000))
    with pytest.raises(ValueError, match="n must be at least 1"):
        fibonacci_directions(0)


def test_match_is_hungarian_not_greedy() -> None:
    """Greedy closest-pair-first would take A-X (12 mm) and lose B (B-Y is 41 mm, out of the
    gate); the Hungarian assignment matches both: A-Y (16 mm) and B-X (13 mm)."""
    true = np.array([[0.0, 0.0, 0.0], [0.025, 0.0, 0.0]])
    est = np.array([[0.012, 0.0, 0.0], [-0.016, 0.0, 0.0]])
    pairs = match_apples(est, true, gate_m=0.03)
    assert pairs == [(0, 1), (1, 0)]
    total = sum(np.linalg.norm(true[t] - est[e]) for t, e in pairs)
    assert total == pytest.approx(0.016 + 0.013)


def test_match_gate_rejects_pairs_farther_than_3_cm() -> None:
    """A 3.1 cm offset is not a match; a 2.9 cm offset is."""
    true = np.array([[0.5, 0.0, 0.5], [0.7, 0.0, 0.5]])
    est = np.array([[0.5, 0.029, 0.5], [0.7, 0.031, 0.5]])
    assert match_apples(est, true) == [(0, 0)]
    assert match_apples(np.zeros((0, 3)), true) == []
    assert match_apples(est, np.zeros((0, 3))) == []
    with pytest.raises(ValueError, match=r"estimated_centers must have shape \(N, 3\)"):
        match_apples(np.zeros((2, 2)), true)


def test_known_errors_give_known_numbers() -> None:
    """Centre offset 1.2 mm and radius +0.5 mm on r = 40 mm give exactly the expected errors."""
    true_c = np.array([[0.8, -0.1, 0.6], [0.8, 0.1, 0.6]])
    true_r = np.array([0.04, 0.045])
    est_c = true_c + np.array([[0.0012, 0.0, 0.0], [0.0, -0.0006, 0.0008]])
    est_r = true_r + np.array([0.0005, -0.001])
    snap = _shell_snapshot(true_c, true_r)
    m = evaluate(est_c, est_r, true_c, true_r, snap)
    a0, a1 = m.apples
    assert a0.center_error_mm == pytest.approx(1.2)
    assert a1.center_error_mm == pytest.approx(1.0)
    assert a0.radius_error_mm == pytest.approx(0.5)
    assert a1.radius_error_mm == pytest.approx(-1.0)
    assert a0.volume_error_pct == pytest.approx(100 * ((0.0405 / 0.04) ** 3 - 1))
    assert a1.volume_error_pct == pytest.approx(100 * ((0.044 / 0.045) ** 3 - 1))
    assert a1.volume_error_pct_abs == pytest.approx(-a1.volume_error_pct)
    assert m.means["center_error_mm_mean"] == pytest.approx(1.1)
    expected_abs = (abs(a0.volume_error_pct) + abs(a1.volume_error_pct)) / 2
    assert m.means["volume_error_pct_abs_mean"] == pytest.approx(expected_abs)
    assert (m.recall, m.precision, m.invented) == (1.0, 1.0, ())


def test_missing_and_invented_apples_set_recall_and_precision() -> None:
    """3 true apples, 2 found plus 2 invented: recall 2/3, precision 2/4, errors only on matches."""
    true_c = np.array([[0.8, -0.2, 0.6], [0.8, 0.0, 0.6], [0.8, 0.2, 0.6]])
    true_r = np.full(3, 0.04)
    est_c = np.array([[0.8, 0.2, 0.6], [0.8, -0.2, 0.601], [0.5, 0.5, 0.5], [0.8, 0.05, 0.6]])
    est_r = np.array([0.04, 0.04, 0.03, 0.04])
    m = evaluate(est_c, est_r, true_c, true_r, _shell_snapshot(true_c, true_r))
    assert m.n_matched == 2
    assert m.recall == pytest.approx(2 / 3)
    assert m.precision == pytest.approx(0.5)
    assert m.invented == (2, 3)
    assert [a.estimate_index for a in m.apples] == [1, None, 0]
    assert m.apples[1].center_error_mm is None
    assert m.means["center_error_mm_mean"] == pytest.approx(0.5)


def test_attribution_uses_one_voxel_shell_and_nearest_surface() -> None:
    """Points within one voxel of a surface belong to it; farther points belong to nobody."""
    centers = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]])
    radii = np.array([0.05, 0.04])
    pts = np.array(
        [
            [0.05 + 0.009, 0.0, 0.0],  # 9 mm outside apple 0 -> 0
            [0.05 - 0.011, 0.0, 0.0],  # 11 mm inside apple 0 -> none
            [0.2 - 0.04, 0.0, 0.0],  # on apple 1
            [0.1, 0.0, 0.0],  # between: 5 cm and 6 cm off -> none
        ]
    )
    labels = attribute_voxels(pts, centers, radii, voxel_size_m=0.01)
    np.testing.assert_array_equal(labels, [0, -1, 1, -1])


def test_surface_coverage_of_a_hemisphere_is_about_half() -> None:
    """A map of exactly one hemisphere covers 0.5 of the surface (plus the one-voxel rim)."""
    c = np.array([[0.0, 0.0, 0.0]])
    r = np.array([0.045])
    full = _shell_snapshot(c, r, keep=1.0)
    half = _shell_snapshot(c, r, keep=0.5)
    assert surface_coverage(full.centers, c[0], 0.045, voxel_size_m=VOXEL) == pytest.approx(
        1.0, abs=1e-3
    )
    cov = surface_coverage(half.centers, c[0], 0.045, voxel_size_m=VOXEL)
    rim = VOXEL / (math.pi * 0.045 / 2) * 2  # generous bound on the extra band
    assert 0.5 <= cov <= 0.5 + rim
    assert surface_coverage(np.zeros((0, 3)), c[0], 0.045, voxel_size_m=VOXEL) == 0.0


def test_coverage_vs_control_is_ratio_of_attributed_voxels() -> None:
    """Half a sphere against a full control gives coverage and voxel recall near 0.5."""
    c = np.array([[0.8, 0.0, 0.6]])
    r = np.array([0.04])
    full = _shell_snapshot(c, r)
    half = _shell_snapshot(c, r, keep=0.5)
    control = ControlReference(apple_keys=(full.keys,), n_views=10, key="k")
    m = evaluate(c, r, c, r, half, control=control)
    a = m.apples[0]
    assert a.n_points_control == len(full.keys)
    assert a.n_points == len(half.keys)
    assert a.coverage_vs_control == pytest.approx(len(half.keys) / len(full.keys))
    assert 0.45 < a.coverage_vs_control < 0.6
    assert a.control_voxel_recall == pytest.approx(a.coverage_vs_control)
    assert m.means["coverage_vs_control_mean"] == pytest.approx(a.coverage_vs_control)
    same = evaluate(c, r, c, r, full, control=control)
    assert same.apples[0].coverage_vs_control == pytest.approx(1.0)


def test_without_control_coverage_is_none_and_json_has_every_mean() -> None:
    """No control: coverage fields are None; the JSON carries every documented mean."""
    c = np.array([[0.8, 0.0, 0.6]])
    r = np.array([0.04])
    m = evaluate(c, r, c, r, _shell_snapshot(c, r))
    doc = m.to_json()
    assert doc["coverage_vs_control_mean"] is None
    for key in (
        "coverage_vs_control_mean",
        "surface_coverage_mean",
        "center_error_mm_mean",
        "volume_error_pct_abs_mean",
    ):
        assert key in doc
        assert key.removesuffix("_mean") in METRIC_DEFINITIONS
    assert doc["surface_coverage_mean"] == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(ValueError, match="control has 2 apples"):
        evaluate(c, r, c, r, _shell_snapshot(c, r), control=ControlReference((c, c), 1, "k"))
