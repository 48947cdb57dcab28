"""The episode loop: failed views, stopping rules, records; and real PyBullet episodes."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from applenbv.control import control_reference
from applenbv.episode import Episode, EpisodeConfig, run_episode, with_camera_size
from applenbv.geometry import fibonacci_directions
from applenbv.metrics import evaluate_episode
from applenbv.pipeline import Estimator
from applenbv.planners import ControlConfig, NbvConfig, PlannerState, RandomConfig, ViewRequest
from applenbv.planners.base import MotionSafetyConfig, PlanningAttempt
from applenbv.planners.safety import (
    unknown_canopy_centers,
    unknown_canopy_centers_with_exempt_ends,
)
from applenbv.protocols import PerceivedObstacles, ScanLike
from applenbv.records import ViewRecord
from applenbv.results import write_outputs
from applenbv.truth import GroundTruth, sphere_truth
from applenbv.world import MoveResult, generate_scene, seed_scene
from applenbv.world.scene import Apple, Scene
from applenbv.world.truth import scene_truth

HOME_POSITION = np.array([0.30, 0.0, 0.75])
HOME_ROTATION = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
APPLES = (
    Apple(center=(0.80, -0.08, 0.62), radius=0.045),
    Apple(center=(0.78, 0.10, 0.66), radius=0.04),
)


@dataclass
class FakeFrame:
    rgb: np.ndarray
    depth_m: np.ndarray
    world_from_camera: np.ndarray


@dataclass
class FakeScan:
    points_in_world: np.ndarray
    sensor_origin_in_world: np.ndarray
    frame: FakeFrame
    labels: np.ndarray


@dataclass
class FakeWorld:
    """A test double of World: scans see the camera-facing half of each true sphere; the views
    whose (0-based) number is in ``fail`` are unreachable (in every attempt: a request for the
    pose of the request before it is another attempt at the same view), and so are the single
    requests (attempts) whose number is in ``fail_requests``. ``truth`` is what
    ``ground_truth()`` reports (default: the apples' own)."""

    apples: tuple[Apple, ...]
    fail: set[int] = field(default_factory=set)
    fail_requests: set[int] = field(default_factory=set)
    fail_all: bool = False
    truth: GroundTruth | None = None
    collide_on: set[int] = field(default_factory=set)
    planned_against: list[PerceivedObstacles | None] = field(default_factory=list)
    budgets: list[int | None] = field(default_factory=list)
    position: np.ndarray = field(default_factory=lambda: HOME_POSITION.copy())
    rotation: np.ndarray = field(default_factory=lambda: HOME_ROTATION.copy())
    n_requests: int = 0
    n_views: int = 0
    last_request: np.ndarray | None = None
    closed: bool = False
    reported_ms: tuple[float, float] = (0.0, 0.0)

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.position.copy(), self.rotation.copy()

    def render(self) -> FakeFrame:
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = self.rotation, self.position
        return FakeFrame(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.float32), pose)

    def perceive(self, frame: FakeFrame) -> FakeScan:
        dirs = fibonacci_directions(6000)
        position = frame.world_from_camera[:3, 3]
        parts = []
        for a in self.apples:
            c = np.asarray(a.center)
            toward = (position - c) / np.linalg.norm(position - c)
            parts.append(c + a.radius * dirs[dirs @ toward > 0.2])
        points = np.vstack(parts)
        return FakeScan(points, position.copy(), frame, np.full(len(points), 1, np.uint8))

    def ground_truth(self) -> GroundTruth:
        if self.truth is not None:
            return self.truth
        return GroundTruth(tuple(sphere_truth(a.center, a.radius) for a in self.apples))

    def move_camera_to(
        self,
        position: np.ndarray,
        world_from_camera: np.ndarray,
        *,
        planning_world: PerceivedObstacles | None = None,
        planning_checks: int | None = None,
    ) -> MoveResult:
        request = np.concatenate([np.ravel(position), np.ravel(world_from_camera)])
        if self.last_request is not None and not np.array_equal(request, self.last_request):
            self.n_views += 1
        self.last_request = request
        n, attempt = self.n_views, self.n_requests
        self.n_requests += 1
        self.planned_against.append(planning_world)
        self.budgets.append(planning_checks)
        if self.fail_all or n in self.fail or attempt in self.fail_requests:
            return MoveResult(
                False, "ik: unreachable (test)", 1.5, 0.0, float("nan"), float("nan"), 0.0
            )
        self.position = np.asarray(position, dtype=np.float64).copy()
        self.rotation = np.asarray(world_from_camera, dtype=np.float64).copy()
        hits = int(n in self.collide_on)
        obstacles_ms, contacts_ms = self.reported_ms
        return MoveResult(
            True,
            "ok",
            2.0,
            3.0,
            0.0,
            0.0,
            0.1,
            true_collisions=hits,
            obstacles_ms=obstacles_ms,
            contacts_ms=contacts_ms,
        )

    def close(self) -> None:
        self.closed = True


