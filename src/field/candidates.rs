//! The candidate cells of a field, those whose eight corners do not share one sign
//! ([`Field::is_candidate_cell`]), found block by block of [`BLOCK`]³ cells: a block whose
//! corners lie in blocks of the field holding one value each, all of one sign, holds none and
//! is skipped whole, so the time grows with the surface, not with the grid. What the CPU
//! renderer's cell grid (`cpu::CellGrid`) and the meshes (`mesh`) are built from.

use super::blocks::BLOCK;
use super::Field;
use rayon::prelude::*;

/// Words of candidate bits per block of cells.
pub const CELL_WORDS: usize = BLOCK * BLOCK * BLOCK / 64;

/// The candidate cells of one block of cells: cell `i + B (j + B k)` of the block (B =
/// [`BLOCK`], from its first cell) is bit `n % 64` of word `n / 64`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CandidateBlock {
    /// The block's index (x fastest) on the grid of blocks of cells.
    pub index: usize,
    pub bits: [u64; CELL_WORDS],
}

/// The blocks of cells (x fastest, of [`BLOCK`]³ cells; the field's cell grid cut from its
/// origin) per axis.
pub fn cell_block_dims(field: &Field) -> [usize; 3] {
    field.cell_dims().map(|d| d.div_ceil(BLOCK))
}

/// The blocks of cells that hold a candidate, in block order, among those `keep` takes (by
/// block coordinates).
pub fn candidate_blocks(
    field: &Field,
    keep: impl Fn([usize; 3]) -> bool + Sync,
) -> Vec<CandidateBlock> {
    let dims = field.cell_dims();
    let bd = cell_block_dims(field);
    (0..bd[0] * bd[1] * bd[2])
        .into_par_iter()
        .filter_map(|b| {
            let cb = [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])];
            if !keep(cb) {
                return None;
            }
            let lo = cb.map(|c| c * BLOCK);
            let hi: [usize; 3] = std::array::from_fn(|a| (lo[a] + BLOCK).min(dims[a]));
            // The corners of these cells: voxels lo ..= hi.
            if !field.values.stores_any(lo, hi) && one_sign(field, lo, hi) {
                return None;
            }
            let bits = candidate_bits(field, lo, hi);
            let any = bits.iter().any(|&w| w != 0);
            any.then_some(CandidateBlock { index: b, bits })
        })
        .collect()
}

/// Every candidate cell of `field`, in raster order (x fastest).
pub fn candidate_cells(field: &Field) -> Vec<[usize; 3]> {
    let bd = cell_block_dims(field);
    let mut cells: Vec<[usize; 3]> = candidate_blocks(field, |_| true)
        .par_iter()
        .flat_map_iter(|block| {
            let b = block.index;
            let lo = [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])].map(|c| c * BLOCK);
            (0..BLOCK * BLOCK * BLOCK)
                .filter(|&n| block.bits[n / 64] >> (n % 64) & 1 != 0)
                .map(move |n| {
                    [
                        lo[0] + n % BLOCK,
                        lo[1] + (n / BLOCK) % BLOCK,
                        lo[2] + n / (BLOCK * BLOCK),
                    ]
                })
        })
        .collect();
    cells.par_sort_unstable_by_key(|c| [c[2], c[1], c[0]]);
    cells
}

