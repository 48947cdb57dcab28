"""The sweep's ``report.html``: one self-contained file a person opens in a browser.

Everything is inside the file (no network, no script): the figures and the scene thumbnails are
``data:image/png;base64`` images, the style is an inline ``<style>``. Sections: the command, the
grid and the versions; the issue's targets (met or missed, by how much); the summary table
(mean, median, 95% bootstrap CI per condition); the paired tests of ``nbv`` against each
baseline; the calibration of the per-apple intervals (:mod:`~applenbv.experiment.calibration`);
the figures; the scene thumbnails (the start-pose RGB image of each scene); failed trials; the
definitions of the metrics.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from applenbv.experiment.calibration import (
    CalibrationCurve,
    calibration_curves,
    write_calibration,
)
from applenbv.experiment.figures import FigureInfo, make_figures
from applenbv.experiment.stats import (
    ConditionSummary,
    PairedTest,
    TargetCheck,
    metric_info,
    paired_tests,
    summarize,
    target_checks,
)
from applenbv.experiment.tables import (
    APPLE_COLUMNS,
    CONTROL_COLUMNS,
    TRIAL_COLUMNS,
    VIEW_COLUMNS,
    read_rows,
)
from applenbv.metrics import METRIC_DEFINITIONS

__all__ = [
    "REPORT_METRICS",
    "build_report",
    "headline_rows",
    "write_report",
    "write_sweep_calibration",
]

Rows = Sequence[Mapping[str, str]]

#: Metrics in the summary and test tables of the report.
REPORT_METRICS: tuple[str, ...] = (
    "control_voxel_recall_mean",
    "coverage_vs_control_mean",
    "surface_coverage_mean",
    "recall",
    "center_error_mm_mean",
    "volume_error_pct_abs_mean",
    "selection_ms_mean",
)

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; border-bottom: 1px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
code, pre { background: #f6f6f6; padding: 2px 4px; white-space: pre-wrap; word-break: break-all; }
.met { color: #176b1c; font-weight: bold; } .missed { color: #b00; font-weight: bold; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
.thumbs { display: flex; flex-wrap: wrap; gap: 8px; }
.thumbs figure { margin: 0; width: 170px; } .thumbs img { width: 160px; }
"""


def _esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def _num(x: float, spec: str = ".3f") -> str:
    return "&ndash;" if not math.isfinite(x) else format(x, spec)


def _compact(info: Mapping[str, object], keys: Sequence[str]) -> str:
    return "\n".join(f"{k}: {json.dumps(info.get(k))}" for k in keys)


