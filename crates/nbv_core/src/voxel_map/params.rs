//! The map's parameters and ray mode.

use crate::error::{NbvError, Result};

/// Smallest accepted [`VoxelMapParams::voxel_size_m`]: 0.1 mm.
pub const VOXEL_SIZE_MIN_M: f64 = 1e-4;

/// Largest accepted [`VoxelMapParams::voxel_size_m`]: 10 m.
pub const VOXEL_SIZE_MAX_M: f64 = 10.0;

/// Default [`VoxelMapParams::max_voxels`]: 20 million voxels, at most about 1 GB (the hash table
/// takes 24-48 bytes per voxel, endpoint statistics 48 more per voxel with hits).
pub const DEFAULT_MAX_VOXELS: u64 = 20_000_000;

/// Largest allowed [`VoxelMapParams::max_voxels`] (stats are indexed by `u32`).
pub const MAX_VOXELS_LIMIT: u64 = (u32::MAX - 1) as u64;

/// Which rays [`VoxelMap::insert_scan_with`](super::VoxelMap::insert_scan_with) casts to build a scan's miss set (the hit set, hit
/// counts and endpoint means always come from every raw point).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum RayMode {
    /// One ray per distinct endpoint voxel (OctoMap's `discretize` mode, with the ray aimed at
    /// the mean of the voxel's raw endpoints rather than its centre); truncated rays are grouped
    /// the same way by the voxel of their cut point and aimed at the mean of the cut points.
    /// Each voxel is split in half along the two axes other than the ray's dominant one, so a
    /// group is a quarter voxel. The default: dense depth scans put tens of points in one
    /// voxel, so this casts 2-8x fewer rays, and the free set stays within 1% (IoU) of the
    /// per-point rule on the agreement and benchmark scans.
    #[default]
    Grouped,
    /// One ray per raw point, exactly as OctoMap's (non-discretized) `insertPointCloud`.
    PerPoint,
    /// One ray per distinct endpoint voxel, aimed at the voxel's centre: OctoMap's
    /// `insertPointCloud(..., discretize=true)` rule (its `computeDiscreteUpdate`), which the
    /// same-rays comparison with OctoMap's fast mode needs; truncated rays are grouped by the
    /// voxel of their cut point and aimed at its centre (OctoMap discretizes before it cuts, so
    /// the two differ only for points beyond `max_range_m`).
    PerVoxel,
}

/// The map's parameters; [`Default`] gives OctoMap's defaults at 1 cm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelMapParams {
    /// Edge length of a voxel in metres, in `[VOXEL_SIZE_MIN_M, VOXEL_SIZE_MAX_M]` = [0.1 mm,
    /// 10 m] (default 0.01).
    pub voxel_size_m: f64,
    /// Occupancy probability of a voxel that receives an endpoint, in (0.5, 1) (default 0.7).
    pub prob_hit: f64,
    /// Occupancy probability of a voxel a ray passes through, in (0, 0.5) (default 0.4).
    pub prob_miss: f64,
    /// Lower clamping bound of the probability (default 0.1192).
    pub clamp_min: f64,
    /// Upper clamping bound of the probability (default 0.971).
    pub clamp_max: f64,
    /// A voxel is occupied when its probability is above this (default 0.5);
    /// `0 < clamp_min < occupancy_threshold < clamp_max < 1` is required.
    pub occupancy_threshold: f64,
    /// Most voxels the map may hold, in `1..=MAX_VOXELS_LIMIT` (default
    /// [`DEFAULT_MAX_VOXELS`] = 20,000,000). Checked before a scan changes the map, from a
    /// cheap bound first, so a scan that would exceed it fails fast with bounded memory.
    pub max_voxels: u64,
}

impl Default for VoxelMapParams {
    fn default() -> Self {
        Self {
            voxel_size_m: 0.01,
            prob_hit: 0.7,
            prob_miss: 0.4,
            clamp_min: 0.1192,
            clamp_max: 0.971,
            occupancy_threshold: 0.5,
            max_voxels: DEFAULT_MAX_VOXELS,
        }
    }
}

fn check_open_interval(name: &'static str, value: f64, lo: f64, hi: f64) -> Result<()> {
    if value > lo && value < hi {
        Ok(())
    } else {
        Err(NbvError::invalid(
            name,
            format!("must be in the open interval ({lo}, {hi}), got {value}"),
        ))
    }
}

impl VoxelMapParams {
    /// Checks every parameter.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming the first bad parameter.
    pub fn validate(&self) -> Result<()> {
        let vs = self.voxel_size_m;
        if !(VOXEL_SIZE_MIN_M..=VOXEL_SIZE_MAX_M).contains(&vs) {
            return Err(NbvError::invalid(
                "voxel_size_m",
                format!(
                    "must be a number of metres in [{VOXEL_SIZE_MIN_M}, {VOXEL_SIZE_MAX_M}] \
                     (0.1 mm to 10 m), got {vs:.6e}"
                ),
            ));
        }
        check_open_interval("prob_hit", self.prob_hit, 0.5, 1.0)?;
        check_open_interval("prob_miss", self.prob_miss, 0.0, 0.5)?;
        check_open_interval("clamp_min", self.clamp_min, 0.0, 1.0)?;
        check_open_interval("clamp_max", self.clamp_max, 0.0, 1.0)?;
        if self.clamp_min >= self.clamp_max {
            return Err(NbvError::invalid(
                "clamp_min",
                format!(
                    "must be below clamp_max ({}), got {}",
                    self.clamp_max, self.clamp_min
                ),
            ));
        }
        check_open_interval(
            "occupancy_threshold",
            self.occupancy_threshold,
            self.clamp_min,
            self.clamp_max,
        )
        .map_err(|_| {
            NbvError::invalid(
                "occupancy_threshold",
                format!(
                    "must lie strictly between clamp_min ({}) and clamp_max ({}), got {}",
                    self.clamp_min, self.clamp_max, self.occupancy_threshold
                ),
            )
        })?;
        if self.max_voxels == 0 || self.max_voxels > MAX_VOXELS_LIMIT {
            return Err(NbvError::invalid(
                "max_voxels",
                format!("must be in 1..={MAX_VOXELS_LIMIT}, got {}", self.max_voxels),
            ));
        }
        Ok(())
    }
}