class ScriptedPlanner:
    """A test double planner: returns the given positions in order (looking at +x), then None."""

    name = "scripted"

    def __init__(self, positions: list[tuple[float, float, float]], endless: bool = False) -> None:
        self.positions = list(positions)
        self.endless = endless
        self.unreachable: list[ViewRequest] = []
        self.states: list[PlannerState] = []

    def next_view(self, state: PlannerState) -> ViewRequest | None:
        self.states.append(state)
        if not self.positions and not self.endless:
            return None
        p = np.array(self.positions.pop(0) if self.positions else (0.3, 0.0, 0.7))
        target = p + np.array([0.5, 0.0, 0.0])
        return ViewRequest(position=p, world_from_camera=HOME_ROTATION, target=target)

    def mark_unreachable(self, view: ViewRequest) -> None:
        self.unreachable.append(view)


def _scene() -> Scene:
    return Scene(name="two-apples", apples=APPLES)


POSITIONS = [(0.3, 0.1, 0.7), (0.3, -0.1, 0.7), (0.3, 0.0, 0.6), (0.3, 0.0, 0.8), (0.3, 0.2, 0.6)]


def test_failed_view_is_handed_back_and_the_episode_goes_on() -> None:
    """The 2nd request fails: it is recorded unreached with its reason, given back to the planner
    by mark_unreachable, and max_views counts only reached moves."""
    world = FakeWorld(APPLES, fail={1})
    planner = ScriptedPlanner(POSITIONS)
    result = Episode(_scene(), planner, config=EpisodeConfig(max_views=3), world=world).run()
    assert [v.kind for v in result.views] == ["start", "move", "move", "move", "move"]
    assert [v.reached for v in result.views] == [True, True, False, True, True]
    failed = result.views[2]
    assert failed.reason == "ik: unreachable (test)"
    assert failed.n_raw_points == 0
    assert failed.times.ik_ms == 3.0  # 1.5 ms in each canopy margin (MotionSafetyConfig)
    assert failed.planning_margin_m == 0.15
    assert len(planner.unreachable) == 1
    np.testing.assert_array_equal(planner.unreachable[0].position, POSITIONS[1])
    assert result.n_moves == 3
    assert result.stop_reason == "max_views"
    assert len(result.images) == 4
    assert not world.closed  # a world passed in is the caller's to close


def test_planner_stop_ends_the_episode() -> None:
    """With max_views None the episode ends when the planner returns None."""
    planner = ScriptedPlanner(POSITIONS[:2])
    result = Episode(_scene(), planner, world=FakeWorld(APPLES)).run()
    assert result.stop_reason == "planner"
    assert result.n_moves == 2
    assert [s.n_moves for s in planner.states] == [0, 1, 2]


def test_confident_stop_ends_when_every_diameter_interval_is_narrow_and_not_before() -> None:
    """stop="confident" ends the episode once every detected apple's 95 % diameter interval is
    narrower than the threshold: a generous threshold stops right after the start scan, one
    below every interval width runs to max_views, and the stop reason says which."""
    generous = EpisodeConfig(max_views=3, stop="confident", confident_width_m=1.0)
    result = Episode(
        _scene(), ScriptedPlanner(POSITIONS), config=generous, world=FakeWorld(APPLES)
    ).run()
    assert result.stop_reason == "confident"
    assert result.n_moves == 0
    widths = [a.diameter_ci_m[1] - a.diameter_ci_m[0] for a in result.apples if a.diameter_ci_m]
    assert len(widths) == 2
    strict = EpisodeConfig(max_views=3, stop="confident", confident_width_m=min(widths) / 1e6)
    result = Episode(
        _scene(), ScriptedPlanner(POSITIONS), config=strict, world=FakeWorld(APPLES)
    ).run()
    assert result.stop_reason == "max_views"
    assert result.n_moves == 3
    with pytest.raises(ValueError, match="confident_width_m"):
        EpisodeConfig(stop="confident", confident_width_m=0.0)
    with pytest.raises(ValueError, match="stop must be"):
        EpisodeConfig(stop="sometimes")  # type: ignore[arg-type]


