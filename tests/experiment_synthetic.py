"""Synthetic sweep rows (no simulator) for the statistics, figure and report tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from applenbv.experiment.tables import (
    APPLE_COLUMNS,
    CONTROL_COLUMNS,
    TRIAL_COLUMNS,
    VIEW_COLUMNS,
    format_value,
    write_rows,
)

PLANNERS = ("nbv", "random", "random-view")
#: Mean coverage after 3 moves per planner (nbv clearly best).
COVERAGE = {"nbv": 0.97, "random": 0.70, "random-view": 0.85}
CENTER_MM = {"nbv": 1.0, "random": 3.0, "random-view": 2.0}
#: Spread of the standardised interval errors per planner: nbv's intervals are calibrated
#: (z ~ N(0, 1)), random's over-confident (errors twice the stated sigma).
Z_SPREAD = {"nbv": 1.0, "random": 2.0, "random-view": 1.0}


def synthetic_sweep(
    n_scenes: int = 12,
    *,
    densities: tuple[float, ...] = (0.0, 0.3),
    max_views: int = 3,
    seed: int = 1,
) -> dict[str, list[dict[str, str]]]:
    """Trials, curves, apples and views rows of a made-up paired sweep.

    Coverage grows with the number of moves toward :data:`COVERAGE` (scene-specific offsets are
    shared by the planners, so the pairing matters); one random trial failed.
    """
    rng = np.random.default_rng(seed)
    curves: list[dict[str, str]] = []
    trials: list[dict[str, str]] = []
    apples: list[dict[str, str]] = []
    views: list[dict[str, str]] = []
    for s in range(n_scenes):
        scene_offset = rng.normal(0.0, 0.02)
        for d in densities:
            for planner in PLANNERS:
                for k in range(max_views + 1):
                    frac = (k + 1) / (max_views + 1)
                    cov = COVERAGE[planner] * frac + scene_offset - 0.1 * d + rng.normal(0, 0.01)
                    err = CENTER_MM[planner] * (2.0 - frac) + 0.3 * d + abs(rng.normal(0, 0.2))
                    row = {
                        "planner": planner,
                        "views": k,
                        "scene": f"generated:{s}",
                        "leaf_density": d,
                        "seed": 0,
                        "status": "ok",
                        "error": "",
                        "n_moves": k,
                        "n_true": 5,
                        "n_matched": 5,
                        "recall": 1.0 if k else 0.8,
                        "precision": 1.0,
                        "control_voxel_recall_mean": min(cov, 1.0),
                        "coverage_vs_control_mean": cov,
                        "surface_coverage_mean": 0.5 * cov,
                        "center_error_mm_mean": err,
                        "volume_error_pct_abs_mean": 2.0 * err,
                        "selection_ms_mean": 0.5 if k else None,
                    }
                    text = {c: format_value(row.get(c)) for c in TRIAL_COLUMNS}
                    curves.append(text)
                    if k in (2, 3):
                        trials.append(dict(text))
                        for a in range(5):
                            apple = {
                                "planner": planner,
                                "views": k,
                                "scene": f"generated:{s}",
                                "leaf_density": d,
                                "seed": 0,
                                "true_index": a,
                                "detected": 1,
                                "volume_error_pct_abs": float(abs(rng.normal(2.0, 1.0))),
                                "diameter_z": float(rng.normal(0.0, Z_SPREAD[planner])),
                                "volume_z": float(rng.normal(0.0, Z_SPREAD[planner])),
                                "control_surface_coverage": 0.2 + 0.1 * a,
                                "observable": 0.2 + 0.1 * a >= 0.3,
                            }
                            apples.append({c: format_value(apple.get(c)) for c in APPLE_COLUMNS})
                for i in range(max_views + 1):
                    view = {
                        "planner": planner,
                        "scene": f"generated:{s}",
                        "leaf_density": d,
                        "seed": 0,
                        "index": i,
                        "kind": "start" if i == 0 else "move",
                        "reached": 1,
                        "selection_ms": 0.0 if i == 0 else float(rng.gamma(2.0, 0.3)),
                    }
                    views.append({c: format_value(view.get(c)) for c in VIEW_COLUMNS})
    failed = {c: "" for c in TRIAL_COLUMNS}
    failed.update(
        planner="random",
        views="3",
        scene=f"generated:{n_scenes}",
        leaf_density="0.0",
        seed="0",
        status="error",
        error="RuntimeError: synthetic failure <b>not bold</b>",
    )
    trials.append(failed)
    return {"trials": trials, "curves": curves, "apples": apples, "views": views}


def write_synthetic_sweep(out: Path, **kwargs: object) -> dict[str, list[dict[str, str]]]:
    """Write the CSV files, a manifest and two thumbnails of a synthetic sweep into ``out``."""
    from matplotlib.image import imsave

    rows = synthetic_sweep(**kwargs)  # type: ignore[arg-type]
    out.mkdir(parents=True, exist_ok=True)
    write_rows(out / "trials.csv", rows["trials"], TRIAL_COLUMNS)
    write_rows(out / "curves.csv", rows["curves"], TRIAL_COLUMNS)
    write_rows(out / "apples.csv", rows["apples"], APPLE_COLUMNS)
    write_rows(out / "views.csv", rows["views"], VIEW_COLUMNS)
    write_rows(out / "controls.csv", [], CONTROL_COLUMNS)
    manifest = {
        "command": "applenbv experiment --scenes generated:0-11 --out synthetic",
        "settings": {"image_size": [160, 120]},
        "grid": {"planners": list(PLANNERS)},
        "versions": {"python": "3.x", "numpy": np.__version__},
    }
    (out / "experiment.json").write_text(json.dumps(manifest), encoding="utf-8")
    thumbs = out / "thumbnails"
    thumbs.mkdir(exist_ok=True)
    image = np.zeros((30, 40, 3), dtype=np.uint8)
    image[..., 0] = 200
    imsave(thumbs / "generated_0_d0.png", image)
    imsave(thumbs / "generated_1_d0.png", image[::-1])
    return rows
