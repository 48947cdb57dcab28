"""The canopy generator: deterministic, non-overlapping, reachable, visible, occluders placed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from applenbv.world import generate_scene, scene_to_toml
from applenbv.world.generator import APPLE_REGION_M, MIN_APPLE_GAP_M, REACH_M, STANDOFF_M

SEEDS = range(12)
SHOULDER = np.array([0.0, 0.0, 0.1625])


def test_same_seed_same_scene() -> None:
    for seed in (0, 7, 123456):
        a = generate_scene(seed, n_apples=6, leaf_density=0.5, n_branches=3)
        b = generate_scene(seed, n_apples=6, leaf_density=0.5, n_branches=3)
        assert a == b
        assert scene_to_toml(a) == scene_to_toml(b)


def test_different_seeds_differ() -> None:
    scenes = [scene_to_toml(generate_scene(seed)) for seed in SEEDS]
    assert len(set(scenes)) == len(scenes)


@pytest.mark.parametrize("seed", SEEDS)
def test_apples_are_separated_in_region_reachable_and_visible(seed: int) -> None:
    scene = generate_scene(seed, n_apples=8, radius_range_m=(0.03, 0.05))
    centers = np.array([a.center for a in scene.apples])
    radii = np.array([a.radius for a in scene.apples])
    assert len(centers) == 8
    assert np.all((radii >= 0.03) & (radii <= 0.05))
    for axis, (lo, hi) in enumerate(APPLE_REGION_M):
        assert np.all((centers[:, axis] >= lo) & (centers[:, axis] <= hi))
    # reachable with a standoff: a camera 0.25 m from the apple towards the shoulder is in reach
    for c in centers:
        camera = c + STANDOFF_M * (SHOULDER - c) / np.linalg.norm(SHOULDER - c)
        assert np.linalg.norm(camera - SHOULDER) <= REACH_M + 1e-9
    for i in range(len(centers)):
        for j in range(i + 1, len(centers)):
            gap = np.linalg.norm(centers[i] - centers[j]) - radii[i] - radii[j]
            assert gap >= MIN_APPLE_GAP_M
            # visible from the front: the nearer apple does not cover the other's centre line
            near = i if centers[i, 0] < centers[j, 0] else j
            lateral = np.linalg.norm(centers[i, 1:] - centers[j, 1:])
            assert lateral >= radii[near]


def test_leaf_density_controls_projected_leaf_area() -> None:
    for density in (0.3, 1.0):
        scene = generate_scene(4, leaf_density=density)
        centers = np.array([a.center for a in scene.apples])
        radii = np.array([a.radius for a in scene.apples])
        width = (centers[:, 1] + radii).max() - (centers[:, 1] - radii).min() + 0.1
        height = (centers[:, 2] + radii).max() - (centers[:, 2] - radii).min() + 0.1
        projected = sum(
            math.pi
            * leaf.semi_axes[0]
            * leaf.semi_axes[1]
            * abs(leaf.normal[0])
            / np.linalg.norm(leaf.normal)
            for leaf in scene.leaves
        )
        ratio = projected / (width * height)
        # leaves are added until the sum reaches the density; one leaf is at most ~80 cm^2
        assert density <= ratio <= density + math.pi * 0.05 * 0.035 / (width * height)
    assert generate_scene(4).leaves == ()


def test_leaves_do_not_cut_apples_and_branches_clear_them() -> None:
    scene = generate_scene(9, leaf_density=1.5, n_branches=6)
    assert len(scene.branches) == 6
    for leaf in scene.leaves:
        n = np.array(leaf.normal) / np.linalg.norm(leaf.normal)
        for apple in scene.apples:
            d = np.array(apple.center) - np.array(leaf.center)
            if abs(d @ n) < apple.radius:
                assert np.linalg.norm(d) >= apple.radius + leaf.semi_axes[0]
        assert leaf.color[1] > leaf.color[0]  # green
    for branch in scene.branches:
        a, b = np.array(branch.start), np.array(branch.end)
        for apple in scene.apples:
            c = np.array(apple.center)
            t = np.clip((c - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            assert np.linalg.norm(a + t * (b - a) - c) >= apple.radius + branch.radius + 0.01


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_apples": 0}, "n_apples"),
        ({"n_apples": 31}, "n_apples"),
        ({"radius_range_m": (0.05, 0.03)}, "radius_range_m"),
        ({"radius_range_m": (0.001, 0.03)}, "radius_range_m"),
        ({"leaf_density": -0.1}, "leaf_density"),
        ({"n_branches": -1}, "n_branches"),
    ],
)
def test_bad_arguments_are_rejected(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        generate_scene(0, **kwargs)  # type: ignore[arg-type]


def test_impossible_packing_is_reported() -> None:
    with pytest.raises(ValueError, match="could not place 30 apples"):
        generate_scene(0, n_apples=30, radius_range_m=(0.08, 0.08))


def test_standoff_views_of_generated_apples_are_kinematically_reachable() -> None:
    """A camera 0.25 m from each apple, on the line to the shoulder, looking at it: IK solves."""
    from applenbv.world import CameraConfig, World, solve_ik

    for seed in range(4):
        scene = generate_scene(seed, n_apples=6)
        with World(scene, camera=CameraConfig(width=32, height=24)) as world:
            for apple in scene.apples:
                c = np.array(apple.center)
                position = c + STANDOFF_M * (SHOULDER - c) / np.linalg.norm(SHOULDER - c)
                z = (c - position) / np.linalg.norm(c - position)
                x = np.cross(z, [0.0, 0.0, 1.0])
                x /= np.linalg.norm(x)
                target = np.eye(4)
                target[:3, :3] = np.column_stack([x, np.cross(z, x), z])
                target[:3, 3] = position
                result = solve_ik(world.robot, target, q_start=world.robot.home_joints, seed=seed)
                assert result.success, (seed, apple, result.reason)
