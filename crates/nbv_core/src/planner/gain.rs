//! The gain model: a dense grid of the region the rays cross, and ray casting through it.
//!
//! See the [planner's module docs](super) for the model; this file is its implementation.

use nalgebra::{Point3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::voxel_map::{VoxelKey, VoxelMap, VoxelState};
pub use crate::voxel_map::{LABEL_APPLE, LABEL_OTHER};
use crate::{NbvError, Result};

/// What the gain model reads from an occupancy map: its voxel size and, in one pass, every
/// observed voxel with its state and class.
///
/// [`VoxelMap`] implements it; tests implement it on small hand-made maps. Keys follow the
/// map's rule `floor(coordinate / voxel_size_m)`.
pub trait OccupancySource: Sync {
    /// Edge length of a voxel (metres).
    fn voxel_size_m(&self) -> f64;

    /// Calls `f(key, state, class)` for every observed voxel (free or occupied), in any order.
    /// `class` is the voxel's class ([`crate::voxel_map::VoxelMap::voxel`]: the class with most
    /// hits, [`LABEL_OTHER`] without hits); the planner reads only whether an occupied voxel is
    /// [`LABEL_APPLE`].
    fn for_each_observed(&self, f: &mut dyn FnMut(VoxelKey, VoxelState, u8));

    /// For each point, whether its cell is never observed with an occupied voxel's centre
    /// within `margin_m` of its centre ([`VoxelMap::unknown_near_occupied_at`], the same test;
    /// `false` for a non-finite point or one whose key does not fit an `i32`).
    ///
    /// The default reads every observed voxel once ([`Self::for_each_observed`]) and compares
    /// each never-observed point's cell with every occupied voxel: exact, for small hand-made
    /// maps; [`VoxelMap`] answers with a ball search of its hash map.
    ///
    /// # Errors
    /// [`NbvError::InvalidArgument`] naming `margin_m` (not a finite number >= 0).
    fn unknown_near_occupied_at(&self, points: &[[f64; 3]], margin_m: f64) -> Result<Vec<bool>> {
        crate::voxel_map::check_margin(margin_m)?;
        let size = self.voxel_size_m();
        let mut observed = std::collections::HashSet::new();
        let mut occupied = Vec::new();
        self.for_each_observed(&mut |key, state, _| {
            observed.insert(key);
            if state == VoxelState::Occupied {
                occupied.push(key);
            }
        });
        let key_of = |p: &[f64; 3]| -> Option<[i64; 3]> {
            let k = p.map(|c| (c / size).floor());
            k.iter()
                .all(|c| c.is_finite() && c.abs() < f64::from(i32::MAX))
                .then(|| k.map(|c| c as i64))
        };
        Ok(points
            .iter()
            .map(|p| {
                key_of(p).is_some_and(|k| {
                    let key = k.map(|c| c as i32);
                    !observed.contains(&key)
                        && occupied.iter().any(|o| {
                            let d2: i64 = (0..3).map(|a| (k[a] - i64::from(o[a])).pow(2)).sum();
                            (d2 as f64).sqrt() * size <= margin_m + 1e-9
                        })
                })
            })
            .collect())
    }
}

impl OccupancySource for VoxelMap {
    fn voxel_size_m(&self) -> f64 {
        VoxelMap::voxel_size_m(self)
    }

    fn for_each_observed(&self, f: &mut dyn FnMut(VoxelKey, VoxelState, u8)) {
        self.for_each_voxel_unsorted(f);
    }

    fn unknown_near_occupied_at(&self, points: &[[f64; 3]], margin_m: f64) -> Result<Vec<bool>> {
        VoxelMap::unknown_near_occupied_at(self, points, margin_m)
    }
}

/// The codes of the gain grid's cells (module docs of [`super`]: the cell classes).
pub mod cell {
    /// Never observed, outside the workspace box and the region of interest.
    pub const UNKNOWN: u8 = 0;
    /// Never observed, inside the workspace box (exploration information).
    pub const WORKSPACE_UNKNOWN: u8 = 1;
    /// Never observed, within the margin of a fitted apple or of an apple voxel.
    pub const ROI_UNKNOWN: u8 = 2;
    /// Observed free.
    pub const FREE: u8 = 3;
    /// Observed occupied, any class.
    pub const OCCUPIED: u8 = 4;
    /// Predicted apple body: never observed, inside a fitted sphere, no new information.
    pub const SOLID: u8 = 5;
    /// Predicted unobserved apple surface: never observed, on the boundary of a fitted sphere,
    /// no occupied voxel among its 26 neighbours.
    pub const SURFACE: u8 = 6;
    /// Number of codes.
    pub const N_CODES: usize = 7;

    /// Whether a code is one of the never-observed ones a ray can pass through.
    pub fn is_unknown(code: u8) -> bool {
        code <= ROI_UNKNOWN
    }
}

/// Weights and transmissions of the cell codes, and the ray stop rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Tables {
    pub(crate) weight: [f64; cell::N_CODES],
    pub(crate) transmission: [f64; cell::N_CODES],
    pub(crate) min_visibility: f64,
}

impl Tables {
    pub(crate) fn new(
        unknown_transmission: f64,
        surface_weight: f64,
        roi_weight: f64,
        exploration_weight: f64,
        min_visibility: f64,
    ) -> Self {
        let mut weight = [0.0; cell::N_CODES];
        let mut transmission = [0.0; cell::N_CODES];
        weight[cell::WORKSPACE_UNKNOWN as usize] = exploration_weight;
        weight[cell::ROI_UNKNOWN as usize] = roi_weight;
        weight[cell::SURFACE as usize] = surface_weight;
        for code in [cell::UNKNOWN, cell::WORKSPACE_UNKNOWN, cell::ROI_UNKNOWN] {
            transmission[code as usize] = unknown_transmission;
        }
        transmission[cell::FREE as usize] = 1.0;
        Self {
            weight,
            transmission,
            min_visibility,
        }
    }
}

