//! Grouping of a scan's endpoints by voxel: the hit groups and the rays of the grouped mode.

use rayon::prelude::*;

use super::labels::{add_counts, ClassCounts, Label};
use super::ray::floor_i64;
use super::update::Ray;
use super::{key_of_point, VoxelKey, KEY_LIMIT};

/// One voxel's hits in one scan.
#[derive(Debug, Clone, Copy)]
pub(super) struct HitGroup {
    pub(super) key: VoxelKey,
    pub(super) count: u64,
    pub(super) sum: [f64; 3],
    /// The hits counted per class.
    pub(super) classes: ClassCounts,
}

/// The class of a row: its label, or 0 for an unlabelled scan. Labels are checked before.
#[inline]
fn class_index(labels: Option<&[Label]>, row: usize) -> usize {
    labels
        .and_then(|l| l.get(row))
        .map_or(0, |&c| usize::from(c))
}

#[inline]
fn count_class(classes: &mut ClassCounts, class: usize, n: u32) {
    if let Some(c) = classes.get_mut(class) {
        *c = c.saturating_add(n);
    }
}

/// The hit groups of [`RayMode::PerPoint`](super::RayMode::PerPoint): rows sorted by (key, row).
pub(super) fn group_hits(
    sorted_rows: &[(VoxelKey, usize)],
    points: &[[f64; 3]],
    labels: Option<&[Label]>,
) -> Vec<HitGroup> {
    let mut out: Vec<HitGroup> = Vec::new();
    for &(key, row) in sorted_rows {
        let p = points.get(row).copied().unwrap_or([0.0; 3]);
        let class = class_index(labels, row);
        match out.last_mut() {
            Some(g) if g.key == key => {
                g.count += 1;
                for (s, c) in g.sum.iter_mut().zip(p) {
                    *s += c;
                }
                count_class(&mut g.classes, class, 1);
            }
            _ => {
                let mut classes = ClassCounts::default();
                count_class(&mut classes, class, 1);
                out.push(HitGroup {
                    key,
                    count: 1,
                    sum: p,
                    classes,
                });
            }
        }
    }
    out
}

/// [`RayMode::Grouped`](super::RayMode::Grouped): the hit groups (one per hit voxel, in key order, endpoints summed
/// in order of (cell, row) within the voxel) and the rays to cast. The effective ends of `rays`
/// (endpoints, or cut points of truncated rays, kept apart) are grouped by voxel and, within it,
/// by the half of the voxel they fall in along each axis other than the ray's dominant one (a
/// quarter of the voxel; cells along the ray would give nearly the same ray). One ray is cast to
/// the mean of each group, its end key being the group's voxel. Groups are sorted by (kind,
/// voxel key, cell) and each carries its smallest row (for error messages): nothing depends on
/// the number of threads.
///
/// With `per_voxel` ([`RayMode::PerVoxel`](super::RayMode::PerVoxel), OctoMap's discretize
/// rule) a group is the whole voxel and its ray is aimed at the voxel's centre; a truncated
/// ray is grouped by the voxel of its raw point (`PerVoxel::points`, by row) and its ray is
/// aimed at that voxel's centre and cut at `PerVoxel::max_range_m`, as OctoMap discretizes
/// before it cuts (where the raw point's key is out of range, by its cut point's voxel).
pub(super) fn discretize(
    rays: &[(usize, Ray)],
    origin: [f64; 3],
    voxel_size: f64,
    labels: Option<&[Label]>,
    per_voxel: Option<PerVoxel<'_>>,
) -> (Vec<HitGroup>, Vec<(usize, Ray)>) {
    let whole_voxels = per_voxel.is_some();
    let key_of_group = |row: usize, r: &Ray| group_key(per_voxel, voxel_size, row, r);
    let inv2 = 2.0 / voxel_size;
    let bias = i64::from(KEY_LIMIT);
    // Sort key: truncated flag (bit 99), key + 2^30 per axis (32 bits each: |key| <= 2^30, so
    // the biased key is in 0..=2^31, one value more than 31 bits hold), cell (3 bits); with
    // the position, the rows stay in order within a group.
    let mut items: Vec<(u128, usize)> = rays
        .par_iter()
        .enumerate()
        .with_min_len(4096)
        .map(|(j, &(row, r))| {
            let d = [0, 1, 2].map(|i| (r.end[i] - origin[i]).abs());
            let dominant = if d[0] >= d[1] && d[0] >= d[2] {
                0
            } else if d[1] >= d[2] {
                1
            } else {
                2
            };
            let mut cell = 0_u128;
            let mut packed = u128::from(!r.hit);
            for (i, &k) in key_of_group(row, &r).iter().enumerate() {
                // floor(2 p / vs) - 2 key is 0 or 1: which half of the voxel the point is in
                // (floor_i64: no libm call, the same integer).
                let half = floor_i64(r.end[i] * inv2) - 2 * i64::from(r.key_end[i]);
                cell |= u128::from(!whole_voxels && i != dominant && half >= 1) << i;
                packed = (packed << 32) | u128::from((i64::from(k) + bias) as u32);
            }
            // Positions in `rays` follow the rows.
            ((packed << 3) | cell, j)
        })
        .collect();
    // A stable sort (a merge sort that uses the runs of a depth image's row order; faster here
    // than an unstable sort of the distinct (group, position) pairs).
    items.par_sort_by_key(|&(k, _)| k);
    let mut hits: Vec<HitGroup> = Vec::new();
    let mut cast: Vec<(usize, Ray)> = Vec::new();
    let mut start = 0_usize;
    while let Some(&(group, first)) = items.get(start) {
        let Some(&(row, first_ray)) = rays.get(first) else {
            break;
        };
        let mut sum = [0.0_f64; 3];
        let mut n = 0_usize;
        let mut classes = ClassCounts::default();
        for &(g2, j) in items.get(start..).unwrap_or_default() {
            if g2 != group {
                break;
            }
            if let Some(&(row_j, ray)) = rays.get(j) {
                for (s, c) in sum.iter_mut().zip(ray.end) {
                    *s += c;
                }
                if labels.is_some() {
                    count_class(&mut classes, class_index(labels, row_j), 1);
                }
            }
            n += 1;
        }
        start += n;
        if labels.is_none() {
            classes[0] = u32::try_from(n).unwrap_or(u32::MAX);
        }
        let key = first_ray.key_end;
        if first_ray.hit {
            // Hit ends are the raw endpoints.
            match hits.last_mut() {
                Some(h) if h.key == key => {
                    h.count += n as u64;
                    for (a, b) in h.sum.iter_mut().zip(sum) {
                        *a += b;
                    }
                    add_counts(&mut h.classes, &classes);
                }
                _ => hits.push(HitGroup {
                    key,
                    count: n as u64,
                    sum,
                    classes,
                }),
            }
        }
        let ray = match per_voxel {
            None => Ray {
                end: sum.map(|s| s / n as f64),
                key_end: key,
                hit: first_ray.hit,
            },
            Some(pv) => per_voxel_ray(
                key_of_group(row, &first_ray),
                &first_ray,
                origin,
                voxel_size,
                pv.max_range_m,
            ),
        };
        cast.push((row, ray));
    }
    (hits, cast)
}

