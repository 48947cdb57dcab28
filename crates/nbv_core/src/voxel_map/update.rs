//! One scan's update: validation, the hit and miss sets, the voxel limit and the log-odds update.

use rayon::prelude::*;
use std::hash::{BuildHasher, BuildHasherDefault};

use super::bitset::{set_bit, BitCursor, BitIter, KeyBox, DENSE_MAX_CELLS};
use super::grouping::{discretize, group_hits, HitGroup, PerVoxel};
use super::hash::{KeyHasher, KeySet};
use super::labels::{add_counts, ClassCounts, Label, N_CLASSES};
use super::{ray, Cell, EndpointStats, RayMode, VoxelKey, VoxelMap, KEY_LIMIT, NO_STATS};
use crate::error::{check_finite3, check_positive, NbvError, Result};

/// What one [`VoxelMap::insert_scan`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ScanStats {
    /// Rows in the input, skipped ones included.
    pub n_points: u64,
    /// Rows skipped because a coordinate was NaN or infinite.
    pub n_skipped_nonfinite: u64,
    /// Rays cut at the maximum range (their endpoints got no hit).
    pub n_truncated: u64,
    /// Distinct voxels that received a hit update.
    pub n_hit_voxels: u64,
    /// Distinct voxels that received a miss update (disjoint from the hit voxels).
    pub n_miss_voxels: u64,
}

/// A ray after validation: its effective end, the end's key and whether the end is a hit.
#[derive(Debug, Clone, Copy)]
pub(super) struct Ray {
    pub(super) end: [f64; 3],
    pub(super) key_end: VoxelKey,
    pub(super) hit: bool,
}

#[derive(Debug, Clone, Copy)]
enum Prepared {
    Skipped,
    Ray(Ray),
    OutOfRange,
}
impl VoxelMap {
    pub(super) fn origin_key(&self, name: &'static str, origin: [f64; 3]) -> Result<VoxelKey> {
        check_finite3(name, origin)?;
        self.key_of(origin).ok_or_else(|| {
            NbvError::invalid(
                name,
                format!(
                    "is outside the map's key range (|coordinate| / voxel_size_m must be <= \
                     2^30, i.e. <= {:.6e} m at voxel_size_m = {}), got {origin:?}",
                    f64::from(KEY_LIMIT) * self.params.voxel_size_m,
                    self.params.voxel_size_m
                ),
            )
        })
    }

    pub(super) fn out_of_range(&self, name: &'static str, row: usize, point: [f64; 3]) -> NbvError {
        NbvError::invalid(
            name,
            format!(
                "row {row} = {point:?} is outside the map's key range (|coordinate| / \
                 voxel_size_m must be <= 2^30, i.e. <= {:.6e} m at voxel_size_m = {})",
                f64::from(KEY_LIMIT) * self.params.voxel_size_m,
                self.params.voxel_size_m
            ),
        )
    }

    /// A scan whose single ray of row `row` passes through `voxels` voxels, more than the limit.
    fn ray_limit_error(&self, row: usize, voxels: u64) -> NbvError {
        NbvError::LimitExceeded {
            what: "the voxel map",
            needed: format!(
                "at least {voxels} voxels (the ray of row {row} alone passes through {voxels})"
            ),
            limit: format!("max_voxels = {}", self.params.max_voxels),
            hint:
                "raise max_voxels, use a larger voxel_size_m or a max_range_m, or drop far points",
        }
    }

    /// Integrates one scan; see the [module docs](super) for the exact rule.
    ///
    /// The miss set comes from one ray per quarter-voxel group of endpoints, to the group's mean
    /// ([`RayMode::Grouped`]; truncated rays grouped by the voxel of their cut point the same
    /// way); use [`Self::insert_scan_with`] and [`RayMode::PerPoint`] for one ray per point.
    /// Hits, hit counts and endpoint means always use every raw point. Every hit counts as
    /// class [`LABEL_OTHER`](super::LABEL_OTHER); [`Self::insert_scan_labelled`] takes classes.
    ///
    /// Rows with a non-finite coordinate are skipped and counted. An empty scan changes nothing.
    ///
    /// # Errors
    /// - [`NbvError::InvalidArgument`] naming `sensor_origin_in_world` when it is not finite or
    ///   outside the key range, `max_range_m` when it is not a finite number > 0, or
    ///   `points_in_world` (with the row) when a finite point is outside the key range;
    /// - [`NbvError::LimitExceeded`] when the map would hold more than `max_voxels` voxels.
    ///
    /// On error the map is unchanged.
    pub fn insert_scan(
        &mut self,
        points_in_world: &[[f64; 3]],
        sensor_origin_in_world: [f64; 3],
        max_range_m: Option<f64>,
    ) -> Result<ScanStats> {
        self.insert_scan_labelled(
            points_in_world,
            None,
            sensor_origin_in_world,
            max_range_m,
            RayMode::default(),
        )
    }

