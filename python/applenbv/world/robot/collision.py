"""Collision checking of UR5e configurations, in the Rust core (:class:`CollisionChecker`).

The arm
-------
The robot's own collision primitives (:attr:`UR5e.shapes`: the capsules and cylinders of the
links and the camera box, the same shapes the URDF gives PyBullet) on the frames of the DH
kinematics, computed in Rust (:class:`applenbv._core.ArmModel`). Self-collision covers every
pair of links except neighbours in the chain, wrist 1 / wrist 3 (:data:`ALLOWED_SELF_PAIRS`)
and the pairs that cannot touch (:data:`NEVER_SELF_PAIRS`).

The world
---------
A :class:`applenbv._core.CollisionWorld`: the ground (the half-space ``z < ground_z_m``, for
every link but ``base_link``, which stands on it), spheres, capsules, cylinders, oriented boxes
and the cubes of occupied voxels. A checker is built either

- from the **true world** (``CollisionChecker(client, robot, apples=..., obstacle_body_ids=...)``:
  apples padded by ``apple_padding_m``, branch bodies read from PyBullet), which is what the
  simulator checks executed motions against, or
- from **what the robot perceived** (:meth:`CollisionChecker.from_perception`: the map's occupied
  voxels of any class, the fitted spheres padded, the ground and the arm itself), which is what a
  real robot can plan against.

Leaves are thin and soft and a camera brushing one is harmless, so the true world leaves them out;
in a perceived world they are occupied voxels like anything else (a real robot cannot tell).

Every query runs in Rust with the GIL released and is deterministic; the checker never touches
the PyBullet client's joint state. :mod:`applenbv.world.robot.collision_pybullet` keeps the
previous PyBullet-based checker as the reference the Rust model is tested against.
"""

from __future__ import annotations

import itertools
import math
import weakref
from collections.abc import Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray

from applenbv import _core
from applenbv.world.robot.kinematics import (
    ALLOWED_SELF_PAIRS,
    NEVER_SELF_PAIRS,
    FloatArray,
    UR5e,
    check_point3,
)

__all__ = [
    "SWEPT_STEP_RAD",
    "TRUE_CHECK_STEP_RAD",
    "CheckerLike",
    "CollisionChecker",
    "Contact",
    "PerceivedWorld",
    "SweptSpace",
    "arm_model",
    "check_spheres",
    "swept_space",
    "touched_voxels",
    "true_contact_checker",
]

TRUE_CHECK_STEP_RAD = math.radians(0.25)
"""Joint step (rad) at which an executed path is checked against the true world."""


@dataclass(frozen=True)
class Contact:
    """The first collision found for a configuration.

    Attributes
    ----------
    link : str
        Robot link in contact.
    other : str
        ``"ground"``, ``"sphere <i>"`` (index into :attr:`CollisionChecker.spheres`),
        ``"capsule <i>"`` / ``"cylinder <i>"`` / ``"box <i>"`` (given obstacles),
        ``"body <id>"`` (a PyBullet obstacle body), ``"voxel <i>"`` (row of the voxel centres)
        or a robot link name (self-collision).
    distance_m : float
        Signed distance (m) between the two; <= 0 means touching or penetrating.
    """

    link: str
    other: str
    distance_m: float

    def describe(self) -> str:
        """One line for error messages, e.g. ``"wrist_3_link vs sphere 2 (-12.0 mm)"``."""
        return f"{self.link} vs {self.other} ({self.distance_m * 1e3:.1f} mm)"


@runtime_checkable
class CheckerLike(Protocol):
    """What IK and motion planning need of a collision checker (:class:`CollisionChecker` and
    the reference :class:`~applenbv.world.robot.collision_pybullet.PyBulletCollisionChecker`)."""

    robot: UR5e

    @property
    def n_checks(self) -> int:
        """Configurations checked so far."""
        ...

    def first_contact(self, q: ArrayLike) -> Contact | None:
        """The collision at ``q``, or None."""
        ...

    def in_collision(self, q: ArrayLike) -> bool:
        """Whether ``q`` collides."""
        ...

    def holding_joints(self) -> AbstractContextManager[None]:
        """A block within which the checker may leave the robot's joint state changed."""
        ...


