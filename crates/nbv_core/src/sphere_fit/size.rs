//! Per-apple size: diameter and volume with 95 % intervals, from the sphere or from an oblate
//! spheroid refined from it.
//!
//! **Covariance.** For the robust (Cauchy) fit with residual scale `s` (1.4826 · MAD) and the
//! Jacobian `J` of the radial residuals at the solution, the covariance of the parameters is
//! `Σ = s² · A / B² · (JᵀJ)⁻¹ + δ² · m · (JᵀJ)⁻¹ + β² · e_r e_rᵀ` with `A = Σψ(uᵢ)² / (n − p)`,
//! `B = Σψ'(uᵢ) / n`, `uᵢ = eᵢ / s`: Huber's asymptotic covariance of an M-estimator, plus two
//! **model-error terms** for the errors the noise model leaves out and that do not average out
//! over neighbouring points (the fruit is not exactly the fitted shape, voxel means sit a fraction
//! of a millimetre inside the surface, flying pixels inside the limb's chord pull the surface in,
//! depth has a bias):
//! - the **local** part, of size `δ = hypot(δ̂, model_error_m)`, with `δ̂` the systematic part of
//!   the residuals (residuals averaged per cell of a cube map of directions, minus what white
//!   noise of scale `s` leaves in a cell average) and `model_error_m` what they may not show,
//!   taken as correlated over patches of `r / 4` and independent between patches, so it counts
//!   `m` times (`m` = points per patch, from the point count and the covered area);
//! - the **uniform** part, `β = model_error_m` (default 0.3 mm): a bias of the whole surface
//!   along its normals, which the residuals cannot show because a sphere absorbs it into its
//!   radius exactly (the points `p + β n̂` lie on the sphere of radius `r + β` with the same
//!   centre). It does not average over points or patches, so it adds `β²` to the radius's
//!   variance alone (`e_r` the radius's unit vector); for the spheroid it moves both radii
//!   together (`β²` on their variances and their covariance). On data without such a bias the
//!   intervals are therefore conservative.
//!
//! **Small caps.** Both terms carry `(JᵀJ)⁻¹`, which on a small cap grows like `θ⁻⁴` with the
//! cap's half-angle `θ` along the flat valley in which centre and radius trade off: that is the
//! inflation for small caps, and why — a given error in the surface moves a small cap's radius by
//! many times its size. The t quantile below covers the extra spread of a MAD scale from few
//! points.
//!
//! **Shape error of the caliper diameter.** The covariance above is that of the model's
//! parameters: how well the data fix the sphere's (or spheroid's) radius. A caliper does not
//! read that radius: it reads the widest width of the fruit across its stem axis, one extreme
//! chord of a lopsided, conic fruit with a stem cavity and a calyx basin, while a sphere fitted
//! to its surface reports an average radius (between the polar and the equatorial one of an
//! oblate fruit) and a spheroid an average equatorial radius. Their difference is a property of
//! the individual fruit that no residual shows: it does not shrink with more points or more
//! views. It is modelled as independent of the fit, proportional to the size (shape deviations
//! scale with the fruit): `σ_D² = (2 σ_r)² + (κ D)²`, `κ` =
//! [`super::FitParams::shape_error_fraction`]. The default `κ = 0.0225` is **empirical**: the
//! value at which the 95 % diameter interval covers the mesh's caliper diameter for 95 % of the
//! apples that `nbv` matched after 6 moves on `suite:orchard-wide` (generator seeds 2000–2029,
//! disjoint from `suite:orchard`'s 1000–1029; 325 apples, 0.951; with the `auto` shape model;
//! the fit's inputs re-fitted offline for κ from 0 to 0.04). It was not tuned on
//! `suite:orchard`, where the calibration is reported. The diagnosis behind it
//! (`suite:orchard`, `nbv`, 6 moves, κ = 0): the diameter interval had a median `σ_D` of
//! 0.67 mm, nearly all of it the uniform bias term, while the errors against the caliper
//! diameter had a standard deviation of 1.5 mm, about the same at every surface coverage
//! (and 1.8 mm after 3 moves: the part more views remove is small), and the volume interval
//! already covered the true volume for 89–96 % of apples (3 and 6 moves). So the volume interval carries no shape term. With it the intervals
//! are wider than the errors near their centre (errors are heavy-tailed: at nominal 50 %
//! about 65–70 % are covered) and calibrated in the tails (95–99 %).
//!
//! **Intervals.** Diameter `D = 2r` (or `2a`): `D ± t σ_D`, with `t` the 97.5 % quantile of
//! Student's t with `0.37 (n − p)` degrees of freedom (the MAD's efficiency; 1.96 for large `n`). Volume: for the sphere the
//! interval of `r` mapped through `4/3 π r³` (monotone, so exact for that interval); for the
//! spheroid `V = 4/3 π a² b` with the delta method, `V ± 1.96 σ_V`, clamped at 0.
//!
//! **Spheroid rule.** The spheroid (centre, unit polar axis, equatorial radius `a`, polar radius
//! `b`) is fitted when the inliers cover at least [`SPHEROID_MIN_COVERAGE`] of the sphere's area
//! (`1 − R`, with `R` the mean resultant length of their directions from the centre: a cap of
//! half-angle `θ` covers `(1 − cos θ) / 2` and has `R = (1 + cos θ) / 2`): on less, the two radii
//! are not both observable. A linear screen comes first: the spheroid is tried only when the
//! sphere's residuals hold a significant quadrupole (`quadrupole_axis`), whose axis starts the fit
//! (`a = 1.02 r`, `b = 0.92 r` for an oblate pattern); the fit minimises the same Cauchy loss at
//! the sphere's scale on the radial residual `‖p − c‖ − ρ(û)` (`ρ` the spheroid's radius in
//! direction `û`), with an analytic Jacobian. It is **used** when `0.6 ≤ b/a ≤ 1.15`, its `σ_a` is at most the
//! sphere's `σ_r` plus [`SPHEROID_MAX_EXTRA_SIGMA_M`], and it lowers the robust cost by more than
//! the BIC penalty of its three extra parameters (`Δcost / s² > 1.5 · ln n`); otherwise the
//! sphere gives the size.