    /// [`Self::insert_scan`] with an explicit [`RayMode`] (which rays the miss set comes from).
    ///
    /// # Errors
    /// As [`Self::insert_scan`]; on error the map is unchanged.
    pub fn insert_scan_with(
        &mut self,
        points_in_world: &[[f64; 3]],
        sensor_origin_in_world: [f64; 3],
        max_range_m: Option<f64>,
        mode: RayMode,
    ) -> Result<ScanStats> {
        self.insert_scan_labelled(
            points_in_world,
            None,
            sensor_origin_in_world,
            max_range_m,
            mode,
        )
    }

    /// [`Self::insert_scan_with`] with a class per point: `labels[i]` (below
    /// [`N_CLASSES`]) is the class of `points_in_world[i]`, counted in the
    /// class evidence of the voxel the point falls in; `None` counts every hit as class 0.
    /// The occupancy update does not depend on the labels.
    ///
    /// # Errors
    /// As [`Self::insert_scan`], and [`NbvError::InvalidArgument`] naming `labels` when its
    /// length differs from the number of points or a label is `>= N_CLASSES`. On error the map
    /// is unchanged.
    pub fn insert_scan_labelled(
        &mut self,
        points_in_world: &[[f64; 3]],
        labels: Option<&[Label]>,
        sensor_origin_in_world: [f64; 3],
        max_range_m: Option<f64>,
        mode: RayMode,
    ) -> Result<ScanStats> {
        let origin = sensor_origin_in_world;
        let key_origin = self.origin_key("sensor_origin_in_world", origin)?;
        if let Some(r) = max_range_m {
            check_positive("max_range_m", r)?;
        }
        if let Some(labels) = labels {
            check_labels(labels, points_in_world.len())?;
        }
        let mut stats = ScanStats {
            n_points: points_in_world.len() as u64,
            ..ScanStats::default()
        };

        // 1. Validate the rows and find each ray's effective end; bound the scan's voxels
        // before walking or allocating anything per voxel.
        let prepared: Vec<Prepared> = points_in_world
            .par_iter()
            .with_min_len(4096)
            .map(|&p| self.prepare_ray(origin, p, max_range_m))
            .collect();
        for (row, prep) in prepared.iter().enumerate() {
            match prep {
                Prepared::Skipped => stats.n_skipped_nonfinite += 1,
                Prepared::OutOfRange => {
                    let point = points_in_world.get(row).copied().unwrap_or_default();
                    return Err(self.out_of_range("points_in_world", row, point));
                }
                Prepared::Ray(ray) => {
                    if !ray.hit {
                        stats.n_truncated += 1;
                    }
                    // A ray's voxels are distinct, so one ray alone is a lower bound.
                    let voxels = ray::voxels_on_path(key_origin, ray.key_end);
                    if voxels > self.params.max_voxels {
                        return Err(self.ray_limit_error(row, voxels));
                    }
                }
            }
        }
        let rays: Vec<(usize, Ray)> = prepared
            .into_iter()
            .enumerate()
            .filter_map(|(i, p)| match p {
                Prepared::Ray(r) => Some((i, r)),
                _ => None,
            })
            .collect();
        if rays.is_empty() {
            return Ok(stats);
        }

        // 2. Hit set with per-voxel endpoint sums (in a fixed order within each voxel), and
        // 3. the miss set, de-duplicated, in key order, minus the hit voxels.
        let (kbox, path_sum) = bounds_of(&rays, key_origin);
        // When every voxel the scan can touch fits, the walk cannot exceed the limit; otherwise
        // the walk itself stops at it.
        let walk_limit = self.walk_limit(&kbox, path_sum);
        let (hits, misses) = match mode {
            RayMode::PerPoint => {
                let mut hit_rows: Vec<(VoxelKey, usize)> = rays
                    .iter()
                    .filter(|(_, r)| r.hit)
                    .map(|(i, r)| (r.key_end, *i))
                    .collect();
                hit_rows.par_sort_unstable();
                let hits = group_hits(&hit_rows, points_in_world, labels);
                let misses = self.miss_keys(&rays, origin, key_origin, &kbox, walk_limit)?;
                (hits, misses)
            }
            RayMode::Grouped | RayMode::PerVoxel => {
                let per_voxel = (mode == RayMode::PerVoxel).then_some(PerVoxel {
                    points: points_in_world,
                    max_range_m,
                });
                let (hits, cast) =
                    discretize(&rays, origin, self.params.voxel_size_m, labels, per_voxel);
                let misses = if per_voxel.is_some() {
                    // the per-voxel rule's truncated rays end near, not at, the raw cut points:
                    // the key box and the path bound from its own rays
                    let (kbox, path_sum) = bounds_of(&cast, key_origin);
                    let limit = self.walk_limit(&kbox, path_sum);
                    self.miss_keys(&cast, origin, key_origin, &kbox, limit)?
                } else {
                    self.miss_keys(&cast, origin, key_origin, &kbox, walk_limit)?
                };
                (hits, misses)
            }
        };
        let misses = subtract_sorted(misses, &hits);

        self.apply(&misses, &hits)?;
        stats.n_hit_voxels = hits.len() as u64;
        stats.n_miss_voxels = misses.len() as u64;
        Ok(stats)
    }

