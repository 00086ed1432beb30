//! A grid of values stored per block of [`BLOCK`]³ voxels: the blocks near the surface (the
//! active blocks of [`ActiveBlocks`], or any chosen set) hold one value per voxel, every other
//! block one value for all of its voxels. What the preprocessing computes lives here, so its
//! memory grows with the surface, not with the grid: away from the surface the field is
//! constant per block (`±cap` with the mask's sign, whose blocks are uniform there).
//!
//! Units: voxel indices (x fastest); block `b` covers voxels `BLOCK·b .. BLOCK·(b+1)`, the last
//! blocks along each axis possibly partial (their entries beyond the grid are unused).

use super::blocks::{voxel_in_block, ActiveBlocks, BLOCK};
use rayon::prelude::*;

/// Entries of one stored block.
pub const BLOCK_VOXELS: usize = BLOCK * BLOCK * BLOCK;

/// No slot: the block is not stored.
pub const NO_SLOT: u32 = u32::MAX;

/// Values on a grid, per voxel in the stored blocks and per block elsewhere.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockGrid<T> {
    dims: [usize; 3],
    block_dims: [usize; 3],
    /// Per block: its slot in `entries`, or [`NO_SLOT`].
    slot: Vec<u32>,
    /// Per block: the value of all its voxels where it is not stored.
    constant: Vec<T>,
    /// [`BLOCK_VOXELS`] entries per slot, x fastest.
    entries: Vec<T>,
}

impl<T: Copy + Send + Sync> BlockGrid<T> {
    /// The active blocks of `blocks` stored with every entry `init`; the others hold
    /// `constant(block coordinates)`.
    pub fn new(
        blocks: &ActiveBlocks,
        init: T,
        constant: impl Fn([usize; 3]) -> T + Sync,
    ) -> BlockGrid<T> {
        let bd = blocks.block_dims;
        let mut slot = vec![NO_SLOT; blocks.active.len()];
        let mut n = 0u32;
        for (s, &a) in slot.iter_mut().zip(&blocks.active) {
            if a {
                *s = n;
                n += 1;
            }
        }
        let constant = (0..slot.len())
            .into_par_iter()
            .map(|b| constant(block_coords(b, bd)))
            .collect();
        BlockGrid {
            dims: blocks.dims,
            block_dims: bd,
            slot,
            constant,
            entries: vec![init; n as usize * BLOCK_VOXELS],
        }
    }

