"""The NBV episode: scan, integrate, fit, plan, move, repeat.

One episode puts the robot at its home pose (the camera near (0.25, 0, 0.75) m looking along +x at
the canopy), takes a scan at rest, inserts it into a :class:`applenbv.VoxelMap`, fits spheres to
the point means of the occupied voxels (:func:`applenbv.fit_spheres`) and asks the planner for the
next view; the arm moves there (IK and a collision-free motion), scans again, and so on until the
planner says stop or ``max_views`` moves were made. A view the arm cannot reach is handed back to
the planner (:meth:`~applenbv.planners.Planner.mark_unreachable`) and the next one is asked for:
an episode never dies on a failed view. Every view (reached or not) is recorded with its pose, the
points it added and the time of each stage.

Stages and their timings (ms, wall clock, :func:`time.perf_counter`)
    render        the RGB-D render (PyBullet TinyRenderer)
    perception    red segmentation and deprojection into world points
    integration   :meth:`VoxelMap.insert_scan`
    fitting       :func:`fit_spheres` on the occupied voxels' point means
    selection     the planner's :meth:`next_view` call that chose this view (Python wall time,
                  including the bins and line-of-sight checks of the core)
    ik, motion    as reported by :meth:`World.move_camera_to`
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from applenbv import _core as core
from applenbv.planners import (
    Planner,
    PlannerConfig,
    PlannerContext,
    PlannerState,
    ViewRequest,
    make_planner,
)

if TYPE_CHECKING:
    from applenbv.world.scene import Scene

FloatArray = npt.NDArray[np.float64]

#: Moves an episode makes at most when neither the planner nor ``max_views`` stops it.
SAFETY_MAX_MOVES = 200
#: View requests an episode makes at most (reached or not).
SAFETY_MAX_ATTEMPTS = 1000


class ScanLike(Protocol):
    """What the episode needs of a scan (:class:`applenbv.world.Scan` satisfies it)."""

    @property
    def points_in_world(self) -> FloatArray:
        """``(N, 3)`` apple points (m)."""
        ...

    @property
    def sensor_origin_in_world(self) -> FloatArray:
        """``(3,)`` optical centre (m)."""
        ...

    @property
    def frame(self) -> Any:
        """The rendered frame (``.rgb`` is used)."""
        ...


class MoveLike(Protocol):
    """What the episode needs of a move result."""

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


class WorldLike(Protocol):
    """The world interface the episode drives (:class:`applenbv.world.World` satisfies it)."""

    def scan(self) -> ScanLike:
        """Render and perceive at the current pose."""
        ...

    def camera_pose(self) -> tuple[FloatArray, FloatArray]:
        """``(position (3,), world_from_camera (3, 3))`` of the camera now."""
        ...

    def move_camera_to(self, position: FloatArray, world_from_camera: FloatArray) -> MoveLike:
        """Move the arm so that the camera reaches the pose."""
        ...

    def close(self) -> None:
        """Release the simulator."""
        ...


@dataclass(frozen=True)
class EpisodeConfig:
    """Settings of one episode.

    Attributes
    ----------
    max_views : int or None
        Moves after the start scan; ``None`` (default) runs until the planner stops (at most
        :data:`SAFETY_MAX_MOVES`).
    seed : int
        Seed of the world (noise), the planner and the fitter; default 0.
    voxel_size_m : float
        Voxel size of the map (m), default 0.01.
    radius_range_m : tuple of float
        Radius gate of the sphere fitter (m), default (0.025, 0.06).
    max_attempts : int
        View requests at most, reached or not (default :data:`SAFETY_MAX_ATTEMPTS`).
    keep_images : bool
        Keep the RGB image of every scan in the result (default True).
    planner : PlannerConfig
        Reach model and rules of the planners.
    """

    max_views: int | None = None
    seed: int = 0
    voxel_size_m: float = 0.01
    radius_range_m: tuple[float, float] = (0.025, 0.06)
    max_attempts: int = SAFETY_MAX_ATTEMPTS
    keep_images: bool = True
    planner: PlannerConfig = field(default_factory=PlannerConfig)

    def __post_init__(self) -> None:
        """Check the values."""
        if self.max_views is not None and (isinstance(self.max_views, bool) or self.max_views < 0):
            raise ValueError(f"max_views must be a non-negative int or None, got {self.max_views}")
        if not self.voxel_size_m > 0.0:
            raise ValueError(f"voxel_size_m must be positive, got {self.voxel_size_m}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")


#: The stages of one view, in the order of the loop (each is a ``<stage>_ms`` field of
#: :class:`StageTimes`).
STAGES: tuple[str, ...] = (
    "render",
    "perception",
    "integration",
    "fitting",
    "selection",
    "ik",
    "motion",
)


@dataclass(frozen=True)
class StageTimes:
    """Time of each stage of one view (ms); ``0.0`` for a stage the view did not run."""

    render_ms: float = 0.0
    perception_ms: float = 0.0
    integration_ms: float = 0.0
    fitting_ms: float = 0.0
    selection_ms: float = 0.0
    ik_ms: float = 0.0
    motion_ms: float = 0.0

    def to_json(self) -> dict[str, float]:
        """The timings as a dict keyed by stage name with the ``_ms`` suffix."""
        return {f"{stage}_ms": float(getattr(self, f"{stage}_ms")) for stage in STAGES}


@dataclass(frozen=True)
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
    camera_target : numpy.ndarray
        ``(3,)`` the point the view looks at (m).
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
    """

    index: int
    kind: str
    camera_position: FloatArray
    camera_world_from_camera: FloatArray
    camera_target: FloatArray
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

    def to_json(self) -> dict[str, object]:
        """The record as a JSON-ready dict (the ``views`` entries of result.json)."""
        return {
            "index": self.index,
            "kind": self.kind,
            "camera_position": [float(v) for v in self.camera_position],
            "camera_target": [float(v) for v in self.camera_target],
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
        }