def _png_data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], left: int = 0) -> str:
    head = "".join(
        f"<th class='l'>{_esc(h)}</th>" if i < left else f"<th>{_esc(h)}</th>"
        for i, h in enumerate(header)
    )
    body = "".join(
        "<tr>"
        + "".join(
            f"<td class='l'>{c}</td>" if i < left else f"<td>{c}</td>" for i, c in enumerate(r)
        )
        + "</tr>"
        for r in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _summary_html(summaries: Sequence[ConditionSummary]) -> str:
    parts = []
    for metric in REPORT_METRICS:
        mine = [s for s in summaries if s.metric == metric]
        if not mine:
            continue
        rows = [
            [
                _esc(s.planner),
                str(s.views),
                f"{s.leaf_density:g}",
                str(s.n) + (f" (+{s.n_undefined} undef.)" if s.n_undefined else ""),
                _num(s.mean),
                _num(s.median),
                f"[{_num(s.ci_low)}, {_num(s.ci_high)}]",
            ]
            for s in mine
        ]
        parts.append(f"<h3>{_esc(metric_info(metric).label)} <code>{_esc(metric)}</code></h3>")
        parts.append(
            _table(["planner", "views", "leaf density", "n", "mean", "median", "95% CI"], rows, 1)
        )
    return "\n".join(parts)


def headline_rows(summaries: Sequence[ConditionSummary]) -> list[list[str]]:
    """One row per condition: ``mean [CI low, CI high]`` of every :data:`REPORT_METRICS` column.

    Parameters
    ----------
    summaries : sequence of ConditionSummary
        From :func:`applenbv.experiment.stats.summarize`.

    Returns
    -------
    list of list of str
        ``[planner, views, leaf density, n, <metric cells>...]`` (plain text).
    """
    cells: dict[tuple[str, int, float], dict[str, ConditionSummary]] = {}
    for s in summaries:
        cells.setdefault((s.planner, s.views, s.leaf_density), {})[s.metric] = s
    rows = []
    for (planner, views, density), by_metric in cells.items():
        n = max(s.n + s.n_undefined for s in by_metric.values())
        row = [planner, str(views), f"{density:g}", str(n)]
        for metric in REPORT_METRICS:
            m = by_metric.get(metric)
            if m is None or not math.isfinite(m.mean):
                row.append("-")
            else:
                digits = ".2f" if "mm" in metric or "pct" in metric or "ms" in metric else ".3f"
                row.append(
                    f"{format(m.mean, digits)} [{format(m.ci_low, digits)}, "
                    f"{format(m.ci_high, digits)}]"
                )
        rows.append(row)
    return rows


def _headline_html(summaries: Sequence[ConditionSummary]) -> str:
    rows = [[_esc(c) for c in r] for r in headline_rows(summaries)]
    return _table(["planner", "views", "leaf density", "trials", *REPORT_METRICS], rows, 1)


def _tests_html(tests: Sequence[PairedTest]) -> str:
    rows = [
        [
            _esc(t.metric),
            f"{t.reference} vs {_esc(t.baseline)}",
            str(t.views),
            f"{t.leaf_density:g}",
            f"{t.n_pairs} ({t.n_ties} ties)",
            _num(t.mean_difference),
            _num(t.median_difference),
            _num(t.p_value, ".3g"),
            _num(t.rank_biserial, "+.2f"),
            _esc(t.better),
        ]
        for t in tests
        if t.metric in REPORT_METRICS
    ]
    return _table(
        [
            "metric",
            "pair",
            "views",
            "leaf density",
            "pairs",
            "mean diff",
            "median diff",
            "Wilcoxon p",
            "rank-biserial r",
            "better",
        ],
        rows,
        2,
    )


def _targets_html(checks: Sequence[TargetCheck]) -> str:
    rows = []
    for c in checks:
        verdict = (
            "<span class='missed'>n/a</span>"
            if c.met is None
            else ("<span class='met'>met</span>" if c.met else "<span class='missed'>missed</span>")
        )
        rows.append(
            [
                _esc(c.name),
                _esc(c.condition),
                _esc(c.target),
                _num(c.measured),
                verdict,
                _esc(c.detail),
            ]
        )
    return _table(["target", "condition", "target value", "measured", "", "detail"], rows, 2)


def _calibration_html(curves: Sequence[CalibrationCurve]) -> str:
    if not curves:
        return "<p>No matched apple with an interval.</p>"
    levels = curves[0].levels
    rows = [
        [
            _esc(c.quantity),
            _esc(c.planner),
            str(c.views),
            str(c.n),
            *(
                f"{_num(o, '.2f')} [{_num(lo, '.2f')}, {_num(hi, '.2f')}]"
                for o, lo, hi in zip(c.observed, c.ci_low, c.ci_high, strict=True)
            ),
            _num(c.median_abs_z, ".2f"),
        ]
        for c in curves
    ]
    header = [
        "quantity",
        "planner",
        "views",
        "apples",
        *(f"{100 * p:g} %" for p in levels),
        "median |z| (0.67)",
    ]
    return _table(header, rows, 2)


def _failures_html(trials: Rows, controls: Rows) -> str:
    failed = [r for r in trials if r.get("status") == "error"]
    failed_controls = [r for r in controls if r.get("status") == "error"]
    if not failed and not failed_controls:
        return "<p>No trial failed.</p>"
    rows = [
        [
            _esc(r["planner"]),
            _esc(r["views"]),
            _esc(r["scene"]),
            _esc(r["leaf_density"]),
            _esc(r["seed"]),
            f"<code>{_esc(r['error'])}</code>",
        ]
        for r in failed
    ]
    rows += [
        [
            "control",
            "",
            _esc(r["scene"]),
            _esc(r["leaf_density"]),
            "",
            f"<code>{_esc(r['error'])}</code>",
        ]
        for r in failed_controls
    ]
    return f"<p>{len(failed)} failed trials, {len(failed_controls)} failed controls.</p>" + _table(
        ["planner", "views", "scene", "leaf density", "seed", "error"], rows, 6
    )


def _thumbs_html(out: Path) -> str:
    directory = out / "thumbnails"
    files = sorted(directory.glob("*.png")) if directory.is_dir() else []
    if not files:
        return "<p>No thumbnails (no run produced a start image).</p>"
    items = [
        f"<figure><img src='{_png_data_uri(p)}' alt='scene {_esc(p.stem)}'>"
        f"<figcaption>{_esc(p.stem)}</figcaption></figure>"
        for p in files
    ]
    return "<div class='thumbs'>" + "".join(items) + "</div>"


def _figures_html(figures: Sequence[FigureInfo]) -> str:
    return "\n".join(
        f"<figure id='fig-{_esc(f.name)}'><img src='{_png_data_uri(f.path)}' "
        f"alt='{_esc(f.title)}'><figcaption><b>{_esc(f.title)}</b> ({_esc(f.path.name)}): "
        f"{_esc(f.caption)}</figcaption></figure>"
        for f in figures
    )


def build_report(
    out_dir: str | os.PathLike[str],
    trials: Rows,
    apples: Rows,
    curve_rows: Rows,
    view_rows: Rows,
    controls: Rows = (),
    *,
    manifest: Mapping[str, object] | None = None,
    seed: int = 0,
) -> tuple[str, list[FigureInfo]]:
    """The HTML text of the report (figures are written to ``out_dir/figures`` on the way).

    Parameters
    ----------
    out_dir : path-like
        The sweep's output directory (figures and thumbnails are read from it).
    trials, apples, curve_rows, view_rows, controls : sequence of mapping
        The rows of the sweep's CSV files.
    manifest : mapping, optional
        The content of ``experiment.json`` (command, grid, versions).
    seed : int
        Seed of the bootstrap and the jitter.

    Returns
    -------
    tuple of (str, list of FigureInfo)
        The document and the figures it embeds.
    """

    out = Path(out_dir)
    figures = make_figures(out, trials, curve_rows, view_rows, seed=seed, apples=apples)
    summaries = summarize(trials, REPORT_METRICS, seed=seed)
    tests = paired_tests(trials, REPORT_METRICS)
    checks = target_checks(trials, apples, seed=seed)
    info = dict(manifest or {})
    command = info.get("command") or "(not recorded: run from Python)"
    n_ok = sum(1 for r in trials if r.get("status") == "ok")
    definitions = "".join(
        f"<li><code>{_esc(k)}</code>: {_esc(v)}</li>" for k, v in METRIC_DEFINITIONS.items()
    )
    body = f"""
<h1>applenbv experiment report</h1>
<p>{n_ok} successful trials of {len(trials)}; {len(view_rows)} view requests.</p>
<h2 id="command">Command, grid and versions</h2>
<pre id="command-line">{_esc(command)}</pre>
<pre>{_esc(_compact(info, ("grid", "settings", "skipped")))}</pre>
<pre id="versions">{_esc(json.dumps(info.get("versions", {})))}</pre>
<h2 id="targets">Targets (issue 6)</h2>
{_targets_html(checks)}
<h2 id="summary">Summary per condition</h2>
<p>Mean, median and 95% percentile bootstrap CI of the mean over trials (one value per scene and
seed: the mean over that trial's apples). "undef." counts trials where the metric is undefined
(e.g. no apple matched, so no centre error).</p>
<h3>Headline: mean [95% CI] per condition</h3>
{_headline_html(summaries)}
{_summary_html(summaries)}
<h2 id="tests">Paired tests: nbv against each baseline</h2>
<p>Pairs are the same scene and seed. Wilcoxon signed-rank (two-sided, tied pairs dropped);
effect size: matched-pairs rank-biserial correlation of nbv - baseline (+1: nbv larger in every
pair).</p>
{_tests_html(tests)}
<h2 id="calibration">Calibration of the per-apple intervals</h2>
<p>Observed share of matched observable apples whose truth lies inside the estimate's interval
scaled from 95 % to each nominal level (|z| &le; z<sub>p</sub>, z the standardised error of
<code>apples.csv</code>), with its 95 % Wilson interval; calibrated intervals match the nominal
level. The same numbers are in <code>calibration.json</code>; the plot is
<a href="#fig-calibration">calibration.png</a>.</p>
{_calibration_html(calibration_curves(apples))}
<h2 id="figures">Figures</h2>
{_figures_html(figures)}
<h2 id="scenes">Scenes (start-pose RGB)</h2>
{_thumbs_html(out)}
<h2 id="failures">Failures</h2>
{_failures_html(trials, controls)}
<h2 id="definitions">Definitions</h2>
<ul>{definitions}</ul>
"""
    document = (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<title>applenbv experiment report</title>"
        f"<style>{_STYLE}</style></head><body>{body}</body></html>\n"
    )
    return document, figures


def write_report(out_dir: str | os.PathLike[str], *, seed: int = 0) -> Path:
    """Read a sweep's CSV files, write its figures and ``report.html``; return the report path.

    Parameters
    ----------
    out_dir : path-like
        The output directory of :func:`applenbv.experiment.run_sweep`.
    seed : int
        Seed of the bootstrap and the jitter.

    Returns
    -------
    Path
        ``out_dir/report.html``.
    """
    out = Path(out_dir)
    manifest_path = out / "experiment.json"
    manifest = json.loads(manifest_path.read_text("utf-8")) if manifest_path.is_file() else {}
    document, _ = build_report(
        out,
        read_rows(out / "trials.csv", TRIAL_COLUMNS),
        read_rows(out / "apples.csv", APPLE_COLUMNS),
        read_rows(out / "curves.csv", TRIAL_COLUMNS),
        read_rows(out / "views.csv", VIEW_COLUMNS),
        read_rows(out / "controls.csv", CONTROL_COLUMNS),
        manifest=manifest,
        seed=seed,
    )
    path = out / "report.html"
    path.write_text(document, encoding="utf-8")
    return path


def write_sweep_calibration(out_dir: str | os.PathLike[str]) -> Path:
    """Write ``out_dir/calibration.json`` from the sweep's ``apples.csv``; return its path.

    Parameters
    ----------
    out_dir : path-like
        The output directory of :func:`applenbv.experiment.run_sweep`.

    Returns
    -------
    Path
        ``out_dir/calibration.json`` (no curves when ``apples.csv`` is missing).
    """
    out = Path(out_dir)
    path = out / "apples.csv"
    rows = read_rows(path, APPLE_COLUMNS) if path.is_file() else []
    return write_calibration(out, rows)
