"""Collision checking and motion planning: exact primitives, blocked paths, failure reasons."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from applenbv.world.robot import CollisionChecker, UR5e, plan_motion
from applenbv.world.robot.collision_pybullet import PyBulletCollisionChecker
from applenbv.world.robot.motion import first_colliding

FINE_STEP_RAD = math.radians(0.25)


@pytest.fixture
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _pan_move(robot: UR5e) -> tuple[np.ndarray, np.ndarray]:
    """Home and home with the shoulder pan turned by -1 rad (camera sweeps sideways)."""
    q_a = robot.home_joints
    q_b = q_a.copy()
    q_b[0] -= 1.0
    return q_a, q_b


def _assert_valid_path(
    checker: CollisionChecker, path: np.ndarray, q_from: np.ndarray, q_to: np.ndarray
) -> None:
    assert path.ndim == 2
    assert path.shape[1] == 6
    np.testing.assert_allclose(path[0], q_from, atol=1e-12)
    np.testing.assert_allclose(path[-1], q_to, atol=1e-12)
    assert np.max(np.abs(np.diff(path, axis=0))) <= math.radians(1.0) + 1e-12
    assert first_colliding(checker, path, FINE_STEP_RAD) is None


def test_checker_agrees_with_pybullet_on_spheres_and_ground(client: int) -> None:
    """The analytic sphere/ground checks give the same verdict as PyBullet's own contact query
    on the URDF's collision shapes (spheres and a plane in a second client), 300 configs."""
    robot = UR5e(client)
    rng = np.random.default_rng(0)
    apples = [(rng.uniform((-0.8, -0.8, 0.1), (0.8, 0.8, 1.2)), 0.03) for _ in range(25)]
    checker = CollisionChecker(client, robot, apples=apples, self_collision=False)
    ref = p.connect(p.DIRECT)
    try:
        ref_robot = UR5e(ref)
        sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=0.05, physicsClientId=ref)
        bodies = [
            p.createMultiBody(0, sphere, -1, basePosition=c.tolist(), physicsClientId=ref)
            for c, _ in apples
        ]
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=ref)
        bodies.append(p.createMultiBody(0, plane, -1, physicsClientId=ref))
        limits = robot.joint_limits_rad
        n_hits = 0
        for _ in range(300):
            q = rng.uniform(limits[:, 0], limits[:, 1])
            ref_robot.set_joints(q)
            hit = any(
                pt[3] != -1 or b != bodies[-1]  # the base stands on the plane
                for b in bodies
                for pt in p.getClosestPoints(ref_robot.body_id, b, 0.0, physicsClientId=ref)
            )
            assert checker.in_collision(q) == hit
            n_hits += hit
        assert 30 < n_hits < 270  # both verdicts were exercised
    finally:
        p.disconnect(ref)


def test_reference_broad_phase_misses_no_self_or_body_contact(client: int) -> None:
    """The PyBullet reference checker: skipping PyBullet queries for far-apart links/bodies never
    changes the verdict, compared with querying every non-adjacent link pair and every body, over
    400 random configurations."""
    robot = UR5e(client)
    bar = p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.02, 0.3, 0.02), physicsClientId=client)
    branch = p.createMultiBody(0, bar, -1, basePosition=(0.5, 0.0, 0.6), physicsClientId=client)
    checker = PyBulletCollisionChecker(client, robot, obstacle_body_ids=[branch], ground_z_m=None)
    rng = np.random.default_rng(11)
    limits = robot.joint_limits_rad
    n_hits = 0
    for _ in range(400):
        q = rng.uniform(limits[:, 0], limits[:, 1])
        verdict = checker.in_collision(q)
        robot.set_joints(q)
        body = robot.body_id
        hit = any(
            p.getClosestPoints(
                body, body, 0.0, robot.link_index(a), robot.link_index(b), physicsClientId=client
            )
            for a, b in checker.self_pairs
        ) or bool(p.getClosestPoints(body, branch, 0.0, physicsClientId=client))
        assert verdict == hit
        n_hits += hit
    assert 40 < n_hits < 360
    assert checker.n_pybullet_queries < 400 * (len(checker.self_pairs) + 1) / 2