def test_safety_cap_stops_an_endless_failing_planner() -> None:
    """Every request fails: the episode stops at max_attempts without raising."""
    planner = ScriptedPlanner([], endless=True)
    config = EpisodeConfig(max_attempts=6)
    result = Episode(_scene(), planner, config=config, world=FakeWorld(APPLES, fail_all=True)).run()
    assert result.stop_reason == "safety cap"
    assert len(result.views) == 7
    assert result.n_moves == 0
    assert len(planner.unreachable) == 6


def test_records_carry_points_and_stage_times_and_the_fit_finds_the_apples() -> None:
    """Each reached view records raw points, new voxels and timings; the final fit recovers both
    apples to within 1 mm, with bin counts that add up to the inliers."""
    seen = []
    result = Episode(_scene(), ScriptedPlanner(POSITIONS[:3]), world=FakeWorld(APPLES)).run(
        on_view=seen.append
    )
    assert seen == list(result.views)
    start = result.views[0]
    assert start.n_raw_points > 1000
    assert start.n_points_added == start.n_occupied > 100
    for v in result.views:
        assert v.times.integration_ms > 0.0
        assert v.times.fitting_ms > 0.0
        assert v.times.render_ms > 0.0
    assert all(v.times.selection_ms > 0.0 for v in result.views[1:])
    assert len(result.apples) == 2
    for apple in APPLES:
        errors = [np.linalg.norm(e.center - apple.center) for e in result.apples]
        assert min(errors) < 1e-3
    for est in result.apples:
        assert int(est.bin_counts.sum()) == est.n_points
    assert len(result.points) == result.views[-1].n_occupied
    m = evaluate_episode(result)
    assert (m.recall, m.precision) == (1.0, 1.0)


def _small(scene: Scene) -> Scene:
    return with_camera_size(scene, 320, 240)


@pytest.mark.slow
def test_real_nbv_episode_on_a_small_scene_finds_every_apple(tmp_path: Path) -> None:
    """A real PyBullet episode (3 generated apples, 320x240, nbv, 3 moves): every apple found,
    none invented, centre error <= 2 mm, volume error <= 5 %; files written and valid."""
    scene = _small(generate_scene(3, n_apples=3))
    result = run_episode(scene, "nbv", max_views=3, seed=0)
    assert result.n_moves == 3
    for view in result.views[1:]:
        # the perceived collision world and the true-world check are timed stages of a move
        assert view.times.obstacles_ms > 0.0
        assert view.times.contacts_ms > 0.0
    m = evaluate_episode(result)
    assert m.recall == 1.0
    assert m.precision == 1.0
    assert m.means["center_error_mm_mean"] is not None
    assert m.means["center_error_mm_mean"] <= 2.0
    assert m.means["volume_error_pct_abs_mean"] <= 5.0
    paths = write_outputs(tmp_path, result, m)
    doc = json.loads(paths["result"].read_text())
    assert len(doc["views"]) == len(result.views)
    assert len(doc["apples"]) == 3
    assert doc["metrics"]["recall"] == 1.0
    assert paths["points"].stat().st_size > 1000
    assert paths["map"].exists()
    assert len(list((tmp_path / "views").glob("view_*.png"))) == result.n_moves + 1


@pytest.mark.slow
def test_real_episode_is_deterministic_for_a_seed() -> None:
    """Same scene, planner and seed: the same views, points and fitted apples, bit for bit."""
    scene = _small(seed_scene())
    a = run_episode(scene, "random-view", max_views=2, seed=4, keep_images=False)
    b = run_episode(scene, "random-view", max_views=2, seed=4, keep_images=False)
    assert [(v.apple, v.bin, v.reached) for v in a.views] == [
        (v.apple, v.bin, v.reached) for v in b.views
    ]
    for va, vb in zip(a.views, b.views, strict=True):
        np.testing.assert_array_equal(va.camera_position, vb.camera_position)
    np.testing.assert_array_equal(a.points, b.points)
    assert [(tuple(x.center), x.diameter_m) for x in a.apples] == [
        (tuple(x.center), x.diameter_m) for x in b.apples
    ]


