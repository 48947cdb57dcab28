"""Statistics of a sweep: per-condition summaries, paired tests, curves and the issue's targets.

Conditions
    A condition is ``(planner, views, leaf_density)``; its sample is one value per trial (one
    per scene and seed) of a trial-level metric such as ``coverage_vs_control_mean`` (the mean
    over the trial's apples). Trials that failed, and trials where the metric is undefined (for
    example no apple matched, so no centre error), are left out and counted.

Summaries (:func:`summarize`)
    mean, median and a 95% percentile bootstrap confidence interval of the mean
    (:func:`bootstrap_ci`: 2000 resamples from ``numpy.random.default_rng(seed)``, so the interval
    is reproducible).

Paired tests (:func:`paired_tests`)
    ``nbv`` against each other planner at the same views and leaf density, paired on
    ``(scene, seed)`` (the paired design guarantees the same scenes): the Wilcoxon signed-rank
    test (:func:`scipy.stats.wilcoxon`, two-sided, ``zero_method="wilcox"``: tied pairs are
    dropped, ``method="auto"``: exact for fewer than 50 pairs without ties, normal approximation
    otherwise) and the matched-pairs rank-biserial correlation as the effect size
    (:func:`rank_biserial`: ``(R+ - R-) / (R+ + R-)`` over the signed ranks of the non-zero
    differences ``nbv - baseline``; +1 means ``nbv`` is larger in every pair, -1 smaller).
    When every pair ties the test is undefined and its p-value is NaN. Each test also counts
    the pairs where the reference is higher and lower, and gives a 95 % percentile bootstrap
    interval of the mean difference (resampled over the pairs, seed 0).

Curves (:func:`curves`)
    The same summary at every prefix ``views = 0 .. max(views)`` from ``curves.csv``.
"""

from __future__ import annotations

import math
import warnings
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import stats as sps

__all__ = [
    "METRICS",
    "ConditionSummary",
    "CurvePoint",
    "MetricInfo",
    "PairedTest",
    "TargetCheck",
    "bootstrap_ci",
    "curves",
    "paired_tests",
    "planner_order",
    "rank_biserial",
    "summarize",
    "target_checks",
    "value",
]

FloatArray = npt.NDArray[np.float64]
Rows = Sequence[Mapping[str, str]]

#: Bootstrap resamples of :func:`bootstrap_ci`.
N_RESAMPLES = 2000
#: Confidence level of the intervals.
CONFIDENCE = 0.95


@dataclass(frozen=True)
class MetricInfo:
    """How a trial-level metric is labelled and which way is better.

    Attributes
    ----------
    column : str
        Column of ``trials.csv``.
    label : str
        Axis/table label with its unit.
    higher_is_better : bool
        Direction of improvement.
    """

    column: str
    label: str
    higher_is_better: bool


#: The metrics summarised, tested and plotted (trial level, ``trials.csv`` columns).
METRICS: tuple[MetricInfo, ...] = (
    MetricInfo("control_voxel_recall_mean", "control voxel recall (mean over apples)", True),
    MetricInfo("coverage_vs_control_mean", "coverage vs control (mean over apples)", True),
    MetricInfo("surface_coverage_mean", "surface coverage (mean over apples)", True),
    MetricInfo("recall", "detection recall", True),
    MetricInfo("precision", "detection precision", True),
    MetricInfo("center_error_mm_mean", "centre error (mm, mean over matched apples)", False),
    MetricInfo("volume_error_pct_abs_mean", "|volume error| (%, mean over matched apples)", False),
    MetricInfo("diameter_error_mm_mean", "diameter error (mm, signed, mean)", False),
    MetricInfo("selection_ms_mean", "selection time (ms, mean per request)", False),
)


def metric_info(column: str) -> MetricInfo:
    """The :class:`MetricInfo` of a column (a plain one for columns not in :data:`METRICS`)."""
    for info in METRICS:
        if info.column == column:
            return info
    return MetricInfo(column, column, True)


