//! Unit tests of the map's update rule.
#![allow(clippy::unwrap_used, clippy::float_cmp)]

use super::hash::KeySet;
use super::update::hash_ordered;
use super::*;
use crate::NbvError;

fn map(vs: f64) -> VoxelMap {
    VoxelMap::new(vs).unwrap()
}

#[test]
fn a_single_ray_marks_the_voxels_before_the_endpoint_free_and_the_endpoint_occupied() {
    let mut m = map(0.1);
    let s = m
        .insert_scan(&[[0.55, 0.05, 0.05]], [0.05, 0.05, 0.05], None)
        .unwrap();
    assert_eq!(s.n_hit_voxels, 1);
    assert_eq!(s.n_miss_voxels, 5);
    assert_eq!(m.free_keys(), (0..5).map(|x| [x, 0, 0]).collect::<Vec<_>>());
    assert_eq!(m.occupied_keys(), vec![[5, 0, 0]]);
    assert!((m.log_odds([5, 0, 0]).unwrap() - logit(0.7)).abs() < 1e-7);
    assert!((m.log_odds([0, 0, 0]).unwrap() - logit(0.4)).abs() < 1e-7);
}

#[test]
fn many_rays_through_one_voxel_update_it_once() {
    let mut m = map(0.1);
    let pts = vec![[0.55, 0.05, 0.05]; 50];
    m.insert_scan(&pts, [0.05, 0.05, 0.05], None).unwrap();
    assert!((m.log_odds([5, 0, 0]).unwrap() - logit(0.7)).abs() < 1e-7);
    assert!((m.log_odds([2, 0, 0]).unwrap() - logit(0.4)).abs() < 1e-7);
    let occ = m.occupied();
    assert_eq!(occ[0].hit_count, 50);
}

#[test]
fn a_voxel_hit_and_passed_in_the_same_scan_gets_only_the_hit() {
    let mut m = map(0.1);
    m.insert_scan(
        &[[0.25, 0.05, 0.05], [0.55, 0.05, 0.05]],
        [0.05, 0.05, 0.05],
        None,
    )
    .unwrap();
    assert!((m.log_odds([2, 0, 0]).unwrap() - logit(0.7)).abs() < 1e-7);
    assert_eq!(m.n_occupied(), 2);
    assert_eq!(m.n_free(), 4); // voxels 0, 1, 3, 4
}

#[test]
fn log_odds_are_clamped() {
    let mut m = map(0.1);
    for _ in 0..20 {
        m.insert_scan(&[[0.55, 0.05, 0.05]], [0.05, 0.05, 0.05], None)
            .unwrap();
    }
    assert_eq!(m.log_odds([5, 0, 0]), Some(logit(0.971)));
    assert_eq!(m.log_odds([1, 0, 0]), Some(logit(0.1192)));
    assert_eq!(m.occupied()[0].hit_count, 20);
}

#[test]
fn point_means_are_the_mean_of_the_raw_endpoints() {
    let mut m = map(0.1);
    let o = [0.05, 0.05, 0.05];
    m.insert_scan(&[[0.51, 0.02, 0.03], [0.53, 0.04, 0.05]], o, None)
        .unwrap();
    m.insert_scan(&[[0.58, 0.09, 0.01]], o, None).unwrap();
    let v = m.occupied()[0];
    let want = [(0.51 + 0.53 + 0.58) / 3.0, 0.05, 0.03];
    for (got, want) in v.point_mean.iter().zip(want) {
        assert!((got - want).abs() < 1e-12);
    }
    assert_eq!(v.hit_count, 3);
}

#[test]
fn max_range_truncates_and_does_not_mark_the_endpoint() {
    let mut m = map(0.1);
    let s = m
        .insert_scan(&[[0.95, 0.05, 0.05]], [0.05, 0.05, 0.05], Some(0.5))
        .unwrap();
    assert_eq!(s.n_truncated, 1);
    assert_eq!(s.n_hit_voxels, 0);
    // Cut at x = 0.55 (voxel 5): voxels 0..=4 free, 5 and beyond unknown.
    assert_eq!(m.free_keys(), (0..5).map(|x| [x, 0, 0]).collect::<Vec<_>>());
    assert_eq!(m.n_occupied(), 0);
}

