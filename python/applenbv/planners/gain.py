"""``nbv-gain``: the core's occlusion-aware information gain (``"gain"`` strategy).

Candidates: by default the bin views of every fitted apple; views sampled on spheres around
clusters of apples (``roi_views_per_apple``) and frontier views of the workspace box
(``frontier_views``) on request (on both orchard suites the bin views alone gave more
coverage and fewer contacts than with the other two families: README, *Measured here*). Each
is scored by casting rays through the
labelled map, where occupied voxels of any class block a ray and unknown voxels attenuate it
(see :class:`applenbv.NbvPlanner` for the model). The best one is taken; the planner stops when
no candidate reaches :attr:`GainConfig.min_gain`.

The defaults of :class:`GainConfig` are read from the core (one home for them); the core checks
every value and names the field of a bad one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from applenbv._core import NbvPlanner
from applenbv.planners.base import (
    MotionSafetyConfig,
    Planner,
    PlannerConfig,
    PlannerContext,
    ReachConfig,
    register_planner,
)
from applenbv.planners.core import CoreStrategyPlanner, core_settings

__all__ = ["GainConfig", "gain_planner"]

#: The core's gain settings with their defaults (keyword -> value).
_DEFAULTS: dict[str, Any] = NbvPlanner("gain").settings


@dataclass(frozen=True)
class GainConfig(PlannerConfig):
    """Settings of ``nbv-gain`` (defaults: the core's; units in the names).

    Attributes
    ----------
    reach : ReachConfig
        The arm's reach model.
    standoff_m : float or None
        Camera distance of bin views (m); ``None``: the seed's rule.
    min_points_per_bin : int
        A bin with at least this many points is full (bin candidates), default 100.
    rays : tuple of int
        Rays across and down the image, default (32, 24).
    workspace_min_m, workspace_max_m : tuple of float or None
        The workspace box of the exploration candidates (world, m); ``None``: the arm's
        reachable workspace in front of the robot.
    unknown_transmission : float
        Visibility kept per unknown cell, default 0.98.
    min_visibility : float
        A ray stops at or below this visibility, default 0.01.
    roi_margin_m : float
        Unknown cells this close to a fitted apple are the region of interest (m), 0.02.
    surface_weight, roi_weight, exploration_weight : float
        Weights of predicted surface, region of interest and workspace unknown cells,
        defaults 1.0, 0.5 and 0.001.
    min_gain : float
        The planner stops when no candidate reaches this gain, default 2.0.
    roi_views_per_apple : int
        Region-of-interest views sampled per fitted apple, default 0 (none).
    roi_radius_range_m : tuple of float
        Their distances from the cluster centre (m), default (0.25, 0.5).
    cluster_distance_m : float
        Apples closer than this form one cluster (m), default 0.1.
    frontier_views : int
        Frontier views per selection, default 0 (none).
    frontier_standoff_m : float
        Camera distance from a frontier voxel (m), default 0.3.
    clearance_m : float
        Least distance of a candidate camera from a fitted apple's surface (m), default 0.03.
    visited_distance_m : float
        Candidates closer than this to a visited camera are dropped (m), default 0.03.
    max_grid_cells : int
        Largest gain grid, default 2**27.
    exploration_ray_stride : int
        The exploration term uses every n-th ray across and down, default 4.
    safety : MotionSafetyConfig
        What the arm's moves to this planner's views avoid besides the perceived obstacles
        (default: the unseen canopy, never-observed cells within 0.15 m of an occupied
        voxel).

    Raises
    ------
    NbvError
        A value the core refuses (the message names the field).
    """

    reach: ReachConfig = field(default_factory=ReachConfig)
    standoff_m: float | None = None
    min_points_per_bin: int = _DEFAULTS["min_points_per_bin"]
    rays: tuple[int, int] = tuple(_DEFAULTS["rays"])
    workspace_min_m: tuple[float, float, float] | None = None
    workspace_max_m: tuple[float, float, float] | None = None
    unknown_transmission: float = _DEFAULTS["unknown_transmission"]
    min_visibility: float = _DEFAULTS["min_visibility"]
    roi_margin_m: float = _DEFAULTS["roi_margin_m"]
    surface_weight: float = _DEFAULTS["surface_weight"]
    roi_weight: float = _DEFAULTS["roi_weight"]
    exploration_weight: float = _DEFAULTS["exploration_weight"]
    min_gain: float = _DEFAULTS["min_gain"]
    roi_views_per_apple: int = _DEFAULTS["roi_views_per_apple"]
    roi_radius_range_m: tuple[float, float] = tuple(_DEFAULTS["roi_radius_range_m"])
    cluster_distance_m: float = _DEFAULTS["cluster_distance_m"]
    frontier_views: int = _DEFAULTS["frontier_views"]
    frontier_standoff_m: float = _DEFAULTS["frontier_standoff_m"]
    clearance_m: float = _DEFAULTS["clearance_m"]
    visited_distance_m: float = _DEFAULTS["visited_distance_m"]
    max_grid_cells: int = _DEFAULTS["max_grid_cells"]
    exploration_ray_stride: int = _DEFAULTS["exploration_ray_stride"]
    safety: MotionSafetyConfig = field(default_factory=MotionSafetyConfig)

    def __post_init__(self) -> None:
        """Let the core check every value (it names the field of a bad one)."""
        NbvPlanner("gain", **self.strategy_settings())

    def strategy_settings(self) -> dict[str, Any]:
        """The core keywords of the gain model (everything but the reach and safety models)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del out["reach"], out["safety"]
        return out


@register_planner("nbv-gain", config=GainConfig)
def gain_planner(context: PlannerContext, config: GainConfig) -> Planner:
    """``nbv-gain``: the core's ``"gain"`` strategy."""
    settings = core_settings(
        context,
        config.reach,
        standoff_m=config.standoff_m,
        min_points_per_bin=config.min_points_per_bin,
    )
    settings.update(config.strategy_settings())
    return CoreStrategyPlanner("nbv-gain", "gain", settings, config.safety)