/// An axis-aligned box of voxel keys, both ends included.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct KeyRange {
    pub(crate) min: [i64; 3],
    pub(crate) max: [i64; 3],
}

impl KeyRange {
    /// The keys of the voxels that a box `[lo, hi]` (metres) touches, or `None` when a key
    /// would not fit an `i64` comfortably (checked in `f64` before any cast).
    pub(crate) fn of_box(lo: [f64; 3], hi: [f64; 3], voxel_size_m: f64) -> Option<Self> {
        let mut min = [0_i64; 3];
        let mut max = [0_i64; 3];
        for axis in 0..3 {
            let a = (lo[axis] / voxel_size_m).floor();
            let b = (hi[axis] / voxel_size_m).floor();
            if !(a.abs() < 4e15 && b.abs() < 4e15 && a <= b) {
                return None;
            }
            min[axis] = a as i64;
            max[axis] = b as i64;
        }
        Some(Self { min, max })
    }

    fn dims(&self) -> [u64; 3] {
        [0, 1, 2].map(|a| (self.max[a] - self.min[a] + 1) as u64)
    }

    fn intersect(&self, other: &Self) -> Option<Self> {
        let min = [0, 1, 2].map(|a| self.min[a].max(other.min[a]));
        let max = [0, 1, 2].map(|a| self.max[a].min(other.max[a]));
        (0..3)
            .all(|a| min[a] <= max[a])
            .then_some(Self { min, max })
    }

    fn contains(&self, key: [i64; 3]) -> bool {
        (0..3).all(|a| self.min[a] <= key[a] && key[a] <= self.max[a])
    }
}

/// The dense grid of cell codes over the region the rays cross.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    range: KeyRange,
    dims: [usize; 3],
    voxel_size_m: f64,
    workspace: Option<KeyRange>,
    cells: Vec<u8>,
    /// Occupied apple-class voxels inside the grid, sorted.
    apple_voxels: Vec<[i64; 3]>,
}

/// A frontier voxel: its centre and the unit direction from its unknown neighbours toward its
/// free side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FrontierVoxel {
    pub(crate) center: Point3<f64>,
    pub(crate) outward: Vector3<f64>,
}

const NEIGHBOURS_6: [[i64; 3]; 6] = [
    [-1, 0, 0],
    [1, 0, 0],
    [0, -1, 0],
    [0, 1, 0],
    [0, 0, -1],
    [0, 0, 1],
];

impl Grid {
    /// The grid over `range`, filled from the map, then marked with the region of interest and
    /// the predicted apple bodies of `spheres` (centre, radius).
    ///
    /// # Errors
    /// [`NbvError::LimitExceeded`] when the grid would have more than `max_cells` cells.
    pub(crate) fn build(
        map: &dyn OccupancySource,
        range: KeyRange,
        workspace: KeyRange,
        spheres: &[(Point3<f64>, f64)],
        roi_margin_m: f64,
        max_cells: u64,
    ) -> Result<Self> {
        let d = range.dims();
        let n = d[0]
            .checked_mul(d[1])
            .and_then(|v| v.checked_mul(d[2]))
            .filter(|&n| n <= max_cells)
            .ok_or_else(|| NbvError::LimitExceeded {
                what: "the planner's gain grid",
                needed: format!("{} x {} x {} cells", d[0], d[1], d[2]),
                limit: format!("{max_cells} cells"),
                hint: "shrink the workspace box (workspace_min_m, workspace_max_m), use larger \
                       voxels, or raise max_grid_cells",
            })?;
        let dims = d.map(|v| v as usize);
        let mut grid = Self {
            range,
            dims,
            voxel_size_m: map.voxel_size_m(),
            workspace: range.intersect(&workspace),
            cells: vec![cell::UNKNOWN; n as usize],
            apple_voxels: Vec::new(),
        };
        grid.mark_workspace();
        let mut apple_voxels = Vec::new();
        map.for_each_observed(&mut |key, state, class| {
            let key = key.map(i64::from);
            if let Some(index) = grid.index_of_key(key) {
                let code = match state {
                    VoxelState::Occupied => cell::OCCUPIED,
                    VoxelState::Free => cell::FREE,
                    VoxelState::Unknown => return,
                };
                grid.cells[index] = code;
                if code == cell::OCCUPIED && class == LABEL_APPLE {
                    apple_voxels.push(key);
                }
            }
        });
        // Hash order: sort so that nothing downstream depends on it.
        apple_voxels.sort_unstable();
        grid.mark_region_of_interest(spheres, &apple_voxels, roi_margin_m);
        grid.mark_predicted_apples(spheres);
        grid.apple_voxels = apple_voxels;
        Ok(grid)
    }

    /// Bounds of every region-of-interest and predicted-surface cell: one per fitted sphere
    /// (`r + max(margin, s/2)`) and one per 10 cm block of apple voxels (their box's bounding
    /// sphere grown by the margin), each grown by half a cell diagonal.
    pub(crate) fn roi_bounds(&self, spheres: &[(Point3<f64>, f64)], margin: f64) -> Vec<RoiBound> {
        let s = self.voxel_size_m;
        let half_diagonal = 0.5 * s * 3.0_f64.sqrt();
        let mut out: Vec<RoiBound> = spheres
            .iter()
            .map(|&(center, r)| RoiBound {
                center,
                radius: r + margin.max(0.5 * s) + half_diagonal,
            })
            .collect();
        let block = ((0.1 / s).ceil() as i64).max(1);
        let mut groups: Vec<([i64; 3], [i64; 3], [i64; 3])> = Vec::new();
        for &key in &self.apple_voxels {
            let id = key.map(|k| k.div_euclid(block));
            match groups.iter_mut().find(|g| g.0 == id) {
                Some(g) => {
                    for (a, &k) in key.iter().enumerate() {
                        g.1[a] = g.1[a].min(k);
                        g.2[a] = g.2[a].max(k);
                    }
                }
                None => groups.push((id, key, key)),
            }
        }
        for (_, lo, hi) in groups {
            let a = self.center_of_key(lo);
            let b = self.center_of_key(hi);
            out.push(RoiBound {
                center: Point3::from((a.coords + b.coords) * 0.5),
                radius: 0.5 * (b - a).norm() + margin + half_diagonal,
            });
        }
        out
    }

