"""NbvPlanner through the Python API: duck-typed spheres, the planning loop, bad input."""

import threading
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from applenbv import (
    FRONT_BINS,
    NbvError,
    NbvPlanner,
    View,
    VoxelMap,
    bin_direction,
    bin_indices,
    look_at,
)
from applenbv._core import STRATEGIES

BASE = np.zeros(3)
SEED_APPLES = np.array(
    [
        (0.800, -0.0749, 0.615),
        (0.747, 0.111, 0.674),
        (0.829, -0.200, 0.724),
        (0.832, 0.069, 0.516),
        (0.874, -0.192, 0.516),
    ]
)
SEED_RADIUS = 0.0487


@dataclass(frozen=True)
class FakeSphere:
    """Anything with .center, .radius and .inlier_indices is a sphere to the planner."""

    center: npt.NDArray[np.float64]
    radius: float
    inlier_indices: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))


def surface_points(center: np.ndarray, radius: float, b: int, n: int, seed: int) -> np.ndarray:
    """`n` points on the apple's surface inside bin `b` (jittered around its centre direction)."""
    rng = np.random.default_rng(seed)
    v = bin_direction(b, center, BASE)
    dirs = v + rng.normal(scale=0.08, size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pts = center + radius * dirs
    inside: np.ndarray = pts[bin_indices(pts, center, BASE) == b]
    return inside


class SyntheticMap:
    """A cloud that grows by the points a view of one bin would add."""

    def __init__(self) -> None:
        self.parts: list[list[np.ndarray]] = [[] for _ in SEED_APPLES]
        self.seed = 0

    def observe(self, apple: int, b: int, n: int) -> None:
        self.seed += 1
        self.parts[apple].append(surface_points(SEED_APPLES[apple], SEED_RADIUS, b, n, self.seed))

    def cloud(self) -> tuple[np.ndarray, list[FakeSphere]]:
        chunks: list[np.ndarray] = []
        spheres = []
        start = 0
        rng = np.random.default_rng(self.seed)
        for i, parts in enumerate(self.parts):
            pts = np.concatenate(parts) if parts else np.zeros((0, 3))
            chunks.append(pts)
            jitter = rng.normal(scale=0.001, size=3)  # refits move a little
            idx = np.arange(start, start + len(pts), dtype=np.int64)
            spheres.append(FakeSphere(SEED_APPLES[i] + jitter, SEED_RADIUS, idx))
            start += len(pts)
        return np.concatenate(chunks), spheres


def test_planning_loop_runs_until_every_front_bin_is_full_or_visited() -> None:
    world = SyntheticMap()
    for i in range(len(SEED_APPLES)):  # the first scan sees the front of every apple a little
        world.observe(i, 0, 60)
    planner = NbvPlanner(toward_in_world=BASE, standoff_m=0.25)
    seen: list[tuple[int, int]] = []
    unreachable = {(2, 15)}  # pretend the arm cannot reach one view
    for _ in range(100):
        points, spheres = world.cloud()
        view = planner.next_view(None, points, spheres)
        if view is None:
            break
        assert isinstance(view, View)
        key = (view.apple, view.bin)
        assert key not in seen, "a bin is never returned twice"
        assert view.bin in FRONT_BINS
        seen.append(key)
        if key in unreachable:
            continue  # already marked visited by the planner; nothing observed
        world.observe(view.apple, view.bin, 150)
    else:
        pytest.fail("the loop did not end")
    assert planner.n_apples == len(SEED_APPLES), "identities survive the jittered refits"
    np.testing.assert_allclose(planner.apple_centers, SEED_APPLES, atol=0.01)
    np.testing.assert_allclose(planner.apple_radii, SEED_RADIUS)
    visited = set(planner.visited)
    for a in range(len(SEED_APPLES)):
        counts = planner.bin_counts(a)
        for b in FRONT_BINS:
            assert (
                counts[b] >= planner.min_points_per_bin
                or (a, b) in visited
                or ((a, b) in planner.last_blocked)
            )
    assert planner.last_selection_ms >= 0.0


def test_mark_visited_removes_a_bin_and_reset_forgets() -> None:
    planner = NbvPlanner()
    spheres = [FakeSphere(SEED_APPLES[0], SEED_RADIUS)]
    points = np.zeros((0, 3))
    first = planner.next_view(None, points, spheres)
    assert first is not None
    assert (first.apple, first.bin) == (0, 0)
    planner.mark_visited(0, 1)
    second = planner.next_view(None, points, spheres)
    assert second is not None
    assert second.bin == 6
    assert planner.visited == [(0, 0), (0, 1), (0, 6)]
    planner.reset()
    assert planner.n_apples == 0
    assert planner.visited == []
    assert planner.apple_centers.shape == (0, 3)
    assert planner.next_view(None, points, []) is None


def test_a_blocking_apple_is_skipped_not_visited() -> None:
    target = SEED_APPLES[0]
    probe = NbvPlanner(standoff_m=0.3, reach_m=10.0, min_z_m=-10.0)
    view = probe.next_view(None, np.zeros((0, 3)), [FakeSphere(target, SEED_RADIUS)])
    assert view is not None
    assert view.bin == 0
    surface = target + SEED_RADIUS * bin_direction(0, target, BASE)
    blocker = FakeSphere(view.position + 0.5 * (surface - view.position), 0.03)
    planner = NbvPlanner(standoff_m=0.3, reach_m=10.0, min_z_m=-10.0)
    got = planner.next_view(None, np.zeros((0, 3)), [FakeSphere(target, SEED_RADIUS), blocker])
    assert got is not None
    assert (got.apple, got.bin) != (0, 0)
    assert (0, 0) in planner.last_blocked
    assert (0, 0) not in planner.visited


def test_empty_input_gives_none() -> None:
    planner = NbvPlanner()
    assert planner.next_view(None, [], []) is None
    assert planner.n_apples == 0
    assert planner.last_assignment.shape == (0,)


def test_constructor_is_keyword_only_and_checks_its_arguments() -> None:
    with pytest.raises(TypeError):
        NbvPlanner((0, 0, 0))  # type: ignore[call-arg]
    with pytest.raises(NbvError, match="reach_m"):
        NbvPlanner(reach_m=-1.0)
    with pytest.raises(NbvError, match="standoff_m"):
        NbvPlanner(standoff_m=0.0)
    with pytest.raises(NbvError, match="min_points_per_bin"):
        NbvPlanner(min_points_per_bin=-5)
    with pytest.raises(ValueError, match="toward_in_world must have shape"):
        NbvPlanner(toward_in_world=[0, 0])
    assert "n_apples=0" in repr(NbvPlanner())


POINTS = SEED_APPLES[0] + np.random.default_rng(0).normal(scale=0.03, size=(50, 3))


@pytest.mark.parametrize(
    ("spheres", "exc", "words"),
    [
        (
            [
                FakeSphere(SEED_APPLES[0], 0.05, np.arange(5)),
                FakeSphere(SEED_APPLES[1], 0.05, np.array([3, 50])),
            ],
            NbvError,
            r"spheres\[i\]\.inlier_indices \(i = 1\) contains 50",
        ),
        ([FakeSphere(SEED_APPLES[0], 0.05, np.array([-1]))], NbvError, "contains -1"),
        ([FakeSphere(SEED_APPLES[0], 0.05, np.array([0.5]))], NbvError, "integer row indices"),
        ([FakeSphere(SEED_APPLES[0], 0.0)], NbvError, r"spheres\[i\]\.radius \(i = 0\)"),
        ([FakeSphere(np.array([np.nan, 0, 0]), 0.05)], NbvError, r"spheres\[i\]\.center"),
        ([FakeSphere(np.zeros(2), 0.05)], ValueError, r"spheres\[0\]\.center must have shape"),
        ([object()], TypeError, r"spheres\[0\] must have \.center"),
        (5, TypeError, "spheres must be a sequence"),
        (
            [FakeSphere(np.array([0.0, 0.0, 0.5]), 0.05)],
            NbvError,
            "toward_in_world must not lie directly above or below",
        ),
    ],
)
def test_bad_spheres_are_named_and_change_nothing(
    spheres: object, exc: type[Exception], words: str
) -> None:
    planner = NbvPlanner()
    with pytest.raises(exc, match=words):
        planner.next_view(None, POINTS, spheres)  # type: ignore[arg-type]
    assert planner.n_apples == 0


def test_bad_apple_and_bin_ids_are_named() -> None:
    planner = NbvPlanner()
    planner.next_view(None, POINTS, [FakeSphere(SEED_APPLES[0], 0.05)])
    with pytest.raises(NbvError, match=r"apple must be a known apple id in 0\.\.1, got 3"):
        planner.mark_visited(3, 0)
    with pytest.raises(NbvError, match="bin must be a bin index"):
        planner.mark_visited(0, 16)
    with pytest.raises(NbvError, match="apple"):
        planner.bin_counts(-1)


@given(
    hnp.arrays(np.float64, st.tuples(st.integers(0, 20), st.integers(2, 4))),
    st.lists(
        st.tuples(
            hnp.arrays(np.float64, st.integers(2, 4)),
            st.floats(allow_nan=True, allow_infinity=True),
            hnp.arrays(np.int64, st.integers(0, 5), elements=st.integers(-3, 25)),
        ),
        max_size=3,
    ),
)
def test_hostile_input_raises_clean_errors(
    points: np.ndarray, raw: list[tuple[np.ndarray, float, np.ndarray]]
) -> None:
    """Any arrays: a View, None, or a ValueError/TypeError; never a crash or another error."""
    planner = NbvPlanner()
    spheres = [FakeSphere(c, r, i) for c, r, i in raw]
    try:
        view = planner.next_view(None, points, spheres)
    except (ValueError, TypeError):
        assert planner.n_apples == 0
        return
    assert view is None or 0 <= view.apple < planner.n_apples


# ---------------------------------------------------------------------------------------------
# Strategies, the gain model through the map, thread sharing, reliability.


def scanned_map(apples: np.ndarray = SEED_APPLES) -> tuple[VoxelMap, np.ndarray, list[FakeSphere]]:
    """A 1 cm map of the seed apples seen from the start pose (analytic 160 x 120 depth scan)."""
    origin = np.array([0.3, 0.0, 0.75])
    rotation = look_at(origin, origin + np.array([1.0, 0.0, 0.0]))
    w, h = 160, 120
    f = (w / 2) / np.tan(np.radians(62.4) / 2)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], axis=-1).reshape(-1, 3)
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)) @ rotation.T
    t = np.full(len(d), np.inf)
    for c in apples:
        oc = origin - c
        b = d @ oc
        disc = b * b - (oc @ oc - SEED_RADIUS**2)
        hit = -b - np.sqrt(np.maximum(disc, 0.0))
        t = np.where((disc > 0) & (hit > 0) & (hit < t), hit, t)
    points = origin + d[np.isfinite(t)] * t[np.isfinite(t), None]
    vmap = VoxelMap(0.01)
    vmap.insert_scan(points, origin, max_range_m=1.0)
    cloud = vmap.occupied_point_means()
    spheres = [FakeSphere(c, SEED_RADIUS) for c in apples]
    return vmap, cloud, spheres


