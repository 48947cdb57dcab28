//! Probabilistic occupancy map on a sparse hashed voxel grid, updated like OctoMap.
//!
//! # Grid
//! A point `p` (metres, world frame) lies in the voxel with key `floor(p / voxel_size_m)` per axis
//! (an `i32` triple, [`VoxelKey`]); the voxel's centre is `(key + 0.5) * voxel_size_m`. Keys are
//! limited to `|key| <= 2^30` on every axis ([`KEY_LIMIT`]; ±10,737 km at 1 cm), so that ray
//! traversal can never overflow; a point outside that range is refused with
//! [`NbvError::InvalidArgument`] when inserted and reported as unknown when queried. Only
//! observed voxels are stored, in a hash map (with [`KeyHasher`]) from key to log-odds;
//! every output built from it is sorted by key (lexicographic `x`, then `y`, then `z`).
//!
//! # Update (as OctoMap's `insertPointCloud`)
//! Each voxel holds the log-odds `l = ln(p / (1 - p))` of being occupied, starting at 0 (p = 0.5)
//! when first observed, stored as `f32` like OctoMap. One scan ([`VoxelMap::insert_scan`]):
//! - casts a ray from the sensor origin to every endpoint with a 3-D DDA (Amanatides–Woo, walked slab by slab along the
//!   dominant axis, see the `ray` submodule); the voxels the ray passes through *before* the endpoint voxel (the origin's
//!   voxel included, unless it is the endpoint's) go into the scan's *miss set*, the endpoint
//!   voxel into its *hit set*;
//! - which rays build the miss set is a [`RayMode`]. The default, [`RayMode::Grouped`],
//!   is OctoMap's `discretize` idea refined: the rays' effective ends (endpoints; cut points of
//!   truncated rays, grouped apart) are grouped by voxel and, inside it, by the half of the voxel
//!   they lie in along each axis other than the ray's dominant axis (a quarter of the voxel), and
//!   one ray is cast per group to the mean of its ends. The benchmark's 307k-point 640×480 depth
//!   scan then casts 40k rays at 1 cm and 155k at 5 mm; its free set stays within 1% (IoU) of
//!   OctoMap's non-discretized `insertPointCloud` (99.3% at 1 cm, 99.9% at 5 mm; the occupied
//!   set is unchanged). [`RayMode::PerPoint`] casts one ray per raw point, exactly as OctoMap.
//!   Either way the hit set, hit counts and endpoint means come from every raw point;
//! - with `max_range_m`, a ray longer than the range is cut at `origin + max_range_m · direction`;
//!   its voxels up to but excluding the voxel of the cut point go into the miss set and no voxel
//!   gets a hit (OctoMap's convention for max-range beams);
//! - removes every hit voxel from the miss set (occupied wins, as in OctoMap's `computeUpdate`),
//!   so each voxel is updated at most once per scan, by one kind of update;
//! - adds `logit(prob_hit)` to each hit voxel and `logit(prob_miss)` to each miss voxel, and
//!   clamps the result to `[logit(clamp_min), logit(clamp_max)]`.
//!
//! A voxel is *occupied* when `l > logit(occupancy_threshold)`, *free* otherwise (OctoMap uses
//! `>=`; the two differ only for a log-odds exactly on the threshold), *unknown* when never
//! observed. For every voxel that ever received an endpoint the map also keeps the number of raw
//! endpoints that fell in it (`hit_count`, all of them, not once per scan) and their running mean
//! in `f64`, so later stages can fit surfaces to sub-voxel positions.
//!
//! # Classes ([`VoxelMap::insert_scan_labelled`])
//! A scan may carry a class id per point ([`Label`]: [`LABEL_OTHER`] = 0, [`LABEL_APPLE`] = 1,
//! below [`N_CLASSES`]; the `labels` submodule says how more classes fit). Each voxel with
//! endpoints counts its endpoints per class; its class is the class with the most hits (ties
//! to the lower id) and its class probability that count over the voxel's labelled hits
//! ([`class_of`]). A scan without labels counts every hit as class 0. The occupancy update
//! does not look at the classes. Counts saturate (`u64` hit counts, `u32` class counts) instead
//! of wrapping. Queries: [`VoxelMap::occupied_of_class`], [`VoxelMap::voxel`] (the per-key
//! lookup for hot loops), [`VoxelMap::region_of_interest`] (the voxels of a class and the
//! free/unknown ones within a margin), [`VoxelMap::frontier_keys`] (free next to unknown).
//!
//! # Errors and limits
//! Rows of the scan with a NaN or infinite coordinate are skipped and counted in
//! [`ScanStats::n_skipped_nonfinite`]; every other bad input is an [`NbvError`] and leaves the
//! map unchanged. Inserting more voxels than [`VoxelMapParams::max_voxels`] is refused with
//! [`NbvError::LimitExceeded`] before anything changes, and the check costs nothing when it
//! passes: a single ray's voxel count (the Manhattan distance between its end keys, plus one)
//! is a lower bound of what the scan adds, so a ray longer than the limit is refused before
//! anything is walked or allocated; `min(sum of the rays' voxel counts, cells of the scan's key
//! box)` is an upper bound, and when the map's size plus that bound fits, no further check is
//! needed. Between the two the walk de-duplicates into a bitset of at most 2^27 bits per
//! worker, or into hash sets that stop as soon as they pass the limit, so memory stays bounded
//! by what the limit allows; the exact count of new voxels is checked before any update.
//! `voxel_size_m` must lie in [[`VOXEL_SIZE_MIN_M`], [`VOXEL_SIZE_MAX_M`]] = [0.1 mm, 10 m].
//!
//! # Determinism and parallelism
//! Rays are traversed in parallel (rayon); the [`RayMode::Grouped`] groups come from one
//! stable sort by (kind, key, cell), so they, their means and the endpoint sums are fixed.
//! Their voxels are de-duplicated into a set, a dense bitset over the scan's key bounding box
//! when that box has at most 2^27 cells (one per worker chunk, OR-ed together), hash sets
//! otherwise, and the updates are then applied in key order. Endpoint contributions to the
//! running means and the class counts are summed per voxel in point-index order. The map after
//! a scan is therefore bit-identical whatever the number of threads.
//!
//! # File format ([`VoxelMap::save`], [`VoxelMap::load`], [`VoxelMap::to_bytes`])
//! Version 2, all numbers little-endian:
//!
//! | bytes | content |
//! |-------|---------|
//! | 8 | magic `b"NBVVOXEL"` |
//! | 4 | format version, `u32` = 2 |
//! | 6 × 8 | `f64`: voxel_size_m, prob_hit, prob_miss, clamp_min, clamp_max, occupancy_threshold |
//! | 8 | max_voxels, `u64` |
//! | 4 | number of classes `c`, `u32` (1..=[`N_CLASSES`]) |
//! | 8 | number of voxels `n`, `u64` |
//! | 8 | number of voxels with endpoints `m`, `u64` (`m <= n`) |
//! | n × 16 | voxels sorted by key, strictly increasing: key `3 × i32`, log-odds `f32` |
//! | m × (40 + 4c) | endpoint records, by increasing voxel index: index into the voxels `u64`, hit count `u64`, endpoint mean `3 × f64`, class counts `c × u32` |
//! | 4 | CRC-32 (IEEE, as zlib's `crc32`) of every byte before it |
//!
//! [`VoxelMap::load`] checks, in this order: the magic and version; the parameters; the size
//! the header announces against the file's size (before anything is allocated; a file that is
//! not a regular file, such as a pipe or `/dev/zero`, is read only as far as the header says);
//! the checksum; then every field: keys within ±2^30, sorted and unique, log-odds within the
//! clamping range, endpoint indices increasing and in range, hit counts >= 1, class counts
//! adding up to 1..=hit count, means finite and inside their voxel. Any failure is a
//! [`NbvError::Format`] naming the file and the problem. Version 1 (earlier builds: the same
//! header without the class and endpoint counts, then `n × 48` bytes of key, log-odds, hit
//! count and mean per voxel, no checksum) still loads, with every hit counted as class 0.
//! [`VoxelMap::save`] writes to a temporary file next to the target and renames it over.
//!
//! [`NbvError`]: crate::NbvError
//! [`NbvError::InvalidArgument`]: crate::NbvError::InvalidArgument
//! [`NbvError::LimitExceeded`]: crate::NbvError::LimitExceeded
//! [`NbvError::Format`]: crate::NbvError::Format

