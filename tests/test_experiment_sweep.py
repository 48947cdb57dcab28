"""Real sweeps (PyBullet + the Rust core): CSV content, prefix = shorter episode, resuming,
failure capture, the report, and Ray giving the same rows as the process pool."""

from __future__ import annotations

import argparse
import io
import shutil
from pathlib import Path

import pytest

from applenbv.experiment import ExperimentSpec, run_experiment
from applenbv.experiment.cli import add_experiment_parser, run_experiment_command
from applenbv.experiment.runner import RunOutcome, build_scene, planner_config_for
from applenbv.experiment.sweep import run_sweep
from applenbv.experiment.tables import (
    APPLE_COLUMNS,
    TIMING_COLUMNS,
    TRIAL_COLUMNS,
    VIEW_COLUMNS,
    format_value,
    read_rows,
)

pytestmark = pytest.mark.slow

SCENES = ("generated:0", "generated:1")
PLANNERS = ("nbv", "random")
VIEWS = (1, 2)
IMAGE = (160, 120)


def _spec(cache: Path, **kwargs: object) -> ExperimentSpec:
    base: dict[str, object] = {
        "scenes": SCENES,
        "planners": PLANNERS,
        "views": VIEWS,
        "image_size": IMAGE,
        "cache_dir": str(cache),
    }
    base.update(kwargs)
    return ExperimentSpec(**base)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """One small real sweep on a 2-process pool: ``(out_dir, control cache)``."""
    root = tmp_path_factory.mktemp("sweep")
    cache = root / "cache"
    out = root / "out"
    result = run_experiment(
        _spec(cache), out, workers=2, command="pytest sweep", stream=io.StringIO()
    )
    assert result.sweep.n_failed == 0
    return out, cache


