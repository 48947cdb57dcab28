//! RANSAC multi-sphere fitting: finds every apple-sized sphere in one point cloud.
//!
//! The number of spheres is unknown and the cloud holds outliers (leaves, noise). Each round:
//! 1. **Local minimal samples.** A hypothesis draws a seed point uniformly among the points not yet
//!    claimed, then three more within `2 · r_max` of it (a uniform grid of cell edge `r_max / 2` answers
//!    the neighbour query), each at least `r_min / 2` from the ones already drawn.
//! 2. **Exact 4-point solve** of the sphere through them (a 3×3 linear system in coordinates
//!    relative to the first point). Near-degenerate samples (repeated, collinear, coplanar points)
//!    are rejected by the system's conditioning, never turned into NaN.
//! 3. **Radius gate** `radius_range_m`, then **inlier scoring**: the number of unclaimed points with
//!    `|‖p − c‖ − r| ≤ inlier_threshold_m`, counted only in the grid cells around the sphere.
//! 4. The best hypotheses (most inliers; ties to the lowest hypothesis index) are **refined** by
//!    Levenberg–Marquardt on the geometric residuals `‖p − c‖ − r` over their inliers, re-selecting
//!    the inliers after each fit (with twice the band in the first two rounds, so a fit on a small
//!    cap is not locked onto a wrong point of the centre/radius valley, then with the band itself). The first refined sphere that passes the
//!    radius gate, has `min_inliers` inliers and whose inliers span a cap at least
//!    [`MIN_CAP_HALF_ANGLE_RAD`] wide (a narrower patch cannot fix the radius; it is how noise and
//!    flat leaves would invent spheres) and that passes a **contrast test** (the shells of the
//!    band's thickness on either side hold at most [`MAX_CONTRAST_RATIO`] points per inlier, so a
//!    sphere through uniform noise or leftovers of an accepted sphere is rejected) is **accepted**
//!    and its inliers are removed.
//!
//! Rounds repeat until no hypothesis yields an acceptable sphere or `max_spheres` are found.
//! Hypotheses are drawn in batches of [`BATCH`]; a round stops after two batches that do not
//! raise the best inlier count by more than 5 % (or after `max_hypotheses_per_round`).
//!
//! **Determinism.** Hypothesis `h` of round `k` draws from its own `ChaCha8Rng` stream
//! (`seed`, stream `k · 2⁴⁰ + attempt · 2³² + h`), and the best is chosen by (count, lowest index), so a batch
//! evaluated in parallel with rayon gives bit-identical results for any thread count. Batches run
//! in parallel only when the cloud has at least [`PARALLEL_MIN_POINTS`] points (below that the
//! thread hand-off costs more than it saves; measured in `benches/sphere_fit.rs`).
//!
//! Neighbouring apples whose surfaces are 5 mm apart stay apart because the inlier band
//! (±2.5 mm by default) is thinner than half the gap and the refinement only ever sees the band's
//! points. Partial caps work because the solver and the refinement are purely geometric; the cap
//! check only rejects patches too narrow to fix a radius.

mod grid;