use nalgebra::{DMatrix, DVector, Matrix4, Point3, SMatrix, SVector, Vector3, Vector4};

use super::lm::{basis, damped_step};
use super::robust::CAUCHY_K;

/// The spheroid's Levenberg–Marquardt runs on at most this many of the inliers (an even stride).
const SPHEROID_FIT_MAX_POINTS: usize = 1500;

/// Two-sided 95 % quantile of the standard normal.
pub const Z95: f64 = 1.959_964;

/// Fewest covered share of the sphere's area (`1 − R`) for a spheroid fit: 40 %, a cap of
/// half-angle 78°.
pub const SPHEROID_MIN_COVERAGE: f64 = 0.4;

/// The spheroid is used only if its equatorial radius is at most this much less certain than the
/// sphere's radius (m).
pub const SPHEROID_MAX_EXTRA_SIGMA_M: f64 = 0.0005;

/// The spheroid is used only if its radii differ by more than this many standard deviations of
/// `a − b` (the model-error term included): a fruit indistinguishable from a sphere keeps the
/// sphere, whose radius is better determined.
pub const SPHEROID_MIN_FLATTENING_SIGMAS: f64 = 3.0;

/// Which model gave an apple's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeModel {
    /// The sphere (centre, radius).
    Sphere,
    /// An oblate (or prolate) spheroid refined from the sphere.
    Spheroid,
}

impl ShapeModel {
    /// `"sphere"` or `"spheroid"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sphere => "sphere",
            Self::Spheroid => "spheroid",
        }
    }
}

/// Which models [`super::fit_spheres`] may use for the size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeChoice {
    /// The spheroid where the rule in the module docs allows it, else the sphere.
    Auto,
    /// Always the sphere.
    Sphere,
}

/// A spheroid: a centre, a unit polar axis, an equatorial and a polar radius.
#[derive(Debug, Clone, PartialEq)]
pub struct Spheroid {
    /// Centre, in the frame of the input points.
    pub center: Point3<f64>,
    /// Unit polar axis (sign arbitrary).
    pub axis: Vector3<f64>,
    /// Equatorial radius `a` (m).
    pub equatorial_radius_m: f64,
    /// Polar radius `b` (m); `b < a` is oblate.
    pub polar_radius_m: f64,
    /// Covariance of `(cx, cy, cz, a, b)` (m²), the axis's uncertainty marginalised out.
    pub covariance: SMatrix<f64, 5, 5>,
}

impl Spheroid {
    /// The spheroid's radius in unit direction `u`.
    fn radius_along(axis: &Vector3<f64>, a: f64, b: f64, u: &Vector3<f64>) -> f64 {
        let c = u.dot(axis);
        let s2 = (1.0 - c * c).max(0.0);
        1.0 / (s2 / (a * a) + c * c / (b * b)).sqrt()
    }
}

/// An apple's size with its 95 % intervals and the model that gave it.
#[derive(Debug, Clone, PartialEq)]
pub struct Size {
    /// The model that gave the numbers.
    pub model: ShapeModel,
    /// Equatorial diameter (m), as a caliper reads it.
    pub diameter_m: f64,
    /// 95 % interval of the diameter (m).
    pub diameter_ci95_m: (f64, f64),
    /// Volume (m³).
    pub volume_m3: f64,
    /// 95 % interval of the volume (m³).
    pub volume_ci95_m3: (f64, f64),
}

/// Cube-map cells per face edge for the systematic-residual estimate.
const SYSTEMATIC_CELLS: usize = 8;

/// Fewest points in a cell for it to count in the systematic-residual estimate.
const SYSTEMATIC_MIN_PER_CELL: usize = 3;

/// Efficiency of the MAD relative to the standard deviation for Gaussian data: a MAD scale from
/// `n` points is as uncertain as a standard deviation from `0.37 n`.
const MAD_EFFICIENCY: f64 = 0.37;

