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
#[inline]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    t.saturating_sub(i64::from((t as f64) > x))
}

/// The per-ray constants of the slab walk: the dominant axis `a`, the two others `b` and `c`,
/// the steps along each and the scaled direction. One home for the arithmetic of
/// [`slab_walk_with`] and [`mark_slab_walk`], so the two visit exactly the same voxels.
struct Slabs {
    a: usize,
    b: usize,
    c: usize,
    /// Slabs along `a` before the end key's slab.
    n: u64,
    step_a: i32,
    step_b: i32,
    step_c: i32,
    d: [f64; 3],
    inv_da: f64,
    sb0: f64,
    sc0: f64,
    db: f64,
    dc: f64,
}

impl Slabs {
    /// The walk's constants, or `None` when keys and coordinates disagree along the dominant
    /// axis (rounding at a boundary): then the caller takes the exact DDA.
    #[inline]
    fn new(
        start: [f64; 3],
        end: [f64; 3],
        key_start: VoxelKey,
        key_end: VoxelKey,
        voxel_size: f64,
    ) -> Option<Self> {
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
            return None;
        }
        let inv_vs = 1.0 / voxel_size;
        Some(Self {
            a,
            b,
            c,
            n: n_slabs,
            step_a: if key_end[a] >= key_start[a] { 1 } else { -1 },
            step_b: if key_end[b] >= key_start[b] { 1 } else { -1 },
            step_c: if key_end[c] >= key_start[c] { 1 } else { -1 },
            d,
            inv_da: if d[a] == 0.0 { 0.0 } else { 1.0 / d[a] },
            // Along b and c in voxel units: position at the slab boundary s is (start + s d) / vs.
            sb0: start[b] * inv_vs,
            sc0: start[c] * inv_vs,
            db: d[b] * inv_vs,
            dc: d[c] * inv_vs,
        })
    }

    /// The segment's parameter at the far boundary of slab `ka` (not the last slab).
    #[inline]
    fn s_at(&self, start: [f64; 3], voxel_size: f64, ka: i32) -> f64 {
        let boundary = f64::from(ka + i32::from(self.step_a > 0)) * voxel_size;
        (boundary - start[self.a]) * self.inv_da
    }

    /// The key along lateral axis `lat` (0 = b, 1 = c) where the segment leaves the slab of
    /// parameter `s` (from [`Self::s_at`]), from the current key `k_now`: clamped to the
    /// monotone range from `k_now` to the end key `k_end`.
    #[inline]
    fn exit_key(&self, lat: usize, s: f64, k_now: i32, k_end: i32) -> i32 {
        let (p0, dp, step) = if lat == 0 {
            (self.sb0, self.db, self.step_b)
        } else {
            (self.sc0, self.dc, self.step_c)
        };
        let k = floor_i64(p0 + s * dp);
        let (k_now, k_end) = (i64::from(k_now), i64::from(k_end));
        let k = if step > 0 {
            k.clamp(k_now, k_end.max(k_now))
        } else {
            k.clamp(k_end.min(k_now), k_now)
        };
        k as i32
    }

    /// The keys along b and c where the segment leaves the slab `ka` (not the last one), from
    /// the current keys `(kb_now, kc_now)`: clamped to the monotone range up to the end key.
    #[inline]
    fn exit_keys(
        &self,
        start: [f64; 3],
        key_end: VoxelKey,
        voxel_size: f64,
        ka: i32,
        kb_now: i32,
        kc_now: i32,
    ) -> (i32, i32) {
        let s = self.s_at(start, voxel_size, ka);
        (
            self.exit_key(0, s, kb_now, key_end[self.b]),
            self.exit_key(1, s, kc_now, key_end[self.c]),
        )
    }

    /// Per lateral axis, `(g0, g1)` such that `ceil(g0 + g1 * t)` is (up to rounding) the
    /// first slab whose far boundary lies past the point where the segment's coordinate along
    /// that axis, in voxel units, reaches `t`: where [`Self::next_change`] looks first.
    fn guess_lines(
        &self,
        start: [f64; 3],
        key_start: VoxelKey,
        voxel_size: f64,
    ) -> [(f64, f64); 2] {
        let off = f64::from(i32::from(self.step_a > 0));
        let step_a = f64::from(self.step_a);
        let ka0 = f64::from(key_start[self.a]);
        [(self.sb0, self.db), (self.sc0, self.dc)].map(|(p0, dp)| {
            // Slab i has its far boundary at the segment parameter s = (t - p0) / dp, i.e. at
            // (start_a + s d_a) / vs - off - ka0 slabs from the first (times step_a).
            let r = self.d[self.a] / (dp * voxel_size);
            let g0 = (start[self.a] / voxel_size - p0 * r - off - ka0) * step_a;
            (g0, r * step_a)
        })
    }

    /// The first slab index `i` in `from..n` (slab key `key_start[a] + i * step_a`) whose
    /// exit key along lateral axis `lat` differs from the current key `k_now`, or `n` when
    /// there is none.
    ///
    /// Exact without evaluating every slab: each step of the exit-key arithmetic (an integer
    /// converted to `f64`, IEEE `+ - *` with one fixed operand, floor) is monotone, so the raw
    /// exit keys are monotone in the slab index; clamped from `k_now` towards the end key they
    /// either move away from `k_now` monotonically (the segment runs towards the end key along
    /// `lat`), so one slab with the exit key `k_now` proves every earlier one has it too, or
    /// (it runs the other way, a rounding case, or does not move) stay at their first value.
    /// A straight-line prediction picks the first slab to test and a binary search between
    /// the tested slabs finishes; a good prediction costs two evaluations.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn next_change(
        &self,
        start: [f64; 3],
        key_start: VoxelKey,
        key_end: VoxelKey,
        voxel_size: f64,
        guess_line: &[(f64, f64); 2],
        lat: usize,
        from: u64,
        k_now: i32,
    ) -> u64 {
        let n = self.n;
        if from >= n {
            return n;
        }
        let (axis, dp, step) = if lat == 0 {
            (self.b, self.db, self.step_b)
        } else {
            (self.c, self.dc, self.step_c)
        };
        let k_end = key_end[axis];
        if k_now == k_end {
            return n; // clamped at the end key from here on
        }
        let ka0 = key_start[self.a];
        let ka_of = |i: u64| ka0 + (i as i32) * self.step_a;
        let differs = |i: u64| {
            let s = self.s_at(start, voxel_size, ka_of(i));
            self.exit_key(lat, s, k_now, k_end) != k_now
        };
        let towards = (dp > 0.0 && step > 0) || (dp < 0.0 && step < 0);
        if !towards {
            return if differs(from) { from } else { n };
        }
        // Invariant: slabs from..=lo (none when lo == from - 1) keep k_now, slab hi differs
        // (hi == n: no slab known to differ). Offsets by one avoid a negative lo.
        let (mut lo1, mut hi) = (from, n); // lo1 = lo + 1
                                           // The slab where the straight line crosses the next key boundary along `lat`.
        let threshold = f64::from(k_now) + f64::from(i32::from(step > 0));
        let (ga, gb) = guess_line[lat];
        let guess = -floor_i64(-(ga + gb * threshold));
        let guess = (guess.max(from as i64) as u64).min(n - 1);
        // Test the guess and its neighbour below, then bisect what is left.
        if differs(guess) {
            hi = guess;
            if guess > lo1 && !differs(guess - 1) {
                return guess;
            }
        } else {
            lo1 = guess + 1;
            if lo1 < hi && differs(lo1) {
                return lo1;
            }
        }
        while lo1 < hi {
            let mid = lo1 + (hi - lo1) / 2;
            if differs(mid) {
                hi = mid;
            } else {
                lo1 = mid + 1;
            }
        }
        hi
    }

    /// Inside a slab, from voxel `(kb, kc)` (both still to change): whether the segment crosses
    /// the next boundary along b before the one along c.
    #[inline]
    fn b_first(&self, start: [f64; 3], voxel_size: f64, kb: i32, kc: i32) -> bool {
        let (b, c) = (self.b, self.c);
        let sb = (f64::from(kb + i32::from(self.step_b > 0)) * voxel_size - start[b]) / self.d[b];
        let sc = (f64::from(kc + i32::from(self.step_c > 0)) * voxel_size - start[c]) / self.d[c];
        sb < sc
    }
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
    let Some(w) = Slabs::new(start, end, key_start, key_end, voxel_size) else {
        return false;
    };
    let (a, b, c) = (w.a, w.b, w.c);
    let mut key = key_start;
    for i in 0..=w.n {
        let (kb_out, kc_out) = if i == w.n {
            (key_end[b], key_end[c])
        } else {
            w.exit_keys(start, key_end, voxel_size, key[a], key[b], key[c])
        };
        cursor.visit();
        // Walk inside the slab to (kb_out, kc_out), crossing whichever boundary comes first.
        while key[b] != kb_out || key[c] != kc_out {
            let step_on_b = if key[b] == kb_out {
                false
            } else if key[c] == kc_out {
                true
            } else {
                w.b_first(start, voxel_size, key[b], key[c])
            };
            if step_on_b {
                key[b] += w.step_b;
                cursor.step(b, w.step_b);
            } else {
                key[c] += w.step_c;
                cursor.step(c, w.step_c);
            }
            cursor.visit();
        }
        if i < w.n {
            key[a] += w.step_a;
            cursor.step(a, w.step_a);
        }
    }
    true
}