use nalgebra::{Matrix3, Matrix4, Point3, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::error::{NbvError, Result};
use grid::Grid;

/// Hypotheses drawn (and evaluated, possibly in parallel) at a time.
pub const BATCH: usize = 16;

/// Clouds with at least this many points evaluate each batch of hypotheses with rayon.
///
/// Measured with `cargo bench --bench sphere_fit` on a shared, loaded 2-core machine: the
/// seed-sized map (1.4k points, ~0.46 ms) stays serial; at 12k points two threads were within
/// noise of one; at 32k points two threads take 9.4 ms against 10.2 ms serial (8 % faster: the
/// hypotheses are cheap and the refinement, which is serial, dominates).
pub const PARALLEL_MIN_POINTS: usize = 20_000;

/// A sphere's inliers must span a cap of at least this half-angle (25°).
///
/// Measured by the mean resultant length `R` of the inliers' unit directions from the centre: a cap
/// of half-angle `θ` sampled uniformly by area has `R = (1 + cos θ) / 2`, so the test is
/// `R ≤ (1 + cos 25°) / 2 ≈ 0.953`. A quarter of a sphere (θ = 60°) has `R = 0.75`; a half
/// has `R = 0.5`.
pub const MIN_CAP_HALF_ANGLE_RAD: f64 = 25.0 * std::f64::consts::PI / 180.0;

/// Most points in the side shells (plus claimed points in the band) per inlier; see
/// `Fitter::is_a_surface`.
pub const MAX_CONTRAST_RATIO: f64 = 0.5;

/// Refinement rounds (fit, then re-select inliers) per accepted sphere.
const REFINE_ROUNDS: usize = 8;
/// Of those, the first rounds select inliers with twice the band (see `refine_and_check`).
const WIDE_ROUNDS: usize = 2;
/// Levenberg–Marquardt iterations per refinement round.
const LM_ITERATIONS: usize = 30;
/// Refined candidates tried per fitting round before giving up on that round.
const CANDIDATES_PER_ROUND: usize = 12;
/// Hypothesis batches a round tries (each with fresh streams) before fitting stops.
const ROUND_ATTEMPTS: u32 = 2;
/// Attempts to draw each of the three neighbours of a seed point.
const NEIGHBOUR_ATTEMPTS: usize = 24;

/// Parameters of [`fit_spheres`], with defaults tuned for apples in a 1 cm voxel map.
#[derive(Debug, Clone, PartialEq)]
pub struct FitParams {
    /// Accepted radii `(r_min, r_max)` in metres. Default `(0.025, 0.06)`: apples from 5 to 12 cm
    /// across. `r_max` also sets the neighbourhood (`2 · r_max`) of the minimal samples.
    pub radius_range_m: (f64, f64),
    /// A point is an inlier when its distance to the sphere's surface is at most this, in metres.
    /// Default `0.0025`: 2.5 σ of 1 mm depth noise keeps 98.8 % of a sphere's points; voxel-mean
    /// points of a 1 cm map sit within ~0.3 mm of the surface (the sagitta of a 1 cm patch on an
    /// `r ≥ 2.5 cm` sphere), so they stay inside; and it is half the 5 mm gap between the surfaces
    /// of neighbouring apples, so two apples' bands do not overlap.
    pub inlier_threshold_m: f64,
    /// Fewest inliers an accepted sphere has. Default `30`: a quarter of the smallest gated apple
    /// (r = 3 cm) in a 1 cm voxel map is ~28 voxels and a quarter of the seed's apples
    /// (r = 4.87 cm) ~75, while uniform noise puts only a handful of points into any 5 mm thick shell.
    /// Must be ≥ 4.
    pub min_inliers: usize,
    /// Stop after this many spheres (`None`: no limit). Must be ≥ 1 when given.
    pub max_spheres: Option<usize>,
    /// Upper bound on hypotheses per round. Default `256` (16 batches of [`BATCH`]); a round usually
    /// stops earlier, after two batches without a gain of over 5 %. Must be ≥ 1.
    pub max_hypotheses_per_round: usize,
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            radius_range_m: (0.025, 0.06),
            inlier_threshold_m: 0.0025,
            min_inliers: 30,
            max_spheres: None,
            max_hypotheses_per_round: 256,
        }
    }
}

impl FitParams {
    /// Checks every field.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming the field when a value is out of range.
    pub fn validate(&self) -> Result<()> {
        let (lo, hi) = self.radius_range_m;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
            return Err(NbvError::invalid(
                "radius_range_m",
                format!(
                    "must be (r_min, r_max) with 0 < r_min <= r_max, both finite, got ({lo}, {hi})"
                ),
            ));
        }
        crate::error::check_positive("inlier_threshold_m", self.inlier_threshold_m)?;
        if self.min_inliers < 4 {
            return Err(NbvError::invalid(
                "min_inliers",
                format!(
                    "must be >= 4 (a sphere needs 4 points), got {}",
                    self.min_inliers
                ),
            ));
        }
        if self.max_spheres == Some(0) {
            return Err(NbvError::invalid(
                "max_spheres",
                "must be >= 1 or None (no limit), got 0",
            ));
        }
        if self.max_hypotheses_per_round == 0 {
            return Err(NbvError::invalid(
                "max_hypotheses_per_round",
                "must be >= 1, got 0",
            ));
        }
        Ok(())
    }
}