#[test]
fn bad_arguments_are_named() {
    let mut m = map(0.1);
    let err = m.insert_scan(&[], [f64::NAN, 0.0, 0.0], None).unwrap_err();
    assert!(err.to_string().starts_with("sensor_origin_in_world"));
    let err = m.insert_scan(&[], [0.0; 3], Some(0.0)).unwrap_err();
    assert!(err.to_string().starts_with("max_range_m"));
    let err = m
        .insert_scan(&[[1e300, 0.0, 0.0]], [0.0; 3], None)
        .unwrap_err();
    assert!(err.to_string().starts_with("points_in_world row 0"));
    assert!(VoxelMap::new(0.0).is_err());
    assert!(VoxelMap::new(f64::NAN).is_err());
    for (name, p) in [
        (
            "prob_hit",
            VoxelMapParams {
                prob_hit: 0.4,
                ..Default::default()
            },
        ),
        (
            "prob_miss",
            VoxelMapParams {
                prob_miss: 0.6,
                ..Default::default()
            },
        ),
        (
            "occupancy_threshold",
            VoxelMapParams {
                occupancy_threshold: 0.05,
                ..Default::default()
            },
        ),
        (
            "max_voxels",
            VoxelMapParams {
                max_voxels: 0,
                ..Default::default()
            },
        ),
    ] {
        let err = VoxelMap::with_params(p).unwrap_err();
        assert!(err.to_string().starts_with(name), "{err}");
    }
}

#[test]
fn nonfinite_rows_are_skipped_and_counted() {
    let mut m = map(0.1);
    let s = m
        .insert_scan(
            &[
                [f64::NAN, 0.0, 0.0],
                [0.35, 0.05, 0.05],
                [f64::INFINITY, 0.0, 0.0],
            ],
            [0.05, 0.05, 0.05],
            None,
        )
        .unwrap();
    assert_eq!(s.n_points, 3);
    assert_eq!(s.n_skipped_nonfinite, 2);
    assert_eq!(m.n_voxels(), 4);
}

#[test]
fn the_hash_set_fallback_gives_the_same_map_as_the_bitset() {
    // Two far-apart rays make a bounding box too big for the bitset.
    let o = [0.05, 0.05, 0.05];
    let pts = [[300.0, 0.3, 0.2], [0.2, 280.0, -0.4], [0.1, -0.2, 290.0]];
    let mut big = map(0.01);
    big.insert_scan(&pts, o, None).unwrap();
    // The same rays one by one have thin boxes (bitset path).
    let mut small = map(0.01);
    for p in pts {
        small.insert_scan(&[p], o, None).unwrap();
    }
    assert_eq!(big.occupied_keys(), small.occupied_keys());
    assert_eq!(big.free_keys(), small.free_keys());
}

/// A dense fan of rays: many endpoints per voxel on a tilted plane.
fn fan(n: u32) -> Vec<[f64; 3]> {
    let mut pts = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let (u, v) = (
                f64::from(i) / f64::from(n) - 0.5,
                f64::from(j) / f64::from(n) - 0.5,
            );
            pts.push([0.3 * u, 0.3 * v, 0.6 + 0.2 * u]);
        }
    }
    pts
}

#[test]
fn grouped_mode_keeps_the_hits_counts_and_means_of_every_raw_point() {
    let pts = fan(120);
    let o = [0.001, 0.002, 0.003];
    let mut a = map(0.01);
    a.insert_scan_with(&pts, o, None, RayMode::PerPoint)
        .unwrap();
    let mut b = map(0.01);
    let s = b.insert_scan(&pts, o, None).unwrap();
    assert_eq!(s.n_hit_voxels as usize, a.occupied().len());
    let (oa, ob) = (a.occupied(), b.occupied());
    assert_eq!(oa.len(), ob.len());
    for (x, y) in oa.iter().zip(&ob) {
        assert_eq!((x.key, x.hit_count), (y.key, y.hit_count));
        for i in 0..3 {
            assert!((x.point_mean[i] - y.point_mean[i]).abs() < 1e-12);
        }
    }
    // Far fewer rays, nearly the same free set.
    let (fa, fb) = (a.free_keys(), b.free_keys());
    let sa: KeySet = fa.iter().copied().collect();
    let inter = fb.iter().filter(|k| sa.contains(*k)).count();
    let iou = inter as f64 / (fa.len() + fb.len() - inter) as f64;
    assert!(iou > 0.99, "free-set IoU {iou}");
}