// "OctoMap" and the parameter names in these docs are names, not code.
#![allow(clippy::doc_markdown)]

mod bitset;
mod crc32;
mod grouping;
mod hash;
mod io;
mod labels;
mod near;
mod params;
mod query;
mod ray;
#[cfg(test)]
mod tests;
mod update;

use rayon::prelude::*;

use crate::error::Result;
#[cfg(doc)]
use crate::NbvError;

pub use hash::KeyHasher;
use hash::KeyMap;
pub use labels::{class_of, ClassCounts, Label, LABEL_APPLE, LABEL_OTHER, N_CLASSES};
pub(crate) use near::check_margin;
pub use near::{NEAR_MAX_BALL_OFFSETS, NEAR_MAX_CELLS};
pub use params::{
    RayMode, VoxelMapParams, DEFAULT_MAX_VOXELS, MAX_VOXELS_LIMIT, VOXEL_SIZE_MAX_M,
    VOXEL_SIZE_MIN_M,
};
pub use query::OccupiedVoxel;
pub use query::{ROI_MAX_OFFSETS, ROI_MAX_WORK};
pub use update::ScanStats;

/// A voxel's integer coordinates: `floor(coordinate / voxel_size_m)` per axis.
pub type VoxelKey = [i32; 3];

/// Largest allowed `|key|` on any axis (2^30), so traversal arithmetic never overflows.
pub const KEY_LIMIT: i32 = 1 << 30;