    /// The limit the walk of a scan must enforce itself: none when even "every voxel the rays
    /// can touch (at most min(sum of path lengths, cells of the key box)) is new" fits.
    fn walk_limit(&self, kbox: &KeyBox, path_sum: u64) -> Option<u64> {
        let upper = path_sum.min(kbox.cells().unwrap_or(u64::MAX));
        if (self.cells.len() as u64).saturating_add(upper) <= self.params.max_voxels {
            None
        } else {
            Some(self.params.max_voxels)
        }
    }

    /// Checks the voxel limit, then applies the scan's miss and hit updates in key order.
    fn apply(&mut self, misses: &[VoxelKey], hits: &[HitGroup]) -> Result<()> {
        // 4. Check the limit before changing anything. When even "every voxel of the scan is
        // new" fits, the exact count (one more hash lookup per voxel) is not needed.
        let upper = self.cells.len() as u64 + misses.len() as u64 + hits.len() as u64;
        let new_voxels = if upper <= self.params.max_voxels {
            if self.cells.is_empty() {
                misses.len() + hits.len()
            } else {
                0 // let the table grow as needed rather than over-reserve
            }
        } else {
            let new_voxels = misses
                .par_iter()
                .with_min_len(4096)
                .filter(|k| !self.cells.contains_key(*k))
                .count()
                + hits
                    .par_iter()
                    .filter(|h| !self.cells.contains_key(&h.key))
                    .count();
            let total = self.cells.len() as u64 + new_voxels as u64;
            if total > self.params.max_voxels {
                return Err(NbvError::LimitExceeded {
                    what: "the voxel map",
                    needed: format!(
                        "{total} voxels ({} now + {new_voxels} new from this scan)",
                        self.cells.len()
                    ),
                    limit: format!("max_voxels = {}", self.params.max_voxels),
                    hint: "raise max_voxels, use a larger voxel_size_m or a max_range_m, or \
                           clear the map",
                });
            }
            new_voxels
        };

        // 5. Apply, in key order.
        self.cells.reserve(new_voxels);
        let (miss_log, hit_log) = (self.miss_log, self.hit_log);
        let (lo, hi) = (self.clamp_min_log, self.clamp_max_log);
        for key in hash_ordered(misses, self.cells.capacity()) {
            let cell = self.cells.entry(key).or_insert(Cell {
                log_odds: 0.0,
                stats: NO_STATS,
            });
            cell.log_odds = (cell.log_odds + miss_log).clamp(lo, hi);
        }
        for hit in hits {
            let cell = self.cells.entry(hit.key).or_insert(Cell {
                log_odds: 0.0,
                stats: NO_STATS,
            });
            cell.log_odds = (cell.log_odds + hit_log).clamp(lo, hi);
            if cell.stats == NO_STATS {
                cell.stats = self.endpoints.len() as u32;
                self.endpoints.push(EndpointStats {
                    count: 0,
                    mean: [0.0; 3],
                    classes: ClassCounts::default(),
                });
            }
            if let Some(s) = self.endpoints.get_mut(cell.stats as usize) {
                // Saturating: a count at u64::MAX stays there and the mean stays finite.
                let count = s.count.saturating_add(hit.count);
                for i in 0..3 {
                    s.mean[i] += (hit.sum[i] - hit.count as f64 * s.mean[i]) / count as f64;
                }
                s.count = count;
                add_counts(&mut s.classes, &hit.classes);
            }
        }
        Ok(())
    }

