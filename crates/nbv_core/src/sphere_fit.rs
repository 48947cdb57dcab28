//! RANSAC multi-sphere fitting: finds every apple-sized sphere in one point cloud, and sizes it.
//!
//! The number of spheres is unknown and the cloud holds outliers (leaves, branches, flying pixels,
//! noise). Each round:
//! 1. **Local minimal samples.** A hypothesis draws a seed point uniformly among the points not yet
//!    claimed, then three more within a log-uniform reach in `[r_min, 2 r_max]` of it (a uniform
//!    grid of cell edge `r_max / 2` answers the neighbour query), each at least `r_min / 2` from the
//!    ones already drawn.
//! 2. **Exact 4-point solve** of the sphere through them (a 3×3 linear system in coordinates
//!    relative to the first point). Near-degenerate samples (repeated, collinear, coplanar points)
//!    are rejected by the system's conditioning, never turned into NaN. A loose gate (the radius
//!    gate widened by 10 %) drops absurd samples; noise moves a 4-point radius a lot, so the gate
//!    itself is applied to the refined radius.
//! 3. **Inlier scoring**: the number of unclaimed points with `|‖p − c‖ − r| ≤ inlier_threshold_m`,
//!    counted only in the grid cells around the sphere.
//! 4. The best hypotheses (most inliers; ties to the lowest hypothesis index) are **refined**
//!    robustly ([`refine_sphere_robust`]: Cauchy loss on the radial residual `‖p − c‖ − r`, scale from the MAD),
//!    re-selecting the inliers after each fit: twice the band in the first two rounds (so a fit on a
//!    small cap is not locked onto a wrong point of the centre/radius valley), then the sphere's own
//!    band, 2.5 robust scales clamped to `[t, 2t]` (`t = inlier_threshold_m`; wider only for noisier
//!    depth, e.g. a D435 at 0.8 m).
//! 5. **Checks** of the refined sphere: the **contrast test** (the shells of the band's thickness on
//!    either side hold at most [`MAX_CONTRAST_RATIO`] points per inlier, so a sphere through uniform
//!    noise or leftovers of an accepted sphere is rejected); the **radius gate**; `min_inliers`; a
//!    cap at least [`MIN_CAP_HALF_ANGLE_RAD`] wide (a narrower patch cannot fix the radius); and the
//!    **branch test** (a cylinder fitted to the points around the sphere must not lower their
//!    truncated-quadratic cost by [`BRANCH_MIN_GAIN`] or more: half a branch of radius 1–5 cm, or
//!    the cone of flying pixels behind a silhouette, is a better cylinder than a sphere).
//!    A patch that fails only the count, the cap width or the gate (by less than 50 %) is a
//!    **fragment**: possibly a piece of an apple cut by a branch.
//! 6. **Merging.** Two refined spheres **agree** when their centres are within
//!    [`MERGE_CENTER_FRACTION`] of the larger radius and their radii within
//!    [`MERGE_RADIUS_FRACTION`] of it (each plus three residual scales). A sphere or fragment that
//!    agrees with an accepted sphere is merged into it: the union of their inliers is refitted
//!    (steps 4–5) and replaces the accepted sphere when it keeps at least [`MERGE_MIN_SHARE`] of
//!    each part's inliers in its band, passes every check and has more inliers. Fragments that agree
//!    with each other are merged the same way, and become a sphere once the union passes; a new
//!    sphere absorbs the fragments it agrees with. Two touching apples never agree (their centres are
//!    `r₁ + r₂ ≥ 2 r_min` apart), and their union would fail the share test anyway.
//! 7. **Solid fruit do not interpenetrate**: a sphere overlapping an accepted one by more than
//!    [`MAX_OVERLAP_FRACTION`] of the smaller radius (without agreeing) replaces it when it has more
//!    inliers, else is dropped (the ghost spheres fitted to flying pixels behind an apple).
//!
//! Rounds repeat until a round changes nothing or `max_spheres` are found. Hypotheses are drawn in
//! batches of [`BATCH`]; a round stops after two batches that do not raise the best inlier count
//! by more than 5 % (or after `max_hypotheses_per_round`).
//!
//! **Size** (the `size` module, re-exported here): each sphere carries the covariance of
//! `(c, r)` (Huber's sandwich for the robust fit plus a model-error term that grows on small caps),
//! the share of its surface covered, and a [`Size`]: the equatorial diameter and the volume with
//! 95 % intervals, from the sphere or, when the inliers cover at least [`SPHEROID_MIN_COVERAGE`]
//! of the surface and the flattening is significant, from an oblate [`Spheroid`] refined from it.
//!
//! **Determinism.** Hypothesis `h` of round `k` draws from its own `ChaCha8Rng` stream
//! (`seed`, stream `k · 2⁴⁰ + attempt · 2³² + h`), and the best is chosen by (count, lowest
//! index); everything after the hypotheses is serial and ordered. A batch evaluated in parallel
//! with rayon gives bit-identical results for any thread count. Batches run in parallel only
//! when the cloud has at least [`PARALLEL_MIN_POINTS`] points (below that the thread hand-off costs
//! more than it saves; measured in `benches/sphere_fit.rs`).
//!
//! **Extreme coordinates.** Any finite input is valid: the grid sizes its cells in floating point
//! and keeps far points (a coordinate of 1e18, a cloud scaled by 1e300) in a separate list, so
//! nothing overflows an index; spheres through such points fail the finiteness checks of the
//! solver and the refinement.

