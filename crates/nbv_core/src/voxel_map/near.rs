//! Never-observed cells near occupied ones: an exact Euclidean distance transform of the
//! occupied cells over their bounding box grown by the margin.

use std::sync::{Arc, Mutex, PoisonError};

use rayon::prelude::*;

use super::{VoxelKey, VoxelMap, VoxelState};
use crate::error::{NbvError, Result};

/// Most cells of the grown box [`VoxelMap::unknown_near_occupied`] works on (2^26: a 4 m cube
/// at 1 cm; the transform takes 8 bytes per cell).
pub const NEAR_MAX_CELLS: u64 = 1 << 26;

/// Most cells of the cube around a cell that [`VoxelMap::unknown_near_occupied_at`] searches
/// (2^22: a margin of about 0.8 m at 1 cm; 24 bytes per offset of the ball inside).
pub const NEAR_MAX_BALL_OFFSETS: u64 = 1 << 22;

impl VoxelMap {
    /// The never-observed cells whose centre lies within `margin_m` of an occupied voxel's
    /// centre (Euclidean, any class), sorted by key.
    ///
    /// A cell at squared key distance `d²` from the nearest occupied voxel is within when
    /// `sqrt(d²) · voxel_size_m <= margin_m + 1e-9` (the test in `f64`, so a margin that is a
    /// whole number of voxels up to rounding keeps its boundary cells). The search covers the
    /// occupied voxels' bounding box grown on each side by the largest whole number of cells `n`
    /// with `n · voxel_size_m <= margin_m + 1e-9`, every cell that close; it computes the squared distances with the separable
    /// transform of Felzenszwalb and Huttenlocher (exact on the integer grid), one pass per axis.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `margin_m` (not a finite number >= 0);
    /// [`NbvError::LimitExceeded`] when the grown box holds more than [`NEAR_MAX_CELLS`] cells.
    pub fn unknown_near_occupied(&self, margin_m: f64) -> Result<Vec<VoxelKey>> {
        check_margin(margin_m)?;
        let keys = self.occupied_keys();
        let Some(first) = keys.first() else {
            return Ok(Vec::new());
        };
        let size = self.params.voxel_size_m;
        let threshold = margin_m + 1e-9;
        let limit = squared_limit(threshold, size);
        // The largest offset along one axis the limit admits (a margin just below a whole
        // number of voxels still admits that number, by the 1e-9 of the test).
        let grow = (limit as f64).sqrt().floor() as i64;
        let (mut lo, mut hi) = (first.map(i64::from), first.map(i64::from));
        for k in &keys {
            for a in 0..3 {
                lo[a] = lo[a].min(i64::from(k[a]));
                hi[a] = hi[a].max(i64::from(k[a]));
            }
        }
        let lo = lo.map(|v| v - grow);
        let dims = [0, 1, 2].map(|a| (hi[a] + grow - lo[a] + 1) as u64);
        let n_cells = dims.iter().try_fold(1_u64, |acc, &d| acc.checked_mul(d));
        let n_cells = match n_cells {
            Some(n) if n <= NEAR_MAX_CELLS => n as usize,
            _ => {
                return Err(NbvError::LimitExceeded {
                    what: "the box of the occupied voxels grown by margin_m",
                    needed: format!("{dims:?} cells (margin_m = {margin_m} m)"),
                    limit: format!("{NEAR_MAX_CELLS} cells (MAX_CANOPY_CELLS)"),
                    hint: "give the map the tree only, larger voxels or a smaller margin",
                })
            }
        };
        let [nx, ny, nz] = dims.map(|d| d as usize);
        // squared distances capped at `cap`: a cap above the limit changes no answer (the
        // transform of min(f, cap) is min(transform of f, cap))
        let cap = limit + 1;
        let mut grid = vec![cap; n_cells];
        for k in &keys {
            let [x, y, z] = [0, 1, 2].map(|a| (i64::from(k[a]) - lo[a]) as usize);
            grid[(x * ny + y) * nz + z] = 0;
        }
        transform_3d(&mut grid, [nx, ny, nz], cap);
        let plane = ny * nz;
        // the never-observed cells within the limit, slab by slab in parallel, in key order
        let slabs: Vec<Vec<VoxelKey>> = grid
            .par_chunks(plane)
            .enumerate()
            .map(|(x, slab)| {
                let mut found = Vec::new();
                for (rest, &d2) in slab.iter().enumerate() {
                    if d2 == 0 || d2 > limit {
                        continue;
                    }
                    let (y, z) = (rest / nz, rest % nz);
                    let key = [
                        (lo[0] + x as i64) as i32,
                        (lo[1] + y as i64) as i32,
                        (lo[2] + z as i64) as i32,
                    ];
                    if self.state(key) == VoxelState::Unknown {
                        found.push(key);
                    }
                }
                found
            })
            .collect();
        let out: Vec<VoxelKey> = slabs.into_iter().flatten().collect();
        Ok(out)
    }
}