@dataclass(frozen=True)
class AppleEstimate:
    """One fitted apple at the end of an episode.

    Attributes
    ----------
    center : numpy.ndarray
        ``(3,)`` centre (m).
    radius : float
        Radius (m).
    n_points : int
        Inliers (occupied voxel point means) of the sphere.
    rms_m : float
        RMS distance of the inliers to the sphere (m).
    bin_counts : numpy.ndarray
        ``(16,)`` inliers per bin (bins face the robot base).
    """

    center: FloatArray
    radius: float
    n_points: int
    rms_m: float
    bin_counts: npt.NDArray[np.int64]

    @property
    def volume(self) -> float:
        """Sphere volume (m³)."""
        return 4.0 / 3.0 * np.pi * self.radius**3

    def to_json(self) -> dict[str, object]:
        """A JSON-ready dict (the ``apples`` entries of result.json)."""
        return {
            "center": [float(v) for v in self.center],
            "radius": float(self.radius),
            "volume": float(self.volume),
            "n_points": int(self.n_points),
            "rms_m": float(self.rms_m),
            "bin_counts": [int(v) for v in self.bin_counts],
        }


@dataclass(frozen=True)
class EpisodeResult:
    """Everything an episode produced.

    Attributes
    ----------
    scene : Scene
        The scene (with the camera actually used).
    planner : str
        Planner name.
    config : EpisodeConfig
        The episode settings.
    views : tuple of ViewRecord
        Every view in order, the start scan first.
    apples : tuple of AppleEstimate
        The final fitted apples, in the fitter's order.
    points : numpy.ndarray
        ``(N, 3)`` the final fitter input (occupied voxels' point means, sorted by key).
    labels : numpy.ndarray
        ``(N,)`` sphere index of each point, -1 for outliers.
    voxel_map : VoxelMap
        The final map.
    images : tuple of numpy.ndarray
        RGB image of every reached view, in order (empty if not kept).
    stop_reason : str
        ``"planner"``, ``"max_views"`` or ``"safety cap"``.
    wall_ms : float
        Wall time of the whole episode (ms), world start-up included.
    """

    scene: Scene
    planner: str
    config: EpisodeConfig
    views: tuple[ViewRecord, ...]
    apples: tuple[AppleEstimate, ...]
    points: FloatArray
    labels: npt.NDArray[np.int64]
    voxel_map: core.VoxelMap
    images: tuple[npt.NDArray[np.uint8], ...]
    stop_reason: str
    wall_ms: float

    @property
    def n_moves(self) -> int:
        """Reached moves after the start scan."""
        return sum(1 for v in self.views if v.kind == "move" and v.reached)

    @property
    def reached_views(self) -> list[ViewRecord]:
        """The views that produced a scan (the start scan included)."""
        return [v for v in self.views if v.reached]