/// The candidate bits of the cells `lo .. hi` (at most [`BLOCK`] per axis; cell `lo + (x, y, z)`
/// is bit `x + B (y + B z)`): the signs of their corners, voxels `lo ..= hi`, read by rows into
/// one bit mask per row (bit x: outside), then each cell's eight corners compared by the masks
/// of its four corner rows ([`Field::is_candidate_cell`]'s rule on (B + 1)³ values instead of 8
/// per cell). The GPU bricks' candidate bits too (`gpu_layout`).
pub(super) fn candidate_bits(field: &Field, lo: [usize; 3], hi: [usize; 3]) -> [u64; CELL_WORDS] {
    let n: [usize; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
    let mut outside = [[0u16; BLOCK + 1]; BLOCK + 1];
    let mut row = [0.0f32; BLOCK + 1];
    for (k, plane) in outside.iter_mut().enumerate().take(n[2] + 1) {
        for (j, mask) in plane.iter_mut().enumerate().take(n[1] + 1) {
            let r = &mut row[..=n[0]];
            field
                .values
                .read_row(lo[1] + j, lo[2] + k, lo[0]..hi[0] + 1, r);
            *mask = r
                .iter()
                .enumerate()
                .fold(0, |m, (i, &v)| m | (u16::from(v > 0.0) << i));
        }
    }
    let cells = (1u16 << n[0]) - 1;
    let mut bits = [0u64; CELL_WORDS];
    for k in 0..n[2] {
        for j in 0..n[1] {
            let rows = [
                outside[k][j],
                outside[k][j + 1],
                outside[k + 1][j],
                outside[k + 1][j + 1],
            ];
            let all = rows.iter().fold(u16::MAX, |m, &r| m & r);
            let any = rows.iter().fold(0, |m, &r| m | r);
            // Cell i's corners are bits i and i + 1 of the four rows.
            let mixed = (any | (any >> 1)) & !(all & (all >> 1)) & cells;
            let n0 = BLOCK * (j + BLOCK * k);
            bits[n0 / 64] |= u64::from(mixed) << (n0 % 64);
        }
    }
    bits
}

/// Do the field's blocks under the voxels `lo ..= hi` (none of them stored) share one sign?
fn one_sign(field: &Field, lo: [usize; 3], hi: [usize; 3]) -> bool {
    let corners = field.dims.map(|d| d - 1);
    let probe = |a: usize, x: usize| x.min(corners[a]);
    let sign = |i, j, k| field.get(probe(0, i), probe(1, j), probe(2, k)) > 0.0;
    let first = sign(lo[0], lo[1], lo[2]);
    // One voxel in each block the box touches.
    let steps = |a: usize| {
        let (l, h) = (lo[a], hi[a].min(corners[a]));
        (l / BLOCK..=h / BLOCK).map(move |b| (b * BLOCK).max(l))
    };
    steps(2).all(|k| steps(1).all(|j| steps(0).all(|i| sign(i, j, k) == first)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::block_grid::{BlockGrid, BLOCK_VOXELS, NO_SLOT};
    use crate::field::FieldKind;
    use crate::volume::Mask;

    /// `field` with every block whose voxels hold one value stored as that constant.
    fn compacted(field: &Field) -> Field {
        let d = field.dims;
        let bd = d.map(|n| n.div_ceil(BLOCK));
        let (mut slot, mut constant, mut entries) = (Vec::new(), Vec::new(), Vec::new());
        for b in 0..bd[0] * bd[1] * bd[2] {
            let o = [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])].map(|c| c * BLOCK);
            let mut block = vec![0f32; BLOCK_VOXELS];
            for (l, v) in block.iter_mut().enumerate() {
                let p = [l % BLOCK, (l / BLOCK) % BLOCK, l / (BLOCK * BLOCK)];
                let at: [usize; 3] = std::array::from_fn(|a| (o[a] + p[a]).min(d[a] - 1));
                *v = field.get(at[0], at[1], at[2]) as f32;
            }
            if block.iter().all(|&v| v == block[0]) {
                slot.push(NO_SLOT);
                constant.push(block[0]);
            } else {
                slot.push((entries.len() / BLOCK_VOXELS) as u32);
                constant.push(0.0);
                entries.extend(block);
            }
        }
        Field {
            values: BlockGrid::from_parts(d, slot, constant, entries).unwrap(),
            ..field.clone()
        }
    }

    #[test]
    fn the_candidates_by_block_are_those_of_every_cell() {
        // A ball, and a box whose face x = 24 (field voxels) lies on a block face: with the
        // binary field's uniform blocks held as constants, the blocks on either side hold one
        // value each, of opposite signs, and neither is stored; the grid's cells do not fill
        // its last blocks.
        let mask = Mask::from_fn([45, 43, 41], glam::DMat4::IDENTITY, |i, j, k| {
            let ball =
                (i as f64 - 10.0).powi(2) + (j as f64 - 32.0).powi(2) + (k as f64 - 30.0).powi(2)
                    < 49.0;
            ball || ((22..38).contains(&i) && (6..22).contains(&j) && (6..22).contains(&k))
        });
        let binary = compacted(&Field::from_mask(&mask, FieldKind::Binary));
        assert!(!binary.values.stores_any([16, 8, 8], [31, 15, 15]));
        assert!(binary.get(23, 12, 12) > 0.0 && binary.get(24, 12, 12) < 0.0);
        for field in [binary, Field::from_mask(&mask, FieldKind::default())] {
            let [cx, cy, cz] = field.cell_dims();
            let mut every = Vec::new();
            for k in 0..cz {
                for j in 0..cy {
                    for i in 0..cx {
                        if field.is_candidate_cell(i, j, k) {
                            every.push([i, j, k]);
                        }
                    }
                }
            }
            assert!(every.len() > 500, "{}", every.len());
            assert_eq!(candidate_cells(&field), every, "{}", field.kind.name());
        }
    }
}
