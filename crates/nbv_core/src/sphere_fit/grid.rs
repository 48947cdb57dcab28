//! A dense uniform grid over the points for neighbourhood queries.
//!
//! Points are sorted by cell (counting sort on a flat `x`-fastest cell index), so a run of cells
//! along `x` is one contiguous range of the sorted arrays: a box query visits one range per
//! `(y, z)` row. The cell edge is at least the requested size and grows when the bounding box
//! would need more than [`MAX_CELLS_PER_POINT`] cells per point, so memory stays `O(N)` even for
//! a cloud with far outliers (queries then just look at more points; results do not change).

use nalgebra::Point3;

/// Cap on the dense grid's size relative to the number of points (plus a fixed allowance).
const MAX_CELLS_PER_POINT: usize = 8;
const MIN_CELL_ALLOWANCE: usize = 1 << 16;

/// Points sorted by grid cell, with the cell ranges.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    /// Points in sorted order.
    pub(crate) points: Vec<Point3<f64>>,
    /// `order[k]` is the input index of `points[k]`.
    pub(crate) order: Vec<usize>,
    origin: Point3<f64>,
    cell_m: f64,
    dims: [usize; 3],
    /// `cell_start[c]..cell_start[c + 1]` is cell `c`'s range in the sorted arrays.
    cell_start: Vec<usize>,
}

impl Grid {
    /// Builds the grid; `points` must be finite (checked by the caller).
    pub(crate) fn new(points: &[Point3<f64>], min_cell_m: f64) -> Self {
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if points.is_empty() {
            lo = Point3::origin();
            hi = Point3::origin();
        }
        let max_cells = points.len().saturating_mul(MAX_CELLS_PER_POINT) + MIN_CELL_ALLOWANCE;
        let mut cell_m = min_cell_m;
        let dims = loop {
            let dims = [0, 1, 2].map(|k| (((hi[k] - lo[k]) / cell_m).floor() as usize) + 1);
            let total = dims[0]
                .checked_mul(dims[1])
                .and_then(|d| d.checked_mul(dims[2]));
            match total {
                Some(total) if total <= max_cells => break dims,
                _ => cell_m *= 2.0,
            }
        };
        let n_cells = dims[0] * dims[1] * dims[2];
        let mut grid = Self {
            points: Vec::new(),
            order: Vec::new(),
            origin: lo,
            cell_m,
            dims,
            cell_start: Vec::new(),
        };
        let cells: Vec<usize> = points.iter().map(|p| grid.flat(grid.cell_of(p))).collect();
        let mut counts = vec![0usize; n_cells + 1];
        for &c in &cells {
            counts[c + 1] += 1;
        }
        for c in 0..n_cells {
            counts[c + 1] += counts[c];
        }
        let mut next = counts.clone();
        let mut order = vec![0usize; points.len()];
        for (i, &c) in cells.iter().enumerate() {
            order[next[c]] = i;
            next[c] += 1;
        }
        grid.points = order.iter().map(|&i| points[i]).collect();
        grid.order = order;
        grid.cell_start = counts;
        grid
    }

    /// The cell holding `p`, clamped into the grid.
    fn cell_of(&self, p: &Point3<f64>) -> [usize; 3] {
        [0, 1, 2].map(|k| {
            let t = ((p[k] - self.origin[k]) / self.cell_m).floor();
            if t.is_nan() || t < 0.0 {
                0
            } else {
                (t as usize).min(self.dims[k] - 1)
            }
        })
    }

    fn flat(&self, cell: [usize; 3]) -> usize {
        (cell[2] * self.dims[1] + cell[1]) * self.dims[0] + cell[0]
    }

    /// Calls `f(range)` for each sorted-array range of the cells overlapping the axis-aligned box
    /// `center ± half_width` (one range per `(y, z)` row of cells, empty ranges skipped).
    pub(crate) fn for_each_range(
        &self,
        center: &Point3<f64>,
        half_width: f64,
        mut f: impl FnMut(std::ops::Range<usize>),
    ) {
        let lo = self.cell_of(&(center - nalgebra::Vector3::repeat(half_width)));
        let hi = self.cell_of(&(center + nalgebra::Vector3::repeat(half_width)));
        // A box entirely outside the grid on some axis holds no points.
        for k in 0..3 {
            let below = center[k] + half_width < self.origin[k];
            let above = center[k] - half_width > self.origin[k] + self.cell_m * self.dims[k] as f64;
            if below || above || center[k].is_nan() {
                return;
            }
        }
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                let start = self.cell_start[self.flat([lo[0], y, z])];
                let end = self.cell_start[self.flat([hi[0], y, z]) + 1];
                if end > start {
                    f(start..end);
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn box_query_returns_every_point_in_the_box() {
        let points: Vec<Point3<f64>> = (0..500)
            .map(|i| {
                let t = f64::from(i);
                Point3::new(
                    (t * 0.37).sin(),
                    (t * 0.91).cos() * 0.5,
                    (t * 0.13).sin() * 0.2,
                )
            })
            .collect();
        let grid = Grid::new(&points, 0.1);
        let center = Point3::new(0.2, -0.1, 0.05);
        let mut found = Vec::new();
        grid.for_each_range(&center, 0.15, |r| found.extend(r));
        let mut found: Vec<usize> = found.into_iter().map(|k| grid.order[k]).collect();
        found.sort_unstable();
        for (i, p) in points.iter().enumerate() {
            let inside = (0..3).all(|k| (p[k] - center[k]).abs() <= 0.15);
            if inside {
                assert!(found.binary_search(&i).is_ok(), "point {i} missed");
            }
        }
    }

    #[test]
    fn far_outliers_coarsen_the_grid_instead_of_exhausting_memory() {
        let mut points = vec![Point3::new(0.0, 0.0, 0.0); 10];
        points.push(Point3::new(1e12, -1e12, 1e12));
        let grid = Grid::new(&points, 0.01);
        assert!(grid.cell_start.len() <= 10 * MAX_CELLS_PER_POINT + MIN_CELL_ALLOWANCE + 12);
        let mut n = 0;
        grid.for_each_range(&Point3::origin(), 0.01, |r| n += r.len());
        assert!(n >= 10);
    }
}
