//! Per-voxel values of the active blocks only (`BLOCK`³ entries for each block that can hold
//! region voxels) instead of a grid of their own, so their memory grows with the surface: the
//! smooth field's region index (voxel index → region index, `NONE` outside the stored blocks)
//! and the levels the band is grown with. Reading outside the stored blocks gives the map's
//! `missing` value.

use super::band::NONE;
use crate::field::blocks::{ActiveBlocks, BLOCK};
use rayon::prelude::*;

const B3: usize = BLOCK * BLOCK * BLOCK;

/// A value per voxel of the active blocks, `missing` elsewhere.
pub(super) struct BlockMap<T> {
    dims: [usize; 3],
    block_dims: [usize; 3],
    /// Per block: its slot in `entries`, or `NONE`.
    slot: Vec<u32>,
    /// `BLOCK³` entries per slot, x fastest.
    entries: Vec<T>,
    missing: T,
}

/// Voxel index → region index of the band (`NONE` outside the region).
pub(super) type RegionIndex = BlockMap<u32>;

impl<T: Copy + Send + Sync> BlockMap<T> {
    /// Every entry `missing`, with room in the active blocks of `blocks`.
    pub(super) fn new(blocks: &ActiveBlocks, missing: T) -> BlockMap<T> {
        let mut slot = vec![NONE; blocks.active.len()];
        let mut n = 0u32;
        for (s, &a) in slot.iter_mut().zip(&blocks.active) {
            if a {
                *s = n;
                n += 1;
            }
        }
        let mut entries = Vec::new();
        entries.par_extend(rayon::iter::repeat_n(missing, n as usize * B3));
        BlockMap {
            dims: blocks.dims,
            block_dims: blocks.block_dims,
            slot,
            entries,
            missing,
        }
    }

    /// Where voxel `v`'s entry is stored, if its block is.
    #[inline]
    pub(super) fn entry(&self, v: usize) -> Option<usize> {
        let [nx, ny, _] = self.dims;
        self.entry_at(v % nx, (v / nx) % ny, v / (nx * ny))
    }

    #[inline]
    fn entry_at(&self, i: usize, j: usize, k: usize) -> Option<usize> {
        let bd = self.block_dims;
        let b = i / BLOCK + bd[0] * (j / BLOCK + bd[1] * (k / BLOCK));
        match self.slot[b] {
            NONE => None,
            s => {
                let local = i % BLOCK + BLOCK * (j % BLOCK + BLOCK * (k % BLOCK));
                Some(s as usize * BLOCK * BLOCK * BLOCK + local)
            }
        }
    }

    /// The entry of the voxel at (i, j, k) (`missing` outside the stored blocks): indexing
    /// without the divisions a voxel index needs.
    #[inline]
    pub(super) fn at(&self, i: usize, j: usize, k: usize) -> T {
        match self.entry_at(i, j, k) {
            Some(e) => self.entries[e],
            None => self.missing,
        }
    }

    /// The block coordinates of the stored blocks, in slot order.
    pub(super) fn stored_blocks(&self) -> Vec<[usize; 3]> {
        let [bx, by, _] = self.block_dims;
        let mut out = vec![[0; 3]; self.entries.len() / (BLOCK * BLOCK * BLOCK)];
        for (b, &s) in self.slot.iter().enumerate() {
            if s != NONE {
                out[s as usize] = [b % bx, (b / bx) % by, b / (bx * by)];
            }
        }
        out
    }

    /// The slot of the block at block coordinates `b`, if it is stored.
    pub(super) fn slot_at(&self, b: [usize; 3]) -> Option<usize> {
        let bd = self.block_dims;
        if b[0] >= bd[0] || b[1] >= bd[1] || b[2] >= bd[2] {
            return None;
        }
        match self.slot[b[0] + bd[0] * (b[1] + bd[1] * b[2])] {
            NONE => None,
            s => Some(s as usize),
        }
    }

    /// The stored blocks among block `b` and its 26 neighbours: (offset + 1 along each axis,
    /// slot).
    pub(super) fn blocks_around(&self, b: [usize; 3]) -> Vec<([usize; 3], usize)> {
        let mut out = Vec::with_capacity(27);
        for dz in 0..3 {
            for dy in 0..3 {
                for dx in 0..3 {
                    let nb = [b[0] + dx, b[1] + dy, b[2] + dz];
                    if nb.contains(&0) {
                        continue;
                    }
                    if let Some(slot) = self.slot_at([nb[0] - 1, nb[1] - 1, nb[2] - 1]) {
                        out.push(([dx, dy, dz], slot));
                    }
                }
            }
        }
        out
    }

