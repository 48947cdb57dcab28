"""UR5e kinematics from Universal Robots' published DH parameters, and the PyBullet model.

Frames
------
The robot base frame is UR's DH base frame ``F0`` (z up along the shoulder-pan axis) translated to
``base_in_world`` (no rotation); at ``q = 0`` the arm stretches horizontally along world -x. The
start pose :data:`HOME_JOINTS_RAD` is a tucked pose, wrist above the shoulder, with the camera in
front of the base looking along +x. The standard DH chain is
``F_i = F_{i-1} Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.

The URDF links are placed so that the kinematic chain of the URDF is the DH chain exactly:
URDF link ``i`` (``shoulder_link`` ... ``wrist_3_link``) has the frame ``F_{i-1} Rz(q_i)`` (its z
axis is joint ``i``'s axis), joint ``i+1`` has the fixed origin ``Tz(d_i) Tx(a_i) Rx(alpha_i)``,
``tool0`` is the DH flange frame ``F6`` and ``camera_link`` is ``F6 Tz(camera_offset_m)`` with the
same orientation. The camera frame is the OpenCV optical frame: +z forward (tool +z), +x image
right, +y image down, so ``world_from_camera(q)[:3, 2]`` is the viewing direction.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

N_JOINTS = 6
"""Number of arm joints."""

DH_D_M: tuple[float, ...] = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
"""UR5e DH link offsets d_i (m), as published by Universal Robots."""
DH_A_M: tuple[float, ...] = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
"""UR5e DH link lengths a_i (m)."""
DH_ALPHA_RAD: tuple[float, ...] = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
"""UR5e DH link twists alpha_i (rad)."""

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
"""URDF names of the six revolute joints, base to flange."""
LINK_NAMES: tuple[str, ...] = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
"""URDF names of the six moving links (child of joint i)."""
BASE_LINK = "base_link"
TOOL0_LINK = "tool0"
CAMERA_LINK = "camera_link"

JOINT_LIMITS_RAD: FloatArray = np.array(
    [[-2 * math.pi, 2 * math.pi]] * 2 + [[-math.pi, math.pi]] + [[-2 * math.pi, 2 * math.pi]] * 3,
    dtype=np.float64,
)
"""(6, 2) lower/upper joint limits (rad): +-2 pi, elbow +-pi (UR5e data sheet)."""

HOME_JOINTS_RAD: tuple[float, ...] = (
    2.05229214831886,
    -2.008699849761219,
    1.1286274673503258,
    0.8800723824108935,
    0.4814958215239631,
    -math.pi,
)
"""Start configuration (rad), elbow up: with the default 5 cm camera offset and the base at the
origin the camera is at (0.30, 0.0, 0.75) m looking along world +x, image x = world -y, image
y = world -z. The seed's (0.25, 0, 0.75) is not reachable looking along +x: the wrist would have
to come within d4 = 0.1333 m of the shoulder-pan axis (the closest such pose puts the camera at
x = 0.283 m), so the start is 5 cm further out. Solved once with the DLS polish of
:mod:`applenbv.world.robot.ik`; a test checks it."""

DEFAULT_CAMERA_OFFSET_M = 0.05
"""Distance (m) from the flange (tool0) to the camera's optical centre along tool +z."""
CAMERA_BODY_SIZE_M: tuple[float, float] = (0.09, 0.03)
"""Camera body box width along camera x and height along camera y (m); its depth along z spans
the flange to the optical centre (the camera offset)."""


# --------------------------------------------------------------------------------------------
# Collision geometry, in the URDF link frames (see the module docstring)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Shape:
    """One collision primitive of a robot link, in that link's frame.

    Attributes
    ----------
    link : str
        URDF link name.
    kind : {"capsule", "cylinder", "box"}
        Capsule: segment ``p0``-``p1`` swept by a ball of ``radius``. Cylinder: flat-ended, axis
        ``p0``-``p1``. Box: centre ``(p0 + p1) / 2``, z axis along ``p1 - p0`` (its length is the
        box depth), x/y half sizes ``half_xy_m`` along the link's x and y axes (boxes here are
        axis-aligned in their link frame).
    p0, p1 : tuple of float
        Axis end points (m) in the link frame.
    radius : float
        Radius (m) for capsules and cylinders, 0 for boxes.
    half_xy_m : tuple of float
        Box half sizes (m) along link x and y; unused otherwise.
    """

    link: str
    kind: Literal["capsule", "cylinder", "box"]
    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float = 0.0
    half_xy_m: tuple[float, float] = (0.0, 0.0)


