"""The NBV episode: scan, integrate, fit, plan, move, repeat.

One episode puts the robot at its home pose (the world's start pose; see
:mod:`applenbv.world.robot`), takes a scan at rest and hands it to an
:class:`~applenbv.pipeline.Estimator` (map, fit, planner); the arm moves to the view the
planner asks for (IK and a collision-free motion), scans again, and so on until the planner says
stop or ``max_views`` moves were made. A view the arm cannot reach is handed back to the planner
(:meth:`~applenbv.planners.Planner.mark_unreachable`) and the next one is asked for: an episode
never dies on a failed view. Every view (reached or not) is recorded
(:class:`~applenbv.records.ViewRecord`) with its pose, the points it added and the time of each
stage (:data:`~applenbv.records.STAGES`).

Moves are planned against what the robot perceived (:meth:`~applenbv.pipeline.Estimator.
perceived_obstacles`: every occupied voxel of the map and the fitted apples, padded); the world
reports the contacts the executed path made with the true world (``true_collisions`` of each
view record), and the episode goes on. ``planning_world="true"`` plans against the world's own
truth instead (the control scan, an oracle, does).

The episode reads the world's ground truth (:meth:`WorldLike.ground_truth`) only to hand it to a
planner registered with ``needs_ground_truth=True`` (the ``control``) and to store it in the
result for the metrics; no other planner, and nothing in the estimate, sees it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from applenbv._core import VoxelMap
from applenbv.geometry import FloatArray, IntArray
from applenbv.pipeline import DEFAULT_RADIUS_RANGE_M, AppleEstimate, Estimator
from applenbv.planners.base import (
    MotionSafetyConfig,
    Planner,
    PlannerConfig,
    PlannerContext,
    PlanningAttempt,
    ViewRequest,
    make_planner,
    motion_safety_of,
    planner_config_type,
    planner_needs_ground_truth,
)
from applenbv.protocols import MoveLike, PerceivedObstacles, ScanLike, WorldLike
from applenbv.records import STAGES, StageTimes, ViewRecord
from applenbv.truth import GroundTruth

if TYPE_CHECKING:
    from applenbv.world.scene import Scene

#: Default width of the 95 % diameter interval below which the confident stop counts an apple
#: as sized (m). The interval carries the fit's caliper shape term ``1.96 · κ · D`` on each side
#: (κ = 0.0225: about 6.6 mm of width at D = 75 mm, which more views do not remove), so the
#: threshold sits above it: 8.5 mm is the smallest width on a 0.5 mm grid that saved 30 % of
#: the moves when the stop was replayed on suite:orchard-wide's 6-move prefixes (chosen there,
#: not on suite:orchard, where ``docs/results/orchard-stop`` measures it).
DEFAULT_CONFIDENT_WIDTH_M = 0.0085

__all__ = [
    "DEFAULT_CONFIDENT_WIDTH_M",
    "SAFETY_MAX_ATTEMPTS",
    "SAFETY_MAX_MOVES",
    "STAGES",
    "Episode",
    "EpisodeConfig",
    "EpisodeResult",
    "StageTimes",
    "ViewCallback",
    "ViewObserver",
    "ViewRecord",
    "run_episode",
    "with_camera_size",
]

#: Moves an episode makes at most when neither the planner nor ``max_views`` stops it.
SAFETY_MAX_MOVES = 200
#: View requests an episode makes at most (reached or not).
SAFETY_MAX_ATTEMPTS = 1000


@dataclass(frozen=True)
class EpisodeConfig:
    """Settings of one episode.

    Attributes
    ----------
    max_views : int or None
        Moves after the start scan; ``None`` (default) runs until the planner stops (at most
        :data:`SAFETY_MAX_MOVES`).
    seed : int
        Seed of the world (noise, IK restarts), the planner and the fitter; default 0.
    voxel_size_m : float
        Voxel size of the map (m), default 0.01.
    radius_range_m : tuple of float
        Radius gate of the sphere fitter (m), default (0.025, 0.06).
    max_attempts : int
        View requests at most, reached or not (default :data:`SAFETY_MAX_ATTEMPTS`).
    keep_images : bool
        Keep the RGB image of every scan in the result (default True).
    planner_config : PlannerConfig or None
        The planner's settings, of the type registered with it (``None``: its defaults). Only
        the planner reads it.
    planning_world : {"perceived", "true"}
        What the arm's moves are planned against: what the robot perceived (default) or the
        world's truth (oracles only).
    stop : {"planner", "confident"}
        When the episode ends before ``max_views``: when the planner has no view left
        (``"planner"``, default), or also as soon as every detected apple's 95 % diameter
        interval is narrower than ``confident_width_m`` (``"confident"``; stop reason
        ``"confident"``). The planner's own stop (no candidate view gains enough, or every bin
        seen) applies either way, so "confident" can only end an episode earlier.
    confident_width_m : float
        Width of the 95 % diameter interval (high - low) below which an apple counts as sized
        (m), default :data:`DEFAULT_CONFIDENT_WIDTH_M` (8.5 mm). It must exceed the floor the
        fit's caliper shape term puts under every interval (``2 · 1.96 · κ · D``, 6.6 mm for a
        75 mm apple at the default κ = 0.0225), or the rule never fires.
    """

    max_views: int | None = None
    seed: int = 0
    voxel_size_m: float = 0.01
    radius_range_m: tuple[float, float] = DEFAULT_RADIUS_RANGE_M
    max_attempts: int = SAFETY_MAX_ATTEMPTS
    keep_images: bool = True
    planner_config: PlannerConfig | None = None
    planning_world: Literal["perceived", "true"] = "perceived"
    stop: Literal["planner", "confident"] = "planner"
    confident_width_m: float = DEFAULT_CONFIDENT_WIDTH_M

    def __post_init__(self) -> None:
        """Check the values."""
        if self.max_views is not None and (isinstance(self.max_views, bool) or self.max_views < 0):
            raise ValueError(f"max_views must be a non-negative int or None, got {self.max_views}")
        if isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {self.seed!r}")
        if not self.voxel_size_m > 0.0:
            raise ValueError(f"voxel_size_m must be positive, got {self.voxel_size_m}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")
        if self.planning_world not in ("perceived", "true"):
            raise ValueError(
                f"planning_world must be 'perceived' or 'true', got {self.planning_world!r}"
            )
        if self.stop not in ("planner", "confident"):
            raise ValueError(f"stop must be 'planner' or 'confident', got {self.stop!r}")
        if not (math.isfinite(self.confident_width_m) and self.confident_width_m > 0.0):
            raise ValueError(
                f"confident_width_m must be a finite number > 0, got {self.confident_width_m!r}"
            )
        if self.planner_config is not None and not isinstance(self.planner_config, PlannerConfig):
            raise ValueError(
                "planner_config must be a PlannerConfig (e.g. NbvConfig) or None, got "
                f"{type(self.planner_config).__name__}"
            )


@dataclass(frozen=True, eq=False)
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
        The final estimated apples, in the fitter's order.
    points : numpy.ndarray
        ``(N, 3)`` the final fitter input (apple voxels' point means, sorted by key).
    labels : numpy.ndarray
        ``(N,)`` sphere index of each point, -1 for outliers.
    voxel_map : VoxelMap
        The final map.
    images : tuple of numpy.ndarray
        RGB image of every reached view, in order (empty if not kept).
    stop_reason : str
        ``"planner"``, ``"confident"``, ``"max_views"`` or ``"safety cap"``.
    wall_ms : float
        Wall time of the whole episode (ms), world start-up included.
    ground_truth : GroundTruth
        The world's truth, for the metrics (read after the loop).
    """

    scene: Scene
    planner: str
    config: EpisodeConfig
    views: tuple[ViewRecord, ...]
    apples: tuple[AppleEstimate, ...]
    points: FloatArray
    labels: IntArray
    voxel_map: VoxelMap
    images: tuple[npt.NDArray[np.uint8], ...]
    stop_reason: str
    wall_ms: float
    ground_truth: GroundTruth

    @property
    def n_moves(self) -> int:
        """Reached moves after the start scan."""
        return sum(1 for v in self.views if v.kind == "move" and v.reached)

    @property
    def reached_views(self) -> list[ViewRecord]:
        """The views that produced a scan (the start scan included)."""
        return [v for v in self.views if v.reached]

    @property
    def true_collisions(self) -> int:
        """Contacts with the true world over every move of the episode."""
        return sum(v.true_collisions for v in self.views)


