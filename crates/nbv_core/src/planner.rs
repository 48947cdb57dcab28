//! Next-best-view planning: one planner that owns apple identities, visited views and candidate
//! views across calls, and scores the candidates with a strategy (`bins`, `random`, `gain`).
//!
//! Each [`NbvPlanner::next_view`] call gets the occupancy map (optional for `bins` and `random`),
//! the cloud the spheres were fitted to and the spheres.
//!
//! # 1. Identity (all strategies)
//! Every sphere is matched to a known apple when their centres are closer than the known apple's
//! radius. Matching is greedy over all (sphere, apple) pairs sorted by centre distance, ties by
//! sphere index then apple id, each sphere and each apple used at most once; unmatched spheres
//! become new apples, numbered in sphere order. A matched apple takes the sphere's centre and
//! radius (the latest fit wins). This is the core's only identity rule.
//!
//! # 2. Counts (all strategies)
//! For every matched apple, its sphere's inlier points are counted per bin ([`crate::bins`])
//! around the updated centre. An apple that no sphere matched this call keeps its centre, radius
//! and counts from the last call that saw it.
//!
//! A bin is **full** (seen enough; `bins` and `random` skip it) when its count reaches the
//! apple's threshold: `min_points_per_bin` (the seed's rule, default 100), or, when
//! `min_bin_fill` = `f` is set, `max(1, ⌈f · 1.5 · (π r² / 4) / s²⌉)` for the apple's radius `r`
//! and the map's voxel size `s` ([`crate::bins::full_bin_points`]: the voxel means of a fully
//! observed bin), so the rule means the same at any voxel size and apple size. With 1 cm voxels
//! a bin of a 4.5 cm apple holds at most about 24 points, so the seed's 100 never fills and
//! `bins` stops only when every front bin is visited; `min_bin_fill = 0.5` stops it once every
//! front bin is half seen or visited. The fill rule needs the map (its voxel size).
//!
//! # 3. Strategies
//! **`bins`** (the seed's rule, [`Strategy::Bins`]). Candidates are the front-facing bins
//! ([`FRONT_BINS`]) of every known apple that are not visited and not full (§2), sorted by
//! count, then apple id, then bin. The first candidate whose view has a clear line of sight is
//! returned and marked visited. Line of sight: the segment from the camera position to the
//! bin's surface point `c + r·v` must not pass through the ball of another apple fitted in this
//! call (parry ray casts against [`Ball`]s; apples not fitted this call are not obstacles, since
//! their fit is the stale one), and the camera must not lie inside its own apple. A blocked candidate is skipped for this call only — it is *not*
//! marked visited, because the next fit may move the blocking apple — and is listed in
//! [`NbvPlanner::last_blocked`]. `None` when no candidate is left. The view's score is the bin's
//! point count (smallest wins). The map is not read (only its voxel size, by `min_bin_fill`).
//!
//! **`random`** (the seed's `random-view`, [`Strategy::Random`]). Candidates are the unvisited
//! front bins that are not full (§2) of the apples fitted in this call, in
//! (apple id, bin) order; one is drawn uniformly (`ChaCha8Rng` seeded with `seed` when the
//! planner is made, advanced by every draw), marked visited and returned; no line-of-sight
//! check. `None` when no candidate is left. The score is the draw's probability `1 / n`.
//!
//! **`gain`** ([`Strategy::Gain`], occlusion-aware information gain through the map; needs the
//! map). The candidates (§4) are scored by the gain model (§5) in parallel and the one with the
//! largest gain is returned (ties: the first in candidate order) and marked visited, unless no
//! gain reaches `min_gain`: then `None`. The score is the gain.
//!
//! # 4. Candidates of `gain`
//! Three families; by default only the first (`roi_views_per_apple = 0`, `frontier_views = 0`):
//! on both orchard suites the bin views alone gave more coverage and fewer contacts than with
//! the other two families added (README, *Measured here*), and the best few views of the
//! exhaustive control there are bin views too. [`CandidateSettings::every_family`] turns the
//! other two on (32 and 24).
//! In this order:
//! 1. **Bin views**: the view of every unvisited front bin of every apple fitted in this call, by
//!    apple id then bin ([`crate::views::view_for_bin`], kind `bin`).
//! 2. **Region-of-interest views** (RVP-style): the fitted apples are grouped into clusters
//!    (single linkage: centres closer than `cluster_distance_m`); for each cluster
//!    `roi_views_per_apple × members` positions are drawn on spheres around its centre (a
//!    direction uniform on the sphere, a distance uniform in `roi_radius_range_m`, default
//!    0.25–0.5 m) and kept when they are inside the reach limits, looking at the cluster centre
//!    (kind `roi`; at most 16 draws per wanted view).
//! 3. **Frontier views**: the frontier is the set of free voxels inside the workspace box with
//!    an unknown 6-neighbour; `frontier_views` distinct frontier voxels are drawn uniformly
//!    (workspace cells are drawn uniformly and kept when they are frontier voxels, at most
//!    [`FRONTIER_DRAWS_PER_VIEW`] draws per wanted view, so a tiny frontier may give fewer), and
//!    for each the camera is put `frontier_standoff_m` away along the direction from its unknown
//!    neighbours toward its free side (voxels whose unknown neighbours cancel out are not
//!    frontier voxels here), clamped to the reach limits with the bin-view clamp rule
//!    ([`crate::views`]), looking at the voxel (kind `frontier`). Views whose clamped camera
//!    ends closer than half the standoff are dropped.
//!
//! Every candidate is then dropped when its camera is within `clearance_m` of a fitted sphere's
//! surface, within `visited_distance_m` of a visited view's camera, or in a voxel that the gain
//! grid holds as occupied or as predicted apple. All random draws come from the planner's one
//! `ChaCha8Rng` (seeded with `seed`), sequentially, so the candidates are the same for any number
//! of threads.
//!
//! The **workspace box** (`workspace_min_m`, `workspace_max_m`) is where exploration
//! information counts and frontier views are sought; by default it is the arm's reachable
//! workspace in front of a robot that faces +x: `x` from `shoulder.x + 0.2` to
//! `shoulder.x + reach_m + 0.4` (what the camera sees beyond its reach), `y` within
//! `shoulder.y ± reach_m`, `z` from `min_z_m` to `shoulder.z + reach_m`.
//!
//! # 5. The gain model
//! A dense grid of cells covers the workspace box and every bin and region-of-interest camera
//! (voxels of the map's size and keys). Each cell gets one class:
//!
//! | class | when | weight `w` | transmission `t` |
//! |---|---|---|---|
//! | free | observed free | 0 | 1 |
//! | occupied | observed occupied, any class | 0 | 0 |
//! | surface | unknown, its centre within `r + s/2` of a fitted sphere's centre, a 6-neighbour's centre outside that ball, no occupied voxel among its 26 neighbours | `surface_weight` (1) | 0 |
//! | solid | unknown, within `r + s/2` of a fitted sphere's centre, not surface | 0 | 0 |
//! | ROI unknown | unknown, its centre within `roi_margin_m` of a fitted sphere's surface (or of an apple voxel's centre), not solid or surface | `roi_weight` (0.5) | `unknown_transmission` (0.98) |
//! | workspace unknown | unknown, inside the workspace box, not the above | `exploration_weight` (0.001) | `unknown_transmission` |
//! | unknown | unknown, elsewhere | 0 | `unknown_transmission` |
//!
//! (`s` = voxel size, `r` = the sphere's radius.) A candidate casts `rays_x × rays_y` rays
//! (default 32 × 24) through the centres of a grid over its image (see [`CameraModel`]). A ray
//! walks the cells it enters (3-D DDA, from the camera's cell to `far_m` or the grid's edge) with
//! visibility `V`, starting at 1; at each cell `k` it adds `V · w(k)` to the gain, then sets
//! `V ← V · t(k)`, and it stops once `V ≤ min_visibility` (0.01). So a ray that crosses two
//! free cells, an ROI-unknown cell and then a surface cell gains `0 + 0 + 0.5 + 0.98 · 1 =
//! 1.48`, and an occupied leaf anywhere in front stops it: occupied voxels of any class block
//! rays, unknown ones attenuate them.
//!
//! The candidate's gain is the sum of two terms with the same transmissions:
//! - **region of interest** (`surface_weight`, `roi_weight`; exploration weight 0) summed over
//!   every ray. Each fitted sphere has a bound, a ball of radius `r + max(roi_margin_m, s/2)`
//!   plus half a cell diagonal that holds every cell with ROI or surface weight (one more per
//!   10 cm block of apple-class voxels); a ray that meets no bound gains 0 and is not cast, and
//!   a ray that meets one is cast only up to where it leaves the last bound it meets, since no
//!   such weight lies beyond. This is exact: the same sum as casting every ray to `far_m`.
//! - **exploration** (`exploration_weight` alone) summed over every `exploration_ray_stride`-th
//!   ray across and down the image (default 4, centred: 8 × 6 of the 32 × 24 rays) and
//!   multiplied by the ratio of all rays to those (16): an estimate of the sum over every ray
//!   (exact with stride 1), because long rays through unknown space are most of the cost and
//!   the term is a weak one. A 1 m ray through unknown workspace at 1 cm gains
//!   `0.001 · (1 − 0.98^100) / 0.02 ≈ 0.043`, against about 2 for a ray that crosses the margin
//!   onto unseen apple surface.
//!
//! Each cell's term is also multiplied by the ray's **footprint** there: the ray stands for its
//! cell of the image grid, a solid angle `Ω` (sr), which covers `Ω · (t / s)²` cells of a
//! surface facing it at distance `t`. So the gain estimates the number of map cells a view
//! would newly observe, not the number of rays that reach them: without it a close view, where
//! an apple fills the image and every ray hits it, outscores a farther one that sees more of
//! the apple. Rays are not de-duplicated (two rays on one cell count twice), but at the
//! footprint scale that is the area they share.
//!
//! **Cells seen empty.** A depth camera returns nothing where nothing is within range, so a
//! scan leaves the space behind and beside the fruit unknown in the map when no background is
//! behind it, and that unknown space would look informative to every later view forever. For
//! every pose recorded with [`NbvPlanner::add_scan_pose`] (the poses the map's scans were taken
//! from), the planner casts `3·rays_x × 3·rays_y` rays through the grid before scoring (the
//! centre of each 3 × 3 block is a gain ray, so a recorded pose's own rays are cleared along
//! the same directions, and other views meet cells sampled three times as densely) and sets
//! every never-observed cell a ray crosses before an occupied or predicted apple cell (or
//! `far_m`) to free. The map itself is not changed (dropout on a real sensor can also return
//! nothing; only the planning grid takes the no-return as empty). Fitted spheres are predicted
//! apple bodies, so an apple hides what is behind it even before its back is observed. The grid
//! covers the workspace box and the bin and region-of-interest cameras; a frontier camera
//! outside it sees the grid from where its rays enter it, and apples outside it count only with
//! their cells inside it.
//!
//! Gains are computed in parallel over candidates (rayon), each by one thread in ray order, so
//! they are bit-identical for any number of threads.
//!
//! # 6. Visited views, the unseen canopy, stop and failures
//! With `canopy_margin_m` set and a map given, a view whose camera, or a point
//! [`WRIST_OFFSETS_M`] behind the camera on its optical axis, lies in the map's **unseen
//! canopy** (a never-observed cell whose centre is within the margin of an occupied voxel's
//! centre, any class: [`crate::voxel_map::VoxelMap::unknown_near_occupied_at`]) is refused: it
//! is marked visited and the strategy's next choice is taken in the same call — `bins`: the
//! next candidate in its order; `random`: a new draw, with the same generator, from the
//! candidates left (so both return what marking the view visited and calling again returns);
//! `gain`: the candidate of next largest gain (ties in candidate order) of the same scored set.
//! After [`MAX_CANOPY_REJECTIONS`] refusals in one call the next choice is returned unchecked;
//! a call whose every choice is refused returns `None` (for `gain`: no candidate outside the
//! unseen canopy reaches `min_gain`; its candidates are not drawn again).
//! The refused views are [`NbvPlanner::last_canopy_rejections`]. (The arm cannot stand in space
//! around the tree that was never seen; its motion planning treats that space as an obstacle.)
//!
//! A returned view is marked visited: its (apple, bin) for a bin view, and its camera position
//! for every kind. [`NbvPlanner::mark_visited`] / [`NbvPlanner::mark_view_visited`] do the same
//! for a view the robot could not reach. The view budget is the caller's. Every call validates
//! all its input before changing any state (apples, visited views, the random generator), so an
//! error leaves the planner as it was.

