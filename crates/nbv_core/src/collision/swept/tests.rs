use rand::{Rng, SeedableRng};

use super::super::tests::{ur5e_arm, HOME};
use super::*;

/// Voxel centres `(k + 0.5) * size` of a block of keys around the arm at `q`'s camera.
fn block_around(q: &[f64; N_JOINTS], half_width_m: f64, size_m: f64) -> Vec<Point3<f64>> {
    let arm = ur5e_arm();
    let c = arm.kinematics().world_from_camera(q).translation.vector;
    let n = (half_width_m / size_m).ceil() as i64;
    let base = [c.x, c.y, c.z].map(|v| (v / size_m).floor() as i64);
    let mut out = Vec::new();
    for x in -n..=n {
        for y in -n..=n {
            for z in -n..=n {
                let k = [base[0] + x, base[1] + y, base[2] + z];
                out.push(Point3::new(
                    (k[0] as f64 + 0.5) * size_m,
                    (k[1] as f64 + 0.5) * size_m,
                    (k[2] as f64 + 0.5) * size_m,
                ));
            }
        }
    }
    out
}

/// Every path against every voxel (and the voxels at `q`) in one world of all of them.
fn brute_force(
    centres: &[Point3<f64>],
    cube_m: f64,
    step_rad: f64,
    paths: &[Vec<[f64; N_JOINTS]>],
    q: Option<&[f64; N_JOINTS]>,
) -> Vec<bool> {
    let mut out = vec![false; centres.len()];
    if centres.is_empty() {
        return out;
    }
    let world = CollisionWorld::new(&WorldSpec {
        voxel_centers: centres,
        voxel_size_m: cube_m,
        ..WorldSpec::default()
    })
    .unwrap();
    let checker = CollisionChecker::new(ur5e_arm(), world, false);
    let mut found = Vec::new();
    for path in paths {
        found.extend(checker.touched_obstacles_on_path(path, step_rad).unwrap());
    }
    if let Some(q) = q {
        found.extend(checker.touched_obstacles(q));
    }
    for (_, i) in found {
        out[i] = true;
    }
    out
}

/// Over a sequence of voxel sets that come, go and come back (with repeated centres in one
/// call), with paths added between them, the remembered filter drops exactly what checking
/// every path against every voxel drops, with and without the joints of the self filter; some
/// voxels are first seen after the path that swept them, and some but not all are dropped.
#[test]
fn the_remembered_filter_drops_what_checking_every_path_drops() {
    let cube = 0.01 + 2.0 * 0.001;
    let step = 0.25_f64.to_radians();
    let block = block_around(&HOME, 0.2, 0.02);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut filter = SweptVoxels::new(ur5e_arm(), cube, step, 0.01).unwrap();
    let mut paths: Vec<Vec<[f64; N_JOINTS]>> = Vec::new();
    let mut seen = vec![false; block.len()];
    let z_min = block.iter().map(|c| c.z).fold(f64::INFINITY, f64::min);
    let (mut late_and_swept, mut n_dropped, mut n_total) = (0, 0, 0);
    let mut q = HOME;
    for step_no in 0..5 {
        let target: [f64; N_JOINTS] = std::array::from_fn(|j| q[j] + rng.gen_range(-0.25..0.25));
        let path: Vec<[f64; N_JOINTS]> = (0..=4)
            .map(|k| std::array::from_fn(|j| q[j] + (target[j] - q[j]) * f64::from(k) / 4.0))
            .collect();
        filter.add_path(&path).unwrap();
        paths.push(path);
        q = target;
        let present: Vec<usize> = (0..block.len())
            .filter(|&i| rng.gen_bool(0.67) && block[i].z < z_min + 0.08 * f64::from(step_no + 1))
            .collect();
        let mut centres: Vec<Point3<f64>> = present.iter().map(|&i| block[i]).collect();
        let repeated: Vec<Point3<f64>> = centres.iter().take(5).copied().collect();
        centres.extend(repeated);
        for q_now in [None, Some(&q)] {
            let got = filter.dropped(&centres, q_now).unwrap();
            let want = brute_force(&centres, cube, step, &paths, q_now);
            assert_eq!(got, want, "step {step_no}, q {q_now:?}");
            n_dropped += got.iter().filter(|&&d| d).count();
            n_total += got.len();
        }
        let old = brute_force(&centres, cube, step, &paths[..paths.len() - 1], None);
        late_and_swept += present
            .iter()
            .zip(&old)
            .filter(|(&i, &d)| d && !seen[i])
            .count();
        for &i in &present {
            seen[i] = true;
        }
    }
    assert!(late_and_swept > 0);
    assert!(
        0 < n_dropped && n_dropped < n_total,
        "{n_dropped} of {n_total}"
    );
    assert_eq!(filter.n_paths(), 5);
}

/// A rejected call (a non-finite centre, bad joints, a bad path) names the argument and the
/// row and changes nothing: the next good call answers as a fresh filter would.
#[test]
fn a_rejected_call_names_the_row_and_changes_nothing() {
    let cube = 0.012;
    let step = 0.25_f64.to_radians();
    let block = block_around(&HOME, 0.1, 0.02);
    let mut filter = SweptVoxels::new(ur5e_arm(), cube, step, 0.01).unwrap();
    let path = vec![HOME, std::array::from_fn(|j| HOME[j] + 0.2)];
    filter.add_path(&path).unwrap();
    let mut bad = block.clone();
    bad[7].y = f64::NAN;
    let err = filter.dropped(&bad, None).unwrap_err().to_string();
    assert!(
        err.contains("voxel_centers") && err.contains("row 7"),
        "{err}"
    );
    let mut bad_q = HOME;
    bad_q[2] = f64::INFINITY;
    assert!(filter
        .dropped(&block, Some(&bad_q))
        .unwrap_err()
        .to_string()
        .contains('q'));
    let mut bad_path = path.clone();
    bad_path[1][0] = f64::NAN;
    let err = filter.add_path(&bad_path).unwrap_err().to_string();
    assert!(err.contains("waypoints") && err.contains("row 1"), "{err}");
    assert_eq!((filter.n_voxels(), filter.n_paths()), (0, 1));
    let got = filter.dropped(&block, Some(&HOME)).unwrap();
    assert_eq!(got, brute_force(&block, cube, step, &[path], Some(&HOME)));
    assert!(got.iter().any(|&d| d));
    for (name, made) in [
        ("cube_m", SweptVoxels::new(ur5e_arm(), 0.0, step, 0.01)),
        (
            "step_rad",
            SweptVoxels::new(ur5e_arm(), cube, f64::NAN, 0.01),
        ),
        (
            "box_margin_m",
            SweptVoxels::new(ur5e_arm(), cube, step, -1.0),
        ),
    ] {
        assert!(made.unwrap_err().to_string().contains(name), "{name}");
    }
}