/// Sets bit `i` of `bits` (ignored when out of range, which the callers' key box excludes).
#[inline]
fn mark(bits: &mut [u64], i: i64) {
    if let Some(w) = bits.get_mut((i as usize) >> 6) {
        *w |= 1 << (i & 63);
    }
}

/// Sets the bits `index + j * stride` for `j` in `0..len`: along the box's fastest axis
/// (`stride` ±1) a word at a time, otherwise bit by bit.
#[inline]
fn mark_run(bits: &mut [u64], index: i64, stride: i64, len: u64) {
    if len == 0 {
        return;
    }
    if stride == 1 || stride == -1 {
        let last = index + stride * (len as i64 - 1);
        let (mut lo, hi) = (index.min(last), index.max(last));
        while lo <= hi {
            let word_end = (lo | 63).min(hi);
            let width = word_end - lo + 1; // 1..=64 bits from bit lo & 63
            let mask = if width == 64 {
                u64::MAX
            } else {
                ((1_u64 << width) - 1) << (lo & 63)
            };
            if let Some(w) = bits.get_mut((lo as usize) >> 6) {
                *w |= mask;
            }
            lo = word_end + 1;
        }
    } else {
        let mut i = index;
        for _ in 0..len {
            mark(bits, i);
            i += stride;
        }
    }
}

