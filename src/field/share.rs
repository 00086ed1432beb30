//! A share of a field's cells: the part of the surface one of several renderers draws, for
//! depth-composited (sort-last) rendering (issue 13 item 5). Each renderer holds the whole
//! field but takes only the cells of its share as candidates, so its device stores only the
//! bricks near them; the nearest hit per pixel over all shares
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

/// Bricks of a field along each axis.
pub fn brick_dims(field: &Field) -> [usize; 3] {
    field.cell_dims().map(|d| d.div_ceil(BRICK))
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
}
