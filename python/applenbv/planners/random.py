"""The random baselines: ``random`` (the seed's) and ``random-view`` (random bins).

``random``
    Seeded random camera positions in the vertical plane of the start pose (``x`` = start ``x``;
    ``y`` and ``z`` uniform in a window, kept within reach and above the floor), camera
    orientation unchanged from the start pose. Stops after :attr:`RandomConfig.moves` moves (3 by
    default, the seed's "Random 3 Moves").
``random-view``
    The core's ``"random"`` strategy: a uniformly random unvisited front bin of a fitted apple
    whose count is below the minimum, the view built exactly as ``nbv`` builds it; takes
    :class:`~applenbv.planners.nbv.NbvConfig` and has the same stop rule as ``nbv``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from applenbv.geometry import FloatArray
from applenbv.planners.base import (
    MotionSafetyConfig,
    Planner,
    PlannerConfig,
    PlannerContext,
    PlannerState,
    ReachConfig,
    ViewRequest,
    register_planner,
)
from applenbv.planners.core import CoreStrategyPlanner, core_settings
from applenbv.planners.nbv import NbvConfig

__all__ = ["RandomConfig", "RandomPlanner", "random_view_planner"]


@dataclass(frozen=True)
class RandomConfig(PlannerConfig):
    """Settings of ``random``.

    Attributes
    ----------
    reach : ReachConfig
        The arm's reach model (positions outside it are redrawn).
    moves : int
        Moves after which ``random`` stops, default 3.
    y_range_m : tuple of float
        Window of the random camera ``y`` (m, world), default (-0.35, 0.35).
    z_range_m : tuple of float
        Window of the random camera ``z`` (m, world), default (0.35, 0.95); also limited by the
        reach and the floor.
    safety : MotionSafetyConfig
        What the arm's moves to this planner's views avoid besides the perceived obstacles
        (default: the unseen canopy, never-observed cells within 0.15 m of an occupied
        voxel).
    """

    reach: ReachConfig = field(default_factory=ReachConfig)
    moves: int = 3
    y_range_m: tuple[float, float] = (-0.35, 0.35)
    z_range_m: tuple[float, float] = (0.35, 0.95)
    safety: MotionSafetyConfig = field(default_factory=MotionSafetyConfig)

    def __post_init__(self) -> None:
        """Check the values."""
        if isinstance(self.moves, bool) or self.moves < 0:
            raise ValueError(f"moves must be >= 0, got {self.moves}")
        for name in ("y_range_m", "z_range_m"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} must be (low, high) with low < high, got {(lo, hi)}")


@register_planner("random", config=RandomConfig)
class RandomPlanner:
    """``random``: seeded random positions in the start pose's vertical plane, no rotation."""

    name = "random"

    def __init__(self, context: PlannerContext, config: RandomConfig) -> None:
        self._context = context
        self._config = config
        self._rng = np.random.default_rng(context.seed)

    def next_view(self, state: PlannerState) -> ViewRequest | None:
        """A random reachable position in the plane ``x = start x``, or ``None`` after N moves."""
        if state.n_moves >= self._config.moves:
            return None
        rotation = np.asarray(self._context.start_world_from_camera, dtype=np.float64)
        return ViewRequest(position=self._sample_position(), world_from_camera=rotation.copy())

    def mark_unreachable(self, view: ViewRequest) -> None:
        """Nothing to remember: the next call draws a new random position."""
        del view

    def _sample_position(self, max_tries: int = 10_000) -> FloatArray:
        """Rejection-sample ``(start x, y, z)`` within the window, the reach and the floor."""
        cfg = self._config
        start = np.asarray(self._context.start_position, dtype=np.float64)
        shoulder = cfg.reach.shoulder_in_world(self._context.robot_base)
        z_lo = max(cfg.z_range_m[0], cfg.reach.min_z_m)
        z_hi = cfg.z_range_m[1]
        for _ in range(max_tries):
            y = self._rng.uniform(*cfg.y_range_m)
            z = self._rng.uniform(z_lo, max(z_hi, z_lo + 1e-6))
            candidate = np.array([start[0], y, z])
            if np.linalg.norm(candidate - shoulder) <= cfg.reach.reach_m:
                return candidate
        raise ValueError(
            "random planner: no position of the window is within reach "
            f"(window y {cfg.y_range_m}, z {cfg.z_range_m}, reach {cfg.reach.reach_m} m)"
        )


@register_planner("random-view", config=NbvConfig)
def random_view_planner(context: PlannerContext, config: NbvConfig) -> Planner:
    """``random-view``: the core's ``"random"`` strategy (a seeded random eligible bin)."""
    settings = core_settings(
        context,
        config.reach,
        standoff_m=config.standoff_m,
        min_points_per_bin=config.min_points_per_bin,
        min_bin_fill=config.min_bin_fill,
    )
    return CoreStrategyPlanner("random-view", "random", settings, config.safety)