mod candidates;
mod gain;
mod identity;

use std::collections::BTreeSet;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::Ball;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

pub use gain::{cell, OccupancySource, LABEL_APPLE, LABEL_OTHER};

use crate::bins::{check_bin, full_bin_points, BinFrame, FRONT_BINS, N_BINS};
use crate::error::{check_finite3, check_positive};
use crate::views::{
    view_for_bin, ReachLimits, View, ViewSettings, DEFAULT_MIN_Z_M, DEFAULT_REACH_M,
    UR5E_SHOULDER_HEIGHT_M,
};
use crate::{NbvError, Result};
use gain::{GainTables, Grid, KeyRange, RayPattern};

pub use crate::views::MAX_COORDINATE_M;

/// Frontier cells are sought by drawing workspace cells; at most this many draws per wanted
/// frontier view (module docs, §4).
pub const FRONTIER_DRAWS_PER_VIEW: usize = 4000;

/// Views in the unseen canopy one selection skips at most before it returns the next one
/// unchecked (module docs, §6).
pub const MAX_CANOPY_REJECTIONS: usize = 64;

/// Distances (metres) behind the camera, along its optical axis, of the points a view's canopy
/// test checks besides the camera: about where the `UR5e`'s wrist 3 and wrist 2 stand behind it.
pub const WRIST_OFFSETS_M: [f64; 2] = [0.06, 0.12];

/// How the planner scores its candidates (module docs, §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Strategy {
    /// The seed's least-filled front bin rule (today's `nbv`).
    #[default]
    Bins,
    /// A uniformly random eligible bin view, seeded (today's `random-view`).
    Random,
    /// Occlusion-aware information gain through the map.
    Gain,
}

impl Strategy {
    /// Every strategy, in documentation order.
    pub const ALL: [Strategy; 3] = [Strategy::Bins, Strategy::Random, Strategy::Gain];