def small_gain(**kwargs: object) -> NbvPlanner:
    settings: dict[str, object] = {"rays": (16, 12), "roi_views_per_apple": 6, "frontier_views": 6}
    settings.update(kwargs)
    return NbvPlanner("gain", **settings)  # type: ignore[arg-type]


def test_strategies_are_named_and_unknown_ones_rejected() -> None:
    assert STRATEGIES == ("bins", "random", "gain")
    for name in STRATEGIES:
        assert NbvPlanner(name).strategy == name
    assert NbvPlanner().strategy == "bins"
    with pytest.raises(NbvError, match="strategy must be one of"):
        NbvPlanner("nbv-gain")
    with pytest.raises(TypeError, match="strategy must be a str"):
        NbvPlanner(3)  # type: ignore[arg-type]


def test_gain_candidates_are_the_bin_views_by_default_and_the_other_families_only_add() -> None:
    """By default ``gain`` scores the bin views alone; turning the region-of-interest and
    frontier families on adds candidates after them and leaves every bin view and its gain as
    it was."""
    vmap, cloud, spheres = scanned_map()
    bins_only = NbvPlanner("gain", rays=(16, 12), seed=4)
    every = NbvPlanner("gain", rays=(16, 12), seed=4, roi_views_per_apple=32, frontier_views=24)
    assert bins_only.settings["roi_views_per_apple"] == 0
    assert bins_only.settings["frontier_views"] == 0
    assert bins_only.next_view(vmap, cloud, spheres) is not None
    assert every.next_view(vmap, cloud, spheres) is not None
    few, many = bins_only.last_candidates, every.last_candidates
    assert set(few.kinds) == {"bin"}
    assert set(many.kinds) == {"bin", "roi", "frontier"}
    is_bin = np.array([k == "bin" for k in many.kinds])
    assert len(few) == int(is_bin.sum()) > 0
    np.testing.assert_array_equal(few.positions, many.positions[is_bin])
    np.testing.assert_array_equal(few.gains, many.gains[is_bin])