    /// Every block stored, from dense values (x fastest).
    ///
    /// # Panics
    /// When `values` does not have one entry per voxel of `dims`.
    pub fn from_dense(dims: [usize; 3], values: &[T]) -> BlockGrid<T> {
        assert_eq!(
            values.len(),
            dims[0] * dims[1] * dims[2],
            "one value per voxel"
        );
        let Some(&first) = values.first() else {
            return BlockGrid {
                dims,
                block_dims: [0; 3],
                slot: Vec::new(),
                constant: Vec::new(),
                entries: Vec::new(),
            };
        };
        let blocks = ActiveBlocks::all_of(dims);
        let mut grid = BlockGrid::new(&blocks, first, |_| first);
        grid.fill_stored(|i, j, k| values[i + dims[0] * (j + dims[1] * k)]);
        grid
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// `f(origin, entries)` for every stored block (its voxel origin and its
    /// [`BLOCK_VOXELS`] entries, x fastest), blocks in parallel.
    pub fn for_each_block_mut(&mut self, f: impl Fn([usize; 3], &mut [T]) + Sync) {
        let origins = self.stored_origins();
        self.entries
            .par_chunks_mut(BLOCK_VOXELS)
            .zip(origins)
            .for_each(|(block, o)| f(o, block));
    }

    /// Set every stored entry (inside the grid) to `value(i, j, k)`, blocks in parallel.
    pub fn fill_stored(&mut self, value: impl Fn(usize, usize, usize) -> T + Sync) {
        self.map_stored(|_, i, j, k| value(i, j, k));
    }

    /// Replace every stored entry `v` (inside the grid) by `f(v, i, j, k)`, blocks in parallel.
    pub fn map_stored(&mut self, f: impl Fn(T, usize, usize, usize) -> T + Sync) {
        let dims = self.dims;
        self.for_each_block_mut(|o, block| {
            for (l, e) in block.iter_mut().enumerate() {
                let [i, j, k] = voxel_in_block(o, l);
                if i < dims[0] && j < dims[1] && k < dims[2] {
                    *e = f(*e, i, j, k);
                }
            }
        });
    }

    /// Replace every value `v` by `f(v, i, j, k)` at the stored voxels and `f(v, block
    /// origin)` for the constant of each other block.
    pub fn map_in_place(&mut self, f: impl Fn(T, usize, usize, usize) -> T + Sync) {
        self.map_stored(&f);
        let bd = self.block_dims;
        let slot = &self.slot;
        self.constant
            .par_iter_mut()
            .enumerate()
            .filter(|(b, _)| slot[*b] == NO_SLOT)
            .for_each(|(b, c)| {
                let o = block_coords(b, bd).map(|x| x * BLOCK);
                *c = f(*c, o[0], o[1], o[2]);
            });
    }

    /// Combine with a grid of the same layout, value by value: `self = f(self, other)`.
    ///
    /// # Panics
    /// When the two grids do not store the same blocks.
    pub fn zip_in_place<U: Copy + Send + Sync>(
        &mut self,
        other: &BlockGrid<U>,
        f: impl Fn(T, U) -> T + Sync,
    ) {
        assert!(
            self.dims == other.dims && self.slot == other.slot,
            "grids of different layouts"
        );
        self.entries
            .par_iter_mut()
            .zip(&other.entries)
            .for_each(|(a, &b)| *a = f(*a, b));
        self.constant
            .par_iter_mut()
            .zip(&other.constant)
            .for_each(|(a, &b)| *a = f(*a, b));
    }

    /// The voxel origins of the stored blocks, in slot order.
    fn stored_origins(&self) -> Vec<[usize; 3]> {
        let mut out = vec![[0; 3]; self.entries.len() / BLOCK_VOXELS];
        for (b, &s) in self.slot.iter().enumerate() {
            if s != NO_SLOT {
                out[s as usize] = block_coords(b, self.block_dims).map(|x| x * BLOCK);
            }
        }
        out
    }

    /// Where the entry of voxel (i, j, k) is stored, if its block is.
    #[inline]
    fn entry_at(&self, i: usize, j: usize, k: usize) -> Result<usize, usize> {
        let bd = self.block_dims;
        let b = i / BLOCK + bd[0] * (j / BLOCK + bd[1] * (k / BLOCK));
        match self.slot[b] {
            NO_SLOT => Err(b),
            s => Ok(s as usize * BLOCK_VOXELS
                + i % BLOCK
                + BLOCK * (j % BLOCK + BLOCK * (k % BLOCK))),
        }
    }

    /// The value at voxel (i, j, k).
    #[inline]
    pub fn at(&self, i: usize, j: usize, k: usize) -> T {
        match self.entry_at(i, j, k) {
            Ok(e) => self.entries[e],
            Err(b) => self.constant[b],
        }
    }

    /// The value at voxel index `v`.
    #[inline]
    pub fn get(&self, v: usize) -> T {
        let [i, j, k] = self.coords(v);
        self.at(i, j, k)
    }

    /// The coordinates of voxel index `v` (two divisions).
    #[inline]
    fn coords(&self, v: usize) -> [usize; 3] {
        let [nx, ny, _] = self.dims;
        let k = v / (nx * ny);
        let r = v - k * nx * ny;
        let j = r / nx;
        [r - j * nx, j, k]
    }

    /// Is voxel (i, j, k) stored (a value of its own)?
    #[inline]
    pub fn is_stored(&self, i: usize, j: usize, k: usize) -> bool {
        self.entry_at(i, j, k).is_ok()
    }

    /// Does any block overlapping the voxel box `lo ..= hi` (clamped to the grid) hold values
    /// of its own?
    pub fn stores_any(&self, lo: [usize; 3], hi: [usize; 3]) -> bool {
        let bd = self.block_dims;
        let range = |a: usize| lo[a] / BLOCK..=(hi[a] / BLOCK).min(bd[a].saturating_sub(1));
        range(2).any(|z| {
            range(1).any(|y| range(0).any(|x| self.slot[x + bd[0] * (y + bd[1] * z)] != NO_SLOT))
        })
    }

    /// Set the value of voxel (i, j, k), giving its block values of its own (all its old
    /// constant) first when it has none.
    pub fn set_at(&mut self, i: usize, j: usize, k: usize, value: T) {
        let e = match self.entry_at(i, j, k) {
            Ok(e) => e,
            Err(b) => {
                let slot = self.entries.len() / BLOCK_VOXELS;
                self.slot[b] = u32::try_from(slot).expect("fewer than 2³² blocks");
                self.entries
                    .extend(std::iter::repeat_n(self.constant[b], BLOCK_VOXELS));
                slot * BLOCK_VOXELS + i % BLOCK + BLOCK * (j % BLOCK + BLOCK * (k % BLOCK))
            }
        };
        self.entries[e] = value;
    }

    /// Set the value of voxel index `v`.
    ///
    /// # Panics
    /// When `v`'s block is not stored.
    #[inline]
    pub fn set(&mut self, v: usize, value: T) {
        let [i, j, k] = self.coords(v);
        match self.entry_at(i, j, k) {
            Ok(e) => self.entries[e] = value,
            Err(_) => panic!("a voxel outside the stored blocks"),
        }
    }

    /// Row (j, k) for x in `range`, into `out` (its length).
    pub fn read_row(&self, j: usize, k: usize, range: std::ops::Range<usize>, out: &mut [T]) {
        let mut i = range.start;
        while i < range.end {
            let stop = ((i / BLOCK + 1) * BLOCK).min(range.end);
            let o = &mut out[i - range.start..stop - range.start];
            match self.entry_at(i, j, k) {
                Ok(e) => o.copy_from_slice(&self.entries[e..e + (stop - i)]),
                Err(b) => o.fill(self.constant[b]),
            }
            i = stop;
        }
    }

    /// Write `row` (x in `range`) into row (j, k); every voxel of the range must be stored.
    ///
    /// # Panics
    /// When a voxel of the range is not stored.
    pub fn write_row(&mut self, j: usize, k: usize, range: std::ops::Range<usize>, row: &[T]) {
        let mut i = range.start;
        while i < range.end {
            let stop = ((i / BLOCK + 1) * BLOCK).min(range.end);
            match self.entry_at(i, j, k) {
                Ok(e) => self.entries[e..e + (stop - i)]
                    .copy_from_slice(&row[i - range.start..stop - range.start]),
                Err(_) => panic!("a row run outside the stored blocks"),
            }
            i = stop;
        }
    }

    /// Every value, x fastest (tests and small grids).
    pub fn to_dense(&self) -> Vec<T> {
        let [nx, ny, nz] = self.dims;
        let mut out = Vec::with_capacity(nx * ny * nz);
        let mut row = Vec::with_capacity(nx);
        for k in 0..nz {
            for j in 0..ny {
                if let Some(&c) = self.constant.first() {
                    row.resize(nx, c);
                }
                self.read_row(j, k, 0..nx, &mut row);
                out.extend_from_slice(&row);
            }
        }
        out
    }

    /// Blocks along each axis.
    pub fn block_dims(&self) -> [usize; 3] {
        self.block_dims
    }

    /// The grid's parts as a store keeps them: per block (x fastest) its slot ([`NO_SLOT`]:
    /// not stored) and its constant, and [`BLOCK_VOXELS`] entries per slot.
    pub fn parts(&self) -> (&[u32], &[T], &[T]) {
        (&self.slot, &self.constant, &self.entries)
    }

    /// A grid from its [`parts`](Self::parts), checked: one slot and one constant per block,
    /// every slot below the number of stored blocks and used once.
    pub fn from_parts(
        dims: [usize; 3],
        slot: Vec<u32>,
        constant: Vec<T>,
        entries: Vec<T>,
    ) -> Result<BlockGrid<T>, String> {
        let block_dims = dims.map(|d| d.div_ceil(BLOCK));
        let blocks = block_dims.iter().product::<usize>();
        if slot.len() != blocks || constant.len() != blocks {
            return Err(format!(
                "{} slots and {} constants for {blocks} blocks",
                slot.len(),
                constant.len()
            ));
        }
        if !entries.len().is_multiple_of(BLOCK_VOXELS) {
            return Err(format!(
                "{} entries: not a whole number of blocks",
                entries.len()
            ));
        }
        let n = entries.len() / BLOCK_VOXELS;
        let mut seen = vec![false; n];
        for &s in slot.iter().filter(|&&s| s != NO_SLOT) {
            match seen.get_mut(s as usize) {
                Some(used) if !*used => *used = true,
                Some(_) => return Err(format!("slot {s} is used by two blocks")),
                None => return Err(format!("slot {s} beyond the {n} stored blocks")),
            }
        }
        if let Some(unused) = seen.iter().position(|&u| !u) {
            return Err(format!("stored block {unused} belongs to no block"));
        }
        Ok(BlockGrid {
            dims,
            block_dims,
            slot,
            constant,
            entries,
        })
    }

    /// Stored blocks.
    pub fn stored_blocks(&self) -> usize {
        self.entries.len() / BLOCK_VOXELS
    }

    /// Bytes held (entries, per-block constants and slots).
    pub fn bytes(&self) -> usize {
        std::mem::size_of::<T>() * (self.entries.len() + self.constant.len()) + 4 * self.slot.len()
    }
}

impl<T: Copy + Send + Sync> std::ops::Index<usize> for BlockGrid<T> {
    type Output = T;