def check_spheres(
    apples: Sequence[tuple[ArrayLike, float]],
    apple_padding_m: float,
    padded_spheres: Sequence[tuple[ArrayLike, float]],
) -> tuple[FloatArray, FloatArray]:
    """Centres (K, 3) and radii (K,) of ``apples`` (padded) then ``padded_spheres`` (as given).

    Raises
    ------
    ValueError
        A negative or non-finite padding, an entry that is not a ``(center, radius)`` pair, a
        radius that is not finite and > 0, or a centre that is not 3 finite numbers; the message
        names the entry (``apples[2] radius``).
    """
    if not math.isfinite(apple_padding_m) or apple_padding_m < 0:
        raise ValueError(
            f"apple_padding_m must be a finite distance >= 0 (m), got {apple_padding_m!r}"
        )
    centres: list[FloatArray] = []
    radii: list[float] = []
    for name, items, pad in (
        ("apples", apples, apple_padding_m),
        ("padded_spheres", padded_spheres, 0.0),
    ):
        for i, item in enumerate(items):
            try:
                centre, radius = item
            except (TypeError, ValueError):
                raise ValueError(
                    f"{name}[{i}] must be a (center, radius) pair, got {item!r}"
                ) from None
            r = float(radius)
            if not math.isfinite(r) or r <= 0:
                raise ValueError(
                    f"{name}[{i}] radius must be a finite number > 0 (m), got {radius!r}"
                )
            centres.append(check_point3(centre, f"{name}[{i}] center"))
            radii.append(r + pad)
    return np.reshape(np.array(centres, dtype=np.float64), (-1, 3)), np.array(
        radii, dtype=np.float64
    )


def self_pairs_of(robot: UR5e) -> tuple[tuple[str, str], ...]:
    """Link pairs checked for self-collision: links with shapes, all pairs but the allowed and
    never-touching ones, in link order."""
    links_with_shapes = sorted({s.link for s in robot.shapes}, key=robot.link_names.index)
    return tuple(
        (a, b)
        for a, b in itertools.combinations(links_with_shapes, 2)
        if frozenset((a, b)) not in ALLOWED_SELF_PAIRS | NEVER_SELF_PAIRS
    )


_ARM_MODELS: weakref.WeakKeyDictionary[UR5e, tuple[bytes, _core.ArmModel]] = (
    weakref.WeakKeyDictionary()
)


def _robot_key(robot: UR5e) -> bytes:
    return (
        np.asarray(robot.world_from_base, dtype=np.float64).tobytes()
        + np.asarray(robot.tool0_from_camera, dtype=np.float64).tobytes()
        + repr(robot.shapes).encode()
    )


def arm_model(robot: UR5e) -> _core.ArmModel:
    """The Rust model (kinematics + collision primitives) of ``robot``, built once per robot.

    Frames are :attr:`UR5e.link_names` (which must equal :data:`applenbv._core.ARM_FRAME_NAMES`);
    the camera frame is ``tool0 @ robot.tool0_from_camera``.
    """
    if not isinstance(robot, UR5e):
        raise TypeError(f"robot must be a UR5e, got {type(robot).__name__}")
    key = _robot_key(robot)
    cached = _ARM_MODELS.get(robot)
    if cached is not None and cached[0] == key:
        return cached[1]
    names = tuple(robot.link_names)
    if names != tuple(_core.ARM_FRAME_NAMES):
        raise ValueError(
            f"robot.link_names {names} differ from the core's frames {_core.ARM_FRAME_NAMES}"
        )
    shapes: list[tuple[int, str, ArrayLike, ArrayLike, float, tuple[float, float]]] = [
        (
            names.index(s.link),
            s.kind,
            s.p0,
            s.p1,
            float(s.radius),
            (float(s.half_xy_m[0]), float(s.half_xy_m[1])),
        )
        for s in robot.shapes
    ]
    pairs = [(names.index(a), names.index(b)) for a, b in self_pairs_of(robot)]
    model = _core.ArmModel(
        world_from_base=np.asarray(robot.world_from_base, dtype=np.float64),
        tool0_from_camera=np.asarray(robot.tool0_from_camera, dtype=np.float64),
        shapes=shapes,
        self_link_pairs=pairs,
    )
    _ARM_MODELS[robot] = (key, model)
    return model


