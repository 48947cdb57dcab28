"""The core planner behind the planner interface: ``nbv``, ``random-view`` and ``nbv-gain``.

The core's :class:`applenbv.NbvPlanner` owns apple identities, visited views, the candidate
views with their reach and floor clamps, and the strategies (``"bins"``, ``"random"``,
``"gain"``); :class:`CoreStrategyPlanner` only translates between it and
:class:`~applenbv.planners.base.PlannerState` / :class:`~applenbv.planners.base.ViewRequest`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from applenbv._core import MAX_CANOPY_REJECTIONS, Candidates, NbvPlanner, View
from applenbv.planners.base import (
    MotionSafetyConfig,
    PlannerContext,
    PlannerState,
    ReachConfig,
    ViewRequest,
    request_from_view,
)

__all__ = ["MAX_CANOPY_REJECTIONS", "CoreStrategyPlanner", "core_settings"]


def core_settings(
    context: PlannerContext,
    reach: ReachConfig,
    *,
    standoff_m: float | None,
    min_points_per_bin: int,
    min_bin_fill: float | None = None,
) -> dict[str, object]:
    """The keywords of :class:`applenbv.NbvPlanner` that come from the robot, the camera, the
    seed and the reach model (the strategy's own settings are added by the caller)."""
    return {
        "toward_in_world": np.asarray(context.robot_base, dtype=np.float64),
        "shoulder_in_world": reach.shoulder_in_world(context.robot_base),
        "reach_m": reach.reach_m,
        "min_z_m": reach.min_z_m,
        "standoff_m": standoff_m,
        "min_points_per_bin": min_points_per_bin,
        "min_bin_fill": min_bin_fill,
        "seed": int(context.seed),
        "hfov_rad": float(context.hfov_rad),
        "image_aspect": float(context.image_aspect),
        "far_m": float(context.far_m),
    }


class CoreStrategyPlanner:
    """A planner that is one strategy of the core's :class:`applenbv.NbvPlanner`.

    Parameters
    ----------
    name : str
        The planner's registered name.
    strategy : str
        ``"bins"``, ``"random"`` or ``"gain"``.
    settings : mapping
        Every other keyword of :class:`applenbv.NbvPlanner` (see :func:`core_settings`).
    safety : MotionSafetyConfig, optional
        With unknown space an obstacle (:attr:`MotionSafetyConfig.unknown_is_obstacle`), a view
        whose camera or wrist lies in the unseen canopy of
        :attr:`MotionSafetyConfig.canopy_margin_m` is not offered: the core
        (:class:`applenbv.NbvPlanner`'s ``canopy_margin_m``) marks it visited and takes the
        strategy's next choice, at most :data:`MAX_CANOPY_REJECTIONS` times per call (the same
        test as :meth:`~applenbv.planners.safety.UnseenCanopy.holds_view`). Default: no such
        filter.

    Raises
    ------
    NbvError
        A setting out of range (the message names its keyword).
    """

    def __init__(
        self,
        name: str,
        strategy: str,
        settings: Mapping[str, object],
        safety: MotionSafetyConfig | None = None,
    ) -> None:
        self.name = name
        margin = None if safety is None else safety.unknown_margin_m
        self._core = NbvPlanner(
            strategy,
            **settings,  # type: ignore[arg-type]
            canopy_margin_m=margin,
        )
        self._issued: dict[int, tuple[ViewRequest, View]] = {}
        self.n_canopy_rejections = 0
        """Views skipped so far because their camera or wrist was in unseen canopy space."""

    @property
    def core(self) -> NbvPlanner:
        """The core planner (apple identities, visited views, settings)."""
        return self._core

    @property
    def last_candidates(self) -> Candidates:
        """The candidates of the last selection with their scores (for visualisation)."""
        return self._core.last_candidates

    @property
    def last_selection_ms(self) -> float:
        """Time the core took for its last selection (ms)."""
        return float(self._core.last_selection_ms)

    def next_view(self, state: PlannerState) -> ViewRequest | None:
        """The strategy's next view (the core marks it visited), or ``None`` when it is done.

        The pose of the latest scan (``state.camera_position``, ``state.camera_world_from_camera``)
        is recorded in the core first (:meth:`applenbv.NbvPlanner.add_scan_pose`): the ``gain``
        strategy takes what that scan's rays crossed without a return as empty.
        """
        self._core.add_scan_pose(state.camera_position, state.camera_world_from_camera)
        view = self._core.next_view(state.voxel_map, state.points, list(state.spheres))
        self.n_canopy_rejections += len(self._core.last_canopy_rejections)
        if view is None:
            return None
        request = request_from_view(view)
        self._issued = {id(request): (request, view)}
        return request

    def mark_unreachable(self, view: ViewRequest) -> None:
        """Mark the view visited in the core (its camera position, and its bin for a bin view),
        so that it is not asked for again."""
        issued = self._issued.pop(id(view), None)
        if issued is not None and issued[0] is view:
            self._core.mark_visited(issued[1])
        elif view.apple is not None and view.bin is not None:
            self._core.mark_visited(view.apple, view.bin)
