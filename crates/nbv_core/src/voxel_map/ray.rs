//! Amanatides–Woo voxel traversal (3-D DDA) on the map's integer grid.
//!
//! The traversal walks from the voxel that contains the segment's start to the voxel that contains
//! its end, stepping one face-adjacent voxel at a time along the axis whose next voxel boundary
//! the segment crosses first. It takes exactly `|Δk_x| + |Δk_y| + |Δk_z|` steps (the Manhattan
//! distance between the two keys) and never steps an axis past the end key, so it always ends in
//! the end voxel, visits every voxel once and never loops, whatever rounding does to the boundary
//! distances. Ties (a segment through an edge or a corner) step the highest axis first, as
//! OctoMap's `computeRayKeys` does.

// "OctoMap" is a name, not code.
#![allow(clippy::doc_markdown)]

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
    #![allow(clippy::unwrap_used)]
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

/// The traversal the map uses: [`slab_walk`], minus the end voxel unless `include_end`.
pub(crate) fn walk(
    start: [f64; 3],
    end: [f64; 3],
    key_start: VoxelKey,
    key_end: VoxelKey,
    voxel_size: f64,
    include_end: bool,
    mut visit: impl FnMut(VoxelKey),
) {
    if include_end {
        slab_walk(start, end, key_start, key_end, voxel_size, visit);
    } else {
        // The end voxel is visited exactly once, last.
        slab_walk(start, end, key_start, key_end, voxel_size, |k| {
            if k != key_end {
                visit(k);
            }
        });
    }
}

/// Calls `mark` (in order along the segment) for every voxel the segment passes through from
/// `key_start` to `key_end`, both included, walking slab by slab along the dominant axis.
///
/// This is Amanatides–Woo reorganised: within one slab of the dominant axis the two other keys
/// change by at most one each, so the keys at the slab's exit come from two floor operations and
/// only the order of the (at most two) crossings inside the slab needs a comparison, instead of
/// one unpredictable three-way branch per voxel. It visits the same voxels in the same order as
/// [`traverse`] (a unit test checks this on random segments) except where the segment passes
/// exactly through a voxel edge or corner, where either order is a valid traversal. The keys on
/// the two other axes are clamped to stay monotone between the start and end keys, so the
/// visited voxels always form a face-connected chain from `key_start` to `key_end`, each once.
pub(crate) fn slab_walk(
    start: [f64; 3],
    end: [f64; 3],
    key_start: VoxelKey,
    key_end: VoxelKey,
    voxel_size: f64,
    mark: impl FnMut(VoxelKey),
) {
    let mut cursor = KeyCursor {
        key: key_start,
        f: mark,
    };
    if !slab_walk_with(start, end, key_start, key_end, voxel_size, &mut cursor) {
        traverse(start, end, key_start, key_end, voxel_size, true, cursor.f);
    }
}

/// Follows the walk of [`slab_walk_with`]: `visit` is called on the current voxel, `step`
/// moves the current voxel by `dir` (±1) along `axis`.
pub(crate) trait Cursor {
    /// The current voxel is on the path.
    fn visit(&mut self);
    /// Move the current voxel one step.
    fn step(&mut self, axis: usize, dir: i32);
}

struct KeyCursor<F> {
    key: VoxelKey,
    f: F,
}

impl<F: FnMut(VoxelKey)> Cursor for KeyCursor<F> {
    #[inline]
    fn visit(&mut self) {
        (self.f)(self.key);
    }

    #[inline]
    fn step(&mut self, axis: usize, dir: i32) {
        if let Some(k) = self.key.get_mut(axis) {
            *k += dir;
        }
    }
}

/// `floor(x)` as an integer without a libm call (x86-64's baseline has no `roundsd`); exact for
/// `|x| < 2^62`, which the callers' clamping ranges are meant to guarantee (NaN gives 0, then
/// clamped); beyond that it saturates at `i64::MIN` / `i64::MAX` instead of wrapping (found by
/// the `insert_scan` fuzz target).
///
/// The walk calls it twice per slab, so the common case `|x| < 2^31 - 2^10` avoids the
/// saturating conversions: adding 1.5 * 2^52 rounds `x` to the nearest integer (ties to even),
/// which then sits in the low bits of the sum's mantissa, and subtracting the constant again
/// gives that integer exactly as an `f64` to compare with `x`. The result is the same
/// ([`floor_i64_saturating`] does the rest; a test compares the two).
#[inline]
pub(super) fn floor_i64(x: f64) -> i64 {
    /// 1.5 * 2^52: the sum with any |x| < 2^51 lies in [2^52, 2^53), where the ulp is 1.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    if x.abs() < 2_147_482_624.0 {
        let y = x + ROUND;
        // The low 32 bits of the mantissa hold round(x) in two's complement.
        let rounded = i64::from(y.to_bits() as u32 as i32);
        rounded - i64::from((y - ROUND) > x)
    } else {
        floor_i64_saturating(x)
    }
}

