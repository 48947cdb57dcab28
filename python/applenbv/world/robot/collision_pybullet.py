"""The reference collision checker: numpy analytic spheres/ground plus PyBullet queries.

This was applenbv's collision checker until the Rust one
(:class:`applenbv.world.robot.collision.CollisionChecker`) replaced it; it stays as the reference
the Rust model is tested against (``tests/test_collision_agreement.py``) and as the "before" of
the motion bench. Same interface as the Rust checker.

What counts as an obstacle
--------------------------
- Apples, as spheres padded by ``apple_padding_m`` (2 cm by default, as the seed's MoveIt
  planning scene did), and any extra ``padded_spheres`` taken as given.
- The ground, the plane ``z = ground_z_m`` (every link but ``base_link``, which stands on it).
- Bodies in the PyBullet client listed in ``obstacle_body_ids``: meant for branches (rigid).
  Leaves are thin and soft and a camera brushing one is harmless, so the recommendation is to
  leave them out (they still occlude the camera); the checker does not decide that, the caller
  chooses which ids to pass.
- The arm itself: every pair of links except neighbours in the chain and wrist 1 / wrist 3
  (:data:`ALLOWED_SELF_PAIRS`).

Spheres and the ground are checked analytically against the robot's own collision primitives
(:data:`ARM_SHAPES` and the camera box) using the numpy DH kinematics. Self-collision and
obstacle bodies use PyBullet's ``getClosestPoints`` on the robot body in the caller's client,
only for link pairs / bodies whose bounding volumes come within 2 cm of each other; the joint
state is set for those queries and restored afterwards, so rendering is not disturbed.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike

from applenbv.world.robot.collision import Contact, check_spheres
from applenbv.world.robot.kinematics import (
    ALLOWED_SELF_PAIRS,
    BASE_LINK,
    NEVER_SELF_PAIRS,
    FloatArray,
    Shape,
    UR5e,
    check_joints,
)


class _ShapeTable:
    """The robot's collision primitives as arrays, for vectorised sphere and ground checks."""

    def __init__(self, shapes: Sequence[Shape], frame_names: Sequence[str]) -> None:
        self.shapes = tuple(shapes)
        self.frame_index = np.array([frame_names.index(s.link) for s in shapes], dtype=np.intp)
        self.p0 = np.array([s.p0 for s in shapes], dtype=np.float64)
        self.p1 = np.array([s.p1 for s in shapes], dtype=np.float64)
        self.radius = np.array([s.radius for s in shapes], dtype=np.float64)
        kinds = [s.kind for s in shapes]
        self.capsule = np.array([k == "capsule" for k in kinds])
        self.cylinder = np.array([k == "cylinder" for k in kinds])
        self.box = np.array([k == "box" for k in kinds])
        self.half_xy = np.array([s.half_xy_m for s in shapes], dtype=np.float64)
        self.on_ground = np.array([s.link == BASE_LINK for s in shapes])
        self.bound_radius = np.where(self.box, np.hypot(*self.half_xy.T), self.radius)
        self.length2 = np.einsum("si,si->s", self.p1 - self.p0, self.p1 - self.p0)
        self.length = np.sqrt(self.length2)
        self.half = np.column_stack([self.half_xy, self.length / 2.0])
        self.box_indices = tuple(int(i) for i in np.flatnonzero(self.box))

    def world_ends(self, frames: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """World end points (S, 3) ``a`` and ``b`` and rotations (S, 3, 3) of every shape."""
        rot = frames[self.frame_index, :3, :3]
        trans = frames[self.frame_index, :3, 3]
        a = np.einsum("sij,sj->si", rot, self.p0) + trans
        b = np.einsum("sij,sj->si", rot, self.p1) + trans
        return a, b, rot

    def sphere_gaps(
        self, a: FloatArray, b: FloatArray, rot: FloatArray, centres: FloatArray
    ) -> FloatArray:
        """(S, N) distance (m, 0 inside) from each shape to each of ``centres``."""
        ab = b - a
        rel = centres[None, :, :] - a[:, None, :]  # (S, N, 3)
        t = np.einsum("sni,si->sn", rel, ab) / self.length2[:, None]
        tc = np.clip(t, 0.0, 1.0)
        off = rel - tc[:, :, None] * ab[:, None, :]
        dist_seg = np.sqrt(np.einsum("sni,sni->sn", off, off))
        out = np.maximum(dist_seg - self.radius[:, None], 0.0)  # capsules
        if np.any(self.cylinder):
            radial_vec = rel - t[:, :, None] * ab[:, None, :]
            radial = np.sqrt(np.einsum("sni,sni->sn", radial_vec, radial_vec))
            d_axial = np.maximum(np.maximum(-t, t - 1.0), 0.0) * self.length[:, None]
            d_radial = np.maximum(radial - self.radius[:, None], 0.0)
            out = np.where(self.cylinder[:, None], np.hypot(d_axial, d_radial), out)
        for i in self.box_indices:
            local = (centres - (a[i] + b[i]) / 2.0) @ rot[i]  # rows: rot.T @ (c - centre)
            outside = np.maximum(np.abs(local) - self.half[i], 0.0)
            out[i] = np.sqrt(np.einsum("ni,ni->n", outside, outside))
        return np.asarray(out, dtype=np.float64)

    def lowest_z(self, a: FloatArray, b: FloatArray, rot: FloatArray) -> FloatArray:
        """(S,) lowest world z (m) of every shape."""
        low = np.minimum(a[:, 2], b[:, 2])
        uz = (b[:, 2] - a[:, 2]) / self.length
        cyl = low - self.radius * np.sqrt(np.maximum(0.0, 1.0 - uz * uz))
        box = (a[:, 2] + b[:, 2]) / 2.0 - np.einsum("si,si->s", np.abs(rot[:, 2, :]), self.half)
        out = np.where(self.capsule, low - self.radius, np.where(self.box, box, cyl))
        return np.asarray(out, dtype=np.float64)


_BROAD_PAD_M = 0.02
"""Margin (m) on the bounding-volume test that decides which PyBullet queries to make; larger
than Bullet's contact margins so the exact query decides every close case."""


def _body_aabb(client: int, body: int) -> FloatArray:
    """(2, 3) world AABB (lower, upper) of all links of a PyBullet body."""
    n_links = p.getNumJoints(body, physicsClientId=client)
    boxes = [p.getAABB(body, link, physicsClientId=client) for link in range(-1, n_links)]
    lo = np.min([bx[0] for bx in boxes], axis=0)
    hi = np.max([bx[1] for bx in boxes], axis=0)
    return np.array([lo, hi], dtype=np.float64)


class PyBulletCollisionChecker:
    """Answers "is the arm in collision at q?" for IK and motion planning.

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
        PyBullet bodies the arm must not touch (branches; see the module docstring on leaves).
        They must stay where they are: their bounding boxes are read once, here, to skip
        PyBullet queries for bodies far from the arm.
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
        ground_z_m: float | None = 0.0,
        self_collision: bool = True,
    ) -> None:
        if not isinstance(robot, UR5e):
            raise TypeError(f"robot must be a UR5e, got {type(robot).__name__}")
        if client != robot.client:
            raise ValueError(f"client {client} differs from the robot's client {robot.client}")
        self.client, self.robot = client, robot
        self.sphere_centers, self.sphere_radii = check_spheres(
            apples, apple_padding_m, padded_spheres
        )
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
        links_with_shapes = sorted({s.link for s in robot.shapes}, key=robot.link_names.index)
        self.self_pairs: tuple[tuple[str, str], ...] = (
            tuple(
                (a, b)
                for a, b in itertools.combinations(links_with_shapes, 2)
                if frozenset((a, b)) not in ALLOWED_SELF_PAIRS | NEVER_SELF_PAIRS
            )
            if self_collision
            else ()
        )
        self._table = _ShapeTable(robot.shapes, robot.link_names)
        pairs = [
            (i, j, k)
            for k, (la, lb) in enumerate(self.self_pairs)
            for i, si in enumerate(robot.shapes)
            for j, sj in enumerate(robot.shapes)
            if si.link == la and sj.link == lb
        ]
        self._pair_shapes = np.array([(i, j) for i, j, _ in pairs], dtype=np.intp).reshape(-1, 2)
        self._pair_link = np.array([k for _, _, k in pairs], dtype=np.intp)
        self._obstacle_aabbs = np.array(
            [_body_aabb(client, b) for b in self.obstacle_body_ids], dtype=np.float64
        ).reshape(-1, 2, 3)
        self._n_checks = 0
        self.n_pybullet_queries = 0
        self._holding = False

    @property
    def n_checks(self) -> int:
        """Configurations checked so far."""
        return self._n_checks

    @property
    def spheres(self) -> list[tuple[FloatArray, float]]:
        """The keep-out spheres (centre, padded radius) in the order used by :class:`Contact`."""
        return [(c, float(r)) for c, r in zip(self.sphere_centers, self.sphere_radii, strict=True)]

    def _frames(self, q: FloatArray) -> FloatArray:
        """(9, 4, 4) world frames in the order of :attr:`UR5e.link_names`."""
        return self.robot.all_link_frames(q)

    def _analytic_contact(
        self, a: FloatArray, b: FloatArray, rot: FloatArray, mid: FloatArray, reach: FloatArray
    ) -> Contact | None:
        table = self._table
        best: Contact | None = None
        if self.ground_z_m is not None:
            gaps = np.where(table.on_ground, np.inf, table.lowest_z(a, b, rot) - self.ground_z_m)
            i = int(np.argmin(gaps))
            if gaps[i] <= 0.0:
                best = Contact(table.shapes[i].link, "ground", float(gaps[i]))
        if len(self.sphere_radii):
            # Broad phase: each shape's bounding ball against each sphere.
            diff = self.sphere_centers[None, :, :] - mid[:, None, :]
            near = (
                np.einsum("sni,sni->sn", diff, diff)
                <= (reach[:, None] + self.sphere_radii[None, :]) ** 2
            )
            cols = np.flatnonzero(near.any(axis=0))
            if len(cols):
                centres, radii = self.sphere_centers[cols], self.sphere_radii[cols]
                gaps = table.sphere_gaps(a, b, rot, centres) - radii[None, :]
                s, k = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
                if gaps[s, k] <= 0.0 and (best is None or gaps[s, k] < best.distance_m):
                    best = Contact(table.shapes[s].link, f"sphere {cols[k]}", float(gaps[s, k]))
        return best

    def _broad_phase(
        self, mid: FloatArray, reach: FloatArray
    ) -> tuple[list[tuple[str, str]], list[int]]:
        """Self pairs and obstacle bodies whose bounding volumes come within ``_BROAD_PAD_M``."""
        ps = self._pair_shapes
        pairs: list[tuple[str, str]] = []
        if len(ps):
            diff = mid[ps[:, 0]] - mid[ps[:, 1]]
            limit = reach[ps[:, 0]] + reach[ps[:, 1]] + _BROAD_PAD_M
            near = np.einsum("pi,pi->p", diff, diff) <= limit * limit
            pairs = [self.self_pairs[k] for k in np.unique(self._pair_link[near])]
        bodies: list[int] = []
        for body, (lo, hi) in zip(self.obstacle_body_ids, self._obstacle_aabbs, strict=True):
            outside = np.maximum(np.maximum(lo - mid, mid - hi), 0.0)
            gap = np.sqrt(np.einsum("si,si->s", outside, outside)) - reach
            if np.any(gap <= _BROAD_PAD_M):
                bodies.append(body)
        return pairs, bodies

    def _pybullet_contact(
        self, pairs: Sequence[tuple[str, str]], bodies: Sequence[int]
    ) -> Contact | None:
        body, cid = self.robot.body_id, self.client
        self.n_pybullet_queries += len(pairs) + len(bodies)
        for a, b in pairs:
            pts = p.getClosestPoints(
                body,
                body,
                0.0,
                self.robot.link_index(a),
                self.robot.link_index(b),
                physicsClientId=cid,
            )
            if pts:
                return Contact(a, b, float(min(pt[8] for pt in pts)))
        for obstacle in bodies:
            pts = p.getClosestPoints(body, obstacle, 0.0, physicsClientId=cid)
            if pts:
                pt = min(pts, key=lambda x: x[8])
                link = self._link_name(int(pt[3]))
                return Contact(link, f"body {obstacle}", float(pt[8]))
        return None

    def _link_name(self, index: int) -> str:
        for name in self.robot.link_names:
            if self.robot.link_index(name) == index:
                return name
        return f"link {index}"

    def first_contact(self, q: ArrayLike) -> Contact | None:
        """The first collision found at joints ``q`` (rad), or None if ``q`` is free.

        Order: ground and spheres (analytic), then self-collision and obstacle bodies (PyBullet).
        The robot's joint state in the client is restored before returning.
        """
        qa = check_joints(q)
        self._n_checks += 1
        table = self._table
        a, b, rot = table.world_ends(self._frames(qa))
        mid = (a + b) / 2.0
        reach = table.length / 2.0 + table.bound_radius
        contact = self._analytic_contact(a, b, rot, mid, reach)
        if contact is not None:
            return contact
        pairs, bodies = self._broad_phase(mid, reach)
        if not (pairs or bodies):
            return None
        if self._holding:
            self.robot.set_joints(qa)
            return self._pybullet_contact(pairs, bodies)
        saved = self.robot.joints()
        try:
            self.robot.set_joints(qa)
            return self._pybullet_contact(pairs, bodies)
        finally:
            self.robot.set_joints(saved)

    @contextmanager
    def holding_joints(self) -> Iterator[None]:
        """Restore the robot's joint state once on exit instead of after every query.

        For planners that make thousands of queries; nothing may read the robot's joint state
        (e.g. render) inside the block.
        """
        if self._holding:
            yield
            return
        saved = self.robot.joints()
        self._holding = True
        try:
            yield
        finally:
            self._holding = False
            self.robot.set_joints(saved)

    def in_collision(self, q: ArrayLike) -> bool:
        """Whether joints ``q`` (rad, shape (6,)) collide with anything checked."""
        return self.first_contact(q) is not None
