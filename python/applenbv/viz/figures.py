"""The static pictures of an episode: ``scene.png`` and captioned view images.

:func:`plot_scene` draws two panels:

* **the apples, zoomed**: the axes span the apples (true and fitted) plus a margin, so that the
  apples are not blobs in a metre-wide box; each fitted sphere is a translucent surface in its
  apple's colour *over* the true sphere's dashed black wireframe (so both are visible), the
  fitter's points, and the occluders that reach into the box -- leaves as filled green discs,
  branches as brown tubes;
* **the cameras**: the same scene zoomed out to hold every camera pose, optical axes as arrows,
  with at most ``max_labels`` view numbers (the start, the last, and evenly spaced ones between;
  failed requests as grey crosses).

:func:`save_view_images` writes ``views/view_NNN.png`` with a caption above each image: the view
number, what it was for (the start, or the target apple and bin), and the voxels it added.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from applenbv.viz._apples import radius_m
from applenbv.viz.colors import APPLE_COLORS, label_colors

__all__ = ["plot_scene", "save_view_images", "view_caption"]

FloatArray = npt.NDArray[np.float64]


def _sphere(center: npt.ArrayLike, radius: float, n: int = 18) -> tuple[FloatArray, ...]:
    c = np.asarray(center, dtype=np.float64).reshape(3)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    return (
        c[0] + radius * np.cos(u) * np.sin(v),
        c[1] + radius * np.sin(u) * np.sin(v),
        c[2] + radius * np.cos(v),
    )


def _leaf_polygon(leaf: Any, n: int = 24) -> FloatArray:
    normal = np.asarray(leaf.normal, dtype=np.float64)
    normal /= np.linalg.norm(normal)
    major = np.asarray(leaf.major_axis, dtype=np.float64)
    major = major - normal * float(major @ normal)
    major /= np.linalg.norm(major)
    minor = np.cross(normal, major)
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    a, b = leaf.semi_axes
    outline: FloatArray = (
        np.asarray(leaf.center)[None, :]
        + np.outer(a * np.cos(t), major)
        + np.outer(b * np.sin(t), minor)
    )
    return outline


def _thin(indices: Sequence[int], max_labels: int) -> set[int]:
    """At most ``max_labels`` of ``indices``: the first, the last, evenly spaced between."""
    if len(indices) <= max_labels:
        return set(indices)
    picks = np.linspace(0, len(indices) - 1, max(max_labels, 2)).round().astype(int)
    return {indices[i] for i in picks}


def _box(points: FloatArray, margin_m: float) -> tuple[FloatArray, float]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    middle = (lo + hi) / 2.0
    half = float((hi - lo).max()) / 2.0 + margin_m
    return middle, half


def _limits(ax: Any, middle: FloatArray, half: float) -> None:
    ax.set_xlim(middle[0] - half, middle[0] + half)
    ax.set_ylim(middle[1] - half, middle[1] + half)
    ax.set_zlim(middle[2] - half, middle[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")


def _occluders(ax: Any, scene: Any, middle: FloatArray, half: float) -> int:
    """Draw the leaves and branches near the box; return how many were drawn."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    drawn = 0
    lo, hi = middle - half, middle + half
    for leaf in scene.leaves:
        if not np.all((np.asarray(leaf.center) >= lo) & (np.asarray(leaf.center) <= hi)):
            continue
        poly = _leaf_polygon(leaf)
        color = np.asarray(leaf.color, dtype=np.float64) / 255.0
        ax.add_collection3d(
            Poly3DCollection([poly], facecolor=(*color, 0.45), edgecolor=(*color, 0.9), lw=0.4)
        )
        drawn += 1
    for branch in scene.branches:
        clipped = _clip_segment(np.asarray(branch.start), np.asarray(branch.end), lo, hi)
        if clipped is None:
            continue
        start, end = clipped
        color = np.asarray(branch.color, dtype=np.float64) / 255.0
        # a tube of the branch's radius, drawn as a surface around the segment
        axis = end - start
        length = float(np.linalg.norm(axis))
        w = axis / length
        helper = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(w, helper)
        u /= np.linalg.norm(u)
        v = np.cross(w, u)
        theta, s = np.meshgrid(np.linspace(0, 2 * np.pi, 12), np.linspace(0.0, length, 8))
        ring = branch.radius * (np.cos(theta)[..., None] * u + np.sin(theta)[..., None] * v)
        tube = start + s[..., None] * w + ring
        ax.plot_surface(tube[..., 0], tube[..., 1], tube[..., 2], color=(*color, 0.7), linewidth=0)
        drawn += 1
    return drawn