/// What the per-voxel rule of [`discretize`] needs besides the rays: the raw points (by row)
/// and the maximum range the rays were cut at.
#[derive(Debug, Clone, Copy)]
pub(super) struct PerVoxel<'a> {
    pub(super) points: &'a [[f64; 3]],
    pub(super) max_range_m: Option<f64>,
}

/// The voxel a ray is grouped by in [`discretize`]: its end's, or for a truncated ray of the
/// per-voxel rule its raw point's (its end's when that key is out of range).
fn group_key(per_voxel: Option<PerVoxel<'_>>, voxel_size: f64, row: usize, r: &Ray) -> VoxelKey {
    match per_voxel {
        Some(pv) if !r.hit => pv
            .points
            .get(row)
            .and_then(|&p| key_of_point(p, voxel_size))
            .unwrap_or(r.key_end),
        _ => r.key_end,
    }
}

/// The ray of the per-voxel rule for the group of voxel `key` whose first ray is `first`: to
/// the voxel's centre for hits; for truncated rays aimed at the centre of the raw points'
/// voxel and cut at `max_range_m` (a miss ray: its end voxel is not marked), or `first` when
/// that centre is within the range (a voxel that straddles the range: OctoMap would mark the
/// centre occupied, this map has no raw hit there) or the cut point's key is out of range.
fn per_voxel_ray(
    key: VoxelKey,
    first: &Ray,
    origin: [f64; 3],
    voxel_size: f64,
    max_range_m: Option<f64>,
) -> Ray {
    let centre = key.map(|k| (f64::from(k) + 0.5) * voxel_size);
    if first.hit {
        return Ray {
            end: centre,
            key_end: key,
            hit: true,
        };
    }
    let d = [0, 1, 2].map(|i| centre[i] - origin[i]);
    let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let cut = max_range_m
        .filter(|&r| length > r)
        .map(|r| [0, 1, 2].map(|i| origin[i] + d[i] * (r / length)));
    match cut.and_then(|end| key_of_point(end, voxel_size).map(|k| (end, k))) {
        Some((end, key_end)) => Ray {
            end,
            key_end,
            hit: false,
        },
        None => *first,
    }
}
