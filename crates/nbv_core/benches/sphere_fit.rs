//! Criterion bench of `fit_spheres` on a seed-sized map: 5 apples of radius 4.87 cm seen from one
//! side, 1 mm noise, reduced to 1 cm voxel means, plus 10 % uniform outliers (the same cloud as
//! `benches/bench_sphere_fit.py`). Also times one against two rayon threads on the same apples
//! at 2 mm voxels (~32k points, above `PARALLEL_MIN_POINTS`), to justify that threshold.
#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

use std::collections::BTreeMap;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Point3, Vector3};
use nbv_core::sphere_fit::{fit_spheres, FitParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Seed-like map: apples on a 2-row layout in front of a camera; voxel means at `voxel_m`.
fn seed_like_cloud(voxel_m: f64, seed: u64) -> Vec<Point3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centers = [
        Point3::new(0.00, 0.60, 0.50),
        Point3::new(0.11, 0.62, 0.52),
        Point3::new(-0.12, 0.58, 0.47),
        Point3::new(0.05, 0.63, 0.62),
        Point3::new(-0.06, 0.61, 0.38),
    ];
    let camera = Point3::new(0.0, 0.1, 0.5);
    let r = 0.0487;
    let mut voxels: BTreeMap<(i64, i64, i64), (Vector3<f64>, usize)> = BTreeMap::new();
    for c in &centers {
        let toward = (camera - c).normalize();
        for _ in 0..20_000 {
            let u = Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)).normalize();
            if u.dot(&toward) <= 0.0 {
                continue;
            }
            let p = c + u * (r + 0.001 * gauss(&mut rng));
            let key = (
                (p.x / voxel_m).floor() as i64,
                (p.y / voxel_m).floor() as i64,
                (p.z / voxel_m).floor() as i64,
            );
            let e = voxels.entry(key).or_insert((Vector3::zeros(), 0));
            e.0 += p.coords;
            e.1 += 1;
        }
    }
    let mut points: Vec<Point3<f64>> = voxels
        .values()
        .map(|(s, n)| Point3::from(s / *n as f64))
        .collect();
    let n_out = points.len() / 10;
    for _ in 0..n_out {
        points.push(Point3::new(
            rng.gen_range(-0.25..0.25),
            rng.gen_range(0.45..0.75),
            rng.gen_range(0.3..0.7),
        ));
    }
    points
}

fn bench(c: &mut Criterion) {
    let params = FitParams::default();
    let cloud = seed_like_cloud(0.01, 1);
    let n = cloud.len();
    c.bench_function(
        &format!("fit_spheres seed-like 1 cm voxels ({n} points)"),
        |b| {
            b.iter(|| fit_spheres(black_box(&cloud), &params, 0));
        },
    );
    let dense = seed_like_cloud(0.002, 2);
    let n = dense.len();
    for threads in [1usize, 2] {
        let Ok(pool) = rayon::ThreadPoolBuilder::new().num_threads(threads).build() else {
            continue;
        };
        c.bench_function(
            &format!("fit_spheres 2 mm voxels ({n} points), {threads} thread(s)"),
            |b| {
                pool.install(|| b.iter(|| fit_spheres(black_box(&dense), &params, 0)));
            },
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
