"""Tests of `applenbv bench`: the harness (ratios, goals, agreement, skips), the sections' result
layout, and the helpers.

No test asserts a measured time: the harness is tested with a fake clock, and speed claims live in
the bench output, never in tests.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from applenbv import _core
from applenbv.bench import cli as bench_cli
from applenbv.bench import collision, fitting
from applenbv.bench.config import SECTIONS, BenchConfig
from applenbv.bench.fit_select import core_next_view
from applenbv.bench.gain_select import SEED_APPLES, SEED_RADIUS_M, gain_section, leafy_map
from applenbv.bench.harness import (
    Contender,
    Measurement,
    Pairing,
    SectionSpec,
    Workload,
    agreement_goal,
    peer,
    run_section,
    slowdown_goal,
    speedup_goal,
)
from applenbv.bench.integration import (
    OCTOMAP_EXACT,
    OURS_EXACT,
    MapJob,
    agree_maps,
    insert_voxel_map,
    integration_section,
    iou,
    pack_keys,
    score_map,
)
from applenbv.bench.numpy_selection import SHOULDER, TOWARD, NumpyPlanner, SimpleSphere, seed_map
from applenbv.bench.peers import import_peer
from applenbv.bench.report import loglog_slope
from applenbv.bench.runner import run_bench
from applenbv.bench.scans import DENSE_SPHERES, PointScan, dense_depth_scan
from applenbv.bench.timing import Timing, time_call

TINY = replace(
    BenchConfig.quick_preset(),
    repeats=2,
    peer_repeats=1,
    warmup=0,
    seed_views=2,
    seed_image=(96, 72),
    dense_image=(32, 24),
    resolutions_m=(0.01,),
    collision_configs=20,
    collision_paths=2,
    scaling_points=(1_000, 3_000),
    scaling_apples=(1, 3),
    episodes=1,
    episode_max_views=1,
    episode_image=(80, 60),
)
ONE = replace(TINY, repeats=3, peer_repeats=3, warmup=1)


class FakeClock:
    """A clock that only the contenders move: ``spend(wall_ms, cpu_ms)``."""

    def __init__(self) -> None:
        self.wall_s = 0.0
        self.cpu_s = 0.0

    def __call__(self) -> tuple[float, float]:
        return self.wall_s, self.cpu_s

    def spend(self, wall_ms: float, cpu_ms: float) -> None:
        self.wall_s += wall_ms / 1000.0
        self.cpu_s += cpu_ms / 1000.0


def _timed_spec(clock: FakeClock, ours_ms: float, peer_ms: float, goal: Any) -> SectionSpec:
    """One workload, ours spending ``ours_ms`` (CPU twice that: two threads), the peer
    ``peer_ms`` (CPU the same: one thread)."""

    def ours(_data: object) -> str:
        clock.spend(ours_ms, 2.0 * ours_ms)
        return "ours"

    def theirs(_data: object) -> str:
        clock.spend(peer_ms, peer_ms)
        return "peer"

    return SectionSpec(
        key="toy",
        title="toy",
        workloads=[Workload("w", None, {"n": 1})],
        contenders=[Contender("ours", ours), peer("peer", theirs)],
        pairings=[Pairing("ours", "peer", "toy pairing", goal)],
    )


def _silent(_line: str) -> None:
    return None


def test_harness_ratios_come_from_the_two_medians() -> None:
    """speed-up = peer median / ours and CPU speed-up = peer CPU / ours CPU, each from its own
    contender's timings (ours 2 ms wall / 4 ms CPU, peer 30 ms wall and CPU)."""
    clock = FakeClock()
    section = run_section(_timed_spec(clock, 2.0, 30.0, None), ONE, _silent, clock=clock)
    (row,) = section.rows
    assert row["ours_ms"] == pytest.approx(2.0)
    assert row["ours_cpu_ms"] == pytest.approx(4.0)
    assert row["peer_ms"] == pytest.approx(30.0)
    assert row["peer_cpu_ms"] == pytest.approx(30.0)
    assert row["speedup"] == pytest.approx(15.0)
    assert row["cpu_speedup"] == pytest.approx(7.5)
    assert row["time_ratio"] == pytest.approx(2.0 / 30.0)
    assert row["ours_timing"]["repeats"] == 3  # type: ignore[index]
    assert row["ours_timing"]["warmup"] == 1  # type: ignore[index]
    assert row["n"] == 1


