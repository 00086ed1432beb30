//! A share of a field's cells: the part of the surface one of several renderers draws, for
//! depth-composited (sort-last) rendering (issue 13 item 5). Each renderer holds the field
//! (or, opened from a store with `store::open_share`, only the blocks it reads:
//! [`BrickShare::reads_block`], and the labels of a box around its bricks:
//! [`BrickShare::label_box`]) and takes only the cells of its share as candidates, so its
//! device stores only the bricks near them; the nearest hit per pixel over all shares
//! ([`crate::render::nearest_of`]) is then the hit of one renderer drawing every cell, since
//! each candidate cell's roots depend on that cell's stencil alone.
//!
//! Units: bricks of [`BRICK`]³ cells (the GPU's bricks, the CPU's candidate blocks; cell
//! `c` lies in brick `c / BRICK`), x y z, half-open.

use super::Field;

/// Cells per brick edge (the GPU layout's bricks and the CPU's candidate blocks).
pub use super::gpu_layout::BRICK;

/// A box of bricks `lo .. hi` (x y z): the cells a renderer takes as candidates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BrickShare {
    pub lo: [usize; 3],
    pub hi: [usize; 3],
}

// A brick's cells and a field block's voxels start at the same index (`reads_block`).
const _: () = assert!(BRICK == super::blocks::BLOCK);

/// Bricks of a field along each axis.
pub fn brick_dims(field: &Field) -> [usize; 3] {
    brick_dims_of(field.dims)
}

/// Bricks along each axis of a field of `dims` voxels (its cells, one fewer, in bricks).
pub fn brick_dims_of(dims: [usize; 3]) -> [usize; 3] {
    dims.map(|d| d.saturating_sub(1).div_ceil(BRICK))
}

impl BrickShare {
    /// Share `index` of `count` slabs of a grid of `brick_dims` bricks, cut across its longest
    /// axis (x before y before z on ties) as evenly as whole bricks allow. Slabs beyond the
    /// bricks along that axis are empty: every share is valid, and together they hold each
    /// brick once.
    pub fn slab(brick_dims: [usize; 3], index: usize, count: usize) -> Result<BrickShare, String> {
        if count == 0 || index >= count {
            return Err(format!(
                "share {index} of {count}: the index must be below a count of at least 1"
            ));
        }
        let axis = (0..3).fold(0, |best, a| {
            if brick_dims[a] > brick_dims[best] {
                a
            } else {
                best
            }
        });
        let n = brick_dims[axis];
        let edge = |k: usize| k * n / count;
        let (mut lo, mut hi) = ([0; 3], brick_dims);
        lo[axis] = edge(index);
        hi[axis] = edge(index + 1);
        Ok(BrickShare { lo, hi })
    }

    /// Does the share hold brick `b` (x y z)?
    #[inline]
    pub fn holds(&self, b: [usize; 3]) -> bool {
        (0..3).all(|a| self.lo[a] <= b[a] && b[a] < self.hi[a])
    }

    /// Does a renderer of this share read field block `b` (x y z, of [`BRICK`]³ voxels) of a
    /// grid of `brick_dims` bricks? The blocks of its bricks and one more on each side (a
    /// candidate cell's stencil reaches a voxel below it and two above, and a hit rounds at
    /// most into a neighbouring cell), and those of the bricks on the grid's border and one
    /// more inward (a ray from an eye outside starts there and reads which side it starts on).
    pub fn reads_block(&self, brick_dims: [usize; 3], b: [usize; 3]) -> bool {
        let near_own = (0..3)
            .all(|a| self.lo[a] < self.hi[a] && self.lo[a] <= b[a] + 1 && b[a] < self.hi[a] + 1);
        let near_border = (0..3).any(|a| b[a] <= 1 || b[a] + 2 >= brick_dims[a]);
        near_own || near_border
    }

