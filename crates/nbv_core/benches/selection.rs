//! Next-view selection.
//!
//! * `bins`: the seed's rule on a seed-sized cloud (5 apples, 2000 points on their robot-facing
//!   sides); mirrors `benches/bench_selection.py`.
//! * `gain`: the occlusion-aware gain strategy on a 1 cm map of the seed scene with leaves: the
//!   five seed apples, 40 leaf discs around them and a backdrop at x = 1.1 m, scanned (320 × 240,
//!   62.4°, 1 m range) from the start pose and from two bin views; more than 200 candidates
//!   (bin, region-of-interest and frontier views), 32 × 24 rays each. Mirrors
//!   `python -m applenbv.bench.gain_select`, which also times the numpy peer on the same map.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)] // bench harness

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use nalgebra::{Point3, Vector3};
use nbv_core::bins::bin_counts;
use nbv_core::planner::{
    CandidateSettings, NbvPlanner, PlannerConfig, SphereObservation, Strategy,
};
use nbv_core::views::{look_at, view_for_bin, ReachLimits, ViewSettings};
use nbv_core::voxel_map::VoxelMap;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const RADIUS: f64 = 0.0487;
const APPLES: [[f64; 3]; 5] = [
    [0.800, -0.0749, 0.615],
    [0.747, 0.111, 0.674],
    [0.829, -0.200, 0.724],
    [0.832, 0.069, 0.516],
    [0.874, -0.192, 0.516],
];
const POINTS_PER_APPLE: usize = 400;

/// Points on the half of each apple that faces the robot base, with ±1 mm radial noise.
fn seed_map() -> (Vec<Point3<f64>>, Vec<Vec<i64>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut points = Vec::new();
    let mut indices = Vec::new();
    for c in APPLES {
        let c = Point3::from(c);
        let toward = Vector3::new(-c.x, -c.y, 0.0).normalize();
        let start = points.len() as i64;
        while points.len() < (indices.len() + 1) * POINTS_PER_APPLE {
            let d = Vector3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            );
            let n = d.norm();
            if !(1e-3..=1.0).contains(&n) || d.dot(&toward) < 0.0 {
                continue;
            }
            let r = RADIUS + rng.gen_range(-0.001..0.001);
            points.push(c + d * (r / n));
        }
        indices.push((start..points.len() as i64).collect());
    }
    (points, indices)
}

/// A leaf: a disc with centre, unit normal and radius.
struct Disc {
    center: Point3<f64>,
    normal: Vector3<f64>,
    radius: f64,
}

/// The seed scene with leaves (module docs).
struct Scene {
    discs: Vec<Disc>,
}

impl Scene {
    fn new() -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let discs = (0..40)
            .map(|_| {
                let center = Point3::new(
                    rng.gen_range(0.65..1.0),
                    rng.gen_range(-0.32..0.22),
                    rng.gen_range(0.42..0.82),
                );
                let normal = Vector3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                )
                .normalize();
                Disc {
                    center,
                    normal,
                    radius: rng.gen_range(0.02..0.04),
                }
            })
            .collect();
        Self { discs }
    }

    /// Distance to the first surface along the ray, if any.
    fn hit(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let mut best = f64::INFINITY;
        for c in APPLES {
            let oc = o - Point3::from(c);
            let b = d.dot(&oc);
            let disc = b * b - (oc.norm_squared() - RADIUS * RADIUS);
            if disc > 0.0 {
                let t = -b - disc.sqrt();
                if t > 0.0 {
                    best = best.min(t);
                }
            }
        }
        for leaf in &self.discs {
            let den = d.dot(&leaf.normal);
            if den.abs() > 1e-9 {
                let t = (leaf.center - o).dot(&leaf.normal) / den;
                if t > 0.0 && (o + d * t - leaf.center).norm() <= leaf.radius {
                    best = best.min(t);
                }
            }
        }
        if d.x > 1e-9 {
            best = best.min((1.1 - o.x) / d.x);
        }
        best.is_finite().then_some(best)
    }

    /// A 320 × 240 depth scan from `position` looking at `target` (hits within 1 m).
    fn scan(&self, position: Point3<f64>, target: Point3<f64>) -> Vec<[f64; 3]> {
        let r = look_at(position.into(), target.into()).unwrap();
        let (w, h) = (320, 240);
        let f = (f64::from(w) / 2.0) / (62.4_f64.to_radians() / 2.0).tan();
        let mut out = Vec::new();
        for v in 0..h {
            for u in 0..w {
                let d_cam = Vector3::new(
                    (f64::from(u) + 0.5 - f64::from(w) / 2.0) / f,
                    (f64::from(v) + 0.5 - f64::from(h) / 2.0) / f,
                    1.0,
                )
                .normalize();
                let d = r * d_cam;
                if let Some(t) = self.hit(&position, &d) {
                    if t <= 1.0 {
                        out.push((position + d * t).into());
                    }
                }
            }
        }
        out
    }
}