    /// The strategy's name: `"bins"`, `"random"` or `"gain"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Bins => "bins",
            Self::Random => "random",
            Self::Gain => "gain",
        }
    }

    /// The strategy called `name`.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `strategy` for any other name.
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| {
                NbvError::invalid(
                    "strategy",
                    format!("must be one of \"bins\", \"random\", \"gain\", got {name:?}"),
                )
            })
    }
}

/// The camera as the gain model sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Horizontal field of view (radians), in (0, π); default 62.4°.
    pub hfov_rad: f64,
    /// Image height / width, > 0; default 0.75 (640 × 480).
    pub image_aspect: f64,
    /// Range of the rays (metres), > 0; default 1.0.
    pub far_m: f64,
    /// Rays across the image, 1..=1024; default 32.
    pub rays_x: usize,
    /// Rays down the image, 1..=1024; default 24.
    pub rays_y: usize,
}

impl Default for CameraModel {
    fn default() -> Self {
        Self {
            hfov_rad: 62.4_f64.to_radians(),
            image_aspect: 0.75,
            far_m: 1.0,
            rays_x: 32,
            rays_y: 24,
        }
    }
}

/// The gain model's parameters (module docs, §5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainModel {
    /// Visibility kept per unknown cell, in [0, 1]; default 0.98 (at 1 cm voxels half the
    /// visibility is lost over 34 cm of unknown space).
    pub unknown_transmission: f64,
    /// A ray stops once its visibility is at or below this, in [0, 1); default 0.01.
    pub min_visibility: f64,
    /// Unknown cells within this of a fitted sphere's surface (or an apple voxel) are the region
    /// of interest (metres), >= 0; default 0.02.
    pub roi_margin_m: f64,
    /// Weight of a predicted unobserved surface cell, >= 0; default 1.
    pub surface_weight: f64,
    /// Weight of an unknown region-of-interest cell, >= 0; default 0.5.
    pub roi_weight: f64,
    /// Weight of an unknown workspace cell (exploration), >= 0; default 0.001.
    pub exploration_weight: f64,
    /// `gain` returns `None` when no candidate reaches this gain, >= 0; default 2.
    pub min_gain: f64,
    /// Most cells the gain grid may have; default 2^27 (128 MiB).
    pub max_grid_cells: u64,
    /// The exploration term is summed over every `exploration_ray_stride`-th ray across and
    /// down the image (centred) and scaled by the ratio of all rays to those; 1 sums it over
    /// every ray. 1..=64, default 4.
    pub exploration_ray_stride: usize,
}

impl Default for GainModel {
    fn default() -> Self {
        Self {
            unknown_transmission: 0.98,
            min_visibility: 0.01,
            roi_margin_m: 0.02,
            surface_weight: 1.0,
            roi_weight: 0.5,
            exploration_weight: 0.001,
            min_gain: 2.0,
            max_grid_cells: 1 << 27,
            exploration_ray_stride: 4,
        }
    }
}

/// How the `gain` strategy makes its candidates (module docs, §4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateSettings {
    /// Region-of-interest views per fitted apple of a cluster; default 0 (none; 32 in
    /// [`CandidateSettings::every_family`]).
    pub roi_views_per_apple: usize,
    /// Distances of region-of-interest views from their cluster centre (metres), `0 < r0 <= r1`;
    /// default (0.25, 0.5).
    pub roi_radius_range_m: (f64, f64),
    /// Apples whose centres are closer than this are one cluster (metres), >= 0; default 0.1.
    pub cluster_distance_m: f64,
    /// Frontier views per call; default 0 (none; 24 in [`CandidateSettings::every_family`]).
    pub frontier_views: usize,
    /// Camera distance from a frontier voxel before the clamps (metres), > 0; default 0.3.
    pub frontier_standoff_m: f64,
    /// Least distance of a camera from a fitted sphere's surface (metres), >= 0; default 0.03.
    pub clearance_m: f64,
    /// Candidates closer than this to a visited camera position are dropped (metres), >= 0;
    /// default 0.03.
    pub visited_distance_m: f64,
}

impl Default for CandidateSettings {
    /// The bin views only (module docs, §4).
    fn default() -> Self {
        Self {
            roi_views_per_apple: 0,
            roi_radius_range_m: (0.25, 0.5),
            cluster_distance_m: 0.1,
            frontier_views: 0,
            frontier_standoff_m: 0.3,
            clearance_m: 0.03,
            visited_distance_m: 0.03,
        }
    }
}

impl CandidateSettings {
    /// Every candidate family of §4: the bin views, 32 region-of-interest views per fitted
    /// apple and 24 frontier views per call (the defaults before the bin views alone measured
    /// better; the selection benchmark's candidate set).
    #[must_use]
    pub fn every_family() -> Self {
        Self {
            roi_views_per_apple: 32,
            frontier_views: 24,
            ..Self::default()
        }
    }
}

/// An axis-aligned box in the world frame (metres), `min <= max` on every axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    min: [f64; 3],
    max: [f64; 3],
}

impl Workspace {
    /// The box from `min` to `max`.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `workspace_min_m` or `workspace_max_m` for
    /// coordinates that are not finite or beyond ±[`MAX_COORDINATE_M`], and naming
    /// `workspace_min_m` when `min > max` on an axis.
    pub fn new(min: [f64; 3], max: [f64; 3]) -> Result<Self> {
        crate::views::check_position("workspace_min_m", min)?;
        crate::views::check_position("workspace_max_m", max)?;
        if let Some(axis) = (0..3).find(|&a| min[a] > max[a]) {
            return Err(NbvError::invalid(
                "workspace_min_m",
                format!(
                    "must be <= workspace_max_m on every axis, got {min:?} and {max:?} (axis {})",
                    ["x", "y", "z"][axis]
                ),
            ));
        }
        Ok(Self { min, max })
    }

    /// The default box: the reachable workspace in front of a robot facing +x (module docs, §4).
    pub fn in_front_of(limits: &ReachLimits) -> Self {
        let s = limits.shoulder();
        let reach = limits.reach_m();
        let min = [s.x + 0.2, s.y - reach, limits.min_z_m()];
        let max = [s.x + reach + 0.4, s.y + reach, s.z + reach];
        Self {
            min,
            max: [0, 1, 2].map(|a| max[a].max(min[a])),
        }
    }

    /// The lower corner.
    pub fn min(&self) -> [f64; 3] {
        self.min
    }

    /// The upper corner.
    pub fn max(&self) -> [f64; 3] {
        self.max
    }
}

/// The planner's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerConfig {
    /// Views (standoff, clamps) and the bins' azimuth reference.
    pub view: ViewSettings,
    /// A bin with at least this many points is considered seen (`bins`, `random`), unless
    /// `min_bin_fill` is set.
    pub min_points_per_bin: u64,
    /// When set, a bin is seen once it holds this fraction (in `(0, 1]`) of a fully observed
    /// bin's voxel means, instead of `min_points_per_bin` points (module docs, §2).
    pub min_bin_fill: Option<f64>,
    /// How candidates are scored.
    pub strategy: Strategy,
    /// When set, a view whose camera or wrist lies in the map's unseen canopy of this margin
    /// (metres, >= 0) is not returned (module docs, §6).
    pub canopy_margin_m: Option<f64>,
    /// Seed of every random choice (`random` draws, `gain` candidates).
    pub seed: u64,
    /// The camera of the gain model.
    pub camera: CameraModel,
    /// The gain model.
    pub gain: GainModel,
    /// The candidates of `gain`.
    pub candidates: CandidateSettings,
    /// The workspace box.
    pub workspace: Workspace,
}

