//! Amanatides–Woo voxel traversal (3-D DDA) on the map's integer grid.
//!
//! The traversal walks from the voxel that contains the segment's start to the voxel that contains
//! its end, stepping one face-adjacent voxel at a time along the axis whose next voxel boundary
//! the segment crosses first. It takes exactly `|Δk_x| + |Δk_y| + |Δk_z|` steps (the Manhattan
//! distance between the two keys) and never steps an axis past the end key, so it always ends in
//! the end voxel, visits every voxel once and never loops, whatever rounding does to the boundary
//! distances. Ties (a segment through an edge or a corner) step the highest axis first, as
//! OctoMap's `computeRayKeys` does.

use super::VoxelKey;

/// Number of voxels from `start` to `end` inclusive along any face-connected monotone path:
/// the Manhattan distance between the keys plus one.
pub(crate) fn voxels_on_path(start: VoxelKey, end: VoxelKey) -> u64 {
    (0..3)
        .map(|i| (i64::from(end[i]) - i64::from(start[i])).unsigned_abs())
        .sum::<u64>()
        + 1
}

/// Calls `visit` for every voxel the segment from `start` (in voxel `key_start`) to `end` (in
/// voxel `key_end`) passes through, in order, from `key_start` up to but excluding `key_end`; then,
/// when `include_end`, for `key_end` too.
///
/// The keys must be `floor(coordinate / voxel_size)` of the two points and lie in the map's key
/// range (the caller checks both); the coordinates only steer the choice of axis.
pub(crate) fn traverse(
    start: [f64; 3],
    end: [f64; 3],
    key_start: VoxelKey,
    key_end: VoxelKey,
    voxel_size: f64,
    include_end: bool,
    mut visit: impl FnMut(VoxelKey),
) {
    let mut key = key_start;
    let mut remaining = [0_u64; 3];
    let mut step = [0_i32; 3];
    let mut t_max = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    for i in 0..3 {
        let diff = i64::from(key_end[i]) - i64::from(key_start[i]);
        if diff == 0 {
            continue;
        }
        remaining[i] = diff.unsigned_abs();
        step[i] = if diff > 0 { 1 } else { -1 };
        let d = end[i] - start[i];
        if d != 0.0 && (d > 0.0) == (diff > 0) {
            // The boundary the segment crosses to leave the current voxel along axis i.
            let boundary = f64::from(key_start[i] + i32::from(diff > 0)) * voxel_size;
            t_max[i] = ((boundary - start[i]) / d).max(0.0);
            t_delta[i] = voxel_size / d.abs();
        } else {
            // Keys and coordinates disagree (rounding at a boundary): step this axis first.
            t_max[i] = 0.0;
            t_delta[i] = 0.0;
        }
    }
    let total: u64 = remaining.iter().sum();
    for _ in 0..total {
        visit(key);
        let mut axis = usize::MAX;
        let mut best = f64::INFINITY;
        for i in 0..3 {
            if remaining[i] > 0 && (axis == usize::MAX || t_max[i] <= best) {
                axis = i;
                best = t_max[i];
            }
        }
        if axis == usize::MAX {
            break; // unreachable: `total` counts the remaining steps
        }
        key[axis] += step[axis];
        remaining[axis] -= 1;
        t_max[axis] += t_delta[axis];
    }
    if include_end {
        visit(key);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(p: [f64; 3], vs: f64) -> VoxelKey {
        [
            (p[0] / vs).floor() as i32,
            (p[1] / vs).floor() as i32,
            (p[2] / vs).floor() as i32,
        ]
    }

    fn collect(a: [f64; 3], b: [f64; 3], vs: f64, include_end: bool) -> Vec<VoxelKey> {
        let mut out = Vec::new();
        traverse(a, b, key(a, vs), key(b, vs), vs, include_end, |k| {
            out.push(k);
        });
        out
    }

    #[test]
    fn axis_aligned_ray_visits_each_voxel_between_the_ends() {
        let v = collect([0.05, 0.05, 0.05], [0.45, 0.05, 0.05], 0.1, false);
        assert_eq!(v, vec![[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]);
        let v = collect([0.05, 0.05, 0.05], [-0.25, 0.05, 0.05], 0.1, true);
        assert_eq!(v, vec![[0, 0, 0], [-1, 0, 0], [-2, 0, 0], [-3, 0, 0]]);
    }

    #[test]
    fn diagonal_ray_takes_manhattan_steps_and_ends_in_the_end_voxel() {
        let a = [0.01, 0.02, 0.03];
        let b = [0.93, -0.41, 0.57];
        let v = collect(a, b, 0.1, true);
        assert_eq!(v.len() as u64, voxels_on_path(key(a, 0.1), key(b, 0.1)));
        assert_eq!(v.first(), Some(&key(a, 0.1)));
        assert_eq!(v.last(), Some(&key(b, 0.1)));
    }

    #[test]
    fn same_voxel_visits_nothing_unless_the_end_is_included() {
        assert!(collect([0.01, 0.01, 0.01], [0.02, 0.02, 0.02], 0.1, false).is_empty());
        assert_eq!(
            collect([0.01, 0.01, 0.01], [0.02, 0.02, 0.02], 0.1, true),
            vec![[0, 0, 0]]
        );
    }

    #[test]
    fn the_voxels_visited_are_the_ones_the_segment_passes_through() {
        // A dense sampling of the segment must land only in visited voxels.
        let a = [0.013, -0.27, 0.4];
        let b = [-0.61, 0.33, 0.052];
        let vs = 0.037;
        let v = collect(a, b, vs, true);
        for s in 0..=10_000 {
            let t = f64::from(s) / 10_000.0;
            let p = [
                a[0] + t * (b[0] - a[0]),
                a[1] + t * (b[1] - a[1]),
                a[2] + t * (b[2] - a[2]),
            ];
            assert!(v.contains(&key(p, vs)), "sample {p:?} not in the traversal");
        }
    }
}