def _clip_segment(
    start: FloatArray, end: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """The part of the segment inside the box ``[lo, hi]`` (``None`` if it misses the box)."""
    d = end - start
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if not lo[k] <= start[k] <= hi[k]:
                return None
            continue
        a, b = (lo[k] - start[k]) / d[k], (hi[k] - start[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    if t1 - t0 < 1e-9:
        return None
    return start + t0 * d, start + t1 * d


def plot_scene(
    path: str | os.PathLike[str],
    result: Any,
    *,
    margin_m: float = 0.04,
    max_labels: int = 10,
) -> Any:
    """Save the episode's two-panel 3-D figure (see the module docstring).

    Parameters
    ----------
    path : path-like
        Output PNG.
    result : EpisodeResult
        The episode.
    margin_m : float
        Margin around the apples in the zoomed panel (m).
    max_labels : int
        View numbers drawn at most in the camera panel.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (already saved).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)

    scene = result.scene
    fig = Figure(figsize=(15, 7.5), dpi=100)
    FigureCanvasAgg(fig)
    truth = [(np.asarray(a.center, dtype=np.float64), float(a.radius)) for a in scene.apples]
    fits = [(np.asarray(a.center, dtype=np.float64), radius_m(a)) for a in result.apples]
    extent = [c + r * d for c, r in truth + fits for d in np.vstack([np.eye(3), -np.eye(3)])]
    if not extent and len(result.points):
        extent = list(result.points)
    box = np.array(extent).reshape(-1, 3) if extent else np.zeros((1, 3))
    middle, half = _box(box, margin_m)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    pts = np.asarray(result.points).reshape(-1, 3)
    if len(pts):
        colors = label_colors(result.labels).astype(np.float64) / 255.0
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=1.0, c=colors, depthshade=False)
    for i, (center, radius) in enumerate(fits):
        color = np.array(APPLE_COLORS[i % len(APPLE_COLORS)]) / 255.0
        ax.plot_surface(*_sphere(center, radius), color=(*color, 0.28), linewidth=0, shade=False)
        ax.text(center[0], center[1], center[2] + radius + 0.01, f"{i}", fontsize=8, color=color)
    for center, radius in truth:
        ax.plot_wireframe(*_sphere(center, radius, 14), color="k", lw=0.5, ls="--")
    n_occluders = _occluders(ax, scene, middle, half)
    _limits(ax, middle, half)
    ax.set_title(
        f"apples: fitted (translucent, numbered) over the truth (dashed black)"
        f"{f'; {n_occluders} leaves/branches nearby' if n_occluders else ''}",
        fontsize=10,
    )
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    for center, radius in truth:
        ax2.plot_wireframe(*_sphere(center, radius, 10), color="0.3", lw=0.3)
    reached = [v.index for v in result.views if v.reached]
    labelled = _thin(reached, max_labels)
    positions = [np.asarray(v.camera_position) for v in result.views]
    for view in result.views:
        p = view.camera_position
        if not view.reached:
            ax2.scatter([p[0]], [p[1]], [p[2]], marker="x", color="0.6", s=18)
            continue
        axis = 0.08 * np.asarray(view.camera_world_from_camera)[:, 2]
        ax2.quiver(p[0], p[1], p[2], *axis, color="tab:blue", lw=1.0)
        if view.index in labelled:
            ax2.text(p[0], p[1], p[2], str(view.index), fontsize=8)
    every = np.vstack([box, *positions]) if positions else box
    middle2, half2 = _box(every, 0.05)
    _occluders(ax2, scene, middle2, half2)
    _limits(ax2, middle2, half2)
    ax2.set_title(
        f"cameras: {len(reached)} scans, {len(result.views) - len(reached)} unreachable (x); "
        f"numbers on {len(labelled)} of them",
        fontsize=10,
    )
    fig.suptitle(
        f"{scene.name} / {result.planner}: {len(result.apples)} apples fitted, "
        f"{result.n_moves} moves",
        fontsize=12,
        y=0.985,
    )
    fig.subplots_adjust(left=0.02, right=0.96, bottom=0.04, top=0.88, wspace=0.08)
    fig.savefig(os.fspath(path))
    return fig


def view_caption(view: Any) -> str:
    """``view 3 - apple 2, bin 14 - +153 voxels (2379 points)`` for a :class:`ViewRecord`."""
    target = "start view" if view.kind == "start" else "no target"
    if view.apple is not None:
        target = f"apple {view.apple}, bin {view.bin}"
    return (
        f"view {view.index} - {target} - {view.n_points_added:+d} voxels "
        f"({view.n_raw_points} points)"
    )


def save_view_images(directory: str | os.PathLike[str], result: Any) -> list[Path]:
    """Save every reached view's RGB as ``view_NNN.png`` with its caption above the image.

    Returns
    -------
    list of pathlib.Path
        The files written, in view order.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for view, rgb in zip(result.reached_views, result.images, strict=False):
        h, w = rgb.shape[:2]
        dpi = 100
        fig = Figure(figsize=(w / dpi, h / dpi + 0.3), dpi=dpi)
        FigureCanvasAgg(fig)
        ax = fig.add_axes((0.0, 0.0, 1.0, h / (h + 30.0)))
        ax.imshow(rgb, interpolation="nearest")
        ax.set_axis_off()
        caption = view_caption(view)
        # about 0.83 px per point per character at 100 dpi: fit the caption to the width
        size = min(10.0, 1.15 * w / max(len(caption), 1))
        fig.text(0.01, 1.0 - 15.0 / (h + 30.0), caption, fontsize=size, va="center")
        path = out / f"view_{view.index:03d}.png"
        fig.savefig(path, dpi=dpi)
        paths.append(path)
    return paths
