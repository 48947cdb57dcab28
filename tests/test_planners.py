"""Planners: the shared interface, the registry and the behaviour of each built-in planner."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from applenbv.metrics import fibonacci_directions
from applenbv.planners import (
    FRONT_BINS,
    AppleIdentities,
    ControlPlanner,
    Planner,
    PlannerConfig,
    PlannerContext,
    PlannerState,
    ViewRequest,
    make_planner,
    planner_names,
    register_planner,
)

START_POSITION = np.array([0.30, 0.0, 0.75])
# Camera looking along +x with image x = -y (world) and image y = -z (world): the home pose.
START_ROTATION = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
CENTERS = np.array([[0.80, -0.075, 0.615], [0.747, 0.111, 0.674]])
RADIUS = 0.0487


@dataclass(frozen=True)
class FakeSphere:
    """A fitted sphere as the planners see it."""

    center: np.ndarray
    radius: float
    inlier_indices: np.ndarray


def _context(seed: int = 0, **config: object) -> PlannerContext:
    return PlannerContext(
        robot_base=np.zeros(3),
        start_position=START_POSITION,
        start_world_from_camera=START_ROTATION,
        seed=seed,
        config=PlannerConfig(**config),  # type: ignore[arg-type]
        true_centers=CENTERS,
        true_radii=np.full(len(CENTERS), RADIUS),
    )


def _front_caps(n_per_apple: int = 300) -> tuple[np.ndarray, list[FakeSphere]]:
    """Points on the robot-facing half of each apple, and the spheres owning them."""
    dirs = fibonacci_directions(2 * n_per_apple)
    points, spheres, start = [], [], 0
    for c in CENTERS:
        toward = -c / np.linalg.norm(c)
        cap = c + RADIUS * dirs[dirs @ toward > 0.0]
        points.append(cap)
        spheres.append(FakeSphere(c, RADIUS, np.arange(start, start + len(cap))))
        start += len(cap)
    return np.vstack(points), spheres


def _state(points: np.ndarray, spheres: list[FakeSphere], n_moves: int = 0) -> PlannerState:
    return PlannerState(
        points=points,
        spheres=spheres,
        camera_position=START_POSITION,
        camera_world_from_camera=START_ROTATION,
        n_moves=n_moves,
    )


def _assert_rotation(r: np.ndarray) -> None:
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)


def _assert_looks_at(view: ViewRequest) -> None:
    axis = view.target - view.position
    np.testing.assert_allclose(view.world_from_camera[:, 2], axis / np.linalg.norm(axis), atol=1e-9)


def test_registry_lists_the_four_planners_and_rejects_unknown_names() -> None:
    """The built-ins are registered; an unknown name names the known ones; names are unique."""
    assert planner_names()[:4] == ["nbv", "random", "random-view", "control"]
    with pytest.raises(ValueError, match=r"unknown planner 'best'; known planners: nbv, random"):
        make_planner("best", _context())
    with pytest.raises(ValueError, match="must be new"):
        register_planner("nbv")(lambda ctx: make_planner("random", ctx))


def test_a_new_planner_slots_in_through_the_registry() -> None:
    """A planner registered by name is built by make_planner and satisfies the Protocol."""

    class StayPut:
        name = "stay-put-test"

        def __init__(self, context: PlannerContext) -> None:
            self.context = context

        def next_view(self, state: PlannerState) -> ViewRequest | None:
            return None

        def mark_unreachable(self, view: ViewRequest) -> None:
            del view

    register_planner("stay-put-test")(StayPut)
    planner = make_planner("stay-put-test", _context())
    assert isinstance(planner, Planner)
    assert planner.next_view(_state(np.zeros((0, 3)), [])) is None


def test_random_stays_in_the_start_plane_within_reach_without_rotation() -> None:
    """Every random view has x = start x, lies in the window and the reach, keeps the start
    orientation and looks along it; the planner stops after random_moves moves."""
    cfg = PlannerConfig()
    planner = make_planner("random", _context(seed=3))
    shoulder = np.array([0.0, 0.0, cfg.shoulder_height_m])
    positions = []
    for n_moves in range(cfg.random_moves):
        view = planner.next_view(_state(np.zeros((0, 3)), [], n_moves))
        assert view is not None
        assert view.position[0] == START_POSITION[0]
        assert cfg.random_y_range_m[0] <= view.position[1] <= cfg.random_y_range_m[1]
        assert max(cfg.random_z_range_m[0], cfg.min_z_m) <= view.position[2]
        assert view.position[2] <= cfg.random_z_range_m[1]
        assert np.linalg.norm(view.position - shoulder) <= cfg.reach_m
        np.testing.assert_array_equal(view.world_from_camera, START_ROTATION)
        _assert_looks_at(view)
        positions.append(view.position)
    assert planner.next_view(_state(np.zeros((0, 3)), [], cfg.random_moves)) is None
    assert len({tuple(p) for p in positions}) == len(positions)


def test_random_is_deterministic_for_a_seed_and_differs_between_seeds() -> None:
    """Same seed, same positions; another seed, other positions."""

    def draw(seed: int) -> list[tuple[float, ...]]:
        planner = make_planner("random", _context(seed=seed, random_moves=5))
        views = [planner.next_view(_state(np.zeros((0, 3)), [], i)) for i in range(5)]
        return [tuple(v.position) for v in views if v is not None]

    assert draw(7) == draw(7)
    assert draw(7) != draw(8)


def test_apple_identities_survive_reordering_and_new_apples() -> None:
    """A sphere keeps its identity when the fitter reorders spheres; a new one gets a new id."""
    ids = AppleIdentities()
    a = FakeSphere(CENTERS[0], RADIUS, np.arange(0))
    b = FakeSphere(CENTERS[1], RADIUS, np.arange(0))
    moved_a = FakeSphere(CENTERS[0] + 0.004, RADIUS, np.arange(0))
    c = FakeSphere(np.array([0.9, 0.3, 0.5]), RADIUS, np.arange(0))
    assert ids.assign([a, b]) == [0, 1]
    assert ids.assign([b, moved_a]) == [1, 0]
    assert ids.assign([c, a, b]) == [2, 0, 1]


def _run_bins(name: str, seed: int = 0) -> list[ViewRequest]:
    """Ask a bin planner for views until it stops (at most 40 calls)."""
    points, spheres = _front_caps()
    planner = make_planner(name, _context(seed=seed))
    views = []
    for i in range(40):
        view = planner.next_view(_state(points, spheres, i))
        if view is None:
            break
        views.append(view)
    return views


@pytest.mark.parametrize("name", ["nbv", "random-view", "nbv-gain"])
def test_bin_planners_never_repeat_a_bin_and_stop(name: str) -> None:
    """Each (apple, bin) comes at most once, only front bins, looking at the apple, then None."""
    views = _run_bins(name)
    assert views, "a half-seen apple has unfilled front bins"
    pairs = [(v.apple, v.bin) for v in views]
    assert len(set(pairs)) == len(pairs)
    assert all(v.bin in FRONT_BINS for v in views)
    cfg = PlannerConfig()
    shoulder = np.array([0.0, 0.0, cfg.shoulder_height_m])
    for v in views:
        _assert_rotation(v.world_from_camera)
        _assert_looks_at(v)
        assert v.position[2] >= cfg.min_z_m - 1e-9
        assert np.linalg.norm(v.position - shoulder) <= cfg.reach_m + 1e-9
        assert np.linalg.norm(v.target - CENTERS, axis=1).min() < 1e-9
    assert len(views) < 40


def test_random_view_is_seeded() -> None:
    """The same seed gives the same bin order; another seed another order."""
    order = [(v.apple, v.bin) for v in _run_bins("random-view", seed=1)]
    assert order == [(v.apple, v.bin) for v in _run_bins("random-view", seed=1)]
    assert order != [(v.apple, v.bin) for v in _run_bins("random-view", seed=2)]


@pytest.mark.parametrize("name", ["nbv", "random-view", "nbv-gain"])
def test_unreachable_bin_is_not_asked_again(name: str) -> None:
    """A view handed back through mark_unreachable never comes back."""
    points, spheres = _front_caps()
    planner = make_planner(name, _context())
    first = planner.next_view(_state(points, spheres))
    assert first is not None
    planner.mark_unreachable(first)
    seen = set()
    for i in range(40):
        view = planner.next_view(_state(points, spheres, i))
        if view is None:
            break
        seen.add((view.apple, view.bin))
    assert (first.apple, first.bin) not in seen


def test_random_view_skips_full_bins() -> None:
    """A fully observed apple (>= min points in every front bin) gives no view."""
    dirs = fibonacci_directions(20_000)
    points = CENTERS[0] + RADIUS * dirs
    sphere = FakeSphere(CENTERS[0], RADIUS, np.arange(len(points)))
    planner = make_planner("random-view", _context())
    assert planner.next_view(_state(points, [sphere])) is None


def test_control_covers_every_front_bin_and_the_shells_within_reach() -> None:
    """The control lists every front bin of every true apple, then shell views; all reachable,
    all looking at their target; it stops when the list is exhausted."""
    cfg = PlannerConfig()
    planner = make_planner("control", _context())
    assert isinstance(planner, ControlPlanner)
    views = []
    while (view := planner.next_view(_state(np.zeros((0, 3)), [], len(views)))) is not None:
        views.append(view)
    assert len(views) == planner.n_views
    bins = {(v.apple, v.bin) for v in views if v.bin is not None}
    assert bins == {(a, b) for a in range(len(CENTERS)) for b in FRONT_BINS}
    shells = [v for v in views if v.bin is None]
    assert len(shells) >= 20
    shoulder = np.array([0.0, 0.0, cfg.shoulder_height_m])
    for v in views:
        _assert_rotation(v.world_from_camera)
        _assert_looks_at(v)
        assert np.linalg.norm(v.position - shoulder) <= cfg.reach_m + 1e-9
        assert v.position[2] >= cfg.min_z_m - 1e-9
    np.testing.assert_allclose(shells[0].target, CENTERS.mean(axis=0))


def test_gain_planner_looks_where_the_surface_is_unobserved() -> None:
    """Only the upper half of an apple is observed: the gain planner's first view is a lower bin;
    with the whole surface observed it stops."""
    dirs = fibonacci_directions(400)
    upper = CENTERS[0] + RADIUS * dirs[dirs[:, 2] > 0.0]
    sphere = FakeSphere(CENTERS[0], RADIUS, np.arange(len(upper)))
    planner = make_planner("nbv-gain", _context())
    view = planner.next_view(_state(upper, [sphere]))
    assert view is not None
    assert view.bin in (8, 9, 14, 15)
    full = CENTERS[0] + RADIUS * dirs
    whole = FakeSphere(CENTERS[0], RADIUS, np.arange(len(full)))
    assert make_planner("nbv-gain", _context()).next_view(_state(full, [whole])) is None


def test_gain_counts_only_samples_not_hidden_by_another_apple() -> None:
    """A sample behind another fitted sphere does not count; the same sample in the open does."""
    from applenbv.planners import _Surface

    camera = ViewRequest(
        position=np.array([0.3, 0.0, 0.6]),
        world_from_camera=np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
        target=np.array([0.8, 0.0, 0.6]),
    )
    surface = _Surface(
        samples=np.array([[0.75, 0.0, 0.6], [0.75, 0.2, 0.6]]),
        normals=np.array([[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]),
        owner=np.array([0, 0]),
        centers=np.array([[0.8, 0.0, 0.6], [0.55, 0.0, 0.6]]),
        radii=np.array([0.05, 0.04]),
    )
    assert surface.visible_from(camera, _context()) == 1