    fn mark_workspace(&mut self) {
        let Some(ws) = self.workspace else {
            return;
        };
        let [_, ny, nz] = self.dims;
        let lo = [0, 1, 2].map(|a| (ws.min[a] - self.range.min[a]) as usize);
        let hi = [0, 1, 2].map(|a| (ws.max[a] - self.range.min[a]) as usize);
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                let row = (x * ny + y) * nz;
                if let Some(span) = self.cells.get_mut(row + lo[2]..=row + hi[2]) {
                    span.fill(cell::WORKSPACE_UNKNOWN);
                }
            }
        }
    }

    fn index_of_key(&self, key: [i64; 3]) -> Option<usize> {
        if !self.range.contains(key) {
            return None;
        }
        let [_, ny, nz] = self.dims;
        let l = [0, 1, 2].map(|a| (key[a] - self.range.min[a]) as usize);
        Some((l[0] * ny + l[1]) * nz + l[2])
    }

    fn center_of_key(&self, key: [i64; 3]) -> Point3<f64> {
        let s = self.voxel_size_m;
        Point3::new(
            (key[0] as f64 + 0.5) * s,
            (key[1] as f64 + 0.5) * s,
            (key[2] as f64 + 0.5) * s,
        )
    }

    /// The key range of the voxels whose centres may lie within `radius` of `center`.
    fn keys_near(&self, center: &Point3<f64>, radius: f64) -> Option<KeyRange> {
        let lo = [center.x - radius, center.y - radius, center.z - radius];
        let hi = [center.x + radius, center.y + radius, center.z + radius];
        KeyRange::of_box(lo, hi, self.voxel_size_m)?.intersect(&self.range)
    }

    fn for_keys(range: KeyRange, mut f: impl FnMut([i64; 3])) {
        for x in range.min[0]..=range.max[0] {
            for y in range.min[1]..=range.max[1] {
                for z in range.min[2]..=range.max[2] {
                    f([x, y, z]);
                }
            }
        }
    }

    /// Unknown cells within `margin` of a sphere's surface (outside or inside it) or of an
    /// apple voxel's centre become [`cell::ROI_UNKNOWN`].
    fn mark_region_of_interest(
        &mut self,
        spheres: &[(Point3<f64>, f64)],
        apple_voxels: &[[i64; 3]],
        margin: f64,
    ) {
        for &(c, r) in spheres {
            let Some(keys) = self.keys_near(&c, r + margin) else {
                continue;
            };
            Self::for_keys(keys, |key| {
                if (self.center_of_key(key) - c).norm() <= r + margin {
                    self.set_roi(key);
                }
            });
        }
        for &voxel in apple_voxels {
            let c = self.center_of_key(voxel);
            let Some(keys) = self.keys_near(&c, margin) else {
                continue;
            };
            Self::for_keys(keys, |key| {
                // The small tolerance keeps exact multiples of the voxel size inside.
                if (self.center_of_key(key) - c).norm() <= margin * (1.0 + 1e-9) {
                    self.set_roi(key);
                }
            });
        }
    }

    fn set_roi(&mut self, key: [i64; 3]) {
        if let Some(index) = self.index_of_key(key) {
            if matches!(self.cells[index], cell::UNKNOWN | cell::WORKSPACE_UNKNOWN) {
                self.cells[index] = cell::ROI_UNKNOWN;
            }
        }
    }

    /// Unknown cells whose centre lies within `r + s/2` of a sphere's centre become
    /// [`cell::SURFACE`] when a 6-neighbour's centre is outside that ball and no 26-neighbour is
    /// occupied, [`cell::SOLID`] otherwise.
    fn mark_predicted_apples(&mut self, spheres: &[(Point3<f64>, f64)]) {
        let half = 0.5 * self.voxel_size_m;
        for &(c, r) in spheres {
            let inside = |key: [i64; 3]| (self.center_of_key(key) - c).norm() <= r + half;
            let Some(keys) = self.keys_near(&c, r + half) else {
                continue;
            };
            let mut marks = Vec::new();
            Self::for_keys(keys, |key| {
                let Some(index) = self.index_of_key(key) else {
                    return;
                };
                if !cell::is_unknown(self.cells[index]) || !inside(key) {
                    return;
                }
                let boundary = NEIGHBOURS_6
                    .iter()
                    .any(|o| !inside([key[0] + o[0], key[1] + o[1], key[2] + o[2]]));
                let code = if boundary && !self.occupied_near(key) {
                    cell::SURFACE
                } else {
                    cell::SOLID
                };
                marks.push((index, code));
            });
            for (index, code) in marks {
                self.cells[index] = code;
            }
        }
    }

    fn occupied_near(&self, key: [i64; 3]) -> bool {
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let k = [key[0] + dx, key[1] + dy, key[2] + dz];
                    if self
                        .index_of_key(k)
                        .is_some_and(|i| self.cells[i] == cell::OCCUPIED)
                    {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// The code of the cell containing `p`, or `None` outside the grid.
    pub(crate) fn code_at(&self, p: &Point3<f64>) -> Option<u8> {
        let key = KeyRange::of_box(p.coords.into(), p.coords.into(), self.voxel_size_m)?.min;
        self.index_of_key(key).map(|i| self.cells[i])
    }

    /// When the cell at local coordinates `l` is a frontier cell (free, inside the workspace
    /// box, with an unknown 6-neighbour inside the grid): its centre and the unit direction away
    /// from its unknown neighbours (`None` also when those cancel out).
    fn frontier_at(&self, l: [usize; 3]) -> Option<FrontierVoxel> {
        let [_, ny, nz] = self.dims;
        let stride = [ny * nz, nz, 1];
        let index = l[0] * stride[0] + l[1] * stride[1] + l[2];
        if self.cells.get(index) != Some(&cell::FREE) {
            return None;
        }
        let mut outward = Vector3::<f64>::zeros();
        let mut any = false;
        for axis in 0..3 {
            let neighbours = [
                (l[axis] > 0).then(|| index - stride[axis]),
                (l[axis] + 1 < self.dims[axis]).then(|| index + stride[axis]),
            ];
            for (neighbour, sign) in neighbours.into_iter().zip([-1.0, 1.0]) {
                if neighbour
                    .and_then(|i| self.cells.get(i))
                    .is_some_and(|&c| cell::is_unknown(c))
                {
                    any = true;
                    outward[axis] -= sign;
                }
            }
        }
        let norm = outward.norm();
        (any && norm > 0.5).then(|| FrontierVoxel {
            center: self.center_of_key([0, 1, 2].map(|a| self.range.min[a] + l[a] as i64)),
            outward: outward / norm,
        })
    }

    /// Up to `n` distinct frontier cells, drawn uniformly: cells of the workspace box are drawn
    /// uniformly (`rng`) and kept when they are frontier cells not drawn before, until `n` are
    /// found or `max_draws` cells were drawn; in the order found.
    pub(crate) fn sample_frontier(
        &self,
        rng: &mut ChaCha8Rng,
        n: usize,
        max_draws: usize,
    ) -> Vec<FrontierVoxel> {
        let Some(ws) = self.workspace else {
            return Vec::new();
        };
        let lo = [0, 1, 2].map(|a| (ws.min[a] - self.range.min[a]) as usize);
        let hi = [0, 1, 2].map(|a| (ws.max[a] - self.range.min[a]) as usize);
        let mut found: Vec<([usize; 3], FrontierVoxel)> = Vec::new();
        for _ in 0..max_draws {
            if found.len() >= n {
                break;
            }
            let l = [0, 1, 2].map(|a| rng.gen_range(lo[a]..=hi[a]));
            if found.iter().any(|(k, _)| *k == l) {
                continue;
            }
            if let Some(voxel) = self.frontier_at(l) {
                found.push((l, voxel));
            }
        }
        found.into_iter().map(|(_, v)| v).collect()
    }

    /// The gain of one ray (the planner's module docs, §5: visibility times weight times the
    /// ray's footprint on the cell, summed over the cells the ray enters, from the cell of
    /// `origin` until the ray has gone `length_m`, leaves the grid, or its visibility drops to
    /// `min_visibility`). The footprint of a cell entered at distance `t` is
    /// `solid_angle_sr · (t / s)²` cells (`s` the voxel size): how many cells of a surface
    /// facing the ray at that range the ray's share of the image covers.
    pub(crate) fn cast_ray(
        &self,
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        length_m: f64,
        solid_angle_sr: f64,
        tables: &Tables,
    ) -> f64 {
        match self.walk_of(origin, direction, length_m) {
            Some(walk) => solid_angle_sr * walk.gain(&self.cells, tables),
            None => 0.0,
        }
    }

    /// Marks every never-observed cell that a ray from `origin` along `direction` crosses
    /// before it meets an occupied cell or a predicted apple cell (or has gone `length_m`, or
    /// leaves the grid) as free: a sensor ray that passed there and returned nothing means
    /// nothing is there (module docs, §5: cells seen empty).
    pub(crate) fn clear_ray(
        &mut self,
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        length_m: f64,
    ) {
        if let Some(walk) = self.walk_of(origin, direction, length_m) {
            walk.clear(&mut self.cells);
        }
    }

    /// The DDA state of a ray from `origin` along the unit `direction` over `length_m`, clipped
    /// to the grid; `None` when it misses the grid.
    fn walk_of(
        &self,
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        length_m: f64,
    ) -> Option<Walk> {
        let s = self.voxel_size_m;
        // Ray in voxel units relative to the grid's corner: u(t) = o + t d, t in voxels.
        let o = [0, 1, 2].map(|a| origin[a] / s - self.range.min[a] as f64);
        let d = [direction.x, direction.y, direction.z];
        let n = self.dims.map(|v| v as f64);
        let (mut t_lo, mut t_hi) = (0.0_f64, length_m / s);
        for a in 0..3 {
            if d[a] == 0.0 {
                if o[a] < 0.0 || o[a] >= n[a] {
                    return None;
                }
            } else {
                let t0 = -o[a] / d[a];
                let t1 = (n[a] - o[a]) / d[a];
                t_lo = t_lo.max(t0.min(t1));
                t_hi = t_hi.min(t0.max(t1));
            }
        }
        if t_lo >= t_hi || t_lo.is_nan() || t_hi.is_nan() {
            return None;
        }
        let dims = self.dims.map(|v| v as i64);
        let [_, ny, nz] = self.dims;
        let stride = [(ny * nz) as i64, nz as i64, 1];
        let mut voxel = [0_i64; 3];
        let mut step = [0_i64; 3];
        let mut t_max = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for a in 0..3 {
            let u = o[a] + t_lo * d[a];
            // `as` truncates toward zero: the same as floor for u >= 0, and the clamp maps
            // every u < 0 to 0 either way (no libm call).
            voxel[a] = (u as i64).clamp(0, dims[a] - 1);
            if d[a] > 0.0 {
                step[a] = 1;
                t_max[a] = (voxel[a] as f64 + 1.0 - o[a]) / d[a];
                t_delta[a] = 1.0 / d[a];
            } else if d[a] < 0.0 {
                step[a] = -1;
                t_max[a] = (voxel[a] as f64 - o[a]) / d[a];
                t_delta[a] = -1.0 / d[a];
            }
        }
        let index = voxel[0] * stride[0] + voxel[1] * stride[1] + voxel[2] * stride[2];
        Some(Walk {
            index: index as usize,
            voxel,
            step,
            t_max,
            t_delta,
            stride: [0, 1, 2].map(|a| (step[a] * stride[a]) as usize),
            dims: self.dims.map(|v| v as u64),
            t_lo,
            t_end: t_hi,
        })
    }

    /// The gain of a camera at `position` with orientation `world_from_camera` (the planner's
    /// module docs, §5): the region-of-interest gain of every ray of `rays` that meets a bound
    /// of `roi`, traced to where it leaves the last bound it meets (no ROI weight lies beyond),
    /// plus the exploration gain of the rays of the exploration subset, traced to `far_m` and
    /// multiplied by the subset's scale.
    pub(crate) fn view_gain(
        &self,
        position: &Point3<f64>,
        world_from_camera: &Rotation3<f64>,
        rays: &RayPattern,
        far_m: f64,
        roi: &[RoiBound],
        tables: &GainTables,
    ) -> f64 {
        let mut ends = vec![0.0_f64; rays.directions.len()];
        for bound in roi {
            rays.mark_exits(position, world_from_camera, bound, far_m, &mut ends);
        }
        let roi_gain: f64 = rays
            .directions
            .iter()
            .zip(&rays.solid_angles_sr)
            .zip(&ends)
            .filter(|(_, &end)| end > 0.0)
            .map(|((d, &omega), &end)| {
                self.cast_ray(position, &(world_from_camera * d), end, omega, &tables.roi)
            })
            .sum();
        let exploration: f64 = rays
            .exploration
            .iter()
            .filter_map(|&i| Some((rays.directions.get(i)?, *rays.solid_angles_sr.get(i)?)))
            .map(|(d, omega)| {
                self.cast_ray(
                    position,
                    &(world_from_camera * d),
                    far_m,
                    omega,
                    &tables.exploration,
                )
            })
            .sum();
        roi_gain + rays.exploration_scale * exploration
    }
}

/// One ray's 3-D DDA walk, with the per-axis state in plain fields so that it stays in
/// registers (the hot loop of the gain).
struct Walk {
    index: usize,
    voxel: [i64; 3],
    step: [i64; 3],
    t_max: [f64; 3],
    t_delta: [f64; 3],
    /// `step · stride` per axis as a wrapping offset of `index`.
    stride: [usize; 3],
    dims: [u64; 3],
    /// Where the walk starts (voxels from the origin).
    t_lo: f64,
    t_end: f64,
}

impl Walk {
    /// Calls `visit(index, t_enter)` for every cell entered, in order (`t_enter`: where the
    /// ray enters it, voxels from the origin), until `visit` returns `false`, the next crossing
    /// comes after `t_end`, or the ray leaves the grid.
    #[inline]
    fn walk(self, mut visit: impl FnMut(usize, f64) -> bool) {
        let [mut tx, mut ty, mut tz] = self.t_max;
        let [dx, dy, dz] = self.t_delta;
        let [mut vx, mut vy, mut vz] = self.voxel;
        let [sx, sy, sz] = self.step;
        let [ix, iy, iz] = self.stride;
        let [nx, ny, nz] = self.dims;
        let t_end = self.t_end;
        let mut index = self.index;
        let mut t_enter = self.t_lo;
        while visit(index, t_enter) {
            // The next cell: across the nearest boundary (ties to the lowest axis).
            if tx <= ty && tx <= tz {
                vx += sx;
                if tx > t_end || vx as u64 >= nx {
                    break;
                }
                index = index.wrapping_add(ix);
                t_enter = tx;
                tx += dx;
            } else if ty <= tz {
                vy += sy;
                if ty > t_end || vy as u64 >= ny {
                    break;
                }
                index = index.wrapping_add(iy);
                t_enter = ty;
                ty += dy;
            } else {
                vz += sz;
                if tz > t_end || vz as u64 >= nz {
                    break;
                }
                index = index.wrapping_add(iz);
                t_enter = tz;
                tz += dz;
            }
        }
    }

    /// Visibility times weight times the squared entry distance (voxels) over the cells
    /// entered, until the visibility drops to `min_visibility` (or the walk ends).
    fn gain(self, cells: &[u8], tables: &Tables) -> f64 {
        let mut table = [(0.0, 1.0); 8];
        for (code, entry) in table.iter_mut().enumerate().take(cell::N_CODES) {
            *entry = (tables.weight[code], tables.transmission[code]);
        }
        let min_visibility = tables.min_visibility;
        let mut visibility = 1.0_f64;
        let mut gain = 0.0_f64;
        self.walk(|index, t_enter| {
            let code = cells.get(index).copied().unwrap_or(cell::FREE);
            let (w, t) = table[usize::from(code & 7)];
            if w != 0.0 {
                gain += visibility * w * t_enter * t_enter;
            }
            visibility *= t;
            visibility > min_visibility
        });
        gain
    }

    /// Sets the never-observed cells entered to [`cell::FREE`] until an observed occupied or
    /// a predicted apple cell (or the walk ends): the [`Grid::clear_ray`] rule.
    fn clear(self, cells: &mut [u8]) {
        self.walk(|index, _| match cells.get_mut(index) {
            Some(code) if cell::is_unknown(*code) => {
                *code = cell::FREE;
                true
            }
            Some(code) => *code == cell::FREE,
            None => false,
        });
    }
}

/// A sphere that contains every region-of-interest cell (and the predicted surface) of one
/// apple, or of one group of apple voxels, enlarged by half a cell diagonal so that a ray that
/// enters such a cell meets it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RoiBound {
    pub(crate) center: Point3<f64>,
    pub(crate) radius: f64,
}

