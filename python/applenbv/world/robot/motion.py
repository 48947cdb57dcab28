"""Collision-free joint-space motion: a checked straight line, else OMPL RRTConnect + shortcuts.

1. The straight joint path ``q_from -> q_to`` is checked at steps of at most ``max_step_rad``
   on every joint. If it is free, it is the answer (``planner="straight"``).
2. Otherwise OMPL's RRTConnect (the ``ompl`` package from PyPI, the planner library MoveIt uses)
   plans in the 6-D joint box given by the joint limits, with OMPL's motion checks at the same
   resolution, seeded for determinism. OMPL's ``PathSimplifier`` (reduce vertices, shortcuts)
   shortens the path.
3. Every returned path is interpolated to at most ``max_step_rad`` per joint between rows and
   re-checked at a quarter of that step; a path that fails the re-check is not returned (the
   planner retries with the next seed while its budget lasts).

The planning budget is wall time (``timeout_s``), and optionally a number of collision checks
(``max_checks``): with a check budget the search ends after the same work on any machine, so the
same seed gives the same answer whatever else the machine is doing (a wall deadline alone
makes a search that is cut short depend on the load).

With the Rust :class:`~applenbv.world.robot.collision.CollisionChecker` the path checks run in
the core (one call per path), and so do OMPL's motion checks (one call per motion, the states
and their order those of OMPL's own validator); any other
:class:`~applenbv.world.robot.collision.CheckerLike` (the PyBullet reference) is queried
configuration by configuration.

A path returned with a checker of perception
(:meth:`~applenbv.world.robot.collision.CollisionChecker.from_perception`) is taken to be executed:
the space the arm sweeps on it is remembered as empty
(:func:`~applenbv.world.robot.collision.swept_space`).

Failures are :class:`MotionResult` values with ``success=False`` and a reason, never exceptions.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from applenbv.world.robot.collision import CheckerLike, CollisionChecker
from applenbv.world.robot.kinematics import N_JOINTS, FloatArray, UR5e, check_joints

Planner = Literal["straight", "rrtconnect", "none"]

_SIMPLIFY_VERTICES = 20
"""Vertices the RRTConnect path is resampled to before OMPL shortcuts it."""
_RRT_RANGE_RAD = 1.0
"""RRTConnect's longest tree edge (Euclidean joint metric, rad); OMPL's default (a fifth of the
joint box diagonal, ~5.8 rad) makes long detours that shortcutting cannot fully undo."""


@dataclass(frozen=True)
class MotionResult:
    """Outcome of :func:`plan_motion`.

    Attributes
    ----------
    success : bool
        A collision-free path was found.
    path : ndarray, shape (K, 6)
        Joint waypoints (rad) from ``q_from`` to ``q_to``, at most ``max_step_rad`` apart on every
        joint; empty (0, 6) on failure.
    reason : str
        ``"ok"`` or why it failed (start/goal in collision with the contact, no path in time).
    planner : {"straight", "rrtconnect", "none"}
        Which stage produced the path (``"none"`` when failing before planning).
    n_checks : int
        Collision checks made by this call.
    motion_ms : float
        Wall time of the call (ms).
    """

    success: bool
    path: FloatArray
    reason: str
    planner: Planner
    n_checks: int
    motion_ms: float

    @property
    def path_length_rad(self) -> float:
        """Sum of the Euclidean joint-space lengths of the path segments (rad)."""
        if len(self.path) < 2:
            return 0.0
        return float(np.sum(np.linalg.norm(np.diff(self.path, axis=0), axis=1)))


def interpolate(path: FloatArray, max_step_rad: float) -> FloatArray:
    """Waypoints ``path`` (K, 6) densified so no joint moves more than ``max_step_rad`` per row."""
    rows = [path[:1]]
    for a, b in itertools.pairwise(path):
        n = max(1, math.ceil(float(np.max(np.abs(b - a))) / max_step_rad - 1e-12))
        t = np.arange(1, n + 1, dtype=np.float64)[:, None] / n
        rows.append(a + t * (b - a))
    return np.concatenate(rows, axis=0)


def first_colliding(checker: CheckerLike, path: FloatArray, max_step_rad: float) -> int | None:
    """Index of the first colliding row of ``interpolate(path, max_step_rad)``, or None."""
    if isinstance(checker, CollisionChecker):
        return checker.first_invalid_on_path(path, max_step_rad)
    dense = interpolate(path, max_step_rad)
    for i, q in enumerate(dense):
        if checker.in_collision(q):
            return i
    return None


def _straight_is_free(checker: CheckerLike, a: FloatArray, b: FloatArray, step: float) -> bool:
    """The straight path ``a -> b`` is free at ``step`` and at ``step / 4``."""
    fine = step / 4.0
    if isinstance(checker, CollisionChecker):
        return checker.path_is_valid(a, b, step) and checker.path_is_valid(a, b, fine)
    straight = np.stack([a, b])
    return (
        first_colliding(checker, straight, step) is None
        and first_colliding(checker, straight, fine) is None
    )


def check_budget(value: object, name: str) -> None:
    """Raise a ValueError naming ``name`` unless ``value`` is None or an int > 0 (a budget of
    collision checks; bools are refused)."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value <= 0):
        raise ValueError(f"{name} must be None or an int > 0, got {value!r}")