impl VoxelMap {
    /// For each point, whether its cell is one of [`VoxelMap::unknown_near_occupied`]'s (never
    /// observed, its centre within `margin_m` of an occupied voxel's centre, the same test);
    /// `false` for a point with a non-finite coordinate or outside the key range. For a few
    /// points: each never-observed cell searches the ball of key offsets within the margin,
    /// nearest first, with one hash lookup per offset (about `4.2 (margin_m / voxel_size_m)³`
    /// for a cell outside), instead of a transform of the whole box.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `margin_m` (not a finite number >= 0);
    /// [`NbvError::LimitExceeded`] when the cube of `2 (floor(margin_m / voxel_size_m) + 1) + 1`
    /// cells a side holds more than [`NEAR_MAX_BALL_OFFSETS`].
    pub fn unknown_near_occupied_at(
        &self,
        points: &[[f64; 3]],
        margin_m: f64,
    ) -> Result<Vec<bool>> {
        check_margin(margin_m)?;
        let size = self.params.voxel_size_m;
        let reach = (margin_m / size).floor() + 1.0;
        let cube = (2.0 * reach + 1.0).powi(3);
        if cube > NEAR_MAX_BALL_OFFSETS as f64 {
            return Err(NbvError::LimitExceeded {
                what: "the ball of key offsets within margin_m",
                needed: format!("{cube:.0} offsets (margin_m = {margin_m} m)"),
                limit: format!("{NEAR_MAX_BALL_OFFSETS} offsets"),
                hint: "use a smaller margin or larger voxels",
            });
        }
        let limit = squared_limit(margin_m + 1e-9, size);
        let offsets = cached_ball_offsets(limit);
        Ok(points
            .iter()
            .map(|&p| {
                self.key_of(p).is_some_and(|key| {
                    self.state(key) == VoxelState::Unknown
                        && offsets.iter().any(|d| {
                            let near = [0, 1, 2].map(|a| i64::from(key[a]) + d[a]);
                            near.iter().all(|&k| i32::try_from(k).is_ok())
                                && self.state(near.map(|k| k as i32)) == VoxelState::Occupied
                        })
                })
            })
            .collect())
    }
}

/// A ball of key offsets ([`ball_offsets`]), shared.
type Ball = Arc<Vec<[i64; 3]>>;

/// Balls of [`ball_offsets`] kept for [`cached_ball_offsets`] with their limits, most recent
/// last.
static BALLS: Mutex<Vec<(i64, Ball)>> = Mutex::new(Vec::new());

/// Most balls [`BALLS`] keeps (one per margin and voxel size in use).
const MAX_CACHED_BALLS: usize = 4;

/// Balls of more offsets than this (24 MiB) are built for each call, not kept.
const MAX_CACHED_BALL_OFFSETS: usize = 1 << 20;