    /// The `BLOCK³` entries (x fastest) of the block in `slot`.
    pub(super) fn block_entries(&self, slot: usize) -> &[T] {
        &self.entries[slot * B3..(slot + 1) * B3]
    }

    /// Set the entry of each of `voxels` (voxel indices, ascending) to `value(its position in
    /// voxels)`, in parallel over the z-rows of blocks: slots are given in block order, z
    /// slowest, so each row's blocks own one contiguous range of the entries.
    ///
    /// # Panics
    /// When a voxel's block is not stored: the band is built inside the active blocks.
    pub(super) fn set_sorted(&mut self, voxels: &[u32], value: impl Fn(usize) -> T + Sync) {
        let [nx, ny, _] = self.dims;
        let bd = self.block_dims;
        let per_row = bd[0] * bd[1];
        let row_voxels = BLOCK * nx * ny;
        // The first slot of each z-row of blocks, and where its voxels start in `voxels`.
        let mut first_slot = Vec::with_capacity(bd[2] + 1);
        let mut stored = 0;
        for row in self.slot.chunks(per_row) {
            first_slot.push(stored);
            stored += row.iter().filter(|&&s| s != NONE).count();
        }
        first_slot.push(stored);
        let mut parts = Vec::with_capacity(bd[2]);
        let mut rest: &mut [T] = &mut self.entries;
        for r in 0..bd[2] {
            let (head, tail) = rest.split_at_mut((first_slot[r + 1] - first_slot[r]) * B3);
            let from = voxels.partition_point(|&v| (v as usize) < r * row_voxels);
            let to = voxels.partition_point(|&v| (v as usize) < (r + 1) * row_voxels);
            parts.push((r, head, from..to));
            rest = tail;
        }
        let slot = &self.slot;
        parts.into_par_iter().for_each(|(r, entries, range)| {
            for p in range {
                let v = voxels[p] as usize;
                let (i, j, k) = (v % nx, (v / nx) % ny, v / (nx * ny));
                let b = i / BLOCK + bd[0] * (j / BLOCK + bd[1] * (k / BLOCK));
                let s = slot[b];
                assert!(s != NONE, "region voxel outside the active blocks");
                let local = i % BLOCK + BLOCK * (j % BLOCK + BLOCK * (k % BLOCK));
                entries[(s as usize - first_slot[r]) * B3 + local] = value(p);
            }
        });
    }
}

impl<T: Copy + Send + Sync> std::ops::Index<usize> for BlockMap<T> {
    type Output = T;

    #[inline]
    fn index(&self, v: usize) -> &T {
        match self.entry(v) {
            Some(e) => &self.entries[e],
            None => &self.missing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Mask;
    use glam::DMat4;

    #[test]
    fn entries_round_trip_and_missing_blocks_read_none() {
        let m = Mask::from_fn([30, 21, 17], DMat4::IDENTITY, |i, j, k| {
            (i as f64 - 9.0).hypot(j as f64 - 9.0).hypot(k as f64 - 8.0) < 4.0
        });
        let blocks = ActiveBlocks::new(&m, 2);
        let mut idx = RegionIndex::new(&blocks, NONE);
        let [nx, ny, _] = m.dims;
        let mut set = Vec::new();
        for k in 4..13 {
            for j in 5..14 {
                for i in 5..14 {
                    set.push(i + nx * (j + ny * k));
                }
            }
        }
        let voxels: Vec<u32> = set.iter().map(|&v| v as u32).collect();
        idx.set_sorted(&voxels, |p| p as u32);
        for (u, &v) in set.iter().enumerate() {
            assert_eq!(idx[v], u as u32);
            // The same entry through the block's slot (what the propagation reads).
            let (i, j, k) = (v % nx, (v / nx) % ny, v / (nx * ny));
            let slot = idx
                .slot_at([i / BLOCK, j / BLOCK, k / BLOCK])
                .expect("stored");
            let local = i % BLOCK + BLOCK * (j % BLOCK + BLOCK * (k % BLOCK));
            assert_eq!(idx.block_entries(slot)[local], u as u32);
        }
        // Unset voxels of a stored block, and voxels of blocks that are not stored.
        assert_eq!(idx[0], NONE);
        assert!(!blocks.contains(29, 20, 16));
        assert_eq!(idx[29 + nx * (20 + ny * 16)], NONE);
    }
}
