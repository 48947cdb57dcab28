"""The contact diagnosis (applenbv.experiment.contacts): a true contact is located on the body
the arm touched and read in the map the move was planned with."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from applenbv._core import VoxelMap
from applenbv.experiment.contacts import (
    contact_summary,
    diagnose_episode,
    locate_contact,
    main,
    view_classes,
)
from applenbv.world.camera import Frame, Intrinsics
from applenbv.world.scene import Apple, Branch, Scene
from applenbv.world.sim import World


def _world_with_a_branch_through_the_wrist() -> tuple[World, np.ndarray]:
    """A world whose only branch crosses the arm's wrist 3 at the start joints."""
    probe = World(Scene(name="probe", apples=(Apple(center=(0.8, 0.0, 0.7), radius=0.04),)))
    q = probe.robot.joints()
    wrist = probe.robot.link_frames(q)[5][:3, 3]
    probe.close()
    branch = Branch(
        start=tuple(wrist - np.array([0.0, 0.2, 0.0])),
        end=tuple(wrist + np.array([0.0, 0.2, 0.0])),
        radius=0.01,
    )
    scene = Scene(
        name="branch-through-wrist",
        apples=(Apple(center=(0.8, 0.0, 0.7), radius=0.04),),
        branches=(branch,),
    )
    world = World(scene)
    return world, np.vstack([q, q])


def test_a_contact_is_located_on_the_touched_branch_and_read_in_the_planning_map() -> None:
    """The branch through the wrist is touched at the path's start by the wrist; an empty map
    calls every touched point never observed, with no occupied voxel to measure from; a map with
    the branch's cells occupied puts the nearest occupied voxel within a voxel of it."""
    world, path = _world_with_a_branch_through_the_wrist()
    try:
        assert world._true_contacts(path) == ("branch 0",)
        empty = VoxelMap(0.01)
        report = locate_contact(world, path, "branch 0", empty, move=1)
        assert report.label == "branch 0"
        assert report.body_radius_m == pytest.approx(0.01)
        assert "wrist_3_link" in report.links
        assert report.path_fraction == 0.0
        assert report.n_points > 0
        assert report.n_unknown == report.n_points
        assert report.occupied_distance_min_m is None
        # no frame before the move: every touched point is outside every view
        assert report.n_outside_views == report.n_points
        assert report.n_behind_surfaces == report.n_in_open_view == 0
        assert report.centroid_m is not None
        branch = world.scene.branches[0]
        a, b = np.asarray(branch.start), np.asarray(branch.end)
        axis = a + np.linspace(0, 1, 200)[:, None] * (b - a)
        seen = VoxelMap(0.01)
        seen.insert_scan(axis, np.asarray(world.robot.link_frames(path[0])[6][:3, 3]))
        located = locate_contact(world, path, "branch 0", seen, move=1)
        assert located.n_occupied > 0
        assert located.occupied_distance_min_m is not None
        assert located.occupied_distance_min_m < 0.01
    finally:
        world.close()


def _frame_looking_along_x(depth_m: float) -> Frame:
    """A 40 x 30 frame from the origin looking along world +x (image right = world -y, down =
    world -z), every pixel measuring ``depth_m`` (NaN: no return)."""
    world_from_camera = np.eye(4)
    world_from_camera[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    return Frame(
        rgb=np.zeros((30, 40, 3), np.uint8),
        depth_m=np.full((30, 40), depth_m, np.float32),
        segmentation=np.full((30, 40), -1, np.int32),
        world_from_camera=world_from_camera,
        intrinsics=Intrinsics(fx=20.0, fy=20.0, cx=19.5, cy=14.5),
    )


def test_a_point_is_outside_every_view_behind_a_surface_or_in_open_view() -> None:
    """A point 1 m ahead is in view; one behind the camera and one far off the image's side
    are outside every view. Ahead, it is behind a surface only when every frame holding it
    measured something nearer than it by more than the tolerance: a frame with no return there,
    or one whose return lies beyond it, leaves it in open view."""
    points = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 5.0, 0.0]])
    near, none, far = (_frame_looking_along_x(d) for d in (0.5, np.nan, 2.0))
    in_view, behind = view_classes(points, [], 0.01)
    assert not in_view.any()
    assert not behind.any()
    in_view, behind = view_classes(points, [near], 0.01)
    assert in_view.tolist() == [True, False, False]
    assert behind.tolist() == [True, False, False]
    for frames in ([none], [far], [near, none], [far, near]):
        in_view, behind = view_classes(points, frames, 0.01)
        assert in_view.tolist() == [True, False, False]
        assert not behind.any()
    # the tolerance: a surface measured within it of the point does not hide the point
    in_view, behind = view_classes(points, [_frame_looking_along_x(0.995)], 0.01)
    assert in_view[0]
    assert not behind[0]