def value(row: Mapping[str, str], column: str) -> float:
    """A CSV cell as a float (NaN when empty or not a number)."""
    text = row.get(column, "")
    try:
        return float(text) if text not in ("", None) else math.nan
    except (TypeError, ValueError):
        return math.nan


def bootstrap_ci(
    values: Sequence[float] | FloatArray,
    *,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean.

    Parameters
    ----------
    values : sequence of float
        The sample (NaNs are dropped).
    confidence : float
        Confidence level in (0, 1), default 0.95.
    n_resamples : int
        Bootstrap resamples, default 2000.
    seed : int
        Seed of ``numpy.random.default_rng`` (same seed, same interval).

    Returns
    -------
    tuple of float
        ``(low, high)``; ``(nan, nan)`` for an empty sample, ``(x, x)`` for a single value.

    Raises
    ------
    ValueError
        If ``confidence`` is not in (0, 1) or ``n_resamples`` < 1.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples}")
    sample = np.asarray(values, dtype=np.float64)
    sample = sample[np.isfinite(sample)]
    if len(sample) == 0:
        return (math.nan, math.nan)
    if len(sample) == 1:
        return (float(sample[0]), float(sample[0]))
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(sample), size=(n_resamples, len(sample)))
    means = sample[picks].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return (float(low), float(high))


@dataclass(frozen=True)
class ConditionSummary:
    """One metric in one condition.

    Attributes
    ----------
    planner : str
    views : int
    leaf_density : float
    metric : str
        ``trials.csv`` column.
    n : int
        Trials with a defined value.
    n_undefined : int
        Successful trials where the metric is undefined (e.g. nothing matched).
    mean, median, ci_low, ci_high : float
        NaN when ``n`` is 0.
    """

    planner: str
    views: int
    leaf_density: float
    metric: str
    n: int
    n_undefined: int
    mean: float
    median: float
    ci_low: float
    ci_high: float


def _ok(rows: Iterable[Mapping[str, str]]) -> list[Mapping[str, str]]:
    return [r for r in rows if r.get("status", "ok") == "ok"]


def _condition(row: Mapping[str, str]) -> tuple[str, int, float]:
    return (row["planner"], int(row["views"]), float(row["leaf_density"]))


def planner_order(planners: Iterable[str]) -> list[str]:
    """``nbv`` first, then the others alphabetically."""
    unique = sorted(set(planners))
    return sorted(unique, key=lambda p: (p != "nbv", p))


def summarize(
    rows: Rows, metrics: Sequence[str] | None = None, *, seed: int = 0
) -> list[ConditionSummary]:
    """Mean, median and bootstrap CI of each metric in each condition.

    Parameters
    ----------
    rows : sequence of mapping
        ``trials.csv`` rows (failed trials are ignored).
    metrics : sequence of str, optional
        Columns to summarise (default: every :data:`METRICS` column).
    seed : int
        Bootstrap seed.

    Returns
    -------
    list of ConditionSummary
        Sorted by leaf density, views, planner (``nbv`` first), metric order.
    """
    columns = [m.column for m in METRICS] if metrics is None else list(metrics)
    groups: dict[tuple[str, int, float], list[Mapping[str, str]]] = defaultdict(list)
    for row in _ok(rows):
        groups[_condition(row)].append(row)
    order = {p: i for i, p in enumerate(planner_order(k[0] for k in groups))}
    out = []
    for key in sorted(groups, key=lambda k: (k[2], k[1], order[k[0]])):
        for column in columns:
            values = np.array([value(r, column) for r in groups[key]], dtype=np.float64)
            finite = values[np.isfinite(values)]
            low, high = bootstrap_ci(finite, seed=seed)
            out.append(
                ConditionSummary(
                    planner=key[0],
                    views=key[1],
                    leaf_density=key[2],
                    metric=column,
                    n=len(finite),
                    n_undefined=len(values) - len(finite),
                    mean=float(np.mean(finite)) if len(finite) else math.nan,
                    median=float(np.median(finite)) if len(finite) else math.nan,
                    ci_low=low,
                    ci_high=high,
                )
            )
    return out


