"""Camera-pose IK: success on reachable poses, accuracy, nearest solution, failure reasons."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from applenbv.world.robot import CollisionChecker, UR5e, solve_ik
from applenbv.world.robot.ik import wrap_nearest
from applenbv.world.robot.kinematics import pose_errors


@pytest.fixture
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _random_free_configs(
    robot: UR5e, checker: CollisionChecker, n: int, seed: int
) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    limits = robot.joint_limits_rad
    out: list[np.ndarray] = []
    while len(out) < n:
        q = rng.uniform(limits[:, 0], limits[:, 1])
        if not checker.in_collision(q):
            out.append(q)
    return out


def test_ik_solves_99_percent_of_reachable_poses_within_tolerance(client: int) -> None:
    """>= 99% of 200 camera poses made from random free configurations are solved from home,
    each to <= 1 mm / 0.5 deg (recomputed with FK) and collision-free."""
    robot = UR5e(client)
    checker = CollisionChecker(client, robot)
    configs = _random_free_configs(robot, checker, 200, seed=7)
    n_ok = 0
    for i, q_true in enumerate(configs):
        target = robot.world_from_camera(q_true)
        res = solve_ik(robot, target, q_start=robot.home_joints, checker=checker, seed=i)
        if not res.success:
            continue
        n_ok += 1
        pos_err, ang_err = pose_errors(target, robot.world_from_camera(res.q))
        assert pos_err <= 1e-3
        assert ang_err <= math.radians(0.5)
        assert res.position_error_m == pytest.approx(pos_err, abs=1e-12)
        assert robot.within_limits(res.q)
        assert not checker.in_collision(res.q)
    assert n_ok >= 198
    # The robot's joint state in the client is untouched by IK and collision checks.
    np.testing.assert_allclose(robot.joints(), robot.home_joints, atol=1e-12)


def test_ik_returns_the_current_configuration_when_it_already_fits(client: int) -> None:
    """Starting at a solution, the nearest solution is that configuration itself."""
    robot = UR5e(client)
    checker = CollisionChecker(client, robot)
    for q_true in _random_free_configs(robot, checker, 10, seed=3):
        res = solve_ik(robot, robot.world_from_camera(q_true), q_start=q_true, checker=checker)
        assert res.success
        np.testing.assert_allclose(res.q, q_true, atol=1e-5)


def test_ik_prefers_nearer_solution(client: int) -> None:
    """From near one of several IK branches, the solution returned is on that branch."""
    robot = UR5e(client)
    q_true = np.array([2.0, -2.0, 1.2, 0.8, 0.5, -3.0])
    target = robot.world_from_camera(q_true)
    q_start = q_true + np.array([0.05, -0.05, 0.05, -0.05, 0.05, -0.05])
    res = solve_ik(robot, target, q_start=q_start, seed=1)
    assert res.success
    assert np.linalg.norm(res.q - q_true) < 1e-4


def test_ik_is_deterministic_for_a_seed(client: int) -> None:
    """Same target, start and seed give bit-identical joints."""
    robot = UR5e(client)
    target = robot.world_from_camera(np.array([-1.0, -1.1, 1.5, 0.2, -1.0, 0.5]))
    a = solve_ik(robot, target, q_start=robot.home_joints, seed=5)
    b = solve_ik(robot, target, q_start=robot.home_joints, seed=5)
    assert a.success
    assert np.array_equal(a.q, b.q)


def test_unreachable_pose_fails_with_reason(client: int) -> None:
    """A camera pose 2 m away is reported unreachable with the distance, not raised."""
    robot = UR5e(client)
    target = np.eye(4)
    target[:3, 3] = (2.0, 0.0, 0.5)
    res = solve_ik(robot, target, q_start=robot.home_joints)
    assert not res.success
    assert res.reason.startswith("unreachable")
    assert "m from the shoulder" in res.reason
    assert res.position_error_m > 1.0


def test_pose_just_beyond_reach_fails_after_restarts(client: int) -> None:
    """A pose inside the coarse reach bound but not reachable exhausts the restarts."""
    robot = UR5e(client)
    # Looking along +x right in front of the shoulder-pan axis: the wrist would need to be
    # closer to the axis than d4 allows (see HOME_JOINTS_RAD).
    target = robot.world_from_camera(robot.home_joints)
    target[:3, 3] = (0.22, 0.0, 0.75)
    res = solve_ik(robot, target, q_start=robot.home_joints, max_restarts=5)
    assert not res.success
    assert res.reason.startswith("unreachable: no IK solution")
    assert res.n_restarts == 5
    assert res.position_error_m > 1e-3


def test_all_solutions_in_collision_is_reported(client: int) -> None:
    """When every solution collides (a keep-out sphere around the target camera), the reason
    says so and names the contact."""
    robot = UR5e(client)
    q_true = np.array([2.0, -2.0, 1.2, 0.8, 0.5, -3.0])
    target = robot.world_from_camera(q_true)
    checker = CollisionChecker(client, robot, padded_spheres=[(target[:3, 3], 0.05)])
    res = solve_ik(robot, target, q_start=robot.home_joints, checker=checker, max_restarts=8)
    assert not res.success
    assert res.reason.startswith("in collision")
    assert "camera_link vs sphere 0" in res.reason
    assert res.n_solutions >= 1


def test_wrap_nearest_picks_the_nearest_equivalent_within_limits() -> None:
    """Wrapping changes joints by whole turns, stays within limits, and no other in-limit
    equivalent angle is nearer the reference."""
    limits = np.array([[-2 * math.pi, 2 * math.pi]] * 6)
    limits[2] = (-math.pi, math.pi)
    rng = np.random.default_rng(0)
    turns_to_try = np.arange(-4, 5)[:, None] * 2 * math.pi
    for _ in range(200):
        q = rng.uniform(-12.0, 12.0, 6)
        ref = rng.uniform(limits[:, 0], limits[:, 1])
        out = wrap_nearest(q, ref, limits)
        assert out is not None
        turns = (out - q) / (2 * math.pi)
        np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)
        assert np.all(out >= limits[:, 0])
        assert np.all(out <= limits[:, 1])
        candidates = q[None, :] + turns_to_try  # (9, 6)
        inside = (candidates >= limits[:, 0]) & (candidates <= limits[:, 1])
        dist = np.where(inside, np.abs(candidates - ref), np.inf)
        np.testing.assert_allclose(np.abs(out - ref), dist.min(axis=0), atol=1e-9)


def test_bad_target_raises(client: int) -> None:
    """A target that is not a rigid 4x4 transform is a ValueError naming the argument."""
    robot = UR5e(client)
    with pytest.raises(ValueError, match="world_from_camera_target"):
        solve_ik(robot, np.eye(3), q_start=robot.home_joints)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="rotation matrix"):
        solve_ik(robot, bad, q_start=robot.home_joints)
    with pytest.raises(ValueError, match="q_start"):
        solve_ik(robot, np.eye(4), q_start=np.zeros(4))


def test_rotation_error_is_the_rotation_vector_including_near_half_turns() -> None:
    """exp(rotation_error(Rt, Rc)) @ Rc == Rt for random rotations and angles close to pi."""
    from scipy.spatial.transform import Rotation

    from applenbv.world.robot.kinematics import rotation_error

    rng = np.random.default_rng(4)
    for k in range(300):
        r_current = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = math.pi - 10.0 ** -rng.uniform(1, 9) if k % 2 else rng.uniform(0, math.pi)
        r_target = Rotation.from_rotvec(axis * angle).as_matrix() @ r_current
        rotvec = rotation_error(r_target, r_current)
        recovered = Rotation.from_rotvec(rotvec).as_matrix() @ r_current
        np.testing.assert_allclose(recovered, r_target, atol=1e-6)
        assert np.linalg.norm(rotvec) == pytest.approx(angle, abs=1e-6)