# Offsets of the real UR5e links along the joint axes (ur_description: shoulder_offset 0.138,
# elbow_offset 0.131); they do not change the kinematics, only where the tubes sit.
_UPPER_ARM_Z_M = 0.138
_FOREARM_Z_M = 0.138 - 0.131

ARM_SHAPES: tuple[Shape, ...] = (
    Shape(BASE_LINK, "cylinder", (0.0, 0.0, 0.0), (0.0, 0.0, 0.10), 0.075),
    Shape("shoulder_link", "capsule", (0.0, 0.0, 0.10), (0.0, 0.0, 0.1625), 0.06),
    Shape("upper_arm_link", "capsule", (0.0, 0.0, 0.0), (0.0, 0.0, _UPPER_ARM_Z_M), 0.06),
    Shape(
        "upper_arm_link",
        "capsule",
        (0.0, 0.0, _UPPER_ARM_Z_M),
        (DH_A_M[1], 0.0, _UPPER_ARM_Z_M),
        0.05,
    ),
    Shape(
        "upper_arm_link", "capsule", (DH_A_M[1], 0.0, _UPPER_ARM_Z_M), (DH_A_M[1], 0.0, 0.02), 0.05
    ),
    Shape(
        "forearm_link", "capsule", (0.0, 0.0, _FOREARM_Z_M), (DH_A_M[2], 0.0, _FOREARM_Z_M), 0.038
    ),
    Shape("wrist_1_link", "capsule", (0.0, 0.0, 0.0), (0.0, 0.0, DH_D_M[3]), 0.045),
    Shape("wrist_2_link", "capsule", (0.0, 0.0, 0.0), (0.0, 0.0, DH_D_M[4]), 0.045),
    Shape("wrist_3_link", "cylinder", (0.0, 0.0, 0.02), (0.0, 0.0, DH_D_M[5]), 0.045),
)
"""Collision primitives of the arm (sized like the real UR5e: base 0.15 m, shoulder and joint
housings 0.12 m, upper arm 0.10 m, forearm 0.076 m, wrists 0.09 m in diameter)."""


def camera_shape(camera_offset_m: float) -> Shape:
    """The camera body: a box from the flange to the optical centre, in ``camera_link``'s frame."""
    half_x, half_y = CAMERA_BODY_SIZE_M[0] / 2, CAMERA_BODY_SIZE_M[1] / 2
    return Shape(
        CAMERA_LINK, "box", (0.0, 0.0, -camera_offset_m), (0.0, 0.0, 0.0), 0.0, (half_x, half_y)
    )


ALLOWED_SELF_PAIRS: frozenset[frozenset[str]] = frozenset(
    frozenset(p)
    for p in (
        (BASE_LINK, "shoulder_link"),
        ("shoulder_link", "upper_arm_link"),
        ("upper_arm_link", "forearm_link"),
        ("forearm_link", "wrist_1_link"),
        ("wrist_1_link", "wrist_2_link"),
        ("wrist_2_link", "wrist_3_link"),
        ("wrist_3_link", CAMERA_LINK),
        ("wrist_1_link", "wrist_3_link"),
    )
)
"""Link pairs never checked against each other: neighbours in the chain (their shapes overlap at
the joints by design) and wrist 1/wrist 3, which the real wrist geometry keeps apart (MoveIt's UR
configuration disables the same pair)."""