def _rods(items: Sequence[tuple[ArrayLike, ArrayLike, float]], name: str) -> list[FloatArray]:
    """``[(start, end, radius), ...]`` as (N, 3) starts, (N, 3) ends and (N,) radii."""
    starts, ends, radii = [], [], []
    for i, item in enumerate(items):
        try:
            start, end, radius = item
        except (TypeError, ValueError):
            raise ValueError(
                f"{name}[{i}] must be a (start, end, radius) triple, got {item!r}"
            ) from None
        starts.append(check_point3(start, f"{name}[{i}] start"))
        ends.append(check_point3(end, f"{name}[{i}] end"))
        radii.append(float(radius))
    return [
        np.reshape(np.array(starts, dtype=np.float64), (-1, 3)),
        np.reshape(np.array(ends, dtype=np.float64), (-1, 3)),
        np.array(radii, dtype=np.float64),
    ]


def _pose(position: Sequence[float], quat_xyzw: Sequence[float]) -> FloatArray:
    pose = np.eye(4)
    pose[:3, :3] = np.reshape(p.getMatrixFromQuaternion(quat_xyzw), (3, 3))
    pose[:3, 3] = position
    return pose


@dataclass
class _BodyGeometry:
    """Primitives read from PyBullet bodies, each labelled ``"body <id>"``."""

    spheres: list[tuple[FloatArray, float]]
    capsules: list[tuple[FloatArray, FloatArray, float]]
    cylinders: list[tuple[FloatArray, FloatArray, float]]
    box_poses: list[FloatArray]
    box_half_extents: list[FloatArray]
    labels: dict[str, list[str]]


def _body_geometry(client: int, bodies: Sequence[int]) -> _BodyGeometry:
    """The collision primitives of PyBullet bodies in world coordinates.

    Spheres, capsules, cylinders (axis = local z, ``dimensions = (length, radius)``) and boxes
    (``dimensions`` = full extents) are supported; any other geometry (meshes, planes) raises
    ``ValueError`` naming the body.
    """
    labels: dict[str, list[str]] = {"sphere": [], "capsule": [], "cylinder": [], "box": []}
    geo = _BodyGeometry([], [], [], [], [], labels)
    for body in bodies:
        n_links = p.getNumJoints(body, physicsClientId=client)
        for link in range(-1, n_links):
            if link == -1:
                pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
            else:
                state = p.getLinkState(body, link, physicsClientId=client)
                pos, orn = state[0], state[1]
            world_from_inertial = _pose(pos, orn)
            for shape in p.getCollisionShapeData(body, link, physicsClientId=client):
                kind, dims = int(shape[2]), shape[3]
                world_from_shape = world_from_inertial @ _pose(shape[5], shape[6])
                centre, axis = world_from_shape[:3, 3], world_from_shape[:3, 2]
                label = f"body {body}"
                if kind == p.GEOM_SPHERE:
                    geo.spheres.append((centre, float(dims[0])))
                    geo.labels["sphere"].append(label)
                elif kind in (p.GEOM_CAPSULE, p.GEOM_CYLINDER):
                    half = float(dims[0]) / 2.0
                    rod = (centre - half * axis, centre + half * axis, float(dims[1]))
                    if kind == p.GEOM_CAPSULE:
                        geo.capsules.append(rod)
                        geo.labels["capsule"].append(label)
                    else:
                        geo.cylinders.append(rod)
                        geo.labels["cylinder"].append(label)
                elif kind == p.GEOM_BOX:
                    geo.box_poses.append(world_from_shape)
                    geo.box_half_extents.append(np.asarray(dims, dtype=np.float64) / 2.0)
                    geo.labels["box"].append(label)
                else:
                    raise ValueError(
                        f"obstacle_body_ids: body {body} link {link} has a collision geometry of "
                        f"type {kind}; only spheres, capsules, cylinders and boxes are supported"
                    )
    return geo