/// The tables of the two terms of the gain: region-of-interest weights (exploration weight 0)
/// and the exploration weight alone; both with the same transmissions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GainTables {
    pub(crate) roi: Tables,
    pub(crate) exploration: Tables,
}

impl GainTables {
    pub(crate) fn new(
        unknown_transmission: f64,
        surface_weight: f64,
        roi_weight: f64,
        exploration_weight: f64,
        min_visibility: f64,
    ) -> Self {
        Self {
            roi: Tables::new(
                unknown_transmission,
                surface_weight,
                roi_weight,
                0.0,
                min_visibility,
            ),
            exploration: Tables::new(
                unknown_transmission,
                0.0,
                0.0,
                exploration_weight,
                min_visibility,
            ),
        }
    }
}

/// The rays of a camera: unit directions in the camera frame through the centres of a
/// `rays_x × rays_y` grid over the image, and the subset that carries the exploration term.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RayPattern {
    directions: Vec<Vector3<f64>>,
    /// The solid angle of each ray's cell of the image grid (sr), same order.
    solid_angles_sr: Vec<f64>,
    nx: usize,
    ny: usize,
    tan_x: f64,
    tan_y: f64,
    /// Indices of the exploration rays: every `stride`-th ray across and down, centred.
    exploration: Vec<usize>,
    /// `stride²` scaled to the exact ratio of all rays to exploration rays.
    exploration_scale: f64,
}