NEVER_SELF_PAIRS: frozenset[frozenset[str]] = frozenset(
    frozenset(p)
    for p in (
        # The upper-arm shapes stay above z = d1 - 0.06 > 0.10 (base top) near the base axis and
        # its tube sweeps a disc 0.138 m from the axis, beyond 0.075 + 0.05.
        (BASE_LINK, "upper_arm_link"),
        # Along the (parallel) axes of joints 2-4 the forearm tube spans [-0.031, 0.045] m and
        # the wrist 2 capsule [0.088, 0.178] m.
        ("forearm_link", "wrist_2_link"),
        # The camera box sits >= d6 along the flange axis and the wrist 2 capsule within 0.045 m
        # of the wrist 2 axis, which is perpendicular to it; wrist 1 is d5 - 0.045 = 0.055 m
        # (> 0.045 m radius) off to the side of the box along the wrist 2 axis.
        ("wrist_2_link", CAMERA_LINK),
        ("wrist_1_link", CAMERA_LINK),
    )
)
"""Link pairs that cannot touch whatever the joints (argued geometrically per pair); skipped to
save PyBullet queries."""


# --------------------------------------------------------------------------------------------
# DH forward kinematics
# --------------------------------------------------------------------------------------------


def _rot_z(theta: float) -> FloatArray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)


def dh_fixed(i: int) -> FloatArray:
    """The fixed part ``Tz(d_i) Tx(a_i) Rx(alpha_i)`` of DH row ``i`` (0-based) as 4x4."""
    d, a, al = DH_D_M[i], DH_A_M[i], DH_ALPHA_RAD[i]
    c, s = math.cos(al), math.sin(al)
    return np.array([[1, 0, 0, a], [0, c, -s, 0], [0, s, c, d], [0, 0, 0, 1]], dtype=np.float64)


_DH_FIXED: tuple[FloatArray, ...] = tuple(dh_fixed(i) for i in range(N_JOINTS))


def check_joints(q: ArrayLike, name: str = "q") -> FloatArray:
    """Return ``q`` as a float64 (6,) array or raise ``ValueError`` naming ``name``."""
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"{name} must have shape (6,) (one angle per joint, rad), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def link_frames(q: ArrayLike, world_from_base: FloatArray | None = None) -> FloatArray:
    """World frames of the six URDF moving links plus the flange.

    Parameters
    ----------
    q : array_like, shape (6,)
        Joint angles (rad).
    world_from_base : ndarray, shape (4, 4), optional
        Pose of the DH base frame; identity if omitted.

    Returns
    -------
    ndarray, shape (7, 4, 4)
        ``[i]`` for ``i < 6`` is URDF link ``LINK_NAMES[i]`` (= ``F_i-1 Rz(q_i)``; its z axis is
        joint ``i``'s axis through its origin); ``[6]`` is the flange ``tool0`` (DH ``F6``).
    """
    qa = check_joints(q)
    frames = np.empty((N_JOINTS + 1, 4, 4), dtype=np.float64)
    t = np.eye(4) if world_from_base is None else world_from_base
    for i in range(N_JOINTS):
        t = t @ _rot_z(float(qa[i]))
        frames[i] = t
        t = t @ _DH_FIXED[i]
    frames[N_JOINTS] = t
    return frames


def translation(offset_m: float) -> FloatArray:
    """Homogeneous translation by ``offset_m`` along z."""
    t = np.eye(4)
    t[2, 3] = offset_m
    return t


def geometric_jacobian(frames: FloatArray, point_in_world: FloatArray) -> FloatArray:
    """(6, 6) geometric Jacobian of a point rigidly attached to the flange.

    Rows 0-2: linear velocity of ``point_in_world``; rows 3-5: angular velocity (world frame).
    ``frames`` is the output of :func:`link_frames`.
    """
    axes = frames[:N_JOINTS, :3, 2]
    lever = point_in_world - frames[:N_JOINTS, :3, 3]
    jac = np.empty((6, N_JOINTS), dtype=np.float64)
    jac[0] = axes[:, 1] * lever[:, 2] - axes[:, 2] * lever[:, 1]
    jac[1] = axes[:, 2] * lever[:, 0] - axes[:, 0] * lever[:, 2]
    jac[2] = axes[:, 0] * lever[:, 1] - axes[:, 1] * lever[:, 0]
    jac[3:] = axes.T
    return jac


