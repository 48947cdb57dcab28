//! Hemisphere-octant bins around an apple: which part of the apple's surface a point lies on.
//!
//! The sphere around an apple centre `c` is cut into 16 bins: 8 azimuth sectors of 45° times the
//! upper and lower hemispheres. Azimuth is measured counter-clockwise about world +z from `u`, the
//! horizontal unit vector from `c` toward `toward_in_world` (the robot base), so bin 0 always
//! starts on the side of the apple that faces the robot, whatever the apple's position.
//!
//! For a point `p`, with `d = p − c`:
//! - `φ = atan2(d · w, d · u)` wrapped into `[0, 2π)`, where `w = ẑ × u` (`u` turned 90°
//!   counter-clockwise); sector `s = ⌊φ / 45°⌋` clamped to `0..=7`;
//! - bin `= s` when `d.z ≥ 0` (upper hemisphere), `s + 8` when `d.z < 0` (lower).
//!
//! A point whose horizontal offset is exactly zero (straight above or below `c`, or `c` itself)
//! has `atan2(0, 0) = 0`, so `φ = 0` and it falls in sector 0 (bin 0 above or at `c`, bin 8
//! below).
//!
//! Front-facing bins ([`FRONT_BINS`]) are those whose sector centre is within 90° of `u`:
//! sectors 0, 1, 6, 7 in both hemispheres. A bin's centre direction ([`BinFrame::direction`]) is
//! the sector's middle azimuth `(s + 0.5)·45°` at elevation +45° (upper) or −45° (lower).

use std::f64::consts::{FRAC_PI_4, TAU};

use nalgebra::{Point3, Unit, Vector3};

use crate::error::check_finite3;
use crate::{NbvError, Result};

/// Number of bins around an apple: 8 azimuth sectors × 2 hemispheres.
pub const N_BINS: usize = 16;

/// Number of azimuth sectors per hemisphere.
pub const N_SECTORS: usize = 8;

/// Bins whose sector centre is within 90° of the direction toward the robot base, sorted.
pub const FRONT_BINS: [usize; 8] = [0, 1, 6, 7, 8, 9, 14, 15];

/// Horizontal offsets shorter than this (metres) make `toward_in_world` directly above or below
/// the centre, where the azimuth reference `u` is undefined.
pub const MIN_HORIZONTAL_M: f64 = 1e-9;

/// Voxels a surface crosses per `s²` of its area, averaged over the surface's orientations: a
/// plane with unit normal `n` crosses `(|n_x| + |n_y| + |n_z|)` cubes of edge `s` per `s²`, and
/// the mean of `|n_x|` over all directions is 1/2.
pub const SURFACE_VOXELS_PER_FACE: f64 = 1.5;

/// The points a fully observed bin of a sphere holds in a map of voxel means: one per voxel its
/// surface crosses, `1.5 · (π r² / 4) / s²` (a bin is 1/16 of the sphere's area `4π r²`).
///
/// The bins' fill rule (`min_bin_fill` of the planner) is a fraction of this. Over a sphere's
/// 16 bins the mean count of a dense sampling is 0.94–0.97 of it, one bin's 0.69–1.25 with how
/// the grid cuts it (the test `a_fully_seen_bin_holds_about_full_bin_points_surface_voxels`
/// bounds and prints both); a real scan fills somewhat less (a voxel that the surface only
/// grazes is rarely hit).
pub fn full_bin_points(radius_m: f64, voxel_size_m: f64) -> f64 {
    SURFACE_VOXELS_PER_FACE * std::f64::consts::PI * radius_m * radius_m
        / (4.0 * voxel_size_m * voxel_size_m)
}

/// Whether `bin` (in `0..16`) faces the robot base: its sector centre is within 90° of `u`.
pub fn is_front_bin(bin: usize) -> bool {
    bin < N_BINS && matches!(bin % N_SECTORS, 0 | 1 | 6 | 7)
}