def _validate(
    robot: UR5e,
    checker: CheckerLike,
    q_from: ArrayLike,
    q_to: ArrayLike,
    steps: tuple[float, float],
) -> tuple[FloatArray, FloatArray]:
    if not isinstance(robot, UR5e):
        raise TypeError(f"robot must be a UR5e, got {type(robot).__name__}")
    if not isinstance(checker, CheckerLike):
        raise TypeError(f"checker must be a CollisionChecker, got {type(checker).__name__}")
    if checker.robot is not robot:
        raise ValueError("checker must be built for the same robot (checker.robot is not robot)")
    a = check_joints(q_from, "q_from")
    b = check_joints(q_to, "q_to")
    for name, value in zip(("max_step_rad", "timeout_s"), steps, strict=True):
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return a, b


def plan_motion(
    robot: UR5e,
    checker: CheckerLike,
    q_from: ArrayLike,
    q_to: ArrayLike,
    *,
    seed: int = 0,
    max_step_rad: float = math.radians(1.0),
    timeout_s: float = 5.0,
    max_checks: int | None = None,
    simplify: bool = True,
) -> MotionResult:
    """A collision-free joint path from ``q_from`` to ``q_to``.

    Parameters
    ----------
    robot : UR5e
        The robot; joint limits bound the planning space.
    checker : CheckerLike
        Decides which configurations are free (normally a
        :class:`~applenbv.world.robot.collision.CollisionChecker`).
    q_from, q_to : array_like, shape (6,)
        Start and goal joints (rad), within the joint limits.
    seed : int, keyword-only
        Seed of OMPL's random sampling (same seed, same path).
    max_step_rad : float
        Largest joint change (rad) between collision checks and between output rows; default 1°.
    timeout_s : float
        Planning time budget (s) for RRTConnect; default 5.
    max_checks : int or None, keyword-only
        Budget of collision checks for the whole call (the straight path's, RRTConnect's and
        the re-checks, counted by ``checker.n_checks``): RRTConnect stops once it is spent. The
        search then does the same work on any machine (deterministic for a seed) as long as
        ``timeout_s`` is not reached first. None (default): the wall-time budget only.
    simplify : bool
        Shortcut the RRTConnect path with OMPL's PathSimplifier (default True).

    Returns
    -------
    MotionResult
        Never raises for infeasible problems; see :class:`MotionResult`.

    Raises
    ------
    ValueError, TypeError
        Malformed arguments (wrong shapes, non-finite values, wrong types).
    """
    t0 = time.perf_counter()
    a, b = _validate(robot, checker, q_from, q_to, (max_step_rad, timeout_s))
    check_budget(max_checks, "max_checks")
    checks0 = checker.n_checks
    budget = _Budget(checker, t0 + timeout_s, None if max_checks is None else checks0 + max_checks)

    def fail(reason: str, planner: Planner = "none") -> MotionResult:
        empty = np.empty((0, N_JOINTS), dtype=np.float64)
        return MotionResult(False, empty, reason, planner, checker.n_checks - checks0, _ms(t0))

    def done(path: FloatArray, planner: Planner) -> MotionResult:
        result = MotionResult(True, path, "ok", planner, checker.n_checks - checks0, _ms(t0))
        if isinstance(checker, CollisionChecker):
            checker.record_path(path)  # a perceived checker remembers the space it swept
        return result

    limits = robot.joint_limits_rad
    for name, q in (("q_from", a), ("q_to", b)):
        if np.any(q < limits[:, 0]) or np.any(q > limits[:, 1]):
            return fail(f"{name} outside the joint limits: {np.round(q, 4).tolist()}")
    for name, q in (("start", a), ("goal", b)):
        contact = checker.first_contact(q)
        if contact is not None:
            return fail(f"{name} in collision: {contact.describe()}")
    with checker.holding_joints():
        if _straight_is_free(checker, a, b, max_step_rad):
            return done(interpolate(np.stack([a, b]), max_step_rad), "straight")
        return _plan(robot, checker, (a, b), seed, (max_step_rad, budget), simplify, fail, done)