ViewCallback = Callable[[ViewRecord], None]


@contextmanager
def _timer(sink: dict[str, float], key: str) -> Iterator[None]:
    """Add the wall time of the block to ``sink[key]`` (ms)."""
    start = time.perf_counter()
    try:
        yield
    finally:
        sink[key] = sink.get(key, 0.0) + 1000.0 * (time.perf_counter() - start)


class Episode:
    """One NBV episode on a scene with a planner.

    Parameters
    ----------
    scene : Scene
        The scene; its ``camera`` is the camera used.
    planner : str or Planner
        A registered planner name (see :func:`applenbv.planners.planner_names`) or an instance.
    config : EpisodeConfig, optional
        Episode settings.
    gui : bool
        Open PyBullet's GUI (needs a display).
    world : WorldLike, optional
        A ready world to drive instead of building :class:`applenbv.world.World` (the episode
        then does not close it).
    """

    def __init__(
        self,
        scene: Scene,
        planner: str | Planner,
        *,
        config: EpisodeConfig | None = None,
        gui: bool = False,
        world: WorldLike | None = None,
    ) -> None:
        self.scene = scene
        self.config = config or EpisodeConfig()
        self._planner_spec = planner
        self._gui = gui
        self._world = world

    def run(self, on_view: ViewCallback | None = None) -> EpisodeResult:
        """Run the episode to its end.

        Parameters
        ----------
        on_view : callable, optional
            Called with each :class:`ViewRecord` as soon as it is complete (progress output).

        Returns
        -------
        EpisodeResult
            The views, the final map, the fitted apples and the images.
        """
        start = time.perf_counter()
        world = self._world if self._world is not None else self._make_world()
        try:
            return _Runner(self, world, on_view, start).run()
        finally:
            if self._world is None:
                world.close()

    def _make_world(self) -> WorldLike:
        from applenbv.world import World

        world: WorldLike = World(self.scene, gui=self._gui, seed=self.config.seed)
        return world

    def make_planner(self, world: WorldLike) -> Planner:
        """The planner of this episode, built with the world's start pose."""
        if not isinstance(self._planner_spec, str):
            return self._planner_spec
        position, rotation = world.camera_pose()
        context = PlannerContext(
            robot_base=np.asarray(self.scene.robot_base, dtype=np.float64),
            start_position=np.asarray(position, dtype=np.float64),
            start_world_from_camera=np.asarray(rotation, dtype=np.float64),
            seed=self.config.seed,
            config=self.config.planner,
            true_centers=np.array([a.center for a in self.scene.apples], dtype=np.float64),
            true_radii=np.array([a.radius for a in self.scene.apples], dtype=np.float64),
            hfov_rad=float(self.scene.camera.hfov_rad),
            image_aspect=self.scene.camera.height / self.scene.camera.width,
            far_m=float(self.scene.camera.far_m),
            voxel_size_m=self.config.voxel_size_m,
        )
        return make_planner(self._planner_spec, context)


