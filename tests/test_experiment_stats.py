"""Statistics of a sweep: bootstrap intervals, paired Wilcoxon tests, effect sizes, targets."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats as sps

from applenbv.experiment.stats import (
    bootstrap_ci,
    curves,
    paired_tests,
    rank_biserial,
    summarize,
    target_checks,
)
from applenbv.experiment.tables import TRIAL_COLUMNS, format_value
from experiment_synthetic import synthetic_sweep


def _rows(
    values: dict[str, list[float]], metric: str = "coverage_vs_control_mean"
) -> list[dict[str, str]]:
    rows = []
    for planner, vals in values.items():
        for scene, v in enumerate(vals):
            row = {c: "" for c in TRIAL_COLUMNS}
            row.update(
                planner=planner,
                views="3",
                scene=f"generated:{scene}",
                leaf_density="0.0",
                seed="0",
                status="ok",
            )
            row[metric] = format_value(v)
            rows.append(row)
    return rows


def test_bootstrap_ci_is_seeded_and_brackets_the_mean() -> None:
    """Same seed, same interval; the interval contains the sample mean and narrows with n."""
    rng = np.random.default_rng(3)
    small = rng.normal(10.0, 2.0, size=10)
    large = rng.normal(10.0, 2.0, size=400)
    assert bootstrap_ci(small, seed=5) == bootstrap_ci(small, seed=5)
    assert bootstrap_ci(small, seed=5) != bootstrap_ci(small, seed=6)
    lo, hi = bootstrap_ci(small)
    assert lo < float(np.mean(small)) < hi
    lo_l, hi_l = bootstrap_ci(large)
    assert hi_l - lo_l < hi - lo


def test_bootstrap_ci_covers_the_true_mean_about_95_percent_of_the_time() -> None:
    """Over 300 samples of 40 normal values the 95% interval holds the true mean 88-99% of
    the time (a percentile bootstrap is slightly anti-conservative at small n)."""
    rng = np.random.default_rng(11)
    hits = 0
    for i in range(300):
        sample = rng.normal(1.0, 0.5, size=40)
        lo, hi = bootstrap_ci(sample, n_resamples=600, seed=i)
        hits += int(lo <= 1.0 <= hi)
    assert 0.88 <= hits / 300 <= 0.99


def test_bootstrap_ci_degenerate_samples() -> None:
    """Empty (or all-NaN) samples give NaN, one value gives a zero-width interval; bad
    parameters are errors naming the argument."""
    assert all(math.isnan(x) for x in bootstrap_ci([math.nan]))
    assert bootstrap_ci([2.5]) == (2.5, 2.5)
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_ci([1.0, 2.0], confidence=1.5)
    with pytest.raises(ValueError, match="n_resamples"):
        bootstrap_ci([1.0, 2.0], n_resamples=0)


def test_rank_biserial_values() -> None:
    """+1 when every difference is positive, -1 when negative; d = [1, -2, 3] has signed ranks
    R+ = 4, R- = 2, so r = 1/3; zeros are dropped; all zeros is NaN."""
    assert rank_biserial([0.1, 0.2, 0.3]) == 1.0
    assert rank_biserial([-0.1, -5.0]) == -1.0
    assert rank_biserial([1.0, -2.0, 3.0, 0.0]) == pytest.approx(1.0 / 3.0)
    assert math.isnan(rank_biserial([0.0, 0.0]))


def test_paired_test_matches_scipy_and_finds_a_real_difference() -> None:
    """nbv = baseline + 0.1 on every scene: p-value equals scipy's paired Wilcoxon, p < 0.001,
    effect size +1 and nbv is the better planner; the pairing is by scene, not by row order."""
    rng = np.random.default_rng(0)
    base = rng.uniform(0.5, 0.8, size=20)
    nbv = base + 0.1 + rng.normal(0.0, 0.01, size=20)
    rows = _rows({"nbv": list(nbv), "random": list(base)})
    shuffled = [rows[i] for i in rng.permutation(len(rows))]
    (test,) = paired_tests(shuffled, ["coverage_vs_control_mean"])
    expected = sps.wilcoxon(nbv, base)
    assert test.baseline == "random"
    assert test.n_pairs == 20
    assert test.p_value == pytest.approx(expected.pvalue)
    assert test.p_value < 1e-3
    assert test.rank_biserial == 1.0
    assert test.better == "reference"
    assert test.mean_difference == pytest.approx(float(np.mean(nbv - base)))
    assert (test.n_higher, test.n_lower) == (20, 0)
    assert 0.0 < test.ci_low < test.mean_difference < test.ci_high


def test_paired_test_counts_each_sign_and_its_interval_is_seeded_over_the_pairs() -> None:
    """Differences +0.1, +0.1, -0.1, 0 over four scenes: 2 higher, 1 lower, 1 tie; the
    interval is the bootstrap interval of those four differences (seed 0) and holds the
    mean."""
    rows = _rows({"nbv": [0.6, 0.7, 0.4, 0.5], "random": [0.5, 0.6, 0.5, 0.5]})
    (test,) = paired_tests(rows, ["coverage_vs_control_mean"])
    assert (test.n_higher, test.n_lower, test.n_ties, test.n_pairs) == (2, 1, 1, 4)
    expected = bootstrap_ci(np.array([0.6, 0.7, 0.4, 0.5]) - np.array([0.5, 0.6, 0.5, 0.5]))
    assert (test.ci_low, test.ci_high) == pytest.approx(expected)
    assert test.ci_low <= test.mean_difference <= test.ci_high


def test_paired_test_direction_of_a_lower_is_better_metric() -> None:
    """For centre error a smaller nbv value is better; unpaired scenes are not used."""
    rows = _rows(
        {"nbv": [1.0, 1.1, 0.9, 1.2, 1.0, 0.8], "random": [2.0, 2.5, 1.5, 3.0, 2.2]},
        "center_error_mm_mean",
    )
    (test,) = paired_tests(rows, ["center_error_mm_mean"])
    assert test.n_pairs == 5
    assert test.better == "reference"
    assert test.rank_biserial == -1.0


def test_paired_test_without_differences_is_undefined_not_significant() -> None:
    """Identical planners: every pair ties, the p-value is NaN and the verdict is a tie."""
    rows = _rows({"nbv": [0.5, 0.6, 0.7], "random": [0.5, 0.6, 0.7]})
    (test,) = paired_tests(rows, ["coverage_vs_control_mean"])
    assert test.n_ties == 3
    assert math.isnan(test.p_value)
    assert test.better == "tie"


def test_summarize_matches_numpy_and_ignores_failures() -> None:
    """Per condition: mean and median as numpy computes them over successful trials; undefined
    values are counted, not averaged."""
    data = synthetic_sweep(8)
    summaries = summarize(data["trials"], ["coverage_vs_control_mean"])
    ok = [r for r in data["trials"] if r["status"] == "ok"]
    for s in summaries:
        vals = [
            float(r["coverage_vs_control_mean"])
            for r in ok
            if (r["planner"], int(r["views"]), float(r["leaf_density"]))
            == (s.planner, s.views, s.leaf_density)
        ]
        assert s.n == len(vals) == 8
        assert s.mean == pytest.approx(np.mean(vals))
        assert s.median == pytest.approx(np.median(vals))
        assert s.ci_low <= s.mean <= s.ci_high
    assert summaries[0].planner == "nbv"
    rows = _rows({"nbv": [1.0, math.nan, 3.0]}, "center_error_mm_mean")
    (s,) = summarize(rows, ["center_error_mm_mean"])
    assert (s.n, s.n_undefined, s.mean) == (2, 1, 2.0)


def test_curves_rise_with_views_in_the_synthetic_sweep() -> None:
    """The synthetic coverage grows with every move; the curve has every prefix 0..3."""
    data = synthetic_sweep(10)
    points = [p for p in curves(data["curves"], "coverage_vs_control_mean") if p.planner == "nbv"]
    zero = [p for p in points if p.leaf_density == 0.0]
    assert [p.views for p in zero] == [0, 1, 2, 3]
    assert all(a.mean < b.mean for a, b in itertools.pairwise(zero))


def test_target_checks_report_met_and_missed() -> None:
    """The synthetic nbv (coverage 0.97, centre error ~1 mm) meets the coverage, CI and centre
    targets and every apple with >= 30% visible surface (4 of 5 per trial) is detected; a
    sweep with 5.5 mm centre error misses, and a missing baseline makes the CI check n/a."""
    data = synthetic_sweep(15)
    checks = {c.name: c for c in target_checks(data["trials"], data["apples"])}
    assert checks["coverage vs control"].met is True
    assert checks["coverage vs control"].measured == pytest.approx(0.97, abs=0.02)
    assert checks["coverage CI above random's"].met is True
    assert checks["centre error (mm)"].met is True
    assert checks["visible apples detected"].met is True
    assert checks["visible apples detected"].detail == "n=60"
    high = _rows({"nbv": [5.0, 6.0]}, "center_error_mm_mean")
    missed = {c.name: c for c in target_checks(high, [])}
    assert missed["centre error (mm)"].met is False
    assert missed["centre error (mm)"].measured == pytest.approx(5.5)
    assert missed["coverage CI above random's"].met is None