def test_gain_reads_the_map_in_place_and_scores_every_candidate_kind() -> None:
    vmap, cloud, spheres = scanned_map()
    planner = small_gain(seed=4)
    view = planner.next_view(vmap, cloud, spheres)
    assert view is not None
    assert view.kind in ("bin", "roi", "frontier")
    assert view.gain is not None
    assert view.gain == view.score
    assert view.gain >= 2.0
    cands = planner.last_candidates
    assert set(cands.kinds) == {"bin", "roi", "frontier"}
    assert len(cands) == len(cands.kinds) == cands.positions.shape[0] == cands.gains.shape[0]
    assert cands.targets.shape == (len(cands), 3)
    assert view.gain == pytest.approx(float(np.max(cands.gains)), rel=0, abs=0)
    best = int(np.argmax(cands.gains))
    np.testing.assert_array_equal(cands.positions[best], view.position)
    is_bin = np.array(cands.kinds) == "bin"
    assert (cands.bins[is_bin] >= 0).all()
    assert (cands.bins[~is_bin] == -1).all()
    assert planner.last_gain_stages_ms is not None
    assert set(planner.last_gain_stages_ms) == {"grid_ms", "score_ms"}
    # gains_of scores the same poses the same way.
    again = planner.gains_of(vmap, spheres, cands.positions, cands.targets)
    np.testing.assert_allclose(again, cands.gains, rtol=1e-12)
    # Same seed, same calls: the same views, bit for bit.
    twin = small_gain(seed=4)
    twin_view = twin.next_view(vmap, cloud, spheres)
    assert twin_view is not None
    np.testing.assert_array_equal(twin_view.position, view.position)
    np.testing.assert_array_equal(twin.last_candidates.gains, cands.gains)


