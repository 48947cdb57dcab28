"""How much of each apple the robot's start view sees.

Definition
----------
Each apple's rendered mesh is sampled at ``n_samples`` area-uniform surface points
(:func:`~applenbv.world.meshes.sample_surface`, seeded by the apple's ``shape_seed``), each with
its face's outward normal. From the start camera (the robot's home pose) a sample is

* **facing** when its normal points towards the optical centre;
* **in the frustum** when it projects inside the image and its z-depth is within the camera's
  ``[near_m, far_m]``;
* **visible** when, in addition, the start frame's segmentation at its pixel (rounded to the
  nearest pixel centre) is this apple — nothing (leaf, branch, other apple) is in front of it.

The **visible fraction** is ``visible / facing``: the share of the camera-facing half of the
apple that the start view actually sees (1 for an unoccluded apple wholly in view, 0 for one that
is hidden or outside the view). The **visible surface fraction** is ``visible / all samples``
(at most about 0.45 even unoccluded, since a camera sees less than half of a sphere). An apple is
**outside the frustum** when none of its facing samples is in the frustum.

``python -m applenbv.world.visibility NAME --out docs/results/visibility_NAME.json`` writes the
per-apple numbers and the distribution of a suite.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from applenbv.world.camera import pixels_of, render
from applenbv.world.meshes import sample_surface_faces
from applenbv.world.scene import Scene
from applenbv.world.sim import World
from applenbv.world.suites import SUITE_NAMES, get_suite

__all__ = ["AppleVisibility", "start_view_visibility", "suite_visibility_report"]


@dataclass(frozen=True)
class AppleVisibility:
    """Start-view visibility of one apple (definitions in the module docstring).

    Attributes
    ----------
    visible_fraction : float
        ``visible / facing`` (0 when no sample faces the camera).
    visible_surface_fraction : float
        ``visible / n_samples``.
    in_frustum_fraction : float
        ``in frustum / facing``.
    outside_frustum : bool
        No facing sample is in the frustum.
    n_samples, n_facing, n_visible : int
        The counts.
    """

    visible_fraction: float
    visible_surface_fraction: float
    in_frustum_fraction: float
    outside_frustum: bool
    n_samples: int
    n_facing: int
    n_visible: int


def _face_normals(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    n = np.cross(b - a, c - a)
    out: NDArray[np.float64] = n / np.linalg.norm(n, axis=1, keepdims=True)
    return out


def _samples_with_normals(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], n: int, seed: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    points, face = sample_surface_faces(vertices, faces, n, seed=seed)
    return points, _face_normals(vertices, faces)[face]


def start_view_visibility(scene: Scene, *, n_samples: int = 1000) -> list[AppleVisibility]:
    """The start-view visibility of every apple of ``scene``, in scene order.

    Parameters
    ----------
    scene
        The scene (built in its own DIRECT PyBullet client, robot at home).
    n_samples
        Surface samples per apple (≥ 10).
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 10:
        raise ValueError(f"n_samples must be an int >= 10, got {n_samples!r}")
    out: list[AppleVisibility] = []
    with World(scene) as world:
        pose = world.world_from_camera()
        frame = render(
            world.client,
            pose,
            scene.camera,
            rng=np.random.default_rng(0),
            lighting=scene.lighting,
        )
        origin = pose[:3, 3]
        for apple, body in zip(scene.apples, world.apple_body_ids, strict=True):
            vertices, faces = apple.mesh_in_world()
            points, normals = _samples_with_normals(vertices, faces, n_samples, apple.shape_seed)
            facing = np.einsum("ij,ij->i", normals, origin - points) > 0.0
            u, v, z, in_image = pixels_of(points, pose, frame.intrinsics, frame.segmentation.shape)
            in_frustum = in_image & (z >= scene.camera.near_m) & (z <= scene.camera.far_m)
            seen = np.zeros(len(points), dtype=bool)
            idx = np.nonzero(facing & in_frustum)[0]
            seen[idx] = frame.segmentation[v[idx], u[idx]] == body
            n_facing = int(facing.sum())
            n_visible = int((seen & facing).sum())
            n_in = int((facing & in_frustum).sum())
            out.append(
                AppleVisibility(
                    visible_fraction=n_visible / n_facing if n_facing else 0.0,
                    visible_surface_fraction=n_visible / n_samples,
                    in_frustum_fraction=n_in / n_facing if n_facing else 0.0,
                    outside_frustum=n_in == 0,
                    n_samples=n_samples,
                    n_facing=n_facing,
                    n_visible=n_visible,
                )
            )
    return out


def suite_visibility_report(name: str, *, n_samples: int = 1000) -> dict[str, object]:
    """Per-apple start-view visibility of every scene of a suite, and its distribution."""
    suite = get_suite(name)
    t0 = time.perf_counter()
    scenes: list[dict[str, object]] = []
    fractions: list[float] = []
    outside: list[bool] = []
    for i in range(len(suite)):
        scene = suite.scene(i)
        apples = start_view_visibility(scene, n_samples=n_samples)
        fractions += [a.visible_fraction for a in apples]
        outside += [a.outside_frustum for a in apples]
        scenes.append({"index": i, "name": scene.name, "apples": [asdict(a) for a in apples]})
    values = np.asarray(fractions)
    summary: dict[str, object] = {
        "n_scenes": len(suite),
        "n_apples": len(values),
        "median_visible_fraction": float(np.median(values)) if len(values) else None,
        "quartiles_visible_fraction": (
            [float(q) for q in np.quantile(values, [0.25, 0.75])] if len(values) else None
        ),
        "mean_visible_fraction": float(values.mean()) if len(values) else None,
        "histogram_visible_fraction": {
            "bin_edges": [round(x, 2) for x in np.linspace(0.0, 1.0, 11).tolist()],
            "counts": np.histogram(values, bins=np.linspace(0.0, 1.0, 11))[0].tolist(),
        },
        "fraction_fully_hidden": float(np.mean(values == 0.0)) if len(values) else None,
        "fraction_outside_frustum": float(np.mean(outside)) if outside else None,
    }
    return {
        "suite": suite.to_dict(),
        "definition": (
            "visible_fraction = visible / camera-facing surface samples from the start view "
            "(applenbv.world.visibility)"
        ),
        "n_samples_per_apple": n_samples,
        "summary": summary,
        "scenes": scenes,
        "wall_s": time.perf_counter() - t0,
    }


def _main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m applenbv.world.visibility",
        description="Start-view visible fraction of every apple of a suite.",
    )
    parser.add_argument("name", choices=SUITE_NAMES)
    parser.add_argument("--out", type=Path, help="JSON file to write (default: print)")
    args = parser.parse_args(argv)
    report = suite_visibility_report(args.name)
    text = json.dumps(report, indent=2) + "\n"
    if args.out is None:
        print(text, end="")
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text, encoding="utf-8")
        print(f"wrote {args.out}: {json.dumps(report['summary'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