def rotation_error(r_target: FloatArray, r_current: FloatArray) -> FloatArray:
    """Rotation vector (world frame, rad) taking ``r_current`` to ``r_target``."""
    r_err = r_target @ r_current.T
    cos_angle = float(np.clip((np.trace(r_err) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos_angle)
    axis_raw = np.array(
        [r_err[2, 1] - r_err[1, 2], r_err[0, 2] - r_err[2, 0], r_err[1, 0] - r_err[0, 1]]
    )
    if angle < 1e-9:
        return 0.5 * axis_raw
    if math.pi - angle < 1e-3:
        # Near 180 degrees the antisymmetric part vanishes: the axis comes from the symmetric
        # part, (R + R^T) / 2 = cos(a) I + (1 - cos(a)) k k^T, its sign from the antisymmetric.
        kkt = ((r_err + r_err.T) / 2.0 - cos_angle * np.eye(3)) / (1.0 - cos_angle)
        j = int(np.argmax(np.diag(kkt)))
        axis = kkt[:, j] / math.sqrt(kkt[j, j])
        if float(axis @ axis_raw) < 0.0:
            axis = -axis
        return np.asarray(axis / np.linalg.norm(axis) * angle, dtype=np.float64)
    return np.asarray(axis_raw * (angle / (2.0 * math.sin(angle))), dtype=np.float64)


def pose_errors(target: FloatArray, current: FloatArray) -> tuple[float, float]:
    """Position error (m) and rotation angle error (rad) between two 4x4 poses."""
    pos = float(np.linalg.norm(target[:3, 3] - current[:3, 3]))
    r_err = target[:3, :3] @ current[:3, :3].T
    cos_angle = float(np.clip((np.trace(r_err) - 1.0) / 2.0, -1.0, 1.0))
    return pos, math.acos(cos_angle)


def check_pose(pose: ArrayLike, name: str) -> FloatArray:
    """Return a 4x4 rigid transform as float64 or raise ``ValueError`` naming ``name``."""
    arr = np.asarray(pose, dtype=np.float64)
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) homogeneous transform, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    rot = arr[:3, :3]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
        raise ValueError(f"{name}[:3, :3] must be a rotation matrix (orthonormal, det +1)")
    if not np.allclose(arr[3], (0.0, 0.0, 0.0, 1.0)):
        raise ValueError(f"{name} last row must be (0, 0, 0, 1), got {arr[3].tolist()}")
    return arr


def check_point3(value: Sequence[float] | ArrayLike, name: str) -> FloatArray:
    """Return a finite (3,) float64 point or raise ``ValueError`` naming ``name``."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (m), got {value!r}")
    return arr


# --------------------------------------------------------------------------------------------
# URDF generated from the DH table
# --------------------------------------------------------------------------------------------

_LINK_MASS_KG: dict[str, float] = {
    BASE_LINK: 4.0,
    "shoulder_link": 3.761,
    "upper_arm_link": 8.058,
    "forearm_link": 2.846,
    "wrist_1_link": 1.37,
    "wrist_2_link": 1.3,
    "wrist_3_link": 0.365,
    TOOL0_LINK: 0.001,
    CAMERA_LINK: 0.1,
}
"""Link masses (kg): UR's published UR5e values; tool0 is a massless frame (1 g for PyBullet),
the camera about a D435's weight."""


def _rpy_from_matrix(rot: FloatArray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (``R = Rz(yaw) Ry(pitch) Rx(roll)``) of a rotation matrix."""
    pitch = math.asin(float(np.clip(-rot[2, 0], -1.0, 1.0)))
    if abs(rot[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(rot[2, 1], rot[2, 2])
        yaw = math.atan2(rot[1, 0], rot[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-rot[0, 1], rot[1, 1])
    return roll, pitch, yaw


def _rotation_z_to(direction: FloatArray) -> FloatArray:
    """A rotation matrix whose z column is the unit vector ``direction``."""
    z = direction / np.linalg.norm(direction)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _fmt(values: Sequence[float]) -> str:
    return " ".join(f"{0.0 if abs(v) < 1e-15 else v:.12g}" for v in values)


def _origin_xml(xyz: Sequence[float], rot: FloatArray) -> str:
    return f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(_rpy_from_matrix(rot))}"/>'


def _shape_xml(shape: Shape) -> str:
    p0, p1 = np.array(shape.p0), np.array(shape.p1)
    centre = (p0 + p1) / 2.0
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    if shape.kind == "box":
        rot = np.eye(3)
        size = (2 * shape.half_xy_m[0], 2 * shape.half_xy_m[1], length)
        geom = f'<box size="{_fmt(size)}"/>'
    else:
        rot = _rotation_z_to(axis)
        tag = "capsule" if shape.kind == "capsule" else "cylinder"
        geom = f'<{tag} radius="{_fmt([shape.radius])}" length="{_fmt([length])}"/>'
    origin = _origin_xml(centre, rot)
    return (
        f"    <visual>{origin}<geometry>{geom}</geometry>"
        f'<material name="{"camera" if shape.kind == "box" else "arm"}"/></visual>\n'
        f"    <collision>{origin}<geometry>{geom}</geometry></collision>\n"
    )


def _inertial_xml(link: str, shapes: Sequence[Shape]) -> str:
    """Inertia of a solid box bounding the link's shapes, with the link's real mass."""
    mass = _LINK_MASS_KG[link]
    if shapes:
        pts = []
        for s in shapes:
            pad = np.array([*s.half_xy_m, 0.0]) if s.kind == "box" else np.full(3, s.radius)
            for end in (s.p0, s.p1):
                pts.extend([np.array(end) - pad, np.array(end) + pad])
        lo, hi = np.min(pts, axis=0), np.max(pts, axis=0)
        centre, ext = (lo + hi) / 2.0, hi - lo
    else:
        centre, ext = np.zeros(3), np.full(3, 0.01)
    ixx = mass / 12.0 * (ext[1] ** 2 + ext[2] ** 2)
    iyy = mass / 12.0 * (ext[0] ** 2 + ext[2] ** 2)
    izz = mass / 12.0 * (ext[0] ** 2 + ext[1] ** 2)
    return (
        f'    <inertial><origin xyz="{_fmt(centre)}" rpy="0 0 0"/><mass value="{_fmt([mass])}"/>'
        f'<inertia ixx="{_fmt([ixx])}" ixy="0" ixz="0" iyy="{_fmt([iyy])}" iyz="0" '
        f'izz="{_fmt([izz])}"/></inertial>\n'
    )


def _link_xml(link: str, shapes: Sequence[Shape]) -> str:
    body = "".join(_shape_xml(s) for s in shapes)
    return f'  <link name="{link}">\n{_inertial_xml(link, shapes)}{body}  </link>\n'


def _joint_xml(
    name: str, parent: str, child: str, origin: FloatArray, limits: FloatArray | None
) -> str:
    xml_origin = _origin_xml(origin[:3, 3].tolist(), origin[:3, :3])
    if limits is None:
        return (
            f'  <joint name="{name}" type="fixed">{xml_origin}'
            f'<parent link="{parent}"/><child link="{child}"/></joint>\n'
        )
    return (
        f'  <joint name="{name}" type="revolute">{xml_origin}'
        f'<parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/>'
        f'<limit lower="{_fmt([limits[0]])}" upper="{_fmt([limits[1]])}" effort="150" '
        f'velocity="3.14"/></joint>\n'
    )


def check_camera_offset(camera_offset_m: float) -> float:
    """Validate the flange-to-camera offset (m): finite, within [0.01, 0.5]."""
    value = float(camera_offset_m)
    if not math.isfinite(value) or not 0.01 <= value <= 0.5:
        raise ValueError(
            "camera_offset_m must be a distance in [0.01, 0.5] m along tool z, "
            f"got {camera_offset_m!r}"
        )
    return value


def ur5e_urdf(camera_offset_m: float = DEFAULT_CAMERA_OFFSET_M) -> str:
    """URDF text of the UR5e with the wrist camera, generated from the DH table.

    Parameters
    ----------
    camera_offset_m : float
        Flange-to-optical-centre distance along tool +z (m), in [0.01, 0.5]; default 0.05.

    Returns
    -------
    str
        The URDF document; ``ur5e.urdf`` in this package is this text for the default offset.
    """
    offset = check_camera_offset(camera_offset_m)
    shapes_by_link: dict[str, list[Shape]] = {}
    for s in (*ARM_SHAPES, camera_shape(offset)):
        shapes_by_link.setdefault(s.link, []).append(s)
    chain = (BASE_LINK, *LINK_NAMES)
    parts = [
        '<?xml version="1.0"?>\n',
        "<!-- Generated by applenbv.world.robot.kinematics.ur5e_urdf from UR's published UR5e DH\n"
        f"     parameters; camera offset {_fmt([offset])} m. Do not edit by hand. -->\n",
        '<robot name="ur5e_camera">\n',
        '  <material name="arm"><color rgba="0.7 0.7 0.72 1"/></material>\n',
        '  <material name="camera"><color rgba="0.15 0.15 0.15 1"/></material>\n',
    ]
    for link in (*chain, TOOL0_LINK, CAMERA_LINK):
        parts.append(_link_xml(link, shapes_by_link.get(link, [])))
    for i, name in enumerate(JOINT_NAMES):
        origin = np.eye(4) if i == 0 else _DH_FIXED[i - 1]
        parts.append(_joint_xml(name, chain[i], chain[i + 1], origin, JOINT_LIMITS_RAD[i]))
    parts.append(_joint_xml("flange_joint", LINK_NAMES[-1], TOOL0_LINK, _DH_FIXED[-1], None))
    parts.append(_joint_xml("camera_joint", TOOL0_LINK, CAMERA_LINK, translation(offset), None))
    parts.append("</robot>\n")
    return "".join(parts)


# --------------------------------------------------------------------------------------------
# The robot in a PyBullet client
# --------------------------------------------------------------------------------------------

URDF_PATH = Path(__file__).with_name("ur5e.urdf")
"""The shipped URDF (default 5 cm camera offset)."""


def _matrix_from_pybullet(
    client: int, position: Sequence[float], quat_xyzw: Sequence[float]
) -> FloatArray:
    pose = np.eye(4)
    pose[:3, :3] = np.reshape(p.getMatrixFromQuaternion(quat_xyzw, physicsClientId=client), (3, 3))
    pose[:3, 3] = position
    return pose


class UR5e:
    """A UR5e with a wrist camera loaded into a PyBullet client.

    Parameters
    ----------
    client : int
        PyBullet physics client id (from ``pybullet.connect``); no global client is used.
    base_in_world : sequence of 3 float, keyword-only
        Position (m) of the DH base frame (on the floor, under the shoulder) in world.
    camera_offset_m : float, keyword-only
        Flange-to-optical-centre distance along tool +z (m), in [0.01, 0.5]; default 0.05.

    Notes
    -----
    Forward kinematics (:meth:`world_from_tool0`, :meth:`world_from_camera`) is the analytic DH
    chain in numpy and does not touch PyBullet; :meth:`pybullet_link_pose` reads PyBullet's own
    link state (used to check that the URDF reproduces the DH chain).
    """

    def __init__(
        self,
        client: int,
        *,
        base_in_world: Sequence[float] = (0.0, 0.0, 0.0),
        camera_offset_m: float = DEFAULT_CAMERA_OFFSET_M,
    ) -> None:
        if not isinstance(client, int) or not p.isConnected(physicsClientId=client):
            raise ValueError(
                f"client must be the id of a connected PyBullet client, got {client!r}"
            )
        self.client = client
        self.camera_offset_m = check_camera_offset(camera_offset_m)
        self.base_in_world = check_point3(base_in_world, "base_in_world")
        self.world_from_base = np.eye(4)
        self.world_from_base[:3, 3] = self.base_in_world
        self.tool0_from_camera = translation(self.camera_offset_m)
        self.body_id = self._load()
        self._link_index = self._find_links()
        self.joint_indices: tuple[int, ...] = tuple(self._joint_index_of(n) for n in JOINT_NAMES)
        self.joint_limits_rad: FloatArray = JOINT_LIMITS_RAD.copy()
        self.shapes: tuple[Shape, ...] = (*ARM_SHAPES, camera_shape(self.camera_offset_m))
        self.set_joints(self.home_joints)

    def _load(self) -> int:
        kwargs = {
            "basePosition": self.base_in_world.tolist(),
            "useFixedBase": True,
            "physicsClientId": self.client,
        }
        if self.camera_offset_m == DEFAULT_CAMERA_OFFSET_M and URDF_PATH.is_file():
            return int(p.loadURDF(str(URDF_PATH), **kwargs))
        with tempfile.TemporaryDirectory(prefix="applenbv_ur5e_") as tmp:
            path = Path(tmp) / "ur5e.urdf"
            path.write_text(ur5e_urdf(self.camera_offset_m), encoding="utf-8")
            return int(p.loadURDF(str(path), **kwargs))

    def _find_links(self) -> dict[str, int]:
        links = {BASE_LINK: -1}
        for j in range(p.getNumJoints(self.body_id, physicsClientId=self.client)):
            info = p.getJointInfo(self.body_id, j, physicsClientId=self.client)
            links[info[12].decode()] = j
        return links

    def _joint_index_of(self, name: str) -> int:
        for j in range(p.getNumJoints(self.body_id, physicsClientId=self.client)):
            info = p.getJointInfo(self.body_id, j, physicsClientId=self.client)
            if info[1].decode() == name:
                return j
        raise RuntimeError(f"joint {name} missing from the UR5e URDF (bug)")

    def link_index(self, link: str) -> int:
        """PyBullet link index of a URDF link name (-1 for ``base_link``)."""
        if link not in self._link_index:
            raise ValueError(f"link must be one of {sorted(self._link_index)}, got {link!r}")
        return self._link_index[link]

    @property
    def link_names(self) -> tuple[str, ...]:
        """All URDF link names, base first."""
        return (BASE_LINK, *LINK_NAMES, TOOL0_LINK, CAMERA_LINK)

    @property
    def home_joints(self) -> FloatArray:
        """(6,) start configuration (rad): camera at (0.30, 0, 0.75) m looking along +x."""
        return np.array(HOME_JOINTS_RAD, dtype=np.float64)

    def set_joints(self, q: ArrayLike) -> None:
        """Teleport the joints to ``q`` (rad, shape (6,)) in the PyBullet client."""
        qa = check_joints(q)
        p.resetJointStatesMultiDof(
            self.body_id,
            self.joint_indices,
            [[float(v)] for v in qa],
            physicsClientId=self.client,
        )

    def joints(self) -> FloatArray:
        """(6,) current joint angles (rad) in the PyBullet client."""
        states = p.getJointStates(self.body_id, self.joint_indices, physicsClientId=self.client)
        return np.array([s[0] for s in states], dtype=np.float64)

    def within_limits(self, q: ArrayLike) -> bool:
        """Whether every joint of ``q`` is inside its limits."""
        qa = check_joints(q)
        return bool(
            np.all(qa >= self.joint_limits_rad[:, 0]) and np.all(qa <= self.joint_limits_rad[:, 1])
        )

    def link_frames(self, q: ArrayLike) -> FloatArray:
        """(7, 4, 4) world frames of the six moving links and ``tool0`` (:func:`link_frames`)."""
        return link_frames(q, self.world_from_base)

    def world_from_tool0(self, q: ArrayLike) -> FloatArray:
        """(4, 4) pose of the flange frame ``tool0`` in world at joints ``q`` (analytic DH)."""
        return np.asarray(self.link_frames(q)[N_JOINTS], dtype=np.float64)

    def world_from_camera(self, q: ArrayLike) -> FloatArray:
        """(4, 4) pose of the camera (OpenCV optical frame) in world at joints ``q``."""
        return self.world_from_tool0(q) @ self.tool0_from_camera

    def pybullet_link_pose(self, link: str) -> FloatArray:
        """(4, 4) world pose of URDF link ``link`` from PyBullet's state at the current joints."""
        idx = self.link_index(link)
        if idx < 0:
            pos, orn = p.getBasePositionAndOrientation(self.body_id, physicsClientId=self.client)
            return _matrix_from_pybullet(self.client, pos, orn)
        state = p.getLinkState(
            self.body_id, idx, computeForwardKinematics=True, physicsClientId=self.client
        )
        return _matrix_from_pybullet(self.client, state[4], state[5])