def rank_biserial(differences: Sequence[float] | FloatArray) -> float:
    """Matched-pairs rank-biserial correlation of paired differences.

    Parameters
    ----------
    differences : sequence of float
        ``x - y`` per pair (NaNs dropped).

    Returns
    -------
    float
        ``(R+ - R-) / (R+ + R-)`` where ``R+`` (``R-``) is the sum of the ranks of ``|d|`` over
        the positive (negative) differences, zeros dropped, ties given their average rank; in
        [-1, 1]; NaN when no difference is non-zero.
    """
    d = np.asarray(differences, dtype=np.float64)
    d = d[np.isfinite(d) & (d != 0.0)]
    if len(d) == 0:
        return math.nan
    ranks = sps.rankdata(np.abs(d))
    plus = float(ranks[d > 0].sum())
    minus = float(ranks[d < 0].sum())
    return (plus - minus) / (plus + minus)


@dataclass(frozen=True)
class PairedTest:
    """``reference`` against ``baseline`` on one metric at one (views, leaf density).

    Attributes
    ----------
    metric : str
    views : int
    leaf_density : float
    reference, baseline : str
        Planner names (``reference - baseline`` is the difference).
    n_pairs : int
        Pairs ``(scene, seed)`` where both values are defined.
    n_ties : int
        Pairs with equal values (dropped by the test).
    mean_difference, median_difference : float
        Of ``reference - baseline``.
    statistic : float
        Wilcoxon statistic (NaN when undefined).
    p_value : float
        Two-sided p-value (NaN when every pair ties or there are no pairs).
    rank_biserial : float
        Effect size (see :func:`rank_biserial`).
    better : str
        ``"reference"``, ``"baseline"`` or ``"tie"`` by the metric's direction and the mean
        difference.
    n_higher, n_lower : int
        Pairs where ``reference - baseline`` is positive / negative (``n_higher + n_lower +
        n_ties == n_pairs``).
    ci_low, ci_high : float
        95 % percentile bootstrap interval of the mean difference (:func:`bootstrap_ci`, seed
        0: resampled over the pairs); NaN without pairs.
    """

    metric: str
    views: int
    leaf_density: float
    reference: str
    baseline: str
    n_pairs: int
    n_ties: int
    mean_difference: float
    median_difference: float
    statistic: float
    p_value: float
    rank_biserial: float
    better: str
    n_higher: int
    n_lower: int
    ci_low: float
    ci_high: float


def _wilcoxon(differences: FloatArray) -> tuple[float, float]:
    """Wilcoxon signed-rank statistic and two-sided p-value (NaN when undefined)."""
    nonzero = differences[differences != 0.0]
    if len(nonzero) == 0:
        return (math.nan, math.nan)
    # scipy warns about ties/small samples when it switches method; the method is documented
    # above and the warning would only repeat it.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = sps.wilcoxon(differences, zero_method="wilcox", alternative="two-sided")
    return (float(result.statistic), float(result.pvalue))


def paired_tests(
    rows: Rows, metrics: Sequence[str] | None = None, *, reference: str = "nbv"
) -> list[PairedTest]:
    """Paired Wilcoxon signed-rank tests of ``reference`` against every other planner.

    Parameters
    ----------
    rows : sequence of mapping
        ``trials.csv`` rows.
    metrics : sequence of str, optional
        Columns to test (default: every :data:`METRICS` column).
    reference : str
        The planner compared with the others (default ``nbv``).

    Returns
    -------
    list of PairedTest
        One per metric, views, leaf density and baseline present in the rows; empty when the
        reference planner is absent.
    """
    columns = [m.column for m in METRICS] if metrics is None else list(metrics)
    table: dict[tuple[str, int, float], dict[tuple[str, int], Mapping[str, str]]] = defaultdict(
        dict
    )
    for row in _ok(rows):
        table[_condition(row)][(row["scene"], int(row["seed"]))] = row
    planners = planner_order(k[0] for k in table)
    cells = sorted({(k[1], k[2]) for k in table}, key=lambda c: (c[1], c[0]))
    out = []
    for views, density in cells:
        ref_rows = table.get((reference, views, density))
        if not ref_rows:
            continue
        for baseline in planners:
            base_rows = table.get((baseline, views, density))
            if baseline == reference or not base_rows:
                continue
            shared = sorted(set(ref_rows) & set(base_rows))
            for column in columns:
                out.append(
                    _paired(
                        column, views, density, reference, baseline, ref_rows, base_rows, shared
                    )
                )
    return out