/// One fitted sphere.
#[derive(Debug, Clone, PartialEq)]
pub struct Sphere {
    /// Centre, in the frame of the input points.
    pub center: Point3<f64>,
    /// Radius in metres.
    pub radius: f64,
    /// Indices into the input points of the sphere's inliers, sorted ascending.
    pub inlier_indices: Vec<usize>,
    /// Root-mean-square of the inliers' distances to the surface, in metres.
    pub rms_m: f64,
}

/// Finds every sphere in `points` (number unknown, with outliers); see the module docs.
///
/// Spheres come in the order they were accepted (most inliers first, roughly). Their inlier sets
/// are disjoint. The same `points`, `params` and `seed` give bit-identical results for any number
/// of rayon threads.
///
/// # Errors
/// [`NbvError::InvalidArgument`] naming `points` (with the first row holding a NaN or infinite
/// coordinate) or the bad field of `params`.
///
/// # Examples
/// ```
/// use nalgebra::Point3;
/// use nbv_core::sphere_fit::{fit_spheres, FitParams};
/// // 400 points on the upper half of a sphere of radius 4 cm at (0.1, 0.2, 0.3).
/// let points: Vec<Point3<f64>> = (0..400)
///     .map(|i| {
///         let t = f64::from(i);
///         let z: f64 = 1.0 - t / 400.0;
///         let phi = t * 2.399_963;
///         let s = (1.0 - z * z).sqrt();
///         Point3::new(0.1 + 0.04 * s * phi.cos(), 0.2 + 0.04 * s * phi.sin(), 0.3 + 0.04 * z)
///     })
///     .collect();
/// let spheres = fit_spheres(&points, &FitParams::default(), 7).unwrap();
/// assert_eq!(spheres.len(), 1);
/// assert!((spheres[0].center - Point3::new(0.1, 0.2, 0.3)).norm() < 1e-6);
/// assert!((spheres[0].radius - 0.04).abs() < 1e-6);
/// ```
pub fn fit_spheres(points: &[Point3<f64>], params: &FitParams, seed: u64) -> Result<Vec<Sphere>> {
    params.validate()?;
    if let Some(row) = points
        .iter()
        .position(|p| !p.coords.iter().all(|v| v.is_finite()))
    {
        let p = points[row];
        return Err(NbvError::invalid(
            "points",
            format!(
                "row {row} is [{}, {}, {}]; every coordinate must be finite (drop NaN/inf rows first)",
                p.x, p.y, p.z
            ),
        ));
    }
    let mut fitter = Fitter::new(points, params, seed);
    let mut spheres = Vec::new();
    let mut round = 0u32;
    while params.max_spheres.is_none_or(|m| spheres.len() < m) {
        match fitter.round(round) {
            Some(sphere) => spheres.push(sphere),
            None => break,
        }
        round = round.saturating_add(1);
    }
    Ok(spheres)
}

/// Per-point labels: `labels[i]` is the index in `spheres` of the sphere that has point `i` as an
/// inlier, or `-1` for outliers. A point listed by several spheres gets the first one.
///
/// # Errors
/// [`NbvError::InvalidArgument`] naming `spheres` when an inlier index is `>= n_points`.
pub fn sphere_labels(spheres: &[Sphere], n_points: usize) -> Result<Vec<i64>> {
    let mut labels = vec![-1i64; n_points];
    for (s, sphere) in spheres.iter().enumerate() {
        for &i in &sphere.inlier_indices {
            match labels.get_mut(i) {
                Some(label) if *label < 0 => *label = s as i64,
                Some(_) => {}
                None => {
                    return Err(NbvError::invalid(
                        "spheres",
                        format!(
                            "sphere {s} has inlier index {i}, but n_points is {n_points} \
                             (indices must be < n_points)"
                        ),
                    ))
                }
            }
        }
    }
    Ok(labels)
}