/// [`ball_offsets`]`(limit)`, built once per limit while it is in use: a planner asks for the
/// same ball for every view it checks. The ball depends on `limit` alone, so a cached one is
/// the one that would be built.
fn cached_ball_offsets(limit: i64) -> Ball {
    let mut balls = BALLS.lock().unwrap_or_else(PoisonError::into_inner);
    if let Some(at) = balls.iter().position(|(l, _)| *l == limit) {
        let entry = balls.remove(at);
        let ball = Arc::clone(&entry.1);
        balls.push(entry);
        return ball;
    }
    let ball = Arc::new(ball_offsets(limit));
    if ball.len() > MAX_CACHED_BALL_OFFSETS {
        return ball;
    }
    if balls.len() >= MAX_CACHED_BALLS {
        balls.remove(0);
    }
    balls.push((limit, Arc::clone(&ball)));
    ball
}

/// The key offsets `d` with `0 < |d|² <= limit`, by `|d|²` then offset.
fn ball_offsets(limit: i64) -> Vec<[i64; 3]> {
    let r = (limit as f64).sqrt().floor() as i64 + 1;
    let mut out = Vec::new();
    for x in -r..=r {
        for y in -r..=r {
            for z in -r..=r {
                let d2 = x * x + y * y + z * z;
                if d2 > 0 && d2 <= limit {
                    out.push((d2, [x, y, z]));
                }
            }
        }
    }
    out.sort_unstable();
    out.into_iter().map(|(_, d)| d).collect()
}

/// `Ok` for a margin that is a finite distance >= 0, else an error naming `margin_m`.
pub(crate) fn check_margin(margin_m: f64) -> Result<()> {
    if margin_m.is_finite() && margin_m >= 0.0 {
        Ok(())
    } else {
        Err(NbvError::invalid(
            "margin_m",
            format!("must be a finite distance >= 0 (metres), got {margin_m}"),
        ))
    }
}

/// The largest squared key distance `d²` with `sqrt(d²) · size <= threshold` (0 when none
/// larger is; the test is made in `f64` exactly as stated).
fn squared_limit(threshold: f64, size: f64) -> i64 {
    let within = |d2: i64| (d2 as f64).sqrt() * size <= threshold;
    let mut limit = ((threshold / size).powi(2)) as i64;
    while limit > 0 && !within(limit) {
        limit -= 1;
    }
    while within(limit + 1) {
        limit += 1;
    }
    limit
}

/// The squared Euclidean distance transform of `grid` (x slowest, then y, then z; `dims` cells
/// a side), values capped at `cap`, in place: one pass of [`LineTransform`] per axis. Every line
/// of a pass is independent, so the lines run in parallel (the same answer for any thread
/// count).
fn transform_3d(grid: &mut [i64], [nx, ny, nz]: [usize; 3], cap: i64) {
    // z: contiguous lines
    grid.par_chunks_mut(nz)
        .for_each_init(LineTransform::default, |line, chunk| {
            line.run_in_place(chunk, cap);
        });
    // y: within each x slab, stride nz
    grid.par_chunks_mut(ny * nz)
        .for_each_init(LineTransform::default, |line, slab| {
            for z in 0..nz {
                line.run_strided(slab, z, nz, ny, cap);
            }
        });
    // x: stride ny * nz; lines are gathered into buffers in groups (in rounds, so the
    // buffers stay small), transformed in parallel and written back
    let plane = ny * nz;
    let group = 64;
    let round = group * 64;
    for r0 in (0..plane).step_by(round) {
        let r1 = (r0 + round).min(plane);
        let starts: Vec<usize> = (r0..r1).step_by(group).collect();
        let done: Vec<Vec<i64>> = starts
            .par_iter()
            .map_init(LineTransform::default, |line, &j0| {
                let width = group.min(r1 - j0);
                let mut lines = vec![0_i64; width * nx];
                for x in 0..nx {
                    let row = &grid[x * plane + j0..x * plane + j0 + width];
                    for (l, &v) in row.iter().enumerate() {
                        lines[l * nx + x] = v;
                    }
                }
                for one in lines.chunks_mut(nx) {
                    line.run_in_place(one, cap);
                }
                lines
            })
            .collect();
        for (&j0, lines) in starts.iter().zip(&done) {
            for (l, one) in lines.chunks(nx).enumerate() {
                for (x, &v) in one.iter().enumerate() {
                    grid[x * plane + j0 + l] = v;
                }
            }
        }
    }
}