/// [`floor_i64`] by saturating conversion, for any `x`.
#[inline]
fn floor_i64_saturating(x: f64) -> i64 {
    let t = x as i64;
    t.saturating_sub(i64::from((t as f64) > x))
}

/// The slab walk on an abstract cursor (starting at `key_start`); returns `false` without
/// visiting anything when keys and coordinates disagree along the dominant axis (rounding at a
/// boundary), in which case the caller takes the exact DDA.
#[inline]
pub(crate) fn slab_walk_with(
    start: [f64; 3],
    end: [f64; 3],
    key_start: VoxelKey,
    key_end: VoxelKey,
    voxel_size: f64,
    cursor: &mut impl Cursor,
) -> bool {
    let d = [end[0] - start[0], end[1] - start[1], end[2] - start[2]];
    let ad = d.map(f64::abs);
    let a = if ad[0] >= ad[1] {
        if ad[0] >= ad[2] {
            0
        } else {
            2
        }
    } else if ad[1] >= ad[2] {
        1
    } else {
        2
    };
    let (b, c) = match a {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let n_slabs = (i64::from(key_end[a]) - i64::from(key_start[a])).unsigned_abs();
    if n_slabs > 0 && (d[a] == 0.0 || (d[a] > 0.0) != (key_end[a] > key_start[a])) {
        return false;
    }
    let step_a: i32 = if key_end[a] >= key_start[a] { 1 } else { -1 };
    let step_b: i32 = if key_end[b] >= key_start[b] { 1 } else { -1 };
    let step_c: i32 = if key_end[c] >= key_start[c] { 1 } else { -1 };
    let inv_da = if d[a] == 0.0 { 0.0 } else { 1.0 / d[a] };
    let inv_vs = 1.0 / voxel_size;
    // Along b and c in voxel units: the position at the exit boundary of slab i is
    // (start + s_i d) / vs with s_i = s_0 + i ds, the boundary's fraction of the segment; it is
    // computed from i each time (no running sum, so no rounding builds up along the ray).
    let s0 = (f64::from(key_start[a] + i32::from(step_a > 0)) * voxel_size - start[a]) * inv_da;
    let ds = voxel_size * inv_da.abs();
    let (db, dc) = (d[b] * inv_vs, d[c] * inv_vs);
    let (b0, c0) = (start[b] * inv_vs + s0 * db, start[c] * inv_vs + s0 * dc);
    let (db_slab, dc_slab) = (ds * db, ds * dc);
    let (kb_end, kc_end) = (i64::from(key_end[b]), i64::from(key_end[c]));
    // The current key as three scalars (an array indexed by the runtime axes a, b, c would
    // live in memory, its loads and stores on the walk's dependency chain).
    let (mut kb, mut kc) = (key_start[b], key_start[c]);
    let mut slab = 0.0_f64;
    for i in 0..=n_slabs {
        let (kb_out, kc_out) = if i == n_slabs {
            (key_end[b], key_end[c])
        } else {
            let raw_b = floor_i64(b0 + slab * db_slab);
            let raw_c = floor_i64(c0 + slab * dc_slab);
            slab += 1.0;
            // Clamp to the monotone range from the current key to the end key.
            let (kb_now, kc_now) = (i64::from(kb), i64::from(kc));
            // (max then min: `clamp` without its bounds assertion; the bounds are ordered.)
            let out_b = if step_b > 0 {
                raw_b.max(kb_now).min(kb_end.max(kb_now))
            } else {
                raw_b.max(kb_end.min(kb_now)).min(kb_now)
            };
            let out_c = if step_c > 0 {
                raw_c.max(kc_now).min(kc_end.max(kc_now))
            } else {
                raw_c.max(kc_end.min(kc_now)).min(kc_now)
            };
            (out_b as i32, out_c as i32)
        };
        cursor.visit();
        // Inside the slab to (kb_out, kc_out): the dominant axis moves at least as fast as the
        // others, so each of them steps at most once here, except through rounding at the
        // ends (then the general loop below).
        let (move_b, move_c) = (kb != kb_out, kc != kc_out);
        // one step along b (or else c), then the voxel there is on the path
        let mut step_minor = |on_b: bool, kb: &mut i32, kc: &mut i32| {
            if on_b {
                *kb += step_b;
                cursor.step(b, step_b);
            } else {
                *kc += step_c;
                cursor.step(c, step_c);
            }
            cursor.visit();
        };
        if move_b | move_c {
            let single = (kb_out - kb).unsigned_abs() <= 1 && (kc_out - kc).unsigned_abs() <= 1;
            if single && !(move_b & move_c) {
                step_minor(move_b, &mut kb, &mut kc);
            } else {
                // Cross whichever boundary comes first.
                while kb != kb_out || kc != kc_out {
                    let step_on_b = if kb == kb_out {
                        false
                    } else if kc == kc_out {
                        true
                    } else {
                        let sb =
                            (f64::from(kb + i32::from(step_b > 0)) * voxel_size - start[b]) / d[b];
                        let sc =
                            (f64::from(kc + i32::from(step_c > 0)) * voxel_size - start[c]) / d[c];
                        sb < sc
                    };
                    step_minor(step_on_b, &mut kb, &mut kc);
                }
            }
        }
        if i < n_slabs {
            cursor.step(a, step_a);
        }
    }
    true
}

/// Zeros, NaN, infinities and the extreme finite values: inputs every numeric edge test tries.
#[cfg(test)]
pub(super) const SPECIAL_F64: [f64; 9] = [
    0.0,
    -0.0,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MAX,
    f64::MIN,
    f64::MIN_POSITIVE,
    -f64::MIN_POSITIVE,
];

#[cfg(test)]
mod slab_tests {
    use super::*;
    use proptest::prelude::*;

    fn key(p: [f64; 3], vs: f64) -> VoxelKey {
        p.map(|c| (c / vs).floor() as i32)
    }

    /// The fast path of `floor_i64` agrees with the saturating conversion everywhere: near
    /// integers and halves (ties), around the fast path's bound, and for any bit pattern.
    #[test]
    fn floor_fast_path_equals_the_saturating_floor() {
        let mut xs = SPECIAL_F64.to_vec();
        xs.extend([1e300, -1e300]);
        for k in [
            0_i64,
            1,
            2,
            3,
            7,
            100,
            12_345,
            1 << 20,
            1 << 30,
            (1 << 31) - 1,
            1 << 31,
        ] {
            for sign in [1.0, -1.0] {
                let k = sign * k as f64;
                for off in [0.0, 0.5, 0.25, 0.75, 1e-9, -1e-9, 1.0, -1.0, -0.5] {
                    let x = k + off;
                    xs.extend([x, x.next_up(), x.next_down()]);
                }
            }
        }
        for bound in [
            2_147_482_624.0_f64,
            2_147_483_648.0,
            2_251_799_813_685_248.0,
        ] {
            for sign in [1.0, -1.0] {
                let x = sign * bound;
                xs.extend([x, x.next_up(), x.next_down(), x + 0.5, x - 0.5]);
            }
        }
        for x in xs {
            assert_eq!(floor_i64(x), floor_i64_saturating(x), "x = {x:e}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn floor_agrees_for_any_bits(bits in any::<u64>(), small in -3.0e9_f64..3.0e9) {
            let x = f64::from_bits(bits);
            prop_assert_eq!(floor_i64(x), floor_i64_saturating(x));
            prop_assert_eq!(floor_i64(small), floor_i64_saturating(small));
            let half = small.round() + 0.5;
            prop_assert_eq!(floor_i64(half), floor_i64_saturating(half));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn slab_marking_visits_the_same_voxels_as_the_dda(
            a in prop::array::uniform3(-2.0_f64..2.0),
            b in prop::array::uniform3(-2.0_f64..2.0),
            vs in 0.003_f64..0.2,
        ) {
            let (ka, kb) = (key(a, vs), key(b, vs));
            let mut dda = Vec::new();
            traverse(a, b, ka, kb, vs, true, |k| dda.push(k));
            let mut slabs = Vec::new();
            slab_walk(a, b, ka, kb, vs, |k| slabs.push(k));
            prop_assert_eq!(slabs, dda);
        }
    }
}