#[test]
fn grouped_mode_equals_per_point_mode_with_one_point_per_voxel() {
    let pts = [[0.55, 0.05, 0.05], [0.05, 0.73, 0.05], [-0.3, -0.2, 0.9]];
    let o = [0.05, 0.05, 0.05];
    for r in [None, Some(0.6)] {
        let mut a = map(0.1);
        a.insert_scan_with(&pts, o, r, RayMode::PerPoint).unwrap();
        let mut b = map(0.1);
        b.insert_scan_with(&pts, o, r, RayMode::Grouped).unwrap();
        assert_eq!(a.free_keys(), b.free_keys());
        assert_eq!(a.occupied(), b.occupied());
    }
}

#[test]
fn per_voxel_mode_casts_the_rays_of_the_voxel_centres_and_keeps_every_hit() {
    // The miss set of the per-voxel rule is the per-point rule's on the cloud of the distinct
    // endpoint voxels' centres (OctoMap's discretize), cut at the range the same way; hits,
    // counts and means come from the raw points, as in the per-point rule.
    let pts = fan(120);
    let o = [0.0013, -0.0021, 0.0007];
    for r in [None, Some(0.35)] {
        let mut raw = map(0.01);
        raw.insert_scan_with(&pts, o, r, RayMode::PerPoint).unwrap();
        let mut pv = map(0.01);
        pv.insert_scan_with(&pts, o, r, RayMode::PerVoxel).unwrap();
        let mut keys: Vec<VoxelKey> = pts.iter().map(|p| pv.key_of(*p).unwrap()).collect();
        keys.sort_unstable();
        keys.dedup();
        let centres: Vec<[f64; 3]> = keys.iter().map(|&k| pv.center_of(k)).collect();
        let mut want = map(0.01);
        want.insert_scan_with(&centres, o, r, RayMode::PerPoint)
            .unwrap();
        let occupied: Vec<VoxelKey> = raw.occupied().iter().map(|v| v.key).collect();
        let free_want: Vec<VoxelKey> = want
            .free_keys()
            .into_iter()
            .filter(|k| occupied.binary_search(k).is_err())
            .collect();
        assert!(!free_want.is_empty());
        assert_eq!(pv.free_keys(), free_want, "max range {r:?}");
        assert_eq!(pv.occupied(), raw.occupied());
    }
}

#[test]
fn grouped_mode_truncates_by_the_cut_voxel() {
    let pts = fan(60);
    let mut m = map(0.01);
    let s = m.insert_scan(&pts, [0.0; 3], Some(0.3)).unwrap();
    assert_eq!(s.n_truncated as usize, pts.len());
    assert_eq!((s.n_hit_voxels, m.n_occupied()), (0, 0));
    for k in m.free_keys() {
        let c = m.center_of(k);
        assert!((c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() < 0.3 + 0.01);
    }
}

#[test]
fn hash_ordering_is_a_permutation() {
    let keys: Vec<VoxelKey> = (0..5000).map(|i| [i % 17, i / 17, -i]).collect();
    for cap in [0, 100, 5000, 1 << 20] {
        let mut got = hash_ordered(&keys, cap);
        got.sort_unstable();
        let mut want = keys.clone();
        want.sort_unstable();
        assert_eq!(got, want);
    }
}

#[test]
fn count_unknown_counts_the_endpoint_voxel() {
    let mut m = map(0.1);
    m.insert_scan(&[[0.35, 0.05, 0.05]], [0.05, 0.05, 0.05], None)
        .unwrap();
    let c = m
        .count_unknown_along_rays(
            [0.05, 0.05, 0.05],
            &[
                [0.35, 0.05, 0.05],
                [0.55, 0.05, 0.05],
                [0.05, 0.05, 0.05],
                [0.05, 0.35, 0.05],
            ],
        )
        .unwrap();
    assert_eq!(c, vec![0, 2, 0, 3]);
}

// ---- class evidence ----

/// A fan of points with labels: apple on the left half, other on the right, mixed in between.
fn labelled_fan(n: u32) -> (Vec<[f64; 3]>, Vec<Label>) {
    let pts = fan(n);
    let labels = pts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if p[0] < -0.01 {
                LABEL_APPLE
            } else if p[0] > 0.01 {
                LABEL_OTHER
            } else {
                (i % 2) as Label
            }
        })
        .collect();
    (pts, labels)
}