/// Scratch space of the 1-D squared distance transform (lower envelope of parabolas).
#[derive(Default)]
struct LineTransform {
    sites: Vec<usize>,
    bounds: Vec<f64>,
    out: Vec<i64>,
    line: Vec<i64>,
}

impl LineTransform {
    /// [`LineTransform::run_in_place`] on the `len` values `data[start + k * stride]`.
    fn run_strided(&mut self, data: &mut [i64], start: usize, stride: usize, len: usize, cap: i64) {
        let mut line = std::mem::take(&mut self.line);
        line.clear();
        line.extend((0..len).map(|k| data[start + k * stride]));
        self.run_in_place(&mut line, cap);
        for (k, &v) in line.iter().enumerate() {
            data[start + k * stride] = v;
        }
        self.line = line;
    }

    /// `f[q] <- min_p (q - p)² + f[p]`, in place; a line of `cap` only stays as it is.
    fn run_in_place(&mut self, f: &mut [i64], cap: i64) {
        if f.iter().all(|&v| v >= cap) {
            return;
        }
        let n = f.len();
        let value = |q: usize| f[q] + (q * q) as i64;
        self.sites.clear();
        self.bounds.clear();
        self.sites.push(0);
        self.bounds.push(f64::NEG_INFINITY);
        self.bounds.push(f64::INFINITY);
        for q in 1..n {
            loop {
                let p = *self.sites.last().unwrap_or(&0);
                let s = (value(q) - value(p)) as f64 / (2 * (q - p)) as f64;
                let k = self.sites.len() - 1;
                if s <= self.bounds[k] && k > 0 {
                    self.sites.pop();
                    self.bounds.pop();
                    continue;
                }
                self.sites.push(q);
                self.bounds[k + 1] = s;
                self.bounds.push(f64::INFINITY);
                break;
            }
        }
        self.out.clear();
        let mut k = 0;
        for q in 0..n {
            while self.bounds[k + 1] < q as f64 {
                k += 1;
            }
            let p = self.sites[k];
            let d = q.abs_diff(p) as i64;
            self.out.push(d * d + f[p]);
        }
        f.copy_from_slice(&self.out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The kept balls are the balls: over a sequence of limits that comes back to earlier
    /// ones after more than `MAX_CACHED_BALLS` others pushed them out, and one too large to
    /// keep, every ball handed out equals the one built afresh.
    #[test]
    fn a_kept_ball_is_the_ball_that_would_be_built() {
        let too_large = 4500; // a radius of 67 cells: about 1.26 million offsets
        assert!(ball_offsets(too_large).len() > MAX_CACHED_BALL_OFFSETS);
        for limit in [4, 225, 4, 900, 1, 2, 3, 225, too_large, 4, 0, 900] {
            assert_eq!(
                *cached_ball_offsets(limit),
                ball_offsets(limit),
                "limit {limit}"
            );
        }
        let balls = BALLS.lock().unwrap_or_else(PoisonError::into_inner);
        assert!(balls.len() <= MAX_CACHED_BALLS);
        assert!(balls.iter().all(|(l, _)| *l != too_large));
    }

    /// The brute force: every cell of the grown box against every occupied voxel.
    fn brute(map: &VoxelMap, margin_m: f64) -> Vec<VoxelKey> {
        let keys = map.occupied_keys();
        if keys.is_empty() {
            return Vec::new();
        }
        let size = map.voxel_size_m();
        // a box certainly large enough: the distance test below decides
        let grow = (margin_m / size).ceil() as i32 + 1;
        let lo = [0, 1, 2].map(|a| keys.iter().map(|k| k[a]).min().unwrap_or(0) - grow);
        let hi = [0, 1, 2].map(|a| keys.iter().map(|k| k[a]).max().unwrap_or(0) + grow);
        let mut out = Vec::new();
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                for z in lo[2]..=hi[2] {
                    let near = keys.iter().any(|k| {
                        let d2 = [x - k[0], y - k[1], z - k[2]]
                            .iter()
                            .map(|&d| i64::from(d) * i64::from(d))
                            .sum::<i64>();
                        (d2 as f64).sqrt() * size <= margin_m + 1e-9
                    });
                    if near && map.state([x, y, z]) == VoxelState::Unknown {
                        out.push([x, y, z]);
                    }
                }
            }
        }
        out
    }

