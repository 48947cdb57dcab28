"""The planner interface, the per-planner configurations and the registry by name.

A planner is asked, after every scan, for the next camera pose (:class:`ViewRequest`) given the
current state of the estimate (:class:`PlannerState`), and answers ``None`` when it is done. A
view the robot cannot reach is handed back through :meth:`Planner.mark_unreachable` and the
planner is asked again.

Each planner has its own frozen configuration type (a subclass of :class:`PlannerConfig`),
registered with it: ``register_planner("nbv", config=NbvConfig)``. :func:`make_planner` builds a
planner from a :class:`PlannerContext` (robot, start pose, camera, seed) and a config of that
type (the type's defaults when none is given).

No ground truth
    :class:`PlannerContext` carries no ground truth. A planner registered with
    ``needs_ground_truth=True`` (only the ``control``, the exhaustive reference) is given the
    scene's :class:`~applenbv.truth.GroundTruth` in :attr:`PlannerContext.ground_truth`; every
    other planner gets ``None`` there, whatever the caller passes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from applenbv._core import (
    DEFAULT_MIN_Z_M,
    DEFAULT_REACH_M,
    UR5E_SHOULDER_HEIGHT_M,
    View,
    VoxelMap,
    view_for_bin,
)
from applenbv.geometry import FloatArray
from applenbv.protocols import SphereLike
from applenbv.truth import GroundTruth

__all__ = [
    "MotionSafetyConfig",
    "Planner",
    "PlannerConfig",
    "PlannerContext",
    "PlannerState",
    "PlanningAttempt",
    "ReachConfig",
    "ViewRequest",
    "bin_view",
    "make_planner",
    "motion_safety_of",
    "planner_config_type",
    "planner_names",
    "planner_needs_ground_truth",
    "register_planner",
    "request_from_view",
]


@dataclass(frozen=True)
class ReachConfig:
    """Where the camera can be: the UR5e reach model every planner clamps its views to.

    The defaults are the core's (:data:`applenbv.UR5E_SHOULDER_HEIGHT_M`,
    :data:`applenbv.DEFAULT_REACH_M`, :data:`applenbv.DEFAULT_MIN_Z_M`): one home for the model.

    Attributes
    ----------
    shoulder_height_m : float
        Height of the shoulder joint above the robot base (m), default 0.1625 (UR5e d1).
    reach_m : float
        Largest camera distance from the shoulder (m), default 0.80 (0.85 m less a margin).
    min_z_m : float
        Lowest camera height in world (m), default 0.2.
    """

    shoulder_height_m: float = UR5E_SHOULDER_HEIGHT_M
    reach_m: float = DEFAULT_REACH_M
    min_z_m: float = DEFAULT_MIN_Z_M

    def __post_init__(self) -> None:
        """Check the values."""
        for name in ("shoulder_height_m", "reach_m", "min_z_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not math.isfinite(value):
                raise ValueError(f"ReachConfig.{name} must be a finite number, got {value!r}")
        if not self.reach_m > 0.0:
            raise ValueError(f"ReachConfig.reach_m must be positive, got {self.reach_m}")

    def shoulder_in_world(self, robot_base: FloatArray) -> FloatArray:
        """``(3,)`` shoulder position: the base raised by :attr:`shoulder_height_m` (m)."""
        base = np.asarray(robot_base, dtype=np.float64).reshape(3)
        shoulder: FloatArray = base + np.array([0.0, 0.0, self.shoulder_height_m])
        return shoulder

    def reachable(self, position: FloatArray, robot_base: FloatArray) -> bool:
        """Whether ``position`` is within reach of the shoulder and not below the floor."""
        p = np.asarray(position, dtype=np.float64)
        near = float(np.linalg.norm(p - self.shoulder_in_world(robot_base))) <= self.reach_m
        return near and float(p[2]) >= self.min_z_m


@dataclass(frozen=True)
class PlanningAttempt:
    """One planning world of a move (:attr:`MotionSafetyConfig.planning_attempts`).

    Attributes
    ----------
    margin_m : float or None
        The unseen-canopy margin (m) of the world; None: no unseen canopy.
    ends_exempt_m : float or None
        When set, the canopy cells within this distance (m) of the camera's start and goal
        positions are left out, except those within :attr:`MotionSafetyConfig.canopy_margin_m`.
    """

    margin_m: float | None
    ends_exempt_m: float | None = None


@dataclass(frozen=True)
class MotionSafetyConfig:
    """What the arm treats as an obstacle when it plans a move to a planner's view.

    The arm plans against what the robot perceived (the map's occupied voxels of any class, the
    fitted spheres padded, the ground, itself). A depth camera sees only the front of a tree, so
    most of the canopy is *never observed* and would count as free: the moves then cut through
    unseen branches (on ``suite:orchard/0-3`` every true contact was with a branch, along the
    path rather than at the goal, and the touched branch was unknown in the map: no occupied
    voxel within 2 cm of it, 95-100 % of its cells never observed, up to 0.14 m from the nearest
    occupied voxel). With :attr:`unknown_is_obstacle`, the **unseen canopy** (the never-observed
    cells within :attr:`canopy_margin_m` of an occupied voxel, see
    :mod:`applenbv.planners.safety`) is an obstacle too, so a move keeps to observed-free space
    near the tree, and a view whose camera or wrist would stand in unseen canopy is not offered
    by the core planners (:class:`applenbv.planners.core.CoreStrategyPlanner`) and is refused by
    IK if offered. Space the arm itself has swept on its executed moves counts as empty
    (:func:`applenbv.world.robot.collision.swept_space`): whatever stood there let the arm
    through, and the arm can back out the way it came.

    Attributes
    ----------
    unknown_is_obstacle : bool
        Treat the unseen canopy as an obstacle, default True (False: the previous rule,
        never-observed space is free).
    canopy_margin_m : float
        Distance (m) from an occupied voxel's centre within which a never-observed cell is
        unseen canopy, default 0.15 (the farthest touched branch of the diagnosis was 0.14 m
        from the nearest occupied voxel; a box of the whole canopy, or 0.25 m, refused most of
        ``nbv``'s views).
    voxel_padding_m : float
        Growth (m) of every obstacle voxel (occupied or unseen canopy) on each side in the
        arm's collision world, default 0.01: a move keeps a centimetre from what the map holds
        (contacts were found with the arm 1-27 mm from the nearest perceived obstacle).
    preferred_canopy_margin_m : float or None
        A larger margin (m) each move is planned with first (one not larger than
        :attr:`canopy_margin_m` changes nothing): the
        move is planned (IK and path) with the unseen canopy of this margin as obstacle, and
        only when that finds no way is it planned again with :attr:`canopy_margin_m`. The views
        offered do not change (the core planners keep to :attr:`canopy_margin_m`); a move keeps
        farther from the never-observed space around the tree whenever it can. Default 0.30:
        the true contacts left with the single margin of 0.15 m were with branches never
        observed, 0.20-0.32 m from the nearest occupied voxel (``suite:orchard`` scenes 1 and
        19-23, ``nbv``, 6 moves; a diagnosis of 2026-12-24). None: one plan with
        :attr:`canopy_margin_m` (the rule before). Ignored unless :attr:`unknown_is_obstacle`.
    planning_checks : int or None
        Budget of collision checks of a move's path search (RRTConnect and its re-checks,
        :func:`~applenbv.world.robot.motion.plan_motion`'s ``max_checks``) planned with
        :attr:`canopy_margin_m`, default 400 000 (chosen so that a failing search ends about
        where the former 5 s limit ended it on this project's 2-core machine: a one-off
        measurement, in issue 11's note of 2026-12-24, that no command in the repository
        repeats). A search then ends after the same work on any machine: the episode's moves
        do not depend on the machine's load (a wall-time limit alone made them). None: 5 s of
        wall time, the rule before.
    preferred_planning_checks : int or None
        The same budget for the attempt with :attr:`preferred_canopy_margin_m`, default
        100 000, a quarter: that world often holds no way at all, and a search that cannot
        succeed should not cost what one that can (the same one-off measurement: most
        successful searches took far fewer checks). None: 5 s of wall time.
    ends_exempt_radius_m : float or None
        With a radius (m, >= 0) and a preferred margin, a move that finds no way in the
        preferred canopy is planned once more before the fallback: in the preferred canopy
        less its cells within this radius of the camera's start and goal positions (where only
        the cells of :attr:`canopy_margin_m` count), with the preferred budget. The arm then
        keeps the preferred margin along the path and comes nearer the tree only around the
        views it leaves and reaches (the true contacts left were mid-path: ``nbv-gain``'s on
        ``suite:orchard`` at 10-89 % of their paths, 0.17-0.30 m from the nearest occupied
        voxel, all on fallback moves). Default None: no such attempt.
    """

    unknown_is_obstacle: bool = True
    canopy_margin_m: float = 0.15
    voxel_padding_m: float = 0.01
    preferred_canopy_margin_m: float | None = 0.30
    planning_checks: int | None = 400_000
    preferred_planning_checks: int | None = 100_000
    ends_exempt_radius_m: float | None = None

    def __post_init__(self) -> None:
        """Check the values."""
        if not isinstance(self.unknown_is_obstacle, bool):
            raise ValueError(
                "MotionSafetyConfig.unknown_is_obstacle must be a bool, got "
                f"{self.unknown_is_obstacle!r}"
            )
        for name in ("canopy_margin_m", "voxel_padding_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not math.isfinite(value) or value < 0.0:
                raise ValueError(
                    f"MotionSafetyConfig.{name} must be a finite distance >= 0 (m), got {value!r}"
                )
        for name in ("preferred_canopy_margin_m", "ends_exempt_radius_m"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool) or not math.isfinite(value) or value < 0.0
            ):
                raise ValueError(
                    f"MotionSafetyConfig.{name} must be None or a finite distance >= 0 (m), "
                    f"got {value!r}"
                )
        for name in ("planning_checks", "preferred_planning_checks"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int) or value <= 0
            ):
                raise ValueError(
                    f"MotionSafetyConfig.{name} must be None or an int > 0 (collision checks), "
                    f"got {value!r}"
                )

    @property
    def unknown_margin_m(self) -> float | None:
        """The canopy margin when unknown cells are obstacles, else None (for
        :meth:`applenbv.pipeline.Estimator.perceived_obstacles`)."""
        return self.canopy_margin_m if self.unknown_is_obstacle else None

    @property
    def planning_margins_m(self) -> tuple[float | None, ...]:
        """The canopy margins a move is planned with, in order, until one finds a way:
        ``(preferred_canopy_margin_m, canopy_margin_m)``, or :attr:`unknown_margin_m` alone
        (also when the preferred margin is not larger than the canopy margin)."""
        preferred = self.preferred_canopy_margin_m
        if not self.unknown_is_obstacle or preferred is None or preferred <= self.canopy_margin_m:
            return (self.unknown_margin_m,)
        return (preferred, self.canopy_margin_m)

    @property
    def planning_attempts(self) -> tuple[PlanningAttempt, ...]:
        """The planning worlds a move is planned in, in order, until one finds a way: one per
        margin of :attr:`planning_margins_m`, with the preferred margin tried a second time
        with the path's ends exempt (:attr:`ends_exempt_radius_m`) before the fallback when
        a radius is set."""
        margins = self.planning_margins_m
        attempts = [PlanningAttempt(m) for m in margins]
        if len(margins) > 1 and self.ends_exempt_radius_m is not None:
            attempts.insert(1, PlanningAttempt(margins[0], self.ends_exempt_radius_m))
        return tuple(attempts)

    def planning_checks_for(self, margin_m: float | None) -> int | None:
        """The check budget of the attempt planned with canopy margin ``margin_m`` (one of
        :attr:`planning_margins_m`): :attr:`preferred_planning_checks` for the preferred margin
        when it is tried before another, else :attr:`planning_checks`."""
        margins = self.planning_margins_m
        if len(margins) > 1 and margin_m == margins[0]:
            return self.preferred_planning_checks
        return self.planning_checks


def motion_safety_of(config: object) -> MotionSafetyConfig:
    """The :class:`MotionSafetyConfig` of a planner config (its ``safety`` field), or the
    defaults for a config without one (or ``None``)."""
    safety = getattr(config, "safety", None)
    return safety if isinstance(safety, MotionSafetyConfig) else MotionSafetyConfig()


@dataclass(frozen=True)
class PlannerConfig:
    """Base class of the per-planner configurations (frozen dataclasses, documented defaults)."""


@dataclass(frozen=True, eq=False)
class PlannerContext:
    """What a planner is built from: the robot, the start pose, the camera and the seed.

    Attributes
    ----------
    robot_base : numpy.ndarray
        ``(3,)`` robot base in world (m); bins face it.
    start_position : numpy.ndarray
        ``(3,)`` camera position of the start pose (m).
    start_world_from_camera : numpy.ndarray
        ``(3, 3)`` camera orientation of the start pose.
    seed : int
        Seed of every random choice (default 0).
    hfov_rad : float
        Horizontal field of view of the camera (rad), default 62.4 deg.
    image_aspect : float
        Image height / width, default 0.75.
    far_m : float
        Camera range (m), default 1.0.
    voxel_size_m : float
        Voxel size of the map (m), default 0.01.
    ground_truth : GroundTruth or None
        The scene's truth, set by :func:`make_planner` only for a planner registered with
        ``needs_ground_truth=True``; ``None`` for every other planner.
    """

    robot_base: FloatArray
    start_position: FloatArray
    start_world_from_camera: FloatArray
    seed: int = 0
    hfov_rad: float = math.radians(62.4)
    image_aspect: float = 0.75
    far_m: float = 1.0
    voxel_size_m: float = 0.01
    ground_truth: GroundTruth | None = None


@dataclass(frozen=True, eq=False)
class PlannerState:
    """The state of the estimate handed to :meth:`Planner.next_view`.

    Attributes
    ----------
    points : numpy.ndarray
        ``(N, 3)`` the fitter's input: point means of the map's (apple) occupied voxels (m).
    spheres : sequence of SphereLike
        The spheres fitted to ``points`` (inlier indices into ``points``).
    camera_position : numpy.ndarray
        ``(3,)`` current camera position (m).
    camera_world_from_camera : numpy.ndarray
        ``(3, 3)`` current camera orientation.
    n_moves : int
        Moves made so far (reached views after the start scan).
    voxel_map : VoxelMap or None
        The map itself (read in place by planners that ray-cast through it; a planner must not
        change it), ``None`` when the caller has no map.
    """

    points: FloatArray
    spheres: Sequence[SphereLike]
    camera_position: FloatArray
    camera_world_from_camera: FloatArray
    n_moves: int
    voxel_map: VoxelMap | None = None


@dataclass(frozen=True, eq=False)
class ViewRequest:
    """A camera pose a planner asks for.

    Attributes
    ----------
    position : numpy.ndarray
        ``(3,)`` camera position in world (m).
    world_from_camera : numpy.ndarray
        ``(3, 3)`` camera orientation (OpenCV optical frame: +z forward, +y down).
    target : numpy.ndarray or None
        ``(3,)`` the point the view looks at (m); ``None`` for a view that looks at no point
        (the start pose, the ``random`` planner's views).
    apple : int or None
        The apple (planner's identity) whose bin the view is for, if any.
    bin : int or None
        The bin (0..15) the view is for, if any.
    clamped : bool
        Whether a reach or height clamp moved the position.
    kind : str or None
        What the core made the view for: ``"bin"``, ``"roi"`` (around a cluster of apples) or
        ``"frontier"`` (exploration); ``None`` for a view not made by the core planner.
    gain : float or None
        The expected information of the view under the core's gain model (``nbv-gain``).
    """

    position: FloatArray
    world_from_camera: FloatArray
    target: FloatArray | None = None
    apple: int | None = None
    bin: int | None = None
    clamped: bool = False
    kind: str | None = None
    gain: float | None = None


@runtime_checkable
class Planner(Protocol):
    """The interface every planner implements."""

    name: str

    def next_view(self, state: PlannerState) -> ViewRequest | None:
        """The next view to take, or ``None`` when the planner is done."""
        ...

    def mark_unreachable(self, view: ViewRequest) -> None:
        """Tell the planner that ``view`` could not be reached (it must not be asked again)."""
        ...


ConfigT = TypeVar("ConfigT", bound=PlannerConfig)


@dataclass(frozen=True)
class _Entry:
    """One registered planner."""

    factory: Callable[[PlannerContext, Any], Planner]
    config_type: type[PlannerConfig]
    needs_ground_truth: bool


_REGISTRY: dict[str, _Entry] = {}


def register_planner(
    name: str, *, config: type[ConfigT], needs_ground_truth: bool = False
) -> Callable[
    [Callable[[PlannerContext, ConfigT], Planner]], Callable[[PlannerContext, ConfigT], Planner]
]:
    """Register a planner factory (usually the class) under ``name`` (a decorator).

    Parameters
    ----------
    name : str
        The new planner's name.
    config : type
        The planner's configuration type (a :class:`PlannerConfig` subclass whose every field
        has a default); the factory is called as ``factory(context, config_instance)``.
    needs_ground_truth : bool
        Whether the planner is an oracle that must be given the scene's ground truth (only the
        ``control``); default False.

    Raises
    ------
    ValueError
        If the name is empty or taken, or ``config`` is not a :class:`PlannerConfig` subclass.
    """
    if not isinstance(config, type) or not issubclass(config, PlannerConfig):
        raise ValueError(f"config must be a PlannerConfig subclass, got {config!r}")

    def decorate(
        factory: Callable[[PlannerContext, ConfigT], Planner],
    ) -> Callable[[PlannerContext, ConfigT], Planner]:
        if not name or name in _REGISTRY:
            raise ValueError(f"planner name must be new and non-empty, got {name!r}")
        _REGISTRY[name] = _Entry(factory, config, bool(needs_ground_truth))
        return factory

    return decorate


def planner_names() -> list[str]:
    """The registered planner names, in registration order."""
    return list(_REGISTRY)


def _entry(name: str) -> _Entry:
    entry = _REGISTRY.get(name)
    if entry is None:
        raise ValueError(f"unknown planner {name!r}; known planners: {', '.join(_REGISTRY)}")
    return entry


def planner_config_type(name: str) -> type[PlannerConfig]:
    """The configuration type registered with planner ``name``.

    Raises
    ------
    ValueError
        If no planner has that name.
    """
    return _entry(name).config_type


def planner_needs_ground_truth(name: str) -> bool:
    """Whether planner ``name`` was registered with ``needs_ground_truth=True``.

    Raises
    ------
    ValueError
        If no planner has that name.
    """
    return _entry(name).needs_ground_truth


def make_planner(
    name: str,
    context: PlannerContext,
    config: PlannerConfig | None = None,
    *,
    ground_truth: GroundTruth | None = None,
) -> Planner:
    """Build the planner registered as ``name``.

    Parameters
    ----------
    name : str
        A registered planner name.
    context : PlannerContext
        Robot, start pose, camera and seed (its ``ground_truth`` is ignored: see below).
    config : PlannerConfig, optional
        An instance of the planner's registered config type; default: that type's defaults.
    ground_truth : GroundTruth, optional
        The scene's truth. Required by a planner registered with ``needs_ground_truth=True``
        and handed to it in ``context.ground_truth``; never given to any other planner.

    Raises
    ------
    ValueError
        If no planner has that name, the config is of another type, or an oracle planner gets
        no ground truth.
    """
    entry = _entry(name)
    if config is None:
        config = entry.config_type()
    elif not isinstance(config, entry.config_type):
        raise ValueError(
            f"config of planner {name!r} must be a {entry.config_type.__name__}, "
            f"got {type(config).__name__}"
        )
    if entry.needs_ground_truth:
        if ground_truth is None:
            raise ValueError(f"planner {name!r} needs the ground truth: pass ground_truth=")
        context = dataclasses.replace(context, ground_truth=ground_truth)
    else:
        context = dataclasses.replace(context, ground_truth=None)
    return entry.factory(context, config)


def request_from_view(view: View) -> ViewRequest:
    """A :class:`ViewRequest` from a core :class:`applenbv.View` (apple and bin ``-1``, as the
    core marks a view that is not a planner's bin view, become ``None``)."""
    apple, bin_index = int(view.apple), int(view.bin)
    return ViewRequest(
        position=np.asarray(view.position, dtype=np.float64),
        world_from_camera=np.asarray(view.world_from_camera, dtype=np.float64),
        target=np.asarray(view.target, dtype=np.float64),
        apple=apple if apple >= 0 else None,
        bin=bin_index if bin_index >= 0 else None,
        clamped=bool(view.clamped),
        kind=str(view.kind),
        gain=None if view.gain is None else float(view.gain),
    )


def bin_view(
    context: PlannerContext,
    reach: ReachConfig,
    standoff_m: float | None,
    center: FloatArray,
    apple: int,
    bin_index: int,
) -> ViewRequest:
    """The view of one bin of the apple at ``center``, built exactly as ``nbv`` builds it.

    :func:`applenbv.view_for_bin` with the context's robot base, the reach model and the
    standoff; ``apple`` is the caller's identity of the apple.
    """
    view = view_for_bin(
        np.asarray(center, dtype=np.float64),
        bin_index,
        toward_in_world=context.robot_base,
        shoulder_in_world=reach.shoulder_in_world(context.robot_base),
        standoff_m=standoff_m,
        reach_m=reach.reach_m,
        min_z_m=reach.min_z_m,
    )
    return dataclasses.replace(request_from_view(view), apple=apple, bin=bin_index)