impl PlannerConfig {
    /// Checked settings from the constructor's arguments, with the `bins` strategy, seed 0 and
    /// the defaults of every other part (the workspace box from the reach limits).
    ///
    /// # Errors
    /// As [`ReachLimits::new`] and [`ViewSettings::new`].
    pub fn new(
        toward_in_world: [f64; 3],
        shoulder_in_world: [f64; 3],
        reach_m: f64,
        min_z_m: f64,
        standoff_m: Option<f64>,
        min_points_per_bin: u64,
    ) -> Result<Self> {
        let limits = ReachLimits::new(shoulder_in_world, reach_m, min_z_m)?;
        Ok(Self {
            view: ViewSettings::new(toward_in_world, standoff_m, limits)?,
            min_points_per_bin,
            min_bin_fill: None,
            strategy: Strategy::Bins,
            canopy_margin_m: None,
            seed: 0,
            camera: CameraModel::default(),
            gain: GainModel::default(),
            candidates: CandidateSettings::default(),
            workspace: Workspace::in_front_of(&limits),
        })
    }

    /// The `UR5e` defaults: base at the origin, shoulder above it, default reach and floor.
    ///
    /// # Errors
    /// Never for these constants; the `Result` keeps the signature of [`PlannerConfig::new`].
    pub fn ur5e() -> Result<Self> {
        Self::new(
            [0.0; 3],
            [0.0, 0.0, UR5E_SHOULDER_HEIGHT_M],
            DEFAULT_REACH_M,
            DEFAULT_MIN_Z_M,
            None,
            100,
        )
    }

    /// The same settings with another strategy.
    #[must_use]
    pub fn with_strategy(mut self, strategy: Strategy) -> Self {
        self.strategy = strategy;
        self
    }

    /// Checks every field (the view settings are checked when they are made).
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming the first bad field as the Python keyword spells it.
    pub fn validate(&self) -> Result<()> {
        if let Some(f) = self.min_bin_fill {
            if !(f > 0.0 && f <= 1.0) {
                return Err(NbvError::invalid(
                    "min_bin_fill",
                    format!("must be in (0, 1] or None, got {f}"),
                ));
            }
        }
        if let Some(m) = self.canopy_margin_m {
            non_negative("canopy_margin_m", m)?;
        }
        let c = &self.camera;
        if !(c.hfov_rad > 0.0 && c.hfov_rad < std::f64::consts::PI) {
            return Err(NbvError::invalid(
                "hfov_rad",
                format!("must be in (0, pi), got {}", c.hfov_rad),
            ));
        }
        check_positive("image_aspect", c.image_aspect)?;
        check_positive("far_m", c.far_m)?;
        for (name, n) in [("rays_x", c.rays_x), ("rays_y", c.rays_y)] {
            if !(1..=1024).contains(&n) {
                return Err(NbvError::invalid(
                    name,
                    format!("must be in 1..=1024, got {n}"),
                ));
            }
        }
        let g = &self.gain;
        unit_interval("unknown_transmission", g.unknown_transmission, true)?;
        unit_interval("min_visibility", g.min_visibility, false)?;
        for (name, v) in [
            ("roi_margin_m", g.roi_margin_m),
            ("surface_weight", g.surface_weight),
            ("roi_weight", g.roi_weight),
            ("exploration_weight", g.exploration_weight),
            ("min_gain", g.min_gain),
        ] {
            non_negative(name, v)?;
        }
        if !(1..=64).contains(&g.exploration_ray_stride) {
            return Err(NbvError::invalid(
                "exploration_ray_stride",
                format!("must be in 1..=64, got {}", g.exploration_ray_stride),
            ));
        }
        if g.max_grid_cells == 0 {
            return Err(NbvError::invalid("max_grid_cells", "must be >= 1, got 0"));
        }
        let k = &self.candidates;
        let (r0, r1) = k.roi_radius_range_m;
        if !(r0.is_finite() && r1.is_finite() && r0 > 0.0 && r0 <= r1 && r1 <= 100.0) {
            return Err(NbvError::invalid(
                "roi_radius_range_m",
                format!("must be (r0, r1) with 0 < r0 <= r1 <= 100 m, got ({r0}, {r1})"),
            ));
        }
        for (name, v) in [
            ("cluster_distance_m", k.cluster_distance_m),
            ("clearance_m", k.clearance_m),
            ("visited_distance_m", k.visited_distance_m),
        ] {
            non_negative(name, v)?;
        }
        check_positive("frontier_standoff_m", k.frontier_standoff_m)?;
        for (name, n) in [
            ("roi_views_per_apple", k.roi_views_per_apple),
            ("frontier_views", k.frontier_views),
        ] {
            if n > 100_000 {
                return Err(NbvError::invalid(
                    name,
                    format!("must be at most 100000, got {n}"),
                ));
            }
        }
        Ok(())
    }
}

fn unit_interval(name: &'static str, v: f64, closed: bool) -> Result<()> {
    let ok = v >= 0.0 && if closed { v <= 1.0 } else { v < 1.0 };
    if ok {
        Ok(())
    } else {
        let hi = if closed { "1]" } else { "1)" };
        Err(NbvError::invalid(
            name,
            format!("must be in [0, {hi}, got {v}"),
        ))
    }
}

fn non_negative(name: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(NbvError::invalid(
            name,
            format!("must be a finite number >= 0, got {v}"),
        ))
    }
}

/// One fitted sphere as the planner sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereObservation<'a> {
    /// Fitted centre (world frame).
    pub center: [f64; 3],
    /// Fitted radius (metres).
    pub radius: f64,
    /// Rows of the cloud that belong to this sphere.
    pub inlier_indices: &'a [i64],
}

/// A known apple.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Apple {
    center: Point3<f64>,
    radius: f64,
    counts: [u64; N_BINS],
}

/// Holds apple identities, their bin counts, the visited views and the random generator across
/// calls (module docs).
///
/// ```
/// use nbv_core::planner::{NbvPlanner, PlannerConfig, SphereObservation};
///
/// let config = PlannerConfig::new([0.0; 3], [0.0, 0.0, 0.1625], 0.8, 0.2, None, 100)?;
/// let mut planner = NbvPlanner::new(config)?;
/// let apple = SphereObservation { center: [0.8, -0.07, 0.6], radius: 0.05, inlier_indices: &[] };
/// // No points yet: every front bin is empty, bin 0 of apple 0 comes first.
/// let view = planner.next_view(None, &[], &[apple])?.expect("a view");
/// assert_eq!((view.apple, view.bin), (Some(0), Some(0)));
/// assert!(view.position.z >= 0.2);
/// assert_eq!(planner.visited(), vec![(0, 0)]);
/// # Ok::<(), nbv_core::NbvError>(())
/// ```
#[derive(Debug, Clone)]
pub struct NbvPlanner {
    config: PlannerConfig,
    rays: RayPattern,
    apples: Vec<Apple>,
    visited: BTreeSet<(usize, usize)>,
    visited_positions: Vec<Point3<f64>>,
    /// Poses the map holds scans from (`add_scan_pose`), for the seen-empty rule (§5).
    scan_poses: Vec<(Point3<f64>, Rotation3<f64>)>,
    /// The rays of the seen-empty rule: three times the gain rays across and down (so the
    /// gain rays of a recorded pose are among them).
    clear_rays: RayPattern,
    rng: ChaCha8Rng,
    last_blocked: Vec<(usize, usize)>,
    last_assignment: Vec<usize>,
    last_candidates: Vec<View>,
    last_rejected: Vec<View>,
    last_selection_ms: f64,
    last_stages: Option<GainStages>,
}

