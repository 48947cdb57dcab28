//! `VoxelMap::insert_scan_labelled` and the queries on arbitrary points, labels and options.
//!
//! Input layout (all little-endian, missing bytes read as zeros):
//! byte 0: options (bit 0 ray mode, bit 1 labels on, bit 2 max range on, bits 3-5 voxel size);
//! bytes 1..25: the sensor origin (3 x f64, raw bits: NaN, infinities, subnormals, 1e300 all
//! occur); bytes 25..33: max range (f64); then 24-byte points (at most 64), and after them one
//! label byte per point. The map is capped at 20,000 voxels so every input runs in milliseconds.
//!
//! Checked: no panic; an error leaves the map unchanged; a success reports at most one hit
//! voxel per point and keeps every occupied voxel's class evidence consistent.
#![no_main]

use libfuzzer_sys::fuzz_target;
use nbv_core::voxel_map::{RayMode, VoxelMap, VoxelMapParams, LABEL_APPLE, N_CLASSES};

const VOXEL_SIZES: [f64; 8] = [0.01, 0.005, 0.05, 0.1, 1e-4, 10.0, 0.0, f64::NAN];

fn f64_at(data: &[u8], at: usize) -> f64 {
    let mut b = [0_u8; 8];
    for (i, v) in b.iter_mut().enumerate() {
        *v = data.get(at + i).copied().unwrap_or(0);
    }
    f64::from_le_bytes(b)
}

fuzz_target!(|data: &[u8]| {
    let opts = data.first().copied().unwrap_or(0);
    let mode = if opts & 0x40 != 0 {
        RayMode::PerVoxel
    } else if opts & 1 == 0 {
        RayMode::Grouped
    } else {
        RayMode::PerPoint
    };
    let params = VoxelMapParams {
        voxel_size_m: VOXEL_SIZES[usize::from((opts >> 3) & 7)],
        max_voxels: 20_000,
        ..VoxelMapParams::default()
    };
    let Ok(mut map) = VoxelMap::with_params(params) else {
        return;
    };
    let origin = [f64_at(data, 1), f64_at(data, 9), f64_at(data, 17)];
    let max_range = (opts & 4 != 0).then(|| f64_at(data, 25));
    let body = data.get(33..).unwrap_or_default();
    let n = (body.len() / 25).min(64);
    let points: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            [
                f64_at(body, 24 * i),
                f64_at(body, 24 * i + 8),
                f64_at(body, 24 * i + 16),
            ]
        })
        .collect();
    let labels: Vec<u8> = (0..n)
        .map(|i| body.get(24 * n + i).copied().unwrap_or(0) % (N_CLASSES as u8 + 1))
        .collect();
    let labels = (opts & 2 != 0).then_some(labels.as_slice());

    // A first scan, then the fuzzed one on top of it.
    let _ = map.insert_scan(&[[0.3, 0.1, 0.2], [0.1, -0.2, 0.4]], [0.0; 3], None);
    let before = (map.occupied(), map.free_keys());
    match map.insert_scan_labelled(&points, labels, origin, max_range, mode) {
        Err(_) => assert_eq!((map.occupied(), map.free_keys()), before),
        Ok(stats) => {
            assert!(stats.n_hit_voxels <= n as u64);
            assert_eq!(stats.n_points, n as u64);
            assert!(map.n_voxels() <= 20_000);
        }
    }
    for v in map.occupied() {
        let total: u64 = v.class_counts.iter().map(|&c| u64::from(c)).sum();
        assert!(total >= 1 && total <= v.hit_count, "{v:?}");
        assert!(v.point_mean.iter().all(|c| c.is_finite()));
        let info = map.voxel(v.key).expect("an occupied voxel is observed");
        assert_eq!((info.class, info.hit_count), (v.class, v.hit_count));
    }
    // Queries on the same hostile numbers never panic.
    let _ = map.query(&points);
    let _ = map.count_unknown_along_rays(origin, &points);
    let _ = map.region_of_interest(LABEL_APPLE, f64_at(data, 25).abs().min(0.05));
    let _ = map.frontier_keys(Some((origin, [f64_at(data, 25); 3])));
    let _ = map.frontier_keys(None);
});