/// The two-sided 95 % quantile of Student's t with `nu` degrees of freedom (Cornish–Fisher
/// expansion about the normal quantile; `nu` is clamped to at least 3, where it is within 1 %).
pub fn t95(nu: f64) -> f64 {
    let nu = nu.max(3.0);
    let z = Z95;
    let z3 = z * z * z;
    let z5 = z3 * z * z;
    let z7 = z5 * z * z;
    z + (z3 + z) / (4.0 * nu)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * nu * nu)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * nu * nu * nu)
}

/// Size of the systematic part of the residuals `e` at unit directions `u` (m): the residuals are
/// averaged per cell of a cube map of the directions ([`SYSTEMATIC_CELLS`]² cells per face, about
/// `r / 4` across), and `δ̂² = Σ m_c (ē_c² − s² / m_c) / Σ m_c` over cells with at least
/// [`SYSTEMATIC_MIN_PER_CELL`] points, clamped at 0: white noise of scale `s` averages to
/// `s² / m_c` per cell, a shape the model does not follow (an oblate fruit under a sphere) does not.
pub(crate) fn systematic_residual_m(e: &[f64], u: &[Vector3<f64>], scale_m: f64) -> f64 {
    let m = SYSTEMATIC_CELLS;
    let mut sums = vec![(0.0f64, 0usize); 6 * m * m];
    for (ei, ui) in e.iter().zip(u) {
        let k = (0..3)
            .max_by(|&a, &b| ui[a].abs().total_cmp(&ui[b].abs()))
            .unwrap_or(0);
        let face = 2 * k + usize::from(ui[k] < 0.0);
        let major = ui[k].abs().max(1e-12);
        let (j, l) = ((k + 1) % 3, (k + 2) % 3);
        let cell = |v: f64| (((v / major + 1.0) * 0.5 * m as f64) as usize).min(m - 1);
        let idx = (face * m + cell(ui[j])) * m + cell(ui[l]);
        sums[idx].0 += ei;
        sums[idx].1 += 1;
    }
    let (mut num, mut den) = (0.0, 0.0);
    for &(sum, count) in &sums {
        if count >= SYSTEMATIC_MIN_PER_CELL {
            let c = count as f64;
            let mean = sum / c;
            num += c * (mean * mean - scale_m * scale_m / c);
            den += c;
        }
    }
    if den > 0.0 {
        (num / den).max(0.0).sqrt()
    } else {
        0.0
    }
}

/// Correlation length of the model error, as a fraction of the radius.
const CORRELATION_LENGTH_FRACTION: f64 = 0.25;

/// Points per correlation cell: `n` points spread over `coverage · 4π r²` with cells of
/// `(CORRELATION_LENGTH_FRACTION · r)²`; at least 1.
fn correlation_group(n: usize, coverage: f64) -> f64 {
    let cell_share = CORRELATION_LENGTH_FRACTION * CORRELATION_LENGTH_FRACTION
        / (4.0 * std::f64::consts::PI * coverage.max(1e-3));
    (n as f64 * cell_share).max(1.0)
}

/// Cauchy ψ and ψ' at `u = e / s`.
fn psi(u: f64) -> (f64, f64) {
    let q = (u / CAUCHY_K) * (u / CAUCHY_K);
    (u / (1.0 + q), (1.0 - q) / ((1.0 + q) * (1.0 + q)))
}

/// `A / B²` of the sandwich for residuals `e` at scale `s` with `p` parameters.
fn sandwich_factor(e: &[f64], s: f64, p: usize) -> f64 {
    let n = e.len();
    if n <= p {
        return f64::INFINITY;
    }
    let (mut a, mut b) = (0.0, 0.0);
    for &ei in e {
        let (ps, dps) = psi(ei / s);
        a += ps * ps;
        b += dps;
    }
    let a = a / (n - p) as f64;
    // ψ' can be negative far out; a fit dominated by such points has no useful information.
    let b = (b / n as f64).max(0.1);
    a / (b * b)
}

