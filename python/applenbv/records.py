"""What an episode records of each view: its stages' times and a :class:`ViewRecord`.

Stages and their timings (ms, wall clock, :func:`time.perf_counter`)
    render        the RGB-D render (PyBullet TinyRenderer)
    perception    segmentation and deprojection into world points
    integration   :meth:`VoxelMap.insert_scan`
    fitting       :func:`fit_spheres` on the apple voxels' point means
    selection     the planner's ``next_view`` call that chose this view (Python wall time,
                  including the bins and line-of-sight checks of the core)
    obstacles     building the perceived collision world of the move: the episode's
                  :meth:`~applenbv.pipeline.Estimator.perceived_obstacles` (voxels, unseen
                  canopy, padded spheres) plus the world's checker of them (swept and self
                  filters), as reported by the move (``obstacles_ms``, 0 when not reported)
    ik, motion    as reported by the world's move
    contacts      the world's check of the executed path against the true world, as reported
                  by the move (``contacts_ms``, 0 when not reported)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from applenbv.geometry import FloatArray

__all__ = ["STAGES", "StageTimes", "ViewRecord"]

#: The stages of one view, in the order of the loop (each is a ``<stage>_ms`` field of
#: :class:`StageTimes`).
STAGES: tuple[str, ...] = (
    "render",
    "perception",
    "integration",
    "fitting",
    "selection",
    "obstacles",
    "ik",
    "motion",
    "contacts",
)


@dataclass(frozen=True)
class StageTimes:
    """Time of each stage of one view (ms); ``0.0`` for a stage the view did not run."""

    render_ms: float = 0.0
    perception_ms: float = 0.0
    integration_ms: float = 0.0
    fitting_ms: float = 0.0
    selection_ms: float = 0.0
    obstacles_ms: float = 0.0
    ik_ms: float = 0.0
    motion_ms: float = 0.0
    contacts_ms: float = 0.0

    def to_json(self) -> dict[str, float]:
        """The timings as a dict keyed by stage name with the ``_ms`` suffix."""
        return {f"{stage}_ms": float(getattr(self, f"{stage}_ms")) for stage in STAGES}


@dataclass(frozen=True, eq=False)
class ViewRecord:
    """One view of an episode: the start scan, a reached move or a failed one.

    Attributes
    ----------
    index : int
        Position in the episode (0 is the start scan).
    kind : str
        ``"start"`` or ``"move"``.
    camera_position : numpy.ndarray
        ``(3,)`` requested camera position (the start pose for the start scan) (m).
    camera_world_from_camera : numpy.ndarray
        ``(3, 3)`` requested orientation.
    camera_target : numpy.ndarray or None
        ``(3,)`` the point the view looks at (m), ``None`` for a view without one.
    apple, bin : int or None
        The apple identity and bin the planner chose the view for, if any.
    clamped : bool
        Whether a reach clamp moved the view.
    reached : bool
        Whether the camera got there (and scanned).
    reason : str
        ``"ok"``, or why the move failed.
    n_raw_points : int
        Points in the scan (0 when not reached).
    n_points_added : int
        New occupied voxels this scan created (may be negative if misses cleared voxels).
    n_occupied : int
        Occupied voxels in the map after the view.
    n_spheres : int
        Spheres fitted after the view.
    times : StageTimes
        Stage timings.
    position_error_m, angle_error_rad : float
        Error of the reached camera pose against the request (NaN when unknown or failed).
    true_collisions : int
        Contacts of the executed path with the true world (apples, branches): the arm planned
        against what it perceived, and this is what it hit; 0 for a failed move.
    planning_margin_m : float or None
        The unseen-canopy margin (m) of the planning world the move was last planned with (the
        one that found a way, for a reached move; see
        :attr:`applenbv.planners.base.MotionSafetyConfig.planning_margins_m`); None for the
        start scan and for a planning world without unseen canopy.
    planning_ends_exempt_m : float or None
        The radius around the path's ends left out of that world's canopy (see
        :attr:`applenbv.planners.base.MotionSafetyConfig.ends_exempt_radius_m`); None when
        nothing was left out.
    """

    index: int
    kind: str
    camera_position: FloatArray
    camera_world_from_camera: FloatArray
    camera_target: FloatArray | None
    apple: int | None
    bin: int | None
    clamped: bool
    reached: bool
    reason: str
    n_raw_points: int
    n_points_added: int
    n_occupied: int
    n_spheres: int
    times: StageTimes
    position_error_m: float = float("nan")
    angle_error_rad: float = float("nan")
    true_collisions: int = 0
    planning_margin_m: float | None = None
    planning_ends_exempt_m: float | None = None

    def to_json(self) -> dict[str, object]:
        """The record as a JSON-ready dict (the ``views`` entries of result.json)."""
        return {
            "index": self.index,
            "kind": self.kind,
            "camera_position": [float(v) for v in self.camera_position],
            "camera_target": None
            if self.camera_target is None
            else [float(v) for v in self.camera_target],
            "camera_world_from_camera": np.asarray(self.camera_world_from_camera).tolist(),
            "apple": self.apple,
            "bin": self.bin,
            "clamped": self.clamped,
            "reached": self.reached,
            "reason": self.reason,
            "n_raw_points": self.n_raw_points,
            "n_points_added": self.n_points_added,
            "n_occupied": self.n_occupied,
            "n_spheres": self.n_spheres,
            "selection_ms": self.times.selection_ms,
            "times": self.times.to_json(),
            "position_error_m": self.position_error_m,
            "angle_error_rad": self.angle_error_rad,
            "true_collisions": self.true_collisions,
            "planning_margin_m": self.planning_margin_m,
            "planning_ends_exempt_m": self.planning_ends_exempt_m,
        }