/// The key `floor(point / voxel_size_m)` of a point ([`VoxelMap::key_of`]), or `None` when
/// it would be outside `±KEY_LIMIT` (or a coordinate is not finite).
pub(crate) fn key_of_point(point: [f64; 3], voxel_size_m: f64) -> Option<VoxelKey> {
    let mut key = [0_i32; 3];
    for (k, &c) in key.iter_mut().zip(point.iter()) {
        // floor(x) in [-KEY_LIMIT, KEY_LIMIT] exactly when x is in [-KEY_LIMIT, KEY_LIMIT + 1)
        // (NaN is not); then floor without a libm call
        let x = c / voxel_size_m;
        if !(x >= -f64::from(KEY_LIMIT) && x < f64::from(KEY_LIMIT) + 1.0) {
            return None;
        }
        *k = ray::floor_i64(x) as i32;
    }
    Some(key)
}

/// The state of a voxel (or of the voxel containing a point).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(i8)]
pub enum VoxelState {
    /// Never observed.
    Unknown = 0,
    /// Observed, occupancy probability at or below the threshold.
    Free = 1,
    /// Observed, occupancy probability above the threshold.
    Occupied = 2,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Cell {
    log_odds: f32,
    /// Index into `VoxelMap::endpoints`, or `NO_STATS`.
    stats: u32,
}

const NO_STATS: u32 = u32::MAX;

#[derive(Debug, Clone, Copy, PartialEq)]
struct EndpointStats {
    /// Raw endpoints that fell in the voxel, over all scans (saturating).
    count: u64,
    mean: [f64; 3],
    /// The same endpoints counted per class (saturating).
    classes: ClassCounts,
}

/// What the map knows of one observed voxel ([`VoxelMap::voxel`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelInfo {
    /// The voxel's occupancy log-odds.
    pub log_odds: f32,
    /// Occupied or free (an observed voxel is never unknown).
    pub state: VoxelState,
    /// The class with the most hits (ties to the lower id); [`LABEL_OTHER`] without hits.
    pub class: Label,
    /// That class's share of the voxel's labelled hits, in `[0, 1]`; 0 without hits.
    pub class_probability: f64,
    /// Raw endpoints that fell in the voxel, over all scans.
    pub hit_count: u64,
}

/// A probabilistic occupancy map; see the [module docs](self) for the update rule and formats.
///
/// ```
/// use nbv_core::voxel_map::{VoxelMap, VoxelState};
/// let mut map = VoxelMap::new(0.1)?;
/// let stats = map.insert_scan(&[[1.05, 0.05, 0.05]], [0.05, 0.05, 0.05], None)?;
/// assert_eq!((stats.n_hit_voxels, stats.n_miss_voxels), (1, 10));
/// assert_eq!(map.state_at([1.0, 0.0, 0.0]), VoxelState::Occupied);
/// assert_eq!(map.state_at([0.5, 0.0, 0.0]), VoxelState::Free);
/// assert_eq!(map.state_at([0.5, 0.5, 0.0]), VoxelState::Unknown);
/// # Ok::<(), nbv_core::NbvError>(())
/// ```
#[derive(Debug, Clone)]
pub struct VoxelMap {
    params: VoxelMapParams,
    hit_log: f32,
    miss_log: f32,
    clamp_min_log: f32,
    clamp_max_log: f32,
    threshold_log: f32,
    cells: KeyMap<Cell>,
    endpoints: Vec<EndpointStats>,
}

