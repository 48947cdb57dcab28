use super::*;
use crate::views::ViewKind;

fn planner(min_points: u64) -> NbvPlanner {
    let config =
        PlannerConfig::new([0.0; 3], [0.0, 0.0, 0.1625], 0.8, 0.2, None, min_points).unwrap();
    NbvPlanner::new(config).unwrap()
}

#[test]
fn one_apple_without_points_visits_its_eight_front_bins_in_order() {
    let mut p = planner(100);
    let sphere = SphereObservation {
        center: [0.8, -0.07, 0.6],
        radius: 0.05,
        inlier_indices: &[],
    };
    let mut bins = Vec::new();
    while let Some(view) = p.next_view(None, &[], &[sphere]).unwrap() {
        assert_eq!(view.apple, Some(0));
        assert_eq!(view.kind, ViewKind::Bin);
        assert_eq!(view.score, Some(0.0));
        bins.push(view.bin.unwrap());
    }
    assert_eq!(bins, FRONT_BINS.to_vec());
    assert_eq!(p.visited().len(), 8);
    assert!(p.last_blocked().is_empty());
}

#[test]
fn bad_spheres_are_named_with_their_index() {
    let mut p = planner(100);
    let ok = SphereObservation {
        center: [0.8, 0.0, 0.6],
        radius: 0.05,
        inlier_indices: &[0],
    };
    let bad = SphereObservation {
        inlier_indices: &[0, 3],
        ..ok
    };
    let err = p
        .next_view(None, &[Point3::new(0.8, 0.0, 0.65)], &[ok, bad])
        .unwrap_err();
    assert!(err
        .to_string()
        .starts_with("spheres[i].inlier_indices (i = 1) contains 3"));
    let bad = SphereObservation { radius: 0.0, ..ok };
    let err = p
        .next_view(None, &[Point3::new(0.8, 0.0, 0.65)], &[bad])
        .unwrap_err();
    assert!(err.to_string().starts_with("spheres[i].radius (i = 0)"));
    assert_eq!(p.n_apples(), 0, "a failed call changes nothing");
    assert!(p.mark_visited(0, 0).is_err());
    assert!(p.bin_counts(-1).is_err());
}

#[test]
fn gain_without_a_map_is_an_error_that_changes_nothing() {
    let config = PlannerConfig::ur5e().unwrap().with_strategy(Strategy::Gain);
    let mut p = NbvPlanner::new(config).unwrap();
    let sphere = SphereObservation {
        center: [0.8, -0.07, 0.6],
        radius: 0.05,
        inlier_indices: &[],
    };
    let err = p.next_view(None, &[], &[sphere]).unwrap_err();
    assert!(
        err.to_string().starts_with("voxel_map is required"),
        "{err}"
    );
    assert_eq!(p.n_apples(), 0);
}

#[test]
fn reset_forgets_everything() {
    let mut p = planner(100);
    let sphere = SphereObservation {
        center: [0.8, -0.07, 0.6],
        radius: 0.05,
        inlier_indices: &[],
    };
    assert!(p.next_view(None, &[], &[sphere]).unwrap().is_some());
    p.reset();
    assert_eq!(p.n_apples(), 0);
    assert!(p.visited().is_empty());
    assert!(p.visited_positions().is_empty());
    assert!(p.next_view(None, &[], &[]).unwrap().is_none());
}

#[test]
fn strategy_names_round_trip_and_bad_names_are_named() {
    for s in Strategy::ALL {
        assert_eq!(Strategy::from_name(s.name()).unwrap(), s);
    }
    let err = Strategy::from_name("nbv").unwrap_err();
    assert!(err.to_string().starts_with("strategy must be one of"));
}

#[test]
fn bad_workspace_boxes_and_settings_are_named() {
    let err = Workspace::new([0.0, 1.0, 0.0], [1.0, 0.5, 1.0]).unwrap_err();
    assert!(err
        .to_string()
        .starts_with("workspace_min_m must be <= workspace_max_m"));
    assert!(err.to_string().contains("axis y"));
    let err = Workspace::new([f64::NAN, 0.0, 0.0], [1.0; 3]).unwrap_err();
    assert!(err
        .to_string()
        .starts_with("workspace_min_m must have finite"));
    let err = Workspace::new([0.0; 3], [1.0, f64::INFINITY, 1.0]).unwrap_err();
    assert!(err
        .to_string()
        .starts_with("workspace_max_m must have finite"));
    let mut config = PlannerConfig::ur5e().unwrap();
    config.gain.unknown_transmission = 1.5;
    let err = NbvPlanner::new(config).unwrap_err();
    assert!(err
        .to_string()
        .starts_with("unknown_transmission must be in [0, 1]"));
    let mut config = PlannerConfig::ur5e().unwrap();
    config.camera.rays_x = 0;
    assert!(NbvPlanner::new(config)
        .unwrap_err()
        .to_string()
        .starts_with("rays_x"));
    let mut config = PlannerConfig::ur5e().unwrap();
    config.candidates.roi_radius_range_m = (0.5, 0.25);
    assert!(NbvPlanner::new(config)
        .unwrap_err()
        .to_string()
        .starts_with("roi_radius_range_m"));
}