/// [`slab_walk_with`] into a dense bitset: sets the bit of every voxel it visits (the end voxel
/// only when `include_end`), with bit index `index` for `key_start` and `strides` per axis.
/// The same voxels as the cursor walk (the same arithmetic, shared in `Slabs`), but the exit
/// keys are evaluated only around the slabs where a lateral key changes (found by
/// `Slabs::next_change`); the slabs between are one voxel each, marked with one add. A slab
/// that steps at most once along each lateral axis marks its entry voxel, the one after the
/// first lateral step and its exit voxel unconditionally (a repeated bit is harmless).
/// Returns `false` without marking anything when [`slab_walk_with`] would.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn mark_slab_walk(
    start: [f64; 3],
    end: [f64; 3],
    key_start: VoxelKey,
    key_end: VoxelKey,
    voxel_size: f64,
    include_end: bool,
    index: i64,
    strides: [i64; 3],
    bits: &mut [u64],
) -> bool {
    let Some(w) = Slabs::new(start, end, key_start, key_end, voxel_size) else {
        return false;
    };
    let (a, b, c) = (w.a, w.b, w.c);
    let (sa, sb, sc) = (
        strides[a] * i64::from(w.step_a),
        strides[b] * i64::from(w.step_b),
        strides[c] * i64::from(w.step_c),
    );
    let mut idx = index;
    let (mut kb, mut kc) = (key_start[b], key_start[c]);
    let n = w.n;
    let lines = w.guess_lines(start, key_start, voxel_size);
    let next = |lat: usize, from: u64, k: i32| {
        w.next_change(start, key_start, key_end, voxel_size, &lines, lat, from, k)
    };
    let (mut next_b, mut next_c) = (next(0, 0, kb), next(1, 0, kc));
    let mut i = 0_u64;
    while i < n {
        // Slabs i..m keep both lateral keys: one voxel each.
        let m = next_b.min(next_c);
        mark_run(bits, idx, sa, m - i);
        idx += sa * (m - i) as i64;
        if m >= n {
            break;
        }
        let ka = key_start[a] + (m as i32) * w.step_a;
        let (kb_out, kc_out) = w.exit_keys(start, key_end, voxel_size, ka, kb, kc);
        mark(bits, idx);
        let nb = (kb_out - kb) * w.step_b;
        let nc = (kc_out - kc) * w.step_c;
        if nb <= 1 && nc <= 1 {
            if nb == 1 && nc == 1 {
                let first = if w.b_first(start, voxel_size, kb, kc) {
                    idx + sb
                } else {
                    idx + sc
                };
                mark(bits, first);
            }
            idx += i64::from(nb) * sb + i64::from(nc) * sc;
            mark(bits, idx);
            kb = kb_out;
            kc = kc_out;
        } else {
            while kb != kb_out || kc != kc_out {
                let step_on_b = if kb == kb_out {
                    false
                } else if kc == kc_out {
                    true
                } else {
                    w.b_first(start, voxel_size, kb, kc)
                };
                if step_on_b {
                    kb += w.step_b;
                    idx += sb;
                } else {
                    kc += w.step_c;
                    idx += sc;
                }
                mark(bits, idx);
            }
        }
        idx += sa;
        i = m + 1;
        if nb != 0 {
            next_b = next(0, i, kb);
        }
        if nc != 0 {
            next_c = next(1, i, kc);
        }
    }
    // The last slab, to the end voxel (visited last).
    let (kb_out, kc_out) = (key_end[b], key_end[c]);
    let mut pending = idx;
    while kb != kb_out || kc != kc_out {
        let step_on_b = if kb == kb_out {
            false
        } else if kc == kc_out {
            true
        } else {
            w.b_first(start, voxel_size, kb, kc)
        };
        mark(bits, pending);
        if step_on_b {
            kb += w.step_b;
            pending += sb;
        } else {
            kc += w.step_c;
            pending += sc;
        }
    }
    if include_end {
        mark(bits, pending);
    }
    true
}

