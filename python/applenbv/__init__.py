"""applenbv: next-best-view planning for finding and sizing apples with an arm-mounted RGB-D camera.

The geometry (occupancy map, RANSAC sphere fitting, hemisphere-octant bins, view selection) is a
Rust core, `applenbv._core`; the simulated world, the episode loop and the command line are Python.
"""

from applenbv._core import (
    FRONT_BINS,
    NbvError,
    NbvPlanner,
    ScanStats,
    Sphere,
    View,
    VoxelMap,
    __version__,
    bin_counts,
    bin_direction,
    bin_indices,
    fit_spheres,
    look_at,
    sphere_labels,
    view_for_bin,
)

__all__ = [
    "FRONT_BINS",
    "NbvError",
    "NbvPlanner",
    "ScanStats",
    "Sphere",
    "View",
    "VoxelMap",
    "__version__",
    "bin_counts",
    "bin_direction",
    "bin_indices",
    "fit_spheres",
    "look_at",
    "sphere_labels",
    "view_for_bin",
]
