"""Calibration of the per-apple intervals: expected against observed coverage.

Each estimate carries a 95 % interval on its diameter and its volume (``apples.csv``:
``diameter_ci95_low_m`` ... and the standardised errors ``diameter_z``, ``volume_z``, see
:func:`applenbv.metrics.standardised_error`). The interval at another nominal level ``p`` is the
95 % one with each side scaled by ``z_p / z_0.975`` (``z_p`` the two-sided normal quantile of
``p``), so the truth lies inside it exactly when ``|z| <= z_p``. The observed coverage at ``p`` is
the share of matched observable apples with ``|z| <= z_p``; a calibrated interval has observed
coverage ``p`` at every level (points on the diagonal of the calibration plot), an over-confident
one falls below it, a conservative one above. Each observed share comes with its 95 % Wilson
score interval (apples of one trial are not independent, so read it as a lower bound on the
uncertainty).

Conditions are ``(planner, views)`` over every leaf density; only observable apples
(``observable`` not 0) that were matched and have an interval count.
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from statistics import NormalDist

from applenbv.experiment.stats import planner_order

__all__ = [
    "CALIBRATION_FILE",
    "NOMINAL_LEVELS",
    "QUANTITIES",
    "CalibrationCurve",
    "calibration_curves",
    "calibration_json",
    "two_sided_quantile",
    "wilson_interval",
    "write_calibration",
]

Rows = Sequence[Mapping[str, str]]

#: Nominal levels of the calibration curve.
NOMINAL_LEVELS: tuple[float, ...] = (0.5, 0.68, 0.8, 0.9, 0.95, 0.99)
#: The sized quantities and their ``apples.csv`` standardised-error columns.
QUANTITIES: dict[str, str] = {"diameter": "diameter_z", "volume": "volume_z"}
#: File name of the calibration section of a sweep's outputs.
CALIBRATION_FILE = "calibration.json"


def two_sided_quantile(level: float) -> float:
    """``z`` with ``P(|Z| <= z) = level`` for a standard normal ``Z``.

    Raises
    ------
    ValueError
        If ``level`` is not in ``(0, 1)``.
    """
    if not (0.0 < level < 1.0):
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    return NormalDist().inv_cdf(0.5 + 0.5 * level)


def wilson_interval(successes: int, n: int, *, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion (``(nan, nan)`` for ``n == 0``)."""
    if n <= 0:
        return (math.nan, math.nan)
    z = two_sided_quantile(confidence)
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class CalibrationCurve:
    """Observed coverage of one quantity's intervals in one condition.

    Attributes
    ----------
    planner : str
        Planner.
    views : int
        Moves.
    quantity : str
        ``"diameter"`` or ``"volume"``.
    n : int
        Apples counted (matched, observable, with an interval).
    levels : tuple of float
        Nominal levels (:data:`NOMINAL_LEVELS`).
    observed : tuple of float
        Observed coverage at each level (NaN when ``n == 0``).
    ci_low, ci_high : tuple of float
        95 % Wilson interval of each observed coverage.
    median_abs_z : float
        Median ``|z|`` (0.674 for calibrated normal errors).
    """

    planner: str
    views: int
    quantity: str
    n: int
    levels: tuple[float, ...]
    observed: tuple[float, ...]
    ci_low: tuple[float, ...]
    ci_high: tuple[float, ...]
    median_abs_z: float


def _z_values(rows: Rows, column: str) -> dict[tuple[str, int], list[float]]:
    out: dict[tuple[str, int], list[float]] = defaultdict(list)
    for r in rows:
        if r.get("detected") != "1" or r.get("observable") == "0":
            continue
        text = r.get(column, "")
        if text in ("", None):
            continue
        z = float(text)
        if math.isnan(z):
            continue
        out[(r["planner"], int(r["views"]))].append(abs(z))
    return out


def calibration_curves(
    apples: Rows, *, levels: Sequence[float] = NOMINAL_LEVELS
) -> list[CalibrationCurve]:
    """The calibration curves of a sweep's ``apples.csv`` rows (see the module docstring).

    Parameters
    ----------
    apples : sequence of mapping
        ``apples.csv`` rows (string values, as read back).
    levels : sequence of float
        Nominal levels in ``(0, 1)``.

    Returns
    -------
    list of CalibrationCurve
        One per (quantity, planner, views) with at least one apple; planners in report order.
    """
    quantiles = [two_sided_quantile(p) for p in levels]
    curves = []
    for quantity, column in QUANTITIES.items():
        by_condition = _z_values(apples, column)
        order = planner_order(p for p, _ in by_condition)
        for planner in order:
            for views in sorted(v for p, v in by_condition if p == planner):
                zs = sorted(by_condition[(planner, views)])
                n = len(zs)
                inside = [sum(1 for z in zs if z <= q) for q in quantiles]
                bounds = [wilson_interval(k, n) for k in inside]
                median = zs[n // 2] if n % 2 else 0.5 * (zs[n // 2 - 1] + zs[n // 2])
                curves.append(
                    CalibrationCurve(
                        planner=planner,
                        views=views,
                        quantity=quantity,
                        n=n,
                        levels=tuple(float(p) for p in levels),
                        observed=tuple(k / n for k in inside),
                        ci_low=tuple(b[0] for b in bounds),
                        ci_high=tuple(b[1] for b in bounds),
                        median_abs_z=float(median),
                    )
                )
    return curves


def calibration_json(curves: Sequence[CalibrationCurve]) -> dict[str, object]:
    """The JSON document of :data:`CALIBRATION_FILE`: the method and every curve."""
    return {
        "method": "observed share of matched observable apples whose truth lies in the estimate's "
        "interval scaled from 95 % to each nominal level (|z| <= z_p, z = standardised error); "
        "Wilson 95 % intervals",
        "levels": list(NOMINAL_LEVELS),
        "curves": [asdict(c) for c in curves],
    }


def write_calibration(out_dir: str | os.PathLike[str], apples: Rows) -> Path:
    """Write ``out_dir/calibration.json`` from a sweep's ``apples.csv`` rows; return its path."""
    path = Path(out_dir) / CALIBRATION_FILE
    document = calibration_json(calibration_curves(apples))
    path.write_text(json.dumps(document, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    return path
