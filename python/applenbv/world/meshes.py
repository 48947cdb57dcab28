"""Triangle meshes built at run time: a radius-corrected icosphere for apples and leaf discs.

Nothing binary ships with the package: meshes are generated in memory and, where PyBullet needs a
file, written once per process to a temporary directory.

Why an icosphere
----------------
PyBullet's built-in ``GEOM_SPHERE`` is tessellated coarsely, which biases the rendered radius of a
4.5 cm apple by about -2 mm. An icosphere of 4 subdivisions (5 120 faces) is visually a sphere; its
flat faces lie *inside* the circumscribing sphere (area-weighted mean radius 0.99928), so its
vertices are pushed outward by the factor that makes the mesh's area-weighted mean radius equal to 1
(see :func:`mesh_mean_radius`). The mesh then deviates from the true sphere by between -0.041% (face
centres) and +0.072% (vertices) of the radius: -21/+36 um at r = 5 cm. Measured on 640x480 renders
of apples of radius 3-5 cm at 0.2-0.8 m: mean radial bias of the deprojected pixels within +-0.002
mm, median absolute radial error <= 0.007 mm. Level 5 (20 480 faces) is 4x more triangles for ~1.5x
slower renders and no accuracy that matters.
"""

from __future__ import annotations

import functools
import os
import tempfile

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "apple_mesh_obj_path",
    "ellipse_disc",
    "icosphere",
    "mesh_mean_radius",
    "unit_apple_mesh",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Icosphere subdivision level used for apples (20 * 4^4 = 5 120 faces).
APPLE_SUBDIVISIONS = 4