mod cylinder;
mod fitter;
mod grid;
mod lm;
mod robust;
mod size;

use nalgebra::{Matrix3, Matrix4, Point3, Vector3, Vector4};

use crate::error::{NbvError, Result};
pub use robust::{refine_sphere_robust, residual_scale, CAUCHY_K};
pub use size::{
    ShapeChoice, ShapeModel, Size, Spheroid, SPHEROID_MAX_EXTRA_SIGMA_M, SPHEROID_MIN_COVERAGE, Z95,
};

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

/// A sphere is rejected as a branch when a cylinder lowers the truncated-quadratic (MSAC) cost
/// of the points around it by at least this fraction of `n_inliers · t²` (see
/// `Fitter::is_not_a_branch`).
pub const BRANCH_MIN_GAIN: f64 = 0.04;

/// Two refined spheres are the same apple (and are merged, see the module docs) when their
/// centres are within this fraction of the larger radius (plus three residual scales).
pub const MERGE_CENTER_FRACTION: f64 = 0.35;

/// ... and their radii within this fraction of the larger radius (plus three residual scales).
pub const MERGE_RADIUS_FRACTION: f64 = 0.25;

/// A merged sphere must keep at least this share of each part's inliers in its band.
pub const MERGE_MIN_SHARE: f64 = 0.8;

/// Two spheres that overlap by more than this fraction of the smaller radius cannot both be fruit;
/// the one with fewer inliers is dropped.
pub const MAX_OVERLAP_FRACTION: f64 = 0.25;

/// Fewest inliers of a fragment (a piece of a cut cap kept for merging).
pub const FRAGMENT_MIN_POINTS: usize = 8;