/// The exact sphere through four points, or `None` for a near-degenerate sample.
///
/// Solves `2 (pᵢ − p₀) · c' = ‖pᵢ − p₀‖²` for `c' = c − p₀`. The sample is rejected when the
/// normalised determinant `|det| / (‖q₁‖ ‖q₂‖ ‖q₃‖)` (the sine-like volume of the three edge
/// directions) is below `1e-3` or any edge is shorter than `1e-9` m relative to the sample size.
pub fn sphere_through(p: [Point3<f64>; 4]) -> Option<(Point3<f64>, f64)> {
    let q = [p[1] - p[0], p[2] - p[0], p[3] - p[0]];
    let norms = q.map(|v| v.norm());
    let scale = norms[0].max(norms[1]).max(norms[2]);
    if !(scale.is_finite() && scale > 0.0) || norms.iter().any(|&n| n <= 1e-9 * scale) {
        return None;
    }
    let a = Matrix3::from_rows(&[q[0].transpose(), q[1].transpose(), q[2].transpose()]) * 2.0;
    let det = a.determinant();
    // `is_nan` keeps a NaN determinant out, as the comparison alone would let it through.
    if det.is_nan() || det.abs() < 1e-3 * 8.0 * norms[0] * norms[1] * norms[2] {
        return None;
    }
    let b = Vector3::new(
        q[0].norm_squared(),
        q[1].norm_squared(),
        q[2].norm_squared(),
    );
    let rel = a.lu().solve(&b)?;
    let r = rel.norm();
    let c = p[0] + rel;
    (r.is_finite() && c.coords.iter().all(|v| v.is_finite())).then_some((c, r))
}