def _comparable(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


def test_trials_csv_has_one_complete_row_per_condition(sweep: tuple[Path, Path]) -> None:
    """2 scenes x 2 planners x views {1, 2}: 8 ok rows with sane metric values; nbv made the
    moves it was asked for; apples.csv has one row per true apple per trial."""
    out, _ = sweep
    trials = read_rows(out / "trials.csv", TRIAL_COLUMNS)
    keys = {(r["planner"], int(r["views"]), r["scene"]) for r in trials}
    assert keys == {(p, v, s) for p in PLANNERS for v in VIEWS for s in SCENES}
    assert len(trials) == 8
    for row in trials:
        assert row["status"] == "ok", row["error"]
        assert 0.0 <= float(row["recall"]) <= 1.0
        assert 0.0 < float(row["coverage_vs_control_mean"]) < 2.0
        assert 0.0 < float(row["control_voxel_recall_mean"]) <= 1.0
        assert 0.0 < float(row["surface_coverage_mean"]) <= 1.0
        assert int(row["n_true"]) == 5
        assert int(row["n_moves"]) <= int(row["views"])
        assert float(row["render_ms_total"]) > 0.0
        assert int(row["control_views"]) > 10
    assert all(
        int(r["n_moves"]) == int(r["views"]) for r in trials if r["stop_reason"] == "max_views"
    )
    apples = read_rows(out / "apples.csv", APPLE_COLUMNS)
    assert len(apples) == sum(int(r["n_true"]) for r in trials)
    assert all(0.0 < float(a["control_surface_coverage"]) <= 1.0 for a in apples)
    detected = [a for a in apples if a["detected"] == "1"]
    assert detected
    assert all(float(a["center_error_mm"]) < 30.0 for a in detected)


def test_curves_hold_every_prefix_and_agree_with_trials(sweep: tuple[Path, Path]) -> None:
    """curves.csv has views 0..2 for each run; its rows at 1 and 2 are the trials' rows; the
    map never loses points as moves are added."""
    out, _ = sweep
    curves = read_rows(out / "curves.csv", TRIAL_COLUMNS)
    trials = read_rows(out / "trials.csv", TRIAL_COLUMNS)
    assert len(curves) == len(PLANNERS) * len(SCENES) * 3
    by_key = {(r["planner"], r["views"], r["scene"]): r for r in curves}
    for row in trials:
        assert by_key[(row["planner"], row["views"], row["scene"])] == row
    for planner in PLANNERS:
        for scene in SCENES:
            occupied = [int(by_key[(planner, str(k), scene)]["n_occupied"]) for k in range(3)]
            assert occupied[0] > 0
            assert occupied == sorted(occupied)


@pytest.mark.parametrize("planner", PLANNERS)
def test_a_prefix_equals_the_shorter_episode(sweep: tuple[Path, Path], planner: str) -> None:
    """The views=1 trial (a prefix of a 2-move episode) has exactly the metrics of a separate
    episode limited to 1 move, and the apple rows too."""
    from applenbv.control import control_reference
    from applenbv.episode import run_episode
    from applenbv.metrics import evaluate_episode

    out, cache = sweep
    scene = build_scene("generated:1", 0.0, IMAGE)
    control, cached = control_reference(scene, cache_dir=cache)
    assert cached
    config = planner_config_for(planner, VIEWS)
    result = run_episode(scene, planner, max_views=1, seed=0, planner_config=config)
    metrics = evaluate_episode(result, control=control)
    key = (planner, "1", "generated:1")
    row = next(
        r
        for r in read_rows(out / "trials.csv", TRIAL_COLUMNS)
        if (r["planner"], r["views"], r["scene"]) == key
    )
    for name, value in metrics.means.items():
        assert row[name] == format_value(value), name
    assert row["recall"] == format_value(metrics.recall)
    apples = [
        r
        for r in read_rows(out / "apples.csv", APPLE_COLUMNS)
        if (r["planner"], r["views"], r["scene"]) == key
    ]
    assert [r["control_voxel_recall"] for r in apples] == [
        format_value(a.control_voxel_recall) for a in metrics.apples
    ]


def test_views_csv_and_report(sweep: tuple[Path, Path]) -> None:
    """views.csv has the start scan and every request of each run; the report embeds all
    figures (the calibration plot among them) and a thumbnail per scene, and records the
    command."""
    out, _ = sweep
    views = read_rows(out / "views.csv", VIEW_COLUMNS)
    starts = [v for v in views if v["kind"] == "start"]
    assert len(starts) == len(PLANNERS) * len(SCENES)
    assert all(float(v["selection_ms"]) > 0.0 for v in views if v["kind"] == "move")
    thumbs = sorted(p.name for p in (out / "thumbnails").glob("*.png"))
    assert thumbs == ["generated_0_d0.png", "generated_1_d0.png"]
    text = (out / "report.html").read_text(encoding="utf-8")
    # 7 figures plus the calibration plot (matched apples have intervals), and the thumbnails.
    assert text.count("data:image/png;base64,") == 8 + len(thumbs)
    assert "id='fig-calibration'" in text
    assert (out / "calibration.json").is_file()
    assert "pytest sweep" in text


def test_rerun_skips_finished_trials_and_grows_the_grid(sweep: tuple[Path, Path]) -> None:
    """Resuming a finished sweep runs nothing and leaves the CSVs byte-identical; adding a
    planner runs only its runs; a different image size is refused."""
    out, cache = sweep
    copy = out.parent / "resumed"
    shutil.copytree(out, copy)
    before = {n: (copy / n).read_bytes() for n in ("trials.csv", "curves.csv", "apples.csv")}
    ran: list[RunOutcome] = []
    again = run_sweep(_spec(cache), copy, workers=1, stream=io.StringIO(), on_outcome=ran.append)
    assert (again.n_skipped, again.n_runs, ran) == (4, 4, [])
    assert {n: (copy / n).read_bytes() for n in before} == before
    grown = run_sweep(
        _spec(cache, scenes=("generated:0",), planners=("nbv", "random-view")),
        copy,
        workers=1,
        stream=io.StringIO(),
        on_outcome=ran.append,
    )
    assert [o.run.planner for o in ran] == ["random-view"]
    assert grown.n_skipped == 1
    trials = read_rows(copy / "trials.csv", TRIAL_COLUMNS)
    assert len(trials) == 8 + 2
    old = [r for r in trials if r["planner"] != "random-view"]
    assert _comparable(old) == _comparable(read_rows(out / "trials.csv", TRIAL_COLUMNS))
    with pytest.raises(ValueError, match="holds a sweep with settings"):
        run_sweep(_spec(cache, image_size=(200, 150)), copy, workers=1, stream=io.StringIO())


def test_a_failing_trial_is_recorded_and_the_sweep_goes_on(
    sweep: tuple[Path, Path], tmp_path: Path
) -> None:
    """A broken scene file fails its trials in the worker with the error in the row; the other
    scene still runs; exit status 1 from the command; once the file is fixed the rerun retries
    only the failed trials (no control here, to keep it quick)."""
    from applenbv.world import generate_scene, save_scene

    _, cache = sweep
    broken = tmp_path / "tree.toml"
    parser = argparse.ArgumentParser(prog="applenbv")
    add_experiment_parser(parser.add_subparsers(dest="command"))
    broken.write_text("this is [not a scene\n", encoding="utf-8")
    args = parser.parse_args(
        [
            "experiment",
            "--scenes",
            f"generated:0,{broken}",
            "--planners",
            "nbv",
            "--views",
            "1",
            "--camera",
            "small",
            "--cache-dir",
            str(cache),
            "--workers",
            "1",
            "--no-report",
            "--no-control",
            "--out",
            str(tmp_path / "sweep"),
        ]
    )
    assert run_experiment_command(args) == 1
    trials = read_rows(tmp_path / "sweep" / "trials.csv", TRIAL_COLUMNS)
    status = {r["scene"]: (r["status"], r["error"]) for r in trials}
    assert status["generated:0"] == ("ok", "")
    assert status[str(broken)][0] == "error"
    assert "SceneError" in status[str(broken)][1]
    save_scene(generate_scene(3, n_apples=2), broken)
    ran: list[RunOutcome] = []
    run_sweep(
        _spec(
            cache,
            scenes=("generated:0", str(broken)),
            planners=("nbv",),
            views=(1,),
            use_control=False,
        ),
        tmp_path / "sweep",
        workers=1,
        stream=io.StringIO(),
        on_outcome=ran.append,
    )
    assert [o.run.scene for o in ran] == [str(broken)]
    assert ran[0].error is None
    trials = read_rows(tmp_path / "sweep" / "trials.csv", TRIAL_COLUMNS)
    assert [r["status"] for r in trials] == ["ok", "ok"]


def test_ray_gives_the_same_rows_as_the_process_pool(
    sweep: tuple[Path, Path], tmp_path: Path
) -> None:
    """The same grid on a local Ray instance (2 CPUs) gives rows identical to the process
    pool's in every column except the timings."""
    ray = pytest.importorskip("ray")
    from applenbv.experiment.executors import RayExecutor

    out, cache = sweep
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        executor = RayExecutor(None)
        run_sweep(_spec(cache), tmp_path / "ray", executor=executor, stream=io.StringIO())
        executor.close()
    finally:
        ray.shutdown()
    for name, columns in (
        ("trials.csv", TRIAL_COLUMNS),
        ("curves.csv", TRIAL_COLUMNS),
        ("apples.csv", APPLE_COLUMNS),
        ("views.csv", VIEW_COLUMNS),
    ):
        pool_rows = _comparable(read_rows(out / name, columns))
        ray_rows = _comparable(read_rows(tmp_path / "ray" / name, columns))
        assert ray_rows == pool_rows, name


def test_confident_stop_reaches_the_episodes_and_calibration_is_written(tmp_path: Path) -> None:
    """--stop confident with a width every interval is under (1 m) ends each episode at the
    start scan: every trial says stop_reason confident with 0 moves, the settings record the
    rule, and calibration.json holds the diameter and volume curves of the detected apples."""
    import json

    out = tmp_path / "out"
    spec = _spec(
        tmp_path / "cache",
        scenes=("generated:0",),
        planners=("nbv",),
        views=(1, 2),
        use_control=False,
        stop="confident",
        confident_width_m=1.0,
    )
    result = run_experiment(spec, out, workers=1, report=False, stream=io.StringIO())
    assert result.sweep.n_failed == 0
    trials = read_rows(out / "trials.csv", TRIAL_COLUMNS)
    assert [(r["stop_reason"], r["n_moves"]) for r in trials] == [("confident", "0")] * 2
    manifest = json.loads((out / "experiment.json").read_text("utf-8"))
    assert manifest["settings"]["stop"] == "confident"
    calibration = json.loads((out / "calibration.json").read_text("utf-8"))
    quantities = {(c["quantity"], c["views"]) for c in calibration["curves"]}
    assert quantities == {("diameter", 1), ("diameter", 2), ("volume", 1), ("volume", 2)}
    apples = read_rows(out / "apples.csv", APPLE_COLUMNS)
    detected = [a for a in apples if a["detected"] == "1"]
    assert detected
    for a in detected:
        low, high = float(a["diameter_ci95_low_m"]), float(a["diameter_ci95_high_m"])
        assert low < high
        assert (abs(float(a["diameter_z"])) <= 1.959963984540054) == (a["diameter_in_ci95"] == "1")
