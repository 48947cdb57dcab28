"""UR5e kinematics from Universal Robots' published DH parameters, and the PyBullet model.

Frames
------
The robot base frame is UR's DH base frame ``F0`` (z up along the shoulder-pan axis) translated to
``base_in_world`` (no rotation); at ``q = 0`` the arm stretches horizontally along world -x. The
start pose is a camera pose in the base frame (:class:`StartPose`, default the seed's: camera at
(0.247, -0.025, 0.772) m looking along +x); :data:`HOME_JOINTS_RAD` is the tucked, elbow-up
configuration that reaches it with the seed's camera mount, and :func:`solve_start_joints`
finds the configuration for any other start pose or mount. The standard DH chain is
``F_i = F_{i-1} Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.

The URDF links are placed so that the kinematic chain of the URDF is the DH chain exactly:
URDF link ``i`` (``shoulder_link`` ... ``wrist_3_link``) has the frame ``F_{i-1} Rz(q_i)`` (its z
axis is joint ``i``'s axis), joint ``i+1`` has the fixed origin ``Tz(d_i) Tx(a_i) Rx(alpha_i)``,
``tool0`` is the DH flange frame ``F6`` and ``camera_link`` is ``F6 · flange_from_camera`` (the
mount, :attr:`applenbv.world.camera.CameraConfig.flange_from_camera`; default the seed's optical
centre at (0, -0.05, 0.01) m in tool0 with tool0's axes). The camera frame is the OpenCV optical
frame: +z forward (tool +z for the seed's mount), +x image right, +y image down, so
``world_from_camera(q)[:3, 2]`` is the viewing direction.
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

from applenbv.world.camera import SEED_MOUNT_RPY_DEG, SEED_MOUNT_XYZ_M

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
    1.69366899135201,
    -2.1086109722167863,
    1.2603670651596595,
    0.8482439070554406,
    0.12287266455736479,
    -3.141592653588126,
)
"""Start configuration (rad), elbow up: with the seed's camera mount and the base at the origin the
camera is at the seed's start (0.247, -0.025, 0.772) m looking along world +x, image x = world
-y, image y = world -z; tool0 is at (0.237, -0.025, 0.722) m (the seed recorded 0.721: its two
recorded positions differ by the mount to within 1 mm). With the mount on the tool axis (wave 1)
this start was unreachable: the wrist centre would come within d4 = 0.1333 m of the shoulder-pan
axis; the seed's off-axis mount puts it 0.1397 m away. Solved once with
:func:`solve_start_joints` from wave 1's home; a test checks it."""

SEED_START_CAMERA_XYZ_M: tuple[float, float, float] = (0.247, -0.025, 0.772)
"""The seed's start camera position in the robot base frame (m), from its recorded trials."""
LOOK_ALONG_X_RPY_DEG: tuple[float, float, float] = (-90.0, 0.0, -90.0)
"""URDF roll-pitch-yaw (degrees) of an OpenCV camera frame looking along base +x with image x =
-y and image y = -z (the seed's start orientation)."""

CAMERA_BODY_SIZE_M: tuple[float, float, float] = (0.03, 0.05, 0.01)
"""Camera body box (m) along camera x, y and z: the seed's ``camera.xacro`` box (0.01 deep along
the view, 0.03 x 0.05 across it), its front face at the optical centre, so with the seed's mount
it spans tool z from the flange face to 1 cm in front of it."""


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


def camera_shape() -> Shape:
    """The camera body: a box behind the optical centre, in ``camera_link``'s (optical) frame."""
    half_x, half_y, depth = (
        CAMERA_BODY_SIZE_M[0] / 2,
        CAMERA_BODY_SIZE_M[1] / 2,
        CAMERA_BODY_SIZE_M[2],
    )
    return Shape(CAMERA_LINK, "box", (0.0, 0.0, -depth), (0.0, 0.0, 0.0), 0.0, (half_x, half_y))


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
    )
)
"""Link pairs that cannot touch whatever the joints (argued geometrically per pair); skipped to
save PyBullet queries. The camera is checked against every link but wrist 3: the mount is a
setting, and the seed's off-axis mount puts the box up to 0.077 m off the tool axis, so turning
the tool back along wrist 1 can bring the two within its 0.045 m radius."""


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
        return np.asarray(0.5 * axis_raw, dtype=np.float64)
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
    """Validate wave 1's flange-to-camera offset along tool z (m): finite, within [0.01, 0.5]."""
    value = float(camera_offset_m)
    if not math.isfinite(value) or not 0.01 <= value <= 0.5:
        raise ValueError(
            "camera_offset_m must be a distance in [0.01, 0.5] m along tool z, "
            f"got {camera_offset_m!r}"
        )
    return value


