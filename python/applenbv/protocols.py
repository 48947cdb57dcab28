"""The interfaces between the parts: what the episode and the pipeline need of a world, a move,
a frame, a scan and a fitted sphere.

:class:`applenbv.world.World` and its :class:`~applenbv.world.Scan`, :class:`~applenbv.world.
Frame` and :class:`~applenbv.world.MoveResult` satisfy them, and so does any test double or
recorded source (a ROS bag, a directory of frames): the episode never asks which one it has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np
import numpy.typing as npt

from applenbv.geometry import FloatArray, IntArray
from applenbv.truth import GroundTruth

__all__ = [
    "FrameLike",
    "FrameT",
    "MoveLike",
    "PerceivedObstacles",
    "ScanLike",
    "SphereLike",
    "WorldLike",
]


class FrameLike(Protocol):
    """A rendered or recorded RGB-D frame (:class:`applenbv.world.Frame` satisfies it)."""

    @property
    def rgb(self) -> npt.NDArray[np.uint8]:
        """``(H, W, 3)`` colour image, row 0 at the top."""
        ...

    @property
    def depth_m(self) -> npt.NDArray[np.float32]:
        """``(H, W)`` z-depth along the optical axis (m), NaN where invalid."""
        ...

    @property
    def world_from_camera(self) -> FloatArray:
        """``(4, 4)`` pose of the OpenCV optical frame when the image was taken."""
        ...


class ScanLike(Protocol):
    """A perceived scan (:class:`applenbv.world.Scan` satisfies it): every valid depth pixel as a
    point with its class."""

    @property
    def points_in_world(self) -> FloatArray:
        """``(N, 3)`` points in world (m)."""
        ...

    @property
    def labels(self) -> npt.NDArray[np.uint8]:
        """``(N,)`` class of each point: ``LABEL_OTHER`` (0) or ``LABEL_APPLE`` (1)."""
        ...

    @property
    def sensor_origin_in_world(self) -> FloatArray:
        """``(3,)`` optical centre (m)."""
        ...

    @property
    def frame(self) -> FrameLike:
        """The frame the points came from."""
        ...


class MoveLike(Protocol):
    """The outcome of a camera move (:class:`applenbv.world.MoveResult` satisfies it).

    A move may also report ``obstacles_ms`` (building its collision world) and ``contacts_ms``
    (its check against the true world), both ms; the episode records them as stages when
    present and 0 otherwise.
    """

    @property
    def success(self) -> bool:
        """Whether the camera reached the pose."""
        ...

    @property
    def reason(self) -> str:
        """Why not (or ``"ok"``)."""
        ...

    @property
    def ik_ms(self) -> float:
        """IK time (ms)."""
        ...

    @property
    def motion_ms(self) -> float:
        """Motion planning/execution time (ms)."""
        ...

    @property
    def position_error_m(self) -> float:
        """Distance of the reached camera position from the request (m; NaN if unknown)."""
        ...

    @property
    def angle_error_rad(self) -> float:
        """Angle of the reached camera orientation from the request (rad; NaN if unknown)."""
        ...

    @property
    def true_collisions(self) -> int:
        """Contacts of the executed path with the true world (apples, branches); 0 if none."""
        ...


@dataclass(frozen=True, eq=False)
class PerceivedObstacles:
    """What the robot has perceived, as obstacles for planning its moves (contract C7).

    The arm plans against this, not against the true world: every occupied voxel of the map (any
    class) and every fitted sphere grown by a margin. The ground plane and the robot itself are
    the collision checker's own (:class:`applenbv.world.robot.collision.PerceivedWorld` is built
    from it by :meth:`applenbv.world.World.move_camera_to`).

    Attributes
    ----------
    voxel_centers_in_world : numpy.ndarray
        ``(K, 3)`` centres of the occupied voxels (m); each is a cube of side ``voxel_size_m``.
    voxel_size_m : float
        Edge of a voxel (m).
    sphere_centers_in_world : numpy.ndarray
        ``(S, 3)`` centres of the fitted spheres (m).
    sphere_radii_m : numpy.ndarray
        ``(S,)`` their radii plus the padding (m).
    """

    voxel_centers_in_world: FloatArray
    voxel_size_m: float
    sphere_centers_in_world: FloatArray
    sphere_radii_m: FloatArray


#: The frame type of a world: what its :meth:`~WorldLike.render` returns and its
#: :meth:`~WorldLike.perceive` accepts (:class:`applenbv.world.Frame` for the simulator).
FrameT = TypeVar("FrameT", bound=FrameLike)


class WorldLike(Protocol[FrameT]):
    """The world the episode drives (:class:`applenbv.world.World` satisfies it).

    Rendering and perception are two calls so that the episode can time them apart; a world
    whose sensor delivers points directly returns its frame from :meth:`render` and the
    points of that frame from :meth:`perceive`.
    """

    def render(self) -> FrameT:
        """Render (or receive) a frame at the current camera pose."""
        ...

    def perceive(self, frame: FrameT) -> ScanLike:
        """The points of a frame (classified: apple points, or every point with its class)."""
        ...

    def camera_pose(self) -> tuple[FloatArray, FloatArray]:
        """``(position (3,), world_from_camera (3, 3))`` of the camera now."""
        ...

    def move_camera_to(
        self,
        position: FloatArray,
        world_from_camera: FloatArray,
        *,
        planning_world: PerceivedObstacles | None = None,
        planning_checks: int | None = None,
    ) -> MoveLike:
        """Move the arm so that the camera reaches the pose, planning against ``planning_world``
        (what the robot perceived; ``None``: the world's own truth, for oracles only), with a
        budget of ``planning_checks`` collision checks for the path search (``None``: the
        world's own, e.g. a wall-time limit)."""
        ...

    def ground_truth(self) -> GroundTruth:
        """The true apples, for the metrics and for planners that declare they need it only."""
        ...

    def close(self) -> None:
        """Release the simulator."""
        ...


class SphereLike(Protocol):
    """A fitted sphere (:class:`applenbv.Sphere` satisfies it)."""

    @property
    def center(self) -> FloatArray:
        """``(3,)`` centre (m)."""
        ...

    @property
    def radius(self) -> float:
        """Radius (m)."""
        ...

    @property
    def inlier_indices(self) -> IntArray:
        """Rows of the fitted cloud that belong to the sphere."""
        ...

    @property
    def rms_m(self) -> float:
        """RMS distance of the inliers to the sphere (m)."""
        ...
