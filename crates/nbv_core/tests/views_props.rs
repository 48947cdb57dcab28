//! Properties of look-at rotations and clamped views.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a panic is the failure report
#![allow(clippy::float_cmp)] // exact copies (latest fit wins, unclamped positions) are compared exactly

use nalgebra::{Matrix3, Point3, Vector3};
use nbv_core::bins::BinFrame;
use nbv_core::views::{look_at, view_for_bin, ReachLimits, ViewSettings};
use proptest::prelude::*;

fn point(range: f64) -> impl Strategy<Value = Point3<f64>> {
    (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| Point3::new(x, y, z))
}

fn assert_proper_rotation(m: &Matrix3<f64>) -> Result<(), TestCaseError> {
    prop_assert!((m.transpose() * m - Matrix3::identity()).abs().max() < 1e-12);
    prop_assert!((m.determinant() - 1.0).abs() < 1e-12);
    Ok(())
}

proptest! {
    #[test]
    fn look_at_is_a_rotation_pointing_at_the_target_with_a_horizontal_x_axis(
        position in point(2.0),
        target in point(2.0),
    ) {
        let forward = target - position;
        prop_assume!(forward.norm() > 1e-3);
        let r = look_at(position.into(), target.into()).unwrap();
        let m = r.matrix();
        assert_proper_rotation(m)?;
        let z = forward.normalize();
        prop_assert!((m.column(2) - z).norm() < 1e-12);
        if z.z.abs() < 1.0 - 1e-6 {
            prop_assert!(m[(2, 0)].abs() < 1e-12, "x axis not horizontal: {m}");
            // Image down (+y) never points up in the world.
            prop_assert!(m[(2, 1)] <= 1e-12);
        }
    }

    #[test]
    fn straight_up_and_down_are_still_rotations(position in point(2.0), h in 0.01..2.0f64, sign in prop::bool::ANY) {
        let dz = if sign { h } else { -h };
        let target = position + Vector3::new(0.0, 0.0, dz);
        let m = *look_at(position.into(), target.into()).unwrap().matrix();
        assert_proper_rotation(&m)?;
        prop_assert!((m.column(2) - Vector3::new(0.0, 0.0, dz.signum())).norm() < 1e-12);
        // The fallback rule: x = normalize(z × world_x).
        let x = Vector3::new(0.0, 0.0, dz.signum()).cross(&Vector3::x()).normalize();
        prop_assert!((m.column(0) - x).norm() < 1e-12);
    }

    #[test]
    fn views_satisfy_both_limits_and_look_at_the_apple(
        center in point(1.5),
        toward in point(1.5),
        bin in 0usize..16,
        shoulder in point(0.5),
        reach in 0.05..2.0f64,
        min_z_below_top in 0.01..2.0f64,
        standoff in prop::option::of(0.01..1.5f64),
    ) {
        prop_assume!((toward.x - center.x).hypot(toward.y - center.y) > 1e-3);
        let min_z = shoulder.z + reach - min_z_below_top;
        let limits = ReachLimits::new(shoulder.into(), reach, min_z).unwrap();
        let settings = ViewSettings::new(toward.into(), standoff, limits).unwrap();
        let view = view_for_bin(center.into(), bin, &settings).unwrap();
        let p = view.position;
        prop_assert!(p.z >= min_z, "z {} < min_z {min_z}", p.z);
        prop_assert!((p - shoulder).norm() <= reach, "distance {} > reach {reach}", (p - shoulder).norm());
        prop_assert_eq!(view.target, center);
        let m = view.world_from_camera.matrix();
        assert_proper_rotation(m)?;
        prop_assert!((m.column(2) - (center - p).normalize()).norm() < 1e-9);
        let q = view.quaternion_xyzw();
        prop_assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);

        let frame = BinFrame::new(center.into(), toward.into()).unwrap();
        let v = frame.direction(bin).unwrap().into_inner();
        let d = standoff.unwrap_or_else(|| (toward - center).norm());
        let desired = center + v * d;
        let feasible = desired.z >= min_z && (desired - shoulder).norm() <= reach;
        prop_assert_eq!(view.clamped, !feasible);
        if !view.clamped {
            prop_assert_eq!(p, desired);
        }
    }

    #[test]
    fn when_the_ray_meets_the_limits_the_view_stays_in_its_bin(
        center in point(0.6),
        bin in 0usize..16,
        standoff in 0.2..1.0f64,
    ) {
        // A big reach ball around the apple: the ray toward the bin always enters it.
        let shoulder = center + Vector3::new(0.1, -0.05, 0.0);
        let limits = ReachLimits::new(shoulder.into(), 0.3, center.z - 0.1).unwrap();
        let settings = ViewSettings::new([center.x - 1.0, center.y, 0.0], Some(standoff), limits).unwrap();
        let view = view_for_bin(center.into(), bin, &settings).unwrap();
        let frame = BinFrame::new(center.into(), [center.x - 1.0, center.y, 0.0]).unwrap();
        prop_assert_eq!(frame.bin_of(&view.position), bin);
        let v = frame.direction(bin).unwrap().into_inner();
        prop_assert!(((view.position - center).normalize() - v).norm() < 1e-9);
    }
}

#[test]
fn an_empty_feasible_set_is_an_error() {
    let err = ReachLimits::new([0.0, 0.0, 0.1625], 0.03, 0.2).unwrap_err();
    assert!(err
        .to_string()
        .starts_with("reach_m leaves no reachable camera position"));
}