impl RayPattern {
    /// The pattern (see [`frustum_rays`] for the directions); `stride >= 1`.
    pub(crate) fn new(
        hfov_rad: f64,
        image_aspect: f64,
        nx: usize,
        ny: usize,
        stride: usize,
    ) -> Self {
        let directions = frustum_rays(hfov_rad, image_aspect, nx, ny);
        let tan_x = (0.5 * hfov_rad).tan();
        let tan_y = tan_x * image_aspect;
        // A cell of the grid on the image plane z = 1 spans (2 tan_x / nx) × (2 tan_y / ny);
        // seen from the centre along a ray at angle θ off the axis it subtends that area times
        // cos³θ, and cos θ is the z of the unit direction.
        let cell_area = (2.0 * tan_x / nx.max(1) as f64) * (2.0 * tan_y / ny.max(1) as f64);
        let solid_angles_sr = directions
            .iter()
            .map(|d| cell_area * d.z * d.z * d.z)
            .collect();
        let stride = stride.max(1);
        let pick = |n: usize| -> Vec<usize> { (stride / 2..n).step_by(stride).collect() };
        let (xs, ys) = (pick(nx), pick(ny));
        let exploration: Vec<usize> = ys
            .iter()
            .flat_map(|&j| xs.iter().map(move |&i| j * nx + i))
            .collect();
        let exploration_scale = if exploration.is_empty() {
            0.0
        } else {
            (nx * ny) as f64 / exploration.len() as f64
        };
        Self {
            directions,
            solid_angles_sr,
            nx,
            ny,
            tan_x,
            tan_y,
            exploration,
            exploration_scale,
        }
    }