def _paired(
    column: str,
    views: int,
    density: float,
    reference: str,
    baseline: str,
    ref_rows: Mapping[tuple[str, int], Mapping[str, str]],
    base_rows: Mapping[tuple[str, int], Mapping[str, str]],
    shared: Sequence[tuple[str, int]],
) -> PairedTest:
    x = np.array([value(ref_rows[k], column) for k in shared], dtype=np.float64)
    y = np.array([value(base_rows[k], column) for k in shared], dtype=np.float64)
    keep = np.isfinite(x) & np.isfinite(y)
    d = x[keep] - y[keep]
    statistic, p_value = _wilcoxon(d)
    mean_d = float(np.mean(d)) if len(d) else math.nan
    ci_low, ci_high = bootstrap_ci(d, seed=0)
    info = metric_info(column)
    if not len(d) or mean_d == 0.0:
        better = "tie"
    elif (mean_d > 0.0) == info.higher_is_better:
        better = "reference"
    else:
        better = "baseline"
    return PairedTest(
        metric=column,
        views=views,
        leaf_density=density,
        reference=reference,
        baseline=baseline,
        n_pairs=len(d),
        n_ties=int(np.sum(d == 0.0)),
        mean_difference=mean_d,
        median_difference=float(np.median(d)) if len(d) else math.nan,
        statistic=statistic,
        p_value=p_value,
        rank_biserial=rank_biserial(d),
        better=better,
        n_higher=int(np.sum(d > 0.0)),
        n_lower=int(np.sum(d < 0.0)),
        ci_low=ci_low,
        ci_high=ci_high,
    )


@dataclass(frozen=True)
class CurvePoint:
    """A metric after ``views`` moves for one planner and leaf density (mean and CI)."""

    planner: str
    leaf_density: float
    views: int
    n: int
    mean: float
    ci_low: float
    ci_high: float


def curves(rows: Rows, metric: str, *, seed: int = 0) -> list[CurvePoint]:
    """A metric against the number of views, per planner and leaf density.

    Parameters
    ----------
    rows : sequence of mapping
        ``curves.csv`` rows (every prefix ``views = 0 .. max``).
    metric : str
        The column.
    seed : int
        Bootstrap seed.

    Returns
    -------
    list of CurvePoint
        Sorted by planner (``nbv`` first), leaf density and views.
    """
    summaries = summarize(rows, [metric], seed=seed)
    order = {p: i for i, p in enumerate(planner_order(s.planner for s in summaries))}
    points = [
        CurvePoint(s.planner, s.leaf_density, s.views, s.n, s.mean, s.ci_low, s.ci_high)
        for s in summaries
    ]
    return sorted(points, key=lambda c: (order[c.planner], c.leaf_density, c.views))


@dataclass(frozen=True)
class TargetCheck:
    """One target of issue 6, measured.

    Attributes
    ----------
    name : str
        What is checked.
    condition : str
        The condition measured (planner, views, density).
    target : str
        The target, as text.
    measured : float
        The measured number (NaN when there is no data).
    met : bool or None
        Whether it is met (``None`` when it cannot be measured).
    detail : str
        How far it is from the target, and the sample size.
    """

    name: str
    condition: str
    target: str
    measured: float
    met: bool | None
    detail: str


def _find(
    summaries: Sequence[ConditionSummary], planner: str, views: int, density: float, metric: str
) -> ConditionSummary | None:
    for s in summaries:
        if (s.planner, s.views, s.leaf_density, s.metric) == (planner, views, density, metric):
            return s
    return None