/// Levenberg–Marquardt on `Σ (‖p − c‖ − r)²` from `(c, r)`; `None` if it fails to stay finite.
pub fn refine_sphere(
    points: &[Point3<f64>],
    center: Point3<f64>,
    radius: f64,
) -> Option<(Point3<f64>, f64)> {
    let cost = |c: &Point3<f64>, r: f64| -> f64 {
        points
            .iter()
            .map(|p| {
                let e = (p - c).norm() - r;
                e * e
            })
            .sum()
    };
    let mut c = center;
    let mut r = radius;
    let mut current = cost(&c, r);
    let mut lambda = 1e-3;
    for _ in 0..LM_ITERATIONS {
        let mut jtj = Matrix4::<f64>::zeros();
        let mut jte = Vector4::<f64>::zeros();
        for p in points {
            let d = p - c;
            let n = d.norm();
            if n <= 1e-12 {
                continue;
            }
            let u = d / n;
            let j = Vector4::new(-u.x, -u.y, -u.z, -1.0);
            let e = n - r;
            jtj += j * j.transpose();
            jte += j * e;
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut damped = jtj;
            for k in 0..4 {
                damped[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(step) = damped.cholesky().map(|ch| ch.solve(&(-jte))) else {
                lambda *= 10.0;
                continue;
            };
            // A step below 1e-10 m changes nothing a caller can see: stop without the
            // rounding-noise cost comparisons (and their damping retries).
            if step.norm() <= 1e-10 {
                break;
            }
            let c_new = c + step.xyz();
            let r_new = r + step.w;
            let next = cost(&c_new, r_new);
            if next.is_finite() && next <= current {
                let converged = current - next <= 1e-12 * current;
                c = c_new;
                r = r_new;
                current = next;
                lambda = (lambda * 0.3).max(1e-12);
                improved = !converged;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (r.is_finite() && r > 0.0 && c.coords.iter().all(|v| v.is_finite())).then_some((c, r))
}

/// Sequential-RANSAC state: the grid and which points are still unclaimed.
struct Fitter<'a> {
    params: &'a FitParams,
    grid: Grid,
    /// `active[k]`: sorted point `k` is not yet an inlier of an accepted sphere.
    active: Vec<bool>,
    /// Sorted positions of the active points (seed candidates).
    active_list: Vec<usize>,
    base_rng: ChaCha8Rng,
    parallel: bool,
}

#[derive(Clone, Copy)]
struct Hypothesis {
    center: Point3<f64>,
    radius: f64,
    count: usize,
}

impl<'a> Fitter<'a> {
    fn new(points: &[Point3<f64>], params: &'a FitParams, seed: u64) -> Self {
        // Cells of r_max / 2: an inlier count visits ~(2 r + 2 t + cell)³, not (3 r_max)³.
        let grid = Grid::new(points, 0.5 * params.radius_range_m.1);
        Self {
            params,
            active: vec![true; points.len()],
            active_list: (0..points.len()).collect(),
            grid,
            base_rng: ChaCha8Rng::seed_from_u64(seed),
            parallel: points.len() >= PARALLEL_MIN_POINTS,
        }
    }

    /// One round: returns the accepted sphere (and claims its inliers) or `None` to stop. A round
    /// whose hypotheses give no acceptable sphere is retried with fresh streams
    /// ([`ROUND_ATTEMPTS`] in all) before fitting stops.
    fn round(&mut self, round: u32) -> Option<Sphere> {
        if self.active_list.len() < self.params.min_inliers {
            return None;
        }
        (0..ROUND_ATTEMPTS).find_map(|attempt| self.attempt(round, attempt))
    }

    fn attempt(&mut self, round: u32, attempt: u32) -> Option<Sphere> {
        let max_h = self.params.max_hypotheses_per_round;
        let mut hypotheses: Vec<(usize, Hypothesis)> = Vec::new();
        let mut best = 0usize;
        let mut stale = 0usize;
        let mut start = 0usize;
        while start < max_h {
            let end = (start + BATCH).min(max_h);
            let batch: Vec<(usize, Option<Hypothesis>)> = if self.parallel {
                (start..end)
                    .into_par_iter()
                    .map(|h| (h, self.hypothesis(round, attempt, h)))
                    .collect()
            } else {
                (start..end)
                    .map(|h| (h, self.hypothesis(round, attempt, h)))
                    .collect()
            };
            let batch_best = batch
                .iter()
                .filter_map(|(_, h)| h.map(|h| h.count))
                .max()
                .unwrap_or(0);
            hypotheses.extend(batch.into_iter().filter_map(|(i, h)| h.map(|h| (i, h))));
            // Only a clear gain (over 5 %) counts as progress; small gains are the refinement's job.
            if batch_best * 20 > best * 21 {
                best = batch_best;
                stale = 0;
            } else {
                stale += 1;
            }
            start = end;
            if stale >= 2 {
                break;
            }
        }
        // Most inliers first; ties to the lowest hypothesis index (deterministic).
        hypotheses.retain(|(_, h)| h.count >= self.params.min_inliers);
        hypotheses.sort_by(|(ia, a), (ib, b)| b.count.cmp(&a.count).then(ia.cmp(ib)));
        let mut tried: Vec<Point3<f64>> = Vec::new();
        let mut refined = 0usize;
        for (_, h) in hypotheses {
            if refined >= CANDIDATES_PER_ROUND {
                break;
            }
            // Skip hypotheses near one already refined and rejected: centres of two different
            // apples are at least 2 r_min apart, so this never skips another apple.
            let tol = 0.5 * self.params.radius_range_m.0;
            if tried.iter().any(|c| (c - h.center).norm() < tol) {
                continue;
            }
            tried.push(h.center);
            refined += 1;
            match self.refine_and_check(h) {
                Ok(sphere) => {
                    self.claim(&sphere);
                    return Some(sphere);
                }
                Err(Some(refined)) => tried.push(refined),
                Err(None) => {}
            }
        }
        None
    }

    /// Hypothesis `h` of attempt `attempt` of round `round`, from its own RNG stream.
    fn hypothesis(&self, round: u32, attempt: u32, h: usize) -> Option<Hypothesis> {
        let mut rng = self.base_rng.clone();
        let stream =
            (u64::from(round) << 40) | (u64::from(attempt & 0xFF) << 32) | (h as u64 & 0xFFFF_FFFF);
        rng.set_stream(stream);
        let (r_min, r_max) = self.params.radius_range_m;
        let seed_pos = self.active_list[rng.gen_range(0..self.active_list.len())];
        let seed = self.grid.points[seed_pos];
        // Neighbourhood radius, log-uniform in [r_min, 2 r_max]: small neighbourhoods keep the
        // sample on one apple when apples crowd, large ones condition the solve on wide caps.
        let reach = r_min * (2.0 * r_max / r_min).powf(rng.gen::<f64>());
        // The box's row ranges with their running totals: a uniform draw in 0..total maps to a
        // point by binary search.
        let mut ranges: Vec<(usize, usize)> = Vec::with_capacity(96); // (cumulative end, start)
        let mut total = 0usize;
        self.grid.for_each_range(&seed, reach, |r| {
            total += r.len();
            ranges.push((total, r.start));
        });
        if total < 4 {
            return None;
        }
        let min_sep_sq = (0.5 * r_min) * (0.5 * r_min);
        let mut sample = [seed; 4];
        for slot in 1..4 {
            let mut found = false;
            for _ in 0..NEIGHBOUR_ATTEMPTS {
                let k = rng.gen_range(0..total);
                let row = ranges.partition_point(|&(end, _)| end <= k);
                let Some(&(_, start)) = ranges.get(row) else {
                    continue;
                };
                let row_begin = row
                    .checked_sub(1)
                    .and_then(|r| ranges.get(r))
                    .map_or(0, |r| r.0);
                let pos = start + (k - row_begin);
                if !self.active[pos] {
                    continue;
                }
                let p = self.grid.points[pos];
                if (p - seed).norm_squared() > reach * reach {
                    continue;
                }
                if sample[..slot]
                    .iter()
                    .any(|q| (p - q).norm_squared() < min_sep_sq)
                {
                    continue;
                }
                sample[slot] = p;
                found = true;
                break;
            }
            if !found {
                return None;
            }
        }
        let (center, radius) = sphere_through(sample)?;
        if radius < r_min || radius > r_max {
            return None;
        }
        let count = self.count_inliers(&center, radius);
        Some(Hypothesis {
            center,
            radius,
            count,
        })
    }

    fn band(&self, radius: f64) -> (f64, f64) {
        self.band_of(radius, self.params.inlier_threshold_m)
    }

    fn band_of(&self, radius: f64, t: f64) -> (f64, f64) {
        let _ = self;
        let lo = (radius - t).max(0.0);
        (lo * lo, (radius + t) * (radius + t))
    }

    fn count_inliers(&self, center: &Point3<f64>, radius: f64) -> usize {
        let (lo, hi) = self.band(radius);
        let mut count = 0;
        self.grid
            .for_each_range(center, radius + self.params.inlier_threshold_m, |r| {
                for k in r {
                    let d = (self.grid.points[k] - center).norm_squared();
                    count += usize::from(self.active[k] && d >= lo && d <= hi);
                }
            });
        count
    }

    /// Sorted positions of the active points in the band of `(center, radius)`.
    fn inliers(&self, center: &Point3<f64>, radius: f64) -> Vec<usize> {
        self.inliers_within(center, radius, self.params.inlier_threshold_m)
    }

    /// Sorted positions of the active points within `t` of the surface of `(center, radius)`.
    fn inliers_within(&self, center: &Point3<f64>, radius: f64, t: f64) -> Vec<usize> {
        let (lo, hi) = self.band_of(radius, t);
        let mut out = Vec::new();
        self.grid.for_each_range(center, radius + t, |r| {
            for k in r {
                let d = (self.grid.points[k] - center).norm_squared();
                if self.active[k] && d >= lo && d <= hi {
                    out.push(k);
                }
            }
        });
        out
    }

    /// Refines `h` and checks the result: `Ok` to accept, `Err(Some(centre))` when a refined sphere
    /// failed a check, `Err(None)` when refinement itself failed.
    fn refine_and_check(&self, h: Hypothesis) -> Result<Sphere, Option<Point3<f64>>> {
        let (r_min, r_max) = self.params.radius_range_m;
        let mut center = h.center;
        let mut radius = h.radius;
        // The first rounds select with a doubled band: on a small cap the centre and radius trade
        // off along a flat valley, and a thin band can lock onto a wrong point of it; seeing the
        // whole cap pulls the fit back. The last rounds use the real band, so the result never
        // keeps a neighbour's points.
        let t = self.params.inlier_threshold_m;
        let band_for = |round: usize| if round < WIDE_ROUNDS { 2.0 * t } else { t };
        let mut inliers = self.inliers_within(&center, radius, band_for(0));
        for round in 0..REFINE_ROUNDS {
            if inliers.len() < 4 {
                return Err(None);
            }
            let pts: Vec<Point3<f64>> = inliers.iter().map(|&k| self.grid.points[k]).collect();
            let (c, r) = refine_sphere(&pts, center, radius).ok_or(None)?;
            // A sphere that leaves the gate while refining is not an apple; stop early.
            if r > 2.0 * r_max {
                return Err(None);
            }
            center = c;
            radius = r;
            let next = self.inliers_within(&center, radius, band_for(round + 1));
            let stable = next == inliers && round + 1 >= WIDE_ROUNDS;
            inliers = next;
            if stable {
                break;
            }
        }
        if radius < r_min || radius > r_max || inliers.len() < self.params.min_inliers {
            return Err(Some(center));
        }
        let mut mean_dir = Vector3::zeros();
        let mut sq = 0.0;
        for &k in &inliers {
            let d = self.grid.points[k] - center;
            let n = d.norm();
            if n > 0.0 {
                mean_dir += d / n;
            }
            sq += (n - radius) * (n - radius);
        }
        let resultant = mean_dir.norm() / inliers.len() as f64;
        if resultant > 0.5 * (1.0 + MIN_CAP_HALF_ANGLE_RAD.cos()) {
            return Err(Some(center));
        }
        if !self.is_a_surface(&center, radius, inliers.len()) {
            return Err(Some(center));
        }
        let rms_m = (sq / inliers.len() as f64).sqrt();
        let mut inlier_indices: Vec<usize> = inliers.iter().map(|&k| self.grid.order[k]).collect();
        inlier_indices.sort_unstable();
        Ok(Sphere {
            center,
            radius,
            inlier_indices,
            rms_m,
        })
    }

    /// The contrast test: a real surface concentrates its points in the band. Counts the points
    /// (claimed or not) in the two shells of the band's thickness on either side of it
    /// (`t < |e| ≤ 3t`) plus the already-claimed points inside the band; the sphere passes when
    /// that is at most [`MAX_CONTRAST_RATIO`] times its inlier count. Uniform noise puts twice as
    /// many points into the side shells as into the band, and a "ghost" sphere hugging an accepted
    /// one meets that one's claimed points; a real apple with 1 mm noise has ~1 % of its points
    /// there.
    fn is_a_surface(&self, center: &Point3<f64>, radius: f64, n_inliers: usize) -> bool {
        let t = self.params.inlier_threshold_m;
        let (lo, hi) = self.band(radius);
        let outer_lo = (radius - 3.0 * t).max(0.0);
        let (outer_lo, outer_hi) = (outer_lo * outer_lo, (radius + 3.0 * t) * (radius + 3.0 * t));
        let mut contrast = 0usize;
        self.grid.for_each_range(center, radius + 3.0 * t, |r| {
            for k in r {
                let d = (self.grid.points[k] - center).norm_squared();
                let in_band = d >= lo && d <= hi;
                let in_shells = !in_band && d >= outer_lo && d <= outer_hi;
                contrast += usize::from(in_shells || (in_band && !self.active[k]));
            }
        });
        (contrast as f64) <= MAX_CONTRAST_RATIO * n_inliers as f64
    }

    /// Removes the sphere's inliers from the unclaimed points.
    fn claim(&mut self, sphere: &Sphere) {
        let inliers = self.inliers(&sphere.center, sphere.radius);
        for k in inliers {
            self.active[k] = false;
        }
        let active = &self.active;
        self.active_list.retain(|&k| active[k]);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    fn sphere_points(center: Point3<f64>, radius: f64, n: usize) -> Vec<Point3<f64>> {
        (0..n)
            .map(|i| {
                let t = i as f64 + 0.5;
                let z = 1.0 - 2.0 * t / n as f64;
                let phi = t * 2.399_963_229_728_653;
                let s = (1.0 - z * z).sqrt();
                center + Vector3::new(s * phi.cos(), s * phi.sin(), z) * radius
            })
            .collect()
    }

    #[test]
    fn four_point_solver_is_exact_on_a_sphere() {
        let c = Point3::new(0.3, -0.2, 0.5);
        let p = [
            c + Vector3::new(0.04, 0.0, 0.0),
            c + Vector3::new(0.0, 0.04, 0.0),
            c + Vector3::new(0.0, 0.0, 0.04),
            c + Vector3::new(-0.04, 0.0, 0.0),
        ];
        let (center, radius) = sphere_through(p).unwrap();
        assert!((center - c).norm() < 1e-12);
        assert!((radius - 0.04).abs() < 1e-12);
    }

    #[test]
    fn four_point_solver_rejects_degenerate_samples() {
        let a = Point3::new(0.0, 0.0, 0.0);
        let b = Point3::new(0.05, 0.0, 0.0);
        let c = Point3::new(0.0, 0.05, 0.0);
        let d = Point3::new(0.05, 0.05, 0.0);
        assert!(sphere_through([a, b, c, d]).is_none(), "coplanar");
        assert!(sphere_through([a, a, c, d]).is_none(), "repeated");
        let e = Point3::new(0.1, 0.0, 0.0);
        let f = Point3::new(0.2, 0.0, 0.0);
        assert!(sphere_through([a, b, e, f]).is_none(), "collinear");
        assert!(sphere_through([a; 4]).is_none(), "all equal");
    }

    #[test]
    fn refinement_recovers_a_sphere_from_a_perturbed_start() {
        let c = Point3::new(0.1, 0.2, 0.3);
        let pts = sphere_points(c, 0.045, 200);
        let (center, radius) =
            refine_sphere(&pts, c + Vector3::new(0.004, -0.003, 0.002), 0.05).unwrap();
        assert!((center - c).norm() < 1e-9);
        assert!((radius - 0.045).abs() < 1e-9);
    }

    #[test]
    fn labels_mark_inliers_and_outliers_and_check_indices() {
        let s = Sphere {
            center: Point3::origin(),
            radius: 1.0,
            inlier_indices: vec![1, 3],
            rms_m: 0.0,
        };
        assert_eq!(
            sphere_labels(std::slice::from_ref(&s), 5).unwrap(),
            vec![-1, 0, -1, 0, -1]
        );
        let err = sphere_labels(&[s], 3).unwrap_err().to_string();
        assert!(err.starts_with("spheres "), "{err}");
    }

    #[test]
    fn two_touching_spheres_are_kept_apart() {
        // Surfaces 5 mm apart.
        let a = Point3::new(0.0, 0.0, 0.0);
        let b = Point3::new(0.04 + 0.005 + 0.035, 0.0, 0.0);
        let mut pts = sphere_points(a, 0.04, 600);
        pts.extend(sphere_points(b, 0.035, 500));
        let spheres = fit_spheres(&pts, &FitParams::default(), 1).unwrap();
        assert_eq!(spheres.len(), 2);
        let labels = sphere_labels(&spheres, pts.len()).unwrap();
        for s in &spheres {
            let (truth, range) = if (s.center - a).norm() < 1e-3 {
                (a, 0..600)
            } else {
                (b, 600..1100)
            };
            assert!((s.center - truth).norm() < 1e-6);
            assert!(s.inlier_indices.iter().all(|i| range.contains(i)));
        }
        assert!(labels.iter().all(|&l| l >= 0));
    }

    #[test]
    fn invalid_parameters_name_the_field() {
        let pts = sphere_points(Point3::origin(), 0.04, 50);
        let mut p = FitParams {
            radius_range_m: (0.06, 0.02),
            ..FitParams::default()
        };
        let err = fit_spheres(&pts, &p, 0).unwrap_err().to_string();
        assert!(err.starts_with("radius_range_m "), "{err}");
        p = FitParams {
            min_inliers: 3,
            ..FitParams::default()
        };
        assert!(fit_spheres(&pts, &p, 0)
            .unwrap_err()
            .to_string()
            .starts_with("min_inliers "));
        let mut bad = pts.clone();
        bad[7].y = f64::NAN;
        let err = fit_spheres(&bad, &FitParams::default(), 0)
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("points row 7 "), "{err}");
    }
}
