"""Where the arm's true contacts were, seen from the map it planned with.

A move is planned against what the robot perceived
(:meth:`applenbv.pipeline.Estimator.perceived_obstacles`); the simulator then checks the executed
path against the true world and counts the contacts (``collisions``). This module says *why* a
contact was not avoided: it replays episodes and, for every true contact, finds the part of the
touched body that the arm's collision shapes overlap along the path, and reads those points in
the map as it was when the move was planned (never-observed, observed free or occupied, and how
far from the nearest occupied voxel, the distance the unseen-canopy rule of
:class:`~applenbv.planners.base.MotionSafetyConfig` works on)::

    python -m applenbv.experiment.contacts --scenes suite:orchard/1,suite:orchard/19 \\
        --planner nbv --views 6 --json contacts.json [--workers 2] [--planner-option KEY=VALUE ...]

This is a diagnosis of the simulator's contacts (it reads the truth), not part of any estimate.

How a contact is located
    The touched body is sampled: a branch along its axis every 2 mm, an apple on its bounding
    sphere (2000 points). The path is densified at the true check's step
    (:data:`~applenbv.world.robot.collision.TRUE_CHECK_STEP_RAD`) and a sample counts as touched
    where it lies within the body's radius (0 for an apple's surface) plus a shape's radius of
    that shape's segment (capsules and cylinders by their axis; the camera box by the segment
    through its centre and the half-diagonal of its face): a slight over-estimate of the contact
    region, never an under-estimate for the capsules.

Where the touched points lay in the earlier views
    Each touched sample is also read in the frames of the scans made before the move (the
    frames the map was built from): *outside every view* when no frame's image holds it (behind
    the camera or off the image: no ray of the sensor ever went there), *behind a surface* when
    some frame's image holds it and every such frame measured a depth nearer than the sample's
    by more than a voxel at its pixel (something in front hid it), and *in open view* otherwise
    (a frame looked at it and measured nothing in front: no return, a return beyond it, or
    beyond the map's range). The first asks for views of the space around the tree, the second
    for a margin behind what was seen.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from applenbv._core import VoxelMap
from applenbv.episode import EpisodeConfig, run_episode
from applenbv.experiment.diagnosis import run_in_order, write_document
from applenbv.geometry import FloatArray
from applenbv.pipeline import Estimator
from applenbv.planners import planner_config_type, planner_names
from applenbv.planners.options import parse_option, with_options
from applenbv.protocols import ScanLike
from applenbv.world.camera import Frame, pixels_of
from applenbv.world.robot.collision import TRUE_CHECK_STEP_RAD
from applenbv.world.robot.motion import interpolate
from applenbv.world.sim import World
from applenbv.world.specs import resolve_scene

__all__ = [
    "ContactReport",
    "EpisodeContacts",
    "contact_summary",
    "diagnose_episode",
    "locate_contact",
    "main",
    "view_classes",
]

#: Spacing (m) of the samples along a branch's axis.
BRANCH_STEP_M = 0.002
#: Samples on an apple's bounding sphere.
APPLE_SAMPLES = 2000


@dataclass(frozen=True)
class ContactReport:
    """One true contact of one move, located in the map the move was planned with.

    Attributes
    ----------
    move : int
        The move's number in the episode (1 = the first move after the start scan; failed
        moves are not counted).
    label : str
        The touched body, ``"branch <j>"`` or ``"apple <i>"`` (scene order).
    body_radius_m : float
        The branch's radius, or the apple's bounding radius (m).
    links : list of str
        The arm links whose shapes touch the body somewhere on the path.
    path_fraction : float or None
        Where along the densified path the first touch is (0 = start, 1 = goal); None if the
        sampling found no touched point (a graze thinner than the samples).
    n_points : int
        Touched samples (distinct, rounded to 0.1 mm).
    n_unknown, n_free, n_occupied : int
        The touched samples' cells in the map at planning time: never observed, observed free,
        occupied.
    occupied_distance_min_m, occupied_distance_median_m : float or None
        Distance (m) from the touched samples to the nearest occupied voxel centre of that map
        (min and median); None for a map without occupied voxels or no touched sample.
    n_outside_views, n_behind_surfaces, n_in_open_view : int
        The touched samples outside every earlier frame's image, behind a measured surface in
        every frame that holds them, and the rest (module docs); they add up to ``n_points``.
    centroid_m : list of float or None
        Mean of the touched samples (world, m); None without a touched sample.
    """

    move: int
    label: str
    body_radius_m: float
    links: list[str]
    path_fraction: float | None
    n_points: int
    n_unknown: int
    n_free: int
    n_occupied: int
    occupied_distance_min_m: float | None
    occupied_distance_median_m: float | None
    n_outside_views: int = 0
    n_behind_surfaces: int = 0
    n_in_open_view: int = 0
    centroid_m: list[float] | None = None


@dataclass
class EpisodeContacts:
    """The contacts of one replayed episode.

    Attributes
    ----------
    scene : str
        The scene spec.
    planner : str
        The planner.
    seed : int
        The episode's seed.
    n_moves : int
        Moves made.
    collisions : int
        True contacts counted by the episode (one per body per move).
    contacts : list of ContactReport
        Each contact, located.
    """

    scene: str
    planner: str
    seed: int
    n_moves: int = 0
    collisions: int = 0
    contacts: list[ContactReport] = field(default_factory=list)


def _segment_distance(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    distance: FloatArray = np.linalg.norm(points - (a + t[:, None] * ab), axis=1)
    return distance


def _body_samples(world: World, label: str) -> tuple[FloatArray, float, float]:
    """Samples of the body, the reach added to each shape radius, and the body's radius."""
    kind, _, index = label.partition(" ")
    j = int(index)
    if kind == "branch":
        branch = world.scene.branches[j]
        a, b = np.asarray(branch.start, float), np.asarray(branch.end, float)
        n = max(2, math.ceil(float(np.linalg.norm(b - a)) / BRANCH_STEP_M) + 1)
        samples = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        return samples, float(branch.radius), float(branch.radius)
    apple = world.scene.apples[j]
    directions = np.random.default_rng(0).normal(size=(APPLE_SAMPLES, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    radius = float(apple.bounding_radius_m)
    return np.asarray(apple.center, float) + radius * directions, 0.0, radius


def view_classes(
    points: ArrayLike, frames: Sequence[Frame], depth_tolerance_m: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """For ``(N, 3)`` world points and the frames of earlier scans: whether each point lies in
    some frame's image (in front of the camera, its nearest pixel inside the image), and whether
    it is *behind a surface*: in some frame's image and, in every frame whose image holds it,
    farther (z-depth) than the depth measured at its pixel by more than ``depth_tolerance_m``
    (module docs)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    in_view = np.zeros(len(points), dtype=bool)
    hidden_everywhere = np.ones(len(points), dtype=bool)
    for frame in frames:
        u, v, z, seen = pixels_of(
            points, frame.world_from_camera, frame.intrinsics, frame.depth_m.shape
        )
        measured = np.full(len(points), np.nan)
        measured[seen] = frame.depth_m[v[seen], u[seen]]
        hidden = seen & np.isfinite(measured) & (measured < z - depth_tolerance_m)
        in_view |= seen
        hidden_everywhere &= ~seen | hidden
    return in_view, in_view & hidden_everywhere


def locate_contact(
    world: World,
    path: FloatArray,
    label: str,
    voxel_map: VoxelMap,
    move: int,
    views: Sequence[Frame] = (),
) -> ContactReport:
    """Locate one true contact of ``path`` (module docs) in ``voxel_map`` (the map the move
    was planned with) and in ``views`` (the frames of the scans made before the move; none:
    every point is outside every view)."""
    robot = world.robot
    names = list(robot.link_names)
    samples, reach, body_radius = _body_samples(world, label)
    dense = interpolate(np.asarray(path, dtype=np.float64), TRUE_CHECK_STEP_RAD)
    touched: list[FloatArray] = []
    links: set[str] = set()
    first: int | None = None
    for row, q in enumerate(dense):
        frames = robot.all_link_frames(q)
        for shape in robot.shapes:
            frame = frames[names.index(shape.link)]
            p0 = frame[:3, :3] @ np.asarray(shape.p0) + frame[:3, 3]
            p1 = frame[:3, :3] @ np.asarray(shape.p1) + frame[:3, 3]
            radius = shape.radius if shape.kind != "box" else math.hypot(*shape.half_xy_m)
            inside = _segment_distance(samples, p0, p1) < radius + reach
            if inside.any():
                touched.append(samples[inside])
                links.add(shape.link)
                first = row if first is None else first
    fraction = None if first is None else first / max(1, len(dense) - 1)
    if not touched:
        return ContactReport(move, label, body_radius, [], fraction, 0, 0, 0, 0, None, None)
    points = np.unique(np.round(np.concatenate(touched), 4), axis=0)
    states = np.asarray(voxel_map.query(points))
    in_view, behind = view_classes(points, views, float(voxel_map.voxel_size_m))
    occupied = np.asarray(voxel_map.occupied_centers(), dtype=np.float64).reshape(-1, 3)
    d_min = d_median = None
    if len(occupied):
        distance, _ = cKDTree(occupied).query(points)
        d_min, d_median = float(distance.min()), float(np.median(distance))
    return ContactReport(
        move=move,
        label=label,
        body_radius_m=body_radius,
        links=sorted(links, key=names.index),
        path_fraction=fraction,
        n_points=len(points),
        n_unknown=int(np.sum(states == VoxelMap.UNKNOWN)),
        n_free=int(np.sum(states == VoxelMap.FREE)),
        n_occupied=int(np.sum(states == VoxelMap.OCCUPIED)),
        occupied_distance_min_m=d_min,
        occupied_distance_median_m=d_median,
        n_outside_views=int(np.sum(~in_view)),
        n_behind_surfaces=int(np.sum(behind)),
        n_in_open_view=int(np.sum(in_view & ~behind)),
        centroid_m=[round(float(c), 4) for c in points.mean(axis=0)],
    )


class _DiagnosingWorld(World):
    """The simulated world, locating each true contact in the estimator's current map (the map
    the move was planned with: the next scan comes after the move)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.estimator: Estimator | None = None
        #: The frames of the scans so far (the map's), in order.
        self.frames: list[Frame] = []
        self.report_moves = 0
        self.reports: list[ContactReport] = []

    def _true_contacts(self, path: FloatArray) -> tuple[str, ...]:
        contacts = super()._true_contacts(path)
        self.report_moves += 1
        if contacts and self.estimator is not None:
            voxel_map = self.estimator.voxel_map
            self.reports.extend(
                locate_contact(self, path, label, voxel_map, self.report_moves, self.frames)
                for label in contacts
            )
        return contacts


def diagnose_episode(
    scene: str, planner: str, *, views: int, seed: int = 0, config: EpisodeConfig | None = None
) -> EpisodeContacts:
    """Run one episode of ``planner`` on ``scene`` (a spec: ``suite:orchard/1``, ``seed``, ...)
    for ``views`` moves and locate every true contact (module docs)."""
    built = resolve_scene(scene)
    world = _DiagnosingWorld(built, seed=seed)

    def observe(record: object, scan: ScanLike | None, estimator: Estimator) -> None:
        world.estimator = estimator
        if scan is not None and isinstance(scan.frame, Frame):  # the simulator's frames
            world.frames.append(scan.frame)

    try:
        base = config if config is not None else EpisodeConfig()
        result = run_episode(
            built,
            planner,
            max_views=views,
            seed=seed,
            voxel_size_m=base.voxel_size_m,
            planner_config=base.planner_config,
            keep_images=False,
            observer=observe,
            world=world,
        )
    finally:
        world.close()
    return EpisodeContacts(
        scene=scene,
        planner=planner,
        seed=seed,
        n_moves=result.n_moves,
        collisions=result.true_collisions,
        contacts=list(world.reports),
    )


def _replay(task: tuple[int, str, str, int, int, EpisodeConfig]) -> EpisodeContacts:
    """One task of :func:`main`: ``(index, scene, planner, views, seed, config)``."""
    _, scene, planner, views, seed, config = task
    return diagnose_episode(scene, planner, views=views, seed=seed, config=config)


def contact_summary(episodes: Sequence[EpisodeContacts]) -> dict[str, object]:
    """Counts over the located contacts: how many lay wholly in never-observed space, and the
    distances from the nearest occupied voxel."""
    reports = [c for e in episodes for c in e.contacts]
    located = [c for c in reports if c.n_points]
    distances = [
        c.occupied_distance_min_m for c in located if c.occupied_distance_min_m is not None
    ]
    return {
        "episodes": len(episodes),
        "moves": sum(e.n_moves for e in episodes),
        "collisions": sum(e.collisions for e in episodes),
        "located": len(located),
        "branch_contacts": sum(c.label.startswith("branch") for c in reports),
        "apple_contacts": sum(c.label.startswith("apple") for c in reports),
        "all_points_never_observed": sum(c.n_unknown == c.n_points for c in located),
        "all_points_outside_views": sum(c.n_outside_views == c.n_points for c in located),
        "some_points_behind_surfaces": sum(c.n_behind_surfaces > 0 for c in located),
        "some_points_observed_free": sum(c.n_free > 0 for c in located),
        "some_points_occupied": sum(c.n_occupied > 0 for c in located),
        "occupied_distance_min_m": sorted(round(d, 4) for d in distances),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docs)."""
    parser = argparse.ArgumentParser(
        prog="python -m applenbv.experiment.contacts",
        description="Replay episodes and locate each true contact of the arm in the map it "
        "planned with.",
    )
    parser.add_argument("--scenes", required=True, help="comma-separated scene specs")
    parser.add_argument("--planner", default="nbv", choices=planner_names())
    parser.add_argument("--views", type=int, default=6, help="moves per episode (default 6)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--planner-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a setting of the planner's config (as applenbv experiment's, without the "
        "planner), e.g. safety.preferred_canopy_margin_m=none; repeatable",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="episodes replayed at once in local processes (default 1: in this process); the "
        "report is the same for any number",
    )
    parser.add_argument("--json", type=Path, required=True, help="output file")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    try:
        # the experiment's PLANNER:KEY=VALUE form, with this episode's planner
        parsed = [parse_option(f"{args.planner}:{text}") for text in args.planner_option]
        options = [(key, value) for _, key, value in parsed]
        planner_config = with_options(planner_config_type(args.planner)(), options)
    except ValueError as exc:
        parser.error(str(exc))
    config = EpisodeConfig(planner_config=planner_config)
    scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    tasks = [
        (i, scene, args.planner, args.views, args.seed, config) for i, scene in enumerate(scenes)
    ]
    episodes = run_in_order(
        _replay,
        tasks,
        workers=args.workers,
        failed="replaying",
        progress=lambda task, result: (
            f"{task[1]}: {result.n_moves} moves, {result.collisions} contacts"
        ),
    )
    write_document(
        args.json,
        module="applenbv.experiment.contacts",
        argv=argv,
        what="True contacts of replayed episodes, located in the map each move was planned "
        "with (applenbv.experiment.contacts).",
        summary=contact_summary(episodes),
        items=("episodes", [asdict(e) for e in episodes]),
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