def test_gain_needs_a_map_and_rejects_other_objects() -> None:
    _, cloud, spheres = scanned_map()
    planner = small_gain()
    with pytest.raises(NbvError, match="voxel_map is required"):
        planner.next_view(None, cloud, spheres)
    with pytest.raises(TypeError, match=r"voxel_map must be an applenbv\.VoxelMap or None"):
        planner.next_view(cloud, cloud, spheres)  # type: ignore[arg-type]
    assert planner.n_apples == 0, "a rejected call changes nothing"


def test_gain_prefers_views_of_unseen_apple_surface_to_a_wall() -> None:
    """An apple fitted but half unseen: the best view looks at it, not at empty workspace."""
    vmap, cloud, spheres = scanned_map(SEED_APPLES[:1])
    planner = small_gain(rays=(32, 24))
    view = planner.next_view(vmap, cloud, spheres)
    assert view is not None
    axis = view.world_from_camera[:, 2]
    to_apple = SEED_APPLES[0] - view.position
    cos = float(axis @ to_apple / np.linalg.norm(to_apple))
    assert cos > np.cos(np.radians(25)), (
        f"the camera looks {np.degrees(np.arccos(cos)):.0f} deg away"
    )


def test_gain_stops_when_nothing_reaches_min_gain_and_mark_visited_takes_views() -> None:
    vmap, cloud, spheres = scanned_map()
    assert small_gain(min_gain=1e9).next_view(vmap, cloud, spheres) is None
    planner = small_gain()
    view = planner.next_view(vmap, cloud, spheres)
    assert view is not None
    np.testing.assert_array_equal(planner.visited_positions[-1], view.position)
    other = planner.last_candidates.views[0]
    planner.mark_visited(other)
    assert len(planner.visited_positions) == 2
    with pytest.raises(TypeError, match="takes no bin"):
        planner.mark_visited(other, 3)  # type: ignore[call-overload]
    with pytest.raises(TypeError, match="an apple id and a bin"):
        planner.mark_visited(0)  # type: ignore[call-overload]


def test_random_draws_eligible_bins_reproducibly() -> None:
    world = SyntheticMap()
    world.observe(0, 0, 150)
    points, spheres = world.cloud()

    def draws(seed: int) -> list[tuple[int, int]]:
        planner = NbvPlanner("random", seed=seed)
        out = []
        while (view := planner.next_view(None, points, spheres)) is not None:
            assert view.score is not None
            assert 0.0 < view.score <= 1.0
            out.append((view.apple, view.bin))
        return out

    first = draws(7)
    assert first == draws(7)
    assert len(first) == len(set(first)) == 5 * 8 - 1, "bin (0, 0) is full"
    assert (0, 0) not in first
    assert any(draws(s) != first for s in (8, 9, 10))


def test_one_planner_shared_by_threads_serialises_its_calls() -> None:
    vmap, cloud, spheres = scanned_map()
    shared = small_gain(seed=2)
    errors: list[BaseException] = []
    views: list[View | None] = []

    def work() -> None:
        try:
            for _ in range(3):
                views.append(shared.next_view(vmap, cloud, spheres))
                assert shared.n_apples == len(SEED_APPLES)
                _ = shared.last_candidates
        except BaseException as err:  # reported below
            errors.append(err)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert len(views) == 12
    assert all(v is not None for v in views)
    # Serialised: the same 12 views as one thread asking 12 times (in some interleaving, so
    # compare as sets of positions).
    alone = small_gain(seed=2)
    expected = [alone.next_view(vmap, cloud, spheres) for _ in range(12)]
    got = sorted(tuple(v.position) for v in views if v is not None)
    want = sorted(tuple(v.position) for v in expected if v is not None)
    assert got == want
    assert len(shared.visited_positions) == 12