    /// The unit ray directions in the camera frame, row-major.
    pub(crate) fn directions(&self) -> &[Vector3<f64>] {
        &self.directions
    }

    /// For every ray that meets `bound` within `far_m`, raises its entry of `ends` to where it
    /// leaves the bound (capped at `far_m`). Only the rays inside the bound's image-space box
    /// are tested (all of them when the bound reaches the camera's image plane).
    fn mark_exits(
        &self,
        position: &Point3<f64>,
        world_from_camera: &Rotation3<f64>,
        bound: &RoiBound,
        far_m: f64,
        ends: &mut [f64],
    ) {
        let c = world_from_camera.inverse_transform_vector(&(bound.center - position));
        let r = bound.radius;
        let distance = c.norm();
        if distance - r > far_m {
            return;
        }
        let (mut i0, mut i1, mut j0, mut j1) = (0, self.nx, 0, self.ny);
        let depth2 = c.z * c.z - r * r;
        if c.z > r && depth2 > 0.0 {
            // Tangents of the cone around the sphere in the xz and yz planes (ray tan-space).
            let span = |u: f64| {
                let root = (u * u + c.z * c.z - r * r).max(0.0).sqrt();
                ((u * c.z - r * root) / depth2, (u * c.z + r * root) / depth2)
            };
            let index = |t: f64, tan: f64, n: usize| ((t / tan + 1.0) * n as f64 - 1.0) / 2.0;
            let (x0, x1) = span(c.x);
            let (y0, y1) = span(c.y);
            let lo = |v: f64, n: usize| (v.floor().max(0.0) as usize).min(n);
            let hi = |v: f64, n: usize| ((v.ceil() + 1.0).max(0.0) as usize).min(n);
            i0 = lo(index(x0, self.tan_x, self.nx), self.nx);
            i1 = hi(index(x1, self.tan_x, self.nx), self.nx);
            j0 = lo(index(y0, self.tan_y, self.ny), self.ny);
            j1 = hi(index(y1, self.tan_y, self.ny), self.ny);
        } else if c.z + r <= 0.0 {
            return;
        }
        for j in j0..j1 {
            for i in i0..i1 {
                let k = j * self.nx + i;
                let (Some(d), Some(end)) = (self.directions.get(k), ends.get_mut(k)) else {
                    continue;
                };
                let along = c.dot(d);
                let off2 = distance * distance - along * along;
                if off2 > r * r {
                    continue;
                }
                let exit = along + (r * r - off2).sqrt();
                if exit > 0.0 && along - (r * r - off2).sqrt() <= far_m {
                    *end = end.max(exit.min(far_m));
                }
            }
        }
    }
}

