//! Active blocks: where the preprocessing works. The padded grid is cut into blocks of
//! [`BLOCK`]³ voxels; a block is *mixed* when its voxels and their 26-neighbours are not all on
//! one side of the surface (every distance seed, a voxel with an opposite 26-neighbour, lies in
//! a mixed block), and *active* when it lies within `reach` voxels (chessboard, per axis) of a
//! mixed block. The distance, the neighbour count and the smooth field's band are computed on
//! the active blocks only, so their cost grows with the surface, not with the grid; every other
//! voxel is known to be at least `reach` voxels from any seed and keeps the mask's sign.
//!
//! Units: voxel indices of the padded grid; block `b` covers voxels `BLOCK·b .. BLOCK·(b+1)`.

use crate::volume::Mask;
use rayon::prelude::*;

/// Voxels along each edge of a block.
pub const BLOCK: usize = 8;

/// The voxel coordinates of entry `l` (x fastest) of the block whose first voxel is `origin`.
#[inline(always)]
pub fn voxel_in_block(origin: [usize; 3], l: usize) -> [usize; 3] {
    [
        origin[0] + l % BLOCK,
        origin[1] + (l / BLOCK) % BLOCK,
        origin[2] + l / (BLOCK * BLOCK),
    ]
}

/// The active blocks of a mask.
#[derive(Debug, Clone)]
pub struct ActiveBlocks {
    /// Voxels of the grid along each axis.
    pub dims: [usize; 3],
    /// Blocks along each axis.
    pub block_dims: [usize; 3],
    /// Per block (x fastest): active.
    pub active: Vec<bool>,
    /// Every voxel within this many voxels (chessboard) of a seed is in an active block.
    pub reach: usize,
}

impl ActiveBlocks {
    /// The blocks within `reach` voxels of a mixed block.
    pub fn new(mask: &Mask, reach: usize) -> ActiveBlocks {
        let dims = mask.dims;
        let bd: [usize; 3] = std::array::from_fn(|a| dims[a].div_ceil(BLOCK));
        let nb = bd[0] * bd[1] * bd[2];
        let mixed: Vec<bool> = (0..nb)
            .into_par_iter()
            .map(|b| is_mixed(mask, block_coords(b, bd)))
            .collect();
        // Dilate by whole blocks: `reach` voxels from any voxel of a block stay within
        // ceil(reach / BLOCK) blocks.
        let r = reach.div_ceil(BLOCK);
        let dilate_axis = |src: &[bool], axis: usize| -> Vec<bool> {
            (0..nb)
                .into_par_iter()
                .map(|b| {
                    let c = block_coords(b, bd);
                    let lo = c[axis].saturating_sub(r);
                    let hi = (c[axis] + r).min(bd[axis] - 1);
                    (lo..=hi).any(|x| {
                        let mut d = c;
                        d[axis] = x;
                        src[d[0] + bd[0] * (d[1] + bd[1] * d[2])]
                    })
                })
                .collect()
        };
        let active = dilate_axis(&dilate_axis(&dilate_axis(&mixed, 0), 1), 2);
        ActiveBlocks {
            dims,
            block_dims: bd,
            active,
            reach,
        }
    }

    /// Every block active, with a reach spanning the grid: the whole-grid reference.
    pub fn all(mask: &Mask) -> ActiveBlocks {
        ActiveBlocks::all_of(mask.dims)
    }

    /// [`ActiveBlocks::all`] for a grid of `dims`.
    pub fn all_of(dims: [usize; 3]) -> ActiveBlocks {
        let block_dims: [usize; 3] = std::array::from_fn(|a| dims[a].div_ceil(BLOCK));
        ActiveBlocks {
            dims,
            block_dims,
            active: vec![true; block_dims.iter().product()],
            reach: dims.iter().copied().max().unwrap_or(0),
        }
    }

    /// Is voxel (i, j, k) in an active block?
    #[inline]
    pub fn contains(&self, i: usize, j: usize, k: usize) -> bool {
        let bd = self.block_dims;
        self.active[i / BLOCK + bd[0] * (j / BLOCK + bd[1] * (k / BLOCK))]
    }