    fn prepare_ray(&self, origin: [f64; 3], p: [f64; 3], max_range_m: Option<f64>) -> Prepared {
        if !p.iter().all(|c| c.is_finite()) {
            return Prepared::Skipped;
        }
        let d = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
        let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let (end, hit) = match max_range_m {
            Some(r) if length.is_nan() || length > r => {
                let s = r / length;
                let s = if s.is_finite() { s } else { 0.0 };
                (
                    [
                        origin[0] + d[0] * s,
                        origin[1] + d[1] * s,
                        origin[2] + d[2] * s,
                    ],
                    false,
                )
            }
            _ => (p, true),
        };
        match self.key_of(end) {
            Some(key_end) => Prepared::Ray(Ray { end, key_end, hit }),
            None => Prepared::OutOfRange,
        }
    }

    /// The de-duplicated miss keys of all rays (excluding each ray's end voxel), sorted.
    /// The dense-bitset path of [`Self::miss_keys`] (the key box has `cells` cells).
    fn dense_miss_keys(
        &self,
        rays: &[(usize, Ray)],
        origin: [f64; 3],
        key_origin: VoxelKey,
        kbox: &KeyBox,
        cells: u64,
        chunk_len: usize,
    ) -> Vec<VoxelKey> {
        let vs = self.params.voxel_size_m;
        let words = cells.div_ceil(64) as usize;
        let strides = [
            (kbox.dims[1] * kbox.dims[2]) as i64,
            kbox.dims[2] as i64,
            1_i64,
        ];
        let bits = rays
            .par_chunks(chunk_len)
            .map(|chunk| {
                let mut bits = vec![0_u64; words];
                for (_, r) in chunk {
                    if r.hit {
                        // The end voxel is a hit and leaves the miss set later anyway,
                        // so the inclusive walk gives the same set.
                        let mut cursor = BitCursor {
                            index: kbox.index(key_origin) as i64,
                            strides,
                            bits: &mut bits,
                        };
                        let walked = ray::slab_walk_with(
                            origin,
                            r.end,
                            key_origin,
                            r.key_end,
                            vs,
                            &mut cursor,
                        );
                        if !walked {
                            ray::walk(origin, r.end, key_origin, r.key_end, vs, true, |k| {
                                set_bit(&mut bits, kbox, k);
                            });
                        }
                    } else {
                        ray::walk(origin, r.end, key_origin, r.key_end, vs, false, |k| {
                            set_bit(&mut bits, kbox, k);
                        });
                    }
                }
                bits
            })
            .reduce_with(|mut a, b| {
                a.par_iter_mut()
                    .with_min_len(1 << 14)
                    .zip(b.par_iter())
                    .for_each(|(x, y)| *x |= *y);
                a
            })
            .unwrap_or_default();
        bits.par_chunks(1 << 12)
            .enumerate()
            .flat_map_iter(|(c, chunk)| {
                let base = (c as u64) << 18;
                chunk.iter().enumerate().flat_map(move |(w, &word)| {
                    BitIter(word).map(move |b| kbox.key(base + ((w as u64) << 6) + b))
                })
            })
            .collect()
    }

    /// The de-duplicated miss keys of all rays (each ray's end voxel excluded), sorted: a dense
    /// bitset over the key box when it has at most `DENSE_MAX_CELLS` cells (bounded memory),
    /// hash sets otherwise. With `limit`, the hash-set walk stops as soon as the scan's distinct
    /// voxels exceed it (so its memory stays bounded by the limit) and fails.
    fn miss_keys(
        &self,
        rays: &[(usize, Ray)],
        origin: [f64; 3],
        key_origin: VoxelKey,
        kbox: &KeyBox,
        limit: Option<u64>,
    ) -> Result<Vec<VoxelKey>> {
        let vs = self.params.voxel_size_m;
        let n_chunks = rayon::current_num_threads().max(1);
        let chunk_len = rays.len().div_ceil(n_chunks).max(1);
        if let Some(cells) = kbox.cells().filter(|&c| c <= DENSE_MAX_CELLS) {
            return Ok(self.dense_miss_keys(rays, origin, key_origin, kbox, cells, chunk_len));
        }
        let limit = limit.map_or(usize::MAX, |l| usize::try_from(l).unwrap_or(usize::MAX));
        let too_many = |n: usize| NbvError::LimitExceeded {
            what: "the voxel map",
            needed: format!(
                "more than {n} voxels (the distinct voxels this scan's rays pass through, \
                 counted until the limit was passed)"
            ),
            limit: format!("max_voxels = {}", self.params.max_voxels),
            hint:
                "raise max_voxels, use a larger voxel_size_m or a max_range_m, or drop far points",
        };
        let sets: Vec<KeySet> = rays
            .par_chunks(chunk_len)
            .map(|chunk| {
                let mut set = KeySet::default();
                for (_, r) in chunk {
                    ray::walk(origin, r.end, key_origin, r.key_end, vs, false, |k| {
                        set.insert(k);
                    });
                    if set.len() > limit {
                        return Err(too_many(set.len()));
                    }
                }
                Ok(set)
            })
            .collect::<Result<_>>()?;
        let mut union: KeySet = KeySet::default();
        for set in sets {
            union.extend(set);
            if union.len() > limit {
                return Err(too_many(union.len()));
            }
        }
        let mut keys: Vec<VoxelKey> = union.into_iter().collect();
        keys.par_sort_unstable();
        Ok(keys)
    }
}

