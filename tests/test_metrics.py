"""Ground-truth metrics on synthetic data: known errors give known numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from applenbv.geometry import fibonacci_directions, sphere_volume
from applenbv.metrics import (
    APPLE_METRIC_FIELDS,
    METRIC_DEFINITIONS,
    OBSERVABLE_MIN_SURFACE,
    ControlReference,
    EpisodeMetrics,
    MapSnapshot,
    attribute_voxels,
    evaluate,
    match_apples,
    surface_coverage,
)
from applenbv.truth import AppleTruth, GroundTruth, sphere_truth

VOXEL = 0.005


def _truth(centers: np.ndarray, radii: np.ndarray) -> GroundTruth:
    return GroundTruth(tuple(sphere_truth(c, r) for c, r in zip(centers, radii, strict=True)))


def _eval(
    est_c: np.ndarray,
    est_r: np.ndarray,
    true_c: np.ndarray,
    true_r: np.ndarray,
    snap: MapSnapshot,
    control: ControlReference | None = None,
) -> EpisodeMetrics:
    """Evaluate sphere estimates against sphere truth."""
    est_r = np.asarray(est_r, dtype=np.float64)
    volumes = np.array([sphere_volume(r) for r in est_r])
    return evaluate(est_c, 2.0 * est_r, volumes, _truth(true_c, true_r), snap, control=control)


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
    """Centre offset 1.2 mm and radius +0.5 mm on r = 40 mm give exactly the expected centre,
    diameter (2 x radius) and volume errors."""
    true_c = np.array([[0.8, -0.1, 0.6], [0.8, 0.1, 0.6]])
    true_r = np.array([0.04, 0.045])
    est_c = true_c + np.array([[0.0012, 0.0, 0.0], [0.0, -0.0006, 0.0008]])
    est_r = true_r + np.array([0.0005, -0.001])
    snap = _shell_snapshot(true_c, true_r)
    m = _eval(est_c, est_r, true_c, true_r, snap)
    a0, a1 = m.apples
    assert a0.center_error_mm == pytest.approx(1.2)
    assert a1.center_error_mm == pytest.approx(1.0)
    assert a0.diameter_error_mm == pytest.approx(1.0)
    assert a1.diameter_error_mm == pytest.approx(-2.0)
    assert a0.volume_error_pct == pytest.approx(100 * ((0.0405 / 0.04) ** 3 - 1))
    assert a1.volume_error_pct == pytest.approx(100 * ((0.044 / 0.045) ** 3 - 1))
    assert a1.volume_error_pct_abs == pytest.approx(-a1.volume_error_pct)
    assert m.means["center_error_mm_mean"] == pytest.approx(1.1)
    expected_abs = (abs(a0.volume_error_pct) + abs(a1.volume_error_pct)) / 2
    assert m.means["volume_error_pct_abs_mean"] == pytest.approx(expected_abs)
    assert (m.recall, m.precision, m.invented) == (1.0, 1.0, ())
    assert all(a.observable is None for a in m.apples)


def test_errors_are_against_the_truths_centroid_caliper_and_volume() -> None:
    """A non-spherical truth (an oblate apple: caliper 80 mm, height 70 mm, centroid 3 mm below
    the surface samples' centre): the errors use its centroid, caliper diameter and volume, not
    a sphere fitted to it."""
    centre = np.array([0.8, 0.0, 0.6])
    dirs = fibonacci_directions(2000)
    surface = centre + dirs * np.array([0.04, 0.04, 0.035])
    apple = AppleTruth(
        centroid=centre - np.array([0.0, 0.0, 0.003]),
        volume_m3=4.0 / 3.0 * math.pi * 0.04 * 0.04 * 0.035,
        caliper_diameter_m=0.08,
        height_m=0.07,
        surface_points=surface,
    )
    snap = _shell_snapshot(centre[None, :], np.array([0.038]))
    estimate_volume = sphere_volume(0.039)
    m = evaluate(centre[None, :], [0.078], [estimate_volume], GroundTruth((apple,)), snap)
    (a,) = m.apples
    assert a.center_error_mm == pytest.approx(3.0)
    assert a.diameter_error_mm == pytest.approx(-2.0)
    assert a.volume_error_pct == pytest.approx(100 * (estimate_volume / apple.volume_m3 - 1))


def test_missing_and_invented_apples_set_recall_and_precision() -> None:
    """3 true apples, 2 found plus 2 invented: recall 2/3, precision 2/4, errors only on matches."""
    true_c = np.array([[0.8, -0.2, 0.6], [0.8, 0.0, 0.6], [0.8, 0.2, 0.6]])
    true_r = np.full(3, 0.04)
    est_c = np.array([[0.8, 0.2, 0.6], [0.8, -0.2, 0.601], [0.5, 0.5, 0.5], [0.8, 0.05, 0.6]])
    est_r = np.array([0.04, 0.04, 0.03, 0.04])
    m = _eval(est_c, est_r, true_c, true_r, _shell_snapshot(true_c, true_r))
    assert m.n_matched == 2
    assert m.recall == pytest.approx(2 / 3)
    assert m.precision == pytest.approx(0.5)
    assert m.invented == (2, 3)
    assert [a.estimate_index for a in m.apples] == [1, None, 0]
    assert m.apples[1].center_error_mm is None
    assert m.means["center_error_mm_mean"] == pytest.approx(0.5)


def test_attribution_is_to_the_nearest_surface_sample_within_one_voxel() -> None:
    """Points within one voxel of an apple's surface samples belong to it; farther points belong
    to nobody; between two apples the nearer surface wins."""
    centers = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]])
    radii = np.array([0.05, 0.04])
    pts = np.array(
        [
            [0.0, 0.0, 0.05 + 0.009],  # 9 mm outside apple 0 (above a sample at the pole) -> 0
            [0.0, 0.0, 0.05 - 0.011],  # 11 mm inside apple 0 -> none
            [0.2 - 0.04, 0.0, 0.0],  # on apple 1
            [0.1, 0.0, 0.0],  # between: 5 cm and 6 cm off -> none
            [0.155, 0.0, 0.0],  # 5 mm from apple 1, 10.5 cm from apple 0 -> 1
        ]
    )
    labels = attribute_voxels(pts, _truth(centers, radii), voxel_size_m=0.01)
    np.testing.assert_array_equal(labels, [0, -1, 1, -1, 1])
    assert len(attribute_voxels(np.zeros((0, 3)), _truth(centers, radii), voxel_size_m=0.01)) == 0
    with pytest.raises(ValueError, match="voxel_size_m must be positive"):
        attribute_voxels(pts, _truth(centers, radii), voxel_size_m=0.0)


def test_surface_coverage_of_a_hemisphere_is_about_half() -> None:
    """A map of exactly one hemisphere covers 0.5 of the surface (plus the one-voxel rim)."""
    c = np.array([[0.0, 0.0, 0.0]])
    r = np.array([0.045])
    surface = sphere_truth(c[0], 0.045).surface_points
    full = _shell_snapshot(c, r, keep=1.0)
    half = _shell_snapshot(c, r, keep=0.5)
    assert surface_coverage(surface, full.centers, voxel_size_m=VOXEL) == pytest.approx(
        1.0, abs=1e-3
    )
    cov = surface_coverage(surface, half.centers, voxel_size_m=VOXEL)
    rim = VOXEL / (math.pi * 0.045 / 2) * 2  # generous bound on the extra band
    assert 0.5 <= cov <= 0.5 + rim
    assert surface_coverage(surface, np.zeros((0, 3)), voxel_size_m=VOXEL) == 0.0


def test_surface_coverage_counts_only_the_apples_own_voxels() -> None:
    """Two touching apples, only apple 0 observed: apple 1's surface near the contact lies within
    a voxel of apple 0's voxels, yet its coverage is 0 (one definition: attributed voxels)."""
    c = np.array([[0.8, -0.04, 0.6], [0.8, 0.04, 0.6]])
    r = np.array([0.04, 0.04])
    only_first = _shell_snapshot(c[:1], r[:1])
    m = _eval(c, r, c, r, only_first)
    assert m.apples[0].surface_coverage == pytest.approx(1.0, abs=1e-2)
    assert m.apples[1].surface_coverage == 0.0
    assert m.apples[1].n_points == 0


def test_coverage_vs_control_is_ratio_of_attributed_voxels() -> None:
    """Half a sphere against a full control gives coverage and voxel recall near 0.5, and the
    control's own surface coverage near 1."""
    c = np.array([[0.8, 0.0, 0.6]])
    r = np.array([0.04])
    full = _shell_snapshot(c, r)
    half = _shell_snapshot(c, r, keep=0.5)
    control = ControlReference(apple_keys=(full.keys,), n_views=10, key="k", voxel_size_m=VOXEL)
    m = _eval(c, r, c, r, half, control=control)
    a = m.apples[0]
    assert a.n_points_control == len(full.keys)
    assert a.n_points == len(half.keys)
    assert a.coverage_vs_control == pytest.approx(len(half.keys) / len(full.keys))
    assert 0.45 < a.coverage_vs_control < 0.6
    assert a.control_voxel_recall == pytest.approx(a.coverage_vs_control)
    assert a.control_surface_coverage == pytest.approx(1.0, abs=1e-2)
    assert a.observable is True
    assert m.means["control_voxel_recall_mean"] == pytest.approx(a.control_voxel_recall)
    same = _eval(c, r, c, r, full, control=control)
    assert same.apples[0].coverage_vs_control == pytest.approx(1.0)


def test_control_voxel_recall_never_exceeds_one() -> None:
    """An episode that saw more than the control (the full sphere against a half control): the
    count ratio exceeds 1, the voxel recall is exactly 1."""
    c = np.array([[0.8, 0.0, 0.6]])
    r = np.array([0.04])
    half = _shell_snapshot(c, r, keep=0.5)
    control = ControlReference(apple_keys=(half.keys,), n_views=3, key="k", voxel_size_m=VOXEL)
    a = _eval(c, r, c, r, _shell_snapshot(c, r), control=control).apples[0]
    assert a.coverage_vs_control is not None
    assert a.coverage_vs_control > 1.5
    assert a.control_voxel_recall == 1.0


def test_apples_the_control_barely_sees_are_unobservable_and_left_out() -> None:
    """The control sees 20 % of apple 1 (< 30 %): it is unobservable, missing it does not lower
    recall and its numbers stay out of every mean; an estimate of it still counts as a correct
    detection for precision."""
    c = np.array([[0.8, -0.1, 0.6], [0.8, 0.1, 0.6]])
    r = np.array([0.04, 0.04])
    full = _shell_snapshot(c[:1], r[:1])
    sliver = _shell_snapshot(c[1:], r[1:], keep=0.2)
    control = ControlReference(
        apple_keys=(full.keys, sliver.keys), n_views=5, key="k", voxel_size_m=VOXEL
    )
    episode = _shell_snapshot(c, r, keep=0.6)
    missed = _eval(c[:1], r[:1], c, r, episode, control=control)
    assert [a.observable for a in missed.apples] == [True, False]
    assert missed.apples[1].control_surface_coverage < OBSERVABLE_MIN_SURFACE
    assert (missed.n_unobservable, missed.recall, missed.precision) == (1, 1.0, 1.0)
    assert missed.means["control_voxel_recall_mean"] == missed.apples[0].control_voxel_recall
    found = _eval(c + np.array([0.001, 0.0, 0.0]), r, c, r, episode, control=control)
    assert (found.n_matched, found.n_matched_observable, found.precision) == (2, 1, 1.0)
    assert found.means["center_error_mm_mean"] == pytest.approx(1.0)


def test_without_control_coverage_is_none_and_json_has_every_field() -> None:
    """No control: coverage fields are None; the JSON carries every documented mean and every
    per-apple field of APPLE_METRIC_FIELDS."""
    c = np.array([[0.8, 0.0, 0.6]])
    r = np.array([0.04])
    m = _eval(c, r, c, r, _shell_snapshot(c, r))
    doc = m.to_json()
    assert doc["coverage_vs_control_mean"] is None
    for key in (
        "control_voxel_recall_mean",
        "coverage_vs_control_mean",
        "surface_coverage_mean",
        "center_error_mm_mean",
        "diameter_error_mm_mean",
        "volume_error_pct_abs_mean",
    ):
        assert key in doc
        assert key.removesuffix("_mean") in METRIC_DEFINITIONS
    per_apple = doc["per_apple"]
    assert isinstance(per_apple, list)
    assert list(per_apple[0]) == list(APPLE_METRIC_FIELDS)
    assert doc["surface_coverage_mean"] == pytest.approx(1.0, abs=1e-3)
    two = ControlReference((c.astype(np.int64), c.astype(np.int64)), 1, "k", VOXEL)
    with pytest.raises(ValueError, match="control has 2 apples"):
        _eval(c, r, c, r, _shell_snapshot(c, r), control=two)


def test_intervals_give_coverage_flags_bounds_and_standardised_errors() -> None:
    """Two estimates of two spheres of radius 4 cm: the first's intervals hold the truth, the
    second's do not (too narrow, above it); the bounds are reported as given, and z is the error
    over the half-width facing the truth, divided by 1.96; a missed apple has none of them."""
    true_c = np.array([[0.8, -0.2, 0.6], [0.8, 0.0, 0.6], [0.8, 0.2, 0.6]])
    true_r = np.full(3, 0.04)
    truth = _truth(true_c, true_r)
    true_v = sphere_volume(0.04)
    est_d = np.array([0.081, 0.084])
    est_v = np.array([1.02 * true_v, 1.10 * true_v])
    d_ci = np.array([[0.078, 0.085], [0.083, 0.085]])
    v_ci = np.array([[0.95 * true_v, 1.10 * true_v], [1.05 * true_v, 1.20 * true_v]])
    m = evaluate(
        true_c[:2],
        est_d,
        est_v,
        truth,
        _shell_snapshot(true_c, true_r),
        estimated_diameter_ci_m=d_ci,
        estimated_volume_ci_m3=v_ci,
    )
    first, second, missed = m.apples
    assert (first.diameter_in_ci95, first.volume_in_ci95) == (True, True)
    assert (second.diameter_in_ci95, second.volume_in_ci95) == (False, False)
    assert (first.diameter_ci95_low_m, first.diameter_ci95_high_m) == (0.078, 0.085)
    assert (second.volume_ci95_low_m3, second.volume_ci95_high_m3) == pytest.approx(
        (1.05 * true_v, 1.20 * true_v)
    )
    # first: error +1 mm, truth below, lower half-width 3 mm -> z = 1 / (3 / 1.96).
    assert first.diameter_z == pytest.approx(1.0 / (3.0 / 1.959963984540054))
    # second: error +4 mm, lower half-width 1 mm -> z = 4 * 1.96 > 1.96 (outside).
    assert second.diameter_z == pytest.approx(4.0 * 1.959963984540054)
    assert second.volume_z is not None
    assert second.volume_z > 1.96
    assert missed.diameter_z is None
    assert missed.volume_in_ci95 is None
    with pytest.raises(ValueError, match="estimated_volume_ci_m3 needs 2"):
        evaluate(
            true_c[:2],
            est_d,
            est_v,
            truth,
            _shell_snapshot(true_c, true_r),
            estimated_volume_ci_m3=v_ci[:1],
        )