/// Levenberg–Marquardt iterations of [`refine_sphere`].
const LM_ITERATIONS: usize = 30;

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
    /// Size of the surface errors the noise model leaves out and the residuals cannot show
    /// (shape deviation of a fruit from the fitted model, voxel-mean bias, depth bias, flying
    /// pixels pulling the limb in), known in advance, in metres. It enters each estimate's
    /// covariance twice (see the `size` module docs): combined with the systematic residual as
    /// a local, patch-correlated error, and as a uniform bias of the whole surface, which a
    /// sphere absorbs into its radius, added to the radius's variance as its square. Default `0.0003` (the mean radius bias of 1.5–1.9 tenths of a
    /// millimetre that flying pixels and voxel averaging leave on a simulated D435, plus margin).
    /// Must be finite and ≥ 0.
    pub model_error_m: f64,
    /// Relative size of the **shape error of the caliper diameter**: the standard deviation of
    /// `(caliper diameter − model diameter) / model diameter` that no fit to the surface can
    /// show (see the `size` module docs: a caliper reads the widest chord of a lopsided, conic,
    /// dimpled fruit, a sphere or spheroid an average radius). It widens the diameter interval
    /// only (the volume is an integral over the surface, which the model's mean radius
    /// follows). Default `0.0225`, an empirical constant fitted on `suite:orchard-wide` (scenes
    /// disjoint from `suite:orchard`, where it is reported; see `size`). Must be finite and
    /// in `[0, 1)`.
    pub shape_error_fraction: f64,
    /// Which models may give the size: [`ShapeChoice::Auto`] (default: the spheroid where the
    /// surface is covered well enough, else the sphere) or [`ShapeChoice::Sphere`].
    pub shape: ShapeChoice,
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            radius_range_m: (0.025, 0.06),
            inlier_threshold_m: 0.0025,
            min_inliers: 30,
            max_spheres: None,
            max_hypotheses_per_round: 256,
            model_error_m: 0.0003,
            shape_error_fraction: 0.0225,
            shape: ShapeChoice::Auto,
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
        if !(self.model_error_m.is_finite() && self.model_error_m >= 0.0) {
            return Err(NbvError::invalid(
                "model_error_m",
                format!("must be a finite number >= 0, got {}", self.model_error_m),
            ));
        }
        if !(self.shape_error_fraction.is_finite()
            && (0.0..1.0).contains(&self.shape_error_fraction))
        {
            return Err(NbvError::invalid(
                "shape_error_fraction",
                format!(
                    "must be a finite number in [0, 1), got {}",
                    self.shape_error_fraction
                ),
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
    /// Robust residual scale of the inliers (1.4826 · MAD of the radial residuals), in metres.
    pub residual_scale_m: f64,
    /// Half-width of the sphere's inlier band in metres: `inlier_threshold_m`, widened to 2.5
    /// robust scales (at most twice the threshold) for noisier points.
    pub band_m: f64,
    /// Covariance of `(cx, cy, cz, r)` in m² (see the module docs: robust sandwich plus the
    /// model-error term that inflates small caps).
    pub covariance: Matrix4<f64>,
    /// Share of the sphere's area the inliers cover, `1 − R` (`R` the mean resultant length of
    /// their directions from the centre): 0.5 for a half, 0.25 for a quarter.
    pub coverage: f64,
    /// The spheroid refined from the sphere, when it gave the size.
    pub spheroid: Option<Spheroid>,
    /// Diameter and volume with 95 % intervals and the model that gave them.
    pub size: Size,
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
    let mut fitter = fitter::Fitter::new(points, params, seed);
    // Every round that changes something either adds a sphere or grows one's inliers; the cap
    // only guards against a cycle of replacements.
    let max_rounds = 4 * (points.len() / params.min_inliers.max(1)) + 16;
    let mut round = 0u32;
    while params.max_spheres.is_none_or(|m| fitter.accepted.len() < m)
        && (round as usize) < max_rounds
    {
        if !fitter.round(round) {
            break;
        }
        round = round.saturating_add(1);
    }
    Ok(fitter
        .accepted
        .iter()
        .map(|s| describe(&fitter.grid, s, params))
        .collect())
}

/// The public description of an accepted sphere.
fn describe(grid: &grid::Grid, s: &fitter::Refined, params: &FitParams) -> Sphere {
    let sq: f64 = s
        .inliers
        .iter()
        .map(|&k| {
            let e = (grid.points[k] - s.center).norm() - s.radius;
            e * e
        })
        .sum();
    let rms_m = (sq / s.inliers.len().max(1) as f64).sqrt();
    let mut inlier_indices: Vec<usize> = s.inliers.iter().map(|&k| grid.order[k]).collect();
    inlier_indices.sort_unstable();
    let points: Vec<Point3<f64>> = s.inliers.iter().map(|&k| grid.points[k]).collect();
    let (covariance, nu) = size::sphere_covariance(
        &points,
        &s.center,
        s.radius,
        s.scale_m,
        params.model_error_m,
    );
    let coverage = 1.0 - cap_resultant(&grid.points, &s.inliers, &s.center);
    let spheroid = match params.shape {
        ShapeChoice::Sphere => None,
        ShapeChoice::Auto => size::spheroid_size(
            &points,
            &s.center,
            s.radius,
            s.scale_m,
            params.model_error_m,
            params.shape_error_fraction,
            &covariance,
            coverage,
        ),
    };
    let (spheroid, size) = match spheroid {
        Some((spheroid, size)) => (Some(spheroid), size),
        None => (
            None,
            size::sphere_size(s.radius, &covariance, nu, params.shape_error_fraction),
        ),
    };
    Sphere {
        center: s.center,
        radius: s.radius,
        inlier_indices,
        rms_m,
        residual_scale_m: s.scale_m,
        band_m: s.band_m,
        covariance,
        coverage,
        spheroid,
        size,
    }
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
        // A step below 1e-10 m changes nothing a caller can see: stop without the rounding-noise
        // cost comparisons (and their damping retries).
        let accepted = lm::damped_step(
            &jtj,
            &jte,
            &mut lambda,
            current,
            1e-12,
            |n| n <= 1e-10,
            |step| {
                let (c_new, r_new) = (c + step.xyz(), r + step.w);
                Some(((c_new, r_new), cost(&c_new, r_new)))
            },
        );
        let Some(((c_new, r_new), next, converged)) = accepted else {
            break;
        };
        (c, r, current) = (c_new, r_new, next);
        if converged {
            break;
        }
    }
    (r.is_finite() && r > 0.0 && c.coords.iter().all(|v| v.is_finite())).then_some((c, r))
}

/// Mean resultant length of the unit directions from `center` to `points[inliers]`: 1 for a
/// single direction, `(1 + cos θ) / 2` for a cap of half-angle `θ` sampled uniformly by area, 0 for
/// a whole sphere. `1 − R` is the covered fraction of the sphere's area for such a cap.
pub(crate) fn cap_resultant(
    points: &[Point3<f64>],
    inliers: &[usize],
    center: &Point3<f64>,
) -> f64 {
    let mut mean_dir = Vector3::zeros();
    for &k in inliers {
        let d = points[k] - center;
        let n = d.norm();
        if n > 0.0 {
            mean_dir += d / n;
        }
    }
    mean_dir.norm() / inliers.len().max(1) as f64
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
            residual_scale_m: 0.0,
            band_m: 0.0025,
            covariance: Matrix4::zeros(),
            coverage: 0.5,
            spheroid: None,
            size: size::sphere_size(1.0, &Matrix4::zeros(), 10.0, 0.0),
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

    /// Three disjoint pieces of one apple (each 16 points over a 20° cap, σ = 0.5 mm), each too
    /// small and too narrow to be a sphere on its own: they are kept as fragments, merged, and come
    /// back as one sphere. Without the fragment merging this cloud gives no sphere.
    #[test]
    fn three_small_pieces_of_one_apple_are_merged_into_one_sphere() {
        let c = Point3::new(0.1, 0.5, 0.6);
        let r = 0.04;
        let axes: [Vector3<f64>; 3] = [
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.8, -0.6, 0.0).normalize(),
            Vector3::new(-0.3, -0.6, 0.75).normalize(),
        ];
        let mut state = 12_345u64;
        let mut next = || {
            // SplitMix64: a fixed, dependency-free stream for the test.
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pts = Vec::new();
        for axis in axes {
            let helper = if axis.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let a = axis.cross(&helper).normalize();
            let b = axis.cross(&a);
            for _ in 0..16 {
                let theta = 20f64.to_radians() * next().sqrt();
                let phi = std::f64::consts::TAU * next();
                let u = axis * theta.cos() + (a * phi.cos() + b * phi.sin()) * theta.sin();
                let noise = 0.0005 * (next() + next() + next() - 1.5) * 2.0;
                pts.push(c + u * (r + noise));
            }
        }
        let spheres = fit_spheres(&pts, &FitParams::default(), 3).unwrap();
        assert_eq!(spheres.len(), 1, "{spheres:?}");
        assert!(
            (spheres[0].center - c).norm() < 2e-3,
            "{:?}",
            spheres[0].center
        );
        assert!((spheres[0].radius - r).abs() < 2e-3);
        assert!(spheres[0].inlier_indices.len() >= 40);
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