    /// The value at voxel index `v`.
    #[inline]
    fn index(&self, v: usize) -> &T {
        let [i, j, k] = self.coords(v);
        match self.entry_at(i, j, k) {
            Ok(e) => &self.entries[e],
            Err(b) => &self.constant[b],
        }
    }
}

/// Block coordinates of block index `b`.
#[inline]
fn block_coords(b: usize, bd: [usize; 3]) -> [usize; 3] {
    [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Mask;
    use glam::DMat4;

    #[test]
    fn stored_and_constant_blocks_read_back() {
        let m = Mask::from_fn([40, 21, 19], DMat4::IDENTITY, |i, j, k| {
            (i as f64 - 9.0).hypot(j as f64 - 9.0).hypot(k as f64 - 8.0) < 4.0
        });
        let blocks = ActiveBlocks::new(&m, 2);
        assert!(blocks.count() < blocks.active.len());
        let mut g = BlockGrid::new(&blocks, 0.0f32, |b| -(b[0] as f32));
        let value = |i: usize, j: usize, k: usize| (i + 100 * j + 10_000 * k) as f32;
        g.fill_stored(value);
        let [nx, ny, nz] = m.dims;
        let dense = g.to_dense();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let v = i + nx * (j + ny * k);
                    let want = if blocks.contains(i, j, k) {
                        value(i, j, k)
                    } else {
                        -((i / BLOCK) as f32)
                    };
                    assert_eq!(g.at(i, j, k), want);
                    assert_eq!(g[v], want);
                    assert_eq!(dense[v], want);
                }
            }
        }
        // Rows read and written across blocks.
        let mut row = vec![0.0; 13];
        g.read_row(3, 4, 2..15, &mut row);
        assert_eq!(row[0], value(2, 3, 4));
        let new: Vec<f32> = (0..13).map(|x| x as f32).collect();
        g.write_row(3, 4, 2..15, &new);
        assert_eq!(g.at(14, 3, 4), 12.0);
        assert_eq!(g.at(15, 3, 4), value(15, 3, 4));
        // The dense round trip.
        assert_eq!(BlockGrid::from_dense(m.dims, &dense).to_dense(), dense);
    }
}