@pytest.mark.slow
def test_control_reference_is_cached_and_bounds_the_coverage(tmp_path: Path) -> None:
    """The control (a reduced grid) is computed once and then read from the cache; an nbv run's
    coverage against it is positive and not far above 1."""
    scene = _small(generate_scene(5, n_apples=2))
    config = ControlConfig(
        shell_radii_m=(0.3,),
        azimuths_deg=(-40.0, 0.0, 40.0),
        elevations_deg=(-20.0, 20.0),
        plane_y_m=(-0.1, 0.1),
        plane_z_m=(0.6,),
    )
    first, cached = control_reference(scene, config=config, cache_dir=tmp_path)
    assert not cached
    again, cached = control_reference(scene, config=config, cache_dir=tmp_path)
    assert cached
    assert again.n_points == first.n_points
    for k1, k2 in zip(first.apple_keys, again.apple_keys, strict=True):
        np.testing.assert_array_equal(k1, k2)
    assert all(n > 50 for n in first.n_points)
    result = run_episode(scene, "nbv", max_views=2, keep_images=False)
    m = evaluate_episode(result, control=first)
    for apple in m.apples:
        assert apple.coverage_vs_control is not None
        assert 0.2 < apple.coverage_vs_control < 1.3
        assert apple.control_voxel_recall is not None
        assert apple.control_voxel_recall <= 1.0