/// `keys` reordered by the hash-table bucket they hash to in a table of `capacity` (a counting
/// sort on the bucket index's top bits), so that inserting them walks the table's memory nearly
/// in order instead of missing the cache on every key. Only the speed depends on this order:
/// each key is updated once per scan, so the map's content does not.
pub(super) fn hash_ordered(keys: &[VoxelKey], capacity: usize) -> Vec<VoxelKey> {
    // hashbrown has a power of two buckets with capacity = 7/8 of them; its bucket index is
    // the low bits of the hash.
    let buckets = (capacity.max(1) * 8 / 7).next_power_of_two();
    let bucket_bits = buckets.trailing_zeros();
    let bin_bits = bucket_bits.min(12);
    let n_bins = 1_usize << bin_bits;
    let mask = (buckets - 1) as u64;
    let build = BuildHasherDefault::<KeyHasher>::default();
    let bins: Vec<u16> = keys
        .par_iter()
        .with_min_len(1 << 14)
        .map(|k| ((build.hash_one(k) & mask) >> (bucket_bits - bin_bits)) as u16)
        .collect();
    let mut starts = vec![0_usize; n_bins + 1];
    for &b in &bins {
        if let Some(c) = starts.get_mut(usize::from(b) + 1) {
            *c += 1;
        }
    }
    for i in 1..starts.len() {
        starts[i] += starts[i - 1];
    }
    let mut out = vec![[0_i32; 3]; keys.len()];
    for (&b, &k) in bins.iter().zip(keys) {
        if let Some(pos) = starts.get_mut(usize::from(b)) {
            if let Some(slot) = out.get_mut(*pos) {
                *slot = k;
            }
            *pos += 1;
        }
    }
    out
}

/// The key box of `rays`' ends and `origin`, and the sum of their path lengths.
fn bounds_of(rays: &[(usize, Ray)], origin: VoxelKey) -> (KeyBox, u64) {
    let (mut lo, mut hi) = (origin, origin);
    let mut path_sum = 0_u64;
    for (_, r) in rays {
        for i in 0..3 {
            lo[i] = lo[i].min(r.key_end[i]);
            hi[i] = hi[i].max(r.key_end[i]);
        }
        path_sum = path_sum.saturating_add(ray::voxels_on_path(origin, r.key_end));
    }
    let kbox = KeyBox {
        min: lo,
        dims: [0, 1, 2].map(|i| (i64::from(hi[i]) - i64::from(lo[i]) + 1) as u64),
    };
    (kbox, path_sum)
}

/// `misses` minus the hit keys; both sorted.
fn subtract_sorted(misses: Vec<VoxelKey>, hits: &[HitGroup]) -> Vec<VoxelKey> {
    if hits.is_empty() {
        return misses;
    }
    let mut j = 0;
    misses
        .into_iter()
        .filter(|k| {
            while j < hits.len() && hits[j].key < *k {
                j += 1;
            }
            !(j < hits.len() && hits[j].key == *k)
        })
        .collect()
}

/// Checks that `labels` has one class id below [`N_CLASSES`] per point.
fn check_labels(labels: &[Label], n_points: usize) -> Result<()> {
    if labels.len() != n_points {
        return Err(NbvError::invalid(
            "labels",
            format!(
                "must have one class id per row of points_in_world ({n_points}), got {}",
                labels.len()
            ),
        ));
    }
    if let Some((row, &bad)) = labels
        .iter()
        .enumerate()
        .find(|(_, &c)| usize::from(c) >= N_CLASSES)
    {
        return Err(NbvError::invalid(
            "labels",
            format!(
                "row {row} = {bad} is not a class id; class ids are 0..{} (0 other, 1 apple)",
                N_CLASSES - 1
            ),
        ));
    }
    Ok(())
}