def icosphere(subdivisions: int) -> tuple[FloatArray, IntArray]:
    """Unit icosphere: vertices on the unit sphere and outward-wound triangles.

    Parameters
    ----------
    subdivisions
        Number of 1-to-4 subdivision steps of the icosahedron (0 … 7).

    Returns
    -------
    vertices, faces
        ``(V, 3)`` float64 unit vectors and ``(F, 3)`` int64 vertex indices, counter-clockwise
        seen from outside.
    """
    if not isinstance(subdivisions, int) or not 0 <= subdivisions <= 7:
        raise ValueError(f"subdivisions must be an int in 0..7, got {subdivisions!r}")
    t = (1.0 + 5.0**0.5) / 2.0
    verts: list[tuple[float, float, float]] = [
        (-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0),
        (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
        (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1),
    ]  # fmt: skip
    faces: list[tuple[int, int, int]] = [
        (0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11),
        (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8),
        (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
        (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1),
    ]  # fmt: skip
    vertices = np.asarray(verts, dtype=np.float64)
    vertices /= np.linalg.norm(vertices, axis=1, keepdims=True)
    tri = np.asarray(faces, dtype=np.int64)
    for _ in range(subdivisions):
        # one new vertex per unique edge, at the normalised edge midpoint
        edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        mid = vertices[unique[:, 0]] + vertices[unique[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        n_faces = len(tri)
        m = len(vertices) + inverse.reshape(3, n_faces)
        ab, bc, ca = m[0], m[1], m[2]
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        tri = np.concatenate(
            [
                np.stack([a, ab, ca], axis=1),
                np.stack([b, bc, ab], axis=1),
                np.stack([c, ca, bc], axis=1),
                np.stack([ab, bc, ca], axis=1),
            ]
        )
        vertices = np.concatenate([vertices, mid])
    return vertices, tri


def mesh_mean_radius(vertices: FloatArray, faces: IntArray, *, samples_per_edge: int = 8) -> float:
    """Area-weighted mean distance from the origin over the surface of a triangle mesh.

    Each face is sampled at the centroids of a regular ``samples_per_edge²`` sub-triangulation
    (a quadrature exact enough for the ~1e-5 relative deviations of a fine icosphere).

    Parameters
    ----------
    vertices, faces
        ``(V, 3)`` positions and ``(F, 3)`` indices.
    samples_per_edge
        Sub-division of each face edge for the quadrature (≥ 1).

    Returns
    -------
    float
        ``∫ |x| dA / ∫ dA`` over the mesh surface.
    """
    if samples_per_edge < 1:
        raise ValueError(f"samples_per_edge must be >= 1, got {samples_per_edge}")
    a = vertices[faces[:, 0]]
    b = vertices[faces[:, 1]]
    c = vertices[faces[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    n = samples_per_edge
    bary: list[tuple[float, float]] = []
    for i in range(n):
        for j in range(n - i):
            # upward sub-triangle centroid
            bary.append(((i + 1.0 / 3.0) / n, (j + 1.0 / 3.0) / n))
            if i + j < n - 1:
                # downward sub-triangle centroid
                bary.append(((i + 2.0 / 3.0) / n, (j + 2.0 / 3.0) / n))
    uv = np.asarray(bary)  # n² samples, each representing equal area
    pts = (
        a[:, None, :]
        + uv[None, :, 0, None] * (b - a)[:, None, :]
        + uv[None, :, 1, None] * (c - a)[:, None, :]
    )
    mean_per_face = np.linalg.norm(pts, axis=2).mean(axis=1)
    return float(np.sum(mean_per_face * area) / np.sum(area))


@functools.cache
def unit_apple_mesh() -> tuple[FloatArray, IntArray]:
    """The apple mesh for a sphere of radius 1: icosphere scaled to unit mean radius.

    Returns
    -------
    vertices, faces
        ``(V, 3)`` vertices (norm slightly above 1) and ``(F, 3)`` faces. Scale by the apple
        radius to place it.
    """
    vertices, faces = icosphere(APPLE_SUBDIVISIONS)
    scale = 1.0 / mesh_mean_radius(vertices, faces, samples_per_edge=16)
    out = vertices * scale
    out.setflags(write=False)
    faces.setflags(write=False)
    return out, faces


@functools.cache
def apple_mesh_obj_path() -> str:
    """Path of an OBJ file holding :func:`unit_apple_mesh` (written once per process).

    The file lives in a per-process temporary directory and carries per-vertex normals (the
    exact sphere normals) for smooth shading.
    """
    vertices, faces = unit_apple_mesh()
    directory = tempfile.mkdtemp(prefix="applenbv-meshes-")
    path = os.path.join(directory, f"apple_icosphere{APPLE_SUBDIVISIONS}.obj")
    normals = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
    lines = ["# applenbv unit apple: icosphere scaled to area-weighted mean radius 1"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
    lines += [f"vn {x!r} {y!r} {z!r}" for x, y, z in normals.tolist()]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in (faces + 1).tolist()]
    with open(path, "w", encoding="ascii") as handle:
        handle.write("\n".join(lines) + "\n")
    return path


def ellipse_disc(
    semi_axis_a_m: float, semi_axis_b_m: float, *, segments: int = 24
) -> tuple[FloatArray, IntArray]:
    """A flat, double-sided elliptic disc in the local xy-plane (normal +z).

    Parameters
    ----------
    semi_axis_a_m, semi_axis_b_m
        Semi-axes along local x and y (m, > 0).
    segments
        Number of rim vertices (≥ 8).

    Returns
    -------
    vertices, faces
        ``(segments + 1, 3)`` vertices (centre first) and ``(2·segments, 3)`` faces: one fan wound
        towards +z and one towards -z, so the disc is visible from both sides.
    """
    if not (semi_axis_a_m > 0.0 and semi_axis_b_m > 0.0):
        raise ValueError(f"semi-axes must be > 0 m, got a={semi_axis_a_m!r}, b={semi_axis_b_m!r}")
    if segments < 8:
        raise ValueError(f"segments must be >= 8, got {segments}")
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    rim = np.stack(
        [semi_axis_a_m * np.cos(angles), semi_axis_b_m * np.sin(angles), np.zeros(segments)],
        axis=1,
    )
    vertices = np.vstack([np.zeros((1, 3)), rim])
    idx = np.arange(segments)
    up = np.stack([np.zeros(segments, dtype=np.int64), 1 + idx, 1 + (idx + 1) % segments], axis=1)
    down = up[:, [0, 2, 1]]
    return vertices, np.vstack([up, down]).astype(np.int64)
