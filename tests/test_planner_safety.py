"""The motion-safety rule: never-observed canopy space is an obstacle, swept cells are empty."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest
from scipy.ndimage import distance_transform_edt

from applenbv import VoxelMap, _core
from applenbv.episode import run_episode
from applenbv.pipeline import Estimator
from applenbv.planners.base import MotionSafetyConfig, motion_safety_of
from applenbv.planners.gain import GainConfig
from applenbv.planners.nbv import NbvConfig
from applenbv.planners.random import RandomConfig
from applenbv.planners.safety import (
    UnseenCanopy,
    unknown_canopy_centers,
    unknown_canopy_centers_with_exempt_ends,
)
from applenbv.world.robot import UR5e, plan_motion
from applenbv.world.robot import collision as collision_module
from applenbv.world.robot.collision import (
    CollisionChecker,
    PerceivedWorld,
    SweptSpace,
    swept_space,
    touched_voxels,
)
from applenbv.world.specs import resolve_scene

VOXEL_M = 0.01


@pytest.fixture
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def wall_map(x_m: float = 0.5) -> VoxelMap:
    """A 1 cm map of a 20 x 20 cm wall at ``x = x_m`` seen from the origin: the rays carve the
    space in front of it, the space behind it stays unknown."""
    ys, zs = np.meshgrid(np.arange(-0.1, 0.1, 0.005), np.arange(0.4, 0.6, 0.005))
    points = np.stack([np.full(ys.size, x_m), ys.ravel(), zs.ravel()], axis=1)
    vmap = VoxelMap(VOXEL_M)
    vmap.insert_scan(points, np.array([0.0, 0.0, 0.5]), max_range_m=2.0)
    return vmap


def test_unseen_canopy_is_the_unknown_cells_within_the_margin_of_an_occupied_voxel() -> None:
    """Checked against a brute-force distance computation on the wall map."""
    vmap = wall_map()
    margin = 0.05
    cells = unknown_canopy_centers(vmap, margin)
    occupied = vmap.occupied_centers()
    keys = vmap.occupied_keys()
    lo, hi = keys.min(axis=0) - 5, keys.max(axis=0) + 5
    every = np.stack(
        np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij"),
        axis=-1,
    ).reshape(-1, 3)
    centres = (every + 0.5) * VOXEL_M
    nearest = np.array([np.min(np.linalg.norm(occupied - c, axis=1)) for c in centres[::1]])
    expected = centres[(nearest <= margin + 1e-9) & (vmap.query(centres) == VoxelMap.UNKNOWN)]
    np.testing.assert_allclose(cells, expected)
    assert len(cells) > 0
    # the point queries (a k-d tree) agree with the grid (a distance transform) on every cell
    canopy = UnseenCanopy(vmap, margin)
    box_cells = centres + np.random.default_rng(0).uniform(-0.004, 0.004, centres.shape)
    np.testing.assert_array_equal(
        canopy.contains(box_cells),
        (nearest <= margin + 1e-9) & (vmap.query(centres) == VoxelMap.UNKNOWN),
    )
    # behind the wall is unseen canopy; in front of it, on a carved ray, is not; nor far away
    inside = canopy.contains(np.array([[0.53, 0.0, 0.5], [0.47, 0.0, 0.5], [0.8, 0.0, 0.5]]))
    np.testing.assert_array_equal(inside, [True, False, False])
    assert unknown_canopy_centers(VoxelMap(VOXEL_M), 0.1).shape == (0, 3)
    with pytest.raises(ValueError, match="margin_m"):
        unknown_canopy_centers(vmap, -0.1)
    with pytest.raises(ValueError, match="margin_m"):
        UnseenCanopy(vmap, math.nan)
    with pytest.raises(ValueError, match="MAX_CANOPY_CELLS"):
        unknown_canopy_centers(vmap, 2.5)  # a 5 m cube around the wall


def test_exempt_ends_keep_the_inner_canopy_and_the_outer_one_away_from_the_ends() -> None:
    """The cells of the world with exempt ends are, set for set, the inner canopy and the outer
    canopy's cells farther than the radius from both ends (brute force), once each, in key
    order; radius 0 gives the outer canopy, a huge one the inner."""
    vmap = wall_map()
    inner, outer = unknown_canopy_centers(vmap, 0.03), unknown_canopy_centers(vmap, 0.08)
    ends = np.array([[0.45, 0.0, 0.5], [0.6, 0.05, 0.45]])
    cells = unknown_canopy_centers_with_exempt_ends(vmap, 0.03, 0.08, ends, 0.06)
    far = np.min(np.linalg.norm(outer[:, None, :] - ends[None, :, :], axis=2), axis=1) > 0.06

    def keys(c: np.ndarray) -> set[tuple[int, ...]]:
        return {tuple(k) for k in np.floor(c / VOXEL_M).astype(int)}

    assert keys(cells) == keys(inner) | keys(outer[far])
    assert len(keys(cells)) == len(cells)
    ordered = np.floor(cells / VOXEL_M).astype(int)
    assert [tuple(k) for k in ordered] == sorted(tuple(k) for k in ordered)
    assert len(inner) < len(cells) < len(outer)
    np.testing.assert_allclose(
        unknown_canopy_centers_with_exempt_ends(vmap, 0.03, 0.08, ends, 0.0), outer
    )
    np.testing.assert_allclose(
        unknown_canopy_centers_with_exempt_ends(vmap, 0.03, 0.08, ends, 10.0), inner
    )
    with pytest.raises(ValueError, match="exempt_radius_m must be a finite distance"):
        unknown_canopy_centers_with_exempt_ends(vmap, 0.03, 0.08, ends, -0.1)


def test_perceived_obstacles_hold_the_unknown_canopy_only_when_asked() -> None:
    estimator = Estimator(VOXEL_M)
    vmap = wall_map()
    estimator._map = vmap  # the wall map stands for what the scans built
    plain = estimator.perceived_obstacles()
    safe = estimator.perceived_obstacles(unknown_margin_m=0.05)
    n_occupied = vmap.n_occupied
    assert len(plain.voxel_centers_in_world) == n_occupied
    np.testing.assert_array_equal(safe.voxel_centers_in_world[:n_occupied], vmap.occupied_centers())
    np.testing.assert_array_equal(
        safe.voxel_centers_in_world[n_occupied:], unknown_canopy_centers(vmap, 0.05)
    )
    assert len(safe.voxel_centers_in_world) > n_occupied
    assert plain.voxel_size_m == VOXEL_M
    padded = estimator.perceived_obstacles(voxel_padding_m=0.01)
    assert padded.voxel_size_m == pytest.approx(VOXEL_M + 0.02)
    with pytest.raises(ValueError, match="margin_m"):
        estimator.perceived_obstacles(unknown_margin_m=-1.0)
    with pytest.raises(ValueError, match="voxel_padding_m"):
        estimator.perceived_obstacles(voxel_padding_m=math.inf)


def test_views_in_unseen_canopy_are_recognised() -> None:
    vmap = wall_map()
    canopy = UnseenCanopy(vmap, 0.1)
    looking_x = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # +z -> +x
    # behind the wall (unknown, next to it), in front of it on a carved ray, far behind it
    assert canopy.holds_view(np.array([0.56, 0.0, 0.5]), looking_x)
    assert not canopy.holds_view(np.array([0.3, 0.0, 0.5]), looking_x)
    assert not canopy.holds_view(np.array([0.8, 0.0, 0.5]), looking_x)
    # the camera on a carved ray looking down: its wrist (6 and 12 cm above it) is outside the
    # carved cone but next to the wall, so the view is refused although its camera cell is free
    looking_down = np.diag([1.0, -1.0, -1.0])
    camera = np.array([0.45, 0.0, 0.5])
    assert vmap.query(camera[None])[0] == VoxelMap.FREE
    assert vmap.query(np.array([[0.45, 0.0, 0.62]]))[0] == VoxelMap.UNKNOWN
    assert canopy.holds_view(camera, looking_down)
    assert not UnseenCanopy(VoxelMap(VOXEL_M), 0.1).holds_view(np.zeros(3), looking_x)


def test_every_view_planner_config_carries_the_rule() -> None:
    for config in (NbvConfig(), GainConfig(), RandomConfig()):
        assert config.safety == MotionSafetyConfig()
        assert motion_safety_of(config).unknown_margin_m == 0.15
    assert motion_safety_of(None) == MotionSafetyConfig()
    off = MotionSafetyConfig(unknown_is_obstacle=False)
    assert off.unknown_margin_m is None
    assert "safety" not in GainConfig(safety=off).strategy_settings()
    with pytest.raises(ValueError, match="canopy_margin_m"):
        MotionSafetyConfig(canopy_margin_m=-0.01)
    with pytest.raises(ValueError, match="voxel_padding_m"):
        MotionSafetyConfig(voxel_padding_m=math.nan)
    with pytest.raises(ValueError, match="unknown_is_obstacle"):
        MotionSafetyConfig(unknown_is_obstacle=1)  # type: ignore[arg-type]


def _patch_map(size_m: float, patches: list[tuple[float, float, float]]) -> VoxelMap:
    """A map of square 10 cm patches facing -x (centre x, y, z) seen from the origin."""
    vmap = VoxelMap(size_m)
    for x, y, z in patches:
        ys, zs = np.meshgrid(np.arange(-0.05, 0.05, 0.004) + y, np.arange(-0.05, 0.05, 0.004) + z)
        points = np.stack([np.full(ys.size, x), ys.ravel(), zs.ravel()], axis=1)
        vmap.insert_scan(points, np.array([0.0, y, z]), max_range_m=5.0)
    return vmap


def _reference_canopy(vmap: VoxelMap, margin: float) -> np.ndarray:
    """The unseen canopy by scipy's Euclidean distance transform of the occupied cells over
    a box grown by more than the margin (the rule before the core had it)."""
    keys = np.asarray(vmap.occupied_keys(), dtype=np.int64).reshape(-1, 3)
    if len(keys) == 0:
        return np.zeros((0, 3))
    size = float(vmap.voxel_size_m)
    grow = int(np.ceil(margin / size)) + 1  # a box certainly large enough
    lo = keys.min(axis=0) - grow
    dims = tuple(int(d) for d in keys.max(axis=0) + grow - lo + 1)
    empty = np.ones(dims, dtype=np.bool_)
    local = keys - lo
    empty[local[:, 0], local[:, 1], local[:, 2]] = False
    mask = distance_transform_edt(empty) * size <= margin + 1e-9
    centres = (np.argwhere(mask) + lo + 0.5) * size
    return centres[np.asarray(vmap.query(centres)) == VoxelMap.UNKNOWN]


def test_the_cores_unseen_canopy_is_the_distance_transforms_map_after_map() -> None:
    """On maps whose occupied voxels come, go, spread far out, vanish and change size, the
    core's cells (VoxelMap.unknown_near_occupied) are those of scipy's distance transform of
    the whole grown box, bit for bit, for margins on and just off whole voxel counts and for
    the preferred 0.30 m margin; UnseenCanopy's point query agrees with them on a sample of
    their cells and of points around them, in and out (the core's own tests compare the point
    query with the transform on every cell)."""
    sequence = [
        _patch_map(VOXEL_M, [(0.5, 0.0, 0.5)]),
        _patch_map(VOXEL_M, [(0.5, 0.0, 0.5), (0.55, 0.12, 0.5)]),
        _patch_map(VOXEL_M, [(0.55, 0.12, 0.5), (0.6, -0.1, 0.4)]),
        _patch_map(VOXEL_M, [(0.6, -0.1, 0.4), (1.5, 0.8, 1.2)]),
        VoxelMap(VOXEL_M),
        _patch_map(0.02, [(0.5, 0.0, 0.5)]),
        _patch_map(0.02, [(0.5, 0.02, 0.5)]),
    ]
    for margin in (0.05, 0.1499999995, 0.21, 0.30):
        for vmap in sequence:
            found = unknown_canopy_centers(vmap, margin)
            expected = _reference_canopy(vmap, margin)
            np.testing.assert_array_equal(found, expected)
            if vmap.n_occupied:
                assert len(found) > 0
                rng = np.random.default_rng(len(found))
                inside = found[rng.choice(len(found), min(len(found), 200), replace=False)]
                # points around the canopy's cells, as far out as half the margin past them
                near = found[rng.choice(len(found), 400)]
                anywhere = near + rng.uniform(-0.5, 0.5, (400, 3)) * (margin + 2 * VOXEL_M)
                size = float(vmap.voxel_size_m)
                cells = (np.floor(anywhere / size) + 0.5) * size
                member = {tuple(c) for c in np.round(found / size - 0.5).astype(np.int64)}
                expected_anywhere = [
                    tuple(k) in member for k in np.round(cells / size - 0.5).astype(np.int64)
                ]
                canopy = UnseenCanopy(vmap, margin)
                assert canopy.contains(inside).all()
                np.testing.assert_array_equal(canopy.contains(anywhere), expected_anywhere)
                assert 0 < sum(expected_anywhere) < len(anywhere)
    with pytest.raises(ValueError, match="margin_m"):
        sequence[0].unknown_near_occupied(-0.01)


def test_swept_space_keeps_paths_in_order() -> None:
    swept = SweptSpace()
    swept.add_path(np.zeros((3, 6)))
    swept.add_path(np.zeros((0, 6)))
    swept.add_path(np.ones((2, 6)))
    assert len(swept) == 2
    np.testing.assert_array_equal(swept.paths[1], np.ones((2, 6)))


def _block_around_camera(robot: UR5e, q: np.ndarray) -> np.ndarray:
    """Voxel centres filling a 30 cm cube around the camera at joints ``q``."""
    camera = robot.world_from_camera(q)[:3, 3]
    g = np.arange(-0.15, 0.15, VOXEL_M) + VOXEL_M / 2
    cube = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.ascontiguousarray(np.round(camera / VOXEL_M) * VOXEL_M + cube)


def test_the_arm_backs_out_of_unseen_space_through_the_space_it_swept(client: int) -> None:
    """The arm moves in while the space is not an obstacle; then that space becomes unseen
    canopy (a block of voxels around the camera, as when the map grows). Standing in it,
    the arm can leave only because the path that brought it there is remembered as empty:
    without the memory the same move back is refused."""
    robot = UR5e(client)
    q_out = robot.home_joints.copy()
    q_in = q_out.copy()
    q_in[1] += 0.25
    empty = PerceivedWorld(occupied_voxel_centers=np.zeros((0, 3)), voxel_size_m=VOXEL_M)
    assert len(swept_space(robot)) == 0
    assert plan_motion(robot, empty.checker(robot, q_out), q_out, q_in, seed=0).success
    assert len(swept_space(robot)) == 1
    block = _block_around_camera(robot, q_in)
    grown = PerceivedWorld(occupied_voxel_centers=block, voxel_size_m=VOXEL_M)
    forgetful = PerceivedWorld(
        occupied_voxel_centers=block, voxel_size_m=VOXEL_M, swept_is_free=False
    )
    refused = plan_motion(robot, forgetful.checker(robot, q_in), q_in, q_out, seed=0, timeout_s=0.5)
    assert not refused.success
    back = plan_motion(robot, grown.checker(robot, q_in), q_in, q_out, seed=0, timeout_s=0.5)
    assert back.success, back.reason
    # only the swept part of the block is dropped (without any self filter)
    assert 0 < len(grown.checker(robot).voxel_centers) < len(block)


def test_only_checkers_of_perception_record_swept_space(client: int) -> None:
    robot = UR5e(client)
    q0 = robot.home_joints.copy()
    q1 = q0.copy()
    q1[0] -= 0.3
    true_world = CollisionChecker(client, robot, apples=[((2.0, 2.0, 2.0), 0.05)])
    assert not true_world.record_path(np.stack([q0, q1]))
    assert plan_motion(robot, true_world, q0, q1, seed=0).success
    assert len(swept_space(robot)) == 0


@pytest.mark.slow
def test_orchard_moves_avoid_the_branch_they_never_saw() -> None:
    """On suite:orchard/0 the second move of nbv-gain with every candidate family (its region-
    of-interest views included) cut through a branch the map held no voxel of (the diagnosis
    of the rule); with the rule on, no move touches anything."""
    scene = resolve_scene("suite:orchard/0")
    on = GainConfig(roi_views_per_apple=32, frontier_views=24)
    off = dataclasses.replace(on, safety=MotionSafetyConfig(unknown_is_obstacle=False))
    unsafe = run_episode(scene, "nbv-gain", max_views=2, keep_images=False, planner_config=off)
    safe = run_episode(scene, "nbv-gain", max_views=2, keep_images=False, planner_config=on)
    assert unsafe.true_collisions > 0
    assert safe.true_collisions == 0
    assert safe.n_moves == 2


def _voxel_block(robot: UR5e, q: np.ndarray, half_m: float) -> np.ndarray:
    """Centres ``(k + 0.5) * 1 cm`` (the map's) of every cell within ``half_m`` of the camera."""
    camera = robot.world_from_camera(q)[:3, 3]
    lo = np.floor((camera - half_m) / VOXEL_M).astype(np.int64)
    hi = np.floor((camera + half_m) / VOXEL_M).astype(np.int64)
    keys = np.stack(
        np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij"),
        axis=-1,
    ).reshape(-1, 3)
    return np.ascontiguousarray((keys + 0.5) * VOXEL_M)


def test_remembered_swept_filter_drops_what_checking_every_path_drops(client: int) -> None:
    """Over a sequence of perceived worlds whose voxels come, go and come back, with paths
    added between them, SweptSpace.dropped_voxels (which checks only new paths against the
    voxels and new voxels against the earlier paths) drops exactly the voxels touched_voxels
    finds by checking every path against every voxel, with and without the self filter; voxels
    first seen after the path that swept them are among the dropped ones."""
    robot = UR5e(client)
    rng = np.random.default_rng(7)
    q = robot.home_joints.copy()
    block = _voxel_block(robot, q, 0.2)
    swept = swept_space(robot)
    cube = 0.01 + 2 * 0.01 + 2 * 0.001
    seen = np.zeros(len(block), dtype=bool)
    late_and_swept = 0
    for step in range(6):
        target = q + rng.uniform(-0.25, 0.25, 6)
        swept.add_path(np.linspace(q, target, 6))
        q = target
        # a random two thirds of the block, always leaving out a slab that comes in later
        present = rng.random(len(block)) < 0.67
        present &= block[:, 2] < block[:, 2].min() + 0.08 * (step + 1)
        centres = np.ascontiguousarray(block[present])
        for q_now in (None, q):
            cached = swept.dropped_voxels(robot, centres, cube, q_now)
            direct = touched_voxels(robot, centres, cube, swept.paths, q_now)
            np.testing.assert_array_equal(cached, direct)
        old_paths = touched_voxels(robot, centres, cube, swept.paths[:-1])
        late_and_swept += int(np.count_nonzero(old_paths & ~seen[present]))
        seen |= present
    assert late_and_swept > 0
    assert 0 < np.count_nonzero(direct) < len(direct)


def test_the_swept_boxes_hold_the_arm_on_every_row(client: int) -> None:
    """The boxes the swept filter prunes with (the core's ArmModel.part_boxes_on_path) hold,
    for a robot off the origin with the seed camera mount, the camera primitive's centre and
    every frame origin on every checked row of a path; a larger margin grows them by exactly
    the difference."""
    scene = resolve_scene("seed")
    robot = UR5e(
        client, base_in_world=scene.robot_base, flange_from_camera=scene.camera.flange_from_camera
    )
    model = collision_module.arm_model(robot)
    path = np.random.default_rng(0).uniform(-np.pi, np.pi, (4, 6))
    boxes = np.asarray(
        model.part_boxes_on_path(
            path, collision_module.SWEPT_STEP_RAD, margin_m=collision_module._BOX_MARGIN_M
        )
    )
    assert boxes.shape == (len(robot.shapes), 2, 3)
    names = list(robot.link_names)
    for row in _core.interpolate_path(path, collision_module.SWEPT_STEP_RAD):
        frames = np.asarray(model.frames(row))
        for k, shape in enumerate(robot.shapes):
            centre = frames[names.index(shape.link)] @ np.append(
                (np.asarray(shape.p0) + np.asarray(shape.p1)) / 2.0, 1.0
            )
            assert np.all(boxes[k, 0] <= centre[:3]), (k, shape.link)
            assert np.all(centre[:3] <= boxes[k, 1]), (k, shape.link)
    wider = np.asarray(
        model.part_boxes_on_path(path, collision_module.SWEPT_STEP_RAD, margin_m=0.05)
    )
    np.testing.assert_allclose(wider[:, 0], boxes[:, 0] - 0.04, atol=1e-12)
    np.testing.assert_allclose(wider[:, 1], boxes[:, 1] + 0.04, atol=1e-12)
    with pytest.raises(ValueError, match="margin_m"):
        model.part_boxes_on_path(path, 0.01, margin_m=-1.0)


def test_bad_voxel_centres_raise_as_before_and_the_filter_recovers(client: int) -> None:
    """A non-finite voxel centre makes the checker of perception raise the core's error naming
    the caller's row, swept filter or not; the next call with good centres drops what checking
    every path drops."""
    robot = UR5e(client)
    q0 = robot.home_joints.copy()
    q1 = q0 + np.array([0.2, -0.1, 0.1, 0.0, 0.2, 0.0])
    swept_space(robot).add_path(np.linspace(q0, q1, 5))
    block = _voxel_block(robot, q1, 0.1)
    bad = block.copy()
    bad[7, 1] = np.nan
    for swept_is_free in (True, False):
        with pytest.raises(ValueError, match="voxel_centers row 7 must have finite"):
            CollisionChecker.from_perception(
                robot, bad, VOXEL_M, [], 0.0, 0.0, self_filter_q=q1, swept_is_free=swept_is_free
            )
    checker = CollisionChecker.from_perception(robot, block, VOXEL_M, [], 0.0, 0.0)
    drop = touched_voxels(robot, block, VOXEL_M + 2 * 0.001, swept_space(robot).paths)
    assert np.count_nonzero(drop) > 0
    np.testing.assert_array_equal(checker.voxel_centers, block[~drop])


class _Ball:
    """A fitted apple for the core planner: centre, radius, no inliers."""

    def __init__(self, center: np.ndarray, radius: float) -> None:
        self.center = center
        self.radius = radius
        self.inlier_indices = np.zeros(0, dtype=np.int64)


def _apples_seen_narrowly() -> tuple[VoxelMap, np.ndarray, list[_Ball]]:
    """Three 4 cm apples seen through a narrow 20 degree view from the start pose, so that most
    bin views stand in never-observed space near what was seen."""
    centres = np.array([[0.75, -0.06, 0.75], [0.78, 0.07, 0.72], [0.72, 0.0, 0.86]])
    origin = np.array([0.3, 0.0, 0.75])
    half = math.radians(10.0)
    a, b = np.meshgrid(np.linspace(-half, half, 120), np.linspace(-half, half, 120))
    d = np.stack([np.ones_like(a), np.tan(a), np.tan(b)], axis=-1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.full(len(d), np.inf)
    for c in centres:
        oc = origin - c
        proj = d @ oc
        disc = proj * proj - (oc @ oc - 0.04**2)
        hit = -proj - np.sqrt(np.maximum(disc, 0.0))
        t = np.where((disc > 0) & (hit > 0) & (hit < t), hit, t)
    vmap = VoxelMap(VOXEL_M)
    vmap.insert_scan(origin + d[np.isfinite(t)] * t[np.isfinite(t), None], origin)
    points = np.asarray(vmap.occupied_point_means())
    return vmap, points, [_Ball(c, 0.04) for c in centres]


@pytest.mark.parametrize("strategy", ["bins", "random"])
@pytest.mark.parametrize("margin", [0.15, 0.25])
def test_the_cores_canopy_refusal_is_marking_visited_and_selecting_again(
    strategy: str, margin: float
) -> None:
    """With ``canopy_margin_m`` the "bins" and "random" strategies return, call after call, the
    views a planner without it returns when each view in the unseen canopy is marked visited
    and the selection repeated (the rule that lived in Python before): the same views, the same
    draws, and the refused views are the ones that loop refused."""
    vmap, points, spheres = _apples_seen_narrowly()
    canopy = UnseenCanopy(vmap, margin)
    # close views (a 12 cm standoff) so that many stand in never-observed space near the apples
    core = _core.NbvPlanner(strategy, seed=3, standoff_m=0.12, canopy_margin_m=margin)
    reference = _core.NbvPlanner(strategy, seed=3, standoff_m=0.12)
    refused_total = 0
    for _ in range(30):
        view = core.next_view(vmap, points, spheres)
        expected = reference.next_view(vmap, points, spheres)
        refused = []
        for _ in range(_core.MAX_CANOPY_REJECTIONS):
            if expected is None or not canopy.holds_view(
                expected.position, expected.world_from_camera
            ):
                break
            refused.append(expected)
            reference.mark_visited(expected)
            expected = reference.next_view(vmap, points, spheres)
        got = core.last_canopy_rejections
        assert [(v.apple, v.bin) for v in got] == [(v.apple, v.bin) for v in refused]
        refused_total += len(got)
        if expected is None:
            assert view is None
            break
        assert view is not None
        assert (view.apple, view.bin) == (expected.apple, expected.bin)
        np.testing.assert_array_equal(view.position, expected.position)
    assert refused_total > 0, "the scene must put some views in the unseen canopy"


def test_gain_takes_the_best_candidate_outside_the_unseen_canopy() -> None:
    """ "gain" with ``canopy_margin_m`` returns the candidate of largest gain whose camera and
    wrist are clear of the unseen canopy, after refusing exactly the better ones that are not,
    in order of gain; without a map's canopy (margin None) it returns the best of all."""
    vmap, points, spheres = _apples_seen_narrowly()
    margin = 0.2
    settings: dict[str, object] = {
        "rays": (16, 12),
        "roi_views_per_apple": 8,
        "roi_radius_range_m": (0.1, 0.15),
        "frontier_views": 0,
        "standoff_m": 0.12,
        "seed": 2,
    }
    planner = _core.NbvPlanner("gain", canopy_margin_m=margin, **settings)  # type: ignore[arg-type]
    free = _core.NbvPlanner("gain", **settings)  # type: ignore[arg-type]
    canopy = UnseenCanopy(vmap, margin)
    view = planner.next_view(vmap, points, spheres)
    best = free.next_view(vmap, points, spheres)
    assert view is not None
    assert best is not None
    candidates = planner.last_candidates.views
    gains = np.array([c.gain for c in candidates])
    order = sorted(range(len(candidates)), key=lambda i: -gains[i])  # stable: ties in order
    assert gains[order[0]] == best.gain
    refused = []
    for i in order:
        c = candidates[i]
        if not canopy.holds_view(c.position, c.world_from_camera):
            np.testing.assert_array_equal(view.position, c.position)
            break
        refused.append(c)
    assert len(refused) > 0, "the scene must put the best views in the unseen canopy"
    got = planner.last_canopy_rejections
    assert [tuple(v.position) for v in got] == [tuple(v.position) for v in refused]
    assert not canopy.holds_view(view.position, view.world_from_camera)
    with pytest.raises(_core.NbvError, match="canopy_margin_m"):
        _core.NbvPlanner("gain", canopy_margin_m=-0.1)