/// The 1 cm map of the leafy seed scene after three scans.
fn leafy_map() -> VoxelMap {
    let scene = Scene::new();
    let mut map = VoxelMap::new(0.01).unwrap();
    let start = Point3::new(0.3, 0.0, 0.75);
    let limits = ReachLimits::new([0.0, 0.0, 0.1625], 0.8, 0.2).unwrap();
    let settings = ViewSettings::new([0.0; 3], None, limits).unwrap();
    let mut poses = vec![(start, start + Vector3::x())];
    for (apple, bin) in [(0, 7), (3, 9)] {
        let v = view_for_bin(APPLES[apple], bin, &settings).unwrap();
        poses.push((v.position, v.target));
    }
    for (p, t) in poses {
        let points = scene.scan(p, t);
        map.insert_scan(&points, p.into(), Some(1.0)).unwrap();
    }
    map
}

fn bench(c: &mut Criterion) {
    let (points, indices) = seed_map();
    let spheres: Vec<SphereObservation<'_>> = APPLES
        .iter()
        .zip(&indices)
        .map(|(center, idx)| SphereObservation {
            center: *center,
            radius: RADIUS,
            inlier_indices: idx,
        })
        .collect();
    let config = PlannerConfig::new([0.0; 3], [0.0, 0.0, 0.1625], 0.8, 0.2, None, 100).unwrap();
    c.bench_function("next_view seed map (5 apples, 2000 points)", |b| {
        b.iter_batched(
            || NbvPlanner::new(config).unwrap(),
            |mut planner| black_box(planner.next_view(None, &points, &spheres).unwrap()),
            BatchSize::SmallInput,
        );
    });
    c.bench_function("bin_counts 400 points", |b| {
        b.iter(|| black_box(bin_counts(&points[..400], APPLES[0], [0.0; 3]).unwrap()));
    });

    let map = leafy_map();
    let bare: Vec<SphereObservation<'_>> = APPLES
        .iter()
        .map(|center| SphereObservation {
            center: *center,
            radius: RADIUS,
            inlier_indices: &[],
        })
        .collect();
    // Every candidate family (the default is the bin views alone, too few for the target's
    // >= 200 candidates).
    let mut gain = config.with_strategy(Strategy::Gain);
    gain.candidates = CandidateSettings::every_family();
    let mut probe = NbvPlanner::new(gain).unwrap();
    probe.next_view(Some(&map), &[], &bare).unwrap();
    let n = probe.last_candidates().len();
    println!(
        "gain bench map: {} voxels ({} occupied), {n} candidates",
        map.n_voxels(),
        map.n_occupied()
    );
    assert!(
        n >= 200,
        "the gain bench needs at least 200 candidates, got {n}"
    );
    for stride in [4, 1] {
        let mut cfg = gain;
        cfg.gain.exploration_ray_stride = stride;
        let name = format!(
            "gain next_view leafy seed map ({n} candidates, 32x24 rays, exploration stride {stride})"
        );
        c.bench_function(&name, |b| {
            b.iter_batched(
                || NbvPlanner::new(cfg).unwrap(),
                |mut planner| black_box(planner.next_view(Some(&map), &[], &bare).unwrap()),
                BatchSize::SmallInput,
            );
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