@dataclass(frozen=True)
class _Budget:
    """What a plan may spend: wall time until ``deadline`` (``time.perf_counter``), and
    checks until the checker's count reaches ``last_check`` (None: no check budget)."""

    checker: CheckerLike
    deadline: float
    last_check: int | None

    def spent(self) -> bool:
        """The time or the checks are used up."""
        if self.last_check is not None and self.checker.n_checks >= self.last_check:
            return True
        return time.perf_counter() >= self.deadline

    def describe(self) -> str:
        """What ran out, for a failure's reason."""
        if self.last_check is not None and self.checker.n_checks >= self.last_check:
            return "within its check budget"
        return "in time"


def _plan(
    robot: UR5e,
    checker: CheckerLike,
    ends: tuple[FloatArray, FloatArray],
    seed: int,
    step_budget: tuple[float, _Budget],
    simplify: bool,
    fail: Callable[[str, Planner], MotionResult],
    done: Callable[[FloatArray, Planner], MotionResult],
) -> MotionResult:
    """RRTConnect attempts with seeds ``seed, seed + 1, ...`` until one verifies or the budget
    is spent."""
    (a, b), (max_step_rad, budget) = ends, step_budget
    verify_step = max_step_rad / 4.0
    attempt = 0
    while not budget.spent():
        try:
            path = _rrtconnect(robot, checker, a, b, seed + attempt, max_step_rad, budget, simplify)
        except (ImportError, RuntimeError) as err:  # OMPL missing, or a C++ exception from it
            return fail(f"planner error: {type(err).__name__}: {err}", "rrtconnect")
        attempt += 1
        if path is None:
            break
        if first_colliding(checker, path, verify_step) is None:
            return done(interpolate(path, max_step_rad), "rrtconnect")
    return fail(
        f"no collision-free path found {budget.describe()} (RRTConnect, {attempt} attempt(s))",
        "rrtconnect",
    )


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