/// Checks that `bin` is a valid bin index.
///
/// # Errors
/// [`NbvError::InvalidArgument`] naming `name` when `bin >= 16`.
pub fn check_bin(name: &'static str, bin: i64) -> Result<usize> {
    if (0..N_BINS as i64).contains(&bin) {
        Ok(bin as usize)
    } else {
        Err(NbvError::invalid(
            name,
            format!("must be a bin index in 0..=15, got {bin}"),
        ))
    }
}

/// The azimuth frame of one apple: its centre and the horizontal reference directions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinFrame {
    center: Point3<f64>,
    /// Horizontal unit vector from the centre toward `toward_in_world` (azimuth 0).
    u: Vector3<f64>,
    /// `ẑ × u`: horizontal unit vector at azimuth +90°.
    w: Vector3<f64>,
}

impl BinFrame {
    /// The bin frame of an apple at `center`, with azimuth 0 pointing at `toward_in_world`.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `center` or `toward_in_world` when a coordinate is not
    /// finite, and naming `toward_in_world` when it lies directly above or below `center`
    /// (horizontal distance below [`MIN_HORIZONTAL_M`]).
    pub fn new(center: [f64; 3], toward_in_world: [f64; 3]) -> Result<Self> {
        let center = Point3::from(check_finite3("center", center)?);
        let toward = Point3::from(check_finite3("toward_in_world", toward_in_world)?);
        let horizontal = Vector3::new(toward.x - center.x, toward.y - center.y, 0.0);
        let length = horizontal.norm();
        if length.is_nan() || length < MIN_HORIZONTAL_M {
            return Err(NbvError::invalid(
                "toward_in_world",
                format!(
                    "must not lie directly above or below center (horizontal distance {length} m, \
                     need at least {MIN_HORIZONTAL_M} m), got {:?} for center {:?}",
                    <[f64; 3]>::from(toward.coords),
                    <[f64; 3]>::from(center.coords)
                ),
            ));
        }
        let u = horizontal / length;
        let w = Vector3::new(-u.y, u.x, 0.0);
        Ok(Self { center, u, w })
    }

    /// The apple centre.
    pub fn center(&self) -> Point3<f64> {
        self.center
    }

    /// Horizontal unit vector from the centre toward `toward_in_world` (azimuth 0).
    pub fn toward_unit(&self) -> Vector3<f64> {
        self.u
    }

    /// The azimuth of `point` about world +z from `u`, counter-clockwise, in `[0, 2π)`.
    ///
    /// A point with no horizontal offset from the centre has azimuth 0.
    pub fn azimuth(&self, point: &Point3<f64>) -> f64 {
        let d = point - self.center;
        let phi = d.dot(&self.w).atan2(d.dot(&self.u));
        if phi < 0.0 {
            // phi + TAU may round to TAU for phi = -tiny: the sector clamp below handles it.
            phi + TAU
        } else {
            phi
        }
    }

    /// The bin (0..16) of a finite `point`; a non-finite point gets a meaningless bin, so check
    /// the input first (as [`bin_indices`] does).
    ///
    /// The sector is found by exact comparisons of `a = d · u` and `b = d · w` (the octant of
    /// `(a, b)`), which gives `⌊φ / 45°⌋` for `φ = atan2(b, a)` without calling `atan2`; on a
    /// sector boundary the point goes to the sector that starts there, as `⌊·⌋` says.
    pub fn bin_of(&self, point: &Point3<f64>) -> usize {
        let d = point - self.center;
        let sector = sector_of(d.dot(&self.u), d.dot(&self.w));
        if d.z >= 0.0 {
            sector
        } else {
            sector + N_SECTORS
        }
    }

    /// The centre direction of `bin` as a world unit vector: azimuth `(s + 0.5)·45°` from `u`,
    /// elevation +45° for the upper bins 0..8 and −45° for the lower bins 8..16.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `bin` when `bin >= 16`.
    pub fn direction(&self, bin: usize) -> Result<Unit<Vector3<f64>>> {
        let bin = check_bin("bin", bin as i64)?;
        let sector = bin % N_SECTORS;
        let azimuth = (sector as f64 + 0.5) * FRAC_PI_4;
        let elevation = if bin < N_SECTORS {
            FRAC_PI_4
        } else {
            -FRAC_PI_4
        };
        let horizontal = self.u * azimuth.cos() + self.w * azimuth.sin();
        let v = horizontal * elevation.cos() + Vector3::z() * elevation.sin();
        Ok(Unit::new_normalize(v))
    }