def test_checker_reports_ground_sphere_self_and_body(client: int) -> None:
    """Each kind of contact is found and described."""
    robot = UR5e(client)
    q_home = robot.home_joints
    cam = robot.world_from_camera(q_home)[:3, 3]
    box = p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.02, 0.02, 0.3), physicsClientId=client)
    wrist = robot.link_frames(q_home)[4][:3, 3]
    branch = p.createMultiBody(0, box, -1, basePosition=wrist.tolist(), physicsClientId=client)
    free = CollisionChecker(client, robot)
    assert free.first_contact(q_home) is None
    apple = CollisionChecker(client, robot, apples=[(cam + np.array([0.03, 0.0, 0.0]), 0.04)])
    contact = apple.first_contact(q_home)
    assert contact is not None
    assert contact.other == "sphere 0"
    # The box's front face is the optical centre: 0.03 m away, minus the 0.04 + 0.02 m radius.
    assert contact.distance_m == pytest.approx(-0.03, abs=1e-9)
    assert "camera_link vs sphere 0" in contact.describe()
    body = CollisionChecker(client, robot, obstacle_body_ids=[branch])
    contact = body.first_contact(q_home)
    assert contact is not None
    assert contact.other == f"body {branch}"
    down = q_home.copy()
    down[1] = 0.3  # shoulder lift pointing the upper arm below the horizon: into the ground
    contact = free.first_contact(down)
    assert contact is not None
    assert contact.other == "ground"
    folded = np.array([0.0, -math.pi / 2, math.pi, 0.0, math.pi / 2, 0.0])  # forearm on shoulder
    contact = free.first_contact(folded)
    assert contact is not None
    assert contact.other in robot.link_names
    np.testing.assert_allclose(robot.joints(), q_home, atol=1e-12)  # state restored


def test_leaving_out_apple_padding(client: int) -> None:
    """padded_spheres are used as given, apples get apple_padding_m added."""
    robot = UR5e(client)
    cam = robot.world_from_camera(robot.home_joints)[:3, 3]
    centre = cam + np.array([0.045, 0.0, 0.0])  # 4.5 cm in front of the lens (the box face)
    q = robot.home_joints
    assert not CollisionChecker(client, robot, padded_spheres=[(centre, 0.03)]).in_collision(q)
    assert CollisionChecker(client, robot, apples=[(centre, 0.03)]).in_collision(q)
    assert not CollisionChecker(
        client, robot, apples=[(centre, 0.03)], apple_padding_m=0.0
    ).in_collision(q)


def test_free_straight_path_is_used(client: int) -> None:
    """Without obstacles in the way the straight joint path is returned, checked and dense."""
    robot = UR5e(client)
    q_a, q_b = _pan_move(robot)
    checker = CollisionChecker(client, robot)
    res = plan_motion(robot, checker, q_a, q_b)
    assert res.success
    assert res.planner == "straight"
    assert res.reason == "ok"
    _assert_valid_path(checker, res.path, q_a, q_b)
    assert res.path_length_rad == pytest.approx(1.0, abs=1e-9)
    assert res.n_checks >= len(res.path)


def test_blocked_straight_path_is_solved_by_rrtconnect(client: int) -> None:
    """A keep-out sphere on the camera's straight sweep forces RRTConnect; the path avoids it at
    0.25 degree resolution, and the same seed gives the same path."""
    robot = UR5e(client)
    q_a, q_b = _pan_move(robot)
    mid_cam = robot.world_from_camera((q_a + q_b) / 2)[:3, 3]
    checker = CollisionChecker(client, robot, apples=[(mid_cam, 0.05)])
    assert first_colliding(checker, np.stack([q_a, q_b]), math.radians(1.0)) is not None
    res = plan_motion(robot, checker, q_a, q_b, seed=3)
    assert res.success, res.reason
    assert res.planner == "rrtconnect"
    _assert_valid_path(checker, res.path, q_a, q_b)
    assert res.path_length_rad > 1.0  # a detour
    again = plan_motion(robot, checker, q_a, q_b, seed=3)
    assert np.array_equal(again.path, res.path)
    np.testing.assert_allclose(robot.joints(), robot.home_joints, atol=1e-12)


def test_blocked_by_a_branch_body(client: int) -> None:
    """An obstacle body (a vertical bar like a branch) across the sweep is avoided too."""
    robot = UR5e(client)
    q_a, q_b = _pan_move(robot)
    mid_cam = robot.world_from_camera((q_a + q_b) / 2)[:3, 3]
    bar = p.createCollisionShape(
        p.GEOM_BOX, halfExtents=(0.015, 0.015, 0.1), physicsClientId=client
    )
    branch = p.createMultiBody(0, bar, -1, basePosition=mid_cam.tolist(), physicsClientId=client)
    checker = CollisionChecker(client, robot, obstacle_body_ids=[branch])
    res = plan_motion(robot, checker, q_a, q_b, seed=0)
    assert res.success, res.reason
    assert res.planner == "rrtconnect"
    _assert_valid_path(checker, res.path, q_a, q_b)