class CollisionChecker:
    """Answers "is the arm in collision at q?" for IK and motion planning (Rust core).

    Parameters
    ----------
    client : int
        PyBullet client holding ``robot`` and the obstacle bodies.
    robot : UR5e
        The robot, already loaded in ``client``.
    apples : sequence of (center (3,), radius), keyword-only
        Apple spheres (m); each is padded by ``apple_padding_m``.
    apple_padding_m : float
        Padding (m) added to every apple radius; default 0.02 as in the seed.
    padded_spheres : sequence of (center (3,), radius)
        Extra keep-out spheres (m), used as given (no padding added).
    obstacle_body_ids : sequence of int
        PyBullet bodies the arm must not touch (branches). Their collision shapes (spheres,
        capsules, cylinders, boxes) are read once, here: the bodies must stay where they are.
    capsules, cylinders : sequence of (start (3,), end (3,), radius)
        Obstacles given directly (m), e.g. branches of a scene without a PyBullet client.
    voxel_centers : array_like, shape (N, 3), optional
        Centres of occupied voxels (m); each blocks a cube of edge ``voxel_size_m``.
    voxel_size_m : float, optional
        Edge of the voxel cubes (m); required with ``voxel_centers``.
    ground_z_m : float or None
        Height (m) of the ground plane; None disables the ground check. Default 0.
    self_collision : bool
        Check non-adjacent link pairs of the arm against each other. Default True.
    """

    def __init__(
        self,
        client: int,
        robot: UR5e,
        *,
        apples: Sequence[tuple[ArrayLike, float]] = (),
        apple_padding_m: float = 0.02,
        padded_spheres: Sequence[tuple[ArrayLike, float]] = (),
        obstacle_body_ids: Sequence[int] = (),
        capsules: Sequence[tuple[ArrayLike, ArrayLike, float]] = (),
        cylinders: Sequence[tuple[ArrayLike, ArrayLike, float]] = (),
        voxel_centers: ArrayLike | None = None,
        voxel_size_m: float | None = None,
        ground_z_m: float | None = 0.0,
        self_collision: bool = True,
    ) -> None:
        if not isinstance(robot, UR5e):
            raise TypeError(f"robot must be a UR5e, got {type(robot).__name__}")
        if client != robot.client:
            raise ValueError(f"client {client} differs from the robot's client {robot.client}")
        self.client, self.robot = client, robot
        centres, radii = check_spheres(apples, apple_padding_m, padded_spheres)
        n_bodies = p.getNumBodies(physicsClientId=client)
        body_ids = {p.getBodyUniqueId(i, physicsClientId=client) for i in range(n_bodies)}
        for body in obstacle_body_ids:
            if body not in body_ids or body == robot.body_id:
                raise ValueError(
                    f"obstacle_body_ids must name bodies in client {client} other than the robot "
                    f"({sorted(body_ids - {robot.body_id})}), got {body!r}"
                )
        self.obstacle_body_ids = tuple(int(b) for b in obstacle_body_ids)
        if ground_z_m is not None and not math.isfinite(ground_z_m):
            raise ValueError(f"ground_z_m must be finite or None, got {ground_z_m!r}")
        self.ground_z_m = ground_z_m
        geo = _body_geometry(client, self.obstacle_body_ids)
        self.sphere_centers = centres
        self.sphere_radii = radii
        n_given = {"sphere": len(radii), "capsule": len(capsules), "cylinder": len(cylinders)}
        body_centres = np.reshape(np.array([c for c, _ in geo.spheres], dtype=np.float64), (-1, 3))
        body_radii = np.array([r for _, r in geo.spheres], dtype=np.float64)
        all_centres = np.concatenate([centres, body_centres])
        all_radii = np.concatenate([radii, body_radii])
        capsule_arrays = _rods([*capsules, *geo.capsules], "capsules")
        cylinder_arrays = _rods([*cylinders, *geo.cylinders], "cylinders")
        self._labels: dict[str, list[str]] = {
            kind: [f"{kind} {i}" for i in range(n)] + geo.labels[kind]
            for kind, n in n_given.items()
        }
        self._labels["box"] = geo.labels["box"]
        voxels = np.zeros((0, 3))
        if voxel_centers is not None:
            voxels = np.ascontiguousarray(voxel_centers, dtype=np.float64)
        self.voxel_centers: FloatArray = voxels
        """(N, 3) centres (m) of the voxel cubes, in the order of ``"voxel <i>"`` contacts."""
        self.perceived_voxel_size_m: float | None = None
        """The map's voxel size (m) for a checker of perception (:meth:`from_perception`), whose
        planned paths are recorded in :func:`swept_space`; None for any other checker."""
        self.world = _core.CollisionWorld(
            ground_z_m=ground_z_m,
            sphere_centers=all_centres,
            sphere_radii=all_radii,
            capsule_starts=capsule_arrays[0],
            capsule_ends=capsule_arrays[1],
            capsule_radii=capsule_arrays[2],
            cylinder_starts=cylinder_arrays[0],
            cylinder_ends=cylinder_arrays[1],
            cylinder_radii=cylinder_arrays[2],
            box_poses=np.reshape(np.array(geo.box_poses, dtype=np.float64), (-1, 4, 4)),
            box_half_extents=np.reshape(np.array(geo.box_half_extents, dtype=np.float64), (-1, 3)),
            voxel_centers=voxels if voxel_centers is not None else None,
            voxel_size_m=voxel_size_m,
        )
        self.self_pairs: tuple[tuple[str, str], ...] = (
            self_pairs_of(robot) if self_collision else ()
        )
        self.core = _core.ArmCollisionChecker(
            arm_model(robot), self.world, self_collision=self_collision
        )

    @classmethod
    def from_perception(
        cls,
        robot: UR5e,
        occupied_voxel_centers: ArrayLike,
        voxel_size_m: float,
        spheres: Sequence[Any],
        padding_m: float,
        ground_z_m: float | None,
        *,
        voxel_padding_m: float = 0.0,
        self_filter_q: ArrayLike | None = None,
        self_collision: bool = True,
        swept_is_free: bool = True,
    ) -> CollisionChecker:
        """The checker of what the robot perceived: map voxels, fitted spheres, ground, self.

        Parameters
        ----------
        robot : UR5e
            The robot.
        occupied_voxel_centers : array_like, shape (N, 3)
            Centres of the map's occupied voxels of any class (m), e.g.
            ``VoxelMap.occupied_centers()``.
        voxel_size_m : float
            The map's voxel size (m).
        spheres : sequence
            Fitted apples: ``applenbv.Sphere`` objects (``.center``, ``.radius``) or
            ``(center, radius)`` pairs (m).
        padding_m : float
            Added to every sphere's radius (m), >= 0 (e.g. 0.02, the seed's apple padding).
        ground_z_m : float or None
            Height of the ground plane (m), or None.
        voxel_padding_m : float, keyword-only
            Grows every voxel cube by this much on each side (m, >= 0); default 0.
        self_filter_q : array_like, shape (6,), optional
            Drop the voxels the arm intersects at these joints (rad), typically the current
            configuration: points the camera saw of the arm itself, or of a leaf it stands in,
            must not make the start of every motion "in collision". Default: keep all voxels.
        self_collision : bool
            Check the arm against itself; default True.
        swept_is_free : bool, keyword-only
            Drop the voxels the arm intersects anywhere on the paths planned with a perceived
            checker of this robot (:func:`swept_space`, checked at :data:`SWEPT_STEP_RAD`): the
            arm went through them, so nothing rigid stands there. Default True. The returned
            checker records its own planned paths (:func:`~applenbv.world.robot.motion.plan_motion`
            calls :meth:`record_path`).

        Returns
        -------
        CollisionChecker
            Sphere ``i`` of :attr:`spheres` is ``spheres[i]``; ``"voxel <i>"`` contacts name rows
            of :attr:`voxel_centers` (``occupied_voxel_centers`` less the swept and
            self-filtered ones).
        """
        if not math.isfinite(voxel_padding_m) or voxel_padding_m < 0:
            raise ValueError(
                f"voxel_padding_m must be a finite distance >= 0 (m), got {voxel_padding_m!r}"
            )
        size = float(voxel_size_m)
        if not math.isfinite(size) or size <= 0:
            raise ValueError(f"voxel_size_m must be a finite size > 0 (m), got {voxel_size_m!r}")
        pairs: list[tuple[ArrayLike, float]] = []
        for i, s in enumerate(spheres):
            if hasattr(s, "center") and hasattr(s, "radius"):
                pairs.append((np.asarray(s.center, dtype=np.float64), float(s.radius)))
            else:
                try:
                    centre, radius = s
                except (TypeError, ValueError):
                    raise ValueError(
                        f"spheres[{i}] must be a Sphere or a (center, radius) pair, got {s!r}"
                    ) from None
                pairs.append((centre, float(radius)))
        centres = np.ascontiguousarray(occupied_voxel_centers, dtype=np.float64)
        if centres.size == 0:
            centres = centres.reshape(0, 3)
        if centres.ndim != 2 or centres.shape[1] != 3:
            raise ValueError(f"occupied_voxel_centers must have shape (N, 3), got {centres.shape}")
        cube = size + 2.0 * voxel_padding_m

        def build(voxels: FloatArray, grow_m: float = 0.0) -> CollisionChecker:
            built = cls(
                robot.client,
                robot,
                apples=pairs,
                apple_padding_m=padding_m,
                voxel_centers=voxels,
                voxel_size_m=cube + 2.0 * grow_m,
                ground_z_m=ground_z_m,
                self_collision=self_collision,
            )
            built.perceived_voxel_size_m = size
            return built

        if not len(centres) or (self_filter_q is None and not swept_is_free):
            return build(centres)
        # the filters look with cubes grown by a hair, so that a voxel the arm grazes between
        # two samples of a remembered path is dropped too (a retraced path is sampled elsewhere)
        grown = cube + 2.0 * SWEPT_TOLERANCE_M
        if swept_is_free:
            drop = swept_space(robot).dropped_voxels(robot, centres, grown, self_filter_q)
        else:
            # the self filter alone, directly in a checker of everything
            checker = build(centres, SWEPT_TOLERANCE_M)
            drop = _touched_in(checker.core, len(centres), (), self_filter_q)
        # np.compress: the same rows as centres[~drop], a third of the time for 10^6 rows
        return build(np.compress(~drop, centres, axis=0))

    @property
    def spheres(self) -> list[tuple[FloatArray, float]]:
        """The keep-out spheres (centre, padded radius) in the order used by :class:`Contact`."""
        return [(c, float(r)) for c, r in zip(self.sphere_centers, self.sphere_radii, strict=True)]

    @property
    def n_checks(self) -> int:
        """Configurations checked so far (single, batch and path queries)."""
        return int(self.core.n_checks)

    def _label(self, kind: str, index: int) -> str:
        if kind == "ground":
            return "ground"
        if kind == "arm":
            return self.robot.shapes[index].link
        labels = self._labels.get(kind)
        if labels is not None and index < len(labels):
            return labels[index]
        return f"{kind} {index}"

    def first_contact(self, q: ArrayLike) -> Contact | None:
        """The collision at joints ``q`` (rad), or None if ``q`` is free.

        Order: the deepest ground contact, else the deepest obstacle contact, else the first
        self contact in the order of :attr:`self_pairs`.
        """
        found = self.core.first_contact(q)
        if found is None:
            return None
        _shape, frame, kind, index, distance_m = found
        return Contact(self.robot.link_names[frame], self._label(kind, index), float(distance_m))

    def in_collision(self, q: ArrayLike) -> bool:
        """Whether joints ``q`` (rad, shape (6,)) collide with anything checked."""
        return not self.core.is_valid(q)

    def is_valid(self, q: ArrayLike) -> bool:
        """Whether joints ``q`` (rad, shape (6,)) are free (OMPL's state-validity question)."""
        return bool(self.core.is_valid(q))

    def are_valid(self, qs: ArrayLike) -> NDArray[np.bool_]:
        """``(N,)`` whether each row of ``qs`` ``(N, 6)`` is free (checked in parallel)."""
        return np.asarray(self.core.are_valid(qs), dtype=np.bool_)

    def path_is_valid(self, q0: ArrayLike, q1: ArrayLike, resolution_rad: float) -> bool:
        """Whether the straight joint path ``q0 -> q1`` is free at steps of at most
        ``resolution_rad`` on every joint (the rows of
        :func:`applenbv.world.robot.motion.interpolate`)."""
        return bool(self.core.path_is_valid(q0, q1, resolution_rad))

    def first_invalid_on_path(self, path: ArrayLike, max_step_rad: float) -> int | None:
        """Index of the first colliding row of ``interpolate(path, max_step_rad)``, or None."""
        return self.core.first_invalid_on_path(path, max_step_rad)

    def touched_on_path(self, path: ArrayLike, max_step_rad: float) -> list[str]:
        """Obstacles (labels as in :class:`Contact`, sorted by kind and index, bodies once) the
        arm intersects anywhere on ``interpolate(path, max_step_rad)``; ground and self are not
        included."""
        out: list[str] = []
        for kind, index in self.core.touched_obstacles_on_path(path, max_step_rad):
            label = self._label(kind, index)
            if label not in out:
                out.append(label)
        return out

    def clearance_m(self, q: ArrayLike, *, max_distance_m: float = 1.0) -> float:
        """Smallest signed distance (m) from the arm to anything checked at ``q``, capped at
        ``max_distance_m``; negative values are penetration depths."""
        return float(self.core.clearance_m(q, max_distance_m=max_distance_m))

    def record_path(self, path: ArrayLike) -> bool:
        """Remember ``path`` ``(K, 6)`` (rad) in :func:`swept_space` as space the arm swept, for
        a checker of perception; another checker records nothing. Returns whether it recorded.

        Called by :func:`~applenbv.world.robot.motion.plan_motion` for every path it returns:
        the arm is taken to execute what it planned.
        """
        if self.perceived_voxel_size_m is None:
            return False
        swept_space(self.robot).add_path(path)
        return True

    @contextmanager
    def holding_joints(self) -> Iterator[None]:
        """Kept for the interface of the PyBullet checker: the Rust checker never changes the
        robot's joint state, so there is nothing to restore."""
        yield