    fn scanned_map(size: f64, seed: u64) -> VoxelMap {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut map = VoxelMap::new(size).unwrap();
        // scattered patches seen from the origin: occupied surfaces, carved free space in front
        let points: Vec<[f64; 3]> = (0..400)
            .map(|_| {
                [
                    rng.gen_range(0.4..0.6),
                    rng.gen_range(-0.12..0.12),
                    rng.gen_range(0.3..0.5),
                ]
            })
            .collect();
        map.insert_scan(&points, [0.0, 0.0, 0.4], None).unwrap();
        map
    }

    /// Equal to the brute force on scanned maps, for margins on and off whole voxel counts.
    #[test]
    fn unknown_near_occupied_is_the_brute_force() {
        for (size, seed) in [(0.01, 1), (0.02, 2), (0.015, 3)] {
            let map = scanned_map(size, seed);
            assert!(map.n_occupied() > 50);
            for margin in [0.0, 0.03, 0.05, 0.06 - 5e-10, 0.071] {
                let found = map.unknown_near_occupied(margin).unwrap();
                assert_eq!(found, brute(&map, margin), "size {size} margin {margin}");
                if margin > 0.0 {
                    assert!(!found.is_empty());
                }
            }
        }
    }

    #[test]
    fn empty_maps_bad_margins_and_huge_boxes() {
        let empty = VoxelMap::new(0.01).unwrap();
        assert!(empty.unknown_near_occupied(0.1).unwrap().is_empty());
        let map = scanned_map(0.01, 4);
        for bad in [-0.1, f64::NAN, f64::INFINITY] {
            let err = map.unknown_near_occupied(bad).unwrap_err().to_string();
            assert!(err.starts_with("margin_m must be"), "{err}");
        }
        let err = map.unknown_near_occupied(2.5).unwrap_err().to_string();
        assert!(err.contains("MAX_CANOPY_CELLS"), "{err}");
    }

    /// The point query answers what the whole-box transform answers, cell for cell, for
    /// points in and around the grown box (and false for points out of the key range).
    #[test]
    fn point_query_agrees_with_the_transform() {
        for (size, seed) in [(0.01, 5), (0.02, 6)] {
            let map = scanned_map(size, seed);
            for margin in [0.0, 0.03, 0.06 - 5e-10, 0.071] {
                let set: std::collections::HashSet<VoxelKey> = map
                    .unknown_near_occupied(margin)
                    .unwrap()
                    .into_iter()
                    .collect();
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let mut points: Vec<[f64; 3]> = (0..3000)
                    .map(|_| {
                        [
                            rng.gen_range(0.3..0.7),
                            rng.gen_range(-0.22..0.22),
                            rng.gen_range(0.2..0.6),
                        ]
                    })
                    .collect();
                // and every cell of the set itself
                points.extend(set.iter().map(|&k| map.center_of(k)));
                points.push([f64::NAN, 0.0, 0.0]);
                points.push([1e300, 0.0, 0.0]);
                let inside = map.unknown_near_occupied_at(&points, margin).unwrap();
                let mut hits = 0;
                for (p, &got) in points.iter().zip(&inside) {
                    let want = map.key_of(*p).is_some_and(|k| set.contains(&k));
                    assert_eq!(got, want, "size {size} margin {margin} point {p:?}");
                    hits += usize::from(got);
                }
                assert!(
                    margin == 0.0 || hits >= set.len(),
                    "the set's own cells are found"
                );
            }
        }
        let map = scanned_map(0.01, 7);
        let err = map
            .unknown_near_occupied_at(&[[0.0; 3]], -1.0)
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("margin_m must be"), "{err}");
        let err = map
            .unknown_near_occupied_at(&[[0.0; 3]], 5.0)
            .unwrap_err()
            .to_string();
        assert!(err.contains("offsets"), "{err}");
    }
}