def rotation_from_rpy_deg(rpy_deg: Sequence[float]) -> FloatArray:
    """URDF roll-pitch-yaw in degrees to a rotation matrix, ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    roll, pitch, yaw = (math.radians(float(a)) for a in rpy_deg)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ],
        dtype=np.float64,
    )


def pose_from_xyz_rpy(xyz: Sequence[float], rpy_deg: Sequence[float]) -> FloatArray:
    """4x4 pose from a translation (m) and URDF roll-pitch-yaw (degrees)."""
    pose = np.eye(4)
    pose[:3, :3] = rotation_from_rpy_deg(rpy_deg)
    pose[:3, 3] = [float(x) for x in xyz]
    return pose


SEED_FLANGE_FROM_CAMERA: FloatArray = pose_from_xyz_rpy(SEED_MOUNT_XYZ_M, SEED_MOUNT_RPY_DEG)
"""The seed's camera mount (4x4): optical centre at (0, -0.05, 0.01) m in tool0, tool0's axes."""


def check_flange_from_camera(flange_from_camera: ArrayLike) -> FloatArray:
    """Validate a camera mount: a rigid 4x4 transform with the optical centre within 0.5 m."""
    pose = check_pose(flange_from_camera, "flange_from_camera")
    if float(np.linalg.norm(pose[:3, 3])) > 0.5:
        raise ValueError(
            "flange_from_camera must put the optical centre within 0.5 m of the flange, got "
            f"{pose[:3, 3].tolist()}"
        )
    return pose


def ur5e_urdf(flange_from_camera: ArrayLike = SEED_FLANGE_FROM_CAMERA) -> str:
    """URDF text of the UR5e with the wrist camera, generated from the DH table.

    Parameters
    ----------
    flange_from_camera : array_like, shape (4, 4)
        The camera mount: pose of the optical frame in tool0; default the seed's.

    Returns
    -------
    str
        The URDF document; ``ur5e.urdf`` in this package is this text for the default mount.
    """
    mount = check_flange_from_camera(flange_from_camera)
    shapes_by_link: dict[str, list[Shape]] = {}
    for s in (*ARM_SHAPES, camera_shape()):
        shapes_by_link.setdefault(s.link, []).append(s)
    chain = (BASE_LINK, *LINK_NAMES)
    xyz = _fmt(mount[:3, 3].tolist())
    rpy = _fmt(_rpy_from_matrix(mount[:3, :3]))
    parts = [
        '<?xml version="1.0"?>\n',
        "<!-- Generated by applenbv.world.robot.kinematics.ur5e_urdf from UR's published UR5e DH\n"
        f"     parameters; camera mount xyz {xyz} m, rpy {rpy} rad. Do not edit by hand. -->\n",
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
    parts.append(_joint_xml("camera_joint", TOOL0_LINK, CAMERA_LINK, mount, None))
    parts.append("</robot>\n")
    return "".join(parts)


# --------------------------------------------------------------------------------------------
# The start pose
# --------------------------------------------------------------------------------------------


def _check_vec3(value: object, name: str) -> tuple[float, float, float]:
    if (
        not isinstance(value, list | tuple | np.ndarray)
        or len(value) != 3
        or not all(
            isinstance(x, int | float | np.floating) and not isinstance(x, bool) for x in value
        )
    ):
        raise ValueError(f"{name} must be 3 numbers, got {value!r}")
    out = (float(value[0]), float(value[1]), float(value[2]))
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


@dataclass(frozen=True)
class StartPose:
    """Where an episode starts: the camera pose in the robot base frame.

    Attributes
    ----------
    camera_xyz_m : tuple of 3 float
        Optical centre in the base frame (m); default the seed's (0.247, -0.025, 0.772).
    camera_rpy_deg : tuple of 3 float
        Orientation of the OpenCV camera frame in the base frame, URDF roll-pitch-yaw in degrees;
        default (-90, 0, -90): looking along +x, image x = -y, image y = -z.
    """

    camera_xyz_m: tuple[float, float, float] = SEED_START_CAMERA_XYZ_M
    camera_rpy_deg: tuple[float, float, float] = LOOK_ALONG_X_RPY_DEG

    def __post_init__(self) -> None:
        xyz = _check_vec3(self.camera_xyz_m, "StartPose.camera_xyz_m")
        if float(np.linalg.norm(xyz)) > 2.0:
            raise ValueError(f"StartPose.camera_xyz_m must be within 2 m of the base, got {xyz}")
        object.__setattr__(self, "camera_xyz_m", xyz)
        object.__setattr__(
            self, "camera_rpy_deg", _check_vec3(self.camera_rpy_deg, "StartPose.camera_rpy_deg")
        )

    @property
    def base_from_camera(self) -> FloatArray:
        """(4, 4) pose of the camera in the robot base frame."""
        return pose_from_xyz_rpy(self.camera_xyz_m, self.camera_rpy_deg)

    @classmethod
    def from_base_from_camera(cls, base_from_camera: ArrayLike) -> StartPose:
        """The start pose of a (4, 4) camera pose in the base frame."""
        pose = check_pose(base_from_camera, "base_from_camera")
        rpy = tuple(math.degrees(a) for a in _rpy_from_matrix(pose[:3, :3]))
        xyz = pose[:3, 3]
        return cls((float(xyz[0]), float(xyz[1]), float(xyz[2])), (rpy[0], rpy[1], rpy[2]))


def solve_start_joints(
    base_from_camera: ArrayLike,
    flange_from_camera: ArrayLike = SEED_FLANGE_FROM_CAMERA,
    *,
    q_init: ArrayLike | None = None,
    max_iterations: int = 200,
) -> FloatArray:
    """Joints that put the camera at ``base_from_camera`` (damped least squares on the DH FK).

    Deterministic (no restarts, no PyBullet): Newton steps with damping 1e-3 from ``q_init``
    (default :data:`HOME_JOINTS_RAD`, the elbow-up seed start), so nearby start poses keep its
    arm configuration. Joints are wrapped into their limits. No collision check.

    Raises
    ------
    ValueError
        If the iteration does not reach the pose within 1e-6 m and 1e-6 rad (unreachable, or too
        far from ``q_init``); the message names the pose and the residual.
    """
    target = check_pose(base_from_camera, "base_from_camera")
    mount = check_flange_from_camera(flange_from_camera)
    target_tool0 = target @ np.linalg.inv(mount)
    q = check_joints(HOME_JOINTS_RAD if q_init is None else q_init, "q_init").copy()
    damping2 = 1e-6
    pos_err, ang_err = math.inf, math.inf
    for _ in range(max_iterations):
        frames = link_frames(q)
        tool0 = frames[N_JOINTS]
        pos_err, ang_err = pose_errors(target_tool0, tool0)
        if pos_err < 1e-10 and ang_err < 1e-10:
            break
        error = np.concatenate(
            [
                target_tool0[:3, 3] - tool0[:3, 3],
                rotation_error(target_tool0[:3, :3], tool0[:3, :3]),
            ]
        )
        jac = geometric_jacobian(frames, tool0[:3, 3])
        q = q + jac.T @ np.linalg.solve(jac @ jac.T + damping2 * np.eye(6), error)
    if not (pos_err < 1e-6 and ang_err < 1e-6):
        raise ValueError(
            f"start pose: the camera at {target[:3, 3].tolist()} m (base frame) is not reachable "
            f"with the camera mount at {mount[:3, 3].tolist()} m in tool0 (residual "
            f"{pos_err:.3g} m, {ang_err:.3g} rad after {max_iterations} damped Newton steps from "
            "q_init); choose another start (scene [robot] start_camera_xyz_m) or mount"
        )
    lo, hi = JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1]
    q = (q + math.pi) % (2 * math.pi) - math.pi  # into (-pi, pi], inside every limit
    if not (np.all(q >= lo) and np.all(q <= hi)):
        raise ValueError(f"start joints {q.tolist()} are outside the joint limits (bug)")
    return np.asarray(q, dtype=np.float64)


# --------------------------------------------------------------------------------------------
# The robot in a PyBullet client
# --------------------------------------------------------------------------------------------

URDF_PATH = Path(__file__).with_name("ur5e.urdf")
"""The shipped URDF (the seed's camera mount)."""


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
    flange_from_camera : array_like, shape (4, 4), keyword-only
        The camera mount (pose of the optical frame in tool0); default the seed's
        (:data:`SEED_FLANGE_FROM_CAMERA`), usually ``CameraConfig.flange_from_camera``.
    camera_offset_m : float, keyword-only
        Wave 1's mount, an alias for ``flange_from_camera = Tz(camera_offset_m)`` (in
        [0.01, 0.5] m); cannot be combined with ``flange_from_camera``.
    start : StartPose, keyword-only
        The start camera pose in the base frame (default the seed's); :attr:`home_joints` reach
        it (:func:`solve_start_joints`) and the robot is put there.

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
        flange_from_camera: ArrayLike | None = None,
        camera_offset_m: float | None = None,
        start: StartPose | None = None,
    ) -> None:
        if not isinstance(client, int) or not p.isConnected(physicsClientId=client):
            raise ValueError(
                f"client must be the id of a connected PyBullet client, got {client!r}"
            )
        if camera_offset_m is not None:
            if flange_from_camera is not None:
                raise ValueError(
                    "camera_offset_m is an alias of flange_from_camera = Tz(camera_offset_m); "
                    "give one of them"
                )
            flange_from_camera = translation(check_camera_offset(camera_offset_m))
        if start is not None and not isinstance(start, StartPose):
            raise ValueError(f"start must be a StartPose or None, got {start!r}")
        self.client = client
        self.tool0_from_camera: FloatArray = (
            SEED_FLANGE_FROM_CAMERA.copy()
            if flange_from_camera is None
            else check_flange_from_camera(flange_from_camera).copy()
        )
        self.base_in_world = check_point3(base_in_world, "base_in_world")
        self.world_from_base = np.eye(4)
        self.world_from_base[:3, 3] = self.base_in_world
        self.start = StartPose() if start is None else start
        self._home_joints = solve_start_joints(self.start.base_from_camera, self.tool0_from_camera)
        self.body_id = self._load()
        self._link_index = self._find_links()
        self.joint_indices: tuple[int, ...] = tuple(self._joint_index_of(n) for n in JOINT_NAMES)
        self.joint_limits_rad: FloatArray = JOINT_LIMITS_RAD.copy()
        self.shapes: tuple[Shape, ...] = (*ARM_SHAPES, camera_shape())
        self.set_joints(self.home_joints)

    @property
    def flange_from_camera(self) -> FloatArray:
        """(4, 4) camera mount: the optical frame in tool0 (a copy of ``tool0_from_camera``)."""
        return self.tool0_from_camera.copy()

    def _load(self) -> int:
        kwargs = {
            "basePosition": self.base_in_world.tolist(),
            "useFixedBase": True,
            "physicsClientId": self.client,
        }
        if np.array_equal(self.tool0_from_camera, SEED_FLANGE_FROM_CAMERA) and URDF_PATH.is_file():
            return int(p.loadURDF(str(URDF_PATH), **kwargs))
        with tempfile.TemporaryDirectory(prefix="applenbv_ur5e_") as tmp:
            path = Path(tmp) / "ur5e.urdf"
            path.write_text(ur5e_urdf(self.tool0_from_camera), encoding="utf-8")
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
        """(6,) start configuration (rad): the camera at :attr:`start` (default the seed's)."""
        return self._home_joints.copy()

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

    def all_link_frames(self, q: ArrayLike) -> FloatArray:
        """(9, 4, 4) world frames of every link of :attr:`link_names` at joints ``q``, in that
        order: the base, the six moving links, ``tool0`` and the camera (the frames the
        :attr:`shapes` are given in)."""
        frames = np.empty((N_JOINTS + 3, 4, 4), dtype=np.float64)
        frames[0] = self.world_from_base
        links = self.link_frames(q)
        frames[1 : N_JOINTS + 2] = links
        frames[N_JOINTS + 2] = links[N_JOINTS] @ self.tool0_from_camera
        return frames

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
