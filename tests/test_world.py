"""The PyBullet world: building scenes, scanning from the robot's camera, moving the camera."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from applenbv.protocols import PerceivedObstacles
from applenbv.world import (
    CameraConfig,
    Scan,
    Scene,
    World,
    generate_scene,
    seed_scene,
)
from applenbv.world.robot.collision import PerceivedWorld


def _nearest_apple(points: np.ndarray, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    centers = np.array([a.center for a in scene.apples])
    radii = np.array([a.radius for a in scene.apples])
    d = np.linalg.norm(points[:, None] - centers[None], axis=2) - radii
    index = np.abs(d).argmin(axis=1)
    return index, d[np.arange(len(points)), index]


def test_home_scan_sees_every_seed_apple_on_its_true_sphere() -> None:
    scene = seed_scene()
    with World(scene) as world:
        position, rotation = world.camera_pose()
        np.testing.assert_allclose(position, [0.247, -0.025, 0.772], atol=1e-6)  # the seed start
        np.testing.assert_allclose(rotation[:, 2], [1.0, 0.0, 0.0], atol=1e-6)
        scan = world.scan()
        assert isinstance(scan, Scan)
        np.testing.assert_allclose(scan.sensor_origin_in_world, position)
        assert scan.frame.rgb.shape == (480, 640, 3)
        points = scan.points_in_world
        assert points.dtype == np.float64
        assert points.shape[1] == 3
        index, err = _nearest_apple(points, scene)
        counts = np.bincount(index, minlength=len(scene.apples))
        assert np.all(counts >= 500), counts
        assert np.abs(err).max() < 1e-3
        assert np.median(np.abs(err)) < 0.3e-3
        assert abs(err.mean()) < 0.05e-3


def test_color_and_ground_truth_segmentation_agree() -> None:
    scene = generate_scene(2, leaf_density=0.5, n_branches=2)
    cfg = CameraConfig(width=200, height=150)
    with World(scene, camera=cfg) as a, World(scene, camera=cfg, segmentation="ground_truth") as b:
        assert a.client != b.client
        pa = a.scan().points_in_world
        pb = b.scan().points_in_world
        assert len(pb) > 200
        assert abs(len(pa) - len(pb)) <= max(5, 0.01 * len(pb))


def test_scan_is_perceive_of_render() -> None:
    """`scan()` is exactly `perceive(render())` (the episode times the two halves apart)."""
    cfg = CameraConfig(width=160, height=120)
    with World(seed_scene(), camera=cfg) as world:
        scan = world.scan()
        split = world.perceive(world.render())
    assert len(scan.points_in_world) > 100
    np.testing.assert_array_equal(scan.points_in_world, split.points_in_world)
    np.testing.assert_array_equal(scan.sensor_origin_in_world, split.sensor_origin_in_world)


def test_world_builds_every_object_with_its_own_client() -> None:
    scene = generate_scene(6, n_apples=4, leaf_density=0.3, n_branches=2)
    with World(scene) as world:
        assert len(world.apple_body_ids) == 4
        assert len(world.leaf_body_ids) == len(scene.leaves)
        assert len(world.branch_body_ids) == 2
        for body, apple in zip(world.apple_body_ids, scene.apples, strict=True):
            pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
            np.testing.assert_allclose(pos, apple.center)
        for body, branch in zip(world.branch_body_ids, scene.branches, strict=True):
            pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=world.client)
            axis = np.reshape(p.getMatrixFromQuaternion(quat), (3, 3))[:, 2]
            direction = np.subtract(branch.end, branch.start) / branch.length_m
            np.testing.assert_allclose(pos, np.add(branch.start, branch.end) / 2, atol=1e-12)
            assert abs(float(axis @ direction)) == pytest.approx(1.0)
        client = world.client
        np.testing.assert_allclose(world.robot.joints(), world.robot.home_joints, atol=1e-12)
    assert not p.isConnected(physicsClientId=client)


def test_noisy_scans_are_seeded() -> None:
    cfg = CameraConfig(width=160, height=120, depth_noise_m_per_m2=0.004, dropout=0.02)

    def points(seed: int) -> np.ndarray:
        with World(seed_scene(), camera=cfg, seed=seed) as world:
            return world.scan().points_in_world

    np.testing.assert_array_equal(points(1), points(1))
    assert not np.array_equal(points(1), points(2))


def test_move_camera_to_reaches_the_pose_and_scans_from_there() -> None:
    scene = seed_scene()
    with World(scene, camera=CameraConfig(width=160, height=120)) as world:
        _, rotation = world.camera_pose()
        target = np.array([0.40, -0.15, 0.60])
        result = world.move_camera_to(target, rotation, planning_checks=200_000)
        assert result.success, result.reason
        assert result.reason == "ok"
        assert result.position_error_m <= 1e-3
        assert result.angle_error_rad <= np.radians(0.5)
        assert result.path_length_rad > 0.0
        position, new_rotation = world.camera_pose()
        np.testing.assert_allclose(position, target, atol=1e-3)
        np.testing.assert_allclose(new_rotation, rotation, atol=1e-3)
        scan = world.scan()
        np.testing.assert_allclose(scan.sensor_origin_in_world, target, atol=1e-3)
        _, err = _nearest_apple(scan.points_in_world, scene)
        assert len(err) > 100
        assert np.median(np.abs(err)) < 1e-3


def test_unreachable_move_fails_with_a_reason_and_does_not_move() -> None:
    with World(seed_scene(), camera=CameraConfig(width=64, height=48)) as world:
        q0 = world.robot.joints()
        _, rotation = world.camera_pose()
        result = world.move_camera_to(np.array([2.0, 0.0, 0.5]), rotation)
        assert not result.success
        assert "unreachable" in result.reason
        np.testing.assert_array_equal(world.robot.joints(), q0)
        # a camera inside an apple is refused by the collision checker
        inside = np.array(seed_scene().apples[0].center)
        result = world.move_camera_to(inside, rotation)
        assert not result.success
        np.testing.assert_array_equal(world.robot.joints(), q0)


def test_attempts_from_one_pose_against_one_obstacles_object_share_its_checker(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Between two scans an episode plans every attempt against the same PerceivedObstacles
    object: while the arm stands still the world builds its checker once, and the answers are
    those of a freshly built one; after a move (new joints, a new swept path) it builds anew."""
    built: list[object] = []
    original = PerceivedWorld.checker

    def counting(self: PerceivedWorld, *args: object, **kwargs: object) -> object:
        checker = original(self, *args, **kwargs)  # type: ignore[arg-type]
        built.append(checker)
        return checker

    monkeypatch.setattr(PerceivedWorld, "checker", counting)
    apple = seed_scene().apples[0]
    inside = np.array(apple.center)

    def obstacles() -> PerceivedObstacles:
        return PerceivedObstacles(
            voxel_centers_in_world=np.array([[0.5, 0.3, 0.2]]),
            voxel_size_m=0.01,
            sphere_centers_in_world=inside.reshape(1, 3),
            sphere_radii_m=np.array([apple.radius + 0.02]),
        )

    seen = obstacles()
    with World(seed_scene(), camera=CameraConfig(width=64, height=48)) as world:
        _, rotation = world.camera_pose()
        first = world.move_camera_to(inside, rotation, planning_world=seen)
        again = world.move_camera_to(inside, rotation, planning_world=seen)
        assert not first.success
        assert again.reason == first.reason
        assert len(built) == 1
        fresh = world.move_camera_to(inside, rotation, planning_world=obstacles())
        assert len(built) == 2
        assert fresh.reason == first.reason
        target = np.array([0.40, -0.15, 0.60])
        moved = world.move_camera_to(target, rotation, planning_world=seen, planning_checks=200_000)
        assert moved.success, moved.reason
        world.move_camera_to(inside, rotation, planning_world=seen)
        assert len(built) == 3
        assert built[2] is not built[0]