def test_two_processes_that_need_one_control_compute_it_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two callers asking for the same reference at once (two workers of a sweep): one runs
    the control while the other waits for the cache's lock, then reads what it stored."""
    import threading
    import time

    from applenbv import control

    computed: list[str] = []

    def slow_control(
        scene: Scene,
        voxel_size_m: float,
        config: ControlConfig,
        key: str,
        on_view: object,
        cache_dir: Path | None,
    ) -> object:
        computed.append(key)
        time.sleep(0.3)
        reference = control.ControlReference(
            apple_keys=(np.zeros((1, 3), np.int64),), n_views=7, key=key, voxel_size_m=0.01
        )
        if cache_dir is not None:
            control.store_reference(cache_dir, reference)
        return reference

    monkeypatch.setattr(control, "_run_control", slow_control)
    scene = _scene()
    found: list[tuple[object, bool]] = []

    def ask() -> None:
        found.append(control_reference(scene, cache_dir=tmp_path))

    threads = [threading.Thread(target=ask) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(computed) == 1
    assert sorted(cached for _, cached in found) == [False, True]
    # without the cache each call computes
    control_reference(scene, cache_dir=tmp_path, use_cache=False)
    assert len(computed) == 2


def _views(planner: str, truth: GroundTruth | None, config: object = None) -> list[tuple]:
    world = FakeWorld(APPLES, truth=truth)
    cfg = EpisodeConfig(max_views=3, seed=2, planner_config=config)  # type: ignore[arg-type]
    result = Episode(_scene(), planner, config=cfg, world=world).run()
    return [(v.apple, v.bin, v.reached, tuple(v.camera_position)) for v in result.views]


SCRAMBLED = GroundTruth(
    (
        sphere_truth((0.55, 0.25, 0.40), 0.05),
        sphere_truth((0.70, -0.30, 0.85), 0.03),
        sphere_truth((0.60, 0.00, 0.50), 0.04),
    )
)


@pytest.mark.parametrize("planner", ["nbv", "nbv-gain", "random-view", "random"])
def test_estimating_planners_never_see_the_ground_truth(planner: str) -> None:
    """The same world with its reported truth scrambled (other apples, other count) or absent
    (no apples) gives the same views, bit for bit: the planner's choices depend on the scans
    only. The control, which is registered as needing the truth, does change with it (so the
    scrambled truth is really handed to whoever may have it)."""
    honest = _views(planner, None)
    assert len(honest) == 4
    assert _views(planner, SCRAMBLED) == honest
    assert _views(planner, GroundTruth(())) == honest
    if planner == "nbv":
        small = ControlConfig(shell_radii_m=(0.3,), elevations_deg=(0.0,), plane_z_m=())
        assert _views("control", SCRAMBLED, small) != _views("control", None, small)


def test_observer_sees_every_record_its_scan_and_the_estimator() -> None:
    """The observer is called once per view, after on_view, with the record, the scan of a
    reached view (None for a failed one) and the estimator holding the map after that scan."""
    calls: list[tuple[ViewRecord, ScanLike | None, int, int]] = []

    def observe(record: ViewRecord, scan: ScanLike | None, estimator: Estimator) -> None:
        calls.append((record, scan, estimator.voxel_map.n_occupied, estimator.n_scans))

    world = FakeWorld(APPLES, fail={1})
    episode = Episode(_scene(), ScriptedPlanner(POSITIONS[:3]), world=world)
    result = episode.run(observer=observe)
    assert [c[0] for c in calls] == list(result.views)
    assert [c[1] is not None for c in calls] == [v.reached for v in result.views]
    assert [c[2] for c in calls] == [v.n_occupied for v in result.views]
    assert [c[3] for c in calls] == [1, 2, 2, 3]
    reached_scan = calls[1][1]
    assert reached_scan is not None
    np.testing.assert_array_equal(reached_scan.sensor_origin_in_world, POSITIONS[0])


def test_planner_config_reaches_the_planner_only() -> None:
    """A RandomConfig of 1 move stops ``random`` after one move; a config of another planner's
    type is refused naming the planner."""
    world = FakeWorld(APPLES)
    config = EpisodeConfig(planner_config=RandomConfig(moves=1))
    result = Episode(_scene(), "random", config=config, world=world).run()
    assert (result.n_moves, result.stop_reason) == (1, "planner")
    with pytest.raises(ValueError, match="config of planner 'nbv' must be a NbvConfig"):
        Episode(_scene(), "nbv", config=config, world=FakeWorld(APPLES)).run()


def test_result_carries_the_worlds_truth_for_the_metrics() -> None:
    """The episode stores the world's ground truth (read for the metrics) in the result."""
    world = FakeWorld(APPLES)
    result = Episode(_scene(), ScriptedPlanner([]), world=world).run()
    assert len(result.ground_truth) == 2
    np.testing.assert_array_equal(result.ground_truth.apples[1].centroid, APPLES[1].center)
    assert scene_truth(_scene()).apples[0].volume_m3 == result.ground_truth.apples[0].volume_m3


def test_stage_list_names_every_stage_time_field() -> None:
    """`STAGES` (used by the experiment CSVs and the bench) is exactly StageTimes' fields."""
    import dataclasses

    from applenbv.records import STAGES, StageTimes

    assert [f.name for f in dataclasses.fields(StageTimes)] == [f"{s}_ms" for s in STAGES]
    assert list(StageTimes(ik_ms=2.0).to_json()) == [f"{s}_ms" for s in STAGES]


@dataclass(frozen=True)
class BareMove:
    """A move with only the fields of MoveLike (no obstacles_ms / contacts_ms)."""

    success: bool
    reason: str
    ik_ms: float
    motion_ms: float
    position_error_m: float
    angle_error_rad: float
    true_collisions: int = 0


@dataclass
class BareMoveWorld(FakeWorld):
    """FakeWorld whose moves report no obstacle or contact time."""

    def move_camera_to(
        self,
        position: np.ndarray,
        world_from_camera: np.ndarray,
        *,
        planning_world: PerceivedObstacles | None = None,
        planning_checks: int | None = None,
    ) -> BareMove:  # type: ignore[override]
        done = super().move_camera_to(
            position,
            world_from_camera,
            planning_world=planning_world,
            planning_checks=planning_checks,
        )
        return BareMove(done.success, done.reason, done.ik_ms, done.motion_ms, 0.0, 0.0)


def test_obstacle_and_contact_stages_hold_the_moves_times() -> None:
    """A move's ``obstacles`` stage is the episode's perceived_obstacles time plus the checker
    time the world reports, its ``contacts`` stage the contact check the world reports; the
    start scan has neither, and a world that reports neither gives contacts 0 and obstacles
    the episode's own part only."""
    world = FakeWorld(APPLES, reported_ms=(40.0, 5.0))
    result = Episode(_scene(), ScriptedPlanner(POSITIONS[:2]), world=world).run()
    start, *moves = result.views
    assert (start.times.obstacles_ms, start.times.contacts_ms) == (0.0, 0.0)
    for v in moves:
        assert v.times.contacts_ms == 5.0
        assert 40.0 < v.times.obstacles_ms < 40.0 + 1000.0
    bare = BareMoveWorld(APPLES)
    plain = Episode(_scene(), ScriptedPlanner(POSITIONS[:2]), world=bare).run()
    for v in plain.views[1:]:
        assert v.reached
        assert v.times.contacts_ms == 0.0
        assert 0.0 < v.times.obstacles_ms < 1000.0


def test_estimator_offers_what_it_perceived_as_obstacles() -> None:
    """After a scan, the perceived obstacles are the map's occupied voxels and the fitted
    spheres grown by the padding -- nothing of the true world."""
    world = FakeWorld(APPLES)
    estimator = Estimator(0.01, robot_base=(0.0, 0.0, 0.0))
    estimator.add_scan(world.perceive(world.render()))
    obstacles = estimator.perceived_obstacles(padding_m=0.02)
    np.testing.assert_array_equal(
        obstacles.voxel_centers_in_world, estimator.voxel_map.occupied_centers()
    )
    assert obstacles.voxel_size_m == 0.01
    assert len(obstacles.sphere_centers_in_world) == 2
    fitted = sorted(s.radius for s in estimator.spheres)
    np.testing.assert_allclose(sorted(obstacles.sphere_radii_m), np.array(fitted) + 0.02)
    with pytest.raises(ValueError, match="padding_m must be a non-negative number"):
        estimator.perceived_obstacles(padding_m=-0.01)
    with pytest.raises(ValueError, match="has no planner"):
        estimator.next_view(HOME_POSITION, HOME_ROTATION)


def test_every_point_enters_the_map_and_only_apple_voxels_are_fitted() -> None:
    """Apple points plus leaf points 10 cm in front (labelled other): the map holds both, the
    fitter sees exactly the apple voxels of an apple-only scan; labels of the wrong length are
    refused naming the argument, and nothing changes."""
    world = FakeWorld(APPLES)
    scan = world.perceive(world.render())
    leaves = scan.points_in_world + np.array([-0.1, 0.0, 0.0])
    points = np.vstack([scan.points_in_world, leaves])
    labels = np.concatenate(
        [np.ones(len(scan.points_in_world), np.uint8), np.zeros(len(leaves), np.uint8)]
    )
    labelled = Estimator(0.01)
    update = labelled.add_scan(FakeScan(points, scan.sensor_origin_in_world, scan.frame, labels))
    plain = Estimator(0.01)
    plain.add_scan(scan)
    assert (update.n_raw_points, update.n_apple_points) == (len(points), len(scan.points_in_world))
    assert labelled.voxel_map.n_occupied > plain.voxel_map.n_occupied
    np.testing.assert_array_equal(labelled.points, plain.points)
    assert len(labelled.spheres) == 2
    before = labelled.voxel_map.n_occupied
    with pytest.raises(ValueError, match=r"scan.labels must have one entry per point"):
        labelled.add_scan(FakeScan(points, scan.sensor_origin_in_world, scan.frame, labels[:-1]))
    assert (labelled.n_scans, labelled.voxel_map.n_occupied) == (1, before)


def test_moves_are_planned_against_what_was_perceived_and_true_contacts_are_counted() -> None:
    """Each move is planned against the estimator's obstacles at that moment (the map's
    occupied voxels and the padded fit), never the truth; a contact the world reports is kept
    in the view's record and the episode's total. planning_world="true" passes no obstacles."""
    world = FakeWorld(APPLES, collide_on={1})
    canopy: list[np.ndarray] = []

    def observe(record: ViewRecord, scan: object, estimator: Estimator) -> None:
        canopy.append(
            unknown_canopy_centers(estimator.voxel_map, MotionSafetyConfig().planning_margins_m[0])
        )

    result = Episode(_scene(), ScriptedPlanner(POSITIONS[:3]), world=world).run(observer=observe)
    assert len(world.planned_against) == 3
    first = world.planned_against[0]
    assert isinstance(first, PerceivedObstacles)
    # the occupied voxels, then the unseen canopy cells of the preferred margin (the default)
    n_occupied = result.views[0].n_occupied
    assert len(canopy[0]) > 0
    assert len(first.voxel_centers_in_world) == n_occupied + len(canopy[0])
    np.testing.assert_array_equal(first.voxel_centers_in_world[n_occupied:], canopy[0])
    assert first.voxel_size_m == pytest.approx(0.01 + 2 * MotionSafetyConfig().voxel_padding_m)
    assert len(first.sphere_centers_in_world) == 2
    unsafe = FakeWorld(APPLES)
    off = EpisodeConfig(
        planner_config=NbvConfig(safety=MotionSafetyConfig(unknown_is_obstacle=False))
    )
    Episode(_scene(), ScriptedPlanner(POSITIONS[:1]), config=off, world=unsafe).run()
    plain = unsafe.planned_against[0]
    assert isinstance(plain, PerceivedObstacles)
    assert len(plain.voxel_centers_in_world) == n_occupied
    assert plain.voxel_size_m == pytest.approx(0.01 + 2 * MotionSafetyConfig().voxel_padding_m)
    assert [v.true_collisions for v in result.views] == [0, 0, 1, 0]
    assert result.true_collisions == 1
    oracle = FakeWorld(APPLES)
    config = EpisodeConfig(planning_world="true")
    Episode(_scene(), ScriptedPlanner(POSITIONS[:2]), config=config, world=oracle).run()
    assert oracle.planned_against == [None, None]
    with pytest.raises(ValueError, match="planning_world must be 'perceived' or 'true'"):
        EpisodeConfig(planning_world="both")  # type: ignore[arg-type]


def test_exempt_ends_plan_once_more_in_the_larger_canopy_less_its_cells_at_the_paths_ends() -> None:
    """With ``ends_exempt_radius_m``, a move that finds no way in the preferred canopy is
    planned again in it less the cells near the camera's start and goal (those of the canopy
    margin stay), with the preferred budget, before the fallback; the record says so. Without
    the radius the attempts are the two margins as before."""
    safety = MotionSafetyConfig(
        canopy_margin_m=0.15,
        preferred_canopy_margin_m=0.3,
        ends_exempt_radius_m=0.2,
        planning_checks=900,
        preferred_planning_checks=300,
    )
    assert safety.planning_attempts == (
        PlanningAttempt(0.3),
        PlanningAttempt(0.3, 0.2),
        PlanningAttempt(0.15),
    )
    assert MotionSafetyConfig().planning_attempts == (PlanningAttempt(0.3), PlanningAttempt(0.15))
    single = MotionSafetyConfig(preferred_canopy_margin_m=None, ends_exempt_radius_m=0.2)
    assert single.planning_attempts == (PlanningAttempt(0.15),)
    config = EpisodeConfig(planner_config=NbvConfig(safety=safety))
    # request 0: move 1 in the whole larger canopy (fails), 1: with the ends exempt (reached);
    # 2: move 2 in the whole larger canopy (reached); 3, 4, 5: move 3 in all three (fail)
    world = FakeWorld(APPLES, fail_requests={0, 3, 4, 5})
    expected: list[np.ndarray] = []

    def observe(record: ViewRecord, scan: object, estimator: Estimator) -> None:
        if record.index == 0:
            ends = np.array([record.camera_position, POSITIONS[0]])
            expected.append(
                unknown_canopy_centers_with_exempt_ends(estimator.voxel_map, 0.15, 0.3, ends, 0.2)
            )
            expected.append(unknown_canopy_centers(estimator.voxel_map, 0.15))
            expected.append(unknown_canopy_centers(estimator.voxel_map, 0.3))

    planner = ScriptedPlanner(POSITIONS[:3])
    result = Episode(_scene(), planner, config=config, world=world).run(observer=observe)
    worlds = [(v.reached, v.planning_margin_m, v.planning_ends_exempt_m) for v in result.views]
    assert worlds == [(True, None, None), (True, 0.3, 0.2), (True, 0.3, None), (False, 0.15, None)]
    assert world.budgets == [300, 300, 300, 300, 300, 900]
    exempt, inner, outer = expected
    assert len(inner) < len(exempt) < len(outer)
    planned = world.planned_against[1]
    assert isinstance(planned, PerceivedObstacles)
    n_occupied = result.views[0].n_occupied
    np.testing.assert_array_equal(planned.voxel_centers_in_world[n_occupied:], exempt)
    assert result.views[1].to_json()["planning_ends_exempt_m"] == 0.2
    with pytest.raises(ValueError, match="ends_exempt_radius_m must be None or"):
        MotionSafetyConfig(ends_exempt_radius_m=-1.0)


def test_a_preferred_margin_plans_each_move_in_the_larger_canopy_first_then_falls_back() -> None:
    """With ``preferred_canopy_margin_m``, each move is first planned with the larger unseen
    canopy (more obstacle cells); only a move that finds no way there is planned again with
    ``canopy_margin_m``. The record says which margin the move was made with, and its IK and
    motion times add up every attempt; a view that fails in both is handed back. Each attempt
    gets its own budget of collision checks: the preferred margin's, then the canopy margin's."""
    safety = MotionSafetyConfig(
        canopy_margin_m=0.15,
        preferred_canopy_margin_m=0.3,
        planning_checks=900,
        preferred_planning_checks=300,
    )
    assert safety.planning_margins_m == (0.3, 0.15)
    config = EpisodeConfig(planner_config=NbvConfig(safety=safety))
    # request 0: move 1 in the larger canopy (fails), 1: move 1 again (reached), 2: move 2 in
    # the larger canopy (reached), 3 and 4: move 3 in both (both fail), 5: move 4 (reached)
    world = FakeWorld(APPLES, fail_requests={0, 3, 4})
    planner = ScriptedPlanner(POSITIONS[:4])
    result = Episode(_scene(), planner, config=config, world=world).run()
    margins = [(v.reached, v.planning_margin_m) for v in result.views]
    assert margins == [(True, None), (True, 0.15), (True, 0.3), (False, 0.15), (True, 0.3)]
    assert world.n_requests == 6
    assert world.budgets == [300, 900, 300, 300, 900, 300]
    larger, smaller = world.planned_against[0], world.planned_against[1]
    assert isinstance(larger, PerceivedObstacles)
    assert isinstance(smaller, PerceivedObstacles)
    assert len(larger.voxel_centers_in_world) > len(smaller.voxel_centers_in_world)
    # the obstacles change only with a scan: the attempts between two scans get the same
    # object per margin (request 5, the next view after move 3 failed in both margins, is
    # planned against request 3's), a scan gives new ones (request 2 after move 1's scan)
    against = world.planned_against
    assert against[5] is against[3]
    assert against[4] is not against[3]
    assert against[2] is not against[0]
    assert not larger.voxel_centers_in_world.flags.writeable
    assert (result.views[1].times.ik_ms, result.views[1].times.motion_ms) == (3.5, 3.0)
    assert len(planner.unreachable) == 1
    assert result.views[3].to_json()["planning_margin_m"] == 0.15
    # the default plans with 0.30 first; one margin only with no preferred margin, one equal
    # to the canopy margin, or no unseen canopy
    assert MotionSafetyConfig().planning_margins_m == (0.30, 0.15)
    assert MotionSafetyConfig(preferred_canopy_margin_m=None).planning_margins_m == (0.15,)
    assert MotionSafetyConfig(preferred_canopy_margin_m=0.15).planning_margins_m == (0.15,)
    # a canopy margin beyond the default preferred one plans once, with it
    assert MotionSafetyConfig(canopy_margin_m=0.4).planning_margins_m == (0.4,)
    off = MotionSafetyConfig(unknown_is_obstacle=False, preferred_canopy_margin_m=0.3)
    assert off.planning_margins_m == (None,)
    with pytest.raises(ValueError, match="preferred_canopy_margin_m must be None or"):
        MotionSafetyConfig(preferred_canopy_margin_m=-0.1)
    with pytest.raises(ValueError, match="preferred_canopy_margin_m"):
        MotionSafetyConfig(preferred_canopy_margin_m=float("nan"))
    # one margin: one budget, the canopy margin's; budgets are positive ints or None
    single = MotionSafetyConfig(preferred_canopy_margin_m=None, planning_checks=77)
    assert single.planning_checks_for(0.15) == 77
    for name in ("planning_checks", "preferred_planning_checks"):
        for bad in (0, -5, 2.5, True):
            with pytest.raises(ValueError, match=f"MotionSafetyConfig.{name} must be None or"):
                MotionSafetyConfig(**{name: bad})  # type: ignore[arg-type]


@pytest.mark.slow
def test_the_bin_fill_rule_lets_nbv_stop_on_its_own_on_the_seed_scene() -> None:
    """The seed's 100 points per bin never fill with 1 cm voxel means, so nbv runs until every
    front bin is visited; with min_bin_fill=0.5 (a bin is full at half the voxel means of a
    fully seen bin) the planner itself stops sooner, with every apple still found."""
    scene = _small(seed_scene())
    seed_rule = run_episode(scene, "nbv", seed=0, keep_images=False)
    fill = run_episode(
        scene, "nbv", seed=0, keep_images=False, planner_config=NbvConfig(min_bin_fill=0.5)
    )
    assert seed_rule.stop_reason == fill.stop_reason == "planner"
    assert fill.n_moves < seed_rule.n_moves
    assert evaluate_episode(fill).recall == 1.0
    with pytest.raises(ValueError, match="min_bin_fill"):
        NbvConfig(min_bin_fill=1.5)
