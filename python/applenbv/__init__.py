"""applenbv: next-best-view planning for finding and sizing apples with an arm-mounted RGB-D camera.

The geometry (occupancy map, RANSAC sphere fitting, hemisphere-octant bins, view selection) is a
Rust core, `applenbv._core`; the simulated world, the episode loop and the command line are Python.
"""

from applenbv._core import NbvError, ScanStats, VoxelMap, __version__

__all__ = [
    "NbvError",
    "ScanStats",
    "VoxelMap",
    "__version__",
]