def _check(
    name: str, condition: str, target: str, measured: float, ok: bool, n: int
) -> TargetCheck:
    if not math.isfinite(measured):
        return TargetCheck(name, condition, target, measured, None, f"no data (n={n})")
    return TargetCheck(name, condition, target, measured, ok, f"n={n}")


def target_checks(
    trials: Rows,
    apples: Rows,
    *,
    views: int = 3,
    occluded_density: float = 0.3,
    seed: int = 0,
) -> list[TargetCheck]:
    """The issue-6 targets, measured on a sweep.

    Without occluders (density 0), ``nbv`` after ``views`` moves: mean coverage vs control
    >= 0.95 and its CI's lower bound above ``random``'s upper bound; mean centre error <= 1.5 mm;
    mean absolute volume error <= 3 %. With leaf density ``occluded_density``: every apple that
    is observable (shows >= 30 % of its surface to the control, ``observable``) is detected by
    ``nbv`` and has an absolute volume error <= 8 %.

    Parameters
    ----------
    trials, apples : sequence of mapping
        ``trials.csv`` and ``apples.csv`` rows.
    views : int
        The view count the targets are stated for (3; the largest available view count is used
        when 3 was not run).
    occluded_density : float
        The occluded condition (0.3).
    seed : int
        Bootstrap seed.

    Returns
    -------
    list of TargetCheck
        In the order above.
    """
    ok = _ok(trials)
    available = sorted({int(r["views"]) for r in ok})
    if not available:
        return []
    v = views if views in available else available[-1]
    summaries = summarize(ok, seed=seed)
    cond = f"nbv, {v} moves, density 0"
    checks = []
    cov = _find(summaries, "nbv", v, 0.0, "coverage_vs_control_mean")
    mean = cov.mean if cov else math.nan
    checks.append(
        _check("coverage vs control", cond, ">= 0.95", mean, mean >= 0.95, cov.n if cov else 0)
    )
    rnd = _find(summaries, "random", v, 0.0, "coverage_vs_control_mean")
    if cov and rnd and math.isfinite(cov.ci_low) and math.isfinite(rnd.ci_high):
        gap = cov.ci_low - rnd.ci_high
        checks.append(
            TargetCheck(
                "coverage CI above random's",
                cond,
                "nbv CI low > random CI high",
                gap,
                gap > 0.0,
                f"nbv CI [{cov.ci_low:.3f}, {cov.ci_high:.3f}], random CI "
                f"[{rnd.ci_low:.3f}, {rnd.ci_high:.3f}]",
            )
        )
    else:
        checks.append(
            TargetCheck(
                "coverage CI above random's",
                cond,
                "nbv CI low > random CI high",
                math.nan,
                None,
                "nbv or random missing",
            )
        )
    for metric, bound, name in (
        ("center_error_mm_mean", 1.5, "centre error (mm)"),
        ("volume_error_pct_abs_mean", 3.0, "|volume error| (%)"),
    ):
        s = _find(summaries, "nbv", v, 0.0, metric)
        m = s.mean if s else math.nan
        checks.append(_check(name, cond, f"<= {bound:g}", m, m <= bound, s.n if s else 0))
    visible = [
        r
        for r in _ok(apples)
        if r["planner"] == "nbv"
        and int(r["views"]) == v
        and float(r["leaf_density"]) == occluded_density
        and value(r, "observable") == 1
    ]
    occ = f"nbv, {v} moves, density {occluded_density:g}, apples >= 30% visible to control"
    detected = np.array([value(r, "detected") for r in visible])
    frac = float(np.mean(detected)) if len(visible) else math.nan
    checks.append(
        _check("visible apples detected", occ, "all (1.0)", frac, frac >= 1.0, len(visible))
    )
    errors = np.array(
        [value(r, "volume_error_pct_abs") for r in visible if value(r, "detected") == 1]
    )
    within = float(np.mean(errors <= 8.0)) if len(errors) else math.nan
    checks.append(
        _check("their |volume error| <= 8%", occ, "all (1.0)", within, within >= 1.0, len(errors))
    )
    return checks