def test_goal_inside_an_obstacle_fails_with_reason(client: int) -> None:
    """A goal whose camera is inside a keep-out sphere is reported, not raised."""
    robot = UR5e(client)
    q_a, q_b = _pan_move(robot)
    goal_cam = robot.world_from_camera(q_b)[:3, 3]
    checker = CollisionChecker(client, robot, apples=[(goal_cam, 0.05)])
    res = plan_motion(robot, checker, q_a, q_b)
    assert not res.success
    assert res.reason.startswith("goal in collision: camera_link vs sphere 0")
    assert res.path.shape == (0, 6)
    start = plan_motion(robot, checker, q_b, q_a)
    assert not start.success
    assert start.reason.startswith("start in collision")


def test_no_path_in_time_fails_with_reason(client: int) -> None:
    """When the planner's time is up the failure says so."""
    robot = UR5e(client)
    q_a, q_b = _pan_move(robot)
    mid_cam = robot.world_from_camera((q_a + q_b) / 2)[:3, 3]
    checker = CollisionChecker(client, robot, apples=[(mid_cam, 0.05)])
    res = plan_motion(robot, checker, q_a, q_b, timeout_s=1e-4)
    assert not res.success
    assert res.reason.startswith("no collision-free path found")
    assert res.planner == "rrtconnect"


def test_a_check_budget_ends_the_search_after_the_same_work(client: int) -> None:
    """With ``max_checks`` the search is bounded by collision checks, not time: a budget too
    small for the detour fails saying so (and repeats check for check); a sufficient one finds
    the path the unbudgeted search finds (same seed)."""
    robot = UR5e(client)
    q_a, q_b = _pan_move(robot)
    mid_cam = robot.world_from_camera((q_a + q_b) / 2)[:3, 3]
    checker = CollisionChecker(client, robot, apples=[(mid_cam, 0.05)])
    free = plan_motion(robot, checker, q_a, q_b, seed=3)
    assert free.success
    assert free.planner == "rrtconnect"
    short = plan_motion(robot, checker, q_a, q_b, seed=3, max_checks=50)
    assert not short.success
    assert short.reason.startswith("no collision-free path found within its check budget")
    again = plan_motion(robot, checker, q_a, q_b, seed=3, max_checks=50)
    assert again.n_checks == short.n_checks
    enough = plan_motion(robot, checker, q_a, q_b, seed=3, max_checks=10 * free.n_checks)
    assert enough.success
    assert np.array_equal(enough.path, free.path)
    assert enough.n_checks == free.n_checks
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="max_checks must be None or an int > 0"):
            plan_motion(robot, checker, q_a, q_b, max_checks=bad)  # type: ignore[arg-type]


def test_bad_arguments_raise(client: int) -> None:
    """Malformed inputs are ValueErrors naming the argument; limits violations are results."""
    robot = UR5e(client)
    checker = CollisionChecker(client, robot)
    q = robot.home_joints
    with pytest.raises(ValueError, match="q_to"):
        plan_motion(robot, checker, q, np.zeros(3))
    with pytest.raises(ValueError, match="max_step_rad"):
        plan_motion(robot, checker, q, q, max_step_rad=0.0)
    with pytest.raises(ValueError, match="apple_padding_m"):
        CollisionChecker(client, robot, apple_padding_m=-0.01)
    with pytest.raises(ValueError, match="obstacle_body_ids"):
        CollisionChecker(client, robot, obstacle_body_ids=[robot.body_id])
    beyond = q.copy()
    beyond[2] = 3.5  # elbow limit is pi
    res = plan_motion(robot, checker, q, beyond)
    assert not res.success
    assert "outside the joint limits" in res.reason


def _ompl_space() -> tuple[object, object]:
    """A 6-D joint box and its SpaceInformation (OMPL's default motion validator)."""
    import ompl.base as ob

    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    bounds.setLow(-2 * math.pi)
    bounds.setHigh(2 * math.pi)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    return space, si


def _ompl_state(space: object, q: np.ndarray) -> object:
    state = space.allocState()  # type: ignore[attr-defined]
    for j in range(6):
        state[j] = float(q[j])
    return state


