//! Dense bitsets over a scan's key bounding box, used to de-duplicate the voxels of many rays.

use super::{ray, VoxelKey};

/// Bounding boxes with at most this many cells are de-duplicated with a dense bitset.
pub(super) const DENSE_MAX_CELLS: u64 = 1 << 27;

/// Inclusive key bounding box.
#[derive(Debug, Clone, Copy)]
pub(super) struct KeyBox {
    pub(super) min: VoxelKey,
    pub(super) dims: [u64; 3],
}

impl KeyBox {
    pub(super) fn cells(&self) -> Option<u64> {
        self.dims[0]
            .checked_mul(self.dims[1])
            .and_then(|v| v.checked_mul(self.dims[2]))
    }

    pub(super) fn index(&self, key: VoxelKey) -> usize {
        let x = (i64::from(key[0]) - i64::from(self.min[0])) as u64;
        let y = (i64::from(key[1]) - i64::from(self.min[1])) as u64;
        let z = (i64::from(key[2]) - i64::from(self.min[2])) as u64;
        ((x * self.dims[1] + y) * self.dims[2] + z) as usize
    }

    pub(super) fn key(&self, index: u64) -> VoxelKey {
        let z = index % self.dims[2];
        let rest = index / self.dims[2];
        let y = rest % self.dims[1];
        let x = rest / self.dims[1];
        [
            (i64::from(self.min[0]) + x as i64) as i32,
            (i64::from(self.min[1]) + y as i64) as i32,
            (i64::from(self.min[2]) + z as i64) as i32,
        ]
    }
}

pub(super) fn set_bit(bits: &mut [u64], kbox: &KeyBox, key: VoxelKey) {
    let i = kbox.index(key);
    if let Some(w) = bits.get_mut(i >> 6) {
        *w |= 1 << (i & 63);
    }
}

/// Marks the voxels of a slab walk in a dense bitset over a [`KeyBox`], tracking the linear index
/// incrementally (one add per step instead of a key-to-index computation per voxel).
pub(super) struct BitCursor<'a> {
    pub(super) index: i64,
    pub(super) strides: [i64; 3],
    pub(super) bits: &'a mut [u64],
}

impl ray::Cursor for BitCursor<'_> {
    #[inline]
    fn visit(&mut self) {
        let i = self.index as usize;
        if let Some(w) = self.bits.get_mut(i >> 6) {
            *w |= 1 << (i & 63);
        }
    }

    #[inline]
    fn step(&mut self, axis: usize, dir: i32) {
        self.index += i64::from(dir) * self.strides.get(axis).copied().unwrap_or(0);
    }
}

/// Indices of the set bits of a word, lowest first.
pub(super) struct BitIter(pub(super) u64);

impl Iterator for BitIter {
    type Item = u64;
    fn next(&mut self) -> Option<u64> {
        if self.0 == 0 {
            None
        } else {
            let b = u64::from(self.0.trailing_zeros());
            self.0 &= self.0 - 1;
            Some(b)
        }
    }
}