#[test]
fn the_default_workspace_is_in_front_of_the_shoulder() {
    let config = PlannerConfig::ur5e().unwrap();
    let ws = config.workspace;
    let lo = ws.min();
    assert!(
        (lo[0] - 0.2).abs() < 1e-12 && (lo[1] + 0.8).abs() < 1e-12 && (lo[2] - 0.2).abs() < 1e-12
    );
    assert!((ws.max()[0] - 1.2).abs() < 1e-12);
    assert!((ws.max()[2] - (0.1625 + 0.8)).abs() < 1e-12);
}

/// A map with nothing observed: only its voxel size matters to the bins' fill rule.
struct EmptyMap(f64);

impl OccupancySource for EmptyMap {
    fn voxel_size_m(&self) -> f64 {
        self.0
    }

    fn for_each_observed(
        &self,
        _f: &mut dyn FnMut(crate::voxel_map::VoxelKey, crate::voxel_map::VoxelState, u8),
    ) {
    }
}

/// `n` points on the surface of the sphere at `center` (radius `r`) in the middle of `bin`.
fn points_in_bin(center: [f64; 3], r: f64, bin: usize, n: usize) -> Vec<Point3<f64>> {
    let frame = BinFrame::new(center, [0.0; 3]).unwrap();
    let d = frame.direction(bin).unwrap().into_inner();
    (0..n).map(|_| Point3::from(center) + d * r).collect()
}

#[test]
fn the_fill_rule_counts_a_bin_full_at_its_fraction_of_a_fully_seen_bin() {
    // r = 4.5 cm at 1 cm: a fully seen bin holds 1.5 * pi * 0.045^2 / 4 / 0.01^2 = 23.86 voxel
    // means, so with min_bin_fill = 0.5 a bin is full at ceil(11.93) = 12 points; at 5 mm, 48.
    let (center, r) = ([0.8, -0.07, 0.6], 0.045);
    assert!((full_bin_points(r, 0.01) - 23.856).abs() < 1e-3);
    for (voxel_m, full) in [(0.01, 12usize), (0.005, 48)] {
        for strategy in [Strategy::Bins, Strategy::Random] {
            let mut config = PlannerConfig::ur5e().unwrap().with_strategy(strategy);
            config.min_bin_fill = Some(0.5);
            let mut with_fill = NbvPlanner::new(config).unwrap();
            config.min_bin_fill = None;
            let mut seed_rule = NbvPlanner::new(config).unwrap();
            // Every front bin holds `full` points but bin 0, which holds one fewer.
            let mut points = Vec::new();
            for &bin in &FRONT_BINS {
                let n = if bin == 0 { full - 1 } else { full };
                points.extend(points_in_bin(center, r, bin, n));
            }
            let inliers: Vec<i64> = (0..points.len() as i64).collect();
            let sphere = SphereObservation {
                center,
                radius: r,
                inlier_indices: &inliers,
            };
            let map = EmptyMap(voxel_m);
            let view = with_fill
                .next_view(Some(&map), &points, &[sphere])
                .unwrap()
                .expect("bin 0 is one point short of full");
            assert_eq!(view.bin, Some(0), "{strategy:?} at {voxel_m} m");
            assert!(
                with_fill
                    .next_view(Some(&map), &points, &[sphere])
                    .unwrap()
                    .is_none(),
                "every other front bin is full: the planner stops"
            );
            // The seed's 100 points never fill: the other seven bins are still offered.
            let mut offered = 0;
            while seed_rule
                .next_view(Some(&map), &points, &[sphere])
                .unwrap()
                .is_some()
            {
                offered += 1;
            }
            assert_eq!(offered, 8);
        }
    }
}

#[test]
fn the_fill_rule_needs_a_map_and_a_fraction_in_the_unit_interval() {
    let mut config = PlannerConfig::ur5e().unwrap();
    for bad in [0.0, -0.5, 1.5, f64::NAN, f64::INFINITY] {
        config.min_bin_fill = Some(bad);
        let err = NbvPlanner::new(config).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("min_bin_fill must be in (0, 1]"),
            "{err}"
        );
    }
    config.min_bin_fill = Some(1.0);
    let mut p = NbvPlanner::new(config).unwrap();
    let sphere = SphereObservation {
        center: [0.8, -0.07, 0.6],
        radius: 0.05,
        inlier_indices: &[],
    };
    let err = p.next_view(None, &[], &[sphere]).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("voxel_map is required by min_bin_fill"),
        "{err}"
    );
    assert_eq!(p.n_apples(), 0, "a rejected call changes nothing");
}
