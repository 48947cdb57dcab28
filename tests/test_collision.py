"""The Rust collision model: FK and verdicts against PyBullet, voxels, paths, perceived worlds."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pybullet as p
import pytest

import applenbv
from applenbv import _core
from applenbv.world import World, seed_scene
from applenbv.world.robot import UR5e
from applenbv.world.robot.agreement import fk_agreement, run_agreement
from applenbv.world.robot.collision import (
    CollisionChecker,
    PerceivedWorld,
    arm_model,
    true_contact_checker,
)
from applenbv.world.robot.collision_pybullet import PyBulletCollisionChecker
from applenbv.world.robot.motion import interpolate
from applenbv.world.scene import Branch

STEP_RAD = math.radians(1.0)


@pytest.fixture
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _near_home(robot: UR5e, n: int, seed: int, sigma: float = 0.5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    limits = robot.joint_limits_rad
    q = robot.home_joints + rng.normal(0.0, sigma, size=(n, 6))
    return np.clip(q, limits[:, 0], limits[:, 1])


def test_rust_fk_matches_pybullet_link_poses(client: int) -> None:
    """Every URDF frame (base to camera) from the Rust DH chain is PyBullet's link pose within
    float32 precision, over 300 random configurations, at a moved base."""
    robot = UR5e(client, base_in_world=(0.1, -0.2, 0.05))
    rng = np.random.default_rng(5)
    limits = robot.joint_limits_rad
    configs = rng.uniform(limits[:, 0], limits[:, 1], size=(300, 6))
    pos_err, ang_err = fk_agreement(robot, configs)
    assert pos_err < 1e-6
    assert ang_err < 1e-5
    # ... and the numpy DH chain of kinematics.py (the other FK in the package) agrees exactly.
    model = arm_model(robot)
    for q in configs[:50]:
        frames = model.frames(q)
        np.testing.assert_allclose(frames[1:8], robot.link_frames(q), atol=1e-12)
        np.testing.assert_allclose(frames[8], robot.world_from_camera(q), atol=1e-12)


def test_agreement_with_the_pybullet_reference() -> None:
    """On a scene with padded apples, branches and the ground, the Rust verdicts equal the
    PyBullet reference's except where the arm grazes something (within 2 mm), for single
    configurations and straight paths; both verdicts are exercised."""
    report = run_agreement(n_configs=300, n_paths=40, seed=1)
    assert report.n_config_disagreements_unexplained == 0
    assert report.n_path_disagreements_unexplained == 0
    assert report.n_config_disagreements <= 3
    assert 30 < report.n_configs_colliding_ref < 270
    assert report.n_paths_blocked_ref >= 1
    assert report.fk_max_position_error_m < 1e-6


def test_voxel_cubes_agree_with_pybullet_boxes(client: int) -> None:
    """A block of occupied voxels in front of the camera blocks exactly where the same cubes as
    PyBullet box bodies do (within 2 mm of contact), on configurations near home that come
    within 3 cm of the block."""
    robot = UR5e(client)
    cam = robot.world_from_camera(robot.home_joints)[:3, 3]
    size = 0.02
    grid = np.arange(-10, 11) * size
    centres = np.array([cam + np.array([0.15, y, z]) for y in grid for z in grid], dtype=np.float64)
    half = [size / 2] * 3
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    bodies = [
        p.createMultiBody(0, shape, -1, basePosition=c.tolist(), physicsClientId=client)
        for c in centres
    ]
    rust = CollisionChecker(
        client, robot, voxel_centers=centres, voxel_size_m=size, self_collision=False
    )
    ref = PyBulletCollisionChecker(client, robot, obstacle_body_ids=bodies, self_collision=False)
    from_bodies = CollisionChecker(client, robot, obstacle_body_ids=bodies, self_collision=False)
    # Configurations within 3 cm of the block or touching it (where the verdicts can differ).
    near = [q for q in _near_home(robot, 2000, seed=2, sigma=0.4) if rust.clearance_m(q) < 0.03]
    assert len(near) > 50
    n_hits = 0
    for q in near[:300]:
        verdict = rust.in_collision(q)
        assert verdict == from_bodies.in_collision(q)  # PyBullet boxes read back = voxel cubes
        if verdict != ref.in_collision(q):
            assert abs(rust.clearance_m(q)) < 2e-3
        n_hits += verdict
    assert 10 < n_hits < len(near[:300]) - 10
    assert rust.first_contact(robot.home_joints) is None


def test_branch_bodies_read_from_pybullet_equal_the_scene_geometry() -> None:
    """The world's checker (branch bodies read back from PyBullet) gives the verdicts of a
    checker given the scene's branch cylinders directly, on configurations within 3 cm of a
    branch or touching one."""
    branches = (
        Branch(start=(0.5, -0.4, 0.2), end=(0.5, 0.4, 0.9), radius=0.02),
        Branch(start=(0.4, 0.3, 0.1), end=(0.6, 0.3, 1.0), radius=0.015),
        Branch(start=(0.3, -0.5, 0.6), end=(0.7, 0.5, 0.6), radius=0.01),
        Branch(start=(-0.2, 0.5, 0.3), end=(0.2, 0.5, 0.5), radius=0.03),
    )
    scene = replace(seed_scene(), branches=branches)
    with World(scene) as world:
        robot = world.robot
        padded = [(a.center, a.radius + 0.02) for a in scene.apples]
        bodies = world.collision_checker()
        direct = CollisionChecker(
            world.client,
            robot,
            padded_spheres=padded,
            cylinders=[(b.start, b.end, b.radius) for b in scene.branches],
        )
        rods = CollisionChecker(
            world.client,
            robot,
            cylinders=[(b.start, b.end, b.radius) for b in scene.branches],
            ground_z_m=None,
            self_collision=False,
        )
        limits = robot.joint_limits_rad
        configs = np.random.default_rng(4).uniform(limits[:, 0], limits[:, 1], size=(6000, 6))
        near = [q for q in configs if rods.clearance_m(q) < 0.03]
        assert len(near) > 50
        verdicts = [(bodies.in_collision(q), direct.in_collision(q)) for q in near]
        assert all(a == b for a, b in verdicts)
        assert sum(rods.in_collision(q) for q in near) > 10


def test_path_and_batch_queries_equal_pointwise_checks(client: int) -> None:
    """path_is_valid / first_invalid_on_path / are_valid are the pointwise checks of the rows of
    ``interpolate`` (same rows as motion.interpolate), for blocked and free paths."""
    robot = UR5e(client)
    cam = robot.world_from_camera(robot.home_joints)[:3, 3]
    checker = CollisionChecker(client, robot, apples=[(cam + np.array([0.05, 0.25, 0.0]), 0.05)])
    ends = _near_home(robot, 40, seed=6, sigma=0.5)
    n_blocked = 0
    for q1 in ends:
        path = np.stack([robot.home_joints, q1])
        rows = interpolate(path, STEP_RAD)
        np.testing.assert_array_equal(_core.interpolate_path(path, STEP_RAD), rows)
        pointwise = checker.are_valid(rows)
        assert pointwise.tolist() == [checker.is_valid(q) for q in rows]
        assert checker.path_is_valid(path[0], path[1], STEP_RAD) == bool(pointwise.all())
        first = checker.first_invalid_on_path(path, STEP_RAD)
        assert first == (None if pointwise.all() else int(np.argmin(pointwise)))
        n_blocked += first is not None
    assert 3 <= n_blocked <= 37


def test_contacts_are_named_and_deterministic(client: int) -> None:
    """first_contact names the link and the obstacle (sphere, voxel, ground, self) with a
    penetration depth; the same query twice gives the same answer."""
    robot = UR5e(client)
    q = robot.home_joints
    cam = robot.world_from_camera(q)[:3, 3]
    apple = CollisionChecker(client, robot, apples=[(cam + np.array([0.03, 0.0, 0.0]), 0.04)])
    contact = apple.first_contact(q)
    assert contact is not None
    assert (contact.link, contact.other) == ("camera_link", "sphere 0")
    # The box's front face is the optical centre: 0.03 m away, minus the 0.04 + 0.02 m radius.
    assert contact.distance_m == pytest.approx(-0.03, abs=1e-6)
    assert apple.first_contact(q) == contact
    voxels = np.array([[5.0, 5.0, 5.0], cam])
    vox = CollisionChecker(client, robot, voxel_centers=voxels, voxel_size_m=0.01)
    contact = vox.first_contact(q)
    assert contact is not None
    assert contact.other == "voxel 1"
    down = q.copy()
    down[1] = 0.3
    contact = apple.first_contact(down)
    assert contact is not None
    assert contact.other == "ground"
    folded = np.array([0.0, -math.pi / 2, math.pi, 0.0, math.pi / 2, 0.0])
    contact = CollisionChecker(client, robot).first_contact(folded)
    assert contact is not None
    assert contact.other in robot.link_names
    assert CollisionChecker(client, robot, self_collision=False).first_contact(folded) is None
    clearance = CollisionChecker(client, robot).clearance_m(q, max_distance_m=0.5)
    assert 0.0 < clearance < 0.5


def test_from_perception_uses_voxels_spheres_padding_and_the_self_filter(client: int) -> None:
    """The perceived world blocks at occupied voxels and at fitted spheres grown by the padding;
    the self filter drops voxels the arm stands in at the given joints (and only those)."""
    robot = UR5e(client)
    q = robot.home_joints
    cam = robot.world_from_camera(q)[:3, 3]
    vmap = applenbv.VoxelMap(0.01)
    rng = np.random.default_rng(0)
    wall = cam + np.column_stack(
        [np.full(2000, 0.3), rng.uniform(-0.2, 0.2, 2000), rng.uniform(-0.2, 0.2, 2000)]
    )
    vmap.insert_scan(wall, cam)
    centres = vmap.occupied_centers()
    assert len(centres) > 500
    checker = CollisionChecker.from_perception(robot, centres, 0.01, [], 0.02, 0.0)
    assert checker.world.n_voxels == len(centres)
    assert checker.is_valid(q)
    # A sphere just beyond the camera is free unpadded and blocked with 2 cm of padding, given as
    # a (center, radius) pair or as the fitted applenbv.Sphere.
    centre = cam + np.array([0.065, 0.0, 0.0])
    sphere = [(centre, 0.05)]
    assert CollisionChecker.from_perception(robot, centres, 0.01, sphere, 0.0, 0.0).is_valid(q)
    assert not CollisionChecker.from_perception(robot, centres, 0.01, sphere, 0.02, 0.0).is_valid(q)
    d = rng.normal(size=(800, 3))
    fitted = applenbv.fit_spheres(centre + 0.05 * d / np.linalg.norm(d, axis=1, keepdims=True))
    assert len(fitted) == 1
    assert not CollisionChecker.from_perception(robot, centres, 0.01, fitted, 0.02, 0.0).is_valid(q)
    assert CollisionChecker.from_perception(robot, centres, 0.01, fitted, 0.0, 0.0).is_valid(q)
    inside = np.vstack([centres, cam])  # a voxel right at the camera: the start would collide
    blocked = CollisionChecker.from_perception(robot, inside, 0.01, [], 0.02, 0.0)
    assert not blocked.is_valid(q)
    filtered = CollisionChecker.from_perception(robot, inside, 0.01, [], 0.02, 0.0, self_filter_q=q)
    assert filtered.is_valid(q)
    assert filtered.world.n_voxels == len(centres)
    np.testing.assert_array_equal(filtered.voxel_centers, centres)
    grown = CollisionChecker.from_perception(
        robot,
        np.array([cam + np.array([0.03, 0.0, 0.0])]),
        0.01,
        [],
        0.0,
        0.0,
        voxel_padding_m=0.03,
    )
    assert not grown.is_valid(q)
    assert CollisionChecker.from_perception(
        robot, np.array([cam + np.array([0.03, 0.0, 0.0])]), 0.01, [], 0.0, 0.0
    ).is_valid(q)


def test_joints_as_a_list_a_tuple_or_an_array_give_the_same_answers(client: int) -> None:
    """The core checker reads joints given as a list or tuple of numbers (a state-validity
    callback's form) as it reads an array: the same validity, contact and touched obstacles
    over random configurations in a world of voxels, some free and some not; a list of the
    wrong length or with a NaN is refused as an array is."""
    robot = UR5e(client)
    rng = np.random.default_rng(3)
    voxels = rng.uniform([0.3, -0.6, 0.2], [0.9, 0.6, 1.0], (150, 3))
    checker = CollisionChecker(client, robot, voxel_centers=voxels, voxel_size_m=0.04)
    core = checker.core
    answers = []
    for _ in range(60):
        q = robot.home_joints + rng.uniform(-0.8, 0.8, 6)
        as_array = (core.is_valid(q), core.first_contact(q), core.touched_obstacles(q))
        for form in (q.tolist(), tuple(q.tolist())):
            assert (
                core.is_valid(form),
                core.first_contact(form),
                core.touched_obstacles(form),
            ) == (as_array)
        answers.append(as_array[0])
    assert any(answers)
    assert not all(answers)
    with pytest.raises(ValueError, match="q must have shape"):
        core.is_valid([0.0] * 5)
    with pytest.raises(ValueError, match="q must be finite"):
        core.is_valid((0.0, 0.0, float("nan"), 0.0, 0.0, 0.0))


def test_bad_arguments_name_the_argument(client: int) -> None:
    robot = UR5e(client)
    checker = CollisionChecker(client, robot)
    with pytest.raises(ValueError, match="q must have shape"):
        checker.is_valid(np.zeros(5))
    with pytest.raises(ValueError, match="q must be finite"):
        checker.is_valid([0.0, np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="resolution_rad"):
        checker.path_is_valid(robot.home_joints, robot.home_joints, 0.0)
    with pytest.raises(ValueError, match="max_step_rad"):
        checker.first_invalid_on_path(np.zeros((2, 6)), -1.0)
    with pytest.raises(ValueError, match="qs must have shape"):
        checker.are_valid(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="voxel_size_m"):
        CollisionChecker(client, robot, voxel_centers=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="voxel_size_m"):
        CollisionChecker(client, robot, voxel_centers=np.zeros((2, 3)), voxel_size_m=-0.01)
    with pytest.raises(ValueError, match="voxel_centers must have shape"):
        CollisionChecker.from_perception(robot, np.zeros((4, 2)), 0.01, [], 0.02, 0.0)
    with pytest.raises(ValueError, match=r"spheres\[0\]"):
        CollisionChecker.from_perception(robot, np.zeros((0, 3)), 0.01, [object()], 0.02, 0.0)
    with pytest.raises(ValueError, match="cylinders"):
        CollisionChecker(client, robot, cylinders=[((0, 0, 1), (0, 0, 1), 0.01)])
    with pytest.raises(ValueError, match="sphere_radii must have shape"):
        _core.CollisionWorld(sphere_centers=np.zeros((2, 3)), sphere_radii=[0.1])
    with pytest.raises(ValueError, match="world_from_base"):
        _core.ArmModel(
            world_from_base=np.ones((4, 4)),
            tool0_from_camera=np.eye(4),
            shapes=[],
            self_link_pairs=[],
        )
    with pytest.raises(ValueError, match=r"shapes\[0\] kind"):
        _core.ArmModel(
            world_from_base=np.eye(4),
            tool0_from_camera=np.eye(4),
            shapes=[(1, "cone", (0, 0, 0), (0, 0, 1), 0.1, (0.0, 0.0))],
            self_link_pairs=[],
        )
    with pytest.raises(ValueError, match="self_link_pairs"):
        _core.ArmModel(
            world_from_base=np.eye(4),
            tool0_from_camera=np.eye(4),
            shapes=[],
            self_link_pairs=[(2, 2)],
        )


def test_move_planned_against_a_blind_world_counts_the_true_contact() -> None:
    """Planning against a perceived world that misses a branch drives the arm through it: the
    move is made and the simulator reports the branch in ``true_collisions``; planned against
    the true world the same move touches nothing."""
    base = seed_scene()
    probe = World(base)
    try:
        q_home = probe.robot.home_joints
        q_goal = q_home.copy()
        q_goal[0] -= 0.6
        mid = probe.robot.world_from_camera((q_home + q_goal) / 2)[:3, 3]
        goal = probe.robot.world_from_camera(q_goal)
    finally:
        probe.close()
    up = np.array([0.0, 0.0, 0.15])
    branch = Branch(start=tuple(mid - up), end=tuple(mid + up), radius=0.015)
    scene = replace(base, branches=(branch,))
    blind = PerceivedWorld(np.zeros((0, 3)), 0.01, spheres=[], padding_m=0.02, ground_z_m=0.0)
    with World(scene) as world:
        move = world.move_camera_to(goal[:3, 3], goal[:3, :3], planning_world=blind)
        assert move.success, move.reason
        assert move.true_collisions == 1
        assert move.true_contacts == ("branch 0",)
    with World(scene) as world:
        move = world.move_camera_to(goal[:3, 3], goal[:3, :3])
        if move.success:
            assert move.true_collisions == 0


def test_true_contact_checker_labels_apples_and_branches(client: int) -> None:
    robot = UR5e(client)
    q = robot.home_joints
    cam = robot.world_from_camera(q)[:3, 3]
    checker = true_contact_checker(
        robot,
        [(cam + np.array([1.0, 0, 0]), 0.04), (cam + np.array([0.02, 0, 0]), 0.03)],
        [(cam - np.array([0.0, 0.0, 0.2]), cam + np.array([0.0, 0.0, 0.2]), 0.01)],
    )
    assert checker.touched_on_path(np.stack([q, q]), STEP_RAD) == ["apple 1", "branch 0"]