    /// Adds the bin of every point to `counts`.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `name` when a point has a non-finite coordinate.
    pub fn accumulate(
        &self,
        name: &'static str,
        points: impl IntoIterator<Item = Point3<f64>>,
        counts: &mut [u64; N_BINS],
    ) -> Result<()> {
        for (i, point) in points.into_iter().enumerate() {
            check_point(name, i, &point)?;
            counts[self.bin_of(&point)] += 1;
        }
        Ok(())
    }
}

/// `⌊atan2(b, a) / 45°⌋` with the angle wrapped into `[0, 2π)`, by comparisons; `(0, 0)` → 0.
fn sector_of(a: f64, b: f64) -> usize {
    if a == 0.0 && b == 0.0 {
        return 0;
    }
    // Fold the lower half-plane (φ ∈ [π, 2π)) onto the upper one by a half turn.
    let (a, b, first) = if b > 0.0 || (b == 0.0 && a > 0.0) {
        (a, b, 0)
    } else {
        (-a, -b, 4)
    };
    // Now φ ∈ [0, π): 0 below the diagonal b = a, 1 up to the +b axis, 2 up to b = -a, then 3.
    let within = if a > 0.0 {
        usize::from(b >= a)
    } else if b > -a {
        2
    } else {
        3
    };
    first + within
}

fn check_point(name: &'static str, row: usize, point: &Point3<f64>) -> Result<()> {
    if point.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(NbvError::invalid(
            name,
            format!(
                "must have finite coordinates, got {:?} in row {row}",
                <[f64; 3]>::from(point.coords)
            ),
        ))
    }
}

/// The bin (0..16) of every point around the apple at `center`.
///
/// # Errors
/// [`NbvError::InvalidArgument`] naming `points` for a non-finite point, `center` or
/// `toward_in_world` as in [`BinFrame::new`].
pub fn bin_indices(
    points: &[Point3<f64>],
    center: [f64; 3],
    toward_in_world: [f64; 3],
) -> Result<Vec<usize>> {
    let frame = BinFrame::new(center, toward_in_world)?;
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            check_point("points", i, p)?;
            Ok(frame.bin_of(p))
        })
        .collect()
}

/// The number of points in each of the 16 bins around the apple at `center`.
///
/// # Errors
/// As [`bin_indices`].
pub fn bin_counts(
    points: &[Point3<f64>],
    center: [f64; 3],
    toward_in_world: [f64; 3],
) -> Result<[u64; N_BINS]> {
    let frame = BinFrame::new(center, toward_in_world)?;
    let mut counts = [0; N_BINS];
    frame.accumulate("points", points.iter().copied(), &mut counts)?;
    Ok(counts)
}

