"""``nbv``: the seed's bin heuristic, the core's :class:`applenbv.NbvPlanner` ``"bins"`` strategy.

The least-filled unvisited front-facing bin over all fitted apples; stops when every front bin
is full or was visited. A bin is full with ``min_points_per_bin`` points (the seed's rule, which
never fills with 1 cm voxel means) or, with ``min_bin_fill``, with that fraction of the voxel
means a fully observed bin of the apple holds at the map's voxel size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from applenbv.planners.base import (
    MotionSafetyConfig,
    Planner,
    PlannerConfig,
    PlannerContext,
    ReachConfig,
    register_planner,
)
from applenbv.planners.core import CoreStrategyPlanner, core_settings

__all__ = ["NbvConfig", "nbv_planner"]


@dataclass(frozen=True)
class NbvConfig(PlannerConfig):
    """Settings of ``nbv`` (and of ``random-view``, which draws from the same candidates).

    Attributes
    ----------
    reach : ReachConfig
        The arm's reach model.
    standoff_m : float or None
        Camera distance from the apple for bin views (m); ``None`` (default) is the seed's rule,
        the distance from the apple to the robot base (then clamped to reach).
    min_points_per_bin : int
        A bin with at least this many points is full, default 100 (the seed's).
    min_bin_fill : float or None
        Instead, a bin is full once it holds this fraction, in (0, 1], of the voxel means of a
        fully observed bin: ``1.5 * (pi r**2 / 4) / s**2`` for the apple's radius ``r`` and the
        voxel size ``s`` (about 24 for a 4.5 cm apple at 1 cm); ``None`` (default) keeps the
        seed's count.
    safety : MotionSafetyConfig
        What the arm's moves to this planner's views avoid besides the perceived obstacles
        (default: the unseen canopy, never-observed cells within 0.15 m of an occupied
        voxel).
    """

    reach: ReachConfig = field(default_factory=ReachConfig)
    standoff_m: float | None = None
    min_points_per_bin: int = 100
    min_bin_fill: float | None = None
    safety: MotionSafetyConfig = field(default_factory=MotionSafetyConfig)

    def __post_init__(self) -> None:
        """Check the values."""
        if self.standoff_m is not None and not self.standoff_m > 0.0:
            raise ValueError(f"standoff_m must be positive or None, got {self.standoff_m}")
        if isinstance(self.min_points_per_bin, bool) or self.min_points_per_bin < 1:
            raise ValueError(f"min_points_per_bin must be >= 1, got {self.min_points_per_bin}")
        if self.min_bin_fill is not None and not 0.0 < self.min_bin_fill <= 1.0:
            raise ValueError(f"min_bin_fill must be in (0, 1] or None, got {self.min_bin_fill}")


@register_planner("nbv", config=NbvConfig)
def nbv_planner(context: PlannerContext, config: NbvConfig) -> Planner:
    """``nbv``: the core's ``"bins"`` strategy (the seed's least-filled-bin rule)."""
    settings = core_settings(
        context,
        config.reach,
        standoff_m=config.standoff_m,
        min_points_per_bin=config.min_points_per_bin,
        min_bin_fill=config.min_bin_fill,
    )
    return CoreStrategyPlanner("nbv", "bins", settings, config.safety)
