"""The UR5e URDF reproduces UR's DH kinematics; the robot class validates input; home pose."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from applenbv.world.robot import (
    DH_A_M,
    DH_ALPHA_RAD,
    DH_D_M,
    JOINT_LIMITS_RAD,
    UR5e,
    ur5e_urdf,
)
from applenbv.world.robot.kinematics import URDF_PATH, geometric_jacobian, pose_errors


@pytest.fixture
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _dh_reference(q: np.ndarray) -> np.ndarray:
    """Textbook standard-DH product written independently of the package's code."""
    t = np.eye(4)
    for theta, d, a, alpha in zip(q, DH_D_M, DH_A_M, DH_ALPHA_RAD, strict=True):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        t = t @ np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return t


def test_dh_table_is_ur5e() -> None:
    """The DH constants are Universal Robots' published UR5e values."""
    assert DH_D_M == (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
    assert DH_A_M == (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
    assert pytest.approx((math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0)) == DH_ALPHA_RAD


def test_urdf_fk_matches_dh_over_1000_random_configurations(client: int) -> None:
    """PyBullet's tool0/camera link poses equal the DH chain within 0.5 mm and 0.05 degrees."""
    base = np.array([0.1, -0.2, 0.05])
    robot = UR5e(client, base_in_world=base, camera_offset_m=0.07)
    world_from_base = np.eye(4)
    world_from_base[:3, 3] = base
    rng = np.random.default_rng(42)
    worst_pos, worst_ang = 0.0, 0.0
    for _ in range(1000):
        q = rng.uniform(JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1])
        robot.set_joints(q)
        tool0_ref = world_from_base @ _dh_reference(q)
        camera_ref = tool0_ref.copy()
        camera_ref[:3, 3] += 0.07 * tool0_ref[:3, 2]
        for link, ref, analytic in (
            ("tool0", tool0_ref, robot.world_from_tool0(q)),
            ("camera_link", camera_ref, robot.world_from_camera(q)),
        ):
            for pose in (robot.pybullet_link_pose(link), analytic):
                pos_err, ang_err = pose_errors(ref, pose)
                worst_pos, worst_ang = max(worst_pos, pos_err), max(worst_ang, ang_err)
    assert worst_pos <= 0.5e-3
    assert worst_ang <= math.radians(0.05)


def test_joint_limits_in_pybullet(client: int) -> None:
    """Joint limits are +-2 pi, elbow +-pi, both in the class and in the loaded URDF."""
    robot = UR5e(client)
    expected = np.array([[-2 * math.pi, 2 * math.pi]] * 6)
    expected[2] = (-math.pi, math.pi)
    np.testing.assert_allclose(robot.joint_limits_rad, expected)
    for j, idx in enumerate(robot.joint_indices):
        info = p.getJointInfo(robot.body_id, idx, physicsClientId=client)
        assert info[8] == pytest.approx(expected[j, 0])
        assert info[9] == pytest.approx(expected[j, 1])


def test_set_joints_round_trip(client: int) -> None:
    """joints() returns what set_joints() set."""
    robot = UR5e(client)
    q = np.array([0.3, -1.2, 0.9, -0.4, 1.1, 2.5])
    robot.set_joints(q)
    np.testing.assert_allclose(robot.joints(), q, atol=1e-12)


def test_home_pose_is_the_start_view(client: int) -> None:
    """Home: camera at (0.30, 0, 0.75) m, optical axis +x, image x = -y, image y = -z (world)."""
    robot = UR5e(client)
    np.testing.assert_allclose(robot.joints(), robot.home_joints, atol=1e-12)
    cam = robot.world_from_camera(robot.home_joints)
    np.testing.assert_allclose(cam[:3, 3], (0.30, 0.0, 0.75), atol=1e-6)
    np.testing.assert_allclose(cam[:3, 2], (1.0, 0.0, 0.0), atol=1e-6)
    np.testing.assert_allclose(cam[:3, 0], (0.0, -1.0, 0.0), atol=1e-6)
    np.testing.assert_allclose(cam[:3, 1], (0.0, 0.0, -1.0), atol=1e-6)


def test_camera_looks_along_tool_z(client: int) -> None:
    """The camera frame is tool0 shifted by the offset along tool +z, with the same axes."""
    robot = UR5e(client, camera_offset_m=0.12)
    q = np.array([0.5, -1.0, 1.2, 0.3, -0.7, 1.9])
    tool0, cam = robot.world_from_tool0(q), robot.world_from_camera(q)
    np.testing.assert_allclose(cam[:3, :3], tool0[:3, :3], atol=1e-12)
    np.testing.assert_allclose(cam[:3, 3], tool0[:3, 3] + 0.12 * tool0[:3, 2], atol=1e-12)


def test_jacobian_matches_finite_differences(client: int) -> None:
    """The geometric Jacobian of the camera point equals numerical differentiation of FK."""
    robot = UR5e(client)
    q = np.array([0.4, -1.3, 1.1, -0.6, 0.9, 0.2])
    cam = robot.world_from_camera(q)
    jac = geometric_jacobian(robot.link_frames(q), cam[:3, 3])
    h = 1e-7
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        cam2 = robot.world_from_camera(q + dq)
        np.testing.assert_allclose((cam2[:3, 3] - cam[:3, 3]) / h, jac[:3, j], atol=1e-5)
        skew = (cam2[:3, :3] - cam[:3, :3]) / h @ cam[:3, :3].T
        omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(omega, jac[3:, j], atol=1e-5)


def test_shipped_urdf_is_the_generated_one() -> None:
    """ur5e.urdf in the package is exactly ur5e_urdf() with the default 5 cm camera offset."""
    assert URDF_PATH.read_text(encoding="utf-8") == ur5e_urdf()


def test_urdf_has_tool0_and_camera_links(client: int) -> None:
    """The URDF names tool0 and camera_link, and the camera body has a collision box."""
    robot = UR5e(client)
    cam_idx = robot.link_index("camera_link")
    shapes = p.getCollisionShapeData(robot.body_id, cam_idx, physicsClientId=client)
    assert len(shapes) == 1
    assert shapes[0][2] == p.GEOM_BOX
    assert robot.link_index("tool0") >= 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"camera_offset_m": 0.0}, "camera_offset_m"),
        ({"camera_offset_m": float("nan")}, "camera_offset_m"),
        ({"base_in_world": (0.0, 1.0)}, "base_in_world"),
    ],
)
def test_bad_arguments_raise(client: int, kwargs: dict[str, object], match: str) -> None:
    """Bad constructor arguments are ValueErrors naming the argument."""
    with pytest.raises(ValueError, match=match):
        UR5e(client, **kwargs)  # type: ignore[arg-type]


def test_bad_joint_vector_raises(client: int) -> None:
    """A joint vector of the wrong length is a ValueError saying what is expected."""
    robot = UR5e(client)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        robot.world_from_camera(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        robot.set_joints([0, 0, float("inf"), 0, 0, 0])


def test_disconnected_client_raises() -> None:
    """A client id that is not connected is rejected with a clear message."""
    cid = p.connect(p.DIRECT)
    p.disconnect(cid)
    with pytest.raises(ValueError, match="connected PyBullet client"):
        UR5e(cid)