/// The centre direction of `bin` around the apple at `center` (see [`BinFrame::direction`]).
///
/// # Errors
/// As [`BinFrame::new`] and [`BinFrame::direction`].
pub fn bin_direction(
    bin: usize,
    center: [f64; 3],
    toward_in_world: [f64; 3],
) -> Result<Unit<Vector3<f64>>> {
    BinFrame::new(center, toward_in_world)?.direction(bin)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is the failure report
mod tests {
    use super::*;

    const C: [f64; 3] = [0.8, -0.07, 0.6];
    const BASE: [f64; 3] = [0.0, 0.0, 0.0];

    fn frame() -> BinFrame {
        BinFrame::new([0.0, 0.0, 0.0], [1.0, 0.0, 5.0]).unwrap()
    }

    #[test]
    fn sector_zero_faces_the_base_and_sectors_run_counter_clockwise() {
        // u = +x: +x is azimuth 0, +y is 90° (sector 2), -x 180° (sector 4), -y 270° (sector 6).
        let f = frame();
        let bin = |x: f64, y: f64, z: f64| f.bin_of(&Point3::new(x, y, z));
        assert_eq!(bin(1.0, 0.1, 0.5), 0);
        assert_eq!(bin(-0.1, 1.0, 0.5), 2);
        assert_eq!(bin(0.1, 1.0, 0.5), 1);
        assert_eq!(bin(-1.0, 0.1, 0.5), 3);
        assert_eq!(bin(-1.0, -0.1, 0.5), 4);
        assert_eq!(bin(0.1, -1.0, 0.5), 6);
        assert_eq!(bin(1.0, -0.1, 0.5), 7);
        assert_eq!(bin(1.0, -0.1, -0.5), 15);
        assert_eq!(bin(1.0, 0.1, -0.5), 8);
    }

    #[test]
    fn octant_comparisons_agree_with_atan2_on_and_off_the_boundaries() {
        for k in 0..720 {
            let angle = f64::from(k) * TAU / 720.0;
            for r in [1e-6, 0.03, 7.0] {
                let (a, b) = (r * angle.cos(), r * angle.sin());
                let phi = b.atan2(a).rem_euclid(TAU);
                let expected = ((phi / FRAC_PI_4).floor() as usize).min(7);
                // Exactly on a boundary, rounding of cos/sin may put the point on either side.
                let on_boundary = k % 90 == 0;
                if !on_boundary {
                    assert_eq!(sector_of(a, b), expected, "angle {angle}");
                }
            }
        }
        // Exact boundaries: the sector that starts there.
        assert_eq!(sector_of(1.0, 0.0), 0);
        assert_eq!(sector_of(1.0, 1.0), 1);
        assert_eq!(sector_of(0.0, 1.0), 2);
        assert_eq!(sector_of(-1.0, 1.0), 3);
        assert_eq!(sector_of(-1.0, 0.0), 4);
        assert_eq!(sector_of(-1.0, -1.0), 5);
        assert_eq!(sector_of(0.0, -1.0), 6);
        assert_eq!(sector_of(1.0, -1.0), 7);
        assert_eq!(sector_of(1.0, -0.0), 0);
        assert_eq!(sector_of(1.0, -1e-300), 7);
    }

    #[test]
    fn points_on_the_vertical_axis_are_in_sector_zero() {
        let f = frame();
        assert_eq!(f.bin_of(&Point3::new(0.0, 0.0, 0.0)), 0);
        assert_eq!(f.bin_of(&Point3::new(0.0, 0.0, 1.0)), 0);
        assert_eq!(f.bin_of(&Point3::new(0.0, 0.0, -1.0)), 8);
        // -0.0 offsets do not flip the sector.
        assert_eq!(f.bin_of(&Point3::new(-0.0, -0.0, 1.0)), 0);
    }

    #[test]
    fn directions_are_in_their_own_bin_and_front_bins_face_the_base() {
        let f = BinFrame::new(C, BASE).unwrap();
        let c = Point3::from(C);
        for bin in 0..N_BINS {
            let v = f.direction(bin).unwrap();
            assert!((v.norm() - 1.0).abs() < 1e-12);
            assert_eq!(f.bin_of(&(c + v.into_inner() * 0.05)), bin);
            let horizontal = Vector3::new(v.x, v.y, 0.0);
            assert_eq!(
                horizontal.dot(&f.toward_unit()) > 0.0,
                FRONT_BINS.contains(&bin)
            );
            assert_eq!(is_front_bin(bin), FRONT_BINS.contains(&bin));
        }
        assert!(!is_front_bin(16));
    }

    #[test]
    fn bad_arguments_are_named() {
        let err = BinFrame::new(C, [0.8, -0.07, 2.0]).unwrap_err();
        assert!(err.to_string().starts_with("toward_in_world must not lie"));
        let err = BinFrame::new([f64::NAN, 0.0, 0.0], BASE).unwrap_err();
        assert!(err.to_string().starts_with("center must have finite"));
        let err = bin_direction(16, C, BASE).unwrap_err();
        assert!(err.to_string().starts_with("bin must be a bin index"));
        let err = bin_indices(&[Point3::new(0.0, f64::INFINITY, 0.0)], C, BASE).unwrap_err();
        assert!(err.to_string().contains("row 0"));
        assert_eq!(
            check_bin("bin", -1).unwrap_err().to_string(),
            "bin must be a bin index in 0..=15, got -1"
        );
    }

    #[test]
    fn counts_sum_to_the_number_of_points_and_empty_input_is_empty() {
        let points: Vec<_> = (0..100)
            .map(|i| {
                let t = f64::from(i) * 0.37;
                Point3::new(
                    C[0] + t.cos() * 0.05,
                    C[1] + t.sin() * 0.05,
                    C[2] + (t * 3.1).sin() * 0.04,
                )
            })
            .collect();
        let counts = bin_counts(&points, C, BASE).unwrap();
        assert_eq!(counts.iter().sum::<u64>(), 100);
        let indices = bin_indices(&points, C, BASE).unwrap();
        for (i, &b) in indices.iter().enumerate() {
            assert!(b < N_BINS, "point {i} got bin {b}");
        }
        assert!(bin_indices(&[], C, BASE).unwrap().is_empty());
        assert_eq!(bin_counts(&[], C, BASE).unwrap(), [0; N_BINS]);
    }

    #[test]
    fn a_fully_seen_bin_holds_about_full_bin_points_surface_voxels() {
        // Sample spheres densely (a Fibonacci lattice, ~40 points per voxel face), reduce the
        // points to one mean per voxel as the map does, and count the means in each bin.
        use std::collections::HashMap;
        for (r, s, offset) in [
            (0.045, 0.01, [0.0031, 0.0077, 0.0052]),
            (0.035, 0.01, [0.0093, 0.0011, 0.0068]),
            (0.045, 0.005, [0.0017, 0.0042, 0.0029]),
        ] {
            let center = [0.8 + offset[0], -0.07 + offset[1], 0.6 + offset[2]];
            let f = BinFrame::new(center, BASE).unwrap();
            let n = (40.0 * 4.0 * std::f64::consts::PI * r * r / (s * s)) as usize;
            let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
            let mut sums: HashMap<[i64; 3], (Vector3<f64>, f64)> = HashMap::new();
            for i in 0..n {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let rho = (1.0 - z * z).sqrt();
                let (sin, cos) = (golden * i as f64).sin_cos();
                let p = Vector3::new(
                    center[0] + r * rho * cos,
                    center[1] + r * rho * sin,
                    center[2] + r * z,
                );
                let key = [p.x, p.y, p.z].map(|c| (c / s).floor() as i64);
                let e = sums.entry(key).or_insert((Vector3::zeros(), 0.0));
                e.0 += p;
                e.1 += 1.0;
            }
            let mut counts = [0usize; N_BINS];
            for (sum, k) in sums.values() {
                counts[f.bin_of(&Point3::from(sum / *k))] += 1;
            }
            let expected = full_bin_points(r, s);
            // How the grid cuts a bin moves its count by up to about a third (measured 0.69-1.25
            // of the model here); over the sphere's 16 bins the model holds within a few percent
            // (measured 0.94-0.97: a grazed voxel's mean can fall off the bin's surface).
            for (bin, &count) in counts.iter().enumerate() {
                let ratio = count as f64 / expected;
                assert!(
                    (0.6..=1.35).contains(&ratio),
                    "r {r}, s {s}, bin {bin}: {count} voxel means, expected {expected:.1}"
                );
            }
            let mean = counts.iter().sum::<usize>() as f64 / N_BINS as f64 / expected;
            let (lo, hi) = counts
                .iter()
                .fold((f64::INFINITY, 0.0_f64), |(lo, hi), &c| {
                    let ratio = c as f64 / expected;
                    (lo.min(ratio), hi.max(ratio))
                });
            // The numbers the docs quote (`cargo test --release --lib full_bin -- --nocapture`).
            eprintln!("r {r}, s {s}: mean ratio {mean:.3}, bins {lo:.2}-{hi:.2}");
            assert!(
                (0.9..=1.05).contains(&mean),
                "r {r}, s {s}: mean ratio {mean}"
            );
        }
    }
}