def test_bad_arguments_and_closed_world() -> None:
    with pytest.raises(TypeError, match="Scene"):
        World("seed")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="segmentation"):
        World(seed_scene(), segmentation="magic")  # type: ignore[arg-type]
    world = World(seed_scene(), camera=CameraConfig(width=32, height=24))
    with pytest.raises(ValueError, match="rotation matrix"):
        world.move_camera_to(np.zeros(3), np.eye(3) * 2.0)
    with pytest.raises(ValueError, match="position"):
        world.move_camera_to(np.zeros(2), np.eye(3))
    q0 = world.robot.joints()
    for bad in (0, -3, 1.5, True):
        with pytest.raises(ValueError, match="planning_checks must be None or an int > 0"):
            world.move_camera_to(np.array([0.4, -0.15, 0.6]), np.eye(3), planning_checks=bad)  # type: ignore[arg-type]
    np.testing.assert_array_equal(world.robot.joints(), q0)  # a rejected call moves nothing
    world.close()
    world.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        world.scan()


def test_gui_without_display_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ValueError, match="display"):
        World(seed_scene(), gui=True)


def test_apple_shaped_fruit_renders_on_its_mesh_with_its_blush() -> None:
    from applenbv.world import Apple, Lighting
    from applenbv.world.perception import SEED_FILTER, hsv, red_mask
    from applenbv.world.scene import _surface_distance
    from applenbv.world.textures import blush_frame

    def make(seed: int) -> Apple:
        return Apple(
            center=(0.75, 0.0, 0.72),
            radius=0.042,
            shape="apple",
            height_ratio=0.88,
            axis=(0.2, 0.1, 1.0),
            asymmetry=0.05,
            shape_seed=seed,
            ground_color=(205, 195, 80),
            blush_color=(170, 25, 35),
            blush_fraction=0.5,
        )

    # a seed whose blush faces sideways from the start view (+x), so both colours are seen
    seed = next(
        s for s in range(100) if abs(float((make(s).world_from_local @ blush_frame(s)[0])[0])) < 0.2
    )
    apple = make(seed)
    scene = Scene(
        name="one-apple",
        apples=(apple,),
        lighting=Lighting(toward_light_in_world=(-1.0, 0.2, 1.0), specular=0.1, shadows=True),
    )
    with World(scene, camera=CameraConfig(width=320, height=240), segmentation="ground_truth") as w:
        body = w.apple_body_ids[0]
        _, quat = p.getBasePositionAndOrientation(body, physicsClientId=w.client)
        rot = np.reshape(p.getMatrixFromQuaternion(quat), (3, 3))
        np.testing.assert_allclose(rot, apple.world_from_local, atol=1e-6)
        frame = w.render()
        scan = w.perceive(frame)
        points = scan.apple_points
        assert len(points) > 1500
        dist = np.linalg.norm(points - np.array(apple.center), axis=1)
        err = dist - _surface_distance(apple, points)
        assert np.median(np.abs(err)) < 0.3e-3
        assert np.abs(err).max() < 2e-3
        pixels = frame.rgb[frame.segmentation == body]
        hue, _, _ = hsv(pixels)
        red = np.abs(hue) < 15.0
        yellow = (hue > 35.0) & (hue < 75.0)
        assert 0.15 < red.mean() < 0.85  # both the blush and the ground colour are in view
        assert 0.15 < yellow.mean() < 0.85
        # the seed's filter misses the yellow part that the tuned one is meant to keep
        seed_mask = red_mask(frame.rgb, color_filter=SEED_FILTER)[frame.segmentation == body]
        assert seed_mask.mean() < 0.85