def test_a_slowed_contender_misses_its_goal() -> None:
    """Goal >= 10x wall and >= 5x CPU: ours at 2 ms against a 30 ms peer meets it; slowed to
    5 ms it misses the wall goal (6x) and the CPU goal (3x), and the detail says by how much."""
    goal = speedup_goal(10.0, min_cpu=5.0)
    clock = FakeClock()
    fast = run_section(_timed_spec(clock, 2.0, 30.0, goal), ONE, _silent, clock=clock)
    slow = run_section(_timed_spec(clock, 5.0, 30.0, goal), ONE, _silent, clock=clock)
    assert [t.met for t in fast.targets] == [True]
    (missed,) = slow.targets
    assert not missed.met
    assert missed.value == pytest.approx(6.0)
    assert "wall short by 1.67x" in missed.detail
    assert "CPU short by 1.67x" in missed.detail
    assert missed.name == "toy toy pairing: w"


def test_slowdown_goal_bounds_ours_against_ours() -> None:
    """The labelled-vs-unlabelled goal (<= 1.15x the time): 1.1x meets it, 1.3x does not."""
    goal = slowdown_goal(1.15)
    clock = FakeClock()
    ok = run_section(_timed_spec(clock, 11.0, 10.0, goal), ONE, _silent, clock=clock)
    over = run_section(_timed_spec(clock, 13.0, 10.0, goal), ONE, _silent, clock=clock)
    assert ok.targets[0].met
    assert ok.targets[0].value == pytest.approx(1.1)
    assert not over.targets[0].met
    assert "15.0 points over" in over.targets[0].detail


def _half_scan(job: MapJob) -> Any:
    """A 'peer' that loses every second point of every scan."""
    halved = [
        PointScan(s.points_in_world[::2], s.sensor_origin_in_world, s.labels[::2])
        for s in job.scans
    ]
    return insert_voxel_map(MapJob(halved, job.voxel_size_m, job.max_range_m), "per_point")


def test_a_peer_that_disagrees_lowers_the_agreement() -> None:
    """Our exact map against itself agrees 100 % (occupied and free); against a peer that drops
    half the points both IoUs fall below 100 % and the agreement goal is missed."""
    scan = dense_depth_scan(48, 36)
    job = MapJob([scan], 0.01, None)
    goal = agreement_goal(at_least={"iou_occupied_pct": 99.0, "iou_free_pct": 99.0})
    spec = SectionSpec(
        key="toy",
        title="toy",
        workloads=[Workload("dense", job)],
        contenders=[
            Contender("ours", lambda j: insert_voxel_map(j, "per_point")),
            peer("same", lambda j: insert_voxel_map(j, "per_point")),
            peer("half", _half_scan),
        ],
        pairings=[Pairing("ours", "same", "same", goal), Pairing("ours", "half", "half", goal)],
        score=score_map,
        agree=agree_maps,
        keep_outputs=False,
    )
    section = run_section(spec, replace(ONE, repeats=1, peer_repeats=1, warmup=0), _silent)
    same, half = section.rows
    assert same["iou_occupied_pct"] == 100.0
    assert same["iou_free_pct"] == 100.0
    assert float(half["iou_occupied_pct"]) < 100.0  # type: ignore[arg-type]
    assert float(half["iou_free_pct"]) < 100.0  # type: ignore[arg-type]
    assert [t.met for t in section.targets] == [True, False]
    assert "iou_occupied_pct" in section.targets[1].detail
    # memory per known voxel is the map's own estimate over its known voxels
    assert same["ours_bytes_per_voxel"] == pytest.approx(
        float(same["ours_memory_bytes"]) / float(same["ours_n_known"])  # type: ignore[arg-type]
    )


