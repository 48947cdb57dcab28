"""The simulated world: scenes, the wrist RGB-D camera, perception and the PyBullet world.

Modules: :mod:`~applenbv.world.scene` (scene dataclasses and the TOML format),
:mod:`~applenbv.world.generator` (random reachable canopies), :mod:`~applenbv.world.camera`
(camera model and TinyRenderer rendering), :mod:`~applenbv.world.meshes` (run-time meshes),
:mod:`~applenbv.world.perception` (red filter, deprojection), :mod:`~applenbv.world.sim`
(:class:`World`) and :mod:`applenbv.world.robot` (UR5e, IK, collision checking, motion).
"""

from applenbv.world.camera import CameraConfig, Frame, Intrinsics, render
from applenbv.world.generator import generate_scene
from applenbv.world.perception import Scan, apple_points, deproject, red_mask
from applenbv.world.robot import (
    CollisionChecker,
    IkResult,
    MotionResult,
    UR5e,
    plan_motion,
    solve_ik,
)
from applenbv.world.scene import (
    Apple,
    Branch,
    Leaf,
    Scene,
    SceneError,
    load_scene,
    resolve_scene,
    save_scene,
    scene_from_toml,
    scene_to_toml,
    seed_scene,
)
from applenbv.world.sim import MoveResult, World

__all__ = [
    "Apple",
    "Branch",
    "CameraConfig",
    "CollisionChecker",
    "Frame",
    "IkResult",
    "Intrinsics",
    "Leaf",
    "MotionResult",
    "MoveResult",
    "Scan",
    "Scene",
    "SceneError",
    "UR5e",
    "World",
    "apple_points",
    "deproject",
    "generate_scene",
    "load_scene",
    "plan_motion",
    "red_mask",
    "render",
    "resolve_scene",
    "save_scene",
    "scene_from_toml",
    "scene_to_toml",
    "seed_scene",
    "solve_ik",
]
