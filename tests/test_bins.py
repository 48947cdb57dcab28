"""Hemisphere-octant bins through the Python API: the definition, bad input, hostile arrays."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import applenbv
from applenbv import FRONT_BINS, NbvError, bin_counts, bin_direction, bin_indices

CENTER = np.array([0.8, -0.0749, 0.615])
BASE = np.zeros(3)


def reference_bins(points: np.ndarray, center: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """The bin definition written independently in numpy (world azimuths subtracted)."""
    d = points - center
    u_angle = math.atan2(toward[1] - center[1], toward[0] - center[0])
    phi = np.mod(np.arctan2(d[:, 1], d[:, 0]) - u_angle, 2 * np.pi)
    sector = np.minimum(np.floor(phi / (np.pi / 4)).astype(np.int64), 7)
    bins: np.ndarray = np.where(d[:, 2] >= 0, sector, sector + 8)
    return bins


def test_bins_match_the_definition_on_random_points() -> None:
    rng = np.random.default_rng(3)
    points = CENTER + rng.normal(scale=0.05, size=(5000, 3))
    got = bin_indices(points, CENTER, BASE)
    assert got.dtype == np.int64
    assert got.shape == (5000,)
    np.testing.assert_array_equal(got, reference_bins(points, CENTER, BASE))
    counts = bin_counts(points, CENTER, BASE)
    assert counts.shape == (16,)
    assert counts.dtype == np.int64
    np.testing.assert_array_equal(counts, np.bincount(got, minlength=16))
    assert (counts > 0).all(), "5000 Gaussian points reach every bin"


def test_bin_zero_faces_the_base_and_sectors_turn_counter_clockwise() -> None:
    """From an apple on +x, the base is at -x: bin 0 is just counter-clockwise of -x."""
    c = np.array([1.0, 0.0, 0.5])
    ccw_of_base = c + np.array(
        [-0.05, -0.005, 0.01]
    )  # azimuth slightly past 0 (ccw about +z from -x is -y)
    cw_of_base = c + np.array([-0.05, 0.005, 0.01])
    below = c + np.array([-0.05, -0.005, -0.01])
    np.testing.assert_array_equal(
        bin_indices(np.array([ccw_of_base, cw_of_base, below]), c, BASE), [0, 7, 8]
    )


def test_front_bins_are_the_ones_facing_the_base() -> None:
    assert FRONT_BINS == (0, 1, 6, 7, 8, 9, 14, 15)
    assert isinstance(FRONT_BINS, tuple)
    u = (BASE - CENTER)[:2] / np.linalg.norm((BASE - CENTER)[:2])
    for b in range(16):
        v = bin_direction(b, CENTER, BASE)
        assert v.shape == (3,)
        assert abs(np.linalg.norm(v) - 1.0) < 1e-12
        assert (float(v[:2] @ u) > 0) == (b in FRONT_BINS)
        assert bin_indices((CENTER + 0.04 * v)[None, :], CENTER, BASE)[0] == b


def test_empty_points_give_empty_results() -> None:
    assert bin_indices(np.zeros((0, 3)), CENTER, BASE).shape == (0,)
    assert bin_indices([], CENTER, BASE).shape == (0,)
    np.testing.assert_array_equal(bin_counts([], CENTER, BASE), np.zeros(16))


@pytest.mark.parametrize(
    ("call", "exc", "words"),
    [
        (lambda: bin_indices(np.zeros((4, 2)), CENTER, BASE), ValueError, "points must have shape"),
        (lambda: bin_indices(np.zeros((4, 3)), [0, 0], BASE), ValueError, "center must have shape"),
        (lambda: bin_indices(np.zeros((4, 3)), [np.nan, 0, 0], BASE), NbvError, "center"),
        (
            lambda: bin_indices(np.zeros((4, 3)), CENTER, CENTER + np.array([0.0, 0.0, 1.0])),
            NbvError,
            "toward",
        ),
        (lambda: bin_indices([[0.0, np.inf, 0.0]], CENTER, BASE), NbvError, "points"),
        (lambda: bin_indices(np.array([["a", "b", "c"]]), CENTER, BASE), TypeError, "points"),
        (lambda: bin_direction(16, CENTER, BASE), NbvError, "bin must be a bin index"),
        (lambda: bin_direction(-1, CENTER, BASE), NbvError, "got -1"),
        (lambda: bin_counts(np.zeros((2, 3)), CENTER, "base"), TypeError, "toward_in_world"),
    ],
)
def test_bad_input_is_named(call: object, exc: type[Exception], words: str) -> None:
    assert callable(call)
    with pytest.raises(exc, match=words):
        call()


def test_nbv_error_is_the_package_error() -> None:
    with pytest.raises(applenbv.NbvError):
        bin_direction(99, CENTER, BASE)


@given(
    hnp.arrays(
        dtype=st.sampled_from([np.float64, np.float32, np.int64, np.bool_]),
        shape=hnp.array_shapes(min_dims=1, max_dims=3, max_side=6),
    ),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=4),
)
def test_hostile_arrays_raise_clean_errors(points: np.ndarray, center: list[float]) -> None:
    """Any array and any centre: a result of the right shape or a ValueError/TypeError."""
    try:
        out = bin_indices(points, center, BASE)
    except (ValueError, TypeError):
        return
    assert out.shape == (points.shape[0],)
    assert ((out >= 0) & (out < 16)).all()


@given(
    hnp.arrays(
        np.float64,
        st.tuples(st.integers(0, 30), st.just(3)),
        elements=st.floats(-1e6, 1e6, allow_nan=False),
    )
)
def test_finite_points_always_get_a_bin_and_counts_partition_them(points: np.ndarray) -> None:
    out = bin_indices(points, CENTER, BASE)
    assert ((out >= 0) & (out < 16)).all()
    assert int(bin_counts(points, CENTER, BASE).sum()) == points.shape[0]