    /// The box of field voxels (`lo .. hi`) whose labels a renderer of this share reads, in a
    /// field of `dims` voxels: its bricks' cells and a brick more on each side (a hit's label
    /// is that of a voxel within a voxel of its cell, `field::labels::label_rule`). Empty
    /// when the share is.
    pub fn label_box(&self, dims: [usize; 3]) -> ([usize; 3], [usize; 3]) {
        if (0..3).any(|a| self.lo[a] >= self.hi[a]) {
            return ([0; 3], [0; 3]);
        }
        let lo = std::array::from_fn(|a| (self.lo[a] * BRICK).saturating_sub(BRICK).min(dims[a]));
        let hi = std::array::from_fn(|a| ((self.hi[a] + 1) * BRICK + 1).min(dims[a]));
        (lo, hi)
    }

    /// Does the share hold the brick of cell `c`?
    #[inline]
    pub fn holds_cell(&self, c: [usize; 3]) -> bool {
        self.holds(c.map(|x| x / BRICK))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slabs_hold_every_brick_once() {
        let dims = [5, 11, 7];
        for count in [1, 2, 3, 4, 11, 15] {
            let shares: Vec<BrickShare> = (0..count)
                .map(|k| BrickShare::slab(dims, k, count).unwrap())
                .collect();
            for z in 0..dims[2] {
                for y in 0..dims[1] {
                    for x in 0..dims[0] {
                        let holders = shares.iter().filter(|s| s.holds([x, y, z])).count();
                        assert_eq!(holders, 1, "brick {x} {y} {z} of {count} shares");
                    }
                }
            }
            // Cut across y, the longest axis, into slabs differing by at most one brick.
            let widths: Vec<usize> = shares.iter().map(|s| s.hi[1] - s.lo[1]).collect();
            let (min, max) = (widths.iter().min().unwrap(), widths.iter().max().unwrap());
            assert!(max - min <= 1, "{widths:?}");
            assert!(shares.iter().all(|s| s.lo[0] == 0 && s.hi[0] == 5));
        }
        assert_eq!(
            BrickShare::slab(dims, 1, 2).unwrap(),
            BrickShare {
                lo: [0, 5, 0],
                hi: [5, 11, 7]
            }
        );
        assert!(BrickShare::slab(dims, 2, 2).is_err());
        assert!(BrickShare::slab(dims, 0, 0).is_err());
        let s = BrickShare::slab(dims, 0, 2).unwrap();
        assert!(s.holds_cell([39, 39, 55]) && !s.holds_cell([39, 40, 0]));
    }

    #[test]
    fn a_share_reads_the_blocks_of_its_bricks_one_more_and_the_border() {
        let dims = [8, 20, 9];
        // Bricks 6 .. 12 along y.
        let s = BrickShare::slab(dims, 1, 3).unwrap();
        assert_eq!((s.lo, s.hi), ([0, 6, 0], [8, 13, 9]));
        let inner = |y| s.reads_block(dims, [4, y, 4]);
        assert!(!inner(4) && inner(5) && inner(13) && !inner(14));
        // Near the border: the two outermost blocks on each side.
        for b in [
            [1, 3, 4],
            [6, 3, 4],
            [4, 18, 4],
            [4, 3, 1],
            [4, 3, 7],
            [4, 19, 8],
        ] {
            assert!(s.reads_block(dims, b), "{b:?}");
        }
        assert!(!s.reads_block(dims, [2, 3, 2]) && !s.reads_block(dims, [5, 17, 6]));
        // An empty share reads the border only.
        let empty = BrickShare::slab([6, 6, 6], 0, 7).unwrap();
        assert!(empty.lo[0] == empty.hi[0] && !empty.reads_block([6, 6, 6], [3, 3, 3]));
        assert!(empty.reads_block([6, 6, 6], [3, 1, 3]));
        assert_eq!(brick_dims_of([17, 16, 2]), [2, 2, 1]);
    }
}