#[test]
fn labels_never_change_the_occupancy() {
    let (pts, labels) = labelled_fan(80);
    let o = [0.001, 0.002, 0.003];
    for mode in [RayMode::Grouped, RayMode::PerPoint, RayMode::PerVoxel] {
        let mut a = map(0.01);
        a.insert_scan_with(&pts, o, Some(0.9), mode).unwrap();
        let mut b = map(0.01);
        b.insert_scan_labelled(&pts, Some(&labels), o, Some(0.9), mode)
            .unwrap();
        assert_eq!(a.free_keys(), b.free_keys());
        let (oa, ob) = (a.occupied(), b.occupied());
        assert_eq!(oa.len(), ob.len());
        for (x, y) in oa.iter().zip(&ob) {
            assert_eq!((x.key, x.hit_count), (y.key, y.hit_count));
            assert_eq!(x.point_mean, y.point_mean);
            assert_eq!(a.log_odds(x.key), b.log_odds(y.key));
            // Unlabelled: every hit is class 0.
            assert_eq!(x.class_counts, [x.hit_count as u32, 0, 0, 0]);
            assert_eq!((x.class, x.class_probability), (LABEL_OTHER, 1.0));
        }
    }
}

#[test]
fn class_counts_are_the_labels_of_the_points_in_each_voxel() {
    let (pts, labels) = labelled_fan(80);
    for mode in [RayMode::Grouped, RayMode::PerPoint, RayMode::PerVoxel] {
        let mut m = map(0.01);
        m.insert_scan_labelled(&pts, Some(&labels), [0.0; 3], None, mode)
            .unwrap();
        // Brute force: count the labels of the points per voxel key.
        let mut want = std::collections::BTreeMap::<VoxelKey, ClassCounts>::new();
        for (p, &l) in pts.iter().zip(&labels) {
            want.entry(m.key_of(*p).unwrap()).or_default()[usize::from(l)] += 1;
        }
        let occ = m.occupied();
        assert_eq!(occ.len(), want.len());
        let mut n_apple = 0;
        for v in &occ {
            let counts = want[&v.key];
            assert_eq!(v.class_counts, counts);
            assert_eq!(m.class_counts(v.key), Some(counts));
            let (class, p) = class_of(&counts);
            assert_eq!((v.class, v.class_probability), (class, p));
            let info = m.voxel(v.key).unwrap();
            assert_eq!((info.class, info.class_probability), (class, p));
            assert_eq!(info.state, VoxelState::Occupied);
            n_apple += usize::from(class == LABEL_APPLE);
        }
        let apples = m.occupied_of_class(Some(LABEL_APPLE));
        assert_eq!(apples.len(), n_apple);
        assert!(n_apple > 0 && n_apple < occ.len());
        assert!(apples.iter().all(|v| v.class == LABEL_APPLE));
        assert!(apples.windows(2).all(|w| w[0].key < w[1].key));
    }
}

#[test]
fn class_evidence_accumulates_over_scans() {
    let mut m = map(0.1);
    let o = [0.05, 0.05, 0.05];
    let p = [[0.55, 0.05, 0.05]];
    m.insert_scan_labelled(&p, Some(&[LABEL_APPLE]), o, None, RayMode::Grouped)
        .unwrap();
    m.insert_scan(&p, o, None).unwrap();
    m.insert_scan(&p, o, None).unwrap();
    assert_eq!(m.class_counts([5, 0, 0]), Some([2, 1, 0, 0]));
    let v = m.voxel([5, 0, 0]).unwrap();
    assert_eq!(v.class, LABEL_OTHER);
    assert!((v.class_probability - 2.0 / 3.0).abs() < 1e-12);
    assert_eq!(v.hit_count, 3);
    // A free voxel has no class evidence.
    let f = m.voxel([2, 0, 0]).unwrap();
    assert_eq!(
        (f.state, f.class, f.class_probability, f.hit_count),
        (VoxelState::Free, LABEL_OTHER, 0.0, 0)
    );
    assert_eq!(m.class_counts([2, 0, 0]), None);
}