/// What one selection decided, committed to the planner only when the whole call succeeded.
struct Outcome {
    view: Option<View>,
    blocked: Vec<(usize, usize)>,
    /// Views skipped because they lie in the unseen canopy (§6), in the order met.
    rejected: Vec<View>,
    candidates: Vec<View>,
    rng: ChaCha8Rng,
    stages: Option<GainStages>,
}

/// Where the time of the last `gain` selection went (milliseconds, measured with `Instant`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GainStages {
    /// Building the gain grid (map fill, region of interest, predicted apples).
    pub grid_ms: f64,
    /// Casting the rays of every candidate.
    pub score_ms: f64,
}

fn ms_since(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

impl NbvPlanner {
    /// A planner with no apples and no visited views.
    ///
    /// # Errors
    /// As [`PlannerConfig::validate`].
    pub fn new(config: PlannerConfig) -> Result<Self> {
        config.validate()?;
        let c = &config.camera;
        Ok(Self {
            rays: RayPattern::new(
                c.hfov_rad,
                c.image_aspect,
                c.rays_x,
                c.rays_y,
                config.gain.exploration_ray_stride,
            ),
            clear_rays: RayPattern::new(
                c.hfov_rad,
                c.image_aspect,
                c.rays_x.saturating_mul(3),
                c.rays_y.saturating_mul(3),
                1,
            ),
            scan_poses: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            config,
            apples: Vec::new(),
            visited: BTreeSet::new(),
            visited_positions: Vec::new(),
            last_blocked: Vec::new(),
            last_assignment: Vec::new(),
            last_candidates: Vec::new(),
            last_rejected: Vec::new(),
            last_selection_ms: 0.0,
            last_stages: None,
        })
    }

    /// The settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The next view by the configured strategy, or `None` (module docs). `map` is required by
    /// [`Strategy::Gain`] and not read by the others. Validates everything before changing any
    /// state, so an error leaves the planner as it was.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `points` (a non-finite point) or
    /// `spheres[i].center` / `spheres[i].radius` / `spheres[i].inlier_indices` (non-finite centre,
    /// radius not > 0, centre or radius beyond [`MAX_COORDINATE_M`], index outside
    /// `0..len(points)`), with `i` given in the message; naming `voxel_map` when the `gain`
    /// strategy gets no map; [`NbvError::LimitExceeded`] when the gain grid would be too large.
    pub fn next_view(
        &mut self,
        map: Option<&dyn OccupancySource>,
        points: &[Point3<f64>],
        spheres: &[SphereObservation<'_>],
    ) -> Result<Option<View>> {
        let start = Instant::now();
        let result = self.select(map, points, spheres);
        if result.is_err() {
            self.last_stages = None;
        }
        self.last_selection_ms = ms_since(start);
        result
    }

    fn select(
        &mut self,
        map: Option<&dyn OccupancySource>,
        points: &[Point3<f64>],
        spheres: &[SphereObservation<'_>],
    ) -> Result<Option<View>> {
        validate(points, spheres)?;
        if let Some(map) = map {
            check_positive("voxel_map.voxel_size_m", map.voxel_size_m())?;
        }
        let voxel_size_m = map.map(OccupancySource::voxel_size_m);
        if self.config.min_bin_fill.is_some() && voxel_size_m.is_none() {
            return Err(NbvError::invalid(
                "voxel_map",
                "is required by min_bin_fill (a bin's fill is measured in voxels of the map), \
                 got None",
            ));
        }
        let toward = self.config.view.toward_in_world;
        // Bin frames first: they can fail (toward directly above a centre) before any state moves.
        let frames = spheres
            .iter()
            .map(|s| BinFrame::new(s.center, toward))
            .collect::<Result<Vec<_>>>()?;
        let known: Vec<identity::Known> = self
            .apples
            .iter()
            .map(|a| identity::Known {
                center: a.center,
                radius: a.radius,
            })
            .collect();
        let centers: Vec<[f64; 3]> = spheres.iter().map(|s| s.center).collect();
        let assignment = identity::assign(&known, &centers);
        let mut apples = self.apples.clone();
        for ((sphere, frame), &apple) in spheres.iter().zip(&frames).zip(&assignment) {
            let mut counts = [0; N_BINS];
            for &row in sphere.inlier_indices {
                // In range: checked by `validate`.
                if let Some(point) = points.get(row as usize) {
                    counts[frame.bin_of(point)] += 1;
                }
            }
            let entry = Apple {
                center: frame.center(),
                radius: sphere.radius,
                counts,
            };
            if let Some(known) = apples.get_mut(apple) {
                *known = entry;
            } else {
                apples.push(entry);
            }
        }
        let outcome = match (self.config.strategy, map) {
            (Strategy::Bins, _) => self.select_bins(map, &apples, &assignment, voxel_size_m)?,
            (Strategy::Random, _) => self.select_random(map, &apples, &assignment, voxel_size_m)?,
            (Strategy::Gain, Some(map)) => self.select_gain(map, &apples, &assignment)?,
            (Strategy::Gain, None) => {
                return Err(NbvError::invalid(
                    "voxel_map",
                    "is required by the \"gain\" strategy (the map the rays are cast through), \
                     got None",
                ))
            }
        };
        // Commit.
        self.apples = apples;
        self.last_assignment = assignment;
        self.last_blocked = outcome.blocked;
        self.last_candidates = outcome.candidates;
        self.rng = outcome.rng;
        self.last_stages = outcome.stages;
        for view in &outcome.rejected {
            self.visit(view);
        }
        self.last_rejected = outcome.rejected;
        if let Some(view) = &outcome.view {
            self.visit(view);
        }
        Ok(outcome.view)
    }

    /// Whether `view` is refused by the canopy rule (§6): a margin is set, a map is given, fewer
    /// than [`MAX_CANOPY_REJECTIONS`] views were refused in this call, and the camera or a
    /// point [`WRIST_OFFSETS_M`] behind it on its optical axis is in the unseen canopy.
    fn refused(
        &self,
        map: Option<&dyn OccupancySource>,
        view: &View,
        rejected: &[View],
    ) -> Result<bool> {
        let (Some(margin), Some(map)) = (self.config.canopy_margin_m, map) else {
            return Ok(false);
        };
        if rejected.len() >= MAX_CANOPY_REJECTIONS {
            return Ok(false);
        }
        let axis = view.world_from_camera.matrix().column(2).into_owned();
        let mut points = vec![<[f64; 3]>::from(view.position.coords)];
        for d in WRIST_OFFSETS_M {
            points.push((view.position - axis * d).coords.into());
        }
        Ok(map
            .unknown_near_occupied_at(&points, margin)?
            .into_iter()
            .any(|inside| inside))
    }

    fn visit(&mut self, view: &View) {
        if let (Some(apple), Some(bin)) = (view.apple, view.bin) {
            self.visited.insert((apple, bin));
        }
        self.visited_positions.push(view.position);
    }

    /// The count at which a bin of an apple of `radius_m` is full (module docs, §2);
    /// `voxel_size_m` is `Some` whenever `min_bin_fill` is set (checked by `select`).
    fn full_bin_count(&self, radius_m: f64, voxel_size_m: Option<f64>) -> u64 {
        match (self.config.min_bin_fill, voxel_size_m) {
            // A float-to-int `as` saturates: a huge apple in tiny voxels gives u64::MAX.
            (Some(fill), Some(s)) => (fill * full_bin_points(radius_m, s)).ceil().max(1.0) as u64,
            _ => self.config.min_points_per_bin,
        }
    }

    /// `bins` (module docs, §3).
    fn select_bins(
        &self,
        map: Option<&dyn OccupancySource>,
        apples: &[Apple],
        assignment: &[usize],
        voxel_size_m: Option<f64>,
    ) -> Result<Outcome> {
        let mut keys: Vec<(u64, usize, usize)> = Vec::new();
        for (id, apple) in apples.iter().enumerate() {
            let full = self.full_bin_count(apple.radius, voxel_size_m);
            for &bin in &FRONT_BINS {
                let count = apple.counts[bin];
                if count < full && !self.visited.contains(&(id, bin)) {
                    keys.push((count, id, bin));
                }
            }
        }
        keys.sort_unstable();
        let views: Vec<Result<View>> = keys
            .iter()
            .map(|&(count, id, bin)| self.bin_view(apples, id, bin, count as f64))
            .collect();
        let candidates: Vec<View> = views
            .iter()
            .filter_map(|v| v.as_ref().ok().copied())
            .collect();
        let mut blocked = Vec::new();
        let mut rejected = Vec::new();
        let mut chosen = None;
        for (&(_, id, bin), view) in keys.iter().zip(views) {
            let view = view?;
            let Some(apple) = apples.get(id) else {
                continue;
            };
            let frame =
                BinFrame::new(apple.center.coords.into(), self.config.view.toward_in_world)?;
            let surface = apple.center + frame.direction(bin)?.into_inner() * apple.radius;
            if !line_of_sight_clear(apples, assignment, id, &view.position, &surface) {
                blocked.push((id, bin));
            } else if self.refused(map, &view, &rejected)? {
                rejected.push(view);
            } else {
                chosen = Some(view);
                break;
            }
        }
        Ok(Outcome {
            view: chosen,
            blocked,
            rejected,
            candidates,
            rng: self.rng.clone(),
            stages: None,
        })
    }

    fn bin_view(&self, apples: &[Apple], id: usize, bin: usize, score: f64) -> Result<View> {
        let apple = apples
            .get(id)
            .ok_or_else(|| NbvError::invalid("apple", format!("{id} is not a known apple id")))?;
        let mut view = view_for_bin(apple.center.coords.into(), bin, &self.config.view)?;
        view.apple = Some(id);
        view.score = Some(score);
        Ok(view)
    }

    /// The eligible bins of the apples fitted in this call, by (apple id, bin).
    fn fitted_bins(
        &self,
        assignment: &[usize],
        eligible: impl Fn(usize, usize) -> bool,
    ) -> Vec<(usize, usize)> {
        let fitted: BTreeSet<usize> = assignment.iter().copied().collect();
        fitted
            .into_iter()
            .flat_map(|id| FRONT_BINS.iter().map(move |&bin| (id, bin)))
            .filter(|&(id, bin)| !self.visited.contains(&(id, bin)) && eligible(id, bin))
            .collect()
    }

    /// `random` (module docs, §3).
    fn select_random(
        &self,
        map: Option<&dyn OccupancySource>,
        apples: &[Apple],
        assignment: &[usize],
        voxel_size_m: Option<f64>,
    ) -> Result<Outcome> {
        let keys = self.fitted_bins(assignment, |id, bin| {
            apples
                .get(id)
                .is_some_and(|a| a.counts[bin] < self.full_bin_count(a.radius, voxel_size_m))
        });
        let mut keys = keys;
        let mut rng = self.rng.clone();
        let mut rejected = Vec::new();
        // A refused draw leaves the bins, and the next is drawn from the rest with the same
        // generator: what drawing again after marking it visited would draw.
        let (view, candidates) = loop {
            let p = 1.0 / keys.len().max(1) as f64;
            let candidates = keys
                .iter()
                .map(|&(id, bin)| self.bin_view(apples, id, bin, p))
                .collect::<Result<Vec<_>>>()?;
            if candidates.is_empty() {
                break (None, candidates);
            }
            let i = rng.gen_range(0..candidates.len());
            let Some(&view) = candidates.get(i) else {
                break (None, candidates);
            };
            if self.refused(map, &view, &rejected)? {
                rejected.push(view);
                keys.remove(i);
                continue;
            }
            break (Some(view), candidates);
        };
        Ok(Outcome {
            view,
            blocked: Vec::new(),
            rejected,
            candidates,
            rng,
            stages: None,
        })
    }

    /// `gain` (module docs, §3–5).
    fn select_gain(
        &self,
        map: &dyn OccupancySource,
        apples: &[Apple],
        assignment: &[usize],
    ) -> Result<Outcome> {
        let cfg = &self.config;
        let k = &cfg.candidates;
        let limits = &cfg.view.limits;
        let mut rng = self.rng.clone();
        let fitted: Vec<(Point3<f64>, f64)> = assignment
            .iter()
            .filter_map(|&id| apples.get(id).map(|a| (a.center, a.radius)))
            .collect();
        let visited = &self.visited_positions;
        let accept = |p: &Point3<f64>| {
            candidates::clear_of_spheres(p, &fitted, k.clearance_m)
                && visited
                    .iter()
                    .all(|v| (p - v).norm() >= k.visited_distance_m)
        };
        // 1. Bin views of the apples fitted in this call.
        let mut views = Vec::new();
        for (id, bin) in self.fitted_bins(assignment, |_, _| true) {
            let view = self.bin_view(apples, id, bin, 0.0)?;
            if accept(&view.position) {
                views.push(view);
            }
        }
        // 2. Region-of-interest views.
        let centers: Vec<Point3<f64>> = fitted.iter().map(|f| f.0).collect();
        let clusters = candidates::clusters(&centers, k.cluster_distance_m);
        views.extend(candidates::roi_views(
            &clusters,
            k.roi_views_per_apple,
            k.roi_radius_range_m,
            limits,
            &mut rng,
            accept,
        )?);
        let t_grid = Instant::now();
        let grid = self.build_grid(map, &fitted, views.iter().map(|v| v.position))?;
        let grid_ms = ms_since(t_grid);
        // 3. Frontier views.
        let frontier = grid.sample_frontier(
            &mut rng,
            k.frontier_views,
            k.frontier_views.saturating_mul(FRONTIER_DRAWS_PER_VIEW),
        );
        views.extend(candidates::frontier_views(
            &frontier,
            k.frontier_standoff_m,
            limits,
            accept,
        )?);
        views.retain(|v| {
            !matches!(
                grid.code_at(&v.position),
                Some(cell::OCCUPIED | cell::SOLID | cell::SURFACE)
            )
        });
        let t_score = Instant::now();
        let gains = self.score(
            &grid,
            &fitted,
            views.iter().map(|v| (v.position, v.world_from_camera)),
        );
        let g = &cfg.gain;
        let score_ms = ms_since(t_score);
        for (view, &gain) in views.iter_mut().zip(&gains) {
            view.gain = Some(gain);
            view.score = Some(gain);
        }
        // Largest gain first, ties in candidate order (a stable sort).
        let mut order: Vec<usize> = (0..gains.len())
            .filter(|&i| gains[i] >= g.min_gain)
            .collect();
        order.sort_by(|&a, &b| gains[b].total_cmp(&gains[a]));
        let mut rejected = Vec::new();
        let mut view = None;
        for i in order {
            let Some(&candidate) = views.get(i) else {
                continue;
            };
            if self.refused(Some(map), &candidate, &rejected)? {
                rejected.push(candidate);
            } else {
                view = Some(candidate);
                break;
            }
        }
        Ok(Outcome {
            view,
            blocked: Vec::new(),
            rejected,
            candidates: views,
            rng,
            stages: Some(GainStages { grid_ms, score_ms }),
        })
    }

    /// The gain grid over the workspace box and `cameras`, with the cells seen empty from the
    /// recorded scan poses set free (module docs, §5).
    fn build_grid(
        &self,
        map: &dyn OccupancySource,
        fitted: &[(Point3<f64>, f64)],
        cameras: impl Iterator<Item = Point3<f64>>,
    ) -> Result<Grid> {
        let cfg = &self.config;
        let s = map.voxel_size_m();
        let ws = &cfg.workspace;
        let mut lo = ws.min();
        let mut hi = ws.max();
        for p in cameras {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let too_large = || NbvError::LimitExceeded {
            what: "the planner's gain grid",
            needed: format!("keys of the box {lo:?} to {hi:?} m at {s} m voxels"),
            limit: "keys within ±4e15".to_string(),
            hint: "use a smaller workspace box or larger voxels",
        };
        let range = KeyRange::of_box(lo, hi, s).ok_or_else(too_large)?;
        let ws_range = KeyRange::of_box(ws.min(), ws.max(), s).ok_or_else(too_large)?;
        let mut grid = Grid::build(
            map,
            range,
            ws_range,
            fitted,
            cfg.gain.roi_margin_m,
            cfg.gain.max_grid_cells,
        )?;
        // Cells seen empty (module docs, §5).
        let far = cfg.camera.far_m;
        for (position, world_from_camera) in &self.scan_poses {
            for d in self.clear_rays.directions() {
                grid.clear_ray(position, &(world_from_camera * d), far);
            }
        }
        Ok(grid)
    }

    /// The gain of every camera pose (in parallel, in input order).
    fn score(
        &self,
        grid: &Grid,
        fitted: &[(Point3<f64>, f64)],
        poses: impl Iterator<Item = (Point3<f64>, Rotation3<f64>)>,
    ) -> Vec<f64> {
        let g = &self.config.gain;
        let tables = GainTables::new(
            g.unknown_transmission,
            g.surface_weight,
            g.roi_weight,
            g.exploration_weight,
            g.min_visibility,
        );
        let bounds = grid.roi_bounds(fitted, g.roi_margin_m);
        let far = self.config.camera.far_m;
        let poses: Vec<_> = poses.collect();
        poses
            .par_iter()
            .map(|(p, r)| grid.view_gain(p, r, &self.rays, far, &bounds, &tables))
            .collect()
    }

    /// The gain (module docs, §5) of each camera pose `(position, world_from_camera)` on the map
    /// with `spheres` as the fitted apples, on a grid over the workspace box and the poses, with
    /// the cells seen empty from the recorded scan poses ([`NbvPlanner::add_scan_pose`]); no
    /// other state is read, and nothing is changed (no identities, no visited views). For
    /// checking the model by hand and for scoring views made elsewhere.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `spheres[i]...` as in [`NbvPlanner::next_view`]
    /// (inlier indices are ignored), `positions` for a position that is not finite or beyond
    /// [`MAX_COORDINATE_M`], or `voxel_map.voxel_size_m`; [`NbvError::LimitExceeded`] when the
    /// grid would be too large.
    pub fn gains_of(
        &self,
        map: &dyn OccupancySource,
        spheres: &[SphereObservation<'_>],
        poses: &[(Point3<f64>, Rotation3<f64>)],
    ) -> Result<Vec<f64>> {
        let bare: Vec<SphereObservation<'_>> = spheres
            .iter()
            .map(|s| SphereObservation {
                inlier_indices: &[],
                ..*s
            })
            .collect();
        validate(&[], &bare)?;
        check_positive("voxel_map.voxel_size_m", map.voxel_size_m())?;
        for (p, _) in poses {
            crate::views::check_position("positions", (*p).into())?;
        }
        let fitted: Vec<(Point3<f64>, f64)> = spheres
            .iter()
            .map(|s| (Point3::from(s.center), s.radius))
            .collect();
        let grid = self.build_grid(map, &fitted, poses.iter().map(|p| p.0))?;
        Ok(self.score(&grid, &fitted, poses.iter().copied()))
    }

    /// Marks `bin` of `apple` visited (e.g. because its view proved unreachable).
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `bin` outside `0..16` or `apple` not below
    /// [`NbvPlanner::n_apples`].
    pub fn mark_visited(&mut self, apple: i64, bin: i64) -> Result<()> {
        let bin = check_bin("bin", bin)?;
        let n = self.apples.len();
        if !(0..n as i64).contains(&apple) {
            return Err(NbvError::invalid(
                "apple",
                format!("must be a known apple id in 0..{n}, got {apple}"),
            ));
        }
        self.visited.insert((apple as usize, bin));
        Ok(())
    }

    /// Marks a view visited (e.g. because it proved unreachable): its camera position, and its
    /// (apple, bin) when it is a bin view of a known apple.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `view` when its position is not finite or beyond
    /// [`MAX_COORDINATE_M`], or its apple is not a known apple id, or its bin is not below 16.
    pub fn mark_view_visited(&mut self, view: &View) -> Result<()> {
        crate::views::check_position("view", view.position.into())?;
        if let Some(apple) = view.apple {
            if apple >= self.apples.len() {
                return Err(NbvError::invalid(
                    "view",
                    format!(
                        "is for apple {apple}, but the known apple ids are 0..{}",
                        self.apples.len()
                    ),
                ));
            }
        }
        if view.bin.is_some_and(|b| b >= N_BINS) {
            return Err(NbvError::invalid("view", "has a bin outside 0..=15"));
        }
        self.visit(view);
        Ok(())
    }

    /// Records that the map holds a scan taken by a camera at `position` with orientation
    /// `world_from_camera` (the optical frame: +z forward, +y down), so that the `gain`
    /// strategy treats the never-observed cells that scan's rays crossed without a return as
    /// empty (module docs, §5). A pose equal to the last one recorded is not recorded again.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `position` when it is not finite or beyond
    /// [`MAX_COORDINATE_M`], or `world_from_camera` when it is not a rotation (finite,
    /// orthonormal within 1e-6, determinant +1).
    pub fn add_scan_pose(
        &mut self,
        position: [f64; 3],
        world_from_camera: &nalgebra::Matrix3<f64>,
    ) -> Result<()> {
        crate::views::check_position("position", position)?;
        let m = world_from_camera;
        let orthonormal = (m.transpose() * m - nalgebra::Matrix3::identity())
            .abs()
            .max()
            <= 1e-6;
        if !m.iter().all(|v| v.is_finite()) || !orthonormal || m.determinant() <= 0.0 {
            return Err(NbvError::invalid(
                "world_from_camera",
                "must be a rotation matrix (finite, orthonormal within 1e-6, determinant +1)",
            ));
        }
        let pose = (Point3::from(position), Rotation3::from_matrix_unchecked(*m));
        if self.scan_poses.last() != Some(&pose) {
            self.scan_poses.push(pose);
        }
        Ok(())
    }

    /// The poses recorded with [`NbvPlanner::add_scan_pose`], in order.
    pub fn scan_poses(&self) -> &[(Point3<f64>, Rotation3<f64>)] {
        &self.scan_poses
    }

    /// The visited `(apple, bin)` pairs, sorted.
    pub fn visited(&self) -> Vec<(usize, usize)> {
        self.visited.iter().copied().collect()
    }

    /// The camera positions of every visited view, in the order they were visited.
    pub fn visited_positions(&self) -> &[Point3<f64>] {
        &self.visited_positions
    }

    /// The `(apple, bin)` candidates the last [`NbvPlanner::next_view`] skipped because their line
    /// of sight was blocked, in the order they were tried (`bins` only).
    pub fn last_blocked(&self) -> &[(usize, usize)] {
        &self.last_blocked
    }

    /// The candidates of the last [`NbvPlanner::next_view`] with their scores, in candidate order
    /// (`bins`: eligible bins by count; `random`: by apple and bin; `gain`: module docs §4).
    pub fn last_candidates(&self) -> &[View] {
        &self.last_candidates
    }

    /// The views the last call skipped because they lie in the unseen canopy (module docs,
    /// §6), in the order met; each is marked visited.
    pub fn last_canopy_rejections(&self) -> &[View] {
        &self.last_rejected
    }

    /// The apple id of each sphere of the last [`NbvPlanner::next_view`] call.
    pub fn last_assignment(&self) -> &[usize] {
        &self.last_assignment
    }

    /// Number of known apples.
    pub fn n_apples(&self) -> usize {
        self.apples.len()
    }

    /// The latest centre of every known apple, by id.
    pub fn apple_centers(&self) -> Vec<[f64; 3]> {
        self.apples.iter().map(|a| a.center.coords.into()).collect()
    }

    /// The latest radius of every known apple, by id.
    pub fn apple_radii(&self) -> Vec<f64> {
        self.apples.iter().map(|a| a.radius).collect()
    }

    /// The per-bin point counts of `apple` from the last call that saw it.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `apple` when it is not a known apple id.
    pub fn bin_counts(&self, apple: i64) -> Result<[u64; N_BINS]> {
        usize::try_from(apple)
            .ok()
            .and_then(|a| self.apples.get(a))
            .map(|a| a.counts)
            .ok_or_else(|| {
                NbvError::invalid(
                    "apple",
                    format!(
                        "must be a known apple id in 0..{}, got {apple}",
                        self.apples.len()
                    ),
                )
            })
    }

    /// Wall time of the last [`NbvPlanner::next_view`] (milliseconds, measured with `Instant`).
    pub fn last_selection_ms(&self) -> f64 {
        self.last_selection_ms
    }

    /// Where the time of the last `gain` selection went; `None` after a call of another strategy
    /// (or a failed one).
    pub fn last_gain_stages(&self) -> Option<GainStages> {
        self.last_stages
    }

    /// Forgets every apple, count and visited view and re-seeds the random generator (the
    /// settings stay): the planner is as new.
    pub fn reset(&mut self) {
        self.apples.clear();
        self.visited.clear();
        self.visited_positions.clear();
        self.scan_poses.clear();
        self.last_blocked.clear();
        self.last_assignment.clear();
        self.last_candidates.clear();
        self.last_rejected.clear();
        self.last_selection_ms = 0.0;
        self.last_stages = None;
        self.rng = ChaCha8Rng::seed_from_u64(self.config.seed);
    }
}

/// Whether the segment from `camera` to `surface` (on apple `id`) misses the ball of every
/// other apple fitted in this call (`assignment`), and the camera is outside apple `id`.
fn line_of_sight_clear(
    apples: &[Apple],
    assignment: &[usize],
    id: usize,
    camera: &Point3<f64>,
    surface: &Point3<f64>,
) -> bool {
    let Some(own) = apples.get(id) else {
        return false;
    };
    if (camera - own.center).norm() <= own.radius {
        return false;
    }
    let ray = Ray::new(*camera, surface - camera);
    assignment.iter().all(|&other| {
        let Some(apple) = apples.get(other) else {
            return true;
        };
        if other == id {
            return true;
        }
        let pose = Isometry3::from_parts(
            Translation3::from(apple.center.coords),
            UnitQuaternion::identity(),
        );
        // Time of impact is in units of the segment length: hits beyond the surface point
        // (behind the target) do not block it. `solid`: a camera inside a ball is blocked.
        Ball::new(apple.radius)
            .cast_ray(&pose, &ray, 1.0, true)
            .is_none()
    })
}

fn validate(points: &[Point3<f64>], spheres: &[SphereObservation<'_>]) -> Result<()> {
    if let Some((row, p)) = points
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|v| v.is_finite()))
    {
        return Err(NbvError::invalid(
            "points",
            format!(
                "must have finite coordinates, got {:?} in row {row}",
                <[f64; 3]>::from(p.coords)
            ),
        ));
    }
    for (i, sphere) in spheres.iter().enumerate() {
        check_finite3("spheres[i].center", sphere.center)
            .map_err(|e| NbvError::invalid("spheres[i].center", format!("(i = {i}): {e}")))?;
        check_positive("spheres[i].radius", sphere.radius)
            .map_err(|e| NbvError::invalid("spheres[i].radius", format!("(i = {i}): {e}")))?;
        if sphere.center.iter().any(|v| v.abs() > MAX_COORDINATE_M) {
            return Err(NbvError::invalid(
                "spheres[i].center",
                format!(
                    "(i = {i}) must be within {MAX_COORDINATE_M} m of the origin on every axis, \
                     got {:?}",
                    sphere.center
                ),
            ));
        }
        if sphere.radius > MAX_COORDINATE_M {
            return Err(NbvError::invalid(
                "spheres[i].radius",
                format!(
                    "(i = {i}) must be at most {MAX_COORDINATE_M} m, got {}",
                    sphere.radius
                ),
            ));
        }
        let n = points.len();
        if let Some(&bad) = sphere
            .inlier_indices
            .iter()
            .find(|&&row| !(0..n as i64).contains(&row))
        {
            return Err(NbvError::invalid(
                "spheres[i].inlier_indices",
                format!("(i = {i}) contains {bad}, but indices must be rows of points, in 0..{n}"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is the failure report
mod tests;