def test_ompl_interpolates_joint_states_as_the_core_does() -> None:
    """The core's motion check rebuilds OMPL's states between two states as
    ``a + (b - a) * t``; OMPL's own interpolation gives those bits exactly (500 random pairs
    and fractions)."""
    space, _ = _ompl_space()
    rng = np.random.default_rng(4)
    out = space.allocState()  # type: ignore[attr-defined]
    for _ in range(500):
        a, b = rng.uniform(-6, 6, 6), rng.uniform(-6, 6, 6)
        n = int(rng.integers(2, 400))
        t = int(rng.integers(1, n)) / n
        space.interpolate(_ompl_state(space, a), _ompl_state(space, b), t, out)  # type: ignore[attr-defined]
        got = np.array([out[j] for j in range(6)])
        assert np.array_equal(got, a + (b - a) * t)


def test_core_motion_check_equals_ompls_discrete_motion_validator(client: int) -> None:
    """``motion_is_valid`` answers what OMPL's ``DiscreteMotionValidator`` answers, with as
    many configurations checked as the validator's calls to the state-validity checker, on
    300 motions among keep-out spheres (free and blocked ones, short and long)."""
    robot = UR5e(client)
    rng = np.random.default_rng(7)
    home = robot.home_joints
    cameras = [robot.world_from_camera(home + rng.normal(0, 0.6, 6))[:3, 3] for _ in range(6)]
    apples = [(c, 0.06) for c in cameras]
    checker = CollisionChecker(client, robot, apples=apples, self_collision=True)
    space, si = _ompl_space()
    calls = [0]

    def valid(state: object) -> bool:
        calls[0] += 1
        return checker.is_valid(np.array([state[j] for j in range(6)]))  # type: ignore[index]

    si.setStateValidityChecker(valid)  # type: ignore[attr-defined]
    si.setStateValidityCheckingResolution(math.radians(1.0) / space.getMaximumExtent())  # type: ignore[attr-defined]
    si.setup()  # type: ignore[attr-defined]
    outcomes = set()
    for _ in range(300):
        a = home + rng.normal(0, 0.4, 6)
        while not checker.is_valid(a):
            a = home + rng.normal(0, 0.4, 6)
        b = a + rng.normal(0, 0.5, 6) * rng.choice([0.05, 1.0])
        s1, s2 = _ompl_state(space, a), _ompl_state(space, b)
        calls[0] = 0
        want = bool(si.checkMotion(s1, s2))  # type: ignore[attr-defined]
        before = checker.n_checks
        got = checker.core.motion_is_valid(a, b, space.validSegmentCount(s1, s2))  # type: ignore[attr-defined]
        assert got == want
        assert checker.n_checks - before == calls[0]
        outcomes.add((want, calls[0] > 3))
    assert outcomes == {(True, True), (True, False), (False, True), (False, False)}


def test_plans_with_the_core_motion_check_equal_plans_with_ompls(
    client: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """RRTConnect with the core's motion check finds the same path after the same number of
    checks as with OMPL's default motion validator (same seed), around a keep-out sphere."""
    from applenbv.world.robot import motion

    robot = UR5e(client)
    q_a, q_b = _pan_move(robot)
    mid_cam = robot.world_from_camera((q_a + q_b) / 2)[:3, 3]
    checker = CollisionChecker(client, robot, apples=[(mid_cam, 0.05)])
    calls: list[int] = []
    real = motion._core_motion_validator

    def spying(ob: object) -> object:
        class Spy(real(ob)):  # type: ignore[misc]
            def checkMotion(self, *states: object) -> bool:  # noqa: N802
                calls.append(1)
                return bool(super().checkMotion(*states))

        return Spy

    with monkeypatch.context() as patch:
        patch.setattr(motion, "_core_motion_validator", spying)
        core = [plan_motion(robot, checker, q_a, q_b, seed=s) for s in (3, 4)]
    assert len(calls) > 10  # the searches checked their motions in the core
    monkeypatch.setattr(motion, "_install_motion_validator", lambda *_: None)
    default = [plan_motion(robot, checker, q_a, q_b, seed=s) for s in (3, 4)]
    for c, d in zip(core, default, strict=True):
        assert c.success
        assert d.success
        assert c.planner == d.planner == "rrtconnect"
        assert np.array_equal(c.path, d.path)
        assert c.n_checks == d.n_checks