#[test]
fn bad_labels_are_named_and_change_nothing() {
    let mut m = map(0.1);
    let o = [0.05, 0.05, 0.05];
    m.insert_scan(&[[0.35, 0.05, 0.05]], o, None).unwrap();
    let before = (m.free_keys(), m.occupied_keys());
    let pts = [[0.55, 0.05, 0.05], [0.05, 0.55, 0.05]];
    let err = m
        .insert_scan_labelled(&pts, Some(&[1]), o, None, RayMode::Grouped)
        .unwrap_err();
    assert!(
        err.to_string()
            .starts_with("labels must have one class id per row"),
        "{err}"
    );
    let err = m
        .insert_scan_labelled(&pts, Some(&[1, N_CLASSES as u8]), o, None, RayMode::Grouped)
        .unwrap_err();
    assert!(
        err.to_string()
            .starts_with("labels row 1 = 4 is not a class id"),
        "{err}"
    );
    assert_eq!((m.free_keys(), m.occupied_keys()), before);
}

#[test]
fn hit_counts_saturate_instead_of_wrapping() {
    let mut m = map(0.1);
    let o = [0.05, 0.05, 0.05];
    let p = [[0.55, 0.05, 0.05], [0.56, 0.05, 0.05]];
    m.insert_scan(&p, o, None).unwrap();
    let before = m.occupied()[0].point_mean;
    let s = &mut m.endpoints[0];
    s.count = u64::MAX - 1;
    s.classes = [u32::MAX - 1, 0, 0, 0];
    m.insert_scan(&p, o, None).unwrap();
    let v = m.occupied()[0];
    assert_eq!(v.hit_count, u64::MAX);
    assert_eq!(v.class_counts[0], u32::MAX);
    assert!(v.point_mean.iter().all(|c| c.is_finite()));
    assert!((v.point_mean[0] - before[0]).abs() < 1e-9);
}

// ---- region of interest and frontier ----

#[test]
fn the_region_of_interest_is_the_ball_around_the_class_voxels_minus_other_occupied() {
    let (pts, labels) = labelled_fan(50);
    let mut m = map(0.02);
    m.insert_scan_labelled(&pts, Some(&labels), [0.0; 3], None, RayMode::Grouped)
        .unwrap();
    let margin = 0.05;
    let roi = m.region_of_interest(LABEL_APPLE, margin).unwrap();
    // Brute force over the seeds' neighbourhoods.
    let seeds: Vec<VoxelKey> = m
        .occupied_of_class(Some(LABEL_APPLE))
        .iter()
        .map(|v| v.key)
        .collect();
    let mut want = std::collections::BTreeSet::<VoxelKey>::new();
    for s in &seeds {
        for dx in -3..=3 {
            for dy in -3..=3 {
                for dz in -3..=3 {
                    let k = [s[0] + dx, s[1] + dy, s[2] + dz];
                    let (a, b) = (m.center_of(k), m.center_of(*s));
                    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2))
                        .sqrt();
                    let other = m
                        .voxel(k)
                        .is_some_and(|v| v.state == VoxelState::Occupied && v.class != LABEL_APPLE);
                    if d <= margin + 1e-12 && !other {
                        want.insert(k);
                    }
                }
            }
        }
    }
    assert_eq!(roi, want.into_iter().collect::<Vec<_>>());
    assert!(seeds.iter().all(|s| roi.binary_search(s).is_ok()));
    // The region holds unknown voxels too, and margin 0 is the seeds alone.
    assert!(roi.iter().any(|k| m.state(*k) == VoxelState::Unknown));
    assert_eq!(m.region_of_interest(LABEL_APPLE, 0.0).unwrap(), seeds);
    assert!(m.region_of_interest(3, 0.1).unwrap().is_empty());
}

#[test]
fn bad_region_of_interest_arguments_are_named() {
    let m = map(0.01);
    for bad in [-0.1, f64::NAN, f64::INFINITY] {
        let err = m.region_of_interest(LABEL_APPLE, bad).unwrap_err();
        assert!(err.to_string().starts_with("margin_m"), "{err}");
    }
    let err = m.region_of_interest(7, 0.1).unwrap_err();
    assert!(
        err.to_string().starts_with("label must be a class id"),
        "{err}"
    );
    let err = m.region_of_interest(LABEL_APPLE, 5.0).unwrap_err();
    assert!(matches!(err, NbvError::LimitExceeded { .. }), "{err}");
}

