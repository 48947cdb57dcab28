"""The figures of a sweep (matplotlib, Agg, PNG).

Every figure shows every trial: a box (quartiles, whiskers at 1.5 IQR) with the trials drawn on
top as jittered points (seeded jitter), per planner and view count, one panel per leaf density.

``center_error.png``              centre error, all trials
``center_error_no_outliers.png``  the same without outliers by ONE stated rule, used for every
                                  condition: Tukey's fences, values outside
                                  ``[Q1 - 1.5 IQR, Q3 + 1.5 IQR]`` of their condition are removed
                                  (the number removed is printed under each box)
``coverage.png``                  coverage vs control
``volume_error.png``              absolute volume error
``coverage_curves.png``           coverage vs control and surface coverage against the number of
                                  views (mean and 95% bootstrap CI band), per planner and density
``error_vs_density.png``          centre error, volume error and recall against leaf density at
                                  the largest view count (mean and 95% CI)
``selection_times.png``           distribution of the per-request selection time, per planner
``calibration.png``               calibration of the per-apple diameter and volume intervals:
                                  observed against nominal coverage at 50-99 %, per planner at
                                  the largest view count, with 95 % Wilson bands
                                  (:mod:`~applenbv.experiment.calibration`; needs ``apples.csv``)
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from applenbv.experiment.calibration import QUANTITIES, CalibrationCurve, calibration_curves
from applenbv.experiment.stats import bootstrap_ci, curves, metric_info, planner_order, value

__all__ = ["FigureInfo", "make_figures", "tukey_inliers"]

FloatArray = npt.NDArray[np.float64]
Rows = Sequence[Mapping[str, str]]

#: Colours of the planners (cycled), nbv first.
PLANNER_COLORS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf")


@dataclass(frozen=True)
class FigureInfo:
    """A written figure: its file and what it shows."""

    name: str
    path: Path
    title: str
    caption: str


def tukey_inliers(values: FloatArray) -> npt.NDArray[np.bool_]:
    """Mask of the values inside Tukey's fences ``[Q1 - 1.5 IQR, Q3 + 1.5 IQR]`` (NaN: False)."""
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    if finite.sum() < 4:
        return finite
    q1, q3 = np.quantile(v[finite], [0.25, 0.75])
    iqr = q3 - q1
    inside: npt.NDArray[np.bool_] = finite & (v >= q1 - 1.5 * iqr) & (v <= q3 + 1.5 * iqr)
    return inside


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _ok(rows: Rows) -> list[Mapping[str, str]]:
    return [r for r in rows if r.get("status", "ok") == "ok"]


def _colors(planners: Sequence[str]) -> dict[str, str]:
    return {p: PLANNER_COLORS[i % len(PLANNER_COLORS)] for i, p in enumerate(planners)}


