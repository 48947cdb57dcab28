"""Stub of the Rust extension `applenbv._core` (hand-written; checked by mypy.stubtest)."""

import os
from collections.abc import Iterable, Sequence
from typing import Any, ClassVar, Literal, final, overload

import numpy as np
import numpy.typing as npt
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ARM_FRAME_NAMES",
    "DEFAULT_MIN_Z_M",
    "DEFAULT_REACH_M",
    "FRONT_BINS",
    "LABEL_APPLE",
    "LABEL_OTHER",
    "MAX_CANOPY_REJECTIONS",
    "N_CLASSES",
    "STANDOFF_RANGE_M",
    "STRATEGIES",
    "UR5E_SHOULDER_HEIGHT_M",
    "WRIST_OFFSETS_M",
    "ArmCollisionChecker",
    "ArmModel",
    "Candidates",
    "CollisionWorld",
    "NbvError",
    "NbvPlanner",
    "ScanStats",
    "Sphere",
    "Spheroid",
    "SweptVoxels",
    "View",
    "VoxelMap",
    "__version__",
    "bin_counts",
    "bin_direction",
    "bin_indices",
    "fit_spheres",
    "interpolate_path",
    "look_at",
    "sphere_labels",
    "view_for_bin",
]

__version__: str

class NbvError(ValueError):
    """Raised for invalid arguments, exceeded limits and malformed files; a ValueError."""

FRONT_BINS: tuple[int, ...]
"""Bins whose sector centre is within 90° of the direction toward the robot base:
(0, 1, 6, 7, 8, 9, 14, 15)."""

UR5E_SHOULDER_HEIGHT_M: float
"""Height of the UR5e shoulder joint above the robot base (DH d1), 0.1625 m."""

DEFAULT_REACH_M: float
"""Default largest camera distance from the shoulder, 0.8 m (the UR5e's 0.85 m less a margin)."""

DEFAULT_MIN_Z_M: float
"""Default lowest camera height, 0.2 m."""

MAX_CANOPY_REJECTIONS: int
"""Views in the unseen canopy one `NbvPlanner.next_view` skips at most (with
`canopy_margin_m`) before it returns the next one unchecked, 64."""

WRIST_OFFSETS_M: tuple[float, float]
"""Distances behind the camera, on its optical axis, of the points the canopy test of a view
checks besides the camera (about the UR5e's wrist 3 and wrist 2), (0.06, 0.12) m."""

STANDOFF_RANGE_M: tuple[float, float]
"""Accepted `standoff_m` values (inclusive), (0.01, 10.0) m."""

STRATEGIES: tuple[str, ...]
"""The `NbvPlanner` strategies: ("bins", "random", "gain")."""

def bin_indices(
    points: npt.ArrayLike, center: npt.ArrayLike, toward_in_world: npt.ArrayLike
) -> npt.NDArray[np.int64]:
    """The bin (0..15) of every point around the apple at `center`.

    With d = p - center and u the horizontal unit vector from `center` toward `toward_in_world`
    (the robot base), the azimuth phi of d's horizontal part is measured counter-clockwise about
    world +z from u, in [0, 2 pi); sector s = floor(phi / 45 deg) in 0..7; bin = s when d.z >= 0,
    s + 8 when d.z < 0. A point with no horizontal offset has phi = 0 (sector 0).

    Parameters
    ----------
    points : (N, 3) array_like
        Points in the world frame, metres.
    center : (3,) array_like
        The apple centre.
    toward_in_world : (3,) array_like
        The robot base; must not lie directly above or below `center`.

    Returns
    -------
    (N,) int64 array

    Raises
    ------
    NbvError
        Non-finite coordinates, or `toward_in_world` directly above/below `center`.
    """

def bin_counts(
    points: npt.ArrayLike, center: npt.ArrayLike, toward_in_world: npt.ArrayLike
) -> npt.NDArray[np.int64]:
    """The number of points in each of the 16 bins, a (16,) int64 array (see `bin_indices`)."""