def _single_margin_report(out: Path, scenes: str, workers: int = 1) -> dict[str, Any]:
    """The command line's report of 1-move nbv episodes on ``scenes`` with the single 0.15 m
    canopy margin (the rule before the preferred margin), written to ``out`` and read back."""
    argv = [
        "--scenes",
        scenes,
        "--planner",
        "nbv",
        "--views",
        "1",
        "--planner-option",
        "safety.preferred_canopy_margin_m=none",
        "--workers",
        str(workers),
        "--json",
        str(out),
    ]
    assert main(argv) == 0
    document: dict[str, Any] = json.loads(out.read_text())
    return document


@pytest.mark.slow
def test_the_single_margin_rules_first_move_on_an_orchard_scene_hits_a_never_observed_branch(
    tmp_path: Path,
) -> None:
    """suite:orchard/20, nbv, the single 0.15 m canopy margin (the rule before the preferred
    margin): the first move touches a thin branch the start scan never observed, farther than
    0.15 m from every occupied voxel, so the unseen-canopy rule could not see it (the command
    line writes the report as JSON). With the default rule (plan in the 0.30 m canopy first) the
    same first move touches nothing."""
    document = _single_margin_report(tmp_path / "contacts.json", "suite:orchard/20")
    (episode,) = document["episodes"]
    assert episode["collisions"] >= 1
    contact = episode["contacts"][0]
    assert contact["label"].startswith("branch")
    assert contact["n_points"] > 0
    assert contact["n_unknown"] == contact["n_points"]
    assert contact["occupied_distance_min_m"] > 0.15
    classes = ("n_outside_views", "n_behind_surfaces", "n_in_open_view")
    assert sum(contact[c] for c in classes) == contact["n_points"]
    assert document["summary"]["all_points_never_observed"] >= 1
    default = diagnose_episode("suite:orchard/20", "nbv", views=1)
    assert default.n_moves == 1
    assert contact_summary([default])["collisions"] == 0


def test_workers_below_one_are_refused_by_the_command_line(tmp_path: Path) -> None:
    """``--workers 0`` is a usage error (exit 2) and writes nothing."""
    out = tmp_path / "contacts.json"
    argv = ["--scenes", "seed", "--workers", "0", "--json", str(out)]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert not out.exists()


@pytest.mark.slow
def test_the_report_is_the_same_with_two_worker_processes(tmp_path: Path) -> None:
    """Two scenes replayed in two spawned processes give the report of one process, episode
    for episode in the order the scenes were given (contact locations and view classes
    included)."""
    scenes = "suite:orchard/20,suite:orchard/1"
    serial, parallel = (
        _single_margin_report(tmp_path / f"contacts-{n}.json", scenes, workers=n) for n in (1, 2)
    )
    assert [e["scene"] for e in parallel["episodes"]] == ["suite:orchard/20", "suite:orchard/1"]
    assert parallel["episodes"] == serial["episodes"]
    assert parallel["summary"] == serial["summary"]
    assert serial["summary"]["collisions"] >= 1