fn logit(p: f64) -> f32 {
    (p / (1.0 - p)).ln() as f32
}
impl VoxelMap {
    /// An empty map with OctoMap's default probabilities at the given voxel size.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] when `voxel_size_m` is not a finite number > 0.
    pub fn new(voxel_size_m: f64) -> Result<Self> {
        Self::with_params(VoxelMapParams {
            voxel_size_m,
            ..VoxelMapParams::default()
        })
    }

    /// An empty map with the given parameters.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming the first bad parameter (see
    /// [`VoxelMapParams::validate`]).
    pub fn with_params(params: VoxelMapParams) -> Result<Self> {
        params.validate()?;
        Ok(Self {
            params,
            hit_log: logit(params.prob_hit),
            miss_log: logit(params.prob_miss),
            clamp_min_log: logit(params.clamp_min),
            clamp_max_log: logit(params.clamp_max),
            threshold_log: logit(params.occupancy_threshold),
            cells: KeyMap::default(),
            endpoints: Vec::new(),
        })
    }

    /// The parameters the map was built with.
    pub fn params(&self) -> &VoxelMapParams {
        &self.params
    }

    /// Edge length of a voxel in metres.
    pub fn voxel_size_m(&self) -> f64 {
        self.params.voxel_size_m
    }

    /// The key of the voxel that contains `point`, or `None` when a coordinate is not finite or
    /// the key would be outside `±KEY_LIMIT`.
    pub fn key_of(&self, point: [f64; 3]) -> Option<VoxelKey> {
        key_of_point(point, self.params.voxel_size_m)
    }

    /// The centre of the voxel with the given key, in metres.
    pub fn center_of(&self, key: VoxelKey) -> [f64; 3] {
        key.map(|k| (f64::from(k) + 0.5) * self.params.voxel_size_m)
    }

    /// Number of observed voxels.
    pub fn n_voxels(&self) -> usize {
        self.cells.len()
    }

    /// Number of occupied voxels.
    pub fn n_occupied(&self) -> usize {
        self.cells
            .values()
            .filter(|c| c.log_odds > self.threshold_log)
            .count()
    }

    /// Number of free (observed, not occupied) voxels.
    pub fn n_free(&self) -> usize {
        self.n_voxels() - self.n_occupied()
    }

    /// Estimated heap and inline memory of the map in bytes (hash table slots with their control
    /// bytes, the endpoint statistics and the struct itself).
    pub fn memory_bytes(&self) -> usize {
        let slot = std::mem::size_of::<(VoxelKey, Cell)>() + 1;
        let table = if self.cells.capacity() == 0 {
            0
        } else {
            // hashbrown allocates a power of two buckets >= capacity * 8 / 7.
            (self.cells.capacity() * 8 / 7).next_power_of_two() * slot
        };
        std::mem::size_of::<Self>()
            + table
            + self.endpoints.capacity() * std::mem::size_of::<EndpointStats>()
    }

    /// Removes every voxel (and frees the memory); the parameters stay.
    pub fn clear(&mut self) {
        self.cells = KeyMap::default();
        self.endpoints = Vec::new();
    }

    /// The log-odds of a voxel, or `None` when it was never observed.
    pub fn log_odds(&self, key: VoxelKey) -> Option<f32> {
        self.cells.get(&key).map(|c| c.log_odds)
    }

    /// The state of the voxel with the given key.
    pub fn state(&self, key: VoxelKey) -> VoxelState {
        match self.cells.get(&key) {
            None => VoxelState::Unknown,
            Some(c) if c.log_odds > self.threshold_log => VoxelState::Occupied,
            Some(_) => VoxelState::Free,
        }
    }