def test_integration_declares_both_parities_the_extra_and_the_labelled_row(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With OctoMap missing, its contenders are skipped with the reason and only the labelled
    pairing (ours vs ours) remains; the section declares exact, fast, fast-same, mixed and
    labelled."""
    spec = integration_section(TINY, [("dense", [dense_depth_scan(16, 12)], None)])
    labels = [p.label.split(" ")[0] for p in spec.pairings]
    assert labels == ["exact", "fast", "fast-same", "mixed", "labelled"]
    exact = next(p for p in spec.pairings if p.label == "exact")
    assert (exact.ours, exact.peer) == (OURS_EXACT, OCTOMAP_EXACT)
    monkeypatch.setitem(sys.modules, "octomap", None)
    lines: list[str] = []
    section = run_section(spec, replace(TINY, repeats=1), lines.append)
    assert section.skipped[0]["what"] == "octomap"
    assert "pip install octomap-python" in section.skipped[0]["reason"]
    assert [r["pairing"] for r in section.rows] == ["labelled vs unlabelled (both ours, fast)"]
    assert section.rows[0]["iou_occupied_pct"] == 100.0
    assert any("skipped octomap" in line for line in lines)


def test_integration_rows_at_parity_with_octomap() -> None:
    """With OctoMap installed each workload has the five rows, CPU times beside wall ones, both
    agreements and OctoMap's bytes per known voxel. The exact parity's occupied sets agree to
    >= 99 % and its free sets to > 95 % (the map's own agreement with OctoMap is
    tests/test_octomap_agreement.py's business; this checks that the modes are paired)."""
    pytest.importorskip("octomap")
    spec = integration_section(
        replace(TINY, resolutions_m=(0.01,)), [("dense", [dense_depth_scan(24, 18)], None)]
    )
    section = run_section(spec, replace(TINY, repeats=1), _silent)
    assert len(section.rows) == 5
    for row in section.rows:
        for key in ("ours_ms", "ours_cpu_ms", "peer_ms", "peer_cpu_ms", "cpu_speedup"):
            assert math.isfinite(float(row[key])), key  # type: ignore[arg-type]
    exact = section.rows[0]
    assert exact["pairing"] == "exact"
    assert float(exact["iou_occupied_pct"]) >= 99.0  # type: ignore[arg-type]
    assert float(exact["iou_free_pct"]) > 95.0  # type: ignore[arg-type]
    assert float(exact["peer_bytes_per_voxel"]) > 0.0  # type: ignore[arg-type]
    assert int(exact["peer_n_tree_nodes"]) > 0  # type: ignore[call-overload]
    fast = section.rows[1]
    assert fast["pairing"] == "fast"
    for key in ("iou_free_ours_vs_exact_pct", "iou_free_peer_vs_exact_pct"):
        assert 0.0 < float(fast[key]) <= 100.0, key  # type: ignore[arg-type]
    # the same rule on both sides (its agreement: tests/test_octomap_agreement.py)
    same = section.rows[2]
    assert str(same["pairing"]).startswith("fast-same")
    assert float(same["iou_occupied_pct"]) >= 99.0  # type: ignore[arg-type]
    assert float(same["iou_free_pct"]) > 95.0  # type: ignore[arg-type]
    assert "iou_free_ours_vs_exact_pct" not in exact


def test_spec_rejects_unknown_and_duplicate_contenders() -> None:
    """A pairing must name contenders of the section, and names must be unique."""
    with pytest.raises(ValueError, match="names 'nobody'"):
        SectionSpec("k", "t", [], [Contender("a", lambda d: d)], [Pairing("a", "nobody")])
    with pytest.raises(ValueError, match="unique"):
        SectionSpec("k", "t", [], [Contender("a", lambda d: d), peer("a", lambda d: d)])
    with pytest.raises(ValueError, match="at least one bound"):
        agreement_goal()


def test_contenders_run_only_on_their_workload_kinds() -> None:
    """kinds= restricts a contender; measurements without pairings become the rows."""
    seen: list[tuple[str, object]] = []

    def make(name: str) -> Any:
        def run(data: object) -> None:
            seen.append((name, data))

        return run

    spec = SectionSpec(
        "k",
        "t",
        [Workload("a", 1, kind="x"), Workload("b", 2, kind="y")],
        [Contender("on x", make("on x"), kinds=("x",)), Contender("anywhere", make("anywhere"))],
    )
    section = run_section(spec, replace(ONE, repeats=1, warmup=0), _silent)
    assert [(r["workload"], r["contender"]) for r in section.rows] == [
        ("a", "on x"),
        ("a", "anywhere"),
        ("b", "anywhere"),
    ]
    assert ("on x", 2) not in seen


def test_close_runs_even_when_a_contender_fails() -> None:
    """The section's close hook (a simulator) runs when a contender raises."""
    closed: list[bool] = []

    def boom(_data: object) -> None:
        raise RuntimeError("boom")

    spec = SectionSpec(
        "k", "t", [Workload("a", None)], [Contender("x", boom)], close=lambda: closed.append(True)
    )
    with pytest.raises(RuntimeError, match="boom"):
        run_section(spec, ONE, _silent)
    assert closed == [True]


def test_collision_agreement_counts_and_explains_disagreements() -> None:
    """Two verdict lists that differ in one configuration: one disagreement, explained when the
    Rust clearance there is within 2 mm of zero, unexplained otherwise."""

    class Rust:
        def __init__(self, clearance_m: float) -> None:
            self.clearance = clearance_m

        def clearance_m(self, q: Any, *, max_distance_m: float) -> float:
            return self.clearance

    configs = np.zeros((4, 6))
    for clearance, unexplained in ((0.001, 0), (0.01, 1)):
        job = collision.CollisionJob(Rust(clearance), None, configs, ())  # type: ignore[arg-type]
        w = Workload("w", job, kind="configs")
        timing = Timing.from_samples([1.0])
        ours = Measurement(Contender("o", lambda d: d), w, timing, None, {})
        other = Measurement(Contender("p", lambda d: d), w, timing, None, {})
        ours.score = collision._score(w, [True, False, False, True])
        other.score = collision._score(w, [True, False, True, True])
        agree = collision._agree(w, ours, other, {})
        assert agree["n_disagree"] == 1
        assert agree["agreement_pct"] == pytest.approx(75.0)
        assert agree["n_unexplained"] == unexplained
        assert ours.score["n_colliding"] == 2


def test_leafy_map_labels_the_apple_voxels() -> None:
    """The gain section's map has apple-class voxels, all on the seed apples' surfaces, and
    other-class voxels (leaves, backdrop) off them."""
    vmap = leafy_map()
    apple = vmap.occupied_point_means(label=_core.LABEL_APPLE)
    other = vmap.occupied_point_means(label=_core.LABEL_OTHER)
    assert len(apple) > 100
    assert len(other) > 100

    def gap(points: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(points[:, None] - SEED_APPLES[None], axis=2) - SEED_RADIUS_M
        return np.asarray(np.abs(d).min(axis=1))

    assert gap(apple).max() < 0.01
    assert np.median(gap(other)) > 0.01


def test_gain_section_scores_the_same_candidates() -> None:
    """Ours at two ray grids and the numpy scorer on >= 200 shared candidates: two rows, a
    choice each, a rank correlation in [-1, 1] and the goal checked on the default grid."""
    section = run_section(gain_section(0), replace(ONE, repeats=1, warmup=0), _silent)
    assert [r["pairing"] for r in section.rows] == ["default rays", "16x12 rays"]
    for row in section.rows:
        assert int(row["n_candidates"]) >= 200  # type: ignore[call-overload]
        assert str(row["ours_chosen"]).startswith("#")
        assert str(row["peer_chosen"]).startswith("#")
        assert -1.0 <= float(row["spearman"]) <= 1.0  # type: ignore[arg-type]
        assert float(row["ours_core_ms"]) > 0.0  # type: ignore[arg-type]
        assert "peer_core_ms" not in row
    assert [t.goal for t in section.targets] == [">= 10x the numpy scorer, ours <= 10 ms"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path, str]:
    """One tiny `applenbv bench --quick --json --plot --markdown` run through the CLI."""
    directory = tmp_path_factory.mktemp("bench")
    json_path = directory / "out" / "result.json"
    plot_dir = directory / "plots"
    lines: list[str] = []
    mp = pytest.MonkeyPatch()
    mp.setattr(BenchConfig, "quick_preset", classmethod(lambda cls: TINY))
    mp.setattr("builtins.print", lambda *a, **k: lines.append(" ".join(str(x) for x in a)))
    try:
        code = bench_cli.main(
            [
                "bench",
                "--quick",
                "--json",
                str(json_path),
                "--plot",
                str(plot_dir),
                "--markdown",
                str(directory / "bench.md"),
            ]
        )
    finally:
        mp.undo()
    assert code == 0, "\n".join(lines)
    return json.loads(json_path.read_text()), plot_dir, "\n".join(lines)


@pytest.mark.slow
def test_quick_run_has_every_section_row_and_file(
    quick_run: tuple[dict[str, Any], Path, str],
) -> None:
    """Every section runs; every pair row has wall and CPU times and both ratios; the markdown
    has every table; the plots are written; the JSON records machine, peers and config."""
    result, plot_dir, text = quick_run
    assert set(result["sections"]) == set(SECTIONS)
    markdown = (plot_dir.parent / "bench.md").read_text()
    for key, section in result["sections"].items():
        assert section["status"] == "ok", (key, section["reason"])
        assert f"**{section['title']}**" in markdown
    for key in ("integration", "fitting", "selection", "collision"):
        rows = result["sections"][key]["rows"]
        assert rows, key
        for row in rows:
            for cell in ("ours_ms", "ours_cpu_ms", "peer_ms", "peer_cpu_ms", "speedup"):
                assert row[cell] is not None, (key, cell)
                assert row[cell] > 0.0, (key, cell)
    parities = {r["pairing"].split(" ")[0] for r in result["sections"]["integration"]["rows"]}
    if result["peers"]["octomap"]["available"]:
        assert parities == {"exact", "fast", "fast-same", "mixed", "labelled"}
    fits = [r for r in result["sections"]["fitting"]["rows"] if r["ours"] == "applenbv.fit_spheres"]
    assert all(r["ours_found"] == r["ours_n_true"] and r["ours_invented"] == 0 for r in fits)
    slopes = [s["slope"] for s in result["sections"]["scaling"]["extra"]["series"]]
    assert len(slopes) == 4
    assert all(math.isfinite(s) for s in slopes)
    episode = result["sections"]["episode"]
    assert sum(r["share_pct"] for r in episode["rows"]) == pytest.approx(100.0, abs=0.5)
    assert episode["extra"]["wall_ms_per_move"] > 0.0
    assert {p.name for p in plot_dir.glob("*.png")} == {
        "scaling.png",
        "episode.png",
        "speedups.png",
    }
    assert result["machine"]["cpus"] >= 1
    assert set(result["peers"]) == {"octomap", "open3d", "pyransac3d"}
    assert result["config"]["quick"] is True
    assert "log-log slope" in text
    for target in result["targets"]:
        assert isinstance(target["met"], bool)


def test_missing_peers_are_reported_as_skipped(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """With octomap, open3d and pyransac3d unimportable the bench still runs and says why."""
    for module in ("octomap", "open3d", "pyransac3d"):
        monkeypatch.setitem(sys.modules, module, None)  # makes `import module` raise ImportError
    cfg = replace(TINY, sections=("fitting", "selection"))
    result = run_bench(cfg, out=print)
    text = capsys.readouterr().out
    for module, package in (("octomap", "octomap-python"), ("open3d", "open3d")):
        peer_status = result["peers"][module]
        assert peer_status["available"] is False
        assert f"pip install {package}" in peer_status["reason"]
        assert f"peer {module}: skipped" in text
    fitting_json = result["sections"]["fitting"]
    assert {s["what"] for s in fitting_json["skipped"]} >= {"open3d", SEED_FIT_NAME}
    assert {r["peer"] for r in fitting_json["rows"]} == {"numpy RANSAC"}
    selection = result["sections"]["selection"]
    assert {r["peer"] for r in selection["rows"]} == {
        "numpy selection",
        "numpy RANSAC + numpy selection",
    }


SEED_FIT_NAME = "seed: Open3D DBSCAN + pyransac3d"


def test_import_peer_reports_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    """An unimportable module gives (None, status) naming the error and the pip command."""
    monkeypatch.setitem(sys.modules, "pyransac3d", None)
    module, status = import_peer("pyransac3d")
    assert module is None
    assert not status.available
    assert "could not be imported" in status.reason
    assert "pip install pyransac3d" in status.reason
    numpy_module, numpy_status = import_peer("numpy")
    assert numpy_module is np
    assert numpy_status.available
    assert numpy_status.version


def test_bad_repeats_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    """`--repeats 0` returns exit code 2 with a message naming the option."""
    assert bench_cli.main(["bench", "--repeats", "0"]) == 2
    assert "repeats must be an int >= 1, got 0" in capsys.readouterr().err


def test_timing_summary_of_known_samples() -> None:
    """Median, quartiles, extremes and the spread text of known wall and CPU samples."""
    t = Timing.from_samples([5.0, 1.0, 3.0, 2.0, 4.0], warmup=2, cpu_samples_ms=[10, 2, 6, 4, 8])
    assert (t.median_ms, t.q1_ms, t.q3_ms, t.min_ms, t.max_ms) == (3.0, 2.0, 4.0, 1.0, 5.0)
    assert (t.cpu_median_ms, t.cpu_q1_ms, t.cpu_q3_ms) == (6.0, 4.0, 8.0)
    assert t.repeats == 5
    assert t.warmup == 2
    assert t.spread == "IQR 2.00-4.00"
    one = Timing.from_samples([7.0])
    assert one.q1_ms == one.q3_ms == one.median_ms == 7.0
    assert math.isnan(one.cpu_median_ms)
    assert one.spread.startswith("min-max")
    with pytest.raises(ValueError, match="at least one"):
        Timing.from_samples([])
    with pytest.raises(ValueError, match="finite"):
        Timing.from_samples([1.0, math.nan])
    with pytest.raises(ValueError, match="one time per wall sample"):
        Timing.from_samples([1.0, 2.0], cpu_samples_ms=[1.0])


def test_time_call_counts_warmup_and_repeats() -> None:
    """time_call calls the workload warmup + repeats times and rejects bad counts."""
    calls: list[int] = []
    t = time_call(lambda: calls.append(1), repeats=4, warmup=3)
    assert len(calls) == 7
    assert t.repeats == 4
    assert t.warmup == 3
    with pytest.raises(ValueError, match="repeats"):
        time_call(lambda: None, repeats=0)
    with pytest.raises(ValueError, match="warmup"):
        time_call(lambda: None, repeats=1, warmup=-1)


def test_loglog_slope_recovers_a_power_law() -> None:
    """The fitted slope of t = 3 n^1.5 is 1.5; constant sizes are rejected."""
    sizes = [10.0, 100.0, 1000.0, 10000.0]
    assert loglog_slope(sizes, [3.0 * n**1.5 for n in sizes]) == pytest.approx(1.5)
    assert loglog_slope(sizes, [2.0] * 4) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="equal"):
        loglog_slope([5.0, 5.0], [1.0, 2.0])


def test_pack_keys_and_iou() -> None:
    """Packed keys are unique per voxel (negative keys included) and IoU counts overlap."""
    a = pack_keys([[0, 0, 0], [-1, 2, -3], [0, 0, 0], [5, -5, 5]])
    b = pack_keys([[-1, 2, -3], [7, 7, 7]])
    assert len(a) == 3
    assert len(b) == 2
    assert iou(a, b) == pytest.approx(1 / 4)
    assert iou(a, a) == 1.0
    empty = pack_keys(np.zeros((0, 3), dtype=np.int64))
    assert iou(empty, empty) == 1.0
    with pytest.raises(ValueError, match="range"):
        pack_keys([[1 << 21, 0, 0]])


def test_dense_scan_labels_sphere_points_apple() -> None:
    """Points labelled apple lie on one of the spheres, the others on none of them."""
    scan = dense_depth_scan(64, 48)
    centers = np.array([c for c, _ in DENSE_SPHERES])
    radii = np.array([r for _, r in DENSE_SPHERES])
    gap = np.abs(np.linalg.norm(scan.points_in_world[:, None] - centers[None], axis=2) - radii)
    on_sphere = gap.min(axis=1) < 1e-9
    apple = scan.labels == _core.LABEL_APPLE
    assert apple.any()
    assert (~apple).any()
    np.testing.assert_array_equal(apple, on_sphere)


def test_accuracy_counts_found_invented_and_errors() -> None:
    """A 1 mm-off sphere is found with 1 mm error; a far one is invented; a missing one is not."""
    truth = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    spheres = [
        SimpleSphere(np.array([0.001, 0.0, 0.0]), 0.052, np.zeros(0, np.int64)),
        SimpleSphere(np.array([0.5, 0.5, 0.5]), 0.05, np.zeros(0, np.int64)),
    ]
    acc = fitting.accuracy(spheres, truth, [0.05, 0.05])
    assert (acc.found, acc.n_true, acc.invented) == (1, 2, 1)
    assert acc.centre_error_mm == pytest.approx(1.0)
    assert acc.radius_error_mm == pytest.approx(2.0)
    perfect = fitting.Accuracy(2, 2, 0, 0.1, 0.1)
    assert perfect.at_least_as_good_as(acc)
    assert not acc.at_least_as_good_as(perfect)


def test_numpy_ransac_finds_the_seed_like_apples() -> None:
    """The numpy peer is a real fitter: all 5 apples, none invented, sub-mm centres."""
    cloud = fitting.apple_cloud(fitting.SEED_LIKE_CENTERS, seed=1)
    acc = fitting.accuracy(
        fitting.numpy_ransac(cloud), fitting.SEED_LIKE_CENTERS, [fitting.RADIUS_M] * 5
    )
    assert (acc.found, acc.invented) == (5, 0)
    assert acc.centre_error_mm < 1.0


def test_grid_centers_keep_apples_apart() -> None:
    """Grid apples are distinct and at least one spacing apart."""
    c = fitting.grid_centers(7)
    d = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(7)
    assert c.shape == (7, 3)
    assert d.min() == pytest.approx(0.12)


def test_numpy_selection_matches_the_core_planner() -> None:
    """The numpy reference picks the same apple, bin and position as NbvPlanner, call after call."""
    points, spheres = seed_map()
    ours = _core.NbvPlanner(toward_in_world=TOWARD, shoulder_in_world=SHOULDER)
    ref = NumpyPlanner()
    for _ in range(5):
        view = core_next_view(ours, points, spheres)
        expected = ref.next_view(points, spheres)
        assert view is not None
        assert expected is not None
        assert (view.apple, view.bin) == expected[:2]
        np.testing.assert_allclose(view.position, expected[2], atol=1e-9)
        ours.mark_visited(view.apple, view.bin)


def test_seed_pipeline_repeats_and_merges_touching_apples() -> None:
    """The seed peer is seeded (same spheres twice) and, like the seed, merges close apples."""
    o3d = pytest.importorskip("open3d")
    prs = pytest.importorskip("pyransac3d")
    cloud = fitting.seed_like_cloud(1)
    first = fitting.seed_pipeline(o3d, prs, cloud, seed=3)
    second = fitting.seed_pipeline(o3d, prs, cloud, seed=3)
    assert [(s.center.tolist(), s.radius) for s in first] == [
        (s.center.tolist(), s.radius) for s in second
    ]
    acc = fitting.accuracy(first, fitting.SEED_LIKE_CENTERS, [fitting.RADIUS_M] * 5)
    assert acc.found < 5  # DBSCAN(eps=5 cm) joins the touching apples into one cluster
