"""NbvPlanner through the Python API: duck-typed spheres, the planning loop, bad input."""

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from applenbv import FRONT_BINS, NbvError, NbvPlanner, View, bin_direction, bin_indices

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
        view = planner.next_view(points, spheres)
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
    first = planner.next_view(points, spheres)
    assert first is not None
    assert (first.apple, first.bin) == (0, 0)
    planner.mark_visited(0, 1)
    second = planner.next_view(points, spheres)
    assert second is not None
    assert second.bin == 6
    assert planner.visited == [(0, 0), (0, 1), (0, 6)]
    planner.reset()
    assert planner.n_apples == 0
    assert planner.visited == []
    assert planner.apple_centers.shape == (0, 3)
    assert planner.next_view(points, []) is None


def test_a_blocking_apple_is_skipped_not_visited() -> None:
    target = SEED_APPLES[0]
    probe = NbvPlanner(standoff_m=0.3, reach_m=10.0, min_z_m=-10.0)
    view = probe.next_view(np.zeros((0, 3)), [FakeSphere(target, SEED_RADIUS)])
    assert view is not None
    assert view.bin == 0
    surface = target + SEED_RADIUS * bin_direction(0, target, BASE)
    blocker = FakeSphere(view.position + 0.5 * (surface - view.position), 0.03)
    planner = NbvPlanner(standoff_m=0.3, reach_m=10.0, min_z_m=-10.0)
    got = planner.next_view(np.zeros((0, 3)), [FakeSphere(target, SEED_RADIUS), blocker])
    assert got is not None
    assert (got.apple, got.bin) != (0, 0)
    assert (0, 0) in planner.last_blocked
    assert (0, 0) not in planner.visited


def test_empty_input_gives_none() -> None:
    planner = NbvPlanner()
    assert planner.next_view([], []) is None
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
        planner.next_view(POINTS, spheres)  # type: ignore[arg-type]
    assert planner.n_apples == 0


def test_bad_apple_and_bin_ids_are_named() -> None:
    planner = NbvPlanner()
    planner.next_view(POINTS, [FakeSphere(SEED_APPLES[0], 0.05)])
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
        view = planner.next_view(points, spheres)
    except (ValueError, TypeError):
        assert planner.n_apples == 0
        return
    assert view is None or 0 <= view.apple < planner.n_apples