#[cfg(test)]
mod slab_tests {
    use super::*;
    use proptest::prelude::*;

    fn key(p: [f64; 3], vs: f64) -> VoxelKey {
        p.map(|c| (c / vs).floor() as i32)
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

        #[test]
        fn bitset_marking_marks_the_voxels_of_the_cursor_walk(
            a in prop::array::uniform3(-0.5_f64..0.5),
            b in prop::array::uniform3(-0.5_f64..0.5),
            vs in 0.004_f64..0.2,
            include_end in any::<bool>(),
        ) {
            let (ka, kb) = (key(a, vs), key(b, vs));
            // A key box covering both ends: min corner and dimensions.
            let lo = [0, 1, 2].map(|i| ka[i].min(kb[i]));
            let dims = [0, 1, 2].map(|i| i64::from(ka[i].max(kb[i]) - lo[i] + 1));
            let strides = [dims[1] * dims[2], dims[2], 1];
            let index = |k: VoxelKey| -> i64 {
                (0..3).map(|i| i64::from(k[i] - lo[i]) * strides[i]).sum()
            };
            let cells = (dims[0] * dims[1] * dims[2]) as usize;
            let mut expected = vec![0_u64; cells.div_ceil(64)];
            let mut cursor_walked = Vec::new();
            let mut k = KeyCursor { key: ka, f: |k: VoxelKey| cursor_walked.push(k) };
            let walked = slab_walk_with(a, b, ka, kb, vs, &mut k);
            for &k in &cursor_walked {
                if include_end || k != kb {
                    mark(&mut expected, index(k));
                }
            }
            let mut bits = vec![0_u64; cells.div_ceil(64)];
            let marked = mark_slab_walk(a, b, ka, kb, vs, include_end, index(ka), strides, &mut bits);
            prop_assert_eq!(marked, walked);
            prop_assert_eq!(bits, expected);
        }
    }
}