class _Runner:
    """The loop of one episode (state kept here so that each step is a small method)."""

    def __init__(
        self, episode: Episode, world: WorldLike, on_view: ViewCallback | None, start: float
    ) -> None:
        self.episode = episode
        self.cfg = episode.config
        self.world = world
        self.on_view = on_view
        self.start = start
        self.planner = episode.make_planner(world)
        self.vmap = core.VoxelMap(self.cfg.voxel_size_m)
        self.views: list[ViewRecord] = []
        self.images: list[npt.NDArray[np.uint8]] = []
        self.points: FloatArray = np.zeros((0, 3))
        self.spheres: list[Any] = []
        self.n_moves = 0

    def run(self) -> EpisodeResult:
        position, rotation = self.world.camera_pose()
        request = ViewRequest(
            position=np.asarray(position, dtype=np.float64),
            world_from_camera=np.asarray(rotation, dtype=np.float64),
            target=np.asarray(position, dtype=np.float64)
            + self.cfg.planner.random_target_distance_m * np.asarray(rotation)[:, 2],
        )
        self._scan_and_record(request, "start", {}, (0.0, 0.0))
        stop_reason = self._loop()
        return self._result(stop_reason)

    def _loop(self) -> str:
        attempts = 0
        while True:
            limit = self.cfg.max_views if self.cfg.max_views is not None else SAFETY_MAX_MOVES
            if self.n_moves >= limit:
                return "max_views" if self.cfg.max_views is not None else "safety cap"
            if attempts >= self.cfg.max_attempts:
                return "safety cap"
            times: dict[str, float] = {}
            with _timer(times, "selection_ms"):
                request = self.planner.next_view(self._state())
            if request is None:
                return "planner"
            attempts += 1
            move = self.world.move_camera_to(request.position, request.world_from_camera)
            times["ik_ms"] = float(move.ik_ms)
            times["motion_ms"] = float(move.motion_ms)
            if move.success:
                self.n_moves += 1
                errors = (
                    float(getattr(move, "position_error_m", float("nan"))),
                    float(getattr(move, "angle_error_rad", float("nan"))),
                )
                self._scan_and_record(request, "move", times, errors)
            else:
                self.planner.mark_unreachable(request)
                self._record(request, "move", times, reached=False, reason=str(move.reason))

    def _state(self) -> PlannerState:
        position, rotation = self.world.camera_pose()
        return PlannerState(
            points=self.points,
            spheres=self.spheres,
            camera_position=np.asarray(position, dtype=np.float64),
            camera_world_from_camera=np.asarray(rotation, dtype=np.float64),
            n_moves=self.n_moves,
        )

    def _scan_and_record(
        self,
        request: ViewRequest,
        kind: str,
        times: dict[str, float],
        errors: tuple[float, float],
    ) -> None:
        before = self.vmap.n_occupied
        scan = _timed_scan(self.world, times)
        points = np.ascontiguousarray(scan.points_in_world, dtype=np.float64).reshape(-1, 3)
        origin = np.asarray(scan.sensor_origin_in_world, dtype=np.float64)
        with _timer(times, "integration_ms"):
            self.vmap.insert_scan(points, origin, max_range_m=self.episode.scene.camera.far_m)
        with _timer(times, "fitting_ms"):
            self._fit()
        if self.cfg.keep_images:
            self.images.append(np.asarray(scan.frame.rgb, dtype=np.uint8))
        self._record(
            request,
            kind,
            times,
            reached=True,
            reason="ok",
            n_raw_points=len(points),
            n_points_added=self.vmap.n_occupied - before,
            errors=errors,
        )

    def _fit(self) -> None:
        self.points = np.ascontiguousarray(self.vmap.occupied_point_means(), dtype=np.float64)
        self.spheres = list(
            core.fit_spheres(
                self.points, radius_range_m=self.cfg.radius_range_m, seed=self.cfg.seed
            )
        )

    def _record(
        self,
        request: ViewRequest,
        kind: str,
        times: dict[str, float],
        *,
        reached: bool,
        reason: str,
        n_raw_points: int = 0,
        n_points_added: int = 0,
        errors: tuple[float, float] = (float("nan"), float("nan")),
    ) -> None:
        record = ViewRecord(
            index=len(self.views),
            kind=kind,
            camera_position=np.asarray(request.position, dtype=np.float64).copy(),
            camera_world_from_camera=np.asarray(request.world_from_camera, dtype=np.float64).copy(),
            camera_target=np.asarray(request.target, dtype=np.float64).copy(),
            apple=request.apple,
            bin=request.bin,
            clamped=request.clamped,
            reached=reached,
            reason=reason,
            n_raw_points=n_raw_points,
            n_points_added=n_points_added,
            n_occupied=int(self.vmap.n_occupied),
            n_spheres=len(self.spheres),
            times=StageTimes(**times),
            position_error_m=errors[0],
            angle_error_rad=errors[1],
        )
        self.views.append(record)
        if self.on_view is not None:
            self.on_view(record)

    def _result(self, stop_reason: str) -> EpisodeResult:
        return EpisodeResult(
            scene=self.episode.scene,
            planner=_planner_name(self.planner),
            config=self.cfg,
            views=tuple(self.views),
            apples=tuple(estimates(self.points, self.spheres, self.episode.scene.robot_base)),
            points=self.points,
            labels=_labels(self.spheres, len(self.points)),
            voxel_map=self.vmap,
            images=tuple(self.images),
            stop_reason=stop_reason,
            wall_ms=1000.0 * (time.perf_counter() - self.start),
        )