/// Covariance of `(cx, cy, cz, r)` of the sphere fitted to `points` (see the module docs) and
/// the degrees of freedom of its scale.
pub(crate) fn sphere_covariance(
    points: &[Point3<f64>],
    center: &Point3<f64>,
    radius: f64,
    scale_m: f64,
    model_error_m: f64,
) -> (Matrix4<f64>, f64) {
    let mut jtj = Matrix4::<f64>::zeros();
    let mut e = Vec::with_capacity(points.len());
    let mut u = Vec::with_capacity(points.len());
    for p in points {
        let d = p - center;
        let n = d.norm();
        if n <= 1e-12 {
            continue;
        }
        let dir = d / n;
        let j = Vector4::new(-dir.x, -dir.y, -dir.z, -1.0);
        jtj += j * j.transpose();
        e.push(n - radius);
        u.push(dir);
    }
    let nu = MAD_EFFICIENCY * (e.len() as f64 - 4.0);
    // A (numerically) singular JᵀJ, e.g. on a sphere kilometres wide fitted to a few points:
    // the parameters are undetermined (and 0 · ∞ would turn the exact-data noise term into NaN).
    let Some(inv) = jtj
        .try_inverse()
        .filter(|m| m.iter().all(|v| v.is_finite()))
    else {
        return (Matrix4::from_diagonal_element(f64::INFINITY), nu);
    };
    let noise = scale_m * scale_m * sandwich_factor(&e, scale_m, 4);
    let coverage = 1.0 - u.iter().sum::<Vector3<f64>>().norm() / u.len().max(1) as f64;
    let delta = systematic_residual_m(&e, &u, scale_m).hypot(model_error_m);
    let group = correlation_group(e.len(), coverage);
    let systematic = inv * (delta * delta * group);
    let mut covariance = inv * noise + systematic;
    covariance[(3, 3)] += model_error_m * model_error_m;
    if !covariance.iter().all(|v| v.is_finite()) {
        // Overflow on a degenerate fit: undetermined, not NaN (found by the fit_spheres fuzz
        // target on a sphere 8 km wide fitted to four points).
        return (Matrix4::from_diagonal_element(f64::INFINITY), nu);
    }
    (covariance, nu)
}

/// Standard deviation of the caliper diameter `d` (m) of a model whose diameter has standard
/// deviation `sigma_d` (m): the model's own uncertainty and the shape error `κ d` (module docs),
/// independent.
pub(crate) fn caliper_sigma_m(d: f64, sigma_d: f64, shape_error_fraction: f64) -> f64 {
    sigma_d.hypot(shape_error_fraction * d)
}

/// Size from the sphere and its covariance, with the t quantile for `nu` degrees of freedom and
/// the caliper shape error `shape_error_fraction` on the diameter (module docs).
pub(crate) fn sphere_size(
    radius: f64,
    covariance: &Matrix4<f64>,
    nu: f64,
    shape_error_fraction: f64,
) -> Size {
    let sigma_r = covariance[(3, 3)].max(0.0).sqrt();
    let q = t95(nu);
    let r_lo = (radius - q * sigma_r).max(0.0);
    let r_hi = radius + q * sigma_r;
    let volume = |r: f64| 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let d = 2.0 * radius;
    let sigma_d = caliper_sigma_m(d, 2.0 * sigma_r, shape_error_fraction);
    Size {
        model: ShapeModel::Sphere,
        diameter_m: d,
        diameter_ci95_m: ((d - q * sigma_d).max(0.0), d + q * sigma_d),
        volume_m3: volume(radius),
        volume_ci95_m3: (volume(r_lo), volume(r_hi)),
    }
}

/// Spheroid parameters during the fit: centre, axis, `a`, `b`.
#[derive(Debug, Clone, Copy)]
struct State {
    center: Point3<f64>,
    axis: Vector3<f64>,
    a: f64,
    b: f64,
}

impl State {
    fn residual(&self, p: &Point3<f64>) -> f64 {
        let d = p - self.center;
        let n = d.norm();
        if n <= 1e-12 {
            return -self.a;
        }
        n - Spheroid::radius_along(&self.axis, self.a, self.b, &(d / n))
    }

    /// The state moved by `step` = (dc (3), dα, dβ, da, db) with the axis turned in `basis`.
    fn moved(&self, step: &SVector<f64, 7>, basis: &(Vector3<f64>, Vector3<f64>)) -> Self {
        let axis = (self.axis + basis.0 * step[3] + basis.1 * step[4]).normalize();
        Self {
            center: self.center + Vector3::new(step[0], step[1], step[2]),
            axis,
            a: self.a + step[5],
            b: self.b + step[6],
        }
    }
}

fn cauchy_cost(points: &[Point3<f64>], state: &State, s: f64) -> f64 {
    let ks2 = (CAUCHY_K * s) * (CAUCHY_K * s);
    points
        .iter()
        .map(|p| {
            let e = state.residual(p);
            0.5 * ks2 * (e * e / ks2).ln_1p()
        })
        .sum()
}

/// The residual of `p` and its gradient over (dc (3), dα, dβ, da, db), analytic: with
/// `d = p − c`, `û = d / ‖d‖`, `c_w = û·w`, `ρ = (sin²/a² + c_w²/b²)^(−1/2)` and
/// `ρ' = ∂ρ/∂c_w = −ρ³ c_w (1/b² − 1/a²)`: `∂e/∂c = −û + ρ' (w − c_w û) / ‖d‖`,
/// `∂e/∂α = −ρ' (û·basis₀)`, `∂e/∂β = −ρ' (û·basis₁)`, `∂e/∂a = −ρ³ sin² / a³`,
/// `∂e/∂b = −ρ³ c_w² / b³`.
fn residual_and_gradient(
    state: &State,
    basis: &(Vector3<f64>, Vector3<f64>),
    p: &Point3<f64>,
) -> (f64, SVector<f64, 7>) {
    let d = p - state.center;
    let n = d.norm();
    if n <= 1e-12 {
        return (-state.a, SVector::zeros());
    }
    let u = d / n;
    let cw = u.dot(&state.axis);
    let s2 = (1.0 - cw * cw).max(0.0);
    let (a, b) = (state.a, state.b);
    let rho = 1.0 / (s2 / (a * a) + cw * cw / (b * b)).sqrt();
    let rho3 = rho * rho * rho;
    let drho_dc = -rho3 * cw * (1.0 / (b * b) - 1.0 / (a * a));
    let dc = -u + (state.axis - u * cw) * (drho_dc / n);
    let grad = SVector::<f64, 7>::from_column_slice(&[
        dc.x,
        dc.y,
        dc.z,
        -drho_dc * u.dot(&basis.0),
        -drho_dc * u.dot(&basis.1),
        -rho3 * s2 / (a * a * a),
        -rho3 * cw * cw / (b * b * b),
    ]);
    (n - rho, grad)
}