    /// What the map knows of the voxel with the given key, or `None` when it was never observed:
    /// one hash lookup, plus one array read for a voxel with endpoints. This is the per-key
    /// lookup for hot loops (ray casting in the planner).
    ///
    /// ```
    /// use nbv_core::voxel_map::{VoxelMap, VoxelState, LABEL_APPLE};
    /// let mut map = VoxelMap::new(0.1)?;
    /// map.insert_scan_labelled(
    ///     &[[0.55, 0.05, 0.05], [0.56, 0.06, 0.05], [0.57, 0.05, 0.06]],
    ///     Some(&[LABEL_APPLE, LABEL_APPLE, 0]),
    ///     [0.05, 0.05, 0.05],
    ///     None,
    ///     Default::default(),
    /// )?;
    /// let v = map.voxel([5, 0, 0]).unwrap();
    /// assert_eq!((v.state, v.class, v.hit_count), (VoxelState::Occupied, LABEL_APPLE, 3));
    /// assert!((v.class_probability - 2.0 / 3.0).abs() < 1e-12);
    /// assert_eq!(map.voxel([2, 0, 0]).unwrap().state, VoxelState::Free);
    /// assert!(map.voxel([0, 1, 0]).is_none());
    /// # Ok::<(), nbv_core::NbvError>(())
    /// ```
    #[inline]
    pub fn voxel(&self, key: VoxelKey) -> Option<VoxelInfo> {
        let c = self.cells.get(&key)?;
        let state = if c.log_odds > self.threshold_log {
            VoxelState::Occupied
        } else {
            VoxelState::Free
        };
        let (class, class_probability, hit_count) = match self.endpoints.get(c.stats as usize) {
            Some(s) => {
                let (class, p) = class_of(&s.classes);
                (class, p, s.count)
            }
            None => (LABEL_OTHER, 0.0, 0),
        };
        Some(VoxelInfo {
            log_odds: c.log_odds,
            state,
            class,
            class_probability,
            hit_count,
        })
    }

    /// Calls `f(key, state, class)` for every observed voxel, in the hash map's (unspecified)
    /// order; `class` as in [`VoxelMap::voxel`]. For consumers that build their own dense view
    /// of a region in one pass (the planner's gain grid); nothing they return may depend on the
    /// order.
    pub fn for_each_voxel_unsorted(&self, mut f: impl FnMut(VoxelKey, VoxelState, Label)) {
        for (&key, c) in &self.cells {
            let state = if c.log_odds > self.threshold_log {
                VoxelState::Occupied
            } else {
                VoxelState::Free
            };
            let class = self
                .endpoints
                .get(c.stats as usize)
                .map_or(LABEL_OTHER, |s| class_of(&s.classes).0);
            f(key, state, class);
        }
    }

    /// Hit counts per class of the voxel with the given key (`None` when it has no endpoints).
    pub fn class_counts(&self, key: VoxelKey) -> Option<ClassCounts> {
        let c = self.cells.get(&key)?;
        self.endpoints.get(c.stats as usize).map(|s| s.classes)
    }

    /// The state of the voxel containing `point`; unknown for non-finite or out-of-range points.
    pub fn state_at(&self, point: [f64; 3]) -> VoxelState {
        self.key_of(point)
            .map_or(VoxelState::Unknown, |key| self.state(key))
    }

    /// The state of the voxel containing each point (in parallel, in input order); unknown for
    /// points with a non-finite coordinate or outside the key range.
    pub fn query(&self, points_in_world: &[[f64; 3]]) -> Vec<VoxelState> {
        points_in_world
            .par_iter()
            .with_min_len(4096)
            .map(|&p| self.state_at(p))
            .collect()
    }

    /// Saves the map in the format of the [module docs](self).
    ///
    /// # Errors
    /// [`NbvError::Io`] when the file cannot be written.
    pub fn save(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        io::save(self, path.as_ref())
    }

    /// Loads a map saved by [`VoxelMap::save`].
    ///
    /// # Errors
    /// [`NbvError::Io`] when the file cannot be read, [`NbvError::Format`] naming the file and
    /// the problem when its content is not a valid map.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<Self> {
        io::load(path.as_ref())
    }

    /// The bytes [`VoxelMap::save`] writes (format version 2), in memory.
    pub fn to_bytes(&self) -> Vec<u8> {
        io::to_bytes(self)
    }

    /// [`VoxelMap::load`] from the bytes of a file already in memory; errors name the file
    /// `<bytes>`.
    ///
    /// # Errors
    /// [`NbvError::Format`] when the bytes are not a valid map.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        io::load_bytes(bytes, std::path::Path::new("<bytes>"))
    }
}