def bin_direction(
    bin: int, center: npt.ArrayLike, toward_in_world: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """The centre direction of `bin` as a world unit vector (3,).

    Azimuth (s + 0.5) * 45 deg from u (s = bin % 8), elevation +45 deg for bins 0..7 and
    -45 deg for bins 8..15.

    Raises
    ------
    TypeError
        `bin` is not an int (a bool is not accepted).
    NbvError
        `bin` outside 0..15 (any size of int is named with its value).
    """

def look_at(position: npt.ArrayLike, target: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The (3, 3) `world_from_camera` rotation of a camera at `position` looking at `target`.

    Camera frame (OpenCV optical): +z forward (the optical axis), +x right in the image, +y down.
    Roll rule: x_cam = normalize(z_cam x world_up), so the image x axis is horizontal; when
    |z_cam . world_up| > 1 - 1e-9 (looking straight up or down) x_cam = normalize(z_cam x world_x).
    y_cam = z_cam x x_cam. The result is a proper rotation (det +1).

    Raises
    ------
    NbvError
        Coordinates that are not finite or beyond +-1e6 m (named `position` or `target`), or
        `target` closer than 1e-9 m to `position`.
    """

def view_for_bin(
    center: npt.ArrayLike,
    bin: int,
    *,
    toward_in_world: npt.ArrayLike,
    shoulder_in_world: npt.ArrayLike,
    standoff_m: float | None = None,
    reach_m: float = 0.8,
    min_z_m: float = 0.2,
) -> View:
    """The view of `bin` of the apple at `center`, within the arm's reach.

    The desired position is center + d * v (v = `bin_direction`, d = `standoff_m`, or when None
    the distance from `center` to `toward_in_world`, the seed's rule). If it violates
    z >= `min_z_m` or |position - shoulder_in_world| <= `reach_m`, the camera moves to the
    farthest point along the ray center + t * v, t in (0, d], that satisfies both; if the ray
    misses the feasible set, to the feasible point closest to the desired one. Both limits
    always hold on the result, and `View.clamped` says whether it moved. The camera looks at
    `center`; `View.apple` is -1 and `View.kind` is "bin".

    Raises
    ------
    NbvError
        Bad `bin`; coordinates that are not finite or beyond +-1e6 m; `standoff_m` outside
        `STANDOFF_RANGE_M` (0.01 to 10 m); `reach_m` not in (0, 100]; or shoulder z + `reach_m`
        < `min_z_m` (no reachable position).
    """

@final
class View:
    """A camera pose: where it is, what it looks at and what it was made for (immutable)."""

    @property
    def position(self) -> npt.NDArray[np.float64]:
        """Camera position (3,), world frame, metres."""
    @property
    def target(self) -> npt.NDArray[np.float64]:
        """The point looked at (3,): the apple centre (bin), the cluster centre (roi), the
        frontier voxel (frontier)."""
    @property
    def world_from_camera(self) -> npt.NDArray[np.float64]:
        """Camera orientation (3, 3): columns are the camera's x (right), y (down), z (forward)."""
    @property
    def quaternion_xyzw(self) -> npt.NDArray[np.float64]:
        """Camera orientation as a unit quaternion (4,) in (x, y, z, w) order."""
    @property
    def apple(self) -> int:
        """The planner's apple id of a bin view made by a planner, or -1."""
    @property
    def bin(self) -> int:
        """The bin (0..15) of a bin view, or -1."""
    @property
    def clamped(self) -> bool:
        """Whether a reachability clamp moved the position."""
    @property
    def kind(self) -> str:
        """ "bin", "roi" (sampled around a cluster of apples) or "frontier" (exploration)."""
    @property
    def score(self) -> float | None:
        """What the strategy ranked the view by: the bin's point count ("bins", smallest
        wins), the probability of the draw ("random"), the gain ("gain"); None for a view made
        by `view_for_bin`."""
    @property
    def gain(self) -> float | None:
        """Expected information under the gain model ("gain" only), else None."""

@final
class Candidates:
    """The candidates of one `NbvPlanner.next_view` call with their scores, in candidate order."""

    @property
    def positions(self) -> npt.NDArray[np.float64]:
        """Camera positions (C, 3), metres."""
    @property
    def targets(self) -> npt.NDArray[np.float64]:
        """The points looked at (C, 3), metres."""
    @property
    def scores(self) -> npt.NDArray[np.float64]:
        """Scores (C,), NaN where a view has none."""
    @property
    def gains(self) -> npt.NDArray[np.float64]:
        """Gains (C,), NaN where not computed (strategies other than "gain")."""
    @property
    def kinds(self) -> list[str]:
        """ "bin", "roi" or "frontier", one per candidate."""
    @property
    def apples(self) -> npt.NDArray[np.int64]:
        """Apple ids (C,) of bin views, -1 for the others."""
    @property
    def bins(self) -> npt.NDArray[np.int64]:
        """Bins (C,) of bin views, -1 for the others."""
    @property
    def views(self) -> list[View]:
        """The candidates as `View` objects."""
    def __len__(self) -> int: ...

@final
class NbvPlanner:
    """Next-best-view planner: apple identities, visited views and candidate views across calls,
    scored by a strategy.

    Identity (every strategy): each sphere of a call is matched to a known apple when their
    centres are closer than the known apple's radius, greedily by centre distance over all
    pairs (ties by sphere index, then apple id), each used once; unmatched spheres become new
    apples. Each matched apple's inlier points are counted per bin (`bin_indices`).

    Strategies:

    - "bins" (the seed's rule): the least-filled front-facing bin (`FRONT_BINS`) not yet
      visited, over all known apples (ties by count, apple id, bin), skipping full bins (below)
      and views whose line of sight to the bin's surface point passes through another apple
      fitted in this call (skipped for this call only, see `last_blocked`). The map is not read
      (only its voxel size, with `min_bin_fill`).
    - "random" (the seed's random-view): a uniformly random eligible bin (unvisited front bin
      that is not full) of the apples fitted in this call, drawn with a ChaCha8 generator
      seeded by `seed`. The map is not read (only its voxel size, with `min_bin_fill`).

    A bin is full with `min_points_per_bin` points (the seed's rule), or, with `min_bin_fill`
    = f, with max(1, ceil(f * 1.5 * (pi r^2 / 4) / s^2)) points: that fraction of the voxel
    means a fully observed bin holds, for the apple's radius r and the map's voxel size s (a
    bin is 1/16 of the sphere; a surface crosses 1.5 voxels per s^2 on average). With 1 cm
    voxels a bin of a 4.5 cm apple holds about 24 means, so the seed's 100 never fills.
    - "gain": every unvisited front-bin view of the fitted apples, views sampled on spheres of
      `roi_radius_range_m` around clusters of apples looking at them, and views of the map's
      frontier (free next to unknown) inside the workspace box are scored by casting
      `rays` through the map: occupied voxels (any class) block a ray, unknown voxels keep
      `unknown_transmission` of its visibility each, and a ray gains visibility x weight for
      every cell it enters: `surface_weight` for predicted unobserved apple surface (the
      boundary of a fitted sphere where nothing was observed; it ends the ray),
      `roi_weight` for unknown cells within `roi_margin_m` of a fitted apple, and
      `exploration_weight` for unknown cells of the workspace box (summed over every
      `exploration_ray_stride`-th ray and scaled up). The largest gain wins; None when it is
      below `min_gain`. See the crate docs of `nbv_core::planner` for the exact rules.

    The returned view is marked visited (its bin and its camera position). Calls are
    deterministic for a seed and call sequence, whatever the number of threads. A failed call
    changes nothing.

    Thread model: the planner holds a lock; one object may be shared between Python threads
    and its calls are serialised. Every method releases the GIL while it waits for the lock.

    Parameters
    ----------
    strategy : str
        "bins" (default), "random" or "gain".
    toward_in_world : (3,) array_like, optional
        The robot base, azimuth 0 of the bins; None means (0, 0, 0).
    shoulder_in_world : (3,) array_like, optional
        Centre of the reach ball; None means (0, 0, 0.1625) (UR5e shoulder over a base at 0).
    reach_m : float
        Camera positions are at most this far from the shoulder (default 0.8 m).
    min_z_m : float
        Camera positions are at least this high (default 0.2 m).
    standoff_m : float or None
        Camera distance from the apple centre for bin views, in `STANDOFF_RANGE_M`; None: the
        distance to `toward_in_world`.
    min_points_per_bin : int
        A bin with at least this many points counts as seen (default 100), unless
        `min_bin_fill` is given.
    seed : int
        Seed of every random choice (default 0).
    hfov_rad, image_aspect, far_m : float
        The camera of the gain model: horizontal field of view (default 62.4 deg), height /
        width (0.75), range of the rays (1.0 m).
    rays : (int, int)
        Rays across and down the image (default (32, 24)).
    workspace_min_m, workspace_max_m : (3,) array_like, optional
        The workspace box (world frame, metres); None: the reachable workspace in front of a
        robot facing +x (x from shoulder x + 0.2 to shoulder x + reach + 0.4, y within shoulder
        y +- reach, z from min_z_m to shoulder z + reach).
    unknown_transmission : float
        Visibility kept per unknown cell, in [0, 1] (default 0.98).
    min_visibility : float
        A ray stops once its visibility is at or below this (default 0.01).
    roi_margin_m : float
        Unknown cells within this of a fitted sphere's surface are the region of interest
        (default 0.02 m).
    surface_weight, roi_weight, exploration_weight : float
        Weights of predicted surface, region-of-interest and workspace unknown cells
        (defaults 1.0, 0.5, 0.001).
    min_gain : float
        "gain" returns None when no candidate reaches this (default 2.0).
    roi_views_per_apple : int
        Region-of-interest views sampled per fitted apple of a cluster (default 0: the
        default candidates are the bin views alone; 32 turns the family on as the selection
        benchmark has it).
    roi_radius_range_m : (float, float)
        Distances of those views from their cluster centre (default (0.25, 0.5) m).
    cluster_distance_m : float
        Apples whose centres are closer than this form one cluster (default 0.1 m).
    frontier_views : int
        Frontier views per call (default 0; the selection benchmark uses 24).
    frontier_standoff_m : float
        Camera distance from a frontier voxel before the reach clamps (default 0.3 m).
    clearance_m : float
        Least distance of a candidate camera from a fitted sphere's surface (default 0.03 m).
    visited_distance_m : float
        "gain" drops candidates closer than this to a visited camera position (default 0.03 m).
    max_grid_cells : int
        Most cells of the gain grid (default 2**27).
    exploration_ray_stride : int
        The exploration term uses every n-th ray across and down (default 4; 1 = every ray).
    min_bin_fill : float or None
        A bin counts as seen once it holds this fraction, in (0, 1], of a fully observed bin's
        voxel means (above), instead of `min_points_per_bin` points; `next_view` then needs the
        map (default None).
    canopy_margin_m : float or None
        When set (m, >= 0), `next_view` does not return a view whose camera, or a point
        `WRIST_OFFSETS_M` behind it on its optical axis, lies in the map's unseen canopy (a
        never-observed cell within this margin of an occupied voxel,
        `VoxelMap.unknown_near_occupied_at`): it marks the view visited and takes the
        strategy's next choice ("bins": the next candidate in order; "random": a new draw from
        the rest; "gain": the next largest gain), at most `MAX_CANOPY_REJECTIONS` times per
        call (`last_canopy_rejections`); when every choice is refused it returns None. Without
        a map nothing is refused (default None).

    Raises
    ------
    NbvError
        A setting out of range, named by its keyword (e.g. a workspace box with min > max on an
        axis names `workspace_min_m`).
    TypeError
        A setting of the wrong type.
    """

    def __new__(
        cls,
        strategy: str = "bins",
        *,
        toward_in_world: npt.ArrayLike | None = None,
        shoulder_in_world: npt.ArrayLike | None = None,
        reach_m: float = 0.8,
        min_z_m: float = 0.2,
        standoff_m: float | None = None,
        min_points_per_bin: int = 100,
        seed: int = 0,
        hfov_rad: float = 1.0890854532444306,
        image_aspect: float = 0.75,
        far_m: float = 1.0,
        rays: tuple[int, int] = (32, 24),
        workspace_min_m: npt.ArrayLike | None = None,
        workspace_max_m: npt.ArrayLike | None = None,
        unknown_transmission: float = 0.98,
        min_visibility: float = 0.01,
        roi_margin_m: float = 0.02,
        surface_weight: float = 1.0,
        roi_weight: float = 0.5,
        exploration_weight: float = 0.001,
        min_gain: float = 2.0,
        roi_views_per_apple: int = 0,
        roi_radius_range_m: tuple[float, float] = (0.25, 0.5),
        cluster_distance_m: float = 0.1,
        frontier_views: int = 0,
        frontier_standoff_m: float = 0.3,
        clearance_m: float = 0.03,
        visited_distance_m: float = 0.03,
        max_grid_cells: int = 134217728,
        exploration_ray_stride: int = 4,
        min_bin_fill: float | None = None,
        canopy_margin_m: float | None = None,
    ) -> NbvPlanner: ...
    def next_view(
        self, voxel_map: VoxelMap | None, points: npt.ArrayLike, spheres: Sequence[Any]
    ) -> View | None:
        """The next view, or None when the strategy has nothing left.

        Parameters
        ----------
        voxel_map : VoxelMap or None
            The occupancy map, read in place (not copied, the GIL is released). Required by
            "gain" and by `min_bin_fill` (its voxel size); "bins" and "random" do not read it
            otherwise (None is fine).
        points : (N, 3) array_like
            The cloud the spheres were fitted to.
        spheres : sequence
            Objects with `.center` (3,), `.radius` (> 0) and `.inlier_indices` (rows of
            `points`), such as `applenbv.Sphere`.

        Returns
        -------
        View or None
            "bins"/"random": None when no eligible bin is left (or, "bins", every remaining one
            was blocked this call). "gain": None when no candidate reaches `min_gain`.

        Raises
        ------
        NbvError
            Non-finite points or centres, radius not > 0, inlier index out of range (the message
            names `spheres[i]...` with the index i), `voxel_map` None with "gain", or a gain
            grid beyond `max_grid_cells`. A failed call changes nothing.
        TypeError
            A sphere without the three attributes, or `voxel_map` not a VoxelMap.
        RuntimeError
            `voxel_map` is being written by another thread at that moment.
        """
    def gains_of(
        self,
        voxel_map: VoxelMap,
        spheres: Sequence[Any],
        positions: npt.ArrayLike,
        targets: npt.ArrayLike,
    ) -> npt.NDArray[np.float64]:
        """The gain (C,) of cameras at `positions` (C, 3) looking at `targets` (C, 3) on the map,
        with `spheres` as the fitted apples (their `inlier_indices` are not read); the
        planner's apples and visited views are not read or changed (the scan poses of
        `add_scan_pose` are read: cells seen empty from them count as free)."""
    def add_scan_pose(self, position: npt.ArrayLike, world_from_camera: npt.ArrayLike) -> None:
        """Records that the map holds a scan from a camera at `position` (3,) with orientation
        `world_from_camera` (3, 3); the "gain" strategy then treats the never-observed cells
        that scan's rays crossed without a return as empty. A pose equal to the last one
        recorded is not recorded again."""
    @property
    def n_scan_poses(self) -> int:
        """Number of poses recorded with `add_scan_pose`."""
    @overload
    def mark_visited(self, apple: View, bin: None = None) -> None: ...
    @overload
    def mark_visited(self, apple: int, bin: int) -> None:
        """Marks a view visited (e.g. because the robot could not reach it): `mark_visited(view)`
        records its camera position (and its bin, for a bin view); `mark_visited(apple, bin)`
        marks that bin of that apple."""
    @property
    def visited(self) -> list[tuple[int, int]]:
        """The visited (apple, bin) pairs, sorted."""
    @property
    def visited_positions(self) -> npt.NDArray[np.float64]:
        """Camera positions (V, 3) of every visited view, in visiting order."""
    @property
    def last_blocked(self) -> list[tuple[int, int]]:
        """(apple, bin) candidates the last `next_view` skipped for a blocked line of sight
        ("bins")."""
    @property
    def last_candidates(self) -> Candidates:
        """The candidates of the last `next_view` with their scores (for visualisation)."""
    @property
    def last_assignment(self) -> npt.NDArray[np.int64]:
        """The apple id of each sphere of the last `next_view` call."""
    @property
    def n_apples(self) -> int:
        """Number of known apples."""
    @property
    def apple_centers(self) -> npt.NDArray[np.float64]:
        """Latest centre of every known apple (A, 3), by id."""
    @property
    def apple_radii(self) -> npt.NDArray[np.float64]:
        """Latest radius of every known apple (A,), by id."""
    def bin_counts(self, apple: int) -> npt.NDArray[np.int64]:
        """Per-bin point counts (16,) of `apple` from the last call that saw it."""
    @property
    def last_selection_ms(self) -> float:
        """Wall time of the last `next_view` in milliseconds (measured in Rust)."""
    @property
    def last_canopy_rejections(self) -> list[View]:
        """The views the last `next_view` skipped in the unseen canopy, in the order met (each
        marked visited)."""
    @property
    def last_gain_stages_ms(self) -> dict[str, float] | None:
        """Where the last "gain" selection's time went ({"grid_ms", "score_ms"}), else None."""
    @property
    def min_points_per_bin(self) -> int:
        """A bin with at least this many points counts as seen (unless `min_bin_fill` is set)."""
    @property
    def min_bin_fill(self) -> float | None:
        """The fraction of a fully observed bin's voxel means at which a bin counts as seen."""
    @property
    def strategy(self) -> str:
        """ "bins", "random" or "gain"."""
    @property
    def settings(self) -> dict[str, Any]:
        """Every setting by its keyword (for records such as result.json)."""
    def reset(self) -> None:
        """Forgets every apple, count and visited view and re-seeds (the settings stay)."""

@final
class Sphere:
    """One sphere found by :func:`fit_spheres` (immutable)."""

    @property
    def center(self) -> npt.NDArray[np.float64]:
        """Centre, shape ``(3,)``, in the frame of the fitted points (metres)."""
    @property
    def radius(self) -> float:
        """Radius in metres."""
    @property
    def inlier_indices(self) -> npt.NDArray[np.int64]:
        """Sorted indices of the sphere's inliers into the fitted points, shape ``(M,)``."""
    @property
    def n_inliers(self) -> int:
        """Number of inliers (``len(inlier_indices)``)."""
    @property
    def rms_m(self) -> float:
        """Root-mean-square distance of the inliers to the surface, in metres."""
    @property
    def residual_scale_m(self) -> float:
        """Robust residual scale of the inliers (1.4826 MAD of ``|p - c| - r``), in metres."""
    @property
    def band_m(self) -> float:
        """Half-width of the inlier band in metres: ``inlier_threshold_m``, widened to 2.5
        robust scales (at most twice the threshold) for noisier points."""
    @property
    def covariance(self) -> npt.NDArray[np.float64]:
        """Covariance of ``(cx, cy, cz, r)``, shape ``(4, 4)``, in m².

        Huber's sandwich for the robust fit at the residual scale, plus the systematic part of
        the residuals (correlated over patches of ``r / 4``; grows on small caps), plus
        ``model_error_m²`` on the radius's variance (a uniform surface bias, which a sphere
        absorbs into its radius); see ``nbv_core::sphere_fit::size``.
        """
    @property
    def coverage(self) -> float:
        """Share of the sphere's area the inliers cover (0.5 for a half, 0.25 for a quarter)."""
    @property
    def model(self) -> Literal["sphere", "spheroid"]:
        """The model that gave :attr:`diameter_m` and :attr:`volume_m3`."""
    @property
    def diameter_m(self) -> float:
        """Equatorial diameter in metres as a caliper reads it (``2 r`` or ``2 a``)."""
    @property
    def diameter_ci95_m(self) -> tuple[float, float]:
        """95 % interval ``(low, high)`` of the caliper diameter, in metres: the model's
        uncertainty and the shape error (``shape_error_fraction`` of :func:`fit_spheres`)."""
    @property
    def volume_m3(self) -> float:
        """Volume in m³ (``4/3 pi r³`` or ``4/3 pi a² b``)."""
    @property
    def volume_ci95_m3(self) -> tuple[float, float]:
        """95 % interval ``(low, high)`` of the volume, in m³."""
    @property
    def spheroid(self) -> Spheroid | None:
        """The spheroid refined from the sphere when it gave the size (:attr:`model` is
        ``"spheroid"``), else ``None``."""

@final
class Spheroid:
    """An oblate (or prolate) spheroid refined from a fitted sphere (immutable)."""

    @property
    def center(self) -> npt.NDArray[np.float64]:
        """Centre, shape ``(3,)``, in the frame of the fitted points (metres)."""
    @property
    def axis(self) -> npt.NDArray[np.float64]:
        """Unit polar axis, shape ``(3,)`` (sign arbitrary)."""
    @property
    def equatorial_radius_m(self) -> float:
        """Equatorial radius ``a`` in metres."""
    @property
    def polar_radius_m(self) -> float:
        """Polar radius ``b`` in metres (``b < a``: oblate)."""
    @property
    def covariance(self) -> npt.NDArray[np.float64]:
        """Covariance of ``(cx, cy, cz, a, b)``, shape ``(5, 5)``, in m² (axis marginalised)."""

def fit_spheres(
    points: npt.ArrayLike,
    *,
    radius_range_m: tuple[float, float] | npt.ArrayLike | None = ...,
    inlier_threshold_m: float | None = ...,
    min_inliers: int | None = ...,
    max_spheres: int | None = None,
    model_error_m: float | None = ...,
    shape_error_fraction: float | None = ...,
    shape_model: Literal["auto", "sphere"] | None = ...,
    seed: int | None = ...,
) -> list[Sphere]:
    """Find every sphere in a point cloud (number unknown, with outliers) by sequential RANSAC.

    Each round draws minimal samples locally (a seed point and three neighbours within
    ``2 * r_max``), solves the exact 4-point sphere, scores inliers, and refines the best by a
    robust (Cauchy, MAD-scaled) Levenberg-Marquardt fit of the radial residuals ``|p - c| - r``
    with inlier re-selection; the radius gate applies to the refined sphere. A refined sphere is
    an apple when its inliers span a cap of at least 25 degrees, stand out from the shells either
    side of the band, are not better explained by a cylinder (a branch), and it does not
    interpenetrate a sphere with more inliers. Spheres that agree (centres within 0.35 r, radii
    within 0.25 r, plus three residual scales) are merged and refitted on the union, so an apple
    cut into pieces by a branch comes back as one; smaller pieces are kept as fragments until they
    can be merged. Fitting stops when nothing more is found or ``max_spheres`` were found.
    ``None`` for any keyword means its default.

    Parameters
    ----------
    points
        ``(N, 3)`` points in metres. Any numeric dtype. A row with a NaN or infinite coordinate
        is an error (``NbvError`` naming the row): drop such rows first.
    radius_range_m
        ``(r_min, r_max)`` accepted radii in metres, ``0 < r_min <= r_max``.
        Default ``(0.025, 0.06)``.
    inlier_threshold_m
        Half-width of the inlier band in metres, ``> 0``. Default ``0.0025`` (2.5 sigma of 1 mm
        depth noise; voxel means of a 1 cm map lie within ~0.3 mm of the surface; half the 5 mm
        gap between neighbouring apples). Each sphere's band widens to 2.5 times its robust
        residual scale, up to twice this, when its points are noisier.
    min_inliers
        Fewest inliers of an accepted sphere, ``>= 4``. Default ``30``, meant for 1 cm voxel
        means (a quarter of a 3 cm apple is ~28 voxels); scale it with the density for raw
        depth pixels (e.g. ~200 at 50-80 points per cm²).
    max_spheres
        Stop after this many spheres, ``>= 1``; ``None`` (default) for no limit.
    model_error_m
        Size of a uniform bias of the observed surface along its normals (voxel-mean and depth
        bias) in metres, ``>= 0``: the residuals cannot show it, so its square is added to the
        radius's variance in each estimate's covariance. Default ``0.0003``.
    shape_error_fraction
        Relative shape error of the caliper diameter, in ``[0, 1)``: the standard deviation of
        ``(caliper diameter - model diameter) / model diameter`` that no fit can show (a caliper
        reads the widest chord of a lopsided, conic fruit; the model an average radius). It
        widens the diameter interval, ``sigma_D² = (2 sigma_r)² + (k D)²``, not the volume's or
        the covariance. Default ``0.0225``: empirical, fitted on ``suite:orchard-wide`` (disjoint
        from ``suite:orchard``, where the calibration is reported); ``0`` for the model's own
        interval.
    shape_model
        ``"auto"`` (default): the size comes from an oblate spheroid refined from the sphere when
        the inliers cover at least 40 % of its surface and the flattening is significant, else
        from the sphere; ``"sphere"``: always the sphere.
    seed
        Seed of the random sampling, an int in ``0 .. 2**64``. Default ``0``. The same points and
        seed give identical results for any number of threads.

    Returns
    -------
    list[Sphere]
        In the order found; inlier sets are disjoint. Empty for empty input.

    Raises
    ------
    TypeError
        When an argument has the wrong type (non-numeric arrays, bools or floats for ints).
    ValueError
        When a shape or value is out of range (``NbvError`` for values checked by the core);
        the message names the argument.
    """

def sphere_labels(spheres: Iterable[Sphere], n_points: int) -> npt.NDArray[np.int64]:
    """Per-point labels of a fit: ``labels[i]`` is the index in ``spheres`` of the sphere with
    point ``i`` as an inlier, or ``-1`` for outliers (the first sphere wins if several list it).

    Raises
    ------
    TypeError
        When ``spheres`` holds something other than :class:`Sphere` or ``n_points`` is not an int.
    ValueError
        When ``n_points`` is negative or an inlier index is ``>= n_points``.
    """

LABEL_OTHER: int
"""Class id ``0``: everything that is not an apple, and every point of an unlabelled scan."""
LABEL_APPLE: int
"""Class id ``1``: apple points."""
N_CLASSES: int
"""Number of class ids a `VoxelMap` keeps hit counts for (``4``: ids ``0..3``).

Ids ``0`` (other) and ``1`` (apple) are assigned; ``2`` and ``3`` are free for a segmenter that
tells more apart (leaf, branch, ...). More classes fit by raising the core's ``N_CLASSES``:
each costs 4 bytes per voxel with endpoints; map files store their class count, and a build
reads files with as many classes or fewer.
"""

@final
class ScanStats:
    """What one `VoxelMap.insert_scan` did (immutable).

    Attributes
    ----------
    n_points : int
        Rows in the input, skipped ones included.
    n_skipped_nonfinite : int
        Rows skipped because a coordinate was NaN or infinite.
    n_truncated : int
        Rays cut at `max_range_m` (their endpoints got no hit).
    n_hit_voxels : int
        Distinct voxels that received a hit update.
    n_miss_voxels : int
        Distinct voxels that received a miss update (disjoint from the hit voxels).
    """

    @property
    def n_points(self) -> int: ...
    @property
    def n_skipped_nonfinite(self) -> int: ...
    @property
    def n_truncated(self) -> int: ...
    @property
    def n_hit_voxels(self) -> int: ...
    @property
    def n_miss_voxels(self) -> int: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __ne__(self, value: object, /) -> bool: ...

@final
class VoxelMap:
    """Probabilistic occupancy map on a sparse voxel grid, updated like OctoMap, with classes.

    A point ``p`` lies in the voxel with key ``floor(p / voxel_size_m)``; each observed voxel
    holds the log-odds of being occupied. `insert_scan` casts rays from the sensor origin (3-D
    DDA): voxels before an endpoint voxel get one miss, endpoint voxels one hit, each voxel at
    most one update per scan (a voxel both hit and passed gets the hit only),
    log-odds clamped to ``[logit(clamp_min), logit(clamp_max)]``. A voxel is occupied when its
    probability is above `occupancy_threshold`. Voxels with endpoints also keep the number and
    mean of the raw endpoints that fell in them, and their count per class (``labels``): the
    voxel's class is the class with the most hits (ties to the lower id), its class probability
    that count over the voxel's hits. Classes never change the occupancy.

    Threads: a map may be shared between Python threads. Calls that change it (`insert_scan`,
    `clear`) run one at a time behind a lock, readers wait for them and run side by side; no
    call is lost or fails because another thread is using the map. The GIL is released while
    the core works.

    Parameters
    ----------
    voxel_size_m : float, default 0.01
        Voxel edge length in metres, in [1e-4, 10] (0.1 mm to 10 m).
    prob_hit : float, default 0.7
        Probability of a hit update, in (0.5, 1).
    prob_miss : float, default 0.4
        Probability of a miss update, in (0, 0.5).
    clamp_min, clamp_max : float, default 0.1192, 0.971
        Clamping bounds of the probability, in (0, 1), ``clamp_min < clamp_max``.
    occupancy_threshold : float, default 0.5
        Occupied above this; must lie strictly between `clamp_min` and `clamp_max`.
    max_voxels : int, default 20_000_000
        Most voxels the map may hold (an int or numpy integer in ``1..=2**32 - 2``; the default
        is at most about 1 GB). An insert that would exceed it raises `NbvError` and leaves the
        map unchanged; it is checked from a cheap bound before any walking or allocation, so an
        absurd scan fails in milliseconds.

    Raises
    ------
    NbvError
        (a ValueError) for a parameter out of range, naming it.
    TypeError
        For a parameter that is not a number (an int for `max_voxels`).
    """

    UNKNOWN: ClassVar[int]
    FREE: ClassVar[int]
    OCCUPIED: ClassVar[int]

    def __new__(
        cls,
        voxel_size_m: float | None = None,
        *,
        prob_hit: float | None = None,
        prob_miss: float | None = None,
        clamp_min: float | None = None,
        clamp_max: float | None = None,
        occupancy_threshold: float | None = None,
        max_voxels: int | np.integer[Any] | None = None,
    ) -> VoxelMap: ...
    def insert_scan(
        self,
        points_in_world: ArrayLike,
        sensor_origin_in_world: ArrayLike,
        *,
        labels: ArrayLike | None = None,
        max_range_m: float | None = None,
        rays: str = "grouped",
    ) -> ScanStats:
        """Integrate one scan (endpoints (N, 3) and the sensor origin (3,), world frame, metres).

        `labels`, optional, is one class id per point ((N,) uint8, or any integer dtype, with
        values in ``0..N_CLASSES - 1``: `LABEL_OTHER`, `LABEL_APPLE`); each hit is counted in
        its voxel's class evidence. Without labels every hit counts as `LABEL_OTHER`. The
        occupancy update is the same with or without labels.

        Hits, hit counts and endpoint means always use every raw point. The free space comes
        from the rays chosen by `rays`:

        - ``"grouped"`` (default): the endpoints are grouped by voxel, and within a voxel by the
          half they fall in along the two axes other than the ray's dominant one (a quarter
          voxel); one ray is cast per group, to the mean of its points (OctoMap's ``discretize``
          idea, refined). Dense depth scans put tens of points in a voxel, so this casts several
          times fewer rays; the free set agrees with the per-point rule to > 99 % (IoU) on the
          OctoMap agreement and benchmark scans.
        - ``"per_point"``: one ray per raw point, exactly as OctoMap's ``insertPointCloud``.
        - ``"per_voxel"``: one ray per distinct endpoint voxel, to the voxel's centre, as
          OctoMap's ``insertPointCloud(..., discretize=True)``; truncated rays one per voxel of
          their cut points, to its centre (OctoMap discretizes before it cuts, so the two differ
          only for points beyond `max_range_m`).

        Rows with a NaN or infinite coordinate are skipped and counted in
        `ScanStats.n_skipped_nonfinite` (their labels are ignored). With `max_range_m`, rays
        longer than it are cut at that range: their voxels up to the cut point are marked free
        and no endpoint is marked.

        Raises
        ------
        NbvError
            For a non-finite origin, ``max_range_m <= 0``/NaN, a point outside the key range
            (``|coordinate| / voxel_size_m > 2**30``), `labels` of the wrong length or with a
            value that is not a class id, or more voxels than `max_voxels`; the map is then
            unchanged.
        TypeError / ValueError
            For arrays of the wrong dtype / shape (`labels` must have an integer dtype and one
            dimension); TypeError for `rays` not a str, ValueError for a str other than
            ``"grouped"``, ``"per_point"`` or ``"per_voxel"``.
        """
    def occupied_keys(self, label: int | np.integer[Any] | None = None) -> NDArray[np.int64]:
        """Keys of the occupied voxels (of class `label` if given), (K, 3) int64, sorted."""
    def free_keys(self) -> NDArray[np.int64]:
        """Keys of the free voxels, (F, 3) int64, sorted lexicographically."""
    def occupied_centers(self, label: int | np.integer[Any] | None = None) -> NDArray[np.float64]:
        """Centres ``(key + 0.5) * voxel_size_m`` of the occupied voxels, (K, 3), key order."""
    def occupied_point_means(
        self, label: int | np.integer[Any] | None = None
    ) -> NDArray[np.float64]:
        """Mean of the raw endpoints in each occupied voxel, (K, 3), key order.

        With `label`, only the voxels of that class (as `occupied_keys(label)`).
        """
    def occupied_hit_counts(self, label: int | np.integer[Any] | None = None) -> NDArray[np.int64]:
        """Number of raw endpoints (over all scans) in each occupied voxel, (K,), key order."""
    def occupied_labels(self) -> NDArray[np.uint8]:
        """Class of each occupied voxel, (K,) uint8, in the order of ``occupied_keys()``."""
    def occupied_label_probabilities(self) -> NDArray[np.float64]:
        """Probability of each occupied voxel's class (its share of the hits), (K,), in [0, 1]."""
    def occupied_class_counts(self) -> NDArray[np.int64]:
        """Hit counts per class of each occupied voxel, (K, N_CLASSES) int64 (saturating)."""
    def region_of_interest(
        self, margin_m: float, *, label: int | np.integer[Any] | None = None
    ) -> NDArray[np.int64]:
        """Keys of the region of interest, (R, 3) int64, sorted.

        The occupied voxels of class `label` (default `LABEL_APPLE`) and every free or unknown
        voxel whose centre lies within `margin_m` (Euclidean, metres) of one of their centres;
        occupied voxels of other classes are left out. Raises `NbvError` for a negative or
        non-finite `margin_m`, or when the search would exceed ``2**30`` (voxel, offset) pairs
        or the region `max_voxels` voxels.
        """
    def unknown_near_occupied(self, margin_m: float) -> NDArray[np.int64]:
        """Keys of the never-observed cells within `margin_m` of an occupied voxel, (U, 3)
        int64, sorted.

        A cell at squared key distance ``d2`` from the nearest occupied voxel's key (any class)
        is within when ``sqrt(d2) * voxel_size_m <= margin_m + 1e-9``; the cells searched are
        the occupied voxels' bounding box grown by the largest whole number of cells ``n`` with
        ``n * voxel_size_m <= margin_m + 1e-9`` (an exact distance transform over it). Raises
        `NbvError` for a negative or non-finite `margin_m`, or a grown box of more than
        ``2**26`` cells.
        """
    def unknown_near_occupied_at(
        self, points_in_world: ArrayLike, margin_m: float
    ) -> NDArray[np.bool_]:
        """(N,) whether the cell of each point (N, 3) is one of
        ``unknown_near_occupied(margin_m)``'s (the same test; False for a non-finite or
        out-of-range point). For a few points: each never-observed cell searches the ball of
        keys within the margin, with no transform of the whole box. Raises `NbvError` for a
        negative or non-finite `margin_m`, or one whose cube of key offsets would exceed
        ``2**22`` cells (about 0.8 m at 1 cm).
        """
    def frontier_keys(
        self, *, box_min_m: ArrayLike | None = None, box_max_m: ArrayLike | None = None
    ) -> NDArray[np.int64]:
        """Keys of the frontier voxels (free, with an unknown face neighbour), (F, 3), sorted.

        With `box_min_m` and `box_max_m` (both or neither, world frame, metres), only the voxels
        whose centre lies in that box (bounds included). Raises `NbvError` for a box with a
        non-finite bound or ``min > max``.
        """
    def query(self, points_in_world: ArrayLike) -> NDArray[np.int8]:
        """State of the voxel containing each point: `UNKNOWN`, `FREE` or `OCCUPIED`, (N,) int8.

        Points with a non-finite coordinate or outside the key range are `UNKNOWN`.
        """
    def count_unknown_along_rays(
        self, origin: ArrayLike, endpoints: ArrayLike
    ) -> NDArray[np.int64]:
        """Never-observed voxels on each ray from `origin` to an endpoint, (N,) int64.

        Counts every voxel the DDA visits from the origin's voxel to the endpoint's voxel, both
        included. Raises `NbvError` for non-finite or out-of-range points.
        """
    def clear(self) -> None:
        """Remove every voxel; the parameters stay."""
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the map to a binary file (magic ``NBVVOXEL``, version 2, CRC-32 checked).

        Written to a temporary file next to `path` and renamed over it, so an interrupted save
        never leaves half a map.
        """
    @staticmethod
    def load(path: str | os.PathLike[str]) -> VoxelMap:
        """Read a map written by `save` (version 2, or version 1 of earlier builds).

        Raises `NbvError` naming the file for a corrupt file: bad magic or version, a size
        that does not match the header (checked before anything is allocated), a checksum
        mismatch, or a field out of range. Memory stays bounded by what the header announces.
        """
    @property
    def n_voxels(self) -> int:
        """Number of observed voxels."""
    @property
    def n_occupied(self) -> int:
        """Number of occupied voxels."""
    @property
    def n_free(self) -> int:
        """Number of free (observed, not occupied) voxels."""
    @property
    def memory_bytes(self) -> int:
        """Estimated memory of the map in bytes."""
    @property
    def voxel_size_m(self) -> float:
        """Voxel edge length in metres."""
    @property
    def prob_hit(self) -> float:
        """Probability of a hit update."""
    @property
    def prob_miss(self) -> float:
        """Probability of a miss update."""
    @property
    def clamp_min(self) -> float:
        """Lower clamping bound of the probability."""
    @property
    def clamp_max(self) -> float:
        """Upper clamping bound of the probability."""
    @property
    def occupancy_threshold(self) -> float:
        """Probability above which a voxel is occupied."""
    @property
    def max_voxels(self) -> int:
        """Most voxels the map may hold."""
    def __len__(self) -> int: ...

# -- collision (the `collide` engineer's section) ------------------------------------------------

ARM_FRAME_NAMES: tuple[str, ...]
"""Frames of `ArmModel`, in order: base_link, the six moving links, tool0, camera_link."""

_LinkShapeSpec = tuple[int, str, ArrayLike, ArrayLike, float, tuple[float, float]]

@final
class ArmModel:
    """The UR5e's DH kinematics (Universal Robots' table) and collision primitives.

    Parameters
    ----------
    world_from_base : array_like, shape (4, 4)
        Pose of the DH base frame in the world (rigid).
    tool0_from_camera : array_like, shape (4, 4)
        Pose of the camera's OpenCV optical frame on the flange (rigid).
    shapes : sequence of (frame, kind, p0, p1, radius_m, (half_x_m, half_y_m))
        Collision primitives in their frame's coordinates (m): ``kind`` is ``"capsule"``,
        ``"cylinder"`` (axis ``p0``-``p1``, ``radius_m``) or ``"box"`` (centre ``(p0 + p1) / 2``,
        depth ``|p1 - p0|`` along the frame's z axis, half sizes along x and y); ``frame`` indexes
        `ARM_FRAME_NAMES`.
    self_link_pairs : sequence of (int, int)
        Frame pairs whose primitives are checked against each other.
    """

    def __new__(
        cls,
        *,
        world_from_base: ArrayLike,
        tool0_from_camera: ArrayLike,
        shapes: Iterable[_LinkShapeSpec],
        self_link_pairs: Iterable[tuple[int, int]],
    ) -> ArmModel: ...
    @property
    def n_shapes(self) -> int:
        """Number of collision primitives."""
    @property
    def self_link_pairs(self) -> list[tuple[int, int]]:
        """The self-collision frame pairs."""
    def part_boxes_on_path(
        self, waypoints: ArrayLike, max_step_rad: float, *, margin_m: float | None = None
    ) -> NDArray[np.float64]:
        """`(P, 2, 3)` for each primitive the (min, max) corners (world, m) of an axis-aligned
        box holding it on every row of `interpolate_path(waypoints, max_step_rad)`, grown by
        `margin_m` (None: 0): the box of its bounding capsule (axis and radius of a capsule or
        cylinder, centre and half diagonal of a box) over the rows. Raises `NbvError` for a
        step <= 0 or a negative or non-finite margin.
        """
    def frames(self, q: ArrayLike) -> NDArray[np.float64]:
        """``(9, 4, 4)`` world poses of the frames at joints ``q`` (rad)."""
    def world_from_camera(self, q: ArrayLike) -> NDArray[np.float64]:
        """``(4, 4)`` pose of the camera's optical frame at joints ``q`` (rad)."""
    def dls_polish(
        self,
        world_from_camera_target: ArrayLike,
        q0: ArrayLike,
        *,
        max_iterations: int = 100,
        damping: float = 0.02,
        max_step_rad: float = 0.5,
    ) -> NDArray[np.float64]:
        """Damped-least-squares iterations from ``q0`` toward the camera pose; ``(6,)`` joints."""
    def analytic_ik(
        self, world_from_camera_target: ArrayLike, q_ref: ArrayLike
    ) -> NDArray[np.float64]:
        """``(K, 6)`` closed-form IK solutions (K <= 8; shoulder, wrist, elbow branches), each
        reaching the camera pose within 1e-9 m / rad; angles in (-pi, pi], ``q_ref[5]`` for the
        undetermined wrist angle at the wrist singularity."""

@final
class CollisionWorld:
    """Obstacles (world frame, m): ground plane, spheres, capsules, cylinders, oriented boxes
    and cubes of occupied voxels, in one bounding-volume hierarchy.

    Every argument is keyword-only and optional; row counts of matching arrays must agree
    (``sphere_centers`` (N, 3) with ``sphere_radii`` (N,), ...). ``voxel_size_m`` is required
    with ``voxel_centers``.
    """

    def __new__(
        cls,
        *,
        ground_z_m: float | None = None,
        sphere_centers: ArrayLike | None = None,
        sphere_radii: ArrayLike | None = None,
        capsule_starts: ArrayLike | None = None,
        capsule_ends: ArrayLike | None = None,
        capsule_radii: ArrayLike | None = None,
        cylinder_starts: ArrayLike | None = None,
        cylinder_ends: ArrayLike | None = None,
        cylinder_radii: ArrayLike | None = None,
        box_poses: ArrayLike | None = None,
        box_half_extents: ArrayLike | None = None,
        voxel_centers: ArrayLike | None = None,
        voxel_size_m: float | None = None,
    ) -> CollisionWorld: ...
    @property
    def ground_z_m(self) -> float | None:
        """Height of the ground plane (m), or None."""
    @property
    def n_spheres(self) -> int:
        """Number of spheres."""
    @property
    def n_capsules(self) -> int:
        """Number of capsules."""
    @property
    def n_cylinders(self) -> int:
        """Number of cylinders."""
    @property
    def n_boxes(self) -> int:
        """Number of oriented boxes."""
    @property
    def n_voxels(self) -> int:
        """Number of voxel cubes."""
    @property
    def voxel_size_m(self) -> float:
        """Edge of the voxel cubes (m; 0 without voxels)."""

@final
class ArmCollisionChecker:
    """An `ArmModel` checked against a `CollisionWorld` and itself (parry, GIL released)."""

    def __new__(
        cls, arm: ArmModel, world: CollisionWorld, *, self_collision: bool = True
    ) -> ArmCollisionChecker: ...
    @property
    def n_checks(self) -> int:
        """Configurations checked so far."""
    @property
    def self_collision(self) -> bool:
        """Whether self-collision is checked."""
    def is_valid(self, q: ArrayLike) -> bool:
        """Whether joints ``q`` (rad, (6,)) are free."""
    def are_valid(self, qs: ArrayLike) -> NDArray[np.bool_]:
        """``(N,)`` whether each row of ``qs`` ``(N, 6)`` is free (parallel)."""
    def path_is_valid(self, q0: ArrayLike, q1: ArrayLike, resolution_rad: float) -> bool:
        """Whether the straight path ``q0 -> q1`` is free at steps of at most ``resolution_rad``."""
    def first_invalid_on_path(self, waypoints: ArrayLike, max_step_rad: float) -> int | None:
        """Index of the first colliding row of ``interpolate_path(waypoints, max_step_rad)``."""
    def motion_is_valid(self, q0: ArrayLike, q1: ArrayLike, n_segments: int) -> bool:
        """Whether the motion ``q0 -> q1`` is free as OMPL's ``DiscreteMotionValidator`` checks it.

        ``q1`` first, then ``q0 + (q1 - q0) * j / n_segments`` for ``j = 1 .. n_segments - 1``
        in the validator's bisection order, until one collides (``q0`` is taken to be valid);
        each configuration checked counts in :attr:`n_checks`.
        """
    def first_contact(self, q: ArrayLike) -> tuple[int, int, str, int, float] | None:
        """``(shape, frame, other_kind, other_index, distance_m)`` of the collision at ``q``.

        ``other_kind`` is ``"ground"`` (index -1), ``"sphere"``, ``"capsule"``, ``"cylinder"``,
        ``"box"``, ``"voxel"`` (index into that kind's rows) or ``"arm"`` (index of the other
        primitive); ``distance_m <= 0`` is minus the penetration depth."""
    def touched_obstacles(self, q: ArrayLike) -> list[tuple[str, int]]:
        """Every obstacle intersected at ``q`` as sorted ``(kind, index)`` pairs."""
    def touched_obstacles_on_path(
        self, waypoints: ArrayLike, max_step_rad: float
    ) -> list[tuple[str, int]]:
        """The union of `touched_obstacles` over ``interpolate_path(waypoints, max_step_rad)``."""
    def clearance_m(self, q: ArrayLike, *, max_distance_m: float = 1.0) -> float:
        """Smallest signed distance (m) from the arm to anything checked, capped."""

@final
class SweptVoxels:
    """The swept filter of one arm for voxel cubes of one edge: remembered paths, and which of
    the voxel cubes it was given the arm intersects on them (each (path, voxel) pair checked
    once; answers equal to checking every path against every voxel)."""

    def __new__(
        cls, arm: ArmModel, cube_m: float, step_rad: float, *, box_margin_m: float
    ) -> SweptVoxels:
        """Paths are checked at the rows of ``interpolate_path(path, step_rad)``; candidates are
        pruned by boxes holding each primitive on those rows, grown by ``box_margin_m`` (m)."""
    @property
    def cube_m(self) -> float:
        """Edge of the voxel cubes (m)."""
    @property
    def n_paths(self) -> int:
        """Paths remembered."""
    @property
    def n_voxels(self) -> int:
        """Distinct voxel centres remembered."""
    def add_path(self, waypoints: ArrayLike) -> None:
        """Remember the path ``waypoints`` ``(K, 6)`` (rad)."""
    def dropped(self, voxel_centers: ArrayLike, q: ArrayLike | None = None) -> NDArray[np.bool_]:
        """``(N,)`` whether the arm intersects each cube (centres ``(N, 3)``, m) on a remembered
        path or at joints ``q``; the centres are remembered. A bad centre raises naming its
        row, and nothing is remembered."""

def interpolate_path(waypoints: ArrayLike, max_step_rad: float) -> NDArray[np.float64]:
    """``waypoints`` ``(K, 6)`` densified so no joint moves more than ``max_step_rad`` per row."""