/// Jacobian rows (n × 7) of the residuals at `state`.
fn jacobian(points: &[Point3<f64>], state: &State) -> DMatrix<f64> {
    let basis = basis(&state.axis);
    let mut jac = DMatrix::<f64>::zeros(points.len(), 7);
    for (i, p) in points.iter().enumerate() {
        let (_, g) = residual_and_gradient(state, &basis, p);
        for k in 0..7 {
            jac[(i, k)] = g[k];
        }
    }
    jac
}

/// Cauchy-loss Levenberg–Marquardt for the spheroid from `start`.
fn refine(points: &[Point3<f64>], start: State, s: f64) -> Option<(State, f64)> {
    let ks2 = (CAUCHY_K * s) * (CAUCHY_K * s);
    let mut state = start;
    let mut current = cauchy_cost(points, &state, s);
    let mut lambda = 1e-3;
    for _ in 0..40 {
        let basis = basis(&state.axis);
        let mut jtj = SMatrix::<f64, 7, 7>::zeros();
        let mut jte = SVector::<f64, 7>::zeros();
        for p in points {
            let (e, row) = residual_and_gradient(&state, &basis, p);
            let w = 1.0 / (1.0 + e * e / ks2);
            jtj += row * row.transpose() * w;
            jte += row * (w * e);
        }
        let stops = |n: f64| n.is_nan() || n <= 1e-11;
        let accepted = damped_step(&jtj, &jte, &mut lambda, current, 1e-12, stops, |step| {
            let next_state = state.moved(step, &basis);
            (next_state.a > 0.0 && next_state.b > 0.0)
                .then(|| (next_state, cauchy_cost(points, &next_state, s)))
        });
        let Some((next_state, next, converged)) = accepted else {
            break;
        };
        (state, current) = (next_state, next);
        if converged {
            break;
        }
    }
    let finite = state.a.is_finite()
        && state.b.is_finite()
        && state.center.coords.iter().all(|v| v.is_finite())
        && state.axis.iter().all(|v| v.is_finite());
    (finite && state.a > 0.0 && state.b > 0.0).then_some((state, current))
}

/// The spheroid refined from the sphere along the axis of the residuals' quadrupole (on at most
/// [`SPHEROID_FIT_MAX_POINTS`] of them, an even stride); `None` when the quadrupole is not
/// significant (no flattening to fit).
fn best_spheroid(
    points: &[Point3<f64>],
    center: &Point3<f64>,
    radius: f64,
    scale_m: f64,
) -> Option<(State, f64)> {
    // The fit runs on at most SPHEROID_FIT_MAX_POINTS (an even stride); the cost comparison and the
    // covariance use every point.
    let stride = points.len().div_ceil(SPHEROID_FIT_MAX_POINTS).max(1);
    let sample: Vec<Point3<f64>> = points.iter().step_by(stride).copied().collect();
    let axis = quadrupole_axis(&sample, center, radius, scale_m)?;
    let (axis, oblate) = axis;
    let (a, b) = if oblate {
        (1.02 * radius, 0.92 * radius)
    } else {
        (0.98 * radius, 1.08 * radius)
    };
    let start = State {
        center: *center,
        axis,
        a,
        b,
    };
    refine(&sample, start, scale_m)
}