    /// The x-ranges `[start, end)` of active voxels on grid row (j, k), in increasing order
    /// (adjacent active blocks merged).
    pub fn row_runs(&self, j: usize, k: usize) -> Vec<(usize, usize)> {
        let bd = self.block_dims;
        let base = bd[0] * (j / BLOCK + bd[1] * (k / BLOCK));
        let mut runs: Vec<(usize, usize)> = Vec::new();
        for bx in 0..bd[0] {
            if !self.active[base + bx] {
                continue;
            }
            let (s, e) = (bx * BLOCK, ((bx + 1) * BLOCK).min(self.dims[0]));
            match runs.last_mut() {
                Some(last) if last.1 == s => last.1 = e,
                _ => runs.push((s, e)),
            }
        }
        runs
    }

    /// Number of active blocks.
    pub fn count(&self) -> usize {
        self.active.iter().filter(|&&a| a).count()
    }

    /// Voxels in active blocks (blocks at the far grid border may be partial).
    pub fn voxels(&self) -> usize {
        let bd = self.block_dims;
        (0..self.active.len())
            .filter(|&b| self.active[b])
            .map(|b| {
                let c = block_coords(b, bd);
                (0..3)
                    .map(|a| ((c[a] + 1) * BLOCK).min(self.dims[a]) - c[a] * BLOCK)
                    .product::<usize>()
            })
            .sum()
    }
}

/// Block coordinates of block index `b`.
#[inline]
fn block_coords(b: usize, bd: [usize; 3]) -> [usize; 3] {
    [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])]
}

/// Are the voxels of block `c` and their 26-neighbours not all equal (beyond the grid counting
/// as outside)?
fn is_mixed(mask: &Mask, c: [usize; 3]) -> bool {
    let [nx, ny, nz] = mask.dims;
    let lo = |a: usize| (c[a] * BLOCK).saturating_sub(1);
    let hi = |a: usize, n: usize| ((c[a] + 1) * BLOCK + 1).min(n);
    let (x0, x1) = (lo(0), hi(0, nx));
    let first = mask.inside[x0 + nx * (lo(1) + ny * lo(2))];
    // Beyond the grid counts as outside: an inside voxel on the border has outside neighbours.
    let border = (0..3).any(|a| c[a] == 0 || (c[a] + 1) * BLOCK >= mask.dims[a]);
    if border && first {
        return true;
    }
    for k in lo(2)..hi(2, nz) {
        for j in lo(1)..hi(1, ny) {
            let row = nx * (j + ny * k);
            if mask.inside[row + x0..row + x1].iter().any(|&v| v != first) {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat4;

    #[test]
    fn blocks_near_a_small_ball_are_active_and_far_ones_not() {
        // A ball of radius 3 at (20, 20, 20) in a 64³ grid.
        let m = Mask::from_fn([64, 64, 64], DMat4::IDENTITY, |i, j, k| {
            let d = [i as f64 - 20.0, j as f64 - 20.0, k as f64 - 20.0];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() <= 3.0
        });
        let a = ActiveBlocks::new(&m, 5);
        // Every voxel within 5 (chessboard) of a seed is active.
        for k in 0..64 {
            for j in 0..64 {
                for i in 0..64 {
                    let near = [i, j, k].iter().all(|&x| (12..=28).contains(&x));
                    if near {
                        assert!(a.contains(i, j, k), "{i} {j} {k}");
                    }
                }
            }
        }
        // The ball's seeds (voxels 16..=24) make blocks 2 and 3 mixed along each axis (where
        // the ball reaches into them); one block more on each side covers the reach: at most
        // 4³ blocks, and none far away.
        assert!((27..=64).contains(&a.count()), "{}", a.count());
        assert!(!a.contains(60, 60, 60));
        assert_eq!(a.voxels(), a.count() * 512);
        let runs = a.row_runs(20, 20);
        assert_eq!(runs, vec![(8, 40)]);
        assert!(a.row_runs(60, 60).is_empty());
    }

    #[test]
    fn a_uniform_mask_has_no_active_block() {
        let m = Mask::from_fn([20, 9, 17], DMat4::IDENTITY, |_, _, _| false);
        assert_eq!(ActiveBlocks::new(&m, 8).count(), 0);
        let all = ActiveBlocks::all(&m);
        assert_eq!(all.count(), 3 * 2 * 3);
        assert_eq!(all.voxels(), 20 * 9 * 17);
        assert_eq!(all.row_runs(4, 16), vec![(0, 20)]);
    }
}
