"""Calibration of the per-apple intervals: standardised errors, coverage curves, the JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from applenbv.experiment.calibration import (
    NOMINAL_LEVELS,
    calibration_curves,
    two_sided_quantile,
    wilson_interval,
    write_calibration,
)
from applenbv.experiment.report import write_sweep_calibration
from applenbv.metrics import Z95, standardised_error
from experiment_synthetic import synthetic_sweep, write_synthetic_sweep


def test_two_sided_quantile_matches_tables_and_rejects_bad_levels() -> None:
    """z(0.95) = 1.95996, z(0.68) = 0.99446, z(0.5) = 0.67449; a level outside (0, 1) fails
    naming it."""
    assert two_sided_quantile(0.95) == pytest.approx(1.959964, abs=1e-6)
    assert two_sided_quantile(0.68) == pytest.approx(0.994458, abs=1e-6)
    assert two_sided_quantile(0.5) == pytest.approx(0.674490, abs=1e-6)
    for bad in (0.0, 1.0, -0.1, math.nan):
        with pytest.raises(ValueError, match="level"):
            two_sided_quantile(bad)


def test_wilson_interval_matches_the_formula() -> None:
    """5 of 10 at 95 %: (0.2366, 0.7634); 10 of 10 reaches 1 but not below 0.72; n = 0 is NaN."""
    low, high = wilson_interval(5, 10)
    assert (low, high) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    low, high = wilson_interval(10, 10)
    assert high == 1.0
    assert 0.70 < low < 0.73
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_standardised_error_uses_the_side_facing_the_truth() -> None:
    """An asymmetric interval (volume): the truth above the estimate is scaled by the upper
    half-width, below by the lower one; |z| <= 1.96 exactly when the truth is inside."""
    estimate, low, high = 10.0, 8.0, 14.0  # lower half-width 2, upper 4
    assert standardised_error(estimate, 12.0, low, high) == pytest.approx(-2.0 / (4.0 / Z95))
    assert standardised_error(estimate, 9.0, low, high) == pytest.approx(1.0 / (2.0 / Z95))
    for truth in np.linspace(5.0, 17.0, 121):
        z = standardised_error(estimate, float(truth), low, high)
        assert z is not None
        assert (abs(z) <= Z95 + 1e-12) == (low <= truth <= high)
    assert standardised_error(estimate, 9.0, math.nan, high) is None
    assert standardised_error(estimate, estimate, low, high) == 0.0
    assert standardised_error(estimate, 9.0, estimate, high) == math.inf


def _rows(zs: list[str], **extra: str) -> list[dict[str, str]]:
    base = {"planner": "nbv", "views": "3", "detected": "1", "observable": "1", "volume_z": ""}
    return [{**base, **extra, "diameter_z": z} for z in zs]


def test_calibration_curve_counts_the_apples_inside_each_scaled_interval() -> None:
    """|z| of 0.1, 1.0, 1.7, 2.0, 3.0 (signs mixed) against z_p of 0.674, 0.994, 1.282, 1.645,
    1.960, 2.576: 1, 1, 2, 2, 3 and 4 of 5 inside; missed, unobservable and interval-less apples
    do not count."""
    rows = _rows(["0.1", "-1.0", "1.7", "-2.0", "3.0"])
    rows += _rows(["0.0"], detected="0") + _rows(["0.0"], observable="0") + _rows([""])
    (curve,) = calibration_curves(rows)
    assert (curve.planner, curve.views, curve.quantity, curve.n) == ("nbv", 3, "diameter", 5)
    assert curve.levels == NOMINAL_LEVELS
    assert curve.observed == pytest.approx((0.2, 0.2, 0.4, 0.4, 0.6, 0.8))
    assert curve.median_abs_z == pytest.approx(1.7)
    for o, lo, hi in zip(curve.observed, curve.ci_low, curve.ci_high, strict=True):
        assert lo <= o <= hi


def test_calibrated_intervals_lie_on_the_diagonal_and_overconfident_ones_below(
    tmp_path: Path,
) -> None:
    """Synthetic sweep: nbv's errors are N(0, 1) in units of its sigma (calibrated), random's
    N(0, 2) (over-confident): nbv's observed coverage is within its Wilson band of the nominal
    level, random's below nbv's at every level; calibration.json holds the same numbers."""
    rows = synthetic_sweep()
    curves = calibration_curves(rows["apples"])
    by = {(c.planner, c.views, c.quantity): c for c in curves}
    for quantity in ("diameter", "volume"):
        nbv = by[("nbv", 3, quantity)]
        random = by[("random", 3, quantity)]
        assert nbv.n == random.n == 12 * 2 * 4
        for level, lo, hi in zip(nbv.levels, nbv.ci_low, nbv.ci_high, strict=True):
            assert lo - 0.02 <= level <= hi + 0.02, (quantity, level, lo, hi)
        assert all(r < n for r, n in zip(random.observed, nbv.observed, strict=True))
    path = write_calibration(tmp_path, rows["apples"])
    document = json.loads(path.read_text(encoding="utf-8"))
    assert document["levels"] == list(NOMINAL_LEVELS)
    stored = {(c["planner"], c["views"], c["quantity"]): c for c in document["curves"]}
    assert stored[("nbv", 3, "diameter")]["observed"] == list(by[("nbv", 3, "diameter")].observed)


def test_sweep_calibration_is_written_from_apples_csv(tmp_path: Path) -> None:
    """write_sweep_calibration reads the sweep's apples.csv back and writes calibration.json;
    an output directory without apples.csv gives a file with no curves."""
    write_synthetic_sweep(tmp_path / "sweep")
    document = json.loads(write_sweep_calibration(tmp_path / "sweep").read_text("utf-8"))
    assert {c["planner"] for c in document["curves"]} == {"nbv", "random", "random-view"}
    (tmp_path / "empty").mkdir()
    empty = json.loads(write_sweep_calibration(tmp_path / "empty").read_text("utf-8"))
    assert empty["curves"] == []