/// The axis of the quadrupole in the sphere's residuals and whether it is oblate, or `None` when the
/// quadrupole is not significant. A spheroid close to the sphere differs from it, to first order,
/// by `ρ(û) − r ∝ (b − a) (û·w)²`: a symmetric traceless quadrupole `ûᵀ Q û` with `w` the
/// eigenvector of `Q` whose eigenvalue stands apart, negative for an oblate fruit. `e` is regressed
/// on `1, û` (monopole and dipole: what a sphere can still absorb) and the five quadrupole terms;
/// the quadrupole is significant when it lowers the residual sum of squares by more than
/// `5 ln n` residual scales squared (a BIC-like test for its five parameters).
fn quadrupole_axis(
    points: &[Point3<f64>],
    center: &Point3<f64>,
    radius: f64,
    scale_m: f64,
) -> Option<(Vector3<f64>, bool)> {
    let mut full = SMatrix::<f64, 9, 9>::zeros();
    let mut rhs = SVector::<f64, 9>::zeros();
    let mut ss = 0.0;
    for p in points {
        let d = p - center;
        let n = d.norm();
        if n <= 1e-12 {
            continue;
        }
        let u = d / n;
        let e = n - radius;
        let x = SVector::<f64, 9>::from_column_slice(&[
            1.0,
            u.x,
            u.y,
            u.z,
            u.x * u.x - u.z * u.z,
            u.y * u.y - u.z * u.z,
            u.x * u.y,
            u.x * u.z,
            u.y * u.z,
        ]);
        full += x * x.transpose();
        rhs += x * e;
        ss += e * e;
    }
    let reduced = full.fixed_view::<4, 4>(0, 0).into_owned();
    let rhs_reduced = rhs.fixed_rows::<4>(0).into_owned();
    let beta_full = full.cholesky()?.solve(&rhs);
    let beta_reduced = reduced.cholesky()?.solve(&rhs_reduced);
    // Residual sums of squares of the two linear fits: ss − βᵀ Xᵀe.
    let ss_full = ss - beta_full.dot(&rhs);
    let ss_reduced = ss - beta_reduced.dot(&rhs_reduced);
    let n = points.len() as f64;
    let gain = ss_reduced - ss_full;
    if gain.is_nan() || gain <= 5.0 * n.ln() * scale_m * scale_m {
        return None;
    }
    let (qxx, qyy) = (beta_full[4], beta_full[5]);
    let q = nalgebra::Matrix3::new(
        qxx,
        0.5 * beta_full[6],
        0.5 * beta_full[7],
        0.5 * beta_full[6],
        qyy,
        0.5 * beta_full[8],
        0.5 * beta_full[7],
        0.5 * beta_full[8],
        -qxx - qyy,
    );
    let eigen = q.symmetric_eigen();
    let apart = |i: usize| {
        let others: f64 = (0..3)
            .filter(|&j| j != i)
            .map(|j| eigen.eigenvalues[j])
            .sum();
        (eigen.eigenvalues[i] - 0.5 * others).abs()
    };
    let i = (0..3).max_by(|&x, &y| apart(x).total_cmp(&apart(y)))?;
    let axis = eigen
        .eigenvectors
        .column(i)
        .into_owned()
        .try_normalize(1e-12)?;
    Some((axis, eigen.eigenvalues[i] < 0.0))
}

