//! Binary save/load of a [`VoxelMap`] (format in the parent module's docs).

use std::path::Path;

use super::{Cell, EndpointStats, KeyMap, VoxelKey, VoxelMap, VoxelMapParams, KEY_LIMIT, NO_STATS};
use crate::error::{NbvError, Result};

const MAGIC: &[u8; 8] = b"NBVVOXEL";
const VERSION: u32 = 1;
const HEADER_BYTES: usize = 8 + 4 + 6 * 8 + 8 + 8;
const RECORD_BYTES: usize = 12 + 4 + 8 + 24;

pub(super) fn save(map: &VoxelMap, path: &Path) -> Result<()> {
    let mut records: Vec<(VoxelKey, Cell)> = map.cells.iter().map(|(k, c)| (*k, *c)).collect();
    records.sort_unstable_by_key(|(k, _)| *k);
    let mut buf = Vec::with_capacity(HEADER_BYTES + records.len() * RECORD_BYTES);
    buf.extend_from_slice(MAGIC);
    buf.extend_from_slice(&VERSION.to_le_bytes());
    let p = &map.params;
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
    buf.extend_from_slice(&(records.len() as u64).to_le_bytes());
    for (key, cell) in &records {
        for k in key {
            buf.extend_from_slice(&k.to_le_bytes());
        }
        buf.extend_from_slice(&cell.log_odds.to_le_bytes());
        let stats = map
            .endpoints
            .get(cell.stats as usize)
            .copied()
            .unwrap_or(EndpointStats {
                count: 0,
                mean: [0.0; 3],
            });
        buf.extend_from_slice(&stats.count.to_le_bytes());
        for m in stats.mean {
            buf.extend_from_slice(&m.to_le_bytes());
        }
    }
    std::fs::write(path, &buf).map_err(|source| NbvError::Io {
        path: path.to_path_buf(),
        source,
    })
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl Reader<'_> {
    fn err(&self, problem: String) -> NbvError {
        NbvError::Format {
            path: self.path.to_path_buf(),
            problem,
        }
    }

    fn take<const N: usize>(&mut self, field: &str) -> Result<[u8; N]> {
        let out = self
            .bytes
            .get(self.pos..self.pos + N)
            .and_then(|s| <[u8; N]>::try_from(s).ok())
            .ok_or_else(|| {
                self.err(format!(
                    "truncated: {field} needs {N} bytes at offset {}, the file has {} bytes",
                    self.pos,
                    self.bytes.len()
                ))
            })?;
        self.pos += N;
        Ok(out)
    }

    fn f64(&mut self, field: &str) -> Result<f64> {
        self.take::<8>(field).map(f64::from_le_bytes)
    }

    fn u64(&mut self, field: &str) -> Result<u64> {
        self.take::<8>(field).map(u64::from_le_bytes)
    }
}

pub(super) fn load(path: &Path) -> Result<VoxelMap> {
    let bytes = std::fs::read(path).map_err(|source| NbvError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut r = Reader {
        bytes: &bytes,
        pos: 0,
        path,
    };
    let magic = r.take::<8>("the magic")?;
    if &magic != MAGIC {
        return Err(r.err(format!(
            "not a voxel map file: the magic is {magic:?}, expected {MAGIC:?} (\"NBVVOXEL\")"
        )));
    }
    let version = u32::from_le_bytes(r.take::<4>("the version")?);
    if version != VERSION {
        return Err(r.err(format!(
            "unsupported format version {version}, this build reads version {VERSION}"
        )));
    }
    let params = VoxelMapParams {
        voxel_size_m: r.f64("voxel_size_m")?,
        prob_hit: r.f64("prob_hit")?,
        prob_miss: r.f64("prob_miss")?,
        clamp_min: r.f64("clamp_min")?,
        clamp_max: r.f64("clamp_max")?,
        occupancy_threshold: r.f64("occupancy_threshold")?,
        max_voxels: r.u64("max_voxels")?,
    };
    let mut map = VoxelMap::with_params(params)
        .map_err(|e| r.err(format!("invalid parameter in the header: {e}")))?;
    let n = r.u64("the record count")?;
    let body = bytes.len() - r.pos;
    let expected = u128::from(n) * (RECORD_BYTES as u128);
    if expected != body as u128 {
        return Err(r.err(format!(
            "the header announces {n} records ({expected} bytes) but {body} bytes follow the \
             header ({RECORD_BYTES} bytes per record); the file is truncated or has trailing bytes"
        )));
    }
    if n > params.max_voxels {
        return Err(r.err(format!(
            "{n} records exceed the file's own max_voxels = {}",
            params.max_voxels
        )));
    }
    let mut cells: KeyMap<Cell> = KeyMap::default();
    cells.reserve(n as usize);
    let mut previous: Option<VoxelKey> = None;
    for i in 0..n {
        let at = r.pos;
        let key = [
            i32::from_le_bytes(r.take::<4>("a key")?),
            i32::from_le_bytes(r.take::<4>("a key")?),
            i32::from_le_bytes(r.take::<4>("a key")?),
        ];
        let log_odds = f32::from_le_bytes(r.take::<4>("a log-odds")?);
        let count = r.u64("a hit count")?;
        let mean = [r.f64("a mean")?, r.f64("a mean")?, r.f64("a mean")?];
        if key
            .iter()
            .any(|k| k.unsigned_abs() > KEY_LIMIT.unsigned_abs())
        {
            return Err(r.err(format!(
                "record {i} (offset {at}): key {key:?} is outside ±2^30"
            )));
        }
        if previous.is_some_and(|p| p >= key) {
            return Err(r.err(format!(
                "record {i} (offset {at}): key {key:?} is not greater than the previous key \
                 {previous:?}; records must be sorted and unique"
            )));
        }
        previous = Some(key);
        if !(log_odds >= map.clamp_min_log && log_odds <= map.clamp_max_log) {
            return Err(r.err(format!(
                "record {i} (offset {at}): log-odds {log_odds} is outside the clamping range \
                 [{}, {}]",
                map.clamp_min_log, map.clamp_max_log
            )));
        }
        let stats = if count == 0 {
            NO_STATS
        } else {
            if !mean.iter().all(|m| m.is_finite()) {
                return Err(r.err(format!(
                    "record {i} (offset {at}): the endpoint mean {mean:?} is not finite"
                )));
            }
            map.endpoints.push(EndpointStats { count, mean });
            (map.endpoints.len() - 1) as u32
        };
        cells.insert(key, Cell { log_odds, stats });
    }
    map.cells = cells;
    Ok(map)
}