#: Called with each :class:`ViewRecord` as soon as it is complete (progress output).
ViewCallback = Callable[[ViewRecord], None]
#: Called after each view with its record, its scan (``None`` for a failed move) and the
#: estimator after the scan (``--record DIR``, a Rerun logger, the sweeps' per-move metrics).
ViewObserver = Callable[[ViewRecord, ScanLike | None, Estimator], None]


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
        then does not close it). Any frame type: the episode hands back to
        :meth:`WorldLike.perceive` what :meth:`WorldLike.render` gave it.
    """

    def __init__(
        self,
        scene: Scene,
        planner: str | Planner,
        *,
        config: EpisodeConfig | None = None,
        gui: bool = False,
        world: WorldLike[Any] | None = None,
    ) -> None:
        self.scene = scene
        self.config = config or EpisodeConfig()
        self._planner_spec = planner
        self._gui = gui
        self._world = world

    def run(
        self, on_view: ViewCallback | None = None, *, observer: ViewObserver | None = None
    ) -> EpisodeResult:
        """Run the episode to its end.

        Parameters
        ----------
        on_view : callable, optional
            Called with each :class:`ViewRecord` as soon as it is complete.
        observer : callable, optional
            Called after each view with the record, its scan and the estimator.

        Returns
        -------
        EpisodeResult
            The views, the final map, the estimated apples and the images.
        """
        start = time.perf_counter()
        world = self._world if self._world is not None else self._make_world()
        try:
            return _Runner(self, world, on_view, observer, start).run()
        finally:
            if self._world is None:
                world.close()

    def _make_world(self) -> WorldLike[Any]:
        # Imported here: PyBullet loads only when an episode builds its own simulated world
        # (a test double, a recorded world or the ROS node never load it).
        from applenbv.world.sim import World

        world: WorldLike[Any] = World(self.scene, gui=self._gui, seed=self.config.seed)
        return world

    @property
    def motion_safety(self) -> MotionSafetyConfig:
        """How the moves of this episode treat never-observed space: the ``safety`` of the
        planner's config (:attr:`EpisodeConfig.planner_config`, else the registered type's
        defaults); the defaults of :class:`MotionSafetyConfig` for a planner instance or a
        config without one."""
        config: object = self.config.planner_config
        if config is None and isinstance(self._planner_spec, str):
            config = planner_config_type(self._planner_spec)()
        return motion_safety_of(config)

    def make_planner(self, world: WorldLike[Any]) -> Planner:
        """The planner of this episode, built with the world's start pose.

        Only a planner registered with ``needs_ground_truth=True`` is given the world's truth.
        """
        if not isinstance(self._planner_spec, str):
            return self._planner_spec
        position, rotation = world.camera_pose()
        context = PlannerContext(
            robot_base=np.asarray(self.scene.robot_base, dtype=np.float64),
            start_position=np.asarray(position, dtype=np.float64),
            start_world_from_camera=np.asarray(rotation, dtype=np.float64),
            seed=self.config.seed,
            hfov_rad=float(self.scene.camera.hfov_rad),
            image_aspect=self.scene.camera.height / self.scene.camera.width,
            far_m=float(self.scene.camera.far_m),
            voxel_size_m=self.config.voxel_size_m,
        )
        truth = world.ground_truth() if planner_needs_ground_truth(self._planner_spec) else None
        return make_planner(
            self._planner_spec, context, self.config.planner_config, ground_truth=truth
        )


class _Runner:
    """The loop of one episode (state kept here so that each step is a small method)."""

    def __init__(
        self,
        episode: Episode,
        world: WorldLike[Any],
        on_view: ViewCallback | None,
        observer: ViewObserver | None,
        start: float,
    ) -> None:
        self.episode = episode
        self.cfg = episode.config
        self.world = world
        self.on_view = on_view
        self.observer = observer
        self.start = start
        self.planner = episode.make_planner(world)
        self.estimator = Estimator(
            self.cfg.voxel_size_m,
            radius_range_m=self.cfg.radius_range_m,
            seed=self.cfg.seed,
            max_range_m=episode.scene.camera.far_m,
            robot_base=episode.scene.robot_base,
            planner=self.planner,
        )
        self.views: list[ViewRecord] = []
        self.images: list[npt.NDArray[np.uint8]] = []
        self.n_moves = 0
        # The perceived obstacles of the current map per (canopy margin, voxel padding): the
        # map and the fitted spheres change only with a scan, so the attempts between two
        # scans (failed moves, then the next view) plan against one object, which also lets
        # the world keep the checker it built from it (cleared by _scan_and_record).
        self._obstacles: dict[tuple[float | None, float], PerceivedObstacles] = {}

    def run(self) -> EpisodeResult:
        position, rotation = self.world.camera_pose()
        request = ViewRequest(
            position=np.asarray(position, dtype=np.float64),
            world_from_camera=np.asarray(rotation, dtype=np.float64),
        )
        self._scan_and_record(request, "start", {}, (0.0, 0.0))
        stop_reason = self._loop()
        return self._result(stop_reason)

    def _confident(self) -> bool:
        """Whether every detected apple's 95 % diameter interval is narrower than the
        threshold (at least one apple detected; an apple without an interval is not sized)."""
        estimates = self.estimator.estimates()
        return bool(estimates) and all(
            e.diameter_ci_m is not None
            and e.diameter_ci_m[1] - e.diameter_ci_m[0] < self.cfg.confident_width_m
            for e in estimates
        )

    def _loop(self) -> str:
        attempts = 0
        while True:
            limit = self.cfg.max_views if self.cfg.max_views is not None else SAFETY_MAX_MOVES
            if self.n_moves >= limit:
                return "max_views" if self.cfg.max_views is not None else "safety cap"
            if attempts >= self.cfg.max_attempts:
                return "safety cap"
            if self.cfg.stop == "confident" and self._confident():
                return "confident"
            times: dict[str, float] = {}
            selection_start = time.perf_counter()
            position, rotation = self.world.camera_pose()
            request = self.estimator.next_view(position, rotation)
            times["selection_ms"] = 1000.0 * (time.perf_counter() - selection_start)
            if request is None:
                return "planner"
            attempts += 1
            move, attempt = self._move_to(request, times)
            if move.success:
                self.n_moves += 1
                errors = (float(move.position_error_m), float(move.angle_error_rad))
                self._scan_and_record(
                    request, "move", times, errors, int(move.true_collisions), attempt
                )
            else:
                self.estimator.mark_unreachable(request)
                record = self._record(
                    request, "move", times, reached=False, reason=move.reason, attempt=attempt
                )
                self._notify(record, None)

    def _move_to(
        self, request: ViewRequest, times: dict[str, float]
    ) -> tuple[MoveLike, PlanningAttempt]:
        """Move to ``request``: planned against the perceived world in each planning world of
        the motion safety (:attr:`MotionSafetyConfig.planning_attempts`) in turn until one
        finds a way, or against the true world. Returns the last move and its attempt; adds
        the obstacle, IK, motion and contact times of every attempt to ``times``."""
        safety = self.episode.motion_safety
        perceived = self.cfg.planning_world == "perceived"
        attempts = safety.planning_attempts if perceived else (PlanningAttempt(None),)
        for stage in ("obstacles_ms", "ik_ms", "motion_ms", "contacts_ms"):
            times[stage] = 0.0
        ends = None
        for attempt in attempts:
            margin = attempt.margin_m
            obstacles_start = time.perf_counter()
            obstacles = None
            if perceived and attempt.ends_exempt_m is not None and margin is not None:
                if ends is None:  # the path's ends: where the camera is and where it goes
                    ends = np.array([self.world.camera_pose()[0], request.position], np.float64)
                obstacles = self.estimator.perceived_obstacles(
                    unknown_margin_m=safety.canopy_margin_m,
                    voxel_padding_m=safety.voxel_padding_m,
                    exempt_ends=(margin, ends, attempt.ends_exempt_m),
                )
            elif perceived:
                obstacles = self._perceived_obstacles(margin, safety.voxel_padding_m)
            perceived_ms = 1000.0 * (time.perf_counter() - obstacles_start)
            move: MoveLike = self.world.move_camera_to(
                request.position,
                request.world_from_camera,
                planning_world=obstacles,
                planning_checks=safety.planning_checks_for(margin),
            )
            # a world that does not report the optional stage times counts them as 0
            times["obstacles_ms"] += perceived_ms + float(getattr(move, "obstacles_ms", 0.0))
            times["ik_ms"] += float(move.ik_ms)
            times["motion_ms"] += float(move.motion_ms)
            times["contacts_ms"] += float(getattr(move, "contacts_ms", 0.0))
            if move.success:
                break
        return move, attempt

    def _perceived_obstacles(self, margin: float | None, padding_m: float) -> PerceivedObstacles:
        """The estimator's perceived obstacles with unseen-canopy margin ``margin`` and voxel
        padding ``padding_m``, built once per scan (the same object until the next one)."""
        obstacles = self._obstacles.get((margin, padding_m))
        if obstacles is None:
            obstacles = self.estimator.perceived_obstacles(
                unknown_margin_m=margin, voxel_padding_m=padding_m
            )
            self._obstacles[(margin, padding_m)] = obstacles
        return obstacles

    def _scan_and_record(
        self,
        request: ViewRequest,
        kind: str,
        times: dict[str, float],
        errors: tuple[float, float],
        true_collisions: int = 0,
        attempt: PlanningAttempt | None = None,
    ) -> None:
        render_start = time.perf_counter()
        frame = self.world.render()
        perceive_start = time.perf_counter()
        scan = self.world.perceive(frame)
        times["render_ms"] = 1000.0 * (perceive_start - render_start)
        times["perception_ms"] = 1000.0 * (time.perf_counter() - perceive_start)
        update = self.estimator.add_scan(scan)
        self._obstacles.clear()
        times["integration_ms"] = update.integration_ms
        times["fitting_ms"] = update.fitting_ms
        if self.cfg.keep_images:
            self.images.append(np.asarray(scan.frame.rgb, dtype=np.uint8))
        record = self._record(
            request,
            kind,
            times,
            reached=True,
            reason="ok",
            n_raw_points=update.n_raw_points,
            n_points_added=update.n_points_added,
            errors=errors,
            true_collisions=true_collisions,
            attempt=attempt,
        )
        self._notify(record, scan)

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
        true_collisions: int = 0,
        attempt: PlanningAttempt | None = None,
    ) -> ViewRecord:
        target = request.target
        record = ViewRecord(
            index=len(self.views),
            kind=kind,
            camera_position=np.asarray(request.position, dtype=np.float64).copy(),
            camera_world_from_camera=np.asarray(request.world_from_camera, dtype=np.float64).copy(),
            camera_target=None if target is None else np.asarray(target, dtype=np.float64).copy(),
            apple=request.apple,
            bin=request.bin,
            clamped=request.clamped,
            reached=reached,
            reason=str(reason),
            n_raw_points=n_raw_points,
            n_points_added=n_points_added,
            n_occupied=int(self.estimator.voxel_map.n_occupied),
            n_spheres=len(self.estimator.spheres),
            times=StageTimes(**times),
            position_error_m=errors[0],
            angle_error_rad=errors[1],
            true_collisions=true_collisions,
            planning_margin_m=None if attempt is None else attempt.margin_m,
            planning_ends_exempt_m=None if attempt is None else attempt.ends_exempt_m,
        )
        self.views.append(record)
        return record

    def _notify(self, record: ViewRecord, scan: ScanLike | None) -> None:
        if self.on_view is not None:
            self.on_view(record)
        if self.observer is not None:
            self.observer(record, scan, self.estimator)

    def _result(self, stop_reason: str) -> EpisodeResult:
        estimator = self.estimator
        return EpisodeResult(
            scene=self.episode.scene,
            planner=str(self.planner.name),
            config=self.cfg,
            views=tuple(self.views),
            apples=tuple(estimator.estimates()),
            points=estimator.points,
            labels=estimator.point_labels(),
            voxel_map=estimator.voxel_map,
            images=tuple(self.images),
            stop_reason=stop_reason,
            wall_ms=1000.0 * (time.perf_counter() - self.start),
            ground_truth=self.world.ground_truth(),
        )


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
    observer: ViewObserver | None = None,
    world: WorldLike[Any] | None = None,
    stop: Literal["planner", "confident"] = "planner",
    confident_width_m: float = DEFAULT_CONFIDENT_WIDTH_M,
) -> EpisodeResult:
    """Run one NBV episode (see :class:`Episode`).

    Parameters
    ----------
    scene : Scene
        The scene (its camera is used).
    planner : str or Planner
        Planner name (``"nbv"``, ``"random"``, ``"random-view"``, ``"nbv-gain"``,
        ``"control"`` or a registered one) or an instance.
    max_views : int or None
        Moves after the start scan; ``None`` until the planner stops.
    seed : int
        Seed of the world, the planner and the fitter.
    voxel_size_m : float
        Map voxel size (m).
    gui : bool
        Open PyBullet's GUI.
    planner_config : PlannerConfig, optional
        The planner's settings (of its registered type; default: its defaults).
    keep_images : bool
        Keep each scan's RGB image.
    on_view : callable, optional
        Progress callback, called with each :class:`ViewRecord`.
    observer : callable, optional
        Called after each view with the record, the scan and the estimator.
    world : WorldLike, optional
        A ready world to drive.
    stop : {"planner", "confident"}
        Stop rule (see :class:`EpisodeConfig`).
    confident_width_m : float
        Diameter-interval width of the confident stop (m).

    Returns
    -------
    EpisodeResult
        Views, map, estimated apples, images, ground truth.
    """
    config = EpisodeConfig(
        max_views=max_views,
        seed=seed,
        voxel_size_m=voxel_size_m,
        keep_images=keep_images,
        planner_config=planner_config,
        stop=stop,
        confident_width_m=confident_width_m,
    )
    return Episode(scene, planner, config=config, gui=gui, world=world).run(
        on_view, observer=observer
    )


def with_camera_size(scene: Scene, width: int, height: int) -> Scene:
    """A copy of ``scene`` whose camera renders ``width`` x ``height`` images (same FOV)."""
    return replace(scene, camera=replace(scene.camera, width=width, height=height))
