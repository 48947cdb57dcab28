"""The PyBullet world: a scene, a UR5e with its wrist camera, scanning and camera moves.

:class:`World` owns one PyBullet client (DIRECT by default, GUI on request where a display exists)
and passes its id to every PyBullet call. It builds

* a ground plane: a 4 m x 4 m box (grey, or the scene's ``ground_color``) whose top face is the
  plane z = 0;
* the apples: the seed's spheres as visual meshes from the radius-corrected icosphere of
  :mod:`applenbv.world.meshes` (pure red, so they render as true spheres) with exact sphere
  collision shapes; ``shape = "apple"`` fruit as their in-memory meshes (oriented by the stem
  axis), textured with their blush (:mod:`applenbv.world.textures`) unless one-coloured, with a
  bounding-sphere collision shape;
* the leaves: double-sided elliptic disc meshes, visual only (the arm may brush through leaves,
  and they are not given to the collision checker);
* the branches: cylinders, visual and collision, given to the collision checker as obstacles
  (the ground is checked by the checker as the half-space z < 0);
* the robot, :class:`applenbv.world.robot.UR5e`, at the scene's base, in its home pose.

Frames are lit by the scene's :class:`~applenbv.world.lighting.Lighting` (the seed's headlight by
default).

Moves are kinematic: :meth:`World.move_camera_to` solves IK for the camera pose (collision-free:
apples padded by :data:`APPLE_PADDING_M`, branches, the ground, the arm itself), plans a
collision-free joint path from the current joints and then sets the joints to the goal (scans are
taken at rest, so intermediate states are not simulated).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Literal

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray

from applenbv.protocols import PerceivedObstacles
from applenbv.truth import GroundTruth
from applenbv.world.camera import CameraConfig, Frame, render
from applenbv.world.meshes import apple_mesh_obj_path, ellipse_disc, vertex_normals
from applenbv.world.perception import (
    APPLE_FILTER,
    ColorFilter,
    ColorRule,
    ColorTable,
    Scan,
    ground_truth_mask,
    hsv,
    perceive_frame,
    red_mask,
)
from applenbv.world.robot import CollisionChecker, UR5e, plan_motion, solve_ik
from applenbv.world.robot.collision import (
    TRUE_CHECK_STEP_RAD,
    PerceivedWorld,
    swept_space,
    true_contact_checker,
)
from applenbv.world.robot.motion import check_budget
from applenbv.world.scene import Apple, Branch, Leaf, Scene
from applenbv.world.textures import apple_texture_path, apple_uvs
from applenbv.world.truth import scene_truth

__all__ = ["APPLE_PADDING_M", "BUDGETED_PLANNING_CAP_S", "MoveResult", "PerceivedWorld", "World"]

#: Padding added to every apple's radius for collision checking (m), as in the seed.
APPLE_PADDING_M = 0.02
#: Wall-time cap (s) of a path search that has a check budget (``planning_checks``): a safety
#: net only, far beyond what the budgets of :class:`~applenbv.planners.base.MotionSafetyConfig`
#: take on this project's 2-core machine, so that the budget, not the load, ends a search.
BUDGETED_PLANNING_CAP_S = 60.0
_GROUND_HALF_SIZE_M = 2.0
#: Checkers :meth:`World.move_camera_to` keeps while the arm stands still (built from the
#: obstacles objects of the last attempts: one per canopy margin an episode plans with).
_PLANNING_CACHE = 4
_GROUND_HALF_THICKNESS_M = 0.01
_GROUND_RGBA = (0.55, 0.55, 0.55, 1.0)


@dataclass(frozen=True)
class MoveResult:
    """Outcome of :meth:`World.move_camera_to`.

    Attributes
    ----------
    success : bool
        The robot reached the pose (the joints were changed only on success).
    reason : str
        ``"ok"`` or why the move failed (unreachable, no collision-free IK, no path).
    ik_ms, motion_ms : float
        Wall time of IK and of motion planning (ms; ``motion_ms`` is 0 when IK failed).
    position_error_m, angle_error_rad : float
        Error of the IK solution's camera pose against the requested one (NaN if no solution).
    path_length_rad : float
        Joint-space length of the executed path (rad; 0 on failure).
    true_collisions : int
        Apples and branches the executed path touched in the true world (checked at
        ``TRUE_CHECK_STEP_RAD``; apples at their true radius), 0 on failure. Non-zero only when
        the move was planned against a perceived world that missed something.
    true_contacts : tuple of str
        Which ones (``"apple <i>"``, ``"branch <j>"``, scene order).
    obstacles_ms : float
        Wall time of building the checker of the planning world (ms): for a perceived world
        its voxels, swept and self filters (:meth:`CollisionChecker.from_perception`); the
        first use of the true world's checker; 0 for a ready checker.
    contacts_ms : float
        Wall time of the check of the executed path against the true world (ms; 0 on failure).
    """

    success: bool
    reason: str
    ik_ms: float
    motion_ms: float
    position_error_m: float
    angle_error_rad: float
    path_length_rad: float
    true_collisions: int = 0
    true_contacts: tuple[str, ...] = ()
    obstacles_ms: float = 0.0
    contacts_ms: float = 0.0


def _rgba(rgb: tuple[int, int, int]) -> list[float]:
    return [rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0, 1.0]


def _quat_xyzw_from_matrix(rot: NDArray[np.float64]) -> list[float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    m = rot
    trace = float(m[0, 0] + m[1, 1] + m[2, 2])
    if trace > 0.0:
        s = math.sqrt(trace + 1.0) * 2.0
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2.0
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2.0
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2.0
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    norm = math.sqrt(sum(x * x for x in q))
    return [float(x / norm) for x in q]


def _frame_with_z(z_axis: NDArray[np.float64], x_hint: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation whose z column is ``z_axis`` and x column is ``x_hint`` made orthogonal to it."""
    z = z_axis / np.linalg.norm(z_axis)
    x = x_hint - np.dot(x_hint, z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _display_available() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class World:
    """A scene in its own PyBullet client, with the UR5e and its wrist camera.

    Parameters
    ----------
    scene
        The scene to build.
    gui
        Open PyBullet's GUI instead of DIRECT (needs a display; ``ValueError`` otherwise).
    seed
        Seed of the camera noise/dropout generator and of IK restarts and motion planning.
    camera
        Camera configuration; default ``scene.camera``.
    segmentation
        How :meth:`perceive` labels apple pixels: ``"color"`` (the colour filter
        ``color_filter``) or ``"ground_truth"`` (PyBullet's segmentation mask, the oracle).
    color_filter
        The colour rule of ``"color"``; default
        :data:`~applenbv.world.perception.APPLE_FILTER` (tuned on orchard scenes; the seed's
        filter on the first wave's colours).

    Attributes
    ----------
    client : int
        The PyBullet client id.
    robot : UR5e
        The robot.
    apple_body_ids, leaf_body_ids, branch_body_ids : tuple of int
        Body ids, in scene order.
    ground_body_id : int
        Body id of the ground plane.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        gui: bool = False,
        seed: int = 0,
        camera: CameraConfig | None = None,
        segmentation: Literal["color", "ground_truth"] = "color",
        color_filter: ColorRule | None = None,
    ) -> None:
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
        if segmentation not in ("color", "ground_truth"):
            raise ValueError(
                f"segmentation must be 'color' or 'ground_truth', got {segmentation!r}"
            )
        if camera is not None and not isinstance(camera, CameraConfig):
            raise TypeError(f"camera must be a CameraConfig or None, got {type(camera).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        if gui and not _display_available():
            raise ValueError("gui=True needs a display (DISPLAY/WAYLAND_DISPLAY is not set)")
        self.scene = scene
        self.camera: CameraConfig = camera if camera is not None else scene.camera
        self.segmentation: Literal["color", "ground_truth"] = segmentation
        if color_filter is not None and not isinstance(color_filter, ColorFilter | ColorTable):
            raise TypeError(
                "color_filter must be a ColorFilter, a ColorTable or None, got "
                f"{type(color_filter).__name__}"
            )
        self.color_filter: ColorRule = APPLE_FILTER if color_filter is None else color_filter
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._n_moves = 0
        # The checkers built from PerceivedObstacles objects since the arm last moved, with the
        # state they were built in (joints of the self filter, swept paths): the attempts
        # between two scans plan against the same obstacles objects, one per canopy margin,
        # from one start (_planning_checker).
        self._planning_state: tuple[bytes, int] | None = None
        self._planning: list[tuple[PerceivedObstacles, CollisionChecker]] = []
        self.client: int = int(p.connect(p.GUI if gui else p.DIRECT))
        if self.client < 0:
            raise RuntimeError("could not connect to PyBullet")
        self._closed = False
        self._gui = gui
        self._textures: dict[str, int] = {}
        try:
            if gui:
                p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=self.client)
                p.resetDebugVisualizerCamera(
                    cameraDistance=1.8,
                    cameraYaw=50.0,
                    cameraPitch=-25.0,
                    cameraTargetPosition=[0.5, 0.0, 0.45],
                    physicsClientId=self.client,
                )
            self.ground_body_id = self._add_ground()
            self.apple_body_ids: tuple[int, ...] = tuple(self._add_apple(a) for a in scene.apples)
            self.leaf_body_ids: tuple[int, ...] = tuple(self._add_leaf(x) for x in scene.leaves)
            self.branch_body_ids: tuple[int, ...] = tuple(
                self._add_branch(b) for b in scene.branches
            )
            self.robot = UR5e(
                self.client,
                base_in_world=scene.robot_base,
                flange_from_camera=self.camera.flange_from_camera,
                start=scene.robot_start,
            )
            self.robot.set_joints(self.robot.home_joints)
            self._checker: CollisionChecker | None = None
            self._contact_checker: CollisionChecker | None = None
        except BaseException:
            self.close()
            raise

    # -- building ------------------------------------------------------------------------------

    def _add_ground(self) -> int:
        half = [_GROUND_HALF_SIZE_M, _GROUND_HALF_SIZE_M, _GROUND_HALF_THICKNESS_M]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        color = (
            list(_GROUND_RGBA)
            if self.scene.ground_color is None
            else _rgba(self.scene.ground_color)
        )
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=half, rgbaColor=color, physicsClientId=self.client
        )
        return int(
            p.createMultiBody(
                0.0,
                col,
                vis,
                basePosition=[0.0, 0.0, -_GROUND_HALF_THICKNESS_M],
                physicsClientId=self.client,
            )
        )

    def _add_apple(self, apple: Apple) -> int:
        col = p.createCollisionShape(
            p.GEOM_SPHERE, radius=apple.bounding_radius_m, physicsClientId=self.client
        )
        if apple.shape == "sphere" and apple.is_uniform_color:
            # the seed's apple: the radius-corrected icosphere file, one colour
            vis = p.createVisualShape(
                p.GEOM_MESH,
                fileName=apple_mesh_obj_path(),
                meshScale=[apple.radius, apple.radius, apple.radius],
                rgbaColor=_rgba(apple.uniform_color),
                physicsClientId=self.client,
            )
            return int(
                p.createMultiBody(
                    0.0, col, vis, basePosition=list(apple.center), physicsClientId=self.client
                )
            )
        local, faces = apple.local_mesh()
        directions = local / np.linalg.norm(local, axis=1, keepdims=True)
        textured = not apple.is_uniform_color
        vis = p.createVisualShape(
            p.GEOM_MESH,
            vertices=local.tolist(),
            indices=[int(i) for i in faces.reshape(-1)],
            normals=vertex_normals(local, faces).tolist(),
            uvs=apple_uvs(directions, apple.shape_seed).tolist(),
            rgbaColor=[1.0, 1.0, 1.0, 1.0] if textured else _rgba(apple.uniform_color),
            physicsClientId=self.client,
        )
        body = int(
            p.createMultiBody(
                0.0,
                col,
                vis,
                basePosition=list(apple.center),
                baseOrientation=_quat_xyzw_from_matrix(np.asarray(apple.world_from_local)),
                physicsClientId=self.client,
            )
        )
        if textured:
            path = apple_texture_path(
                apple.ground_color, apple.blush_color, apple.blush_fraction, apple.shape_seed
            )
            texture = self._texture(path)
            p.changeVisualShape(body, -1, textureUniqueId=texture, physicsClientId=self.client)
        return body

    def _texture(self, path: str) -> int:
        if path not in self._textures:
            texture = int(p.loadTexture(path, physicsClientId=self.client))
            if texture < 0:
                raise RuntimeError(f"PyBullet could not load the texture {path}")
            self._textures[path] = texture
        return self._textures[path]

    def _add_leaf(self, leaf: Leaf) -> int:
        vertices, faces = ellipse_disc(leaf.semi_axes[0], leaf.semi_axes[1])
        normals = np.tile([0.0, 0.0, 1.0], (len(vertices), 1))
        vis = p.createVisualShape(
            p.GEOM_MESH,
            vertices=vertices.tolist(),
            indices=[int(i) for i in faces.reshape(-1)],
            normals=normals.tolist(),
            rgbaColor=_rgba(leaf.color),
            physicsClientId=self.client,
        )
        rot = _frame_with_z(np.asarray(leaf.normal), np.asarray(leaf.major_axis))
        return int(
            p.createMultiBody(
                0.0,
                -1,
                vis,
                basePosition=list(leaf.center),
                baseOrientation=_quat_xyzw_from_matrix(rot),
                physicsClientId=self.client,
            )
        )

    def _add_branch(self, branch: Branch) -> int:
        start = np.asarray(branch.start)
        end = np.asarray(branch.end)
        axis = end - start
        hint = (
            np.array([1.0, 0.0, 0.0])
            if abs(axis[0]) < 0.9 * branch.length_m
            else np.array([0.0, 1.0, 0.0])
        )
        quat = _quat_xyzw_from_matrix(_frame_with_z(axis, hint))
        col = p.createCollisionShape(
            p.GEOM_CYLINDER,
            radius=branch.radius,
            height=branch.length_m,
            physicsClientId=self.client,
        )
        vis = p.createVisualShape(
            p.GEOM_CYLINDER,
            radius=branch.radius,
            length=branch.length_m,
            rgbaColor=_rgba(branch.color),
            physicsClientId=self.client,
        )
        return int(
            p.createMultiBody(
                0.0,
                col,
                vis,
                basePosition=[float(x) for x in (start + end) / 2.0],
                baseOrientation=quat,
                physicsClientId=self.client,
            )
        )

    # -- sensing -------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this World is closed")

    def world_from_camera(self) -> NDArray[np.float64]:
        """(4, 4) current camera pose (OpenCV optical frame) in world."""
        self._check_open()
        return np.asarray(self.robot.world_from_camera(self.robot.joints()), dtype=np.float64)

    def camera_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Current camera ``(position (3,), world_from_camera rotation (3, 3))`` in world."""
        pose = self.world_from_camera()
        return pose[:3, 3].copy(), pose[:3, :3].copy()

    def render(self) -> Frame:
        """Render a frame from the robot's current camera pose (noise/dropout from ``seed``)."""
        return render(
            self.client,
            self.world_from_camera(),
            self.camera,
            rng=self._rng,
            lighting=self.scene.lighting,
        )

    def apple_mask(self, frame: Frame) -> NDArray[np.bool_]:
        """The apple pixels of a frame by the world's ``segmentation`` method."""
        if self.segmentation == "color":
            return red_mask(frame.rgb, color_filter=self.color_filter)
        return ground_truth_mask(frame, self.apple_body_ids)

    def perceive(self, frame: Frame) -> Scan:
        """Every valid depth pixel of a frame as a labelled point (apple/other by ``segmentation``).

        See :func:`~applenbv.world.perception.perceive_frame`; points beyond the camera's
        ``far_m`` are dropped.
        """
        if self.segmentation == "ground_truth":
            mask = ground_truth_mask(frame, self.apple_body_ids)
        else:
            # the colour rule only where a point will be made (a fraction of the image)
            depth = frame.depth_m
            valid = np.isfinite(depth) & (depth > 0.0) & (depth <= self.camera.far_m)
            mask = np.zeros(depth.shape, dtype=bool)
            mask[valid] = self.color_filter.mask_from_hsv(*hsv(frame.rgb[valid]))
        return perceive_frame(frame, mask, max_depth_m=self.camera.far_m)

    def scan(self) -> Scan:
        """Render from the current camera pose and perceive the frame (:meth:`perceive`)."""
        return self.perceive(self.render())

    def ground_truth(self) -> GroundTruth:
        """The scene's true apples (for the metrics and oracle planners, never the estimate)."""
        return scene_truth(self.scene)

    # -- moving --------------------------------------------------------------------------------

    def collision_checker(self) -> CollisionChecker:
        """The world's :class:`~applenbv.world.robot.CollisionChecker` (built on first use)."""
        self._check_open()
        if self._checker is None:
            padded = [
                (tuple(a.center), a.bounding_radius_m + APPLE_PADDING_M) for a in self.scene.apples
            ]
            self._checker = CollisionChecker(
                self.client,
                self.robot,
                padded_spheres=padded,
                obstacle_body_ids=list(self.branch_body_ids),
                ground_z_m=0.0,
            )
        return self._checker

    def move_camera_to(
        self,
        position: ArrayLike,
        world_from_camera: ArrayLike,
        *,
        planning_world: PerceivedObstacles | PerceivedWorld | CollisionChecker | None = None,
        planning_checks: int | None = None,
    ) -> MoveResult:
        """Move the arm so the camera is at ``position`` with orientation ``world_from_camera``.

        Parameters
        ----------
        position
            (3,) target optical centre in world (m).
        world_from_camera
            (3, 3) target rotation of the OpenCV camera frame (+z = viewing direction).
        planning_world
            What IK and motion planning check against: a :class:`PerceivedWorld` or the
            episode's :class:`~applenbv.protocols.PerceivedObstacles` (what the robot
            perceived; voxels the arm stands in now are dropped), a ready checker, or None for
            the true world (:meth:`collision_checker`). Whatever was planned against, the
            executed path is then checked against the true world and its contacts reported in
            ``true_collisions``; the move still counts as made. The checker built from a
            ``PerceivedObstacles`` object is kept while the arm stands still and reused when
            the same object comes again (an episode's attempts between two scans): pass a new
            object for new obstacles, never one changed in place.
        planning_checks
            Budget of collision checks of the path search
            (:func:`~applenbv.world.robot.motion.plan_motion`'s ``max_checks``): the same
            move is found, or not, whatever the machine's load; the wall time is then only
            capped at :data:`BUDGETED_PLANNING_CAP_S`. None (default): the search has 5 s of
            wall time.

        Returns
        -------
        MoveResult
            Never raises for an unreachable or blocked pose: ``success`` is False and ``reason``
            says why; the joints are unchanged then.
        """
        self._check_open()
        pos = np.asarray(position, dtype=np.float64)
        rot = np.asarray(world_from_camera, dtype=np.float64)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"position must be a finite (3,) array, got shape {pos.shape}")
        if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
            raise ValueError(f"world_from_camera must be a finite (3, 3) array, got {rot.shape}")
        if np.abs(rot.T @ rot - np.eye(3)).max() > 1e-6 or np.linalg.det(rot) < 0.0:
            raise ValueError("world_from_camera must be a rotation matrix (orthonormal, det +1)")
        check_budget(planning_checks, "planning_checks")
        target = np.eye(4)
        target[:3, :3] = rot
        target[:3, 3] = pos
        q_start = self.robot.joints()
        obstacles_start = time.perf_counter()
        if isinstance(planning_world, PerceivedObstacles):
            checker = self._planning_checker(planning_world, q_start)
        elif isinstance(planning_world, PerceivedWorld):
            checker = planning_world.checker(self.robot, q_start)
        elif planning_world is not None:
            checker = planning_world
        else:
            checker = self.collision_checker()
        obstacles_ms = 1000.0 * (time.perf_counter() - obstacles_start)
        move_seed = self.seed * 1_000_003 + self._n_moves
        self._n_moves += 1
        ik = solve_ik(self.robot, target, q_start=q_start, checker=checker, seed=move_seed)
        if not ik.success:
            return MoveResult(
                success=False,
                reason=f"ik: {ik.reason}",
                ik_ms=ik.ik_ms,
                motion_ms=0.0,
                position_error_m=ik.position_error_m,
                angle_error_rad=ik.angle_error_rad,
                path_length_rad=0.0,
                obstacles_ms=obstacles_ms,
            )
        motion = plan_motion(
            self.robot,
            checker,
            q_start,
            ik.q,
            seed=move_seed,
            timeout_s=5.0 if planning_checks is None else BUDGETED_PLANNING_CAP_S,
            max_checks=planning_checks,
        )
        motion_ms = motion.motion_ms
        if not motion.success:
            self.robot.set_joints(q_start)
            return MoveResult(
                success=False,
                reason=f"motion: {motion.reason}",
                ik_ms=ik.ik_ms,
                motion_ms=motion_ms,
                position_error_m=ik.position_error_m,
                angle_error_rad=ik.angle_error_rad,
                path_length_rad=0.0,
                obstacles_ms=obstacles_ms,
            )
        # Kinematic execution along the planned (collision-checked) path; scans are taken at
        # rest, so no dynamics and nothing sees the joints on the way: only the GUI plays the
        # motion back (at ~240 waypoints/s), DIRECT goes straight to the goal.
        if self._gui:
            for q in motion.path:
                self.robot.set_joints(q)
                time.sleep(1.0 / 240.0)
        self.robot.set_joints(ik.q)
        length = motion.path_length_rad
        contacts_start = time.perf_counter()
        contacts = self._true_contacts(motion.path)
        contacts_ms = 1000.0 * (time.perf_counter() - contacts_start)
        return MoveResult(
            success=True,
            reason="ok",
            ik_ms=ik.ik_ms,
            motion_ms=motion_ms,
            position_error_m=ik.position_error_m,
            angle_error_rad=ik.angle_error_rad,
            path_length_rad=length,
            true_collisions=len(contacts),
            true_contacts=contacts,
            obstacles_ms=obstacles_ms,
            contacts_ms=contacts_ms,
        )

    def _planning_checker(
        self, obstacles: PerceivedObstacles, q_start: NDArray[np.float64]
    ) -> CollisionChecker:
        """The perceived checker of ``obstacles`` with the arm at ``q_start``: built as
        :meth:`PerceivedWorld.checker` does, or the one built before from the same object
        with the arm at the same joints and the same swept paths (a failed attempt moves
        nothing, so the next attempts of an episode need no new checker; a checker keeps no
        state that changes its answers)."""
        state = (
            np.ascontiguousarray(q_start, dtype=np.float64).tobytes(),
            len(swept_space(self.robot)),
        )
        if state != self._planning_state:
            self._planning_state, self._planning = state, []
        for built_from, built in self._planning:
            if built_from is obstacles:
                return built
        checker = PerceivedWorld(
            occupied_voxel_centers=obstacles.voxel_centers_in_world,
            voxel_size_m=obstacles.voxel_size_m,
            spheres=list(
                zip(
                    obstacles.sphere_centers_in_world.tolist(),
                    obstacles.sphere_radii_m.tolist(),
                    strict=True,
                )
            ),
            padding_m=0.0,  # the obstacles' radii are padded already
        ).checker(self.robot, q_start)
        # a few objects at most (one per canopy margin an episode plans with)
        self._planning = [*self._planning[-(_PLANNING_CACHE - 1) :], (obstacles, checker)]
        return checker

    def _true_contacts(self, path: NDArray[np.float64]) -> tuple[str, ...]:
        """Apples and branches the arm touches along ``path`` in the true world."""
        if self._contact_checker is None:
            self._contact_checker = true_contact_checker(
                self.robot,
                # shaped apples by their bounding sphere (conservative by up to ~10 % of the
                # radius along the stem of an oblate fruit); spheres exactly
                [(a.center, a.bounding_radius_m) for a in self.scene.apples],
                [(b.start, b.end, b.radius) for b in self.scene.branches],
            )
        return tuple(self._contact_checker.touched_on_path(path, TRUE_CHECK_STEP_RAD))

    # -- lifetime ------------------------------------------------------------------------------

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if not self._closed:
            self._closed = True
            if p.isConnected(physicsClientId=self.client):
                p.disconnect(physicsClientId=self.client)

    def __enter__(self) -> World:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