#[test]
fn frontier_voxels_are_the_free_voxels_next_to_unknown() {
    let pts = fan(40);
    let mut m = map(0.02);
    m.insert_scan(&pts, [0.0; 3], Some(0.5)).unwrap();
    let all = m.frontier_keys(None).unwrap();
    let want: Vec<VoxelKey> = m
        .free_keys()
        .into_iter()
        .filter(|k| {
            (0..3).any(|a| {
                [-1, 1].iter().any(|d| {
                    let mut n = *k;
                    n[a] += d;
                    m.state(n) == VoxelState::Unknown
                })
            })
        })
        .collect();
    assert_eq!(all, want);
    assert!(!all.is_empty() && all.len() < m.n_free());
    let (lo, hi) = ([-0.1, -0.1, 0.1], [0.1, 0.1, 0.3]);
    let inside = m.frontier_keys(Some((lo, hi))).unwrap();
    let want_inside: Vec<VoxelKey> = all
        .iter()
        .copied()
        .filter(|k| {
            let c = m.center_of(*k);
            (0..3).all(|i| c[i] >= lo[i] && c[i] <= hi[i])
        })
        .collect();
    assert_eq!(inside, want_inside);
    assert!(!inside.is_empty() && inside.len() < all.len());
    let err = m.frontier_keys(Some((hi, lo))).unwrap_err();
    assert!(err.to_string().starts_with("box_min_m"), "{err}");
    let err = m
        .frontier_keys(Some(([f64::NAN, 0.0, 0.0], hi)))
        .unwrap_err();
    assert!(err.to_string().starts_with("box_min_m"), "{err}");
}

// ---- the voxel limit ----

#[test]
fn a_scan_beyond_the_limit_fails_from_the_cheap_bound_and_changes_nothing() {
    let mut m = map(0.01);
    m.insert_scan(&[[0.5, 0.0, 0.0]], [0.0; 3], None).unwrap();
    let n = m.n_voxels();
    // Each ray alone passes through 3e7 voxels, more than the default limit.
    let err = m
        .insert_scan(&[[3e5, 0.0, 0.0], [0.0, 3e5, 0.0]], [0.0; 3], None)
        .unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("the ray of row 0 alone passes through 30000001"),
        "{text}"
    );
    assert!(text.contains("max_voxels = 20000000"), "{text}");
    assert_eq!(m.n_voxels(), n);
}

#[test]
fn a_scan_whose_bound_exceeds_the_limit_but_whose_voxels_fit_is_accepted() {
    // 500 rays of ~100 voxels each along x and y: the path-length bound (~50k) exceeds the
    // limit, the distinct voxels (201) do not.
    let pts: Vec<[f64; 3]> = (0..500)
        .map(|i| {
            let far = 1.0 + 1e-4 * f64::from(i % 5);
            if i % 2 == 0 {
                [far, 0.005, 0.005]
            } else {
                [0.005, far, 0.005]
            }
        })
        .collect();
    let mut exact = map(0.01);
    exact.insert_scan(&pts, [0.005; 3], None).unwrap();
    let n = exact.n_voxels() as u64;
    let mut tight = VoxelMap::with_params(VoxelMapParams {
        max_voxels: n,
        ..VoxelMapParams::default()
    })
    .unwrap();
    tight.insert_scan(&pts, [0.005; 3], None).unwrap();
    assert_eq!(tight.n_voxels() as u64, n);
    let mut tighter = VoxelMap::with_params(VoxelMapParams {
        max_voxels: n - 1,
        ..VoxelMapParams::default()
    })
    .unwrap();
    let err = tighter.insert_scan(&pts, [0.005; 3], None).unwrap_err();
    assert!(
        err.to_string()
            .contains(&format!("{n} voxels (0 now + {n} new")),
        "{err}"
    );
    assert_eq!(tighter.n_voxels(), 0);
}

#[test]
fn parameters_blame_the_right_argument() {
    let err = VoxelMap::with_params(VoxelMapParams {
        clamp_min: 0.9,
        clamp_max: 0.2,
        ..VoxelMapParams::default()
    })
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "clamp_min must be below clamp_max (0.2), got 0.9"
    );
    for bad in [5e-324, 1e-5, 11.0, -0.01] {
        let err = VoxelMap::new(bad).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("voxel_size_m must be a number of metres in [0.0001, 10]"),
            "{err}"
        );
    }
    assert!(VoxelMap::new(VOXEL_SIZE_MIN_M).is_ok() && VoxelMap::new(VOXEL_SIZE_MAX_M).is_ok());
}

// ---- save / load ----

fn tmp_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("nbv-voxel-{}-{name}", std::process::id()))
}