def _strip_box(
    path: Path,
    trials: Rows,
    column: str,
    title: str,
    *,
    drop_outliers: bool = False,
    seed: int = 0,
) -> None:
    rows = _ok(trials)
    planners = planner_order(r["planner"] for r in rows)
    views = sorted({int(r["views"]) for r in rows})
    densities = sorted({float(r["leaf_density"]) for r in rows})
    colors = _colors(planners)
    rng = np.random.default_rng(seed)
    fig = _figure(max(4.5, 1.1 * len(planners) * len(views) * len(densities) + 1.5), 4.2)
    axes = fig.subplots(1, max(1, len(densities)), squeeze=False, sharey=True)[0]
    groups: dict[tuple[str, int, float], list[float]] = defaultdict(list)
    for r in rows:
        groups[(r["planner"], int(r["views"]), float(r["leaf_density"]))].append(value(r, column))
    for ax, density in zip(axes, densities, strict=True):
        positions, labels = [], []
        x = 0.0
        for v in views:
            for planner in planners:
                data = np.array(groups.get((planner, v, density), []), dtype=np.float64)
                keep = tukey_inliers(data) if drop_outliers else np.isfinite(data)
                shown = data[keep]
                removed = int(np.isfinite(data).sum() - keep.sum())
                if len(shown):
                    ax.boxplot(
                        [shown],
                        positions=[x],
                        widths=0.6,
                        showfliers=False,
                        patch_artist=True,
                        boxprops={"facecolor": colors[planner], "alpha": 0.25},
                        medianprops={"color": colors[planner]},
                    )
                    jitter = rng.uniform(-0.18, 0.18, size=len(shown))
                    ax.scatter(x + jitter, shown, s=9, color=colors[planner], alpha=0.8, zorder=3)
                extra = f"\n-{removed}" if drop_outliers else ""
                labels.append(f"{planner}\n{v} mv\nn={len(shown)}{extra}")
                positions.append(x)
                x += 1.0
            x += 0.5
        ax.set_xticks(positions, labels, fontsize=7)
        ax.set_title(f"leaf density {density:g}", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel(metric_info(column).label, fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.savefig(os.fspath(path))


def _curves_figure(path: Path, curve_rows: Rows, *, seed: int) -> None:
    from matplotlib.ticker import MaxNLocator

    metrics = ("control_voxel_recall_mean", "surface_coverage_mean")
    rows = _ok(curve_rows)
    planners = planner_order(r["planner"] for r in rows)
    densities = sorted({float(r["leaf_density"]) for r in rows})
    colors = _colors(planners)
    fig = _figure(3.6 * max(1, len(densities)) + 0.8, 6.0)
    axes = fig.subplots(len(metrics), max(1, len(densities)), squeeze=False, sharex=True)
    for i, metric in enumerate(metrics):
        points = curves(rows, metric, seed=seed)
        for j, density in enumerate(densities):
            ax = axes[i][j]
            for planner in planners:
                mine = [p for p in points if p.planner == planner and p.leaf_density == density]
                if not mine:
                    continue
                xs = np.array([p.views for p in mine], dtype=np.float64)
                ax.plot(
                    xs, [p.mean for p in mine], "-o", ms=3, color=colors[planner], label=planner
                )
                ax.fill_between(
                    xs,
                    [p.ci_low for p in mine],
                    [p.ci_high for p in mine],
                    color=colors[planner],
                    alpha=0.2,
                )
            ax.grid(alpha=0.3)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            if i == 0:
                ax.set_title(f"leaf density {density:g}", fontsize=9)
            if i == len(metrics) - 1:
                ax.set_xlabel("moves after the start scan")
            if j == 0:
                ax.set_ylabel(metric_info(metric).label, fontsize=8)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("coverage against the number of views (mean, 95% bootstrap CI)", fontsize=10)
    fig.savefig(os.fspath(path))


def _density_figure(path: Path, trials: Rows, *, seed: int) -> None:
    rows = _ok(trials)
    top = max(int(r["views"]) for r in rows)
    rows = [r for r in rows if int(r["views"]) == top]
    planners = planner_order(r["planner"] for r in rows)
    colors = _colors(planners)
    metrics = ("center_error_mm_mean", "volume_error_pct_abs_mean", "recall")
    every = sorted({float(r["leaf_density"]) for r in rows})
    dodge = 0.015 * max(every[-1] - every[0], 0.3)
    fig = _figure(11.0, 3.6)
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, metric in zip(axes, metrics, strict=True):
        for k, planner in enumerate(planners):
            mine = [r for r in rows if r["planner"] == planner]
            densities = sorted({float(r["leaf_density"]) for r in mine})
            means, lows, highs = [], [], []
            for d in densities:
                vals = np.array(
                    [value(r, metric) for r in mine if float(r["leaf_density"]) == d],
                    dtype=np.float64,
                )
                finite = vals[np.isfinite(vals)]
                low, high = bootstrap_ci(finite, seed=seed)
                means.append(float(np.mean(finite)) if len(finite) else math.nan)
                lows.append(low)
                highs.append(high)
            xs = np.array(densities) + dodge * (k - (len(planners) - 1) / 2.0)
            mean_arr = np.array(means)
            yerr = np.vstack([mean_arr - np.array(lows), np.array(highs) - mean_arr])
            ax.errorbar(
                xs,
                mean_arr,
                yerr=np.nan_to_num(yerr),
                fmt="-o",
                ms=4,
                capsize=3,
                color=colors[planner],
                label=planner,
            )
        ax.set_xlabel("leaf density")
        ax.set_ylabel(metric_info(metric).label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"errors against leaf density after {top} moves (mean, 95% CI)", fontsize=10)
    fig.savefig(os.fspath(path))


def _selection_figure(path: Path, view_rows: Rows) -> None:
    rows = [r for r in view_rows if r.get("kind") == "move"]
    planners = planner_order(r["planner"] for r in rows)
    colors = _colors(planners)
    fig = _figure(max(4.5, 1.5 * len(planners) + 1.5), 4.0)
    ax = fig.subplots()
    for x, planner in enumerate(planners):
        data = np.array(
            [value(r, "selection_ms") for r in rows if r["planner"] == planner], dtype=np.float64
        )
        data = data[np.isfinite(data)]
        if not len(data):
            continue
        parts = ax.violinplot([data], positions=[x], showmedians=True, widths=0.8)
        for body in parts["bodies"]:
            body.set_facecolor(colors[planner])
            body.set_alpha(0.35)
        for key in ("cmedians", "cmins", "cmaxes", "cbars"):
            if key in parts:
                parts[key].set_color(colors[planner])
        ax.text(
            x,
            float(np.max(data)),
            f"n={len(data)}\np95={np.quantile(data, 0.95):.2f}",
            ha="center",
            va="bottom",
            fontsize=7,
        )
    ax.set_xticks(range(len(planners)), planners)
    ax.margins(y=0.18)
    ax.set_ylabel("selection time per view request (ms)")
    ax.set_title("distribution of selection times", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.savefig(os.fspath(path))


def _calibration_figure(path: Path, curves: Sequence[CalibrationCurve]) -> None:
    quantities = [q for q in QUANTITIES if any(c.quantity == q for c in curves)]
    last = max(c.views for c in curves)
    shown = [c for c in curves if c.views == last]
    colors = _colors(planner_order(c.planner for c in shown))
    fig = _figure(4.2 * len(quantities), 4.2)
    axes = fig.subplots(1, len(quantities), squeeze=False)[0]
    for ax, quantity in zip(axes, quantities, strict=True):
        ax.plot([0, 1], [0, 1], color="#888", lw=1, ls="--", label="calibrated")
        for c in shown:
            if c.quantity != quantity:
                continue
            color = colors[c.planner]
            ax.fill_between(c.levels, c.ci_low, c.ci_high, color=color, alpha=0.15, lw=0)
            ax.plot(c.levels, c.observed, "o-", color=color, ms=4, label=f"{c.planner} (n={c.n})")
        ax.set_xlim(0.45, 1.0)
        ax.set_ylim(0.0, 1.02)
        ax.set_xlabel("nominal coverage of the interval")
        ax.set_ylabel("observed coverage of the truth")
        ax.set_title(f"{quantity} intervals, {last} moves", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.savefig(os.fspath(path))


def make_figures(
    out_dir: str | os.PathLike[str],
    trials: Rows,
    curve_rows: Rows,
    view_rows: Rows,
    *,
    seed: int = 0,
    apples: Rows = (),
) -> list[FigureInfo]:
    """Write every figure of a sweep into ``out_dir/figures`` (see the module docstring).

    Parameters
    ----------
    out_dir : path-like
        The sweep's output directory.
    trials, curve_rows, view_rows : sequence of mapping
        Rows of ``trials.csv``, ``curves.csv`` and ``views.csv``.
    seed : int
        Seed of the jitter and the bootstrap.
    apples : sequence of mapping
        Rows of ``apples.csv`` (the calibration figure; none: no such figure).

    Returns
    -------
    list of FigureInfo
        The figures written, in report order; empty when no trial succeeded.
    """
    directory = Path(out_dir) / "figures"
    directory.mkdir(parents=True, exist_ok=True)
    if not _ok(trials):
        return []
    out: list[FigureInfo] = []

    def add(name: str, title: str, caption: str) -> Path:
        path = directory / f"{name}.png"
        out.append(FigureInfo(name, path, title, caption))
        return path

    _strip_box(
        add("center_error", "Centre error", "Every trial; box = quartiles, whiskers 1.5 IQR."),
        trials,
        "center_error_mm_mean",
        "centre error, all trials",
        seed=seed,
    )
    _strip_box(
        add(
            "center_error_no_outliers",
            "Centre error without outliers",
            "Tukey's fences per condition (outside [Q1-1.5 IQR, Q3+1.5 IQR] removed; the count "
            "removed is under each box). The same rule for every condition.",
        ),
        trials,
        "center_error_mm_mean",
        "centre error, outliers removed (Tukey 1.5 IQR)",
        drop_outliers=True,
        seed=seed,
    )
    _strip_box(
        add(
            "coverage", "Coverage vs control", "Apple points / control's apple points, every trial."
        ),
        trials,
        "coverage_vs_control_mean",
        "coverage vs control",
        seed=seed,
    )
    _strip_box(
        add("volume_error", "Absolute volume error", "|estimated / true volume - 1|, every trial."),
        trials,
        "volume_error_pct_abs_mean",
        "absolute volume error",
        seed=seed,
    )
    if _ok(curve_rows):
        _curves_figure(
            add(
                "coverage_curves",
                "Coverage against views",
                "Metrics after each move of the same episodes (prefixes), mean and 95% CI.",
            ),
            curve_rows,
            seed=seed,
        )
    _density_figure(
        add(
            "error_vs_density",
            "Errors against leaf density",
            "At the largest view count; mean and 95% bootstrap CI.",
        ),
        trials,
        seed=seed,
    )
    if any(r.get("kind") == "move" for r in view_rows):
        _selection_figure(
            add(
                "selection_times",
                "Selection times",
                "Planner time per view request (reached or not), all runs.",
            ),
            view_rows,
        )
    calibration = calibration_curves(apples)
    if calibration:
        _calibration_figure(
            add(
                "calibration",
                "Calibration of the intervals",
                "Share of matched observable apples whose true caliper diameter (left) or volume "
                "(right) lies inside the estimate's interval at each nominal level (the 95 % "
                "interval scaled by z_p / 1.96), at the largest view count; shaded: 95 % Wilson "
                "interval. On the diagonal: calibrated; below: over-confident.",
            ),
            calibration,
        )
    return out
