"""Figures and report.html of a sweep (synthetic rows), checked in a real headless Chromium."""

from __future__ import annotations

import base64
import io
import re
from pathlib import Path

import numpy as np
import pytest

from applenbv.experiment.figures import make_figures, tukey_inliers
from applenbv.experiment.report import write_report
from applenbv.experiment.stats import summarize
from chromium_page import chromium_path, load_page
from experiment_synthetic import write_synthetic_sweep

needs_chromium = pytest.mark.skipif(
    chromium_path() is None, reason="needs Debian's chromium (apt-get install chromium)"
)

EXPECTED_FIGURES = {
    "center_error",
    "center_error_no_outliers",
    "coverage",
    "volume_error",
    "coverage_curves",
    "error_vs_density",
    "selection_times",
    "calibration",
}


def _png_shape(data: bytes) -> tuple[int, ...]:
    from matplotlib.image import imread

    return tuple(np.asarray(imread(io.BytesIO(data), format="png")).shape)


def test_tukey_rule_removes_only_far_values() -> None:
    """Values beyond 1.5 IQR of the quartiles are dropped, NaN is never kept, tiny samples are
    kept whole."""
    values = np.array([1.0, 1.1, 0.9, 1.05, 0.95, 1.0, 25.0, np.nan])
    keep = tukey_inliers(values)
    assert keep.tolist() == [True, True, True, True, True, True, False, False]
    assert tukey_inliers(np.array([1.0, 100.0])).all()


def test_figures_are_written_and_not_blank(tmp_path: Path) -> None:
    """Every figure of the module docstring is a PNG with more than one colour in it."""
    rows = write_synthetic_sweep(tmp_path)
    figures = make_figures(
        tmp_path, rows["trials"], rows["curves"], rows["views"], apples=rows["apples"]
    )
    assert {f.name for f in figures} == EXPECTED_FIGURES
    from matplotlib.image import imread

    for figure in figures:
        pixels = np.asarray(imread(figure.path))
        assert pixels.shape[0] > 200, figure.name
        assert pixels.shape[1] > 300, figure.name
        assert len(np.unique(pixels.reshape(-1, pixels.shape[-1]), axis=0)) > 20, figure.name


def test_report_is_self_contained_and_has_the_numbers(tmp_path: Path) -> None:
    """report.html embeds every figure and thumbnail as a decodable base64 PNG, links nothing
    external, shows the command, the summary means, the failed trial (escaped) and the tests."""
    rows = write_synthetic_sweep(tmp_path)
    path = write_report(tmp_path)
    text = path.read_text(encoding="utf-8")
    sources = re.findall(r"<img src='([^']*)'", text)
    assert len(sources) == len(EXPECTED_FIGURES) + 2
    for source in sources:
        assert source.startswith("data:image/png;base64,")
        shape = _png_shape(base64.b64decode(source.split(",", 1)[1]))
        assert shape[0] > 0
        assert shape[1] > 0
    assert not re.search(r"(src|href)=['\"](http|//|file:)", text)
    assert "<script" not in text
    assert "applenbv experiment --scenes generated:0-11 --out synthetic" in text
    nbv = next(
        s
        for s in summarize(rows["trials"], ["coverage_vs_control_mean"])
        if (s.planner, s.views, s.leaf_density) == ("nbv", 3, 0.0)
    )
    assert f"<td>{nbv.mean:.3f}</td>" in text
    assert "RuntimeError: synthetic failure &lt;b&gt;not bold&lt;/b&gt;" in text
    assert "nbv vs random-view" in text
    assert "nbv vs random" in text
    assert text.count("class='met'") >= 3
    assert '<h2 id="calibration">' in text
    assert "id='fig-calibration'" in text


def test_figures_without_apple_rows_have_no_calibration_plot(tmp_path: Path) -> None:
    """The calibration plot needs apples.csv rows with intervals; without them it is left out
    (and every other figure is still written)."""
    rows = write_synthetic_sweep(tmp_path)
    figures = make_figures(tmp_path, rows["trials"], rows["curves"], rows["views"])
    assert {f.name for f in figures} == EXPECTED_FIGURES - {"calibration"}


@pytest.mark.slow
@pytest.mark.skipif(
    chromium_path() is None, reason="needs Debian's chromium (apt-get install chromium)"
)
def test_report_opens_in_headless_chromium_without_errors(tmp_path: Path) -> None:
    """A real Chromium loads report.html with no console error and every image decoded
    (naturalWidth > 0): all figures and both thumbnails."""
    write_synthetic_sweep(tmp_path)
    page = load_page(write_report(tmp_path))
    assert page.title == "applenbv experiment report"
    assert page.console_errors == []
    assert len(page.images) == len(EXPECTED_FIGURES) + 2
    for image in page.images:
        assert image["complete"], image
        assert image["naturalWidth"] > 0, image


@pytest.mark.slow
@pytest.mark.skipif(
    chromium_path() is None, reason="needs Debian's chromium (apt-get install chromium)"
)
def test_browser_check_catches_broken_images_and_console_errors(tmp_path: Path) -> None:
    """The same browser check reports a broken image and a console error (it can fail)."""
    page_path = tmp_path / "bad.html"
    page_path.write_text(
        "<!DOCTYPE html><html><head><title>bad</title></head><body>"
        "<img src='data:image/png;base64,AAAA' alt='broken'>"
        "<script>console.error('deliberate error')</script></body></html>",
        encoding="utf-8",
    )
    page = load_page(page_path)
    assert any("deliberate error" in e for e in page.console_errors)
    assert page.images[0]["naturalWidth"] == 0