def test_settings_are_recorded_by_keyword() -> None:
    planner = NbvPlanner(
        "gain", seed=5, rays=(8, 6), workspace_min_m=(0.1, -1, 0), workspace_max_m=(1.5, 1, 1.5)
    )
    s = planner.settings
    assert s["strategy"] == "gain"
    assert s["seed"] == 5
    assert s["rays"] == (8, 6)
    assert s["workspace_min_m"] == [0.1, -1.0, 0.0]
    assert s["unknown_transmission"] == 0.98


@pytest.mark.parametrize(
    ("kwargs", "exc", "words"),
    [
        (
            {"workspace_min_m": (1.0, 0.0, 0.0), "workspace_max_m": (0.5, 1.0, 1.0)},
            NbvError,
            "workspace_min_m must be <= workspace_max_m",
        ),
        ({"workspace_max_m": (np.nan, 1.0, 1.0)}, NbvError, "workspace_max_m must have finite"),
        ({"toward_in_world": (np.nan, 0.0, 0.0)}, NbvError, "toward_in_world must have finite"),
        ({"shoulder_in_world": (0.0, 0.0, np.inf)}, NbvError, "shoulder_in_world must have finite"),
        ({"standoff_m": 1e300}, NbvError, r"standoff_m must be a distance in \[0.01, 10\] m"),
        ({"standoff_m": 0.001}, NbvError, "standoff_m"),
        ({"reach_m": 1e300}, NbvError, "reach_m must be at most"),
        ({"unknown_transmission": 1.5}, NbvError, "unknown_transmission"),
        ({"rays": (0, 5)}, NbvError, "rays"),
        ({"rays": (4,)}, ValueError, "rays must be a pair"),
        ({"seed": -1}, NbvError, "seed must be an integer"),
        ({"seed": True}, TypeError, "seed must be an int, got bool"),
        ({"min_points_per_bin": 2.5}, TypeError, "min_points_per_bin must be an int"),
        ({"roi_radius_range_m": (0.5, 0.2)}, NbvError, "roi_radius_range_m"),
        ({"exploration_ray_stride": 0}, NbvError, "exploration_ray_stride"),
    ],
)
def test_bad_settings_are_named(
    kwargs: dict[str, object], exc: type[Exception], words: str
) -> None:
    with pytest.raises(exc, match=words):
        NbvPlanner("gain", **kwargs)  # type: ignore[arg-type]


def test_huge_and_boolean_ids_are_named() -> None:
    planner = NbvPlanner()
    planner.next_view(None, POINTS, [FakeSphere(SEED_APPLES[0], 0.05)])
    with pytest.raises(
        NbvError, match=r"bin must be a bin index in 0\.\.=15, got 1180591620717411303424"
    ):
        planner.mark_visited(0, 2**70)
    with pytest.raises(NbvError, match="apple must be a known apple id, got"):
        planner.mark_visited(2**70, 0)
    with pytest.raises(TypeError, match="bin must be an int, got bool"):
        planner.mark_visited(0, True)
    with pytest.raises(NbvError, match="apple must be a known apple id"):
        planner.bin_counts(2**80)
    planner.mark_visited(np.int64(0), np.int64(3))
    assert (0, 3) in planner.visited


def test_the_bin_fill_rule_is_checked_and_reported() -> None:
    """min_bin_fill must be in (0, 1]; it is a setting like any other; without a map the
    planner cannot measure a bin's fill and says so, changing nothing."""
    for bad in (0.0, -0.1, 1.01, float("nan")):
        with pytest.raises(NbvError, match="min_bin_fill"):
            NbvPlanner(min_bin_fill=bad)
    planner = NbvPlanner(min_bin_fill=0.5)
    assert planner.min_bin_fill == 0.5
    assert planner.settings["min_bin_fill"] == 0.5
    assert NbvPlanner().min_bin_fill is None
    sphere = FakeSphere(SEED_APPLES[0], SEED_RADIUS)
    with pytest.raises(NbvError, match="voxel_map is required by min_bin_fill"):
        planner.next_view(None, np.zeros((0, 3)), [sphere])
    assert planner.n_apples == 0
    assert planner.next_view(VoxelMap(0.01), np.zeros((0, 3)), [sphere]) is not None