/// Unit ray directions in the camera frame (+z forward, +x right, +y down) through the centres
/// of a `rays_x × rays_y` grid over the image: `x = tan(hfov/2)·((2i + 1)/rays_x − 1)`,
/// `y = tan(hfov/2)·aspect·((2j + 1)/rays_y − 1)`, `z = 1`, normalised; row-major in `j`, then
/// `i`.
pub(crate) fn frustum_rays(
    hfov_rad: f64,
    image_aspect: f64,
    rays_x: usize,
    rays_y: usize,
) -> Vec<Vector3<f64>> {
    let tan_x = (0.5 * hfov_rad).tan();
    let tan_y = tan_x * image_aspect;
    let mut out = Vec::with_capacity(rays_x * rays_y);
    for j in 0..rays_y {
        let y = tan_y * ((2 * j + 1) as f64 / rays_y as f64 - 1.0);
        for i in 0..rays_x {
            let x = tan_x * ((2 * i + 1) as f64 / rays_x as f64 - 1.0);
            out.push(Vector3::new(x, y, 1.0).normalize());
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a panic is the failure report
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A grid of `n³` cells of 1 cm filled by `code(x, y, z)`.
    fn grid_of(n: usize, code: impl Fn(usize, usize, usize) -> u8) -> Grid {
        let mut cells = Vec::with_capacity(n * n * n);
        for x in 0..n {
            for y in 0..n {
                for z in 0..n {
                    cells.push(code(x, y, z));
                }
            }
        }
        let m = n as i64 - 1;
        Grid {
            range: KeyRange {
                min: [0; 3],
                max: [m; 3],
            },
            dims: [n; 3],
            voxel_size_m: 0.01,
            workspace: None,
            cells,
            apple_voxels: Vec::new(),
        }
    }

    fn tables(t: f64, min_visibility: f64) -> Tables {
        Tables::new(t, 1.0, 0.5, 0.01, min_visibility)
    }

    #[test]
    fn one_ray_through_a_row_of_cells_gains_the_hand_count() {
        // Cells along +x at y = z = 0: free, unknown (workspace), ROI, surface, then ROI again.
        let row = [
            cell::FREE,
            cell::WORKSPACE_UNKNOWN,
            cell::ROI_UNKNOWN,
            cell::SURFACE,
            cell::ROI_UNKNOWN,
        ];
        let grid = grid_of(8, |x, y, z| {
            if y == 0 && z == 0 {
                row.get(x).copied().unwrap_or(cell::FREE)
            } else {
                cell::FREE
            }
        });
        let tab = tables(0.8, 0.0);
        let origin = Point3::new(0.005, 0.005, 0.005);
        let omega = 0.25;
        let gain = grid.cast_ray(&origin, &Vector3::x(), 1.0, omega, &tab);
        // Entered at 0.5, 1.5, 2.5 and 3.5 voxels: 0 (free) + 0.01·0.5² (workspace) +
        // 0.8·0.5·1.5² (ROI) + 0.8²·1·2.5² (surface), then the surface stops it; times Ω.
        let want = omega * (0.01 * 0.25 + 0.8 * 0.5 * 2.25 + 0.64 * 6.25);
        assert!((gain - want).abs() < 1e-12, "{gain} vs {want}");
        // A ray of 2.0 cells ends in the ROI cell.
        let short = grid.cast_ray(&origin, &Vector3::x(), 0.02, omega, &tab);
        let want_short = omega * (0.01 * 0.25 + 0.4 * 2.25);
        assert!((short - want_short).abs() < 1e-12, "{short}");
        // A ray that starts outside the grid and misses it gains nothing.
        let miss = grid.cast_ray(
            &Point3::new(-1.0, -1.0, -1.0),
            &Vector3::x(),
            1.0,
            omega,
            &tab,
        );
        assert_eq!(miss.to_bits(), 0.0_f64.to_bits());
    }

    #[test]
    fn culling_rays_to_the_roi_bounds_changes_no_gain() {
        // Random ROI blobs and occluders; the culled sum must equal tracing every ray in full.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let blobs: Vec<(Point3<f64>, f64)> = (0..4)
            .map(|_| {
                (
                    Point3::new(
                        rng.gen_range(0.1..0.3),
                        rng.gen_range(0.1..0.3),
                        rng.gen_range(0.1..0.3),
                    ),
                    rng.gen_range(0.02..0.05),
                )
            })
            .collect();
        let noise: Vec<usize> = (0..300).map(|_| rng.gen_range(0..40usize.pow(3))).collect();
        let grid = grid_of(40, |x, y, z| {
            let p = Point3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * 0.01;
            if noise.contains(&((x * 40 + y) * 40 + z)) {
                return cell::OCCUPIED;
            }
            for (c, r) in &blobs {
                let d = (p - c).norm();
                if d <= r - 0.01 {
                    return cell::SOLID;
                }
                if d <= *r {
                    return cell::SURFACE;
                }
                if d <= r + 0.02 {
                    return cell::ROI_UNKNOWN;
                }
            }
            if (x + y) % 3 == 0 {
                cell::WORKSPACE_UNKNOWN
            } else {
                cell::FREE
            }
        });
        let bounds: Vec<RoiBound> = blobs
            .iter()
            .map(|(c, r)| RoiBound {
                center: *c,
                radius: r + 0.02 + 0.01 * 3.0_f64.sqrt() / 2.0,
            })
            .collect();
        let tabs = GainTables::new(0.95, 1.0, 0.5, 0.0, 0.0);
        let rays = RayPattern::new(1.0, 0.75, 16, 12, 1);
        let mut nonzero = 0;
        for _ in 0..200 {
            let position = Point3::new(
                rng.gen_range(0.0..0.4),
                rng.gen_range(0.0..0.4),
                rng.gen_range(0.0..0.4),
            );
            let target = blobs[rng.gen_range(0..blobs.len())].0
                + Vector3::new(rng.gen_range(-0.1..0.1), rng.gen_range(-0.1..0.1), 0.0);
            if (target - position).norm() < 1e-3 {
                continue;
            }
            let r = crate::views::look_at(position.into(), target.into()).unwrap();
            let culled = grid.view_gain(&position, &r, &rays, 0.5, &bounds, &tabs);
            let full: f64 = rays
                .directions
                .iter()
                .zip(&rays.solid_angles_sr)
                .map(|(d, &omega)| grid.cast_ray(&position, &(r * d), 0.5, omega, &tabs.roi))
                .sum();
            assert!(
                (culled - full).abs() <= 1e-9 * full.max(1.0),
                "{culled} vs {full}"
            );
            nonzero += usize::from(full > 0.0);
        }
        assert!(nonzero > 100, "{nonzero}");
    }

    #[test]
    fn sampled_frontier_cells_are_distinct_free_cells_next_to_unknown_ones() {
        // Free for x < 10, unknown beyond: the frontier is the plane x = 9, facing -x.
        let mut grid = grid_of(
            20,
            |x, _, _| if x < 10 { cell::FREE } else { cell::UNKNOWN },
        );
        grid.workspace = Some(grid.range);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cells = grid.sample_frontier(&mut rng, 30, 100_000);
        assert_eq!(cells.len(), 30);
        for (i, c) in cells.iter().enumerate() {
            assert!((c.center.x - 0.095).abs() < 1e-12, "{:?}", c.center);
            assert!((c.outward - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
            assert!(
                cells[..i].iter().all(|o| o.center != c.center),
                "drawn twice"
            );
        }
        let mut again = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(cells, grid.sample_frontier(&mut again, 30, 100_000));
        // No workspace, or no frontier: nothing.
        let all_free = grid_of(8, |_, _, _| cell::FREE);
        assert!(all_free.sample_frontier(&mut rng, 5, 1000).is_empty());
    }

    #[test]
    fn exploration_subset_is_centred_and_scaled() {
        let rays = RayPattern::new(1.0, 0.75, 32, 24, 4);
        assert_eq!(rays.directions.len(), 768);
        assert_eq!(rays.exploration.len(), 8 * 6);
        assert_eq!(rays.exploration[0], 2 * 32 + 2);
        assert!((rays.exploration_scale - 16.0).abs() < 1e-12);
        let all = RayPattern::new(1.0, 0.75, 3, 2, 1);
        assert_eq!(all.exploration, vec![0, 1, 2, 3, 4, 5]);
        assert!((all.exploration_scale - 1.0).abs() < 1e-12);
    }

    #[test]
    fn ray_solid_angles_add_up_to_the_frustum() {
        // The solid angle of a rectangular pyramid with half-angle tangents a, b is
        // 4·atan(a·b / sqrt(1 + a² + b²)); the per-ray cells must sum to it (midpoint rule).
        let (hfov, aspect) = (1.2_f64, 0.75);
        let rays = RayPattern::new(hfov, aspect, 64, 48, 1);
        let (a, b) = ((0.5 * hfov).tan(), (0.5 * hfov).tan() * aspect);
        let exact = 4.0 * (a * b / (1.0 + a * a + b * b).sqrt()).atan();
        let sum: f64 = rays.solid_angles_sr.iter().sum();
        assert!((sum - exact).abs() < 1e-3 * exact, "{sum} vs {exact}");
    }

    #[test]
    fn a_surface_gains_its_cell_count_from_near_and_far() {
        // A wall of unseen surface cells facing the camera: the gain counts the cells the image
        // covers, not the rays that hit it, so a camera twice as far (four times the cells in
        // view) gains about four times as much, and the gain is close to the covered count.
        let n = 120;
        let wall_x = 110;
        let grid = grid_of(n, |x, _, _| {
            if x == wall_x {
                cell::SURFACE
            } else {
                cell::FREE
            }
        });
        let tabs = GainTables::new(0.98, 1.0, 0.5, 0.0, 0.0);
        let rays = RayPattern::new(0.6, 0.75, 32, 24, 1);
        let gain_at = |distance_vox: f64| -> f64 {
            let position = Point3::new((wall_x as f64 - distance_vox) * 0.01, 0.6, 0.6);
            let r = crate::views::look_at(position.into(), [1.2, 0.6, 0.6]).unwrap();
            rays.directions
                .iter()
                .zip(&rays.solid_angles_sr)
                .map(|(d, &omega)| grid.cast_ray(&position, &(r * d), 2.0, omega, &tabs.roi))
                .sum()
        };
        let (near, far) = (gain_at(25.0), gain_at(50.0));
        let covered = |d: f64| (2.0 * d * 0.3_f64.tan()) * (2.0 * d * 0.3_f64.tan() * 0.75);
        assert!((far / near - 4.0).abs() < 0.4, "{near} {far}");
        assert!(
            (far / covered(50.0) - 1.0).abs() < 0.15,
            "{far} vs {}",
            covered(50.0)
        );
    }

    #[test]
    fn frustum_rays_are_unit_and_symmetric() {
        let rays = frustum_rays(1.0, 0.75, 4, 3);
        assert_eq!(rays.len(), 12);
        for r in &rays {
            assert!((r.norm() - 1.0).abs() < 1e-12 && r.z > 0.0);
        }
        assert!((rays[0].x + rays[3].x).abs() < 1e-12);
        assert!((rays[0].y + rays[8].y).abs() < 1e-12);
        let one = frustum_rays(1.0, 0.75, 1, 1);
        assert!((one[0] - Vector3::z()).norm() < 1e-15);
    }
}