def _rrtconnect(
    robot: UR5e,
    checker: CheckerLike,
    q_from: FloatArray,
    q_to: FloatArray,
    seed: int,
    max_step_rad: float,
    budget: _Budget,
    simplify: bool,
) -> FloatArray | None:
    """One seeded RRTConnect run (+ simplification); None when it finds no exact path."""
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    # OMPL seeds every RNG it creates from one generator; re-seeding it before building the
    # planner makes this run reproducible. OMPL ignores seed 0, hence the offset.
    ou.RNG.setSeed(int(seed) % (2**31 - 2) + 1)
    limits = robot.joint_limits_rad
    space = ob.RealVectorStateSpace(N_JOINTS)
    bounds = ob.RealVectorBounds(N_JOINTS)
    for j in range(N_JOINTS):
        bounds.setLow(j, float(limits[j, 0]))
        bounds.setHigh(j, float(limits[j, 1]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(_validity(checker))
    si = setup.getSpaceInformation()
    _install_motion_validator(ob, si, space, checker)
    # OMPL's resolution is a fraction of the space's extent, measured in the Euclidean joint
    # metric; an L2 step <= max_step_rad bounds every joint's step by max_step_rad.
    si.setStateValidityCheckingResolution(max_step_rad / space.getMaximumExtent())
    setup.setStartAndGoalStates(_state(space, q_from), _state(space, q_to))
    planner = og.RRTConnect(si)
    planner.setRange(_RRT_RANGE_RAD)
    setup.setPlanner(planner)
    if budget.spent():
        return None
    # RRTConnect asks the condition once per iteration: the budget ends the search
    if not bool(setup.solve(ob.PlannerTerminationCondition(budget.spent))):
        return None
    if not setup.haveExactSolutionPath():
        return None
    geo = setup.getSolutionPath()
    if simplify:
        # Shortcutting needs intermediate vertices to work with; RRTConnect's long edges give few.
        geo.interpolate(max(geo.getStateCount(), _SIMPLIFY_VERTICES))
        # simplifyMax does a fixed amount of work (unlike the timed simplifySolution): same
        # seed, same path.
        og.PathSimplifier(si).simplifyMax(geo)
    path = np.array(
        [[geo.getState(i)[j] for j in range(N_JOINTS)] for i in range(geo.getStateCount())],
        dtype=np.float64,
    )
    path[0], path[-1] = q_from, q_to
    return path


def _state(space: Any, q: FloatArray) -> Any:
    state = space.allocState()
    for j in range(N_JOINTS):
        state[j] = float(q[j])
    return state


def _install_motion_validator(ob: Any, si: Any, space: Any, checker: CheckerLike) -> None:
    """With the core checker, OMPL checks each motion in one call to the core
    (:func:`_core_motion_validator`); other checkers keep OMPL's default validator."""
    if isinstance(checker, CollisionChecker):
        si.setMotionValidator(_core_motion_validator(ob)(si, checker, space))


_MOTION_VALIDATOR: Any = None


def _core_motion_validator(ob: Any) -> Any:
    """The class of OMPL motion validators that check a whole motion in one core call.

    OMPL's default (``DiscreteMotionValidator``) asks the state-validity checker, one Python
    call per state, for the goal state and then the states between in bisection order;
    :meth:`~applenbv._core.ArmCollisionChecker.motion_is_valid` checks the same states in the
    same order and counts them the same way, so the search and its check budget are unchanged.
    Built on first use (``ompl`` is imported lazily).
    """
    global _MOTION_VALIDATOR
    if _MOTION_VALIDATOR is None:

        class CoreMotionValidator(ob.MotionValidator):  # type: ignore[misc]
            def __init__(self, si: Any, checker: CollisionChecker, space: Any) -> None:
                super().__init__(si)
                # no reference to ``si`` here: it owns this validator (a cycle OMPL's
                # bindings cannot collect)
                self._motion_is_valid = checker.core.motion_is_valid
                self._segments = space.validSegmentCount

            def checkMotion(self, s1: Any, s2: Any, *last_valid: Any) -> bool:  # noqa: N802
                if last_valid:
                    # RRTConnect and PathSimplifier call only the two-state form
                    raise NotImplementedError("checkMotion(s1, s2, lastValid) is not supported")
                start = [s1[0], s1[1], s1[2], s1[3], s1[4], s1[5]]
                goal = [s2[0], s2[1], s2[2], s2[3], s2[4], s2[5]]
                return bool(self._motion_is_valid(start, goal, self._segments(s1, s2)))

        _MOTION_VALIDATOR = CoreMotionValidator
    return _MOTION_VALIDATOR


def _validity(checker: CheckerLike) -> Callable[[Any], bool]:
    if isinstance(checker, CollisionChecker):
        is_valid = checker.core.is_valid

        # the UR5e's six joints (N_JOINTS) read one by one: a loop over them costs this call,
        # which OMPL makes for every state it checks, more than half again as much

        def valid_core(state: Any) -> bool:
            return is_valid([state[0], state[1], state[2], state[3], state[4], state[5]])

        return valid_core

    def valid(state: Any) -> bool:
        q = np.array([state[j] for j in range(N_JOINTS)], dtype=np.float64)
        return not checker.in_collision(q)

    return valid