/// The spheroid and its size when the rule in the module docs allows it, else `None`.
#[allow(clippy::too_many_arguments)] // the fit, its scale, the sphere it starts from, two error sizes
pub(crate) fn spheroid_size(
    points: &[Point3<f64>],
    center: &Point3<f64>,
    radius: f64,
    scale_m: f64,
    model_error_m: f64,
    shape_error_fraction: f64,
    sphere_covariance: &Matrix4<f64>,
    coverage: f64,
) -> Option<(Spheroid, Size)> {
    if coverage < SPHEROID_MIN_COVERAGE || points.len() < 20 {
        return None;
    }
    let sphere_state = State {
        center: *center,
        axis: Vector3::z(),
        a: radius,
        b: radius,
    };
    let sphere_cost = cauchy_cost(points, &sphere_state, scale_m);
    let (state, _) = best_spheroid(points, center, radius, scale_m)?;
    let cost = cauchy_cost(points, &state, scale_m);
    let ratio = state.b / state.a;
    let n = points.len() as f64;
    let bic_gain = (sphere_cost - cost) / (scale_m * scale_m);
    if !(0.6..=1.15).contains(&ratio) || bic_gain <= 1.5 * n.ln() {
        return None;
    }
    // Covariance of the 7 parameters, then the (c, a, b) block.
    let jac = jacobian(points, &state);
    let e: Vec<f64> = points.iter().map(|p| state.residual(p)).collect();
    let u: Vec<Vector3<f64>> = points
        .iter()
        .map(|p| {
            (p - state.center)
                .try_normalize(1e-12)
                .unwrap_or_else(Vector3::z)
        })
        .collect();
    let jtj = jac.transpose() * &jac;
    let inv = jtj.try_inverse()?;
    let delta = systematic_residual_m(&e, &u, scale_m).hypot(model_error_m);
    let group = correlation_group(points.len(), coverage);
    let factor = scale_m * scale_m * sandwich_factor(&e, scale_m, 7) + delta * delta * group;
    let q = t95(MAD_EFFICIENCY * (n - 7.0));
    let full: DMatrix<f64> = inv * factor;
    let pick = [0usize, 1, 2, 5, 6];
    let mut covariance = SMatrix::<f64, 5, 5>::from_fn(|i, j| full[(pick[i], pick[j])]);
    // The uniform surface bias moves both radii together (module docs).
    let bias2 = model_error_m * model_error_m;
    for (i, j) in [(3, 3), (4, 4), (3, 4), (4, 3)] {
        covariance[(i, j)] += bias2;
    }
    let sigma_a = covariance[(3, 3)].max(0.0).sqrt();
    let sigma_r = sphere_covariance[(3, 3)].max(0.0).sqrt();
    let sigma_flat = (covariance[(3, 3)] + covariance[(4, 4)] - 2.0 * covariance[(3, 4)])
        .max(0.0)
        .sqrt();
    let too_uncertain = sigma_a.is_nan() || sigma_a > sigma_r + SPHEROID_MAX_EXTRA_SIGMA_M;
    let flattening = (state.a - state.b).abs();
    if too_uncertain
        || flattening.is_nan()
        || flattening <= SPHEROID_MIN_FLATTENING_SIGMAS * sigma_flat
    {
        return None;
    }
    let (a, b) = (state.a, state.b);
    let volume = 4.0 / 3.0 * std::f64::consts::PI * a * a * b;
    let grad = DVector::from_vec(vec![
        8.0 / 3.0 * std::f64::consts::PI * a * b,
        4.0 / 3.0 * std::f64::consts::PI * a * a,
    ]);
    let ab = DMatrix::from_fn(2, 2, |i, j| covariance[(3 + i, 3 + j)]);
    let var_v = (grad.transpose() * ab * &grad)[(0, 0)].max(0.0);
    let sigma_v = var_v.sqrt();
    let spheroid = Spheroid {
        center: state.center,
        axis: state.axis,
        equatorial_radius_m: a,
        polar_radius_m: b,
        covariance,
    };
    let sigma_d = caliper_sigma_m(2.0 * a, 2.0 * sigma_a, shape_error_fraction);
    let size = Size {
        model: ShapeModel::Spheroid,
        diameter_m: 2.0 * a,
        diameter_ci95_m: ((2.0 * a - q * sigma_d).max(0.0), 2.0 * a + q * sigma_d),
        volume_m3: volume,
        volume_ci95_m3: ((volume - q * sigma_v).max(0.0), volume + q * sigma_v),
    };
    Some((spheroid, size))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn analytic_gradient_matches_central_differences() {
        let state = State {
            center: Point3::new(0.1, 0.2, 0.5),
            axis: Vector3::new(0.3, -0.2, 1.0).normalize(),
            a: 0.04,
            b: 0.034,
        };
        let basis = basis(&state.axis);
        for p in [
            Point3::new(0.13, 0.21, 0.52),
            Point3::new(0.1, 0.16, 0.49),
            Point3::new(0.08, 0.2, 0.535),
        ] {
            let (_, g) = residual_and_gradient(&state, &basis, &p);
            for k in 0..7 {
                let h = 1e-7;
                let mut step = SVector::<f64, 7>::zeros();
                step[k] = h;
                let plus = state.moved(&step, &basis).residual(&p);
                step[k] = -h;
                let minus = state.moved(&step, &basis).residual(&p);
                let fd = (plus - minus) / (2.0 * h);
                assert!(
                    (fd - g[k]).abs() < 1e-5 * (1.0 + fd.abs()),
                    "k {k}: {fd} vs {}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn shape_error_widens_the_diameter_interval_only() {
        let cov = Matrix4::from_diagonal_element(1e-8); // sigma_r = 0.1 mm
        let plain = sphere_size(0.04, &cov, 1e6, 0.0);
        let shaped = sphere_size(0.04, &cov, 1e6, 0.015);
        // Without the shape term: 2 r ± z 2 sigma_r.
        assert!((plain.diameter_ci95_m.1 - 0.08 - Z95 * 2e-4).abs() < 1e-9);
        // With it: sigma_D = hypot(2 sigma_r, kappa D) = hypot(0.2, 1.2) mm.
        let sigma_d = 0.2e-3f64.hypot(0.015 * 0.08);
        assert!((shaped.diameter_ci95_m.1 - 0.08 - Z95 * sigma_d).abs() < 1e-5 * sigma_d);
        assert!((0.08 - shaped.diameter_ci95_m.0 - Z95 * sigma_d).abs() < 1e-5 * sigma_d);
        assert_eq!(plain.volume_ci95_m3, shaped.volume_ci95_m3);
        assert_eq!(plain.diameter_m.to_bits(), shaped.diameter_m.to_bits());
    }

    #[test]
    fn t_quantile_matches_tables() {
        // Tables: t(0.975; 5) = 2.5706, t(0.975; 10) = 2.2281, t(0.975; 30) = 2.0423.
        assert!((t95(5.0) - 2.5706).abs() < 0.01, "{}", t95(5.0));
        assert!((t95(10.0) - 2.2281).abs() < 0.002);
        assert!((t95(30.0) - 2.0423).abs() < 0.001);
        assert!((t95(1e9) - Z95).abs() < 1e-6);
    }

    #[test]
    fn systematic_residual_sees_shape_not_noise() {
        let dirs: Vec<Vector3<f64>> = (0..2000)
            .map(|i| {
                let t = f64::from(i) + 0.5;
                let z = 1.0 - t / 2000.0;
                let phi = t * 2.399_963_229_728_653;
                let s = (1.0 - z * z).sqrt();
                Vector3::new(s * phi.cos(), s * phi.sin(), z)
            })
            .collect();
        // White noise of 1 mm (alternating signs in a scrambled order): about zero.
        let noise: Vec<f64> = (0..2000)
            .map(|i| if (i * 7919) % 13 < 6 { 1e-3 } else { -1e-3 })
            .collect();
        assert!(systematic_residual_m(&noise, &dirs, 1e-3) < 3e-4);
        // A smooth 1 mm pattern: about its RMS.
        let shape: Vec<f64> = dirs
            .iter()
            .map(|u| 1e-3 * (3.0 * u.z * u.z - 1.0) / 2.0)
            .collect();
        let d = systematic_residual_m(&shape, &dirs, 1e-5);
        assert!(d > 2e-4 && d < 1e-3, "{d}");
    }

    /// Points on a spheroid (uniform in direction, on the surface along the direction).
    fn spheroid_points(state: &State, n: usize, half_space: bool) -> Vec<Point3<f64>> {
        (0..n)
            .filter_map(|i| {
                let t = i as f64 + 0.5;
                let z = 1.0 - 2.0 * t / n as f64;
                let phi = t * 2.399_963_229_728_653;
                let s = (1.0 - z * z).sqrt();
                let u = Vector3::new(s * phi.cos(), s * phi.sin(), z);
                if half_space && u.x < -0.2 {
                    return None;
                }
                let rho = Spheroid::radius_along(&state.axis, state.a, state.b, &u);
                Some(state.center + u * rho)
            })
            .collect()
    }

    #[test]
    fn spheroid_is_recovered_from_the_sphere_when_the_surface_is_well_covered() {
        let truth = State {
            center: Point3::new(0.1, 0.2, 0.5),
            axis: Vector3::new(0.2, 0.1, 1.0).normalize(),
            a: 0.04,
            b: 0.035,
        };
        let pts = spheroid_points(&truth, 800, true);
        // A rough sphere start.
        let c = truth.center + Vector3::new(0.001, 0.0, 0.0);
        let r = 0.038;
        let cov = Matrix4::from_diagonal_element(1e-6);
        let (sph, size) = spheroid_size(&pts, &c, r, 1e-4, 0.0, 0.0, &cov, 0.6).unwrap();
        assert!((sph.equatorial_radius_m - 0.04).abs() < 1e-5, "{sph:?}");
        assert!((sph.polar_radius_m - 0.035).abs() < 1e-5, "{sph:?}");
        assert!(sph.axis.dot(&truth.axis).abs() > 0.9999);
        assert_eq!(size.model, ShapeModel::Spheroid);
        assert!((size.diameter_m - 0.08).abs() < 2e-5);
        let v = 4.0 / 3.0 * std::f64::consts::PI * 0.04 * 0.04 * 0.035;
        assert!((size.volume_m3 - v).abs() < 1e-3 * v);
        // Too little coverage: no spheroid.
        assert!(spheroid_size(&pts, &c, r, 1e-4, 0.0, 0.0, &cov, 0.3).is_none());
    }

    #[test]
    fn sphere_interval_widens_with_model_error_and_narrower_caps() {
        let c = Point3::origin();
        let cap = |half_angle: f64| -> Vec<Point3<f64>> {
            (0..500)
                .map(|i| {
                    let t = f64::from(i) + 0.5;
                    let z = 1.0 - (1.0 - half_angle.cos()) * t / 500.0;
                    let phi = t * 2.399_963_229_728_653;
                    let s = (1.0 - z * z).sqrt();
                    c + Vector3::new(s * phi.cos(), s * phi.sin(), z) * 0.04
                })
                .collect()
        };
        let sigma = |pts: &[Point3<f64>], delta: f64| {
            sphere_covariance(pts, &c, 0.04, 1e-3, delta).0[(3, 3)].sqrt()
        };
        let half = cap(std::f64::consts::FRAC_PI_2);
        let small = cap(0.5);
        assert!(sigma(&half, 0.0) < sigma(&half, 3e-4));
        // The local model error grows on the small cap (the flat centre-radius valley) ...
        assert!(sigma(&small, 3e-4) > 3.0 * sigma(&half, 3e-4));
        // ... and the uniform surface bias adds at least its square to the radius's variance,
        // on any cap (exact points: no noise, no systematic residual).
        for pts in [&half, &small] {
            let added = sigma(pts, 3e-4).powi(2) - sigma(pts, 0.0).powi(2);
            assert!(added >= 9e-8 * (1.0 - 1e-9), "{added}");
        }
        assert!(sigma(&half, 3e-4) >= 3e-4 * (1.0 - 1e-9));
        let (cov, nu) = sphere_covariance(&half, &c, 0.04, 1e-3, 3e-4);
        let size = sphere_size(0.04, &cov, nu, 0.0);
        assert!(size.diameter_ci95_m.0 < 0.08 && 0.08 < size.diameter_ci95_m.1);
        assert!(size.volume_ci95_m3.0 < size.volume_m3 && size.volume_m3 < size.volume_ci95_m3.1);
    }
}