@dataclass(frozen=True)
class PerceivedWorld:
    """What the robot perceived, to plan a move against (see
    :meth:`CollisionChecker.from_perception`, which this feeds).

    Attributes
    ----------
    occupied_voxel_centers : ndarray, shape (N, 3)
        The map's occupied voxel centres of any class (m).
    voxel_size_m : float
        The map's voxel size (m).
    spheres : sequence
        Fitted apples (``applenbv.Sphere`` or ``(center, radius)``).
    padding_m : float
        Added to every sphere's radius (m); default 0.02 (the seed's apple padding).
    ground_z_m : float or None
        Ground height (m); default 0.
    voxel_padding_m : float
        Grows every voxel cube on each side (m); default 0.
    swept_is_free : bool
        Cells the arm has swept on earlier planned moves are empty (see
        :meth:`CollisionChecker.from_perception`); default True.
    """

    occupied_voxel_centers: FloatArray
    voxel_size_m: float
    spheres: Sequence[Any] = ()
    padding_m: float = 0.02
    ground_z_m: float | None = 0.0
    voxel_padding_m: float = 0.0
    swept_is_free: bool = True

    def checker(self, robot: UR5e, q_now: ArrayLike | None = None) -> CollisionChecker:
        """The checker of this world for ``robot``.

        Voxels the arm intersects at ``q_now`` (its current joints) are dropped: the self filter
        of :meth:`CollisionChecker.from_perception`.
        """
        return CollisionChecker.from_perception(
            robot,
            self.occupied_voxel_centers,
            self.voxel_size_m,
            self.spheres,
            self.padding_m,
            self.ground_z_m,
            voxel_padding_m=self.voxel_padding_m,
            self_filter_q=q_now,
            swept_is_free=self.swept_is_free,
        )