fn labelled_map() -> VoxelMap {
    let (pts, labels) = labelled_fan(30);
    let mut m = VoxelMap::with_params(VoxelMapParams {
        voxel_size_m: 0.02,
        prob_hit: 0.8,
        max_voxels: 1_000_000,
        ..VoxelMapParams::default()
    })
    .unwrap();
    m.insert_scan_labelled(&pts, Some(&labels), [0.0; 3], Some(0.8), RayMode::Grouped)
        .unwrap();
    m
}

fn same_map(a: &VoxelMap, b: &VoxelMap) {
    assert_eq!(a.params(), b.params());
    assert_eq!(a.free_keys(), b.free_keys());
    assert_eq!(a.occupied(), b.occupied());
    for k in a.free_keys() {
        assert_eq!(a.log_odds(k), b.log_odds(k));
    }
}

/// A version-1 file as the previous build wrote it.
fn write_v1(m: &VoxelMap) -> Vec<u8> {
    let mut buf = Vec::new();
    buf.extend_from_slice(b"NBVVOXEL");
    buf.extend_from_slice(&1_u32.to_le_bytes());
    let p = m.params();
    for v in [
        p.voxel_size_m,
        p.prob_hit,
        p.prob_miss,
        p.clamp_min,
        p.clamp_max,
        p.occupancy_threshold,
    ] {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    buf.extend_from_slice(&p.max_voxels.to_le_bytes());
    let mut keys = m.free_keys();
    keys.extend(m.occupied_keys());
    keys.sort_unstable();
    buf.extend_from_slice(&(keys.len() as u64).to_le_bytes());
    for k in keys {
        for c in k {
            buf.extend_from_slice(&c.to_le_bytes());
        }
        buf.extend_from_slice(&m.log_odds(k).unwrap().to_le_bytes());
        let info = m.voxel(k).unwrap();
        let mean = m
            .occupied()
            .iter()
            .find(|v| v.key == k)
            .map_or([0.0; 3], |v| v.point_mean);
        buf.extend_from_slice(&info.hit_count.to_le_bytes());
        for c in mean {
            buf.extend_from_slice(&c.to_le_bytes());
        }
    }
    buf
}

#[test]
fn version_2_round_trips_labels_counts_and_means() {
    let m = labelled_map();
    assert!(m.occupied().iter().any(|v| v.class == LABEL_APPLE));
    let path = tmp_path("v2.bin");
    m.save(&path).unwrap();
    let back = VoxelMap::load(&path).unwrap();
    same_map(&m, &back);
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()), 2);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn version_1_files_still_load_with_every_hit_as_class_0() {
    let mut m = map(0.02);
    m.insert_scan(&fan(30), [0.0; 3], Some(0.8)).unwrap();
    let path = tmp_path("v1.bin");
    std::fs::write(&path, write_v1(&m)).unwrap();
    let back = VoxelMap::load(&path).unwrap();
    same_map(&m, &back);
    // A mean outside its voxel (no checksum in version 1) is caught by the range check.
    let mut bytes = write_v1(&m);
    let first_mean = 76 + 12 + 4 + 8;
    let n = m.n_voxels();
    // Find a record with a hit and break its mean.
    let i = (0..n)
        .find(|i| {
            let at = 76 + i * 48 + 16;
            u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) > 0
        })
        .unwrap();
    let at = first_mean + i * 48;
    bytes[at..at + 8].copy_from_slice(&1e300_f64.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let err = VoxelMap::load(&path).unwrap_err().to_string();
    assert!(err.contains("is not inside its voxel"), "{err}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn every_single_byte_flip_of_a_version_2_file_is_rejected() {
    let mut m = map(0.05);
    m.insert_scan_labelled(
        &[[0.3, 0.1, 0.2], [0.31, 0.12, 0.2], [-0.2, 0.3, 0.1]],
        Some(&[1, 1, 0]),
        [0.0; 3],
        None,
        RayMode::Grouped,
    )
    .unwrap();
    let path = tmp_path("flip.bin");
    m.save(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(good.len() > 150);
    assert!(VoxelMap::from_bytes(&good).is_ok());
    for i in 0..good.len() {
        for mask in [0x01_u8, 0x80, 0xFF] {
            let mut bad = good.clone();
            bad[i] ^= mask;
            assert!(
                matches!(VoxelMap::from_bytes(&bad), Err(NbvError::Format { .. })),
                "byte {i} ^ {mask:#x} was accepted"
            );
        }
    }
}

#[test]
fn a_header_flip_of_the_voxel_size_is_caught_by_the_checksum() {
    let m = labelled_map();
    let path = tmp_path("vs.bin");
    m.save(&path).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[12..20].copy_from_slice(&0.0067_f64.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let err = VoxelMap::load(&path).unwrap_err().to_string();
    assert!(err.contains("checksum mismatch"), "{err}");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn an_absurd_record_count_fails_before_anything_is_allocated() {
    let m = map(0.01);
    let path = tmp_path("count.bin");
    m.save(&path).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    // The voxel count (offset 72) announces 2^40 voxels in a file of ~90 bytes.
    bytes[72..80].copy_from_slice(&(1_u64 << 40).to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let err = VoxelMap::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("the header announces 1099511627776 voxels"),
        "{err}"
    );
    // The same in version 1.
    let mut v1 = write_v1(&m);
    v1[68..76].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(&path, &v1).unwrap();
    let err = VoxelMap::load(&path).unwrap_err().to_string();
    assert!(err.contains("the header announces"), "{err}");
    std::fs::remove_file(&path).unwrap();
}

#[cfg(unix)]
#[test]
fn loading_dev_zero_fails_at_the_magic() {
    let err = VoxelMap::load("/dev/zero").unwrap_err().to_string();
    assert!(err.contains("not a voxel map file"), "{err}");
}

#[test]
fn save_leaves_no_temporary_file_and_replaces_atomically() {
    let m = labelled_map();
    let dir = tmp_path("dir");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("map.bin");
    m.save(&path).unwrap();
    m.save(&path).unwrap();
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("map.bin")]);
    // A save into a missing directory is an I/O error naming the file.
    let err = m.save(dir.join("missing/map.bin")).unwrap_err();
    assert!(matches!(err, NbvError::Io { .. }));
    assert!(err.to_string().contains("missing/map.bin"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn grouping_keeps_apart_the_end_keys_at_the_two_edges_of_the_key_range() {
    // Biased by +2^30, the key 2^30 needs 32 bits; packed in 31 it would alias the next
    // axis' key -2^30 + 1 (here (0, 2^30, 0) against (1, -2^30, 0)).
    let edge = f64::from(KEY_LIMIT);
    let ray = |key_end: VoxelKey| super::update::Ray {
        end: key_end.map(|k| f64::from(k) + 0.5),
        key_end,
        hit: true,
    };
    let rays = [(0, ray([0, KEY_LIMIT, 0])), (1, ray([1, -KEY_LIMIT, 0]))];
    let (hits, cast) = super::grouping::discretize(&rays, [0.0, 0.0, 0.0], 1.0, None, None);
    assert_eq!(edge, 1_073_741_824.0);
    assert_eq!(hits.len(), 2);
    assert_eq!(cast.len(), 2);
    let keys: Vec<VoxelKey> = hits.iter().map(|h| h.key).collect();
    assert_eq!(keys, vec![[0, KEY_LIMIT, 0], [1, -KEY_LIMIT, 0]]);
}

#[test]
fn keys_are_the_floor_of_coordinate_over_size_in_range_and_none_outside() {
    // The key rule written with libm's floor, against the map's.
    let reference = |c: f64, vs: f64| -> Option<i32> {
        let f = (c / vs).floor();
        (f >= -f64::from(KEY_LIMIT) && f <= f64::from(KEY_LIMIT)).then_some(f as i32)
    };
    let limit = f64::from(KEY_LIMIT);
    let mut xs = super::ray::SPECIAL_F64.to_vec();
    for base in [
        0.0,
        1.0,
        0.5,
        123.0,
        limit,
        limit + 1.0,
        -limit,
        -limit - 1.0,
    ] {
        for sign in [1.0, -1.0] {
            let x: f64 = sign * base;
            xs.extend([x, x.next_up(), x.next_down()]);
        }
    }
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
    xs.extend((0..2000).map(|_| rand::Rng::gen_range(&mut rng, -2.2e9_f64..2.2e9)));
    xs.extend((0..2000).map(|_| f64::from_bits(rand::Rng::gen::<u64>(&mut rng))));
    for vs in [1.0, 0.01, 0.005, 3.0e-4] {
        for &x in &xs {
            // the coordinate whose quotient is x (or close to it)
            let c = x * vs;
            let p = [c, 0.0, 0.0];
            let got = super::key_of_point(p, vs).map(|k| k[0]);
            assert_eq!(got, reference(c, vs), "c = {c:e}, vs = {vs}");
        }
    }
}