def _timed_scan(world: WorldLike, times: dict[str, float]) -> ScanLike:
    """Scan, booking render and perception separately when the world allows it.

    An :class:`applenbv.world.World` is split into :meth:`World.render` and
    :meth:`World.perceive` (together exactly :meth:`World.scan`); any other world's
    :meth:`scan` is booked as render.
    """
    from applenbv.world import World

    if not isinstance(world, World):
        with _timer(times, "render_ms"):
            return world.scan()
    with _timer(times, "render_ms"):
        frame = world.render()
    with _timer(times, "perception_ms"):
        return world.perceive(frame)


def _planner_name(planner: Planner) -> str:
    return str(getattr(planner, "name", type(planner).__name__))


def _labels(spheres: Sequence[Any], n_points: int) -> npt.NDArray[np.int64]:
    """Per-point sphere index (-1 for outliers)."""
    labels = np.full(n_points, -1, dtype=np.int64)
    for i, sphere in enumerate(spheres):
        labels[np.asarray(sphere.inlier_indices, dtype=np.int64)] = i
    return labels


def estimates(
    points: FloatArray, spheres: Sequence[Any], robot_base: Sequence[float]
) -> list[AppleEstimate]:
    """The fitted apples with their inlier counts and bin counts.

    Parameters
    ----------
    points : numpy.ndarray
        ``(N, 3)`` the fitter's input.
    spheres : sequence of Sphere
        Fitted spheres (inlier indices into ``points``).
    robot_base : sequence of float
        ``(3,)`` robot base; bins face it.

    Returns
    -------
    list of AppleEstimate
        One per sphere, same order.
    """
    toward = np.asarray(robot_base, dtype=np.float64)
    out = []
    for sphere in spheres:
        inliers = np.asarray(sphere.inlier_indices, dtype=np.int64)
        center = np.asarray(sphere.center, dtype=np.float64)
        out.append(
            AppleEstimate(
                center=center,
                radius=float(sphere.radius),
                n_points=len(inliers),
                rms_m=float(sphere.rms_m),
                bin_counts=np.asarray(
                    core.bin_counts(points[inliers], center, toward), dtype=np.int64
                ),
            )
        )
    return out


def run_episode(
    scene: Scene,
    planner: str | Planner = "nbv",
    *,
    max_views: int | None = None,
    seed: int = 0,
    voxel_size_m: float = 0.01,
    gui: bool = False,
    planner_config: PlannerConfig | None = None,
    keep_images: bool = True,
    on_view: ViewCallback | None = None,
    world: WorldLike | None = None,
) -> EpisodeResult:
    """Run one NBV episode (see :class:`Episode`).

    Parameters
    ----------
    scene : Scene
        The scene (its camera is used).
    planner : str or Planner
        Planner name (``"nbv"``, ``"random"``, ``"random-view"``, ``"control"`` or a registered
        one) or an instance.
    max_views : int or None
        Moves after the start scan; ``None`` until the planner stops.
    seed : int
        Seed of the world, the planner and the fitter.
    voxel_size_m : float
        Map voxel size (m).
    gui : bool
        Open PyBullet's GUI.
    planner_config : PlannerConfig, optional
        Reach model and rules.
    keep_images : bool
        Keep each scan's RGB image.
    on_view : callable, optional
        Progress callback, called with each :class:`ViewRecord`.
    world : WorldLike, optional
        A ready world to drive.

    Returns
    -------
    EpisodeResult
        Views, map, fitted apples, images.
    """
    config = EpisodeConfig(
        max_views=max_views,
        seed=seed,
        voxel_size_m=voxel_size_m,
        keep_images=keep_images,
        planner=planner_config or PlannerConfig(),
    )
    return Episode(scene, planner, config=config, gui=gui, world=world).run(on_view)


def with_camera_size(scene: Scene, width: int, height: int) -> Scene:
    """A copy of ``scene`` whose camera renders ``width`` x ``height`` images (same FOV)."""
    return replace(scene, camera=replace(scene.camera, width=width, height=height))
