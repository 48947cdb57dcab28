//! Properties of the hemisphere-octant bins, checked against an independent computation.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is the failure report

use std::f64::consts::{PI, TAU};

use nalgebra::{Point3, Vector3};
use nbv_core::bins::{bin_counts, bin_indices, BinFrame, FRONT_BINS, N_BINS};
use proptest::prelude::*;

/// The definition, computed a different way: world azimuths of d and of u, subtracted.
fn expected_bin(d: &Vector3<f64>, c: &Point3<f64>, toward: &Point3<f64>) -> (usize, f64) {
    let u_angle = (toward.y - c.y).atan2(toward.x - c.x);
    let phi = (d.y.atan2(d.x) - u_angle).rem_euclid(TAU);
    let sector = ((phi.to_degrees() / 45.0).floor() as usize).min(7);
    // Distance (in radians) to the nearest sector boundary, to skip ambiguous rounding cases.
    let to_boundary = {
        let r = phi.rem_euclid(PI / 4.0);
        r.min(PI / 4.0 - r)
    };
    let bin = if d.z >= 0.0 { sector } else { sector + 8 };
    (bin, to_boundary)
}

fn coord() -> impl Strategy<Value = f64> {
    -2.0..2.0f64
}

fn point() -> impl Strategy<Value = Point3<f64>> {
    (coord(), coord(), coord()).prop_map(|(x, y, z)| Point3::new(x, y, z))
}

fn center_and_toward() -> impl Strategy<Value = (Point3<f64>, Point3<f64>)> {
    (point(), point()).prop_filter("toward must not be above the centre", |(c, t)| {
        (t.x - c.x).hypot(t.y - c.y) > 1e-3
    })
}

proptest! {
    #[test]
    fn every_point_gets_the_one_bin_the_definition_gives(
        (c, t) in center_and_toward(),
        d in (coord(), coord(), coord()).prop_map(|(x, y, z)| Vector3::new(x, y, z)),
    ) {
        prop_assume!(d.xy().norm() > 1e-6);
        let (expected, to_boundary) = expected_bin(&d, &c, &t);
        prop_assume!(to_boundary > 1e-9);
        let frame = BinFrame::new(c.into(), t.into()).unwrap();
        let bin = frame.bin_of(&(c + d));
        prop_assert!(bin < N_BINS);
        prop_assert_eq!(bin, expected);
    }

    #[test]
    fn counts_partition_the_points((c, t) in center_and_toward(), points in prop::collection::vec(point(), 0..200)) {
        let counts = bin_counts(&points, c.into(), t.into()).unwrap();
        prop_assert_eq!(counts.iter().sum::<u64>(), points.len() as u64);
        let indices = bin_indices(&points, c.into(), t.into()).unwrap();
        let mut recount = [0u64; N_BINS];
        for &b in &indices {
            prop_assert!(b < N_BINS);
            recount[b] += 1;
        }
        prop_assert_eq!(recount, counts);
    }

    #[test]
    fn a_bin_direction_is_a_unit_vector_inside_its_bin((c, t) in center_and_toward(), bin in 0usize..16, r in 0.001..1.0f64) {
        let frame = BinFrame::new(c.into(), t.into()).unwrap();
        let v = frame.direction(bin).unwrap();
        prop_assert!((v.norm() - 1.0).abs() < 1e-12);
        prop_assert_eq!(frame.bin_of(&(c + v.into_inner() * r)), bin);
        // Elevation ±45°.
        prop_assert!((v.z.abs() - 0.5f64.sqrt()).abs() < 1e-12);
        prop_assert_eq!(v.z > 0.0, bin < 8);
    }

    #[test]
    fn front_bins_are_exactly_those_within_90_degrees_of_the_base((c, t) in center_and_toward(), bin in 0usize..16) {
        let frame = BinFrame::new(c.into(), t.into()).unwrap();
        let v = frame.direction(bin).unwrap();
        let toward = Vector3::new(t.x - c.x, t.y - c.y, 0.0).normalize();
        let angle = Vector3::new(v.x, v.y, 0.0).normalize().dot(&toward).clamp(-1.0, 1.0).acos();
        prop_assert_eq!(angle < PI / 2.0, FRONT_BINS.contains(&bin));
    }
}

#[test]
fn toward_directly_above_is_an_error_not_a_bin() {
    let err = BinFrame::new([0.5, 0.5, 0.5], [0.5, 0.5, 3.0]).unwrap_err();
    assert!(err.to_string().starts_with("toward_in_world"));
}