def _voxel_checker(model: _core.ArmModel, centres: FloatArray, cube_m: float) -> Any:
    """A core checker of the arm against voxel cubes only (no ground, no self-collision)."""
    world = _core.CollisionWorld(voxel_centers=centres, voxel_size_m=cube_m)
    return _core.ArmCollisionChecker(model, world, self_collision=False)


def _voxels_touched(
    core: Any, path: FloatArray | None, q: ArrayLike | None = None
) -> NDArray[np.int64]:
    """Rows of the voxel centres of ``core`` the arm intersects on ``path`` (at
    :data:`SWEPT_STEP_RAD`), or at ``q`` when ``path`` is None."""
    found = (
        core.touched_obstacles(q)
        if path is None
        else core.touched_obstacles_on_path(path, SWEPT_STEP_RAD)
    )
    return np.array([i for kind, i in found if kind == "voxel"], dtype=np.int64)


def touched_voxels(
    robot: UR5e,
    centres: FloatArray,
    cube_m: float,
    paths: Sequence[FloatArray],
    q: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """``(N,)`` whether the arm intersects each voxel cube (centres ``(N, 3)``, edge
    ``cube_m``) anywhere on ``paths`` (at :data:`SWEPT_STEP_RAD`) or at joints ``q``: the swept
    and self filters of :meth:`CollisionChecker.from_perception`, computed directly (every path
    against every voxel; :meth:`SweptSpace.dropped_voxels` gives the same answer from what it
    checked before)."""
    if not len(centres):
        return np.zeros(0, dtype=np.bool_)
    core = _voxel_checker(arm_model(robot), np.ascontiguousarray(centres), cube_m)
    return _touched_in(core, len(centres), paths, q)


def _touched_in(
    core: Any, n_voxels: int, paths: Sequence[FloatArray], q: ArrayLike | None
) -> NDArray[np.bool_]:
    """``(n_voxels,)`` whether the arm intersects each voxel of ``core`` anywhere on ``paths``
    or at ``q`` (every path against every voxel)."""
    out = np.zeros(n_voxels, dtype=np.bool_)
    for path in paths:
        out[_voxels_touched(core, path)] = True
    if q is not None:
        out[_voxels_touched(core, None, q)] = True
    return out


#: Margin (m) added to the boxes the swept filter prunes with (far above any rounding): the
#: core's :meth:`~applenbv._core.ArmModel.part_boxes_on_path` over the rows of
#: ``interpolate_path(path, SWEPT_STEP_RAD)`` (:class:`~applenbv._core.SweptVoxels`).
_BOX_MARGIN_M = 0.01


class SweptSpace:
    """The paths (joint waypoints) the arm has executed, as space known to be empty.

    A robot knows where its own arm has been: a cell it passed through holds nothing rigid, so
    the perceived collision world drops the voxels the arm intersects anywhere on these paths,
    even where the map never observed them (which is what lets the arm back out of space that
    became unseen canopy when the map grew, see
    :class:`applenbv.planners.base.MotionSafetyConfig`). One per robot (:func:`swept_space`).
    """

    def __init__(self) -> None:
        self._paths: list[FloatArray] = []
        self._voxels: dict[float, tuple[_core.ArmModel, _core.SweptVoxels]] = {}

    def add_path(self, path: ArrayLike) -> None:
        """Remember ``path`` ``(K, 6)`` (rad); rows are checked at the step it is given with."""
        rows = np.ascontiguousarray(np.reshape(np.asarray(path, dtype=np.float64), (-1, 6)))
        if len(rows):
            self._paths.append(rows)

    @property
    def paths(self) -> tuple[FloatArray, ...]:
        """The remembered paths, oldest first."""
        return tuple(self._paths)

    def __len__(self) -> int:
        """Paths remembered."""
        return len(self._paths)

    def dropped_voxels(
        self, robot: UR5e, centres: FloatArray, cube_m: float, q: ArrayLike | None = None
    ) -> NDArray[np.bool_]:
        """``(N,)`` whether ``robot``'s arm intersects each voxel cube (centres ``(N, 3)``, edge
        ``cube_m``) on a remembered path or at joints ``q``: :func:`touched_voxels` over
        :attr:`paths`, bit for bit, from what earlier calls with this edge checked (the core's
        :class:`~applenbv._core.SweptVoxels`: every centre given is remembered with whether a
        path swept it, so only new paths and new voxels are checked now).

        Raises
        ------
        ValueError
            For a centre that is not finite (naming its row) or bad joints; nothing is
            remembered from such a call.
        """
        model = arm_model(robot)
        cache = self._voxels.get(cube_m)
        if cache is None or cache[0] is not model:
            swept = _core.SweptVoxels(model, cube_m, SWEPT_STEP_RAD, box_margin_m=_BOX_MARGIN_M)
            cache = self._voxels[cube_m] = (model, swept)
        swept = cache[1]
        for path in self._paths[swept.n_paths :]:
            swept.add_path(path)
        points = np.ascontiguousarray(centres, dtype=np.float64).reshape(-1, 3)
        return np.asarray(swept.dropped(points, q), dtype=np.bool_)


_SWEPT: weakref.WeakKeyDictionary[UR5e, SweptSpace] = weakref.WeakKeyDictionary()

#: Joint step (rad) at which remembered paths are swept through a perceived world's voxels: the
#: step at which motion planning re-checks its paths (a quarter of its 1 degree), so a path
#: retraced is free wherever it was checked.
SWEPT_STEP_RAD = math.radians(0.25)
#: Growth (m) of the voxel cubes on each side when the swept and self filters look for what the
#: arm intersects (sampling a path at :data:`SWEPT_STEP_RAD` leaves gaps far below this).
SWEPT_TOLERANCE_M = 0.001


def swept_space(robot: UR5e) -> SweptSpace:
    """The :class:`SweptSpace` of ``robot`` (created empty on first use, lives as long as it)."""
    found = _SWEPT.get(robot)
    if found is None:
        found = _SWEPT[robot] = SweptSpace()
    return found


def true_contact_checker(
    robot: UR5e,
    apples: Sequence[tuple[ArrayLike, float]],
    branches: Sequence[tuple[ArrayLike, ArrayLike, float]],
) -> CollisionChecker:
    """A checker of real contact with the scene: apples at their true radius (no padding) and
    branches as cylinders; no ground and no self-collision (planning covers those exactly).

    Contacts are labelled ``"apple <i>"`` and ``"branch <j>"`` (scene order) by
    :meth:`CollisionChecker.touched_on_path`.
    """
    checker = CollisionChecker(
        robot.client,
        robot,
        apples=apples,
        apple_padding_m=0.0,
        cylinders=branches,
        ground_z_m=None,
        self_collision=False,
    )
    checker._labels["sphere"] = [f"apple {i}" for i in range(len(apples))]
    checker._labels["cylinder"] = [f"branch {j}" for j in range(len(branches))]
    return checker
